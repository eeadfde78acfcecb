# Type stub of the Rust extension manipret._core, checked against the built module by
# `python -m mypy.stubtest manipret._core` in CI. Arrays are C-contiguous float32 (geometry)
# or int32 (indices); shapes are in the docstrings of the Python wrappers that call these.

from typing import TypeAlias, final

import numpy as np
from numpy.typing import NDArray

__all__ = ["__version__", "CoreSkeleton", "solve_ik_batch"]

__version__: str

_F32: TypeAlias = NDArray[np.float32]
_I32: TypeAlias = NDArray[np.int32]

@final
class CoreSkeleton:
    def __new__(cls, parents: _I32, offsets: _F32, lower: _F32, upper: _F32) -> CoreSkeleton: ...
    def __len__(self) -> int: ...
    def forward(self, rotations: _F32, roots: _F32) -> tuple[_F32, _F32]: ...

def solve_ik_batch(
    skeleton: CoreSkeleton,
    position_joints: _I32,
    position_priorities: _I32,
    positions: _F32,
    position_weights: _F32,
    orientation_joints: _I32,
    orientation_priorities: _I32,
    orientations: _F32,
    orientation_weights: _F32,
    reference_rotations: _F32,
    reference_roots: _F32,
    init_rotations: _F32,
    init_roots: _F32,
    limbs: _I32,
    fixed: NDArray[np.bool_],
    posture_weight: float,
    iterations: int,
    tolerance: float,
) -> tuple[_F32, _F32, _F32, _F32, NDArray[np.uint32]]: ...
