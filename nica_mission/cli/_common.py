"""Pieces shared by the command modules: progress on a TTY, JSON output, default paths."""

from __future__ import annotations

import json
import os
import sys
import time

DEFAULT_SPEC = "north_tehran.toml"


def _shipped_dirs() -> list[str]:
    """Where shipped specs are: ./missions, beside the source tree, in the installed data."""
    here = os.path.dirname(os.path.abspath(__file__))
    return [d for d in ("missions", os.path.join(here, "..", "..", "missions"),
                        os.path.join(sys.prefix, "share", "nica-mission", "missions")) if os.path.isdir(d)]


def shipped_specs() -> list[str]:
    """Names of the shipped single-mission specs (``plan NAME`` plans one from anywhere); a network spec is
    plan-batch's input."""
    names = set()
    for d in _shipped_dirs():
        for f in os.listdir(d):
            if f.endswith(".toml"):
                with open(os.path.join(d, f), encoding="utf-8") as fh:
                    if "[network]" not in fh.read():
                        names.add(f[:-5])
    return sorted(names)


def default_spec_path() -> str:
    """The shipped north Tehran spec: in ./missions, beside the source tree, or in the installed data."""
    from ..errors import SpecError

    for d in _shipped_dirs():
        c = os.path.join(d, DEFAULT_SPEC)
        if os.path.isfile(c):
            return os.path.normpath(c)
    raise SpecError(f"no default spec found (looked for missions/{DEFAULT_SPEC}); give a spec path")


def resolve_spec(text: str) -> str:
    """A spec argument: a file that exists, else the shipped spec of that name (``damavand``,
    ``missions/damavand.toml`` from outside the clone); otherwise a one-line error naming the shipped ones."""
    from ..errors import SpecError

    if os.path.exists(text):   # a file, or something the spec reader refuses by name (a FIFO, a folder)
        return text
    name = os.path.basename(text)
    name = name[:-5] if name.endswith(".toml") else name
    for d in _shipped_dirs():
        c = os.path.join(d, name + ".toml")
        if os.path.isfile(c):
            return os.path.normpath(c)
    raise SpecError(f"{text}: no such spec file, and no shipped spec of that name (shipped: "
                    f"{', '.join(shipped_specs()) or 'none found'})")


class Progress:
    """A one-line progress bar on stderr, drawn only when stderr is a terminal."""

    def __init__(self, total: int, label: str, stream=None):
        self.stream = stream or sys.stderr
        self.enabled = self.stream.isatty() and total > 0
        self.total = total
        self.label = label
        self._last = 0.0

    def __call__(self, done: int, info: str = "") -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if done < self.total and now - self._last < 0.05:
            return
        self._last = now
        width = 30
        filled = int(width * min(done, self.total) / self.total)
        self.stream.write(f"\r{self.label} [{'#' * filled}{'.' * (width - filled)}] {done}/{self.total} {info}")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\r" + " " * 79 + "\r")
            self.stream.flush()


def print_json(obj) -> None:
    print(json.dumps(obj, indent=2, allow_nan=False))


def parse_option(text: str):
    """``KEY=VALUE`` with VALUE read as a TOML scalar (number, bool, string)."""
    import tomllib

    from ..errors import SpecError

    if "=" not in text:
        raise SpecError(f"--option {text}: expected KEY=VALUE")
    key, value = text.split("=", 1)
    try:
        parsed = tomllib.loads(f"v = {value}")["v"]
    except tomllib.TOMLDecodeError:
        parsed = value
    except ValueError:   # an integer of more than 4,300 digits
        raise SpecError(f"--option {text[:40]}...: the number is too large") from None
    return key.strip(), parsed


def recorded_dtm(mission, file: str):
    """The DTM a mission file records (a .plan's ``nicaMission.dtm``, formats/plan.py): ``(dtm, note)`` with
    ``dtm`` a path or the tuple of a mosaic's tiles, or None when the file records none. Each file is looked
    for at its recorded relative path (against the plan's folder), then at its absolute one, and must be the
    file recorded (size and SHA-256): a missing or changed DTM is a one-line error that says to give --dtm."""
    import os

    from ..errors import TerrainError
    from ..formats.plan import DtmRecord, file_sha256

    record = mission.metadata.get("dtm")
    if not isinstance(record, DtmRecord):
        return None
    found = []
    for f in record.files:
        looked, changed = [], None
        for cand in dict.fromkeys(c for c in (f.relative, f.absolute) if c):
            looked.append(cand)
            if not os.path.isfile(cand):
                continue
            if os.path.getsize(cand) == f.size_bytes and file_sha256(cand) == f.sha256:
                found.append(cand)
                break
            changed = changed or cand
        else:
            if changed:
                raise TerrainError(f"{file}: the DTM it was planned on ({f.recorded}) has changed since the plan "
                                   f"was written ({changed}: size or SHA-256 differs); give --dtm to check it "
                                   "against a DTM anyway")
            raise TerrainError(f"{file}: the DTM it was planned on ({f.recorded}) is missing (looked at "
                               f"{' and '.join(looked)}); give --dtm")
    shown = ", ".join(os.path.relpath(p) if not os.path.relpath(p).startswith("../..") else p for p in found)
    note = f"DTM {shown} as recorded in {os.path.basename(file)} (no --dtm given)"
    return (found[0] if len(found) == 1 else tuple(found)), note
