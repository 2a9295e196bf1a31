"""`offboard paper`: the paper's experiments (Figs. 7-14) and three studies beyond it, measured.

One invocation runs every mission it reports on and writes to the output folder:

- ``runs/<run>.json``: for every run, the `offboard sim --report` JSON
  (``offboard.analysis.report``)
  plus ``spec`` (what was flown: mission, overrides, sweep coordinates) and ``derived`` (the
  figures this module computes from the run's trace, defined below). Every number in
  ``report.md`` is one of these values, formatted; nothing is typed in. The paper's own numbers
  come from `CLAIMS` (FACTS.md section 1, quoted; checked by a test when that file is present).
- ``report.md``: the main table (experiment, the paper's figure, what we measured, the ratio),
  then robustness to cable length and load mass, a ZV input shaper against swing control, and
  mocap quality.
- PNG figures: per experiment the quantities the paper plots; heat maps and sweep plots.

Definitions (``derived``):

- swing: ``offboard.analysis.metrics.swing_about_trail_deg`` on the true state (against the
  load's own steady trail and, with two or more cables, from where it hangs under the vehicles:
  as `offboard sim` and `offboard tune` measure it), only while the load is off the floor;
  settled = under `SETTLE_THRESHOLD_DEG` (1 deg) for the rest of the window. ``raw_settle_s``
  and ``raw_peak_swing_deg`` beside them: the angle from the desired cable direction
  (``swing_angle_deg``), which the figures plot as the paper does.
- ``pokes[]``: per disturbance, the window from the poke to the next poke, the next change of the
  applied swing control or the end of its segment (so a free swing is never credited with the
  damping of a later switch-on). ``settle_s`` None = still swinging at the window's end
  (``censored``: the swing takes longer than ``window_s``).
- ``steps[]``: per step-profile waypoint segment, the window from the step command to the first
  swing-control change or the segment's end; also ``residual_swing_deg`` (largest swing from
  `RESIDUAL_AFTER_S` after the command), ``arrive_s`` (until the load stays within
  `ARRIVE_TOLERANCE_M` of the goal horizontally) and ``swing_frequency_rad_s`` (of the swing
  from `RESIDUAL_AFTER_S` on, from zero crossings; None if it has died out).
- ``circles[]``: per circle segment, after its first revolution (as the report): RMS and max
  load error, largest swing, tension share, mean radius flown, each vehicle's mean orbit radius
  and cable angle from the vertical, with the steady-state values of eqs. 18-23 (corrected).
- ``summary``: ``pokes_free`` / ``pokes_controlled`` / ``steps_free`` / ``steps_controlled``
  (n, mean settle with a still-swinging window counted as its length and flagged ``censored``
  (a lower bound), largest peak, the tension share of the segment) and ``circle``.

Lockstep by default. ``realtime=True`` flies the eight paper missions with ``offboard fly
--sitl`` (the sweeps stay in lockstep: hundreds of runs in real time would take hours).
"""

from __future__ import annotations

from offboard.studies.paper.claims import (
                                           CLAIMS,
                                           EQUAL_SHARE_TOLERANCE,
                                           FIGURE_TITLES,
                                           MISSIONS_DIR,
                                           PAPER_MISSIONS,
                                           RADIUS_TOLERANCE,
                                           Claim,
)
from offboard.studies.paper.figures import (
                                           figure_circle,
                                           figure_free_vs_controlled,
                                           figure_mocap,
                                           figure_overlay,
                                           figure_robustness,
                                           figure_shaper,
                                           windows_of,
)
from offboard.studies.paper.realtime import fly_realtime, realtime_support
from offboard.studies.paper.report import (
                                           PaperResult,
                                           mocap_summary,
                                           render_report,
                                           robust_summary,
                                           run_paper,
                                           shaper_frequency_note,
                                           shaper_summary,
)
from offboard.studies.paper.specs import (
                                           FULL,
                                           QUICK,
                                           SHAPER_CONFIGS,
                                           Sweeps,
                                           mission_data,
                                           mocap_specs,
                                           paper_specs,
                                           robust_specs,
                                           shaper_specs,
                                           designed_paper_specs,
                                           designed_robust_specs,
                                           tuned_paper_specs,
)
from offboard.studies.paper.tables import (
                                           MAIN_HEAD,
                                           MOCAP_HEAD,
                                           ROBUST_HEAD,
                                           SHAPER_HEAD,
                                           DESIGNED_HEAD,
                                           TUNED_PAPER_HEAD,
                                           circle_table,
                                           claim_row,
                                           designed_table,
                                           factor_value,
                                           fmt,
                                           fmt_share,
                                           main_table,
                                           mocap_breakpoints,
                                           mocap_rows,
                                           mocap_table,
                                           robust_rows,
                                           robust_table,
                                           settle_or_window,
                                           shaper_rows,
                                           shaper_table,
                                           shaper_winner_table,
                                           shaper_winners,
                                           tuned_paper_table,
)
from offboard.studies.runs import RunResult, RunSpec, derive, execute, run_all

__all__ = [
    "RunResult",
    "RunSpec",
    "derive",
    "execute",
    "run_all",
    "CLAIMS",
    "Claim",
    "EQUAL_SHARE_TOLERANCE",
    "FIGURE_TITLES",
    "FULL",
    "MAIN_HEAD",
    "MISSIONS_DIR",
    "MOCAP_HEAD",
    "PAPER_MISSIONS",
    "PaperResult",
    "QUICK",
    "RADIUS_TOLERANCE",
    "ROBUST_HEAD",
    "SHAPER_CONFIGS",
    "SHAPER_HEAD",
    "TUNED_PAPER_HEAD",
    "Sweeps",
    "annotations",
    "circle_table",
    "claim_row",
    "factor_value",
    "figure_circle",
    "figure_free_vs_controlled",
    "figure_mocap",
    "figure_overlay",
    "figure_robustness",
    "figure_shaper",
    "fly_realtime",
    "fmt",
    "fmt_share",
    "main_table",
    "mission_data",
    "mocap_breakpoints",
    "mocap_rows",
    "mocap_specs",
    "mocap_summary",
    "mocap_table",
    "paper_specs",
    "realtime_support",
    "render_report",
    "robust_rows",
    "robust_specs",
    "robust_summary",
    "robust_table",
    "run_paper",
    "tuned_paper_specs",
    "designed_paper_specs",
    "designed_robust_specs",
    "designed_table",
    "DESIGNED_HEAD",
    "tuned_paper_table",
    "settle_or_window",
    "shaper_frequency_note",
    "shaper_rows",
    "shaper_specs",
    "shaper_summary",
    "shaper_table",
    "shaper_winner_table",
    "shaper_winners",
    "windows_of",
]
