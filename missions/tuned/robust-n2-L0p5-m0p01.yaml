# robustness grid point robust-n2-L0p5-m0p01: python -m offboard.studies.tune.grid --budget 200 --draws 6 (offboard tune, 200 trials, 6 draws)
# held-out check (12 draws the search never saw): score mission gains 1000.083 (ruled out: a failure), tuned 0.963.
# offboard tune the grid point's tuning mission (mission robust-n2-L0p5-m0p01)
# trial 108, score 0.885
# tuned
# Paste into the mission or pass with: offboard sim|fly MISSION --gains FILE
gains:
  kp: [1.881, 1.881, 8.871]
  kd: [3.029, 3.029, 3.466]
  ki: [1.286, 1.286, 0.8457]
  kp_load: [2.717, 2.717]
  kd_load: [1.727, 1.727]
control: {feedforward_lead_s: 0.0519}
