# robustness grid point robust-n1-L0p5-m0p2: python -m offboard.studies.tune.grid --budget 200 --draws 6, then offboard tune <its mission> --study <its study.db> --budget 400 (400 trials, 6 draws)
# held-out check (12 draws the search never saw): score mission gains 4.495, tuned 1.310.
# offboard tune the grid point's tuning mission (mission robust-n1-L0p5-m0p2)
# trial 351, score 1.644
# tuned
# Paste into the mission or pass with: offboard sim|fly MISSION --gains FILE
gains:
  kp: [1.99, 1.99, 2.759]
  kd: [4.662, 4.662, 3.408]
  ki: [0.7529, 0.7529, 0.2089]
  kp_load: [0.1028, 0.1028]
  kd_load: [0.2418, 0.2418]
control: {feedforward_lead_s: 0.03922}
