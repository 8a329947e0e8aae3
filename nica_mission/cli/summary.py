"""Human-readable summaries (the CLI's only formatting of results)."""

from __future__ import annotations

#: validate findings of a refused mission the text summary lists before "and N more" (--json has all)
MAX_LISTED_VIOLATIONS = 10

_LABELS = [
    ("feasible", "feasible", "{}"), ("mission", "mission", "{}"), ("output", "written", "{}"),
    ("plot", "figure", "{}"),
    ("length_m", "path length", "{:,.0f} m"), ("flight_time_s", "flight time", None),
    ("curve_time_s", "curve time", "{:,.0f} s (the optimizer's time model of its best curve, before conversion)"),
    ("min_clearance_m", "min clearance", "{:.1f} m"), ("max_turn_deg", "max turn", "{:.1f} deg"),
    ("max_alt_amsl_m", "max altitude", "{:,.0f} m AMSL flown"),
    ("max_agl_m", "max AGL", "{:.1f} m above the lowest terrain along the flown path"),
    ("mean_agl_m", "mean AGL", "{:.1f} m above the DTM along the flown path"),
    ("via_points", "via points", "{} visited in order"), ("waypoints", "waypoints", "{}"),
    ("items", "items", "{}"), ("frame", "frame", "{}"), ("autopilot", "autopilot", "{}"),
    ("algorithm", "algorithm", "{}"), ("seed", "seed", "{}"), ("evaluations", "evaluations", "{:,}"),
    ("seconds", "seconds", "{:.2f}"),
]

_UNITS = {"clearance_m": "m below the clearance (max + mean over the path)",
          "turn_deg": "deg over the turn limit", "ceiling_m": "m over the ceiling",
          "outside": "of the path off the DTM", "gradient_deg": "deg over the gradient limit",
          "max_agl_m": "m above the band's max_agl_m (max + mean over the path)",
          "endurance_s": "s beyond max_flight_time_s less the reserve"}


def _duration(s: float) -> str:
    m, sec = divmod(int(round(s)), 60)
    h, m = divmod(m, 60)
    return f"{s:,.0f} s ({h}:{m:02d}:{sec:02d})"


def frame_text(frame: str) -> str:
    """A frame by our name, QGroundControl's altitude mode and the MAVLink frame."""
    from ..mavlink import FRAME_CODES, ITEM_FRAMES
    from ..plots import QGC_FRAME_NAMES

    return f"{frame} (QGC: {QGC_FRAME_NAMES[frame]}; MAV_FRAME_{ITEM_FRAMES[FRAME_CODES[frame]]})"


def format_summary(summary: dict) -> str:
    lines = []
    for key, label, fmt in _LABELS:
        if key not in summary or summary[key] is None:
            continue
        value = summary[key]
        text = _duration(value) if key == "flight_time_s" else fmt.format(value)
        if key == "flight_time_s":
            text += ", the converted mission as the flight model flies it"
            if summary.get("max_flight_time_s") is not None:
                text += (f" (endurance {summary['max_flight_time_s']:,.0f} s, reserve "
                         f"{summary.get('reserve_s', 0):,.0f} s: a limit)")
        if key == "min_clearance_m" and "clearance_m" in summary:
            text += f" above the conservative terrain along the flown path (S_d {summary['clearance_m']:g} m)"
        if key == "max_agl_m" and "max_agl_limit_m" in summary:
            text += f" (band {summary['clearance_m']:g}-{summary['max_agl_limit_m']:g} m: a limit)"
        if key == "max_turn_deg" and "max_turn_limit_deg" in summary:
            text += f" (limit {summary['max_turn_limit_deg']:g})"
        if key == "max_alt_amsl_m" and summary.get("ceiling_amsl_m") is not None:
            text += f" (ceiling {summary['ceiling_amsl_m']:,.0f} m AMSL: a limit)"
        if key == "items" and "autopilot" in summary:
            from ..mavlink import rules_for
            from ..plots import items_phrase

            text = items_phrase(int(value), rules_for(summary["autopilot"]).home_item).replace(" items", "", 1)
        if key == "waypoints" and "curve_time_s" in summary and value > 1:   # plan's: the curve's points
            text = f"{value} (the takeoff point and {value - 1} NAV_WAYPOINT)"
        if key == "frame":
            text = frame_text(value)
        lines.append(f"{label:>15}: {text}")
    params = summary.get("vehicle_parameters")
    if params:
        from ..mission import ARDUPILOT_NOT_SET_BY_MISSIONS, PARAMETER_UNITS, PX4_NOT_SET_BY_MISSIONS

        unset = [k for k in params if k in ARDUPILOT_NOT_SET_BY_MISSIONS + PX4_NOT_SET_BY_MISSIONS]
        lines.append(f"{'assumes':>15}: " + ", ".join(f"{k} {v:g} {PARAMETER_UNITS.get(k, 'm/s')}"
                                                       for k, v in params.items())
                     + (" (the mission's DO_CHANGE_SPEED sets the speeds it can; the vehicle must hold them, and"
                        f" {', '.join(unset)}, which no mission item sets, must be set on the vehicle)"
                        if unset else " (the mission sets these speeds with DO_CHANGE_SPEED; the vehicle must hold them)"))
    binding = summary.get("binding")
    if binding:
        for text in binding:
            lines.append(f"{'violation':>15}: {text}")
        return "\n".join(lines)
    texts = []
    for key, value in (summary.get("violations") or {}).items():
        if isinstance(value, str):
            texts.append(value)
        elif value > 0:
            text = f"{value:.1%}" if key == "outside" else f"{value:.1f}"
            texts.append(f"{text} {_UNITS.get(key, key)}")
    for text in texts[:MAX_LISTED_VIOLATIONS]:
        lines.append(f"{'violation':>15}: {text}")
    if len(texts) > MAX_LISTED_VIOLATIONS:
        lines.append(f"{'':>15}  and {len(texts) - MAX_LISTED_VIOLATIONS} more (--json lists all)")
    return "\n".join(lines)
