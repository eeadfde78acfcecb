"""Binary glTF (GLB) export of a motion and its furniture scene, with pygltflib.

trimesh cannot write glTF animation, so the file is assembled here:

* one mesh per scene part, flat colour by role (:data:`ROLE_COLOURS`), and a floor quad at
  the scene's floor height when the scene has a floor but no part named ``floor``;
* the skeleton as a node hierarchy, one node per joint named as the joint, translation = rest
  offset (the root's = the first frame's root position), rotation = the first frame's;
* a skinned ``Body`` mesh of octahedral bones, each rigidly bound to its parent joint, so that
  viewers show the body and Blender imports an armature;
* one animation, ``motion``: a rotation channel per joint with rotation channels (end sites
  have none) and the root's translation, keyframes at ``frame / fps`` seconds, LINEAR.

Units are metres, Y up, +Z forward: glTF's own conventions, so nothing is converted.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
import pygltflib as g
from numpy.typing import NDArray

from manipret.errors import InputError
from manipret.io.atomic import atomic_write

__all__ = ["ROLE_COLOURS", "build_gltf", "save_glb"]

#: Base colours (linear RGBA) of parts by role, of the floor and of the body.
ROLE_COLOURS: dict[str, tuple[float, float, float, float]] = {
    "task": (0.72, 0.45, 0.20, 1.0),
    "support": (0.22, 0.42, 0.70, 1.0),
    "other": (0.55, 0.55, 0.55, 1.0),
    "floor": (0.80, 0.80, 0.78, 1.0),
    "body": (0.85, 0.20, 0.25, 1.0),
}

_FLOAT = g.FLOAT
_ARRAY = 34962  # ARRAY_BUFFER
_ELEMENT = 34963  # ELEMENT_ARRAY_BUFFER


class _Builder:
    """Accumulates the binary buffer, buffer views and accessors of one GLB."""

    def __init__(self) -> None:
        self.blob = bytearray()
        self.gltf = g.GLTF2(asset=g.Asset(generator="manipret", version="2.0"))

    def accessor(
        self,
        data: NDArray[Any],
        kind: str,
        *,
        target: int | None = None,
        minmax: bool = False,
    ) -> int:
        comp = {
            np.dtype(np.float32): g.FLOAT,
            np.dtype(np.uint32): g.UNSIGNED_INT,
            np.dtype(np.uint16): g.UNSIGNED_SHORT,
        }[data.dtype]
        data = np.ascontiguousarray(data)
        self.blob.extend(b"\0" * (-len(self.blob) % 4))
        view = g.BufferView(
            buffer=0, byteOffset=len(self.blob), byteLength=data.nbytes, target=target
        )
        self.blob.extend(data.tobytes())
        self.gltf.bufferViews.append(view)
        width = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}[kind]
        flat = data.reshape(-1, width)
        acc = g.Accessor(
            bufferView=len(self.gltf.bufferViews) - 1,
            componentType=comp,
            count=len(flat),
            type=kind,
        )
        if minmax:
            cast = float if comp == g.FLOAT else int
            acc.min = [cast(v) for v in flat.min(axis=0)]
            acc.max = [cast(v) for v in flat.max(axis=0)]
        self.gltf.accessors.append(acc)
        return len(self.gltf.accessors) - 1

    def material(self, name: str, colour: tuple[float, float, float, float]) -> int:
        self.gltf.materials.append(
            g.Material(
                name=name,
                pbrMetallicRoughness=g.PbrMetallicRoughness(
                    baseColorFactor=list(colour), metallicFactor=0.0, roughnessFactor=0.85
                ),
                doubleSided=True,
            )
        )
        return len(self.gltf.materials) - 1

    def mesh(
        self,
        name: str,
        vertices: NDArray[Any],
        faces: NDArray[Any],
        material: int,
        extra: dict[str, int] | None = None,
    ) -> int:
        attrs = g.Attributes(
            POSITION=self.accessor(vertices.astype(np.float32), "VEC3", target=_ARRAY, minmax=True),
            **(extra or {}),
        )
        idx = self.accessor(faces.astype(np.uint32).reshape(-1), "SCALAR", target=_ELEMENT)
        self.gltf.meshes.append(
            g.Mesh(
                name=name,
                primitives=[g.Primitive(attributes=attrs, indices=idx, material=material)],
            )
        )
        return len(self.gltf.meshes) - 1

    def node(self, **kw: Any) -> int:
        self.gltf.nodes.append(g.Node(**kw))
        return len(self.gltf.nodes) - 1


def _bone_shapes(
    rest: NDArray[np.float64], parents: NDArray[np.int32], height: float
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.int64]]:
    """Octahedral bones in the bind pose: ``(vertices (V, 3), faces (T, 3), joint (V,))``,
    every vertex bound to the bone's parent joint."""
    verts: list[NDArray[np.float64]] = []
    faces: list[NDArray[np.int64]] = []
    owner: list[NDArray[np.int64]] = []
    for c in range(len(parents)):
        p = int(parents[c])
        if p < 0:
            continue
        a, b = rest[p], rest[c]
        axis = b - a
        length = float(np.linalg.norm(axis))
        if length < 1e-6:
            continue
        u = axis / length
        helper = np.array([0.0, 0.0, 1.0]) if abs(u[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
        v = np.cross(u, helper)
        v /= np.linalg.norm(v)
        w = np.cross(u, v)
        r = float(np.clip(0.12 * length, 0.008 * height, 0.025 * height))
        mid = a + 0.2 * axis
        ring = [mid + r * (np.cos(t) * v + np.sin(t) * w) for t in np.arange(4) * np.pi / 2]
        base = 6 * len(verts)
        verts.append(np.array([a, b, *ring]))
        # 0 = head, 1 = tail, 2..5 = ring; outward winding.
        tri = [
            (0, 3, 2),
            (0, 4, 3),
            (0, 5, 4),
            (0, 2, 5),
            (1, 2, 3),
            (1, 3, 4),
            (1, 4, 5),
            (1, 5, 2),
        ]
        faces.append(np.array(tri) + base)
        owner.append(np.full(6, p))
    if not verts:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64), np.zeros(0, np.int64)
    return np.concatenate(verts), np.concatenate(faces), np.concatenate(owner)


def _furniture(b: _Builder, scene: Any, root: NDArray[np.float64]) -> list[int]:
    """One node per scene part (a material per role), and a floor quad under the parts and
    the root's path when the scene has a floor but no part named ``floor``; their nodes."""
    top: list[int] = []
    mats: dict[str, int] = {}
    for part in scene.parts:
        if part.role not in mats:
            mats[part.role] = b.material(part.role, ROLE_COLOURS[part.role])
        mesh = b.mesh(part.name, part.vertices, part.faces, mats[part.role])
        top.append(b.node(name=part.name, mesh=mesh))
    names = {p.name for p in scene.parts}
    if scene.floor is not None and "floor" not in names:
        pts = [root]
        pts += [p.vertices for p in scene.parts]
        allp = np.concatenate([np.asarray(p, dtype=np.float64) for p in pts])
        lo, hi = allp.min(axis=0) - 1.0, allp.max(axis=0) + 1.0
        y = float(scene.floor)
        quad = np.array(
            [[lo[0], y, lo[2]], [hi[0], y, lo[2]], [hi[0], y, hi[2]], [lo[0], y, hi[2]]]
        )
        mesh = b.mesh(
            "floor",
            quad,
            np.array([[0, 2, 1], [0, 3, 2]]),
            b.material("floor", ROLE_COLOURS["floor"]),
        )
        top.append(b.node(name="floor", mesh=mesh))
    return top


def _sign_continuous(rot: NDArray[np.float64]) -> NDArray[np.float64]:
    """``rot (F, J, 4)`` normalised, each key's sign flipped to the previous key's side (so
    LINEAR interpolation never takes the long way round)."""
    q = rot / np.linalg.norm(rot, axis=-1, keepdims=True)
    for k in range(1, len(q)):
        flip = np.sum(q[k] * q[k - 1], axis=-1) < 0
        q[k, flip] *= -1.0
    return q


def _skeleton_nodes(b: _Builder, sk: Any, q: NDArray[np.float64], root: NDArray[np.float64]) -> int:
    """One node per joint (the first frame's pose as the static one); the root node's index
    (joint ``c`` is node ``root + c``)."""
    j = len(sk.names)
    first = len(b.gltf.nodes)
    children: list[list[int]] = [[] for _ in range(j)]
    for c in range(1, j):
        children[int(sk.parents[c])].append(first + c)
    for c in range(j):
        t = root[0] if c == 0 else sk.offsets[c].astype(np.float64)
        b.node(
            name=sk.names[c],
            translation=[float(x) for x in t],
            rotation=[float(x) for x in q[0, c]],
            children=children[c] or None,
        )
    return first


def _skinned_body(b: _Builder, sk: Any, first: int) -> int | None:
    """The ``Body`` mesh: octahedral bones bound to their parent joints, bind pose at the
    origin, skinned to the joint nodes from ``first``; its node (``None``: no bones)."""
    j = len(sk.names)
    rest = np.zeros((j, 3))
    for c in range(1, j):
        rest[c] = rest[int(sk.parents[c])] + sk.offsets[c]
    height = float(rest[:, 1].max() - rest[:, 1].min()) or 1.0
    bv, bf, bo = _bone_shapes(rest, sk.parents, height)
    if not len(bv):
        return None
    ibm = np.tile(np.eye(4), (j, 1, 1))
    ibm[:, :3, 3] = -rest
    ibm_acc = b.accessor(
        np.ascontiguousarray(ibm.transpose(0, 2, 1)).astype(np.float32).reshape(-1, 16),
        "MAT4",
    )  # column-major
    b.gltf.skins.append(
        g.Skin(name="skeleton", joints=list(range(first, first + j)), skeleton=first,
               inverseBindMatrices=ibm_acc)
    )  # fmt: skip
    joints = np.zeros((len(bv), 4), np.uint16)
    joints[:, 0] = bo
    weights = np.zeros((len(bv), 4), np.float32)
    weights[:, 0] = 1.0
    extra = {
        "JOINTS_0": b.accessor(joints, "VEC4", target=_ARRAY),
        "WEIGHTS_0": b.accessor(weights, "VEC4", target=_ARRAY),
    }
    mesh = b.mesh("Body", bv, bf, b.material("body", ROLE_COLOURS["body"]), extra)
    return b.node(name="Body", mesh=mesh, skin=0)


def _animation(
    b: _Builder, sk: Any, q: NDArray[np.float64], root: NDArray[np.float64], fps: float, first: int
) -> None:
    """The ``motion`` animation: a rotation channel per joint that has one (not end sites)
    and the root's translation, keys at ``frame / fps`` s, LINEAR."""
    times = (np.arange(len(q)) / float(fps)).astype(np.float32)
    t_acc = b.accessor(times, "SCALAR", minmax=True)
    anim = g.Animation(name="motion")
    tracks = [(first + c, "rotation", q[:, c]) for c in range(len(sk.names)) if not sk.end_sites[c]]
    tracks.append((first, "translation", root))
    for node, path, keys in tracks:
        out = b.accessor(keys.astype(np.float32), "VEC4" if path == "rotation" else "VEC3")
        anim.samplers.append(g.AnimationSampler(input=t_acc, output=out, interpolation="LINEAR"))
        anim.channels.append(
            g.AnimationChannel(
                sampler=len(anim.samplers) - 1,
                target=g.AnimationChannelTarget(node=node, path=path),
            )
        )
    b.gltf.animations.append(anim)


def build_gltf(motion: Any, scene: Any = None) -> g.GLTF2:
    """The glTF document (with its binary blob set) for :func:`save_glb`.

    Parameters
    ----------
    motion : a :class:`manipret.Motion` (F frames, J joints).
    scene : an optional :class:`manipret.scene.scene.Scene` (parts in metres, Y up).
    """
    sk = motion.skeleton
    rot = np.asarray(motion.rotations, dtype=np.float64)
    root = np.asarray(motion.root_positions, dtype=np.float64)
    if rot.shape[0] == 0:
        raise InputError("save_glb: the motion has no frames")
    b = _Builder()
    top = _furniture(b, scene, root) if scene is not None else []
    q = _sign_continuous(rot)
    first = _skeleton_nodes(b, sk, q, root)
    top.append(first)
    body = _skinned_body(b, sk, first)
    if body is not None:
        top.append(body)
    _animation(b, sk, q, root, motion.fps, first)
    b.gltf.scenes = [g.Scene(name=getattr(scene, "name", "scene"), nodes=top)]
    b.gltf.scene = 0
    b.blob.extend(b"\0" * (-len(b.blob) % 4))
    b.gltf.buffers = [g.Buffer(byteLength=len(b.blob))]
    b.gltf.set_binary_blob(bytes(b.blob))
    return b.gltf


def save_glb(path: str | os.PathLike[str], motion: Any, scene: Any = None) -> None:
    """Write ``motion`` (and the furniture of ``scene``) as a binary glTF file, atomically.

    Parameters
    ----------
    path : output ``.glb`` file.
    motion : a :class:`manipret.Motion`; its fps gives the keyframe times.
    scene : optional :class:`manipret.scene.scene.Scene` drawn around it (typically the target).
    """
    gltf = build_gltf(motion, scene)
    data = b"".join(gltf.save_to_bytes())
    with atomic_write(path, "wb") as f:
        f.write(data)
