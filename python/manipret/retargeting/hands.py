"""Hand room: hands whose capsules the whole-motion solve leaves in a table top.

The targets only say where a wrist goes: a hand's rotation is its reference's, and the
collision term of the whole-motion solve does not lift what it leaves in the board. On the
demo, at the ends of typing runs, the generated reference bends the hands 30° down toward the
drafting board with the wrists 10-14 cm above it and no hand target at all: the finger tips
(``LeftHand>LeftHandEnd``) cross the board on 23 of 240 frames, 4.2 cm of capsule overlap,
where the source holds its hands flat 4 cm above its desk.

So after the projection (:func:`hand_room`) each hand whose capsules (hand, palm, fingers)
still overlap the furniture is pitched, by angles planned over the whole motion (the arm
pass's dynamic programming, then smoothed), first about its wrist (the wrist joint, which
every hand contact and its metric place, does not move), within the wrist's joint limits;
then, on the frames where neither the hand nor the forearm has a target (a free arm), the
whole arm about its shoulder, within the shoulder's limits. The result is kept when the
body's summed overlap and its frames with a bone through the furniture do not grow, and the
largest joint jump and the mean jerk grow by at most leg room's ``POP_GROWTH`` /
``JERK_GROWTH``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from manipret.body.capsules import CAPSULE_SPACING, capsule_samples
from manipret.body.rotations import (
    limits_euler,
    quat_conjugate,
    quat_from_axis_angle,
    quat_multiply,
    quat_normalize,
    quat_rotate,
)
from manipret.body.skeleton import Skeleton
from manipret.report.volume import bone_crossings, furniture_of, trusted_signed_distance
from manipret.retargeting.arms import ARM_OVERLAP, _arm_joints, _plan
from manipret.retargeting.guards import (
    JERK_GROWTH,
    POP_GROWTH,
    body_overlap,
    largest_jump,
    mean_jerk,
)
from manipret.retargeting.timing import smooth_rows
from manipret.scene.scene import Scene

__all__ = ["hand_room", "free_arms", "LIFT_ANGLES", "LIFT_SIGMA"]

#: Lift angles (rad) searched about a pitch axis (:func:`_pitch_axes`): positive lifts the
#: far end of the lifted limb toward the world up.
LIFT_ANGLES = np.deg2rad(np.arange(-45.0, 90.1, 5.0))
#: Gaussian sigma (frames) over which the planned lift angles are smoothed.
LIFT_SIGMA = 2.0
#: A joint the motion holds within this angle (rad) of its rest on every frame is not turned
#: (a rig invariant: joints the input never rotates stay so).
LIFT_STILL = 1e-3


def _subtree(sk: Skeleton, j: int) -> NDArray[np.bool_]:
    """(J,) bool: ``j`` and every joint below it."""
    inside = np.zeros(len(sk.names), dtype=bool)
    inside[j] = True
    for k in range(len(sk.names)):  # parents come before their children
        if sk.parents[k] >= 0 and inside[sk.parents[k]]:
            inside[k] = True
    return inside


def _pitch_axes(pos: NDArray, j: int, tips: NDArray, alt: NDArray) -> NDArray:
    """Unit pitch axes ``(F, 3)`` at joint ``j``: the direction from ``pos[:, j]`` (F, 3) to
    the mean of ``tips (F, S, 3)`` (or ``alt (F, 3)`` where that is near vertical) crossed
    with the world up, so that a positive rotation lifts the tips."""
    up = np.array([0.0, 1.0, 0.0])
    d = tips.mean(axis=1) - pos[:, j]
    ax = np.cross(d, up)
    weak = np.linalg.norm(ax, axis=-1) < 0.2 * np.linalg.norm(d, axis=-1)
    ax[weak] = np.cross(alt, up)[weak]
    return ax / np.maximum(np.linalg.norm(ax, axis=-1, keepdims=True), 1e-9)


class _Turn:
    """Joint ``j``'s local rotations ``local (F, 4)`` turned in the world about ``axes
    (F, 3)`` through ``j`` by given angles (``gp (F, 4)`` its parent's world rotations), and
    whether they stay inside its joint limits (or exceed them no more than ``local`` does)."""

    def __init__(self, sk: Skeleton, j: int, gp: NDArray, local: NDArray, axes: NDArray) -> None:
        self.gp, self.l0, self.axes = gp, local, axes
        self.lo, self.hi = sk.lower[j].astype(np.float64), sk.upper[j].astype(np.float64)
        self.base = self._excess(local)

    def _excess(self, q: NDArray) -> NDArray:
        e = limits_euler(q)
        return (np.maximum(self.lo - e, 0.0) + np.maximum(e - self.hi, 0.0)).max(axis=-1)

    def local(self, ang: NDArray) -> NDArray:
        """Turned local rotations for ``ang`` ``(F,)`` or ``(F, A)`` rad: ``(..., 4)``."""
        extra = (1,) * (np.ndim(ang) - 1)
        shape = (*np.shape(ang), 4)
        ax = np.broadcast_to(self.axes.reshape(len(self.axes), *extra, 3), (*np.shape(ang), 3))
        q = quat_from_axis_angle(ax, ang)
        gp = np.broadcast_to(self.gp.reshape(len(self.gp), *extra, 4), shape)
        lo = np.broadcast_to(self.l0.reshape(len(self.l0), *extra, 4), shape)
        return quat_normalize(
            quat_multiply(quat_conjugate(gp), quat_multiply(q, quat_multiply(gp, lo)))
        )

    def allowed(self, ang: NDArray) -> NDArray:
        """(shape of ``ang``) bool: the turn stays within the limits (see the class)."""
        base = self.base.reshape(len(self.base), *(1,) * (np.ndim(ang) - 1))
        return self._excess(self.local(ang)) <= np.maximum(base, 0.0) + 1e-6

    def within(self, ang: NDArray) -> NDArray:
        """``ang (F,)`` with each frame whose turn leaves the limits scaled toward 0."""
        out = np.asarray(ang, dtype=np.float64).copy()
        for s in (0.75, 0.5, 0.25, 0.0):
            bad = ~self.allowed(out)
            if not bad.any():
                break
            out[bad] = s * ang[bad]
        return out


def _depths(furn: Scene, pivot: NDArray, pts: NDArray, radius: NDArray, axes: NDArray,
            inside: NDArray) -> NDArray:  # fmt: skip
    """Deepest overlap (m) ``(F, A)`` of capsule samples ``pts (F, S, 3)`` (radii ``(S,)``)
    turned about ``pivot (F, 3)`` and ``axes (F, 3)`` by each of :data:`LIFT_ANGLES`, on
    the frames and angles ``inside (F, A)`` bool only (1.0 elsewhere: the plan's bar). Each
    turned point is the same elementwise arithmetic on the same operands as when every
    angle of every frame is turned, and each point's trusted distance is its own (the same
    bits in any batch), so the depths inside are those of the full grid."""
    f, a = len(pts), len(LIFT_ANGLES)
    q = quat_from_axis_angle(np.broadcast_to(axes[:, None], (f, a, 3)),
                             np.broadcast_to(LIFT_ANGLES, (f, a)))  # fmt: skip
    fi, ai = np.nonzero(inside)
    rel = (pts - pivot[:, None])[fi]  # (K, S, 3)
    moved = pivot[fi][:, None] + quat_rotate(q[fi, ai][:, None], rel)  # (K, S, 3)
    sd, _ = trusted_signed_distance(furn, moved.reshape(-1, 3).astype(np.float32))
    depth = np.ones((f, a))
    depth[fi, ai] = (radius - sd.reshape(len(fi), -1)).max(axis=-1)
    return depth


def _smooth_plan(ang: NDArray, lo: NDArray, hi: NDArray) -> NDArray:
    """Planned angles ``(F,)`` rad smoothed over :data:`LIFT_SIGMA` frames within per-frame
    bounds ``lo``, ``hi`` (F,): each sign's envelope over 2 sigma first (so that the smoothed
    lift still reaches the planned one where it is needed), then :data:`LIFT_ROUNDS` rounds
    of clamping to the bounds and smoothing, clamped at the end."""
    if len(ang) < 3:
        return np.clip(ang, lo, hi)
    k = int(np.ceil(2.0 * LIFT_SIGMA))
    win = np.lib.stride_tricks.sliding_window_view(np.pad(ang, k, mode="edge"), 2 * k + 1)
    out = np.maximum(win, 0.0).max(axis=1) + np.minimum(win, 0.0).min(axis=1)
    idx = np.arange(len(ang))
    for _ in range(LIFT_ROUNDS):
        out = smooth_rows(np.clip(out, lo, hi)[:, None], idx, LIFT_SIGMA)[:, 0]
    return np.clip(out, lo, hi)


#: Rounds of clamping and smoothing of :func:`_smooth_plan`.
LIFT_ROUNDS = 3
#: Cost per radian of change of the lift between frames in the plan (against 1 per cm of
#: overlap): a lift ramps in over several frames.
LIFT_TURN = 5.0


def _bounds(allowed: NDArray) -> tuple[NDArray, NDArray]:
    """Per frame the smallest and largest angle (F,) of :data:`LIFT_ANGLES` reachable from 0
    through allowed angles, ``allowed (F, A)`` bool."""
    zero = int(np.flatnonzero(LIFT_ANGLES == 0.0)[0])
    lo, hi = np.zeros(len(allowed)), np.zeros(len(allowed))
    for f, ok in enumerate(allowed):
        i = zero
        while i + 1 < len(ok) and ok[i + 1]:
            i += 1
        hi[f] = LIFT_ANGLES[i]
        i = zero
        while i > 0 and ok[i - 1]:
            i -= 1
        lo[f] = LIFT_ANGLES[i]
    return lo, hi


def _lift(sk: Skeleton, furn: Scene, motion: tuple[NDArray, NDArray], j: int, tip: int,
          frames: NDArray) -> NDArray | None:  # fmt: skip
    """Joint ``j``'s local rotations ``(F, 4)`` lifting its subtree's capsules out of
    ``furn`` on ``frames`` (F,) bool (elsewhere unturned), pitched toward ``tip``'s side, or
    ``None`` when they do not overlap by more than :data:`ARM_OVERLAP` or the motion never
    turns ``j``. ``motion``: rotations (F, J, 4), roots (F, 3)."""
    rot = np.asarray(motion[0], dtype=np.float64)
    w = np.abs(rot[:, j, 3]) / np.maximum(np.linalg.norm(rot[:, j], axis=-1), 1e-12)
    if (2.0 * np.arccos(np.clip(w, 0.0, 1.0)) <= LIFT_STILL).all() or not frames.any():
        return None
    pos, glob = sk.forward(motion[0], motion[1], with_globals=True)
    pos, glob = pos.astype(np.float64), glob.astype(np.float64)
    cs = capsule_samples(sk, CAPSULE_SPACING)
    sel = np.flatnonzero(_subtree(sk, j)[cs.parent])
    pts = cs.points(pos)[:, sel]
    sd, _ = trusted_signed_distance(furn, pts.reshape(-1, 3).astype(np.float32))
    if not ((cs.radius[sel] - sd.reshape(pts.shape[:2])).max(axis=1)[frames] > ARM_OVERLAP).any():
        return None
    axes = _pitch_axes(pos, j, pos[:, cs.child[sel]], pos[:, tip] - pos[:, sk.parents[j]])
    turn = _Turn(sk, j, glob[:, sk.parents[j]], rot[:, j], axes)
    ok = turn.allowed(np.broadcast_to(LIFT_ANGLES, (len(pts), len(LIFT_ANGLES)))) & frames[:, None]
    lo, hi = _bounds(ok)
    inside = (LIFT_ANGLES[None] >= lo[:, None]) & (LIFT_ANGLES[None] <= hi[:, None])
    depth = _depths(furn, pos[:, j], pts, cs.radius[sel], axes, inside)
    plan = LIFT_ANGLES[_plan(depth, LIFT_ANGLES, LIFT_TURN)]
    return turn.local(turn.within(_smooth_plan(plan, lo, hi)))


def free_arms(sk: Skeleton, targets: list[dict[str, NDArray]]) -> dict[str, NDArray]:
    """Per side (``"left"``, ``"right"``) the frames ``(F,)`` bool on which neither the hand
    nor the forearm joint has a target in ``targets`` (per frame ``{joint name: (3,) m}``)."""
    out = {}
    for side in ("left", "right"):
        arm = _arm_joints(sk, side)
        if arm is not None:
            names = (sk.names[arm[1]], sk.names[arm[2]])
            out[side] = np.array([not any(n in t for n in names) for t in targets], dtype=bool)
    return out


def hand_room(sk: Skeleton, scene: Scene, motion: tuple[NDArray, NDArray],
              free: dict[str, NDArray]) -> tuple[NDArray, NDArray]:  # fmt: skip
    """``motion`` (rotations (F, J, 4), roots (F, 3)) with its hands lifted out of ``scene``'s
    furniture (see the module's docstring): about the wrists on every frame, then about the
    shoulders on the ``free`` frames (per side, (F,) bool, :func:`free_arms`)."""
    furn = furniture_of(scene)
    if furn is None or len(motion[0]) < 2:
        return motion
    rot = np.array(motion[0], dtype=np.float32)
    every = np.ones(len(rot), dtype=bool)
    for side in ("left", "right"):
        arm = _arm_joints(sk, side)
        if arm is None:
            continue
        a, e, h = arm
        for j, tip, frames in ((h, h, every), (a, h, free.get(side, ~every))):
            new = _lift(sk, furn, (rot, motion[1]), j, tip, frames)
            if new is not None:
                rot[:, j] = new
    if np.array_equal(rot, motion[0]):
        return motion
    old = sk.forward(motion[0], motion[1])
    return (rot, motion[1]) if _kept(sk, scene, old, sk.forward(rot, motion[1])) else motion


def _kept(sk: Skeleton, scene: Scene, old: NDArray, new: NDArray) -> bool:
    """Whether :func:`hand_room`'s lift (joint positions ``new (F, J, 3)``) is kept over
    ``old``."""

    def total(p: NDArray) -> float:
        return float(body_overlap(sk, p, scene, CAPSULE_SPACING).max(axis=1).sum())

    return (
        total(new) <= total(old)
        and bone_crossings(sk, new, scene).frames <= bone_crossings(sk, old, scene).frames
        and largest_jump(new) <= POP_GROWTH * largest_jump(old)
        and mean_jerk(new) <= JERK_GROWTH * mean_jerk(old)
    )
