# robustness grid point robust-n1-L2-m0p01: python -m offboard.studies.tune.grid --budget 200 --draws 6 (offboard tune, 200 trials, 6 draws)
# held-out check (12 draws the search never saw): score mission gains 4.838, tuned 0.460.
# offboard tune the grid point's tuning mission (mission robust-n1-L2-m0p01)
# trial 66, score 0.531
# tuned
# Paste into the mission or pass with: offboard sim|fly MISSION --gains FILE
gains:
  kp: [2.62, 2.62, 2.814]
  kd: [5.135, 5.135, 5.573]
  ki: [0.1679, 0.1679, 0.1689]
  kp_load: [7.362, 7.362]
  kd_load: [0.0967, 0.0967]
control: {feedforward_lead_s: 0.068}
