"""Seat room (retargeting.seat): a seated pelvis moved along the seat to where the thighs of
legs bent down to the feet clear the seat's rim and the lower back a counter's edge, on hand-built
stools whose answers are known."""

import manipret
import numpy as np
import pytest
import trimesh
from manipret.body.capsules import CAPSULE_RADII, capsule_samples
from manipret.report.volume import furniture_of, trusted_signed_distance
from manipret.retargeting import seat
from manipret.scene.scene import Part, Scene
from testkit import box_mesh

FRONT = np.array([0.0, 0.0, 1.0])
#: Half size (m) of the stools' square seats.
HALF = 0.19


@pytest.fixture(scope="module")
def sk():
    return manipret.Skeleton.default(1.75)


def stool_scene(seat_top, counter=None):
    """A stool (a 38 cm square seat slab, its top at ``seat_top``, on a thin post) and a table
    in front of it (+z), far (top at 1.05 m, from z = 0.45) or, with ``counter = (underside,
    near edge z)``, a counter top over the stool's front half."""
    slab = box_mesh([-HALF, seat_top - 0.04, -HALF], [HALF, seat_top, HALF])
    post = box_mesh([-0.025, 0.0, -0.025], [0.025, seat_top - 0.04, 0.025])
    if counter is None:
        top = box_mesh([-0.6, 1.01, 0.45], [0.6, 1.05, 1.0])
    else:
        under, edge = counter
        top = box_mesh([-0.6, under, edge], [0.6, under + 0.04, edge + 0.6])
    return Scene(
        [
            Part("stool", "support", trimesh.util.concatenate([slab, post])),
            Part("table", "task", top),
        ],
        floor=0.0,
    )


def seated(sk, seat_top, z=0.0, ankle_z=0.30):
    """The rest pose with its pelvis 9 cm over the seat at ``z``, its knees forward (thighs
    level), and its ankles on the floor (8 cm up) at ``ankle_z``: ``pose (1, J, 3)``,
    ``ankles (1, 2, 3)``."""
    rot = sk.rest_rotations(1).astype(np.float32)
    pose = sk.forward(rot, np.array([[0.0, seat_top + 0.09, z]], np.float32)).astype(np.float64)
    for t, s, _ in seat._LEGS:
        pose[0, sk.role(s)] = pose[0, sk.role(t)] + 0.43 * FRONT
    x = abs(float(pose[0, sk.role("left_thigh"), 0]))
    ankles = np.array([[[x, 0.08, ankle_z], [-x, 0.08, ankle_z]]])
    return pose, ankles


def thigh_depth(sk, pose, ankles, scene):
    """Deepest overlap (m) of the thigh capsules (5 cm) of two-bone legs from the hip joints of
    ``pose (1, J, 3)`` to ``ankles (1, 2, 3)`` (knees bent forward) with the scene, sampled
    every 5 mm (not the function's own samples)."""
    lengths = sk.bone_lengths()
    pts = []
    for side, (t, s, a) in enumerate(seat._LEGS):
        hip = pose[0, sk.role(t)]
        ankle = ankles[0, side]
        l1, l2 = float(lengths[sk.role(s)]), float(lengths[sk.role(a)])
        d = np.linalg.norm(ankle - hip)
        u = (ankle - hip) / d
        along = (l1 * l1 - l2 * l2 + d * d) / (2 * d)
        bend = FRONT - (FRONT @ u) * u
        knee = hip + along * u + np.sqrt(l1 * l1 - along * along) * bend / np.linalg.norm(bend)
        pts.append(hip + (knee - hip) * np.linspace(0, 1, 90)[:, None])
    sd, _ = trusted_signed_distance(furniture_of(scene), np.concatenate(pts))
    return float(np.max(CAPSULE_RADII["thigh"] - sd))


def test_a_pelvis_inside_a_high_stools_rim_moves_to_its_front_edge(sk):
    """A 75 cm stool, feet on the floor 30 cm in front: from the seat's middle the thighs,
    bent down toward the feet, pass 7 cm through the seat's front rim. The pelvis moves
    forward to the front edge, still over the seat; the thighs, which cannot run level to
    feet on the floor, then meet the rim by 2 cm at most (the solve's knees do better: see
    the retarget below)."""
    scene = stool_scene(0.75)
    region = scene.support_regions().seats[0]
    assert np.allclose(region.front, FRONT, atol=1e-6)
    pose, ankles = seated(sk, 0.75)
    before = thigh_depth(sk, pose, ankles, scene)
    assert before > 0.06
    s = seat.seat_shifts(sk, pose, ankles, scene, FRONT, region, 0.04)
    assert HALF - 0.03 <= s[0] <= HALF + 1e-9, s
    assert thigh_depth(sk, pose + s[0] * FRONT, ankles, scene) <= min(0.025, 0.35 * before)


def lower_back_depth(sk, pose, scene):
    """Deepest overlap (m) of the lower torso's capsule (pelvis → spine, 8.5 cm) of ``pose (1,
    J, 3)`` with the scene, sampled every 5 mm (not the function's own samples)."""
    cs = capsule_samples(sk, 0.005)
    keep = np.isin([cs.segments[b] for b in cs.bone], ["pelvis"])
    sd, _ = trusted_signed_distance(furniture_of(scene), cs.points(pose)[0][keep])
    return float(np.max(cs.radius[keep] - sd))


def test_a_lower_back_under_a_counters_edge_moves_the_pelvis_back(sk):
    """A seat tucked under a counter whose top (0.56-0.60 m) runs from 6 cm in front of the
    pelvis, at the lower back's height: the lower torso is 2.5 cm into its edge. The pelvis
    moves back on the seat until it clears it, the thighs (level, just under the counter)
    still clear."""
    scene = stool_scene(0.45, counter=(0.56, 0.06))
    region = scene.support_regions().seats[0]
    assert np.allclose(region.front, FRONT, atol=1e-6)
    pose, ankles = seated(sk, 0.45, ankle_z=0.45)
    assert lower_back_depth(sk, pose, scene) > 0.02
    assert thigh_depth(sk, pose, ankles, scene) <= 0.01
    s = seat.seat_shifts(sk, pose, ankles, scene, FRONT, region, 0.04)
    assert -HALF - 1e-9 <= s[0] <= -0.015, s
    assert lower_back_depth(sk, pose + s[0] * FRONT, scene) <= 0.01
    assert thigh_depth(sk, pose + s[0] * FRONT, ankles, scene) <= 0.01


def test_a_body_that_fits_stays(sk):
    """A 45 cm seat: the thighs run level to the knees, nothing to free, nothing moves."""
    scene = stool_scene(0.45)
    region = scene.support_regions().seats[0]
    pose, ankles = seated(sk, 0.45, ankle_z=0.45)
    assert thigh_depth(sk, pose, ankles, scene) <= 0.01
    assert np.all(seat.seat_shifts(sk, pose, ankles, scene, FRONT, region, 0.04) == 0.0)


def _thigh_overlap(sk, positions, scene):
    """Per frame ``(F,)``, the deepest overlap (m) of the thigh capsules with the stool, from
    the metric's capsule samples (every 2 cm), not the seat room's."""
    cs = capsule_samples(sk)
    thigh = np.array([cs.segments[b] == "thigh" for b in cs.bone])
    pts = cs.points(positions)[:, thigh]
    sd, _ = trusted_signed_distance(furniture_of(scene), pts.reshape(-1, 3))
    return np.max(cs.radius[thigh] - sd.reshape(pts.shape[:2]), axis=1)


def test_typing_on_a_high_stool_sits_with_the_thighs_over_the_rim(sk):
    """A typing clip from the office chair to a 75 cm stool at a 1.05 m table: the transferred
    pelvis sits back on the stool, and without the seat room the thighs, bent down to the
    feet on the floor, pass through the stool's front rim. With it (the default) the seated
    pelvis comes to the stool's front edge: the thighs clear the rim within the penetration
    goal's 1 cm on every seated frame, and the pelvis still sits on the stool. (The seat
    room is off by default: it costs goals elsewhere on the eval, see RetargetOptions.)"""
    from manipret.scene.scene import bundled_scene
    from manipret.scene.workplace import workplace_of
    from manipret.synth.poses import synthesize_clip

    source = bundled_scene("office")
    motion, _ = synthesize_clip(["typing"], workplace_of(source), frames=24, seed=1)
    target = stool_scene(0.75)
    runs = {}
    for on in (False, True):
        opt = manipret.RetargetOptions(seat_room=on)
        res = manipret.retarget(motion, source, target, options=opt)
        pelvis = [c for c in res.contacts if c.kind == "support" and c.joint == "pelvis"]
        runs[on] = (_thigh_overlap(sk, res.motion.positions(), target), pelvis)
    (off, _), (on, pelvis) = runs[False], runs[True]
    assert off.max() > 0.02, off.max()
    assert on.max() <= 0.01, on.max()
    assert pelvis and all(c.status == "kept" for c in pelvis)
    assert max(c.error for c in pelvis) <= 0.01
