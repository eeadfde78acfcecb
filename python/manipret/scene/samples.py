"""Sample points on furniture scenes (DESIGN.md §3.2), and the per-triangle region labels
they are drawn from.

:func:`analyse` labels every triangle of a scene with its region kind
(:data:`manipret.scene.regions.REGION_NAMES`) and gives each part its bounding frame; both
:func:`sample_points` and :func:`manipret.transfer.correspond.correspond` work from it.
:meth:`Scene.sample_points` is :func:`sample_points`. Metres, Y up, seeded.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from manipret.constants import UP
from manipret.errors import SceneError
from manipret.scene.mesh import PartFrame, PartMesh, area_sample, bounding_frame, scene_meshes
from manipret.scene.regions import REGION_NAMES, Region, SupportRegions, TaskPlane, support_regions

if TYPE_CHECKING:  # annotations only: scene.py imports this module at run time
    from manipret.scene.scene import Scene

__all__ = [
    "SAMPLE_SHARES",
    "FLOOR_MARGIN",
    "SamplePoints",
    "SceneRegions",
    "analyse",
    "sample_points",
    "tangent_frames",
]

#: Share of the sample count each region kind receives (absent kinds pass their share on);
#: within a kind, points are area-even.
SAMPLE_SHARES: dict[str, float] = {
    "task_plane": 0.3,
    "seat": 0.2,
    "backrest": 0.1,
    "floor": 0.1,
    "other": 0.3,
}
#: Floor samples are kept within this margin (m) of the furniture's horizontal bounds.
FLOOR_MARGIN = 0.6


@dataclass(frozen=True)
class SamplePoints:
    """Sample points on a scene's surfaces.

    Attributes
    ----------
    positions : (n, 3) float32, metres, C-contiguous.
    normals : (n, 3) float32, unit outward face normals.
    frames : (n, 3, 3) float32, columns ``(tangent, bitangent, normal)``, right-handed
        orthonormal ``R_i``; the tangent is the region's (or part's) ``u`` axis projected onto
        the tangent plane, so it transfers consistently between scenes.
    part : (n,) int32, index into ``scene.parts``.
    region : (n,) int32, index into ``names``.
    triangle : (n,) int32, index into ``scene.parts[part].faces``.
    names : region names (:data:`REGION_NAMES`).
    count_by_region : how many points each region kind received.
    seed : the seed used.
    """

    positions: NDArray[np.float32]
    normals: NDArray[np.float32]
    frames: NDArray[np.float32]
    part: NDArray[np.int32]
    region: NDArray[np.int32]
    triangle: NDArray[np.int32]
    names: tuple[str, ...] = REGION_NAMES
    count_by_region: dict[str, int] = field(default_factory=dict)
    seed: int = 0

    def __len__(self) -> int:
        return len(self.positions)


def tangent_frames(
    normals: NDArray[np.float64], u_axis: NDArray[np.float64]
) -> NDArray[np.float64]:
    """(n, 3, 3) frames with columns (tangent, bitangent, normal): tangent = ``u_axis``
    ((n, 3) or (3,)) projected onto each tangent plane; falls back to world Y, then X, where
    ``u_axis`` is (nearly) parallel to the normal."""
    n = normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    u = np.broadcast_to(u_axis, n.shape).astype(np.float64)
    t = u - n * np.einsum("ij,ij->i", u, n)[:, None]
    for fallback in (UP, np.array([1.0, 0.0, 0.0])):
        bad = np.linalg.norm(t, axis=1) < 1e-3
        if not bad.any():
            break
        t[bad] = fallback - n[bad] * (n[bad] @ fallback)[:, None]
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    b = np.cross(n, t)
    return np.stack([t, b, n], axis=2)


@dataclass
class SceneRegions:
    """Everything correspondence and sampling need about one scene."""

    meshes: dict[int, PartMesh]
    task: TaskPlane | None
    support: SupportRegions
    part_frames: dict[int, PartFrame]
    labels: dict[
        int, NDArray[np.int32]
    ]  # per part: (T,) region index into REGION_NAMES, -1: never sampled
    regions: dict[tuple[int, str], Region]  # (part, kind) -> region (kind != "other")
    notes: list[str]


def analyse(scene: Scene) -> SceneRegions:
    """Task plane, support regions, part frames and per-triangle region labels of ``scene``."""
    meshes = scene_meshes(scene)
    notes: list[str] = []
    try:
        found = scene.task_plane(_meshes_cache=meshes)  # cached on the scene
        notes.extend(found.ambiguities)
        tp: TaskPlane | None = found
    except SceneError as exc:
        if scene.parts_with_role("task"):
            raise
        tp = None
        notes.append(str(exc))
    sup = support_regions(scene, _meshes_cache=meshes, _task=tp)
    notes.extend(sup.ambiguities)
    regions: dict[tuple[int, str], Region] = {}
    if tp is not None:
        regions[(tp.region.part, "task_plane")] = tp.region
    for s in sup.seats:
        regions[(s.part, "seat")] = s
    for pi, b in sup.backrests.items():
        regions[(pi, "backrest")] = b
    if sup.floor is not None:
        regions[(sup.floor.part, "floor")] = sup.floor
    labels: dict[int, NDArray[np.int32]] = {}
    frames: dict[int, PartFrame] = {}
    for pi, m in meshes.items():
        # The floor part is only its upward faces (a floor slab's sides are never sampled).
        base = -1 if scene.parts[pi].name == "floor" else REGION_NAMES.index("other")
        lab = np.full(len(m.areas), base, dtype=np.int32)
        front = None
        for (rp, kind), r in regions.items():
            if rp == pi:
                lab[r.triangles] = REGION_NAMES.index(kind)
                if kind in ("task_plane", "seat") and r.front_source != "default":
                    front = r.front
        labels[pi] = lab
        frames[pi] = bounding_frame(m, front)
    return SceneRegions(meshes, tp, sup, frames, labels, regions, notes)


def sample_points(
    scene: Scene, count: int, seed: int = 0, *, _analysis: SceneRegions | None = None
) -> SamplePoints:
    """``count`` sample points on the surfaces of ``scene``, seeded.

    The count is split between region kinds by :data:`SAMPLE_SHARES` (task plane 30 %, seats
    20 %, backrests 10 %, floor 10 %, everything else 30 %; a kind the scene lacks passes its
    share on pro rata), then between the regions of a kind by area; inside a region points are
    uniform by area. Floor points stay within ``FLOOR_MARGIN`` of the furniture. Degenerate
    triangles are never sampled. Same ``seed`` and scene → same points; each (kind, part)
    draws from its own seeded stream.

    Returns
    -------
    SamplePoints (arrays float32 / int32, C-contiguous).
    """
    if int(count) <= 0:
        raise SceneError(f"scene {scene.name!r}: field 'count': must be positive, got {count}")
    count = int(count)
    an = _analysis if _analysis is not None else analyse(scene)
    groups = _kind_groups(an)
    box = _floor_box(scene)
    present = {k: v for k, v in SAMPLE_SHARES.items() if groups[k]}
    total = sum(present.values())
    kinds = list(present)
    raw = np.array([present[k] / total * count for k in kinds]) if kinds else np.zeros(0)
    pos_l, tri_l, part_l, reg_l, u_l = [], [], [], [], []
    counts: dict[str, int] = {k: 0 for k in REGION_NAMES}
    for kind, n_kind in zip(kinds, _round_split(raw, count), strict=True):
        areas = np.array([an.meshes[pi].areas[t].sum() for pi, t in groups[kind]])
        sub = _round_split(areas / areas.sum() * n_kind, n_kind)
        for (pi, tris), n in zip(groups[kind], sub, strict=True):
            pos, tri = _draw(an.meshes[pi], kind, pi, tris, int(n), seed, box)
            reg = an.regions.get((pi, kind))
            u = reg.axes[:, 0] if reg is not None else an.part_frames[pi].axes[:, 0]
            pos_l.append(pos)
            tri_l.append(tri)
            part_l.append(np.full(len(pos), pi))
            reg_l.append(np.full(len(pos), REGION_NAMES.index(kind)))
            u_l.append(np.broadcast_to(u, pos.shape))
            counts[kind] += len(pos)
    pos = np.concatenate(pos_l) if pos_l else np.zeros((0, 3))
    tri = np.concatenate(tri_l).astype(np.int64) if tri_l else np.zeros(0, np.int64)
    part = np.concatenate(part_l).astype(np.int64) if part_l else np.zeros(0, np.int64)
    normals = np.zeros_like(pos)
    for pi in np.unique(part):
        sel = part == pi
        normals[sel] = an.meshes[int(pi)].normals[tri[sel]]
    frames = tangent_frames(normals, np.concatenate(u_l) if u_l else np.zeros((0, 3)))
    f32 = np.float32
    return SamplePoints(
        positions=np.ascontiguousarray(pos, dtype=f32),
        normals=np.ascontiguousarray(frames[:, :, 2], dtype=f32),
        frames=np.ascontiguousarray(frames, dtype=f32),
        part=np.ascontiguousarray(part, dtype=np.int32),
        region=np.ascontiguousarray(
            np.concatenate(reg_l) if reg_l else np.zeros(0), dtype=np.int32
        ),
        triangle=np.ascontiguousarray(tri, dtype=np.int32),
        names=REGION_NAMES,
        count_by_region=counts,
        seed=int(seed),
    )


def _kind_groups(an: SceneRegions) -> dict[str, list[tuple[int, NDArray[np.int64]]]]:
    """Per region kind: the (part, triangles of non-zero area) that carry it."""
    groups: dict[str, list[tuple[int, NDArray[np.int64]]]] = {k: [] for k in REGION_NAMES}
    for pi, lab in an.labels.items():
        m = an.meshes[pi]
        for ki, kind in enumerate(REGION_NAMES):
            tris = np.flatnonzero((lab == ki) & (m.areas > 0))
            if len(tris):
                groups[kind].append((pi, tris))
    return groups


def _floor_box(scene: Scene) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(3,) lower and upper corners (m) of the furniture's bounds widened by ``FLOOR_MARGIN``
    (unbounded without furniture): where floor samples may lie."""
    furn = [p for p in scene.parts if p.name != "floor"]
    if not furn:
        return np.full(3, -np.inf), np.full(3, np.inf)
    allv = np.concatenate([p.vertices for p in furn]).astype(np.float64)
    return allv.min(axis=0) - FLOOR_MARGIN, allv.max(axis=0) + FLOOR_MARGIN


def _round_split(raw: NDArray[np.float64], n: int) -> NDArray[np.int64]:
    """Integers that sum to ``n`` from the real shares ``raw`` (k,) (summing to ``n``): the
    floors, plus one for the largest remainders (ties by position; deterministic)."""
    alloc = np.floor(raw).astype(int)
    for i in np.argsort(-(raw - alloc), kind="stable")[: n - int(alloc.sum())]:
        alloc[i] += 1
    return alloc


def _draw(
    m: PartMesh,
    kind: str,
    part: int,
    tris: NDArray[np.int64],
    n: int,
    seed: int,
    box: tuple[NDArray[np.float64], NDArray[np.float64]],
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """``n`` area-even points (m) on triangles ``tris`` of one part, and their triangles.
    One stream per (region kind, part): a change elsewhere never moves these points."""
    rng = np.random.default_rng([int(seed), REGION_NAMES.index(kind), part])
    if kind == "floor":
        return _floor_sample(rng, m, tris, n, box[0], box[1])
    return area_sample(rng, m, tris, n)


def _floor_sample(
    rng: np.random.Generator,
    m: PartMesh,
    tris: NDArray[np.int64],
    n: int,
    lo: NDArray[np.float64],
    hi: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Area-even floor points inside the horizontal box [lo, hi] (rejection, bounded). The
    batch grows with the observed acceptance rate: the automatic floor is 20 m square and the
    box a few metres, so a fixed batch would come back short."""
    keep_p, keep_t, have, drawn = [], [], 0, 0
    for _ in range(50):
        if have >= n:
            break
        need = n - have
        rate = have / drawn if have else 0.0
        batch = max(4 * need, 16) if rate == 0 else int(min(1.5 * need / rate + 16, 4_000_000))
        if drawn and not have:
            batch = min(max(batch, 4 * drawn), 4_000_000)  # nothing accepted yet: widen
        p, t = area_sample(rng, m, tris, batch)
        drawn += batch
        ok = np.all((p[:, [0, 2]] >= lo[[0, 2]]) & (p[:, [0, 2]] <= hi[[0, 2]]), axis=1)
        keep_p.append(p[ok])
        keep_t.append(t[ok])
        have += int(ok.sum())
    if not keep_p:
        return np.zeros((0, 3)), np.zeros(0, np.int64)
    return np.concatenate(keep_p)[:n], np.concatenate(keep_t)[:n]
