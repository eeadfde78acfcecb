"""Time in the pipeline: label smoothing, Gaussian smoothing over frames (banded, O(F)), the
blend weight at label changes and the easing of contacts that start or end mid-motion."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "smooth_labels",
    "blend_weight",
    "blend_frame",
    "label_changes",
    "context_frames",
    "hold_largest",
    "smooth_quats",
    "smooth_rows",
]


#: Gaussian weights are cut off this many sigmas from the centre (their sum then misses less
#: than 1e-14 of the weight).
GAUSS_CUTOFF = 8.0


def context_frames(opt: Any, fps: float) -> int:
    """How many frames either side of a frame the steps before the solve look at (label
    smoothing, the blend at a label change, contact easing, the generated references'
    smoothing and the perch's ramp, each Gaussian to its cut-off; the trunk room's and the
    hip room's hold and ramp on top of those): a part of a clip retargeted with this many frames of context on
    both sides gets the targets and references the whole clip gets. ``opt`` is a RetargetOptions."""
    sigma = max(opt.reference_smoothing, 0.5 * opt.transition)
    reach = opt.label_min_duration + opt.transition + opt.contact_ease + GAUSS_CUTOFF * sigma
    if getattr(opt, "trunk_room", False):  # it moves a frame for its neighbours' targets
        from manipret.retargeting.trunk import ROOM_HOLD

        reach += ROOM_HOLD * (1.0 + 0.5 * GAUSS_CUTOFF)
    from manipret.retargeting.hip_room import TILT_RAMP

    # Hip room: a frame's tilt is the largest within TILT_RAMP, then a Gaussian of half that.
    reach += TILT_RAMP * (1.0 + 0.5 * GAUSS_CUTOFF)
    return int(np.ceil(reach * fps)) + 1


def _gauss_smooth(x: NDArray, idx: NDArray, sigma: float) -> NDArray[np.float64]:
    """Rows of ``x (n, D)`` averaged with normalised Gaussian weights over nearby frames
    ``idx (n,)``, only within runs of consecutive frames (a segment never borrows from the
    next one).

    Banded: each row sums at most ``2 · ceil(GAUSS_CUTOFF · sigma) + 1`` neighbours, so time
    and memory are O(n · sigma · D), never an n × n matrix."""
    idx = np.asarray(idx)
    x = np.asarray(x, dtype=np.float64)
    n = len(idx)
    run = np.concatenate([[0], np.cumsum(np.diff(idx) != 1)])
    reach = min(int(np.ceil(GAUSS_CUTOFF * sigma)), max(n - 1, 0))
    num = np.zeros_like(x)
    den = np.zeros(n)
    for d in range(-reach, reach + 1):
        i = slice(max(0, -d), min(n, n - d))
        j = slice(max(0, d), min(n, n + d))
        w = np.exp(-0.5 * ((idx[i] - idx[j]) / sigma) ** 2) * (run[i] == run[j])
        num[i] += w[:, None] * x[j]
        den[i] += w
    return num / den[:, None]


def smooth_rows(x: NDArray, idx: NDArray, sigma: float) -> NDArray[np.float64]:
    """``x (n, ...)`` smoothed over frames ``idx``, returned as ``(n, D)`` float64."""
    return _gauss_smooth(np.asarray(x, dtype=np.float64).reshape(len(idx), -1), idx, sigma)


def smooth_quats(q: NDArray, idx: NDArray, sigma: float) -> NDArray[np.float64]:
    """Quaternions ``(n, J, 4)`` averaged over nearby frames (signs aligned, renormalised)."""
    q = np.asarray(q, dtype=np.float64).copy()
    for i in range(1, len(q)):
        flip = np.sum(q[i] * q[i - 1], axis=-1) < 0
        q[i, flip] *= -1.0
    out = _gauss_smooth(q.reshape(len(q), -1), idx, sigma).reshape(q.shape)
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def hold_largest(shift: NDArray, frames: int) -> NDArray:
    """The largest move of each sign within ``frames`` of every frame (``shift (F,)``, m):
    a slide that some frame needs is held over its neighbours (before they are ramped)."""
    out = np.zeros_like(shift)
    for sign in (1.0, -1.0):
        s = np.maximum(sign * shift, 0.0)
        held = np.array(
            [s[max(0, f - frames) : f + frames + 1].max() for f in range(len(s))]
        ) if len(s) else s  # fmt: skip
        out += sign * held
    return out


def smooth_labels(raw: NDArray[np.bool_], min_frames: int) -> NDArray[np.bool_]:
    """Remove label segments shorter than ``min_frames`` (they join the previous segment, or
    the next one at the start), so a label never flickers for a frame."""
    lab = np.asarray(raw, dtype=bool).copy()
    if min_frames <= 1 or lab.size == 0:
        return lab
    changed = True
    while changed:
        changed = False
        edges = np.flatnonzero(np.diff(lab.astype(np.int8))) + 1
        starts = np.concatenate([[0], edges])
        ends = np.concatenate([edges, [lab.size]])
        lengths = ends - starts
        if len(lengths) <= 1:
            break
        k = int(np.argmin(lengths))
        if lengths[k] < min_frames:
            lab[starts[k] : ends[k]] = ~lab[starts[k]]
            changed = True
    return lab


def label_changes(labels: NDArray[np.bool_]) -> NDArray[np.intp]:
    """Frames where the label differs from the previous frame's."""
    return np.flatnonzero(np.diff(labels.astype(np.int8))) + 1


def blend_weight(f: int, labels: NDArray[np.bool_], change: NDArray, win: int) -> float:
    """Blend weight of frame ``f`` toward the manipulating branch: 0/1 away from label
    changes, a smoothstep over ``win`` frames centred on each change."""
    alpha = float(labels[f])
    for c in change:
        d = (f - c + 0.5) / win + 0.5  # 0 at c - win/2, 1 at c + win/2
        if 0.0 < d < 1.0:
            s = d * d * (3 - 2 * d)
            alpha = s if labels[c] else 1.0 - s
    return alpha


def blend_frame(f: int, labels: NDArray[np.bool_], change: NDArray) -> int:
    """The manipulating frame whose generated pose frame ``f`` blends toward (``labels (F,)
    bool``, ``change`` their :func:`label_changes`): ``f`` itself on a manipulating frame;
    elsewhere the manipulating frame next to the nearest change (the first frame of a
    manipulating run that starts there, the last frame of one that ends there); -1 without a
    change. Before, a frame after the end of a run blended toward the change frame itself,
    which has no generated pose: the reference fell back to the source pose at once, a 28 cm
    step of the hands on synth_eating where the blend weight was still 0.5."""
    if labels[f]:
        return f
    if not len(change):
        return -1
    c = int(min(change, key=lambda c: abs(c - f)))
    return c if labels[c] else c - 1


@dataclass
class _Ease:
    """A contact eased in or out at one frame: the target is
    ``(pulled + free_weight * free) / (weight + free_weight)`` where ``free`` is where the
    joint goes without it."""

    pulled: NDArray  # (3,) sum of the weighted contact points
    weight: float
    free_weight: float
    priority: int

    def target(self, free: NDArray) -> NDArray[np.float64]:
        total = self.weight + self.free_weight
        return np.asarray((self.pulled + self.free_weight * free) / total, dtype=np.float64)


def _ease_contacts(
    frame_targets: list[tuple[dict[str, NDArray], dict[str, int]]],
    roles: list[str],
    frames: int,
) -> list[dict[str, _Ease]]:
    """Per frame, the contacts to ease in before they start and out after they end.

    frame_targets : per frame ``({role: (3,) target}, {role: priority})``; roles : the eased
    contact roles; frames : easing length. In the ``frames`` frames before a run of targets of
    a role, the role's target slides (smoothstep) from where the joint goes without it to
    the run's first target, and after the run from the last target back; two runs closer
    than twice that share the gap.
    """
    n = len(frame_targets)
    out: list[dict[str, _Ease]] = [{} for _ in range(n)]
    if frames <= 0 or n < 2:
        return out
    for role in roles:
        has = np.array([role in t for t, _ in frame_targets])
        if has.all() or not has.any():
            continue
        starts = np.flatnonzero(has & ~np.r_[False, has[:-1]])
        ends = np.flatnonzero(has & ~np.r_[has[1:], False])
        for f in np.flatnonzero(~has):
            pull = []  # (frames away, point, priority) of the runs within reach of frame f
            before, after = ends[ends < f], starts[starts > f]
            if before.size and f - before[-1] <= frames:
                e = int(before[-1])
                pull.append((f - e, frame_targets[e][0][role], frame_targets[e][1][role]))
            if after.size and after[0] - f <= frames:
                b = int(after[0])
                pull.append((b - f, frame_targets[b][0][role], frame_targets[b][1][role]))
            if not pull:
                continue
            u = [1.0 - d / (frames + 1.0) for d, _, _ in pull]
            w = [x * x * (3.0 - 2.0 * x) for x in u]
            pulled = sum(
                wi * np.asarray(p, dtype=np.float64) for wi, (_, p, _) in zip(w, pull, strict=True)
            )
            out[f][role] = _Ease(
                np.asarray(pulled), sum(w), max(0.0, 1.0 - sum(w)), min(pr for _, _, pr in pull)
            )
    return out
