"""Relationship descriptors in NumPy (twin of ``rust/core/src/descriptors.rs``, DESIGN.md §3.5).

``r_ij = R_iᵀ (p_j − s_i)``, ``w_ij = |n_i · (p_j − s_i)| / ρ_ij · fade(ρ_ij)`` with the
smoothstep fade ``(1 − t)² (1 + 2t)``, ``t = (ρ_ij − r1) / (fade_fraction · body_height)``;
samples at or beyond ``r2`` skipped; weights normalised; fade-only weights when every normal
weight vanishes. Float64 throughout, one frame at a time.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["encode_descriptors", "transfer_descriptors"]

RHO_EPS = 1e-6
NORMAL_EPS = 1e-6


def encode_descriptors(
    positions: ArrayLike,
    samples_pos: ArrayLike,
    frames: ArrayLike,
    normals: ArrayLike,
    body_height: float,
    mask: ArrayLike | None = None,
    parts: ArrayLike | None = None,
    fade_fraction: float = 0.1,
) -> dict[str, NDArray[Any]]:
    """CSR descriptors of ``positions (F, J, 3)`` against ``S`` samples.

    Returns a dict: indptr (F·J+1,), indices (nnz,), weights (nnz,), offsets (nnz, 3),
    nearest_distance (F, J), nearest_index (F, J), part_share (F, J, P),
    part_distance (F, J, P), fallback (F, J), mask (S,).
    """
    pos = np.asarray(positions, dtype=np.float64)
    sp = np.asarray(samples_pos, dtype=np.float64)
    fr = np.asarray(frames, dtype=np.float64)
    nr = np.asarray(normals, dtype=np.float64)
    s = len(sp)
    m = np.ones(s, bool) if mask is None else np.asarray(mask, bool)
    pa = np.zeros(s, np.int64) if parts is None else np.asarray(parts, np.int64)
    n_parts = int(pa.max()) + 1 if s else 1
    use = np.flatnonzero(m)
    su, fu, pu = sp[use], fr[use], pa[use]
    nu = nr[use] / np.linalg.norm(nr[use], axis=1, keepdims=True)
    width = fade_fraction * body_height
    f, nj = pos.shape[:2]
    indptr = [0]
    indices: list[NDArray[Any]] = []
    weights: list[NDArray[Any]] = []
    offsets: list[NDArray[Any]] = []
    nearest = np.zeros((f, nj))
    nearest_idx = np.zeros((f, nj), np.int64)
    share = np.zeros((f, nj, n_parts))
    pdist = np.full((f, nj, n_parts), np.inf)
    fallback = np.zeros((f, nj), bool)
    for fi in range(f):
        d = pos[fi, :, None, :] - su[None]  # (J, S', 3)
        rho = np.linalg.norm(d, axis=-1)
        for j in range(nj):
            best = int(np.argmin(rho[j]))
            r1 = rho[j, best]
            for k in range(n_parts):
                sel = pu == k
                if sel.any():
                    pdist[fi, j, k] = rho[j, sel].min()
            near = np.flatnonzero(rho[j] < r1 + width)
            t = np.clip((rho[j, near] - r1) / width, 0.0, 1.0)
            fade = (1 - t) ** 2 * (1 + 2 * t)
            keep = fade > 0
            near, fade = near[keep], fade[keep]
            dn = d[j, near]
            rn = rho[j, near]
            wn = np.where(
                rn < RHO_EPS,
                1.0,
                np.minimum(np.abs(np.sum(nu[near] * dn, axis=1)) / np.maximum(rn, RHO_EPS), 1.0),
            )
            w = wn * fade
            fb = w.sum() <= NORMAL_EPS * fade.sum()
            w = fade if fb else w
            w = w / w.sum()
            indices.append(use[near])
            weights.append(w)
            offsets.append(np.einsum("skc,sk->sc", fu[near], dn))  # R_iᵀ d
            np.add.at(share[fi, j], pu[near], w)
            indptr.append(indptr[-1] + len(near))
            nearest[fi, j] = r1
            nearest_idx[fi, j] = use[best]
            fallback[fi, j] = fb
    return {
        "indptr": np.asarray(indptr, np.int64),
        "indices": np.concatenate(indices) if indices else np.zeros(0, np.int64),
        "weights": np.concatenate(weights) if weights else np.zeros(0),
        "offsets": np.concatenate(offsets) if offsets else np.zeros((0, 3)),
        "nearest_distance": nearest,
        "nearest_index": nearest_idx,
        "part_share": share,
        "part_distance": pdist,
        "fallback": fallback,
        "mask": m,
    }


def transfer_descriptors(
    encoded: dict[str, NDArray[Any]], target_pos: ArrayLike, target_frames: ArrayLike
) -> NDArray[np.float64]:
    """``p'_j = Σ_i w_ij (s'_i + R'_i r_ij)``: joint positions ``(F, J, 3)`` float64."""
    tp = np.asarray(target_pos, dtype=np.float64)
    tf = np.asarray(target_frames, dtype=np.float64)
    indptr, idx = encoded["indptr"], encoded["indices"]
    w, r = encoded["weights"], encoded["offsets"]
    f, nj = encoded["nearest_distance"].shape
    q = tp[idx] + np.einsum("sck,sk->sc", tf[idx], r)  # (nnz, 3)
    row = np.repeat(np.arange(f * nj), np.diff(indptr))
    acc = np.zeros((f * nj, 3))
    np.add.at(acc, row, w[:, None] * q)
    wsum = np.bincount(row, weights=w, minlength=f * nj)
    return (acc / wsum[:, None]).reshape(f, nj, 3)
