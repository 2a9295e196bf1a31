"""`offboard`: fly, simulate and analyse cable-suspended load missions.

Logs (`report`, `plot`, `replay`, `identify`; offboard.analysis.logread): a file that is not a
flight log (not a file, not an MCAP, an MCAP with no /mission or /tick) exits 2 with one line,
nothing written; a log cut short (no /end record) is read as far as it goes, says so (the
report's "complete": false, never "ok": true; figure titles "cut at t s") and exits 1.
Outputs (--report, --log, --out, --plot) are checked before anything runs: one that cannot be
written exits 2 with one line naming the option. Missions, gains and rig files must be
regular files of at most 4 MB (offboard.mission.paths).

Exit codes: 0 mission flown and passed, 1 mission failed (crash, swing over the limit, slack
cable, geofence, did not finish, a failsafe in flight; `tune`: the tuned gains failed a
held-out draw or the verification), 2 bad input (mission file, arguments; for fly also a port
it listens on already in use), 3 (fly) two mocap senders stream the mission's bodies at start,
4 (fly) a vehicle's link lost in flight (whatever else happened), 5 (fly) flown and passed,
but the flight log or the plant's truth log is incomplete (it stopped in flight: a full or
failing disk; or a slow disk made it drop records that matter; the line "log stopped at
t=...s: <reason>; N records lost" says so; a failure's own code wins over 5), 130 stopped by
Ctrl-C or SIGTERM, 6 (fly) refused by the PX4 preflight check at connect (a vehicle's
parameters: it says which and what to set). Nothing is armed on 2, 3 or 6 (fly: 2 also for a
--log that cannot be opened).
"""

from __future__ import annotations

import argparse
import json
import sys

from offboard.studies.tune import DRAW_TARGET_FACTOR, SAMPLERS, VALIDATION_DRAWS

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2
EXIT_LOG_INCOMPLETE = 5  # fly: flown, but a log is incomplete (offboard.flight.app's too)


def _load_mission_or_exit(path: str, gains: str | None = None):
    from offboard.mission.loader import MissionError, load_mission

    try:
        if gains is not None:
            from offboard.mission.gains_file import load_mission_with_gains

            return load_mission_with_gains(path, gains)
        return load_mission(path)
    except MissionError as exc:
        print(exc, file=sys.stderr)
        raise SystemExit(EXIT_BAD_INPUT)
    except OSError as exc:
        print(f"{path}: {exc.strerror}", file=sys.stderr)
        raise SystemExit(EXIT_BAD_INPUT)


def _gains_record(path: str | None) -> dict:
    """What the /mission log message says of a --gains file (nothing without one)."""
    if path is None:
        return {}
    return {"gains_file": path, "gains_text": _text_of(path)}


def _text_of(path: str) -> str:
    """A mission or gains file's text, as validated just before (read with a bound)."""
    from offboard.mission.paths import read_bounded

    return read_bounded(path).decode("utf-8-sig")


def _outputs_or_exit(command: str, *outputs) -> None:
    """Each (option, path, is_folder, makes_parents) output checked before any run: one
    that cannot be written is one line naming the option, exit 2, nothing flown."""
    from offboard.mission.paths import check_outputs

    line = check_outputs(command, outputs)
    if line is not None:
        print(line, file=sys.stderr)
        raise SystemExit(EXIT_BAD_INPUT)


def _log_or_exit(command: str, path: str):
    """The log's contents (logtrace.load_log); a file that is not a flight log exits 2."""
    from offboard.analysis.logread import NotAFlightLog
    from offboard.analysis.logtrace import load_log

    try:
        return load_log(path)
    except NotAFlightLog as exc:
        print(f"{command}: {exc}", file=sys.stderr)
        raise SystemExit(EXIT_BAD_INPUT)


def _said_cut(command: str, status) -> int:
    """Exit code of a command that read a log: 1 (and one line saying why) if it was cut."""
    if status.complete:
        return EXIT_OK
    print(f"{command}: {status.line()}", file=sys.stderr)
    return EXIT_FAILED


def cmd_sim(args) -> int:
    from offboard.analysis.flightlog import FlightLog
    from offboard.sim.lockstep import LockstepSim, print_progress
    from offboard.mission.plan import flight_plan, plant_params
    from offboard.mission.sim_setup import sim_config
    from offboard.analysis.report import build_report, summary_table

    _outputs_or_exit("offboard sim", ("--report", args.report, False, False),
                     ("--log", args.log, False, False), ("--plot", args.plot, True, True))
    mission = _load_mission_or_exit(args.mission, args.gains)
    for text in _formation_warnings(args.mission, mission):
        print(text, file=sys.stderr)
    address = _live_address_or_exit(args.live)
    pace = args.pace if args.pace is not None else (1.0 if address else None)
    if pace is not None and not pace > 0:
        print(f"--pace must be above 0 (got {pace:g})", file=sys.stderr)
        return EXIT_BAD_INPUT
    plan = flight_plan(mission)
    config = sim_config(mission, seed=args.seed)
    # the log and the live view share one set of channels (a log-less FlightLog: channels only)
    log = FlightLog(args.log) if args.log else FlightLog(None) if address else None
    session = observer = None
    try:
        if log is not None:
            from offboard.live.scene import SceneSetup
            from offboard.live.session import LiveSession, SimObserver

            log.write("/mission", 0.0, {"name": mission.name, "file": args.mission,
                                        "vehicles": list(mission.vehicle_names),
                                        "mode": "sim", "text": _text_of(args.mission),
                                        **_gains_record(args.gains)})
            observer = SimObserver(None, pace=pace)
            session = LiveSession(log, SceneSetup.from_mission(mission), address=address,
                                  handler=observer.handle, name=f"offboard sim {mission.name}",
                                  log_scene_rate_hz=mission.log.scene_rate_hz)
            observer.session = session
        sim = LockstepSim(plan, plant_params(mission), config, log=log,
                          progress=None if args.quiet else print_progress(),
                          observer=observer)
        result = sim.run()
    finally:
        if session is not None:
            session.close()
        if log is not None:
            log.close()
            if log.summary():  # the disk failed: the log is kept as far as it got
                print(log.summary(), file=sys.stderr)
    report = build_report(mission.name, mission.vehicle_names, result.trace, result.events,
                          result.disturbances, result.failures, result.sim_time_s,
                          result.wall_time_s)
    if args.report:
        with open(args.report, "w") as f:
            json.dump(report, f, indent=2)
    if args.plot:
        from offboard.analysis.plots import write_figures  # matplotlib: only when asked for

        for path in write_figures(result.trace, mission.name, args.plot, mission.vehicle_names):
            print(f"wrote {path}", file=sys.stderr)
    print(summary_table(report))
    return EXIT_OK if result.ok else EXIT_FAILED


def _live_address_or_exit(text, command: str = "offboard sim"):
    """--live's HOST:PORT (None: no live view); a bad one, or one in use, exits 2."""
    if text is None:
        return None
    from offboard.flight.ports import live_port, probe
    from offboard.live.server import parse_address

    try:
        address = parse_address(text)
    except ValueError as exc:
        print(exc, file=sys.stderr)
        raise SystemExit(EXIT_BAD_INPUT)
    busy = probe(live_port(*address), others="another flight or live view",
                 after="; nothing armed" if command == "offboard fly" else "")
    if busy is not None:
        print(f"{command}: {busy}", file=sys.stderr)
        raise SystemExit(EXIT_BAD_INPUT)
    return address


LIVE_HELP = ("serve a live 3D view and plots to Foxglove (WebSocket) on HOST:PORT, "
             "127.0.0.1:8765 if not given; a non-loopback address lets anyone on the network "
             "land the vehicles (a warning says so)")


def cmd_replay(args) -> int:
    from offboard.live.replay import ReplayError, replay

    address = _live_address_or_exit(args.live or "127.0.0.1:8765", "offboard replay")
    try:
        played, status = replay(args.log, address, pace=args.pace, repeat=args.loop,
                                truth_path=args.truth)
    except (ReplayError, OSError) as exc:
        print(f"offboard replay: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(f"replayed {played} ticks", file=sys.stderr)
    return _said_cut("offboard replay", status)


def cmd_report(args) -> int:
    from offboard.analysis.report import report_of_log, summary_table

    _outputs_or_exit("offboard report", ("--out", args.out, False, False))
    contents = _log_or_exit("offboard report", args.log)
    names = contents.mission.get("vehicles") or [f"q{i + 1}" for i in
                                                  range(contents.trace.vehicle_m.shape[0])]
    # as `offboard fly --report` judges it: a failsafe in flight (a lost link...) fails it
    report = report_of_log(contents, contents.mission.get("name", "?"), names)
    text = json.dumps(report, indent=2)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text)
    else:
        print(text)
    print(summary_table(report), file=sys.stderr)
    return _said_cut("offboard report", contents.status)


def cmd_plot(args) -> int:
    from offboard.analysis.plots import write_figures

    _outputs_or_exit("offboard plot", ("--out", args.out, True, True))
    contents = _log_or_exit("offboard plot", args.log)
    name = contents.mission.get("name", "flight")
    for path in write_figures(contents.trace, name, args.out, contents.mission.get("vehicles"),
                              note=contents.status.title_note()):
        print(f"wrote {path}")
    return _said_cut("offboard plot", contents.status)


GROUND_STATION_FIFO = 5  # under sitl-plant --realtime's 10, above everything ordinary


def _ask_realtime() -> str:
    """`offboard fly --realtime`: the whole ground station (its threads, MAVSDK's server and a
    --sitl plant start after this and inherit it) at SCHED_FIFO 5, else nice -10, else as it
    is; says which. A starved ground station misses the 100 ms mocap staleness limit and
    lands (seen on a busy machine at normal priority)."""
    from sitl_plant.priority import raise_priority

    return raise_priority(GROUND_STATION_FIFO)


def cmd_fly(args) -> int:
    import logging
    import os

    from offboard.flight.app import FlyOptions, PlantStartError, run_fly, sitl_plant
    from offboard.flight.ports import first_busy, flight_ports

    logging.basicConfig(level=getattr(logging, args.log_level), stream=sys.stderr,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    log_path = args.log or (args.report + ".mcap" if args.report else None)
    _outputs_or_exit("offboard fly", ("--log", args.log, False, False),
                     ("--report", args.report, False, False),
                     ("--report", log_path if log_path != args.log else None, False, False),
                     ("--log", (log_path or "flight.mcap") + ".truth.mcap" if args.sitl
                      else None, False, False))
    mission = _load_mission_or_exit(args.mission, args.gains)
    for text in _formation_warnings(args.mission, mission):
        print(text, file=sys.stderr)
    if args.realtime:
        import gc

        # imports and the mission's gain design out of the collector's scans before going
        # real-time: the loop's own collection at take-off then costs a few ms at FIFO 5,
        # not the 20-30 ms that hold other ground stations at FIFO 5 off a CPU
        gc.collect()
        gc.freeze()
        print(f"offboard fly: {_ask_realtime()}", file=sys.stderr)
    if args.px4 and not args.sitl:
        print("offboard fly: --px4 DIR needs --sitl (it runs PX4 SITL on the built-in plant)",
              file=sys.stderr)
        return EXIT_BAD_INPUT
    options = FlyOptions(log_path=args.log, report_path=args.report, ctl_port=args.ctl_port,
                         gains_path=args.gains,
                         live=_live_address_or_exit(args.live, "offboard fly"),
                         interactive=False if args.plain else None,
                         stall_test=os.environ.get("OFFBOARD_TEST_HOOKS") == "1",
                         set_px4_params=args.set_px4_params)
    if args.report and not args.log:
        options.log_path = args.report + ".mcap"

    def live_session(flog, handler, loop):  # the scene in the log; with --live, the server
        from offboard.live.scene import SceneSetup
        from offboard.live.session import LiveSession

        return LiveSession(flog, SceneSetup.from_mission(mission), address=options.live,
                           handler=handler, loop=loop, name=f"offboard fly {mission.name}",
                           log_scene_rate_hz=mission.log.scene_rate_hz)

    options.live_session = live_session
    if not args.sitl:
        return run_fly(mission, args.mission, options)
    # the flight's own ports first: a plant started beside another flight would stream its
    # mocap into that flight's port
    busy = first_busy(flight_ports(mission, args.ctl_port))
    if busy is not None:
        print(f"offboard fly: {busy}", file=sys.stderr)
        return EXIT_BAD_INPUT
    truth = (options.log_path or "flight.mcap") + ".truth.mcap"
    options.truth_log_path = truth
    options.sitl = True
    px4 = {}
    if args.px4:
        px4 = {"px4_dir": args.px4,
               "px4_workdir": args.px4_workdir or (options.log_path or "flight.mcap") + ".px4"}
    try:
        with sitl_plant(args.mission, truth, extra_args=("--realtime",) if args.realtime else (),
                        **px4) as plant:
            code = run_fly(mission, args.mission, options)
        if code == EXIT_OK and plant.get("returncode") == EXIT_LOG_INCOMPLETE:
            return EXIT_LOG_INCOMPLETE  # the plant has said how its truth log stopped
        return code
    except PlantStartError as exc:
        if exc.returncode == EXIT_BAD_INPUT:  # it has said why (a port of its own in use)
            if str(exc) and "exited with" not in str(exc):
                print(f"offboard fly --sitl --px4: {exc}; nothing armed", file=sys.stderr)
            return EXIT_BAD_INPUT
        print(f"offboard fly --sitl: {exc}; nothing armed", file=sys.stderr)
        return EXIT_FAILED


def cmd_ctl(args) -> int:
    from offboard.flight.ctl import request

    if args.action == "swing":
        if args.state not in ("on", "off"):
            print("offboard ctl swing needs on or off", file=sys.stderr)
            return EXIT_BAD_INPUT
        req = {"cmd": "swing", "on": args.state == "on"}
    else:
        req = {"cmd": args.action}
    try:
        answer = request(req, port=args.port)
    except TimeoutError as exc:
        print(exc, file=sys.stderr)
        return EXIT_FAILED
    print(json.dumps(answer, indent=2))
    return EXIT_OK if answer.get("ok") else EXIT_FAILED


def cmd_check(args) -> int:
    from offboard.mission.auto_gains import warnings_for
    from offboard.mission.loader import MissionError, load_mission

    bad = 0
    for path in args.missions:
        try:
            m = load_mission(path)
            dur = m.duration_s
            print(f"{path}: ok ({len(m.vehicles)} vehicle(s), {len(m.tasks)} tasks"
                  + (f", {dur:.0f} s)" if dur is not None else ")"))
        except MissionError as exc:
            bad += 1
            print(exc, file=sys.stderr)
            continue
        for text in warnings_for(m):  # a warning leaves the exit code as it is
            print(f"{path}: warning: {text}")
        for text in _formation_warnings(path, m):
            print(text)
        for text in _plan_notes(m):
            print(f"{path}: note: {text}")
    return EXIT_BAD_INPUT if bad else EXIT_OK


def _formation_warnings(path: str, mission) -> list[str]:
    """`checks.formation_warnings`, each as `file:line:column: warning: field: what` (offboard
    check prints them; sim and fly say them on stderr before they fly)."""
    from offboard.mission.checks import formation_warnings
    from offboard.mission.fields import Issue
    from offboard.mission.loader import _place
    from offboard.mission.yaml_lines import load_located

    found = formation_warnings(mission)
    if not found:
        return []
    placed = _place([Issue(loc, message) for loc, message in found],
                    load_located(_text_of(path)), path)   # as the loader places its errors
    return [f"{i.file}{f':{i.line}:{i.column}' if i.line is not None else ''}: warning: "
            f"{i.path}: {i.message}" for i in placed]


def _plan_notes(mission) -> list[str]:
    """What the flight plan holds tighter than the mission declares (three vehicles or more:
    the horizontal acceleration that keeps every cable taut)."""
    from offboard.mission.plan import horizontal_accel_limit_m_s2

    held_by: dict[tuple, list[str]] = {}
    for v in mission.vehicles:
        declared = float(v.limits.max_horizontal_accel_m_s2)
        held = horizontal_accel_limit_m_s2(mission, declared)
        if held < declared:
            held_by.setdefault((declared, held), []).append(v.name)
    return [f"limits.max_horizontal_accel_m_s2 {declared:g} of {', '.join(names)}: held to "
            f"{held:.2g} m/s^2, past which {len(mission.vehicles)} vehicles' acceleration "
            f"slackens a cable (formation_half_angle_deg "
            f"{mission.load.formation_half_angle_deg:g})"
            for (declared, held), names in held_by.items()]


def cmd_gains(args) -> int:
    import os

    from offboard.mission.auto_gains import comparison, gains_file_text

    mission = _load_mission_or_exit(args.mission)
    lines, designed = comparison(mission)
    print("\n".join(lines))
    if args.out:
        try:
            parent = os.path.dirname(args.out)
            if parent:
                os.makedirs(parent, exist_ok=True)
            with open(args.out, "w") as f:
                f.write(gains_file_text(mission, designed))
        except OSError as exc:
            print(f"offboard gains: {args.out}: {exc.strerror}", file=sys.stderr)
            return EXIT_BAD_INPUT
        print(f"wrote {args.out}", file=sys.stderr)
    return EXIT_OK


def cmd_paper(args) -> int:
    import os
    import time

    from offboard.studies import paper

    if args.jobs is not None and args.jobs < 1:
        print("--jobs must be at least 1", file=sys.stderr)
        return EXIT_BAD_INPUT
    jobs = args.jobs or min(2, os.cpu_count() or 1)
    _outputs_or_exit("offboard paper", ("--out", args.out, True, True))
    t0 = time.perf_counter()

    def progress(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    flown = None
    if args.realtime:
        ok, why = paper.realtime_support()
        if not ok:
            print(f"offboard paper: {why}", file=sys.stderr)
            return EXIT_BAD_INPUT
        flown = paper.fly_realtime(args.out, progress=progress)
    if args.cluster is not None and "://" not in args.cluster:
        print("--cluster expects a scheduler address like tcp://HOST:8786", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        result = paper.run_paper(args.out, quick=args.quick, jobs=jobs, progress=progress,
                                 paper_results=flown, cluster=args.cluster)
    except OSError as exc:  # no scheduler at --cluster
        print(f"offboard paper: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(f"wrote {result.report_path} and {len(result.figures)} figures from {result.runs} "
          f"runs in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    print(result.report_path)
    return EXIT_OK


def cmd_identify(args) -> int:
    from offboard.analysis.identify_run import LogError, run_identify

    _outputs_or_exit("offboard identify", ("--out", args.out, False, False),
                     ("--plot", args.plot, True, True))
    try:
        _results, written, status = run_identify(args.log, args.out, args.plot,
                                                 args.mocap_latency_s, say=print,
                                                 ulog_paths=args.ulog)
    except LogError as exc:
        print(f"offboard identify: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    for path in written:
        print(f"wrote {path}", file=sys.stderr)
    return _said_cut("offboard identify", status)


def cmd_tune(args) -> int:
    import os
    import time

    from offboard.mission.fields import MissionError
    from offboard.studies.tune.run import TuneOptions, run_tune

    bad = [msg for cond, msg in (
        (args.budget < 1, "--budget must be at least 1"),
        (args.jobs is not None and args.jobs < 1, "--jobs must be at least 1"),
        (args.draws < 1, "--draws must be at least 1"),
        (args.held_out < 1, "--held-out must be at least 1"),
        (args.validation < 0, "--validation must be 0 or more"),
        (not 0.5 <= args.quantile <= 1.0, "--quantile must be in 0.5..1"),
        (not 1.0 <= args.draw_factor <= 10.0, "--draw-factor must be in 1..10"),
        (args.cluster is not None and "://" not in args.cluster,
         "--cluster expects a scheduler address like tcp://HOST:8786")) if cond]
    if bad:
        for msg in bad:
            print(msg, file=sys.stderr)
        return EXIT_BAD_INPUT
    _outputs_or_exit("offboard tune", ("--out", args.out, True, True))
    mission = _load_mission_or_exit(args.mission)  # exits 2 with file:line errors
    del mission
    opts = TuneOptions(args.mission, out_dir=args.out, budget=args.budget,
                       jobs=args.jobs or os.cpu_count() or 1, cluster=args.cluster,
                       seed=args.seed, study=args.study, verify=args.verify,
                       search_draws=args.draws, held_out_draws=args.held_out,
                       validation_draws=args.validation,
                       quantile=args.quantile, rig_path=args.rig, sampler=args.sampler,
                       draw_factor=args.draw_factor, start_paths=tuple(args.start))
    t0 = time.perf_counter()

    def progress(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    def stop(signum, frame):  # SIGTERM stops like Ctrl-C: the best gains written, exit 130
        raise KeyboardInterrupt

    import signal

    previous = signal.signal(signal.SIGTERM, stop)
    try:
        result = run_tune(opts, progress=progress)
    except MissionError as exc:  # --rig or --start: a file whose values do not validate
        print(exc, file=sys.stderr)
        return EXIT_BAD_INPUT
    except ValueError as exc:  # a resumed study made for another set-up, an unusable mission
        print(f"offboard tune: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:  # no scheduler at --cluster, an unwritable --out
        print(f"offboard tune: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    finally:
        signal.signal(signal.SIGTERM, previous)
    print(f"wrote {result.gains_path} and {result.report_path} after {result.trials_here} "
          f"trials ({result.trials_total} in the study) in {time.perf_counter() - t0:.0f} s",
          file=sys.stderr)
    print(result.gains_path)
    if result.interrupted:
        return 130
    held = result.held_out or {}
    verified = result.verify is None or result.verify["realtime"].get("ok", False)
    return EXIT_OK if held.get("tuned_ok", False) and verified else EXIT_FAILED


# each subcommand's --help ends with the guide that explains it
GUIDES = {"sim": "docs/simulate.md", "report": "docs/simulate.md", "plot": "docs/simulate.md",
          "paper": "docs/simulate.md", "check": "docs/missions.md", "fly": "docs/first-flight.md",
          "ctl": "docs/first-flight.md", "replay": "docs/live-view.md",
          "identify": "docs/identify.md", "tune": "docs/tuning.md", "gains": "docs/tuning.md"}


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="offboard",
        description="Fly, simulate and analyse missions of quadrotors carrying a "
                    "cable-suspended load (paper: Cooperative Load Control and Transportation).",
        epilog="Exit codes: 0 ok, 1 mission failed, 2 bad input (fly: also a port in use), "
        "3 (fly) two mocap senders at start, 4 (fly) a vehicle's link lost in flight, 5 (fly) "
        "flown, but a log is incomplete (a full or failing disk), 6 (fly) refused by the PX4 "
        "preflight check, 130 stopped by a signal.")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")

    sim = sub.add_parser("sim", help="fly a mission in the in-process lockstep simulator",
                         description="Run MISSION in lockstep: the flight controller at the "
                         "mission's control rate against the plant model at 1 ms, simulated "
                         "mocap (Vicon or NatNet frames, the mission's mocap.source) with the "
                         "mission's noise, latency and dropouts, and its "
                         "disturbances. Prints a summary table; exits 1 if the mission failed, "
                         "2 on a bad mission file or when the --live port is in use.")
    sim.add_argument("mission", help="mission YAML file")
    sim.add_argument("--report", metavar="FILE", help="write the JSON report here")
    sim.add_argument("--log", metavar="FILE", help="write an MCAP flight log here")
    sim.add_argument("--plot", metavar="DIR", help="write paper-style PNG figures here")
    sim.add_argument("--seed", type=int, help="override the mission's sim.seed")
    sim.add_argument("--gains", metavar="FILE", help="a gains file (gains: and optionally control:, as offboard tune "
                     "writes it) that overrides the mission's for this run; validated like "
                     "the mission")
    sim.add_argument("--quiet", action="store_true", help="no progress display")
    sim.add_argument("--live", nargs="?", const="127.0.0.1:8765", metavar="HOST:PORT",
                     help=LIVE_HELP + "; swing on/off, land and abort as Foxglove services")
    sim.add_argument("--pace", type=float, metavar="X",
                     help="run at X times real time so a person can watch (default 1 with "
                     "--live, else as fast as it goes)")
    sim.set_defaults(func=cmd_sim)

    fly = sub.add_parser("fly", help="fly a mission with real (or --sitl plant) vehicles",
                         description="Fly MISSION: Vicon or OptiTrack NatNet mocap over UDP "
                         "(the mission's mocap.source), one MAVSDK link per vehicle, attitude/thrust offboard setpoints at the mission's rate. "
                         "Ctrl-C or SIGTERM lands (twice: abort to PX4's LAND). Mocap: only "
                         "the mission's mocap.allowed_sources, or else the first sender whose "
                         "frames carry the mission's bodies, pinned before arming; other "
                         "senders' datagrams are dropped and counted. Exits 0 when the mission "
                         "ends landed and disarmed, 1 on a failsafe or failure, 2 on a bad "
                         "mission file or when a port it listens on (mocap.port, --ctl-port, a "
                         "udpin:// vehicle connection, --live; with --sitl also the plant's) is "
                         "already "
                         "in use, 3 when two mocap senders stream the mission's bodies at start "
                         "(pin one with mocap.allowed_sources), 4 when a vehicle's link was lost "
                         "in flight (nothing heard from it for control.link_lost_after_s: it "
                         "gets no more setpoints, PX4's offboard-loss failsafe takes it, the "
                         "others hold then land; the outcome line says \"aborted: q1 link lost "
                         "at t=...\"), 5 when flown and passed but the flight log or the "
                         "plant's truth log stopped in flight (a full or failing disk: the "
                         "flight goes on and lands, the log is kept as far as it got; the line "
                         "\"log stopped at t=...s: <reason>; N records lost\" says so), 130 "
                         "when stopped by a signal. Nothing is armed on 2 or 3 (2 also for a "
                         "--log that cannot be opened).")
    fly.add_argument("mission", help="mission YAML file")
    fly.add_argument("--sitl", action="store_true",
                     help="start the built-in MAVLink plant (sitl-plant) with the same mission, "
                     "fly it, stop it")
    fly.add_argument("--set-px4-params", action="store_true",
                     help="write the PX4 parameters the preflight check at connect refuses "
                     "(PARAM_SET; it says what it wrote); without it a refusal exits 6, "
                     "nothing armed")
    fly.add_argument("--px4", metavar="DIR",
                     help="with --sitl: real PX4 SITL in between (docs/px4-sitl.md): the plant "
                     "starts one PX4 per vehicle from this build folder (bin/px4, etc/) and is "
                     "its simulator; the app talks to PX4's own ports, so vehicle i's "
                     "connection is udpin://0.0.0.0:14540+N for PX4 instance N (N = i from the "
                     "first vehicle's); vehicles are PX4's none_iris, 1.5 kg")
    fly.add_argument("--px4-workdir", metavar="DIR",
                     help="with --px4: PX4's per-vehicle folders (console, ULog) go under DIR "
                     "(default LOG.px4)")
    fly.add_argument("--realtime", action="store_true",
                     help="run the ground station at real-time priority (SCHED_FIFO 5; root or "
                          "CAP_SYS_NICE, else nice -10), and a --sitl plant with --realtime: a "
                          "busy machine must not starve the 100 ms mocap staleness limit")
    fly.add_argument("--log", metavar="FILE", help="write the MCAP flight log here")
    fly.add_argument("--gains", metavar="FILE", help="a gains file (gains: and optionally control:, as offboard tune "
                     "writes it) that overrides the mission's for this run; validated like "
                     "the mission")
    fly.add_argument("--report", metavar="FILE",
                     help="write the report JSON here (from the plant's true state with --sitl)")
    fly.add_argument("--ctl-port", type=int, default=14650, metavar="PORT",
                     help="localhost UDP port of the control endpoint (default 14650)")
    fly.add_argument("--live", nargs="?", const="127.0.0.1:8765", metavar="HOST:PORT",
                     help=LIVE_HELP + "; swing on/off, land and abort as Foxglove services that "
                     "do what offboard ctl does")
    fly.add_argument("--plain", action="store_true",
                     help="plain log lines instead of the live view")
    fly.add_argument("--log-level", default="WARNING",
                     choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    fly.set_defaults(func=cmd_fly)

    ctl = sub.add_parser("ctl", help="talk to a running `offboard fly`",
                         description="swing on|off: switch swing control at the next tick; "
                         "status: the flight's state as JSON; land: land now (load first); "
                         "abort: hand every vehicle to PX4's LAND at once.")
    ctl.add_argument("action", choices=["swing", "status", "land", "abort"])
    ctl.add_argument("state", nargs="?", help="on or off (for swing)")
    ctl.add_argument("--port", type=int, default=14650, help="control port (default 14650)")
    ctl.set_defaults(func=cmd_ctl)

    rpl = sub.add_parser("replay", help="play a flight log to Foxglove as the live view",
                         description="Serve LOG (a flight log of offboard sim or fly, either "
                         "log format) to Foxglove over WebSocket as the live view showed it: "
                         "the 3D scene rebuilt from every tick, the time series and the "
                         "log's records, at --pace times the speed it was flown. Ctrl-C stops. "
                         "A log cut short is played as far as it goes, said so, exit 1; a file "
                         "that is not a flight log: exit 2.")
    rpl.add_argument("log", help="MCAP flight log")
    rpl.add_argument("--live", nargs="?", const="127.0.0.1:8765", metavar="HOST:PORT",
                     help="where to serve (default 127.0.0.1:8765; a non-loopback address "
                     "prints a warning)")
    rpl.add_argument("--pace", type=float, default=1.0, metavar="X",
                     help="X times the speed it was flown (default 1)")
    rpl.add_argument("--loop", action="store_true", help="start again at the end")
    rpl.add_argument("--truth", metavar="FILE",
                     help="the plant's truth log of an offboard fly --sitl flight (default: "
                     "LOG.truth.mcap when it exists): true positions and cable tensions")
    rpl.set_defaults(func=cmd_replay)

    rep = sub.add_parser("report", help="the report JSON of a flight log",
                         description="Rebuild the mission report (same JSON as `offboard sim "
                         "--report`, with \"complete\" and \"log\": whether the log is "
                         "whole) from an MCAP flight log. Exits 0 for a whole log (its \"ok\" "
                         "says whether the flight passed), 1 for a log cut short (no /end "
                         "record: \"complete\": false, \"ok\": false, the reason in "
                         "failures), 2 for a file that is not a flight log (nothing written).")
    rep.add_argument("log", help="MCAP flight log")
    rep.add_argument("--out", metavar="FILE", help="write the JSON here (default: stdout)")
    rep.set_defaults(func=cmd_report)

    plot = sub.add_parser("plot", help="paper-style figures of a flight log",
                          description="Draw the load and vehicle positions over time, the "
                          "swing angle and the path seen from above as PNG files. A log cut "
                          "short is drawn as far as it goes, titled \"cut at t s\", exit 1; "
                          "a file that is not a flight log: exit 2, nothing drawn.")
    plot.add_argument("log", help="MCAP flight log")
    plot.add_argument("--out", metavar="DIR", default=".", help="output folder (default .)")
    plot.set_defaults(func=cmd_plot)

    ident = sub.add_parser(
        "identify", help="the rig's own model from a flight log: hover thrust, attitude "
        "time constant, cable lengths, load drag", description=(
            "Estimates from a flight log of `offboard fly` or `offboard sim` (best: the "
            "missions/identify.yaml flight): per vehicle hover_thrust (without the load), "
            "attitude_time_constant_s (roll/pitch response to the setpoints, with its pure "
            "delay), cable_lengths_m; for the load drag_n_s2_m2 from a free swing. Each with a "
            "standard error, a 95 %% interval and the time windows used; what the log cannot "
            "support is named, not guessed. RIG.yaml uses the mission's and sim.truth's field "
            "names. Exit 2 (nothing written) for a log that is not a flight log, has no "
            "mission record or is too short; exit 1 for a log cut short (identified from what "
            "it holds; RIG.yaml's identified.log_cut says why)."))
    ident.add_argument("log", help="flight log (.mcap)")
    ident.add_argument("--out", metavar="RIG.yaml", help="write the estimates here")
    ident.add_argument("--ulog", action="append", default=[], metavar="FILE.ulg",
                       help="PX4's own log of the flight, one per vehicle in the mission's "
                       "order (repeatable): hover thrust and attitude time constant from "
                       "PX4's attitude at the autopilot's rate, beside the MCAP's")
    ident.add_argument("--plot", metavar="DIR", help="figures: the fitted model over the log")
    ident.add_argument("--mocap-latency-s", type=float, default=None, metavar="S",
                       help="the mocap system's own delay before a sample is stamped "
                       "(default: the mission's sim.mocap.latency_s for simulated flights, "
                       "else 0); subtracted from the attitude response's delay")
    ident.set_defaults(func=cmd_identify)

    check = sub.add_parser("check", help="validate mission files",
                           description="Validate mission files; errors name file:line:column, "
                           "the field and what was expected (exit 2). Warnings (exit code "
                           "unchanged): declared gains predicted poorly damped on the rig; "
                           "with three vehicles or more, a waypoint asking more acceleration "
                           "than keeps every cable taut. Notes: what the flight holds tighter "
                           "than declared.")
    check.add_argument("missions", nargs="+", help="mission YAML files")
    check.set_defaults(func=cmd_check)

    gains = sub.add_parser(
        "gains", help="the gains `gains: auto` designs for a mission's rig, and their "
        "predicted figures",
        description="Design eq. 13/16's horizontal gains from MISSION's declared rig (what "
        "`gains: auto` flies) and print them beside the mission's own (or, for a mission on "
        "`gains: auto`, the defaults) with the predicted swing damping, the settle of a "
        "15 deg poke and of the paper's step in T_pend and the delay margin (docs/tuning.md).")
    gains.add_argument("mission", help="mission YAML file")
    gains.add_argument("--out", metavar="FILE",
                       help="write the designed gains as a gains file (offboard sim|fly "
                       "MISSION --gains FILE)")
    gains.set_defaults(func=cmd_gains)

    pap = sub.add_parser("paper", help="run the paper's experiments and studies beyond it, "
                         "write report.md and figures",
                         description="Run the shipped fig07-fig14 missions (lockstep unless "
                         "--realtime), sweeps of cable length and load mass (shipped gains, and "
                         "beside them the tuned ones of missions/tuned/ where a grid point has "
                         "them), a ZV input shaper against swing control and mocap quality; write DIR/report.md, the "
                         "figures (PNG) and every run's JSON report (DIR/runs/). Progress on "
                         "stderr, one line per run.")
    pap.add_argument("--out", metavar="DIR", default="out/paper",
                     help="output folder (default out/paper)")
    pap.add_argument("--quick", action="store_true",
                     help="coarse sweeps with short windows (CI: well under 2 min)")
    pap.add_argument("--realtime", action="store_true",
                     help="fly the paper's missions through the MAVLink plant with `offboard "
                     "fly --sitl` (the sweeps stay lockstep)")
    pap.add_argument("--jobs", type=int, metavar="N",
                     help="parallel lockstep runs (default: up to 2, the CPU count)")
    pap.add_argument("--cluster", metavar="ADDRESS",
                     help="run the lockstep runs on a Dask cluster instead, e.g. "
                     "tcp://HOST:8786 (workers with this package installed)")
    pap.set_defaults(func=cmd_paper)

    tune = sub.add_parser(
        "tune", help="tune the gains for the rig a mission describes, robust to what is not "
        "known exactly",
        description="Search gains.kp, kd, ki (x/y and z), kp_load, kd_load, "
        "cable_pull_feedback, load_offset_adapt_s and control.feedforward_lead_s for MISSION's "
        "rig with Optuna (TPE or CMA-ES), starting from the mission's gains and the ones "
        "`gains: auto` designs for its rig. Each "
        "candidate flies "
        "the mission's own pokes, steps and circles (else a standard battery: two pokes, a 1 m "
        "step, a circle) in lockstep on draws of what is not known exactly (load mass +-30 %, "
        "cables +-5 %, hover thrust +-0.05, inner loop 0.7-1.5x, mocap latency +20 ms, noise "
        "x2, 5 % dropout, 0.5 m/s gusts) and scores the worst; a failure on any draw rules it "
        "out; the search's twenty best and the mission's gains are flown on validation draws and "
        "the best there is handed on; tuned gains that hold the height worse than the mission's on held-out draws "
        "get the mission's z gains back, and tuned gains that score worse there than the "
        "mission's are not handed over (the mission's come back). Writes DIR/gains.yaml (kept current while searching; paste into the mission or "
        "pass with --gains), DIR/report.md with figures (mission gains against tuned per "
        "scenario, the optimisation history, a check on held-out draws) and DIR/study.db; "
        "DIR/gains-passed-over.yaml when a better-scoring candidate was passed over for being "
        "over 5 % worse than the mission's gains on the declared rig. "
        "One progress line per trial on stderr. Ctrl-C (or SIGTERM) stops with the best gains "
        "written (exit 130); --study resumes. Exits 0 when the tuned gains flew every held-out draw (and "
        "--verify) without failure, 1 otherwise, 2 on bad input.")
    tune.add_argument("mission", help="mission YAML file (its rig: vehicles, load, mocap, sim)")
    tune.add_argument("--out", metavar="DIR", default="out/tune",
                      help="output folder (default out/tune)")
    tune.add_argument("--budget", type=int, default=200, metavar="N",
                      help="trials in the study (default 200; a resumed study counts its own)")
    tune.add_argument("--jobs", type=int, metavar="K",
                      help="parallel lockstep flights on this machine (default: the CPU count)")
    tune.add_argument("--cluster", metavar="ADDRESS",
                      help="fly on a Dask cluster instead, e.g. tcp://HOST:8786 (`dask "
                      "scheduler` and `dask worker` processes with this package installed)")
    tune.add_argument("--seed", type=int, default=0,
                      help="seed of the draws and the sampler (default 0)")
    tune.add_argument("--study", metavar="URL",
                      help="resume the study in this Optuna storage, e.g. "
                      "sqlite:///out/tune/study.db (default: a new study in DIR/study.db)")
    tune.add_argument("--verify", action="store_true",
                      help="then fly the tuned mission with `offboard fly --sitl --realtime` "
                      "in real time and put its figures beside the lockstep ones "
                      "(DIR/verify/)")
    tune.add_argument("--draws", type=int, default=6, metavar="N",
                      help="search draws per scenario: the declared rig, then a Latin "
                      "hypercube over the unknowns (default 6)")
    tune.add_argument("--held-out", type=int, default=12, metavar="N",
                      help="held-out draws for the report's headline (default 12)")
    tune.add_argument("--validation", type=int, default=VALIDATION_DRAWS, metavar="N",
                      help="draws the search's twenty best and the mission's gains are flown on "
                      "after the search; the one handed on scores best on these draws "
                      f"(default {VALIDATION_DRAWS}; 0: the search's best)")
    tune.add_argument("--rig", metavar="RIG.yaml",
                      help="fly the rig `offboard identify --out` found (its vehicles/load "
                      "as sim.truth, the draws around it); the controller keeps the "
                      "mission's declared values")
    tune.add_argument("--quantile", type=float, default=1.0, metavar="Q",
                      help="score this quantile over the draws (default 1.0: the worst)")
    tune.add_argument("--draw-factor", type=float, default=DRAW_TARGET_FACTOR, metavar="F",
                      help="score each draw other than the declared rig against F times the "
                      f"targets (default {DRAW_TARGET_FACTOR:g}; larger puts the declared rig "
                      "first, the draws still must not fail; 1: every draw against the targets)")
    tune.add_argument("--start", action="append", default=[], metavar="GAINS.yaml",
                      help="also fly these gains first (a gains.yaml, e.g. from an earlier "
                      "tune: a study scored by another objective cannot be resumed, its gains "
                      "can be started from); repeatable")
    tune.add_argument("--sampler", choices=("auto",) + tuple(SAMPLERS), default="auto",
                      help="Optuna's sampler: tpe (looks wide) or cmaes (CMA-ES from the "
                      "mission's own gains in small steps: refines them, or a TPE study with "
                      "--study); auto (default): cmaes for a mission on `gains: auto` (the "
                      "designed gains are close to the best already), tpe otherwise")
    tune.set_defaults(func=cmd_tune)
    ap.epilog += " Guide: README.md; real vehicles: docs/first-flight.md."
    for name, parser in sub.choices.items():
        parser.epilog = f"Guide: {GUIDES[name]}" if name in GUIDES else parser.epilog
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except SystemExit as exc:  # a command's own exit code (e.g. 2 for a bad mission file)
        return exc.code
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
