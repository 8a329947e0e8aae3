"""Mission file formats. One module per format; :func:`atomic_write` is the only way files are written."""

from __future__ import annotations

import os
import tempfile


def atomic_write(path, data: str | bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename.

    A failure at any point leaves either the old file or none: never a partial one.
    """
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    mode = "wb" if isinstance(data, bytes) else "w"
    fd, tmp = tempfile.mkstemp(prefix=".nica-", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, mode, **({} if mode == "wb" else {"encoding": "utf-8", "newline": "\n"})) as fh:
            fh.write(data)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; a mission file is as readable as any other
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def _writers():
    from . import plan

    return {".plan": plan.write_plan}


def write_mission(path, mission) -> None:
    """Write a mission in the format its extension names (atomically)."""
    from ..errors import FormatError

    ext = os.path.splitext(os.fspath(path))[1].lower()
    writers = _writers()
    if ext not in writers:
        raise FormatError(f"{path}: unknown mission file type {ext or '(none)'} (known: {', '.join(writers)})")
    writers[ext](path, mission)
