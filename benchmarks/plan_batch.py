"""plan-batch throughput: all pairs among 10 stations (90 routes) on the shipped N44W072 tile.

Runs ``nica-mission plan-batch missions/networks/white_mountains.toml`` three times as a user would (a whole
process each, summary and overview map included): serially, with ``--workers 2`` and on a Dask LocalCluster
(2 worker processes of 1 thread on 127.0.0.1, started here, the command given its address with ``--dask``).
Then it times ``nica-mission plan`` as separate processes on a sample of the same routes (the shell loop a
batch replaces) and prints:

* missions per second of each batch run, and that the three runs wrote the same files;
* the per-mission cost in the serial batch against one ``plan`` process per route;
* the projected time for 10,000 routes on N workers from the measured per-route cost and the 2-worker
  parallel efficiency (the routes are independent; a cluster adds its scheduling overhead per task, measured
  here on the LocalCluster).

Usage: ``python benchmarks/plan_batch.py [--sample 10]``. On the 2-core development machine the
whole benchmark takes about 5 minutes.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
NETWORK = os.path.join(REPO, "missions", "networks", "white_mountains.toml")


def cli(*args, timeout=3600):
    env = {**os.environ, "PYTHONPATH": REPO + os.pathsep + os.environ.get("PYTHONPATH", "")}
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "nica_mission", *args], capture_output=True, text=True,
                       timeout=timeout, env=env)
    return r, time.perf_counter() - t0


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    return json.dumps(v)  # a TOML basic string is a JSON string for these names and paths


def spec_toml(spec) -> str:
    """A route's spec as a TOML file ``plan`` reads back to the same spec (benchmark-only writer)."""
    import dataclasses

    lines = []
    for section in ("mission", "vehicle", "constraints", "planner", "output"):
        values = dataclasses.asdict(getattr(spec, section))
        values.update(values.pop("options", {}) or {})
        lines.append(f"[{section}]")
        lines += [f"{k} = {toml_value(v)}" for k, v in values.items() if v is not None]
    return "\n".join(lines) + "\n"


def batch(label, out, *extra):
    r, wall = cli("plan-batch", NETWORK, "-o", out, "--json", *extra)
    if r.returncode not in (0, 1):
        sys.exit(f"{label}: plan-batch failed ({r.returncode}): {r.stderr.strip()}")
    doc = json.loads(r.stdout)
    return {"label": label, "wall_s": wall, "doc": doc, "routes": doc["routes"], "planned": doc["planned"],
            "route_s": [row["seconds"] for row in doc["table"]]}


def same_files(a: str, b: str) -> bool:
    names = sorted(f for f in os.listdir(a) if f.endswith(".plan"))
    return names == sorted(f for f in os.listdir(b) if f.endswith(".plan")) and all(
        open(os.path.join(a, f), "rb").read() == open(os.path.join(b, f), "rb").read() for f in names)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sample", type=int, default=10, help="routes planned as separate plan processes")
    args = ap.parse_args()
    sys.path.insert(0, REPO)
    from nica_mission.spec import load_routes

    routes = load_routes(NETWORK)
    tmp = tempfile.mkdtemp(prefix="nica-plan-batch-")
    runs = [batch("serial", os.path.join(tmp, "serial")),
            batch("--workers 2", os.path.join(tmp, "workers"), "--workers", "2")]

    import distributed

    # The worker processes inherit this environment. Dask's nanny starts them with MALLOC_TRIM_THRESHOLD_
    # (distributed.nanny.pre-spawn-environ), which turns off glibc's dynamic mmap threshold: every numpy
    # temporary above 128 KiB is then mmap'ed and unmapped, and the planner ran 2-4x slower per route here.
    # A fixed mmap threshold of 16 MiB keeps the population-sized arrays on the heap.
    os.environ.setdefault("MALLOC_MMAP_THRESHOLD_", str(16 << 20))
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  protocol="tcp", dashboard_address=None) as cluster:
        runs.append(batch("Dask LocalCluster (2 x 1 thread)", os.path.join(tmp, "dask"), "--dask",
                          cluster.scheduler_address))

    step = max(1, len(routes) // args.sample + 1)  # not a multiple of the 9 routes per origin: a spread
    sample = routes[::step][:args.sample]
    plan_walls = []
    for r in sample:
        path = os.path.join(tmp, f"{r.name}.toml")
        with open(path, "w") as fh:
            fh.write(spec_toml(r.spec))
        res, wall = cli("plan", path, "-o", os.path.join(tmp, f"{r.name}.plan"))
        if res.returncode != 0:
            sys.exit(f"plan {r.name} failed: {res.stderr.strip()}")
        plan_walls.append(wall)
        same = open(os.path.join(tmp, f"{r.name}.plan"), "rb").read() == \
            open(os.path.join(tmp, "serial", f"{r.name}.plan"), "rb").read()
        if not same:
            sys.exit(f"plan {r.name}: the plan process wrote another mission than the batch")
    serial, two, dask = runs
    sample_names = {r.name for r in sample}
    batch_sample = [row["seconds"] for row in serial["doc"]["table"] if row["route"] in sample_names]

    print(f"plan-batch, {len(routes)} routes (all pairs of 10 stations, {os.path.relpath(NETWORK, REPO)}), "
          f"ICA population 100 x 200 iterations, seed 0; {os.cpu_count()} cores")
    print()
    print(f"{'run':<36} {'wall s':>8} {'missions/s':>11} {'s per route':>12} {'planned':>8} "
          f"{'same files as serial':>21}")
    for run in runs:
        same = same_files(os.path.join(tmp, "serial"), run["doc"]["output_dir"])
        print(f"{run['label']:<36} {run['wall_s']:>8.1f} {run['routes'] / run['wall_s']:>11.3f} "
              f"{statistics.mean(run['route_s']):>12.3f} {run['planned']:>5}/{run['routes']} {str(same):>21}")
    print("(s per route: each route's own time in its worker; above the serial figure, the workers slowed each "
          "other down: shared cores, memory bandwidth, other load)")
    per_route_serial = serial["wall_s"] / serial["routes"]
    mean_plan = statistics.mean(plan_walls)
    print()
    print(f"per mission, serial batch: {per_route_serial:.3f} s wall (whole command / routes; the routes' own "
          f"mean {statistics.mean(serial['route_s']):.3f} s)")
    print(f"per mission, one `nica-mission plan` process each ({len(sample)} routes sampled): "
          f"{mean_plan:.3f} s wall (median {statistics.median(plan_walls):.3f} s); the same routes in the "
          f"batch: {statistics.mean(batch_sample):.3f} s")
    print(f"  -> a batch costs {per_route_serial / mean_plan:.0%} of a plan process per mission; "
          f"{mean_plan - statistics.mean(batch_sample):.3f} s per mission is process start-up, imports and "
          "opening the DTM")
    eff2 = per_route_serial / (2 * two["wall_s"] / two["routes"])
    effd = per_route_serial / (2 * dask["wall_s"] / dask["routes"])
    route_cost = per_route_serial
    print(f"parallel efficiency on 2 workers: {eff2:.0%} (processes), {effd:.0%} (Dask)")
    print()
    print(f"projection for 10,000 routes from the measured per-route cost {route_cost:.3f} s (serial batch, "
          f"whole command) and the Dask efficiency {effd:.0%} (one core per worker):")
    for n in (1, 2, 8, 32, 128, 512):
        eff = 1.0 if n == 1 else effd
        t = 10_000 * route_cost / (n * eff)
        print(f"  {n:>4} workers: {t:>9,.0f} s ({t / 3600:5.2f} h)")
    print(f"(outputs in {tmp})")


if __name__ == "__main__":
    main()
