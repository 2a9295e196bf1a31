"""YAML text -> plain Python data, plus the line and column of every mapping key and list item.

Pure: takes a string, returns data. Used by :mod:`offboard.mission.loader` so that a schema error found
at a data path (``("tasks", 2, "radius_m")``) can be reported at ``file:41:7``.

Why not ``yaml.safe_load``: it forgets where things came from, silently keeps the last of two
duplicate keys, and turns a bare ``on:`` *key* into ``True``. Here the node tree is composed with
a :class:`yaml.SafeLoader` (anchors, aliases and ``<<`` merges work as usual) and converted by
hand, recording ``Mark(line, column)`` (1-based) for:

- every mapping key, at the key (``path + (key,)``);
- every list item, at the item (``path + (index,)``);
- the document itself at ``()``.

Scalars are constructed by the SafeLoader (YAML 1.1: bare ``on``/``off``/``yes``/``no`` are
booleans), with one fix: bare ``1e-3`` (no dot, so a *string* in YAML 1.1) becomes a float,
because that is what every lab user means by it. Quoted scalars stay strings.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any

import yaml
from yaml.nodes import MappingNode, Node, ScalarNode, SequenceNode

__all__ = [
    "Mark",
    "Path",
    "LocatedData",
    "YamlSyntaxError",
    "load_located",
    "format_path",
    "show_value",
]

Path = tuple[str | int, ...]

# Guards against hostile or broken input (alias "billion laughs", deep nesting): a mission is a
# few hundred nodes, so these limits never bite a real file.
_MAX_NODES = 200_000
_MAX_DEPTH = 64

_STR_TAG = "tag:yaml.org,2002:str"
# A float as people write it, including YAML 1.1's dot-less exponent form "1e-3".
_FLOAT_RE = re.compile(r"^[-+]?(?:\d+\.?\d*|\.\d+)[eE][-+]?\d+$")


@dataclass(frozen=True)
class Mark:
    """A position in the YAML text, 1-based line and column."""

    line: int
    column: int


class YamlSyntaxError(Exception):
    """The text is not a usable YAML document; ``line``/``column`` are 1-based (or None)."""

    def __init__(self, message: str, line: int | None = None, column: int | None = None):
        super().__init__(message)
        self.message = message
        self.line = line
        self.column = column


@dataclass
class LocatedData:
    """The document as plain data (dicts, lists, scalars) and the marks of its keys and items."""

    data: Any
    marks: dict[Path, Mark] = field(default_factory=dict)

    def locate(self, path: Path) -> Mark | None:
        """Mark of ``path`` or of its longest recorded prefix (the parent of a missing key)."""
        for cut in range(len(path), -1, -1):
            mark = self.marks.get(tuple(path[:cut]))
            if mark is not None:
                return mark
        return None


def format_path(path: Path) -> str:
    """``("tasks", 2, "radius_m")`` -> ``"tasks[2].radius_m"``; ``()`` -> ``""``."""
    out = ""
    for part in path:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


def show_value(value: Any, limit: int = 40) -> str:
    """A short YAML-ish rendering of an input value for error messages."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        try:
            text = str(value)
        except ValueError:  # more digits than Python will print
            return "a huge integer"
    elif isinstance(value, float):
        text = repr(value) if math.isfinite(value) else str(value)
        if text.endswith(".0"):
            text = text[:-2]
    elif isinstance(value, str):
        # one line whatever the value holds: a message is one line per issue (a block scalar
        # where a list belongs once split one issue over several)
        text = '"' + "".join(c if c.isprintable() else c.encode("unicode_escape").decode()
                             for c in value.replace('"', '\\"')) + '"'
    elif isinstance(value, dict):
        return "a mapping"
    elif isinstance(value, (list, tuple)):
        text = "[" + ", ".join(show_value(v, limit) for v in value[:8])
        text += ", ...]" if len(value) > 8 else "]"
    else:
        text = f"a {type(value).__name__}"
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _mark(node: Node) -> Mark:
    return Mark(node.start_mark.line + 1, node.start_mark.column + 1)


def _error_at(message: str, node: Node) -> YamlSyntaxError:
    mark = _mark(node)
    return YamlSyntaxError(message, mark.line, mark.column)


class _Loader(yaml.SafeLoader):
    """SafeLoader; only its composer and scalar constructors are used."""


class _Converter:
    def __init__(self, loader: _Loader):
        self.loader = loader
        self.marks: dict[Path, Mark] = {}
        self.count = 0
        self.active: set[int] = set()  # ids of collection nodes being converted (alias cycles)

    def convert(self, node: Node, path: Path) -> Any:
        self.count += 1
        if self.count > _MAX_NODES:
            raise _error_at("document too large (alias expansion?)", node)
        if len(path) > _MAX_DEPTH:
            raise _error_at("nesting too deep", node)
        if isinstance(node, ScalarNode):
            return self.scalar(node)
        if id(node) in self.active:
            raise _error_at("recursive alias", node)
        self.active.add(id(node))
        try:
            if isinstance(node, SequenceNode):
                return self.sequence(node, path)
            if isinstance(node, MappingNode):
                return self.mapping(node, path)
            raise _error_at(f"unsupported YAML node {type(node).__name__}", node)
        finally:
            self.active.discard(id(node))

    def scalar(self, node: ScalarNode) -> Any:
        if node.tag == _STR_TAG and node.style is None and _FLOAT_RE.match(node.value):
            return float(node.value)
        try:
            return self.loader.construct_object(node, deep=True)
        except yaml.MarkedYAMLError as exc:
            raise _error_at(str(exc.problem or exc), node) from None
        except (ValueError, TypeError, OverflowError) as exc:  # e.g. an int with 5000 digits
            raise _error_at(f"cannot read value: {exc}", node) from None

    def sequence(self, node: SequenceNode, path: Path) -> list[Any]:
        out = []
        for index, item in enumerate(node.value):
            item_path = path + (index,)
            self.marks[item_path] = _mark(item)
            out.append(self.convert(item, item_path))
        return out

    def mapping(self, node: MappingNode, path: Path) -> dict[str, Any]:
        try:
            self.loader.flatten_mapping(node)  # resolves "<<: *anchor" merges in place
        except yaml.MarkedYAMLError as exc:
            raise _error_at(str(exc.problem or exc), node) from None
        out: dict[str, Any] = {}
        for key_node, value_node in node.value:
            if not isinstance(key_node, ScalarNode):
                raise _error_at("a key must be a plain name, not a list or mapping", key_node)
            # The key's source text, not its YAML 1.1 value: a key "on" stays "on", "1" stays "1".
            key = key_node.value
            key_path = path + (key,)
            if key in out:
                first = self.marks[key_path]
                raise _error_at(
                    f"duplicate key {key!r} (first given at line {first.line})", key_node
                )
            self.marks[key_path] = _mark(key_node)
            out[key] = self.convert(value_node, key_path)
        return out


def load_located(text: str) -> LocatedData:
    """Parse one YAML document. Raises :class:`YamlSyntaxError` with a 1-based line and column.

    An empty document gives ``LocatedData(None)``.
    """
    loader: _Loader | None = None
    try:
        try:
            loader = _Loader(text)  # the reader checks the characters here
            root = loader.get_single_node()
        except yaml.MarkedYAMLError as exc:
            mark = exc.problem_mark or exc.context_mark
            message = " ".join(p for p in (exc.context, exc.problem) if p) or str(exc)
            if mark is None:
                raise YamlSyntaxError(message) from None
            raise YamlSyntaxError(message, mark.line + 1, mark.column + 1) from None
        except yaml.reader.ReaderError as exc:  # a control character
            line = text.count("\n", 0, exc.position) + 1
            column = exc.position - (text.rfind("\n", 0, exc.position) + 1) + 1
            char = chr(exc.character) if isinstance(exc.character, int) else exc.character
            raise YamlSyntaxError(f"unacceptable character {char!r}", line, column) from None
        except yaml.YAMLError as exc:
            raise YamlSyntaxError(str(exc)) from None
        except RecursionError:
            raise YamlSyntaxError("nesting too deep") from None
        if root is None:
            return LocatedData(None, {(): Mark(1, 1)})
        converter = _Converter(loader)
        converter.marks[()] = _mark(root)
        try:
            data = converter.convert(root, ())
        except RecursionError:
            raise YamlSyntaxError("nesting too deep") from None
        return LocatedData(data, converter.marks)
    finally:
        if loader is not None:
            loader.dispose()
