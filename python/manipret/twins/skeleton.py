"""Forward kinematics in NumPy: ``G_j = G_parent(j) · T(offset_j) · R(q_j)``."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from manipret.body.rotations import quat_multiply, quat_rotate

__all__ = ["forward"]


def forward(
    parents: ArrayLike, offsets: ArrayLike, rotations: ArrayLike, root_positions: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """World positions ``(F, J, 3)`` and rotations ``(F, J, 4)`` (float64).

    parents : (J,) int, offsets : (J, 3) m, rotations : (F, J, 4) xyzw, root_positions : (F, 3) m.
    """
    parents = np.asarray(parents)
    offsets = np.asarray(offsets, dtype=np.float64)
    rot = np.asarray(rotations, dtype=np.float64)
    root = np.asarray(root_positions, dtype=np.float64)
    f, j = rot.shape[:2]
    pos = np.zeros((f, j, 3))
    glob = np.zeros((f, j, 4))
    for k in range(j):
        p = parents[k]
        if p < 0:
            pos[:, k] = root + offsets[k]
            glob[:, k] = rot[:, k]
        else:
            pos[:, k] = pos[:, p] + quat_rotate(glob[:, p], offsets[k])
            glob[:, k] = quat_multiply(glob[:, p], rot[:, k])
    return pos, glob
