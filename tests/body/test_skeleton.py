"""Forward kinematics: the Rust core against the NumPy twin, and the default skeleton."""

import manipret
import numpy as np
import pytest
from manipret import twins
from manipret.body.rotations import quat_from_euler


def random_pose(sk: manipret.Skeleton, frames: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    eul = rng.uniform(sk.lower, sk.upper, size=(frames, len(sk), 3))
    rot = quat_from_euler(eul[..., ::-1], "ZYX").astype(np.float32)
    root = rng.normal(0, 1, (frames, 3)).astype(np.float32)
    return rot, root


def test_forward_matches_twin():
    sk = manipret.Skeleton.default()
    rot, root = random_pose(sk, 64, seed=1)
    pos, glob = sk.forward(rot, root, with_globals=True)
    ref_pos, ref_glob = twins.forward(sk.parents, sk.offsets, rot, root)
    assert pos.shape == (64, len(sk), 3) and pos.dtype == np.float32
    np.testing.assert_allclose(pos, ref_pos, atol=2e-5)
    # Quaternions agree up to sign.
    dots = np.abs(np.sum(glob * ref_glob, axis=-1))
    np.testing.assert_allclose(dots, 1.0, atol=1e-5)


def test_forward_keeps_bone_lengths():
    sk = manipret.Skeleton.default(height=1.62)
    rot, root = random_pose(sk, 16, seed=2)
    pos = sk.forward(rot, root)
    for j, p in enumerate(sk.parents):
        if p >= 0:
            d = np.linalg.norm(pos[:, j] - pos[:, p], axis=-1)
            np.testing.assert_allclose(d, np.linalg.norm(sk.offsets[j]), atol=1e-5)


@pytest.mark.parametrize("height", [1.5, 1.75, 1.95])
def test_default_skeleton_is_the_height_asked(height):
    sk = manipret.Skeleton.default(height=height)
    pos = sk.forward(sk.rest_rotations(), sk.rest_root)
    assert pos[:, 1].max() == pytest.approx(height, abs=1e-4)
    assert pos[:, 1].min() == pytest.approx(
        0.55 * height - 0.02 * height - 0.491 * height - 0.75 * 0.039 * height, abs=1e-4
    )
    # Facing +Z: the toes point forward, the left hand is at +X.
    assert pos[sk.role("left_toe"), 2] > pos[sk.role("left_foot"), 2]
    assert pos[sk.role("left_hand"), 0] > 0 > pos[sk.role("right_hand"), 0]


def test_forward_rejects_bad_shapes():
    sk = manipret.Skeleton.default()
    with pytest.raises(manipret.SkeletonError, match="expected"):
        sk.forward(np.zeros((2, 3, 4)), np.zeros((2, 3)))
    with pytest.raises(ValueError):
        sk.forward(np.zeros((2, len(sk), 4)), np.zeros((3, 3)))


def test_skeleton_rejects_children_before_parents():
    with pytest.raises(manipret.SkeletonError, match="parents must come before children"):
        manipret.Skeleton(["a", "b"], [-1, 1], np.zeros((2, 3)), find=False)


def test_core_reads_strided_and_contiguous_arrays_alike():
    """The core copies C-contiguous inputs in one pass and strided views element by element:
    both give the same bits (F-ordered and sliced arrays must not be read in buffer order)."""
    sk = manipret.Skeleton.default()
    rot, root = random_pose(sk, 24, seed=5)
    want = sk._core.forward(rot[::2].copy(), root[::2].copy())
    wide = np.zeros((24, len(sk), 6), np.float32)
    wide[..., 1:5] = rot
    for r, o in (
        (rot[::2], root[::2]),  # strided frames
        (wide[::2, :, 1:5], np.asfortranarray(root[::2])),  # strided last axis, F order
        (np.asfortranarray(rot[::2]), root[::2]),
    ):
        assert not (r.flags.c_contiguous and o.flags.c_contiguous)
        got = sk._core.forward(r, o)
        for g, w in zip(got, want, strict=True):
            np.testing.assert_array_equal(g, w)
    with pytest.raises(ValueError, match="rotations"):
        sk._core.forward(wide[::2], root[::2])


def test_forward_same_bits_at_one_and_two_threads():
    """20k poses (many parallel leaves): the core and Skeleton.forward give the same bits
    whatever the thread count."""
    from manipret import kernels

    sk = manipret.Skeleton.default()
    rot, root = random_pose(sk, 20_000, seed=7)
    one = sk._core.forward(rot, root, threads=1)
    for threads in (2, 3):
        for a, b in zip(one, sk._core.forward(rot, root, threads=threads), strict=True):
            np.testing.assert_array_equal(a, b)
    for threads in (1, 2):
        with kernels.core_threads(threads):
            pos, glob = sk.forward(rot, root, with_globals=True)
        np.testing.assert_array_equal(pos, one[0])
        np.testing.assert_array_equal(glob, one[1])


def test_core_forward_refuses_bad_poses_itself():
    """The core checks its input in its parallel loop (the wrapper no longer does it
    serially first): a zero or NaN quaternion, or a root out of range, names the first bad
    pose at any thread count; the tolerances are the wrapper's."""
    from manipret.body.skeleton import UNIT_TOLERANCE
    from manipret.constants import MAX_COORDINATE

    assert manipret._core.FK_UNIT_TOLERANCE == UNIT_TOLERANCE
    assert manipret._core.FK_MAX_COORDINATE == MAX_COORDINATE
    sk = manipret.Skeleton.default()
    rot, root = random_pose(sk, 5000, seed=8)
    zero, nan, far = rot.copy(), rot.copy(), root.copy()
    zero[4100, 5], nan[3000, 2, 1], far[2500, 1] = 0.0, np.nan, 2e5
    nan[4999, 0] *= 1.01  # a second bad pose, later
    for r, o, want in ((zero, root, "pose 4100: joint 5"), (nan, root, "pose 3000: joint 2"),
                       (rot, far, "pose 2500: root")):  # fmt: skip
        for threads in (1, 2):
            with pytest.raises(manipret.InputError, match=want):
                sk._core.forward(r, o, threads=threads)
    with pytest.raises(manipret.SkeletonError, match="1 are not unit quaternions, 1 of them zero"):
        sk.forward(zero, root)


def test_forward_does_no_serial_pass_over_the_poses():
    """The calling thread's share of Skeleton.forward's CPU time on 20k poses (2 threads):
    the conversion and checks run in the core's workers, so it is small (it was 77 % when
    the wrapper checked the quaternions in NumPy first). CPU time: independent of load."""
    import time

    from manipret import kernels

    sk = manipret.Skeleton.default()
    rot, root = random_pose(sk, 20_000, seed=9)
    shares = []
    with kernels.core_threads(2):
        for _ in range(5):
            t, p = time.thread_time(), time.process_time()
            sk.forward(rot, root)
            shares.append((time.thread_time() - t) / max(time.process_time() - p, 1e-9))
    assert np.median(shares) < 0.2, shares
