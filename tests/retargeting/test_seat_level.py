"""Seated pelvis targets levelled on the target part (retargeting.contacts.level_on_seat) and
back contacts that count as backs on a backrest only there, on hand-built furniture whose
answers are known: the support contact's measure is the distance to the whole part."""

import manipret
import numpy as np
import pytest
import trimesh
from manipret.retargeting import contacts, parts
from manipret.retargeting.options import RetargetOptions
from manipret.scene.scene import Part, Scene

#: The chair: seat top at 0.45 m over z in [-0.22, 0.22]; backrest front face at z = -0.22.
BACK_FRONT = -0.22


@pytest.fixture(scope="module")
def sk():
    return manipret.Skeleton.default(1.75)


def _box(lo, hi):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    m = trimesh.creation.box(extents=hi - lo)
    m.apply_translation((lo + hi) / 2)
    return m


def chair(recline_deg=0.0):
    """Seat top at 0.45 m over z in [-0.22, 0.22]; the backrest's front face at z = -0.22,
    reclined by ``recline_deg`` about its foot."""
    seat = _box([-0.23, 0.41, -0.22], [0.23, 0.45, 0.22])
    back = _box([-0.23, 0.45, -0.25], [0.23, 0.95, BACK_FRONT])
    back.apply_transform(
        trimesh.transformations.rotation_matrix(
            np.radians(-recline_deg), [1, 0, 0], [0, 0.45, BACK_FRONT]
        )
    )
    return Scene([Part("chair", "support", trimesh.util.concatenate([seat, back]))], floor=0.0)


def stool(top=0.40, tilt_deg=0.0):
    """A backless stool, its seat top at ``top`` m, tilted ``tilt_deg`` about x."""
    m = _box([-0.22, top - 0.04, -0.2], [0.22, top, 0.2])
    m.apply_transform(
        trimesh.transformations.rotation_matrix(np.radians(tilt_deg), [1, 0, 0], [0, top, 0])
    )
    return Scene([Part("stool", "support", m)], floor=0.0)


def part_distance(scene, p):
    return float(scene.parts[0].closest_points(np.asarray(p, np.float32)[None]).distance[0])


def test_a_pelvis_by_the_backrest_is_levelled_off_it_onto_the_seat():
    scene = chair()
    region = scene.support_regions().seats[0]
    # 10 cm above the seat but 5 cm from the backrest: the backrest is the part's nearest point.
    p = np.array([[0.0, 0.55, BACK_FRONT + 0.05], [0.0, 0.62, 0.0]])
    assert part_distance(scene, p[0]) == pytest.approx(0.05, abs=1e-3)
    got = contacts.level_on_seat(scene, region, p, (np.full(2, 0.10), np.full(2, 0.10)), 0.05)
    for g in got:
        assert part_distance(scene, g) == pytest.approx(0.10, abs=1e-3)
        assert g[1] == pytest.approx(0.55, abs=1e-3)  # 10 cm above the seat's surface
    assert got[0][2] == pytest.approx(BACK_FRONT + 0.10, abs=2e-3)  # slid forward, no further
    assert got[1][2] == pytest.approx(0.0, abs=1e-6)  # one in the open only drops to 10 cm
    # A seat too small to keep clear: the slide stops at the region's edge margin.
    tight = contacts.level_on_seat(scene, region, p[:1], (np.full(1, 0.10), np.full(1, 0.5)), 0.05)
    assert tight[0][2] <= region.center[2] + region.half_extent[1] - 0.05 + 1e-6


def test_the_seated_pelvis_target_keeps_its_source_distance_to_the_whole_target_part(sk):
    """A source pelvis 11 cm above a backless stool, sent to a chair with a reclined backrest
    with its transferred position at the back of the seat, high (its nearest-point target is
    11 cm from the backrest but high above the seat: lowered onto the seat where it was, it
    came 9.2 cm from the backrest), and to a tilted stool: the target is 11 cm from the whole
    part, 11 cm above the seat."""
    src = stool()
    rot = sk.rest_rotations(2).astype(np.float32)
    src_pos = sk.forward(rot, np.tile([0.0, 0.51, 0.0], (2, 1)).astype(np.float32))
    kp = sk.role("pelvis")
    for target, at in (
        (chair(25.0), [0.0, 0.66, BACK_FRONT + 0.1]),
        (stool(0.5, 12.0), [0, 0.6, 0]),
    ):
        moved = src_pos.astype(np.float64).copy()
        moved += np.asarray(at) - moved[:, kp][:, None]
        sc = contacts.source_contacts(
            sk, src_pos, moved, src, target, RetargetOptions(), np.arange(2), 30.0
        )
        k = sc.index("pelvis")
        assert sc.near[:, k].all() and sc.seated().all()
        for f in range(2):
            assert part_distance(target, sc.snapped[f, k]) == pytest.approx(0.11, abs=1.5e-3)


def test_a_trunk_bent_over_the_seat_is_not_a_back_on_the_backrest(sk):
    """A chest 14 cm above a chair's seat and 25 cm from its backrest is near the chair for
    its seat: an auxiliary contact; 8 cm in front of the backrest, a support."""
    scene = chair()
    src_pos = sk.forward(
        sk.rest_rotations(2).astype(np.float32),
        np.tile([0.0, 0.54, 0.0], (2, 1)).astype(np.float32),
    ).astype(np.float64)
    kc = sk.role("chest")
    src_pos[0, kc] = [0.0, 0.59, BACK_FRONT + 0.25]
    src_pos[1, kc] = [0.0, 0.75, BACK_FRONT + 0.08]
    sc = contacts.source_contacts(sk, src_pos.astype(np.float32), src_pos, scene, scene,
                                  RetargetOptions(), np.arange(2), 30.0)  # fmt: skip
    k = sc.index("chest")
    assert sc.near[:, k].all()
    assert sc.kind_of("chest", 0, False, 0) == "auxiliary"
    assert sc.kind_of("chest", 0, False, 1) == "support"


def test_a_back_target_nearer_another_piece_of_the_part_is_sacrificed(sk):
    """A chest target 8 cm in front of the backrest holds; moved down to 5 cm above the seat
    (still 8 cm from the backrest region: the trunk room's measure) it is 5 cm from the
    chair, not the source's 8 cm: that back contact does not hold there."""
    scene = chair()
    src_pos = sk.forward(
        sk.rest_rotations(1).astype(np.float32), np.array([[0.0, 0.54, 0.0]], np.float32)
    ).astype(np.float64)
    src_pos[0, sk.role("chest")] = [0.0, 0.75, BACK_FRONT + 0.08]
    sc = contacts.source_contacts(sk, src_pos.astype(np.float32), src_pos, scene, scene,
                                  RetargetOptions(), np.arange(1), 30.0)  # fmt: skip
    k = sc.index("chest")
    assert sc.kind_of("chest", 0, False, 0) == "support" and sc.back_holds(0, k)
    targets, prio = {}, {}
    assert (k, "kept") in contacts.contact_targets(sc, 0, False, False, True, targets, prio)
    sc.snapped[0, k] = [0.0, 0.50, BACK_FRONT + 0.08]
    assert not sc.back_holds(0, k)
    targets, prio = {}, {}
    assert (k, "sacrificed") in contacts.contact_targets(sc, 0, False, False, True, targets, prio)
    assert "chest" not in targets


def test_a_pelvis_slid_back_on_a_sloping_seat_keeps_its_height_above_it():
    """A seat tilted 12 degrees (its back lower, as a lounge armchair's): a pelvis target
    10 cm above it slid 6 cm back level ends 10 cm above it again, not 1.3 cm higher; one
    that did not move stays."""
    scene = stool(0.45, -12.0)
    region = scene.support_regions().seats[0]
    seat = parts.region_mesh(scene, region)
    before = contacts.level_on_seat(
        scene, region, np.array([[0.0, 0.55, 0.05], [0.0, 0.55, 0.0]]),
        (np.full(2, 0.10), np.full(2, 0.10)), 0.05,
    )  # fmt: skip
    after = before.copy()
    after[0, 2] -= 0.06
    h = lambda p: np.asarray(seat.closest_points(p.astype(np.float32)).distance)  # noqa: E731
    assert h(after)[0] - 0.10 > 0.01  # slid level, it rises off the seat
    got = after + contacts.keep_seat_height(scene, region, before, after)
    assert h(got) == pytest.approx([0.10, 0.10], abs=1e-3)
    assert np.allclose(got[1], before[1])
    assert got[0, 2] == pytest.approx(after[0, 2], abs=0.003)  # no slide back forward
