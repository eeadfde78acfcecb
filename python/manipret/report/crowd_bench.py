"""The crowd rows of ``manipret bench``: :func:`manipret.retarget_many` at 1 and 2 threads.

The crowd: ``N`` synthetic people of different heights (:func:`manipret.synth.poses.participants`,
1.52–1.92 m, proportions varied), each with its own synthetic clip
(:func:`manipret.synth.poses.synthesize_clip`: typing, then leaning back, ``F`` frames at
30 fps; synthesis is not timed), all retargeted from the bundled office scene to the bundled
drafting scene (shared scene objects). One untimed call first builds what the scenes share
(BVHs, analysis, sample points, correspondence), so both thread counts time the same work.
The runs at 1 and 2 threads are interleaved; ``threads`` is the cores used: that many jobs at
once, each worker's core calls on a 1-thread rayon pool of its own
(:func:`manipret.kernels.core_threads`), so the 1-thread row runs on one core and the ratio
of the rows is the scaling. Figures are **wall time** (the only measure of scaling; the load
average and the cores used, process CPU over wall, are printed with them) and the two runs
must give identical results. On a shared machine wall-time scaling says
little, so the row also gives the share of the crowd's CPU time spent inside the Rust core's
calls (which release the GIL; an untimed run with a profile hook on C calls) and the Amdahl
bound on 2 threads it implies. Every crowd member's
:class:`~manipret.report.metrics.QualityReport` goals are checked: the row names each member
that misses one and which (nothing is hidden).

The peer of the 1-thread row is the goal of the issue (20,000 poses/s on 2 cores). The
reference rows set the core beside the pure-NumPy pipeline
(:func:`manipret.twins.pipeline.retarget_reference`: the same pipeline with every core kernel
replaced by its twin) on the same job cut to its first few frames (the reference takes
seconds per frame): both on that job at 1 thread, in process CPU time (the core on a 1-thread
pool; the reference's BLAS held to 1 thread), the scenes' shared analysis built
beforehand as for the crowd; then the crowd's 1-thread rate in process CPU time against the
reference's rate (the issue's goal: at least 1,000 times). The row prints how far the reference's joints are from
the core's (float64 twins against the core's float32 kernels: about 0.1 mm).
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np

from manipret.report.bench import Row

__all__ = ["crowd_table", "CROWD_KINDS"]

CROWD_KINDS = ("typing", "leaning_back")
#: poses/s the crowd should reach on 2 cores (issue "Crowds at speed").
CROWD_GOAL = 20_000


def _crowd(n: int, frames: int):
    from manipret.scene.scene import bundled_scene
    from manipret.scene.workplace import workplace_of
    from manipret.synth.poses import participants, synthesize_clip

    office, drafting = bundled_scene("office"), bundled_scene("drafting")
    wp = workplace_of(office)
    people = participants(n, seed=4)
    clips = [
        synthesize_clip(list(CROWD_KINDS), wp, p, frames=frames, fps=30.0, seed=10 + i)[0]
        for i, p in enumerate(people)
    ]
    return people, [(m, office, drafting) for m in clips]


def _same(a, b) -> bool:
    return all(
        np.array_equal(x.motion.rotations, y.motion.rotations)
        and np.array_equal(x.motion.root_positions, y.motion.root_positions)
        for x, y in zip(a, b, strict=True)
    )


def _quality(people, results) -> tuple[int, str]:
    """Members meeting every measured goal, and per missed goal the members that miss it
    and the worst value: ``"goal: p00, p03 (worst 0.0631); ..."``."""
    missed: dict[str, list[tuple[str, float]]] = {}
    ok = 0
    for p, res in zip(people, results, strict=True):
        goals = res.report.goals()
        failed = [k for k, g in goals.items() if g["passed"] is False]
        ok += not failed
        for k in failed:
            missed.setdefault(k, []).append((p.name, float(goals[k]["value"])))
    text = "; ".join(
        f"{k}: {', '.join(n for n, _ in v)} (worst {max(x for _, x in v):.3g})"
        for k, v in missed.items()
    )
    return ok, text or "every goal met"


def _rust_share(jobs, clf, gen) -> float:
    """The share of the crowd's CPU time spent inside ``manipret._core`` calls (which release
    the GIL; measured with a profile hook on C calls, process CPU time), the rest being
    Python that holds it: the parallel part for Amdahl's bound. Untimed run."""
    from manipret.retargeting.crowd import retarget_many

    inside = [0.0]
    start: list[float] = []

    def core(fn: object) -> bool:
        owner = getattr(fn, "__self__", None)
        module = getattr(fn, "__module__", None) or type(owner).__module__
        return module == "manipret._core"

    def hook(frame: object, event: str, arg: object) -> None:
        if event == "c_call" and core(arg):
            start.append(time.process_time())
        elif event in ("c_return", "c_exception") and start and core(arg):
            inside[0] += time.process_time() - start.pop()

    t = time.process_time()
    sys.setprofile(hook)
    try:
        retarget_many(jobs, threads=1, classifier=clf, generator=gen)
    finally:
        sys.setprofile(None)
    return inside[0] / max(time.process_time() - t, 1e-9)


def _reference_rows(jobs, clf, gen, frames: int, crowd_rate: float, size: str) -> list[Row]:
    """The reference pipeline beside the core on the first job's first ``frames`` frames (1
    thread, process CPU time, median of 3 runs for the core, one reference run), and the
    crowd's 1-thread rate in process CPU time (``crowd_rate``, poses/s) against the
    reference's."""
    from threadpoolctl import threadpool_limits

    from manipret.retargeting.crowd import retarget_many
    from manipret.twins.pipeline import retarget_reference

    motion, src, tgt = jobs[0]
    part = motion[:frames]
    core_s, core_out = [], None
    for _ in range(3):
        t = time.process_time()
        core_out = retarget_many([(part, src, tgt)], threads=1, classifier=clf, generator=gen)[0]
        core_s.append(time.process_time() - t)
    t = time.process_time()
    with threadpool_limits(1):
        ref = retarget_reference(part, src, tgt, classifier=clf, generator=gen)
    ref_s = time.process_time() - t
    assert core_out is not None
    gap = float(np.abs(ref.motion.positions() - core_out.motion.positions()).max())
    same = bool(np.array_equal(ref.labels, core_out.labels))
    c_rate, r_rate = frames / float(np.median(core_s)), frames / ref_s
    how = (
        f"first {frames} frames of the crowd's first job; process CPU time, 1 thread; "
        f"labels {'equal' if same else 'DIFFER'}, joints within {gap:.1e} m of the core's"
    )
    return [
        Row(f"reference pipeline (NumPy twins), 1 × {frames} frames, 1 thread",
            f"{r_rate:,.3f} poses/s", f"core {c_rate:,.1f} poses/s on the same job",
            f"{c_rate / r_rate:,.0f}x", how),
        Row(f"crowd, {size}, 1 thread, vs the reference pipeline", f"{crowd_rate:,.1f} poses/s",
            f"reference {r_rate:,.3f} poses/s", f"{crowd_rate / r_rate:,.0f}x",
            "goal >= 1,000x (issue); process CPU time of both, the crowd's at 1 thread; the "
            "reference on the row above's job"),
    ]  # fmt: skip


def crowd_table(quick: bool = False) -> list[Row]:
    """Crowd rows (see the module docstring)."""
    from manipret.classify.classifier import ManipulationClassifier
    from manipret.refpose.generator import ReferencePoseGenerator
    from manipret.retargeting.crowd import retarget_many

    # 8 people: with 4, the members' costs (1.6-4.6 s CPU each) could not be split evenly
    # over 2 threads, which alone capped the scaling at 1.64x (a crowd is many characters).
    n, frames, rounds = (2, 6, 1) if quick else (8, 40, 1)
    people, jobs = _crowd(n, frames)
    clf, gen = ManipulationClassifier.default(), ReferencePoseGenerator.default()
    retarget_many(jobs[:1], threads=1, classifier=clf, generator=gen)  # shared data, untimed
    wall: dict[int, list[float]] = {1: [], 2: []}
    cpu: dict[int, list[float]] = {1: [], 2: []}
    out: dict[int, list] = {}
    for _ in range(rounds):
        for threads in (1, 2):
            t, c = time.perf_counter(), time.process_time()
            out[threads] = retarget_many(jobs, threads=threads, classifier=clf, generator=gen)
            wall[threads].append(time.perf_counter() - t)
            cpu[threads].append(time.process_time() - c)
    if not _same(out[1], out[2]):
        raise RuntimeError("bench: retarget_many differs between 1 and 2 threads")
    poses = n * frames
    w1, w2 = float(np.median(wall[1])), float(np.median(wall[2]))
    used = float(np.median(cpu[2])) / w2
    used1 = float(np.median(cpu[1])) / w1
    ok, misses = _quality(people, out[1])
    par = _rust_share(jobs, clf, gen)
    bound = 1 / ((1 - par) + par / 2)
    size = f"{n} × {frames} frames"
    heights = f"heights {people[0].height:.2f}–{people[-1].height:.2f} m"
    how = (f"wall time, median of {rounds}; synthetic clips ({'+'.join(CROWD_KINDS)}), {heights}; "
           "threads = cores: jobs at once and the core's rayon pool (1 thread = 1 core)")  # fmt: skip
    load = os.getloadavg()[0]
    goal = f"goal {CROWD_GOAL:,} poses/s"
    cpu_rate = poses / float(np.median(cpu[1]))
    ref_rows = _reference_rows(jobs, clf, gen, 1 if quick else 2, cpu_rate, size)
    return [
        Row(f"crowd, {size}, 1 thread", f"{poses / w1:,.1f} poses/s", goal,
            f"1/{CROWD_GOAL * w1 / poses:,.0f} of goal",
            f"{how}; {used1:.2f} cores used (CPU/wall); {cpu_rate:,.1f} poses/s of CPU time"),
        Row(f"crowd, {size}, 2 threads", f"{poses / w2:,.1f} poses/s", "crowd at 1 thread",
            f"{w1 / w2:.2f}x",
            f"{how}; {used:.2f} cores used (CPU/wall), load average {load:.2f}; same results; "
            f"{100 * par:.0f} % of the CPU in the core (GIL released, 1 thread): bound {bound:.2f}x"),
        Row(f"crowd, {size}, quality goals", f"{ok}/{n} members meet every goal",
            "QualityReport goals", "-", misses),
        *ref_rows,
    ]  # fmt: skip


def long_clip_row() -> Row:
    """The long-clip memory figure is measured by benches/bench_long_clip.py (minutes, not
    within the two-minute table); this row says so."""
    return Row(
        "long clip, peak memory",
        "not in the 2-minute run",
        "goal < 1 GiB at 100k frames",
        "-",
        "python3 -m pytest benches/bench_long_clip.py -s (5,000 frames, own subprocess)",
    )
