"""``nica-mission serve-terrain --connect URL --dtm DTM``: answer ArduPilot's TERRAIN_REQUEST from a DTM."""

from __future__ import annotations

HELP = "serve terrain data from a DTM to ArduPilot (TERRAIN_REQUEST -> TERRAIN_DATA) until nothing is pending"


def register(sub) -> None:
    from .upload import FILL_HELP, add_link_arguments

    p = sub.add_parser("serve-terrain", help=HELP, description=HELP + ". Exit 0 when the vehicle reports nothing "
                       "pending, 1 at the timeout with blocks still pending (or no TERRAIN_REPORT heard).")
    p.add_argument("--dtm", required=True, help="DTM (GeoTIFF, heights AMSL)")
    from ._values import seconds

    p.add_argument("--timeout", type=seconds, default=120.0, metavar="S",
                   help="seconds to serve at most (default 120)")
    p.add_argument("--fill-outside-dtm", action="store_true", help=FILL_HELP)
    add_link_arguments(p, backend=False)  # served over pymavlink: mavsdk 4 exposes no raw message access
    p.set_defaults(func=run)


def run(args) -> int:
    from ..errors import LinkError
    from ..link import PymavlinkSession
    from ..terrain import open_terrain
    from .upload import Reporter, link_options, serve

    if args.timeout <= 0:
        raise LinkError("--timeout must be positive")
    terrain = open_terrain(args.dtm)
    with PymavlinkSession(args.connect, link_options(args)) as session:
        stats = serve(session.link, terrain, session.vehicle, args.timeout, Reporter(), args.dtm,
                      fill_outside=args.fill_outside_dtm)
    print(f"terrain: {stats.summary()}")
    return 0 if stats.done else 1
