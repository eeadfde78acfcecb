"""The honest metrics on hand-built cases whose answer is known: a capsule 3 cm into a box,
a bone through a board, a pop of 0.5 m, a walk that must stay a walk, an unrotated joint that
gets rotated, a contact 2 cm off the surface, a sitter who stands up."""

from dataclasses import dataclass
from pathlib import Path

import manipret
import numpy as np
import pytest
import trimesh
from manipret.body.capsules import CAPSULE_RADII, body_capsules, bone_segments, capsule_samples
from manipret.body.rotations import quat_from_axis_angle
from manipret.report import fidelity, volume
from manipret.report import metrics as M
from manipret.report.contacts import measure_contacts
from manipret.scene.scene import Part, Scene
from testkit import box_mesh


@pytest.fixture(scope="module")
def sk():
    return manipret.Skeleton.default(1.75)


def box(name, role, lo, hi):
    return Part(name, role, box_mesh(lo, hi))


def pose(sk, frames=1, root=(0.0, 1.0, 0.0), rot=None):
    rot = sk.rest_rotations(frames) if rot is None else rot
    return manipret.Motion(sk, rot, np.tile(np.asarray(root, np.float32), (frames, 1)), 30.0)


@dataclass
class Rec:
    frame: int
    joint: str
    source_part: str
    part: str | None
    kind: str
    status: str = "kept"


# ----------------------------------------------------------------------------- capsules


def test_capsule_radii_follow_roles_and_stature(sk):
    bones, radii = body_capsules(sk)
    names = [f"{sk.names[p]}>{sk.names[c]}" for p, c in bones]
    assert radii[names.index("LeftForeArm>LeftHand")] == pytest.approx(CAPSULE_RADII["forearm"])
    assert radii[names.index("Hips>LeftUpLeg")] == pytest.approx(CAPSULE_RADII["hip"])
    assert radii[names.index("Spine1>Spine2")] == pytest.approx(CAPSULE_RADII["spine"])  # no role
    small = manipret.Skeleton.default(1.4)
    assert body_capsules(small)[1][0] == pytest.approx(radii[0] * 1.4 / 1.75, rel=1e-5)
    cs = capsule_samples(sk)
    length = sk.bone_lengths()[bones[:, 1]]
    for b in range(len(bones)):  # both ends, at most 2 cm apart
        t = np.sort(cs.t[cs.bone == b])
        assert t[0] == 0.0 and t[-1] == 1.0 and np.diff(t).max() * length[b] <= 0.02 + 1e-9


def _mocap(name):
    for d in Path(__file__).resolve().parents:
        f = d / "shared" / "data" / "mocap" / name
        if f.exists():
            return f
    pytest.skip(
        f"the shared CMU mocap file {name} is not there (../shared/data/mocap; never committed)"
    )


def test_cmu_joints_without_role_get_their_segment():
    skel = manipret.load_bvh(_mocap("75_17.bvh"), scale=0.056444).skeleton
    bones, seg = bone_segments(skel)
    got = {f"{skel.names[p]}>{skel.names[c]}": s for (p, c), s in zip(bones, seg, strict=True)}
    assert got["LHipJoint>LeftUpLeg"] == "hip"  # the pelvis girdle, not "default"
    assert got["LowerBack>Spine"] == "pelvis" and got["Neck1>Head"] == "neck"
    assert got["LeftFingerBase>LeftHandIndex1"] == "hand"
    assert got["LeftHandIndex1>LeftHandIndex1_End"] == "hand" and got["LThumb>LThumb_End"] == "hand"
    assert "default" not in seg


# ----------------------------------------------------------------------------- volume


def forearmbox_mesh(sk, depth, motion):
    """A box under the left forearm whose top is ``depth`` inside the forearm capsule."""
    p = motion.positions()[0]
    e, w = p[sk.index("LeftForeArm")], p[sk.index("LeftHand")]
    r = CAPSULE_RADII["forearm"]
    top = e[1] - r + depth
    return box("box", "task", [e[0] + 0.06, top - 0.2, -0.1], [w[0] - 0.06, top, 0.1])


def test_a_capsule_3cm_into_abox_mesh(sk):
    m = pose(sk)
    scene = Scene([forearmbox_mesh(sk, 0.03, m)], floor=0.0)
    pen = volume.capsule_penetration(sk, m.positions(), scene)
    assert pen.max_depth == pytest.approx(0.03, abs=2e-4)
    assert pen.worst_bone == "LeftForeArm>LeftHand" and pen.worst_part == "box"
    assert pen.frames == 1 and pen.per_bone == {"LeftForeArm>LeftHand": 1}
    clear = Scene([forearmbox_mesh(sk, -0.005, m)], floor=0.0)  # 5 mm below the capsule
    assert volume.capsule_penetration(sk, m.positions(), clear).max_depth == 0.0
    # The bone axis stays above the box: no crossing.
    assert volume.bone_crossings(sk, m.positions(), scene).frames == 0


def test_an_open_mesh_under_a_desk_top_is_not_inside(sk):
    # A single downward-facing... an open top: only its upper face, normal +Y. A body point
    # below it is "behind" the face but not inside anything.
    v = np.array([[-1, 1.0, -1], [1, 1.0, -1], [1, 1.0, 1], [-1, 1.0, 1]], float)
    top = Part("top", "task", v, np.array([[0, 2, 1], [0, 3, 2]]))
    scene = Scene([top], floor=None)
    m = pose(sk, root=(0.0, 0.2, 0.0))  # whole body under the sheet (head end at ~1.0)
    p = m.positions()
    p = p - [0, p[0, :, 1].max() - 0.5, 0]  # top of the head 50 cm below the sheet
    assert volume.capsule_penetration(sk, p, scene).max_depth == 0.0


def test_a_bone_through_a_board(sk):
    m = pose(sk)
    p = m.positions()[0]
    knee, ankle = p[sk.index("LeftLeg")], p[sk.index("LeftFoot")]
    y = 0.5 * (knee[1] + ankle[1])
    board = box(
        "board", "task", [knee[0] - 0.05, y - 0.001, -0.05], [knee[0] + 0.05, y + 0.001, 0.05]
    )
    scene = Scene([board], floor=0.0)
    cr = volume.bone_crossings(sk, m.positions(), scene)
    assert cr.frames == 1 and cr.per_bone == {"LeftLeg>LeftFoot": 1} and cr.parts == {"board": 1}
    rep = M.QualityReport.compute(
        m, source=m, source_scene=Scene([], floor=0.0), target_scene=scene
    )
    assert rep.goals()["no_bone_through_furniture"]["passed"] is False
    away = Scene([box("board", "task", [2, y - 0.001, 2], [2.1, y + 0.001, 2.1])], floor=0.0)
    assert volume.bone_crossings(sk, m.positions(), away).frames == 0


def test_a_hand_through_the_floor_counts_a_toe_on_it_does_not(sk):
    m = pose(sk)
    p = m.positions()
    floor = float(p[0, sk.index("LeftToeBase"), 1])  # the toe axis exactly on the floor
    scene = Scene([], floor=floor)
    assert volume.capsule_penetration(sk, p, scene).max_depth == pytest.approx(0.0, abs=1e-6)
    low = p.copy()
    low[0, sk.index("LeftHandEnd"), 1] = floor - 0.02  # the hand bone dips 2 cm under
    pen = volume.capsule_penetration(sk, low, scene)
    assert pen.worst_part == "floor" and pen.max_depth == pytest.approx(
        0.02 + CAPSULE_RADII["hand"], abs=1e-4
    )


# ----------------------------------------------------------------------------- fidelity


def moving(sk, frames=30, speed=0.3, fps=30.0):
    root = np.zeros((frames, 3), np.float32)
    root[:, 1] = 1.0
    root[:, 2] = np.arange(frames) * speed / fps
    return manipret.Motion(sk, sk.rest_rotations(frames), root, fps)


def test_a_pop_of_half_a_metre(sk):
    src = moving(sk)
    root = src.root_positions.copy()
    root[15:, 0] += 0.5  # everything jumps 0.5 m sideways at frame 15
    out = manipret.Motion(sk, src.rotations, root, 30.0)
    jj = fidelity.joint_jumps(sk, out.positions(), src.positions(), 30.0)
    assert jj.max == pytest.approx(np.hypot(0.5, 0.01), abs=1e-5)
    assert jj.source_max == pytest.approx(0.01, abs=1e-6) and jj.worst_frame == 15
    assert jj.ratio == pytest.approx(np.hypot(0.5, 0.01) / 0.01, rel=1e-4)
    rep = M.QualityReport.compute(out, source=src)
    g = rep.goals()
    assert g["joint_jump"]["passed"] is False and g["jerk"]["passed"] is False
    same = M.QualityReport.compute(src, source=src).goals()
    assert same["joint_jump"]["passed"] and same["jerk"]["passed"]


def test_a_walk_must_stay_a_walk(sk):
    src = moving(sk, 40, speed=1.2)
    desk = box("desk", "task", [2.0, 0.0, -0.4], [3.0, 0.72, 0.4])  # far from the path
    scene = Scene([desk], floor=0.0)
    assert fidelity.no_interaction(sk, src.positions(), scene)
    ok = M.QualityReport.compute(src, source=src, source_scene=scene, target_scene=scene)
    assert ok.interaction is False and ok.passed, ok.failed()
    # Crab walk: the body turned 90° about the vertical, the root path unchanged.
    rot = src.rotations.copy()
    rot[:, 0] = quat_from_axis_angle([0, 1, 0], np.pi / 2)
    crab = manipret.Motion(sk, rot, src.root_positions, 30.0)
    g = M.QualityReport.compute(crab, source=src, source_scene=scene, target_scene=scene).goals()
    assert g["no_interaction_heading"]["value"] == pytest.approx(np.pi / 2, abs=1e-4)
    assert g["no_interaction_heading"]["passed"] is False
    assert g["no_interaction_root_path"]["passed"] is True
    # Moonwalk: the legs as before, the root stays put.
    root = src.root_positions.copy()
    root[:, 2] = 0.0
    still = manipret.Motion(sk, src.rotations, root, 30.0)
    g = M.QualityReport.compute(still, source=src, source_scene=scene, target_scene=scene).goals()
    assert g["no_interaction_root_path"]["value"] == pytest.approx(1.2 * 39 / 30, abs=1e-5)
    assert not g["no_interaction_root_path"]["passed"]
    assert not g["no_interaction_joint_change"]["passed"]


def test_an_unrotated_joint_that_gets_rotated(sk):
    src = moving(sk, 10)
    rot = src.rotations.copy()
    rot[4, sk.index("LeftShoulder")] = quat_from_axis_angle([0, 0, 1], 0.2)
    out = manipret.Motion(sk, rot, src.root_positions, 30.0)
    ri = fidelity.rig_invariants(sk, src.rotations, sk, out.rotations)
    assert "LeftShoulder" in ri.unrotated and "Hips" not in ri.unrotated
    assert ri.unrotated_max_angle == pytest.approx(0.2, abs=1e-5)
    assert ri.unrotated_worst == "LeftShoulder" and ri.offset_error == 0.0
    g = M.QualityReport.compute(out, source=src).goals()
    assert g["unrotated_joints"]["passed"] is False and g["rest_offsets"]["passed"] is True
    # A joint the input does rotate may be rotated.
    src_rot = src.rotations.copy()
    src_rot[:, sk.index("LeftShoulder")] = quat_from_axis_angle([0, 0, 1], 0.1)
    src2 = manipret.Motion(sk, src_rot, src.root_positions, 30.0)
    assert "LeftShoulder" not in fidelity.rig_invariants(sk, src2.rotations, sk, rot).unrotated
    longer = manipret.Skeleton(sk.names, sk.parents, sk.offsets * 1.01, sk.lower, sk.upper)
    assert fidelity.rig_invariants(sk, src.rotations, longer, rot).offset_error > 1e-4


# ----------------------------------------------------------------------------- contacts


def hand_on_desk(sk, gap, top=0.75, frames=3):
    """A rest pose whose left wrist is ``gap`` above a desk top at ``top``; the desk box."""
    m = pose(sk, frames)
    p = m.positions()[0]
    w = p[sk.role("left_hand")]
    root = m.root_positions + [0.0, top + gap - w[1], 0.0]
    m = manipret.Motion(sk, m.rotations, root, 30.0)
    w = m.positions()[0, sk.role("left_hand")]
    desk = box("desk", "task", [w[0] - 0.3, top - 0.04, -0.3], [w[0] + 0.3, top, 0.3])
    return m, Scene([desk], floor=0.0)


def test_a_contact_2cm_off_the_surface(sk):
    src, s_scene = hand_on_desk(sk, 0.04)
    out, t_scene = hand_on_desk(sk, 0.06)
    recs = [Rec(f, "left_hand", "desk", "desk", "manipulation") for f in range(3)]
    ce = measure_contacts(sk, src.positions(), out.positions(), s_scene, t_scene, recs)
    assert ce.max == pytest.approx(0.02, abs=1e-4) and ce.columns == ["left_hand"]
    r = M.QualityReport.compute(out, source=src, source_scene=s_scene, target_scene=t_scene,
                                contacts=recs)  # fmt: skip
    assert r.contact_error_manipulation_max == pytest.approx(0.02, abs=1e-4)
    assert r.goals()["kept_manipulation_contacts"]["passed"] is False
    exact, _ = hand_on_desk(sk, 0.04)
    r = M.QualityReport.compute(exact, source=src, source_scene=s_scene, target_scene=t_scene,
                                contacts=recs)  # fmt: skip
    assert (
        r.contact_error_manipulation_max < 1e-4
        and r.goals()["kept_manipulation_contacts"]["passed"]
    )
    # Sacrificed contacts are not graded.
    given_up = [Rec(f, "left_hand", "desk", "desk", "manipulation", "sacrificed") for f in range(3)]
    assert np.isnan(
        measure_contacts(sk, src.positions(), out.positions(), s_scene, t_scene, given_up).max
    )


def test_a_hand_under_the_board_is_on_the_wrong_side(sk):
    src, scene = hand_on_desk(sk, 0.04)
    under, _ = hand_on_desk(sk, -0.08)  # wrist 8 cm below the top: 4 cm under the 4 cm board
    recs = [Rec(0, "left_hand", "desk", "desk", "manipulation")]
    ce = measure_contacts(sk, src.positions()[:1], under.positions()[:1], scene, scene, recs)
    assert ce.wrong_side[0, 0]
    assert ce.max == pytest.approx(0.08, abs=1e-3)  # 4 cm under + 4 cm it should be above


def test_a_source_inside_its_desk_counts_as_touching_it(sk):
    src, scene = hand_on_desk(sk, -0.01)  # the source wrist 1 cm inside the desk top
    above, _ = hand_on_desk(sk, 0.01)
    recs = [Rec(0, "left_hand", "desk", "desk", "manipulation")]
    ce = measure_contacts(sk, src.positions()[:1], above.positions()[:1], scene, scene, recs)
    assert ce.max == pytest.approx(0.01, abs=1e-3) and not ce.wrong_side.any()
    on, _ = hand_on_desk(sk, 0.0)
    assert (
        measure_contacts(sk, src.positions()[:1], on.positions()[:1], scene, scene, recs).max < 1e-3
    )


# ----------------------------------------------------------------------------- sitting


def test_a_sitter_must_sit_where_there_is_a_seat(sk):
    m = pose(sk, 4, root=(0.0, 0.54, 0.0))
    p = m.positions()[0]
    pel = p[sk.role("pelvis")]
    seat_top = float(pel[1]) - 0.09  # 0.45 m: a seat (0.3–0.9 m above the floor)
    chair = box("chair", "support", [pel[0] - 0.22, 0.0, pel[2] - 0.2],
                [pel[0] + 0.22, seat_top, pel[2] + 0.2])  # fmt: skip
    scene = Scene([chair], floor=0.0)
    assert fidelity.sitting_frames(sk, m.positions(), scene).all()
    up = manipret.Motion(sk, m.rotations, m.root_positions + [0, 0.5, 0], 30.0)
    assert not fidelity.sitting_frames(sk, up.positions(), scene).any()
    r = M.QualityReport.compute(up, source=m, source_scene=scene, target_scene=scene)
    assert r.sitting_kept_ratio == 0.0 and r.goals()["sits_where_source_sits"]["passed"] is False
    r = M.QualityReport.compute(m, source=m, source_scene=scene, target_scene=scene)
    assert r.goals()["sits_where_source_sits"]["passed"] is True
    low = pose(sk, 4, root=(0.0, 0.335, 0.0))  # a 25 cm seat (CMU 75_17) is a seat too
    stool = box(
        "stool", "support", [pel[0] - 0.2, 0.0, pel[2] - 0.2], [pel[0] + 0.2, 0.245, pel[2] + 0.2]
    )
    assert fidelity.sitting_frames(sk, low.positions(), Scene([stool], floor=0.0)).all()
    bare = Scene([], floor=0.0)  # no seat in the target: n/a
    r = M.QualityReport.compute(up, source=m, source_scene=scene, target_scene=bare)
    assert r.goals()["sits_where_source_sits"]["passed"] is None


def _sheet(name, y, half, normal_up):
    """A single-sided square sheet at height ``y`` (m), its face normal up or down."""
    v = np.array([[-half, y, -half], [half, y, -half], [half, y, half], [-half, y, half]])
    f = np.array([[0, 2, 1], [0, 3, 2]]) if normal_up else np.array([[0, 1, 2], [0, 2, 3]])
    return Part(name, "support", v, f)


def test_a_point_above_a_flipped_cushion_sheet_is_outside():
    # An open seat mesh whose top sheet faces down (as on the bar stool of the eval's tilted
    # table scene): the face normal says "behind", and two of the three parity rays cross the
    # sheet once. A point 3.6 cm above the sheet sees out upward and sideways: outside.
    seat = _sheet("seat", 0.744, 0.2, normal_up=False)
    scene = Scene([seat], floor=None)
    p = np.array([[0.0, 0.78, 0.0]], np.float32)
    raw = np.asarray(scene.closest_points(p).signed_distance)
    assert raw[0] < 0.0 and volume._inside_by_parity(scene, p, np.array([0]))[0]
    sd, _ = volume.trusted_signed_distance(scene, p)
    assert sd[0] == pytest.approx(0.036, abs=1e-4)


def test_a_point_inside_an_open_bottomed_base_stays_inside():
    # An upholstered base with no bottom face (as the club armchair's): rays down leave
    # through the floor, rays up and sideways all cross it, so the point is inside.
    m = trimesh.creation.box(extents=[0.6, 0.4, 0.6])
    m.apply_translation([0.0, 0.2, 0.0])
    keep = m.face_normals[:, 1] > -0.5  # drop the two bottom triangles
    base = Part("base", "support", m.vertices, m.faces[keep])
    scene = Scene([base], floor=None)
    p = np.array([[0.0, 0.2, 0.0]], np.float32)
    sd, _ = volume.trusted_signed_distance(scene, p)
    assert sd[0] == pytest.approx(-0.2, abs=1e-4)
