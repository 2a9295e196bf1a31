# robustness grid point robust-n2-L2-m0p01-lat30ms: python -m offboard.studies.tune.grid --budget 150 --draws 6 --extra-latency-ms 30 (offboard tune, 150 trials, 6 draws)
# held-out check (12 draws the search never saw): score mission gains 1000.167 (ruled out: a failure), tuned 4.871.
# offboard tune the grid point's tuning mission (mission robust-n2-L2-m0p01-lat30ms)
# trial 88, score 4.856
# tuned
# Paste into the mission or pass with: offboard sim|fly MISSION --gains FILE
gains:
  kp: [2.068, 2.068, 6.065]
  kd: [4.913, 4.913, 3.813]
  ki: [0.5371, 0.5371, 1.146]
  kp_load: [8.388, 8.388]
  kd_load: [0.3157, 0.3157]
control: {feedforward_lead_s: 0.03484}
