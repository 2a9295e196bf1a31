"""What the suite needs from outside the repository (no tests here).

The test extras (`pip install -e '.[test]'`, as `make test` does) install every one of these.
A missing one skips the tests that need it on a developer's machine, with the reason; in CI
(the `CI` environment variable set, as every CI service does) it fails them instead, with the
same reason, so a broken install cannot turn a run green by skipping.
"""

from __future__ import annotations

import importlib
import os
import shutil
import sys
from pathlib import Path
from types import ModuleType

import pytest

INSTALL = "pip install -e '.[test]' (make test does)"


def in_ci() -> bool:
    return os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")


def missing(what: str) -> None:
    """Skip (developer's machine) or fail (CI) the test, or the module being collected."""
    text = f"{what} is missing: {INSTALL}"
    if in_ci():
        pytest.fail(f"{text} [CI is set: a missing dependency of the suite is a failure]",
                    pytrace=False)
    pytest.skip(text, allow_module_level=True)


def need_module(name: str) -> ModuleType:
    """`import name`, or `missing(...)` naming it and the import error."""
    try:
        return importlib.import_module(name)
    except ImportError as exc:
        why = str(exc)
    missing(f"Python module {name!r} ({why})")
    raise AssertionError("not reached")


def need_script(name: str) -> str:
    """The path of console script `name`: beside this interpreter, else on PATH."""
    beside = Path(sys.executable).with_name(name)
    if beside.exists():
        return str(beside)
    found = shutil.which(name)
    if found is None:
        missing(f"console script {name!r} (not beside {sys.executable}, not on PATH)")
    return found
