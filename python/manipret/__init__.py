"""manipret: manipulation-aware retargeting of human–furniture interaction motion.

The algorithms run in a Rust core (``manipret._core``); this package is the public API.
Conventions: Y up, metres, radians, quaternions xyzw (see :mod:`manipret.rotations`).
"""

from __future__ import annotations

from . import reference, rotations
from ._core import __version__ as _core_version
from .errors import BvhError, InputError, ManipretError, ModelError, SceneError, SkeletonError
from .ik import IKResult, solve_ik
from .motion import Motion
from .skeleton import Skeleton

__version__ = "0.1.0"
assert _core_version == __version__, "manipret._core and the Python package are out of step"

__all__ = [
    "__version__",
    "ManipretError",
    "InputError",
    "SkeletonError",
    "BvhError",
    "SceneError",
    "ModelError",
    "Skeleton",
    "Motion",
    "IKResult",
    "solve_ik",
    "reference",
    "rotations",
]
