"""Arm room: an arm that the whole-motion solve leaves through a table top.

A hand on a table top (or just above it) whose elbow hangs below the top (the generated
reference's elbow, a per-frame IK branch) has its forearm through the board, and the collision
term of the whole-motion solve cannot bring it over: each capsule sample is pushed toward its
nearest surface, the wrist's end up and the elbow's end down (synth_looking_away: the right
forearm through the table on 32 of 60 frames, 5.7 cm deep after the solve, with the source
1.0 cm deep and not through). So after the solve (:func:`arm_pass`), each arm whose upper arm
or forearm capsule (the metric's radii) still overlaps the furniture is swung about its
shoulder–wrist axis (the wrist stays, the hand keeps its world rotation) by angles planned
over the whole motion (:func:`arm_room`: the overlap, the angle and its change between frames
weighed by dynamic programming), and the motion is solved again from there with the swung
elbows as soft targets (:data:`ELBOW_PRIORITY`, below the hands and the collisions). That
solve is kept only when it frees the arms (their overlap at least halved), overlaps no more
in all, keeps the root in place and pops and jerks no more.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from manipret.body.capsules import CAPSULE_SPACING, body_capsules
from manipret.body.rotations import (
    quat_conjugate,
    quat_from_axis_angle,
    quat_multiply,
    quat_normalize,
    quat_rotate,
)
from manipret.body.skeleton import Skeleton
from manipret.constants import DEFAULT_HEIGHT
from manipret.report.volume import furniture_of, trusted_signed_distance
from manipret.retargeting.guards import (
    JERK_GROWTH,
    POP_GROWTH,
    body_overlap,
    largest_jump,
    mean_jerk,
)
from manipret.scene.scene import Scene

__all__ = ["arm_pass", "arm_room", "arms_overlap", "ELBOW_PRIORITY", "SWING_ANGLES"]

#: Swing angles (rad) searched about the shoulder–wrist axis, smallest first.
SWING_ANGLES = np.deg2rad(np.concatenate([[0.0], np.repeat(np.arange(7.5, 120.1, 7.5), 2)]))
SWING_ANGLES[2::2] *= -1.0
#: Priority level of the swung elbow's target in the whole-motion solve (30 per metre).
ELBOW_PRIORITY = 1
#: An arm overlapping the furniture by more than this (m) is swung.
ARM_OVERLAP = 0.005
#: Samples per bone of the search.
_SAMPLES = 9


def _arm_joints(sk: Skeleton, side: str) -> tuple[int, int, int] | None:
    """(upper arm, forearm, hand) joint indices of one side, or None."""
    roles = (f"{side}_upper_arm", f"{side}_forearm", f"{side}_hand")
    if not all(r in sk.roles for r in roles):
        return None
    a, e, h = (sk.role(r) for r in roles)
    if sk.parents[e] != a or sk.parents[h] != e:
        return None
    return a, e, h


def _radii(sk: Skeleton, a: int, e: int, h: int) -> tuple[float, float]:
    """Capsule radii (m) of the upper arm ``a → e`` and the forearm ``e → h``."""
    bones, radii = body_capsules(sk)
    of = {(int(p), int(c)): float(r) for (p, c), r in zip(bones, radii, strict=True)}
    return of.get((a, e), 0.045), of.get((e, h), 0.035)


def _overlap(
    furn: Scene, s: NDArray, el: NDArray, w: NDArray, radii: tuple[float, float]
) -> NDArray:
    """Deepest capsule overlap (m) of the two arm bones ``s → el → w``, shapes ``(..., 3)``
    (``el`` may have extra leading axes), against ``furn``: ``(...)``."""
    t = np.linspace(0.0, 1.0, _SAMPLES)[:, None]
    el = np.asarray(el, dtype=np.float64)
    s_b, w_b = np.broadcast_to(s, el.shape), np.broadcast_to(w, el.shape)
    up = s_b[..., None, :] + t * (el - s_b)[..., None, :]
    fo = el[..., None, :] + t * (w_b - el)[..., None, :]
    pts = np.concatenate([up, fo], axis=-2)
    sd, _ = trusted_signed_distance(furn, pts.reshape(-1, 3).astype(np.float32))
    r = np.repeat(radii, _SAMPLES)
    return (r - sd.reshape(pts.shape[:-1])).max(axis=-1)


def _swing(s: NDArray, el: NDArray, w: NDArray, angles: NDArray) -> tuple[NDArray, NDArray]:
    """Unit shoulder–wrist axes ``(F, 3)`` and the elbows swung about them by each angle:
    ``(F, A, 3)``."""
    u = w - s
    u /= np.maximum(np.linalg.norm(u, axis=-1, keepdims=True), 1e-9)
    q = quat_from_axis_angle(
        np.broadcast_to(u[:, None, :], (len(u), len(angles), 3)),
        np.broadcast_to(angles, (len(u), len(angles))),
    )  # (F, A, 4)
    return u, s[:, None, :] + quat_rotate(q, (el - s)[:, None, :])


def _apply(rot: NDArray, glob: NDArray, sk: Skeleton, arm: tuple[int, int, int],
           frames: NDArray, q: NDArray) -> None:  # fmt: skip
    """Rotate the arm's subtree of ``frames`` by world rotations ``q (n, 4)`` about the
    shoulder, the hand keeping its world rotation (``rot`` (F, J, 4) local, changed in place;
    ``glob`` (F, J, 4) world, before the change)."""
    a, e, h = arm
    gp = glob[frames, sk.parents[a]]
    la = quat_multiply(quat_conjugate(gp), quat_multiply(q, quat_multiply(gp, rot[frames, a])))
    ge = glob[frames, e]
    lh = quat_multiply(quat_conjugate(ge),
                       quat_multiply(quat_conjugate(q), quat_multiply(ge, rot[frames, h])))  # fmt: skip
    rot[frames, a] = quat_normalize(la)
    rot[frames, h] = quat_normalize(lh)


def _plan(depth: NDArray, ang: NDArray = SWING_ANGLES, turn: float | None = None) -> NDArray:
    """Per frame, the index into ``ang`` (:data:`SWING_ANGLES`) of the swing (dynamic
    programming over the frames): ``depth (F, A)`` the arm's overlap (m) at each angle; the
    cost is the overlap (1 per cm), :data:`ANGLE_COST` per radian of swing and :data:`TURN_COST` per radian of
    change between frames (from no swing before the first frame), so a swing does not flip
    from side to side and is let go within ``TURN_COST / ANGLE_COST`` frames of the last
    frame that needs it; ``turn`` replaces :data:`TURN_COST` when given."""
    turn_cost = TURN_COST if turn is None else turn
    unary = 100.0 * np.maximum(depth, 0.0) + ANGLE_COST * np.abs(ang)[None]
    step = turn_cost * np.abs(ang[:, None] - ang[None, :])  # (A, A) from -> to
    cost = unary[0] + turn_cost * np.abs(ang)  # from the unswung arm before the first frame
    back = np.zeros(depth.shape, dtype=np.int64)
    for f in range(1, len(depth)):
        tot = cost[:, None] + step
        back[f] = np.argmin(tot, axis=0)
        cost = tot[back[f], np.arange(len(ang))] + unary[f]
    out = np.zeros(len(depth), dtype=np.int64)
    out[-1] = int(np.argmin(cost))
    for f in range(len(depth) - 1, 0, -1):
        out[f - 1] = back[f, out[f]]
    return out


#: Cost of a swing per radian, against 1 per cm of overlap.
ANGLE_COST = 0.2
#: Cost per radian of change of the swing between frames.
TURN_COST = 1.0


def arm_room(
    sk: Skeleton, scene: Scene, motion: tuple[NDArray, NDArray], targets: list[dict[str, NDArray]]
) -> tuple[tuple[NDArray, NDArray], list[dict[str, NDArray]]]:
    """The start pose ``motion`` (rotations (F, J, 4), roots (F, 3)) with each arm whose
    capsules overlap ``scene``'s furniture by more than :data:`ARM_OVERLAP` on some frame swung
    about its shoulder–wrist axis by angles of :data:`SWING_ANGLES` chosen over the whole motion
    (:func:`_plan`), and per frame the swung elbows ``{forearm joint name: (3,) m}`` not already
    targeted in ``targets``."""
    rot = np.array(motion[0], dtype=np.float64)
    root = np.asarray(motion[1])
    furn = furniture_of(scene)
    elbows: list[dict[str, NDArray]] = [{} for _ in range(len(rot))]
    if furn is None or not len(rot):
        return motion, elbows
    pos, glob = sk.forward(motion[0], root, with_globals=True)
    pos, glob = pos.astype(np.float64), glob.astype(np.float64)
    changed = False
    for side in ("left", "right"):
        arm = _arm_joints(sk, side)
        if arm is None:
            continue
        a, e, h = arm
        radii = _radii(sk, a, e, h)
        s, el, w = pos[:, a], pos[:, e], pos[:, h]
        if not (_overlap(furn, s, el, w, radii) > ARM_OVERLAP).any():
            continue
        u, cand = _swing(s, el, w, SWING_ANGLES)
        pick = _plan(_overlap(furn, s[:, None], cand, w[:, None], radii))  # (F,)
        fr = np.flatnonzero(pick > 0)
        if not fr.size:
            continue
        _apply(rot, glob, sk, arm, fr, quat_from_axis_angle(u[fr], SWING_ANGLES[pick[fr]]))
        name = sk.names[e]
        for f in fr:
            if name not in targets[f]:
                elbows[f][name] = cand[f, pick[f]]
        changed = True
    if not changed:
        return motion, elbows
    return (rot.astype(np.float32), np.asarray(motion[1])), elbows


#: A second solve is kept when its arms' overlap (:func:`arms_overlap`) is at most this
#: share of the first's.
ARM_GAIN = 0.5


def arms_overlap(sk: Skeleton, scene: Scene, positions: NDArray) -> float:
    """Sum over the frames of ``positions (F, J, 3)`` of the deepest overlap (m) of an upper
    arm or forearm capsule with the furniture (0 without furniture or arms)."""
    furn = furniture_of(scene)
    deepest = np.zeros(len(positions))
    for side in ("left", "right"):
        arm = _arm_joints(sk, side)
        if furn is None or arm is None:
            continue
        a, e, h = arm
        p = positions.astype(np.float64)
        deepest = np.maximum(
            deepest, _overlap(furn, p[:, a], p[:, e], p[:, h], _radii(sk, a, e, h))
        )
    return float(deepest.sum())


#: ... and when it moves the root by at most this (m, for a 1.75 m body) on every frame: the
#: pass frees arms; a solve that moves the body has found another posture (75_18 at the
#: island counter: the pelvis 10 cm away, off the stool on 11 frames the source sits on).
PELVIS_MOVE = 0.03

Solve = Callable[
    [tuple[NDArray, NDArray], list[dict[str, NDArray]], list[dict[str, int]]],
    tuple[NDArray, NDArray],
]


def _kept(sk: Skeleton, scene: Scene, old: NDArray, new: NDArray, source_jump: float = 0.0) -> bool:
    """Whether the arm pass's solve (joint positions ``new (F, J, 3)``) is kept over the
    first one's ``old``: see :func:`arm_pass`."""

    def total(p: NDArray) -> float:
        return float(body_overlap(sk, p, scene, CAPSULE_SPACING).max(axis=1).sum())

    moved = float(np.linalg.norm(old[:, 0] - new[:, 0], axis=-1).max(initial=0.0))
    return (
        arms_overlap(sk, scene, new) <= ARM_GAIN * arms_overlap(sk, scene, old)
        and moved <= PELVIS_MOVE * sk.stature / DEFAULT_HEIGHT
        and total(new) <= total(old)
        and largest_jump(new) <= POP_GROWTH * max(largest_jump(old), source_jump)
        and mean_jerk(new) <= JERK_GROWTH * mean_jerk(old)
    )


def arm_pass(sk: Skeleton, scene: Scene, st: tuple[NDArray, NDArray],
             targets: list[dict[str, NDArray]], prios: list[dict[str, int]],
             solve: Solve, source: tuple[NDArray, NDArray] | None = None,
             ) -> tuple[NDArray, NDArray]:  # fmt: skip
    """The whole-motion solve ``st`` (rotations (F, J, 4), roots (F, 3)) of ``targets`` /
    ``prios`` (per frame, keyed by joint name) or, when an arm still overlaps the furniture
    there, ``solve(start, targets, priorities)`` run again from its arms swung out
    (:func:`arm_room`) with the swung elbows as targets at :data:`ELBOW_PRIORITY`. The new
    solve is kept when the arms' overlap (:func:`arms_overlap`) is at most :data:`ARM_GAIN`
    of the first's, the root moves at most :data:`PELVIS_MOVE` on every frame, the body's
    summed deepest overlap per frame is no larger, and the largest joint jump and the mean
    jerk grow by at most the leg room's :data:`~manipret.retargeting.guards.POP_GROWTH` /
    :data:`~manipret.retargeting.guards.JERK_GROWTH`; the jump's growth over the larger of
    the first solve's largest jump and the ``source`` motion's (rotations (F, J, 4), roots
    (F, 3); as in the leg room, a jump the source itself makes is no pop): with the hands and
    toes held (:func:`~manipret.retargeting.solve.still_ends`), synth_writing's second
    solve freed its right forearm from the table (10 frames through, 5.2 cm deep) with a
    largest jump of 86 mm, against the first solve's 72 mm and the source's 84 mm."""
    start, elbows = arm_room(sk, scene, st, targets)
    if start is st:
        return st
    tg = [t | e if e else t for t, e in zip(targets, elbows, strict=True)]
    pr = [
        p | dict.fromkeys(e, ELBOW_PRIORITY) if e else p for p, e in zip(prios, elbows, strict=True)
    ]
    new = solve(start, tg, pr)
    jump = 0.0 if source is None else largest_jump(sk.forward(*source))
    return (
        new if _kept(sk, scene, sk.forward(st[0], st[1]), sk.forward(new[0], new[1]), jump) else st
    )
