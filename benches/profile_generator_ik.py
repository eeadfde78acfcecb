"""The generator's IK in the bench crowd: ``python benches/profile_generator_ik.py [REPS] [OUT.npz]``.

Runs the bench's crowd (:func:`manipret.report.crowd_bench._crowd`, 8 people × 40 frames)
through :func:`manipret.retarget_many` at ``threads=1`` once, recording every IK call of
:meth:`manipret.ReferencePoseGenerator.generate` (the reference poses: 147 problems), then
solves those calls again ``REPS`` times (default 5) on a 1-thread core pool and prints the
least process CPU time, per problem, and the LM iterations (mean, at the 100 cap, most).
With ``OUT.npz`` the solved rotations and roots are saved (``rot{i}``, ``root{i}`` per call),
so two builds can be compared bit for bit.
"""

from __future__ import annotations

import sys
import time
from typing import Any

import numpy as np


def main(reps: int = 5, out: str | None = None) -> None:
    import manipret
    import manipret.refpose.generator as generator
    from manipret import kernels
    from manipret.ik.solve import solve_ik
    from manipret.report.crowd_bench import _crowd
    from manipret.retargeting.crowd import retarget_many

    calls: list[tuple[Any, dict[str, Any], dict[str, Any]]] = []

    def recording(sk: Any, targets: Any, **kw: Any) -> Any:
        calls.append((sk, dict(targets), kw))
        return solve_ik(sk, targets, **kw)

    _, jobs = _crowd(8, 40)
    clf = manipret.ManipulationClassifier.default()
    gen = manipret.ReferencePoseGenerator.default()
    generator.solve_ik = recording  # type: ignore[assignment]
    try:
        retarget_many(jobs, threads=1, classifier=clf, generator=gen)
    finally:
        generator.solve_ik = solve_ik
    best = float("inf")
    results: list[Any] = []
    with kernels.core_threads(1):
        for _ in range(reps):
            c0 = time.process_time()
            results = [solve_ik(sk, t, **kw) for sk, t, kw in calls]
            best = min(best, time.process_time() - c0)
    its = np.concatenate([r.iterations for r in results])
    print(
        f"{len(calls)} calls, {len(its)} problems: {best:.3f} s CPU (least of {reps}), "
        f"{1000 * best / len(its):.2f} ms per problem; LM iterations mean {its.mean():.1f}, "
        f"{int((its >= 100).sum())} at the 100 cap, most {int(its.max())}"
    )
    if out:
        arrays = {f"rot{i}": r.rotations for i, r in enumerate(results)}
        arrays.update({f"root{i}": r.root_positions for i, r in enumerate(results)})
        np.savez(out, **arrays)


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 5, sys.argv[2] if len(sys.argv) > 2 else None)
