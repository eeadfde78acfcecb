"""Arm room (retargeting.arms): an arm through a table top swung out about its shoulder–wrist
axis, on a hand-built arm and board, and the eval's case whose forearm went through the
table (synth_looking_away: 32 frames through, 5.7 cm deep on main)."""

import manipret
import numpy as np
import pytest
from manipret.ik.solve import IkOptions, solve_ik
from manipret.report import evaluation as ev
from manipret.report.volume import bone_crossings
from manipret.retargeting import arms
from manipret.scene.scene import Part, Scene
from testkit import box_mesh

ARM_ROLES = ("left_upper_arm", "left_forearm", "left_hand")


@pytest.fixture(scope="module")
def sk():
    return manipret.Skeleton.default(1.75)


def bent_arm(sk):
    """A rest pose whose left elbow hangs below the shoulder and whose forearm rises forward
    to the wrist, and a 3 cm board whose top is 5 cm below the wrist: the forearm crosses it
    (the elbow is below it) and nothing else touches it."""
    rest = (sk.rest_rotations(1), np.array([[0.0, 1.0, 0.0]], np.float32))
    s = sk.forward(*rest)[0, sk.role("left_upper_arm")].astype(np.float64)
    elbow = s + [0.05, -0.32, 0.05]
    wrist = elbow + [0.05, 0.12, 0.22]
    free = {sk.roles[r] for r in ARM_ROLES}
    res = solve_ik(
        sk, {"LeftHand": wrist[None], "LeftForeArm": elbow[None], "Hips": rest[1].astype(float)},
        priorities={"LeftHand": 0, "LeftForeArm": 1, "Hips": 0}, init=rest,
        options=IkOptions(fixed=tuple(n for n in sk.names if n not in free)),
    )  # fmt: skip
    pose = (res.rotations, res.root_positions)
    top = float(sk.forward(*pose)[0, sk.role("left_hand"), 1]) - 0.05
    board = box_mesh([s[0] - 0.3, top - 0.03, s[2] + 0.1], [s[0] + 0.3, top, s[2] + 0.6])
    return pose, Scene([Part("table", "task", board)], floor=0.0)


def test_a_forearm_through_a_board_is_swung_out_with_the_hand_kept(sk):
    pose, scene = bent_arm(sk)
    before = sk.forward(*pose)
    assert bone_crossings(sk, before, scene).per_bone == {"LeftForeArm>LeftHand": 1}
    assert arms.arms_overlap(sk, scene, before) > 0.03
    (rot, root), elbows = arms.arm_room(sk, scene, pose, [{}])
    after = sk.forward(rot, root)
    assert bone_crossings(sk, after, scene).frames == 0
    assert arms.arms_overlap(sk, scene, after) <= arms.ARM_OVERLAP
    # The wrist stays, the hand keeps its world rotation (its end stays), the elbow moved.
    for role in ("left_hand", "left_hand_end", "pelvis", "right_hand"):
        assert np.abs(after[0, sk.role(role)] - before[0, sk.role(role)]).max() < 1e-4
    e = sk.role("left_forearm")
    assert np.linalg.norm(after[0, e] - before[0, e]) > 0.05
    np.testing.assert_allclose(elbows[0]["LeftForeArm"], after[0, e], atol=1e-4)
    np.testing.assert_allclose(sk.bone_lengths(), manipret.Skeleton.default(1.75).bone_lengths())


def test_an_elbow_with_a_target_of_its_own_gets_no_second_one(sk):
    pose, scene = bent_arm(sk)
    given = {"LeftForeArm": np.zeros(3)}
    (rot, _), elbows = arms.arm_room(sk, scene, pose, [given])
    assert elbows == [{}] and not np.array_equal(rot, pose[0])  # swung, not targeted


def test_clear_arms_are_left_alone(sk):
    pose, _ = bent_arm(sk)
    far = Scene([Part("table", "task", box_mesh([3.0, 0.0, 3.0], [4.0, 0.7, 4.0]))], floor=0.0)
    out, elbows = arms.arm_room(sk, far, pose, [{}])
    assert out is pose and elbows == [{}]
    calls = []
    kept = arms.arm_pass(sk, far, pose, [{}], [{}], lambda *a: calls.append(a) or pose)
    assert kept is pose and not calls  # no second solve


def test_the_plan_swings_only_where_the_arm_overlaps_and_never_flips():
    a = len(arms.SWING_ANGLES)
    depth = np.full((20, a), -0.01)
    depth[3:6, 0] = 0.04  # unswung overlaps on frames 3-5; every other angle clears
    depth[3:6, arms.SWING_ANGLES < 0] = 0.04  # ...on one side only
    depth[4, arms.SWING_ANGLES < np.radians(40)] = 0.04  # frame 4 needs 45 degrees
    ang = arms.SWING_ANGLES[arms._plan(depth)]
    assert (ang[3:6] > 0).all() and ang[4] >= np.radians(40) and (ang >= 0).all()
    assert (ang[:3] == 0).all()  # not swung before it is needed
    lag = int(np.ceil(arms.TURN_COST / arms.ANGLE_COST))
    assert (ang[6 + lag :] == 0).all()  # let go after it


def test_a_rejected_second_solve_keeps_the_first(sk):
    pose, scene = bent_arm(sk)

    # A "second solve" that frees the arm (it returns the swung start) but moves the root
    # 10 cm: kept out (the pass frees arms only). The swung start alone is kept.
    def moved(start, *_):
        return start[0], start[1] + np.float32([0.1, 0.0, 0.0])

    assert arms.arm_pass(sk, scene, pose, [{}], [{}], moved) is pose
    freed = arms.arm_pass(sk, scene, pose, [{}], [{}], lambda start, *_: start)
    assert freed is not pose


def test_looking_away_has_no_forearm_through_the_table():
    """On main the right forearm crossed the table on 32 of 60 frames, 5.7 cm deep, while its
    source is 1.0 cm deep and never through."""
    case = next(c for c in ev.default_cases() if c.name == "synth_looking_away")
    r = ev.run_case(case)
    assert not r.error and not r.skipped
    assert r.summary["crossing_frames"] == 0
    assert r.summary["penetration_max_depth"] <= 0.01
    assert r.goals["kept_manipulation_contacts"]["passed"]
