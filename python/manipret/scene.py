"""Furniture scenes: named parts, each a triangle mesh with a role.

Roles: ``task`` (desk, table: where manipulation happens), ``support`` (chair, stool, sofa,
floor: what carries the body), ``other``. All geometry is in metres, Y up, in world space.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .errors import SceneError

__all__ = ["ROLES", "Part", "Scene"]

#: The roles a part can have.
ROLES: tuple[str, ...] = ("task", "support", "other")


@dataclass
class Part:
    """One named piece of furniture.

    Attributes
    ----------
    name : unique within the scene (``"floor"`` is the floor plane).
    role : one of :data:`ROLES`.
    vertices : (V, 3) float32, world coordinates, metres.
    faces : (T, 3) int32, indices into ``vertices``.
    task_plane : optional ``{"point": (3,), "normal": (3,)}`` override of task-plane detection.
    """

    name: str
    role: str
    vertices: NDArray[np.float32]
    faces: NDArray[np.int32]
    task_plane: dict[str, NDArray[np.float64]] | None = None

    def __post_init__(self) -> None:
        if self.role not in ROLES:
            raise SceneError(
                f"part {self.name!r}: field 'role': unknown role {self.role!r}; expected one of {ROLES}"
            )
        self.vertices = np.ascontiguousarray(self.vertices, dtype=np.float32)
        self.faces = np.ascontiguousarray(self.faces, dtype=np.int32)
        if self.vertices.ndim != 2 or self.vertices.shape[1] != 3 or len(self.vertices) == 0:
            raise SceneError(
                f"part {self.name!r}: field 'mesh': vertices must be (V, 3), got {self.vertices.shape}"
            )
        if self.faces.ndim != 2 or self.faces.shape[1] != 3 or len(self.faces) == 0:
            raise SceneError(
                f"part {self.name!r}: field 'mesh': faces must be (T, 3), got {self.faces.shape}"
            )


@dataclass
class Scene:
    """A set of parts. ``floor`` is the floor height in metres (``None``: no floor)."""

    parts: Sequence[Part]
    floor: float | None = 0.0
    name: str = "scene"
    _extra: dict[str, object] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        self.parts = list(self.parts)
        names = [p.name for p in self.parts]
        if len(set(names)) != len(names):
            raise SceneError(f"scene {self.name!r}: duplicate part names {names}")

    def part_index(self, name: str) -> int:
        """Index of part ``name`` in ``parts``."""
        for i, p in enumerate(self.parts):
            if p.name == name:
                return i
        raise SceneError(f"scene {self.name!r}: no part named {name!r}")

    def parts_with_role(self, role: str) -> list[int]:
        """Indices of the parts that have ``role``."""
        return [i for i, p in enumerate(self.parts) if p.role == role]
