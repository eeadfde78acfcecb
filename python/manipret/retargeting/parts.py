"""Queries on one part of a scene or one support region of it alone: a region's triangles as a
part of their own, closest points and distances on one part."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from manipret.scene.scene import Part, Scene

__all__ = ["region_mesh", "closest_on_part", "distance_to_part"]


def region_mesh(scene: Scene, region) -> Part:
    """The triangles of ``region`` (a :class:`~manipret.scene.regions.Region` of ``scene``) as a
    part of their own, for closest-point queries on the region alone (cached on the scene)."""

    def make() -> Part:
        p = scene.parts[region.part]
        return Part(f"{p.name}:{region.kind}", p.role, p.vertices, p.faces[region.triangles])

    return scene.cached(("region_mesh", region.kind, region.part), make)


def closest_on_part(scene: Scene, part: int, points: NDArray):
    """Closest points of ``points (n, 3)`` on one part of ``scene``."""
    return scene.parts[part].closest_points(np.asarray(points, dtype=np.float32))


def distance_to_part(scene: Scene, part: int, points: NDArray) -> NDArray:
    """Unsigned distance of ``points (n, 3)`` to one part of ``scene``."""
    return np.asarray(closest_on_part(scene, part, points).distance, dtype=np.float64)
