"""The real ArduCopter SITL as a test rig (``../shared/sitl/arducopter``, see its README.md).

:func:`start_arducopter` boots it in a temporary folder at a given home, on an instance number no other
process uses (every port moves by 10 x N), and :meth:`ArduCopterSitl.stop` ends it by its PID (SIGTERM, then
SIGKILL), which the fixtures always call. The binary is found through ``NICA_ARDUCOPTER_SITL``, else
``<repo>/../shared/sitl/arducopter``; :func:`arducopter_binary` returns None (tests skip with
:data:`MISSING`) where neither exists.

SITL waits for a client on SERIAL0 (TCP 5760 + 10 N) before it starts its clock: the rig only checks that
the port listens, so that the first client (the code under test) sees the vehicle from its boot on, as a
ground station does.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import signal
import socket
import subprocess
import tempfile
import time
from dataclasses import dataclass

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ENV = "NICA_ARDUCOPTER_SITL"
MISSING = (f"ArduCopter SITL not found: set {ENV} to the arducopter binary, or put it at "
           f"<repo>/../shared/sitl/arducopter")
INSTANCES = range(20, 60)   # clear of the instance 0 people use by hand


def arducopter_binary() -> str | None:
    path = os.environ.get(ENV) or os.path.join(os.path.dirname(REPO), "shared", "sitl", "arducopter")
    return path if os.path.isfile(path) and os.access(path, os.X_OK) else None


def _port_free(kind: int, port: int) -> bool:
    with socket.socket(socket.AF_INET, kind) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _claim_instance():
    """(instance, lock file) for an instance whose ports are free, locked against other test processes."""
    for n in INSTANCES:
        lock = open(os.path.join(tempfile.gettempdir(), f"nica-arducopter-sitl-{n}.lock"), "w")
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            lock.close()
            continue
        base = 5760 + 10 * n
        tcp = all(_port_free(socket.SOCK_STREAM, base + k) for k in (0, 2, 3))
        if tcp and _port_free(socket.SOCK_DGRAM, 5501 + 10 * n):  # SITL's RC input
            return n, lock
        lock.close()
    raise RuntimeError(f"no free ArduCopter SITL instance in {INSTANCES.start}..{INSTANCES.stop - 1}")


def stop_process(p: subprocess.Popen, grace_s: float) -> None:
    """End a simulator by its PID: SIGTERM, then SIGKILL after ``grace_s``."""
    if p.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.kill(p.pid, signal.SIGTERM)
        try:
            p.wait(timeout=grace_s)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.kill(p.pid, signal.SIGKILL)
            p.wait(timeout=5)


@dataclass
class ArduCopterSitl:
    """A running SITL: ``url`` is SERIAL0 (connect there first), ``url2`` SERIAL1 for a second client."""

    process: subprocess.Popen
    instance: int
    folder: str
    home: tuple
    speedup: float
    _lock: object = None
    _tmp: object = None

    @property
    def url(self) -> str:
        return f"tcp:127.0.0.1:{5760 + 10 * self.instance}"

    @property
    def url2(self) -> str:
        return f"tcp:127.0.0.1:{5762 + 10 * self.instance}"

    def log(self) -> str:
        with contextlib.suppress(OSError), open(os.path.join(self.folder, "sitl.log"), errors="replace") as f:
            return f.read()[-3000:]
        return ""

    def stop(self, grace_s: float = 5.0) -> None:
        """SIGTERM, then SIGKILL after ``grace_s``; the folder and the instance lock are released."""
        stop_process(self.process, grace_s)
        if self._lock is not None:
            self._lock.close()
            self._lock = None
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None


def start_arducopter(home, *, speedup: float = 20, start_timeout_s: float = 20.0,
                     binary: str | None = None) -> ArduCopterSitl:
    """Boot ArduCopter SITL at ``home`` = (lat, lon, alt_amsl[, heading]); return once SERIAL0 listens.

    Raises RuntimeError (with the end of its log) when it exits or does not listen within
    ``start_timeout_s``; it is stopped before raising.
    """
    binary = binary or arducopter_binary()
    if binary is None:
        raise RuntimeError(MISSING)
    lat, lon, alt = home[:3]
    heading = home[3] if len(home) > 3 else 0
    instance, lock = _claim_instance()
    tmp = tempfile.TemporaryDirectory(prefix=f"nica-sitl-{instance}-")
    defaults = os.path.join(os.path.dirname(binary), "copter.parm")
    cmd = [binary, "--model", "+", "--speedup", f"{speedup:g}", "--defaults", defaults, f"-I{instance}",
           "--home", f"{lat:.7f},{lon:.7f},{alt:.2f},{heading:g}", "-w"]
    with open(os.path.join(tmp.name, "sitl.log"), "w") as log:
        process = subprocess.Popen(cmd, cwd=tmp.name, stdout=log, stderr=subprocess.STDOUT,
                                   stdin=subprocess.DEVNULL, start_new_session=True)
    sitl = ArduCopterSitl(process, instance, tmp.name, tuple(home), speedup, lock, tmp)
    deadline = time.monotonic() + start_timeout_s
    port = 5760 + 10 * instance
    try:
        while True:
            if process.poll() is not None:
                raise RuntimeError(f"ArduCopter SITL exited with {process.returncode}: {sitl.log()}")
            if _listening(port):
                return sitl
            if time.monotonic() > deadline:
                raise RuntimeError(f"ArduCopter SITL did not listen on {port} within {start_timeout_s:g} s: "
                                   f"{sitl.log()}")
            time.sleep(0.05)
    except BaseException:
        sitl.stop()
        raise


def _listening(port: int) -> bool:
    """Is a TCP server listening, without connecting (a connection would start the SITL's clock)?"""
    with contextlib.suppress(OSError), open("/proc/net/tcp") as f:
        want = f"0100007F:{port:04X}"
        return any(line.split()[1] == want and line.split()[3] == "0A" for line in f.readlines()[1:])
    return False
