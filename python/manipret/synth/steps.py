"""The steps the interaction rules are made of (:mod:`manipret.synth.rules`), and the batch of
IK problems they fill.

A step draws from random ranges (:class:`R`: uniform ``U`` or normal ``N``) and sets targets,
posture or gaze of a :class:`Batch` through the rule context :class:`Ctx`. Lengths are for a
body 1.75 m tall and scale with the body (``s = height / 1.75``); angles are radians; lateral
offsets are to the user's left, depths into the work surface from its front edge.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar, Protocol

import numpy as np
from numpy.typing import NDArray

from manipret.body.rotations import quat_from_axis_angle, quat_from_matrix, quat_multiply
from manipret.body.skeleton import Skeleton
from manipret.constants import UP
from manipret.scene.workplace import Workplace

__all__ = ["R", "U", "N", "Batch", "Ctx", "Shrunk", "hand_rotation"]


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
        """Points ``(n, 3)`` on the work surface: ``lat`` to the left of the edge midpoint,
        ``dep`` into the surface (both for a 1.75 m body), ``lift`` m above it."""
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
        c.vars["behind_head"] = behind.astype(np.float64)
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
            e = c.on_desk(sgn * self.lat.draw(rng, n), self.dep.draw(rng, n), 0.05)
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
class HandsOnEdge:
    """With probability ``p`` the hands that are not behind the head (:class:`HandsBehindHead`)
    rest on the work surface near its front edge (lateral and depth offsets, m): leaning back
    with the hands on the desk, as the synthetic clips' leaning back often is."""

    p: float
    lat: R
    dep: R

    def apply(self, c: Ctx, rng: Rng, n: int) -> None:
        on = (rng.random(n) < self.p) & (c.vars.get("behind_head", np.zeros(n)) == 0)
        for name, sgn in (("LeftHand", 1.0), ("RightHand", -1.0)):
            at = c.on_desk(sgn * self.lat.draw(rng, n), self.dep.draw(rng, n), 0.04)
            c.b.target(name, at, on)


@dataclass(frozen=True)
class LeanOnElbow:
    """One elbow (either side) on the desk, its forearm raised toward the face (the chin or
    cheek near the hand), the other hand on the lap: :class:`ElbowOnDesk` as the checks
    let it through (the classifier data's elbow rest,
    :data:`manipret.synth.rules.CLASSIFIER_RULES`). The elbow is held :attr:`ELBOW_LIFT`
    (m, for a 1.75 m body) above the top so that the upper arm's capsule clears it, the
    hand exactly a forearm's length from the elbow (reachable), the forearm more upright than
    :class:`ElbowOnDesk`'s and the head left to the gaze (a head target at the hand pulled the
    trunk sideways and the shoulder down to the desk)."""

    ELBOW_LIFT: ClassVar[float] = 0.065

    lat: R
    dep: R

    def apply(self, c: Ctx, rng: Rng, n: int) -> None:
        which = _sides(rng, n)
        sk, fwd, left = c.sk, c.fwd, c.left
        forearm = float(np.linalg.norm(sk.offsets[sk.role("left_hand")]))
        for name, elbow, sgn in (
            ("LeftHand", "LeftForeArm", 1.0),
            ("RightHand", "RightForeArm", -1.0),
        ):
            on = which == sgn
            e = c.on_desk(sgn * self.lat.draw(rng, n), self.dep.draw(rng, n), self.ELBOW_LIFT * c.s)
            up_dir = UP + 0.45 * (-fwd) - sgn * 0.25 * left
            c.b.target(elbow, e, on)
            c.b.target(name, e + forearm * up_dir / np.linalg.norm(up_dir), on)
            c.lap(sgn, ~on)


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
    """Head down on the forearms: elbows on the desk (lateral, depth), each forearm lying on
    it toward the midline at ``angle`` (rad from the inward lateral axis toward the depth
    axis; the hand a forearm's length from the elbow, so the pair is reachable), the head
    above the desk (lateral, depth, height)."""

    elbow: tuple[R, R]
    angle: R
    head: tuple[R, R, R]

    def apply(self, c: Ctx, rng: Rng, n: int) -> None:
        sk, wp = c.sk, c.wp
        forearm = float(np.linalg.norm(sk.offsets[sk.role("left_hand")]))
        for name, elbow, sgn in (
            ("LeftHand", "LeftForeArm", 1.0),
            ("RightHand", "RightForeArm", -1.0),
        ):
            e_lat, e_dep = self.elbow
            e = c.on_desk(sgn * e_lat.draw(rng, n), e_dep.draw(rng, n), 0.05)
            c.b.target(elbow, e)
            a = self.angle.draw(rng, n)[:, None]
            d = np.cos(a) * (-sgn * c.left) + np.sin(a) * wp.depth_axis
            c.b.target(name, e + 0.95 * forearm * d + 0.01 * wp.normal)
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
class Glance:
    """With probability ``p`` the eyes leave the work for a moment (a screen, a colleague):
    a yaw to either side and a pitch, rad, as :class:`GazeAway`."""

    #: A moment within the interaction, left out of steady postures (the generator's data).
    transient: ClassVar[bool] = True

    p: float
    yaw: R
    pitch: R

    def apply(self, c: Ctx, rng: Rng, n: int) -> None:
        m = rng.random(n) < self.p
        yaw = _sides(rng, n) * self.yaw.draw(rng, n)
        pitch = self.pitch.draw(rng, n)
        keep = c.b.gaze
        c.gaze_dir(yaw, pitch)
        if keep is not None and c.b.gaze is not None:
            c.b.gaze = np.where(m[:, None], c.b.gaze, keep)


@dataclass(frozen=True)
class LookAtDesk:
    """With probability ``p`` the eyes rest on the work surface without working (thinking,
    a phone or notes lying there): lateral and depth offsets, m."""

    #: A moment within the interaction, left out of steady postures (the generator's data).
    transient: ClassVar[bool] = True

    p: float
    lat: R
    dep: R

    def apply(self, c: Ctx, rng: Rng, n: int) -> None:
        m = rng.random(n) < self.p
        at = c.on_desk(self.lat.draw(rng, n), self.dep.draw(rng, n), 0.0)
        if c.b.gaze is not None:
            c.b.gaze = np.where(m[:, None], at, c.b.gaze)


@dataclass(frozen=True)
class Reach:
    """With probability ``p`` the hands are on their way between the lap and the desk (the
    timing of a motion: a fraction ``part`` of the way from the lap)."""

    #: A moment within the interaction, left out of steady postures (the generator's data).
    transient: ClassVar[bool] = True

    p: float
    part: R

    def apply(self, c: Ctx, rng: Rng, n: int) -> None:
        m = rng.random(n) < self.p
        part = self.part.draw(rng, n)[:, None]
        for name, side in (("LeftHand", 1.0), ("RightHand", -1.0)):
            if name not in c.b.targets:
                continue
            at = c.b.targets[name].copy()
            c.lap(side)
            lap = c.b.targets[name]
            c.b.targets[name] = np.where(m[:, None], lap + part * (at - lap), at)


@dataclass(frozen=True)
class Slouch:
    """Posture that varies between people and moments: extra spine flexion and pelvis pitch
    (rad), normal with the given spreads."""

    flex: R
    pitch: R

    def apply(self, c: Ctx, rng: Rng, n: int) -> None:
        c.b.spine += self.flex.draw(rng, n)[:, None]
        c.pitch += self.pitch.draw(rng, n)
