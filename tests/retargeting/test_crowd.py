"""retarget_many: a crowd in one call equals the single calls, at any thread count; the
scenes' derived data is built once per scene and per pair."""

import importlib
import threading

import manipret
import numpy as np
import pytest
from manipret import _core
from manipret.errors import InputError
from manipret.kernels import core_threads
from manipret.retargeting.crowd import pair_correspondence, retarget_many
from manipret.retargeting.options import RetargetOptions
from manipret.scene.scene import bundled_scene
from manipret.scene.workplace import workplace_of
from manipret.synth.poses import participants, synthesize_clip

crowd_mod = importlib.import_module("manipret.retargeting.crowd")
pipeline_mod = importlib.import_module("manipret.retargeting.pipeline")


@pytest.fixture(scope="module")
def models():
    return manipret.ManipulationClassifier.default(), manipret.ReferencePoseGenerator.default()


@pytest.fixture(scope="module")
def crowd():
    """Three people of different heights and a second target scene object: four jobs."""
    office, drafting = bundled_scene("office"), bundled_scene("drafting")
    wp = workplace_of(office)
    people = participants(3, seed=4)
    clips = [
        synthesize_clip(["typing", "leaning_back"], wp, p, frames=12, fps=30.0, seed=20 + i)[0]
        for i, p in enumerate(people)
    ]
    jobs = [(m, office, drafting) for m in clips] + [(clips[0], office, office)]
    return jobs


@pytest.fixture(scope="module")
def singles(crowd, models):
    """Each job through retarget() on fresh copies of its scenes (nothing cached)."""
    clf, gen = models
    fresh = {"office": bundled_scene, "drafting": bundled_scene}
    return [
        manipret.retarget(m, fresh[s.name](s.name), fresh[t.name](t.name), classifier=clf,
                          generator=gen)
        for m, s, t in crowd
    ]  # fmt: skip


@pytest.mark.parametrize("threads", [1, 2])
def test_crowd_equals_single_calls(crowd, models, singles, threads):
    clf, gen = models
    out = retarget_many(crowd, threads=threads, classifier=clf, generator=gen)
    assert len(out) == len(crowd)
    for res, ref, (m, _, _) in zip(out, singles, crowd, strict=True):
        assert res.motion.skeleton is m.skeleton and len(res.motion) == len(m)
        err = np.abs(res.motion.positions() - ref.motion.positions()).max()
        assert err <= 1e-4, err
        np.testing.assert_array_equal(res.labels, ref.labels)
        assert len(res.contacts) == len(ref.contacts)


def test_deterministic_at_any_thread_count(crowd, models):
    clf, gen = models
    a = retarget_many(crowd, threads=1, classifier=clf, generator=gen)
    b = retarget_many(crowd, threads=2, classifier=clf, generator=gen)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.motion.rotations, y.motion.rotations)
        np.testing.assert_array_equal(x.motion.root_positions, y.motion.root_positions)
        np.testing.assert_array_equal(x.scores, y.scores)


def test_core_threads_slot_sets_and_restores():
    """``core_threads(n, slot)`` puts the calling thread's core calls on the pool of
    ``(n, slot)`` and restores both on exit; a bad slot is refused."""
    assert (_core.get_threads(), _core.get_slot()) == (None, 0)
    with core_threads(1, slot=3):
        assert (_core.get_threads(), _core.get_slot()) == (1, 3)
        with core_threads(2):
            assert (_core.get_threads(), _core.get_slot()) == (2, 0)
        assert (_core.get_threads(), _core.get_slot()) == (1, 3)
    assert (_core.get_threads(), _core.get_slot()) == (None, 0)
    for bad in (-1, True, 1.5, "2"):
        with pytest.raises(InputError, match="slot"), core_threads(1, slot=bad):  # type: ignore[arg-type]
            pass
    assert (_core.get_threads(), _core.get_slot()) == (None, 0)


def test_core_threads_sets_and_restores():
    assert _core.get_threads() is None
    with core_threads(1):
        assert _core.get_threads() == 1
        with core_threads(2):
            assert _core.get_threads() == 2
        assert _core.get_threads() == 1
        with pytest.raises(RuntimeError), core_threads(None):
            assert _core.get_threads() is None
            raise RuntimeError("restored on the way out")
        assert _core.get_threads() == 1
    assert _core.get_threads() is None
    for bad in (0, -1, True, 1.5, "2"):
        with pytest.raises(InputError, match="threads"), core_threads(bad):  # type: ignore[arg-type]
            pass
    assert _core.get_threads() is None


def test_crowd_core_calls_run_on_its_thread_count(crowd, models, monkeypatch):
    """Every job's core calls see the crowd's thread count: at 1 thread the 1-thread pool of
    slot 0; with several workers each worker's own 1-thread pool (a slot per worker, so one
    worker's calls never queue behind another's), restored afterwards; the results are
    bit-identical to those on the global pool."""
    clf, gen = models
    seen: list[tuple[int | None, int, str]] = []
    real = crowd_mod.retarget

    def recording(*a, **k):
        seen.append((_core.get_threads(), _core.get_slot(), threading.current_thread().name))
        return real(*a, **k)

    monkeypatch.setattr(crowd_mod, "retarget", recording)
    jobs = crowd[:2]
    out = {}
    for threads in (1, 2, None):
        seen.clear()
        out[threads] = retarget_many(jobs, threads=threads, classifier=clf, generator=gen)
        assert len(seen) == len(jobs)
        if threads == 1:
            assert [(t, s) for t, s, _ in seen] == [(1, 0)] * len(jobs)
        else:  # two workers (two jobs, 2 or os.cpu_count() threads), each its own slot
            assert all(t == 1 and s >= 1 for t, s, _ in seen)
            by_worker = {name: s for _, s, name in seen}
            assert len(set(by_worker.values())) == len(by_worker)
        assert _core.get_threads() is None
        assert _core.get_slot() == 0
    for t in (2, None):
        for x, y in zip(out[1], out[t], strict=True):
            np.testing.assert_array_equal(x.motion.rotations, y.motion.rotations)
            np.testing.assert_array_equal(x.motion.root_positions, y.motion.root_positions)


def test_scene_data_built_once_per_scene_and_pair(crowd, models, monkeypatch):
    clf, gen = models
    office, drafting = bundled_scene("office"), bundled_scene("drafting")
    jobs = [(m, office, drafting) for m, _, _ in crowd] + [(crowd[0][0], office, office)]
    calls = {"correspond": 0, "sample_points": 0}

    def counting(name, fn):
        def wrapped(*a, **k):
            calls[name] += 1
            return fn(*a, **k)

        return wrapped

    monkeypatch.setattr(crowd_mod, "correspond", counting("correspond", crowd_mod.correspond))
    monkeypatch.setattr(
        pipeline_mod, "sample_points", counting("sample_points", pipeline_mod.sample_points)
    )
    out = retarget_many(jobs, threads=2, classifier=clf, generator=gen)
    # Two pairs (office → drafting, office → office), one source scene.
    assert calls == {"correspond": 2, "sample_points": 1}
    assert out[0].correspondence is out[1].correspondence
    assert out[0].correspondence is not out[-1].correspondence
    # A second crowd of the same scenes reuses everything.
    retarget_many(jobs[:2], threads=1, classifier=clf, generator=gen)
    assert calls == {"correspond": 2, "sample_points": 1}


def test_pair_correspondence_follows_the_target():
    office, drafting = bundled_scene("office"), bundled_scene("drafting")
    opt = RetargetOptions()
    a = pair_correspondence(office, drafting, opt)
    assert pair_correspondence(office, drafting, opt) is a
    other = bundled_scene("drafting")  # equal furniture, another object: its own entry
    b = pair_correspondence(office, other, opt)
    assert b is not a
    np.testing.assert_array_equal(a.positions, b.positions)
    other.parts = list(other.parts)[::-1]  # parts replaced: recomputed, and differs
    c = pair_correspondence(office, other, opt)
    assert c is not b


def test_cached_samples_are_read_only(crowd):
    _, office, _ = crowd[0]
    s = pipeline_mod.scene_samples(office, RetargetOptions())
    assert s is pipeline_mod.scene_samples(office, RetargetOptions())
    with pytest.raises(ValueError):
        s.positions[0, 0] = 1.0


def test_bad_jobs_name_the_job(crowd):
    m, s, t = crowd[0]
    assert retarget_many([]) == []
    with pytest.raises(InputError, match=r"jobs\[1\].*length 2"):
        retarget_many([(m, s, t), (m, s)])
    with pytest.raises(InputError, match=r"jobs\[0\].*target: expected a Scene"):
        retarget_many([(m, s, "desk")])
    with pytest.raises(InputError, match=r"jobs\[0\].*motion"):
        retarget_many([(None, s, t)])
    with pytest.raises(InputError, match="threads"):
        retarget_many([(m, s, t)], threads=0)
    with pytest.raises(InputError, match="options"):
        retarget_many([(m, s, t)], options={"samples": 10})  # type: ignore[arg-type]
