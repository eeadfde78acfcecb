"""The solves of the pipeline: every frame through the prioritised IK and the push-out, in
order, then the refinement pass (smoothed over time and solved again in batches)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from manipret.body.points import body_points
from manipret.body.skeleton import Skeleton
from manipret.constants import PENETRATION_TOLERANCE
from manipret.ik.motion import HARD_WEIGHT, target_weights
from manipret.ik.motion import solve_motion as solve_whole_motion
from manipret.ik.penetration import resolve_penetration
from manipret.ik.solve import IkOptions, solve_ik
from manipret.retargeting.arms import arm_pass
from manipret.retargeting.options import RetargetOptions
from manipret.retargeting.projection import project
from manipret.retargeting.timing import _Ease, smooth_quats, smooth_rows
from manipret.scene.scene import Scene

__all__ = ["solve_motion", "kept_joints", "still_ends", "FrameMemo"]

FrameTargets = tuple[dict[str, NDArray], dict[str, int]]


def solve_motion(
    sk: Skeleton,
    frame_targets: list[FrameTargets],
    frame_refs: list[tuple[NDArray, NDArray]],
    easing: list[dict[str, _Ease]],
    target: Scene,
    opt: RetargetOptions,
    fps: float,
    progress: Callable[[int, int], None] | None = None,
    keep: tuple[str, ...] = (),
    hard: list[frozenset[str]] | None = None,
    dynamics: tuple[NDArray, NDArray] | None = None,
    lead: tuple[NDArray, NDArray] | None = None,
    memo: FrameMemo | None = None,
) -> tuple[NDArray, NDArray]:
    """Solve every frame in order (targets keyed by joint name, posture references
    ``((J, 4), (3,))``), eased contacts solved a second time with their targets, then the
    whole-motion solve (or, with ``solver="per-frame"``, the push-out and the refinement
    pass); ``keep`` names the joints held at their references' rotations, ``hard`` per frame
    the joints whose targets the whole-motion solve holds hard (stance pins), ``dynamics``
    the motion whose frame-to-frame changes it keeps (the source's rotations and roots),
    ``lead`` ``(rotations (m, J, 4), roots (m, 3))`` the poses of the first ``m`` frames as
    already solved (a chunk's first frames, by the previous chunk): the whole-motion solve
    starts from them there and holds them (:func:`_lead_hold`; the per-frame solver ignores
    it). ``memo`` (:data:`FrameMemo`, one per clip) keeps the start's per-frame solves
    between calls (leg room solves the motion again with a few frames' targets moved).
    Returns ``(rotations (F, J, 4), root positions (F, 3))``."""
    n_frames = len(frame_targets)
    spacetime = opt.solver == "space-time"
    if spacetime and opt.warm_start == "reference":
        # Every frame starts from its own reference and has no push-out: the frames are
        # independent problems, solved in one IK call per kind of frame.
        init = _solve_frames_batched(sk, frame_targets, frame_refs, easing, opt, keep, memo)
        if progress is not None:
            for f in range(n_frames):
                progress(f + 1, n_frames)
        ref = (np.stack([r for r, _ in frame_refs]), np.stack([t for _, t in frame_refs]))
        return _space_time(sk, [t for t, _ in frame_targets], [p for _, p in frame_targets],
                           ref, init, target, opt, fps, keep, hard, dynamics, lead)  # fmt: skip
    out_rot = np.zeros((n_frames, len(sk), 4), dtype=np.float32)
    out_root = np.zeros((n_frames, 3), dtype=np.float32)
    warm: tuple[NDArray, NDArray] | None = None
    frame_soft: list[frozenset[str]] = []
    for f, ((targets, prio), (r_rot, r_root)) in enumerate(
        zip(frame_targets, frame_refs, strict=True)
    ):
        init = (r_rot, r_root) if opt.warm_start == "reference" or warm is None else warm
        rot_f, root_f = _solve_frame(
            sk, targets, prio, r_rot, r_root, init, target, opt, keep=keep, push=not spacetime
        )
        soft = frozenset(sk.roles[r] for r in easing[f])
        if soft:
            # Eased contacts: where the joints go without them, then solved again with them
            # (the refinement keeps these targets).
            free = sk.forward(rot_f, root_f)
            for role, e in easing[f].items():
                name = sk.roles[role]
                targets[name] = e.target(free[sk.index(name)])
                prio[name] = e.priority
            rot_f, root_f = _solve_frame(
                sk, targets, prio, r_rot, r_root, (rot_f, root_f), target, opt, soft, keep,
                push=not spacetime,
            )  # fmt: skip
        frame_soft.append(soft)
        if warm is None and opt.warm_start == "previous":
            # Settle the first frame as every later one is solved: from a solved pose.
            rot_f, root_f = _solve_frame(
                sk, targets, prio, r_rot, r_root, (rot_f, root_f), target, opt, soft, keep,
                push=not spacetime,
            )  # fmt: skip
        out_rot[f], out_root[f] = rot_f, root_f
        warm = (rot_f, root_f)
        if progress is not None:
            progress(f + 1, n_frames)
    if spacetime:
        ref = (np.stack([r for r, _ in frame_refs]), np.stack([t for _, t in frame_refs]))
        return _space_time(sk, [t for t, _ in frame_targets], [p for _, p in frame_targets],
                           ref, (out_rot, out_root), target, opt, fps, keep, hard,
                           dynamics, lead)  # fmt: skip
    if opt.smoothing > 0 and n_frames > 1:
        out_rot, out_root = _refine(
            sk, out_rot, out_root, frame_targets, frame_soft, target, opt, opt.smoothing * fps, keep
        )
    return out_rot, out_root


def _led(init: tuple[NDArray, NDArray],
         lead: tuple[NDArray, NDArray] | None) -> tuple[NDArray, NDArray]:  # fmt: skip
    """``init`` (rotations (F, J, 4), roots (F, 3)) as float32, a copy with its first ``m``
    frames replaced by ``lead`` (rotations (m, J, 4), roots (m, 3), ``m <= F``); ``init``
    itself without one: the solve's start, and its result once projected."""
    if lead is None:
        return init
    rot, root = np.array(init[0], dtype=np.float32), np.array(init[1], dtype=np.float32)
    m = len(lead[0])
    rot[:m], root[:m] = lead[0], lead[1]
    return rot, root


#: Residual weight (per metre) of the hold of a chunk's first frames to the previous chunk's
#: poses (:func:`_lead_hold`): that of a hard target, so the held frames stay within about
#: 2 mm of the given poses (measured on the 200-frame clip of tests/batch/test_chunks.py).
LEAD_WEIGHT = HARD_WEIGHT


def _lead_hold(
    sk: Skeleton,
    targets: list[dict[str, NDArray]],
    prios: list[dict[str, int]],
    hard: list[frozenset[str]] | None,
    lead: tuple[NDArray, NDArray],
) -> tuple[list[dict[str, NDArray]], list[dict[str, float]]]:
    """The whole-motion solve's targets and weights (:func:`~manipret.ik.motion.
    target_weights`) with every joint of the first ``m`` frames held where ``lead``
    (rotations (m, J, 4), roots (m, 3)) puts it, at :data:`LEAD_WEIGHT`: those frames are the
    given poses, as boundary conditions of the solve, which the temporal terms continue from."""
    weights = target_weights(targets, prios, hard)
    pos = sk.forward(np.asarray(lead[0]), np.asarray(lead[1])).astype(np.float64)
    held = list(targets)
    for f in range(len(pos)):
        held[f] = dict(targets[f]) | {name: pos[f, j] for j, name in enumerate(sk.names)}
        weights[f] = dict(weights[f]) | dict.fromkeys(sk.names, LEAD_WEIGHT)
    return held, weights


#: Per-frame solves of the whole-motion solve's start kept between calls
#: (:func:`_solve_frames_batched`): a frame's key (:func:`_frame_key`) → its rotations
#: ``(J, 4)``, root ``(3,)`` and the eased targets it set ``{joint: ((3,) m, priority)}``.
FrameMemo = dict[tuple, tuple[NDArray, NDArray, dict[str, tuple[NDArray, int]]]]


def _frame_key(ft: FrameTargets, ref: tuple[NDArray, NDArray], ease: dict[str, _Ease],
               opt: RetargetOptions, keep: tuple[str, ...]) -> tuple:  # fmt: skip
    """Everything a frame's solve in :func:`_solve_frames_batched` depends on, exactly (bytes
    of the arrays): its targets in order, priorities, reference, eased contacts and the
    options; equal keys give the same problems, the same bits."""

    def b(a: object) -> tuple[str, tuple[int, ...], bytes]:
        x = np.asarray(a)
        return x.dtype.str, x.shape, x.tobytes()

    targets, prio = ft
    return (
        tuple((k, b(np.asarray(v, np.float64))) for k, v in targets.items()),
        tuple(sorted(prio.items())),
        b(ref[0]), b(ref[1]),
        tuple((r, b(e.pulled), e.weight, e.free_weight, e.priority) for r, e in ease.items()),
        opt.posture_weight, keep,
    )  # fmt: skip


def _solve_frames_batched(
    sk: Skeleton,
    frame_targets: list[FrameTargets],
    frame_refs: list[tuple[NDArray, NDArray]],
    easing: list[dict[str, _Ease]],
    opt: RetargetOptions,
    keep: tuple[str, ...],
    memo: FrameMemo | None = None,
) -> tuple[NDArray, NDArray]:
    """What the per-frame loop of :func:`solve_motion` computes for the whole-motion solve's
    start when every frame starts from its reference (``warm_start="reference"``, no
    push-out): each frame's prioritised IK, then, on frames with eased contacts, the eased
    targets set from where the joints went (in ``frame_targets``, as the loop sets them) and
    the frame solved again from there. The frames are independent problems, so frames with
    the same target names (in order) and priorities are solved in one batched call of the
    same problems (the core solves each problem on its own: the same bits as one call per
    frame). A frame found in ``memo`` (the same key, :func:`_frame_key`) takes its pose and
    eased targets from there instead of being solved again; solved frames are added to it.
    Returns ``(rotations (F, J, 4), roots (F, 3))`` float32."""
    n_frames = len(frame_targets)
    out_rot = np.zeros((n_frames, len(sk), 4), dtype=np.float32)
    out_root = np.zeros((n_frames, 3), dtype=np.float32)
    keys = [] if memo is None else [
        _frame_key(frame_targets[f], frame_refs[f], easing[f], opt, keep) for f in range(n_frames)
    ]  # fmt: skip
    frames = list(range(n_frames))
    if memo is not None:
        frames = [f for f in frames if keys[f] not in memo]
        for f in sorted(set(range(n_frames)) - set(frames)):
            out_rot[f], out_root[f], eased = memo[keys[f]]
            targets, prio = frame_targets[f]
            for name, (v, p) in eased.items():
                targets[name], prio[name] = v.copy(), p
    _solve_batches(sk, frame_targets, frame_refs, easing, opt, keep, frames, (out_rot, out_root))
    if memo is not None:
        for f in frames:
            targets, prio = frame_targets[f]
            eased = {sk.roles[r]: (np.array(targets[sk.roles[r]]), prio[sk.roles[r]])
                     for r in easing[f]}  # fmt: skip
            memo[keys[f]] = (out_rot[f].copy(), out_root[f].copy(), eased)
    return out_rot, out_root


def _solve_batches(
    sk: Skeleton,
    frame_targets: list[FrameTargets],
    frame_refs: list[tuple[NDArray, NDArray]],
    easing: list[dict[str, _Ease]],
    opt: RetargetOptions,
    keep: tuple[str, ...],
    frames: list[int],
    out: tuple[NDArray, NDArray],
) -> None:
    """The batched solves of :func:`_solve_frames_batched` on ``frames`` only, written into
    ``out`` (rotations (F, J, 4), roots (F, 3)) in place."""
    out_rot, out_root = out
    inits: dict[int, tuple[NDArray, NDArray]] = {f: frame_refs[f] for f in frames}
    for second in (False, True):  # every frame, then the frames with eased contacts
        if not frames:
            break
        groups: dict[tuple, list[int]] = {}
        for f in frames:
            targets, prio = frame_targets[f]
            groups.setdefault((tuple(targets), tuple(sorted(prio.items()))), []).append(f)
        for (names, prio_items), fr in groups.items():
            tg = {n: np.stack([np.asarray(frame_targets[f][0][n], np.float64) for f in fr])
                  for n in names}  # fmt: skip
            ref = (np.stack([np.asarray(frame_refs[f][0]) for f in fr]).astype(np.float32),
                   np.stack([np.asarray(frame_refs[f][1]) for f in fr]).astype(np.float32))  # fmt: skip
            init = (np.stack([np.asarray(inits[f][0]) for f in fr]),
                    np.stack([np.asarray(inits[f][1]) for f in fr]))  # fmt: skip
            res = solve_ik(
                sk, tg, priorities=dict(prio_items), reference=ref, init=init,
                options=IkOptions(posture_weight=opt.posture_weight, fixed=keep),
            )  # fmt: skip
            out_rot[fr], out_root[fr] = res.rotations, res.root_positions
        frames = [f for f in frames if easing[f]]
        if second or not frames:
            break
        free = sk.forward(out_rot[frames], out_root[frames])
        for i, f in enumerate(frames):
            targets, prio = frame_targets[f]
            for role, e in easing[f].items():
                name = sk.roles[role]
                targets[name] = e.target(free[i, sk.index(name)])
                prio[name] = e.priority
            inits[f] = (out_rot[f].copy(), out_root[f].copy())


def _solve_frame(
    sk,
    targets: dict,
    prio: dict,
    ref_rot: NDArray,
    ref_root: NDArray,
    init: tuple,
    scene: Scene,
    opt: RetargetOptions,
    soft: frozenset[str] = frozenset(),
    keep: tuple[str, ...] = (),
    push: bool = True,
) -> tuple[NDArray, NDArray]:
    """One frame through :func:`_solve_batch` (without the push-out unless ``push``)."""
    rot, root = _solve_batch(
        sk,
        {k: np.asarray(v, dtype=np.float64)[None] for k, v in targets.items()},
        prio,
        (ref_rot[None].astype(np.float32), ref_root[None].astype(np.float32)),
        (np.asarray(init[0])[None], np.asarray(init[1])[None]),
        scene,
        opt,
        soft,
        keep,
        push,
    )
    return rot[0], root[0]


#: Joints that carry targets of the method (contacts, stance pins): never held.
TARGET_ROLES = frozenset(
    ("pelvis", "spine", "chest", "left_hand", "right_hand", "left_forearm", "right_forearm",
     "left_foot", "right_foot", "left_toe", "right_toe")
)  # fmt: skip
#: A joint within this angle (rad) of its rest rotation on every frame is one the input never
#: rotates (the rig-invariant metric's tolerance).
STILL_ANGLE = 1e-3


#: Frames per block of :func:`_still_masks`' tests.
_KEPT_BLOCK = 4096


def kept_joints(sk: Skeleton, rotations: NDArray) -> tuple[str, ...]:
    """Joints whose input rotations the solves keep exactly (never the root nor end sites):

    * joints without a semantic role that the input ``rotations (F, J, 4)`` (F >= 2) never
      rotate — CMU's ``LHipJoint``/``RHipJoint``, constant in every capture, which the solve
      used to turn by up to 145°;
    * joints that no target of the method acts on (not in :data:`TARGET_ROLES`) and that the
      input holds at the identity on every frame — CMU's clavicles (``LeftShoulder``), which
      the solve turned by up to 120°.

    Nothing in the method asks for these rotations, and the input says the rig holds them.
    Two wider rules were tried and dropped: holding every joint without a role (the default
    rig's ``Spine1``, which the generated poses bend) made typing hands miss the task plane by
    1.1 cm; holding also the target joints a clip never rotates (synthetic clips never turn
    wrists or ankles) raised the capsule penetration of a leaning-back clip on the drafting
    stool from 4.3 to 6.9 cm and its jerk from 7.3 to 57 times the source's."""
    if len(rotations) < 2:
        return ()
    constant, identity = _still_masks(rotations)
    role_of = {n: r for r, n in sk.roles.items()}
    out = []
    for j, n in enumerate(sk.names):
        if j == 0 or sk.end_sites[j]:
            continue
        role = role_of.get(n)
        if (role is None and constant[j]) or (role not in TARGET_ROLES and identity[j]):
            out.append(n)
    return tuple(out)


def still_ends(sk: Skeleton, rotations: NDArray, skip: tuple[str, ...] = ()) -> tuple[str, ...]:
    """Joints whose rotation moves end sites only (every child an end site: the default
    rig's hands, toes and head) and that the input ``rotations (F, J, 4)`` (F >= 2) never
    rotates (:func:`kept_joints`' test), but for those in ``skip``: the whole-motion solve
    holds them at the input's rotations.

    No target acts on them (a hand contact is the wrist joint's position, a toe pin the toe
    joint's; their rotations move only the end sites), but the generated reference of a
    manipulating frame turns the hands (0.78–0.85 rad on synth_handling) and the solve
    turned the toes; the rig-invariant goal (joints the input never rotates stay so) failed
    on synth_typing (toes, 0.66 rad), synth_writing (toes, 0.044) and synth_handling (hands,
    0.48). They are not put back after the solve: the hand room may still pitch a hand whose
    capsules stay in the furniture (the demo's finger tips in the board)."""
    if len(rotations) < 2:
        return ()
    parents = np.asarray(sk.parents)
    ends = np.asarray(sk.end_sites, dtype=bool)
    constant, _ = _still_masks(rotations)
    out = []
    for j, name in enumerate(sk.names):
        kids = parents == j
        if j == 0 or ends[j] or not kids.any() or not ends[kids].all() or name in skip:
            continue
        if constant[j]:
            out.append(name)
    return tuple(out)


def _still_masks(rotations: NDArray) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """``(constant, identity)``, ``(J,)`` bool each: the joints whose rotations ``(F, J, 4)``
    are the first frame's on every frame (up to sign), and those within :data:`STILL_ANGLE`
    of the identity on every frame. Tested in blocks of frames: the same elementwise tests as
    on the whole clip, without its float64 copy (227 MiB transient at 100k frames, on every
    chunk of a streamed run)."""
    first = np.asarray(rotations[:1], dtype=np.float64)
    constant = np.ones(rotations.shape[1], dtype=bool)
    identity = np.ones(rotations.shape[1], dtype=bool)
    for lo in range(0, len(rotations), _KEPT_BLOCK):
        q = np.asarray(rotations[lo : lo + _KEPT_BLOCK], dtype=np.float64)
        constant &= (1.0 - np.abs(np.sum(q * first, axis=-1)).min(axis=0)) < 1e-10
        w = np.abs(q[..., 3]) / np.maximum(np.linalg.norm(q, axis=-1), 1e-12)
        identity &= (2.0 * np.arccos(np.clip(w, 0.0, 1.0)) <= STILL_ANGLE).all(axis=0)
    return constant, identity


def _solve_batch(
    sk,
    tg: dict[str, NDArray],
    prio: dict[str, int],
    ref: tuple[NDArray, NDArray],
    init: tuple[NDArray, NDArray],
    scene: Scene,
    opt: RetargetOptions,
    soft: frozenset[str],
    keep: tuple[str, ...] = (),
    push: bool = True,
) -> tuple[NDArray, NDArray]:
    """One prioritised IK solve of ``n`` poses (targets ``(n, 3)``, reference and start
    ``((n, J, 4), (n, 3))``), then push-out rounds for body points inside furniture. Targets
    named in ``soft`` (eased contacts) yield to the push-out: the straight path of an easing
    may cross the furniture."""
    res = solve_ik(
        sk, tg, priorities=prio, reference=ref, init=init,
        options=IkOptions(posture_weight=opt.posture_weight, fixed=keep),
    )  # fmt: skip
    if not push:
        return res.rotations, res.root_positions
    hard = {k: v for k, v in tg.items() if k not in soft}
    return resolve_penetration(
        sk, res.rotations, res.root_positions, scene, hard,
        {k: v for k, v in prio.items() if k in hard}, ref,
        passes=opt.penetration_passes, margin=opt.penetration_margin,
        posture_weight=opt.posture_weight, soft_targets={k: v for k, v in tg.items() if k in soft}, keep=keep,
    )  # fmt: skip


def _refine(
    sk,
    rot: NDArray,
    root: NDArray,
    frame_targets: list[tuple[dict[str, NDArray], dict[str, int]]],
    frame_soft: list[frozenset[str]],
    scene: Scene,
    opt: RetargetOptions,
    sigma: float,
    keep: tuple[str, ...] = (),
) -> tuple[NDArray, NDArray]:
    """Smooth the solved motion over time, then solve every frame again from and toward its
    smoothed pose with the same targets and push-out. Frames with the same targets and
    priorities are solved as one batch (a target missing from a frame gets weight 0); eased
    contacts (``frame_soft``) yield to the push-out, as in the first solve."""
    idx = np.arange(len(rot))
    sm_rot = smooth_quats(rot, idx, sigma).astype(np.float32)
    sm_root = smooth_rows(root, idx, sigma).astype(np.float32)
    held = [sk.index(n) for n in keep]
    sm_rot[:, held] = rot[:, held]
    out_rot, out_root = rot.copy(), root.copy()
    groups: dict[tuple, list[int]] = {}
    for f, (_, prio) in enumerate(frame_targets):
        groups.setdefault((tuple(sorted(prio.items())), frame_soft[f]), []).append(f)
    for (key, soft), frames in groups.items():
        fr = np.array(frames)
        prio = dict(key)
        tg = {
            name: np.stack([np.asarray(frame_targets[f][0][name], dtype=np.float64) for f in fr])
            for name in prio
        }
        ref = (sm_rot[fr], sm_root[fr])
        out_rot[fr], out_root[fr] = _solve_batch(sk, tg, prio, ref, ref, scene, opt, soft, keep)
    # Where the smoothed solve ends up deeper in the furniture than the first solve (the
    # push-out from a shallow start can stall), keep the first solve's frame.
    deep = [_depth(sk, a, b, scene) for a, b in ((out_rot, out_root), (rot, root))]
    back = deep[0] > np.maximum(deep[1], PENETRATION_TOLERANCE)
    out_rot[back], out_root[back] = rot[back], root[back]
    return out_rot, out_root


def _depth(sk, rot: NDArray, root: NDArray, scene: Scene) -> NDArray:
    """(F,) deepest body point of each frame inside ``scene``, metres (0 when outside)."""
    pts = body_points(sk, sk.forward(rot, root))
    sd = scene.closest_points(pts.reshape(-1, 3)).signed_distance.reshape(len(rot), -1)
    return np.maximum(-sd.min(axis=1), 0.0)


def _space_time(
    sk: Skeleton,
    targets: list[dict[str, NDArray]],
    prios: list[dict[str, int]],
    ref: tuple[NDArray, NDArray],
    init: tuple[NDArray, NDArray],
    scene: Scene,
    opt: RetargetOptions,
    fps: float,
    keep: tuple[str, ...],
    hard: list[frozenset[str]] | None,
    dynamics: tuple[NDArray, NDArray] | None,
    lead: tuple[NDArray, NDArray] | None = None,
) -> tuple[NDArray, NDArray]:
    """The whole-motion solve of ``targets`` (per frame ``{joint: (3,) m}``) from ``init``
    ``(rotations (F, J, 4), roots (F, 3))``, then projected per frame onto the hard targets
    it can reach (:func:`~manipret.retargeting.projection.project`).

    Returns ``(rotations (F, J, 4), roots (F, 3))``."""

    def solve(start: tuple[NDArray, NDArray], tg: list[dict[str, NDArray]],
              pr: list[dict[str, int]]) -> tuple[NDArray, NDArray]:  # fmt: skip
        held, weights = (tg, None) if lead is None else _lead_hold(sk, tg, pr, hard, lead)
        return solve_whole_motion(sk, held, pr, ref, _led(start, lead), scene, fps,
                                  options=opt.motion, fixed=keep, hard=hard, dynamics=dynamics,
                                  weights=weights)  # fmt: skip

    st = arm_pass(sk, scene, solve(init, targets, prios), targets, prios, solve, dynamics)
    if not hard or not any(hard):
        return st
    out = project(sk, scene, targets, hard, st, opt, keep, fps)
    # The lead's frames are already solved (the previous chunk's): the projection does not
    # re-decide them. It had: a stance pin the previous chunk could not reach from its
    # perched pelvis was reached from the held start, 1.5 cm off the lead on every held frame.
    return _led(out, lead)
