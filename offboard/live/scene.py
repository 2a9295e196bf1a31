"""The 3D scene and the time series of one tick, as Foxglove messages (pure).

Input is what the flight log carries: the /tick payload (`core.runner.tick_payload`, plus the
mocap ages and loop figures the sim and the flight app add), the /truth payload of the lockstep sim or the plant (or
None), the mission time and the log time. The same functions serve `offboard sim --live`,
`offboard fly --live`, `offboard replay` (which reads them back from a log, old or new) and the
flight log, so a log opens in Foxglove as the scene the operator saw.

Scene (topic /scene, `foxglove.SceneUpdate`, all in frame "world" = ENU, z up):
  vehicle/NAME      one entity per vehicle: body box at its attitude, nose arrow, name label
  cable/NAME        one line per cable, vehicle to load, coloured by tension (blue slack-ish,
                    green the nominal share of the load's weight, red twice that); a slack
                    cable is a grey dashed line
  load              the load (sphere) and its label
  load_ref          the load's reference (a small translucent sphere)
  load_path         the load's recent path and its reference's (two line strips)
  vehicle_ref/NAME  each vehicle's reference (a small translucent sphere)
  geofence          the geofence box (edges)
Frames (topic /tf, `foxglove.FrameTransforms`): world -> NAME per vehicle, world -> load.

Time series (JSON with a JSON schema, so Foxglove lists their fields): /swing, /tension,
/setpoint, /health, /control; see `SERIES_SCHEMAS`.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Any, Optional, Sequence

from foxglove.messages import (
    ArrowPrimitive,
    Color,
    CubePrimitive,
    Duration,
    FrameTransform,
    FrameTransforms,
    LinePrimitive,
    LinePrimitiveLineType,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    TextPrimitive,
    Timestamp,
    Vector3,
)

from ..core.frames import euler_zyx_to_quat

GRAVITY_M_S2 = 9.80665
WORLD = "world"
SLACK_TENSION_N = 1e-3       # at or below: the cable is slack (model tension is exactly 0)
SLACK_LENGTH_FRACTION = 0.97  # without a tension: shorter than this share of L is slack
BODY_SIZE_M = (0.30, 0.30, 0.06)
LOAD_DIAMETER_M = 0.08
DASH_M = 0.05


@dataclass(frozen=True)
class SceneSetup:
    """What does not change in a flight: names, cable lengths, load weight, geofence."""

    vehicle_names: tuple[str, ...]
    cable_lengths_m: tuple[float, ...]
    load_mass_kg: float
    geofence_min_m: tuple[float, float, float]
    geofence_max_m: tuple[float, float, float]

    @property
    def nominal_tension_n(self) -> float:
        """Each cable's share of the load's weight (the colour scale's middle)."""
        return self.load_mass_kg * GRAVITY_M_S2 / max(len(self.vehicle_names), 1)

    @staticmethod
    def from_mission(mission) -> "SceneSetup":
        fence = mission.control.geofence
        return SceneSetup(tuple(mission.vehicle_names),
                          tuple(float(x) for x in mission.load.cable_lengths_m),
                          float(mission.load.mass_kg), tuple(fence.min_m), tuple(fence.max_m))

    @staticmethod
    def from_log(mission_msg: dict, plant_msg: Optional[dict] = None, n_vehicles: int = 1
                 ) -> "SceneSetup":
        """From a log's /mission message (its mission text when there is one) or, failing
        that, the plant's /plant message; defaults where neither says."""
        text = mission_msg.get("text") if mission_msg else None
        if text:
            from ..mission.loader import parse_mission

            try:
                return SceneSetup.from_mission(parse_mission(text, mission_msg.get("file")
                                                             or "<log>"))
            except Exception:  # noqa: BLE001 - a mission text older than the schema
                pass
        names = tuple((mission_msg or {}).get("vehicles") or (plant_msg or {}).get("vehicles")
                      or [f"q{i + 1}" for i in range(n_vehicles)])
        lengths = tuple((plant_msg or {}).get("cable_lengths_m") or [1.0] * len(names))
        mass = float((plant_msg or {}).get("load_mass_kg") or 0.0)
        inf = math.inf
        return SceneSetup(names, lengths, mass, (-inf, -inf, -inf), (inf, inf, inf))


# ------------------------------------------------------------------------------ helpers
def vec3(value: Any) -> Optional[tuple[float, float, float]]:
    """A finite 3-vector from a payload field (list, tuple, array; None/NaN: None)."""
    if value is None:
        return None
    try:
        x, y, z = (float(c) for c in value)
    except (TypeError, ValueError):
        return None
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        return None
    return (x, y, z)


def _quat(value: Any) -> Optional[tuple[float, float, float, float]]:
    if value is None:
        return None
    try:
        w, x, y, z = (float(c) for c in value)
    except (TypeError, ValueError):
        return None
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not math.isfinite(n) or n < 1e-9:
        return None
    return (w / n, x / n, y / n, z / n)


def _f32(value):
    """A vector's components as the nearest float32 values (still Python floats): 1e-7 of
    the value (a micrometre at 10 m), and doubles whose low mantissa bytes are zero, which
    the log's compression takes out (noisy doubles barely compress)."""
    if value is None:
        return None
    return struct.unpack(f"{len(value)}f", struct.pack(f"{len(value)}f", *value))


def _num(value: Any) -> Optional[float]:
    try:
        f = float(value)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def timestamp(log_time_ns: int) -> Timestamp:
    return Timestamp(int(log_time_ns // 1_000_000_000), int(log_time_ns % 1_000_000_000))


def point3(p) -> Point3:
    """A Point3 of a 3-vector (a Point3 passes as it is: trails keep theirs)."""
    if isinstance(p, Point3):
        return p
    return Point3(x=p[0], y=p[1], z=p[2])


_p3 = point3


def _pose(p, q=(1.0, 0.0, 0.0, 0.0)) -> Pose:
    return Pose(position=Vector3(x=p[0], y=p[1], z=p[2]),
                orientation=Quaternion(w=q[0], x=q[1], y=q[2], z=q[3]))


def _angle_deg(a, b) -> Optional[float]:
    na = math.sqrt(sum(c * c for c in a))
    nb = math.sqrt(sum(c * c for c in b))
    if na < 1e-9 or nb < 1e-9:
        return None
    c = sum(x * y for x, y in zip(a, b)) / (na * nb)
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def tension_color(tension_n: Optional[float], nominal_n: float) -> Color:
    """Blue (no load) -> green (the nominal share) -> red (twice that); white: not known."""
    if tension_n is None or nominal_n <= 0:
        return Color(r=0.9, g=0.9, b=0.9, a=1.0)
    r = max(0.0, min(2.0, tension_n / nominal_n))
    if r <= 1.0:
        return Color(r=0.0, g=r, b=1.0 - r, a=1.0)
    return Color(r=r - 1.0, g=2.0 - r, b=0.0, a=1.0)


SLACK_COLOR = Color(r=0.55, g=0.55, b=0.55, a=0.9)


# ------------------------------------------------------------------------------ the state
@dataclass(frozen=True)
class VehicleView:
    name: str
    position_m: Optional[tuple[float, float, float]]
    q_wxyz: tuple[float, float, float, float]
    attitude_source: str  # "truth", "mocap" (the measured attitude) or "setpoint"
    ref_m: Optional[tuple[float, float, float]]
    rho_ref_m: Optional[tuple[float, float, float]]
    setpoint: Optional[tuple[float, float, float, float]]  # roll, pitch, yaw rad, thrust
    tension_n: Optional[float]
    mocap_age_s: Optional[float]


@dataclass(frozen=True)
class FrameView:
    """One tick seen from the viewer's side: positions from the truth when there is one
    (what really happened), the estimate otherwise (what the controller saw)."""

    t_s: float
    vehicles: tuple[VehicleView, ...]
    load_m: Optional[tuple[float, float, float]]
    load_ref_m: Optional[tuple[float, float, float]]
    tension_source: Optional[str]  # "sim", "plant" or None
    source: str  # "truth" or "estimate"


def frame_view(setup: SceneSetup, t_s: float, tick: dict, truth: Optional[dict] = None,
               tension_source: str = "sim") -> FrameView:
    """Pull what the scene and the series need out of a /tick (and /truth) payload."""
    tv = tick.get("vehicles") or []
    truth_v = (truth or {}).get("vehicles") or []
    tensions = (truth or {}).get("tension_n") or []
    ages = tick.get("mocap_age_s") or []
    vehicles = []
    for i, name in enumerate(setup.vehicle_names):
        v = tv[i] if i < len(tv) else {}
        tr = truth_v[i] if i < len(truth_v) else {}
        p = _f32(vec3(tr.get("p_m")) or vec3(v.get("est_m")))
        sp = v.get("setpoint")
        sp = tuple(float(c) if c is not None else math.nan for c in sp) if sp else None
        q, src = _quat(tr.get("q")), "truth"
        if q is None:
            q, src = _quat(v.get("est_q_wxyz")), "mocap"
        if q is None and sp is not None and all(math.isfinite(c) for c in sp[:3]):
            q, src = euler_zyx_to_quat(sp[0], sp[1], sp[2]), "setpoint"
        if q is None:
            q, src = (1.0, 0.0, 0.0, 0.0), "setpoint"
        vehicles.append(VehicleView(
            name, p, _f32(q), src, _f32(vec3(v.get("ref_m"))), _f32(vec3(v.get("rho_ref_m"))),
            sp,
            _num(tensions[i]) if i < len(tensions) else None,
            _num(ages[i]) if i < len(ages) else None))
    load = _f32(vec3((truth or {}).get("load_m")) or vec3(tick.get("load_est_m")))
    return FrameView(t_s, tuple(vehicles), load, _f32(vec3(tick.get("load_ref_m"))),
                     tension_source if tensions else None, "truth" if truth else "estimate")


def cable_slack(setup: SceneSetup, view: FrameView, i: int) -> Optional[bool]:
    v = view.vehicles[i]
    if v.tension_n is not None:
        return v.tension_n <= SLACK_TENSION_N
    if v.position_m is None or view.load_m is None or i >= len(setup.cable_lengths_m):
        return None
    d = math.dist(v.position_m, view.load_m)
    return d < SLACK_LENGTH_FRACTION * setup.cable_lengths_m[i]


# ------------------------------------------------------------------------------ the scene
def _dashes(a, b) -> list[Point3]:
    """Point pairs of a dashed segment a -> b (for a LineList)."""
    d = math.dist(a, b)
    n = max(1, int(d / (2 * DASH_M)))
    pts = []
    for k in range(n):
        f0, f1 = (2 * k) / (2 * n), (2 * k + 1) / (2 * n)
        pts.append(_p3([a[j] + (b[j] - a[j]) * f0 for j in range(3)]))
        pts.append(_p3([a[j] + (b[j] - a[j]) * f1 for j in range(3)]))
    return pts


def _box_edges(lo, hi) -> list[Point3]:
    c = [(x, y, z) for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    edges = [(0, 1), (2, 3), (4, 5), (6, 7), (0, 2), (1, 3), (4, 6), (5, 7),
             (0, 4), (1, 5), (2, 6), (3, 7)]
    return [_p3(c[k]) for e in edges for k in e]


def _body_entity(ts, frame_id: str, name: str, p, q, color: Color,
                 frame_locked: bool = False) -> SceneEntity:
    """A vehicle's body box, nose arrow and name label at pose (p, q) in `frame_id`."""
    return SceneEntity(
        timestamp=ts, frame_id=frame_id, id=f"vehicle/{name}", frame_locked=frame_locked,
        cubes=[CubePrimitive(pose=_pose(p, q),
                             size=Vector3(x=BODY_SIZE_M[0], y=BODY_SIZE_M[1],
                                          z=BODY_SIZE_M[2]), color=color)],
        arrows=[ArrowPrimitive(pose=_pose(p, q), shaft_length=0.2,
                               shaft_diameter=0.02, head_length=0.06, head_diameter=0.05,
                               color=Color(r=1.0, g=0.6, b=0.0, a=1.0))],
        texts=[TextPrimitive(pose=_pose((p[0], p[1], p[2] + 0.15)),
                             billboard=True, font_size=14.0, scale_invariant=True,
                             color=Color(r=1.0, g=1.0, b=1.0, a=1.0), text=name)])


BODY_COLOR = Color(r=0.2, g=0.45, b=0.9, a=1.0)
BODY_COLOR_SETPOINT = Color(r=0.45, g=0.55, b=0.8, a=0.8)  # attitude not measured


def _load_entity(ts, frame_id: str, p, frame_locked: bool = False) -> SceneEntity:
    return SceneEntity(
        timestamp=ts, frame_id=frame_id, id="load", frame_locked=frame_locked,
        spheres=[SpherePrimitive(pose=_pose(p),
                                 size=Vector3(x=LOAD_DIAMETER_M, y=LOAD_DIAMETER_M,
                                              z=LOAD_DIAMETER_M),
                                 color=Color(r=0.95, g=0.75, b=0.1, a=1.0))],
        texts=[TextPrimitive(pose=_pose((p[0], p[1], p[2] - 0.12)),
                             billboard=True, font_size=12.0, scale_invariant=True,
                             color=Color(r=1.0, g=0.9, b=0.5, a=1.0), text="load")])


def _fence_entity(ts, setup: SceneSetup) -> Optional[SceneEntity]:
    lo, hi = setup.geofence_min_m, setup.geofence_max_m
    if not all(math.isfinite(c) for c in (*lo, *hi)):
        return None
    return SceneEntity(
        timestamp=ts, frame_id=WORLD, id="geofence",
        lines=[LinePrimitive(type=LinePrimitiveLineType.LineList, thickness=0.01,
                             points=_box_edges(lo, hi),
                             color=Color(r=1.0, g=0.3, b=0.3, a=0.6))])


def _path_lines(load_points: Sequence, ref_points: Sequence) -> list:
    """The load's path (amber) and its reference's (green) as line strips, where long enough."""
    lines = []
    if len(load_points) >= 2:
        lines.append(LinePrimitive(type=LinePrimitiveLineType.LineStrip, thickness=0.006,
                                   points=list(map(point3, load_points)),
                                   color=Color(r=0.95, g=0.75, b=0.1, a=0.8)))
    if len(ref_points) >= 2:
        lines.append(LinePrimitive(type=LinePrimitiveLineType.LineStrip, thickness=0.004,
                                   points=list(map(point3, ref_points)),
                                   color=Color(r=0.1, g=0.9, b=0.4, a=0.6)))
    return lines


def _trail_entity(ts, load_path: Sequence, ref_path: Sequence) -> Optional[SceneEntity]:
    lines = _path_lines(load_path, ref_path)
    if not lines:
        return None
    return SceneEntity(timestamp=ts, frame_id=WORLD, id="load_path", lines=lines)


def _moving_entities(setup: SceneSetup, view: FrameView, ts) -> list[SceneEntity]:
    """Each vehicle's reference and cable, and the load's reference (world)."""
    ents = []
    for i, v in enumerate(view.vehicles):
        if v.position_m is None:
            continue
        if v.ref_m is not None:
            ents.append(SceneEntity(
                timestamp=ts, frame_id=WORLD, id=f"vehicle_ref/{v.name}",
                spheres=[SpherePrimitive(pose=_pose(v.ref_m), size=Vector3(x=0.06, y=0.06,
                                                                            z=0.06),
                                         color=Color(r=0.2, g=0.45, b=0.9, a=0.35))]))
        if view.load_m is not None:
            slack = cable_slack(setup, view, i)
            if slack:
                line = LinePrimitive(type=LinePrimitiveLineType.LineList, thickness=0.008,
                                     points=_dashes(v.position_m, view.load_m),
                                     color=SLACK_COLOR)
            else:
                line = LinePrimitive(type=LinePrimitiveLineType.LineStrip, thickness=0.012,
                                     points=[_p3(v.position_m), _p3(view.load_m)],
                                     color=tension_color(v.tension_n,
                                                         setup.nominal_tension_n))
            ents.append(SceneEntity(timestamp=ts, frame_id=WORLD, id=f"cable/{v.name}",
                                    lines=[line]))
    if view.load_ref_m is not None:
        ents.append(SceneEntity(
            timestamp=ts, frame_id=WORLD, id="load_ref",
            spheres=[SpherePrimitive(pose=_pose(view.load_ref_m),
                                     size=Vector3(x=0.05, y=0.05, z=0.05),
                                     color=Color(r=0.1, g=0.9, b=0.4, a=0.5))]))
    return ents


def scene_update(setup: SceneSetup, view: FrameView, log_time_ns: int,
                 load_path: Sequence = (), ref_path: Sequence = (),
                 moving: Optional[list] = None) -> SceneUpdate:
    """The whole scene of one instant (every entity, so any message alone draws it all):
    the live view's. `moving`: this instant's `moving_entities`, when already built."""
    ts = timestamp(log_time_ns)
    ents = []
    for v in view.vehicles:
        if v.position_m is not None:
            ents.append(_body_entity(ts, WORLD, v.name, v.position_m, v.q_wxyz,
                                     BODY_COLOR if v.attitude_source != "setpoint"
                                     else BODY_COLOR_SETPOINT))
    ents += moving if moving is not None else _moving_entities(setup, view, ts)
    if view.load_m is not None:
        ents.append(_load_entity(ts, WORLD, view.load_m))
    ents += [e for e in (_trail_entity(ts, load_path, ref_path), _fence_entity(ts, setup))
             if e is not None]
    return SceneUpdate(entities=ents)


def scene_static(setup: SceneSetup, log_time_ns: int) -> SceneUpdate:
    """What does not change in a flight, for the log: each vehicle's body in its own frame
    and the load in frame "load" (frame-locked: /tf moves them), and the geofence. Entities
    last until replaced (lifetime 0), so once draws them for the whole flight."""
    ts = timestamp(log_time_ns)
    origin = (0.0, 0.0, 0.0)
    ents = [_body_entity(ts, name, name, origin, (1.0, 0.0, 0.0, 0.0), BODY_COLOR,
                         frame_locked=True) for name in setup.vehicle_names]
    ents.append(_load_entity(ts, "load", origin, frame_locked=True))
    fence = _fence_entity(ts, setup)
    if fence is not None:
        ents.append(fence)
    return SceneUpdate(entities=ents)


def moving_entities(setup: SceneSetup, view: FrameView, log_time_ns: int) -> list:
    """The entities that move in one instant: the references and the cables."""
    return _moving_entities(setup, view, timestamp(log_time_ns))


def scene_moving(setup: SceneSetup, view: FrameView, log_time_ns: int,
                 entities: Optional[list] = None) -> SceneUpdate:
    """What moves in one instant, for the log: the references and the cables (the bodies
    and the load move with /tf)."""
    return SceneUpdate(entities=entities if entities is not None
                       else moving_entities(setup, view, log_time_ns))


def trail_segments(log_time_ns: int, k: int, load_points: Sequence, ref_points: Sequence,
                   lifetime_s: float) -> list[SceneEntity]:
    """The newest piece of the load's path and its reference's, for the log: entity
    load_path/k, lines through the points since the last piece, gone after `lifetime_s` (the
    viewer keeps the trail; the log carries each point once, not the whole trail again)."""
    lines = _path_lines(load_points, ref_points)
    if not lines:
        return []
    return [SceneEntity(timestamp=timestamp(log_time_ns), frame_id=WORLD,
                        id=f"load_path/{k}", lines=lines,
                        lifetime=Duration.from_secs(lifetime_s))]


def frame_transforms(view: FrameView, log_time_ns: int) -> FrameTransforms:
    """world -> each vehicle (at its attitude) and world -> load, for following one."""
    ts = timestamp(log_time_ns)
    out = []
    for v in view.vehicles:
        if v.position_m is None:
            continue
        p, q = v.position_m, v.q_wxyz
        out.append(FrameTransform(timestamp=ts, parent_frame_id=WORLD, child_frame_id=v.name,
                                  translation=Vector3(x=p[0], y=p[1], z=p[2]),
                                  rotation=Quaternion(w=q[0], x=q[1], y=q[2], z=q[3])))
    if view.load_m is not None:
        p = view.load_m
        out.append(FrameTransform(timestamp=ts, parent_frame_id=WORLD, child_frame_id="load",
                                  translation=Vector3(x=p[0], y=p[1], z=p[2]),
                                  rotation=Quaternion(w=1.0, x=0.0, y=0.0, z=0.0)))
    return FrameTransforms(transforms=out)


# ------------------------------------------------------------------------------ series
def _nums(*fields: str) -> dict:
    return {f: {"type": ["number", "null"]} for f in fields}


def _obj(title: str, props: dict, desc: str) -> dict:
    return {"title": title, "type": "object", "description": desc, "properties": props}


def _list_of(props: dict) -> dict:
    return {"type": "array", "items": {"type": "object", "properties": props}}


SERIES_SCHEMAS: dict[str, dict] = {
    "/swing": _obj("coop_load.Swing", {
        "t_s": {"type": "number"}, "max_swing_deg": {"type": ["number", "null"]},
        "cables": _list_of({"vehicle": {"type": "string"},
                            **_nums("swing_deg", "angle_deg", "ref_deg")})},
        "Per cable: swing_deg, the angle between the cable (vehicle to load) and its "
        "reference; angle_deg and ref_deg, the cable's and the reference's angle from the "
        "vertical. t_s: mission time."),
    "/tension": _obj("coop_load.Tension", {
        "t_s": {"type": "number"}, "source": {"type": "string"},
        "nominal_n": {"type": "number"},
        "cables": _list_of({"vehicle": {"type": "string"}, "slack": {"type": "boolean"},
                            **_nums("tension_n")})},
        "Cable tensions, N, of the simulation model (source sim) or the plant's truth (plant)"
        "; nominal_n: each cable's share of the load's weight."),
    "/setpoint": _obj("coop_load.Setpoints", {
        "t_s": {"type": "number"},
        "vehicles": _list_of({"name": {"type": "string"},
                              **_nums("roll_deg", "pitch_deg", "yaw_deg", "thrust")})},
        "The attitude setpoint sent to each vehicle (ENU/FLU degrees, thrust 0..1)."),
    "/health": _obj("coop_load.Health", {
        "t_s": {"type": "number"}, **_nums("loop_late_ms"),
        "overruns": {"type": ["integer", "null"]},
        "live_skipped": {"type": ["integer", "null"]},
        "mocap_age_ms": _list_of({"body": {"type": "string"}, **_nums("age_ms")}),
        "mocap_sender": {"type": ["string", "null"]},
        "mocap_dropped": {"type": ["integer", "null"]}},
        "Loop lateness against its deadline, overruns (ticks later than a period), the age "
        "of each vehicle's newest mocap frame at the tick, scene frames skipped by the live "
        "view to keep the loop on time; in a flight the mocap sender used (host:port, or the "
        "pin's state: allowed, settling, ...) and the datagrams dropped from other senders."),
    "/control": _obj("coop_load.ControlState", {
        "t_s": {"type": "number"}, "swing_on": {"type": "boolean"},
        "swing_requested": {"type": "boolean"}, "task": {"type": "string"},
        "kind": {"type": "string"}, "task_index": {"type": "integer"},
        "segment": {"type": "integer"}, "progress": {"type": ["number", "null"]},
        "load_on_floor": {"type": "boolean"}},
        "Swing control (applied, and as requested before floor/mocap gating) and the task."),
}


def series(setup: SceneSetup, view: FrameView, tick: dict) -> dict[str, dict]:
    """The time-series messages of one tick: {topic: payload}."""
    t = view.t_s
    cables, swings = [], []
    for v in view.vehicles:
        rho = None
        if v.position_m is not None and view.load_m is not None:
            rho = tuple(view.load_m[k] - v.position_m[k] for k in range(3))
        down = (0.0, 0.0, -1.0)
        swing = _angle_deg(rho, v.rho_ref_m) if rho and v.rho_ref_m else None
        if swing is not None:
            swings.append(swing)
        cables.append({"vehicle": v.name, "swing_deg": swing,
                       "angle_deg": _angle_deg(rho, down) if rho else None,
                       "ref_deg": _angle_deg(v.rho_ref_m, down) if v.rho_ref_m else None})
    out = {"/swing": {"t_s": t, "max_swing_deg": max(swings) if swings else None,
                      "cables": cables}}
    if view.tension_source is not None:
        out["/tension"] = {
            "t_s": t, "source": view.tension_source, "nominal_n": setup.nominal_tension_n,
            "cables": [{"vehicle": v.name, "tension_n": v.tension_n,
                        "slack": bool(cable_slack(setup, view, i))}
                       for i, v in enumerate(view.vehicles)]}
    sps = []
    for v in view.vehicles:
        sp = v.setpoint or (math.nan,) * 4
        sps.append({"name": v.name, "roll_deg": _num(math.degrees(sp[0])),
                    "pitch_deg": _num(math.degrees(sp[1])), "yaw_deg": _num(math.degrees(sp[2])),
                    "thrust": _num(sp[3])})
    out["/setpoint"] = {"t_s": t, "vehicles": sps}
    loop = tick.get("loop") or {}
    ages = [{"body": v.name, "age_ms": None if v.mocap_age_s is None else 1e3 * v.mocap_age_s}
            for v in view.vehicles]
    load_age = _num(tick.get("load_mocap_age_s"))
    ages.append({"body": "load", "age_ms": None if load_age is None else 1e3 * load_age})
    out["/health"] = {"t_s": t, "loop_late_ms": _num(loop.get("late_ms")),
                      "overruns": loop.get("overruns"), "live_skipped": tick.get("live_skipped"),
                      "mocap_age_ms": ages, "mocap_sender": tick.get("mocap_sender"),
                      "mocap_dropped": tick.get("mocap_dropped")}
    out["/control"] = {"t_s": t, "swing_on": bool(tick.get("swing_on")),
                       "swing_requested": bool(tick.get("swing_requested")),
                       "task": str(tick.get("task", "")), "kind": str(tick.get("kind", "")),
                       "task_index": int(tick.get("task_index", -1)),
                       "segment": int(tick.get("segment", 0)),
                       "progress": _num(tick.get("progress")),
                       "load_on_floor": bool(tick.get("load_on_floor"))}
    return out
