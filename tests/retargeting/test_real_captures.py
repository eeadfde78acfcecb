"""Retargeting the real CMU captures (issue 10): rig invariants, seat-only and furniture-free
source scenes, a walk that stays a walk. The captures live in ../shared/data/mocap (never
committed); the tests say so and skip when they are absent."""

from pathlib import Path

import manipret
import numpy as np
import pytest
from manipret.body.rotations import quat_conjugate, quat_multiply
from manipret.io.bvh import load_bvh
from manipret.retargeting.options import RetargetOptions
from manipret.scene.scene import Scene, bundled_scene

MOCAP = Path(__file__).resolve().parents[2].parent.parent / "shared" / "data" / "mocap"
EVAL = Path(manipret.__file__).parent / "data" / "scenes" / "eval"
CMU_SCALE = 0.056444


def _capture(name: str) -> manipret.Motion:
    path = MOCAP / name
    if not path.is_file():
        path = Path("/work/shared/data/mocap") / name
    if not path.is_file():
        pytest.skip(f"the shared CMU capture {name} is not there (it is never committed)")
    return load_bvh(path, CMU_SCALE)


def _angle(a, b):
    d = quat_multiply(quat_conjugate(np.asarray(a, np.float64)), np.asarray(b, np.float64))
    return 2.0 * np.arccos(np.clip(np.abs(d[..., 3]), 0.0, 1.0))


@pytest.fixture(scope="module")
def sit_75_18():
    motion = _capture("75_18.bvh")
    source = Scene.from_file(EVAL / "source_75_18.json")
    return motion, source, manipret.retarget(motion, source, bundled_scene("office"))


def test_a_seat_only_source_scene_takes_the_support_branch(sit_75_18):
    # The source has a seat and no desk: no error, nothing manipulating, the character sits.
    motion, _, res = sit_75_18
    assert not res.labels.any()
    assert res.report.sitting_kept_ratio >= 0.95
    assert res.report.contact_error_support_max <= 0.01


def test_a_pelvis_whose_nearest_point_is_the_backrest_sits_on_the_cushion(sit_75_18):
    """The office chair is one mesh: for 75_18's seated pelvis its nearest point is the
    backrest, and keeping the source's distance to it held the pelvis 9 cm above the cushion
    (sits on 3 % of the source's seated frames). Over the seat region, as far above the
    cushion's surface as the source pelvis is above its stool, and as far from the whole
    chair as the source pelvis is from its stool (the support contact's measure), it sits on
    every seated frame; the kept frames' pelvis is at that distance from the chair within
    1 mm on most frames, 5 mm on all (the mean plane of the seat region is not the cushion:
    measured from it, the pelvis was 1.7 cm low on the reclined armchair of the eval)."""
    from manipret.retargeting.parts import region_mesh

    motion, source, res = sit_75_18
    assert res.report.sitting_kept_ratio >= 0.95
    target = bundled_scene("office")
    rs, rt = source.support_regions().seats[0], target.support_regions().seats[0]
    pj = motion.skeleton.role("pelvis")
    seated = [c.frame for c in res.contacts if c.joint == "pelvis" and c.status == "kept"]
    assert len(seated) >= 20
    src = motion.positions()[seated, pj].astype(np.float32)
    out = res.motion.positions()[seated, pj].astype(np.float32)
    src_h = region_mesh(source, rs).closest_points(src).distance
    out_h = region_mesh(target, rt).closest_points(out).distance
    src_d = source.parts[rs.part].closest_points(src).distance
    out_d = target.parts[rt.part].closest_points(out).distance
    err_h, err_d = np.abs(out_h - src_h), np.abs(out_d - src_d)
    assert np.median(err_d) < 1e-3 and err_d.max() < 5e-3, err_d
    assert np.median(err_h) < 1e-3, err_h


def test_joints_without_a_role_keep_the_input_rotations(sit_75_18):
    # CMU's LHipJoint/RHipJoint never rotate in the data; the old solve turned them by up to
    # 145 degrees. Joints without a role that the input never rotates keep it exactly.
    motion, source, res = sit_75_18
    sk = motion.skeleton
    # So do the clavicles, which the input holds at the identity and no target acts on.
    assert res.report.unrotated_max_angle <= 1e-3, res.report.unrotated_worst
    for name in ("LHipJoint", "RHipJoint", "LeftShoulder", "RightShoulder"):
        j = sk.index(name)
        np.testing.assert_array_equal(res.motion.rotations[:, j], motion.rotations[:, j], name)
    # So the hip-to-hip distance stays the input's (constant 14.3 cm).
    lh, rh = sk.index("LeftUpLeg"), sk.index("RightUpLeg")
    src = np.linalg.norm(motion.positions()[:, lh] - motion.positions()[:, rh], axis=-1)
    out = np.linalg.norm(res.motion.positions()[:, lh] - res.motion.positions()[:, rh], axis=-1)
    np.testing.assert_allclose(out, src, atol=1e-4)
    old = manipret.retarget(
        motion, source, bundled_scene("office"), options=RetargetOptions(keep_unassigned=False)
    )
    j = sk.index("LHipJoint")
    assert _angle(motion.rotations[:, j], old.motion.rotations[:, j]).max() > 0.1


def test_a_walk_past_a_desk_stays_a_walk():
    # No furniture interaction: heading, root path and feet are the input's (the old pipeline
    # turned the body 90-180 degrees while the root path stayed: a crab-walk).
    motion = _capture("cmu_12_01_walk.bvh")
    source = Scene.from_file(EVAL / "source_12_01_walk_desk.json")
    res = manipret.retarget(motion, source, bundled_scene("office"))
    rep = res.report
    assert rep.interaction is False
    assert rep.mean_joint_change <= 0.02
    assert rep.root_path_max <= 0.05 and rep.heading_max <= np.radians(10)
    assert rep.joint_jump_ratio <= 1.5


def test_a_25cm_seat_counts_as_a_seat():
    motion = _capture("75_17.bvh")
    source = Scene.from_file(EVAL / "source_75_17.json")
    assert source.support_regions().seats
    res = manipret.retarget(motion[:40], source, bundled_scene("office"))
    assert any(c.kind == "support" and c.joint == "pelvis" for c in res.contacts)
