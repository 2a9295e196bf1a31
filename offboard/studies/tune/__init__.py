"""`offboard tune`: gains for the user's own rig, robust to what is not known exactly.

draws      what is not known exactly (load mass, cables, hover thrust, inner loop, mocap,
           gusts): `Draw`, the search and held-out draws, and `with_draw`, the one place a
           draw meets the simulator (it writes the mission's sim.truth)
space      the eleven searched numbers, their ranges, gains.yaml
scenarios  the flights a candidate is scored on (the mission's own, else a standard battery)
evaluate   one lockstep flight (`fly`, the worker function) and the objective (`score`)
search     Optuna (TPE or CMA-ES) ask/tell over the sweep engine's executors, the study's storage
run        `run_tune`: search, held-out check, gains.yaml, report.md (the CLI's entry)
report     report.md and its figures
verify     --verify: the tuned mission through `offboard fly --sitl` in real time
grid       the project's robustness grid as tuning missions; missions/tuned/
"""

SAMPLERS = ("tpe", "cmaes")  # Optuna's samplers `offboard tune --sampler` offers (search.py)
# a draw other than the declared rig is scored against this times the targets (evaluate.py
# says why 2); `offboard tune --draw-factor` sets another
DRAW_TARGET_FACTOR = 2.0
# the draws the search's best and the mission's gains are flown on to choose between them
# (run._validate says why 10); `offboard tune --validation` sets another
VALIDATION_DRAWS = 10
