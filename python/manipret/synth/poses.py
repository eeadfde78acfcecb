"""Synthetic human–desk interaction data (no captured data comes with the paper).

Seated and standing poses of the paper's **12 interaction types** at any workplace, built by
the rules of :mod:`manipret.synth.rules` (a table of ranges) with natural random variation
and solved by the IK core. Workplaces come from :func:`manipret.scene.workplace.workplace_of`
(any scene) or :func:`manipret.synth.furniture.synthetic_workplace` (procedural furniture).
A pose is placed in the workplace's frame: ``forward`` points from the user into the desk,
``left = up × forward``.

Everything is seeded: the same seed gives the same data.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from manipret.body.gaze import aim_head
from manipret.body.motion import Motion
from manipret.body.posture import elbow_hints
from manipret.body.rotations import quat_from_axis_angle, quat_from_euler, quat_multiply
from manipret.body.skeleton import Skeleton
from manipret.errors import InputError
from manipret.ik.penetration import resolve_penetration
from manipret.ik.solve import IkOptions, solve_ik
from manipret.scene.scene import Scene
from manipret.scene.workplace import Workplace
from manipret.synth.checks import (
    PENETRATION_LIMIT,
    TARGET_TOLERANCE,
    capsule_depth,
    target_error,
)
from manipret.synth.furniture import synthetic_workplace
from manipret.synth.rules import INTERACTION_TYPES, MANIPULATING, Batch, Shrunk, rules

__all__ = [
    "INTERACTION_TYPES",
    "MANIPULATING",
    "Participant",
    "participants",
    "synthetic_workplace",
    "Poses",
    "synthesize_poses",
    "synthesize_clip",
]


@dataclass
class Participant:
    """A synthetic person: a skeleton of a given height and proportions."""

    name: str
    skeleton: Skeleton

    @property
    def height(self) -> float:
        """Standing height, metres (:attr:`Skeleton.stature`: also for a BVH rig)."""
        return self.skeleton.stature


def participants(
    count: int = 10, seed: int = 0, heights: tuple[float, float] = (1.52, 1.92)
) -> list[Participant]:
    """``count`` people, heights spread evenly over ``heights`` (m; default 1.52–1.92 m),
    segment proportions varied by up to ±6 % (legs, arms, trunk) so that no two share a build."""
    rng = np.random.default_rng(seed)
    hs = np.linspace(heights[0], heights[1], count) if count > 1 else np.array([1.75])
    out = []
    for i, h in enumerate(hs):
        props = {
            k: float(rng.uniform(0.94, 1.06))
            for k in ("thigh", "shin", "upper_arm", "forearm", "spine1", "spine2", "neck")
        }
        out.append(Participant(f"p{i:02d}", Skeleton.default(height=float(h), proportions=props)))
    return out


def _reference_pose(sk: Skeleton, b: Batch) -> NDArray[np.float32]:
    rot = np.asarray(sk.rest_rotations(b.n), dtype=np.float64)
    rot[:, sk.role("pelvis")] = b.root_rot
    for k, name in enumerate(("Spine", "Spine1", "Spine2")):
        e = np.stack([b.spine[:, k], b.twist / 3.0, np.zeros(b.n)], axis=1)
        rot[:, sk.index(name)] = quat_from_euler(e[:, ::-1], "ZYX")
    # Arms hang down rather than stay in the T-pose: a better start for the IK.
    for name, sgn in (("LeftArm", 1.0), ("RightArm", -1.0)):
        rot[:, sk.index(name)] = quat_from_euler(np.array([-sgn * 1.2, -sgn * 0.3, 0.0]), "ZYX")
    for name in ("LeftForeArm", "RightForeArm"):
        sgn = 1.0 if name.startswith("Left") else -1.0
        rot[:, sk.index(name)] = quat_from_euler(np.array([0.0, -sgn * 0.8, 0.0]), "ZYX")
    return rot.astype(np.float32)


@dataclass
class Poses:
    """A batch of synthetic poses of one skeleton layout.

    rotations : (n, J, 4) float32 xyzw; root_positions : (n, 3) float32 m;
    positions : (n, J, 3) float32 world joint positions, m;
    kind : (n,) interaction type names; label : (n,) bool, manipulating;
    participant : (n,) int, index into ``skeletons``; workplace : (n,) int, index into
    ``workplaces``; clip : (n,) int, the batch (one participant, workplace and type) a pose
    was made in; residual : (n,) float32, worst hard-target error of the final pose (forward
    kinematics), m; penetration : (n,) float32, deepest capsule overlap with the furniture, m.
    dropped : interaction type → {"targets": poses dropped for missing a hard target by more
    than 1 cm, "penetration": poses dropped for entering the furniture} (kept poses only
    remain in the arrays).
    """

    rotations: NDArray[np.float32]
    root_positions: NDArray[np.float32]
    positions: NDArray[np.float32]
    kind: NDArray[np.str_]
    label: NDArray[np.bool_]
    participant: NDArray[np.int32]
    workplace: NDArray[np.int32]
    residual: NDArray[np.float32]
    skeletons: list[Skeleton]
    workplaces: list[Workplace]
    clip: NDArray[np.int32] = field(default_factory=lambda: np.zeros(0, dtype=np.int32))
    penetration: NDArray[np.float32] = field(default_factory=lambda: np.zeros(0, dtype=np.float32))
    dropped: dict[str, dict[str, int]] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.rotations.shape[0])

    @property
    def n_dropped(self) -> int:
        """Poses dropped by the checks, all types."""
        return sum(sum(d.values()) for d in self.dropped.values())


def _toe_targets(sk: Skeleton, b: Batch, forward: NDArray, floor: float) -> dict[str, NDArray]:
    """Toe-base targets ``{joint: (n, 3)}`` of a flat foot: ahead of each ankle target by the
    foot's length, at the height a flat foot holds them above the floor."""
    out = {}
    for foot, toe in (("LeftFoot", "LeftToeBase"), ("RightFoot", "RightToeBase")):
        if foot in b.targets and toe in sk.names:
            off = sk.offsets[sk.index(toe)]
            ankle = b.targets[foot]
            t = ankle + forward * float(np.hypot(off[0], off[2]))
            t[:, 1] = ankle[:, 1] + float(off[1])
            out[toe] = np.maximum(t, [-np.inf, floor + 0.005, -np.inf])
    return out


def _above(
    elbow: NDArray,
    hand: NDArray,
    plane: tuple[NDArray, NDArray],
    sk: Skeleton,
    lift: float = 0.045,
) -> NDArray[np.float64]:
    """Elbow hints ``(n, 3)`` of hands resting on the work surface (less than 10 cm above
    its plane) raised to ``lift`` (m, for a 1.75 m body; the upper arm's capsule radius by
    default) above it: the forearm lies on the desk and clears its front edge instead of
    cutting through it."""
    edge, normal = plane
    want = lift * sk.stature / 1.75
    lift = (elbow - edge) @ normal
    on = (hand - edge) @ normal < 0.10
    up = np.where(on, np.maximum(0.0, want - lift), 0.0)
    return np.asarray(elbow + up[:, None] * normal, dtype=np.float64)


def _solve(
    sk: Skeleton,
    b: Batch,
    *,
    warm: tuple[NDArray, NDArray] | None = None,
    soft: dict[str, NDArray] | None = None,
    plane: tuple[NDArray, NDArray] | None = None,
) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.float32]]:
    """IK of a batch: its targets (hard but the head's), elbow hints and ``soft`` targets
    (priority 1), then the head aimed at the gaze point. ``plane`` (edge point, normal) keeps
    the elbow hints of hands on the work surface above it (:func:`_above`). Returns
    rotations, root positions and the IK's worst hard-target residuals (m)."""
    ref = _reference_pose(sk, b)
    priorities = {k: 0 for k in b.targets}
    if "Head" in priorities:
        priorities["Head"] = 1
    targets, weights = dict(b.targets), dict(b.weights)
    for name, t in (soft or {}).items():
        targets[name], weights[name], priorities[name] = t, np.full(b.n, 0.5), 1
    # Elbows hang below the shoulder–hand line and a little outward, as people hold them:
    # a soft target (priority 1) that keeps the arm's swivel natural.
    ref_pos = sk.forward(ref, b.pelvis.astype(np.float32))
    for elbow, (hand, t) in elbow_hints(sk, ref_pos, b.targets).items():
        if elbow not in targets:
            if plane is not None:
                t = _above(t, b.targets[hand], plane, sk, 0.045)
            targets[elbow] = t
            weights[elbow] = weights[hand] * 0.5
            priorities[elbow] = 1
    res = solve_ik(
        sk,
        targets,
        orientations=b.orientations or None,
        priorities=priorities,
        weights=weights,
        reference=(ref, b.pelvis),
        init=warm if warm is not None else (ref, b.pelvis),
    )
    rot = aim_head(
        sk, res.rotations, res.root_positions, b.gaze if b.gaze is not None else b.pelvis
    )
    worst = np.zeros(b.n, dtype=np.float32)
    # The worst error over the hard (priority 0) targets; the head's is only a preference.
    for name, r in res.residuals.items():
        if ":" not in name and priorities.get(name, 0) == 0:
            worst = np.maximum(worst, np.where(b.weights.get(name, np.ones(b.n)) > 0, r, 0.0))
    return rot, res.root_positions, worst


def _hard(b: Batch) -> set[str]:
    """The batch's hard (priority-0) targets: every one a rule set except the head's."""
    return {k for k in b.targets if k != "Head"}


def capture_noise(
    sk: Skeleton, b: Batch, rot: NDArray, root: NDArray, sd_deg: float, rng: np.random.Generator
) -> NDArray[np.float32]:
    """Rotations ``(n, J, 4)`` float32 with capture-like jitter: every joint turned about a
    random axis by a normal angle (``sd_deg`` degrees per axis component), then the hard
    targets re-met by a short IK from the jittered pose (which it keeps where the targets
    leave it free: the head, the trunk's share of a reach, the wrists)."""
    n, j = rot.shape[:2]
    return _jitter(sk, b, rot, root, rng.normal(0.0, np.radians(sd_deg), (n, j, 3)))


def _jitter(sk: Skeleton, b: Batch, rot: NDArray, root: NDArray, v: NDArray) -> NDArray[np.float32]:
    """:func:`capture_noise` with its draws given: ``v`` ``(n, J, 3)`` rotation vectors, rad."""
    angle = np.linalg.norm(v, axis=-1)
    axis = v / np.maximum(angle, 1e-12)[..., None]
    noisy = quat_multiply(np.asarray(rot, dtype=np.float64), quat_from_axis_angle(axis, angle))
    noisy32 = noisy.astype(np.float32)
    hard = sorted(_hard(b))
    res = solve_ik(
        sk,
        {k: b.targets[k] for k in hard},
        priorities={k: 0 for k in hard},
        weights={k: b.weights[k] for k in hard},
        reference=(noisy32, root),
        init=(noisy32, root),
        options=IkOptions(iterations=30),
    )
    return res.rotations


def _push_out(
    sk: Skeleton, b: Batch, rot: NDArray, root: NDArray, scene: Scene
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """The body pushed out of the furniture (:func:`manipret.ik.penetration.resolve_penetration`)
    with the hard targets holding."""
    hard = sorted(_hard(b))
    return resolve_penetration(
        sk,
        rot,
        root,
        scene,
        {k: b.targets[k] for k in hard},
        {k: 0 for k in hard},
        (np.asarray(rot, dtype=np.float32), np.asarray(root, dtype=np.float32)),
        weights={k: b.weights[k] for k in hard},
    )


def make_batch(
    sk: Skeleton, wp: Workplace, b: Batch, noise: NDArray | None
) -> tuple[NDArray, NDArray, NDArray, NDArray, NDArray, NDArray]:
    """One batch solved (:func:`_solve`), jittered by the drawn ``noise`` (:func:`_jitter`),
    pushed out of the furniture and checked: rotations, root positions, joint positions,
    hard-target error ``(n,)`` m, capsule depth ``(n,)`` m and bone crossings ``(n,)``."""
    soft = _toe_targets(sk, b, wp.forward, wp.floor)
    rot, root, _ = _solve(sk, b, soft=soft, plane=(wp.edge, wp.normal))
    if noise is not None:
        rot = _jitter(sk, b, rot, root, noise)
    if wp.scene is not None:
        rot, root = _push_out(sk, b, rot, root, wp.scene)
    pos = sk.forward(rot, root)
    res = target_error(sk, pos, b.targets, b.weights, _hard(b))
    pen = np.zeros(b.n, dtype=np.float32)
    through = np.zeros(b.n, dtype=bool)
    if wp.scene is not None:
        pen, through = capsule_depth(sk, pos, wp.scene)
    return rot, root, pos, res, pen, through


def synthesize_poses(
    kinds: Sequence[str],
    workplaces: Sequence[Workplace],
    people: Sequence[Participant],
    per_combination: int | Sequence[int],
    seed: int = 0,
    variation: float = 1.0,
    *,
    noise_deg: float = 0.0,
    check: bool = True,
    transients: bool = True,
    table: dict[str, Any] | None = None,
    jobs: int = 1,
    progress: Callable[[int, int], None] | None = None,
) -> Poses:
    """Poses for every (kind, workplace, participant) combination, ``per_combination`` each
    before the checks (one count, or one per workplace).

    ``variation`` scales the random spread of every rule (1: natural variation);
    ``noise_deg`` adds capture-like rotation jitter (:func:`capture_noise`); with ``check``,
    poses that miss a hard target by more than 1 cm or enter the furniture
    (:mod:`manipret.synth.checks`) are dropped and counted in ``Poses.dropped``; without
    ``transients`` the rules make steady postures (no glance, reach or resting look);
    ``table`` is the rule table (:func:`manipret.synth.rules.rules`); ``jobs`` processes solve the batches (the same poses at any count). ``progress(done, total)`` is called after each batch."""
    base = np.random.default_rng(seed)
    noise_rng = np.random.default_rng([seed, 7])
    rng: Any = base if variation == 1.0 else Shrunk(base, variation)
    from manipret.synth.pool import Task, solve_batches

    keys = ("rot", "root", "pos", "kind", "pi", "wi", "res", "pen", "clip")
    out: dict[str, list] = {k: [] for k in keys}
    dropped = {k: {"targets": 0, "penetration": 0} for k in kinds}
    counts = (
        [int(per_combination)] * len(workplaces)
        if isinstance(per_combination, int)
        else [int(c) for c in per_combination]
    )
    if len(counts) != len(workplaces):
        raise InputError(f"per_combination: {len(counts)} counts for {len(workplaces)} workplaces")
    # The draws first, in the order of one pass (the same data at any ``jobs``), then the
    # batches solved and checked, in order, in ``jobs`` processes (:mod:`manipret.synth.pool`).
    tasks: list[Task] = []
    for pi, person in enumerate(people):
        sk = person.skeleton
        for wi, wp in enumerate(workplaces):
            for kind in kinds:
                b = rules(kind, wp, sk, counts[wi], rng, transients=transients, table=table)
                v = (
                    noise_rng.normal(0.0, np.radians(noise_deg), (b.n, len(sk.names), 3))
                    if noise_deg > 0
                    else None
                )
                tasks.append(Task(pi, wi, kind, b, v))
    made = solve_batches(people, workplaces, tasks, jobs=jobs, progress=progress)
    for done, (t, (rot, root, pos, res, pen, through)) in enumerate(zip(tasks, made, strict=True)):
        keep = np.ones(t.b.n, dtype=bool)
        if check:
            miss = res > TARGET_TOLERANCE
            inside = ~miss & ((pen > PENETRATION_LIMIT) | through)
            dropped[t.kind]["targets"] += int(miss.sum())
            dropped[t.kind]["penetration"] += int(inside.sum())
            keep = ~miss & ~inside
        k = int(keep.sum())
        for key, arr in (("rot", rot), ("root", root), ("pos", pos), ("res", res), ("pen", pen)):
            out[key].append(arr[keep])
        out["kind"] += [t.kind] * k
        out["pi"] += [t.pi] * k
        out["wi"] += [t.wi] * k
        out["clip"] += [done] * k
    kind_arr = np.array(out["kind"], dtype=str)
    return Poses(
        np.concatenate(out["rot"]),
        np.concatenate(out["root"]),
        np.concatenate(out["pos"]),
        kind_arr,
        np.array([INTERACTION_TYPES[k] for k in kind_arr], dtype=bool),
        np.array(out["pi"], dtype=np.int32),
        np.array(out["wi"], dtype=np.int32),
        np.concatenate(out["res"]),
        [p.skeleton for p in people],
        list(workplaces),
        np.array(out["clip"], dtype=np.int32),
        np.concatenate(out["pen"]),
        dropped,
    )


def synthesize_clip(
    kinds: Sequence[str] | str,
    workplace: Workplace,
    person: Participant | None = None,
    frames: int = 120,
    fps: float = 30.0,
    seed: int = 0,
    keyframe_every: float = 0.8,
    settle: bool = True,
) -> tuple[Motion, NDArray[np.str_]]:
    """A motion clip: ``kinds`` (one or several, each for an equal share of ``frames``) with
    keyframes every ``keyframe_every`` seconds, IK targets interpolated smoothly between them
    and each frame warm-started from the previous one; with ``settle`` and a workplace with
    furniture, the frames are then solved as one motion out of that furniture
    (:mod:`manipret.synth.clips`). Returns the motion and the per-frame interaction type."""
    from manipret.synth.clips import build_clip

    clip = build_clip(kinds, workplace, person, frames, fps, seed, keyframe_every, settle)
    return clip.motion, clip.frame_kind
