"""The capsule layout of a skeleton (bone segments, capsule samples) is found once per
skeleton and found again when what it reads of the skeleton changes."""

import manipret
import numpy as np
from manipret.body import capsules


def test_a_second_call_reuses_the_segments_and_samples(monkeypatch):
    sk = manipret.Skeleton.default(1.75)
    first = capsules.capsule_samples(sk, 0.03)
    calls = []
    segment = capsules._segment
    monkeypatch.setattr(capsules, "_segment", lambda *a: calls.append(a) or segment(*a))
    again = capsules.capsule_samples(sk, 0.03)
    bones, names = capsules.bone_segments(sk)
    assert calls == []
    for k in ("parent", "child", "t", "radius", "bone", "bones"):
        assert np.array_equal(getattr(first, k), getattr(again, k))
        assert getattr(first, k) is not getattr(again, k)  # each call its own arrays
    assert np.array_equal(bones, first.bones) and tuple(names) == first.segments


def test_the_layout_follows_changes_of_the_skeleton():
    sk = manipret.Skeleton.default(1.75)
    cs = capsules.capsule_samples(sk)
    cs.radius[:] = 0.0  # the caller's copy: the next call is not affected
    assert capsules.capsule_samples(sk).radius.min() > 0.0
    sk.roles = {r: j for r, j in sk.roles.items() if r != "left_hand"}
    _, names = capsules.bone_segments(sk)
    assert names == capsules._bone_segments(sk)[1]
    sk.offsets = sk.offsets * 2.0
    longer = capsules.capsule_samples(sk, 0.02)
    fresh = capsules._capsule_samples(sk, 0.02)
    assert len(longer) > len(cs) and np.array_equal(longer.t, fresh.t)
    # A float32 spacing is its own entry (its arithmetic is float32).
    assert np.array_equal(
        capsules.capsule_samples(sk, np.float32(0.03)).t,
        capsules._capsule_samples(sk, np.float32(0.03)).t,
    )
