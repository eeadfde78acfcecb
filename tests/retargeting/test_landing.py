"""A stance foot is planted from the frame before its first stance frame on
(retargeting.legs.approach_landings): the step into a landing is a planted foot's step."""

import manipret
import numpy as np
from manipret.body.points import foot_contacts, foot_tracks
from manipret.report import evaluation as ev
from manipret.retargeting.legs import approach_landings


def test_the_frame_before_a_landing_is_held_at_the_pins_raised_by_the_source_drop():
    sk = manipret.Skeleton.default(1.75)
    moved = np.zeros((3, len(sk), 3), dtype=np.float32)
    moved[:, sk.role("left_foot")] = [[0.0, 0.12, 0.0], [0.0, 0.10, 0.013], [0.0, 0.10, 0.013]]
    moved[:, sk.role("left_toe")] = [[0.0, 0.07, 0.15], [0.0, 0.05, 0.16], [0.0, 0.05, 0.16]]
    pins = {"left_foot": np.array([0.1, 0.1, 0.0]), "left_toe": np.array([0.1, 0.05, 0.15])}
    ft = [({}, {}), (dict(pins), {"left_foot": 0, "left_toe": 0}), ({}, {})]
    stance = np.array([[False, False], [True, False], [False, False]])
    approach_landings(sk, ft, stance, moved)
    t, p = ft[0]
    assert p == {"left_foot": 0, "left_toe": 0}
    assert np.allclose(t["left_foot"], [0.1, 0.12, 0.0])  # still horizontally, 2 cm higher
    foot = np.linalg.norm(t["left_toe"] - t["left_foot"])
    assert np.isclose(foot, np.linalg.norm(pins["left_toe"] - pins["left_foot"]))
    assert np.hypot(*(t["left_toe"] - pins["left_toe"])[[0, 2]]) < 0.005
    assert ft[2] == ({}, {})  # a lift-off is no landing
    floor = ({"left_foot": np.array([0.0, 0.1, 0.0])}, {"left_foot": 0})
    ft = [floor, (dict(pins), {"left_foot": 0, "left_toe": 0}), ({}, {})]
    approach_landings(sk, ft, stance, moved)
    assert ft[0] is floor and list(floor[0]) == ["left_foot"]  # a floor contact holds it


def test_synth_reading_left_foot_lands_without_sliding():
    # Before, its left toe (one stance frame, 67) stepped 15 mm into its pin: the frame
    # before had no target (the source's own step there: 13 mm).
    case = next(c for c in ev.default_cases() if c.name == "synth_reading")
    motion, source, _ = ev._load_case(case, None, None)
    sk = motion.skeleton
    src = sk.forward(motion.rotations, motion.root_positions)
    stance = foot_contacts(src, sk, source.floor, motion.fps)
    m = ev.run_case(case, keep_result=True).result.motion
    _, slide = foot_tracks(m.skeleton, m.skeleton.forward(m.rotations, m.root_positions), None)
    land = np.flatnonzero(stance[1:, 0] & ~stance[:-1, 0]) + 1
    assert land.size
    assert slide[land, 0].max() < 0.3 / m.fps
