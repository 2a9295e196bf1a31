# robustness grid point robust-n1-L0p5-m0p2-lat30ms: python -m offboard.studies.tune.grid --budget 150 --draws 6 --extra-latency-ms 30 (offboard tune, 150 trials, 6 draws)
# held-out check (12 draws the search never saw): score mission gains 1000.333 (ruled out: a failure), tuned 3.762.
# offboard tune the grid point's tuning mission (mission robust-n1-L0p5-m0p2-lat30ms)
# trial 134, score 4.132
# tuned
# Paste into the mission or pass with: offboard sim|fly MISSION --gains FILE
gains:
  kp: [2.977, 2.977, 2.455]
  kd: [4.749, 4.749, 4.837]
  ki: [1.002, 1.002, 0.2107]
  kp_load: [0.2358, 0.2358]
  kd_load: [0.06356, 0.06356]
control: {feedforward_lead_s: 0.2775}
