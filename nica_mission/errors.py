"""Typed errors. Everything a user can cause derives from :class:`NicaError`.

The CLI maps any ``NicaError`` to a one-line message and exit code 2; anything
else is a bug and keeps its traceback.
"""


class NicaError(Exception):
    """Root of every error caused by an input (spec, file, flag, DTM, link)."""


class SpecError(NicaError, ValueError):
    """A mission spec value or command-line override is invalid."""


class TerrainError(NicaError):
    """A DTM cannot be read or does not cover what it must."""


class MissionError(NicaError):
    """A mission cannot be built or does not satisfy the autopilot's rules."""


class FormatError(NicaError, ValueError):
    """A mission file (.plan, .waypoints, KML, GeoJSON) is malformed or unsupported."""


class LinkError(NicaError):
    """A MAVLink connection or mission transfer failed."""


class OptimizerError(NicaError, ValueError):
    """An unknown optimizer or option, or an invalid budget."""
