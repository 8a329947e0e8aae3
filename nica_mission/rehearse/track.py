"""The flown track of a rehearsal, its figures against the terrain, and its files (CSV, KML).

Samples are GLOBAL_POSITION_INT (lat/lon degE7, ``alt`` mm AMSL, velocities cm/s NED) stamped with the
vehicle's ``time_boot_ms``, so durations are simulated seconds whatever the speed-up, and tagged with the
mission item the vehicle was flying (MISSION_CURRENT).

Clearance is taken as the planner and ``validate`` take it for a straight leg: the track between two
consecutive samples is a straight 3-D segment, and :func:`nica_mission.flight.legs.evaluate` gives its
height above the highest corner of every DTM quad it crosses (the conservative terrain). It is checked en route: from the end
of the takeoff (the first waypoint after NAV_TAKEOFF is current) to the start of the landing (NAV_LAND is
current), where the plan promises S_d.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field

import numpy as np

from ..formats import atomic_write


@dataclass(frozen=True)
class Track:
    """The flown samples as arrays (one entry per GLOBAL_POSITION_INT)."""

    time_boot_ms: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_amsl_m: np.ndarray
    vx_mps: np.ndarray       # north
    vy_mps: np.ndarray       # east
    vz_mps: np.ndarray       # down
    seq: np.ndarray          # mission item being flown

    @classmethod
    def from_messages(cls, samples) -> "Track":
        """``samples``: (GLOBAL_POSITION_INT, current seq) pairs in arrival order; repeated stamps dropped."""
        rows, last = [], None
        for m, seq in samples:
            if last is not None and m.time_boot_ms <= last:
                continue
            last = m.time_boot_ms
            rows.append((m.time_boot_ms, m.lat / 1e7, m.lon / 1e7, m.alt / 1000.0, m.vx / 100.0, m.vy / 100.0,
                         m.vz / 100.0, seq))
        a = np.array(rows, float).reshape(-1, 8)
        return cls(a[:, 0].astype(np.int64), a[:, 1], a[:, 2], a[:, 3], a[:, 4], a[:, 5], a[:, 6],
                   a[:, 7].astype(np.int64))

    def __len__(self) -> int:
        return len(self.time_boot_ms)

    @property
    def ground_speed_mps(self) -> np.ndarray:
        return np.hypot(self.vx_mps, self.vy_mps)

    def seconds_from(self, start_ms: int) -> np.ndarray:
        return (self.time_boot_ms - start_ms) / 1000.0


@dataclass(frozen=True)
class Stretch:
    """A run of consecutive track segments below the clearance."""

    start_s: float
    end_s: float
    seq_from: int
    seq_to: int
    min_clearance_m: float
    lat_deg: float           # where the clearance is smallest
    lon_deg: float
    alt_amsl_m: float

    def describe(self) -> str:
        return (f"{self.start_s:,.1f}-{self.end_s:,.1f} s (items {self.seq_from}-{self.seq_to}): "
                f"{self.min_clearance_m:.1f} m at {self.lat_deg:.6f}, {self.lon_deg:.6f}, "
                f"{self.alt_amsl_m:,.1f} m AMSL")


@dataclass(frozen=True)
class TrackFigures:
    """The flown track against the terrain and the plan's speeds."""

    en_route: np.ndarray              # bool per sample
    clearance_m: np.ndarray           # per segment (sample i to i + 1), NaN outside the en-route part
    min_clearance_m: float            # over the en-route segments
    below: int                        # en-route segments below the clearance limit
    stretches: list = field(default_factory=list)
    ground_speed_median_mps: float = math.nan
    ground_speed_p90_mps: float = math.nan
    climb_median_mps: float = math.nan     # during the takeoff
    descent_median_mps: float = math.nan   # during the landing, down to 20 m above the touchdown


def figures(track: Track, terrain, *, clearance_m: float, takeoff_seq: int, land_seq: int,
            start_ms: int) -> TrackFigures:
    """Clearance of the en-route track over the conservative terrain and the speeds held (module docstring)."""
    n = len(track)
    en_route = (track.seq > takeoff_seq) & (track.seq < land_seq)
    seg_clear = np.full(max(n - 1, 0), np.nan)
    seg = np.flatnonzero(en_route[:-1] & en_route[1:]) if n > 1 else np.array([], int)
    if seg.size:
        from ..flight.legs import Legs, evaluate

        lat, lon, alt = track.lat_deg, track.lon_deg, track.alt_amsl_m
        legs = Legs(lat[seg], lon[seg], alt[seg], lat[seg + 1], lon[seg + 1], alt[seg + 1], np.zeros(seg.size, bool))
        seg_clear[seg] = evaluate(terrain, legs, tracking_m=0.0).clearance_m   # measured: no allowance
    low = np.nan_to_num(seg_clear, nan=np.inf) < clearance_m
    t = track.seconds_from(start_ms)
    stretches = []
    i = 0
    while i < low.size:
        if not low[i]:
            i += 1
            continue
        j = i
        while j + 1 < low.size and low[j + 1]:
            j += 1
        k = i + int(np.argmin(seg_clear[i:j + 1]))
        stretches.append(Stretch(float(t[i]), float(t[j + 1]), int(track.seq[i]), int(track.seq[j + 1]),
                                 float(seg_clear[k]), float(track.lat_deg[k]), float(track.lon_deg[k]),
                                 float(track.alt_amsl_m[k])))
        i = j + 1
    gs = track.ground_speed_mps[en_route]
    takeoff = (track.seq == takeoff_seq) & (-track.vz_mps > 0.5)
    touchdown = track.alt_amsl_m[-1] if n else math.nan
    landing = (track.seq == land_seq) & (track.vz_mps > 0.5) & (track.alt_amsl_m > touchdown + 20.0)
    finite = seg_clear[np.isfinite(seg_clear)]
    return TrackFigures(en_route, seg_clear, float(finite.min()) if finite.size else math.nan, int(low.sum()),
                        stretches, _median(gs), float(np.percentile(gs, 90)) if gs.size else math.nan,
                        _median(-track.vz_mps[takeoff]), _median(track.vz_mps[landing]))


def _median(a) -> float:
    return float(np.median(a)) if np.size(a) else math.nan


# ----- files ------------------------------------------------------------------------------------------------
CSV_COLUMNS = ["time_s", "time_boot_ms", "seq", "lat_deg", "lon_deg", "alt_amsl_m", "ground_speed_mps",
               "climb_mps", "terrain_m", "clearance_m"]


def track_csv(track: Track, terrain, figs: TrackFigures, start_ms: int) -> str:
    """One row per sample; ``terrain_m`` the DTM (bilinear) under it, ``clearance_m`` that of the segment
    starting there over the conservative terrain (empty outside the en-route part)."""
    ground = np.asarray(terrain.height_at_latlon(track.lat_deg, track.lon_deg), float)
    t = track.seconds_from(start_ms)
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for i in range(len(track)):
        c = figs.clearance_m[i] if i < figs.clearance_m.size else math.nan
        w.writerow([f"{t[i]:.3f}", int(track.time_boot_ms[i]), int(track.seq[i]), f"{track.lat_deg[i]:.7f}",
                    f"{track.lon_deg[i]:.7f}", f"{track.alt_amsl_m[i]:.2f}", f"{track.ground_speed_mps[i]:.2f}",
                    f"{-track.vz_mps[i]:.2f}", "" if not math.isfinite(ground[i]) else f"{ground[i]:.1f}",
                    "" if not math.isfinite(c) else f"{c:.1f}"])
    return out.getvalue()


def track_kml(track: Track, name: str) -> str:
    """The flown track as one absolute-altitude (AMSL) KML LineString."""
    from xml.sax.saxutils import escape

    coords = " ".join(f"{lo:.7f},{la:.7f},{al:.1f}" for la, lo, al in
                      zip(track.lat_deg, track.lon_deg, track.alt_amsl_m))
    return ('<?xml version="1.0" encoding="UTF-8"?>\n<kml xmlns="http://www.opengis.net/kml/2.2"><Document>'
            f"<name>{escape(name)}</name>"
            '<Style id="flown"><LineStyle><color>ff0000ff</color><width>3</width></LineStyle></Style>'
            f"<Placemark><name>flown track</name><styleUrl>#flown</styleUrl><LineString>"
            f"<altitudeMode>absolute</altitudeMode><coordinates>{coords}</coordinates></LineString></Placemark>"
            "</Document></kml>\n")


def write_track(path, track: Track, terrain, figs: TrackFigures, start_ms: int, name: str) -> None:
    """Write the track as .csv or .kml (by extension), atomically."""
    from ..errors import FormatError

    text = str(path).lower()
    if text.endswith(".csv"):
        atomic_write(path, track_csv(track, terrain, figs, start_ms))
    elif text.endswith(".kml"):
        atomic_write(path, track_kml(track, name))
    else:
        raise FormatError(f"{path}: the track is written as .csv or .kml")
