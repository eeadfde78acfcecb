"""Where a character looks: the gaze axis of the head, and aiming the head at a point.

The visual field of the manipulation features (:mod:`manipret.classify.features`) is a cone around
the gaze axis: the head's local ``+Z`` (the face direction at rest) pitched down by
:data:`GAZE_PITCH` (people look a little below the head's forward axis).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from manipret.body.rotations import (
    quat_conjugate,
    quat_from_axis_angle,
    quat_multiply,
    quat_rotate,
    quat_slerp,
)
from manipret.body.skeleton import Skeleton

__all__ = ["GAZE_PITCH", "GAZE_LOCAL", "gaze_axis", "aim_head"]

#: Gaze axis below the head's forward axis, radians.
GAZE_PITCH = float(np.radians(12.0))
#: Gaze axis in the head's local frame (unit): forward (+Z), pitched down.
GAZE_LOCAL = np.array([0.0, -np.sin(GAZE_PITCH), np.cos(GAZE_PITCH)])


def gaze_axis(head_global: NDArray) -> NDArray[np.float64]:
    """World gaze directions ``(..., 3)`` from head world rotations ``(..., 4)`` xyzw."""
    return quat_rotate(head_global, GAZE_LOCAL)


def _shortest_arc(a: NDArray, b: NDArray) -> NDArray[np.float64]:
    """Rotations ``(n, 4)`` taking unit vectors ``a`` to ``b`` (both ``(n, 3)``)."""
    axis = np.cross(a, b)
    s = np.linalg.norm(axis, axis=-1)
    c = np.sum(a * b, axis=-1)
    angle = np.arctan2(s, c)
    safe = np.where(
        s[:, None] > 1e-9, axis / np.maximum(s, 1e-12)[:, None], np.array([0.0, 1.0, 0.0])
    )
    return quat_from_axis_angle(safe, angle)


def aim_head(
    skeleton: Skeleton,
    rotations: NDArray,
    root_positions: NDArray,
    targets: NDArray,
    *,
    neck_share: float = 0.4,
) -> NDArray[np.float32]:
    """Turn neck and head so that the gaze axis points at ``targets``.

    rotations : (n, J, 4) local rotations; root_positions : (n, 3) m; targets : (n, 3) world
    points, m. The turn is split between the neck (``neck_share``) and the head, each clamped
    to its joint limits, so the gaze may fall short of a target out of reach. Returns new
    ``(n, J, 4)`` float32 rotations; other joints are unchanged.
    """
    rot = np.array(rotations, dtype=np.float64)
    neck, head = skeleton.role("neck"), skeleton.role("head")
    for share, j in ((neck_share, neck), (1.0, head)):
        pos, glob = skeleton.forward(rot.astype(np.float32), root_positions, with_globals=True)
        g_head = glob[:, head].astype(np.float64)
        want = targets - pos[:, head]
        want /= np.maximum(np.linalg.norm(want, axis=-1, keepdims=True), 1e-9)
        delta = quat_slerp(
            np.array([0.0, 0.0, 0.0, 1.0]), _shortest_arc(gaze_axis(g_head), want), share
        )
        g_j = glob[:, j].astype(np.float64)
        parent = skeleton.parents[j]
        g_parent = glob[:, parent].astype(np.float64)
        local = quat_multiply(quat_conjugate(g_parent), quat_multiply(delta, g_j))
        rot[:, j] = skeleton.clamp_to_limits(j, local)
    return rot.astype(np.float32)
