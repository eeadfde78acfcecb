"""Points on the body for the pipeline: sample points along the bone axes (the push-out's
points) and foot stance (which foot is planted on the floor in which frame).

Units: metres, seconds; ``F`` frames, ``J`` joints, ``K`` body points. The penetration
*metric* does not use these points: it samples the capsules of
:mod:`manipret.body.capsules` densely (:mod:`manipret.report.volume`), so the solver is never
graded on the points it optimises.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from manipret.body.skeleton import Skeleton
from manipret.errors import InputError

__all__ = [
    "STANCE_HEIGHT",
    "STANCE_SPEED",
    "body_points",
    "body_point_joints",
    "foot_joints",
    "foot_tracks",
    "foot_contacts",
]

STANCE_HEIGHT = 0.05  # m above the floor
STANCE_SPEED = 0.5  # m/s, horizontal

F64 = NDArray[np.float64]


def as_positions(skeleton: Skeleton, positions: ArrayLike, name: str = "positions") -> F64:
    """``positions`` as (F, J, 3) float64 (a (J, 3) pose becomes one frame); InputError on a
    wrong shape."""
    p = np.asarray(positions, dtype=np.float64)
    if p.ndim == 2:
        p = p[None]
    if p.ndim != 3 or p.shape[1:] != (len(skeleton), 3):
        raise InputError(f"{name}: shape {np.shape(positions)}, expected (F, {len(skeleton)}, 3)")
    return p


def check_fps(fps: float) -> float:
    """``fps`` as a float; InputError unless positive and finite."""
    if not (fps > 0 and math.isfinite(fps)):
        raise InputError(f"fps must be positive and finite, got {fps}")
    return float(fps)


# ----------------------------------------------------------------------------- bone points


def _bones(skeleton: Skeleton) -> NDArray[np.int64]:
    return np.nonzero((skeleton.parents >= 0) & (skeleton.bone_lengths() > 0))[0]


def body_point_joints(skeleton: Skeleton, per_bone: int = 3) -> NDArray[np.int64]:
    """``(K,)`` joint index of every point :func:`body_points` returns: the J joints
    themselves, then for each bone (joint with a parent, non-zero offset, in joint order)
    ``per_bone`` points that belong to the bone's child joint."""
    if per_bone < 0:
        raise InputError(f"per_bone must be >= 0, got {per_bone}")
    return np.concatenate([np.arange(len(skeleton)), np.repeat(_bones(skeleton), per_bone)])


def body_points(skeleton: Skeleton, positions: ArrayLike, per_bone: int = 3) -> NDArray[np.float32]:
    """Sample points on the body's bone segments (the push-out's points).

    Parameters
    ----------
    positions : (F, J, 3) or (J, 3) world joint positions, metres.
    per_bone : points inside each bone, at ``t = (k + 1) / (per_bone + 1)`` from parent to child.

    Returns ``(F, K, 3)`` float32 (``(K, 3)`` for one pose), ``K = J + bones · per_bone``,
    ordered as :func:`body_point_joints`.
    """
    single = np.ndim(positions) == 2
    p = as_positions(skeleton, positions)
    if per_bone < 0:
        raise InputError(f"per_bone must be >= 0, got {per_bone}")
    bones = _bones(skeleton)
    t = (np.arange(per_bone) + 1.0) / (per_bone + 1.0)
    a = p[:, skeleton.parents[bones]][:, :, None]  # (F, B, 1, 3)
    b = p[:, bones][:, :, None]
    inner = (a + (b - a) * t[None, None, :, None]).reshape(len(p), -1, 3)
    out = np.concatenate([p, inner], axis=1).astype(np.float32)
    return out[0] if single else out


# ----------------------------------------------------------------------------- feet


def foot_joints(skeleton: Skeleton) -> list[list[int]]:
    """``[[left foot joints], [right foot joints]]``: the ankle and, if the skeleton has one,
    the toe joint of each foot (roles ``{side}_foot`` and ``{side}_toe``)."""
    feet = []
    for side in ("left", "right"):
        idx = [skeleton.role(f"{side}_foot")]
        if f"{side}_toe" in skeleton.roles:
            idx.append(skeleton.role(f"{side}_toe"))
        feet.append(idx)
    return feet


def foot_tracks(skeleton: Skeleton, positions: ArrayLike, floor: float | None) -> tuple[F64, F64]:
    """Per foot, the height of its lowest joint above ``floor`` ``(F, 2)`` and that joint's
    horizontal displacement since the previous frame ``(F, 2)`` (0 at frame 0), metres.

    ``floor`` ``None``: the lowest joint of the motion. Columns: left, right foot.
    """
    p = as_positions(skeleton, positions)
    if floor is None:
        floor = float(p[:, :, 1].min())
    heights = np.empty((len(p), 2))
    slide = np.zeros((len(p), 2))
    for k, idx in enumerate(foot_joints(skeleton)):
        fp = p[:, idx]  # (F, n, 3)
        low = np.argmin(fp[:, :, 1], axis=1)  # the joint that touches, per frame
        rows = np.arange(len(p))
        heights[:, k] = fp[rows, low, 1] - floor
        if len(p) > 1:
            # The same joint in both frames: no jump when the lowest joint changes.
            d = fp[rows[1:], low[1:]] - fp[rows[:-1], low[1:]]
            slide[1:, k] = np.hypot(d[:, 0], d[:, 2])
    return heights, slide


def foot_contacts(
    positions: ArrayLike,
    skeleton: Skeleton,
    floor: float | None = 0.0,
    fps: float = 30.0,
    *,
    height: float = STANCE_HEIGHT,
    speed: float | None = STANCE_SPEED,
) -> NDArray[np.bool_]:
    """Stance detection: which foot is planted on the floor in which frame.

    Parameters
    ----------
    positions : (F, J, 3) world joint positions, metres.
    floor : floor height, metres (``None``: the lowest joint of the motion).
    fps : frames per second.
    height : a foot is planted when its lowest joint (ankle or toe) is below ``floor + height``…
    speed : …and it moves horizontally slower than ``speed`` m/s (``None``: height only).

    Returns ``(F, 2)`` bool, columns left and right foot.
    """
    fps = check_fps(fps)
    h, slide = foot_tracks(skeleton, positions, floor)
    planted = h < height
    if speed is not None:
        if len(slide) > 1:
            slide[0] = slide[1]  # frame 0 has no previous frame: take the next step's speed
        planted &= slide * fps < speed
    return planted
