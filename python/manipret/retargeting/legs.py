"""Two-bone legs against the furniture: the knee of a leg from hip to ankle, and whether such
a leg's thigh and shin capsules (the metric's radii) overlap or cross the seats. Used by the
seated foot pins (:mod:`manipret.retargeting.feet`) and the perch
(:mod:`manipret.retargeting.perch`)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from manipret.body.capsules import CAPSULE_RADII, CAPSULE_SPACING
from manipret.body.skeleton import Skeleton
from manipret.constants import DEFAULT_HEIGHT
from manipret.report.volume import furniture_of, trusted_signed_distance
from manipret.scene.scene import Scene

__all__ = [
    "HIGH_SEAT",
    "LEGS",
    "approach_landings",
    "capsule_depths",
    "leg_crosses",
    "leg_depth",
    "seat_parts",
    "thigh_seat_depth",
    "two_bone_knee",
]

#: A seat is high for a leg (:func:`leg_crosses`) when its seated hip is more than this many
#: shin lengths above the foot's target: a level thigh cannot put the foot there, the thigh
#: must slope down over the seat's edge (a bar stool, not an armchair: 75_17's club armchair
#: lost its jerk goal, ×1.70 → ×2.11, when its feet were let go).
HIGH_SEAT = 1.1


#: (foot role, hip joint role, knee role) of each side, in :attr:`~manipret.retargeting.feet.StancePins.roles` order.
LEGS = (("left_foot", "left_thigh", "left_shin"), ("right_foot", "right_thigh", "right_shin"))


def capsule_depths(
    sk: Skeleton,
    side: int,
    hips: NDArray,
    ankles: NDArray,
    bend: NDArray,
    furn: Scene,
    segments: tuple[str, ...] = ("thigh", "shin"),
    samples: int | None = None,
) -> NDArray:
    """(n,) deepest overlap (m; negative: the clearance) with ``furn`` of leg ``side``'s
    capsules (the metric's radii, scaled to the body) named in ``segments`` ("thigh", "shin"),
    of two-bone legs (the skeleton's lengths) from ``hips`` to ``ankles`` ``(n, 3)`` (or
    ``(3,)``), bent toward ``bend`` ``(n, 3)`` or ``(3,)``; each bone sampled at ``samples``
    points, or (None) no more than :data:`~manipret.body.capsules.CAPSULE_SPACING` apart as
    the metric samples it."""
    foot, _, knee_role = LEGS[side]
    lengths = sk.bone_lengths()
    thigh, shin = float(lengths[sk.role(knee_role)]), float(lengths[sk.role(foot)])
    h = np.asarray(hips, dtype=np.float64)
    a = np.broadcast_to(np.asarray(ankles, dtype=np.float64), h.shape)
    knee = two_bone_knee(h, a, thigh, shin, bend)
    scale = sk.stature / DEFAULT_HEIGHT
    depth = np.full(len(h), -np.inf)
    for p0, p1, seg, length in ((h, knee, "thigh", thigh), (knee, a, "shin", shin)):
        if seg not in segments:
            continue
        k = samples if samples is not None else max(2, int(np.ceil(length / CAPSULE_SPACING)) + 1)
        t = np.linspace(0.0, 1.0, k)[None, :, None]
        pts = p0[:, None] + (p1 - p0)[:, None] * t
        sd, _ = trusted_signed_distance(furn, pts.reshape(-1, 3))
        depth = np.maximum(depth, (CAPSULE_RADII[seg] * scale - sd.reshape(len(h), k)).max(axis=1))
    return depth


def leg_depth(
    sk: Skeleton, side: int, hips: NDArray, knees: NDArray, ankle: NDArray, scene: Scene
) -> float:
    """Deepest overlap (m) with the furniture of leg ``side``'s thigh and shin capsules from
    the hips ``(n, 3)`` to ``ankle (3,)``, the knees bent toward the reference knees ``knees
    (n, 3)`` (:func:`capsule_depths`, 9 samples a bone); 0 when clear. The floor does not
    count."""
    furn = furniture_of(scene)
    if furn is None or not len(hips):
        return 0.0
    depth = capsule_depths(sk, side, hips, ankle, knees - hips, furn, samples=9)
    return max(float(depth.max()), 0.0)


def leg_crosses(
    sk: Skeleton, side: int, hip: NDArray, knee: NDArray, ankle: NDArray, scene: Scene
) -> bool:
    """Whether the thigh or shin of leg ``side`` from ``hip (3,)`` to ``ankle (3,)``, the knee
    bent toward ``knee (3,)`` (two bones of the skeleton's lengths), crosses a surface of
    the furniture (the floor does not count), as the metric's bone crossings test a bone.
    The hip is raised by the thigh's capsule radius: the solve holds the thigh's flesh, not
    its axis, out of a seat (a seated reference hip may lie on the seat's top). Only the
    seats count (a shin under a table is leg room's)."""
    furn = seat_parts(scene)
    if furn is None:
        return False
    _, _, knee_role = LEGS[side]
    lengths = sk.bone_lengths()
    if hip[1] - ankle[1] <= HIGH_SEAT * float(lengths[sk.role(LEGS[side][0])]):
        return False
    lift = np.array([0.0, CAPSULE_RADII["thigh"] * sk.stature / DEFAULT_HEIGHT, 0.0])
    h, a = np.asarray(hip, dtype=np.float64) + lift, np.asarray(ankle, dtype=np.float64)
    k = two_bone_knee(h, a, float(lengths[sk.role(knee_role)]),
                      float(lengths[sk.role(LEGS[side][0])]), np.asarray(knee) - h)  # fmt: skip
    starts, d = np.stack([h, k]), np.stack([k - h, a - k])
    length = np.linalg.norm(d, axis=1)
    hits = furn.raycast(starts, d, max_distance=float(length.max()))
    t = np.asarray(hits.distance, dtype=np.float64)
    return bool(np.any((np.asarray(hits.part) >= 0) & (t <= length) & (length > 0)))


def two_bone_knee(hip: NDArray, ankle: NDArray, l1: float, l2: float, bend: NDArray) -> NDArray:
    """Knees ``(..., 3)`` of two-bone legs (thigh ``l1``, shin ``l2`` m) from ``hip`` to
    ``ankle`` (``(..., 3)``), bent toward ``bend (3,)``; an ankle out of reach gets the
    straight leg's knee toward it."""
    d_vec = ankle - hip
    d = np.linalg.norm(d_vec, axis=-1, keepdims=True)
    u = d_vec / np.maximum(d, 1e-9)
    d = np.clip(d, abs(l1 - l2) + 1e-6, l1 + l2 - 1e-6)
    a = (l1 * l1 - l2 * l2 + d * d) / (2 * d)
    h = np.sqrt(np.maximum(l1 * l1 - a * a, 0.0))
    b = bend - np.sum(bend * u, axis=-1, keepdims=True) * u
    b /= np.maximum(np.linalg.norm(b, axis=-1, keepdims=True), 1e-9)
    return hip + a * u + h * b


def seat_parts(scene: Scene) -> Scene | None:
    """The scene's support parts other than the floor (seats, stools, benches) as a scene
    without floor, or None when there are none (cached on the scene)."""

    def make() -> Scene | None:
        parts = [p for p in scene.parts if p.role == "support" and p.name != "floor"]
        return Scene(parts, floor=None, name=f"{scene.name}/seats") if parts else None

    return scene.cached(("seat_parts",), make)


def thigh_seat_depth(
    sk: Skeleton, side: int, hip: NDArray, knee: NDArray, ankle: NDArray, scene: Scene
) -> float:
    """Deepest overlap (m, 0 when clear) with the seats (:func:`seat_parts`) of leg
    ``side``'s thigh capsule (:func:`capsule_depths`: the metric's radius and sample spacing)
    from ``hip (3,)`` to the knee of the two-bone leg to ``ankle (3,)``, bent toward ``knee
    (3,)``."""
    seats = seat_parts(scene)
    if seats is None:
        return 0.0
    h = np.asarray(hip, dtype=np.float64)[None]
    depth = capsule_depths(sk, side, h, ankle, np.asarray(knee) - h, seats, ("thigh",))
    return max(0.0, float(depth[0]))


def approach_landings(sk: Skeleton, frame_targets: list, stance: NDArray, moved: NDArray) -> None:
    """Hold the frame before each landing of a stance foot (priority 0, in place) at the
    landing's pins, raised by the source's own drop into the landing (``moved (F, J, 3)``
    transferred joints, m), the toe kept a foot's length from the ankle: a stance foot is
    planted from the frame before its first stance frame on, as the pins hold it on the
    others; a frame whose foot already has a target (a floor contact, held) is left alone
    (holding 75_17's at the pin instead put 57 frames' bones through the club armchair).
    ``frame_targets`` per frame ``(targets, priorities)`` keyed by role, ``stance (F, 2)``
    bool (left, right). Before, that frame's foot had no target and reached the pin from
    wherever the pose put it: synth_reading's left toe stepped 33 mm into its landing (15 mm
    after leg room), synth_head_rest's feet slid on 2 of its 9 stance frames."""
    for k, (r, _, _) in enumerate(LEGS):
        joints = [j for j in (r, r.replace("foot", "toe")) if j in sk.roles]
        if not joints or stance.ndim != 2:
            continue
        idx = [sk.role(j) for j in joints]
        for f in np.flatnonzero(stance[1:, k] & ~stance[:-1, k]):
            nxt, prio_n = frame_targets[f + 1]
            targets, prio = frame_targets[f]
            if r in targets or any(j not in nxt or prio_n.get(j) != 0 for j in joints):
                continue  # a foot on a floor contact already is held there
            pins = np.array([nxt[j] for j in joints], dtype=np.float64)
            held = pins.copy()
            held[:, 1] += moved[f, idx, 1] - moved[f + 1, idx, 1]
            if len(joints) == 2:
                toe = held[1] - held[0]
                held[1] = held[0] + toe * np.linalg.norm(pins[1] - pins[0]) / np.linalg.norm(toe)
            for j, p in zip(joints, held, strict=True):
                targets[j], prio[j] = p, 0
