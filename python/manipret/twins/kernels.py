"""The NumPy twins behind the API of :mod:`manipret._core`: the namespace that
:func:`manipret.kernels.reference` puts in place of the Rust core.

Each name here stands for the core's name of the same signature and result (float32 where
the core gives float32): ``CoreSkeleton.forward`` is :func:`manipret.twins.forward`,
``CoreScene.raycast``/``closest_points`` are the brute-force
:func:`manipret.twins.raycast`/:func:`~manipret.twins.closest_points`,
``manipulation_features``, ``CoreDescriptors``, ``solve_ik_batch`` and
``solve_motion_batch`` the twins of the same names, ``CoreSvc``/``CoreMlp`` the RBF SVM's
decision function and the MLP's forward pass written in NumPy. :func:`twin_of` gives the
twin of a Skeleton, Scene, Part, classifier or regressor (what :func:`manipret.kernels.core_of`
returns under the reference).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from manipret.errors import SceneError
from manipret.twins import collide
from manipret.twins.descriptors import encode_descriptors, transfer_descriptors
from manipret.twins.features import manipulation_features as _features
from manipret.twins.ik import solve_ik_batch as _solve_ik
from manipret.twins.motion import solve_motion_batch as _solve_motion
from manipret.twins.scene import closest_points, raycast
from manipret.twins.skeleton import forward

__all__ = [
    "CoreSkeleton",
    "CoreScene",
    "CoreSvc",
    "CoreMlp",
    "CoreDescriptors",
    "solve_ik_batch",
    "solve_motion_batch",
    "manipulation_features",
    "twin_of",
]

_F32 = NDArray[np.float32]


class CoreSkeleton:
    """Twin of the core's skeleton: FK in NumPy over a :class:`~manipret.Skeleton`."""

    def __init__(self, skeleton: Any) -> None:
        self.skeleton = skeleton

    def __len__(self) -> int:
        return len(self.skeleton)

    def forward(self, rotations: NDArray, roots: NDArray, threads: int | None = None):
        """World positions ``(F, J, 3)`` and rotations ``(F, J, 4)``, float32."""
        pos, glob = forward(self.skeleton.parents, self.skeleton.offsets, rotations, roots)
        return pos.astype(np.float32), glob.astype(np.float32)


class CoreScene:
    """Twin of the core's scene: ``(name, vertices, faces)`` parts queried by brute force."""

    def __init__(self, parts: list[tuple[str, NDArray, NDArray]]) -> None:
        self.names = [n for n, _, _ in parts]
        self.parts = [(np.asarray(v), np.asarray(f)) for _, v, f in parts]

    def __len__(self) -> int:
        return len(self.parts)

    def closed(self) -> list[bool]:
        return [collide.mesh_closed(v, f) for v, f in self.parts]

    def triangle_counts(self) -> list[int]:
        return [len(f) for _, f in self.parts]

    def raycast(self, origins, directions, max_distance: float, threads: int | None = None):
        h = raycast(self.parts, origins, directions, max_distance)
        return h.distance, h.part, h.triangle, h.point

    def closest_points(self, points, threads: int | None = None):
        c = closest_points(self.parts, points)
        return c.distance, c.part, c.triangle, c.point, c.normal, c.signed_distance


class CoreSvc:
    """Twin of the core's RBF SVM: ``Σ_k a_k exp(−γ |z − sv_k|²) + b``, ``z = (x − mean) /
    scale``."""

    def __init__(self, mean, scale, support, dual_coef, intercept: float, gamma: float) -> None:
        self.mean, self.scale = np.asarray(mean, float), np.asarray(scale, float)
        self.support = np.asarray(support, float).reshape(-1, len(self.mean))
        self.dual_coef = np.asarray(dual_coef, float).reshape(-1)
        self.intercept, self.gamma = float(intercept), float(gamma)
        self.n_features, self.n_support = len(self.mean), len(self.dual_coef)

    def decision_function(self, x: NDArray) -> NDArray[np.float64]:
        z = (np.asarray(x, float).reshape(-1, self.n_features) - self.mean) / self.scale
        d2 = np.sum((z[:, None, :] - self.support[None]) ** 2, axis=-1)
        return np.exp(-self.gamma * d2) @ self.dual_coef + self.intercept


_ACTIVATIONS: dict[str, Callable[[NDArray], NDArray]] = {
    "identity": lambda v: v,
    "logistic": lambda v: 1.0 / (1.0 + np.exp(-v)),
    "tanh": np.tanh,
    "relu": lambda v: np.maximum(v, 0.0),
}


class CoreMlp:
    """Twin of the core's MLP (scikit-learn layout: ``a ← act(a W + b)`` on the hidden
    layers, identity output) on standardised inputs and outputs."""

    def __init__(self, coefs, intercepts, activation: str, x_mean, x_scale, y_mean, y_scale):
        self.coefs = [np.asarray(c, float) for c in coefs]
        self.intercepts = [np.asarray(b, float) for b in intercepts]
        self.act = _ACTIVATIONS[activation]
        self.x_mean, self.x_scale = np.asarray(x_mean, float), np.asarray(x_scale, float)
        self.y_mean, self.y_scale = np.asarray(y_mean, float), np.asarray(y_scale, float)
        self.n_inputs, self.n_outputs = self.coefs[0].shape[0], self.coefs[-1].shape[1]

    def predict(self, x: NDArray) -> NDArray[np.float64]:
        a = (np.asarray(x, float).reshape(-1, self.n_inputs) - self.x_mean) / self.x_scale
        for i, (w, b) in enumerate(zip(self.coefs, self.intercepts, strict=True)):
            a = a @ w + b
            if i < len(self.coefs) - 1:
                a = self.act(a)
        return a * self.y_scale + self.y_mean


class CoreDescriptors:
    """Twin of the core's encoded descriptors (CSR arrays as the core gives them)."""

    def __init__(self, enc: dict[str, NDArray]) -> None:
        self.enc = enc
        self.n_frames, self.n_joints = enc["nearest_distance"].shape
        self.n_samples, self.n_parts = len(enc["mask"]), enc["part_share"].shape[2]
        self.nnz = len(enc["indices"])
        self.indptr = enc["indptr"].astype(np.int64)
        self.indices = enc["indices"].astype(np.int32)
        self.weights = enc["weights"].astype(np.float32)
        self.offsets = enc["offsets"].astype(np.float32)
        self.nearest_distance = enc["nearest_distance"].astype(np.float32)
        self.nearest_index = enc["nearest_index"].astype(np.int32)
        self.part_share = enc["part_share"].astype(np.float32)
        self.part_distance = enc["part_distance"].astype(np.float32)
        self.fallback = enc["fallback"].astype(bool)
        self.mask = enc["mask"].astype(bool)

    @staticmethod
    def encode(positions, samples_pos, frames, normals, body_height: float,
               fade_fraction: float, mask=None, parts=None) -> CoreDescriptors:  # fmt: skip
        return CoreDescriptors(
            encode_descriptors(
                positions, samples_pos, frames, normals, body_height, mask, parts, fade_fraction
            )  # fmt: skip
        )

    def transfer(self, target_pos: NDArray, target_frames: NDArray) -> _F32:
        return transfer_descriptors(self.enc, target_pos, target_frames).astype(np.float32)


def solve_ik_batch(skeleton: CoreSkeleton, batch: Any):
    """Twin of the core's batched IK (:func:`manipret.twins.ik.solve_ik_batch`), float32."""
    rot, roots, pres, ores, its = _solve_ik(skeleton.skeleton, batch)
    f32 = np.float32
    return rot.astype(f32), roots.astype(f32), pres.astype(f32), ores.astype(f32), its


def solve_motion_batch(skeleton: CoreSkeleton, batch: Any):
    """Twin of the core's whole-motion solve (:func:`manipret.twins.motion.solve_motion_batch`)."""
    return _solve_motion(skeleton.skeleton, batch)


def manipulation_features(scene: CoreScene, heads, gaze_frames, positions, cone, task_parts,
                          bones, radii, cells, cell_area: float, max_distance: float,
                          no_hit_distance: float) -> _F32:  # fmt: skip
    """Twin of the core's features (:func:`manipret.twins.features.manipulation_features`,
    rays cast by brute force): ``(n, 3)`` float32."""

    def cast(o: NDArray, d: NDArray) -> tuple[NDArray, NDArray]:
        h = raycast(scene.parts, o, d, max_distance)
        return h.distance, h.part

    return _features(
        heads, gaze_frames, positions, cone=cone, cast=cast, task_parts=task_parts,
        bones=bones, radii=radii, cells=cells, cell_area=cell_area,
        no_hit_distance=no_hit_distance,
    ).astype(np.float32)  # fmt: skip


def twin_of(owner: Any) -> Any:
    """The twin kernel object of a Skeleton, Scene, Part, ManipulationClassifier or
    ReferencePoseRegressor (built from its arrays)."""
    from manipret.body.skeleton import Skeleton
    from manipret.classify.classifier import ManipulationClassifier
    from manipret.refpose.regressor import ReferencePoseRegressor
    from manipret.scene.scene import Part, Scene

    if isinstance(owner, Skeleton):
        return CoreSkeleton(owner)
    if isinstance(owner, Scene):
        if not owner.parts:
            raise SceneError(f"scene {owner.name!r}: no parts to query")
        return CoreScene([(p.name, p.vertices, p.faces) for p in owner.parts])
    if isinstance(owner, Part):
        return CoreScene([(owner.name, owner.vertices, owner.faces)])
    if isinstance(owner, ManipulationClassifier):
        p = owner._params
        return CoreSvc(p["scaler_mean"], p["scaler_scale"], p["support_vectors"],
                       p["dual_coef"], float(p["intercept"][0]), float(p["gamma"][0]))  # fmt: skip
    if isinstance(owner, ReferencePoseRegressor):
        a, n = owner._arrays, len(owner.hidden_layer_sizes) + 1
        return CoreMlp([a[f"coef_{i}"] for i in range(n)], [a[f"intercept_{i}"] for i in range(n)],
                       owner.activation, a["x_mean"], a["x_scale"], a["y_mean"], a["y_scale"])  # fmt: skip
    raise TypeError(f"no twin kernel for {type(owner).__name__}")
