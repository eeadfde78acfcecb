"""Seat room: each seated frame's pelvis placed on the seat where the seated body fits.

A seated pelvis is a hard target of the whole-motion solve and the stance feet are pinned on
the floor: between the two, the thighs have no choice. On a seat much higher than the
source's (an office chair's sitter on a bar stool) a hip joint well inside the seat's edge
sends its thigh, bent down toward a foot on the floor, through the seat's rim; a pelvis far
back on a stool puts the lower back into its small backrest; a stool tucked under a counter
puts the thighs' tops into the counter's underside. The perch
(:func:`~manipret.retargeting.feet.perch_slide`) slides every seated frame by one amount,
limited by the frame already nearest the front edge, and the transferred pelvis moves about
the seat from frame to frame by more than that (13 cm on the demo's drafting stool between
its leaning back and its typing frames).

:func:`seat_room` therefore searches each seated frame's pelvis target along the seat, in the
seat's plane (the pelvis keeps its height above the seat), against the capsule body
(:mod:`manipret.body.capsules`) of the pose the solve will make there: the lower torso and
the pelvis girdle hung from the pelvis in the reference rotations, and each thigh
as the first bone of a two-bone leg from its hip joint to the foot's target (its stance
pin), the knee bent toward the reference pose's knee (the solve pulls toward that posture). It takes
the nearest place whose deepest overlap is least (a move must save :data:`SEAT_GAIN` of
it), within the seat region; the moves are held over :data:`SEAT_HOLD` around the frames
that need them and ramped in and out, so the pelvis glides.

The samples are the solver's own (capsules every ``MotionOptions.spacing``), not the
metric's.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from manipret.body.capsules import capsule_samples
from manipret.body.skeleton import Skeleton
from manipret.constants import DEFAULT_HEIGHT, PENETRATION_TOLERANCE
from manipret.report.volume import furniture_of, trusted_signed_distance
from manipret.retargeting.contacts import SourceContacts
from manipret.retargeting.feet import two_bone_knee
from manipret.retargeting.timing import _smooth_rows, hold_largest
from manipret.scene.scene import Scene

__all__ = ["SEAT_SEGMENTS", "seat_room", "seat_shifts"]

#: Body segments (keys of CAPSULE_RADII) whose capsules the seat room clears: the lower torso
#: and the pelvis girdle move with the pelvis, the thighs run from the hip joints to the knees
#: of two-bone legs. The spine and chest stay out: the solve bends them away from what they
#: meet (a reference trunk leaning into a counter's end panel was cleared by the solve, and
#: moving the pelvis for it put the lower back into the stool's backrest).
SEAT_SEGMENTS = ("pelvis", "hip", "thigh", "shin")
#: Longest move of the pelvis along the seat (m, at 1.75 m stature), each way.
MAX_SEAT_MOVE = 0.25
#: Step (m) of the moves searched.
SEAT_STEP = 0.01
#: Overlap (m, at 1.75 m stature) every frame is allowed: a thigh resting on the seat presses
#: into it a little.
SEAT_ALLOWANCE = 0.005
#: A moved pelvis must have its seat straight below it within this far (m, at 1.75 m
#: stature): it sits on the seat, not past its edge (a round stool's rim is inside its
#: region's rectangle).
SEAT_BELOW = 0.16
#: A move is taken when it leaves at most this share of the frame's overlap (beyond the
#: allowance).
SEAT_GAIN = 0.5
#: Overlap (m) the full move must save to be preferred over no move: ties go to the smaller.
MOVE_COST = 0.002
#: Time (s) over which a move is held around the frames that need it and ramped.
SEAT_HOLD = 0.3
#: (thigh, shin, foot) roles of each leg: the joints at the hip, the knee and the ankle.
_LEGS = (("left_thigh", "left_shin", "left_foot"), ("right_thigh", "right_shin", "right_foot"))


def seat_shifts(
    sk: Skeleton,
    pose: NDArray,
    ankles: NDArray,
    scene: Scene,
    direction: NDArray,
    region,
    spacing: float,
) -> NDArray[np.float64]:
    """Per frame, the move (m, signed, along ``direction (3,)``, a unit vector in the seat's
    plane) of the pelvis of ``pose (n, J, 3)`` (joint positions, the pelvis on its seated
    target) that frees its seated body: 0 when the capsules of :data:`SEAT_SEGMENTS` (samples
    every ``spacing`` m; the thighs those of two-bone legs from the hip joints to ``ankles
    (n, 2, 3)``, left and right, the knees bent toward the pose's knees; NaN for a foot
    without a target: that thigh is the pose's own) clear the furniture within
    :data:`SEAT_ALLOWANCE`; else the smallest move in :data:`SEAT_STEP` steps up to
    :data:`MAX_SEAT_MOVE` that keeps the pelvis within the seat ``region`` (or no farther
    out than it is) and over the seat (its surface within :data:`SEAT_BELOW` straight below
    the pelvis), and leaves the least deepest overlap, if that is at most :data:`SEAT_GAIN` of the unmoved one; 0
    otherwise. ``direction`` is the region's front (``region.axes[:, 1]``). Returns
    ``(n,)`` float64."""
    n = len(pose)
    furn = furniture_of(scene)
    out = np.zeros(n)
    if furn is None or n == 0:
        return out
    scale = sk.stature / DEFAULT_HEIGHT
    cs = capsule_samples(sk, spacing)
    keep = np.array([cs.segments[b] in SEAT_SEGMENTS for b in cs.bone])
    lengths = sk.bone_lengths()
    steps = np.arange(-MAX_SEAT_MOVE * scale, MAX_SEAT_MOVE * scale + 1e-9, SEAT_STEP)
    steps = steps[np.argsort(np.abs(steps), kind="stable")]  # 0, ±1 cm, ±2 cm, …
    pj = sk.role("pelvis")
    q = (pose[:, pj] - region.center) @ region.axes[:, :2]  # (n, 2) on the seat
    moved_q = q[:, None] + steps[None, :, None] * (direction @ region.axes[:, :2])  # (n, K, 2)
    inside = (
        (moved_q <= np.maximum(region.half_extent[:2], q)[:, None] + 1e-9)
        & (moved_q >= np.minimum(-region.half_extent[:2], q)[:, None] - 1e-9)
    ).all(axis=2)
    # ... and over the seat itself: its surface straight below the moved pelvis.
    seat_part = [p.name for p in furn.parts].index(scene.parts[region.part].name)
    origin = (pose[:, pj][:, None] + steps[None, :, None] * direction).reshape(-1, 3)
    down = np.tile([0.0, -1.0, 0.0], (len(origin), 1))
    hit = furn.raycast(origin.astype(np.float32), down.astype(np.float32),
                       max_distance=SEAT_BELOW * scale)  # fmt: skip
    over = (np.asarray(hit.part) == seat_part).reshape(n, len(steps))
    inside &= over | ~over[:, :1]  # a pelvis not over the seat already may stay so

    def excess(f: int, k: NDArray) -> NDArray:
        """Frame ``f``'s deepest overlap beyond the allowance after the moves ``steps[k]``."""
        cand = pose[f][None] + steps[k, None, None] * direction  # (K, J, 3)
        for side, (t, s, a) in enumerate(_LEGS):
            if not all(r in sk.roles for r in (t, s, a)) or np.isnan(ankles[f, side]).any():
                continue
            hj, kj, aj = sk.role(t), sk.role(s), sk.role(a)
            ankle = np.broadcast_to(ankles[f, side], (len(k), 3))
            bend = pose[f, kj] - pose[f, hj]  # toward the pose's own knee
            cand[:, kj] = two_bone_knee(
                cand[:, hj], ankle, float(lengths[kj]), float(lengths[aj]), bend
            )
            cand[:, aj] = ankle
        pts = cs.points(cand)[:, keep]  # (K, S, 3)
        sd, _ = trusted_signed_distance(furn, pts.reshape(-1, 3))
        depth = np.maximum(cs.radius[keep] - sd.reshape(pts.shape[:2]), 0.0).max(axis=1)
        return np.where(inside[f, k], np.maximum(depth - SEAT_ALLOWANCE * scale, 0.0), np.inf)

    every = np.arange(len(steps))
    for f in range(n):
        unmoved = excess(f, every[:1])[0]
        if unmoved <= PENETRATION_TOLERANCE:
            continue
        over = excess(f, every)
        cost = over + MOVE_COST * np.abs(steps) / (MAX_SEAT_MOVE * scale)
        k = int(np.argmin(cost))
        if over[k] <= SEAT_GAIN * unmoved:
            out[f] = steps[k]
    return out


def seat_room(
    sk: Skeleton,
    sc: SourceContacts,
    frame_targets: list,
    frame_refs: list,
    target: Scene,
    fps: float,
    spacing: float,
) -> NDArray[np.float64]:
    """Move each seated frame's pelvis target along the seat by :func:`seat_shifts`, held
    over :data:`SEAT_HOLD` around the frames that need it and ramped in and out (Gaussian),
    so the pelvis glides; in place: the ``pelvis`` targets of ``frame_targets`` (per frame
    ``(targets, priorities)``, keyed by role), the roots of ``frame_refs`` (per frame the
    reference ``(rotations (J, 4), root (3,))``) and ``sc.snapped``.

    The seated body is the reference pose hung from the pelvis target, its thighs those of
    two-bone legs to the frame's foot targets (the stance pins, where they are held). A frame
    whose back rests on a backrest (a ``chest`` or ``spine`` target) stays where it is: the
    back contact was placed from that pelvis. No move takes a pelvis past the seat region's
    front or back edge. The direction searched
    is the seat region's front (away from its backrest, or toward the task plane). Returns
    the move of every frame along it, ``(F,)`` m."""
    kp = sc.index("pelvis")
    n_frames = len(frame_targets)
    out = np.zeros(n_frames)
    seated = sc.seated() & np.array(["pelvis" in t for t, _ in frame_targets], dtype=bool)
    if kp < 0 or not seated.any():
        return out
    regions = {r.part: r for r in target.support_regions().seats}
    tgt_seat = sc.part_map.get(int(sc.part[seated, kp][0]))
    region = regions.get(tgt_seat) if tgt_seat is not None else None
    if region is None:
        return out
    d = np.asarray(region.front, dtype=np.float64)
    back = np.array([("chest" in t) or ("spine" in t) for t, _ in frame_targets], dtype=bool)
    idx = np.flatnonzero(seated & ~back)
    if not idx.size:
        return out
    rot = np.stack([np.asarray(frame_refs[f][0], dtype=np.float32) for f in idx])
    pel = np.stack([np.asarray(frame_targets[f][0]["pelvis"], dtype=np.float32) for f in idx])
    pose = sk.forward(rot, pel).astype(np.float64)
    ankles = np.full((len(idx), 2, 3), np.nan)
    for side, (_, _, a) in enumerate(_LEGS):
        for i, f in enumerate(idx):
            if a in frame_targets[f][0]:
                ankles[i, side] = frame_targets[f][0][a]
    out[idx] = seat_shifts(sk, pose, ankles, target, d, region, spacing)
    if not np.any(out):
        return out
    hold = max(1, int(round(SEAT_HOLD * fps)))
    frames = np.arange(n_frames)
    sigma = max(1.0, 0.5 * hold)
    smooth = _smooth_rows(hold_largest(out, hold)[:, None], frames, sigma)[:, 0]
    # Off a back contact's frames, ramped: those keep their pelvis.
    keep = np.clip(1.0 - 2.0 * _smooth_rows(back.astype(np.float64)[:, None], frames, sigma)[:, 0],
                   0.0, 1.0)  # fmt: skip
    smooth *= np.where(back, 0.0, keep)
    # Held and ramped, a move reaches frames that sat nearer the front already: none is
    # taken past the seat region's front or back edge.
    half = float(region.half_extent[1])
    for f in np.flatnonzero(smooth):
        targets, _ = frame_targets[f]
        at = np.asarray(targets.get("pelvis", frame_refs[f][1]), dtype=np.float64)
        c = float((at - region.center) @ d)
        smooth[f] = np.clip(smooth[f], min(-half, c) - c, max(half, c) - c)
        move = smooth[f] * d
        if "pelvis" in targets:
            targets["pelvis"] = np.asarray(targets["pelvis"], dtype=np.float64) + move
        r_rot, r_root = frame_refs[f]
        frame_refs[f] = (r_rot, np.asarray(r_root, dtype=np.float64) + move)
    sc.snapped[:, kp] += smooth[:, None] * d
    return smooth
