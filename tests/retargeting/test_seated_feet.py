"""A seated body's feet within its legs' reach (retargeting.feet): a seat too high for the
feet on the floor keeps the pelvis on it and lets the unreachable feet hang (sacrificed), on
hand-built cases whose answers are known."""

import manipret
import numpy as np
import pytest
import trimesh
from manipret.retargeting.feet import LEG_REACH, leg_reach, reachable_ankle
from manipret.retargeting.pipeline import retarget
from manipret.scene.scene import Part, Scene, bundled_scene
from manipret.scene.workplace import workplace_of
from manipret.synth.poses import synthesize_clip
from testkit import box_mesh


def test_an_ankle_in_reach_stays_and_one_out_of_reach_comes_to_the_hips():
    hips = np.array([[0.0, 0.8, 0.0], [0.05, 0.8, 0.02]])
    near = np.array([0.1, 0.09, 0.2])
    p, ok = reachable_ankle(near, hips, 0.8)
    assert np.allclose(p, near) and ok.all()
    far = np.array([0.0, 0.09, 0.6])  # 0.92 m from the first hip
    p, ok = reachable_ankle(far, hips, 0.8)
    assert ok.all() and p[1] == pytest.approx(0.09)
    assert np.linalg.norm(hips - p, axis=1).max() <= 0.8 + 1e-6
    # It comes straight toward the hips (the discs' nearest point), not anywhere in reach.
    assert abs(p[0]) < 0.05 and 0.3 < p[2] < 0.6


def test_a_hip_higher_than_the_leg_is_long_reaches_no_floor_point():
    p, ok = reachable_ankle(np.array([0.0, 0.0, 0.3]), np.array([[0.0, 0.9, 0.0]]), 0.8)
    assert not ok.any() and p[1] == 0.0


def test_leg_reach_is_the_thigh_and_shin_length():
    sk = manipret.Skeleton.default(1.75)
    lengths = sk.bone_lengths()
    for side, (knee, ankle) in enumerate(
        (("left_shin", "left_foot"), ("right_shin", "right_foot"))
    ):
        expect = lengths[sk.role(knee)] + lengths[sk.role(ankle)]
        assert leg_reach(sk)[side] == pytest.approx(expect)
    assert 0.9 < LEG_REACH <= 1.0


def tall_stool_scene(seat_top: float) -> Scene:
    """A table (top at 1.05 m) and, in front of it, a stool: a 36 cm seat slab with its top at
    ``seat_top`` on a thin post (no footrest)."""
    table = box_mesh([-0.6, 1.01, -0.35], [0.6, 1.05, 0.35])
    legs = [box_mesh([x - 0.03, 0.0, z - 0.03], [x + 0.03, 1.01, z + 0.03])
            for x in (-0.55, 0.55) for z in (-0.3, 0.3)]  # fmt: skip
    seat = box_mesh([-0.18, seat_top - 0.04, -0.93], [0.18, seat_top, -0.57])
    post = box_mesh([-0.025, 0.0, -0.775], [0.025, seat_top - 0.04, -0.725])
    return Scene(
        [
            Part("table", "task", trimesh.util.concatenate([table, *legs])),
            Part("stool", "support", trimesh.util.concatenate([seat, post])),
        ],
        floor=0.0,
    )


@pytest.fixture(scope="module")
def leaning(request):
    source = bundled_scene("office")
    motion, _ = synthesize_clip(["leaning_back"], workplace_of(source), frames=30, seed=4)
    return motion, source


def test_a_seat_too_high_for_the_feet_holds_the_pelvis_and_the_feet_hang(leaning):
    """Office chair → a stool whose seat top is at 0.88 m: a 1.75 m body's hips sit about
    0.93 m up, the ankles' floor height 0.85 m under them: the 0.86 m legs reach the floor only
    straight down, inside the stool's post. Before, the pinned feet won and
    pulled the seated pelvis into the seat (support error several cm, the pelvis capsule
    through the slab); now the seat carries the body: the pelvis keeps its support contact,
    the feet are sacrificed, hang still (no sliding) and come nowhere near the floor."""
    motion, source = leaning
    target = tall_stool_scene(0.88)
    res = retarget(motion, source, target)
    rep = res.report
    sk = res.motion.skeleton
    pelvis = [c for c in res.contacts if c.kind == "support" and c.joint == "pelvis"]
    assert pelvis and all(c.status == "kept" for c in pelvis)
    assert max(c.error for c in pelvis) <= 0.01
    feet = [c for c in res.contacts if c.kind == "support" and c.joint.endswith("_foot")]
    assert feet and all(c.status == "sacrificed" for c in feet)
    assert rep.foot_sliding_ratio <= 0.05
    pos = res.motion.positions()
    ankles = pos[:, [sk.role("left_foot"), sk.role("right_foot")]]
    assert ankles[..., 1].min() > 0.1  # hanging, not stretched down to the floor
    # The pelvis is not pulled into the seat: its capsule (8.5 cm) stays on the slab.
    assert pos[:, 0, 1].min() > 0.88 + 0.085 - 0.01


def test_a_seat_the_feet_reach_keeps_them_on_the_floor(leaning):
    """The same clip to a 0.62 m seat: the feet reach the floor, they stay kept supports."""
    motion, source = leaning
    res = retarget(motion, source, tall_stool_scene(0.62))
    feet = [c for c in res.contacts if c.kind == "support" and c.joint.endswith("_foot")]
    assert feet and all(c.status == "kept" for c in feet)
    assert max(c.error for c in feet) <= 0.01


def test_a_projection_that_wanders_off_the_solved_pose_is_projected_again_without_the_trunk():
    """_unstray: frame 1 of the projection bends the trunk 90° (the head moves ~0.5 m) to meet
    a back target; it is projected again from the solved pose onto its feet and pelvis only,
    so it stays near the solve and its feet are exact. Frame 0, which did not wander, keeps
    the projection's pose untouched."""
    from manipret.ik.solve import IkOptions
    from manipret.retargeting import projection as S

    sk = manipret.Skeleton.default(1.75)
    rot = sk.rest_rotations(2).astype(np.float32)
    root = np.tile(np.array([0.0, 0.95, 0.0], np.float32), (2, 1))
    st = (rot, root)
    pos = sk.forward(rot, root)
    feet = [sk.roles[r] for r in ("left_foot", "right_foot")]
    spine = sk.roles["spine"]
    bent = rot.copy()
    half = np.sqrt(0.5)
    bent[1, sk.index(spine)] = [half, 0.0, 0.0, half]  # 90° about x (x, y, z, w)
    wander = (bent, root.copy())
    assert np.linalg.norm(sk.forward(*wander) - pos, axis=-1).max() > 0.3
    targets = [{f: pos[i, sk.index(f)].astype(np.float64) for f in feet} for i in range(2)]
    for i in range(2):
        targets[i][spine] = pos[i, sk.index(spine)] + np.array([0.0, 0.0, -0.3])
    reach = [frozenset(feet), frozenset([*feet, spine])]
    out = S._unstray(sk, targets, reach, st, wander, IkOptions())
    assert np.array_equal(out[0][0], wander[0][0]) and np.array_equal(out[1][0], root[0])
    got = sk.forward(*out)
    assert np.linalg.norm(got[1] - pos[1], axis=-1).max() < S.PROJECTION_STRAY
    for f in feet:
        assert np.linalg.norm(got[1, sk.index(f)] - targets[1][f]) < 1e-3
