"""``nica-mission upload FILE --connect URL``: upload a mission, read it back and compare.

Also the pieces the other link commands share (``download``, ``serve-terrain``, ``plan --upload``): the link
arguments, :class:`~nica_mission.link.LinkOptions` from them, and progress/notes on stderr.
"""

from __future__ import annotations

import sys

HELP = "upload a mission file (.plan, .waypoints) to a vehicle over MAVLink and verify it"
FILL_HELP = ("answer terrain requests reaching outside the DTM with the highest DTM height of the same 4 x 4 "
             "block (the DTM's highest where none is inside); ArduPilot loads nothing more while one is missing")
CONNECT_HELP = ("connection string as pymavlink/MAVProxy: udp:HOST:PORT or udpin: (listen), udpout:HOST:PORT, "
                "tcp:HOST:PORT, tcpin:, or a serial device DEV[,BAUD]")


def add_link_arguments(p, *, connect_flag: str | None = "--connect", backend: bool = True) -> None:
    """The options every link command takes (argparse only: nothing heavy is imported here)."""
    g = p.add_argument_group("MAVLink")
    if connect_flag:
        g.add_argument(connect_flag, required=True, metavar="URL", help=CONNECT_HELP)
    if backend:
        g.add_argument("--backend", choices=["pymavlink", "mavsdk"], default="pymavlink",
                       help="MAVLink implementation (default pymavlink; see the README)")
    from ._values import bounded_count, milliseconds, seconds

    g.add_argument("--heartbeat-timeout", type=seconds, default=10.0, metavar="S",
                   help="seconds to wait for the vehicle's HEARTBEAT (default 10)")
    g.add_argument("--ack-timeout", type=milliseconds, default=1500.0, metavar="MS",
                   help="milliseconds to wait for each answer (default 1500, as QGC)")
    g.add_argument("--retries", type=bounded_count(0, 100), default=5,
                   help="re-sends per request (default 5, as QGC); a request is sent at most RETRIES + 1 times, "
                   "ACK-TIMEOUT apart, and a vehicle silent that long ends the transfer")
    g.add_argument("--target-system", type=bounded_count(1, 255), metavar="ID", help="vehicle system id (default: the first heard)")
    g.add_argument("--target-component", type=bounded_count(1, 255), metavar="ID", help="vehicle component id")
    g.add_argument("--autopilot", choices=["ardupilot", "px4"],
                   help="rules for a vehicle whose HEARTBEAT names neither (default: the mission file's)")
    g.add_argument("--signing-key", metavar="KEY",
                   help="MAVLink 2 signing: a key of exactly 64 hex digits, or a passphrase (SHA-256, as MAVProxy's "
                   "signing setup); empty, or 32+ hex digits other than 64, is refused")


def add_plan_upload_arguments(p) -> None:
    """``plan --upload URL`` and its companions (the other link options keep their defaults there)."""
    g = p.add_argument_group("upload after planning")
    g.add_argument("--upload", metavar="URL", help="after writing the file, upload and verify it: " + CONNECT_HELP)
    g.add_argument("--backend", choices=["pymavlink", "mavsdk"], default="pymavlink",
                   help="MAVLink implementation for --upload (default pymavlink)")
    g.add_argument("--serve-terrain", nargs="?", const="", metavar="DTM",
                   help="after the upload, answer TERRAIN_REQUEST from DTM (default: the spec's DTM)")
    g.add_argument("--fill-outside-dtm", action="store_true", help=FILL_HELP)


def upload_after_plan(args, mission, path: str, *, dtm: str) -> int:
    """The end of ``plan --upload``: upload and verify the mission just written to ``path``."""
    import argparse

    defaults = dict(heartbeat_timeout=10.0, ack_timeout=1500.0, retries=5, target_system=None,
                    target_component=None, signing_key=None, no_verify=False, clear=False, terrain_timeout=60.0)
    link_args = argparse.Namespace(**{**defaults, **vars(args)})
    link_args.autopilot = None  # the mission already carries the planned autopilot
    if link_args.serve_terrain == "":
        link_args.serve_terrain = dtm
    return upload_and_report(link_args, mission, source=path, url=args.upload,
                             stream=sys.stderr if getattr(args, "json", False) else sys.stdout)


def link_options(args):
    from ..errors import LinkError
    from ..link import LinkOptions, signing_key_bytes

    import math

    # argparse's types refuse these on the command line; plan --upload passes defaults through here
    for flag, value in (("--heartbeat-timeout", args.heartbeat_timeout), ("--ack-timeout", args.ack_timeout)):
        if not (math.isfinite(value) and value > 0):
            raise LinkError(f"{flag} {value!r}: must be a finite positive number")
    if args.retries < 0:
        raise LinkError("--retries must be >= 0")
    for name in ("target_system", "target_component"):
        value = getattr(args, name, None)
        if value is not None and not 0 < value < 256:
            raise LinkError(f"--{name.replace('_', '-')} {value}: must be 1..255")
    return LinkOptions(heartbeat_timeout_s=args.heartbeat_timeout, ack_timeout_s=args.ack_timeout / 1000.0,
                       retries=args.retries, target_system=args.target_system,
                       target_component=args.target_component, autopilot=args.autopilot,
                       signing_key=signing_key_bytes(args.signing_key) if args.signing_key is not None else None)


class Reporter:
    """Progress bars (on a TTY) and notes on stderr for the link commands."""

    def __init__(self, quiet: bool = False):
        self.quiet = quiet
        self._bar = None
        self._phase = None

    def progress(self, phase: str, done: int, total: int) -> None:
        from ._common import Progress

        if self.quiet or total < 20:  # short transfers need no bar
            return
        if phase != self._phase:
            self.close()
            self._bar, self._phase = Progress(total, phase), phase
        self._bar(done)

    def note(self, text: str) -> None:
        self.close()
        if not self.quiet:
            print(f"nica-mission: {text}", file=sys.stderr)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = self._phase = None


def register(sub) -> None:
    p = sub.add_parser("upload", help=HELP, description=HELP + ". Exit 0 when verified, 1 when the read-back "
                       "differs, 2 on errors.")
    p.add_argument("file", help="mission file (.plan, .waypoints, .txt)")
    add_link_arguments(p)
    p.add_argument("--no-verify", action="store_true", help="do not read the mission back")
    p.add_argument("--clear", action="store_true", help="send MISSION_CLEAR_ALL before uploading")
    p.add_argument("--serve-terrain", metavar="DTM",
                   help="after the upload, answer the vehicle's TERRAIN_REQUEST from this DTM")
    p.add_argument("--fill-outside-dtm", action="store_true", help=FILL_HELP)
    from ._values import seconds

    p.add_argument("--terrain-timeout", type=seconds, default=60.0, metavar="S",
                   help="seconds to serve terrain at most (default 60)")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..formats import read_mission

    mission = read_mission(args.file, autopilot=args.autopilot)
    return upload_and_report(args, mission, source=args.file)


def upload_and_report(args, mission, *, source: str, url: str | None = None, stream=None) -> int:
    """Upload (and verify, serve terrain) as ``args`` say; print the outcome; return the exit code."""
    from ..link import open_session, upload

    url = url or args.connect
    terrain = _open_dtm(args.serve_terrain) if getattr(args, "serve_terrain", None) else None
    options = link_options(args)
    as_json = getattr(args, "json", False) and stream is None
    rep = Reporter(quiet=as_json)
    with open_session(url, options, backend=args.backend) as session:
        report = upload(url, mission, options, backend=args.backend, verify=not args.no_verify,
                        clear=args.clear, progress=rep.progress, notify=rep.note, session=session)
        rep.close()
        for note in report.notes:
            rep.note(note)
        terrain_stats = None
        if terrain is not None and args.backend == "pymavlink":
            terrain_stats = serve(session.link, terrain, session.vehicle, args.terrain_timeout, rep,
                                  args.serve_terrain, fill_outside=getattr(args, "fill_outside_dtm", False))
    if terrain is not None and args.backend != "pymavlink":
        # mavsdk 4 offers no raw message access to answer TERRAIN_REQUEST: serve over pymavlink instead.
        from ..link import MavlinkConnection

        with MavlinkConnection(url, options) as link:
            terrain_stats = serve(link, terrain, report.vehicle, args.terrain_timeout, rep, args.serve_terrain,
                                  fill_outside=getattr(args, "fill_outside_dtm", False))
    return _print_result(args, source, report, terrain_stats, as_json=as_json, stream=stream or sys.stdout)


def _open_dtm(path):
    from ..terrain import open_terrain

    return open_terrain(path)


def serve(link, terrain, vehicle, timeout_s: float, rep, source: str, *, fill_outside: bool = False):
    """Serve terrain to ``vehicle`` on ``link`` (asking it for the terrain messages first) and return the stats.

    A radio (serial link) gets requests at 2 Hz and TERRAIN_DATA paced at 50 a second (a 57600 baud radio
    carries about 100); a network link gets requests at 50 Hz, answered as fast as they come.
    """
    from ..link.terrain_server import serve_terrain

    from .serve_terrain import TerrainProgress

    rep.note(f"system {vehicle.system}: serving terrain from {source} for up to {timeout_s:g} s")
    serial = link.kind == "serial"
    with TerrainProgress(timeout_s, enabled=not rep.quiet) as shown:   # a line on a terminal only
        return serve_terrain(link, terrain, timeout_s=timeout_s, vehicle=vehicle,
                             request_rate_hz=2.0 if serial else 50.0, max_rate_hz=50.0 if serial else None,
                             fill_outside=fill_outside, progress=shown, warn=rep.note)


def _print_result(args, source, report, terrain_stats, *, as_json: bool, stream) -> int:
    from ._common import print_json

    v = report.vehicle
    n = len(report.items)
    code = 0 if report.verified in (True, None) else 1
    if terrain_stats is not None and not terrain_stats.done:
        code = max(code, 1)
    if as_json:
        out = {"file": source, "system": v.system, "component": v.component, "autopilot": report.autopilot,
               "items": n, "upload_seconds": round(report.upload.seconds, 3), "verified": report.verified,
               "differences": report.differences, "notes": report.notes, "seconds": round(report.seconds, 3)}
        if terrain_stats is not None:
            out["terrain"] = {"done": terrain_stats.done, "requests": terrain_stats.requests,
                              "blocks_sent": terrain_stats.blocks_sent, "pending": terrain_stats.pending,
                              "outside_dtm": len(terrain_stats.outside_dtm), "loaded": terrain_stats.loaded,
                              "nothing_pending_seconds": terrain_stats.nothing_pending_s,
                              "requested_with": terrain_stats.requested_with}
        print_json(out)
        return code
    line = (f"uploaded {n} items from {source} to system {v.system} ({report.autopilot}) "
            f"in {report.upload.seconds:.2f} s")
    if report.verified is None:
        line += "; not verified (--no-verify)"
    elif report.verified:
        line += f"; verified {n} items"
        if report.autopilot == "ardupilot":
            line += " (item 0 is the vehicle's home)"
    print(line, file=stream)
    if report.verified is False:
        print(f"nica-mission: the read-back differs from the upload in {len(report.differences)} places:",
              file=sys.stderr)
        for d in report.differences[:50]:
            print(f"  {d}", file=sys.stderr)
        if len(report.differences) > 50:
            print(f"  ... and {len(report.differences) - 50} more", file=sys.stderr)
    if terrain_stats is not None:
        print(f"terrain: {terrain_stats.summary()}", file=stream)
    return code
