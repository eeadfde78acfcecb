"""The projection onto the hard targets pushed out again (retargeting.projection._clear): a frame
with a bone through the furniture after the projection is pushed out in the null space of its
hard targets; and the push-out's signs on an open mesh
(ik.penetration, ``trusted=True``): a face's back is not the inside of the part."""

import manipret
import numpy as np
import pytest
import trimesh
from manipret.ik.penetration import resolve_penetration
from manipret.report.volume import bone_crossings
from manipret.retargeting.options import RetargetOptions
from manipret.retargeting.projection import REACH_TOLERANCE, _clear
from manipret.scene.scene import Part, Scene
from test_arms import bent_arm
from testkit import box_mesh


@pytest.fixture(scope="module")
def sk():
    return manipret.Skeleton.default(1.75)


def test_a_forearm_the_projection_put_through_a_board_is_pushed_out_with_the_hand_held(sk):
    frames = 12
    pose, scene = bent_arm(sk)  # the forearm through the board, the elbow under it
    out = (np.repeat(pose[0], frames, axis=0), np.repeat(pose[1], frames, axis=0))
    hand = sk.names[sk.role("left_hand")]
    wrist = sk.forward(*out)[:, sk.role("left_hand")].astype(np.float64)
    targets = [{hand: wrist[f]} for f in range(frames)]
    reach = [frozenset((hand,))] * frames
    assert bone_crossings(sk, sk.forward(*out), scene).frames == frames
    rot, root = _clear(sk, scene, targets, reach, out, RetargetOptions(), (), 30.0)
    after = sk.forward(rot, root)
    assert bone_crossings(sk, after, scene).frames == 0
    hand_err = np.linalg.norm(after[:, sk.role("left_hand")] - wrist, axis=-1)
    assert hand_err.max() <= REACH_TOLERANCE
    # Only the arm moved: the pelvis and the other hand stay.
    for role in ("pelvis", "right_hand", "head"):
        i = sk.role(role)
        assert np.abs(after[:, i] - sk.forward(*out)[:, i]).max() < 1e-3


def test_a_motion_clear_of_the_furniture_is_left_alone(sk):
    pose, _ = bent_arm(sk)
    far = Scene([Part("table", "task", box_mesh([3.0, 0.0, 3.0], [4.0, 0.7, 4.0]))], floor=0.0)
    out = (np.repeat(pose[0], 3, axis=0), np.repeat(pose[1], 3, axis=0))
    hand = sk.names[sk.role("left_hand")]
    wrist = sk.forward(*out)[:, sk.role("left_hand")].astype(np.float64)
    reach = [frozenset((hand,))] * 3
    kept = _clear(sk, far, [{hand: w} for w in wrist], reach, out, RetargetOptions(), (), 30.0)
    assert kept is out


def test_the_back_of_an_open_face_is_not_inside_when_signs_are_trusted(sk):
    # One upward-facing quad 30 cm over the head: the raw signed distance of everything
    # under it is negative ("behind" the face), which pushed the body; parity says outside.
    rest = (sk.rest_rotations(1), np.array([[0.0, 1.0, 0.0]], np.float32))
    top = float(sk.forward(*rest)[0].max(axis=0)[1]) + 0.3
    quad = trimesh.Trimesh(
        vertices=[[-1.0, top, -1.0], [1.0, top, -1.0], [1.0, top, 1.0], [-1.0, top, 1.0]],
        faces=[[0, 2, 1], [0, 3, 2]], process=False,
    )  # fmt: skip
    scene = Scene([Part("canopy", "task", quad)], floor=None)
    under = scene.closest_points(sk.forward(*rest)[0]).signed_distance
    assert (np.asarray(under) < 0).any()  # the raw sign calls the body inside
    args = (sk, rest[0], rest[1], scene, {}, {}, rest)
    raw = resolve_penetration(*args)
    assert np.abs(sk.forward(*raw) - sk.forward(*rest)).max() > 1.0  # thrown metres away
    rot, root = resolve_penetration(*args, trusted=True)
    np.testing.assert_array_equal(sk.forward(rot, root), sk.forward(*rest))


def test_a_motion_with_no_bone_through_is_not_pushed(sk, monkeypatch):
    """A body deep inside a part with no bone through a surface (the whole body in a closed
    box): a push-out is kept only with fewer frames through, and none has fewer than none,
    so no push-out is solved and the motion is returned as it is."""
    from manipret.retargeting import projection

    pose, _ = bent_arm(sk)
    out = (np.repeat(pose[0], 4, axis=0), np.repeat(pose[1], 4, axis=0))
    pos = sk.forward(*out)
    lo, hi = pos.min(axis=(0, 1)) - 0.3, pos.max(axis=(0, 1)) + 0.3
    scene = Scene([Part("crate", "task", box_mesh(lo, hi))], floor=None)
    assert bone_crossings(sk, pos, scene).frames == 0
    assert projection._inside(sk, scene, out)[0].all()  # every frame deep inside
    hand = sk.names[sk.role("left_hand")]
    targets = [{hand: p.astype(np.float64)} for p in pos[:, sk.role("left_hand")]]
    pushed = []
    monkeypatch.setattr(projection, "resolve_penetration", lambda *a, **k: pushed.append(a))
    kept = _clear(sk, scene, targets, [frozenset((hand,))] * 4, out, RetargetOptions(), (), 30.0)
    assert kept is out and pushed == []
