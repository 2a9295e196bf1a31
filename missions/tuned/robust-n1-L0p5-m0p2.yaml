# robustness grid point robust-n1-L0p5-m0p2: offboard tune --budget 30 --draws 3 (offboard.studies.tune.grid)
# held-out check (12 draws the search never saw): score mission gains 8.984, tuned 3.919; search 30 trials, 95 s
# trial 12, score 2.582
# tuned
# Paste into the mission or pass with: offboard sim|fly MISSION --gains FILE
gains:
  kp: [2.975, 2.975, 3.013]
  kd: [4.296, 4.296, 2.755]
  ki: [0.8165, 0.8165, 0.3704]
  kp_load: [1.479, 1.479]
  kd_load: [0.331, 0.331]
control: {feedforward_lead_s: 0.06114}
