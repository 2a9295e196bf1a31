# the paper's rig (fig07): offboard tune missions/fig07.yaml --budget 150 (6 draws; the mission's own pokes)
# declared rig: controlled pokes settle in 0.88 s (shipped gains 1.46 s); held-out check (12 draws the search never saw): score mission gains 1.079, tuned 1.050
# offboard tune missions/fig07.yaml (mission fig07)
# trial 113, score 1.411
# tuned
# Paste into the mission or pass with: offboard sim|fly MISSION --gains FILE
gains:
  kp: [2.267, 2.267, 3.209]
  kd: [4.014, 4.014, 3.555]
  ki: [1.32, 1.32, 0.1197]
  kp_load: [7.519, 7.519]
  kd_load: [1.067, 1.067]
control: {feedforward_lead_s: 0.06084}
