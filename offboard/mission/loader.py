"""YAML missions: load, validate, report errors at file:line:column, describe the format.

Public API::

    from offboard.mission.loader import load_mission, parse_mission, MissionError
    mission = load_mission("missions/fig07.yaml")    # -> Mission (frozen, defaults filled)
    mission = parse_mission(text, "fig07.yaml")       # same from a string
    mission.vehicle_names, mission.task_durations_s, mission.duration_s, mission.timeline
    except MissionError as e: e.issues -> (Issue(loc, message, file, line, column), ...)

The models and every default live in :mod:`offboard.mission.schema`; YAML-with-positions in
:mod:`offboard.mission.yaml_lines`. Pure apart from reading the one file :func:`load_mission`
is given.

Command line::

    python -m offboard.mission.loader missions/*.yaml      # check files, one line each
    python -m offboard.mission.loader --describe > docs/missions.md
"""

from __future__ import annotations

import argparse
import difflib
import sys
import types
import typing
from pathlib import Path as FilePath
from typing import Any, Iterable

from annotated_types import Ge, Gt, Le, Lt, MaxLen, MinLen
from pydantic import BaseModel, ValidationError

from offboard.mission.schema import (  # noqa: F401  (re-exported API)
    GRAVITY_M_S2,
    POSITION_JUMP_TOLERANCE_M,
    TASK_KINDS,
    CircleTask,
    Control,
    Disturbance,
    Gains,
    Geofence,
    HoldTask,
    Issue,
    LandTask,
    Limits,
    Load,
    Mission,
    MissionError,
    Log,
    Mocap,
    NatNet,
    Sim,
    SimMocap,
    Switch,
    TakeoffTask,
    Task,
    TaskTiming,
    Vehicle,
    WaypointTask,
    Wind,
    TaskBase,
    Truth,
    TruthLoad,
    TruthVehicle,
)
from offboard.mission.yaml_lines import LocatedData, Path, YamlSyntaxError, load_located, show_value

__all__ = [
    "load_mission",
    "parse_mission",
    "describe_markdown",
    "main",
    "Mission",
    "MissionError",
    "Issue",
    "Vehicle",
    "Limits",
    "Load",
    "Gains",
    "Control",
    "Geofence",
    "Mocap",
    "NatNet",
    "Task",
    "TaskBase",
    "TASK_KINDS",
    "TakeoffTask",
    "HoldTask",
    "WaypointTask",
    "CircleTask",
    "LandTask",
    "Switch",
    "Sim",
    "SimMocap",
    "Wind",
    "Disturbance",
    "TaskTiming",
    "GRAVITY_M_S2",
    "POSITION_JUMP_TOLERANCE_M",
]


# --------------------------------------------------------------------------------------------
# Loading
# --------------------------------------------------------------------------------------------


def load_mission(path: str | FilePath) -> Mission:
    """Read and validate a mission file. Raises :class:`MissionError` (every problem, each with
    file, line, column and field path)."""
    from offboard.mission.paths import InputError, read_bounded

    name = str(path)
    try:
        raw = read_bounded(name)  # a device, a FIFO or a huge file: an error, not a hang
    except InputError as exc:
        raise MissionError([Issue((), f"cannot read the file: {exc.reason}", name)]) from None
    except OSError as exc:
        raise MissionError([Issue((), f"cannot read the file: {exc.strerror or exc}", name)])
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        raise MissionError([Issue((), "not UTF-8 text", name, line, 1)]) from None
    return parse_mission(text, name)


def parse_mission(text: str, filename: str = "<string>") -> Mission:
    """Validate mission YAML given as text; ``filename`` is used in the messages."""
    try:
        located = load_located(text)
    except YamlSyntaxError as exc:
        raise MissionError([Issue((), f"YAML syntax: {exc.message}", filename, exc.line,
                                  exc.column)]) from None
    if located.data is None:
        raise MissionError([Issue((), "the file is empty: expected a mission (name, vehicles, "
                                      "load, tasks, ...)", filename, 1, 1)])
    try:
        return Mission.model_validate(located.data)
    except ValidationError as exc:
        errors = exc.errors(include_url=False)
        # pydantic also reports a list's min_length on the items that validated: with an item
        # in error, "expected at least 1 item, got 0" is noise.
        inner = {tuple(e["loc"][:k]) for e in errors for k in range(len(e["loc"]))}
        errors = [e for e in errors if not (e["type"] == "too_short" and tuple(e["loc"]) in inner)]
        issues = [_issue_from_pydantic(err, located) for err in errors]
    except MissionError as exc:  # the cross-field checks
        issues = list(exc.issues)
    raise MissionError(_place(issues, located, filename)) from None


def _place(issues: Iterable[Issue], located: LocatedData, filename: str) -> list[Issue]:
    """Attach file, line and column; drop duplicates; order by position."""
    placed: dict[tuple[Path, str], Issue] = {}
    for issue in issues:
        mark = located.locate(issue.loc)
        key = (issue.loc, issue.message)
        if key not in placed:
            placed[key] = Issue(issue.loc, issue.message, filename,
                                mark.line if mark else None, mark.column if mark else None)
    return sorted(placed.values(), key=lambda i: (i.line or 0, i.column or 0, i.path))


# --------------------------------------------------------------------------------------------
# pydantic errors -> path + message
# --------------------------------------------------------------------------------------------

# fields that moved: the old spelling gets the new one named
_MOVED = {("sim", "load_drag_n_s2_m2"): "sim.truth.load.drag_n_s2_m2"}

_CUSTOM_TYPES = {"vector", "gain", "on_off", "name", "vicon_name", "connection", "host",
                 "ip_address"}


def _clean_loc(loc: tuple, data: Any) -> Path:
    """pydantic's loc -> a path into the data: drops union tags ("circle") and member names."""
    out: list[str | int] = []
    current = data
    for index, part in enumerate(loc):
        last = index == len(loc) - 1
        if isinstance(current, dict) and isinstance(part, str):
            if part == current.get("kind") and not last:
                continue  # the discriminated-union tag pydantic inserts
            if part in current:
                out.append(part)
                current = current[part]
            elif last:
                out.append(part)  # a missing key
            continue
        if isinstance(current, list) and isinstance(part, int) and 0 <= part < len(current):
            out.append(part)
            current = current[part]
        # anything else (a tuple index into a broadcast scalar, a union member name): skip
    return tuple(out)


def _annotation_model(annotation: Any, value: Any) -> type[BaseModel] | None:
    """The model class an annotation stands for (through Annotated/Optional/tagged unions)."""
    origin = typing.get_origin(annotation)
    if origin is typing.Annotated:
        return _annotation_model(typing.get_args(annotation)[0], value)
    if origin in (typing.Union, types.UnionType):
        members = [a for a in typing.get_args(annotation) if a is not type(None)]
        if isinstance(value, dict) and value.get("kind") in TASK_KINDS and all(
            isinstance(a, type) and issubclass(a, TaskBase) for a in members
        ):
            return TASK_KINDS[value["kind"]]
        for member in members:
            found = _annotation_model(member, value)
            if found is not None:
                return found
        return None
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    return None


def _sequence_item(annotation: Any) -> Any:
    origin = typing.get_origin(annotation)
    if origin is typing.Annotated:
        return _sequence_item(typing.get_args(annotation)[0])
    if origin is tuple:
        args = typing.get_args(annotation)
        if len(args) == 2 and args[1] is Ellipsis:
            return args[0]
    return None


def _model_at(path: Path, data: Any) -> type[BaseModel] | None:
    """The model class that validates the mapping at ``path`` (None if not a model)."""
    model: type[BaseModel] | None = Mission
    item: Any = None  # element annotation after a list field
    current = data
    for part in path:
        if isinstance(part, str):
            if model is None or part not in model.model_fields:
                return None
            annotation = model.model_fields[part].annotation
            current = current.get(part) if isinstance(current, dict) else None
            item = _sequence_item(annotation)
            model = None if item is not None else _annotation_model(annotation, current)
        else:
            if item is None:
                return None
            current = current[part] if isinstance(current, list) and part < len(current) else None
            model = _annotation_model(item, current)
            item = None
    return model


def _num(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def _message(err: dict, path: Path, data: Any) -> tuple[Path, str]:
    kind = err["type"]
    ctx = err.get("ctx") or {}
    got = show_value(err.get("input"))
    if kind in _CUSTOM_TYPES:
        return path, err["msg"]
    if kind == "missing":
        return path, "required field is missing"
    if kind == "extra_forbidden":
        if path in _MOVED:
            return path, f"moved: write it as {_MOVED[path]}"
        model = _model_at(path[:-1], data)
        allowed = sorted(model.model_fields) if model else []
        hint = difflib.get_close_matches(str(path[-1]), allowed, n=1, cutoff=0.6)
        text = "unknown field"
        if hint:
            text += f"; did you mean {hint[0]!r}?"
        if allowed:
            text += f" (expected one of: {', '.join(allowed)})"
        return path, text
    if kind == "union_tag_invalid":
        return path + ("kind",), f"expected one of {', '.join(TASK_KINDS)}, got " + \
            show_value(ctx.get("tag"))
    if kind == "union_tag_not_found":
        return path + ("kind",), f"required field is missing (one of {', '.join(TASK_KINDS)})"
    if kind in ("float_type", "float_parsing"):
        return path, f"expected a number, got {got}"
    if kind == "finite_number":
        return path, f"expected a finite number, got {got}"
    if kind in ("int_type", "int_parsing", "int_from_float"):
        return path, f"expected an integer, got {got}"
    if kind in ("string_type", "string_sub_type"):
        # YAML made a number, boolean or date of it: quoting keeps it text
        scalar = err.get("input") is not None and not isinstance(err.get("input"), (dict, list))
        return path, f"expected a string{' (quote it)' if scalar else ''}, got {got}"
    if kind in ("bool_type", "bool_parsing"):
        return path, f"expected true or false, got {got}"
    bounds = {"greater_than": ("gt", ">"), "greater_than_equal": ("ge", ">="),
              "less_than": ("lt", "<"), "less_than_equal": ("le", "<=")}
    if kind in bounds:
        key, op = bounds[kind]
        return path, f"expected a number {op} {_num(ctx.get(key))}, got {got}"
    if kind == "too_short":
        return path, f"expected at least {ctx.get('min_length')} item(s), got " \
                     f"{ctx.get('actual_length')}"
    if kind == "too_long":
        return path, f"expected at most {ctx.get('max_length')} item(s), got " \
                     f"{ctx.get('actual_length')}"
    if kind == "string_too_short":
        return path, "expected a non-empty string"
    if kind == "string_too_long":
        return path, f"expected at most {ctx.get('max_length')} characters"
    if kind == "literal_error":
        expected = str(ctx.get("expected", "")).replace("'", "")
        return path, f"expected {expected}, got {got}"
    if kind in ("model_type", "model_attributes_type", "dict_type"):
        return path, f"expected a mapping of fields (key: value), got {got}"
    if kind in ("tuple_type", "list_type"):
        return path, f"expected a list, got {got}"
    if kind in ("value_error", "assertion_error"):
        message = err["msg"]
        for prefix in ("Value error, ", "Assertion failed, "):
            message = message.removeprefix(prefix)
        return path, message
    return path, f"{err['msg']} (got {got})"


def _issue_from_pydantic(err: dict, located: LocatedData) -> Issue:
    path = _clean_loc(tuple(err["loc"]), located.data)
    path, message = _message(err, path, located.data)
    return Issue(path, message)


# --------------------------------------------------------------------------------------------
# --describe: the reference, rendered from the models' Field descriptions
# --------------------------------------------------------------------------------------------

_UNITS = [  # longest suffix first
    ("_n_s2_m2", "N s^2/m^2"), ("_m_s2", "m/s^2"), ("_rad_s", "rad/s"), ("_m_s", "m/s"),
    ("_n_s", "N s"), ("_kg", "kg"), ("_deg", "deg"), ("_hz", "Hz"), ("_s", "s"), ("_m", "m"),
]


def _unit(name: str, extra: dict) -> str:
    if "unit" in extra:
        return extra["unit"]
    for suffix, unit in _UNITS:
        if name.endswith(suffix):
            return unit
    return ""


def _strip(annotation: Any) -> tuple[Any, list[Any]]:
    """Annotated[...] -> (inner type, metadata); Optional[X] -> X."""
    metadata: list[Any] = []
    while True:
        origin = typing.get_origin(annotation)
        if origin is typing.Annotated:
            args = typing.get_args(annotation)
            annotation, metadata = args[0], metadata + list(args[1:])
        elif origin in (typing.Union, types.UnionType):
            members = [a for a in typing.get_args(annotation) if a is not type(None)]
            if len(members) != 1:
                return annotation, metadata
            annotation = members[0]
        else:
            return annotation, metadata


def _type_name(annotation: Any) -> str:
    inner, _ = _strip(annotation)
    origin = typing.get_origin(inner)
    if origin is typing.Literal:
        return " \\| ".join(str(a) for a in typing.get_args(inner))
    if origin is tuple:
        args = typing.get_args(inner)
        if len(args) == 2 and args[1] is Ellipsis:
            return "list of " + _type_name(args[0]) + "s"
        return "[" + ", ".join("xyz"[: len(args)]) + "]"
    return {float: "number", int: "integer", str: "string", bool: "bool"}.get(inner, "mapping")


def _range(field) -> str:
    extra = field.json_schema_extra or {}
    if "doc_range" in extra:
        return extra["doc_range"]
    lower = upper = ""
    min_items = max_items = None
    for meta in field.metadata:
        if isinstance(meta, Gt):
            lower = f"{_num(meta.gt)} <"
        elif isinstance(meta, Ge):
            lower = f"{_num(meta.ge)} <="
        elif isinstance(meta, Lt):
            upper = f"< {_num(meta.lt)}"
        elif isinstance(meta, Le):
            upper = f"<= {_num(meta.le)}"
        elif isinstance(meta, MinLen):
            min_items = meta.min_length
        elif isinstance(meta, MaxLen):
            max_items = meta.max_length
    if min_items is not None or max_items is not None:
        what = "items" if _type_name(field.annotation).startswith("list") else "characters"
        return f"{min_items or 0}..{'' if max_items is None else max_items} {what}"
    if not (lower or upper):
        return ""
    return " ".join(p for p in (lower, "x", upper) if p)


def _default(field, name: str) -> str:
    if field.is_required():
        return "**required**"
    if field.default_factory is not None:
        return "see below"
    value = field.default
    if value is None:
        return "omitted"
    if name == "swing_control":
        return "off" if value is False else "on"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, tuple):
        return "[" + ", ".join(_num(v) for v in value) + "]" if value else "[]"
    if isinstance(value, (int, float)):
        return _num(value)
    return f"`{value}`" if value else '""'


def _rows(model: type[BaseModel], prefix: str, skip: Iterable[str] = ()) -> list[list[str]]:
    rows = []
    for name, field in model.model_fields.items():
        if name in skip:
            continue
        extra = field.json_schema_extra or {}
        path = f"{prefix}{name}"
        type_name = extra.get("doc_type") or _type_name(field.annotation)
        description = field.description or ""
        if name == "kind":
            literal = typing.get_args(_strip(field.annotation)[0])
            type_name, default = "string", "**required**"
            description = f"`{literal[0]}` for this kind of task."
        else:
            default = _default(field, name)
        rows.append([f"`{path}`", type_name.replace("|", "\\|").replace("\\\\|", "\\|"),
                     default, _range(field), _unit(name, extra),
                     description.replace("|", "\\|")])
    return rows


def _table(rows: list[list[str]]) -> str:
    head = "| field | type | default | range | unit | description |\n|---|---|---|---|---|---|\n"
    return head + "".join("| " + " | ".join(r) + " |\n" for r in rows)


_SECTIONS: list[tuple[str, type[BaseModel], str, tuple[str, ...]]] = [
    ("Top level", Mission, "", ()),
    ("vehicles[]", Vehicle, "vehicles[].", ()),
    ("vehicles[].limits", Limits, "vehicles[].limits.", ()),
    ("load", Load, "load.", ()),
    ("gains", Gains, "gains.", ()),
    ("control", Control, "control.", ()),
    ("control.geofence", Geofence, "control.geofence.", ()),
    ("mocap", Mocap, "mocap.", ()),
    ("mocap.natnet", NatNet, "mocap.natnet.", ()),
    ("log", Log, "log.", ()),
    ("tasks[]: fields of every task", TaskBase, "tasks[].", ()),
    ("tasks[].switches[]", Switch, "tasks[].switches[].", ()),
]
_SECTIONS += [(f"tasks[] kind: {kind}", cls, "tasks[].", tuple(TaskBase.model_fields))
              for kind, cls in TASK_KINDS.items()]
_SECTIONS += [
    ("sim", Sim, "sim.", ()),
    ("sim.disturbances[]", Disturbance, "sim.disturbances[].", ()),
    ("sim.mocap", SimMocap, "sim.mocap.", ()),
    ("sim.wind", Wind, "sim.wind.", ()),
    ("sim.truth", Truth, "sim.truth.", ()),
    ("sim.truth.vehicles[]", TruthVehicle, "sim.truth.vehicles[].", ()),
    ("sim.truth.load", TruthLoad, "sim.truth.load.", ()),
]


def describe_reference() -> str:
    """The field reference (markdown), from the models' Field descriptions."""
    parts = []
    for title, model, prefix, skip in _SECTIONS:
        doc = (model.__doc__ or "").strip().split("\n\n")[0].replace("\n", " ")
        parts.append(f"### {title}\n\n{doc}\n\n{_table(_rows(model, prefix, skip))}")
    return "\n".join(parts)


_GUIDE = """\
# Mission files

<!-- Generated by `python -m offboard.mission.loader --describe > docs/missions.md`; edit the Field
descriptions in offboard/mission/schema.py (and the guide text in offboard/mission/loader.py). -->

A mission is one YAML file in `missions/`: the vehicles, the load, the gains, the failsafes and
an ordered list of tasks. The ground station flies it (`offboard fly`), the simulator flies it
too (`offboard sim`, which also reads the `sim:` section). Check a file before flying:

    python -m offboard.mission.loader missions/fig07.yaml

Every problem is reported at once, each as `file:line:column: field.path: what was expected`:

    missions/fig09.yaml:41:7: tasks[2].radius_m: expected a number > 0, got -1

## Conventions

- World frame ENU-like, **z up, z = 0 the floor** (the Vicon frame). SI units, said in the
  names (`_m`, `_s`, `_m_s`, `_rad_s`, `_kg`); angles a person types are degrees (`_deg`).
- **Positions in tasks are positions of the load** (the paper's waypoints and circles are load
  references). The runner places the vehicles above it: one vehicle straight above by the
  cable length; two or more on a cone of half-angle `load.formation_half_angle_deg` around
  the axis `load.formation_axis_deg` (in a circle: in the radial plane, eqs. 21-23).
- Tasks run in order; each starts where the previous one left the load. The first task is a
  `takeoff` (unless `sim.start: hovering`), the last a `land`. Where the load's position is
  known before flight (after a `waypoint`, a `hold` at `position_m`, a `circle`), a `hold`'s
  `position_m` must equal it and a `circle` must start on its circle (with two or more
  vehicles where the formation is radial, e.g. `centre_m + [radius_m, 0]` for
  `formation_axis_deg: 0`): otherwise the runner inserts an automatic move that the mission's
  timeline, and the mission times of pokes, do not include. Move with a `waypoint`
  (`profile: step` for a deliberate jump, as in the paper's Figs. 8, 12, 13).
- `swing_control: on|off` is the state at the start of each task (default off, no carry-over);
  `switches` change it at times relative to the task start. Bare `on`/`off` are YAML 1.1
  booleans; booleans and quoted strings are both accepted.
- Swing gains are positive and **damp**: the project's sign of eq. 16 is
  `a_L = +K_pL (rho - rho_des) + K_dL (rho' - rho'_des)`, rho the load relative to the vehicle
  (the printed eq. 16 has the opposite sign and pumps energy into the swing).
- Default gains (`gains:`) suit the paper's hardware (m_Q 0.5 kg, L 1 m); tune them in one
  place, `offboard/mission/schema.py` class `Gains`, or per mission.
- Durations: every task's duration is known before flight except a `waypoint` given by its
  peak `speed_m_s` whose start depends on where the vehicles took off (x, y after a
  `takeoff` are wherever the vehicles stood).
- Mission times (`sim.disturbances[].at_s`) count from the start of the first task; switch
  times (`tasks[].switches[].at_s`) from the start of their task.
- Unknown keys are errors (a typo is never silently ignored). A bare `1e-3` is read as a
  number (YAML 1.1 would read a string). A key given twice is an error.

## A small mission

```yaml
name: hold-and-poke
description: one vehicle, a poke with swing control off, then on
vehicles:
  - name: q1
    mocap_body: quad1
    connection: udpin://0.0.0.0:14540
    mass_kg: 0.5
    hover_thrust: 0.5
load:
  mocap_body: load
  mass_kg: 0.022
  cable_lengths_m: [1.0]
tasks:
  - kind: takeoff
    height_m: 1.0
  - kind: hold
    position_m: [0, 0, 1.0]
    duration_s: 30
    swing_control: off
    switches:
      - {at_s: 15, swing_control: on}
  - kind: land
sim:
  disturbances:
    - {at_s: 10, body: load, swing_deg: 15}
```

## Shipped missions

| file | paper | what |
|---|---|---|
| `fig07.yaml` | Fig. 7 | 1 vehicle: hold at (0, 0, 1), 3 pokes swing off, switch on, 3 pokes |
| `fig08.yaml` | Fig. 8 | 1 vehicle: step waypoints (1, 1) -> (-1, -1) -> (1, 1), off then on |
| `fig09.yaml` | Fig. 9 | 1 vehicle: circle r = 1 m, 1.25 rad/s |
| `fig10.yaml` | Fig. 10 | 2 vehicles: hold, 3 pokes, swing off |
| `fig11.yaml` | Fig. 11 | 2 vehicles: hold, 3 pokes, swing on |
| `fig12.yaml` | Fig. 12 | 2 vehicles: step waypoints, swing off |
| `fig13.yaml` | Fig. 13 | 2 vehicles: step waypoints, swing on |
| `fig14.yaml` | Fig. 14 | 2 vehicles: circle r = 1 m, 0.75 rad/s |
| `demo.yaml` | - | 1 vehicle, about 60 s: poke, switch on, waypoint, circle, land |

## Reference

"""


def describe_markdown() -> str:
    """The whole of docs/missions.md: the guide and the field reference."""
    return _GUIDE + describe_reference()


# --------------------------------------------------------------------------------------------
# Command line
# --------------------------------------------------------------------------------------------


def _summary(mission: Mission) -> str:
    n = len(mission.vehicles)
    total = mission.duration_s
    duration = "duration depends on the flight" if total is None else f"{total:.1f} s"
    return (f"{mission.name}: {n} vehicle{'s' if n > 1 else ''}, {len(mission.tasks)} tasks, "
            f"{duration}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m offboard.mission.loader",
                                     description="Check mission files or print the reference.")
    parser.add_argument("files", nargs="*", help="mission files to check")
    parser.add_argument("--describe", action="store_true",
                        help="print docs/missions.md (guide and field reference) to stdout")
    args = parser.parse_args(argv)
    if args.describe:
        sys.stdout.write(describe_markdown())
        return 0
    if not args.files:
        parser.print_usage()
        return 2
    status = 0
    for name in args.files:
        try:
            mission = load_mission(name)
        except MissionError as exc:
            print(exc)
            status = 1
        else:
            print(f"{name}: ok: {_summary(mission)}")
    return status


if __name__ == "__main__":
    sys.exit(main())
