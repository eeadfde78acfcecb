"""Relationship descriptors: identity, rigid motion, parity with the NumPy twin, masks, errors."""

import manipret
import numpy as np
import pytest
from manipret import RelationshipDescriptors, twins

HEIGHT = 1.75


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def scene(n: int = 600, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Samples on a desk top (part 0), a tilted board (part 1) and a curved backrest (part 2).

    Returns positions (S, 3), frames (S, 3, 3) with columns tangent, bitangent, normal,
    normals (S, 3), parts (S,).
    """
    rng = np.random.default_rng(seed)
    k = n // 3
    top = np.c_[rng.uniform(-0.6, 0.6, k), np.full(k, 0.75), rng.uniform(0.2, 0.9, k)]
    top_f = np.stack([[1, 0, 0], [0, 0, -1], [0, 1, 0]], 1)[None].repeat(k, 0).astype(float)
    tilt = _rotation([1, 0, 0], 0.4)
    u, v = rng.uniform(-0.3, 0.3, k), rng.uniform(-0.2, 0.2, k)
    board = np.c_[u, np.full(k, 1.0), v] @ tilt.T + [0.0, 0.1, 0.5]
    board_f = (tilt @ top_f[0])[None].repeat(k, 0)
    m = n - 2 * k
    th = rng.uniform(-0.8, 0.8, m)
    y = rng.uniform(0.45, 0.9, m)
    back = np.c_[0.35 * np.sin(th), y, -0.1 - 0.35 * np.cos(th)]
    nrm = np.c_[np.sin(th), np.zeros(m), -np.cos(th)] * -1  # facing the sitter (+Z side)
    tan = np.c_[np.cos(th), np.zeros(m), np.sin(th)]
    bit = np.cross(nrm, tan)
    back_f = np.stack([tan, bit, nrm], axis=2)
    pos = np.concatenate([top, board, back]).astype(np.float32)
    frames = np.concatenate([top_f, board_f, back_f]).astype(np.float32)
    parts = np.repeat([0, 1, 2], [k, k, m]).astype(np.int32)
    return pos, frames, frames[:, :, 2].copy(), parts


def joints(frames: int, n: int = 22, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform([-0.5, 0.3, -0.1], [0.5, 1.5, 0.9], (frames, n, 3)).astype(np.float32)


def deformed(pos: np.ndarray, frames: np.ndarray, seed: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """A non-rigid target: scaled, shifted, each frame turned a little about its own axis."""
    rng = np.random.default_rng(seed)
    tp = pos * [1.2, 0.9, 1.1] + [0.1, -0.05, 0.2]
    tf = np.stack([_rotation(rng.normal(size=3), 0.2) @ f for f in frames.astype(float)])
    return tp.astype(np.float32), tf.astype(np.float32)


def dense(enc: dict, frame: int, nj: int, s: int) -> np.ndarray:
    ptr = enc["indptr"][frame * nj : (frame + 1) * nj + 1]
    out = np.zeros((nj, s))
    rows = np.repeat(np.arange(nj), np.diff(ptr))
    out[rows, enc["indices"][ptr[0] : ptr[-1]]] = enc["weights"][ptr[0] : ptr[-1]]
    return out


def test_transfer_to_the_same_samples_gives_back_the_joints():
    pos, fr, nr, parts = scene()
    p = joints(6)
    d = RelationshipDescriptors.encode(p, pos, fr, nr, HEIGHT, parts=parts)
    back = d.transfer(pos, fr)
    assert back.shape == p.shape and back.dtype == np.float32
    np.testing.assert_allclose(back, p, atol=1e-5)
    assert d.n_parts == 3 and d.nnz < p.shape[0] * p.shape[1] * len(pos)


def test_rigidly_moved_scene_moves_the_joints_rigidly():
    pos, fr, nr, _ = scene()
    p = joints(4)
    d = RelationshipDescriptors.encode(p, pos, fr, nr, HEIGHT)
    q = _rotation([0.3, 1.0, -0.2], 1.1)
    t = np.array([2.0, 0.1, -1.5])
    moved = d.transfer(pos @ q.T + t, np.einsum("ab,sbc->sac", q, fr))
    np.testing.assert_allclose(moved, p @ q.T + t, atol=2e-5)


@pytest.mark.parametrize("use_mask", [False, True])
def test_core_agrees_with_numpy_twin(use_mask):
    pos, fr, nr, parts = scene(450)
    p = joints(3, n=12)
    mask = (np.arange(len(pos)) % 5 != 0) if use_mask else None
    d = RelationshipDescriptors.encode(p, pos, fr, nr, HEIGHT, mask=mask, parts=parts)
    ref = twins.encode_descriptors(p, pos, fr, nr, HEIGHT, mask=mask, parts=parts)
    got = d.as_dict()
    for f in range(3):
        np.testing.assert_allclose(
            dense(got, f, 12, len(pos)), dense(ref, f, 12, len(pos)), atol=1e-5
        )
    np.testing.assert_allclose(got["nearest_distance"], ref["nearest_distance"], atol=1e-5)
    np.testing.assert_array_equal(got["nearest_index"], ref["nearest_index"])
    np.testing.assert_allclose(got["part_share"], ref["part_share"], atol=1e-5)
    np.testing.assert_allclose(got["part_distance"], ref["part_distance"], atol=1e-5)
    np.testing.assert_array_equal(got["fallback"], ref["fallback"])
    tp, tf = deformed(pos, fr)
    want = twins.transfer_descriptors(ref, tp, tf)
    np.testing.assert_allclose(d.transfer(tp, tf), want, atol=1e-5)
    # The deformation really moves the joints (the test is not trivially the identity).
    assert np.abs(want - p).max() > 0.05


def test_weights_are_normalised_sparse_and_inside_the_fade_radius():
    pos, fr, nr, parts = scene()
    p = joints(2)
    d = RelationshipDescriptors.encode(p, pos, fr, nr, HEIGHT, parts=parts)
    nj = p.shape[1]
    row_sum = np.add.reduceat(d.weights.astype(float), d.indptr[:-1])
    np.testing.assert_allclose(row_sum, 1.0, atol=1e-5)
    np.testing.assert_allclose(d.part_share.sum(-1), 1.0, atol=1e-5)
    assert (d.weights >= 0).all()
    rows = np.repeat(np.arange(2 * nj), np.diff(d.indptr))
    rho = np.linalg.norm(p.reshape(-1, 3)[rows] - pos[d.indices], axis=1)
    r1 = d.nearest_distance.reshape(-1)[rows]
    assert (rho < r1 + 0.1 * HEIGHT + 1e-6).all()
    # Every usable sample well inside the radius is kept.
    all_rho = np.linalg.norm(p.reshape(-1, 1, 3) - pos[None], axis=-1)
    inside = all_rho < d.nearest_distance.reshape(-1, 1) + 0.1 * HEIGHT - 1e-4
    assert (np.diff(d.indptr) >= inside.sum(1)).all()
    # Offsets are the local coordinates: R_i r_ij = p_j − s_i.
    world = np.einsum("sab,sb->sa", fr[d.indices], d.offsets)
    np.testing.assert_allclose(world, p.reshape(-1, 3)[rows] - pos[d.indices], atol=1e-5)


def test_part_share_and_distances_tell_which_part_is_near():
    pos, fr, nr, parts = scene()
    # 5 cm over the desk top, 3 cm in front of the backrest.
    p = np.array([[[0.0, 0.80, 0.5], [0.0, 0.7, -0.42]]], np.float32)
    d = RelationshipDescriptors.encode(p, pos, fr, nr, HEIGHT, parts=parts)
    assert d.part_share[0, 0].argmax() == 0 and d.part_share[0, 0, 0] > 0.8
    assert d.part_share[0, 1].argmax() == 2 and d.part_share[0, 1, 2] > 0.8
    assert 0.05 - 1e-6 <= d.part_distance[0, 0, 0] < 0.08
    assert 0.03 - 1e-3 <= d.part_distance[0, 1, 2] < 0.06
    assert d.part_distance[0, 0, 2] > 0.5 and d.part_distance[0, 1, 0] > 0.5
    assert parts[d.nearest_index[0, 0]] == 0


def test_mask_excludes_samples_and_ignores_their_targets():
    pos, fr, nr, parts = scene()
    p = joints(3)
    mask = np.random.default_rng(5).random(len(pos)) > 0.3
    d = RelationshipDescriptors.encode(p, pos, fr, nr, HEIGHT, mask=mask, parts=parts)
    assert mask[d.indices].all() and mask[d.nearest_index].all()
    np.testing.assert_array_equal(d.mask, mask)
    tp, tf = pos.copy(), fr.copy()
    tp[~mask] = np.nan  # unmatched target samples: anything at all
    tf[~mask] = 0.0
    np.testing.assert_allclose(d.transfer(tp, tf), p, atol=1e-5)


def test_joint_in_every_tangent_plane_falls_back_to_fade_weights():
    # A flat strip of samples and a joint in its plane: every normal weight is zero.
    xs = np.linspace(0, 0.5, 11)
    pos = np.c_[xs, np.zeros(11), np.zeros(11)].astype(np.float32)
    fr = np.stack([[1, 0, 0], [0, 0, -1], [0, 1, 0]], 1)[None].repeat(11, 0).astype(np.float32)
    p = np.array([[[-0.1, 0.0, 0.0], [0.2, 0.3, 0.0]]], np.float32)
    d = RelationshipDescriptors.encode(p, pos, fr, None, HEIGHT)
    np.testing.assert_array_equal(d.fallback, [[True, False]])
    assert np.isfinite(d.weights).all()
    np.testing.assert_allclose(d.transfer(pos, fr), p, atol=1e-6)
    # A joint exactly on a sample.
    on = RelationshipDescriptors.encode(pos[3][None], pos, fr, None, HEIGHT)
    assert on.nearest_distance[0, 0] == 0.0 and on.nearest_index[0, 0] == 3
    np.testing.assert_allclose(on.transfer(pos, fr)[0, 0], pos[3], atol=1e-6)


def test_transfer_is_continuous_as_a_joint_moves():
    """The smooth fade: samples enter and leave the radius without a jump."""
    pos, fr, nr, _ = scene()
    tp, tf = deformed(pos, fr)
    path = np.linspace([-0.4, 0.9, 0.0], [0.4, 1.3, 0.8], 400)[:, None, :].astype(np.float32)
    out = RelationshipDescriptors.encode(path, pos, fr, nr, HEIGHT).transfer(tp, tf)[:, 0]
    steps = np.linalg.norm(np.diff(out, axis=0), axis=1)
    step_in = np.linalg.norm(np.diff(path[:, 0], axis=0), axis=1)[0]
    # Smooth fade: 1.3 × the input step here; a hard cut-off at r2 gives 3.7 ×.
    assert steps.max() < 2.0 * step_in


def test_one_frame_and_batch_agree():
    pos, fr, nr, parts = scene()
    p = joints(5)
    batch = RelationshipDescriptors.encode(p, pos, fr, nr, HEIGHT, parts=parts)
    one = RelationshipDescriptors.encode(p[2], pos, fr, nr, HEIGHT, parts=parts)
    assert one.n_frames == 1
    np.testing.assert_array_equal(one.weight_matrix(0), batch.weight_matrix(2))
    tp, tf = deformed(pos, fr)
    np.testing.assert_array_equal(one.transfer(tp, tf)[0], batch.transfer(tp, tf)[2])


def _bad_frames(fr):
    fr = fr.copy()
    fr[7] *= 2.0
    return fr


BAD = [
    ("positions", lambda a: {**a, "positions": a["positions"][..., :2]}, r"positions: expected shape \(F, J, 3\)"),
    ("samples", lambda a: {**a, "samples_pos": a["samples_pos"][:, :2]}, r"samples_pos: expected"),
    ("frames_shape", lambda a: {**a, "frames": a["frames"][:, :2]}, r"frames: expected"),
    ("frames_count", lambda a: {**a, "frames": a["frames"][1:]}, "frames"),
    ("orthonormal", lambda a: {**a, "frames": _bad_frames(a["frames"])}, "frames: frame 7 is not orthonormal"),
    ("height", lambda a: {**a, "body_height": 0.0}, "body_height"),
    ("nan", lambda a: {**a, "positions": np.full_like(a["positions"], np.nan)}, "positions: non-finite"),
    ("mask_shape", lambda a: {**a, "mask": np.ones(3, bool)}, "mask: expected shape"),
    ("mask_empty", lambda a: {**a, "mask": np.zeros(len(a["samples_pos"]), bool)}, "none of the"),
    ("parts", lambda a: {**a, "parts": -np.ones(len(a["samples_pos"]), np.int32)}, "negative part"),
    ("zero_normal", lambda a: {**a, "normals": np.zeros_like(a["normals"])}, "normals: row 0"),
]  # fmt: skip


@pytest.mark.parametrize(("name", "change", "match"), BAD, ids=[b[0] for b in BAD])
def test_bad_input_raises_input_error(name, change, match):
    pos, fr, nr, _ = scene(60)
    args = {"positions": joints(2, 4), "samples_pos": pos, "frames": fr, "normals": nr,
            "body_height": HEIGHT}  # fmt: skip
    with pytest.raises(manipret.InputError, match=match):
        RelationshipDescriptors.encode(**change(args))


def test_transfer_rejects_mismatched_targets():
    pos, fr, nr, _ = scene(60)
    d = RelationshipDescriptors.encode(joints(1, 4), pos, fr, nr, HEIGHT)
    with pytest.raises(manipret.InputError, match="encoded against 60 samples"):
        d.transfer(pos[1:], fr[1:])
    bad = fr.copy()
    bad[d.indices[0]] = 0.0
    with pytest.raises(manipret.InputError, match="target_frames"):
        d.transfer(pos, bad)


def test_transfer_motion_in_chunks_equals_one_call():
    pos, fr, nr, parts = scene()
    p = joints(7)
    tp, tf = deformed(pos, fr)
    whole = RelationshipDescriptors.encode(p, pos, fr, nr, HEIGHT, parts=parts)
    res = RelationshipDescriptors.transfer_motion(
        p, pos, fr, nr, HEIGHT, tp, tf, parts=parts, chunk=3
    )
    np.testing.assert_array_equal(res.positions, whole.transfer(tp, tf))
    np.testing.assert_array_equal(res.part_share, whole.part_share)
    np.testing.assert_array_equal(res.part_distance, whole.part_distance)
    np.testing.assert_array_equal(res.nearest_distance, whole.nearest_distance)
    np.testing.assert_array_equal(res.fallback, whole.fallback)
