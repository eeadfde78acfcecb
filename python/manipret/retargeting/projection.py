"""The smooth projection of the space-time solve (``RetargetOptions(smooth_projection=True)``,
the default): the whole-motion solve's pose moved onto the hard targets each frame can reach
by a second whole-motion solve (:func:`smooth_projection`, with a stay term that holds the
joints without a target), then a per-frame IK that fixes only what that solve still misses
(:func:`fix_residuals`), each target to within a slack (:func:`slack_targets`)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from manipret.body.skeleton import Skeleton
from manipret.ik.motion import solve_motion as solve_whole_motion
from manipret.ik.motion import target_weights
from manipret.ik.solve import IkOptions, solve_ik
from manipret.retargeting.options import RetargetOptions
from manipret.scene.scene import Scene

__all__ = ["project_smoothly", "smooth_projection", "fix_residuals", "slack_targets",
           "run_edges", "ramp_weight"]  # fmt: skip


def project_smoothly(
    sk: Skeleton,
    targets: list[dict[str, NDArray]],
    prios: list[dict[str, int]],
    hard: list[frozenset[str]],
    reach: list[frozenset[str]],
    st: tuple[NDArray, NDArray],
    scene: Scene,
    opt: RetargetOptions,
    fps: float,
    keep: tuple[str, ...],
    ik: IkOptions,
) -> tuple[NDArray, NDArray]:
    """The solved motion ``st`` (rotations (F, J, 4), roots (F, 3)) onto the targets ``reach[f]``
    (per frame the joint names of ``hard[f]`` whose targets (m) the frame can reach): the second
    whole-motion solve (:func:`smooth_projection`), then the per-frame fix of the targets it
    still misses by more than :data:`PROJECTION_TOLERANCE` and at most :data:`PROJECTION_CAP`
    (:func:`fix_residuals`, to within :func:`slack_targets`). Returns ``(rotations, roots)``."""
    out = smooth_projection(sk, targets, prios, hard, reach, st, scene, opt, fps, keep)
    held = [
        {k: d for k, d in m.items() if d <= PROJECTION_CAP}
        for m in _misses(sk, targets, reach, out)
    ]
    rest = [
        frozenset(m) if any(d > PROJECTION_TOLERANCE for d in m.values()) else frozenset()
        for m in held
    ]
    return fix_residuals(sk, slack_targets(sk, targets, rest, out, run_edges(reach)), rest, out, ik)


#: The smooth projection (:func:`smooth_projection`): the weight (per metre) of the hard
#: targets the probe found reachable, 100× :data:`~manipret.ik.motion.HARD_WEIGHT` (inside
#: their runs; :func:`ramp_weight` at the runs' edges). Without the stay term
#: (:data:`STAY_WEIGHT`) it was the cause of the 10.7 cm hand step of
#: test_hands_glide_onto_the_task_plane seed 0: from the solved motion, the second solve
#: corrected the pelvis and feet by at most 9 mm but moved the arms, which have no target
#: there, by up to 29 cm (its posture pull, 0.3 per radian, is nothing against 1e5 per metre).
PROJECTION_WEIGHT = 1e5
#: After the smooth projection, the per-frame IK fixes what it still misses, but only the
#: targets missed by more than ``PROJECTION_TOLERANCE`` and at most ``PROJECTION_CAP`` (m):
#: a target the whole motion cannot meet smoothly by 2 cm (a planted toe 2.8 cm off on
#: synth_phone_call) made the IK swing the leg or the arm by up to 0.7 m in one frame.
PROJECTION_TOLERANCE = 5e-4
PROJECTION_CAP = 0.02


def _misses(sk: Skeleton, targets: list[dict[str, NDArray]], hard: list[frozenset[str]],
            motion: tuple[NDArray, NDArray]) -> list[dict[str, float]]:  # fmt: skip
    """Per frame ``{joint: distance (m) from its target}`` for the joints of ``hard[f]``."""
    pos = sk.forward(np.asarray(motion[0]), np.asarray(motion[1]))
    return [
        {k: float(np.linalg.norm(pos[f, sk.index(k)] - targets[f][k])) for k in h}
        for f, h in enumerate(hard)
    ]


def smooth_projection(
    sk: Skeleton,
    targets: list[dict[str, NDArray]],
    prios: list[dict[str, int]],
    hard: list[frozenset[str]],
    reach: list[frozenset[str]],
    st: tuple[NDArray, NDArray],
    scene: Scene,
    opt: RetargetOptions,
    fps: float,
    keep: tuple[str, ...],
) -> tuple[NDArray, NDArray]:
    """The solved motion ``st`` ``(rotations (F, J, 4), roots (F, 3))`` moved onto the hard
    targets each frame reaches (``reach``, from the probe) by a second whole-motion solve
    rather than by a per-frame IK: from ``st``, toward it (posture) and keeping its
    frame-to-frame changes (the temporal terms act on the offset from ``st``), with the first
    solve's options (at 10 iterations instead of 20, 75_17 → tilted table's largest joint
    jump was ×1.74 of the source instead of ×1.22). Its targets (:func:`_stay_targets`): the
    reached ones at :data:`PROJECTION_WEIGHT` (ramped at the edges of their runs), every other
    joint with a role held at its place in ``st`` at :data:`STAY_WEIGHT`; with
    ``STAY_WEIGHT`` 0, the targets of the first solve at their first weights (``prios`` and
    ``hard``), the reached ones raised. The correction is then smooth in time as the first
    solve's offset is: a per-frame projection that corrects a frame and not its neighbour is a
    step (the back of synth_eating met its backrest target on 5 frames, a 1.6 cm correction
    on each, and the IK moved the spine by 12° for 6 mm: jerk ×6 of the source after the
    whole-motion solve, ×22 after it). Returns ``(rotations (F, J, 4), roots (F, 3))``."""
    if STAY_WEIGHT <= 0:
        weights = target_weights(targets, prios, hard)
        tg = [dict(t) for t in targets]
        for f, r in enumerate(reach):
            for k in r:
                weights[f][k] = PROJECTION_WEIGHT
    else:
        tg, weights = _stay_targets(sk, targets, reach, st)
    return solve_whole_motion(sk, tg, prios, st, st, scene, fps, options=opt.motion, fixed=keep,
                              dynamics=st, weights=weights)  # fmt: skip


#: The smooth projection's stay term (per metre): every joint with a role that has no
#: reachable hard target on a frame is held at its place in the first solve's pose (a 1 mm
#: move costs as much as a 1 µm miss of a reached target, and the temporal terms, 1000 per
#: metre of lever, still shape the correction's rise and fall). On a hand pushed 12 mm into a
#: board, the head, the other hand and the pelvis moved 7.0 mm without it, 1.6 mm with it.
STAY_WEIGHT = 100.0
#: Frames over which a reachable target's weight in the smooth projection rises from
#: :data:`RAMP_FROM` (on the first and last frame of its run) to :data:`PROJECTION_WEIGHT`
#: (geometrically); 1: the full weight throughout. At full weight the correction is a step
#: where a run starts or ends (synth_phone_call's jerk after the second solve ×3.3 of the
#: source, ×2.4 with the ramp from 1e3; ×1.9 after the first solve). From 1e3 the edge frames
#: missed by 3–5 mm and the per-frame fix stepped there (test_a_hard_contact_on_some_frames:
#: jerk 78, 27 from 1e4, 54 with the per-frame projection alone).
PROJECTION_RAMP = 3
RAMP_FROM = 1e4


def ramp_weight(d: float) -> float:
    """Weight of a reachable target ``d`` frames (1 = the run's edge frame) from the nearest
    edge of its run: geometric from :data:`RAMP_FROM` to :data:`PROJECTION_WEIGHT` over
    :data:`PROJECTION_RAMP` frames."""
    if PROJECTION_RAMP <= 1 or d >= PROJECTION_RAMP:
        return PROJECTION_WEIGHT
    a = (d - 1) / (PROJECTION_RAMP - 1)
    return float(RAMP_FROM ** (1 - a) * PROJECTION_WEIGHT**a)


def run_edges(reach: list[frozenset[str]]) -> list[dict[str, float]]:
    """Per frame, for each joint of ``reach[f]``: frames to the nearest frame of the motion
    where the joint is not in ``reach`` (1 on a run's first and last frame; the motion's ends
    do not count as edges: inf when the run covers it all)."""
    n = len(reach)
    out: list[dict[str, float]] = [{} for _ in range(n)]
    for k in set().union(*reach) if reach else ():
        on = np.array([k in r for r in reach])
        off = np.flatnonzero(~on)
        for f in np.flatnonzero(on):
            out[f][k] = float(np.abs(off - f).min()) if off.size else np.inf
    return out


def _stay_targets(sk: Skeleton, targets: list[dict[str, NDArray]], reach: list[frozenset[str]],
                  st: tuple[NDArray, NDArray]) -> tuple[list[dict[str, NDArray]], list[dict[str, float]]]:  # fmt: skip
    """Per frame, the smooth projection's targets ``{joint: (3,) m}`` and weights: the
    reachable hard targets ``reach[f]`` at :func:`ramp_weight`, every other joint with a
    role at its position in ``st`` (rotations (F, J, 4), roots (F, 3)) at :data:`STAY_WEIGHT`."""
    pos = sk.forward(np.asarray(st[0]), np.asarray(st[1])).astype(np.float64)
    roled = sorted({sk.index(n) for n in sk.roles.values()})
    tg: list[dict[str, NDArray]] = []
    w: list[dict[str, float]] = []
    edge = run_edges(reach)
    for f, r in enumerate(reach):
        t = {sk.names[j]: pos[f, j] for j in roled if sk.names[j] not in r}
        wf = dict.fromkeys(t, STAY_WEIGHT)
        for k in r:
            t[k], wf[k] = np.asarray(targets[f][k], dtype=np.float64), ramp_weight(edge[f][k])
        tg.append(t)
        w.append(wf)
    return tg, w


#: Roles the per-frame fix after the smooth projection may move onto their targets (the
#: trunk's back contacts are left to the smooth projection: fixed per frame, a 3–25 mm miss
#: of a back made the IK swing an arm by up to 26 cm, synth_phone_call) ...
FIX_ROLES = ("left_hand", "right_hand", "left_foot", "right_foot", "left_toe", "right_toe",
             "pelvis")  # fmt: skip
#: ... while these stay where the smooth projection put them, at the next priority level.
FIX_STAY_ROLES = ("head", "chest", "left_forearm", "right_forearm", "left_shin", "right_shin")


def fix_residuals(sk: Skeleton, targets: list[dict[str, NDArray]], fix: list[frozenset[str]],
                   st: tuple[NDArray, NDArray], ik: IkOptions) -> tuple[NDArray, NDArray]:  # fmt: skip
    """``st`` (rotations (F, J, 4), roots (F, 3)) with every frame that has a target of
    :data:`FIX_ROLES` in ``fix[f]`` solved by one batched prioritised IK: those joints onto
    their ``targets`` (m) and the other joints of :data:`FIX_ROLES` held in place (level 0),
    the joints of :data:`FIX_STAY_ROLES` held in place (level 1)."""
    first = [sk.roles[r] for r in FIX_ROLES if r in sk.roles]
    second = [sk.roles[r] for r in FIX_STAY_ROLES if r in sk.roles and sk.roles[r] not in first]
    frames = [f for f, fx in enumerate(fix) if fx & set(first)]
    if not frames:
        return st
    pos = sk.forward(np.asarray(st[0]), np.asarray(st[1])).astype(np.float64)
    tg = {}
    for k in first + second:
        j = sk.index(k)
        tg[k] = np.stack([np.asarray(targets[f][k], dtype=np.float64) if k in fix[f] and k in first
                          else pos[f, j] for f in frames])  # fmt: skip
    prio = {**dict.fromkeys(first, 0), **dict.fromkeys(second, 1)}
    sub = (np.asarray(st[0])[frames], np.asarray(st[1])[frames])
    res = solve_ik(sk, tg, priorities=prio, reference=sub, init=sub, options=ik)
    rot, root = np.array(st[0], copy=True), np.array(st[1], copy=True)
    rot[frames], root[frames] = res.rotations, res.root_positions
    return rot, root


#: The per-frame fix after the smooth projection moves a target missed by more than
#: :data:`PROJECTION_TOLERANCE` only to within this distance (m) of it, so that the fix is a
#: continuous function of the miss (0 disables the slack: every fixed target exact).
PROJECTION_SLACK = 1e-3
#: ... and on the first and last frame of a target's run, where the smooth projection weighs
#: it less (:data:`PROJECTION_RAMP`), to within this distance (m; linear in between): fixed
#: to within 1 mm there, a hand held on a board on frames 12–23 only stepped at each end.
EDGE_SLACK = 3e-3


def slack_targets(sk: Skeleton, targets: list[dict[str, NDArray]], fix: list[frozenset[str]],
           st: tuple[NDArray, NDArray], edge: list[dict[str, float]]) -> list[dict[str, NDArray]]:  # fmt: skip
    """Per frame, ``targets`` with those of ``fix[f]`` moved from the target toward the
    joint's place in ``st`` ((F, J, 4), (F, 3)) by :data:`PROJECTION_SLACK` (m), by up to
    :data:`EDGE_SLACK` near the edges of the target's run (``edge``: frames to the nearest
    edge, from :func:`run_edges`); onto the joint when closer."""
    pos = sk.forward(np.asarray(st[0]), np.asarray(st[1])).astype(np.float64)
    out = []
    for f, (t, fx) in enumerate(zip(targets, fix, strict=True)):
        d = dict(t)
        for k in fx:
            a = (
                (PROJECTION_RAMP - edge[f][k]) / (PROJECTION_RAMP - 1)
                if PROJECTION_RAMP > 1
                else 0.0
            )
            slack = PROJECTION_SLACK + (EDGE_SLACK - PROJECTION_SLACK) * min(max(a, 0.0), 1.0)
            p = pos[f, sk.index(k)]
            v = np.asarray(t[k], dtype=np.float64) - p
            n = float(np.linalg.norm(v))
            d[k] = p + v * max(0.0, 1.0 - slack / n) if n > 0 else p
        out.append(d)
    return out
