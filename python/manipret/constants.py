"""Constants shared across the pipeline: one place for the up axis, the default body height
and the contact/penetration tolerance (Y up, metres)."""

from __future__ import annotations

import numpy as np

__all__ = [
    "UP",
    "DEFAULT_HEIGHT",
    "PENETRATION_TOLERANCE",
    "MAX_COORDINATE",
    "FPS_RANGE",
    "SEATED_PELVIS_HEIGHT",
]

#: The world's up axis, (3,) float64 (Y up, DESIGN.md §2).
UP = np.array([0.0, 1.0, 0.0])
UP.setflags(write=False)

#: Standing height (m) of the default skeleton; sizes "for a 1.75 m body" scale from it.
DEFAULT_HEIGHT = 1.75

#: Depth (m) below which a body point counts as inside furniture: the push-out's trigger and
#: the penetration metric's threshold.
PENETRATION_TOLERANCE = 1e-3

#: Largest coordinate or length (m) a file may give (BVH offsets and positions, scene
#: vertices after units and scale): far beyond any room, far below float32 overflow.
MAX_COORDINATE = 1e5

#: Frame rates (frames per second) a motion may have, inclusive.
FPS_RANGE = (1e-3, 1e5)

#: Height of a seated pelvis joint above the seat's top, m, for a body DEFAULT_HEIGHT tall
#: (scaled with the body): the synthetic data's and the generator's seated pelvis (the hip
#: joints 5 cm above the seat).
SEATED_PELVIS_HEIGHT = 0.085
