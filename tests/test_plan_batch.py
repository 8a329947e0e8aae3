"""plan-batch: routes from network specs, serial = processes = Dask, failures reported, the gate kept."""

import csv
import json
import os
import subprocess
import sys

import pytest

from conftest import REPO
from nica_mission.errors import SpecError
from nica_mission.spec import load_routes, load_spec

N44 = f"{REPO}/dtm/n44w072_srtm3.tif"
STATIONS = """stations = [
    { name = "franconia", position = [44.2270, -71.7470] },
    { name = "bretton_woods", position = [44.2580, -71.4400] },
    { name = "pinkham_notch", position = [44.2570, -71.2530] },
]"""


def network(tmp_path, network_table: str, *, extra: str = "", name="net") -> str:
    p = tmp_path / f"{name}.toml"
    p.write_text(f'[mission]\nname = "{name}"\ndtm = "{N44}"\n{extra}\n[network]\n{network_table}\n'
                 "[planner]\npopulation = 16\niterations = 12\n")
    return str(p)


def run_cli(*args, cwd, timeout=240):
    env = {**os.environ, "PYTHONPATH": REPO}
    return subprocess.run([sys.executable, "-m", "nica_mission", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=timeout, env=env)


# ----- the spec ----------------------------------------------------------------------------------------------
def test_all_pairs_and_hub_and_spoke_routes(tmp_path):
    routes = load_routes(network(tmp_path, f'pattern = "all_pairs"\n{STATIONS}'))
    assert [r.name for r in routes] == [
        "franconia-to-bretton_woods", "franconia-to-pinkham_notch", "bretton_woods-to-franconia",
        "bretton_woods-to-pinkham_notch", "pinkham_notch-to-franconia", "pinkham_notch-to-bretton_woods"]
    r = routes[1]
    assert (r.origin, r.destination, r.group) == ("franconia", "pinkham_notch", "net")
    assert r.spec.mission.launch == (44.2270, -71.7470) and r.spec.mission.landing == (44.2570, -71.2530)
    assert r.spec.mission.name == r.name and r.spec.planner.population == 16
    one_way = load_routes(network(tmp_path, f'pattern = "all_pairs"\none_way = true\n{STATIONS}'))
    assert len(one_way) == 3
    hub = load_routes(network(tmp_path, f'pattern = "hub_and_spoke"\nhub = "pinkham_notch"\n{STATIONS}'))
    assert [r.name for r in hub] == ["pinkham_notch-to-franconia", "pinkham_notch-to-bretton_woods",
                                     "franconia-to-pinkham_notch", "bretton_woods-to-pinkham_notch"]
    shipped = load_routes(f"{REPO}/missions/networks/white_mountains.toml")
    assert len(shipped) == 90 and len({r.name for r in shipped}) == 90
    single = load_routes(f"{REPO}/missions/damavand.toml")
    assert len(single) == 1 and single[0].name == "damavand"


@pytest.mark.parametrize("table, extra, message", [
    (f'pattern = "all_pairs"\ncolour = 1\n{STATIONS}', "", "network.colour: unknown key"),
    (f'pattern = "ring"\n{STATIONS}', "", "network.pattern: expected one of all_pairs, hub_and_spoke"),
    (STATIONS, "", "network.pattern: missing"),
    (f'pattern = "hub_and_spoke"\n{STATIONS}', "", "network.hub: missing"),
    (f'pattern = "hub_and_spoke"\nhub = "paris"\n{STATIONS}', "", "network.hub: 'paris' is not a station"),
    (f'pattern = "all_pairs"\nhub = "franconia"\n{STATIONS}', "", "network.hub: only for pattern"),
    (f'pattern = "all_pairs"\none_way = "yes"\n{STATIONS}', "", "network.one_way: expected true or false"),
    ('pattern = "all_pairs"\nstations = [{ name = "a", position = [44.2, -71.5] }]', "",
     "network.stations: expected a list of at least 2"),
    ('pattern = "all_pairs"\nstations = [{ name = "a/b", position = [44.2, -71.5] }, '
     '{ name = "c", position = [44.3, -71.5] }]', "", r"network.stations\[0\].name: expected a name of letters"),
    ('pattern = "all_pairs"\nstations = [{ name = "a", position = [44.2, -71.5] }, '
     '{ name = "A", position = [44.3, -71.5] }]', "", r"network.stations\[1\].name: 'A' is already"),
    ('pattern = "all_pairs"\nstations = [{ name = "a", position = [44.2, -71.5] }, '
     '{ name = "b", position = [44.2, -71.5] }]', "", r"network.stations\[1\].position: .* already the position"),
    ('pattern = "all_pairs"\nstations = [{ name = "a", position = [44.2, -71.5], alt = 3 }, '
     '{ name = "b", position = [44.3, -71.5] }]', "", r"network.stations\[0\].alt: unknown key"),
    ('pattern = "all_pairs"\nstations = [{ name = "a", position = [94.2, -71.5] }, '
     '{ name = "b", position = [44.3, -71.5] }]', "", r"network.stations\[0\].position\[0\] \(lat\): must be"),
    (f'pattern = "all_pairs"\n{STATIONS}', "launch = [44.2, -71.5]", "mission.launch: a network's routes"),
])
def test_network_spec_errors_name_the_key(tmp_path, table, extra, message):
    with pytest.raises(SpecError, match=message):
        load_routes(network(tmp_path, table, extra=extra))


def test_a_network_spec_is_not_a_plan_spec(tmp_path):
    with pytest.raises(SpecError, match=r"\[network\]: a network of routes; plan it with plan-batch"):
        load_spec(network(tmp_path, f'pattern = "all_pairs"\n{STATIONS}'))


# ----- the command -------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def batch_runs(tmp_path_factory):
    """One network with a station off the DTM, planned serially and over 2 processes."""
    tmp = tmp_path_factory.mktemp("batch")
    stations = STATIONS[:-1] + '    { name = "quebec", position = [45.60, -71.50] },\n]'
    spec = network(tmp, f'pattern = "hub_and_spoke"\nhub = "bretton_woods"\n{stations}')
    (tmp / "serial").mkdir()
    (tmp / "serial" / "bretton_woods-to-quebec.plan").write_text("stale")  # from an "earlier" batch
    serial = run_cli("plan-batch", spec, "-o", str(tmp / "serial"), cwd=tmp)
    workers = run_cli("plan-batch", spec, "-o", str(tmp / "workers"), "--workers", "2", "--json", cwd=tmp)
    return tmp, serial, workers


def test_a_failed_route_is_reported_and_the_others_written(batch_runs):
    tmp, serial, _ = batch_runs
    assert serial.returncode == 1, serial.stderr
    assert "2 route(s) refused" in serial.stderr and "Traceback" not in serial.stderr
    out = tmp / "serial"
    assert sorted(p.name for p in out.glob("*.plan")) == [
        "bretton_woods-to-franconia.plan", "bretton_woods-to-pinkham_notch.plan",
        "franconia-to-bretton_woods.plan", "pinkham_notch-to-bretton_woods.plan"]
    with open(out / "summary.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["route", "origin", "destination", "feasible", "length_m", "flight_time_s",
                             "min_clearance_m", "waypoints", "seconds", "refused", "file"]
    assert len(rows) == 6
    bad = [r for r in rows if r["feasible"] == "False"]
    assert [r["route"] for r in bad] == ["bretton_woods-to-quebec", "quebec-to-bretton_woods"]
    assert all("outside" in r["refused"] or "does not cover" in r["refused"] for r in bad)
    good = [r for r in rows if r["feasible"] == "True"]
    assert all(float(r["length_m"]) > 10_000 and int(r["waypoints"]) >= 2 and r["refused"] == "" for r in good)
    doc = json.loads((out / "summary.json").read_text())
    assert doc["routes"] == 6 and doc["planned"] == 4 and doc["refused"] == 2
    assert (out / "overview.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "bretton_woods-to-quebec" in serial.stdout and "4 of 6 routes planned" in serial.stdout


def test_processes_give_the_serial_batch(batch_runs):
    tmp, serial, workers = batch_runs
    assert workers.returncode == 1, workers.stderr
    for f in (tmp / "serial").glob("*.plan"):
        assert (tmp / "workers" / f.name).read_bytes() == f.read_bytes()
    a = json.loads((tmp / "serial" / "summary.json").read_text())["table"]
    b = json.loads(workers.stdout)["table"]
    for row in a + b:
        row.pop("seconds")
    assert a == b


def test_every_written_mission_passes_validate(batch_runs):
    tmp, _, _ = batch_runs
    r = run_cli("validate", *sorted(str(p) for p in (tmp / "serial").glob("*.plan")), "--dtm", N44,
                "--clearance", "100", "--ceiling", "5000", "--max-turn", "60", cwd=tmp)
    assert r.returncode == 0, r.stdout + r.stderr


def test_dask_gives_the_serial_batch():
    distributed = pytest.importorskip("distributed")
    from nica_mission.batch import plan_routes

    routes = load_routes(f"{REPO}/missions/networks/white_mountains.toml")[:3]
    routes = [r.__class__(r.name, r.origin, r.destination, r.spec.replace("planner", population=12, iterations=8),
                          r.group) for r in routes]
    serial = plan_routes(routes)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False, host="127.0.0.1",
                                  protocol="tcp", dashboard_address=None) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        seen = []
        remote = plan_routes(routes, dask=cluster.scheduler_address, progress=lambda d, t: seen.append(d))
    assert all(a.same_outcome(b) for a, b in zip(serial, remote)) and all(a.feasible for a in serial)
    assert seen[0] == 0 and seen[-1] == 3


def test_bad_inputs_are_one_line_and_write_nothing(tmp_path):
    base = open(f"{REPO}/missions/damavand.toml").read().replace('"../dtm/', f'"{REPO}/dtm/')
    (tmp_path / "evil.toml").write_text(base.replace('name = "damavand"', 'name = "../escape"'))
    r = run_cli("plan-batch", str(tmp_path / "evil.toml"), "-o", str(tmp_path / "out"), cwd=tmp_path)
    assert r.returncode == 2 and "a route's name must be a plain file name" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "out").exists()
    (tmp_path / "specs").mkdir()
    (tmp_path / "specs" / "a.toml").write_text(base)
    (tmp_path / "specs" / "b.toml").write_text(base)
    r = run_cli("plan-batch", str(tmp_path / "specs"), "-o", str(tmp_path / "out"), cwd=tmp_path)
    assert r.returncode == 2 and "route 'damavand' is also in" in r.stderr and not (tmp_path / "out").exists()
    r = run_cli("plan-batch", str(tmp_path / "specs" / "a.toml"), "--workers", "0", cwd=tmp_path)
    assert r.returncode == 2 and "--workers" in r.stderr
    empty = tmp_path / "empty"
    empty.mkdir()
    r = run_cli("plan-batch", str(empty), cwd=tmp_path)
    assert r.returncode == 2 and "holds no *.toml spec" in r.stderr
