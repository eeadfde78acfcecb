"""The synthetic clips measured alone, in their own furniture (issue 10 §4): no retargeting.

For every synthetic case of the evaluation (:func:`manipret.report.evaluation.default_cases`:
the demo, the 12 ``synth_*`` clips and the three in other source scenes) the source clip is
built exactly as the eval builds it (:func:`manipret.synth.clips.build_clip`) and measured
against the scene it is made in and against its own rules' hard targets:

* **through**: frames where some bone's segment crosses a furniture surface
  (:func:`manipret.report.volume.bone_crossings`);
* **deep**: frames whose capsules (:mod:`manipret.body.capsules`) overlap the furniture by
  more than :data:`~manipret.synth.checks.PENETRATION_LIMIT` (1 cm), and the deepest and
  median overlap (m) (:func:`manipret.report.volume.capsule_penetration`, samples ≤ 2 cm
  apart, not the settle solve's);
* **miss**: frames where a hard target (pelvis, feet, hands and elbows a rule places; weight
  ≥ 0.5 on that frame) is missed by more than
  :data:`~manipret.synth.checks.TARGET_TOLERANCE` (1 cm), and the worst miss (m), by forward
  kinematics of the final pose.

``python3 -m manipret.synth.audit [CASE ...] [--json OUT]`` prints one row per case.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass

import numpy as np

from manipret.scene.scene import Scene
from manipret.synth.checks import PENETRATION_LIMIT, TARGET_TOLERANCE, capsule_depth
from manipret.synth.clips import Clip, build_clip

__all__ = ["SourceFigures", "clip_figures", "eval_sources", "main"]


@dataclass(frozen=True)
class SourceFigures:
    """One synthetic clip in its own scene. Counts are frames; depths and misses metres."""

    case: str
    frames: int
    through: int
    deep: int
    max_depth: float
    median_depth: float
    miss: int
    worst_miss: float

    def row(self) -> str:
        """One line of the table (cm)."""
        return (
            f"{self.case:24s} n={self.frames:3d} through={self.through:3d} "
            f"deep>1cm={self.deep:3d} max={100 * self.max_depth:5.1f}cm "
            f"median={100 * self.median_depth:4.1f}cm miss>1cm={self.miss:3d} "
            f"worst={100 * self.worst_miss:5.1f}cm"
        )


def hard_misses(clip: Clip) -> np.ndarray:
    """``(F,)`` float64: the largest distance (m) of a frame's hard joints from their targets
    (0 on frames without one), from the clip's final joint positions."""
    sk = clip.motion.skeleton
    pos = clip.motion.positions()
    out = np.zeros(len(pos))
    for f, (t, hard) in enumerate(zip(clip.targets, clip.hard, strict=True)):
        for k in hard:
            out[f] = max(out[f], float(np.linalg.norm(pos[f, sk.index(k)] - t[k])))
    return out


def clip_figures(clip: Clip, scene: Scene, case: str = "") -> SourceFigures:
    """The figures (module docstring) of ``clip`` in ``scene``, the scene it was made in."""
    pos = clip.motion.positions()
    depth, through = capsule_depth(clip.motion.skeleton, pos, scene)
    miss = hard_misses(clip)
    return SourceFigures(
        case,
        len(pos),
        int(through.sum()),
        int((depth > PENETRATION_LIMIT).sum()),
        float(depth.max()),
        float(np.median(depth)),
        int((miss > TARGET_TOLERANCE).sum()),
        float(miss.max()),
    )


def eval_sources(names: Sequence[str] | None = None) -> Iterator[tuple[str, Clip, Scene]]:
    """``(case name, clip, source scene)`` of each synthetic eval case (those in ``names``
    when given), each clip built as the eval builds its source, one at a time."""
    from manipret.errors import InputError
    from manipret.report.evaluation import _scene_path, default_cases
    from manipret.scene.workplace import workplace_of
    from manipret.synth.poses import participants

    cases = [c for c in default_cases() if not c.capture]
    known = {c.name for c in cases}
    unknown = sorted(set(names or ()) - known)
    if unknown:
        raise InputError(f"unknown synthetic case {', '.join(unknown)}; known: {', '.join(known)}")
    for case in cases:
        if names and case.name not in names:
            continue
        path = _scene_path(case.source)
        if path is None:
            raise InputError(f"case {case.name}: source scene {case.source} is not there")
        scene = Scene.from_file(path)
        person = None if case.participant is None else participants(10, 0)[case.participant]
        clip = build_clip(list(case.kinds), workplace_of(scene), person, frames=case.frames,
                          fps=30.0, seed=case.seed)  # fmt: skip
        yield case.name, clip, scene


def main(argv: Sequence[str] | None = None) -> int:
    """Print (and with ``--json`` save) the figures of the synthetic eval sources."""
    ap = argparse.ArgumentParser(prog="python3 -m manipret.synth.audit", description=__doc__)
    ap.add_argument("cases", nargs="*", help="synthetic eval cases (default: all)")
    ap.add_argument("--json", help="write the figures to this JSON file")
    args = ap.parse_args(argv)
    rows = []
    t0 = time.perf_counter()
    for case, clip, scene in eval_sources(args.cases or None):
        fig = clip_figures(clip, scene, case)
        rows.append(fig)
        print(fig.row(), f"({time.perf_counter() - t0:.0f}s)", flush=True)
        t0 = time.perf_counter()
    total = {k: sum(getattr(r, k) for r in rows) for k in ("through", "deep", "miss")}
    print(
        f"total frames: through={total['through']} deep>1cm={total['deep']} miss>1cm={total['miss']}"
    )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump([asdict(r) for r in rows], fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
