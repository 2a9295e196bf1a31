# robustness grid point robust-n1-L0p5-m0p2: python -m offboard.studies.tune.grid --budget 250 --draws 6, then offboard tune <its mission> --study <its study.db> --budget 550 (550 trials, 6 draws; cable_pull_feedback searched, settle under 0.9 deg)
# held-out check (12 draws the search never saw): score mission gains 4.579, tuned 1.173.
# offboard tune the grid point's tuning mission (mission robust-n1-L0p5-m0p2)
# trial 523, score 1.334
# tuned
# Paste into the mission or pass with: offboard sim|fly MISSION --gains FILE
gains:
  kp: [2.501, 2.501, 3.188]
  kd: [3.18, 3.18, 1.521]
  ki: [0.1026, 0.1026, 0.5558]
  kp_load: [0.003357, 0.003357]
  kd_load: [0.791, 0.791]
  cable_pull_feedback: 0.399
control: {feedforward_lead_s: 0.1726}
