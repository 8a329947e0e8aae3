"""The planning problem (paper section 4) and :func:`plan`: spec + terrain -> optimizer -> trajectory.

Decision vector
---------------
``u in [0, 1]^(3k)`` holds the k free control points of the Bezier curve (eq. 15); the end points are fixed at
the launch and the landing station, each at ``takeoff_agl_m`` above its terrain. ``u`` decodes to local metres:
x and y over the search box (the launch-landing rectangle grown by ``search_margin_m`` and cut to the DTM),
z over [lowest terrain of the window the planner reads (:func:`planner_window`), ceiling]. A unit box keeps every algorithm's
step sizes comparable across missions. The bottom is the window's lowest height, not the whole raster's: a
curve is flown only over the window, so heights below its lowest terrain can never clear S_d, and a plan then
depends only on the terrain around the mission, not on how the raster is cut into tiles or how far it reaches
(nor does a 20000 x 20000 raster have to be scanned to plan a 6 km mission).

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
* ``airspace_m`` (spec ``[airspace]``, nica_mission.airspace): per sample, how deep it is inside an exclusion
  zone (or outside the operating area) grown by the buffer and by half the curve's longest sample spacing
  (the samples' polyline then stays ``buffer_m`` clear: every point of it lies within half a segment of a
  sample; the two end samples, fixed at launch and landing, are held to the buffer alone, or a landing
  near a zone could never be feasible), a volume honoured against the curve's altitude; max + mean over the
  samples, as the clearance.
  The conversion proves the flown legs exactly (airspace.leg_breaches);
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
    airspace_m: np.ndarray | float = 0.0     # metres into a buffered no-fly zone (or out of the area)

    @property
    def total(self) -> np.ndarray:
        """The constraint violation handed to the optimizers: one weighted sum (m, with 10 m per degree, 1 m
        per second of endurance and 1e4 for the whole curve off the DTM), 0 when feasible."""
        return (self.clearance_m + 10.0 * self.turn_deg + self.ceiling_m + 1.0e4 * self.outside
                + 10.0 * self.gradient_deg + self.airspace_m + self.max_agl_m + self.endurance_s)

    @property
    def feasible(self) -> np.ndarray:
        return self.total <= 0.0

    def row(self, i: int) -> dict:
        return {k: float(np.broadcast_to(getattr(self, k), self.clearance_m.shape)[i])
                for k in ("clearance_m", "turn_deg", "ceiling_m", "outside", "gradient_deg", "airspace_m",
                          "max_agl_m", "endurance_s")}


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
    airspace_depth_m: np.ndarray | None = None   # (pop, S) metres into a buffered zone; None without airspace
    airspace_zone: np.ndarray | None = None      # (pop, S) index of that zone in PlanningProblem.airspace.zones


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
        ends = (spec.mission.launch, spec.mission.landing)
        self._ground_ends = None
        if v.type == "fixed_wing":
            # the climb-out starts and the glide ends on the ground there: the turns onto and off the curve count
            self._ground_ends = tuple(p - np.array([0.0, 0.0, c.takeoff_agl_m])
                                      for p in (self.launch_local, self.landing_local))
            self.launch_local, self.landing_local = fixed_wing_ends(spec, self.launch_local, self.landing_local,
                                                                    terrain)
            ends = tuple(tuple(float(c) for c in terrain.latlon_from_local(p[0], p[1]))
                         for p in (self.launch_local, self.landing_local))
        if c.max_agl_m is not None:   # the DTM's own limit first: it is why a takeoff altitude cannot fit
            band_provable(spec, terrain)
        # The end points sit exactly there: their own quad bounds the terrain there.
        self._end_latlon = ends
        self._end_tops = tuple(float(terrain.quad_max_at_pixel(*terrain.pixel_from_latlon(*ll))) for ll in ends)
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
        self.z_low_m = terrain.lowest_height_in(planner_window(spec, terrain))
        if self.z_low_m >= c.ceiling_amsl_m:
            raise SpecError(f"constraints.ceiling_amsl_m: {c.ceiling_amsl_m:g} m is below all terrain around the "
                            "mission")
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
        # 1 % in hand: the conversion's lifts and its millimetre rounding may steepen a leg at the limit a little
        self.max_gradient_deg = ((math.degrees(math.atan(0.99 * limits.climb_gradient)),
                                  math.degrees(math.atan(0.99 * limits.descent_gradient)))
                                 if v.type == "fixed_wing" else None)
        self.airspace = self._airspace()

    def _endpoint(self, latlon, key) -> np.ndarray:
        lat, lon = latlon
        h = float(self.terrain.height_at_latlon(lat, lon))
        if not math.isfinite(h):
            raise TerrainError(f"{key}: ({lat:g}, {lon:g}) is outside the DTM {self.terrain.path} or over nodata")
        x, y = self.terrain.local_from_latlon(lat, lon)
        return np.array([float(x), float(y), h + self.spec.constraints.takeoff_agl_m])

    def _airspace(self):
        """The spec's zones in the local frame, None without any; an end point inside a buffered zone (or its
        vertical takeoff or landing column through a volume) makes every mission impossible: a bad spec."""
        from .airspace import LocalAirspace

        a = self.spec.airspace
        if a.empty:
            return None
        local = LocalAirspace.build(a, self.terrain)
        for key, p in (("launch", self.launch_local), ("landing", self.landing_local)):
            ground = p[2] - self.spec.constraints.takeoff_agl_m
            column = np.array([[p[0], p[1], ground], [p[0], p[1], p[2]], [p[0], p[1], 0.5 * (ground + p[2])]])
            depth, which = local.depth_m(column)
            if depth.max() > 0:
                z = local.zones[int(which[int(np.argmax(depth))])]
                how = "outside" if z.inclusion else "inside"
                lat, lon = getattr(self.spec.mission, key)
                raise SpecError(f"mission.{key}: ({lat:g}, {lon:g}) is {how} {z.zone.describe()} with the "
                                f"{a.buffer_m:g} m buffer (by {depth.max():.0f} m): no mission can "
                                f"{'take off' if key == 'launch' else 'land'} there")
        return local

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
        ends = [float(t.quad_min_at_pixel(*t.pixel_from_latlon(*ll))) for ll in self._end_latlon]
        self._fixed_lows = np.array([ends[0], *lows, ends[1]])

    #: share of the first population seeded from the fastest grid path (initial_points)
    seed_fraction = 0.1
    #: nodes of the coarse grid along the search box's longer side
    seed_grid_nodes = 80

    def initial_points(self, n: int, rng: np.random.Generator) -> np.ndarray | None:
        """Decision vectors to put into the first population (the optimizers' hook, optimizers/base.py), or
        None.

        ``seed_fraction`` of the population starts from the fastest path on a coarse grid over the search box
        (:meth:`_grid_path`: every node at the conservative terrain of its cell plus S_d, an edge costs the
        objective's own segment time), fitted by the Bezier curve's free control points (:meth:`
        _fit_control_points`), the first exactly and the others jittered (2 % of the box). Without airspace
        only a fitted curve that is feasible is put in; with airspace always (a way round the zones is worth
        having even where the curve still breaks a constraint). Via points: the grid path fits one Bezier
        piece, so plans with via points are not seeded.

        Why. A uniform population holds curves on both sides of a zone or a ridge but never the line the
        terrain offers, so which route family a run ends in was the luck of its first generations: on
        white_mountains every algorithm's runs split between the line over the high ground and a detour about
        15 s slower, NICA's taking the line in 3 of 30. Measured (``python benchmarks/planner_routes.py
        --shipped --runs 20 --workers 2``, medians of 20 runs at the spec's budget, unseeded -> seeded, the
        seed before being the shortest path round the zones only, for plans with airspace): white_mountains
        NICA 1,454.5 -> 1,441.5 s, ICA 1,448.2 -> 1,443.1, GA 1,455.4 -> 1,442.2; north_tehran_nofly NICA
        3,904.7 -> 3,903.4; the other shipped specs are not seeded (their fitted curve is infeasible, or they
        have via points) or unchanged. On the random pairs (the same without ``--shipped``) damavand #0 NICA
        317.3 -> 324.3 s (every algorithm now ends in the seed's family at 324-325 s; unseeded NICA found one
        7 s faster), the no-fly pairs 3,085.5 -> 3,074.3 and 2,760.7 -> 2,760.1 s (ICA's feasible runs on the
        first 12 -> 8 of 20). Infeasible seeds cost the others feasible runs: seeded on damavand_band the GA
        ended feasible in 18 of 20 runs (6 with the least-squares altitudes) against 20, PSO in 16 (17)
        against 20, and on the first band pair the GA 9 -> 5 (2) and NICA 11 -> 11 (8). One seeded row
        instead of a tenth leaves NICA in the detour on white_mountains (1,454.8 s, ICA 1,442.2, GA 1,441.6):
        its empires need the seed's share of the population. The line is then likely, not certain: ``plan``
        at the spec's seeds 0-19 takes it in 8 of 20 runs."""
        if self.seed_fraction <= 0 or self.pieces > 1:
            return None
        path = self._grid_path()
        if path is None:
            return None
        u = self._fit_control_points(path)
        if self.airspace is None and self.details(u[None]).violations.total[0] > 0:
            return None
        m = max(1, int(round(self.seed_fraction * n)))
        out = np.repeat(u[None, :], m, axis=0)
        out[1:] += rng.normal(0.0, 0.02, size=out[1:].shape)
        return np.clip(out, 0.0, 1.0)

    def _seed_grid(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The coarse grid of :meth:`_grid_path`: node positions X, Y (local metres), the altitude Z each node
        is flown at (AMSL) and whether it may be flown at all."""
        b = self.box
        step = max(b.x_max_m - b.x_min_m, b.y_max_m - b.y_min_m) / (self.seed_grid_nodes - 1)
        xs = np.arange(b.x_min_m, b.x_max_m + 0.5 * step, step)
        ys = np.arange(b.y_min_m, b.y_max_m + 0.5 * step, step)
        X, Y = np.meshgrid(xs, ys)
        # the terrain at four points per cell side, its maximum over the cell round each node
        fine_x = np.arange(b.x_min_m - 0.5 * step, b.x_max_m + step, 0.25 * step)
        fine_y = np.arange(b.y_min_m - 0.5 * step, b.y_max_m + step, 0.25 * step)
        FX, FY = np.meshgrid(fine_x, fine_y)
        top = self.envelope.at_local(FX, FY)
        if self.follows_terrain:
            top = top + self.terrain.height(FX, FY, exact=False)
        top = np.where(np.isfinite(top), top, np.inf)
        cells = np.lib.stride_tricks.sliding_window_view(top, (5, 5))[::4, ::4]
        Z = cells.max(axis=(2, 3))[:X.shape[0], :X.shape[1]] + self.clearance_m
        free = np.isfinite(Z) & (Z <= self.ceiling_amsl_m)
        if self.airspace is not None:
            free &= ~self.airspace.blocked_xy(X, Y, 1.5 * step)
        return X, Y, np.where(free, Z, np.nan), free

    def _grid_path(self) -> np.ndarray | None:
        """The fastest 8-connected path (local x, y) from launch to landing on a coarse grid over the search
        box, or None when there is none.

        Each node flies at the highest conservative terrain of its grid cell (the planner's envelope, a
        terrain-following vehicle's relief on the bilinear terrain) plus S_d; nodes above the ceiling, and
        with airspace every node whose column meets a zone grown by the buffer and one and a half grid steps,
        are removed. An edge costs the objective's segment time (``trajectory.segment_times_s``: cruise speed,
        climb and descent rates), so climbs cost what they cost the mission; a fixed wing's edges steeper than
        its gradients are removed. Dijkstra on the directed graph (scipy.sparse.csgraph)."""
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import dijkstra

        X, Y, Z, free = self._seed_grid()
        v = self.spec.vehicle
        ny, nx = X.shape
        ids = np.arange(X.size).reshape(ny, nx)
        pos = np.column_stack([X.ravel(), Y.ravel(), np.nan_to_num(Z).ravel()])
        rows, cols, w = [], [], []
        for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
            a = ids[max(0, -dy):ny - max(0, dy), max(0, -dx):nx - max(0, dx)].ravel()
            c = ids[max(0, dy):ny + min(0, dy) or None, max(0, dx):nx + min(0, dx) or None].ravel()
            ok = free.ravel()[a] & free.ravel()[c]
            a, c = a[ok], c[ok]
            for one, two in ((a, c), (c, a)):
                seg = np.stack([pos[one], pos[two]], axis=1)
                t = tr.segment_times_s(seg, v.cruise_speed_mps, v.climb_rate_mps, v.descent_rate_mps)[:, 0]
                keep = np.ones(t.size, dtype=bool)
                if self.max_gradient_deg is not None:
                    up, down = self.max_gradient_deg
                    angle = tr.climb_angles_deg(seg)[:, 0]
                    keep = (angle <= up) & (-angle <= down)
                rows.append(one[keep])
                cols.append(two[keep])
                w.append(t[keep])
        graph = coo_matrix((np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))),
                           shape=(X.size, X.size)).tocsr()

        def nearest_free(p):
            d = np.where(free.ravel(), np.hypot(*(pos[:, :2] - p[:2]).T), np.inf)
            return int(np.argmin(d))

        start, goal = nearest_free(self.launch_local), nearest_free(self.landing_local)
        dist, pred = dijkstra(graph, directed=True, indices=start, return_predecessors=True)
        if not math.isfinite(dist[goal]):
            return None
        chain = [goal]
        while chain[-1] != start:
            chain.append(int(pred[chain[-1]]))
        return np.vstack([self.launch_local[:2], pos[chain[::-1], :2], self.landing_local[:2]])

    def _fit_control_points(self, path: np.ndarray) -> np.ndarray:
        """Decision vector of the Bezier curve whose free control points fit ``path`` (least squares at the
        path's arc-length fractions), each raised until the curve clears the terrain by S_d; where that leaves
        a violation of the clearance, the band or the ceiling, the altitudes that least break them."""
        seg = np.hypot(*np.diff(path, axis=0).T)
        s = np.concatenate([[0.0], np.cumsum(seg)]) / max(seg.sum(), 1e-9)
        t = np.linspace(0.0, 1.0, 4 * (self.k + 2))
        q = np.column_stack([np.interp(t, s, path[:, 0]), np.interp(t, s, path[:, 1])])
        B = tr.bernstein_matrix(self.k + 1, t)
        rhs = q - np.outer(B[:, 0], self.launch_local[:2]) - np.outer(B[:, -1], self.landing_local[:2])
        inner, *_ = np.linalg.lstsq(B[:, 1:-1], rhs, rcond=None)
        b = self.box
        u = np.empty((self.k, 3))
        u[:, 0] = (inner[:, 0] - b.x_min_m) / (b.x_max_m - b.x_min_m)
        u[:, 1] = (inner[:, 1] - b.y_min_m) / (b.y_max_m - b.y_min_m)
        u[:, 2] = 0.0
        u = np.clip(u, 0.0, 1.0)
        # Altitudes: raise each control point by the largest clearance deficit of the samples it weighs most
        # on, until the curve clears the terrain (or the ceiling stops it): a few passes.
        nearest = np.argmax(self._basis[:, 1:-1], axis=1)
        span = self.ceiling_amsl_m - self.z_low_m
        for _ in range(30):
            d = self.details(u.reshape(1, -1), per_sample=True)
            deficit = d.samples.clearance_deficit_m[0]
            if deficit.max() <= 0:
                break
            lift = np.zeros(self.k)
            np.maximum.at(lift, nearest, deficit)
            u[:, 2] = np.minimum(1.0, u[:, 2] + 1.5 * lift / span)
        # Still short of S_d where the ceiling caps the lift, or with a band far above its top over the
        # valleys (a lifted curve cannot hug the terrain): the altitudes that least break clearance, band and
        # ceiling together (scipy's bounded least squares; it makes damavand's seed feasible, 1.9 -> 0).
        def excess(z):
            w = u.copy()
            w[:, 2] = z
            s = self.details(w.reshape(1, -1), per_sample=True).samples
            return np.concatenate([s.clearance_deficit_m[0], s.max_agl_excess_m[0], s.ceiling_excess_m[0]])

        if excess(u[:, 2]).max() > 0:
            from scipy.optimize import least_squares

            u[:, 2] = least_squares(excess, u[:, 2], bounds=(0.0, 1.0), diff_step=1e-3).x
        return u.ravel()

    # ----- decoding ------------------------------------------------------------------------------------
    def decode(self, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Decision vectors (pop, dim) -> the free control points (pop, n_inner, 3) in local metres (z AMSL),
        scaled from the unit box to the search box and altitude range, and the via points (pop, m, 3) with
        their free altitudes scaled into their ranges (the vector's tail)."""
        U = np.asarray(U, dtype=np.float64).reshape(-1, self.lower.size)
        b = self.box
        inner = U[:, :3 * self._n_inner].reshape(-1, self._n_inner, 3).copy()
        inner[..., 0] = b.x_min_m + inner[..., 0] * (b.x_max_m - b.x_min_m)
        inner[..., 1] = b.y_min_m + inner[..., 1] * (b.y_max_m - b.y_min_m)
        inner[..., 2] = self.z_low_m + inner[..., 2] * (self.ceiling_amsl_m - self.z_low_m)
        via = np.broadcast_to(self.via_local, (inner.shape[0], *self.via_local.shape)).copy()
        free = np.flatnonzero(self._via_free)
        if free.size:
            lo, hi = self._via_z_range[free, 0], self._via_z_range[free, 1]
            via[:, free, 2] = lo + U[:, 3 * self._n_inner:] * (hi - lo)
        return inner, via

    def control_points(self, U: np.ndarray) -> np.ndarray:
        """Decision vectors (pop, dim) -> the control polygon (pop, pieces (k + 1) + 1, 3), local metres, z AMSL:
        piece j's control points at j (k + 1) .. (j + 1)(k + 1) (module docstring; k + 2 points for one piece)."""
        inner, via = self.decode(U)
        n = inner.shape[0]
        start = np.broadcast_to(self.launch_local, (n, 1, 3))
        end = np.broadcast_to(self.landing_local, (n, 1, 3))
        if self.pieces == 1:
            return np.concatenate([start, inner, end], axis=1)
        b = self.box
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

    def end_weights(self) -> np.ndarray:
        """Each sample's Bernstein weight (eq. 15) on the launch and the landing point: the share of a raise of
        both (a higher ``takeoff_agl_m``) by which the sample rises, the rest of the curve held. Only the first
        piece hangs on the launch and only the last on the landing (a via piece's mirrored point is the
        previous piece's, not the launch)."""
        if self.pieces == 1:
            return self._basis[:, 0] + self._basis[:, -1]
        last = self.pieces - 1
        w = [B[:, 0] * (j == 0) + B[:, -1] * (j == last) for j, B in enumerate(self._bases)]
        return np.concatenate([w[0]] + [x[1:] for x in w[1:]])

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
        if self._ground_ends is None:
            turn_excess = np.maximum(0.0, tr.turn_angles_deg(pts) - self.max_turn_deg)
        else:   # a fixed wing: also the turns from the climb-out onto the curve and from the curve onto the glide
            n = pts.shape[0]
            ext = np.concatenate([np.broadcast_to(self._ground_ends[0], (n, 1, 3)), pts,
                                  np.broadcast_to(self._ground_ends[1], (n, 1, 3))], axis=1)
            ang = tr.turn_angles_deg(ext)
            full = np.maximum(0.0, ang - self.max_turn_deg)
            # the waypoints' reduction (Ramer-Douglas-Peucker) shifts the direction of the first and last legs: the
            # turns onto and off the curve keep a quarter of the limit in hand
            full[:, [0, -1]] = np.maximum(0.0, ang[:, [0, -1]] - 0.75 * self.max_turn_deg)
            turn_excess = full[:, 1:-1].copy()
            turn_excess[:, 0] = np.maximum(turn_excess[:, 0], full[:, 0])
            turn_excess[:, -1] = np.maximum(turn_excess[:, -1], full[:, -1])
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
        depth = which = None
        airspace = 0.0
        if self.airspace is not None:
            half_step = 0.5 * np.hypot(*np.diff(pts[..., :2], axis=1).transpose(2, 0, 1)).max(axis=1)
            grow = np.repeat(half_step[:, None], pts.shape[1], axis=1)
            grow[:, 0] = grow[:, -1] = 0.0      # the end points are exactly launch and landing
            depth, which = self.airspace.depth_m(pts, grow)
            airspace = depth.max(axis=1) + depth.mean(axis=1)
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
                          gradient_deg=gradient, max_agl_m=max_agl, endurance_s=endurance,
                          airspace_m=airspace)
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
                                       ceiling_excess, off, gradient_excess, floor, agl_excess, time_at, depth, which)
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


#: a fixed wing's glide starts this much farther out than its descent gradient needs (altitudes are rounded up
#: to the millimetre, so a glide at exactly the gradient could exceed it)
GLIDE_MARGIN = 1.02


#: bearings tried for a fixed wing's climb-out and glide (degrees off the launch-landing line, nearest first)
_FW_BEARINGS_DEG = [0.0] + [s * a for a in range(15, 181, 15) for s in (1, -1)][:-1]


def _clear_line(terrain: Terrain, ground: np.ndarray, u: np.ndarray, run_m: float, rise_m: float,
                clearance_m: float) -> bool:
    """Whether a straight climb from ``ground`` along the unit vector ``u`` (``rise_m`` over ``run_m``) stays
    out of the conservative terrain (as flight.checks judges a climb-out or a glide) and ends ``clearance_m`` (and 10 %) above
    the quad maxima around its top (within half its run: room for the curve to arrive or leave)."""
    cell = terrain.cell_size_m
    d = np.arange(0.0, run_m + 0.25 * cell, 0.25 * cell)
    x, y = ground[0] + u[0] * d, ground[1] + u[1] * d
    top = terrain.quad_max_at_pixel(*terrain.pixel_from_local(x, y))
    alt = ground[2] + rise_m * d / run_m
    # (flight.checks judges these legs from where they rise above the conservative terrain at the ground end)
    if not np.all((top <= alt) | (alt <= top[0])):
        return False
    ring = np.linspace(0.0, 2.0 * np.pi, 33)
    ex, ey = ground[0] + u[0] * run_m, ground[1] + u[1] * run_m
    radii = np.arange(cell, max(4.0 * cell, 0.5 * run_m) + cell, cell)[:, None]
    near = terrain.quad_max_at_pixel(*terrain.pixel_from_local((ex + radii * np.cos(ring)).ravel(),
                                                               (ey + radii * np.sin(ring)).ravel()))
    here = terrain.quad_max_at_pixel(*terrain.pixel_from_local(np.array([ex]), np.array([ey])))
    return bool(np.all(np.concatenate([near, here]) + 1.1 * clearance_m <= ground[2] + rise_m))


def fixed_wing_ends(spec: MissionSpec, launch: np.ndarray, landing: np.ndarray, terrain: Terrain | None = None
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Where a fixed wing's curve starts and ends (local metres, z AMSL): the top of its climb-out and the
    start of its glide (:mod:`nica_mission.flight.model`), on the launch-landing line at the takeoff altitude
    above the launch and the landing ground. The climb-out runs at ``climb_out_gradient`` of the takeoff's
    pitch (the mission writer's) towards the curve's start, the first waypoint; the glide from the curve's end
    to the landing at the descent gradient (with :data:`GLIDE_MARGIN`): both are then flown as the model flies
    them, and the curve between is what the optimizer shapes."""
    from .flight.model import climb_out_gradient
    from .mission import FIXED_WING_TAKEOFF_PITCH_DEG

    lim = Limits.from_spec(spec)
    h = spec.constraints.takeoff_agl_m
    d = landing[:2] - launch[:2]
    dist = float(np.hypot(*d))
    climb_run = h / climb_out_gradient(FIXED_WING_TAKEOFF_PITCH_DEG, lim.climb_rate_mps, lim.speed_mps)
    glide_run = GLIDE_MARGIN * h / lim.descent_gradient
    if climb_run + glide_run >= dist:
        raise SpecError(f"mission.landing: {dist:.0f} m from the launch leaves no room for a fixed wing's climb-out "
                        f"({climb_run:.0f} m) and glide ({glide_run:.0f} m) at takeoff_agl_m {h:g}")
    u = d / dist
    start, end = launch.copy(), landing.copy()
    # the climb-out and the glide along the launch-landing line, or, where the terrain stands in the way, the
    # nearest bearing off it that clears (the optimizer's turn limit then covers the turns onto and off them)
    picks = []
    for ground, run, sign in ((launch, climb_run, 1.0), (landing, glide_run, -1.0)):
        g = ground - np.array([0.0, 0.0, h])
        chosen = sign * u
        if terrain is not None:
            for a in _FW_BEARINGS_DEG:
                c, s_ = math.cos(math.radians(a)), math.sin(math.radians(a))
                cand = sign * np.array([c * u[0] - s_ * u[1], s_ * u[0] + c * u[1]])
                if _clear_line(terrain, g, cand, run, h, spec.constraints.clearance_m):
                    chosen = cand
                    break
        picks.append(chosen)
    start[:2] = launch[:2] + picks[0] * climb_run
    end[:2] = landing[:2] + picks[1] * glide_run
    return start, end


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
    return source.terrain(frame, window_cells=planner_window(spec, frame))


def planner_window(spec: MissionSpec, frame) -> tuple[int, int, int, int]:
    """(row_off, col_off, rows, cols) of the raster cells the planner reads: the search box grown by what the
    envelope and the supports reach. The bottom of the altitude range is their lowest height, whatever else
    of the raster a terrain holds, so a plan on a window is the plan on the whole raster."""
    box = search_box(spec, frame)
    stops = _stops_local(spec, frame)
    radius = max(sampling(float(np.hypot(*(b - a))), frame.cell_size_m)[1] for a, b in zip(stops[:-1], stops[1:]))
    return frame.pixel_window(box, radius + WINDOW_SLACK_CELLS)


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
