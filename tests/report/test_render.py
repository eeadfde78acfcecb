"""PNG renders: valid files of the size asked, not blank, bad input refused."""

import struct
from pathlib import Path

import manipret
import numpy as np
import pytest
import trimesh
from manipret.body.rotations import quat_from_euler
from manipret.report.render import decimate, plot_timeline, render_comparison
from manipret.scene.scene import Part, Scene
from matplotlib.image import imread

FURNITURE = Path(manipret.__file__).parent / "data" / "furniture"


def png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def box_part(name, role, extents, centre):
    b = trimesh.creation.box(extents)
    b.apply_translation(centre)
    return Part(name, role, b.vertices, b.faces)


@pytest.fixture(scope="module")
def setup():
    sk = manipret.Skeleton.default(1.75)
    e = np.zeros((len(sk), 3))
    for side in ("Left", "Right"):
        e[sk.index(side + "UpLeg")] = (-1.5, 0, 0)
        e[sk.index(side + "Leg")] = (1.5, 0, 0)
    rot = quat_from_euler(e[:, ::-1], "ZYX")
    desk = trimesh.load(FURNITURE / "lbDesk" / "lbDesk.obj", force="mesh")
    dv = desk.vertices * 0.01 + [0.0, 0.0, 0.9]
    source = Scene(
        [
            Part("desk", "task", dv, desk.faces),
            box_part("seat", "support", (0.45, 0.45, 0.45), (0, 0.225, 0)),
        ],
        name="desk",
    )
    target = Scene(
        [box_part("table", "task", (1, 0.05, 0.6), (0, 1.0, 0.6)),
         box_part("stool", "support", (0.3, 0.75, 0.3), (0, 0.375, 0))],
        name="bar",
    )  # fmt: skip
    src = sk.forward(rot, [0, 0.52, 0.0])
    tgt = sk.forward(rot, [0, 0.82, 0.0])
    return sk, source, target, src, tgt


def test_comparison_png(setup, tmp_path):
    sk, source, target, src, tgt = setup
    contacts = [
        {"joint": "LeftHand", "kept": True, "kind": "manipulation"},
        {"joint": sk.index("Hips"), "kept": False, "kind": "support"},
        {"joint": "RightForeArm", "status": "ignored", "kind": "auxiliary"},
    ]
    path = tmp_path / "cmp.png"
    render_comparison(path, source, src, target, tgt, sk, contacts, title="frame 3",
                      manipulating=True, size=(900, 450))  # fmt: skip
    assert png_size(path) == (900, 450)
    img = imread(path)
    assert img[..., :3].std() > 0.05  # something is drawn
    # Both halves hold drawings (source and target panel).
    assert img[:, :450, :3].std() > 0.03 and img[:, 450:, :3].std() > 0.03
    assert [p.name for p in tmp_path.iterdir()] == ["cmp.png"]


def test_comparison_refuses_bad_input(setup, tmp_path):
    sk, source, target, src, tgt = setup
    path = tmp_path / "bad.png"
    with pytest.raises(manipret.InputError, match="source_positions"):
        render_comparison(path, source, src[:5], target, tgt, sk)
    with pytest.raises(manipret.InputError, match="target_positions"):
        render_comparison(path, source, src, target, tgt[:, :2], sk)
    with pytest.raises(manipret.InputError, match="status"):
        render_comparison(path, source, src, target, tgt, sk, [{"joint": 0, "status": "maybe"}])
    with pytest.raises(manipret.InputError, match="size"):
        render_comparison(path, source, src, target, tgt, sk, size=(10, 10))
    assert not path.exists()


def test_timeline_png(tmp_path):
    rng = np.random.default_rng(0)
    err = np.abs(rng.normal(0, 0.002, (90, 3)))
    err[20:40, 1] = np.nan  # not kept: a gap
    labels = np.arange(90) > 45
    path = tmp_path / "tl.png"
    plot_timeline(
        path, err, labels, 30, names=["left hand", "right hand", "pelvis"], size=(800, 400)
    )
    assert png_size(path) == (800, 400)
    assert imread(path)[..., :3].std() > 0.05
    plot_timeline(tmp_path / "d.png", {"left hand": err[:, 0]}, None, 30)
    assert png_size(tmp_path / "d.png") == (1200, 520)


def test_timeline_refuses_bad_input(tmp_path):
    path = tmp_path / "tl.png"
    with pytest.raises(manipret.InputError, match="labels"):
        plot_timeline(path, np.zeros((10, 2)), np.zeros(9, bool), 30)
    with pytest.raises(manipret.InputError, match="contact_error"):
        plot_timeline(path, np.zeros((10, 2, 2)), None, 30)
    with pytest.raises(manipret.InputError, match="contact_error"):
        plot_timeline(path, {"a": np.zeros(10), "b": np.zeros(9)}, None, 30)
    with pytest.raises(manipret.InputError, match="names"):
        plot_timeline(path, np.zeros((10, 2)), None, 30, names=["a"])
    with pytest.raises(manipret.InputError, match="fps"):
        plot_timeline(path, np.zeros((10, 2)), None, 0)
    assert not path.exists()


def test_decimate_keeps_the_shape_within_budget():
    desk = trimesh.load(FURNITURE / "lbDesk" / "lbDesk.obj", force="mesh")
    v, f = decimate(desk.vertices * 0.01, desk.faces, max_faces=2000)
    assert 0 < len(f) <= 2000 and f.max() < len(v)
    np.testing.assert_allclose(v.min(axis=0), desk.vertices.min(axis=0) * 0.01, atol=0.02)
    np.testing.assert_allclose(v.max(axis=0), desk.vertices.max(axis=0) * 0.01, atol=0.02)
    # Small meshes are left alone.
    b = trimesh.creation.box()
    v2, f2 = decimate(b.vertices, b.faces)
    assert len(f2) == 12
