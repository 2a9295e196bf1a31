# robustness grid point robust-n2-L0p5-m0p2: python -m offboard.studies.tune.grid --budget 200 --draws 6 (offboard tune, 200 trials, 6 draws)
# held-out check (12 draws the search never saw): score mission gains 5.233, tuned 1.110.
# offboard tune the grid point's tuning mission (mission robust-n2-L0p5-m0p2)
# trial 183, score 0.989
# tuned
# Paste into the mission or pass with: offboard sim|fly MISSION --gains FILE
gains:
  kp: [3.136, 3.136, 5.708]
  kd: [3.666, 3.666, 1.031]
  ki: [0.9588, 0.9588, 0.4464]
  kp_load: [0.461, 0.461]
  kd_load: [0.9675, 0.9675]
control: {feedforward_lead_s: 0.02161}
