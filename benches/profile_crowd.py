"""Where a crowd's CPU time goes: ``python benches/profile_crowd.py [N] [FRAMES]``.

Runs the bench's crowd (:func:`manipret.report.crowd_bench._crowd`, default 8 people × 40
frames) through :func:`manipret.retarget_many` at ``threads=1`` under cProfile with process
CPU time as the clock, after one untimed job that builds the shared scene data. Prints the
total, the time inside ``manipret._core`` calls per kernel and per calling Python function,
and the Python functions with the most time of their own. A profile, not a benchmark:
cProfile slows the Python glue (not the core calls), so the glue's share is an upper bound.
"""

from __future__ import annotations

import cProfile
import pstats
import sys
import time


def main(n: int = 8, frames: int = 40) -> None:
    import manipret
    from manipret.report.crowd_bench import _crowd
    from manipret.retargeting.crowd import retarget_many

    _, jobs = _crowd(n, frames)
    clf, gen = manipret.ManipulationClassifier.default(), manipret.ReferencePoseGenerator.default()
    retarget_many(jobs[:1], threads=1, classifier=clf, generator=gen)  # shared data, untimed
    prof = cProfile.Profile(time.process_time)
    c0 = time.process_time()
    prof.enable()
    retarget_many(jobs, threads=1, classifier=clf, generator=gen)
    prof.disable()
    total = time.process_time() - c0
    stats = pstats.Stats(prof)
    raw = stats.stats  # type: ignore[attr-defined]
    core: dict[str, float] = {}
    by_caller: dict[str, float] = {}
    own: list[tuple[float, str]] = []
    for (file, line, name), (_, ncalls, tt, _ct, callers) in raw.items():
        label = f"{file.rsplit('/python/', 1)[-1]}:{line}({name})"
        if "manipret._core" in name or "Core" in name:
            core[name] = core.get(name, 0.0) + tt
            for (cf, cl, cn), (_, _, ctt, _) in callers.items():
                key = f"{cf.rsplit('/python/', 1)[-1]}:{cl}({cn}) -> {name}"
                by_caller[key] = by_caller.get(key, 0.0) + ctt
        else:
            own.append((tt, f"{label} x{ncalls}"))
    in_core = sum(core.values())
    print(
        f"{n} x {frames} frames, threads=1: {total:.2f} s CPU, {n * frames / total:.1f} poses/s"
        f" (under cProfile); core calls {in_core:.2f} s ({100 * in_core / total:.0f} %)"
    )
    print("core kernels:")
    for k, v in sorted(core.items(), key=lambda kv: -kv[1]):
        print(f"  {v:7.2f} s {100 * v / total:5.1f} %  {k}")
    print("core time by calling function:")
    for k, v in sorted(by_caller.items(), key=lambda kv: -kv[1])[:25]:
        print(f"  {v:7.2f} s {100 * v / total:5.1f} %  {k}")
    print("Python functions, own time:")
    for tt, label in sorted(own, reverse=True)[:30]:
        print(f"  {tt:7.2f} s {100 * tt / total:5.1f} %  {label}")
    stats.dump_stats("/tmp/profile_crowd.pstats")


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:3]))
