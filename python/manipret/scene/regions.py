"""Task plane, support regions and sample points on furniture scenes (DESIGN.md §3.2).

Everything here runs once per scene, in vectorised NumPy (plus scipy's graph and hull
routines), on the world-space meshes of :class:`manipret.scene.scene.Scene` (metres, Y up).

Regions
-------
A *region* is a set of triangles of one part with a centre, a normal and an oriented frame
``axes`` whose columns are ``(u, v, n)``: ``n`` the area-weighted normal, ``v`` the in-plane
*front* direction (pointing out of the edge that faces the user, or out of the front of a
seat), ``u = v × n`` (so ``u × v = n``: right-handed). ``half_extent`` holds the half sizes of
the region's vertices along ``u``, ``v``, ``n`` about ``center``. Correspondence maps points
between regions through coordinates normalised by these half sizes.

Region kinds (sample labels, :data:`REGION_NAMES`): ``task_plane``, ``seat``, ``backrest``,
``floor``, ``other``.

Segmentation: vertices are welded (0.1 mm), triangles sharing an edge are linked when their
normals differ by less than an angle (``PLANAR_ANGLE`` for task planes, ``SMOOTH_ANGLE`` for
curved seats and backrests), connected components are taken, and components on the same
plane (normal within ``MERGE_ANGLE``, offset within ``MERGE_OFFSET``) that touch or nearly
touch (gap ``MERGE_GAP``) are merged: real meshes are often several coplanar pieces.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import ConvexHull, QhullError

from manipret.constants import UP
from manipret.errors import SceneError
from manipret.scene.scene import SCENE_CHECKS, Part, Scene

__all__ = [
    "REGION_NAMES",
    "Region",
    "TaskPlane",
    "SupportRegions",
    "SamplePoints",
    "task_plane",
    "support_regions",
    "sample_points",
    "part_frame",
    "check_task_surface",
]

#: Region labels of sample points; ``SamplePoints.region`` indexes this tuple.
REGION_NAMES: tuple[str, ...] = ("task_plane", "seat", "backrest", "floor", "other")


#: Task plane: reachable height band above the floor (m) and the largest tilt from up (deg).
TASK_HEIGHT = (0.4, 1.4)
TASK_MAX_TILT_DEG = 50.0
#: Free space wanted above a work surface (m), and rays per candidate to test it.
TASK_CLEARANCE = 0.30
CLEARANCE_RAYS = 64
#: Seat: height band (m), largest tilt (deg). Backrest: at least this far above the seat (m)
#: and within this horizontal distance of the seat's outline (m).
SEAT_HEIGHT = (0.3, 0.9)
SEAT_MAX_TILT_DEG = 35.0
BACKREST_MIN_RISE = 0.08
BACKREST_MAX_GAP = 0.15
#: Two candidate seats whose areas are within this ratio are reported as ambiguous.
AMBIGUITY_RATIO = 0.8
#: Segmentation tolerances (see module docstring).
PLANAR_ANGLE_DEG = 3.0
SMOOTH_ANGLE_DEG = 25.0
MERGE_ANGLE_DEG = 5.0
MERGE_OFFSET = 0.01
MERGE_GAP = 0.02
#: Task planes and seats smaller than this (m², a 20 cm square) are ignored as candidates;
#: backrests smaller than half of it.
MIN_REGION_AREA = 0.04
#: A task plane tilted more than this (deg) takes its front from the tilt direction.
TILT_FRONT_DEG = 5.0


@dataclass(frozen=True)
class Region:
    """A surface region of one part.

    Attributes
    ----------
    kind : one of :data:`REGION_NAMES`.
    part : index into ``scene.parts``; ``part_name`` its name.
    triangles : (m,) int32, indices into ``scene.parts[part].faces`` (may be empty for an
        override task plane that touches no triangle).
    center : (3,) float64, metres, area-weighted centroid (projected onto the plane for
        planar regions).
    normal : (3,) float64, unit, area-weighted mean normal.
    axes : (3, 3) float64, columns ``(u, v, n)``, right-handed orthonormal; ``v`` is the front.
    half_extent : (3,) float64, metres, half sizes along ``u, v, n`` about ``center``.
    area : float, m², sum of the triangle areas.
    front_source : how ``v`` was chosen: ``"tilt"``, ``"support"``, ``"task"``, ``"backrest"``,
        ``"override"`` or ``"default"`` (no cue: minor in-plane axis, sign toward +Z).
    """

    kind: str
    part: int
    part_name: str
    triangles: NDArray[np.int32]
    center: NDArray[np.float64]
    normal: NDArray[np.float64]
    axes: NDArray[np.float64]
    half_extent: NDArray[np.float64]
    area: float
    front_source: str = "default"

    @property
    def front(self) -> NDArray[np.float64]:
        """(3,) unit in-plane front direction (``axes[:, 1]``)."""
        return self.axes[:, 1]


@dataclass(frozen=True)
class TaskPlane:
    """The work surface of a scene.

    Attributes
    ----------
    center : (3,) float64, metres.
    normal : (3,) float64, unit, upward.
    polygon : (k, 3) float64, metres, boundary (convex hull of the region in its plane,
        counter-clockwise seen from above the plane).
    area : float, m², area of the region's triangles (hull area for a bare override).
    part : name of the task part.
    region : the :class:`Region` (frame, extents, triangles) used by correspondence.
    source : ``"detected"`` or ``"override"``.
    ambiguities : notes when another candidate scored nearly as well (reported, not hidden).
    """

    center: NDArray[np.float64]
    normal: NDArray[np.float64]
    polygon: NDArray[np.float64]
    area: float
    part: str
    region: Region
    source: str = "detected"
    ambiguities: tuple[str, ...] = ()

    @property
    def front(self) -> NDArray[np.float64]:
        """(3,) unit in-plane direction out of the edge that faces the user."""
        return self.region.front


@dataclass(frozen=True)
class SupportRegions:
    """Seats, backrests and floor of a scene.

    Attributes
    ----------
    seats : one :class:`Region` per support part that has a seat, primary seat first
        (nearest to the task plane when there is one, else largest).
    backrests : backrest regions, keyed by support part index.
    floor : the floor region (the part named ``"floor"``), or ``None``.
    ambiguities : human-readable notes on choices that were close (e.g. two seats of
        similar size on one part); empty when every choice was clear.
    """

    seats: list[Region]
    backrests: dict[int, Region]
    floor: Region | None
    ambiguities: list[str] = field(default_factory=list)

    def seat_of(self, part: int) -> Region | None:
        """The seat region of support part ``part``, or ``None``."""
        for s in self.seats:
            if s.part == part:
                return s
        return None


@dataclass(frozen=True)
class SamplePoints:
    """Sample points on a scene's surfaces.

    Attributes
    ----------
    positions : (n, 3) float32, metres, C-contiguous.
    normals : (n, 3) float32, unit outward face normals.
    frames : (n, 3, 3) float32, columns ``(tangent, bitangent, normal)``, right-handed
        orthonormal ``R_i``; the tangent is the region's (or part's) ``u`` axis projected onto
        the tangent plane, so it transfers consistently between scenes.
    part : (n,) int32, index into ``scene.parts``.
    region : (n,) int32, index into ``names``.
    triangle : (n,) int32, index into ``scene.parts[part].faces``.
    names : region names (:data:`REGION_NAMES`).
    count_by_region : how many points each region kind received.
    seed : the seed used.
    """

    positions: NDArray[np.float32]
    normals: NDArray[np.float32]
    frames: NDArray[np.float32]
    part: NDArray[np.int32]
    region: NDArray[np.int32]
    triangle: NDArray[np.int32]
    names: tuple[str, ...] = REGION_NAMES
    count_by_region: dict[str, int] = field(default_factory=dict)
    seed: int = 0

    def __len__(self) -> int:
        return len(self.positions)


# ---------------------------------------------------------------------------------------------
# mesh helpers


@dataclass
class _Mesh:
    """Per-part derived data, computed once."""

    tri: NDArray[np.float64]  # (T, 3, 3) triangle corners
    normals: NDArray[np.float64]  # (T, 3) unit (zero for degenerate triangles)
    areas: NDArray[np.float64]  # (T,)
    centers: NDArray[np.float64]  # (T, 3)
    adjacency: NDArray[np.int64]  # (E, 2) pairs of triangles sharing an edge


def _mesh(part: Part) -> _Mesh:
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
    return _Mesh(tri, normals, areas, tri.mean(axis=1), adjacency)


def _components(mesh: _Mesh, mask: NDArray[np.bool_], angle_deg: float) -> list[NDArray[np.int64]]:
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


def _mean_normal(mesh: _Mesh, tris: NDArray[np.int64]) -> NDArray[np.float64]:
    n = (mesh.normals[tris] * mesh.areas[tris, None]).sum(axis=0)
    return n / max(float(np.linalg.norm(n)), 1e-12)


def _plane_basis(n: NDArray[np.float64]) -> NDArray[np.float64]:
    """(3, 2) deterministic in-plane basis of normal ``n`` (first axis from world X or Z)."""
    ref = np.array([0.0, 0.0, 1.0]) if abs(n[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    a = ref - n * (ref @ n)
    a /= np.linalg.norm(a)
    return np.stack([a, np.cross(n, a)], axis=1)


def _merge_coplanar(
    mesh: _Mesh, comps: list[NDArray[np.int64]], angle_deg: float, offset: float, gap: float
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


def _ray_hits_within(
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


def _area_sample(
    rng: np.random.Generator, mesh: _Mesh, tris: NDArray[np.int64], n: int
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


# ---------------------------------------------------------------------------------------------
# region construction


def _floor_height(scene: Scene) -> float:
    if scene.floor is not None:
        return float(scene.floor)
    ys = [float(p.vertices[:, 1].min()) for p in scene.parts]
    return min(ys) if ys else 0.0


def _frame_from(
    normal: NDArray[np.float64], front_hint: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Columns (u, v, n): ``v`` = ``front_hint`` projected into the plane of ``normal``."""
    n = normal / np.linalg.norm(normal)
    v = front_hint - n * (front_hint @ n)
    if np.linalg.norm(v) < 1e-6:
        v = _plane_basis(n)[:, 0]
    v = v / np.linalg.norm(v)
    u = np.cross(v, n)
    return np.stack([u, v, n], axis=1)


def _min_rect_axes(
    points: NDArray[np.float64], n: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """In-plane axes of the minimum-area bounding rectangle of ``points`` seen along ``n``
    (rotating calipers over the convex hull): (3, 2) axes (major, minor) and their
    (2,) lengths. Edge-aligned, unlike principal axes of fan-triangulated tops."""
    basis = _plane_basis(n)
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


def _principal_front(
    points: NDArray[np.float64], weights: NDArray[np.float64], n: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Minor axis of the bounding rectangle of ``points`` (the depth of a desk), sign toward
    +Z (then +X): a deterministic default front when the scene gives no cue. ``weights`` is
    unused, kept for symmetry with callers."""
    ax, lens = _min_rect_axes(points, n)
    d = ax[:, 1]
    # Square outline: take the axis closer to world Z so the choice is stable.
    if lens[0] - lens[1] < 1e-3 * max(lens[0], 1e-12) and abs(ax[2, 0]) > abs(d[2]):
        d = ax[:, 0]
    if d[2] < -1e-9 or (abs(d[2]) <= 1e-9 and d[0] < 0):
        d = -d
    return d


def _snap_to_axis_edge(
    front: NDArray[np.float64], axes_candidates: NDArray[np.float64]
) -> NDArray[np.float64]:
    """The candidate direction (columns, both signs) closest to ``front``."""
    cands = np.concatenate([axes_candidates, -axes_candidates], axis=1)
    return cands[:, int(np.argmax(front @ cands))]


def _make_region(
    kind: str,
    scene: Scene,
    part: int,
    mesh: _Mesh,
    tris: NDArray[np.int64],
    front_hint: NDArray[np.float64] | None,
    front_source: str,
    planar: bool,
) -> Region:
    n = _mean_normal(mesh, tris)
    pts = mesh.tri[tris].reshape(-1, 3)
    w = np.repeat(mesh.areas[tris], 3) + 1e-18
    if front_hint is None:
        front_hint = _principal_front(pts, w, n)
        front_source = "default"
    else:
        # Align the front with the region's own principal edges (the desk's front edge).
        hint = front_hint - n * (front_hint @ n)
        if np.linalg.norm(hint) > 1e-6:
            front_hint = _snap_to_axis_edge(hint / np.linalg.norm(hint), _min_rect_axes(pts, n)[0])
    axes = _frame_from(n, front_hint)
    c = np.average(mesh.centers[tris], axis=0, weights=mesh.areas[tris] + 1e-18)
    local = (pts - c) @ axes
    lo, hi = local.min(axis=0), local.max(axis=0)
    mid = 0.5 * (lo + hi)
    mid[2] = 0.0 if planar else mid[2]
    center = c + axes @ mid
    half = np.maximum(0.5 * (hi - lo), 1e-6)
    return Region(
        kind=kind,
        part=part,
        part_name=scene.parts[part].name,
        triangles=np.ascontiguousarray(tris, dtype=np.int32),
        center=center,
        normal=n,
        axes=axes,
        half_extent=half,
        area=float(mesh.areas[tris].sum()),
        front_source=front_source,
    )


def _polygon(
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


def _task_candidates(
    scene: Scene, meshes: dict[int, _Mesh], floor_y: float
) -> list[tuple[int, NDArray[np.int64]]]:
    cos_tilt = np.cos(np.radians(TASK_MAX_TILT_DEG))
    out: list[tuple[int, NDArray[np.int64]]] = []
    for pi in scene.parts_with_role("task"):
        m = meshes[pi]
        up = (m.normals @ UP >= cos_tilt) & (m.areas > 0)
        comps = _components(m, up, PLANAR_ANGLE_DEG)
        comps = _merge_coplanar(m, comps, MERGE_ANGLE_DEG, MERGE_OFFSET, MERGE_GAP)
        for c in comps:
            area = m.areas[c].sum()
            h = np.average(m.centers[c, 1], weights=m.areas[c]) - floor_y
            if area >= MIN_REGION_AREA and TASK_HEIGHT[0] <= h <= TASK_HEIGHT[1]:
                out.append((pi, c))
    return out


def _clear_fraction(
    scene: Scene,
    meshes: dict[int, _Mesh],
    part: int,
    tris: NDArray[np.int64],
    normal: NDArray[np.float64],
    seed: int = 0,
) -> float:
    """Fraction of points of the region with no triangle of the scene within
    ``TASK_CLEARANCE`` along the region's normal (headroom for the hands)."""
    m = meshes[part]
    pts, _ = _area_sample(np.random.default_rng(seed), m, tris, CLEARANCE_RAYS)
    origins = pts + normal * 1e-3
    others = []
    for pi, om in meshes.items():
        if scene.parts[pi].name == "floor":
            continue
        keep = np.ones(len(om.areas), dtype=bool)
        if pi == part:
            keep[tris] = False
        others.append(om.tri[keep])
    blocked = _ray_hits_within(origins, normal, np.concatenate(others), TASK_CLEARANCE)
    return float(1.0 - blocked.mean())


def _meshes(scene: Scene) -> dict[int, _Mesh]:
    return {i: _mesh(p) for i, p in enumerate(scene.parts)}


def _override_plane(scene: Scene, meshes: dict[int, _Mesh], pi: int) -> TaskPlane:
    part = scene.parts[pi]
    ov = part.task_plane or {}
    try:
        point = np.asarray(ov["point"], dtype=np.float64).reshape(3)
        normal = np.asarray(ov["normal"], dtype=np.float64).reshape(3)
    except (KeyError, ValueError) as exc:
        raise SceneError(
            f"part {part.name!r}: field 'task_plane': needs 'point' and 'normal' (3 numbers each): {exc}"
        ) from exc
    nn = float(np.linalg.norm(normal))
    if not np.all(np.isfinite(point)) or not np.isfinite(nn) or nn < 1e-9:
        raise SceneError(
            f"part {part.name!r}: field 'task_plane': point and normal must be finite, normal non-zero"
        )
    normal = normal / nn
    m = meshes[pi]
    near = (
        (np.abs((m.centers - point) @ normal) < 0.02)
        & (m.normals @ normal > np.cos(np.radians(25.0)))
        & (m.areas > 0)
    )
    tris = np.flatnonzero(near)
    hint, src = _front_hint(scene, meshes, point, normal)
    if len(tris):
        reg = _make_region("task_plane", scene, pi, m, tris, hint, src, planar=True)
        # The override's point and normal win over the fitted ones.
        axes = _frame_from(normal, reg.front)
        reg = Region(
            "task_plane",
            pi,
            part.name,
            reg.triangles,
            point,
            normal,
            axes,
            reg.half_extent,
            reg.area,
            "override",
        )
        poly, _ = _polygon(m.tri[tris].reshape(-1, 3), point, axes)
        return TaskPlane(point, normal, poly, reg.area, part.name, reg, "override")
    # A virtual plane touching no triangle: outline is the part's shadow on it.
    axes = _frame_from(normal, hint if hint is not None else _plane_basis(normal)[:, 1])
    poly, area = _polygon(m.tri.reshape(-1, 3), point, axes)
    local = (poly - point) @ axes if len(poly) else np.zeros((1, 3))
    half = np.maximum(np.abs(local).max(axis=0), 1e-6)
    reg = Region(
        "task_plane",
        pi,
        part.name,
        np.zeros(0, np.int32),
        point,
        normal,
        axes,
        half,
        area,
        "override",
    )
    return TaskPlane(point, normal, poly, area, part.name, reg, "override")


def _front_hint(
    scene: Scene, meshes: dict[int, _Mesh], center: NDArray[np.float64], normal: NDArray[np.float64]
) -> tuple[NDArray[np.float64] | None, str]:
    """Front of a task plane: downhill for a tilted top, else toward the nearest support
    part (the chair stands in front of the desk); ``None`` when there is no cue."""
    horiz = normal - UP * (normal @ UP)
    if (
        np.degrees(np.arccos(np.clip(normal @ UP, -1, 1))) > TILT_FRONT_DEG
        and np.linalg.norm(horiz) > 1e-6
    ):
        return horiz / np.linalg.norm(horiz), "tilt"
    best: tuple[float, NDArray[np.float64]] | None = None
    for pi in scene.parts_with_role("support"):
        if scene.parts[pi].name == "floor":
            continue
        m = meshes[pi]
        c = np.average(m.centers, axis=0, weights=m.areas + 1e-18)
        d = c - center
        d -= UP * (d @ UP)
        dist = float(np.linalg.norm(d))
        if dist > 1e-6 and (best is None or dist < best[0]):
            best = (dist, d / dist)
    if best is not None:
        return best[1], "support"
    return None, "default"


def task_plane(scene: Scene, *, _meshes_cache: dict[int, _Mesh] | None = None) -> TaskPlane:
    """The work surface of ``scene``.

    The largest planar region of the task part(s) that faces up (tilt up to
    ``TASK_MAX_TILT_DEG``: drafting tops count), lies ``TASK_HEIGHT`` above the floor and has
    free space above it: candidates are ranked by area × the fraction of the region with no
    triangle within ``TASK_CLEARANCE`` along the normal (a shelf above the work surface, or the
    desk top above a drawer, blocks only what it covers). A part's ``task_plane`` override
    (``{"point", "normal"}``) wins when given.

    Raises
    ------
    SceneError
        no task part, or a task part with no upward surface at reach height (names the part and
        the field).
    """
    meshes = _meshes_cache if _meshes_cache is not None else _meshes(scene)
    task_parts = scene.parts_with_role("task")
    if not task_parts:
        raise SceneError(f"scene {scene.name!r}: field 'role': no part has role 'task'")
    for pi in task_parts:
        if scene.parts[pi].task_plane is not None:
            return _override_plane(scene, meshes, pi)
    floor_y = _floor_height(scene)
    cands = _task_candidates(scene, meshes, floor_y)
    if not cands:
        names = ", ".join(repr(scene.parts[i].name) for i in task_parts)
        raise SceneError(
            f"scene {scene.name!r}: part {names}: field 'mesh': no upward-facing planar surface "
            f"(tilt <= {TASK_MAX_TILT_DEG:g} deg, area >= {MIN_REGION_AREA:g} m^2) at "
            f"{TASK_HEIGHT[0]:g}-{TASK_HEIGHT[1]:g} m above the floor; give a 'task_plane' override"
        )
    # Rank by area first, then test clearance only on the few largest candidates.
    cands.sort(key=lambda c: -float(meshes[c[0]].areas[c[1]].sum()))
    scored = []
    for k, (pi, tris) in enumerate(cands[:8]):
        n = _mean_normal(meshes[pi], tris)
        free = _clear_fraction(scene, meshes, pi, tris, n, seed=k)
        scored.append((float(meshes[pi].areas[tris].sum()) * free, k))
    ranked = sorted(scored, key=lambda s: (-s[0], s[1]))
    best = ranked[0][1]
    notes: tuple[str, ...] = ()
    if len(ranked) > 1 and ranked[1][0] >= AMBIGUITY_RATIO * ranked[0][0] > 0:
        (p0, t0), (p1, t1) = cands[best], cands[ranked[1][1]]
        h0 = float(np.average(meshes[p0].centers[t0, 1], weights=meshes[p0].areas[t0]))
        h1 = float(np.average(meshes[p1].centers[t1, 1], weights=meshes[p1].areas[t1]))
        notes = (
            f"two candidate task planes score alike: {scene.parts[p0].name!r} at {h0:.3f} m "
            f"and {scene.parts[p1].name!r} at {h1:.3f} m (free area {ranked[0][0]:.3f} vs "
            f"{ranked[1][0]:.3f} m^2); took the first",
        )
    pi, tris = cands[best]
    m = meshes[pi]
    n = _mean_normal(m, tris)
    c = np.average(m.centers[tris], axis=0, weights=m.areas[tris])
    hint, src = _front_hint(scene, meshes, c, n)
    reg = _make_region("task_plane", scene, pi, m, tris, hint, src, planar=True)
    poly, _ = _polygon(m.tri[tris].reshape(-1, 3), reg.center, reg.axes)
    return TaskPlane(
        reg.center, reg.normal, poly, reg.area, scene.parts[pi].name, reg, "detected", notes
    )


def support_regions(
    scene: Scene,
    *,
    _meshes_cache: dict[int, _Mesh] | None = None,
    _task: TaskPlane | None | str = "auto",
) -> SupportRegions:
    """Seats, backrests and the floor of ``scene``.

    Seat of a support part: the largest smooth upward region (tilt <= ``SEAT_MAX_TILT_DEG``)
    whose centre is ``SEAT_HEIGHT`` above the floor. Backrest: the largest smooth near-vertical
    region whose centre is at least ``BACKREST_MIN_RISE`` above the seat, within
    ``BACKREST_MAX_GAP`` of the seat's outline, and whose normal faces the seat centre. The
    seat's front is away from its backrest, or toward the task plane when it has none. The
    part named ``"floor"`` is the floor region. Close calls are listed in ``ambiguities``.
    """
    meshes = _meshes_cache if _meshes_cache is not None else _meshes(scene)
    floor_y = _floor_height(scene)
    notes: list[str] = []
    tp_center: NDArray[np.float64] | None = None
    if isinstance(_task, TaskPlane):
        tp_center = _task.center
    elif _task == "auto":
        try:
            tp_center = scene.task_plane(_meshes_cache=meshes).center
        except SceneError:
            tp_center = None
    seats: list[Region] = []
    backs: dict[int, Region] = {}
    floor: Region | None = None
    for pi in scene.parts_with_role("support"):
        part = scene.parts[pi]
        m = meshes[pi]
        if part.name == "floor":
            tris = np.flatnonzero((m.areas > 0) & (m.normals @ UP > 0.9))
            if len(tris) == 0:
                notes.append(f"part {part.name!r}: floor has no upward triangle; not used")
                continue
            floor = _make_region(
                "floor", scene, pi, m, tris, np.array([0.0, 0.0, 1.0]), "default", planar=True
            )
            continue
        up = (m.normals @ UP >= np.cos(np.radians(SEAT_MAX_TILT_DEG))) & (m.areas > 0)
        comps = _components(m, up, SMOOTH_ANGLE_DEG)
        comps = _merge_coplanar(m, comps, 15.0, 0.03, 0.03)
        cand = []
        for c in comps:
            h = np.average(m.centers[c, 1], weights=m.areas[c]) - floor_y
            a = float(m.areas[c].sum())
            if a >= MIN_REGION_AREA and SEAT_HEIGHT[0] <= h <= SEAT_HEIGHT[1]:
                cand.append((a, c))
        if not cand:
            notes.append(
                f"part {part.name!r}: no seat (no upward surface {SEAT_HEIGHT[0]:g}-{SEAT_HEIGHT[1]:g} m above the floor)"
            )
            continue
        cand.sort(key=lambda x: -x[0])
        if len(cand) > 1 and cand[1][0] >= AMBIGUITY_RATIO * cand[0][0]:
            notes.append(
                f"part {part.name!r}: two candidate seats of similar area "
                f"({cand[0][0]:.3f} and {cand[1][0]:.3f} m^2); took the larger"
            )
        seat_tris = cand[0][1]
        seat_c = np.average(m.centers[seat_tris], axis=0, weights=m.areas[seat_tris])
        seat_pts = m.tri[seat_tris].reshape(-1, 3)
        lo, hi = seat_pts.min(axis=0), seat_pts.max(axis=0)
        # Backrest candidates: smooth, near-vertical (reclined up to ~37 deg), above the seat.
        ny = m.normals @ UP
        side = (ny > -0.3) & (ny < 0.6) & (m.areas > 0) & (m.centers[:, 1] > seat_c[1] + 0.02)
        bcand = []
        for c in _components(m, side, SMOOTH_ANGLE_DEG):
            a = float(m.areas[c].sum())
            if a < MIN_REGION_AREA / 2:
                continue
            bc = np.average(m.centers[c], axis=0, weights=m.areas[c])
            bn = _mean_normal(m, c)
            to_seat = seat_c - bc
            to_seat[1] = 0.0
            gap = np.maximum(np.maximum(lo - bc, bc - hi), 0.0)[[0, 2]].max()
            facing = (
                np.linalg.norm(to_seat) > 1e-6 and (bn @ to_seat) / np.linalg.norm(to_seat) > 0.5
            )
            if bc[1] >= seat_c[1] + BACKREST_MIN_RISE and gap <= BACKREST_MAX_GAP and facing:
                bcand.append((a, c, bn))
        seat_front: NDArray[np.float64] | None
        if bcand:
            bcand.sort(key=lambda x: -x[0])
            if len(bcand) > 1 and bcand[1][0] >= AMBIGUITY_RATIO * bcand[0][0]:
                notes.append(
                    f"part {part.name!r}: two candidate backrests of similar area; took the larger"
                )
            bn = bcand[0][2]
            seat_front = np.array([bn[0], 0.0, bn[2]])
            src = "backrest"
            br = _make_region("backrest", scene, pi, m, bcand[0][1], UP, "default", planar=False)
            # Backrest frame: v = up along the backrest, n = its normal (toward the sitter).
            backs[pi] = br
        elif tp_center is not None:
            seat_front = tp_center - seat_c
            seat_front[1] = 0.0
            src = "task"
        else:
            seat_front, src = None, "default"
        if seat_front is not None and np.linalg.norm(seat_front) < 1e-6:
            seat_front, src = None, "default"
        seats.append(_make_region("seat", scene, pi, m, seat_tris, seat_front, src, planar=False))
    if tp_center is not None:
        seats.sort(key=lambda s: float(np.linalg.norm((s.center - tp_center)[[0, 2]])))
        if len(seats) > 1:
            d = [float(np.linalg.norm((s.center - tp_center)[[0, 2]])) for s in seats[:2]]
            if d[1] - d[0] < 0.1:
                notes.append(
                    f"seats on {seats[0].part_name!r} and {seats[1].part_name!r} are about as near the "
                    f"task plane ({d[0]:.2f} vs {d[1]:.2f} m); took {seats[0].part_name!r} as primary"
                )
    else:
        seats.sort(key=lambda s: -s.area)
    return SupportRegions(seats, backs, floor, notes)


@dataclass(frozen=True)
class PartFrame:
    """Oriented bounding frame of a whole part: columns ``(u, v, up)`` with ``v`` the part's
    front (from its task plane or seat when it has one), ``center`` and ``half_extent`` of its
    vertices in that frame (metres)."""

    center: NDArray[np.float64]
    axes: NDArray[np.float64]
    half_extent: NDArray[np.float64]


def part_frame(scene: Scene, part: int, front: NDArray[np.float64] | None) -> PartFrame:
    """The bounding frame of ``scene.parts[part]`` whose front is ``front`` projected to the
    horizontal (default: the minor horizontal principal axis, sign toward +Z)."""
    m = _mesh(scene.parts[part])
    return _part_frame(m, front)


def _part_frame(m: _Mesh, front: NDArray[np.float64] | None) -> PartFrame:
    pts = m.tri.reshape(-1, 3)
    if front is None:
        front = _principal_front(pts, np.repeat(m.areas, 3) + 1e-18, UP)
    v = front - UP * (front @ UP)
    if np.linalg.norm(v) < 1e-6:
        v = np.array([0.0, 0.0, 1.0])
    v = v / np.linalg.norm(v)
    axes = np.stack([np.cross(v, UP), v, UP], axis=1)
    local = pts @ axes
    lo, hi = local.min(axis=0), local.max(axis=0)
    return PartFrame(axes @ (0.5 * (lo + hi)), axes, np.maximum(0.5 * (hi - lo), 1e-6))


# ---------------------------------------------------------------------------------------------
# sampling

#: Share of the sample count each region kind receives (absent kinds pass their share on);
#: within a kind, points are area-even.
SAMPLE_SHARES: dict[str, float] = {
    "task_plane": 0.3,
    "seat": 0.2,
    "backrest": 0.1,
    "floor": 0.1,
    "other": 0.3,
}
#: Floor samples are kept within this margin (m) of the furniture's horizontal bounds.
FLOOR_MARGIN = 0.6


def tangent_frames(
    normals: NDArray[np.float64], u_axis: NDArray[np.float64]
) -> NDArray[np.float64]:
    """(n, 3, 3) frames with columns (tangent, bitangent, normal): tangent = ``u_axis``
    ((n, 3) or (3,)) projected onto each tangent plane; falls back to world Y, then X, where
    ``u_axis`` is (nearly) parallel to the normal."""
    n = normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    u = np.broadcast_to(u_axis, n.shape).astype(np.float64)
    t = u - n * np.einsum("ij,ij->i", u, n)[:, None]
    for fallback in (UP, np.array([1.0, 0.0, 0.0])):
        bad = np.linalg.norm(t, axis=1) < 1e-3
        if not bad.any():
            break
        t[bad] = fallback - n[bad] * (n[bad] @ fallback)[:, None]
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    b = np.cross(n, t)
    return np.stack([t, b, n], axis=2)


@dataclass
class _SceneRegions:
    """Everything correspondence and sampling need about one scene."""

    meshes: dict[int, _Mesh]
    task: TaskPlane | None
    support: SupportRegions
    part_frames: dict[int, PartFrame]
    labels: dict[
        int, NDArray[np.int32]
    ]  # per part: (T,) region index into REGION_NAMES, -1: never sampled
    regions: dict[tuple[int, str], Region]  # (part, kind) -> region (kind != "other")
    notes: list[str]


def analyse(scene: Scene) -> _SceneRegions:
    """Task plane, support regions, part frames and per-triangle region labels of ``scene``."""
    meshes = _meshes(scene)
    notes: list[str] = []
    try:
        found = scene.task_plane(_meshes_cache=meshes)  # cached on the scene
        notes.extend(found.ambiguities)
        tp: TaskPlane | None = found
    except SceneError as exc:
        if scene.parts_with_role("task"):
            raise
        tp = None
        notes.append(str(exc))
    sup = support_regions(scene, _meshes_cache=meshes, _task=tp)
    notes.extend(sup.ambiguities)
    regions: dict[tuple[int, str], Region] = {}
    if tp is not None:
        regions[(tp.region.part, "task_plane")] = tp.region
    for s in sup.seats:
        regions[(s.part, "seat")] = s
    for pi, b in sup.backrests.items():
        regions[(pi, "backrest")] = b
    if sup.floor is not None:
        regions[(sup.floor.part, "floor")] = sup.floor
    labels: dict[int, NDArray[np.int32]] = {}
    frames: dict[int, PartFrame] = {}
    for pi, m in meshes.items():
        # The floor part is only its upward faces (a floor slab's sides are never sampled).
        base = -1 if scene.parts[pi].name == "floor" else REGION_NAMES.index("other")
        lab = np.full(len(m.areas), base, dtype=np.int32)
        front = None
        for (rp, kind), r in regions.items():
            if rp == pi:
                lab[r.triangles] = REGION_NAMES.index(kind)
                if kind in ("task_plane", "seat") and r.front_source != "default":
                    front = r.front
        labels[pi] = lab
        frames[pi] = _part_frame(m, front)
    return _SceneRegions(meshes, tp, sup, frames, labels, regions, notes)


def sample_points(
    scene: Scene, count: int, seed: int = 0, *, _analysis: _SceneRegions | None = None
) -> SamplePoints:
    """``count`` sample points on the surfaces of ``scene``, seeded.

    The count is split between region kinds by :data:`SAMPLE_SHARES` (task plane 30 %, seats
    20 %, backrests 10 %, floor 10 %, everything else 30 %; a kind the scene lacks passes its
    share on pro rata), then between the regions of a kind by area; inside a region points are
    uniform by area. Floor points stay within ``FLOOR_MARGIN`` of the furniture. Degenerate
    triangles are never sampled. Same ``seed`` and scene → same points; each (kind, part)
    draws from its own seeded stream.

    Returns
    -------
    SamplePoints (arrays float32 / int32, C-contiguous).
    """
    if int(count) <= 0:
        raise SceneError(f"scene {scene.name!r}: field 'count': must be positive, got {count}")
    count = int(count)
    an = _analysis if _analysis is not None else analyse(scene)
    # Triangles of each kind, per part.
    groups: dict[str, list[tuple[int, NDArray[np.int64]]]] = {k: [] for k in REGION_NAMES}
    for pi, lab in an.labels.items():
        m = an.meshes[pi]
        for ki, kind in enumerate(REGION_NAMES):
            tris = np.flatnonzero((lab == ki) & (m.areas > 0))
            if len(tris):
                groups[kind].append((pi, tris))
    furn = [p for p in scene.parts if p.name != "floor"]
    if furn:
        allv = np.concatenate([p.vertices for p in furn]).astype(np.float64)
        box_lo, box_hi = allv.min(axis=0) - FLOOR_MARGIN, allv.max(axis=0) + FLOOR_MARGIN
    else:
        box_lo, box_hi = np.full(3, -np.inf), np.full(3, np.inf)
    present = {k: v for k, v in SAMPLE_SHARES.items() if groups[k]}
    total = sum(present.values())
    # Integer split by largest remainder (deterministic).
    kinds = list(present)
    raw = np.array([present[k] / total * count for k in kinds]) if kinds else np.zeros(0)
    alloc = np.floor(raw).astype(int)
    for i in np.argsort(-(raw - alloc), kind="stable")[: count - int(alloc.sum())]:
        alloc[i] += 1
    pos_l, tri_l, part_l, reg_l, u_l = [], [], [], [], []
    counts: dict[str, int] = {k: 0 for k in REGION_NAMES}
    for kind, n_kind in zip(kinds, alloc, strict=True):
        areas = np.array([an.meshes[pi].areas[t].sum() for pi, t in groups[kind]])
        sub = np.floor(areas / areas.sum() * n_kind).astype(int)
        for i in np.argsort(-(areas / areas.sum() * n_kind - sub), kind="stable")[
            : n_kind - int(sub.sum())
        ]:
            sub[i] += 1
        for (pi, tris), n in zip(groups[kind], sub, strict=True):
            m = an.meshes[pi]
            # One stream per (region kind, part): a change elsewhere never moves these points.
            rng = np.random.default_rng([int(seed), REGION_NAMES.index(kind), pi])
            if kind == "floor":
                pos, tri = _floor_sample(rng, m, tris, int(n), box_lo, box_hi)
            else:
                pos, tri = _area_sample(rng, m, tris, int(n))
            reg = an.regions.get((pi, kind))
            u = reg.axes[:, 0] if reg is not None else an.part_frames[pi].axes[:, 0]
            pos_l.append(pos)
            tri_l.append(tri)
            part_l.append(np.full(len(pos), pi))
            reg_l.append(np.full(len(pos), REGION_NAMES.index(kind)))
            u_l.append(np.broadcast_to(u, pos.shape))
            counts[kind] += len(pos)
    pos = np.concatenate(pos_l) if pos_l else np.zeros((0, 3))
    tri = np.concatenate(tri_l).astype(np.int64) if tri_l else np.zeros(0, np.int64)
    part = np.concatenate(part_l).astype(np.int64) if part_l else np.zeros(0, np.int64)
    normals = np.zeros_like(pos)
    for pi in np.unique(part):
        sel = part == pi
        normals[sel] = an.meshes[int(pi)].normals[tri[sel]]
    frames = tangent_frames(normals, np.concatenate(u_l) if u_l else np.zeros((0, 3)))
    f32 = np.float32
    return SamplePoints(
        positions=np.ascontiguousarray(pos, dtype=f32),
        normals=np.ascontiguousarray(frames[:, :, 2], dtype=f32),
        frames=np.ascontiguousarray(frames, dtype=f32),
        part=np.ascontiguousarray(part, dtype=np.int32),
        region=np.ascontiguousarray(
            np.concatenate(reg_l) if reg_l else np.zeros(0), dtype=np.int32
        ),
        triangle=np.ascontiguousarray(tri, dtype=np.int32),
        names=REGION_NAMES,
        count_by_region=counts,
        seed=int(seed),
    )


def _floor_sample(
    rng: np.random.Generator,
    m: _Mesh,
    tris: NDArray[np.int64],
    n: int,
    lo: NDArray[np.float64],
    hi: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Area-even floor points inside the horizontal box [lo, hi] (rejection, bounded). The
    batch grows with the observed acceptance rate: the automatic floor is 20 m square and the
    box a few metres, so a fixed batch would come back short."""
    keep_p, keep_t, have, drawn = [], [], 0, 0
    for _ in range(50):
        if have >= n:
            break
        need = n - have
        rate = have / drawn if have else 0.0
        batch = max(4 * need, 16) if rate == 0 else int(min(1.5 * need / rate + 16, 4_000_000))
        if drawn and not have:
            batch = min(max(batch, 4 * drawn), 4_000_000)  # nothing accepted yet: widen
        p, t = _area_sample(rng, m, tris, batch)
        drawn += batch
        ok = np.all((p[:, [0, 2]] >= lo[[0, 2]]) & (p[:, [0, 2]] <= hi[[0, 2]]), axis=1)
        keep_p.append(p[ok])
        keep_t.append(t[ok])
        have += int(ok.sum())
    if not keep_p:
        return np.zeros((0, 3)), np.zeros(0, np.int64)
    return np.concatenate(keep_p)[:n], np.concatenate(keep_t)[:n]


def check_task_surface(scene: Scene) -> None:
    """Scene check (in :data:`manipret.scene.scene.SCENE_CHECKS`): every scene with a task part has
    a usable task plane (an upward surface at reach height, or an override). Raises the
    SceneError of :func:`task_plane`, which names the part and the field; the plane found is
    cached on the scene, so loading a file computes it once."""
    if scene.parts_with_role("task"):
        scene.task_plane()


# Registered once (a module reload replaces the old function rather than adding a second).
SCENE_CHECKS[:] = [
    c for c in SCENE_CHECKS if (c.__module__, c.__qualname__) != (__name__, "check_task_surface")
]
SCENE_CHECKS.append(check_task_surface)
