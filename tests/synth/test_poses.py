"""Synthetic interaction data: the 12 types, seeded, solved by the IK core."""

import manipret
import numpy as np
import pytest
from manipret.scene.workplace import workplace_of
from manipret.synth.poses import (
    INTERACTION_TYPES,
    participants,
    synthesize_clip,
    synthesize_poses,
    synthetic_workplace,
)

WPS = [synthetic_workplace(0.72, 0.0, "chair"), synthetic_workplace(1.05, 20.0, "none")]


@pytest.fixture(scope="module")
def raw():
    people = participants(10, seed=0)[::4]
    return synthesize_poses(list(INTERACTION_TYPES), WPS, people, 3, seed=5, check=False)


@pytest.fixture(scope="module")
def data():
    people = participants(10, seed=0)[::4]
    return synthesize_poses(list(INTERACTION_TYPES), WPS, people, 3, seed=5)


def test_every_type_labelled_and_solved(raw, data):
    assert set(raw.kind) == set(INTERACTION_TYPES)
    assert (data.label == np.array([INTERACTION_TYPES[k] for k in data.kind])).all()
    # Hard targets (pelvis, feet, hands, elbows) are met: synthetic but physically consistent.
    assert data.residual.max() <= 0.01
    assert np.median(raw.residual) < 1e-3
    made = 12 * 2 * 3 * 3
    assert len(raw) == made and len(data) + data.n_dropped == made
    assert set(data.dropped) == set(INTERACTION_TYPES)
    assert len(data) > made // 4


def test_kept_poses_stay_out_of_the_furniture(data):
    """Measured again with a finer sampling (1 cm along each bone) than the check's 2 cm."""
    from manipret.report.volume import bone_crossings, capsule_penetration

    for wi, wp in enumerate(data.workplaces):
        for pi, sk in enumerate(data.skeletons):
            m = (data.workplace == wi) & (data.participant == pi)
            if not m.any():
                continue
            pen = capsule_penetration(sk, data.positions[m], wp.scene, spacing=0.01)
            assert pen.max_depth <= 0.0115, (wp.scene.name, pen.worst_bone, pen.worst_part)
            assert bone_crossings(sk, data.positions[m], wp.scene).frames == 0


def test_unchecked_poses_are_all_kept_and_some_fail():
    """Without the checks nothing is dropped, and the raw rules do make bad poses: the
    checks are what keeps them out (elbow_rest misses its targets on low desks)."""
    wp = synthetic_workplace(0.62, 0.0, "chair")
    people = participants(10, seed=0)[8:]
    raw = synthesize_poses(["elbow_rest", "typing"], [wp], people, 4, seed=1, check=False)
    assert len(raw) == 2 * 2 * 4 and raw.n_dropped == 0
    checked = synthesize_poses(["elbow_rest", "typing"], [wp], people, 4, seed=1)
    bad = (raw.residual > 0.01) | (raw.penetration > 0.01)
    assert bad.any()
    assert len(checked) <= len(raw) - int((raw.residual > 0.01).sum())


def test_capture_noise_changes_the_pose_not_the_contacts():
    wp = synthetic_workplace(0.72, 0.0, "chair")
    people = participants(2, seed=3)
    a = synthesize_poses(["typing"], [wp], people, 4, seed=2, check=False)
    b = synthesize_poses(["typing"], [wp], people, 4, seed=2, noise_deg=1.0, check=False)
    sk = people[0].skeleton
    head = sk.index("Head")
    m = a.participant == 0
    turned = np.abs(a.rotations[m][:, head] - b.rotations[m][:, head]).max()
    assert turned > 1e-3  # the head turned by the noise
    hand = sk.index("LeftHand")
    d = np.linalg.norm(a.positions[m][:, hand] - b.positions[m][:, hand], axis=1)
    assert np.median(d) < 0.01  # the contact re-met by the clean-up IK


def test_rules_are_a_table_of_the_twelve_types():
    from manipret.synth.rules import RULES, Bend

    assert list(RULES) == list(INTERACTION_TYPES)
    assert sum(r.manipulating for r in RULES.values()) == 6
    assert all(any(isinstance(s, Bend) for s in r.steps) for r in RULES.values())


def test_glances_stay_near_the_work_and_steady_postures_have_none():
    """A typist's glance stays within 0.5 rad of the work (a screen beside the desk), short of
    looking_away's 0.7 rad; without transients no gaze leaves the desk."""
    from manipret.synth.rules import rules

    wp, sk = WPS[0], participants(1)[0].skeleton

    def yaw_off(b):
        d = b.gaze - b.pelvis
        d[:, 1] = 0.0
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        return np.arccos(np.clip(d @ wp.forward, -1.0, 1.0))

    moving = yaw_off(rules("typing", wp, sk, 400, np.random.default_rng(1)))
    steady = yaw_off(rules("typing", wp, sk, 400, np.random.default_rng(1), transients=False))
    away = yaw_off(rules("looking_away", wp, sk, 400, np.random.default_rng(1)))
    assert np.mean(moving > steady.max() + 0.05) > 0.05  # some glance
    assert moving.max() < away.min()
    assert steady.max() < 0.35


def test_hands_rest_on_the_desk_when_working(raw):
    sk = raw.skeletons[0]
    for wi, wp in enumerate(raw.workplaces):
        m = (raw.workplace == wi) & (raw.participant == 0)
        hands = raw.positions[m][:, [sk.role("left_hand"), sk.role("right_hand")]]
        d = wp.scene.closest_points(hands.reshape(-1, 3)).distance.reshape(-1, 2)
        typing = raw.kind[m] == "typing"
        stretching = raw.kind[m] == "stretching"
        # A typing hand may be on its way to the keyboard (the rules' Reach step).
        assert np.median(d[typing]) < 0.09
        assert d[stretching].min() > 0.2


def test_same_seed_same_data():
    wp = synthetic_workplace(0.7)
    people = participants(2, seed=3)
    a = synthesize_poses(["writing", "phone_call"], [wp], people, 2, seed=11, check=False)
    b = synthesize_poses(["writing", "phone_call"], [wp], people, 2, seed=11, check=False)
    c = synthesize_poses(["writing", "phone_call"], [wp], people, 2, seed=12, check=False)
    np.testing.assert_array_equal(a.rotations, b.rotations)
    assert not np.allclose(a.rotations, c.rotations)


def test_participants_differ():
    people = participants(10, seed=0)
    heights = [p.height for p in people]
    assert heights[0] == pytest.approx(1.52) and heights[-1] == pytest.approx(1.92)
    thighs = {
        round(float(np.linalg.norm(p.skeleton.offsets[p.skeleton.role("left_shin")])), 4)
        for p in people
    }
    assert len(thighs) == 10


def test_clip_is_smooth_and_labelled():
    wp = synthetic_workplace(0.72)
    m, kinds = synthesize_clip(["leaning_back", "typing"], wp, frames=60, fps=30.0, seed=1)
    assert (
        len(m) == 60
        and list(kinds[:30]) == ["leaning_back"] * 30
        and list(kinds[30:]) == ["typing"] * 30
    )
    pos = m.positions()
    speed = np.linalg.norm(np.diff(pos, axis=0), axis=-1).max() * m.fps
    assert speed < 3.0  # m/s: no joint jumps between frames
    # The pelvis stays put on the seat within each segment (leaning back slides it forward:
    # it moves between the segments' keyframes, not within them).
    for part in (m.root_positions[:20], m.root_positions[40:]):
        assert np.ptp(part, axis=0).max() < 1e-3


def test_a_clip_is_settled_out_of_its_own_furniture():
    """With furniture, the clip's frames are solved as one motion out of it: shallower and
    fewer overlaps of the body's capsules (the metric's own samples) than the per-frame IK
    alone, with the rules' hard targets (pelvis, feet) still met and no new jumps. The demo's
    clip (measured: frames over 1 cm 40 % → 0 %, deepest 6.7 → 0.9 cm); the same kinds in 120
    frames still keep a neck against the backrest top (55 % of frames, 7 cm: issue 10)."""
    from manipret.report.volume import capsule_penetration

    wp = workplace_of(manipret.bundled_scene("office"))
    kinds = ["leaning_back", "typing", "writing", "phone_call"]
    out = {}
    for settle in (False, True):
        m, _ = synthesize_clip(kinds, wp, frames=240, fps=30.0, seed=0, settle=settle)
        pos = m.positions()
        pen = capsule_penetration(m.skeleton, pos, wp.scene)
        step = np.linalg.norm(np.diff(pos, axis=0), axis=-1).max()
        out[settle] = (pen.depth, step, m)
    (d0, s0, _), (d1, s1, m1) = out[False], out[True]
    assert (d1 > 0.01).mean() < 0.5 * (d0 > 0.01).mean()
    assert np.median(d1) < 0.5 * np.median(d0)
    assert s1 <= s0 + 0.01
    sk = m1.skeleton
    feet = m1.positions()[:, [sk.index("LeftFoot"), sk.index("RightFoot")]]
    assert np.ptp(feet, axis=0).max() < 0.005  # planted for the whole clip


def test_unknown_type_is_an_error():
    with pytest.raises(manipret.InputError, match="unknown interaction type"):
        synthesize_poses(["juggling"], [synthetic_workplace()], participants(1), 1)


def test_classifier_rules_keep_the_elbow_rest_and_the_clip_rules_stay():
    """The classifier's rule table spreads some types wider and makes elbow rests that pass
    the checks (the clip rules' elbow rest misses its targets or enters the desk on almost
    every pose); every other type, and every rule the clips use, is the clip table's."""
    from manipret.synth.rules import CLASSIFIER_RULES, RULES

    assert list(CLASSIFIER_RULES) == list(RULES)
    assert all(CLASSIFIER_RULES[k].manipulating == r.manipulating for k, r in RULES.items())
    wide = {k for k in RULES if CLASSIFIER_RULES[k] is not RULES[k]}
    assert wide == {"elbow_rest", "looking_away", "head_rest", "leaning_back"}
    people = participants(10, seed=0)[::4]
    wps = [synthetic_workplace(0.72, 0.0, "chair"), synthetic_workplace(0.86, 20.0, "stool")]
    clip_rules = synthesize_poses(["elbow_rest"], wps, people, 6, seed=2)
    ours = synthesize_poses(["elbow_rest"], wps, people, 6, seed=2, table=CLASSIFIER_RULES)
    made = 2 * len(people) * 6
    assert len(clip_rules) <= 0.1 * made
    assert len(ours) >= 0.3 * made

    # One elbow on the desk top (in front of its edge), its hand raised above it; the other
    # elbow behind the edge.
    for i in range(len(ours)):
        wp, sk = wps[ours.workplace[i]], ours.skeletons[ours.participant[i]]
        rel = {j: ours.positions[i, sk.index(j)] - wp.edge
               for j in ("LeftForeArm", "RightForeArm", "LeftHand", "RightHand")}  # fmt: skip
        depth = {j: float(v @ wp.depth_axis) for j, v in rel.items()}
        up = {j: float(v @ wp.normal) for j, v in rel.items()}
        side, other = (
            ("Left", "Right") if depth["LeftForeArm"] > depth["RightForeArm"] else ("Right", "Left")
        )
        assert depth[f"{side}ForeArm"] > 0.0 > depth[f"{other}ForeArm"]
        assert 0.0 < up[f"{side}ForeArm"] < 0.09 < up[f"{side}Hand"]


def test_poses_are_the_same_in_two_processes():
    """``jobs`` only spreads the solving: the draws come first, in order."""
    from manipret.synth.rules import CLASSIFIER_RULES

    wps, people = [synthetic_workplace(0.74, 0.0, "chair")], participants(2, seed=1)
    kw = dict(seed=4, noise_deg=0.5, table=CLASSIFIER_RULES, check=False)
    one = synthesize_poses(["typing", "head_rest"], wps, people, 2, jobs=1, **kw)
    two = synthesize_poses(["typing", "head_rest"], wps, people, 2, jobs=2, **kw)
    assert len(one) == len(two) == 8
    for a, b in ((one.rotations, two.rotations), (one.root_positions, two.root_positions),
                 (one.penetration, two.penetration), (one.residual, two.residual)):  # fmt: skip
        np.testing.assert_array_equal(a, b)
