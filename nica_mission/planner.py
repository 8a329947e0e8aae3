"""The planning problem (paper section 4) and :func:`plan`: spec + terrain -> optimizer -> trajectory.

Decision vector
---------------
``u in [0, 1]^(3k)`` holds the k free control points of the Bezier curve (eq. 15); the end points are fixed at
the launch and the landing station, each at ``takeoff_agl_m`` above its terrain. ``u`` decodes to local metres:
x and y over the search box (the launch-landing rectangle grown by ``search_margin_m`` and cut to the DTM),
z over [lowest terrain of the DTM, ceiling]. A unit box keeps every algorithm's step sizes comparable across
missions.

Objective and constraints (eq. 16, with the paper's stated goal of minimum mission time)
--------------------------------------------------------------------------------------
* objective: mission time in seconds: every sampled segment takes the longer of its horizontal length at cruise
  speed and its vertical change at the climb or descent rate (trajectory.segment_times_s), plus the vertical
  takeoff and landing legs;
* ``clearance_m``: how far the path the vehicle will fly dips below S_d over the conservative terrain. For
  straight legs (AMSL, relative) that path is the curve, and the terrain is the quad-maximum envelope dilated by
  half the sample spacing (terrain.Envelope), an upper bound of the terrain between samples. A terrain-following
  vehicle (terrain frame) flies the bilinear terrain plus its AGL target, so there the curve's AGL must also
  cover the quad relief nearby (the gap between conservative and bilinear terrain, terrain.relief_envelope).
  Either way an optimised curve is rarely refuted by the exact check of the mission conversion
  (flight.legs.evaluate);
* ``turn_deg``: turn angle theta_{i,i+1} beyond theta_s;
* ``ceiling_m``: altitude beyond A^L;
* ``outside``: share of samples off the DTM or over nodata;
* ``gradient_deg`` (fixed wing only): climb angle beyond atan(climb rate / cruise speed), or descent angle
  beyond atan(descent rate / cruise speed): ``Limits.climb_gradient`` / ``descent_gradient``, the rule
  ``validate`` and ``follow`` apply (a multirotor slows down instead, which the objective already charges);
* ``max_agl_m`` (with ``constraints.max_agl_m``): how far the path rises above the band's upper edge over the
  *lowest* terrain nearby -- the quad-minimum envelope dilated like the clearance's (straight legs), or the
  bilinear terrain less the quad relief nearby (terrain following) -- max + mean excess, like the clearance;
* ``endurance_s`` (with ``constraints.max_flight_time_s``): the curve time beyond ``max_flight_time_s -
  reserve_s``.

Via points (``mission.via``)
----------------------------
With m via points the curve is m + 1 Bezier pieces of one degree, piece j from stop j to stop j + 1, each
passing exactly through its ends. Piece 0 has the spec's ``control_points`` free points; every later piece
one fewer, since its first one is the mirror of the previous piece's last one through the via point
(``V + s (V - P)``, s = 1 unless that leaves the search box, then the largest s that stays): the tangent
direction is continuous at every via point, so no turn happens there (G1; C1 where s = 1). A via point's
altitude is fixed when the spec gives ``agl_m`` or ``alt_amsl_m``, else it is one more decision coordinate,
decoded between S_d above its quad's highest corner and the lower of the ceiling and the band's top over its
lowest corner. Holds (``loiter_s``) add to the mission time.

Objective option: ``planner.agl_weight_s_per_m`` adds that many seconds per metre of the curve's mean height
above the (bilinear) terrain, weighted by horizontal distance, to the time the optimizers minimise: a band
says what is allowed, the weight says how much lower is worth (0, the default, is the paper's minimum time).

The optimizers get the cost and the constraint violation apart (optimizers/base.py): ``evaluate(U) ->
(time_s, cv)`` with ``cv = Violations.total`` (0 when feasible), and rank every feasible curve before every
infeasible one by ``(cv, time)``; no sentinel cost. The violations one by one are in
:meth:`PlanningProblem.details`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from . import trajectory as tr
from .errors import SpecError, TerrainError
from .flight.checks import Limits
from .flight.model import landing_time_s, takeoff_time_s
from .spec import MissionSpec
from .terrain import LocalBox, Terrain

MIN_SAMPLES, MAX_SAMPLES = 64, 256


@dataclass(frozen=True)
class Violations:
    """Constraint violations of a population, each of shape (pop,); all zero means feasible."""

    clearance_m: np.ndarray
    turn_deg: np.ndarray
    ceiling_m: np.ndarray
    outside: np.ndarray
    gradient_deg: np.ndarray
    max_agl_m: np.ndarray
    endurance_s: np.ndarray

    @property
    def total(self) -> np.ndarray:
        """The constraint violation handed to the optimizers: one weighted sum (m, with 10 m per degree, 1 m
        per second of endurance and 1e4 for the whole curve off the DTM), 0 when feasible."""
        return (self.clearance_m + 10.0 * self.turn_deg + self.ceiling_m + 1.0e4 * self.outside
                + 10.0 * self.gradient_deg + self.max_agl_m + self.endurance_s)

    @property
    def feasible(self) -> np.ndarray:
        return self.total <= 0.0

    def row(self, i: int) -> dict:
        return {k: float(getattr(self, k)[i]) for k in ("clearance_m", "turn_deg", "ceiling_m", "outside",
                                                         "gradient_deg", "max_agl_m", "endurance_s")}


@dataclass(frozen=True)
class SampleViolations:
    """Per-sample constraint excesses behind :class:`Violations` (``details(U, per_sample=True)``), to locate
    where a curve breaks a constraint: shapes (pop, S) for the samples, (pop, S - 2) for the turns at interior
    samples, (pop, S - 1) for the segments' gradients."""

    points: np.ndarray            # (pop, S, 3) local metres, z AMSL
    terrain_top_m: np.ndarray     # what the sample must clear by S_d (NaN off the DTM)
    clearance_deficit_m: np.ndarray
    turn_excess_deg: np.ndarray
    ceiling_excess_m: np.ndarray
    outside: np.ndarray           # bool
    gradient_excess_deg: np.ndarray
    terrain_floor_m: np.ndarray   # what the sample must stay within max_agl_m of (NaN off the DTM or no band)
    max_agl_excess_m: np.ndarray
    time_at_s: np.ndarray         # mission time when the curve reaches the sample (takeoff and holds included)


@dataclass(frozen=True)
class Details:
    time_s: np.ndarray
    length_m: np.ndarray
    violations: Violations
    samples: SampleViolations | None = None
    mean_agl_m: np.ndarray | None = None    # only when the objective weighs it


class PlanningProblem:
    """Bounds, decoding and whole-population cost of one mission (the optimizers' ``problem``)."""

    def __init__(self, spec: MissionSpec, terrain: Terrain):
        self.spec = spec
        self.terrain = terrain
        c, v = spec.constraints, spec.vehicle
        self.clearance_m = c.clearance_m
        self.max_turn_deg = c.max_turn_deg
        self.ceiling_amsl_m = c.ceiling_amsl_m
        self.launch_local, self.landing_local = (
            self._endpoint(spec.mission.launch, "mission.launch"),
            self._endpoint(spec.mission.landing, "mission.landing"))
        if c.max_agl_m is not None:   # the DTM's own limit first: it is why a takeoff altitude cannot fit
            band_provable(spec, terrain)
        # The end points sit exactly at launch and landing: their own quad bounds the terrain there.
        self._end_tops = tuple(float(terrain.quad_max_at_pixel(*terrain.pixel_from_latlon(*ll)))
                               for ll in (spec.mission.launch, spec.mission.landing))
        for name, top, p in (("mission.launch", self._end_tops[0], self.launch_local),
                             ("mission.landing", self._end_tops[1], self.landing_local)):
            if p[2] - top < c.clearance_m - 1e-9:
                need = math.ceil(top + c.clearance_m - (p[2] - c.takeoff_agl_m))
                raise SpecError(f"constraints.takeoff_agl_m: {c.takeoff_agl_m:g} m at the {name[8:]} leaves "
                                f"{p[2] - top:.0f} m above the highest terrain of its DTM cell neighbourhood "
                                f"({top:.0f} m AMSL), below clearance_m {c.clearance_m:g}; use at least {need}")
            if p[2] > c.ceiling_amsl_m:
                raise SpecError(f"{name}: the takeoff altitude {p[2]:.0f} m AMSL there is above "
                                f"constraints.ceiling_amsl_m {c.ceiling_amsl_m:g}")
        self.max_agl_m = c.max_agl_m
        if c.max_agl_m is not None:
            for name, ll, p in (("launch", spec.mission.launch, self.launch_local),
                                ("landing", spec.mission.landing, self.landing_local)):
                low = float(terrain.quad_min_at_pixel(*terrain.pixel_from_latlon(*ll)))
                if p[2] - low > c.max_agl_m:
                    raise SpecError(f"constraints.takeoff_agl_m: {c.takeoff_agl_m:g} m at the {name} is "
                                    f"{p[2] - low:.0f} m above the lowest corner of its DTM quad ({low:.0f} m "
                                    f"AMSL), above max_agl_m {c.max_agl_m:g}")
        self.box = self._search_box()
        self.k = spec.planner.control_points
        self.pieces = len(spec.mission.via) + 1
        self.z_low_m = terrain.min_height_m
        if self.z_low_m >= c.ceiling_amsl_m:
            raise SpecError(f"constraints.ceiling_amsl_m: {c.ceiling_amsl_m:g} m is below all terrain of the DTM")
        self._via_setup()
        self._n_inner = self.k + (self.pieces - 1) * (self.k - 1)
        self.lower = np.zeros(3 * self._n_inner + int(self._via_free.sum()))
        self.upper = np.ones(self.lower.size)
        stops = [self.launch_local, *self.via_local, self.landing_local]
        piece_sampling = [sampling(float(np.hypot(*(b[:2] - a[:2]))), terrain.cell_size_m)
                          for a, b in zip(stops[:-1], stops[1:])]
        self.n_samples = piece_sampling[0][0]
        radius = max(r for _, r in piece_sampling)
        # What the vehicle must clear is the conservative terrain under the path it flies. A straight leg
        # flies the curve: the curve must clear the quad maxima near it. A terrain-following vehicle flies the
        # terrain plus its AGL target: that AGL must cover the gap between the conservative and the bilinear
        # terrain nearby (the quad relief), as the conversion's proof will demand.
        self.follows_terrain = spec.output.frame == "terrain"
        self.envelope = (terrain.relief_envelope(radius) if self.follows_terrain else terrain.envelope(radius))
        self.floor_envelope = (terrain.floor_envelope(radius) if c.max_agl_m is not None and not self.follows_terrain
                               else None)
        self._basis = tr.bernstein_matrix(self.k + 1, np.linspace(0.0, 1.0, self.n_samples))
        self._bases = [tr.bernstein_matrix(self.k + 1, np.linspace(0.0, 1.0, n)) for n, _ in piece_sampling]
        self._joins = np.cumsum([n - 1 for n, _ in piece_sampling])[:-1]
        self._takeoff_time_s = takeoff_time_s(c.takeoff_agl_m, v.climb_rate_mps)
        self._fixed_time_s = (self._takeoff_time_s
                              + landing_time_s(c.takeoff_agl_m, v.descent_rate_mps, spec.output.autopilot)
                              + sum(p.loiter_s for p in spec.mission.via))
        self.max_time_s = (None if c.max_flight_time_s is None else c.max_flight_time_s - c.reserve_s)
        self.agl_weight = spec.planner.agl_weight_s_per_m
        limits = Limits.from_spec(spec)
        self.max_gradient_deg = ((math.degrees(math.atan(limits.climb_gradient)),
                                  math.degrees(math.atan(limits.descent_gradient)))
                                 if v.type == "fixed_wing" else None)

    def _endpoint(self, latlon, key) -> np.ndarray:
        lat, lon = latlon
        h = float(self.terrain.height_at_latlon(lat, lon))
        if not math.isfinite(h):
            raise TerrainError(f"{key}: ({lat:g}, {lon:g}) is outside the DTM {self.terrain.path} or over nodata")
        x, y = self.terrain.local_from_latlon(lat, lon)
        return np.array([float(x), float(y), h + self.spec.constraints.takeoff_agl_m])

    def _search_box(self) -> LocalBox:
        return search_box(self.spec, self.terrain)

    def _via_setup(self) -> None:
        """Via points in the local frame: fixed altitudes checked against their own quad, free ones' range."""
        t, c = self.terrain, self.spec.constraints
        m = len(self.spec.mission.via)
        self.via_local = np.zeros((m, 3))
        self._via_free = np.zeros(m, bool)
        self._via_z_range = np.zeros((m, 2))
        tops, lows = [], []
        for i, v in enumerate(self.spec.mission.via):
            key = f"mission.via[{i}]"
            p = self._endpoint(v.position, f"{key}.position")
            u, w = t.pixel_from_latlon(*v.position)
            top, low = float(t.quad_max_at_pixel(u, w)), float(t.quad_min_at_pixel(u, w))
            tops.append(top)
            lows.append(low)
            ground = p[2] - c.takeoff_agl_m
            hi = c.ceiling_amsl_m if c.max_agl_m is None else min(c.ceiling_amsl_m, low + c.max_agl_m)
            lo = top + c.clearance_m
            if v.agl_m is None and v.alt_amsl_m is None:
                if hi < lo:
                    raise SpecError(f"{key}.position: no altitude there is {c.clearance_m:g} m above the highest "
                                    f"corner of its DTM quad ({top:.0f} m AMSL) and within "
                                    + (f"max_agl_m {c.max_agl_m:g} of its lowest ({low:.0f} m)"
                                       if c.max_agl_m is not None else f"the ceiling {c.ceiling_amsl_m:g} m"))
                self._via_free[i] = True
                self._via_z_range[i] = (lo, hi)
                z = lo
            else:
                z = ground + v.agl_m if v.agl_m is not None else v.alt_amsl_m
                what = f"agl_m {v.agl_m:g}" if v.agl_m is not None else f"alt_amsl_m {v.alt_amsl_m:g}"
                if z < lo - 1e-9:
                    raise SpecError(f"{key}: {what} puts it {z - top:.0f} m above the highest corner of its DTM "
                                    f"quad ({top:.0f} m AMSL), below clearance_m {c.clearance_m:g}")
                if z > hi + 1e-9:
                    raise SpecError(f"{key}: {what} puts it at {z:.0f} m AMSL, above "
                                    + (f"max_agl_m {c.max_agl_m:g} over the lowest corner of its DTM quad "
                                       f"({low:.0f} m)" if c.max_agl_m is not None and z - low > c.max_agl_m
                                       else f"the ceiling {c.ceiling_amsl_m:g} m"))
            self.via_local[i] = (p[0], p[1], z)
        # exact terrain at the curve's fixed points: launch, via points, landing
        self._fixed_tops = np.array([self._end_tops[0], *tops, self._end_tops[1]])
        ends = [float(t.quad_min_at_pixel(*t.pixel_from_latlon(*ll)))
                for ll in (self.spec.mission.launch, self.spec.mission.landing)]
        self._fixed_lows = np.array([ends[0], *lows, ends[1]])

    # ----- decoding ------------------------------------------------------------------------------------
    def control_points(self, U: np.ndarray) -> np.ndarray:
        """Decision vectors (pop, dim) -> the control polygon (pop, pieces (k + 1) + 1, 3), local metres, z AMSL:
        piece j's control points at j (k + 1) .. (j + 1)(k + 1) (module docstring; k + 2 points for one piece)."""
        U = np.asarray(U, dtype=np.float64).reshape(-1, self.lower.size)
        b = self.box
        inner = U[:, :3 * self._n_inner].reshape(-1, self._n_inner, 3).copy()
        inner[..., 0] = b.x_min_m + inner[..., 0] * (b.x_max_m - b.x_min_m)
        inner[..., 1] = b.y_min_m + inner[..., 1] * (b.y_max_m - b.y_min_m)
        inner[..., 2] = self.z_low_m + inner[..., 2] * (self.ceiling_amsl_m - self.z_low_m)
        n = inner.shape[0]
        start = np.broadcast_to(self.launch_local, (n, 1, 3))
        end = np.broadcast_to(self.landing_local, (n, 1, 3))
        if self.pieces == 1:
            return np.concatenate([start, inner, end], axis=1)
        via = np.broadcast_to(self.via_local, (n, *self.via_local.shape)).copy()
        free = np.flatnonzero(self._via_free)
        if free.size:
            lo, hi = self._via_z_range[free, 0], self._via_z_range[free, 1]
            via[:, free, 2] = lo + U[:, 3 * self._n_inner:] * (hi - lo)
        parts, used = [start, inner[:, :self.k]], self.k
        low = np.array([b.x_min_m, b.y_min_m, self.z_low_m])
        high = np.array([b.x_max_m, b.y_max_m, self.ceiling_amsl_m])
        for j in range(self.pieces - 1):
            v = via[:, j:j + 1]
            before = parts[-1][:, -1:]
            parts += [v, v + _mirror_scale(v, v - before, low, high)[..., None] * (v - before),
                      inner[:, used:used + self.k - 1]]
            used += self.k - 1
        return np.concatenate(parts + [end], axis=1)

    def time_lower_bound_s(self) -> float:
        """No curve through the stops is faster: each piece's straight horizontal run at the cruise speed, or
        its net rise (fall) at the climb (descent) rate if slower, plus the fixed takeoff, landing and holds
        (a sum of segment times is at least the time of their summed run and summed rise)."""
        v = self.spec.vehicle
        stops = np.vstack([self.launch_local, self.via_local, self.landing_local])
        stops[1:-1, 2] = np.where(self._via_free, self._via_z_range[:, 0], self.via_local[:, 2])
        return float(tr.segment_times_s(stops, v.cruise_speed_mps, v.climb_rate_mps, v.descent_rate_mps).sum()
                     + self._fixed_time_s)

    def trajectory(self, u: np.ndarray) -> tr.Trajectory:
        return tr.Trajectory.from_control_points(self.control_points(u[None, :])[0], pieces=self.pieces)

    def _sample(self, cp: np.ndarray) -> np.ndarray:
        """The optimizer's samples of every curve (pop, S, 3): eq. (15) per piece, shared ends once."""
        if self.pieces == 1:
            return self._basis @ cp
        n = self.k + 1
        parts = [B @ cp[:, j * n:(j + 1) * n + 1] for j, B in enumerate(self._bases)]
        return np.concatenate([parts[0]] + [p[:, 1:] for p in parts[1:]], axis=1)

    # ----- cost ----------------------------------------------------------------------------------------
    def details(self, U: np.ndarray, *, per_sample: bool = False) -> Details:
        cp = self.control_points(U)
        pts = self._sample(cp)                                         # (pop, S, 3), eq. (15)
        seg_t = tr.segment_times_s(pts, self.spec.vehicle.cruise_speed_mps, self.spec.vehicle.climb_rate_mps,
                                   self.spec.vehicle.descent_rate_mps)
        time_s = seg_t.sum(axis=1) + self._fixed_time_s
        length = tr.arc_length(pts)
        envelope = self.envelope.at_local(pts[..., 0], pts[..., 1])   # (pop, S)
        ground = (self.terrain.height(pts[..., 0], pts[..., 1], exact=False)
                  if self.follows_terrain or self.agl_weight > 0 else None)
        terrain_top = envelope + ground if self.follows_terrain else envelope.copy()
        # The fixed points sit exactly at launch, via points and landing: their own quad bounds them.
        fixed = np.concatenate(([0], self._joins, [pts.shape[1] - 1]))
        terrain_top[:, fixed] = self._fixed_tops
        off = ~np.isfinite(terrain_top)
        agl = pts[..., 2] - np.where(off, 0.0, terrain_top)
        deficit = np.where(off, 0.0, np.maximum(0.0, self.clearance_m - agl))
        clearance = deficit.max(axis=1) + deficit.mean(axis=1)
        turn_excess = np.maximum(0.0, tr.turn_angles_deg(pts) - self.max_turn_deg)
        turn = turn_excess.max(axis=1)
        ceiling_excess = np.maximum(0.0, pts[..., 2] - self.ceiling_amsl_m)
        ceiling = ceiling_excess.max(axis=1)
        outside = off.mean(axis=1)
        if self.max_gradient_deg is None:
            gradient_excess = np.zeros((pts.shape[0], pts.shape[1] - 1))
        else:
            up, down = self.max_gradient_deg
            angle = tr.climb_angles_deg(pts)
            gradient_excess = np.maximum(0.0, np.maximum(angle - up, -angle - down))
        gradient = gradient_excess.max(axis=1)
        if self.max_agl_m is None:
            floor = np.full(terrain_top.shape, np.nan)
            agl_excess = np.zeros(terrain_top.shape)
        else:
            # the lowest terrain the flown altitude may be above: what the band's upper edge is proven over
            floor = (ground - envelope if self.follows_terrain
                     else -self.floor_envelope.at_local(pts[..., 0], pts[..., 1]))
            floor[:, fixed] = self._fixed_lows
            off_floor = off | ~np.isfinite(floor)
            agl_excess = np.where(off_floor, 0.0, np.maximum(0.0, pts[..., 2] - floor - self.max_agl_m))
        max_agl = agl_excess.max(axis=1) + agl_excess.mean(axis=1)
        endurance = (np.zeros_like(time_s) if self.max_time_s is None
                     else np.maximum(0.0, time_s - self.max_time_s))
        viol = Violations(clearance_m=clearance, turn_deg=turn, ceiling_m=ceiling, outside=outside,
                          gradient_deg=gradient, max_agl_m=max_agl, endurance_s=endurance)
        mean_agl = None
        if self.agl_weight > 0:
            w = tr.segment_lengths(pts, horizontal=True)
            mid = 0.5 * np.nan_to_num(pts[:, 1:, 2] - ground[:, 1:] + pts[:, :-1, 2] - ground[:, :-1])
            mean_agl = (w * mid).sum(axis=1) / np.maximum(w.sum(axis=1), 1e-9)
        samples = None
        if per_sample:
            hold = np.zeros(pts.shape[1])
            hold[self._joins] = [p.loiter_s for p in self.spec.mission.via]
            time_at = self._takeoff_time_s + np.concatenate(
                [np.zeros((pts.shape[0], 1)), np.cumsum(seg_t, axis=1)], axis=1) + np.cumsum(hold)
            samples = SampleViolations(pts, np.where(off, np.nan, terrain_top), deficit, turn_excess,
                                       ceiling_excess, off, gradient_excess, floor, agl_excess, time_at)
        return Details(time_s, length, viol, samples, mean_agl)

    def evaluate(self, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(cost, constraint violation)`` of each decision vector (the optimizers' protocol): the cost is the
        mission time in seconds, plus ``agl_weight_s_per_m`` times the mean height above terrain if asked."""
        d = self.details(U)
        cost = d.time_s if d.mean_agl_m is None else d.time_s + self.agl_weight * d.mean_agl_m
        return cost, d.violations.total


def band_provable(spec: MissionSpec, terrain: Terrain) -> None:
    """Raise :class:`SpecError` when the DTM's quads make the altitude band unprovable between the stops.

    Over a quad the proof needs the flown altitude S_d above the highest corner and at most ``max_agl_m`` above
    the lowest, which no altitude can do where the quad relief (highest - lowest corner) exceeds the band's width
    ``max_agl_m - clearance_m``: a cell-size limit, not a planning one (GLOBE 30" quads over the Alborz hold
    hundreds of metres). Every flown path between consecutive stops crosses a chain of quads (diagonal steps
    through a shared corner allowed, so this refuses only what is certainly impossible); where the stops are not
    joined by provable quads, the first unprovable quad on the straight line between them is named."""
    from scipy import ndimage

    c = spec.constraints
    width = c.max_agl_m - c.clearance_m
    relief = terrain.quad_relief_m
    ok = relief <= width
    labels, _ = ndimage.label(ok, structure=np.ones((3, 3), bool))
    names = ["the launch", *(f"mission.via[{i}]" for i in range(len(spec.mission.via))), "the landing"]
    stops = [spec.mission.launch, *(v.position for v in spec.mission.via), spec.mission.landing]
    rows, cols = relief.shape

    def label_at(lat, lon):
        r, q = (np.atleast_1d(a) for a in terrain.quad_index_at_latlon(lat, lon))
        inside = (r >= 0) & (r < rows) & (q >= 0) & (q < cols)
        rr, qq = np.where(inside, r, 0), np.where(inside, q, 0)
        return np.where(inside, labels[rr, qq], 0), np.where(inside, relief[rr, qq], np.inf)

    head = (f"constraints.max_agl_m: the band {c.clearance_m:g}-{c.max_agl_m:g} m AGL cannot be proven on "
            f"{terrain.path or 'the DTM'} (cells of ~{terrain.cell_size_m:.0f} m): ")
    tail = (f"relief (highest - lowest corner) above the band's {width:g} m width, so no flown altitude is both "
            f"S_d above its highest corner and within max_agl_m of its lowest; use a finer DTM or widen the band")
    for name, ll in zip(names, stops):
        lab, rel = label_at(*ll)
        if lab[0] == 0 and np.isfinite(rel[0]):   # off the DTM or over nodata: said by the stop's own check
            raise SpecError(head + f"the quad at {name} ({ll[0]:.5f}, {ll[1]:.5f}) has {rel[0]:.0f} m of " + tail)
    for (na, a), (nb, b) in zip(zip(names, stops), zip(names[1:], stops[1:])):
        if label_at(*a)[0][0] in (0, label_at(*b)[0][0]):
            continue
        t = np.linspace(0.0, 1.0, 4096)
        lab, rel = label_at(a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t)
        k = int(np.argmax(lab == 0))
        lat, lon = a[0] + (b[0] - a[0]) * t[k], a[1] + (b[1] - a[1]) * t[k]
        raise SpecError(head + f"every path from {na} to {nb} crosses quads of more, e.g. {rel[k]:.0f} m at "
                        f"{lat:.5f}, {lon:.5f} on the straight line between them, " + tail)


def _mirror_scale(v: np.ndarray, d: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """The largest s in [0, 1] with ``v + s d`` inside [low, high] on every axis (shape of ``v`` less the last)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        room = np.where(d > 0, (high - v) / d, np.where(d < 0, (low - v) / d, np.inf))
    return np.clip(np.min(room, axis=-1), 0.0, 1.0)


def sampling(straight_m: float, cell_m: float) -> tuple[int, int]:
    """Samples along the curve, and the envelope's radius in quads that bounds the terrain between them."""
    n_samples = int(np.clip(math.ceil(1.5 * straight_m / cell_m), MIN_SAMPLES, MAX_SAMPLES))
    spacing = 1.5 * max(straight_m, cell_m) / (n_samples - 1)
    return n_samples, max(1, math.ceil(0.5 * spacing / cell_m))


def search_box(spec: MissionSpec, frame) -> LocalBox:
    """Where the free control points may go: the launch-landing rectangle grown by the search margin, cut to
    the DTM's footprint less a cell. ``frame`` is a :class:`~nica_mission.terrain.Terrain` or, before any height
    is read, its :class:`~nica_mission.terrain.RasterFrame`."""
    stops = _stops_local(spec, frame)
    margin = spec.mission.search_margin_m
    if margin is None:
        longest = max(float(np.hypot(*(b - a))) for a, b in zip(stops[:-1], stops[1:]))
        margin = max(0.5 * longest, 20.0 * frame.cell_size_m)
    box = LocalBox(float(stops[:, 0].min()) - margin, float(stops[:, 1].min()) - margin,
                   float(stops[:, 0].max()) + margin, float(stops[:, 1].max()) + margin)
    inset = frame.cell_size_m
    fp = frame.bounds_local
    box = box.intersect(LocalBox(fp.x_min_m + inset, fp.y_min_m + inset, fp.x_max_m - inset,
                                 fp.y_max_m - inset))
    if box.empty:
        raise TerrainError(f"{frame.path}: the DTM leaves no room to fly between launch and landing")
    return box


def _stops_local(spec: MissionSpec, frame) -> np.ndarray:
    """Launch, via points and landing in the local frame (x, y), shape (m + 2, 2)."""
    lls = [spec.mission.launch, *(v.position for v in spec.mission.via), spec.mission.landing]
    return np.array([[float(c) for c in frame.local_from_latlon(*ll)] for ll in lls])


@dataclass(frozen=True)
class PlanResult:
    """What :func:`plan` found: the best trajectory, its figures and the optimizer's result."""

    spec: MissionSpec
    terrain: Terrain
    problem: PlanningProblem
    trajectory: tr.Trajectory
    optimize: dict
    feasible: bool
    time_s: float
    violations: dict
    seconds: float
    extra: dict = field(default_factory=dict)


#: DTM cells read beyond the envelope's reach around the search box: the bilinear and quad supports of the
#: points on its rim, and rounding in the sampled box edges
WINDOW_SLACK_CELLS = 4


def load_terrain_for(spec: MissionSpec, source=None) -> Terrain:
    """The terrain a mission needs, read from ``source`` (an open :class:`~nica_mission.terrain.TerrainSource`
    of the spec's DTM) or from the spec's DTM: only the cells under the search box, grown by what the envelope
    and the supports reach, are read. The planner queries nothing beyond them (the curve stays in the convex
    hull of its control points, hence in the box), and every query inside gives what the whole raster gives."""
    from .terrain import frame_centre, open_source

    if source is None:
        with open_source(spec.mission.dtm) as opened:
            return load_terrain_for(spec, opened)
    frame = source.frame(frame_centre(spec.mission.launch, spec.mission.landing))
    box = search_box(spec, frame)
    stops = _stops_local(spec, frame)
    radius = max(sampling(float(np.hypot(*(b - a))), frame.cell_size_m)[1] for a, b in zip(stops[:-1], stops[1:]))
    return source.terrain(frame, box=box, margin_cells=radius + WINDOW_SLACK_CELLS)


def plan(spec: MissionSpec, terrain: Terrain | None = None, *, callback=None) -> PlanResult:
    """Optimise the mission's trajectory with the spec's algorithm, population, iterations and seed."""
    from .optimizers import minimize

    t0 = time.perf_counter()
    terrain = terrain if terrain is not None else load_terrain_for(spec)
    problem = PlanningProblem(spec, terrain)
    p = spec.planner
    res = minimize(problem, p.algorithm, rng=p.seed, max_iterations=p.iterations,
                   max_evaluations=p.max_evaluations, callback=callback, population=p.population, **p.options)
    d = problem.details(res.x[None, :])
    return PlanResult(spec=spec, terrain=terrain, problem=problem, trajectory=problem.trajectory(res.x),
                      optimize=res, feasible=bool(d.violations.feasible[0]), time_s=float(d.time_s[0]),
                      violations=d.violations.row(0), seconds=time.perf_counter() - t0)
