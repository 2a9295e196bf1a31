# robustness grid point robust-n2-L2-m0p01: python -m offboard.studies.tune.grid --budget 200 --draws 6 (offboard tune, 200 trials, 6 draws)
# offboard tune the grid point's tuning mission (mission robust-n2-L2-m0p01)
# trial 196, score 5.007
# tuned
# Paste into the mission or pass with: offboard sim|fly MISSION --gains FILE
gains:
  kp: [2.114, 2.114, 7.622]
  kd: [4.135, 4.135, 1.12]
  ki: [0.8322, 0.8322, 1.002]
  kp_load: [7.878, 7.878]
  kd_load: [0.4526, 0.4526]
control: {feedforward_lead_s: 0.04139}
