"""Per-frame labels of the user's own captures (``manipret train --data``): the labels CSV
reader of :func:`manipret.training.train_on_captures`."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from manipret.errors import InputError

__all__ = ["read_labels_csv"]


def read_labels_csv(path: str | Path, frames: int) -> NDArray[np.bool_]:
    """Per-frame labels from a CSV with a header row and columns ``frame,manipulating[,kind]``
    (``manipulating`` is 1/0 or true/false); every frame of the clip must be listed once."""
    p = Path(path)
    try:
        lines = p.read_text().splitlines()
    except OSError as e:
        raise InputError(f"{p}: cannot read labels: {e}") from None
    if not lines or [c.strip() for c in lines[0].split(",")][:2] != ["frame", "manipulating"]:
        raise InputError(f"{p}:1: header must start with 'frame,manipulating'")
    out = np.zeros(frames, dtype=bool)
    seen = np.zeros(frames, dtype=bool)
    for i, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        cols = [c.strip() for c in line.split(",")]
        try:
            f = int(cols[0])
        except (ValueError, IndexError):
            raise InputError(
                f"{p}:{i}: field 'frame': not an integer: {cols[0] if cols else ''!r}"
            ) from None
        if not 0 <= f < frames:
            raise InputError(f"{p}:{i}: field 'frame': {f} outside the clip's 0..{frames - 1}")
        v = cols[1].lower() if len(cols) > 1 else ""
        if v not in ("0", "1", "true", "false"):
            raise InputError(f"{p}:{i}: field 'manipulating': expected 0/1/true/false, got {v!r}")
        out[f] = v in ("1", "true")
        seen[f] = True
    if not seen.all():
        raise InputError(
            f"{p}: {int((~seen).sum())} frames have no label (first: {int(np.flatnonzero(~seen)[0])})"
        )
    return out
