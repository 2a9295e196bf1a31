# robustness grid point robust-n2-L0p5-m0p01-lat30ms: python -m offboard.studies.tune.grid --budget 200 --draws 6 --extra-latency-ms 30 (offboard tune, 200 trials, 6 draws)
# held-out check (12 draws the search never saw): score mission gains 1000.083 (ruled out: a failure), tuned 1.334.
# offboard tune the grid point's tuning mission (mission robust-n2-L0p5-m0p01-lat30ms)
# trial 187, score 1.164
# tuned
# Paste into the mission or pass with: offboard sim|fly MISSION --gains FILE
gains:
  kp: [2.98, 2.98, 7.473]
  kd: [3.609, 3.609, 2.327]
  ki: [0.9787, 0.9787, 1.17]
  kp_load: [1.013, 1.013]
  kd_load: [1.119, 1.119]
control: {feedforward_lead_s: 0.06713}
