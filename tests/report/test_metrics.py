"""Quality metrics (manipret.report.metrics) on motions whose answers are known, and atomic writes."""

import json
import math
import os

import manipret
import numpy as np
import pytest
from manipret.body.rotations import quat_from_euler
from manipret.io import atomic as io_util
from manipret.io.atomic import atomic_write
from manipret.report import metrics as M


@pytest.fixture(scope="module")
def sk():
    return manipret.Skeleton.default(1.75)


def still(sk, frames=30, fps=30.0):
    return manipret.Motion(sk, sk.rest_rotations(frames), np.tile(sk.rest_root, (frames, 1)), fps)


def with_euler(sk, frames, joint, xyz):
    """Rest pose with joint's limit-convention Euler angles (x, y, z) set in every frame."""
    rot = sk.rest_rotations(frames)
    rot[:, sk.index(joint)] = quat_from_euler(np.asarray(xyz)[::-1], "ZYX")
    return rot


# ----------------------------------------------------------------------------- skeleton


def test_bone_length_error_is_zero_for_fk_and_sees_a_stretch(sk):
    m = still(sk, 4)
    p = m.positions()
    assert M.bone_length_error(sk, p) < 1e-6
    p = p.copy()
    p[2, sk.role("left_hand")] += [0.02, 0.0, 0.0]  # along the forearm: 2 cm longer
    per_frame = M.bone_length_errors(sk, p)
    assert per_frame.shape == (4,)
    assert per_frame[2] == pytest.approx(0.02, abs=1e-5) and per_frame[[0, 1, 3]].max() < 1e-6
    with pytest.raises(manipret.InputError, match="positions"):
        M.bone_length_error(sk, p[:, :5])


def test_joint_limit_violations_counts_and_measures_the_excess(sk):
    inside = with_euler(sk, 5, "LeftLeg", (2.0, 0.0, 0.0))  # knee limit x ∈ [0, 2.5]
    assert M.joint_limit_violations(sk, inside).count == 0
    bad = with_euler(sk, 5, "LeftLeg", (2.8, 0.0, 0.0))
    bad[:2] = inside[:2]
    lv = M.joint_limit_violations(sk, bad)
    assert lv.count == 3
    assert lv.max_excess == pytest.approx(0.3, abs=1e-5)
    assert lv.worst_joint == "LeftLeg"
    np.testing.assert_array_equal(lv.per_frame, [0, 0, 1, 1, 1])
    with pytest.raises(manipret.InputError, match="rotations"):
        M.joint_limit_violations(sk, bad[..., :3])


# ----------------------------------------------------------------------------- feet


def test_still_feet_are_planted_and_do_not_slide(sk):
    p = still(sk).positions()
    st = M.foot_contacts(p, sk, floor=0.0, fps=30)
    assert st.shape == (30, 2) and st.all()
    fs = M.foot_sliding(p, sk, 0.0, 30)
    assert fs.ratio == 0.0 and fs.mean_slide < 1e-7 and fs.stance_frames == 29


def test_sliding_feet_are_seen_and_the_threshold_scales_with_fps(sk):
    frames = 30
    m = still(sk, frames)
    root = m.root_positions.copy()
    root[:, 0] += 0.02 * np.arange(frames)  # the whole body glides 2 cm/frame along X
    p = sk.forward(m.rotations, root)
    # Height-only stance: the feet touch the floor and move, which is sliding.
    fs = M.foot_sliding(p, sk, 0.0, 30)
    assert fs.ratio == 1.0
    assert fs.mean_slide == pytest.approx(0.02, abs=1e-6)
    # The speed criterion of stance detection rejects 0.6 m/s as a planted foot.
    assert not M.foot_contacts(p, sk, 0.0, 30).any()
    # Stance taken from a still source: the retargeted feet must not move but do.
    src = still(sk, frames).positions()
    assert M.foot_sliding(p, sk, 0.0, 30, stance=M.foot_contacts(src, sk, 0.0, 30)).ratio == 1.0
    # 2 cm/frame at 10 fps is 0.2 m/s, below the 0.3 m/s slide threshold.
    assert M.foot_sliding(p, sk, 0.0, 10).ratio == 0.0
    # Lifted feet are not in stance.
    lifted = p + np.array([0.0, 0.2, 0.0])
    assert M.foot_sliding(lifted, sk, 0.0, 30).stance_frames == 0


def test_half_the_frames_sliding(sk):
    frames = 21
    m = still(sk, frames)
    root = m.root_positions.copy()
    step = np.where(np.arange(frames) % 2 == 1, 0.03, 0.0)  # moves on every other frame
    root[:, 2] += np.cumsum(step)
    p = sk.forward(m.rotations, root)
    assert M.foot_sliding(p, sk, 0.0, 30).ratio == pytest.approx(0.5)


# ----------------------------------------------------------------------------- jerk


def test_jerk_of_polynomials():
    t = np.arange(20) / 30.0
    lin = np.stack([t, 2 * t, 0 * t], -1)[:, None]  # (F, 1, 3)
    cub = np.stack([t**3, 0 * t, 0 * t], -1)[:, None]
    assert M.jerk(lin, 30).shape == (17, 1)
    assert M.mean_jerk(lin, 30) == pytest.approx(0.0, abs=1e-6)
    np.testing.assert_allclose(M.jerk(cub, 30), 6.0, rtol=1e-6)
    assert M.jerk_ratio(2 * cub, cub, 30) == pytest.approx(2.0)
    assert M.jerk_ratio(lin, lin, 30) == 1.0
    assert M.jerk_ratio(cub, lin, 30) == math.inf
    assert math.isnan(M.jerk_ratio(cub[:3], cub[:3], 30))
    with pytest.raises(manipret.InputError):
        M.jerk(cub[..., :2], 30)
    with pytest.raises(manipret.InputError, match="fps"):
        M.jerk(cub, 0)


# ----------------------------------------------------------------------------- penetration


def test_body_points_lie_on_the_bones(sk):
    p = still(sk, 2).positions()
    pts = M.body_points(sk, p, per_bone=3)
    owner = M.body_point_joints(sk, 3)
    bones = int(((sk.parents >= 0) & (sk.bone_lengths() > 0)).sum())
    assert pts.shape == (2, len(sk) + 3 * bones, 3) and owner.shape == (pts.shape[1],)
    np.testing.assert_allclose(pts[:, : len(sk)], p)
    # Every inner point is on the segment parent → child of its owner joint.
    a = p[:, sk.parents[owner[len(sk) :]]]
    b = p[:, owner[len(sk) :]]
    q = pts[:, len(sk) :]
    np.testing.assert_allclose(
        np.linalg.norm(q - a, axis=-1) + np.linalg.norm(b - q, axis=-1),
        np.linalg.norm(b - a, axis=-1),
        atol=1e-5,
    )
    assert M.body_points(sk, p[0], per_bone=1).shape == (len(sk) + bones, 3)


def test_penetration_depth_and_frame_ratio():
    d = np.full((10, 4), 0.05)
    d[3, 1] = -0.0005  # 0.5 mm: below the 1 mm threshold
    d[5, 2] = -0.02
    d[7, 0] = -0.003
    pen = M.penetration(d)
    assert pen.max_depth == pytest.approx(0.02)
    assert pen.frames == 2 and pen.frame_ratio == pytest.approx(0.2)
    np.testing.assert_allclose(pen.depth[[3, 5, 7, 0]], [0.0005, 0.02, 0.003, 0.0])
    assert M.penetration(d, depth=0.0001).frames == 3
    with pytest.raises(manipret.InputError, match="signed_distance"):
        M.penetration(d[0])
    with pytest.raises(manipret.InputError, match="NaN"):
        M.penetration(np.full((2, 2), np.nan))


# ----------------------------------------------------------------------------- contacts


def test_contact_error_only_counts_kept_contacts():
    src = np.array([[0.01, 0.02, 0.0], [0.01, 0.02, 0.0]])
    tgt = np.array([[0.013, 0.5, 0.004], [0.011, 0.02, 0.0]])
    kept = np.array([[True, False, True], [True, True, False]])
    ce = M.contact_error(src, tgt, kept, kinds=["manipulation", "auxiliary", "support"])
    assert np.isnan(ce.errors[0, 1]) and np.isnan(ce.errors[1, 2])
    assert ce.max == pytest.approx(0.004)
    np.testing.assert_allclose(ce.per_contact_max, [0.003, 0.0, 0.004], atol=1e-12)
    np.testing.assert_allclose(ce.per_frame_max, [0.004, 0.001])
    assert ce.by_kind["manipulation"] == pytest.approx({"max": 0.003, "mean": 0.002, "count": 2})
    assert ce.by_kind["support"]["count"] == 1
    none = M.contact_error(src, tgt, np.zeros_like(kept))
    assert math.isnan(none.max) and np.isnan(none.per_frame_max).all()
    with pytest.raises(manipret.InputError, match="same"):
        M.contact_error(src, tgt[:, :2], kept)
    with pytest.raises(manipret.InputError, match="kinds"):
        M.contact_error(src, tgt, kept, kinds=["a", "b"])


# ----------------------------------------------------------------------------- report


def report_for(sk, *, knee=2.0, frames=20):
    m = still(sk, frames)
    m = manipret.Motion(sk, with_euler(sk, frames, "LeftLeg", (knee, 0, 0)), m.root_positions, 30)
    src = manipret.Motion(sk, m.rotations, m.root_positions, 30)
    floor = manipret.Scene([], floor=float(m.positions()[..., 1].min()) - 0.01)
    return M.QualityReport.compute(
        m, source=src, source_scene=floor, target_scene=floor, labels=np.arange(frames) < 10
    )


def test_report_passes_and_fails_the_goals(sk):
    good = report_for(sk)
    g = good.goals()
    assert set(g) == set(M.GOALS)
    assert good.passed and all(v["passed"] is not False for v in g.values()), good.failed()
    assert g["penetration_depth"]["passed"] and g["no_bone_through_furniture"]["passed"]
    assert good.per_frame["manipulating"].sum() == 10
    assert good.jerk_ratio == 1.0
    bent = report_for(sk, knee=2.8)
    assert bent.goals()["joint_limits"]["passed"] is False and not bent.passed
    assert "joint_limits" in bent.failed()


def test_report_without_measurements_leaves_goals_open(sk):
    r = M.QualityReport.compute(still(sk, 3))
    g = r.goals()
    assert g["kept_manipulation_contacts"]["passed"] is None
    assert g["bone_lengths"]["passed"] is True
    assert r.passed
    with pytest.raises(manipret.InputError, match="labels"):
        M.QualityReport.compute(still(sk, 3), labels=[True])


def test_report_json_is_strict_and_rounded(sk, tmp_path):
    r = report_for(sk)
    d = r.to_dict()
    text = json.dumps(d, allow_nan=False)  # NaN/Inf replaced
    assert d["summary"]["contact_error_manipulation_max"] is None  # no contact: not measured
    assert len(d["per_frame"]["penetration"]) == 20
    assert d["summary"]["jerk_ratio"] == 1.0
    # Single-frame motion: jerk is undefined → null, not NaN.
    one = M.QualityReport.compute(still(sk, 1), source=still(sk, 1)).to_dict()
    assert one["summary"]["jerk_ratio"] is None
    path = tmp_path / "report.json"
    r.save_json(path)
    assert json.loads(path.read_text()) == json.loads(text)
    assert os.listdir(tmp_path) == ["report.json"]
    assert "per_frame" not in r.to_dict(per_frame=False)


def test_atomic_write_replaces_whole_or_not_at_all(tmp_path):
    path = tmp_path / "out.txt"
    with atomic_write(path) as f:
        f.write("first")
    assert path.read_text() == "first"
    # Same permissions as open() would give, not mkstemp's 0600.
    assert path.stat().st_mode & 0o777 == 0o666 & ~io_util._UMASK
    with pytest.raises(RuntimeError), atomic_write(path, "wb") as f:
        f.write(b"half")
        raise RuntimeError("boom")
    assert path.read_text() == "first"
    assert os.listdir(tmp_path) == ["out.txt"]
    with pytest.raises(ValueError, match="mode"):
        with atomic_write(path, "a"):
            pass
