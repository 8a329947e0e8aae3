"""Command line: ``nica-mission <command> ...``; one module per command in this package.

Each command module defines ``register(subparsers)``, which adds its parser and sets ``func`` to a function
``func(args) -> int`` (the exit code). Errors a user can cause are :class:`~nica_mission.errors.NicaError`:
they become one line on stderr and exit code 2, with the traceback only under ``--debug``.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from ..errors import NicaError

#: command modules, in the order ``--help`` lists them
COMMANDS = ["plan", "plan_batch", "validate", "show", "follow", "upload", "download", "convert", "serve_terrain",
            "rehearse", "benchmark"]

EXIT_USAGE = 2


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own usage errors: one line, exit 2
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    from .. import __version__

    parser = _Parser(prog="nica-mission", description="Terrain-safe MAVLink missions over real DTMs, planned with an imperialist competitive algorithm (ICA by default; NICA, PSO, GA on request).")
    parser.add_argument("--version", action="version", version=f"nica-mission {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks for errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"{__name__}.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"{__name__}.{name}":
                continue  # command not part of this build
            raise
        module.register(sub)
    return parser


def single_threaded_blas() -> None:
    """Before numpy is first imported: OpenBLAS starts a thread per core at import, which costs 0.1-0.2 s of
    start-up on a busy 2-core machine, and no command does linear algebra big enough to gain from threads."""
    if "numpy" in sys.modules:  # too late to matter, and a caller's environment is not ours to change
        return
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
        os.environ.setdefault(var, "1")


def bounded_gdal_cache() -> None:
    """GDAL keeps decoded raster blocks up to 5 % of the machine's memory by default: a scan of a big DTM would
    hold all of it. Each window is read once, so a small cache loses nothing (a caller's setting wins)."""
    os.environ.setdefault("GDAL_CACHEMAX", "64")  # MB


def main(argv=None) -> int:
    single_threaded_blas()
    bounded_gdal_cache()
    argv = sys.argv[1:] if argv is None else list(argv)
    debug = "--debug" in argv  # accepted anywhere on the line, not only before the command
    argv = [a for a in argv if a != "--debug"]
    parser = build_parser()
    args = parser.parse_args(argv)
    args.debug = debug
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    try:
        return int(args.func(args) or 0)
    except NicaError as exc:
        if args.debug:
            raise
        print(f"nica-mission: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("nica-mission: interrupted", file=sys.stderr)
        return 130
