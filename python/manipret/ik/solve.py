"""Prioritised multi-target inverse kinematics (DESIGN.md §3.1), solved in the Rust core.

:func:`solve_ik` poses a skeleton so that joints reach world positions (and optionally world
rotations), target by target in priority order: a lower-priority target never pulls a
higher-priority one off. Only rotations and the root position change, so bone lengths are kept;
joint limits (the skeleton's Euler boxes) always hold on output; end sites never rotate.
``n`` independent problems are solved in one call, in parallel, with the GIL released.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Union

import numpy as np
from numpy.typing import ArrayLike, NDArray

from manipret import kernels
from manipret.body.motion import Motion
from manipret.body.skeleton import Skeleton
from manipret.errors import InputError

__all__ = [
    "IKResult",
    "IkOptions",
    "IkBatch",
    "solve_ik",
    "PoseLike",
    "limb_chains",
    "DEFAULT_POSTURE_WEIGHT",
]

#: A pose source: a :class:`Motion`, or ``(rotations (n, J, 4) | (J, 4), root_positions (n, 3) | (3,))``.
PoseLike = Union[Motion, tuple[ArrayLike, ArrayLike]]  # noqa: UP007 (a runtime alias on 3.10)

_ORI = ":orientation"


@dataclass
class IKResult:
    """The solved poses.

    Attributes
    ----------
    rotations : (n, J, 4) float32, local joint rotations, xyzw, within the joint limits.
    root_positions : (n, 3) float32, metres.
    residuals : ``{target name: (n,) float32}``: position error in metres per target, and for
        orientation targets the rotation error in radians under ``"name:orientation"``
        (disabled targets, weight 0, still get their error reported).
    iterations : (n,) int32, Levenberg–Marquardt iterations used per problem (0 when the start
        pose already met every target, or after the analytic fast path alone).
    """

    rotations: NDArray[np.float32]
    root_positions: NDArray[np.float32]
    residuals: dict[str, NDArray[np.float32]]
    iterations: NDArray[np.int32]

    def __len__(self) -> int:
        return int(self.rotations.shape[0])

    def motion(self, skeleton: Skeleton, fps: float = 30.0) -> Motion:
        """The solved poses as a :class:`Motion` of ``n`` frames."""
        return Motion(skeleton, self.rotations, self.root_positions, fps)


def limb_chains(skeleton: Skeleton) -> NDArray[np.int32]:
    """``(L, 3)`` int32 ``[upper, middle, end]`` joint chains of the arms and legs found from
    the skeleton's roles (``left_upper_arm/left_forearm/left_hand``, ``left_thigh/left_shin/left_foot``…)."""
    chains = []
    for side in ("left", "right"):
        for roles in (("upper_arm", "forearm", "hand"), ("thigh", "shin", "foot")):
            names = [f"{side}_{r}" for r in roles]
            if all(n in skeleton.roles for n in names):
                idx = [skeleton.role(n) for n in names]
                if skeleton.parents[idx[2]] == idx[1] and skeleton.parents[idx[1]] == idx[0]:
                    chains.append(idx)
    return np.asarray(chains, dtype=np.int32).reshape(-1, 3)


#: Strength of the IK's pull toward the reference pose: the one default of every solve.
DEFAULT_POSTURE_WEIGHT = 0.1


@dataclass(frozen=True)
class IkOptions:
    """Settings of :func:`solve_ik` and of its NumPy twin :func:`manipret.twins.ik.solve_ik`.

    posture_weight : strength of the posture term (0 disables it). The posture step acts in
        the null space of every target once the top-priority targets are met, as a fraction
        ``w / (w + λ²)`` of the way to the reference (``λ`` the LM damping), so it never trades
        accuracy of a target for posture.
    iterations : maximum Levenberg–Marquardt iterations per problem.
    tolerance : a target is met within this error (metres; radians for orientations).
    fixed : joints or roles whose local rotations stay as in ``init`` in every problem
        (the root position still moves): fewer unknowns, and everything hanging only from
        fixed joints keeps its place relative to the root.
    """

    posture_weight: float = DEFAULT_POSTURE_WEIGHT
    iterations: int = 100
    tolerance: float = 1e-4
    fixed: tuple[str, ...] = ()

    def check(self) -> None:
        """Raise :class:`InputError` for a negative weight, a tolerance <= 0 or iterations < 0."""
        if not (np.isfinite(self.posture_weight) and self.posture_weight >= 0):
            raise InputError(f"solve_ik: posture_weight must be >= 0, got {self.posture_weight}")
        if not (np.isfinite(self.tolerance) and self.tolerance > 0):
            raise InputError(f"solve_ik: tolerance must be > 0, got {self.tolerance}")
        if int(self.iterations) < 0:
            raise InputError(f"solve_ik: iterations must be >= 0, got {self.iterations}")


@dataclass
class IkBatch:
    """Every input of one ``solve_ik`` call, validated and broadcast to ``n`` problems (the
    attributes the Rust binding ``solve_ik_batch`` reads; float32 and int32, C-contiguous)."""

    n: int
    pos_names: list[str]
    pos_joints: NDArray[np.int32]  # (P,)
    pos_prio: NDArray[np.int32]  # (P,)
    positions: NDArray[np.float32]  # (n, P, 3)
    pos_weights: NDArray[np.float32]  # (n, P)
    ori_names: list[str]
    ori_joints: NDArray[np.int32]  # (O,)
    ori_prio: NDArray[np.int32]  # (O,)
    orientations: NDArray[np.float32]  # (n, O, 4)
    ori_weights: NDArray[np.float32]  # (n, O)
    ref_rot: NDArray[np.float32]  # (n, J, 4)
    ref_root: NDArray[np.float32]  # (n, 3)
    init_rot: NDArray[np.float32]  # (n, J, 4)
    init_root: NDArray[np.float32]  # (n, 3)
    limbs: NDArray[np.int32]  # (L, 3)
    fixed: NDArray[np.bool_]  # (J,) end sites and IkOptions.fixed
    posture_weight: float
    iterations: int
    tolerance: float


def _joint(skeleton: Skeleton, name: str) -> int:
    j = skeleton.lookup(name)
    if j is not None:
        return j
    raise InputError(
        f"solve_ik: target {name!r} is neither a joint ({', '.join(skeleton.names)}) "
        f"nor a role ({', '.join(sorted(skeleton.roles))})"
    )


def _leading(a: NDArray[Any], tail: tuple[int, ...], what: str) -> int | None:
    """The problem count of an array shaped ``tail`` (None: broadcast) or ``(n, *tail)``."""
    if a.shape == tail:
        return None
    if a.ndim == len(tail) + 1 and a.shape[1:] == tail:
        return int(a.shape[0])
    raise InputError(f"solve_ik: {what} has shape {a.shape}; expected {tail} or (n, {tail})")


def _pose(skeleton: Skeleton, pose: PoseLike, what: str) -> tuple[NDArray[Any], NDArray[Any]]:
    if isinstance(pose, Motion):
        if len(pose.skeleton) != len(skeleton):
            raise InputError(
                f"solve_ik: {what} motion has {len(pose.skeleton)} joints, skeleton {len(skeleton)}"
            )
        rot_in: ArrayLike = pose.rotations
        root_in: ArrayLike = pose.root_positions
    else:
        try:
            rot_in, root_in = pose
        except (TypeError, ValueError):
            raise InputError(
                f"solve_ik: {what} must be a Motion or (rotations, root_positions)"
            ) from None
    rot = np.asarray(rot_in, dtype=np.float64)
    root = np.asarray(root_in, dtype=np.float64)
    if not (np.isfinite(rot).all() and np.isfinite(root).all()):
        raise InputError(f"solve_ik: {what} pose contains NaN or Inf")
    if rot.ndim == 3 and rot.shape[0] == 1:
        rot = rot[0]
    if root.ndim == 2 and root.shape[0] == 1:
        root = root[0]
    return rot, root


def _target_arrays(
    table: Mapping[str, ArrayLike], tail: tuple[int, ...], what: str, counts: list[int]
) -> list[NDArray[Any]]:
    """The targets of ``table`` as float64 arrays (quaternions normalised), their problem
    counts appended to ``counts``."""
    out = []
    for name, t in table.items():
        a = np.asarray(t, dtype=np.float64)
        if not np.isfinite(a).all():
            raise InputError(f"solve_ik: {what} {name!r} contains NaN or Inf")
        c = _leading(a, tail, f"{what} {name!r}")
        counts += [] if c is None else [c]
        if tail == (4,):
            norm = np.linalg.norm(a, axis=-1)
            if (norm < 1e-6).any():
                raise InputError(f"solve_ik: {what} {name!r} has a zero quaternion")
            a = a / norm[..., None]
        out.append(a)
    return out


def _weight_arrays(weights: Mapping[str, ArrayLike], counts: list[int]) -> dict[str, NDArray]:
    out: dict[str, NDArray[Any]] = {}
    for name, w in weights.items():
        a = np.asarray(w, dtype=np.float64)
        if not np.isfinite(a).all() or (a < 0).any():
            raise InputError(f"solve_ik: weight of target {name!r} must be finite and >= 0")
        if a.ndim == 1:
            counts.append(int(a.shape[0]))
        elif a.ndim != 0:
            raise InputError(f"solve_ik: weight of target {name!r} must be a number or (n,)")
        out[name] = a
    return out


def _priority(priorities: Mapping[str, int], *keys: str) -> int:
    for k in keys:
        if k in priorities:
            p = priorities[k]
            if isinstance(p, bool) or int(p) != p or p < 0:
                raise InputError(f"solve_ik: priority of {k!r} must be an int >= 0, got {p!r}")
            return int(p)
    return 0


def _stack(arrays: list[NDArray[Any]], n: int, tail: tuple[int, ...]) -> NDArray[np.float32]:
    """``(n, len(arrays), *tail)`` float32 of broadcast arrays."""
    if not arrays:
        return np.zeros((n, 0, *tail), np.float32)
    return np.ascontiguousarray(
        np.stack([np.broadcast_to(a, (n, *tail)) for a in arrays], axis=1), dtype=np.float32
    )


def prepare(
    skeleton: Skeleton,
    targets: Mapping[str, ArrayLike],
    *,
    orientations: Mapping[str, ArrayLike] | None = None,
    priorities: Mapping[str, int] | None = None,
    weights: Mapping[str, ArrayLike] | None = None,
    reference: PoseLike | None = None,
    init: PoseLike | None = None,
    options: IkOptions | None = None,
) -> IkBatch:
    """Validate and broadcast the arguments of :func:`solve_ik` (shared with its twin)."""
    if not isinstance(skeleton, Skeleton):
        raise InputError(f"solve_ik: skeleton must be a Skeleton, got {type(skeleton).__name__}")
    opt = options or IkOptions()
    orientations = orientations or {}
    priorities = dict(priorities or {})
    j = len(skeleton)
    counts: list[int] = []
    pos_arrays = _target_arrays(targets, (3,), "target", counts)
    ori_arrays = _target_arrays(orientations, (4,), "orientation target", counts)
    keys = set(targets) | {n + _ORI for n in orientations} | set(orientations)
    for what, table in (("priorities", priorities), ("weights", weights or {})):
        unknown = sorted(set(table) - keys)
        if unknown:
            raise InputError(f"solve_ik: {what} given for unknown targets {unknown}")
    w_arrays = _weight_arrays(weights or {}, counts)
    poses = {}
    for what, pose in (("reference", reference), ("init", init)):
        if pose is not None:
            rot, root = _pose(skeleton, pose, what)
            for arr, tail in ((rot, (j, 4)), (root, (3,))):
                c = _leading(arr, tail, f"{what} pose")
                counts += [] if c is None else [c]
            poses[what] = (rot, root)
    n = max(counts) if counts else 1
    if any(c != n for c in counts):
        raise InputError(f"solve_ik: inconsistent problem counts {sorted(set(counts))}")
    if not targets and not orientations:
        raise InputError("solve_ik: no targets given")
    opt.check()
    rest_root = skeleton.rest_root if skeleton.rest_root is not None else np.zeros(3)
    rest = (skeleton.rest_rotations(), np.asarray(rest_root, dtype=np.float64))
    init_pose = poses.get("init", poses.get("reference", rest))
    ref_pose = poses.get("reference", poses.get("init", rest))

    def weight(*keys: str) -> NDArray[Any]:
        return next((w_arrays[k] for k in keys if k in w_arrays), np.ones(()))

    def bcast(a: NDArray[Any], tail: tuple[int, ...]) -> NDArray[np.float32]:
        return np.ascontiguousarray(np.broadcast_to(a, (n, *tail)), dtype=np.float32)

    pos_names, ori_names = list(targets), list(orientations)
    return IkBatch(
        n=n,
        pos_names=pos_names,
        pos_joints=np.array([_joint(skeleton, k) for k in pos_names], dtype=np.int32),
        pos_prio=np.array([_priority(priorities, k) for k in pos_names], dtype=np.int32),
        positions=_stack(pos_arrays, n, (3,)),
        pos_weights=_stack([weight(k) for k in pos_names], n, ()),
        ori_names=ori_names,
        ori_joints=np.array([_joint(skeleton, k) for k in ori_names], dtype=np.int32),
        ori_prio=np.array([_priority(priorities, k + _ORI, k) for k in ori_names], np.int32),
        orientations=_stack(ori_arrays, n, (4,)),
        ori_weights=_stack([weight(k + _ORI, k) for k in ori_names], n, ()),
        ref_rot=bcast(ref_pose[0], (j, 4)),
        ref_root=bcast(ref_pose[1], (3,)),
        init_rot=bcast(init_pose[0], (j, 4)),
        init_root=bcast(init_pose[1], (3,)),
        limbs=limb_chains(skeleton),
        fixed=_fixed_mask(skeleton, opt.fixed),
        posture_weight=float(opt.posture_weight),
        iterations=int(opt.iterations),
        tolerance=float(opt.tolerance),
    )


def result(
    p: IkBatch,
    rotations: NDArray[Any],
    roots: NDArray[Any],
    pos_res: NDArray[Any],
    ori_res: NDArray[Any],
    iterations: NDArray[Any],
) -> IKResult:
    """Assemble an :class:`IKResult` from per-target residual columns."""
    residuals = {
        k: np.ascontiguousarray(pos_res[:, i], dtype=np.float32) for i, k in enumerate(p.pos_names)
    }
    for i, k in enumerate(p.ori_names):
        residuals[k + _ORI] = np.ascontiguousarray(ori_res[:, i], dtype=np.float32)
    return IKResult(
        rotations=np.ascontiguousarray(rotations, dtype=np.float32),
        root_positions=np.ascontiguousarray(roots, dtype=np.float32),
        residuals=residuals,
        iterations=np.asarray(iterations, dtype=np.int32),
    )


def _fixed_mask(skeleton: Skeleton, fixed: Sequence[str]) -> NDArray[np.bool_]:
    mask = np.array(skeleton.end_sites, dtype=bool)
    for name in fixed:
        mask[_joint(skeleton, name)] = True
    return np.ascontiguousarray(mask)


def solve_ik(
    skeleton: Skeleton,
    targets: Mapping[str, ArrayLike],
    *,
    orientations: Mapping[str, ArrayLike] | None = None,
    priorities: Mapping[str, int] | None = None,
    weights: Mapping[str, ArrayLike] | None = None,
    reference: PoseLike | None = None,
    init: PoseLike | None = None,
    options: IkOptions | None = None,
) -> IKResult:
    """Prioritised multi-target IK over ``n`` independent problems (Rust core).

    Parameters
    ----------
    skeleton : the :class:`Skeleton` to pose.
    targets : ``{joint or role name: (n, 3) | (3,)}`` world target positions, metres
        (``"LeftHand"`` or ``"left_hand"``); ``(3,)`` is shared by every problem.
    orientations : ``{joint or role name: (n, 4) | (4,)}`` world-rotation targets, xyzw.
    priorities : ``{target name: int}``, 0 = highest (the default for every target). Keys of
        orientation targets are ``"name:orientation"`` (or plain ``"name"``, shared with the
        position target). A lower-priority target never pulls a higher one off: each level is
        solved in the null space of the levels above it.
    weights : ``{target name: float | (n,)}`` ≥ 0 within a level; 0 disables the target in
        that problem. Same keys as ``priorities``.
    reference : the posture the solve is pulled toward, in the null space of every target:
        a :class:`Motion` of n (or 1) frames, or ``(rotations (n, J, 4) | (J, 4),
        root_positions (n, 3) | (3,))``. Default: ``init``, else the rest pose.
    init : the start pose, same forms (default: ``reference``, else the rest pose at
        ``skeleton.rest_root``).
    options : :class:`IkOptions` (posture weight, iterations, tolerance, fixed joints).

    Returns an :class:`IKResult`.

    Raises :class:`InputError` naming the target for non-finite targets or weights, unknown
    names, and inconsistent shapes.
    """
    p = prepare(
        skeleton,
        targets,
        orientations=orientations,
        priorities=priorities,
        weights=weights,
        reference=reference,
        init=init,
        options=options,
    )
    rot, roots, pres, ores, its = kernels.active().solve_ik_batch(kernels.core_of(skeleton), p)
    return result(p, rot, roots, pres, ores, its)
