"""The space-time motion solve on hand-built cases whose answer is known, graded by the
metrics' own capsule samples (every 2 cm, not the solver's 4 cm) against the furniture."""

import manipret
import numpy as np
import pytest
import trimesh
from manipret.body.rotations import quat_from_axis_angle, quat_multiply
from manipret.errors import InputError
from manipret.ik.motion import (
    HARD_WEIGHT,
    PRIORITY_WEIGHTS,
    MotionOptions,
    solve_motion,
    target_weights,
)
from manipret.report import volume
from manipret.scene.scene import Part, Scene


@pytest.fixture(scope="module")
def sk():
    return manipret.Skeleton.default(1.75)


def joint_jumps(pos):
    """(F-1,) largest joint displacement between consecutive frames, metres."""
    return np.linalg.norm(np.diff(pos, axis=0), axis=-1).max(axis=1)


def box_scene(lo, hi, floor=None):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    m = trimesh.creation.box(extents=hi - lo)
    m.apply_translation((lo + hi) / 2)
    return Scene([Part("board", "task", m)], floor=floor)


def standing(sk, frames):
    rot = sk.rest_rotations(frames).astype(np.float64)
    root = np.tile([0.0, 1.0, 0.0], (frames, 1))
    return rot, root


def test_a_forearm_3_cm_into_a_box_comes_out_and_the_hand_stays(sk):
    # A box whose side reaches 3 cm into the left forearm's capsule, measured by the metric.
    rot, root = standing(sk, 6)
    pos = sk.forward(rot, root)
    elbow, wrist = pos[0, sk.role("left_forearm")], pos[0, sk.role("left_hand")]
    mid = (elbow + wrist) / 2
    r = 0.035
    lo = mid + np.array([-0.05, -0.05, r - 0.03])
    scene = box_scene(lo, lo + np.array([0.1, 0.1, 0.3]))
    before = volume.capsule_penetration(sk, pos, scene)
    assert before.max_depth == pytest.approx(0.03, abs=2e-3)
    hand = sk.names[sk.role("right_hand")]
    targets = [{hand: pos[f, sk.role("right_hand")]} for f in range(6)]
    out_rot, out_root = solve_motion(
        sk, targets, [{hand: 0}] * 6, (rot, root), (rot, root), scene, 30.0
    )
    after = volume.capsule_penetration(sk, sk.forward(out_rot, out_root), scene)
    assert after.max_depth < 1e-3, after.max_depth
    got = sk.forward(out_rot, out_root)[:, sk.role("right_hand")]
    assert np.abs(got - pos[:, sk.role("right_hand")]).max() < 3e-3


def test_a_pop_in_the_start_motion_is_removed(sk):
    # The per-frame start has a 0.5 m pop of the left hand on frame 15 (its shoulder turned);
    # the reference has none, and nothing holds the arm: the solve follows the reference.
    frames = 30
    rot, root = standing(sk, frames)
    init = rot.copy()
    sh = sk.role("left_upper_arm")
    init[15, sh] = quat_multiply(quat_from_axis_angle([0, 0, 1], 1.2), init[15, sh])
    jumps_in = joint_jumps(sk.forward(init, root))
    assert jumps_in.max() > 0.5
    foot = sk.names[sk.role("left_foot")]
    targets = [{foot: sk.forward(rot, root)[f, sk.role("left_foot")]} for f in range(frames)]
    out_rot, out_root = solve_motion(
        sk, targets, [{foot: 0}] * frames, (rot, root), (init, root), None, 30.0
    )
    jumps = joint_jumps(sk.forward(out_rot, out_root))
    assert jumps.max() < 0.02, jumps.max()


def test_long_motions_run_in_windows_without_seams(sk):
    # A slow reach over 200 frames solved in windows of 24 frames: no frame-to-frame jump larger
    # than the reference's own, and the hand on its moving target.
    frames = 200
    rot, root = standing(sk, frames)
    pos = sk.forward(rot, root)
    hand = sk.names[sk.role("left_hand")]
    t = np.linspace(0, 1, frames)[:, None]
    path = pos[:, sk.role("left_hand")] + t * np.array([0.15, 0.35, 0.2])
    targets = [{hand: path[f]} for f in range(frames)]
    opts = MotionOptions(window=24, overlap=8)
    out_rot, out_root = solve_motion(
        sk, targets, [{hand: 0}] * frames, (rot, root), (rot, root), None, 30.0, options=opts
    )
    out = sk.forward(out_rot, out_root)
    assert np.abs(out[:, sk.role("left_hand")] - path).max() < 5e-3
    steps = np.linalg.norm(np.diff(out, axis=0), axis=-1).max(axis=1)
    assert steps.max() < 0.01, steps.max()


def test_fixed_joints_keep_their_start_rotations(sk):
    rot, root = standing(sk, 4)
    hand = sk.names[sk.role("left_hand")]
    pos = sk.forward(rot, root)
    targets = [{hand: pos[f, sk.role("left_hand")] + [0.1, 0.2, 0.1]} for f in range(4)]
    keep = sk.names[sk.role("left_forearm")]
    out_rot, _ = solve_motion(
        sk, targets, [{hand: 0}] * 4, (rot, root), (rot, root), None, 30.0, fixed=(keep,)
    )
    j = sk.index(keep)
    np.testing.assert_allclose(out_rot[:, j], rot[:, j], atol=1e-6)


def test_bad_input_names_the_field(sk):
    rot, root = standing(sk, 3)
    hand = sk.names[sk.role("left_hand")]
    with pytest.raises(InputError, match="init rotations"):
        solve_motion(sk, [{hand: [0, 1, 0]}] * 3, [{hand: 0}] * 3, (rot, root),
                     (rot[:2], root), None, 30.0)  # fmt: skip
    bad = [{hand: [0, np.nan, 0]}] * 3
    with pytest.raises(InputError, match="finite"):
        solve_motion(sk, bad, [{hand: 0}] * 3, (rot, root), (rot, root), None, 30.0)
    with pytest.raises(InputError, match="window"):
        solve_motion(sk, [{hand: [0, 1, 0]}] * 3, [{hand: 0}] * 3, (rot, root), (rot, root),
                     None, 30.0, options=MotionOptions(window=2))  # fmt: skip


def test_target_weights_follow_priorities_and_hard_targets(sk):
    hand, hips = sk.names[sk.role("left_hand")], sk.names[sk.role("pelvis")]
    targets = [{hand: np.zeros(3), hips: np.zeros(3)}] * 2
    w = target_weights(targets, [{hand: 1, hips: 9}, {hand: 0}], [frozenset(), frozenset({hips})])
    assert w[0] == {hand: PRIORITY_WEIGHTS[1], hips: PRIORITY_WEIGHTS[-1]}
    assert w[1] == {hand: PRIORITY_WEIGHTS[0], hips: HARD_WEIGHT}


def test_explicit_weights_replace_the_priority_weights(sk):
    """A hand target 11 cm out, at weight 0 on every frame, moves nothing; at weight 0.3 the
    posture pull (0.3 per radian) holds the hand short of it; at 1e5 it is met."""
    frames = 6
    rot, root = standing(sk, frames)
    hand = sk.names[sk.role("left_hand")]
    rest = sk.forward(rot, root)[:, sk.role("left_hand")]
    goal = rest + np.array([0.0, 0.1, 0.05])
    tg = [{hand: goal[f]} for f in range(frames)]
    prio = [{hand: 0}] * frames

    def miss(weights):
        out = solve_motion(sk, tg, prio, (rot, root), (rot, root), None, 30.0, weights=weights)
        return np.linalg.norm(sk.forward(*out)[:, sk.role("left_hand")] - goal, axis=1).max()

    assert miss([{hand: 0.0}] * frames) == pytest.approx(
        np.linalg.norm(goal - rest, axis=1).max(), abs=1e-4
    )
    assert miss([{hand: 1e5}] * frames) < 1e-3 < miss([{hand: 0.3}] * frames)
    with pytest.raises(InputError, match="no weight"):
        miss([{}] * frames)
    with pytest.raises(InputError, match="weight maps"):
        miss([{hand: 1.0}])
