"""The retargeting solve's last step on a hand-built case with a known answer: reachable
hard targets end exact, and a hard target out of reach (a pelvis held 12 cm above where the
planted feet let it go) does not make the per-frame projection shake the motion, nor take the
planted feet's exactness with it."""

import manipret
import numpy as np
import pytest
import trimesh
from manipret.ik.motion import hold_hard_targets
from manipret.ik.motion import solve_motion as solve_whole_motion
from manipret.ik.solve import IkOptions
from manipret.report.kinematics import jerk
from manipret.retargeting import projection as P
from manipret.retargeting.options import RetargetOptions
from manipret.retargeting.projection import PROJECTION_SLACK
from manipret.retargeting.solve import solve_motion
from manipret.scene.scene import Part, Scene


@pytest.fixture(scope="module")
def sk():
    return manipret.Skeleton.default(1.75)


def test_an_unreachable_hard_target_does_not_shake_the_reachable_ones_exact(sk):
    frames = 40
    rot = sk.rest_rotations(frames).astype(np.float32)
    root = np.tile([0.0, 1.0, 0.0], (frames, 1)).astype(np.float32)
    pos = sk.forward(rot, root)
    roles = ("pelvis", "right_hand", "left_foot", "right_foot")
    hips, hand, lf, rf = (sk.names[sk.role(r)] for r in roles)
    t = np.arange(frames) / 30.0
    wave = np.stack([np.cos(2 * t), np.sin(2 * t), 0 * t], axis=1)
    path = pos[0, sk.role("right_hand")] + np.array([0.0, 0.25, 0.2]) + 0.05 * wave
    # The pelvis held 12 cm up (out of reach: the legs are straight) and swaying 2 cm.
    sway = 0.02 * np.stack([np.sin(3 * t), 0 * t, 0 * t], axis=1)
    pelvis = pos[:, sk.role("pelvis")] + np.array([0.0, 0.12, 0.02]) + sway
    ft = [
        (
            {hand: path[f], hips: pelvis[f], lf: pos[f, sk.role("left_foot")],
             rf: pos[f, sk.role("right_foot")]},
            {hand: 0, hips: 0, lf: 0, rf: 0},
        )
        for f in range(frames)
    ]  # fmt: skip
    hard = [frozenset((hand, hips, lf, rf))] * frames
    refs = [(rot[f].copy(), root[f].copy()) for f in range(frames)]
    src, scene, opt = (rot, root), Scene([], floor=0.0), RetargetOptions()
    out = sk.forward(
        *solve_motion(sk, ft, refs, [{}] * frames, scene, opt, 30.0, hard=hard, dynamics=src)
    )
    # The hand can reach its circle on every frame: exact.
    assert np.linalg.norm(out[:, sk.role("right_hand")] - path, axis=1).max() < 1e-3
    # So can the planted feet, under the hand (the probe meets hands, then feet, then the
    # rest): the pelvis out of reach does not take their exactness with it.
    for foot in ("left_foot", "right_foot"):
        i = sk.role(foot)
        assert np.linalg.norm(out[:, i] - pos[:, i], axis=1).max() < 1e-3
    # The solve's last step before: every hard target projected per frame, reachable or not.
    targets, prios = [a for a, _ in ft], [b for _, b in ft]
    st = solve_whole_motion(sk, targets, prios, src, src, scene, 30.0, options=opt.motion,
                            hard=hard, dynamics=src)  # fmt: skip
    ik = IkOptions(posture_weight=opt.posture_weight)
    old = sk.forward(*hold_hard_targets(sk, targets, hard, st, ik))
    assert jerk(out, 30.0).mean() < 0.6 * jerk(old, 30.0).mean()  # 2.2 against 5.0 m/s³


def test_a_hard_contact_on_some_frames_is_met_without_a_step(sk):
    """A hand held hard 1 cm inside a board under it, on frames 12–23 only (a contact
    starting and ending mid-motion), the feet planted throughout: in the whole-motion solve
    the board's collision term holds the hand short of its target. The per-frame projection
    corrected those frames alone, a step at each end of the run; the smooth projection (a
    whole-motion solve toward the solved motion) meets the hand as exactly, with a fraction
    of the jerk."""
    frames = 36
    rot = sk.rest_rotations(frames).astype(np.float32)
    root = np.tile([0.0, 1.0, 0.0], (frames, 1)).astype(np.float32)
    pos = sk.forward(rot, root)
    hand, lf, rf = (sk.names[sk.role(r)] for r in ("right_hand", "left_foot", "right_foot"))
    hand_at = pos[0, sk.role("right_hand")]
    grip = hand_at - np.array([0.0, 0.04, 0.0])
    board = trimesh.creation.box(extents=(0.6, 0.05, 0.6))
    board.apply_translation(hand_at - np.array([0.0, 0.025 + 0.03, 0.0]))
    scene = Scene([Part("board", "task", board)], floor=0.0)
    run = range(12, 24)
    ft = []
    for f in range(frames):
        t = {lf: pos[f, sk.role("left_foot")], rf: pos[f, sk.role("right_foot")]}
        if f in run:
            t[hand] = grip
        ft.append((t, dict.fromkeys(t, 0)))
    hard = [frozenset(t) for t, _ in ft]
    refs = [(rot[f].copy(), root[f].copy()) for f in range(frames)]
    src, opt = (rot, root), RetargetOptions(smooth_projection=True)
    out = sk.forward(
        *solve_motion(sk, ft, refs, [{}] * frames, scene, opt, 30.0, hard=hard, dynamics=src)
    )
    miss = np.linalg.norm(out[list(run), sk.role("right_hand")] - grip, axis=1)
    # Within the per-frame fix's slack (it moves a missed target to within 1 mm, not onto it).
    assert miss.max() < PROJECTION_SLACK + 1e-4
    targets, prios = [a for a, _ in ft], [b for _, b in ft]
    st = solve_whole_motion(sk, targets, prios, src, src, scene, 30.0, options=opt.motion,
                            hard=hard, dynamics=src)  # fmt: skip
    first = sk.forward(*st)[list(run), sk.role("right_hand")]
    assert np.linalg.norm(first - grip, axis=1).max() > 3e-3  # the solve alone misses it
    ik = IkOptions(posture_weight=opt.posture_weight)
    old = sk.forward(*hold_hard_targets(sk, targets, hard, st, ik))
    assert jerk(out, 30.0).mean() < 0.5 * jerk(old, 30.0).mean()


def test_the_smooth_projection_holds_the_joints_without_a_target(sk):
    """A hand held hard 1 cm inside a board on every frame, the feet planted: the first
    whole-motion solve leaves the hand 12 mm short (the board's collision term); the smooth
    projection meets it, and its stay term holds the joints that have no target (the head,
    the other hand, the pelvis) where the first solve put them: 1.6 mm at most, 7.0 mm with
    only the reference pull of the first solve's weights (the eval's target-free arms swung
    by up to 29 cm that way)."""
    frames = 30
    rot = sk.rest_rotations(frames).astype(np.float32)
    root = np.tile([0.0, 1.0, 0.0], (frames, 1)).astype(np.float32)
    pos = sk.forward(rot, root)
    hand, lf, rf = (sk.names[sk.role(r)] for r in ("right_hand", "left_foot", "right_foot"))
    hand_at = pos[0, sk.role("right_hand")]
    board = trimesh.creation.box(extents=(0.6, 0.05, 0.6))
    board.apply_translation(hand_at - np.array([0.0, 0.025 + 0.03, 0.0]))
    scene = Scene([Part("board", "task", board)], floor=0.0)
    targets = [
        {hand: hand_at - np.array([0.0, 0.04, 0.0]), lf: pos[f, sk.role("left_foot")],
         rf: pos[f, sk.role("right_foot")]}
        for f in range(frames)
    ]  # fmt: skip
    prios = [dict.fromkeys(t, 0) for t in targets]
    hard = [frozenset(t) for t in targets]
    opt = RetargetOptions()
    st = solve_whole_motion(sk, targets, prios, (rot, root), (rot, root), scene, 30.0,
                            options=opt.motion, hard=hard, dynamics=(rot, root))  # fmt: skip
    out = P.smooth_projection(sk, targets, prios, hard, hard, st, scene, opt, 30.0, ())
    a, b = sk.forward(*st), sk.forward(*out)
    i = sk.role("right_hand")
    assert np.linalg.norm(a[:, i] - targets[0][hand], axis=1).max() > 0.01
    assert np.linalg.norm(b[:, i] - targets[0][hand], axis=1).max() < 1e-4
    free = [sk.role(r) for r in ("head", "left_hand", "pelvis")]
    assert np.linalg.norm(b[:, free] - a[:, free], axis=-1).max() < 3e-3


def test_a_reachable_targets_weight_ramps_up_from_the_edges_of_its_run():
    """The smooth projection's weight of a reachable target: PROJECTION_WEIGHT inside its
    run, RAMP_FROM on the run's first and last frame (geometric in between); the motion's
    own ends are no edge."""
    reach = [frozenset(s) for s in ("a", "a", "ab", "ab", "ab", "ab", "ab", "a", "", "a")]
    edge = P.run_edges(reach)
    assert [e.get("b") for e in edge] == [None, None, 1, 2, 3, 2, 1, None, None, None]
    assert [e["a"] for e in edge[:8]] == [8, 7, 6, 5, 4, 3, 2, 1] and edge[9]["a"] == 1
    assert P.run_edges([frozenset("a")] * 3)[1]["a"] == np.inf
    w = [P.ramp_weight(d) for d in (1, 2, 3, np.inf)]
    np.testing.assert_allclose(w, [P.RAMP_FROM, np.sqrt(P.RAMP_FROM * P.PROJECTION_WEIGHT),
                                   P.PROJECTION_WEIGHT, P.PROJECTION_WEIGHT])  # fmt: skip
