"""Where the hands are and whether the eyes are on them, per pose (the extended features).

The paper's three features (:mod:`manipret.classify.features`) see the desk from the head and
the body from above; they cannot tell a typist from someone who rests their hands on the
keyboard and looks away, or from someone resting the head on the forearms (README,
*Classifier and generator*). These features read the same pose and the same scene, nothing a
synthetic rule knows and a capture does not (no interaction type, no target):

* ``gaze_hand_angle_mean`` / ``gaze_hand_angle_min``: the angle (rad, 0–π) between the gaze
  axis (:func:`~manipret.classify.features.head_frames`) and the direction from the head
  centre to each wrist (the ``left_hand`` / ``right_hand`` joints), the mean of both and the
  smaller: manipulating is eyes on the working hands;
* ``hand_surface_distance_scaled``: the nearer wrist's distance to the work surface (the task
  plane's polygon, :meth:`~manipret.scene.scene.Scene.task_plane`): its height above the
  plane and, beside the polygon, how far outside it, m;
* ``hand_inside_scaled``: how far the wrist deepest over the work surface is inside the
  polygon's boundary (negative beside it), m;
* ``hands_apart_scaled``: the distance between the two wrists, m;
* ``head_hand_scaled``: the head centre's distance to the nearer wrist, m.

Lengths are scaled to a body :data:`~manipret.constants.DEFAULT_HEIGHT` tall (times
``DEFAULT_HEIGHT / stature``, as the paper's distance and area). Wrists, not the hand's end
sites: every rig has them (:data:`~manipret.body.roles.REQUIRED_ROLES`). Plain NumPy: a few
vector operations per pose, no rays.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from manipret.body.skeleton import Skeleton
from manipret.constants import DEFAULT_HEIGHT
from manipret.scene.scene import Scene

__all__ = ["HAND_FEATURE_NAMES", "hand_features", "polygon_signed_distance"]

#: The columns of :func:`hand_features`.
HAND_FEATURE_NAMES: tuple[str, ...] = (
    "gaze_hand_angle_mean",
    "gaze_hand_angle_min",
    "hand_surface_distance_scaled",
    "hand_inside_scaled",
    "hands_apart_scaled",
    "head_hand_scaled",
)


def polygon_signed_distance(points: NDArray, polygon: NDArray) -> NDArray[np.float64]:
    """Signed distance ``(n,)`` of 2-D ``points (n, 2)`` to the boundary of ``polygon (k, 2)``
    (any orientation): positive inside, negative outside, same unit."""
    from manipret.classify.features import _in_polygon

    a = np.asarray(polygon, dtype=np.float64)
    ab = np.roll(a, -1, axis=0) - a
    ap = np.asarray(points, dtype=np.float64)[:, None, :] - a[None]
    t = np.clip((ap * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-18), 0.0, 1.0)
    gap = ap - t[..., None] * ab
    d = np.sqrt((gap * gap).sum(-1)).min(axis=1)
    return np.where(_in_polygon(np.asarray(points, dtype=np.float64), a), d, -d)


def hand_features(
    skeleton: Skeleton,
    positions: NDArray,
    heads: NDArray,
    gaze: NDArray,
    scene: Scene,
) -> NDArray[np.float32]:
    """The columns :data:`HAND_FEATURE_NAMES` ``(n, 6)`` float32 of each pose.

    positions : ``(n, J, 3)`` world joint positions, m; heads : ``(n, 3)`` head centres, m;
    gaze : ``(n, 3)`` unit gaze axes (both from
    :func:`~manipret.classify.features.head_frames`); scene : its task plane is the work
    surface (:class:`~manipret.errors.SceneError` without one)."""
    from manipret.classify.features import _plane_frame

    k = DEFAULT_HEIGHT / float(skeleton.stature)
    c, u, v, poly = _plane_frame(scene)
    normal = np.asarray(scene.task_plane().normal, dtype=np.float64)
    head = np.asarray(heads, dtype=np.float64)
    axis = np.asarray(gaze, dtype=np.float64)
    wrists = [
        np.asarray(positions[:, skeleton.role(f"{s}_hand")], dtype=np.float64)
        for s in ("left", "right")
    ]
    angle, surface, inside, reach = [], [], [], []
    for p in wrists:
        q = p - c
        s = polygon_signed_distance(np.stack([q @ u, q @ v], axis=1), poly)
        surface.append(np.hypot(q @ normal, np.maximum(0.0, -s)))
        inside.append(s)
        to_hand = p - head
        dist = np.linalg.norm(to_hand, axis=1)
        cos = (to_hand * axis).sum(axis=1) / np.maximum(dist, 1e-9)
        angle.append(np.arccos(np.clip(cos, -1.0, 1.0)))
        reach.append(dist)
    out = np.stack(
        [
            0.5 * (angle[0] + angle[1]),
            np.minimum(angle[0], angle[1]),
            k * np.minimum(surface[0], surface[1]),
            k * np.maximum(inside[0], inside[1]),
            k * np.linalg.norm(wrists[0] - wrists[1], axis=1),
            k * np.minimum(reach[0], reach[1]),
        ],
        axis=1,
    )
    return out.astype(np.float32)
