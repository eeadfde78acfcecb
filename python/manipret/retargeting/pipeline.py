"""The retargeting pipeline (DESIGN.md §1, §3.5–3.7), for poses and whole motions.

Per frame:

1. **classify** — the three features of the source pose in the source scene go through the
   manipulation classifier; labels are smoothed over time (no segment shorter than
   ``label_min_duration``);
2. **contacts** — every contact joint (hands, elbows, pelvis, back, feet) near a source part
   becomes a contact whose *kind* follows from the joint, the part's role and the label: hands
   on the task part of a manipulating frame are ``manipulation``; pelvis on a seat, back on a
   backrest, feet on the floor are ``support``; the rest (an elbow on the desk…) ``auxiliary``;
3. **descriptors** — the source joints are encoded against sample points of the source scene
   and transferred to the corresponding target samples (relationship descriptors);
4. **reference pose** — manipulating frames: the generator builds a pose for the target task
   plane with the hands on the transferred hand points; other frames: the source pose itself
   (turned to face the target workplace, pelvis at its transferred position);
5. **targets** — manipulating frames keep the hands on the task plane first, then the feet
   on the floor and a seated pelvis on its seat (``keep_seat``; the paper's rule, the seat
   only within ``seat_reach`` of the reference pelvis, with ``keep_seat=False``); other
   frames keep the support contacts first and ignore auxiliary ones. Stance feet are pinned
   where they landed; at a label change the two branches are blended over ``transition``
   seconds; a contact that starts or ends mid-motion is eased over ``contact_ease`` seconds;
   on a seat higher than the source's the seated pelvis slides toward the seat's front edge
   until two-bone legs reach the feet (where they cannot, the seat carries the body and the
   feet hang, sacrificed: :meth:`~manipret.retargeting.feet.StancePins.seat`);
6. **solve** — the default ``solver="space-time"`` solves every frame by the prioritised IK,
   then the whole motion at once with the capsules as a collision term
   (:mod:`manipret.retargeting.solve`); ``"per-frame"`` keeps the solver before it (per-frame
   IK warm-started from the previous frame, push-out rounds, a smoothing pass).

The result carries the retargeted :class:`Motion` (same skeleton as the input), per-frame
labels and contacts, and a :class:`~manipret.report.metrics.QualityReport`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import cast

import numpy as np
from numpy.typing import NDArray

from manipret.body.motion import Motion
from manipret.body.points import foot_contacts
from manipret.body.rotations import quat_from_axis_angle, quat_multiply, quat_slerp
from manipret.body.skeleton import Skeleton
from manipret.classify.classifier import ManipulationClassifier
from manipret.classify.features import FEATURE_NAMES, classifier_features
from manipret.constants import DEFAULT_HEIGHT, UP
from manipret.errors import InputError
from manipret.refpose.generator import ReferencePoseGenerator, hand_normal_angle
from manipret.report.contacts import ContactRecord
from manipret.report.metrics import QualityReport
from manipret.retargeting.checks import check_frames, check_lead, check_retarget_args
from manipret.retargeting.contacts import (
    Contact,
    SourceContacts,
    contact_table,
    contact_targets,
    source_contacts,
)
from manipret.retargeting.feet import StancePins, pin_heights, seated_pose
from manipret.retargeting.guards import largest_jump
from manipret.retargeting.heading import yaw_delta
from manipret.retargeting.hip_room import hip_room, source_dynamics
from manipret.retargeting.legroom import make_legroom
from manipret.retargeting.legs import approach_landings
from manipret.retargeting.options import CONTACT_KINDS, ContactStatus, RetargetOptions
from manipret.retargeting.perch import PERCH_PROBES, apply_perch, perch_slide
from manipret.retargeting.solve import (
    FrameMemo,
    FrameTargets,
    kept_joints,
    solve_motion,
    still_ends,
)
from manipret.retargeting.timing import (
    _ease_contacts,
    blend_frame,
    blend_weight,
    context_frames,
    label_changes,
    smooth_labels,
    smooth_quats,
    smooth_rows,
)
from manipret.retargeting.trunk import hold_backs, trunk_room
from manipret.scene.samples import SamplePoints, sample_points
from manipret.scene.scene import Scene
from manipret.scene.workplace import Workplace, workplace_of
from manipret.transfer.correspond import Correspondence, correspond
from manipret.transfer.descriptors import RelationshipDescriptors

__all__ = ["RetargetOptions", "Contact", "RetargetResult", "retarget", "retarget_pose",
           "smooth_labels", "CONTACT_KINDS"]  # fmt: skip


@dataclass
class RetargetResult:
    """What :func:`retarget` returns.

    motion : the retargeted Motion (input skeleton, same frames and fps).
    labels : (F,) bool, manipulating (after smoothing); scores : (F,) classifier decision
    values (> 0: manipulating); raw_labels : (F,) before smoothing.
    contacts : every contact of every frame; report : the quality report.
    correspondence : the sample correspondence used.
    """

    motion: Motion
    labels: NDArray[np.bool_]
    scores: NDArray[np.float32]
    raw_labels: NDArray[np.bool_]
    contacts: list[Contact]
    report: QualityReport
    correspondence: Correspondence
    source_positions: NDArray[np.float32] = field(repr=False)

    def contacts_of(self, frame: int) -> list[Contact]:
        return [c for c in self.contacts if c.frame == frame]


def retarget(
    motion: Motion,
    source: Scene,
    target: Scene,
    *,
    classifier: ManipulationClassifier | None = None,
    generator: ReferencePoseGenerator | None = None,
    correspondence: Correspondence | None = None,
    options: RetargetOptions | None = None,
    progress: Callable[[int, int], None] | None = None,
    frames: tuple[int, int] | None = None,
    lead: tuple[NDArray, NDArray] | None = None,
) -> RetargetResult:
    """Retarget ``motion`` (interacting with ``source``) to the ``target`` scene.

    A single pose is a one-frame Motion. ``classifier`` and ``generator`` default to the
    models that ship with the package; ``correspondence`` defaults to the automatic one.
    ``progress(done, total)`` is called after each frame. The steps are the module docstring's.

    ``frames=(start, end)`` retargets only those frames of ``motion`` (the result has
    ``end - start``), as a part of the whole: what the method decides from longer stretches of
    the clip comes from the whole clip — where a planted foot landed, the perch's slide, the
    joints the input never rotates — and the steps that look at neighbouring frames (label
    smoothing, transitions, easing, reference smoothing) see
    :func:`~manipret.retargeting.timing.context_frames` of context on both sides. So the
    parts of a long clip (``manipret batch``'s chunks) get the targets and references the
    whole clip gets; only the solve itself sees the part alone. ``lead = (rotations (m, J, 4),
    roots (m, 3))`` gives the part's first ``m`` frames as already solved (the previous
    chunk's poses there): the whole-motion solve starts from them and holds them, so that the
    part continues the motion before it instead of settling on a posture of its own.
    """
    check_retarget_args(motion, source, target, options, RetargetOptions)
    start, end = check_frames(frames, len(motion))
    lead = check_lead(lead, end - start, len(motion.skeleton))
    opt = options or RetargetOptions()
    clf = classifier or ManipulationClassifier.default()
    gen = generator or ReferencePoseGenerator.default()
    sk = motion.skeleton
    reach = context_frames(opt, motion.fps)
    lo, hi = max(0, start - reach), min(len(motion), end + reach)
    plan = _plan(motion, (lo, hi), source, target, clf, gen, correspondence, opt)
    plan = plan.at(slice(start - lo, end - lo))
    part = motion if (start, end) == (0, len(motion)) else motion[start:end]
    # 6.–8. Solve every frame in order, then the whole motion. A motion that never touches
    # the source furniture nor manipulates (a walk past a desk) keeps its heading, root path
    # and feet: it is the input, on the target's floor.
    if _interacts(plan.sc, plan.labels):
        names = kept_joints(sk, motion.rotations) if opt.keep_unassigned else ()
        kept = [sk.index(n) for n in names]  # put back after the solve (still ends are not)
        names += still_ends(sk, motion.rotations, names) if opt.keep_unassigned else ()
        keep = [sk.index(n) for n in names]
        for f, (r_rot, _) in enumerate(plan.frame_refs):
            r_rot[keep] = part.rotations[f, keep]
        hard = _hard_targets(sk, plan.frame_targets)
        memo: FrameMemo = {}  # leg room's solves share the unmoved frames' start poses
        forward = workplace_of(target).forward
        dyn = source_dynamics(sk, part, plan.tilt, forward, names)  # the hip room's tilt

        def solve(ft: list[FrameTargets], held: list, report=None) -> tuple[NDArray, NDArray]:
            return solve_motion(
                sk, [(dict(t), dict(p)) for t, p in ft], plan.frame_refs, plan.easing, target,
                opt, motion.fps, report, names, held, dyn, lead, memo,
            )  # fmt: skip

        out_rot, out_root = solve(plan.frame_targets, hard, progress)
        if opt.solver == "space-time" and opt.legroom_passes > 0:
            out_rot, out_root = make_legroom(
                sk, plan.frame_targets, hard, solve, (out_rot, out_root), target,
                forward, opt.legroom_passes, opt.motion.spacing,
                plan.source_jump)  # fmt: skip
        out_rot[:, kept] = part.rotations[:, kept]
    else:
        out_rot, out_root = part.rotations.copy(), part.root_positions.copy()
        out_root[:, 1] += (target.floor or 0.0) - (source.floor or 0.0)
        if progress is not None:
            progress(len(part), len(part))
    result_motion = Motion(sk, out_rot, out_root, motion.fps)
    contacts, report = _report(
        result_motion, part, plan.sc, plan.statuses, source, target, plan.labels
    )
    return RetargetResult(result_motion, plan.labels, plan.scores, plan.raw, contacts, report,
                          plan.corr, plan.src_pos)  # fmt: skip


@dataclass
class _Plan:
    """What the solve needs, per frame of the frames planned: labels ``(F,)``, classifier
    scores and raw labels, the correspondence, source joint positions ``(F, J, 3)``, the
    source contacts, the targets (keyed by joint name), posture references, contact statuses
    and easings of every frame; the whole clip's largest source joint jump (m, leg room's)."""

    labels: NDArray[np.bool_]
    scores: NDArray[np.float32]
    raw: NDArray[np.bool_]
    corr: Correspondence
    src_pos: NDArray[np.float32]
    sc: SourceContacts
    frame_targets: list[FrameTargets]
    frame_refs: list[tuple[NDArray, NDArray]]
    statuses: list[list[tuple[int, ContactStatus]]]
    easing: list[dict]
    source_jump: float
    tilt: NDArray

    def at(self, frames: slice) -> _Plan:
        """The plan of ``frames`` (a slice of the planned frames) only."""
        return _Plan(
            self.labels[frames], self.scores[frames], self.raw[frames], self.corr,
            self.src_pos[frames], self.sc.at(frames), self.frame_targets[frames],
            self.frame_refs[frames], self.statuses[frames], self.easing[frames], self.source_jump,
            self.tilt[frames],
        )  # fmt: skip


def _plan(
    whole: Motion,
    span: tuple[int, int],
    source: Scene,
    target: Scene,
    clf: ManipulationClassifier,
    gen: ReferencePoseGenerator,
    correspondence: Correspondence | None,
    opt: RetargetOptions,
) -> _Plan:
    """Steps 1–5 on the frames ``span = (lo, hi)`` of ``whole``: labels, descriptors, source
    contacts, references and every frame's targets (a function of the inputs alone)."""
    lo, hi = span
    motion = whole if span == (0, len(whole)) else whole[lo:hi]
    sk, fps = motion.skeleton, motion.fps
    src_pos, src_glob = sk.forward(motion.rotations, motion.root_positions, with_globals=True)
    # 1. Classify and smooth (a source without a task part has nothing to manipulate: only
    # the support / no-interaction branch applies).
    has_task = bool(source.parts_with_role("task"))
    if has_task:
        scores, raw, labels = _classify(sk, src_pos, src_glob, source, clf, opt, fps)
    else:
        scores = np.full(len(motion), -1.0, dtype=np.float32)
        raw = labels = np.zeros(len(motion), dtype=bool)
    # 2. Correspondence and descriptors.
    corr, moved = _transfer(sk, src_pos, source, target, correspondence, opt)
    # 3. Source contacts, stance feet (of the whole clip) and their landing heights.
    src_wp, tgt_wp = (workplace_of(source) if has_task else None), workplace_of(target)
    sc = source_contacts(sk, src_pos, moved, source, target, opt, np.arange(lo, hi), fps)
    whole_pos = src_pos if motion is whole else sk.forward(whole.rotations, whole.root_positions)
    stance_all = foot_contacts(whole_pos, sk, source.floor, fps)
    pin_h = pin_heights(sk, src_pos, source.floor)
    # 4. Reference poses: the source turned to the target workplace, the perch on a high
    # seat (from probe frames of the whole clip), the generated poses of manipulating frames.
    yaw = yaw_delta(source, target, src_wp, tgt_wp)
    ref_rot, ref_root = _source_reference(motion, src_pos, moved, yaw)
    seated = seated_pose(sk, sc, ref_rot)  # before the perch and trunk room move the pelvis
    # The probe keeps a copy of the contacts as they are now: the perch and trunk room move
    # ``sc``'s pelvis in place, and a landing pin (``landed_before``) must come from the same
    # unmoved seated pose on frames inside and outside the planned span (chunks agree).
    every = np.arange(len(moved))
    probe = _Probe(whole, whole_pos, span, (moved, sc.at(every), pin_h, ref_rot), source, target,
                   corr, opt, yaw)  # fmt: skip
    slide = np.zeros(4)  # the perch line: its direction and where along it
    if opt.perch > 0:
        grid = np.unique(np.linspace(0, len(whole) - 1, min(len(whole), PERCH_PROBES)).astype(int))
        slide = perch_slide(sk, *probe.frames(grid), tgt_wp.forward, tgt_wp.floor, target, opt)
    apply_perch(slide, sc, ref_root, opt, fps, target)
    if opt.trunk_room:
        trunk_room(sk, sc, ref_rot, ref_root, target, tgt_wp.forward, fps, opt.motion.spacing)
    hold_backs(sk, sc, src_pos, target, fps)
    tilt = hip_room(sk, sc, ref_rot, ref_root, target, tgt_wp.forward, fps, opt, whole.rotations)
    gen_rot, gen_root = _generated_reference(sk, gen, src_glob, moved, labels, src_wp, tgt_wp, opt,
                                             fps)  # fmt: skip
    # 5. Targets of every frame; feet planted before the first frame stay where they landed.
    stance = stance_all[lo:hi]
    pins = StancePins(sk, stance, moved, pin_h, tgt_wp.floor, target, opt.penetration_margin)
    pins.seat(sc, seated, round(opt.transition * fps))  # seated feet within the legs' reach
    pins.perched = bool(np.any(slide))  # the perch clears the thighs, feet on the floor
    for k, r in enumerate(pins.roles):
        if lo > 0 and stance.ndim == 2 and stance_all[lo - 1, k] and stance[0, k]:
            lifted = np.flatnonzero(~stance_all[:lo, k])
            f0 = int(lifted[-1]) + 1 if lifted.size else 0  # where the stance began
            p_sc, p_rot, p_moved, p_pin_h = probe.frames(np.array([f0]))
            pins.landed_before(r, p_moved[0], p_pin_h[0], seated_pose(sk, p_sc, p_rot)[0])
    frame_targets, frame_refs, statuses = _frame_targets(
        sk, sc, pins, moved, labels, (ref_rot, ref_root), (gen_rot, gen_root), opt, fps
    )
    approach_landings(sk, frame_targets, stance, moved)  # planted from the frame before landing
    # Contacts that start or end mid-motion (hands landing on the task plane) are eased in
    # and out before the onset and after the release, so every kept contact is still exact.
    eased = [r for r in sc.roles if r != "pelvis" and not r.endswith("_foot")]
    easing = _ease_contacts(frame_targets, eased, max(0, int(round(opt.contact_ease * fps))))
    # One key per joint: roles become joint names.
    frame_targets = [({sk.roles.get(k, k): v for k, v in t.items()},
                      {sk.roles.get(k, k): v for k, v in p.items()}) for t, p in frame_targets]  # fmt: skip
    return _Plan(labels, scores, raw, corr, src_pos, sc, frame_targets, frame_refs, statuses,
                 easing, largest_jump(whole_pos), tilt)  # fmt: skip


class _Probe:
    """Per-frame inputs of the perch and the stance pins on any frames of the whole clip:
    taken from the planned frames ``span`` where they lie there, computed otherwise (a part
    of a long clip asks for frames before it)."""

    def __init__(self, whole: Motion, whole_pos: NDArray, span: tuple[int, int],
                 planned: tuple, source: Scene, target: Scene, corr: Correspondence,
                 opt: RetargetOptions, yaw: float) -> None:  # fmt: skip
        self.whole, self.whole_pos, self.span, self.planned = whole, whole_pos, span, planned
        self.source, self.target, self.corr, self.opt, self.yaw = source, target, corr, opt, yaw

    def frames(self, idx: NDArray) -> tuple[SourceContacts, NDArray, NDArray, NDArray]:
        """(source contacts, turned source rotations (n, J, 4), transferred joints (n, J, 3),
        landing heights (n, J)) of the whole clip's frames ``idx (n,)``."""
        lo, hi = self.span
        if idx.min() >= lo and idx.max() < hi:
            moved, sc, pin_h, ref_rot = self.planned
            i = idx - lo
            return sc.at(i), ref_rot[i], moved[i], pin_h[i]
        sk, w = self.whole.skeleton, self.whole
        pos = self.whole_pos[idx]
        _, moved = _transfer(sk, pos, self.source, self.target, self.corr, self.opt)
        sc = source_contacts(sk, pos, moved, self.source, self.target, self.opt, idx, w.fps)
        sub = Motion(sk, w.rotations[idx], w.root_positions[idx], w.fps)
        ref_rot, _ = _source_reference(sub, pos, moved, self.yaw)
        return sc, ref_rot, moved, pin_heights(sk, pos, self.source.floor)


def _hard_targets(sk: Skeleton, frame_targets: list[FrameTargets]) -> list[frozenset[str]]:
    """Per frame, the joints whose targets the whole-motion solve holds hard, above the
    collisions: the top-priority contacts (the hands on the task plane of a manipulating
    frame, the supports of the other frames, the stance pins): the manipulation contact wins
    and supports hold (DESIGN.md §1); a target that the body volume cannot meet shows as
    penetration, never as a contact quietly let go."""
    pelvis = sk.roles.get("pelvis")
    return [
        frozenset(k for k in t if p.get(k) == 0 or (k == pelvis and p.get(k) == 1))
        for t, p in frame_targets
    ]


def _classify(
    sk: Skeleton,
    src_pos: NDArray,
    src_glob: NDArray,
    source: Scene,
    clf: ManipulationClassifier,
    opt: RetargetOptions,
    fps: float,
) -> tuple[NDArray[np.float32], NDArray[np.bool_], NDArray[np.bool_]]:
    """Classifier scores (F,), raw labels (F,) and labels smoothed over time (F,); the
    features are the columns the classifier was trained on (``clf.feature_names``)."""
    names = clf.feature_names or FEATURE_NAMES
    feats = classifier_features(src_pos, source, skeleton=sk, rotations=src_glob, names=names)
    scores = np.asarray(clf.decision_function(feats), dtype=np.float32)
    raw = scores > 0
    labels = smooth_labels(raw, max(1, int(round(opt.label_min_duration * fps))))
    return scores, raw, labels


def _transfer(
    sk: Skeleton,
    src_pos: NDArray,
    source: Scene,
    target: Scene,
    correspondence: Correspondence | None,
    opt: RetargetOptions,
) -> tuple[Correspondence, NDArray]:
    """The sample correspondence and every source joint transferred to the target ``(F, J, 3)``
    through the relationship descriptors."""
    samples = scene_samples(source, opt)
    corr = correspondence or correspond(source, target, samples)
    desc = RelationshipDescriptors.encode(
        src_pos,
        samples.positions,
        samples.frames,
        samples.normals,
        body_height=sk.stature,
        mask=corr.matched,
    )
    return corr, desc.transfer(corr.positions, corr.frames)


def scene_samples(scene: Scene, opt: RetargetOptions) -> SamplePoints:
    """``sample_points(scene, opt.samples, opt.seed)``, computed once per scene and count /
    seed (:meth:`Scene.cached`; recomputed when the scene changes); its arrays are read-only
    (shared by every retarget of that scene)."""

    def compute() -> SamplePoints:
        s = sample_points(scene, opt.samples, opt.seed)
        for a in (s.positions, s.normals, s.frames, s.part, s.region, s.triangle):
            a.flags.writeable = False
        return s

    return scene.cached(("sample_points", opt.samples, opt.seed), compute)


def _interacts(sc: SourceContacts, labels: NDArray[np.bool_]) -> bool:
    """Does the source motion interact with its furniture: a manipulating frame, or a contact
    joint near a part other than the floor?"""
    if labels.any():
        return True
    not_floor = np.array([p.name != "floor" for p in sc.source.parts], dtype=bool)
    return bool((sc.near & not_floor[sc.part]).any())


def _source_reference(
    motion: Motion, src_pos: NDArray, moved: NDArray, yaw_delta: float
) -> tuple[NDArray, NDArray]:
    """The source pose turned by ``yaw_delta`` (rad, to face the target workplace), its pelvis
    at its transferred position: rotations ``(F, J, 4)`` float64, root positions ``(F, 3)``."""
    sk = motion.skeleton
    turn = quat_from_axis_angle(UP, yaw_delta)
    ref_rot = motion.rotations.astype(np.float64).copy()
    root_j = 0
    ref_rot[:, root_j] = quat_multiply(turn, ref_rot[:, root_j])
    pelvis_j = sk.role("pelvis")
    ref_root = motion.root_positions + (moved[:, pelvis_j] - src_pos[:, pelvis_j])
    return ref_rot, ref_root


def _generated_reference(
    sk: Skeleton,
    gen: ReferencePoseGenerator,
    src_glob: NDArray,
    moved: NDArray,
    labels: NDArray[np.bool_],
    src_wp: Workplace | None,
    tgt_wp: Workplace,
    opt: RetargetOptions,
    fps: float,
) -> tuple[NDArray, NDArray]:
    """Generated poses of the manipulating frames (zero elsewhere), smoothed over time:
    rotations ``(F, J, 4)`` and root positions ``(F, 3)``, float64."""
    n_frames = len(labels)
    gen_rot = np.zeros((n_frames, len(sk), 4))
    gen_root = np.zeros((n_frames, 3))
    manip_idx = np.flatnonzero(labels)
    if manip_idx.size:
        assert src_wp is not None  # manipulating frames need a source task part
        lh, rh = sk.role("left_hand"), sk.role("right_hand")
        angle = 0.5 * (
            hand_normal_angle(src_glob[manip_idx, lh], src_wp.normal)
            + hand_normal_angle(src_glob[manip_idx, rh], src_wp.normal)
        )
        hands = {"left_hand": moved[manip_idx, lh], "right_hand": moved[manip_idx, rh]}
        g_rot, g_root, _ = gen.generate(
            sk,
            tgt_wp.edge,
            tgt_wp.forward,
            tgt_wp.normal,
            tgt_wp.floor,
            hands,
            hand_normal_angle=angle,
            seat_height=0.0 if tgt_wp.seat is None else float(tgt_wp.seat[1] - tgt_wp.floor),
        )
        # The references of consecutive frames are generated independently: smooth them over
        # time so the posture they pull toward does not flicker (contacts are IK targets and
        # stay exact).
        sigma = max(1.0, opt.reference_smoothing * fps)
        gen_rot[manip_idx] = smooth_quats(g_rot, manip_idx, sigma)
        gen_root[manip_idx] = smooth_rows(g_root, manip_idx, sigma)
    return gen_rot, gen_root


def _frame_targets(
    sk: Skeleton,
    sc: SourceContacts,
    pins: StancePins,
    moved: NDArray,
    labels: NDArray[np.bool_],
    ref: tuple[NDArray, NDArray],
    gen: tuple[NDArray, NDArray],
    opt: RetargetOptions,
    fps: float,
) -> tuple[
    list[FrameTargets], list[tuple[NDArray, NDArray]], list[list[tuple[int, ContactStatus]]]
]:
    """Per frame: the IK targets and priorities (keyed by role; stance pins, then contacts,
    then the pelvis at the posture reference's when no contact holds it), the posture
    reference (blend of the two branches near a label change) and the contacts' statuses."""
    ref_rot, ref_root = ref
    gen_rot, gen_root = gen
    scale = sk.stature / DEFAULT_HEIGHT
    pelvis_j = sk.role("pelvis")
    win = max(1, int(round(opt.transition * fps)))
    change = label_changes(labels)
    frame_targets: list[FrameTargets] = []
    frame_refs: list[tuple[NDArray, NDArray]] = []
    statuses: list[list[tuple[int, ContactStatus]]] = []
    for f in range(len(labels)):
        alpha = blend_weight(f, labels, change, win)
        targets: dict[str, NDArray] = {}
        prio: dict[str, int] = {}
        # Stance feet stay where they landed (support contacts of both branches).
        pins.add(f, targets, prio)
        reach = np.linalg.norm(moved[f, pelvis_j] - gen_root[f]) if labels[f] else 0.0
        statuses.append(
            contact_targets(
                sc,
                f,
                bool(labels[f]),
                alpha > 0.5,
                bool(opt.keep_seat or reach <= opt.seat_reach * scale),
                targets,
                prio,
            )  # fmt: skip
        )
        # Posture reference: blend of the two branches.
        if labels[f] or alpha > 0.0:
            # Outside a manipulating run, the branch blended toward is the nearest change's.
            g = blend_frame(f, labels, change)
            a_rot, a_root = (gen_rot[g], gen_root[g]) if g >= 0 else (ref_rot[f], ref_root[f])
            if not np.any(a_rot):
                a_rot, a_root = ref_rot[f], ref_root[f]
            r_rot = quat_slerp(ref_rot[f], a_rot, alpha)
            r_root = (1 - alpha) * ref_root[f] + alpha * a_root
        else:
            r_rot, r_root = ref_rot[f], ref_root[f]
        if "pelvis" not in targets:
            targets["pelvis"] = r_root
            prio["pelvis"] = 2
        frame_targets.append((targets, prio))
        frame_refs.append((r_rot, r_root))
    return frame_targets, frame_refs, statuses


def _report(
    result_motion: Motion,
    motion: Motion,
    sc: SourceContacts,
    statuses: list[list[tuple[int, ContactStatus]]],
    source: Scene,
    target: Scene,
    labels: NDArray[np.bool_],
) -> tuple[list[Contact], QualityReport]:
    """The contact table and the quality report of a retargeted motion. The report measures
    the poses against the furniture itself (capsules, surfaces): it takes from the run only
    which contacts were kept."""
    out_pos = result_motion.positions()
    contacts = contact_table(out_pos, sc, statuses, target, labels)
    report = QualityReport.compute(
        result_motion,
        source=motion,
        source_scene=source,
        target_scene=target,
        # A Contact is a ContactRecord (its Literal kind and status are strs).
        contacts=cast("list[ContactRecord]", contacts),
        labels=labels,
    )
    return contacts, report


def retarget_pose(
    rotations: NDArray,
    root_position: NDArray,
    skeleton: Skeleton,
    source: Scene,
    target: Scene,
    **kwargs,
) -> RetargetResult:
    """Retarget a single pose (``rotations (J, 4)`` xyzw, ``root_position (3,)`` m): a
    one-frame motion through :func:`retarget`."""
    if np.asarray(rotations).ndim != 2:
        raise InputError("retarget_pose: rotations must be (J, 4)")
    return retarget(Motion.from_pose(skeleton, rotations, root_position), source, target, **kwargs)
