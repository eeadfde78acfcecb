"""Writing BVH files: :func:`save_bvh` (the format and its mapping are described in
:mod:`manipret.io.bvh`, whose :func:`~manipret.io.bvh.load_bvh` reads what this writes back
bit for bit)."""

from __future__ import annotations

import os

import numpy as np
from numpy.typing import NDArray

from manipret.body.motion import Motion
from manipret.body.rotations import quat_to_matrix
from manipret.errors import BvhError
from manipret.io.atomic import atomic_write
from manipret.io.bvh import _AXIS, _DEFAULT_JOINT, _DEFAULT_ROOT, _compose

__all__ = ["save_bvh"]


def _unit_near(q32: NDArray[np.float32]) -> NDArray[np.float64]:
    """Unit quaternions (float64) that round back to ``q32`` where one exists nearby.

    ``q32`` came from rounding a unit quaternion, so a unit quaternion lies in the box of
    values that round to it; plain normalisation can land just outside that box (one float32
    step, ~7e-6 degrees). Alternating projections onto the box and the sphere fix that, so
    that save → load gives bit-identical float32 rotations.
    """
    a = q32.astype(np.float64)
    up = np.nextafter(q32, np.float32(np.inf)).astype(np.float64)
    down = np.nextafter(q32, np.float32(-np.inf)).astype(np.float64)
    lo = a - 0.45 * (a - down)
    hi = a + 0.45 * (up - a)
    q = a / np.linalg.norm(a, axis=-1, keepdims=True)
    for _ in range(8):
        bad = (q.astype(np.float32) != q32).any(axis=-1)
        if not bad.any():
            break
        c = np.clip(q[bad], lo[bad], hi[bad])
        q[bad] = c / np.linalg.norm(c, axis=-1, keepdims=True)
    return q


def _euler_degrees(q: NDArray[np.float64], order: str) -> NDArray[np.float64]:
    """Angles ``(F, 3)`` in degrees with ``R = R[order[0]] · R[order[1]] · R[order[2]]``.

    atan2 for the middle angle too, so that the angles recompose the rotation to float64
    precision even near gimbal lock (where the last angle is set to zero).
    """
    m = quat_to_matrix(q)
    i, j, k = (_AXIS[c] for c in order)
    sign = 1.0 if (j - i) % 3 == 1 else -1.0
    cb = np.hypot(m[..., i, i], m[..., i, j])
    b = np.arctan2(sign * m[..., i, k], cb)
    a = np.arctan2(-sign * m[..., j, k], m[..., k, k])
    c = np.arctan2(-sign * m[..., i, j], m[..., i, i])
    lock = cb < 1e-12
    if lock.any():  # R = Ri(a)·Rj(b) with c = 0
        a = np.where(lock, np.arctan2(sign * m[..., k, j], m[..., j, j]), a)
        c = np.where(lock, 0.0, c)
    return np.rad2deg(np.stack([a, b, c], axis=-1))


def _layout(motion: Motion) -> tuple[list[tuple[str, ...]], list[bool], list[list[int]], list[int]]:
    """Per joint: channels to write, whether it is written as an End Site; children; DFS order."""
    sk = motion.skeleton
    j = len(sk)
    children: list[list[int]] = [[] for _ in range(j)]
    for k in range(1, j):
        children[int(sk.parents[k])].append(k)
    chans: list[tuple[str, ...]] = []
    as_end: list[bool] = []
    for k in range(j):
        stored = sk.channels[k] if sk.channels is not None and len(sk.channels) == j else None
        end = bool(sk.end_sites[k]) and not children[k] and k > 0
        as_end.append(end)
        if end:
            chans.append(())
            continue
        if stored is None:
            stored = _DEFAULT_ROOT if k == 0 else _DEFAULT_JOINT
        pos = [c for c in stored if c.endswith("position")]
        rot = [c for c in stored if c.endswith("rotation")]
        if k == 0:
            needs_pos = bool(np.any(motion.root_positions != 0.0))  # else OFFSET places it
        else:
            jo = motion.joint_offsets
            needs_pos = jo is not None and bool(np.any(jo[:, k] != sk.offsets[k]))
        if pos or needs_pos:  # always all three, so OFFSET never matters for a moved joint
            pos += [f"{a}position" for a in "XYZ" if f"{a}position" not in pos]
        if len(rot) < 3:
            full = rot + [f"{a}rotation" for a in "XYZ" if f"{a}rotation" not in rot]
            ang = _euler_degrees(
                motion.rotations[:, k].astype(np.float64), "".join(c[0] for c in full)
            )
            if np.abs(ang[:, len(rot) :]).max(initial=0.0) > 1e-4:
                rot = full
        # Keep the stored interleaving when nothing was added; otherwise positions first.
        out = tuple(stored) if sorted(pos + rot) == sorted(stored) else tuple(pos + rot)
        chans.append(out)
    order: list[int] = []
    todo = [0]
    while todo:
        k = todo.pop()
        order.append(k)
        todo.extend(reversed(children[k]))
    return chans, as_end, children, order


_DIGITS = (6, 9, 12, 15, 17)


def _clean(strings: NDArray[np.str_]) -> NDArray[np.str_]:
    return np.where(
        np.char.startswith(strings, "-0") & (strings.astype(np.float64) == 0), "0", strings
    )


def _length_strings(
    values: NDArray[np.float64], metres: NDArray[np.float64], scale: float
) -> list[str]:
    """The shortest of 6/9/… significant digits that reads back (× ``scale``) to the same
    float32 as ``metres``; ``values`` are in file units."""
    want = np.asarray(metres).astype(np.float32)
    out = np.full(len(values), "", dtype=object)
    todo = np.ones(len(values), dtype=bool)
    for p in _DIGITS:
        strs = np.char.mod(f"%.{p}g", values[todo])
        ok = (strs.astype(np.float64) * scale).astype(np.float32) == want[todo]
        if p == _DIGITS[-1]:
            ok[:] = True
        idx = np.flatnonzero(todo)[ok]
        out[idx] = _clean(strs[ok])
        todo[idx] = False
        if not todo.any():
            break
    return [str(v) for v in out]


def _angle_strings(q32: NDArray[np.float32], axes: str) -> list[list[str]]:
    """Per rotation channel, the angles (degrees) of ``q32 (F, 4)`` as the shortest decimals
    whose read-back (:func:`_compose`) is the same float32 quaternion, frame by frame."""
    f, n = len(q32), len(axes)
    full = axes + "".join(a for a in "XYZ" if a not in axes)
    ang = _euler_degrees(_unit_near(q32), full)[:, :n]
    want = np.where(q32[:, 3:4] < 0, -q32, q32)  # the reader gives w >= 0
    out = np.full((f, n), "", dtype=object)
    todo = np.ones(f, dtype=bool)
    for p in _DIGITS:
        strs = np.char.mod(f"%.{p}g", ang[todo])
        back = _compose(strs.astype(np.float64), axes)
        ok = (back == want[todo]).all(axis=1)
        if p == _DIGITS[-1]:
            ok[:] = True  # fewer than 3 channels or w == 0: the best we have
        idx = np.flatnonzero(todo)[ok]
        out[idx] = _clean(strs[ok])
        todo[idx] = False
        if not todo.any():
            break
    return [[str(v) for v in out[:, i]] for i in range(n)]


def _hierarchy(sk, chans: list[tuple[str, ...]], as_end: list[bool], children: list[list[int]],
               order: list[int], scale: float) -> list[str]:  # fmt: skip
    """The HIERARCHY lines of ``sk`` written with the layout of :func:`_layout`."""
    offs = sk.offsets.astype(np.float64) * (1.0 / scale)
    out = ["HIERARCHY"]
    depth = np.zeros(len(sk), dtype=np.int64)
    for k in order[1:]:
        depth[k] = depth[int(sk.parents[k])] + 1
    # Iterative pre-order with explicit closing braces (deep rigs overflow a recursive writer).
    todo: list[tuple[int, bool]] = [(0, False)]
    while todo:
        k, closing = todo.pop()
        pad = "\t" * int(depth[k])
        if closing:
            out.append(f"{pad}}}")
            continue
        if as_end[k]:
            out.append(f"{pad}End Site")
        else:
            out.append(f"{pad}{'ROOT' if k == 0 else 'JOINT'} {sk.names[k]}")
        out.append(f"{pad}{{")
        zero = k == 0 and any(c.endswith("position") for c in chans[0])
        off = np.zeros(3) if zero else offs[k]
        target = np.zeros(3) if zero else sk.offsets[k].astype(np.float64)
        out.append(f"{pad}\tOFFSET {' '.join(_length_strings(off, target, scale))}")
        if not as_end[k]:
            out.append(f"{pad}\tCHANNELS {len(chans[k])} {' '.join(chans[k])}".rstrip())
        todo.append((k, True))
        todo.extend((c, False) for c in reversed(children[k]))
    return out


def _rows(
    motion: Motion, chans: list[tuple[str, ...]], order: list[int], scale: float
) -> list[str]:
    """The MOTION section's frame lines of ``motion`` (one per frame) in the layout ``chans``."""
    sk = motion.skeleton
    inv = 1.0 / scale
    offs = sk.offsets.astype(np.float64) * inv
    f = len(motion)
    columns: list[list[str]] = []
    root_world = (motion.root_positions.astype(np.float64) + sk.offsets[0]) * inv
    for k in order:
        if not chans[k]:
            continue
        rot = [c for c in chans[k] if c.endswith("rotation")]
        angles: list[list[str]] = []
        if rot:
            angles = _angle_strings(motion.rotations[:, k], "".join(c[0] for c in rot))
        if k == 0:
            target = motion.root_positions.astype(np.float64) + sk.offsets[0]
            trans = root_world
        elif motion.joint_offsets is not None:
            target = motion.joint_offsets[:, k].astype(np.float64)
            trans = target * inv
        else:
            target = np.broadcast_to(sk.offsets[k].astype(np.float64), (f, 3))
            trans = np.broadcast_to(offs[k], (f, 3))
        for c in chans[k]:
            if c.endswith("position"):
                a = _AXIS[c[0]]
                columns.append(_length_strings(trans[:, a], target[:, a], scale))
            else:
                columns.append(angles[rot.index(c)])
    return [" ".join(row) for row in zip(*columns, strict=True)] if columns else []


def save_bvh(
    motion: Motion,
    path: str | os.PathLike[str],
    *,
    scale: float = 1.0,
) -> None:
    """Write ``motion`` as a BVH file, atomically (a temporary file in the same folder, then
    :func:`os.replace`; a failure leaves any previous file untouched and no partial file).

    Parameters
    ----------
    motion : the Motion; ``skeleton.channels`` (as :func:`load_bvh` sets it) gives each joint's
        channel layout, otherwise the root gets ``Xposition Yposition Zposition Zrotation
        Yrotation Xrotation`` and other joints ``Zrotation Yrotation Xrotation``. End sites
        without children are written as ``End Site``. Joints are written in depth-first order.
    path : the file to write.
    scale : metres per file unit, as in :func:`load_bvh` (``0.01`` writes centimetres).

    Every number is written with the fewest significant digits (6, 9, 12, 15 or 17) that read
    back to the same float32 value (angles: the same float32 quaternion), so a file read,
    written and read again gives bit-identical rotations and positions, and a file that came
    with short numbers keeps them. Position channels are written with all three
    axes and the root's OFFSET as zero, so readers that add OFFSET and readers that replace it
    agree.
    """
    if not (np.isfinite(scale) and scale > 0):
        raise BvhError(f"{os.fspath(path)}: scale must be a positive number, got {scale!r}")
    chans, as_end, children, order = _layout(motion)
    out = _hierarchy(motion.skeleton, chans, as_end, children, order, float(scale))
    out.append("MOTION")
    out.append(f"Frames: {len(motion)}")
    out.append(f"Frame Time: {1.0 / motion.fps:.10g}")
    out.extend(_rows(motion, chans, order, float(scale)))
    text = "\n".join(out) + "\n"
    with atomic_write(path, "wb") as fh:  # bytes: "\n" line ends on every platform
        fh.write(text.encode("utf-8"))
