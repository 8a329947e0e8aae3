"""Every file a command writes: checked before the work starts, written whole or not at all.

Two calls, used by every command and every writer (missions, figures, JSON, CSV):

* :func:`check_target` -- before any planning, reading or drawing: the extension is one the command can write,
  the path is not a directory, a device or a FIFO, an existing file may be replaced, and its folder exists and
  is writable. ``nica-mission plan -o x.foo`` or ``--plot`` into a read-only folder is refused in a second,
  not after the whole optimisation.
* :func:`write_file` -- the one writer: the data go to a temporary file in the target's folder, are flushed
  to disk, get their mode, and replace the target with :func:`os.replace` (atomic on POSIX). A failure at any
  point (read-only file system, disk full, a file size limit) removes the temporary file and raises
  :class:`OutputError` naming the file: the old file, or none, is left, never a part of a new one.

Policies, and why
-----------------
* **Not a regular file** (a directory, a character device such as ``/dev/full`` or ``/dev/null``, a FIFO, a
  socket): refused. ``os.replace`` would put a regular file in its place (as root, a device node of the
  system), which no user asking for ``-o /dev/null`` means.
* **A symlink** is written *through*: the file it points at is replaced, the link stays a link. That is what
  ``cp`` and a shell's ``>`` do, and what a user keeping ``current.plan -> missions/v7.plan`` expects;
  replacing the link itself by a regular file would silently cut it. A link pointing at something that is
  not a regular file is refused like that thing.
* **An existing file keeps its mode** (a 0640 mission stays 0640). **A file the user may not write** (a 0400
  file for a normal user; ``os.access``) is refused, not replaced: a read-only mode says "do not change
  this", and ``os.replace`` in a writable folder would ignore it. Root may write anything, as with ``>``;
  the file then keeps its 0400.
* **New files** get the usual mode, ``0666`` less the umask (``tempfile.mkstemp`` makes 0600, which is why
  figures and JSON once came out private while missions did not).
* **Names that come from inputs** (``mission.name`` when ``-o`` is not given) must be plain file names:
  :func:`plain_file_name` refuses ``../../escape``, ``/etc/x``, ``.``, ``..`` and empty names.
"""

from __future__ import annotations

import os
import stat
import tempfile

from .errors import NicaError


class OutputError(NicaError):
    """A file cannot (or must not) be written; the message names it and why."""


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISDIR, "a directory"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a regular file"


def _label(path: str, flag: str | None) -> str:
    return f"{flag} {path}" if flag else path


def check_target(path, *, flag: str | None = None, extensions=None) -> str:
    """Check that ``path`` can be written (module docstring) and return the path that will be replaced (a
    symlink resolved to its target). ``extensions``: the lower-case suffixes the caller writes (e.g.
    ``(".plan", ".waypoints")``); ``flag`` names the option in messages (``"-o"``). Raises
    :class:`OutputError`."""
    path = os.fspath(path)
    label = _label(path, flag)
    if not path:
        raise OutputError(f"{flag or 'output'}: an empty file name")
    if extensions is not None:
        ext = os.path.splitext(path)[1].lower()
        if ext not in extensions:
            raise OutputError(f"{label}: cannot write {f'a {ext} file' if ext else 'a file without extension'} "
                              f"here (known: {', '.join(extensions)})")
    target = os.path.realpath(path) if os.path.islink(path) else os.path.abspath(path)
    try:
        st = os.stat(target)
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise OutputError(f"{label}: cannot write: {exc.strerror or exc}") from None
    if st is not None:
        if not stat.S_ISREG(st.st_mode):
            via = f" (the symlink points at {target})" if target != os.path.abspath(path) else ""
            raise OutputError(f"{label}: is {_kind(st.st_mode)}{via}, not a file to replace")
        if not os.access(target, os.W_OK):
            raise OutputError(f"{label}: the file is read-only (mode {stat.S_IMODE(st.st_mode):04o}); not "
                              "replaced (make it writable, or write elsewhere)")
    folder = os.path.dirname(target)
    if not os.path.isdir(folder):
        raise OutputError(f"{label}: folder {folder} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputError(f"{label}: folder {folder} is not writable")
    return target


def _new_file_mode() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def write_file(path, data: str | bytes, *, flag: str | None = None) -> None:
    """Write ``data`` to ``path`` atomically (module docstring); text is written as UTF-8 with ``\\n``.

    Raises :class:`OutputError` for a target that must not be replaced and for any write failure, after
    removing the temporary file."""
    path = os.fspath(path)
    target = check_target(path, flag=flag)
    try:
        mode = stat.S_IMODE(os.stat(target).st_mode)
    except FileNotFoundError:
        mode = _new_file_mode()
    payload = data if isinstance(data, bytes) else data.encode("utf-8")
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(prefix=".nica-", suffix=".tmp", dir=os.path.dirname(target))
        with os.fdopen(fd, "wb") as fh:
            fh.write(payload)
            fh.flush()
            os.fsync(fh.fileno())   # the data are on disk before the name points at them
        os.chmod(tmp, mode)
        os.replace(tmp, target)
        tmp = None
    except OSError as exc:
        raise OutputError(f"{_label(path, flag)}: cannot write: {exc.strerror or exc}; nothing written") from None
    finally:
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:
                pass


def plain_file_name(name: str, *, what: str = "mission.name",
                    why: str = "it names the output file: give -o, or a name without folders") -> str:
    """``name`` if it is a plain file name (no folder part, not ``.``/``..``, no NUL), else an
    :class:`OutputError`: a name read from an input must not choose where a file goes."""
    if (not name or name in (".", "..") or "/" in name or "\\" in name or "\0" in name
            or os.path.basename(name) != name or os.path.isabs(name)):
        raise OutputError(f"{what} {name!r}: not a plain file name ({why})")
    return name
