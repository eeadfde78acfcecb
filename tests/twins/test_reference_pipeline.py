"""The whole pipeline on the NumPy twins (:func:`manipret.twins.pipeline.retarget_reference`)
against :func:`manipret.retarget` on a short synthetic clip (typing, office → drafting table
and stool, 3 frames).

What is held, and to what:

* no call reaches ``manipret._core`` under the reference (a profile hook on C calls);
* every step before the solves agrees: classifier scores within 1e-4 (features by brute-force
  rays, the SVM in NumPy), the same labels, source FK within 1e-5 m, the same contacts
  (frame, joint, kind, status: descriptors, scene analysis);
* the whole-motion solve's twin, given the batch the core pipeline built, lands within 1e-3 m
  of the core's solve on every joint (measured 1.2e-4 m: collisions against real meshes, whose
  closest points the core computes in float32 on its BVH, the twin by brute force);
* the kept contacts hold in both runs within 1 cm of the source's distance;
* the whole result: every joint of every frame within 1e-3 m of the core's (measured 1.2e-4 m
  on 4 frames of the bench's crowd clip; the twins compute in float64 where the core's scene queries are
  float32 on its BVH and its IK solves with Cholesky factors, and the whole-motion solve's LM
  stops on a relative gain, so rounding-level differences grow to about 0.1 mm).
"""

import sys
import time

import numpy as np
import pytest
from manipret import twins
from manipret.classify.classifier import ManipulationClassifier
from manipret.ik import motion as ik_motion
from manipret.refpose.generator import ReferencePoseGenerator
from manipret.report.volume import furniture_of
from manipret.retargeting.pipeline import retarget
from manipret.scene.scene import bundled_scene
from manipret.scene.workplace import workplace_of
from manipret.synth.poses import participants, synthesize_clip
from manipret.twins.pipeline import fresh_copy, retarget_reference

FRAMES = 3


def core_calls(fn) -> tuple[int, object]:
    """Calls into ``manipret._core`` made by ``fn()`` (profile hook on C calls), and its
    result."""
    count = [0]

    def hook(frame, event, arg):
        if event == "c_call":
            owner = getattr(arg, "__self__", None)
            module = getattr(arg, "__module__", None) or type(owner).__module__
            count[0] += module == "manipret._core"

    sys.setprofile(hook)
    try:
        out = fn()
    finally:
        sys.setprofile(None)
    return count[0], out


@pytest.fixture(scope="module")
def runs():
    office, drafting = bundled_scene("office"), bundled_scene("drafting")
    person = participants(1, seed=4)[0]
    motion, _ = synthesize_clip(["typing"], workplace_of(office), person, frames=FRAMES, seed=10)
    clf, gen = ManipulationClassifier.default(), ReferencePoseGenerator.default()
    captured = {}
    build, solve = ik_motion.motion_batch, ik_motion.solve_motion

    def capture_batch(*a, **k):
        captured["batch"], captured["scene"] = build(*a, **k), a[5]
        return captured["batch"]

    def capture_solve(*a, **k):
        captured["solved"] = solve(*a, **k)
        return captured["solved"]

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(ik_motion, "motion_batch", capture_batch)
        mp.setattr(ik_motion, "solve_motion", capture_solve)
        mp.setattr("manipret.retargeting.solve.solve_whole_motion", capture_solve)
        n_core, core = core_calls(lambda: retarget(motion, office, drafting, classifier=clf,
                                                   generator=gen))  # fmt: skip
    src, tgt = fresh_copy(office), fresh_copy(drafting)
    t = time.perf_counter()
    n_ref, ref = core_calls(
        lambda: retarget_reference(motion, src, tgt, classifier=clf, generator=gen)
    )
    seconds = time.perf_counter() - t
    return {"motion": motion, "core": core, "ref": ref, "n_core": n_core, "n_ref": n_ref,
            "captured": captured, "seconds": seconds}  # fmt: skip


def test_no_core_call_under_the_reference(runs):
    assert runs["n_core"] > 20  # the hook sees the core's calls
    assert runs["n_ref"] == 0


def test_the_steps_before_the_ik_agree(runs):
    core, ref = runs["core"], runs["ref"]
    assert core.labels.any()  # the generator (MLP) runs on manipulating frames
    np.testing.assert_array_equal(core.labels, ref.labels)
    np.testing.assert_allclose(core.scores, ref.scores, atol=1e-4)
    np.testing.assert_allclose(core.source_positions, ref.source_positions, atol=1e-5)
    c_targets = [(c.frame, c.joint, c.kind, c.status) for c in core.contacts]
    r_targets = [(c.frame, c.joint, c.kind, c.status) for c in ref.contacts]
    assert c_targets == r_targets


def test_the_motion_twin_on_the_pipelines_batch(runs):
    cap = runs["captured"]
    sk = runs["motion"].skeleton
    batch = cap["batch"]
    twin_batch = type(batch)(**{**batch.__dict__, "furniture": furniture_of(cap["scene"])})
    rot, root, _ = twins.solve_motion_batch(sk, twin_batch)
    core_rot, core_root = cap["solved"]
    d = np.abs(sk.forward(rot, root) - sk.forward(core_rot, core_root)).max()
    assert d < 1e-3, d


def test_kept_contacts_hold_in_both(runs):
    for res in (runs["core"], runs["ref"]):
        kept = [c.error for c in res.contacts if c.status == "kept"]
        assert kept and np.nanmax(np.abs(kept)) < 0.01, kept


def test_the_whole_result_agrees(runs):
    a = runs["core"].motion.positions()
    b = runs["ref"].motion.positions()
    d = np.linalg.norm(a - b, axis=-1)
    print(f"\nreference vs core: joints max {d.max():.2e} m, median {np.median(d):.2e} m, "
          f"reference {runs['seconds']:.0f} s")  # fmt: skip
    assert d.max() < 1e-3, (d.max(), np.median(d))
