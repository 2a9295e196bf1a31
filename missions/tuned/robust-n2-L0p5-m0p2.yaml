# robustness grid point robust-n2-L0p5-m0p2: python -m offboard.studies.tune.grid --budget 200 --draws 6 (offboard tune, 200 trials, 6 draws)
# held-out check (12 draws the search never saw): score mission gains 5.242, tuned 3.255.
# offboard tune the grid point's tuning mission (mission robust-n2-L0p5-m0p2)
# trial 162, score 1.960
# tuned
# Paste into the mission or pass with: offboard sim|fly MISSION --gains FILE
gains:
  kp: [3.317, 3.317, 4.684]
  kd: [3.794, 3.794, 1.222]
  ki: [1.049, 1.049, 0.01474]
  kp_load: [4.312, 4.312]
  kd_load: [1.213, 1.213]
control: {feedforward_lead_s: 0.01204}
