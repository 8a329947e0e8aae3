"""Human-readable summaries (the CLI's only formatting of results)."""

from __future__ import annotations

_LABELS = [
    ("feasible", "feasible", "{}"), ("mission", "mission", "{}"), ("output", "written", "{}"),
    ("length_m", "path length", "{:,.0f} m"), ("flight_time_s", "flight time", None),
    ("min_clearance_m", "min clearance", "{:.1f} m"), ("max_turn_deg", "max turn", "{:.1f} deg"),
    ("max_alt_amsl_m", "max altitude", "{:,.0f} m AMSL"), ("waypoints", "waypoints", "{}"),
    ("items", "mission items", "{}"), ("frame", "frame", "{}"), ("autopilot", "autopilot", "{}"),
    ("algorithm", "algorithm", "{}"), ("seed", "seed", "{}"), ("evaluations", "evaluations", "{:,}"),
    ("seconds", "seconds", "{:.2f}"),
]


def _duration(s: float) -> str:
    m, sec = divmod(int(round(s)), 60)
    h, m = divmod(m, 60)
    return f"{s:,.0f} s ({h}:{m:02d}:{sec:02d})"


def format_summary(summary: dict) -> str:
    lines = []
    for key, label, fmt in _LABELS:
        if key not in summary or summary[key] is None:
            continue
        value = summary[key]
        text = _duration(value) if key == "flight_time_s" else fmt.format(value)
        if key == "min_clearance_m" and "clearance_m" in summary:
            text += f" (S_d {summary['clearance_m']:g} m)"
        if key == "max_turn_deg" and "max_turn_limit_deg" in summary:
            text += f" (limit {summary['max_turn_limit_deg']:g})"
        if key == "max_alt_amsl_m" and "ceiling_amsl_m" in summary:
            text += f" (ceiling {summary['ceiling_amsl_m']:,.0f})"
        lines.append(f"{label:>15}: {text}")
    params = summary.get("vehicle_parameters")
    if params:
        from ..mission import PARAMETER_UNITS

        lines.append(f"{'assumes':>15}: " + ", ".join(f"{k} {v:g} {PARAMETER_UNITS.get(k, 'm/s')}"
                                                       for k, v in params.items())
                     + " (the mission sets these speeds with DO_CHANGE_SPEED; the vehicle must hold them)")
    for key, value in (summary.get("violations") or {}).items():
        if isinstance(value, str):
            lines.append(f"{'violation':>15}: {value}")
        elif value > 0:
            unit = {"clearance_m": "m below the clearance (max + mean over the path)",
                    "turn_deg": "deg over the turn limit", "ceiling_m": "m over the ceiling",
                    "outside": "of the path off the DTM", "gradient_deg": "deg over the gradient limit"}
            text = f"{value:.1%}" if key == "outside" else f"{value:.1f}"
            lines.append(f"{'violation':>15}: {text} {unit.get(key, key)}")
    return "\n".join(lines)
