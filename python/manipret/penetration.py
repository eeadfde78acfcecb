"""Taking the body out of furniture: push-out rounds of the prioritised IK.

Body points along the bones (:func:`manipret.metrics.body_points`) that lie inside the
furniture (negative signed distance) get an IK target just outside the surface, on the
child joint of their bone, one priority level below the contacts; the pose is solved again
from where it was. A few rounds resolve what one round's targets leave.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from numpy.typing import NDArray

from .ik import solve_ik
from .metrics import body_point_joints, body_points
from .scene import Scene
from .skeleton import Skeleton

__all__ = ["resolve_penetration", "PENETRATION_TOLERANCE"]

#: Points deeper than this (m) are pushed out.
PENETRATION_TOLERANCE = 1e-3


def resolve_penetration(
    skeleton: Skeleton,
    rotations: NDArray,
    root_positions: NDArray,
    scene: Scene,
    targets: Mapping[str, NDArray],
    priorities: Mapping[str, int],
    reference: tuple[NDArray, NDArray],
    *,
    weights: Mapping[str, NDArray] | None = None,
    passes: int = 2,
    margin: float = 0.01,
    posture_weight: float = 0.1,
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Push the body of ``n`` poses out of ``scene``.

    rotations : (n, J, 4); root_positions : (n, 3); targets / priorities / weights : the IK
    targets that must keep holding (``(n, 3)`` each); reference : the posture reference.
    Returns new ``(rotations, root_positions)``.
    """
    sk = skeleton
    rot = np.asarray(rotations, dtype=np.float32)
    root = np.asarray(root_positions, dtype=np.float32)
    n = rot.shape[0]
    owner = body_point_joints(sk)
    push_prio = max(priorities.values(), default=0) + 1
    for _ in range(passes):
        pos = sk.forward(rot, root)
        pts = body_points(sk, pos)
        k = pts.shape[1]
        cp = scene.closest_points(pts.reshape(-1, 3))
        sd = cp.signed_distance.reshape(n, k)
        inside = sd < -PENETRATION_TOLERANCE
        if not inside.any():
            break
        tg = {
            name: np.broadcast_to(np.asarray(v, dtype=np.float64), (n, 3))
            for name, v in targets.items()
        }
        w = {name: np.ones(n) for name in tg}
        if weights:
            w.update(
                {
                    name: np.broadcast_to(np.asarray(v, dtype=np.float64), (n,))
                    for name, v in weights.items()
                }
            )
        pr = dict(priorities)
        normals = cp.normal.reshape(n, k, 3)
        for j in np.unique(owner[inside.any(axis=0)]):
            name = sk.names[j]
            if name in tg or sk.end_sites[j] and sk.parents[j] < 0:
                continue
            m = inside & (owner == j)[None]
            hit = m.any(axis=1)
            deepest = np.argmin(np.where(m, sd, np.inf), axis=1)
            d = sd[np.arange(n), deepest]
            nrm = normals[np.arange(n), deepest]
            push = (-d + margin)[:, None] * nrm
            tg[name] = np.where(hit[:, None], pos[:, j] + push, pos[:, j])
            w[name] = hit.astype(np.float64)
            pr[name] = push_prio
        res = solve_ik(
            sk,
            tg,
            priorities=pr,
            weights=w,
            reference=reference,
            init=(rot, root),
            posture_weight=posture_weight,
        )
        rot, root = res.rotations, res.root_positions
    return rot, root
