# robustness grid point robust-n1-L0p5-m0p2: python -m offboard.studies.tune.grid --budget 200 --draws 6 (offboard tune, 200 trials, 6 draws)
# held-out check (12 draws the search never saw): score mission gains 4.478, tuned 1.402.
# offboard tune the grid point's tuning mission (mission robust-n1-L0p5-m0p2)
# trial 179, score 2.021
# tuned
# Paste into the mission or pass with: offboard sim|fly MISSION --gains FILE
gains:
  kp: [2.165, 2.165, 2.172]
  kd: [4.339, 4.339, 2.794]
  ki: [0.7091, 0.7091, 0.3183]
  kp_load: [0.194, 0.194]
  kd_load: [0.177, 0.177]
control: {feedforward_lead_s: 0.03522}
