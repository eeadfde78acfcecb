"""Hand room (retargeting.hands): a hand bent down through a board lifted about its wrist on
a hand-built pose, the shoulder lift only where the arm is free, and the eval's demo, whose
finger tips crossed the drafting board on 23 of 240 frames on main (wrists 10-14 cm above it,
no hand target there)."""

import manipret
import numpy as np
import pytest
from manipret.body.rotations import quat_conjugate, quat_from_axis_angle, quat_multiply
from manipret.report import evaluation as ev
from manipret.report.kinematics import joint_limit_violations
from manipret.report.volume import bone_crossings
from manipret.retargeting import hands
from manipret.scene.scene import Part, Scene
from testkit import box_mesh

FRAMES = 10


@pytest.fixture(scope="module")
def sk():
    return manipret.Skeleton.default(1.75)


def bent_hand(sk, angle_deg=40.0, role="left_hand"):
    """``FRAMES`` frames of the rest pose (root on a cubic path, so the motion has a jerk)
    with the left hand (or the ``role`` joint above it) turned ``angle_deg`` down about the
    world z axis, and a
    3 cm board 5 cm below the wrist, in front of it: the hand's bone crosses the board, no
    other bone comes near it."""
    rot = np.repeat(sk.rest_rotations(1), FRAMES, axis=0).astype(np.float64)
    f = np.arange(FRAMES, dtype=np.float64)
    root = np.stack([1e-4 * f**3, np.ones(FRAMES), np.zeros(FRAMES)], axis=1)
    h = sk.role(role)
    _, glob = sk.forward(rot.astype(np.float32), root.astype(np.float32), with_globals=True)
    gp = glob[:, sk.parents[h]].astype(np.float64)
    down = quat_from_axis_angle(np.tile([0.0, 0.0, 1.0], (FRAMES, 1)),
                                np.full(FRAMES, -np.radians(angle_deg)))  # fmt: skip
    rot[:, h] = quat_multiply(quat_conjugate(gp), quat_multiply(down, quat_multiply(gp, rot[:, h])))
    pose = (rot.astype(np.float32), root.astype(np.float32))
    pos = sk.forward(*pose)
    w = pos[0, sk.role("left_hand")].astype(np.float64)
    top = w[1] - 0.05
    board = box_mesh([w[0] + 0.03, top - 0.03, w[2] - 0.15], [w[0] + 0.4, top, w[2] + 0.15])
    return pose, Scene([Part("table", "task", board)], floor=0.0)


def test_a_hand_through_a_board_is_lifted_about_its_wrist(sk):
    pose, scene = bent_hand(sk)
    before = sk.forward(*pose)
    end = sk.index("LeftHandEnd")
    assert before[0, end, 1] < before[0, sk.role("left_hand"), 1] - 0.1  # bent down
    assert bone_crossings(sk, before, scene).per_bone == {"LeftHand>LeftHandEnd": FRAMES}
    free = {"left": np.zeros(FRAMES, bool), "right": np.zeros(FRAMES, bool)}
    rot, root = hands.hand_room(sk, scene, pose, free)
    after = sk.forward(rot, root)
    assert bone_crossings(sk, after, scene).frames == 0
    # Only the hand turned: every joint but the hand's end stays where it was.
    moved = np.abs(after - before).max(axis=(0, 2)) > 1e-5
    assert [sk.names[j] for j in np.flatnonzero(moved)] == ["LeftHandEnd"]
    assert joint_limit_violations(sk, rot).count == 0
    np.testing.assert_array_equal(root, pose[1])


def test_a_hand_the_motion_never_rotates_is_left_alone(sk):
    pose, scene = bent_hand(sk, 0.0)  # the rest hand; lower the board into it instead
    w = sk.forward(*pose)[0, sk.role("left_hand")].astype(np.float64)
    board = box_mesh(
        [w[0] + 0.03, w[1] - 0.01, w[2] - 0.15], [w[0] + 0.4, w[1] + 0.02, w[2] + 0.15]
    )
    scene = Scene([Part("table", "task", board)], floor=0.0)
    free = {"left": np.ones(FRAMES, bool), "right": np.ones(FRAMES, bool)}
    out = hands.hand_room(sk, scene, pose, free)
    h = sk.role("left_hand")
    np.testing.assert_array_equal(out[0][:, h], pose[0][:, h])


def test_a_hand_held_still_lifts_the_arm_only_where_the_arm_is_free(sk):
    """The whole arm turned 40° down at the shoulder and the hand never rotated: the hand is
    not turned about its wrist (a rig invariant); with an arm target on every frame it stays
    through the board; with the arm free, the shoulder lifts it out."""
    pose, scene = bent_hand(sk, 40.0, "left_upper_arm")
    h, a = sk.role("left_hand"), sk.role("left_upper_arm")
    assert bone_crossings(sk, sk.forward(*pose), scene).per_bone == {"LeftHand>LeftHandEnd": FRAMES}
    held = {"left": np.zeros(FRAMES, bool), "right": np.zeros(FRAMES, bool)}
    assert hands.hand_room(sk, scene, pose, held) is pose
    free = {"left": np.ones(FRAMES, bool), "right": np.zeros(FRAMES, bool)}
    rot, root = hands.hand_room(sk, scene, pose, free)
    assert bone_crossings(sk, sk.forward(rot, root), scene).frames == 0
    assert not np.array_equal(rot[:, a], pose[0][:, a])
    np.testing.assert_array_equal(rot[:, h], pose[0][:, h])
    assert joint_limit_violations(sk, rot).count == 0


def test_free_arms_are_the_frames_without_a_hand_or_forearm_target(sk):
    targets = [{}, {"LeftHand": np.zeros(3)}, {"RightForeArm": np.zeros(3)}, {"Hips": np.zeros(3)}]
    free = hands.free_arms(sk, targets)
    assert free["left"].tolist() == [True, False, True, True]
    assert free["right"].tolist() == [True, True, False, True]


def test_the_demo_has_no_finger_tip_through_the_board():
    """On main 23 of 240 frames had LeftHand>LeftHandEnd or RightHand>RightHandEnd through
    the drafting board (4.2 cm of capsule overlap), none of them with a hand target."""
    case = next(c for c in ev.default_cases() if c.name == "demo")
    r = ev.run_case(case)
    assert not r.error and not r.skipped
    assert r.summary["crossing_frames"] == 0
    assert r.goals["kept_manipulation_contacts"]["passed"]
    assert r.goals["joint_limits"]["passed"]


def test_the_lift_depths_are_found_only_where_the_plan_may_go(sk):
    """The depths of the turned samples on the frames and angles the plan may take equal
    those of the full grid (every angle of every frame), bit for bit; elsewhere 1.0."""
    pose, scene = bent_hand(sk)
    pos = sk.forward(*pose).astype(np.float64)
    h = sk.role("left_hand")
    pts = pos[:, [h, sk.index("LeftHandEnd")]] + np.array([0.0, -0.01, 0.0])
    radius = np.array([0.03, 0.03])
    axes = np.tile([0.0, 0.0, 1.0], (FRAMES, 1))
    a = len(hands.LIFT_ANGLES)
    q = quat_from_axis_angle(np.broadcast_to(axes[:, None], (FRAMES, a, 3)),
                             np.broadcast_to(hands.LIFT_ANGLES, (FRAMES, a)))  # fmt: skip
    rel = (pts - pos[:, h][:, None])[:, None]
    moved = pos[:, h][:, None, None] + hands.quat_rotate(q[:, :, None], rel)
    sd, _ = hands.trusted_signed_distance(scene, moved.reshape(-1, 3).astype(np.float32))
    full = (radius - sd.reshape(FRAMES, a, -1)).max(axis=-1)
    rng = np.random.default_rng(0)
    inside = rng.random((FRAMES, a)) < 0.4
    got = hands._depths(scene, pos[:, h], pts, radius, axes, inside)
    assert np.array_equal(got[inside], full[inside]) and (got[~inside] == 1.0).all()
