"""Seated thighs on a seat higher than the source's (issue 10): a seated foot that lands on
the floor within the legs' reach, but whose thigh would then slope down through the seat's
front rim, hangs where the seated reference pose has it (retargeting.feet), measured with the
metric's own capsules on two eval cases whose figures on main are known."""

import numpy as np
import pytest
from manipret.body.capsules import capsule_samples
from manipret.report import evaluation as ev
from manipret.report.volume import _depths, capsule_penetration
from manipret.retargeting.pipeline import retarget
from manipret.scene.scene import Scene


def _case(name: str):
    case = next(c for c in ev.default_cases() if c.name == name)
    loaded = ev._load_case(case, None, None)
    assert not isinstance(loaded, str), loaded
    return loaded


def _thigh_depth(sk, positions, target: Scene) -> float:
    """Deepest overlap (m) of the thigh capsules (the metric's samples) with the target's
    seat part alone."""
    seat = Scene([p for p in target.parts if p.name == "seat"], floor=None, name="seat")
    cs = capsule_samples(sk)
    depth, _ = _depths(cs, cs.points(np.asarray(positions)), seat, False)
    thighs = {sk.role(r) for r in ("left_thigh", "right_thigh")}
    cols = [i for i, (a, _) in enumerate(cs.bones) if a in thighs]
    return float(max(depth[:, np.isin(cs.bone, cols)].max(), 0.0))


def test_thighs_on_a_swivel_stool_no_longer_slope_through_its_front_rim():
    """synth_handling (office chair → technical table's swivel stool, 12 cm higher): on main
    both feet stay pinned on the floor and the thighs overlap the stool's front rim by
    4.4 cm on every frame; now the feet hang as the source's legs are under the seated
    pelvis and the thighs overlap it by about 2 cm (the left foot lands within reach on
    frames whose thigh clears, the IK's tilted pelvis lowers the hips)."""
    motion, source, target = _case("synth_handling")
    res = retarget(motion, source, target)
    depth = _thigh_depth(motion.skeleton, res.motion.positions(), target)
    assert depth < 0.03, f"thighs {depth * 100:.2f} cm into the stool (4.4 cm on main)"
    feet = [c for c in res.contacts if c.joint.endswith("_foot")]
    assert any(c.status == "sacrificed" for c in feet)
    # The kept contacts hold (the seat carries the body).
    kept = [c.error for c in res.contacts if c.status == "kept" and c.kind == "support"]
    assert max(kept) <= 0.01


def test_a_thigh_pressing_into_a_cushion_lets_its_foot_hang():
    """synth_eating (office chair → round table's tulip armchair): on main the left thigh
    pressed 1.2 mm into the cushion on one frame (1.1 % of frames over the 1 mm tolerance);
    now no capsule of the body overlaps the furniture by more than 1 mm on any frame."""
    motion, source, target = _case("synth_eating")
    res = retarget(motion, source, target)
    pen = capsule_penetration(motion.skeleton, res.motion.positions(), target)
    assert pen.frames == 0, (pen.max_depth, pen.worst_bone, pen.worst_frame)
    assert res.report.summary()["contact_error_support_max"] <= 0.01


@pytest.mark.parametrize("name", ["synth_stretching"])
def test_a_hanging_foot_would_go_into_the_table_so_the_foot_stays(name):
    """synth_stretching (piano bench in front of a round table): the source's stretched legs
    put a hanging foot into the table's base (toe 1.75 cm deep, the toe joint turned by
    0.6 rad); the foot stays pinned on the floor and both contacts are kept."""
    motion, source, target = _case(name)
    res = retarget(motion, source, target)
    feet = [c for c in res.contacts if c.joint.endswith("_foot")]
    assert feet and all(c.status == "kept" for c in feet)
    assert res.report.summary()["unrotated_max_angle"] <= 1e-3
