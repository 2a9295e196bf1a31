"""Gains files: a YAML mapping with a `gains:` section (and optionally `control:`) that overrides
a mission's for one run (`offboard sim|fly MISSION --gains FILE`; `offboard tune` writes them).

A gains file is validated like the mission: it may hold only `gains:` and `control:`, each field
as the mission's schema has it; the mission with the file laid over it (field by field: what the
file does not name keeps the mission's value) is validated again, cross-checks included. Every
problem names the file it is in, line, column and field:
``out/gains.yaml:3:7: gains.kp: expected a number > 0, got -1``.
"""

from __future__ import annotations

from typing import Any

from pydantic import ValidationError

from offboard.mission.fields import Issue, MissionError
from offboard.mission.loader import _issue_from_pydantic, parse_mission
from offboard.mission.schema import Mission
from offboard.mission.yaml_lines import LocatedData, YamlSyntaxError, load_located

__all__ = ["GAINS_SECTIONS", "read_gains_file", "lay_gains", "with_gains",
           "load_mission_with_gains"]

GAINS_SECTIONS = ("gains", "control")


def _read_text(path: str) -> str:
    from offboard.mission.paths import InputError, read_bounded

    try:
        raw = read_bounded(path)
    except InputError as exc:
        raise MissionError([Issue((), f"cannot read the file: {exc.reason}", path)]) from None
    except OSError as exc:
        raise MissionError([Issue((), f"cannot read the file: {exc.strerror or exc}", path)])
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        raise MissionError([Issue((), "not UTF-8 text", path, line, 1)]) from None


def _located(text: str, path: str) -> LocatedData:
    try:
        return load_located(text)
    except YamlSyntaxError as exc:
        raise MissionError([Issue((), f"YAML syntax: {exc.message}", path, exc.line,
                                  exc.column)]) from None


def read_gains_file(path: str) -> tuple[dict, LocatedData]:
    """The file's `gains:`/`control:` mapping as plain data and where each key is in the file.

    Checks the shape only (a mapping of those sections, each a mapping); the values are
    validated against a mission by :func:`with_gains`.
    """
    located = _located(_read_text(path), path)
    data = located.data
    where = lambda loc: located.locate(loc)  # noqa: E731

    def issue(loc, message):
        mark = where(loc)
        return Issue(loc, message, path, mark.line if mark else 1, mark.column if mark else 1)

    if not isinstance(data, dict) or not data:
        raise MissionError([issue((), "expected a mapping with a gains: section (and "
                                      "optionally control:), as offboard tune writes it")])
    problems = []
    for key, value in data.items():
        if key not in GAINS_SECTIONS:
            problems.append(issue((key,), "unknown section in a gains file (expected gains "
                                          "and optionally control)"))
        elif not isinstance(value, dict):
            problems.append(issue((key,), "expected a mapping of fields (key: value)"))
    if problems:
        raise MissionError(problems)
    return data, located


def _merge(base: Any, over: Any) -> Any:
    if isinstance(base, dict) and isinstance(over, dict):
        out = dict(base)
        for k, v in over.items():
            out[k] = _merge(base.get(k), v) if k in base else v
        return out
    return over


def _depth(located: LocatedData, loc) -> int:
    """Length of the longest prefix of `loc` that `located` has a mark for (-1: none)."""
    for cut in range(len(loc), -1, -1):
        if tuple(loc[:cut]) in located.marks:
            return cut
    return -1


def lay_gains(mission_data: dict, overrides: dict) -> dict:
    """The mission (plain data) with the `gains:` and `control:` entries of `overrides` laid
    over its own (field by field; anything else in `overrides` is ignored). Not validated."""
    return _merge(mission_data, {k: v for k, v in overrides.items() if k in GAINS_SECTIONS})


def with_gains(mission_data: dict, overrides: dict, *, mission_file: str = "<mission>",
               mission_located: LocatedData | None = None, gains_file: str = "<gains>",
               gains_located: LocatedData | None = None) -> Mission:
    """The mission (plain data) with `overrides` ({"gains": {...}, "control": {...}}) laid over
    it, validated. Raises MissionError; each issue names the file its field is in."""
    merged = lay_gains(mission_data, overrides)
    try:
        return Mission.model_validate(merged)
    except ValidationError as exc:
        issues = [_issue_from_pydantic(e, LocatedData(merged)) for e in
                  exc.errors(include_url=False)]
    except MissionError as exc:  # cross-field checks
        issues = list(exc.issues)
    placed = {}
    for i in issues:
        in_gains = i.loc and i.loc[0] in overrides and (
            gains_located is None or mission_located is None or
            _depth(gains_located, i.loc) >= _depth(mission_located, i.loc))
        file, located = ((gains_file, gains_located) if in_gains
                         else (mission_file, mission_located))
        mark = located.locate(i.loc) if located is not None else None
        placed.setdefault((i.loc, i.message), Issue(i.loc, i.message, file,
                                                    mark.line if mark else None,
                                                    mark.column if mark else None))
    raise MissionError(sorted(placed.values(), key=lambda i: (i.file != gains_file,
                                                              i.line or 0, i.column or 0)))


def load_mission_with_gains(mission_path: str, gains_path: str) -> Mission:
    """`load_mission(mission_path)` with the gains file laid over it (both validated)."""
    text = _read_text(mission_path)
    parse_mission(text, mission_path)  # the mission's own problems first, as offboard check
    overrides, gains_located = read_gains_file(gains_path)
    mission_located = _located(text, mission_path)
    return with_gains(mission_located.data, overrides, mission_file=mission_path,
                      mission_located=mission_located, gains_file=gains_path,
                      gains_located=gains_located)
