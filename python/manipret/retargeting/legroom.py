"""Leg room: stance pins moved to where the legs fit.

A stance foot lands where the descriptors put it (:class:`~manipret.retargeting.feet.
StancePins`) and is held hard by the whole-motion solve. When the target furniture leaves no
room for the leg above that spot (a foot tucked under a stool lands inside an armchair's
solid base, a shin meets a desk's foot bar), no collision term can free the leg: the pin
wins and the shin stays through the furniture. After a solve, each stance run whose leg still
overlaps the furniture has its pin moved horizontally along the workplace's forward axis, by
what frees the lower leg (a sample a fraction ``s`` down the leg moves about ``s`` times the
foot's shift), and the motion is solved again; the new solve is kept only when it overlaps the
furniture less and pops no more.

The samples are the solver's own (capsules every ``MotionOptions.spacing``), not the metric's.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from manipret.body.capsules import CAPSULE_RADII, capsule_samples
from manipret.body.skeleton import Skeleton
from manipret.constants import DEFAULT_HEIGHT, PENETRATION_TOLERANCE
from manipret.report.volume import furniture_of, trusted_signed_distance
from manipret.scene.scene import Scene

__all__ = [
    "LEG_SIDES", "StanceRun", "stance_runs", "pin_shifts", "shift_pins", "body_overlap",
    "make_legroom",
]  # fmt: skip

#: (foot role, leg roles from hip joint to toe) of each side.
LEG_SIDES = (
    ("left_foot", ("left_thigh", "left_shin", "left_foot", "left_toe")),
    ("right_foot", ("right_thigh", "right_shin", "right_foot", "right_toe")),
)
#: Segment names (keys of CAPSULE_RADII) of the leg's bones, hip to toe.
_LEG_SEGMENTS = ("thigh", "shin", "foot")
#: A sample this near the hip moves little with the foot: its shift is divided by at least
#: this fraction of the leg.
MIN_LEVER = 0.35
#: Longest pin shift per pass (m, at 1.75 m stature): a leg that needs more is left alone.
MAX_SHIFT = 0.30
#: A shift is taken when it leaves at most this share of the leg's overlap (summed over the
#: run's frames, the deepest sample of each).
GAIN = 0.5
#: A shift grows or shrinks by at most this share of the foot's own motion per frame.
SLIDE_SHARE = 0.25
#: A new solve may have a largest joint jump at most this much larger than the kept one's.
POP_GROWTH = 1.1
#: Pins are kept within this share of the hip-to-ankle reach.
MAX_REACH = 0.97


@dataclass(frozen=True)
class StanceRun:
    """Frames ``frames (n,)`` on which the joints ``joints`` (ankle, toe) of one foot are held
    hard (a stance pin, a foot's support contact) or, when ``free``, have no target at all (a
    foot off the floor: a seated person's feet tucked up or hovering)."""

    side: int
    frames: NDArray[np.int64]
    joints: tuple[str, ...]
    free: bool = False


def stance_runs(sk: Skeleton, frame_targets: list, hard: list[frozenset[str]]) -> list[StanceRun]:
    """The runs of both feet: consecutive frames whose ankle target is held hard (a stance
    pin, or a foot's support contact), and those whose ankle has no target (free). Targets
    are keyed by joint name."""
    runs: list[StanceRun] = []
    for side, (foot, leg) in enumerate(LEG_SIDES):
        if foot not in sk.roles:
            continue
        ankle = sk.roles[foot]
        joints = tuple(sk.roles[r] for r in leg[2:] if r in sk.roles)
        held = np.array(
            [ankle in h and ankle in t for (t, _), h in zip(frame_targets, hard, strict=True)]
        )
        free = np.array([ankle not in t for t, _ in frame_targets])
        for mask, is_free in ((held, False), (free, True)):
            edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
            for a, b in zip(edges[::2], edges[1::2], strict=True):
                runs.append(StanceRun(side, np.arange(a, b), joints, is_free))
    return sorted(runs, key=lambda r: (r.side, int(r.frames[0])))


def _leg_samples(
    sk: Skeleton, side: int, spacing: float
) -> tuple[NDArray, NDArray, NDArray, NDArray, NDArray]:
    """Samples of one lower leg (shin and foot: the thigh hardly moves with the foot), every
    ``spacing`` m: parent and child joint indices, interpolation ``t``, radius (m) and lever
    (the sample's share of the leg's length from the hip) — all ``(S,)``."""
    leg = [sk.role(r) for r in LEG_SIDES[side][1] if r in sk.roles]
    lengths = sk.bone_lengths()
    total = float(sum(lengths[c] for c in leg[1:]))
    scale = sk.stature / DEFAULT_HEIGHT
    par, chi, ts, rad, lever = [], [], [], [], []
    along = 0.0
    # A leg without a toe joint has two bones: the segments' tail is unused.
    for (a, b), seg in zip(zip(leg[:-1], leg[1:], strict=True), _LEG_SEGMENTS, strict=False):
        if seg == "thigh":
            along += float(lengths[b])
            continue
        n = max(2, int(np.ceil(float(lengths[b]) / spacing)) + 1)
        t = np.linspace(0.0, 1.0, n)
        par += [a] * n
        chi += [b] * n
        ts.append(t)
        rad += [CAPSULE_RADII[seg] * scale] * n
        lever.append((along + t * float(lengths[b])) / max(total, 1e-9))
        along += float(lengths[b])
    return np.array(par), np.array(chi), np.concatenate(ts), np.array(rad), np.concatenate(lever)


def pin_shifts(
    sk: Skeleton,
    positions: NDArray,
    runs: list[StanceRun],
    scene: Scene,
    forward: NDArray,
    spacing: float,
) -> list[NDArray | None]:
    """Per run, the horizontal shift ``(3,)`` float64 m of its pin that frees the leg, or None
    when the leg clears the furniture (within the tolerance) or no shift up to
    :data:`MAX_SHIFT` halves the lower leg's overlap (:data:`GAIN`). ``positions (F, J, 3)``
    are the solved joints; ``forward`` the workplace's direction from the user toward the
    desk. Shifts along it are searched in 2 cm steps (each sample moved by its lever times
    the step), first forward when the deepest overlap is in a seat (a foot tucked into an
    armchair's base) and back when it is in the desk (a shelf, a foot bar, a pedestal in
    the knee space), then the other way; the one that leaves the least overlap wins."""
    furn = furniture_of(scene)
    out: list[NDArray | None] = [None] * len(runs)
    if furn is None:
        return out
    fwd = np.asarray(forward, dtype=np.float64) * np.array([1.0, 0.0, 1.0])
    fwd /= max(float(np.linalg.norm(fwd)), 1e-9)
    limit = MAX_SHIFT * sk.stature / DEFAULT_HEIGHT
    for i, run in enumerate(runs):
        par, chi, t, rad, lever = _leg_samples(sk, run.side, spacing)
        p = positions[run.frames].astype(np.float64)
        pts = (p[:, par] + (p[:, chi] - p[:, par]) * t[None, :, None]).reshape(-1, 3)
        lev = np.tile(lever, len(p))[:, None]
        r = np.tile(rad, len(p))
        sd, cp = trusted_signed_distance(furn, pts)
        if np.max(r - sd) <= PENETRATION_TOLERANCE:
            continue
        deepest = int(np.argmax(r - sd))
        first = fwd if furn.parts[int(cp.part[deepest])].role == "support" else -fwd
        before = _overlap(r - sd, len(p))
        best, best_shift = before, None
        for direction in (first, -first):
            for step in np.arange(0.02, limit + 1e-9, 0.02):
                moved_sd, _ = trusted_signed_distance(furn, pts + lev * step * direction)
                o = _overlap(r - moved_sd, len(p))
                if o < best - 1e-9:
                    best, best_shift = o, direction * float(step)
                if o <= 0.0:
                    break
        if best_shift is not None and best < GAIN * before:
            out[i] = best_shift
    return out


def _overlap(depth: NDArray, frames: int) -> float:
    """Sum over ``frames`` of the deepest of each frame's samples' overlaps ``depth`` (m)."""
    return float(np.maximum(depth, 0.0).reshape(frames, -1).max(axis=1).sum())


def shift_pins(
    sk: Skeleton,
    frame_targets: list,
    hard: list[frozenset[str]],
    runs: list[StanceRun],
    shifts: list[NDArray | None],
    positions: NDArray,
) -> int:
    """Move each run's pins by its shift, in place (``frame_targets`` and ``hard``); a free
    run gets pins at its solved ankle and toe plus the shift, held hard. Returns how many
    runs moved. On frames where the shifted ankle would be out of the leg's reach of the
    solved hip joint (a standing frame of a run that also sits) the shift is scaled down; the
    scale changes only while the foot moves (:func:`_no_added_slide`)."""
    moved = 0
    lengths = sk.bone_lengths()
    scales = np.array([1.0, 0.75, 0.5, 0.25, 0.0])
    for run, s in zip(runs, shifts, strict=True):
        if s is None:
            continue
        leg = [sk.role(r) for r in LEG_SIDES[run.side][1][:3]]
        reach = MAX_REACH * float(lengths[leg[1]] + lengths[leg[2]])
        hips = positions[run.frames][:, leg[0]].astype(np.float64)
        if run.free:
            idx = [sk.index(j) for j in run.joints]
            for f in run.frames:
                t, p = frame_targets[f]
                for j, i in zip(run.joints, idx, strict=True):
                    t[j], p[j] = positions[f, i].astype(np.float64), 0
                hard[f] = hard[f] | frozenset(run.joints)
        ankle = np.array([frame_targets[f][0][run.joints[0]] for f in run.frames], dtype=np.float64)
        d = np.linalg.norm(hips[:, None] - (ankle[:, None] + scales[None, :, None] * s), axis=2)
        k = np.argmax(np.concatenate([d <= reach, np.ones((len(d), 1), bool)], axis=1), axis=1)
        w = np.append(scales, 0.0)[k]
        w = _no_added_slide(w, ankle, float(np.linalg.norm(s)))
        if w.max() <= 0.0:
            continue
        for f, wf in zip(run.frames, w, strict=True):
            targets = frame_targets[f][0]
            for j in (j for j in run.joints if j in targets):
                targets[j] = np.asarray(targets[j], dtype=np.float64) + wf * s
        moved += 1
    return moved


def _no_added_slide(w: NDArray, ankle: NDArray, shift: float) -> NDArray:
    """The largest per-frame scales ``(n,)`` of a shift of length ``shift`` m, at most ``w``,
    that change from frame to frame by no more than :data:`SLIDE_SHARE` of the unshifted
    ankle target's horizontal motion (``ankle (n, 3)``): a planted foot never slides for the
    shift, a moving foot speeds up by at most that share."""
    step = (
        SLIDE_SHARE * np.linalg.norm(np.diff(ankle[:, [0, 2]], axis=0), axis=1) / max(shift, 1e-9)
    )
    out = w.copy()
    for f in range(1, len(out)):
        out[f] = min(out[f], out[f - 1] + step[f - 1])
    for f in range(len(out) - 2, -1, -1):
        out[f] = min(out[f], out[f + 1] + step[f])
    return out


def body_overlap(sk: Skeleton, positions: NDArray, scene: Scene, spacing: float) -> float:
    """Sum over frames of the deepest capsule overlap (m) with the furniture, on capsule
    samples every ``spacing`` m (the solver's); ``positions (F, J, 3)``."""
    furn = furniture_of(scene)
    if furn is None:
        return 0.0
    cs = capsule_samples(sk, spacing)
    pts = cs.points(positions)
    sd, _ = trusted_signed_distance(furn, pts.reshape(-1, 3))
    depth = cs.radius[None] - sd.reshape(pts.shape[:2])
    return float(np.maximum(depth.max(axis=1), 0.0).sum())


def _largest_jump(positions: NDArray) -> float:
    """Largest displacement (m) of a joint between consecutive frames of ``(F, J, 3)``."""
    if len(positions) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(positions, axis=0), axis=-1).max())


def make_legroom(
    sk: Skeleton,
    frame_targets: list,
    hard: list[frozenset[str]],
    solve: Callable[[list, list], tuple[NDArray, NDArray]],
    solved: tuple[NDArray, NDArray],
    scene: Scene,
    forward: NDArray,
    passes: int,
    spacing: float,
) -> tuple[NDArray, NDArray]:
    """Up to ``passes`` times: move the pins of stance runs whose legs overlap the furniture
    (:func:`pin_shifts`) and ``solve(frame_targets, hard)`` again; a new solve is kept only when it
    overlaps the furniture less (:func:`body_overlap`) and its largest joint jump between
    frames is at most :data:`POP_GROWTH` times the kept one's (a new solve is a new solution
    of the whole motion, and may pop where the first did not). ``solved`` is the first solve's
    ``(rotations (F, J, 4), roots (F, 3))``; ``forward`` the workplace's (see
    :func:`pin_shifts`); returns the kept one."""
    best = solved
    pos = sk.forward(*best)
    best_score = body_overlap(sk, pos, scene, spacing)
    current, held = frame_targets, hard
    for _ in range(passes):
        runs = stance_runs(sk, current, held)
        shifts = pin_shifts(sk, pos, runs, scene, forward, spacing)
        trial, trial_held = [(dict(t), dict(p)) for t, p in current], list(held)
        if shift_pins(sk, trial, trial_held, runs, shifts, pos) == 0:
            break
        out = solve(trial, trial_held)
        out_pos = sk.forward(*out)
        score = body_overlap(sk, out_pos, scene, spacing)
        if score >= best_score or _largest_jump(out_pos) > POP_GROWTH * _largest_jump(pos):
            break
        best, best_score, current, held, pos = out, score, trial, trial_held, out_pos
    return best
