"""Contact error measured on the poses and the furniture, never on the solver's targets.

A kept contact (a hand on the work surface, the pelvis on the seat, a foot on the floor) is
right when the output joint is as far from the *target* part's surface as the source joint is
from the *source* part's surface, on the same side of it. :func:`measure_contacts` queries
both distances itself (closest points on that one part, signed as in
:mod:`manipret.report.volume`), and checks the side: the direction from the surface to the
joint must point the same way relative to the surface's "up" (the task plane's normal for a
manipulation contact, the world up for a seat or the floor) in both scenes. A hand that ends
up 4 cm *under* a board it should rest 4 cm above is on the wrong side; its error is then the
way around, ``|d_out| + |d_src|``.
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from manipret.body.skeleton import Skeleton
from manipret.constants import UP
from manipret.errors import InputError
from manipret.scene.scene import Scene

__all__ = [
    "ContactError",
    "contact_error",
    "ContactRecord",
    "measure_contacts",
    "SIDE_MIN_DISTANCE",
]

#: Below this distance (m) from the surface the side of a joint is not checked (the direction
#: from the surface to the joint is noise there).
SIDE_MIN_DISTANCE = 0.005

F64 = NDArray[np.float64]


class ContactRecord(Protocol):
    """What :func:`measure_contacts` reads of a contact (e.g. a pipeline ``Contact``)."""

    frame: int
    joint: str  # role, e.g. "left_hand"
    source_part: str
    part: str | None
    kind: str
    status: str


@dataclass
class ContactError:
    """Error of kept contacts.

    errors : (F, C) float64 metres where kept, NaN elsewhere.
    max, mean : over kept contacts (NaN when none); per_contact_max : (C,); per_frame_max : (F,)
    (NaN where nothing is kept); by_kind : ``{kind: {"max", "mean", "count"}}``;
    columns : the C contact names (joint roles) when known; wrong_side : (F, C) bool.
    """

    errors: F64
    max: float
    mean: float
    per_contact_max: F64
    per_frame_max: F64
    by_kind: dict[str, dict[str, float]] = field(default_factory=dict)
    columns: list[str] = field(default_factory=list)
    wrong_side: NDArray[np.bool_] | None = None


def _nanmax(a: F64, axis: int) -> F64:
    """Max along ``axis`` ignoring NaN; NaN where everything is NaN (no warnings)."""
    other = a.shape[1 - axis]
    if a.shape[axis] == 0:
        return np.full(other, np.nan)
    m = np.where(np.isnan(a), -np.inf, a).max(axis=axis)
    return np.where(np.isneginf(m), np.nan, m)


def _summary(err: F64, kept: NDArray[np.bool_], kinds: NDArray | None) -> ContactError:
    vals = err[kept]
    by_kind: dict[str, dict[str, float]] = {}
    if kinds is not None:
        for name in sorted(set(kinds[kept].tolist())):
            v = err[kept & (kinds == name)]
            by_kind[name] = {"max": float(v.max()), "mean": float(v.mean()), "count": int(v.size)}
    return ContactError(
        errors=err,
        max=float(vals.max()) if vals.size else math.nan,
        mean=float(vals.mean()) if vals.size else math.nan,
        per_contact_max=_nanmax(err, axis=0),
        per_frame_max=_nanmax(err, axis=1),
        by_kind=by_kind,
    )


def contact_error(
    source_dist: ArrayLike,
    target_dist: ArrayLike,
    kept: ArrayLike,
    kinds: ArrayLike | None = None,
) -> ContactError:
    """Error ``|target_dist − source_dist|`` of kept contacts, from distances you measured.

    Parameters
    ----------
    source_dist, target_dist : (F, C) distance of each contact's joint to its surface in the
        source and the target, metres.
    kept : (F, C) bool, the contact is kept in that frame.
    kinds : optional (C,) or (F, C) str (``"manipulation"``, ``"support"``…) to summarise per kind.
    """
    s = np.asarray(source_dist, dtype=np.float64)
    t = np.asarray(target_dist, dtype=np.float64)
    k = np.asarray(kept, dtype=bool)
    if s.ndim != 2 or t.shape != s.shape or k.shape != s.shape:
        raise InputError(
            f"contact_error: source_dist {s.shape}, target_dist {t.shape}, kept {k.shape}; "
            "expected the same (F, C)"
        )
    k = k & np.isfinite(s) & np.isfinite(t)
    kk = None
    if kinds is not None:
        kk = np.asarray(kinds, dtype=str)
        try:
            kk = np.broadcast_to(kk, s.shape)
        except ValueError:
            raise InputError(
                f"kinds: shape {kk.shape}, expected ({s.shape[1]},) or {s.shape}"
            ) from None
    return _summary(np.where(k, np.abs(t - s), np.nan), k, kk)


_PART_SCENES: weakref.WeakKeyDictionary[Scene, dict[str, Scene]] = weakref.WeakKeyDictionary()


def _part_scene(scene: Scene, name: str) -> Scene:
    cache = _PART_SCENES.setdefault(scene, {})
    part = scene.parts[scene.part_index(name)]
    if name not in cache or cache[name].parts[0] is not part:
        cache[name] = Scene([part], floor=None, name=f"{scene.name}/{name}")
    return cache[name]


def _distance_and_side(scene: Scene, part: str, points: F64, up: NDArray) -> tuple[F64, F64]:
    """Signed distance ``(n,)`` of ``points (n, 3)`` to one part and the cosine between the
    surface-to-point direction and ``up`` ``(n,)`` (NaN within :data:`SIDE_MIN_DISTANCE`)."""
    from manipret.report.volume import _trusted_sign

    one = _part_scene(scene, part)
    q = points.astype(np.float32)
    cp = one.closest_points(q)
    sd = _trusted_sign(one, q, cp, np.asarray(cp.signed_distance, dtype=np.float64))
    v = points - np.asarray(cp.point, dtype=np.float64)
    n = np.linalg.norm(v, axis=1)
    cos = np.where(n > SIDE_MIN_DISTANCE, (v @ up) / np.maximum(n, 1e-12), np.nan)
    return sd, cos


def _up_of(scene: Scene, kind: str) -> NDArray:
    if kind == "manipulation":
        return np.asarray(scene.task_plane().normal, dtype=np.float64)
    return np.asarray(UP, dtype=np.float64)


def measure_contacts(
    skeleton: Skeleton,
    source_positions: ArrayLike,
    positions: ArrayLike,
    source: Scene,
    target: Scene,
    records: Iterable[ContactRecord],
    *,
    kinds: Sequence[str] = ("manipulation", "support"),
) -> ContactError:
    """Error of every kept contact of ``records`` (see the module docstring).

    Parameters
    ----------
    source_positions, positions : (F, J, 3) source and output joint positions, metres.
    source, target : the scenes; a record's ``source_part`` / ``part`` name a part of each.
    records : contacts with ``frame``, ``joint`` (a role), ``source_part``, ``part``, ``kind``,
        ``status``; those with status ``"kept"``, a target part and a kind in ``kinds`` count.
    """
    sp = np.asarray(source_positions, dtype=np.float64)
    op = np.asarray(positions, dtype=np.float64)
    if sp.shape != op.shape or sp.ndim != 3:
        raise InputError(f"positions {op.shape} and source_positions {sp.shape} differ")
    kept = [r for r in records if r.status == "kept" and r.part is not None and r.kind in kinds]
    cols = sorted({r.joint for r in kept})
    col = {c: i for i, c in enumerate(cols)}
    f = len(sp)
    err = np.full((f, len(cols)), np.nan)
    kind_of = np.full((f, len(cols)), "", dtype=object)
    wrong = np.zeros((f, len(cols)), dtype=bool)
    groups: dict[tuple[str, str, str, str], list[Any]] = {}
    for r in kept:
        groups.setdefault((r.joint, r.source_part, str(r.part), r.kind), []).append(r)
    for (joint, s_part, t_part, kind), rs in groups.items():
        fr = np.array([r.frame for r in rs], dtype=np.int64)
        if fr.min() < 0 or fr.max() >= f:
            raise InputError(f"contact records: frame outside 0..{f - 1}")
        j = skeleton.role(joint) if joint in skeleton.roles else skeleton.index(joint)
        ds, cs = _distance_and_side(source, s_part, sp[fr, j], _up_of(source, kind))
        dt, ct = _distance_and_side(target, t_part, op[fr, j], _up_of(target, kind))
        flip = (cs * ct < 0) & (np.abs(cs) > 0.5) & (np.abs(ct) > 0.5)
        e = np.where(flip, np.abs(dt) + np.abs(ds), np.abs(dt - ds))
        k = col[joint]
        err[fr, k], kind_of[fr, k], wrong[fr, k] = e, kind, flip
    mask = np.isfinite(err)
    out = _summary(err, mask, kind_of.astype(str))
    out.columns, out.wrong_side = cols, wrong
    return out
