"""Resident memory stays flat over 10,000 calls of each Rust-core kernel (issue 11).

Each kernel is called 1,000 times to warm up (allocator pools, caches), then 10,000 times;
the resident set may grow by at most 2 MiB, while a leak of the smallest output each call
returns (at least 1 KiB here) would grow it by over 10 MiB."""

from __future__ import annotations

import gc

import manipret
import numpy as np
import pytest
from manipret import Skeleton
from manipret.classify.features import manipulation_features
from manipret.transfer.descriptors import RelationshipDescriptors

CALLS = 10_000
SLACK = 2 * 2**20


def rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096


def _kernels():
    rng = np.random.default_rng(3)
    sk = Skeleton.default()
    rot = np.tile(sk.rest_rotations(), (4, 1, 1)).astype(np.float32)
    root = np.tile(np.float32([0, 0.95, -0.5]), (4, 1))
    pos, glob = sk.forward(rot, root, with_globals=True)
    office = manipret.bundled_scene("office")
    pts = rng.uniform(-1, 1, (100, 3)).astype(np.float32)
    dirs = rng.normal(size=(100, 3)).astype(np.float32)
    clf = manipret.ManipulationClassifier.default()
    gen = manipret.ReferencePoseGenerator.default()
    reg = gen.regressor if hasattr(gen, "regressor") else None
    x = rng.normal(size=(100, 3))
    samples = office.sample_points(100, seed=1)
    target = pos[:1, sk.index("LeftHand")] + 0.05
    desc = RelationshipDescriptors.encode(pos, samples.positions, samples.frames, None, 1.75)
    kernels = {
        "forward": lambda: sk.forward(rot, root, with_globals=True),
        "features": lambda: manipulation_features(pos, office, skeleton=sk, rotations=glob),
        "closest_points": lambda: office.closest_points(pts),
        "raycast": lambda: office.raycast(pts, dirs),
        "svc": lambda: clf.decision_function(x),
        "descriptors": lambda: RelationshipDescriptors.encode(
            pos, samples.positions, samples.frames, None, 1.75
        ),
        "transfer": lambda: desc.transfer(samples.positions, samples.frames),
        "ik": lambda: manipret.solve_ik(sk, {"left_hand": target}, iterations=5),
    }
    if reg is not None:
        xr = rng.normal(size=(50, reg.n_inputs))
        kernels["mlp"] = lambda: reg.predict(xr)
    return kernels


KERNELS = _kernels()


@pytest.mark.parametrize("name", list(KERNELS))
def test_rss_is_flat_over_10000_calls(name):
    fn = KERNELS[name]
    for _ in range(1000):
        fn()
    gc.collect()
    before = rss_bytes()
    for _ in range(CALLS):
        fn()
    gc.collect()
    grown = rss_bytes() - before
    assert grown < SLACK, f"{name}: resident memory grew {grown / 2**20:.1f} MiB over {CALLS} calls"
