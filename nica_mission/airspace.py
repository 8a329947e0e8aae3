"""Airspace: no-fly zones (exclusion polygons, circles and 3-D volumes) and the operating area (inclusion
polygons), as hard constraints of the plan, with a lateral buffer.

From the spec (``[airspace]``, parsed in spec.py) or a zone file (:func:`read_zone_file`: GeoJSON Polygon /
MultiPolygon / Point with ``radius_m``, KML Polygon placemarks, a QGC ``.plan``'s geoFence). A zone with
``floor_amsl_m`` and/or ``ceiling_amsl_m`` is a *volume*: the vehicle may pass under its floor or over its
ceiling; without them it is a column from the ground up.

Three consumers, one geometry (the terrain's local transverse Mercator metres, as flight/geofence.py):

* the planner (:meth:`LocalAirspace.depth_m`): per curve sample, how deep (metres) it is inside a buffered
  exclusion zone or outside the buffered inclusion area, for the whole population in one numpy call;
* the conversion and ``validate`` (:func:`airspace_violations`): every flown leg (fly(), the same legs as the
  terrain clearance) against every zone by flight/geofence.py's exact segment tests, the leg widened by the
  buffer; for a volume, the flown altitude (flight/legs.evaluate on the part of the leg inside the buffered
  footprint: exact for straight and terrain-following legs) against the floor and the ceiling;
* the .plan (:meth:`Airspace.geofence`): the zones as QGC's geoFence polygons and circles, so QGC draws them
  and ``upload`` sends them as the vehicle's fence.

QGC's geoFence and MAVLink's fence items (NAV_FENCE_POLYGON_VERTEX_*, NAV_FENCE_CIRCLE_*) have no altitude:
ArduPilot (AC_PolyFence_loader) and PX4 (Geofence) treat every zone as a column from the ground to the sky.
A volume sent as a fence would make the vehicle "breach" when it legally passes over the zone's ceiling or
under its floor, and trigger the fence action (RTL or land) in flight. So a volume goes into the .plan's
geoFence only when it has neither floor nor ceiling; volumes stay the spec's and are proven by the conversion
and by ``validate --spec``. The buffer is a planning margin, not part of the zone: the fence sent is the zone
itself, so the vehicle's own fence check sees the legal boundary, which the plan keeps ``buffer_m`` away from.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass

import numpy as np

from .errors import FormatError
from .fence import FenceCircle, FencePolygon, Geofence


@dataclass(frozen=True)
class Zone:
    """One zone: a polygon (``vertices`` (lat, lon), not closed) or a circle (``center`` + ``radius_m``), with
    an optional floor and ceiling (metres AMSL). ``name`` is what every message calls it."""

    name: str
    vertices: tuple[tuple[float, float], ...] = ()
    center: tuple[float, float] | None = None
    radius_m: float = 0.0
    floor_amsl_m: float | None = None
    ceiling_amsl_m: float | None = None

    @property
    def is_circle(self) -> bool:
        return self.center is not None

    @property
    def is_volume(self) -> bool:
        return self.floor_amsl_m is not None or self.ceiling_amsl_m is not None

    def describe(self) -> str:
        shape = (f"circle of {self.radius_m:g} m at {self.center[0]:.5f}, {self.center[1]:.5f}" if self.is_circle
                 else f"polygon of {len(self.vertices)} vertices")
        band = ""
        if self.is_volume:
            lo = "the ground" if self.floor_amsl_m is None else f"{self.floor_amsl_m:g} m"
            hi = "the sky" if self.ceiling_amsl_m is None else f"{self.ceiling_amsl_m:g} m AMSL"
            band = f", from {lo} to {hi}"
        return f"{self.name} ({shape}{band})"


@dataclass(frozen=True)
class Airspace:
    """Exclusion zones the flight must keep ``buffer_m`` away from, and inclusion polygons (the operating
    area) it must stay ``buffer_m`` inside of (all of them: the rule of ArduPilot's AC_PolyFence_loader)."""

    exclusions: tuple[Zone, ...] = ()
    inclusions: tuple[Zone, ...] = ()
    buffer_m: float = 0.0

    @property
    def empty(self) -> bool:
        return not self.exclusions and not self.inclusions

    def geofence(self) -> Geofence:
        """The zones a vehicle's fence can hold (module docstring: no volumes, no buffer)."""
        polys = [FencePolygon(z.vertices, True) for z in self.inclusions]
        polys += [FencePolygon(z.vertices, False) for z in self.exclusions if not z.is_circle and not z.is_volume]
        circles = [FenceCircle(z.center, z.radius_m, False) for z in self.exclusions
                   if z.is_circle and not z.is_volume]
        return Geofence(tuple(polys), tuple(circles))

    @property
    def volumes(self) -> tuple[Zone, ...]:
        return tuple(z for z in self.exclusions if z.is_volume)


NO_AIRSPACE = Airspace()


# ----- zones in the local metric frame ---------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class LocalZone:
    zone: Zone
    inclusion: bool
    vx: np.ndarray          # polygon vertices, local metres (empty for a circle)
    vy: np.ndarray
    cx: float = 0.0
    cy: float = 0.0

    def signed_distance_m(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Distance from points to the zone's boundary, negative inside (any shape of x, y)."""
        x, y = np.asarray(x, float), np.asarray(y, float)
        if self.zone.is_circle:
            return np.hypot(x - self.cx, y - self.cy) - self.zone.radius_m
        # One pass per edge over all points (a polygon has few edges, a population many points): the squared
        # distance to the edge, and the even-odd crossing of a ray towards +x (flight/geofence.inside_polygon's
        # rule, which tests/test_airspace.py holds this to).
        d2 = np.full(x.shape, np.inf)
        inside = np.zeros(x.shape, dtype=bool)
        for x0, y0, x1, y1 in zip(self.vx, self.vy, np.roll(self.vx, -1), np.roll(self.vy, -1)):
            ex, ey = x1 - x0, y1 - y0
            rx, ry = x - x0, y - y0
            den = ex * ex + ey * ey
            t = np.clip((rx * ex + ry * ey) / den, 0.0, 1.0) if den > 0 else np.zeros(x.shape)
            np.minimum(d2, (rx - t * ex) ** 2 + (ry - t * ey) ** 2, out=d2)
            if y0 != y1:
                spans = (y0 > y) != (y1 > y)
                inside ^= spans & (x < x0 + (y - y0) * (ex / ey))
        d = np.sqrt(d2)
        return np.where(inside, -d, d)


@dataclass(frozen=True, eq=False)
class LocalAirspace:
    """An :class:`Airspace` in a terrain's local frame (what the planner and the proofs compute with)."""

    airspace: Airspace
    zones: tuple[LocalZone, ...]

    @classmethod
    def build(cls, airspace: Airspace, terrain) -> "LocalAirspace":
        zones = []
        for inclusion, group in ((False, airspace.exclusions), (True, airspace.inclusions)):
            for z in group:
                if z.is_circle:
                    cx, cy = terrain.local_from_latlon(z.center[0], z.center[1])
                    zones.append(LocalZone(z, inclusion, np.zeros(0), np.zeros(0), float(cx), float(cy)))
                else:
                    lat, lon = (np.array(c, float) for c in zip(*z.vertices))
                    vx, vy = terrain.local_from_latlon(lat, lon)
                    zones.append(LocalZone(z, inclusion, np.asarray(vx, float), np.asarray(vy, float)))
        return cls(airspace, tuple(zones))

    def depth_m(self, pts: np.ndarray, margin_m=0.0) -> tuple[np.ndarray, np.ndarray]:
        """Per point of ``pts`` (..., 3: local x, y, z AMSL): the deepest penetration (metres) into a zone
        grown by the buffer plus ``margin_m`` (broadcast against pts[..., 0]) -- inside an exclusion zone
        (for a volume the least of the lateral depth and the depths below its ceiling and above its floor),
        or outside an inclusion polygon shrunk by them -- 0 where clear; and the index of that zone."""
        x, y, z = pts[..., 0], pts[..., 1], pts[..., 2]
        grow = self.airspace.buffer_m + np.asarray(margin_m, float)
        best = np.zeros(np.shape(x))
        which = np.zeros(np.shape(x), dtype=np.int64)
        for k, lz in enumerate(self.zones):
            s = lz.signed_distance_m(x, y)
            depth = grow + s if lz.inclusion else grow - s
            if lz.zone.floor_amsl_m is not None:
                depth = np.minimum(depth, z - lz.zone.floor_amsl_m)
            if lz.zone.ceiling_amsl_m is not None:
                depth = np.minimum(depth, lz.zone.ceiling_amsl_m - z)
            deeper = depth > best
            best = np.where(deeper, depth, best)
            which = np.where(deeper, k, which)
        return best, which

    def blocked_xy(self, x: np.ndarray, y: np.ndarray, margin_m: float) -> np.ndarray:
        """Where a vehicle at any altitude may not be: inside a buffered exclusion footprint or outside a
        buffered inclusion polygon, each grown by ``margin_m`` (a volume counts as its whole column: a seed
        path around it is always safe, the optimiser may still find the way over or under it)."""
        grow = self.airspace.buffer_m + margin_m
        out = np.zeros(np.shape(x), dtype=bool)
        for lz in self.zones:
            s = lz.signed_distance_m(x, y)
            out |= (s > -grow) if lz.inclusion else (s < grow)
        return out


# ----- the exact proof on flown legs ----------------------------------------------------------------------
@dataclass(frozen=True)
class ZoneBreach:
    """Flown leg ``index`` enters zone ``zone`` (or leaves the inclusion area) at fraction ``t`` of it;
    ``margin_m`` the slack to the buffered boundary (negative) where it is one number."""

    index: int
    zone: Zone
    inclusion: bool
    t: float
    margin_m: float | None
    detail: str


def _line_interval(ax, ay, bx, by, lz: LocalZone, grow: float) -> tuple[float, float] | None:
    """The smallest interval [t0, t1] of the segment a-b holding every point within ``grow`` of the zone (or
    inside it); None when no point is. Exact: a circle or a capsule (the buffer around one edge: convex) meets
    a line in one interval, solved in closed form; the polygon's inside between consecutive edge crossings."""
    dx, dy = bx - ax, by - ay
    spans = []

    def disc(cx, cy, r):
        fx, fy = ax - cx, ay - cy
        a = dx * dx + dy * dy
        b = 2 * (fx * dx + fy * dy)
        c = fx * fx + fy * fy - r * r
        if a == 0:
            return (0.0, 1.0) if c <= 0 else None
        disc_ = b * b - 4 * a * c
        if disc_ < 0:
            return None
        q = math.sqrt(disc_)
        return ((-b - q) / (2 * a), (-b + q) / (2 * a))

    if lz.zone.is_circle:
        spans.append(disc(lz.cx, lz.cy, lz.zone.radius_m + grow))
    else:
        from .flight.geofence import inside_polygon, segment_crossings

        x0, y0 = lz.vx, lz.vy
        x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
        hit, t = segment_crossings(ax, ay, bx, by, x0, y0, x1, y1)
        ts = np.unique(np.concatenate([[0.0, 1.0], t[hit]]))
        mids = 0.5 * (ts[:-1] + ts[1:])
        ins = inside_polygon(ax + mids * dx, ay + mids * dy, x0, y0)
        spans += [(float(ts[i]), float(ts[i + 1])) for i in np.flatnonzero(ins)]
        if grow > 0:
            for ex0, ey0, ex1, ey1 in zip(x0, y0, x1, y1):
                spans += [disc(ex0, ey0, grow), disc(ex1, ey1, grow), _slab(ax, ay, dx, dy, ex0, ey0, ex1, ey1,
                                                                            grow)]
    spans = [(max(0.0, s[0]), min(1.0, s[1])) for s in spans if s is not None]
    spans = [s for s in spans if s[0] <= s[1]]
    if not spans:
        return None
    return (min(s[0] for s in spans), max(s[1] for s in spans))


def _slab(ax, ay, dx, dy, ex0, ey0, ex1, ey1, r):
    """Where the line a + t d lies in the rectangle around edge e0-e1, ``r`` either side (Liang-Barsky)."""
    ux, uy = ex1 - ex0, ey1 - ey0
    length = math.hypot(ux, uy)
    if length == 0:
        return None
    ux, uy = ux / length, uy / length
    lo, hi = -math.inf, math.inf
    # along the edge in [0, length], across it in [-r, r]
    for p0, dp, low, high in (((ax - ex0) * ux + (ay - ey0) * uy, dx * ux + dy * uy, 0.0, length),
                              (-(ax - ex0) * uy + (ay - ey0) * ux, -dx * uy + dy * ux, -r, r)):
        if dp == 0:
            if not low <= p0 <= high:
                return None
            continue
        ta, tb = (low - p0) / dp, (high - p0) / dp
        lo, hi = max(lo, min(ta, tb)), min(hi, max(ta, tb))
    return (lo, hi) if lo <= hi else None


def leg_breaches(terrain, legs, airspace: Airspace, local: LocalAirspace | None = None,
                 extra_radius_m=None, profile=None) -> list[ZoneBreach]:
    """Every breach of the flown ``legs`` (flight.legs.Legs) against ``airspace``: a 2-D zone by
    flight/geofence.fence_hits with each leg widened by the buffer (exact); a volume by the flown altitude
    over the part of the leg within the buffered footprint (flight.legs.evaluate, exact), which must stay
    under the floor or over the ceiling throughout: over the ground the legs hold (``legs.ground_grid_m``) and,
    where ArduCopter follows the terrain (``legs.follower``), down by its terrain offset's lag and up by its
    overshoot over that part (flight.legs.terrain_offset_bounds_m), as the clearance, ceiling and band are.
    ``extra_radius_m`` (per leg) widens legs further (a loiter circle: a zero-length leg of its radius), and
    such a leg breaches a volume wherever it meets its footprint, whatever its altitude (conservative: its
    altitude over the circle is not modelled here). ``profile``: the legs' flight.legs.offset_profile, if the
    caller has it; else it is computed here, once, at the first volume a leg enters (it is the whole mission's
    carried terrain offset, the same for every leg and volume)."""
    from .flight.geofence import BOUNDARY_TOLERANCE_M, fence_hits
    from .flight.legs import Legs, evaluate, offset_profile, terrain_offset_bounds_m

    if airspace.empty or not len(legs):
        return []
    local = local or LocalAirspace.build(airspace, terrain)
    x0, y0 = (np.asarray(a, float) for a in terrain.local_from_latlon(legs.lat0, legs.lon0))
    x1, y1 = (np.asarray(a, float) for a in terrain.local_from_latlon(legs.lat1, legs.lon1))
    seg = np.column_stack([x0, y0, x1, y1])
    buf = airspace.buffer_m
    extra = np.zeros(len(legs)) if extra_radius_m is None else np.asarray(extra_radius_m, float)
    radii = buf + extra
    out: list[ZoneBreach] = []
    for lz in local.zones:
        z = lz.zone
        polys = [] if z.is_circle else [(lz.vx, lz.vy, lz.inclusion)]
        circles = [(lz.cx, lz.cy, z.radius_m, lz.inclusion)] if z.is_circle else []
        hits = fence_hits(seg, radii, polys, circles)
        if not z.is_volume:
            out += [ZoneBreach(h.index, z, lz.inclusion, h.t, h.margin_m,
                               "leaves" if lz.inclusion else "enters") for h in hits]
            continue
        for k in sorted({h.index for h in hits}):
            if extra[k] > 0:
                h = next(h for h in hits if h.index == k)
                out.append(ZoneBreach(k, z, False, h.t, h.margin_m, "circles within the footprint of"))
                continue
            span = _line_interval(*seg[k], lz, buf + BOUNDARY_TOLERANCE_M)
            if span is None:
                continue
            t0, t1 = span
            sub = Legs(*(np.array([v]) for v in _sub_leg(legs, k, t0, t1)), ground_grid_m=legs.ground_grid_m)
            fig = evaluate(terrain, sub)
            profile = offset_profile(terrain, legs) if profile is None else profile
            below, above = terrain_offset_bounds_m(terrain, legs, [k], [t0], [t1], profile)
            lo, hi = float(fig.min_alt_m[0] - below[0]), float(fig.max_alt_m[0] + above[0])
            under = z.floor_amsl_m is not None and hi < z.floor_amsl_m
            over = z.ceiling_amsl_m is not None and lo > z.ceiling_amsl_m
            if under or over:
                continue
            gaps = [g for g in ((z.floor_amsl_m - hi) if z.floor_amsl_m is not None else None,
                                (lo - z.ceiling_amsl_m) if z.ceiling_amsl_m is not None else None) if g is not None]
            out.append(ZoneBreach(k, z, False, 0.5 * (t0 + t1), max(gaps),
                                  f"flies {lo:.0f}-{hi:.0f} m AMSL inside the footprint of"))
    return sorted(out, key=lambda b: b.index)


def airspace_violations(flown, airspace: Airspace, terrain) -> list:
    """``fence`` violations (flight.checks.Violation) of a flown mission (flight.model.fly) against the spec's
    airspace: every flown leg, jump leg, loiter circle, and the vertical takeoff and landing columns (which
    matter for volumes), by :func:`leg_breaches`."""
    from .flight.checks import Violation
    from .flight.model import legs_of

    legs = [(a, b, "leg") for path in flown.paths for a, b in zip(path[:-1], path[1:])]
    legs += [(a, b, "leg") for a, b, _, _ in flown.jumps if b is not None]
    legs += [(g, path[0], "climb") for g, path in zip(flown.takeoffs, flown.paths)]
    lasts = [path[-1] for path in flown.paths]
    legs += [(p, td, "descent") for td in flown.touchdowns for p in lasts if p.seq == td.seq]
    legs += [(path[0], path[0], "point") for path in flown.paths if len(path) == 1]
    legs += [(lo.point, lo.point, "loiter") for lo in flown.loiters]
    radii = [0.0] * (len(legs) - len(flown.loiters)) + [lo.radius_m for lo in flown.loiters]
    if not legs:
        return []
    out = []
    buf = airspace.buffer_m
    flown_legs = legs_of([(p, q) for p, q, _ in legs], flown.ground_grid_m, flown.follower)
    for b in leg_breaches(terrain, flown_legs, airspace, extra_radius_m=radii):
        p, q, kind = legs[b.index]
        t = b.t
        lat = p.lat_deg + (q.lat_deg - p.lat_deg) * t
        lon = p.lon_deg + (q.lon_deg - p.lon_deg) * t
        alt = p.alt_amsl_m + (q.alt_amsl_m - p.alt_amsl_m) * t
        what = {"leg": f"the leg {p.seq}->{q.seq}", "climb": f"the vertical takeoff climb to seq {q.seq}",
                "descent": f"the vertical landing descent at seq {q.seq}", "point": f"the position of seq {p.seq}",
                "loiter": f"the loiter circle at seq {p.seq}"}[kind]
        area = "the operating area " if b.inclusion else ""
        msg = f"{what} {b.detail} {area}{b.zone.describe()}" + (f" (buffer {buf:g} m)" if buf else "")
        seq = p.seq if t < 0.5 else q.seq
        out.append(Violation("fence", seq, float(lat), float(lon), float(alt) if math.isfinite(alt) else None,
                             b.margin_m, "m" if b.margin_m is not None else "", msg,
                             (p.seq, q.seq) if kind == "leg" else None))
    return out


def _sub_leg(legs, k: int, t0: float, t1: float):
    """The part [t0, t1] of leg k: positions and altitude targets interpolated (a leg runs straight in
    latitude/longitude and its z is linear in t: legs.py)."""
    def at(a, b, t):
        return a + (b - a) * t
    lat0, lat1, lon0, lon1 = legs.lat0[k], legs.lat1[k], legs.lon0[k], legs.lon1[k]
    z0, z1 = legs.z0[k], legs.z1[k]
    return (at(lat0, lat1, t0), at(lon0, lon1, t0), at(z0, z1, t0), at(lat0, lat1, t1), at(lon0, lon1, t1),
            at(z0, z1, t1), bool(legs.follow[k]))


# ----- zone files ---------------------------------------------------------------------------------------
def read_zone_file(path: str) -> tuple[tuple[Zone, ...], tuple[Zone, ...]]:
    """(exclusions, inclusions) of a zone file, by extension: ``.geojson``/``.json`` (Polygon and
    MultiPolygon features, outer rings; Point features with a ``radius_m`` property are circles; properties
    ``name``, ``inclusion`` (default false), ``floor_amsl_m``, ``ceiling_amsl_m``), ``.kml`` (Polygon
    placemarks, their ``<name>``; every one an exclusion) or ``.plan`` (its geoFence, with QGC's ``inclusion``
    flags)."""
    ext = os.path.splitext(path)[1].lower()
    from .formats.route import _read_bytes

    data = _read_bytes(path)
    if ext in (".geojson", ".json"):
        zones = _geojson_zones(data, path)
    elif ext == ".kml":
        zones = _kml_zones(data, path)
    elif ext == ".plan":
        zones = _plan_zones(data, path)
    else:
        raise FormatError(f"{path}: unknown zone file type {ext or '(none)'!r} (.geojson, .json, .kml or .plan)")
    if not zones:
        raise FormatError(f"{path}: no zone (polygon or circle) in the file")
    return (tuple(z for z, inc in zones if not inc), tuple(z for z, inc in zones if inc))


def _ring(coords, where: str) -> tuple[tuple[float, float], ...]:
    pts = [(lat, lon) for lat, lon, *_ in coords]
    if len(pts) > 1 and pts[0] == pts[-1]:
        pts = pts[:-1]
    if len(pts) < 3:
        raise FormatError(f"{where}: a polygon needs at least 3 distinct vertices, got {len(pts)}")
    for lat, lon in pts:
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            raise FormatError(f"{where}: vertex ({lat:g}, {lon:g}) is not a latitude, longitude")
    return tuple(pts)


def _geojson_zones(data: bytes, path: str):
    from .formats.route import _collect, _positions

    try:
        doc = json.loads(data)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise FormatError(f"{path}: not valid JSON ({exc})") from None
    feats = doc.get("features") if isinstance(doc, dict) and doc.get("type") == "FeatureCollection" else [doc]
    if not isinstance(feats, list):
        raise FormatError(f"{path}: FeatureCollection without a features list")
    out = []
    for n, feat in enumerate(feats, start=1):
        where = f"{path}: feature {n}"
        props = (feat.get("properties") or {}) if isinstance(feat, dict) and feat.get("type") == "Feature" else {}
        if not isinstance(props, dict):
            raise FormatError(f"{where}: properties must be an object")
        geoms = []
        _collect(feat, geoms, where)
        name = props.get("name", f"{os.path.basename(path)} feature {n}")
        if not isinstance(name, str):
            raise FormatError(f"{where}: property name must be a string")
        inclusion = props.get("inclusion", False)
        if not isinstance(inclusion, bool):
            raise FormatError(f"{where}: property inclusion must be true or false")
        # other properties (styles, ids) belong to other tools and are left alone
        band = {k: _prop_number(where, props, k) for k in ("floor_amsl_m", "ceiling_amsl_m")}
        for kind, coords, w in geoms:
            if kind == "Polygon":
                rings = [coords]
            elif kind == "MultiPolygon":
                rings = coords if isinstance(coords, list) else [None]
            elif kind == "Point":
                radius = _prop_number(where, props, "radius_m")
                if radius is None or radius <= 0:
                    raise FormatError(f"{w}: a Point zone needs a positive radius_m property (a circle)")
                (lat, lon, _), = _positions([coords], w)
                out.append((_zone(where, name, center=(lat, lon), radius_m=radius, inclusion=inclusion, **band),
                            inclusion))
                continue
            else:
                raise FormatError(f"{w}: a zone is a Polygon, MultiPolygon or Point with radius_m, not {kind}")
            for r, poly in enumerate(rings):
                if not isinstance(poly, list) or not poly:
                    raise FormatError(f"{w}: coordinates must be a list of linear rings")
                if len(poly) > 1:
                    raise FormatError(f"{w}: polygons with holes are not zones this planner reads; give the "
                                      "hole's area as its own zone")
                verts = _ring(_positions(poly[0], w), w)
                label = name if len(rings) == 1 else f"{name} part {r + 1}"
                out.append((_zone(where, label, vertices=verts, inclusion=inclusion, **band), inclusion))
    return out


def _prop_number(where, props, key):
    v = props.get(key)
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise FormatError(f"{where}: property {key} must be a finite number, got {v!r}")
    return float(v)


def _zone(where, name, *, inclusion=False, **kw) -> Zone:
    z = Zone(name, **kw)
    if inclusion and (z.is_volume or z.is_circle):
        raise FormatError(f"{where}: an inclusion zone is a polygon without floor or ceiling")
    if z.floor_amsl_m is not None and z.ceiling_amsl_m is not None and z.floor_amsl_m >= z.ceiling_amsl_m:
        raise FormatError(f"{where}: floor_amsl_m {z.floor_amsl_m:g} must be below ceiling_amsl_m "
                          f"{z.ceiling_amsl_m:g}")
    return z


def _kml_zones(data: bytes, path: str):
    import xml.etree.ElementTree as ET

    from .formats.route import _child, _kml_tuples, _local

    try:
        root = ET.fromstring(data)
    except ET.ParseError as exc:
        raise FormatError(f"{path}: not valid XML ({exc})") from None
    out = []
    for pm in (e for e in root.iter() if _local(e.tag) == "Placemark"):
        label = _child(pm, "name")
        for poly in (e for e in pm.iter() if _local(e.tag) == "Polygon"):
            n = len(out) + 1
            outer = _child(poly, "outerBoundaryIs")
            ring = _child(outer, "LinearRing") if outer is not None else None
            coords = _child(ring, "coordinates") if ring is not None else None
            where = f"{path}: Polygon {n}"
            verts = _ring(_kml_tuples(coords.text if coords is not None else "", where), where)
            name = (label.text or "").strip() if label is not None and (label.text or "").strip() else \
                f"{os.path.basename(path)} polygon {n}"
            out.append((Zone(name, vertices=verts), False))
    return out


def _plan_zones(data: bytes, path: str):
    from .formats.plan import read_fence

    try:
        doc = json.loads(data)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise FormatError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(doc, dict):
        raise FormatError(f"{path}: not a QGC plan (a JSON object)")
    fence = read_fence(doc, path)
    base = os.path.basename(path)
    out = []
    for n, p in enumerate(fence.polygons, start=1):
        out.append((Zone(f"{base} geoFence polygon {n}", vertices=tuple(p.vertices)), p.inclusion))
    for n, c in enumerate(fence.circles, start=1):
        if c.inclusion:
            raise FormatError(f"{path}: geoFence circle {n} is an inclusion circle; the operating area is "
                              "read as polygons only")
        out.append((Zone(f"{base} geoFence circle {n}", center=tuple(c.center), radius_m=c.radius_m), False))
    return out
