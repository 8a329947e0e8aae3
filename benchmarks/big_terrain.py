"""Big terrain: time and peak memory of ``plan`` and ``validate`` on a 3601 x 3601 tile and a 4-tile mosaic.

The tile is the shipped SRTM 3" tile N44W072 resampled to 1 arc-second (3601 x 3601, bilinear, int16 with
the SRTM nodata, deflate, 256 x 256 blocks: the layout of a Copernicus GLO-30 or SRTM 1" tile). The mosaic
is that tile and three copies of it placed as its neighbours N44W071, N45W072 and N45W071 (the same terrain
repeated: only the shipped data are used), given to the specs as a list of tiles (``dtm = [...]``, one VRT
mosaic through :mod:`nica_mission.mosaic`), 7201 x 7201 cells. Each command runs as its own process, timed from start to exit, and its
peak resident memory is the kernel's figure for that process (``getrusage``'s ``ru_maxrss``, read by the
process itself at exit).

Missions: the default mission (north Tehran, GLOBE 30") as the reference; on the tile and on the mosaic a
short mission (about 6 km) and the 47 km Franconia -> Gorham flight; on the mosaic a 40 km mission that
crosses both tile edges. ``--before TREE`` also runs a source tree without window reads (e.g. an export of
an earlier commit) on the tile, for comparison.

Usage: ``python benchmarks/big_terrain.py [--keep DIR] [--before TREE]``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SRC = os.path.join(REPO, "dtm", "n44w072_srtm3.tif")
ARCSEC = 1.0 / 3600.0


def make_tile(path: str) -> None:
    import rasterio
    from rasterio.enums import Resampling
    from rasterio.transform import from_origin

    with rasterio.open(SRC) as src:
        prof = src.profile.copy()
        data = src.read(1, out_shape=(3601, 3601), resampling=Resampling.bilinear)
    left, top = -72.0 - ARCSEC / 2, 45.0 + ARCSEC / 2   # SRTM/GLO-30: cell centres on whole arc-seconds
    prof.update(width=3601, height=3601, transform=from_origin(left, top, ARCSEC, ARCSEC), tiled=True,
                blockxsize=256, blockysize=256, compress="deflate")
    with rasterio.open(path, "w", **prof) as dst:
        dst.write(data, 1)


def make_neighbour(tile: str, path: str, dlat: int, dlon: int) -> None:
    import rasterio
    from rasterio.transform import from_origin

    with rasterio.open(tile) as src:
        prof = src.profile.copy()
        t = src.transform
        data = src.read(1)
    prof.update(transform=from_origin(t.c + dlon, t.f + dlat, ARCSEC, ARCSEC))
    with rasterio.open(path, "w", **prof) as dst:
        dst.write(data, 1)


def make_crop(tile: str, path: str, south: float, west: float, north: float, east: float) -> None:
    """The cells of ``tile`` within a lat/lon box, as a small GeoTIFF: the same mission on a small DTM."""
    import rasterio
    from rasterio.windows import from_bounds

    with rasterio.open(tile) as src:
        w = from_bounds(west, south, east, north, src.transform).round_offsets().round_lengths()
        prof = src.profile.copy()
        prof.update(width=w.width, height=w.height, transform=src.window_transform(w))
        with rasterio.open(path, "w", **prof) as dst:
            dst.write(src.read(1, window=w), 1)


def spec(path: str, dtm, name: str, launch, landing) -> str:
    dtm_toml = f'"{dtm}"' if isinstance(dtm, str) else "[" + ", ".join(f'"{t}"' for t in dtm) + "]"
    with open(path, "w") as fh:
        fh.write(f"""[mission]
name = "{name}"
dtm = {dtm_toml}
launch = [{launch[0]}, {launch[1]}]
landing = [{landing[0]}, {landing[1]}]

[vehicle]
type = "multirotor"
cruise_speed_mps = 15.0
climb_rate_mps = 5.0
descent_rate_mps = 3.0

[constraints]
clearance_m = 100.0
max_turn_deg = 60.0
ceiling_amsl_m = 2400.0
takeoff_agl_m = 120.0

[output]
frame = "amsl"
autopilot = "ardupilot"
waypoint_tolerance_m = 15.0
""")
    return path


# The command in a process that reports its own peak resident memory (getrusage's ru_maxrss, KiB) at exit.
_WRAPPER = """
import atexit, resource, sys
def _report():
    r = resource.getrusage(resource.RUSAGE_SELF)
    sys.stderr.write("\\nPEAK_KIB %d\\nCPU_S %.3f\\n" % (r.ru_maxrss, r.ru_utime + r.ru_stime))
atexit.register(_report)
from nica_mission.cli import main
sys.exit(main(sys.argv[1:]))
"""


def measure(args, tree=REPO, timeout=900):
    """(seconds, peak RSS MiB, exit code, last line of output, CPU seconds) of one command as its own process
    (the CPU seconds, user + system, are what a loaded machine's wall time hides)."""
    env = {**os.environ, "PYTHONPATH": tree}
    t0 = time.perf_counter()
    try:
        # cwd: not the repository, whose package ``python -c`` would import before the tree asked for
        r = subprocess.run([sys.executable, "-c", _WRAPPER, *args], env=env, capture_output=True, text=True,
                           timeout=timeout, cwd=tempfile.gettempdir())
    except subprocess.TimeoutExpired:
        return float(timeout), float("nan"), "timeout", "", float("nan")
    seconds = time.perf_counter() - t0
    peak = [int(line.split()[1]) for line in r.stderr.splitlines() if line.startswith("PEAK_KIB ")]
    cpu = [float(line.split()[1]) for line in r.stderr.splitlines() if line.startswith("CPU_S ")]
    text = [line for line in (r.stdout + r.stderr).splitlines()
            if line.strip() and not line.startswith(("PEAK_KIB", "CPU_S"))]
    return (seconds, (peak[-1] / 1024.0 if peak else float("nan")), r.returncode, text[-1] if text else "",
            cpu[-1] if cpu else float("nan"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--keep", metavar="DIR", help="build the rasters in DIR (kept; reused when present)")
    ap.add_argument("--before", metavar="TREE", help="also run this source tree on the tile, for comparison")
    args = ap.parse_args()
    sys.path.insert(0, REPO)
    work = args.keep or tempfile.mkdtemp(prefix="nica-big-terrain-")
    os.makedirs(work, exist_ok=True)
    tile = os.path.join(work, "n44w072_1s.tif")
    t0 = time.perf_counter()
    if not os.path.exists(tile):
        make_tile(tile)
    tiles = [(tile, 0, 0)]
    for name, dlat, dlon in (("n44w071_1s.tif", 0, 1), ("n45w072_1s.tif", 1, 0), ("n45w071_1s.tif", 1, 1)):
        path = os.path.join(work, name)
        if not os.path.exists(path):
            make_neighbour(tile, path, dlat, dlon)
        tiles.append((path, dlat, dlon))
    mosaic = [t for t, _, _ in tiles]  # a spec's list of tiles: one VRT mosaic (nica_mission.mosaic)
    print(f"rasters in {work} ({time.perf_counter() - t0:.1f} s): tile 3601 x 3601, mosaic of 4 tiles "
          "7201 x 7201")

    short = ((44.2580, -71.4400), (44.2800, -71.3700))        # Bretton Woods to the Mt Washington road, ~6 km
    long = ((44.2270, -71.7470), (44.3900, -71.1750))         # Franconia to Gorham, ~47 km
    crossing = ((44.8600, -71.2000), (45.1200, -70.8200))     # across the 45 N and 71 W tile edges, ~40 km
    crop = os.path.join(work, "crop_6km.tif")  # the short mission's surroundings only (0.1 x 0.15 deg)
    make_crop(tile, crop, 44.22, -71.48, 44.32, -71.33)
    cases = [("default mission (GLOBE 30\", 84 x 108)", None, None),
             ("crop 361 x 541 of the tile, 6 km", crop, short)]
    for label, dtm in (("tile 3601^2", tile), ("mosaic 7201^2", mosaic)):
        cases.append((f"{label}, 6 km", dtm, short))
        cases.append((f"{label}, 47 km", dtm, long))
    cases.append(("mosaic 7201^2, 40 km across tile edges", mosaic, crossing))

    print()
    print(f"{'case':<44} {'plan s':>7} {'cpu s':>6} {'plan MiB':>9} {'validate s':>11} {'cpu s':>6} "
          f"{'validate MiB':>13}")
    rows = []
    for i, (label, dtm, ends) in enumerate(cases):
        out = os.path.join(work, f"case{i}.plan")
        if dtm is None:
            plan_args = ["plan", "-o", out]
            val_args = ["validate", out, "--spec", os.path.join(REPO, "missions", "north_tehran.toml")]
        else:
            sp = spec(os.path.join(work, f"case{i}.toml"), dtm, f"case{i}", *ends)
            plan_args = ["plan", sp, "-o", out]
            val_args = ["validate", out, "--spec", sp]
        ps, pm, pc, pl, pcpu = measure(plan_args)
        vs, vm, vc, vl, vcpu = measure(val_args) if pc == 0 else (float("nan"), float("nan"), "-", "", float("nan"))
        rows.append((label, ps, pm, vs, vm, pcpu))
        note = "" if pc == 0 and vc == 0 else f"   (plan exit {pc}: {pl}; validate exit {vc}: {vl})"
        print(f"{label:<44} {ps:>7.2f} {pcpu:>6.2f} {pm:>9.0f} {vs:>11.2f} {vcpu:>6.2f} {vm:>13.0f}{note}",
              flush=True)
    if args.before:
        for i, label in ((2, "tile 3601^2, 6 km"), (3, "tile 3601^2, 47 km")):
            sp = os.path.join(work, f"case{i}.toml")
            ps, pm, pc, pl, pcpu = measure(["plan", sp, "-o", os.path.join(work, "before.plan")], tree=args.before)
            vs, vm, vc, vl, vcpu = measure(["validate", os.path.join(work, f"case{i}.plan"), "--spec", sp],
                                           tree=args.before)
            print(f"{'before (whole raster): ' + label:<44} {ps:>7.2f} {pcpu:>6.2f} {pm:>9.0f} {vs:>11.2f} "
                  f"{vcpu:>6.2f} {vm:>13.0f}   (plan exit {pc}, validate exit {vc})", flush=True)
    ref, crop_s, ref_cpu = rows[0][1], rows[1][1], rows[0][5]
    print()
    for label, ps, _, _, _, pcpu in rows[1:]:
        print(f"{label:<44} plan takes {ps / ref:.2f}x the default mission's time ({pcpu / ref_cpu:.2f}x its CPU "
              "time)" + (f", {ps / crop_s:.2f}x the 6 km mission's on the crop" if "6 km" in label else ""))


if __name__ == "__main__":
    main()
