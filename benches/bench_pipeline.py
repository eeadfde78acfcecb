"""Retargeting throughput (frames/s): one character with the stages timed, then a crowd.

(a) One synthetic clip (typing, then leaning back: both branches and a transition) from the
bundled office scene to the bundled drafting scene. The stages are timed by wrapping the public
functions :func:`manipret.retargeting.pipeline` calls (``time.perf_counter`` around each call):

* features + classification — ``classifier_features``, the classifier, label smoothing;
* correspondence + descriptors — ``sample_points``, ``correspond``, descriptor encode/transfer;
* generator — ``ReferencePoseGenerator.generate`` and the smoothing of its poses;
* per-frame IK loop — first to last ``_solve_frame`` (IK, push-out, the per-frame targets);
* report — contact table, body points, signed distances, ``QualityReport.compute``;
* scene analysis — ``workplace_of``, ``Scene.support_regions``, ``Scene.task_plane`` (both scenes, cached on them);
* other — the rest (source contacts, snapping onto the target parts, stance detection).

(b) A crowd: N participants of different heights (:func:`manipret.synth.poses.participants`), each
with its own synthesized clip, retargeted one after the other with the same models and the
same scene correspondence (it depends on the scenes only). Every output is checked before the
figures are printed: bone lengths exact (< 1e-5 m) and kept manipulation contacts within 5 mm.
Clip synthesis is not timed.

    python -m pytest benches/bench_pipeline.py -s                      # small sizes
    MANIPRET_BENCH=full python -m pytest benches/bench_pipeline.py -s  # 120 frames; crowds of 10 and 50
    python -m pytest benches/bench_pipeline.py -s --benchmark-enable   # the same big run
    python -m pytest benches/bench_pipeline.py --benchmark-disable     # CI: tiny, correctness only
"""

from __future__ import annotations

import contextlib
import importlib
import os
import time
from collections.abc import Callable, Iterator
from typing import Any

import manipret
import numpy as np
import pytest
from manipret.scene.scene import Scene
from manipret.scene.workplace import workplace_of
from manipret.synth.poses import participants, synthesize_clip
from manipret.transfer.descriptors import RelationshipDescriptors

# The module (``manipret.retargeting.pipeline`` the attribute is the function).
rt = importlib.import_module("manipret.retargeting.pipeline")
rt_contacts = importlib.import_module("manipret.retargeting.contacts")
rt_solve = importlib.import_module("manipret.retargeting.solve")

KINDS = ["typing", "leaning_back"]
FPS = 30.0
STAGES = (
    "features + classification",
    "correspondence + descriptors",
    "generator",
    "per-frame IK loop",
    "report",
    "scene analysis",
)
#: size name -> (frames of the single clip, rounds, [(crowd size, frames per clip)])
SIZES: dict[str, tuple[int, int, list[tuple[int, int]]]] = {
    "ci": (30, 1, [(2, 20)]),
    "small": (60, 3, [(4, 30)]),
    "full": (120, 5, [(10, 60), (50, 60)]),
}
SINGLE: dict[str, Any] = {}
CROWD: list[tuple[int, int, float, float]] = []  # (characters, frames, seconds, height span)


def _size(config: pytest.Config) -> str:
    if os.environ.get("MANIPRET_BENCH") == "full" or config.getoption("benchmark_enable", False):
        return "full"
    return "ci" if config.getoption("benchmark_disable", False) else "small"


@pytest.fixture(scope="module")
def setup(request):
    size = _size(request.config)
    source, target = manipret.bundled_scene("office"), manipret.bundled_scene("drafting")
    clf, gen = manipret.ManipulationClassifier.default(), manipret.ReferencePoseGenerator.default()
    return size, source, target, clf, gen


def _check(res: rt.RetargetResult, motion: manipret.Motion) -> None:
    """The output is valid: same skeleton, bone lengths exact, manipulation contacts kept."""
    assert res.motion.skeleton is motion.skeleton and len(res.motion) == len(motion)
    assert res.report.bone_length_error < 1e-5, res.report.bone_length_error
    kept = [c for c in res.contacts if c.kind == "manipulation" and c.status == "kept"]
    if res.labels.any():
        assert kept, "a manipulating frame kept no manipulation contact"
    assert max((c.error for c in kept), default=0.0) <= 0.005
    assert not (res.report.contact_error_manipulation_max > 0.005)  # NaN: none measured


class _Stages:
    """Wall-clock seconds per stage of one :func:`retarget` call, from wrapped functions."""

    def __init__(self) -> None:
        self.sec = dict.fromkeys(STAGES, 0.0)
        self.marks: dict[str, float] = {}
        self.depth = 0

    def wrap(self, stage: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        """Time the outermost wrapped calls only (no stage is counted twice)."""

        def timed(*args: Any, **kwargs: Any) -> Any:
            if self.depth:
                return fn(*args, **kwargs)
            self.depth += 1
            t = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.sec[stage] += time.perf_counter() - t
                self.depth -= 1

        return timed

    def span(self, start: str, end: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        """Record the first start and the last end of calls to ``fn``."""

        def timed(*args: Any, **kwargs: Any) -> Any:
            self.marks.setdefault(start, time.perf_counter())
            try:
                return fn(*args, **kwargs)
            finally:
                self.marks[end] = time.perf_counter()

        return timed


@contextlib.contextmanager
def _instrumented(clf: Any, gen: Any) -> Iterator[_Stages]:
    st = _Stages()
    feat, corr, gen_s = STAGES[0], STAGES[1], STAGES[2]
    patches: list[tuple[Any, str, Any]] = [
        (rt, "classifier_features", st.wrap(feat, rt.classifier_features)),
        (rt, "smooth_labels", st.wrap(feat, rt.smooth_labels)),
        (clf, "decision_function", st.wrap(feat, clf.decision_function)),
        (rt, "sample_points", st.wrap(corr, rt.sample_points)),
        (rt, "correspond", st.wrap(corr, rt.correspond)),
        (
            RelationshipDescriptors,
            "encode",
            classmethod(st.wrap(corr, RelationshipDescriptors.encode.__func__)),  # type: ignore[attr-defined]
        ),
        (RelationshipDescriptors, "transfer", st.wrap(corr, RelationshipDescriptors.transfer)),
        (gen, "generate", st.wrap(gen_s, gen.generate)),
        (rt, "smooth_quats", st.wrap(gen_s, rt.smooth_quats)),
        (rt, "smooth_rows", st.wrap(gen_s, rt.smooth_rows)),
        (rt, "workplace_of", st.wrap(STAGES[5], rt.workplace_of)),
        # The scene caches its analysis: only the first call of each scene costs time.
        (Scene, "support_regions", st.wrap(STAGES[5], Scene.support_regions)),
        (Scene, "task_plane", st.wrap(STAGES[5], Scene.task_plane)),
        (rt_contacts, "part_map", st.wrap(STAGES[5], rt_contacts.part_map)),
        # Per-frame IK: one batched call per kind of frame (default options), or one per frame.
        (rt_solve, "_solve_frames_batched", st.span("ik0", "ik1", rt_solve._solve_frames_batched)),
        (rt_solve, "_solve_frame", st.span("ik0", "ik1", rt_solve._solve_frame)),
        (rt, "contact_table", st.span("report0", "_", rt.contact_table)),
    ]
    saved = [(obj, name, obj.__dict__.get(name)) for obj, name, _ in patches]
    try:
        for obj, name, new in patches:
            setattr(obj, name, new)
        yield st
    finally:
        for obj, name, old in saved:
            if old is None:
                delattr(obj, name)  # an instance attribute we added
            else:
                setattr(obj, name, old)


def test_single_character(benchmark, setup):
    size, source, target, clf, gen = setup
    frames, rounds, _ = SIZES[size]
    motion, _ = synthesize_clip(KINDS, workplace_of(source), frames=frames, fps=FPS, seed=3)

    def run() -> rt.RetargetResult:
        return rt.retarget(motion, source, target, classifier=clf, generator=gen)

    res = run()
    _check(res, motion)
    assert res.labels.any() and not res.labels.all()  # both branches ran
    totals: list[float] = []
    stages: list[dict[str, float]] = []

    def timed() -> rt.RetargetResult:
        with _instrumented(clf, gen) as st:
            t = time.perf_counter()
            out = run()
            end = time.perf_counter()
        st.sec[STAGES[3]] = st.marks["ik1"] - st.marks["ik0"]
        st.sec[STAGES[4]] = end - st.marks["report0"]
        totals.append(end - t)
        stages.append(st.sec)
        return out

    benchmark.pedantic(timed, rounds=rounds, iterations=1)
    _check(timed(), motion)  # instrumented runs give the same valid output
    med = {s: float(np.median([x[s] for x in stages])) for s in STAGES}
    total = float(np.median(totals))
    SINGLE.update(frames=frames, rounds=len(totals), total=total, stages=med)


@pytest.mark.parametrize("which", [0, 1])
def test_crowd(benchmark, setup, which):
    size, source, target, clf, gen = setup
    crowds = SIZES[size][2]
    if which >= len(crowds):
        pytest.skip(f"one crowd size at {size!r} sizes (MANIPRET_BENCH=full runs two)")
    n, frames = crowds[which]
    people = participants(n, seed=4)
    wp = workplace_of(source)
    clips = [
        synthesize_clip(KINDS, wp, p, frames=frames, fps=FPS, seed=10 + i)[0]
        for i, p in enumerate(people)
    ]
    corr = rt.retarget(clips[0], source, target, classifier=clf, generator=gen).correspondence

    def crowd() -> list[rt.RetargetResult]:
        return [
            rt.retarget(m, source, target, classifier=clf, generator=gen, correspondence=corr)
            for m in clips
        ]

    for res, m in zip(crowd(), clips, strict=True):
        _check(res, m)
    times: list[float] = []

    def timed() -> list[rt.RetargetResult]:
        t = time.perf_counter()
        out = crowd()
        times.append(time.perf_counter() - t)
        return out

    benchmark.pedantic(timed, rounds=1 if size == "full" else 2, iterations=1)
    span = people[-1].height - people[0].height
    CROWD.append((n, n * frames, float(np.median(times)), span))
    assert people[0].height < people[-1].height


def test_print_figures(setup, capsys):
    size = setup[0]
    assert SINGLE and CROWD
    with capsys.disabled():
        s = SINGLE
        print(
            f"\nretarget office → drafting, one character, {s['frames']} frames "
            f"({'+'.join(KINDS)}), sizes {size!r}, median of {s['rounds']}:"
        )
        print(f"  {'stage':<30} {'median s':>9} {'share':>7} {'frames/s':>10}")
        rest = s["total"] - sum(s["stages"].values())
        for name, sec in [*s["stages"].items(), ("other", rest)]:
            rate = s["frames"] / sec if sec > 0 else float("inf")
            print(f"  {name:<30} {sec:>9.3f} {100 * sec / s['total']:>6.1f}% {rate:>10,.0f}")
        print(
            f"  {'total':<30} {s['total']:>9.3f} {100.0:>6.1f}% {s['frames'] / s['total']:>10,.1f}"
        )
        print("crowd (one clip per participant, shared correspondence, synthesis not timed):")
        for n, f, sec, span in CROWD:
            print(
                f"  {n:>3} characters (heights over {span:.2f} m), {f} frames: "
                f"{sec:.2f} s, {f / sec:,.1f} frames/s"
            )
