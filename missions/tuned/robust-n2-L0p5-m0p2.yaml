# robustness grid point robust-n2-L0p5-m0p2: offboard tune --budget 30 --draws 3 (offboard.studies.tune.grid)
# held-out check (12 draws the search never saw): score mission gains 10.485, tuned 7.958; search 30 trials, 50 s
# trial 12, score 4.271
# tuned
# Paste into the mission or pass with: offboard sim|fly MISSION --gains FILE
gains:
  kp: [2.575, 2.575, 5.125]
  kd: [4.3, 4.3, 1.737]
  ki: [1.165, 1.165, 0.3825]
  kp_load: [5.798, 5.798]
  kd_load: [0.5961, 0.5961]
control: {feedforward_lead_s: 0.05247}
