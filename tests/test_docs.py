"""Docs that cannot rot: every command line and relative link in README.md and docs/*.md.

Each `offboard ...` and `sitl-plant ...` line of a shell code block, and each inline code
span that starts with one, is parsed by the real argparse parsers (offboard.cli.build_parser,
sitl_plant.cli's run and client parsers): the subcommand and every flag must exist and the
required arguments be given. Nothing is run or flown. Placeholders (MISSION, LOG, DIR, N) are
accepted: a string argument takes any word, and an upper-case word after an int or float
option stands for a number. An inline span of just the program and a subcommand
(`offboard fly`) names the command: only the subcommand is checked. Text inside HTML comments
(the `<!-- TODO(...) -->` placeholders other branches fill in) is not checked.

Every relative link must name a file that exists, and its #anchor a heading of that file.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import re
import shlex
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PROGRAMS = ("offboard", "sitl-plant")
SHELL_LANGS = ("", "sh", "bash", "shell", "console")
SHELL_BREAKS = ("|", "||", "&&", ";", "&")
PLACEHOLDER = re.compile(r"^[A-Z][A-Z0-9_]*$")
COMMENT = re.compile(r"<!--.*?-->", re.S)
FENCE = re.compile(r"^(```|~~~)\s*([\w+-]*)[^\n]*\n(.*?)^\1\s*$", re.S | re.M)
INLINE = re.compile(r"`([^`\n]+)`")
LINK = re.compile(r"\[[^\]\n]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")


def doc_files() -> list[Path]:
    return [ROOT / "README.md"] + sorted((ROOT / "docs").glob("*.md"))


# ----------------------------------------------------------------------- command lines
def extract_commands(text: str) -> list[tuple[str, bool]]:
    """(command line, whether it is an inline span) for every offboard/sitl-plant line."""
    text = COMMENT.sub("", text)
    found: list[tuple[str, bool]] = []
    for m in FENCE.finditer(text):
        if m.group(2).lower() in SHELL_LANGS:
            block = re.sub(r"\\\n\s*", " ", m.group(3))  # continuation lines joined
            for line in block.splitlines():
                found += [(c, False) for c in _commands_in(line.strip().removeprefix("$ "))]
    prose = FENCE.sub("", text)
    for m in INLINE.finditer(prose):
        found += [(c, True) for c in _commands_in(m.group(1))]
    return found


def _commands_in(line: str) -> list[str]:
    """The offboard/sitl-plant commands of one shell line, split at pipes and `&&`, the
    program's path prefix (.venv/bin/) stripped; also inside `sh -c '...'`."""
    try:
        tokens = shlex.split(line, comments=True)
    except ValueError:
        return []
    out, segment = [], []
    for tok in tokens + [";"]:
        if tok in SHELL_BREAKS or tok.startswith((">", "2>", "<")):
            out += _command_of(segment)
            segment = [] if tok in SHELL_BREAKS else [None]  # a redirect ends the command
        elif segment[-1:] != [None]:
            segment.append(tok)
    return out


def _command_of(segment: list) -> list[str]:
    segment = [t for t in segment if t is not None]
    for j, tok in enumerate(segment):
        if tok == "-c" and j + 1 < len(segment):  # sh -c '... && offboard fly ...'
            return _commands_in(segment[j + 1])
    while segment and (re.match(r"^\w+=", segment[0]) or segment[0] in ("nice", "time")):
        segment = segment[3:] if segment[0] == "nice" and segment[1:2] == ["-n"] else segment[1:]
    if not segment:
        return []
    prog = segment[0].rsplit("/", 1)[-1]
    if prog not in PROGRAMS:
        return []
    return [shlex.join([prog] + segment[1:])]


def _parsers(prog: str, args: list[str]) -> tuple[argparse.ArgumentParser, list]:
    """The parser for a command line and every parser whose options apply to it."""
    if prog == "offboard":
        from offboard.cli import build_parser

        top = build_parser()
        subs = next(a for a in top._actions if isinstance(a, argparse._SubParsersAction))
        sub = subs.choices.get(args[0]) if args else None
        return top, [top] + ([sub] if sub is not None else [])
    from sitl_plant import cli

    if args and args[0] in cli._CLIENT_CMDS:
        parser = cli._client_parser(args[0])
        return parser, [parser]
    parser = cli._run_parser()
    return parser, [parser]


def _numbers_for_placeholders(args: list[str], parsers: list) -> list[str]:
    """`--budget N` -> `--budget 1`: a placeholder after an int or float option."""
    typed = {opt for p in parsers for a in p._actions if a.type in (int, float)
             for opt in a.option_strings}
    out = list(args)
    for i, tok in enumerate(out):
        name, eq, value = tok.partition("=")
        if eq and name in typed and PLACEHOLDER.match(value):
            out[i] = f"{name}=1"
        elif tok in typed and i + 1 < len(out) and PLACEHOLDER.match(out[i + 1]):
            out[i + 1] = "1"
    return out


def check_command(line: str, name_only: bool = False) -> str | None:
    """None if the real parser takes `line`, else what it said. name_only: `PROG SUB`."""
    prog, *args = shlex.split(line)
    if prog == "sitl-plant":
        from sitl_plant import cli

        args = cli._glue_negative_vectors(args)
        if args[:1] == ["run"]:
            args = args[1:]
    parser, parsers = _parsers(prog, args)
    for p in parsers:  # a doc spells a flag out: `--see` would still parse, and rot
        p.allow_abbrev = False
    if prog == "sitl-plant" and parser.prog != "sitl-plant":
        args = args[1:]  # a client subcommand's own parser takes what follows it
    if name_only:
        if not args:
            return None
        if prog == "offboard" and len(parsers) < 2:
            return f"{line}: no subcommand {args[0]!r}"
        if prog == "sitl-plant" and parser.prog == "sitl-plant" and args and \
                not args[0].startswith("-"):
            return f"{line}: no subcommand {args[0]!r}"
        return None
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            parser.parse_args(_numbers_for_placeholders(args, parsers))
    except SystemExit as exc:
        if exc.code not in (0, None):  # 0: --help
            return f"{line}: {err.getvalue().strip().splitlines()[-1]}"
    return None


def _is_name_only(line: str, inline: bool) -> bool:
    tokens = shlex.split(line)
    return inline and (len(tokens) == 1 or len(tokens) == 2 and not tokens[1].startswith("-"))


# ----------------------------------------------------------------------------- links
def slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"`|\*\*|\[([^\]]*)\]\([^)]*\)", r"\1", heading.strip()).lower()
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def anchors(path: Path) -> set[str]:
    text = FENCE.sub("", COMMENT.sub("", path.read_text()))
    seen: dict[str, int] = {}
    out = set()
    for m in re.finditer(r"^#{1,6}\s+(.+?)\s*#*\s*$", text, re.M):
        s = slug(m.group(1))
        n = seen.get(s, 0)
        seen[s] = n + 1
        out.add(s if n == 0 else f"{s}-{n}")
    return out


def broken_links(path: Path) -> list[str]:
    text = FENCE.sub("", COMMENT.sub("", path.read_text()))
    bad = []
    for m in LINK.finditer(text):
        target = m.group(1)
        if re.match(r"^[a-z][a-z0-9+.-]*:", target):  # https:, mailto:, ws:
            continue
        file_part, _, anchor = target.partition("#")
        dest = (path.parent / file_part).resolve() if file_part else path
        if not dest.exists():
            bad.append(f"{path.name}: {target}: no such file")
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            bad.append(f"{path.name}: {target}: no heading #{anchor} in {dest.name}")
    return bad


# ----------------------------------------------------------------------------- tests
def _all_commands():
    return [(p.relative_to(ROOT).as_posix(), line, inline)
            for p in doc_files() for line, inline in extract_commands(p.read_text())]


def test_the_docs_hold_commands_to_check():
    commands = _all_commands()
    progs = {shlex.split(c)[0] for _, c, _ in commands}
    assert progs == set(PROGRAMS), progs
    assert len(commands) > 40, len(commands)


def test_every_documented_command_parses():
    bad = [f"{doc}: {err}" for doc, line, inline in _all_commands()
           if (err := check_command(line, _is_name_only(line, inline)))]
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("path", doc_files(), ids=lambda p: p.name)
def test_relative_links_resolve(path):
    assert not broken_links(path)


def test_every_subcommand_help_names_a_guide_that_exists():
    from offboard.cli import build_parser

    top = build_parser()
    subs = next(a for a in top._actions if isinstance(a, argparse._SubParsersAction))
    missing = []
    for name, parser in [("offboard", top)] + sorted(subs.choices.items()):
        m = re.search(r"Guide: (docs/[\w.-]+\.md|README\.md)", parser.epilog or "")
        if m is None:
            missing.append(f"{name}: no 'Guide: docs/x.md' in its epilog")
        elif not (ROOT / m.group(1)).exists():
            missing.append(f"{name}: {m.group(1)} does not exist")
    assert not missing, "\n".join(missing)


# ------------------------------------------------------------- the checker checked
@pytest.mark.parametrize("line", [
    "offboard fly missions/demo.yaml --no-such-flag",   # a flag that does not exist
    "offboard flyy missions/demo.yaml",                 # a subcommand that does not exist
    "offboard identify --out rig.yaml",                 # the required LOG missing
    "offboard ctl swing on --port notanumber",          # a value of the wrong type
    "offboard tune MISSION --sampler random",           # not one of the choices
    "offboard sim MISSION --see 3",                     # an abbreviation of --seed
    "sitl-plant --vehicles 2 --mocap vrpn",
    "sitl-plant silence --vehicle q1",                  # --duration required
    "sitl-plant poke --body load --velocity 1,0,0",     # a flag of another subcommand
])
def test_checker_rejects_a_wrong_command(line):
    assert check_command(line) is not None


@pytest.mark.parametrize("line", [
    "offboard fly MISSION --sitl --log LOG --ctl-port PORT",
    "offboard tune MISSION --budget N --draw-factor=F --start GAINS.yaml",
    "offboard check missions/*.yaml",
    "offboard fly --help",
    "sitl-plant run --vehicles N --mocap natnet",
    "sitl-plant poke --impulse -0.02,0,0",
])
def test_checker_takes_a_right_command(line):
    assert check_command(line) is None


def test_extraction_finds_blocks_spans_pipes_and_skips_comments():
    text = ("Run `offboard sim MISSION --plot DIR` or `offboard paper`.\n\n"
            "```sh\n$ .venv/bin/offboard report LOG > out.json   # the report\n"
            "nice -n 10 offboard sim MISSION \\\n   --quiet && sitl-plant status\n"
            "unshare -n sh -c 'ip link set lo up && offboard fly M --sitl'\n```\n\n"
            "```yaml\noffboard: not a command\n```\n"
            "<!-- TODO(px4): `offboard fly MISSION --px4 DIR` -->\n")
    assert extract_commands(text) == [
        ("offboard report LOG", False), ("offboard sim MISSION --quiet", False),
        ("sitl-plant status", False), ("offboard fly M --sitl", False),
        ("offboard sim MISSION --plot DIR", True), ("offboard paper", True)]
    assert check_command("offboard flyy", name_only=True) is not None
    assert check_command("offboard paper", name_only=True) is None


def test_link_checker_finds_a_missing_file_and_anchor(tmp_path):
    (tmp_path / "a.md").write_text("# A page\n\n## The `ctl` keys\n\n[ok](#the-ctl-keys) "
                                   "[ok](b.md#b) [web](https://x.org/none)\n"
                                   "[gone](c.md) [bad](b.md#nope) [bad](#a-pag)\n"
                                   "<!-- [later](docs/tuning.md) -->\n")
    (tmp_path / "b.md").write_text("# B\n")
    assert broken_links(tmp_path / "a.md") == [
        "a.md: c.md: no such file", "a.md: b.md#nope: no heading #nope in b.md",
        "a.md: #a-pag: no heading #a-pag in a.md"]
