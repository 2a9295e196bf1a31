"""Suite-wide set-up: how `make test` spreads the tests over pytest-xdist workers.

`make test` runs `pytest -n 3 --dist loadgroup`. Each test file is one group (its tests run
in order in one worker and share its module fixtures), so the real-time flights of one file
run one after the other while another worker flies another file's and a third runs the
CPU-bound lockstep tests: the flights use a fraction of a core each. Tests marked
`fixed_ports` bind the shipped missions' fixed ports (udp 14540, 14650 and the plant's
defaults) and share one group, so no two of them ever run at once. Not the Vicon default 51001:
it lies in the kernel's ephemeral range, where any test's socket bound to port 0 may hold it,
so they fly a free mocap port. Tests marked `px4` fly
real PX4 SITL (its instance numbers and ports are machine-wide) and join that group: PX4 and a
shipped mission flown in real time at once starved both on this 2-core machine (a PX4 flight
and fig09's, side by side: the plant's steps up to 137 ms late, the app's ticks 142 ms apart,
each lost its vehicle to the mocap failsafe), and they are the heaviest real-time flights
(the group runs about 400 s of the suite's 10 minutes).

PX4 SITL: the environment variable PX4_SITL_DIR names the build (a folder with bin/px4 and
etc/); unset, it is set here to ../shared/px4-sitl beside the repository where that exists.
The `px4_dir` fixture skips without a build, and fails under CI (CI=true).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

def _shared_px4() -> Path:
    """../shared/px4-sitl beside the repository (for a git worktree, beside its main checkout
    too: .git is then a file naming <main>/.git/worktrees/<name>)."""
    repo = Path(__file__).resolve().parents[1]
    roots = [repo]
    dotgit = repo / ".git"
    if dotgit.is_file():
        text = dotgit.read_text().strip()
        if text.startswith("gitdir:"):
            roots.append(Path(text[7:].strip()).resolve().parents[2])
    for root in roots:
        d = root.parent / "shared" / "px4-sitl"
        if (d / "bin" / "px4").is_file():
            return d
    return roots[0].parent / "shared" / "px4-sitl"


if "PX4_SITL_DIR" not in os.environ and (_shared_px4() / "bin" / "px4").is_file():
    os.environ["PX4_SITL_DIR"] = str(_shared_px4())


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.get_closest_marker("px4") or item.get_closest_marker("fixed_ports"):
            group = "fixed_ports"
        else:
            group = item.nodeid.split("::", 1)[0]
        item.add_marker(pytest.mark.xdist_group(group))


@pytest.fixture(scope="session")
def px4_dir() -> Path:
    """The PX4 SITL build the PX4 tests fly (PX4_SITL_DIR)."""
    d = os.environ.get("PX4_SITL_DIR")
    if d and (Path(d) / "bin" / "px4").is_file():
        return Path(d)
    why = (f"PX4_SITL_DIR={d!r} has no bin/px4" if d else "no PX4 SITL build: PX4_SITL_DIR "
           "is unset and ../shared/px4-sitl does not exist")
    how = ("point the suite at one with PX4_SITL_DIR=/path/to/PX4-Autopilot/build/"
           "px4_sitl_default (see docs/px4-sitl.md)")
    if os.environ.get("CI", "").lower() == "true":
        pytest.fail(f"{why}: the PX4 tests are required under CI; {how}", pytrace=False)
    pytest.skip(f"{why}; {how}")
