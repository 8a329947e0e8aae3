"""argparse ``type=`` functions for the numbers the link commands take: one refusal, one line, exit 2.

``float("inf")``, ``float("nan")`` and negative numbers all parse as floats; as a timeout they mean "wait for
ever" or nothing at all, and a NaN slips through every ``<= 0`` check. These functions accept a finite number
in a stated range only, and say so through argparse (``error: argument --ack-timeout: ...``, exit 2).
"""

from __future__ import annotations

import argparse
import math

#: a day: no link timeout needs longer, and larger values overflow the waits they feed (threading, select)
MAX_SECONDS = 86400.0


def bounded_number(low_exclusive: float, high: float, unit: str = ""):
    """A ``type=`` function taking a finite number ``low_exclusive < v <= high``."""
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not math.isfinite(v) or not low_exclusive < v <= high:
            raise argparse.ArgumentTypeError(f"{text!r}: expected a finite number above {low_exclusive:g} and at "
                                             f"most {high:,.0f}{unit}")
        return v

    parse.__name__ = "number"
    return parse


def bounded_count(low: int, high: int):
    """A ``type=`` function taking a whole number ``low <= v <= high``."""
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
        if not low <= v <= high:
            raise argparse.ArgumentTypeError(f"{text!r}: expected {low}..{high}")
        return v

    parse.__name__ = "count"
    return parse


#: a timeout in seconds, and one in milliseconds (``--ack-timeout``, as QGC states it)
seconds = bounded_number(0.0, MAX_SECONDS, " s")
milliseconds = bounded_number(0.0, MAX_SECONDS * 1000.0, " ms")
