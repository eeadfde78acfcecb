"""The body volume: one capsule per bone, radii scaled with the body's stature.

The same capsules serve the projected-area feature (classify), the penetration metric
(:mod:`manipret.report.volume`) and the pictures. A bone is a (parent, child) pair of joints
with a non-zero offset; its capsule is the set of points within its radius of the segment.

Radii (:data:`CAPSULE_RADII`, metres for a body :data:`~manipret.constants.DEFAULT_HEIGHT`
= 1.75 m tall, scaled by ``skeleton.stature / 1.75``) are looked up by the *body segment* of
the bone, found from the roles (:mod:`manipret.body.roles`):

* the bone's parent joint's role, without its side (``left_forearm`` → ``forearm``); a joint
  without a role (CMU's ``LHipJoint``, ``LowerBack``, ``Neck1``, the default rig's ``Spine1``)
  takes the role of its nearest ancestor that has one;
* a bone that ends at a thigh joint (``Hips → LeftUpLeg``, CMU ``LHipJoint → LeftUpLeg``) is
  the pelvis girdle: ``hip``;
* every bone below a hand joint (palm, fingers, thumb; CMU ``LeftFingerBase``,
  ``LeftHandIndex1``, ``LThumb``) is ``hand``; every bone below a toe joint is ``toe``;
* ``default`` for a bone none of the rules names (a joint with no role and no ancestor role).

The radii are thin, flesh-compressed values: a seated person's pelvis joint is about 9 cm
above the seat (the hip joints about 5 cm), a back against a backrest has its chest joint about
11 cm in front of it, a wrist on a desk 4 cm above it; a source pose in its own furniture
must not count as penetrating.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from manipret.body.skeleton import Skeleton
from manipret.constants import DEFAULT_HEIGHT
from manipret.errors import InputError

_T = TypeVar("_T")

__all__ = [
    "CAPSULE_RADII",
    "CAPSULE_SPACING",
    "FLOOR_AXIS_ONLY",
    "bone_segments",
    "body_capsules",
    "CapsuleSamples",
    "capsule_samples",
]

#: Capsule radius (m, for a body 1.75 m tall) of each body segment (see the module docstring).
CAPSULE_RADII: dict[str, float] = {
    "pelvis": 0.085,  # Hips → Spine / LowerBack: the lower torso
    "hip": 0.045,  # Hips → thigh joint: the pelvis girdle (hip joints ~5 cm above a seat)
    "spine": 0.10,
    "chest": 0.10,  # chest joint ~11 cm in front of a backrest
    "neck": 0.05,
    "head": 0.09,
    "shoulder": 0.05,
    "upper_arm": 0.045,
    "forearm": 0.035,
    "hand": 0.03,
    "thigh": 0.05,
    "shin": 0.04,
    "foot": 0.035,
    "toe": 0.025,
    "default": 0.05,
}

#: Body segments whose capsule meets the floor only through its axis: a capture's toe joints
#: stand 1–2 cm above the floor, thinner than any sole capsule (the penetration metric and the
#: whole-motion solve both use it).
FLOOR_AXIS_ONLY = ("thigh", "shin", "foot", "toe")

#: Largest distance (m) between consecutive samples along a bone in :func:`capsule_samples`.
CAPSULE_SPACING = 0.02


def _segment(skeleton: Skeleton, parent: int, child: int, role_of: dict[int, str]) -> str:
    """Body segment (a :data:`CAPSULE_RADII` key) of the bone ``parent → child``;
    ``role_of`` maps joint indices to their roles."""
    side = ("left_", "right_")
    if role_of.get(child, "").endswith("_thigh"):
        return "hip"
    j = parent
    while j >= 0 and j not in role_of:
        j = int(skeleton.parents[j])
    if j < 0:
        return "default"
    role = role_of[j]
    for s in side:
        role = role.removeprefix(s)
    if role in ("hand_end",):
        return "hand"
    if role == "hand" and j != parent:
        return "hand"  # below the hand joint: fingers
    if role == "toe":
        return "toe"
    if role in CAPSULE_RADII:
        return role
    return "default"


def _memo(skeleton: Skeleton, what: tuple, compute: Callable[[], _T]) -> _T:
    """``compute()``, kept on ``skeleton`` under ``what`` with everything it reads of the
    skeleton (names, parents, offsets, roles, stature: bytes and values) and returned again
    while those are unchanged. The skeleton's attributes are public and may be reassigned,
    so each call compares them (a few microseconds) instead of trusting the first result."""
    key = (
        what, skeleton.names, skeleton.parents.dtype.str, skeleton.parents.tobytes(),
        skeleton.offsets.dtype.str, skeleton.offsets.tobytes(),
        tuple(skeleton.roles.items()), skeleton.stature,
    )  # fmt: skip
    store: dict[tuple, tuple[tuple, Any]] = skeleton.__dict__.setdefault("_capsule_memo", {})
    hit = store.get(what)
    if hit is not None and hit[0] == key:
        return hit[1]
    out = compute()
    store[what] = (key, out)
    return out


def bone_segments(skeleton: Skeleton) -> tuple[NDArray[np.int32], list[str]]:
    """Bones ``(B, 2)`` int32 (parent, child), in child-joint order, and each bone's body
    segment name (a key of :data:`CAPSULE_RADII`). Found once per skeleton (:func:`_memo`);
    each call returns its own copies."""
    bones, names = _memo(skeleton, ("bone_segments",), lambda: _bone_segments(skeleton))
    return bones.copy(), list(names)


def _bone_segments(skeleton: Skeleton) -> tuple[NDArray[np.int32], list[str]]:
    """:func:`bone_segments`, computed."""
    bones, names = [], []
    role_of = {skeleton.index(j): r for r, j in skeleton.roles.items()}
    for c, p in enumerate(skeleton.parents):
        if p < 0 or np.linalg.norm(skeleton.offsets[c]) < 1e-4:
            continue
        bones.append((int(p), c))
        names.append(_segment(skeleton, int(p), c, role_of))
    return np.asarray(bones, dtype=np.int32).reshape(-1, 2), names


def body_capsules(skeleton: Skeleton) -> tuple[NDArray[np.int32], NDArray[np.float32]]:
    """Bones ``(B, 2)`` int32 (parent, child) and capsule radii ``(B,)`` float32 in metres."""
    bones, names = bone_segments(skeleton)
    h = skeleton.stature / DEFAULT_HEIGHT
    radii = np.array([CAPSULE_RADII[n] * h for n in names], dtype=np.float32)
    return bones, radii


@dataclass(frozen=True)
class CapsuleSamples:
    """Points along every bone axis, each with its capsule's radius.

    parent, child : (S,) int64 joint indices of the sample's bone; t : (S,) float64 in [0, 1]
    from parent to child; radius : (S,) float64 metres; bone : (S,) int64 index into the
    bones of :func:`body_capsules`; bones : (B, 2) int32; segments : (B,) segment names.
    """

    parent: NDArray[np.int64]
    child: NDArray[np.int64]
    t: NDArray[np.float64]
    radius: NDArray[np.float64]
    bone: NDArray[np.int64]
    bones: NDArray[np.int32]
    segments: tuple[str, ...]

    def __len__(self) -> int:
        return len(self.t)

    def points(self, positions: ArrayLike) -> NDArray[np.float64]:
        """Sample positions ``(F, S, 3)`` float64 metres from joint positions ``(F, J, 3)``."""
        p = np.asarray(positions, dtype=np.float64)
        if p.ndim != 3 or p.shape[-1] != 3:
            raise InputError(f"positions: shape {p.shape}, expected (F, J, 3)")
        a, b = p[:, self.parent], p[:, self.child]
        return a + (b - a) * self.t[None, :, None]


def capsule_samples(skeleton: Skeleton, spacing: float = CAPSULE_SPACING) -> CapsuleSamples:
    """Samples along each bone, both ends included, at most ``spacing`` metres apart (a bone
    of length ``L`` gets ``ceil(L / spacing) + 1`` evenly spaced samples). Found once per
    skeleton and spacing (:func:`_memo`); each call returns its own copies of the arrays."""
    if not spacing > 0:
        raise InputError(f"capsule spacing must be > 0, got {spacing}")
    cs = _memo(skeleton, ("capsule_samples", type(spacing), spacing),
               lambda: _capsule_samples(skeleton, spacing))  # fmt: skip
    return CapsuleSamples(
        cs.parent.copy(), cs.child.copy(), cs.t.copy(), cs.radius.copy(), cs.bone.copy(),
        cs.bones.copy(), cs.segments,
    )  # fmt: skip


def _capsule_samples(skeleton: Skeleton, spacing: float) -> CapsuleSamples:
    """:func:`capsule_samples`, computed."""
    bones, radii = body_capsules(skeleton)
    _, names = bone_segments(skeleton)
    length = skeleton.bone_lengths()
    par, chi, ts, rs, bs = [], [], [], [], []
    for k, (p, c) in enumerate(bones):
        n = int(np.ceil(float(length[c]) / spacing)) + 1
        t = np.linspace(0.0, 1.0, max(n, 2))
        par.append(np.full(len(t), p))
        chi.append(np.full(len(t), c))
        ts.append(t)
        rs.append(np.full(len(t), float(radii[k])))
        bs.append(np.full(len(t), k))

    def cat(x: list, dtype: type) -> NDArray:
        return np.concatenate(x).astype(dtype) if x else np.zeros(0, dtype=dtype)

    return CapsuleSamples(
        cat(par, np.int64), cat(chi, np.int64), cat(ts, np.float64), cat(rs, np.float64),
        cat(bs, np.int64), bones, tuple(names),
    )  # fmt: skip
