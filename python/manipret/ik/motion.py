"""The space-time motion solve (DESIGN.md §3.7), in the Rust core.

:func:`solve_motion` solves every frame of a motion at once: position targets (contacts,
stance pins) whose weights carry their priority, a pull toward each frame's reference pose,
the body volume (:mod:`manipret.body.capsules`) kept out of the furniture and above the floor
as a one-sided collision term inside the solve, and the first and second time differences of
the offset from the reference, so that what the solve adds to the reference (the source's
motion) changes smoothly. Gauss–Newton / Levenberg–Marquardt over overlapping windows of
frames with a block-banded Cholesky: linear in the frame count, GIL released.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from manipret import kernels
from manipret.body.capsules import FLOOR_AXIS_ONLY, body_capsules, bone_segments
from manipret.body.skeleton import Skeleton
from manipret.errors import InputError
from manipret.ik.solve import IkOptions, solve_ik
from manipret.scene.scene import Scene

__all__ = [
    "MotionOptions",
    "MotionBatch",
    "solve_motion",
    "motion_batch",
    "hold_hard_targets",
    "target_weights",
    "PRIORITY_WEIGHTS",
    "HARD_WEIGHT",
]

#: Residual weight of a target per priority level (0 first): a 3 mm miss of a top-priority
#: target costs as much as a 1 mm capsule overlap (weight 300 per metre), or as 1 rad of
#: posture; lower levels yield more.
PRIORITY_WEIGHTS = (100.0, 30.0, 10.0, 3.0)
#: Weight of a hard target (a stance foot does not move): 10× the top level, above the
#: collisions, so a body part pushed out of the furniture never drags a planted foot along.
HARD_WEIGHT = 1000.0


@dataclass(frozen=True)
class MotionOptions:
    """Weights (residual multipliers: a term costs ``(w · r)²``) and settings of the solve.

    posture_weight : pull of each rotation toward the reference, per radian.
    root_weight : pull of the root toward the reference root, per metre.
    acceleration_weight, velocity_weight : second and first differences over time of the
        offset from the dynamics motion (the source), per metre of the joint's lever (its
        subtree's reach), at 30 fps (scaled with the frame rate). At 30 and 3 the collisions
        (300 per metre over many samples) outweighed them and flipped frames between sides
        of a surface; at 1000 and 100 the eval's joint-jump median went from ×2.6 to ×1.0
        of the source and the sits kept from 84 % to 99 % (``manipret eval``, 24 cases).
    collision_weight : capsule overlap with the furniture or the floor, per metre.
    margin : capsules are kept this far (m) from the furniture.
    spacing : largest distance (m) between collision samples along a bone (the metric samples
        every 2 cm on its own points).
    iterations : LM iterations per window; window, overlap : frames per window and shared by
        consecutive windows.
    """

    posture_weight: float = 0.3
    root_weight: float = 0.3
    acceleration_weight: float = 1000.0
    velocity_weight: float = 100.0
    collision_weight: float = 300.0
    margin: float = 0.005
    spacing: float = 0.04
    iterations: int = 20
    window: int = 48
    overlap: int = 16


@dataclass
class MotionBatch:
    """Every input of one ``solve_motion_batch`` call (the attributes the Rust binding reads;
    float32/int32, C-contiguous): ``F`` frames, ``J`` joints, ``T`` target slots, ``C``
    capsules."""

    target_joints: NDArray[np.int32]  # (T,)
    targets: NDArray[np.float32]  # (F, T, 3) m
    target_weights: NDArray[np.float32]  # (F, T)
    ref_rot: NDArray[np.float32]  # (F, J, 4) xyzw
    ref_root: NDArray[np.float32]  # (F, 3) m
    init_rot: NDArray[np.float32]  # (F, J, 4)
    init_root: NDArray[np.float32]  # (F, 3)
    dyn_rot: NDArray[np.float32]  # (F, J, 4) the motion whose frame-to-frame changes are kept
    dyn_root: NDArray[np.float32]  # (F, 3)
    fixed: NDArray[np.bool_]  # (J,)
    bones: NDArray[np.int32]  # (C, 2)
    radii: NDArray[np.float32]  # (C,) m
    floor_radii: NDArray[np.float32]  # (C,) m
    furniture: Any  # CoreScene of the parts without the floor, or None
    floor: float | None
    fps: float
    posture_weight: float
    root_weight: float
    acceleration_weight: float
    velocity_weight: float
    collision_weight: float
    margin: float
    spacing: float
    iterations: int
    window: int
    overlap: int


def target_weights(
    targets: Sequence[Mapping[str, NDArray]],
    priorities: Sequence[Mapping[str, int]],
    hard: Sequence[frozenset[str]] | None = None,
) -> list[dict[str, float]]:
    """Per frame ``{joint name: residual weight per metre}`` of every target of ``targets``:
    :data:`PRIORITY_WEIGHTS` by the joint's level in ``priorities`` (0 when missing),
    :data:`HARD_WEIGHT` for the joints in ``hard[f]``."""
    top = len(PRIORITY_WEIGHTS) - 1
    return [
        {
            k: HARD_WEIGHT
            if hard is not None and k in hard[f]
            else PRIORITY_WEIGHTS[min(int(p.get(k, 0)), top)]
            for k in t
        }
        for f, (t, p) in enumerate(zip(targets, priorities, strict=True))
    ]


def _furniture_core(scene: Scene | None) -> Any:
    """The Rust geometry of the scene's parts except its floor (None without any)."""
    if scene is None:
        return None
    from manipret.report.volume import furniture_of

    furn = furniture_of(scene)
    return None if furn is None else furn.core


def _f32(a: Any, shape: tuple[int, ...], what: str) -> NDArray[np.float32]:
    out = np.ascontiguousarray(a, dtype=np.float32)
    if out.shape != shape:
        raise InputError(f"solve_motion: {what} has shape {out.shape}, expected {shape}")
    return out


def motion_batch(
    skeleton: Skeleton,
    targets: Sequence[Mapping[str, NDArray]],
    priorities: Sequence[Mapping[str, int]],
    reference: tuple[NDArray, NDArray],
    init: tuple[NDArray, NDArray],
    scene: Scene | None,
    fps: float,
    *,
    options: MotionOptions | None = None,
    fixed: Sequence[str] = (),
    hard: Sequence[frozenset[str]] | None = None,
    dynamics: tuple[NDArray, NDArray] | None = None,
    weights: Sequence[Mapping[str, float]] | None = None,
) -> MotionBatch:
    """The :class:`MotionBatch` that :func:`solve_motion` hands to the core (same arguments)."""
    opt = options or MotionOptions()
    sk = skeleton
    n_frames, n_joints = len(targets), len(sk)
    if len(priorities) != n_frames:
        raise InputError(f"solve_motion: {len(priorities)} priority maps for {n_frames} frames")
    names = sorted({k for t in targets for k in t})
    slot = {k: i for i, k in enumerate(names)}
    if weights is None:
        weights = target_weights(targets, priorities, hard)
    elif len(weights) != n_frames:
        raise InputError(f"solve_motion: {len(weights)} weight maps for {n_frames} frames")
    tgt = np.zeros((n_frames, len(names), 3), dtype=np.float32)
    w = np.zeros((n_frames, len(names)), dtype=np.float32)
    for f, (t, wf) in enumerate(zip(targets, weights, strict=True)):
        for k, v in t.items():
            if k not in wf:
                raise InputError(f"solve_motion: frame {f}: no weight for the target of {k}")
            tgt[f, slot[k]] = v
            w[f, slot[k]] = wf[k]
    bones, radii = body_capsules(sk)
    _, segments = bone_segments(sk)
    floor_radii = np.where([s in FLOOR_AXIS_ONLY for s in segments], 0.0, radii)
    fixed_mask = np.array(sk.end_sites, dtype=bool) | np.isin(sk.names, list(fixed))
    dyn = reference if dynamics is None else dynamics
    return MotionBatch(
        target_joints=np.array([sk.index(k) for k in names], dtype=np.int32),
        targets=tgt,
        target_weights=w,
        ref_rot=_f32(reference[0], (n_frames, n_joints, 4), "reference rotations"),
        ref_root=_f32(reference[1], (n_frames, 3), "reference roots"),
        init_rot=_f32(init[0], (n_frames, n_joints, 4), "init rotations"),
        init_root=_f32(init[1], (n_frames, 3), "init roots"),
        dyn_rot=_f32(dyn[0], (n_frames, n_joints, 4), "dynamics rotations"),
        dyn_root=_f32(dyn[1], (n_frames, 3), "dynamics roots"),
        fixed=fixed_mask,
        bones=np.ascontiguousarray(bones, dtype=np.int32).reshape(-1, 2),
        radii=np.ascontiguousarray(radii, dtype=np.float32),
        floor_radii=np.ascontiguousarray(floor_radii, dtype=np.float32),
        furniture=_furniture_core(scene),
        floor=None if scene is None or scene.floor is None else float(scene.floor),
        fps=float(fps),
        posture_weight=opt.posture_weight,
        root_weight=opt.root_weight,
        acceleration_weight=opt.acceleration_weight,
        velocity_weight=opt.velocity_weight,
        collision_weight=opt.collision_weight,
        margin=opt.margin,
        spacing=opt.spacing,
        iterations=int(opt.iterations),
        window=int(opt.window),
        overlap=int(opt.overlap),
    )


def solve_motion(
    skeleton: Skeleton,
    targets: Sequence[Mapping[str, NDArray]],
    priorities: Sequence[Mapping[str, int]],
    reference: tuple[NDArray, NDArray],
    init: tuple[NDArray, NDArray],
    scene: Scene | None,
    fps: float,
    *,
    options: MotionOptions | None = None,
    fixed: Sequence[str] = (),
    hard: Sequence[frozenset[str]] | None = None,
    dynamics: tuple[NDArray, NDArray] | None = None,
    weights: Sequence[Mapping[str, float]] | None = None,
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Solve a whole motion of ``F`` frames.

    targets : per frame ``{joint name: (3,) world position, m}``; priorities : per frame
        ``{joint name: level}`` (0 highest; weights :data:`PRIORITY_WEIGHTS`);
    reference, init : ``(rotations (F, J, 4) xyzw, roots (F, 3) m)``: the per-frame posture
        references and the start of the solve (e.g. per-frame IK solutions);
    scene : the furniture the capsules stay out of (its floor plane too), or None;
    fixed : joint names whose rotations stay as in ``init``;
    hard : per frame, the joint names whose targets weigh :data:`HARD_WEIGHT` (stance pins);
    dynamics : ``(rotations (F, J, 4), roots (F, 3))``, the motion whose frame-to-frame
        changes the output keeps (the temporal terms smooth the offset from it; default: the
        reference): the source motion, so that pops of per-frame references do not pass;
    weights : per frame ``{joint name: residual weight per metre}`` of every target (default
        :func:`target_weights` of ``priorities`` and ``hard``; every target needs one): e.g. the
        reachable hard targets of some frames raised.
    Returns ``(rotations (F, J, 4) float32, roots (F, 3) float32)``.
    """
    batch = motion_batch(
        skeleton, targets, priorities, reference, init, scene, fps, options=options,
        fixed=fixed, hard=hard, dynamics=dynamics, weights=weights,
    )  # fmt: skip
    rot, root, _ = kernels.active().solve_motion_batch(kernels.core_of(skeleton), batch)
    return rot, root


def hold_hard_targets(
    skeleton: Skeleton,
    targets: Sequence[Mapping[str, NDArray]],
    hard: Sequence[frozenset[str]] | None,
    motion: tuple[NDArray, NDArray],
    options: IkOptions | None = None,
    priorities: Mapping[str, int] | None = None,
) -> tuple[NDArray, NDArray]:
    """The whole-motion solve weighs its hard targets (:data:`HARD_WEIGHT`) but does not meet
    them exactly: every frame of ``motion`` (rotations (F, J, 4), roots (F, 3)) is projected
    onto ``targets[f][k]`` (m) for the joints ``k`` in ``hard[f]`` by one batched prioritised IK
    solve from the solved pose and toward it (its posture term acts in the null space of the
    targets), so planted feet and manipulating hands are exact and the rest moves as little
    as it can; ``priorities`` ``{joint: level}`` (0 first, default all 0) ranks targets that
    cannot all be met. ``motion`` itself when no frame has a hard target."""
    rot, root = motion
    names = sorted(set().union(*hard)) if hard else []
    if not names:
        return rot, root
    n = len(rot)
    tg = {k: np.zeros((n, 3)) for k in names}
    w = {k: np.zeros(n) for k in names}
    for f, t in enumerate(targets):
        for k in hard[f] if hard else ():
            tg[k][f], w[k][f] = t[k], 1.0
    res = solve_ik(skeleton, tg, weights=w, priorities=priorities, reference=(rot, root),
                   init=(rot, root), options=options)  # fmt: skip
    return res.rotations, res.root_positions
