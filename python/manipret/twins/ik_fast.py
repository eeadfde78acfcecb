"""The IK's fast path in NumPy, twin of ``rust/core/src/ik/analytic.rs``: a Horn fit of the
root to the top-priority position targets, then analytic two-bone IK of every limb whose end
has a position target (bend about the middle joint's best hinge axis, swing, twist toward the
reference's bend), each stage kept only if it improves the prioritised cost.

A pose is ``(rot (J, 4), eul (J, 3), root (3,))`` of :class:`manipret.twins.ik._Body`; a
level is a list of ``(is_orientation, target, joint, weight)``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from manipret.body.rotations import (
    limits_euler,
    quat_conjugate,
    quat_from_axis_angle,
    quat_multiply,
    quat_rotate,
)

__all__ = ["fit_root", "reach", "horn"]

_F64 = NDArray[np.float64]
Pose = tuple[_F64, _F64, _F64]
_IDENT = np.array([0.0, 0.0, 0.0, 1.0])


def _euler_quat(e: _F64) -> _F64:
    from manipret.twins.ik import _euler_quat as eq

    return eq(e)


def set_local(body: Any, rot: _F64, eul: _F64, k: int, q: _F64) -> None:
    """Joint ``k``'s local rotation ``q`` (projected into its limits; fixed joints stay)."""
    if body.fixed[k]:
        return
    q = q / np.linalg.norm(q)
    if body.free[k]:
        rot[k] = q
    else:
        eul[k] = np.clip(limits_euler(q), body.lo[k], body.hi[k])
        rot[k] = _euler_quat(eul[k])


def horn(h: _F64) -> _F64 | None:
    """The rotation ``R`` maximising ``Σ w bᵢ·R aᵢ`` given ``H = Σ w aᵢ bᵢᵀ`` (Horn 1987), by
    the core's shifted power iteration: quaternion xyzw, or None."""
    (sxx, sxy, sxz), (syx, syy, syz), (szx, szy, szz) = h
    nm = np.array([
        [sxx + syy + szz, syz - szy, szx - sxz, sxy - syx],
        [syz - szy, sxx - syy - szz, sxy + syx, szx + sxz],
        [szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy],
        [sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz],
    ])  # fmt: skip
    shift = np.abs(nm).sum() + 1e-12
    v = np.array([1.0, 0.1, 0.1, 0.1])
    for _ in range(200):
        w = shift * v + nm @ v
        norm = float(np.sqrt(np.sum(w * w)))
        if norm < 1e-300 or not np.isfinite(norm):
            return None
        v = w / norm
    q = np.array([v[1], v[2], v[3], v[0]])
    return q / np.linalg.norm(q)


def fit_root(body: Any, levels: list, pose: Pose) -> Pose | None:
    """Kabsch/Horn fit of the root to the top-priority position targets (pivot: the root
    joint's own target at any level, else the weighted centroids)."""
    rot, eul, root = pose
    pos, _ = body.fk(rot, root)
    pts = [(pos[j], t, w * w) for is_ori, t, j, w in levels[0] if not is_ori] if levels else []
    if not pts:
        return None
    pinned = next((t for lvl in levels for is_ori, t, j, _ in lvl if not is_ori and j == 0), None)
    wsum = sum(w for _, _, w in pts)
    if pinned is not None:
        pc, tc = pos[0], pinned
    else:
        pc = sum(a * w for a, _, w in pts) / wsum
        tc = sum(b * w for _, b, w in pts) / wsum
    turn = _IDENT
    if len(pts) >= 3 and not body.fixed[0]:
        h = sum(w * np.outer(a - pc, b - tc) for a, b, w in pts)
        got = horn(h)
        if got is None:
            return None
        turn = got
    rot, eul = rot.copy(), eul.copy()
    new_root_joint = tc + quat_rotate(turn, pos[0] - pc)
    root = new_root_joint - body.offsets[0]
    set_local(body, rot, eul, 0, quat_multiply(turn, rot[0]))
    return rot, eul, root


def _arc(a: _F64, b: _F64) -> _F64:
    """glam's ``from_rotation_arc`` of unit vectors."""
    dot = float(a @ b)
    if dot > 1.0 - 2.0 * np.finfo(float).eps:
        return _IDENT.copy()
    if dot < -1.0 + 2.0 * np.finfo(float).eps:
        sign = 1.0 if a[2] >= 0 else -1.0
        k = -1.0 / (sign + a[2])
        ortho = np.array([a[0] * a[1] * k, sign + a[1] * a[1] * k, -a[1]])
        return quat_from_axis_angle(ortho, np.pi)
    c = np.cross(a, b)
    q = np.array([c[0], c[1], c[2], 1.0 + dot])
    return q / np.linalg.norm(q)


def _wrap(a: float) -> float:
    a = float(np.fmod(a, 2 * np.pi))
    return a - 2 * np.pi if a > np.pi else a + 2 * np.pi if a < -np.pi else a


def bend(body: Any, pose: Pose, q: Pose, limb: NDArray, d: float) -> Pose:
    """Bend limb ``[a, b, c]`` of ``q`` about the middle joint's best hinge axis (measured on
    ``pose``) so that ``|A − C| = d``."""
    a, b, c = (int(x) for x in limb)
    rot, eul, root = pose
    pos, glob = body.fk(rot, root)
    axes = body.axes(eul, glob)
    v0 = body.var[b]
    bc = (pos[c] - pos[b]) / np.linalg.norm(pos[c] - pos[b])
    best, score_best = -1, 0.0
    for s in range(3):
        if not body.movable[v0 + s]:
            continue
        rng = 2 * np.pi if body.free[b] else body.hi[b, s] - body.lo[b, s]
        score = rng * np.linalg.norm(np.cross(axes[v0 + s], bc))
        if score > 1e-6 and (best < 0 or score > score_best):
            best, score_best = s, score
    if best < 0:
        return q
    s, ax = best, axes[v0 + best]
    u, v = pos[a] - pos[b], pos[c] - pos[b]
    kk = (u @ u + v @ v - d * d) / 2.0
    r0 = (u @ ax) * (v @ ax)
    pp = u @ v - r0
    qq = u @ np.cross(ax, v)
    amp = float(np.sqrt(pp * pp + qq * qq))
    if amp <= 1e-12:
        return q
    base = np.arctan2(qq, pp)
    off = np.arccos(np.clip((kk - r0) / amp, -1.0, 1.0))
    cands = [_wrap(base + off), _wrap(base - off)]
    qrot, qeul, qroot = q[0].copy(), q[1].copy(), q[2]
    if not body.free[b]:
        lo, hi, x0 = body.lo[b, s], body.hi[b, s], eul[b, s]

        def dist(phi: float) -> tuple[float, float]:
            x = x0 + phi
            return (max(lo - x, 0.0) + max(x - hi, 0.0), abs(phi))

        phi = cands[0] if dist(cands[0]) <= dist(cands[1]) else cands[1]
        e = qeul[b].copy()
        e[s] += phi
        qeul[b] = np.clip(e, body.lo[b], body.hi[b])
        qrot[b] = _euler_quat(qeul[b])
    else:
        phi = cands[0] if abs(cands[0]) <= abs(cands[1]) else cands[1]
        _, qglob = body.fk(qrot, qroot)
        local_ax = quat_rotate(quat_conjugate(qglob[b]), ax)
        set_local(body, qrot, qeul, b, quat_multiply(qrot[b], quat_from_axis_angle(local_ax, phi)))
    return qrot, qeul, qroot


def two_bone(body: Any, pose: Pose, limb: NDArray, target: _F64, ref: Pose) -> Pose | None:
    """Analytic two-bone IK of limb ``[a, b, c]`` toward ``target``, pole from ``ref``."""
    a, b, c = (int(x) for x in limb)
    if body.parents[c] != b or body.parents[b] != a or body.fixed[a]:
        return None
    pos, _ = body.fk(pose[0], pose[2])
    l1, l2 = np.linalg.norm(pos[b] - pos[a]), np.linalg.norm(pos[c] - pos[b])
    ta = target - pos[a]
    if np.linalg.norm(ta) < 1e-9 or l1 < 1e-9 or l2 < 1e-9:
        return None
    d = float(np.clip(np.linalg.norm(ta), abs(l1 - l2) + 1e-9, l1 + l2 - 1e-9))
    q = (pose[0].copy(), pose[1].copy(), pose[2])
    if not body.fixed[b]:
        q = bend(body, pose, q, limb, d)
    qpos, qglob = body.fk(q[0], q[2])
    ca = qpos[c] - qpos[a]
    if np.linalg.norm(ca) < 1e-9:
        return None
    direction = ta / np.linalg.norm(ta)
    swing = _arc(ca / np.linalg.norm(ca), direction)
    world = quat_multiply(swing, qglob[a])
    bent = quat_rotate(swing, qpos[b] - qpos[a])
    rpos, rglob = body.fk(ref[0], ref[2])
    rb = rpos[b] - rpos[a]
    rc = rpos[c] - rpos[a]
    rc = rc / np.linalg.norm(rc) if np.linalg.norm(rc) > 0 else rc
    pole_ref = rb - rc * (rb @ rc)
    if np.linalg.norm(pole_ref) > 0.05 * l1:
        pole = quat_rotate(quat_multiply(qglob[0], quat_conjugate(rglob[0])), pole_ref)
        pb = bent - direction * (bent @ direction)
        pp = pole - direction * (pole @ direction)
        if np.linalg.norm(pb) > 1e-6 * l1 and np.linalg.norm(pp) > 1e-6 * l1:
            ang = np.arctan2(np.cross(pb, pp) @ direction, pb @ pp)
            world = quat_multiply(quat_from_axis_angle(direction, ang), world)
    par = body.parents[a]
    pglob = qglob[par] if par >= 0 else _IDENT
    rot, eul = q[0], q[1]
    set_local(body, rot, eul, a, quat_multiply(quat_conjugate(pglob), world))
    return rot, eul, q[2]


def reach(body: Any, levels: list, limbs: NDArray, pose: Pose, ev: Any, ref: Pose,
          evaluate: Callable[..., Any], better_deferring: Callable[[Any, Any], bool]):  # fmt: skip
    """Two-bone IK of every limb whose end has a position target (its highest-priority one),
    each kept only if it improves the cost (a missed level left as it was defers)."""
    for limb in limbs:
        end = int(limb[2])
        tgt = next((t for lvl in levels for is_ori, t, j, _ in lvl if not is_ori and j == end),
                   None)  # fmt: skip
        cand = None if tgt is None else two_bone(body, pose, limb, tgt, ref)
        if cand is not None:
            e = evaluate(*cand)
            if better_deferring(e, ev):
                pose, ev = cand, e
    return pose, ev
