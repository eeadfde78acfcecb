"""Rays per second on the bundled office scene (desk + chair + floor, 12.8k triangles): the Rust
core at 1 and 2 threads, the NumPy twin, embreex called directly (one thread; not through
trimesh's wrapper) and trimesh's pure-Python ray_triangle. Each contender is first checked
against the NumPy twin (the core) or the core (the peers) on the same rays; only then is
it timed. Figures are medians over the rounds; single-threaded contenders are timed in process
CPU time (robust on a shared machine), the 2-thread core in wall time. A peer that is not
installed is named in the table. ``manipret bench`` prints the headline figures.

    python -m pytest benches/bench_raycast.py -s            # figures
    python -m pytest benches/bench_raycast.py --benchmark-disable   # CI: correctness only
"""

from __future__ import annotations

import time

import manipret as mp
import numpy as np
import pytest
import trimesh
from manipret import twins
from manipret.report.bench import _Embree

N_CORE = 200_000
N_REF = 300  # brute force: every ray against every triangle
N_TRIMESH_PY = 300  # trimesh's own ray_triangle is slow too
CORE = "manipret core, 1 thread"
CORE2 = "manipret core, 2 threads (wall)"
#: label -> (rays per call, median seconds per call, rounds)
RESULTS: dict[str, tuple[int, float, int]] = {}
ABSENT: list[str] = []


@pytest.fixture(scope="module")
def setup():
    scene = mp.bundled_scene("office")
    rng = np.random.default_rng(0)
    lo, hi = scene.bounds
    centre, radius = (lo + hi) / 2, float(np.linalg.norm(hi - lo))
    o = (centre + rng.normal(size=(N_CORE, 3)) * radius).astype(np.float32)
    d = (rng.uniform(lo, hi, (N_CORE, 3)) - o).astype(np.float32)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    scene.raycast(o[:10], d[:10])  # build the BVHs outside the timings
    merged = trimesh.util.concatenate([p.to_trimesh() for p in scene.parts])
    offsets = np.cumsum([0] + [len(p.faces) for p in scene.parts])
    return scene, o, d, merged, offsets


def _timed(benchmark, fn, n_rays: int, label: str, rounds: int, clock=time.process_time) -> None:
    times: list[float] = []

    def run():
        t = clock()
        out = fn()
        times.append(clock() - t)
        return out

    benchmark.pedantic(run, rounds=rounds, iterations=1)
    RESULTS[label] = (n_rays, float(np.median(times)), len(times))


def _trimesh_hits(intersector, o, d, offsets, n_parts):
    tri, ray, loc = intersector.intersects_id(
        o.astype(np.float64), d.astype(np.float64), multiple_hits=False, return_locations=True
    )
    part = np.full(len(o), -1, np.int32)
    part[ray] = np.searchsorted(offsets, tri, side="right") - 1
    dist = np.full(len(o), np.inf)
    dist[ray] = np.linalg.norm(loc - o[ray], axis=1)
    assert np.all(part < n_parts)
    return part, dist


def _check_against_core(core: mp.RayHits, part: np.ndarray, dist: np.ndarray, tol: float) -> None:
    # trimesh's own test is not watertight: allow a few grazing rays to disagree.
    assert np.mean((part >= 0) == core.hit) > 0.999
    both = core.hit & (part >= 0)
    assert np.percentile(np.abs(core.distance[both] - dist[both]), 99.9) < tol


def test_core(benchmark, setup):
    scene, o, d, *_ = setup
    # Parity first: the core against the NumPy twin on the first rays.
    ref = twins.raycast(scene, o[:N_REF], d[:N_REF])
    core = scene.raycast(o[:N_REF], d[:N_REF])
    np.testing.assert_array_equal(core.hit, ref.hit)
    np.testing.assert_array_equal(core.part, ref.part)
    np.testing.assert_allclose(core.distance[core.hit], ref.distance[ref.hit], atol=2e-5)
    hits = scene.raycast(o, d)
    assert 0.3 < hits.hit.mean() < 0.99
    one = scene.core.raycast(o, d, np.inf, threads=1)
    two = scene.core.raycast(o, d, np.inf, threads=2)
    assert all(np.array_equal(a, b, equal_nan=True) for a, b in zip(one, two, strict=True))
    _timed(benchmark, lambda: scene.core.raycast(o, d, np.inf, threads=1), N_CORE, CORE, 7)


def test_core_two_threads(benchmark, setup):
    scene, o, d, *_ = setup
    fn = lambda: scene.core.raycast(o, d, np.inf, threads=2)  # noqa: E731
    _timed(benchmark, fn, N_CORE, CORE2, 7, time.perf_counter)


def test_twin(benchmark, setup):
    scene, o, d, *_ = setup
    o, d = o[:N_REF], d[:N_REF]
    core = scene.raycast(o, d)
    ref = twins.raycast(scene, o, d)
    np.testing.assert_array_equal(ref.hit, core.hit)
    np.testing.assert_allclose(ref.distance[core.hit], core.distance[core.hit], atol=2e-5)
    _timed(benchmark, lambda: twins.raycast(scene, o, d), N_REF, "NumPy twin (brute force)", 3)


def test_embreex(benchmark, setup):
    """embreex's own API (rtcore_scene.run), one geometry per part, one thread."""
    scene, o, d, *_ = setup
    try:
        peer = _Embree(scene)
    except ImportError:
        ABSENT.append("embreex (pip install embreex)")
        pytest.skip("embreex is not installed (pip install embreex)")
    core = scene.raycast(o, d)
    part, dist = peer.hits(o, d, np.inf)
    _check_against_core(core, part, dist, 1e-4)
    _timed(benchmark, lambda: peer.cast(o, d, np.inf), N_CORE, "embreex, 1 thread", 7)


def test_trimesh_python(benchmark, setup):
    """trimesh's default (pure Python + rtree) engine, always."""
    scene, o, d, merged, offsets = setup
    from trimesh.ray.ray_triangle import RayMeshIntersector

    intersector = RayMeshIntersector(merged)
    o, d = o[:N_TRIMESH_PY], d[:N_TRIMESH_PY]
    core = scene.raycast(o, d)
    _check_against_core(core, *_trimesh_hits(intersector, o, d, offsets, len(scene.parts)), 1e-4)
    _timed(
        benchmark,
        lambda: intersector.intersects_id(o, d, multiple_hits=False),
        N_TRIMESH_PY,
        "trimesh ray_triangle (pure Python)",
        3,
    )


def test_print_table(setup, capsys):
    scene = setup[0]
    assert CORE in RESULTS  # the core ran (and passed its parity check)
    with capsys.disabled():
        tris = sum(len(p.faces) for p in scene.parts)
        print(
            f"\nrays/s on the office scene ({tris} triangles, {len(scene.parts)} parts), medians:"
        )
        core = RESULTS[CORE][0] / RESULTS[CORE][1]
        print(f"  {'engine':<36} {'rays':>8} {'rounds':>6} {'rays/s':>14}   core speed-up")
        for label, (n, t, rounds) in RESULTS.items():
            rate = n / t
            print(f"  {label:<36} {n:>8} {rounds:>6} {rate:>14,.0f}   {core / rate:>8,.1f}x")
        for name in ABSENT:
            print(f"  {name}: not installed, not measured")
