"""Checks at the API edge: arrays of real, finite numbers, or an InputError naming the argument."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import DTypeLike, NDArray

from manipret.errors import InputError

__all__ = ["real_array", "positive_number"]


def real_array(value: Any, name: str, dtype: DTypeLike = np.float32) -> NDArray[Any]:
    """``value`` as an array of ``dtype``; :class:`InputError` ``"{name}: …"`` when it is not
    made of real numbers (complex, strings, objects) or holds NaN, Inf or values that overflow
    ``dtype``."""
    try:
        a = np.asarray(value)
    except (TypeError, ValueError) as e:  # ragged lists
        raise InputError(f"{name}: not an array of numbers ({e})") from None
    if a.dtype.kind not in "biuf":
        raise InputError(f"{name}: expected real numbers, got dtype {a.dtype}")
    with np.errstate(over="ignore", invalid="ignore"):
        out = a.astype(dtype, copy=False)
    if out.dtype.kind == "f":
        bad = ~np.isfinite(out)
        if bad.any():
            first = tuple(int(i) for i in np.argwhere(bad)[0])
            raise InputError(
                f"{name}: {int(bad.sum())} values are NaN, infinite or too large for "
                f"{out.dtype} (first at index {first})"
            )
    return out


def positive_number(value: Any, name: str, lo: float = 0.0, hi: float = float("inf"), *,
                    integer: bool = False, allow_lo: bool = False) -> float:  # fmt: skip
    """``value`` as a float in ``(lo, hi]`` (``[lo, hi]`` with ``allow_lo``); an integer when
    ``integer``; :class:`InputError` naming ``name`` otherwise."""
    ok_type = (
        isinstance(value, int | np.integer)
        if integer
        else isinstance(value, int | float | np.integer | np.floating)
    )
    if isinstance(value, bool) or not ok_type:
        kind = "an integer" if integer else "a number"
        raise InputError(f"{name}: expected {kind}, got {value!r}")
    v = float(value)
    if not (np.isfinite(v) and (v >= lo if allow_lo else v > lo) and v <= hi):
        left = "[" if allow_lo else "("
        raise InputError(f"{name}: {value!r} is outside {left}{lo:g}, {hi:g}]")
    return v
