"""Why a plan is infeasible: where the planner's best curve breaks which constraint, and by how much.

The planner's cost folds each constraint into one number per curve (:class:`nica_mission.planner.Violations`:
for the clearance, max + mean deficit over the samples); a pilot needs the place. :func:`binding_constraints`
reads the per-sample excesses of the same evaluation (``PlanningProblem.details(U, per_sample=True)``) and
returns, for every constraint the curve breaks, its worst sample: position, distance along the curve, amount.
They are ordered by their weight in the planner's total violation (``Violations.total``), the first being the
one that binds most. Where the only samples short of S_d (or above the band's top) hang mostly on the launch or
landing point, the terrain rises (falls) there faster than a Bezier curve can leave (reach) its fixed end, and
the clearance (band) entry names the ``takeoff_agl_m`` that mends that very curve (its inner control points do
not depend on the takeoff altitude), checked against the ceiling, the band and the clearance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

#: weights of the constraints in ``Violations.total`` (planner.py), and their units
_WEIGHT = {"clearance_m": 1.0, "turn_deg": 10.0, "ceiling_m": 1.0, "outside": 1.0e4, "gradient_deg": 10.0,
           "airspace_m": 1.0, "max_agl_m": 1.0, "endurance_s": 1.0}
_NAME = {"clearance_m": "clearance", "turn_deg": "turn", "ceiling_m": "ceiling", "outside": "outside",
         "gradient_deg": "gradient", "airspace_m": "airspace", "max_agl_m": "max_agl", "endurance_s": "endurance"}


@dataclass(frozen=True)
class BindingConstraint:
    """The worst sample of one broken constraint of a curve.

    ``amount`` is how far the sample breaks the limit (metres below the clearance, above the ceiling or above
    the band's ``max_agl_m``, degrees beyond the turn or gradient limit, seconds of flight time beyond the
    endurance less its reserve; for ``outside`` the share of the samples off the DTM); for ``endurance`` the
    sample is where the curve's time runs out, and ``terrain_top_m`` holds, for ``max_agl``, the lowest terrain;
    ``dist_m`` the horizontal distance from the launch along the curve, ``length_m`` the curve's.
    """

    constraint: str          # "clearance", "turn", "ceiling", "outside", "gradient", "max_agl", "endurance"
    amount: float
    unit: str
    sample: int
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    dist_m: float
    length_m: float
    limit: float | None
    terrain_top_m: float | None = None
    zone: str | None = None       # airspace: the zone's description (nica_mission.airspace.Zone.describe)
    lower_bound_s: float | None = None     # endurance: the least time any curve through the stops takes
    #: clearance or band broken next to the launch or landing: the takeoff altitude that mends this very curve, and where
    takeoff_agl_m: float | None = None
    end: str | None = None

    def short(self) -> str:
        """A few words for a figure label (the numbers of :meth:`describe`)."""
        if self.constraint == "clearance":
            above = self.alt_amsl_m - self.terrain_top_m
            depth = f"{-above:.0f} m into the terrain" if above < 0 else f"{above:.0f} m above it"
            return f"clearance {self.amount:.0f} m short of S_d ({depth})"
        if self.constraint == "outside":
            return f"outside: {self.amount:.0%} off the DTM"
        if self.constraint == "airspace":
            return f"airspace: {self.amount:.0f} m into {self.zone.split(' (')[0]}"
        if self.constraint == "endurance":
            return f"endurance {self.amount:.0f} s over"
        return f"{self.constraint} {self.amount:.{1 if self.unit == 'deg' else 0}f} {self.unit} over"

    def describe(self) -> str:
        where = (f"at {self.lat_deg:.5f}, {self.lon_deg:.5f}, {self.dist_m / 1000:.1f} of "
                 f"{self.length_m / 1000:.1f} km along the path")
        if self.constraint == "clearance":
            above = self.alt_amsl_m - self.terrain_top_m
            depth = (f"{-above:.0f} m into the terrain" if above < 0 else f"{above:.0f} m above the terrain")
            text = (f"clearance: {self.amount:.0f} m short of S_d {self.limit:g} m ({depth}: curve at "
                    f"{self.alt_amsl_m:,.0f} m AMSL, terrain to clear {self.terrain_top_m:,.0f} m) {where}")
            if self.takeoff_agl_m is not None:
                text += (f"; the terrain rises faster next to the {self.end} than the curve can climb away "
                         f"from it: constraints.takeoff_agl_m {self.takeoff_agl_m:g} m lifts this curve clear")
            return text
        if self.constraint == "ceiling":
            return (f"ceiling: {self.amount:.0f} m above the ceiling {self.limit:,.0f} m AMSL "
                    f"(curve at {self.alt_amsl_m:,.0f} m) {where}")
        if self.constraint == "turn":
            return f"turn: {self.amount:.1f} deg beyond the {self.limit:g} deg turn limit {where}"
        if self.constraint == "airspace":
            return (f"airspace: {self.amount:.0f} m into {self.zone} with its buffer (curve at "
                    f"{self.alt_amsl_m:,.0f} m AMSL) {where}")
        if self.constraint == "gradient":
            return f"gradient: {self.amount:.1f} deg steeper than the vehicle can climb or descend {where}"
        if self.constraint == "max_agl":
            text = (f"max_agl: {self.amount:.0f} m above the band's max_agl_m {self.limit:g} m (curve at "
                    f"{self.alt_amsl_m:,.0f} m AMSL, lowest terrain {self.terrain_top_m:,.0f} m) {where}")
            if self.takeoff_agl_m is not None:
                text += (f"; the terrain falls faster next to the {self.end} than the curve can descend to it: "
                         f"constraints.takeoff_agl_m {self.takeoff_agl_m:g} m brings this curve into the band")
            return text
        if self.constraint == "endurance":
            text = (f"endurance: the curve's time is {self.amount:.0f} s beyond max_flight_time_s less the "
                    f"reserve ({self.limit:,.0f} s); the time runs out {where}")
            if self.lower_bound_s is not None and self.lower_bound_s > self.limit:
                text += f"; no path can do it: the straight lines between the stops alone take {self.lower_bound_s:,.0f} s"
            return text
        return f"outside: {self.amount:.0%} of the path off the DTM or over nodata, first {where}"


def binding_constraints(problem, u) -> list[BindingConstraint]:
    """Every constraint the curve ``u`` (decision vector) breaks, at its worst sample, most binding first."""
    d = problem.details(np.asarray(u, float)[None, :], per_sample=True)
    s = d.samples
    pts = s.points[0]
    dist = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(pts[:, :2], axis=0).T))))
    total = float(dist[-1])
    found = []

    def add(key, amount, unit, i, limit, top=None, zone=None):
        lat, lon = problem.terrain.latlon_from_local(pts[i, 0], pts[i, 1])
        found.append((_WEIGHT[key] * float(np.ravel(getattr(d.violations, key))[0]), BindingConstraint(
            _NAME[key], float(amount), unit, int(i), float(lat), float(lon), float(pts[i, 2]), float(dist[i]),
            total, limit, None if top is None or not math.isfinite(top) else float(top), zone)))

    deficit = s.clearance_deficit_m[0]
    if deficit.max() > 0:
        i = int(np.argmax(deficit))
        add("clearance_m", deficit[i], "m", i, problem.clearance_m, s.terrain_top_m[0, i])
    turn = s.turn_excess_deg[0]
    if turn.size and turn.max() > 0:
        add("turn_deg", turn.max(), "deg", int(np.argmax(turn)) + 1, problem.max_turn_deg)
    ceiling = s.ceiling_excess_m[0]
    if ceiling.max() > 0:
        add("ceiling_m", ceiling.max(), "m", int(np.argmax(ceiling)), problem.ceiling_amsl_m)
    off = s.outside[0]
    if off.any():
        add("outside", off.mean(), "", int(np.argmax(off)), None)
    grad = s.gradient_excess_deg[0]
    if grad.size and grad.max() > 0:
        i = int(np.argmax(grad))
        add("gradient_deg", grad[i], "deg", i + 1 if i + 1 < pts.shape[0] else i, None)
    if s.airspace_depth_m is not None and s.airspace_depth_m[0].max() > 0:
        i = int(np.argmax(s.airspace_depth_m[0]))
        lz = problem.airspace.zones[int(s.airspace_zone[0, i])]
        add("airspace_m", s.airspace_depth_m[0, i], "m", i, problem.airspace.airspace.buffer_m,
            zone=("the operating area " if lz.inclusion else "") + lz.zone.describe())
    agl = s.max_agl_excess_m[0]
    if agl.max() > 0:
        i = int(np.argmax(agl))
        add("max_agl_m", agl[i], "m", i, problem.max_agl_m, s.terrain_floor_m[0, i])
    takeoff = _takeoff_remedy(problem, s)
    if takeoff is not None:   # for the one constraint broken next to an end
        k = next(j for j, (_, b) in enumerate(found) if b.constraint in ("clearance", "max_agl"))
        b = found[k][1]
        found[k] = (found[k][0], replace(b, takeoff_agl_m=takeoff,
                                         end="launch" if 2 * b.sample < pts.shape[0] else "landing"))
    if problem.max_time_s is not None and d.violations.endurance_s[0] > 0:
        late = s.time_at_s[0] > problem.max_time_s
        add("endurance_s", d.violations.endurance_s[0], "s", int(np.argmax(late)) if late.any() else pts.shape[0] - 1,
            problem.max_time_s)
        found[-1] = (found[-1][0], replace(found[-1][1], lower_bound_s=problem.time_lower_bound_s()))
    return [b for _, b in sorted(found, key=lambda t: -t[0])]


def _takeoff_remedy(problem, s) -> float | None:
    """The whole metres of ``takeoff_agl_m`` that bring this very curve within the clearance and the band, when
    every sample that breaks either hangs mostly on the launch or landing point (Bernstein weight at least one
    half, ``PlanningProblem.end_weights``): there the terrain rises (falls) faster than a curve of the spec's
    control points can climb away from (descend to) its fixed end, since the inner points' pull grows from
    zero, and a higher (lower) takeoff is the remedy. A raise (short of S_d) or a lowering (above the band), not
    both; None elsewhere, or when the moved curve would break the ceiling, the band or the clearance instead."""
    w = problem.end_weights()
    short, high = s.clearance_deficit_m[0] > 0, s.max_agl_excess_m[0] > 0
    broken = short | high
    if short.any() == high.any() or w[broken].min() < 0.5:
        return None
    c = problem.spec.constraints
    if short.any():
        takeoff = math.ceil(c.takeoff_agl_m + float((s.clearance_deficit_m[0][short] / w[short]).max()) + 1e-6)
    else:
        takeoff = math.floor(c.takeoff_agl_m - float((s.max_agl_excess_m[0][high] / w[high]).max()) - 1e-6)
        if takeoff <= 0:
            return None
    z = s.points[0, :, 2] + w * (takeoff - c.takeoff_agl_m)
    top, floor = s.terrain_top_m[0], s.terrain_floor_m[0]
    if (z.max() > problem.ceiling_amsl_m
            or np.any(np.isfinite(top) & (z - top < problem.clearance_m - 1e-9))
            or (problem.max_agl_m is not None and np.any(np.isfinite(floor) & (z - floor > problem.max_agl_m)))):
        return None
    return float(takeoff)
