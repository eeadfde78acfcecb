"""Synthetic human–desk interaction data (no captured data comes with the paper).

Seated and standing poses of the paper's **12 interaction types** at any workplace, built by
rules with natural random variation and solved by the IK core:

* manipulating: ``typing``, ``writing``, ``reading``, ``mouse``, ``handling``, ``eating``;
* not manipulating: ``leaning_back``, ``elbow_rest``, ``phone_call``, ``stretching``,
  ``looking_away``, ``head_rest`` (an elbow may rest on the desk, the eyes are elsewhere).

A :class:`Workplace` says where the work surface and the seat are; :func:`workplace_of` reads
it off a :class:`~manipret.scene.scene.Scene`, and :func:`synthetic_workplace` builds procedural
furniture (desk heights at equal intervals, tilted tops, chairs, stools). A pose is placed in
the workplace's frame: ``forward`` points from the user into the desk, ``left = up × forward``.

Everything is seeded: the same seed gives the same data.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from manipret.body.gaze import aim_head
from manipret.body.motion import Motion
from manipret.body.posture import elbow_hints
from manipret.body.rotations import (
    quat_from_axis_angle,
    quat_from_euler,
    quat_from_matrix,
    quat_multiply,
)
from manipret.body.skeleton import Skeleton
from manipret.constants import UP
from manipret.errors import InputError
from manipret.ik.solve import solve_ik
from manipret.scene.scene import Part, Scene
from manipret.synth import furniture

__all__ = [
    "INTERACTION_TYPES",
    "MANIPULATING",
    "Workplace",
    "Participant",
    "participants",
    "synthetic_workplace",
    "workplace_of",
    "Poses",
    "synthesize_poses",
    "synthesize_clip",
]

#: Interaction type → whether it is a manipulating interaction.
INTERACTION_TYPES: dict[str, bool] = {
    "typing": True,
    "writing": True,
    "reading": True,
    "mouse": True,
    "handling": True,
    "eating": True,
    "leaning_back": False,
    "elbow_rest": False,
    "phone_call": False,
    "stretching": False,
    "looking_away": False,
    "head_rest": False,
}
MANIPULATING = tuple(k for k, v in INTERACTION_TYPES.items() if v)


@dataclass
class Workplace:
    """Where a person works, in world metres (Y up).

    edge : (3,) midpoint of the work surface's front edge (the edge facing the user).
    forward : (3,) horizontal unit vector from the user toward the desk.
    normal : (3,) unit normal of the work surface (tilted toward the user on drafting tables).
    width, depth : extent of the work surface across and along ``forward``, m.
    floor : floor height, m.
    seat : (3,) centre of the seat's top surface, or ``None`` when the user stands.
    scene : the furniture, when known.
    """

    edge: NDArray[np.float64]
    forward: NDArray[np.float64]
    normal: NDArray[np.float64]
    width: float
    depth: float
    floor: float = 0.0
    seat: NDArray[np.float64] | None = None
    scene: Scene | None = None

    @property
    def left(self) -> NDArray[np.float64]:
        return np.cross(UP, self.forward)

    @property
    def depth_axis(self) -> NDArray[np.float64]:
        """In-plane unit vector pointing away from the user (up the slope of a tilted top)."""
        d = self.forward - np.dot(self.forward, self.normal) * self.normal
        return d / np.linalg.norm(d)

    @property
    def height(self) -> float:
        """Work-surface front-edge height above the floor, m."""
        return float(self.edge[1] - self.floor)

    @property
    def tilt(self) -> float:
        """Angle of the work surface from horizontal, radians."""
        return float(np.arccos(np.clip(self.normal[1], -1.0, 1.0)))

    def on_plane(
        self, lateral: NDArray, depth: NDArray, lift: NDArray | float = 0.0
    ) -> NDArray[np.float64]:
        """Points ``(n, 3)``: ``lateral`` m to the user's left of the edge midpoint, ``depth`` m
        into the surface, ``lift`` m above it along the normal."""
        lateral, depth = np.asarray(lateral, dtype=np.float64), np.asarray(depth, dtype=np.float64)
        lift = np.broadcast_to(np.asarray(lift, dtype=np.float64), lateral.shape)
        return (
            self.edge
            + lateral[..., None] * self.left
            + depth[..., None] * self.depth_axis
            + lift[..., None] * self.normal
        )


@dataclass
class Participant:
    """A synthetic person: a skeleton of a given height and proportions."""

    name: str
    skeleton: Skeleton

    @property
    def height(self) -> float:
        """Standing height, metres (:attr:`Skeleton.stature`: also for a BVH rig)."""
        return self.skeleton.stature


def participants(count: int = 10, seed: int = 0) -> list[Participant]:
    """``count`` people, heights spread evenly over 1.52–1.92 m, segment proportions varied
    by up to ±6 % (legs, arms, trunk) so that no two share a build."""
    rng = np.random.default_rng(seed)
    heights = np.linspace(1.52, 1.92, count) if count > 1 else np.array([1.75])
    out = []
    for i, h in enumerate(heights):
        props = {
            k: float(rng.uniform(0.94, 1.06))
            for k in ("thigh", "shin", "upper_arm", "forearm", "spine1", "spine2", "neck")
        }
        out.append(Participant(f"p{i:02d}", Skeleton.default(height=float(h), proportions=props)))
    return out


def synthetic_workplace(
    desk_height: float = 0.72,
    tilt_deg: float = 0.0,
    seat: str = "chair",
    seat_height: float | None = None,
    width: float = 1.4,
    depth: float = 0.7,
    yaw: float = 0.0,
    offset: Sequence[float] = (0.0, 0.0, 0.0),
    seat_distance: float = 0.34,
) -> Workplace:
    """A procedural desk and seat (synthetic furniture; see :mod:`manipret.synth.furniture`).

    seat : ``"chair"``, ``"stool"`` or ``"none"`` (standing). ``seat_height`` defaults to
    ``desk_height - 0.27`` m. ``seat_distance`` is from the desk's front edge back to the seat
    centre, m. ``yaw`` turns the whole workplace about +Y.
    """
    off = np.asarray(offset, dtype=np.float64)
    rot = furniture.yaw_matrix(yaw)
    parts: list[Part] = [furniture.desk(desk_height, width, depth, tilt_deg, position=off, yaw=yaw)]
    forward = rot @ np.array([0.0, 0.0, 1.0])
    edge = off + rot @ np.array([0.0, desk_height, -depth / 2])
    seat_pos = None
    if seat != "none":
        sh = desk_height - 0.27 if seat_height is None else seat_height
        centre = edge - forward * seat_distance
        centre[1] = off[1]
        if seat == "chair":
            parts.append(furniture.chair(sh, position=centre, yaw=yaw))
        elif seat == "stool":
            parts.append(furniture.stool(sh, position=centre))
        else:
            raise InputError(
                f"synthetic_workplace: seat must be chair, stool or none, got {seat!r}"
            )
        seat_pos = centre + UP * sh
    t = np.radians(tilt_deg)
    normal = np.cos(t) * UP - np.sin(t) * forward
    scene = Scene(
        parts, floor=float(off[1]), name=f"desk{desk_height:.2f}-tilt{tilt_deg:.0f}-{seat}"
    )
    return Workplace(edge, forward, normal, width, depth, float(off[1]), seat_pos, scene)


def workplace_of(scene: Scene) -> Workplace:
    """Read the workplace off a scene: its task plane (front edge, normal) and its primary
    seat (the one nearest the task plane), if any."""

    tp = scene.task_plane()
    front = np.asarray(tp.front, dtype=np.float64)
    f = -(front - front[1] * UP)
    if np.linalg.norm(f) < 1e-6:
        f = np.array([0.0, 0.0, 1.0])
    f /= np.linalg.norm(f)
    half = np.asarray(tp.region.half_extent, dtype=np.float64)
    edge = np.asarray(tp.center, dtype=np.float64) + front * half[1]
    seats = scene.support_regions().seats
    seat = np.asarray(seats[0].center, dtype=np.float64) if seats else None
    floor = float(scene.floor) if scene.floor is not None else 0.0
    return Workplace(
        edge,
        f,
        np.asarray(tp.normal, dtype=np.float64),
        float(2 * half[0]),
        float(2 * half[1]),
        floor,
        seat,
        scene,
    )


# ---------------------------------------------------------------------------------- pose rules


@dataclass
class _Batch:
    """IK problems for one batch of poses of one participant."""

    n: int
    pelvis: NDArray[np.float64]
    root_rot: NDArray[np.float64]  # (n, 4) world rotation of the pelvis
    spine: NDArray[np.float64]  # (n, 3) forward flexion of Spine, Spine1, Spine2, rad
    twist: NDArray[np.float64]  # (n,) trunk twist, rad
    targets: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    weights: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    orientations: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    gaze: NDArray[np.float64] | None = None

    def target(self, name: str, where: NDArray, mask: NDArray | bool | None = None) -> None:
        if name not in self.targets:
            self.targets[name] = np.zeros((self.n, 3))
            self.weights[name] = np.zeros(self.n)
        m = (
            np.ones(self.n, dtype=bool)
            if mask is None
            else np.broadcast_to(np.asarray(mask, dtype=bool), (self.n,))
        )
        self.targets[name][m] = where[m] if where.ndim == 2 else where
        self.weights[name][m] = 1.0


def _hand_rotation(
    forward: NDArray, normal: NDArray, side: float, roll: NDArray
) -> NDArray[np.float64]:
    """World rotations ``(n, 4)`` of a hand lying on a surface: fingers along ``forward``
    (projected on the surface), palm toward the surface, rolled by ``roll`` about the fingers
    (thumb up). ``side`` is +1 for the left hand (bone along +X at rest), -1 for the right."""
    n = roll.shape[0]
    f = forward - np.dot(forward, normal) * normal
    f = f / np.linalg.norm(f)
    x_img = side * f
    y_img = normal
    z_img = np.cross(x_img, y_img)
    base = quat_from_matrix(np.stack([x_img, y_img, z_img], axis=1))
    # Roll about the finger axis turns the thumb (the palm's inner side) up.
    return quat_multiply(quat_from_axis_angle(np.broadcast_to(f, (n, 3)), -side * roll), base)


class _Shrunk:
    """A random generator whose spreads are scaled by ``variation`` about their centres: the
    same rules with less natural variation (the generator's training data, where each person
    settles into their own posture at each desk height)."""

    def __init__(self, rng: np.random.Generator, variation: float) -> None:
        self.rng, self.v = rng, float(variation)

    def uniform(self, lo: float, hi: float, n: int) -> NDArray[np.float64]:
        c = 0.5 * (lo + hi)
        return c + (self.rng.uniform(lo, hi, n) - c) * self.v

    def normal(self, mu: float, sd: float, n: int) -> NDArray[np.float64]:
        return self.rng.normal(mu, sd * self.v, n)

    def random(self, n: int) -> NDArray[np.float64]:
        return self.rng.random(n)


def _u(rng: np.random.Generator, lo: float, hi: float, n: int) -> NDArray[np.float64]:
    return rng.uniform(lo, hi, n)


def _rules(kind: str, wp: Workplace, p: Participant, n: int, rng: np.random.Generator) -> _Batch:
    """The interaction rules: where pelvis, feet, hands and gaze go for ``kind``."""
    sk = p.skeleton
    h = p.height
    s = h / 1.75  # body scale
    fwd, left = wp.forward, wp.left
    seated = wp.seat is not None
    yaw = np.arctan2(fwd[0], fwd[2]) + rng.normal(0.0, 0.05, n)

    # Pelvis: on the seat, or standing behind the edge.
    if seated:
        assert wp.seat is not None
        pelvis = wp.seat + UP * (0.085 * s) + fwd * rng.normal(0.02, 0.03, n)[:, None]
        pelvis = pelvis + left * rng.normal(0.0, 0.02, n)[:, None]
    else:
        stand_back = _u(rng, 0.18, 0.30, n)
        pelvis = wp.edge - fwd * stand_back[:, None]
        pelvis[:, 1] = wp.floor + 0.545 * h - _u(rng, 0.0, 0.02, n)
        pelvis = pelvis + left * rng.normal(0.0, 0.03, n)[:, None]
    pitch = rng.normal(0.0, 0.05, n) + (-0.05 if seated else 0.0)
    spine = np.zeros((n, 3))
    twist = rng.normal(0.0, 0.05, n)

    b = _Batch(n, pelvis, np.zeros((n, 4)), spine, twist)
    b.target("Hips", pelvis)
    # Feet: in front of a seated pelvis, under a standing one.
    for name, side in (("LeftFoot", 1.0), ("RightFoot", -1.0)):
        spread = _u(rng, 0.09, 0.16, n) * s
        if seated:
            ahead = _u(rng, 0.36, 0.50, n) * s
        else:
            ahead = _u(rng, -0.02, 0.08, n) * s
        foot = pelvis + fwd * ahead[:, None] + side * left * spread[:, None]
        foot[:, 1] = wp.floor + 0.039 * h
        b.target(name, foot)

    def on_desk(lat: NDArray, dep: NDArray, lift: NDArray | float) -> NDArray[np.float64]:
        return wp.on_plane(lat * s, dep * s, lift)

    def hands_on(
        lat_l: NDArray, lat_r: NDArray, dep_l: NDArray, dep_r: NDArray, lift: NDArray, roll: NDArray
    ) -> None:
        b.target("LeftHand", on_desk(lat_l, dep_l, lift))
        b.target("RightHand", on_desk(lat_r, dep_r, lift))
        b.orientations["LeftHand"] = _hand_rotation(fwd, wp.normal, 1.0, roll)
        b.orientations["RightHand"] = _hand_rotation(fwd, wp.normal, -1.0, roll)

    def lap(side: float, mask: NDArray | bool | None = None) -> None:
        pt = pelvis + fwd * (0.22 * s) + side * left * (0.10 * s) + UP * (0.10 * s)
        if not seated:
            pt = pelvis + fwd * (0.10 * s) + side * left * (0.17 * s) - UP * (0.12 * s)
        b.target("LeftHand" if side > 0 else "RightHand", pt, mask)

    head_est = pelvis + UP * (0.33 * h)  # refined after the trunk is posed

    def gaze_at_desk(lat: NDArray, dep: NDArray, lift: NDArray | float = 0.0) -> None:
        b.gaze = on_desk(lat, dep, lift)

    def gaze_dir(yaw_off: NDArray, pitch_: NDArray) -> None:
        d = (
            np.cos(pitch_)[:, None]
            * (np.cos(yaw_off)[:, None] * fwd + np.sin(yaw_off)[:, None] * left)
            + np.sin(pitch_)[:, None] * UP
        )
        b.gaze = head_est + 2.0 * d

    if kind == "typing":
        spine[:] = _u(rng, 0.04, 0.16, n)[:, None]
        hands_on(_u(rng, 0.09, 0.17, n), -_u(rng, 0.09, 0.17, n), _u(rng, 0.12, 0.26, n), _u(rng, 0.12, 0.26, n),
                 _u(rng, 0.04, 0.07, n), _u(rng, 0.0, 0.25, n))  # fmt: skip
        gaze_at_desk(rng.normal(0, 0.06, n), _u(rng, 0.18, 0.45, n), _u(rng, 0.0, 0.2, n))
    elif kind == "writing":
        spine[:] = _u(rng, 0.10, 0.22, n)[:, None]
        dep = _u(rng, 0.14, 0.30, n)
        hands_on(_u(rng, 0.10, 0.25, n), -_u(rng, 0.02, 0.14, n), _u(rng, 0.10, 0.30, n), dep,
                 _u(rng, 0.03, 0.05, n), _u(rng, 0.4, 0.9, n))  # fmt: skip
        gaze_at_desk(-_u(rng, 0.0, 0.12, n), dep + rng.normal(0, 0.04, n))
    elif kind == "reading":
        spine[:] = _u(rng, 0.06, 0.20, n)[:, None]
        hands_on(_u(rng, 0.11, 0.2, n), -_u(rng, 0.11, 0.2, n), _u(rng, 0.08, 0.22, n), _u(rng, 0.08, 0.22, n),
                 _u(rng, 0.05, 0.10, n), _u(rng, 0.3, 1.0, n))  # fmt: skip
        gaze_at_desk(rng.normal(0, 0.05, n), _u(rng, 0.18, 0.34, n), _u(rng, 0.0, 0.08, n))
    elif kind == "mouse":
        spine[:] = _u(rng, 0.04, 0.14, n)[:, None]
        hands_on(_u(rng, 0.08, 0.2, n), -_u(rng, 0.24, 0.40, n), _u(rng, 0.04, 0.16, n), _u(rng, 0.14, 0.30, n),
                 _u(rng, 0.03, 0.05, n), _u(rng, 0.0, 0.15, n))  # fmt: skip
        lap(1.0, rng.random(n) < 0.4)
        twist += _u(rng, -0.15, 0.0, n)
        gaze_at_desk(rng.normal(-0.1, 0.1, n), _u(rng, 0.2, 0.5, n), _u(rng, 0.0, 0.3, n))
    elif kind == "handling":
        spine[:] = _u(rng, 0.08, 0.2, n)[:, None]
        hands_on(_u(rng, 0.04, 0.14, n), -_u(rng, 0.04, 0.14, n), _u(rng, 0.18, 0.36, n), _u(rng, 0.18, 0.36, n),
                 _u(rng, 0.05, 0.14, n), _u(rng, 0.6, 1.3, n))  # fmt: skip
        gaze_at_desk(rng.normal(0, 0.04, n), _u(rng, 0.22, 0.36, n), _u(rng, 0.03, 0.12, n))
    elif kind == "eating":
        spine[:] = _u(rng, 0.08, 0.18, n)[:, None]
        hands_on(_u(rng, 0.08, 0.2, n), -_u(rng, 0.05, 0.15, n), _u(rng, 0.08, 0.2, n), _u(rng, 0.12, 0.25, n),
                 _u(rng, 0.03, 0.06, n), _u(rng, 0.2, 0.7, n))  # fmt: skip
        # Half of the time the fork is on its way to the mouth.
        up_hand = rng.random(n) < 0.5
        mouth = head_est - UP * (0.12 * s) + fwd[None] * (0.16 * s) - left * (0.04 * s)
        blend = _u(rng, 0.3, 1.0, n)[:, None]
        b.targets["RightHand"][up_hand] = (blend * mouth + (1 - blend) * b.targets["RightHand"])[
            up_hand
        ]
        gaze_at_desk(rng.normal(0, 0.06, n), _u(rng, 0.12, 0.30, n))
    elif kind == "leaning_back":
        pitch -= _u(rng, 0.10, 0.28, n)
        spine[:] = _u(rng, -0.12, 0.0, n)[:, None]
        behind = rng.random(n) < 0.4
        lap(1.0, ~behind)
        lap(-1.0, ~behind)
        for name, side in (("LeftHand", 1.0), ("RightHand", -1.0)):
            pt = head_est - fwd * (0.18 * s) + side * left * (0.10 * s) + UP * (0.05 * s)
            b.target(name, pt, behind)
        gaze_dir(rng.normal(0, 0.3, n), _u(rng, -0.05, 0.35, n))
    elif kind == "elbow_rest":
        # Leaning on an elbow, people slide forward on the seat.
        b.targets["Hips"] += fwd * (_u(rng, 0.04, 0.09, n) * s)[:, None] * seated
        spine[:] = _u(rng, 0.10, 0.25, n)[:, None]
        pitch += _u(rng, 0.0, 0.15, n)
        which = np.where(rng.random(n) < 0.5, 1.0, -1.0)
        forearm = float(np.linalg.norm(sk.offsets[sk.role("left_hand")]))
        for name, elbow, sgn in (
            ("LeftHand", "LeftForeArm", 1.0),
            ("RightHand", "RightForeArm", -1.0),
        ):
            m = which == sgn
            e = on_desk(sgn * _u(rng, 0.10, 0.2, n), _u(rng, -0.02, 0.07, n), 0.04)
            b.target(elbow, e, m)
            # The forearm stands up from the elbow, the chin rests on the hand.
            up_dir = UP + 0.9 * (-fwd) - sgn * 0.2 * left
            up_dir = up_dir / np.linalg.norm(up_dir)
            hand = e + 0.92 * forearm * up_dir
            b.target(name, hand, m)
            b.target("Head", hand + UP * (0.05 * s) - fwd * (0.05 * s), m)
        lap(1.0, which < 0)
        lap(-1.0, which > 0)
        gaze_dir(rng.normal(0, 0.45, n), _u(rng, -0.25, 0.2, n))
    elif kind == "phone_call":
        spine[:] = _u(rng, -0.05, 0.1, n)[:, None]
        which = np.where(rng.random(n) < 0.5, 1.0, -1.0)
        for name, sgn in (("LeftHand", 1.0), ("RightHand", -1.0)):
            ear = head_est + sgn * left * (0.09 * s) - UP * (0.02 * s) + fwd * (0.03 * s)
            b.target(name, ear, which == sgn)
        on_lap = rng.random(n) < 0.6
        lap(1.0, (which < 0) & on_lap)
        lap(-1.0, (which > 0) & on_lap)
        edge_l = on_desk(_u(rng, 0.1, 0.25, n), _u(rng, 0.0, 0.1, n), 0.04)
        edge_r = on_desk(-_u(rng, 0.1, 0.25, n), _u(rng, 0.0, 0.1, n), 0.04)
        b.target("LeftHand", edge_l, (which < 0) & ~on_lap)
        b.target("RightHand", edge_r, (which > 0) & ~on_lap)
        yaw_off = np.where(rng.random(n) < 0.5, 1.0, -1.0) * _u(rng, 0.25, 1.0, n)
        gaze_dir(yaw_off, _u(rng, -0.15, 0.25, n))
    elif kind == "stretching":
        pitch -= _u(rng, 0.05, 0.2, n)
        spine[:] = _u(rng, -0.15, 0.0, n)[:, None]
        for name, sgn in (("LeftHand", 1.0), ("RightHand", -1.0)):
            up = (
                head_est
                + UP * (_u(rng, 0.25, 0.42, n) * s)[:, None]
                + sgn * left * (_u(rng, 0.05, 0.3, n) * s)[:, None]
            )
            b.target(name, up + fwd * (_u(rng, -0.05, 0.2, n) * s)[:, None])
        gaze_dir(rng.normal(0, 0.3, n), _u(rng, 0.05, 0.6, n))
    elif kind == "looking_away":
        spine[:] = _u(rng, 0.02, 0.14, n)[:, None]
        hands_on(_u(rng, 0.09, 0.2, n), -_u(rng, 0.09, 0.2, n), _u(rng, 0.05, 0.24, n), _u(rng, 0.05, 0.24, n),
                 _u(rng, 0.04, 0.07, n), _u(rng, 0.0, 0.4, n))  # fmt: skip
        yaw_off = np.where(rng.random(n) < 0.5, 1.0, -1.0) * _u(rng, 0.7, 1.35, n)
        gaze_dir(yaw_off, _u(rng, -0.25, 0.15, n))
    elif kind == "head_rest":
        # Head down on the forearms: slid forward on the seat, trunk folded over the desk.
        b.targets["Hips"] += fwd * (_u(rng, 0.08, 0.14, n) * s)[:, None] * seated
        spine[:] = _u(rng, 0.45, 0.6, n)[:, None]
        pitch += _u(rng, 0.3, 0.5, n)
        for name, elbow, sgn in (
            ("LeftHand", "LeftForeArm", 1.0),
            ("RightHand", "RightForeArm", -1.0),
        ):
            b.target(elbow, on_desk(sgn * _u(rng, 0.2, 0.28, n), _u(rng, 0.0, 0.08, n), 0.04))
            b.target(name, on_desk(sgn * _u(rng, 0.02, 0.08, n), _u(rng, 0.12, 0.22, n), 0.05))
        b.target(
            "Head", on_desk(rng.normal(0, 0.03, n), _u(rng, 0.0, 0.1, n), _u(rng, 0.12, 0.2, n))
        )
        gaze_at_desk(rng.normal(0, 0.05, n), _u(rng, 0.05, 0.2, n))
    else:
        raise InputError(
            f"unknown interaction type {kind!r}; known: {', '.join(INTERACTION_TYPES)}"
        )

    if INTERACTION_TYPES[kind]:
        # At a desk below the elbows people bend forward more; above them, less.
        elbow_h = pelvis[:, 1] + 0.085 * h
        spine += np.clip(0.6 * (elbow_h - wp.edge[1]), -0.03, 0.1)[:, None]

    # Any hand no rule placed rests on the lap.
    for name, side in (("LeftHand", 1.0), ("RightHand", -1.0)):
        if name not in b.targets:
            lap(side)
        else:
            unset = b.weights[name] == 0
            if unset.any():
                lap(side, unset)

    yaw_q = quat_from_axis_angle(np.broadcast_to(UP, (n, 3)), yaw)
    b.root_rot = quat_multiply(
        yaw_q, quat_from_axis_angle(np.broadcast_to([1.0, 0.0, 0.0], (n, 3)), pitch)
    )
    b.twist = twist
    if b.gaze is None:
        raise AssertionError(f"rule {kind} set no gaze")
    del sk
    return b


def _reference_pose(sk: Skeleton, b: _Batch) -> NDArray[np.float32]:
    rot = np.asarray(sk.rest_rotations(b.n), dtype=np.float64)
    rot[:, sk.role("pelvis")] = b.root_rot
    for k, name in enumerate(("Spine", "Spine1", "Spine2")):
        e = np.stack([b.spine[:, k], b.twist / 3.0, np.zeros(b.n)], axis=1)
        rot[:, sk.index(name)] = quat_from_euler(e[:, ::-1], "ZYX")
    # Arms hang down rather than stay in the T-pose: a better start for the IK.
    for name, sgn in (("LeftArm", 1.0), ("RightArm", -1.0)):
        rot[:, sk.index(name)] = quat_from_euler(np.array([-sgn * 1.2, -sgn * 0.3, 0.0]), "ZYX")
    for name in ("LeftForeArm", "RightForeArm"):
        sgn = 1.0 if name.startswith("Left") else -1.0
        rot[:, sk.index(name)] = quat_from_euler(np.array([0.0, -sgn * 0.8, 0.0]), "ZYX")
    return rot.astype(np.float32)


@dataclass
class Poses:
    """A batch of synthetic poses of one skeleton layout.

    rotations : (n, J, 4) float32 xyzw; root_positions : (n, 3) float32 m;
    positions : (n, J, 3) float32 world joint positions, m;
    kind : (n,) interaction type names; label : (n,) bool, manipulating;
    participant : (n,) int, index into ``skeletons``; workplace : (n,) int, index into
    ``workplaces``; residual : (n,) float32, worst IK residual of the pose, m.
    """

    rotations: NDArray[np.float32]
    root_positions: NDArray[np.float32]
    positions: NDArray[np.float32]
    kind: NDArray[np.str_]
    label: NDArray[np.bool_]
    participant: NDArray[np.int32]
    workplace: NDArray[np.int32]
    residual: NDArray[np.float32]
    skeletons: list[Skeleton]
    workplaces: list[Workplace]

    def __len__(self) -> int:
        return int(self.rotations.shape[0])


def _solve(
    sk: Skeleton, b: _Batch, *, warm: tuple[NDArray, NDArray] | None = None
) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.float32]]:
    ref = _reference_pose(sk, b)
    priorities = {k: 0 for k in b.targets}
    if "Head" in priorities:
        priorities["Head"] = 1
    targets, weights = dict(b.targets), dict(b.weights)
    # Elbows hang below the shoulder–hand line and a little outward, as people hold them:
    # a soft target (priority 1) that keeps the arm's swivel natural.
    ref_pos = sk.forward(ref, b.pelvis.astype(np.float32))
    for elbow, (hand, t) in elbow_hints(sk, ref_pos, b.targets).items():
        if elbow not in targets:
            targets[elbow] = t
            weights[elbow] = weights[hand] * 0.5
            priorities[elbow] = 1
    res = solve_ik(
        sk,
        targets,
        orientations=b.orientations or None,
        priorities=priorities,
        weights=weights,
        reference=(ref, b.pelvis),
        init=warm if warm is not None else (ref, b.pelvis),
        posture_weight=0.1,
    )
    rot = aim_head(
        sk, res.rotations, res.root_positions, b.gaze if b.gaze is not None else b.pelvis
    )
    worst = np.zeros(b.n, dtype=np.float32)
    # The worst error over the hard (priority 0) targets; the head's is only a preference.
    for name, r in res.residuals.items():
        if ":" not in name and priorities.get(name, 0) == 0:
            worst = np.maximum(worst, np.where(b.weights.get(name, np.ones(b.n)) > 0, r, 0.0))
    return rot, res.root_positions, worst


def synthesize_poses(
    kinds: Sequence[str],
    workplaces: Sequence[Workplace],
    people: Sequence[Participant],
    per_combination: int,
    seed: int = 0,
    variation: float = 1.0,
) -> Poses:
    """Poses for every (kind, workplace, participant) combination, ``per_combination`` each.

    ``variation`` scales the random spread of every rule (1: natural variation)."""
    base = np.random.default_rng(seed)
    rng: Any = base if variation == 1.0 else _Shrunk(base, variation)
    out: dict[str, list] = {k: [] for k in ("rot", "root", "pos", "kind", "pi", "wi", "res")}
    for pi, person in enumerate(people):
        for wi, wp in enumerate(workplaces):
            for kind in kinds:
                b = _rules(kind, wp, person, per_combination, rng)
                rot, root, res = _solve(person.skeleton, b)
                out["rot"].append(rot)
                out["root"].append(root)
                out["pos"].append(person.skeleton.forward(rot, root))
                out["kind"] += [kind] * per_combination
                out["pi"] += [pi] * per_combination
                out["wi"] += [wi] * per_combination
                out["res"].append(res)
    kind_arr = np.array(out["kind"])
    return Poses(
        np.concatenate(out["rot"]),
        np.concatenate(out["root"]),
        np.concatenate(out["pos"]),
        kind_arr,
        np.array([INTERACTION_TYPES[k] for k in kind_arr], dtype=bool),
        np.array(out["pi"], dtype=np.int32),
        np.array(out["wi"], dtype=np.int32),
        np.concatenate(out["res"]),
        [p.skeleton for p in people],
        list(workplaces),
    )


def synthesize_clip(
    kinds: Sequence[str] | str,
    workplace: Workplace,
    person: Participant | None = None,
    frames: int = 120,
    fps: float = 30.0,
    seed: int = 0,
    keyframe_every: float = 0.8,
) -> tuple[Motion, NDArray[np.str_]]:
    """A motion clip: ``kinds`` (one or several, each for an equal share of ``frames``) with
    keyframes every ``keyframe_every`` seconds, IK targets interpolated smoothly between them
    and each frame warm-started from the previous one. Returns the motion and the per-frame
    interaction type."""
    if isinstance(kinds, str):
        kinds = [kinds]
    if frames < 2:
        raise InputError(f"synthesize_clip: frames must be at least 2, got {frames}")
    person = person or Participant("p", Skeleton.default())
    sk = person.skeleton
    rng = np.random.default_rng(seed)
    per = np.array_split(np.arange(frames), len(kinds))
    frame_kind = np.empty(frames, dtype=object)
    # Keyframes of every segment on one timeline (at the centres of equal slots), so that
    # targets blend smoothly across a change of interaction type too.
    batches, times = [], []
    for kind, idx in zip(kinds, per, strict=True):
        frame_kind[idx] = kind
        nk = max(2, int(np.ceil(len(idx) / (keyframe_every * fps))))
        batches.append(_rules(kind, workplace, person, nk, rng))
        times.append(idx[0] + (np.arange(nk) + 0.5) * len(idx) / nk)
    keys = _concat_batches(batches)
    # Hand orientation targets that fade in and out make the solve jump between branches from
    # one frame to the next; in clips the hands take the orientation the posture gives them.
    keys.orientations = {}
    keys.weights = {k: v for k, v in keys.weights.items() if ":" not in k}
    t_key = np.concatenate(times)
    # The body stays put on the seat and the feet stay planted within a clip.
    keys.targets["Hips"][:] = keys.targets["Hips"][0]
    keys.pelvis = keys.targets["Hips"]
    for f in ("LeftFoot", "RightFoot"):
        keys.targets[f][:] = keys.targets[f][0]
    t = np.arange(frames, dtype=np.float64)
    lo = (np.searchsorted(t_key, t, side="right") - 1).clip(0, len(t_key) - 2)
    a = ((t - t_key[lo]) / (t_key[lo + 1] - t_key[lo])).clip(0.0, 1.0)
    a = a * a * (3 - 2 * a)  # smoothstep between keyframes
    fb = _interp_batch(keys, lo, a)
    rots: list[NDArray] = []
    roots: list[NDArray] = []
    warm: tuple[NDArray, NDArray] | None = None
    for i in range(frames):
        rot, root, _ = _solve(sk, _slice_batch(fb, i), warm=warm)
        warm = (rot, root)
        rots.append(rot[0])
        roots.append(root[0])
    motion = Motion(sk, np.stack(rots), np.stack(roots), fps)
    return motion, frame_kind.astype(str)


def _concat_batches(batches: Sequence[_Batch]) -> _Batch:
    """One batch of all problems; a target missing from some batches has weight 0 there (its
    position copied from the nearest problem that has it, so blends start from there)."""
    n = sum(b.n for b in batches)
    cat = np.concatenate
    out = _Batch(n, cat([b.pelvis for b in batches]), cat([b.root_rot for b in batches]),
                 cat([b.spine for b in batches]), cat([b.twist for b in batches]))  # fmt: skip
    out.gaze = cat([b.gaze if b.gaze is not None else b.pelvis for b in batches])
    names = sorted({k for b in batches for k in b.targets})
    onames = sorted({k for b in batches for k in b.orientations})
    for name in names:
        pos = np.full((n, 3), np.nan)
        w = np.zeros(n)
        o = 0
        for b in batches:
            if name in b.targets:
                pos[o : o + b.n] = b.targets[name]
                w[o : o + b.n] = b.weights[name]
            o += b.n
        have = np.flatnonzero(~np.isnan(pos[:, 0]))
        near = have[np.abs(np.arange(n)[:, None] - have[None]).argmin(axis=1)]
        pos = np.where(np.isnan(pos), pos[near], pos)
        out.targets[name], out.weights[name] = pos, w
    for name in onames:
        q = np.zeros((n, 4))
        q[:, 3] = 1.0
        w = np.zeros(n)
        o = 0
        for b in batches:
            if name in b.orientations:
                q[o : o + b.n] = b.orientations[name]
                w[o : o + b.n] = 1.0
            o += b.n
        out.orientations[name] = q
        out.weights[f"{name}:orientation"] = w
    return out


def _interp_batch(k: _Batch, lo: NDArray, a: NDArray) -> _Batch:
    def lerp(x: NDArray) -> NDArray:
        aa = a.reshape((-1,) + (1,) * (x.ndim - 1))
        return (1 - aa) * x[lo] + aa * x[lo + 1]

    from manipret.body.rotations import quat_slerp

    out = _Batch(
        len(lo),
        lerp(k.pelvis),
        quat_slerp(k.root_rot[lo], k.root_rot[lo + 1], a),
        lerp(k.spine),
        lerp(k.twist),
    )
    out.targets = {n: lerp(v) for n, v in k.targets.items()}
    out.weights = {n: lerp(v) for n, v in k.weights.items()}
    out.orientations = {n: quat_slerp(v[lo], v[lo + 1], a) for n, v in k.orientations.items()}
    out.gaze = lerp(k.gaze) if k.gaze is not None else None
    return out


def _slice_batch(b: _Batch, i: int) -> _Batch:
    s = slice(i, i + 1)
    out = _Batch(1, b.pelvis[s], b.root_rot[s], b.spine[s], b.twist[s])
    out.targets = {n: v[s] for n, v in b.targets.items()}
    out.weights = {n: v[s] for n, v in b.weights.items()}
    out.orientations = {n: v[s] for n, v in b.orientations.items()}
    out.gaze = b.gaze[s] if b.gaze is not None else None
    return out
