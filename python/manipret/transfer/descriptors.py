"""Relationship descriptors: joints described against scene sample points (DESIGN.md §3.5).

After Al-Asqhar, Komura and Choi (SCA 2013). For joint ``j`` and usable sample ``i``
(position ``s_i``, frame ``R_i`` with columns tangent, bitangent, normal; normal ``n_i``):

- ``r_ij = R_iᵀ (p_j − s_i)`` (local offset, m) and ``ρ_ij = |p_j − s_i|``;
- ``w_ij ∝ w_normal · w_fade``, ``w_normal = |n_i · (p_j − s_i)| / ρ_ij``; ``w_fade`` is the
  smoothstep fall-off ``(1 − t)² (1 + 2t)``, ``t = (ρ_ij − r1) / (r2 − r1)``: 1 at the nearest
  sample (``r1 = min_i ρ_ij``), 0 with zero slope at ``r2 = r1 + fade_fraction · body_height``;
- samples at or beyond ``r2`` are skipped (sparse rows); the weights of a joint sum to 1;
- transfer: ``p'_j = Σ_i w_ij (s'_i + R'_i r_ij)``.

Degenerate cases: a joint on a sample (``ρ < 1e-6`` m) gets ``w_normal = 1`` for it; a joint
that every nearby sample sees in its tangent plane (all ``w_normal ≈ 0``, relative threshold
1e-6) falls back to fade-only weights and is flagged in :attr:`fallback`. Samples outside
``mask`` (e.g. source samples with no target counterpart) are excluded from everything — ``r1``,
weights and normalisation — so the weights are renormalised over the usable ones, and their
target values are never read.

The encoding runs in the Rust core, batched over frames in parallel with the GIL released.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from manipret import kernels
from manipret._core import CoreDescriptors
from manipret.errors import InputError

__all__ = ["RelationshipDescriptors", "DescriptorTransfer"]


def _f32(a: ArrayLike, name: str, shape_tail: tuple[int, ...]) -> NDArray[np.float32]:
    x = np.asarray(a)
    if not np.issubdtype(x.dtype, np.number) or x.shape[1:] != shape_tail or x.ndim < 1:
        want = "(n, " + ", ".join(map(str, shape_tail)) + ")"
        raise InputError(f"{name}: expected a real array of shape {want}, got {x.shape}")
    return np.ascontiguousarray(x, dtype=np.float32)


@dataclass(frozen=True)
class DescriptorTransfer:
    """What :meth:`RelationshipDescriptors.transfer_motion` returns, per frame and joint.

    positions : (F, J, 3) float32, transferred joint positions (m).
    part_share : (F, J, P) float32, share of each joint's weight on each part.
    part_distance : (F, J, P) float32, source distance to each part's nearest sample (m).
    nearest_distance : (F, J) float32, source distance to the nearest usable sample (m).
    fallback : (F, J) bool, fade-only weights were used.
    """

    positions: NDArray[np.float32]
    part_share: NDArray[np.float32]
    part_distance: NDArray[np.float32]
    nearest_distance: NDArray[np.float32]
    fallback: NDArray[np.bool_]


class RelationshipDescriptors:
    """Encoded descriptors of ``F`` frames × ``J`` joints against ``S`` samples.

    Build with :meth:`encode`, apply with :meth:`transfer`. The sparse weights are exposed as
    CSR arrays over rows ``f·J + j`` (:attr:`indptr`, :attr:`indices`, :attr:`weights`,
    :attr:`offsets`) for inspection.
    """

    def __init__(self, core: CoreDescriptors) -> None:
        self._core = core

    @classmethod
    def encode(
        cls,
        positions: ArrayLike,
        samples_pos: ArrayLike,
        frames: ArrayLike,
        normals: ArrayLike | None,
        body_height: float,
        mask: ArrayLike | None = None,
        parts: ArrayLike | None = None,
        *,
        fade_fraction: float = 0.1,
    ) -> RelationshipDescriptors:
        """Describe joints against sample points.

        positions : (F, J, 3) (or (J, 3) for one frame) joint positions, metres.
        samples_pos : (S, 3) sample positions, metres.
        frames : (S, 3, 3) orthonormal frames, columns tangent, bitangent, normal.
        normals : (S, 3) sample normals, or None to use ``frames[:, :, 2]``.
        body_height : character height (m); the fade width is ``fade_fraction · body_height``.
        mask : (S,) bool, usable samples (default all).
        parts : (S,) int, part index of each sample (default all 0); sets :attr:`part_share`.
        """
        pos = np.asarray(positions)
        if pos.ndim == 2:
            pos = pos[None]
        if pos.ndim != 3 or pos.shape[2] != 3:
            raise InputError(f"positions: expected shape (F, J, 3), got {np.shape(positions)}")
        pos = np.ascontiguousarray(pos, dtype=np.float32)
        sp = _f32(samples_pos, "samples_pos", (3,))
        fr = _f32(frames, "frames", (3, 3))
        nr = fr[:, :, 2].copy() if normals is None else _f32(normals, "normals", (3,))
        m = None
        if mask is not None:
            m = np.ascontiguousarray(np.asarray(mask), dtype=bool)
            if m.shape != (len(sp),):
                raise InputError(f"mask: expected shape ({len(sp)},), got {m.shape}")
        pa = None
        if parts is not None:
            pa_raw = np.asarray(parts)
            if pa_raw.shape != (len(sp),) or not np.issubdtype(pa_raw.dtype, np.integer):
                raise InputError(f"parts: expected ({len(sp)},) integers, got {pa_raw.shape}")
            pa = np.ascontiguousarray(pa_raw, dtype=np.int32)
        core = kernels.active().CoreDescriptors.encode(
            pos, sp, fr, nr, float(body_height), float(fade_fraction), m, pa
        )
        return cls(core)

    def transfer(self, target_pos: ArrayLike, target_frames: ArrayLike) -> NDArray[np.float32]:
        """Joint positions ``(F, J, 3)`` float32 (m) carried to the corresponding samples.

        target_pos : (S, 3), target_frames : (S, 3, 3), row ``i`` corresponding to source
        sample ``i``; rows outside the encode-time mask are ignored.
        """
        tp = _f32(target_pos, "target_pos", (3,))
        tf = _f32(target_frames, "target_frames", (3, 3))
        return self._core.transfer(tp, tf)

    @classmethod
    def transfer_motion(
        cls,
        positions: ArrayLike,
        samples_pos: ArrayLike,
        frames: ArrayLike,
        normals: ArrayLike | None,
        body_height: float,
        target_pos: ArrayLike,
        target_frames: ArrayLike,
        mask: ArrayLike | None = None,
        parts: ArrayLike | None = None,
        *,
        fade_fraction: float = 0.1,
        chunk: int = 256,
    ) -> DescriptorTransfer:
        """Encode and transfer a whole motion ``chunk`` frames at a time.

        Same arguments as :meth:`encode` and :meth:`transfer`. Memory stays bounded by one
        chunk's sparse rows (8 bytes per (joint, sample) pair, often hundreds of pairs per
        joint), however long the motion; the result is identical to one big call.
        """
        pos = np.asarray(positions)
        if pos.ndim == 2:
            pos = pos[None]
        if chunk < 1:
            raise InputError(f"chunk: {chunk} frames, need at least 1")
        tp = _f32(target_pos, "target_pos", (3,))
        tf = _f32(target_frames, "target_frames", (3, 3))
        out: dict[str, list[Any]] = {k: [] for k in DescriptorTransfer.__dataclass_fields__}
        for a in range(0, max(len(pos), 1), chunk):
            d = cls.encode(
                pos[a : a + chunk],
                samples_pos,
                frames,
                normals,
                body_height,
                mask,
                parts,
                fade_fraction=fade_fraction,
            )
            out["positions"].append(d.transfer(tp, tf))
            for k in ("part_share", "part_distance", "nearest_distance", "fallback"):
                out[k].append(getattr(d, k))
        return DescriptorTransfer(**{k: np.concatenate(v) for k, v in out.items()})

    # -- inspection -----------------------------------------------------------------------

    @property
    def n_frames(self) -> int:
        return self._core.n_frames

    @property
    def n_joints(self) -> int:
        return self._core.n_joints

    @property
    def n_samples(self) -> int:
        return self._core.n_samples

    @property
    def n_parts(self) -> int:
        return self._core.n_parts

    @property
    def nnz(self) -> int:
        """Number of stored (joint, sample) pairs."""
        return self._core.nnz

    @property
    def indptr(self) -> NDArray[np.int64]:
        """(F·J + 1,) int64 row starts; row ``f·J + j``."""
        return self._core.indptr

    @property
    def indices(self) -> NDArray[np.int32]:
        """(nnz,) int32 sample indices."""
        return self._core.indices

    @property
    def weights(self) -> NDArray[np.float32]:
        """(nnz,) float32 normalised weights."""
        return self._core.weights

    @property
    def offsets(self) -> NDArray[np.float32]:
        """(nnz, 3) float32 local offsets ``r_ij`` (m)."""
        return self._core.offsets

    @property
    def nearest_distance(self) -> NDArray[np.float32]:
        """(F, J) float32 distance ``r1`` to the nearest usable sample (m)."""
        return self._core.nearest_distance

    @property
    def nearest_index(self) -> NDArray[np.int32]:
        """(F, J) int32 index of the nearest usable sample."""
        return self._core.nearest_index

    @property
    def part_share(self) -> NDArray[np.float32]:
        """(F, J, P) float32: share of each joint's weight on each part (sums to 1 over P)."""
        return self._core.part_share

    @property
    def part_distance(self) -> NDArray[np.float32]:
        """(F, J, P) float32 distance to the nearest usable sample of each part (m; inf if none)."""
        return self._core.part_distance

    @property
    def fallback(self) -> NDArray[np.bool_]:
        """(F, J) bool: weights fell back to fade only (joint in every tangent plane)."""
        return self._core.fallback

    @property
    def mask(self) -> NDArray[np.bool_]:
        """(S,) bool usable samples used at encode time."""
        return self._core.mask

    def weight_matrix(self, frame: int = 0) -> NDArray[np.float32]:
        """Dense ``(J, S)`` float32 weights of one frame (for inspection and tests)."""
        if not 0 <= frame < self.n_frames:
            raise InputError(f"frame: {frame} is outside 0..{self.n_frames - 1}")
        nj = self.n_joints
        ptr = self.indptr[frame * nj : (frame + 1) * nj + 1]
        idx, w = self.indices, self.weights
        out = np.zeros((nj, self.n_samples), np.float32)
        rows = np.repeat(np.arange(nj), np.diff(ptr))
        out[rows, idx[ptr[0] : ptr[-1]]] = w[ptr[0] : ptr[-1]]
        return out

    def as_dict(self) -> dict[str, Any]:
        """The arrays in the layout of :func:`manipret.twins.encode_descriptors`."""
        keys = (
            "indptr indices weights offsets nearest_distance nearest_index part_share "
            "part_distance fallback mask"
        ).split()
        return {k: getattr(self, k) for k in keys}

    def __repr__(self) -> str:
        return (
            f"RelationshipDescriptors(frames={self.n_frames}, joints={self.n_joints}, "
            f"samples={self.n_samples}, parts={self.n_parts}, nnz={self.nnz})"
        )
