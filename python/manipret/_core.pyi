# Type stub of the Rust extension manipret._core, checked against the built module by
# `python -m mypy.stubtest manipret._core` in CI. Arrays are C-contiguous float32 (geometry)
# or int32 (indices); shapes are in the docstrings of the Python wrappers that call these.

from typing import TypeAlias, final

import numpy as np
from numpy.typing import NDArray

__all__ = ["__version__", "CoreSkeleton", "CoreScene"]

__version__: str

_F32: TypeAlias = NDArray[np.float32]
_I32: TypeAlias = NDArray[np.int32]

@final
class CoreSkeleton:
    def __new__(cls, parents: _I32, offsets: _F32, lower: _F32, upper: _F32) -> CoreSkeleton: ...
    def __len__(self) -> int: ...
    def forward(self, rotations: _F32, roots: _F32) -> tuple[_F32, _F32]: ...

@final
class CoreScene:
    def __new__(cls, parts: list[tuple[str, _F32, _I32]]) -> CoreScene: ...
    def __len__(self) -> int: ...
    def closed(self) -> list[bool]: ...
    def triangle_counts(self) -> list[int]: ...
    def raycast(
        self, origins: _F32, directions: _F32, max_distance: float
    ) -> tuple[_F32, _I32, _I32, _F32]: ...
    def closest_points(self, points: _F32) -> tuple[_F32, _I32, _I32, _F32, _F32, _F32]: ...
