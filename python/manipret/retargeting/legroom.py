"""Leg room: legs placed where they fit, by moving the foot pins and turning the knees.

A stance foot lands where the descriptors put it (:class:`~manipret.retargeting.feet.
StancePins`) and is held hard by the whole-motion solve. When the target furniture leaves no
room for the leg above that spot (a foot tucked under a stool lands inside an armchair's
solid base, a shin meets a desk's foot bar) no collision term can free the leg: the pin wins.
And where a shin crosses a thin part (a pedestal's side panel between a splayed knee and the
foot, a counter's end panel between the knee and a foot inside the counter's base), the
collision term pushes each capsule sample to its nearest surface, which is the wrong way for
the samples on the other side: the shin stays through the board. So after a solve each stance
run whose leg still overlaps the furniture is searched whole (:func:`leg_moves`): the hip
stays, the foot pins shift horizontally (one shift per run: a planted foot does not slide),
the knee follows by two-bone IK and turns about the hip–ankle axis by a swivel chosen per frame
(it may change over time, a step at most per frame); each candidate is judged by the overlap
of the leg it makes. The moved pins and the knee targets (soft, under the collisions) are then
solved again; the new solve is kept only when it overlaps the furniture less and pops and
jerks no more.

The samples are the solver's own (capsules every ``MotionOptions.spacing``), not the metric's.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from manipret.body.capsules import CAPSULE_RADII
from manipret.body.skeleton import Skeleton
from manipret.constants import DEFAULT_HEIGHT, PENETRATION_TOLERANCE, UP
from manipret.report.volume import furniture_of, trusted_signed_distance
from manipret.retargeting.guards import (
    DEPTH_SLACK,
    JERK_GROWTH,
    POP_GROWTH,
    body_overlap,
    largest_jump,
    mean_jerk,
    same_targets,
)
from manipret.scene.scene import Scene

__all__ = [
    "LEG_SIDES", "StanceRun", "LegMove", "stance_runs", "pin_shifts", "knee_positions", "leg_moves",
    "shift_pins", "make_legroom",
]  # fmt: skip

#: (foot role, leg roles from hip joint to toe) of each side.
LEG_SIDES = (
    ("left_foot", ("left_thigh", "left_shin", "left_foot", "left_toe")),
    ("right_foot", ("right_thigh", "right_shin", "right_foot", "right_toe")),
)
#: Segment names (keys of CAPSULE_RADII) of the leg's bones, hip to toe.
_LEG_SEGMENTS = ("thigh", "shin", "foot")
#: Longest pin shift along the workplace's forward axis per pass (m, at 1.75 m stature).
MAX_SHIFT = 0.30
#: A sample this near the hip moves little with the foot (:func:`pin_shifts`): its shift is
#: divided by at least this fraction of the leg.
MIN_LEVER = 0.35
#: Longest sideways pin shift per pass (m).
MAX_SIDE_SHIFT = 0.12
#: Step of the shifts searched (m).
SHIFT_STEP = 0.03
#: Knee swivels searched (radians about the hip–ankle axis; 0 keeps the knee's plane), one
#: step apart at most from frame to frame.
SWIVELS = np.radians(np.arange(-60.0, 60.1, 7.5))
#: Largest swivel searched (radians): the scale of a swivel's change cost.
MAX_SWIVEL = float(np.radians(60.0))
#: Overlap (m per frame) a move of the full range (or the largest swivel) must save to be
#: preferred over no move: ties go to the smaller move.
CHANGE_COST = 0.002
#: A run's foot shift is chosen on at most this many of its frames (evenly spaced).
EVAL_FRAMES = 24
#: Priority of a moved leg's knee target (weight 30 per metre, under the collisions' 300).
KNEE_PRIORITY = 1
#: A move is taken when it leaves at most this share of the leg's overlap (summed over the
#: judged frames, the deepest sample of each).
GAIN = 0.5
#: A shift grows or shrinks by at most this share of the foot's own motion per frame.
SLIDE_SHARE = 0.25
#: The moves tried after a solve when the first search's (:func:`pin_shifts`) is not kept, as
#: (foot shifts, knee swivels) searched: both, then the knees alone (the solve is a
#: whole-motion one: the move that frees the legs best in the leg model is not always the
#: solve with less overlap and no more jerk).
CANDIDATES = ((True, True), (False, True))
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


def _leg_samples(sk: Skeleton, side: int, spacing: float) -> tuple[NDArray, NDArray, NDArray]:
    """Samples of one leg, every ``spacing`` m: the bone ``(S,)`` int (0 the thigh's knee half,
    1 the shin, 2 the foot), the interpolation ``t (S,)`` from the bone's parent joint and the
    capsule radius ``(S,)`` (m). The thigh's hip half stays out: it hardly moves with the
    knee and lies on the seat."""
    lengths = sk.bone_lengths()
    scale = sk.stature / DEFAULT_HEIGHT
    leg = [sk.role(r) for r in LEG_SIDES[side][1] if r in sk.roles]
    bone, ts, rad = [], [], []
    for k, (child, seg) in enumerate(zip(leg[1:], _LEG_SEGMENTS, strict=False)):
        n = max(2, int(np.ceil(float(lengths[child]) / spacing)) + 1)
        t = np.linspace(0.0, 1.0, n)
        if seg == "thigh":
            t = t[t >= 0.5]
        bone.append(np.full(len(t), k))
        ts.append(t)
        rad.append(np.full(len(t), CAPSULE_RADII[seg] * scale))
    return np.concatenate(bone), np.concatenate(ts), np.concatenate(rad)


def _lever_samples(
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
    """The first search (before knee swivels), tried first after each solve: per run, the
    horizontal shift ``(3,)`` float64 m of its pin that frees the leg, or None
    when the leg clears the furniture (within the tolerance) or no shift up to
    :data:`MAX_SHIFT` halves the lower leg's overlap (:data:`GAIN`). ``positions (F, J, 3)``
    are the solved joints; ``forward`` the workplace's direction from the user toward the
    desk. Shifts along it are searched in 2 cm steps (each sample moved by its lever times
    the step), first forward when the deepest overlap is in a seat (a foot tucked into an
    armchair's base) and back when it is in the desk (a shelf, a foot bar, a pedestal in
    the knee space), then the other way; the one that leaves the least overlap wins. The
    lower leg is modelled as moving rigidly with the foot, by its lever."""
    furn = furniture_of(scene)
    out: list[NDArray | None] = [None] * len(runs)
    if furn is None:
        return out
    fwd = np.asarray(forward, dtype=np.float64) * np.array([1.0, 0.0, 1.0])
    fwd /= max(float(np.linalg.norm(fwd)), 1e-9)
    limit = MAX_SHIFT * sk.stature / DEFAULT_HEIGHT
    for i, run in enumerate(runs):
        par, chi, t, rad, lever = _lever_samples(sk, run.side, spacing)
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


def knee_positions(
    hip: NDArray, knee: NDArray, ankle: NDArray, new_ankle: NDArray, swivel: float | NDArray
) -> NDArray:
    """Knee positions ``(n, 3)`` m of a two-bone leg whose hip stays at ``hip (n, 3)`` and
    whose ankle moves from ``ankle`` to ``new_ankle`` (both ``(n, 3)``): the bone lengths are
    those of ``hip``–``knee``–``ankle``, the knee bends in the plane of the old knee, turned by
    ``swivel`` radians (a scalar or per frame ``(n,)``) about the hip–ankle axis. An ankle out of reach gets the straight
    leg's knee toward it."""
    return _knee_turned(_knee_plane(hip, knee, ankle, new_ankle), _turn(swivel, len(hip)))


def _knee_plane(
    hip: NDArray, knee: NDArray, ankle: NDArray, new_ankle: NDArray
) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """What :func:`knee_positions` finds before the swivel (the same for every swivel of a
    foot shift): the unturned knee's pole ``(n, 3)``, the pole turned a quarter about the
    hip–ankle axis ``(n, 3)``, the knee's foot point on that axis ``hip + u · along`` and its
    height off the axis ``(n, 1)`` (m)."""
    l1 = np.linalg.norm(knee - hip, axis=1)
    l2 = np.linalg.norm(ankle - knee, axis=1)
    d = new_ankle - hip
    dist = np.maximum(np.linalg.norm(d, axis=1), 1e-9)
    u = d / dist[:, None]
    length = np.clip(dist, np.abs(l1 - l2) + 1e-6, (l1 + l2) * (1.0 - 1e-6))
    pole = knee - hip
    pole -= np.sum(pole * u, axis=1)[:, None] * u
    pole /= np.maximum(np.linalg.norm(pole, axis=1), 1e-9)[:, None]
    along = (l1**2 - l2**2 + length**2) / (2.0 * length)
    height = np.sqrt(np.maximum(l1**2 - along**2, 0.0))
    return pole, np.cross(u, pole), hip + u * along[:, None], height[:, None]


def _turn(swivel: float | NDArray, n: int) -> tuple[NDArray, NDArray]:
    """Cosine and sine ``(n, 1)`` of a swivel (radians, a scalar or per frame ``(n,)``)."""
    sw = np.broadcast_to(np.asarray(swivel, dtype=np.float64), (n,))[:, None]
    return np.cos(sw), np.sin(sw)


def _knee_turned(plane: tuple[NDArray, NDArray, NDArray, NDArray],
                 turn: tuple[NDArray, NDArray]) -> NDArray:  # fmt: skip
    """Knee positions ``(n, 3)`` m from :func:`_knee_plane` and :func:`_turn`."""
    pole, quarter, foot, height = plane
    cos, sin = turn
    return foot + (pole * cos + quarter * sin) * height


@dataclass(frozen=True)
class LegMove:
    """A move of one stance run's leg: the horizontal ``shift (3,)`` float64 m of its foot pins
    (one for the run: a planted foot does not slide) and per frame of the run the ``swivel
    (n,)`` float64 radians of its knee about the hip–ankle axis (free to change over time)."""

    shift: NDArray[np.float64]
    swivel: NDArray[np.float64]


def _leg_joints(sk: Skeleton, side: int) -> list[int]:
    """Indices of one leg's hip, knee, ankle and toe (the ankle twice without a toe)."""
    leg = [sk.role(r) for r in LEG_SIDES[side][1] if r in sk.roles]
    return (leg + leg[-1:])[:4]


def _moved_overlap(
    furn: Scene, joints: NDArray, samples: tuple[NDArray, NDArray, NDArray], moves: list
) -> NDArray:
    """Per move ``(shift (3,), swivel)`` and frame, the deepest overlap ``(M, n)`` (m) of the
    leg's ``samples`` (:func:`_leg_samples`) with ``furn`` once the foot is shifted and the knee
    placed by :func:`knee_positions`; ``joints (n, 4, 3)`` hip, knee, ankle, toe.

    One signed-distance call for all moves. What a swivel does not change is found once per
    shift (consecutive moves with the same shift): the knee's plane (:func:`_knee_plane`)
    and the foot's samples (bone 2: ankle to toe, both shifted), whose distances then count
    for every swivel of that shift; each swivel's cosine and sine are found once. Each
    sample's point and distance are those of a move-by-move search."""
    bone, t, rad = samples
    hip, knee, ankle, toe = (joints[:, k] for k in range(4))
    n = len(hip)
    foot = bone == 2
    leg_b, leg_t = bone[~foot], t[~foot]
    turns: dict[float, tuple[NDArray, NDArray]] = {}
    groups: list[tuple[int, int]] = []  # (first move, moves) of each run of one shift
    pts, foot_pts = [], []
    for i, (shift, swivel) in enumerate(moves):
        if not groups or not np.array_equal(moves[groups[-1][0]][0], shift):
            groups.append((i, 0))
            plane = _knee_plane(hip, knee, ankle, ankle + shift)
            a, b = ankle + shift, toe + shift
            foot_pts.append(a[:, None] + (b - a)[:, None] * t[foot][None, :, None])
        groups[-1] = (groups[-1][0], groups[-1][1] + 1)
        key = float(swivel) if np.ndim(swivel) == 0 else None
        turn = turns.get(key) if key is not None else None
        if turn is None:
            turn = _turn(swivel, n)
            if key is not None:
                turns[key] = turn
        ends = np.stack([hip, _knee_turned(plane, turn)], axis=1)
        ends = np.concatenate([ends, (ankle + shift)[:, None]], axis=1)
        a, b = ends[:, leg_b], ends[:, leg_b + 1]
        pts.append(a + (b - a) * leg_t[None, :, None])
    flat = np.concatenate([np.concatenate(pts).reshape(-1, 3),
                           np.concatenate(foot_pts).reshape(-1, 3)])  # fmt: skip
    sd, _ = trusted_signed_distance(furn, flat)
    n_leg = len(moves) * n * len(leg_t)
    depth = (
        np.maximum(rad[~foot][None] - sd[:n_leg].reshape(-1, len(leg_t)), 0.0)
        .max(axis=1, initial=0.0)
        .reshape(len(moves), n)
    )
    if foot.any():
        foot_depth = np.maximum(rad[foot][None] - sd[n_leg:].reshape(-1, int(foot.sum())), 0.0)
        per_shift = foot_depth.max(axis=1).reshape(len(groups), n)
        count = np.array([k for _, k in groups])
        depth = np.maximum(depth, np.repeat(per_shift, count, axis=0))
    return depth


def _swivel_costs(
    furn: Scene, joints: NDArray, samples: tuple, shifts: list, swivels: NDArray
) -> NDArray:
    """Per shift, swivel of ``swivels (W,)`` (radians) and frame, the leg's deepest overlap
    plus the swivel's change cost ``(len(shifts), W, n)`` (m)."""
    moves = [(s, w) for s in shifts for w in swivels]
    depth = _moved_overlap(furn, joints, samples, moves).reshape(len(shifts), len(swivels), -1)
    return depth + CHANGE_COST * (np.abs(swivels) / MAX_SWIVEL)[None, :, None]


def _swivel_path(cost: NDArray) -> NDArray[np.int64]:
    """The swivel index per frame ``(n,)`` of least summed ``cost (W, n)`` whose index changes
    by at most one step of :data:`SWIVELS` between frames (dynamic programming)."""
    n_w, n = cost.shape
    total = cost[:, 0].copy()
    back = np.zeros((n_w, n), dtype=np.int64)
    for f in range(1, n):
        cands = np.stack([np.roll(total, k) for k in (-1, 0, 1)])  # from w+1, w, w-1
        cands[0, -1] = cands[2, 0] = np.inf
        k = np.argmin(cands, axis=0)
        back[:, f] = np.arange(n_w) + np.array([1, 0, -1])[k]
        total = cands[k, np.arange(n_w)] + cost[:, f]
    path = np.zeros(n, dtype=np.int64)
    path[-1] = int(np.argmin(total))
    for f in range(n - 1, 0, -1):
        path[f - 1] = back[path[f], f]
    return path


def _best_move(
    furn: Scene,
    joints: NDArray,
    samples: tuple,
    axes: NDArray,
    limit: float,
    shifts: bool,
    swivels: bool,
) -> tuple[NDArray, NDArray, float]:
    """The foot shift ``(3,)``, the per-frame swivels ``(n,)`` and the overlap (m, summed over
    the frames) of the move that leaves the least overlap, each frame at its best swivel (a
    change costs :data:`CHANGE_COST` per frame at the full range, so a tie goes to the smaller
    one): first along ``axes[0]`` (forward) up to ``limit`` m, then sideways (``axes[1]``).
    The shift is chosen on at most :data:`EVAL_FRAMES` evenly spaced frames; the swivels on
    every frame, changing by one step of :data:`SWIVELS` per frame at most. Without
    ``shifts`` the foot stays, without ``swivels`` the knee keeps its plane."""
    n = len(joints)
    turns = SWIVELS if swivels else np.zeros(1)
    pick = np.unique(np.linspace(0, n - 1, min(EVAL_FRAMES, n)).round().astype(int))
    shift = np.zeros(3)
    for axis, reach in ((axes[0], limit), (axes[1], MAX_SIDE_SHIFT)) if shifts else ():
        steps = np.arange(-reach, reach + 1e-9, SHIFT_STEP)
        cands = [shift + f * axis for f in steps]
        per_frame = _swivel_costs(furn, joints[pick], samples, cands, turns).min(axis=1)
        size = np.array([np.linalg.norm(s) / limit for s in cands])
        shift = cands[int(np.argmin(per_frame.sum(axis=1) + CHANGE_COST * len(pick) * size))]
    cost = _swivel_costs(furn, joints, samples, [shift], turns)[0]
    path = _swivel_path(cost)
    swivel = turns[path]
    depth = cost[path, np.arange(n)] - CHANGE_COST * np.abs(swivel) / MAX_SWIVEL
    return shift, swivel, float(depth.sum())


def leg_moves(
    sk: Skeleton,
    positions: NDArray,
    runs: list[StanceRun],
    scene: Scene,
    forward: NDArray,
    spacing: float,
    shifts: bool = True,
    swivels: bool = True,
) -> list[LegMove | None]:
    """Per run, the :class:`LegMove` that frees its leg, or None when the leg (the thigh's knee
    half, the shin, the foot) clears the furniture within the tolerance, or no move leaves at
    most :data:`GAIN` of its overlap. ``positions (F, J, 3)`` are the solved joints; ``forward``
    the workplace's direction from the user toward the desk. Each candidate is judged by the
    leg it makes: the hip stays, the foot shifts, the knee follows by two-bone IK
    (:func:`knee_positions`), turned by a swivel. Searched (:func:`_best_move`): foot shifts
    along ``forward`` in :data:`SHIFT_STEP` steps up to :data:`MAX_SHIFT` both ways, then
    sideways up to :data:`MAX_SIDE_SHIFT`, each frame with its best knee swivel of
    :data:`SWIVELS` (a knee on the wrong side of a pedestal's side panel, a shin through a
    counter's end panel with the foot inside its base). The collision term pushes each
    capsule sample to its nearest surface; for a shin through a thin panel that is the wrong
    way for half of it, which is why the leg is placed here, whole. Without ``shifts`` the
    feet stay where they are, without ``swivels`` the knees keep their planes."""
    furn = furniture_of(scene)
    out: list[LegMove | None] = [None] * len(runs)
    if furn is None:
        return out
    fwd = np.asarray(forward, dtype=np.float64) * np.array([1.0, 0.0, 1.0])
    fwd /= max(float(np.linalg.norm(fwd)), 1e-9)
    axes = np.stack([fwd, np.cross(UP, fwd)])
    limit = MAX_SHIFT * sk.stature / DEFAULT_HEIGHT
    for i, run in enumerate(runs):
        samples = _leg_samples(sk, run.side, spacing)
        joints = positions[run.frames][:, _leg_joints(sk, run.side)].astype(np.float64)
        before = float(_moved_overlap(furn, joints, samples, [(np.zeros(3), 0.0)]).sum())
        if before <= PENETRATION_TOLERANCE:
            continue
        shift, swivel, best = _best_move(furn, joints, samples, axes, limit, shifts, swivels)
        if best < GAIN * before and (np.any(shift != 0.0) or np.any(swivel != 0.0)):
            out[i] = LegMove(np.asarray(shift, dtype=np.float64), swivel)
    return out


def shift_pins(
    sk: Skeleton,
    frame_targets: list,
    hard: list[frozenset[str]],
    runs: list[StanceRun],
    moves: list[LegMove | None],
    positions: NDArray,
) -> int:
    """Move each run's pins by its move's shift, in place (``frame_targets`` and ``hard``),
    and give its knee a target (priority :data:`KNEE_PRIORITY`, under the collisions) where
    :func:`knee_positions` puts it; a free run gets pins at its solved ankle and toe plus the
    shift, held hard. Returns how many runs moved. On frames where the shifted ankle would be
    out of the leg's reach of the solved hip joint (a standing frame of a run that also sits)
    the move is scaled down; the scale changes only while the foot moves
    (:func:`_no_added_slide`)."""
    moved = 0
    lengths = sk.bone_lengths()
    scales = np.array([1.0, 0.75, 0.5, 0.25, 0.0])
    for run, m in zip(runs, moves, strict=True):
        if m is None:
            continue
        s = m.shift
        hip_i, knee_i, ankle_i, _ = _leg_joints(sk, run.side)
        reach = MAX_REACH * float(lengths[knee_i] + lengths[ankle_i])
        hips = positions[run.frames][:, hip_i].astype(np.float64)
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
        w = np.append(scales, 0.0)[k] if np.any(s != 0.0) else np.ones(len(d))
        w = _no_added_slide(w, ankle, float(np.linalg.norm(s)))
        if w.max() <= 0.0:
            continue
        knees = knee_positions(
            hips, positions[run.frames][:, knee_i].astype(np.float64),
            positions[run.frames][:, ankle_i].astype(np.float64), ankle + w[:, None] * s,
            np.where(w > 0.0, m.swivel, 0.0),
        )  # fmt: skip
        knee = sk.names[knee_i]
        for f, wf, kp in zip(run.frames, w, knees, strict=True):
            targets, prio = frame_targets[f]
            for j in (j for j in run.joints if j in targets):
                targets[j] = np.asarray(targets[j], dtype=np.float64) + wf * s
            turned = np.any(m.swivel != 0.0)
            if wf > 0.0 and turned and knee not in targets:
                targets[knee], prio[knee] = kp, KNEE_PRIORITY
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


def _better(new: tuple, old: tuple, first: NDArray, guarded: bool = True, source_jump=0.0) -> bool:
    """Whether a new solve's ``(overlap (F, 2), positions (F, J, 3))`` is kept over the kept
    one's ``old``. Unguarded (the first search's pin shifts, as before knee swivels): less
    overlap (summed over frames, the deepest of both groups) and a largest joint jump at most
    :data:`POP_GROWTH` times the kept one's. Guarded (the knee moves, which the solve follows
    less closely): less overlap summed over both groups, a deepest overlap at most
    :data:`DEPTH_SLACK` deeper, and a largest joint jump at most :data:`POP_GROWTH` and a mean
    jerk at most :data:`JERK_GROWTH` times those of the ``first`` solve's positions (so that
    passes do not compound them). A largest jump within ``source_jump`` (m, the source's own)
    is never a pop (a kept solve whose jump fell barred the next passes below the source's)."""
    (o_new, p_new), (o_old, p_old) = new, old
    jump = largest_jump(p_new)
    if not guarded:
        return bool(
            o_new.max(axis=1).sum() < o_old.max(axis=1).sum()
            and jump <= max(POP_GROWTH * largest_jump(p_old), source_jump)
        )
    return bool(
        o_new.sum() < o_old.sum()
        and o_new.max(initial=0.0) <= o_old.max(initial=0.0) + DEPTH_SLACK
        and jump <= max(POP_GROWTH * largest_jump(first), source_jump)
        and mean_jerk(p_new) <= JERK_GROWTH * mean_jerk(first)
    )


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
    source_jump: float,
) -> tuple[NDArray, NDArray]:
    """Up to ``passes`` times: move the legs of stance runs that overlap the furniture and
    ``solve(frame_targets, hard)`` again, trying in turn the foot pins alone by the first
    search (:func:`pin_shifts`), then :func:`leg_moves`'s :data:`CANDIDATES` (pins and knees,
    the knees alone); the first new solve better than the kept one (:func:`_better`: less
    overlap, no larger pop; for knee moves also not deeper and no larger jerk than the first
    solve's, since a new solve may pop where the first did not) is kept; a pass that keeps
    none ends the search. A move whose targets are the kept solve's own, bit for bit
    (:func:`~manipret.retargeting.guards.same_targets`), is not solved: it cannot be better
    than itself. ``solved``: the first solve's ``(rotations (F, J, 4), roots (F, 3))``;
    ``forward``: the workplace's (:func:`leg_moves`); ``source_jump``: the whole source
    motion's largest joint jump, m (:func:`_better`). Returns the kept solve."""
    best = solved
    pos = sk.forward(*best)
    best_overlap = body_overlap(sk, pos, scene, spacing)
    current, held = frame_targets, hard
    first = pos
    for _ in range(passes):
        runs = stance_runs(sk, current, held)
        kept = None
        for shifts, swivels in ((None, False), *CANDIDATES):
            if shifts is None:
                found = pin_shifts(sk, pos, runs, scene, forward, spacing)
                moves = [None if s is None else LegMove(s, np.zeros(len(r.frames)))
                         for s, r in zip(found, runs, strict=True)]  # fmt: skip
            else:
                moves = leg_moves(sk, pos, runs, scene, forward, spacing, bool(shifts), swivels)
            trial, trial_held = [(dict(t), dict(p)) for t, p in current], list(held)
            if shift_pins(sk, trial, trial_held, runs, moves, pos) == 0:
                continue
            if same_targets((trial, trial_held), (current, held)):
                continue  # its solve would be the kept one: never better than itself
            out = solve(trial, trial_held)
            out_pos = sk.forward(*out)
            overlap = body_overlap(sk, out_pos, scene, spacing)
            guarded = shifts is not None
            if _better((overlap, out_pos), (best_overlap, pos), first, guarded, source_jump):
                kept = (out, overlap, trial, trial_held, out_pos)
                break
        if kept is None:
            break
        best, best_overlap, current, held, pos = kept
    return best
