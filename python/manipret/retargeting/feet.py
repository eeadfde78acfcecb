"""Feet and legs: heights of the pinned feet, stance pins (a stance foot stays where it
landed, out of the furniture), and the perch of a seated pelvis on a seat much higher than
the source's."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from manipret.body.capsules import CAPSULE_RADII
from manipret.body.skeleton import Skeleton
from manipret.constants import DEFAULT_HEIGHT, PENETRATION_TOLERANCE
from manipret.report.volume import furniture_of, trusted_signed_distance
from manipret.retargeting.contacts import SourceContacts, distance_to_part
from manipret.retargeting.options import TOE_CLEARANCE, RetargetOptions
from manipret.retargeting.timing import _smooth_rows
from manipret.scene.scene import Scene

__all__ = [
    "pin_heights",
    "StancePins",
    "perch_slide",
    "apply_perch",
    "PERCH_PROBES",
]

#: Frames of the whole clip, on an even grid, from which the perch's slide is found: a
#: part of a long clip (a chunk) finds the same slide as the whole clip.
PERCH_PROBES = 64


def pin_heights(sk: Skeleton, src_pos: NDArray, source_floor: float | None) -> NDArray:
    """(F, J) heights (m) at which joints land above the target floor: their source heights
    above the source floor, toes never below :data:`TOE_CLEARANCE` (a source toe dipping into
    its floor would pin the target toe inside the floor)."""
    pin_h = src_pos[..., 1] - (source_floor or 0.0)
    scale = sk.stature / DEFAULT_HEIGHT
    for r in ("left_toe", "right_toe"):
        if r in sk.roles:
            pin_h[:, sk.role(r)] = np.maximum(pin_h[:, sk.role(r)], TOE_CLEARANCE * scale)
    return pin_h


class StancePins:
    """Stance feet pinned where they land in the target, frame by frame (in order).

    stance : (F, 2) bool stance of the left and right foot (source); moved : (F, J, 3)
    transferred joints; pin_h : (F, J) landing heights; floor : target floor height; margin :
    how far out of the furniture a landing foot is moved. A foot already planted on frame 0
    (a part of a longer clip whose stance began before it) is pinned where it landed, set
    with :meth:`landed_before`.
    """

    def __init__(self, sk: Skeleton, stance: NDArray, moved: NDArray, pin_h: NDArray,
                 floor: float, scene: Scene, margin: float) -> None:  # fmt: skip
        self.sk, self.stance, self.moved, self.pin_h = sk, stance, moved, pin_h
        self.floor, self.scene, self.margin = floor, scene, margin
        self.pin: dict[str, NDArray | None] = {"left_foot": None, "right_foot": None}
        # Ankle-to-toe distance of each foot: pins must be reachable, or the IK's top level is
        # never met and no lower level (push-out) can move the body.
        self.foot_len: dict[str, float] = {
            r: float(sk.bone_lengths()[sk.role(r)])
            for r in ("left_toe", "right_toe")
            if r in sk.roles
        }
        self.roles: list[str] = [r for r in ("left_foot", "right_foot") if r in sk.roles]
        self.foot_radius = CAPSULE_RADII["foot"] * sk.stature / DEFAULT_HEIGHT

    def add(self, f: int, targets: dict[str, NDArray], prio: dict[str, int]) -> None:
        """Add frame ``f``'s pins (ankle and toe of each stance foot, priority 0)."""
        for k, r in enumerate(self.roles):
            planted = bool(self.stance[f, k]) if self.stance.ndim == 2 else False
            if not planted:
                self.pin[r] = None
                continue
            if self.pin[r] is None:
                self.pin[r] = self._landing(r, self.moved[f], self.pin_h[f])
            pin_now = self.pin[r]
            assert pin_now is not None
            for j, p in zip(self._joints(r), pin_now, strict=True):
                targets[j] = p
                prio[j] = 0

    def _joints(self, r: str) -> list[str]:
        toe = r.replace("foot", "toe")
        return [r] + ([toe] if toe in self.sk.roles else [])

    def _landing(self, r: str, moved: NDArray, pin_h: NDArray) -> NDArray:
        """Where foot ``r`` lands on a frame with transferred joints ``moved (J, 3)`` and
        landing heights ``pin_h (J,)``: ankle (and toe) pins ``(1 or 2, 3)`` float64 m at
        their source heights above the target floor, the toe a foot's length from the ankle,
        the foot clear of the furniture."""
        pinned = self._joints(r)
        idx = [self.sk.role(j) for j in pinned]
        pin = np.asarray(moved, dtype=np.float64)[idx].copy()
        pin[:, 1] = self.floor + np.asarray(pin_h, dtype=np.float64)[idx]
        if len(pinned) == 2:
            pin[1] = _foot_length_pin(pin[0], pin[1], self.foot_len[pinned[1]])
            pin = _clear_foot_pin(pin, self.scene, self.margin, self.foot_radius)
        return pin

    def landed_before(self, r: str, moved: NDArray, pin_h: NDArray) -> None:
        """Foot ``r`` is planted on frame 0 and landed on an earlier frame of the whole clip,
        whose transferred joints ``moved (J, 3)`` and landing heights ``pin_h (J,)`` are given:
        it stays pinned there until it lifts."""
        self.pin[r] = self._landing(r, moved, pin_h)


def perch_slide(
    sk: Skeleton,
    probe: SourceContacts,
    ref_rot: NDArray,
    moved: NDArray,
    pin_h: NDArray,
    forward: NDArray,
    floor: float,
    target: Scene,
    opt: RetargetOptions,
) -> NDArray:
    """A seat much higher than the source's: the slide ``(3,)`` float64 m of the seated pelvis
    toward the seat's front edge that lets the thighs reach the feet on the floor without
    passing through the seat (zero when none is needed). Found on probe frames of the whole
    clip (:data:`PERCH_PROBES` of them, evenly spaced): ``probe`` their source contacts,
    ``ref_rot (n, J, 4)`` their turned source rotations, ``moved (n, J, 3)`` transferred
    joints, ``pin_h (n, J)`` landing heights. The pelvis keeps its distance to the seat (the
    support contact's measure), the feet stay where the descriptors put them."""
    kp = probe.index("pelvis")
    if kp < 0 or opt.perch <= 0:
        return np.zeros(3)
    seated = probe.seated()
    tgt_seat = probe.part_map.get(int(probe.part[seated, kp][0])) if seated.any() else None
    if tgt_seat is None:
        return np.zeros(3)
    fwd = np.asarray(forward, dtype=np.float64) * np.array([1.0, 0.0, 1.0])
    fwd /= np.linalg.norm(fwd)
    s = _perch_shift(
        sk, ref_rot[seated], probe.snapped[seated, kp], moved[seated], pin_h[seated],
        floor, target, tgt_seat, fwd, opt.perch,
    )  # fmt: skip
    return s * fwd


def apply_perch(
    slide: NDArray, sc: SourceContacts, ref_root: NDArray, opt: RetargetOptions, fps: float
) -> None:
    """Slide the seated pelvis by ``slide (3,)`` m (:func:`perch_slide`): its contact target in
    ``sc.snapped`` and the reference roots ``ref_root (F, 3)``, in place, ramped in and out of
    seated runs so that the pelvis never jumps."""
    kp = sc.index("pelvis")
    if kp < 0 or not np.any(slide):
        return
    seated = sc.seated()
    sig = max(1.0, 0.5 * opt.transition * fps)
    ramp = _smooth_rows(seated.astype(np.float64), np.arange(len(ref_root)), sig)
    w = np.minimum(1.0, 2.0 * ramp[:, 0])
    w[seated] = 1.0
    sc.snapped[:, kp] += w[:, None] * slide
    ref_root += w[:, None] * slide


def _foot_length_pin(ankle: NDArray, toe: NDArray, length: float) -> NDArray:
    """The toe pin moved to ``length`` from the ankle pin, keeping its height above the ankle
    (within the foot's length) and its horizontal direction."""
    d = toe - ankle
    dy = float(np.clip(d[1], -length, length))
    flat = np.array([d[0], 0.0, d[2]])
    nf = np.linalg.norm(flat)
    flat = flat / nf if nf > 1e-9 else np.array([0.0, 0.0, 1.0])
    return ankle + flat * np.sqrt(max(length * length - dy * dy, 0.0)) + np.array([0.0, dy, 0.0])


def _clear_foot_pin(pin: NDArray, scene: Scene, margin: float, radius: float = 0.0) -> NDArray:
    """Ankle and toe pins ``(2, 3)`` moved together, horizontally, until the foot's capsule
    (``radius`` m around the ankle-to-toe segment) is ``margin`` clear of the furniture (a foot
    landing where the descriptors put it may be inside a table's foot bar or an armchair's
    skirt): the foot then lands next to it and stays pinned there. The floor does not count
    (heights are the pins')."""
    furn = furniture_of(scene)
    if furn is None:
        return pin
    t = np.linspace(0.0, 1.0, 7)[:, None]
    pin = pin.copy()
    for _ in range(4):
        seg = pin[0] + (pin[1] - pin[0]) * t
        sd, cp = trusted_signed_distance(furn, seg)
        gap = sd - radius
        k = int(np.argmin(gap))
        if gap[k] >= -PENETRATION_TOLERANCE:
            break
        away = seg[k] - np.asarray(cp.point[k], dtype=np.float64)
        if sd[k] < 0:
            away = -away
        if np.linalg.norm(away) < 1e-6:
            away = np.asarray(cp.normal[k], dtype=np.float64)
        n = away * np.array([1.0, 0.0, 1.0])
        nn = np.linalg.norm(n)
        if nn < 0.3 * max(float(np.linalg.norm(away)), 1e-9):  # a foot on a horizontal face
            break
        pin += (n / nn) * (float(-gap[k]) + margin)
    return pin


def _two_bone_knee(hip: NDArray, ankle: NDArray, l1: float, l2: float, bend: NDArray) -> NDArray:
    """Knee of a leg from ``hip`` to ``ankle`` (``(..., 3)``), bent toward ``bend`` (3,)."""
    d_vec = ankle - hip
    d = np.linalg.norm(d_vec, axis=-1, keepdims=True)
    u = d_vec / np.maximum(d, 1e-9)
    d = np.clip(d, abs(l1 - l2) + 1e-6, l1 + l2 - 1e-6)
    a = (l1 * l1 - l2 * l2 + d * d) / (2 * d)
    h = np.sqrt(np.maximum(l1 * l1 - a * a, 0.0))
    b = bend - np.sum(bend * u, axis=-1, keepdims=True) * u
    b /= np.maximum(np.linalg.norm(b, axis=-1, keepdims=True), 1e-9)
    return hip + a * u + h * b


def _perch_shift(
    sk, rot, pelvis, moved, pin_h, floor, scene: Scene, seat: int, fwd: NDArray, longest: float
) -> float:
    """How far (m) to slide seated pelvis targets along ``fwd`` so that the legs, from the hip
    joints to the feet where they land, clear the target furniture.

    rot : (n, J, 4) reference rotations of the seated frames; pelvis : (n, 3) pelvis targets;
    moved : (n, J, 3) transferred joints (the feet's horizontal landing points); pin_h :
    (n, J) the feet's heights above the floor. The legs are modelled as two bones bent
    forward. Returns the smallest slide in 1 cm steps up to ``longest`` whose deepest leg
    point is outside (or above the tolerance), the least deep one if none is, 0 when the
    legs already clear or the slide would lift the pelvis off the seat by more than 5 mm.
    """
    legs = [
        (sk.role(t), sk.role(s), sk.role(f))
        for t, s, f in (
            ("left_thigh", "left_shin", "left_foot"),
            ("right_thigh", "right_shin", "right_foot"),
        )
        if t in sk.roles and s in sk.roles and f in sk.roles
    ]
    if not legs or len(pelvis) == 0:
        return 0.0
    # The pelvis is the root joint (offset 0): its target is the root position.
    pos = sk.forward(rot.astype(np.float32), np.asarray(pelvis, dtype=np.float32))
    lengths = sk.bone_lengths()
    t = np.array([0.25, 0.5, 0.75])[:, None]
    base = distance_to_part(scene, seat, pelvis)
    best, best_depth = 0.0, np.inf
    for s in np.arange(0.0, longest + 1e-9, 0.01):
        off = s * fwd
        if s > 0:
            lift = distance_to_part(scene, seat, pelvis + off) - base
            if np.max(np.abs(lift)) > 0.005:
                break
        pts = []
        for tj, sj, fj in legs:
            hip = pos[:, tj].astype(np.float64) + off
            ankle = moved[:, fj].astype(np.float64).copy()
            ankle[:, 1] = floor + pin_h[:, fj]
            knee = _two_bone_knee(hip, ankle, float(lengths[sj]), float(lengths[fj]), fwd)
            for a, b in ((hip, knee), (knee, ankle)):
                pts.append(a[:, None] + (b - a)[:, None] * t[None])
            pts.append(knee[:, None])
        p = np.concatenate(pts, axis=1).reshape(-1, 3)
        depth = -float(np.min(scene.closest_points(p.astype(np.float32)).signed_distance))
        if depth < best_depth - 1e-4:
            best, best_depth = float(s), depth
        if depth <= 0.0:
            break
    return best
