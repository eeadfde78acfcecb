"""BVH files from strangers: limits on size, depth and values, refused with file:line errors
(issue 11, defects 2–5)."""

from __future__ import annotations

import resource
from pathlib import Path

import manipret
import numpy as np
import pytest
from manipret.errors import BvhError
from manipret.io import bvh as bvh_module

HEAD = "CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation"


def wide(n: int, frames: int = 1) -> str:
    """A root with ``n`` one-channel children, each with an End Site (2n + 1 joints)."""
    out = ["HIERARCHY", "ROOT Hips", "{", "OFFSET 0 0 0", HEAD]
    for i in range(n):
        out += [f"JOINT j{i}", "{", "OFFSET 0 1 0", "CHANNELS 1 Zrotation"]
        out += ["End Site", "{", "OFFSET 0 1 0", "}", "}"]
    out += ["}", "MOTION", f"Frames: {frames}", "Frame Time: 0.033333"]
    out += [" ".join(["0"] * (6 + n))] * frames
    return "\n".join(out) + "\n"


def deep(n: int, frames: int = 1) -> str:
    """A chain of ``n`` joints below the root, 1 cm each."""
    out = ["HIERARCHY", "ROOT Hips", "{", "OFFSET 0 0 0", HEAD]
    for i in range(n):
        out += [f"JOINT j{i}", "{", "OFFSET 0 0.01 0", "CHANNELS 1 Zrotation"]
    out += ["}"] * (n + 1)
    out += ["MOTION", f"Frames: {frames}", "Frame Time: 0.033333"]
    out += [" ".join(["0"] * (6 + n))] * frames
    return "\n".join(out) + "\n"


def write(tmp_path: Path, text: str, name: str = "x.bvh") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def load(p: Path, **kw):
    return manipret.load_bvh(p, require_roles=False, **kw)


def peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


# ------------------------------------------------------------ 2. memory from tiny files


def test_no_channels_and_huge_frames_is_refused_before_allocating(tmp_path):
    # Was: the frame-count check was skipped and (24e6, J, 4) float64 (27 GiB) was allocated.
    text = wide(20).replace("CHANNELS 1 Zrotation\n", "").replace(HEAD + "\n", "")
    text = text.replace("Frames: 1", f"Frames: {bvh_module.MAX_FRAMES}").rsplit("\n", 2)[0]
    p = write(tmp_path, text + "\n")
    assert p.stat().st_size < 4096
    before = peak_rss_mib()
    with pytest.raises(BvhError, match=r"x\.bvh:\d+: no joint has CHANNELS"):
        load(p)
    assert peak_rss_mib() - before < 100  # its time: benches/bench_bvh_parse.py


def test_frames_times_joints_over_the_limit_is_refused(tmp_path):
    frames = bvh_module.MAX_SAMPLES // 41 + 1  # 41 joints
    text = wide(20, 1).replace("Frames: 1", f"Frames: {frames}")
    with pytest.raises(BvhError, match=r"x\.bvh:\d+: Frames: \d+ × 41 joints is more than"):
        load(write(tmp_path, text))


# ------------------------------------------------------------ 3. linear parse, limits


# The parse time (linear in the joints) is measured in benches/bench_bvh_parse.py.


def test_too_many_joints_and_too_deep_are_refused(tmp_path):
    n = bvh_module.MAX_JOINTS // 2 + 1
    with pytest.raises(BvhError, match=rf"x\.bvh:\d+: more than {bvh_module.MAX_JOINTS} joints"):
        load(write(tmp_path, wide(n)))
    with pytest.raises(
        BvhError, match=rf"y\.bvh:\d+: joints nested more than {bvh_module.MAX_DEPTH}"
    ):
        load(write(tmp_path, deep(bvh_module.MAX_DEPTH + 1), "y.bvh"))


# ------------------------------------------------------------ 4. errors that name file:line


@pytest.mark.parametrize(
    "old, new, message",
    [
        (
            "Frame Time: 0.033333",
            "Frame Time: 1e-320",
            r":\d+: Frame Time: 1e-320 must be a positive number of seconds, ",
        ),
        (
            "Frame Time: 0.033333",
            "Frame Time: 1e9",
            r":\d+: Frame Time: 1e9 must be a positive number of seconds, ",
        ),
        (
            "CHANNELS 1 Zrotation",
            "CHANNELS ³ Zrotation",
            r":9: CHANNELS must be followed by a count",
        ),
        ("OFFSET 0 1 0", "OFFSET 1e39 1 0", r":8: OFFSET: '1e39' is out of range"),
        ("OFFSET 0 1 0", "OFFSET 1e6 1 0", r":8: OFFSET of 'j0' is over 100000 m"),
    ],
)
def test_bad_values_raise_bvh_errors_naming_file_and_line(tmp_path, old, new, message):
    text = wide(2).replace(old, new, 1)
    with pytest.raises(BvhError, match=r"x\.bvh" + message):
        load(write(tmp_path, text))


def test_a_position_channel_out_of_range_names_its_line(tmp_path):
    text = wide(2, frames=3)
    lines = text.splitlines()
    lines[-2] = "1e29" + lines[-2][1:]
    with pytest.raises(BvhError, match=r"x\.bvh:\d+: frame 1: a position channel is over"):
        load(write(tmp_path, "\n".join(lines) + "\n"))


def test_scale_that_overflows_float32_names_the_file(tmp_path):
    with pytest.raises(BvhError, match=r"x\.bvh:\d+: OFFSET of 'j0' is over"):
        load(write(tmp_path, wide(2)), scale=1e300)


# ------------------------------------------------------------ 5. save is not recursive


def test_a_deep_motion_that_loads_also_saves(tmp_path):
    # Was: save_bvh recursed once per level and failed at about 1,000 joints deep.
    m = load(write(tmp_path, deep(bvh_module.MAX_DEPTH)), scale=0.001)
    out = tmp_path / "out.bvh"
    manipret.save_bvh(m, out, scale=0.001)
    back = load(out, scale=0.001)
    assert back.skeleton.names == m.skeleton.names
    np.testing.assert_array_equal(back.skeleton.offsets, m.skeleton.offsets)
