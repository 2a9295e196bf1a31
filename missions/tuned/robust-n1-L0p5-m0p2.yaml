# robustness grid point robust-n1-L0p5-m0p2: two offboard tune runs of the grid point's tuning mission (offboard.studies.tune.grid), objective version 6
# 1. the declared rig alone, from the gains this file held before (python -m offboard.studies.tune.grid --budget 250 --draws 6, then 550 more trials):
#    offboard tune <its mission with those gains> --draws 1 --sampler cmaes --budget 400  -> grid check poke / step 0.89 / 1.38 T_pend
# 2. offboard tune <its mission> --draw-factor 3 --start <1.'s gains> --start <the earlier gains> --budget 800 (6 draws)
#    the step's time-optimal bound here is about 1.38 T_pend (5 m/s^2, 0.125 s inner loop), so the draws are scored against 3x the targets, not 2x
# held-out check (12 draws the search never saw, draws against 3x): score mission gains 2.978, tuned 0.931; no failure; worst poke / step / height 2.44 T / 3.70 T / 0.42 m
# (the earlier gains: 2.07 T / 3.05 T / 0.54 m, grid check 0.92 / 1.75 T)
gains:
  kp: [3.617, 3.617, 4.785]
  kd: [3.743, 3.743, 1.398]
  ki: [0.2171, 0.2171, 0.4301]
  kp_load: [0.6021, 0.6021]
  kd_load: [0.4027, 0.4027]
  cable_pull_feedback: 0.3552
  load_offset_adapt_s: 2.553
control: {feedforward_lead_s: 0.1861}
