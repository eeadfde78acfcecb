"""Seated pelvis targets steadied in the seat's plane (:func:`steady_on_seat`)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from manipret.retargeting.timing import smooth_rows
from manipret.scene.scene import Scene

__all__ = ["SEAT_STEADY", "steady_on_seat"]

#: Gaussian sigma (s) over which a seated pelvis target's place in the seat's plane is
#: smoothed (:func:`steady_on_seat`).
SEAT_STEADY = 2.0 / 30.0


def steady_on_seat(snapped: NDArray, roles: list[str], held: tuple[NDArray, NDArray],
                   pm: dict[int, int | None], scenes: tuple[Scene, Scene],
                   sigma: float) -> None:  # fmt: skip
    """The pelvis targets of ``snapped (F, C, 3)`` (m) that touch a source seat (``held[0]
    (F, C)``: the nearest source part of each contact where it is near, -1 elsewhere),
    smoothed over each run of consecutive frames (numbered ``held[1] (F,)``; Gaussian of
    ``sigma`` frames) in the target seat region's plane, their height above it kept (in
    place); the approach and the rise (not touching) keep their targets: smoothed over all
    frames whose nearest part is the seat, 75_18 -> island counter's pelvis sat down 5 cm off
    to the side (sits 0.97 -> 0.82). Offset along the nearest face's normal, a target 10 cm
    above a tessellated seat stepped 3-5 mm in the seat's plane where the nearest face
    changed (synth_eating: the pelvis target's jerk 26 m/s³, the source pelvis's 1): the
    seated pelvis is a hard target, so the output did too."""
    if "pelvis" not in roles:
        return
    c = roles.index("pelvis")
    tgt_regions = {r.part: r for r in scenes[1].support_regions().seats}
    for r in scenes[0].support_regions().seats:
        tp = pm.get(r.part)
        rt = tgt_regions.get(tp) if tp is not None else None
        idx = np.flatnonzero(held[0][:, c] == r.part)
        if rt is None or len(idx) < 2:
            continue
        ax = np.asarray(rt.axes, dtype=np.float64)
        local = (snapped[idx, c] - rt.center) @ ax
        local[:, :2] = smooth_rows(local[:, :2], np.asarray(held[1])[idx], sigma)
        snapped[idx, c] = rt.center + local @ ax.T
