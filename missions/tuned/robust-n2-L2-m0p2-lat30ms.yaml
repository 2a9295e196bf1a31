# robustness grid point robust-n2-L2-m0p2-lat30ms: python -m offboard.studies.tune.grid --budget 150 --draws 6 --extra-latency-ms 30 (offboard tune, 150 trials, 6 draws)
# held-out check (12 draws the search never saw): score mission gains 4.873, tuned 4.873.
# offboard tune the grid point's tuning mission (mission robust-n2-L2-m0p2-lat30ms)
# trial -, score -
# the mission's own gains: no candidate did better
# Paste into the mission or pass with: offboard sim|fly MISSION --gains FILE
gains:
  kp: [1.6, 1.6, 3.0]
  kd: [3.7, 3.7, 2.5]
  ki: [0.3, 0.3, 0.4]
  kp_load: [7.0, 7.0]
  kd_load: [0.95, 0.95]
control: {feedforward_lead_s: 0.1}
