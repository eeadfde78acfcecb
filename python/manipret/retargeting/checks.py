"""Argument checks of :func:`~manipret.retargeting.pipeline.retarget` and its options: every
bad argument an :class:`~manipret.InputError` naming it."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from manipret.body.motion import Motion
from manipret.checks import positive_number
from manipret.errors import InputError
from manipret.scene.scene import Scene

__all__ = ["OPTION_RANGES", "check_options", "check_retarget_args", "check_frames", "check_lead"]

#: ``field: (low, high, integer)``, inclusive, of every numeric RetargetOptions field.
OPTION_RANGES: dict[str, tuple[float, float, bool]] = {
    "samples": (1, 1_000_000, True),
    "seed": (0, 2**63 - 1, True),
    "contact_distance": (0.0, 10.0, False),
    "label_min_duration": (0.0, 3600.0, False),
    "transition": (0.0, 3600.0, False),
    "contact_ease": (0.0, 3600.0, False),
    "seat_reach": (0.0, 10.0, False),
    "penetration_margin": (0.0, 10.0, False),
    "penetration_passes": (0, 1000, True),
    "perch": (0.0, 10.0, False),
    "legroom_passes": (0, 100, True),
    "posture_weight": (0.0, 1e6, False),
    "reference_smoothing": (0.0, 3600.0, False),
    "smoothing": (0.0, 3600.0, False),
}


def check_options(opt: Any) -> None:
    """Raise InputError ``"RetargetOptions.<field>: …"`` for a value outside :data:`OPTION_RANGES`."""
    for name, (lo, hi, integer) in OPTION_RANGES.items():
        positive_number(
            getattr(opt, name), f"RetargetOptions.{name}", lo, hi, integer=integer, allow_lo=True
        )
    if opt.warm_start not in ("reference", "previous"):
        raise InputError(
            f"RetargetOptions.warm_start: {opt.warm_start!r}; expected 'reference' or 'previous'"
        )
    if opt.solver not in ("space-time", "per-frame"):
        raise InputError(
            f"RetargetOptions.solver: {opt.solver!r}; expected 'space-time' or 'per-frame'"
        )


def check_retarget_args(
    motion: object, source: object, target: object, options: object, options_type: type
) -> None:
    """The types of retarget()'s arguments and a motion of at least one frame."""
    if not isinstance(motion, Motion):
        raise InputError(f"retarget: motion: expected a Motion, got {type(motion).__name__}")
    if len(motion) == 0:
        raise InputError("retarget: motion: it has no frames (F = 0)")
    for name, scene in (("source", source), ("target", target)):
        if not isinstance(scene, Scene):
            raise InputError(f"retarget: {name}: expected a Scene, got {type(scene).__name__}")
    if options is not None and not isinstance(options, options_type):
        raise InputError(
            f"retarget: options: expected RetargetOptions, got {type(options).__name__}"
        )


def check_frames(frames: object, n_frames: int) -> tuple[int, int]:
    """``(start, end)`` of retarget()'s ``frames`` argument (``None``: every frame), checked:
    integers with ``0 <= start < end <= n_frames``."""
    if frames is None:
        return 0, n_frames
    pair: tuple[Any, ...] = tuple(frames) if isinstance(frames, (tuple, list)) else ()
    ints = all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in pair)
    if len(pair) != 2 or not ints:
        raise InputError(f"retarget: frames: expected (start, end) integers, got {frames!r}")
    start, end = int(pair[0]), int(pair[1])
    if not 0 <= start < end <= n_frames:
        raise InputError(
            f"retarget: frames: ({start}, {end}) is not a range of the motion's {n_frames} "
            "frames (0 <= start < end <= F)"
        )
    return start, end


def check_lead(lead: object, frames: int, joints: int) -> tuple[NDArray, NDArray] | None:
    """retarget()'s ``lead`` as float32 ``(rotations (m, J, 4), roots (m, 3))``, checked:
    ``1 <= m <= frames`` (the frames retargeted), finite, ``J = joints``; ``None`` stays."""
    if lead is None:
        return None
    pair = tuple(lead) if isinstance(lead, (tuple, list)) else ()
    arrays = [np.asarray(a, dtype=np.float32) for a in pair] if len(pair) == 2 else []
    m = len(arrays[0]) if arrays and arrays[0].ndim else 0
    if (
        not arrays
        or not 1 <= m <= frames
        or arrays[0].shape != (m, joints, 4)
        or arrays[1].shape != (m, 3)
        or not all(np.isfinite(a).all() for a in arrays)
    ):
        got = [np.shape(a) for a in pair] if pair else type(lead).__name__
        raise InputError(
            f"retarget: lead: expected finite (rotations (m, {joints}, 4), roots (m, 3)) with "
            f"1 <= m <= {frames}, got {got}"
        )
    return arrays[0], arrays[1]
