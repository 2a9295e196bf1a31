"""The house rules, checked over the source tree with `ast`: dependencies point one way, no
import circle among the project's modules, no module over 900 lines, matplotlib only where a
figure is drawn."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("offboard", "mocap_input", "sitl_plant")
MAX_LINES = 900

# offboard's rooms, lowest first: a room may import only from rooms at or below its level
LEVELS = {"core": 0, "mission": 1, "analysis": 2, "sim": 3, "flight": 3, "live": 3,
          "studies": 4, "cli": 5}


def _modules() -> dict[str, Path]:
    mods = {}
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            rel = path.relative_to(ROOT).with_suffix("")
            parts = list(rel.parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            mods[".".join(parts)] = path
    return mods


def _imports(name: str, path: Path, mods: dict[str, Path]) -> set[str]:
    """Project modules that `name` imports (anywhere in the file, late imports included)."""
    tree = ast.parse(path.read_text(), str(path))
    is_pkg = path.name == "__init__.py"
    found = set()
    for node in ast.walk(tree):
        targets = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                pkg = name.split(".") if is_pkg else name.split(".")[:-1]
                pkg = pkg[:len(pkg) - (node.level - 1)]
                base = ".".join(pkg + ([base] if base else []))
            targets = [base] + [f"{base}.{a.name}" for a in node.names]
        for t in targets:
            while t and t not in mods:
                t = t.rpartition(".")[0]
            if t and t != name:
                found.add(t)
    return found


def _graph():
    mods = _modules()
    return {m: _imports(m, p, mods) for m, p in mods.items()}


def _room(module: str):
    parts = module.split(".")
    if parts[0] != "offboard" or len(parts) < 2:
        return None
    return parts[1]


def test_no_import_circle():
    graph = _graph()
    # strongly connected components (Tarjan); package __init__ re-exports count as imports
    index, low, stack, on, cycles = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            # a package importing its own submodule (re-export) is not a circle
            if len(comp) > 1 and not _only_package_reexports(comp, graph):
                cycles.append(sorted(comp))

    sys.setrecursionlimit(10000)
    for v in graph:
        if v not in index:
            visit(v)
    assert not cycles, f"import circles: {cycles}"


def _only_package_reexports(comp, graph) -> bool:
    without = {m: {w for w in graph[m] if not w.startswith(m + ".")} for m in comp}
    # drop the package -> submodule edges and see whether the component still closes
    reach = {m: set() for m in comp}
    for m in comp:
        todo = list(without[m] & set(comp))
        while todo:
            w = todo.pop()
            if w not in reach[m]:
                reach[m].add(w)
                todo.extend(without[w] & set(comp))
    return not any(m in reach[m] for m in comp)


def test_dependencies_point_one_way():
    bad = []
    for m, deps in _graph().items():
        room = _room(m)
        if m.startswith("sitl_plant") or m.startswith("mocap_input"):
            for d in deps:
                r = _room(d)
                if m.startswith("mocap_input") and d.startswith("offboard"):
                    bad.append(f"{m} -> {d} (mocap_input stands below offboard)")
                if m.startswith("sitl_plant") and r not in (None, "core", "mission", "analysis"):
                    bad.append(f"{m} -> {d} (the plant may use core, mission, analysis only)")
            continue
        if room is None:
            continue
        for d in deps:
            r = _room(d)
            if r is None:
                continue
            if LEVELS.get(r, 9) > LEVELS.get(room, 9) or (
                    LEVELS.get(r) == LEVELS.get(room) and r != room):
                bad.append(f"{m} ({room}) -> {d} ({r})")
    assert not bad, "imports against the direction core <- mission <- analysis <- sim/flight " \
                    "<- studies <- cli:\n" + "\n".join(sorted(bad))


@pytest.mark.parametrize("argv", [["check", "missions/fig07.yaml"],
                                  ["sim", "missions/fig09.yaml"]])
def test_check_and_sim_without_plot_do_not_import_matplotlib(argv):
    code = ("import sys, runpy; sys.argv = ['offboard'] + %r\n"
            "from offboard import cli\n"
            "try:\n    rc = cli.main(sys.argv[1:])\nexcept SystemExit as e:\n    rc = e.code\n"
            "print('MPL' if 'matplotlib' in sys.modules else 'NOMPL', rc)\n") % (argv,)
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, timeout=120)
    last = out.stdout.strip().splitlines()[-1]
    assert last.split()[0] == "NOMPL", (out.stdout[-500:], out.stderr[-500:])
    assert last.split()[1] in ("0", "None"), last
def test_no_module_over_900_lines():
    long = {m: n for m, p in _modules().items()
            if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert not long, f"modules over {MAX_LINES} lines: {long}"


