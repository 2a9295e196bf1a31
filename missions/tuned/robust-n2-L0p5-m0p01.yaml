# robustness grid point robust-n2-L0p5-m0p01: offboard tune --budget 30 --draws 3 (offboard.studies.tune.grid)
# held-out check (12 draws the search never saw): score mission gains ruled out (failed a draw), tuned 7.371; search 30 trials, 71 s
# trial 28, score 4.735
# tuned
# Paste into the mission or pass with: offboard sim|fly MISSION --gains FILE
gains:
  kp: [2.82, 2.82, 8.15]
  kd: [4.697, 4.697, 1.606]
  ki: [0.5336, 0.5336, 0.5862]
  kp_load: [6.31, 6.31]
  kd_load: [0.9121, 0.9121]
control: {feedforward_lead_s: 0.06383}
