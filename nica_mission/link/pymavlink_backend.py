"""The pymavlink backend: the mission protocol driven message by message (see :mod:`nica_mission.link`).

:class:`MavlinkConnection` is the raw link (GCS heartbeat thread, thread-safe sending, filtered receiving),
also used by the terrain server and ``rehearse``; :class:`PymavlinkSession` implements
:class:`~nica_mission.link.types.MissionSession` on it.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import threading
import time

from ..errors import LinkError
from ..formats._fields import wire_xy
from ..mission import MissionItem
from .items import compare_items, item_from_wire
from .policy import RetryPolicy
from .types import (MAV_AUTOPILOT_INVALID, MAV_MISSION_ACCEPTED, MAV_MISSION_INVALID_SEQUENCE, MAV_MISSION_NO_SPACE,
                    MAV_STATE_ACTIVE, MAV_TYPE_GCS, MISSION_OPERATION_CANCELLED, LinkOptions, NoSpaceError,
                    TransferStats, Vehicle, check_serial_device, parse_connection, result_name)
from .wire import check_wire

MAV_CMD_REQUEST_MESSAGE = 512
MSG_HOME_POSITION = 242


class _Stalled(LinkError):
    """The vehicle stopped answering in the middle of a transfer (it gave up its side); ``reached`` is the
    furthest item the attempt got through (-1: none), which decides whether it is started over."""

    def __init__(self, message: str, after_last: bool = False, reached: int = -1):
        super().__init__(message)
        self.after_last = after_last
        self.reached = reached


class LinkClosed(LinkError):
    """The stream link (TCP) was closed or reset by the other end."""


class _NoAnswer(LinkError):
    """A request went unanswered ``retries + 1`` times."""


def _same_upload(sent, back, autopilot: str) -> bool:
    """Read-back equal to what was sent, with the autopilot's normalisations (:func:`compare_items`)."""
    return not compare_items(sent, back, autopilot)


def _mavutil():
    """pymavlink's mavutil with the MAVLink 2 ardupilotmega dialect loaded (pymavlink reads MAVLINK20)."""
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil

    if getattr(mavutil, "current_dialect", None) != "ardupilotmega" or \
            not mavutil.mavlink.__name__.startswith("pymavlink.dialects.v20"):
        mavutil.set_dialect("ardupilotmega")
    return mavutil


class MavlinkConnection:
    """A pymavlink connection with the GCS HEARTBEAT thread, thread-safe sending and filtered receiving."""

    def __init__(self, url: str, options: LinkOptions):
        self.url = url
        self.options = options
        self.kind, self.address, self.baud = parse_connection(url)
        self.conn = None
        self._send_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = None
        self.statustext: list[tuple[float, int, str]] = []  # (time, severity, text) from the vehicle
        self.home_position: tuple[float, float, float] | None = None  # the last HOME_POSITION heard
        self.closed: str | None = None       # why the stream link ended (TCP EOF or reset), once it did
        self.unsigned_refused = 0            # unsigned packets dropped while signing (the vehicle does not sign)

    # -- lifetime
    def open(self) -> "MavlinkConnection":
        mavutil = _mavutil()
        device = {"udpin": "udpin:", "udpout": "udpout:", "tcp": "tcp:", "tcpin": "tcpin:",
                  "serial": ""}[self.kind] + self.address
        kwargs = dict(source_system=self.options.source_system, source_component=self.options.source_component,
                      dialect="ardupilotmega", autoreconnect=False)
        if self.kind == "serial":
            kwargs["baud"] = self.baud
        if self.kind == "tcp":
            kwargs.update(retries=0, reconnect_delay=0)
        check_serial_device(self.url)
        try:
            with contextlib.redirect_stdout(io.StringIO()):  # pymavlink prints its connection attempts
                if self.kind == "serial":
                    # never mavlink_connection: it opens a regular file as a log and runs an executable
                    self.conn = mavutil.mavserial(self.address, baud=self.baud, autoreconnect=False,
                                                  source_system=self.options.source_system,
                                                  source_component=self.options.source_component)
                else:
                    self.conn = mavutil.mavlink_connection(device, **kwargs)
        except ModuleNotFoundError as exc:
            raise LinkError(f"--connect {self.url}: serial links need {exc.name!r} (pip install pyserial)") \
                if exc.name == "serial" else LinkError(f"--connect {self.url}: cannot open: {exc}") from None
        except Exception as exc:  # pymavlink raises OSError, serial.SerialException, ValueError, ...
            reason = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
            raise LinkError(f"--connect {self.url}: cannot open: {reason}") from None
        if self.options.signing_key is not None:
            self.conn.setup_signing(self.options.signing_key, sign_outgoing=True,
                                    allow_unsigned_callback=self._refuse_unsigned)
        self._watch_stream()
        self._thread = threading.Thread(target=self._heartbeats, name="nica-gcs-heartbeat", daemon=True)
        self._thread.start()
        return self

    def _refuse_unsigned(self, _mav, _msg_id) -> bool:
        """pymavlink asks this for every unsigned packet on a signed link: count it, refuse it."""
        self.unsigned_refused += 1
        return False

    def signing_heard(self) -> str:
        """What arrived that signing dropped, for a timeout message ('' when nothing did)."""
        if self.conn is None or self.options.signing_key is None:
            return ""
        bad = self.conn.mav.signing.badsig_count
        parts = []
        if self.unsigned_refused:
            parts.append(f"{self.unsigned_refused} unsigned packets arrived and were dropped: the vehicle answers "
                         "unsigned (set its key, or leave out --signing-key)")
        if bad:
            parts.append(f"{bad} signed packets arrived whose signature does not match --signing-key (a wrong key, "
                         "or replayed packets)")
        return "; ".join(parts)

    def _watch_stream(self) -> None:
        """Make a closed TCP link an error. pymavlink's mavtcp only prints "EOF on TCP socket" (and without
        autoreconnect goes on reading the dead socket: a busy loop), mavtcpin reads b"" for ever."""
        conn = self.conn

        def closed(reason: str):
            self.closed = self.closed or reason
            raise LinkClosed(f"--connect {self.url}: {self.closed}")

        if self.kind == "tcp":
            conn.handle_eof = lambda: closed("the vehicle closed the TCP connection")
            conn.handle_disconnect = lambda: closed("the vehicle reset the TCP connection")
        elif self.kind == "tcpin":
            accept = conn.recv
            had_peer = []

            def recv(n=None):
                port = conn.port
                if port is None:
                    if had_peer:  # pymavlink dropped the peer after a failed send
                        closed("the vehicle closed the TCP connection")
                    data = accept(n)  # accepts a vehicle when one connects
                    if conn.port is not None:
                        had_peer.append(True)
                    return data
                try:
                    data = port.recv(n if n is not None else conn.mav.bytes_needed())
                except (BlockingIOError, InterruptedError):
                    return b""
                except OSError as exc:
                    closed(f"the TCP connection failed: {exc.strerror or exc}")
                if not data:
                    closed("the vehicle closed the TCP connection")
                return data

            conn.recv = recv

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self.conn is not None:
            with contextlib.suppress(Exception):
                self.conn.close()
            self.conn = None

    def __enter__(self):
        return self.open()

    def __exit__(self, *exc):
        self.close()

    # -- sending
    def send(self, msg) -> None:
        with self._send_lock:
            if self.closed:
                raise LinkClosed(f"--connect {self.url}: {self.closed}")
            try:
                self.conn.mav.send(msg)
            except OSError as exc:
                raise LinkError(f"--connect {self.url}: send failed: {exc.strerror or exc}") from None

    @property
    def mav(self):
        return self.conn.mav

    def _heartbeats(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.conn.mav.heartbeat_encode(MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, 0, 0, MAV_STATE_ACTIVE)
                with self._send_lock:
                    self.conn.mav.send(msg)
            except Exception:  # a closed or not yet connected socket: the next beat tries again
                pass
            self._stop.wait(1.0)

    # -- receiving
    def recv(self, types, timeout_s: float, *, system: int | None = None, component: int | None = None):
        """The next message of one of ``types`` (from ``system``/``component`` if given, addressed to us or to
        everyone), or None after ``timeout_s``; ``types`` None takes any type. STATUSTEXT from ``system`` is kept
        in :attr:`statustext`."""
        types = set(types) if types is not None else None
        deadline = time.monotonic() + timeout_s
        me = self.options.source_system
        while True:
            if self.closed:
                raise LinkClosed(f"--connect {self.url}: {self.closed}")
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            try:
                msg = self.conn.recv_match(blocking=True, timeout=min(left, 0.2))
            except OSError as exc:
                raise LinkError(f"--connect {self.url}: receive failed: {exc.strerror or exc}") from None
            if msg is None:
                continue
            kind = msg.get_type()
            if kind == "BAD_DATA":
                continue
            src = msg.get_srcSystem()
            if system is not None and src != system:
                continue
            if kind == "STATUSTEXT":
                self.statustext.append((time.monotonic(), msg.severity, msg.text))
                del self.statustext[:-20]
            elif kind == "HOME_POSITION":
                self.home_position = (msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1e3)
            if types is not None and kind not in types:
                continue
            if component is not None and msg.get_srcComponent() != component and kind != "HEARTBEAT":
                continue
            target = getattr(msg, "target_system", 0)
            if target not in (0, me):
                continue
            return msg

    def vehicle_says(self, since: float) -> str:
        texts = [t for when, _, t in self.statustext if when >= since]
        return f" (vehicle says: {texts[-1]})" if texts else ""


class PymavlinkSession:
    """A mission session with one vehicle over pymavlink (context manager)."""

    def __init__(self, url: str, options: LinkOptions):
        self.url = url
        self.options = options
        self.link = MavlinkConnection(url, options)
        self.vehicle: Vehicle | None = None

    def __enter__(self):
        self.link.open()
        try:
            self.vehicle = wait_vehicle(self.link, self.options)
        except BaseException:
            self.link.close()
            raise
        return self

    def __exit__(self, *exc):
        self.link.close()

    # -- helpers
    def _recv(self, types, timeout):
        return self.link.recv(types, timeout, system=self.vehicle.system, component=self.vehicle.component)

    def _target(self):
        return self.vehicle.system, self.vehicle.component

    def _who(self) -> str:
        return f"system {self.vehicle.system}"

    def _item_msg(self, it: MissionItem, mission_type: int):
        return self.link.mav.mission_item_int_encode(*self._target(), it.seq, it.frame, it.command, it.current,
                                                     it.autocontinue, it.param1, it.param2, it.param3, it.param4,
                                                     it.x, it.y, it.z, mission_type)

    # -- the protocol
    def upload_items(self, items, *, mission_type: int = 0, progress=None) -> TransferStats:
        """Upload ``items`` (seq = position); see :meth:`_upload_once` for one attempt, :mod:`.policy` for the
        bounds.

        The vehicle drives an upload, so a vehicle that stops requesting has given up (MAVSDK's server after 5
        of its own retries, ArduPilot after its upload timeout); answering nothing more would hang, and sending
        an unrequested item corrupts the mission on MAVSDK's server (it appends whatever arrives). The upload is
        then restarted from MISSION_COUNT when the policy allows (the attempt got further than any before).
        When the last item got no MISSION_ACK the mission is read back: if it is ours, the ACK was lost and the
        upload is done.
        """
        check_wire(items)
        policy = self.policy
        stats = TransferStats(items=len(items))
        t0 = time.monotonic()
        restarts = 0
        while True:
            try:
                self._upload_once(items, mission_type, stats, progress, t0)
                break
            except _Stalled as exc:
                if exc.after_last:
                    back = self.download_items(mission_type=mission_type)
                    if _same_upload(items, back, self.vehicle.autopilot or "generic"):
                        stats.notes.append("the final MISSION_ACK was lost; the read-back shows the mission")
                        break
                if not policy.may_restart(restarts, exc.reached):
                    raise LinkError(f"{exc}{policy.restarted(restarts, 'upload')}") from None
                restarts += 1
                stats.notes.append(f"restarted the upload: {exc}")
        stats.seconds = time.monotonic() - t0
        return stats

    @property
    def policy(self) -> RetryPolicy:
        return RetryPolicy.of(self.options)

    def _upload_once(self, items, mission_type, stats, progress, t0) -> None:
        """One attempt: MISSION_COUNT (sent again each ``ack_timeout_s`` until the first request, ``retries``
        times), then an item for each request. An item asked for more than ``retries + 1`` times, or no new
        item asked for within the policy's ``silence_s``, ends the attempt (:mod:`.policy`)."""
        o, policy = self.options, self.policy
        n = len(items)
        count_msg = self.link.mav.mission_count_encode(*self._target(), n, mission_type)
        self.link.send(count_msg)
        highest = -1
        misses = 0
        asked = [0] * n
        progress_by = time.monotonic() + policy.silence_s   # a new item must be asked for by then
        while True:
            if time.monotonic() > progress_by and highest >= 0:
                raise _Stalled(f"{self._who()} asked for no new item after item {highest} of {n} within "
                               f"{policy.silence_s:g} s (item {highest} asked for {asked[highest]} times)"
                               f"{self.link.vehicle_says(t0)}", after_last=highest >= n - 1,
                               reached=highest - 1)
            msg = self._recv(("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"), o.ack_timeout_s)
            if msg is None:
                misses += 1
                if highest < 0:
                    if misses > o.retries:
                        raise LinkError(f"{self._who()} did not answer MISSION_COUNT: {policy.tried()}"
                                        f"{self.link.vehicle_says(t0)}{self._heard()}")
                    self.link.send(count_msg)
                    stats.resends += 1
                elif misses > o.retries:
                    stage = (f"stopped requesting items after item {highest} of {n}" if highest < n - 1 else
                             "did not acknowledge the last item (no MISSION_ACK)")
                    raise _Stalled(f"{self._who()} {stage} for {policy.silence_s:g} s"
                                   f"{self.link.vehicle_says(t0)}", after_last=highest >= n - 1,
                                   reached=highest - 1)
                continue
            if getattr(msg, "mission_type", 0) != mission_type:
                continue
            if msg.get_type() == "MISSION_ACK":
                if msg.type == MAV_MISSION_ACCEPTED:
                    if highest >= n - 1:
                        return
                    continue  # the end of an earlier, abandoned transfer
                if msg.type in (MAV_MISSION_INVALID_SEQUENCE, MISSION_OPERATION_CANCELLED) and highest >= 0:
                    continue  # ArduPilot's answer to a duplicate; a cancelled earlier transfer
                says = self.link.vehicle_says(t0)
                where = "to MISSION_COUNT" if highest < 0 else f"after item {highest}"
                text = f"{self._who()} rejected the mission {where}: {result_name(msg.type)}{says}"
                if msg.type == MAV_MISSION_NO_SPACE and highest < 0:
                    raise NoSpaceError(text, says)
                raise LinkError(text)
            seq = msg.seq
            if not 0 <= seq < n:
                raise LinkError(f"{self._who()} requested item {seq} of a {n}-item mission")
            asked[seq] += 1
            if asked[seq] > policy.tries:
                raise LinkError(f"{self._who()} asked for item {seq} of {n} {asked[seq]} times (--retries "
                                f"{o.retries}: each item is sent at most {policy.tries} times): it does not take "
                                f"the item{self.link.vehicle_says(t0)}")
            if msg.get_type() == "MISSION_REQUEST" and "legacy MISSION_REQUEST" not in stats.notes:
                stats.notes.append("legacy MISSION_REQUEST")
            self.link.send(self._item_msg(items[seq], mission_type))
            misses = 0
            if seq <= highest:
                stats.resends += 1
            else:
                highest = seq
                progress_by = time.monotonic() + policy.silence_s
                if progress:
                    progress("upload", seq + 1, n)

    def _heard(self) -> str:
        why = self.link.signing_heard()
        return f" ({why})" if why else ""

    def download_items(self, *, mission_type: int = 0, progress=None) -> list[MissionItem]:
        """Read the vehicle's mission: MISSION_REQUEST_LIST, then each item with MISSION_REQUEST_INT.

        Each request is repeated every ``ack_timeout_s``, ``retries`` times; a vehicle that stops answering
        has given up its side, so the download starts over from the list when the policy allows (the attempt
        got further than any before, :mod:`.policy`).
        """
        policy = self.policy
        t0 = time.monotonic()
        restarts = 0
        while True:
            try:
                return self._download_once(mission_type, progress, t0)
            except _Stalled as exc:
                if not policy.may_restart(restarts, exc.reached):
                    raise LinkError(f"{exc}{policy.restarted(restarts, 'download')}") from None
                restarts += 1

    def _download_once(self, mission_type, progress, t0) -> list[MissionItem]:
        mav = self.link.mav
        req = mav.mission_request_list_encode(*self._target(), mission_type)
        msg = self._exchange(req, ("MISSION_COUNT",), "MISSION_REQUEST_LIST", t0,
                             accept=lambda m: getattr(m, "mission_type", 0) == mission_type)
        n = msg.count
        items = []
        for seq in range(n):
            req = mav.mission_request_int_encode(*self._target(), seq, mission_type)
            try:
                msg = self._exchange(req, ("MISSION_ITEM_INT", "MISSION_ITEM"), f"MISSION_REQUEST_INT {seq}", t0,
                                     accept=lambda m, s=seq: m.seq == s and
                                     getattr(m, "mission_type", 0) == mission_type)
            except _NoAnswer as exc:
                raise _Stalled(f"{exc} (item {seq} of {n})", reached=seq - 1) from None
            if msg.get_type() == "MISSION_ITEM":  # floats from an old vehicle: degrees, or plain param5/6
                if not (math.isfinite(msg.x) and math.isfinite(msg.y)) or \
                        max(abs(msg.x), abs(msg.y)) > (2**31 - 1) / 1e7:
                    raise LinkError(f"{self._who()} sent item {seq} (MISSION_ITEM) with x {msg.x!r}, y {msg.y!r}: "
                                    "no position a mission file can hold")
                x, y = wire_xy(msg.frame, msg.x, msg.y)
            else:
                x, y = msg.x, msg.y
            items.append(item_from_wire(msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue, msg.param1,
                                        msg.param2, msg.param3, msg.param4, x, y, msg.z, mission_type))
            if progress:
                progress("download", seq + 1, n)
        self.link.send(mav.mission_ack_encode(*self._target(), MAV_MISSION_ACCEPTED, mission_type))
        return items

    def home_position(self) -> tuple[float, float, float] | None:
        """The vehicle's HOME_POSITION (lat, lon, alt AMSL), asked for with MAV_CMD_REQUEST_MESSAGE when none
        was heard yet (PX4 sends it unasked, but not often); None when the vehicle sends none."""
        if self.link.home_position is None:
            self.link.send(self.link.mav.command_long_encode(*self._target(), MAV_CMD_REQUEST_MESSAGE, 0,
                                                             MSG_HOME_POSITION, 0, 0, 0, 0, 0, 0))
            self._recv(("HOME_POSITION",), self.options.ack_timeout_s)
        return self.link.home_position

    def clear(self, *, mission_type: int = 0) -> None:
        """MISSION_CLEAR_ALL, answered by MISSION_ACK."""
        t0 = time.monotonic()
        req = self.link.mav.mission_clear_all_encode(*self._target(), mission_type)
        msg = self._exchange(req, ("MISSION_ACK",), "MISSION_CLEAR_ALL", t0,
                             accept=lambda m: getattr(m, "mission_type", 0) == mission_type)
        if msg.type != MAV_MISSION_ACCEPTED:
            raise LinkError(f"{self._who()} refused MISSION_CLEAR_ALL: {result_name(msg.type)}"
                            f"{self.link.vehicle_says(t0)}")
        resent = int((time.monotonic() - t0) // self.options.ack_timeout_s)
        # A CLEAR_ALL sent again before the first ACK came is still in the vehicle's queue: it would clear the
        # mission uploaded next (seen on a loaded PX4 SITL: "vehicle has 0"), and its ACK would pass for the
        # upload's. Wait for the ACK of every extra one before going on.
        for _ in range(resent):
            if self._recv(("MISSION_ACK",), self.options.ack_timeout_s) is None:
                break

    def _exchange(self, request, answers, what: str, t0: float, accept):
        """Send ``request`` until one of ``answers`` passing ``accept`` arrives (an error ACK raises)."""
        o = self.options
        for _ in range(o.retries + 1):
            self.link.send(request)
            deadline = time.monotonic() + o.ack_timeout_s
            while True:
                msg = self._recv((*answers, "MISSION_ACK"), max(0.0, deadline - time.monotonic()))
                if msg is None:
                    break
                if msg.get_type() == "MISSION_ACK" and "MISSION_ACK" not in answers:
                    if msg.type != MAV_MISSION_ACCEPTED and getattr(msg, "mission_type", 0) == \
                            getattr(request, "mission_type", 0):
                        raise LinkError(f"{self._who()} answered {what} with {result_name(msg.type)}"
                                        f"{self.link.vehicle_says(t0)}")
                    continue
                if accept(msg):
                    return msg
        raise _NoAnswer(f"{self._who()} did not answer {what}: {self.policy.tried()}"
                        f"{self.link.vehicle_says(t0)}{self._heard()}")


def wait_vehicle(link: MavlinkConnection, options: LinkOptions) -> Vehicle:
    """Wait for the vehicle's HEARTBEAT (see the module docstring for which one counts)."""
    deadline = time.monotonic() + options.heartbeat_timeout_s
    heard = {}
    while True:
        left = deadline - time.monotonic()
        msg = link.recv(("HEARTBEAT",), left) if left > 0 else None
        if msg is None:
            want = f"system {options.target_system}" if options.target_system is not None else "a vehicle"
            others = ", ".join(f"system {s}" for s in sorted(heard)) if heard else "nothing"
            signing = link.signing_heard()
            hint = (f" (heard {others}; check --target-system)" if heard else
                    f" ({signing})" if signing else " (heard nothing; check --connect, the vehicle and its link)")
            raise LinkError(f"no HEARTBEAT from {want} on {link.url} within {options.heartbeat_timeout_s:g} s{hint}")
        src, comp = msg.get_srcSystem(), msg.get_srcComponent()
        if msg.autopilot == MAV_AUTOPILOT_INVALID or msg.type == MAV_TYPE_GCS or \
                src == options.source_system and comp == options.source_component:
            continue  # another ground station, a companion computer, or our own echo
        heard[src] = msg
        if options.target_system is not None and src != options.target_system:
            continue
        if options.target_component is not None and comp != options.target_component:
            continue
        return Vehicle(src, comp, int(msg.autopilot), int(msg.type))
