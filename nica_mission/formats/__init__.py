"""Mission file formats. One module per format; :func:`atomic_write` is the only way files are written."""

from __future__ import annotations

import os


def atomic_write(path, data: str | bytes) -> None:
    """Write ``data`` to ``path`` whole or not at all: :func:`nica_mission.output.write_file`, the one writer
    (a temporary file in the same folder and a rename; refuses devices, FIFOs, directories and read-only
    files; a failure is one :class:`~nica_mission.output.OutputError` line and leaves no partial file)."""
    from ..output import write_file

    write_file(path, data)


#: the largest input file read (a .plan of 65,535 items is about 25 MB; a GeoJSON or KML line of a million
#: points about 40 MB): a bigger file, or a KMZ entry expanding past it, is refused before it fills memory
MAX_INPUT_BYTES = 128 * 1024 * 1024


def read_input(path, *, error=None, limit: int = MAX_INPUT_BYTES) -> bytes:
    """The bytes of an input file, refusing what is not a regular file (a FIFO would block the command, a
    device never end) and files over ``limit``; raises ``error`` (default
    :class:`~nica_mission.errors.FormatError`) with one line naming the file."""
    import stat

    from ..errors import FormatError

    error = error or FormatError
    path = os.fspath(path)
    try:
        # O_NONBLOCK: opening a FIFO with no writer must not wait; the fstat below then refuses it
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except FileNotFoundError:
        raise error(f"{path}: cannot read: no such file") from None
    except OSError as exc:
        raise error(f"{path}: cannot read: {exc.strerror or exc}") from None
    with os.fdopen(fd, "rb") as fh:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            from ..output import _kind

            raise error(f"{path}: is {_kind(st.st_mode)}, not a file to read")
        if st.st_size > limit:
            raise error(f"{path}: {st.st_size:,} bytes, more than the {limit:,} an input may have")
        os.set_blocking(fd, True)
        try:
            data = fh.read(limit + 1)
        except OSError as exc:
            raise error(f"{path}: cannot read: {exc.strerror or exc}") from None
    if len(data) > limit:
        raise error(f"{path}: more than the {limit:,} bytes an input may have")
    return data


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


def mission_extensions() -> tuple[str, ...]:
    """The extensions :func:`write_mission` writes."""
    return tuple(_writers())


def check_mission_target(path, *, flag: str | None = "-o") -> None:
    """Before the work: ``path`` can take a mission (a known extension, a writable place:
    :func:`nica_mission.output.check_target`)."""
    from ..output import check_target

    check_target(path, flag=flag, extensions=mission_extensions())


def write_mission(path, mission) -> None:
    """Write a mission in the format its extension names (atomically), after checking that every number fits
    MISSION_ITEM_INT (:func:`nica_mission.wire.check_mission`): what is written can be read back and uploaded."""
    from ..wire import check_mission

    writer = _pick(_writers(), path, "write")
    where = f"{os.fspath(path)}: cannot write the mission"
    check_mission(mission, where)
    _check_readable(mission, where)
    writer(path, mission)


def _check_readable(mission, where: str) -> None:
    """What our readers refuse is not written either (a file we write must read back): a frame they do not
    take, a missing altitude on a global frame (except QGC's calculated-above-terrain items, which a .plan
    keeps), an empty mission."""
    import math

    from ..errors import FormatError
    from ..mavlink import FRAME_KIND, ITEM_FRAMES

    if not mission.mission_items and mission.fence.empty and not mission.rally:
        raise FormatError(f"{where}: the mission has no items")
    above = mission.metadata.get("above_terrain_m", {})
    for it in mission.items:
        if it.frame not in ITEM_FRAMES:
            raise FormatError(f"{where}: item seq {it.seq}: frame {it.frame} is not a mission frame "
                              f"(supported: {', '.join(f'{k} {v}' for k, v in ITEM_FRAMES.items())})")
        if it.frame in FRAME_KIND and math.isnan(it.z) and it.seq not in above:
            raise FormatError(f"{where}: item seq {it.seq}: the altitude is missing (NaN) in frame {it.frame}")


def read_mission(path, *, autopilot: str | None = None, vehicle: str | None = None):
    """Read a mission file in the format its extension names.

    ``autopilot`` ("ardupilot", "px4") and ``vehicle`` (a :data:`VEHICLES` name) are used by formats that do
    not record them (QGC WPL: default ArduPilot multirotor); a .plan's own ``firmwareType`` and
    ``vehicleType`` win.
    """
    return _pick(_readers(), path, "read")(path, autopilot=autopilot, vehicle=vehicle)
