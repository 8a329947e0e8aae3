"""Geofences and rally points: what a mission carries beside its items (MAV_MISSION_TYPE_FENCE and _RALLY).

A :class:`Geofence` holds inclusion / exclusion polygons and circles (QGC's ``geoFence`` section, ArduPilot's
AC_PolyFence_loader, PX4's geofence); a :class:`RallyPoint` is a safe place to return to (QGC's
``rallyPoints``). On the wire (MAVLink mission protocol, ``mission_type`` 1 and 2; common.xml):

* a polygon is one ``NAV_FENCE_POLYGON_VERTEX_INCLUSION`` (5001) or ``_EXCLUSION`` (5002) item per vertex,
  param1 the vertex count, x/y the vertex; a circle is ``NAV_FENCE_CIRCLE_INCLUSION`` (5003) or
  ``_EXCLUSION`` (5004), param1 the radius in metres, x/y the centre; ``NAV_FENCE_RETURN_POINT`` (5000) is the
  breach return point. Fence items are sent in MAV_FRAME_GLOBAL (0), as QGC's GeoFenceManager does, with
  autocontinue 0 (it means nothing there; ArduCopter 4.7 reads fence and rally items back with 0).
* a rally point is ``NAV_RALLY_POINT`` (5100) in MAV_FRAME_GLOBAL_RELATIVE_ALT (3): its altitude is above
  home, as QGC's RallyPointController uploads it.

ArduCopter 4.7 SITL (tests/test_sitl_fence.py) stores a rally altitude in whole metres (AP_Rally's
RallyLocation ``int16_t alt``: 55.5 reads back 55) and the return point without its altitude (reads 0).
"""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as _m

from .errors import FormatError

MAV_MISSION_TYPE_MISSION = _m.MAV_MISSION_TYPE_MISSION
MAV_MISSION_TYPE_FENCE = _m.MAV_MISSION_TYPE_FENCE
MAV_MISSION_TYPE_RALLY = _m.MAV_MISSION_TYPE_RALLY
FENCE_RETURN_POINT = _m.MAV_CMD_NAV_FENCE_RETURN_POINT
FENCE_POLYGON_INCLUSION = _m.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
FENCE_POLYGON_EXCLUSION = _m.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
FENCE_CIRCLE_INCLUSION = _m.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
FENCE_CIRCLE_EXCLUSION = _m.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
RALLY_POINT = _m.MAV_CMD_NAV_RALLY_POINT
FENCE_COMMANDS = frozenset({FENCE_RETURN_POINT, FENCE_POLYGON_INCLUSION, FENCE_POLYGON_EXCLUSION,
                            FENCE_CIRCLE_INCLUSION, FENCE_CIRCLE_EXCLUSION})
RALLY_COMMANDS = frozenset({RALLY_POINT})


@dataclass(frozen=True)
class FencePolygon:
    """A fence polygon: ``vertices`` (lat_deg, lon_deg) in order, not closed (the last joins the first)."""

    vertices: tuple[tuple[float, float], ...]
    inclusion: bool = True


@dataclass(frozen=True)
class FenceCircle:
    center: tuple[float, float]   # lat_deg, lon_deg
    radius_m: float
    inclusion: bool = True


@dataclass(frozen=True)
class RallyPoint:
    lat_deg: float
    lon_deg: float
    alt_m: float                  # above home (MAV_FRAME_GLOBAL_RELATIVE_ALT)


@dataclass(frozen=True)
class Geofence:
    """Inclusion and exclusion zones. The vehicle must stay inside every inclusion zone and out of every
    exclusion zone (ArduPilot AC_Fence / AC_PolyFence_loader: a breach of any inclusion zone is a breach)."""

    polygons: tuple[FencePolygon, ...] = ()
    circles: tuple[FenceCircle, ...] = ()
    breach_return: tuple[float, float, float] | None = None   # lat_deg, lon_deg, alt_m (QGC breachReturn)

    @property
    def empty(self) -> bool:
        return not self.polygons and not self.circles and self.breach_return is None


NO_FENCE = Geofence()


# ----- MAVLink items <-> fence and rally points ------------------------------------------------------------
def fence_items(fence: Geofence):
    """The MAV_MISSION_TYPE_FENCE items of ``fence`` (numbered from 0)."""
    from .mission import MissionItem, deg_e7, renumber

    out = []
    t = MAV_MISSION_TYPE_FENCE
    for poly in fence.polygons:
        cmd = FENCE_POLYGON_INCLUSION if poly.inclusion else FENCE_POLYGON_EXCLUSION
        out += [MissionItem(0, 0, cmd, 0, 0, float(len(poly.vertices)), 0.0, 0.0, 0.0, deg_e7(lat), deg_e7(lon),
                            0.0, t) for lat, lon in poly.vertices]
    for c in fence.circles:
        cmd = FENCE_CIRCLE_INCLUSION if c.inclusion else FENCE_CIRCLE_EXCLUSION
        out.append(MissionItem(0, 0, cmd, 0, 0, float(c.radius_m), 0.0, 0.0, 0.0, deg_e7(c.center[0]),
                               deg_e7(c.center[1]), 0.0, t))
    if fence.breach_return is not None:
        lat, lon, alt = fence.breach_return
        out.append(MissionItem(0, 0, FENCE_RETURN_POINT, 0, 0, 0.0, 0.0, 0.0, 0.0, deg_e7(lat), deg_e7(lon),
                               float(alt), t))
    return tuple(_uncurrent(renumber(out)))


def rally_items(points):
    """The MAV_MISSION_TYPE_RALLY items of ``points`` (numbered from 0)."""
    from .mission import MissionItem, deg_e7, renumber

    return tuple(_uncurrent(renumber([MissionItem(0, _m.MAV_FRAME_GLOBAL_RELATIVE_ALT, RALLY_POINT, 0, 0, 0.0, 0.0,
                                                  0.0, 0.0, deg_e7(p.lat_deg), deg_e7(p.lon_deg), float(p.alt_m),
                                                  MAV_MISSION_TYPE_RALLY) for p in points])))


def _uncurrent(items):
    from dataclasses import replace

    return [replace(it, current=0) for it in items]


def fence_from_items(items, *, where: str = "fence") -> Geofence:
    """The :class:`Geofence` of MAV_MISSION_TYPE_FENCE items; a polygon's vertices are consecutive items of
    one command whose param1 is their count (AC_PolyFence_loader's rule). Anything else is refused."""
    polys, circles, ret = [], [], None
    items = list(items)
    k = 0
    while k < len(items):
        it = items[k]
        iw = f"{where}: item {k}"
        if it.command in (FENCE_POLYGON_INCLUSION, FENCE_POLYGON_EXCLUSION):
            n = it.param1
            if not (n == n and float(n).is_integer() and n >= 3):
                raise FormatError(f"{iw}: fence polygon vertex count {n:g} (param1) must be a whole number >= 3")
            run = items[k:k + int(n)]
            if len(run) < n or any(r.command != it.command or r.param1 != n for r in run):
                raise FormatError(f"{iw}: fence polygon of {int(n)} vertices is cut short (the next items are not "
                                  "all its vertices)")
            polys.append(FencePolygon(tuple((r.x / 1e7, r.y / 1e7) for r in run),
                                      it.command == FENCE_POLYGON_INCLUSION))
            k += int(n)
            continue
        if it.command in (FENCE_CIRCLE_INCLUSION, FENCE_CIRCLE_EXCLUSION):
            if not it.param1 > 0:
                raise FormatError(f"{iw}: fence circle radius {it.param1:g} m (param1) must be positive")
            circles.append(FenceCircle((it.x / 1e7, it.y / 1e7), float(it.param1),
                                       it.command == FENCE_CIRCLE_INCLUSION))
        elif it.command == FENCE_RETURN_POINT:
            ret = (it.x / 1e7, it.y / 1e7, float(it.z))
        else:
            raise FormatError(f"{iw}: command {it.command} is not a fence item (5000-5004)")
        k += 1
    return Geofence(tuple(polys), tuple(circles), ret)


def rally_from_items(items, *, where: str = "rally") -> tuple[RallyPoint, ...]:
    out = []
    for k, it in enumerate(items):
        if it.command != RALLY_POINT:
            raise FormatError(f"{where}: item {k}: command {it.command} is not a rally point (5100)")
        if it.frame not in (_m.MAV_FRAME_GLOBAL_RELATIVE_ALT, _m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
            raise FormatError(f"{where}: item {k}: rally point in frame {it.frame}: only relative altitudes "
                              "(frame 3) are read, as QGC and ArduPilot store them")
        out.append(RallyPoint(it.x / 1e7, it.y / 1e7, float(it.z)))
    return tuple(out)
