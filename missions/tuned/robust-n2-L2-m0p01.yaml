# robustness grid point robust-n2-L2-m0p01: python -m offboard.studies.tune.grid --budget 200 --draws 6 (offboard tune, 200 trials, 6 draws)
# held-out check (12 draws the search never saw): score mission gains 1000.167 (ruled out: a failure), tuned 4.840.
# offboard tune the grid point's tuning mission (mission robust-n2-L2-m0p01)
# trial 177, score 4.847
# tuned
# Paste into the mission or pass with: offboard sim|fly MISSION --gains FILE
gains:
  kp: [1.993, 1.993, 8.432]
  kd: [4.179, 4.179, 0.9367]
  ki: [0.962, 0.962, 1.138]
  kp_load: [7.975, 7.975]
  kd_load: [0.3078, 0.3078]
control: {feedforward_lead_s: 0.02122}
