"""Cross-field checks of a mission: counts, names, geometry, timing, limits.

`analyse(mission)` runs when a `Mission` is built; it returns the static timeline (when each
task starts and where it leaves the load) and every problem found, each with its data path.
"""

from __future__ import annotations

import ipaddress
import math
from dataclasses import dataclass


from offboard.mission.yaml_lines import Path, show_value
from offboard.mission.fields import (GRAVITY_M_S2, PEAK_SPEED_FACTOR, POSITION_JUMP_TOLERANCE_M,
                                     _NET_URL_RE)
from offboard.mission.tasks import CircleTask, HoldTask, LandTask, TakeoffTask, WaypointTask
from offboard.mission.truth import MIN_INNER_LOOP_DAMPING
from sitl_plant.autopilot import AutopilotGains, attitude_p_for, inner_loop_damping
from sitl_plant.model import VehicleParams



@dataclass(frozen=True)
class TaskTiming:
    """What the loader knows statically about one task.

    Positions are the load's; a component is None where it depends on the flight (e.g. x, y
    after a takeoff from wherever the vehicles stood). Times are None once any earlier
    duration is unknown.
    """

    index: int
    kind: str
    start_s: float | None
    duration_s: float | None
    start_position_m: tuple[float | None, float | None, float | None]
    end_position_m: tuple[float | None, float | None, float | None]


# --------------------------------------------------------------------------------------------
# Cross-field analysis
# --------------------------------------------------------------------------------------------


def _hover_offsets(m) -> tuple[tuple[float, float, float], ...]:
    n = len(m.vehicles)
    lengths = m.load.cable_lengths_m
    if n == 1:
        return ((0.0, 0.0, float(lengths[0])),)
    alpha = math.radians(m.load.formation_half_angle_deg)
    out = []
    for i, length in enumerate(lengths[:n]):
        azimuth = math.radians(m.load.formation_axis_deg) + 2.0 * math.pi * i / n
        horizontal = length * math.sin(alpha)
        out.append((horizontal * math.cos(azimuth), horizontal * math.sin(azimuth),
                    length * math.cos(alpha)))
    return tuple(out)


def _link_key(url: str) -> tuple[str, ...]:
    # Two listeners on one port would share one link: each would fuse the other's mocap.
    match = _NET_URL_RE.match(url)
    if match and match.group(1).endswith("in"):
        return (match.group(1)[:3], match.group(3))
    return (url,)


def _fmt_pos(pos) -> str:
    return "(" + ", ".join("?" if c is None else f"{c:g}" for c in pos) + ")"


def _circle_entry(problem, here: Path, pos, previous: str, task: CircleTask, n: int,
                  axis_rad: float) -> float | None:
    """Check the load is on the circle where it starts; return the start phase (None: unknown).

    Mirrors the runner: one vehicle starts at the load's own azimuth; a formation needs the
    load at an azimuth where it is radial (axis + k 2 pi / n), else the runner would insert
    an entry move.
    """
    r, h = task.radius_m, task.height_m
    cx, cy = task.centre_m
    tol = POSITION_JUMP_TOLERANCE_M
    if pos[2] is not None and abs(pos[2] - h) > tol:
        problem(here + ("height_m",), f"the load is at z = {pos[2]:g} after {previous}, not at "
                                      f"the circle's height_m: add a waypoint first")
        return None
    if pos[0] is None or pos[1] is None:
        return None
    dx, dy = pos[0] - cx, pos[1] - cy
    if abs(math.hypot(dx, dy) - r) > tol:
        problem(here + ("centre_m",),
                f"the load starts {math.hypot(dx, dy):.2f} m from centre_m, not on the circle "
                f"(radius_m {r:g}); it is at {_fmt_pos(pos)} after {previous}: add a waypoint "
                f"to a point of the circle, e.g. [{cx + r:g}, {cy:g}, {h:g}]")
        return None
    phase = math.atan2(dy, dx)
    if n >= 2:
        sym = 2.0 * math.pi / n
        k = round((phase - axis_rad) / sym)
        radial = axis_rad + k * sym
        if abs(phase - radial) * r > tol:
            x, y = cx + r * math.cos(axis_rad), cy + r * math.sin(axis_rad)
            problem(here + ("centre_m",),
                    f"the formation must be radial where the circle starts: the load at an "
                    f"azimuth of formation_axis_deg + k {360 / n:g} deg from centre_m, e.g. "
                    f"[{x:.3g}, {y:.3g}, {h:g}]; it is at {math.degrees(phase):.1f} deg")
            return None
        phase = radial
    return phase


VERTICAL_PAUSE_S = 0.5  # the pause inside take-off and land (offboard.core.trajectories)
MAX_VERTICAL_ACCEL_M_S2 = 4.0  # the controller's vertical limit (control.VehicleLimits)


def _analyse(m) -> tuple[tuple[TaskTiming, ...], list[tuple[Path, str]]]:
    """All cross-field checks; returns the static timeline and (path, message) problems."""
    problems: list[tuple[Path, str]] = []

    def problem(loc: Path, message: str) -> None:
        problems.append((loc, message))

    n = len(m.vehicles)
    load = m.load

    # --- names, bodies, links -------------------------------------------------------------
    names: dict[str, int] = {}
    bodies: dict[str, str] = {}
    links: dict[tuple[str, ...], int] = {}
    for i, v in enumerate(m.vehicles):
        here = ("vehicles", i)
        if v.name == "load":
            problem(here + ("name",), "'load' is reserved for the load (sim.disturbances[].body)")
        elif v.name in names:
            problem(here + ("name",), f"duplicate vehicle name {v.name!r} "
                                      f"(also vehicles[{names[v.name]}])")
        names.setdefault(v.name, i)
        if v.mocap_body in bodies:
            problem(here + ("mocap_body",), f"duplicate mocap body {v.mocap_body!r} "
                                            f"(also {bodies[v.mocap_body]})")
        bodies.setdefault(v.mocap_body, f"vehicles[{i}]")
        key = _link_key(v.connection)
        if key in links:
            problem(here + ("connection",), f"expected one link per vehicle, got the same as "
                                            f"vehicles[{links[key]}] ({v.connection})")
        links.setdefault(key, i)
    if load.mocap_body in bodies:
        problem(("load", "mocap_body"), f"duplicate mocap body {load.mocap_body!r} "
                                        f"(also {bodies[load.mocap_body]})")

    # --- load geometry ----------------------------------------------------------------------
    geometry_ok = len(load.cable_lengths_m) == n
    if not geometry_ok:
        problem(("load", "cable_lengths_m"), f"expected {n} cable length(s), one per vehicle, "
                                             f"got {len(load.cable_lengths_m)}")
    if n == 1:
        for name in ("formation_half_angle_deg", "formation_axis_deg"):
            if name in load.model_fields_set:
                problem(("load", name), "only used with two or more vehicles: remove it")
    alpha = math.radians(load.formation_half_angle_deg) if n >= 2 else 0.0
    l_max = max(load.cable_lengths_m)

    # --- thrust ---------------------------------------------------------------------------
    for i, v in enumerate(m.vehicles):
        lim = v.limits
        here = ("vehicles", i)
        if lim.thrust_min >= lim.thrust_max:
            problem(here + ("limits", "thrust_max"),
                    f"expected a value > limits.thrust_min ({lim.thrust_min:g}), "
                    f"got {lim.thrust_max:g}")
            continue
        if not lim.thrust_min < v.hover_thrust < lim.thrust_max:
            problem(here + ("hover_thrust",),
                    f"expected a value between limits.thrust_min ({lim.thrust_min:g}) and "
                    f"limits.thrust_max ({lim.thrust_max:g}), got {v.hover_thrust:g}")
            continue
        # Hover with an equal share of the load: the cable pulls m_L g / n down and
        # m_L g tan(alpha) / n sideways (PX4 hover scaling, linear near hover).
        share = load.mass_kg / n
        needed = v.hover_thrust * math.hypot(v.mass_kg + share, share * math.tan(alpha)) / v.mass_kg
        if needed > lim.thrust_max:
            problem(("load", "mass_kg"),
                    f"vehicles[{i}] would need thrust {needed:.2f} to hover with its share of "
                    f"the load, above its limits.thrust_max ({lim.thrust_max:g})")

    # --- control, mocap ---------------------------------------------------------------------
    fence_min, fence_max = m.control.geofence.min_m, m.control.geofence.max_m
    fence_ok = True
    for axis, label in enumerate("xyz"):
        if fence_min[axis] >= fence_max[axis]:
            fence_ok = False
            problem(("control", "geofence", "max_m"),
                    f"expected {label} above min_m's ({fence_min[axis]:g}), "
                    f"got {fence_max[axis]:g}")
    if m.mocap.stale_after_s <= 1.0 / m.mocap.rate_hz:
        problem(("mocap", "stale_after_s"),
                f"expected more than one frame (1/rate_hz = {1.0 / m.mocap.rate_hz:.3g} s), "
                f"got {m.mocap.stale_after_s:g}")
    if m.mocap.source == "vicon" and m.mocap.up_axis == "y":
        problem(("mocap", "up_axis"), "expected z (or nothing) for source vicon: Vicon's world "
                "is z up; y is for OptiTrack's natnet, got y")
    if m.mocap.source == "natnet":
        group = ipaddress.ip_address(m.mocap.natnet.multicast_group)
        if m.mocap.natnet.multicast and (group.version != 4 or not group.is_multicast):
            problem(("mocap", "natnet", "multicast_group"),
                    f"expected an IPv4 multicast address (224.0.0.0/4), got {group}")
    sim_rate = m.sim.mocap.rate_hz if m.sim.mocap.rate_hz is not None else m.mocap.rate_hz
    if m.mocap.stale_after_s <= 1.0 / sim_rate and m.sim.mocap.rate_hz is not None:
        problem(("sim", "mocap", "rate_hz"),
                f"expected a rate above 1/mocap.stale_after_s "
                f"({1.0 / m.mocap.stale_after_s:.3g} Hz), got {sim_rate:g}")

    max_speed = min(v.limits.max_speed_m_s for v in m.vehicles)
    tilt_max_deg = min(v.limits.tilt_max_deg for v in m.vehicles)
    offsets = _hover_offsets(m) if geometry_ok else ()

    def fence(loc: Path, pos, what: str) -> None:
        """Load at pos and the vehicles at their hover offsets inside the geofence."""
        if not fence_ok:
            return
        points = [("the load", (0.0, 0.0, 0.0))]
        points += [(f"vehicles[{i}]", off) for i, off in enumerate(offsets)]
        for who, off in points:
            for axis, label in enumerate("xyz"):
                if pos[axis] is None:
                    continue
                c = pos[axis] + off[axis]
                if not fence_min[axis] - 1e-9 <= c <= fence_max[axis] + 1e-9:
                    problem(loc, f"{what} puts {who} at {label} = {c:.2f} m, outside "
                                 f"control.geofence [{fence_min[axis]:g}, {fence_max[axis]:g}]")
                    return

    # --- sim start --------------------------------------------------------------------------
    sim = m.sim
    airborne = sim.start == "hovering"
    pos: tuple[float | None, float | None, float | None] = (None, None, None)
    if airborne:
        if sim.start_position_m is None:
            problem(("sim", "start"), "hovering needs sim.start_position_m (the load's position)")
        else:
            pos = tuple(float(c) for c in sim.start_position_m)
            if pos[2] < 0.2:
                problem(("sim", "start_position_m"),
                        f"expected the hovering load at z >= 0.2, got {pos[2]:g}")
            fence(("sim", "start_position_m"), pos, "the start position")
    else:
        if sim.start_position_m is not None and sim.start_position_m[2] != 0:
            problem(("sim", "start_position_m"),
                    f"expected z = 0 on_ground (the load rests on the floor), "
                    f"got {sim.start_position_m[2]:g}")
        if sim.initial_swing_deg > 0:
            problem(("sim", "initial_swing_deg"),
                    "needs sim.start: hovering (on_ground the load rests on the floor)")
    if sim.initial_swing_deg >= m.control.swing_limit_deg:
        problem(("sim", "initial_swing_deg"),
                f"expected less than control.swing_limit_deg ({m.control.swing_limit_deg:g}), "
                f"got {sim.initial_swing_deg:g}")

    # --- tasks ------------------------------------------------------------------------------
    timeline: list[TaskTiming] = []
    t_now: float | None = 0.0
    task_names: dict[str, int] = {}
    previous = "the start"

    def jump_check(loc: Path, target, what: str) -> None:
        known = [(a, b) for a, b in zip(pos, target) if a is not None]
        if not known:
            return
        gap = math.sqrt(sum((a - b) ** 2 for a, b in known))
        if gap > POSITION_JUMP_TOLERANCE_M:
            problem(loc, f"{what} is {gap:.2f} m from where {previous} leaves the load "
                         f"{_fmt_pos(pos)}: move it there with a waypoint first "
                         f"(profile step for a deliberate jump)")

    def vertical_check(loc: Path, duration_s: float, load_height_m: float, what: str) -> None:
        # Take-off and land move the load reference in two quintic segments (vehicles to the
        # taut cable, then the load) split by a 0.5 s pause (offboard.core.trajectories._Vertical);
        # a quintic over d metres in T seconds peaks at 10/sqrt(3) d / T^2. Above the
        # controller's vertical limit the cable geometry nears free fall and cannot be flown.
        n_veh = len(m.vehicles)
        alpha = math.radians(load.formation_half_angle_deg) if n_veh > 1 else 0.0
        d_a = min(load.cable_lengths_m) * math.cos(alpha)
        d_b = max(load_height_m, 1e-3)
        total = d_a + d_b
        need = VERTICAL_PAUSE_S + total * math.sqrt(10.0 / math.sqrt(3.0) / (
            MAX_VERTICAL_ACCEL_M_S2 * min(d_a, d_b)))
        if duration_s < need:
            problem(loc, f"expected at least {need:.1f} s: {what} {total:.2f} m in "
                         f"{duration_s:g} s asks more than {MAX_VERTICAL_ACCEL_M_S2:g} m/s^2 "
                         f"of vertical acceleration")

    for i, task in enumerate(m.tasks):
        here: Path = ("tasks", i)
        if task.name is not None:
            if task.name in task_names:
                problem(here + ("name",), f"duplicate task name {task.name!r} "
                                          f"(also tasks[{task_names[task.name]}])")
            task_names.setdefault(task.name, i)

        if task.kind == "takeoff":
            if airborne:
                problem(here + ("kind",), "a takeoff needs the vehicles on the ground "
                                          "(at the start, or after a land)")
        elif not airborne:
            problem(here + ("kind",), f"a {task.kind} needs the vehicles in the air: "
                                      f"take off first")
            airborne = True  # one report, not one per following task

        start = pos
        duration: float | None = None
        end = pos

        if isinstance(task, TakeoffTask):
            duration = task.duration_s
            end = (pos[0], pos[1], task.height_m)
            climb_m = task.height_m + l_max
            if climb_m / task.duration_s > max_speed:
                problem(here + ("duration_s",),
                        f"climbing {climb_m:.2f} m in {task.duration_s:g} s exceeds "
                        f"limits.max_speed_m_s ({max_speed:g})")
            fence(here + ("height_m",), end, "height_m")
            vertical_check(here + ("duration_s",), task.duration_s, task.height_m, "climbing")
            airborne = True

        elif isinstance(task, HoldTask):
            duration = task.duration_s
            if task.position_m is not None:
                target = tuple(float(c) for c in task.position_m)
                jump_check(here + ("position_m",), target, "position_m")
                fence(here + ("position_m",), target, "position_m")
                end = target

        elif isinstance(task, WaypointTask):
            target = tuple(float(c) for c in task.to_m)
            fence(here + ("to_m",), target, "to_m")
            distance = (math.dist(pos, target) if all(c is not None for c in pos) else None)
            if task.profile == "step":
                for name in ("duration_s", "speed_m_s"):
                    if getattr(task, name) is not None:
                        problem(here + (name,), "a step waypoint has no move time: remove it "
                                                "(hold_s sets how long the task lasts)")
                if task.hold_s <= 0:
                    problem(here + ("hold_s",), "expected hold_s > 0 for a step waypoint "
                                                "(it is the task's duration), got 0")
                duration = task.hold_s
            else:
                factor = PEAK_SPEED_FACTOR[task.profile]
                move: float | None = None
                if task.duration_s is not None and task.speed_m_s is not None:
                    problem(here + ("speed_m_s",), "give duration_s or speed_m_s, not both")
                elif task.duration_s is None and task.speed_m_s is None:
                    problem(here, "expected duration_s (move time) or speed_m_s (peak speed)")
                elif task.duration_s is not None:
                    move = task.duration_s
                    if distance is not None and factor * distance / move > max_speed:
                        problem(here + ("duration_s",),
                                f"moving {distance:.2f} m in {move:g} s peaks at "
                                f"{factor * distance / move:.2f} m/s ({task.profile}), above "
                                f"limits.max_speed_m_s ({max_speed:g})")
                else:
                    if task.speed_m_s > max_speed:
                        problem(here + ("speed_m_s",),
                                f"expected at most limits.max_speed_m_s ({max_speed:g}), "
                                f"got {task.speed_m_s:g}")
                    if distance is not None:
                        move = factor * distance / task.speed_m_s
                duration = None if move is None else move + task.hold_s
            end = target

        elif isinstance(task, CircleTask):
            r, omega, h = task.radius_m, task.omega_rad_s, task.height_m
            cx, cy = task.centre_m
            phase0 = _circle_entry(problem, here, pos, previous, task, n,
                                   math.radians(load.formation_axis_deg))
            sweep = 2.0 * math.pi * task.revolutions
            if omega * task.spin_up_s > sweep:
                problem(here + ("spin_up_s",),
                        f"expected at most 2 pi revolutions / omega_rad_s = {sweep / omega:.3g} "
                        f"s (the ramps must fit in the turns), got {task.spin_up_s:g}")
            duration = sweep / omega + task.spin_up_s
            end = ((None, None, h) if phase0 is None else
                   (cx + r * math.cos(phase0 + sweep), cy + r * math.sin(phase0 + sweep), h))
            # Steady cable tilt of the circle (eqs. 19-23): beta = atan(r omega^2 / g).
            beta = math.atan(r * omega**2 / GRAVITY_M_S2)
            if n == 1:
                inner = r - l_max * math.sin(beta)
                outer = max(r, inner)
                if inner <= 0:
                    problem(here + ("radius_m",),
                            f"the vehicle's orbit r - L sin(beta) = {inner:.3f} m is not > 0 "
                            f"(beta = atan(r omega^2/g) = {math.degrees(beta):.1f} deg): "
                            f"increase radius_m or lower omega_rad_s")
            else:
                # vehicles[0] flies outside at r + L sin(alpha - beta) (eq. 21).
                outer = r + l_max * math.sin(alpha - beta)
                if alpha + beta >= math.pi / 2:
                    problem(here + ("omega_rad_s",),
                            f"the inner cable would tilt alpha + beta = "
                            f"{math.degrees(alpha + beta):.1f} deg >= 90 deg")
                else:
                    inner = r - l_max * math.sin(alpha + beta)
                    if inner <= 0:
                        problem(here + ("radius_m",),
                                f"the inner vehicle's orbit r - L sin(alpha + beta) = "
                                f"{inner:.3f} m is not > 0 (alpha {math.degrees(alpha):.1f} "
                                f"deg, beta {math.degrees(beta):.1f} deg): increase radius_m, "
                                f"lower omega_rad_s or formation_half_angle_deg")
            if math.degrees(beta) > tilt_max_deg:
                problem(here + ("omega_rad_s",),
                        f"the circle tilts the cables (and the vehicles) "
                        f"{math.degrees(beta):.1f} deg, above limits.tilt_max_deg "
                        f"({tilt_max_deg:g})")
            speed = max(r, outer) * omega
            if speed > max_speed:
                problem(here + ("omega_rad_s",),
                        f"the circle needs {speed:.2f} m/s, above limits.max_speed_m_s "
                        f"({max_speed:g})")
            if fence_ok:
                reach = max(r, outer)
                for axis, (c, label) in enumerate(((cx, "x"), (cy, "y"))):
                    if c - reach < fence_min[axis] or c + reach > fence_max[axis]:
                        problem(here + ("radius_m",),
                                f"the circle reaches {label} = {c - reach:.2f}..{c + reach:.2f} "
                                f"m, outside control.geofence [{fence_min[axis]:g}, "
                                f"{fence_max[axis]:g}]")
                        break
                fence(here + ("height_m",), (None, None, h), "height_m")

        elif isinstance(task, LandTask):
            duration = task.duration_s
            if pos[2] is not None:
                vertical_check(here + ("duration_s",), task.duration_s, pos[2], "landing")
            end = (pos[0], pos[1], 0.0)
            airborne = False

        last_switch = -1.0
        for j, switch in enumerate(task.switches):
            sloc = here + ("switches", j, "at_s")
            if switch.at_s <= last_switch:
                problem(sloc, f"expected at_s after the previous switch's ({last_switch:g}), "
                              f"got {switch.at_s:g}")
            elif duration is not None and switch.at_s >= duration:
                problem(sloc, f"expected at_s within the task's duration (< {duration:g} s), "
                              f"got {switch.at_s:g}")
            last_switch = switch.at_s

        timeline.append(TaskTiming(i, task.kind, t_now, duration, start, end))
        t_now = None if (t_now is None or duration is None) else t_now + duration
        pos = end
        previous = f"tasks[{i}] ({task.kind})"

    if airborne:
        problem(("tasks", len(m.tasks) - 1, "kind"), "the mission must end with a land task")

    # --- disturbances -------------------------------------------------------------------
    known_bodies = ["load", *(name for name in names if name != "load")]
    for j, d in enumerate(sim.disturbances):
        here = ("sim", "disturbances", j)
        if d.body not in known_bodies:
            problem(here + ("body",), f"expected one of {', '.join(known_bodies)}, "
                                      f"got {show_value(d.body)}")
        has_impulse, has_swing = d.impulse_n_s is not None, d.swing_deg is not None
        if has_impulse == has_swing:
            problem(here, "expected impulse_n_s or swing_deg (exactly one)")
        if has_swing and d.body in names:
            problem(here + ("swing_deg",), "swing_deg is for the load; use impulse_n_s for a "
                                           "vehicle")
        if "direction_deg" in d.model_fields_set and not has_swing:
            problem(here + ("direction_deg",), "direction_deg goes with swing_deg")
        if has_swing and d.swing_deg >= m.control.swing_limit_deg:
            problem(here + ("swing_deg",),
                    f"expected less than control.swing_limit_deg "
                    f"({m.control.swing_limit_deg:g}) or the mission fails at once, "
                    f"got {d.swing_deg:g}")
        if t_now is not None and d.at_s >= t_now:
            problem(here + ("at_s",), f"expected at_s within the mission (< {t_now:.1f} s), "
                                      f"got {d.at_s:g}")

    _check_truth(m, problem)
    return tuple(timeline), problems


def formation_warnings(m) -> list[tuple[Path, str]]:
    """(path, message) for what validates but three vehicles or more will not fly well: a
    waypoint whose reference accelerates the formation harder than keeps every cable taut
    (`formation.taut_accel_limit_m_s2`, 2.4 m/s^2 for three at 30 deg). The vehicles' own
    acceleration is held to that (`plan.horizontal_accel_limit_m_s2`), but a reference that
    asks more leaves them behind it and the load bounces on the cables: three vehicles, a
    2.83 m smooth move in 2 s (6.6 m/s^2) slackened a cable on 12 of 12 flights (three rigs,
    0.6-1.2 m, 10-150 g, the declared rig and 3 held-out draws each; lockstep sim), in 2.5 s
    (4.2) on 3 of 12, in 3 s (2.95) on 1 of 12 (10 g), in 3.3 s (2.4) and 4 s on none. A step
    is not warned about: its reference asks nothing, the held acceleration is all the
    vehicles do. The fix it names is rounded to the safe side (0.1 s up, 0.01 m/s down)."""
    from offboard.core.formation import taut_accel_limit_m_s2
    from offboard.core.trajectories import PEAK_ACCEL_FACTOR

    n = len(m.vehicles)
    if n < 3:
        return []
    alpha = m.load.formation_half_angle_deg
    limit = taut_accel_limit_m_s2(n, math.radians(alpha))
    # where nothing before has placed the load, it is still above where the vehicles stood:
    # the simulator's start if the file names one (a lab's flight starts wherever they stand)
    stood = m.sim.start_position_m
    out: list[tuple[Path, str]] = []
    for task, timing in zip(m.tasks, m.timeline):
        if not isinstance(task, WaypointTask) or task.profile == "step":
            continue
        start, end = timing.start_position_m, timing.end_position_m
        if (start[0] is None or start[1] is None) and stood is not None:
            start = (float(stood[0]), float(stood[1]), start[2])
        if any(c is None for c in (*start, *end)):
            continue
        distance = math.dist(start, end)
        across = math.dist(start[:2], end[:2])
        if task.duration_s is not None:
            move, name = float(task.duration_s), "duration_s"
        else:
            move, name = PEAK_SPEED_FACTOR[task.profile] * distance / task.speed_m_s, "speed_m_s"
        if across <= 0.0 or move <= 0.0:
            continue
        factor = PEAK_ACCEL_FACTOR[task.profile]
        asked = factor * across / move ** 2
        if asked <= limit:
            continue
        least = math.sqrt(factor * across / limit)
        fast = PEAK_SPEED_FACTOR[task.profile] * distance / least
        fix = (f"duration_s >= {math.ceil(least * 10.0) / 10.0:g} s" if name == "duration_s"
               else f"speed_m_s <= {math.floor(fast * 100.0) / 100.0:g}")
        out.append((("tasks", timing.index, name),
                    f"moving {across:.2f} m across in {move:.3g} s asks up to {asked:.2g} "
                    f"m/s^2 of the formation ({task.profile}), above the {limit:.2g} m/s^2 "
                    f"that keeps all {n} cables taut (formation_half_angle_deg {alpha:g}): "
                    f"the vehicles fall behind the reference and a cable goes slack; {fix} "
                    f"keeps within it"))
    return out


def _check_truth(m, problem) -> None:
    """sim.truth: one entry per vehicle and cable; an inner loop that the plant can fly."""
    n = len(m.vehicles)
    truth = m.sim.truth
    if truth.vehicles and len(truth.vehicles) != n:
        problem(("sim", "truth", "vehicles"),
                f"expected one entry per vehicle ({n}, in the order of vehicles; {{}} keeps one "
                f"as declared), got {len(truth.vehicles)}")
    lengths = truth.load.cable_lengths_m
    if lengths is not None and len(lengths) != n:
        problem(("sim", "truth", "load", "cable_lengths_m"),
                f"expected one cable length per vehicle ({n}), got {len(lengths)}")
    defaults = VehicleParams()
    gains = AutopilotGains()
    for i, t in enumerate(truth.vehicles):
        if t.attitude_time_constant_s is None and t.motor_time_constant_s is None:
            continue
        tau = (t.attitude_time_constant_s if t.attitude_time_constant_s is not None
               else gains.attitude_time_constant_s)
        motor = (t.motor_time_constant_s if t.motor_time_constant_s is not None
                 else defaults.motor_time_constant_s)
        zeta = inner_loop_damping(attitude_p_for(tau), motor, gains)
        if zeta < MIN_INNER_LOOP_DAMPING:
            field = ("attitude_time_constant_s" if t.attitude_time_constant_s is not None
                     else "motor_time_constant_s")
            problem(("sim", "truth", "vehicles", i, field),
                    f"an attitude time constant of {tau:g} s on motors of {motor:g} s gives an "
                    f"inner loop damped {zeta:.2f} ({'unstable' if zeta < 0 else 'ringing'}; at "
                    f"least {MIN_INNER_LOOP_DAMPING:g} needed): a slower attitude response or "
                    f"faster motors")
