"""`sitl-plant`: the MAVLink-speaking plant that stands in for PX4 SITL, and its control client.

    sitl-plant [run] [--mission M.yaml | --vehicles N] [options]   serve in real time
    sitl-plant poke --body load --impulse X,Y,Z                     impulse, N s (world ENU)
    sitl-plant wind --velocity X,Y,Z                                steady wind, m/s
    sitl-plant truth                                                true state as JSON
    sitl-plant status                                               counters, slip, CPU
    sitl-plant occlude --body NAME [--duration S]                   hide a body from mocap
    sitl-plant silence --vehicle NAME --duration S                  its radio dead for S
    sitl-plant stop                                                 stop a running plant

Vehicle i (sysid i + 1) binds 127.0.0.1:14580+i and sends to 127.0.0.1:14540+i, so an
application connects with udpin://0.0.0.0:14540+i exactly as to PX4 SITL. Logs go to stderr.

Exit codes of `run`: 0 stopped, 1 the model's state went non-finite, 2 bad input (a port in
use, a truth log that cannot be opened), 5 ran, but the truth log stopped on the way (a full or
failing disk: the line "truth log stopped at plant t=...s: <reason>; N records lost").
With --px4 DIR the plant is real PX4 SITL's simulator instead (docs/px4-sitl.md): it starts
one PX4 per vehicle from the build folder DIR and PX4 itself is the vehicle on those ports.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import signal
import sys
from dataclasses import replace
from typing import Optional, Sequence

log = logging.getLogger("sitl_plant")
EXIT_LOG_INCOMPLETE = 5  # as offboard's: ran, but the (truth) log is incomplete

_CLIENT_CMDS = ("poke", "wind", "truth", "status", "occlude", "silence", "stop")
_VECTOR_OPTS = ("--impulse", "--velocity")


def main(argv: Optional[Sequence[str]] = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    argv = _glue_negative_vectors(argv)
    if argv and argv[0] in _CLIENT_CMDS:
        return _client(argv)
    if argv and argv[0] == "run":
        argv = argv[1:]
    return _run(argv)


# ------------------------------------------------------------------------------------ run
def _run_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="sitl-plant", description="Real-time quadrotor + cable-suspended load plant "
        "speaking MAVLink 2 like PX4 SITL (one endpoint per vehicle) and streaming mocap "
        "frames: Vicon UDP Object Stream, or OptiTrack NatNet as Motive does (--mocap "
        "natnet). Subcommands for a running plant: " + ", ".join(_CLIENT_CMDS)
        + " (sitl-plant CMD --help).",
        epilog="Exit codes: 0 stopped cleanly, 1 the model went non-finite, 2 bad arguments or "
        "mission, or a port it needs is in use (one line names the port and the flag or "
        "mission field that sets it; nothing is left running).")
    src = ap.add_mutually_exclusive_group()
    src.add_argument("--mission", metavar="YAML", help="mission file: vehicles, cable lengths, "
                     "mocap names, connections, sim: section")
    src.add_argument("--vehicles", type=int, metavar="N",
                     help="N vehicles (1..8) with the paper's defaults (default 1)")
    net = ap.add_argument_group("MAVLink endpoints")
    net.add_argument("--bind-host", default="127.0.0.1", help="vehicle sockets bind here")
    net.add_argument("--local-base-port", type=int, default=None,
                     help="vehicle i binds this + i (default 14580; 0 = any free port)")
    net.add_argument("--remote-host", default="127.0.0.1", help="telemetry goes to this host")
    net.add_argument("--remote-base-port", type=int, default=None,
                     help="vehicle i sends to this + i (default 14540, or the mission's "
                     "udpin:// ports)")
    net.add_argument("--no-px4-arming-checks", action="store_true",
                     help="arm and switch to OFFBOARD without vision fused, in Hold too (the "
                     "old stand-in; real PX4 without GPS refuses both)")
    net.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                     help="PX4 parameter for every vehicle, e.g. EKF2_EV_CTRL=1 (repeatable)")
    mc = ap.add_argument_group("mocap stream (Vicon Tracker UDP Object Stream, or NatNet)")
    mc.add_argument("--no-mocap", action="store_true", help="do not stream mocap")
    mc.add_argument("--mocap", choices=("vicon", "natnet"), default=None,
                    help="vicon: UDP Object Stream datagrams to --mocap-host:--mocap-port; "
                    "natnet: a Motive-like NatNet server (the mission's mocap.source; default "
                    "vicon)")
    mc.add_argument("--mocap-host", default=None,
                    help="Vicon: destination host (127.0.0.1); NatNet: the multicast group "
                    "(239.255.42.99)")
    mc.add_argument("--mocap-port", type=int, default=None,
                    help="Vicon: destination port (51001); NatNet: the data port (1511)")
    mc.add_argument("--mocap-rate", type=float, default=None, metavar="HZ",
                    help="frames per second (50; up to 500)")
    mc.add_argument("--mocap-noise-m", type=float, default=None,
                    help="position noise standard deviation, m (0)")
    mc.add_argument("--mocap-noise-rad", type=float, default=0.0,
                    help="angle noise standard deviation, rad (0)")
    mc.add_argument("--mocap-latency-s", type=float, default=None, help="latency, s (0)")
    mc.add_argument("--mocap-drop", type=float, default=None, metavar="P",
                    help="probability that a frame is dropped (0)")
    mc.add_argument("--occlude", action="append", default=[], metavar="BODY[:START[:END]]",
                    help="hide BODY (mocap name) from START to END s of plant time (repeatable)")
    mc.add_argument("--mocap-seed", type=int, default=None, help="noise/drop seed")
    nat = ap.add_argument_group("NatNet server (--mocap natnet)")
    nat.add_argument("--natnet-command-port", type=int, default=None,
                     help="command port the server binds on 127.0.0.1 (1510; 0 = any free port)")
    nat.add_argument("--natnet-unicast", action="store_true", default=None,
                     help="unicast: frames go to each client that connected (default: "
                     "multicast, or the mission's mocap.natnet.multicast)")
    nat.add_argument("--up-axis", choices=("y", "z"), default=None,
                     help="Motive's up axis setting (y, Motive's default, or the mission's "
                     "mocap.up_axis)")
    nat.add_argument("--natnet-version", default="4.1", metavar="X.Y",
                     help="NatNet protocol announced and spoken (4.1 as Motive 3.1; 3.0..4.2)")
    px4 = ap.add_argument_group("PX4 SITL in the loop (docs/px4-sitl.md)")
    px4.add_argument("--px4", metavar="DIR", default=None,
                     help="be the simulator of real PX4 SITL: start one PX4 per vehicle from "
                     "this build folder (bin/px4, etc/, as PX4's build/px4_sitl_default); PX4 "
                     "none_iris (1.5 kg) flies each vehicle and the app talks to PX4")
    px4.add_argument("--px4-instance-base", type=int, default=0, metavar="N",
                     help="vehicle i is PX4 instance N+i (ports 4560+, 14540+, 14580+ follow; "
                     "default 0)")
    px4.add_argument("--px4-workdir", default=None, metavar="DIR",
                     help="per-vehicle PX4 folders DIR/<vehicle> (console px4.log, ULogs in "
                     "log/); default beside --truth-log (<name>.px4/), else a new temp folder")
    px4.add_argument("--px4-private-tmp", choices=("auto", "yes", "no"), default="auto",
                     help="run PX4 under its own /tmp so its machine-wide instance lock cannot "
                     "collide with another run (needs root; auto: when root)")
    px4.add_argument("--px4-gps", action="store_true",
                     help="simulate a GPS (HIL_GPS 10 Hz) and keep PX4's GPS parameters "
                     "(default: none, as in a mocap lab)")
    px4.add_argument("--px4-mag", action="store_true",
                     help="let PX4 fuse the (always simulated, noisy) magnetometer "
                     "(default: SYS_HAS_MAG 0, EKF2_MAG_TYPE 5: yaw from the mocap)")
    px4.add_argument("--px4-param", action="append", default=[], metavar="NAME=VALUE",
                     help="PX4 parameter set at PX4's start over the plant's own (repeatable)")
    run = ap.add_argument_group("run")
    run.add_argument("--control-port", type=int, default=14600,
                     help="localhost control port (14600; 0 = any free port)")
    run.add_argument("--truth-log", default=None, metavar="PATH",
                     help="write the true state to this MCAP file (topic /truth)")
    run.add_argument("--truth-rate", type=float, default=50.0, metavar="HZ",
                     help="true-state log rate (50)")
    run.add_argument("--start", choices=("on_ground", "hovering"), default=None,
                     help="start condition (mission's sim.start; default on_ground); hovering "
                     "starts armed in AUTO.LOITER with the load at rest")
    run.add_argument("--load-position", default=None, metavar="X,Y,Z",
                     help="load start position, m (hovering default 0,0,1)")
    run.add_argument("--disturbance-clock", choices=("offboard", "plant"), default="offboard",
                     help="sim disturbance times count from the moment every vehicle is armed "
                     "in OFFBOARD (default) or from the plant's start")
    run.add_argument("--tick", type=float, default=0.002, metavar="S", help="loop period (0.002)")
    run.add_argument("--duration", type=float, default=None, metavar="S",
                     help="stop by itself after S seconds")
    run.add_argument("--status-interval", type=float, default=10.0, metavar="S",
                     help="status line period on stderr (10; 0 = never)")
    run.add_argument("--realtime", action="store_true",
                     help="ask for real-time scheduling (SCHED_FIFO, else nice -10; with --px4 PX4 runs at nice -10) so a busy "
                     "machine delays ticks less; needs root or CAP_SYS_NICE")
    run.add_argument("--ready-file", default=None, metavar="PATH",
                     help="write the bound addresses as JSON here once serving")
    run.add_argument("--log-level", default="INFO",
                     choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    return ap


def _run(argv: list[str]) -> int:
    args = _run_parser().parse_args(argv)
    _setup_logging(args.log_level)
    # Imports here, not at the top: the client subcommands stay fast.
    from sitl_plant.control_port import parse_vector
    from sitl_plant.mavlink_protocol import ProtocolConfig, ParamStore
    from sitl_plant.mocap_stream import MocapConfig, Occlusion
    from sitl_plant.natnet_stream import NatNetConfig
    from sitl_plant.plant_setup import mission_setup, paper_setup
    from sitl_plant.server import PlantPortError, PlantServer, ServerConfig

    try:
        if args.mission:
            setup = mission_setup(_load_mission(args.mission), args.mission)
        else:
            setup = paper_setup(args.vehicles if args.vehicles is not None else 1)
        if args.start is not None:
            setup = replace(setup, start=args.start)
        if args.load_position is not None:
            setup = replace(setup, load_position_m=parse_vector(args.load_position))
        elif setup.start == "hovering" and setup.load_position_m[2] <= 0.0:
            setup = replace(setup, load_position_m=(setup.load_position_m[0],
                                                    setup.load_position_m[1], 1.0))
        if args.remote_base_port is not None:
            setup = replace(setup, remote_ports=())
        if args.local_base_port is not None:
            setup = replace(setup, local_ports=())
        params = {}
        for item in args.param:
            name, sep, value = item.partition("=")
            if not sep:
                raise ValueError(f"--param wants NAME=VALUE, got {item!r}")
            params[name.strip().upper()] = float(value)
        ParamStore(params)  # validate names and ranges now, with a clear message
        mocap = None
        source = _first(args.mocap, setup.mocap_source, "vicon")
        if not args.no_mocap:
            occl = tuple(_occlusion(o, Occlusion) for o in args.occlude)
            common = dict(
                rate_hz=_first(args.mocap_rate, setup.mocap_rate_hz, 50.0),
                noise_position_m=_first(args.mocap_noise_m, setup.mocap_noise_m, 0.0),
                noise_angle_rad=args.mocap_noise_rad,
                latency_s=_first(args.mocap_latency_s, setup.mocap_latency_s, 0.0),
                drop_probability=_first(args.mocap_drop, setup.mocap_dropout, 0.0),
                occlusions=occl,
                seed=_first(args.mocap_seed, setup.params.seed, 0))
            if source == "natnet":
                mocap = NatNetConfig(
                    host=_first(args.mocap_host, setup.natnet_multicast_group, "239.255.42.99"),
                    port=_first(args.mocap_port, setup.natnet_data_port, 1511),
                    command_port=_first(args.natnet_command_port, setup.natnet_command_port,
                                        1510),
                    multicast=False if args.natnet_unicast else
                    _first(setup.natnet_multicast, True),
                    up_axis=_first(args.up_axis, setup.mocap_up_axis
                                   if setup.mocap_source == "natnet" else None, "y"),
                    protocol_version=_version(args.natnet_version), **common)
            else:
                mocap = MocapConfig(
                    host=_first(args.mocap_host, setup.mocap_host, "127.0.0.1"),
                    port=_first(args.mocap_port, setup.mocap_port, 51001), **common)
        if args.px4:
            from sitl_plant.px4_airframe import NONE_IRIS

            for v in setup.params.vehicles:  # each vehicle's rotors sized for it, or a clear error
                NONE_IRIS.for_vehicle(v.mass_kg, v.hover_thrust, setup.params.gravity_m_s2)
        config = ServerConfig(
            tick_s=args.tick, bind_host=args.bind_host,
            local_base_port=_first(args.local_base_port, None, 14580),
            remote_host=args.remote_host,
            remote_base_port=_first(args.remote_base_port, None, 14540),
            control_port=args.control_port, mocap=mocap,
            truth_log_path=_first(args.truth_log, setup.truth_log_path, None),
            truth_log_rate_hz=args.truth_rate, status_interval_s=args.status_interval,
            duration_s=args.duration, disturbance_clock=args.disturbance_clock,
            realtime=args.realtime, protocol=ProtocolConfig(
                params=params, px4_arming_checks=not args.no_px4_arming_checks))
        if args.px4:
            server = _px4_bridge(args, setup, config)
        else:
            server = PlantServer(setup, config)
    except PlantPortError as exc:  # one line: the port, what sets it, who may hold it
        log.error("%s", exc)
        return 2
    except OSError as exc:
        log.error("cannot start the plant: %s", exc)
        return 2
    except Exception as exc:  # mission errors, bad values: one clear message, no traceback
        log.error("%s", exc)
        return 2

    def on_signal(signum, _frame):
        server.exit_reason = f"signal {signal.Signals(signum).name}"
        server.stop()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    addr = server.addresses
    for v in addr["vehicles"] if not args.px4 else ():
        log.info("vehicle %d (%s): udp %s:%d -> %s:%d (connect with udpin://0.0.0.0:%d)",
                 v["sysid"], v["name"], *v["local"], *v["remote"], v["remote"][1])
    for v in addr["vehicles"] if args.px4 else ():
        log.info("vehicle %d (%s): PX4 instance %d, simulator tcp %d; PX4 sends to udp %d "
                 "(connect with udpin://0.0.0.0:%d), binds %d; console %s", v["sysid"],
                 v["name"], v["instance"], v["simulator_port"], v["px4_sends_to"][1],
                 v["px4_sends_to"][1], v["px4_binds"][1], v["console"])
    if addr.get("natnet"):
        nat = addr["natnet"]
        log.info("mocap: NatNet server, commands on %s:%d, frames %s at %g Hz, %s up (%s)",
                 *nat["command"], f"to multicast {nat['data'][0]}:{nat['data'][1]}"
                 if nat["multicast"] else "unicast to each client", config.mocap.rate_hz,
                 nat["up_axis"].upper(), ", ".join(setup.vehicle_mocap_names +
                                                   (setup.load_mocap_name,)))
    elif addr["mocap"]:
        log.info("mocap: Vicon UDP Object Stream -> %s:%d at %g Hz (%s)", *addr["mocap"],
                 config.mocap.rate_hz, ", ".join(setup.vehicle_mocap_names +
                                                 (setup.load_mocap_name,)))
    log.info("control port: 127.0.0.1:%d", addr["control_port"])
    if args.ready_file:
        # write then rename: a reader polling for the file never sees half of it
        tmp = f"{args.ready_file}.tmp{os.getpid()}"
        with open(tmp, "w") as f:
            json.dump(addr, f)
        os.replace(tmp, args.ready_file)
    log.info("sitl-plant ready")
    if args.px4:
        from sitl_plant.px4_process import Px4StartError

        try:
            summary = server.run()
        except Px4StartError as exc:
            log.error("%s", exc)
            return 2
        if summary["plant"]["nonfinite_states"] or server.exit_reason.startswith("PX4"):
            return 1
        return EXIT_LOG_INCOMPLETE if server.truth_log_incomplete else 0
    summary = server.run()
    if summary["plant"]["nonfinite_states"]:
        return 1
    return EXIT_LOG_INCOMPLETE if server.truth_log_incomplete else 0


def _px4_bridge(args, setup, config):
    """The plant as PX4 SITL's simulator (sitl_plant.px4_bridge) from the --px4 options."""
    from sitl_plant.px4_bridge import Px4Bridge, Px4Config
    from sitl_plant.px4_process import private_tmp_available

    extra = {}
    for item in args.px4_param:
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise ValueError(f"--px4-param wants NAME=VALUE, got {item!r}")
        extra[name.strip().upper()] = float(value) if "." in value else int(value)
    private = args.px4_private_tmp == "yes" or (args.px4_private_tmp == "auto"
                                                and private_tmp_available())
    if args.px4_private_tmp == "yes" and not private_tmp_available():
        raise ValueError("--px4-private-tmp yes needs root and unshare")
    px4 = Px4Config(px4_dir=args.px4, instance_base=args.px4_instance_base,
                    workdir=args.px4_workdir, private_tmp=private, gps=args.px4_gps,
                    mag=args.px4_mag, params=extra)
    return Px4Bridge(setup, config, px4)


def _load_mission(path: str):
    try:
        from offboard.mission.loader import load_mission
    except ImportError as exc:  # the loader is another module's; say what is missing
        raise RuntimeError(f"--mission needs offboard.mission.loader.load_mission ({exc})") from exc
    return load_mission(path)


def _version(text: str) -> tuple[int, int, int, int]:
    try:
        parts = tuple(int(p) for p in text.split("."))
    except ValueError:
        raise ValueError(f"--natnet-version wants X.Y, got {text!r}") from None
    return (parts + (0, 0, 0, 0))[:4]  # type: ignore[return-value]


def _occlusion(text: str, cls):
    name, *times = text.split(":")
    start = float(times[0]) if len(times) >= 1 and times[0] else 0.0
    end = float(times[1]) if len(times) >= 2 and times[1] else math.inf
    return cls(name, start, end)


def _first(*values):
    for v in values:
        if v is not None:
            return v
    return None


# ------------------------------------------------------------------------------------ client
def _client_parser(cmd: str) -> argparse.ArgumentParser:
    """The parser of one client subcommand (also what tests/test_docs.py checks docs against)."""
    ap = argparse.ArgumentParser(prog=f"sitl-plant {cmd}")
    ap.add_argument("--control-port", type=int, default=14600, help="plant's control port")
    ap.add_argument("--timeout", type=float, default=2.0, help="seconds to wait for an answer")
    if cmd == "poke":
        ap.add_argument("--body", default="load", help="load, a vehicle name or index")
        ap.add_argument("--impulse", required=True, metavar="X,Y,Z",
                        help="impulse, N s, world ENU (0.02,0,0 swings the 22 g load ~15 deg)")
    elif cmd == "wind":
        ap.add_argument("--velocity", required=True, metavar="X,Y,Z", help="steady wind, m/s")
    elif cmd == "occlude":
        ap.add_argument("--body", required=True, help="mocap body or vehicle name, or load")
        ap.add_argument("--duration", type=float, default=None, help="seconds (forever)")
    elif cmd == "silence":
        ap.add_argument("--vehicle", required=True, help="vehicle name or index")
        ap.add_argument("--duration", type=float, required=True,
                        help="seconds without any MAVLink output from it (a dead radio)")
    elif cmd == "status":
        ap.add_argument("--reset-slip", action="store_true",
                        help="restart the slip and CPU statistics after answering")
    return ap


def _client(argv: list[str]) -> int:
    cmd, rest = argv[0], argv[1:]
    args = _client_parser(cmd).parse_args(rest)
    from sitl_plant.control_port import parse_vector, request

    try:
        if cmd == "poke":
            req = {"cmd": "poke", "body": _body(args.body),
                   "impulse_n_s": list(parse_vector(args.impulse))}
        elif cmd == "wind":
            req = {"cmd": "wind", "velocity_m_s": list(parse_vector(args.velocity))}
        elif cmd == "occlude":
            req = {"cmd": "occlude", "body": args.body}
            if args.duration is not None:
                req["duration_s"] = args.duration
        elif cmd == "silence":
            req = {"cmd": "silence", "vehicle": _body(args.vehicle), "duration_s": args.duration}
        elif cmd == "status":
            req = {"cmd": "status", "reset_slip": bool(args.reset_slip)}
        else:
            req = {"cmd": cmd}
    except ValueError as exc:
        print(f"sitl-plant {cmd}: {exc}", file=sys.stderr)
        return 2
    idempotent = cmd in ("truth", "status")
    try:
        reply = request(req, port=args.control_port, timeout_s=args.timeout,
                        retries=2 if idempotent else 0)
    except TimeoutError as exc:
        print(f"sitl-plant {cmd}: {exc}", file=sys.stderr)
        return 1
    print(json.dumps(reply, indent=None if cmd in ("poke", "wind", "stop", "occlude", "silence")
                     else 2))
    return 0 if reply.get("ok") else 1


def _body(text: str):
    return int(text) if text.isdigit() else text


def _glue_negative_vectors(argv: list[str]) -> list[str]:
    """`--impulse -0.1,0,0` -> `--impulse=-0.1,0,0` (argparse takes -0.1,... for an option)."""
    out = []
    i = 0
    while i < len(argv):
        a = argv[i]
        if a in _VECTOR_OPTS + ("--load-position",) and i + 1 < len(argv) and \
                argv[i + 1].startswith("-"):
            out.append(f"{a}={argv[i + 1]}")
            i += 2
            continue
        out.append(a)
        i += 1
    return out


def _setup_logging(level: str) -> None:
    logging.basicConfig(level=getattr(logging, level), stream=sys.stderr,
                        format="%(asctime)s.%(msecs)03d %(levelname)s %(name)s: %(message)s",
                        datefmt="%H:%M:%S")


if __name__ == "__main__":
    sys.exit(main())
