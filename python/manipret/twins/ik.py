"""Prioritised IK in plain NumPy: the parity oracle and baseline of :func:`manipret.solve_ik`.

Same signature and result as the core, and the core's algorithm: when a top-priority target
is off, the fast path (:mod:`manipret.twins.ik_fast`: Horn fit of the root, analytic two-bone
limbs); then damped least squares iterations where each priority level is solved in the null
space of the levels above (augmented-Jacobian projector), then a posture step in the null
space of every target, then the step is clamped into the joint limits and kept only if it
improves the levels in order; a second descent without the fast path when it left the top
level off. Dense NumPy solves instead of the core's Cholesky factors.
Limited joints are parametrised by their Euler angles ``(x, y, z)`` (``R = Rz·Ry·Rx``), free
joints (full ``±π`` box) by local rotation-vector increments. One problem at a time: slow.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray

from manipret.body.rotations import (
    limits_euler,
    quat_conjugate,
    quat_from_axis_angle,
    quat_from_euler,
    quat_multiply,
    quat_normalize,
    quat_rotate,
    quat_to_axis_angle,
)
from manipret.body.skeleton import Skeleton
from manipret.ik.solve import IkBatch, IkOptions, IKResult, PoseLike, prepare, result
from manipret.twins.ik_fast import fit_root, reach

__all__ = ["solve_ik", "solve_ik_batch"]

_PI = np.pi
_EPS = 1e-9
_GIMBAL_MARGIN = 0.02


def _euler_quat(e: NDArray[np.float64]) -> NDArray[np.float64]:
    """``Rz(z)·Ry(y)·Rx(x)`` of ``e = (x, y, z)``."""
    return quat_from_euler(e[..., ::-1], "ZYX")


def _rotvec(q: NDArray[np.float64]) -> NDArray[np.float64]:
    axis, angle = quat_to_axis_angle(q)
    return axis * angle[..., None]


class _Body:
    """The skeleton as unknowns: root position (3), then 3 per rotating joint."""

    def __init__(self, sk: Skeleton, fixed: NDArray[np.bool_] | None = None) -> None:
        self.parents = sk.parents.astype(int)
        self.offsets = sk.offsets.astype(np.float64)
        self.lo = sk.lower.astype(np.float64)
        self.hi = sk.upper.astype(np.float64)
        width = self.hi - self.lo
        j = len(sk)
        # End sites and zero-width joints come out at their (zero) box; joints fixed on
        # request keep their start rotation.
        self.reset = np.asarray(sk.end_sites, bool) | (width.max(axis=1) < 1e-7)
        self.fixed = self.reset | (np.zeros(j, bool) if fixed is None else fixed)
        self.free = (self.lo.max(axis=1) <= -_PI + 1e-6) & (self.hi.min(axis=1) >= _PI - 1e-6)
        # Euler y stays off gimbal lock (the limit box is checked on the |y| <= pi/2 angles).
        cap = _PI / 2 - _GIMBAL_MARGIN
        lim = ~self.free
        self.hi[lim, 1] = np.minimum(self.hi[lim, 1], cap)
        self.lo[lim, 1] = np.minimum(np.maximum(self.lo[lim, 1], -cap), self.hi[lim, 1])
        self.var = np.full(j, -1)
        movable = [True, True, True]
        for k in range(j):
            if not self.fixed[k]:
                self.var[k] = len(movable)
                movable += [bool(self.free[k] or width[k, a] > 1e-7) for a in range(3)]
        self.movable = np.array(movable)
        self.n = len(movable)
        # Bounds of each unknown (only Euler angles of limited joints have any).
        self.var_lo = np.full(self.n, -np.inf)
        self.var_hi = np.full(self.n, np.inf)
        for k, v in enumerate(self.var):
            if v >= 0 and not self.free[k]:
                self.var_lo[v : v + 3], self.var_hi[v : v + 3] = self.lo[k], self.hi[k]
        self.ancestors: list[list[int]] = [[] for _ in range(j)]
        for k in range(1, j):
            self.ancestors[k] = [*self.ancestors[self.parents[k]], int(self.parents[k])]

    def start(self, rot: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Local rotations and Euler angles of a pose, projected into the limits."""
        rot = quat_normalize(rot)
        eul = np.clip(limits_euler(rot), self.lo, self.hi)
        lim = ~self.free
        rot = rot.copy()
        rot[lim] = _euler_quat(eul[lim])
        return rot, eul

    def fk(self, rot: NDArray[np.float64], root: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
        j = len(self.parents)
        pos = np.zeros((j, 3))
        glob = np.zeros((j, 4))
        for k in range(j):
            p = self.parents[k]
            if p < 0:
                pos[k] = root + self.offsets[k]
                glob[k] = rot[k]
            else:
                pos[k] = pos[p] + quat_rotate(glob[p], self.offsets[k])
                glob[k] = quat_multiply(glob[p], rot[k])
        return pos, glob

    def axes(self, eul: NDArray, glob: NDArray) -> NDArray[np.float64]:
        ax = np.zeros((self.n, 3))
        eye = np.eye(3)
        for k, v in enumerate(self.var):
            if v < 0:
                continue
            if self.free[k]:
                ax[v : v + 3] = quat_rotate(glob[k], eye)
            else:
                g = glob[self.parents[k]] if self.parents[k] >= 0 else np.array([0, 0, 0, 1.0])
                gz = quat_multiply(g, quat_from_axis_angle(eye[2], eul[k, 2]))
                gzy = quat_multiply(gz, quat_from_axis_angle(eye[1], eul[k, 1]))
                ax[v + 2] = quat_rotate(g, eye[2])
                ax[v + 1] = quat_rotate(gz, eye[1])
                ax[v] = quat_rotate(gzy, eye[0])
        return ax

    def apply(self, rot: NDArray, eul: NDArray, root: NDArray, dx: NDArray) -> tuple:
        rot, eul = rot.copy(), eul.copy()
        root = root + dx[:3]
        for k, v in enumerate(self.var):
            if v < 0:
                continue
            d = dx[v : v + 3]
            if self.free[k]:
                ang = np.linalg.norm(d)
                if ang > 0:
                    rot[k] = quat_normalize(
                        quat_multiply(rot[k], quat_from_axis_angle(d / ang, ang))
                    )
            else:
                eul[k] = np.clip(eul[k] + d, self.lo[k], self.hi[k])
                rot[k] = _euler_quat(eul[k])
        return rot, eul, root

    def posture(self, rot, eul, root, ref_rot, ref_eul, ref_root) -> NDArray[np.float64]:
        d = np.zeros(self.n)
        d[:3] = ref_root - root
        for k, v in enumerate(self.var):
            if v < 0:
                continue
            if self.free[k]:
                d[v : v + 3] = _rotvec(quat_multiply(quat_conjugate(rot[k]), ref_rot[k]))
            else:
                d[v : v + 3] = ref_eul[k] - eul[k]
        return d


def _error(is_ori: bool, target: NDArray, pos: NDArray, glob: NDArray, j: int) -> NDArray:
    if is_ori:
        return _rotvec(quat_multiply(target, quat_conjugate(glob[j])))
    return target - pos[j]


def _compare(new, old, defer: bool) -> bool:
    """Lexicographic (prioritised) comparison of two evaluations; with ``defer`` a missed level
    left as it was passes the judgement on to the next level (the analytic stages)."""
    for cn, mn, co, mo in zip(new[0], new[1], old[0], old[1], strict=True):
        if mo and mn:
            continue
        if mo:
            return False
        if mn or cn < co * (1 - 1e-12):
            return True
        if not defer or cn > co * (1 + 1e-12):
            return False
    return bool(new[2] < old[2])


def _solve_one(body: _Body, levels, rot, root, ref_rot, ref_root, pw, iters, tol, limbs):
    """One problem: the fast path when a top-priority target is off, the LM descent, and, if
    the fast path left the top level off, a second descent from the start without it (the
    better end is kept)."""
    rot, eul = body.start(rot)
    ref_rot, ref_eul = body.start(ref_rot)
    root = root.astype(np.float64)
    ref_root = ref_root.astype(np.float64)

    def evaluate(rot, eul, root):
        pos, glob = body.fk(rot, root)
        costs, met = [], []
        for lvl in levels:
            r = [np.linalg.norm(_error(o, t, pos, glob, j)) for o, t, j, _ in lvl]
            costs.append(sum((w * x) ** 2 for (_, _, _, w), x in zip(lvl, r, strict=True)))
            met.append(max(r) <= 0.9 * tol)  # margin for the float32 output
        post = body.posture(rot, eul, root, ref_rot, ref_eul, ref_root)
        return costs, met, float(post @ post), pos, glob

    def descend(pose, ev, fast):
        if fast:
            cand = fit_root(body, levels, pose)
            if cand is not None:
                e = evaluate(*cand)
                if _compare(e, ev, False):
                    pose, ev = cand, e
            pose, ev = reach(body, levels, limbs, pose, ev, (ref_rot, ref_eul, ref_root),
                             evaluate, lambda n, o: _compare(n, o, True))  # fmt: skip
        return _descend_lm(body, levels, pose, ev, evaluate, pw, iters,
                           (ref_rot, ref_eul, ref_root))  # fmt: skip

    start = (rot, eul, root)
    ev0 = evaluate(*start)
    fast = bool(ev0[1]) and not ev0[1][0]
    pose, ev, it = descend(start, ev0, fast)
    if not fast or ev[1][0]:
        return pose[0], pose[2], it
    p2, e2, it2 = descend(start, ev0, False)
    best = p2 if _compare(e2, ev, False) else pose
    return best[0], best[2], it + it2


def _descend_lm(body, levels, pose, ev, evaluate, pw, iters, ref):
    """Levenberg–Marquardt with strict priorities from ``pose`` (evaluated ``ev``)."""
    rot, eul, root = pose
    ref_rot, ref_eul, ref_root = ref

    def better(new, old) -> bool:
        return _compare(new, old, False)

    lam, it = 1e-2, 0
    # Once every target is met, go on only while the posture still improves noticeably.
    improving = pw > 0 and ev[2] > 1e-12
    while it < iters and (not all(ev[1]) or improving):
        it += 1
        pos, glob = ev[3], ev[4]
        rows = _rows(body, levels, pos, glob, body.axes(eul, glob))
        post = body.posture(rot, eul, root, ref_rot, ref_eul, ref_root)
        accepted = False
        while lam <= 1e4 and not accepted:
            # Posture joins in once the top level is met (earlier it slows the targets down).
            top_met = ev[1][0] if ev[1] else True
            # A full posture step may spoil the met targets (it is free of them only to first
            # order): shorter ones are tried, then none.
            for scale in (1.0, 0.3, 0.0) if pw > 0 and top_met else (0.0,):
                dx = _limited_step(rows, post, body, lam, pw, eul, scale)
                cand = body.apply(rot, eul, root, dx)
                new = evaluate(*cand)
                # A step that spoils a met level (free of it only to first order) gets up to
                # two restoring steps before it is judged.
                for _ in range(2):
                    spoils = any(o and not m for m, o in zip(new[1], ev[1], strict=True))
                    if better(new, ev) or not spoils:
                        break
                    # Only the levels that were met are restored, lightly damped.
                    n_met = next((i for i, m in enumerate(ev[1]) if not m), len(ev[1]))
                    fix_rows = _rows(
                        body, levels[:n_met], new[3], new[4], body.axes(cand[1], new[4])
                    )
                    fix = _limited_step(fix_rows, post, body, 1e-4, pw, cand[1], 0.0)
                    cand = body.apply(cand[0], cand[1], cand[2], fix)
                    new = evaluate(*cand)
                if better(new, ev):
                    if all(ev[1]):
                        improving = ev[2] - new[2] > 1e-2 * ev[2]
                    rot, eul, root = cand
                    ev = new
                    accepted = True
                    break
            lam = max(lam * 0.3, 1e-6) if accepted else lam * 10
        if not accepted:
            break
    return (rot, eul, root), ev, it


def _rows(body, levels, pos, glob, ax):
    """Weighted Jacobian rows and desired changes of every level."""
    rows = []
    for lvl in levels:
        jac = np.zeros((3 * len(lvl), body.n))
        e = np.zeros(3 * len(lvl))
        for i, (is_ori, t, j, w) in enumerate(lvl):
            e[3 * i : 3 * i + 3] = w * _error(is_ori, t, pos, glob, j)
            if not is_ori:
                jac[3 * i : 3 * i + 3, :3] = w * np.eye(3)
            for a in body.ancestors[j] + ([j] if is_ori else []):
                v = body.var[a]
                if v < 0:
                    continue
                cols = ax[v : v + 3] if is_ori else np.cross(ax[v : v + 3], pos[j] - pos[a])
                jac[3 * i : 3 * i + 3, v : v + 3] = w * cols.T
        rows.append((jac * body.movable, e))
    return rows


def _limited_step(rows, post, body, lam, pw, eul, scale):
    """A step within the limits: unknowns that would leave their box are put on the bound and
    the step is solved again without them (a few rounds)."""
    x = np.zeros(body.n)
    for k, v in enumerate(body.var):
        if v >= 0 and not body.free[k]:
            x[v : v + 3] = eul[k]
    free = body.movable.copy()
    d0 = np.zeros(body.n)
    dx = _step(rows, post, body, lam, pw, free, d0, scale)
    for _ in range(4):
        out = free & ((x + dx < body.var_lo) | (x + dx > body.var_hi))
        if not out.any():
            break
        free &= ~out
        d0[out] = np.clip(x + dx, body.var_lo, body.var_hi)[out] - x[out]
        dx = _step(rows, post, body, lam, pw, free, d0, scale)
    return dx


def _step(rows, post, body, lam, pw, free, d0, scale):
    """One prioritised damped step, unknowns outside ``free`` held at ``d0``: each level in the
    null space of those above, then posture in the null space of all."""
    dx = d0.copy()
    aug = np.zeros((0, body.n))
    for jac, e in rows:
        jm = jac * free
        proj = np.eye(body.n)
        if len(aug):
            proj -= aug.T @ np.linalg.solve(aug @ aug.T + _EPS * np.eye(len(aug)), aug)
        a = jm @ proj
        r = e - jac @ dx
        dx += a.T @ np.linalg.solve(a @ a.T + lam**2 * np.eye(len(e)), r)
        aug = np.vstack([aug, jm])
    if pw > 0 and scale > 0:
        z = (post - dx) * free
        if len(aug):
            z -= aug.T @ np.linalg.solve(aug @ aug.T + _EPS * np.eye(len(aug)), aug @ z)
        dx += scale * pw / (pw + lam**2) * z
    return dx


def solve_ik(
    skeleton: Skeleton,
    targets: Mapping[str, ArrayLike],
    *,
    orientations: Mapping[str, ArrayLike] | None = None,
    priorities: Mapping[str, int] | None = None,
    weights: Mapping[str, ArrayLike] | None = None,
    reference: PoseLike | None = None,
    init: PoseLike | None = None,
    options: IkOptions | None = None,
) -> IKResult:
    """NumPy twin of :func:`manipret.solve_ik` (same arguments, :class:`IkOptions` and
    result, ``fixed`` joints included)."""
    p = prepare(
        skeleton,
        targets,
        orientations=orientations,
        priorities=priorities,
        weights=weights,
        reference=reference,
        init=init,
        options=options,
    )
    return result(p, *solve_ik_batch(skeleton, p))


def solve_ik_batch(skeleton: Skeleton, p: IkBatch) -> tuple[NDArray, ...]:
    """Twin of ``manipret._core.solve_ik_batch`` on a validated :class:`IkBatch` (limb chains
    ``p.limbs`` for the fast path): rotations ``(n, J, 4)``, roots
    ``(n, 3)``, position residuals ``(n, P)`` m, orientation residuals ``(n, O)`` rad,
    iterations ``(n,)``."""
    body = _Body(skeleton, p.fixed)
    j = len(skeleton)
    prios = sorted(set(p.pos_prio.tolist()) | set(p.ori_prio.tolist()))
    rots = np.zeros((p.n, j, 4))
    roots = np.zeros((p.n, 3))
    its = np.zeros(p.n, dtype=np.int32)
    for k in range(p.n):
        levels: list[list[tuple]] = [[] for _ in prios]
        for i, jt in enumerate(p.pos_joints):
            if p.pos_weights[k, i] > 0:
                t = p.positions[k, i].astype(np.float64)
                levels[prios.index(p.pos_prio[i])].append(
                    (False, t, int(jt), float(p.pos_weights[k, i]))
                )
        for i, jt in enumerate(p.ori_joints):
            if p.ori_weights[k, i] > 0:
                t = quat_normalize(p.orientations[k, i])
                levels[prios.index(p.ori_prio[i])].append(
                    (True, t, int(jt), float(p.ori_weights[k, i]))
                )
        levels = [lvl for lvl in levels if lvl]
        rot, root, it = _solve_one(
            body, levels, p.init_rot[k].astype(np.float64), p.init_root[k],
            p.ref_rot[k].astype(np.float64), p.ref_root[k], p.posture_weight, p.iterations,
            p.tolerance, np.asarray(p.limbs).reshape(-1, 3),
        )  # fmt: skip
        rots[k], roots[k], its[k] = rot, root, it
    # Output: fixed joints at their (zero) box, signs with w >= 0; residuals from the output.
    rots[:, body.reset] = _euler_quat(
        np.broadcast_to(body.lo[body.reset], (p.n, int(body.reset.sum()), 3))
    )
    rots = quat_normalize(rots)
    pos = np.zeros((p.n, j, 3))
    glob = np.zeros((p.n, j, 4))
    for k in range(p.n):
        pos[k], glob[k] = body.fk(rots[k], roots[k])
    pres = np.linalg.norm(p.positions - pos[:, p.pos_joints], axis=-1)
    if len(p.ori_joints):
        _, ang = quat_to_axis_angle(
            quat_multiply(p.orientations, quat_conjugate(glob[:, p.ori_joints]))
        )
    else:
        ang = np.zeros((p.n, 0))
    return rots, roots, pres, ang, its
