"""The table ``hybridopt verify`` prints: one row per gait, a column for each metric any gait has, and the
result with every failure spelled out.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from hybridopt.verify_checks import GaitCheck

COLUMNS = [
    ("dynamics_residual", "dyn resid", "{:9.1e}"),
    ("mujoco_residual", "mj resid", "{:8.1e}"),
    ("periodicity", "period", "{:7.1e}"),
    ("impact_vs_closed_form", "impact", "{:7.1e}"),
    ("bezier_fit", "bezier", "{:7.1e}"),
    ("fitted_curve_error", "fitted", "{:7.1e}"),
    ("contact_drift", "drift", "{:7.1e}"),
    ("contact_velocity", "Jc v", "{:7.1e}"),
    ("force_margin", "f margin", "{:8.2f}"),
    ("torque_ratio", "τ/τmax", "{:6.2f}"),
    ("min_free_height", "clear", "{:6.3f}"),
    ("flight_time", "flight", "{:6.3f}"),
    ("flight_min_height", "fl clear", "{:8.4f}"),
    ("flight_com_velocity_error", "ballist", "{:7.1e}"),
    ("touchdown_speed", "land v", "{:6.2f}"),
    ("impact_com_dv", "COM Δv", "{:6.2f}"),
    ("peak_force_bw", "peak BW", "{:7.2f}"),
    ("self_clearance", "self clear", "{:10.4f}"),
]
# text beside the numbers: (label key, title); each as wide as its longest entry
TEXT_COLUMNS = [("closest_pair", "closest links")]


def format_checks(checks: list[GaitCheck]) -> str:
    present = [c for c in COLUMNS if any(c[0] in ch.metrics for ch in checks)]
    texts = [
        (key, title, max(len(title), *(len(ch.labels.get(key, "-")) for ch in checks)))
        for key, title in TEXT_COLUMNS
        if any(key in ch.labels for ch in checks)
    ]
    header = (
        f"{'gait':<10} {'speed':>6} "
        + " ".join(f"{title:>{len(fmt.format(0.0))}}" for _, title, fmt in present)
        + "".join(f" {title:<{width}}" for _, title, width in texts)
        + "  result"
    )
    lines = [header]
    for ch in checks:
        cells = []
        for key, _, fmt in present:
            width = len(fmt.format(0.0))
            cells.append(fmt.format(ch.metrics[key]) if key in ch.metrics else f"{'-':>{width}}")
        text = "".join(f" {ch.labels.get(key, '-'):<{width}}" for key, _, width in texts)
        lines.append(
            f"{ch.name:<10} {ch.speed:6.3f} "
            + " ".join(cells)
            + text
            + ("  ok" if ch.ok else "  FAIL: " + "; ".join(ch.failures))
        )
    return "\n".join(lines)
