"""The projection's change faded into its neighbours (retargeting.projection._fade): the whole-motion
solve misses a run's hard targets by millimetres and the projection snapped only the frames of
the run, a step at each edge (synth_eating: 70 % of the jerk on the 10 frames at hand runs'
edges); faded, the neighbours take part of the change, the run's targets stay exact."""

import manipret
import numpy as np
import pytest
from manipret.ik.motion import hold_hard_targets
from manipret.ik.solve import IkOptions
from manipret.retargeting.guards import mean_jerk
from manipret.retargeting.projection import REACH_TOLERANCE, _fade
from manipret.scene.scene import Part, Scene
from testkit import box_mesh


@pytest.fixture(scope="module")
def sk():
    return manipret.Skeleton.default(1.75)


def test_a_run_snapped_onto_its_targets_is_faded_in_and_stays_exact(sk):
    frames, run = 30, range(10, 20)
    rest = (
        sk.rest_rotations(frames),
        np.tile(np.array([[0.0, 1.0, 0.0]], np.float32), (frames, 1)),
    )
    hand = sk.names[sk.role("left_hand")]
    wrist = sk.forward(*rest)[:, sk.role("left_hand")].astype(np.float64)
    aim = wrist + np.array([0.0, 0.006, 0.004])  # the solve 7 mm short of the run's targets
    # The feet planted on every frame (as when seated), the hand held on the run only.
    feet = {sk.names[sk.role(r)]: sk.forward(*rest)[0, sk.role(r)].astype(np.float64)
            for r in ("left_foot", "right_foot")}  # fmt: skip
    targets = [{**feet, **({hand: aim[f]} if f in run else {})} for f in range(frames)]
    reach = [frozenset(t) for t in targets]
    ik = IkOptions()
    out = hold_hard_targets(sk, targets, reach, rest, ik)
    far = Scene([Part("table", "task", box_mesh([3.0, 0.0, 3.0], [4.0, 0.7, 4.0]))], floor=0.0)
    rot, root = _fade(sk, targets, reach, rest, out, ik, (), 30.0, far)
    before, after = sk.forward(*out), sk.forward(rot, root)
    assert mean_jerk(after) < 0.8 * mean_jerk(before)
    err = np.linalg.norm(after[list(run), sk.role("left_hand")] - aim[list(run)], axis=-1)
    assert err.max() <= REACH_TOLERANCE
    # The frames next to the run move part of the way (they stood still before).
    for f, inside in ((9, 10), (20, 19)):
        step = np.linalg.norm(after[f, sk.role("left_hand")] - wrist[f])
        assert 0.001 < step < np.linalg.norm(after[inside, sk.role("left_hand")] - wrist[f])
        assert np.linalg.norm(before[f, sk.role("left_hand")] - wrist[f]) < 1e-4
