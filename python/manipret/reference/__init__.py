"""Pure-NumPy twins of the Rust core kernels.

They are slow on purpose: plain, readable NumPy that states each algorithm once more, used
as the parity oracle in tests and as the baseline in benchmarks. Each function has the same
inputs and outputs as its counterpart in the core.
"""

from __future__ import annotations

from .descriptors import encode_descriptors, transfer_descriptors
from .geometry import closest_points, raycast
from .kinematics import forward

__all__ = ["forward", "encode_descriptors", "transfer_descriptors", "raycast", "closest_points"]
