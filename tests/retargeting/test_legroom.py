"""Leg room: stance pins moved where the legs fit (retargeting.legroom), on hand-built legs
and boxes whose answer is known."""

import manipret
import numpy as np
import pytest
from manipret.retargeting import guards, legroom
from manipret.retargeting.options import RetargetOptions
from manipret.scene.scene import Part, Scene
from testkit import box_mesh

FORWARD = np.array([0.0, 0.0, 1.0])


@pytest.fixture(scope="module")
def sk():
    return manipret.Skeleton.default(1.75)


def box(lo, hi, role):
    return Scene(
        [Part("base" if role == "support" else "shelf", role, box_mesh(lo, hi))], floor=0.0
    )


def standing(sk, frames=5):
    rot = sk.rest_rotations(frames).astype(np.float32)
    root = np.tile([0.0, 1.0, 0.0], (frames, 1)).astype(np.float32)
    return rot, root


def shinbox_mesh(sk, pos, role, behind):
    """A box around the lower left shin, reaching 3 cm into it from behind (or in front)."""
    shin = pos[0, sk.role("left_shin")]
    ankle = pos[0, sk.role("left_foot")]
    x, z = shin[0], shin[2]
    lo_y, hi_y = ankle[1] + 0.08, (ankle[1] + shin[1]) / 2
    if behind:
        return box([x - 0.1, lo_y, z - 0.3], [x + 0.1, hi_y, z + 0.03], role)
    return box([x - 0.1, lo_y, z - 0.03], [x + 0.1, hi_y, z + 0.3], role)


def leg_depth(sk, pos, scene, side=0):
    """Deepest overlap (m) of the leg's searched samples over the frames of ``pos``."""
    joints = pos[:, legroom._leg_joints(sk, side)].astype(np.float64)
    samples = legroom._leg_samples(sk, side, 0.02)
    return float(legroom._moved_overlap(scene, joints, samples, [(np.zeros(3), 0.0)]).max())


def moved_depth(sk, pos, scene, move, side=0):
    """Deepest overlap (m) of the leg moved by ``move`` (its shift, each frame's swivel)."""
    joints = pos[:, legroom._leg_joints(sk, side)].astype(np.float64)
    samples = legroom._leg_samples(sk, side, 0.02)
    depth = [
        legroom._moved_overlap(scene, joints[f : f + 1], samples, [(move.shift, w)])[0, 0]
        for f, w in enumerate(move.swivel)
    ]
    return float(max(depth))


def test_knee_positions_keep_the_bones_and_turn_about_the_hip_ankle_axis():
    hip = np.array([[0.0, 0.5, 0.0]])
    knee = np.array([[0.0, 0.5, 0.4]])
    ankle = np.array([[0.0, 0.0, 0.4]])
    same = legroom.knee_positions(hip, knee, ankle, ankle, 0.0)
    assert np.allclose(same, knee)
    for shift, swivel in ((np.array([0.0, 0.0, -0.15]), 0.0), (np.zeros(3), np.pi / 2)):
        k = legroom.knee_positions(hip, knee, ankle, ankle + shift, swivel)
        assert np.linalg.norm(k - hip) == pytest.approx(0.4)
        assert np.linalg.norm(ankle + shift - k) == pytest.approx(0.5)
    # A quarter turn about the hip-ankle axis: the knee leaves the leg's plane (x = 0) sideways
    # by its distance from the axis.
    k = legroom.knee_positions(hip, knee, ankle, ankle, np.pi / 2)
    axis = (ankle - hip)[0] / np.linalg.norm(ankle - hip)
    off = (knee - hip)[0] - np.dot((knee - hip)[0], axis) * axis
    assert abs(k[0, 0]) == pytest.approx(np.linalg.norm(off))


def bent_leg(sk, frames=5):
    """A seated left leg: the hip joint 45 cm up, the knee ahead and 9 cm to the left (the leg
    splayed), the foot on the floor 8 cm back in, 6 cm back toward the body."""
    rot, root = standing(sk, frames)
    pos = sk.forward(rot, root).astype(np.float64)
    hip_i, knee_i, ankle_i, toe_i = legroom._leg_joints(sk, 0)
    lengths = sk.bone_lengths()
    l1, l2 = float(lengths[knee_i]), float(lengths[ankle_i])
    hip = np.array([0.1, 0.55, 0.0])
    knee = hip + np.array([0.09, 0.0, np.sqrt(l1**2 - 0.09**2)])
    ankle = knee + np.array([-0.08, -np.sqrt(l2**2 - 0.08**2 - 0.06**2), -0.06])
    toe = ankle + (pos[0, toe_i] - pos[0, ankle_i])
    for i, p in zip((hip_i, knee_i, ankle_i, toe_i), (hip, knee, ankle, toe), strict=True):
        pos[:, i] = p
    return pos


def test_a_knee_outside_a_side_panel_with_the_foot_inside_is_turned_in(sk):
    """A pedestal's side panel between the splayed knee and the foot (eval: synth_phone_call,
    a knee past the pedestal desk's panel): the shin crosses the board, which the collision
    term pushes half out each way; moving the foot along the forward axis cannot free it (the
    knee stays past the board), turning the knee in over the foot does."""
    pos = bent_leg(sk)
    knee = pos[0, sk.role("left_shin")]
    x = knee[0] - 0.04  # the board's outer face, 4 cm inside the knee joint
    scene = box([x - 0.02, 0.12, knee[2] - 0.45], [x, 0.5, knee[2] + 0.2], "task")
    run = legroom.StanceRun(0, np.arange(len(pos)), ("LeftFoot", "LeftToeBase"))
    assert leg_depth(sk, pos, scene) > 0.02
    (m,) = legroom.leg_moves(sk, pos, [run], scene, FORWARD, 0.04)
    assert m is not None
    assert np.all(m.swivel != 0.0)
    assert moved_depth(sk, pos, scene, m) <= 0.005
    # Foot shifts along the forward axis alone (the search before knee swivels) leave the
    # shin in the board.
    best = min(
        moved_depth(sk, pos, scene, legroom.LegMove(s * FORWARD, np.zeros(len(pos))))
        for s in np.arange(-0.3, 0.31, 0.03)
    )
    assert best > 0.02


def test_a_leg_in_a_seat_base_moves_forward_and_one_in_the_knee_space_back(sk):
    rot, root = standing(sk)
    pos = sk.forward(rot, root).astype(np.float64)
    run = legroom.StanceRun(0, np.arange(len(pos)), ("LeftFoot",))
    for role, behind, sign in (("support", True, 1.0), ("task", False, -1.0)):
        scene = shinbox_mesh(sk, pos, role, behind)
        assert leg_depth(sk, pos, scene) > 0.02
        (m,) = legroom.leg_moves(sk, pos, [run], scene, FORWARD, 0.04)
        assert m is not None, role
        assert m.shift[1] == 0.0
        assert np.sign(m.shift[2]) == sign
        # The leg as the move makes it (hip kept, knee by two-bone IK) clears the box.
        assert moved_depth(sk, pos, scene, m) <= 1e-3
        # The first search (the lower leg moving with the foot by its lever) agrees.
        (s,) = legroom.pin_shifts(sk, pos, [run], scene, FORWARD, 0.04)
        assert s is not None and s[1] == 0.0 and np.sign(s[2]) == sign
        assert leg_depth(sk, pos + s, scene) <= 1e-3


def test_a_leg_that_clears_the_furniture_keeps_its_pin(sk):
    rot, root = standing(sk)
    pos = sk.forward(rot, root).astype(np.float64)
    run = legroom.StanceRun(0, np.arange(len(pos)), ("LeftFoot",))
    scene = box([1.0, 0.0, 1.0], [1.5, 0.5, 1.5], "support")
    assert legroom.leg_moves(sk, pos, [run], scene, FORWARD, 0.04) == [None]


def test_swivels_change_by_one_step_per_frame():
    cost = np.ones((5, 20))
    cost[0, :8] = 0.0  # the first frames want the lowest swivel, the last the highest
    cost[4, 8:] = 0.0
    path = legroom._swivel_path(cost)
    assert np.all(np.abs(np.diff(path)) <= 1)
    assert path[0] == 0 and path[-1] == 4
    assert np.all(path[:5] == 0) and np.all(path[-5:] == 4)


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


def lifted_pins(sk):
    """The standing pose, the shin box in front of its left leg and the left foot's hard pins
    15 cm above the straight leg's ankle (within the leg's reach of the hip: a pin that a
    shift would put out of reach is not moved): (rot, root, scene, ankle (F, 3), frame
    targets, hard)."""
    rot, root = standing(sk)
    pos = sk.forward(rot, root)
    scene = shinbox_mesh(sk, pos.astype(np.float64), "support", True)
    lift = np.array([0.0, 0.15, 0.0])
    ankle = pos[:, sk.role("left_foot")].astype(np.float64) + lift
    toe = pos[:, sk.role("left_toe")].astype(np.float64) + lift
    ft = [({"LeftFoot": ankle[f], "LeftToeBase": toe[f]}, {"LeftFoot": 0}) for f in range(len(pos))]
    hard = [frozenset({"LeftFoot", "LeftToeBase"})] * len(pos)
    return rot, root, scene, ankle, ft, hard


def test_a_new_solve_is_kept_only_when_it_overlaps_less(sk):
    rot, root, scene, ankle, ft, hard = lifted_pins(sk)
    seen = []

    def follows_the_pin(trial, held):  # a solve that moves the body with the left ankle's pin
        seen.append(trial)
        shift = np.asarray(trial[0][0]["LeftFoot"]) - ankle[0]
        return rot, (root + shift).astype(np.float32)

    still = guards.largest_jump(sk.forward(rot, root))  # the source: no jump at all
    out_rot, out_root = legroom.make_legroom(
        sk, ft, hard, follows_the_pin, (rot, root), scene, FORWARD, 2, 0.04, still
    )
    assert seen and out_root[0, 2] > root[0, 2] + 0.02
    assert leg_depth(sk, sk.forward(out_rot, out_root).astype(np.float64), scene) <= 1e-3
    assert np.array_equal(ft[0][0]["LeftFoot"], ankle[0])  # the caller's targets untouched

    def worse(trial, held):  # a solve that ends deeper in the box
        return rot, (root - np.array([0.0, 0.0, 0.05])).astype(np.float32)

    kept = legroom.make_legroom(sk, ft, hard, worse, (rot, root), scene, FORWARD, 2, 0.04, still)
    assert np.array_equal(kept[1], root)

    def frees_but_pops(trial, held):  # frees the leg, but one frame jumps 30 cm
        out_root = follows_the_pin(trial, held)[1].copy()
        out_root[2, 0] += 0.3
        return rot, out_root

    kept = legroom.make_legroom(
        sk, ft, hard, frees_but_pops, (rot, root), scene, FORWARD, 2, 0.04, still
    )
    assert np.array_equal(kept[1], root)


def test_a_new_solve_that_jerks_or_goes_deeper_is_not_kept():
    frames = 30
    f = np.arange(frames)[:, None, None]
    first = np.zeros((frames, 3, 3)) + 0.05 * np.sin(0.3 * f)  # smooth motion
    shaky = first + 0.0005 * (-1.0) ** f  # as far per frame, much more jerk
    assert guards.largest_jump(shaky) <= guards.POP_GROWTH * guards.largest_jump(first)
    old = np.full((frames, 2), 0.01)
    less = np.zeros((frames, 2))
    assert legroom._better((less, first), (old, first), first)
    assert not legroom._better((less, shaky), (old, first), first)
    deeper = less.copy()
    deeper[3, 0] = 0.01 + 2 * guards.DEPTH_SLACK  # less in sum, deeper on one frame
    assert not legroom._better((deeper, first), (old, first), first)
    # The first search's pin shifts are judged as before knee swivels: overlap and pop only.
    assert legroom._better((less, shaky), (old, first), first, guarded=False)


def test_a_jump_within_the_sources_own_largest_is_not_a_pop():
    """A kept solve whose largest jump fell does not bar the next one's, when that stays within
    the source's own largest jump (75_17 -> club armchair with steady seat targets: the kept
    solve's 62 mm barred 82-85 mm against the source's 92; leg room stopped, 30 frames with a
    bone through). Beyond the source's, the growth is still limited."""
    frames = 30
    f = np.arange(frames)[:, None, None]
    calm = np.zeros((frames, 3, 3))
    calm[..., 0] = 0.01 * f[..., 0]  # 10 mm a frame along x
    popping = calm.copy()
    popping[15:, :, 0] += 0.01  # one frame jumps 20 mm: twice the kept one's
    old, less = np.full((frames, 2), 0.01), np.zeros((frames, 2))
    # Unguarded (pin shifts): against the kept solve; guarded (knee moves): against the first
    # solve, here one as jerky as the pop (so that only the pop decides) and jumping 18 mm.
    first = calm.copy()
    first[..., 0] += 0.004 * (-1.0) ** f[..., 0]
    for guarded, ref in ((False, calm), (True, first)):
        assert not legroom._better((less, popping), (old, ref), ref, guarded)
        assert legroom._better((less, popping), (old, ref), ref, guarded, 0.025)
        assert not legroom._better((less, popping), (old, ref), ref, guarded, 0.015)


def test_a_solve_that_follows_part_of_each_shift_is_searched_until_the_leg_is_free(sk):
    """A solve follows a pin's shift only in part (the whole-motion solve balances the pins
    against everything else); each pass frees the leg further, and the default passes carry
    the search through (synth_phone_call: 46 frames with a bone through after 2 passes, 16
    after 4; here 7 mm deep after 2 passes)."""
    rot, root, scene, ankle, ft, hard = lifted_pins(sk)

    def follows_part(trial, held):
        shift = np.asarray(trial[0][0]["LeftFoot"]) - ankle[0]
        return rot, (root + 0.35 * shift).astype(np.float32)

    passes, still = RetargetOptions().legroom_passes, guards.largest_jump(sk.forward(rot, root))
    out = legroom.make_legroom(
        sk, ft, hard, follows_part, (rot, root), scene, FORWARD, passes, 0.04, still
    )
    assert leg_depth(sk, sk.forward(*out).astype(np.float64), scene) <= 1e-3


def test_a_move_that_leaves_the_targets_as_they_are_is_not_solved(sk, monkeypatch):
    """A knee swivel with no shift on a run whose knee already has its target moves no
    target: its solve would be the kept one (never better than itself), so none is run."""
    rot, root, scene, ankle, ft, hard = lifted_pins(sk)
    name = sk.roles["left_shin"]
    knee = sk.forward(rot, root)[:, sk.index(name)].astype(np.float64)
    ft = [({**t, name: knee[f]}, {**p, name: 1}) for f, (t, p) in enumerate(ft)]

    def swivel_only(sk_, pos, runs, *args, **kw):
        return [
            None if r.free or r.side else legroom.LegMove(np.zeros(3), np.full(len(r.frames), 0.2))
            for r in runs
        ]

    monkeypatch.setattr(legroom, "pin_shifts", lambda sk_, pos, runs, *a: [None] * len(runs))
    monkeypatch.setattr(legroom, "leg_moves", swivel_only)
    calls = []

    def solve(trial, held):
        calls.append(trial)
        return rot, root

    still = guards.largest_jump(sk.forward(rot, root))  # the source: no jump at all
    out = legroom.make_legroom(sk, ft, hard, solve, (rot, root), scene, FORWARD, 2, 0.04, still)
    assert calls == []
    assert np.array_equal(out[0], rot) and np.array_equal(out[1], root)
    assert guards.same_targets((ft, hard), ([(dict(t), dict(p)) for t, p in ft], list(hard)))
    moved = [({**t, name: knee[f] + 0.01}, p) for f, (t, p) in enumerate(ft)]
    assert not guards.same_targets((moved, hard), (ft, hard))
