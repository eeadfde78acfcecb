"""Pure-NumPy twins of the Rust core kernels.

They are slow on purpose: plain, readable NumPy that states each algorithm once more, used
as the parity oracle in tests and as the baseline in benchmarks. Each function has the same
inputs and outputs as its counterpart in the core.
"""

from __future__ import annotations

from manipret.twins.descriptors import encode_descriptors, transfer_descriptors
from manipret.twins.features import manipulation_features
from manipret.twins.ik import solve_ik
from manipret.twins.motion import solve_motion_batch
from manipret.twins.scene import closest_points, raycast
from manipret.twins.skeleton import forward

__all__ = [
    "forward",
    "solve_ik",
    "solve_motion_batch",
    "raycast",
    "closest_points",
    "encode_descriptors",
    "transfer_descriptors",
    "manipulation_features",
]
