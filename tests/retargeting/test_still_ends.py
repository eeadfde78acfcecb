"""Still end joints (retargeting.solve.still_ends): joints whose rotation moves only end sites
(hands, toes) and that the input never rotates are held by the whole-motion solve, so the
rig-invariant goal holds; on main the generated reference turned synth_handling's hands by
0.48 rad and the solve turned synth_typing's toes by 0.66 rad and synth_writing's by 0.044
rad. synth_writing keeps its forearm out of the table with them held: the arm pass's pop guard
counts the source's own largest jump (its second solve jumps 86 mm, the first 72 mm, the
source 84 mm)."""

import manipret
import numpy as np
import pytest
from manipret.body.rotations import quat_from_axis_angle
from manipret.report import evaluation as ev
from manipret.retargeting import solve


@pytest.fixture(scope="module")
def sk():
    return manipret.Skeleton.default(1.75)


def still_motion(sk, frames=4):
    """``frames`` frames of the rest pose with the spine and the left hand bending over time."""
    rot = np.repeat(sk.rest_rotations(1), frames, axis=0).astype(np.float64)
    for f in range(frames):
        turn = quat_from_axis_angle(np.array([1.0, 0.0, 0.0]), 0.1 * f)
        rot[f, sk.index("Spine")] = turn
        rot[f, sk.index("LeftHand")] = turn
    return rot


def test_the_ends_the_input_never_rotates_are_held(sk):
    names = solve.still_ends(sk, still_motion(sk))
    # Every child of each is an end site; the rotated left hand and spine are not held.
    assert set(names) == {"Head", "RightHand", "LeftToeBase", "RightToeBase"}
    assert "LeftHand" not in names and "Spine" not in names


def test_joints_already_held_and_single_poses_are_left_out(sk):
    assert "Head" not in solve.still_ends(sk, still_motion(sk), ("Head",))
    assert solve.still_ends(sk, still_motion(sk, 1)) == ()


@pytest.mark.parametrize("name", ["synth_typing", "synth_handling", "synth_writing"])
def test_hands_and_toes_the_source_never_turns_stay_unturned(name):
    case = next(c for c in ev.default_cases() if c.name == name)
    r = ev.run_case(case)
    assert not r.error and not r.skipped
    assert r.goals["unrotated_joints"]["passed"], r.summary["unrotated_worst"]
    assert r.summary["crossing_frames"] == 0
    assert r.goals["kept_manipulation_contacts"]["passed"]
