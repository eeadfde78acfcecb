"""The reference-pose generator (paper §2.2): an MLP plus FK/IK.

Inputs (per pose), as the paper has them — the task plane's position and normal, and the
angle between the hand's normal and the plane's normal — expressed in the workplace frame
(``forward`` from the user into the desk, ``up``) and in units of body height so that one
model serves people of any size:

``task_height`` (front-edge height above the floor / body height), ``normal_forward``,
``normal_up`` (the plane normal's components), ``hand_normal_angle`` (rad).

Outputs — the pelvis position, the feet relative to the pelvis, and the directions of the
trunk bones — in the same frame (lateral components are symmetric about zero and left out):

``pelvis_back`` (behind the front edge, m), ``pelvis_height`` (above the floor), per foot
``*_forward`` and ``*_down`` relative to the pelvis (these / body height), and per trunk bone
(the pelvis→head chain in five bones) the forward component of its unit direction (the
bones lie in the sagittal plane: the up component follows).

:class:`ReferencePoseGenerator` turns predicted outputs into a full pose: the trunk bones are
swung onto their directions (FK), then the IK core puts the hands on the given contact points
(top priority), the feet and pelvis where predicted, and the head looks at the work.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .errors import InputError
from .gaze import _shortest_arc, aim_head
from .ik import solve_ik
from .penetration import resolve_penetration
from .regressor import ReferencePoseRegressor
from .rotations import (
    limits_euler,
    quat_conjugate,
    quat_from_axis_angle,
    quat_from_euler,
    quat_multiply,
    quat_rotate,
)
from .scene import Scene
from .skeleton import Skeleton

__all__ = [
    "GENERATOR_INPUTS",
    "GENERATOR_OUTPUTS",
    "TRUNK_BONES",
    "hand_normal_angle",
    "pose_features",
    "ReferencePoseGenerator",
]

UP = np.array([0.0, 1.0, 0.0])
#: Number of trunk bones the generator predicts: the pelvis→head chain resampled to 5 bones.
TRUNK_BONES = 5
GENERATOR_INPUTS: tuple[str, ...] = (
    "task_height",
    "normal_forward",
    "normal_up",
    "hand_normal_angle",
)
GENERATOR_OUTPUTS: tuple[str, ...] = (
    "pelvis_back",
    "pelvis_height",
    "left_foot_forward",
    "left_foot_down",
    "right_foot_forward",
    "right_foot_down",
    *(f"trunk{k}_f" for k in range(TRUNK_BONES)),
)


def _trunk_chain(sk: Skeleton) -> list[int]:
    """Joint indices pelvis → head along the trunk: ``[pelvis, spine, spine1, chest, neck, head]``."""
    head = sk.role("head")
    chain = [head]
    while sk.parents[chain[-1]] >= 0:
        chain.append(int(sk.parents[chain[-1]]))
    chain = chain[::-1]
    if chain[0] != sk.role("pelvis"):
        raise InputError("generator: the head does not descend from the pelvis")
    # Keep exactly the five trunk bones: resample the chain if it is longer or shorter.
    idx = np.round(np.linspace(0, len(chain) - 1, TRUNK_BONES + 1)).astype(int)
    return [chain[i] for i in idx]


def hand_normal_angle(hand_global: NDArray, plane_normal: NDArray) -> NDArray[np.float64]:
    """Angle (rad) between the hand's normal and the plane normal (0 = palm flat on the plane).

    hand_global : (n, 4) world rotations of a hand. The palm of the default skeleton faces -Y
    at rest, so the back of the hand (local +Y) points along the plane normal when flat."""
    palm_up = quat_rotate(hand_global, np.array([0.0, 1.0, 0.0]))
    c = np.clip(np.sum(palm_up * plane_normal, axis=-1), -1.0, 1.0)
    return np.arccos(c)


def pose_features(
    skeleton: Skeleton,
    positions: NDArray,
    globals_: NDArray,
    edge: NDArray,
    forward: NDArray,
    normal: NDArray,
    floor: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Generator inputs ``(n, 4)`` and outputs ``(n, 11)`` of poses at one workplace.

    positions : (n, J, 3) world joints (m); globals_ : (n, J, 4) world rotations; edge,
    forward, normal : (3,) the workplace frame (see :class:`manipret.synth.Workplace`)."""
    sk = skeleton
    h = _body_height(sk)
    n = positions.shape[0]
    f = forward / np.linalg.norm(forward)
    task_h = np.full(n, edge[1] - floor)
    angle = 0.5 * (
        hand_normal_angle(globals_[:, sk.role("left_hand")], normal)
        + hand_normal_angle(globals_[:, sk.role("right_hand")], normal)
    )
    x = np.stack([task_h, np.full(n, normal @ f), np.full(n, normal[1]), angle], axis=1)
    pelvis = positions[:, sk.role("pelvis")]
    # The pelvis's distance behind the edge is set by the furniture (where the chair stands,
    # how close one stands), not by body size: it stays in metres.
    cols = [(edge - pelvis) @ f, (pelvis[:, 1] - floor) / h]
    for foot in ("left_foot", "right_foot"):
        d = positions[:, sk.role(foot)] - pelvis
        cols += [(d @ f) / h, -d[:, 1] / h]
    chain = _trunk_chain(sk)
    for a, b in zip(chain[:-1], chain[1:], strict=True):
        d = positions[:, b] - positions[:, a]
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        cols.append(d @ f)
    return x, np.stack(cols, axis=1)


def _body_height(sk: Skeleton) -> float:
    if sk.height is not None:
        return float(sk.height)
    # A skeleton read from a file: standing height from the rest pose.
    pos = sk.forward(sk.rest_rotations(), np.zeros(3, dtype=np.float32))
    return float(np.ptp(pos[:, 1]) * 1.06)


def _residuals(
    sk: Skeleton, rot: NDArray, root: NDArray, pts: Mapping[str, NDArray], n: int
) -> dict[str, NDArray[np.float32]]:
    pos = sk.forward(rot, root)
    return {
        k: np.linalg.norm(pos[:, sk.role(k)] - np.broadcast_to(v, (n, 3)), axis=1).astype(
            np.float32
        )
        for k, v in pts.items()
    }


def _clamp(sk: Skeleton, j: int, q: NDArray) -> NDArray[np.float64]:
    e = np.clip(limits_euler(q), sk.lower[j], sk.upper[j])
    return quat_from_euler(e[..., ::-1], "ZYX")


class ReferencePoseGenerator:
    """MLP (one hidden layer of five cells) + FK/IK: a natural pose for a target task plane."""

    def __init__(
        self, regressor: ReferencePoseRegressor | None = None, seed: int = 0, n_init: int = 1
    ) -> None:
        self.regressor = regressor or ReferencePoseRegressor(seed=seed, n_init=n_init)

    # ------------------------------------------------------------------ training and files

    def fit(self, x: NDArray, y: NDArray) -> ReferencePoseGenerator:
        """Fit on inputs ``(n, 4)`` and outputs ``(n, 11)`` from :func:`pose_features`."""
        self.regressor.fit(x, y, input_names=GENERATOR_INPUTS, output_names=GENERATOR_OUTPUTS)
        return self

    def score(self, x: NDArray, y: NDArray) -> float:
        """Held-out R² (mean over outputs)."""
        return float(self.regressor.score(x, y))

    def save(self, path: str | Path) -> None:
        self.regressor.save(path)

    @classmethod
    def load(cls, path: str | Path) -> ReferencePoseGenerator:
        return cls(ReferencePoseRegressor.load(path))

    @classmethod
    def default(cls) -> ReferencePoseGenerator:
        """The generator that ships with the package (trained by ``manipret train``)."""
        return cls(ReferencePoseRegressor.default())

    # ------------------------------------------------------------------------- generation

    def predict(self, x: NDArray) -> NDArray[np.float64]:
        """Outputs ``(n, 11)`` for inputs ``(n, 4)``."""
        return np.asarray(self.regressor.predict(np.asarray(x, dtype=np.float64)), dtype=np.float64)

    def generate(
        self,
        skeleton: Skeleton,
        edge: NDArray,
        forward: NDArray,
        normal: NDArray,
        floor: float,
        hands: Mapping[str, NDArray],
        *,
        hand_normal_angle: NDArray | float = 0.0,
        hand_orientations: Mapping[str, NDArray] | None = None,
        lateral: NDArray | float = 0.0,
        init: tuple[NDArray, NDArray] | None = None,
        scene: Scene | None = None,
    ) -> tuple[NDArray[np.float32], NDArray[np.float32], dict[str, NDArray[np.float32]]]:
        """Reference poses for ``n`` problems at one target workplace.

        edge, forward, normal : (3,) the target workplace frame; floor : height, m.
        hands : ``{"left_hand": (n, 3), "right_hand": (n, 3)}`` contact points (m); either
        may be missing (that hand then hangs where the posture puts it).
        lateral : (n,) offset of the pelvis to the user's left of the edge midpoint, m
        (default: under the hands' midpoint).
        scene : the target furniture; when given, the body is pushed out of it
        (:func:`manipret.penetration.resolve_penetration`).
        Returns ``(rotations (n, J, 4), root_positions (n, 3), residuals)``.
        """
        sk = skeleton
        h = _body_height(sk)
        pts = {k: np.atleast_2d(np.asarray(v, dtype=np.float64)) for k, v in hands.items()}
        if not pts:
            raise InputError("generate: at least one hand contact point is needed")
        n = max(v.shape[0] for v in pts.values())
        f = np.asarray(forward, dtype=np.float64)
        f = f - f[1] * UP
        f /= np.linalg.norm(f)
        left = np.cross(UP, f)
        normal = np.asarray(normal, dtype=np.float64)
        x = np.column_stack(
            [
                np.full(n, edge[1] - floor),
                np.full(n, normal @ f),
                np.full(n, normal[1]),
                np.broadcast_to(np.asarray(hand_normal_angle, dtype=np.float64), (n,)),
            ]
        )
        y = self.predict(x)
        mid = np.mean([np.broadcast_to(v, (n, 3)) for v in pts.values()], axis=0)
        lat = (
            (mid - edge) @ left
            if np.isscalar(lateral) and lateral == 0.0
            else np.broadcast_to(lateral, (n,))
        )
        pelvis = edge + np.outer(lat, left) - np.outer(y[:, 0], f)
        pelvis[:, 1] = floor + y[:, 1] * h

        # Trunk: swing each bone onto its predicted direction, pelvis first (facing forward).
        chain = _trunk_chain(sk)
        yaw = np.arctan2(f[0], f[2])
        rot = np.asarray(sk.rest_rotations(n), dtype=np.float64)
        rot[:, chain[0]] = quat_from_axis_angle(np.broadcast_to(UP, (n, 3)), np.full(n, yaw))
        for k, (a, b) in enumerate(zip(chain[:-1], chain[1:], strict=True)):
            fk = np.clip(y[:, 6 + k, None], -0.99, 0.99)
            want = fk * f + np.sqrt(1.0 - fk * fk) * UP
            want /= np.maximum(np.linalg.norm(want, axis=1, keepdims=True), 1e-9)
            pos, glob = sk.forward(
                rot.astype(np.float32), pelvis.astype(np.float32), with_globals=True
            )
            cur = pos[:, b] - pos[:, a]
            cur /= np.maximum(np.linalg.norm(cur, axis=1, keepdims=True), 1e-9)
            delta = _shortest_arc(cur, want)
            g = quat_multiply(delta, glob[:, a])
            parent = sk.parents[a]
            local = g if parent < 0 else quat_multiply(quat_conjugate(glob[:, parent]), g)
            rot[:, a] = local if parent < 0 else _clamp(sk, a, local)
        rot32 = rot.astype(np.float32)
        pos = sk.forward(rot32, pelvis.astype(np.float32))

        targets: dict[str, NDArray] = {"pelvis": pelvis}
        priorities: dict[str, int] = {"pelvis": 1}
        hip_w = abs(float(sk.offsets[sk.role("left_thigh"), 0]))
        ankle = float(pos[0, sk.role("left_foot"), 1] - pos[0, :, 1].min()) if n else 0.0
        for k, (foot, side) in enumerate((("left_foot", 1.0), ("right_foot", -1.0))):
            ft = pelvis + np.outer(y[:, 2 + 2 * k] * h, f) + side * (hip_w * 1.6) * left
            ft[:, 1] = floor + max(ankle, 0.02)
            targets[foot] = ft
            priorities[foot] = 1
        # Toes on the floor ahead of the ankles, fingertips just above the work surface:
        # soft targets that keep the feet flat and the fingers out of the desk.
        for foot, toe in (("left_foot", "left_toe"), ("right_foot", "right_toe")):
            if toe in sk.roles:
                reach = float(np.linalg.norm(sk.offsets[sk.role(toe)]))
                tt = targets[foot] + reach * 0.97 * f
                tt[:, 1] = floor + 0.015
                targets[toe], priorities[toe] = tt, 1
        depth_axis = f - (f @ normal) * normal
        depth_axis /= np.linalg.norm(depth_axis)
        for hand, end in (("left_hand", "left_hand_end"), ("right_hand", "right_hand_end")):
            if hand in pts and end in sk.roles:
                reach = float(np.linalg.norm(sk.offsets[sk.role(end)]))
                base = np.broadcast_to(pts[hand], (n, 3))
                lift = (base - edge) @ normal  # the hand's height above the surface
                tip = base + reach * 0.95 * depth_axis - np.outer(lift - 0.015, normal)
                targets[end], priorities[end] = tip, 1
        for role in ("chest", "neck"):
            targets[role] = pos[:, sk.role(role)]
            priorities[role] = 2
        for hand_name, v in pts.items():
            targets[hand_name] = np.broadcast_to(v, (n, 3))
            priorities[hand_name] = 0
        res = solve_ik(
            sk,
            targets,
            orientations=dict(hand_orientations) if hand_orientations else None,
            priorities=priorities,
            reference=(rot32, pelvis.astype(np.float32)),
            init=init if init is not None else (rot32, pelvis.astype(np.float32)),
            posture_weight=0.1,
        )
        rot_out, root_out = res.rotations, res.root_positions
        if scene is not None:
            rot_out, root_out = resolve_penetration(
                sk,
                rot_out,
                root_out,
                scene,
                targets,
                priorities,
                (rot32, pelvis.astype(np.float32)),
            )
            residuals = _residuals(sk, rot_out, root_out, pts, n)
        else:
            residuals = res.residuals
        rot_out = aim_head(sk, rot_out, root_out, mid)
        return rot_out, root_out, residuals
