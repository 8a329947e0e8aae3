"""The link's question before the first byte of a transfer is sent: can every number travel?

The one check of the numbers MISSION_COUNT and MISSION_ITEM_INT carry is :mod:`nica_mission.wire` (readers,
writers and the link share it); an upload that met a value outside its field half-way would leave the vehicle
with part of the mission, so the whole transfer is checked first and nothing is sent when it fails.
"""

from __future__ import annotations

from ..errors import MissionError
from ..wire import refusal as wire_refusal

__all__ = ["check_wire", "wire_refusal"]


def check_wire(items, what: str = "the mission") -> None:
    """Raise :class:`MissionError` (nothing sent) when :func:`wire_refusal` finds a field that cannot travel."""
    why = wire_refusal(items, what)
    if why is not None:
        raise MissionError(f"{why}: nothing sent")
