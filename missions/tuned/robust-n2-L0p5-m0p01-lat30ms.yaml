# robustness grid point robust-n2-L0p5-m0p01-lat30ms: python -m offboard.studies.tune.grid --budget 200 --draws 6 --extra-latency-ms 30 (offboard tune, 200 trials, 6 draws)
# offboard tune the grid point's tuning mission (mission robust-n2-L0p5-m0p01-lat30ms)
# trial 30, score 3.644
# tuned
# Paste into the mission or pass with: offboard sim|fly MISSION --gains FILE
gains:
  kp: [2.068, 2.068, 7.234]
  kd: [4.542, 4.542, 1.551]
  ki: [0.702, 0.702, 1.18]
  kp_load: [2.265, 2.265]
  kd_load: [0.3049, 0.3049]
control: {feedforward_lead_s: 0.04456}
