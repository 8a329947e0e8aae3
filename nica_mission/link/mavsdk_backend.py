"""The mavsdk 4 backend (``--backend mavsdk``): MAVSDK's C++ mission transfer through its Python binding.

mavsdk >= 4 is a ctypes binding to ``libcmavsdk.so`` (no ``mavsdk_server``, no gRPC). This session offers the
same operations as :class:`~nica_mission.link.pymavlink_backend.PymavlinkSession`, so :func:`nica_mission.link.upload` applies
the same autopilot rules and the same verification to both.

Differences from the pymavlink backend, all MAVSDK's own:

* connection strings are translated to MAVSDK's (``udpin://``, ``udpout://``, ``tcpout://``, ``tcpin://``,
  ``serial://DEV:BAUD``);
* the ack timeout is MAVSDK's transfer timeout (``Mavsdk::set_timeout_s``); its retry count is fixed inside
  MAVSDK (5), so ``retries`` does not apply; the rest of :class:`~nica_mission.link.policy.RetryPolicy` does:
  a timed-out upload is started over only after an attempt that got an item through, within ``restarts``,
  and each attempt is guarded by the policy's bound (a download, whose progress MAVSDK does not report, is
  not started over);
* an error ACK arrives as a MissionRaw result (e.g. NO_SPACE as TOO_MANY_MISSION_ITEMS): it is reported with
  the MAV_MISSION_RESULT it stands for;
* no MAVLink 2 signing (mavsdk 4's Python API does not expose it): ``--signing-key`` is refused;
* MAVSDK's console log is silenced (library code does not print).
"""

from __future__ import annotations

import ctypes
import threading
import time

from ..errors import LinkError
from ..mission import MissionItem
from .items import item_from_wire
from .policy import MAVSDK_RETRIES, RetryPolicy
from .types import LinkOptions, NoSpaceError, TransferStats, Vehicle, check_serial_device, parse_connection
from .wire import check_wire

# mavsdk.Autopilot -> HEARTBEAT.autopilot (MAV_AUTOPILOT)
_AUTOPILOT_CODE = {1: 12, 2: 3}  # PX4, ArduPilot; UNKNOWN/GENERIC -> 0
# MissionRawResult names -> the MAV_MISSION_RESULT MAVSDK made them from (mavlink_mission_transfer_client)
_RESULT_AS_ACK = {"TOO_MANY_MISSION_ITEMS": "MAV_MISSION_NO_SPACE", "DENIED": "MAV_MISSION_DENIED",
                  "UNSUPPORTED": "MAV_MISSION_UNSUPPORTED", "INVALID_SEQUENCE": "MAV_MISSION_INVALID_SEQUENCE",
                  "PROTOCOL_ERROR": "MAV_MISSION_ERROR", "TRANSFER_CANCELLED": "MAV_MISSION_OPERATION_CANCELLED",
                  "INVALID_ARGUMENT": "MAV_MISSION_INVALID"}


def mavsdk_url(url: str) -> str:
    """A pymavlink/MAVProxy connection string in MAVSDK's syntax."""
    kind, address, baud = parse_connection(url)
    if kind == "serial":
        return f"serial://{address}:{baud}"
    return {"udpin": "udpin://", "udpout": "udpout://", "tcp": "tcpout://", "tcpin": "tcpin://"}[kind] + address


def _quiet():
    from mavsdk import log_subscribe

    log_subscribe(lambda *args: True)


class MavsdkSession:
    """A mission session with one vehicle through mavsdk 4 (context manager)."""

    def __init__(self, url: str, options: LinkOptions):
        if options.signing_key is not None:
            raise LinkError("--signing-key: the mavsdk backend cannot sign MAVLink 2 messages "
                            "(mavsdk 4 does not expose signing); use --backend pymavlink")
        self.url = url
        self.options = options
        self.vehicle: Vehicle | None = None
        self._mavsdk = None
        self._system = None
        self._mission = None

    def __enter__(self):
        try:
            from mavsdk import ComponentType, Configuration, Mavsdk
            from mavsdk.plugins.mission_raw import MissionRaw
        except ImportError as exc:
            raise LinkError(f"--backend mavsdk: mavsdk >= 4 is not installed ({exc})") from None
        _quiet()
        check_serial_device(self.url)
        target = mavsdk_url(self.url)
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        cfg.system_id = self.options.source_system
        cfg.component_id = self.options.source_component
        lib = cfg._lib
        # Heartbeats from the start: a vehicle on udpin learns our address only from our first packet.
        lib.mavsdk_configuration_set_always_send_heartbeats.argtypes = [ctypes.c_void_p, ctypes.c_int]
        lib.mavsdk_configuration_set_always_send_heartbeats(cfg._handle, 1)
        self._mavsdk = Mavsdk(cfg)
        try:
            lib.mavsdk_set_timeout_s.argtypes = [ctypes.c_void_p, ctypes.c_double]
            lib.mavsdk_set_timeout_s.restype = None
            lib.mavsdk_set_timeout_s(self._mavsdk._handle, float(self.options.ack_timeout_s))
            result = self._mavsdk.add_any_connection(target)
            if int(result) != 0:
                raise LinkError(f"--connect {self.url}: cannot open ({target}): {getattr(result, 'name', result)}")
            self._system = self._wait_system()
            self._mission = MissionRaw(self._system)
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def __exit__(self, *exc):
        if self._mavsdk is not None:
            self._mavsdk.destroy()
            self._mavsdk = None
        self._system = self._mission = None

    def _wait_system(self):
        o = self.options
        deadline = time.monotonic() + o.heartbeat_timeout_s
        heard = set()
        while time.monotonic() < deadline:
            for system in self._mavsdk.get_systems():
                if not system.has_autopilot():
                    continue
                sysid = int(system.get_system_id())
                heard.add(sysid)
                if o.target_system is not None and sysid != o.target_system:
                    continue
                comps = system.component_ids()
                comp = o.target_component or (1 if 1 in comps else (comps[0] if comps else 1))
                code = _AUTOPILOT_CODE.get(int(system.autopilot_type()), 0)
                self.vehicle = Vehicle(sysid, comp, code, int(system.vehicle_type()))
                return system
            time.sleep(0.05)
        want = f"system {o.target_system}" if o.target_system is not None else "a vehicle"
        hint = (f" (heard {', '.join(f'system {s}' for s in sorted(heard))}; check --target-system)" if heard
                else " (heard nothing; check --connect, the vehicle and its link)")
        raise LinkError(f"no HEARTBEAT from {want} on {self.url} within {o.heartbeat_timeout_s:g} s{hint}")

    def _who(self) -> str:
        return f"system {self.vehicle.system}"

    def _fail(self, what: str, result, stats=None):
        name = getattr(result, "name", str(result))
        ack = _RESULT_AS_ACK.get(name)
        text = f"{self._who()} {what}: {ack or name} (MAVSDK MissionRaw result {name})"
        if name == "TOO_MANY_MISSION_ITEMS":
            raise NoSpaceError(text)
        raise LinkError(text)

    @property
    def policy(self) -> RetryPolicy:
        return RetryPolicy.of(self.options, retries=MAVSDK_RETRIES)

    def upload_items(self, items, *, mission_type: int = 0, progress=None) -> TransferStats:
        from mavsdk.plugins.mission_raw import MissionPlan, MissionRawResult

        check_wire(items)
        raw = [_to_mavsdk(it) for it in items]
        if mission_type != 0:
            return self._upload_other(raw, mission_type, len(items))
        policy = self.policy
        n = len(items)
        stats = TransferStats(items=n)
        t0 = time.monotonic()
        attempt = 0
        while True:
            done = threading.Event()
            outcome = {"done": 0}

            def callback(result, data, _user, done=done, outcome=outcome):
                if result == MissionRawResult.NEXT:
                    if data is not None and data.progress == data.progress:
                        outcome["done"] = max(outcome["done"], int(round(data.progress * n)))
                        if progress:
                            progress("upload", outcome["done"], n)
                    return
                outcome["result"] = result
                done.set()

            self._mission.upload_mission_with_progress_async(MissionPlan(raw), callback)
            # MAVSDK times out on its own; the policy's bound only guards against a callback that never comes.
            limit = policy.attempt_bound_s(n)
            if not done.wait(limit):
                self._mission.cancel_mission_upload()
                raise LinkError(f"{self._who()}: the upload did not finish within {limit:g} s (MAVSDK, "
                                f"{policy.tried()} per item)")
            result = outcome["result"]
            if result == MissionRawResult.SUCCESS:
                break
            if result != MissionRawResult.TIMEOUT:
                self._fail("rejected the mission", result)
            if not policy.may_restart(attempt, outcome["done"] - 1):
                self._fail(f"timed out during the upload after {outcome['done']} of {n} items (MAVSDK, "
                           f"{policy.tried()}{policy.restarted(attempt, 'upload')})", result)
            attempt += 1
            stats.notes.append("restarted the upload after a MAVSDK timeout")
        stats.seconds = time.monotonic() - t0
        return stats

    def download_items(self, *, mission_type: int = 0, progress=None) -> list[MissionItem]:
        from mavsdk.plugins.mission_raw import MissionRawError, MissionRawResult

        if mission_type != 0:
            return self._download_other(mission_type)
        try:
            raw = self._mission.download_mission()
        except MissionRawError as exc:
            result = getattr(exc, "result", None)
            if result == MissionRawResult.NO_MISSION_AVAILABLE:
                return []
            self._fail(f"did not send its mission (MAVSDK, {self.policy.tried()} per request; not started over: "
                       "MAVSDK does not say how far it got)" if result == MissionRawResult.TIMEOUT else
                       "refused the download", result)
        items = [item_from_wire(r.seq, r.frame, r.command, r.current, r.autocontinue, r.param1, r.param2, r.param3,
                                r.param4, r.x, r.y, r.z, r.mission_type) for r in raw]
        if progress:
            progress("download", len(items), len(items))
        return items

    def home_position(self) -> tuple[float, float, float] | None:
        """The vehicle's HOME_POSITION (lat, lon, alt AMSL) as MAVSDK's telemetry holds it (it asks for it
        itself), waited for up to the ack timeout; None when the vehicle sends none."""
        import math

        from mavsdk.plugins.telemetry import Telemetry

        telemetry = Telemetry(self._system)
        deadline = time.monotonic() + self.options.ack_timeout_s
        while True:
            h = telemetry.home()
            values = (h.latitude_deg, h.longitude_deg, h.absolute_altitude_m)
            if all(math.isfinite(v) for v in values) and (h.latitude_deg or h.longitude_deg):
                return values
            if time.monotonic() >= deadline:
                return None
            time.sleep(0.05)

    # MissionRaw's geofence and rally-point transfers (MAVSDK mission_raw.h: upload_geofence, upload_rally_points,
    # download_geofence, download_rallypoints), blocking, with MAVSDK's own timeouts.
    _OTHER = {1: ("geofence", "upload_geofence", "download_geofence"),
              2: ("rally points", "upload_rally_points", "download_rallypoints")}

    def _upload_other(self, raw, mission_type: int, n: int) -> TransferStats:
        from mavsdk.plugins.mission_raw import MissionRawError

        if mission_type not in self._OTHER:
            raise LinkError(f"the mavsdk backend cannot upload mission_type {mission_type}")
        what, up, _ = self._OTHER[mission_type]
        t0 = time.monotonic()
        try:
            getattr(self._mission, up)(raw)
        except MissionRawError as exc:
            self._fail(f"rejected the {what}", getattr(exc, "result", exc))
        return TransferStats(items=n, seconds=time.monotonic() - t0)

    def _download_other(self, mission_type: int) -> list[MissionItem]:
        from mavsdk.plugins.mission_raw import MissionRawError, MissionRawResult

        if mission_type not in self._OTHER:
            raise LinkError(f"the mavsdk backend cannot download mission_type {mission_type}")
        what, _, down = self._OTHER[mission_type]
        try:
            raw = getattr(self._mission, down)()
        except MissionRawError as exc:
            if getattr(exc, "result", None) == MissionRawResult.NO_MISSION_AVAILABLE:
                return []
            self._fail(f"did not send its {what}", getattr(exc, "result", exc))
        return [item_from_wire(r.seq, r.frame, r.command, r.current, r.autocontinue, r.param1, r.param2, r.param3,
                               r.param4, r.x, r.y, r.z, mission_type) for r in raw]

    def clear(self, *, mission_type: int = 0) -> None:
        from mavsdk.plugins.mission_raw import MissionRawError

        if mission_type != 0:
            raise LinkError("the mavsdk backend clears missions only (MissionRaw.clear_mission)")
        try:
            self._mission.clear_mission()
        except MissionRawError as exc:
            self._fail("refused MISSION_CLEAR_ALL", getattr(exc, "result", exc))


def _to_mavsdk(it: MissionItem):
    from mavsdk.plugins.mission_raw import MissionItem as RawItem

    return RawItem(it.seq, it.frame, it.command, it.current, it.autocontinue, float(it.param1), float(it.param2),
                   float(it.param3), float(it.param4), int(it.x), int(it.y), float(it.z), it.mission_type)
