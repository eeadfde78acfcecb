"""The whole-motion solve in NumPy: twin of ``rust/core/src/motion/`` (DESIGN.md §3.6).

Same inputs and outputs as the binding ``manipret._core.solve_motion_batch(skeleton, batch)``
(a :class:`manipret.ik.motion.MotionBatch`), the same math written once more in float64:
Gauss–Newton / Levenberg–Marquardt over the root position and the movable rotation unknowns
of every frame (rotation-vector increments for free joints, Euler angles within the limit box
for limited ones), with

* position targets ``w (p_j − t)`` (``w`` per frame and slot, 0 = off);
* posture ``w_p (x ⊖ x_ref)`` per unknown (root ``w_r``);
* capsule samples every ``spacing`` along each bone, one-sided ``w_c · max(0, r + margin − d)``
  against the furniture (signed distance, ray parity for open parts) and ``w_c ·
  max(0, r_floor − (y − floor))`` against the floor, re-linearised at every iteration;
* first and second time differences of the offset from the dynamics motion per group of
  unknowns, weighted by the joint's lever (its subtree's reach at rest);

block-banded normal equations solved by a block Cholesky over windows of ``window`` frames
that overlap by ``overlap`` and hold the two solved frames before them fixed. Dense per-frame
Jacobians instead of the core's sparse columns, all frames of a window at once, brute-force
scene queries (:mod:`manipret.twins.scene`): slow on purpose, the parity oracle and the
baseline of the core.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from manipret.body.rotations import limits_euler, quat_conjugate, quat_multiply, quat_rotate
from manipret.errors import InputError
from manipret.twins.collide import Obstacles, capsule_samples, setting

__all__ = ["solve_motion_batch"]

_F64 = NDArray[np.float64]
_PI = np.pi
_GIMBAL_MARGIN = 0.02
_FIXED, _EULER, _FREE = 0, 1, 2


def _euler_quat(e: _F64) -> _F64:
    """``Rz(z)·Ry(y)·Rx(x)`` of ``e = (..., 3)`` ``(x, y, z)``: quaternions ``(..., 4)``."""
    half = 0.5 * e
    c, s = np.cos(half), np.sin(half)
    qx = np.stack([s[..., 0], 0 * c[..., 0], 0 * c[..., 0], c[..., 0]], -1)
    qy = np.stack([0 * c[..., 1], s[..., 1], 0 * c[..., 1], c[..., 1]], -1)
    qz = np.stack([0 * c[..., 2], 0 * c[..., 2], s[..., 2], c[..., 2]], -1)
    return quat_multiply(quat_multiply(qz, qy), qx)


def _rotvec(q: _F64) -> _F64:
    """glam's ``to_scaled_axis`` of quaternions ``(..., 4)``: ``(..., 3)``."""
    v = q[..., :3]
    length = np.linalg.norm(v, axis=-1)
    ok = length >= 1e-8
    angle = 2.0 * np.arctan2(length, q[..., 3])
    return np.where(ok[..., None], v / np.where(ok, length, 1.0)[..., None] * angle[..., None], 0)


def _from_rotvec(v: _F64) -> _F64:
    """glam's ``from_scaled_axis`` of rotation vectors ``(..., 3)``: quaternions ``(..., 4)``."""
    length = np.linalg.norm(v, axis=-1, keepdims=True)
    axis = v / np.where(length > 0, length, 1.0)
    return np.concatenate([axis * np.sin(0.5 * length), np.cos(0.5 * length)], axis=-1)


def _normalize(q: _F64) -> _F64:
    """``q / |q|`` (no sign change, as glam's ``normalize``)."""
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


class _Model:
    """The skeleton seen as unknowns (the core's ``ik::model::Model``)."""

    def __init__(self, skeleton: Any, fixed: NDArray[np.bool_]) -> None:
        self.parents = np.asarray(skeleton.parents, dtype=np.int64)
        self.offsets = np.asarray(skeleton.offsets, np.float32).astype(np.float64)
        lo = np.asarray(skeleton.lower, np.float32).astype(np.float64)
        hi = np.asarray(skeleton.upper, np.float32).astype(np.float64)
        j = len(self.parents)
        width = hi - lo
        self.kind = np.full(j, _EULER)
        self.var = np.full(j, -1)
        movable = [True, True, True]
        for k in range(j):
            if fixed[k] or width[k].max() < 1e-7:
                self.kind[k] = _FIXED
            elif lo[k].max() <= -_PI + 1e-6 and hi[k].min() >= _PI - 1e-6:
                self.kind[k] = _FREE
            if self.kind[k] != _FIXED:
                self.var[k] = len(movable)
                movable += [bool(self.kind[k] == _FREE or width[k, a] > 1e-7) for a in range(3)]
        self.movable = np.array(movable)
        self.n = len(movable)
        eul = self.kind == _EULER
        cap = _PI / 2 - _GIMBAL_MARGIN
        hi[eul, 1] = np.minimum(hi[eul, 1], cap)
        lo[eul, 1] = np.minimum(np.maximum(lo[eul, 1], -cap), hi[eul, 1])
        self.lower, self.upper = lo, hi
        self.ancestors: list[list[int]] = [[] for _ in range(j)]
        for k in range(1, j):
            self.ancestors[k] = [*self.ancestors[self.parents[k]], int(self.parents[k])]
        # owner[v]: the joint of unknown v (-1 for the root position); below[j, v]: unknown v
        # belongs to a strict ancestor of j and may move (the point Jacobian's columns).
        self.owner = np.full(self.n, -1)
        for k in range(j):
            if self.var[k] >= 0:
                self.owner[self.var[k] : self.var[k] + 3] = k
        self.below = np.zeros((j, self.n), bool)
        for k in range(j):
            for a in self.ancestors[k]:
                if self.var[a] >= 0:
                    self.below[k, self.var[a] : self.var[a] + 3] = True
        self.below &= self.movable
        self.below[:, :3] = False

    def pose(self, rot: NDArray, root: NDArray) -> dict[str, _F64]:
        """Poses of ``F`` frames from local rotations ``(F, J, 4)`` and roots ``(F, 3)``,
        projected into the limits: dict of root, local, euler, pos, glob (float64)."""
        q = _normalize(np.asarray(rot, np.float32).astype(np.float64))
        free = self.kind == _FREE
        eul = np.clip(limits_euler(q), self.lower, self.upper)
        local = q.copy()
        local[:, ~free] = _euler_quat(eul[:, ~free])
        p = {"root": np.asarray(root, np.float32).astype(np.float64), "local": local, "euler": eul}
        return self.fk(p)

    def fk(self, p: dict[str, _F64]) -> dict[str, _F64]:
        f, j = p["local"].shape[:2]
        pos, glob = np.zeros((f, j, 3)), np.zeros((f, j, 4))
        for k in range(j):
            par = self.parents[k]
            if par < 0:
                pos[:, k] = p["root"] + self.offsets[k]
                glob[:, k] = p["local"][:, k]
            else:
                pos[:, k] = pos[:, par] + quat_rotate(glob[:, par], self.offsets[k])
                glob[:, k] = quat_multiply(glob[:, par], p["local"][:, k])
        p["pos"], p["glob"] = pos, glob
        return p

    def axes(self, p: dict[str, _F64]) -> _F64:
        """World rotation axis of each unknown, ``(F, n, 3)`` (root rows unused)."""
        f = len(p["root"])
        ax = np.zeros((f, self.n, 3))
        eye = np.eye(3)
        ident = np.tile([0.0, 0.0, 0.0, 1.0], (f, 1))
        for k, v in enumerate(self.var):
            if self.kind[k] == _FREE:
                ax[:, v : v + 3] = quat_rotate(p["glob"][:, k, None], eye)
            elif self.kind[k] == _EULER:
                par = self.parents[k]
                g = p["glob"][:, par] if par >= 0 else ident
                e = p["euler"][:, k]
                gz = quat_multiply(
                    g, _euler_quat(np.stack([0 * e[:, 2], 0 * e[:, 2], e[:, 2]], -1))
                )
                gzy = quat_multiply(
                    gz, _euler_quat(np.stack([0 * e[:, 1], e[:, 1], 0 * e[:, 1]], -1))
                )
                ax[:, v + 2] = quat_rotate(g, eye[2])
                ax[:, v + 1] = quat_rotate(gz, eye[1])
                ax[:, v] = quat_rotate(gzy, eye[0])
        return ax

    def apply(self, p: dict[str, _F64], dx: _F64) -> dict[str, _F64]:
        """The poses moved by the steps ``dx (F, n)`` (new dict)."""
        q = {"root": p["root"] + dx[:, :3], "local": p["local"].copy(), "euler": p["euler"].copy()}
        for k, v in enumerate(self.var):
            d = dx[:, v : v + 3]
            if self.kind[k] == _FREE:
                q["local"][:, k] = _normalize(quat_multiply(p["local"][:, k], _from_rotvec(d)))
            elif self.kind[k] == _EULER:
                e = np.clip(p["euler"][:, k] + d, self.lower[k], self.upper[k])
                q["euler"][:, k] = e
                q["local"][:, k] = _euler_quat(e)
        return self.fk(q)

    def offsets_from(self, p: dict[str, _F64], r: dict[str, _F64]) -> _F64:
        """``x ⊖ x_ref`` per unknown, ``(F, n)``: root difference, rotation vector of
        ``local⁻¹·ref`` negated (free joints), Euler differences (limited joints)."""
        f = len(p["root"])
        e = np.zeros((f, self.n))
        e[:, :3] = p["root"] - r["root"]
        for k, v in enumerate(self.var):
            if self.kind[k] == _FREE:
                d = quat_multiply(quat_conjugate(p["local"][:, k]), r["local"][:, k])
                d = np.where(d[:, 3:4] < 0, -d, d)
                e[:, v : v + 3] = -_rotvec(d)
            elif self.kind[k] == _EULER:
                e[:, v : v + 3] = p["euler"][:, k] - r["euler"][:, k]
        return e


def _take(p: dict[str, _F64], sl: slice) -> dict[str, _F64]:
    return {k: v[sl] for k, v in p.items()}


def _put(p: dict[str, _F64], sl: slice, q: dict[str, _F64]) -> None:
    for k in p:
        p[k][sl] = q[k]


@dataclass
class _Terms:
    """Everything a window's residuals need besides the poses."""

    m: _Model
    samples: tuple[NDArray, NDArray, _F64, _F64, _F64]  # parent, child, t, radius, floor radius
    obstacles: Obstacles
    weights: dict[str, float]
    lever: _F64

    def point_jacobian(self, p: dict[str, _F64], ax: _F64, fr: NDArray, joint: NDArray, pt: _F64):
        """``∂point/∂x`` ``(m, 3, n)`` of points ``pt (m, 3)`` moving with ``joint (m,)`` in
        frames ``fr (m,)`` (strict ancestors' movable unknowns and the root position)."""
        m = self.m
        anchor = p["pos"][fr[:, None], np.maximum(m.owner, 0)[None]]  # (m, n, 3)
        cols = np.cross(ax[fr], pt[:, None] - anchor) * m.below[joint][..., None]
        cols[:, :3] = np.eye(3)
        return np.swapaxes(cols, 1, 2)

    def frames(self, p: dict[str, _F64], ref: dict[str, _F64], targets: tuple, lin: bool):
        """Own terms of ``F`` frames: total cost, and with ``lin`` the blocks ``h (F, n, n)``
        and ``b (F, n)`` (``b = −Jᵀ r``)."""
        m, w = self.m, self.weights
        f, n = len(p["root"]), m.n
        h, b = np.zeros((f, n, n)), np.zeros((f, n))
        ax = m.axes(p) if lin else np.zeros((0, n, 3))
        cost = 0.0
        # Position targets.
        tf, tj, tp, tw = targets
        if len(tf):
            r = p["pos"][tf, tj] - tp
            cost += float(np.sum(tw**2 * np.sum(r * r, -1)))
            if lin:
                jac = self.point_jacobian(p, ax, tf, tj, p["pos"][tf, tj])
                w2 = (tw**2)[:, None, None]
                np.add.at(h, tf, w2 * np.einsum("mki,mkj->mij", jac, jac))
                np.add.at(b, tf, -(tw**2)[:, None] * np.einsum("mki,mk->mi", jac, r))
        # Posture.
        e = m.offsets_from(p, ref)
        w2p = np.where(np.arange(n) < 3, w["root"] ** 2, w["posture"] ** 2) * m.movable
        cost += float(np.sum(w2p * e * e))
        if lin:
            h[:, np.arange(n), np.arange(n)] += w2p
            b -= w2p * e
        # Collisions.
        par, chi, t, rad, frad = self.samples
        a, bb = p["pos"][:, par], p["pos"][:, chi]
        pts = (a + (bb - a) * t[:, None]).reshape(-1, 3)
        s = len(t)
        wc2 = w["collision"] ** 2
        for i, depth, dirs in self.obstacles.hits(
            pts, np.tile(rad, f), np.tile(frad, f), w["margin"]
        ):
            cost += float(np.sum(wc2 * depth * depth))
            if lin and len(i):
                fr, smp = i // s, i % s
                jac = self.point_jacobian(p, ax, fr, chi[smp], pts[i])
                g = -np.einsum("mk,mkn->mn", dirs, jac)
                np.add.at(h, fr, wc2 * np.einsum("mi,mj->mij", g, g))
                np.add.at(b, fr, -wc2 * g * depth[:, None])
        if lin:
            h[:, ~m.movable, ~m.movable] += 1.0
        return cost, h, b


def _offset_jacobian(e: _F64) -> _F64:
    """``∂e/∂δ`` ``(..., 3, 3)`` of free-joint offsets ``e (..., 3)`` (inverse right Jacobian
    of SO(3))."""
    th = np.linalg.norm(e, axis=-1)
    z = np.zeros_like(th)
    k = np.stack(
        [
            np.stack([z, -e[..., 2], e[..., 1]], -1),
            np.stack([e[..., 2], z, -e[..., 0]], -1),
            np.stack([-e[..., 1], e[..., 0], z], -1),
        ],
        -2,
    )
    small = th < 1e-4
    ths = np.where(small, 1.0, th)
    c = np.where(small, 1.0 / 12.0, 1.0 / ths**2 - (1.0 + np.cos(ths)) / (2.0 * ths * np.sin(ths)))
    return np.eye(3) + 0.5 * k + c[..., None, None] * (k @ k)


class _Temporal:
    """The groups of unknowns the temporal terms treat together, as a per-unknown lever
    weight and the free joints' 3-blocks."""

    def __init__(self, m: _Model, lever: _F64) -> None:
        self.lever = np.zeros(m.n)  # 0: not in a group
        self.lever[:3] = 1.0
        self.free_vars = []
        for k, v in enumerate(m.var):
            if m.kind[k] == _FREE:
                self.lever[v : v + 3] = lever[k]
                self.free_vars.append(v)
            elif m.kind[k] == _EULER:
                self.lever[v : v + 3] = np.where(m.movable[v : v + 3], lever[k], 0.0)
        self.n = m.n

    def jacobians(self, e: _F64) -> _F64:
        """Per frame the block-diagonal ``∂e/∂δ`` ``(F, n, n)``."""
        jac = np.tile(np.eye(self.n), (len(e), 1, 1))
        for v in self.free_vars:
            jac[:, v : v + 3, v : v + 3] = _offset_jacobian(e[:, v : v + 3])
        return jac

    def terms(self, e: _F64, jac: _F64 | None, fixed: int, weights: tuple[float, float], lin):
        """Cost of the first and second differences of the offsets ``e (W, n)`` (the first
        ``fixed`` frames held); with ``lin = (diag, sub1, sub2, b)`` their normal equations
        added on the unknown frames."""
        w_acc, w_vel = weights
        n_fr = len(e)
        stencils: list[tuple[int, tuple[float, ...], float]] = [
            (f, (-1.0, 1.0), w_vel) for f in range(n_fr - 1) if f + 1 >= fixed
        ]
        stencils += [(f, (1.0, -2.0, 1.0), w_acc) for f in range(n_fr - 2) if f + 2 >= fixed]
        cost = 0.0
        for f0, coef, w in stencils:
            if w <= 0.0:
                continue
            w2 = (w * self.lever) ** 2
            r = sum(c * e[f0 + i] for i, c in enumerate(coef))
            cost += float(np.sum(w2 * r * r))
            if lin is None or jac is None:
                continue
            diag, sub1, sub2, b = lin
            blocks = (diag, sub1, sub2)
            for i, ci in enumerate(coef):
                fi = f0 + i
                if fi < fixed:
                    continue
                li = fi - fixed
                b[li] -= ci * jac[fi].T @ (w2 * r)
                for k, ck in enumerate(coef[: i + 1]):
                    fk = f0 + k
                    if fk < fixed:
                        continue
                    blocks[i - k][li] += ci * ck * jac[fi].T @ (w2[:, None] * jac[fk])
        return cost


def _band_solve(diag: _F64, sub1: _F64, sub2: _F64, b: _F64) -> _F64 | None:
    """Solve the symmetric block-pentadiagonal system (lower blocks ``H(f, f)``, ``H(f, f−1)``,
    ``H(f, f−2)``, each ``(W, n, n)``) for ``b (W, n)`` by a block Cholesky; None when it is
    not positive definite."""
    w = len(diag)
    ld, l1, l2 = np.zeros_like(diag), np.zeros_like(sub1), np.zeros_like(sub2)
    tri = scipy.linalg.solve_triangular
    for f in range(w):
        # X L⁻ᵀ = (L⁻¹ Xᵀ)ᵀ (a general solve: LAPACK's triangular one is slower on blocks).
        if f >= 2:
            l2[f] = np.linalg.solve(ld[f - 2], sub2[f].T).T
        if f >= 1:
            x = sub1[f] - (l2[f] @ l1[f - 1].T if f >= 2 else 0.0)
            l1[f] = np.linalg.solve(ld[f - 1], x.T).T
        d = diag[f] - (l1[f] @ l1[f].T if f >= 1 else 0.0) - (l2[f] @ l2[f].T if f >= 2 else 0.0)
        try:
            ld[f] = np.linalg.cholesky(d)
        except np.linalg.LinAlgError:
            return None
    y = np.zeros_like(b)
    for f in range(w):
        rhs = b[f] - (l1[f] @ y[f - 1] if f >= 1 else 0.0) - (l2[f] @ y[f - 2] if f >= 2 else 0.0)
        y[f] = tri(ld[f], rhs, lower=True)
    x = np.zeros_like(b)
    for f in reversed(range(w)):
        rhs = y[f].copy()
        if f + 1 < w:
            rhs -= l1[f + 1].T @ x[f + 1]
        if f + 2 < w:
            rhs -= l2[f + 2].T @ x[f + 2]
        x[f] = tri(ld[f].T, rhs, lower=False)
    return x


def _levers(m: _Model) -> _F64:
    """Per joint: the farthest any descendant lies from it at rest (m), at least 5 cm."""
    j = len(m.parents)
    rest = np.zeros((j, 3))
    for k in range(1, j):
        rest[k] = rest[m.parents[k]] + m.offsets[k]
    lever = np.full(j, 0.05)
    for k in range(j):
        for a in m.ancestors[k]:
            lever[a] = max(lever[a], float(np.linalg.norm(rest[k] - rest[a])))
    return lever


def _window_targets(targets: tuple, lo: int, hi: int) -> tuple:
    """The targets of frames ``lo..hi``, frames counted from ``lo``."""
    tf, tj, tp, tw = targets
    sel = (tf >= lo) & (tf < hi)
    return tf[sel] - lo, tj[sel], tp[sel], tw[sel]


class _Solve:
    """One motion: its terms, references, dynamics and targets."""

    def __init__(self, terms: _Terms, temporal: _Temporal, refs, dynamics, targets, weights):
        self.t, self.tmp, self.refs, self.dyn = terms, temporal, refs, dynamics
        self.targets, self.tw = targets, weights

    def cost(self, poses: dict[str, _F64], span: tuple[int, int, int]) -> float:
        lo, start, hi = span
        own, _, _ = self.t.frames(
            _take(poses, slice(start, hi)), _take(self.refs, slice(start, hi)),
            _window_targets(self.targets, start, hi), False,
        )  # fmt: skip
        e = self.t.m.offsets_from(_take(poses, slice(lo, hi)), _take(self.dyn, slice(lo, hi)))
        return own + self.tmp.terms(e, None, start - lo, self.tw, None)

    def window(self, poses: dict[str, _F64], span: tuple[int, int, int], iterations: int) -> int:
        """Levenberg–Marquardt on frames ``start..hi`` (``lo..start`` held): iterations used."""
        lo, start, hi = span
        own = slice(start, hi)
        cost = self.cost(poses, span)
        lam, used = 1e-3, 0
        for _ in range(iterations):
            used += 1
            _, diag, b = self.t.frames(
                _take(poses, own), _take(self.refs, own),
                _window_targets(self.targets, start, hi), True,
            )  # fmt: skip
            e = self.t.m.offsets_from(_take(poses, slice(lo, hi)), _take(self.dyn, slice(lo, hi)))
            sub1, sub2 = np.zeros_like(diag), np.zeros_like(diag)
            self.tmp.terms(e, self.tmp.jacobians(e), start - lo, self.tw, (diag, sub1, sub2, b))
            n = diag.shape[1]
            d0 = diag[:, np.arange(n), np.arange(n)].copy()
            improved = False
            while lam < 1e8:
                damped = diag.copy()
                damped[:, np.arange(n), np.arange(n)] += lam * (d0 + 1e-6)
                dx = _band_solve(damped, sub1, sub2, b)
                if dx is None:
                    lam *= 10.0
                    continue
                old = _take(poses, own)
                old = {k: v.copy() for k, v in old.items()}
                _put(poses, own, self.t.m.apply(old, dx))
                c = self.cost(poses, span)
                if c < cost:
                    gain = (cost - c) / max(cost, 1e-12)
                    cost = c
                    lam = max(lam / 3.0, 1e-7)
                    # The core's only early stop (no convergence test: see the note in
                    # rust/core/src/motion/mod.rs, solve_window).
                    improved = gain > 1e-4
                    break
                _put(poses, own, old)
                lam *= 4.0
            if not improved:
                break
        return used


def _check(skeleton: Any, batch: Any) -> tuple[int, int, int]:
    """``(F, J, T)`` of a batch, or an InputError naming the field (the core's checks)."""
    j = len(skeleton.parents)
    t = len(batch.target_joints)
    f = len(batch.init_root)
    sizes = {
        "targets": (batch.targets, (f, t, 3)), "target_weights": (batch.target_weights, (f, t)),
        "ref_rot": (batch.ref_rot, (f, j, 4)), "ref_root": (batch.ref_root, (f, 3)),
        "init_rot": (batch.init_rot, (f, j, 4)), "init_root": (batch.init_root, (f, 3)),
        "dyn_rot": (batch.dyn_rot, (f, j, 4)), "dyn_root": (batch.dyn_root, (f, 3)),
        "fixed": (batch.fixed, (j,)),
    }  # fmt: skip
    for name, (a, shape) in sizes.items():
        if np.shape(a) != shape:
            raise InputError(f"solve_motion: {name} has shape {np.shape(a)}, expected {shape}")
    tj = np.asarray(batch.target_joints)
    if ((tj < 0) | (tj >= j)).any():
        raise InputError(f"solve_motion: target joint out of range ({j} joints)")
    bones = np.asarray(batch.bones).reshape(-1, 2)
    if len(bones) and not (np.asarray(skeleton.parents)[bones[:, 1]] == bones[:, 0]).all():
        raise InputError("solve_motion: a capsule is not a bone")
    w = np.asarray(batch.target_weights)
    if not (np.isfinite(batch.targets).all() and np.isfinite(w).all() and (w >= 0).all()):
        raise InputError("solve_motion: targets must be finite with weights >= 0")
    ok = (batch.window >= 3 and batch.overlap < batch.window and batch.fps > 0
          and batch.spacing > 1e-3)  # fmt: skip
    if not ok:
        raise InputError("solve_motion: fps > 0, spacing > 1 mm, window >= 3, overlap < window")
    return f, j, t


def solve_motion_batch(skeleton: Any, batch: Any) -> tuple[NDArray, NDArray, int]:
    """Twin of ``manipret._core.solve_motion_batch``: ``skeleton`` has ``parents (J,)``,
    ``offsets (J, 3)`` m, ``lower``/``upper (J, 3)`` rad (a :class:`~manipret.Skeleton` or
    the reference backend's skeleton); ``batch`` is a :class:`manipret.ik.motion.MotionBatch`
    whose ``furniture`` is None or has ``parts`` (``(vertices, faces)`` pairs or Parts: a
    :class:`~manipret.Scene`, the reference backend's scene). Returns rotations ``(F, J, 4)``
    float32 xyzw (``w >= 0``), roots ``(F, 3)`` float32 m, and the LM iterations used."""
    n_frames, n_joints, n_slots = _check(skeleton, batch)
    m = _Model(skeleton, np.asarray(batch.fixed, bool))
    w = {"posture": setting(batch.posture_weight), "root": setting(batch.root_weight),
         "collision": setting(batch.collision_weight), "margin": setting(batch.margin)}  # fmt: skip
    bones = np.asarray(batch.bones, np.int64).reshape(-1, 2)
    samples = capsule_samples(
        m.offsets, bones, batch.radii, batch.floor_radii, setting(batch.spacing)
    )
    lever = _levers(m)
    terms = _Terms(m, samples, Obstacles(batch.furniture, batch.floor), w, lever)
    k = setting(batch.fps) / 30.0
    tw = (setting(batch.acceleration_weight) * k * k, setting(batch.velocity_weight) * k)
    tw_arr = np.asarray(batch.target_weights, np.float32).astype(np.float64)
    tf, ts = np.nonzero(tw_arr > 0)
    tj = np.asarray(batch.target_joints, np.int64)[ts]
    tp = np.asarray(batch.targets, np.float32).astype(np.float64)[tf, ts]
    targets = (tf, tj, tp, tw_arr[tf, ts])
    refs = m.pose(batch.ref_rot, batch.ref_root)
    dyn = m.pose(batch.dyn_rot, batch.dyn_root)
    poses = m.pose(batch.init_rot, batch.init_root)
    solve = _Solve(terms, _Temporal(m, lever), refs, dyn, targets, tw)
    win, stride = int(batch.window), int(batch.window) - int(batch.overlap)
    iterations, start = 0, 0
    while start < n_frames:
        end = min(start + win, n_frames)
        held = min(start, 2)
        iterations += solve.window(poses, (start - held, start, end), int(batch.iterations))
        if end == n_frames:
            break
        start += stride
    rot = _normalize(poses["local"])
    rot = np.where(rot[..., 3:4] < 0, -rot, rot)
    return rot.astype(np.float32), poses["root"].astype(np.float32), iterations
