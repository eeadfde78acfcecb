"""The body volume against the scene, twin of ``rust/core/src/motion/collide.rs``: capsule
samples along the bones, their signed distance to the furniture (brute force,
:mod:`manipret.twins.scene`; "inside" an open part as the penetration metric decides it: ray
parity, unless the point sees out upward or sideways) and to the floor plane, and the direction
that pushes them free."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

# The metric's rays, the one definition that the core (collide.rs) repeats and
# tests/twins/test_motion_twin.py holds it to.
from manipret.report.volume import (
    _ESCAPE_DIRECTIONS,
    _ESCAPES_OUTSIDE,
    _PARITY_DIRECTIONS,
    _PARITY_HITS,
)
from manipret.scene.mesh import two_sided_faces
from manipret.twins.scene import closest_points, raycast

__all__ = ["Obstacles", "capsule_samples", "mesh_closed", "setting"]

_F64 = NDArray[np.float64]


def setting(x: Any) -> float:
    """A setting as the core reads it: float32, then float64."""
    return float(np.float32(x))


def mesh_closed(vertices: NDArray, faces: NDArray) -> bool:
    """The core's closedness of a part: vertices welded by exact float32 position, every edge
    shared by exactly two faces in opposite orientations."""
    v = np.asarray(vertices, np.float32) + np.float32(0.0)
    _, weld = np.unique(v, axis=0, return_inverse=True)
    c = weld.reshape(-1)[np.asarray(faces, np.int64)]
    u = c.reshape(-1)
    w = np.roll(c, -1, axis=1).reshape(-1)
    lo, hi = np.minimum(u, w), np.maximum(u, w)
    keys, inv = np.unique(np.stack([lo, hi], 1), axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    count = np.bincount(inv, minlength=len(keys))
    bal = np.bincount(inv, weights=np.where(u < w, 1, -1), minlength=len(keys))
    return bool(np.all(count == 2) and np.all(bal == 0))


class Obstacles:
    """The furniture (parts as ``(vertices, faces)``, their closedness) and the floor."""

    def __init__(self, furniture: Any, floor: float | None) -> None:
        self.parts: list[tuple[NDArray, NDArray]] = []
        if furniture is not None:
            items = furniture.parts if hasattr(furniture, "parts") else furniture
            for p in items:
                self.parts.append((p.vertices, p.faces) if hasattr(p, "vertices") else p)
        self.closed = np.array([mesh_closed(v, f) for v, f in self.parts], bool)
        # Back-to-back twin faces: the side there is the inside test's (the core's TriMesh::two_sided).
        self.two_sided = [two_sided_faces(v, f) for v, f in self.parts]
        self.floor = None if floor is None else setting(floor)

    def _march(self, pts: NDArray, part: NDArray, d: NDArray, first: bool = False):
        """Rays from ``pts (m, 3)`` along ``d (3,)`` float64, as the metric's ``_march``: a
        float64 origin stepped 1e-4 m past each hit, cast in float32, at most
        :data:`_PARITY_HITS` hits of any part. Returns ``(crossings of part[i] (m,), left the
        scene (m,))``; with ``first`` a ray stops at its first crossing of its part."""
        o = pts.astype(np.float32).astype(np.float64)
        count = np.zeros(len(pts), int)
        left = np.zeros(len(pts), bool)
        live = np.ones(len(pts), bool)
        df = d.astype(np.float32)
        for _ in range(_PARITY_HITS):
            idx = np.flatnonzero(live)
            if not idx.size:
                break
            h = raycast(self.parts, o[idx].astype(np.float32), np.tile(df, (len(idx), 1)))
            miss = h.part < 0
            left[idx[miss]] = True
            live[idx[miss]] = False
            hit = idx[~miss]
            on = h.part[~miss] == part[hit]
            count[hit] += on
            o[hit] = h.point[~miss].astype(np.float64) + 1e-4 * d
            if first:
                live[hit[on]] = False
        return count, left

    def _inside(self, pts: NDArray, part: NDArray) -> NDArray[np.bool_]:
        """Per point ``(m, 3)``: inside its open part ``(m,)`` by the metric's rule: the
        majority of the three parity rays, and fewer than :data:`_ESCAPES_OUTSIDE` of the
        :data:`_ESCAPE_DIRECTIONS` leave the scene without crossing the part."""
        votes = np.zeros(len(pts), int)
        for d in _PARITY_DIRECTIONS:
            votes += self._march(pts, part, d)[0] % 2
        inside = votes >= 2
        if inside.any():
            ins = np.flatnonzero(inside)
            esc = np.zeros(len(ins), int)
            for d in _ESCAPE_DIRECTIONS:
                esc += self._march(pts[ins], part[ins], d, first=True)[1]
            inside[ins] = esc < _ESCAPES_OUTSIDE
        return inside

    def hits(self, p: _F64, radius: _F64, floor_radius: _F64, margin: float):
        """Capsule samples at ``p (m, 3)`` with radii ``(m,)``: ``[(sample index (h,), depth
        (h,), push direction (h, 3))]``, one entry per obstacle kind."""
        out = []
        if self.parts and len(p):
            reach = radius + margin
            cp = closest_points(self.parts, p.astype(np.float32))
            near = (cp.part >= 0) & (cp.distance.astype(np.float64) <= reach.astype(np.float32))
            i = np.flatnonzero(near)
            d = cp.signed_distance[i].astype(np.float64)
            part = cp.part[i]
            two = np.array(
                [self.two_sided[k][t] for k, t in zip(part, cp.triangle[i], strict=True)], bool
            )
            flip = ((d < 0) | two) & ~self.closed[part]
            if flip.any():
                fi = np.flatnonzero(flip)
                inside = self._inside(p[i[fi]], part[fi])
                d[fi] = np.where(inside, -np.abs(d[fi]), np.abs(d[fi]))
            away = p[i] - cp.point[i].astype(np.float64)
            ln = np.linalg.norm(away, axis=1)
            nrm = cp.normal[i].astype(np.float64)
            dirs = np.where((ln > 1e-6)[:, None], away / np.maximum(ln, 1e-300)[:, None], nrm)
            dirs = np.where((d < 0)[:, None], -dirs, dirs)
            keep = d < reach[i]
            out.append((i[keep], (reach[i] - d)[keep], dirs[keep]))
        if self.floor is not None:
            depth = floor_radius - (p[:, 1] - self.floor)
            i = np.flatnonzero(depth > 0)
            out.append((i, depth[i], np.tile([0.0, 1.0, 0.0], (len(i), 1))))
        return out


def capsule_samples(
    offsets: NDArray, bones: NDArray, radii: NDArray, floor_radii: NDArray, spacing: float
):
    """Capsule samples every ``spacing`` (at least both ends) along each bone (``offsets (J, 3)`` m, ``bones (C, 2)``, radii ``(C,)``): parent (S,),
    child (S,), t (S,), radius (S,), floor radius (S,)."""
    par, chi, t, rad, frad = [], [], [], [], []
    for (a, c), r, fr in zip(bones, radii, floor_radii, strict=True):
        k = max(int(np.ceil(np.linalg.norm(offsets[c]) / spacing)), 1)
        for i in range(k + 1):
            par.append(int(a))
            chi.append(int(c))
            t.append(i / k)
            rad.append(setting(r))
            frad.append(setting(fr))
    return (np.array(par, np.int64), np.array(chi, np.int64), np.array(t), np.array(rad),
            np.array(frad))  # fmt: skip
