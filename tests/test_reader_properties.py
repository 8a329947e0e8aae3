"""Property tests (Hypothesis) of every reader: .plan, QGC WPL, KML / KMZ, GeoJSON, the TOML spec.

Whatever the bytes, a reader either refuses them with one :class:`~nica_mission.errors.NicaError` line (what
the CLI prints with exit 2) or returns what the tool can use: a mission that our writer writes and our reader
reads back equal and that fits MISSION_ITEM_INT (:mod:`nica_mission.wire`), a route of finite positions, a
spec the planner takes. Never another exception (a traceback), never a hang (each example has a deadline).

Inputs are drawn two ways: mutations of a valid file (a leaf replaced by a hostile value: a 5,000-digit
integer, 1e39, a deep list, a wrong type ...), which reach deep into a reader, and free structures.
Examples stay few (``max_examples`` 40-80 per reader) so the file runs in well under a minute.
"""

from __future__ import annotations

import io
import json
import math
import zipfile

import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, event, example, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from conftest import DEFAULT_DTM, synthetic_mission  # noqa: E402
from nica_mission.errors import NicaError  # noqa: E402

SETTINGS = settings(max_examples=60, deadline=5000, suppress_health_check=[HealthCheck.too_slow,
                                                                           HealthCheck.function_scoped_fixture])

# hostile leaves: what a fuzzer's corpus and the inputs hold
HOSTILE_NUMBERS = st.sampled_from([0, -1, 1, 2**31, -2**31 - 1, 2**53 + 1, 65535, 65536, 10**40, 1e39, -1e39,
                                   1e308, 3.4e38, 3.5e38, 1e-320, 0.5, 91.0, -181.0])
HUGE_INT_TEXT = "9" * 5000
JSON_LEAVES = st.one_of(st.none(), st.booleans(), HOSTILE_NUMBERS, st.integers(), st.floats(allow_nan=False,
                                                                                             allow_infinity=False),
                        st.text(max_size=8))
JSON_VALUES = st.recursive(JSON_LEAVES, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                                st.dictionaries(st.text(max_size=6), inner,
                                                                                max_size=4)), max_leaves=12)


def _paths(obj, prefix=()):
    """Every path to a value of a JSON document."""
    yield prefix
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _paths(v, prefix + (i,))


def _get(doc, path):
    for key in path:
        doc = doc[key]
    return doc


def _set(doc, path, value):
    if not path:
        return value
    node = doc
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return doc


@st.composite
def mutated_json(draw, base: dict):
    """``base`` with 1-3 of its values replaced by hostile ones; its text, sometimes with a 5,000-digit
    integer or a bare NaN / Infinity literal put in."""
    doc = json.loads(json.dumps(base))
    for _ in range(draw(st.integers(0, 2))):
        leaves = [p for p in _paths(doc) if not isinstance(_get(doc, p), (dict, list))]
        path = draw(st.sampled_from(leaves))
        # a plausible neighbour (a number for a number) half the time: it reaches the deeper checks
        old = _get(doc, path)
        plausible = (st.floats(-1e40, 1e40) | HOSTILE_NUMBERS) if isinstance(old, (int, float)) else JSON_LEAVES
        doc = _set(doc, path, draw(plausible if draw(st.booleans()) else JSON_VALUES))
    text = json.dumps(doc)
    trick = draw(st.sampled_from(["", "", "", "huge", "nan", "inf", "deep", "truncate"]))
    if trick == "huge" and "0" in text:
        text = text.replace("0", HUGE_INT_TEXT, 1)
    elif trick == "nan":
        text = text.replace("null", "NaN", 1)
    elif trick == "inf":
        text = text.replace("0", "Infinity", 1)
    elif trick == "deep":
        text = text.replace("null", "[" * 3000 + "]" * 3000, 1)
    elif trick == "truncate":
        text = text[:draw(st.integers(0, max(0, len(text) - 1)))]
    return text


def _one_line_error(exc: Exception) -> None:
    event("refused")
    assert isinstance(exc, NicaError), f"{type(exc).__name__}: {exc}"
    assert "\n" not in str(exc) and str(exc).strip()


def _mission_round_trip(mission, tmp_path, ext: str):
    """What a reader returned: written by our writer, read back equal, within MISSION_ITEM_INT."""
    from nica_mission.formats import read_mission, write_mission
    from nica_mission.wire import check_mission

    event("read")
    check_mission(mission, "read")
    out = tmp_path / f"back{ext}"
    try:
        write_mission(out, mission)
    except NicaError as exc:   # a mission a format cannot hold (e.g. a WPL of a missing altitude): one line
        _one_line_error(exc)
        return
    again = read_mission(out, autopilot=mission.autopilot,
                         vehicle="fixed_wing" if mission.vehicle_type == "fixed_wing" else None)
    assert len(again.items) == len(mission.items)
    if ext == ".plan":
        from conftest import items_equal

        assert items_equal(again.items, mission.items)


# ----- .plan ----------------------------------------------------------------------------------------------------
_PLAN_BASE = json.loads(__import__("nica_mission.formats.plan", fromlist=["dumps_plan"]).dumps_plan(
    synthetic_mission(3)))


@SETTINGS
@given(text=mutated_json(_PLAN_BASE))
def test_plan_reader_refuses_in_one_line_or_reads_what_it_writes(tmp_path, text):
    from nica_mission.formats.plan import loads_plan

    try:
        mission = loads_plan(text, where="fuzz.plan", name="fuzz")
    except Exception as exc:   # noqa: BLE001 - the property is which exceptions
        _one_line_error(exc)
        return
    _mission_round_trip(mission, tmp_path, ".plan")


@SETTINGS
@given(doc=JSON_VALUES)
def test_plan_reader_on_any_json(doc):
    from nica_mission.formats.plan import loads_plan

    try:
        loads_plan(json.dumps(doc), where="any.plan")
    except Exception as exc:   # noqa: BLE001
        _one_line_error(exc)


# ----- QGC WPL ----------------------------------------------------------------------------------------------------
WPL_TOKENS = st.one_of(st.sampled_from(["0", "1", "3", "10", "16", "22", "21", "177", "nan", "inf", "-inf", "1e39",
                                        "1e308", "35.8", "51.5", "91", "-181", "2147483648", HUGE_INT_TEXT, "x",
                                        "0x10", "1_0", ""]),
                       st.integers(-10**6, 10**6).map(str), st.floats(allow_nan=False).map(repr))


@st.composite
def wpl_text(draw):
    lines = ["QGC WPL 110" if draw(st.integers(0, 9)) else draw(st.text(max_size=12))]
    for i in range(draw(st.integers(0, 5))):
        n = 12 if draw(st.integers(0, 9)) else draw(st.integers(0, 14))
        fields = [str(i), "1" if i == 0 else "0", "0", "16", "0", "0", "0", "0", "35.8", "51.5", "100", "1"]
        fields = (fields + ["0"] * 14)[:n]
        for _ in range(draw(st.sampled_from([0, 0, 0, 0, 1, 2, 3]))):
            if fields:
                fields[draw(st.integers(0, len(fields) - 1))] = draw(WPL_TOKENS)
        sep = draw(st.sampled_from(["\t", " ", "  "]))
        lines.append(sep.join(fields))
        if draw(st.integers(0, 6)) == 0:
            lines.append(draw(st.sampled_from(["# comment", "", "   "])))
    return "\n".join(lines) + draw(st.sampled_from(["\n", "", "\r\n"]))


@SETTINGS
@given(text=wpl_text(), autopilot=st.sampled_from(["ardupilot", "px4"]))
def test_wpl_reader_refuses_in_one_line_or_reads_what_it_writes(tmp_path, text, autopilot):
    from nica_mission.formats.wpl import loads_wpl

    try:
        mission = loads_wpl(text, where="fuzz.waypoints", autopilot=autopilot)
    except Exception as exc:   # noqa: BLE001
        _one_line_error(exc)
        return
    _mission_round_trip(mission, tmp_path, ".waypoints")


# ----- KML / KMZ --------------------------------------------------------------------------------------------------
COORD_TOKENS = st.one_of(st.sampled_from(["51.5,35.8", "51.5,35.8,100", "1e400,35", "51,91", "nan,nan", "a,b",
                                          "51.5,35.8,1e39", "51.5", "51,35,1,2", HUGE_INT_TEXT + ",35"]),
                         st.tuples(st.floats(-200, 200), st.floats(-100, 100)).map(lambda t: f"{t[0]},{t[1]}"))


@st.composite
def kml_text(draw):
    good = st.tuples(st.floats(51.3, 51.6), st.floats(35.7, 36.0)).map(lambda t: f"{t[0]},{t[1]}")
    coords = " ".join(draw(st.lists(good | good | COORD_TOKENS, min_size=1, max_size=6)))
    mode = draw(st.sampled_from(["", "<altitudeMode>absolute</altitudeMode>",
                                 "<altitudeMode>relativeToGround</altitudeMode>"]))
    line = f"<Placemark><LineString>{mode}<coordinates>{coords}</coordinates></LineString></Placemark>"
    body = draw(st.sampled_from([
        line, line, line, line,
        f"<Placemark><Point><coordinates>{coords}</coordinates></Point></Placemark>" * 2,
        f"<gx:Track xmlns:gx='http://www.google.com/kml/ext/2.2'><gx:coord>{coords.replace(',', ' ')}</gx:coord>"
        "</gx:Track>",
        "<Polygon/>", "<MultiGeometry>" * 40 + "</MultiGeometry>" * 40,
        '<!DOCTYPE kml [<!ENTITY a "aaaaaaaaaa"><!ENTITY b "&a;&a;&a;&a;&a;&a;">]><x>&b;</x>',
    ]))
    text = f'<?xml version="1.0"?><kml xmlns="http://www.opengis.net/kml/2.2"><Document>{body}</Document></kml>'
    if draw(st.integers(0, 9)) == 0:
        text = text[:draw(st.integers(0, len(text)))]
    return text


def _route_ok(route):
    import numpy as np

    event("read")
    assert len(route) >= 2
    assert np.all(np.isfinite(route.lat_deg)) and np.all(np.abs(route.lat_deg) <= 90)
    assert np.all(np.isfinite(route.lon_deg)) and np.all(np.abs(route.lon_deg) <= 180)
    assert (route.alt_m is None) == (route.alt_ref is None)


@SETTINGS
@given(text=kml_text())
def test_kml_reader_refuses_in_one_line_or_gives_a_finite_route(text):
    from nica_mission.formats.route import read_kml_text

    try:
        route = read_kml_text(text.encode(), source="fuzz.kml")
    except Exception as exc:   # noqa: BLE001
        _one_line_error(exc)
        return
    _route_ok(route)


@settings(max_examples=40, deadline=5000, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(kml=kml_text(), flips=st.lists(st.tuples(st.integers(0, 10_000), st.integers(1, 255)), max_size=3),
       method=st.sampled_from([zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED, zipfile.ZIP_BZIP2, zipfile.ZIP_LZMA]),
       cut=st.one_of(st.none(), st.integers(0, 400)))
@example(kml="", flips=[(106, 2)], method=zipfile.ZIP_STORED, cut=None)   # found: zipfile's "negative seek value"
@example(kml="<kml/>", flips=[(46, 1)], method=zipfile.ZIP_LZMA, cut=None)   # found: LZMAError
def test_kmz_reader_on_damaged_archives(tmp_path, kml, flips, method, cut):
    from nica_mission.formats.route import read_route

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=method) as zf:
        zf.writestr("doc.kml", kml)
    data = bytearray(buf.getvalue())
    for pos, mask in flips:
        data[pos % len(data)] ^= mask
    if cut is not None:
        data = data[:cut]
    path = tmp_path / "fuzz.kmz"
    path.write_bytes(bytes(data))
    try:
        route = read_route(path)
    except Exception as exc:   # noqa: BLE001
        _one_line_error(exc)
        return
    _route_ok(route)


# ----- GeoJSON ----------------------------------------------------------------------------------------------------
_GEOJSON_BASE = {"type": "FeatureCollection", "features": [
    {"type": "Feature", "properties": {}, "geometry": {"type": "LineString",
                                                       "coordinates": [[51.47, 35.80, 1800.0], [51.45, 35.95]]}},
    {"type": "Feature", "properties": {}, "geometry": {"type": "GeometryCollection", "geometries": [
        {"type": "MultiLineString", "coordinates": [[[51.45, 35.95], [51.46, 35.96]]]},
        {"type": "Point", "coordinates": [51.46, 35.97]}]}}]}


@SETTINGS
@given(text=st.one_of(mutated_json(_GEOJSON_BASE), JSON_VALUES.map(json.dumps)))
def test_geojson_reader_refuses_in_one_line_or_gives_a_finite_route(text):
    from nica_mission.formats.route import read_geojson_text

    try:
        route = read_geojson_text(text, source="fuzz.geojson")
    except Exception as exc:   # noqa: BLE001
        _one_line_error(exc)
        return
    _route_ok(route)


# ----- the TOML spec ----------------------------------------------------------------------------------------------
TOML_VALUES = st.one_of(
    st.sampled_from(["0", "-1", "1e9", "1e39", "inf", "nan", "-inf", "true", '"x"', '""', "[]", "[1]", "[35.8, 51.4]",
                     "[35.8, 51.4, 3]", "[91, 0]", "{}", "2147483648", HUGE_INT_TEXT, '"../../escape"', '"/etc/x"',
                     '"ica"', '"nica"', '"pso"', '"ga"', '"terrain"', '"px4"', '"fixed_wing"', "0.5", "1e-300",
                     "200", "20001", "100000"]),
    st.integers(-10**12, 10**12).map(str), st.floats(allow_nan=False, allow_infinity=False).map(repr))
SPEC_KEYS = {"mission": ["name", "dtm", "launch", "landing", "search_margin_m", "bogus"],
             "vehicle": ["type", "cruise_speed_mps", "climb_rate_mps", "descent_rate_mps"],
             "constraints": ["clearance_m", "max_turn_deg", "ceiling_amsl_m", "takeoff_agl_m"],
             "planner": ["algorithm", "control_points", "population", "iterations", "seed", "max_evaluations",
                         "zeta0", "n_imperialists"],
             "output": ["frame", "autopilot", "waypoint_tolerance_m"]}


@st.composite
def spec_text(draw):
    base = {"mission": {"name": '"fuzz"', "dtm": json.dumps(DEFAULT_DTM), "launch": "[35.80, 51.47]",
                        "landing": "[35.95, 51.45]"},
            "planner": {"iterations": "5", "population": "8"}}
    for _ in range(draw(st.integers(0, 3))):
        section = draw(st.sampled_from(sorted(SPEC_KEYS)))
        base.setdefault(section, {})[draw(st.sampled_from(SPEC_KEYS[section]))] = draw(TOML_VALUES)
    text = "".join(f"[{s}]\n" + "".join(f"{k} = {v}\n" for k, v in keys.items()) for s, keys in base.items())
    if draw(st.integers(0, 8)) == 0:
        text = text[:draw(st.integers(0, len(text)))]
    return text


@settings(max_examples=80, deadline=5000, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(text=spec_text())
def test_spec_reader_refuses_in_one_line_or_gives_a_plannable_spec(tmp_path, text):
    from nica_mission.spec import MAX_ITERATIONS, load_spec

    path = tmp_path / "fuzz.toml"
    path.write_text(text)
    try:
        spec = load_spec(path)
    except Exception as exc:   # noqa: BLE001
        _one_line_error(exc)
        return
    event("read")
    assert 0 <= spec.planner.iterations <= MAX_ITERATIONS
    for v in (spec.constraints.clearance_m, spec.constraints.ceiling_amsl_m, spec.vehicle.cruise_speed_mps):
        assert math.isfinite(v)
    assert spec.mission.launch != spec.mission.landing


# ----- the wire threshold -----------------------------------------------------------------------------------------
@settings(max_examples=200, deadline=1000)
@given(v=st.one_of(st.floats(), st.sampled_from([3.4028234663852886e38, 3.4028235677973366e38,
                                                 3.402823567797337e38, -3.4028235677973366e38])))
def test_float32_check_is_struct_packs(v):
    """wire.float32_ok agrees with ``struct.pack('<f', v)``, which pymavlink packs every float with."""
    import struct

    from nica_mission.wire import float32_ok

    try:
        struct.pack("<f", v)
        packs = not math.isinf(v)
    except OverflowError:
        packs = False
    assert float32_ok(v) == packs
