"""A rig file (`offboard identify --out RIG.yaml`) laid over a mission's `sim.truth`.

The rig file's `vehicles` (hover_thrust, attitude_time_constant_s, ...: in the order of the
mission's vehicles) and `load` (cable_lengths_m, drag_n_s2_m2, ...) use sim.truth's field
names; its `identified:` section (uncertainties, windows) is provenance and is not applied.
The result is what the simulators fly; the controller keeps the mission's declared values
(paste the estimates into the mission's vehicles/load for the controller to use them).
"""

from __future__ import annotations

import copy

import yaml

from offboard.mission.fields import Issue, MissionError


def load_rig(path: str) -> dict:
    """The rig file's vehicles/load sections; MissionError naming the file on bad input."""
    from offboard.mission.paths import InputError, read_bounded

    try:
        doc = yaml.safe_load(read_bounded(path).decode("utf-8-sig"))
    except InputError as exc:
        raise MissionError([Issue((), f"cannot read the rig file: {exc.reason}", path)]) \
            from None
    except UnicodeDecodeError:
        raise MissionError([Issue((), "not UTF-8 text", path)]) from None
    except OSError as exc:
        raise MissionError([Issue((), f"cannot read the rig file: {exc.strerror}", path)]) \
            from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        raise MissionError([Issue((), f"YAML syntax: {getattr(exc, 'problem', exc)}", path,
                                  None if mark is None else mark.line + 1,
                                  None if mark is None else mark.column + 1)]) from None
    if not isinstance(doc, dict) or not ({"vehicles", "load"} & set(doc)):
        raise MissionError([Issue((), "expected a rig file with `vehicles:` and/or `load:` "
                                  "(as offboard identify --out writes)", path)])
    unknown = set(doc) - {"vehicles", "load", "identified"}
    if unknown:
        raise MissionError([Issue((k,), "unknown section (expected vehicles, load, identified)",
                                  path) for k in sorted(unknown)])
    return {"vehicles": doc.get("vehicles") or [], "load": doc.get("load") or {}}


def with_rig(data: dict, rig: dict, rig_path: str = "RIG.yaml") -> dict:
    """Mission data with the rig's values written into sim.truth (field by field over any
    truth the mission states). Validate the result like a mission to check the values."""
    vehicles = rig.get("vehicles") or []
    n = len(data.get("vehicles") or [])
    if vehicles and len(vehicles) != n:
        raise MissionError([Issue(("vehicles",), f"the rig file has {len(vehicles)} vehicle(s), "
                                  f"the mission {n}", rig_path)])
    out = copy.deepcopy(data)
    sim = out.setdefault("sim", {}) or {}
    out["sim"] = sim
    truth = sim.setdefault("truth", {}) or {}
    sim["truth"] = truth
    if vehicles:
        have = list(truth.get("vehicles") or [{} for _ in range(n)])
        have += [{} for _ in range(n - len(have))]
        truth["vehicles"] = [{**(have[i] or {}), **(vehicles[i] or {})} for i in range(n)]
    if rig.get("load"):
        truth["load"] = {**(truth.get("load") or {}), **rig["load"]}
    return out


def differences(mission, rig: dict) -> list[str]:
    """Where the rig differs from what the mission declares (the controller's values)."""
    lines = []
    for i, (v, r) in enumerate(zip(mission.vehicles, rig.get("vehicles") or [])):
        h = (r or {}).get("hover_thrust")
        if h is not None and abs(h - v.hover_thrust) > 0.005:
            lines.append(f"vehicles[{i}].hover_thrust: rig {h:g}, mission {v.hover_thrust:g}")
    lengths = (rig.get("load") or {}).get("cable_lengths_m")
    if lengths:
        for i, (a, b) in enumerate(zip(lengths, mission.load.cable_lengths_m)):
            if abs(a - b) > 0.005:
                lines.append(f"load.cable_lengths_m[{i}]: rig {a:g} m, mission {b:g} m")
    return lines


def mission_with_rig(data: dict, rig_path: str):
    """(mission data, validated Mission) with the rig file's values as sim.truth; MissionError
    whose issues name the rig file (and the sim.truth field) when they do not validate."""
    from pydantic import ValidationError

    from offboard.mission.loader import Mission, _issue_from_pydantic
    from offboard.mission.yaml_lines import LocatedData

    rig = load_rig(rig_path)
    out = with_rig(data, rig, rig_path)
    try:
        return out, Mission.model_validate(out), rig
    except ValidationError as exc:
        issues = [_issue_from_pydantic(e, LocatedData(out)) for e in exc.errors(include_url=False)]
    except MissionError as exc:
        issues = list(exc.issues)
    raise MissionError([Issue(i.loc, i.message, rig_path) for i in issues])

