"""Seated pelvis targets on a tessellated seat (retargeting.contacts.steady_on_seat): offset
from the closest point along the nearest face's normal, a target 11 cm above a faceted seat
stepped in the seat's plane where the nearest face changed; the seated pelvis is a hard
target, so the output stepped with it."""

import manipret
import numpy as np
import pytest
import trimesh
from manipret.retargeting import contacts
from manipret.retargeting.options import RetargetOptions
from manipret.scene.scene import Part, Scene

from tests.retargeting.test_seat_level import stool

FRAMES = 40


@pytest.fixture(scope="module")
def sk():
    return manipret.Skeleton.default(1.75)


def faceted_seat(top=0.45, facets=8):
    """A seat 44 × 40 cm whose top is a dome of ``facets`` flat strips across x (each tilted
    a few degrees from the next), its crown at ``top`` m."""
    x = np.linspace(-0.22, 0.22, facets + 1)
    profile = [(-0.22, top - 0.05), (0.22, top - 0.05), *zip(x, top - 0.6 * x**2, strict=True)]
    pts = np.array([(a, b, z) for a, b in profile for z in (-0.2, 0.2)])
    return Scene([Part("seat", "support", trimesh.convex.convex_hull(pts))], floor=0.0)


def _sliding(sk, frames):
    """A source pelvis 11 cm above a flat stool sliding steadily 30 cm along x, and its
    transferred joints 5 cm higher: ``(src_pos, moved)``, ``(n, J, 3)`` each."""
    root = np.zeros((FRAMES, 3), np.float32)
    root[:, 0] = np.linspace(-0.15, 0.15, FRAMES)
    root[:, 1] = 0.51
    src_pos = sk.forward(sk.rest_rotations(FRAMES).astype(np.float32), root)[frames]
    return src_pos, src_pos.astype(np.float64) + np.array([0.0, 0.05, 0.0])


def test_a_pelvis_sliding_over_a_faceted_seat_has_a_steady_target(sk):
    """Its target's in-plane path is as steady as the source's inside the seated run (second
    difference under 0.5 mm a frame; 13 mm where the nearest face changed, before), still
    11 cm from the seat. Its 4 end frames lag (a one-sided average: 1.2 cm at 7.7 mm a frame)."""
    frames = np.arange(FRAMES)
    src_pos, moved = _sliding(sk, frames)
    target = faceted_seat()
    sc = contacts.source_contacts(
        sk, src_pos, moved, stool(), target, RetargetOptions(), frames, 30.0
    )
    k = sc.index("pelvis")
    assert sc.seated().all()
    p = sc.snapped[:, k]
    assert np.abs(np.diff(p[5:-5, [0, 2]], 2, axis=0)).max() < 5e-4
    assert p[-1, 0] == pytest.approx(0.15, abs=0.015)  # the lag at the run's end
    d = target.parts[0].closest_points(p.astype(np.float32)).distance
    assert np.allclose(d, 0.11, atol=3e-3)


def test_frames_far_apart_are_not_smoothed_together(sk):
    """Every 10th frame alone (the perch's probe frames of a long clip): each target is the
    one-frame answer, never averaged with frames 10 frames away."""
    every = np.arange(0, FRAMES, 10)
    src_pos, moved = _sliding(sk, every)
    target, opt = faceted_seat(), RetargetOptions()
    sc = contacts.source_contacts(sk, src_pos, moved, stool(), target, opt, every, 30.0)
    k = sc.index("pelvis")
    for i, f in enumerate(every):
        one = contacts.source_contacts(
            sk, src_pos[i : i + 1], moved[i : i + 1], stool(), target, opt, every[i : i + 1], 30.0
        )
        assert np.allclose(sc.snapped[i, k], one.snapped[0, k], atol=1e-6), f
