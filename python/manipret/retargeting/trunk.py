"""Trunk room: a seated pelvis placed where the trunk fits, and back contacts the trunk can hold.

A seated pelvis is a hard target of the whole-motion solve, and the trunk hangs from it in
the posture of the reference: when the target furniture leaves no room for the trunk above
that spot (a stool tucked under a counter, a bar stool whose small backrest stands where the
source's reclined backrest let the trunk lean), no collision term can free it — the pelvis
wins, and a capsule that starts more than halfway through a thin part is pushed out of its
far side. Two steps, before the solve:

* :func:`trunk_room` (``RetargetOptions.trunk_room``, on by default): per seated frame,
  the pelvis target (and the reference root) slides back against the workplace's forward
  axis, at most :data:`MAX_ROOM`, within the target seat region, to where the reference
  trunk (the reference rotations hung from the pelvis target) clears the furniture — back
  from a counter's or a standing table's edge (synth_mouse: a stool under a standing
  table's top, the pelvis capsule 2.4 cm in its underside on every frame, freed by 5.6 cm);
  the slide is spread over time so the pelvis never jumps. The reference trunk is a poor
  guess of the solved one, so the slide is short and one-way: sliding forward (off a small
  backrest) cost a joint-jump goal on 75_17 → bar stool and a support goal on
  synth_handling, and 14 cm back on 75_17 → piano bench lost the seat on half its frames
  (the solve bends the trunk away from a table edge it meets; it cannot free a pelvis
  tucked under one);
* :func:`hold_backs`: a back on a backrest (``chest``, ``spine``) is held where the trunk can
  reach it from the pelvis target: on the plane at its source distance in front of the
  target backrest, at its source distance from the pelvis; a back that cannot reach the
  backrest there (above a small backrest's top, or too far from it) is sacrificed. The
  descriptor-transferred targets were inconsistent with the pelvis by up to 17 cm (the
  chest 12–20 cm from the pelvis target instead of 30 cm), and a hard target the skeleton
  cannot meet pulls the trunk through the backrest.

The samples are the solver's own (capsules every ``MotionOptions.spacing``), not the metric's.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from manipret.body.capsules import capsule_samples
from manipret.body.skeleton import Skeleton
from manipret.constants import DEFAULT_HEIGHT, PENETRATION_TOLERANCE
from manipret.report.volume import furniture_of, trusted_signed_distance
from manipret.retargeting.contacts import (
    BACKREST_SLACK,
    SourceContacts,
    keep_seat_height,
)
from manipret.retargeting.hysteresis import MAX_GAP, MIN_HOLD, frames_of, runs, steady
from manipret.retargeting.parts import region_mesh
from manipret.retargeting.timing import hold_largest, smooth_rows
from manipret.scene.scene import Scene

__all__ = ["TRUNK_SEGMENTS", "trunk_room", "room_shifts", "hold_backs"]

#: Body segments (keys of CAPSULE_RADII) whose capsules the trunk room clears: the trunk,
#: head and thighs hang from the pelvis; arms follow the hands and lower legs the feet.
TRUNK_SEGMENTS = ("pelvis", "hip", "spine", "chest", "neck", "head", "shoulder", "thigh")
#: Of those, the segments that rest on the seat: their overlap with the seat part counts only
#: where a slide makes it deeper (a slide on the seat does not lift them).
SITTING_SEGMENTS = ("pelvis", "hip", "thigh")
#: Longest slide of the pelvis (m, at 1.75 m stature), back only.
MAX_ROOM = 0.06
#: Step (m) of the slides searched.
ROOM_STEP = 0.01
#: The slid pelvis stays this far (m, at 1.75 m stature) inside the seat region's edges (or
#: where it was, when the target already lies nearer an edge).
ROOM_EDGE = 0.02
#: A slide is taken when it leaves at most this share of the frame's overlap.
ROOM_GAIN = 0.5
#: A back is held on the backrest only where the trunk's tilt from the vertical (pelvis to
#: the joint) changes from the source's by at most this (rad): a pelvis on a seat's front
#: edge reaches a backrest only lying back.
MAX_LEAN_CHANGE = np.radians(30.0)
#: A back is held only where a point at its distances from the backrest and from the pelvis
#: target is found within this (m, at 1.75 m stature) of both.
BACK_FIT = 0.01
#: Frames (s) over which the slide is held around the frames that need it and ramped.
ROOM_HOLD = 0.3


def room_shifts(
    sk: Skeleton,
    rotations: NDArray,
    pelvis: NDArray,
    scene: Scene,
    forward: NDArray,
    seat_region,
    spacing: float,
    lean: NDArray[np.bool_] | None = None,
) -> NDArray[np.float64]:
    """Per frame, the slide (m, ≤ 0, along the horizontal ``forward``) of the pelvis target
    ``pelvis (n, 3)`` that frees the trunk of a pose with ``rotations (n, J, 4)`` hung from
    it: 0 when its trunk capsules (:data:`TRUNK_SEGMENTS`, samples every ``spacing`` m) clear
    the furniture (within the tolerance); else the smallest slide back in :data:`ROOM_STEP`
    steps, within :data:`MAX_ROOM` and inside ``seat_region`` (:data:`ROOM_EDGE`), that
    leaves the least overlap (summed over the samples), if it leaves at most
    :data:`ROOM_GAIN` of the overlap; 0 otherwise. On frames ``lean (n,)`` (a back resting
    on a backrest: :func:`hold_backs` holds it there) the seat part does not count: the back
    stays on the backrest, the trunk leans less (only a slide deeper into it counts). Returns ``(n,)`` float64."""
    n = len(pelvis)
    furn = furniture_of(scene)
    if furn is None or n == 0:
        return np.zeros(n)
    scale = sk.stature / DEFAULT_HEIGHT
    fwd = np.asarray(forward, dtype=np.float64) * np.array([1.0, 0.0, 1.0])
    fwd /= max(float(np.linalg.norm(fwd)), 1e-9)
    cs = capsule_samples(sk, spacing)
    keep = np.array([cs.segments[b] in TRUNK_SEGMENTS for b in cs.bone])
    pj = sk.role("pelvis")
    pos = sk.forward(
        np.asarray(rotations, dtype=np.float32), np.zeros((n, 3), dtype=np.float32)
    ).astype(np.float64)
    pos += (np.asarray(pelvis, dtype=np.float64) - pos[:, pj])[:, None]
    pts = cs.points(pos)[:, keep]  # (n, S, 3)
    rad = cs.radius[keep]
    steps = -np.arange(0.0, MAX_ROOM * scale + 1e-9, ROOM_STEP)  # 0, −1 cm, −2 cm, …
    moved = pts[:, None] + steps[None, :, None, None] * fwd  # (n, K, S, 3)
    sd, cp = trusted_signed_distance(furn, moved.reshape(-1, 3))
    over = np.maximum(rad - sd.reshape(moved.shape[:3]), 0.0)  # (n, K, S)
    # What sits on the seat (pelvis, hips, thighs) overlaps it by its height, which no slide
    # frees, and a back resting on a backrest stays there (see ``lean``): with the seat part
    # those count only where a slide sinks them deeper (hips slid into a low backrest).
    sits = np.isin([cs.segments[b] for b in cs.bone[keep]], SITTING_SEGMENTS)
    lean_n = np.zeros(n, dtype=bool) if lean is None else np.asarray(lean, dtype=bool)
    on_seat = np.array([p.name for p in furn.parts]) == scene.parts[seat_region.part].name
    on_seat = on_seat[np.asarray(cp.part).reshape(moved.shape[:3])]
    excess = np.maximum(over - over[:, :1], 0.0)  # deeper than unslid
    over = np.where(on_seat & (sits[None, None, :] | lean_n[:, None, None]), excess, over)
    depth = over.sum(axis=2)  # (n, K)
    # Inside the seat region: the pelvis's in-plane coordinates after each slide.
    q = (np.asarray(pelvis, dtype=np.float64) - seat_region.center) @ seat_region.axes[:, :2]
    dq = fwd @ seat_region.axes[:, :2]
    lim = np.maximum(seat_region.half_extent[:2] - ROOM_EDGE * scale, np.abs(q))  # (n, 2)
    inside = (np.abs(q[:, None] + steps[None, :, None] * dq) <= lim[:, None] + 1e-9).all(axis=2)
    depth = np.where(inside, depth, np.inf)
    out = np.zeros(n)
    base = depth[:, 0]
    for f in np.flatnonzero(base > PENETRATION_TOLERANCE):
        best = float(depth[f].min())
        if not best <= ROOM_GAIN * base[f]:
            continue
        k = int(np.flatnonzero(depth[f] <= best + 1e-4)[0])  # the smallest slide that does
        out[f] = steps[k]
    return out


def trunk_room(
    sk: Skeleton,
    sc: SourceContacts,
    ref_rot: NDArray,
    ref_root: NDArray,
    target: Scene,
    forward: NDArray,
    fps: float,
    spacing: float,
) -> NDArray[np.float64]:
    """Slide the seated pelvis targets (``sc.snapped``) and the reference roots ``ref_root
    (F, 3)`` in place along ``forward`` (horizontal) by :func:`room_shifts` of the reference
    rotations ``ref_rot (F, J, 4)`` hung from the targets; held over :data:`ROOM_HOLD` around
    the frames that need it and ramped in and out (Gaussian), so the pelvis glides. Returns
    the slide of every frame, ``(F,)`` m."""
    kp = sc.index("pelvis")
    n_frames = len(ref_root)
    seated = sc.seated()
    regions = {r.part: r for r in target.support_regions().seats}
    if kp < 0 or not seated.any():
        return np.zeros(n_frames)
    tgt_seat = sc.part_map.get(int(sc.part[seated, kp][0]))
    region = regions.get(tgt_seat) if tgt_seat is not None else None
    if region is None:
        return np.zeros(n_frames)
    fwd = np.asarray(forward, dtype=np.float64) * np.array([1.0, 0.0, 1.0])
    fwd /= max(float(np.linalg.norm(fwd)), 1e-9)
    shift = np.zeros(n_frames)
    idx = np.flatnonzero(seated)
    lean = np.zeros(n_frames, dtype=bool)
    if sc.target_backrests:
        for k, r in enumerate(sc.roles):
            if r in ("chest", "spine"):
                lean |= sc.near[:, k] & np.isin(sc.part[:, k], list(sc.backrests))
    shift[idx] = room_shifts(
        sk, ref_rot[idx], sc.snapped[idx, kp], target, fwd, region, spacing, lean[idx]
    )
    if not np.any(shift):
        return shift
    hold = max(1, int(round(ROOM_HOLD * fps)))
    smooth = smooth_rows(
        hold_largest(shift, hold)[:, None], np.arange(n_frames), max(1.0, 0.5 * hold)
    )[:, 0]  # fmt: skip
    before = sc.snapped[:, kp].copy()
    sc.snapped[:, kp] += smooth[:, None] * fwd
    lift = np.zeros_like(before)
    lift[idx] = keep_seat_height(target, region, before[idx], sc.snapped[idx, kp])
    sc.snapped[:, kp] += lift
    ref_root += smooth[:, None] * fwd + lift
    return smooth


def _on_both(x, mesh, normal, d, pel, length, rounds: int = 6) -> NDArray:
    """Points ``x (n, 3)`` moved in turn onto their distance ``d (n,)`` from the region
    ``mesh`` (along its face normals, turned toward the sitter, ``normal``) and onto the
    sphere of radius ``length (n,)`` around ``pel (n, 3)``: a curved backrest (an armchair's
    shell) is not its mean plane."""
    for _ in range(rounds):
        q = mesh.closest_points(x.astype(np.float32))
        nrm = np.asarray(q.normal, dtype=np.float64)
        nrm *= np.where(nrm @ normal < 0.0, -1.0, 1.0)[:, None]
        x = np.asarray(q.point, dtype=np.float64) + nrm * d[:, None]
        v = x - pel
        x = pel + v * (length / np.maximum(np.linalg.norm(v, axis=1), 1e-9))[:, None]
    return x


def _tilt(v: NDArray) -> NDArray:
    """Angle (rad) of each ``v (n, 3)`` from the vertical."""
    return np.arccos(np.clip(v[:, 1] / np.maximum(np.linalg.norm(v, axis=1), 1e-9), -1.0, 1.0))


def hold_backs(
    sk: Skeleton, sc: SourceContacts, src_pos: NDArray, target: Scene, fps: float | None = None
) -> None:
    """Back contacts on a backrest (``chest``, ``spine``) placed where the trunk reaches them
    from the pelvis target, in place (``sc.snapped``, ``sc.off_backrest``): on the plane at
    the joint's distance in front of the target backrest region (its current target's), on
    the circle of the joint's source distance from the source pelvis around the pelvis
    target, nearest its current target. A back whose circle misses that plane, whose trunk
    would tilt by more than :data:`MAX_LEAN_CHANGE` from the source's, that cannot be at both
    distances within :data:`BACK_FIT` (a curved backrest: the plane is refined on the
    region's surface, :func:`_on_both`), or whose point lies off the backrest region
    (beyond :data:`~manipret.retargeting.contacts.BACKREST_SLACK` of its edges), is marked
    off the backrest (sacrificed). ``src_pos (F, J, 3)`` are the source joints. With ``fps``
    (frames/s), the held frames then get temporal hysteresis (:func:`_steady_backs`)."""
    kp = sc.index("pelvis")
    backs = target.support_regions().backrests
    if kp < 0 or not backs:
        return
    scale = sk.stature / DEFAULT_HEIGHT
    off = (
        sc.off_backrest.copy()
        if sc.off_backrest is not None
        else np.zeros(sc.near.shape, dtype=bool)
    )  # fmt: skip
    src_backs = set(sc.backrests)
    pelvis_src = np.asarray(src_pos[:, sk.role("pelvis")], dtype=np.float64)
    for k, r in enumerate(sc.roles):
        if r not in ("chest", "spine"):
            continue
        m = np.isin(sc.part[:, k], list(src_backs)) & sc.near[:, k] & ~off[:, k]
        for sp in {int(p) for p in sc.part[m, k]}:
            tp = sc.part_map.get(sp)
            rt = backs.get(tp) if tp is not None else None
            rows = np.flatnonzero(m & (sc.part[:, k] == sp))
            if rt is None:
                off[rows, k] = True
                continue
            cur = sc.snapped[rows, k]
            d = np.asarray(
                region_mesh(target, rt).closest_points(cur.astype(np.float32)).distance,
                dtype=np.float64,
            )
            length = np.linalg.norm(
                np.asarray(src_pos[rows, sc.joints[k]], dtype=np.float64) - pelvis_src[rows],
                axis=1,
            )
            pel = sc.snapped[rows, kp]
            n = rt.normal
            h = (pel - rt.center) @ n - d  # pelvis height over the plane
            rho2 = length**2 - h**2
            ok = rho2 > 0.0
            centre = pel - h[:, None] * n
            flat = cur - ((cur - rt.center) @ n - d)[:, None] * n  # current target on the plane
            u = flat - centre
            u -= (u @ n)[:, None] * n
            norm = np.linalg.norm(u, axis=1)
            u = np.where(norm[:, None] > 1e-9, u / np.maximum(norm, 1e-9)[:, None], rt.axes[:, 1])
            new = _on_both(
                centre + np.sqrt(np.maximum(rho2, 0.0))[:, None] * u, region_mesh(target, rt),
                rt.normal, d, pel, length,
            )  # fmt: skip
            got = np.asarray(
                region_mesh(target, rt).closest_points(new.astype(np.float32)).distance,
                dtype=np.float64,
            )
            ok &= np.abs(got - d) <= BACK_FIT * scale
            ok &= np.abs(np.linalg.norm(new - pel, axis=1) - length) <= BACK_FIT * scale
            src_dir = np.asarray(src_pos[rows, sc.joints[k]], dtype=np.float64) - pelvis_src[rows]
            ok &= np.abs(_tilt(new - pel) - _tilt(src_dir)) <= MAX_LEAN_CHANGE
            loc = (new - rt.center) @ rt.axes
            ok &= (np.abs(loc[:, :2]) <= rt.half_extent[:2] + BACKREST_SLACK * scale).all(axis=1)
            sc.snapped[rows[ok], k] = new[ok]
            off[rows[~ok], k] = True
    if fps is not None:
        _steady_backs(sk, sc, off, src_backs, src_pos, fps)
    sc.off_backrest = off if off.any() else None


def _steady_backs(
    sk: Skeleton, sc: SourceContacts, off: NDArray, src_backs: set[int], src_pos: NDArray,
    fps: float,
) -> None:  # fmt: skip
    """Temporal hysteresis of the back contacts held on a backrest, in place (``off (F, C)
    bool``, ``sc.snapped``): per back column, a gap of at most
    :data:`~manipret.retargeting.hysteresis.MAX_GAP` between held frames on one source
    backrest, where the joint stays near it, is held too, its targets interpolated linearly
    between the gap's ends, when every interpolated target stays reachable (at its source
    distance from the frame's pelvis target within :data:`BACK_FIT`); where a back is still
    lost and regained within one run of source contact, it is let go on the gap and
    :data:`~manipret.retargeting.hysteresis.MIN_HOLD` either side (which frames pass the
    checks above moved with 1-5 mm of the pelvis target: synth_writing's back, held on frames
    30-40 and dropped at 41, jerk x3.17 of the source; x1.06 let go there; bounded, so a
    part of a clip decides as the whole clip); then a held run shorter than MIN_HOLD is let
    go (sacrificed). ``src_pos (F, J, 3)`` are the source joints (m)."""
    min_f, gap_f = frames_of(MIN_HOLD, fps), frames_of(MAX_GAP, fps)
    kp, n = sc.index("pelvis"), len(off)
    fit = BACK_FIT * sk.stature / DEFAULT_HEIGHT
    pelvis_src = np.asarray(src_pos[:, sk.role("pelvis")], dtype=np.float64)
    for k, r in enumerate(sc.roles):
        if r not in ("chest", "spine"):
            continue
        on = np.isin(sc.part[:, k], list(src_backs)) & sc.near[:, k]
        held = on & ~off[:, k]
        for a, b in runs(~held):
            if not (0 < a and b < n and b - a <= gap_f and on[a:b].all()):
                continue
            if np.any(sc.part[a - 1 : b + 1, k] != sc.part[a - 1, k]):
                continue
            t = ((np.arange(a, b) - (a - 1)) / (b - a + 1.0))[:, None]
            new = (1.0 - t) * sc.snapped[a - 1, k] + t * sc.snapped[b, k]
            length = np.linalg.norm(src_pos[a:b, sc.joints[k]] - pelvis_src[a:b], axis=1)
            if np.all(np.abs(np.linalg.norm(new - sc.snapped[a:b, kp], axis=1) - length) <= fit):
                sc.snapped[a:b, k] = new
                held[a:b] = True
        let_go = np.zeros(n, dtype=bool)
        for a, b in runs(on):  # lost and regained within one source contact
            for g0, g1 in runs(~held[a:b]):
                if 0 < g0 and g1 < b - a:
                    let_go[a + max(0, g0 - min_f) : a + min(b - a, g1 + min_f)] = True
        held &= ~let_go
        off[:, k] = on & ~steady(held, min_f) | off[:, k] & ~on
