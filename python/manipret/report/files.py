"""The files of a retargeting run, usable from the API: ``report.json`` and the pictures.

:func:`report_dict` / :func:`save_report` give what ``manipret retarget --report`` writes: the
quality report (summary, goals, pass/fail, per-frame arrays), the labels and the contacts
grouped by joint, parts, kind and status. :func:`save_pictures` writes the Figure-1-style
comparisons and the timeline that ``--render`` writes.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from manipret.io.atomic import atomic_write

__all__ = ["report_dict", "save_report", "contact_summary", "save_pictures"]


def contact_summary(result: Any) -> list[dict[str, Any]]:
    """Contacts of a :class:`~manipret.retargeting.pipeline.RetargetResult` grouped by
    (joint, source part, target part, kind, status), with frame counts and the pipeline's own
    per-contact errors (metres; the report's honest contact error is in ``summary``)."""
    groups: dict[tuple, list] = {}
    for c in result.contacts:
        groups.setdefault((c.joint, c.source_part, c.part, c.kind, c.status), []).append(c)
    out = []
    for (joint, sp, tp, kind, status), cs in sorted(
        groups.items(), key=lambda kv: (kv[0][0], kv[0][3], kv[0][4])
    ):
        errs = np.array([c.error for c in cs], dtype=float)
        errs = errs[np.isfinite(errs)]
        out.append(
            {
                "joint": joint,
                "source_part": sp,
                "target_part": tp,
                "kind": kind,
                "status": status,
                "frames": len(cs),
                "error_max_m": round(float(errs.max()), 6) if errs.size else None,
                "error_mean_m": round(float(errs.mean()), 6) if errs.size else None,
            }
        )
    return out


def report_dict(result: Any, *, per_frame: bool = True) -> dict[str, Any]:
    """JSON-safe ``report.json`` content of a retargeting result: ``summary``, ``goals``,
    ``passed``, ``failed`` (names of failing goals), ``per_frame`` (when asked), ``labels``
    (counts, per frame, classifier scores) and ``contacts`` (:func:`contact_summary`)."""
    data = result.report.to_dict(per_frame=per_frame)
    data["failed"] = result.report.failed()
    data["labels"] = {
        "manipulating_frames": int(result.labels.sum()),
        "frames": int(result.labels.size),
        "per_frame": result.labels.astype(int).tolist(),
        "scores": np.round(result.scores.astype(float), 4).tolist(),
    }
    data["contacts"] = contact_summary(result)
    return data


def save_report(result: Any, path: str | os.PathLike[str]) -> None:
    """Write :func:`report_dict` as JSON to ``path``, atomically."""
    text = json.dumps(report_dict(result), indent=1, allow_nan=False)
    with atomic_write(path, "w") as fh:
        fh.write(text + "\n")


def save_pictures(
    result: Any,
    source: Any,
    target: Any,
    path: str | os.PathLike[str],
    *,
    stage: Callable[[Path], Path] | None = None,
) -> list[str]:
    """Figure-1-style PNGs of a result: the middle manipulating frame at ``path``, the middle
    non-manipulating one at ``<stem>_not_manipulating.png`` (when there are such frames) and
    the timeline of the largest kept contact error and the penetration at
    ``<stem>_timeline.png``. Returns the paths written. ``stage(path)`` gives the file each is
    really written to (e.g. :meth:`manipret.io.atomic.OutputSet.stage`; default: the path)."""
    put = stage or (lambda q: q)
    from manipret.report import render

    path = Path(path)
    sk = result.motion.skeleton
    out_pos = result.motion.positions()
    lab = result.labels
    frames = []
    if lab.any():
        idx = np.flatnonzero(lab)
        frames.append(("manipulating", int(idx[len(idx) // 2])))
    if (~lab).any():
        idx = np.flatnonzero(~lab)
        frames.append(("not_manipulating", int(idx[len(idx) // 2])))
    written = []
    for k, (name, f) in enumerate(frames):
        p = path if k == 0 else path.with_name(f"{path.stem}_{name}{path.suffix}")
        contacts = [
            {
                "joint": c.joint if c.joint in sk.names else sk.roles[c.joint],
                "status": c.status,
                "kind": c.kind,
            }
            for c in result.contacts_of(f)
        ]
        render.render_comparison(
            put(p), source, result.source_positions[f], target, out_pos[f], sk, contacts,
            title=f"frame {f} of {len(lab)}", manipulating=bool(lab[f]),
        )  # fmt: skip
        written.append(str(p))
    series = {}
    for key, label in (("contact_error", "largest kept contact error"),
                       ("penetration", "deepest capsule penetration")):  # fmt: skip
        if key in result.report.per_frame:
            series[label] = np.asarray(result.report.per_frame[key], dtype=float)
    if series:
        tl = path.with_name(f"{path.stem}_timeline{path.suffix}")
        render.plot_timeline(put(tl), series, lab, result.motion.fps)
        written.append(str(tl))
    return written
