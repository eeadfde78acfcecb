"""Natural-posture hints shared by the pose synthesiser and the reference-pose generator.

The IK core finds *a* pose that meets the targets; which one depends on where it starts and
on the soft targets it is given. Two hints keep arms human:

* :func:`turn_bone` — swing a joint so that one of its bones points a given way (clamped to
  the joint's limits): the trunk's flexion shared along the spine, arms hanging at the
  sides as a start for the IK instead of the T-pose;
* :func:`elbow_hints` — soft elbow targets below the shoulder–hand line and a little
  outward, as people hold their arms: without them the elbow's swivel is free and the IK
  may drop an elbow into the desk or twist the trunk to reach.

Every function works through the skeleton's roles, so any humanoid skeleton is served.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from numpy.typing import NDArray

from manipret.body.rotations import quat_conjugate, quat_from_axis_angle, quat_multiply
from manipret.body.skeleton import Skeleton
from manipret.constants import DEFAULT_HEIGHT, UP

__all__ = ["turn_bone", "hang_arms", "elbow_hints", "ARM_SIDES"]


#: (side sign along the body's left axis, upper-arm role, forearm role, hand role).
ARM_SIDES: tuple[tuple[float, str, str, str], ...] = (
    (1.0, "left_upper_arm", "left_forearm", "left_hand"),
    (-1.0, "right_upper_arm", "right_forearm", "right_hand"),
)


def turn_bone(
    sk: Skeleton,
    rotations: NDArray,
    root_positions: NDArray,
    joint: int,
    a: int,
    b: int,
    want: NDArray,
    share: float | NDArray = 1.0,
) -> NDArray[np.float64]:
    """Rotate ``joint`` so that the direction from joint ``a`` to joint ``b`` (both below it)
    turns ``share`` of the way to ``want``, clamped to the joint's limits.

    rotations : (n, J, 4) local xyzw; root_positions : (n, 3) m; want : (n, 3) or (3,) unit
    world direction; share : fraction of the turn (scalar or (n,)). Returns new ``(n, J, 4)``
    float64 rotations (only ``joint`` changes)."""
    rot = np.array(rotations, dtype=np.float64)
    n = rot.shape[0]
    pos, glob = sk.forward(rot.astype(np.float32), root_positions, with_globals=True)
    cur = (pos[:, b] - pos[:, a]).astype(np.float64)
    cur /= np.maximum(np.linalg.norm(cur, axis=1, keepdims=True), 1e-9)
    w = np.broadcast_to(np.asarray(want, dtype=np.float64), (n, 3))
    axis = np.cross(cur, w)
    sin = np.linalg.norm(axis, axis=1)
    ang = np.arctan2(sin, np.sum(cur * w, axis=1)) * np.broadcast_to(share, (n,))
    axis = np.where(sin[:, None] > 1e-12, axis / np.maximum(sin, 1e-12)[:, None], UP)
    g = quat_multiply(quat_from_axis_angle(axis, ang), glob[:, joint].astype(np.float64))
    parent = sk.parents[joint]
    local = g if parent < 0 else quat_multiply(quat_conjugate(glob[:, parent]), g)
    rot[:, joint] = sk.clamp_to_limits(joint, local)
    return rot


def _left_of(sk: Skeleton, positions: NDArray) -> NDArray:
    """The body's left axis ``(n, 3)`` from the hip joints (right hip to left hip)."""
    d = positions[:, sk.role("left_thigh")] - positions[:, sk.role("right_thigh")]
    return d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)


def hang_arms(
    sk: Skeleton, rotations: NDArray, root_positions: NDArray, forward: NDArray
) -> NDArray[np.float64]:
    """Arms hanging at the sides with the forearms forward: a start for the IK far better
    than the T-pose (whose elbows may fold either way). forward : (3,) the body's front.
    Returns new ``(n, J, 4)`` float64 rotations."""
    rot = np.asarray(rotations, dtype=np.float64)
    f = np.asarray(forward, dtype=np.float64)
    for side, upper, fore, hand in ARM_SIDES:
        if not all(r in sk.roles for r in (upper, fore, hand)):
            continue
        u, e, h = sk.role(upper), sk.role(fore), sk.role(hand)
        pos = sk.forward(rot.astype(np.float32), root_positions)
        left = _left_of(sk, pos)
        down = -0.9 * UP + 0.25 * f + 0.2 * side * left
        rot = turn_bone(
            sk, rot, root_positions, u, u, e, down / np.linalg.norm(down, axis=1)[:, None]
        )
        ahead = 0.8 * f - 0.5 * UP
        rot = turn_bone(sk, rot, root_positions, e, e, h, ahead / np.linalg.norm(ahead))
    return rot


def elbow_hints(
    sk: Skeleton, positions: NDArray, hands: Mapping[str, NDArray]
) -> dict[str, tuple[str, NDArray[np.float64]]]:
    """Soft elbow targets ``{forearm joint name: (hand key, (n, 3) target)}`` for the hands
    in ``hands``.

    positions : (n, J, 3) joints of the starting pose (shoulders and hips, m); hands :
    ``{hand joint or role name: (n, 3)}`` hand targets (other keys are ignored); the hand
    key returned is the one of ``hands`` the elbow follows. Each elbow goes 14 cm (for a
    1.75 m body) below the middle of the shoulder–hand line and 5 cm outward."""
    scale = sk.stature / DEFAULT_HEIGHT
    left = _left_of(sk, positions)
    out: dict[str, tuple[str, NDArray[np.float64]]] = {}
    for side, upper, fore, hand in ARM_SIDES:
        key = next((k for k in (hand, sk.roles.get(hand)) if k is not None and k in hands), None)
        if key is None or fore not in sk.roles:
            continue
        mid = 0.5 * (positions[:, sk.role(upper)] + np.asarray(hands[key], dtype=np.float64))
        out[sk.roles[fore]] = (key, mid - UP * (0.14 * scale) + side * left * (0.05 * scale))
    return out
