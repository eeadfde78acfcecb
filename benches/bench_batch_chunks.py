"""Chunked against unchunked: how far a long clip retargeted as overlapping chunks (``manipret
batch --chunk-frames``) is from the same clip retargeted as one task, and what the seams cost.

A synthetic clip (typing, leaning back, writing, a phone call; 200 frames at 30 fps, office →
drafting stool) goes through ``manipret.batch.run`` serially (``workers=0``) once as one task
and once in 3 chunks of 87 frames (``chunk_frames=90``, the default overlap of 1 s), with the
default options (the whole-motion solve) and with the per-frame solver. Printed per case: the
largest joint difference per frame (median, 95th percentile, max), the largest per-frame step
of any joint inside each overlap (chunked vs unchunked: the seam jump), the mean joint jerk
(chunked / unchunked) and the report's jerk and joint-jump ratios; for the whole-motion solve
also how far the unchunked result itself moves when only its solve's windows change (40
frames instead of 48): the yardstick of a chunk, whose windows start elsewhere. Nothing is
asserted (tests/batch/test_chunks.py holds the bounds); it prints figures.

    python -m pytest benches/bench_batch_chunks.py -s -p no:logging
    python -m pytest benches/bench_batch_chunks.py --benchmark-disable  # CI: 120 frames, 2 chunks,
                                                                        # default options only
"""

from __future__ import annotations

import json

import manipret
import numpy as np
from manipret import batch
from manipret.scene.scene import data_path
from manipret.scene.workplace import workplace_of
from manipret.synth.poses import synthesize_clip

OFFICE = data_path("scenes", "office.json")
DRAFTING = data_path("scenes", "drafting.json")
FRAMES, CHUNK = 200, 90


def _jerk(p: np.ndarray, fps: float) -> float:
    return float(np.linalg.norm(np.diff(p, n=3, axis=0) * fps**3, axis=-1).mean())


def _window_yardstick(job: batch.ClipJob, tmp_path, a: np.ndarray) -> str:
    """How far the unchunked result moves when its solve's windows are 40 frames, not 48."""
    from manipret.ik.motion import MotionOptions

    opt = manipret.RetargetOptions(motion=MotionOptions(window=40))
    d = tmp_path / "whole-window40"
    res = batch.run([job], d, workers=0, progress=False, options=opt, chunk_frames=None)
    assert not res.failed, res.records
    w = manipret.load_bvh(d / "long.bvh").positions().astype(np.float64)
    diff = np.linalg.norm(a - w, axis=-1).max(axis=1)
    return (
        "unchunked with 40-frame windows against 48 (the solve's own spread): median "
        f"{100 * np.median(diff):.2f} cm, 95 % {100 * np.percentile(diff, 95):.1f} cm, "
        f"max {100 * diff.max():.1f} cm"
    )


def test_chunked_against_unchunked(request, tmp_path, capsys):
    smoke = request.config.getoption("benchmark_disable", False)
    frames = 120 if smoke else FRAMES
    motion, _ = synthesize_clip(
        ["typing", "leaning_back", "writing", "phone_call"],
        workplace_of(manipret.bundled_scene("office")),
        frames=frames,
        seed=3,
    )
    manipret.save_bvh(motion, tmp_path / "long.bvh")
    job = batch.ClipJob("long", tmp_path / "long.bvh", OFFICE, DRAFTING)
    lines = []
    cases = [("default options", None), ("per-frame", manipret.RetargetOptions(solver="per-frame"))]
    for label, opt in cases[:1] if smoke else cases:
        out = {}
        for how, chunk in (("whole", None), ("chunked", CHUNK)):
            d = tmp_path / f"{label.split()[0]}-{how}"
            res = batch.run([job], d, workers=0, progress=False, options=opt, chunk_frames=chunk)
            assert not res.failed, res.records
            out[how] = (res, manipret.load_bvh(d / "long.bvh").positions().astype(np.float64))
        (ra, a), (rb, b) = out["whole"], out["chunked"]
        ranges = rb.records["long"]["chunks"]
        diff = np.linalg.norm(a - b, axis=-1).max(axis=1)
        step_a = np.linalg.norm(np.diff(a, axis=0), axis=-1).max(axis=1)
        step_b = np.linalg.norm(np.diff(b, axis=0), axis=-1).max(axis=1)
        seams = [
            f"{s}-{e}: {100 * step_b[s - 1 : e].max():.1f} vs {100 * step_a[s - 1 : e].max():.1f} cm"
            for (s, _), (_, e) in zip(ranges[1:], ranges[:-1], strict=True)
        ]
        rep = {
            how: json.loads((r.out / "long.report.json").read_text())["summary"]
            for how, (r, _) in out.items()
        }
        lines += [
            f"{label}: chunks {ranges}",
            f"  largest joint difference per frame: median {100 * np.median(diff):.2f} cm, "
            f"95 % {100 * np.percentile(diff, 95):.1f} cm, max {100 * diff.max():.1f} cm",
            "  seam jump (largest per-frame joint step in each overlap, chunked vs whole): "
            + "; ".join(seams)
            + f"; whole clip's largest step anywhere {100 * step_a.max():.1f} cm",
            f"  mean joint jerk chunked / whole: ×{_jerk(b, 30.0) / _jerk(a, 30.0):.2f}; "
            f"report jerk_ratio {rep['chunked']['jerk_ratio']:.2f} vs {rep['whole']['jerk_ratio']:.2f}, "
            f"joint_jump_ratio {rep['chunked']['joint_jump_ratio']:.2f} vs {rep['whole']['joint_jump_ratio']:.2f}",
            f"  time: whole {ra.seconds:.1f} s, chunked {rb.seconds:.1f} s (serial, one process)",
        ]
        if opt is None:
            lines.append("  " + _window_yardstick(job, tmp_path, a))
    with capsys.disabled():
        print(f"\nchunked vs unchunked, {frames}-frame synthetic clip, office → drafting")
        print("\n".join(lines))
