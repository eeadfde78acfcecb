"""Per-motion kinematic metrics in pure NumPy: bone lengths, joint limits, foot sliding,
jerk, and penetration from signed distances you measured. Vectorised over frames; metres,
radians, seconds; ``F`` frames, ``J`` joints, ``K`` points.

Thresholds (keyword arguments, defaults here):

* sliding: a planted foot slides when it moves horizontally more than
  :data:`SLIDE_SPEED` = 0.3 m/s, i.e. 1 cm per frame at 30 fps;
* joint limits: an Euler angle violates its box when it is more than
  :data:`LIMIT_TOLERANCE` = 1e-4 rad outside (float32 round-off stays far below);
* penetration: a frame penetrates when some point is deeper than
  :data:`manipret.constants.PENETRATION_TOLERANCE` = 1 mm.

Stance (which foot is planted) is :func:`manipret.body.points.foot_contacts`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from manipret.body.points import STANCE_HEIGHT, as_positions, check_fps, foot_tracks
from manipret.body.rotations import limits_euler
from manipret.body.skeleton import Skeleton
from manipret.constants import PENETRATION_TOLERANCE
from manipret.errors import InputError

__all__ = [
    "SLIDE_SPEED",
    "LIMIT_TOLERANCE",
    "bone_length_errors",
    "bone_length_error",
    "LimitViolations",
    "joint_limit_violations",
    "FootSliding",
    "foot_sliding",
    "jerk",
    "mean_jerk",
    "jerk_ratio",
    "Penetration",
    "penetration",
]

SLIDE_SPEED = 0.3  # m/s horizontal = 1 cm/frame at 30 fps
LIMIT_TOLERANCE = 1e-4  # rad

F64 = NDArray[np.float64]


def _array(x: ArrayLike, name: str, ndim: int, last: int | None = None) -> F64:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != ndim or (last is not None and a.shape[-1] != last):
        want = ", ".join(["F", "J", "K"][: ndim - 1] + [str(last) if last else "C"])
        raise InputError(f"{name}: shape {a.shape}, expected ({want})")
    return a


# ----------------------------------------------------------------------------- skeleton


def bone_length_errors(skeleton: Skeleton, positions: ArrayLike) -> F64:
    """Per-frame bone-length error.

    Parameters
    ----------
    skeleton : gives the rest length of every bone (``|offsets[j]|``).
    positions : (F, J, 3) or (J, 3) world joint positions, metres.

    Returns ``(F,)`` float64, per frame the largest ``| |p_j − p_parent(j)| − |offset_j| |``, metres.
    """
    p = as_positions(skeleton, positions)
    child = np.nonzero(skeleton.parents >= 0)[0]
    if len(child) == 0:
        return np.zeros(len(p))
    length = np.linalg.norm(p[:, child] - p[:, skeleton.parents[child]], axis=-1)
    rest = np.linalg.norm(skeleton.offsets[child].astype(np.float64), axis=-1)
    return np.abs(length - rest).max(axis=1)


def bone_length_error(skeleton: Skeleton, positions: ArrayLike) -> float:
    """Largest bone-length error over all frames and bones, metres (see :func:`bone_length_errors`)."""
    e = bone_length_errors(skeleton, positions)
    return float(e.max()) if len(e) else 0.0


@dataclass
class LimitViolations:
    """Joint-limit violations of a motion.

    count : number of (frame, joint, axis) Euler angles outside their box by more than the tolerance.
    max_excess : largest excess over all of them, radians (0 when none).
    per_frame : (F,) int, violations per frame.
    worst_joint : name of the joint with the largest excess (``None`` when none).
    """

    count: int
    max_excess: float
    per_frame: NDArray[np.int64]
    worst_joint: str | None


def joint_limit_violations(
    skeleton: Skeleton, rotations: ArrayLike, *, tolerance: float = LIMIT_TOLERANCE
) -> LimitViolations:
    """Count joint-limit violations.

    Parameters
    ----------
    skeleton : its ``lower`` / ``upper`` (J, 3) boxes on ``(x, y, z)`` Euler angles, radians.
    rotations : (F, J, 4) or (J, 4) local rotations, xyzw.
    tolerance : radians an angle may be outside its box before it counts.

    The angles are :func:`manipret.body.rotations.limits_euler` of the rotations
    (``R = Rz(z)·Ry(y)·Rx(x)``), the convention the core's clamp uses.
    """
    q = np.asarray(rotations, dtype=np.float64)
    if q.ndim == 2:
        q = q[None]
    if q.ndim != 3 or q.shape[1:] != (len(skeleton), 4):
        raise InputError(
            f"rotations: shape {np.shape(rotations)}, expected (F, {len(skeleton)}, 4)"
        )
    e = limits_euler(q)  # (F, J, 3)
    lo = skeleton.lower.astype(np.float64)
    hi = skeleton.upper.astype(np.float64)
    excess = np.maximum(lo - e, 0.0) + np.maximum(e - hi, 0.0)
    bad = excess > tolerance
    count = int(bad.sum())
    if count == 0:
        return LimitViolations(0, 0.0, np.zeros(len(q), dtype=np.int64), None)
    per_joint = excess.max(axis=(0, 2))
    return LimitViolations(
        count,
        float(excess.max()),
        bad.sum(axis=(1, 2)).astype(np.int64),
        skeleton.names[int(np.argmax(per_joint))],
    )


# ----------------------------------------------------------------------------- feet


@dataclass
class FootSliding:
    """Foot sliding over stance frames.

    ratio : sliding stance frames / stance frames (0 when there is no stance frame); a stance
        frame slides when one of its planted feet moves more than the threshold.
    mean_slide : mean horizontal displacement of planted feet, metres per frame.
    max_slide : largest horizontal displacement of a planted foot, metres per frame.
    stance_frames : number of frames with at least one planted foot.
    stance : (F, 2) bool, planted feet (left, right).
    slide : (F, 2) float64, horizontal displacement of each foot since the previous frame, m.
    threshold : metres per frame above which a planted foot slides.
    """

    ratio: float
    mean_slide: float
    max_slide: float
    stance_frames: int
    stance: NDArray[np.bool_]
    slide: F64
    threshold: float


def foot_sliding(
    positions: ArrayLike,
    skeleton: Skeleton,
    floor: float | None = 0.0,
    fps: float = 30.0,
    *,
    stance: ArrayLike | None = None,
    height: float = STANCE_HEIGHT,
    slide_speed: float = SLIDE_SPEED,
) -> FootSliding:
    """Foot sliding of a motion.

    Parameters
    ----------
    positions : (F, J, 3) world joint positions, metres.
    floor : floor height, metres (``None``: the lowest joint of the motion).
    fps : frames per second.
    stance : (F, 2) bool planted feet. To judge a retargeted motion pass the source's,
        ``foot_contacts(source_positions, ...)``: where the input plants a foot the output must
        not slide. By default, the feet of ``positions`` within ``height`` of the floor
        (height only: a foot on the floor that moves is what sliding is).
    slide_speed : m/s; a planted foot slides when it moves more than ``slide_speed / fps``
        metres horizontally in one frame (default 1 cm/frame at 30 fps).
    """
    p = as_positions(skeleton, positions)
    fps = check_fps(fps)
    h, slide = foot_tracks(skeleton, p, floor)
    if stance is None:
        st = h < height
    else:
        st = np.asarray(stance, dtype=bool)
        if st.shape != (len(p), 2):
            raise InputError(f"stance: shape {st.shape}, expected ({len(p)}, 2)")
    st = st.copy()
    st[0] = False  # no displacement is defined at the first frame
    threshold = slide_speed / fps
    frames = st.any(axis=1)
    sliding = (st & (slide > threshold)).any(axis=1)
    n = int(frames.sum())
    planted = slide[st]
    return FootSliding(
        ratio=float(sliding.sum() / n) if n else 0.0,
        mean_slide=float(planted.mean()) if planted.size else 0.0,
        max_slide=float(planted.max()) if planted.size else 0.0,
        stance_frames=n,
        stance=st,
        slide=slide,
        threshold=threshold,
    )


# ----------------------------------------------------------------------------- smoothness


def jerk(positions: ArrayLike, fps: float) -> F64:
    """Jerk magnitude by third finite differences.

    Parameters
    ----------
    positions : (F, J, 3) world joint positions, metres (any (F, ..., 3) works).
    fps : frames per second.

    Returns ``(F − 3, J)`` float64, ``|d³p/dt³|`` in m/s³ (empty when F < 4).
    """
    p = np.asarray(positions, dtype=np.float64)
    if p.ndim < 2 or p.shape[-1] != 3:
        raise InputError(f"positions: shape {p.shape}, expected (F, J, 3)")
    fps = check_fps(fps)
    if len(p) < 4:
        return np.zeros((0, *p.shape[1:-1]))
    d3 = p[3:] - 3.0 * p[2:-1] + 3.0 * p[1:-2] - p[:-3]
    return np.linalg.norm(d3, axis=-1) * fps**3


def mean_jerk(positions: ArrayLike, fps: float) -> float:
    """Mean jerk magnitude over frames and joints, m/s³ (NaN when F < 4)."""
    j = jerk(positions, fps)
    return float(j.mean()) if j.size else math.nan


def jerk_ratio(positions: ArrayLike, source_positions: ArrayLike, fps: float) -> float:
    """Mean jerk of ``positions`` over the mean jerk of ``source_positions`` (both (F, J, 3)).

    1 means as smooth as the input. NaN when there are fewer than 4 frames; when the source
    is still (mean jerk below 0.01 m/s³, float32 round-off times fps³), 1 if the output is
    still too, else ``inf``.
    """
    a = mean_jerk(positions, fps)
    b = mean_jerk(source_positions, fps)
    if math.isnan(a) or math.isnan(b):
        return math.nan
    still = 0.01  # m/s³; real motion is in the 10–1000 range
    if b < still:
        return 1.0 if a < still else math.inf
    return a / b


# ----------------------------------------------------------------------------- penetration (given distances)


@dataclass
class Penetration:
    """Body penetration into furniture.

    max_depth : deepest point over all frames, metres (0 when nothing is inside).
    frame_ratio : frames with a point deeper than the threshold / frames.
    frames : number of such frames.
    depth : (F,) float64, per frame the deepest point, metres (0 when outside).
    threshold : metres, the depth from which a frame counts.
    """

    max_depth: float
    frame_ratio: float
    frames: int
    depth: F64
    threshold: float


def penetration(signed_distance: ArrayLike, *, depth: float = PENETRATION_TOLERANCE) -> Penetration:
    """Penetration from signed distances.

    Parameters
    ----------
    signed_distance : (F, K) signed distance of K body points (e.g. :func:`body_points`) to the
        furniture surfaces, metres, negative inside.
    depth : a frame penetrates when some point is deeper than ``depth`` metres.
    """
    d = _array(signed_distance, "signed_distance", 2)
    if not np.isfinite(d).all():
        raise InputError("signed_distance: contains NaN or Inf")
    per_frame = np.maximum(-d.min(axis=1), 0.0) if d.shape[1] else np.zeros(len(d))
    n = int((per_frame > depth).sum())
    return Penetration(
        max_depth=float(per_frame.max()) if len(d) else 0.0,
        frame_ratio=n / len(d) if len(d) else 0.0,
        frames=n,
        depth=per_frame,
        threshold=depth,
    )
