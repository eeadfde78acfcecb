"""Smoothing over time: banded Gaussian weights equal to the dense ones, linear memory."""

import tracemalloc

import numpy as np
from manipret.retargeting.timing import smooth_quats, smooth_rows


def _dense(x, idx, sigma):
    idx = np.asarray(idx)
    run = np.concatenate([[0], np.cumsum(np.diff(idx) != 1)])
    d = idx[:, None] - idx[None, :]
    w = np.exp(-0.5 * (d / sigma) ** 2) * (run[:, None] == run[None, :])
    return (w / w.sum(axis=1, keepdims=True)) @ x.reshape(len(idx), -1)


def test_banded_smoothing_equals_dense_within_runs():
    rng = np.random.default_rng(3)
    x = rng.normal(size=(260, 5))
    idx = np.r_[0:90, 100:200, 201:271]  # three runs: no weight crosses a gap
    for sigma in (0.5, 1.5, 4.5, 40.0):
        np.testing.assert_allclose(smooth_rows(x, idx, sigma), _dense(x, idx, sigma), atol=1e-12)
    # A run of one frame keeps its value.
    np.testing.assert_allclose(smooth_rows(x[:1], idx[:1], 3.0), x[:1])


def test_smoothing_memory_is_linear_in_frames():
    # 20,000 frames: a dense F x F float64 matrix alone would be 3.2 GB.
    n = 20_000
    rng = np.random.default_rng(4)
    q = rng.normal(size=(n, 3, 4))
    tracemalloc.start()
    out = smooth_quats(q, np.arange(n), 4.5)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert out.shape == q.shape
    np.testing.assert_allclose(np.linalg.norm(out, axis=-1), 1.0, atol=1e-9)
    assert peak < 50e6, peak
