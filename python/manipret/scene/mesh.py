"""Triangle-mesh helpers of the scene analysis: per-part derived arrays, segmentation and
oriented frames (internal to :mod:`manipret.scene`; not part of the public API).

Everything is vectorised NumPy (plus scipy's graph and hull routines) on the world-space
arrays of a :class:`manipret.scene.scene.Part` (metres, Y up).

Segmentation: vertices are welded (0.1 mm), triangles sharing an edge are linked when their
normals differ by less than an angle, connected components are taken
(:func:`components`), and components on the same plane that touch or nearly touch are merged
(:func:`merge_coplanar`): real meshes are often several coplanar pieces.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import ConvexHull, QhullError

from manipret.constants import UP

if TYPE_CHECKING:  # annotations only: scene.py imports the analysis built on this module
    from manipret.scene.scene import Part, Scene

__all__ = [
    "PartMesh",
    "PartFrame",
    "part_mesh",
    "scene_meshes",
    "components",
    "mean_normal",
    "plane_basis",
    "merge_coplanar",
    "ray_hits_within",
    "area_sample",
    "frame_from",
    "min_rect_axes",
    "principal_front",
    "snap_to_axis_edge",
    "polygon",
    "bounding_frame",
    "two_sided_faces",
    "scene_two_sided",
]


# mesh helpers


@dataclass
class PartMesh:
    """Per-part derived data, computed once."""

    tri: NDArray[np.float64]  # (T, 3, 3) triangle corners
    normals: NDArray[np.float64]  # (T, 3) unit (zero for degenerate triangles)
    areas: NDArray[np.float64]  # (T,)
    centers: NDArray[np.float64]  # (T, 3)
    adjacency: NDArray[np.int64]  # (E, 2) pairs of triangles sharing an edge


def part_mesh(part: Part) -> PartMesh:
    v = part.vertices.astype(np.float64)
    f = part.faces.astype(np.int64)
    tri = v[f]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(cross, axis=1)
    areas = 0.5 * norm
    normals = np.divide(cross, norm[:, None], out=np.zeros_like(cross), where=norm[:, None] > 0)
    # Weld vertices (real meshes split them per material / UV seam) so adjacency is geometric.
    key = np.round(v / 1e-4).astype(np.int64)
    _, weld = np.unique(key, axis=0, return_inverse=True)
    fw = weld.reshape(-1)[f]
    edges = np.sort(np.concatenate([fw[:, [0, 1]], fw[:, [1, 2]], fw[:, [2, 0]]]), axis=1)
    owner = np.tile(np.arange(len(f)), 3)
    order = np.lexsort((edges[:, 1], edges[:, 0]))
    edges, owner = edges[order], owner[order]
    same = np.all(edges[1:] == edges[:-1], axis=1)
    # Consecutive equal edges link their owners (non-manifold fans link as a chain).
    adjacency = np.stack([owner[:-1][same], owner[1:][same]], axis=1)
    return PartMesh(tri, normals, areas, tri.mean(axis=1), adjacency)


def components(
    mesh: PartMesh, mask: NDArray[np.bool_], angle_deg: float
) -> list[NDArray[np.int64]]:
    """Connected components of the triangles in ``mask``, linked across edges where the
    normals differ by less than ``angle_deg``. Returns arrays of triangle indices."""
    idx = np.flatnonzero(mask)
    if len(idx) == 0:
        return []
    a, b = mesh.adjacency[:, 0], mesh.adjacency[:, 1]
    keep = mask[a] & mask[b]
    keep &= np.einsum("ij,ij->i", mesh.normals[a], mesh.normals[b]) > np.cos(np.radians(angle_deg))
    n = len(mesh.areas)
    graph = coo_matrix((np.ones(int(keep.sum())), (a[keep], b[keep])), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    labels = labels[idx]
    order = np.argsort(labels, kind="stable")
    labels, idx = labels[order], idx[order]
    cuts = np.flatnonzero(np.diff(labels)) + 1
    return list(np.split(idx, cuts))


def mean_normal(mesh: PartMesh, tris: NDArray[np.int64]) -> NDArray[np.float64]:
    n = (mesh.normals[tris] * mesh.areas[tris, None]).sum(axis=0)
    return n / max(float(np.linalg.norm(n)), 1e-12)


def plane_basis(n: NDArray[np.float64]) -> NDArray[np.float64]:
    """(3, 2) deterministic in-plane basis of normal ``n`` (first axis from world X or Z)."""
    ref = np.array([0.0, 0.0, 1.0]) if abs(n[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    a = ref - n * (ref @ n)
    a /= np.linalg.norm(a)
    return np.stack([a, np.cross(n, a)], axis=1)


def merge_coplanar(
    mesh: PartMesh, comps: list[NDArray[np.int64]], angle_deg: float, offset: float, gap: float
) -> list[NDArray[np.int64]]:
    """Merge components that lie on the same plane and touch within ``gap``. Slivers under
    1 cm² are dropped first (they cannot change which region is largest)."""
    comps = [c for c in comps if mesh.areas[c].sum() >= 1e-4]
    k = len(comps)
    if k < 2:
        return comps
    lab = np.concatenate([np.full(len(c), i) for i, c in enumerate(comps)])
    tris = np.concatenate(comps)
    w = mesh.areas[tris]
    area = np.bincount(lab, weights=w, minlength=k)
    normals = np.stack(
        [np.bincount(lab, weights=w * mesh.normals[tris, j], minlength=k) for j in range(3)], axis=1
    ).astype(np.float64)
    normals = normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    cen = np.stack(
        [np.bincount(lab, weights=w * mesh.centers[tris, j], minlength=k) for j in range(3)], axis=1
    ).astype(np.float64)
    cen = cen / np.maximum(area, 1e-18)[:, None]
    corners = mesh.tri[tris]
    lo = np.full((k, 3), np.inf)
    hi = np.full((k, 3), -np.inf)
    np.minimum.at(lo, lab, corners.min(axis=1))
    np.maximum.at(hi, lab, corners.max(axis=1))
    ndot = normals @ normals.T
    # Offset of each component's centre along the other's normal.
    off = np.abs(np.einsum("jk,ijk->ij", normals, cen[:, None, :] - cen[None, :, :]))
    boxgap = np.maximum(lo[:, None, :] - hi[None, :, :], lo[None, :, :] - hi[:, None, :]).max(
        axis=2
    )
    link = (
        (ndot > np.cos(np.radians(angle_deg))) & (off < offset) & (off.T < offset) & (boxgap < gap)
    )
    np.fill_diagonal(link, False)
    _, labels = connected_components(coo_matrix(link), directed=False)
    order = np.argsort(labels[lab], kind="stable")
    cuts = np.flatnonzero(np.diff(labels[lab][order])) + 1
    return [np.sort(g) for g in np.split(tris[order], cuts)]


def ray_hits_within(
    origins: NDArray[np.float64],
    direction: NDArray[np.float64],
    tri: NDArray[np.float64],
    max_dist: float,
) -> NDArray[np.bool_]:
    """(n,) bool: does the ray from each origin along ``direction`` hit a triangle of ``tri``
    (T, 3, 3) within ``max_dist``? Möller–Trumbore, brute force in chunks (few rays)."""
    hit = np.zeros(len(origins), dtype=bool)
    if len(tri) == 0 or len(origins) == 0:
        return hit
    e1 = tri[:, 1] - tri[:, 0]
    e2 = tri[:, 2] - tri[:, 0]
    p = np.cross(direction, e2)  # (T, 3)
    det = np.einsum("ij,ij->i", e1, p)
    ok = np.abs(det) > 1e-12
    e1, e2, p, det, v0 = e1[ok], e2[ok], p[ok], det[ok], tri[ok, 0]
    inv = 1.0 / det
    step = max(1, 2_000_000 // max(len(v0), 1))
    for s in range(0, len(origins), step):
        o = origins[s : s + step]
        t0 = o[:, None, :] - v0[None]  # (n, T, 3)
        u = np.einsum("ntk,tk->nt", t0, p) * inv
        q = np.cross(t0, e1[None])
        w = (q @ direction) * inv
        t = np.einsum("ntk,tk->nt", q, e2) * inv
        h = (u >= 0) & (w >= 0) & (u + w <= 1) & (t > 1e-4) & (t < max_dist)
        hit[s : s + step] = h.any(axis=1)
    return hit


def area_sample(
    rng: np.random.Generator, mesh: PartMesh, tris: NDArray[np.int64], n: int
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """``n`` points uniform by area over triangles ``tris``: (n, 3) positions, (n,) triangles."""
    if n <= 0 or len(tris) == 0:
        return np.zeros((0, 3)), np.zeros(0, dtype=np.int64)
    w = mesh.areas[tris]
    cdf = np.cumsum(w)
    pick = tris[
        np.minimum(np.searchsorted(cdf, rng.random(n) * cdf[-1], side="right"), len(tris) - 1)
    ]
    r = rng.random((n, 2))
    flip = r.sum(axis=1) > 1
    r[flip] = 1 - r[flip]
    t = mesh.tri[pick]
    pos = t[:, 0] + r[:, :1] * (t[:, 1] - t[:, 0]) + r[:, 1:] * (t[:, 2] - t[:, 0])
    return pos, pick


def scene_meshes(scene: Scene) -> dict[int, PartMesh]:
    return {i: part_mesh(p) for i, p in enumerate(scene.parts)}


def frame_from(normal: NDArray[np.float64], front_hint: NDArray[np.float64]) -> NDArray[np.float64]:
    """Columns (u, v, n): ``v`` = ``front_hint`` projected into the plane of ``normal``."""
    n = normal / np.linalg.norm(normal)
    v = front_hint - n * (front_hint @ n)
    if np.linalg.norm(v) < 1e-6:
        v = plane_basis(n)[:, 0]
    v = v / np.linalg.norm(v)
    u = np.cross(v, n)
    return np.stack([u, v, n], axis=1)


def min_rect_axes(
    points: NDArray[np.float64], n: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """In-plane axes of the minimum-area bounding rectangle of ``points`` seen along ``n``
    (rotating calipers over the convex hull): (3, 2) axes (major, minor) and their
    (2,) lengths. Edge-aligned, unlike principal axes of fan-triangulated tops."""
    basis = plane_basis(n)
    uv = points @ basis
    try:
        ring = uv[ConvexHull(uv).vertices]
    except (QhullError, ValueError):
        return basis, np.zeros(2)
    edges = np.roll(ring, -1, axis=0) - ring
    ang = np.arctan2(edges[:, 1], edges[:, 0]) % (np.pi / 2)
    d = np.stack([np.cos(ang), np.sin(ang)], axis=1)  # (k, 2) edge directions
    dp = np.stack([-d[:, 1], d[:, 0]], axis=1)
    a, b = ring @ d.T, ring @ dp.T  # (h, k)
    la, lb = a.max(axis=0) - a.min(axis=0), b.max(axis=0) - b.min(axis=0)
    k = int(np.argmin(la * lb + 1e-12 * np.arange(len(la))))
    ax = np.stack([basis @ d[k], basis @ dp[k]], axis=1)
    lens = np.array([la[k], lb[k]])
    if lens[1] > lens[0]:
        ax, lens = ax[:, ::-1], lens[::-1]
    return ax, lens


def principal_front(
    points: NDArray[np.float64], weights: NDArray[np.float64], n: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Minor axis of the bounding rectangle of ``points`` (the depth of a desk), sign toward
    +Z (then +X): a deterministic default front when the scene gives no cue. ``weights`` is
    unused, kept for symmetry with callers."""
    ax, lens = min_rect_axes(points, n)
    d = ax[:, 1]
    # Square outline: take the axis closer to world Z so the choice is stable.
    if lens[0] - lens[1] < 1e-3 * max(lens[0], 1e-12) and abs(ax[2, 0]) > abs(d[2]):
        d = ax[:, 0]
    if d[2] < -1e-9 or (abs(d[2]) <= 1e-9 and d[0] < 0):
        d = -d
    return d


def snap_to_axis_edge(
    front: NDArray[np.float64], axes_candidates: NDArray[np.float64]
) -> NDArray[np.float64]:
    """The candidate direction (columns, both signs) closest to ``front``."""
    cands = np.concatenate([axes_candidates, -axes_candidates], axis=1)
    return cands[:, int(np.argmax(front @ cands))]


def polygon(
    points: NDArray[np.float64], center: NDArray[np.float64], axes: NDArray[np.float64]
) -> tuple[NDArray[np.float64], float]:
    """Convex hull of ``points`` in the plane (center, axes[:, 2]): (k, 3) polygon, hull area."""
    uv = (points - center) @ axes[:, :2]
    try:
        hull = ConvexHull(uv)
    except (QhullError, ValueError):
        return np.zeros((0, 3)), 0.0
    ring = uv[hull.vertices]  # counter-clockwise in (u, v); u × v = n so CCW seen from above
    return center + ring @ axes[:, :2].T, float(hull.volume)


@dataclass(frozen=True)
class PartFrame:
    """Oriented bounding frame of a whole part: columns ``(u, v, up)`` with ``v`` the part's
    front (from its task plane or seat when it has one), ``center`` and ``half_extent`` of its
    vertices in that frame (metres)."""

    center: NDArray[np.float64]
    axes: NDArray[np.float64]
    half_extent: NDArray[np.float64]


def bounding_frame(m: PartMesh, front: NDArray[np.float64] | None) -> PartFrame:
    pts = m.tri.reshape(-1, 3)
    if front is None:
        front = principal_front(pts, np.repeat(m.areas, 3) + 1e-18, UP)
    v = front - UP * (front @ UP)
    if np.linalg.norm(v) < 1e-6:
        v = np.array([0.0, 0.0, 1.0])
    v = v / np.linalg.norm(v)
    axes = np.stack([np.cross(v, UP), v, UP], axis=1)
    local = pts @ axes
    lo, hi = local.min(axis=0), local.max(axis=0)
    return PartFrame(axes @ (0.5 * (lo + hi)), axes, np.maximum(0.5 * (hi - lo), 1e-6))


def two_sided_faces(vertices: NDArray, faces: NDArray) -> NDArray[np.bool_]:
    """Per face ``(T,)`` bool: another face of the mesh has the same three vertex positions
    (float32 bit for bit, −0.0 as 0.0, in any order) and a face normal pointing the other way
    — back-to-back faces, as real furniture meshes model a thin panel. Next to such a face
    the nearest face's side says nothing about inside (the core's collision term,
    ``TriMesh::two_sided`` in ``rust/core/src/scene/mesh.rs``, the metric's
    :func:`manipret.report.volume.trusted_signed_distance` and the twin use this rule).
    ``vertices (V, 3)`` m, ``faces (T, 3)`` int."""
    v = np.asarray(vertices, dtype=np.float32) + np.float32(0.0)
    f = np.asarray(faces, dtype=np.int64)
    out = np.zeros(len(f), dtype=bool)
    if not len(f):
        return out
    _, vid = np.unique(v.view(np.uint32).reshape(len(v), 3), axis=0, return_inverse=True)
    key = np.sort(vid.reshape(-1)[f], axis=1)
    _, group, count = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    group = group.reshape(-1)
    tri = v[f].astype(np.float64)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    for g in np.flatnonzero(count > 1):
        idx = np.flatnonzero(group == g)
        dots = n[idx] @ n[idx].T
        out[idx] = (dots < 0).any(axis=1)
    return out


def scene_two_sided(scene: Scene) -> list[NDArray[np.bool_]]:
    """:func:`two_sided_faces` of every part of ``scene``, cached on the scene."""
    return scene.cached(
        "two_sided_faces", lambda: [two_sided_faces(p.vertices, p.faces) for p in scene.parts]
    )
