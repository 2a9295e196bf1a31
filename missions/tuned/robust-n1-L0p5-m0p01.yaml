# robustness grid point robust-n1-L0p5-m0p01: offboard tune --budget 30 --draws 3 (offboard.studies.tune.grid)
# held-out check (12 draws the search never saw): score mission gains 8.387, tuned 6.988; search 30 trials, 51 s
# trial 18, score 6.610
# tuned
# Paste into the mission or pass with: offboard sim|fly MISSION --gains FILE
gains:
  kp: [0.8132, 0.8132, 5.853]
  kd: [1.94, 1.94, 0.9142]
  ki: [0.4289, 0.4289, 0.2786]
  kp_load: [2.771, 2.771]
  kd_load: [2.862, 2.862]
control: {feedforward_lead_s: 0.09864}
