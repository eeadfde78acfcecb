"""Synthetic interaction data: the 12 types, seeded, solved by the IK core."""

import manipret
import numpy as np
import pytest
from manipret.synth.poses import (
    INTERACTION_TYPES,
    participants,
    synthesize_clip,
    synthesize_poses,
    synthetic_workplace,
)


@pytest.fixture(scope="module")
def data():
    wps = [synthetic_workplace(0.72, 0.0, "chair"), synthetic_workplace(1.05, 20.0, "none")]
    return synthesize_poses(list(INTERACTION_TYPES), wps, participants(10, seed=0)[::4], 3, seed=5)


def test_every_type_labelled_and_solved(data):
    assert set(data.kind) == set(INTERACTION_TYPES)
    assert (data.label == np.array([INTERACTION_TYPES[k] for k in data.kind])).all()
    # Hard targets (pelvis, feet, hands, elbows) are met: synthetic but physically consistent.
    assert np.percentile(data.residual, 90) < 0.02
    assert np.median(data.residual) < 1e-3


def test_hands_rest_on_the_desk_when_working(data):
    sk = data.skeletons[0]
    for wi, wp in enumerate(data.workplaces):
        m = (data.workplace == wi) & (data.participant == 0)
        hands = data.positions[m][:, [sk.role("left_hand"), sk.role("right_hand")]]
        d = wp.scene.closest_points(hands.reshape(-1, 3)).distance.reshape(-1, 2)
        typing = data.kind[m] == "typing"
        stretching = data.kind[m] == "stretching"
        assert d[typing].max() < 0.09
        assert d[stretching].min() > 0.2


def test_same_seed_same_data():
    wp = synthetic_workplace(0.7)
    people = participants(2, seed=3)
    a = synthesize_poses(["writing", "phone_call"], [wp], people, 2, seed=11)
    b = synthesize_poses(["writing", "phone_call"], [wp], people, 2, seed=11)
    c = synthesize_poses(["writing", "phone_call"], [wp], people, 2, seed=12)
    np.testing.assert_array_equal(a.rotations, b.rotations)
    assert not np.allclose(a.rotations, c.rotations)


def test_participants_differ():
    people = participants(10, seed=0)
    heights = [p.height for p in people]
    assert heights[0] == pytest.approx(1.52) and heights[-1] == pytest.approx(1.92)
    thighs = {
        round(float(np.linalg.norm(p.skeleton.offsets[p.skeleton.role("left_shin")])), 4)
        for p in people
    }
    assert len(thighs) == 10


def test_clip_is_smooth_and_labelled():
    wp = synthetic_workplace(0.72)
    m, kinds = synthesize_clip(["leaning_back", "typing"], wp, frames=60, fps=30.0, seed=1)
    assert (
        len(m) == 60
        and list(kinds[:30]) == ["leaning_back"] * 30
        and list(kinds[30:]) == ["typing"] * 30
    )
    pos = m.positions()
    speed = np.linalg.norm(np.diff(pos, axis=0), axis=-1).max() * m.fps
    assert speed < 3.0  # m/s: no joint jumps between frames
    # The pelvis stays on the seat for the whole clip.
    assert np.ptp(m.root_positions, axis=0).max() < 1e-3


def test_unknown_type_is_an_error():
    with pytest.raises(manipret.InputError, match="unknown interaction type"):
        synthesize_poses(["juggling"], [synthetic_workplace()], participants(1), 1)
