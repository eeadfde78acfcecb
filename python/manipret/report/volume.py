"""The body volume against the furniture: capsule penetration and bones through surfaces.

Both measure the capsules of :mod:`manipret.body.capsules`, sampled every
:data:`~manipret.body.capsules.CAPSULE_SPACING` = 2 cm along each bone, independently of the
points the solver pushes out of the furniture (:mod:`manipret.body.points`).

* **penetration**: per frame, the deepest overlap of any capsule with any furniture part,
  ``max(radius − signed distance of the axis sample)`` over the samples (signed distance as
  :meth:`Scene.closest_points` gives it, negative inside). The floor is a plane at
  ``scene.floor``: a leg bone (thigh, shin, foot, toe) overlaps it when its *axis* goes below
  it (a capture's toe joints stand 1–2 cm above the floor, thinner than any sole capsule), every
  other bone when its capsule does (a hand or knee through the floor). Between two samples
  ``s`` apart the deepest point of a flat surface is missed by at most ``r − √(r² − s²/4)``
  (1.3 mm for a 4 cm capsule).
* **crossings**: per frame, the bones whose segment (parent joint to child joint) crosses a
  furniture surface: a ray from the parent to the child hits a non-floor part within the bone's
  length. It catches a thin board pierced by a bone, which a depth threshold can miss.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from manipret.body.capsules import (
    CAPSULE_SPACING,
    FLOOR_AXIS_ONLY,
    CapsuleSamples,
    body_capsules,
    capsule_samples,
)
from manipret.body.points import as_positions
from manipret.body.skeleton import Skeleton
from manipret.constants import PENETRATION_TOLERANCE
from manipret.errors import InputError
from manipret.scene.mesh import scene_two_sided
from manipret.scene.queries import ClosestPoints
from manipret.scene.scene import Scene

__all__ = [
    "CapsulePenetration",
    "capsule_penetration",
    "BoneCrossings",
    "bone_crossings",
    "furniture_of",
    "trusted_signed_distance",
]

F64 = NDArray[np.float64]


_FURNITURE: weakref.WeakKeyDictionary[Scene, Scene | None] = weakref.WeakKeyDictionary()


def furniture_of(scene: Scene) -> Scene | None:
    """The scene's parts except its floor, as a scene without floor (``None`` when there are
    none), cached per scene object."""
    parts = [p for p in scene.parts if p.name != "floor"]
    if scene in _FURNITURE:
        cached = _FURNITURE[scene]
        have = [] if cached is None else list(cached.parts)
        if len(have) == len(parts) and all(a is b for a, b in zip(have, parts, strict=True)):
            return cached
    out = Scene(parts, floor=None, name=f"{scene.name}/furniture") if parts else None
    _FURNITURE[scene] = out
    return out


@dataclass
class CapsulePenetration:
    """Deepest capsule overlap with the scene.

    depth : (F,) float64, per frame the deepest overlap, metres (0 when nothing overlaps).
    max_depth : its largest value; frames : frames deeper than ``threshold``; frame_ratio :
    ``frames / F``; threshold : metres.
    worst_bone : ``"Parent>Child"`` of the deepest overlap (``None`` when none);
    worst_part : the part it overlaps (``"floor"`` for the floor plane); worst_frame : its frame.
    per_bone : ``{"Parent>Child": frames deeper than the threshold}`` for bones that have any.
    """

    depth: F64
    max_depth: float
    frames: int
    frame_ratio: float
    threshold: float
    worst_bone: str | None
    worst_part: str | None
    worst_frame: int | None
    per_bone: dict[str, int]


#: Directions of the parity rays that confirm "inside" for an open part (unit, not axis-aligned
#: so that they rarely run along a face).
_PARITY_DIRECTIONS = np.array(
    [[0.267, 0.873, 0.408], [-0.802, -0.267, 0.535], [0.408, -0.535, -0.740]]
)
_PARITY_HITS = 24  # at most this many surfaces crossed per ray


def _march(
    scene: Scene, points: NDArray[np.float32], part: NDArray, d: NDArray, first: bool = False
) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
    """Rays from ``points (n, 3)`` along ``d (3,)`` through the whole scene, each counting the
    surfaces of its part ``part[i]`` it crosses (at most :data:`_PARITY_HITS` hits of any
    part; ``first``: stop at the first crossing of it). Returns ``(crossings (n,), left (n,))``,
    ``left`` true for rays that left the scene (no hit at the end)."""
    o = points.astype(np.float64).copy()
    count = np.zeros(len(points), dtype=np.int64)
    left = np.zeros(len(points), dtype=bool)
    live = np.ones(len(points), dtype=bool)
    dirs = np.broadcast_to(d, o.shape)
    for _ in range(_PARITY_HITS):
        if not live.any():
            break
        idx = np.flatnonzero(live)
        h = scene.raycast(o[idx].astype(np.float32), dirs[idx].astype(np.float32))
        hit = np.asarray(h.part) >= 0
        on = hit & (np.asarray(h.part) == part[idx])
        count[idx[on]] += 1
        o[idx[hit]] = np.asarray(h.point, dtype=np.float64)[hit] + 1e-4 * d
        left[idx[~hit]] = True
        live[idx[~hit]] = False
        if first:
            live[idx[on]] = False
    return count, left


def _inside_by_parity(scene: Scene, points: NDArray[np.float32], part: NDArray) -> NDArray:
    """(n,) bool: ``points`` inside part ``part[i]`` by the parity of ray crossings, the
    majority over :data:`_PARITY_DIRECTIONS` (hits on other parts do not count)."""
    votes = np.zeros(len(points), dtype=np.int64)
    for d in _PARITY_DIRECTIONS:
        votes += _march(scene, points, part, d)[0] % 2
    return votes >= 2


def _escape_directions() -> NDArray[np.float64]:
    """9 unit directions, up and sideways (the axes and cube diagonals that do not point
    down, turned slightly off the axes so that they rarely run along a face) for
    :func:`_escapes`. None points down: real furniture meshes are often open underneath (an
    upholstered armchair's base has no bottom face, and points inside it see out through
    the floor)."""
    axes = np.vstack([np.eye(3), -np.eye(3)])
    diag = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    d = np.vstack([axes, diag / np.sqrt(3.0)]) + np.array([0.031, 0.017, -0.023])
    d = d[d[:, 1] > -0.1]
    return d / np.linalg.norm(d, axis=1, keepdims=True)


_ESCAPE_DIRECTIONS = _escape_directions()
#: A point whose rays leave part ``i`` in at least this many of the directions without
#: crossing it is outside it, whatever the parity says.
_ESCAPES_OUTSIDE = 2


def _escapes(scene: Scene, points: NDArray[np.float32], part: NDArray) -> NDArray[np.int64]:
    """(n,) int: in how many :data:`_ESCAPE_DIRECTIONS` a ray from ``points[i]`` leaves the
    scene without crossing part ``part[i]`` (hits on other parts are passed through)."""
    esc = np.zeros(len(points), dtype=np.int64)
    for d in _ESCAPE_DIRECTIONS:
        esc += _march(scene, points, part, d, first=True)[1]
    return esc


def _trusted_sign(scene: Scene, points: NDArray[np.float32], cp, sd: F64) -> F64:
    """Signed distances whose sign is trusted: exact for a closed part; for an open part (most
    real furniture) a negative sign is kept only when ray parity agrees that the point is
    inside, otherwise the distance counts as outside (an open mesh's face normals do not
    define an inside: a point under a desk top is behind its lower face). Next to a
    two-sided face (:func:`~manipret.scene.mesh.two_sided_faces`: back-to-back twins, where
    the closest-point query meets either twin by rounding) the sign is the parity's alone."""
    closed = np.asarray(scene.closed_parts(), dtype=bool)
    part = np.asarray(cp.part)
    check = (part >= 0) & ~closed[np.maximum(part, 0)]
    if check.any():
        twins = scene_two_sided(scene)
        tri = np.asarray(cp.triangle)
        two = np.zeros(len(sd), dtype=bool)
        for k in np.unique(part[check]):
            on = check & (part == k)
            two[on] = twins[int(k)][tri[on]]
        check &= (sd < 0) | two
    if not check.any():
        return sd
    out = sd.copy()
    idx = np.flatnonzero(check)
    inside = _inside_by_parity(scene, points[idx], part[idx])
    # Parity misleads on open meshes with single-sided shells (a bar stool's backrest and
    # layered cushion: every ray from 2-5 cm above the cushion crossed the part an odd number
    # of times), so a point that sees out of the part upward or sideways in two directions
    # is outside.
    if inside.any():
        ins = np.flatnonzero(inside)
        inside[ins] = _escapes(scene, points[idx[ins]], part[idx[ins]]) < _ESCAPES_OUTSIDE
    out[idx] = np.where(inside, -np.abs(out[idx]), np.abs(out[idx]))
    return out


def trusted_signed_distance(scene: Scene, points: ArrayLike) -> tuple[F64, ClosestPoints]:
    """Signed distances ``(n,)`` float64 (m, negative inside) of ``points (n, 3)`` to
    ``scene`` with the sign trusted as the metric trusts it (ray parity for open parts), and
    the closest-point result."""
    pts = np.ascontiguousarray(points, dtype=np.float32).reshape(-1, 3)
    cp = scene.closest_points(pts)
    sd = _trusted_sign(scene, pts, cp, np.asarray(cp.signed_distance, dtype=np.float64))
    return sd, cp


def _depths(
    cs: CapsuleSamples, pts: F64, scene: Scene, floor: bool
) -> tuple[F64, NDArray[np.int64]]:
    """Overlap ``(F, S)`` of every sample and the part it overlaps ``(F, S)`` (−1 floor)."""
    f, s = pts.shape[:2]
    depth = np.full((f, s), -np.inf)
    part = np.full((f, s), -1, dtype=np.int64)
    furn = furniture_of(scene)
    if furn is not None and s:
        sd, cp = trusted_signed_distance(furn, pts.reshape(-1, 3))
        depth = cs.radius[None] - sd.reshape(f, s)
        # Furniture part i -> the scene's part index (a lookup table; -2: no part).
        lut = np.array([scene.part_index(p.name) for p in furn.parts] + [-2], dtype=np.int64)
        hit = np.asarray(cp.part).reshape(f, s).astype(np.int64)
        part = lut[np.where(hit >= 0, hit, len(lut) - 1)]
    if floor and scene.floor is not None and s:
        axis_only = np.array([cs.segments[b] in FLOOR_AXIS_ONLY for b in cs.bone])
        r = np.where(axis_only, 0.0, cs.radius)
        fd = r[None] - (pts[..., 1] - float(scene.floor))
        deeper = fd > depth
        depth = np.where(deeper, fd, depth)
        part = np.where(deeper, -1, part)
    return depth, part


def capsule_penetration(
    skeleton: Skeleton,
    positions: ArrayLike,
    scene: Scene,
    *,
    threshold: float = PENETRATION_TOLERANCE,
    spacing: float = CAPSULE_SPACING,
    floor: bool = True,
) -> CapsulePenetration:
    """Capsule penetration of a motion into ``scene`` (see the module docstring).

    Parameters
    ----------
    positions : (F, J, 3) world joint positions, metres.
    scene : the furniture; its floor plane counts when ``floor`` and ``scene.floor`` is set.
    threshold : a frame penetrates when some overlap is deeper than this, metres.
    spacing : largest distance between samples along a bone, metres.
    """
    p = as_positions(skeleton, positions)
    cs = capsule_samples(skeleton, spacing)
    depth, part = _depths(cs, cs.points(p), scene, floor)
    f = len(p)
    if depth.shape[1] == 0 or f == 0:
        z = np.zeros(f)
        return CapsulePenetration(z, 0.0, 0, 0.0, threshold, None, None, None, {})
    per_frame = np.maximum(depth.max(axis=1), 0.0)
    bad = per_frame > threshold
    name = [f"{skeleton.names[a]}>{skeleton.names[b]}" for a, b in cs.bones]
    per_bone: dict[str, int] = {}
    hit = depth > threshold  # (F, S)
    for b in range(len(cs.bones)):
        n = int(hit[:, cs.bone == b].any(axis=1).sum())
        if n:
            per_bone[name[b]] = n
    worst = worst_bone = worst_part = None
    if per_frame.max() > 0:
        fi, si = np.unravel_index(int(np.argmax(depth)), depth.shape)
        worst, worst_bone = int(fi), name[int(cs.bone[si])]
        pi = int(part[fi, si])
        worst_part = "floor" if pi == -1 else scene.parts[pi].name
    return CapsulePenetration(
        depth=per_frame, max_depth=float(per_frame.max()), frames=int(bad.sum()),
        frame_ratio=float(bad.mean()), threshold=threshold, worst_bone=worst_bone,
        worst_part=worst_part, worst_frame=worst, per_bone=per_bone,
    )  # fmt: skip


@dataclass
class BoneCrossings:
    """Bones whose segment crosses a furniture surface.

    per_frame : (F,) int, crossing bones in each frame; frames : frames with at least one;
    frame_ratio : ``frames / F``; per_bone : ``{"Parent>Child": frames}``;
    parts : ``{part name: frames}`` of the parts crossed.
    """

    per_frame: NDArray[np.int64]
    frames: int
    frame_ratio: float
    per_bone: dict[str, int]
    parts: dict[str, int]


def bone_crossings(skeleton: Skeleton, positions: ArrayLike, scene: Scene) -> BoneCrossings:
    """Which bone segments cross a surface of a non-floor part of ``scene`` in which frame.

    Parameters
    ----------
    positions : (F, J, 3) world joint positions, metres.
    """
    p = as_positions(skeleton, positions)
    f = len(p)
    bones, _ = body_capsules(skeleton)
    furn = furniture_of(scene)
    if furn is None or len(bones) == 0 or f == 0:
        return BoneCrossings(np.zeros(f, dtype=np.int64), 0, 0.0, {}, {})
    a = p[:, bones[:, 0]].reshape(-1, 3)
    d = p[:, bones[:, 1]].reshape(-1, 3) - a
    length = np.linalg.norm(d, axis=1)
    if not np.isfinite(a).all() or not np.isfinite(d).all():
        raise InputError("positions: contain NaN or Inf")
    hits = furn.raycast(a, d, max_distance=float(length.max()))
    t = np.asarray(hits.distance, dtype=np.float64)
    crossed = (np.asarray(hits.part) >= 0) & (t <= length) & (length > 0)
    crossed = crossed.reshape(f, len(bones))
    part = np.asarray(hits.part).reshape(f, len(bones))
    per_bone = {
        f"{skeleton.names[x]}>{skeleton.names[y]}": int(crossed[:, k].sum())
        for k, (x, y) in enumerate(bones)
        if crossed[:, k].any()
    }
    parts = {
        furn.parts[i].name: int((crossed & (part == i)).any(axis=1).sum())
        for i in np.unique(part[crossed])
    }
    frames = int(crossed.any(axis=1).sum())
    return BoneCrossings(crossed.sum(axis=1).astype(np.int64), frames, frames / f, per_bone, parts)
