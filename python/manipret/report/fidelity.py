"""How faithful a retargeted motion stays to its source: joint jumps, rig invariants, the
path of a motion that does not interact with furniture, and sitting.

Every function compares the output with the *source motion* (never with the solver's
targets). Units: metres, radians; ``F`` frames, ``J`` joints.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from manipret.body.skeleton import Skeleton
from manipret.errors import InputError
from manipret.scene.scene import Scene

__all__ = [
    "STILL_JUMP_SPEED",
    "UNROTATED_TOLERANCE",
    "JointJumps",
    "joint_jumps",
    "RigInvariants",
    "rig_invariants",
    "PathChange",
    "path_change",
    "sitting_frames",
    "SEAT_HEIGHT",
    "SEAT_MARGIN",
    "no_interaction",
]

#: Speed (m/s) below which a source joint counts as still: the reference of the jump ratio is
#: at least ``STILL_JUMP_SPEED / fps`` metres per frame, so a still source does not make every
#: tiny output motion an infinite ratio.
STILL_JUMP_SPEED = 0.15
#: A joint is "never rotated" by the input when its local rotation stays within this angle
#: (rad) of the identity on every frame; the output must keep it within the same angle.
UNROTATED_TOLERANCE = 1e-3
#: A pelvis sits on a seat when it is at most this high (m, for a 1.75 m body) above the
#: seat's plane and above the seat region (grown by :data:`SEAT_MARGIN`).
SEAT_HEIGHT = 0.2
SEAT_MARGIN = 0.05

F64 = NDArray[np.float64]


def _pos(x: ArrayLike, name: str) -> F64:
    p = np.asarray(x, dtype=np.float64)
    if p.ndim != 3 or p.shape[-1] != 3:
        raise InputError(f"{name}: shape {p.shape}, expected (F, J, 3)")
    return p


@dataclass
class JointJumps:
    """Largest per-frame joint displacement, output against source.

    per_frame : (F,) float64, ``max_j |p_out[f] − p_out[f−1]|`` metres (0 at frame 0);
    source_per_frame : (F,) the same for the source; max, source_max : their maxima;
    ratio : ``max / max(source_max, STILL_JUMP_SPEED / fps)``; worst_frame, worst_joint : where
    the largest output jump is (``None`` for a one-frame motion).
    """

    per_frame: F64
    source_per_frame: F64
    max: float
    source_max: float
    ratio: float
    worst_frame: int | None
    worst_joint: str | None


def joint_jumps(
    skeleton: Skeleton, positions: ArrayLike, source_positions: ArrayLike, fps: float
) -> JointJumps:
    """Per-frame joint jumps of ``positions`` against ``source_positions`` (both (F, J, 3))."""
    p, s = _pos(positions, "positions"), _pos(source_positions, "source_positions")
    if p.shape != s.shape:
        raise InputError(f"positions {p.shape} and source_positions {s.shape} differ")
    f = len(p)
    if f < 2:
        z = np.zeros(f)
        return JointJumps(z, z.copy(), 0.0, 0.0, 0.0, None, None)
    d = np.linalg.norm(np.diff(p, axis=0), axis=-1)  # (F-1, J)
    ds = np.linalg.norm(np.diff(s, axis=0), axis=-1)
    per = np.concatenate([[0.0], d.max(axis=1)])
    per_s = np.concatenate([[0.0], ds.max(axis=1)])
    fi, ji = np.unravel_index(int(np.argmax(d)), d.shape)
    ref = max(float(per_s.max()), STILL_JUMP_SPEED / fps)
    return JointJumps(
        per, per_s, float(per.max()), float(per_s.max()), float(per.max()) / ref,
        int(fi) + 1, skeleton.names[int(ji)],
    )  # fmt: skip


def _angles(q: F64) -> F64:
    """Rotation angle (rad) of unit quaternions ``(..., 4)`` xyzw."""
    w = np.clip(np.abs(q[..., 3]) / np.maximum(np.linalg.norm(q, axis=-1), 1e-12), 0.0, 1.0)
    return 2.0 * np.arccos(w)


@dataclass
class RigInvariants:
    """What the retargeting must not change about the rig.

    unrotated : names of the joints the source never rotates (local rotation within
    :data:`UNROTATED_TOLERANCE` of the identity on every frame; the root excluded);
    unrotated_max_angle : the largest rotation (rad) the output gives any of them (0 when none);
    unrotated_worst : that joint; offset_error : largest ``|offset_out − offset_src|`` (m).
    """

    unrotated: list[str]
    unrotated_max_angle: float
    unrotated_worst: str | None
    offset_error: float


def rig_invariants(
    source_skeleton: Skeleton,
    source_rotations: ArrayLike,
    skeleton: Skeleton,
    rotations: ArrayLike,
) -> RigInvariants:
    """Joints the source never rotates, and rest offsets, compared between the two motions.

    rotations : (F, J, 4) xyzw local rotations of each motion (same J).
    """
    qs = np.asarray(source_rotations, dtype=np.float64)
    qo = np.asarray(rotations, dtype=np.float64)
    if qs.ndim != 3 or qs.shape != qo.shape or qs.shape[1] != len(skeleton):
        raise InputError(
            f"rotations: {qo.shape} and source {qs.shape}; expected the same (F, J, 4)"
        )
    if len(source_skeleton) != len(skeleton):
        raise InputError(f"skeletons have {len(source_skeleton)} and {len(skeleton)} joints")
    still: NDArray[np.bool_] = np.zeros(len(skeleton), dtype=bool)
    if len(qs):
        still = np.asarray((_angles(qs) <= UNROTATED_TOLERANCE).all(axis=0), dtype=bool)
    still[skeleton.parents < 0] = False
    idx = np.flatnonzero(still)
    worst, angle = None, 0.0
    if idx.size and len(qo):
        a = _angles(qo[:, idx]).max(axis=0)
        k = int(np.argmax(a))
        angle, worst = float(a[k]), skeleton.names[int(idx[k])]
    off = np.abs(
        np.asarray(skeleton.offsets, dtype=np.float64)
        - np.asarray(source_skeleton.offsets, dtype=np.float64)
    )
    return RigInvariants(
        [skeleton.names[i] for i in idx], angle, worst, float(off.max()) if off.size else 0.0
    )


def _heading(skeleton: Skeleton, globals_or_pos: F64) -> F64:
    """(F,) yaw (rad) of the body: the horizontal direction the hips face (forward, with
    ``left = up × forward`` pointing from the right hip joint to the left one)."""
    lt, rt = skeleton.role("left_thigh"), skeleton.role("right_thigh")
    a = globals_or_pos[:, lt] - globals_or_pos[:, rt]
    # left = up × forward = (f_z, 0, −f_x), so forward = (−left_z, 0, left_x).
    fx, fz = -a[:, 2], a[:, 0]
    return np.arctan2(fx, fz)


@dataclass
class PathChange:
    """How far a motion moved from its source.

    mean_joint_change : mean over frames and joints of ``|p_out − p_src|`` (m);
    root_path_max : largest horizontal distance between the output and source pelvis (m);
    heading_max : largest change of the body's heading (rad, in [0, π]);
    feet_change_max : largest distance between output and source ankles (m).
    """

    mean_joint_change: float
    root_path_max: float
    heading_max: float
    feet_change_max: float


def path_change(
    skeleton: Skeleton, positions: ArrayLike, source_positions: ArrayLike
) -> PathChange:
    """The change from ``source_positions`` to ``positions`` (both (F, J, 3), world metres)."""
    p, s = _pos(positions, "positions"), _pos(source_positions, "source_positions")
    if p.shape != s.shape or len(p) == 0:
        raise InputError(
            f"positions {p.shape} and source_positions {s.shape}: need the same (F, J, 3)"
        )
    pel = skeleton.role("pelvis")
    root = np.hypot(p[:, pel, 0] - s[:, pel, 0], p[:, pel, 2] - s[:, pel, 2])
    dh = np.angle(np.exp(1j * (_heading(skeleton, p) - _heading(skeleton, s))))
    feet = [skeleton.role(r) for r in ("left_foot", "right_foot")]
    return PathChange(
        float(np.linalg.norm(p - s, axis=-1).mean()),
        float(root.max()),
        float(np.abs(dh).max()),
        float(np.linalg.norm(p[:, feet] - s[:, feet], axis=-1).max()),
    )


def sitting_frames(skeleton: Skeleton, positions: ArrayLike, scene: Scene) -> NDArray[np.bool_]:
    """(F,) bool: the pelvis sits on one of the scene's seats (its height above the seat's
    plane is in ``[0, SEAT_HEIGHT]`` scaled by stature, and it is over the seat region grown by
    :data:`SEAT_MARGIN`). All False when the scene has no seat."""
    p = _pos(positions, "positions")
    pel = p[:, skeleton.role("pelvis")]
    out = np.zeros(len(p), dtype=bool)
    scale = skeleton.stature / 1.75
    for seat in scene.support_regions().seats:
        rel = (pel - seat.center) @ seat.axes  # (F, 3) in (u, v, n)
        over = (np.abs(rel[:, 0]) <= seat.half_extent[0] + SEAT_MARGIN) & (
            np.abs(rel[:, 1]) <= seat.half_extent[1] + SEAT_MARGIN
        )
        out |= over & (rel[:, 2] >= 0.0) & (rel[:, 2] <= SEAT_HEIGHT * scale)
    return out


def no_interaction(
    skeleton: Skeleton, source_positions: ArrayLike, scene: Scene, distance: float = 0.15
) -> bool:
    """True when the source never comes near the furniture: no hand, forearm, pelvis or
    chest joint within ``distance`` (m, for a 1.75 m body) of a non-floor part, and the
    pelvis never sits."""
    from manipret.report.volume import furniture_of

    s = _pos(source_positions, "source_positions")
    furn = furniture_of(scene)
    if furn is None:
        return True
    roles = [r for r in ("left_hand", "right_hand", "left_forearm", "right_forearm", "pelvis",
                         "chest") if r in skeleton.roles]  # fmt: skip
    j = [skeleton.role(r) for r in roles]
    d = np.asarray(furn.closest_points(s[:, j].reshape(-1, 3).astype(np.float32)).distance)
    near = bool((d < distance * skeleton.stature / 1.75).any())
    return not near and not sitting_frames(skeleton, s, scene).any()
