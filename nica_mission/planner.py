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
  ``validate`` and ``follow`` apply (a multirotor slows down instead, which the objective already charges).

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
    airspace_m: np.ndarray | float = 0.0     # metres into a buffered no-fly zone (or out of the area)

    @property
    def total(self) -> np.ndarray:
        """The constraint violation handed to the optimizers: one weighted sum (m, with 10 m per degree and
        1e4 for the whole curve off the DTM), 0 when feasible."""
        return (self.clearance_m + 10.0 * self.turn_deg + self.ceiling_m + 1.0e4 * self.outside
                + 10.0 * self.gradient_deg + self.airspace_m)

    @property
    def feasible(self) -> np.ndarray:
        return self.total <= 0.0

    def row(self, i: int) -> dict:
        return {k: float(np.broadcast_to(getattr(self, k), self.clearance_m.shape)[i])
                for k in ("clearance_m", "turn_deg", "ceiling_m", "outside", "gradient_deg", "airspace_m")}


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
    airspace_depth_m: np.ndarray | None = None   # (pop, S) metres into a buffered zone; None without airspace
    airspace_zone: np.ndarray | None = None      # (pop, S) index of that zone in PlanningProblem.airspace.zones


@dataclass(frozen=True)
class Details:
    time_s: np.ndarray
    length_m: np.ndarray
    violations: Violations
    samples: SampleViolations | None = None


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
        # The end points sit exactly there: their own quad bounds the terrain there.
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
        self.box = self._search_box()
        self.k = spec.planner.control_points
        self.lower = np.zeros(3 * self.k)
        self.upper = np.ones(3 * self.k)
        self.z_low_m = terrain.lowest_height_in(planner_window(spec, terrain))
        if self.z_low_m >= c.ceiling_amsl_m:
            raise SpecError(f"constraints.ceiling_amsl_m: {c.ceiling_amsl_m:g} m is below all terrain around the "
                            "mission")
        straight = float(np.hypot(*(self.landing_local[:2] - self.launch_local[:2])))
        self.n_samples, radius = sampling(straight, terrain.cell_size_m)
        # What the vehicle must clear is the conservative terrain under the path it flies. A straight leg
        # flies the curve: the curve must clear the quad maxima near it. A terrain-following vehicle flies the
        # terrain plus its AGL target: that AGL must cover the gap between the conservative and the bilinear
        # terrain nearby (the quad relief), as the conversion's proof will demand.
        self.follows_terrain = spec.output.frame == "terrain"
        self.envelope = (terrain.relief_envelope(radius) if self.follows_terrain else terrain.envelope(radius))
        self._basis = tr.bernstein_matrix(self.k + 1, np.linspace(0.0, 1.0, self.n_samples))
        self._fixed_time_s = (takeoff_time_s(c.takeoff_agl_m, v.climb_rate_mps)
                              + landing_time_s(c.takeoff_agl_m, v.descent_rate_mps, spec.output.autopilot))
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

    #: share of the first population seeded from the grid path around the zones (initial_points)
    seed_fraction = 0.1
    #: nodes of the coarse grid along the search box's longer side
    seed_grid_nodes = 80

    def initial_points(self, n: int, rng: np.random.Generator) -> np.ndarray | None:
        """Decision vectors to put into the first population (the optimizers' hook, optimizers/base.py), or
        None: without airspace none, so plans without zones are unchanged bit for bit.

        With airspace, ``seed_fraction`` of the population starts from the shortest path on a coarse grid
        over the search box around the buffered zones (every grid node whose column meets a zone grown by
        the buffer and one and a half grid steps is removed; Dijkstra on the 8-connected rest,
        scipy.sparse.csgraph), fitted by the Bezier curve's free control points in least squares (arc-length
        parameter), each control point raised by the clearance deficit of the samples it weighs most on
        until the curve clears the terrain (capped at the ceiling), the first exactly and the others jittered
        (2 % of the box). A random curve misses a zone only by chance, but the optimizers' uniform population
        is never the straight line: it holds curves on either side of a zone.

        Measured (``python benchmarks/airspace.py``, NICA, seeds 0-9, whole pipeline: missions emitted and
        their median flight time, seeded / not seeded): the shipped north_tehran_nofly spec 10/10 at 4,062 s /
        10/10 at 4,050 s (the same mission without zones: 4,067 s); its circle grown to 8 km 10/10 at 4,240 s
        / 9/10 at 4,276 s; a barrier across the route with a 6 km gap 10/10 at 4,830 s / 10/10 at 4,864 s.
        So the Bezier parameterisation finds the way round by itself while a zone is small next to the search
        box; the seeds matter where the zones leave little room (the one lost run behind the 8 km circle,
        about 1 % shorter missions behind it and the barrier) and cost nothing measurable elsewhere (the
        4,062 / 4,050 s difference is the spread between seeds): a tenth of the population is seeded."""
        if self.airspace is None or self.seed_fraction <= 0:
            return None
        path = self._grid_path()
        if path is None:
            return None
        u = self._fit_control_points(path)
        m = max(1, int(round(self.seed_fraction * n)))
        out = np.repeat(u[None, :], m, axis=0)
        out[1:] += rng.normal(0.0, 0.02, size=out[1:].shape)
        return np.clip(out, 0.0, 1.0)

    def _grid_path(self) -> np.ndarray | None:
        """The shortest 8-connected path (local x, y) from launch to landing on the coarse grid (see
        :meth:`initial_points`), or None when the zones leave no way round."""
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import dijkstra

        b = self.box
        step = max(b.x_max_m - b.x_min_m, b.y_max_m - b.y_min_m) / (self.seed_grid_nodes - 1)
        xs = np.arange(b.x_min_m, b.x_max_m + 0.5 * step, step)
        ys = np.arange(b.y_min_m, b.y_max_m + 0.5 * step, step)
        X, Y = np.meshgrid(xs, ys)
        free = ~self.airspace.blocked_xy(X, Y, 1.5 * step)
        ny, nx = X.shape
        ids = np.arange(X.size).reshape(ny, nx)
        rows, cols, w = [], [], []
        for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
            a = ids[max(0, -dy):ny - max(0, dy), max(0, -dx):nx - max(0, dx)]
            c = ids[max(0, dy):ny + min(0, dy) or None, max(0, dx):nx + min(0, dx) or None]
            ok = free.ravel()[a.ravel()] & free.ravel()[c.ravel()]
            rows.append(a.ravel()[ok])
            cols.append(c.ravel()[ok])
            w.append(np.full(int(ok.sum()), step * math.hypot(dx, dy)))
        graph = coo_matrix((np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))),
                           shape=(X.size, X.size)).tocsr()
        pos = np.column_stack([X.ravel(), Y.ravel()])

        def nearest_free(p):
            d = np.where(free.ravel(), np.hypot(*(pos - p[:2]).T), np.inf)
            return int(np.argmin(d))

        start, goal = nearest_free(self.launch_local), nearest_free(self.landing_local)
        dist, pred = dijkstra(graph, directed=False, indices=start, return_predecessors=True)
        if not math.isfinite(dist[goal]):
            return None
        chain = [goal]
        while chain[-1] != start:
            chain.append(int(pred[chain[-1]]))
        return np.vstack([self.launch_local[:2], pos[chain[::-1]], self.landing_local[:2]])

    def _fit_control_points(self, path: np.ndarray) -> np.ndarray:
        """Decision vector of the Bezier curve whose free control points fit ``path`` (least squares at the
        path's arc-length fractions), each raised until the curve clears the terrain by S_d."""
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
        return u.ravel()

    # ----- decoding ------------------------------------------------------------------------------------
    def control_points(self, U: np.ndarray) -> np.ndarray:
        """Decision vectors (pop, 3k) -> control points (pop, k + 2, 3), local metres, z AMSL."""
        U = np.asarray(U, dtype=np.float64).reshape(-1, self.k, 3)
        b = self.box
        inner = np.empty_like(U)
        inner[..., 0] = b.x_min_m + U[..., 0] * (b.x_max_m - b.x_min_m)
        inner[..., 1] = b.y_min_m + U[..., 1] * (b.y_max_m - b.y_min_m)
        inner[..., 2] = self.z_low_m + U[..., 2] * (self.ceiling_amsl_m - self.z_low_m)
        n = inner.shape[0]
        start = np.broadcast_to(self.launch_local, (n, 1, 3))
        end = np.broadcast_to(self.landing_local, (n, 1, 3))
        return np.concatenate([start, inner, end], axis=1)

    def trajectory(self, u: np.ndarray) -> tr.Trajectory:
        return tr.Trajectory.from_control_points(self.control_points(u[None, :])[0])

    # ----- cost ----------------------------------------------------------------------------------------
    def details(self, U: np.ndarray, *, per_sample: bool = False) -> Details:
        cp = self.control_points(U)
        pts = self._basis @ cp                                         # (pop, S, 3), eq. (15)
        seg_t = tr.segment_times_s(pts, self.spec.vehicle.cruise_speed_mps, self.spec.vehicle.climb_rate_mps,
                                   self.spec.vehicle.descent_rate_mps)
        time_s = seg_t.sum(axis=1) + self._fixed_time_s
        length = tr.arc_length(pts)
        terrain_top = self.envelope.at_local(pts[..., 0], pts[..., 1])   # (pop, S)
        if self.follows_terrain:
            terrain_top = terrain_top + self.terrain.height(pts[..., 0], pts[..., 1], exact=False)
        # The end points sit exactly at launch and landing: their own quad bounds them, not the dilation.
        terrain_top[:, 0], terrain_top[:, -1] = self._end_tops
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
        viol = Violations(clearance, turn, ceiling, outside, gradient, airspace_m=airspace)
        samples = SampleViolations(pts, np.where(off, np.nan, terrain_top), deficit, turn_excess, ceiling_excess,
                                   off, gradient_excess, depth, which) if per_sample else None
        return Details(time_s, length, viol, samples)

    def evaluate(self, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(mission time s, constraint violation)`` of each decision vector (the optimizers' protocol)."""
        d = self.details(U)
        return d.time_s, d.violations.total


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
    a, b = (np.array([float(c) for c in frame.local_from_latlon(*ll)]) for ll in (spec.mission.launch,
                                                                                 spec.mission.landing))
    margin = spec.mission.search_margin_m
    if margin is None:
        margin = max(0.5 * float(np.hypot(*(b[:2] - a[:2]))), 20.0 * frame.cell_size_m)
    box = LocalBox(min(a[0], b[0]) - margin, min(a[1], b[1]) - margin,
                   max(a[0], b[0]) + margin, max(a[1], b[1]) + margin)
    inset = frame.cell_size_m
    fp = frame.bounds_local
    box = box.intersect(LocalBox(fp.x_min_m + inset, fp.y_min_m + inset, fp.x_max_m - inset,
                                 fp.y_max_m - inset))
    if box.empty:
        raise TerrainError(f"{frame.path}: the DTM leaves no room to fly between launch and landing")
    return box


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
    a, b = (np.array([float(c) for c in frame.local_from_latlon(*ll)]) for ll in (spec.mission.launch,
                                                                                 spec.mission.landing))
    _, radius = sampling(float(np.hypot(*(b - a))), frame.cell_size_m)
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
