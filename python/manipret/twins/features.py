"""The three manipulation features in NumPy (twin of the Rust kernel in ``rust/core/src/features.rs``).

See :mod:`manipret.classify.features` for the definitions; this is the same computation, written once
more plainly: per pose, cast the visual-field rays through a given ray caster, then rasterise
the vertical projection of the body capsules onto the task-surface cells.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

__all__ = ["visual_field", "projected_area", "manipulation_features"]

RayCaster = Callable[[NDArray, NDArray], tuple[NDArray, NDArray]]


def visual_field(
    heads: NDArray,
    axes: NDArray,
    cone: NDArray,
    cast: RayCaster,
    task_parts: NDArray,
    no_hit_distance: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Visual-field ratio and mean hit distance per pose.

    heads : (n, 3) head centres; axes : (n, 3, 3) per pose a frame whose third column is the
    gaze axis; cone : (R, 3) ray directions in the gaze frame (cone around +Z); cast(origins,
    directions) → (distance (m,), part (m,)); task_parts : indices of task parts.
    """
    n, r = heads.shape[0], cone.shape[0]
    dirs = np.einsum("nij,rj->nri", axes, cone).reshape(-1, 3)
    orig = np.repeat(heads, r, axis=0)
    dist, part = cast(orig, dirs)
    hit = np.isin(part, task_parts).reshape(n, r)
    dist = np.asarray(dist, dtype=np.float64).reshape(n, r)
    count = hit.sum(axis=1)
    ratio = count / r
    mean = np.where(
        count > 0, np.where(hit, dist, 0.0).sum(axis=1) / np.maximum(count, 1), no_hit_distance
    )
    return ratio, mean


def projected_area(
    positions: NDArray, bones: NDArray, radii: NDArray, cells: NDArray, cell_area: float
) -> NDArray[np.float64]:
    """Area (m²) of task-surface cells covered by the body's vertical projection, per pose.

    positions : (n, J, 3); bones : (B, 2) joint index pairs; radii : (B,) capsule radii (m);
    cells : (C, 3) cell centres on the task surface; cell_area : m² per cell. A cell counts
    when some capsule, seen from above, covers it and passes above it.
    """
    out = np.zeros(positions.shape[0])
    cxz = cells[:, [0, 2]]
    for i, pose in enumerate(positions):
        a = pose[bones[:, 0]]
        b = pose[bones[:, 1]]
        ab = (b - a)[:, [0, 2]]
        l2 = np.maximum(np.sum(ab * ab, axis=1), 1e-12)
        rel = cxz[:, None, :] - a[None, :, [0, 2]]
        t = np.clip(np.sum(rel * ab[None], axis=2) / l2[None], 0.0, 1.0)
        closest = a[None, :, [0, 2]] + t[..., None] * ab[None]
        d2 = np.sum((cxz[:, None, :] - closest) ** 2, axis=2)
        y = a[None, :, 1] + t * (b - a)[None, :, 1]
        cover = (d2 <= radii[None] ** 2) & (y >= cells[:, None, 1])
        out[i] = cover.any(axis=1).sum() * cell_area
    return out


def manipulation_features(
    heads: NDArray,
    axes: NDArray,
    positions: NDArray,
    *,
    cone: NDArray,
    cast: RayCaster,
    task_parts: NDArray,
    bones: NDArray,
    radii: NDArray,
    cells: NDArray,
    cell_area: float,
    no_hit_distance: float,
) -> NDArray[np.float64]:
    """``(n, 3)``: visual-field ratio, mean head distance (m), projected area (m²)."""
    ratio, mean = visual_field(heads, axes, cone, cast, task_parts, no_hit_distance)
    area = projected_area(positions, bones, radii, cells, cell_area)
    return np.stack([ratio, mean, area], axis=1)
