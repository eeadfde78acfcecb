"""Procedural furniture (synthetic): desks, drafting tables, chairs and stools built from boxes.

Used by the synthetic data (:mod:`manipret.synth.poses`) to vary furniture at will (desk heights at equal intervals,
tilted tops, stools) and by tests. Every builder returns :class:`~manipret.scene.scene.Part` objects
in world metres, Y up, placed by ``position`` (floor point under the piece's centre) and
``yaw`` (radians about +Y; at yaw 0 a desk's front edge faces -Z, i.e. a user stands at -Z
and looks toward +Z; a chair faces +Z with its backrest toward -Z).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import trimesh
from numpy.typing import ArrayLike

from manipret.constants import UP
from manipret.errors import InputError
from manipret.scene.scene import Part, Scene
from manipret.scene.workplace import Workplace

__all__ = ["desk", "chair", "stool", "yaw_matrix", "synthetic_workplace"]


def yaw_matrix(yaw: float) -> np.ndarray:
    """(3, 3) rotation about +Y by ``yaw`` radians."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _box(extents: Sequence[float], center: Sequence[float], tilt_x: float = 0.0) -> trimesh.Trimesh:
    b = trimesh.creation.box(extents=extents)
    if tilt_x:
        b.apply_transform(trimesh.transformations.rotation_matrix(tilt_x, [1, 0, 0]))
    b.apply_translation(center)
    return b


def _part(
    name: str, role: str, boxes: list[trimesh.Trimesh], position: ArrayLike, yaw: float
) -> Part:
    m: trimesh.Trimesh = trimesh.util.concatenate(boxes)  # type: ignore[assignment]
    v = np.asarray(m.vertices) @ yaw_matrix(yaw).T + np.asarray(position, dtype=np.float64)
    return Part(name, role, v.astype(np.float32), np.asarray(m.faces, dtype=np.int32))


def desk(
    height: float = 0.72,
    width: float = 1.4,
    depth: float = 0.7,
    tilt_deg: float = 0.0,
    position: ArrayLike = (0.0, 0.0, 0.0),
    yaw: float = 0.0,
    name: str = "desk",
    top_thickness: float = 0.03,
) -> Part:
    """A desk (role ``task``) whose work surface's front edge is at ``height`` metres.

    ``tilt_deg`` tilts the top about its front edge so that it rises away from the user (a
    drafting table). ``position`` is the floor point under the centre of the top.
    """
    t = np.radians(tilt_deg)
    # The top's front edge stays at `height`; the top rotates about it.
    edge_z = -depth / 2
    cz = edge_z + 0.5 * depth * np.cos(t)
    cy = height - top_thickness / 2 + 0.5 * depth * np.sin(t)
    boxes = [_box((width, top_thickness, depth), (0.0, cy, cz), tilt_x=-t)]
    leg = 0.05
    for sx in (-1, 1):
        for sz in (-1, 1):
            z = sz * (depth / 2 - leg) * (np.cos(t) if sz > 0 else 1.0)
            top_y = height - top_thickness + (depth * np.sin(t) if sz > 0 else 0.0)
            boxes.append(_box((leg, top_y, leg), (sx * (width / 2 - leg), top_y / 2, z)))
    return _part(name, "task", boxes, position, yaw)


def chair(
    seat_height: float = 0.45,
    seat_width: float = 0.46,
    seat_depth: float = 0.44,
    backrest: bool = True,
    position: ArrayLike = (0.0, 0.0, 0.0),
    yaw: float = 0.0,
    name: str = "chair",
) -> Part:
    """A chair (role ``support``) facing +Z at yaw 0, seat top at ``seat_height`` metres."""
    th = 0.04
    boxes = [_box((seat_width, th, seat_depth), (0.0, seat_height - th / 2, 0.0))]
    leg = 0.04
    for sx in (-1, 1):
        for sz in (-1, 1):
            h = seat_height - th
            boxes.append(
                _box(
                    (leg, h, leg), (sx * (seat_width / 2 - leg), h / 2, sz * (seat_depth / 2 - leg))
                )
            )
    if backrest:
        bh = 0.42
        boxes.append(
            _box(
                (seat_width, bh, 0.03),
                (0.0, seat_height + bh / 2 + 0.04, -seat_depth / 2 + 0.015),
                tilt_x=-0.12,
            )
        )
    return _part(name, "support", boxes, position, yaw)


def stool(
    seat_height: float = 0.75,
    radius: float = 0.18,
    position: ArrayLike = (0.0, 0.0, 0.0),
    name: str = "stool",
) -> Part:
    """A round bar stool without backrest (role ``support``), seat top at ``seat_height``."""
    seat = trimesh.creation.cylinder(radius=radius, height=0.05, sections=24)
    seat.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    seat.apply_translation((0.0, seat_height - 0.025, 0.0))
    post = _box((0.06, seat_height - 0.05, 0.06), (0.0, (seat_height - 0.05) / 2, 0.0))
    foot = trimesh.creation.cylinder(radius=radius * 1.1, height=0.03, sections=24)
    foot.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    foot.apply_translation((0.0, 0.015, 0.0))
    return _part(name, "support", [seat, post, foot], position, 0.0)


def synthetic_workplace(
    desk_height: float = 0.72,
    tilt_deg: float = 0.0,
    seat: str = "chair",
    seat_height: float | None = None,
    width: float = 1.4,
    depth: float = 0.7,
    yaw: float = 0.0,
    offset: Sequence[float] = (0.0, 0.0, 0.0),
    seat_distance: float = 0.34,
) -> Workplace:
    """A procedural desk and seat (the builders above) and their workplace.

    seat : ``"chair"``, ``"stool"`` or ``"none"`` (standing). ``seat_height`` defaults to
    ``desk_height - 0.27`` m. ``seat_distance`` is from the desk's front edge back to the seat
    centre, m. ``yaw`` turns the whole workplace about +Y.
    """
    off = np.asarray(offset, dtype=np.float64)
    rot = yaw_matrix(yaw)
    parts: list[Part] = [desk(desk_height, width, depth, tilt_deg, position=off, yaw=yaw)]
    forward = rot @ np.array([0.0, 0.0, 1.0])
    edge = off + rot @ np.array([0.0, desk_height, -depth / 2])
    seat_pos = None
    if seat != "none":
        sh = desk_height - 0.27 if seat_height is None else seat_height
        centre = edge - forward * seat_distance
        centre[1] = off[1]
        if seat == "chair":
            parts.append(chair(sh, position=centre, yaw=yaw))
        elif seat == "stool":
            parts.append(stool(sh, position=centre))
        else:
            raise InputError(
                f"synthetic_workplace: seat must be chair, stool or none, got {seat!r}"
            )
        seat_pos = centre + UP * sh
    t = np.radians(tilt_deg)
    normal = np.cos(t) * UP - np.sin(t) * forward
    scene = Scene(
        parts, floor=float(off[1]), name=f"desk{desk_height:.2f}-tilt{tilt_deg:.0f}-{seat}"
    )
    return Workplace(edge, forward, normal, width, depth, float(off[1]), seat_pos, scene)
