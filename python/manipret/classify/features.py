"""The manipulation features, per pose: the paper's three (§2.1) and the hands' (extended).

The classifier's input is :data:`FEATURE_NAMES`: the paper's three
(:data:`PAPER_FEATURE_NAMES`, :func:`manipulation_features`) and where the hands are and
whether the eyes are on them (:data:`~manipret.classify.hands.HAND_FEATURE_NAMES`,
:func:`~manipret.classify.hands.hand_features`); :func:`classifier_features` gives the
columns of either set (:data:`FEATURE_SETS`). The paper's three:

1. **visual-field ratio** — ``rays`` rays from the head centre, spread evenly (a sunflower
   pattern) over a cone of ``half_angle_deg`` around the gaze axis
   (:data:`manipret.body.gaze.GAZE_LOCAL` in the head frame); the fraction whose *first* hit,
   within ``max_distance``, is a task part (other furniture occludes the desk). With
   ``FeatureParams(surface_only=True)`` only the **work surface** counts: the faces of the
   task part(s) on the task plane (:func:`visual_scene`); the rest of a desk — legs, a drawer
   pedestal, a modesty panel, the top's edges and under-side, a shelf tower — occludes like
   any other furniture but is not "the desk", so that a posture gives the same features over
   a four-legged desk and over a pedestal desk of the same top. (Off by default: the shipped
   classifier was trained on whole task parts, and a model trained with it has not yet
   been as good on every protocol; see docs/RESULTS.md.)
2. **mean head distance** — the mean hit distance of those rays, m (``no_hit_distance``
   when none hits the desk);
3. **projected area** — the area of the task surface covered by the vertical projection of the
   body, m²: the body is a set of capsules around its bones (radii in :data:`manipret.body.capsules.CAPSULE_RADII`,
   scaled by body height), the task surface a grid of ``cell`` m cells over the task-plane
   polygon; a cell counts when a capsule covers it seen from above and passes above it.

**Scaled by body height** (``FeatureParams.body_scale``, on by default, as the shipped
classifier was trained): the head distance and the area are given for a body
:data:`~manipret.constants.DEFAULT_HEIGHT` tall — the distance times ``DEFAULT_HEIGHT /
stature``, the area times its square (the no-hit distance stays ``no_hit_distance``) — so that
a short and a tall person in the same posture have the same features
(:attr:`Skeleton.stature`, also for a BVH rig; the retargeting has the source skeleton).

The kernel runs in the Rust core (batched over poses, GIL released); the same computation in
NumPy is :func:`manipret.twins.features.manipulation_features`; the scaling is applied to
either's output (:func:`body_scaled`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from manipret import kernels
from manipret.body.capsules import body_capsules
from manipret.body.gaze import GAZE_LOCAL
from manipret.body.motion import Motion
from manipret.body.skeleton import Skeleton
from manipret.checks import real_array
from manipret.classify.hands import HAND_FEATURE_NAMES, hand_features
from manipret.constants import DEFAULT_HEIGHT
from manipret.errors import InputError
from manipret.scene.scene import Part, Scene

__all__ = [
    "FEATURE_NAMES",
    "PAPER_FEATURE_NAMES",
    "FEATURE_SETS",
    "SHIPPED_FEATURES",
    "classifier_features",
    "feature_set_of",
    "FeatureParams",
    "manipulation_features",
    "view_cone",
    "task_cells",
    "head_frames",
    "body_scaled",
    "visual_scene",
    "SURFACE_TOLERANCE",
    "SURFACE_MAX_ANGLE_DEG",
]

#: A task part's triangle belongs to the work surface (:func:`visual_scene`) when its centre
#: is within this distance (m) of the task plane, inside the task polygon grown by it, and its
#: normal within :data:`SURFACE_MAX_ANGLE_DEG` of the plane's (the rule of a task-plane override).
SURFACE_TOLERANCE = 0.02
SURFACE_MAX_ANGLE_DEG = 25.0

#: The paper's three feature columns (the distance and the area scaled to a body of
#: DEFAULT_HEIGHT; a model trained on unscaled features, named ``head_distance`` and
#: ``projected_area``, is refused).
PAPER_FEATURE_NAMES: tuple[str, ...] = (
    "visual_field_ratio",
    "head_distance_scaled",
    "projected_area_scaled",
)
#: The classifier's feature columns: the paper's three, then the hands'.
FEATURE_NAMES: tuple[str, ...] = PAPER_FEATURE_NAMES + HAND_FEATURE_NAMES
#: The feature sets a classifier may be trained on (``manipret train`` reports both on every
#: protocol); a model of any other columns is refused.
FEATURE_SETS: dict[str, tuple[str, ...]] = {
    "paper": PAPER_FEATURE_NAMES,
    "extended": FEATURE_NAMES,
}
#: The set ``manipret train`` fits the shipped classifier on (the other is reported beside it
#: on every protocol). The paper's three: on the eval, every extended model measured so far
#: lost goals (docs/RESULTS.md, releases 18 and 19).
SHIPPED_FEATURES = "paper"


@dataclass(frozen=True)
class FeatureParams:
    """Parameters of the features (defaults used to train the shipped classifier).

    ``half_angle_deg``: the view cone's half-angle; ``manipret train`` compares 30°, 45°, 60°
    and 75° on its grouped validation rows (:func:`manipret.training.choose_cone`) and says
    when they would choose another. ``body_scale``: the distance and the area scaled to a body
    :data:`~manipret.constants.DEFAULT_HEIGHT` tall (:func:`body_scaled`); off gives them in
    m and m² as measured. ``surface_only``: only rays whose first hit is the work surface
    count as seeing the desk (:func:`visual_scene`), not the rest of the task part."""

    rays: int = 256
    half_angle_deg: float = 45.0
    max_distance: float = 4.0
    no_hit_distance: float = 4.0
    cell: float = 0.02
    body_scale: bool = True
    surface_only: bool = False


def view_cone(rays: int, half_angle_deg: float) -> NDArray[np.float32]:
    """``(rays, 3)`` unit directions evenly spread over a cone around +Z (sunflower pattern)."""
    if rays < 1 or not (0.0 < half_angle_deg <= 90.0):
        raise InputError(
            f"view_cone: need rays >= 1 and 0 < half_angle_deg <= 90, got {rays}, {half_angle_deg}"
        )
    k = np.arange(rays) + 0.5
    cos_max = np.cos(np.radians(half_angle_deg))
    cz = 1.0 - (1.0 - cos_max) * k / rays  # even in solid angle
    sz = np.sqrt(np.maximum(0.0, 1.0 - cz * cz))
    phi = k * np.pi * (3.0 - np.sqrt(5.0))
    return np.stack([sz * np.cos(phi), sz * np.sin(phi), cz], axis=1).astype(np.float32)


def task_cells(scene: Scene, cell: float) -> tuple[NDArray[np.float32], float]:
    """Cell centres ``(C, 3)`` float32 on the scene's task plane polygon, and the area of one
    cell in m² (the cell's footprint seen from above)."""
    tp = scene.task_plane()
    n = np.asarray(tp.normal, dtype=np.float64)
    c, u, v, p2 = _plane_frame(scene)
    lo, hi = p2.min(axis=0), p2.max(axis=0)
    gu = np.arange(lo[0] + cell / 2, hi[0], cell)
    gv = np.arange(lo[1] + cell / 2, hi[1], cell)
    uu, vv = np.meshgrid(gu, gv, indexing="ij")
    pts = np.stack([uu.ravel(), vv.ravel()], axis=1)
    inside = _in_polygon(pts, p2)
    world = c + pts[inside, :1] * u + pts[inside, 1:] * v
    footprint = cell * cell * abs(float(n[1]))
    return world.astype(np.float32), footprint


def _plane_frame(
    scene: Scene,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The task plane's centre ``(3,)``, in-plane axes ``u`` (horizontal) and ``v`` (up the
    slope) ``(3,)``, and its polygon in ``(u, v)`` coordinates ``(k, 2)``, metres."""
    tp = scene.task_plane()
    n = np.asarray(tp.normal, dtype=np.float64)
    poly = np.asarray(tp.polygon, dtype=np.float64)
    u = np.cross([0.0, 1.0, 0.0], n)
    if np.linalg.norm(u) < 1e-6:
        u = np.array([1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    c = np.asarray(tp.center, dtype=np.float64)
    return c, u, v, np.stack([(poly - c) @ u, (poly - c) @ v], axis=1)


def _surface_faces(scene: Scene, part: Part) -> NDArray[np.bool_]:
    """``(T,)`` which faces of task part ``part`` are work surface (see
    :data:`SURFACE_TOLERANCE`)."""
    n = np.asarray(scene.task_plane().normal, dtype=np.float64)
    c, u, v, p2 = _plane_frame(scene)
    tri = part.vertices[part.faces].astype(np.float64)
    centre = tri.mean(axis=1) - c
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-30)
    # Grow the polygon by the tolerance about its centroid (a convex hull: a scale will do).
    mid = p2.mean(axis=0)
    r = np.maximum(np.linalg.norm(p2 - mid, axis=1, keepdims=True), 1e-9)
    grown = mid + (p2 - mid) * (1.0 + SURFACE_TOLERANCE / r)
    return (
        (np.abs(centre @ n) <= SURFACE_TOLERANCE)
        & (fn @ n >= np.cos(np.radians(SURFACE_MAX_ANGLE_DEG)))
        & _in_polygon(np.stack([centre @ u, centre @ v], axis=1), grown)
    )


def visual_scene(scene: Scene) -> tuple[Scene, NDArray[np.int32]]:
    """The scene the visual-field rays are cast in, and the indices of its work-surface parts.

    Every task part of ``scene`` is split into its work-surface faces (role ``task``, named
    ``<part>:surface``) and the rest (role ``other``, ``<part>:body``: legs, pedestal, the top's
    edges and under-side, shelves), which still occludes; the other parts are kept as they are.
    :meth:`Scene.cached` (computed again when the geometry changes).

    Raises
    ------
    InputError
        no task part, or no face of a task part on the task plane.
    """

    def compute() -> tuple[Scene, NDArray[np.int32]]:
        if not scene.parts_with_role("task"):
            raise InputError(
                f"scene {scene.name!r}: no part with role 'task'; the features need a desk"
            )
        parts: list[Part] = []
        task: list[int] = []
        for p in scene.parts:
            if p.role != "task":
                parts.append(p)
                continue
            top = _surface_faces(scene, p)
            for keep, suffix, role in ((top, "surface", "task"), (~top, "body", "other")):
                if keep.any():
                    if role == "task":
                        task.append(len(parts))
                    parts.append(Part(f"{p.name}:{suffix}", role, p.vertices, p.faces[keep]))
        if not task:
            raise InputError(
                f"scene {scene.name!r}: field 'mesh': no face of a task part lies on the task "
                f"plane (within {SURFACE_TOLERANCE:g} m, facing up); the features need a work surface"
            )
        split = Scene(parts, floor=scene.floor, name=f"{scene.name}:visual")
        return split, np.asarray(task, dtype=np.int32)

    return scene.cached("visual_scene", compute)


def _in_polygon(pts: NDArray, poly: NDArray) -> NDArray[np.bool_]:
    """Even–odd rule, vectorised over points."""
    x, y = pts[:, 0:1], pts[:, 1:2]
    x0, y0 = poly[:, 0], poly[:, 1]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    cross = ((y0 > y) != (y1 > y)) & (
        x < (x1 - x0) * (y - y0) / np.where(y1 == y0, 1e-12, y1 - y0) + x0
    )
    return (cross.sum(axis=1) % 2) == 1


def head_frames(
    skeleton: Skeleton, positions: NDArray, globals_: NDArray
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Head centres ``(n, 3)`` and gaze frames ``(n, 3, 3)`` (third column = gaze axis).

    The head centre is 40 % of the way from the head joint to the head's end site (the skull's
    middle), or 8 % of body height above the head joint when there is no end site."""
    from manipret.body.rotations import quat_to_matrix

    head = skeleton.role("head")
    if "head_end" in skeleton.roles:
        end = skeleton.role("head_end")
        centre = positions[:, head] + 0.4 * (positions[:, end] - positions[:, head])
    else:
        up = skeleton.stature * 0.08
        centre = positions[:, head] + np.array([0.0, up, 0.0])
    m = quat_to_matrix(globals_[:, head])
    z = GAZE_LOCAL
    # Gaze frame: columns x', y', z' with z' = head's rotation applied to GAZE_LOCAL.
    x_l = np.array([1.0, 0.0, 0.0])
    y_l = np.cross(z, x_l)
    local = np.stack([x_l, y_l, z], axis=1)
    frames = m @ local
    return centre.astype(np.float32), frames.astype(np.float32)


def manipulation_features(
    poses: Motion | NDArray,
    scene: Scene,
    *,
    skeleton: Skeleton | None = None,
    rotations: NDArray | None = None,
    params: FeatureParams | None = None,
    backend: str = "core",
) -> NDArray[np.float32]:
    """The three features ``(n, 3)`` float32 of each pose in ``scene``.

    poses : a :class:`Motion`, or world joint positions ``(n, J, 3)`` with ``skeleton`` and the
    world rotations ``rotations (n, J, 4)`` (the head's orientation gives the gaze).
    backend : ``"core"`` (Rust) or ``"reference"`` (NumPy twin, slow; for tests).
    Columns: :data:`PAPER_FEATURE_NAMES` (scaled by ``skeleton.stature`` unless
    ``params.body_scale`` is off: :func:`body_scaled`).
    """
    params = params or FeatureParams()
    skeleton, positions, globals_ = _pose_arrays(poses, skeleton, rotations)
    if params.surface_only:
        seen, task = visual_scene(scene)
    else:
        seen, task = scene, np.asarray(scene.parts_with_role("task"), dtype=np.int32)
        if task.size == 0:
            raise InputError(
                f"scene {scene.name!r}: no part with role 'task'; the features need a desk"
            )
    heads, axes = head_frames(skeleton, positions, globals_)
    cone = view_cone(params.rays, params.half_angle_deg)
    bones, radii = body_capsules(skeleton)
    cells, cell_area = scene_task_cells(scene, params.cell)
    if backend == "reference":
        from manipret.twins.features import manipulation_features as ref

        def cast(o: NDArray, d: NDArray) -> tuple[NDArray, NDArray]:
            hits = seen.raycast(o, d, max_distance=params.max_distance)
            return hits.distance, hits.part

        raw = ref(
            heads, axes, positions, cone=cone, cast=cast, task_parts=task, bones=bones, radii=radii,
            cells=cells, cell_area=cell_area, no_hit_distance=params.no_hit_distance,
        ).astype(np.float32)  # fmt: skip
        return body_scaled(raw, skeleton.stature) if params.body_scale else raw
    if backend != "core":
        raise InputError(
            f"manipulation_features: backend must be 'core' or 'reference', got {backend!r}"
        )
    out: NDArray[np.float32] = kernels.active().manipulation_features(
        seen.core,
        np.ascontiguousarray(heads),
        np.ascontiguousarray(axes),
        np.ascontiguousarray(positions),
        np.ascontiguousarray(cone),
        task,
        bones,
        radii,
        cells,
        float(cell_area),
        float(params.max_distance),
        float(params.no_hit_distance),
    )
    return body_scaled(out, skeleton.stature) if params.body_scale else out


def body_scaled(raw: NDArray, stature: float) -> NDArray[np.float32]:
    """Features ``(n, 3)`` float32 of a body ``stature`` m tall as for a body
    :data:`~manipret.constants.DEFAULT_HEIGHT` tall: the head distance (m) times ``k =
    DEFAULT_HEIGHT / stature`` where a ray hit the desk (ratio > 0; the no-hit distance is
    kept), the area (m²) times ``k²``; the ratio as it is."""
    if not (np.isfinite(stature) and stature > 0):
        raise InputError(f"body_scaled: stature must be a positive number of metres, got {stature}")
    k = DEFAULT_HEIGHT / float(stature)
    out = np.array(raw, dtype=np.float32, copy=True)
    hit = out[:, 0] > 0
    out[hit, 1] *= np.float32(k)
    out[:, 2] *= np.float32(k * k)
    return out


def scene_task_cells(scene: Scene, cell: float) -> tuple[NDArray[np.float32], float]:
    """:func:`task_cells`, cached on the scene (:meth:`Scene.cached`: the same for every pose;
    computed again when the geometry changes)."""
    return scene.cached(("task_cells", float(cell)), lambda: task_cells(scene, cell))


def _pose_arrays(
    poses: Motion | NDArray, skeleton: Skeleton | None, rotations: NDArray | None
) -> tuple[Skeleton, NDArray, NDArray]:
    """The skeleton, world joint positions ``(n, J, 3)`` and world rotations ``(n, J, 4)``
    of a :class:`Motion` or of positions given with ``skeleton`` and ``rotations``."""
    if isinstance(poses, Motion):
        skeleton = poses.skeleton
        positions, globals_ = skeleton.forward(
            poses.rotations, poses.root_positions, with_globals=True
        )
        return skeleton, positions, globals_
    if skeleton is None or rotations is None:
        raise InputError("manipulation_features: positions need skeleton= and rotations= (world)")
    positions = real_array(poses, "manipulation_features: positions")
    globals_ = real_array(rotations, "manipulation_features: rotations")
    if (
        positions.ndim != 3
        or positions.shape[1:] != (len(skeleton), 3)
        or globals_.shape != positions.shape[:2] + (4,)
    ):
        raise InputError(
            f"manipulation_features: positions {positions.shape} and rotations {globals_.shape}; "
            f"expected (n, {len(skeleton)}, 3) and (n, {len(skeleton)}, 4)"
        )
    return skeleton, positions, globals_


def feature_set_of(x: ArrayLike, name: str = "X") -> tuple[str, ...]:
    """The set of :data:`FEATURE_SETS` with as many columns as the features ``x (n, d)``
    (the sets' widths differ); InputError naming ``name`` when none has ``d``."""
    width = np.shape(x)[1] if np.ndim(x) == 2 else -1
    for names in FEATURE_SETS.values():
        if len(names) == width:
            return names
    sets = " or ".join(f"(n, {len(v)}) ({k})" for k, v in FEATURE_SETS.items())
    raise InputError(f"{name}: expected shape {sets} feature columns; got {np.shape(x)}")


def classifier_features(
    poses: Motion | NDArray,
    scene: Scene,
    *,
    skeleton: Skeleton | None = None,
    rotations: NDArray | None = None,
    params: FeatureParams | None = None,
    names: tuple[str, ...] = FEATURE_NAMES,
) -> NDArray[np.float32]:
    """The columns ``names`` (one of :data:`FEATURE_SETS`) ``(n, len(names))`` float32 of each
    pose in ``scene``: :func:`manipulation_features`, then for the extended set
    :func:`~manipret.classify.hands.hand_features` (always body-scaled). Inputs as
    :func:`manipulation_features`.

    Raises
    ------
    InputError
        ``names`` is not a feature set, or the inputs are malformed."""
    names = tuple(names)
    if names not in FEATURE_SETS.values():
        known = "; ".join(f"{k}: {', '.join(v)}" for k, v in FEATURE_SETS.items())
        raise InputError(
            f"classifier_features: unknown feature columns {names}; known sets: {known}"
        )
    sk, positions, globals_ = _pose_arrays(poses, skeleton, rotations)
    paper = manipulation_features(positions, scene, skeleton=sk, rotations=globals_, params=params)
    if names == PAPER_FEATURE_NAMES:
        return paper
    heads, frames = head_frames(sk, positions, globals_)
    hands = hand_features(sk, positions, heads, frames[:, :, 2], scene)
    return np.concatenate([paper, hands], axis=1)
