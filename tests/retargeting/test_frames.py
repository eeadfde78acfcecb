"""``retarget(..., frames=(start, end))``: a part of a clip planned as a part of the whole.

The clip is synthetic (typing, leaning back, writing, a phone call; 200 frames at 30 fps,
office → drafting stool, the perch on): every foot is planted from frame 0 to the end, so a
part that starts later must pin the feet where they landed on frame 0, not where the part's
first frame has them; the perch's slide must be the whole clip's. ``_plan`` (steps 1–5, no
solve) is compared directly: targets, priorities, references, easings, labels, contacts.
"""

from __future__ import annotations

import manipret
import numpy as np
import pytest
from manipret.classify.classifier import ManipulationClassifier
from manipret.errors import InputError
from manipret.refpose.generator import ReferencePoseGenerator
from manipret.retargeting import pipeline as P
from manipret.retargeting.timing import context_frames
from manipret.scene.workplace import workplace_of
from manipret.synth.poses import synthesize_clip
from manipret.transfer.correspond import correspond

PARTS = [(56, 143), (113, 200), (0, 87), (150, 151)]


@pytest.fixture(scope="module")
def setting():
    office, drafting = manipret.bundled_scene("office"), manipret.bundled_scene("drafting")
    motion, _ = synthesize_clip(
        ["typing", "leaning_back", "writing", "phone_call"], workplace_of(office), frames=200,
        seed=3,
    )  # fmt: skip
    clf, gen = ManipulationClassifier.default(), ReferencePoseGenerator.default()
    opt = manipret.RetargetOptions()
    corr = correspond(office, drafting, P.scene_samples(office, opt))
    plan = P._plan(motion, (0, len(motion)), office, drafting, clf, gen, corr, opt)
    return dict(motion=motion, office=office, drafting=drafting, models=(clf, gen),
                corr=corr, opt=opt, plan=plan)  # fmt: skip


def _part_plan(s, start, end, context=True):
    motion, opt = s["motion"], s["opt"]
    reach = context_frames(opt, motion.fps) if context else 0
    lo, hi = max(0, start - reach), min(len(motion), end + reach)
    if not context:  # the part as a clip of its own (what chunks did before)
        plan = P._plan(motion[start:end], (0, end - start), s["office"], s["drafting"],
                       *s["models"], s["corr"], opt)  # fmt: skip
        return plan
    plan = P._plan(motion, (lo, hi), s["office"], s["drafting"], *s["models"], s["corr"], opt)
    return plan.at(slice(start - lo, end - lo))


def _differences(a, b) -> list[str]:
    """What differs between two plans of the same frames (empty: nothing)."""
    out = []
    for f, ((ta, pa), (tb, pb)) in enumerate(zip(a.frame_targets, b.frame_targets, strict=True)):
        if pa != pb or set(ta) != set(tb):
            out.append(f"frame {f}: target joints or priorities")
        for k in ta:
            if k in tb and not np.array_equal(np.asarray(ta[k]), np.asarray(tb[k])):
                out.append(f"frame {f}: target {k}")
    for f, ((ra, oa), (rb, ob)) in enumerate(zip(a.frame_refs, b.frame_refs, strict=True)):
        if not (np.array_equal(ra, rb) and np.array_equal(oa, ob)):
            out.append(f"frame {f}: reference")
    if [sorted(e) for e in a.easing] != [sorted(e) for e in b.easing]:
        out.append("easings")
    if not np.array_equal(a.labels, b.labels) or not np.array_equal(a.scores, b.scores):
        out.append("labels")
    if a.statuses != b.statuses or not np.array_equal(a.sc.snapped, b.sc.snapped):
        out.append("contacts")
    return out


@pytest.mark.parametrize("part", PARTS)
def test_a_part_of_a_clip_is_planned_as_the_whole_clip_plans_those_frames(setting, part):
    start, end = part
    whole = setting["plan"].at(slice(start, end))
    assert _differences(_part_plan(setting, start, end), whole) == []


def test_a_part_planned_as_a_clip_of_its_own_pins_the_feet_elsewhere(setting):
    """What the context and the probe frames change: a part planned alone plants the feet
    where its own first frame has them (7 cm from where they landed on frame 0)."""
    alone = _part_plan(setting, 56, 143, context=False)
    whole = setting["plan"].at(slice(56, 143))
    diff = _differences(alone, whole)
    assert any("LeftFoot" in d for d in diff), diff
    moved = max(
        float(np.linalg.norm(np.asarray(a[0]["LeftFoot"]) - np.asarray(b[0]["LeftFoot"])))
        for a, b in zip(alone.frame_targets, whole.frame_targets, strict=True)
    )
    assert moved > 0.03


def test_the_result_of_a_part_has_its_frames(setting):
    s = setting
    res = manipret.retarget(s["motion"], s["office"], s["drafting"], frames=(150, 151),
                            correspondence=s["corr"])  # fmt: skip
    assert len(res.motion) == 1 and res.labels.shape == (1,) and res.report.n_frames == 1
    assert res.source_positions.shape == (1, len(s["motion"].skeleton), 3)


@pytest.mark.parametrize(
    "frames, match",
    [((5, 3), r"\(5, 3\) is not a range"), ((0, 201), "200 frames"), ((-1, 4), "not a range"),
     ("ab", "expected \\(start, end\\) integers"), ((1.5, 3), "integers"),
     ((1, 2, 3), "integers"), ((True, 3), "integers")],
)  # fmt: skip
def test_bad_frames_are_input_errors_naming_the_argument(setting, frames, match):
    s = setting
    with pytest.raises(InputError, match="retarget: frames: .*" + match):
        manipret.retarget(s["motion"], s["office"], s["drafting"], frames=frames)
