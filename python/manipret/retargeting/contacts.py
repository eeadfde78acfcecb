"""Contacts: which source joints touch which part, what kind of contact that is, where each
contact joint goes in the target, the per-frame contact targets of the solve, and the
contact table of the result."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from manipret.body.skeleton import Skeleton
from manipret.constants import DEFAULT_HEIGHT
from manipret.retargeting.options import (
    CONTACT_CLEARANCE,
    ContactKind,
    ContactStatus,
    RetargetOptions,
)
from manipret.retargeting.parts import closest_on_part, distance_to_part, region_mesh
from manipret.retargeting.seat_steady import SEAT_STEADY, steady_on_seat
from manipret.scene.scene import Scene

__all__ = [
    "Contact",
    "SourceContacts",
    "source_contacts",
    "part_map",
    "contact_table",
    "keep_seat_height",
]


@dataclass
class Contact:
    """One contact of one frame.

    frame, joint (name), part (target part name, or ``None`` when the target has no
    counterpart), kind (``manipulation``/``support``/``auxiliary``), status (``kept``,
    ``sacrificed`` or ``ignored``), error (m: change of the joint's distance to the
    corresponding surface from source to target; NaN without a counterpart).
    """

    frame: int
    joint: str
    source_part: str
    part: str | None
    kind: ContactKind
    status: ContactStatus
    error: float


def part_map(source: Scene, target: Scene) -> dict[int, int | None]:
    """Source part → corresponding target part, by role: task → task plane part, seat →
    primary seat, floor → floor; ``None`` where the target has none."""
    out: dict[int, int | None] = {}
    tgt_task = (
        target.part_index(target.task_plane().part) if target.parts_with_role("task") else None
    )
    tgt_sup = target.support_regions()
    tgt_seat = tgt_sup.seats[0].part if tgt_sup.seats else None
    tgt_floor = tgt_sup.floor.part if tgt_sup.floor is not None else None
    src_sup = source.support_regions()
    src_seats = {r.part for r in src_sup.seats}
    for i, p in enumerate(source.parts):
        if p.role == "task":
            out[i] = tgt_task
        elif p.name == "floor":
            out[i] = tgt_floor
        elif i in src_seats:
            out[i] = tgt_seat
        else:
            out[i] = None
    return out


@dataclass
class SourceContacts:
    """The contact joints of every source frame and where they go in the target.

    roles : contact roles present in the skeleton (keys of :data:`CONTACT_CLEARANCE`), C of
    them; joints : (C,) their joint indices; distance : (F, C) source distance to the nearest
    source part (m); part : (F, C) that part's index; near : (F, C) bool, in contact;
    snapped : (F, C, 3) float64 target positions (transferred, then moved along the
    corresponding target surface's normal to the source distance; a back on a backrest onto
    the target backrest, :func:`_back_on_backrest`); part_map : source part → target part;
    seats / backrests : source seat and backrest parts; target_backrests : the target's
    backrest parts; off_backrest : (F, C) bool, a back contact with a source backrest whose
    transferred joint is not in front of the target backrest (the contact cannot hold
    there: it is sacrificed), or None (none); target, stature_scale : the target scene and
    the skeleton's stature / DEFAULT_HEIGHT (:meth:`back_holds`); on_backrest : (F, C) bool, a back (``chest``,
    ``spine``) whose nearest point of its source part lies on that part's backrest region
    (within :data:`BACKREST_NEAREST`) and within its contact distance of it: only those are
    backs on a backrest (support contacts); a trunk bent forward over a seat is near the
    part for its seat, not its backrest — or None (every back near a backrest part counts).
    """

    roles: list[str]
    joints: NDArray[np.intp]
    distance: NDArray
    part: NDArray
    near: NDArray[np.bool_]
    snapped: NDArray[np.float64]
    part_map: dict[int, int | None]
    seats: set[int]
    backrests: set[int]
    target_backrests: set[int]
    source: Scene
    off_backrest: NDArray[np.bool_] | None = None
    unreachable: NDArray[np.bool_] | None = None
    on_backrest: NDArray[np.bool_] | None = None
    target: Scene | None = None
    stature_scale: float = 1.0

    def back_holds(self, f: int, k: int) -> bool:
        """Does back column ``k``'s target of frame ``f`` (``snapped``, as the trunk room and
        :func:`~manipret.retargeting.trunk.hold_backs` left it) lie at its source distance
        from the corresponding target part, within :data:`BACK_HOLD` (times
        ``stature_scale``)? True without a target scene or part. The back targets are placed
        by the backrest *region*; where another piece of the part is nearer (a bar stool's
        seat edge under a slouching chest), the contact does not hold there: it is
        sacrificed, not kept 1.8 cm off (synth_reading)."""
        tp = self.part_map.get(int(self.part[f, k]))
        if self.target is None or tp is None:
            return True
        d = distance_to_part(self.target, tp, self.snapped[f, k][None])[0]
        return bool(abs(d - float(self.distance[f, k])) <= BACK_HOLD * self.stature_scale)

    def kind_of(self, role: str, part: int, manip: bool, frame: int | None = None) -> ContactKind:
        """The kind of a contact of joint ``role`` with source part ``part`` in a frame whose
        label is ``manip`` (``frame``: its index, for :attr:`on_backrest`)."""
        prole = self.source.parts[part].role
        if role.endswith("_hand") and prole == "task":
            return "manipulation" if manip else "auxiliary"
        if role == "pelvis" and part in self.seats:
            return "support"
        if role.endswith("_foot") and self.source.parts[part].name == "floor":
            return "support"
        if role in ("chest", "spine") and part in self.backrests:
            if frame is not None and self.on_backrest is not None:
                if not self.on_backrest[frame, self.roles.index(role)]:
                    return "auxiliary"
            return "support"
        return "auxiliary"

    def at(self, frames: NDArray | slice) -> SourceContacts:
        """The contacts of ``frames`` (an index array or a slice of the frames) only."""
        return dataclasses.replace(
            self,
            distance=self.distance[frames],
            part=self.part[frames],
            off_backrest=None if self.off_backrest is None else self.off_backrest[frames],
            unreachable=None if self.unreachable is None else self.unreachable[frames],
            on_backrest=None if self.on_backrest is None else self.on_backrest[frames],
            near=self.near[frames],
            snapped=self.snapped[frames],
        )

    def seated(self) -> NDArray[np.bool_]:
        """(F,) bool: the pelvis touches a source seat (all False without a pelvis contact)."""
        kp = self.index("pelvis")
        if kp < 0:
            return np.zeros(self.near.shape[0], dtype=bool)
        return self.near[:, kp] & np.isin(self.part[:, kp], list(self.seats))

    def index(self, role: str) -> int:
        """Column of ``role`` (-1 when the skeleton has no such contact joint)."""
        return self.roles.index(role) if role in self.roles else -1


def source_contacts(
    sk: Skeleton,
    src_pos: NDArray,
    moved: NDArray,
    source: Scene,
    target: Scene,
    opt: RetargetOptions,
    frames: NDArray,
    fps: float,
) -> SourceContacts:
    """Contacts of the source motion (``src_pos (F, J, 3)``: the frames numbered ``frames
    (F,)`` of a clip at ``fps``; a run of consecutive numbers is a run of consecutive frames)
    and their target positions, from the transferred joints ``moved (F, J, 3)``."""
    n_frames = src_pos.shape[0]
    scale = sk.stature / DEFAULT_HEIGHT
    pm = part_map(source, target)
    contact_roles = [r for r in CONTACT_CLEARANCE if r in sk.roles]
    cj = np.array([sk.role(r) for r in contact_roles])
    cp = source.closest_points(src_pos[:, cj].reshape(-1, 3))
    src_dist = cp.distance.reshape(n_frames, len(cj))
    src_part = cp.part.reshape(n_frames, len(cj))
    reach = np.array([CONTACT_CLEARANCE[r] for r in contact_roles]) * scale + opt.contact_distance
    near = src_dist < reach
    # Where each contact joint goes in the target: the transferred position, moved along the
    # corresponding surface's normal so that its distance to that surface is the source's
    # (descriptors blend many samples; this keeps a contact exact on a tilted or curved part).
    snapped = moved[:, cj].astype(np.float64).copy()
    for sp, tp in pm.items():
        if tp is None:
            continue
        m = src_part == sp
        if not m.any():
            continue
        q = closest_on_part(target, tp, snapped[m])
        # The nearest source surface may be another piece of the part (a backrest behind the
        # pelvis): never seat the pelvis closer to the target than the flesh under it allows.
        clear = np.array(
            [CONTACT_CLEARANCE[r] * scale if r == "pelvis" else 0.0 for r in contact_roles]
        )
        keep = np.maximum(src_dist[m], np.broadcast_to(clear, m.shape)[m])
        snapped[m] = q.point + q.normal * keep[:, None]
    _seat_pelvis(sk, src_pos, (src_part, src_dist), snapped, contact_roles, pm, source, target)
    held = np.where(near, src_part, -1)  # the nearest part where the contact is held
    steady_on_seat(snapped, contact_roles, (held, frames), pm, (source, target), SEAT_STEADY * fps)
    off_back = _back_on_backrest(
        (src_pos[:, cj], moved[:, cj]),
        src_part,
        snapped,
        contact_roles,
        pm,
        (source, target),
        scale,
    )
    return SourceContacts(
        roles=contact_roles,
        joints=cj,
        distance=src_dist,
        part=src_part,
        near=near,
        snapped=snapped,
        part_map=pm,
        seats={r.part for r in source.support_regions().seats},
        backrests=set(source.support_regions().backrests),
        target_backrests=set(target.support_regions().backrests),
        source=source,
        off_backrest=off_back,
        on_backrest=_on_backrest(src_pos[:, cj], src_part, src_dist, contact_roles, source, reach),
        target=target,
        stature_scale=scale,
    )


def contact_targets(
    sc: SourceContacts,
    f: int,
    manipulating: bool,
    manip_w: bool,
    seat_in_reach: bool,
    targets: dict[str, NDArray],
    prio: dict[str, int],
) -> list[tuple[int, ContactStatus]]:
    """Add frame ``f``'s contact targets to ``targets``/``prio`` (keyed by role) and return
    the status of each of its contacts as ``(column, status)``.

    manipulating : the frame's label; manip_w : the blend leans to the manipulating branch;
    seat_in_reach : the transferred pelvis is within ``seat_reach`` of the generated one, so
    a frame leaning to the manipulating branch keeps the seat.
    """
    frame_status: list[tuple[int, ContactStatus]] = []
    for k, r in enumerate(sc.roles):
        if not sc.near[f, k]:
            continue
        part = int(sc.part[f, k])
        kind = sc.kind_of(r, part, manipulating, f)
        status: ContactStatus = "ignored"
        if kind == "manipulation":
            targets[r] = sc.snapped[f, k]
            prio[r] = 0
            status = "kept"
        elif kind == "support":
            if r.endswith("_foot") and sc.unreachable is not None and sc.unreachable[f, k]:
                status = "sacrificed"  # out of the seated legs' reach: the seat carries
            elif r.endswith("_foot"):
                if r not in targets:  # on the floor but not planted: follow it there
                    targets[r] = sc.snapped[f, k]
                    prio[r] = 0
                status = "kept"
            elif r in ("chest", "spine") and not sc.target_backrests:
                status = "sacrificed"
            elif sc.off_backrest is not None and sc.off_backrest[f, k]:
                status = "sacrificed"
            elif sc.part_map.get(part) is None:
                status = "sacrificed"
            elif r in ("chest", "spine") and not sc.back_holds(f, k):
                status = "sacrificed"
            elif manip_w and r == "pelvis":
                if seat_in_reach:
                    targets[r] = sc.snapped[f, k]
                    prio[r] = 1
                    status = "kept"
                else:
                    status = "sacrificed"
            elif manip_w:
                status = "sacrificed"
            else:
                targets[r] = sc.snapped[f, k]
                prio[r] = 0
                status = "kept"
        frame_status.append((k, status))
    return frame_status


def contact_table(
    out_pos: NDArray,
    sc: SourceContacts,
    statuses: list[list[tuple[int, ContactStatus]]],
    target: Scene,
    labels: NDArray[np.bool_],
) -> list[Contact]:
    """The :class:`Contact` list of the result: every contact of every frame with its status
    and its change of distance to the corresponding surface (source → target, m)."""
    n_frames = out_pos.shape[0]
    roles, src_dist, src_part, source = sc.roles, sc.distance, sc.part, sc.source
    c = len(roles)
    contacts: list[Contact] = []
    # Distance of each output joint to every target part: one query per target part.
    tgt_d = {}
    for tq in {v for v in sc.part_map.values() if v is not None}:
        tgt_d[tq] = distance_to_part(target, tq, out_pos[:, sc.joints].reshape(-1, 3)).reshape(
            n_frames, c
        )
    for f in range(n_frames):
        for k, status in statuses[f]:
            part = int(src_part[f, k])
            tp = sc.part_map.get(part)
            err = float("nan") if tp is None else abs(float(tgt_d[tp][f, k] - src_dist[f, k]))
            contacts.append(
                Contact(
                    f,
                    roles[k],
                    source.parts[part].name,
                    None if tp is None else target.parts[tp].name,
                    sc.kind_of(roles[k], part, bool(labels[f]), f),
                    status,
                    err,
                )
            )
    return contacts


#: How far (m, for a 1.75 m body) inside its seat region's edges a seated pelvis target is kept.
SEAT_EDGE_MARGIN = 0.05
#: A nearest-point seated pelvis target more than this (m, for a 1.75 m body) above or below
#: the source's height over its seat, or off the seat region, is placed over the seat region.
SEAT_SLACK = 0.03


def _seat_pelvis(
    sk: Skeleton,
    src_pos: NDArray,
    src_near: tuple[NDArray, NDArray],
    snapped: NDArray,
    roles: list[str],
    pm: dict[int, int | None],
    source: Scene,
    target: Scene,
) -> None:
    """A pelvis whose nearest source part is a seat and whose nearest-point target is not over
    the corresponding target seat's *seat region* at the source pelvis's height above its own
    seat region (within :data:`SEAT_SLACK`) goes there: the closest point of a one-mesh
    armchair may be its backrest or an armrest, which left the pelvis 9 cm above the cushion
    and off the seat (``snapped (F, C, 3)`` is changed in place). Where on the seat comes
    from the transferred pelvis, kept :data:`SEAT_EDGE_MARGIN` inside the region.

    ``src_near`` holds the nearest source part and its distance of every contact joint,
    ``(F, C)`` each. Every such target is then levelled on the target part
    (:func:`level_on_seat`): as far above the target seat region's surface as the source
    pelvis is from its seat region's surface, and no nearer to the rest of the target part (a
    backrest, an armrest) than the source pelvis is to its part (both at least the pelvis's
    :data:`~manipret.retargeting.options.CONTACT_CLEARANCE`: at the capsule radius instead,
    synthetic sitters 8.6 cm above their seat put the thighs through a bar stool's front edge
    on 24 of 60 frames): the support contact's measure is the distance to the whole part, and
    a seat region's mean plane is not its surface (a cushion, a tilted seat: measured from it,
    75_18's pelvis sat 1.5 cm low on the eval's office armchair)."""
    if "pelvis" not in roles:
        return
    c, pj = roles.index("pelvis"), sk.role("pelvis")
    src_part, src_dist = src_near
    src_regions = {r.part: r for r in source.support_regions().seats}
    tgt_regions = {r.part: r for r in target.support_regions().seats}
    scale = sk.stature / DEFAULT_HEIGHT
    margin = SEAT_EDGE_MARGIN * scale
    for sp, rs in src_regions.items():
        tp = pm.get(sp)
        rt = tgt_regions.get(tp) if tp is not None else None
        m = src_part[:, c] == sp
        if rt is None or not m.any():
            continue
        height = (np.asarray(src_pos[m, pj], dtype=np.float64) - rs.center) @ rs.normal
        q = (snapped[m, c] - rt.center) @ rt.axes
        # Only where the nearest-point target is not over the seat at the source's height.
        off = (np.abs(q[:, 2] - height) > SEAT_SLACK * scale) | (
            np.abs(q[:, :2]) > rt.half_extent[:2]
        ).any(axis=1)
        lim = np.maximum(rt.half_extent[:2] - margin, 0.0)
        if off.any():
            q[:, :2] = np.clip(q[:, :2], -lim, lim)
            q[:, 2] = height
            rows = np.flatnonzero(m)[off]
            snapped[rows, c] = rt.center + q[off] @ rt.axes.T
        flesh = CONTACT_CLEARANCE["pelvis"] * scale
        over = region_mesh(source, rs).closest_points(np.asarray(src_pos[m, pj], dtype=np.float32))
        height = np.maximum(np.asarray(over.distance, dtype=np.float64), flesh)
        clear = np.maximum(np.asarray(src_dist[m, c], dtype=np.float64), flesh)
        rows = np.flatnonzero(m)
        snapped[rows, c] = level_on_seat(
            target, rt, snapped[rows, c], (height, clear), LEVEL_EDGE_MARGIN * scale
        )


#: Rounds of :func:`level_on_seat`, and the distance (m) within which it stops.
LEVEL_ROUNDS = 12
LEVEL_TOLERANCE = 5e-4
#: How far (m, for a 1.75 m body) inside the seat region's edges the levelling slide away
#: from a backrest may take a seated pelvis target (a swivel stool's 19 cm deep seat keeps a
#: pelvis 14 cm above it clear of its backrest only 2 cm from its front edge).
LEVEL_EDGE_MARGIN = 0.02


def level_on_seat(
    target: Scene, region, points: NDArray, keep: tuple[NDArray, NDArray], margin: float
) -> NDArray:
    """Seated pelvis targets ``points (n, 3)`` m moved to ``keep[0] (n,)`` m from the seat
    ``region``'s surface (along its normal) and, where another piece of the region's part
    (a backrest, an armrest) is nearer than ``keep[1] (n,)`` m, slid away from it in the
    seat's plane, staying ``margin`` m inside the region's edges (or no nearer an edge than
    they start); in turn, :data:`LEVEL_ROUNDS` times. So the target's distance to the whole
    part is the smaller of the two wherever the seat leaves room for it; where it does not (a
    small seat hemmed in by its backrest), the rounds end where they got to. Returns a new
    ``(n, 3)`` float64."""
    p = np.asarray(points, dtype=np.float64).copy()
    if len(p) == 0:
        return p
    height = np.asarray(keep[0], dtype=np.float64)
    clear = np.minimum(np.asarray(keep[1], dtype=np.float64), height)
    seat, part = region_mesh(target, region), target.parts[region.part]
    n, c = np.asarray(region.normal, dtype=np.float64), np.asarray(region.center, dtype=np.float64)
    ax = np.asarray(region.axes, dtype=np.float64)[:, :2]
    start = np.abs((p - c) @ ax)
    lim = np.maximum(np.maximum(region.half_extent[:2] - margin, 0.0), start)
    for _ in range(LEVEL_ROUNDS):
        ds = np.asarray(seat.closest_points(p.astype(np.float32)).distance, dtype=np.float64)
        p += n * (height - ds)[:, None]
        q = part.closest_points(p.astype(np.float32))
        dp = np.asarray(q.distance, dtype=np.float64)
        near = dp < clear - LEVEL_TOLERANCE
        if not near.any() and np.all(np.abs(height - ds) < LEVEL_TOLERANCE):
            break
        away = p - np.asarray(q.point, dtype=np.float64)
        flat = away - (away @ n)[:, None] * n
        fn = np.linalg.norm(flat, axis=1)
        # Slide by what the nearer piece lacks, divided by the in-plane share of its direction
        # (at most 5 cm a round).
        step = (clear - dp) * np.linalg.norm(away, axis=1) / np.maximum(fn, 1e-9)
        move = near & (fn > 0.3 * np.maximum(dp, 1e-9))
        unit = flat / np.maximum(fn, 1e-9)[:, None]
        p[move] += unit[move] * np.minimum(step[move], 0.05)[:, None]
        loc = (p - c) @ ax
        p += (np.clip(loc, -lim, lim) - loc) @ ax.T
    return p


def keep_seat_height(target: Scene, region, before: NDArray, after: NDArray) -> NDArray:
    """Seated pelvis targets slid in the seat's plane (``before`` → ``after``, ``(n, 3)`` m:
    the trunk room's slide back) moved along the seat ``region``'s normal back to the
    distance from the region's surface that they had before the slide (a few rounds: the
    surface is a cushion, not a plane). A lounge armchair's seat falls toward its backrest:
    slid back 6 cm level, synth_phone_call's pelvis rose 6.7 mm off the seat, 13 mm from its
    source distance (the support contact's measure). Returns the offsets ``(n, 3)`` float64
    to add to ``after`` (zeros where nothing moved)."""
    b = np.asarray(before, dtype=np.float64)
    a = np.asarray(after, dtype=np.float64)
    out = np.zeros_like(a)
    moved = np.linalg.norm(a - b, axis=1) > 1e-9
    if not moved.any():
        return out
    seat = region_mesh(target, region)
    n = np.asarray(region.normal, dtype=np.float64)
    want = np.asarray(seat.closest_points(b[moved].astype(np.float32)).distance, np.float64)
    p = a[moved].copy()
    for _ in range(LEVEL_ROUNDS):
        ds = np.asarray(seat.closest_points(p.astype(np.float32)).distance, dtype=np.float64)
        if np.all(np.abs(want - ds) < LEVEL_TOLERANCE):
            break
        p += n * (want - ds)[:, None]
    out[moved] = p - a[moved]
    return out


#: A back contact is kept only where its target lies this close (m, for a 1.75 m body) to its
#: source distance from the target part (the trunk room's fit on the backrest region is as
#: loose: ``trunk.BACK_FIT``).
BACK_HOLD = 0.01
#: A back is on its part's backrest only where its distance to the backrest region is within
#: this (m) of its distance to the whole part (the nearest point is on the backrest).
BACKREST_NEAREST = 0.01


def _on_backrest(
    joints: NDArray,
    src_part: NDArray,
    src_dist: NDArray,
    roles: list[str],
    source: Scene,
    reach: NDArray,
) -> NDArray[np.bool_] | None:
    """(F, C) bool: the back columns (``chest``, ``spine``) whose source joint ``joints (F,
    C, 3)`` is within its contact distance ``reach (C,)`` m of its nearest part's backrest
    region and nearest to that region of the part (within :data:`BACKREST_NEAREST`), given
    the nearest source part and distance of each, ``src_part``, ``src_dist`` (F, C); True
    elsewhere. None when the source has no backrest or the skeleton no back joint."""
    backs = source.support_regions().backrests
    cols = [k for k, r in enumerate(roles) if r in ("chest", "spine")]
    if not backs or not cols:
        return None
    on = np.ones(src_part.shape, dtype=bool)
    for sp, region in backs.items():
        mesh = region_mesh(source, region)
        for k in cols:
            m = src_part[:, k] == sp
            if not m.any():
                continue
            d = np.asarray(
                mesh.closest_points(np.asarray(joints[m, k], dtype=np.float32)).distance,
                dtype=np.float64,
            )
            on[m, k] = (d < reach[k]) & (d <= src_dist[m, k] + BACKREST_NEAREST)
    return on


#: A back contact is held on the target backrest only where the transferred joint lies in
#: front of it: within this far (m, for a 1.75 m body) outside the backrest region's edges.
BACKREST_SLACK = 0.03


def _back_on_backrest(
    joints: tuple[NDArray, NDArray],
    src_part: NDArray,
    snapped: NDArray,
    roles: list[str],
    pm: dict[int, int | None],
    scenes: tuple[Scene, Scene],
    scale: float,
) -> NDArray[np.bool_] | None:
    """A back (``chest``, ``spine``) whose nearest source part has a backrest goes in front of
    the corresponding target part's *backrest*, at its source distance to the source backrest,
    nearest its transferred position (``snapped (F, C, 3)`` is changed in place; ``joints``
    the source and the transferred contact joints, ``(F, C, 3)`` each; ``scenes`` source and
    target). A joint transferred behind the target backrest (a trunk leaning back further
    than the target backrest) is held in front of it: the backrest stops it. The nearest
    point of the whole target part was used before: on a stool with a small backrest it was
    the underside of the seat or the back of the backrest, which put hard trunk targets
    10 cm under a bar stool's seat and 13 cm behind its backrest (the trunk then lay back
    flat through the stool). Returns ``(F, C)`` bool: the back contacts
    whose transferred joint lies off the target backrest (beyond :data:`BACKREST_SLACK` of
    its region's edges: above a small backrest's top, under the seat): those cannot hold
    there; None when there are none."""
    source, target = scenes
    src_joints, moved = joints
    src_backs = source.support_regions().backrests
    tgt_backs = target.support_regions().backrests
    cols = [k for k, r in enumerate(roles) if r in ("chest", "spine")]
    if not src_backs or not cols:
        return None
    off = np.zeros(src_part.shape, dtype=bool)
    slack = BACKREST_SLACK * scale
    for sp, rs in src_backs.items():
        tp = pm.get(sp)
        rt = tgt_backs.get(tp) if tp is not None else None
        for k in cols:
            m = src_part[:, k] == sp
            if not m.any():
                continue
            if rt is None:
                off[m, k] = True
                continue
            src_mesh, tgt_mesh = region_mesh(source, rs), region_mesh(target, rt)
            d_src = src_mesh.closest_points(np.asarray(src_joints[m, k], dtype=np.float32)).distance
            q = tgt_mesh.closest_points(np.asarray(moved[m, k], dtype=np.float32))
            loc = (np.asarray(moved[m, k], dtype=np.float64) - rt.center) @ rt.axes
            off[m, k] = (np.abs(loc[:, :2]) > rt.half_extent[:2] + slack).any(axis=1)
            normal = np.asarray(q.normal, dtype=np.float64)
            # Face normals of the region point toward the sitter (its mean normal does).
            normal *= np.where(normal @ rt.normal < 0.0, -1.0, 1.0)[:, None]
            snapped[m, k] = (
                np.asarray(q.point, dtype=np.float64)
                + normal * np.asarray(d_src, dtype=np.float64)[:, None]
            )
    return off if off.any() else None
