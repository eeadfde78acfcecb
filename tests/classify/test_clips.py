"""The classifier on motion clips, labels smoothed as the pipeline smooths them."""

import numpy as np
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
