# robustness grid point robust-n1-L0p5-m0p01-lat30ms: python -m offboard.studies.tune.grid --budget 200 --draws 6 --extra-latency-ms 30 (offboard tune, 200 trials, 6 draws)
# held-out check (12 draws the search never saw): score mission gains 5.322, tuned 1.075.
# offboard tune the grid point's tuning mission (mission robust-n1-L0p5-m0p01-lat30ms)
# trial 136, score 1.598
# tuned
# Paste into the mission or pass with: offboard sim|fly MISSION --gains FILE
gains:
  kp: [1.427, 1.427, 7.748]
  kd: [3.254, 3.254, 1.013]
  ki: [0.4538, 0.4538, 0.07826]
  kp_load: [0.2115, 0.2115]
  kd_load: [0.8503, 0.8503]
control: {feedforward_lead_s: 0.09424}
