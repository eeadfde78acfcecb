"""What a new solve of the whole motion must not make worse to be kept over the one it
replaces (leg room, the arm pass, the hand room, the projection's fade and clear): the growth
allowed in the largest joint jump and the mean jerk, the overlap measures they compare, and
whether a new solve's input is the kept one's bit for bit (:func:`same_targets`: then it need
not be solved)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from manipret.body.capsules import capsule_samples
from manipret.body.skeleton import Skeleton
from manipret.report.volume import furniture_of, trusted_signed_distance
from manipret.scene.scene import Scene

__all__ = [
    "POP_GROWTH",
    "JERK_GROWTH",
    "DEPTH_SLACK",
    "body_overlap",
    "largest_jump",
    "mean_jerk",
    "same_targets",
]

#: A new solve may have a largest joint jump at most this much larger than the kept one's.
POP_GROWTH = 1.1
#: A new solve may have a mean jerk at most this much larger than the kept one's.
JERK_GROWTH = 1.1
#: A new solve's deepest overlap may be at most this much deeper than the kept one's (m).
DEPTH_SLACK = 0.002


def body_overlap(sk: Skeleton, positions: NDArray, scene: Scene, spacing: float) -> NDArray:
    """Per frame ``(F, 2)`` the deepest capsule overlap (m) with the furniture of the legs
    (thigh, shin, foot, toe) and that of the rest of the body, on capsule samples every
    ``spacing`` m (the solver's); ``positions (F, J, 3)``. Two groups, so that a leg freed on a
    frame whose deepest overlap is elsewhere (a back in a reclined backrest) counts."""
    furn = furniture_of(scene)
    if furn is None:
        return np.zeros((len(positions), 2))
    cs = capsule_samples(sk, spacing)
    pts = cs.points(positions)
    sd, _ = trusted_signed_distance(furn, pts.reshape(-1, 3))
    depth = np.maximum(cs.radius[None] - sd.reshape(pts.shape[:2]), 0.0)
    leg = np.array([cs.segments[b] in ("thigh", "shin", "foot", "toe") for b in cs.bone])
    out = np.zeros((len(positions), 2))
    for k, group in enumerate((leg, ~leg)):
        if group.any():
            out[:, k] = depth[:, group].max(axis=1)
    return out


def largest_jump(positions: NDArray) -> float:
    """Largest displacement (m) of a joint between consecutive frames of ``(F, J, 3)``."""
    if len(positions) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(positions, axis=0), axis=-1).max())


def mean_jerk(positions: NDArray) -> float:
    """Mean norm (m per frame³) of the joints' third differences over ``(F, J, 3)``."""
    if len(positions) < 4:
        return 0.0
    p = positions.astype(np.float64)
    return float(np.linalg.norm(p[3:] - 3 * p[2:-1] + 3 * p[1:-2] - p[:-3], axis=-1).mean())


def same_targets(a: tuple[list, list], b: tuple[list, list]) -> bool:
    """Whether two ``(frame_targets, hard)`` are the same solve's input bit for bit: per
    frame the same target names in the same order with arrays of the same dtype, shape and
    bytes, the same priorities in the same order and the same hard set. The solve (its
    frame memo gives a fresh solve's bits) is a function of that input alone."""

    def same(x: object, y: object) -> bool:
        u, v = np.asarray(x), np.asarray(y)
        return u.dtype == v.dtype and u.shape == v.shape and u.tobytes() == v.tobytes()

    (ta, ha), (tb, hb) = a, b
    return len(ta) == len(tb) and ha == hb and all(
        list(t) == list(u) and list(p.items()) == list(q.items())
        and all(same(t[k], u[k]) for k in t)
        for (t, p), (u, q) in zip(ta, tb, strict=True)
    )  # fmt: skip
