"""Feet and legs: heights of the pinned feet, stance pins (a stance foot stays where it
landed, out of the furniture, within reach of a seated body's hips), and two-bone legs (the
perch of a seated pelvis on a high seat is :mod:`manipret.retargeting.perch`)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from manipret.body.capsules import CAPSULE_RADII
from manipret.body.skeleton import Skeleton
from manipret.constants import DEFAULT_HEIGHT, PENETRATION_TOLERANCE
from manipret.report.volume import furniture_of, trusted_signed_distance
from manipret.retargeting.contacts import SourceContacts
from manipret.retargeting.legs import (
    LEGS,
    leg_crosses,
    leg_depth,
    thigh_seat_depth,
)
from manipret.retargeting.options import TOE_CLEARANCE
from manipret.scene.scene import Scene

__all__ = [
    "pin_heights",
    "StancePins",
    "LEG_REACH",
    "reachable_ankle",
    "seated_pose",
]

#: Fraction of a leg's hip-to-ankle length (thigh plus shin) within which a seated body's
#: feet are placed when they are moved (a straight leg is the IK's singular pose).
LEG_REACH = 0.99
#: A seated body's foot is moved only where its hip, predicted from the pelvis target and the
#: reference pose, is farther than this fraction of the leg's length: the solve tilts the
#: pelvis and bends the trunk to make up the rest. On the demo (drafting stool) the right
#: foot's pin is 1.02 leg lengths from the predicted hip and both are met exactly; moving it
#: 3 cm closer raised the frames with a thigh through the stool from 145 to 172.
LEG_SLACK = 1.03
#: A stance foot lifted more than this (m) off its pin hangs: its support contact is
#: sacrificed (the kept support contact goal is 1 cm).
HANG_TOLERANCE = 0.005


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
    with :meth:`landed_before`. After :meth:`seat`, a foot landing while the body sits lands
    within reach of its hip where the floor allows, and hangs where it cannot.
    """

    def __init__(self, sk: Skeleton, stance: NDArray, moved: NDArray, pin_h: NDArray,
                 floor: float, scene: Scene, margin: float) -> None:  # fmt: skip
        self.sk, self.stance, self.moved, self.pin_h = sk, stance, moved, pin_h
        self.floor, self.scene, self.margin = floor, scene, margin
        self.pin: dict[str, NDArray | None] = {"left_foot": None, "right_foot": None}
        #: (F, J, 3) seated reference pose and (F, 2, 3) its hip joints (NaN off the seat),
        #: set by :meth:`seat`; where each hanging foot hangs (None: on the floor).
        self.pose: NDArray | None = None
        self.hips: NDArray | None = None
        self.hang: dict[str, NDArray | None] = {"left_foot": None, "right_foot": None}
        #: (2,) hip-to-ankle length of each leg (m).
        self.reach = leg_reach(sk)
        #: The source contacts whose ``unreachable`` mask the pins fill (set by :meth:`seat`).
        self.sc: SourceContacts | None = None
        #: Frames over which a hanging foot's shift is ramped out off the seat (:meth:`seat`).
        self.ramp = 1
        # Ankle-to-toe distance of each foot: pins must be reachable, or the IK's top level is
        # never met and no lower level (push-out) can move the body.
        self.foot_len: dict[str, float] = {
            r: float(sk.bone_lengths()[sk.role(r)])
            for r in ("left_toe", "right_toe")
            if r in sk.roles
        }
        self.roles: list[str] = [r for r in ("left_foot", "right_foot") if r in sk.roles]
        #: The clip's seated pelvis is perched (:mod:`~manipret.retargeting.perch`, found on
        #: the whole clip): its thighs clear the seat with the feet on the floor, which then
        #: never hang for a thigh over the seat (:meth:`_hangs_off_seat`).
        self.perched = False
        self.foot_radius = CAPSULE_RADII["foot"] * sk.stature / DEFAULT_HEIGHT

    def seat(self, sc: SourceContacts, pose: NDArray, ramp: int = 1) -> None:
        """Keep the feet of a seated body within its legs' reach: ``pose (F, J, 3)`` the
        reference pose of every seated frame (:func:`seated_pose`; NaN off the seat). A stance foot
        lands where its hip reaches it on the floor (:meth:`_reach_landing`) or, where none
        is, hangs; each seated frame's pins are brought within :data:`LEG_SLACK` leg lengths
        of its hip, that shift ramped out over ``ramp`` frames off the seat. The floor
        targets of the other foot contacts of seated frames are moved within reach (in
        place). A foot lifted off its pin more than :data:`HANG_TOLERANCE` is marked in
        ``sc.unreachable``: it is sacrificed, the seat carries the body. Before, a bar stool's
        seated pelvis was pulled 9 cm into the seat by feet pinned on the floor beyond the
        legs' length. Everything here depends on the frame alone (and on the landing frame
        of its stance), so a part of a clip gets the pins the whole clip gets."""
        self.pose = np.asarray(pose, dtype=np.float64)
        self.hips = _leg_joints(self.sk, self.pose, 1)
        self.sc, self.ramp = sc, max(1, int(ramp))
        if sc.unreachable is None:
            sc.unreachable = np.zeros(sc.near.shape, dtype=bool)
        self._clear_floor_contacts(sc)
        _reach_floor_contacts(self.sk, sc, self.hips, self.reach, self.stance)
        _release_floor_contacts(self.sk, sc, self.pose, self.stance, self.scene, self.ramp)
        self._release_gaps(sc)

    def _clear_floor_contacts(self, sc: SourceContacts) -> None:
        """Floor targets of the feet on frames that are not stance frames, within
        :attr:`ramp` frames of a stance run, moved by the shift that cleared that run's pin
        out of the furniture (:meth:`_landing`, horizontal), faded out with the distance in
        frames (smoothstep); in place in ``sc.snapped``. Before, a foot lifting off or
        landing next to an armchair's base stepped 9.6 and 10.5 cm between its cleared pin
        and its floor target (75_17 → club armchair). Clearing each frame's target on its
        own (tried) jumps between the nearest faces: jerk ×1.70 → ×4.29."""
        if self.stance.ndim != 2:
            return
        for k, r in enumerate(self.roles):
            c = sc.index(r)
            if c < 0:
                continue
            runs = _runs(self.stance[:, k])
            if not runs:
                continue
            offs = []
            for a, _b in runs:
                raw = np.asarray(self.moved[a, self.sk.role(r)], dtype=np.float64)
                off = self._landing(r, self.moved[a], self.pin_h[a])[0] - raw
                offs.append(off * np.array([1.0, 0.0, 1.0]))
            floor_part = np.array([sc.source.parts[int(p)].name == "floor" for p in sc.part[:, c]])
            for f in np.flatnonzero(sc.near[:, c] & floor_part & ~self.stance[:, k]):
                gap = [min(abs(f - a), abs(f - (b - 1))) for a, b in runs]
                n = int(np.argmin(gap))
                w = max(0.0, 1.0 - gap[n] / self.ramp)
                sc.snapped[f, c] += w * w * (3.0 - 2.0 * w) * offs[n]

    def add(self, f: int, targets: dict[str, NDArray], prio: dict[str, int]) -> None:
        """Add frame ``f``'s pins (ankle and toe of each stance foot, priority 0); on a seated
        frame whose hip cannot reach them they are lifted toward it (:meth:`_lift`)."""
        for k, r in enumerate(self.roles):
            planted = bool(self.stance[f, k]) if self.stance.ndim == 2 else False
            if not planted:
                self.pin[r] = None
                continue
            if self.pin[r] is None:
                self._land(
                    r, self.moved[f], self.pin_h[f], None if self.pose is None else self.pose[f]
                )
                self._hang_ahead(k, f)
            pin_now = self.pin[r]
            assert pin_now is not None
            for j, p in zip(self._joints(r), pin_now + self._lift(k, f), strict=True):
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

    def _land(self, r: str, moved: NDArray, pin_h: NDArray, pose: NDArray | None) -> None:
        """Pin foot ``r`` where it lands (:meth:`_landing`), moved within reach of the hip of
        a seated landing frame whose seated reference pose is ``pose (J, 3)``
        (:meth:`_reach_landing`; None or NaN: not seated)."""
        pin = self._landing(r, moved, pin_h)
        self.hang[r] = None
        if pose is not None and not np.isnan(pose[0, 0]):
            k = self.roles.index(r)
            hip = pose[self.sk.role(LEGS[k][1])]
            pin, hangs = self._reach_landing(r, pin, hip, pose)
            if hangs:
                self.hang[r] = self._cleared(self._reference_foot(r, pose))
        self.pin[r] = pin

    def _hangs_off_seat(self, r: str, pin: NDArray, hip: NDArray, pose: NDArray) -> bool:
        """Does foot ``r``, landing while seated at ``pin (1 or 2, 3)`` within reach of the
        hip ``hip (3,)``, hang instead? Where the thigh from the hip down to the pin (knee
        bent toward the knee of the seated reference pose ``pose (J, 3)``) overlaps a seat
        more than :data:`~manipret.constants.PENETRATION_TOLERANCE` (the metric's thigh
        capsule, :func:`thigh_seat_depth`: a seat higher than the source's, the thigh
        sloping down to the floor over its front rim) and the foot where the reference pose
        has it lets the thigh overlap it less, the leg go no deeper into the furniture and
        the foot touch none of it (:func:`_foot_depth`); never on a perched seat
        (:attr:`perched`: the seated reference pose is the unperched one). synth_eating's
        left thigh pressed 1.2 mm into the tulip armchair's cushion, synth_handling's 4.4 cm
        into the swivel stool's front rim."""
        if self.perched:
            return False
        side = self.roles.index(r)
        knee = pose[self.sk.role(LEGS[side][2])]
        depth = thigh_seat_depth(self.sk, side, hip, knee, pin[0], self.scene)
        if depth <= PENETRATION_TOLERANCE:
            return False
        ref = self._reference_foot(r, pose)
        hang = thigh_seat_depth(self.sk, side, hip, knee, ref[0], self.scene)
        if hang >= depth - PENETRATION_TOLERANCE:
            return False
        at_ref, at_pin = (leg_depth(self.sk, side, hip[None], knee[None], a, self.scene)
                          for a in (ref[0], pin[0]))  # fmt: skip
        if at_ref > at_pin - PENETRATION_TOLERANCE:
            return False
        if len(ref) < 2:
            return True
        return _foot_depth(ref, self.scene, self.foot_radius) <= PENETRATION_TOLERANCE

    def _reference_foot(self, r: str, pose: NDArray) -> NDArray:
        """Foot ``r``'s ankle (and toe) ``(1 or 2, 3)`` where the pose ``pose (J, 3)`` has it."""
        return pose[[self.sk.role(j) for j in self._joints(r)]]

    def _cleared(self, pin: NDArray) -> NDArray:
        """An ankle-and-toe ``pin (2, 3)`` moved clear of the furniture
        (:func:`_clear_foot_pin`); an ankle alone is returned as it is."""
        if len(pin) < 2:
            return pin
        return _clear_foot_pin(pin, self.scene, self.margin, self.foot_radius)

    def _reach_landing(
        self, r: str, pin: NDArray, hip: NDArray, pose: NDArray
    ) -> tuple[NDArray, bool]:
        """Foot ``r``'s ``pin (1 or 2, 3)`` landing while seated, hip at ``hip (3,)``. A pin
        within :data:`LEG_SLACK` leg lengths of the hip is kept, unless its thigh would
        slope down through the seat where the reference foot clears it
        (:meth:`_hangs_off_seat`: then it hangs). Else it is moved
        horizontally (the toe with the ankle), clear of the furniture, to where the hip
        reaches it (:data:`LEG_REACH`), if the leg from the hip to it then clears the
        furniture (the thigh over a stool's front edge, :func:`leg_depth`, knee bent toward
        the knee of the seated reference pose ``pose (J, 3)``). Returns the pin and whether
        that failed (a bar stool higher than the legs are long, or a steep thigh through its
        seat): then the foot hangs on the seated frames where the reference pose has it (the
        source's leg pose under the seated pelvis), within the leg's reach (:meth:`_lift`)."""
        side = self.roles.index(r)
        leg = float(self.reach[side])
        if not np.isfinite(leg):
            return pin, False
        if np.linalg.norm(hip - pin[0]) <= LEG_SLACK * leg:
            return pin, self._hangs_off_seat(r, pin, hip, pose)
        floor = pin.copy()
        for _ in range(3):
            ankle, _ok = reachable_ankle(floor[0], hip[None], LEG_REACH * leg)
            floor = floor + (ankle - floor[0])
            floor = self._cleared(floor)
            if np.linalg.norm(hip - floor[0]) <= LEG_REACH * leg + 1e-6:
                knee = pose[self.sk.role(LEGS[side][2])]
                depth = leg_depth(self.sk, side, hip[None], knee[None], floor[0], self.scene)
                if depth <= PENETRATION_TOLERANCE:
                    return floor, False
                break
        return pin, True

    def _hang_ahead(self, k: int, f: int) -> None:
        """Foot ``k`` landed standing on frame ``f`` and stays planted into a seated run, or
        lifts off just before one or landed just after one (:meth:`_seated_near`): when its
        leg from the hip of that seated frame (reference knee bend) to the pin crosses a high
        seat (:func:`leg_crosses`; a foot beside a bar stool under a hip behind its edge:
        75_17's right thigh through the seat on 46 frames, its left thigh on the 20 frames of
        sitting down and standing up), the foot hangs where that frame's seated reference
        pose has it, if that leg does not cross it (:meth:`_lift` eases it in and out; the
        frames between the run and the seat are released by :meth:`_release_gaps`). Also for
        a foot that landed before a part of the clip (:meth:`landed_before`); a part that
        starts inside a seated run of a stance that began standing does not see it."""
        r = self.roles[k]
        if self.hang[r] is not None:
            return
        pin = self.pin[r]
        assert pin is not None
        self.hang[r] = self._hang_for(k, f, pin)
        g = self._seated_near(k, f) if self.hang[r] is not None else None
        if g is not None and g > f:  # sitting down: the frames before the seat, released
            self._release_gap(k, f, g)

    def _hang_for(self, k: int, f: int, pin: NDArray) -> NDArray | None:
        """Where foot ``k``, landed on frame ``f`` at ``pin (1 or 2, 3)``, hangs for the
        seated frame :meth:`_seated_near` finds (:meth:`_hang_ahead`), or None."""
        if self.pose is None or self.hips is None:
            return None
        g = self._seated_near(k, f)
        if g is None:
            return None
        r, hip, pose = self.roles[k], self.hips[g, k], self.pose[g]
        knee = pose[self.sk.role(LEGS[k][2])]
        if not leg_crosses(self.sk, k, hip, knee, pin[0], self.scene):
            return None
        ref = self._reference_foot(r, pose)
        if leg_crosses(self.sk, k, hip, knee, ref[0], self.scene):
            return None
        return self._cleared(ref)

    def _release_gaps(self, sc: SourceContacts) -> None:
        """A stance run of a foot that hangs for a seated frame outside the run
        (:meth:`_seated_near`: sitting down onto, or standing up from, a high seat with the
        foot planted where the thigh would cross the seat): the frames between the run and
        that seated frame (the foot off the floor in the source, not yet seated) have their
        floor contact marked in ``sc.unreachable`` (in place), so that the foot is not pulled
        down to the floor between its lifted pin and the hang. A run whose stance began
        before frame 0 is a landed-before's (:meth:`landed_before`), left alone."""
        if self.stance.ndim != 2 or sc.unreachable is None:
            return
        for k, r in enumerate(self.roles):
            for a, b in _runs(self.stance[:, k]):
                g = self._seated_near(k, a) if a > 0 else None
                if g is None or a <= g < b:
                    continue
                pin = self._landing(r, self.moved[a], self.pin_h[a])
                if self._hang_for(k, a, pin) is not None:
                    self._release_gap(k, a, g)

    def _release_gap(self, k: int, f: int, g: int) -> None:
        """Mark foot ``k``'s floor contact in ``sc.unreachable`` on the frames between frame
        ``f`` of its stance run and the seated frame ``g`` outside it that are not stance
        frames (:meth:`_release_gaps`)."""
        sc, r = self.sc, self.roles[k]
        if sc is None or sc.unreachable is None or r not in sc.roles:
            return
        lo, hi = (f, g) if g > f else (g + 1, f)
        gap = np.arange(lo, hi)[~self.stance[lo:hi, k]]
        sc.unreachable[gap, sc.index(r)] = True

    def _seated_near(self, k: int, f: int) -> int | None:
        """The seated frame whose hip foot ``k``'s stance from frame ``f`` must reach: the
        first seated frame of the stance run (None when the run starts seated), else the
        first of a seated run that starts within :attr:`ramp` frames after the stance ends
        (sitting down: the foot lifts as the hip goes over the seat), else the last of one
        that ends within :attr:`ramp` frames before ``f`` (standing up); None when there is
        none."""
        assert self.hips is not None
        n = len(self.stance)
        run = np.flatnonzero(~self.stance[f:, k]) if self.stance.ndim == 2 else np.array([0])
        end = f + (int(run[0]) if run.size else n - f)
        sat = ~np.isnan(self.hips[:, k, 0])
        if sat[f]:
            return None
        inside = np.flatnonzero(sat[f:end])
        if inside.size:
            return f + int(inside[0])
        after = np.flatnonzero(sat[end : min(n, end + self.ramp)])
        if after.size:
            return end + int(after[0])
        before = np.flatnonzero(sat[max(0, f - self.ramp) : f])
        if before.size:
            return max(0, f - self.ramp) + int(before[-1])
        return None

    def _lift(self, k: int, f: int) -> NDArray:
        """(3,) shift (m) of foot ``k``'s pins on frame ``f``. On a seated frame: to where the
        foot hangs (if it does), then toward the hip where the ankle is farther from it than
        :data:`LEG_REACH` leg lengths (hanging) or :data:`LEG_SLACK` (on the floor: the solve
        makes up the rest). On a frame off the seat: the shift of the nearest seated frame of
        the same stance (of a hanging foot: or just past it) within ``ramp`` frames, faded by
        a smoothstep. A lift over
        :data:`HANG_TOLERANCE` marks the contact in ``sc.unreachable``."""
        if self.hips is None:
            return np.zeros(3)
        pin, hang = self.pin[self.roles[k]], self.hang[self.roles[k]]
        assert pin is not None
        base = pin if hang is None else hang
        fraction = LEG_SLACK if hang is None else LEG_REACH
        n = len(self.stance)
        shift = np.zeros(3)
        for g in sorted(range(max(0, f - self.ramp), min(n, f + self.ramp + 1)),
                        key=lambda g: abs(g - f)):  # fmt: skip
            lo, hi = min(f, g), max(f, g)
            run = self.stance[lo : hi + 1, k]
            # A hanging foot's stance may end before the seated run (:meth:`_seated_near`).
            if not run.all() and (hang is None or len(_runs(run)) != 1):
                continue
            hip = self.hips[g, k]
            if np.isnan(hip[0]):
                continue
            reach = fraction * float(self.reach[k])
            d = base[0] - hip
            dist = float(np.linalg.norm(d))
            shift = base[0] - pin[0] + d * (min(reach / max(dist, 1e-9), 1.0) - 1.0)
            w = max(0.0, 1.0 - abs(g - f) / self.ramp)
            shift *= w * w * (3.0 - 2.0 * w)  # smoothstep: no kink at either end
            break
        sc, r = self.sc, self.roles[k]
        if sc is not None and sc.unreachable is not None and r in sc.roles:
            sc.unreachable[f, sc.index(r)] = bool(shift[1] > HANG_TOLERANCE)
        return shift

    def landed_before(
        self, r: str, moved: NDArray, pin_h: NDArray, pose: NDArray | None = None
    ) -> None:
        """Foot ``r`` is planted on frame 0 and landed on an earlier frame of the whole clip,
        whose transferred joints ``moved (J, 3)``, landing heights ``pin_h (J,)`` and seated
        reference pose ``pose (J, 3)`` (:func:`seated_pose`; None or NaN: not seated) are
        given: it stays pinned there until it lifts, hanging on a seated run ahead as a pin
        landed inside the part would (:meth:`_hang_ahead`, from the part's first frame: a part
        that starts inside the seated run does not see it)."""
        self._land(r, moved, pin_h, pose)
        self._hang_ahead(self.roles.index(r), 0)


def leg_reach(sk: Skeleton) -> NDArray:
    """(2,) float64 m: the hip-to-ankle length (thigh plus shin) of the left and right leg
    (NaN for a side the skeleton lacks)."""
    lengths = sk.bone_lengths()
    out = np.full(2, np.nan)
    for k, (foot, hip, knee) in enumerate(LEGS):
        if all(r in sk.roles for r in (foot, hip, knee)):
            out[k] = float(lengths[sk.role(knee)] + lengths[sk.role(foot)])
    return out


def seated_pose(sk: Skeleton, sc: SourceContacts, ref_rot: NDArray) -> NDArray:
    """(F, J, 3) float64 m: the reference pose (``ref_rot (F, J, 4)``) of every frame whose
    pelvis sits on a source seat that has a target counterpart, with the pelvis (the root) at
    its contact target ``sc.snapped``; NaN on the other frames."""
    n = sc.near.shape[0]
    pose = np.full((n, len(sk), 3), np.nan)
    kp = sc.index("pelvis")
    if kp < 0:
        return pose
    seated = sc.seated() & np.array([sc.part_map.get(int(p)) is not None for p in sc.part[:, kp]])
    if seated.any():
        pose[seated] = sk.forward(np.asarray(ref_rot[seated], dtype=np.float32),
                                  np.asarray(sc.snapped[seated, kp], dtype=np.float32))  # fmt: skip
    return pose


def _leg_joints(sk: Skeleton, pose: NDArray, role_index: int) -> NDArray:
    """(F, 2, 3) the joints of leg role ``role_index`` (0 foot, 1 hip, 2 knee of
    :data:`LEGS`) of both sides in ``pose (F, J, 3)``; NaN for a side without it."""
    out = np.full((len(pose), 2, 3), np.nan)
    for k, leg in enumerate(LEGS):
        if leg[role_index] in sk.roles:
            out[:, k] = pose[:, sk.role(leg[role_index])]
    return out


def reachable_ankle(ankle: NDArray, hips: NDArray, reach: float) -> tuple[NDArray, NDArray]:
    """An ankle position ``(3,)`` m at the height of ``ankle (3,)`` within ``reach`` m of every
    hip of ``hips (n, 3)``: ``ankle`` itself when it is, else the point that repeated
    projections onto the most violated hip's horizontal disc reach from it (a point of the
    discs' intersection nearest ``ankle`` when they meet). Also returns ``(n,)`` bool, which
    hips reach it. A hip higher than ``reach`` above the ankle's height reaches no point:
    it is left out of the projections."""
    a = np.asarray(ankle, dtype=np.float64)
    h = np.asarray(hips, dtype=np.float64).reshape(-1, 3)
    r2 = reach * reach - (h[:, 1] - a[1]) ** 2
    feasible = r2 > 0.0
    c, rad = h[feasible][:, [0, 2]], np.sqrt(np.maximum(r2[feasible], 0.0)) * (1.0 - 1e-6)
    p = a[[0, 2]].copy()
    for _ in range(200):
        if not len(c):
            break
        d = p - c
        dist = np.linalg.norm(d, axis=1)
        k = int(np.argmax(dist - rad))
        if dist[k] <= rad[k]:
            break
        p = c[k] + d[k] / max(float(dist[k]), 1e-12) * rad[k]
    out = np.array([p[0], a[1], p[1]])
    return out, np.linalg.norm(h - out, axis=1) <= reach + 1e-6


def _reach_floor_contacts(
    sk: Skeleton, sc: SourceContacts, hips: NDArray, reach: NDArray, stance: NDArray
) -> None:
    """Floor targets of the feet of seated frames that are not stance frames (``stance (F,
    2)``; those are pinned) farther than :data:`LEG_SLACK` leg lengths (``reach (2,)`` m)
    from their hips (``hips (F, 2, 3)``), moved within :data:`LEG_REACH` in ``sc.snapped``; those that no horizontal move brings within reach are marked
    in ``sc.unreachable`` (in place)."""
    assert sc.unreachable is not None
    for k, (foot, _, _) in enumerate(LEGS):
        c = sc.index(foot)
        if c < 0 or not np.isfinite(reach[k]):
            continue
        leg = float(reach[k])
        floor_part = np.array([sc.source.parts[int(p)].name == "floor" for p in sc.part[:, c]])
        free = ~stance[:, k] if stance.ndim == 2 else np.ones(len(floor_part), dtype=bool)
        rows = np.flatnonzero(sc.near[:, c] & floor_part & free & ~np.isnan(hips[:, k, 0]))
        for f in rows:
            if np.linalg.norm(sc.snapped[f, c] - hips[f, k]) <= LEG_SLACK * leg:
                continue
            sc.snapped[f, c], ok = reachable_ankle(
                sc.snapped[f, c], hips[f, k][None], LEG_REACH * leg
            )
            sc.unreachable[f, c] = not bool(ok[0])


def _release_floor_contacts(
    sk: Skeleton, sc: SourceContacts, pose: NDArray, stance: NDArray, scene: Scene, shortest: int
) -> None:
    """Floor targets of the feet of seated frames that are not stance frames (``stance (F,
    2)``) whose leg from the hip of the seated reference pose ``pose (F, J, 3)`` (knee bent
    toward its knee) crosses a high seat (:func:`leg_crosses`) on most frames of their run
    (consecutive such frames, at least ``shortest`` of them) are marked in
    ``sc.unreachable``, the whole run: the foot
    follows the reference, the seat carries the body (in place; 75_17 on a bar stool: the
    left thigh through the seat on the seated frames). Frame by frame (tried), a foot
    moving over a drafting stool's ring was let go for 2 frames between two stance runs."""
    assert sc.unreachable is not None
    for k, (foot, hip_role, knee_role) in enumerate(LEGS):
        c = sc.index(foot)
        if c < 0 or not all(r in sk.roles for r in (foot, hip_role, knee_role)):
            continue
        floor_part = np.array([sc.source.parts[int(p)].name == "floor" for p in sc.part[:, c]])
        free = ~stance[:, k] if stance.ndim == 2 else np.ones(len(floor_part), dtype=bool)
        hips, knees = pose[:, sk.role(hip_role)], pose[:, sk.role(knee_role)]
        rows = np.flatnonzero(sc.near[:, c] & floor_part & free & ~np.isnan(hips[:, 0]))
        mask = np.zeros(len(floor_part), dtype=bool)
        mask[rows[~sc.unreachable[rows, c]]] = True
        for a, b in (run for run in _runs(mask) if run[1] - run[0] >= shortest):
            cross = [leg_crosses(sk, k, hips[f], knees[f], sc.snapped[f, c], scene)
                     for f in range(a, b)]  # fmt: skip
            if 2 * sum(cross) > b - a:  # most of the run: a foot let go stays let go
                sc.unreachable[a:b, c] = True


def _runs(mask: NDArray) -> list[tuple[int, int]]:
    """``[start, end)`` frame ranges of the True runs of ``mask (F,)``."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def _foot_length_pin(ankle: NDArray, toe: NDArray, length: float) -> NDArray:
    """The toe pin moved to ``length`` from the ankle pin, keeping its height above the ankle
    (within the foot's length) and its horizontal direction."""
    d = toe - ankle
    dy = float(np.clip(d[1], -length, length))
    flat = np.array([d[0], 0.0, d[2]])
    nf = np.linalg.norm(flat)
    flat = flat / nf if nf > 1e-9 else np.array([0.0, 0.0, 1.0])
    return ankle + flat * np.sqrt(max(length * length - dy * dy, 0.0)) + np.array([0.0, dy, 0.0])


def _foot_depth(pin: NDArray, scene: Scene, radius: float) -> float:
    """Deepest overlap (m; negative: the clearance) with the furniture (not the floor) of
    the foot capsule, ``radius`` m around the ankle-to-toe segment of ``pin (2, 3)``; -inf
    without furniture. A foot sunk in a horizontal face (a foot rail's top, a seat), which
    :func:`_clear_foot_pin` does not move, counts as deep as it is."""
    furn = furniture_of(scene)
    if furn is None:
        return -np.inf
    seg = pin[0] + (pin[1] - pin[0]) * np.linspace(0.0, 1.0, 7)[:, None]
    sd, _ = trusted_signed_distance(furn, seg)
    return float(np.max(radius - sd))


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
