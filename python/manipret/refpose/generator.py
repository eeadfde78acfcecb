"""The reference-pose generator (paper §2.2): an MLP plus FK/IK.

Inputs (per pose), as the paper has them — the task plane's position and normal, and the
angle between the hand's normal and the plane's normal — expressed in the workplace frame
(``forward`` from the user into the desk, ``up``):

``body_height`` (the skeleton's stature, m), ``task_height`` (front-edge height above the
floor, m), ``task_tilt`` (the plane's angle from horizontal, rad, positive when it rises away
from the user), ``seat_height`` (top of the seat above the floor, m; 0 when there is none and
the user stands), ``hand_normal_angle`` (rad): what decides a posture.

Outputs — the pelvis position, the feet relative to the pelvis, and the directions of the
trunk bones — in the same frame (lateral components are symmetric about zero and left out):

``pelvis_back`` (behind the front edge, m), ``pelvis_height`` (above the floor), per foot
``*_forward`` and ``*_down`` relative to the pelvis (these three / body height), the trunk as
two well-defined directions: ``chest_forward`` (the pelvis→neck direction) and
``head_forward`` (the neck→head direction), the forward component of each unit vector (they
lie in the sagittal plane: the up component follows). How the IK shares one trunk flexion
among the spine joints changes with the hands' reach and is not a function of the task
plane, so the generator predicts the flexion and shares it evenly itself.

:class:`ReferencePoseGenerator` turns predicted outputs into a full pose: the spine joints
between pelvis and neck share the chest's flexion evenly and the neck takes the head's, the
arms hang at the sides (FK); then the IK core puts the hands on the given contact points (top
priority), the feet and pelvis where predicted with the elbows below the shoulder–hand lines
(:mod:`manipret.body.posture`), pushes the body out of the target furniture when it is given
(:mod:`manipret.ik.penetration`), and the head looks at the work.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from manipret.body.gaze import aim_head
from manipret.body.posture import elbow_hints, hang_arms, turn_bone
from manipret.body.rotations import quat_from_axis_angle, quat_rotate
from manipret.body.skeleton import Skeleton
from manipret.constants import DEFAULT_HEIGHT, SEATED_PELVIS_HEIGHT, UP
from manipret.errors import InputError, ModelError
from manipret.ik.penetration import resolve_penetration
from manipret.ik.solve import solve_ik
from manipret.refpose.regressor import ReferencePoseRegressor
from manipret.scene.scene import Scene
from manipret.scene.workplace import workplace_of

__all__ = [
    "GENERATOR_INPUTS",
    "GENERATOR_OUTPUTS",
    "hand_normal_angle",
    "pose_features",
    "ReferencePoseGenerator",
]

GENERATOR_INPUTS: tuple[str, ...] = (
    "body_height",
    "task_height",
    "task_tilt",
    "seat_height",
    "hand_normal_angle",
)
GENERATOR_OUTPUTS: tuple[str, ...] = (
    "pelvis_back",
    "pelvis_height",
    "left_foot_forward",
    "left_foot_down",
    "right_foot_forward",
    "right_foot_down",
    "chest_forward",
    "head_forward",
)


def _spine_joints(sk: Skeleton) -> list[int]:
    """Joint indices strictly between the pelvis and the neck (the spine), pelvis side first."""
    pelvis, j = sk.role("pelvis"), int(sk.parents[sk.role("neck")])
    out = []
    while j >= 0 and j != pelvis:
        out.append(j)
        j = int(sk.parents[j])
    if j != pelvis:
        raise InputError("generator: the neck does not descend from the pelvis")
    return out[::-1]


def _forward_of(positions: NDArray, a: int, b: int, f: NDArray) -> NDArray[np.float64]:
    d = positions[:, b] - positions[:, a]
    d = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
    return np.asarray(d @ f, dtype=np.float64)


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
    seat_height: float = 0.0,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Generator inputs ``(n, 5)`` and outputs ``(n, 8)`` of poses at one workplace.

    positions : (n, J, 3) world joints (m); globals_ : (n, J, 4) world rotations; edge,
    forward, normal : (3,) the workplace frame (see :class:`manipret.scene.workplace.Workplace`);
    seat_height : seat top above the floor, m (0: standing)."""
    sk = skeleton
    h = sk.stature
    n = positions.shape[0]
    f = forward / np.linalg.norm(forward)
    angle = 0.5 * (
        hand_normal_angle(globals_[:, sk.role("left_hand")], normal)
        + hand_normal_angle(globals_[:, sk.role("right_hand")], normal)
    )
    x = _inputs(h, edge, f, normal, floor, seat_height, angle, n)
    pelvis = positions[:, sk.role("pelvis")]
    # The pelvis's distance behind the edge is set by the furniture (where the chair stands,
    # how close one stands), not by body size: it stays in metres.
    cols = [(edge - pelvis) @ f, (pelvis[:, 1] - floor) / h]
    for foot in ("left_foot", "right_foot"):
        d = positions[:, sk.role(foot)] - pelvis
        cols += [(d @ f) / h, -d[:, 1] / h]
    neck = sk.role("neck")
    cols.append(_forward_of(positions, sk.role("pelvis"), neck, f))
    cols.append(_forward_of(positions, neck, sk.role("head"), f))
    return x, np.stack(cols, axis=1)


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


def _seat_of(scene: Scene) -> NDArray[np.float64] | None:
    """Top centre of the scene's primary seat (m), or ``None`` (standing)."""

    seat = workplace_of(scene).seat
    return None if seat is None else np.asarray(seat, dtype=np.float64)


def _feet_clear_of_seat(
    sk: Skeleton, foot: str, pelvis: NDArray, ankle: NDArray, f: NDArray, seat_top: float
) -> NDArray[np.float64]:
    """Ankle targets ``(n, 3)`` that keep the thigh between a seat's top and the hip.

    With the knee bent forward, an ankle close under the seat drops the knee below the seat
    (a short person on a high seat) or raises it above the hip (a tall one on a low seat):
    such an ankle moves forward, with the knee at the nearest allowed height, and hangs from
    it when the shin cannot reach the floor."""
    thigh = sk.parents[sk.parents[sk.role(foot)]]
    knee = sk.parents[sk.role(foot)]
    l1 = float(np.linalg.norm(sk.offsets[knee]))
    l2 = float(np.linalg.norm(sk.offsets[sk.role(foot)]))
    hip_y = pelvis[:, 1] + float(sk.offsets[thigh, 1])
    fwd = (ankle - pelvis) @ f
    drop = ankle[:, 1] - hip_y
    d = np.clip(np.hypot(fwd, drop), 1e-6, l1 + l2)
    a1 = np.arccos(np.clip((l1 * l1 + d * d - l2 * l2) / (2 * l1 * d), -1.0, 1.0))
    knee_y = hip_y + l1 * np.sin(np.arctan2(drop, fwd) + a1)
    # The knee stays between just above the seat and the hip's height: higher, the hip flexes
    # past its limit (a tall person on a low seat) and the IK lifts the pelvis off the seat.
    want = np.clip(knee_y, seat_top + 0.06, np.maximum(hip_y, seat_top + 0.06))
    low = np.abs(knee_y - want) > 1e-6
    if not low.any():
        return np.asarray(ankle, dtype=np.float64)
    knee_fwd = np.sqrt(np.maximum(l1 * l1 - (hip_y - want) ** 2, 0.0))
    down = np.minimum(0.98 * l2, want - ankle[:, 1])
    ahead = knee_fwd + np.sqrt(np.maximum(l2 * l2 - down * down, 0.0))
    out = np.array(ankle, dtype=np.float64)
    moved = ankle + np.outer(ahead - fwd, f)
    moved[:, 1] = want - down
    out[low] = moved[low]
    return out


def _inputs(
    body_height: float,
    edge: NDArray,
    f: NDArray,
    normal: NDArray,
    floor: float,
    seat_height: float,
    angle: NDArray | float,
    n: int,
) -> NDArray[np.float64]:
    """Generator inputs ``(n, len(GENERATOR_INPUTS))`` of ``n`` problems at one workplace
    (``f``: unit horizontal forward; ``angle``: hand–plane normal angle, rad)."""
    tilt = float(np.arctan2(-(normal @ f), normal[1]))  # rises away from the user: > 0
    return np.column_stack(
        [
            np.full(n, body_height),
            np.full(n, edge[1] - floor),
            np.full(n, tilt),
            np.full(n, seat_height),
            np.broadcast_to(np.asarray(angle, dtype=np.float64), (n,)),
        ]
    )


def _trunk(
    sk: Skeleton, y: NDArray, pelvis: NDArray, f: NDArray
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """The start pose ``(rotations (n, J, 4), positions (n, J, 3))`` float32: facing ``f``,
    the spine joints share the chest's flexion evenly (each swings its share of the remaining
    arc), the neck takes the head's, the arms hang at the sides."""
    n = pelvis.shape[0]
    yaw = np.arctan2(f[0], f[2])
    rot = np.asarray(sk.rest_rotations(n), dtype=np.float64)
    pel, neck, head = sk.role("pelvis"), sk.role("neck"), sk.role("head")
    rot[:, pel] = quat_from_axis_angle(np.broadcast_to(UP, (n, 3)), np.full(n, yaw))
    spine = _spine_joints(sk)
    for joints, (a, b), col in (
        (spine, (pel, neck), 6),
        ([neck], (neck, head), 7),
    ):
        fk = np.clip(y[:, col, None], -0.99, 0.99)
        want = fk * f + np.sqrt(1.0 - fk * fk) * UP
        for k, j in enumerate(joints):
            rot = turn_bone(sk, rot, pelvis, j, a, b, want, share=1.0 / (len(joints) - k))
    rot = hang_arms(sk, rot, pelvis, f)
    rot32 = rot.astype(np.float32)
    return rot32, sk.forward(rot32, pelvis.astype(np.float32))


def _leg_targets(
    sk: Skeleton,
    y: NDArray,
    pelvis: NDArray,
    pos: NDArray,
    f: NDArray,
    floor: float,
    seat: NDArray | None,
    targets: dict[str, NDArray],
    priorities: dict[str, int],
) -> None:
    """Ankles where the outputs put them (kept clear of a seat), toes on the floor ahead of
    them: soft targets (priority 1) added to ``targets``/``priorities``. ``pos`` (n, J, 3) is
    the hanging-arms start pose; lengths in m."""
    n, h = pelvis.shape[0], sk.stature
    left = np.cross(UP, f)
    hip_w = abs(float(sk.offsets[sk.role("left_thigh"), 0]))
    ankle = float(pos[0, sk.role("left_foot"), 1] - pos[0, :, 1].min()) if n else 0.0
    for k, (foot, side) in enumerate((("left_foot", 1.0), ("right_foot", -1.0))):
        ft = pelvis + np.outer(y[:, 2 + 2 * k] * h, f) + side * (hip_w * 1.6) * left
        ft[:, 1] = floor + max(ankle, 0.02)
        if seat is not None:
            ft = _feet_clear_of_seat(sk, foot, pelvis, ft, f, float(seat[1]))
        targets[foot] = ft
        priorities[foot] = 1
    # Toes on the floor ahead of the ankles keep the feet flat.
    for foot, toe in (("left_foot", "left_toe"), ("right_foot", "right_toe")):
        if toe in sk.roles:
            reach = float(np.linalg.norm(sk.offsets[sk.role(toe)]))
            tt = targets[foot] + reach * 0.97 * f
            tt[:, 1] = targets[foot][:, 1] - max(ankle, 0.02) + 0.015  # a dangling foot too
            targets[toe], priorities[toe] = tt, 1


def _fingertip_targets(
    sk: Skeleton,
    pts: Mapping[str, NDArray],
    edge: NDArray,
    f: NDArray,
    normal: NDArray,
    n: int,
    targets: dict[str, NDArray],
    priorities: dict[str, int],
) -> None:
    """Fingertips just above the work surface, ahead of each hand's contact point: soft
    targets (priority 1) that keep the fingers out of the desk."""
    depth_axis = f - (f @ normal) * normal
    depth_axis /= np.linalg.norm(depth_axis)
    for hand, end in (("left_hand", "left_hand_end"), ("right_hand", "right_hand_end")):
        if hand in pts and end in sk.roles:
            reach = float(np.linalg.norm(sk.offsets[sk.role(end)]))
            base = np.broadcast_to(pts[hand], (n, 3))
            lift = (base - edge) @ normal  # the hand's height above the surface
            tip = base + reach * 0.95 * depth_axis - np.outer(lift - 0.015, normal)
            targets[end], priorities[end] = tip, 1


class ReferencePoseGenerator:
    """MLP (one hidden layer of five cells) + FK/IK: a natural pose for a target task plane."""

    def __init__(
        self, regressor: ReferencePoseRegressor | None = None, seed: int = 0, n_init: int = 1
    ) -> None:
        self.regressor = regressor or ReferencePoseRegressor(seed=seed, n_init=n_init)

    # ------------------------------------------------------------------ training and files

    def fit(self, x: NDArray, y: NDArray) -> ReferencePoseGenerator:
        """Fit on inputs ``(n, 5)`` and outputs ``(n, 8)`` from :func:`pose_features`."""
        self.regressor.fit(x, y, input_names=GENERATOR_INPUTS, output_names=GENERATOR_OUTPUTS)
        return self

    def score(self, x: NDArray, y: NDArray) -> float:
        """Held-out R² (mean over outputs)."""
        return float(self.regressor.score(x, y))

    def save(self, path: str | Path) -> None:
        self.regressor.save(path)

    @staticmethod
    def _checked(reg: ReferencePoseRegressor, where: str) -> ReferencePoseRegressor:
        # A regressor fitted for another output layout would be silently misread.
        ins, outs = tuple(reg.input_names_), tuple(reg.output_names_)
        if ins != GENERATOR_INPUTS or outs != GENERATOR_OUTPUTS:
            raise ModelError(
                f"{where}: generator columns {ins} -> {outs} do not match this version's "
                f"{GENERATOR_INPUTS} -> {GENERATOR_OUTPUTS}; retrain with `manipret train`"
            )
        return reg

    @classmethod
    def load(cls, path: str | Path) -> ReferencePoseGenerator:
        return cls(cls._checked(ReferencePoseRegressor.load(path), str(path)))

    @classmethod
    def default(cls) -> ReferencePoseGenerator:
        """The generator that ships with the package (trained by ``manipret train``)."""
        return cls(cls._checked(ReferencePoseRegressor.default(), "default generator"))

    # ------------------------------------------------------------------------- generation

    def predict(self, x: NDArray) -> NDArray[np.float64]:
        """Outputs ``(n, 8)`` for inputs ``(n, 5)``."""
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
        seat_height: float | None = None,
    ) -> tuple[NDArray[np.float32], NDArray[np.float32], dict[str, NDArray[np.float32]]]:
        """Reference poses for ``n`` problems at one target workplace.

        edge, forward, normal : (3,) the target workplace frame; floor : height, m.
        hands : ``{"left_hand": (n, 3), "right_hand": (n, 3)}`` contact points (m); either
        may be missing (that hand then hangs where the posture puts it).
        lateral : (n,) offset of the pelvis to the user's left of the edge midpoint, m
        (default: under the hands' midpoint).
        scene : the target furniture; when given, the body is pushed out of it
        (:func:`manipret.ik.penetration.resolve_penetration`).
        seat_height : the seat's top above the floor, m, 0 for none (default: the scene's
        primary seat, else 0).
        Returns ``(rotations (n, J, 4), root_positions (n, 3), residuals)``.
        """
        sk = skeleton
        h = sk.stature
        pts = {k: np.atleast_2d(np.asarray(v, dtype=np.float64)) for k, v in hands.items()}
        if not pts:
            raise InputError("generate: at least one hand contact point is needed")
        n = max(v.shape[0] for v in pts.values())
        f = np.asarray(forward, dtype=np.float64)
        f = f - f[1] * UP
        f /= np.linalg.norm(f)
        left = np.cross(UP, f)
        normal = np.asarray(normal, dtype=np.float64)
        seat = _seat_of(scene) if scene is not None else None
        if seat_height is None:
            seat_height = 0.0 if seat is None else float(seat[1] - floor)
        y = self.predict(_inputs(h, edge, f, normal, floor, seat_height, hand_normal_angle, n))
        mid = np.mean([np.broadcast_to(v, (n, 3)) for v in pts.values()], axis=0)
        lat = (
            (mid - edge) @ left
            if np.isscalar(lateral) and lateral == 0.0
            else np.broadcast_to(lateral, (n,))
        )
        pelvis = edge + np.outer(lat, left) - np.outer(y[:, 0], f)
        pelvis[:, 1] = floor + y[:, 1] * h
        if seat is not None:
            # Sitting on a real seat: the pelvis rests on its top as in the training data
            # (SEATED_PELVIS_HEIGHT for a 1.75 m body). The predicted height is a mean over body
            # sizes and would sink a short person into the seat or float a tall one above it.
            pelvis[:, 1] = seat[1] + SEATED_PELVIS_HEIGHT * h / DEFAULT_HEIGHT

        rot32, pos = _trunk(sk, y, pelvis, f)
        targets: dict[str, NDArray] = {"pelvis": pelvis}
        priorities: dict[str, int] = {"pelvis": 1}
        _leg_targets(sk, y, pelvis, pos, f, floor, seat, targets, priorities)
        _fingertip_targets(sk, pts, edge, f, normal, n, targets, priorities)
        for role in ("chest", "neck"):
            targets[role] = pos[:, sk.role(role)]
            priorities[role] = 2
        for hand_name, v in pts.items():
            targets[hand_name] = np.broadcast_to(v, (n, 3))
            priorities[hand_name] = 0
        # Elbows below the shoulder-hand line, as in the training poses (soft, half weight).
        weights: dict[str, NDArray] = {}
        for elbow, (_, t) in elbow_hints(sk, pos, targets).items():
            targets[elbow], priorities[elbow], weights[elbow] = t, 1, np.full(n, 0.5)
        res = solve_ik(
            sk,
            targets,
            orientations=dict(hand_orientations) if hand_orientations else None,
            priorities=priorities,
            weights=weights,
            reference=(rot32, pelvis.astype(np.float32)),
            init=init if init is not None else (rot32, pelvis.astype(np.float32)),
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
                weights=weights,
            )
            residuals = _residuals(sk, rot_out, root_out, pts, n)
        else:
            residuals = res.residuals
        rot_out = aim_head(sk, rot_out, root_out, mid)
        return rot_out, root_out, residuals
