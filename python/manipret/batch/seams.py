"""The seams of a chunked clip: each overlap's crossfade, with the contacts both chunks keep held.

Two chunks of a clip solved apart meet every kept contact each (a hand on the task plane, a
planted foot), but with the whole-motion solve they do not reach them with the same joint
rotations (their solves see different frames). A slerp of two arm configurations that both put
the hand on the desk puts it neither there nor anywhere the method asked: on the synthetic
200-frame clip of ``tests/batch/test_chunks.py`` the crossfade of its second overlap (frames
121-134) took a typing hand 9.1 mm off the desk and a forearm 4 mm into it on 6 frames, while
each chunk alone is within 0.08 mm there (the failure was the blend's, not the solve's).

So :func:`blend_overlap` crossfades the two chunks as before (:func:`~manipret.batch.chunks.
blend_weights`: root positions linearly, joint rotations by slerp), then, on the frames where
both chunks contribute (``0 < w < 1``), holds every contact joint that both chunks keep
(status ``kept``, kind ``manipulation`` or ``support``, in each chunk's own contact records) and
whose two positions agree within :data:`SEAM_AGREE`: one batched prioritised IK
(:func:`~manipret.ik.motion.hold_hard_targets`) from the blended pose and toward it moves those
joints to the crossfade of their two positions, which is where each chunk has them, and the
rest of the body as little as it can (the posture term acts in the targets' null space). The
correction is a smooth bump over the fade (zero where ``w`` is 0 or 1), so the seam stays as
smooth as the crossfade.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from manipret.body.rotations import quat_slerp
from manipret.body.skeleton import Skeleton
from manipret.ik.motion import hold_hard_targets
from manipret.ik.solve import IkOptions

__all__ = ["SEAM_AGREE", "SEAM_KINDS", "kept_by_frame", "blend_overlap", "seam_hold"]

#: A contact joint is held through a fade only where the two chunks put it within this
#: distance (m) of each other: both meet the same target there (a reached hard target is
#: exact within 1 mm), so its crossfaded position is where the method wants it. Farther apart,
#: at least one chunk did not reach it, and the plain crossfade's compromise is kept.
SEAM_AGREE = 0.01
#: The contact kinds held through a fade (the kinds the quality report measures).
SEAM_KINDS = ("manipulation", "support")


def kept_by_frame(
    contacts: Iterable[Mapping[str, Any] | Any], start: int, frames: int
) -> list[frozenset[str]]:
    """``(frames,)`` list of the contact roles a chunk keeps on each of the clip's frames
    ``start .. start + frames - 1``; ``contacts`` are the chunk's contact records (dicts or
    :class:`~manipret.retargeting.contacts.Contact`, frames relative to the chunk)."""
    out: list[set[str]] = [set() for _ in range(frames)]
    for c in contacts:
        get = c.get if isinstance(c, Mapping) else lambda k, c=c: getattr(c, k)
        f = int(get("frame") or 0) - start
        if 0 <= f < frames and get("status") == "kept" and get("kind") in SEAM_KINDS:
            if get("part") is not None:
                out[f].add(str(get("joint")))
    return [frozenset(s) for s in out]


def blend_overlap(
    w: NDArray[np.float64],
    a: tuple[NDArray[np.float32], NDArray[np.float32]],
    b: tuple[NDArray[np.float32], NDArray[np.float32]],
    hold: tuple[Skeleton, Sequence[frozenset[str]], Sequence[frozenset[str]], IkOptions] | None,
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """The overlap of two chunks: ``a`` and ``b`` its (rotations (n, J, 4) float32 xyzw, roots
    (n, 3) float32 m) in the earlier and the later chunk, ``w`` (n,) the later chunk's weight.
    ``hold = (skeleton, kept_a, kept_b, ik options)`` (per frame the roles each chunk keeps,
    :func:`kept_by_frame`) holds their common contacts through the fade (module doc); ``None``
    returns the plain crossfade. Returns ((n, J, 4) float32, (n, 3) float32)."""
    a_rot, b_rot = a[0].astype(np.float64), b[0].astype(np.float64)
    rot = quat_slerp(a_rot, b_rot, w[:, None]).astype(np.float32)
    a_root = a[1].astype(np.float64)
    root = (a_root * (1.0 - w[:, None]) + b[1] * w[:, None]).astype(np.float32)
    if hold is None:
        return rot, root
    sk, kept_a, kept_b, ik = hold
    fade = np.flatnonzero((w > 0.0) & (w < 1.0))
    if not fade.size:
        return rot, root
    pa = sk.forward(a[0][fade], a[1][fade]).astype(np.float64)
    pb = sk.forward(b[0][fade], b[1][fade]).astype(np.float64)
    targets: list[dict[str, NDArray]] = []
    hard: list[frozenset[str]] = []
    for i, f in enumerate(fade):
        tg: dict[str, NDArray] = {}
        for role in sorted(kept_a[int(f)] & kept_b[int(f)]):
            name = sk.roles.get(role)
            if name is None:
                continue
            j = sk.index(name)
            if np.linalg.norm(pa[i, j] - pb[i, j]) <= SEAM_AGREE:
                tg[name] = (1.0 - w[f]) * pa[i, j] + w[f] * pb[i, j]
        targets.append(tg)
        hard.append(frozenset(tg))
    sel = [i for i, h in enumerate(hard) if h]
    if not sel:
        return rot, root
    at = fade[sel]
    h_rot, h_root = hold_hard_targets(sk, [targets[i] for i in sel], [hard[i] for i in sel],
                                      (rot[at], root[at]), ik)  # fmt: skip
    rot[at] = np.asarray(h_rot, dtype=np.float32)
    root[at] = np.asarray(h_root, dtype=np.float32)
    return rot, root


def seam_hold(
    motion: Any, opt: Any, ranges: Sequence[tuple[int, int]], contacts: Sequence[Iterable[Any]]
) -> tuple[Skeleton, list[list[frozenset[str]]], IkOptions]:
    """The ``hold`` argument of :func:`~manipret.batch.chunks.stitch` for the chunks
    ``ranges`` of the input ``motion`` (a Motion) retargeted with options ``opt``
    (RetargetOptions): its skeleton, each chunk's kept contact roles per frame (from its contact
    records ``contacts[k]``, frames relative to the chunk) and the IK options of the pipeline's
    projection (its posture weight; the joints the input never rotates held, as retarget holds
    them)."""
    from manipret.retargeting.solve import kept_joints

    sk = motion.skeleton
    keep = kept_joints(sk, motion.rotations) if opt.keep_unassigned else ()
    kept = [kept_by_frame(c, 0, e - s) for (s, e), c in zip(ranges, contacts, strict=True)]
    return sk, kept, IkOptions(posture_weight=opt.posture_weight, fixed=keep)
