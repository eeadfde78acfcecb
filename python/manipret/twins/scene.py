"""Brute-force NumPy twins of the scene queries (``Scene.raycast``, ``Scene.closest_points``).

Every ray is tested against every triangle (Möller–Trumbore in float64, edges inclusive) and
every point against every triangle (Ericson's closest point on a triangle). Slow on purpose:
the parity oracle and the benchmark baseline. Ties go to the lower part, then the lower
triangle index, as in the core.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from manipret.scene.scene import ClosestPoints, RayHits

__all__ = ["raycast", "closest_points"]

_F64 = NDArray[np.float64]
_CHUNK = 1_000_000  # (queries × triangles) per batch: bounds the memory of the broadcasts


def _parts(scene: Any) -> list[tuple[_F64, NDArray[np.int64]]]:
    items = scene.parts if hasattr(scene, "parts") else scene
    out = []
    for p in items:
        v, f = (p.vertices, p.faces) if hasattr(p, "vertices") else p
        out.append(
            (np.asarray(v, dtype=np.float32).astype(np.float64), np.asarray(f, dtype=np.int64))
        )
    return out


def _soup(
    parts: Sequence[tuple[_F64, NDArray[np.int64]]],
) -> tuple[_F64, NDArray[np.int32], NDArray[np.int32]]:
    tris = np.concatenate([v[f] for v, f in parts])
    pid = np.concatenate([np.full(len(f), i, np.int32) for i, (_, f) in enumerate(parts)])
    tid = np.concatenate([np.arange(len(f), dtype=np.int32) for _, f in parts])
    return tris, pid, tid


def raycast(
    scene: Any, origins: ArrayLike, directions: ArrayLike, max_distance: float = math.inf
) -> RayHits:
    """Reference of :meth:`manipret.Scene.raycast`; ``scene`` is a Scene, a list of Parts or
    of ``(vertices, faces)`` pairs. Returns :class:`~manipret.scene.scene.RayHits`."""
    tris, pid, tid = _soup(_parts(scene))
    o = np.asarray(origins, dtype=np.float32).astype(np.float64).reshape(-1, 3)
    d = np.asarray(directions, dtype=np.float32).astype(np.float64).reshape(-1, 3)
    n = len(o)
    length = np.linalg.norm(d, axis=1)
    ok_ray = np.isfinite(length) & (length > 0) & np.all(np.isfinite(o), axis=1)
    d = np.where(ok_ray[:, None], d / np.where(length > 0, length, 1)[:, None], 0.0)
    a = tris[:, 0]
    e1 = tris[:, 1] - a
    e2 = tris[:, 2] - a
    dist = np.full(n, np.inf)
    part = np.full(n, -1, np.int32)
    tri = np.full(n, -1, np.int32)
    point = np.full((n, 3), np.nan)
    step = max(1, _CHUNK // len(tris))
    with np.errstate(divide="ignore", invalid="ignore"):
        for s in range(0, n, step):
            oc, dc = o[s : s + step, None], d[s : s + step, None]
            pvec = np.cross(dc, e2)
            det = np.sum(e1 * pvec, axis=-1)
            inv = 1.0 / det
            tvec = oc - a
            u = np.sum(tvec * pvec, axis=-1) * inv
            qvec = np.cross(tvec, e1)
            v = np.sum(dc * qvec, axis=-1) * inv
            t = np.sum(e2 * qvec, axis=-1) * inv
            hit = (det != 0) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t >= 0) & (t <= max_distance)
            t = np.where(hit, t, np.inf)
            k = np.argmin(t, axis=1)  # first minimum: lowest part, then lowest triangle
            rows = np.arange(len(k))
            tk = t[rows, k]
            good = np.isfinite(tk) & ok_ray[s : s + step]
            idx = np.flatnonzero(good) + s
            kk = k[good]
            dist[idx] = tk[good]
            part[idx] = pid[kk]
            tri[idx] = tid[kk]
            uu, vv = u[good, kk], v[good, kk]
            point[idx] = a[kk] + uu[:, None] * e1[kk] + vv[:, None] * e2[kk]
    return RayHits(dist.astype(np.float32), part, tri, point.astype(np.float32))


def _closest_on_triangles(p: _F64, a: _F64, b: _F64, c: _F64) -> tuple[_F64, NDArray[np.int8]]:
    """Ericson §5.1.5 broadcast over (points, triangles): closest points and the feature
    (0-2 vertex, 3 edge 01, 4 edge 12, 5 edge 20, 6 face)."""
    ab, ac = b - a, c - a
    ap, bp, cp = p - a, p - b, p - c
    d1, d2 = np.sum(ab * ap, -1), np.sum(ac * ap, -1)
    d3, d4 = np.sum(ab * bp, -1), np.sum(ac * bp, -1)
    d5, d6 = np.sum(ab * cp, -1), np.sum(ac * cp, -1)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    shape = d1.shape
    q = np.empty(shape + (3,))
    feat = np.full(shape, -1, np.int8)
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        fv, fw = vb / denom, vc / denom
        regions = [
            ((d1 <= 0) & (d2 <= 0), 0, lambda: a + 0 * ab),
            ((d3 >= 0) & (d4 <= d3), 1, lambda: b + 0 * ab),
            ((vc <= 0) & (d1 >= 0) & (d3 <= 0), 3, lambda: a + (d1 / (d1 - d3))[..., None] * ab),
            ((d6 >= 0) & (d5 <= d6), 2, lambda: c + 0 * ab),
            ((vb <= 0) & (d2 >= 0) & (d6 <= 0), 5, lambda: a + (d2 / (d2 - d6))[..., None] * ac),
            (
                (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0),
                4,
                lambda: b + ((d4 - d3) / ((d4 - d3) + (d5 - d6)))[..., None] * (c - b),
            ),
            (np.ones(shape, bool), 6, lambda: a + fv[..., None] * ab + fw[..., None] * ac),
        ]
        for mask, code, value in regions:
            m = mask & (feat < 0)
            if m.any():
                q[m] = np.broadcast_to(value(), shape + (3,))[m]
                feat[m] = code
    return q, feat


def _pseudonormals(v: _F64, f: NDArray[np.int64]) -> tuple[_F64, _F64, _F64]:
    """Face normals (T, 3), vertex pseudonormals (T, 3, 3) and edge pseudonormals (T, 3, 3) of
    each face's corners / edges 01, 12, 20, with vertices welded by exact position."""
    tri = v[f]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    fn = np.where(ln > 0, n / np.where(ln > 0, ln, 1), 0.0)
    _, weld = np.unique(v.astype(np.float32) + np.float32(0.0), axis=0, return_inverse=True)
    c = weld.reshape(-1)[f]
    vsum = np.zeros((len(v), 3))
    for k in range(3):
        e1 = tri[:, (k + 1) % 3] - tri[:, k]
        e2 = tri[:, (k + 2) % 3] - tri[:, k]
        cos = np.sum(e1 * e2, 1) / np.maximum(
            np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1), 1e-300
        )
        ang = np.arccos(np.clip(cos, -1, 1))
        np.add.at(vsum, c[:, k], ang[:, None] * fn)
    edges = np.stack([np.sort(c[:, [k, (k + 1) % 3]], axis=1) for k in range(3)], axis=1)  # (T,3,2)
    uniq, inv = np.unique(edges.reshape(-1, 2), axis=0, return_inverse=True)
    esum = np.zeros((len(uniq), 3))
    np.add.at(esum, inv.reshape(-1), np.repeat(fn, 3, axis=0))
    return fn, vsum[c], esum[inv.reshape(-1)].reshape(-1, 3, 3)


def closest_points(scene: Any, points: ArrayLike) -> ClosestPoints:
    """Reference of :meth:`manipret.Scene.closest_points` (same sign rule: the angle-weighted
    pseudonormal of the nearest feature). Returns :class:`~manipret.scene.scene.ClosestPoints`."""
    parts = _parts(scene)
    tris, pid, tid = _soup(parts)
    fn, vpn, epn = (
        np.concatenate(x) for x in zip(*(_pseudonormals(v, f) for v, f in parts), strict=True)
    )
    p = np.asarray(points, dtype=np.float32).astype(np.float64).reshape(-1, 3)
    n = len(p)
    out_d = np.full(n, np.inf)
    out_sd = np.full(n, np.inf)
    out_part = np.full(n, -1, np.int32)
    out_tri = np.full(n, -1, np.int32)
    out_pt = np.full((n, 3), np.nan)
    out_n = np.full((n, 3), np.nan)
    finite = np.all(np.isfinite(p), axis=1)
    step = max(1, _CHUNK // len(tris))
    for s in range(0, n, step):
        pc = p[s : s + step, None]
        q, feat = _closest_on_triangles(pc, tris[:, 0], tris[:, 1], tris[:, 2])
        d2 = np.sum((q - pc) ** 2, -1)
        k = np.argmin(d2, axis=1)
        rows = np.arange(len(k))
        qk, fk = q[rows, k], feat[rows, k]
        pn = np.where(
            (fk < 3)[:, None],
            vpn[k, np.minimum(fk, 2)],
            np.where((fk < 6)[:, None], epn[k, np.clip(fk - 3, 0, 2)], fn[k]),
        )
        dist = np.sqrt(d2[rows, k])
        side = np.sum((p[s : s + step] - qk) * pn, axis=1)
        sl = slice(s, s + len(k))
        out_d[sl], out_sd[sl] = dist, np.where(side < 0, -dist, dist)
        out_part[sl], out_tri[sl] = pid[k], tid[k]
        out_pt[sl], out_n[sl] = qk, fn[k]
    bad = ~finite
    out_d[bad] = out_sd[bad] = np.inf
    out_part[bad] = out_tri[bad] = -1
    out_pt[bad] = out_n[bad] = np.nan
    return ClosestPoints(
        out_d.astype(np.float32),
        out_part,
        out_tri,
        out_pt.astype(np.float32),
        out_n.astype(np.float32),
        out_sd.astype(np.float32),
    )
