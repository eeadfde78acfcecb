"""Prioritised IK: accuracy on reachable targets, priorities, limits, API and parity with NumPy."""

import os
import subprocess
import sys

import manipret
import numpy as np
import pytest
from manipret import twins
from manipret.body.rotations import limits_euler, quat_from_euler

ROLES = ("left_hand", "right_hand", "left_foot", "right_foot", "pelvis")


def random_poses(sk: manipret.Skeleton, n: int, seed: int, spread: float = 1.0):
    """Random poses within the joint limits and their world positions.

    Every limited joint's Euler angles are uniform in the central ``spread`` fraction of its box,
    with ``|y| <= π/2 − 0.05`` (the box is checked on that canonical decomposition); the pelvis
    has any yaw and ±0.3 rad pitch and roll (times ``spread``); the root is moved by ±1 m
    horizontally and −0.3…+0.1 m vertically from the rest height.
    """
    rng = np.random.default_rng(seed)
    mid, half = (sk.lower + sk.upper) / 2.0, (sk.upper - sk.lower) / 2.0 * spread
    lo, hi = (mid - half).astype(float), (mid + half).astype(float)
    cap = np.pi / 2 - 0.05
    lo[:, 1], hi[:, 1] = np.clip(lo[:, 1], -cap, cap), np.clip(hi[:, 1], -cap, cap)
    eul = rng.uniform(lo, hi, size=(n, len(sk), 3))
    tilt = 0.3 * spread
    eul[:, 0] = np.stack(
        [
            rng.uniform(-tilt, tilt, n),
            rng.uniform(-np.pi, np.pi, n) * spread,
            rng.uniform(-tilt, tilt, n),
        ],
        axis=-1,
    )
    rot = quat_from_euler(eul[..., ::-1], "ZYX").astype(np.float32)
    shift = np.stack(
        [rng.uniform(-1, 1, n), rng.uniform(-0.3, 0.1, n), rng.uniform(-1, 1, n)], axis=-1
    )
    root = (sk.rest_root + shift * spread).astype(np.float32)
    return rot, root, sk.forward(rot, root)


def limit_violation(sk: manipret.Skeleton, rotations: np.ndarray) -> float:
    """Largest excess (rad) of the Euler angles over the skeleton's boxes."""
    e = limits_euler(rotations)
    return float(max(np.max(sk.lower - e, initial=0.0), np.max(e - sk.upper, initial=0.0)))


@pytest.mark.parametrize("height", [1.55, 1.75, 1.95])
def test_random_reachable_targets_within_1mm(height):
    sk = manipret.Skeleton.default(height=height)
    _, _, pos = random_poses(sk, 300, seed=int(height * 100))
    targets = {r: pos[:, sk.role(r)] for r in ROLES}
    res = manipret.solve_ik(sk, targets)
    err = np.stack([res.residuals[r] for r in ROLES], axis=1)
    assert err.shape == (300, 5) and err.dtype == np.float32
    assert (err < 1e-3).mean() >= 0.99, f"{(err < 1e-3).mean():.4f} within 1 mm"
    assert limit_violation(sk, res.rotations) <= 1e-4
    # The reported residuals are those of the returned poses.
    got = sk.forward(res.rotations, res.root_positions)
    for i, r in enumerate(ROLES):
        np.testing.assert_allclose(
            np.linalg.norm(got[:, sk.role(r)] - targets[r], axis=-1), err[:, i], atol=2e-6
        )


def test_bone_lengths_kept_and_end_sites_never_rotate():
    sk = manipret.Skeleton.default()
    _, _, pos = random_poses(sk, 20, seed=3)
    res = manipret.solve_ik(sk, {r: pos[:, sk.role(r)] for r in ROLES})
    got = sk.forward(res.rotations, res.root_positions)
    for j, p in enumerate(sk.parents):
        if p >= 0:
            d = np.linalg.norm(got[:, j] - got[:, p], axis=-1)
            np.testing.assert_allclose(d, np.linalg.norm(sk.offsets[j]), atol=1e-5)
    ends = res.rotations[:, sk.end_sites]
    np.testing.assert_array_equal(ends, np.broadcast_to([0, 0, 0, 1], ends.shape))
    assert res.rotations.shape == (20, len(sk), 4) and res.rotations.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(res.rotations, axis=-1), 1.0, atol=1e-5)


def test_lower_priority_never_pulls_higher_off():
    sk = manipret.Skeleton.default()
    hand = np.array([0.45, 1.2, 0.35])
    # The elbow is asked to be far away: impossible together with the hand target.
    elbow = np.array([1.5, 2.5, -1.0])
    pinned = {"left_hand": hand, "LeftForeArm": elbow, "pelvis": sk.rest_root}
    strict = manipret.solve_ik(sk, pinned, priorities={"LeftForeArm": 1})
    assert strict.residuals["left_hand"][0] < 1e-4
    assert strict.residuals["pelvis"][0] < 1e-4
    # The same targets on one level trade off: the hand is pulled off.
    flat = manipret.solve_ik(sk, pinned)
    assert flat.residuals["left_hand"][0] > 1e-2
    # The low-priority target still has its way where the high one leaves room.
    alone = manipret.solve_ik(sk, {"left_hand": hand, "pelvis": sk.rest_root})
    p = sk.forward(alone.rotations, alone.root_positions)[0, sk.index("LeftForeArm")]
    assert strict.residuals["LeftForeArm"][0] < np.linalg.norm(p - elbow) - 0.02


def test_three_levels_in_order():
    sk = manipret.Skeleton.default()
    t = {
        "left_hand": [0.5, 1.1, 0.3],
        "right_hand": [-0.5, 1.1, 0.3],
        "pelvis": [0.0, 0.5, -0.6],  # pulls the body away from the hands
        "Head": [0.0, 2.5, 0.0],  # out of reach
    }
    res = manipret.solve_ik(
        sk, t, priorities={"left_hand": 0, "right_hand": 0, "pelvis": 1, "Head": 2}
    )
    assert res.residuals["left_hand"][0] < 1e-4 and res.residuals["right_hand"][0] < 1e-4
    swapped = manipret.solve_ik(
        sk, t, priorities={"left_hand": 1, "right_hand": 1, "pelvis": 0, "Head": 2}
    )
    assert swapped.residuals["pelvis"][0] < 1e-4
    assert res.residuals["pelvis"][0] > swapped.residuals["pelvis"][0]


def test_weight_zero_disables_per_problem():
    sk = manipret.Skeleton.default()
    hand = np.array([[0.45, 1.2, 0.35], [0.45, 1.2, 0.35]])
    far = np.array([5.0, 5.0, 5.0])
    res = manipret.solve_ik(
        sk, {"left_hand": hand, "LeftArm": far}, weights={"LeftArm": np.array([0.0, 1.0])}
    )
    alone = manipret.solve_ik(sk, {"left_hand": hand[0]})
    np.testing.assert_array_equal(res.rotations[0], alone.rotations[0])
    assert res.residuals["left_hand"][0] < 1e-4
    # Enabled in problem 1: same level, so the hand gives way.
    assert res.residuals["left_hand"][1] > 1e-3


def test_orientation_target():
    sk = manipret.Skeleton.default()
    want = quat_from_euler([0.4, -1.2, 0.3], "ZYX")
    res = manipret.solve_ik(
        sk,
        {"left_hand": [0.45, 1.15, 0.3], "pelvis": sk.rest_root},
        orientations={"left_hand": want},
    )
    assert res.residuals["left_hand"][0] < 1e-4
    assert res.residuals["left_hand:orientation"][0] < 1e-3
    _, glob = sk.forward(res.rotations, res.root_positions, with_globals=True)
    assert abs(np.dot(glob[0, sk.role("left_hand")], want)) > 1 - 1e-6
    # The hand's direction is fixed by two top-priority positions; a low-priority orientation
    # asks it to point the other way (at least π off): the positions win.
    hand = np.array([0.45, 1.15, 0.3])
    end = hand + sk.offsets[sk.index("LeftHandEnd")]
    low = manipret.solve_ik(
        sk,
        {"left_hand": hand, "LeftHandEnd": end, "pelvis": sk.rest_root},
        orientations={"left_hand": quat_from_euler([0.0, np.pi, 0.0], "ZYX")},
        priorities={"left_hand:orientation": 1},
    )
    assert low.residuals["left_hand"][0] < 1e-4 and low.residuals["LeftHandEnd"][0] < 1e-4
    assert low.residuals["left_hand:orientation"][0] > 2.5


def test_batch_matches_single_problems_and_warm_start():
    sk = manipret.Skeleton.default()
    _, _, pos = random_poses(sk, 6, seed=11)
    targets = {r: pos[:, sk.role(r)] for r in ROLES}
    batch = manipret.solve_ik(sk, targets)
    for k in (0, 5):
        one = manipret.solve_ik(sk, {r: v[k] for r, v in targets.items()})
        np.testing.assert_array_equal(one.rotations[0], batch.rotations[k])
        np.testing.assert_array_equal(one.root_positions[0], batch.root_positions[k])
    # Warm start from the solution: nothing left to do.
    ok = np.stack([batch.residuals[r] for r in ROLES], 1).max(1) < 1e-4
    warm = manipret.solve_ik(
        sk, targets, init=(batch.rotations, batch.root_positions), reference=batch.motion(sk)
    )
    assert (warm.iterations[ok] == 0).all()
    np.testing.assert_allclose(warm.rotations[ok], batch.rotations[ok], atol=1e-6)


def test_posture_pulls_free_joints_to_the_reference():
    sk = manipret.Skeleton.default()
    ref_rot, ref_root, _ = random_poses(sk, 1, seed=5, spread=0.5)
    res = manipret.solve_ik(
        sk,
        {"left_hand": [0.45, 1.2, 0.35], "pelvis": sk.rest_root},
        reference=(ref_rot[0], ref_root[0]),
        init=(sk.rest_rotations(), sk.rest_root),
    )
    assert res.residuals["left_hand"][0] < 1e-4
    # The right arm carries no target: it follows the reference, not the rest pose.
    arm = [sk.role(r) for r in ("right_upper_arm", "right_forearm", "right_hand")]
    d_ref = np.abs(np.sum(res.rotations[0, arm] * ref_rot[0, arm], -1))
    assert (d_ref > 1 - 1e-4).all()


def test_roles_and_joint_names_are_the_same_target():
    sk = manipret.Skeleton.default()
    a = manipret.solve_ik(sk, {"left_hand": [0.45, 1.2, 0.35]})
    b = manipret.solve_ik(sk, {"LeftHand": [0.45, 1.2, 0.35]})
    np.testing.assert_array_equal(a.rotations, b.rotations)
    assert list(b.residuals) == ["LeftHand"]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"targets": {"left_hand": [np.nan, 1.0, 0.0]}}, "'left_hand'"),
        ({"targets": {"Tail": [0.0, 1.0, 0.0]}}, "'Tail'"),
        ({"targets": {"left_hand": np.zeros((3, 2))}}, "shape"),
        ({"targets": {"left_hand": np.zeros((3, 3)), "pelvis": np.zeros((2, 3))}}, "inconsistent"),
        ({"targets": {"left_hand": [0, 1, 0]}, "weights": {"left_hand": np.inf}}, "'left_hand'"),
        ({"targets": {"left_hand": [0, 1, 0]}, "weights": {"left_hand": -1.0}}, ">= 0"),
        ({"targets": {"left_hand": [0, 1, 0]}, "priorities": {"right_hand": 1}}, "unknown"),
        ({"targets": {"left_hand": [0, 1, 0]}, "priorities": {"left_hand": -1}}, "priority"),
        (
            {"targets": {"left_hand": [0, 1, 0]}, "orientations": {"Head": [0, 0, 0, np.nan]}},
            "'Head'",
        ),
        (
            {"targets": {"left_hand": [0, 1, 0]}, "init": (np.full((27, 4), np.nan), np.zeros(3))},
            "init",
        ),
        ({"targets": {}}, "no targets"),
    ],
)
def test_bad_input_raises_input_error(kwargs, match):
    sk = manipret.Skeleton.default()
    for solve in (manipret.solve_ik, twins.solve_ik):
        with pytest.raises(manipret.InputError, match=match):
            solve(sk, **kwargs)


def test_matches_numpy_reference_on_reachable_problems():
    sk = manipret.Skeleton.default()
    _, _, pos = random_poses(sk, 8, seed=21, spread=0.25)
    targets = {r: pos[:, sk.role(r)] for r in ROLES}
    got = manipret.solve_ik(sk, targets)
    ref = twins.solve_ik(sk, targets)
    for r in ROLES:
        assert (got.residuals[r] < 1e-4).all(), r
        assert (ref.residuals[r] < 1e-4).all(), r
    # Both reach the same targets; the poses may differ in the redundant joints.
    pg = sk.forward(got.rotations, got.root_positions)
    pr = sk.forward(ref.rotations.astype(np.float32), ref.root_positions)
    idx = [sk.role(r) for r in ROLES]
    np.testing.assert_allclose(pg[:, idx], pr[:, idx], atol=2e-4)
    assert limit_violation(sk, ref.rotations) <= 1e-4
    assert ref.rotations.shape == got.rotations.shape and ref.rotations.dtype == np.float32


def test_reference_respects_priorities():
    sk = manipret.Skeleton.default()
    pinned = {"left_hand": [0.45, 1.2, 0.35], "LeftForeArm": [1.5, 2.5, -1.0]}
    ref = twins.solve_ik(
        sk, pinned, priorities={"LeftForeArm": 1}, options=manipret.IkOptions(iterations=60)
    )
    assert ref.residuals["left_hand"][0] < 1e-4


def test_fixed_joints_keep_their_start_rotation_in_core_and_twin():
    # One IkOptions type for both: the twin honours `fixed` as the core does.
    sk = manipret.Skeleton.default()
    rot, root, pos = random_poses(sk, 2, seed=5, spread=0.3)
    fixed = ("spine", "chest", "LeftShoulder")
    opts = manipret.IkOptions(fixed=fixed)
    targets = {"left_hand": pos[:, sk.role("left_hand")] + [0.05, 0.0, 0.0]}
    for solve in (manipret.solve_ik, twins.solve_ik):
        res = solve(sk, targets, init=(rot, root), options=opts)
        for name in fixed:
            j = sk.lookup(name)
            dot = np.abs(np.sum(res.rotations[:, j] * rot[:, j], axis=-1))
            np.testing.assert_allclose(dot, 1.0, atol=1e-5, err_msg=f"{solve.__module__} {name}")
        assert (res.residuals["left_hand"] < 1e-3).all(), solve.__module__


def test_same_result_at_any_thread_count(tmp_path):
    code = (
        "import sys, numpy as np, manipret\n"
        "sk = manipret.Skeleton.default()\n"
        "rng = np.random.default_rng(0)\n"
        "t = {'left_hand': rng.uniform([0.2, 0.9, -0.2], [0.6, 1.4, 0.5], (64, 3)),\n"
        "     'right_foot': rng.uniform([-0.3, 0.0, -0.3], [0.0, 0.3, 0.4], (64, 3)),\n"
        "     'pelvis': sk.rest_root}\n"
        "r = manipret.solve_ik(sk, t, priorities={'right_foot': 1})\n"
        "np.savez(sys.argv[1], rot=r.rotations, root=r.root_positions)\n"
    )
    out = []
    for threads in ("1", "2"):
        path = tmp_path / f"t{threads}.npz"
        env = dict(os.environ, RAYON_NUM_THREADS=threads)
        subprocess.run([sys.executable, "-c", code, str(path)], env=env, check=True)
        out.append(np.load(path))
    np.testing.assert_array_equal(out[0]["rot"], out[1]["rot"])
    np.testing.assert_array_equal(out[0]["root"], out[1]["root"])
