# robustness grid point robust-n2-L2-m0p01: offboard tune --budget 30 --draws 3 (offboard.studies.tune.grid)
# held-out check (12 draws the search never saw): score mission gains ruled out (failed a draw), tuned ruled out (failed a draw); search 30 trials, 105 s
# trial 11, score 8.463
# tuned
# Paste into the mission or pass with: offboard sim|fly MISSION --gains FILE
gains:
  kp: [1.895, 1.895, 3.16]
  kd: [4.305, 4.305, 2.381]
  ki: [0.8254, 0.8254, 0.2546]
  kp_load: [7.172, 7.172]
  kd_load: [0.266, 0.266]
control: {feedforward_lead_s: 0.06932}
