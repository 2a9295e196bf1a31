"""Start and stop one PX4 SITL instance from a build folder (edge: processes and files).

A PX4 build folder is what a PX4 checkout's `build/px4_sitl_default` is: `bin/px4` and `etc/`.
PX4 is started as `bin/px4 -i N -d -w WORKDIR DIR/etc` with `PX4_SYS_AUTOSTART` and one
`PX4_PARAM_<NAME>` per parameter (rcS sets them after the airframe's defaults), its
parameters and dataman wiped first so every start is clean; its console goes to
WORKDIR/px4.log and its ULogs to WORKDIR/log/.

PX4's instance lock (/tmp/px4_lock-N) and shell socket are machine-wide, whatever the network
namespace. With `private_tmp` (root and `unshare` needed) PX4 runs in its own mount namespace
over an empty tmpfs /tmp (the build and workdir bound back in if they live under /tmp), so two
plants may run instance 0 at once in two network namespaces; without, instance numbers must
differ (`sitl-plant --px4-instance-base`).

Stopping (FACTS.md): SIGTERM ends a booted PX4; one still waiting for its simulator ignores it,
so after `term_wait_s` it gets SIGKILL. The child also gets SIGKILL if the plant dies
(PR_SET_PDEATHSIG): no PX4 is ever left behind.
"""

from __future__ import annotations

import ctypes
import logging
import os
import shutil
import signal
import subprocess
from pathlib import Path
from typing import Optional

log = logging.getLogger(__name__)

# Runs in the new mount namespace, then execs PX4 (the PID stays PX4's): an empty /tmp with
# the folders PX4 needs bound back in from the real one.
_PRIVATE_TMP_SH = r'''set -e
hold=$(mktemp -d -p /dev/shm px4tmp.XXXXXX)
mount --bind /tmp "$hold"
mount -t tmpfs -o size=64m,mode=1777 tmpfs /tmp
printf '%s\n' "$PX4_KEEP_DIRS" | while IFS= read -r p; do
  case "$p" in /tmp/*) rel=${p#/tmp/}; mkdir -p "/tmp/$rel"; mount --bind "$hold/$rel" "/tmp/$rel";; esac
done
umount -l "$hold"; rmdir "$hold"
unset PX4_KEEP_DIRS
exec "$@"
'''


class Px4StartError(RuntimeError):
    """PX4 could not be started or exited early; the message says why and what to change."""


def check_build(px4_dir: str | os.PathLike) -> Path:
    """The build folder as an absolute path, or a clear error if it is not a PX4 build."""
    d = Path(px4_dir).expanduser().resolve()
    if not (d / "bin" / "px4").is_file() or not os.access(d / "bin" / "px4", os.X_OK):
        raise Px4StartError(f"--px4 {px4_dir}: no executable bin/px4 there (point it at a PX4 "
                            f"build folder such as PX4-Autopilot/build/px4_sitl_default)")
    if not (d / "etc" / "init.d-posix").is_dir():
        raise Px4StartError(f"--px4 {px4_dir}: no etc/init.d-posix there (not a PX4 SITL build)")
    return d


def private_tmp_available() -> bool:
    return os.geteuid() == 0 and shutil.which("unshare") is not None


def _die_with_parent() -> None:
    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG
    except Exception:  # noqa: BLE001 - best effort; the plant still stops it on exit
        pass


def px4_cpus() -> Optional[set]:
    """The CPU PX4 is confined to with --realtime: the last one we may use, if there are two
    or more. As root PX4 puts its threads at SCHED_FIFO 40-98 (hpwork 98, commander 90),
    above the plant (10) and a ground station beside it; busy (booting, several instances) on
    every CPU it starved them (flights of the built-in plant beside the PX4 tests lost their
    mocap for over 100 ms). On one CPU it keeps its own priorities, which its timing depends
    on (all at one SCHED_FIFO 3, setpoints reached its controller later: identify's attitude
    time constant 0.143 s from the MCAP against 0.115 from its ULog), and the other CPUs
    always have room for the plant and the ground station. None: no confinement."""
    try:
        allowed = sorted(os.sched_getaffinity(0))
    except (OSError, AttributeError):
        return None
    return {allowed[-1]} if len(allowed) >= 2 else None


class Px4Process:
    """One PX4 SITL instance: `start()`, `booted` once its simulator link is up, `stop()`."""

    def __init__(self, px4_dir: Path, instance: int, workdir: Path, airframe_id: int,
                 params: dict, private_tmp: bool = False, env: Optional[dict] = None,
                 nice: int = 0, cpus: Optional[set] = None):
        self.px4_dir = Path(px4_dir)
        self.instance = int(instance)
        self.workdir = Path(workdir).resolve()
        self.airframe_id = int(airframe_id)
        self.params = dict(params)
        self.private_tmp = bool(private_tmp)
        self._env = env
        self.nice = int(nice)  # < 0 (root): PX4 ahead of a busy machine's other work
        self.cpus = set(cpus) if cpus else None  # PX4 confined to these CPUs (px4_cpus)
        self.proc: Optional[subprocess.Popen] = None
        self.booted = False
        self.returncode: Optional[int] = None

    @property
    def console_path(self) -> Path:
        return self.workdir / "px4.log"

    @property
    def ulog_dir(self) -> Path:
        return self.workdir / "log"

    def command(self) -> list[str]:
        cmd = [str(self.px4_dir / "bin" / "px4"), "-i", str(self.instance), "-d", "-w",
               str(self.workdir), str(self.px4_dir / "etc")]
        if self.private_tmp:
            cmd = ["unshare", "-m", "--propagation", "private", "sh", "-c", _PRIVATE_TMP_SH,
                   "px4-private-tmp", *cmd]
        return cmd

    def environment(self) -> dict:
        env = dict(os.environ if self._env is None else self._env)
        shim = self._command_shims()
        if shim is not None:
            env["PATH"] = f"{shim}{os.pathsep}{env.get('PATH', '')}"
        for k in [k for k in env if k.startswith("PX4_PARAM_")]:
            del env[k]  # only the parameters this plant sets
        env["PX4_SYS_AUTOSTART"] = str(self.airframe_id)
        for name, value in self.params.items():
            env[f"PX4_PARAM_{name}"] = _param_text(value)
        if self.private_tmp:
            env["PX4_KEEP_DIRS"] = f"{self.px4_dir}\n{self.workdir}"
        return env

    def _child_setup(self) -> None:
        _die_with_parent()
        if self.nice:
            try:
                os.nice(self.nice)
            except OSError:
                pass
        if self.cpus:
            try:
                os.sched_setaffinity(0, self.cpus)
            except (OSError, AttributeError):
                pass

    def _command_shims(self) -> Optional[Path]:
        """rcS runs PX4's module commands (px4-param, ...) from PATH; a build copied without
        its symlinks has them as small text files naming px4. Then a folder of real symlinks
        in the workdir, first on PATH; None when the build's own are executable."""
        bindir = self.px4_dir / "bin"
        broken = [p for p in bindir.glob("px4-*") if not p.name.endswith(".sh")
                  and not os.access(p, os.X_OK) and p.stat().st_size < 64]
        if not broken:
            return None
        shim = self.workdir / "bin"
        shim.mkdir(parents=True, exist_ok=True)
        for p in broken:
            link = shim / p.name
            if not link.is_symlink():
                link.symlink_to(bindir / "px4")
        return shim

    def start(self) -> None:
        self.workdir.mkdir(parents=True, exist_ok=True)
        for name in ("parameters.bson", "parameters_backup.bson", "dataman"):
            try:
                (self.workdir / name).unlink()
            except FileNotFoundError:
                pass
        console = open(self.console_path, "ab")
        try:
            console.write(f"\n==== sitl-plant: {' '.join(self.command()[-6:])} params "
                          f"{self.params}\n".encode())
            console.flush()
            self.proc = subprocess.Popen(self.command(), cwd=self.workdir, env=self.environment(),
                                         stdin=subprocess.DEVNULL, stdout=console,
                                         stderr=subprocess.STDOUT, start_new_session=True,
                                         preexec_fn=self._child_setup)
        finally:
            console.close()
        log.info("PX4 instance %d started (pid %d): console %s, ulog %s/", self.instance,
                 self.proc.pid, self.console_path, self.ulog_dir)

    def poll(self) -> Optional[int]:
        if self.proc is None:
            return self.returncode
        rc = self.proc.poll()
        if rc is not None:
            self.returncode = rc
        return rc

    def exit_reason(self) -> str:
        """Why PX4 exited, from its console's last lines (the lock message named)."""
        tail = self.console_tail(4000)
        if "already running for instance" in tail:
            return (f"PX4 instance {self.instance} is already running on this machine (its lock "
                    f"/tmp/px4_lock-{self.instance} is machine-wide): choose another "
                    f"--px4-instance-base, or run as root for a private /tmp")
        lines = [ln for ln in tail.splitlines() if "ERROR" in ln or "error" in ln]
        return (f"PX4 instance {self.instance} exited with {self.returncode}"
                + (f": {lines[-1].strip()}" if lines else "") + f" (console {self.console_path})")

    def console_tail(self, n: int = 4000) -> str:
        try:
            with open(self.console_path, "rb") as f:
                f.seek(0, os.SEEK_END)
                f.seek(max(0, f.tell() - n))
                return f.read().decode(errors="replace")
        except OSError:
            return ""

    def ulogs(self) -> list[Path]:
        return sorted(self.ulog_dir.glob("*/*.ulg"))

    def stop(self, term_wait_s: float = 5.0) -> Optional[int]:
        """SIGTERM once booted (PX4 exits cleanly and closes its ULog), SIGKILL if it does not
        end within term_wait_s or never booted. Returns its exit code."""
        proc = self.proc
        if proc is None:
            return self.returncode
        if proc.poll() is None:
            if self.booted:
                proc.send_signal(signal.SIGTERM)
                try:
                    proc.wait(term_wait_s)
                except subprocess.TimeoutExpired:
                    log.warning("PX4 instance %d did not exit on SIGTERM in %g s: SIGKILL",
                                self.instance, term_wait_s)
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        try:  # anything it left in its session (it starts none; be sure)
            os.killpg(proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        self.returncode = proc.returncode
        self.proc = None
        return self.returncode


def _param_text(value) -> str:
    if isinstance(value, bool):
        return str(int(value))
    if isinstance(value, float) and value.is_integer():
        return str(int(value))
    return str(value)
