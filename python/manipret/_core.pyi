# Type stub of the Rust extension manipret._core, checked against the built module by
# `python -m mypy.stubtest manipret._core` in CI. Arrays are C-contiguous float32 (geometry)
# or int32 (indices); shapes are in the docstrings of the Python wrappers that call these.

from typing import Protocol, TypeAlias, final

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "__version__",
    "CoreSkeleton",
    "CoreSvc",
    "CoreMlp",
    "CoreDescriptors",
    "CoreScene",
    "solve_ik_batch",
    "solve_motion_batch",
    "manipulation_features",
    "set_threads",
    "get_threads",
    "get_slot",
    "FK_UNIT_TOLERANCE",
    "FK_MAX_COORDINATE",
]

__version__: str
#: Largest | |q|² − 1 | of a rotation the FK accepts (the core's skeleton::UNIT_TOLERANCE).
FK_UNIT_TOLERANCE: float
#: Largest |coordinate| (m) of a root the FK accepts (skeleton::MAX_COORDINATE).
FK_MAX_COORDINATE: float

_F32: TypeAlias = NDArray[np.float32]
_I32: TypeAlias = NDArray[np.int32]
_F64: TypeAlias = NDArray[np.float64]

@final
class CoreSkeleton:
    def __new__(cls, parents: _I32, offsets: _F32, lower: _F32, upper: _F32) -> CoreSkeleton: ...
    def __len__(self) -> int: ...
    def forward(
        self, rotations: _F32, roots: _F32, threads: int | None = None
    ) -> tuple[_F32, _F32]: ...

@final
class CoreSvc:
    def __new__(
        cls,
        mean: _F64,
        scale: _F64,
        support: _F64,
        dual_coef: _F64,
        intercept: float,
        gamma: float,
    ) -> CoreSvc: ...
    @property
    def n_features(self) -> int: ...
    @property
    def n_support(self) -> int: ...
    def decision_function(self, x: _F64) -> _F64: ...

@final
class CoreMlp:
    def __new__(
        cls,
        coefs: list[_F64],
        intercepts: list[_F64],
        activation: str,
        x_mean: _F64,
        x_scale: _F64,
        y_mean: _F64,
        y_scale: _F64,
    ) -> CoreMlp: ...
    @property
    def n_inputs(self) -> int: ...
    @property
    def n_outputs(self) -> int: ...
    def predict(self, x: _F64) -> _F64: ...

@final
class CoreDescriptors:
    @staticmethod
    def encode(
        positions: _F32,
        samples_pos: _F32,
        frames: _F32,
        normals: _F32,
        body_height: float,
        fade_fraction: float,
        mask: NDArray[np.bool_] | None = None,
        parts: _I32 | None = None,
    ) -> CoreDescriptors: ...
    def transfer(self, target_pos: _F32, target_frames: _F32) -> _F32: ...
    @property
    def n_frames(self) -> int: ...
    @property
    def n_joints(self) -> int: ...
    @property
    def n_samples(self) -> int: ...
    @property
    def n_parts(self) -> int: ...
    @property
    def nnz(self) -> int: ...
    @property
    def indptr(self) -> NDArray[np.int64]: ...
    @property
    def indices(self) -> _I32: ...
    @property
    def weights(self) -> _F32: ...
    @property
    def offsets(self) -> _F32: ...
    @property
    def nearest_distance(self) -> _F32: ...
    @property
    def nearest_index(self) -> _I32: ...
    @property
    def part_share(self) -> _F32: ...
    @property
    def part_distance(self) -> _F32: ...
    @property
    def fallback(self) -> NDArray[np.bool_]: ...
    @property
    def mask(self) -> NDArray[np.bool_]: ...

@final
class CoreScene:
    def __new__(cls, parts: list[tuple[str, _F32, _I32]]) -> CoreScene: ...
    def __len__(self) -> int: ...
    def closed(self) -> list[bool]: ...
    def triangle_counts(self) -> list[int]: ...
    def raycast(
        self, origins: _F32, directions: _F32, max_distance: float, threads: int | None = None
    ) -> tuple[_F32, _I32, _I32, _F32]: ...
    def closest_points(
        self, points: _F32, threads: int | None = None
    ) -> tuple[_F32, _I32, _I32, _F32, _F32, _F32]: ...

class _IkBatch(Protocol):
    """What ``solve_ik_batch`` reads (``manipret.ik.solve.IkBatch``)."""

    pos_joints: _I32
    pos_prio: _I32
    positions: _F32
    pos_weights: _F32
    ori_joints: _I32
    ori_prio: _I32
    orientations: _F32
    ori_weights: _F32
    ref_rot: _F32
    ref_root: _F32
    init_rot: _F32
    init_root: _F32
    limbs: _I32
    fixed: NDArray[np.bool_]
    posture_weight: float
    iterations: int
    tolerance: float

def solve_ik_batch(
    skeleton: CoreSkeleton, batch: _IkBatch
) -> tuple[_F32, _F32, _F32, _F32, NDArray[np.uint32]]: ...

class _MotionBatch(Protocol):
    """What ``solve_motion_batch`` reads (``manipret.ik.motion.MotionBatch``)."""

    target_joints: _I32
    targets: _F32
    target_weights: _F32
    ref_rot: _F32
    ref_root: _F32
    init_rot: _F32
    init_root: _F32
    dyn_rot: _F32
    dyn_root: _F32
    fixed: NDArray[np.bool_]
    bones: _I32
    radii: _F32
    floor_radii: _F32
    furniture: CoreScene | None
    floor: float | None
    fps: float
    posture_weight: float
    root_weight: float
    acceleration_weight: float
    velocity_weight: float
    collision_weight: float
    margin: float
    spacing: float
    iterations: int
    window: int
    overlap: int

def solve_motion_batch(skeleton: CoreSkeleton, batch: _MotionBatch) -> tuple[_F32, _F32, int]: ...
def manipulation_features(
    scene: CoreScene,
    heads: _F32,
    gaze_frames: _F32,
    positions: _F32,
    cone: _F32,
    task_parts: _I32,
    bones: _I32,
    radii: _F32,
    cells: _F32,
    cell_area: float,
    max_distance: float,
    no_hit_distance: float,
) -> _F32: ...
def set_threads(threads: int | None = None, slot: int = 0) -> int | None: ...
def get_threads() -> int | None: ...
def get_slot() -> int: ...
