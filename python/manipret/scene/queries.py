"""Geometric queries of furniture: first ray hits and closest surface points, on the Rust
core's BVHs (one per part, :class:`manipret._core.CoreScene`).

:meth:`Scene.raycast` and :meth:`Scene.closest_points` query all parts of a scene;
:meth:`Part.raycast` and :meth:`Part.closest_points` query one part alone. Both go through
:func:`raycast` and :func:`closest_points` here (metres, Y up, float32 results).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from manipret.constants import MAX_COORDINATE
from manipret.errors import InputError

__all__ = ["RayHits", "ClosestPoints", "raycast", "closest_points"]


@dataclass(frozen=True)
class RayHits:
    """First hit of each ray. Misses: ``distance`` inf, ``part`` and ``triangle`` -1, ``point`` NaN.

    Attributes
    ----------
    distance : (n,) float32, metres along the normalised direction.
    part : (n,) int32, index into ``Scene.parts``.
    triangle : (n,) int32, face index within the part.
    point : (n, 3) float32, metres.
    """

    distance: NDArray[np.float32]
    part: NDArray[np.int32]
    triangle: NDArray[np.int32]
    point: NDArray[np.float32]

    @property
    def hit(self) -> NDArray[np.bool_]:
        """(n,) bool: the ray hit something within ``max_distance``."""
        return self.part >= 0

    def __len__(self) -> int:
        return len(self.distance)


@dataclass(frozen=True)
class ClosestPoints:
    """Nearest surface point of each query point over all parts.

    Attributes
    ----------
    distance : (n,) float32, metres.
    part : (n,) int32, index into ``Scene.parts``.
    triangle : (n,) int32, face index within the part.
    point : (n, 3) float32, metres.
    normal : (n, 3) float32, unit face normal of ``triangle``.
    signed_distance : (n,) float32, metres; negative inside. The sign comes from the
        angle-weighted pseudonormal of the nearest face, edge or vertex: exact inside/outside
        for a closed part, and for an open part (most real furniture) the side of the nearest
        surface (negative behind its face normals).
    """

    distance: NDArray[np.float32]
    part: NDArray[np.int32]
    triangle: NDArray[np.int32]
    point: NDArray[np.float32]
    normal: NDArray[np.float32]
    signed_distance: NDArray[np.float32]

    def __len__(self) -> int:
        return len(self.distance)


def _vec3s(name: str, a: ArrayLike) -> NDArray[np.float32]:
    arr = np.asarray(a)
    if arr.dtype.kind not in "biuf":
        raise InputError(f"{name}: expected real numbers, got dtype {arr.dtype}")
    with np.errstate(over="ignore", invalid="ignore"):
        arr = arr.astype(np.float32)
    if (np.abs(arr[np.isfinite(arr)]) > MAX_COORDINATE).any():  # NaN/Inf keep their meaning
        raise InputError(f"{name}: a coordinate is over {MAX_COORDINATE:g} m")
    if arr.ndim == 1 and arr.shape == (3,):
        arr = arr[None]
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InputError(f"{name}: expected shape (n, 3), got {arr.shape}")
    return np.ascontiguousarray(arr)


def raycast(core: Any, origins: ArrayLike, directions: ArrayLike, max_distance: float) -> RayHits:
    """First hit of each ray on the parts of ``core`` (a :class:`manipret._core.CoreScene`);
    see :meth:`manipret.scene.scene.Scene.raycast`."""
    o = _vec3s("origins", origins)
    d = _vec3s("directions", directions)
    if len(o) != len(d):
        raise InputError(f"raycast: {len(o)} origins but {len(d)} directions")
    md = float(max_distance)
    if math.isnan(md) or md < 0:
        raise InputError(f"raycast: max_distance must be >= 0, got {max_distance}")
    t, part, tri, pt = core.raycast(o, d, md)
    return RayHits(t, part, tri, pt)


def closest_points(core: Any, points: ArrayLike) -> ClosestPoints:
    """Nearest surface point of each point on the parts of ``core``; see
    :meth:`manipret.scene.scene.Scene.closest_points`."""
    p = _vec3s("points", points)
    dist, part, tri, pt, nrm, sd = core.closest_points(p)
    return ClosestPoints(dist, part, tri, pt, nrm, sd)
