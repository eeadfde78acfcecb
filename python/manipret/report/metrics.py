"""Quality metrics of a retargeted motion (DESIGN.md §3.7), in pure NumPy.

One module, used by the tests, the benchmarks and the report that ``retarget`` returns and the
CLI writes as JSON. Every function is vectorised over frames. Units: metres, radians, seconds;
``F`` frames, ``J`` joints, ``K`` body sample points, ``C`` contacts.

Thresholds (all keyword arguments, defaults here):

* stance: a foot is planted when its lowest joint (ankle or toe) is less than
  :data:`STANCE_HEIGHT` = 5 cm above the floor and, when a speed limit is asked, moves
  horizontally slower than :data:`STANCE_SPEED` = 0.5 m/s;
* sliding: a planted foot slides when it moves horizontally more than
  :data:`SLIDE_SPEED` = 0.3 m/s, i.e. 1 cm per frame at 30 fps (``SLIDE_SPEED / fps`` metres
  per frame at other rates);
* penetration: a frame penetrates when some body point is deeper than
  :data:`manipret.constants.PENETRATION_TOLERANCE` = 1 mm inside the furniture;
* joint limits: an Euler angle violates its box when it is more than
  :data:`LIMIT_TOLERANCE` = 1e-4 rad outside (float32 round-off stays far below).

The goals of issue 5 are in :data:`GOALS`; :meth:`QualityReport.goals` checks them.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from manipret.body.rotations import limits_euler
from manipret.body.skeleton import Skeleton
from manipret.constants import PENETRATION_TOLERANCE
from manipret.errors import InputError
from manipret.io.atomic import atomic_write

__all__ = [
    "STANCE_HEIGHT",
    "STANCE_SPEED",
    "SLIDE_SPEED",
    "LIMIT_TOLERANCE",
    "GOALS",
    "bone_length_errors",
    "bone_length_error",
    "LimitViolations",
    "joint_limit_violations",
    "foot_joints",
    "foot_contacts",
    "FootSliding",
    "foot_sliding",
    "jerk",
    "mean_jerk",
    "jerk_ratio",
    "Penetration",
    "penetration",
    "body_points",
    "body_point_joints",
    "ContactError",
    "contact_error",
    "QualityReport",
]

STANCE_HEIGHT = 0.05  # m above the floor
STANCE_SPEED = 0.5  # m/s, horizontal
SLIDE_SPEED = 0.3  # m/s horizontal = 1 cm/frame at 30 fps
LIMIT_TOLERANCE = 1e-4  # rad

#: Goals of issue 5: name → (report field, upper bound, unit).
GOALS: dict[str, tuple[str, float, str]] = {
    "kept_manipulation_contacts": ("contact_error_manipulation_max", 0.005, "m"),
    "kept_support_contacts": ("contact_error_support_max", 0.01, "m"),
    # "penetration ≤ 1 cm on ≤ 1 % of frames": both the depth and the frame ratio must hold.
    "penetration_depth": ("penetration_max_depth", 0.01, "m"),
    "penetration_frames": ("penetration_frame_ratio", 0.01, "ratio"),
    "foot_sliding": ("foot_sliding_ratio", 0.05, "ratio"),
    "bone_lengths": ("bone_length_error", 1e-5, "m"),
    "joint_limits": ("limit_violations", 0.0, "count"),
}

F64 = NDArray[np.float64]


# ----------------------------------------------------------------------------- helpers


def _array(x: ArrayLike, name: str, ndim: int, last: int | None = None) -> F64:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != ndim or (last is not None and a.shape[-1] != last):
        want = ", ".join(["F", "J", "K"][: ndim - 1] + [str(last) if last else "C"])
        raise InputError(f"{name}: shape {a.shape}, expected ({want})")
    return a


def _positions(skeleton: Skeleton, positions: ArrayLike, name: str = "positions") -> F64:
    p = np.asarray(positions, dtype=np.float64)
    if p.ndim == 2:
        p = p[None]
    if p.ndim != 3 or p.shape[1:] != (len(skeleton), 3):
        raise InputError(f"{name}: shape {np.shape(positions)}, expected (F, {len(skeleton)}, 3)")
    return p


def _fps(fps: float) -> float:
    if not (fps > 0 and math.isfinite(fps)):
        raise InputError(f"fps must be positive and finite, got {fps}")
    return float(fps)


# ----------------------------------------------------------------------------- skeleton


def bone_length_errors(skeleton: Skeleton, positions: ArrayLike) -> F64:
    """Per-frame bone-length error.

    Parameters
    ----------
    skeleton : gives the rest length of every bone (``|offsets[j]|``).
    positions : (F, J, 3) or (J, 3) world joint positions, metres.

    Returns ``(F,)`` float64, per frame the largest ``| |p_j − p_parent(j)| − |offset_j| |``, metres.
    """
    p = _positions(skeleton, positions)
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


def foot_joints(skeleton: Skeleton) -> list[list[int]]:
    """``[[left foot joints], [right foot joints]]``: the ankle and, if the skeleton has one,
    the toe joint of each foot (roles ``{side}_foot`` and ``{side}_toe``)."""
    feet = []
    for side in ("left", "right"):
        idx = [skeleton.role(f"{side}_foot")]
        if f"{side}_toe" in skeleton.roles:
            idx.append(skeleton.role(f"{side}_toe"))
        feet.append(idx)
    return feet


def _foot_tracks(skeleton: Skeleton, p: F64, floor: float | None) -> tuple[F64, F64]:
    """Per foot, the height of its lowest joint ``(F, 2)`` and that joint's horizontal
    displacement since the previous frame ``(F, 2)`` (0 at frame 0), metres."""
    if floor is None:
        floor = float(p[:, :, 1].min())
    heights = np.empty((len(p), 2))
    slide = np.zeros((len(p), 2))
    for k, idx in enumerate(foot_joints(skeleton)):
        fp = p[:, idx]  # (F, n, 3)
        low = np.argmin(fp[:, :, 1], axis=1)  # the joint that touches, per frame
        rows = np.arange(len(p))
        heights[:, k] = fp[rows, low, 1] - floor
        if len(p) > 1:
            # The same joint in both frames: no jump when the lowest joint changes.
            d = fp[rows[1:], low[1:]] - fp[rows[:-1], low[1:]]
            slide[1:, k] = np.hypot(d[:, 0], d[:, 2])
    return heights, slide


def foot_contacts(
    positions: ArrayLike,
    skeleton: Skeleton,
    floor: float | None = 0.0,
    fps: float = 30.0,
    *,
    height: float = STANCE_HEIGHT,
    speed: float | None = STANCE_SPEED,
) -> NDArray[np.bool_]:
    """Stance detection: which foot is planted on the floor in which frame.

    Parameters
    ----------
    positions : (F, J, 3) world joint positions, metres.
    floor : floor height, metres (``None``: the lowest joint of the motion).
    fps : frames per second.
    height : a foot is planted when its lowest joint (ankle or toe) is below ``floor + height``…
    speed : …and it moves horizontally slower than ``speed`` m/s (``None``: height only).

    Returns ``(F, 2)`` bool, columns left and right foot.
    """
    p = _positions(skeleton, positions)
    fps = _fps(fps)
    h, slide = _foot_tracks(skeleton, p, floor)
    planted = h < height
    if speed is not None:
        if len(slide) > 1:
            slide[0] = slide[1]  # frame 0 has no previous frame: take the next step's speed
        planted &= slide * fps < speed
    return planted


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
    p = _positions(skeleton, positions)
    fps = _fps(fps)
    h, slide = _foot_tracks(skeleton, p, floor)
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
    fps = _fps(fps)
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


# ----------------------------------------------------------------------------- penetration


def body_point_joints(skeleton: Skeleton, per_bone: int = 3) -> NDArray[np.int64]:
    """``(K,)`` joint index of every point :func:`body_points` returns: the J joints
    themselves, then for each bone (joint with a parent, non-zero offset, in joint order)
    ``per_bone`` points that belong to the bone's child joint."""
    if per_bone < 0:
        raise InputError(f"per_bone must be >= 0, got {per_bone}")
    bones = np.nonzero((skeleton.parents >= 0) & (skeleton.bone_lengths() > 0))[0]
    return np.concatenate([np.arange(len(skeleton)), np.repeat(bones, per_bone)])


def body_points(skeleton: Skeleton, positions: ArrayLike, per_bone: int = 3) -> NDArray[np.float32]:
    """Sample points on the body's bone segments, for penetration tests.

    Parameters
    ----------
    positions : (F, J, 3) or (J, 3) world joint positions, metres.
    per_bone : points inside each bone, at ``t = (k + 1) / (per_bone + 1)`` from parent to child.

    Returns ``(F, K, 3)`` float32 (``(K, 3)`` for one pose), ``K = J + bones · per_bone``,
    ordered as :func:`body_point_joints`.
    """
    single = np.ndim(positions) == 2
    p = _positions(skeleton, positions)
    if per_bone < 0:
        raise InputError(f"per_bone must be >= 0, got {per_bone}")
    bones = np.nonzero((skeleton.parents >= 0) & (skeleton.bone_lengths() > 0))[0]
    t = (np.arange(per_bone) + 1.0) / (per_bone + 1.0)
    a = p[:, skeleton.parents[bones]][:, :, None]  # (F, B, 1, 3)
    b = p[:, bones][:, :, None]
    inner = (a + (b - a) * t[None, None, :, None]).reshape(len(p), -1, 3)
    out = np.concatenate([p, inner], axis=1).astype(np.float32)
    return out[0] if single else out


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


# ----------------------------------------------------------------------------- contacts


@dataclass
class ContactError:
    """Error of kept contacts: how much each joint's distance to its surface changed.

    errors : (F, C) float64, ``|target − source|`` metres where kept, NaN elsewhere.
    max : largest error over kept contacts, metres (NaN when none is kept).
    mean : mean error over kept contacts, metres (NaN when none).
    per_contact_max : (C,) largest error of each contact (NaN if never kept).
    per_frame_max : (F,) largest error in each frame (NaN if nothing kept).
    by_kind : ``{kind: {"max", "mean", "count"}}`` when kinds were given.
    """

    errors: F64
    max: float
    mean: float
    per_contact_max: F64
    per_frame_max: F64
    by_kind: dict[str, dict[str, float]] = field(default_factory=dict)


def _nanmax(a: F64, axis: int) -> F64:
    """Max along ``axis`` ignoring NaN; NaN where everything is NaN (no warnings)."""
    other = a.shape[1 - axis]
    if a.shape[axis] == 0:
        return np.full(other, np.nan)
    m = np.where(np.isnan(a), -np.inf, a).max(axis=axis)
    return np.where(np.isneginf(m), np.nan, m)


def contact_error(
    source_dist: ArrayLike,
    target_dist: ArrayLike,
    kept: ArrayLike,
    kinds: ArrayLike | None = None,
) -> ContactError:
    """Error of kept contacts.

    Parameters
    ----------
    source_dist : (F, C) distance of each contact's joint to its surface in the source, metres.
    target_dist : (F, C) distance of the joint to the corresponding target surface, metres.
    kept : (F, C) bool, the contact is kept (preserved) in that frame.
    kinds : optional (C,) or (F, C) str, ``"manipulation"``, ``"support"``, ``"auxiliary"``…
        to summarise per kind.
    """
    s = _array(source_dist, "source_dist", 2)
    t = _array(target_dist, "target_dist", 2)
    k = np.asarray(kept, dtype=bool)
    if t.shape != s.shape or k.shape != s.shape:
        raise InputError(
            f"contact_error: source_dist {s.shape}, target_dist {t.shape}, kept {k.shape}; "
            "expected the same (F, C)"
        )
    k = k & np.isfinite(s) & np.isfinite(t)
    err = np.where(k, np.abs(t - s), np.nan)
    vals = err[k]
    by_kind: dict[str, dict[str, float]] = {}
    if kinds is not None:
        kk = np.asarray(kinds, dtype=str)
        try:
            kk = np.broadcast_to(kk, s.shape)
        except ValueError:
            raise InputError(
                f"kinds: shape {kk.shape}, expected ({s.shape[1]},) or {s.shape}"
            ) from None
        for name in sorted(set(kk[k].tolist())):
            v = err[k & (kk == name)]
            by_kind[name] = {"max": float(v.max()), "mean": float(v.mean()), "count": int(v.size)}
    return ContactError(
        errors=err,
        max=float(vals.max()) if vals.size else math.nan,
        mean=float(vals.mean()) if vals.size else math.nan,
        per_contact_max=_nanmax(err, axis=0),
        per_frame_max=_nanmax(err, axis=1),
        by_kind=by_kind,
    )


# ----------------------------------------------------------------------------- report


def _clean(x: Any, digits: int = 6) -> Any:
    """JSON-safe copy: floats to ``digits`` significant digits, NaN/Inf → None, arrays → lists."""
    if isinstance(x, np.ndarray):
        return _clean(x.tolist(), digits)
    if isinstance(x, Mapping):
        return {str(k): _clean(v, digits) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v, digits) for v in x]
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        v = float(x)
        if not math.isfinite(v):
            return None
        return float(f"{v:.{digits}g}")
    return x


@dataclass
class QualityReport:
    """Quality of one retargeting run: summaries, and per-frame arrays for plots.

    Summaries (metres, radians, ratios in [0, 1]; NaN where not measured):

    n_frames, fps;
    contact_error_max / _mean (all kept contacts), contact_error_manipulation_max,
    contact_error_support_max, contact_error_by_kind (``{kind: {max, mean, count}}``);
    penetration_max_depth, penetration_frame_ratio;
    foot_sliding_ratio, foot_slide_mean (m/frame), stance_frames;
    bone_length_error; limit_violations (count), limit_max_excess, limit_worst_joint;
    jerk_ratio (mean jerk of the output / of the source).

    ``per_frame`` holds (F,) arrays: ``contact_error`` (largest kept error), ``penetration``
    (deepest point), ``foot_slide`` (largest planted-foot slide), ``bone_length_error``,
    ``limit_violations``, and ``manipulating`` when labels were given.
    """

    n_frames: int
    fps: float
    contact_error_max: float = math.nan
    contact_error_mean: float = math.nan
    contact_error_manipulation_max: float = math.nan
    contact_error_support_max: float = math.nan
    contact_error_by_kind: dict[str, dict[str, float]] = field(default_factory=dict)
    penetration_max_depth: float = math.nan
    penetration_frame_ratio: float = math.nan
    foot_sliding_ratio: float = math.nan
    foot_slide_mean: float = math.nan
    stance_frames: int = 0
    bone_length_error: float = math.nan
    limit_violations: int = 0
    limit_max_excess: float = 0.0
    limit_worst_joint: str | None = None
    jerk_ratio: float = math.nan
    per_frame: dict[str, NDArray[Any]] = field(default_factory=dict, repr=False)

    @classmethod
    def compute(
        cls,
        motion: Any,
        *,
        source: Any = None,
        floor: float | None = 0.0,
        source_floor: float | None = 0.0,
        signed_distance: ArrayLike | None = None,
        contacts: tuple[ArrayLike, ArrayLike, ArrayLike] | None = None,
        contact_kinds: ArrayLike | None = None,
        labels: ArrayLike | None = None,
    ) -> QualityReport:
        """All metrics of a retargeted :class:`~manipret.Motion`.

        Parameters
        ----------
        motion : the output Motion (F frames).
        source : the input Motion, same skeleton and frame count; gives the stance frames
            that must not slide and the jerk reference (``None``: stance from the output,
            no jerk ratio).
        floor : target floor height, metres (``None``: lowest joint of the output).
        source_floor : source floor height, metres (``None``: lowest joint of the source).
        signed_distance : (F, K) body points to target furniture, metres, negative inside.
        contacts : ``(source_dist (F, C), target_dist (F, C), kept (F, C))`` as for
            :func:`contact_error`; ``contact_kinds`` (C,) or (F, C) its kinds.
        labels : (F,) bool, manipulating frames.
        """
        sk = motion.skeleton
        pos = np.asarray(motion.positions(), dtype=np.float64)
        f = len(pos)
        r = cls(n_frames=f, fps=float(motion.fps))
        pf: dict[str, NDArray[Any]] = {}

        bl = bone_length_errors(sk, pos)
        r.bone_length_error = float(bl.max()) if f else 0.0
        pf["bone_length_error"] = bl

        lv = joint_limit_violations(sk, motion.rotations)
        r.limit_violations, r.limit_max_excess = lv.count, lv.max_excess
        r.limit_worst_joint = lv.worst_joint
        pf["limit_violations"] = lv.per_frame

        stance = None
        if source is not None:
            if len(source) != f or len(source.skeleton) != len(sk):
                raise InputError(
                    f"source: {len(source)} frames of {len(source.skeleton)} joints, "
                    f"expected {f} frames of {len(sk)} joints"
                )
            src = np.asarray(source.positions(), dtype=np.float64)
            stance = foot_contacts(src, source.skeleton, source_floor, source.fps)
            r.jerk_ratio = jerk_ratio(pos, src, motion.fps)
        fs = foot_sliding(pos, sk, floor, motion.fps, stance=stance)
        r.foot_sliding_ratio, r.foot_slide_mean = fs.ratio, fs.mean_slide
        r.stance_frames = fs.stance_frames
        pf["foot_slide"] = np.where(fs.stance, fs.slide, 0.0).max(axis=1)

        if signed_distance is not None:
            pen = penetration(signed_distance)
            if len(pen.depth) != f:
                raise InputError(f"signed_distance: {len(pen.depth)} frames, expected {f}")
            r.penetration_max_depth, r.penetration_frame_ratio = pen.max_depth, pen.frame_ratio
            pf["penetration"] = pen.depth

        if contacts is not None:
            ce = contact_error(*contacts, kinds=contact_kinds)
            if len(ce.errors) != f:
                raise InputError(f"contacts: {len(ce.errors)} frames, expected {f}")
            r.contact_error_max, r.contact_error_mean = ce.max, ce.mean
            r.contact_error_by_kind = ce.by_kind
            r.contact_error_manipulation_max = ce.by_kind.get("manipulation", {}).get(
                "max", math.nan
            )
            r.contact_error_support_max = ce.by_kind.get("support", {}).get("max", math.nan)
            pf["contact_error"] = ce.per_frame_max

        if labels is not None:
            lab = np.asarray(labels, dtype=bool)
            if lab.shape != (f,):
                raise InputError(f"labels: shape {lab.shape}, expected ({f},)")
            pf["manipulating"] = lab
        r.per_frame = pf
        return r

    def goals(self) -> dict[str, dict[str, Any]]:
        """Issue 5's goals: ``{goal: {"value", "limit", "unit", "passed"}}``.

        ``passed`` is ``None`` when the value was not measured (NaN), e.g. no kept contact of
        that kind. The bounds are :data:`GOALS`.
        """
        out: dict[str, dict[str, Any]] = {}
        for name, (attr, limit, unit) in GOALS.items():
            v = float(getattr(self, attr))
            out[name] = {
                "value": v,
                "limit": limit,
                "unit": unit,
                "passed": None if math.isnan(v) else bool(v <= limit),
            }
        return out

    @property
    def passed(self) -> bool:
        """True when no measured goal fails."""
        return all(g["passed"] is not False for g in self.goals().values())

    def summary(self) -> dict[str, Any]:
        """The per-run numbers, without the per-frame arrays."""
        return {k: getattr(self, k) for k in self.__dataclass_fields__ if k != "per_frame"}

    def to_dict(self, *, per_frame: bool = True) -> dict[str, Any]:
        """JSON-safe dict: summaries, goals and (if ``per_frame``) per-frame lists.

        Floats have 6 significant digits (below a micrometre on metre values); NaN and Inf
        become ``None``.
        """
        d: dict[str, Any] = {
            "summary": self.summary(),
            "goals": self.goals(),
            "passed": self.passed,
        }
        if per_frame:
            d["per_frame"] = dict(self.per_frame)
        return _clean(d)

    def save_json(self, path: str | os.PathLike[str], *, per_frame: bool = True) -> None:
        """Write :meth:`to_dict` as JSON to ``path``, atomically."""
        text = json.dumps(self.to_dict(per_frame=per_frame), indent=1, allow_nan=False)
        with atomic_write(path, "w") as f:
            f.write(text + "\n")

    def lines(self) -> list[str]:
        """Short human-readable summary, one goal per line (for the CLI)."""
        out = []
        for name, g in self.goals().items():
            mark = {True: "ok  ", False: "FAIL", None: "n/a "}[g["passed"]]
            v = g["value"]
            shown = "—" if math.isnan(v) else (f"{v:.4g}")
            out.append(f"{mark} {name:28s} {shown} (≤ {g['limit']:g} {g['unit']})")
        return out
