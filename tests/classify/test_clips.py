"""The classifier on motion clips, labels smoothed as the pipeline smooths them."""

import numpy as np
import pytest
from manipret.classify.clips import CLIP_FRAMES, CLIP_SEGMENTS, clip_errors, clip_kinds
from manipret.synth.poses import INTERACTION_TYPES, participants, synthetic_workplace


def test_clip_kinds_alternate_between_manipulating_and_not():
    rng = np.random.default_rng(4)
    for _ in range(20):
        kinds = clip_kinds(rng)
        labels = [INTERACTION_TYPES[k] for k in kinds]
        assert len(kinds) == CLIP_SEGMENTS == len(set(kinds))
        assert all(a != b for a, b in zip(labels, labels[1:], strict=False))


class _Always:
    """A classifier that says the same for every frame (what the truth is made of shows)."""

    def __init__(self, value):
        self.value = value

    def predict(self, x):
        return np.full(len(x), self.value)


def test_clip_truth_is_the_segments_type():
    # Segments of equal length, half of them manipulating: a constant answer is wrong on
    # exactly half of the frames, before and after smoothing.
    wp = synthetic_workplace(0.72, 0.0, "chair")
    people = participants(3, seed=1)[:1]
    for value in (True, False):
        e = clip_errors(_Always(value), people, [wp], seed=2)
        assert e.n_clips == 1 and e.n_frames == CLIP_FRAMES and e.min_frames == 12
        assert e.raw == 0.5 and e.smoothed == 0.5 and e.clips_all_right == 0
        # Steady and in-between frames split the frames; per type they add up to the same.
        assert e.n_steady + e.n_between == e.n_frames and 0 < e.n_between < e.n_frames
        for key in ("raw", "smoothed"):
            pooled = e.steady[key] * e.n_steady + e.between[key] * e.n_between
            assert pooled == pytest.approx(getattr(e, key) * e.n_frames)
            per = sum(v[part][key] * v[part]["n"] for v in e.per_type.values()
                      for part in ("steady", "between") if v[part]["n"])  # fmt: skip
            assert per == pytest.approx(pooled)
        # A constant answer is right on every frame of a type with its label, wrong on the others.
        for k, v in e.per_type.items():
            assert v["steady"]["raw"] == float(INTERACTION_TYPES[k] != value)


def test_between_frames_are_the_blends_across_a_change_of_type():
    """In-between frames: one run around each change of type (the last keyframe of a segment
    to the first of the next), holding the change; the frames at the segments' centres and
    before the first keyframe are steady."""
    from manipret.synth.clips import build_clip

    wp = synthetic_workplace(0.72, 0.0, "chair")
    person = participants(3, seed=1)[0]
    clip = build_clip(["typing", "leaning_back", "mouse"], wp, person, frames=90, seed=2,
                      settle=False)  # fmt: skip
    changes = np.flatnonzero(clip.frame_kind[1:] != clip.frame_kind[:-1]) + 1
    assert list(changes) == [30, 60]
    edges = np.flatnonzero(np.diff(clip.between.astype(int))) + 1
    runs = list(zip(edges[::2], edges[1::2], strict=True))
    assert len(runs) == len(changes)
    for (a, b), c in zip(runs, changes, strict=True):
        assert a < c < b  # the run holds the change, frames of both types in it
    # Two keyframes per 30-frame segment (every 0.8 s at 30 Hz), at frames 7.5 and 22.5 of
    # it: in between are frames 23-37 and 53-67.
    assert clip.between.sum() == 30 and clip.between[23:38].all() and clip.between[53:68].all()
    assert not clip.between[[0, 7, 15, 22, 45, 75, 89]].any()
