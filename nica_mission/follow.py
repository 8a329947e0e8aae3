"""Follow a given route: waypoints and altitudes with proven terrain clearance.

The horizontal path is the user's: every vertex of the route is a waypoint and every leg runs along a route
segment, straight in the DTM's pixel space (the line the flight model flies, and for the shipped
geographic DTMs the straight lat/lon line ArduPilot flies). What we choose is where to add waypoints along the
segments and the altitude of each, so that

* every flown leg clears the conservative terrain by at least S_d, proven by the one gate ``validate`` runs
  (:func:`nica_mission.flight.validate`, through the flight model :mod:`nica_mission.flight`);
* each leg's climb gradient is at most climb_rate / speed and its descent gradient at most descent_rate / speed
  (horizontal distance: the shorter of the WGS84 ellipsoid's and the local UTM frame's) -- but for a multirotor
  following the terrain, which slows its track to hold its vertical rates (flight/checks.py: gradients are a
  fixed wing's limits; the flight model times the slowing, flight/legs.py ``TerrainFollower``): its AGL target's
  ramps keep the gradients (steeper only where what it needs under the ceiling asks for it), the flown slopes
  are the terrain's;
* nothing flies above the ceiling;
* the mission fits in the items the autopilot stores (``max_items``, :data:`nica_mission.wire.TYPICAL_CAPACITY`),
  and a multirotor's has no leg shorter than :data:`~nica_mission.mission.MIN_LEG_M` that the proof can do
  without (ArduCopter nearly stops at a leg of a few metres);

and, among such missions, the mean excess altitude over S_d along the route is small first, the number of
waypoints second.

Method
------
1. **Nodes.** The route is cut into nodes at most 1/8 of a DTM cell apart (and at most half of ``max_leg_m``),
   on the 1e-7 degree grid MISSION_ITEM_INT can hold, so the positions checked are the positions emitted.
   Waypoints are chosen among the nodes.
2. **Required altitude R at each node**, such that any straight leg between nodes whose altitude is >= R at
   every node it passes is safe:

   * AMSL / relative frames (a straight 3-D leg): between two neighbouring nodes the leg is no lower than at
     both, and every point of it lies in the interval's bounding box (widened by the 1e-7 degree rounding). So
     R at node j = S_d + the highest quad (square between four cell centres) touched by the two intervals
     beside node j: then the exact proof (the leg's altitude against the quad under each point) holds.
   * terrain frame: the vehicle flies the terrain (bilinear, the model its terrain database holds) plus the
     AGL target interpolated along the leg, so what it flies over rough ground is the terrain's own shape. The
     AGL needed at a node is S_d plus the largest gap between the conservative terrain (quad maxima: it bounds
     both the bilinear and the nearest-cell reading) and a lower bound of the bilinear terrain over the two
     node intervals beside it (the lower node height less the quad relief times the interval, never below the
     quad minimum). R = terrain + that AGL.

   With ``keep_alt`` the route's own altitude profile is a floor: R = max(R, route altitude).
3. **Least gradient-feasible profile P** above R (for a multirotor in the terrain frame: of the AGL target, R
   less the ground held, and under the ceiling at most the highest gradient-feasible AGL under the room the
   walk allows, or R where even that is short of it, those nodes then free of the gradients in step 4; below,
   "profile" means that one's AGL for it): the pointwise lowest profile whose slope between nodes stays
   within [-descent gradient, +climb gradient]. It is a max-plus convolution of R with the asymmetric slope
   cone, computed exactly by one forward pass (how low can it be, coming down from earlier nodes) and one
   backward pass (how low, climbing to later ones), each a cumulative maximum in numpy. No profile above R
   with those slopes is lower anywhere, so P's mean excess is the floor of what any waypoint placement can
   reach under these requirements (``floor_mean_excess_m``). If P crosses the ceiling, the clearance cannot be met under it.
4. **Breakpoints.** Waypoints are placed greedily along a corridor [P, P + tolerance]: from a waypoint, the
   leg is stretched node by node while some straight line (AMSL) -- or some linear AGL ramp over the terrain
   (terrain frame) -- stays inside the corridor at every node passed (an interval of feasible slopes,
   intersected node after node, vectorised in chunks; values are interpolated in node index, which is the
   leg's own line parameter). It ends at the farthest node where that interval is non-empty, the chord
   gradient is within the limits over the shorter of the ellipsoid and local-frame (UTM) distance (validate
   measures the latter), the ceiling holds (terrain frame: the highest terrain under the leg plus the higher
   AGL, which bounds what the flight model flies) and no route vertex or ``max_leg_m`` is passed. In the terrain frame
   a fixed wing's climb is the terrain's slope plus the AGL ramp, so its leg must also keep every slope of the
   flown profile, differenced every half cell as ``validate`` does, within the limits (a binary search
   over the candidate ends); a multirotor's AGL ramps keep the chord limits (but at step 3's free nodes), so
   every leg's S-curve is flown at the cruise speed, not slowed by its vertical rate. Keeping a multirotor's
   flown slopes within the limits too, as before, made its AGL target mirror the terrain and took legs of
   about 9 m over rough ground, each slowed by its AGL change, on which the terrain offset's lag bound was
   below the referee's simulation (since mended: flight/legs.py ``_entry_states``; README, "Make your own
   route terrain-safe"). The end value is the lowest the slope interval allows (least excess), rounded
   up to the millimetre the item stores. The tolerance is the knob between the two objectives: the mean
   excess stays within the floor + tolerance, and the greedy takes the fewest waypoints it finds within it.
5. **Lift and proof.** The emitted legs are judged by the flight model as ``validate`` and the planner's
   conversion judge them (:func:`nica_mission.flight.legs.evaluate` of :meth:`~nica_mission.flight.legs.Legs.
   chain`): each leg's exact clearance over the conservative terrain and its highest altitude, flown in the
   frame (terrain frame: over the ground the vehicle holds, an ArduCopter below its target by its terrain
   offset's lag and above it by the overshoot, bounded per stretch of the emitted legs from the state each is
   entered with and at the pace their AGL ramps set). The requirements of step 2 are exact for straight legs;
   for ArduCopter's terrain following they take the lag of the route's nodes flown as one chain, which the
   emitted legs do not share (their stretches, entry states and speeds differ), so a leg may still fall
   short. Such a leg is *lifted*: R over the nodes it spans is raised to the altitude it flew there plus its
   deficit (and 1 cm), and steps 3-4 run again (P ramps the lift in and out within the gradients, as
   ``build_waypoints``' ``_lift`` ramps a lifted curve within the turn limit); a terrain-following leg over
   the ceiling (the overshoot) has the terrain the walk sees under it raised by its excess instead. R only
   rises, and where a leg fell short the next profile is at least what it flew plus its deficit; rounds
   repeat until no emitted leg falls short (measured: at most 2 rounds on the shipped routes at 15 m/s,
   climb 5, descent 3; 5 on franconia_to_washington without gradient limits; 4 over 40 random short
   routes; :data:`_MAX_LIFTS` bounds them). The mission sets the speeds all this assumed
   (DO_CHANGE_SPEED before the takeoff, as the planner's missions do), so the vehicle flies the pace the
   lag was proven at, not its parameters' defaults.
6. **Merge** (a multirotor): the waypoints ending legs shorter than :data:`~nica_mission.mission.MIN_LEG_M`
   are dropped wherever every emitted leg still passes what step 5 proved (:func:`_merge`, by the planner's
   conversion's batch merge :func:`~nica_mission.mission.merge_short_legs`), the route's vertices kept; over
   ``max_items``, again with twice the shortest leg asked until it fits. A mission (of any vehicle) still
   over ``max_items`` raises :class:`MissionError` naming the count. Then the emitted mission goes through
   :func:`nica_mission.flight.validate` with the route's limits and gradients checked: the items flown by
   the flight model, every leg's exact clearance over the conservative terrain, the ceiling and the flown
   gradients (but a multirotor's in the terrain frame). Any failure raises
   :class:`~nica_mission.errors.MissionError`: nothing unproven is returned.

Terrain frame caveats: its clearance holds over the terrain model the vehicle flies (assumed to be this DTM,
bilinear); ArduPilot's terrain database (100 m grid by default) smooths a finer DTM. Keeping a fixed wing's flown
slopes within the limits over rough ground takes many short legs (figures in the README). The AMSL frame
needs no trust in the vehicle's terrain data and few waypoints, which is why it is the default.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np

from .errors import MissionError, SpecError, TerrainError
from .wire import MAX_ITEMS, TYPICAL_CAPACITY, WireError
from .flight import legs as fl
from .flight.checks import TOLERANCE, Limits, validate
from .flight.model import decode_altitude, ground_grid_m as _ground_grid_m, terrain_follower
from .mavlink import (AUTOPILOT_CODES, FRAME_CODES, FRAME_NAMES, LANDINGS, LOITERS, MAV_CMD_DO_CHANGE_SPEED,
                      MAV_CMD_DO_JUMP, MAV_CMD_NAV_LAND, MAV_CMD_NAV_RETURN_TO_LAUNCH, MAV_CMD_NAV_TAKEOFF,
                      MAV_CMD_NAV_WAYPOINT, STILL, TAKEOFFS, UNSUPPORTED, check_frame, command_name)
from .mission import (LIFT_MARGIN_M, MIN_LEG_M, Mission, Waypoint, items_from_waypoints, merge_short_legs,
                      renumber)
from .terrain import Terrain

#: ``--speed``'s default: what ArduCopter 4.7 SITL's quad holds at 2-4 km AMSL (ANGLE_MAX 30 deg), and the
#: shipped specs' cruise speed. Asked for 15 m/s on tochal_ridge it held 11.8 (median), so the flight model
#: timed the mission 22.5 % short (AMSL frame; 12.9 % in the terrain frame) while it flew only 5 % (3 %)
#: faster than asked for 12, which it timed within 6.1 % (5.4 %): README, "Make your own route terrain-safe"
DEFAULT_SPEED_MPS = 12.0
NODE_CELLS = 0.125          # node spacing along the route, in DTM cells (max-norm of the pixel step)
EXCESS_SAMPLE_CELLS = 1 / 32  # sampling of the excess figures: fine enough that floor and result compare
#: added to every requirement: the vehicle's own deviation from the leg (flight/legs.py TRACKING_M, which the
#: proof takes off every leg), and a millimetre so float round-off never eats clearance
_SAFETY_M = fl.TRACKING_M + 0.001
#: the lowest (highest) held ground over ArduPilot's grid on a node interval is lowered (raised) by this: nodes
#: sit on the 1e-7 degree grid, up to ~1 cm off the line a leg through them flies, where the held ground (slopes
#: below 5 between 100 m grid points) differs
_GRID_SLACK_M = 0.05

#: rounds of step 5 before giving up (each lifts by the whole shortfall it measures, so few are needed:
#: measured, at most 2 on the shipped routes, 5 on franconia_to_washington without gradient limits)
_MAX_LIFTS = 12
_CLIMB_ROUNDING_M = 0.001   # item altitudes are rounded up to the mm: a leg may climb that much more
_GRADIENT_MARGIN = 1e-3     # relative: the profile's node-by-node distances vs the chords legs are checked on
_CEILING_SLACK_M = 0.01
_MERGE_M = 0.1              # route points closer than this are one point
_CHUNK = 64


@dataclass(frozen=True, eq=False)
class Profile:
    """The route's nodes and altitude profiles (metres; ``flown_m`` is the emitted mission's altitude AMSL)."""

    s_m: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    ground_m: np.ndarray         # bilinear terrain
    conservative_m: np.ndarray   # quad maximum at the node
    required_m: np.ndarray       # R
    lower_m: np.ndarray          # P
    flown_m: np.ndarray
    breakpoints: np.ndarray      # node indices of the waypoints


@dataclass(frozen=True, eq=False)
class FollowResult:
    mission: Mission
    waypoints: tuple[Waypoint, ...]
    figures: dict
    profile: Profile
    seconds: float = 0.0


def follow_route(route, terrain: Terrain, *, clearance_m: float, frame: str = "amsl",
                 autopilot: str = "ardupilot", vehicle_type: str = "multirotor", speed_mps: float = DEFAULT_SPEED_MPS,
                 climb_rate_mps: float = 5.0, descent_rate_mps: float = 3.0, ceiling_amsl_m: float | None = None,
                 max_leg_m: float | None = None, tolerance_m: float = 10.0, takeoff: bool = True,
                 land: bool = True, keep_alt: bool = False, name: str = "",
                 max_items: int | None = None) -> FollowResult:
    """Turn ``route`` (a :class:`~nica_mission.formats.route.Route`) into a proven-safe mission.

    See the module docstring for the method. Raises :class:`SpecError` for a bad option,
    :class:`TerrainError` for a route leaving the DTM, :class:`MissionError` when the clearance cannot be met
    under the ceiling (or PX4 with the terrain frame) or in ``max_items`` items (default: what the autopilot's
    common boards store, :data:`nica_mission.wire.TYPICAL_CAPACITY`).
    """
    t0 = time.perf_counter()
    _check_options(clearance_m=clearance_m, frame=frame, autopilot=autopilot, speed_mps=speed_mps,
                   climb_rate_mps=climb_rate_mps, descent_rate_mps=descent_rate_mps,
                   ceiling_amsl_m=ceiling_amsl_m, max_leg_m=max_leg_m, tolerance_m=tolerance_m, max_items=max_items)
    check_frame(autopilot, frame)
    g_up = climb_rate_mps / speed_mps
    g_down = descent_rate_mps / speed_mps
    ceiling = math.inf if ceiling_amsl_m is None else float(ceiling_amsl_m)
    source = getattr(route, "source", "route")

    nodes = _route_nodes(route, terrain, max_leg_m)
    where = _Where(source, nodes)
    ground = terrain.height_at_pixel(nodes.u, nodes.v)
    conservative = terrain.quad_max_at_pixel(nodes.u, nodes.v)
    walk_top = _interval_envelope(terrain, nodes)      # highest quad the intervals beside each node touch
    bad = ~(np.isfinite(ground) & np.isfinite(conservative) & np.isfinite(walk_top))
    if bad.any():
        raise TerrainError(f"{source}: the route leaves the DTM {terrain.path or '(in memory)'} "
                           f"{where.at(int(np.argmax(bad)))}")
    grid_m = _ground_grid_m(autopilot) if frame == "terrain" else None
    if grid_m:
        # ArduPilot holds its own terrain grid, not the DTM: the AGL each node needs over what it holds
        held = fl.followed_ground_m(terrain, grid_m, nodes.lat, nodes.lon)
        need, held_top = _terrain_frame_agl(terrain, nodes, held, clearance_m, grid_m=grid_m,
                                            follower=terrain_follower(autopilot, vehicle_type),
                                            speeds_mps=(speed_mps, climb_rate_mps, descent_rate_mps))
        bad = ~(np.isfinite(held) & np.isfinite(need))
        if bad.any():
            raise TerrainError(f"{source}: the vehicle's terrain grid ({grid_m:g} m) around the route leaves the "
                               f"DTM {terrain.path or '(in memory)'} {where.at(int(np.argmax(bad)))}")
        required, base = held + need, held
        # (the ceiling is over what the vehicle flies, the held ground + AGL + the overshoot, not the DTM's
        # quads: the highest held ground beside each node is the walk's estimate; step 5 proves the legs)
        walk_top = held_top
    elif frame == "terrain":
        required = ground + _terrain_frame_agl(terrain, nodes, ground, clearance_m)
        base = ground
    else:
        required = walk_top + clearance_m + _SAFETY_M
        base = np.zeros_like(ground)
    if keep_alt:
        required = np.maximum(required, _route_floor(route, nodes, ground) + _SAFETY_M)

    g_up_plan, g_down_plan = g_up * (1 - _GRADIENT_MARGIN), g_down * (1 - _GRADIENT_MARGIN)
    c_eff = ceiling - _CEILING_SLACK_M
    # A multirotor following the terrain slows to hold its vertical rates (flight/checks.py: gradients are a
    # fixed wing's): its profile is the AGL target's, within the gradients, not the flown one's (module doc)
    paced = frame == "terrain" and vehicle_type == "multirotor"
    profile_base = base if paced else np.zeros_like(base)   # the profile's slopes are limited over this
    slope_base = base - profile_base                        # and the legs' chord gradients over this
    chord_limits = (g_up_plan, g_down_plan)
    chords = _Legs(nodes, terrain, grid_m)
    follower = terrain_follower(autopilot, vehicle_type) if frame == "terrain" else None
    speeds = (speed_mps, climb_rate_mps, descent_rate_mps)
    # Step 5: what the emitted legs fell short of, lifted (AMSL floor over the nodes of a short leg; the
    # terrain under a leg over the ceiling raised by its excess), and the rounds it took.
    lifted = np.full(len(nodes.s), -np.inf)
    top_raise = np.zeros(len(nodes.s))
    def emit(idx, ell):
        """The mission of waypoints at nodes ``idx`` with values ``ell`` (AMSL, or AGL in the terrain frame),
        and its flown waypoints decoded from its items."""
        amsl = ell + base[idx]
        wps = tuple(Waypoint(float(nodes.lat[i]), float(nodes.lon[i]), float(a), float(a - ground[i]))
                    for i, a in zip(idx, amsl))
        if frame == "terrain":
            wps = tuple(replace(w, alt_agl_m=float(e)) for w, e in zip(wps, ell))
        home = (float(nodes.lat[0]), float(nodes.lon[0]), round(float(ground[0]), 3))
        landing = (float(nodes.lat[-1]), float(nodes.lon[-1]), float(ground[-1]))
        # (with the speeds the proof assumed, as the planner's missions: DO_CHANGE_SPEED before the takeoff;
        # without them the vehicle flies its parameters' defaults, and an ArduCopter's terrain offset lags
        # at another pace than the one proven)
        mission = items_from_waypoints(list(wps), frame=frame, autopilot=autopilot, vehicle_type=vehicle_type,
                                       home=home, landing=landing, cruise_speed_mps=speed_mps,
                                       climb_rate_mps=climb_rate_mps, descent_rate_mps=descent_rate_mps,
                                       hover_speed_mps=speed_mps if vehicle_type == "multirotor" else 5.0,
                                       name=name)
        mission = _takeoff_and_land(mission, takeoff=takeoff, land=land)
        if getattr(route, "mission", None) is not None:
            mission = carry_commands(mission, route, nodes, idx, speed_mps=speed_mps,
                                     climb_rate_mps=climb_rate_mps, descent_rate_mps=descent_rate_mps,
                                     takeoff=takeoff)
        return amsl, wps, mission, mission_waypoints(mission, terrain)

    for lifts in range(_MAX_LIFTS + 1):
        need = np.maximum(required, lifted)
        lower = profile_base + slope_limited_lower(nodes.s, need - profile_base, g_up_plan, g_down_plan,
                                                   climb_slack_m=_CLIMB_ROUNDING_M)
        if paced:
            # Under the ceiling: at most the highest profile within the gradients under the room the walk
            # allows (its estimate of a leg's highest point: the highest end over the highest terrain beside
            # it; less the items' mm rounding), and where even that is short of what it needs, steeper (a
            # vehicle that slows for its rates: the walk's legs touching those nodes are free of the gradients)
            t = walk_top + top_raise
            t = np.maximum(t, np.maximum(np.r_[t[1:], -np.inf], np.r_[-np.inf, t[:-1]]))
            room = -slope_limited_lower(nodes.s, -(c_eff - 2 * _CLIMB_ROUNDING_M - t), g_down_plan, g_up_plan)
            free = need - base > room
            lower = np.maximum(need, np.minimum(lower, room + base))
        if frame != "terrain" and lower.max() > c_eff:
            k = int(np.argmax(lower))
            raise MissionError(f"{source}: clearance {clearance_m:g} m cannot be met under the ceiling "
                               f"{ceiling:g} m AMSL: the route needs {lower[k]:.0f} m AMSL {where.at(k)}")
        lo = lower - base
        hi = np.minimum(lower + tolerance_m, c_eff) - base if frame != "terrain" else lo + tolerance_m
        idx, ell = _breakpoints(nodes, chords, lo, hi, slope_base, *chord_limits, max_leg_m,
                                terrain_frame=frame == "terrain" and not paced,
                                top=walk_top + top_raise if frame == "terrain" else None,
                                ceiling=c_eff, where=where, clearance_m=clearance_m, free=free if paced else None)
        if len(idx) > MAX_ITEMS:   # refused before the proof (half the work on a huge route); the writer checks the rest
            raise WireError(f"{source}: the route needs {len(idx):,} waypoints, more than the {MAX_ITEMS:,} items "
                            "MAVLink's MISSION_COUNT (a uint16) announces: simplify the route or split it")
        amsl, wps, mission, emitted = emit(idx, ell)
        # The emitted legs (decoded from the items) judged by the flight model, as validate and the planner's
        # conversion judge them (validate fixes the speeds at the limits': carried DO_CHANGE_SPEEDs do not
        # change them); a leg short of S_d is lifted by its deficit and one over the ceiling (terrain frame:
        # the offset's overshoot) lowered by its excess, over the nodes it spans, and the walk placed again,
        # until none is.
        if len(emitted[0]) != len(idx):   # (one positioned item per waypoint, always: else the proof says why)
            fig = None
            break
        fig = fl.evaluate(terrain, fl.Legs.chain(*emitted[:4], frame == "terrain", grid_m, follower, speeds))
        short = np.flatnonzero(fig.clearance_m < clearance_m)
        over = np.flatnonzero(fig.max_alt_m > c_eff) if frame == "terrain" else np.zeros(0, np.int64)
        if not short.size and not over.size or not np.all(np.isfinite(fig.clearance_m[short])):
            break   # (a leg off the DTM: the proof names it)
        if lifts == _MAX_LIFTS:
            k = int(short[0] if short.size else over[0])
            raise MissionError(
                f"{source}: the leg {where.at(int(idx[k]))} is still {clearance_m - fig.clearance_m[k]:.2f} m "
                f"short of the clearance {clearance_m:g} m after {lifts} lifts" if short.size else
                f"{source}: clearance {clearance_m:g} m cannot be met under the ceiling {ceiling:g} m AMSL "
                f"{where.at(int(idx[k]))}: the terrain offset's overshoot takes the leg there "
                f"{fig.max_alt_m[k] - ceiling:.1f} m over it")
        flown_now = _flown_at_nodes(idx, amsl, ell, base if grid_m else ground, frame)
        for k in short:
            a, b = idx[k], idx[k + 1]
            lifted[a:b + 1] = np.maximum(lifted[a:b + 1],
                                         flown_now[a:b + 1] + clearance_m - fig.clearance_m[k] + LIFT_MARGIN_M)
        for k in over:
            top_raise[idx[k]:idx[k + 1] + 1] += fig.max_alt_m[k] - c_eff + LIFT_MARGIN_M

    limit = TYPICAL_CAPACITY[autopilot][0] if max_items is None else int(max_items)
    min_leg_m = MIN_LEG_M
    while vehicle_type == "multirotor" and fig is not None and np.all(fig.clearance_m >= clearance_m):
        # Step 6: the legs too short for ArduCopter to fly at speed merged away where the proof allows; on a
        # mission still over the item limit, with twice the shortest leg asked, until it fits
        merged = _merge(nodes, chords, idx, emitted, terrain, frame, grid_m, follower, speeds, clearance_m,
                        c_eff if frame == "terrain" else ceiling + TOLERANCE.altitude_m,
                        g_up, g_down, agl_chords=paced, min_leg_m=min_leg_m)
        if len(merged) < len(idx):
            idx, ell = idx[merged], ell[merged]
            amsl, wps, mission, emitted = emit(idx, ell)
            fig = fl.evaluate(terrain, fl.Legs.chain(*emitted[:4], frame == "terrain", grid_m, follower, speeds))
        if len(mission.items) <= limit or min_leg_m > nodes.s[-1]:
            break
        min_leg_m *= 2.0
    if len(mission.items) > limit:
        raise MissionError(f"{source}: the mission needs {len(mission.items):,} items, more than the {limit:,} "
                           + (f"that {TYPICAL_CAPACITY[autopilot][1]} stores" if max_items is None else "of --max-items")
                           + ": split the route, raise --tolerance" + (" or use --frame amsl" if frame != "amsl" else "")
                           + (", or give --max-items for a board that stores more" if max_items is None else ""))
    figures = prove(mission, terrain, frame=frame, clearance_m=clearance_m, speed_mps=speed_mps,
                    climb_rate_mps=climb_rate_mps, descent_rate_mps=descent_rate_mps, ceiling_amsl_m=ceiling_amsl_m,
                    vehicle_type=vehicle_type, starts_in_flight=not takeoff, source=source, emitted=(emitted, fig),
                    check_gradients=not paced)
    required = need
    flown = _flown_at_nodes(idx, amsl, ell, base if grid_m else ground, frame)
    floor_excess = excess_along(terrain, nodes.lat, nodes.lon, lower, lower - ground, "amsl",
                                clearance_m)["mean_excess_m"]
    figures.update(floor_mean_excess_m=round(floor_excess, 2), lifts=lifts, route_points=len(nodes.vertex_index),
                   nodes=len(nodes.s), tolerance_m=tolerance_m, climb_gradient_limit=round(g_up, 4),
                   descent_gradient_limit=round(g_down, 4), frame=frame, autopilot=autopilot,
                   items=len(mission.items), ceiling_amsl_m=ceiling_amsl_m,
                   # (its flown gradients are the terrain's, which it slows for: not limited)
                   gradients_flown_slowly=paced)
    profile = Profile(nodes.s, nodes.lat, nodes.lon, ground, conservative, required, lower, flown, idx)
    mission = replace(mission, metadata={"waypoints": list(wps), "figures": figures})
    return FollowResult(mission, wps, figures, profile, seconds=time.perf_counter() - t0)


def _merge(nodes: _Nodes, chords: "_Legs", idx, emitted, terrain: Terrain, frame: str, grid_m, follower, speeds,
           clearance_m: float, ceiling_m: float, g_up: float, g_down: float, *, agl_chords: bool,
           min_leg_m: float = MIN_LEG_M) -> np.ndarray:
    """Step 6: the positions in ``idx`` of the waypoints left once those ending legs shorter than
    ``min_leg_m`` (:data:`~nica_mission.mission.MIN_LEG_M`) are merged away (:func:`~nica_mission.mission.merge_short_legs`,
    the conversion's merge) wherever every leg of the mission without them still passes what step 5 proved:
    the exact clearance and highest altitude of the flown legs (:func:`fl.evaluate`, the whole chain, so the
    terrain offset's state carried along it counts) and each leg's chord gradient (of the AGL target,
    ``agl_chords``, or of the altitude AMSL; a leg step 4 let be steeper may stay so), the route's vertices
    kept. The waypoints left keep their values: a merged leg interpolates between them."""
    lat, lon, amsl, agl, _ = emitted
    pos = {int(n): k for k, n in enumerate(idx)}
    value = agl if agl_chords else amsl
    follow = frame == "terrain"
    emitted_legs = set(zip((int(i) for i in idx[:-1]), (int(i) for i in idx[1:])))   # (steeper ones may stay)

    def failing(trial):
        k = np.fromiter((pos[int(n)] for n in trial), np.int64, len(trial))
        f = fl.evaluate(terrain, fl.Legs.chain(lat[k], lon[k], amsl[k], agl[k], follow, grid_m, follower, speeds))
        n = np.asarray(trial)
        _, _, geo = chords.geod.inv(nodes.lon[n[:-1]], nodes.lat[n[:-1]], nodes.lon[n[1:]], nodes.lat[n[1:]])
        h = np.minimum(np.asarray(geo, float), np.hypot(np.diff(nodes.x[n]), np.diff(nodes.y[n])))
        dz = np.diff(value[k])
        steep = (dz > g_up * h + TOLERANCE.altitude_m) | (-dz > g_down * h + TOLERANCE.altitude_m)
        steep &= np.fromiter(((int(a), int(b)) not in emitted_legs for a, b in zip(n[:-1], n[1:])), bool, len(dz))
        return np.flatnonzero((f.clearance_m < clearance_m) | (f.max_alt_m > ceiling_m) | steep)

    kept = merge_short_legs([int(i) for i in idx], nodes.s, set(int(v) for v in nodes.vertex_index), failing,
                            min_leg_m)
    return np.array([pos[n] for n in kept], np.int64)


# ----- options ----------------------------------------------------------------------------------------------
_FLAGS = {"clearance_m": "--clearance", "speed_mps": "--speed", "climb_rate_mps": "--climb-rate",
          "descent_rate_mps": "--descent-rate", "ceiling_amsl_m": "--ceiling"}


def _check_options(**kw) -> None:
    try:  # the one Limits type validates the limits, as for plan and validate
        Limits(**{k: kw[k] for k in _FLAGS})
    except SpecError as exc:
        name, _, rest = str(exc).partition(":")
        raise SpecError(f"{_FLAGS.get(name, name)}:{rest}") from None
    for name, flag in (("tolerance_m", "--tolerance"), ("max_leg_m", "--max-leg-m")):
        v = kw[name]
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)
                              or v <= 0):
            raise SpecError(f"{flag}: must be a positive number, got {v!r}")
    if kw["frame"] not in FRAME_CODES:
        raise SpecError(f"--frame: expected one of {', '.join(FRAME_CODES)}, got {kw['frame']!r}")
    if kw["autopilot"] not in AUTOPILOT_CODES:
        raise SpecError(f"--autopilot: expected one of {', '.join(AUTOPILOT_CODES)}, got {kw['autopilot']!r}")
    n = kw.get("max_items")
    if n is not None and (isinstance(n, bool) or not isinstance(n, int) or not 8 <= n <= MAX_ITEMS):
        raise SpecError(f"--max-items: must be a whole number of items from 8 to {MAX_ITEMS}, got {n!r}")
    if kw["max_leg_m"] is not None and kw["max_leg_m"] < 1.0:
        raise SpecError(f"--max-leg-m: must be at least 1 m, got {kw['max_leg_m']!r}")


# ----- nodes ------------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class _Nodes:
    lat: np.ndarray           # on the 1e-7 degree grid
    lon: np.ndarray
    u: np.ndarray             # pixel coordinates of the rounded positions
    v: np.ndarray
    s: np.ndarray             # distance along the route, metres (per step the shorter of ellipsoid and UTM)
    x: np.ndarray             # terrain's local frame (UTM), metres
    y: np.ndarray
    vertex_index: np.ndarray  # node index of each route vertex
    vertex_of: np.ndarray     # route point number (1-based, input order) of each vertex
    # per segment node (vertices repeated at both ends of their segments)
    seg_global: np.ndarray    # global node index
    seg_id: np.ndarray
    seg_k: np.ndarray         # index within the segment, 0..N
    seg_t: np.ndarray         # k / N
    seg_n: np.ndarray         # N of the segment
    seg_h: np.ndarray         # node spacing of the segment, cells
    seg_span: np.ndarray      # segment length, cells (max-norm)
    line_u0: np.ndarray       # segment line (ideal, through the rounded vertices) per segment node
    line_v0: np.ndarray
    line_du: np.ndarray
    line_dv: np.ndarray
    eps: float                # pixel slack for the 1e-7 degree grid


class _Where:
    """Names a node for error messages: distance along the route and position."""

    def __init__(self, source, nodes):
        self.source, self.nodes = source, nodes

    def at(self, k: int) -> str:
        n = self.nodes
        return f"at {n.s[k] / 1000:.2f} km along the route ({n.lat[k]:.6f}, {n.lon[k]:.6f})"


def _geod():
    from pyproj import Geod

    return Geod(ellps="WGS84")


def _e7(x):
    return np.round(np.asarray(x, float) * 1e7) / 1e7


def _route_nodes(route, terrain: Terrain, max_leg_m) -> _Nodes:
    geod = _geod()
    lat, lon = _e7(route.lat_deg), _e7(route.lon_deg)
    keep = [0]
    for i in range(1, len(lat)):
        d = geod.inv(lon[keep[-1]], lat[keep[-1]], lon[i], lat[i])[2]
        if d >= _MERGE_M:
            keep.append(i)
        elif i == len(lat) - 1 and len(keep) > 1:
            keep[-1] = i  # the route ends where the user said, not a few centimetres before
    if len(keep) < 2:
        from .errors import FormatError

        raise FormatError(f"{getattr(route, 'source', 'route')}: the route has fewer than 2 distinct points")
    keep = np.array(keep)
    # Every kept vertex is a waypoint (module doc), with the takeoff and the landing: past what MISSION_COUNT
    # announces no placement can help, so say it before the nodes and the proof (minutes on a 1e6-point line).
    if len(keep) + 2 > MAX_ITEMS:
        raise WireError(f"{getattr(route, 'source', 'route')}: the route has {len(keep):,} distinct points, each a "
                        f"waypoint: more than the {MAX_ITEMS:,} items MAVLink's MISSION_COUNT (a uint16) announces: "
                        "simplify the route or split it")
    vlat, vlon = lat[keep], lon[keep]
    vu, vv = (np.asarray(a, float) for a in terrain.pixel_from_latlon(vlat, vlon))
    _, _, seg_len = geod.inv(vlon[:-1], vlat[:-1], vlon[1:], vlat[1:])
    du, dv = np.diff(vu), np.diff(vv)
    span = np.maximum(np.abs(du), np.abs(dv))
    n = np.maximum(1, np.ceil(span / NODE_CELLS - 1e-9)).astype(np.int64)
    if max_leg_m is not None:
        n = np.maximum(n, np.ceil(np.asarray(seg_len) / (max_leg_m / 2.0)).astype(np.int64))
    n_seg = len(n)
    seg_id = np.repeat(np.arange(n_seg), n + 1)
    start = np.concatenate(([0], np.cumsum(n + 1)[:-1]))
    seg_k = np.arange(seg_id.size) - start[seg_id]
    seg_t = seg_k / n[seg_id]
    offset = np.concatenate(([0], np.cumsum(n)[:-1]))
    seg_global = offset[seg_id] + seg_k
    n_nodes = int(n.sum()) + 1

    # Positions: the pixel-space line through the vertices, mapped back to degrees and put on the 1e-7 grid.
    pu = vu[seg_id] + du[seg_id] * seg_t
    pv = vv[seg_id] + dv[seg_id] * seg_t
    glat = np.empty(n_nodes)
    glon = np.empty(n_nodes)
    plat, plon = _latlon_from_pixel(terrain, pu, pv)
    glat[seg_global], glon[seg_global] = _e7(plat), _e7(plon)
    vidx = np.concatenate(([0], np.cumsum(n)))
    glat[vidx], glon[vidx] = vlat, vlon
    gu, gv = (np.asarray(a, float) for a in terrain.pixel_from_latlon(glat, glon))
    _, _, step = geod.inv(glon[:-1], glat[:-1], glon[1:], glat[1:])
    gx, gy = (np.asarray(c, float) for c in terrain.local_from_latlon(glat, glon))
    step = np.minimum(np.asarray(step, float), np.hypot(np.diff(gx), np.diff(gy)))
    s = np.concatenate(([0.0], np.cumsum(step)))
    # 1e-7 degree is ~1.1 cm; nodes sit off the ideal line by at most that, legs between rounded waypoints too.
    eps = 0.01 + 0.03 / max(terrain.cell_size_m, 1e-6)
    return _Nodes(glat, glon, gu, gv, s, gx, gy, vidx, keep + 1, seg_global, seg_id, seg_k, seg_t, n[seg_id],
                  (span / n)[seg_id], span[seg_id], vu[seg_id], vv[seg_id], du[seg_id], dv[seg_id], eps)


def _latlon_from_pixel(terrain: Terrain, u, v):
    from pyproj import CRS, Transformer

    X, Y = terrain.transform @ (np.asarray(u, float) + 0.5, np.asarray(v, float) + 0.5)
    if terrain.crs.equals(CRS.from_epsg(4326)):
        return np.asarray(Y, float), np.asarray(X, float)
    lon, lat = Transformer.from_crs(terrain.crs, CRS.from_epsg(4326), always_xy=True).transform(X, Y)
    return np.asarray(lat, float), np.asarray(lon, float)


# ----- requirements -----------------------------------------------------------------------------------------
def _rect_lookup(terrain: Terrain, n: _Nodes, t_a, t_b, grid=None):
    """The 4 bounding-box corners (widened by eps) of line pieces [t_a, t_b] of each segment node's segment.

    Pieces at most ~0.7 cell long: the corners then reach every quad the box touches. Returns the 4 lookups.
    """
    ua, va = n.line_u0 + n.line_du * t_a, n.line_v0 + n.line_dv * t_a
    ub, vb = n.line_u0 + n.line_du * t_b, n.line_v0 + n.line_dv * t_b
    ulo, uhi = np.minimum(ua, ub) - n.eps, np.maximum(ua, ub) + n.eps
    vlo, vhi = np.minimum(va, vb) - n.eps, np.maximum(va, vb) + n.eps
    look = terrain.quad_max_at_pixel if grid is None else (lambda u, v: _lookup(grid, u, v))
    return [look(ulo, vlo), look(ulo, vhi), look(uhi, vlo), look(uhi, vhi)]


def _interval_envelope(terrain: Terrain, n: _Nodes) -> np.ndarray:
    """Per node: the highest quad touched by the two node intervals beside it (their bounding boxes, widened
    by the 1e-7 degree rounding). A leg that is at least this + S_d high at every node it passes is safe: between
    two nodes its altitude is no lower than at both, and every point there lies in the interval's box."""
    k = np.flatnonzero(n.seg_k < n.seg_n)
    sub = _subset(n, k)
    tops = np.maximum.reduce(_rect_lookup(terrain, sub, sub.seg_t, sub.seg_t + 1.0 / sub.seg_n))
    out = np.full(len(n.s), -np.inf)
    np.maximum.at(out, n.seg_global[k], tops)
    np.maximum.at(out, n.seg_global[k] + 1, tops)
    return out


def _terrain_frame_agl(terrain: Terrain, n: _Nodes, ground: np.ndarray, clearance_m: float, *,
                       grid_m: float | None = None, follower=None, speeds_mps=None):
    """Per node: AGL target keeping terrain + interpolated AGL >= conservative terrain + S_d on both sides.

    ``grid_m``: over the ground an ArduPilot vehicle holds (its terrain grid, ``ground`` at the nodes), whose
    lowest point on each interval is exact (:func:`fl.evaluate` of the interval flown at AGL 0, less
    :data:`_GRID_SLACK_M`); returns the AGL and the highest held ground beside each node (for the ceiling).
    With ``follower`` (ArduCopter) and ``speeds_mps`` that lowest point is where the vehicle flies, below the
    held ground by its terrain offset's lag (:func:`fl.terrain_lag_m`), the route's nodes flown as one chain
    at the cruise speed (the fastest the S-curve flies: the most the terrain can rise under it per second),
    and the highest held ground is raised by its overshoot over falling terrain
    (:func:`fl.terrain_offset_bounds_m`). That is a first estimate, not a bound for the emitted legs: their
    lag is bounded per stretch of *their* held ground, entered in *their* state and paced by their AGL ramps;
    step 5 (:func:`follow_route`) lifts what those add."""
    qmin = _quad_min_grid(terrain)
    interval = n.seg_k < n.seg_n  # the interval from this segment node to the next
    k = np.flatnonzero(interval)
    sub = _subset(n, k)
    t_b = sub.seg_t + 1.0 / sub.seg_n
    highs = _rect_lookup(terrain, sub, sub.seg_t, t_b)
    lows = _rect_lookup(terrain, sub, sub.seg_t, t_b, grid=qmin)
    tops = np.maximum.reduce(highs)
    q_low = np.minimum.reduce(lows)
    relief = np.maximum.reduce([h - lo for h, lo in zip(highs, lows)])
    a, b = n.seg_global[k], n.seg_global[k] + 1
    if grid_m:
        zero = np.zeros(k.size)
        fig_legs = fl.Legs(n.lat[a], n.lon[a], zero, n.lat[b], n.lon[b], zero, np.ones(k.size, bool), grid_m,
                           follower, None if speeds_mps is None else np.tile(speeds_mps, (k.size, 1)))
        fig = fl.evaluate(terrain, fig_legs)
        t_low = np.where(np.isfinite(fig.min_alt_m), fig.min_alt_m - _GRID_SLACK_M, np.nan)
        # the same for the overshoot over falling terrain, which the ceiling is proven at
        t_high = fig.max_alt_m + _GRID_SLACK_M
    else:
        g0, g1 = ground[a], ground[b]
        # Bilinear terrain changes by at most the quad relief per cell in each axis along the interval.
        t_low = np.maximum(np.minimum(g0, g1) - relief * (sub.seg_h + 2 * n.eps), q_low)
    need = clearance_m + _SAFETY_M + tops - t_low
    agl = np.full(len(n.s), -np.inf)
    np.maximum.at(agl, a, need)
    np.maximum.at(agl, b, need)
    if not grid_m:
        return agl
    top = np.full(len(n.s), -np.inf)
    np.maximum.at(top, a, t_high)
    np.maximum.at(top, b, t_high)
    return agl, top


def _subset(n: _Nodes, k) -> _Nodes:
    per = ("seg_global", "seg_id", "seg_k", "seg_t", "seg_n", "seg_h", "seg_span", "line_u0", "line_v0",
           "line_du", "line_dv")
    return replace(n, **{name: getattr(n, name)[k] for name in per})


def _quad_min_grid(terrain: Terrain) -> np.ndarray:
    p = np.pad(terrain.heights_m, 1, mode="edge")
    q = np.minimum(np.minimum(p[:-1, :-1], p[:-1, 1:]), np.minimum(p[1:, :-1], p[1:, 1:]))
    return np.where(np.isnan(q), -np.inf, q)


def _lookup(grid, u, v):
    """Value of the quad holding pixel-centre point (u, v), indexed as Terrain's quad maxima; NaN outside."""
    a = np.floor(np.asarray(v) + 1.0)
    b = np.floor(np.asarray(u) + 1.0)
    ok = (a >= 0) & (a < grid.shape[0]) & (b >= 0) & (b < grid.shape[1])
    return np.where(ok, grid[np.where(ok, a, 0).astype(np.intp), np.where(ok, b, 0).astype(np.intp)], np.nan)


def _route_floor(route, n: _Nodes, ground: np.ndarray) -> np.ndarray:
    """The route's own altitudes (AMSL), interpolated along it, for ``keep_alt``."""
    from .errors import FormatError

    ref = getattr(route, "alt_ref", None)
    if ref is None or route.alt_m is None:
        raise FormatError(f"{route.source}: --keep-alt: the route carries no altitudes (a KML clamped to the "
                          "ground, or positions without a third coordinate)")
    if ref == "mixed":
        raise FormatError(f"{route.source}: --keep-alt: the route mixes altitude references (AMSL, relative, "
                          "above ground); give one")
    # Route points merged away while building nodes: match the kept vertices by their input numbers.
    alt = np.asarray(route.alt_m, float)[n.vertex_of - 1]
    s_v = n.s[n.vertex_index]
    if ref == "agl":
        return ground + np.interp(n.s, s_v, alt)
    offset = float(route.home_amsl_m or 0.0) if ref == "relative" else 0.0
    return np.interp(n.s, s_v, alt) + offset


# ----- profile and breakpoints ------------------------------------------------------------------------------
def slope_limited_lower(s_m, required_m, climb_gradient: float, descent_gradient: float, *,
                        climb_slack_m: float = 0.0) -> np.ndarray:
    """The lowest profile >= ``required_m`` whose slope between samples is within the gradient limits.

    P_j = max_k (R_k - cone(s_j - s_k)) with cone = descent gradient * d after k, climb gradient * d before
    it. Forward: F_j = max_{k<=j} (R_k + D_k) - D_j, D the cumulative allowed descent; backward:
    P_j = max_{k>=j} (F_k - C_k) + C_j, C the cumulative allowed climb (less ``climb_slack_m`` per step).
    """
    s = np.asarray(s_m, float)
    r = np.asarray(required_m, float)
    ds = np.diff(s)
    down = np.concatenate(([0.0], np.cumsum(descent_gradient * ds)))
    up = np.concatenate(([0.0], np.cumsum(np.maximum(climb_gradient * ds - climb_slack_m, 0.0))))
    f = np.maximum.accumulate(r + down) - down
    return np.maximum.accumulate((f - up)[::-1])[::-1] + up


def _ceil_mm(x):
    return math.ceil(float(x) * 1000.0 - 1e-6) / 1000.0


class _Legs:
    """Chord figures of candidate legs from one node: the distances the gradient checks use."""

    def __init__(self, n: _Nodes, terrain: Terrain, ground_grid_m: float | None = None):
        self.n, self.terrain, self.geod = n, terrain, _geod()
        self.ground_grid_m = ground_grid_m
        self.half_cell_m = 0.5 * terrain.cell_size_m
        self._slopes: dict[tuple[int, int], tuple[float, float, float]] = {}   # step 5 places the walk again

    def chord_m(self, a: int, js) -> np.ndarray:
        """The shorter of the ellipsoid and local-frame (UTM) distances: ``validate`` measures the latter."""
        n = self.n
        _, _, g = self.geod.inv(np.full(len(js), n.lon[a]), np.full(len(js), n.lat[a]), n.lon[js], n.lat[js])
        return np.minimum(np.asarray(g, float), np.hypot(n.x[js] - n.x[a], n.y[js] - n.y[a]))

    def terrain_slopes(self, a: int, b: int):
        """Slopes of the bilinear terrain along a leg as the flight model differences them (every half cell,
        :func:`nica_mission.flight.legs.steepest_rise_fall_m`): ``(min, max, horizontal length)``."""
        got = self._slopes.get((a, b))
        if got is not None:   # the terrain's alone: the same for every placement of the walk
            return got
        n = self.n
        legs = fl.Legs(*(np.array([x]) for x in (n.lat[a], n.lon[a], 0.0, n.lat[b], n.lon[b], 0.0, True)),
                       self.ground_grid_m)
        h = fl.horizontal_lengths_m(self.terrain, legs)
        rise, fall = fl.steepest_rise_fall_m(self.terrain, legs, h)
        got = self._slopes[(a, b)] = float(-fall[0] / h[0]), float(rise[0] / h[0]), float(h[0])
        return got


def _breakpoints(n: _Nodes, legs: _Legs, lo, hi, base, g_up, g_down, max_leg_m, *, terrain_frame, top, ceiling,
                 where, clearance_m, free=None):
    """Greedy corridor walk (step 4). Returns node indices and the emitted values (AMSL or AGL) there.

    Values are interpolated linearly in node index between breakpoints: nodes are evenly spaced in pixel
    space along a segment and legs never span a route vertex, so this is exactly the leg's line parameter.
    """
    last = len(n.s) - 1
    mandatory = n.vertex_index
    a, la = 0, _ceil_mm(lo[0])
    idx, val = [0], [la]
    while a < last:
        stop = int(mandatory[np.searchsorted(mandatory, a, side="right")])
        if max_leg_m is not None:
            reach = int(np.searchsorted(n.s, n.s[a] + max_leg_m, side="right")) - 1
            stop = min(stop, max(reach, a + 1))
        cand_j, cand_lo, cand_hi = [], [], []
        c_lo, c_hi, t_max = -np.inf, np.inf, (top[a] if top is not None else 0.0)
        j0, size = a + 1, _CHUNK
        while j0 <= stop:
            j1 = min(stop, j0 + size - 1)
            js = np.arange(j0, j1 + 1)
            dq = (js - a).astype(float)
            cone_lo = np.maximum.accumulate(np.maximum((lo[js] - la) / dq, c_lo))
            cone_hi = np.minimum.accumulate(np.minimum((hi[js] - la) / dq, c_hi))
            h = legs.chord_m(a, js)
            dt = base[js] - base[a]
            # Change of the emitted value over the leg, so the chord stays within both gradient limits
            # (the climb limit less the millimetre the item's rounding may add).
            # (no limit on a leg touching a ``free`` node: a vehicle that slows for its rates, where the profile
            # it needs is steeper than they allow)
            unlimited = np.zeros(js.size, bool) if free is None else free[a] | np.logical_or.accumulate(free[js])
            d_lo = np.where(unlimited, cone_lo * dq, np.maximum(cone_lo * dq, -g_down * h - dt))
            d_hi = np.where(unlimited, cone_hi * dq,
                            np.minimum(cone_hi * dq, np.maximum(g_up * h - _CLIMB_ROUNDING_M, 0.0) - dt))
            ok = d_lo <= d_hi
            if top is not None:
                t_run = np.maximum.accumulate(np.maximum(top[js], t_max))
                ok &= t_run + np.maximum(la, la + d_lo + 0.001) <= ceiling
                t_max = t_run[-1]
            open_ = cone_lo <= cone_hi
            shut = int(np.argmin(open_)) if not open_.all() else len(js)
            keep = np.flatnonzero(ok[:shut])
            cand_j.append(js[keep])
            cand_lo.append(d_lo[keep])
            cand_hi.append(d_hi[keep])
            if shut < len(js):
                break
            c_lo, c_hi = cone_lo[-1], cone_hi[-1]
            j0, size = j1 + 1, size * 2
        cand_j, cand_lo, cand_hi = (np.concatenate(c) for c in (cand_j, cand_lo, cand_hi))
        pick = None
        if cand_j.size and not terrain_frame:
            pick = int(cand_j[-1]), float(cand_lo[-1])
        elif cand_j.size:
            pick = _farthest_flyable(legs, a, cand_j, cand_lo, cand_hi, g_up, g_down)
        if pick is None:
            steep = free is not None and (free[a] or free[a + 1])
            pick = _single_step(n, legs, a, la, lo, base, *((math.inf,) * 2 if steep else (g_up, g_down)), top,
                                ceiling, where, clearance_m)
        b, change = pick
        lb = _ceil_mm(la + change)
        idx.append(b)
        val.append(lb)
        a, la = b, lb
    return np.array(idx), np.array(val)


def _flyable(legs: _Legs, a, b, d_lo, d_hi, g_up, g_down):
    """AGL change over a terrain-following leg keeping every flown slope within the limits, or None."""
    fd_min, fd_max, h = legs.terrain_slopes(a, b)
    lo = max(d_lo, h * (-g_down - fd_min))
    hi = min(d_hi, h * (g_up - fd_max) - _CLIMB_ROUNDING_M)
    return lo if lo <= hi else None


def _farthest_flyable(legs: _Legs, a, cand_j, cand_lo, cand_hi, g_up, g_down):
    """The farthest candidate whose flown profile (terrain + AGL ramp) keeps the gradients at every slope.

    Longer legs meet more varied terrain, so flyability mostly shrinks with length: a binary search from
    the farthest candidate. None if no candidate is flyable (the caller then steps one node: a node interval
    is shorter than half a cell, so its flown slope is its chord).
    """
    k = len(cand_j) - 1
    change = _flyable(legs, a, int(cand_j[k]), cand_lo[k], cand_hi[k], g_up, g_down)
    if change is not None:
        return int(cand_j[k]), change
    good, good_change, bad = None, None, k
    lo_k = 0
    while lo_k < bad:
        mid = (lo_k + bad) // 2
        c = _flyable(legs, a, int(cand_j[mid]), cand_lo[mid], cand_hi[mid], g_up, g_down)
        if c is None:
            bad = mid
        else:
            good, good_change, lo_k = mid, c, mid + 1
    if good is None:
        return None
    return int(cand_j[good]), good_change


def _single_step(n, legs, a, la, lo, base, g_up, g_down, top, ceiling, where, clearance_m):
    """One node forward ignoring the corridor's upper edge (round-off at its rim); raises if even that fails."""
    b = a + 1
    h = float(legs.chord_m(a, np.array([b]))[0])
    dt = base[b] - base[a]
    d_lo = max(lo[b] - la, -g_down * h - dt)
    d_hi = max(g_up * h - _CLIMB_ROUNDING_M, 0.0) - dt
    feasible = d_lo <= d_hi + 1e-9
    if top is not None:
        feasible &= max(top[a], top[b]) + max(la, la + d_lo + 0.001) <= ceiling
    if not feasible:
        raise MissionError(f"{where.source}: clearance {clearance_m:g} m cannot be met under the ceiling "
                           f"{ceiling + _CEILING_SLACK_M:g} m AMSL {where.at(b)}")
    return b, d_lo


def _flown_at_nodes(idx, amsl, ell, ground, frame):
    q = np.arange(len(ground))
    if frame == "terrain":
        return ground + np.interp(q, idx, ell)
    return np.interp(q, idx, amsl)


# ----- mission items ----------------------------------------------------------------------------------------
def carry_commands(mission: Mission, route, nodes: _Nodes, idx, *, speed_mps: float, climb_rate_mps: float,
                   descent_rate_mps: float, takeoff: bool) -> Mission:
    """Put the route's own mission commands back into the followed mission (``follow`` on a mission file).

    Every route vertex is a waypoint of the followed mission (the breakpoints always hold them), so an item of
    the source mission has a place: a waypoint or loiter keeps its command and parameters 1-4 (hold time,
    acceptance radius, loiter time and radius) at the altitude ``follow`` proved; a command that does not move
    the vehicle (camera, gimbal, yaw, servo, DO_CHANGE_SPEED, DO_JUMP, ...) follows the waypoint of the last
    positioned item before it, as in the source; DO_JUMP targets are renumbered. What the proof cannot hold
    is refused naming the item: RTL (flown at the autopilot's RTL altitude), a landing before the end, a
    speed or rate the proof did not assume, and commands the flight model cannot follow.
    """
    src = route.mission
    where = getattr(route, "source", "route")
    orig = src.mission_items
    vertex_point = {int(p) - 1: int(n) for p, n in zip(nodes.vertex_of, nodes.vertex_index)}
    node_wp = {int(n): k for k, n in enumerate(idx)}
    # route point -> waypoint index; a point merged into its predecessor (< 0.1 m) takes that one's
    point_wp, last = {}, 0
    for p in range(len(route.vertex_items)):
        if p in vertex_point:
            last = node_wp[vertex_point[p]]
        point_wp[p] = last
    item_point = {k: p for p, k in enumerate(route.vertex_items) if k >= 0}

    def refuse(it, why):
        raise MissionError(f"{where}: item seq {it.seq}: {why}")

    replaced, after = {}, {}
    cur = -1                      # before the first waypoint (the takeoff): right after home
    last_positioned = max(item_point) if item_point else -1
    for k, it in enumerate(orig):
        name = command_name(it.command) or str(it.command)
        if k in item_point:
            cur = point_wp[item_point[k]]
            if it.command in LANDINGS and k != last_positioned:
                refuse(it, f"{name} before the end of the mission: follow flies one route from takeoff to landing")
            if it.command in (MAV_CMD_NAV_WAYPOINT, *LOITERS) and (cur > 0 or not takeoff):
                replaced[cur] = it
            continue
        if it.command in TAKEOFFS or it.command in LANDINGS:
            continue               # a takeoff or landing "here": follow's own takeoff and landing stand for it
        if it.command == MAV_CMD_NAV_RETURN_TO_LAUNCH:
            refuse(it, "NAV_RETURN_TO_LAUNCH flies home at the autopilot's RTL altitude, which follow cannot "
                       "prove: end the mission with a landing (follow lands at the route's end by default)")
        if it.command == MAV_CMD_DO_CHANGE_SPEED:
            kind, value = int(it.param1), float(it.param2)
            limit = {0: (speed_mps, "--speed", True), 1: (speed_mps, "--speed", True),
                     2: (climb_rate_mps, "--climb-rate", False), 3: (descent_rate_mps, "--descent-rate", False)}
            if value > 0 and kind in limit:
                planned, flag, faster_bad = limit[kind]
                if (value > planned) if faster_bad else (value < planned):
                    refuse(it, f"DO_CHANGE_SPEED {value:g} m/s (type {kind}): follow proves the gradients at "
                               f"{flag} {planned:g} m/s; give {flag} {value:g}")
        elif it.command != MAV_CMD_DO_JUMP and it.command not in STILL:
            refuse(it, f"{name} is not a command follow can keep: "
                       + (UNSUPPORTED.get(it.command) or "its effect on the flight path is not modelled"))
        after.setdefault(cur, []).append(it)

    items = list(mission.items)
    # the first positioned item (after the home item and the speed items): the takeoff, or the first waypoint
    first = next(k for k, it in enumerate(items) if it.command in (MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_WAYPOINT)
                 and (k > 0 or not mission.has_home_item))
    wp_items = items[first:first + len(idx)]
    tail = items[first + len(idx):]
    out = items[:first]
    new_seq = {}
    for it in after.get(-1, []):
        new_seq[it.seq] = len(out)
        out.append(it)
    wp_at = {}
    for k, wp in enumerate(wp_items):
        wp_at[k] = len(out)
        o = replaced.get(k)
        if o is not None:
            new_seq[o.seq] = len(out)
            wp = replace(wp, command=o.command, param1=o.param1, param2=o.param2, param3=o.param3, param4=o.param4,
                         autocontinue=o.autocontinue)
        out.append(wp)
        for it in after.get(k, []):
            new_seq[it.seq] = len(out)
            out.append(it)
    for p, k in enumerate(route.vertex_items):
        if k >= 0:
            new_seq.setdefault(orig[k].seq, wp_at[point_wp[p]])
    out += tail
    fixed = []
    for it in out:
        if it.command == MAV_CMD_DO_JUMP and it.seq in new_seq:
            target = int(it.param1)
            if target not in new_seq:
                following = [s for s in new_seq if s >= target]
                if not following:
                    refuse(it, f"DO_JUMP to seq {target}, which the mission does not have")
                target = min(following)
            it = replace(it, param1=float(new_seq[target]))
        fixed.append(it)
    back = {new: old for old, new in new_seq.items()}
    return replace(mission, items=renumber(fixed), fence=src.fence, rally=src.rally,
                   metadata={**mission.metadata, "source_seq": back})


def _takeoff_and_land(mission: Mission, *, takeoff: bool, land: bool) -> Mission:
    items = list(mission.items)
    if not land:
        items = [it for it in items if it.command != MAV_CMD_NAV_LAND]
    if not takeoff:
        items = [replace(it, command=MAV_CMD_NAV_WAYPOINT, param1=0.0) if it.command == MAV_CMD_NAV_TAKEOFF
                 else it for it in items]
    return replace(mission, items=renumber(items))


def mission_waypoints(mission: Mission, terrain: Terrain):
    """The flown waypoints of a mission, decoded from its items: (lat, lon, alt_amsl, alt_agl, frame).

    The home placeholder and NAV_LAND are not flown legs (the landing is a vertical descent at the last
    waypoint for missions made here).
    """
    items = [it for it in mission.mission_items
             if it.command in (MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_WAYPOINT) or it.command in LOITERS]
    frames = {it.frame for it in items}
    if len(frames) != 1 or frames.pop() not in FRAME_NAMES:
        raise MissionError("the mission mixes altitude frames or uses one nica-mission does not model")
    frame = FRAME_NAMES[items[0].frame]
    lat = np.array([it.x / 1e7 for it in items])
    lon = np.array([it.y / 1e7 for it in items])
    ground = np.asarray(terrain.height_at_latlon(lat, lon), float)
    alt = [decode_altitude(frame, it.z, g, mission.home[2]) for it, g in zip(items, ground)]
    amsl, agl = (np.array(c, float) for c in zip(*alt))
    return lat, lon, amsl, agl, frame


def _source_seq(mission: Mission, seq: int) -> int:
    """The seq in the source mission of a carried item (carry_commands records them), else ``seq``."""
    return mission.metadata.get("source_seq", {}).get(seq, seq)


def prove(mission: Mission, terrain: Terrain, *, frame: str, clearance_m: float, speed_mps: float,
          climb_rate_mps: float, descent_rate_mps: float, ceiling_amsl_m: float | None, vehicle_type: str,
          starts_in_flight: bool = False, source: str = "the route", emitted=None,
          check_gradients: bool = True) -> dict:
    """The emitted mission through the one gate (:func:`nica_mission.flight.validate`, gradients checked at
    the route's rates); its figures, or :class:`MissionError` naming the failure. ``emitted``: its
    :func:`mission_waypoints` and their :func:`~nica_mission.flight.legs.evaluate`, when already at hand."""
    limits = Limits(clearance_m=clearance_m, ceiling_amsl_m=ceiling_amsl_m, climb_rate_mps=climb_rate_mps,
                    descent_rate_mps=descent_rate_mps, speed_mps=speed_mps, vehicle_type=vehicle_type,
                    check_gradients=check_gradients)
    report = validate(mission, terrain, limits, starts_in_flight=starts_in_flight)
    jump_legs = {(src.seq, dst.seq): jseq for src, dst, _, jseq in report.flown.jumps if dst is not None}
    loiter_seqs = {lo.point.seq: lo.radius_m for lo in report.flown.loiters}
    circles = [v for v in report.violations if v.leg is None and v.seq in loiter_seqs and "loiter circle" in v.message]
    if circles:
        v = circles[0]
        raise MissionError(f"{source}: item seq {_source_seq(mission, v.seq)}: the loiter circle (radius "
                           f"{loiter_seqs[v.seq]:g} m) is not on the route and fails the proof ({v.describe()}): "
                           "follow raises the route's altitudes, not a circle around it: lower the loiter's radius or remove it")
    off_route = [v for v in report.violations if v.leg in jump_legs]
    if off_route:
        v = off_route[0]
        raise MissionError(f"{source}: item seq {_source_seq(mission, jump_legs[v.leg])}: the DO_JUMP flies the leg "
                           f"{v.leg[0]}->{v.leg[1]}, which is not on the route and fails the proof "
                           f"({v.describe()}): follow cannot keep this jump; remove it or add its leg to the route")
    grounded = {(a.seq, b.seq) for path in report.flown.paths for a, b in zip(path[:-1], path[1:])
                if a.role == "ground" or b.role == "touchdown"}
    ends = [v for v in report.violations if v.leg in grounded]
    if ends:   # a fixed wing's climb-out or glide (flight/model.py): follow keeps the route, it cannot reshape them
        v = ends[0]
        raise MissionError(f"{source}: {v.describe()}: a fixed wing climbs out from home towards its first "
                           "waypoint and glides to NAV_LAND from its last one, which follow does not reshape: "
                           "give the route an approach the glide can fly, or use --no-takeoff / --no-land")
    if not report.ok:
        raise MissionError("the built mission fails its own proof (" + "; ".join(v.describe() for v in
                                                                                report.violations[:3])
                           + "): nothing written; please report this as a bug")
    (lat, lon, amsl, agl, decoded), evaluated = emitted or (mission_waypoints(mission, terrain), None)
    if decoded != frame:
        raise MissionError(f"the mission flies in the {decoded} frame, not {frame}")
    fig = leg_figures(terrain, lat, lon, amsl, agl, frame, clearance_m,
                      ground_grid_m=_ground_grid_m(mission.autopilot) if frame == "terrain" else None,
                      follower=terrain_follower(mission.autopilot, vehicle_type) if frame == "terrain" else None,
                      speeds_mps=(speed_mps, climb_rate_mps, descent_rate_mps), evaluated=evaluated)
    fig["min_clearance_m"] = float(report.min_clearance_m)
    fig["flight_time_s"] = None if report.flight_time_s is None else round(report.flight_time_s, 1)
    return fig


def leg_figures(terrain: Terrain, lat, lon, amsl, agl, frame: str, clearance_m: float, *,
                sample_cells: float = EXCESS_SAMPLE_CELLS, ground_grid_m: float | None = None, follower=None,
                speeds_mps=None, evaluated=None) -> dict:
    """Figures of any waypoint sequence flown in ``frame`` over ``terrain`` (also used for baselines), all from
    the flight model: the exact clearance of each leg (:func:`nica_mission.flight.legs.evaluate`; ``evaluated``:
    its result for these legs, when at hand), the mean and extreme excess over S_d of the sampled flown path,
    and each leg's steepest climb and descent (``follower``, ``speeds_mps``: an ArduCopter's terrain-frame legs
    at the altitude it holds, :class:`fl.Legs`)."""
    legs = fl.Legs.chain(lat, lon, amsl, agl, frame == "terrain", ground_grid_m, follower, speeds_mps)
    fig = fl.evaluate(terrain, legs) if evaluated is None else evaluated
    ex = excess_along(terrain, lat, lon, amsl, agl, frame, clearance_m, sample_cells=sample_cells,
                      ground_grid_m=ground_grid_m, follower=follower, speeds_mps=speeds_mps)
    dist = ex.pop("dist")
    h = fl.horizontal_lengths_m(terrain, legs)
    rise, fall = fl.steepest_rise_fall_m(terrain, legs, h)
    with np.errstate(divide="ignore", invalid="ignore"):
        climb, descent = np.where(h > 0, rise / h, 0.0), np.where(h > 0, fall / h, 0.0)
    return {
        "waypoints": int(len(lat)),
        "legs": int(len(dist)),
        "length_m": round(float(dist.sum()), 1),
        "min_clearance_m": float(fig.min_clearance_m),
        "legs_below_clearance": int(np.sum(fig.clearance_m < clearance_m)),
        **ex,
        "max_climb_gradient": float(max(climb.max(initial=0.0), 0.0)),
        "max_descent_gradient": float(max(descent.max(initial=0.0), 0.0)),
        "max_alt_amsl_m": float(np.nanmax(fig.max_alt_m)),
        "max_leg_m": round(float(dist.max()), 1),
        # (ArduCopter nearly stops at a leg of a few metres: mission.MIN_LEG_M)
        "min_leg_m": round(float(dist.min()), 1), "median_leg_m": round(float(np.median(dist)), 1),
        "clearance_m": clearance_m,
    }


def excess_along(terrain: Terrain, lat, lon, amsl, agl, frame: str, clearance_m: float, *,
                 sample_cells: float = EXCESS_SAMPLE_CELLS, ground_grid_m: float | None = None, follower=None,
                 speeds_mps=None) -> dict:
    """Flown altitude minus the conservative terrain (quad maximum) minus S_d, sampled every ``sample_cells``
    cells along the legs as flown (:func:`nica_mission.flight.legs.sample`) and averaged over distance."""
    legs = fl.Legs.chain(lat, lon, amsl, agl, frame == "terrain", ground_grid_m, follower, speeds_mps)
    s = fl.sample(terrain, legs, step_cells=sample_cells)
    excess = s.alt_m - s.top_m - clearance_m
    same = s.leg[1:] == s.leg[:-1]
    pair = (excess[1:] + excess[:-1]) / 2.0
    w = np.where(same, np.diff(s.dist_m), 0.0)
    dist = s.leg_length_m
    length = float(dist.sum())
    mean = float(np.sum(pair * w) / length) if length > 0 else float(np.nanmean(excess))
    return {"mean_excess_m": round(mean, 2), "max_excess_m": round(float(np.nanmax(excess)), 2),
            "min_point_excess_m": float(np.nanmin(excess)), "dist": dist}
