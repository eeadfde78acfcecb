"""Checks every synthesised pose must pass (issue 10 §4): it meets its own hard targets and
its body stays out of the furniture it is made for.

* **hard targets**: the largest distance (m) between a joint and its priority-0 target
  (pelvis, feet, hands, elbows a rule places), measured by forward kinematics of the final pose
  (after the capture-like rotation noise), not taken from the IK's residuals;
* **penetration**: the body volume of :mod:`manipret.body.capsules` (one capsule per bone)
  against the furniture, as the quality report measures it
  (:func:`manipret.report.volume.capsule_penetration`: samples at most 2 cm apart along each
  bone, the floor plane included), and bones whose segment crosses a furniture surface
  (:func:`manipret.report.volume.bone_crossings`).

A pose is kept when its target error is within :data:`TARGET_TOLERANCE`, its capsules within
:data:`PENETRATION_LIMIT` of the furniture and no bone crosses a surface.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from manipret.body.skeleton import Skeleton
from manipret.report.volume import bone_crossings, capsule_penetration
from manipret.scene.scene import Scene

__all__ = ["TARGET_TOLERANCE", "PENETRATION_LIMIT", "capsule_depth", "target_error"]

#: A pose whose hard targets are missed by more than this (m) is dropped.
TARGET_TOLERANCE = 0.01
#: A pose whose capsules reach deeper than this (m) into the furniture is dropped.
PENETRATION_LIMIT = 0.01


def capsule_depth(
    skeleton: Skeleton, positions: NDArray, scene: Scene
) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    """Deepest capsule overlap ``(n,)`` float32 (m, 0 when clear) of each pose with the
    scene, and ``(n,)`` bool: some bone's segment crosses a furniture surface.

    positions : (n, J, 3) world joint positions, m."""
    pen = capsule_penetration(skeleton, positions, scene)
    cross = bone_crossings(skeleton, positions, scene)
    return pen.depth.astype(np.float32), np.asarray(cross.per_frame > 0, dtype=bool)


def target_error(
    skeleton: Skeleton,
    positions: NDArray,
    targets: dict[str, NDArray],
    weights: dict[str, NDArray],
    hard: set[str],
) -> NDArray[np.float32]:
    """Largest distance ``(n,)`` float32 (m) of the ``hard`` joints from their targets on the
    rows where the target's weight is positive (0 where a pose has none)."""
    n = positions.shape[0]
    worst = np.zeros(n)
    for name in hard:
        w = weights.get(name)
        if w is None:
            continue
        d = np.linalg.norm(positions[:, skeleton.index(name)] - targets[name], axis=1)
        worst = np.maximum(worst, np.where(w > 0, d, 0.0))
    return worst.astype(np.float32)
