"""Files the commands read and write: inputs read with a bound, outputs checked before a run.

Inputs (missions, gains and rig files): a regular file of at most `limit_bytes`; a device, a
FIFO or a huge file is a clear error, not a hang (`read_bounded`). Opened non-blocking, so a
FIFO without a writer does not block the open, and checked on the open descriptor.

Outputs (--report, --log, --out, --plot): `output_problem` says, before anything is flown
or computed, why a path could not be written, so a run is not lost at its end to a typo.
It leaves nothing behind: a file it had to create to prove the folder writable is removed,
and a missing folder is not made (the command makes it later, where it always did).
"""

from __future__ import annotations

import os
import stat
from typing import Optional

MISSION_LIMIT_BYTES = 4 << 20  # a mission, gains or rig file: YAML of a few kB


class InputError(ValueError):
    """An input file that cannot be read as one: the message names it and says why
    (`reason`: why alone)."""

    def __init__(self, path: str, reason: str):
        super().__init__(f"{path}: {reason}")
        self.path, self.reason = path, reason


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISDIR, "a folder"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISFIFO, "a FIFO"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a regular file"


def open_regular(path: str):
    """A binary file object of `path`, which must be a regular file (InputError if it is not;
    OSError such as FileNotFoundError passes through)."""
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            raise InputError(path, f"{_kind(mode)}, not a file")
        if hasattr(os, "O_NONBLOCK"):
            os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def read_bounded(path: str, limit_bytes: int = MISSION_LIMIT_BYTES) -> bytes:
    """The bytes of a regular file of at most `limit_bytes` (InputError otherwise)."""
    with open_regular(path) as f:
        data = f.read(limit_bytes + 1)
    if len(data) > limit_bytes:
        raise InputError(path, f"larger than {limit_bytes / 2**20:g} MB: not a mission, "
                         "gains or rig file")
    return data


def _why_oserror(exc: OSError) -> str:
    return exc.strerror or str(exc)


def _probe_folder(folder: str) -> Optional[str]:
    """Why a file cannot be created in the existing folder `folder` (None: it can)."""
    import tempfile

    try:
        fd, name = tempfile.mkstemp(prefix=".offboard-probe-", dir=folder)
    except OSError as exc:
        return _why_oserror(exc)
    os.close(fd)
    os.unlink(name)
    return None


def output_problem(path: str, folder: bool = False, make_parents: bool = False
                   ) -> Optional[str]:
    """Why `path` cannot be written (None: it can). `folder`: the path is an output folder
    (made with its parents by the command); else a file, whose folder must exist unless
    `make_parents`."""
    if not path:
        return "empty path"
    if os.path.lexists(path):
        try:
            mode = os.stat(path).st_mode
        except OSError as exc:
            return _why_oserror(exc)
        if folder:
            return _probe_folder(path) if stat.S_ISDIR(mode) else "exists and is not a folder"
        if stat.S_ISDIR(mode):
            return "is a folder"
        if not (stat.S_ISREG(mode) or stat.S_ISCHR(mode)):
            return f"exists and is {_kind(mode)}"
        try:  # opened for appending, not written: the file is left as it was
            os.close(os.open(path, os.O_WRONLY | os.O_APPEND | getattr(os, "O_NONBLOCK", 0)))
        except OSError as exc:
            return _why_oserror(exc)
        return None
    parent = os.path.dirname(os.path.abspath(path))
    if not (folder or make_parents):
        if not os.path.isdir(parent):
            return f"no such folder {parent}" if not os.path.lexists(parent) \
                else f"{parent} is not a folder"
        try:  # made and removed: proves this very name can be created here
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        except OSError as exc:
            return _why_oserror(exc)
        os.close(fd)
        os.unlink(path)
        return None
    while not os.path.lexists(parent):  # the first folder that exists must take new ones
        parent = os.path.dirname(parent)
    if not os.path.isdir(parent):
        return f"{parent} is not a folder"
    return _probe_folder(parent)


def check_outputs(command: str, outputs) -> Optional[str]:
    """The first problem among (option, path, folder, make_parents) outputs, as one line
    naming the option ("offboard sim: --report /proc/x.json: cannot be written (...)"), or
    None. Paths that are None (option not given) are skipped."""
    for option, path, is_folder, parents in outputs:
        if path is None:
            continue
        why = output_problem(path, folder=is_folder, make_parents=parents)
        if why is not None:
            return f"{command}: {option} {path}: cannot be written ({why}); nothing done"
    return None
