"""Issue 12, the files side: hostile inputs and faulty outputs give one line and exit 2, never a traceback, a
hang or a half-written file. Each test names the case of the issue it covers.

Faults are real: FIFOs and device nodes made with ``os.mkfifo`` / ``os.mknod``, a read-only and a full file
system as small tmpfs mounts (skipped where mounting is not allowed), a 1 GiB KMZ bomb, DTMs in a LOCAL_CS
and with SRTM voids written with rasterio.
"""

from __future__ import annotations

import contextlib
import json
import os
import stat
import subprocess
import sys
import time
import zipfile

import numpy as np
import pytest

from conftest import DEFAULT_DTM, DEFAULT_SPEC, REPO

ENV = {**os.environ, "PYTHONPATH": REPO}


def cli(*argv, timeout=120):
    """The command in its own process (a hang is a failure after ``timeout``, not a stuck suite)."""
    r = subprocess.run([sys.executable, "-m", "nica_mission", *map(str, argv)], capture_output=True, text=True,
                       env=ENV, timeout=timeout, cwd=REPO)
    return r.returncode, r.stdout, r.stderr


def one_line(err: str, *needles: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


def refused(argv, *needles, timeout=120):
    code, out, err = cli(*argv, timeout=timeout)
    assert code == 2, (code, out, err)
    return one_line(err, *needles)


@pytest.fixture(scope="module")
def plan_file(tmp_path_factory, default_mission):
    from nica_mission.formats import write_mission

    path = tmp_path_factory.mktemp("plan") / "north_tehran.plan"
    write_mission(path, default_mission)
    return str(path)


def _plan_doc(plan_file):
    with open(plan_file) as fh:
        return json.load(fh)


def _listing(folder):
    return sorted(os.listdir(folder))


@contextlib.contextmanager
def tmpfs(path, options: str):
    """A tmpfs mounted at ``path`` for the test (``ro`` or ``size=...``), always unmounted."""
    os.makedirs(path, exist_ok=True)
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(path)], capture_output=True,
                       text=True, timeout=20)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({r.stderr.strip() or r.returncode}): needs root")
    try:
        yield str(path)
    finally:
        subprocess.run(["umount", "-l", str(path)], capture_output=True, timeout=20)


def _fill(folder):
    """Fill a small file system to the last page."""
    fd = os.open(os.path.join(folder, "filler"), os.O_WRONLY | os.O_CREAT, 0o644)
    try:
        while True:
            os.write(fd, b"\0" * 4096)
    except OSError:
        pass
    finally:
        os.close(fd)


# ----- readers: numbers, nesting, archives -------------------------------------------------------------------
def test_plan_with_a_5000_digit_integer_is_one_line(tmp_path, plan_file):
    doc = _plan_doc(plan_file)
    doc["mission"]["cruiseSpeed"] = 777777
    text = json.dumps(doc).replace("777777", "9" * 5000, 1)
    assert "9" * 5000 in text
    bad = tmp_path / "big_int.plan"
    bad.write_text(text)
    refused(["validate", bad, "--dtm", DEFAULT_DTM], "big_int.plan", "cruiseSpeed")


def test_geojson_with_a_5000_digit_integer_is_one_line(tmp_path):
    bad = tmp_path / "big.geojson"
    bad.write_text('{"type": "LineString", "coordinates": [[' + "1" * 5000 + ', 35.8], [51.5, 35.9]]}')
    refused(["follow", bad, "--dtm", DEFAULT_DTM, "--clearance", 100, "-o", tmp_path / "o.plan"], "big.geojson")
    assert _listing(tmp_path) == ["big.geojson"]


@pytest.mark.parametrize("depth", [40, 100_000])
def test_deeply_nested_geojson_is_one_line(tmp_path, depth):
    """40 levels: past our walk's bound (32); 100,000: past the JSON parser's recursion (RecursionError)."""
    bad = tmp_path / "deep.geojson"
    bad.write_text('{"type": "GeometryCollection", "geometries": [' * depth + "]}" * depth)
    line = refused(["follow", bad, "--dtm", DEFAULT_DTM, "--clearance", 100, "-o", tmp_path / "o.plan"],
                   "deep.geojson")
    assert "nested" in line


def _kmz(path, kml=b'<kml><LineString><coordinates>51.5,35.8 51.5,35.9</coordinates></LineString></kml>',
         method=zipfile.ZIP_DEFLATED):
    with zipfile.ZipFile(path, "w", compression=method) as zf:
        zf.writestr("doc.kml", kml * 50)
    return path


def _patch(path, edit):
    data = bytearray(open(path, "rb").read())
    edit(data)
    open(path, "wb").write(bytes(data))


def test_damaged_kmz_is_one_line(tmp_path):
    """Corrupt deflate stream, an encrypted entry, an unknown compression method, a lying size header."""
    cases = {}
    p = _kmz(tmp_path / "corrupt.kmz")
    # the deflate data start after the 30-byte local header and the name; flip bits in the middle of them
    _patch(p, lambda d: d.__setitem__(slice(40, 48), bytes(b ^ 0xA5 for b in d[40:48])))
    cases[p] = ""
    p = _kmz(tmp_path / "encrypted.kmz")

    def encrypt(d):
        d[6] |= 1                                    # local header general-purpose flag bit 0: encrypted
        cd = d.rfind(b"PK\x01\x02")
        d[cd + 8] |= 1                               # and in the central directory
    _patch(p, encrypt)
    cases[p] = "encrypted"
    p = _kmz(tmp_path / "method.kmz")

    def method(d):
        d[8:10] = (99).to_bytes(2, "little")         # compression method 99 (AES / unknown)
        cd = d.rfind(b"PK\x01\x02")
        d[cd + 10:cd + 12] = (99).to_bytes(2, "little")
    _patch(p, method)
    cases[p] = "compression"
    p = _kmz(tmp_path / "lying.kmz")

    def lie(d):
        cd = d.rfind(b"PK\x01\x02")
        d[cd + 24:cd + 28] = (10).to_bytes(4, "little")   # uncompressed size: 10 bytes
        d[22:26] = (10).to_bytes(4, "little")
    _patch(p, lie)
    cases[p] = ""
    for path, needle in cases.items():
        line = refused(["follow", path, "--dtm", DEFAULT_DTM, "--clearance", 100, "-o", tmp_path / "o.plan"],
                       os.path.basename(path))
        assert needle.lower() in line.lower(), line
    assert not (tmp_path / "o.plan").exists()


def test_kmz_expanding_to_1_gib_is_refused_in_bounded_memory(tmp_path):
    """A 4.7 MB archive whose doc.kml inflates to 1 GiB: refused by its size, memory never near it."""
    bomb = tmp_path / "bomb.kmz"
    with zipfile.ZipFile(bomb, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
        with zf.open("doc.kml", "w") as fh:
            chunk = b" " * (1 << 24)
            for _ in range(64):
                fh.write(chunk)
    # The command's own peak: VmHWM of its process (ru_maxrss after vfork + exec also holds pytest's peak).
    code = ("import resource, sys\nfrom nica_mission.cli import main\nrc = main(sys.argv[1:])\n"
            "try:\n    hwm = [l for l in open('/proc/self/status') if l.startswith('VmHWM')][0].split()[1]\n"
            "except OSError:\n    hwm = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss\n"
            "print(hwm, file=sys.stdout)\nsys.exit(rc)")
    r = subprocess.run([sys.executable, "-c", code, "follow", str(bomb), "--dtm", DEFAULT_DTM, "--clearance", "100",
                        "-o", str(tmp_path / "o.plan")], capture_output=True, text=True, env=ENV, timeout=120)
    assert r.returncode == 2, r.stderr
    one_line(r.stderr, "bomb.kmz", "1,073,741,824 bytes")
    peak_mb = int(r.stdout.split()[-1]) / 1024
    assert peak_mb < 400, f"peak {peak_mb:.0f} MB"


def test_validate_of_a_fifo_does_not_block(tmp_path):
    fifo = tmp_path / "pipe.plan"
    os.mkfifo(fifo)
    t0 = time.monotonic()
    refused(["validate", fifo, "--dtm", DEFAULT_DTM], "pipe.plan", "FIFO", timeout=60)
    assert time.monotonic() - t0 < 30


def test_spec_that_is_a_fifo_does_not_block(tmp_path):
    fifo = tmp_path / "spec.toml"
    os.mkfifo(fifo)
    refused(["plan", fifo, "-o", tmp_path / "x.plan"], "spec.toml", "FIFO", timeout=60)


# ----- numbers the wire cannot carry ---------------------------------------------------------------------------
def _with_altitude(plan_file, tmp_path, value_text: str, name: str):
    doc = _plan_doc(plan_file)
    doc["mission"]["items"][2]["params"][6] = 12345.678901
    text = json.dumps(doc).replace("12345.678901", value_text, 1)
    path = tmp_path / name
    path.write_text(text)
    return path


def test_show_of_an_altitude_of_1e308_is_one_line(tmp_path, plan_file):
    path = _with_altitude(plan_file, tmp_path, "1e308", "huge.plan")
    refused(["show", path, "--dtm", DEFAULT_DTM, "-o", tmp_path / "huge.png"], "huge.plan", "float32")
    assert not (tmp_path / "huge.png").exists()


def test_validate_refuses_an_altitude_float32_cannot_hold(tmp_path, plan_file):
    path = _with_altitude(plan_file, tmp_path, "1e39", "e39.plan")
    refused(["validate", path, "--dtm", DEFAULT_DTM], "e39.plan", "mission item 3", "altitude", "float32")
    ok = _with_altitude(plan_file, tmp_path, "3.0e38", "e38.plan")   # float32 holds it: read (and judged)
    code, out, err = cli("validate", ok, "--dtm", DEFAULT_DTM)
    assert code in (0, 1) and "Traceback" not in err, err


def test_validate_notes_a_mission_bigger_than_a_pixhawk_stores(tmp_path, capsys, make_mission):
    """The note counts items, whatever their frame (cli/validate.py: wire.capacity_notes after the proof), so
    the mission is in the AMSL frame: 800 terrain-following legs proven against the DTM took 104 s of the
    suite for the same note (the terrain-frame proof has its own tests)."""
    from nica_mission.cli import main
    from nica_mission.formats import write_mission

    path = tmp_path / "long.plan"
    write_mission(path, make_mission(800, frame="amsl"))
    report = tmp_path / "r.json"
    code = main(["validate", str(path), "--dtm", DEFAULT_DTM, "--json", str(report)])
    out = capsys.readouterr().out
    assert code in (0, 1)
    assert "note: 803 items: more than the 650 that ArduCopter on a board with 16 KB" in out
    assert any("650" in n for n in json.loads(report.read_text())["files"][0]["notes"])
    small = tmp_path / "short.plan"
    write_mission(small, make_mission(20, frame="amsl"))
    main(["validate", str(small), "--dtm", DEFAULT_DTM])
    assert "650" not in capsys.readouterr().out


def _big_plan(path, n_items: int, plan_file):
    doc = _plan_doc(plan_file)
    wp = next(it for it in doc["mission"]["items"] if it["command"] == 16)
    items = doc["mission"]["items"]
    body = [dict(wp, doJumpId=k + 2) for k in range(n_items - 2)]
    doc["mission"]["items"] = [items[0], *body]   # takeoff, then waypoints
    path.write_text(json.dumps(doc))
    return path


def test_convert_of_70000_items_is_refused_and_65535_reads_back(tmp_path, plan_file, make_mission):
    big = _big_plan(tmp_path / "big.plan", 70_000, plan_file)   # with ArduPilot's home: 70,000 items
    t0 = time.monotonic()
    refused(["convert", big, tmp_path / "big.waypoints"], "big.plan", "70,000 mission items", "65,535")
    assert time.monotonic() - t0 < 30   # counted before the items are parsed
    assert not (tmp_path / "big.waypoints").exists()
    from nica_mission.formats import read_mission, write_mission

    edge = make_mission(65_532)   # home, takeoff, 65,532 waypoints, land: the most MISSION_COUNT announces
    assert len(edge.items) == 65_535
    write_mission(tmp_path / "edge.waypoints", edge)
    assert len(read_mission(tmp_path / "edge.waypoints").items) == 65_535
    with pytest.raises(Exception, match="65,536 mission items"):
        write_mission(tmp_path / "over.waypoints", make_mission(65_533))
    assert not (tmp_path / "over.waypoints").exists()


def test_follow_of_a_line_needing_more_items_than_mavlink_counts_is_refused(tmp_path):
    """The issue's 1e6-point line wrote 80,002 items; 66,000 zig-zag points (each a waypoint) are refused
    before the nodes and the proof (a 1e6-point line: 3 s). Nothing is written."""
    n = 66_000
    lat = np.linspace(35.80, 35.95, n)
    lon = np.linspace(51.40, 51.60, n) + 0.0005 * np.sin(np.arange(n) * 0.7)
    route = tmp_path / "line.geojson"
    route.write_text(json.dumps({"type": "LineString", "coordinates": np.c_[lon, lat].round(7).tolist()}))
    refused(["follow", route, "--dtm", DEFAULT_DTM, "--clearance", 100, "-o", tmp_path / "o.plan"],
            "line.geojson", "65,535", timeout=60)
    assert not (tmp_path / "o.plan").exists()


def test_wire_checks():
    from nica_mission.mission import MissionItem
    from nica_mission.wire import MAX_ITEMS, WireError, check_count, check_item, float32_ok

    assert float32_ok(float("nan")) and float32_ok(3.4e38) and not float32_ok(3.5e38)
    assert not float32_ok(float("inf")) and not float32_ok(1e39)
    check_item(MissionItem(0, 2, 183, x=2**31 - 1, y=-2**31, z=3.0e38), "ok")   # frame 2: x/y plain int32
    check_item(MissionItem(0, 0, 16, x=900_000_000, y=-1_800_000_000), "ok")     # frame 0: lat 90, lon -180
    for bad in (dict(x=2**31), dict(z=1e39), dict(param3=-1e300), dict(command=65536), dict(frame=256),
                dict(seq=MAX_ITEMS), dict(x=900_000_001), dict(y=1_800_000_001)):
        with pytest.raises(WireError):
            check_item(MissionItem(**{"seq": 0, "frame": 0, "command": 16, **bad}), "bad")
    check_count(MAX_ITEMS, "ok")
    with pytest.raises(WireError, match="65,536 mission items"):
        check_count(MAX_ITEMS + 1, "bad")


# ----- absurd values ---------------------------------------------------------------------------------------------
def _spec(tmp_path, extra: str = "", *, launch="[35.80, 51.47]", landing="[35.95, 51.45]", name="spec"):
    path = tmp_path / f"{name}.toml"
    path.write_text(f'[mission]\nname = "{name}"\ndtm = "{DEFAULT_DTM}"\nlaunch = {launch}\nlanding = {landing}\n'
                    + extra)
    return path


def test_iterations_1e9_is_refused_at_once(tmp_path):
    t0 = time.monotonic()
    refused(["plan", _spec(tmp_path, "[planner]\niterations = 1e9\n"), "-o", tmp_path / "x.plan"],
            "planner.iterations", "<= 20000")
    refused(["plan", DEFAULT_SPEC, "--iterations", "1000000000", "-o", tmp_path / "x.plan"], "iterations")
    assert time.monotonic() - t0 < 60 and not (tmp_path / "x.plan").exists()


def test_follow_clearance_1e9_is_refused(tmp_path):
    route = tmp_path / "r.geojson"
    route.write_text('{"type": "LineString", "coordinates": [[51.47, 35.80], [51.45, 35.95]]}')
    refused(["follow", route, "--dtm", DEFAULT_DTM, "--clearance", "1e9", "-o", tmp_path / "o.plan"],
            "--clearance", "10,000")
    refused(["validate", route, "--dtm", DEFAULT_DTM, "--clearance", "1e9"], "--clearance", "10,000")
    assert not (tmp_path / "o.plan").exists()


def test_launch_equal_to_landing_is_refused(tmp_path):
    refused(["plan", _spec(tmp_path, landing="[35.80, 51.47]"), "-o", tmp_path / "x.plan"],
            "mission.landing", "0.00 m from mission.launch")


def test_int16_dtm_with_srtm_voids_and_no_nodata_reads_them_as_void(tmp_path):
    import rasterio

    from nica_mission.terrain import open_source

    with rasterio.open(DEFAULT_DTM) as src:
        heights = src.read(1)
        profile = {k: src.profile[k] for k in ("driver", "height", "width", "count", "dtype", "crs", "transform")}
    assert profile["dtype"] == "int16"
    heights = heights.copy()
    heights[10:20, 30:40] = -32768
    path = tmp_path / "voids.tif"
    with rasterio.open(path, "w", nodata=None, **profile) as dst:
        dst.write(heights, 1)
    with rasterio.open(path) as ds:
        assert ds.nodata is None
    with open_source(path) as source:
        h = source.read()
        assert np.isnan(h[10:20, 30:40]).all() and np.isfinite(h[:10]).all()
        low, _ = source.height_range_m
        assert low == heights[heights != -32768].min() > -500


# ----- LOCAL_CS DTMs -----------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def local_cs_dtm(tmp_path_factory):
    import rasterio
    from rasterio.crs import CRS

    folder = tmp_path_factory.mktemp("dtms")
    with rasterio.open(DEFAULT_DTM) as src:
        heights = src.read(1)
        profile = {k: src.profile[k] for k in ("driver", "height", "width", "count", "dtype", "transform")}
    wkt = 'LOCAL_CS["site grid",LOCAL_DATUM["site",0],UNIT["metre",1],AXIS["X",EAST],AXIS["Y",NORTH]]'
    path = folder / "a_site_grid.tif"
    with rasterio.open(path, "w", crs=CRS.from_wkt(wkt), **profile) as dst:
        dst.write(heights, 1)
    return str(path)


def test_local_cs_dtm_is_one_line(local_cs_dtm, plan_file):
    refused(["validate", plan_file, "--dtm", local_cs_dtm], "a_site_grid.tif", "not tied to the Earth")


def test_local_cs_dtm_in_a_folder_is_skipped_and_the_others_answer(tmp_path, local_cs_dtm, plan_file):
    import shutil

    folder = tmp_path / "dtms"
    folder.mkdir()
    shutil.copy(local_cs_dtm, folder)
    shutil.copy(DEFAULT_DTM, folder)
    code, out, err = cli("validate", plan_file, "--dtm", folder)
    assert code == 0, err
    one_line(err, "a_site_grid.tif", "not tied to the Earth", "skipped")
    assert "OK" in out


# ----- outputs -----------------------------------------------------------------------------------------------------
def test_plan_refuses_bad_outputs_before_planning(tmp_path):
    """-o x.foo, -o /dev/full, -o onto a directory, --plot x.gif: refused in seconds (the optimisation takes
    longer), nothing written."""
    (tmp_path / "dir.plan").mkdir()
    for argv, needle in ((["-o", tmp_path / "x.foo"], ".foo"), (["-o", "/dev/full"], "without extension"),
                         (["-o", tmp_path / "dir.plan"], "is a directory"),
                         (["-o", tmp_path / "m.plan", "--plot", tmp_path / "p.gif"], "image type")):
        t0 = time.monotonic()
        refused(["plan", DEFAULT_SPEC, "--iterations", "20000", *argv], needle)
        assert time.monotonic() - t0 < 30
    assert _listing(tmp_path) == ["dir.plan"]


def test_output_onto_a_device_or_fifo_is_refused_and_left_alone(tmp_path, plan_file):
    fifo = tmp_path / "fifo.waypoints"
    os.mkfifo(fifo)
    refused(["convert", plan_file, fifo], "fifo.waypoints", "is a FIFO", timeout=60)
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
    dev = tmp_path / "null.waypoints"
    try:
        os.mknod(dev, stat.S_IFCHR | 0o666, os.makedev(1, 3))   # a /dev/null under a mission's name
    except PermissionError:
        pytest.skip("mknod needs root")
    refused(["convert", plan_file, dev], "null.waypoints", "character device")
    assert stat.S_ISCHR(os.lstat(dev).st_mode)
    link = tmp_path / "to_null.plan"
    os.symlink("/dev/null", link)
    refused(["follow", plan_file, "--dtm", DEFAULT_DTM, "--clearance", 50, "-o", link], "character device",
            "/dev/null")
    assert os.path.islink(link) and os.readlink(link) == "/dev/null"


def test_output_through_a_symlink_replaces_its_target_and_keeps_the_link(tmp_path, plan_file):
    target = tmp_path / "real.waypoints"
    target.write_text("old\n")
    link = tmp_path / "current.waypoints"
    os.symlink("real.waypoints", link)
    code, out, err = cli("convert", plan_file, link)
    assert code == 0, err
    assert os.path.islink(link) and os.readlink(link) == "real.waypoints"
    assert target.read_text().startswith("QGC WPL 110")
    assert _listing(tmp_path) == ["current.waypoints", "real.waypoints"]


def test_existing_modes_are_kept_and_read_only_files_are_not_silently_made_writable(tmp_path, plan_file):
    out = tmp_path / "m.waypoints"
    out.write_text("old\n")
    os.chmod(out, 0o640)
    assert cli("convert", plan_file, out)[0] == 0
    assert stat.S_IMODE(os.stat(out).st_mode) == 0o640
    os.chmod(out, 0o400)
    code, _, err = cli("convert", plan_file, out)
    if os.geteuid() == 0:   # root may write a 0400 file (as a shell's > does); it stays 0400
        assert code == 0, err
    else:
        assert code == 2 and "read-only (mode 0400)" in one_line(err)
    assert stat.S_IMODE(os.stat(out).st_mode) == 0o400


def test_new_files_of_every_kind_get_the_usual_mode(tmp_path, plan_file):
    """Missions, JSON, PNG (benchmark's, once 0600): 0666 less the umask, not mkstemp's 0600."""
    old = os.umask(0o022)
    try:
        cli("convert", plan_file, tmp_path / "m.waypoints")
        cli("validate", plan_file, "--dtm", DEFAULT_DTM, "--json", tmp_path / "v.json")
        code, _, err = cli("benchmark", "functions", "--runs", 1, "--iterations", 2, "--population", 10,
                           "--functions", "F1", "--algorithms", "ga", "--plots", tmp_path, "--json",
                           tmp_path / "b.json")
        assert code == 0, err
    finally:
        os.umask(old)
    names = ["m.waypoints", "v.json", "b.json", "convergence_F1.png"]
    assert {n: oct(stat.S_IMODE(os.stat(tmp_path / n).st_mode)) for n in names} == {n: "0o644" for n in names}


def test_mission_name_escaping_the_folder_is_refused(tmp_path):
    work = tmp_path / "a" / "b"
    work.mkdir(parents=True)
    for name in ("../../escape", str(tmp_path / "abs")):
        spec = tmp_path / "evil.toml"
        spec.write_text(f'[mission]\nname = "{name}"\ndtm = "{DEFAULT_DTM}"\nlaunch = [35.80, 51.47]\n'
                        'landing = [35.95, 51.45]\n')
        r = subprocess.run([sys.executable, "-m", "nica_mission", "plan", str(spec)], capture_output=True,
                           text=True, env=ENV, cwd=work, timeout=120)
        assert r.returncode == 2
        one_line(r.stderr, "mission.name", "not a plain file name")
    assert _listing(tmp_path) == ["a", "evil.toml"] and _listing(work) == []


# every command's outputs: (argv builder given the output folder, what is written there)
def _write_commands(plan_file):
    geo = os.path.join(REPO, "tests", "data", "routes", "tochal_ridge.kml")   # over the default DTM
    return {
        "plan": lambda d: ["plan", DEFAULT_SPEC, "-o", f"{d}/m.plan"],
        "plan --plot": lambda d: ["plan", DEFAULT_SPEC, "-o", f"{d}/../m.plan", "--plot", f"{d}/p.png"],
        "follow": lambda d: ["follow", geo, "--dtm", DEFAULT_DTM, "--clearance", "100", "-o", f"{d}/f.plan"],
        "validate --json": lambda d: ["validate", plan_file, "--dtm", DEFAULT_DTM, "--json", f"{d}/v.json"],
        "show -o": lambda d: ["show", plan_file, "--dtm", DEFAULT_DTM, "-o", f"{d}/s.png"],
        "convert": lambda d: ["convert", plan_file, f"{d}/c.waypoints"],
        "benchmark --json": lambda d: ["benchmark", "functions", "--runs", "1", "--iterations", "2", "--population",
                                       "10", "--functions", "F1", "--algorithms", "ga", "--no-plots", "--json",
                                       f"{d}/b.json"],
        "benchmark --plot": lambda d: ["benchmark", "functions", "--runs", "1", "--iterations", "2",
                                       "--population", "10", "--functions", "F1", "--algorithms", "ga", "--plots",
                                       d],
        "plan-batch": lambda d: ["plan-batch", DEFAULT_SPEC, "-o", f"{d}/batch"],
    }


_COMMANDS = ["plan", "plan --plot", "follow", "validate --json", "show -o", "convert", "benchmark --json",
             "benchmark --plot", "plan-batch"]


@pytest.mark.parametrize("command", _COMMANDS)
def test_read_only_file_system_is_refused_before_the_work(tmp_path, plan_file, command):
    mnt = tmp_path / "ro"
    with tmpfs(mnt, "ro,size=1m") as folder:
        t0 = time.monotonic()
        code, out, err = cli(*_write_commands(plan_file)[command](folder))
        assert code == 2, (out, err)
        one_line(err, "not writable" if command != "plan-batch" else "batch")
        assert _listing(folder) == []
    assert not (tmp_path / "m.plan").exists()   # plan --plot: no mission written either
    assert time.monotonic() - t0 < 60


@pytest.mark.parametrize("command", _COMMANDS)
def test_full_disk_is_one_line_and_leaves_nothing_half_written(tmp_path, plan_file, command):
    mnt = tmp_path / "full"
    with tmpfs(mnt, "size=256k") as folder:
        if command == "plan-batch":
            os.mkdir(os.path.join(folder, "batch"))
        _fill(folder)
        before = _listing(folder)
        code, out, err = cli(*_write_commands(plan_file)[command](folder), timeout=300)
        assert code == 2, (out, err)
        line = err.strip().splitlines()[-1]
        assert "No space left on device" in line and "Traceback" not in err, err
        assert _listing(folder) == before   # no temporary file, no partial output
        # plan --plot draws first: a figure that cannot be written leaves no mission beside it
        assert not (tmp_path / "m.plan").exists()
        if command == "plan-batch":
            assert os.listdir(os.path.join(folder, "batch")) == []


def test_plan_upload_with_a_bad_serve_terrain_dtm_is_refused_before_planning(tmp_path):
    """`plan --upload URL --serve-terrain BAD.tif` used to plan and write the mission, then exit 2."""
    t0 = time.monotonic()
    refused(["plan", DEFAULT_SPEC, "-o", tmp_path / "m.plan", "--upload", "udpout:127.0.0.1:14999",
             "--serve-terrain", tmp_path / "missing.tif"], "--serve-terrain", "missing.tif")
    assert time.monotonic() - t0 < 30 and _listing(tmp_path) == []


def test_writers_refuse_what_the_readers_refuse(tmp_path, make_mission):
    """What ``download`` once wrote and ``convert``/``validate`` then refused: lat 1e30, lat 214.748, a null
    altitude on a global frame, frame 99, an empty PX4 mission. The writer now refuses each, naming it."""
    from dataclasses import replace

    from nica_mission.errors import FormatError
    from nica_mission.formats import read_mission, write_mission
    from nica_mission.mission import Mission

    base = make_mission(3)
    items = list(base.items)

    def with_item(**changes):
        return replace(base, items=tuple(items[:2] + [replace(items[2], **changes)] + items[3:]))

    cases = {"lat 1e30": with_item(x=int(1e37)), "lat 214.748": with_item(x=2_147_480_000),
             "null altitude": with_item(z=float("nan")), "frame 99": with_item(frame=99),
             "empty": Mission(items=(), home=(35.8, 51.5, 1600.0), autopilot="px4")}
    for label, mission in cases.items():
        for ext in (".plan", ".waypoints"):
            out = tmp_path / f"m{ext}"
            with pytest.raises(FormatError) as info:
                write_mission(out, mission)
            assert "\n" not in str(info.value) and str(out) in str(info.value), label
            assert not out.exists(), label
    write_mission(tmp_path / "ok.plan", base)   # and what is written reads back
    assert len(read_mission(tmp_path / "ok.plan").items) == len(base.items)


def test_wire_refusal_is_the_links_question(make_mission):
    from dataclasses import replace

    from nica_mission.wire import refusal

    m = make_mission(3)
    assert refusal(m.items) is None
    bad = list(m.items)
    bad[2] = replace(bad[2], z=1e39)
    why = refusal(bad, "upload")
    assert why.startswith("upload: item seq 2: altitude 1e+39 cannot be sent") and "\n" not in why
