# robustness grid point robust-n1-L2-m0p2: python -m offboard.studies.tune.grid --budget 200 --draws 6 (offboard tune, 200 trials, 6 draws)
# held-out check (12 draws the search never saw): score mission gains 0.564, tuned 0.561.
# offboard tune the grid point's tuning mission (mission robust-n1-L2-m0p2)
# trial 154, score 1.026
# tuned
# Paste into the mission or pass with: offboard sim|fly MISSION --gains FILE
gains:
  kp: [1.352, 1.352, 1.828]
  kd: [3.173, 3.173, 1.001]
  ki: [0.231, 0.231, 0.9028]
  kp_load: [4.248, 4.248]
  kd_load: [0.6626, 0.6626]
control: {feedforward_lead_s: 0.01971}
