"""``nica-mission serve-terrain --connect URL --dtm DTM``: answer ArduPilot's TERRAIN_REQUEST from a DTM."""

from __future__ import annotations

import sys
import time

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


class TerrainProgress:
    """``serve_terrain``'s progress callback: one line on stderr, redrawn at most 5 times a second, only when
    stderr is a terminal (nothing goes to a log or a pipe), cleared when done: seconds waited of the timeout,
    TERRAIN_REQUEST heard, TERRAIN_DATA sent, and the vehicle's last TERRAIN_REPORT (pending, loaded)."""

    def __init__(self, timeout_s: float, *, enabled: bool = True, stream=None):
        self.stream = stream or sys.stderr
        self.enabled = enabled and self.stream.isatty()
        self.timeout_s = timeout_s
        self._t0 = time.monotonic()
        self._last = -1.0
        self._width = 0

    def __call__(self, stats) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if now - self._last < 0.2:
            return
        self._last = now
        report = ("no TERRAIN_REPORT yet" if stats.pending is None
                  else f"pending {stats.pending}, loaded {stats.loaded}")
        line = (f"serving terrain: {now - self._t0:.0f} of {self.timeout_s:g} s, {stats.requests} requests, "
                f"{stats.blocks_sent} TERRAIN_DATA sent; vehicle: {report}")
        self.stream.write("\r" + line.ljust(self._width))
        self.stream.flush()
        self._width = len(line)

    def close(self) -> None:
        if self.enabled and self._width:
            self.stream.write("\r" + " " * self._width + "\r")
            self.stream.flush()
            self._width = 0

    def __enter__(self) -> "TerrainProgress":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
