"""How one leg is flown, and its clearance over the conservative terrain: exact, vectorised over legs.

A leg runs straight in the DTM's pixel space (for the shipped geographic DTMs: the straight latitude/longitude
line) from its first end to its second. Its altitude is, as the autopilot flies it,

* **straight** (MAV_FRAME_GLOBAL / _RELATIVE_ALT): linear between the end altitudes AMSL;
* **terrain-following** (MAV_FRAME_GLOBAL_TERRAIN_ALT): the ground the vehicle holds under it plus the AGL
  target interpolated linearly between the ends (ArduPilot's AP_Mission / AC_WPNav with terrain altitudes).
  That ground is ArduPilot's own, when :attr:`Legs.ground_grid_m` says so: AP_Terrain's grid (TERRAIN_SPACING
  metres), filled with the heights the terrain server sends and interpolated bilinearly within each grid cell
  (:mod:`nica_mission.ap_terrain`), which lies metres below or above the DTM between its points; otherwise the
  DTM, bilinear between cell centres. Its *time* is ArduCopter's (:class:`TerrainFollower`): over the ground
  the vehicle holds, at the pace its terrain offset allows.

The *conservative terrain* at a point is the highest corner of the DTM quad (square between four cell centres)
holding it: it bounds both the bilinear and the nearest-cell reading of the DTM there. The quads are exactly the
patches of the bilinear interpolant, so a leg cut at every grid line it crosses is a chain of pieces inside one
quad each; on a piece the conservative terrain is one number and the flown altitude is linear (straight) or a
quadratic (terrain-following: a bilinear patch along a line), so the smallest clearance and the highest
altitude of every piece, and of the leg, are found exactly (ends and the parabola's vertex), not sampled.
The same pieces give the greatest height above the *lowest* corner of each quad, exactly: the upper edge of an
altitude band (``max_agl_m``) is proven over the lowest plausible terrain, as clearance is over the highest.

Over ArduPilot's grid a terrain-following leg is also cut where it crosses a line of that grid or a whole
degree of latitude or longitude (the grid's corner), so each piece lies in one DTM quad *and* one grid
cell. Along the straight latitude/longitude line ArduPilot flies, the cell's north fraction is linear; the
east fraction is not quite (``Location::get_distance_NE`` scales east by the cosine of the mean latitude,
which changes along the leg): it departs from its chord by at most ``dE * tan(lat) * dlat / 8`` (dE: the
piece's east extent, dlat its latitude change in radians): 0.14 mm for a piece across a whole 100 m cell at
36 N. The proof takes the chord's parabola and widens it by that departure times the cell's east slope
(:func:`_grid_piece_ground`; at most 8e-5 m on the shipped missions), so it stays a bound. Not modelled:
ArduPilot's float32 offsets and 1e-7 degree positions move where the vehicle reads its grid by a few
millimetres, as the DTM model ignores the same.

An ArduCopter (:attr:`Legs.follower`) does not hold the ground + AGL target exactly: AC_WPNav's terrain offset
lags a rising terrain, so its terrain-following legs are proven at that less the lag
(:func:`terrain_lag_m`, from :class:`TerrainFollower`'s law: one bound per stretch of the held ground; each
piece subtracts the largest over the stretches it overlaps, so its minimum stays exact under the bound).
Over falling terrain the same offset lags the other way, the vehicle above its target: the clearance takes no
credit for that, and the highest altitude (ceiling, altitude band's upper edge) is proven at the target plus
that overshoot (:func:`terrain_offset_bounds_m`, the same law over the mirrored terrain, at the descent rate),
each piece adding the largest over the stretches it overlaps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .. import ap_terrain as ap
from ..terrain import Terrain
from ..trajectory import segment_times_s

#: half a cell: the step at which flown slopes are differenced (a gradient is what the vehicle must climb over
#: a stretch it can react to, not the kink of the interpolant at a grid line)
SLOPE_STEP_CELLS = 0.5


#: The vehicle's own deviation from the leg it is flying, up or down, which every proof covers: a leg's flown
#: altitude is taken this much lower for its clearance and higher for the ceiling and the band (on a terrain-
#: following ArduCopter: the larger of this and its offset's bound, which carries the same allowance where the
#: offset lags: TerrainFollower.tracking_m). Measured on ArduCopter 4.7 SITL: at most 0.11 m under the shaped
#: target (damavand, terrain frame, dataflash PSCD against PSOT); follow's AMSL mission of tochal_ridge, its
#: legs exactly at S_d, was flown up to 0.09 m below S_d (933 track samples) before this allowance.
TRACKING_M = 0.25


@dataclass(frozen=True, eq=False)
class Legs:
    """Legs between consecutive points: ``z`` is AMSL for straight legs, AGL for terrain-following ones.

    ``follow[i]`` says how leg i (from point i to point i + 1) is flown; for a terrain-following leg ``z`` at
    both of its ends is the AGL target, for a straight one the altitude AMSL.
    """

    lat0: np.ndarray
    lon0: np.ndarray
    z0: np.ndarray
    lat1: np.ndarray
    lon1: np.ndarray
    z1: np.ndarray
    follow: np.ndarray
    #: the ground terrain-following legs hold: None, the DTM; a spacing in metres, ArduPilot's AP_Terrain grid
    #: of that TERRAIN_SPACING (:mod:`nica_mission.ap_terrain`)
    ground_grid_m: float | None = None
    #: ArduCopter's terrain following, when it flies the terrain-following legs: they are then proven at the
    #: ground + AGL target - the lag of its terrain offset (:func:`terrain_lag_m`); None: no lag (other autopilots)
    follower: "TerrainFollower | None" = None
    #: (n, 3): each leg's horizontal speed, climb and descent rate in force (m/s), which the follower's pace and
    #: lag depend on; None or NaN: unknown, the lag is then WPNAV_TER_MARGIN all along the leg
    speeds_mps: np.ndarray | None = None

    @classmethod
    def chain(cls, lat, lon, amsl, agl, follow, ground_grid_m: float | None = None,
              follower: "TerrainFollower | None" = None, speeds_mps=None) -> "Legs":
        """The legs of a polyline; ``follow`` (one bool per leg, or one for all) picks AGL or AMSL ends;
        ``speeds_mps``: (speed, climb, descent) for every leg, or one row per leg."""
        lat, lon = np.asarray(lat, float), np.asarray(lon, float)
        amsl, agl = np.asarray(amsl, float), np.asarray(agl, float)
        n = max(len(lat) - 1, 0)
        f = np.broadcast_to(np.asarray(follow, bool), (n,))
        z0 = np.where(f, agl[:-1], amsl[:-1])
        z1 = np.where(f, agl[1:], amsl[1:])
        speeds = None if speeds_mps is None else np.broadcast_to(np.asarray(speeds_mps, float), (n, 3)).copy()
        return cls(lat[:-1], lon[:-1], z0, lat[1:], lon[1:], z1, f.copy(), ground_grid_m, follower, speeds)

    def __len__(self) -> int:
        return int(self.lat0.size)

    def take(self, k) -> "Legs":
        return Legs(*(getattr(self, f)[k] for f in ("lat0", "lon0", "z0", "lat1", "lon1", "z1", "follow")),
                    self.ground_grid_m, self.follower, None if self.speeds_mps is None else self.speeds_mps[k])

    def at(self, leg, t):
        """(lat, lon) at fraction ``t`` of legs ``leg``: the straight latitude/longitude line, which ArduPilot
        flies (AC_WPNav tracks a line in its flat-earth frame, linear in latitude and longitude)."""
        return (self.lat0[leg] + (self.lat1 - self.lat0)[leg] * t, self.lon0[leg] + (self.lon1 - self.lon0)[leg] * t)


def followed_ground_m(terrain: Terrain, ground_grid_m: float | None, lat_deg, lon_deg) -> np.ndarray:
    """The ground a terrain-following vehicle holds at (lat, lon): the bilinear DTM, or ArduPilot's grid of
    spacing ``ground_grid_m`` (:func:`nica_mission.ap_terrain.grid_height_m`; :attr:`Legs.ground_grid_m`)."""
    if ground_grid_m:
        return ap.grid_height_m(terrain, lat_deg, lon_deg, ground_grid_m)
    return np.asarray(terrain.height_at_latlon(lat_deg, lon_deg), float)


@dataclass(frozen=True, eq=False)
class LegFigures:
    """Per leg: smallest height above the conservative terrain (``-inf``: off the DTM or over nodata), the leg
    fraction where it occurs, the highest flown altitude AMSL and where, the highest conservative terrain, and
    the greatest height above the *lowest* terrain (the lowest corner of each quad: what an altitude band's
    upper edge, ``max_agl_m``, is proven against; ``+inf`` off the DTM) and where, and the lowest flown
    altitude AMSL (``-inf`` off the DTM)."""

    clearance_m: np.ndarray
    t_clearance: np.ndarray
    max_alt_m: np.ndarray
    t_max_alt: np.ndarray
    top_m: np.ndarray
    max_agl_m: np.ndarray
    t_max_agl: np.ndarray
    #: the lowest flown altitude AMSL of each leg (the airspace proof over a no-fly volume's ceiling; follow)
    min_alt_m: np.ndarray
    #: the largest lag of ArduCopter's terrain offset subtracted on each leg (:func:`terrain_lag_m`; 0 elsewhere)
    lag_m: np.ndarray | None = None
    #: the largest overshoot of that offset (the vehicle above its target over falling terrain) added to each
    #: leg's highest altitude (:func:`terrain_offset_bounds_m`; 0 elsewhere)
    overshoot_m: np.ndarray | None = None
    #: the flown altitude AMSL (with the overshoot) where the height above the lowest terrain peaks
    max_agl_alt_m: np.ndarray | None = None

    @property
    def min_clearance_m(self) -> float:
        return float(self.clearance_m.min()) if self.clearance_m.size else math.inf


def _crossings(a0, a1, *, values: bool = False):
    """(leg, t) of every integer value strictly between a0 and a1 (grid lines crossed), vectorised; with
    ``values`` also the integer crossed."""
    lo, hi = np.minimum(a0, a1), np.maximum(a0, a1)
    n = np.maximum(0, np.ceil(hi) - 1 - np.floor(lo))
    n = np.where(np.isfinite(n), n, 0).astype(np.int64)
    leg = np.repeat(np.arange(a0.size), n)
    k = np.arange(leg.size) - np.repeat(np.cumsum(n) - n, n)
    value = np.floor(lo)[leg] + 1 + k
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (value - a0[leg]) / (a1 - a0)[leg]
    return (leg, t, value) if values else (leg, t)


def _grid_cuts(legs: Legs, k: np.ndarray, spacing_m: float):
    """(leg, t) where legs ``k`` cross a degree line or a line of ArduPilot's terrain grid, vectorised.

    North is linear along a leg (the latitude is); east is not quite (``Location::get_distance_NE`` scales it
    by the cosine of the mean latitude, which changes along the leg): its crossings are refined by secant
    steps to well below a micrometre."""
    lat0, lat1, lon0, lon1 = legs.lat0[k], legs.lat1[k], legs.lon0[k], legs.lon1[k]
    n = k.size
    la, ta = _crossings(lat0, lat1)   # degree lines: the grid's corner changes
    lo, to = _crossings(lon0, lon1)
    sub = np.concatenate([np.arange(n), np.arange(n), la, lo])
    t = np.concatenate([np.zeros(n), np.ones(n), ta, to])
    order = np.lexsort((t, sub))
    sub, t = sub[order], t[order]
    same = sub[1:] == sub[:-1]
    sl, sa, sb = sub[:-1][same], t[:-1][same], t[1:][same]
    mid_lat, mid_lon = legs.at(k[sl], 0.5 * (sa + sb))
    ref_lat, ref_lon = ap.degree_corner(mid_lat * 1e7), ap.degree_corner(mid_lon * 1e7)

    def north_east(i, tt):
        lat, lon = legs.at(k[sl[i]], tt)
        return ap.north_east_m(lat * 1e7, lon * 1e7, ref_lat[i], ref_lon[i])

    all_i = np.arange(sl.size)
    na, ea = north_east(all_i, sa)
    nb, eb = north_east(all_i, sb)
    i_n, tn = _crossings(na / spacing_m, nb / spacing_m)
    i_e, te, ve = _crossings(ea / spacing_m, eb / spacing_m, values=True)
    t_n = sa[i_n] + (sb - sa)[i_n] * tn
    t_e = sa[i_e] + (sb - sa)[i_e] * te
    with np.errstate(invalid="ignore", divide="ignore"):
        slope = ((eb - ea) / spacing_m / (sb - sa))[i_e]
        for _ in range(3):
            t_e = np.clip(t_e - (north_east(i_e, t_e)[1] / spacing_m - ve) / slope, sa[i_e], sb[i_e])
    return (np.concatenate([k[la], k[lo], k[sl[i_n]], k[sl[i_e]]]), np.concatenate([ta, to, t_n, t_e]))


def _pieces(terrain: Terrain, legs: Legs):
    """Cut every leg at the grid lines it crosses (the DTM's, and on terrain-following legs over ArduPilot's
    grid that grid's and the degree lines): (leg, t_start, t_end, u0, v0, du, dv) per piece."""
    u0, v0 = (np.asarray(a, float) for a in terrain.pixel_from_latlon(legs.lat0, legs.lon0))
    u1, v1 = (np.asarray(a, float) for a in terrain.pixel_from_latlon(legs.lat1, legs.lon1))
    n = len(legs)
    lu, tu = _crossings(u0, u1)
    lv, tv = _crossings(v0, v1)
    lg_, tg = (np.zeros(0, np.int64), np.zeros(0))
    if legs.ground_grid_m and legs.follow.any():
        lg_, tg = _grid_cuts(legs, np.flatnonzero(legs.follow), legs.ground_grid_m)
        ok = np.isfinite(tg)
        lg_, tg = lg_[ok], tg[ok]
    leg = np.concatenate([np.arange(n), np.arange(n), lu, lv, lg_])
    t = np.concatenate([np.zeros(n), np.ones(n), tu, tv, tg])
    order = np.lexsort((t, leg))
    leg, t = leg[order], t[order]
    same = leg[1:] == leg[:-1]
    ta, tb, pl = t[:-1][same], t[1:][same], leg[:-1][same]
    keep = (tb > ta) | (np.bincount(pl, minlength=n)[pl] == 1)   # zero-length legs keep their one piece
    return pl[keep], ta[keep], tb[keep], u0, v0, u1 - u0, v1 - v0


def _first_per_leg(values: np.ndarray, leg: np.ndarray, n: int):
    """Index of the smallest value of each leg (legs are contiguous and in order in ``leg``)."""
    order = np.lexsort((values, leg))
    start = np.searchsorted(leg[order], np.arange(n))
    return order[start]


def evaluate(terrain: Terrain, legs: Legs, profile: "OffsetProfile | None" = None, *,
             tracking_m: float = TRACKING_M) -> LegFigures:
    """Exact clearance over the conservative terrain and highest flown altitude of every leg (module doc);
    ``profile``: the legs' :func:`offset_profile`, when the caller has it (else it is computed here);
    ``tracking_m``: the vehicle's own deviation from its legs the figures cover (:data:`TRACKING_M`; 0 for a
    track that was flown, whose positions are measured)."""
    n = len(legs)
    if n == 0:
        e = np.zeros(0)
        return LegFigures(e, e, e, e, e, e, e, e, e, e, e)
    leg, ta, tb, u0, v0, du, dv = _pieces(terrain, legs)
    lag = np.zeros(leg.size)
    over = np.zeros(leg.size)
    tm = 0.5 * (ta + tb)
    top = terrain.quad_max_at_pixel(u0[leg] + du[leg] * tm, v0[leg] + dv[leg] * tm)
    bottom = terrain.quad_min_at_pixel(u0[leg] + du[leg] * tm, v0[leg] + dv[leg] * tm)
    z0, dz = legs.z0[leg], (legs.z1 - legs.z0)[leg]
    fa, fb = z0 + dz * ta, z0 + dz * tb
    follow = legs.follow[leg]
    s_low = np.where(fa <= fb, 0.0, 1.0)
    s_high = 1.0 - s_low
    low, high = np.minimum(fa, fb), np.maximum(fa, fb)
    if follow.any():
        k = np.flatnonzero(follow)
        lk = leg[k]
        if legs.ground_grid_m:
            h, slack = _grid_piece_ground(terrain, legs, lk, ta[k], tb[k], legs.ground_grid_m)
        else:
            h = [terrain.height_at_pixel(u0[lk] + du[lk] * s, v0[lk] + dv[lk] * s) for s in (ta[k], tm[k], tb[k])]
            slack = 0.0
        ga, gm, gb = h[0] + fa[k], h[1] + z0[k] + dz[k] * tm[k], h[2] + fb[k]
        # f(s) = ga + B s + A s^2 on s in [0, 1]: through the piece's ends and midpoint.
        A = 2.0 * (ga - 2.0 * gm + gb)
        B = gb - ga - A
        with np.errstate(invalid="ignore", divide="ignore"):
            sv = np.clip(np.where(A != 0, -B / (2.0 * A), 0.0), 0.0, 1.0)
        gv = ga + B * sv + A * sv * sv
        lo_k = np.fmin(np.fmin(ga, gb), np.where(A > 0, gv, np.inf))
        hi_k = np.fmax(np.fmax(ga, gb), np.where(A < 0, gv, -np.inf))
        s_lo = np.where(lo_k == ga, 0.0, np.where(lo_k == gb, 1.0, sv))
        s_hi = np.where(hi_k == ga, 0.0, np.where(hi_k == gb, 1.0, sv))
        bad = ~np.isfinite(ga + gm + gb)
        if legs.follower is not None:
            # ArduCopter holds the ground + AGL target less its terrain offset's lag (rising terrain) and more
            # its overshoot (falling), the largest of each over the stretches the piece overlaps: one number
            # per piece, so the piece's minimum and maximum stay exact under the bounds
            lag[k], over[k] = terrain_offset_bounds_m(terrain, legs, lk, ta[k], tb[k], profile)
        low[k] = np.where(bad, -np.inf, lo_k - slack - np.maximum(lag[k], tracking_m))
        high[k] = np.where(bad, np.nan, hi_k + slack + np.maximum(over[k], tracking_m))
        s_low[k], s_high[k] = s_lo, s_hi
    straight = ~follow
    low[straight] -= tracking_m
    high[straight] += tracking_m
    margin = np.where(np.isfinite(top) & np.isfinite(low), low - top, -np.inf)
    i = _first_per_leg(margin, leg, n)
    j = _first_per_leg(-np.nan_to_num(high, nan=np.inf), leg, n)
    t_clear = ta[i] + (tb[i] - ta[i]) * s_low[i]
    t_max = ta[j] + (tb[j] - ta[j]) * s_high[j]
    top_leg = np.full(n, -np.inf)
    np.maximum.at(top_leg, leg, top)
    # On a piece the lowest corner is one number and the flown altitude peaks at ``high``: the piece's greatest
    # height above the lowest plausible terrain is exactly their difference.
    above_low = np.where(np.isfinite(bottom) & np.isfinite(high), high - bottom, np.inf)
    m = _first_per_leg(-above_low, leg, n)
    t_agl = ta[m] + (tb[m] - ta[m]) * s_high[m]
    low_leg = np.full(n, np.inf)
    np.minimum.at(low_leg, leg, low)
    lag_leg, over_leg = np.zeros(n), np.zeros(n)
    np.maximum.at(lag_leg, leg, lag)
    np.maximum.at(over_leg, leg, over)
    return LegFigures(margin[i], t_clear, high[j], t_max, top_leg, above_low[m], t_agl, low_leg, lag_leg, over_leg,
                      high[m])


def _grid_piece_ground(terrain: Terrain, legs: Legs, lk, ta, tb, spacing_m: float):
    """The ground held over ArduPilot's grid on pieces inside one grid cell each (module doc): at the start,
    middle and end of each piece, the cell's bilinear patch along the chord of the piece's (fx, fy), and
    ``slack``, the most the held ground departs from that parabola on the piece.

    fx (north) is linear along a leg; fy (east) is quadratic along a piece (the cosine of the mean latitude
    changes with the latitude; the cubic term is a few nanometres per 100 m), so ``fy = chord + e(s)`` with
    ``|e| <= |c| / 4``, ``c = 2 (fy0 - 2 fy_mid + fy1)``; the patch is linear in fy, so the ground departs by
    ``e`` times its fy slope, at most ``max(|h01 - h00|, |h11 - h10|)``. On the shipped missions ``slack`` is
    below 1e-4 m."""
    tm = 0.5 * (ta + tb)
    ref_lat, ref_lon, ix, iy, _, _ = ap.locate(*legs.at(lk, tm), spacing_m)

    def fractions(t):
        lat, lon = legs.at(lk, t)
        north, east = ap.north_east_m(lat * 1e7, lon * 1e7, ref_lat, ref_lon)
        return north / spacing_m - ix, east / spacing_m - iy

    (xa, ya), (_, ym), (xb, yb) = fractions(ta), fractions(tm), fractions(tb)
    h = ap.cell_heights_m(terrain, ref_lat, ref_lon, ix, iy, spacing_m)
    ground = [ap.bilinear(h, xa, ya), ap.bilinear(h, 0.5 * (xa + xb), 0.5 * (ya + yb)), ap.bilinear(h, xb, yb)]
    slope_y = np.maximum(np.abs(h[2] - h[0]), np.abs(h[3] - h[1]))
    return ground, 0.5 * np.abs(ya - 2.0 * ym + yb) * slope_y


@dataclass(frozen=True, eq=False)
class Samples:
    """The flown path sampled along its legs (for figures, profiles and mean excesses, never for proofs)."""

    leg: np.ndarray
    t: np.ndarray
    dist_m: np.ndarray       # horizontal distance from the first leg's start, metres (local frame)
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    ground_m: np.ndarray     # bilinear DTM
    top_m: np.ndarray        # conservative terrain (quad maximum); NaN off the DTM
    alt_m: np.ndarray        # flown altitude AMSL
    leg_length_m: np.ndarray
    followed_m: np.ndarray   # the ground terrain following holds (followed_ground_m); NaN on straight legs
    lag_m: np.ndarray        # the terrain offset's lag under the target, subtracted from alt_m (terrain_lag_m)
    #: the bound of the vehicle above its target over falling terrain (terrain_offset_bounds_m): the highest it
    #: flies is ``alt_m + lag_m + overshoot_m`` (not added to alt_m, which is the clearance side)
    overshoot_m: np.ndarray


def horizontal_lengths_m(terrain: Terrain, legs: Legs) -> np.ndarray:
    """Horizontal length of each leg in the mission's local metric frame."""
    x0, y0 = terrain.local_from_latlon(legs.lat0, legs.lon0)
    x1, y1 = terrain.local_from_latlon(legs.lat1, legs.lon1)
    return np.hypot(np.asarray(x1) - x0, np.asarray(y1) - y0)


def sample(terrain: Terrain, legs: Legs, *, step_cells: float = 0.25, min_points: int = 2,
           lagged: bool = True) -> Samples:
    """Points every ``step_cells`` DTM cells (at least ``min_points`` per leg) along every leg, as flown: with
    ``lagged`` and a follower, at the altitude ArduCopter holds (the AGL target less :func:`terrain_lag_m`),
    with the bound of its overshoot above the target (:attr:`Samples.overshoot_m`)."""
    length = horizontal_lengths_m(terrain, legs)
    step = step_cells * terrain.cell_size_m
    k = np.maximum(min_points, np.ceil(length / step).astype(np.int64) + 1)
    leg = np.repeat(np.arange(len(legs)), k)
    first = np.concatenate(([0], np.cumsum(k)[:-1]))
    t = (np.arange(leg.size) - first[leg]) / (k[leg] - 1)
    lat = legs.lat0[leg] + (legs.lat1 - legs.lat0)[leg] * t
    lon = legs.lon0[leg] + (legs.lon1 - legs.lon0)[leg] * t
    u, v = terrain.pixel_from_latlon(lat, lon)
    ground = terrain.height_at_pixel(u, v)
    top = terrain.quad_max_at_pixel(u, v)
    z = legs.z0[leg] + (legs.z1 - legs.z0)[leg] * t
    followed = np.full(leg.size, np.nan)
    f = legs.follow[leg]
    if f.any():
        followed[f] = ground[f] if not legs.ground_grid_m else followed_ground_m(terrain, legs.ground_grid_m, lat[f], lon[f])
    lag, over = np.zeros(leg.size), np.zeros(leg.size)
    if lagged and legs.follower is not None and f.any():
        lag[f], over[f] = terrain_offset_bounds_m(terrain, legs, leg[f], t[f])
    alt = np.where(f, followed + z - lag, z)
    start = np.concatenate(([0.0], np.cumsum(length)[:-1]))
    return Samples(leg, t, start[leg] + length[leg] * t, lat, lon, ground, np.where(np.isfinite(top), top, np.nan),
                   alt, length, followed, lag, over)


def steepest_rise_fall_m(terrain: Terrain, legs: Legs, length_m: np.ndarray | None = None):
    """Per leg, the largest altitude gain and loss the vehicle must make, each at the steepest stretch of the
    flown profile (differenced every half cell on terrain-following legs), expressed over the whole leg."""
    length = horizontal_lengths_m(terrain, legs) if length_m is None else np.asarray(length_m, float)
    dz = legs.z1 - legs.z0
    rise, fall = np.maximum(dz, 0.0), np.maximum(-dz, 0.0)
    k = np.flatnonzero(legs.follow & (length > 0))
    if k.size:
        s = sample(terrain, legs.take(k), step_cells=SLOPE_STEP_CELLS, lagged=False)
        same = s.leg[1:] == s.leg[:-1]
        slope = np.diff(s.alt_m) / np.maximum(np.diff(s.dist_m), 1e-12)
        up = np.full(k.size, -np.inf)
        down = np.full(k.size, -np.inf)
        np.maximum.at(up, s.leg[:-1][same], slope[same])
        np.maximum.at(down, s.leg[:-1][same], -slope[same])
        rise[k] = np.maximum(up, 0.0) * length[k]
        fall[k] = np.maximum(down, 0.0) * length[k]
    return rise, fall




@dataclass(frozen=True)
class TerrainFollower:
    """ArduCopter's terrain following (AC_WPNav with terrain altitudes), the parameters its pace depends on.

    AC_WPNav::advance_wp_target_along_track flies the leg's S-curve in altitudes above the terrain and adds
    the terrain under the vehicle (AP_Terrain, :mod:`nica_mission.ap_terrain`) as a separate offset, shaped by
    AC_PosControl::update_pos_offset_z: a square-root controller (AP_Math/control.cpp shape_pos_vel_accel) with
    half of WPNAV_ACCEL_Z as its braking acceleration, capped at WPNAV_SPEED_UP / _DN. The shaped offset
    therefore lags the terrain by ``e = r**2 / WPNAV_ACCEL_Z`` while the terrain under the vehicle rises or
    falls at ``r`` m/s, and AC_PosControl::pos_offset_z_scaler slows the track in proportion once the
    vertical error passes half of WPNAV_TER_MARGIN: speed x ``clip(2 - 2 e / margin, 0.01, 1)``.

    Measured on ArduCopter 4.7 SITL (damavand, terrain frame, dataflash PSOT/PSCD): the lag was 1.07, 2.32,
    3.97, 6.50 m at terrain rates of 1, 1.5, 2, 2.5 m/s (r**2: 1, 2.25, 4, 6.25); the shaped terrain rate
    saturated at 2.54 m/s (median while climbing; 2.81 at the 99th percentile) although WPNAV_SPEED_UP was
    4 m/s, and the vehicle spent 464 of 633 s in the air with the track slowed (median 7.8 m/s of 12).
    So a terrain-following copter climbs with the terrain at full speed only up to ``sqrt(accel_z *
    margin / 2)`` (2.2 m/s by default) and never faster than ``sqrt(accel_z * margin)`` (3.2 m/s), whatever
    the climb rate it is given. The steady state of that law over the ground the vehicle holds gave every leg's
    time within 1-5 s of the flown one on damavand (10 legs) and north_tehran (28 legs; 4,175 s against
    4,228 s flown en route); the accelerations between stretches (WPNAV_ACCEL, WPNAV_ACCEL_Z, PSC_JERK_Z) are
    left out. No mission item changes this pace: smoother AGL targets would not help, since the offset follows
    the terrain under the vehicle, not the waypoints; WPNAV_TER_MARGIN and WPNAV_ACCEL_Z on the vehicle do.
    """

    accel_z_mps2: float = 1.0       # WPNAV_ACCEL_Z (100 cm/s/s)
    margin_m: float = 10.0          # WPNAV_TER_MARGIN
    grid_spacing_m: float = ap.DEFAULT_SPACING_M   # TERRAIN_SPACING: the grid the vehicle follows
    step_m: float = 10.0            # the followed profile is differenced at this step
    jerk_z_mps3: float = 5.0        # PSC_JERK_Z (AC_PosControl's default): the sqrt controller's linear part
    #: the vehicle's own vertical error under its shaped target, added wherever the offset lags: measured at
    #: most 0.11 m (PSCD against PSOT) on damavand's SITL flight, where the offset lagged by up to 8.0 m
    tracking_m: float = TRACKING_M
    accel_xy_mps2: float = 2.5      # WPNAV_ACCEL (250 cm/s/s): the track's speed changes at most at this
    jerk_xy_mps3: float = 5.0       # PSC_JERK_XY: the track's acceleration ramps at this

    def speeds_mps(self, track_mps, slope, climb_mps, descent_mps) -> np.ndarray:
        """The steady horizontal speed over ground of the given terrain slope (rise per metre flown) when the
        S-curve flies ``track_mps``: the largest ``v <= track_mps * scaler(e(v * slope))``, and the shaped
        offset's rate ``v * |slope|`` within the climb or descent rate."""
        v0, g2 = np.asarray(track_mps, float), np.asarray(slope, float) ** 2
        a, m = self.accel_z_mps2, self.margin_m
        with np.errstate(divide="ignore", invalid="ignore"):
            k = 2.0 * v0 * g2 / (a * m)   # v = v0 (2 - 2 v^2 g^2 / (a m))  <=>  k v^2 + v - 2 v0 = 0
            slowed = (np.sqrt(1.0 + 8.0 * k * v0) - 1.0) / (2.0 * k)
            v = np.where(v0 * v0 * g2 <= 0.5 * a * m, v0, np.maximum(slowed, 0.01 * v0))
            rate = np.where(np.asarray(slope) > 0, climb_mps, descent_mps)
            return np.minimum(v, np.where(g2 > 0, rate / np.sqrt(g2), np.inf))

    # The clearance side of the same law (:func:`terrain_lag_m`; the ceiling side is the same over the mirrored
    # terrain: :func:`terrain_offset_bounds_m`). AP_Math/control.cpp shape_pos_vel_accel drives the offset with
    # sqrt_controller(error, p, D): D = accel_z / 2 and p = jerk_z / (2 accel_z) while the terrain rises; linear
    # (rate = p e) up to linear_dist = D / p**2, then rate = sqrt(2 D (e - linear_dist/2)).

    def _sqrt_law(self):
        d = 0.5 * self.accel_z_mps2
        p = 0.5 * self.jerk_z_mps3 / self.accel_z_mps2
        return d, p, d / (p * p)

    def lag_m(self, rate_mps, speed_mps, track_mps) -> np.ndarray:
        """The steady lag (m) of the shaped offset under the terrain when the terrain under the vehicle rises
        at ``rate_mps`` while it flies ``speed_mps`` of an S-curve speed ``track_mps`` (0 where the terrain
        does not rise: a vehicle above its target is not credited; :func:`terrain_offset_bounds_m` bounds that
        side by this law at the mirrored rate).

        Two relations hold at the steady state, and the larger lag is taken: the rate the square-root
        controller gives the offset at that lag (inv_sqrt_controller: ``r / p`` in the linear region, else
        ``linear_dist / 2 + r**2 / (2 D)``, i.e. ``r**2 / accel_z + accel_z**3 / jerk_z**2``), and, where the
        track is slowed, the lag pos_offset_z_scaler slows it by (``speed = track * (2 - 2 e / margin)``, so
        ``e = margin (1 - speed / (2 track))``, which also holds where the offset's rate is capped at the climb
        rate). Capped at WPNAV_TER_MARGIN, where the scaler stops the track (its floor, 1 %)."""
        d, p, linear = self._sqrt_law()
        r = np.maximum(np.asarray(rate_mps, float), 0.0)
        v, v0 = np.asarray(speed_mps, float), np.asarray(track_mps, float)
        by_rate = np.where(r < d / p, r / p, 0.5 * linear + r * r / (2.0 * d))
        with np.errstate(divide="ignore", invalid="ignore"):
            by_scaler = np.where(v < v0, self.margin_m * (1.0 - v / (2.0 * v0)), 0.0)
        return np.where(r > 0, np.minimum(self.margin_m, np.maximum(by_rate, by_scaler)), 0.0)

    def relaxed_m(self, lag_m, rate_mps, time_s, climb_mps, omega=None) -> np.ndarray:
        """The lag ``time_s`` after it was ``lag_m``, the terrain rising at ``rate_mps`` meanwhile (negative:
        falling), from ``lag' = rate - min(c(lag), climb)``, ``c`` the square-root controller's rate; a bound,
        never less than that lag. With ``u = c(lag)`` above linear_dist, ``u' = D (rate - u) / u``: while the
        lag closes onto a rise (``y = u - rate``: ``y + rate ln y = y0 + rate ln y0 - D t``, so ``y = rate *
        omega(ln(y0 / rate) + (y0 - D t) / rate)``, omega Wright's function) the closed-form upper bound
        :func:`wright_omega_bound` stands for omega (``omega``: another, e.g. scipy.special.wrightomega for the
        exact solution), and where the terrain does not rise, ``u`` falls at least at ``D`` (exactly at ``D``
        on level ground). The exact solutions chain, and the exact lag grows with the lag it starts from (two
        solutions of one equation do not cross), so chaining bounds stays a bound and does not depend on how
        the profile is cut into stretches. In the linear region ``lag - rate / p`` decays as ``exp(-p t)``;
        above the lag whose rate is the climb rate, the lag closes at ``climb - rate``. A lag that would cross
        into the next region is held at its edge (more than it has). The jerk-limited shaping only closes it
        faster (it decelerates the offset later than the square-root law asks). A lag below the steady lag
        of the rate is the caller's to raise."""
        omega = wright_omega_bound if omega is None else omega
        d, p, linear = self._sqrt_law()
        e0 = np.maximum(np.asarray(lag_m, float), 0.0)
        r = np.asarray(rate_mps, float)
        # a faster rise leaves more lag: a rise too slow for omega's argument in floats (y0 / rate overflows)
        # is taken at this floor instead, more than it is
        r = np.where(r > 0, np.maximum(r, _RISE_FLOOR_MPS), r)
        t = np.maximum(np.asarray(time_s, float), 0.0)
        c = np.asarray(climb_mps, float)
        cap = 0.5 * linear + c * c / (2.0 * d)
        capped = np.maximum(cap, e0 - np.maximum(c - r, 0.0) * t)
        u0 = np.sqrt(2.0 * d * (np.clip(e0, linear, cap) - 0.5 * linear))
        y0 = u0 - r
        closing = (r > 0) & (y0 > 0)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            z = np.where(closing, np.log(np.where(closing, y0 / r, 1.0)) + (y0 - d * t) / np.where(r > 0, r, 1.0), 0.0)
            u = np.where(closing, r + r * np.real(omega(z)), np.where(r > 0, u0, u0 - d * t))
        root = np.maximum(0.5 * linear + np.maximum(u, 0.0) ** 2 / (2.0 * d), linear)
        lin = np.maximum(r / p + (e0 - r / p) * np.exp(-p * t), 0.0)
        return np.where(e0 > cap, capped, np.where(e0 > linear, np.minimum(root, e0), np.minimum(lin, e0)))


    def excess_m(self, deficit_mps, accel_mps2, jerk_mps3) -> np.ndarray:
        """The most a shaped velocity ``deficit_mps`` below the one it is driven to adds to a distance before
        it closes (control.cpp shape_vel_accel: the acceleration sqrt_controller(deficit, jerk / accel, jerk)
        within ``accel``, slewed at ``jerk``): ``deficit * 2 accel / jerk`` while the acceleration turns round
        (from -accel to +accel at the jerk, the velocity back where it started), ``deficit**2 / (2 accel)``
        while it closes at the limit, and ``min(deficit, accel**2 / jerk) * accel / jerk`` for the linear tail
        (below accel**2 / jerk it closes as exp(-jerk t / accel)). 0 without a deficit."""
        x = np.maximum(np.asarray(deficit_mps, float), 0.0)
        a, j = accel_mps2, jerk_mps3
        return x * 2.0 * a / j + x * x / (2.0 * a) + np.minimum(x, a * a / j) * a / j


#: the slowest rise :meth:`TerrainFollower.relaxed_m` solves for (a slower one is taken at this rate)
_RISE_FLOOR_MPS = 1e-9
#: how often :func:`wright_omega_bound` tightens its bound (each time a bound). Against
#: scipy.special.wrightomega over z in [-1e3, 1e8]: at most 1.4e-3 of omega (8e-3 absolute) above it after 2,
#: 7e-7 after 3; on the shipped specs' lag bounds 2 cost at most 0.012 m and no clearance, on their overshoot
#: bounds at most 0.014 m (benchmarks/terrain_lag.py)
WRIGHT_OMEGA_TIGHTENINGS = 2


def wright_omega_bound(z) -> np.ndarray:
    """An upper bound of Wright's omega function (``w + ln w = z``, real ``z``) in closed form, so that
    the proof does not need scipy.special (its import was a third of ``validate``'s start-up).

    For every ``b > -1``: ``omega(z) <= ln(e**z + e**b) - ln(1 + b)``, equal at ``b = omega(z)`` (Hoorfar &
    Hassani, "Inequalities on the Lambert W function and hyperpower function", JIPAM 9(2), 2008, Theorem 2.3,
    with ``omega(z) = W(e**z)``). Proof: ``e**z = w e**w``, so the bound says ``(1 + b) e**w <= w e**w + e**b``,
    i.e. ``e**(b - w) >= 1 + (b - w)``. Its excess is about ``(b - w)**2 / (2 (1 + w))``, so the bound taken
    at ``b = 0`` (``ln(1 + e**z)``) and then at each bound in turn (:data:`WRIGHT_OMEGA_TIGHTENINGS` times)
    closes onto omega from above; whatever the count, each is a bound (tests/test_terrain_lag.py checks it
    against scipy.special.wrightomega)."""
    z = np.asarray(z, float)
    b = np.logaddexp(0.0, z)
    with np.errstate(invalid="ignore"):
        for _ in range(WRIGHT_OMEGA_TIGHTENINGS):
            b = np.logaddexp(z, b) - np.log1p(b)
    return np.where(z == np.inf, np.inf, b)   # (inf - inf there)


#: ArduCopter's defaults (AC_WPNav.cpp, AP_Terrain.cpp)
ARDUCOPTER_TERRAIN = TerrainFollower()
#: a terrain offset lagging less than this has closed (the square-root law's linear tail decays as exp(-p t))
LAG_CLOSED_M = 1e-3


def flight_times_s(terrain: Terrain, legs: Legs, speeds_mps, climb_rate_mps, descent_rate_mps,
                   length_m: np.ndarray | None = None, follower: TerrainFollower | None = None) -> np.ndarray:
    """Time to fly each leg (trajectory.segment_times_s, the objective's law: horizontal motion at the speed,
    vertical change at the climb or descent rate, the slower governs). Speed and rates are one value or one
    per leg.

    Terrain-following legs are timed over the flown profile. With ``follower`` (ArduCopter,
    :class:`TerrainFollower`): over the ground the vehicle holds (AP_Terrain's grid, differenced every
    ``follower.step_m``), each stretch at the S-curve's speed for the leg's own change of height above the
    terrain (the objective's law on it) slowed by the terrain offset's lag; without it, the profile over the
    DTM every half cell at the objective's law."""
    length = horizontal_lengths_m(terrain, legs) if length_m is None else np.asarray(length_m, float)
    speeds, climb, descent = (np.broadcast_to(np.asarray(v, float), length.shape)
                              for v in (speeds_mps, climb_rate_mps, descent_rate_mps))
    ends = np.zeros((len(length), 2, 3))
    ends[:, 1, 0] = length
    ends[:, 0, 2], ends[:, 1, 2] = legs.z0, legs.z1
    out = segment_times_s(ends, speeds[:, None], climb[:, None], descent[:, None])[:, 0]
    k = np.flatnonzero(legs.follow & (length > 0))
    if not k.size:
        return out
    if follower is not None:
        out[k] = _followed_times_s(terrain, legs.take(k), length[k], out[k], climb[k], descent[k], follower)
        return out
    s = sample(terrain, legs.take(k), step_cells=SLOPE_STEP_CELLS, lagged=False)
    same = s.leg[1:] == s.leg[:-1]
    pts = np.column_stack([s.dist_m, np.zeros_like(s.dist_m), s.alt_m])
    per = s.leg[:-1]
    seg = segment_times_s(pts, speeds[k][per], climb[k][per], descent[k][per])
    total = np.zeros(k.size)
    np.add.at(total, s.leg[:-1][same], np.nan_to_num(seg[same]))
    out[k] = total
    return out


def _followed_times_s(terrain: Terrain, legs: Legs, length, straight_s, climb, descent,
                      follower: TerrainFollower) -> np.ndarray:
    """Terrain-following legs as ArduCopter flies them (:class:`TerrainFollower`); ``straight_s`` is each
    leg's S-curve time for its change of height above the terrain alone."""
    s, per, same, dx, _, v, _ = _followed_stretches(terrain, legs, length, straight_s, climb, descent, follower)
    total = np.zeros(len(legs))
    np.add.at(total, per[same], np.nan_to_num(dx[same] / v[same]))
    return total


def _followed_stretches(terrain: Terrain, legs: Legs, length, straight_s, climb, descent,
                        follower: TerrainFollower):
    """The stretches (every ``follower.step_m``) of terrain-following legs over the ground the vehicle holds:
    the samples, each stretch's leg, whether it is one (not the step between two legs), its length, the
    ground's slope, the steady speed held there and the S-curve's speed of its leg."""
    s = sample(terrain, legs, step_cells=follower.step_m / terrain.cell_size_m, lagged=False)
    ground = s.followed_m if legs.ground_grid_m == follower.grid_spacing_m else \
        ap.grid_height_m(terrain, s.lat_deg, s.lon_deg, follower.grid_spacing_m)
    ground = np.where(np.isfinite(ground), ground, s.ground_m)   # a grid point off the DTM: the DTM
    same = s.leg[1:] == s.leg[:-1]
    per = s.leg[:-1]
    dx = np.diff(s.dist_m)
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = np.where(dx > 0, np.diff(ground) / dx, 0.0)
        # (climb/descent-limited on the AGL change; a leg of no length is not flown along: an infinite track
        # there made its speed inf * 0 = NaN, which the lag chain carried on as no lag at all)
        track = np.where(straight_s > 0, length / straight_s, 0.0)
    v = follower.speeds_mps(track[per], slope, climb[per], descent[per])
    return s, per, same, dx, slope, v, track


def terrain_lag_m(terrain: Terrain, legs: Legs, leg, t_start, t_end=None,
                  profile: "OffsetProfile | None" = None) -> np.ndarray:
    """The most ArduCopter's terrain-following vehicle is below its target (the ground it holds + the AGL
    target) between fractions ``t_start`` and ``t_end`` (default: at ``t_start``) of legs ``leg``: the lag
    of AC_WPNav's terrain offset, a bound from :class:`TerrainFollower`'s law; 0 without ``legs.follower``
    and on legs that do not follow the terrain.

    AC_WPNav::advance_wp_target_along_track gives AC_PosControl::update_pos_offset_z the terrain offset under
    the vehicle; the offset it flies is shaped (shape_pos_vel_accel, no velocity feed-forward), so while the
    terrain rises it is below the terrain by the lag :meth:`TerrainFollower.lag_m` gives at the steady speed
    of the stretch (:meth:`TerrainFollower.speeds_mps`), and pos_offset_z_scaler measures the vehicle's own
    error against the unshaped target, slowing the track to 1 % at WPNAV_TER_MARGIN ("vehicle will stop if
    distance from target altitude is larger than this margin", AC_WPNav.h). When the rise ends the lag does
    not vanish: it closes at the square-root law's pace, so each stretch's
    lag is carried forward along the flown time over the following stretches and legs (while they follow the
    terrain, joined end to end), relaxing as :meth:`TerrainFollower.relaxed_m` bounds it over each stretch's
    own terrain rate; the bound of a stretch is the larger of its own steady lag and what is carried into it
    (the chain is solved by iterating it, vectorised over the stretches whose entered lag changed in the pass
    before: :func:`_carried_m`). Falling terrain (the vehicle above
    its target) is not credited here; :func:`terrain_offset_bounds_m` gives that side too. ``profile``: the
    legs' :func:`offset_profile`, when the caller has it (it is the whole mission's: computed once, it serves
    every query on the same legs).

    Transients (the offset's rate and the track's speed do not change at once): bounded per stretch from the
    state it is entered with, :func:`terrain_offset_bounds_m` says how; the bound of a steeper stretch is
    taken from the start of the stretch before it.
    The vehicle's own vertical error under its shaped target is not derived (the Z controller's PIDs and
    the airframe): :attr:`TerrainFollower.tracking_m` is added wherever the offset lags, from the SITL flight
    (benchmarks/terrain_lag.py: the vehicle's deficit against its unshaped target, PSCD and PSOT, exceeded the
    lag bound without it by at most 0.14 m over damavand's 7,161 records, where the bound reached 8.05 m and
    the flown deficit 8.03 m). Unknown speeds (NaN): WPNAV_TER_MARGIN all along the leg."""
    return terrain_offset_bounds_m(terrain, legs, leg, t_start, t_end, profile)[0]


def terrain_offset_bounds_m(terrain: Terrain, legs: Legs, leg, t_start, t_end=None,
                            profile: "OffsetProfile | None" = None):
    """(below, above): the most ArduCopter's terrain-following vehicle is below its target
    (:func:`terrain_lag_m`) and the most it is *above* it, between fractions ``t_start`` and ``t_end`` of legs
    ``leg``; zeros without ``legs.follower`` and on legs that do not follow the terrain.

    Above: over falling terrain the shaped offset lags the other way. AC_PosControl::update_pos_offset_z shapes
    it with symmetric accelerations (``-get_max_accel_z_cmss(), get_max_accel_z_cmss()``) within
    ``get_max_speed_down_cms()`` (the descent speed AC_WPNav sets: WPNAV_SPEED_DN, or a DO_CHANGE_SPEED's
    descent rate: :attr:`Legs.speeds_mps`' third column) and pos_offset_z_scaler slows the track on the
    absolute error (``fabsf``), so the vehicle's height above its target over a terrain ``h`` falling at the
    descent limit is exactly its lag under the target over ``-h`` rising at that limit as the climb limit: the
    one law (:func:`_lag_profile`) over the mirrored terrain, descent for climb, carried and relaxed the same
    way (an offset entering a fall from below its target starts from 0 above, more than it has: the exact
    solutions grow with the error they start from). Not modelled: with the motors at their lower throttle
    limit (``MIN(_limit_vector.z, 0)``) the offset stops descending, which an airframe that cannot descend at
    the descent rate would add to; :attr:`TerrainFollower.tracking_m` is added as on the lag side.

    Transients, both sides: the law is first order (the offset's rate the square-root controller's at once,
    the track at its steady speed at once), which is not a bound where the terrain rate changes sharply: at a
    crest the offset is still climbing when the fall begins (it turns at WPNAV_ACCEL_Z), and entering a steep
    fall at full speed the track brakes at WPNAV_ACCEL only once the error passes half of WPNAV_TER_MARGIN,
    so the error runs past the steady bound and past the margin for a few seconds. Each stretch therefore
    also takes, held while the transient lasts and then carried like any lag, the larger of
    :func:`_entry_transient_m` (the error's growth integrated against the braking track and the offset's rate
    closing at its acceleration, from the state it is entered with: :func:`_entry_states` carries bounds of
    the offset's rate and the track's speed along the stretches) and the steady lag plus what the offset's
    rate deficit adds while its acceleration turns round (:meth:`TerrainFollower.excess_m`'s jerk part).
    Derived from AC_PosControl::update_pos_offset_z / pos_offset_z_scaler, control.cpp shape_vel_accel and
    AC_WPNav's ``_offset_vel``; assumed, not derived: the track brakes once the error has grown past the
    scaler's start (by the least growth at its highest speed), and past a stretch the scaler slowed, it
    speeds up only to the steady speed. Measured (benchmarks/terrain_lag.py, seed 0): the referee's lag and
    overshoot within 0.13 m of the bounds on every shipped multirotor spec (its step tolerance is 0.37 m;
    before, 1.26 m and 4.32 m above them), and on the SITL flight of north_tehran the vehicle at most 0.06 m
    above the overshoot bound and 0.02 m within the lag bound (before: 1.74 m and 0.55 m past them); the
    bounds are looser for it (on the shipped specs the largest lag bound 8.3-12.0 m against the referee's
    7.1-9.0 m, the largest overshoot bound 11.6-17.3 m against its 7.8-12.1 m).
    A group of joined terrain legs is entered with the offset at rest and the track at its S-curve speed.
    ``profile``: the legs' :func:`offset_profile`, as for :func:`terrain_lag_m`.
    """
    leg = np.asarray(leg, np.int64)
    t_start = np.asarray(t_start, float)
    t_end = t_start if t_end is None else np.asarray(t_end, float)
    below, above = np.zeros(leg.shape), np.zeros(leg.shape)
    if legs.follower is None or not leg.size:
        return below, above
    k, first, count, bounds = _lag_profile(terrain, legs) if profile is None else profile
    if not k.size:
        return below, above
    pos = np.minimum(np.searchsorted(k, leg), k.size - 1)
    ok = k[pos] == leg
    if not ok.any():
        return below, above
    pos, ta, tb = pos[ok], t_start[ok], t_end[ok]
    n = count[pos]
    # the stretches [i, i + 1] / (n - 1) overlapping [ta, tb] (a point on a boundary takes both neighbours)
    i0 = np.clip(np.ceil(ta * (n - 1)) - 1, 0, n - 2).astype(np.int64)
    i1 = np.maximum(np.clip(np.floor(tb * (n - 1)), 0, n - 2).astype(np.int64), i0)
    span = i1 - i0
    for out, bound in zip((below, above), bounds):
        got = np.zeros(pos.size)
        for d in range(int(span.max()) + 1):   # pieces overlap a few stretches each: a loop over that count
            got = np.maximum(got, np.where(d <= span, bound[first[pos] + np.minimum(i0 + d, i1)], 0.0))
        out[ok] = got
    return below, above


class OffsetProfile(NamedTuple):
    """The bounds of ArduCopter's terrain offset over every stretch of the terrain-following legs
    (:func:`offset_profile`)."""

    legs: np.ndarray        # the legs that follow the terrain (indices, ascending)
    first: np.ndarray       # the first stretch of each of them
    count: np.ndarray       # their counts of samples (stretches + 1)
    #: (below, above): the lag bound (:func:`terrain_lag_m`) and the overshoot bound (:func:`terrain_offset_bounds_m`)
    #: of the stretch starting at each sample (0 at a leg's last sample)
    bounds: tuple[np.ndarray, np.ndarray]


def offset_profile(terrain: Terrain, legs: Legs) -> OffsetProfile:
    """The terrain offset's bounds over every stretch of ``legs`` (empty without a follower or a leg that
    follows the terrain): what :func:`terrain_offset_bounds_m` reads its answers from. The whole mission's
    carried state goes into it, so a caller with several queries on the same legs computes it once and passes
    it to each (validate's violations, the airspace proof's volumes)."""
    if legs.follower is None or not legs.follow.any():
        none = np.zeros(0, np.int64)
        return OffsetProfile(none, none, none, (np.zeros(0), np.zeros(0)))
    return _lag_profile(terrain, legs)


def _lag_profile(terrain: Terrain, legs: Legs) -> OffsetProfile:
    """The bounds of every stretch of the terrain-following legs (:class:`OffsetProfile`): the lag bound
    (:func:`terrain_lag_m`) and the overshoot bound (:func:`terrain_offset_bounds_m`: the same law over the
    mirrored terrain, the descent rate for the climb rate) of the stretch starting at each sample."""
    f = legs.follower
    k = np.flatnonzero(legs.follow)
    sub = legs.take(k)
    length = horizontal_lengths_m(terrain, sub)
    speeds = np.full((k.size, 3), np.nan) if sub.speeds_mps is None else np.asarray(sub.speeds_mps, float)
    speed, climb, descent = speeds.T
    known = np.all(np.isfinite(speeds) & (speeds > 0), axis=1)
    safe = [np.where(known, x, 1.0) for x in (speed, climb, descent)]
    ends = np.zeros((k.size, 2, 3))
    ends[:, 1, 0] = length
    ends[:, 0, 2], ends[:, 1, 2] = sub.z0, sub.z1
    straight = segment_times_s(ends, safe[0][:, None], safe[1][:, None], safe[2][:, None])[:, 0]
    # (the steady speed is the same both ways: the scaler takes the absolute error, the rate limit its side's)
    s, per, same, dx, slope, v, track = _followed_stretches(terrain, sub, length, straight, safe[1], safe[2], f)
    count = np.bincount(s.leg, minlength=k.size)
    first = np.cumsum(count) - count
    with np.errstate(divide="ignore", invalid="ignore"):
        dt = np.where(same & known[per] & (v > 0), dx / v, 0.0)   # unknown speed: no time, the lag is carried
    # A lag carries into the next leg when it follows the terrain from where this one ends (the same path).
    start_leg = np.r_[True, ~same]                              # per sample: a leg's first
    joined = np.r_[False, (np.diff(k) == 1) & (sub.lat0[1:] == sub.lat1[:-1]) & (sub.lon0[1:] == sub.lon1[:-1])]
    group = np.cumsum(start_leg[:-1] & ~joined[per])
    first_of_group = np.r_[True, group[1:] != group[:-1]]
    climb_s, descent_s = (np.where(known, x, 0.1)[per] for x in (climb, descent))
    track_s = track[per]
    u_lo, u_hi, v_hi = _entry_states(f, slope, v, track_s, np.where(same, dx, 0.0), climb_s, descent_s,
                                      first_of_group)
    start_s = _group_clock_s(dt, first_of_group)
    bounds = []
    for sign, limit_s in ((1.0, climb_s), (-1.0, descent_s)):   # below the target: the terrain; above: mirrored
        rate = sign * v * slope
        law = f.lag_m(rate, v, track_s)
        steady = np.where(same, law, 0.0)
        steady = np.where(same & ~known[per], f.margin_m, steady)
        # the transient on entering the stretch (:func:`_entry_transient_m`), held while it lasts
        side_lo = u_lo if sign > 0 else -u_hi
        peak, lasts = _entry_transient_m(f, rate, np.abs(slope), v_hi, track_s, side_lo, limit_s)
        # (only where it is above the stretch's steady lag: a transient that peaks lower adds nothing)
        # and where the offset's rate is short of the stretch's steady rate (a crest, a valley, a steeper
        # stretch): the square-root law's steady lag plus what the rate's deficit adds while the offset's
        # acceleration turns round (control.cpp shape_vel_accel: ``excess`` less the part at WPNAV_ACCEL_Z,
        # which the lag the offset had on the other side pays for, as the sqrt law's stopping distance)
        a_z, j_z = f.accel_z_mps2, f.jerk_z_mps3
        deficit = np.where(rate > 0, np.maximum(np.minimum(rate, limit_s) - side_lo, 0.0), 0.0)
        turn = deficit * 2.0 * a_z / j_z + np.minimum(deficit, a_z * a_z / j_z) * a_z / j_z
        reversal = np.where(deficit > 0, law + turn, 0.0)
        lasts = np.where(reversal > peak, 2.0 * a_z / j_z + deficit / a_z, lasts)
        peak = np.maximum(peak, reversal)
        peak = np.where(same & known[per] & (peak > steady), peak, 0.0)
        # (from the stretch before too: the held ground's slope is a difference over a stretch, so the
        # steeper terrain may begin anywhere inside the one before)
        ahead = np.r_[~first_of_group[1:], False]
        lasts = np.where(ahead & (np.r_[peak[1:], 0.0] > peak), np.r_[lasts[1:], 0.0] + dt, lasts)
        peak = np.where(ahead, np.maximum(peak, np.r_[peak[1:], 0.0]), peak)
        steady = np.maximum(steady, _held(peak, lasts, start_s, first_of_group))
        # The lag at each stretch's end: its steady lag, or what the lag it entered with has relaxed to (the
        # largest), carried along the group (:func:`_carried_m`)
        end = _carried_m(f, steady, rate, dt, limit_s, first_of_group)
        entered = np.where(first_of_group, 0.0, np.r_[0.0, end[:-1]])
        lag = np.maximum(steady, entered)
        # (the sqrt law's linear tail never quite closes: below a millimetre the lag has)
        bounds.append(np.r_[np.where(same & (lag > LAG_CLOSED_M), lag + f.tracking_m, 0.0),
                            0.0])
    return OffsetProfile(k, first, count, tuple(bounds))


def _changed(new: np.ndarray, old: np.ndarray) -> np.ndarray:
    """Where ``new`` differs from ``old`` in any bit (NaN equal to the same NaN, 0.0 not to -0.0)."""
    return new.view(np.int64) != old.view(np.int64)


def _carried_m(f: TerrainFollower, steady, rate, dt, limit_s, first_of_group) -> np.ndarray:
    """The lag at each stretch's end: the larger of its ``steady`` lag and what the lag it was entered with (0
    at a group's first stretch, else the end of the stretch before) relaxes to over it
    (:meth:`TerrainFollower.relaxed_m`), carried along each group.

    Solved by iterating the chain, vectorised over the stretches (Jacobi: each pass takes every stretch's
    entered lag from the previous pass, from the steady lags), until no end grows by more than 1e-6 m: at
    most one pass per stretch of the longest carry. A pass recomputes only the stretches whose entered lag
    changed (in any bit) in the pass before: the others would give what they gave (each stretch's end is an
    elementwise function of its own entered lag, and numpy's ufuncs give an element the same bits whatever
    array it is in), so the result is the full iteration's, bit for bit (tests/test_offset_profile.py against
    the full iteration; every bound of the shipped specs' and make_mission(800)'s plans unchanged), and a pass
    costs what changed, not the whole mission: validating the default mission, the 114 passes of both sides
    over its 4,300 stretches compute 36,500 stretch-passes, against 490,000 for the full iteration. (A
    Gauss-Seidel sweep would give the chain's fixed point instead, slightly above where this iteration stops
    (its last pass grew no end by more than 1e-6 m): not the same result.)"""
    n = steady.size
    end = steady.copy()
    idx = np.arange(n)                       # the stretches computed in this pass: all, in the first
    nan = int(np.isnan(end).sum())           # (a NaN end fails the full iteration's test on every pass)
    for _ in range(n):
        old = end[idx]
        entered = np.where(first_of_group[idx], 0.0, end[idx - 1])
        new = np.maximum(steady[idx], f.relaxed_m(entered, rate[idx], dt[idx], limit_s[idx]))
        if np.all(new <= old + 1e-6) and nan == int(np.isnan(old).sum()):
            break
        nan += int(np.isnan(new).sum()) - int(np.isnan(old).sum())
        end[idx] = new
        idx = idx[_changed(new, old)] + 1
        idx = idx[idx < n]
        idx = idx[~first_of_group[idx]]
        if not idx.size:                     # a fixed point: every further pass gives the same
            break
    return end


def _group_clock_s(dt, first_of_group) -> np.ndarray:
    """The flown time from each group's start (where the terrain offset's state starts afresh) to the start of
    each stretch."""
    t = np.cumsum(np.r_[0.0, dt[:-1]])
    return t - np.maximum.accumulate(np.where(first_of_group, t, 0.0))


def _entry_states(f: TerrainFollower, slope, v, track, dx, climb, descent, first_of_group):
    """Bounds of the state each stretch is entered with: the shaped terrain offset's vertical rate (lowest,
    highest; m/s, up positive) and the track's speed (highest).

    The track (AC_WPNav's ``_offset_vel``, shaped towards the S-curve's speed times pos_offset_z_scaler within
    WPNAV_ACCEL) is never above the leg's S-curve speed and gains at most ``2 WPNAV_ACCEL dx`` of squared
    speed over ``dx``, past a stretch where the scaler slowed it only up to the steady speed (measured, not
    derived: the error there is past the scaler's start, so the track is asked for no more); entering a stretch above its steady speed it brakes at WPNAV_ACCEL once its
    acceleration has turned (``accel / jerk``, flown at the entry speed), down to that speed (the scaler asks
    for it beyond the steady error; below it, the steady law holds). Over the least time the stretch takes at
    that highest speed, the offset's rate (AC_PosControl::update_pos_offset_z: shaped towards the square-root
    controller's within the climb and descent rates at WPNAV_ACCEL_Z, slewed at PSC_JERK_Z) closes onto the
    stretch's steady rate (the terrain's, within those rates) at WPNAV_ACCEL_Z once its acceleration has
    turned round (``2 accel / jerk``). A group of joined terrain legs starts with the offset at rest and the
    track at most at its S-curve speed. Into a leg whose S-curve is faster than the one before (the one
    before slowed by its vertical rate), the track's speed is scaled up by their ratio: pos_offset_z_scaler's
    shaped speed (``_offset_vel``) scales each leg's own S-curve, which the independent referee
    (tests/independent.py ``TerrainOffset``) flies at once from one leg to the next; before, carried over and
    accelerated at WPNAV_ACCEL, the lag bound was 1.48 m and 3.17 m below it on follow's old legs of ~9 m each
    slowed by its AGL change (tests/test_follow_flyable.py)."""
    e = _EntryStart.of(f, slope, v, track, climb, descent, first_of_group)
    a_z, tz, a_xy, txy = e.a_z, e.tz, e.a_xy, e.txy
    rate, steady_u, track, slowed_before = e.rate, e.steady_u, e.track, e.slowed_before
    e_b, c_b, faster_leg = e.e_b, e.c_b, e.faster_leg
    lo, hi, vh = e.start()

    # Solved by iterating (as :func:`_carried_m`, which says why a pass recomputes only the stretches whose
    # entered state changed and still gives the full iteration's result bit for bit). The error's growth is a
    # running sum along all the stretches (one cumulative sum, as the full iteration takes it), so from the
    # first stretch whose growth changed it is summed again to the end, and a stretch is recomputed where
    # whether the track brakes changed, too.
    n = rate.size
    state = np.stack([lo, hi, vh])                          # (lowest rate, highest rate, highest speed)
    at_rest = np.stack([np.zeros(n), np.zeros(n), track])   # a group's first stretch is entered so
    into = at_rest.copy()                                   # the state each stretch is entered with
    du, faster, braked = np.zeros(n), np.zeros(n), np.zeros(n)
    sides = [(slope, climb, 1, np.zeros(n), np.zeros(n), np.zeros(n)),
             (-slope, descent, 0, np.zeros(n), np.zeros(n), np.zeros(n))]   # (grade, limit, carried, growth,
    grown = np.zeros(n, bool)                                               #  its sum, its resets' sums)
    nan = int(np.isnan(state).sum())        # (a NaN state fails the full iteration's test on every pass)
    idx = np.arange(n)     # the stretches whose entered state is computed in this pass: all, in the first
    for _ in range(n):
        first = first_of_group[idx]
        got = state[:, idx - 1]
        got[2] = np.minimum(track[idx], got[2] * faster_leg[idx])
        into[:, idx] = np.where(first, at_rest[:, idx], got)
        w, x = into[2, idx], dx[idx]
        with np.errstate(divide="ignore", invalid="ignore"):
            d = a_z * np.maximum(np.where(w > 0, x / w, np.inf) - tz, 0.0)
        du[idx] = np.where(np.isfinite(d), d, np.where(x > 0, np.inf, 0.0))
        faster[idx] = np.sqrt(np.minimum(track[idx] * track[idx], w * w + 2.0 * a_xy * x))
        braked[idx] = np.sqrt(np.maximum(w * w - 2.0 * a_xy * np.maximum(x - w * txy, 0.0), 0.0))
        # the track brakes only once the error has passed the scaler's start: at the least it grows by
        # (grade - the offset's fastest rate / speed) per metre, the speed at its highest and the offset's rate
        # at most its limit, the square-root controller's at e_b, or what it carries
        j0 = int(idx[0])
        was = grown[j0 + 1:].copy()
        grown[j0 + 1:] = False
        for g, lim, row, grow, cs, base in sides:
            carried = into[row, idx] if row else -into[row, idx]
            with np.errstate(divide="ignore", invalid="ignore"):
                u_max = np.minimum(lim[idx], np.maximum(c_b[idx], carried))
                grow[idx] = np.where(w > 0, np.maximum(g[idx] - u_max / w, 0.0), 0.0) * x
            # (np.cumsum and np.maximum.accumulate run from left to right: restarted at j0 from the sum and
            # the maximum before it, they give the whole array's values bit for bit)
            part = grow[j0:].copy()
            if j0:
                part[0] = cs[j0 - 1] + part[0]
            cs[j0:] = np.cumsum(part)
            part = np.where(first_of_group[j0:] | (grow[j0:] <= 0), cs[j0:] - grow[j0:], -np.inf)
            if j0:
                part[0] = np.maximum(base[j0 - 1], part[0])
            base[j0:] = np.maximum.accumulate(part)
            run = cs[j0:] - base[j0:]
            grown[j0 + 1:] |= ~first_of_group[j0 + 1:] & (run[:-1] >= e_b[j0 + 1:])
        flipped = np.flatnonzero(grown[j0 + 1:] != was) + j0 + 1
        r = idx if not flipped.size else np.union1d(idx, flipped)   # (the stretches to recompute)
        lo0, hi0, vh0 = into[:, r]
        fresh = np.stack([np.minimum(steady_u[r], lo0 + du[r]), np.maximum(steady_u[r], hi0 - du[r]),
                          np.maximum(v[r], np.where(vh0 < v[r], np.where(slowed_before[r], v[r], faster[r]),
                                                    np.where(grown[r], braked[r], vh0)))])
        old = state[:, r]
        with np.errstate(invalid="ignore"):   # np.allclose(fresh, old, atol=1e-6, rtol=0), on every row
            close = (np.abs(fresh - old) <= 1e-6) & np.isfinite(old) | (fresh == old)
        gone = int(np.isnan(old).sum())
        if close.all() and nan == gone:
            break
        nan += int(np.isnan(fresh).sum()) - gone
        state[:, r] = fresh
        idx = r[_changed(fresh, old).any(axis=0)] + 1
        idx = idx[idx < n]
        idx = idx[~first_of_group[idx]]
        if not idx.size:                     # a fixed point: every further pass gives the same
            break
    return e.entered(*state)


class _EntryStart(NamedTuple):
    """What :func:`_entry_states` starts from, and how a stretch is entered from the one before (shared with
    the full iteration the tests keep as its reference)."""

    a_z: float
    tz: float
    a_xy: float
    txy: float
    rate: np.ndarray
    steady_u: np.ndarray
    track: np.ndarray
    slowed_before: np.ndarray
    e_b: np.ndarray
    c_b: np.ndarray
    faster_leg: np.ndarray
    v: np.ndarray
    first_of_group: np.ndarray

    @classmethod
    def of(cls, f: TerrainFollower, slope, v, track, climb, descent, first_of_group) -> "_EntryStart":
        rate = v * slope
        # a leg of no length (a repeated waypoint) is not a stop: the track's bound passes on to the next
        # leg's, as validate's path (which drops repeats) flies it
        n = track.size
        nxt = np.minimum.accumulate(np.where(track > 0, np.arange(n), n)[::-1])[::-1]
        track = np.where(track > 0, track, np.r_[track, 0.0][nxt])
        # past a stretch the scaler slowed, the error is beyond the scaler's start: the track speeds up as far
        # as the steady speed; past one it did not (or from rest), as far as WPNAV_ACCEL takes it
        slowed_before = ~first_of_group & np.r_[False, (v < track)[:-1]]
        e_b, c_b = _braking_error_m(f, track)
        return cls(f.accel_z_mps2, 2.0 * f.accel_z_mps2 / f.jerk_z_mps3, f.accel_xy_mps2,
                   f.accel_xy_mps2 / f.jerk_xy_mps3, rate, np.clip(rate, -descent, climb), track, slowed_before,
                   e_b, c_b, _faster_leg_ratio(track), v, first_of_group)

    def start(self):
        """The iteration's first state (lowest rate, highest rate, highest speed): the steady one."""
        return self.steady_u.copy(), self.steady_u.copy(), np.maximum(self.v, self.track)

    def entered(self, lo, hi, vh):
        """The state each stretch is entered with, from each stretch's own: a group's first at rest."""
        first, track = self.first_of_group, self.track
        return (np.where(first, 0.0, np.r_[0.0, lo[:-1]]), np.where(first, 0.0, np.r_[0.0, hi[:-1]]),
                np.where(first, track, np.minimum(track, np.r_[0.0, vh[:-1]] * self.faster_leg)))


def _faster_leg_ratio(track) -> np.ndarray:
    """Per stretch, how many times faster its leg's S-curve speed ``track`` is than the stretch's before (1
    within a leg, and where it is not faster): what the track's speed is scaled by entering it
    (:func:`_entry_states`)."""
    before = np.r_[track[:1], track[:-1]]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where((before > 0) & (track > before), track / before, 1.0)


def _braking_error_m(f: TerrainFollower, track):
    """The error from which pos_offset_z_scaler asks the track (S-curve speed ``track``) for its full braking
    (the shaped speed's deficit past its linear part, ``WPNAV_ACCEL**2 / PSC_JERK_XY``): ``margin / 2 (1 +
    accel**2 / (jerk track))``, and the square-root controller's rate there."""
    d, _, linear = f._sqrt_law()
    a, j = f.accel_xy_mps2, f.jerk_xy_mps3
    with np.errstate(divide="ignore", invalid="ignore"):
        e_b = 0.5 * f.margin_m * (1.0 + np.minimum(a * a / (j * np.where(track > 0, track, 1.0)), 1.0))
    return e_b, np.sqrt(2.0 * d * (e_b - 0.5 * linear))


#: time steps of the entry transient's integral (:func:`_entry_transient_m`; a left sum of a falling
#: integrand, so a bound whatever the count)
TRANSIENT_STEPS = 48


def _entry_transient_m(f: TerrainFollower, rate, grade, v_in, track, u_in, limit):
    """(peak, duration): the most the error can reach after entering a stretch whose terrain runs away from
    the offset (``rate`` > 0 on this side, ``grade`` its slope) faster than the offset follows at the error
    where the track starts braking, entered at speed at most ``v_in`` with the offset's rate (towards the
    terrain) at least ``u_in``; 0 elsewhere (the steady law holds).

    The error grows at ``grade * speed - offset rate``. pos_offset_z_scaler leaves the track at its speed
    until the error is half WPNAV_TER_MARGIN and asks for the full braking (the shaped speed's deficit past
    its linear part, ``WPNAV_ACCEL**2 / PSC_JERK_XY``) from ``e_b = margin / 2 (1 + accel**2 / (jerk
    track))``; from then the speed is at most ``V(t)`` (braking at WPNAV_ACCEL after its jerk ramp, down to
    the scaler's floor) and the offset's rate at least ``U(t)`` (closing at WPNAV_ACCEL_Z after turning round,
    onto the smaller of the descent/climb limit and the square-root controller's rate at ``e_b``, less its
    linear tail), from what it was when the error reached ``e_b`` (at the earliest ``e_b`` over the fastest
    growth). So the error peaks at most at ``e_b + integral (grade V - U)+ dt``; the integrand falls, so its
    left sum over :data:`TRANSIENT_STEPS` is a bound. No credit is taken for the lag or speed the stretch is
    entered with below these bounds."""
    a_z, j_z, a_xy, j_xy = f.accel_z_mps2, f.jerk_z_mps3, f.accel_xy_mps2, f.jerk_xy_mps3
    e_b, c_b = _braking_error_m(f, track)
    with np.errstate(divide="ignore", invalid="ignore"):
        top = np.minimum(limit, c_b) - a_z * a_z / j_z
        # (the terrain outruns what the offset can follow short of e_b: else the steady law and the rate's
        # turn-round term hold)
        on = (rate > 0) & (grade * v_in > np.minimum(limit, c_b) + 1e-9) & (track > 0)
        peak, lasts = np.zeros(rate.shape), np.zeros(rate.shape)
        if not on.any():
            return peak, lasts
        g, v0, u0, top, e_b, tr = grade[on], v_in[on], u_in[on], top[on], e_b[on], track[on]
        # an offset still moving away (a crest or valley) had the error on the other side: crossing zero the
        # scaler is 1 and the track speeds up to its S-curve speed, however slow it was
        v0 = np.where(u0 < 0, tr, v0)
        tz, dip = 2.0 * a_z / j_z, a_z * a_z / (2.0 * j_z)
        t_b = e_b / np.maximum(g * v0 - u0, 1e-9)          # the soonest the error reaches e_b
        u_b = np.where(u0 >= top, top, np.minimum(top, u0 + a_z * np.maximum(t_b - tz, 0.0))) - dip
        floor = 0.01 * tr + a_xy * a_xy / j_xy
        txy = a_xy / j_xy
        t_end = np.maximum(txy + np.maximum(v0 - floor, 0.0) / a_xy, tz + np.maximum(top - u_b, 0.0) / a_z)
        t = t_end[:, None] * np.arange(TRANSIENT_STEPS)[None, :] / TRANSIENT_STEPS
        v = np.where(t < txy, v0[:, None] - 0.5 * j_xy * t * t,
                     v0[:, None] - 0.5 * a_xy * txy - a_xy * (t - txy))
        v = np.maximum(v, floor[:, None])
        u = np.minimum(top[:, None], u_b[:, None] + a_z * np.maximum(t - tz, 0.0))
        gap = np.maximum(g[:, None] * v - u, 0.0)
        peak[on] = e_b + gap.sum(axis=1) * t_end / TRANSIENT_STEPS
        # Barely faster than the offset follows: the scaler's slowing within the shaped speed's linear part
        # (``accel**2 / jerk``) is enough, the track settling at the speed it needs (at the scaler's error
        # for it) within ``2 accel / jerk``, not braking from e_b; plus what the offset's rate, short of its
        # limit, adds while it closes (:meth:`TerrainFollower.excess_m`)
        follow = np.minimum(limit, c_b)[on]
        need = follow / np.maximum(g, 1e-12)
        dv = v0 - need
        near = (dv <= a_xy * a_xy / j_xy) & (need < tr) & (u0 >= 0.0)   # (not at a crest or valley)
        u_short = np.maximum(follow - u0, 0.0)
        settled = (f.margin_m * (1.0 - need / (2.0 * tr)) + g * dv * 2.0 * a_xy / j_xy
                   + f.excess_m(u_short, a_z, j_z))
        use = near & (settled < peak[on])
        peak[on] = np.where(use, settled, peak[on])
        lasts[on] = np.where(use, 2.0 * a_xy / j_xy + tz + u_short / a_z, t_b + t_end)
    return peak, lasts


def _held(peak, lasts_s, start_s, first_of_group) -> np.ndarray:
    """Each stretch's largest ``peak`` of the stretches of its group that started at most ``lasts_s`` before
    it (a transient bound holds until its transient is over; after, the chain relaxes it)."""
    out = peak.copy()
    j = np.flatnonzero(peak > 0)
    if not j.size:
        return out
    group = np.cumsum(first_of_group)
    reach = np.searchsorted(start_s + 1e6 * group, start_s[j] + 1e6 * group[j] + lasts_s[j], side="right")
    # stretch j's peak over the stretches j + 1 .. reach - 1: each run of them is covered by two blocks of a
    # power-of-two length, painted at that length's level and pushed down level by level (a block is two of
    # the level below), so the cost is the levels', not the runs' lengths; max is exact, in any order
    length = reach - j - 1
    ok = length > 0
    if not ok.any():
        return out
    j, length, top = j[ok], length[ok], peak[j[ok]]
    level = np.frexp(length.astype(float))[1] - 1          # floor(log2(length)), exact for integers
    a, b = j + 1, j + 1 + length - (1 << level)
    n, cur = out.size, None
    for k in range(int(level.max()), -1, -1):
        here = np.full(n, -np.inf)
        if cur is not None:                                 # cur: the level above, blocks of 2 h
            h = 1 << k
            np.maximum(here, cur, out=here)
            np.maximum(here[h:], cur[:-h], out=here[h:])
        at = level == k
        np.maximum.at(here, a[at], top[at])
        np.maximum.at(here, b[at], top[at])
        cur = here
    return np.maximum(out, cur)
