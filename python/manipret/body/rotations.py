"""Quaternion and Euler-angle helpers in NumPy.

Glossary (DESIGN.md §2), used everywhere in manipret:

* right-handed, **Y up**, metres, radians; a skeleton at rest faces **+Z**, its left is **+X**;
* quaternions are **xyzw** (glam's order), arrays of shape ``(..., 4)``;
* rotation matrices act on column vectors: ``v' = R @ v``;
* an Euler order such as ``"ZYX"`` lists rotations as they are written left to right,
  ``R = Rz(a0) · Ry(a1) · Rx(a2)``, which is how BVH channel lists read
  (``Zrotation Yrotation Xrotation``); angles are given in that same order.
* joint limits are boxes on ``(x, y, z)`` for ``R = Rz(z) · Ry(y) · Rx(x)``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "quat_identity",
    "quat_normalize",
    "quat_multiply",
    "quat_conjugate",
    "quat_rotate",
    "quat_from_axis_angle",
    "quat_to_axis_angle",
    "quat_from_euler",
    "quat_to_euler",
    "quat_to_matrix",
    "quat_from_matrix",
    "quat_slerp",
    "limits_euler",
]

F = NDArray[np.float64]


def quat_identity(shape: tuple[int, ...] = ()) -> F:
    """Identity quaternions of shape ``shape + (4,)``."""
    q = np.zeros((*shape, 4))
    q[..., 3] = 1.0
    return q


def quat_normalize(q: ArrayLike) -> F:
    """``q / |q|`` with the sign fixed so that ``w >= 0``."""
    q = np.asarray(q, dtype=np.float64)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    q = q / np.where(n > 0, n, 1.0)
    return np.where(q[..., 3:4] < 0, -q, q)


def quat_multiply(a: ArrayLike, b: ArrayLike) -> F:
    """Hamilton product ``a · b`` (apply ``b`` first, then ``a``), broadcasting."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def quat_conjugate(q: ArrayLike) -> F:
    """The inverse of a unit quaternion."""
    q = np.array(q, dtype=np.float64)
    q[..., :3] *= -1.0
    return q


def quat_rotate(q: ArrayLike, v: ArrayLike) -> F:
    """Rotate vectors ``v (..., 3)`` by unit quaternions ``q (..., 4)``, broadcasting."""
    q = np.asarray(q, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    u = q[..., :3]
    w = q[..., 3:4]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def quat_from_axis_angle(axis: ArrayLike, angle: ArrayLike) -> F:
    """Rotation of ``angle`` radians about unit ``axis (..., 3)``."""
    axis = np.asarray(axis, dtype=np.float64)
    half = 0.5 * np.asarray(angle, dtype=np.float64)[..., None]
    return np.concatenate([axis * np.sin(half), np.cos(half)], axis=-1)


def quat_to_axis_angle(q: ArrayLike) -> tuple[F, F]:
    """``(axis (..., 3), angle (...))`` of unit quaternions; angle in ``[0, π]``."""
    q = quat_normalize(q)
    s = np.linalg.norm(q[..., :3], axis=-1)
    angle = 2.0 * np.arctan2(s, q[..., 3])
    axis = np.where(s[..., None] > 1e-12, q[..., :3] / np.maximum(s, 1e-12)[..., None], 0.0)
    axis = np.where(s[..., None] > 1e-12, axis, np.array([1.0, 0.0, 0.0]))
    return axis, angle


_AXES = {
    "X": np.array([1.0, 0.0, 0.0]),
    "Y": np.array([0.0, 1.0, 0.0]),
    "Z": np.array([0.0, 0.0, 1.0]),
}


def quat_from_euler(angles: ArrayLike, order: str = "ZYX") -> F:
    """Quaternions from Euler ``angles (..., 3)`` in radians, ``R = R[order[0]] · R[order[1]] · R[order[2]]``."""
    angles = np.asarray(angles, dtype=np.float64)
    order = order.upper()
    if sorted(order) != ["X", "Y", "Z"]:
        raise ValueError(f"Euler order must be a permutation of XYZ, got {order!r}")
    q = quat_identity(angles.shape[:-1])
    for i, ax in enumerate(order):
        q = quat_multiply(q, quat_from_axis_angle(_AXES[ax], angles[..., i]))
    return q


def quat_to_matrix(q: ArrayLike) -> F:
    """``(..., 3, 3)`` rotation matrices of unit quaternions."""
    q = quat_normalize(q)
    x, y, z, w = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def quat_from_matrix(m: ArrayLike) -> F:
    """Unit quaternions (``w >= 0``) of rotation matrices ``(..., 3, 3)``."""
    m = np.asarray(m, dtype=np.float64)
    t = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    cands = np.stack(
        [
            np.stack(
                [
                    m[..., 2, 1] - m[..., 1, 2],
                    m[..., 0, 2] - m[..., 2, 0],
                    m[..., 1, 0] - m[..., 0, 1],
                    1 + t,
                ],
                -1,
            ),
            np.stack(
                [
                    1 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2],
                    m[..., 0, 1] + m[..., 1, 0],
                    m[..., 0, 2] + m[..., 2, 0],
                    m[..., 2, 1] - m[..., 1, 2],
                ],
                -1,
            ),
            np.stack(
                [
                    m[..., 0, 1] + m[..., 1, 0],
                    1 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2],
                    m[..., 1, 2] + m[..., 2, 1],
                    m[..., 0, 2] - m[..., 2, 0],
                ],
                -1,
            ),
            np.stack(
                [
                    m[..., 0, 2] + m[..., 2, 0],
                    m[..., 1, 2] + m[..., 2, 1],
                    1 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2],
                    m[..., 1, 0] - m[..., 0, 1],
                ],
                -1,
            ),
        ],
        axis=-2,
    )
    diag = np.stack([t, m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]], -1)
    best = np.argmax(diag, axis=-1)
    q = np.take_along_axis(cands, best[..., None, None], axis=-2)[..., 0, :]
    return quat_normalize(q)


def quat_to_euler(q: ArrayLike, order: str = "ZYX") -> F:
    """Euler angles ``(..., 3)`` (radians, in ``order``) of unit quaternions; inverse of
    :func:`quat_from_euler` away from gimbal lock."""
    order = order.upper()
    if sorted(order) != ["X", "Y", "Z"]:
        raise ValueError(f"Euler order must be a permutation of XYZ, got {order!r}")
    m = quat_to_matrix(q)
    i, j, k = ("XYZ".index(c) for c in order)
    # R = Ri(a) Rj(b) Rk(c): the parity says whether (i, j, k) is a cyclic permutation.
    sign = 1.0 if (j - i) % 3 == 1 else -1.0
    b = np.arcsin(np.clip(sign * m[..., i, k], -1.0, 1.0))
    a = np.arctan2(-sign * m[..., j, k], m[..., k, k])
    c = np.arctan2(-sign * m[..., i, j], m[..., i, i])
    return np.stack([a, b, c], axis=-1)


def limits_euler(q: ArrayLike) -> F:
    """``(x, y, z)`` angles of ``q`` in the joint-limit convention ``R = Rz(z)·Ry(y)·Rx(x)``."""
    zyx = quat_to_euler(q, "ZYX")
    return zyx[..., ::-1].copy()


def quat_slerp(a: ArrayLike, b: ArrayLike, t: ArrayLike) -> F:
    """Spherical interpolation from ``a`` (t=0) to ``b`` (t=1), shortest path, broadcasting."""
    a = quat_normalize(a)
    b = quat_normalize(b)
    t = np.asarray(t, dtype=np.float64)[..., None]
    d = np.sum(a * b, axis=-1, keepdims=True)
    b = np.where(d < 0, -b, b)
    d = np.abs(d)
    theta = np.arccos(np.clip(d, -1.0, 1.0))
    s = np.sin(theta)
    small = s < 1e-6
    wa = np.where(small, 1.0 - t, np.sin((1.0 - t) * theta) / np.where(small, 1.0, s))
    wb = np.where(small, t, np.sin(t * theta) / np.where(small, 1.0, s))
    return quat_normalize(wa * a + wb * b)
