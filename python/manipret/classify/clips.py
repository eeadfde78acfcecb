"""The classifier on synthetic motion clips, with the labels smoothed over time as the pipeline
smooths them (:func:`manipret.retargeting.timing.smooth_labels`, segments shorter than
``label_min_duration`` joined to their neighbours).

A pose-level error counts every pose on its own; the retargeting classifies a motion frame by
frame and then smooths the labels, so a lone wrong frame inside a segment is corrected and a
wrong stretch longer than the minimum duration is not. :func:`clip_errors` measures both on
clips the classifier never saw: :func:`manipret.synth.poses.synthesize_clip` (the clips' rules
:data:`manipret.synth.rules.RULES`, not the classifier data's wider ones; keyframes blended
smoothly, so frames near a change of type are in between), each clip
:data:`CLIP_SEGMENTS` types of equal length alternating between manipulating and not. The
truth of a frame is its segment's type.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from manipret.classify.classifier import ManipulationClassifier
from manipret.classify.features import FEATURE_NAMES, classifier_features
from manipret.scene.workplace import Workplace

__all__ = ["CLIP_FRAMES", "CLIP_FPS", "CLIP_SEGMENTS", "ClipErrors", "clip_kinds", "clip_errors"]

#: Frames per clip, frame rate (Hz) and segments (types) per clip.
CLIP_FRAMES = 120
CLIP_FPS = 30.0
CLIP_SEGMENTS = 4


@dataclass
class ClipErrors:
    """Per-frame misclassification rates on the clips: ``raw`` (each frame on its own, as the
    pose-level protocols count), ``smoothed`` (after :func:`smooth_labels` with segments of
    at least ``min_frames``); ``n_clips``, ``n_frames``; ``clips_all_right``: clips whose
    smoothed labels are right on every frame. The same split by where a frame sits
    (:attr:`manipret.synth.clips.Clip.between`): ``steady`` (``n_steady`` frames between
    keyframes of one type, or held) and ``between`` (``n_between`` frames blended from one
    type's keyframe to the next type's, labelled by their segment's type), each
    ``{"raw", "smoothed"}``; ``per_type``: segment type → ``{"steady", "between"}`` →
    ``{"n", "raw", "smoothed"}`` (rates; ``nan`` without frames)."""

    n_clips: int = 0
    n_frames: int = 0
    min_frames: int = 0
    raw: float = 0.0
    smoothed: float = 0.0
    clips_all_right: int = 0
    n_steady: int = 0
    n_between: int = 0
    steady: dict[str, float] = field(default_factory=dict)
    between: dict[str, float] = field(default_factory=dict)
    per_type: dict[str, dict[str, dict[str, float]]] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def clip_kinds(rng: np.random.Generator, segments: int = CLIP_SEGMENTS) -> list[str]:
    """``segments`` interaction types alternating between manipulating and not (which comes
    first drawn from ``rng``), no type twice in a clip while there are others."""
    from manipret.synth.rules import INTERACTION_TYPES

    manip = [k for k, v in INTERACTION_TYPES.items() if v]
    other = [k for k, v in INTERACTION_TYPES.items() if not v]
    half = (segments + 1) // 2
    a = list(rng.choice(manip, size=half, replace=half > len(manip)))
    b = list(rng.choice(other, size=half, replace=half > len(other)))
    first, second = (a, b) if rng.random() < 0.5 else (b, a)
    out = [x for pair in zip(first, second, strict=True) for x in pair]
    return [str(k) for k in out[:segments]]


def clip_errors(
    clf: ManipulationClassifier,
    people: Sequence[Any],
    workplaces: Sequence[Workplace],
    *,
    seed: int = 0,
    label_min_duration: float = 0.4,
    jobs: int = 1,
    progress: Callable[[int, int], None] | None = None,
) -> ClipErrors:
    """One clip per (person, workplace) of ``people`` (:class:`manipret.synth.poses.Participant`)
    × ``workplaces``, classified frame by frame by ``clf`` in the workplace's own scene, and
    the labels smoothed with segments of at least ``label_min_duration`` s (the pipeline's
    default, :class:`manipret.retargeting.options.RetargetOptions`). Seeded by ``seed``; the
    clips are built in ``jobs`` processes (the same clips at any count)."""
    from manipret.retargeting.timing import smooth_labels
    from manipret.synth.pool import map_items
    from manipret.synth.rules import INTERACTION_TYPES

    rng = np.random.default_rng([seed, 23])
    min_frames = max(1, int(round(label_min_duration * CLIP_FPS)))
    # The draws first, in order (the same clips at any ``jobs``), then the clips built.
    items = []
    names = getattr(clf, "feature_names", None) or FEATURE_NAMES
    for pi in range(len(people)):
        for wi in range(len(workplaces)):
            kinds = clip_kinds(rng)
            items.append((pi, wi, kinds, int(rng.integers(2**31)), names))
    made = map_items(_clip_features, items, people, workplaces, jobs=jobs, progress=progress)
    kind_all, between, wrong_raw, wrong_smooth, all_right = [], [], [], [], 0
    for x, frame_kind, btw in made:
        truth = np.array([INTERACTION_TYPES[k] for k in frame_kind], dtype=bool)
        raw = clf.predict(x).astype(bool)
        smooth = smooth_labels(raw, min_frames)
        kind_all.append(frame_kind)
        between.append(btw)
        wrong_raw.append(raw != truth)
        wrong_smooth.append(smooth != truth)
        all_right += int((smooth == truth).all())
    return _tally(
        len(items), min_frames, all_right, np.concatenate(kind_all), np.concatenate(between),
        np.concatenate(wrong_raw), np.concatenate(wrong_smooth),
    )  # fmt: skip


def _tally(
    n_clips: int,
    min_frames: int,
    all_right: int,
    kind: NDArray[np.str_],
    between: NDArray[np.bool_],
    wrong_raw: NDArray[np.bool_],
    wrong_smooth: NDArray[np.bool_],
) -> ClipErrors:
    """:class:`ClipErrors` of every frame of the clips: its type, whether it is an
    in-between frame and whether it is wrong before and after smoothing (all ``(F,)``)."""

    def rates(m: NDArray[np.bool_]) -> dict[str, float]:
        n = int(m.sum())
        nan = float("nan")
        return {
            "n": n,
            "raw": float(wrong_raw[m].mean()) if n else nan,
            "smoothed": float(wrong_smooth[m].mean()) if n else nan,
        }

    def pair(m: NDArray[np.bool_]) -> dict[str, float]:
        r = rates(m)
        return {"raw": r["raw"], "smoothed": r["smoothed"]}

    n = max(len(kind), 1)
    return ClipErrors(
        n_clips, len(kind), min_frames, float(wrong_raw.sum() / n), float(wrong_smooth.sum() / n),
        all_right, int((~between).sum()), int(between.sum()), pair(~between), pair(between),
        {str(k): {"steady": rates((kind == k) & ~between), "between": rates((kind == k) & between)}
         for k in sorted(set(kind.tolist()))},
    )  # fmt: skip


def _clip_features(
    people: Sequence[Any],
    workplaces: Sequence[Workplace],
    item: tuple[int, int, list[str], int, tuple[str, ...]],
) -> tuple[NDArray[np.float32], NDArray[np.str_], NDArray[np.bool_]]:
    """One clip of :func:`clip_errors` built (person and workplace indices, types, seed,
    feature columns): its features ``(F, d)`` in the workplace's scene, its per-frame types ``(F,)`` and which
    frames are in between two types ``(F,)`` (:attr:`manipret.synth.clips.Clip.between`)."""
    from manipret.synth.clips import build_clip

    pi, wi, kinds, clip_seed, names = item
    wp = workplaces[wi]
    clip = build_clip(kinds, wp, people[pi], frames=CLIP_FRAMES, fps=CLIP_FPS, seed=clip_seed)
    assert wp.scene is not None
    return classifier_features(clip.motion, wp.scene, names=names), clip.frame_kind, clip.between
