"""Source→target correspondence of sample points (DESIGN.md §3.2).

Each source sample is mapped by its region:

- ``task_plane`` → the target task plane, ``seat`` → the paired target seat, ``backrest`` →
  the backrest of that seat's part: through coordinates normalised by the region's oriented
  frame (``Region.axes``: lateral ``u``, front ``v``, normal ``n``; ``Region.half_extent``), so
  the front edge of one desk lands on the front edge of another of any size, height or yaw.
  The offset along ``n`` is kept in metres.
- ``floor`` → the target floor, in metres relative to an anchor (the primary seat when both
  scenes have one, else the task plane), so the feet keep their place relative to the chair.
- ``other`` → the same-role target part (task↔task, seat part↔paired seat part; ``other``
  parts by name), through normalised coordinates in the parts' bounding frames.

Then every mapped point is snapped to the target region's triangles (:func:`snap_to_surface`).
Seats pair in order, primary first (nearest the task plane). A sample whose region has no
counterpart (a stool has no backrest) is unmatched and reported, never invented: its target
position, normal and frame are NaN. User-given pairs override the automatic mapping.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import trimesh
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from manipret.constants import UP
from manipret.errors import InputError, SceneError
from manipret.scene.mesh import PartFrame
from manipret.scene.regions import REGION_NAMES, Region
from manipret.scene.samples import SamplePoints, SceneRegions, analyse, tangent_frames
from manipret.scene.scene import Part, Scene

__all__ = [
    "RegionReport",
    "Correspondence",
    "correspond",
    "snap_to_surface",
    "snap_to_surface_reference",
]


@dataclass(frozen=True)
class RegionReport:
    """Outcome for one region kind: how many samples matched, how many did not, and why."""

    matched: int = 0
    unmatched: int = 0
    reasons: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class Correspondence:
    """Target counterparts of the source samples.

    Attributes
    ----------
    positions : (n, 3) float32, metres, target points (NaN where unmatched).
    normals : (n, 3) float32, unit target normals (NaN where unmatched).
    frames : (n, 3, 3) float32, target frames ``R'_i``, columns (tangent, bitangent, normal),
        tangents from the target region's ``u`` axis (NaN where unmatched).
    matched : (n,) bool.
    part : (n,) int32, target part index (-1 where unmatched).
    triangle : (n,) int32, target triangle index in that part (-1 where unmatched or where
        the point lies on an override plane with no triangle).
    report : per region kind (and ``"user"`` for given pairs): a :class:`RegionReport`.
    notes : ambiguities and other remarks from the analysis of both scenes.
    """

    positions: NDArray[np.float32]
    normals: NDArray[np.float32]
    frames: NDArray[np.float32]
    matched: NDArray[np.bool_]
    part: NDArray[np.int32]
    triangle: NDArray[np.int32]
    report: dict[str, RegionReport]
    notes: list[str] = field(default_factory=list)


#: ``method="auto"`` of :func:`snap_to_surface` uses the Rust core from this many points and
#: point × triangle pairs on; below, building the BVH (~1 ms) costs more than it saves
#: (measured on the bundled office/drafting correspondence: 900 × 2 is 10 % slower on the
#: core, 600 × 32 1.6x and 682 × 9907 1.5x faster).
CORE_MIN_POINTS = 100
CORE_MIN_PAIRS = 5_000
#: Distances are compared in buckets of this size (m); a tie is broken by the expected normal.
TIE_DISTANCE = 1e-6


def snap_to_surface(
    points: ArrayLike,
    triangles: ArrayLike,
    normals: ArrayLike | None = None,
    *,
    method: str = "auto",
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64]]:
    """Closest point on a triangle soup for each query point.

    Parameters
    ----------
    points : (n, 3) metres.
    triangles : (m, 3, 3) metres, m >= 1.
    normals : optional (n, 3) expected normals: among triangles equally close (same µm:
        back-to-back duplicates, shared edges and vertices) the one whose normal agrees best
        wins, then the lowest index.
    method : ``"core"`` (Rust BVH closest-point query on the soup as one part, :meth:`Part.closest_points`), ``"numpy"``
        (:func:`snap_to_surface_reference`) or ``"auto"``: the core from ``CORE_MIN_POINTS``
        points and ``CORE_MIN_PAIRS`` point × triangle pairs on, where it is faster.

    Returns
    -------
    closest : (n, 3) float64, triangle : (n,) int64 index into ``triangles``,
    distance : (n,) float64.

    Both methods give the same answer: the core only narrows the candidates (see
    :func:`_snap_core`).
    """
    if method not in ("auto", "core", "numpy"):
        raise InputError(
            f"snap_to_surface: field 'method': expected auto, core or numpy, got {method!r}"
        )
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    tri = np.asarray(triangles, dtype=np.float64).reshape(-1, 3, 3)
    if len(p) and len(tri) == 0:
        raise InputError("snap_to_surface: field 'triangles': empty")
    use_core = method == "core" or (
        method == "auto" and len(p) >= CORE_MIN_POINTS and len(p) * len(tri) >= CORE_MIN_PAIRS
    )
    if use_core and len(p) and np.all(np.isfinite(p)) and np.all(np.isfinite(tri)):
        want = None if normals is None else np.asarray(normals, dtype=np.float64).reshape(-1, 3)
        out = _snap_core(p, tri, want)
        if out is not None:
            return out
    return snap_to_surface_reference(p, tri, normals)


def _snap_core(
    p: NDArray[np.float64], tri: NDArray[np.float64], want: NDArray[np.float64] | None
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64]] | None:
    """The core path of :func:`snap_to_surface`; ``None`` when the soup has no triangle of
    non-zero area (the reference handles that).

    The Rust query (float32) gives a nearest triangle; its float64 distance bounds the
    answer tightly, so the exact float64 selection of the reference (:func:`_snap_within`)
    sees only the few triangles within that bound: the same answer as the reference, ties
    (duplicates, shared edges, back-to-back sheets) broken the same way.
    """
    m = len(tri)
    v32 = np.ascontiguousarray(tri.reshape(-1, 3), dtype=np.float32)
    faces = np.arange(3 * m, dtype=np.int32).reshape(m, 3)
    try:
        soup = Part("snap", "other", v32, faces)
    except SceneError:
        return None
    k = soup.closest_points(p).triangle.astype(np.int64)
    bound = np.linalg.norm(trimesh.triangles.closest_point(tri[k], p) - p, axis=1)
    # Slack: the tie bucket (1 µm) plus rounding of the float64 distance.
    return _snap_within(p, tri, bound * (1 + 1e-9) + 2 * TIE_DISTANCE, want)


def snap_to_surface_reference(
    points: ArrayLike, triangles: ArrayLike, normals: ArrayLike | None = None
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64]]:
    """Pure-NumPy :func:`snap_to_surface` (the reference the core path is tested against).

    Exact: candidates are the triangles whose bounding sphere reaches within the distance to
    the nearest corner (an upper bound on the answer), found with a k-d tree, then
    ``trimesh.triangles.closest_point`` on those pairs; among candidates within 1 µm (by
    µm bucket) the best-agreeing normal, then the lowest index, wins.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    tri = np.asarray(triangles, dtype=np.float64).reshape(-1, 3, 3)
    n = len(p)
    if n == 0:
        return np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros(0)
    if len(tri) == 0:
        raise InputError("snap_to_surface: field 'triangles': empty")
    # The distance to the nearest corner bounds the answer.
    bound, _ = cKDTree(tri.reshape(-1, 3)).query(p)
    want = None if normals is None else np.asarray(normals, dtype=np.float64).reshape(n, 3)
    return _snap_within(p, tri, bound, want)


def _snap_within(
    p: NDArray[np.float64],
    tri: NDArray[np.float64],
    bound: NDArray[np.float64],
    want: NDArray[np.float64] | None,
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64]]:
    """Exact closest points over the triangles whose bounding sphere reaches within
    ``bound`` (n,) of each point (``bound`` must be >= the true distance)."""
    n = len(p)
    centers = tri.mean(axis=1)
    radius = np.linalg.norm(tri - centers[:, None], axis=2).max(axis=1)
    lo, hi = tri.min(axis=1), tri.max(axis=1)
    # Large triangles (a fan-triangulated desk top) would widen every ball query: test them
    # against every point by their bounding box instead, and query the rest (k-d tree of
    # centres) with their own largest radius.
    thr = float(np.percentile(radius, 95))
    big = np.flatnonzero(radius > thr)
    small = np.flatnonzero(radius <= thr)
    qi_l, ti_l = [], []
    step = max(1, 1_000_000 // max(len(big), 1))
    for s in range(0, n if len(big) else 0, step):
        q = p[s : s + step, None]
        gap = np.maximum(np.maximum(lo[big][None] - q, q - hi[big][None]), 0.0)
        qb, tb = np.nonzero(
            np.einsum("ijk,ijk->ij", gap, gap) <= (bound[s : s + step, None] + 1e-9) ** 2
        )
        qi_l.append(qb + s)
        ti_l.append(big[tb])
    if len(small):
        lists = cKDTree(centers[small]).query_ball_point(p, bound + thr + 1e-9)
        lens = np.array([len(x) for x in lists])
        qi_l.append(np.repeat(np.arange(n), lens))
        ti_l.append(small[np.concatenate([np.asarray(x, dtype=np.int64) for x in lists])])
    qi, ti = np.concatenate(qi_l), np.concatenate(ti_l)
    # Keep only triangles whose own bounding sphere reaches within the bound.
    keep = np.linalg.norm(centers[ti] - p[qi], axis=1) <= bound[qi] + radius[ti] + 1e-9
    qi, ti = qi[keep], ti[keep]
    # Two cheaper lower bounds on a triangle's distance (its box, its plane) before the exact
    # one: a tight bound (the core path) leaves only the triangles around the answer.
    gap = np.maximum(np.maximum(lo[ti] - p[qi], p[qi] - hi[ti]), 0.0)
    keep = np.einsum("ij,ij->i", gap, gap) <= (bound[qi] + 1e-9) ** 2
    qi, ti = qi[keep], ti[keep]
    cr = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    unit = cr / np.maximum(np.linalg.norm(cr, axis=1, keepdims=True), 1e-300)
    plane = np.abs(np.einsum("ij,ij->i", p[qi] - tri[ti, 0], unit[ti]))
    keep = plane <= bound[qi] + 1e-9
    qi, ti = qi[keep], ti[keep]
    best_d = np.full(n, np.inf)
    best_p = np.zeros((n, 3))
    best_t = np.zeros(n, dtype=np.int64)
    if want is not None:
        e = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        tn = e / np.maximum(np.linalg.norm(e, axis=1, keepdims=True), 1e-30)
    step = 500_000
    for s in range(0, len(qi), step):
        q, t = qi[s : s + step], ti[s : s + step]
        cp = trimesh.triangles.closest_point(tri[t], p[q])
        d = np.linalg.norm(cp - p[q], axis=1)
        agree = -np.einsum("ij,ij->i", tn[t], want[q]) if want is not None else np.zeros(len(q))
        # Per query: smallest distance (to 1 µm), then best normal agreement, then lowest index.
        order = np.lexsort((t, agree, np.floor(d / TIE_DISTANCE), q))
        q_o, first = np.unique(q[order], return_index=True)
        sel = order[first]
        better = d[sel] < best_d[q_o]
        qb = q_o[better]
        best_d[qb], best_p[qb], best_t[qb] = d[sel][better], cp[sel][better], t[sel][better]
    return best_p, best_t, best_d


def _normalise_pairs(
    pairs: object, n: int
) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64] | None]:
    if isinstance(pairs, dict):
        items: Sequence[object] = [pairs.get("index"), pairs.get("position"), pairs.get("normal")]
    elif isinstance(pairs, (tuple, list)) and len(pairs) in (2, 3):
        items = list(pairs) + [None] * (3 - len(pairs))
    else:
        raise InputError(
            "correspond: field 'pairs': expected (indices, positions[, normals]) or a dict"
        )
    idx = np.asarray(items[0])
    if idx.ndim != 1 or not np.issubdtype(idx.dtype, np.integer):
        raise InputError(
            f"correspond: field 'pairs.index': expected (k,) integers, got {idx.dtype} {idx.shape}"
        )
    if len(idx) and (idx.min() < 0 or idx.max() >= n):
        raise InputError(f"correspond: field 'pairs.index': indices must lie in [0, {n})")
    if len(np.unique(idx)) != len(idx):
        raise InputError("correspond: field 'pairs.index': duplicate sample indices")
    pos = np.asarray(items[1], dtype=np.float64)
    if pos.shape != (len(idx), 3) or not np.all(np.isfinite(pos)):
        raise InputError(
            f"correspond: field 'pairs.position': expected finite ({len(idx)}, 3), got {pos.shape}"
        )
    nrm = None
    if items[2] is not None:
        nrm = np.asarray(items[2], dtype=np.float64)
        ln = np.linalg.norm(nrm, axis=1) if nrm.ndim == 2 else np.zeros(0)
        if nrm.shape != (len(idx), 3) or not np.all(np.isfinite(nrm)) or np.any(ln < 1e-9):
            raise InputError(
                f"correspond: field 'pairs.normal': expected finite non-zero ({len(idx)}, 3)"
            )
        nrm = nrm / ln[:, None]
    return idx.astype(np.int64), pos, nrm


def _map_normalised(
    p: NDArray[np.float64],
    c_s: NDArray[np.float64],
    ax_s: NDArray[np.float64],
    h_s: NDArray[np.float64],
    c_t: NDArray[np.float64],
    ax_t: NDArray[np.float64],
    h_t: NDArray[np.float64],
    scale_normal: bool,
) -> NDArray[np.float64]:
    """Map points between two oriented boxes: normalised along the first two axes (and the
    third when ``scale_normal``), metres along the third otherwise."""
    local = (p - c_s) @ ax_s
    scale = h_t / h_s
    if not scale_normal:
        scale = scale.copy()
        scale[2] = 1.0
    return c_t + (local * scale) @ ax_t.T


def _region_targets(
    an: SceneRegions, part: int, kind: str
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """(m, 3, 3) triangles and their indices for snapping onto ``kind`` of ``part``."""
    m = an.meshes[part]
    if kind in ("other",):
        tris = np.flatnonzero((an.labels[part] == REGION_NAMES.index("other")) & (m.areas > 0))
        if len(tris) == 0:
            tris = np.flatnonzero(m.areas > 0)
    else:
        tris = an.regions[(part, kind)].triangles.astype(np.int64)
    return m.tri[tris], tris


def _anchor(an: SceneRegions) -> tuple[str, NDArray[np.float64], NDArray[np.float64]] | None:
    """Horizontal anchor frame for floor points: (kind, origin, axes (u, v, up))."""
    for kind, reg in (
        ("seat", an.support.seats[0] if an.support.seats else None),
        ("task_plane", an.task.region if an.task else None),
    ):
        if reg is None:
            continue
        v = reg.front - UP * (reg.front @ UP)
        if np.linalg.norm(v) < 1e-6:
            v = reg.axes[:, 0] - UP * (reg.axes[:, 0] @ UP)
            v = np.cross(v / np.linalg.norm(v), UP)
        v = v / np.linalg.norm(v)
        return kind, reg.center - UP * (reg.center @ UP), np.stack([np.cross(v, UP), v, UP], axis=1)
    return None


def correspond(
    source_scene: Scene,
    target_scene: Scene,
    samples: SamplePoints,
    *,
    pairs: object = None,
    auto: bool = True,
) -> Correspondence:
    """Map each source sample onto the target scene (see the module docstring).

    Parameters
    ----------
    source_scene, target_scene : the scenes; ``samples`` must come from
        ``sample_points(source_scene, ...)``.
    pairs : optional user-given correspondences, ``(indices (k,) int, positions (k, 3)
        metres[, normals (k, 3)])`` or a dict with keys ``index``, ``position``, ``normal``.
        They win over the automatic mapping; without normals, the normal (and part, triangle)
        of the nearest target surface is used, the position is kept as given.
    auto : map the remaining samples automatically (``False``: only ``pairs`` match).

    Returns
    -------
    Correspondence (float32 / int32 arrays, C-contiguous).
    """
    n = len(samples)
    # Validate user input before the (slower) scene analysis.
    given = _normalise_pairs(pairs, n) if pairs is not None else None
    src = analyse(source_scene)
    tgt = analyse(target_scene)
    pos = np.full((n, 3), np.nan)
    nrm = np.full((n, 3), np.nan)
    uax = np.full((n, 3), np.nan)
    tpart = np.full(n, -1, dtype=np.int64)
    ttri = np.full(n, -1, dtype=np.int64)
    matched = np.zeros(n, dtype=bool)
    reasons: dict[str, list[str]] = {k: [] for k in REGION_NAMES}
    sp = samples.positions.astype(np.float64)
    if samples.part.shape != (n,) or samples.region.shape != (n,):
        raise InputError("correspond: field 'samples': part and region must be (n,) like positions")
    if n and (samples.part.max() >= len(source_scene.parts) or samples.part.min() < 0):
        raise InputError("correspond: field 'samples.part': index outside the source scene's parts")

    # Part pairing: seat parts in order (primary first); the task part; "other" parts by name.
    seat_pair: dict[int, int] = {}
    for a, b in zip(src.support.seats, tgt.support.seats, strict=False):
        seat_pair[a.part] = b.part
    part_pair: dict[int, int] = dict(seat_pair)
    if src.task is not None and tgt.task is not None:
        part_pair[src.task.region.part] = tgt.task.region.part
    tnames = {p.name: i for i, p in enumerate(target_scene.parts)}
    for i, p in enumerate(source_scene.parts):
        if i not in part_pair and p.role == "other" and p.name in tnames:
            part_pair[i] = tnames[p.name]

    sn = samples.normals.astype(np.float64)

    def place(
        sel: NDArray[np.int64],
        mapped: NDArray[np.float64],
        tp: int,
        kind: str,
        u: NDArray[np.float64],
        want: NDArray[np.float64],
    ) -> None:
        tri, idx = _region_targets(tgt, tp, kind)
        if len(tri) == 0:
            # Override plane without triangles: project onto the plane.
            reg = tgt.regions[(tp, kind)]
            d = (mapped - reg.center) @ reg.normal
            pos[sel] = mapped - d[:, None] * reg.normal
            nrm[sel] = reg.normal
            ttri[sel] = -1
        else:
            cp, k, _ = snap_to_surface(mapped, tri, want)
            pos[sel] = cp
            nrm[sel] = tgt.meshes[tp].normals[idx[k]]
            ttri[sel] = idx[k]
        tpart[sel] = tp
        uax[sel] = u
        matched[sel] = True

    if auto:
        anchors = (_anchor(src), _anchor(tgt))
        for ki, kind in enumerate(REGION_NAMES):
            for sp_i in np.unique(samples.part[samples.region == ki]):
                s_part = int(sp_i)
                sel = np.flatnonzero((samples.region == ki) & (samples.part == s_part))
                s_name = source_scene.parts[s_part].name
                if kind == "other":
                    if s_part not in part_pair:
                        reasons[kind].append(
                            f"{len(sel)} samples on {s_name!r}: no counterpart part in the target"
                        )
                        continue
                    t_part = part_pair[s_part]
                    fs: PartFrame = src.part_frames[s_part]
                    ft: PartFrame = tgt.part_frames[t_part]
                    mapped = _map_normalised(
                        sp[sel],
                        fs.center,
                        fs.axes,
                        fs.half_extent,
                        ft.center,
                        ft.axes,
                        ft.half_extent,
                        True,
                    )
                    place(sel, mapped, t_part, kind, ft.axes[:, 0], (sn[sel] @ fs.axes) @ ft.axes.T)
                    continue
                if kind == "floor":
                    if tgt.support.floor is None:
                        reasons[kind].append(
                            f"{len(sel)} samples on {s_name!r}: the target has no floor part"
                        )
                        continue
                    a_s, a_t = anchors
                    t_part = tgt.support.floor.part
                    if a_s is None or a_t is None or a_s[0] != a_t[0]:
                        # No common anchor: keep the world horizontal position.
                        mapped = sp[sel].copy()
                        reasons[kind].append(
                            f"{len(sel)} samples on {s_name!r}: no common seat or task plane; floor kept in world coordinates"
                        )
                    else:
                        mapped = a_t[1] + ((sp[sel] - a_s[1]) @ a_s[2]) @ a_t[2].T
                    place(
                        sel,
                        mapped,
                        t_part,
                        kind,
                        tgt.support.floor.axes[:, 0],
                        np.broadcast_to(UP, mapped.shape),
                    )
                    continue
                s_reg: Region | None = src.regions.get((s_part, kind))
                t_reg: Region | None = None
                if kind == "task_plane":
                    t_reg = tgt.task.region if tgt.task is not None else None
                    why = "the target has no task plane"
                elif kind == "seat":
                    t_reg = (
                        tgt.regions.get((seat_pair[s_part], "seat"))
                        if s_part in seat_pair
                        else None
                    )
                    why = f"the target has no seat to pair with {s_name!r}'s (target seats: {len(tgt.support.seats)})"
                else:  # backrest
                    if s_part in seat_pair:
                        t_reg = tgt.regions.get((seat_pair[s_part], "backrest"))
                        why = f"target part {target_scene.parts[seat_pair[s_part]].name!r} has no backrest"
                    else:
                        why = f"the target has no seat part to pair with {s_name!r}"
                if s_reg is None or t_reg is None:
                    reasons[kind].append(f"{len(sel)} samples on {s_name!r}: {why}")
                    continue
                mapped = _map_normalised(
                    sp[sel],
                    s_reg.center,
                    s_reg.axes,
                    s_reg.half_extent,
                    t_reg.center,
                    t_reg.axes,
                    t_reg.half_extent,
                    False,
                )
                place(
                    sel,
                    mapped,
                    t_reg.part,
                    kind,
                    t_reg.axes[:, 0],
                    (sn[sel] @ s_reg.axes) @ t_reg.axes.T,
                )

    user = RegionReport()
    user_idx = np.zeros(0, dtype=np.int64)
    if given is not None:
        idx, ppos, pnrm = given
        user_idx = idx
        if len(idx):
            tris = [tgt.meshes[i].tri for i in range(len(target_scene.parts))]
            owner = np.concatenate([np.full(len(t), i) for i, t in enumerate(tris)])
            local = np.concatenate([np.arange(len(t)) for t in tris])
            _, k, _ = snap_to_surface(ppos, np.concatenate(tris))
            tpart[idx], ttri[idx] = owner[k], local[k]
            near_n = np.stack([tgt.meshes[int(owner[j])].normals[local[j]] for j in k])
            pos[idx] = ppos
            nrm[idx] = pnrm if pnrm is not None else near_n
            uax[idx] = np.stack([tgt.part_frames[int(pi)].axes[:, 0] for pi in owner[k]])
            matched[idx] = True
        user = RegionReport(
            matched=len(idx), unmatched=0, reasons=[] if len(idx) else ["no pairs given"]
        )
    if not auto:
        for kind in REGION_NAMES:
            reasons[kind].append("automatic mapping off (auto=False)")

    frames = np.full((n, 3, 3), np.nan)
    if matched.any():
        frames[matched] = tangent_frames(nrm[matched], uax[matched])
        nrm[matched] = frames[matched][:, :, 2]
    report: dict[str, RegionReport] = {}
    for ki, kind in enumerate(REGION_NAMES):
        in_k = samples.region == ki
        in_k[user_idx] = False
        report[kind] = RegionReport(
            matched=int((matched & in_k).sum()),
            unmatched=int((~matched & in_k).sum()),
            reasons=reasons[kind],
        )
    report["user"] = user
    tpart[~matched] = -1
    ttri[~matched] = -1
    return Correspondence(
        positions=np.ascontiguousarray(pos, dtype=np.float32),
        normals=np.ascontiguousarray(nrm, dtype=np.float32),
        frames=np.ascontiguousarray(frames, dtype=np.float32),
        matched=matched,
        part=np.ascontiguousarray(tpart, dtype=np.int32),
        triangle=np.ascontiguousarray(ttri, dtype=np.int32),
        report=report,
        notes=[f"source: {x}" for x in src.notes] + [f"target: {x}" for x in tgt.notes],
    )
