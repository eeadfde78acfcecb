"""Trunk room (retargeting.trunk): a seated pelvis slid to where the trunk fits, and back
contacts held where the trunk reaches the backrest, on a hand-built chair with a backrest and
a table top whose answers are known."""

import manipret
import numpy as np
import pytest
import trimesh
from manipret.retargeting import contacts, trunk
from manipret.retargeting.contacts import SourceContacts
from manipret.scene.scene import Part, Scene
from testkit import box_mesh

FORWARD = np.array([0.0, 0.0, 1.0])
#: The chair: seat top at 0.45 m over z in [-0.22, 0.22]; backrest front face at z = -0.22.
BACK_FRONT = -0.22


@pytest.fixture(scope="module")
def sk():
    return manipret.Skeleton.default(1.75)


def chair_scene(table_z=None):
    """One-mesh chair (seat and backrest), and a table top at chest height whose near edge is
    at ``table_z`` when given."""
    seat = box_mesh([-0.23, 0.41, -0.22], [0.23, 0.45, 0.22])
    back = box_mesh([-0.23, 0.45, -0.25], [0.23, 0.95, BACK_FRONT])
    parts = [Part("chair", "support", trimesh.util.concatenate([seat, back]))]
    if table_z is not None:
        parts.append(
            Part("desk", "task", box_mesh([-0.6, 0.70, table_z], [0.6, 0.74, table_z + 0.6]))
        )
    return Scene(parts, floor=0.0)


def upright(sk, z, frames=3):
    rot = sk.rest_rotations(frames).astype(np.float32)
    pelvis = np.tile([0.0, 0.54, z], (frames, 1))
    return rot, pelvis


def trunk_depth(sk, rot, pelvis, scene):
    """Deepest overlap (m) of the spine and chest capsules (radius 10 cm) with the scene,
    sampled every 1 cm (not the function's own samples)."""
    pos = sk.forward(rot, np.asarray(pelvis, np.float32)).astype(np.float64)
    a, b = pos[:, sk.index("Spine")], pos[:, sk.index("Neck")]
    pts = a[:, None] + (b - a)[:, None] * np.linspace(0, 1, 40)[None, :, None]
    sd, _ = trunk.trusted_signed_distance(trunk.furniture_of(scene), pts.reshape(-1, 3))
    return float(np.max(0.10 - sd))


def test_a_trunk_under_a_table_slides_back_and_one_in_the_backrest_stays(sk):
    scene = chair_scene()
    region = scene.support_regions().seats[0]
    rot, pelvis = upright(sk, BACK_FRONT + 0.07)  # trunk capsule 3 cm into the backrest
    assert trunk_depth(sk, rot, pelvis, scene) == pytest.approx(0.03, abs=0.005)
    # The slide is back only (forward slides off a small backrest cost goals on the eval):
    # the solve leans this trunk off the backrest.
    assert np.all(trunk.room_shifts(sk, rot, pelvis, scene, FORWARD, region, 0.04) == 0.0)
    # A table top whose edge is 3 cm into the trunk's front: the pelvis slides back.
    scene = chair_scene(table_z=0.07)
    rot, pelvis = upright(sk, 0.0)
    assert trunk_depth(sk, rot, pelvis, scene) == pytest.approx(0.03, abs=0.005)
    s = trunk.room_shifts(sk, rot, pelvis, scene, FORWARD, region, 0.04)
    assert np.all((s <= -0.025) & (s >= -0.05)), s
    assert trunk_depth(sk, rot, pelvis + s[:, None] * FORWARD, scene) <= 0.005


def test_a_trunk_that_fits_or_rests_on_the_backrest_stays(sk):
    scene = chair_scene()
    region = scene.support_regions().seats[0]
    rot, pelvis = upright(sk, 0.0)  # 12 cm clear of the backrest; legs through the seat
    assert np.all(trunk.room_shifts(sk, rot, pelvis, scene, FORWARD, region, 0.04) == 0.0)
    # Leaning on the backrest: the back is held there, the pelvis does not slide off it.
    rot, pelvis = upright(sk, BACK_FRONT + 0.07)
    lean = np.ones(len(pelvis), dtype=bool)
    s = trunk.room_shifts(sk, rot, pelvis, scene, FORWARD, region, 0.04, lean)
    assert np.all(s == 0.0)
    # A slide never leaves the seat region: a trunk 30 cm into a backrest stays put.
    rot, pelvis = upright(sk, 0.2)
    scene = chair_scene(table_z=0.1)
    assert np.all(trunk.room_shifts(sk, rot, pelvis, scene, FORWARD, region, 0.04) >= -0.06)
    moved = pelvis + trunk.room_shifts(sk, rot, pelvis, scene, FORWARD, region, 0.04)[:, None]
    assert np.all(np.abs(moved[:, 2]) <= 0.22)


def back_contacts(sk, scene, pelvis, chest):
    """SourceContacts of a seated pelvis and a chest on the chair's backrest (source =
    target), with the given targets (F, 3) each."""
    n = len(pelvis)
    rot = sk.rest_rotations(n).astype(np.float32)
    src_pos = sk.forward(rot, np.tile([0.0, 0.54, 0.0], (n, 1)).astype(np.float32))
    joints = np.array([sk.role("pelvis"), sk.role("chest")])
    return src_pos, SourceContacts(
        roles=["pelvis", "chest"], joints=joints, distance=np.full((n, 2), 0.1),
        part=np.zeros((n, 2), dtype=np.int32), near=np.ones((n, 2), dtype=bool),
        snapped=np.stack([pelvis, chest], axis=1).astype(np.float64), part_map={0: 0},
        seats={0}, backrests={0}, target_backrests={0}, source=scene,
    )  # fmt: skip


def test_a_back_contact_is_held_where_the_trunk_reaches_the_backrest(sk):
    scene = chair_scene()
    pelvis = np.array([[0.0, 0.54, -0.05], [0.0, 0.54, 0.21]])
    # Transferred chest targets 12 cm in front of the backrest but only 12-27 cm from the
    # pelvis target (the skeleton's pelvis-to-chest distance is 33.2 cm).
    chest = np.array([[0.0, 0.60, BACK_FRONT + 0.12], [0.0, 0.60, BACK_FRONT + 0.12]])
    src_pos, sc = back_contacts(sk, scene, pelvis, chest)
    length = float(np.linalg.norm(src_pos[0, sk.role("chest")] - src_pos[0, sk.role("pelvis")]))
    assert length == pytest.approx(0.332, abs=0.002)
    trunk.hold_backs(sk, sc, src_pos, scene)
    got = sc.snapped[0, 1]
    assert got[2] == pytest.approx(BACK_FRONT + 0.12, abs=2e-3)  # same distance to the backrest
    assert float(np.linalg.norm(got - pelvis[0])) == pytest.approx(length, abs=2e-3)
    assert got[1] == pytest.approx(0.54 + np.sqrt(length**2 - 0.05**2), abs=3e-3)
    # Frame 1: from the seat's front edge the chest reaches that plane only lying back 69°
    # (the source sits upright): sacrificed.
    assert sc.off_backrest is not None
    assert sc.off_backrest.tolist() == [[False, False], [False, True]]
    assert np.allclose(sc.snapped[1, 1], chest[1])


def test_a_back_contact_goes_in_front_of_the_backrest_not_under_the_seat(sk):
    """The nearest point of a one-mesh chair to a transferred chest may be the underside of
    its seat; the back contact's target is in front of the backrest, at the source joint's
    distance to the source backrest, and off it when the joint lies beyond the backrest's
    edges (under the seat, above the top)."""
    scene = chair_scene()
    src = np.array([[[0.0, 0.54, 0.0], [0.0, 0.80, BACK_FRONT + 0.11]]] * 3)  # pelvis, chest
    moved = np.array([
        [[0.0, 0.54, 0.0], [0.0, 0.37, -0.05]],  # under the seat
        [[0.0, 0.54, 0.0], [0.0, 0.75, BACK_FRONT - 0.05]],  # behind the backrest's face
        [[0.0, 0.54, 0.0], [0.0, 1.20, BACK_FRONT + 0.11]],  # above the top
    ])  # fmt: skip
    snapped = moved.copy()
    part = np.zeros((3, 2), dtype=np.int32)
    off = contacts._back_on_backrest(
        (src, moved), part, snapped, ["pelvis", "chest"], {0: 0}, (scene, scene), 1.0
    )
    for f in range(3):
        assert snapped[f, 1, 2] == pytest.approx(BACK_FRONT + 0.11, abs=1e-3)
        assert 0.449 <= snapped[f, 1, 1] <= 0.951  # on the backrest's height
    assert snapped[1, 1, 1] == pytest.approx(0.75, abs=1e-3)  # held in front, same height
    assert np.allclose(snapped[:, 0], moved[:, 0])  # the pelvis is not a back contact
    assert off is not None and off.tolist() == [[False, True], [False, False], [False, True]]


def test_a_back_on_a_curved_backrest_is_at_both_distances():
    """On a curved shell (a ball of radius 0.3 m), the point at 0.1 m from the surface and
    0.25 m from the pelvis is the two spheres' intersection, not a point of the mean plane."""
    ball = Part("shell", "support", trimesh.creation.icosphere(subdivisions=4, radius=0.3))
    pel = np.array([[0.0, 0.0, 0.6]])
    x = trunk._on_both(np.array([[0.0, 0.1, 0.5]]), ball, np.array([0.0, 0.0, 1.0]),
                       np.array([0.1]), pel, np.array([0.25]))  # fmt: skip
    assert float(np.linalg.norm(x[0])) == pytest.approx(0.4, abs=0.003)
    assert float(np.linalg.norm(x[0] - pel[0])) == pytest.approx(0.25, abs=1e-6)
    assert x[0, 2] == pytest.approx((0.4**2 - 0.25**2 + 0.6**2) / 1.2, abs=0.005)
    assert x[0, 1] > 0.0  # on the side it started
