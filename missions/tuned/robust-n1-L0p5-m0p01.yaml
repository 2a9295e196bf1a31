# robustness grid point robust-n1-L0p5-m0p01: python -m offboard.studies.tune.grid --budget 200 --draws 6 (offboard tune, 200 trials, 6 draws)
# held-out check (12 draws the search never saw): score mission gains 3.628, tuned 2.587.
# offboard tune the grid point's tuning mission (mission robust-n1-L0p5-m0p01)
# trial 115, score 1.008
# tuned
# Paste into the mission or pass with: offboard sim|fly MISSION --gains FILE
gains:
  kp: [1.012, 1.012, 2.259]
  kd: [2.478, 2.478, 1.111]
  ki: [0.1287, 0.1287, 0.6405]
  kp_load: [1.047, 1.047]
  kd_load: [2.071, 2.071]
control: {feedforward_lead_s: 0.1968}
