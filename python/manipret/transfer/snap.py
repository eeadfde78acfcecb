"""Closest points on a triangle soup: the snapping step of correspondence (DESIGN.md §3.2).

:func:`snap_to_surface` answers with the Rust core's BVH (the soup as one
:class:`manipret.scene.scene.Part`, :meth:`Part.closest_points`) when that is faster, or with
:func:`snap_to_surface_numpy`; both give the same answer, ties included. Metres, float64.
"""

from __future__ import annotations

import numpy as np
import trimesh
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from manipret.errors import InputError, SceneError
from manipret.scene.scene import Part

__all__ = [
    "CORE_MIN_POINTS",
    "CORE_MIN_PAIRS",
    "TIE_DISTANCE",
    "snap_to_surface",
    "snap_to_surface_numpy",
]


#: ``method="auto"`` of :func:`snap_to_surface` uses the Rust core from this many points and
#: point × triangle pairs on; below, building the BVH (~1 ms) costs more than it saves
#: (measured on the bundled office/drafting correspondence: 900 × 2 is 10 % slower on the
#: core, 600 × 32 1.6x and 682 × 9907 1.5x faster).
CORE_MIN_POINTS = 100
CORE_MIN_PAIRS = 5_000
#: Distances are compared in buckets of this size (m); a tie is broken by the expected normal.
TIE_DISTANCE = 1e-6


def snap_to_surface(
    points: ArrayLike,
    triangles: ArrayLike,
    normals: ArrayLike | None = None,
    *,
    method: str = "auto",
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64]]:
    """Closest point on a triangle soup for each query point.

    Parameters
    ----------
    points : (n, 3) metres.
    triangles : (m, 3, 3) metres, m >= 1.
    normals : optional (n, 3) expected normals: among triangles equally close (same µm:
        back-to-back duplicates, shared edges and vertices) the one whose normal agrees best
        wins, then the lowest index.
    method : ``"core"`` (Rust BVH closest-point query on the soup as one part, :meth:`Part.closest_points`), ``"numpy"``
        (:func:`snap_to_surface_numpy`) or ``"auto"``: the core from ``CORE_MIN_POINTS``
        points and ``CORE_MIN_PAIRS`` point × triangle pairs on, where it is faster.

    Returns
    -------
    closest : (n, 3) float64, triangle : (n,) int64 index into ``triangles``,
    distance : (n,) float64.

    Both methods give the same answer: the core only narrows the candidates (see
    :func:`_snap_core`).
    """
    if method not in ("auto", "core", "numpy"):
        raise InputError(
            f"snap_to_surface: field 'method': expected auto, core or numpy, got {method!r}"
        )
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    tri = np.asarray(triangles, dtype=np.float64).reshape(-1, 3, 3)
    if len(p) and len(tri) == 0:
        raise InputError("snap_to_surface: field 'triangles': empty")
    use_core = method == "core" or (
        method == "auto" and len(p) >= CORE_MIN_POINTS and len(p) * len(tri) >= CORE_MIN_PAIRS
    )
    if use_core and len(p) and np.all(np.isfinite(p)) and np.all(np.isfinite(tri)):
        want = None if normals is None else np.asarray(normals, dtype=np.float64).reshape(-1, 3)
        out = _snap_core(p, tri, want)
        if out is not None:
            return out
    return snap_to_surface_numpy(p, tri, normals)


def _snap_core(
    p: NDArray[np.float64], tri: NDArray[np.float64], want: NDArray[np.float64] | None
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64]] | None:
    """The core path of :func:`snap_to_surface`; ``None`` when the soup has no triangle of
    non-zero area (the NumPy path handles that).

    The Rust query (float32) gives a nearest triangle; its float64 distance bounds the
    answer tightly, so the exact float64 selection of the NumPy path (:func:`_snap_within`)
    sees only the few triangles within that bound: the same answer as the NumPy path, ties
    (duplicates, shared edges, back-to-back sheets) broken the same way.
    """
    m = len(tri)
    v32 = np.ascontiguousarray(tri.reshape(-1, 3), dtype=np.float32)
    faces = np.arange(3 * m, dtype=np.int32).reshape(m, 3)
    try:
        soup = Part("snap", "other", v32, faces)
    except SceneError:
        return None
    k = soup.closest_points(p).triangle.astype(np.int64)
    bound = np.linalg.norm(trimesh.triangles.closest_point(tri[k], p) - p, axis=1)
    # Slack: the tie bucket (1 µm) plus rounding of the float64 distance.
    return _snap_within(p, tri, bound * (1 + 1e-9) + 2 * TIE_DISTANCE, want)


def snap_to_surface_numpy(
    points: ArrayLike, triangles: ArrayLike, normals: ArrayLike | None = None
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64]]:
    """Pure-NumPy :func:`snap_to_surface` (the oracle the core path is tested against).

    Exact: candidates are the triangles whose bounding sphere reaches within the distance to
    the nearest corner (an upper bound on the answer), found with a k-d tree, then
    ``trimesh.triangles.closest_point`` on those pairs; among candidates within 1 µm (by
    µm bucket) the best-agreeing normal, then the lowest index, wins.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    tri = np.asarray(triangles, dtype=np.float64).reshape(-1, 3, 3)
    n = len(p)
    if n == 0:
        return np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros(0)
    if len(tri) == 0:
        raise InputError("snap_to_surface: field 'triangles': empty")
    # The distance to the nearest corner bounds the answer.
    bound, _ = cKDTree(tri.reshape(-1, 3)).query(p)
    want = None if normals is None else np.asarray(normals, dtype=np.float64).reshape(n, 3)
    return _snap_within(p, tri, bound, want)


def _snap_within(
    p: NDArray[np.float64],
    tri: NDArray[np.float64],
    bound: NDArray[np.float64],
    want: NDArray[np.float64] | None,
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64]]:
    """Exact closest points over the triangles whose bounding sphere reaches within
    ``bound`` (n,) of each point (``bound`` must be >= the true distance)."""
    n = len(p)
    centers = tri.mean(axis=1)
    radius = np.linalg.norm(tri - centers[:, None], axis=2).max(axis=1)
    lo, hi = tri.min(axis=1), tri.max(axis=1)
    # Large triangles (a fan-triangulated desk top) would widen every ball query: test them
    # against every point by their bounding box instead, and query the rest (k-d tree of
    # centres) with their own largest radius.
    thr = float(np.percentile(radius, 95))
    big = np.flatnonzero(radius > thr)
    small = np.flatnonzero(radius <= thr)
    qi_l, ti_l = [], []
    step = max(1, 1_000_000 // max(len(big), 1))
    for s in range(0, n if len(big) else 0, step):
        q = p[s : s + step, None]
        gap = np.maximum(np.maximum(lo[big][None] - q, q - hi[big][None]), 0.0)
        qb, tb = np.nonzero(
            np.einsum("ijk,ijk->ij", gap, gap) <= (bound[s : s + step, None] + 1e-9) ** 2
        )
        qi_l.append(qb + s)
        ti_l.append(big[tb])
    if len(small):
        lists = cKDTree(centers[small]).query_ball_point(p, bound + thr + 1e-9)
        lens = np.array([len(x) for x in lists])
        qi_l.append(np.repeat(np.arange(n), lens))
        ti_l.append(small[np.concatenate([np.asarray(x, dtype=np.int64) for x in lists])])
    qi, ti = np.concatenate(qi_l), np.concatenate(ti_l)
    # Keep only triangles whose own bounding sphere reaches within the bound.
    keep = np.linalg.norm(centers[ti] - p[qi], axis=1) <= bound[qi] + radius[ti] + 1e-9
    qi, ti = qi[keep], ti[keep]
    # Two cheaper lower bounds on a triangle's distance (its box, its plane) before the exact
    # one: a tight bound (the core path) leaves only the triangles around the answer.
    gap = np.maximum(np.maximum(lo[ti] - p[qi], p[qi] - hi[ti]), 0.0)
    keep = np.einsum("ij,ij->i", gap, gap) <= (bound[qi] + 1e-9) ** 2
    qi, ti = qi[keep], ti[keep]
    cr = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    unit = cr / np.maximum(np.linalg.norm(cr, axis=1, keepdims=True), 1e-300)
    plane = np.abs(np.einsum("ij,ij->i", p[qi] - tri[ti, 0], unit[ti]))
    keep = plane <= bound[qi] + 1e-9
    qi, ti = qi[keep], ti[keep]
    best_d = np.full(n, np.inf)
    best_p = np.zeros((n, 3))
    best_t = np.zeros(n, dtype=np.int64)
    if want is not None:
        e = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        tn = e / np.maximum(np.linalg.norm(e, axis=1, keepdims=True), 1e-30)
    step = 500_000
    for s in range(0, len(qi), step):
        q, t = qi[s : s + step], ti[s : s + step]
        cp = trimesh.triangles.closest_point(tri[t], p[q])
        d = np.linalg.norm(cp - p[q], axis=1)
        agree = -np.einsum("ij,ij->i", tn[t], want[q]) if want is not None else np.zeros(len(q))
        # Per query: smallest distance (to 1 µm), then best normal agreement, then lowest index.
        order = np.lexsort((t, agree, np.floor(d / TIE_DISTANCE), q))
        q_o, first = np.unique(q[order], return_index=True)
        sel = order[first]
        better = d[sel] < best_d[q_o]
        qb = q_o[better]
        best_d[qb], best_p[qb], best_t[qb] = d[sel][better], cp[sel][better], t[sel][better]
    return best_p, best_t, best_d
