"""The retargeting solve's last step on a hand-built case with a known answer: reachable
hard targets end exact, and a hard target out of reach (a pelvis held 12 cm above where the
planted feet let it go) does not make the per-frame projection shake the motion, nor take the
planted feet's exactness with it."""

import manipret
import numpy as np
import pytest
from manipret.ik.motion import hold_hard_targets
from manipret.ik.motion import solve_motion as solve_whole_motion
from manipret.ik.solve import IkOptions
from manipret.report.kinematics import jerk
from manipret.retargeting.options import RetargetOptions
from manipret.retargeting.solve import solve_motion
from manipret.scene.scene import Scene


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
