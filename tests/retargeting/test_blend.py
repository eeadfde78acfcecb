"""The posture reference at a label change (pipeline step 5): blended toward the generated
pose of the manipulating run next to the change, on both sides of it, so it never jumps
(issue 10: after a manipulating run ended, the frames past the change blended toward the
change frame's generated pose, which does not exist: the reference fell back to the source
pose at once, a 28 cm step of the hands on synth_eating)."""

import manipret
import numpy as np
import pytest
from manipret.classify.classifier import ManipulationClassifier
from manipret.refpose.generator import ReferencePoseGenerator
from manipret.report.evaluation import _load_case, default_cases
from manipret.retargeting import pipeline as P
from manipret.retargeting.timing import label_changes


@pytest.fixture(scope="module")
def plan():
    """The eval's synth_eating clip (manipulating on frames 18–44 and from 64 on)."""
    case = {c.name: c for c in default_cases()}["synth_eating"]
    motion, src, tgt = _load_case(case, None, None)
    p = P._plan(motion, (0, len(motion)), src, tgt, ManipulationClassifier.default(),
                ReferencePoseGenerator.default(), None, manipret.RetargetOptions())  # fmt: skip
    return motion, p


def test_the_posture_reference_steps_no_more_at_a_run_end_than_the_blend_moves_it(plan):
    motion, p = plan
    sk = motion.skeleton
    ends = [int(c) for c in label_changes(p.labels) if not p.labels[c]]
    assert ends, "the clip has a manipulating run that ends"
    rot = np.stack([r for r, _ in p.frame_refs]).astype(np.float32)
    pose = sk.forward(rot, np.zeros((len(rot), 3), np.float32))  # posture only
    step = np.linalg.norm(np.diff(pose, axis=0), axis=-1).max(axis=1)
    for c in ends:
        # The step into the first frame off the run is like its neighbours' (the blend's pace).
        around = np.r_[step[c - 4 : c - 1], step[c : c + 3]]
        assert step[c - 1] <= 1.5 * around.max() + 0.005, np.round(step[c - 5 : c + 4], 3)
