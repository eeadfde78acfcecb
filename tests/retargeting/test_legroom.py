"""Leg room: stance pins moved where the legs fit (retargeting.legroom), on hand-built legs
and boxes whose answer is known."""

import manipret
import numpy as np
import pytest
import trimesh
from manipret.retargeting import legroom
from manipret.scene.scene import Part, Scene

FORWARD = np.array([0.0, 0.0, 1.0])


@pytest.fixture(scope="module")
def sk():
    return manipret.Skeleton.default(1.75)


def box(lo, hi, role):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    m = trimesh.creation.box(extents=hi - lo)
    m.apply_translation((lo + hi) / 2)
    return Scene([Part("base" if role == "support" else "shelf", role, m)], floor=0.0)


def standing(sk, frames=5):
    rot = sk.rest_rotations(frames).astype(np.float32)
    root = np.tile([0.0, 1.0, 0.0], (frames, 1)).astype(np.float32)
    return rot, root


def shin_box(sk, pos, role, behind):
    """A box around the lower left shin, reaching 3 cm into it from behind (or in front)."""
    shin = pos[0, sk.role("left_shin")]
    ankle = pos[0, sk.role("left_foot")]
    x, z = shin[0], shin[2]
    lo_y, hi_y = ankle[1] + 0.08, (ankle[1] + shin[1]) / 2
    if behind:
        return box([x - 0.1, lo_y, z - 0.3], [x + 0.1, hi_y, z + 0.03], role)
    return box([x - 0.1, lo_y, z - 0.03], [x + 0.1, hi_y, z + 0.3], role)


def leg_depth(sk, pos, scene, side=0):
    par, chi, t, rad, _ = legroom._leg_samples(sk, side, 0.02)
    pts = pos[:, par] + (pos[:, chi] - pos[:, par]) * t[None, :, None]
    sd, _ = legroom.trusted_signed_distance(scene, pts.reshape(-1, 3))
    return float(np.max(np.tile(rad, len(pos)) - sd))


def test_a_leg_in_a_seat_base_moves_forward_and_one_in_the_knee_space_back(sk):
    rot, root = standing(sk)
    pos = sk.forward(rot, root).astype(np.float64)
    run = legroom.StanceRun(0, np.arange(len(pos)), ("LeftFoot",))
    for role, behind, sign in (("support", True, 1.0), ("task", False, -1.0)):
        scene = shin_box(sk, pos, role, behind)
        assert leg_depth(sk, pos, scene) > 0.02
        (s,) = legroom.pin_shifts(sk, pos, [run], scene, FORWARD, 0.04)
        assert s is not None, role
        assert s[1] == 0.0 and abs(s[0]) < 1e-9
        assert np.sign(s[2]) == sign
        # The whole leg moved by the shift clears the box (the lower leg moves with the foot).
        assert leg_depth(sk, pos + s, scene) <= 1e-3


def test_a_leg_that_clears_the_furniture_keeps_its_pin(sk):
    rot, root = standing(sk)
    pos = sk.forward(rot, root).astype(np.float64)
    run = legroom.StanceRun(0, np.arange(len(pos)), ("LeftFoot",))
    scene = box([1.0, 0.0, 1.0], [1.5, 0.5, 1.5], "support")
    assert legroom.pin_shifts(sk, pos, [run], scene, FORWARD, 0.04) == [None]


def test_a_planted_foot_never_slides_for_its_shift():
    ankle = np.zeros((10, 3))
    ankle[6:, 2] = np.linspace(0.15, 0.6, 4)  # planted on 0-5, then steps forward
    w = np.array([0.0] * 3 + [1.0] * 7)
    out = legroom._no_added_slide(w, ankle, 0.1)
    assert np.all(out <= w)
    assert np.all(out[:6] == 0.0)  # planted: the scale cannot grow while the foot stays
    assert out[-1] == pytest.approx(1.0)
    steps = np.abs(np.diff(out)) * 0.1
    own = np.linalg.norm(np.diff(ankle, axis=0), axis=1)
    assert np.all(steps <= legroom.SLIDE_SHARE * own + 1e-12)


def test_runs_are_the_frames_whose_ankle_is_held_hard(sk):
    a, b = np.zeros(3), np.ones(3)
    ft = [({"LeftFoot": a}, {"LeftFoot": 0})] * 3 + [({}, {})] * 2 + [({"LeftFoot": b}, {})] * 2
    hard = [frozenset({"LeftFoot"})] * 3 + [frozenset()] * 2 + [frozenset({"LeftFoot"})] * 2
    runs = legroom.stance_runs(sk, ft, hard)
    assert [(r.side, list(r.frames), r.free) for r in runs if r.side == 0] == [
        (0, [0, 1, 2], False),
        (0, [3, 4], True),
        (0, [5, 6], False),
    ]


def test_a_new_solve_is_kept_only_when_it_overlaps_less(sk):
    rot, root = standing(sk)
    pos = sk.forward(rot, root)
    scene = shin_box(sk, pos.astype(np.float64), "support", True)
    # Pins 15 cm above the straight leg's ankle: within the leg's reach of the hip (a pin
    # that a shift would put out of reach is not moved).
    lift = np.array([0.0, 0.15, 0.0])
    ankle = pos[:, sk.role("left_foot")].astype(np.float64) + lift
    toe = pos[:, sk.role("left_toe")].astype(np.float64) + lift
    ft = [({"LeftFoot": ankle[f], "LeftToeBase": toe[f]}, {"LeftFoot": 0}) for f in range(len(pos))]
    hard = [frozenset({"LeftFoot", "LeftToeBase"})] * len(pos)
    seen = []

    def follows_the_pin(trial, held):  # a solve that moves the body with the left ankle's pin
        seen.append(trial)
        shift = np.asarray(trial[0][0]["LeftFoot"]) - ankle[0]
        return rot, (root + shift).astype(np.float32)

    out_rot, out_root = legroom.make_legroom(
        sk, ft, hard, follows_the_pin, (rot, root), scene, FORWARD, 2, 0.04
    )
    assert seen and out_root[0, 2] > root[0, 2] + 0.02
    assert leg_depth(sk, sk.forward(out_rot, out_root).astype(np.float64), scene) <= 1e-3
    assert np.array_equal(ft[0][0]["LeftFoot"], ankle[0])  # the caller's targets untouched

    def worse(trial, held):  # a solve that ends deeper in the box
        return rot, (root - np.array([0.0, 0.0, 0.05])).astype(np.float32)

    kept = legroom.make_legroom(sk, ft, hard, worse, (rot, root), scene, FORWARD, 2, 0.04)
    assert np.array_equal(kept[1], root)

    def frees_but_pops(trial, held):  # frees the leg, but one frame jumps 30 cm
        out_root = follows_the_pin(trial, held)[1].copy()
        out_root[2, 0] += 0.3
        return rot, out_root

    kept = legroom.make_legroom(sk, ft, hard, frees_but_pops, (rot, root), scene, FORWARD, 2, 0.04)
    assert np.array_equal(kept[1], root)
