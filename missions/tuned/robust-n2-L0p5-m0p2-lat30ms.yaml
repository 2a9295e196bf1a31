# robustness grid point robust-n2-L0p5-m0p2-lat30ms: python -m offboard.studies.tune.grid --budget 150 --draws 6 --extra-latency-ms 30 (offboard tune, 150 trials, 6 draws)
# held-out check (12 draws the search never saw): score mission gains 5.715, tuned 3.353.
# offboard tune the grid point's tuning mission (mission robust-n2-L0p5-m0p2-lat30ms)
# trial 129, score 1.776
# tuned
# Paste into the mission or pass with: offboard sim|fly MISSION --gains FILE
gains:
  kp: [3.324, 3.324, 4.796]
  kd: [4.142, 4.142, 1.61]
  ki: [0.8999, 0.8999, 0.002032]
  kp_load: [0.2298, 0.2298]
  kd_load: [0.3979, 0.3979]
control: {feedforward_lead_s: 0.1078}
