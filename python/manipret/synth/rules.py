"""The interaction rules of the synthetic data: a table of ranges, one row per interaction type.

Each of the paper's **12 interaction types** is a :class:`Rule`: whether it is manipulating,
and an ordered tuple of steps (:class:`Bend`, :class:`HandsOn`, :class:`GazeDesk`, …), each with
the random ranges (:class:`R`) it draws from. :func:`rules` applies the common part (pelvis on
the seat or standing behind the edge, feet on the floor) and then the type's steps, in table
order, to a batch of ``n`` IK problems (:class:`Batch`). Lengths are for a body 1.75 m tall
and scale with the body (``s = height / 1.75``); angles are radians; lateral offsets are to
the user's left, depths into the work surface from its front edge.

* manipulating: ``typing``, ``writing``, ``reading``, ``mouse``, ``handling``, ``eating``;
* not manipulating: ``leaning_back``, ``elbow_rest``, ``phone_call``, ``stretching``,
  ``looking_away``, ``head_rest`` (an elbow may rest on the desk, the eyes are elsewhere).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from manipret.body.rotations import quat_from_axis_angle, quat_from_matrix, quat_multiply
from manipret.body.skeleton import Skeleton
from manipret.constants import UP
from manipret.errors import InputError
from manipret.scene.workplace import Workplace

__all__ = [
    "INTERACTION_TYPES",
    "MANIPULATING",
    "RULES",
    "Rule",
    "R",
    "U",
    "N",
    "Batch",
    "Shrunk",
    "rules",
]


class Rng(Protocol):
    """What the rules draw from: a numpy Generator or :class:`Shrunk`."""

    def uniform(self, lo: float, hi: float, n: int) -> NDArray[np.float64]: ...
    def normal(self, mu: float, sd: float, n: int) -> NDArray[np.float64]: ...
    def random(self, n: int) -> NDArray[np.float64]: ...


@dataclass(frozen=True)
class R:
    """A random range: uniform over ``[a, b]`` (``dist="u"``) or normal with mean ``a`` and
    standard deviation ``b`` (``dist="n"``), negated when ``sign`` is -1."""

    a: float
    b: float
    dist: str = "u"
    sign: float = 1.0

    def draw(self, rng: Rng, n: int) -> NDArray[np.float64]:
        """``(n,)`` float64 draws."""
        v = rng.uniform(self.a, self.b, n) if self.dist == "u" else rng.normal(self.a, self.b, n)
        return -v if self.sign < 0 else v


def U(a: float, b: float, sign: float = 1.0) -> R:
    """Uniform over ``[a, b]`` (times ``sign``)."""
    return R(a, b, "u", sign)


def N(mu: float, sd: float) -> R:
    """Normal with mean ``mu`` and standard deviation ``sd``."""
    return R(mu, sd, "n")


@dataclass
class Batch:
    """IK problems for one batch of ``n`` poses of one participant (world metres)."""

    n: int
    pelvis: NDArray[np.float64]  # (n, 3)
    root_rot: NDArray[np.float64]  # (n, 4) world rotation of the pelvis
    spine: NDArray[np.float64]  # (n, 3) forward flexion of Spine, Spine1, Spine2, rad
    twist: NDArray[np.float64]  # (n,) trunk twist, rad
    targets: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    weights: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    orientations: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    gaze: NDArray[np.float64] | None = None

    def target(self, name: str, where: NDArray, mask: NDArray | bool | None = None) -> None:
        """Set joint ``name``'s target to ``where`` ((n, 3) or (3,)) on the ``mask``ed rows."""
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


def hand_rotation(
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


class Shrunk:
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


# ------------------------------------------------------------------------- the rule context


class Ctx:
    """One batch being built: the workplace frame, the body scale and the batch."""

    def __init__(
        self, wp: Workplace, sk: Skeleton, b: Batch, yaw: NDArray, pitch: NDArray, seated: bool
    ) -> None:
        self.wp, self.sk, self.b, self.seated = wp, sk, b, seated
        self.yaw, self.pitch = yaw, pitch  # (n,) heading and pelvis pitch, rad
        self.h = sk.stature
        self.s = self.h / 1.75
        self.fwd, self.left = wp.forward, wp.left
        self.head_est = b.pelvis + UP * (0.33 * self.h)  # refined after the trunk is posed
        self.vars: dict[str, NDArray[np.float64]] = {}

    def on_desk(self, lat: NDArray, dep: NDArray, lift: NDArray | float) -> NDArray[np.float64]:
        return self.wp.on_plane(lat * self.s, dep * self.s, lift)

    def lap(self, side: float, mask: NDArray | bool | None = None) -> None:
        s, pelvis, fwd, left = self.s, self.b.pelvis, self.fwd, self.left
        pt = pelvis + fwd * (0.22 * s) + side * left * (0.10 * s) + UP * (0.10 * s)
        if not self.seated:
            pt = pelvis + fwd * (0.10 * s) + side * left * (0.17 * s) - UP * (0.12 * s)
        self.b.target("LeftHand" if side > 0 else "RightHand", pt, mask)

    def gaze_dir(self, yaw_off: NDArray, pitch_: NDArray) -> None:
        fwd, left = self.fwd, self.left
        d = (
            np.cos(pitch_)[:, None]
            * (np.cos(yaw_off)[:, None] * fwd + np.sin(yaw_off)[:, None] * left)
            + np.sin(pitch_)[:, None] * UP
        )
        self.b.gaze = self.head_est + 2.0 * d


def _sides(rng: Rng, n: int) -> NDArray[np.float64]:
    """``(n,)`` +1 (left) or -1 (right) at random."""
    return np.where(rng.random(n) < 0.5, 1.0, -1.0)


# ------------------------------------------------------------------------------------ steps


class Step(Protocol):
    def apply(self, c: Ctx, rng: Rng, n: int) -> None: ...


@dataclass(frozen=True)
class Bend:
    """Forward flexion of each spine joint (rad)."""

    flex: R

    def apply(self, c: Ctx, rng: Rng, n: int) -> None:
        c.b.spine[:] = self.flex.draw(rng, n)[:, None]


@dataclass(frozen=True)
class Lean:
    """Pelvis pitch added (rad, + forward)."""

    pitch: R

    def apply(self, c: Ctx, rng: Rng, n: int) -> None:
        c.pitch += self.pitch.draw(rng, n)


@dataclass(frozen=True)
class Slide:
    """The seated pelvis slides forward on the seat (m)."""

    ahead: R

    def apply(self, c: Ctx, rng: Rng, n: int) -> None:
        c.b.targets["Hips"] += c.fwd * (self.ahead.draw(rng, n) * c.s)[:, None] * c.seated


@dataclass(frozen=True)
class Twist:
    """Trunk twist added (rad, + to the left)."""

    angle: R

    def apply(self, c: Ctx, rng: Rng, n: int) -> None:
        c.b.twist += self.angle.draw(rng, n)


@dataclass(frozen=True)
class HandsOn:
    """Both hands on the work surface: lateral and depth offsets per hand, lift above the
    surface, roll about the fingers. ``depth_first`` draws the right hand's depth first and
    keeps it for a later :class:`GazeDesk` that follows it."""

    lat_l: R
    lat_r: R
    dep_l: R
    dep_r: R
    lift: R
    roll: R
    depth_first: bool = False

    def apply(self, c: Ctx, rng: Rng, n: int) -> None:
        dep_r = self.dep_r.draw(rng, n) if self.depth_first else None
        lat_l, lat_r = self.lat_l.draw(rng, n), self.lat_r.draw(rng, n)
        dep_l = self.dep_l.draw(rng, n)
        if dep_r is None:
            dep_r = self.dep_r.draw(rng, n)
        lift, roll = self.lift.draw(rng, n), self.roll.draw(rng, n)
        c.vars["dep_r"] = dep_r
        c.b.target("LeftHand", c.on_desk(lat_l, dep_l, lift))
        c.b.target("RightHand", c.on_desk(lat_r, dep_r, lift))
        c.b.orientations["LeftHand"] = hand_rotation(c.fwd, c.wp.normal, 1.0, roll)
        c.b.orientations["RightHand"] = hand_rotation(c.fwd, c.wp.normal, -1.0, roll)


@dataclass(frozen=True)
class LapHand:
    """The hand of ``side`` (+1 left) rests on the lap with probability ``p``."""

    side: float
    p: float

    def apply(self, c: Ctx, rng: Rng, n: int) -> None:
        c.lap(self.side, rng.random(n) < self.p)


@dataclass(frozen=True)
class ToMouth:
    """With probability ``p`` the right hand is on its way to the mouth (``blend`` of it)."""

    p: float
    blend: R

    def apply(self, c: Ctx, rng: Rng, n: int) -> None:
        up_hand = rng.random(n) < self.p
        s, fwd, left = c.s, c.fwd, c.left
        mouth = c.head_est - UP * (0.12 * s) + fwd[None] * (0.16 * s) - left * (0.04 * s)
        blend = self.blend.draw(rng, n)[:, None]
        rh = c.b.targets["RightHand"]
        c.b.targets["RightHand"][up_hand] = (blend * mouth + (1 - blend) * rh)[up_hand]


@dataclass(frozen=True)
class HandsBehindHead:
    """With probability ``p`` both hands behind the head, else on the lap."""

    p: float

    def apply(self, c: Ctx, rng: Rng, n: int) -> None:
        behind = rng.random(n) < self.p
        c.lap(1.0, ~behind)
        c.lap(-1.0, ~behind)
        s = c.s
        for name, side in (("LeftHand", 1.0), ("RightHand", -1.0)):
            pt = c.head_est - c.fwd * (0.18 * s) + side * c.left * (0.10 * s) + UP * (0.05 * s)
            c.b.target(name, pt, behind)


@dataclass(frozen=True)
class ElbowOnDesk:
    """One elbow (either side) on the desk, the forearm up and the chin on the hand; the other
    hand on the lap."""

    lat: R
    dep: R

    def apply(self, c: Ctx, rng: Rng, n: int) -> None:
        which = _sides(rng, n)
        sk, s, fwd, left = c.sk, c.s, c.fwd, c.left
        forearm = float(np.linalg.norm(sk.offsets[sk.role("left_hand")]))
        for name, elbow, sgn in (
            ("LeftHand", "LeftForeArm", 1.0),
            ("RightHand", "RightForeArm", -1.0),
        ):
            m = which == sgn
            e = c.on_desk(sgn * self.lat.draw(rng, n), self.dep.draw(rng, n), 0.04)
            c.b.target(elbow, e, m)
            # The forearm stands up from the elbow, the chin rests on the hand.
            up_dir = UP + 0.9 * (-fwd) - sgn * 0.2 * left
            up_dir = up_dir / np.linalg.norm(up_dir)
            hand = e + 0.92 * forearm * up_dir
            c.b.target(name, hand, m)
            c.b.target("Head", hand + UP * (0.05 * s) - fwd * (0.05 * s), m)
        c.lap(1.0, which < 0)
        c.lap(-1.0, which > 0)


@dataclass(frozen=True)
class PhoneAtEar:
    """One hand (either side) at the ear; the other on the lap (probability ``p_lap``) or on
    the desk's front edge."""

    p_lap: float
    lat: R
    dep: R

    def apply(self, c: Ctx, rng: Rng, n: int) -> None:
        which = _sides(rng, n)
        s, fwd, left = c.s, c.fwd, c.left
        for name, sgn in (("LeftHand", 1.0), ("RightHand", -1.0)):
            ear = c.head_est + sgn * left * (0.09 * s) - UP * (0.02 * s) + fwd * (0.03 * s)
            c.b.target(name, ear, which == sgn)
        on_lap = rng.random(n) < self.p_lap
        c.lap(1.0, (which < 0) & on_lap)
        c.lap(-1.0, (which > 0) & on_lap)
        edge_l = c.on_desk(self.lat.draw(rng, n), self.dep.draw(rng, n), 0.04)
        edge_r = c.on_desk(-self.lat.draw(rng, n), self.dep.draw(rng, n), 0.04)
        c.b.target("LeftHand", edge_l, (which < 0) & ~on_lap)
        c.b.target("RightHand", edge_r, (which > 0) & ~on_lap)


@dataclass(frozen=True)
class ArmsUp:
    """Both hands above the head: ``up`` above it, ``side`` out, ``ahead`` forward."""

    up: R
    side: R
    ahead: R

    def apply(self, c: Ctx, rng: Rng, n: int) -> None:
        s = c.s
        for name, sgn in (("LeftHand", 1.0), ("RightHand", -1.0)):
            up = (
                c.head_est
                + UP * (self.up.draw(rng, n) * s)[:, None]
                + sgn * c.left * (self.side.draw(rng, n) * s)[:, None]
            )
            c.b.target(name, up + c.fwd * (self.ahead.draw(rng, n) * s)[:, None])


@dataclass(frozen=True)
class HeadDown:
    """Head down on the forearms: elbows and hands on the desk (lateral, depth), the head
    above it (lateral, depth, height)."""

    elbow: tuple[R, R]
    hand: tuple[R, R]
    head: tuple[R, R, R]

    def apply(self, c: Ctx, rng: Rng, n: int) -> None:
        for name, elbow, sgn in (
            ("LeftHand", "LeftForeArm", 1.0),
            ("RightHand", "RightForeArm", -1.0),
        ):
            e_lat, e_dep = self.elbow
            c.b.target(elbow, c.on_desk(sgn * e_lat.draw(rng, n), e_dep.draw(rng, n), 0.04))
            h_lat, h_dep = self.hand
            c.b.target(name, c.on_desk(sgn * h_lat.draw(rng, n), h_dep.draw(rng, n), 0.05))
        lat, dep, lift = (r.draw(rng, n) for r in self.head)
        c.b.target("Head", c.on_desk(lat, dep, lift))


@dataclass(frozen=True)
class GazeDesk:
    """The eyes on the work surface: lateral, depth (added to the right hand's depth when
    ``follow_hand``) and height above it."""

    lat: R
    dep: R
    lift: R | None = None
    follow_hand: bool = False

    def apply(self, c: Ctx, rng: Rng, n: int) -> None:
        lat = self.lat.draw(rng, n)
        dep = self.dep.draw(rng, n)
        if self.follow_hand:
            dep = c.vars["dep_r"] + dep
        lift: NDArray | float = 0.0 if self.lift is None else self.lift.draw(rng, n)
        c.b.gaze = c.on_desk(lat, dep, lift)


@dataclass(frozen=True)
class GazeAway:
    """The eyes away from the work: a yaw off the forward direction (to a random side when
    ``either_side``) and a pitch above the horizon, rad."""

    yaw: R
    pitch: R
    either_side: bool = False

    def apply(self, c: Ctx, rng: Rng, n: int) -> None:
        yaw = _sides(rng, n) * self.yaw.draw(rng, n) if self.either_side else self.yaw.draw(rng, n)
        c.gaze_dir(yaw, self.pitch.draw(rng, n))


@dataclass(frozen=True)
class Rule:
    """One interaction type: manipulating or not, and its steps in the order they draw."""

    manipulating: bool
    steps: tuple[Any, ...]


#: The 12 interaction types of the paper.
RULES: dict[str, Rule] = {
    "typing": Rule(True, (
        Bend(U(0.04, 0.16)),
        HandsOn(U(0.09, 0.17), U(0.09, 0.17, -1), U(0.12, 0.26), U(0.12, 0.26), U(0.04, 0.07), U(0.0, 0.25)),
        GazeDesk(N(0, 0.06), U(0.18, 0.45), U(0.0, 0.2)),
    )),
    "writing": Rule(True, (
        Bend(U(0.10, 0.22)),
        HandsOn(U(0.10, 0.25), U(0.02, 0.14, -1), U(0.10, 0.30), U(0.14, 0.30), U(0.03, 0.05), U(0.4, 0.9),
                depth_first=True),
        GazeDesk(U(0.0, 0.12, -1), N(0, 0.04), follow_hand=True),
    )),
    "reading": Rule(True, (
        Bend(U(0.06, 0.20)),
        HandsOn(U(0.11, 0.2), U(0.11, 0.2, -1), U(0.08, 0.22), U(0.08, 0.22), U(0.05, 0.10), U(0.3, 1.0)),
        GazeDesk(N(0, 0.05), U(0.18, 0.34), U(0.0, 0.08)),
    )),
    "mouse": Rule(True, (
        Bend(U(0.04, 0.14)),
        HandsOn(U(0.08, 0.2), U(0.24, 0.40, -1), U(0.04, 0.16), U(0.14, 0.30), U(0.03, 0.05), U(0.0, 0.15)),
        LapHand(1.0, 0.4),
        Twist(U(-0.15, 0.0)),
        GazeDesk(N(-0.1, 0.1), U(0.2, 0.5), U(0.0, 0.3)),
    )),
    "handling": Rule(True, (
        Bend(U(0.08, 0.2)),
        HandsOn(U(0.04, 0.14), U(0.04, 0.14, -1), U(0.18, 0.36), U(0.18, 0.36), U(0.05, 0.14), U(0.6, 1.3)),
        GazeDesk(N(0, 0.04), U(0.22, 0.36), U(0.03, 0.12)),
    )),
    "eating": Rule(True, (
        Bend(U(0.08, 0.18)),
        HandsOn(U(0.08, 0.2), U(0.05, 0.15, -1), U(0.08, 0.2), U(0.12, 0.25), U(0.03, 0.06), U(0.2, 0.7)),
        ToMouth(0.5, U(0.3, 1.0)),  # half of the time the fork is on its way to the mouth
        GazeDesk(N(0, 0.06), U(0.12, 0.30)),
    )),
    "leaning_back": Rule(False, (
        Lean(U(0.10, 0.28, -1)),
        Bend(U(-0.12, 0.0)),
        HandsBehindHead(0.4),
        GazeAway(N(0, 0.3), U(-0.05, 0.35)),
    )),
    "elbow_rest": Rule(False, (
        Slide(U(0.04, 0.09)),  # leaning on an elbow, people slide forward on the seat
        Bend(U(0.10, 0.25)),
        Lean(U(0.0, 0.15)),
        ElbowOnDesk(U(0.10, 0.2), U(-0.02, 0.07)),
        GazeAway(N(0, 0.45), U(-0.25, 0.2)),
    )),
    "phone_call": Rule(False, (
        Bend(U(-0.05, 0.1)),
        PhoneAtEar(0.6, U(0.1, 0.25), U(0.0, 0.1)),
        GazeAway(U(0.25, 1.0), U(-0.15, 0.25), either_side=True),
    )),
    "stretching": Rule(False, (
        Lean(U(0.05, 0.2, -1)),
        Bend(U(-0.15, 0.0)),
        ArmsUp(U(0.25, 0.42), U(0.05, 0.3), U(-0.05, 0.2)),
        GazeAway(N(0, 0.3), U(0.05, 0.6)),
    )),
    "looking_away": Rule(False, (
        Bend(U(0.02, 0.14)),
        HandsOn(U(0.09, 0.2), U(0.09, 0.2, -1), U(0.05, 0.24), U(0.05, 0.24), U(0.04, 0.07), U(0.0, 0.4)),
        GazeAway(U(0.7, 1.35), U(-0.25, 0.15), either_side=True),
    )),
    "head_rest": Rule(False, (
        Slide(U(0.08, 0.14)),  # slid forward on the seat, trunk folded over the desk
        Bend(U(0.45, 0.6)),
        Lean(U(0.3, 0.5)),
        HeadDown((U(0.2, 0.28), U(0.0, 0.08)), (U(0.02, 0.08), U(0.12, 0.22)),
                 (N(0, 0.03), U(0.0, 0.1), U(0.12, 0.2))),
        GazeDesk(N(0, 0.05), U(0.05, 0.2)),
    )),
}  # fmt: skip

#: Interaction type → whether it is a manipulating interaction.
INTERACTION_TYPES: dict[str, bool] = {k: r.manipulating for k, r in RULES.items()}
MANIPULATING = tuple(k for k, v in INTERACTION_TYPES.items() if v)


def _base(wp: Workplace, sk: Skeleton, n: int, rng: Rng) -> Ctx:
    """The part common to every type: heading, pelvis (on the seat, or standing behind the
    edge), pelvis pitch, trunk twist and the feet on the floor."""
    h = sk.stature
    s = h / 1.75
    fwd, left = wp.forward, wp.left
    seated = wp.seat is not None
    yaw = np.arctan2(fwd[0], fwd[2]) + rng.normal(0.0, 0.05, n)
    if seated:
        assert wp.seat is not None
        pelvis = wp.seat + UP * (0.085 * s) + fwd * rng.normal(0.02, 0.03, n)[:, None]
        pelvis = pelvis + left * rng.normal(0.0, 0.02, n)[:, None]
    else:
        stand_back = rng.uniform(0.18, 0.30, n)
        pelvis = wp.edge - fwd * stand_back[:, None]
        pelvis[:, 1] = wp.floor + 0.545 * h - rng.uniform(0.0, 0.02, n)
        pelvis = pelvis + left * rng.normal(0.0, 0.03, n)[:, None]
    pitch = rng.normal(0.0, 0.05, n) + (-0.05 if seated else 0.0)
    twist = rng.normal(0.0, 0.05, n)
    b = Batch(n, pelvis, np.zeros((n, 4)), np.zeros((n, 3)), twist)
    b.target("Hips", pelvis)
    # Feet: in front of a seated pelvis, under a standing one.
    for name, side in (("LeftFoot", 1.0), ("RightFoot", -1.0)):
        spread = rng.uniform(0.09, 0.16, n) * s
        ahead = (rng.uniform(0.36, 0.50, n) if seated else rng.uniform(-0.02, 0.08, n)) * s
        foot = pelvis + fwd * ahead[:, None] + side * left * spread[:, None]
        foot[:, 1] = wp.floor + 0.039 * h
        b.target(name, foot)
    return Ctx(wp, sk, b, yaw, pitch, seated)


def rules(kind: str, wp: Workplace, sk: Skeleton, n: int, rng: Rng) -> Batch:
    """``n`` IK problems of interaction type ``kind`` for skeleton ``sk`` at ``wp``: where
    pelvis, feet, hands and gaze go (world metres), drawn from ``rng``."""
    rule = RULES.get(kind)
    if rule is None:
        raise InputError(
            f"unknown interaction type {kind!r}; known: {', '.join(INTERACTION_TYPES)}"
        )
    c = _base(wp, sk, n, rng)
    b = c.b
    for step in rule.steps:
        step.apply(c, rng, n)
    if rule.manipulating:
        # At a desk below the elbows people bend forward more; above them, less.
        elbow_h = b.pelvis[:, 1] + 0.085 * c.h
        b.spine += np.clip(0.6 * (elbow_h - wp.edge[1]), -0.03, 0.1)[:, None]
    # Any hand no rule placed rests on the lap.
    for name, side in (("LeftHand", 1.0), ("RightHand", -1.0)):
        if name not in b.targets:
            c.lap(side)
        else:
            unset = b.weights[name] == 0
            if unset.any():
                c.lap(side, unset)
    yaw_q = quat_from_axis_angle(np.broadcast_to(UP, (n, 3)), c.yaw)
    b.root_rot = quat_multiply(
        yaw_q, quat_from_axis_angle(np.broadcast_to([1.0, 0.0, 0.0], (n, 3)), c.pitch)
    )
    if b.gaze is None:
        raise AssertionError(f"rule {kind} set no gaze")
    return b
