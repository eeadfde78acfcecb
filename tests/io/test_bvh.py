"""BVH files: reading against an independent reader, round trips, atomic writes, bad files."""

from __future__ import annotations

import os
from pathlib import Path

import manipret
import numpy as np
import pytest
from manipret.body.rotations import quat_conjugate, quat_from_euler, quat_multiply
from manipret.io import bvh as bvh_module

DATA = Path(__file__).resolve().parents[1] / "data"
MOCAP = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "mocap"
CMU_SCALE = 0.056444
CMU_FILES = ["cmu_12_01_walk.bvh", "75_17.bvh", "75_18.bvh"]


def cmu_file(name: str) -> Path:
    path = MOCAP / name
    if not path.exists():
        pytest.skip(f"the shared CMU mocap file {path} is not there (it is never committed)")
    return path


# ------------------------------------------------------------------ the independent reader


def independent_positions(path: Path) -> tuple[list[str], np.ndarray]:
    """Joint names and world positions (F, J, 3) in file units, from PyPI 'bvh' + scipy.

    Same documented semantics as manipret (position channels replace the OFFSET, rotation
    channels compose left to right as intrinsic rotations), computed by other code.
    End sites are named "<Parent>_End".
    """
    bvh_pkg = pytest.importorskip("bvh", reason="the independent reader (PyPI 'bvh') is missing")
    Rotation = pytest.importorskip("scipy.spatial.transform").Rotation
    doc = bvh_pkg.Bvh(path.read_text())
    joints = doc.get_joints()
    names: list[str] = []
    parents: list[int] = []
    offsets: list[tuple[float, float, float]] = []
    chans: list[list[str]] = []
    index = {}
    for jnt in joints:
        parent = jnt.parent if jnt.parent is not doc.root else None
        index[jnt.name] = len(names)
        names.append(jnt.name)
        parents.append(-1 if parent is None else index[parent.name])
        offsets.append(tuple(float(v) for v in jnt["OFFSET"]))
        chans.append(list(jnt["CHANNELS"][1:]))
    ends = []
    for jnt in joints:
        for end in jnt.filter("End"):
            ends.append((jnt.name, tuple(float(v) for v in end["OFFSET"])))
    values = np.array(doc.frames, dtype=np.float64)
    f = values.shape[0]
    world_rot: list = []
    world_pos = np.zeros((f, len(names), 3))
    col = 0
    for k in range(len(names)):
        local = np.tile(offsets[k], (f, 1))
        rot_axes, rot_cols = "", []
        for c in chans[k]:
            if c.endswith("position"):
                local[:, "XYZ".index(c[0])] = values[:, col]
            else:
                rot_axes += c[0]
                rot_cols.append(values[:, col])
            col += 1
        r = (
            Rotation.from_euler(rot_axes, np.stack(rot_cols, axis=1), degrees=True)
            if rot_axes
            else Rotation.identity(f)
        )
        if parents[k] < 0:
            world_pos[:, k] = local
            world_rot.append(r)
        else:
            p = parents[k]
            world_pos[:, k] = world_pos[:, p] + world_rot[p].apply(local)
            world_rot.append(world_rot[p] * r)
    out_names = list(names)
    extra = []
    for parent, off in ends:
        p = index[parent]
        out_names.append(f"{parent}_End")
        extra.append(world_pos[:, p] + world_rot[p].apply(np.tile(off, (f, 1))))
    if extra:
        world_pos = np.concatenate([world_pos, np.stack(extra, axis=1)], axis=1)
    return out_names, world_pos


def max_difference(motion: manipret.Motion, path: Path, scale: float) -> float:
    names, ref = independent_positions(path)
    ours = motion.positions().astype(np.float64)
    order = [motion.skeleton.index(n) for n in names]
    assert sorted(order) == list(range(len(motion.skeleton)))
    return float(np.abs(ours[:, order] - ref * scale).max())


def rotation_error_degrees(a: np.ndarray, b: np.ndarray) -> float:
    d = quat_multiply(quat_conjugate(a.astype(np.float64)), b.astype(np.float64))
    ang = 2.0 * np.arctan2(np.linalg.norm(d[..., :3], axis=-1), np.abs(d[..., 3]))
    return float(np.rad2deg(ang).max())


# ------------------------------------------------------------------ real CMU data


@pytest.mark.parametrize("name", CMU_FILES)
def test_cmu_matches_independent_reader(name):
    path = cmu_file(name)
    motion = manipret.load_bvh(path, CMU_SCALE)
    # load_bvh + skeleton.forward (the Rust core), as the issue asks.
    assert motion.joint_offsets is None
    diff = max_difference(motion, path, CMU_SCALE)
    print(f"{name}: max joint position difference vs the independent reader {diff * 1e3:.5f} mm")
    assert diff < 1e-4


def test_cmu_walk_shape_rate_and_units():
    motion = manipret.load_bvh(cmu_file("cmu_12_01_walk.bvh"), CMU_SCALE)
    sk = motion.skeleton
    assert motion.rotations.shape == (524, 38, 4) and motion.root_positions.shape == (524, 3)
    assert motion.fps == 120.0
    assert int(sk.end_sites.sum()) == 7 and len(sk) - 7 == 31
    assert sk.channels is not None and sk.channels[0] == bvh_module._DEFAULT_ROOT
    # A person-sized skeleton in metres (the CMU rest pose splays the legs, so < standing).
    pos = sk.forward(sk.rest_rotations(), np.zeros(3))
    assert 1.2 < pos[:, 1].max() - pos[:, 1].min() < 2.0
    assert np.allclose(motion.root_positions[0], np.array([0.0265, 16.2134, -25.4911]) * CMU_SCALE)


def test_cmu_without_scale_warns():
    with pytest.warns(UserWarning, match="scale="):
        manipret.load_bvh(cmu_file("75_17.bvh"))


@pytest.mark.parametrize("name", CMU_FILES)
def test_cmu_round_trip(tmp_path, name):
    motion = manipret.load_bvh(cmu_file(name), CMU_SCALE)
    out = tmp_path / name
    manipret.save_bvh(motion, out, scale=CMU_SCALE)
    back = manipret.load_bvh(out, CMU_SCALE)
    err = rotation_error_degrees(motion.rotations, back.rotations)
    print(f"{name}: round-trip rotation error {err:.3g} degrees")
    assert err < 1e-6
    np.testing.assert_array_equal(back.root_positions, motion.root_positions)
    np.testing.assert_array_equal(back.skeleton.offsets, motion.skeleton.offsets)
    assert back.skeleton.names == motion.skeleton.names
    assert back.skeleton.channels == motion.skeleton.channels
    assert back.fps == motion.fps
    assert max_difference(back, out, CMU_SCALE) < 1e-4  # the copy reads right elsewhere too


# ------------------------------------------------------------------ fixtures


def test_mixed_fixture_matches_independent_reader():
    path = DATA / "mixed.bvh"
    motion = manipret.load_bvh(path, 0.01, require_roles=False)
    sk = motion.skeleton
    assert sk.names == ("pelvis", "chest", "neck", "neck_End", "arm", "arm_End", "leg", "leg_End")
    assert sk.channels is not None and sk.channels[4] == ("Zrotation", "Xrotation")
    assert list(sk.end_sites) == [False, False, False, True, False, True, False, True]
    assert motion.fps == 25.0 and len(motion) == 3
    # Root position channels replace its OFFSET; the neck's go to joint_offsets.
    np.testing.assert_allclose(motion.root_positions[1], [0.015, 0.025, 0.035], atol=1e-7)
    np.testing.assert_array_equal(sk.offsets[0], 0.0)
    assert motion.joint_offsets is not None
    np.testing.assert_allclose(motion.joint_offsets[:, 2], [[0.005, 0.05, 0.015], [0, 0.06, 0.01], [0, 0.05, 0.01]], atol=1e-7)  # fmt: skip
    np.testing.assert_allclose(sk.offsets[2], [0, 0.05, 0.01], atol=1e-7)
    assert max_difference(motion, path, 0.01) < 1e-7
    # Rotation channels compose left to right: "Zrotation Xrotation" on the arm, frame 0.
    want = quat_from_euler(np.deg2rad([80.0, -45.0, 0.0]), "ZXY")
    assert rotation_error_degrees(motion.rotations[0, 4], want) < 1e-5


def test_layout_variants_read_the_same(tmp_path):
    text = (DATA / "mixed.bvh").read_text()
    ref = manipret.load_bvh(DATA / "mixed.bvh", 0.01, require_roles=False)
    variants = {
        "crlf": text.replace("\n", "\r\n"),
        "cr": text.replace("\n", "\r"),
        "spaces": text.replace("\t", "    "),
        "braces_on_name_line": text.replace("pelvis\n{", "pelvis {").replace("Site\n\t\t\t{", "Site {"),
        "blank_lines": text.replace("\n", "\n\n \t\n"),
        "bom_and_trailing_spaces": "\ufeff" + text.replace("\n", "  \n"),
    }  # fmt: skip
    for name, t in variants.items():
        p = tmp_path / f"{name}.bvh"
        p.write_bytes(t.encode("utf-8"))
        m = manipret.load_bvh(p, 0.01, require_roles=False)
        assert m.skeleton.names == ref.skeleton.names, name
        np.testing.assert_array_equal(m.rotations, ref.rotations, err_msg=name)
        np.testing.assert_array_equal(m.root_positions, ref.root_positions, err_msg=name)
        assert m.joint_offsets is not None and ref.joint_offsets is not None
        np.testing.assert_array_equal(m.joint_offsets, ref.joint_offsets, err_msg=name)


def test_mixamo_fixture_is_crlf_and_reads():
    path = DATA / "mixamo_names.bvh"
    assert b"\r\n" in path.read_bytes()
    motion = manipret.load_bvh(path, 0.01)
    assert motion.skeleton.channels is not None
    assert motion.skeleton.channels[1] == ("Zrotation", "Xrotation", "Yrotation")
    assert max_difference(motion, path, 0.01) < 1e-6


def test_scale_multiplies_every_length():
    a = manipret.load_bvh(DATA / "mixed.bvh", 1.0, require_roles=False)
    b = manipret.load_bvh(DATA / "mixed.bvh", 0.01, require_roles=False)
    np.testing.assert_allclose(b.skeleton.offsets, a.skeleton.offsets * 0.01, atol=1e-8)
    np.testing.assert_allclose(b.root_positions, a.root_positions * 0.01, atol=1e-8)
    np.testing.assert_allclose(b.positions(), a.positions() * 0.01, atol=1e-6)
    np.testing.assert_array_equal(a.rotations, b.rotations)


# ------------------------------------------------------------------ writing


def test_mixed_round_trip(tmp_path):
    motion = manipret.load_bvh(DATA / "mixed.bvh", 0.01, require_roles=False)
    out = tmp_path / "mixed_out.bvh"
    manipret.save_bvh(motion, out, scale=0.01)
    back = manipret.load_bvh(out, 0.01, require_roles=False)
    assert rotation_error_degrees(motion.rotations, back.rotations) < 1e-6
    assert back.skeleton.names == motion.skeleton.names
    assert back.skeleton.channels is not None and motion.skeleton.channels is not None
    # Position channels are written with all three axes; rotations keep their layout.
    assert back.skeleton.channels[0] == motion.skeleton.channels[0]
    assert back.skeleton.channels[4] == ("Zrotation", "Xrotation")
    np.testing.assert_allclose(back.root_positions, motion.root_positions, atol=1e-9)
    assert back.joint_offsets is not None and motion.joint_offsets is not None
    np.testing.assert_allclose(back.joint_offsets, motion.joint_offsets, atol=1e-9)
    np.testing.assert_allclose(back.positions(), motion.positions(), atol=1e-6)
    assert max_difference(back, out, 0.01) < 1e-6


def random_default_motion(frames: int, seed: int) -> manipret.Motion:
    sk = manipret.Skeleton.default(1.8)
    rng = np.random.default_rng(seed)
    eul = rng.uniform(sk.lower, sk.upper, size=(frames, len(sk), 3))
    rot = quat_from_euler(eul[..., ::-1], "ZYX")
    rot[rng.random(rot.shape[:2]) < 0.3] *= -1.0  # either sign of a quaternion
    root = sk.rest_root + rng.normal(0, 0.2, (frames, 3))
    return manipret.Motion(sk, rot, root, fps=60.0)


def test_default_skeleton_round_trip_and_other_reader(tmp_path):
    motion = random_default_motion(40, seed=3)
    out = tmp_path / "default.bvh"
    manipret.save_bvh(motion, out)
    back = manipret.load_bvh(out)
    sk, bsk = motion.skeleton, back.skeleton
    assert len(bsk) == len(sk) and back.fps == 60.0
    # BVH keeps no End Site names: they come back as "<Parent>_End".
    for a, b, end, p in zip(sk.names, bsk.names, sk.end_sites, sk.parents, strict=True):
        assert b == (f"{sk.names[p]}_End" if end else a)
    moving = ~sk.end_sites
    err = rotation_error_degrees(motion.rotations[:, moving], back.rotations[:, moving])
    print(f"default skeleton: round-trip rotation error {err:.3g} degrees")
    assert err < 1e-6
    np.testing.assert_array_equal(back.root_positions, motion.root_positions)
    np.testing.assert_allclose(back.positions(), motion.positions(), atol=1e-6)
    assert back.skeleton.roles["left_hand"] == "LeftHand"
    assert max_difference(back, out, 1.0) < 1e-5  # PyPI 'bvh' + scipy read our file


def test_save_adds_channels_that_the_motion_needs(tmp_path):
    motion = manipret.load_bvh(DATA / "mixed.bvh", 0.01, require_roles=False)
    # Give the two-channel arm a third angle and the chest a moving offset.
    extra = quat_from_euler(np.deg2rad([[0.0, 0.0, 25.0]] * 3), "ZXY")
    rot = motion.rotations.copy()
    rot[:, 4] = quat_multiply(rot[:, 4], extra)
    jo = motion.joint_offsets.copy()
    jo[:, 1, 0] += np.array([0.01, 0.02, 0.03], dtype=np.float32)
    changed = manipret.Motion(motion.skeleton, rot, motion.root_positions, motion.fps, jo)
    out = tmp_path / "more.bvh"
    manipret.save_bvh(changed, out, scale=0.01)
    back = manipret.load_bvh(out, 0.01, require_roles=False)
    assert back.skeleton.channels is not None
    assert back.skeleton.channels[4] == ("Zrotation", "Xrotation", "Yrotation")
    assert back.skeleton.channels[1][:3] == ("Xposition", "Yposition", "Zposition")
    assert rotation_error_degrees(changed.rotations, back.rotations) < 1e-6
    np.testing.assert_allclose(back.positions(), changed.positions(), atol=1e-6)
    assert max_difference(back, out, 0.01) < 1e-6


def test_root_without_position_channels_round_trips(tmp_path):
    text = GOOD.replace(
        "OFFSET 0 0 0\n\tCHANNELS 6 Xposition Yposition Zposition", "OFFSET 1 2 3\n\tCHANNELS 3"
    )
    text = text.replace("0 1 0 0 0 0 10", "0 0 0 10").replace("0 1 0 5 0 0 10", "5 0 0 10")
    src = tmp_path / "rot_only.bvh"
    src.write_text(text)
    motion = manipret.load_bvh(src, require_roles=False)
    np.testing.assert_array_equal(motion.root_positions, 0.0)
    np.testing.assert_array_equal(motion.skeleton.offsets[0], [1, 2, 3])
    out = tmp_path / "rot_only_out.bvh"
    manipret.save_bvh(motion, out)
    assert out.read_text() == text  # byte for byte
    assert max_difference(manipret.load_bvh(out, require_roles=False), out, 1.0) < 1e-6


def test_save_is_atomic(tmp_path, monkeypatch):
    motion = random_default_motion(5, seed=4)
    out = tmp_path / "kept.bvh"
    out.write_text("previous content")

    def broken_replace(src, dst):
        raise OSError("disk gone")

    monkeypatch.setattr(os, "replace", broken_replace)
    with pytest.raises(OSError, match="disk gone"):
        manipret.save_bvh(motion, out)
    monkeypatch.undo()
    assert out.read_text() == "previous content"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kept.bvh"]  # no temporary left

    def broken_euler(q, order):
        raise RuntimeError("failed while formatting")

    from manipret.io import bvh_write

    monkeypatch.setattr(bvh_write, "_euler_degrees", broken_euler)
    new = tmp_path / "new.bvh"
    with pytest.raises(RuntimeError):
        manipret.save_bvh(motion, new)
    assert not new.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kept.bvh"]


def test_save_rejects_bad_scale(tmp_path):
    with pytest.raises(manipret.BvhError, match="scale"):
        manipret.save_bvh(random_default_motion(2, seed=5), tmp_path / "x.bvh", scale=0.0)
    assert not (tmp_path / "x.bvh").exists()


# ------------------------------------------------------------------ malformed files

GOOD = """HIERARCHY
ROOT Hips
{
	OFFSET 0 0 0
	CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
	JOINT Spine
	{
		OFFSET 0 1 0
		CHANNELS 3 Zrotation Yrotation Xrotation
		End Site
		{
			OFFSET 0 1 0
		}
	}
}
MOTION
Frames: 2
Frame Time: 0.05
0 1 0 0 0 0 10 20 30
0 1 0 5 0 0 10 20 30
"""


def edit(old: str, new: str, count: int = 1) -> str:
    assert old in GOOD
    return GOOD.replace(old, new, count)


# (case, file text, expected line, expected fragment of the message)
MALFORMED = [
    ("truncated motion", GOOD.rsplit("0 1 0 5", 1)[0], 19, "truncated MOTION"),
    ("truncated mid-hierarchy", GOOD.split("\t\tEnd Site")[0], 9, "no MOTION"),
    ("short frame", edit("0 1 0 5 0 0 10 20 30", "0 1 0 5 0 0 10 20"), 20, "has 8 values, expected 9"),
    ("long frame", edit("0 1 0 5 0 0 10 20 30", "0 1 0 5 0 0 10 20 30 4"), 20, "has 10 values"),
    ("extra frame", GOOD + "0 1 0 5 0 0 10 20 30\n", 21, "more frame lines"),
    ("channel count", edit("CHANNELS 3 Zrotation", "CHANNELS 4 Zrotation"), 9, "CHANNELS 4 for 'Spine' lists 3"),
    ("channel count word", edit("CHANNELS 3 Zrotation", "CHANNELS three Zrotation"), 9, "followed by a count"),
    ("non-number in motion", edit("10 20 30\n0 1", "10 2x0 30\n0 1"), 19, "'2x0' is not a (finite) number"),
    ("nan in motion", edit("10 20 30\n0 1", "10 nan 30\n0 1"), 19, "'nan' is not a"),
    ("non-number offset", edit("OFFSET 0 1 0", "OFFSET 0 one 0"), 8, "'one' is not a"),
    ("overflowing offset", edit("OFFSET 0 1 0", "OFFSET 0 1e999 0"), 8, "'1e999' is not a (finite) number"),
    ("overflowing value", edit("10 20 30\n0 1", "10 -1e400 30\n0 1"), 19, "'-1e400' is not a (finite) number"),
    ("offset count", edit("OFFSET 0 1 0", "OFFSET 0 1"), 8, "OFFSET needs 3 numbers"),
    ("unknown channel", edit("Yrotation Xrotation\n\t\tEnd", "Wrotation Xrotation\n\t\tEnd"), 9, "unknown channel name 'Wrotation'"),
    ("duplicate channel", edit("Yrotation Xrotation\n\t\tEnd", "Zrotation Xrotation\n\t\tEnd"), 9, "listed twice"),
    ("absurd frames", edit("Frames: 2", "Frames: 999999999999"), 17, "absurd"),
    ("negative frames", edit("Frames: 2", "Frames: -2"), 17, "not a whole number"),
    ("zero frames", edit("Frames: 2", "Frames: 0"), 17, "at least one frame"),
    ("fractional frames", edit("Frames: 2", "Frames: 2.5"), 17, "not a whole number"),
    ("missing Frames", edit("Frames: 2\n", ""), 17, "expected 'Frames: <count>'"),
    ("frame time zero", edit("Frame Time: 0.05", "Frame Time: 0"), 18, "must be a positive"),
    ("frame time negative", edit("Frame Time: 0.05", "Frame Time: -0.05"), 18, "must be a positive"),
    ("frame time text", edit("Frame Time: 0.05", "Frame Time: fast"), 18, "'fast' is not a"),
    ("missing close brace", edit("\t}\n}\nMOTION", "\t}\nMOTION"), 15, "missing '}'"),
    ("missing open brace", edit("ROOT Hips\n{\n", "ROOT Hips\n"), 3, "expected '{' after 'Hips'"),
    ("extra close brace", edit("}\nMOTION", "}\n}\nMOTION"), 16, "after the root joint was closed"),
    ("missing MOTION", GOOD.split("MOTION")[0], 15, "no MOTION"),
    ("missing HIERARCHY", edit("HIERARCHY\n", ""), 1, "must start with HIERARCHY"),
    ("missing OFFSET", edit("\t\tOFFSET 0 1 0\n\t\tCHANNELS", "\t\tCHANNELS"), 13, "has no OFFSET"),
    ("unknown keyword", edit("\tJOINT Spine", "\tBONE Spine"), 6, "unexpected 'BONE Spine'"),
    ("channels on End Site", edit("\t\t\tOFFSET 0 1 0\n", "\t\t\tOFFSET 0 1 0\n\t\t\tCHANNELS 1 Xrotation\n"), 13, "End Site has no CHANNELS"),
    ("joint in End Site", edit("\t\t\tOFFSET 0 1 0\n", "\t\t\tOFFSET 0 1 0\n\t\t\tJOINT X\n"), 13, "cannot have child joints"),
    ("duplicate joint", edit("JOINT Spine", "JOINT Hips"), 6, "duplicate joint name 'Hips'"),
    ("second root", edit("}\nMOTION", "}\nROOT Other\nMOTION"), 16, "a second ROOT"),
    ("empty file", "", 1, "no MOTION"),
]  # fmt: skip


@pytest.mark.parametrize(
    ("case", "text", "line", "fragment"), MALFORMED, ids=[m[0] for m in MALFORMED]
)
def test_malformed_files_raise_bvh_error(tmp_path, case, text, line, fragment):
    path = tmp_path / "bad.bvh"
    path.write_text(text)
    with pytest.raises(manipret.BvhError) as info:
        manipret.load_bvh(path, require_roles=False)
    msg = str(info.value)
    assert msg.startswith(f"{path}:{line}: "), msg
    assert fragment in msg, msg
    assert isinstance(info.value, ValueError) and isinstance(info.value, manipret.ManipretError)


def test_good_text_of_the_error_table_reads(tmp_path):
    path = tmp_path / "good.bvh"
    path.write_text(GOOD)
    motion = manipret.load_bvh(path, require_roles=False)
    assert len(motion) == 2 and motion.fps == 20.0
    manipret.save_bvh(motion, tmp_path / "again.bvh")
    assert (tmp_path / "again.bvh").read_text() == GOOD  # byte for byte


def test_missing_file_and_bad_scale(tmp_path):
    with pytest.raises(manipret.BvhError, match="cannot read"):
        manipret.load_bvh(tmp_path / "nope.bvh")
    with pytest.raises(manipret.BvhError, match="scale"):
        manipret.load_bvh(DATA / "mixed.bvh", -1.0, require_roles=False)
