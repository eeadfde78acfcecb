"""Task plane and support regions of furniture scenes (DESIGN.md §3.2).

Everything here runs once per scene, in vectorised NumPy (helpers in
:mod:`manipret.scene.mesh`), on the world-space meshes of a
:class:`manipret.scene.scene.Scene` (metres, Y up). :meth:`Scene.task_plane` and
:meth:`Scene.support_regions` cache the results on the scene.

Regions
-------
A *region* is a set of triangles of one part with a centre, a normal and an oriented frame
``axes`` whose columns are ``(u, v, n)``: ``n`` the area-weighted normal, ``v`` the in-plane
*front* direction (pointing out of the edge that faces the user, or out of the front of a
seat), ``u = v × n`` (so ``u × v = n``: right-handed). ``half_extent`` holds the half sizes of
the region's vertices along ``u``, ``v``, ``n`` about ``center``. Correspondence maps points
between regions through coordinates normalised by these half sizes.

Region kinds (sample labels, :data:`REGION_NAMES`): ``task_plane``, ``seat``, ``backrest``,
``floor``, ``other``.

Segmentation (:mod:`manipret.scene.mesh`) links triangles whose normals differ by less than
``PLANAR_ANGLE`` (task planes) or ``SMOOTH_ANGLE`` (curved seats, backrests) and merges
coplanar pieces (``MERGE_ANGLE``, ``MERGE_OFFSET``, ``MERGE_GAP``).

This module imports :mod:`manipret.scene.scene` for annotations only; ``scene.py`` imports it
at run time (its analysis methods and the task-surface check of :meth:`Scene.validate`), so
there is no import cycle and validation does not depend on import order.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from manipret.constants import UP
from manipret.errors import SceneError
from manipret.scene.mesh import (
    PartMesh,
    area_sample,
    components,
    frame_from,
    mean_normal,
    merge_coplanar,
    min_rect_axes,
    plane_basis,
    polygon,
    principal_front,
    ray_hits_within,
    scene_meshes,
    snap_to_axis_edge,
)

if TYPE_CHECKING:  # annotations only (see the module docstring)
    from manipret.scene.scene import Scene

__all__ = [
    "REGION_NAMES",
    "Region",
    "TaskPlane",
    "SupportRegions",
    "task_plane",
    "support_regions",
    "check_task_surface",
]

#: Region labels of sample points; ``SamplePoints.region`` indexes this tuple.
REGION_NAMES: tuple[str, ...] = ("task_plane", "seat", "backrest", "floor", "other")


#: Task plane: reachable height band above the floor (m) and the largest tilt from up (deg).
TASK_HEIGHT = (0.4, 1.4)
TASK_MAX_TILT_DEG = 50.0
#: Free space wanted above a work surface (m), and rays per candidate to test it.
TASK_CLEARANCE = 0.30
CLEARANCE_RAYS = 64
#: Seat: height band (m), largest tilt (deg). Backrest: at least this far above the seat (m)
#: and within this horizontal distance of the seat's outline (m).
SEAT_HEIGHT = (0.24, 0.9)  # CMU 75_17 sits on a 24.5 cm seat
SEAT_MAX_TILT_DEG = 35.0
BACKREST_MIN_RISE = 0.08
BACKREST_MAX_GAP = 0.15
#: Two candidate seats whose areas are within this ratio are reported as ambiguous.
AMBIGUITY_RATIO = 0.8
#: Segmentation tolerances (see module docstring).
PLANAR_ANGLE_DEG = 3.0
SMOOTH_ANGLE_DEG = 25.0
MERGE_ANGLE_DEG = 5.0
MERGE_OFFSET = 0.01
MERGE_GAP = 0.02
#: Task planes and seats smaller than this (m², a 20 cm square) are ignored as candidates;
#: backrests smaller than half of it.
MIN_REGION_AREA = 0.04
#: A task plane tilted more than this (deg) takes its front from the tilt direction.
TILT_FRONT_DEG = 5.0


@dataclass(frozen=True)
class Region:
    """A surface region of one part.

    Attributes
    ----------
    kind : one of :data:`REGION_NAMES`.
    part : index into ``scene.parts``; ``part_name`` its name.
    triangles : (m,) int32, indices into ``scene.parts[part].faces`` (may be empty for an
        override task plane that touches no triangle).
    center : (3,) float64, metres, area-weighted centroid (projected onto the plane for
        planar regions).
    normal : (3,) float64, unit, area-weighted mean normal.
    axes : (3, 3) float64, columns ``(u, v, n)``, right-handed orthonormal; ``v`` is the front.
    half_extent : (3,) float64, metres, half sizes along ``u, v, n`` about ``center``.
    area : float, m², sum of the triangle areas.
    front_source : how ``v`` was chosen: ``"tilt"``, ``"support"``, ``"task"``, ``"backrest"``,
        ``"override"`` or ``"default"`` (no cue: minor in-plane axis, sign toward +Z).
    """

    kind: str
    part: int
    part_name: str
    triangles: NDArray[np.int32]
    center: NDArray[np.float64]
    normal: NDArray[np.float64]
    axes: NDArray[np.float64]
    half_extent: NDArray[np.float64]
    area: float
    front_source: str = "default"

    @property
    def front(self) -> NDArray[np.float64]:
        """(3,) unit in-plane front direction (``axes[:, 1]``)."""
        return self.axes[:, 1]


@dataclass(frozen=True)
class TaskPlane:
    """The work surface of a scene.

    Attributes
    ----------
    center : (3,) float64, metres.
    normal : (3,) float64, unit, upward.
    polygon : (k, 3) float64, metres, boundary (convex hull of the region in its plane,
        counter-clockwise seen from above the plane).
    area : float, m², area of the region's triangles (hull area for a bare override).
    part : name of the task part.
    region : the :class:`Region` (frame, extents, triangles) used by correspondence.
    source : ``"detected"`` or ``"override"``.
    ambiguities : notes when another candidate scored nearly as well (reported, not hidden).
    """

    center: NDArray[np.float64]
    normal: NDArray[np.float64]
    polygon: NDArray[np.float64]
    area: float
    part: str
    region: Region
    source: str = "detected"
    ambiguities: tuple[str, ...] = ()

    @property
    def front(self) -> NDArray[np.float64]:
        """(3,) unit in-plane direction out of the edge that faces the user."""
        return self.region.front


@dataclass(frozen=True)
class SupportRegions:
    """Seats, backrests and floor of a scene.

    Attributes
    ----------
    seats : one :class:`Region` per support part that has a seat, primary seat first
        (nearest to the task plane when there is one, else largest).
    backrests : backrest regions, keyed by support part index.
    floor : the floor region (the part named ``"floor"``), or ``None``.
    ambiguities : human-readable notes on choices that were close (e.g. two seats of
        similar size on one part); empty when every choice was clear.
    """

    seats: list[Region]
    backrests: dict[int, Region]
    floor: Region | None
    ambiguities: list[str] = field(default_factory=list)


# -- region construction --------------------------------------------------------------------


def _floor_height(scene: Scene) -> float:
    if scene.floor is not None:
        return float(scene.floor)
    ys = [float(p.vertices[:, 1].min()) for p in scene.parts]
    return min(ys) if ys else 0.0


def _make_region(
    kind: str,
    scene: Scene,
    part: int,
    mesh: PartMesh,
    tris: NDArray[np.int64],
    front_hint: NDArray[np.float64] | None,
    front_source: str,
    planar: bool,
) -> Region:
    n = mean_normal(mesh, tris)
    pts = mesh.tri[tris].reshape(-1, 3)
    w = np.repeat(mesh.areas[tris], 3) + 1e-18
    if front_hint is None:
        front_hint = principal_front(pts, w, n)
        front_source = "default"
    else:
        # Align the front with the region's own principal edges (the desk's front edge).
        hint = front_hint - n * (front_hint @ n)
        if np.linalg.norm(hint) > 1e-6:
            front_hint = snap_to_axis_edge(hint / np.linalg.norm(hint), min_rect_axes(pts, n)[0])
    axes = frame_from(n, front_hint)
    c = np.average(mesh.centers[tris], axis=0, weights=mesh.areas[tris] + 1e-18)
    local = (pts - c) @ axes
    lo, hi = local.min(axis=0), local.max(axis=0)
    mid = 0.5 * (lo + hi)
    mid[2] = 0.0 if planar else mid[2]
    center = c + axes @ mid
    half = np.maximum(0.5 * (hi - lo), 1e-6)
    return Region(
        kind=kind,
        part=part,
        part_name=scene.parts[part].name,
        triangles=np.ascontiguousarray(tris, dtype=np.int32),
        center=center,
        normal=n,
        axes=axes,
        half_extent=half,
        area=float(mesh.areas[tris].sum()),
        front_source=front_source,
    )


def _task_candidates(
    scene: Scene, meshes: dict[int, PartMesh], floor_y: float
) -> list[tuple[int, NDArray[np.int64]]]:
    cos_tilt = np.cos(np.radians(TASK_MAX_TILT_DEG))
    out: list[tuple[int, NDArray[np.int64]]] = []
    for pi in scene.parts_with_role("task"):
        m = meshes[pi]
        up = (m.normals @ UP >= cos_tilt) & (m.areas > 0)
        comps = components(m, up, PLANAR_ANGLE_DEG)
        comps = merge_coplanar(m, comps, MERGE_ANGLE_DEG, MERGE_OFFSET, MERGE_GAP)
        for c in comps:
            area = m.areas[c].sum()
            h = np.average(m.centers[c, 1], weights=m.areas[c]) - floor_y
            if area >= MIN_REGION_AREA and TASK_HEIGHT[0] <= h <= TASK_HEIGHT[1]:
                out.append((pi, c))
    return out


def _clear_fraction(
    scene: Scene,
    meshes: dict[int, PartMesh],
    part: int,
    tris: NDArray[np.int64],
    normal: NDArray[np.float64],
    seed: int = 0,
) -> float:
    """Fraction of points of the region with no triangle of the scene within
    ``TASK_CLEARANCE`` along the region's normal (headroom for the hands)."""
    m = meshes[part]
    pts, _ = area_sample(np.random.default_rng(seed), m, tris, CLEARANCE_RAYS)
    origins = pts + normal * 1e-3
    others = []
    for pi, om in meshes.items():
        if scene.parts[pi].name == "floor":
            continue
        keep = np.ones(len(om.areas), dtype=bool)
        if pi == part:
            keep[tris] = False
        others.append(om.tri[keep])
    blocked = ray_hits_within(origins, normal, np.concatenate(others), TASK_CLEARANCE)
    return float(1.0 - blocked.mean())


def _override_plane(scene: Scene, meshes: dict[int, PartMesh], pi: int) -> TaskPlane:
    part = scene.parts[pi]
    ov = part.task_plane or {}
    try:
        point = np.asarray(ov["point"], dtype=np.float64).reshape(3)
        normal = np.asarray(ov["normal"], dtype=np.float64).reshape(3)
    except (KeyError, ValueError) as exc:
        raise SceneError(
            f"part {part.name!r}: field 'task_plane': needs 'point' and 'normal' (3 numbers each): {exc}"
        ) from exc
    nn = float(np.linalg.norm(normal))
    if not np.all(np.isfinite(point)) or not np.isfinite(nn) or nn < 1e-9:
        raise SceneError(
            f"part {part.name!r}: field 'task_plane': point and normal must be finite, normal non-zero"
        )
    normal = normal / nn
    m = meshes[pi]
    near = (
        (np.abs((m.centers - point) @ normal) < 0.02)
        & (m.normals @ normal > np.cos(np.radians(25.0)))
        & (m.areas > 0)
    )
    tris = np.flatnonzero(near)
    hint, src = _front_hint(scene, meshes, point, normal)
    if len(tris):
        reg = _make_region("task_plane", scene, pi, m, tris, hint, src, planar=True)
        # The override's point and normal win over the fitted ones.
        axes = frame_from(normal, reg.front)
        reg = Region(
            "task_plane",
            pi,
            part.name,
            reg.triangles,
            point,
            normal,
            axes,
            reg.half_extent,
            reg.area,
            "override",
        )
        poly, _ = polygon(m.tri[tris].reshape(-1, 3), point, axes)
        return TaskPlane(point, normal, poly, reg.area, part.name, reg, "override")
    # A virtual plane touching no triangle: outline is the part's shadow on it.
    axes = frame_from(normal, hint if hint is not None else plane_basis(normal)[:, 1])
    poly, area = polygon(m.tri.reshape(-1, 3), point, axes)
    local = (poly - point) @ axes if len(poly) else np.zeros((1, 3))
    half = np.maximum(np.abs(local).max(axis=0), 1e-6)
    reg = Region(
        "task_plane",
        pi,
        part.name,
        np.zeros(0, np.int32),
        point,
        normal,
        axes,
        half,
        area,
        "override",
    )
    return TaskPlane(point, normal, poly, area, part.name, reg, "override")


def _front_hint(
    scene: Scene,
    meshes: dict[int, PartMesh],
    center: NDArray[np.float64],
    normal: NDArray[np.float64],
) -> tuple[NDArray[np.float64] | None, str]:
    """Front of a task plane: downhill for a tilted top, else toward the nearest support
    part (the chair stands in front of the desk); ``None`` when there is no cue."""
    horiz = normal - UP * (normal @ UP)
    if (
        np.degrees(np.arccos(np.clip(normal @ UP, -1, 1))) > TILT_FRONT_DEG
        and np.linalg.norm(horiz) > 1e-6
    ):
        return horiz / np.linalg.norm(horiz), "tilt"
    best: tuple[float, NDArray[np.float64]] | None = None
    for pi in scene.parts_with_role("support"):
        if scene.parts[pi].name == "floor":
            continue
        m = meshes[pi]
        c = np.average(m.centers, axis=0, weights=m.areas + 1e-18)
        d = c - center
        d -= UP * (d @ UP)
        dist = float(np.linalg.norm(d))
        if dist > 1e-6 and (best is None or dist < best[0]):
            best = (dist, d / dist)
    if best is not None:
        return best[1], "support"
    return None, "default"


def task_plane(scene: Scene, *, _meshes_cache: dict[int, PartMesh] | None = None) -> TaskPlane:
    """The work surface of ``scene``.

    The largest planar region of the task part(s) that faces up (tilt up to
    ``TASK_MAX_TILT_DEG``: drafting tops count), lies ``TASK_HEIGHT`` above the floor and has
    free space above it: candidates are ranked by area × the fraction of the region with no
    triangle within ``TASK_CLEARANCE`` along the normal (a shelf above the work surface, or the
    desk top above a drawer, blocks only what it covers). A part's ``task_plane`` override
    (``{"point", "normal"}``) wins when given.

    Raises
    ------
    SceneError
        no task part, or a task part with no upward surface at reach height (names the part and
        the field).
    """
    meshes = _meshes_cache if _meshes_cache is not None else scene_meshes(scene)
    task_parts = scene.parts_with_role("task")
    if not task_parts:
        raise SceneError(f"scene {scene.name!r}: field 'role': no part has role 'task'")
    for pi in task_parts:
        if scene.parts[pi].task_plane is not None:
            return _override_plane(scene, meshes, pi)
    floor_y = _floor_height(scene)
    cands = _task_candidates(scene, meshes, floor_y)
    if not cands:
        names = ", ".join(repr(scene.parts[i].name) for i in task_parts)
        raise SceneError(
            f"scene {scene.name!r}: part {names}: field 'mesh': no upward-facing planar surface "
            f"(tilt <= {TASK_MAX_TILT_DEG:g} deg, area >= {MIN_REGION_AREA:g} m^2) at "
            f"{TASK_HEIGHT[0]:g}-{TASK_HEIGHT[1]:g} m above the floor; give a 'task_plane' override"
        )
    # Rank by area first, then test clearance only on the few largest candidates.
    cands.sort(key=lambda c: -float(meshes[c[0]].areas[c[1]].sum()))
    scored = []
    for k, (pi, tris) in enumerate(cands[:8]):
        n = mean_normal(meshes[pi], tris)
        free = _clear_fraction(scene, meshes, pi, tris, n, seed=k)
        scored.append((float(meshes[pi].areas[tris].sum()) * free, k))
    ranked = sorted(scored, key=lambda s: (-s[0], s[1]))
    best = ranked[0][1]
    notes: tuple[str, ...] = ()
    if len(ranked) > 1 and ranked[1][0] >= AMBIGUITY_RATIO * ranked[0][0] > 0:
        (p0, t0), (p1, t1) = cands[best], cands[ranked[1][1]]
        h0 = float(np.average(meshes[p0].centers[t0, 1], weights=meshes[p0].areas[t0]))
        h1 = float(np.average(meshes[p1].centers[t1, 1], weights=meshes[p1].areas[t1]))
        notes = (
            f"two candidate task planes score alike: {scene.parts[p0].name!r} at {h0:.3f} m "
            f"and {scene.parts[p1].name!r} at {h1:.3f} m (free area {ranked[0][0]:.3f} vs "
            f"{ranked[1][0]:.3f} m^2); took the first",
        )
    pi, tris = cands[best]
    m = meshes[pi]
    n = mean_normal(m, tris)
    c = np.average(m.centers[tris], axis=0, weights=m.areas[tris])
    hint, src = _front_hint(scene, meshes, c, n)
    reg = _make_region("task_plane", scene, pi, m, tris, hint, src, planar=True)
    poly, _ = polygon(m.tri[tris].reshape(-1, 3), reg.center, reg.axes)
    return TaskPlane(
        reg.center, reg.normal, poly, reg.area, scene.parts[pi].name, reg, "detected", notes
    )


def support_regions(
    scene: Scene,
    *,
    _meshes_cache: dict[int, PartMesh] | None = None,
    _task: TaskPlane | None | str = "auto",
) -> SupportRegions:
    """Seats, backrests and the floor of ``scene``.

    Seat of a support part: the largest smooth upward region (tilt <= ``SEAT_MAX_TILT_DEG``)
    whose centre is ``SEAT_HEIGHT`` above the floor. Backrest: the largest smooth near-vertical
    region whose centre is at least ``BACKREST_MIN_RISE`` above the seat, within
    ``BACKREST_MAX_GAP`` of the seat's outline, and whose normal faces the seat centre. The
    seat's front is away from its backrest, or toward the task plane when it has none. The
    part named ``"floor"`` is the floor region. Close calls are listed in ``ambiguities``.
    """
    meshes = _meshes_cache if _meshes_cache is not None else scene_meshes(scene)
    floor_y = _floor_height(scene)
    notes: list[str] = []
    tp_center: NDArray[np.float64] | None = None
    if isinstance(_task, TaskPlane):
        tp_center = _task.center
    elif _task == "auto":
        try:
            tp_center = scene.task_plane(_meshes_cache=meshes).center
        except SceneError:
            tp_center = None
    seats: list[Region] = []
    backs: dict[int, Region] = {}
    floor: Region | None = None
    for pi in scene.parts_with_role("support"):
        part = scene.parts[pi]
        m = meshes[pi]
        if part.name == "floor":
            tris = np.flatnonzero((m.areas > 0) & (m.normals @ UP > 0.9))
            if len(tris) == 0:
                notes.append(f"part {part.name!r}: floor has no upward triangle; not used")
                continue
            floor = _make_region(
                "floor", scene, pi, m, tris, np.array([0.0, 0.0, 1.0]), "default", planar=True
            )
            continue
        seat_tris = _seat_triangles(part.name, m, floor_y, notes)
        if seat_tris is None:
            continue
        seat_c = np.average(m.centers[seat_tris], axis=0, weights=m.areas[seat_tris])
        back = _backrest(part.name, m, seat_tris, seat_c, notes)
        seat_front: NDArray[np.float64] | None
        if back is not None:
            bn = back[1]
            seat_front = np.array([bn[0], 0.0, bn[2]])
            src = "backrest"
            # Backrest frame: v = up along the backrest, n = its normal (toward the sitter).
            backs[pi] = _make_region("backrest", scene, pi, m, back[0], UP, "default", planar=False)
        elif tp_center is not None:
            seat_front = tp_center - seat_c
            seat_front[1] = 0.0
            src = "task"
        else:
            seat_front, src = None, "default"
        if seat_front is not None and np.linalg.norm(seat_front) < 1e-6:
            seat_front, src = None, "default"
        seats.append(_make_region("seat", scene, pi, m, seat_tris, seat_front, src, planar=False))
    _order_seats(seats, tp_center, notes)
    return SupportRegions(seats, backs, floor, notes)


def _seat_triangles(
    name: str, m: PartMesh, floor_y: float, notes: list[str]
) -> NDArray[np.int64] | None:
    """Triangles of the seat of support part ``name`` (the largest smooth upward region at
    seat height), or ``None`` (noted)."""
    up = (m.normals @ UP >= np.cos(np.radians(SEAT_MAX_TILT_DEG))) & (m.areas > 0)
    comps = components(m, up, SMOOTH_ANGLE_DEG)
    comps = merge_coplanar(m, comps, 15.0, 0.03, 0.03)
    cand = []
    for c in comps:
        h = np.average(m.centers[c, 1], weights=m.areas[c]) - floor_y
        a = float(m.areas[c].sum())
        if a >= MIN_REGION_AREA and SEAT_HEIGHT[0] <= h <= SEAT_HEIGHT[1]:
            cand.append((a, c))
    if not cand:
        notes.append(
            f"part {name!r}: no seat (no upward surface {SEAT_HEIGHT[0]:g}-{SEAT_HEIGHT[1]:g} m above the floor)"
        )
        return None
    cand.sort(key=lambda x: -x[0])
    if len(cand) > 1 and cand[1][0] >= AMBIGUITY_RATIO * cand[0][0]:
        notes.append(
            f"part {name!r}: two candidate seats of similar area "
            f"({cand[0][0]:.3f} and {cand[1][0]:.3f} m^2); took the larger"
        )
    return cand[0][1]


def _backrest(
    name: str,
    m: PartMesh,
    seat_tris: NDArray[np.int64],
    seat_c: NDArray[np.float64],
    notes: list[str],
) -> tuple[NDArray[np.int64], NDArray[np.float64]] | None:
    """Triangles and mean normal of the backrest over the seat ``seat_tris`` (centre
    ``seat_c``, metres) of support part ``name``, or ``None``."""
    seat_pts = m.tri[seat_tris].reshape(-1, 3)
    lo, hi = seat_pts.min(axis=0), seat_pts.max(axis=0)
    # Backrest candidates: smooth, near-vertical (reclined up to ~37 deg), above the seat.
    ny = m.normals @ UP
    side = (ny > -0.3) & (ny < 0.6) & (m.areas > 0) & (m.centers[:, 1] > seat_c[1] + 0.02)
    bcand = []
    for c in components(m, side, SMOOTH_ANGLE_DEG):
        a = float(m.areas[c].sum())
        if a < MIN_REGION_AREA / 2:
            continue
        bc = np.average(m.centers[c], axis=0, weights=m.areas[c])
        bn = mean_normal(m, c)
        to_seat = seat_c - bc
        to_seat[1] = 0.0
        gap = np.maximum(np.maximum(lo - bc, bc - hi), 0.0)[[0, 2]].max()
        facing = np.linalg.norm(to_seat) > 1e-6 and (bn @ to_seat) / np.linalg.norm(to_seat) > 0.5
        if bc[1] >= seat_c[1] + BACKREST_MIN_RISE and gap <= BACKREST_MAX_GAP and facing:
            bcand.append((a, c, bn))
    if not bcand:
        return None
    bcand.sort(key=lambda x: -x[0])
    if len(bcand) > 1 and bcand[1][0] >= AMBIGUITY_RATIO * bcand[0][0]:
        notes.append(f"part {name!r}: two candidate backrests of similar area; took the larger")
    return bcand[0][1], bcand[0][2]


def _order_seats(
    seats: list[Region], tp_center: NDArray[np.float64] | None, notes: list[str]
) -> None:
    """Sort ``seats`` in place, primary first: nearest the task plane centre (horizontally)
    when there is one (a close call is noted), else largest."""
    if tp_center is None:
        seats.sort(key=lambda s: -s.area)
        return
    seats.sort(key=lambda s: float(np.linalg.norm((s.center - tp_center)[[0, 2]])))
    if len(seats) > 1:
        d = [float(np.linalg.norm((s.center - tp_center)[[0, 2]])) for s in seats[:2]]
        if d[1] - d[0] < 0.1:
            notes.append(
                f"seats on {seats[0].part_name!r} and {seats[1].part_name!r} are about as near the "
                f"task plane ({d[0]:.2f} vs {d[1]:.2f} m); took {seats[0].part_name!r} as primary"
            )


def check_task_surface(scene: Scene) -> None:
    """Scene check run by :meth:`Scene.validate`: every scene with a task part has
    a usable task plane (an upward surface at reach height, or an override). Raises the
    SceneError of :func:`task_plane`, which names the part and the field; the plane found is
    cached on the scene, so loading a file computes it once."""
    if scene.parts_with_role("task"):
        scene.task_plane()
