"""manipret: manipulation-aware retargeting of human–furniture interaction motion.

The algorithms run in a Rust core (``manipret._core``); this package is the public API.
Conventions: Y up, metres, radians, quaternions xyzw (see :mod:`manipret.rotations`).
"""

from __future__ import annotations

from . import metrics, reference, rotations, synth
from ._core import __version__ as _core_version
from .bvh import load_bvh, save_bvh
from .classifier import ManipulationClassifier
from .correspond import Correspondence, correspond
from .descriptors import DescriptorTransfer, RelationshipDescriptors
from .errors import BvhError, InputError, ManipretError, ModelError, SceneError, SkeletonError
from .features import FeatureParams, manipulation_features
from .generator import ReferencePoseGenerator
from .ik import IKResult, solve_ik
from .metrics import QualityReport
from .motion import Motion
from .regressor import ReferencePoseRegressor
from .retarget import Contact, RetargetOptions, RetargetResult, retarget
from .scene import ClosestPoints, Part, RayHits, Scene, bundled_scene, data_path
from .skeleton import Skeleton
from .surfaces import SamplePoints, TaskPlane, sample_points, support_regions, task_plane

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
    "solve_ik",
    "reference",
    "rotations",
    "QualityReport",
    "metrics",
    "synth",
    "FeatureParams",
    "manipulation_features",
    "ReferencePoseGenerator",
    "retarget",
    "RetargetOptions",
    "RetargetResult",
    "Contact",
]
