"""What the steps after the whole-motion solve cost on a crowd, and how often their work is
kept: ``python benches/profile_steps.py [N] [FRAMES]``.

Runs the bench's crowd (:func:`manipret.report.crowd_bench._crowd`, default 8 people x 40
frames) through :func:`manipret.retarget_many` at ``threads=1`` after one untimed job (the
scenes' shared data), with the arm pass (:func:`manipret.retargeting.arms.arm_pass`), the
projection's fade and clear (:mod:`manipret.retargeting.projection`) and leg room's solves
(:func:`manipret.retargeting.legroom.make_legroom`) wrapped: per step and outcome (its result
kept or the input returned unchanged) the calls and their process CPU time, and the share of
the crowd's CPU. The clear's rows also say whether its input had a bone through the furniture
(``crossed``; without one its result can never be kept). Each step's time includes the core
calls it makes; a leg room row is the whole pass, its solves included.
"""

from __future__ import annotations

import collections
import sys
import time


def main(n: int = 8, frames: int = 40) -> None:
    import manipret
    from manipret.report.crowd_bench import _crowd
    from manipret.report.volume import bone_crossings, furniture_of
    from manipret.retargeting import pipeline, projection, solve
    from manipret.retargeting.crowd import retarget_many

    cpu: dict[str, float] = collections.defaultdict(float)
    calls: collections.Counter[str] = collections.Counter()

    def timed(name: str, fn, outcome):
        def run(*args):
            t = time.process_time()
            out = fn(*args)
            took = time.process_time() - t
            key = f"{name} {outcome(args, out)}"
            cpu[key] += took
            calls[key] += 1
            return out

        return run

    def crossed(args) -> bool:
        sk, scene, _, _, out = args[:5]
        furn = furniture_of(scene)
        return furn is not None and bone_crossings(sk, sk.forward(*out), furn).frames > 0

    projection._clear = timed(
        "clear", projection._clear,
        lambda a, o: f"crossed={crossed(a)} kept={o is not a[4]}",
    )  # fmt: skip
    projection._fade = timed("fade", projection._fade, lambda a, o: f"kept={o is not a[4]}")
    solve.arm_pass = timed("arm pass", solve.arm_pass, lambda a, o: f"kept={o is not a[2]}")
    pipeline.make_legroom = timed(
        "leg room", pipeline.make_legroom, lambda a, o: f"kept={o is not a[4]}"
    )
    _, jobs = _crowd(n, frames)
    clf, gen = manipret.ManipulationClassifier.default(), manipret.ReferencePoseGenerator.default()
    retarget_many(jobs[:1], threads=1, classifier=clf, generator=gen)  # shared data, untimed
    cpu.clear()
    calls.clear()
    c0 = time.process_time()
    retarget_many(jobs, threads=1, classifier=clf, generator=gen)
    total = time.process_time() - c0
    print(f"{n} x {frames} frames, threads=1: {total:.2f} s CPU ({n * frames / total:.1f} poses/s)")
    for key in sorted(cpu):
        print(f"  {key}: {calls[key]} calls, {cpu[key]:.2f} s ({100 * cpu[key] / total:.0f} %)")


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:3]))
