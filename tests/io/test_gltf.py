"""GLB export: read the file back with pygltflib and replay its animation."""

import os
from pathlib import Path

import manipret
import numpy as np
import pygltflib
import pytest
import trimesh
from manipret.body.rotations import quat_from_euler, quat_multiply, quat_rotate, quat_to_matrix
from manipret.io.gltf import save_glb
from manipret.scene.scene import Part, Scene

FURNITURE = Path(manipret.__file__).parent / "data" / "furniture"

_DTYPES = {
    pygltflib.FLOAT: np.float32,
    pygltflib.UNSIGNED_INT: np.uint32,
    pygltflib.UNSIGNED_SHORT: np.uint16,
}
_WIDTH = {"SCALAR": 1, "VEC3": 3, "VEC4": 4, "MAT4": 16}


def read(gl: pygltflib.GLTF2, index: int) -> np.ndarray:
    acc = gl.accessors[index]
    view = gl.bufferViews[acc.bufferView]
    blob = gl.binary_blob()
    start = (view.byteOffset or 0) + (acc.byteOffset or 0)
    n = acc.count * _WIDTH[acc.type]
    a = np.frombuffer(blob, dtype=_DTYPES[acc.componentType], count=n, offset=start)
    return a.reshape(acc.count, _WIDTH[acc.type])


def waving_motion(sk: manipret.Skeleton, frames: int = 24, fps: float = 24.0) -> manipret.Motion:
    t = np.arange(frames) / fps
    rng = np.random.default_rng(7)
    amp = rng.uniform(-0.4, 0.4, (len(sk), 3))
    eul = amp[None] * np.sin(2 * np.pi * t)[:, None, None]  # (F, J, 3) x, y, z
    eul[:, sk.end_sites] = 0.0
    eul[:, 0, 1] += 4.5 * t  # the root turns far enough for quaternion signs to flip
    rot = quat_from_euler(eul[..., ::-1], "ZYX").astype(np.float32)
    root = np.stack([0.3 * t, 0.95 + 0.02 * np.sin(5 * t), 0.5 * t], -1)
    return manipret.Motion(sk, rot, root, fps)


def chair_scene() -> Scene:
    mesh = trimesh.load(FURNITURE / "osakaChair" / "osakaChair.obj", force="mesh")
    box = trimesh.creation.box((1.2, 0.05, 0.6))
    box.apply_translation((0, 0.72, 0.7))
    return Scene(
        [
            Part("chair", "support", mesh.vertices * 0.01, mesh.faces),
            Part("desk", "task", box.vertices, box.faces),
        ],
        floor=0.0,
        name="office",
    )


def replay(gl: pygltflib.GLTF2, frame: int) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """World (position, rotation) of every node at keyframe ``frame``."""
    anim = gl.animations[0]
    local = {
        i: (
            np.array(n.translation or [0, 0, 0], float),
            np.array(n.rotation or [0, 0, 0, 1], float),
        )
        for i, n in enumerate(gl.nodes)
    }
    for ch in anim.channels:
        out = read(gl, anim.samplers[ch.sampler].output).astype(np.float64)
        t, r = local[ch.target.node]
        if ch.target.path == "rotation":
            local[ch.target.node] = (t, out[frame])
        else:
            local[ch.target.node] = (out[frame], r)
    world: dict[str, tuple[np.ndarray, np.ndarray]] = {}

    def walk(i: int, pos: np.ndarray, rot: np.ndarray) -> None:
        t, r = local[i]
        p = pos + quat_rotate(rot, t)
        q = quat_multiply(rot, r)
        world[gl.nodes[i].name] = (p, q)
        for c in gl.nodes[i].children or []:
            walk(c, p, q)

    for i in gl.scenes[gl.scene].nodes:
        walk(i, np.zeros(3), np.array([0.0, 0, 0, 1]))
    return world


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    sk = manipret.Skeleton.default(1.7)
    motion = waving_motion(sk)
    scene = chair_scene()
    path = tmp_path_factory.mktemp("glb") / "out.glb"
    save_glb(path, motion, scene)
    return path, motion, scene


def test_glb_structure(exported):
    path, motion, scene = exported
    assert path.read_bytes()[:4] == b"glTF"
    assert os.listdir(path.parent) == ["out.glb"]  # no temp file left
    gl = pygltflib.GLTF2().load(str(path))
    sk = motion.skeleton
    names = [n.name for n in gl.nodes]
    # Parts (the scene adds its floor as a part named "floor", so the exporter adds no quad),
    # one node per joint, and the skinned body.
    assert [p.name for p in scene.parts].count("floor") == 1
    assert len(gl.nodes) == len(scene.parts) + len(sk) + 1
    assert [n for n in names if n in sk.names] == list(sk.names)
    for i, part in enumerate(scene.parts):
        prim = gl.meshes[gl.nodes[i].mesh].primitives[0]
        pos = read(gl, prim.attributes.POSITION)
        acc = gl.accessors[prim.attributes.POSITION]
        assert acc.count == len(part.vertices)
        np.testing.assert_allclose(acc.min, part.vertices.min(axis=0), atol=1e-6)
        np.testing.assert_allclose(acc.max, part.vertices.max(axis=0), atol=1e-6)
        np.testing.assert_array_equal(pos, part.vertices)
        assert gl.accessors[prim.indices].count == part.faces.size
    # Roles have different colours.
    colours = {gl.materials[gl.meshes[n.mesh].primitives[0].material].name for n in gl.nodes[:2]}
    assert colours == {"support", "task"}
    # Joint translations are the rest offsets.
    for j in range(1, len(sk)):
        np.testing.assert_allclose(gl.nodes[names.index(sk.names[j])].translation, sk.offsets[j])


def test_glb_animation_keys_and_channels(exported):
    path, motion, _ = exported
    gl = pygltflib.GLTF2().load(str(path))
    sk = motion.skeleton
    (anim,) = gl.animations
    rot_ch = [c for c in anim.channels if c.target.path == "rotation"]
    tr_ch = [c for c in anim.channels if c.target.path == "translation"]
    assert len(rot_ch) == int((~sk.end_sites).sum()) and len(tr_ch) == 1
    times_acc = gl.accessors[anim.samplers[0].input]
    times = read(gl, anim.samplers[0].input)[:, 0]
    np.testing.assert_allclose(times, np.arange(len(motion)) / motion.fps, atol=1e-6)
    assert times_acc.min == [0.0] and times_acc.max[0] == pytest.approx((len(motion) - 1) / 24)
    for c in rot_ch:
        q = read(gl, anim.samplers[c.sampler].output)
        assert q.shape == (len(motion), 4)
        np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-6)
        # Consecutive keys on the same hemisphere: LINEAR never goes the long way round.
        assert (np.sum(q[1:] * q[:-1], axis=1) > 0).all()


@pytest.mark.parametrize("frame", [0, 5, 23])
def test_replayed_animation_matches_forward_kinematics(exported, frame):
    path, motion, _ = exported
    gl = pygltflib.GLTF2().load(str(path))
    world = replay(gl, frame)
    expected = motion.positions()[frame]
    got = np.array([world[n][0] for n in motion.skeleton.names])
    np.testing.assert_allclose(got, expected, atol=1e-5)


def test_skinned_bones_follow_the_joints(exported):
    path, motion, _ = exported
    gl = pygltflib.GLTF2().load(str(path))
    (skin,) = gl.skins
    body = next(n for n in gl.nodes if n.name == "Body")
    prim = gl.meshes[body.mesh].primitives[0]
    v = read(gl, prim.attributes.POSITION).astype(np.float64)
    joints = read(gl, prim.attributes.JOINTS_0)[:, 0]
    weights = read(gl, prim.attributes.WEIGHTS_0)
    np.testing.assert_allclose(weights.sum(axis=1), 1.0)
    ibm = read(gl, skin.inverseBindMatrices).reshape(-1, 4, 4).transpose(0, 2, 1)
    frame = 11
    world = replay(gl, frame)
    mats = []
    for node in skin.joints:
        p, q = world[gl.nodes[node].name]
        m = np.eye(4)
        m[:3, :3], m[:3, 3] = quat_to_matrix(q), p
        mats.append(m)
    skinned = np.einsum(
        "vij,vj->vi", np.array(mats)[joints] @ ibm[joints], np.c_[v, np.ones(len(v))]
    )
    # Each bone is 6 vertices: head at the parent joint, tail at the child joint.
    pos = motion.positions()[frame]
    sk = motion.skeleton
    heads, tails = skinned[0::6, :3], skinned[1::6, :3]
    children = [c for c in range(1, len(sk)) if sk.bone_lengths()[c] > 0]
    np.testing.assert_allclose(heads, pos[sk.parents[children]], atol=1e-5)
    np.testing.assert_allclose(tails, pos[children], atol=1e-5)


def test_glb_without_scene_and_single_frame(tmp_path):
    sk = manipret.Skeleton.default()
    m = manipret.Motion.from_pose(sk, sk.rest_rotations(), sk.rest_root)
    path = tmp_path / "pose.glb"
    save_glb(path, m)
    gl = pygltflib.GLTF2().load(str(path))
    assert len(gl.nodes) == len(sk) + 1
    np.testing.assert_allclose(
        np.array([replay(gl, 0)[n][0] for n in sk.names]), m.positions()[0], atol=1e-6
    )
    # trimesh, an independent reader, loads the geometry too.
    assert len(trimesh.load(path).geometry) == 1


def test_glb_follows_the_spec_rules_validators_check(exported):
    path, motion, _ = exported
    gl = pygltflib.GLTF2().load(str(path))
    blob = gl.binary_blob()
    assert gl.buffers[0].byteLength == len(blob)
    size = {pygltflib.FLOAT: 4, pygltflib.UNSIGNED_INT: 4, pygltflib.UNSIGNED_SHORT: 2}
    for acc in gl.accessors:
        view = gl.bufferViews[acc.bufferView]
        assert view.byteOffset % 4 == 0
        assert view.byteOffset + view.byteLength <= len(blob)
        assert acc.count * _WIDTH[acc.type] * size[acc.componentType] <= view.byteLength
    for mesh in gl.meshes:
        for prim in mesh.primitives:
            acc = gl.accessors[prim.attributes.POSITION]
            assert acc.min is not None and acc.max is not None  # required for POSITION
            n = acc.count
            assert read(gl, prim.indices).max() < n
            if prim.attributes.JOINTS_0 is not None:
                assert read(gl, prim.attributes.JOINTS_0).max() < len(gl.skins[0].joints)
    # A tree: every node has at most one parent, and the skinned mesh is at the top level.
    kids = [c for n in gl.nodes for c in n.children or []]
    assert len(kids) == len(set(kids))
    body = next(i for i, n in enumerate(gl.nodes) if n.skin is not None)
    assert body not in kids and body in gl.scenes[0].nodes
    # Keyframe times strictly increase; every sampler has one output key per input key.
    anim = gl.animations[0]
    for s in anim.samplers:
        t = read(gl, s.input)[:, 0]
        assert (np.diff(t) > 0).all()
        assert gl.accessors[s.output].count == len(t)
    # One channel per (node, path).
    targets = [(c.target.node, c.target.path) for c in anim.channels]
    assert len(targets) == len(set(targets))
