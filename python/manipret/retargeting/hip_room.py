"""Hip room: a seated pelvis tilted back where the reference's hip joints lie in the seat.

A seated pelvis is a hard target of the whole-motion solve at the source's distance from its
seat, and the feet are pinned: the thighs hang from the hip joints, whose height above the
seat is set by the pelvis's tilt. A capture that lands on its seat leaning forward pitches
its pelvis forward by 20-35°, which puts its hip joints 6-11 cm below the pelvis joint
instead of 1-7 cm (CMU 75_17 frames 22-26 and 61-64, 75_18 frames 16-17 and 49-50; their
thighs 1.6-5 cm inside the source's own seat). The whole-motion solve does tilt the pelvis
back there, but the tilt changes over a few frames and the time-difference terms hold it
back: the thigh capsule stayed 1.4-3.7 cm in the target seat on those frames, the deepest
overlap of all six CMU sits.

So before the solve, per frame within ``transition`` of a seated frame, the reference pelvis
is turned about the horizontal axis across the workplace (:func:`hip_room`) by the smallest
angle, at most :data:`MAX_TILT`, that lifts its hip joints to the thigh capsule's radius
(plus :data:`HIP_MARGIN`) above the seats, measured with the pelvis where the solve holds
it: at the seated pelvis target on seated frames (the transferred pelvis was 0.3-1.5 cm off
it on 75_17's landing), at the reference root elsewhere. Every joint below keeps its world
orientation (the trunk and the legs do not turn with it: only the pelvis segment tilts, and
the pelvis joint, the support contact, stays put; the joints the input never rotates, CMU's
``LHipJoint``, keep their local rotations, so the hip joints move with the pelvis). The
tilt is spread over time (a running maximum over :data:`TILT_RAMP`, then a Gaussian) so that
it rises before a landing and falls after a rise; the source motion whose frame-to-frame
changes the solve keeps is tilted alike (:func:`tilted`), or its time-difference terms would
pull the tilt back out.

Measured (branch sits18): 75_17's landing frame 23 needs 35-40° (at 30° its hips stayed
2.6 cm above the club armchair's seat against 4.9 cm; the thigh 1.3 cm deep); raising the
seated pelvis 5 mm where the tilt fell short failed the support goal of four synthetic cases
(their pelvis already 6-8 mm off its source distance).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from manipret.body.capsules import CAPSULE_RADII
from manipret.body.motion import Motion
from manipret.body.rotations import (
    quat_conjugate,
    quat_from_axis_angle,
    quat_multiply,
    quat_rotate,
)
from manipret.body.skeleton import Skeleton
from manipret.constants import DEFAULT_HEIGHT, UP
from manipret.report.volume import trusted_signed_distance
from manipret.retargeting.contacts import SourceContacts
from manipret.retargeting.legs import seat_parts
from manipret.retargeting.options import RetargetOptions
from manipret.retargeting.solve import kept_joints
from manipret.retargeting.timing import hold_largest, smooth_rows
from manipret.scene.scene import Scene

__all__ = ["hip_room", "tilted", "source_dynamics", "MAX_TILT", "TILT_STEP", "TILT_RAMP"]

#: Largest tilt (radians) of the pelvis segment.
MAX_TILT = float(np.radians(40.0))
#: Step (radians) of the tilts searched.
TILT_STEP = float(np.radians(2.5))
#: Half-width (s) over which a tilt is held (a running maximum) and eased in and out (a
#: Gaussian of half that): 4 frames at 30 fps put 75_17 -> piano bench's jerk over its goal.
TILT_RAMP = 0.2
#: A tilt is made only where it lifts the lowest hip joint at least this far (m).
MIN_GAIN = 0.01
#: The hip joints are lifted this far (m, at 1.75 m) beyond the thigh capsule's radius.
HIP_MARGIN = 0.005


def hip_room(
    sk: Skeleton,
    sc: SourceContacts,
    ref_rot: NDArray,
    ref_root: NDArray,
    target: Scene,
    forward: NDArray,
    fps: float,
    opt: RetargetOptions,
    rotations: NDArray,
) -> NDArray:
    """Tilt the reference pelvis of the frames within ``opt.transition`` s of a seated frame
    (``sc.seated()``) so that its hip joints clear the target's seats by the thigh capsule's
    radius (see the module's docstring). ``ref_rot (F, J, 4)`` local rotations and
    ``ref_root (F, 3)`` m are the reference poses, changed in place (rotations only);
    ``forward (3,)`` the workplace's; ``rotations (N, J, 4)``: the whole clip's source
    rotations, whose joints that never rotate (:func:`kept_joints`, with
    ``opt.keep_unassigned``) keep their local rotations. Returns the tilt of every frame
    ``(F,)`` radians."""
    keep = kept_joints(sk, rotations) if opt.keep_unassigned else ()
    legs = _thighs(sk)
    transition = opt.transition
    n = len(ref_rot)
    tilt = np.zeros(n)
    seats = seat_parts(target)
    seated = sc.seated()
    pelvis_is_root = "pelvis" in sk.roles and sk.role("pelvis") == 0
    if seats is None or not legs or not seated.any() or not pelvis_is_root:
        return tilt
    width = max(1, int(round(transition * fps)))
    near = hold_largest(seated.astype(np.float64), width) > 0
    axis = _axis(forward)
    scale = sk.stature / DEFAULT_HEIGHT
    clear = (CAPSULE_RADII["thigh"] + HIP_MARGIN) * scale
    idx = np.flatnonzero(near)
    pelvis = _pelvis_targets(sc, ref_root, seated)
    pos = _at_pelvis(sk.forward(ref_rot[idx], ref_root[idx]).astype(np.float64), pelvis[idx])
    tilt[idx] = _least_tilt(pos[:, 0], pos[:, legs], axis, seats, clear)
    width = max(1, int(round(TILT_RAMP * fps)))
    tilt = -smooth_rows(hold_largest(-tilt, width), np.arange(n), width / 2.0)[:, 0]
    _apply(sk, ref_rot, ref_root, tilt, axis, keep)
    return tilt


def _thighs(sk: Skeleton) -> list[int]:
    """The thigh joints (the hip joints' positions) of ``sk``'s legs."""
    return [sk.role(r) for r in ("left_thigh", "right_thigh") if r in sk.roles]


def _pelvis_chain(sk: Skeleton) -> NDArray[np.bool_]:
    """``(J,)`` bool: the joints between the root and a thigh joint (CMU's ``LHipJoint``).
    They turn with the pelvis, so that the hip joints rise as :func:`_least_tilt` assumes
    whatever :func:`kept_joints` found (nothing on a one-frame clip or with
    ``keep_unassigned`` off)."""
    out = np.zeros(len(sk), dtype=bool)
    for j in _thighs(sk):
        p = int(sk.parents[j])
        while p > 0:
            out[p] = True
            p = int(sk.parents[p])
    return out


def _pelvis_targets(sc: SourceContacts, ref_root: NDArray, seated: NDArray) -> NDArray:
    """``(F, 3)`` m: the seated pelvis target (``sc.snapped``) where ``seated (F,)``, the
    reference root elsewhere (the solve's soft pelvis target there)."""
    out = np.array(ref_root, dtype=np.float64, copy=True)
    c = sc.index("pelvis")
    out[seated] = sc.snapped[seated, c]
    return out


def _at_pelvis(pos: NDArray, pelvis: NDArray) -> NDArray:
    """Joint positions ``pos (n, J, 3)`` moved so that the root joint is at ``pelvis (n, 3)``."""
    return pos + (pelvis - pos[:, 0])[:, None]


def _axis(forward: NDArray) -> NDArray:
    """The horizontal unit axis ``(3,)`` across the workplace whose ``forward`` is given."""
    axis = np.cross(UP, np.asarray(forward, dtype=np.float64) * np.array([1.0, 0.0, 1.0]))
    return axis / max(float(np.linalg.norm(axis)), 1e-9)


def source_dynamics(sk: Skeleton, motion: Motion, tilt: NDArray, forward: NDArray,
                    keep: tuple[str, ...]) -> tuple[NDArray, NDArray]:  # fmt: skip
    """The source motion whose frame-to-frame changes the whole-motion solve keeps:
    ``(rotations (F, J, 4), roots (F, 3))`` of ``motion`` with its pelvis segment tilted by
    ``tilt (F,)`` radians as :func:`hip_room` tilts the reference (about the axis across the
    target workplace whose ``forward (3,)`` is given; ``keep`` joints keep their local
    rotations)."""
    rot = tilted(sk, motion.rotations, motion.root_positions, tilt, forward, keep)
    return rot, motion.root_positions


def tilted(sk: Skeleton, rot: NDArray, root: NDArray, tilt: NDArray, forward: NDArray,
           keep: tuple[str, ...] = ()) -> NDArray:  # fmt: skip
    """A copy of ``rot (F, J, 4)`` (with roots ``root (F, 3)``) with the pelvis segment
    tilted by ``tilt (F,)`` as :func:`hip_room` tilts the reference."""
    out = np.array(rot, copy=True)
    _apply(sk, out, np.asarray(root), np.asarray(tilt, dtype=np.float64), _axis(forward), keep)
    return out


def _least_tilt(root: NDArray, hips: NDArray, axis: NDArray, seats: Scene, clear: float) -> NDArray:
    """Per frame the backward tilt ``(n,)`` radians (negative about ``axis (3,)``, through
    ``root (n, 3)``: the pelvis's top goes back, hip joints in front of it rise) of the
    smallest size that puts every hip joint ``hips (n, L, 3)`` at least ``clear`` m from the
    ``seats``; 0 when they already are, or when no tilt up to :data:`MAX_TILT` lifts the
    lowest by :data:`MIN_GAIN` (a hip joint beside the pelvis joint, not in front of it,
    barely rises); the one that leaves them farthest when none clears."""
    n, legs = hips.shape[:2]
    grid = -np.arange(0.0, MAX_TILT + 1e-9, TILT_STEP)
    q = quat_from_axis_angle(np.broadcast_to(axis, (len(grid), 3)), grid)  # (G, 4)
    v = hips - root[:, None]
    turned = quat_rotate(q[:, None, None], v[None])  # (G, n, L, 3)
    pts = root[None, :, None] + turned
    sd, _ = trusted_signed_distance(seats, pts.reshape(-1, 3))
    low = np.minimum(sd.reshape(len(grid), n, legs).min(axis=2), clear)  # (G, n)
    out = np.zeros(n)
    for f in range(n):
        if low[0, f] >= clear or low[:, f].max() < low[0, f] + MIN_GAIN:
            continue
        out[f] = grid[int(np.argmax(low[:, f] >= low[:, f].max() - 1e-4))]
    return out


def _apply(sk: Skeleton, rot: NDArray, root: NDArray, tilt: NDArray, axis: NDArray,
           keep: tuple[str, ...]) -> None:  # fmt: skip
    """Turn the root joint of ``rot (F, J, 4)`` by ``tilt (F,)`` radians about the world
    ``axis (3,)``, in place; every other joint keeps its world orientation, except the
    ``keep`` joints, the joints between the root and the thighs (:func:`_pelvis_chain`) and
    end sites, which keep their local rotations (their first descendants that may turn take
    up the change)."""
    frames = np.flatnonzero(np.abs(tilt) > 1e-9)
    if not frames.size:
        return
    _, glob = sk.forward(rot[frames], root[frames], with_globals=True)
    glob = glob.astype(np.float64)
    q = quat_from_axis_angle(np.broadcast_to(axis, (len(frames), 3)), tilt[frames])
    new_glob = glob.copy()
    new_glob[:, 0] = quat_multiply(q, glob[:, 0])
    local = rot[frames].astype(np.float64)
    local[:, 0] = new_glob[:, 0]
    fixed = np.array(sk.end_sites, dtype=bool) | np.isin(sk.names, list(keep)) | _pelvis_chain(sk)
    changed = np.zeros(len(sk), dtype=bool)
    changed[0] = True
    for j in range(1, len(sk)):
        p = int(sk.parents[j])
        if not changed[p]:
            continue
        if fixed[j]:
            new_glob[:, j] = quat_multiply(new_glob[:, p], local[:, j])
            changed[j] = True
        else:
            local[:, j] = quat_multiply(quat_conjugate(new_glob[:, p]), glob[:, j])
    local /= np.linalg.norm(local, axis=-1, keepdims=True)
    rot[frames] = local.astype(rot.dtype)
