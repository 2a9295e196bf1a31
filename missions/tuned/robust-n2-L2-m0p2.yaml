# robustness grid point robust-n2-L2-m0p2: python -m offboard.studies.tune.grid --budget 200 --draws 6 (offboard tune, 200 trials, 6 draws)
# held-out check (12 draws the search never saw): score mission gains 5.029, tuned 4.860.
# offboard tune the grid point's tuning mission (mission robust-n2-L2-m0p2)
# trial 198, score 4.885
# tuned
# Paste into the mission or pass with: offboard sim|fly MISSION --gains FILE
gains:
  kp: [1.98, 1.98, 8.821]
  kd: [3.569, 3.569, 2.292]
  ki: [1.128, 1.128, 0.07653]
  kp_load: [5.879, 5.879]
  kd_load: [0.5393, 0.5393]
control: {feedforward_lead_s: 0.03923}
