# robustness grid point robust-n1-L0p5-m0p2: python -m offboard.studies.tune.grid --budget 200 --draws 6, then offboard tune <its mission> --study <its study.db> --budget 500, then --budget 800 --sampler cmaes (800 trials, 6 draws; cable_pull_feedback searched)
# held-out check (12 draws the search never saw): score mission gains 4.495, tuned 1.203.
# offboard tune the grid point's tuning mission (mission robust-n1-L0p5-m0p2)
# trial 757, score 1.262
# tuned
# Paste into the mission or pass with: offboard sim|fly MISSION --gains FILE
gains:
  kp: [2.318, 2.318, 1.407]
  kd: [3.15, 3.15, 1.535]
  ki: [0.2355, 0.2355, 1.055]
  kp_load: [0.7456, 0.7456]
  kd_load: [1.213, 1.213]
  cable_pull_feedback: 0.544
control: {feedforward_lead_s: 0.2142}
