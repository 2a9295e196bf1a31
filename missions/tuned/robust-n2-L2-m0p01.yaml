# robustness grid point robust-n2-L2-m0p01: python -m offboard.studies.tune.grid --budget 200 --draws 6 (offboard tune, 200 trials, 6 draws; objective version 4: the load-offset estimate gated on rest)
# held-out check (12 draws the search never saw): score mission gains 1000.167 (ruled out: a failure), tuned 0.462.
# offboard tune the grid point's tuning mission (mission robust-n2-L2-m0p01)
# trial 177, score 0.431
# tuned
# Paste into the mission or pass with: offboard sim|fly MISSION --gains FILE
gains:
  kp: [3.004, 3.004, 8.704]
  kd: [4.003, 4.003, 2.023]
  ki: [1.251, 1.251, 0.5293]
  kp_load: [6.821, 6.821]
  kd_load: [0.09524, 0.09524]
  cable_pull_feedback: 0.5196
  load_offset_adapt_s: 0.8388
control: {feedforward_lead_s: 0.2763}
