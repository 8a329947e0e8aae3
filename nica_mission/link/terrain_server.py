"""Serve terrain to ArduPilot from the user's DTM: answer TERRAIN_REQUEST with TERRAIN_DATA.

ArduPilot cannot arm a terrain-frame mission without terrain data ("PreArm: waiting for terrain data") and
asks the ground station for it (MAVLink terrain protocol; AP_Terrain, MAVProxy's terrain module):

* ``TERRAIN_REQUEST(lat, lon, grid_spacing, mask)``: (lat, lon) is the south-west corner of a 32 x 28 block of
  grid points ``grid_spacing`` metres apart (28 north, 32 east); the 56 bits of ``mask`` are its 4 x 4
  sub-blocks, row-major 7 x 8: bit ``b`` covers points ``4 * (b // 8)`` .. +3 north and ``4 * (b % 8)`` .. +3
  east of the corner.
* ``TERRAIN_DATA(lat, lon, grid_spacing, gridbit, data[16])`` answers one bit: the request's own lat/lon
  (the vehicle matches them exactly), and 16 int16 heights in metres AMSL, ``data[4 * i + j]`` being the
  point ``i`` steps north and ``j`` steps east of the sub-block's corner.
* ``TERRAIN_REPORT(pending, loaded)`` shows the vehicle's progress.
* ArduPilot sends TERRAIN_REQUEST and TERRAIN_REPORT only on a link that asked for them, and asks at the
  rate it is given (seen on ArduCopter 4.7 SITL): :func:`request_terrain_messages` sets both with
  MAV_CMD_SET_MESSAGE_INTERVAL, or with REQUEST_DATA_STREAM (MAV_DATA_STREAM_EXTRA3, where GCS_MAVLink
  schedules MSG_TERRAIN) when the vehicle does not accept that command.

Where the points are
--------------------
The vehicle indexes its grid from the integer-degree corner south-west of it with ArduPilot's flat-earth
``Location::get_distance_NE`` (1e-7 degree = 0.011131884502145034 m; east distances scaled by the cosine of
the mean latitude), and places each block every 24 x 28 grid steps (neighbours overlap by one sub-block).
So the point the vehicle associates with a height is the one at (north, east) = (X, Y) * grid_spacing from that
corner in that same geometry, with X, Y the grid indices counted from the corner (``AP_Terrain``'s
``calculate_grid_info``). MAVProxy instead offsets from the block corner along a great circle, which differs by
up to tens of metres in longitude far from the degree corner. A request whose corner is not on ArduPilot's
block lattice (another autopilot) is answered with offsets from its own corner in the same geometry. The geometry
is :mod:`nica_mission.ap_terrain`'s, which the flight model reads the vehicle's ground from.

Heights are the DTM's bilinear heights (:meth:`Terrain.height_at_latlon`), rounded to the metre
(:func:`nica_mission.ap_terrain.served_heights_m`, the function the flight model reads the vehicle's ground
from). A sub-block
with a point outside the DTM is not answered (the vehicle then keeps asking and reports it pending).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..ap_terrain import LOCATION_SCALING_FACTOR, longitude_scale as _longitude_scale, offset as _offset
from ..ap_terrain import degree_corner as _degree_corner, served_heights_m
from .commands import MAV_RESULT_ACCEPTED, set_message_interval

BLOCK_SPACING_X = 24   # grid steps between block corners, north (TERRAIN_GRID_BLOCK_SPACING_X)
BLOCK_SPACING_Y = 28   # east
MUL_Y = 8              # sub-blocks per block row (east)
ALL_BITS = (1 << 56) - 1


def block_points(lat_e7: int, lon_e7: int, spacing_m: int, bit: int):
    """Latitudes and longitudes (degrees, 16 each, in TERRAIN_DATA order) of one requested sub-block."""
    lat, lon = _block_points_e7(lat_e7, lon_e7, spacing_m, bit)
    return lat * 1e-7, lon * 1e-7


def _block_points_e7(lat_e7: int, lon_e7: int, spacing_m: int, bit: int):
    i = np.repeat(np.arange(4), 4) + 4 * (bit // MUL_Y)   # north steps from the block corner
    j = np.tile(np.arange(4), 4) + 4 * (bit % MUL_Y)      # east steps
    ref_lat, ref_lon = _degree_corner(lat_e7), _degree_corner(lon_e7)
    north = (lat_e7 - ref_lat) * LOCATION_SCALING_FACTOR
    east = (lon_e7 - ref_lon) * LOCATION_SCALING_FACTOR * float(_longitude_scale((lat_e7 + ref_lat) / 2))
    gx, gy = round(north / (BLOCK_SPACING_X * spacing_m)), round(east / (BLOCK_SPACING_Y * spacing_m))
    on_lattice = (abs(north - gx * BLOCK_SPACING_X * spacing_m) < 2.0
                  and abs(east - gy * BLOCK_SPACING_Y * spacing_m) < 2.0)
    if on_lattice:
        lat, lon = _offset(ref_lat, ref_lon, (gx * BLOCK_SPACING_X + i) * spacing_m,
                           (gy * BLOCK_SPACING_Y + j) * spacing_m)
    else:
        lat, lon = _offset(lat_e7, lon_e7, i * spacing_m, j * spacing_m)
    return lat, lon


def block_heights(terrain, lat_e7: int, lon_e7: int, spacing_m: int, bit: int, *, fill_outside: bool = False):
    """The 16 int16 heights of a sub-block, or None when a point is outside the DTM.

    ``fill_outside``: points outside the DTM get the highest DTM height of the sub-block's other points (the
    DTM's highest where none is inside) instead. ArduPilot asks for whole 3.2 x 2.8 km blocks (at 100 m)
    around the mission and the vehicle and never loads the rest while one is missing (seen on ArduCopter 4.7
    SITL with the Damavand DTM); a higher ground than the real one only makes terrain following climb.
    """
    h = served_heights_m(terrain, *_block_points_e7(lat_e7, lon_e7, spacing_m, bit))
    inside = np.isfinite(h)
    if not inside.all():
        if not fill_outside:
            return None
        h = np.where(inside, h, h[inside].max() if inside.any() else np.ceil(terrain.max_height_m))
    return [int(v) for v in np.clip(h, -32768, 32767)]


def request_refusal(lat_e7: int, lon_e7: int, spacing_m: int) -> str | None:
    """Why a TERRAIN_REQUEST cannot be answered (None: it can). ArduPilot's TERRAIN_SPACING is a positive
    number of metres and its block corners are on the globe; a request that breaks either is no block of
    any grid (a spacing of 0 would put all 16 points of a sub-block on its corner)."""
    if spacing_m <= 0:
        return f"grid_spacing {spacing_m}"
    if not (-90e7 <= lat_e7 <= 90e7 and -180e7 <= lon_e7 <= 180e7):
        return f"corner {lat_e7 / 1e7:g}, {lon_e7 / 1e7:g} is not on the globe"
    return None


MSG_ID_TERRAIN_REQUEST = 133
MSG_ID_TERRAIN_REPORT = 136
MAV_DATA_STREAM_EXTRA3 = 12


def request_terrain_messages(link, vehicle, rate_hz: float) -> str:
    """Ask ``vehicle`` to send TERRAIN_REQUEST and TERRAIN_REPORT on ``link`` at ``rate_hz``; return how.

    MAV_CMD_SET_MESSAGE_INTERVAL for each message; if the vehicle refuses it or never answers,
    REQUEST_DATA_STREAM for the stream that carries them.
    """
    for msg_id in (MSG_ID_TERRAIN_REQUEST, MSG_ID_TERRAIN_REPORT):
        if set_message_interval(link, vehicle, msg_id, rate_hz) != MAV_RESULT_ACCEPTED:
            link.send(link.mav.request_data_stream_encode(vehicle.system, vehicle.component, MAV_DATA_STREAM_EXTRA3,
                                                          max(1, int(round(rate_hz))), 1))
            return "REQUEST_DATA_STREAM"
    return "MAV_CMD_SET_MESSAGE_INTERVAL"


@dataclass
class TerrainStats:
    """What a terrain-serving run did."""

    requested_with: str | None = None               # how the terrain messages were asked for
    filled_outside: bool = False                    # outside_dtm blocks were answered (fill_outside)
    nothing_pending_s: float | None = None          # from the start to the report that showed nothing pending
    requests: int = 0
    malformed: int = 0                              # TERRAIN_REQUEST not answered: no block of any grid
    blocks_sent: int = 0
    outside_dtm: set = field(default_factory=set)   # (lat, lon, spacing, bit) not answered
    reports: int = 0
    pending: int | None = None                      # from the last TERRAIN_REPORT
    loaded: int | None = None
    done: bool = False
    seconds: float = 0.0

    def summary(self) -> str:
        state = "nothing pending" if self.done else (
            "no TERRAIN_REPORT received" if self.reports == 0 else f"{self.pending} blocks still pending")
        if self.done:
            state += f" after {self.nothing_pending_s:.1f} s"
        text = (f"{self.requests} TERRAIN_REQUEST, {self.blocks_sent} TERRAIN_DATA sent in {self.seconds:.1f} s; "
                f"{state}")
        if self.loaded is not None:
            text += f", {self.loaded} loaded"
        if self.outside_dtm:
            text += (f"; {len(self.outside_dtm)} requested blocks reach outside the DTM"
                     + (" (filled with the highest DTM height near them)" if self.filled_outside else
                        ", not answered (--fill-outside-dtm answers them)"))
        if self.malformed:
            text += f"; {self.malformed} malformed TERRAIN_REQUEST ignored"
        if self.requested_with:
            text += f" (asked with {self.requested_with})"
        return text


class TerrainServer:
    """Answers TERRAIN_REQUEST on ``link`` from ``terrain`` and follows TERRAIN_REPORT, message by message, so
    that a caller's own receive loop (``rehearse``) can serve terrain while it does other things.

    A sub-block is sent again only when it is requested again more than ``resend_s`` after it was sent
    (ArduPilot repeats its request every 2 s while data is missing, so a lost TERRAIN_DATA is re-sent, and a
    request crossing our data is not answered twice). ``max_rate_hz`` paces TERRAIN_DATA (a 57600 baud radio
    carries about 100 a second); None sends as fast as asked. A malformed request (:func:`request_refusal`) is
    answered with nothing and counted; ``warn(text)`` is told the first time each reason is seen.
    """

    def __init__(self, link, terrain, *, max_rate_hz: float | None = None, resend_s: float = 3.0,
                 fill_outside: bool = False, warn=None):
        self.link, self.terrain = link, terrain
        self.warn = warn or (lambda text: None)
        self._warned: set[str] = set()
        self.fill_outside = fill_outside
        self.stats = TerrainStats(filled_outside=fill_outside)
        self.resend_s = resend_s
        self._gap = 1.0 / max_rate_hz if max_rate_hz else 0.0
        self._sent_at: dict[tuple, float] = {}
        self.last_request: float | None = None    # monotonic time of the last TERRAIN_REQUEST
        self.zero_since: float | None = None      # since when TERRAIN_REPORT has said nothing is pending

    def handle(self, msg) -> None:
        """Take a TERRAIN_REQUEST (answer it) or a TERRAIN_REPORT (note it); other messages are ignored."""
        now = time.monotonic()
        kind = msg.get_type()
        stats = self.stats
        if kind == "TERRAIN_REPORT":
            stats.reports += 1
            stats.pending, stats.loaded = int(msg.pending), int(msg.loaded)
            if stats.pending != 0:
                self.zero_since = None
            elif self.zero_since is None:
                self.zero_since = now
            return
        if kind != "TERRAIN_REQUEST":
            return
        stats.requests += 1
        self.last_request = now
        why = request_refusal(msg.lat, msg.lon, msg.grid_spacing)
        if why is not None:
            stats.malformed += 1
            if why not in self._warned:
                self._warned.add(why)
                self.warn(f"ignored a malformed TERRAIN_REQUEST ({why}); serving on")
            return
        self.zero_since = None
        for bit in range(56):
            if not (msg.mask >> bit) & 1:
                continue
            key = (msg.lat, msg.lon, msg.grid_spacing, bit)
            if now - self._sent_at.get(key, -math.inf) < self.resend_s or (key in stats.outside_dtm
                                                                            and not self.fill_outside):
                continue
            data = block_heights(self.terrain, msg.lat, msg.lon, msg.grid_spacing, bit)
            if data is None:
                stats.outside_dtm.add(key)
                if self.fill_outside:
                    data = block_heights(self.terrain, msg.lat, msg.lon, msg.grid_spacing, bit, fill_outside=True)
            if data is None:
                stats.outside_dtm.add(key)
                continue
            self.link.send(self.link.mav.terrain_data_encode(msg.lat, msg.lon, msg.grid_spacing, bit, data))
            self._sent_at[key] = time.monotonic()
            stats.blocks_sent += 1
            if self._gap:
                time.sleep(self._gap)

    def nothing_pending(self, quiet_s: float) -> bool:
        """A TERRAIN_REPORT said nothing is pending, and no request came for ``quiet_s``."""
        now = time.monotonic()
        return (self.zero_since is not None and self.stats.pending == 0
                and (self.last_request is None or now - self.last_request >= quiet_s))


def serve_terrain(link, terrain, *, timeout_s: float = 60.0, vehicle=None, system: int | None = None,
                  request_rate_hz: float | None = None, max_rate_hz: float | None = None, resend_s: float = 3.0,
                  quiet_s: float = 2.5, fill_outside: bool = False, progress=None, warn=None) -> TerrainStats:
    """Answer TERRAIN_REQUEST from ``terrain`` until a TERRAIN_REPORT shows nothing pending, or ``timeout_s``.

    ``link`` is a :class:`nica_mission.link.pymavlink_backend.MavlinkConnection`. With ``request_rate_hz`` and
    the ``vehicle`` the terrain messages are first asked for at that rate (:func:`request_terrain_messages`);
    without, another link must have asked for them. Done means: a TERRAIN_REPORT with pending 0 and no
    request for ``quiet_s`` (see :class:`TerrainServer` for the rest). ``progress(stats)`` is called after
    each message and at least every 0.25 s while none comes (a display of a silent wait); ``warn(text)`` for
    malformed requests (ignored).
    """
    server = TerrainServer(link, terrain, max_rate_hz=max_rate_hz, resend_s=resend_s, fill_outside=fill_outside,
                           warn=warn)
    stats = server.stats
    t0 = time.monotonic()
    deadline = t0 + timeout_s
    if vehicle is not None:
        system = vehicle.system
        if request_rate_hz is not None:
            stats.requested_with = request_terrain_messages(link, vehicle, request_rate_hz)
    while True:
        now = time.monotonic()
        if now >= deadline:
            break
        msg = link.recv(("TERRAIN_REQUEST", "TERRAIN_REPORT"), min(0.25, deadline - now), system=system)
        if msg is not None:
            server.handle(msg)
            if msg.get_type() == "TERRAIN_REPORT" and server.nothing_pending(quiet_s):
                stats.done = True
                stats.nothing_pending_s = server.zero_since - t0
                break
        if progress:
            progress(stats)
    stats.seconds = time.monotonic() - t0
    return stats
