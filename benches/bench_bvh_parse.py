"""BVH parse time on files from strangers (issue 11, defects 2–3): linear in the joints, and
oversized files refused at once. Timings live here, not in the pass/fail tests; the inputs are
the generators of tests/io/test_bvh_limits.py.

    python -m pytest benches/bench_bvh_parse.py -s
"""

from __future__ import annotations

import importlib.util
import time
from pathlib import Path

import pytest
from manipret.errors import BvhError
from manipret.io import bvh as bvh_module

_SPEC = importlib.util.spec_from_file_location(
    "bvh_limits_inputs", Path(__file__).parents[1] / "tests" / "io" / "test_bvh_limits.py"
)
assert _SPEC is not None and _SPEC.loader is not None
L = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(L)


def test_many_joints_parse_in_linear_time(tmp_path):
    # Was quadratic: the duplicate-name scan made 20k joints take over 10 s.
    small, big = L.write(tmp_path, L.wide(500), "s.bvh"), L.write(tmp_path, L.wide(4000), "b.bvh")
    t0 = time.perf_counter()
    assert len(L.load(small).skeleton) == 1001
    t1 = time.perf_counter()
    assert len(L.load(big).skeleton) == 8001
    t2 = time.perf_counter()
    print(f"\nBVH parse: 1,001 joints {t1 - t0:.3f} s, 8,001 joints {t2 - t1:.3f} s")
    assert (t2 - t1) < 8 * 3 * (t1 - t0) + 0.5  # 8× the joints: at most 3× the linear cost


def test_no_channels_and_huge_frames_is_refused_at_once(tmp_path):
    text = L.wide(20).replace("CHANNELS 1 Zrotation\n", "").replace(L.HEAD + "\n", "")
    text = text.replace("Frames: 1", f"Frames: {bvh_module.MAX_FRAMES}").rsplit("\n", 2)[0]
    p = L.write(tmp_path, text + "\n")
    t0 = time.perf_counter()
    with pytest.raises(BvhError, match=r"x\.bvh:\d+: no joint has CHANNELS"):
        L.load(p)
    assert time.perf_counter() - t0 < 1.0


def test_too_many_joints_and_too_deep_are_refused_at_once(tmp_path):
    n = bvh_module.MAX_JOINTS // 2 + 1
    t0 = time.perf_counter()
    with pytest.raises(BvhError, match=rf"x\.bvh:\d+: more than {bvh_module.MAX_JOINTS} joints"):
        L.load(L.write(tmp_path, L.wide(n)))
    with pytest.raises(
        BvhError, match=rf"y\.bvh:\d+: joints nested more than {bvh_module.MAX_DEPTH}"
    ):
        L.load(L.write(tmp_path, L.deep(bvh_module.MAX_DEPTH + 1), "y.bvh"))
    assert time.perf_counter() - t0 < 10
