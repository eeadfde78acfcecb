"""The workplace of a scene: where the work surface is and where the user sits.

A :class:`Workplace` says where the work surface and the seat are, in world metres (Y up);
:func:`workplace_of` reads it off a :class:`~manipret.scene.scene.Scene` (its task plane and
its primary seat). ``forward`` points from the user into the desk, ``left = up × forward``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from manipret.constants import UP
from manipret.scene.scene import Scene

__all__ = ["Workplace", "workplace_of"]


@dataclass
class Workplace:
    """Where a person works, in world metres (Y up).

    edge : (3,) midpoint of the work surface's front edge (the edge facing the user).
    forward : (3,) horizontal unit vector from the user toward the desk.
    normal : (3,) unit normal of the work surface (tilted toward the user on drafting tables).
    width, depth : extent of the work surface across and along ``forward``, m.
    floor : floor height, m.
    seat : (3,) centre of the seat's top surface, or ``None`` when the user stands.
    scene : the furniture, when known.
    """

    edge: NDArray[np.float64]
    forward: NDArray[np.float64]
    normal: NDArray[np.float64]
    width: float
    depth: float
    floor: float = 0.0
    seat: NDArray[np.float64] | None = None
    scene: Scene | None = None

    @property
    def left(self) -> NDArray[np.float64]:
        return np.cross(UP, self.forward)

    @property
    def depth_axis(self) -> NDArray[np.float64]:
        """In-plane unit vector pointing away from the user (up the slope of a tilted top)."""
        d = self.forward - np.dot(self.forward, self.normal) * self.normal
        return d / np.linalg.norm(d)

    @property
    def height(self) -> float:
        """Work-surface front-edge height above the floor, m."""
        return float(self.edge[1] - self.floor)

    @property
    def tilt(self) -> float:
        """Angle of the work surface from horizontal, radians."""
        return float(np.arccos(np.clip(self.normal[1], -1.0, 1.0)))

    def on_plane(
        self, lateral: NDArray, depth: NDArray, lift: NDArray | float = 0.0
    ) -> NDArray[np.float64]:
        """Points ``(n, 3)``: ``lateral`` m to the user's left of the edge midpoint, ``depth`` m
        into the surface, ``lift`` m above it along the normal."""
        lateral, depth = np.asarray(lateral, dtype=np.float64), np.asarray(depth, dtype=np.float64)
        lift = np.broadcast_to(np.asarray(lift, dtype=np.float64), lateral.shape)
        return (
            self.edge
            + lateral[..., None] * self.left
            + depth[..., None] * self.depth_axis
            + lift[..., None] * self.normal
        )


def workplace_of(scene: Scene) -> Workplace:
    """Read the workplace off a scene: its task plane (front edge, normal) and its primary
    seat (the one nearest the task plane), if any."""

    tp = scene.task_plane()
    front = np.asarray(tp.front, dtype=np.float64)
    f = -(front - front[1] * UP)
    if np.linalg.norm(f) < 1e-6:
        f = np.array([0.0, 0.0, 1.0])
    f /= np.linalg.norm(f)
    half = np.asarray(tp.region.half_extent, dtype=np.float64)
    edge = np.asarray(tp.center, dtype=np.float64) + front * half[1]
    seats = scene.support_regions().seats
    seat = np.asarray(seats[0].center, dtype=np.float64) if seats else None
    floor = float(scene.floor) if scene.floor is not None else 0.0
    return Workplace(
        edge,
        f,
        np.asarray(tp.normal, dtype=np.float64),
        float(2 * half[0]),
        float(2 * half[1]),
        floor,
        seat,
        scene,
    )
