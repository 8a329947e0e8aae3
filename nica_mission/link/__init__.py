"""Talk to an autopilot over MAVLink: upload, download, verify and clear missions.

Protocol (MAVLINK.md)
---------------------
* MAVLink 2 (``MAVLINK20=1`` before the dialect is loaded; ``mission_type`` is a MAVLink 2 field), optionally
  signed (:func:`signing_key_bytes`).
* The ground station sends its HEARTBEAT (MAV_TYPE_GCS) at 1 Hz from the moment the link opens: a vehicle on
  ``udpin`` learns where we are only from our first packet.
* The vehicle is the first system whose HEARTBEAT has an autopilot other than MAV_AUTOPILOT_INVALID (or the
  system given as ``target_system``). HEARTBEAT.autopilot 3 is ArduPilot and 12 PX4; for any other value
  (MAVSDK's MissionRawServer announces 0, GENERIC) the autopilot is ``options.autopilot`` if given, else the
  mission file's own (a .plan's ``firmwareType``), else "generic" (items as they are).
* Upload: MISSION_COUNT, then one MISSION_ITEM_INT for each MISSION_REQUEST_INT *or* legacy MISSION_REQUEST
  (ArduPilot SITL asks with the legacy one), until MISSION_ACK. Timeouts as QGC's PlanManager: 1500 ms per
  answer and 5 retries, re-sending what the vehicle last asked for. An error ACK is reported by its
  MAV_MISSION_RESULT name. ArduPilot answers MAV_MISSION_NO_SPACE right after boot: the upload is retried
  for ``no_space_retry_s`` and the caller is told so.
* Retries and deadlines: one policy for both backends (:mod:`.policy`); every number is checked against the
  fields it travels in before anything is sent (:mod:`.wire`).
* Verification reads the mission back (MISSION_REQUEST_LIST) and compares item by item
  (:func:`compare_items`), knowing what ArduPilot stores differently.

Layout: :mod:`.types` (options, vehicle, results, the :class:`MissionSession` protocol), :mod:`.items` (items
on the wire, comparison), one module per backend (:mod:`.pymavlink_backend`, :mod:`.mavsdk_backend`, both
implementing :class:`MissionSession`), :mod:`.terrain_server` (TERRAIN_REQUEST -> TERRAIN_DATA), and this
module: the operations on top of any backend, and the backend registry :data:`BACKENDS`.
"""

from __future__ import annotations

import contextlib
import time
from typing import Callable

from ..errors import LinkError
from ..mission import Mission
from .items import compare_items, f32_shortest, item_from_wire, items_for_autopilot, mission_from_items
from .mavsdk_backend import MavsdkSession, mavsdk_url
from .pymavlink_backend import MavlinkConnection, PymavlinkSession, wait_vehicle
from .types import (LinkOptions, MissionSession, NoSpaceError, TransferStats, UploadReport, Vehicle,
                    parse_connection, result_name, signing_key_bytes)
from .wire import check_wire, wire_refusal

__all__ = ["BACKENDS", "LinkOptions", "MavlinkConnection", "MavsdkSession", "MissionSession", "NoSpaceError",
           "PymavlinkSession", "TransferStats", "UploadReport", "Vehicle", "compare_items", "download",
           "f32_shortest", "item_from_wire", "items_for_autopilot", "mavsdk_url", "mission_from_items",
           "open_session", "parse_connection", "resolve_autopilot", "result_name", "signing_key_bytes",
           "upload", "wait_vehicle", "wire_refusal"]

# name -> session factory; mavsdk_backend imports mavsdk only when a session is entered.
BACKENDS: dict[str, Callable[[str, LinkOptions], MissionSession]] = {
    "pymavlink": PymavlinkSession,
    "mavsdk": MavsdkSession,
}


def resolve_autopilot(vehicle: Vehicle, options: LinkOptions, mission: Mission | None) -> tuple[str, str]:
    """The autopilot whose rules apply, and a note saying where that choice came from."""
    heard = vehicle.autopilot
    if heard:
        if options.autopilot and options.autopilot != heard:
            raise LinkError(f"system {vehicle.system} is {heard} (HEARTBEAT.autopilot {vehicle.autopilot_code}) "
                            f"but --autopilot {options.autopilot} was given")
        return heard, f"{heard} (from its HEARTBEAT)"
    if options.autopilot:
        return options.autopilot, (f"{options.autopilot} (--autopilot; HEARTBEAT.autopilot is "
                                   f"{vehicle.autopilot_code})")
    if mission is not None:
        return mission.autopilot, (f"{mission.autopilot} (from the mission file; HEARTBEAT.autopilot is "
                                   f"{vehicle.autopilot_code})")
    return "generic", f"generic (HEARTBEAT.autopilot is {vehicle.autopilot_code}; give --autopilot to choose)"


def open_session(url: str, options: LinkOptions | None = None, *, backend: str = "pymavlink") -> MissionSession:
    """A session (context manager) of the chosen backend; entering it waits for the vehicle's HEARTBEAT."""
    try:
        make = BACKENDS[backend]
    except KeyError:
        raise LinkError(f"unknown backend {backend!r} ({' or '.join(BACKENDS)})") from None
    return make(url, options or LinkOptions())


def upload(url: str, mission: Mission, options: LinkOptions | None = None, *, backend: str = "pymavlink",
           verify: bool = True, clear: bool = False, progress=None, notify=None, session=None) -> UploadReport:
    """Upload ``mission`` to the vehicle at ``url`` and (by default) read it back and compare.

    ``progress(phase, done, total)`` is called during transfers (phase "upload" or "verify"), ``notify(text)``
    for things the user should know (autopilot choice, NO_SPACE retries). Returns an :class:`UploadReport`;
    a failed verification is reported in it (``verified`` False, ``differences``), not raised. An already open
    ``session`` may be passed instead of ``url``.
    """
    options = options or LinkOptions()
    notify = notify or (lambda text: None)
    t0 = time.monotonic()
    with _vehicle(url, options, backend, session, mission, notify) as (session, autopilot):
        vehicle = session.vehicle
        items = items_for_autopilot(mission, autopilot)
        extras = _fence_and_rally(mission)
        # every number of every transfer checked before the first is sent (a refusal half-way leaves a part)
        check_wire(items)
        for _, label, extra in extras:
            check_wire(extra, f"the {label}")
        if clear:
            session.clear()
            notify("cleared the vehicle's mission (MISSION_CLEAR_ALL)")
        stats = _upload_retrying_no_space(session, items, autopilot, options, progress, notify)
        report = UploadReport(vehicle, autopilot, items, stats, notes=list(stats.notes))
        if verify:
            back = session.download_items(progress=progress)
            if clear and items and not back:
                # A MISSION_CLEAR_ALL the vehicle still held (sent again while it was slow to answer) can be
                # carried out after the upload and wipe it: seen on a loaded PX4 SITL ("vehicle has 0"). The
                # vehicle has answered everything by now: send the mission once more.
                notify("the vehicle holds no mission after the upload (a late MISSION_CLEAR_ALL): sent again")
                report.upload = _upload_retrying_no_space(session, items, autopilot, options, progress, notify)
                report.notes += [*report.upload.notes,
                                 "uploaded again: a late MISSION_CLEAR_ALL had wiped the first upload"]
                back = session.download_items(progress=progress)
            report.differences = compare_items(items, back, autopilot)
            if autopilot == "ardupilot" and back:
                report.vehicle_home = back[0]
        for mission_type, label, extra in extras:
            # an upload of a mission type replaces all the vehicle holds of it: no clear is needed
            session.upload_items(extra, mission_type=mission_type, progress=progress)
            report.notes.append(f"uploaded the {label} ({len(extra)} items, MAV_MISSION_TYPE "
                                f"{mission_type})")
            if verify:
                back = session.download_items(mission_type=mission_type, progress=progress)
                report.differences += [f"{label}: {d}" for d in compare_items(extra, back, autopilot)]
        if verify:
            report.verified = not report.differences
        report.seconds = time.monotonic() - t0
        return report


def _fence_and_rally(mission: Mission):
    """(mission_type, label, items) of the mission's geofence and rally points, those it has. A mission without
    them leaves the vehicle's own alone (as before: nothing is sent)."""
    from ..fence import MAV_MISSION_TYPE_FENCE, MAV_MISSION_TYPE_RALLY, fence_items, rally_items

    out = []
    fence = fence_items(getattr(mission, "fence", None) or _no_fence())
    rally = rally_items(getattr(mission, "rally", ()))
    if fence:
        out.append((MAV_MISSION_TYPE_FENCE, "geofence", fence))
    if rally:
        out.append((MAV_MISSION_TYPE_RALLY, "rally points", rally))
    return out


def _no_fence():
    from ..fence import NO_FENCE

    return NO_FENCE


@contextlib.contextmanager
def _vehicle(url, options, backend, session, mission, notify):
    """``(session, autopilot)``: the given session, or one opened here and closed after; autopilot resolved."""
    own = session is None
    session = session or open_session(url, options, backend=backend)
    try:
        if own:
            session.__enter__()
        vehicle = session.vehicle
        autopilot, why = resolve_autopilot(vehicle, options, mission)
        notify(f"system {vehicle.system} component {vehicle.component}: autopilot {why}")
        yield session, autopilot
    finally:
        if own:
            session.__exit__(None, None, None)


def _upload_retrying_no_space(session, items, autopilot, options, progress, notify) -> TransferStats:
    deadline = None
    while True:
        try:
            return session.upload_items(items, progress=progress)
        except NoSpaceError as exc:
            if autopilot != "ardupilot":
                raise
            now = time.monotonic()
            if deadline is None:
                deadline = now + options.no_space_retry_s
                notify(f"vehicle answered MAV_MISSION_NO_SPACE{exc.vehicle_says}: ArduPilot does so right "
                       f"after boot until it is ready; retrying for up to {options.no_space_retry_s:g} s")
            if now >= deadline:
                raise LinkError(f"{exc} (retried for {options.no_space_retry_s:g} s: ArduPilot says this until it "
                                f"is ready after boot, or when {len(items)} items do not fit its storage)") from None
            time.sleep(1.0)


def download(url: str, options: LinkOptions | None = None, *, backend: str = "pymavlink",
             progress=None, notify=None, session=None, fence_and_rally: bool = False,
             home: tuple[float, float, float] | None = None) -> Mission:
    """Download the vehicle's mission into a :class:`Mission` (ArduPilot: item 0 is its home); with
    ``fence_and_rally`` also its geofence and rally points (MAV_MISSION_TYPE_FENCE / _RALLY).

    Another autopilot's mission holds no home: it is the vehicle's HOME_POSITION, else ``home`` (the user's),
    else a placeholder (the first position at 0 m AMSL). ``metadata["home_from"]`` says which: "item 0",
    "HOME_POSITION", "given" or None (the placeholder).
    """
    options = options or LinkOptions()
    notify = notify or (lambda text: None)
    from dataclasses import replace

    from ..fence import MAV_MISSION_TYPE_FENCE, MAV_MISSION_TYPE_RALLY, fence_from_items, rally_from_items

    with _vehicle(url, options, backend, session, None, notify) as (session, autopilot):
        items = session.download_items(progress=progress)
        # Without a home item (PX4) the mission does not hold its home: ask the vehicle (pymavlink backend).
        heard = session.home_position() if autopilot != "ardupilot" and hasattr(session, "home_position") else None
        home_from = "item 0" if autopilot == "ardupilot" else "HOME_POSITION" if heard else "given" if home else None
        extra = {}
        if fence_and_rally:
            fence = session.download_items(mission_type=MAV_MISSION_TYPE_FENCE)
            rally = session.download_items(mission_type=MAV_MISSION_TYPE_RALLY)
            extra = {"fence": fence_from_items(fence, where="the vehicle's geofence"),
                     "rally": rally_from_items(rally, where="the vehicle's rally points")}
    mission = mission_from_items(items, autopilot, home=heard or home)
    mission = replace(mission, metadata={**mission.metadata, "home_from": home_from})
    return replace(mission, **extra) if extra else mission
