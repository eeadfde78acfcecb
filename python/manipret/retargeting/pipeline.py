"""The retargeting pipeline (DESIGN.md §1, §3.5–3.7), for poses and whole motions.

Per frame:

1. **classify** — the three features of the source pose in the source scene go through the
   manipulation classifier; labels are smoothed over time (no segment shorter than
   ``label_min_duration``);
2. **contacts** — every contact joint (hands, elbows, pelvis, back, feet) near a source part
   becomes a contact whose *kind* follows from the joint, the part's role and the label:
   hands on the task part of a manipulating frame are ``manipulation``; pelvis on a seat, back
   on a backrest, feet on the floor are ``support``; the rest (an elbow on the desk…) are
   ``auxiliary``;
3. **descriptors** — the source joints are encoded against sample points of the source scene
   and transferred to the corresponding target samples (relationship descriptors);
4. **reference pose** — manipulating frames: the generator builds a pose for the target task
   plane with the hands on the transferred hand points; other frames: the source pose itself
   (turned to face the target workplace, pelvis at its transferred position);
5. **prioritised IK** — manipulating frames keep the hands on the task plane first, the feet
   on the floor next, and the seat only when it is within reach of the reference pelvis;
   other frames keep the support contacts first and ignore auxiliary ones;
6. **motion** — frames are solved in order, warm-started from the previous one; stance feet
   are pinned where they landed; at a label change the two branches are blended over
   ``transition`` seconds while the contacts kept by both stay pinned; a contact that
   starts or ends mid-motion (hands landing on the desk) is eased in over ``contact_ease``
   seconds before it starts and out after it ends; body points that end up inside the
   target furniture are pushed out and the frame solved again (:mod:`manipret.ik.penetration`);
7. **seat height** — on a seat much higher than the source's (office chair → bar stool) the
   seated pelvis slides toward the seat's front edge, by the smallest step that lets two-bone
   legs reach the feet on the floor without passing through the seat (the pelvis keeps its
   distance to the seat: the support contact holds); the feet stay kept support contacts,
   none is sacrificed. A foot landing inside furniture is pinned next to it;
8. **refinement** — the solved motion is smoothed over time (``smoothing``) and every frame
   solved again from and toward its smoothed pose, with the same targets and push-out;
   frames where that leaves the body deeper in the furniture keep the first solve.

The result carries the retargeted :class:`Motion` (same skeleton as the input), per-frame
labels and contacts, and a :class:`~manipret.report.metrics.QualityReport`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from manipret.body.motion import Motion
from manipret.body.points import body_points, foot_contacts
from manipret.body.rotations import quat_from_axis_angle, quat_multiply, quat_slerp
from manipret.body.skeleton import Skeleton
from manipret.classify.classifier import ManipulationClassifier
from manipret.classify.features import manipulation_features
from manipret.constants import PENETRATION_TOLERANCE, UP
from manipret.errors import InputError
from manipret.ik.penetration import resolve_penetration
from manipret.ik.solve import DEFAULT_POSTURE_WEIGHT, IkOptions, solve_ik
from manipret.refpose.generator import ReferencePoseGenerator, hand_normal_angle
from manipret.report.metrics import QualityReport
from manipret.scene.samples import sample_points
from manipret.scene.scene import Scene
from manipret.scene.workplace import workplace_of
from manipret.transfer.correspond import Correspondence, correspond
from manipret.transfer.descriptors import RelationshipDescriptors

__all__ = [
    "RetargetOptions",
    "Contact",
    "RetargetResult",
    "retarget",
    "retarget_pose",
    "CONTACT_KINDS",
]

CONTACT_KINDS = ("manipulation", "support", "auxiliary")


@dataclass(frozen=True)
class RetargetOptions:
    """Tunable parameters of :func:`retarget` (lengths in metres, durations in seconds).

    samples : sample points per scene for the descriptors; seed : their seed.
    contact_distance : extra distance beyond each joint's rest clearance (see
        :data:`CONTACT_CLEARANCE`) under which a joint touches a part.
    label_min_duration : shortest label segment kept; shorter ones join their neighbours.
    transition : blending window at a label change.
    contact_ease : a contact that starts or ends mid-motion (hands landing on the desk) is
        eased in over this long before it starts and out over this long after it ends, so
        its joint glides to and from the contact point instead of jumping; 0 disables it.
    seat_reach : a manipulating frame keeps the seat when the transferred pelvis is this
        close to the generated one; otherwise the seat contact is sacrificed.
    penetration_margin : how far out of the furniture a penetrating point is pushed.
    penetration_passes : push-out rounds per frame.
    perch : longest slide (m) of a seated pelvis toward the front of the seat, so that
        thighs clear a seat much higher than the source's (see :func:`_perch_shift`);
        0 disables it.
    posture_weight : strength of the IK's pull toward the reference pose.
    reference_smoothing : Gaussian smoothing (s) of the generated reference poses over time.
    warm_start : where each frame's solve starts: ``"reference"`` (its own reference pose:
        every frame is then a function of its inputs alone, which keeps the motion as smooth
        as its references) or ``"previous"`` (the previous frame's result; the IK's posture
        term then converges over several frames and the motion lags behind its references).
    smoothing : Gaussian sigma (s) of the refinement pass: the solved motion is smoothed over
        time and every frame solved again (contacts, pins, push-out) from and toward its
        smoothed pose, which removes frame-to-frame jumps of per-frame IK solutions (the
        push-out's above all); 0 disables it.
    """

    samples: int = 3000
    seed: int = 0
    contact_distance: float = 0.05
    label_min_duration: float = 0.4
    transition: float = 0.6
    contact_ease: float = 0.2
    seat_reach: float = 0.12
    penetration_margin: float = 0.02
    penetration_passes: int = 4
    perch: float = 0.3
    posture_weight: float = DEFAULT_POSTURE_WEIGHT
    reference_smoothing: float = 0.15
    warm_start: str = "reference"
    smoothing: float = 0.05


#: Distance (m, for a 1.75 m body) from a contact joint to the surface it rests on when the
#: contact is tight: the wrist above the desk, the hip joint above the seat, the ankle above
#: the floor. A joint is in contact when it is within this plus ``contact_distance``.
CONTACT_CLEARANCE: dict[str, float] = {
    "left_hand": 0.04,
    "right_hand": 0.04,
    "left_forearm": 0.04,
    "right_forearm": 0.04,
    "pelvis": 0.09,
    "chest": 0.11,
    "spine": 0.11,
    "left_foot": 0.07,
    "right_foot": 0.07,
}


#: Lowest height (m, for a 1.75 m body) of a pinned toe joint above the floor.
TOE_CLEARANCE = 0.015


def _foot_length_pin(ankle: NDArray, toe: NDArray, length: float) -> NDArray:
    """The toe pin moved to ``length`` from the ankle pin, keeping its height above the ankle
    (within the foot's length) and its horizontal direction."""
    d = toe - ankle
    dy = float(np.clip(d[1], -length, length))
    flat = np.array([d[0], 0.0, d[2]])
    nf = np.linalg.norm(flat)
    flat = flat / nf if nf > 1e-9 else np.array([0.0, 0.0, 1.0])
    return ankle + flat * np.sqrt(max(length * length - dy * dy, 0.0)) + np.array([0.0, dy, 0.0])


def _clear_foot_pin(pin: NDArray, scene: Scene, margin: float) -> NDArray:
    """Ankle and toe pins ``(2, 3)`` moved together, horizontally, out of the furniture (a
    foot landing where the descriptors put it may be inside a table's foot bar): the foot
    then lands next to it and stays pinned there."""
    t = np.linspace(0.0, 1.0, 5)[:, None]
    pin = pin.copy()
    for _ in range(3):
        seg = pin[0] + (pin[1] - pin[0]) * t
        cp = scene.closest_points(seg.astype(np.float32))
        sd = np.asarray(cp.signed_distance, dtype=np.float64)
        k = int(np.argmin(sd))
        if sd[k] >= -PENETRATION_TOLERANCE:
            break
        n = np.asarray(cp.normal[k], dtype=np.float64) * np.array([1.0, 0.0, 1.0])
        nn = np.linalg.norm(n)
        if nn < 0.3:  # an upward face (the floor): heights are handled by the pins
            break
        pin += (n / nn) * ((-sd[k] + margin) / nn)
    return pin


def _two_bone_knee(hip: NDArray, ankle: NDArray, l1: float, l2: float, bend: NDArray) -> NDArray:
    """Knee of a leg from ``hip`` to ``ankle`` (``(..., 3)``), bent toward ``bend`` (3,)."""
    d_vec = ankle - hip
    d = np.linalg.norm(d_vec, axis=-1, keepdims=True)
    u = d_vec / np.maximum(d, 1e-9)
    d = np.clip(d, abs(l1 - l2) + 1e-6, l1 + l2 - 1e-6)
    a = (l1 * l1 - l2 * l2 + d * d) / (2 * d)
    h = np.sqrt(np.maximum(l1 * l1 - a * a, 0.0))
    b = bend - np.sum(bend * u, axis=-1, keepdims=True) * u
    b /= np.maximum(np.linalg.norm(b, axis=-1, keepdims=True), 1e-9)
    return hip + a * u + h * b


def _perch_shift(
    sk, rot, pelvis, moved, pin_h, floor, scene: Scene, seat: int, fwd: NDArray, longest: float
) -> float:
    """How far (m) to slide seated pelvis targets along ``fwd`` so that the legs, from the hip
    joints to the feet where they land, clear the target furniture.

    rot : (n, J, 4) reference rotations of the seated frames; pelvis : (n, 3) pelvis targets;
    moved : (n, J, 3) transferred joints (the feet's horizontal landing points); pin_h :
    (n, J) the feet's heights above the floor. The legs are modelled as two bones bent
    forward. Returns the smallest slide in 1 cm steps up to ``longest`` whose deepest leg
    point is outside (or above the tolerance), the least deep one if none is, 0 when the
    legs already clear or the slide would lift the pelvis off the seat by more than 5 mm.
    """
    legs = [
        (sk.role(t), sk.role(s), sk.role(f))
        for t, s, f in (
            ("left_thigh", "left_shin", "left_foot"),
            ("right_thigh", "right_shin", "right_foot"),
        )
        if t in sk.roles and s in sk.roles and f in sk.roles
    ]
    if not legs or len(pelvis) == 0:
        return 0.0
    # The pelvis is the root joint (offset 0): its target is the root position.
    pos = sk.forward(rot.astype(np.float32), np.asarray(pelvis, dtype=np.float32))
    lengths = sk.bone_lengths()
    t = np.array([0.25, 0.5, 0.75])[:, None]
    base = _distance_to_part(scene, seat, pelvis)
    # Use a subset of frames: the legs of a seated clip change slowly.
    step = max(1, len(pelvis) // 40)
    sel = np.arange(0, len(pelvis), step)
    best, best_depth = 0.0, np.inf
    for s in np.arange(0.0, longest + 1e-9, 0.01):
        off = s * fwd
        if s > 0:
            lift = _distance_to_part(scene, seat, pelvis[sel] + off) - base[sel]
            if np.max(np.abs(lift)) > 0.005:
                break
        pts = []
        for tj, sj, fj in legs:
            hip = pos[sel, tj].astype(np.float64) + off
            ankle = moved[sel, fj].astype(np.float64).copy()
            ankle[:, 1] = floor + pin_h[sel, fj]
            knee = _two_bone_knee(hip, ankle, float(lengths[sj]), float(lengths[fj]), fwd)
            for a, b in ((hip, knee), (knee, ankle)):
                pts.append(a[:, None] + (b - a)[:, None] * t[None])
            pts.append(knee[:, None])
        p = np.concatenate(pts, axis=1).reshape(-1, 3)
        depth = -float(np.min(scene.closest_points(p.astype(np.float32)).signed_distance))
        if depth < best_depth - 1e-4:
            best, best_depth = float(s), depth
        if depth <= 0.0:
            break
    return best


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
    kind: str
    status: str
    error: float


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


def _gauss_weights(idx: NDArray, sigma: float) -> NDArray[np.float64]:
    """Row-normalised Gaussian weights between frames ``idx``, only within runs of
    consecutive frames (a segment never borrows from the next one)."""
    idx = np.asarray(idx)
    run = np.concatenate([[0], np.cumsum(np.diff(idx) != 1)])
    d = idx[:, None] - idx[None, :]
    w = np.exp(-0.5 * (d / sigma) ** 2) * (run[:, None] == run[None, :])
    return w / w.sum(axis=1, keepdims=True)


def _smooth_rows(x: NDArray, idx: NDArray, sigma: float) -> NDArray[np.float64]:
    return _gauss_weights(idx, sigma) @ np.asarray(x, dtype=np.float64).reshape(len(idx), -1)


def _smooth_quats(q: NDArray, idx: NDArray, sigma: float) -> NDArray[np.float64]:
    """Quaternions ``(n, J, 4)`` averaged over nearby frames (signs aligned, renormalised)."""
    q = np.asarray(q, dtype=np.float64).copy()
    for i in range(1, len(q)):
        flip = np.sum(q[i] * q[i - 1], axis=-1) < 0
        q[i, flip] *= -1.0
    out = (_gauss_weights(idx, sigma) @ q.reshape(len(q), -1)).reshape(q.shape)
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def smooth_labels(raw: NDArray[np.bool_], min_frames: int) -> NDArray[np.bool_]:
    """Remove label segments shorter than ``min_frames`` (they join the previous segment, or
    the next one at the start), so a label never flickers for a frame."""
    lab = np.asarray(raw, dtype=bool).copy()
    if min_frames <= 1 or lab.size == 0:
        return lab
    changed = True
    while changed:
        changed = False
        edges = np.flatnonzero(np.diff(lab.astype(np.int8))) + 1
        starts = np.concatenate([[0], edges])
        ends = np.concatenate([edges, [lab.size]])
        lengths = ends - starts
        if len(lengths) <= 1:
            break
        k = int(np.argmin(lengths))
        if lengths[k] < min_frames:
            lab[starts[k] : ends[k]] = ~lab[starts[k]]
            changed = True
    return lab


def _yaw_of(f: NDArray) -> float:
    return float(np.arctan2(f[0], f[2]))


def _part_map(source: Scene, target: Scene) -> dict[int, int | None]:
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
) -> RetargetResult:
    """Retarget ``motion`` (interacting with ``source``) to the ``target`` scene.

    A single pose is a one-frame Motion. ``classifier`` and ``generator`` default to the
    models that ship with the package; ``correspondence`` defaults to the automatic one.
    ``progress(done, total)`` is called after each frame.
    """
    opt = options or RetargetOptions()
    if opt.warm_start not in ("reference", "previous"):
        raise InputError(
            f"RetargetOptions.warm_start: {opt.warm_start!r}; expected 'reference' or 'previous'"
        )
    clf = classifier or ManipulationClassifier.default()
    gen = generator or ReferencePoseGenerator.default()
    sk = motion.skeleton
    n_frames = len(motion)
    h = sk.stature
    scale = h / 1.75

    src_pos, src_glob = sk.forward(motion.rotations, motion.root_positions, with_globals=True)

    # 1. Classify and smooth.
    feats = manipulation_features(src_pos, source, skeleton=sk, rotations=src_glob)
    scores = np.asarray(clf.decision_function(feats), dtype=np.float32)
    raw = scores > 0
    labels = smooth_labels(raw, max(1, int(round(opt.label_min_duration * motion.fps))))

    # 2. Correspondence and descriptors.
    samples = sample_points(source, opt.samples, opt.seed)
    corr = correspondence or correspond(source, target, samples)
    desc = RelationshipDescriptors.encode(
        src_pos,
        samples.positions,
        samples.frames,
        samples.normals,
        body_height=h,
        mask=corr.matched,
    )
    moved = desc.transfer(corr.positions, corr.frames)

    # 3. Source contacts.
    src_wp, tgt_wp = workplace_of(source), workplace_of(target)
    part_map = _part_map(source, target)
    contact_roles = [r for r in CONTACT_CLEARANCE if r in sk.roles]
    cj = np.array([sk.role(r) for r in contact_roles])
    cp = source.closest_points(src_pos[:, cj].reshape(-1, 3))
    src_dist = cp.distance.reshape(n_frames, len(cj))
    src_part = cp.part.reshape(n_frames, len(cj))
    near = src_dist < (
        np.array([CONTACT_CLEARANCE[r] for r in contact_roles]) * scale + opt.contact_distance
    )
    seat_parts = {r.part for r in source.support_regions().seats}
    backrest_parts = set(source.support_regions().backrests)
    tgt_backrests = set(target.support_regions().backrests)

    def kind_of(role: str, part: int, manip: bool) -> str:
        prole = source.parts[part].role
        if role.endswith("_hand") and prole == "task":
            return "manipulation" if manip else "auxiliary"
        if role == "pelvis" and part in seat_parts:
            return "support"
        if role.endswith("_foot") and source.parts[part].name == "floor":
            return "support"
        if role in ("chest", "spine") and part in backrest_parts:
            return "support"
        return "auxiliary"

    # Where each contact joint goes in the target: the transferred position, moved along the
    # corresponding surface's normal so that its distance to that surface is the source's
    # (descriptors blend many samples; this keeps a contact exact on a tilted or curved part).
    snapped = moved[:, cj].astype(np.float64).copy()
    for sp, tp in part_map.items():
        if tp is None:
            continue
        m = src_part == sp
        if not m.any():
            continue
        q = _closest_on_part(target, tp, snapped[m])
        # The nearest source surface may be another piece of the part (a backrest behind the
        # pelvis): never seat the pelvis closer to the target than the flesh under it allows.
        clear = np.array(
            [CONTACT_CLEARANCE[r] * scale if r == "pelvis" else 0.0 for r in contact_roles]
        )
        keep = np.maximum(src_dist[m], np.broadcast_to(clear, m.shape)[m])
        snapped[m] = q.point + q.normal * keep[:, None]

    # Stance feet (source): pinned in the target where they land.
    stance = foot_contacts(src_pos, sk, source.floor, motion.fps)
    # Ankle and toe land at their source heights above the target floor (never below it:
    # a source toe dipping into its floor would pin the target toe inside the floor).
    pin_h = src_pos[..., 1] - (source.floor or 0.0)
    for r in ("left_toe", "right_toe"):
        if r in sk.roles:
            pin_h[:, sk.role(r)] = np.maximum(pin_h[:, sk.role(r)], TOE_CLEARANCE * scale)

    # 4. Reference poses.
    yaw_delta = _yaw_of(tgt_wp.forward) - _yaw_of(src_wp.forward)
    turn = quat_from_axis_angle(UP, yaw_delta)
    ref_rot = motion.rotations.astype(np.float64).copy()
    root_j = 0
    ref_rot[:, root_j] = quat_multiply(turn, ref_rot[:, root_j])
    pelvis_j = sk.role("pelvis")
    ref_root = motion.root_positions + (moved[:, pelvis_j] - src_pos[:, pelvis_j])

    # A seat much higher than the source's: slide the seated pelvis toward the seat's front
    # edge until the thighs can reach the feet on the floor without passing through the seat.
    # The pelvis keeps its distance to the seat (the support contact's measure), the feet stay
    # where the descriptors put them.
    kp = contact_roles.index("pelvis") if "pelvis" in contact_roles else -1
    if kp >= 0 and opt.perch > 0:
        seated = near[:, kp] & np.isin(src_part[:, kp], list(seat_parts))
        tgt_seat = part_map.get(int(src_part[seated, kp][0])) if seated.any() else None
        if tgt_seat is not None:
            fwd = np.asarray(tgt_wp.forward, dtype=np.float64) * np.array([1.0, 0.0, 1.0])
            fwd /= np.linalg.norm(fwd)
            s = _perch_shift(
                sk, ref_rot[seated], snapped[seated, kp], moved[seated], pin_h[seated],
                tgt_wp.floor, target, tgt_seat, fwd, opt.perch,
            )  # fmt: skip
            if s > 0:
                # Ramp in and out of seated runs so the pelvis never jumps.
                sig = max(1.0, 0.5 * opt.transition * motion.fps)
                ramp = _smooth_rows(seated.astype(np.float64), np.arange(n_frames), sig)
                shift = s * np.minimum(1.0, 2.0 * ramp[:, 0])
                shift[seated] = s
                snapped[:, kp] += shift[:, None] * fwd
                ref_root += shift[:, None] * fwd

    manip_idx = np.flatnonzero(labels)
    gen_rot = np.zeros_like(ref_rot)
    gen_root = np.zeros_like(ref_root)
    if manip_idx.size:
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
        sigma = max(1.0, opt.reference_smoothing * motion.fps)
        gen_rot[manip_idx] = _smooth_quats(g_rot, manip_idx, sigma)
        gen_root[manip_idx] = _smooth_rows(g_root, manip_idx, sigma)

    # 5. Targets of every frame (a function of the inputs alone), then 6. the solves.
    frame_targets: list[tuple[dict[str, NDArray], dict[str, int]]] = []
    frame_refs: list[tuple[NDArray, NDArray]] = []
    statuses: list[list[tuple[int, str]]] = []
    win = max(1, int(round(opt.transition * motion.fps)))
    change = np.flatnonzero(np.diff(labels.astype(np.int8))) + 1
    foot_pin: dict[str, NDArray | None] = {"left_foot": None, "right_foot": None}
    # Ankle-to-toe distance of each foot: pins must be reachable, or the IK's top level is
    # never met and no lower level (push-out) can move the body.
    foot_len: dict[str, float] = {
        r: float(sk.bone_lengths()[sk.role(r)]) for r in ("left_toe", "right_toe") if r in sk.roles
    }
    foot_roles: list[str] = [r for r in ("left_foot", "right_foot") if r in sk.roles]
    for f in range(n_frames):
        # Blend weight toward the manipulating branch: 0/1 away from changes, smooth near.
        alpha = float(labels[f])
        for c in change:
            d = (f - c + 0.5) / win + 0.5  # 0 at c - win/2, 1 at c + win/2
            if 0.0 < d < 1.0:
                s = d * d * (3 - 2 * d)
                alpha = s if labels[c] else 1.0 - s
        targets: dict[str, NDArray] = {}
        prio: dict[str, int] = {}
        frame_status: list[tuple[int, str]] = []
        # Stance feet stay where they landed (support contacts of both branches).
        for k, r in enumerate(foot_roles):
            planted = bool(stance[f, k]) if stance.ndim == 2 else False
            toe = r.replace("foot", "toe")
            pinned = [r] + ([toe] if toe in sk.roles else [])
            if planted:
                if foot_pin[r] is None:
                    # Ankle and toe land at their source heights above the target floor.
                    pin = moved[f, [sk.role(j) for j in pinned]].astype(np.float64).copy()
                    pin[:, 1] = tgt_wp.floor + pin_h[f, [sk.role(j) for j in pinned]]
                    if len(pinned) == 2:
                        pin[1] = _foot_length_pin(pin[0], pin[1], foot_len[toe])
                        pin = _clear_foot_pin(pin, target, opt.penetration_margin)
                    foot_pin[r] = pin
                pin_now = foot_pin[r]
                assert pin_now is not None
                for j, p in zip(pinned, pin_now, strict=True):
                    targets[j] = p
                    prio[j] = 0
            else:
                foot_pin[r] = None
        manip_w = alpha > 0.5
        for k, r in enumerate(contact_roles):
            if not near[f, k]:
                continue
            part = int(src_part[f, k])
            kind = kind_of(r, part, bool(labels[f]))
            status = "ignored"
            if kind == "manipulation":
                targets[r] = snapped[f, k]
                prio[r] = 0
                status = "kept"
            elif kind == "support":
                if r.endswith("_foot"):
                    if r not in targets:  # on the floor but not planted: follow it there
                        targets[r] = snapped[f, k]
                        prio[r] = 0
                    status = "kept"
                elif r in ("chest", "spine") and not tgt_backrests:
                    status = "sacrificed"
                elif part_map.get(part) is None:
                    status = "sacrificed"
                elif manip_w and r == "pelvis":
                    reach = np.linalg.norm(moved[f, pelvis_j] - gen_root[f]) if labels[f] else 0.0
                    if reach <= opt.seat_reach * scale:
                        targets[r] = snapped[f, k]
                        prio[r] = 1
                        status = "kept"
                    else:
                        status = "sacrificed"
                elif manip_w:
                    status = "sacrificed"
                else:
                    targets[r] = snapped[f, k]
                    prio[r] = 0
                    status = "kept"
            frame_status.append((k, status))
        statuses.append(frame_status)

        # Posture reference: blend of the two branches.
        if labels[f] or alpha > 0.0:
            a_rot = (
                gen_rot[f]
                if labels[f]
                else gen_rot[min(change, key=lambda c: abs(c - f))]
                if change.size
                else ref_rot[f]
            )
            a_root = (
                gen_root[f]
                if labels[f]
                else gen_root[min(change, key=lambda c: abs(c - f))]
                if change.size
                else ref_root[f]
            )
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

    # Contacts that start or end mid-motion (hands landing on the task plane) are eased in
    # and out: their joint would otherwise jump between where the posture puts it and the
    # contact point. The easing happens before the onset and after the release, so every
    # kept contact is still exact.
    eased = [r for r in contact_roles if r != "pelvis" and not r.endswith("_foot")]
    easing = _ease_contacts(frame_targets, eased, max(0, int(round(opt.contact_ease * motion.fps))))
    # One key per joint: roles become joint names.
    frame_targets = [
        (
            {sk.roles.get(k, k): v for k, v in t.items()},
            {sk.roles.get(k, k): v for k, v in p.items()},
        )
        for t, p in frame_targets
    ]

    out_rot = np.zeros_like(motion.rotations)
    out_root = np.zeros_like(motion.root_positions)
    warm: tuple[NDArray, NDArray] | None = None
    frame_soft: list[frozenset[str]] = []
    for f, ((targets, prio), (r_rot, r_root)) in enumerate(
        zip(frame_targets, frame_refs, strict=True)
    ):
        init = (r_rot, r_root) if opt.warm_start == "reference" or warm is None else warm
        rot_f, root_f = _solve_frame(sk, targets, prio, r_rot, r_root, init, target, opt)
        soft = frozenset(sk.roles[r] for r in easing[f])
        if soft:
            # Eased contacts: where the joints go without them, then solved again with them
            # (the refinement keeps these targets).
            free = sk.forward(rot_f, root_f)
            for role, e in easing[f].items():
                name = sk.roles[role]
                targets[name] = e.target(free[sk.index(name)])
                prio[name] = e.priority
            rot_f, root_f = _solve_frame(
                sk, targets, prio, r_rot, r_root, (rot_f, root_f), target, opt, soft
            )
        frame_soft.append(soft)
        if warm is None and opt.warm_start == "previous":
            # Settle the first frame as every later one is solved: from a solved pose.
            rot_f, root_f = _solve_frame(
                sk, targets, prio, r_rot, r_root, (rot_f, root_f), target, opt, soft
            )
        out_rot[f], out_root[f] = rot_f, root_f
        warm = (rot_f, root_f)
        if progress is not None:
            progress(f + 1, n_frames)

    if opt.smoothing > 0 and n_frames > 1:
        out_rot, out_root = _refine(
            sk,
            out_rot,
            out_root,
            frame_targets,
            frame_soft,
            target,
            opt,
            opt.smoothing * motion.fps,
        )
    result_motion = Motion(sk, out_rot, out_root, motion.fps)

    # Contacts and the quality report.
    out_pos = result_motion.positions()
    contacts, *_ = _contact_table(
        out_pos,
        src_dist,
        src_part,
        cj,
        contact_roles,
        statuses,
        source,
        target,
        part_map,
        labels,
        kind_of,
    )
    # The report measures the poses against the furniture itself (capsules, surfaces): it
    # takes from the run only which contacts were kept.
    report = QualityReport.compute(
        result_motion,
        source=motion,
        source_scene=source,
        target_scene=target,
        contacts=contacts,
        labels=labels,
    )
    return RetargetResult(result_motion, labels, scores, raw, contacts, report, corr, src_pos)


@dataclass
class _Ease:
    """A contact eased in or out at one frame: the target is
    ``(pulled + free_weight * free) / (weight + free_weight)`` where ``free`` is where the
    joint goes without it."""

    pulled: NDArray  # (3,) sum of the weighted contact points
    weight: float
    free_weight: float
    priority: int

    def target(self, free: NDArray) -> NDArray[np.float64]:
        total = self.weight + self.free_weight
        return np.asarray((self.pulled + self.free_weight * free) / total, dtype=np.float64)


def _ease_contacts(
    frame_targets: list[tuple[dict[str, NDArray], dict[str, int]]],
    roles: list[str],
    frames: int,
) -> list[dict[str, _Ease]]:
    """Per frame, the contacts to ease in before they start and out after they end.

    frame_targets : per frame ``({role: (3,) target}, {role: priority})``; roles : the eased
    contact roles; frames : easing length. In the ``frames`` frames before a run of targets of
    a role, the role's target slides (smoothstep) from where the joint goes without it to
    the run's first target, and after the run from the last target back; two runs closer
    than twice that share the gap.
    """
    n = len(frame_targets)
    out: list[dict[str, _Ease]] = [{} for _ in range(n)]
    if frames <= 0 or n < 2:
        return out
    for role in roles:
        has = np.array([role in t for t, _ in frame_targets])
        if has.all() or not has.any():
            continue
        starts = np.flatnonzero(has & ~np.r_[False, has[:-1]])
        ends = np.flatnonzero(has & ~np.r_[has[1:], False])
        for f in np.flatnonzero(~has):
            pull = []  # (frames away, point, priority) of the runs within reach of frame f
            before, after = ends[ends < f], starts[starts > f]
            if before.size and f - before[-1] <= frames:
                e = int(before[-1])
                pull.append((f - e, frame_targets[e][0][role], frame_targets[e][1][role]))
            if after.size and after[0] - f <= frames:
                b = int(after[0])
                pull.append((b - f, frame_targets[b][0][role], frame_targets[b][1][role]))
            if not pull:
                continue
            u = [1.0 - d / (frames + 1.0) for d, _, _ in pull]
            w = [x * x * (3.0 - 2.0 * x) for x in u]
            pulled = sum(
                wi * np.asarray(p, dtype=np.float64) for wi, (_, p, _) in zip(w, pull, strict=True)
            )
            out[f][role] = _Ease(
                np.asarray(pulled), sum(w), max(0.0, 1.0 - sum(w)), min(pr for _, _, pr in pull)
            )
    return out


def _solve_frame(
    sk,
    targets: dict,
    prio: dict,
    ref_rot: NDArray,
    ref_root: NDArray,
    init: tuple,
    scene: Scene,
    opt: RetargetOptions,
    soft: frozenset[str] = frozenset(),
) -> tuple[NDArray, NDArray]:
    """One frame through :func:`_solve_batch`."""
    rot, root = _solve_batch(
        sk,
        {k: np.asarray(v, dtype=np.float64)[None] for k, v in targets.items()},
        prio,
        (ref_rot[None].astype(np.float32), ref_root[None].astype(np.float32)),
        (np.asarray(init[0])[None], np.asarray(init[1])[None]),
        scene,
        opt,
        soft,
    )
    return rot[0], root[0]


def _solve_batch(
    sk,
    tg: dict[str, NDArray],
    prio: dict[str, int],
    ref: tuple[NDArray, NDArray],
    init: tuple[NDArray, NDArray],
    scene: Scene,
    opt: RetargetOptions,
    soft: frozenset[str],
) -> tuple[NDArray, NDArray]:
    """One prioritised IK solve of ``n`` poses (targets ``(n, 3)``, reference and start
    ``((n, J, 4), (n, 3))``), then push-out rounds for body points inside furniture. Targets
    named in ``soft`` (eased contacts) yield to the push-out: the straight path of an easing
    may cross the furniture."""
    res = solve_ik(
        sk, tg, priorities=prio, reference=ref, init=init,
        options=IkOptions(posture_weight=opt.posture_weight),
    )  # fmt: skip
    hard = {k: v for k, v in tg.items() if k not in soft}
    return resolve_penetration(
        sk, res.rotations, res.root_positions, scene, hard,
        {k: v for k, v in prio.items() if k in hard}, ref,
        passes=opt.penetration_passes, margin=opt.penetration_margin,
        posture_weight=opt.posture_weight, soft_targets={k: tg[k] for k in soft},
    )  # fmt: skip


def _refine(
    sk,
    rot: NDArray,
    root: NDArray,
    frame_targets: list[tuple[dict[str, NDArray], dict[str, int]]],
    frame_soft: list[frozenset[str]],
    scene: Scene,
    opt: RetargetOptions,
    sigma: float,
) -> tuple[NDArray, NDArray]:
    """Smooth the solved motion over time, then solve every frame again from and toward its
    smoothed pose with the same targets and push-out. Frames with the same targets and
    priorities are solved as one batch (a target missing from a frame gets weight 0); eased
    contacts (``frame_soft``) yield to the push-out, as in the first solve."""
    idx = np.arange(len(rot))
    sm_rot = _smooth_quats(rot, idx, sigma).astype(np.float32)
    sm_root = _smooth_rows(root, idx, sigma).astype(np.float32)
    out_rot, out_root = rot.copy(), root.copy()
    groups: dict[tuple, list[int]] = {}
    for f, (_, prio) in enumerate(frame_targets):
        groups.setdefault((tuple(sorted(prio.items())), frame_soft[f]), []).append(f)
    for (key, soft), frames in groups.items():
        fr = np.array(frames)
        prio = dict(key)
        tg = {
            name: np.stack([np.asarray(frame_targets[f][0][name], dtype=np.float64) for f in fr])
            for name in prio
        }
        ref = (sm_rot[fr], sm_root[fr])
        out_rot[fr], out_root[fr] = _solve_batch(sk, tg, prio, ref, ref, scene, opt, soft)
    # Where the smoothed solve ends up deeper in the furniture than the first solve (the
    # push-out from a shallow start can stall), keep the first solve's frame.
    deep = [_depth(sk, a, b, scene) for a, b in ((out_rot, out_root), (rot, root))]
    back = deep[0] > np.maximum(deep[1], PENETRATION_TOLERANCE)
    out_rot[back], out_root[back] = rot[back], root[back]
    return out_rot, out_root


def _depth(sk, rot: NDArray, root: NDArray, scene: Scene) -> NDArray:
    """(F,) deepest body point of each frame inside ``scene``, metres (0 when outside)."""
    pts = body_points(sk, sk.forward(rot, root))
    sd = scene.closest_points(pts.reshape(-1, 3)).signed_distance.reshape(len(rot), -1)
    return np.maximum(-sd.min(axis=1), 0.0)


def _contact_table(
    out_pos, src_dist, src_part, cj, roles, statuses, source, target, part_map, labels, kind_of
):
    n_frames = out_pos.shape[0]
    c = len(roles)
    c_src = np.full((n_frames, c), np.nan)
    c_tgt = np.full((n_frames, c), np.nan)
    c_kept = np.zeros((n_frames, c), dtype=bool)
    c_kind = np.empty((n_frames, c), dtype=object)
    c_kind[:] = "auxiliary"
    contacts: list[Contact] = []
    # Distance of each output joint to every target part: one query per target part.
    tgt_d = {}
    for tp in {v for v in part_map.values() if v is not None}:
        tgt_d[tp] = _distance_to_part(target, tp, out_pos[:, cj].reshape(-1, 3)).reshape(
            n_frames, c
        )
    for f in range(n_frames):
        for k, status in statuses[f]:
            part = int(src_part[f, k])
            tp = part_map.get(part)
            kind = kind_of(roles[k], part, bool(labels[f]))
            err = float("nan")
            c_src[f, k] = src_dist[f, k]
            c_kind[f, k] = kind
            if tp is not None:
                c_tgt[f, k] = tgt_d[tp][f, k]
                err = abs(float(c_tgt[f, k] - c_src[f, k]))
            c_kept[f, k] = status == "kept" and tp is not None
            contacts.append(
                Contact(
                    f,
                    roles[k],
                    source.parts[part].name,
                    None if tp is None else target.parts[tp].name,
                    kind,
                    status,
                    err,
                )
            )
    return contacts, np.nan_to_num(c_src, nan=0.0), np.nan_to_num(c_tgt, nan=0.0), c_kept, c_kind


def _closest_on_part(scene: Scene, part: int, points: NDArray):
    """Closest points of ``points (n, 3)`` on one part of ``scene`` (a cached one-part scene)."""
    cache: dict = scene._extra.setdefault("part_scenes", {})  # type: ignore[assignment]
    if part not in cache:
        cache[part] = Scene(
            [scene.parts[part]], floor=None, name=f"{scene.name}/{scene.parts[part].name}"
        )
    return cache[part].closest_points(np.asarray(points, dtype=np.float32))


def _distance_to_part(scene: Scene, part: int, points: NDArray) -> NDArray:
    """Unsigned distance of ``points (n, 3)`` to one part of ``scene``."""
    return np.asarray(_closest_on_part(scene, part, points).distance, dtype=np.float64)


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
