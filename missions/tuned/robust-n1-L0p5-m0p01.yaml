# robustness grid point robust-n1-L0p5-m0p01: offboard tune --budget 30 --draws 3 (offboard.studies.tune.grid)
# held-out check (12 draws the search never saw): score mission gains 7.767, tuned 10.353; search 30 trials, 241 s
# trial 28, score 3.004
# tuned
# Paste into the mission or pass with: offboard sim|fly MISSION --gains FILE
gains:
  kp: [0.984, 0.984, 4.074]
  kd: [2.115, 2.115, 1.023]
  ki: [0.3665, 0.3665, 0.4887]
  kp_load: [5.773, 5.773]
  kd_load: [2.738, 2.738]
control: {feedforward_lead_s: 0.1515}
