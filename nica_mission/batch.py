"""Many routes planned at once: serially, over local processes or on a Dask cluster, with one outcome each.

Each route (:class:`~nica_mission.spec.Route`: a name and a mission spec) goes through
:func:`nica_mission.pipeline.plan_mission`, the same planning, conversion and validate gate as ``plan``. A
worker keeps its DTMs open (:class:`~nica_mission.terrain.TerrainSource`, one per DTM and thread: a
rasterio dataset is not for concurrent use) and reads only each route's window from them, so neither the
imports nor the opening of a raster are paid per route. A route draws its random numbers only from its spec's
seed, so where and in which order routes are planned changes nothing but the time: a batch over processes or
Dask equals the serial batch (:meth:`RouteOutcome.same_outcome`).

A route that fails (refused by the planner or the gate, a station off the DTM, even a bug) is an outcome with
its reason, never an exception that stops the other routes. Nothing here writes or prints.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field, replace

#: the summary table's columns, in order
COLUMNS = ("route", "origin", "destination", "feasible", "length_m", "flight_time_s", "min_clearance_m",
           "waypoints", "seconds", "refused")


@dataclass(frozen=True)
class RouteOutcome:
    """What became of one route: the mission when it passed every check, else why it was refused."""

    route: str
    origin: str
    destination: str
    feasible: bool
    mission: object | None = field(compare=False)
    summary: dict = field(compare=False)
    refused: str | None = None
    seconds: float = field(default=0.0, compare=False)

    def row(self) -> dict:
        """The route's line of the summary table (:data:`COLUMNS`)."""
        s = self.summary
        ok = self.feasible
        return {"route": self.route, "origin": self.origin, "destination": self.destination, "feasible": ok,
                "length_m": s.get("length_m") if ok else None,
                "flight_time_s": s.get("flight_time_s") if ok else None,
                "min_clearance_m": s.get("min_clearance_m") if ok else None,
                "waypoints": s.get("waypoints") if ok else None,
                "seconds": round(self.seconds, 3), "refused": self.refused}

    def same_outcome(self, other: "RouteOutcome") -> bool:
        """Equal in everything but the time taken (the mission items, the figures, the reason)."""
        def timeless(summary):
            return {k: v for k, v in summary.items() if k not in ("seconds", "optimizer_seconds")}

        # repr, not ==: the items hold NaN parameters (NaN != NaN), and a float's repr is exact
        return (self == other and timeless(self.summary) == timeless(other.summary)
                and repr(self.mission) == repr(other.mission))


_LOCAL = threading.local()


def _source(path: str):
    """This thread's open source of the DTM at ``path`` (opened on first use, kept for the next routes)."""
    from .terrain import open_source

    sources = getattr(_LOCAL, "sources", None)
    if sources is None:
        sources = _LOCAL.sources = {}
    if path not in sources:
        sources[path] = open_source(path)
    return sources[path]


def close_sources() -> None:
    """Close the DTMs this thread keeps open."""
    for source in getattr(_LOCAL, "sources", {}).values():
        source.close()
    _LOCAL.sources = {}


def plan_route(route) -> RouteOutcome:
    """Plan one route in this process (a worker's task); every failure becomes the outcome's reason."""
    from .errors import NicaError
    from .pipeline import plan_mission
    from .planner import load_terrain_for

    t0 = time.perf_counter()
    spec = route.spec
    try:
        terrain = load_terrain_for(spec, _source(spec.mission.dtm))
        planned = plan_mission(spec, terrain)
    except NicaError as exc:
        return RouteOutcome(route.name, route.origin, route.destination, False, None, {}, str(exc),
                            time.perf_counter() - t0)
    except Exception as exc:  # noqa: BLE001 - a bug in one route must not stop the others; it is reported
        return RouteOutcome(route.name, route.origin, route.destination, False, None, {},
                            f"internal error: {type(exc).__name__}: {exc}", time.perf_counter() - t0)
    reason = planned.refused
    if reason and planned.summary.get("violations"):
        reason += ": " + _violations_text(planned.summary["violations"])
    mission = planned.mission
    if mission is not None:  # the worker's leg reports and local arrays stay in the worker
        mission = replace(mission, metadata={})
    return RouteOutcome(route.name, route.origin, route.destination, planned.feasible, mission, planned.summary,
                        reason, time.perf_counter() - t0)


def _violations_text(violations: dict) -> str:
    parts = []
    for key, value in violations.items():
        if isinstance(value, str):
            parts.append(value)
        elif value > 0:
            parts.append(f"{key} {value:.3g}")
    return "; ".join(parts)


def plan_routes(routes, *, workers: int = 1, dask: str | None = None, progress=None, on_result=None,
                dask_timeout_s: float = 10.0) -> list[RouteOutcome]:
    """Every route's outcome, in the routes' order (see :func:`nica_mission.parallel.map_ordered` for
    ``workers``, ``dask``, ``progress(done, total)`` and ``on_result(index, outcome)``)."""
    from .parallel import map_ordered

    try:
        return map_ordered(plan_route, routes, workers=workers, dask=dask, progress=progress, on_result=on_result,
                           dask_timeout_s=dask_timeout_s)
    finally:
        close_sources()  # the serial case planned in this thread
