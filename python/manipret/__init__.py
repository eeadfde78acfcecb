"""manipret: manipulation-aware retargeting of human–furniture interaction motion.

The algorithms run in a Rust core (``manipret._core``); this package is the public API.
Conventions: Y up, metres, radians, quaternions xyzw (see :mod:`manipret.body.rotations`).
"""

from __future__ import annotations

from manipret import batch, synth, twins
from manipret._core import __version__ as _core_version
from manipret.batch.stream import retarget_stream, retarget_stream_to_bvh
from manipret.body.motion import Motion
from manipret.body.skeleton import Skeleton
from manipret.classify.classifier import ManipulationClassifier
from manipret.classify.features import FeatureParams, manipulation_features
from manipret.errors import (
    BvhError,
    InputError,
    ManipretError,
    ModelError,
    SceneError,
    SkeletonError,
)
from manipret.ik.solve import IkOptions, IKResult, solve_ik
from manipret.io.bvh import load_bvh, save_bvh
from manipret.refpose.generator import ReferencePoseGenerator
from manipret.refpose.regressor import ReferencePoseRegressor
from manipret.report.metrics import QualityReport
from manipret.retargeting.crowd import retarget_many
from manipret.retargeting.pipeline import Contact, RetargetOptions, RetargetResult, retarget
from manipret.scene.regions import TaskPlane, support_regions, task_plane
from manipret.scene.samples import SamplePoints, sample_points
from manipret.scene.scene import ClosestPoints, Part, RayHits, Scene, bundled_scene, data_path
from manipret.transfer.correspond import Correspondence, correspond
from manipret.transfer.descriptors import DescriptorTransfer, RelationshipDescriptors

#: The version: written once, in the Cargo workspace (Cargo.toml); the Rust core reports it and
#: maturin gives it to the wheel (pyproject.toml declares the version dynamic).
__version__: str = _core_version

__all__ = [
    "__version__",
    "batch",
    "synth",
    "twins",
    "ManipretError",
    "InputError",
    "SkeletonError",
    "BvhError",
    "SceneError",
    "ModelError",
    "Skeleton",
    "Motion",
    "load_bvh",
    "save_bvh",
    "TaskPlane",
    "SamplePoints",
    "Correspondence",
    "task_plane",
    "support_regions",
    "sample_points",
    "correspond",
    "ManipulationClassifier",
    "ReferencePoseRegressor",
    "RelationshipDescriptors",
    "DescriptorTransfer",
    "Part",
    "Scene",
    "RayHits",
    "ClosestPoints",
    "bundled_scene",
    "data_path",
    "IKResult",
    "IkOptions",
    "solve_ik",
    "QualityReport",
    "FeatureParams",
    "manipulation_features",
    "ReferencePoseGenerator",
    "retarget",
    "retarget_many",
    "retarget_stream",
    "retarget_stream_to_bvh",
    "RetargetOptions",
    "RetargetResult",
    "Contact",
]
