"""Throughput of the descriptors and of model inference: Rust core vs the NumPy twin / scikit-learn.

Run: ``python -m pytest benches/bench_descriptors.py -s`` (``-s`` shows the figures).
Each benchmark checks its result against the slow path before it times the fast one.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from manipret import (
    ManipulationClassifier,
    ReferencePoseRegressor,
    RelationshipDescriptors,
    twins,
)

HEIGHT = 1.75
S, J, F_CORE, F_REF = 5000, 30, 240, 4


def _best_of(fn: Callable[[], Any], repeat: int = 3) -> float:
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return float(best)


def _scene(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Samples on a desk top, a seat and a backrest: positions (n, 3), frames (n, 3, 3)."""
    rng = np.random.default_rng(seed)
    k = n // 3
    top = np.c_[rng.uniform(-0.7, 0.7, k), np.full(k, 0.75), rng.uniform(0.2, 1.0, k)]
    seat = np.c_[rng.uniform(-0.25, 0.25, k), np.full(k, 0.45), rng.uniform(-0.45, -0.05, k)]
    m = n - 2 * k
    back = np.c_[rng.uniform(-0.25, 0.25, m), rng.uniform(0.5, 0.95, m), np.full(m, -0.45)]
    up = np.stack([[1, 0, 0], [0, 0, -1], [0, 1, 0]], 1).astype(float)  # normal +Y
    front = np.stack([[1, 0, 0], [0, 1, 0], [0, 0, 1]], 1).astype(float)  # normal +Z
    frames = np.concatenate([np.repeat(up[None], 2 * k, 0), np.repeat(front[None], m, 0)])
    return np.concatenate([top, seat, back]).astype(np.float32), frames.astype(np.float32)


def _target(pos: np.ndarray, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    c, s = np.cos(0.3), np.sin(0.3)
    q = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    tp = (pos * [1.1, 1.25, 0.9]) @ q.T
    return tp.astype(np.float32), np.einsum("ab,sbc->sac", q, frames).astype(np.float32)


@pytest.fixture(scope="module")
def desc_data() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(1)
    pos, frames = _scene(S)
    joints = rng.uniform([-0.4, 0.1, -0.4], [0.4, 1.7, 0.6], (F_CORE, J, 3)).astype(np.float32)
    tp, tf = _target(pos, frames)
    return {"pos": pos, "frames": frames, "joints": joints, "tp": tp, "tf": tf}


def test_descriptors_encode_transfer(benchmark, desc_data):
    d = desc_data
    p, fr, nr = d["pos"], d["frames"], d["frames"][:, :, 2]

    def core() -> np.ndarray:
        enc = RelationshipDescriptors.encode(d["joints"], p, fr, nr, HEIGHT)
        return enc.transfer(d["tp"], d["tf"])

    def ref() -> np.ndarray:
        enc = twins.encode_descriptors(d["joints"][:F_REF], p, fr, nr, HEIGHT)
        return twins.transfer_descriptors(enc, d["tp"], d["tf"])

    out = core()
    np.testing.assert_allclose(out[:F_REF], ref(), atol=1e-5)
    same = RelationshipDescriptors.encode(d["joints"], p, fr, nr, HEIGHT).transfer(p, fr)
    np.testing.assert_allclose(same, d["joints"], atol=1e-5)
    benchmark(core)
    t_core, t_ref = _best_of(core), _best_of(ref, 1)
    print(
        f"\ndescriptors encode+transfer, S={S} samples, J={J} joints: "
        f"core {F_CORE / t_core:,.0f} frames/s, NumPy twin {F_REF / t_ref:,.1f} frames/s "
        f"(x{(F_CORE / t_core) / (F_REF / t_ref):,.0f})"
    )


def _blobs(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    y = rng.random(n) < 0.5
    x = rng.normal(0, 1, (n, 3)) + y[:, None] * np.array([1.5, -1.0, 1.0])
    return x, y


def test_svm_inference(benchmark):
    x, y = _blobs(3136, seed=2)  # the paper's training-set size
    clf = ManipulationClassifier(C_grid=(10.0,), gamma_grid=(0.3,), n_splits=2, n_jobs=1).fit(x, y)
    xt, _ = _blobs(20000, seed=3)
    sk = clf.pipeline_
    np.testing.assert_allclose(clf.decision_function(xt), sk.decision_function(xt), atol=1e-5)
    benchmark(clf.decision_function, xt)
    t_core = _best_of(lambda: clf.decision_function(xt))
    t_sk = _best_of(lambda: sk.decision_function(xt))
    print(
        f"\nSVM decision function ({clf.n_support_} support vectors): core "
        f"{len(xt) / t_core:,.0f} rows/s, scikit-learn {len(xt) / t_sk:,.0f} rows/s"
    )


def test_mlp_inference(benchmark):
    rng = np.random.default_rng(4)
    x = rng.normal(size=(2000, 7))
    y = np.stack([np.sin(x[:, 0]) + x[:, 1], x[:, 2] * x[:, 3], np.tanh(x[:, 4] - x[:, 6])], 1)
    y = np.concatenate([y, y[:, :2] * 0.5 + x[:, 5:6]], 1)
    reg = ReferencePoseRegressor(max_iter=300).fit(x, y)
    xt = rng.normal(size=(100000, 7))
    from sklearn.preprocessing import StandardScaler

    xs, ys = StandardScaler().fit(x), StandardScaler().fit(y)

    def sk() -> np.ndarray:
        return ys.inverse_transform(reg.mlp_.predict(xs.transform(xt)))

    np.testing.assert_allclose(reg.predict(xt), sk(), atol=1e-5)
    benchmark(reg.predict, xt)
    t_core, t_sk = _best_of(lambda: reg.predict(xt)), _best_of(sk)
    print(
        f"\nMLP 7→5→5 predict: core {len(xt) / t_core:,.0f} rows/s, "
        f"scikit-learn (with scalers) {len(xt) / t_sk:,.0f} rows/s"
    )
