"""The body volume: one capsule per bone, radii scaled with the body's stature.

The same capsules serve the projected-area feature (classify), the penetration metric
(report) and the pictures. A bone is a (parent, child) pair of joints with a non-zero offset.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from manipret.body.skeleton import Skeleton
from manipret.constants import DEFAULT_HEIGHT

__all__ = ["CAPSULE_RADII", "body_capsules"]

#: Capsule radius (m, for a body 1.75 m tall) of the bone that starts at a joint of each role;
#: bones from joints without a listed role get ``"default"``.
CAPSULE_RADII: dict[str, float] = {
    "pelvis": 0.12,
    "spine": 0.12,
    "chest": 0.12,
    "neck": 0.05,
    "head": 0.09,
    "left_shoulder": 0.05,
    "right_shoulder": 0.05,
    "left_upper_arm": 0.045,
    "right_upper_arm": 0.045,
    "left_forearm": 0.04,
    "right_forearm": 0.04,
    "left_hand": 0.035,
    "right_hand": 0.035,
    "left_thigh": 0.075,
    "right_thigh": 0.075,
    "left_shin": 0.05,
    "right_shin": 0.05,
    "left_foot": 0.04,
    "right_foot": 0.04,
    "default": 0.06,
}


def body_capsules(skeleton: Skeleton) -> tuple[NDArray[np.int32], NDArray[np.float32]]:
    """Bones ``(B, 2)`` int32 (parent, child) and capsule radii ``(B,)`` float32 in metres."""
    by_joint = {skeleton.index(j): r for r, j in skeleton.roles.items()}
    h = skeleton.stature
    bones, radii = [], []
    for c, p in enumerate(skeleton.parents):
        if p < 0 or np.linalg.norm(skeleton.offsets[c]) < 1e-4:
            continue
        role = by_joint.get(int(p), "default")
        bones.append((int(p), c))
        radii.append(CAPSULE_RADII.get(role, CAPSULE_RADII["default"]) * h / DEFAULT_HEIGHT)
    return np.asarray(bones, dtype=np.int32), np.asarray(radii, dtype=np.float32)
