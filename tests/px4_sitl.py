"""The real PX4 1.15 SITL with its SIH quadrotor as a test rig (``../shared/sitl/px4``, see its README.md).

:func:`start_px4` boots it in a temporary working folder at a given home and returns once its start-up
script has finished; :meth:`Px4Sitl.stop` ends it by its PID (SIGTERM, then SIGKILL) and removes what PX4
leaves in the temporary folder (``px4-sock-N``, ``px4_lock-N``). The SITL folder (holding ``bin/px4`` and
``etc/``) is found through ``NICA_PX4_SITL``, else ``<repo>/../shared/sitl/px4``; :func:`px4_root` returns
None (tests skip with :data:`MISSING`) where neither holds a runnable PX4.

* Every PX4 sends its ground-station traffic to 127.0.0.1:14550, so only one runs at a time: a lock file in
  the temporary folder serialises test processes, and a PX4 started by hand (its UDP port 18570 taken) is
  an error, never a second vehicle on the same port.
* The start-up scripts call modules through ``px4-NAME`` command links beside the binary; the shared copy
  may hold them as plain files, so the rig makes its own folder of links (``px4-alias.sh`` names them).
* Home: the start script copies ``PX4_HOME_LAT``/``PX4_HOME_LON`` (degrees * 1e7) into SIH_LOC_LAT0/LON0;
  the altitude is the parameter SIH_LOC_H0, which SIH reads at start. rcS sources ``px4-rc.params`` from
  PATH before the simulator starts ("user defined params for instances can be in PATH",
  ``etc/init.d-posix/rcS``), and the links folder comes first on PATH, so a ``px4-rc.params`` there sets
  SIH_LOC_H0 in one boot (the same value PARAM_SET and a restart with the same ``-w`` give).
* Speed-up: ``PX4_SIM_SPEED_FACTOR`` (rcS scales the link-loss timeouts with it; SIH runs its lockstep
  clock that much faster).
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import re
import shutil
import socket
import subprocess
import tempfile
import time
from dataclasses import dataclass

from sitl import stop_process

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ENV = "NICA_PX4_SITL"
MISSING = (f"PX4 SITL not found: set {ENV} to the folder holding bin/px4 and etc/, or put it at "
           f"<repo>/../shared/sitl/px4")
INSTANCE = 0                 # -i 0: every instance talks to 127.0.0.1:14550 anyway
GCS_URL = "udp:127.0.0.1:14550"
READY = "Startup script returned successfully"
LOCK_NAME = "nica-px4-sitl.lock"
# PX4's posix build keeps its command socket and lock in /tmp (platforms/posix: PX4_TMPDIR).
PX4_TMP_FILES = ("px4-sock-{n}", "px4_lock-{n}")


def px4_root() -> str | None:
    """The SITL folder (``bin/px4`` executable, ``etc/init.d-posix/rcS`` present), or None."""
    root = os.environ.get(ENV) or os.path.join(os.path.dirname(REPO), "shared", "sitl", "px4")
    binary = os.path.join(root, "bin", "px4")
    ok = os.path.isfile(binary) and os.access(binary, os.X_OK) and \
        os.path.isfile(os.path.join(root, "etc", "init.d-posix", "rcS"))
    return root if ok else None


def _udp_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _tmp_dirs() -> list[str]:
    return sorted({"/tmp", tempfile.gettempdir()})


def _remove_px4_tmp_files(instance: int) -> None:
    for folder in _tmp_dirs():
        for name in PX4_TMP_FILES:
            with contextlib.suppress(FileNotFoundError):
                os.remove(os.path.join(folder, name.format(n=instance)))


def _links_folder(root: str, folder: str, params: dict) -> str:
    """``folder/bin``: a link to px4, a ``px4-NAME`` link per alias, px4-alias.sh and our px4-rc.params."""
    src_bin = os.path.join(root, "bin")
    bin_dir = os.path.join(folder, "bin")
    os.makedirs(bin_dir)
    os.symlink(os.path.join(src_bin, "px4"), os.path.join(bin_dir, "px4"))
    alias = os.path.join(src_bin, "px4-alias.sh")
    shutil.copyfile(alias, os.path.join(bin_dir, "px4-alias.sh"))
    with open(alias) as f:
        names = set(re.findall(r"^alias \w+='px4-(\w+) ", f.read(), flags=re.M))
    for name in sorted(names):
        os.symlink("px4", os.path.join(bin_dir, f"px4-{name}"))
    with open(os.path.join(bin_dir, "px4-rc.params"), "w") as f:
        f.write("#!/bin/sh\n# nica-mission test rig: parameters set before the simulator starts\n")
        for key, value in params.items():
            f.write(f"param set {key} {value}\n")
    return bin_dir


@dataclass
class Px4Sitl:
    """A running PX4 SITL; a ground station listens on :attr:`url`."""

    process: subprocess.Popen
    folder: str
    home: tuple
    speedup: float
    instance: int = INSTANCE
    url: str = GCS_URL
    _lock: object = None
    _tmp: object = None

    def log(self, tail: int = 3000) -> str:
        with contextlib.suppress(OSError), open(os.path.join(self.folder, "px4.log"), errors="replace") as f:
            return f.read()[-tail:]
        return ""

    def stop(self, grace_s: float = 5.0) -> None:
        """SIGTERM, then SIGKILL after ``grace_s``; PX4's socket and lock files, the folder and our lock go."""
        stop_process(self.process, grace_s)
        _remove_px4_tmp_files(self.instance)
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None
        if self._lock is not None:
            self._lock.close()
            self._lock = None


def _take_lock(timeout_s: float):
    lock = open(os.path.join(tempfile.gettempdir(), LOCK_NAME), "w")
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return lock
        except OSError:
            if time.monotonic() > deadline:
                lock.close()
                raise RuntimeError(f"another test process has run PX4 SITL for over {timeout_s:g} s "
                                   f"(lock {LOCK_NAME} in {tempfile.gettempdir()})") from None
            time.sleep(0.5)


def start_px4(home, *, speedup: float = 1.0, start_timeout_s: float = 40.0, lock_timeout_s: float = 300.0,
              params: dict | None = None, root: str | None = None) -> Px4Sitl:
    """Boot PX4 SIH at ``home`` = (lat, lon, alt_amsl); return once its start-up script has finished.

    ``params`` are extra ``param set`` lines run before the simulator starts. Raises RuntimeError (with the
    end of its log) when it exits or is not ready within ``start_timeout_s``; it is stopped before raising.
    """
    root = root or px4_root()
    if root is None:
        raise RuntimeError(MISSING)
    lat, lon, alt = (float(v) for v in home[:3])
    lock = _take_lock(lock_timeout_s)
    try:
        port = 18570 + INSTANCE
        if not _udp_free(port) or not _udp_free(14550):
            raise RuntimeError(f"UDP 127.0.0.1:{port} or :14550 is taken: another PX4 or ground station is "
                               "running (run one PX4 at a time)")
        _remove_px4_tmp_files(INSTANCE)  # left by a PX4 that was killed
        tmp = tempfile.TemporaryDirectory(prefix="nica-px4-")
    except BaseException:
        lock.close()
        raise
    bin_dir = _links_folder(root, tmp.name, {"SIH_LOC_H0": f"{alt:.3f}", **(params or {})})
    work = os.path.join(tmp.name, "work")
    os.makedirs(work)
    env = {**os.environ, "PX4_SYS_AUTOSTART": "10040", "PX4_SIMULATOR": "sihsim", "PX4_SIM_MODEL": "sihsim_quadx",
           "PX4_HOME_LAT": str(int(round(lat * 1e7))), "PX4_HOME_LON": str(int(round(lon * 1e7)))}
    if speedup != 1.0:
        env["PX4_SIM_SPEED_FACTOR"] = f"{speedup:g}"
    cmd = [os.path.join(bin_dir, "px4"), "-d", "-i", str(INSTANCE), "-w", work, os.path.join(root, "etc")]
    with open(os.path.join(tmp.name, "px4.log"), "w") as log:
        process = subprocess.Popen(cmd, cwd=work, env=env, stdout=log, stderr=subprocess.STDOUT,
                                   stdin=subprocess.DEVNULL, start_new_session=True)
    sitl = Px4Sitl(process, tmp.name, (lat, lon, alt), speedup, _lock=lock, _tmp=tmp)
    deadline = time.monotonic() + start_timeout_s
    try:
        while True:
            if process.poll() is not None:
                raise RuntimeError(f"PX4 SITL exited with {process.returncode}: {sitl.log()}")
            text = sitl.log(tail=100_000)
            if READY in text:
                return sitl
            if "Startup script returned with return value" in text:
                raise RuntimeError(f"PX4 SITL start-up script failed: {sitl.log()}")
            if time.monotonic() > deadline:
                raise RuntimeError(f"PX4 SITL not ready within {start_timeout_s:g} s: {sitl.log()}")
            time.sleep(0.1)
    except BaseException:
        sitl.stop()
        raise
