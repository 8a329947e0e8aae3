"""Pieces shared by the command modules: progress on a TTY, JSON output, default paths."""

from __future__ import annotations

import json
import os
import sys
import time

DEFAULT_SPEC = "north_tehran.toml"


def default_spec_path() -> str:
    """The shipped north Tehran spec: in ./missions, beside the source tree, or in the installed data."""
    from ..errors import SpecError

    here = os.path.dirname(os.path.abspath(__file__))
    candidates = [os.path.join("missions", DEFAULT_SPEC),
                  os.path.join(here, "..", "..", "missions", DEFAULT_SPEC),
                  os.path.join(sys.prefix, "share", "nica-mission", "missions", DEFAULT_SPEC)]
    for c in candidates:
        if os.path.isfile(c):
            return os.path.normpath(c)
    raise SpecError(f"no default spec found (looked for missions/{DEFAULT_SPEC}); give a spec path")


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
    return key.strip(), parsed
