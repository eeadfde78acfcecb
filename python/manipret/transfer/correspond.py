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

Then every mapped point is snapped to the target region's triangles
(:func:`manipret.transfer.snap.snap_to_surface`).
Seats pair in order, primary first (nearest the task plane). A sample whose region has no
counterpart (a stool has no backrest) is unmatched and reported, never invented: its target
position, normal and frame are NaN. User-given pairs override the automatic mapping.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from manipret.constants import UP
from manipret.errors import InputError
from manipret.scene.mesh import PartFrame
from manipret.scene.regions import REGION_NAMES, Region
from manipret.scene.samples import SamplePoints, SceneRegions, analyse, tangent_frames
from manipret.scene.scene import Scene
from manipret.transfer.snap import snap_to_surface

__all__ = ["RegionReport", "Correspondence", "correspond"]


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


#: A horizontal anchor frame for floor points: (region kind, origin (3,), axes (3, 3) (u, v, up)).
_Anchor = tuple[str, NDArray[np.float64], NDArray[np.float64]]


def _anchor(an: SceneRegions) -> _Anchor | None:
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
    if samples.part.shape != (n,) or samples.region.shape != (n,):
        raise InputError("correspond: field 'samples': part and region must be (n,) like positions")
    if n and (samples.part.max() >= len(source_scene.parts) or samples.part.min() < 0):
        raise InputError("correspond: field 'samples.part': index outside the source scene's parts")
    out = _Placement.empty(n, tgt)
    reasons: dict[str, list[str]] = {k: [] for k in REGION_NAMES}
    if auto:
        pairing = _pair_parts(src, tgt, source_scene, target_scene)
        _map_automatic(samples, src, tgt, pairing, source_scene, target_scene, out, reasons)
    else:
        for kind in REGION_NAMES:
            reasons[kind].append("automatic mapping off (auto=False)")
    user_idx = np.zeros(0, dtype=np.int64)
    user = RegionReport()
    if given is not None:
        user_idx = given[0]
        _place_user_pairs(given, tgt, len(target_scene.parts), out)
        user = RegionReport(
            matched=len(user_idx), unmatched=0, reasons=[] if len(user_idx) else ["no pairs given"]
        )
    return _result(out, samples, user_idx, user, reasons, src, tgt)


@dataclass
class _Placement:
    """The target side of every sample while it is being mapped (float64 / int64, NaN and -1
    until placed)."""

    tgt: SceneRegions
    pos: NDArray[np.float64]  # (n, 3) metres
    nrm: NDArray[np.float64]  # (n, 3) unit
    uax: NDArray[np.float64]  # (n, 3) the target region's u axis, for the tangent frames
    part: NDArray[np.int64]  # (n,)
    triangle: NDArray[np.int64]  # (n,)
    matched: NDArray[np.bool_]  # (n,)

    @classmethod
    def empty(cls, n: int, tgt: SceneRegions) -> _Placement:
        return cls(
            tgt,
            np.full((n, 3), np.nan),
            np.full((n, 3), np.nan),
            np.full((n, 3), np.nan),
            np.full(n, -1, dtype=np.int64),
            np.full(n, -1, dtype=np.int64),
            np.zeros(n, dtype=bool),
        )

    def place(
        self,
        sel: NDArray[np.int64],
        mapped: NDArray[np.float64],
        tp: int,
        kind: str,
        u: NDArray[np.float64],
        want: NDArray[np.float64],
    ) -> None:
        """Snap the points ``mapped`` (k, 3) of samples ``sel`` onto region ``kind`` of target
        part ``tp`` (normals ``want`` break ties), with tangent axis ``u``."""
        tri, idx = _region_targets(self.tgt, tp, kind)
        if len(tri) == 0:
            # Override plane without triangles: project onto the plane.
            reg = self.tgt.regions[(tp, kind)]
            d = (mapped - reg.center) @ reg.normal
            self.pos[sel] = mapped - d[:, None] * reg.normal
            self.nrm[sel] = reg.normal
            self.triangle[sel] = -1
        else:
            cp, k, _ = snap_to_surface(mapped, tri, want)
            self.pos[sel] = cp
            self.nrm[sel] = self.tgt.meshes[tp].normals[idx[k]]
            self.triangle[sel] = idx[k]
        self.part[sel] = tp
        self.uax[sel] = u
        self.matched[sel] = True


@dataclass(frozen=True)
class _Pairing:
    """Source part → target part: ``seats`` pairs seat parts in order (primary first);
    ``parts`` adds the task part and ``other`` parts of the same name."""

    seats: dict[int, int]
    parts: dict[int, int]


def _pair_parts(
    src: SceneRegions, tgt: SceneRegions, source_scene: Scene, target_scene: Scene
) -> _Pairing:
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
    return _Pairing(seat_pair, part_pair)


def _map_automatic(
    samples: SamplePoints,
    src: SceneRegions,
    tgt: SceneRegions,
    pairing: _Pairing,
    source_scene: Scene,
    target_scene: Scene,
    out: _Placement,
    reasons: dict[str, list[str]],
) -> None:
    """Map the samples of every (region kind, source part) group by its region (see the
    module docstring); a group with no counterpart gets a reason instead."""
    sp = samples.positions.astype(np.float64)
    sn = samples.normals.astype(np.float64)
    anchors = (_anchor(src), _anchor(tgt))
    for ki, kind in enumerate(REGION_NAMES):
        for sp_i in np.unique(samples.part[samples.region == ki]):
            s_part = int(sp_i)
            sel = np.flatnonzero((samples.region == ki) & (samples.part == s_part))
            s_name = source_scene.parts[s_part].name
            if kind == "other":
                if s_part not in pairing.parts:
                    reasons[kind].append(
                        f"{len(sel)} samples on {s_name!r}: no counterpart part in the target"
                    )
                    continue
                t_part = pairing.parts[s_part]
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
                out.place(sel, mapped, t_part, kind, ft.axes[:, 0], (sn[sel] @ fs.axes) @ ft.axes.T)
            elif kind == "floor":
                _map_floor(sp[sel], sel, s_name, tgt, anchors, out, reasons[kind])
            else:
                _map_region(
                    sp[sel],
                    sn[sel],
                    sel,
                    kind,
                    s_part,
                    src,
                    tgt,
                    pairing,
                    source_scene,
                    target_scene,
                    out,
                    reasons[kind],
                )


def _map_floor(
    points: NDArray[np.float64],
    sel: NDArray[np.int64],
    s_name: str,
    tgt: SceneRegions,
    anchors: tuple[_Anchor | None, _Anchor | None],
    out: _Placement,
    reasons: list[str],
) -> None:
    """Floor samples ``points`` (k, 3) of part ``s_name``: in metres relative to the common
    anchor (seat or task plane), else in world coordinates (noted)."""
    if tgt.support.floor is None:
        reasons.append(f"{len(sel)} samples on {s_name!r}: the target has no floor part")
        return
    a_s, a_t = anchors
    t_part = tgt.support.floor.part
    if a_s is None or a_t is None or a_s[0] != a_t[0]:
        # No common anchor: keep the world horizontal position.
        mapped = points.copy()
        reasons.append(
            f"{len(sel)} samples on {s_name!r}: no common seat or task plane; floor kept in world coordinates"
        )
    else:
        mapped = a_t[1] + ((points - a_s[1]) @ a_s[2]) @ a_t[2].T
    out.place(
        sel,
        mapped,
        t_part,
        "floor",
        tgt.support.floor.axes[:, 0],
        np.broadcast_to(UP, mapped.shape),
    )


def _map_region(
    points: NDArray[np.float64],
    normals: NDArray[np.float64],
    sel: NDArray[np.int64],
    kind: str,
    s_part: int,
    src: SceneRegions,
    tgt: SceneRegions,
    pairing: _Pairing,
    source_scene: Scene,
    target_scene: Scene,
    out: _Placement,
    reasons: list[str],
) -> None:
    """Task-plane, seat and backrest samples ``points`` (k, 3) of source part ``s_part``:
    normalised coordinates in the region's frame onto the paired target region."""
    s_name = source_scene.parts[s_part].name
    seat_pair = pairing.seats
    s_reg: Region | None = src.regions.get((s_part, kind))
    t_reg: Region | None = None
    if kind == "task_plane":
        t_reg = tgt.task.region if tgt.task is not None else None
        why = "the target has no task plane"
    elif kind == "seat":
        t_reg = tgt.regions.get((seat_pair[s_part], "seat")) if s_part in seat_pair else None
        why = f"the target has no seat to pair with {s_name!r}'s (target seats: {len(tgt.support.seats)})"
    else:  # backrest
        if s_part in seat_pair:
            t_reg = tgt.regions.get((seat_pair[s_part], "backrest"))
            why = f"target part {target_scene.parts[seat_pair[s_part]].name!r} has no backrest"
        else:
            why = f"the target has no seat part to pair with {s_name!r}"
    if s_reg is None or t_reg is None:
        reasons.append(f"{len(sel)} samples on {s_name!r}: {why}")
        return
    mapped = _map_normalised(
        points,
        s_reg.center,
        s_reg.axes,
        s_reg.half_extent,
        t_reg.center,
        t_reg.axes,
        t_reg.half_extent,
        False,
    )
    want = (normals @ s_reg.axes) @ t_reg.axes.T
    out.place(sel, mapped, t_reg.part, kind, t_reg.axes[:, 0], want)


def _place_user_pairs(
    given: tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64] | None],
    tgt: SceneRegions,
    n_parts: int,
    out: _Placement,
) -> None:
    """User pairs (indices, positions, normals or None) win: the position as given, the
    part, triangle (and normal, when not given) of the nearest target surface."""
    idx, ppos, pnrm = given
    if not len(idx):
        return
    tris = [tgt.meshes[i].tri for i in range(n_parts)]
    owner = np.concatenate([np.full(len(t), i) for i, t in enumerate(tris)])
    local = np.concatenate([np.arange(len(t)) for t in tris])
    _, k, _ = snap_to_surface(ppos, np.concatenate(tris))
    out.part[idx], out.triangle[idx] = owner[k], local[k]
    near_n = np.stack([tgt.meshes[int(owner[j])].normals[local[j]] for j in k])
    out.pos[idx] = ppos
    out.nrm[idx] = pnrm if pnrm is not None else near_n
    out.uax[idx] = np.stack([tgt.part_frames[int(pi)].axes[:, 0] for pi in owner[k]])
    out.matched[idx] = True


def _result(
    out: _Placement,
    samples: SamplePoints,
    user_idx: NDArray[np.int64],
    user: RegionReport,
    reasons: dict[str, list[str]],
    src: SceneRegions,
    tgt: SceneRegions,
) -> Correspondence:
    """Tangent frames of the matched samples, the report per region kind, float32 arrays."""
    n = len(out.matched)
    matched = out.matched
    frames = np.full((n, 3, 3), np.nan)
    if matched.any():
        frames[matched] = tangent_frames(out.nrm[matched], out.uax[matched])
        out.nrm[matched] = frames[matched][:, :, 2]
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
    out.part[~matched] = -1
    out.triangle[~matched] = -1
    return Correspondence(
        positions=np.ascontiguousarray(out.pos, dtype=np.float32),
        normals=np.ascontiguousarray(out.nrm, dtype=np.float32),
        frames=np.ascontiguousarray(frames, dtype=np.float32),
        matched=matched,
        part=np.ascontiguousarray(out.part, dtype=np.int32),
        triangle=np.ascontiguousarray(out.triangle, dtype=np.int32),
        report=report,
        notes=[f"source: {x}" for x in src.notes] + [f"target: {x}" for x in tgt.notes],
    )
