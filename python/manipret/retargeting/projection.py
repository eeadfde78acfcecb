"""The projection of the whole-motion solve onto the hard targets each frame can reach, and
what follows it: the projection's change faded into neighbouring frames (:func:`_fade`) and
frames left inside the furniture pushed out again (:func:`_clear`).

The per-frame projection (one batched prioritised IK from the solved pose and toward it) makes
reachable hard targets exact, but it sees no neighbouring frame: on a frame where a hard target
is out of the skeleton's reach (a pelvis target 12 cm from where the planted feet allow, a hand
past the arm's length) it chases it and wanders — the eval's worst case moved a hand 1.4 m off
the solved pose in one frame, and its jerk rose from ×10 of the source after the whole-motion
solve to ×116. So the projection runs once as a probe (:func:`_probe`): the hard targets it
meets (within :data:`REACH_TOLERANCE`) are those the frame can reach, and the solved motion is
projected again onto those only; an unreachable target keeps the whole-motion solve's
compromise. The probe meets the hands first, then the feet (:data:`PROBE_LEVELS`), so a
frame's unreachable pelvis does not take a planted foot's exactness with it. A frame whose
projection still wanders off the solved pose is projected again onto fewer targets
(:func:`_unstray`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from manipret.body.capsules import CAPSULE_SPACING, capsule_samples
from manipret.body.points import body_points
from manipret.body.rotations import quat_conjugate, quat_multiply, quat_normalize
from manipret.body.skeleton import Skeleton
from manipret.constants import PENETRATION_TOLERANCE
from manipret.ik.motion import hold_hard_targets
from manipret.ik.penetration import resolve_penetration
from manipret.ik.solve import IkOptions
from manipret.report.volume import (
    BoneCrossings,
    bone_crossings,
    furniture_of,
    trusted_signed_distance,
)
from manipret.retargeting.guards import JERK_GROWTH, POP_GROWTH, largest_jump, mean_jerk
from manipret.retargeting.hands import free_arms, hand_room
from manipret.retargeting.hysteresis import steady_backs
from manipret.retargeting.options import RetargetOptions
from manipret.retargeting.timing import smooth_quats, smooth_rows
from manipret.scene.scene import Scene

__all__ = ["project", "REACH_TOLERANCE"]


def project(sk: Skeleton, scene: Scene, targets: list[dict[str, NDArray]],
            hard: list[frozenset[str]], st: tuple[NDArray, NDArray], opt: RetargetOptions,
            keep: tuple[str, ...], fps: float) -> tuple[NDArray, NDArray]:  # fmt: skip
    """The whole-motion solve ``st`` (rotations (F, J, 4), roots (F, 3)) projected per frame
    onto the hard targets ``hard[f]`` of ``targets`` (per frame ``{joint: (3,) m}``) that the
    frame can reach (see the module's docstring), faded and pushed out again; ``keep`` joints
    keep their rotations. Returns ``(rotations (F, J, 4), roots (F, 3))``."""
    ik = IkOptions(posture_weight=opt.posture_weight, fixed=keep)
    probe = _probe(sk, targets, hard, st, ik)
    reach = steady_backs(sk, _reached(sk, targets, hard, probe), fps)
    out = _unstray(sk, targets, reach, st, hold_hard_targets(sk, targets, reach, st, ik), ik)
    out = _fade(sk, targets, reach, st, out, ik, keep, fps, scene)
    out = _clear(sk, scene, targets, reach, out, opt, keep, fps)
    return hand_room(sk, scene, out, free_arms(sk, targets))


#: A hard target counts as reachable on a frame when the prioritised IK's projection of the
#: solved pose meets it within this distance (m).
REACH_TOLERANCE = 1e-3


def _reached(sk: Skeleton, targets: list[dict[str, NDArray]], hard: list[frozenset[str]],
             motion: tuple[NDArray, NDArray]) -> list[frozenset[str]]:  # fmt: skip
    """Per frame, the joints of ``hard[f]`` that ``motion`` (rotations (F, J, 4), roots
    (F, 3)) puts within :data:`REACH_TOLERANCE` of their targets."""
    pos = sk.forward(np.asarray(motion[0]), np.asarray(motion[1]))
    return [
        frozenset(
            k for k in h if np.linalg.norm(pos[f, sk.index(k)] - targets[f][k]) <= REACH_TOLERANCE
        )
        for f, h in enumerate(hard)
    ]


#: The probe's priority levels, by role: the hands, then the feet; every other hard target
#: (a seated pelvis, a back on a backrest) after them. Where a frame's hard targets cannot all
#: be met, an equal-weight probe spread the miss over all of them, so planted feet missed the
#: tolerance, were not projected, and slid (synth_mouse: 6.8 % of stance frames).
PROBE_LEVELS: tuple[tuple[str, ...], ...] = (
    ("left_hand", "right_hand"),
    ("left_foot", "right_foot", "left_toe", "right_toe"),
)


def _probe(sk: Skeleton, targets: list[dict[str, NDArray]], hard: list[frozenset[str]],
           motion: tuple[NDArray, NDArray], ik: IkOptions) -> tuple[NDArray, NDArray]:  # fmt: skip
    """One batched prioritised IK of every frame of ``motion`` (rotations (F, J, 4), roots
    (F, 3)) toward its hard targets (m), by :data:`PROBE_LEVELS`: what each frame can meet."""
    names = sorted(set().union(*hard))
    level = {sk.roles[r]: i for i, roles in enumerate(PROBE_LEVELS) for r in roles if r in sk.roles}
    prio = {k: level.get(k, len(PROBE_LEVELS)) for k in names}
    return hold_hard_targets(sk, targets, hard, motion, ik, priorities=prio)


#: A frame whose projection moves some joint farther than this (m) from the whole-motion
#: solve's pose has wandered: it is projected again onto its hands, feet and pelvis only
#: (:func:`_unstray`). Back targets on a bar stool's small backrest, reached on some frames
#: and not on their neighbours, folded the trunk in and out of them (a leaning-back clip: the
#: head popped 0.57 m for one frame, joint jump 5.6 times the source's, 1.6 with this bound).
#: Lower bounds (8, 12 cm) cut that clip's jerk further but let go of back contacts that
#: other clips keep (kept-support goal lost on synth_reading, synth_phone_call).
PROJECTION_STRAY = 0.25


def _unstray(sk: Skeleton, targets: list[dict[str, NDArray]], reach: list[frozenset[str]],
             st: tuple[NDArray, NDArray], out: tuple[NDArray, NDArray],
             ik: IkOptions) -> tuple[NDArray, NDArray]:  # fmt: skip
    """``out`` (the projection of the whole-motion solve ``st``, rotations (F, J, 4) and roots
    (F, 3), onto the targets ``reach``) with every frame that strays more than
    :data:`PROJECTION_STRAY` from ``st`` projected again, from ``st``, onto its hard targets of
    :data:`PROBE_LEVELS` and the pelvis only (the trunk's back contacts are let go there);
    a frame that strays even so keeps ``st``'s pose."""
    a, b = sk.forward(st[0], st[1]), sk.forward(out[0], out[1])
    stray = np.flatnonzero(np.linalg.norm(a - b, axis=-1).max(axis=1) > PROJECTION_STRAY)
    if not stray.size:
        return out
    keep = {sk.roles[r] for lvl in PROBE_LEVELS for r in lvl if r in sk.roles}
    keep |= {sk.roles["pelvis"]} if "pelvis" in sk.roles else set()
    sub = (st[0][stray], st[1][stray])
    rot, root = hold_hard_targets(sk, [targets[f] for f in stray],
                                  [frozenset(reach[f] & keep) for f in stray], sub, ik)  # fmt: skip
    far = np.linalg.norm(sk.forward(rot, root) - a[stray], axis=-1).max(axis=1) > PROJECTION_STRAY
    rot[far], root[far] = sub[0][far], sub[1][far]
    o_rot, o_root = out[0].copy(), out[1].copy()
    o_rot[stray], o_root[stray] = rot, root
    return o_rot, o_root


#: Gaussian sigma (s) over which the push-out's change of each frame (:func:`_clear`) is
#: spread to its neighbours: pushed alone, the pushed frames popped (synth_foot_bar: the
#: largest joint jump 0.13 → 0.25 m; 0.13 with the change spread).
CLEAR_SIGMA = 2.0 / 30.0


def _inside(sk: Skeleton, furn: Scene,
            motion: tuple[NDArray, NDArray]) -> tuple[NDArray, BoneCrossings, NDArray]:  # fmt: skip
    """(F,) bool: the frames of ``motion`` (rotations (F, J, 4), roots (F, 3)) with a bone
    through the furniture ``furn`` or a body point inside it (deeper than
    :data:`~manipret.constants.PENETRATION_TOLERANCE`, signs as the metric trusts them),
    the motion's bone crossings of ``furn`` and its joint positions ``(F, J, 3)``."""
    pos = sk.forward(motion[0], motion[1])
    pts = body_points(sk, pos)
    sd, _ = trusted_signed_distance(furn, pts.reshape(-1, 3))
    deep = -sd.reshape(len(pts), -1).min(axis=1) > PENETRATION_TOLERANCE
    crossed = bone_crossings(sk, pos, furn)
    return deep | (crossed.per_frame > 0), crossed, pos


def _spread(base: tuple[NDArray, NDArray], moved: tuple[NDArray, NDArray], frames: NDArray,
            sigma: float, keep: tuple[str, ...], sk: Skeleton) -> tuple[NDArray, NDArray]:  # fmt: skip
    """``base`` (rotations (F, J, 4), roots (F, 3)) with the change that takes its ``frames``
    (K,) to ``moved`` (rotations (K, J, 4), roots (K, 3)) (per joint, local rotations and the
    root; no change elsewhere) smoothed over time by a Gaussian of ``sigma`` frames and
    applied to every frame; the ``keep`` joints keep ``base``'s rotations. float32."""
    o_rot = np.asarray(base[0], dtype=np.float64)
    d = np.zeros(o_rot.shape)
    d[..., 3] = 1.0
    d[frames] = quat_multiply(np.asarray(moved[0], np.float64), quat_conjugate(o_rot[frames]))
    d = np.where(d[..., 3:4] < 0.0, -d, d)
    shift = np.zeros(base[1].shape)
    shift[frames] = moved[1] - base[1][frames]
    idx = np.arange(len(o_rot))
    rot = quat_normalize(quat_multiply(smooth_quats(d, idx, sigma), o_rot)).astype(np.float32)
    held = [sk.index(n) for n in keep]
    rot[:, held] = base[0][:, held]
    return rot, (base[1] + smooth_rows(shift, idx, sigma)).astype(np.float32)


def _deepest(sk: Skeleton, pos: NDArray, scene: Scene) -> float:
    """The deepest capsule overlap (m, the solver's samples) of ``pos (F, J, 3)`` with
    ``scene``'s furniture or below its floor, over the whole motion."""
    cs = capsule_samples(sk, CAPSULE_SPACING)
    pts = cs.points(pos)
    deep = 0.0 if scene.floor is None else float((scene.floor + cs.radius - pts[..., 1]).max())
    furn = furniture_of(scene)
    if furn is not None:
        sd, _ = trusted_signed_distance(furn, pts.reshape(-1, 3))
        deep = max(deep, float(np.maximum(cs.radius[None] - sd.reshape(pts.shape[:2]), 0.0).max()))
    return deep


#: Gaussian sigma (s) over which the projection's change of each frame is faded into its
#: neighbours (:func:`_fade`).
FADE_SIGMA = 2.0 / 30.0

#: How much deeper (m) the faded motion's deepest overlap may be than the projected one's:
#: fading the rotations alone once swung a free toe 12 cm into the floor (synth_reading).
FADE_DEEPER = 0.002


def _fade(sk: Skeleton, targets: list[dict[str, NDArray]], reach: list[frozenset[str]],
          st: tuple[NDArray, NDArray], out: tuple[NDArray, NDArray], ik: IkOptions,
          keep: tuple[str, ...], fps: float, scene: Scene) -> tuple[NDArray, NDArray]:  # fmt: skip
    """``out`` (the whole-motion solve ``st`` projected onto the hard targets ``reach``;
    rotations (F, J, 4), roots (F, 3)) with the projection's change of each frame faded into
    its neighbours (:func:`_spread` over :data:`FADE_SIGMA`) and projected again. The solve
    misses the first and last hard target of a run by 5-7 mm and the projection snapped
    that one frame alone (synth_eating: 70 % of the jerk on the 10 frames at hand runs'
    edges). Kept when the mean jerk falls and the largest joint jump grows by at most leg
    room's :data:`POP_GROWTH`."""
    if len(out[0]) < 3:
        return out
    frames = np.arange(len(out[0]))
    sm = _spread(st, out, frames, FADE_SIGMA * fps, keep, sk)
    new = hold_hard_targets(sk, targets, reach, (sm[0], out[1]), ik)
    a, b = sk.forward(out[0], out[1]), sk.forward(new[0], new[1])
    kept = (
        mean_jerk(b) < mean_jerk(a)
        and largest_jump(b) <= POP_GROWTH * largest_jump(a)
        and _deepest(sk, b, scene) <= _deepest(sk, a, scene) + FADE_DEEPER
    )
    return new if kept else out


def _clear(sk: Skeleton, scene: Scene, targets: list[dict[str, NDArray]],
           reach: list[frozenset[str]], out: tuple[NDArray, NDArray], opt: RetargetOptions,
           keep: tuple[str, ...], fps: float) -> tuple[NDArray, NDArray]:  # fmt: skip
    """``out`` (the whole-motion solve projected onto the hard targets ``reach``, rotations
    (F, J, 4) and roots (F, 3)) with its frames that have a bone through ``scene``'s furniture
    or a body point inside it (:func:`_inside`) pushed out: through
    :func:`~manipret.ik.penetration.resolve_penetration` (signs as the metric trusts them)
    with their hard targets held above the pushes (the pushes act in their null space), the
    change of each frame (local rotations, root) spread over :data:`CLEAR_SIGMA`, applied to
    ``out`` and projected again onto ``reach``. The projection sees no furniture and undid
    part of the whole solve's push-out (synth_foot_bar: a forearm through the table on a
    frame the solve had clear), and the solve's collision term leaves finger tips in a
    drafting board (the demo). Kept when fewer frames have a bone through and the largest
    joint jump and the mean jerk grow by at most :data:`~manipret.retargeting.guards.POP_GROWTH` /
    :data:`JERK_GROWTH`. So a motion with no bone through is returned as it is, unpushed: no
    push-out could be kept (its crossings measured once, by :func:`_inside`)."""
    furn = furniture_of(scene)
    if furn is None:
        return out
    scene = furn
    inside, crossed, a = _inside(sk, scene, out)
    fr = np.flatnonzero(inside)
    names = sorted(set().union(*(reach[f] for f in fr))) if fr.size else []
    if not names or len(out[0]) < 2 or crossed.frames == 0:
        return out  # without a bone through, no push-out can have fewer frames through
    tg = {k: np.stack([targets[f][k] if k in reach[f] else np.zeros(3) for f in fr]) for k in names}
    w = {k: np.array([1.0 if k in reach[f] else 0.0 for f in fr]) for k in names}
    sub = (out[0][fr], out[1][fr])
    rot, root = resolve_penetration(
        sk, sub[0], sub[1], scene, tg, dict.fromkeys(names, 0), sub, weights=w,
        passes=opt.penetration_passes, margin=opt.penetration_margin,
        posture_weight=opt.posture_weight, keep=keep, trusted=True,
    )  # fmt: skip
    pos = sk.forward(rot, root)
    met = np.ones(len(fr), dtype=bool)
    for k in names:
        met &= (w[k] == 0) | (
            np.linalg.norm(pos[:, sk.index(k)] - tg[k], axis=-1) <= REACH_TOLERANCE
        )
    sm = _spread(out, (rot[met], root[met]), fr[met], CLEAR_SIGMA * fps, keep, sk)
    new = hold_hard_targets(
        sk, targets, reach, sm, IkOptions(posture_weight=opt.posture_weight, fixed=keep)
    )
    b = sk.forward(new[0], new[1])
    kept = (
        bone_crossings(sk, b, scene).frames < crossed.frames
        and largest_jump(b) <= POP_GROWTH * largest_jump(a)
        and mean_jerk(b) <= JERK_GROWTH * mean_jerk(a)
    )
    return new if kept else out
