"""Hip room (retargeting.hip_room): a capture that lands on its seat leaning forward has its
pelvis pitched forward and its hip joints in the seat; the reference pelvis is tilted back
about the pelvis joint until the hip joints clear the seat by the thigh capsule's radius,
the trunk and legs keeping their world orientation. Measured on CMU 75_17 (skipped when the
shared captures are absent) with the metric's own capsules."""

from pathlib import Path

import manipret
import numpy as np
import pytest
from manipret.body.capsules import CAPSULE_RADII, capsule_samples
from manipret.constants import DEFAULT_HEIGHT
from manipret.io.bvh import load_bvh
from manipret.report.volume import _depths, trusted_signed_distance
from manipret.retargeting import hip_room as hr
from manipret.retargeting.legs import seat_parts
from manipret.retargeting.solve import kept_joints
from manipret.scene.scene import Scene

MOCAP = Path("/work/shared/data/mocap")
EVAL = Path(manipret.__file__).parent / "data" / "scenes" / "eval"
#: 75_17's landing and rising frames (after the calibration frame is dropped), where its own
#: thighs are 2-5 cm inside the seat of its source scene.
LANDING = [22, 23, 24, 25, 26, 61, 62, 63, 64]


def _capture():
    path = MOCAP / "75_17.bvh"
    if not path.is_file():
        pytest.skip("the shared CMU capture 75_17.bvh is not there (it is never committed)")
    return load_bvh(path, 0.056444)[1:]


def _hip_clearance(sk, pos, seats: Scene) -> np.ndarray:
    """(F,) the lower hip joint's signed distance (m) to the seats."""
    hips = [sk.role("left_thigh"), sk.role("right_thigh")]
    sd, _ = trusted_signed_distance(seats, pos[:, hips].reshape(-1, 3))
    return sd.reshape(len(pos), 2).min(axis=1)


def test_a_tilt_lifts_the_hip_joints_and_keeps_the_trunk_and_the_pelvis_joint():
    """75_17's frame 23 in its own seat: the hip joints 1 cm under the seat's top. Tilted
    back by the least angle that clears them (at most MAX_TILT), the pelvis joint stays, the
    spine and legs keep their world orientations and the hips rise by more than 2 cm."""
    motion = _capture()
    sk = motion.skeleton
    seats = seat_parts(Scene.from_file(EVAL / "source_75_17.json"))
    rot = motion.rotations[20:27].astype(np.float64)
    root = motion.root_positions[20:27].astype(np.float64)
    pos, glob = sk.forward(rot, root, with_globals=True)
    clear = (CAPSULE_RADII["thigh"] + hr.HIP_MARGIN) * sk.stature / DEFAULT_HEIGHT
    before = _hip_clearance(sk, pos, seats)
    assert before[3] < 0.0  # frame 23: the hip joints in the seat
    tilt = hr._least_tilt(pos[:, 0], pos[:, [sk.role("left_thigh"), sk.role("right_thigh")]],
                          hr._axis(np.array([0.0, 0.0, 1.0])), seats, clear)  # fmt: skip
    assert tilt[3] < 0.0 and abs(tilt[3]) <= hr.MAX_TILT + 1e-9
    keep = kept_joints(sk, motion.rotations)  # LHipJoint, RHipJoint: never rotated
    assert {"LHipJoint", "RHipJoint"} <= set(keep)
    out = hr.tilted(sk, rot, root, tilt, np.array([0.0, 0.0, 1.0]), keep)
    pos2, glob2 = sk.forward(out, root, with_globals=True)
    assert np.allclose(pos2[:, 0], pos[:, 0], atol=1e-6)
    for name in ("LowerBack", "Spine", "Spine1", "LeftUpLeg", "RightUpLeg"):
        j = sk.index(name)
        dots = np.abs(np.sum(glob2[:, j] * glob[:, j], axis=-1))
        assert np.all(dots > 1 - 1e-5), name
    after = _hip_clearance(sk, pos2, seats)
    assert after[3] > before[3] + 0.02
    assert np.all(after >= np.minimum(before, clear) - 1e-6)


def test_landing_thighs_no_deeper_than_a_centimetre_in_the_club_armchair():
    """75_17 → lb desk + club armchair: on main the left thigh was 2.2 cm into the armchair's
    seat on the landing frame 23 (the deepest overlap of the case); now no thigh is deeper
    than 1 cm on any landing or rising frame, and the support contacts hold."""
    from manipret.report import evaluation as ev

    _capture()
    case = next(c for c in ev.default_cases() if c.name == "75_17_to_lb_desk_club_armchair")
    res = ev.run_case(case, mocap=MOCAP, keep_result=True)
    sk = res.result.motion.skeleton
    pos = res.result.motion.positions()[LANDING]
    target = Scene.from_file(EVAL / "lb_desk_club_armchair.json")
    seat = Scene([p for p in target.parts if p.name == "seat"], floor=None, name="seat")
    cs = capsule_samples(sk)
    depth, _ = _depths(cs, cs.points(np.asarray(pos)), seat, False)
    thighs = {sk.role(r) for r in ("left_thigh", "right_thigh")}
    cols = [i for i, (a, _) in enumerate(cs.bones) if a in thighs]
    worst = float(depth[:, np.isin(cs.bone, cols)].max())
    assert worst <= 0.01, f"thighs {worst * 100:.2f} cm into the seat (2.2 cm on main)"
    assert res.goals["kept_support_contacts"]["passed"]


def test_the_hip_joints_turn_with_the_pelvis_without_kept_joints():
    """A CMU-named rig (tests/data/cmu_names.bvh, committed): the zero-offset LHipJoint /
    RHipJoint between the root and the thighs turn with the pelvis even when no kept joints
    are given (a one-frame clip, ``keep_unassigned`` off), so a tilt lifts the hip joints
    rigidly about the pelvis joint, as ``_least_tilt`` predicts; the spine keeps its world
    orientation."""
    motion = manipret.load_bvh(Path(__file__).parents[1] / "data" / "cmu_names.bvh", 0.056444)
    sk = motion.skeleton
    rot = motion.rotations[:1].astype(np.float64)
    root = motion.root_positions[:1].astype(np.float64)
    pos, glob = sk.forward(rot, root, with_globals=True)
    fwd = np.array([0.0, 0.0, 1.0])
    tilt = np.array([-np.radians(30.0)])
    out = hr.tilted(sk, rot, root, tilt, fwd, keep=())
    new_pos, new_glob = sk.forward(out, root, with_globals=True)
    axis = hr._axis(fwd)
    hips = [sk.role("left_thigh"), sk.role("right_thigh")]
    q = manipret.body.rotations.quat_from_axis_angle(axis[None], tilt)
    expect = pos[0, 0] + manipret.body.rotations.quat_rotate(q, pos[0, hips] - pos[0, 0])
    np.testing.assert_allclose(new_pos[0, hips], expect, atol=1e-5)
    assert np.abs(new_pos[0, hips, 1] - pos[0, hips, 1]).max() > 1e-3  # the hips moved
    np.testing.assert_allclose(new_pos[0, 0], pos[0, 0], atol=1e-9)  # the pelvis joint stays
    spine = sk.role("spine")
    dot = np.abs(np.sum(new_glob[0, spine] * glob[0, spine]))
    assert dot > 1 - 1e-6  # the spine's world orientation is kept
