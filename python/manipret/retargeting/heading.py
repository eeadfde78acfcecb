"""Which way a user of a scene faces, and the yaw (rad, about +Y) that turns the source
user's heading into the target's: the root turn applied to a retargeted motion."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from manipret.scene.scene import Scene
from manipret.scene.workplace import Workplace

__all__ = ["yaw_of", "user_heading", "yaw_delta"]


def yaw_of(f: NDArray) -> float:
    """Yaw (rad) of a direction ``(3,)``: 0 along +Z, positive toward +X."""
    return float(np.arctan2(f[0], f[2]))


def user_heading(scene: Scene, wp: Workplace | None) -> NDArray | None:
    """The direction ``(3,)`` a user of ``scene`` faces: into the task plane, else out of the
    primary seat's front; None without either."""
    if wp is not None:
        return np.asarray(wp.forward, dtype=np.float64)
    seats = scene.support_regions().seats
    if seats:
        return np.asarray(seats[0].front, dtype=np.float64)
    return None


def yaw_delta(source: Scene, target: Scene, src_wp: Workplace | None, tgt_wp: Workplace) -> float:
    """Yaw (rad) that turns the source user's heading into the target's: workplace to
    workplace, or seat to seat when the source has no task part; 0 without a source heading."""
    if src_wp is not None:
        return yaw_of(tgt_wp.forward) - yaw_of(src_wp.forward)
    src = user_heading(source, None)
    tgt_seats = target.support_regions().seats
    tgt = np.asarray(tgt_seats[0].front, dtype=np.float64) if tgt_seats else tgt_wp.forward
    return 0.0 if src is None else yaw_of(tgt) - yaw_of(src)
