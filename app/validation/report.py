"""Text and JSON forms of the fit's results (``tof-tracker validate``)."""

from __future__ import annotations

import math
from typing import Any

from app.validation.fit import Fitted, OrientationResult, RoomResult
from app.validation.runs import Continuous
from app.validation.tables import Comparison


def _mm(v: float) -> str:
    return "-" if not math.isfinite(v) else f"{v:.1f}"


def spots_line(c: Comparison) -> str:
    """Per-spot mean error (mm) and worst std factor, in the table's order."""
    return ", ".join(f"{s.label} {_mm(s.mean_error_mm)}" for s in c.spots)


def comparison_table(c: Comparison, title: str) -> list[str]:
    """One experiment spot by spot: means, mean offset, stds and their ratios."""
    lines = [title, "| spot | truth | table mean | sim mean | sim - table | table std x, y | "
             "sim std x, y | ratio x, y |", "|---|---|---|---|---|---|---|---|"]
    for s in c.spots:
        t, m = s.table, s.sim
        lines.append(
            f"| {s.label} | ({t.truth[0]:g}, {t.truth[1]:g}) | ({t.mean[0]:.0f}, {t.mean[1]:.0f})"
            f" | ({m.mean[0]:.0f}, {m.mean[1]:.0f}) | ({s.d_mean[0]:+.1f}, {s.d_mean[1]:+.1f})"
            f" = {_mm(s.mean_error_mm)} | {t.std[0]:.1f}, {t.std[1]:.1f} | "
            f"{m.std[0]:.1f}, {m.std[1]:.1f} | {s.std_ratio[0]:.2f}, {s.std_ratio[1]:.2f} |")
    lines.append(f"RMS of the per-spot mean errors {_mm(c.rms_mean_mm)} mm, worst "
                 f"{_mm(c.worst_mean_mm)} mm; Table 3 average std: sim / table = "
                 f"{c.std_avg_ratio:.2f}; worst single std cell off by a factor "
                 f"{c.worst_std_factor:.2f}")
    return lines


def params_text(p: Continuous) -> str:
    parts = [f"excess {p.excess_mm:.1f} mm"]
    if p.offsets_mm != (0.0, 0.0):
        parts.append(f"offsets left {p.offsets_mm[0]:+.1f} / right {p.offsets_mm[1]:+.1f} mm")
    if p.sigma_bias:
        parts.append(f"weak-return bias {p.sigma_bias:.2f} sigma")
    if p.range_scale != 1.0:
        parts.append(f"range scale {p.range_scale:.3f}")
    if p.noise_scale != 1.0:
        parts.append(f"noise x{p.noise_scale:.2f}")
    return ", ".join(parts)


def orientation_lines(results: list[OrientationResult], top: int = 8) -> list[str]:
    lines = ["Stage 1: distance convention x orientation (both sensors alike), noise-free, "
             "yaw 0, excess fitted; exp2 per-spot mean errors",
             "| convention | roll | mirrored | excess mm | RMS mm | per spot |",
             "|---|---|---|---|---|---|"]
    shown = results[:top] + [r for r in results[top:] if r.roll_deg == 0 and not r.mirrored]
    for r in shown:
        lines.append(f"| {r.convention} | {r.roll_deg:g} | {'yes' if r.mirrored else 'no'} | "
                     f"{r.excess_mm:g} | {_mm(r.comparison.rms_mean_mm)} | "
                     f"{spots_line(r.comparison)} |")
    return lines


def fitted_lines(title: str, rows: list[Fitted]) -> list[str]:
    lines = [title, "| model | yaws left, right | values | RMS mm | worst mm | per spot |",
             "|---|---|---|---|---|---|"]
    for f in rows:
        y = f.world.yaws_deg
        lines.append(f"| {f.name} | {y[0]:+g}, {y[1]:+g} | {params_text(f.params)} | "
                     f"{_mm(f.comparison.rms_mean_mm)} | {_mm(f.comparison.worst_mean_mm)} | "
                     f"{spots_line(f.comparison)} |")
    return lines


def room_lines(results: list[RoomResult], top: int = 6) -> list[str]:
    lines = ["Stage 4: room light on exp1's std (RMS log ratio over 8 cells); exp1's means "
             "are a prediction",
             "| ambient kcps | noise gain | detect SNR | std log RMS | mean RMS mm (P3/P4 "
             "swapped) | mean RMS mm (as printed) | per spot (swapped) |",
             "|---|---|---|---|---|---|---|"]
    for r in results[:top]:
        lines.append(f"| {r.ambient_kcps:g} | {r.noise_gain:g} | {r.detect_snr:g} | "
                     f"{r.std_log_rms:.2f} | {_mm(r.swapped.rms_mean_mm)} | "
                     f"{_mm(r.as_printed.rms_mean_mm)} | {spots_line(r.swapped)} |")
    invalid = [r for r in results if not r.valid]
    if invalid:
        lines.append(f"{len(invalid)} of {len(results)} settings rejected: with them the "
                     "program would have divided by zero (a zone of sensor one with no "
                     "target) in more than 10 % of frames, which the real one never did")
    return lines


def comparison_json(c: Comparison) -> dict[str, Any]:
    return {"experiment": c.experiment, "rms_mean_mm": c.rms_mean_mm,
            "worst_mean_mm": c.worst_mean_mm, "std_avg_ratio": c.std_avg_ratio,
            "worst_std_factor": c.worst_std_factor,
            "spots": [{"label": s.label, "truth_mm": list(s.truth), "d_mean_mm": list(s.d_mean),
                       "mean_error_mm": s.mean_error_mm, "std_ratio": list(s.std_ratio),
                       "table_std_mm": list(s.table.std), "sim_std_mm": list(s.sim.std),
                       "valid": s.sim.valid} for s in c.spots]}


def fitted_json(f: Fitted) -> dict[str, Any]:
    p = f.params
    return {"name": f.name, "convention": f.world.convention,
            "rolls_deg": list(f.world.rolls_deg), "yaws_deg": list(f.world.yaws_deg),
            "excess_mm": p.excess_mm, "offsets_mm": list(p.offsets_mm),
            "sigma_bias": p.sigma_bias, "range_scale": p.range_scale,
            "noise_scale": p.noise_scale, "comparison": comparison_json(f.comparison)}
