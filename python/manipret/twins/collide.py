"""The body volume against the scene, twin of ``rust/core/src/motion/collide.rs``: capsule
samples along the bones, their signed distance to the furniture (brute force,
:mod:`manipret.twins.scene`; ray parity decides "inside" for open parts) and to the floor
plane, and the direction that pushes them free."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from manipret.twins.scene import closest_points, raycast

__all__ = ["Obstacles", "capsule_samples", "mesh_closed", "setting"]

_F64 = NDArray[np.float64]
#: Parity directions and the most crossings followed per ray (those of the core).
_PARITY = np.array(
    [[0.267, 0.873, 0.408], [-0.802, -0.267, 0.535], [0.408, -0.535, -0.740]], np.float32
)
_PARITY_HITS = 24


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
        self.floor = None if floor is None else setting(floor)

    def _inside_by_parity(self, pts: NDArray, part: NDArray) -> NDArray[np.bool_]:
        """Per point ``(m, 3)``: inside its part ``(m,)`` by the majority of three parity rays."""
        votes = np.zeros(len(pts), int)
        for d in _PARITY:
            d = (d / np.linalg.norm(d)).astype(np.float32)
            o = pts.astype(np.float32).copy()
            count = np.zeros(len(pts), int)
            live = np.ones(len(pts), bool)
            for _ in range(_PARITY_HITS):
                idx = np.flatnonzero(live)
                if not idx.size:
                    break
                h = raycast(self.parts, o[idx], np.tile(d, (len(idx), 1)))
                miss = h.part < 0
                live[idx[miss]] = False
                hit = idx[~miss]
                count[hit] += h.part[~miss] == part[hit]
                o[hit] = h.point[~miss] + np.float32(1e-4) * d
            votes += count % 2
        return votes >= 2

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
            flip = (d < 0) & ~self.closed[part]
            if flip.any():
                fi = np.flatnonzero(flip)
                inside = self._inside_by_parity(p[i[fi]], part[fi])
                d[fi[~inside]] *= -1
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
