"""Synthetic motion clips (:func:`manipret.synth.poses.synthesize_clip`): keyframes drawn by
the interaction rules, their IK targets blended between them, every frame solved and then the
whole clip settled out of its own furniture.

A clip is built in three steps:

1. **keyframes** (:func:`_keyframes`): per segment (one interaction type), keyframes every
   ``keyframe_every`` seconds drawn from :data:`manipret.synth.rules.RULES`; the pelvis stays
   put within a segment and the feet within the clip;
2. **frames**: the keyframes' targets blended by a smoothstep (hands lifted over the desk's
   front edge, :func:`_over_the_desk`), each frame solved by the IK warm-started from the
   previous one;
3. **settle** (:func:`_settle`): the frames solved as one motion in their own furniture.

:func:`build_clip` returns the clip with its per-frame hard targets (:class:`Clip`), which
:mod:`manipret.synth.audit` measures the clip against.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from manipret.body.motion import Motion
from manipret.body.skeleton import Skeleton
from manipret.constants import DEFAULT_HEIGHT
from manipret.errors import InputError
from manipret.scene.scene import Scene
from manipret.scene.workplace import Workplace
from manipret.synth.poses import Participant, _hard, _solve, _toe_targets
from manipret.synth.rules import Batch, rules

__all__ = ["Clip", "SETTLE_SIGMA", "build_clip"]

#: Frames (sigma) over which :func:`_settle` smooths the per-frame poses' motion.
SETTLE_SIGMA = 3.0


@dataclass
class Clip:
    """A built clip.

    motion : the clip (F frames); frame_kind : (F,) interaction type per frame;
    targets : per frame ``{joint: (3,) m}``, the rules' targets on that frame (weight > 0; the
    head's, a preference, left out); hard : per frame, the joints of ``targets`` that are hard
    there (weight ≥ 0.5: the settle solve and its projection meet them); between : (F,) bool,
    the frames blended between keyframes of two different types (strictly between the last
    keyframe of one segment and the first of the next; their ``frame_kind`` is their
    segment's), the others are steady (blended between keyframes of one type, or held).
    """

    motion: Motion
    frame_kind: NDArray[np.str_]
    targets: list[dict[str, NDArray]]
    hard: list[frozenset[str]]
    between: NDArray[np.bool_]


def build_clip(
    kinds: Sequence[str] | str,
    workplace: Workplace,
    person: Participant | None = None,
    frames: int = 120,
    fps: float = 30.0,
    seed: int = 0,
    keyframe_every: float = 0.8,
    settle: bool = True,
) -> Clip:
    """The clip of :func:`manipret.synth.poses.synthesize_clip` (same arguments) with its
    per-frame hard targets."""
    if isinstance(kinds, str):
        kinds = [kinds]
    if frames < 2:
        raise InputError(f"synthesize_clip: frames must be at least 2, got {frames}")
    person = person or Participant("p", Skeleton.default())
    sk = person.skeleton
    keys, t_key, frame_kind = _keyframes(list(kinds), workplace, sk, frames, fps, seed,
                                         keyframe_every)  # fmt: skip
    t = np.arange(frames, dtype=np.float64)
    lo = (np.searchsorted(t_key, t, side="right") - 1).clip(0, len(t_key) - 2)
    a = ((t - t_key[lo]) / (t_key[lo + 1] - t_key[lo])).clip(0.0, 1.0)
    key_kind = frame_kind[np.floor(t_key).astype(int).clip(0, frames - 1)]
    between = (key_kind[lo] != key_kind[lo + 1]) & (t > t_key[lo]) & (t < t_key[lo + 1])
    a = a * a * (3 - 2 * a)  # smoothstep between keyframes
    fb = _interp_batch(keys, lo, a)
    _over_the_desk(fb, workplace, sk)
    rots: list[NDArray] = []
    roots: list[NDArray] = []
    warm: tuple[NDArray, NDArray] | None = None
    for i in range(frames):
        b = _slice_batch(fb, i)
        soft = _toe_targets(sk, b, workplace.forward, workplace.floor)
        rot, root, _ = _solve(sk, b, warm=warm, soft=soft, plane=(workplace.edge, workplace.normal))
        warm = (rot, root)
        rots.append(rot[0])
        roots.append(root[0])
    rot_all, root_all = np.stack(rots), np.stack(roots)
    targets, hard = _frame_targets(fb)
    if settle and workplace.scene is not None:
        rot_all, root_all = _settle(sk, fb, (rot_all, root_all), workplace.scene, fps)
    motion = Motion(sk, rot_all, root_all, fps)
    return Clip(motion, frame_kind.astype(str), targets, hard, between)


def _keyframes(
    kinds: list[str],
    workplace: Workplace,
    sk: Skeleton,
    frames: int,
    fps: float,
    seed: int,
    keyframe_every: float,
) -> tuple[Batch, NDArray[np.float64], NDArray]:
    """The clip's keyframes (a :class:`Batch` of K problems), their times ``(K,)`` (frames)
    and the per-frame interaction type ``(frames,)``."""
    rng = np.random.default_rng(seed)
    per = np.array_split(np.arange(frames), len(kinds))
    frame_kind = np.empty(frames, dtype=object)
    # Keyframes of every segment on one timeline (at the centres of equal slots), so that
    # targets blend smoothly across a change of interaction type too.
    batches, times = [], []
    for kind, idx in zip(kinds, per, strict=True):
        frame_kind[idx] = kind
        nk = max(2, int(np.ceil(len(idx) / (keyframe_every * fps))))
        batches.append(rules(kind, workplace, sk, nk, rng))
        times.append(idx[0] + (np.arange(nk) + 0.5) * len(idx) / nk)
    keys = _concat_batches(batches)
    # Hand orientation targets that fade in and out make the solve jump between branches from
    # one frame to the next; in clips the hands take the orientation the posture gives them.
    keys.orientations = {}
    keys.weights = {k: v for k, v in keys.weights.items() if ":" not in k}
    # The body stays put on the seat within a segment (each type's own place: a leaning-back
    # segment slides forward on the seat) and the feet stay planted within the clip. Every
    # keyframe's targets move with its pelvis: hands placed behind the head of a slid pelvis
    # but reached from the unslid one pulled the trunk back flat through the backrest.
    first = np.repeat(np.cumsum([0] + [b.n for b in batches[:-1]]), [b.n for b in batches])
    shift = keys.targets["Hips"][first] - keys.targets["Hips"]
    for name, v in keys.targets.items():
        if name not in ("LeftFoot", "RightFoot"):
            v += shift
    if keys.gaze is not None:
        keys.gaze = keys.gaze + shift
    keys.pelvis = keys.targets["Hips"]
    for f in ("LeftFoot", "RightFoot"):
        keys.targets[f][:] = keys.targets[f][0]
    return keys, np.concatenate(times), frame_kind


def _frame_targets(fb: Batch) -> tuple[list[dict[str, NDArray]], list[frozenset[str]]]:
    """Per frame of ``fb``: the rules' targets (weight > 0, the head's left out) and the hard
    ones among them. A target fading in or out (weight between 0 and 1) is kept one level
    lower; hard from half weight on."""
    names = sorted(_hard(fb))
    targets = [{k: fb.targets[k][i] for k in names if fb.weights[k][i] > 0} for i in range(fb.n)]
    hard = [frozenset(k for k in t if fb.weights[k][i] >= 0.5) for i, t in enumerate(targets)]
    return targets, hard


def _over_the_desk(b: Batch, wp: Workplace, sk: Skeleton) -> None:
    """Hand targets blended between keyframes (on the desk, then on the lap) follow a straight
    line that passes under the desk's top near its front edge; over the surface (from 2 cm
    before its front edge, within its width, easing in over the 13 cm before that) they are
    raised to the hand's resting height instead, so the hand comes back over the edge rather
    than through it. In place, on ``b.targets``."""
    clear = 0.04 * sk.stature / DEFAULT_HEIGHT
    for name in ("LeftHand", "RightHand"):
        if name not in b.targets:
            continue
        p = b.targets[name]
        rel = p - wp.edge
        # Full lift from 2 cm before the edge on, none 15 cm before it: no step in the path.
        ramp = np.clip((rel @ wp.depth_axis + 0.15) / 0.13, 0.0, 1.0)
        ramp = ramp * (np.abs(rel @ wp.left) < 0.5 * wp.width)
        lift = ramp * np.maximum(0.0, clear - rel @ wp.normal)
        b.targets[name] = p + lift[:, None] * wp.normal


def _settle(
    sk: Skeleton, fb: Batch, motion: tuple[NDArray, NDArray], scene: Scene, fps: float
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """The clip's frames solved as one motion in their own furniture
    (:func:`manipret.ik.motion.solve_motion`): the rules' hard targets held, every capsule
    out of the furniture, each frame as close as it can to its own IK pose. Without it a rule
    that leans the back into a backrest or rests a forearm on an armrest puts the body a few
    centimetres into its own chair on most frames, and a source that is already inside its
    furniture teaches the retargeting nothing about where the body may go."""
    from manipret.ik.motion import MotionOptions, hold_hard_targets, solve_motion
    from manipret.retargeting.timing import smooth_quats, smooth_rows

    # The body volume above the rules' targets (3000 per metre of overlap against 1000 per
    # metre of a hard target), so a hand placed behind the head of a body leaning into the
    # backrest gives way rather than the shoulders staying inside it. The temporal terms keep
    # the motion of the per-frame poses smoothed over SETTLE_SIGMA frames: the keyframes'
    # motion passes, the per-frame IK's branch flips (steps up to 0.7 m) do not.
    opts = MotionOptions(collision_weight=3000.0)
    idx = np.arange(fb.n)
    smooth = (
        smooth_quats(motion[0], idx, SETTLE_SIGMA),
        smooth_rows(motion[1], idx, SETTLE_SIGMA),
    )
    targets, hard = _frame_targets(fb)
    priorities = [{k: 0 if k in h else 1 for k in t} for t, h in zip(targets, hard, strict=True)]
    rot, root = solve_motion(sk, targets, priorities, motion, motion, scene, fps, hard=hard,
                             options=opts, dynamics=smooth)  # fmt: skip
    # The hard targets weigh, they are not exact (a planted foot drifted by 1-2 cm): met
    # exactly from the settled frames, as in the retargeting.
    return hold_hard_targets(sk, targets, hard, (rot, root))


def _concat_batches(batches: Sequence[Batch]) -> Batch:
    """One batch of all problems; a target missing from some batches has weight 0 there (its
    position copied from the nearest problem that has it, so blends start from there)."""
    n = sum(b.n for b in batches)
    cat = np.concatenate
    out = Batch(n, cat([b.pelvis for b in batches]), cat([b.root_rot for b in batches]),
                 cat([b.spine for b in batches]), cat([b.twist for b in batches]))  # fmt: skip
    out.gaze = cat([b.gaze if b.gaze is not None else b.pelvis for b in batches])
    names = sorted({k for b in batches for k in b.targets})
    onames = sorted({k for b in batches for k in b.orientations})
    for name in names:
        pos = np.full((n, 3), np.nan)
        w = np.zeros(n)
        o = 0
        for b in batches:
            if name in b.targets:
                pos[o : o + b.n] = b.targets[name]
                w[o : o + b.n] = b.weights[name]
            o += b.n
        have = np.flatnonzero(~np.isnan(pos[:, 0]))
        near = have[np.abs(np.arange(n)[:, None] - have[None]).argmin(axis=1)]
        pos = np.where(np.isnan(pos), pos[near], pos)
        out.targets[name], out.weights[name] = pos, w
    for name in onames:
        q = np.zeros((n, 4))
        q[:, 3] = 1.0
        w = np.zeros(n)
        o = 0
        for b in batches:
            if name in b.orientations:
                q[o : o + b.n] = b.orientations[name]
                w[o : o + b.n] = 1.0
            o += b.n
        out.orientations[name] = q
        out.weights[f"{name}:orientation"] = w
    return out


def _interp_batch(k: Batch, lo: NDArray, a: NDArray) -> Batch:
    def lerp(x: NDArray) -> NDArray:
        aa = a.reshape((-1,) + (1,) * (x.ndim - 1))
        return (1 - aa) * x[lo] + aa * x[lo + 1]

    from manipret.body.rotations import quat_slerp

    out = Batch(
        len(lo),
        lerp(k.pelvis),
        quat_slerp(k.root_rot[lo], k.root_rot[lo + 1], a),
        lerp(k.spine),
        lerp(k.twist),
    )

    def held(name: str) -> NDArray:
        # A target unset (weight 0) at one end of the blend stays where the other end has it
        # (a lerp toward an unset target's placeholder dragged the joint through the body).
        x, w = k.targets[name], k.weights.get(name)
        if w is None:
            return lerp(x)
        x0 = np.where((w[lo] > 0)[:, None], x[lo], x[lo + 1])
        x1 = np.where((w[lo + 1] > 0)[:, None], x[lo + 1], x[lo])
        aa = a[:, None]
        return (1 - aa) * x0 + aa * x1

    out.targets = {n: held(n) for n in k.targets}
    out.weights = {n: lerp(v) for n, v in k.weights.items()}
    out.orientations = {n: quat_slerp(v[lo], v[lo + 1], a) for n, v in k.orientations.items()}
    out.gaze = lerp(k.gaze) if k.gaze is not None else None
    return out


def _slice_batch(b: Batch, i: int) -> Batch:
    s = slice(i, i + 1)
    out = Batch(1, b.pelvis[s], b.root_rot[s], b.spine[s], b.twist[s])
    out.targets = {n: v[s] for n, v in b.targets.items()}
    out.weights = {n: v[s] for n, v in b.weights.items()}
    out.orientations = {n: v[s] for n, v in b.orientations.items()}
    out.gaze = b.gaze[s] if b.gaze is not None else None
    return out
