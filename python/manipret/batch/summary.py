"""The summary of a batch: every clip's quality report aggregated, and the clips to look at.

Aggregation is generic: whatever goals :meth:`manipret.QualityReport.goals` reports (``{goal:
{value, limit, unit, passed}}``) and whatever numbers its summary has, so stricter or new
metrics appear here without a change. Per goal: how many clips measured it, passed, failed and
could not measure it (``passed`` is ``None``), the median, mean and largest measured value and
the limit. Per numeric summary field: median, mean and largest over the clips that have it.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import numpy as np

__all__ = ["summarize", "table"]


def _stats(values: list[float]) -> dict[str, float | None]:
    v = np.array([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    if not v.size:
        return {"median": None, "mean": None, "max": None}
    return {"median": float(np.median(v)), "mean": float(v.mean()), "max": float(v.max())}


def summarize(
    records: Iterable[dict[str, Any]], *, run: dict[str, Any] | None = None
) -> dict[str, Any]:
    """The summary document of a batch from its clips' records (see :mod:`manipret.batch.state`).

    Returns ``clips`` (count), ``done``, ``failed`` (counts), ``frames`` (total retargeted),
    ``goals`` (``{goal: {limit, unit, measured, passed, failed, not_measured, median, mean,
    max}}``), ``metrics`` (``{field: {clips, median, mean, max}}``), ``goals_failed``
    (``[{clip, goals: [names]}]``), ``errors`` (``[{clip, error}]``) and ``run`` (as given:
    timings, workers, skipped).
    """
    recs = sorted(records, key=lambda r: r["name"])
    done = [r for r in recs if r.get("status") == "done"]
    goals: dict[str, dict[str, Any]] = {}
    values: dict[str, list[float]] = {}
    metrics: dict[str, list[float]] = {}
    goals_failed = []
    for r in done:
        bad = []
        for g, d in (r.get("goals") or {}).items():
            a = goals.setdefault(
                g,
                {"limit": d.get("limit"), "unit": d.get("unit"), "measured": 0, "passed": 0,
                 "failed": 0, "not_measured": 0},
            )  # fmt: skip
            p = d.get("passed")
            if p is None:
                a["not_measured"] += 1
                continue
            a["measured"] += 1
            a["passed" if p else "failed"] += 1
            if not p:
                bad.append(g)
            if isinstance(d.get("value"), int | float):
                values.setdefault(g, []).append(float(d["value"]))
        if bad:
            goals_failed.append({"clip": r["name"], "goals": bad})
        for k, v in (r.get("summary") or {}).items():
            if isinstance(v, int | float) and not isinstance(v, bool):
                metrics.setdefault(k, []).append(float(v))
    for g, a in goals.items():
        a.update(_stats(values.get(g, [])))
    return {
        "clips": len(recs),
        "done": len(done),
        "failed": sum(r.get("status") != "done" for r in recs),
        "frames": int(sum(r.get("frames") or 0 for r in done)),
        "goals": goals,
        "metrics": {k: {"clips": len(v), **_stats(v)} for k, v in sorted(metrics.items())},
        "goals_failed": goals_failed,
        "errors": [
            {"clip": r["name"], "error": r.get("error")} for r in recs if r.get("status") != "done"
        ],
        "run": dict(run or {}),
    }


def _num(x: float | None) -> str:
    return "—" if x is None else f"{x:.4g}"


def table(summary: dict[str, Any], *, max_listed: int = 20) -> str:
    """The summary as text: one row per goal, then the clips whose goals failed and the
    clips that failed (at most ``max_listed`` of each; the JSON has them all)."""
    rows = [
        f"{'goal':28s} {'passed':>7s} {'failed':>7s} {'n/a':>5s} {'median':>10s} {'max':>10s}  limit"
    ]
    for g, a in summary["goals"].items():
        rows.append(
            f"{g:28s} {a['passed']:7d} {a['failed']:7d} {a['not_measured']:5d} "
            f"{_num(a['median']):>10s} {_num(a['max']):>10s}  ≤ {a['limit']:g} {a['unit']}"
        )
    run = summary.get("run", {})
    head = f"clips: {summary['clips']}, done: {summary['done']}, failed: {summary['failed']}"
    if "skipped" in run:
        head += f" (this run: {run.get('ran', 0)} run, {run['skipped']} already done)"
    out = [head, *rows]
    gf = summary["goals_failed"]
    out.append(f"clips with failed goals: {len(gf)}" + (":" if gf else ""))
    out += [f"  {e['clip']}: {', '.join(e['goals'])}" for e in gf[:max_listed]]
    if len(gf) > max_listed:
        out.append(f"  … and {len(gf) - max_listed} more (see summary.json)")
    errs = summary["errors"]
    if errs:
        out.append(f"failed clips: {len(errs)}:")
        out += [f"  {e['clip']}: {e['error']}" for e in errs[:max_listed]]
        if len(errs) > max_listed:
            out.append(f"  … and {len(errs) - max_listed} more (see summary.json)")
    return "\n".join(out)
