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


# Dispatch tables: extension (lower case) -> function. To add a format, add its module and one line here.
def _writers():
    from . import export, plan, wpl

    return {".plan": plan.write_plan, ".waypoints": wpl.write_wpl, ".txt": wpl.write_wpl,
            ".kml": export.write_kml, ".geojson": export.write_geojson}


#: ``--vehicle`` names -> (the vehicle type flown, the MAV_TYPE a file records; None: the type's own)
VEHICLES = {"multirotor": ("multirotor", None), "fixed_wing": ("fixed_wing", None),
            "vtol": ("fixed_wing", 20)}   # MAV_TYPE_VTOL_QUADROTOR: flies its mission as a fixed wing


def _read_wpl(path, autopilot=None, vehicle=None):
    from dataclasses import replace

    from . import wpl

    vehicle_type, mav_type = VEHICLES[vehicle or "multirotor"]
    m = wpl.read_wpl(path, autopilot=autopilot, vehicle_type=vehicle_type)
    return replace(m, mav_type=mav_type) if mav_type is not None else m


def _readers():
    """Readers take ``(path, autopilot=None, vehicle=None)``; both matter only to formats that do not record
    them (a .plan's own firmwareType and vehicleType win)."""
    from . import plan

    return {".plan": lambda path, autopilot=None, vehicle=None: plan.read_plan(path), ".waypoints": _read_wpl,
            ".txt": _read_wpl}


def _pick(table: dict, path, what: str):
    from ..errors import FormatError

    ext = os.path.splitext(os.fspath(path))[1].lower()
    if ext not in table:
        raise FormatError(f"{path}: cannot {what} a {ext or 'file without extension'} mission file "
                          f"(known: {', '.join(table)})")
    return table[ext]


def write_mission(path, mission) -> None:
    """Write a mission in the format its extension names (atomically)."""
    _pick(_writers(), path, "write")(path, mission)


def read_mission(path, *, autopilot: str | None = None, vehicle: str | None = None):
    """Read a mission file in the format its extension names.

    ``autopilot`` ("ardupilot", "px4") and ``vehicle`` (a :data:`VEHICLES` name) are used by formats that do
    not record them (QGC WPL: default ArduPilot multirotor); a .plan's own ``firmwareType`` and
    ``vehicleType`` win.
    """
    return _pick(_readers(), path, "read")(path, autopilot=autopilot, vehicle=vehicle)
