"""The quality report of a retargeted motion (DESIGN.md §3.7) and its goals.

:class:`QualityReport` gathers the metrics of :mod:`manipret.report.kinematics` (bone lengths,
joint limits, foot sliding, jerk), :mod:`manipret.report.volume` (capsule penetration, bones
through furniture), :mod:`manipret.report.contacts` (contact error on the poses and the
furniture) and :mod:`manipret.report.fidelity` (joint jumps, rig invariants, path of a motion
without furniture interaction, sitting). None of them looks at the solver's internal targets
or at the points its push-out moves. Units: metres, radians, seconds; ratios in [0, 1].

The goals (issue 10) are :data:`GOALS`; :meth:`QualityReport.goals` checks them.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from manipret.body.points import (
    STANCE_HEIGHT,
    STANCE_SPEED,
    body_point_joints,
    body_points,
    foot_contacts,
    foot_joints,
)
from manipret.errors import InputError
from manipret.io.atomic import atomic_write
from manipret.report import fidelity, volume
from manipret.report.contacts import ContactError, ContactRecord, contact_error, measure_contacts
from manipret.report.kinematics import (
    LIMIT_TOLERANCE,
    SLIDE_SPEED,
    FootSliding,
    LimitViolations,
    Penetration,
    bone_length_error,
    bone_length_errors,
    foot_sliding,
    jerk,
    jerk_ratio,
    joint_limit_violations,
    mean_jerk,
    penetration,
)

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

#: The goals: name → (report field, bound, unit, ``"max"`` (value ≤ bound) or ``"min"``).
GOALS: dict[str, tuple[str, float, str, str]] = {
    "no_bone_through_furniture": ("crossing_frames", 0.0, "frames", "max"),
    # "capsule penetration ≤ 1 cm on ≤ 1 % of frames": depth and frame ratio must both hold.
    "penetration_depth": ("penetration_max_depth", 0.01, "m", "max"),
    "penetration_frames": ("penetration_frame_ratio", 0.01, "ratio", "max"),
    "kept_manipulation_contacts": ("contact_error_manipulation_max", 0.005, "m", "max"),
    "kept_support_contacts": ("contact_error_support_max", 0.01, "m", "max"),
    "foot_sliding": ("foot_sliding_ratio", 0.05, "ratio", "max"),
    "joint_jump": ("joint_jump_ratio", 1.5, "× source", "max"),
    "jerk": ("jerk_ratio", 1.5, "× source", "max"),
    "bone_lengths": ("bone_length_error", 1e-5, "m", "max"),
    "rest_offsets": ("offset_error", 1e-6, "m", "max"),
    "unrotated_joints": ("unrotated_max_angle", fidelity.UNROTATED_TOLERANCE, "rad", "max"),
    "joint_limits": ("limit_violations", 0.0, "count", "max"),
    # Motion with no furniture interaction (n/a otherwise): it keeps its path and feet.
    "no_interaction_joint_change": ("mean_joint_change", 0.02, "m", "max"),
    "no_interaction_heading": ("heading_max", math.radians(10.0), "rad", "max"),
    "no_interaction_root_path": ("root_path_max", 0.05, "m", "max"),
    # Sits in the source → sits in the target, when the target has a seat (n/a otherwise).
    "sits_where_source_sits": ("sitting_kept_ratio", 0.95, "ratio", "min"),
}

F64 = NDArray[np.float64]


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


_NAN = math.nan


@dataclass
class QualityReport:
    """Quality of one retargeting run: summaries, and per-frame arrays for plots.

    Summaries (metres, radians, ratios in [0, 1]; NaN where not measured):

    * n_frames, fps;
    * contacts (:func:`~manipret.report.contacts.measure_contacts`): contact_error_max / _mean,
      contact_error_manipulation_max, contact_error_support_max, contact_error_by_kind,
      contact_wrong_side (kept contact-frames on the wrong side of their surface);
    * volume (:mod:`~manipret.report.volume`): penetration_max_depth, penetration_frame_ratio,
      penetration_frames, penetration_worst (``"bone in part, frame f"``), crossing_frames,
      crossing_frame_ratio, crossing_bones ``{bone: frames}``; the same of the source in its own
      scene: source_penetration_max_depth, source_penetration_frame_ratio,
      source_crossing_frames (context: a source that penetrates is not the solver's fault);
    * feet: foot_sliding_ratio, foot_slide_mean (m/frame), stance_frames;
    * rig: bone_length_error, offset_error, unrotated_joints (names), unrotated_max_angle,
      unrotated_worst; limit_violations (count), limit_max_excess, limit_worst_joint;
    * smoothness: jerk_ratio, joint_jump_max, joint_jump_source_max, joint_jump_ratio,
      joint_jump_worst (``"joint, frame f"``);
    * interaction (the source comes near the furniture); for a motion without:
      mean_joint_change, root_path_max, heading_max;
    * sitting_source_frames, sitting_kept_ratio (output sits on the source's sitting frames;
      NaN when the source never sits or the target has no seat).

    ``per_frame`` holds (F,) arrays: ``contact_error``, ``penetration``, ``crossings``,
    ``foot_slide``, ``joint_jump``, ``source_joint_jump``, ``bone_length_error``,
    ``limit_violations``, ``sitting`` / ``source_sitting``, ``manipulating`` when labels were given.
    """

    n_frames: int
    fps: float
    contact_error_max: float = _NAN
    contact_error_mean: float = _NAN
    contact_error_manipulation_max: float = _NAN
    contact_error_support_max: float = _NAN
    contact_error_by_kind: dict[str, dict[str, float]] = field(default_factory=dict)
    contact_wrong_side: int = 0
    penetration_max_depth: float = _NAN
    penetration_frame_ratio: float = _NAN
    penetration_frames: int = 0
    penetration_worst: str | None = None
    crossing_frames: float = _NAN
    crossing_frame_ratio: float = _NAN
    crossing_bones: dict[str, int] = field(default_factory=dict)
    source_penetration_max_depth: float = _NAN
    source_penetration_frame_ratio: float = _NAN
    source_crossing_frames: float = _NAN
    foot_sliding_ratio: float = _NAN
    foot_slide_mean: float = _NAN
    stance_frames: int = 0
    bone_length_error: float = _NAN
    offset_error: float = _NAN
    unrotated_joints: list[str] = field(default_factory=list)
    unrotated_max_angle: float = _NAN
    unrotated_worst: str | None = None
    limit_violations: int = 0
    limit_max_excess: float = 0.0
    limit_worst_joint: str | None = None
    jerk_ratio: float = _NAN
    joint_jump_max: float = _NAN
    joint_jump_source_max: float = _NAN
    joint_jump_ratio: float = _NAN
    joint_jump_worst: str | None = None
    interaction: bool | None = None
    mean_joint_change: float = _NAN
    root_path_max: float = _NAN
    heading_max: float = _NAN
    sitting_source_frames: int = 0
    sitting_kept_ratio: float = _NAN
    per_frame: dict[str, NDArray[Any]] = field(default_factory=dict, repr=False)

    @classmethod
    def compute(
        cls,
        motion: Any,
        *,
        source: Any = None,
        source_scene: Any = None,
        target_scene: Any = None,
        contacts: Iterable[ContactRecord] | None = None,
        labels: ArrayLike | None = None,
    ) -> QualityReport:
        """All metrics of a retargeted :class:`~manipret.Motion`.

        Parameters
        ----------
        motion : the output Motion (F frames).
        source : the input Motion (same skeleton size and frame count): stance frames, jerk,
            joint jumps, rig invariants and path are measured against it (``None``: only the
            output's own metrics).
        source_scene, target_scene : the scenes (:class:`~manipret.Scene`): floors, capsule
            penetration and crossings (target; the source's for context), contacts, sitting.
        contacts : the run's contact records (``frame``, ``joint`` role, ``source_part``,
            ``part``, ``kind``, ``status``), e.g. ``RetargetResult.contacts``: which contacts
            were kept; their error is measured here on the poses and the furniture.
        labels : (F,) bool, manipulating frames (reported per frame).
        """
        sk = motion.skeleton
        pos = np.asarray(motion.positions(), dtype=np.float64)
        r = cls(n_frames=len(pos), fps=float(motion.fps))
        src = None
        if source is not None:
            if len(source) != len(pos) or len(source.skeleton) != len(sk):
                raise InputError(
                    f"source: {len(source)} frames of {len(source.skeleton)} joints, "
                    f"expected {len(pos)} frames of {len(sk)} joints"
                )
            src = np.asarray(source.positions(), dtype=np.float64)
        r._own(motion, pos, src, source, source_scene, target_scene)
        if target_scene is not None:
            r._volume(sk, pos, src, source_scene, target_scene)
        if src is not None:
            r._fidelity(motion, pos, source, src, source_scene, target_scene)
        if contacts is not None and src is not None and source_scene is not None:
            if target_scene is None:
                raise InputError("QualityReport.compute: contacts need target_scene")
            ce = measure_contacts(sk, src, pos, source_scene, target_scene, contacts)
            r.contact_error_max, r.contact_error_mean = ce.max, ce.mean
            r.contact_error_by_kind = ce.by_kind
            r.contact_error_manipulation_max = ce.by_kind.get("manipulation", {}).get("max", _NAN)
            r.contact_error_support_max = ce.by_kind.get("support", {}).get("max", _NAN)
            r.contact_wrong_side = int(ce.wrong_side.sum()) if ce.wrong_side is not None else 0
            r.per_frame["contact_error"] = ce.per_frame_max
        if labels is not None:
            lab = np.asarray(labels, dtype=bool)
            if lab.shape != (len(pos),):
                raise InputError(f"labels: shape {lab.shape}, expected ({len(pos)},)")
            r.per_frame["manipulating"] = lab
        return r

    def _own(self, motion: Any, pos: F64, src: F64 | None, source: Any, s_scene: Any,
             t_scene: Any) -> None:  # fmt: skip
        """Bone lengths, joint limits, foot sliding (stance from the source), jerk."""
        sk, pf = motion.skeleton, self.per_frame
        bl = bone_length_errors(sk, pos)
        self.bone_length_error = float(bl.max()) if len(bl) else 0.0
        pf["bone_length_error"] = bl
        lv = joint_limit_violations(sk, motion.rotations)
        self.limit_violations, self.limit_max_excess = lv.count, lv.max_excess
        self.limit_worst_joint = lv.worst_joint
        pf["limit_violations"] = lv.per_frame
        floor = None if t_scene is None else t_scene.floor
        stance = None
        if src is not None:
            s_floor = None if s_scene is None else s_scene.floor
            stance = foot_contacts(src, source.skeleton, s_floor, source.fps)
            self.jerk_ratio = jerk_ratio(pos, src, motion.fps)
        fs = foot_sliding(pos, sk, floor if t_scene is not None else 0.0, motion.fps, stance=stance)
        self.foot_sliding_ratio, self.foot_slide_mean = fs.ratio, fs.mean_slide
        self.stance_frames = fs.stance_frames
        pf["foot_slide"] = np.where(fs.stance, fs.slide, 0.0).max(axis=1)

    def _volume(self, sk: Any, pos: F64, src: F64 | None, s_scene: Any, t_scene: Any) -> None:
        """Capsule penetration and crossings of the output (and of the source, for context)."""
        pen = volume.capsule_penetration(sk, pos, t_scene)
        cr = volume.bone_crossings(sk, pos, t_scene)
        self.penetration_max_depth, self.penetration_frame_ratio = pen.max_depth, pen.frame_ratio
        self.penetration_frames = pen.frames
        if pen.worst_bone is not None:
            self.penetration_worst = (
                f"{pen.worst_bone} in {pen.worst_part}, frame {pen.worst_frame}"
            )
        self.crossing_frames, self.crossing_frame_ratio = cr.frames, cr.frame_ratio
        self.crossing_bones = cr.per_bone
        self.per_frame["penetration"] = pen.depth
        self.per_frame["crossings"] = cr.per_frame
        if src is not None and s_scene is not None:
            sp = volume.capsule_penetration(sk, src, s_scene)
            self.source_penetration_max_depth = sp.max_depth
            self.source_penetration_frame_ratio = sp.frame_ratio
            self.source_crossing_frames = volume.bone_crossings(sk, src, s_scene).frames

    def _fidelity(self, motion: Any, pos: F64, source: Any, src: F64, s_scene: Any,
                  t_scene: Any) -> None:  # fmt: skip
        """Joint jumps, rig invariants, path of a motion without interaction, sitting."""
        sk, pf = motion.skeleton, self.per_frame
        jj = fidelity.joint_jumps(sk, pos, src, motion.fps)
        self.joint_jump_max, self.joint_jump_source_max = jj.max, jj.source_max
        self.joint_jump_ratio = jj.ratio
        if jj.worst_joint is not None:
            self.joint_jump_worst = f"{jj.worst_joint}, frame {jj.worst_frame}"
        pf["joint_jump"], pf["source_joint_jump"] = jj.per_frame, jj.source_per_frame
        ri = fidelity.rig_invariants(source.skeleton, source.rotations, sk, motion.rotations)
        self.offset_error, self.unrotated_joints = ri.offset_error, ri.unrotated
        self.unrotated_max_angle, self.unrotated_worst = ri.unrotated_max_angle, ri.unrotated_worst
        if s_scene is None:
            return
        self.interaction = not fidelity.no_interaction(sk, src, s_scene)
        if not self.interaction:
            pc = fidelity.path_change(sk, pos, src)
            self.mean_joint_change, self.root_path_max = pc.mean_joint_change, pc.root_path_max
            self.heading_max = pc.heading_max
        s_sit = fidelity.sitting_frames(sk, src, s_scene)
        pf["source_sitting"] = s_sit
        self.sitting_source_frames = int(s_sit.sum())
        if t_scene is not None:
            o_sit = fidelity.sitting_frames(sk, pos, t_scene)
            pf["sitting"] = o_sit
            if s_sit.any() and t_scene.support_regions().seats:
                self.sitting_kept_ratio = float(o_sit[s_sit].mean())

    def goals(self) -> dict[str, dict[str, Any]]:
        """The goals: ``{goal: {"value", "limit", "unit", "sense", "passed"}}``.

        ``passed`` is ``None`` when the value was not measured (NaN): no kept contact of that
        kind, a motion that interacts with furniture for the no-interaction goals, no seat.
        ``sense`` ``"max"``: passed when value ≤ limit; ``"min"``: when value ≥ limit.
        """
        out: dict[str, dict[str, Any]] = {}
        for name, (attr, limit, unit, sense) in GOALS.items():
            v = float(getattr(self, attr))
            ok = v <= limit if sense == "max" else v >= limit
            out[name] = {
                "value": v,
                "limit": limit,
                "unit": unit,
                "sense": sense,
                "passed": None if math.isnan(v) else bool(ok),
            }
        return out

    @property
    def passed(self) -> bool:
        """True when no measured goal fails."""
        return all(g["passed"] is not False for g in self.goals().values())

    def failed(self) -> list[str]:
        """Names of the goals that fail (measured and out of bounds)."""
        return [k for k, g in self.goals().items() if g["passed"] is False]

    def summary(self) -> dict[str, Any]:
        """The per-run numbers, without the per-frame arrays."""
        return {k: getattr(self, k) for k in self.__dataclass_fields__ if k != "per_frame"}

    def to_dict(self, *, per_frame: bool = True) -> dict[str, Any]:
        """JSON-safe dict: summaries, goals and (if ``per_frame``) per-frame lists.

        Floats have 6 significant digits; NaN and Inf become ``None``.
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
            rel = "≤" if g["sense"] == "max" else "≥"
            out.append(f"{mark} {name:28s} {shown} ({rel} {g['limit']:g} {g['unit']})")
        return out
