# robustness grid point robust-n2-L0p5-m0p01: python -m offboard.studies.tune.grid --budget 200 --draws 6 (offboard tune, 200 trials, 6 draws)
# offboard tune the grid point's tuning mission (mission robust-n2-L0p5-m0p01)
# trial 194, score 3.742
# tuned
# Paste into the mission or pass with: offboard sim|fly MISSION --gains FILE
gains:
  kp: [3.086, 3.086, 9.828]
  kd: [4.049, 4.049, 2.277]
  ki: [1.354, 1.354, 1.283]
  kp_load: [4.505, 4.505]
  kd_load: [1.02, 1.02]
control: {feedforward_lead_s: 0.02109}
