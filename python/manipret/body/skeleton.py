"""The skeleton: joint names, hierarchy, rest offsets, joint limits and semantic roles.

See :mod:`manipret.body.rotations` for the conventions (Y up, metres, xyzw, limits on
``R = Rz(z)·Ry(y)·Rx(x)``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from functools import cached_property
from typing import Literal, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

from manipret import _core, kernels
from manipret.body.roles import find_roles
from manipret.checks import real_array
from manipret.constants import MAX_COORDINATE
from manipret.errors import InputError, SkeletonError

__all__ = ["Skeleton", "SEGMENT_RATIOS"]

_PI = float(np.pi)

#: Segment lengths as fractions of body height (after Drillis & Contini / Winter,
#: "Biomechanics and Motor Control of Human Movement", fig. 4.1), used by Skeleton.default.
SEGMENT_RATIOS: dict[str, float] = {
    "pelvis_height": 0.550,  # Hips joint above the floor in the rest pose
    "hip_drop": 0.020,  # hip joint centres below the Hips joint
    "hip_half_width": 0.052,  # hip joint centre from the midline
    "thigh": 0.245,
    "shin": 0.246,
    "ankle_height": 0.039,
    "foot_forward": 0.100,  # ankle → ball of the foot, along +Z
    "toe": 0.045,
    "spine": 0.050,
    "spine1": 0.070,
    "spine2": 0.070,
    "neck": 0.085,
    "head": 0.050,
    "head_end": 0.125,
    "clavicle_up": 0.070,
    "clavicle_out": 0.020,
    "shoulder_half_width": 0.110,
    "upper_arm": 0.186,
    "forearm": 0.146,
    "hand": 0.108,
}

# (name, parent, role) of the default humanoid; end sites last in each chain.
_DEFAULT_JOINTS: tuple[tuple[str, str | None, str | None], ...] = (
    ("Hips", None, "pelvis"),
    ("Spine", "Hips", "spine"),
    ("Spine1", "Spine", None),
    ("Spine2", "Spine1", "chest"),
    ("Neck", "Spine2", "neck"),
    ("Head", "Neck", "head"),
    ("HeadEnd", "Head", "head_end"),
    ("LeftShoulder", "Spine2", "left_shoulder"),
    ("LeftArm", "LeftShoulder", "left_upper_arm"),
    ("LeftForeArm", "LeftArm", "left_forearm"),
    ("LeftHand", "LeftForeArm", "left_hand"),
    ("LeftHandEnd", "LeftHand", "left_hand_end"),
    ("RightShoulder", "Spine2", "right_shoulder"),
    ("RightArm", "RightShoulder", "right_upper_arm"),
    ("RightForeArm", "RightArm", "right_forearm"),
    ("RightHand", "RightForeArm", "right_hand"),
    ("RightHandEnd", "RightHand", "right_hand_end"),
    ("LeftUpLeg", "Hips", "left_thigh"),
    ("LeftLeg", "LeftUpLeg", "left_shin"),
    ("LeftFoot", "LeftLeg", "left_foot"),
    ("LeftToeBase", "LeftFoot", "left_toe"),
    ("LeftToeEnd", "LeftToeBase", None),
    ("RightUpLeg", "Hips", "right_thigh"),
    ("RightLeg", "RightUpLeg", "right_shin"),
    ("RightFoot", "RightLeg", "right_foot"),
    ("RightToeBase", "RightFoot", "right_toe"),
    ("RightToeEnd", "RightToeBase", None),
)
_END_SITES = {"HeadEnd", "LeftHandEnd", "RightHandEnd", "LeftToeEnd", "RightToeEnd"}

#: How far ``|q|²`` of a rotation given to :meth:`Skeleton.forward` may be from 1.
UNIT_TOLERANCE = 2e-3


def _default_limits(name: str) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """Euler-box limits (x, y, z) in radians for a default joint (T-pose rest, facing +Z).

    Signs follow the rest pose: +x bends the trunk forward, -x flexes the hip, +x the knee;
    the left arm lies along +X, so -z lowers it and -y swings it forward (mirrored on the right).
    """
    side = 1.0 if name.startswith("Left") else -1.0
    base = name.removeprefix("Left").removeprefix("Right")
    if name == "Hips":
        return (-_PI, -_PI, -_PI), (_PI, _PI, _PI)
    if name in _END_SITES:
        return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    table: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
        "Spine": ((-0.40, -0.40, -0.35), (0.60, 0.40, 0.35)),
        "Spine1": ((-0.40, -0.40, -0.35), (0.60, 0.40, 0.35)),
        "Spine2": ((-0.40, -0.40, -0.35), (0.60, 0.40, 0.35)),
        "Neck": ((-0.60, -0.70, -0.50), (0.70, 0.70, 0.50)),
        "Head": ((-0.60, -0.80, -0.40), (0.60, 0.80, 0.40)),
        "Shoulder": ((-0.30, -0.35, -0.30), (0.30, 0.35, 0.30)),
        "Arm": ((-1.50, -2.00, -1.70), (1.50, 0.80, 1.50)),
        "ForeArm": ((-1.60, -2.60, 0.0), (1.60, 0.0, 0.0)),
        "Hand": ((-0.40, -0.60, -1.20), (0.40, 0.60, 1.20)),
        "UpLeg": ((-2.20, -0.70, -0.40), (0.50, 0.70, 0.90)),
        "Leg": ((0.0, 0.0, 0.0), (2.50, 0.0, 0.0)),
        "Foot": ((-0.80, -0.30, -0.40), (0.80, 0.30, 0.40)),
        "ToeBase": ((-0.60, 0.0, 0.0), (0.60, 0.0, 0.0)),
    }
    lo, hi = table[base]
    if side < 0 and base in ("Arm", "ForeArm", "UpLeg", "Hand", "Shoulder", "Foot"):
        # Mirror through the sagittal (YZ) plane: y and z angles change sign, so bounds swap.
        lo, hi = (lo[0], -hi[1], -hi[2]), (hi[0], -lo[1], -lo[2])
    return lo, hi


class Skeleton:
    """A joint hierarchy with rest offsets, joint limits and semantic roles.

    Attributes
    ----------
    names : tuple of J joint names (end sites included, as joints with zero limits).
    parents : (J,) int32, ``parents[0] == -1`` and ``parents[j] < j``.
    offsets : (J, 3) float32, rest offset of each joint from its parent, metres.
    lower, upper : (J, 3) float32, joint-limit box on ``(x, y, z)`` Euler angles, radians
        (``R = Rz(z)·Ry(y)·Rx(x)``).
    end_sites : (J,) bool, true for BVH End Sites (no rotation channels).
    roles : ``{role: joint_name}`` (see :mod:`manipret.body.roles`).
    channels : per joint, the BVH channel names in file order (``None`` for the default
        ``Xposition Yposition Zposition Zrotation Yrotation Xrotation`` root and
        ``Zrotation Yrotation Xrotation`` elsewhere); kept so that files round-trip.
    """

    def __init__(
        self,
        names: Sequence[str],
        parents: ArrayLike,
        offsets: ArrayLike,
        lower: ArrayLike | None = None,
        upper: ArrayLike | None = None,
        *,
        end_sites: ArrayLike | None = None,
        roles: Mapping[str, str] | None = None,
        channels: Sequence[Sequence[str]] | None = None,
        find: bool = True,
    ) -> None:
        self.names: tuple[str, ...] = tuple(str(n) for n in names)
        j = len(self.names)
        if len(set(self.names)) != j:
            dup = sorted({n for n in self.names if self.names.count(n) > 1})
            raise SkeletonError(f"skeleton: duplicate joint names {dup}")
        self.parents: NDArray[np.int32] = np.asarray(parents, dtype=np.int32).reshape(-1)
        self.offsets: NDArray[np.float32] = np.ascontiguousarray(
            real_array(offsets, "skeleton: offsets")
        )
        if not (np.abs(self.offsets) <= MAX_COORDINATE).all():
            raise SkeletonError(f"skeleton: offsets: an offset is over {MAX_COORDINATE:g} m")
        if self.parents.shape != (j,) or self.offsets.shape != (j, 3):
            raise SkeletonError(
                f"skeleton: {j} names, parents {self.parents.shape}, offsets {self.offsets.shape}; "
                "expected (J,) and (J, 3)"
            )
        full = np.full((j, 3), _PI, dtype=np.float32)
        self.lower = np.ascontiguousarray(-full if lower is None else lower, dtype=np.float32)
        self.upper = np.ascontiguousarray(full if upper is None else upper, dtype=np.float32)
        self.end_sites: NDArray[np.bool_] = (
            np.zeros(j, dtype=bool) if end_sites is None else np.asarray(end_sites, dtype=bool)
        )
        self.channels: tuple[tuple[str, ...], ...] | None = (
            None if channels is None else tuple(tuple(c) for c in channels)
        )
        try:
            self._core = _core.CoreSkeleton(self.parents, self.offsets, self.lower, self.upper)
        except ValueError as e:
            raise SkeletonError(str(e)) from None
        self.roles: dict[str, str] = find_roles(self.names, roles) if find else dict(roles or {})

    # ----------------------------------------------------------------------------- building

    @classmethod
    def default(
        cls, height: float = 1.75, proportions: Mapping[str, float] | None = None
    ) -> Skeleton:
        """The default humanoid of DESIGN.md §3.1, ``height`` metres tall, T-pose facing +Z.

        ``proportions`` scales individual entries of :data:`SEGMENT_RATIOS`
        (``{"thigh": 1.05, "upper_arm": 0.97}``): ten such variations are ten participants.
        """
        if not (0.5 <= height <= 2.5):
            raise SkeletonError(f"Skeleton.default: height {height} m is outside 0.5–2.5 m")
        r = dict(SEGMENT_RATIOS)
        for k, v in (proportions or {}).items():
            if k not in r:
                raise SkeletonError(
                    f"Skeleton.default: unknown proportion {k!r}; known: {sorted(r)}"
                )
            r[k] *= float(v)
        h = float(height)
        o: dict[str, tuple[float, float, float]] = {
            "Hips": (0.0, 0.0, 0.0),
            "Spine": (0.0, r["spine"], 0.0),
            "Spine1": (0.0, r["spine1"], 0.0),
            "Spine2": (0.0, r["spine2"], 0.0),
            "Neck": (0.0, r["neck"], 0.0),
            "Head": (0.0, r["head"], 0.0),
            "HeadEnd": (0.0, r["head_end"], 0.0),
        }
        for side, sx in (("Left", 1.0), ("Right", -1.0)):
            o[f"{side}Shoulder"] = (sx * r["clavicle_out"], r["clavicle_up"], 0.0)
            o[f"{side}Arm"] = (sx * r["shoulder_half_width"], 0.0, 0.0)
            o[f"{side}ForeArm"] = (sx * r["upper_arm"], 0.0, 0.0)
            o[f"{side}Hand"] = (sx * r["forearm"], 0.0, 0.0)
            o[f"{side}HandEnd"] = (sx * r["hand"], 0.0, 0.0)
            o[f"{side}UpLeg"] = (sx * r["hip_half_width"], -r["hip_drop"], 0.0)
            o[f"{side}Leg"] = (0.0, -r["thigh"], 0.0)
            o[f"{side}Foot"] = (0.0, -r["shin"], 0.0)
            o[f"{side}ToeBase"] = (0.0, -0.75 * r["ankle_height"], r["foot_forward"])
            o[f"{side}ToeEnd"] = (0.0, 0.0, r["toe"])
        names = [n for n, _, _ in _DEFAULT_JOINTS]
        parents = [-1 if p is None else names.index(p) for _, p, _ in _DEFAULT_JOINTS]
        offsets = np.array([o[n] for n in names], dtype=np.float64) * h
        lims = [_default_limits(n) for n in names]
        roles = {role: n for n, _, role in _DEFAULT_JOINTS if role is not None}
        sk = cls(
            names,
            parents,
            offsets,
            [lo for lo, _ in lims],
            [hi for _, hi in lims],
            end_sites=[n in _END_SITES for n in names],
            roles=roles,
            find=False,
        )
        sk.rest_root = np.array([0.0, r["pelvis_height"] * h, 0.0], dtype=np.float32)
        sk.height = h
        return sk

    def with_stature(self, stature: float) -> Skeleton:
        """A copy whose :attr:`stature` is ``stature`` (m, the performer's standing height)
        instead of the rest-pose estimate. A BVH file has no field for it: a synthetic 1.75 m
        person written to BVH and read back is estimated at 1.84 m, and the stature scales
        the classifier's features, the capsules and the contact reach."""
        return self._copy(self.lower, self.upper, float(stature))

    def with_role_limits(self) -> Skeleton:
        """A copy whose joints that play a role get the default humanoid's joint limits for
        that role (other joints keep theirs). For loaded humanoids (CMU, Mixamo…) whose rest
        pose is, like the default's, a T-pose facing +Z with joint axes aligned to the world."""
        lower, upper = self.lower.copy(), self.upper.copy()
        by_role = {role: n for n, _, role in _DEFAULT_JOINTS if role is not None}
        for role, joint in self.roles.items():
            if role in by_role and role != "pelvis":
                lo, hi = _default_limits(by_role[role])
                lower[self.index(joint)], upper[self.index(joint)] = lo, hi
        return self._copy(lower, upper, self.height)

    def _copy(self, lower: NDArray, upper: NDArray, height: float | None) -> Skeleton:
        """This skeleton with joint limits ``lower``/``upper`` (J, 3) and ``height`` (m or
        None) instead of its own; names, offsets, roles, channels and rest root kept."""
        sk = Skeleton(
            self.names, self.parents, self.offsets, lower, upper,
            end_sites=self.end_sites, roles=self.roles, channels=self.channels, find=False,
        )  # fmt: skip
        sk.rest_root, sk.height = self.rest_root, height
        return sk

    # ----------------------------------------------------------------------------- queries

    rest_root: NDArray[np.float32] | None = None
    height: float | None = None

    @cached_property
    def stature(self) -> float:
        """Standing height, metres: ``height`` when known (the default skeleton), else the
        rest pose's vertical extent (root to head end) × 1.06, for the sole and the scalp."""
        if self.height is not None:
            return float(self.height)
        pos = self.forward(self.rest_rotations(), np.zeros(3, dtype=np.float32))
        return float(np.ptp(pos[:, 1]) * 1.06)

    def __len__(self) -> int:
        return len(self.names)

    def __repr__(self) -> str:
        return f"Skeleton({len(self)} joints, root {self.names[0]!r})"

    @cached_property
    def _index(self) -> dict[str, int]:
        return {n: i for i, n in enumerate(self.names)}

    def index(self, name: str) -> int:
        """Index of joint ``name``; raises :class:`SkeletonError` if there is none."""
        try:
            return self._index[name]
        except KeyError:
            raise SkeletonError(
                f"no joint named {name!r} in skeleton ({', '.join(self.names)})"
            ) from None

    def role(self, role: str) -> int:
        """Index of the joint that plays ``role`` (``"left_hand"``…)."""
        if role not in self.roles:
            raise SkeletonError(f"skeleton has no joint for role {role!r}")
        return self.index(self.roles[role])

    def lookup(self, key: str) -> int | None:
        """Index of the joint named ``key``, else of the joint playing role ``key``, else None."""
        if key in self._index:
            return self._index[key]
        return self._index.get(self.roles[key]) if key in self.roles else None

    def rest_rotations(self, frames: int | None = None) -> NDArray[np.float32]:
        """Identity local rotations, ``(J, 4)`` or ``(frames, J, 4)`` float32 xyzw."""
        shape = (len(self),) if frames is None else (frames, len(self))
        q = np.zeros((*shape, 4), dtype=np.float32)
        q[..., 3] = 1.0
        return q

    def clamp_to_limits(self, j: int, q: ArrayLike) -> NDArray[np.float64]:
        """Rotations ``q (..., 4)`` of joint ``j`` projected into its joint-limit box (their
        ``(x, y, z)`` Euler angles clamped, ``R = Rz·Ry·Rx``)."""
        from manipret.body.rotations import limits_euler, quat_from_euler

        e = np.clip(limits_euler(q), self.lower[j], self.upper[j])
        return quat_from_euler(e[..., ::-1], "ZYX")

    def bone_lengths(self) -> NDArray[np.float32]:
        """``(J,)`` float32 length of each joint's offset (0 for the root), metres."""
        return np.linalg.norm(self.offsets, axis=1).astype(np.float32)

    @overload
    def forward(
        self, rotations: ArrayLike, root_positions: ArrayLike, *, with_globals: Literal[False] = ...
    ) -> NDArray[np.float32]: ...
    @overload
    def forward(
        self, rotations: ArrayLike, root_positions: ArrayLike, *, with_globals: Literal[True]
    ) -> tuple[NDArray[np.float32], NDArray[np.float32]]: ...
    def forward(
        self,
        rotations: ArrayLike,
        root_positions: ArrayLike,
        *,
        with_globals: bool = False,
    ) -> NDArray[np.float32] | tuple[NDArray[np.float32], NDArray[np.float32]]:
        """Forward kinematics (Rust core, GIL released, parallel over poses).

        Parameters
        ----------
        rotations : (F, J, 4) or (J, 4) local rotations, xyzw.
        root_positions : (F, 3) or (3,) root positions, metres.
        with_globals : also return world rotations.

        Returns world positions ``(F, J, 3)`` float32 (``(J, 3)`` for a single pose), and
        with ``globals=True`` also world rotations ``(F, J, 4)`` xyzw.

        The core checks the poses (unit quaternions within :data:`UNIT_TOLERANCE`, root
        coordinates finite within ``MAX_COORDINATE``) inside its parallel loop; a refused
        input is examined here, serially, only to say what is wrong with it.
        """
        rot = _float32(rotations, "forward: rotations")
        root = _float32(root_positions, "forward: root_positions")
        single = rot.ndim == 2
        if single:
            rot, root = rot[None], root.reshape(1, 3)
        if rot.ndim != 3 or rot.shape[1:] != (len(self), 4) or root.shape != (rot.shape[0], 3):
            raise SkeletonError(
                f"forward: rotations {np.shape(rotations)} and root_positions {np.shape(root_positions)}; "
                f"expected (F, {len(self)}, 4) and (F, 3)"
            )
        core = kernels.core_of(self)
        if not isinstance(core, _core.CoreSkeleton):  # the twin checks nothing
            self._explain_refused(rotations, root_positions, rot, root)
        try:
            pos, glob = core.forward(np.ascontiguousarray(rot), np.ascontiguousarray(root))
        except InputError:
            self._explain_refused(rotations, root_positions, rot, root)
            raise  # refused at the tolerance's last bit only
        if single:
            pos, glob = pos[0], glob[0]
        return (pos, glob) if with_globals else pos

    def _explain_refused(
        self, rotations: ArrayLike, root_positions: ArrayLike, rot: NDArray, root: NDArray
    ) -> None:
        """Raise the error that says why :meth:`forward` refuses its input (``rotations``,
        ``root_positions`` as given; ``rot (F, J, 4)``, ``root (F, 3)`` as float32); return
        when it is fine."""
        real_array(rotations, "forward: rotations")
        real_array(root_positions, "forward: root_positions")
        norm2 = np.einsum("...i,...i->...", rot.astype(np.float64), rot.astype(np.float64))
        off = ~(np.abs(norm2 - 1.0) <= UNIT_TOLERANCE)
        if off.any():
            f, j = (int(i) for i in np.argwhere(off)[0])
            zero = int((norm2 < 1e-12).sum())
            raise SkeletonError(
                f"forward: rotations: {int(off.sum())} are not unit quaternions, {zero} of them "
                f"zero (first: frame {f}, joint {j} {self.names[j]!r}, |q|² = {norm2[f, j]:.3g}); "
                "give unit quaternions xyzw"
            )
        if not (np.abs(root) <= MAX_COORDINATE).all():
            raise SkeletonError(f"forward: root_positions: a value is over {MAX_COORDINATE:g} m")


def _float32(value: ArrayLike, name: str) -> NDArray[np.float32]:
    """A real numpy array as float32 without :func:`real_array`'s serial finiteness pass
    (:meth:`Skeleton.forward`'s core checks every value in parallel); anything else through
    :func:`real_array`."""
    if not isinstance(value, np.ndarray) or value.dtype.kind not in "biuf":
        return real_array(value, name)
    with np.errstate(over="ignore", invalid="ignore"):
        return value.astype(np.float32, copy=False)
