"""How a vehicle flies a mission: items + home + terrain -> the flown path. The one model of it.

:func:`fly` walks the items as the autopilot flies them (rules per autopilot in :mod:`nica_mission.mavlink`)
and returns a :class:`FlownPath`: polylines of :class:`FlownPoint` whose legs are flown as
:mod:`nica_mission.flight.legs` describes (straight, or terrain-following), plus the landings, the jumps, the
loiter circles, the speeds in force and what the walk found wrong on the way (item-level problems).

* The vehicle starts on the ground at the plan's home. ``NAV_TAKEOFF`` (or ``NAV_VTOL_TAKEOFF``) climbs
  vertically there to the takeoff altitude; ArduPilot ignores the takeoff's latitude and longitude, PX4 (and a
  generic autopilot) then flies level to them. A mission whose first navigation item is not a takeoff climbs
  vertically at home to that item's altitude, and for ArduCopter it is a problem: Copter refuses to start AUTO
  on the ground without one ("Missing Takeoff Cmd").
* Every leg is flown under the frame of the item it flies *to* (ArduPilot converts the leg's origin into the
  destination's frame). Relative altitudes are above the plan's home altitude (``plannedHomePosition``).
* ArduCopter reads a waypoint or loiter altitude of 0 as "hold the current altitude", expressed in the item's
  own frame (mode_auto.cpp: ``cmd.content.location.alt == 0``).
* ``NAV_LAND`` / ``NAV_VTOL_LAND`` fly level at the current altitude to the landing point (lat = lon = 0: land
  here), then descend vertically (Copter's and PX4's behaviour).
* A fixed wing flies ``NAV_TAKEOFF`` as ArduPlane does (ArduPlane/commands_logic.cpp ``do_takeoff`` /
  ``verify_takeoff``): from the ground at home it climbs straight ahead, on the course it was pointed along
  (taken as the bearing to the next positioned item: the plane is launched towards its first waypoint),
  ignoring the item's latitude and longitude, until the takeoff altitude; the climb is at the takeoff
  item's minimum pitch (param1; ArduPlane's 4 degrees when 0), no steeper than the climb rate allows at the
  speed (TECS's TECS_CLMB_MAX), :func:`climb_out_gradient`. It lands (``NAV_LAND``) on the glide slope
  ArduPlane's AP_Landing flies (``setup_landing_glide_slope``): the straight line from the previous waypoint to
  the landing point on the ground (the flare, LAND_FLARE_ALT, a few metres above the ground, is not
  modelled). Both are flown legs: roles ``"ground"`` (the climb-out's start) and ``"touchdown"`` (the glide's
  end) in :attr:`FlownPath.paths`, checked by :mod:`nica_mission.flight.checks` as legs that meet the ground.
* Loiters with a radius are a circle around the item (checked by :mod:`nica_mission.flight.checks` over the
  whole disc). ``DO_JUMP`` adds the leg from the jump back to its target; ``DO_CHANGE_SPEED`` sets the
  horizontal speed (types 0/1), the climb rate (2) or the descent rate (3) of the following legs, as
  ArduCopter's mode_auto honours them (PX4 takes every type as the horizontal speed). Commands that do not move the vehicle are skipped; commands that move
  it in ways this model cannot follow are problems of kind ``unsupported``: a gate must not pass what it did not
  check. A command number MAVLink does not define is a bad input.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from .. import ap_terrain as ap
from .. import mavlink as mv
from ..errors import FormatError
from ..terrain import Terrain
from .legs import ARDUCOPTER_TERRAIN, Legs, TerrainFollower

#: positioned commands whose altitude is flown (a landing flies at the current altitude, whatever z says)
POSITIONED_NEEDS_ALT = mv.POSITIONED - mv.LANDINGS - {mv.MAV_CMD_NAV_PAYLOAD_PLACE}
#: ArduPlane's default loiter radius (WP_LOITER_RAD) when an item leaves the radius at 0
PLANE_LOITER_RADIUS_M = 60.0


@dataclass(frozen=True)
class FlownPoint:
    """A point of the flown path: the vehicle is here at ``alt_amsl_m`` (``alt_agl_m`` above the bilinear DTM;
    in the terrain frame above the ground the vehicle holds, :func:`ground_grid_m`).

    ``frame`` says how the leg *into* this point is flown ("terrain" follows the terrain, "amsl" and "relative"
    are straight); ``speed_mps`` is the horizontal speed in force on that leg.
    """

    seq: int
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    alt_agl_m: float
    frame: str
    role: str          # "takeoff", "waypoint", "loiter", "land", "climb" (top of an implicit climb), "touchdown",
    #                    "ground" (a fixed wing's climb-out starts here, on the ground)
    speed_mps: float | None = None
    climb_rate_mps: float | None = None
    descent_rate_mps: float | None = None
    hold_s: float = 0.0  # time spent here: NAV_WAYPOINT's hold (param1, multirotors) or NAV_LOITER_TIME's time

    @property
    def follows_terrain(self) -> bool:
        return self.frame == "terrain"


@dataclass(frozen=True)
class Problem:
    """Something the walk itself found wrong (the checks add the geometric ones)."""

    kind: str
    seq: int
    point: FlownPoint | None
    message: str
    margin: float | None = None
    unit: str = ""


@dataclass(frozen=True)
class Loiter:
    point: FlownPoint
    radius_m: float
    low_amsl_m: float   # lowest altitude flown on the circle (LOITER_TO_ALT changes altitude while circling)


@dataclass(frozen=True)
class FlownPath:
    """The flown path of a mission (see the module docstring)."""

    paths: tuple[tuple[FlownPoint, ...], ...]   # flown polylines; a new one after each landing
    touchdowns: tuple[FlownPoint, ...]          # where each landing reaches the ground
    takeoffs: tuple[FlownPoint, ...]            # where each climb from the ground starts (on the ground)
    jumps: tuple[tuple[FlownPoint, FlownPoint | None, int, int], ...]   # (from, to, target seq, jump seq)
    loiters: tuple[Loiter, ...]
    problems: tuple[Problem, ...]
    notes: tuple[str, ...]
    n_items: int
    n_skipped: int
    autopilot: str
    vehicle_type: str
    home: tuple[float, float, float]
    ground_grid_m: float | None = None          # what terrain following holds (:func:`ground_grid_m`)
    extra: dict = field(default_factory=dict, compare=False)

    def legs(self) -> tuple[Legs, list[tuple[FlownPoint, FlownPoint]]]:
        """Every flown leg of every polyline, as :class:`Legs`, and the (from, to) points of each."""
        pairs = [(a, b) for path in self.paths for a, b in zip(path[:-1], path[1:])]
        return legs_of(pairs, self.ground_grid_m, self.follower), pairs

    @property
    def follower(self) -> TerrainFollower | None:
        """Who flies the terrain-frame legs, when their altitude lags the terrain (:func:`terrain_follower`)."""
        return terrain_follower(self.autopilot, self.vehicle_type)


def ground_grid_m(autopilot: str) -> float | None:
    """The ground a terrain-frame leg holds: ArduPilot's own terrain grid (AP_Terrain at TERRAIN_SPACING 100 m,
    its default, which ``rehearse`` sets; filled with the heights the terrain server sends:
    :mod:`nica_mission.ap_terrain`), None (the DTM) for every other autopilot."""
    return ap.DEFAULT_SPACING_M if autopilot == "ardupilot" else None


def terrain_follower(autopilot: str, vehicle_type: str) -> TerrainFollower | None:
    """ArduCopter's terrain following (:class:`legs.TerrainFollower`, its defaults: what ``rehearse`` sets) for
    an ArduPilot multirotor, whose terrain-frame altitude lags the terrain (AC_WPNav's shaped terrain offset);
    None for every other vehicle (ArduPlane follows the terrain through TECS, PX4 has no terrain frame)."""
    return ARDUCOPTER_TERRAIN if autopilot == "ardupilot" and vehicle_type == "multirotor" else None


def legs_of(pairs, ground_grid_m: float | None = None, follower: TerrainFollower | None = None) -> Legs:
    """Legs for (from, to) point pairs: each flown as its destination's frame says, terrain following over
    the ground ``ground_grid_m`` names, by ``follower`` (:class:`Legs`; the speeds in force on each leg are
    its destination's)."""
    if not pairs:
        e = np.zeros(0)
        return Legs(e, e, e, e, e, e, np.zeros(0, bool), ground_grid_m, follower, np.zeros((0, 3)))
    a = [p for p, _ in pairs]
    b = [q for _, q in pairs]
    follow = np.array([q.follows_terrain for q in b])
    z0 = np.array([p.alt_agl_m if f else p.alt_amsl_m for p, f in zip(a, follow)], float)
    z1 = np.array([q.alt_agl_m if f else q.alt_amsl_m for q, f in zip(b, follow)], float)
    speeds = np.array([[math.nan if v is None else v for v in (q.speed_mps, q.climb_rate_mps, q.descent_rate_mps)]
                       for q in b], float)
    return Legs(np.array([p.lat_deg for p in a]), np.array([p.lon_deg for p in a]), np.nan_to_num(z0, nan=-1e9),
                np.array([q.lat_deg for q in b]), np.array([q.lon_deg for q in b]), np.nan_to_num(z1, nan=-1e9),
                follow, ground_grid_m, follower, speeds)


def changed_speeds(speeds: tuple, item, rules: mv.AutopilotRules) -> tuple:
    """(speed, climb rate, descent rate) after a DO_CHANGE_SPEED item: types 0/1 the horizontal speed, 2 the
    climb and 3 the descent rate where the autopilot honours them (else every type is horizontal); a value
    of 0 or -1 keeps the speed."""
    kind, value = int(item.param1), float(item.param2)
    if not value > 0:
        return speeds
    kind = kind if rules.vertical_speed_types else 1
    slot = {0: 0, 1: 0, 2: 1, 3: 2}.get(kind)
    if slot is None:
        return speeds
    return tuple(value if i == slot else v for i, v in enumerate(speeds))


#: ArduPlane's takeoff pitch when NAV_TAKEOFF's param1 is 0 (commands_logic.cpp do_takeoff: 4 degrees)
PLANE_DEFAULT_TAKEOFF_PITCH_DEG = 4.0


def climb_out_gradient(pitch_deg: float, climb_rate_mps: float | None, speed_mps: float | None) -> float:
    """Rise over run of a fixed wing's takeoff climb: the takeoff's minimum pitch (ArduPlane's default when
    not positive), no steeper than the climb rate allows at the speed."""
    pitch = pitch_deg if math.isfinite(pitch_deg) and pitch_deg > 0 else PLANE_DEFAULT_TAKEOFF_PITCH_DEG
    g = math.tan(math.radians(min(pitch, 89.0)))
    if climb_rate_mps and speed_mps:
        g = min(g, climb_rate_mps / speed_mps)
    return g
def hold_time_s(item, vehicle_type: str) -> float:
    """Seconds the vehicle stays at a positioned item: NAV_WAYPOINT's param1 ("Hold time. (ignored by fixed
    wing, time to stay at waypoint for rotary wing)", MAVLink common.xml) and NAV_LOITER_TIME's param1."""
    if item.command == mv.MAV_CMD_NAV_LOITER_TIME or (item.command == mv.MAV_CMD_NAV_WAYPOINT
                                                      and vehicle_type != "fixed_wing"):
        value = float(item.param1)
        return value if math.isfinite(value) and value > 0 else 0.0
    return 0.0


def takeoff_time_s(rise_m: float, climb_rate_mps: float) -> float:
    """The vertical climb off the ground at the climb rate."""
    return max(float(rise_m), 0.0) / climb_rate_mps


def landing_time_s(drop_m: float, descent_rate_mps: float, autopilot: str) -> float:
    """The vertical descent of a landing: the last ``land_final_m`` at the autopilot's slow landing speed
    (ArduCopter LAND_ALT_LOW / LAND_SPEED, PX4 MPC_LAND_ALT2 / MPC_LAND_SPEED), the rest at the descent rate."""
    rules = mv.rules_for(autopilot)
    drop = max(float(drop_m), 0.0)
    slow = min(drop, rules.land_final_m)
    return (drop - slow) / descent_rate_mps + slow / rules.land_final_mps


def altitude_in_frame(kind: str, amsl_m: float, agl_m: float, home_amsl_m: float) -> float:
    """A flown altitude expressed in a frame's reference (the inverse of :func:`decode_altitude`)."""
    return {"terrain": agl_m, "relative": amsl_m - home_amsl_m}.get(kind, amsl_m)


def decode_altitude(kind: str, z: float, ground_m: float, home_amsl_m: float) -> tuple[float, float]:
    """An item altitude in its frame -> (AMSL, AGL) over ``ground_m``: the one place frames are decoded."""
    if kind == "terrain":
        return ground_m + z, z
    amsl = home_amsl_m + z if kind == "relative" else z
    return amsl, amsl - ground_m


def fly(mission, terrain: Terrain, *, vehicle_type: str | None = None, speed_mps: float | None = None,
        climb_rate_mps: float | None = None, descent_rate_mps: float | None = None,
        starts_in_flight: bool = False, defaults: tuple[float, float, float] | None = None) -> FlownPath:
    """Walk ``mission``'s items as its autopilot flies them over ``terrain`` (module docstring).

    ``speed_mps`` (and the rates) fix what the vehicle flies regardless of DO_CHANGE_SPEED; None: the
    mission's own (DO_CHANGE_SPEED, else the plan's cruise speed for fixed wings, hover speed otherwise).
    ``defaults`` (speed, climb, descent): what the vehicle flies until the mission's DO_CHANGE_SPEED says
    otherwise (its parameters: e.g. WPNAV_SPEED, WPNAV_SPEED_UP, WPNAV_SPEED_DN).
    ``starts_in_flight``: the mission is started with the vehicle already flying at its first positioned item
    (AUTO engaged in the air), so it needs no takeoff. Raises :class:`FormatError` for an unknown command or
    relative altitudes without a home.
    """
    walk = _Walk(mission, terrain, vehicle_type or mission.vehicle_type, speed_mps, climb_rate_mps,
                 descent_rate_mps)
    walk.in_flight = starts_in_flight
    if defaults is not None:
        walk.speed = speed_mps or defaults[0]
        walk.climb = climb_rate_mps or defaults[1]
        walk.descent = descent_rate_mps or defaults[2]
    walk.run()
    return FlownPath(paths=tuple(tuple(p) for p in walk.paths if p), touchdowns=tuple(walk.touchdowns),
                     takeoffs=tuple(walk.takeoffs), jumps=tuple(walk.resolve_jumps()), loiters=tuple(walk.loiters),
                     problems=tuple(walk.problems), notes=tuple(walk.notes), n_items=len(mission.mission_items),
                     n_skipped=walk.skipped, autopilot=mission.autopilot, vehicle_type=walk.vehicle,
                     home=tuple(mission.home), ground_grid_m=walk.grid_m)


class _Walk:
    def __init__(self, mission, terrain: Terrain, vehicle: str, speed, climb, descent):
        self.m = mission
        self.t = terrain
        self.rules = mv.rules_for(mission.autopilot)
        self.vehicle = vehicle
        self.fixed_speed, self.fixed_climb, self.fixed_descent = speed, climb, descent
        self.speed = speed or (mission.cruise_speed_mps if vehicle == "fixed_wing" else mission.hover_speed_mps)
        self.climb, self.descent = climb, descent
        self.problems: list[Problem] = []
        self.notes: list[str] = []
        self.paths: list[list[FlownPoint]] = []
        self.touchdowns: list[FlownPoint] = []
        self.takeoffs: list[FlownPoint] = []
        self.jumps: list[tuple[FlownPoint, int, int]] = []
        self.first_point_of_seq: dict[int, FlownPoint] = {}
        self.loiters: list[Loiter] = []
        self.skipped = 0
        self.cur: FlownPoint | None = None   # None: on the ground
        self.in_flight = False
        self.calc_noted = False
        self.grid_m = ground_grid_m(mission.autopilot)

    def ground(self, lat, lon) -> float:
        return float(self.t.height_at_latlon(lat, lon))

    def followed_ground(self, lat, lon) -> float:
        """The ground a terrain-frame altitude is above, where the vehicle holds it (:func:`ground_grid_m`)."""
        if self.grid_m:
            return float(ap.grid_height_m(self.t, lat, lon, self.grid_m))
        return self.ground(lat, lon)

    def add(self, p: FlownPoint) -> None:
        if self.cur is None:
            self.paths.append([])
        self.first_point_of_seq.setdefault(p.seq, p)
        self.paths[-1].append(p)
        self.cur = p

    def point(self, seq, lat, lon, kind, z, role) -> FlownPoint:
        ground = self.followed_ground(lat, lon) if kind == "terrain" else self.ground(lat, lon)
        amsl, agl = decode_altitude(kind, z, ground, self.m.home[2])
        return FlownPoint(seq, lat, lon, float(amsl), float(agl), kind, role, self.speed, self.climb, self.descent)

    def problem(self, kind, seq, p, message, margin=None, unit="") -> None:
        self.problems.append(Problem(kind, seq, p, message, margin, unit))

    def run(self) -> None:
        m = self.m
        home_lat, home_lon, _ = m.home
        needs_takeoff = self.rules.takeoff_required and self.vehicle == "multirotor"
        seen_nav = False
        items = m.mission_items
        for k, it in enumerate(items):
            cmd = it.command
            if cmd == mv.MAV_CMD_DO_CHANGE_SPEED:
                self._change_speed(it)
                continue
            if cmd == mv.MAV_CMD_DO_JUMP:
                if it.param2 != 0 and self.cur is not None:
                    self.jumps.append((self.cur, int(it.param1), it.seq))
                    if it.param2 < 0:
                        self.notes.append(f"seq {it.seq}: DO_JUMP repeats forever; the mission never ends")
                continue
            if cmd in mv.STILL:
                self.skipped += 1
                continue
            if cmd not in mv.POSITIONED:
                reason = mv.UNSUPPORTED.get(cmd)
                if reason is None:
                    name = mv.command_name(cmd)
                    if name is None:
                        raise FormatError(f"item seq {it.seq}: unknown command {cmd} (not a MAVLink MAV_CMD)")
                    reason = f"{name} is not modelled: its effect on the flight path is unknown"
                self.problem("unsupported", it.seq, self.cur, reason)
                continue
            kind = mv.FRAME_KIND.get(it.frame)
            if kind is None:
                self.problem("unsupported", it.seq, None,
                             f"frame {it.frame} is not a global frame: its position cannot be placed")
                continue
            if kind == "relative" and home_lat == 0 and home_lon == 0:
                raise FormatError(f"item seq {it.seq}: relative-frame altitudes need the plan's home altitude, "
                                  "and the plan has no home position (0, 0)")
            if kind == "terrain" and not self.rules.terrain_frame:
                self.problem("unsupported", it.seq, None, mv.frame_refusal(m.autopilot))
            here = it.x == 0 and it.y == 0   # lat = lon = 0: ArduPilot's "at the current position"
            lat, lon = it.lat_deg, it.lon_deg
            it = self._calculated_altitude(it, kind, lat, lon)
            if it.command in POSITIONED_NEEDS_ALT and math.isnan(it.z):
                self.problem("unsupported", it.seq, None, "the altitude is missing (NaN): the position cannot be "
                                                          "flown")
                continue
            if cmd in mv.TAKEOFFS:
                ahead = next((n for n in items[k + 1:] if n.command in mv.POSITIONED and n.frame in mv.FRAME_KIND
                              and not (n.x == 0 and n.y == 0)), None)
                self._takeoff(it, kind, lat, lon, here, ahead)
                seen_nav = True
                continue
            if self.cur is None and self.in_flight and not seen_nav:
                pass
            elif self.cur is None:
                if not seen_nav and needs_takeoff:
                    self.problem("takeoff", it.seq, None,
                                 "the first navigation item is not NAV_TAKEOFF: ArduCopter refuses to start the "
                                 "mission on the ground (\"Missing Takeoff Cmd\")")
                elif seen_nav:
                    self.notes.append(f"seq {it.seq}: flies on after a landing without a new takeoff")
                self._leave_ground(it.seq, kind, it.z, "climb")
            seen_nav = True
            if here:
                lat, lon = self.cur.lat_deg, self.cur.lon_deg
            if cmd == mv.MAV_CMD_NAV_LAND and self.vehicle == "fixed_wing":   # (NAV_VTOL_LAND is vertical)
                self._glide(it, lat, lon)
                continue
            if cmd in mv.LANDINGS or cmd == mv.MAV_CMD_NAV_PAYLOAD_PLACE:
                amsl = self.cur.alt_amsl_m
                p = FlownPoint(it.seq, lat, lon, amsl, amsl - self.ground(lat, lon), "amsl",
                               "land" if cmd in mv.LANDINGS else "waypoint", self.speed, self.climb, self.descent)
                self.add(p)
                if cmd in mv.LANDINGS:
                    self.touchdowns.append(FlownPoint(it.seq, lat, lon, self.ground(lat, lon), 0.0, "amsl",
                                                      "touchdown", self.speed, self.climb, self.descent))
                    self.cur = None
                continue
            z = it.z
            if z == 0 and self.rules.zero_alt_holds and self.vehicle == "multirotor":
                z = altitude_in_frame(kind, self.cur.alt_amsl_m, self.cur.alt_agl_m, m.home[2])
                self.notes.append(f"seq {it.seq}: altitude 0 holds the current altitude ({m.autopilot})")
            p = self.point(it.seq, lat, lon, kind, z, "loiter" if cmd in mv.LOITERS else "waypoint")
            hold = hold_time_s(it, self.vehicle)
            if hold:
                p = replace(p, hold_s=hold)
            prev = self.cur
            self.add(p)
            if cmd in mv.LOITERS:
                self._loiter(it, p, prev)
        if self.cur is not None:
            self.notes.append("the mission ends in flight (no NAV_LAND): what the vehicle does next is not checked")

    def _calculated_altitude(self, it, kind, lat, lon):
        """QGC's "calculated above terrain" (AltitudeMode 3, formats/plan.py): the item flies in AMSL at the
        altitude the file holds (what an upload of the file sends); where the file holds none yet (QGC had no
        terrain data), at what QGC computes and uploads: its terrain height at the item plus the item's
        Altitude, the DTM standing for QGC's terrain."""
        agl = self.m.metadata.get("above_terrain_m", {}).get(it.seq)
        if agl is None or kind != "amsl" or (it.x == 0 and it.y == 0):
            return it
        computed = self.ground(lat, lon) + agl
        if math.isfinite(it.z):
            if abs(it.z - computed) > 1.0:
                self.notes.append(f"seq {it.seq}: the file's calculated-above-terrain altitude {it.z:.1f} m AMSL "
                                  f"differs from the DTM height + {agl:g} m ({computed:.1f} m) by "
                                  f"{it.z - computed:+.1f} m; QGC recomputes it from its terrain data on loading")
            return it
        if not self.calc_noted:
            self.calc_noted = True
            self.notes.append(f"seq {it.seq}: QGC's calculated-above-terrain altitudes not computed in the file are "
                              "flown at the DTM height plus their Altitude, in MAV_FRAME_GLOBAL, as QGC computes "
                              "and uploads them from its own terrain data")
        return replace(it, z=computed)

    def _change_speed(self, it) -> None:
        speed, climb, descent = changed_speeds((self.speed, self.climb, self.descent), it, self.rules)
        self.speed = self.fixed_speed or speed
        self.climb = self.fixed_climb or climb
        self.descent = self.fixed_descent or descent

    def _leave_ground(self, seq, kind, z, role) -> FlownPoint:
        """Climb vertically at home (or where the vehicle last landed) to an item's altitude."""
        base = self.touchdowns[-1] if self.touchdowns else None
        blat, blon = (base.lat_deg, base.lon_deg) if base else (self.m.home[0], self.m.home[1])
        g = self.ground(blat, blon)
        self.takeoffs.append(FlownPoint(seq, blat, blon, g, 0.0, "amsl", "ground", self.speed, self.climb,
                                        self.descent))
        top = self.point(seq, blat, blon, kind, z, role)
        self.add(top)
        return top

    def _takeoff(self, it, kind, lat, lon, here, ahead=None) -> None:
        if self.cur is not None:  # already flying: a climb (or descent) where it is
            self.add(self.point(it.seq, self.cur.lat_deg, self.cur.lon_deg, kind, it.z, "takeoff"))
            return
        if self.vehicle == "fixed_wing" and it.command == mv.MAV_CMD_NAV_TAKEOFF and ahead is not None:
            self._climb_out(it, kind, ahead)
            return
        top = self._leave_ground(it.seq, kind, it.z, "takeoff")
        if math.isfinite(top.alt_agl_m) and top.alt_agl_m <= 0:
            self.problem("takeoff", it.seq, top, f"the takeoff altitude is {-top.alt_agl_m:.1f} m below the "
                                                 "ground at the launch", top.alt_agl_m, "m")
        moved = abs(lat - top.lat_deg) > 1e-7 or abs(lon - top.lon_deg) > 1e-7
        if self.rules.takeoff_moves and not here and moved:
            self.add(self.point(it.seq, lat, lon, kind, it.z, "takeoff"))

    def _climb_out(self, it, kind, ahead) -> None:
        """A fixed wing's takeoff (module docstring): from the ground at home (or where it last landed),
        straight towards the next positioned item at :func:`climb_out_gradient` until the takeoff altitude,
        which is reached on the way (or beyond the item: the plane holds its course until it is there)."""
        base = self.touchdowns[-1] if self.touchdowns else None
        blat, blon = (base.lat_deg, base.lon_deg) if base else (self.m.home[0], self.m.home[1])
        g = self.ground(blat, blon)
        start = FlownPoint(it.seq, blat, blon, g, 0.0, "amsl", "ground", self.speed, self.climb, self.descent)
        self.takeoffs.append(start)
        level = self.point(it.seq, blat, blon, kind, it.z, "takeoff")   # the takeoff altitude, above the start
        if not (math.isfinite(g) and math.isfinite(level.alt_amsl_m)):
            self.add(start)
            self.add(level)
            return
        rise = level.alt_amsl_m - g
        if rise <= 0:
            self.problem("takeoff", it.seq, level, f"the takeoff altitude is {-rise:.1f} m below the ground at the "
                                                   "launch", rise, "m")
            self.add(start)
            self.add(level)
            return
        run_m = rise / climb_out_gradient(it.param1, self.climb, self.speed)
        x0, y0 = (float(v) for v in self.t.local_from_latlon(blat, blon))
        x1, y1 = (float(v) for v in self.t.local_from_latlon(ahead.lat_deg, ahead.lon_deg))
        d = math.hypot(x1 - x0, y1 - y0)
        if d < 1e-6:   # the next item is overhead: nothing to point at, the climb is flown where it is
            self.add(start)
            self.add(level)
            return
        lat, lon = (float(v) for v in self.t.latlon_from_local(x0 + (x1 - x0) * run_m / d,
                                                                y0 + (y1 - y0) * run_m / d))
        self.add(start)
        # the climb-out holds the takeoff's altitude target (ArduPlane climbs on its relative altitude): a
        # straight line in AMSL to the takeoff altitude over the home's ground
        amsl = level.alt_amsl_m
        self.add(FlownPoint(it.seq, lat, lon, amsl, amsl - self.ground(lat, lon), "amsl", "takeoff", self.speed,
                            self.climb, self.descent))

    def _glide(self, it, lat, lon) -> None:
        """A fixed wing's NAV_LAND (module docstring): the straight glide from where it is to the ground at the
        landing point."""
        g = self.ground(lat, lon)
        td = FlownPoint(it.seq, lat, lon, g, 0.0, "amsl", "touchdown", self.speed, self.climb, self.descent)
        self.add(td)
        self.touchdowns.append(td)
        self.cur = None

    def _loiter(self, it, p: FlownPoint, prev: FlownPoint | None) -> None:
        radius = abs(it.param2) if it.command == mv.MAV_CMD_NAV_LOITER_TO_ALT else abs(it.param3)
        if self.vehicle != "fixed_wing" and it.command != mv.MAV_CMD_NAV_LOITER_TURNS:
            radius = 0.0  # a multirotor holds position for LOITER_UNLIM / TIME / TO_ALT
        if self.vehicle == "fixed_wing" and radius == 0:
            radius = PLANE_LOITER_RADIUS_M
            self.notes.append(f"seq {it.seq}: loiter radius 0 read as ArduPlane's default WP_LOITER_RAD "
                              f"{PLANE_LOITER_RADIUS_M:g} m")
        if radius > 0:
            low = p.alt_amsl_m if prev is None or it.command != mv.MAV_CMD_NAV_LOITER_TO_ALT else \
                min(p.alt_amsl_m, prev.alt_amsl_m)
            self.loiters.append(Loiter(p, radius, low))

    def resolve_jumps(self):
        for src, target, jseq in self.jumps:
            dst = self.first_point_of_seq.get(target)
            if dst is None:
                following = [s for s in self.first_point_of_seq if s >= target]
                dst = self.first_point_of_seq[min(following)] if following else None
            yield src, dst, target, jseq
