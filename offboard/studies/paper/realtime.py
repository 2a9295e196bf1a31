"""The paper's missions flown in real time through `offboard fly --sitl`."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path
from typing import Callable, Optional, Sequence

from offboard.analysis.report import log_failures, report_of_log
from offboard.studies.paper.claims import MISSIONS_DIR, PAPER_MISSIONS
from offboard.studies.paper.specs import paper_specs
from offboard.studies.runs import RunResult, derive, run_summary

# =============================================================================================
# Real time (through `offboard fly --sitl`)
# =============================================================================================


def realtime_support() -> tuple[bool, str]:
    """Whether this build can fly through `offboard fly --sitl` (the flight app and the plant
    import). Checked without the CLI, which sits above the studies."""
    try:
        import offboard.flight.app  # noqa: F401
        import sitl_plant.server  # noqa: F401
    except ImportError as exc:
        return False, (f"--realtime needs `offboard fly --sitl`, which cannot start here "
                       f"({exc}); run without --realtime for the lockstep simulation")
    return True, ""


def fly_realtime(out_dir: Path, missions_dir: Path = MISSIONS_DIR,
                 progress: Optional[Callable[[str], None]] = None,
                 names: Sequence[str] = PAPER_MISSIONS) -> list[RunResult]:
    """Fly the paper's missions one after the other with `offboard fly MISSION --sitl --realtime
    --plain --log LOG` (the plant writes its truth to LOG.truth.mcap), then rebuild each report and its
    trace from the flight log and the plant's truth, as `offboard fly --report` does."""
    from offboard.analysis.logtrace import load_flown
    from offboard.mission.loader import load_mission

    logs = Path(out_dir) / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    results = []
    t0 = time.perf_counter()
    specs = [s for s in paper_specs(missions_dir) if s.run_id in names]
    for k, spec in enumerate(specs, 1):
        log = logs / f"{spec.run_id}.mcap"
        truth = Path(str(log) + ".truth.mcap")
        for stale in (log, truth):
            if stale.exists():
                stale.unlink()
        w0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "offboard.cli", "fly", spec.mission_path,
                               "--sitl", "--realtime", "--plain", "--log", str(log)],
                              stdin=subprocess.DEVNULL, capture_output=True, text=True)
        wall = time.perf_counter() - w0
        mission = load_mission(spec.mission_path)
        spec_out = {"run": spec.run_id, "group": "paper", "labels": dict(spec.labels),
                    "mission_file": spec.mission_path, "mode": "realtime", "log": str(log),
                    "truth_log": str(truth), "fly_exit_code": proc.returncode}
        contents = load_flown(str(log))
        if contents is None:
            record = {"mission": mission.name, "ok": False, "segments": [], "disturbances": [],
                      "failures": [f"offboard fly exited {proc.returncode} without a log: "
                                   f"{proc.stderr[-400:]}"],
                      "spec": spec_out, "derived": {"pokes": [], "steps": [], "circles": [],
                                                    "summary": {}}}
            r = RunResult(spec, record, None, wall)
        else:
            extra = [] if proc.returncode == 0 or log_failures(contents.events) else \
                [f"offboard fly exited {proc.returncode}: {proc.stderr[-300:]}"]
            # a log cut short: never ok
            record = report_of_log(contents, mission.name, mission.vehicle_names, wall, extra)
            record["spec"] = spec_out
            record["derived"] = derive(record, contents.trace, mission)
            r = RunResult(spec, record, contents.trace, wall)
        results.append(r)
        if progress is not None:
            progress(f"[{k}/{len(specs)}] {spec.run_id} (real time): {run_summary(r)} "
                     f"({r.wall_s:.1f} s, elapsed {time.perf_counter() - t0:.1f} s)")
    return results
