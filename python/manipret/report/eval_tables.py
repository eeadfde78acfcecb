"""Tables and JSON of a ``manipret eval`` run (:mod:`manipret.report.evaluation`): one table
per case (goals met, worst and median figures, what penetrates, what the source itself does)
and one over all cases."""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from manipret.report.metrics import GOALS, _clean

if TYPE_CHECKING:
    from manipret.report.evaluation import CaseResult

__all__ = ["format_case", "format_summary", "results_dict", "save_results"]


def _fmt(value: float, unit: str) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "—"
    if unit == "m":
        if value != 0 and abs(value) < 1e-4:
            return f"{value:.1e} m"
        return f"{value * 1000:.1f} mm" if abs(value) < 0.1 else f"{value * 100:.1f} cm"
    if unit == "ratio":
        return f"{100 * value:.1f} %"
    if unit == "rad":
        return f"{math.degrees(value):.2f}°" if value < 0.1 else f"{math.degrees(value):.0f}°"
    if unit == "× source":
        return f"×{value:.2f}"
    if unit == "frames":
        return f"{value:g} fr"
    return f"{value:g}"


def format_case(r: CaseResult, index: int, total: int) -> list[str]:
    """The table of one case (one line when skipped)."""
    head = f"[{index}/{total}] {r.case.name} — {r.case.description}"
    if r.skipped:
        return [f"{head}: SKIPPED ({r.skipped})"]
    if r.error:
        return [f"{head} ({r.frames} frames): ERROR, every goal missed: {r.error}"]
    measured = [g for g in r.goals.values() if g["passed"] is not None]
    ok = sum(bool(g["passed"]) for g in measured)
    lines = [f"{head} ({r.frames} frames, {r.seconds:.0f} s): {ok}/{len(measured)} goals met"]
    lines.append(f"    {'goal':28s} {'worst':>10s} {'median':>10s} {'limit':>10s}")
    for name, g in r.goals.items():
        if g["passed"] is None:
            continue
        unit = g["unit"]
        mu = "mm/fr" if name == "foot_sliding" else unit
        med = r.medians.get(name, math.nan)
        med_s = _fmt(med, "m" if name in ("foot_sliding", "joint_jump") else mu)
        rel = "≤" if g["sense"] == "max" else "≥"
        mark = "ok  " if g["passed"] else "FAIL"
        lines.append(
            f"  {mark} {name:26s} {_fmt(g['value'], unit):>10s} {med_s:>10s} "
            f"{rel} {_fmt(g['limit'], unit):>8s}"
        )
    s = r.summary
    notes = []
    if s.get("penetration_worst"):
        notes.append(f"deepest: {s['penetration_worst']}")
    if s.get("crossing_bones"):
        top = sorted(s["crossing_bones"].items(), key=lambda kv: -kv[1])[:3]
        notes.append("through furniture: " + ", ".join(f"{b} ({n} fr)" for b, n in top))
    if s.get("unrotated_worst") and s.get("unrotated_max_angle", 0) > 1e-3:
        notes.append(f"rotated although never rotated in the input: {s['unrotated_worst']}")
    if s.get("joint_jump_worst"):
        notes.append(f"largest jump: {s['joint_jump_worst']}")
    src_pen = s.get("source_penetration_max_depth")
    if src_pen is not None and np.isfinite(src_pen) and src_pen > 0.001:
        notes.append(f"the source itself: {_fmt(src_pen, 'm')} deep in its own scene, "
                     f"{s.get('source_crossing_frames')} frames with a bone through it")  # fmt: skip
    lines += [f"    {n}" for n in notes]
    return lines


def format_summary(results: Sequence[CaseResult]) -> list[str]:
    """One line per goal over all cases run: cases met / measured, worst, median, worst case."""
    done = [r for r in results if not r.skipped and not r.error]
    errors = [r for r in results if r.error]
    lines = [f"{'goal':28s} {'met':>7s} {'worst':>10s} {'median':>10s} {'limit':>10s}  worst case"]
    for name, (_, limit, unit, sense) in GOALS.items():
        vals = [(r.goals[name]["value"], r.case.name) for r in done
                if r.goals[name]["passed"] is not None]  # fmt: skip
        met = sum(
            bool(r.goals[name]["passed"]) for r in done if r.goals[name]["passed"] is not None
        )
        if not vals:
            lines.append(f"{name:28s} {'n/a':>7s}")
            continue
        v = np.array([x for x, _ in vals])
        w = int(np.argmax(v) if sense == "max" else np.argmin(v))
        lines.append(
            f"{name:28s} {met:>3d}/{len(vals):<3d} {_fmt(float(v[w]), unit):>10s} "
            f"{_fmt(float(np.median(v)), unit):>10s} {'≤' if sense == 'max' else '≥'}"
            f"{_fmt(limit, unit):>9s}  {vals[w][1]}"
        )
    n_ok = sum(not r.failed for r in done)
    skipped = sum(bool(r.skipped) for r in results)
    err = f" ({', '.join(r.case.name for r in errors)})" if errors else ""
    lines.append(
        f"cases meeting every goal: {n_ok}/{len(done) + len(errors)}; "
        f"failed with an error: {len(errors)}{err}; skipped: {skipped}"
    )
    return lines


def results_dict(results: Sequence[CaseResult], **meta: Any) -> dict[str, Any]:
    """JSON-safe content of an evaluation: ``meta`` (e.g. seconds, quick), per goal the cases
    met / measured, and every case (:meth:`CaseResult.to_dict`)."""
    done = [r for r in results if not r.skipped and not r.error]
    goals = {}
    for name in GOALS:
        m = [r for r in done if r.goals[name]["passed"] is not None]
        goals[name] = {
            "met": sum(bool(r.goals[name]["passed"]) for r in m),
            "measured": len(m),
            "failed_cases": [r.case.name for r in m if not r.goals[name]["passed"]],
        }
    return _clean({
        **meta,
        "cases_run": len(done),
        "cases_skipped": [{"name": r.case.name, "reason": r.skipped} for r in results if r.skipped],
        "cases_failed_with_error": [{"name": r.case.name, "error": r.error}
                                    for r in results if r.error],
        "cases_meeting_every_goal": sum(not r.failed for r in done),
        "goals": goals,
        "cases": [r.to_dict() for r in results],
    })  # fmt: skip


def save_results(results: Sequence[CaseResult], path: str | os.PathLike[str], **meta: Any) -> None:
    """Write :func:`results_dict` as JSON to ``path``, atomically."""
    import json

    from manipret.io.atomic import atomic_write

    with atomic_write(path, "w") as fh:
        json.dump(results_dict(results, **meta), fh, indent=1, allow_nan=False)
        fh.write("\n")
