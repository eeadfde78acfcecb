"""Manipulation-feature throughput (poses/s): the Rust core vs the NumPy twin.

Both run on the same synthetic poses (every interaction type, several participants, at a
procedural desk with a chair). The twin casts its rays through the core's BVH too (it is
the NumPy twin of the kernel, not of the ray caster), so its figure is an upper bound for a
pure-NumPy path. Parity is asserted on the twin's poses before anything is timed; the
figures are medians over the rounds.

    python -m pytest benches/bench_features.py -s                      # figures (small)
    MANIPRET_BENCH=full python -m pytest benches/bench_features.py -s  # bigger batches
    python -m pytest benches/bench_features.py --benchmark-disable     # CI: correctness only
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from manipret.classify.features import manipulation_features
from manipret.synth.poses import (
    INTERACTION_TYPES,
    participants,
    synthesize_poses,
    synthetic_workplace,
)

#: label -> (poses per call, median seconds per call, rounds)
RESULTS: dict[str, tuple[int, float, int]] = {}
CORE, REF = "manipret core (Rust)", "NumPy twin"


def _full(config: pytest.Config) -> bool:
    return os.environ.get("MANIPRET_BENCH") == "full" or bool(
        config.getoption("benchmark_enable", False)
    )


@pytest.fixture(scope="module")
def poses(request):
    full = _full(request.config)
    disabled = bool(request.config.getoption("benchmark_disable", False))
    per = 1 if disabled else (8 if full else 3)
    wp = synthetic_workplace(0.74, 0.0, "chair")
    people = participants(3, seed=1)[:1] if disabled else participants(3, seed=1)
    p = synthesize_poses(list(INTERACTION_TYPES), [wp], people, per, seed=2)
    # One skeleton per batch: the features take one skeleton (group by participant).
    groups = []
    for i, sk in enumerate(p.skeletons):
        m = p.participant == i
        _, glob = sk.forward(p.rotations[m], p.root_positions[m], with_globals=True)
        groups.append((sk, p.positions[m], glob))
    n_ref = 12 if disabled else (24 if full else 12)
    return wp.scene, groups, n_ref


def _features(scene, groups, backend: str, n: int | None = None) -> np.ndarray:
    out = []
    for sk, pos, glob in groups:
        # ``n`` poses spread over the first participant's batch (every interaction type).
        k = slice(None) if n is None else np.linspace(0, len(pos) - 1, n).round().astype(int)
        out.append(
            manipulation_features(pos[k], scene, skeleton=sk, rotations=glob[k], backend=backend)
        )
        if n is not None:
            break
    return np.concatenate(out)


def _timed(benchmark, fn: Callable[[], Any], n: int, label: str, rounds: int) -> None:
    times: list[float] = []

    def run() -> Any:
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
        return out

    benchmark.pedantic(run, rounds=rounds, iterations=1)
    RESULTS[label] = (n, float(np.median(times)), len(times))


def test_core_matches_twin_then_time(benchmark, poses):
    scene, groups, n_ref = poses
    core = _features(scene, groups, "core", n_ref)
    ref = _features(scene, groups, "reference", n_ref)
    assert core.shape == ref.shape == (n_ref, 3)
    np.testing.assert_allclose(core[:, 0], ref[:, 0], atol=1e-6)
    np.testing.assert_allclose(core[:, 1], ref[:, 1], atol=1e-4)
    np.testing.assert_allclose(core[:, 2], ref[:, 2], atol=1e-6)
    # The features mean something on these poses: some look at the desk, some do not.
    assert 0.0 < np.mean(core[:, 0] > 0.2) < 1.0
    n = sum(len(g[1]) for g in groups)
    _timed(benchmark, lambda: _features(scene, groups, "core"), n, CORE, 7)


def test_twin(benchmark, poses):
    scene, groups, n_ref = poses
    _timed(benchmark, lambda: _features(scene, groups, "reference", n_ref), n_ref, REF, 3)


def test_print_table(poses, capsys):
    assert CORE in RESULTS and REF in RESULTS
    core = RESULTS[CORE][0] / RESULTS[CORE][1]
    with capsys.disabled():
        print("\nmanipulation features (256 rays, 2 cm cells), desk 0.74 m + chair, medians:")
        print(f"  {'backend':<24} {'poses':>6} {'rounds':>6} {'median s':>10} {'poses/s':>12}")
        for label, (n, t, rounds) in RESULTS.items():
            print(f"  {label:<24} {n:>6} {rounds:>6} {t:>10.4f} {n / t:>12,.0f}")
        ref = RESULTS[REF][0] / RESULTS[REF][1]
        print(f"  core speed-up over the twin: x{core / ref:,.1f}")
