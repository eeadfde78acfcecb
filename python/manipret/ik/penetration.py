"""Taking the body out of furniture: push-out rounds of the prioritised IK.

Body points along the bones (:func:`manipret.body.points.body_points`, the bone axes: no capsule
radius) that lie inside the furniture, or within a few millimetres of it, get an IK target
``margin`` outside, one priority level below the contacts:

* the push direction is the face normal without its component along the bone (a thigh under
  a seat rim is lifted over it, not driven through the underside); a bone tip deep in a thin
  part whose parent joint is outside goes back out on the parent's side;
* the point moves through the child joint of its bone, or through the parent when the child
  is held by a contact (a forearm under a hand on its target);
* the push ramps with the depth, in distance and in weight: nothing half a centimetre
  outside, the full way out from half a centimetre inside; rounds run while any point is
  in that band, so pushes fade in and out over frames instead of switching on and off;
* only the pushed limb (the pushed joint's grandparent and below) moves: every other joint
  keeps its rotation in the IK and the root its place (a limb hanging from the pelvis frees
  the body, with its key joints held), and joints pushed in an earlier round stay put, so
  the spine and head do not drift with a push.

The pose is solved again from where it was; a few rounds resolve what one round leaves.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from numpy.typing import NDArray

from manipret.body.points import body_point_joints, body_points
from manipret.body.skeleton import Skeleton
from manipret.constants import PENETRATION_TOLERANCE
from manipret.ik.solve import DEFAULT_POSTURE_WEIGHT, IkOptions, solve_ik
from manipret.scene.scene import Scene

__all__ = ["resolve_penetration"]

#: Points deeper than this (m) are pushed out.


def resolve_penetration(
    skeleton: Skeleton,
    rotations: NDArray,
    root_positions: NDArray,
    scene: Scene,
    targets: Mapping[str, NDArray],
    priorities: Mapping[str, int],
    reference: tuple[NDArray, NDArray],
    *,
    weights: Mapping[str, NDArray] | None = None,
    passes: int = 2,
    margin: float = 0.01,
    posture_weight: float = DEFAULT_POSTURE_WEIGHT,
    hold_weight: float = 1.0,
    soft_targets: Mapping[str, NDArray] | None = None,
    iterations: int = 30,
    keep: tuple[str, ...] = (),
    trusted: bool = False,
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Push the body of ``n`` poses out of ``scene``.

    rotations : (n, J, 4); root_positions : (n, 3); targets / priorities / weights : the IK
    targets that must keep holding (``(n, 3)`` each); reference : the posture reference.
    passes : push-out rounds; margin : how far outside (m) a point is pushed; hold_weight :
    weight of the targets that keep the joints outside the pushed limbs in place;
    soft_targets : ``{joint or role: (n, 3)}`` targets that yield to the pushes (a level
    below them): a contact being eased in, whose straight path may cross the furniture;
    iterations : LM iterations per round: a push target out of reach uses them all, and
        rounds are approximate anyway (the next round corrects).
    keep : joints whose rotations never change (joints without a role: they keep the
        input's rotations).
    trusted : take a point as inside an open part only where the metric's ray parity agrees
        (:func:`~manipret.report.volume.trusted_signed_distance`): an open mesh's face
        normals do not define an inside (an armchair's back put points 0.4 m above it 0.4 m
        "inside", and their pushes threw the arms 0.7 m). The reference-pose and clip
        generators keep the raw signs their shipped models and clips were made with.
    Returns new ``(rotations, root_positions)``.
    """
    sk = skeleton

    # Targets may name joints or roles; below they are keyed by joint name, so that a hand
    # given as ``left_hand`` is known to hold its joint.
    def canon(key: str) -> str:
        j = sk.lookup(key.split(":")[0])
        return key if j is None else sk.names[j]

    targets = {canon(k): v for k, v in targets.items()}
    priorities = {canon(k): v for k, v in priorities.items()}
    weights = {canon(k): v for k, v in weights.items()} if weights else None
    soft = {canon(k): v for k, v in (soft_targets or {}).items()}
    rot = np.asarray(rotations, dtype=np.float32)
    root = np.asarray(root_positions, dtype=np.float32)
    n = rot.shape[0]
    lay = _Layout(sk, targets, trusted)
    push_prio = max(priorities.values(), default=0) + 1
    was_pushed: set[int] = set()
    # Rounds run while any point is within the push band (``ramp / 2`` outside or deeper):
    # pushes fade in continuously there, so no frame switches them on at once.
    ramp = max(min(margin, 0.01), 1e-4)
    for _ in range(passes):
        pos = sk.forward(rot, root)
        pts = body_points(sk, pos)
        sd, normals = lay.surface(scene, pos, pts)
        if not (sd < 0.5 * ramp).any():
            break
        tg, w = _held_targets(targets, weights, n)
        pr = dict(priorities)
        hit_any = lay.pushes(pos, sd, normals, ramp, margin, push_prio, tg, w, pr)
        pushed = [sk.names.index(nm) for nm, lv in pr.items() if lv == push_prio]
        fixed: tuple[str, ...] = keep
        if pushed:
            fixed, held_now = lay.free_limb(pushed, was_pushed)
            fixed = tuple(dict.fromkeys(fixed + keep))
            # Joints pushed in an earlier round stay where that round put them.
            was_pushed.update(pushed)
            for j in held_now:
                name = sk.names[j]
                if name not in tg:
                    tg[name] = pos[:, j].astype(np.float64)
                    w[name] = np.where(hit_any, hold_weight, 0.0)
                    pr[name] = push_prio
        for name, v in soft.items():
            if name not in tg:  # neither pushed nor held
                tg[name] = np.broadcast_to(np.asarray(v, dtype=np.float64), (n, 3))
                w[name], pr[name] = np.ones(n), push_prio + 1
        res = solve_ik(
            sk,
            tg,
            priorities=pr,
            weights=w,
            reference=reference,
            init=(rot, root),
            options=IkOptions(posture_weight=posture_weight, iterations=iterations, fixed=fixed),
        )
        rot, root = res.rotations, res.root_positions
    return rot, root


def _held_targets(
    targets: Mapping[str, NDArray], weights: Mapping[str, NDArray] | None, n: int
) -> tuple[dict[str, NDArray], dict[str, NDArray]]:
    """The targets that keep holding in a push round, ``(n, 3)`` each, and their weights
    ``(n,)`` (1 unless given)."""
    tg = {
        name: np.broadcast_to(np.asarray(v, dtype=np.float64), (n, 3))
        for name, v in targets.items()
    }
    w = {name: np.ones(n) for name in tg}
    if weights:
        w.update(
            {
                name: np.broadcast_to(np.asarray(v, dtype=np.float64), (n,))
                for name, v in weights.items()
            }
        )
    return tg, w


class _Layout:
    """The body points of a skeleton seen by the push-out: which bone each point is on, how
    far along it, which joint moves it (the bone's child, or its parent when the child is held
    by a target) and about which anchor, and which joints hang below which."""

    def __init__(self, sk: Skeleton, targets: Mapping[str, NDArray], trusted: bool = False) -> None:
        self.sk = sk
        self.trusted = trusted
        owner = body_point_joints(sk)
        self.owner = owner
        nj = len(sk)
        self.nj = nj
        bones = np.nonzero((sk.parents >= 0) & (sk.bone_lengths() > 0))[0]
        self.bones = bones
        per_bone = (len(owner) - nj) // max(1, len(bones))
        self.per_bone = per_bone
        # Fraction along its bone of every body point (1 for the joints themselves).
        frac = np.concatenate(
            [np.ones(nj), np.tile((np.arange(per_bone) + 1.0) / (per_bone + 1.0), len(bones))]
        )
        # A point is pushed through the child joint of its bone, or through the parent when
        # the child is held by a contact (a forearm on the desk under a hand on its target);
        # the other end is the bone's anchor.
        held = np.array([sk.names[j] in targets for j in owner])
        self.mover = np.where(held & (sk.parents[owner] >= 0), sk.parents[owner], owner)
        self.lever = np.where(held, 1.0 - frac, frac)
        child_held = np.array([sk.names[c] in targets for c in bones])
        self.anchor_j = np.where(child_held, bones, sk.parents[bones])
        self.mover_j = np.where(child_held, sk.parents[bones], bones)
        # Body points of each bone past its anchor: the bone's inner points, then its mover.
        bone_pts = nj + np.arange(len(bones))[:, None] * per_bone + np.arange(per_bone)[None]
        self.bone_pts = np.concatenate([bone_pts, self.mover_j[:, None]], axis=1)
        bone_t = np.concatenate(
            [
                np.broadcast_to(frac[nj : nj + per_bone], (len(bones), per_bone)),
                np.ones((len(bones), 1)),
            ],
            axis=1,
        )
        bone_t = np.where(child_held[:, None], 1.0 - bone_t, bone_t)
        bone_t[:, -1] = 1.0
        self.bone_t = bone_t
        self.key_joints = [
            sk.role(r)
            for r in ("chest", "neck", "head", "left_hand", "right_hand", "left_foot", "right_foot")
            if r in sk.roles
        ]
        # subtree[a]: joint a and every joint below it.
        subtree = np.eye(nj, dtype=bool)
        for c in range(nj):
            b = int(sk.parents[c])
            while b >= 0:
                subtree[b, c] = True
                b = int(sk.parents[b])
        self.subtree = subtree

    def bone_dir(self, p: NDArray) -> NDArray:
        """Unit direction (parent to child) of every bone, ``(n, B, 3)``."""
        v = p[:, self.bones].astype(np.float64) - p[:, self.sk.parents[self.bones]]
        return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-9)

    def surface(self, scene: Scene, pos: NDArray, pts: NDArray) -> tuple[NDArray, NDArray]:
        """Signed distances ``(n, K)`` and outward normals ``(n, K, 3)`` of the body points
        ``pts`` as the push-out sees them (far-side and crossing rules applied)."""
        sk, owner = self.sk, self.owner
        n, k = pts.shape[:2]
        if self.trusted:
            from manipret.report.volume import trusted_signed_distance

            tsd, cp = trusted_signed_distance(scene, pts.reshape(-1, 3))
            sd = tsd.reshape(n, k)
        else:
            cp = scene.closest_points(pts.reshape(-1, 3))
            sd = cp.signed_distance.reshape(n, k).astype(np.float64)
        normals = cp.normal.reshape(n, k, 3).astype(np.float64)
        # Out through the parent joint's side: a bone tip deep in a thin part (fingertips in
        # a drafting board) has its nearest face on the far side; when the bone's parent joint
        # is outside, the point goes back out through the face the parent is above, by its
        # depth under that face's plane.
        par = np.where(sk.parents[owner] >= 0, sk.parents[owner], owner)
        p_sd, p_n = sd[:, par], normals[:, par]
        p_pt = cp.point.reshape(n, k, 3)[:, par].astype(np.float64)
        below = np.sum((pts.astype(np.float64) - p_pt) * p_n, axis=-1)
        far = (p_sd > 0) & (np.sum(normals * p_n, axis=-1) < 0) & (sd < 0)
        normals = np.where(far[..., None], p_n, normals)
        sd = np.where(far, np.minimum(below, sd), sd)
        return self.crossings(scene, pos, pts, sd, normals)

    def crossings(
        self, scene: Scene, pos: NDArray, pts: NDArray, sd: NDArray, normals: NDArray
    ) -> tuple[NDArray, NDArray]:
        """Depths and normals of bones that pass right through a part between their points.

        A bone that enters a part (a ray from its anchor joint toward the other end hits a
        face before that end) while none of its points is inside went through a part thinner
        than the points' spacing: its points past the entry are put on the entry face's inner
        side (depth below that face's plane, out along its normal). So an upper arm through a
        thin drafting board, elbow just under it, is taken back to the shoulder's side, as it
        is once the elbow is inside the board (the parent-side rule), instead of being
        pushed down until the elbow enters the board and then up."""
        anchor_j, mover_j, bone_pts, bone_t = (
            self.anchor_j,
            self.mover_j,
            self.bone_pts,
            self.bone_t,
        )
        cand = sd[:, anchor_j] > PENETRATION_TOLERANCE
        if not cand.any():
            return sd, normals
        fi, bi = np.nonzero(cand)
        got, t, hp, hn = _entry(
            scene,
            pos[fi, anchor_j[bi]].astype(np.float64),
            pos[fi, mover_j[bi]].astype(np.float64),
        )
        fi, bi, t, hp, hn = fi[got], bi[got], t[got], hp[got], hn[got]
        through = np.all(sd[fi[:, None], bone_pts[bi]] > -PENETRATION_TOLERANCE, axis=1)
        fi, bi, t, hp, hn = fi[through], bi[through], t[through], hp[through], hn[through]
        sd, normals = sd.copy(), normals.copy()
        for m in range(bone_pts.shape[1]):
            past = bone_t[bi, m] > t
            f, k = fi[past], bone_pts[bi[past], m]
            sd[f, k] = np.sum((pts[f, k].astype(np.float64) - hp[past]) * hn[past], axis=-1)
            normals[f, k] = hn[past]
        return sd, normals

    def pushes(self, pos, sd, normals, ramp, margin, push_prio, tg, w, pr) -> NDArray:
        """Add a push target (in ``tg``/``w``/``pr``, at ``push_prio``) for every mover joint
        with a point in the push band; returns ``(n,)`` bool, the problems with any push."""
        sk, nj, per_bone, lever, mover = self.sk, self.nj, self.per_bone, self.lever, self.mover
        n, k = sd.shape
        # Unit bone direction (parent to child) of every point's bone; zero for joints.
        along = np.zeros((n, k, 3))
        along[:, nj:] = np.repeat(self.bone_dir(pos), per_bone, axis=1)
        # Push direction: the face normal without its component along the bone (moving the
        # child joint along the bone does not take a bone point out), so a thigh under a seat
        # rim is lifted over it instead of being driven through the seat's underside.
        dirs = normals - np.sum(normals * along, axis=-1, keepdims=True) * along
        dn = np.linalg.norm(dirs, axis=-1, keepdims=True)
        dirs = np.where(dn > 0.3, dirs / np.maximum(dn, 1e-9), normals)
        # Continuous activation: 0 at ``ramp / 2`` outside the surface, 1 from ``ramp / 2``
        # inside (the target is still ``margin`` outside).
        act = np.clip((0.5 * ramp - sd) / ramp, 0.0, 1.0)
        ok = lever > 0.2
        need = (margin - sd) / np.maximum(lever, 0.5)[None]
        hit_any = ((act > 0) & ok[None]).any(axis=1)
        for j in np.unique(mover[((act > 0) & ok[None]).any(axis=0)]):
            name = sk.names[j]
            if name in tg:
                continue
            m = (mover == j)[None] & ok[None] & (act > 0)
            hit = m.any(axis=1)
            score = np.where(m, act * need, -np.inf)
            worst = np.argmax(score, axis=1)
            ar = np.arange(n)
            # The push itself fades in with the depth (a weight alone would not: the IK meets
            # a lone push target in full whatever its weight).
            push = (act[ar, worst] * need[ar, worst])[:, None] * dirs[ar, worst]
            tg[name] = np.where(hit[:, None], pos[:, j] + push, pos[:, j])
            w[name] = np.where(hit, act[ar, worst], 0.0)
            pr[name] = push_prio
        return hit_any

    def free_limb(
        self, pushed: list[int], was_pushed: set[int]
    ) -> tuple[tuple[str, ...], list[int]]:
        """The joints kept fixed in a push round and the joints held at their place.

        The limb that may move: the pushed joint's grandparent (its parent when the
        grandparent is the root) and everything below it, so a wrist swings about the
        shoulder, a knee about the hip, a fingertip about the wrist. Every other joint keeps
        its rotation in the solve and the root its place, so the rest of the body does not
        drift with a push (the IK's posture term alone lets the spine and head wander by
        centimetres), and the solve has only the limb's unknowns."""
        sk, nj = self.sk, self.nj
        free = np.zeros(nj, dtype=bool)
        from_root = False
        for j in pushed:
            a = int(sk.parents[j])
            if a >= 0 and sk.parents[a] > 0:
                a = int(sk.parents[a])
            free |= self.subtree[a] if a >= 0 else False
            from_root |= a >= 0 and sk.parents[a] == 0
        held_now = [j for j in (was_pushed - set(pushed)) if free[j]]
        if from_root:
            # A limb hanging from the pelvis (a thigh over a seat rim) may need the pelvis to
            # tilt: the whole body is free, and the trunk's and the other limbs' key joints
            # hold their places instead.
            held_now += [j for j in self.key_joints if not free[j]]
            free[:] = True
        if not free[0] or from_root:
            held_now.append(0)
        return tuple(sk.names[j] for j in np.flatnonzero(~free)), held_now


def _entry(
    scene: Scene, start: NDArray, end: NDArray
) -> tuple[NDArray[np.bool_], NDArray, NDArray, NDArray]:
    """Where segments ``start → end`` (both ``(m, 3)``) first enter a part.

    Returns ``(entered (m,), t (m,) fraction along the segment, point (m, 3), outward normal
    (m, 3) of the entry face)``; only hits strictly before ``end`` on a face the segment goes
    into (not out of) count."""
    d = end - start
    length = np.linalg.norm(d, axis=-1)
    m = len(start)
    if m == 0 or not (length > 1e-6).any():
        return np.zeros(m, dtype=bool), np.zeros(m), np.zeros((m, 3)), np.zeros((m, 3))
    hits = scene.raycast(start, np.where(length[:, None] > 1e-6, d, 0.0), float(length.max()))
    t = hits.distance.astype(np.float64) / np.maximum(length, 1e-12)
    got = hits.hit & (t < 1.0)
    hp = np.where(got[:, None], hits.point, 0.0).astype(np.float64)
    hn = np.zeros((m, 3))
    if got.any():
        hn[got] = scene.closest_points(hp[got]).normal
    got &= np.sum(hn * d, axis=-1) < 0
    return got, t, hp, hn
