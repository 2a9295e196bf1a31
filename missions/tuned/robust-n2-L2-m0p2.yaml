# robustness grid point robust-n2-L2-m0p2: python -m offboard.studies.tune.grid --budget 200 --draws 6 (offboard tune, 200 trials, 6 draws; cable_pull_feedback searched)
# held-out check (12 draws the search never saw): score mission gains 4.853, tuned 4.855.
# offboard tune the grid point's tuning mission (mission robust-n2-L2-m0p2)
# trial 154, score 4.881
# tuned
# Paste into the mission or pass with: offboard sim|fly MISSION --gains FILE
gains:
  kp: [2.559, 2.559, 2.115]
  kd: [5.459, 5.459, 2.106]
  ki: [0.1028, 0.1028, 0.6956]
  kp_load: [11.09, 11.09]
  kd_load: [0.5496, 0.5496]
  cable_pull_feedback: 0.9344
control: {feedforward_lead_s: 0.09649}
