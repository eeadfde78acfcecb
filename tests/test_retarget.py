"""The retargeting pipeline: both branches of DESIGN.md §1, label smoothing, transitions."""

import manipret
import numpy as np
import pytest
from manipret.retarget import RetargetOptions, retarget, smooth_labels
from manipret.scene import bundled_scene
from manipret.synth import synthesize_clip, workplace_of


@pytest.fixture(scope="module")
def scenes():
    return bundled_scene("office"), bundled_scene("drafting")


@pytest.fixture(scope="module")
def models():
    return manipret.ManipulationClassifier.default(), manipret.ReferencePoseGenerator.default()


def clip(scenes, kinds, frames=40, seed=0):
    source, _ = scenes
    return synthesize_clip(kinds, workplace_of(source), frames=frames, fps=30.0, seed=seed)


def run(scenes, models, motion, **kw):
    source, target = scenes
    clf, gen = models
    return retarget(motion, source, target, classifier=clf, generator=gen, **kw)


def test_manipulating_keeps_hands_on_the_task_plane_and_sacrifices_the_backrest(scenes, models):
    motion, _ = clip(scenes, ["typing"])
    res = run(scenes, models, motion)
    assert res.labels.all()
    kept = [c for c in res.contacts if c.kind == "manipulation"]
    assert kept and all(c.status == "kept" for c in kept)
    assert max(c.error for c in kept) <= 0.005
    assert res.report.contact_error_manipulation_max <= 0.005
    # The stool has no backrest: back contacts cannot be kept.
    back = [c for c in res.contacts if c.joint in ("chest", "spine") and c.kind == "support"]
    assert back and all(c.status == "sacrificed" for c in back)
    # The output keeps the input skeleton.
    assert res.motion.skeleton is motion.skeleton and len(res.motion) == len(motion)
    assert res.report.bone_length_error < 1e-5 and res.report.limit_violations == 0


def test_not_manipulating_keeps_support_and_ignores_auxiliary(scenes, models):
    motion, _ = clip(scenes, ["elbow_rest"], seed=2)
    res = run(scenes, models, motion)
    assert not res.labels.any()
    sup = [
        c
        for c in res.contacts
        if c.kind == "support" and c.joint in ("pelvis", "left_foot", "right_foot")
    ]
    assert sup and all(c.status == "kept" for c in sup)
    aux = [c for c in res.contacts if c.kind == "auxiliary"]
    assert aux and all(c.status == "ignored" for c in aux)
    feet = [c.error for c in sup if c.joint.endswith("foot")]
    assert max(feet) <= 0.01


def test_transition_blends_and_feet_do_not_slide(scenes, models):
    motion, kinds = clip(scenes, ["leaning_back", "typing"], frames=60, seed=3)
    res = run(scenes, models, motion)
    truth = np.array([k == "typing" for k in kinds])
    assert np.mean(res.labels == truth) > 0.9
    assert np.count_nonzero(np.diff(res.labels.astype(int))) == 1  # one change, no flicker
    assert res.report.foot_sliding_ratio <= 0.05
    # Planted feet stay pinned through the change of branch.
    assert res.report.stance_frames > 0 and res.report.foot_slide_mean < 1e-3


def test_smooth_labels_removes_short_segments():
    raw = np.array([0, 0, 0, 1, 0, 0, 1, 1, 1, 1, 0, 1, 1, 1], dtype=bool)
    out = smooth_labels(raw, 3)
    assert out.tolist() == [0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 1, 1]
    assert smooth_labels(raw, 1).tolist() == raw.tolist()


def test_same_input_same_output(scenes, models):
    motion, _ = clip(scenes, ["writing"], frames=12, seed=4)
    a = run(scenes, models, motion, options=RetargetOptions(seed=1))
    b = run(scenes, models, motion, options=RetargetOptions(seed=1))
    np.testing.assert_array_equal(a.motion.rotations, b.motion.rotations)
