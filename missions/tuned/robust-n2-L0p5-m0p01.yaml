# robustness grid point robust-n2-L0p5-m0p01: offboard tune --budget 30 --draws 3 (offboard.studies.tune.grid)
# held-out check (12 draws the search never saw): score mission gains ruled out (failed a draw), tuned 7.634; search 30 trials, 334 s
# trial 13, score 6.114
# tuned
# Paste into the mission or pass with: offboard sim|fly MISSION --gains FILE
gains:
  kp: [3.287, 3.287, 4.926]
  kd: [4.886, 4.886, 1.256]
  ki: [0.8786, 0.8786, 0.3516]
  kp_load: [5.723, 5.723]
  kd_load: [0.7114, 0.7114]
control: {feedforward_lead_s: 0.0005696}
