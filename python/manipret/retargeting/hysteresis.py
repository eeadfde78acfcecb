"""Temporal hysteresis of hard contacts: a contact held for a frame and let go on the next
flickers, and the solve folds the body in and out of it (issue 10).

A back on a small backrest is reached on some frames and not on their neighbours (the
trunk's tilt or the pelvis height crosses a threshold of
:func:`~manipret.retargeting.trunk.hold_backs` frame by frame): synth_writing's back
toggled hard/soft 7 times in 14 frames. An animator holds a contact for a minimum run or not
at all, and bridges a short gap inside a held run. Both decisions look only at runs of
consecutive frames no longer than :data:`MIN_HOLD` (far less than
:func:`~manipret.retargeting.timing.context_frames`), so a part of a clip planned with that
context decides its frames as the whole clip does.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from manipret.body.skeleton import Skeleton

__all__ = ["MIN_HOLD", "MAX_GAP", "runs", "steady", "steady_backs"]

#: A hard contact held for fewer than this many seconds is dropped (not held at all).
MIN_HOLD = 0.25
#: A gap of at most this many seconds inside a held run is bridged, where it stays reachable
#: (one frame at 30 fps). At 0.25 s, synth_writing's bridged back targets were missed by up
#: to 14.7 mm (kept-support goal lost) and its jerk stayed ×6.1 of the source, ×1.55 with this.
MAX_GAP = 0.04
#: The roles whose probe reach :func:`steady_backs` holds to runs of :data:`MIN_HOLD`.
TRUNK_ROLES = ("pelvis", "spine", "chest")


def runs(mask: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """``(start, end)`` (end exclusive) of every run of True in ``mask (F,) bool``."""
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]]).astype(np.int8)
    d = np.diff(m)
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(),
                    strict=True))  # fmt: skip


def steady(
    held: NDArray[np.bool_],
    min_frames: int,
    max_gap: int = 0,
    bridgeable: NDArray[np.bool_] | None = None,
) -> NDArray[np.bool_]:
    """``held (F,) bool`` with its gaps of at most ``max_gap`` frames bounded by held frames
    on both sides filled where every gap frame is ``bridgeable (F,) bool`` (all, when None),
    then its runs shorter than ``min_frames`` dropped. Returns a new ``(F,) bool``."""
    out = np.asarray(held, dtype=bool).copy()
    n = out.size
    if max_gap > 0:
        ok = np.ones(n, dtype=bool) if bridgeable is None else np.asarray(bridgeable, dtype=bool)
        for a, b in runs(~out):
            if 0 < a and b < n and b - a <= max_gap and ok[a:b].all():
                out[a:b] = True
    if min_frames > 1:
        for a, b in runs(out):
            if b - a < min_frames:
                out[a:b] = False
    return out


def frames_of(seconds: float, fps: float) -> int:
    """``seconds`` as a whole number of frames at ``fps`` (at least 1)."""
    return max(1, int(round(seconds * fps)))


def steady_backs(sk: Skeleton, reach: list[frozenset[str]], fps: float) -> list[frozenset[str]]:
    """Per frame, the reachable hard targets ``reach`` (joint names) with the trunk joints
    (roles :data:`TRUNK_ROLES`) kept only on runs of at least :data:`MIN_HOLD`: a back or
    seated pelvis the probe reaches for a few frames is left to the whole-motion solve's
    compromise there rather than projected on and off (the hands and feet are unchanged; no
    frame gains a target it did not reach)."""
    backs = [sk.roles[r] for r in TRUNK_ROLES if r in sk.roles]
    if not backs or not reach:
        return reach
    out = [set(r) for r in reach]
    for j in backs:
        keep = steady(np.array([j in r for r in reach]), frames_of(MIN_HOLD, fps))
        for f in np.flatnonzero(~keep):
            out[f].discard(j)
    return [frozenset(r) for r in out]
