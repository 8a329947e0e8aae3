"""``nica-mission follow ROUTE --dtm DTM --clearance M -o OUT``: make a given route terrain-safe."""

from __future__ import annotations

import argparse
import os

HELP = "turn a KML / GeoJSON / .plan route into a mission with proven terrain clearance"


def register(sub) -> None:
    p = sub.add_parser("follow", help=HELP, description=HELP + ". Method: the docstring of nica_mission.follow; figures: README.")
    p.add_argument("route", help="route file: .kml, .kmz, .geojson/.json, .plan, .waypoints")
    p.add_argument("--dtm", help="DTM GeoTIFF (heights AMSL) covering the whole route (default: the one a .plan "
                                 "route we wrote records)")
    p.add_argument("--clearance", type=float, required=True, metavar="M",
                   help="clearance S_d above the conservative terrain, metres")
    p.add_argument("-o", "--output", required=True, help="output mission file (.plan, .waypoints)")
    p.add_argument("--frame", choices=["amsl", "relative", "terrain"], default="amsl",
                   help="altitude frame of the items (default amsl: the proof needs no vehicle terrain data)")
    p.add_argument("--autopilot", choices=["ardupilot", "px4"], default="ardupilot")
    p.add_argument("--vehicle", choices=["multirotor", "fixed_wing", "vtol"],
                   help="vehicle flown (default: a .plan route's own vehicleType, else multirotor); a fixed wing "
                        "gets its loiter radii checked")
    p.add_argument("--max-leg-m", type=float, dest="max_leg_m", metavar="M",
                   help="longest leg between waypoints, metres (default: no limit)")
    p.add_argument("--max-items", type=int, dest="max_items", metavar="N",
                   help="most mission items the vehicle stores (default: ArduCopter 650 on a 16 KB board, "
                        "PX4 2000: nica_mission.wire.TYPICAL_CAPACITY); a route needing more is refused")
    p.add_argument("--climb-rate", type=float, default=5.0, dest="climb_rate", metavar="M/S")
    p.add_argument("--descent-rate", type=float, default=3.0, dest="descent_rate", metavar="M/S")
    p.add_argument("--speed", type=float, default=None, metavar="M/S",
                   help="horizontal speed; gradient limits are rate / speed (default 12: what a quad holds at "
                        "altitude, nica_mission.follow.DEFAULT_SPEED_MPS)")
    p.add_argument("--ceiling", type=float, metavar="M", help="ceiling, metres AMSL (default: none)")
    p.add_argument("--tolerance", type=float, default=10.0, metavar="M",
                   help="altitude slack above the least safe profile: more means fewer waypoints (default 10)")
    p.add_argument("--takeoff", action=argparse.BooleanOptionalAction, default=True,
                   help="start with NAV_TAKEOFF at the route's start (default) or fly to it as a waypoint")
    p.add_argument("--land", action=argparse.BooleanOptionalAction, default=True,
                   help="end with NAV_LAND at the route's end (default)")
    p.add_argument("--keep-alt", action="store_true", dest="keep_alt",
                   help="keep the route's own altitudes as a floor (raised where the terrain needs it)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..formats import check_mission_target

    check_mission_target(args.output, flag="-o")   # before the route is read and proven

    from ..follow import DEFAULT_SPEED_MPS, follow_route
    from ..formats import write_mission
    from ..formats.route import read_route
    from ..terrain import frame_centre, open_terrain

    from dataclasses import replace

    from ..formats import VEHICLES

    route = read_route(args.route, vehicle=args.vehicle)
    source = getattr(route, "mission", None)
    vehicle_type, mav_type = VEHICLES[args.vehicle] if args.vehicle else (
        (source.vehicle_type, source.mav_type) if source is not None else ("multirotor", None))
    dtm, dtm_note = args.dtm, None
    if dtm is None:
        from ._common import recorded_dtm

        found = recorded_dtm(source, args.route) if source is not None else None
        if found is None:
            raise SpecError(f"{args.route}: give --dtm DTM: the route file records no DTM")
        dtm, dtm_note = found
    terrain = open_terrain(dtm, center_latlon=frame_centre((route.lat_deg[0], route.lon_deg[0]),
                                                           (route.lat_deg[-1], route.lon_deg[-1])))
    result = follow_route(route, terrain, clearance_m=args.clearance, frame=args.frame, autopilot=args.autopilot,
                          speed_mps=DEFAULT_SPEED_MPS if args.speed is None else args.speed,
                          climb_rate_mps=args.climb_rate, descent_rate_mps=args.descent_rate,
                          ceiling_amsl_m=args.ceiling, max_leg_m=args.max_leg_m, tolerance_m=args.tolerance,
                          takeoff=args.takeoff, land=args.land, keep_alt=args.keep_alt, max_items=args.max_items,
                          vehicle_type=vehicle_type, name=os.path.splitext(os.path.basename(args.route))[0])
    # the result remembers the DTM it was proven on (formats/plan.py's nicaMission record)
    write_mission(args.output, replace(result.mission, mav_type=mav_type,
                                       metadata={**result.mission.metadata, "dtm": dtm}))
    summary = summary_dict(result, route=args.route, dtm=dtm if isinstance(dtm, str) else list(dtm),
                           output=args.output)
    if dtm_note:
        summary["note"] = "; ".join(n for n in (summary["note"], dtm_note) if n)
    if args.json:
        from ._common import print_json

        print_json(summary)
    else:
        print(format_follow(summary))
    return 0


def summary_dict(result, *, route: str, dtm: str, output: str | None) -> dict:
    f = result.figures
    return {
        "route": route, "dtm": dtm, "output": output, "frame": f["frame"], "autopilot": f["autopilot"],
        "route_points": f["route_points"], "waypoints": f["waypoints"], "items": f["items"],
        "length_m": f["length_m"], "clearance_m": f["clearance_m"],
        "min_clearance_m": round(f["min_clearance_m"], 3), "legs_below_clearance": f["legs_below_clearance"],
        "mean_excess_m": f["mean_excess_m"], "floor_mean_excess_m": f["floor_mean_excess_m"],
        "tolerance_m": f["tolerance_m"],
        "max_climb_gradient": round(f["max_climb_gradient"], 4), "climb_gradient_limit": f["climb_gradient_limit"],
        "max_descent_gradient": round(f["max_descent_gradient"], 4),
        "descent_gradient_limit": f["descent_gradient_limit"],
        "max_alt_amsl_m": round(f["max_alt_amsl_m"], 1), "ceiling_amsl_m": f["ceiling_amsl_m"],
        "max_leg_m": f["max_leg_m"], "min_leg_m": f["min_leg_m"], "median_leg_m": f["median_leg_m"],
        "gradients_flown_slowly": f["gradients_flown_slowly"], "seconds": round(result.seconds, 3),
        "note": f.get("note"),
    }


def format_follow(s: dict) -> str:
    rows = [
        ("written", s["output"]),
        ("frame", f"{s['frame']} ({s['autopilot']})"),
        ("route points", s["route_points"]),
        ("waypoints", f"{s['waypoints']} ({s['items']} mission items)"),
        ("path length", f"{s['length_m']:,.0f} m"),
        ("min clearance", f"{s['min_clearance_m']:.1f} m above the conservative terrain along the flown path "
                          f"(S_d {s['clearance_m']:g} m, proven on every leg)"),
        ("mean excess", f"{s['mean_excess_m']:.1f} m over S_d (floor {s['floor_mean_excess_m']:.1f} m, "
                        f"tolerance {s['tolerance_m']:g} m)"),
        ("max gradient", f"climb {s['max_climb_gradient']:.3f} (limit {s['climb_gradient_limit']:.3f}), "
                         f"descent {s['max_descent_gradient']:.3f} (limit {s['descent_gradient_limit']:.3f})"
                         + (": flown over the terrain's slopes, which a multirotor slows for (the limits hold its "
                            "AGL ramps)" if s["gradients_flown_slowly"] else "")),
        ("max altitude", f"{s['max_alt_amsl_m']:,.0f} m AMSL"
                         + (f" (ceiling {s['ceiling_amsl_m']:,.0f})" if s["ceiling_amsl_m"] is not None else "")),
        ("legs", f"longest {s['max_leg_m']:,.0f} m, median {s['median_leg_m']:,.0f} m, shortest "
                 f"{s['min_leg_m']:,.1f} m"),
        ("seconds", f"{s['seconds']:.2f}"),
        ("note", s["note"]),
    ]
    return "\n".join(f"{label:>15}: {text}" for label, text in rows if text is not None)

