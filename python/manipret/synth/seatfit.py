"""Fitting the classifier data's body to where the seat is (classifier-only pose code:
the first step of every rule in :data:`manipret.synth.rules.SEATFIT_RULES`; the clips'
:data:`~manipret.synth.rules.RULES` do not use it).

Real furniture puts chairs closer to the desk than the procedural workplaces do (seat centres
4–24 cm behind the front edge, against 28–40 cm); :class:`SitBack` sits the body back on such
a seat and moves what the rules place on the desk further in by what it still lacks.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from manipret.constants import SEATED_PELVIS_HEIGHT, UP
from manipret.scene.workplace import Workplace
from manipret.synth.steps import Ctx, R, Rng

__all__ = ["SitBack", "seat_room", "seat_top"]


def seat_room(wp: Workplace) -> tuple[int, float, float, float | None] | None:
    """Where the seat is along ``forward``: its part index, and distances (m) behind the
    work surface's front edge of the seat region's front and rear edges and of its
    backrest's centre (``None`` without one); ``None`` when the workplace has no seat or
    no scene."""
    if wp.seat is None or wp.scene is None:
        return None
    sup = wp.scene.support_regions()
    if not sup.seats:
        return None
    r = sup.seats[0]
    half = float(np.abs(r.axes[:, :2].T @ wp.forward) @ r.half_extent[:2])
    mid = float((wp.edge - r.center) @ wp.forward)
    back = sup.backrests.get(r.part)
    behind_back = None if back is None else float((wp.edge - back.center) @ wp.forward)
    return r.part, mid - half, mid + half, behind_back


def seat_top(wp: Workplace, part: int, points: NDArray) -> NDArray[np.float64]:
    """Height ``(n,)`` (m, world Y) of the seat part's top under each point ``(n, k, 3)``:
    the highest of the ``k`` points' first hits of a ray down from 10 cm above the seat
    centre (NaN where none of them lands on the seat part)."""
    assert wp.scene is not None and wp.seat is not None
    n, k = points.shape[:2]
    o = np.array(points, dtype=np.float64).reshape(-1, 3)
    o[:, 1] = wp.seat[1] + 0.10
    d = np.broadcast_to(-UP, o.shape)
    hits = wp.scene.raycast(o.astype(np.float32), d.astype(np.float32), max_distance=0.3)
    y = np.where(hits.part == part, hits.point[:, 1], -np.inf).reshape(n, k)
    top = y.max(axis=1)
    return np.where(np.isfinite(top), top, np.nan)


@dataclass(frozen=True)
class SitBack:
    """Posture from where the seat is (the classifier data's rules,
    :data:`manipret.synth.rules.SEATFIT_RULES`): a seated pelvis closer than ``gap``
    (m behind the desk's front edge, for a 1.75 m body) sits back on the seat, as far as
    the seat allows (:attr:`REAR_MARGIN` inside its rear edge, :attr:`BACKREST_ROOM` ahead
    of its backrest; never forward), the feet with it, at the height of the seat's top
    under the thighs (:func:`seat_top`: a real chair's seat is not flat); then whatever the
    rules place on the desk (hands, elbows, gaze, a resting head) moves into it by what the
    pelvis still lacks of :attr:`REFERENCE` (``Ctx.reach``; at most to
    :data:`~manipret.synth.steps.DESK_BACK_MARGIN` from the desk's back edge), so the arms keep the posture they have at a desk the seat
    is well behind.

    Without it a chair pushed under the desk (real scenes: seat centres 4–24 cm behind the
    edge) put the trunk into the edge or, with the hands and forearms at the edge, leaned
    it back until the head was 14–24 cm behind the pelvis."""

    REAR_MARGIN: ClassVar[float] = 0.06
    BACKREST_ROOM: ClassVar[float] = 0.11
    REFERENCE: ClassVar[float] = 0.26

    gap: R

    def apply(self, c: Ctx, rng: Rng, n: int) -> None:
        want = self.gap.draw(rng, n) * c.s
        room = seat_room(c.wp)
        b = c.b
        behind = (c.wp.edge - b.pelvis) @ c.fwd
        if c.seated and room is not None:
            part, _, rear, back = room
            hi = rear - self.REAR_MARGIN * c.s
            if back is not None:
                hi = min(hi, back - self.BACKREST_ROOM * c.s)
            move = np.maximum(0.0, np.minimum(want, hi) - behind)
            step = -c.fwd * move[:, None]
            behind = behind + move
            # The seat's top under the thighs: hip joints ±9 cm, up to 35 cm ahead.
            ahead = np.linspace(0.0, 0.35, 8) * c.s
            pts = (
                (b.pelvis + step)[:, None, None, :]
                + ahead[None, :, None, None] * c.fwd
                + np.array([-0.09, 0.09])[None, None, :, None] * c.s * c.left
            ).reshape(n, -1, 3)
            top = seat_top(c.wp, part, pts)
            y = np.where(np.isnan(top), b.pelvis[:, 1], top + SEATED_PELVIS_HEIGHT * c.s)
            step[:, 1] = y - b.pelvis[:, 1]
            b.pelvis = b.pelvis + step
            c.head_est = c.head_est + step
            b.targets["Hips"] = b.targets["Hips"] + step
            hip_y = b.pelvis[:, 1] - (SEATED_PELVIS_HEIGHT - 0.05) * c.s
            for name in ("LeftFoot", "RightFoot"):
                foot = b.targets[name]
                foot[:, [0, 2]] += step[:, [0, 2]]
                # Feet on the floor, or dangling from a high seat (as in rules._base).
                shin = float(np.linalg.norm(c.sk.offsets[c.sk.index(name)]))
                foot[:, 1] = np.maximum(c.wp.floor + 0.039 * c.h, hip_y - 0.97 * shin)
        if c.seated:  # a standing body steps to the desk as it likes
            c.reach = np.maximum(0.0, self.REFERENCE * c.s - behind)
