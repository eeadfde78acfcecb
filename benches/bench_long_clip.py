"""Peak memory of retargeting one long clip (the "memory for a long clip" row of the issue
"Crowds at speed": goal < 1 GiB at 100,000 frames, streamed).

A synthetic clip (:func:`manipret.synth.poses.synthesize_clip`, typing then leaning back, 30
fps) retargeted from the bundled office scene to the bundled drafting scene in a fresh Python
subprocess, which reports its peak resident set (``ru_maxrss``) after the imports and the clip
synthesis and again after :func:`manipret.retarget`; the figure is the growth, the
retargeting's own peak. Too slow for the two-minute ``manipret bench`` (minutes at 5,000
frames), so it runs here.

    python -m pytest benches/bench_long_clip.py -s                      # 5,000 frames
    MANIPRET_LONG_FRAMES=20000 python -m pytest benches/bench_long_clip.py -s
    python -m pytest benches/bench_long_clip.py --benchmark-disable     # CI: 200 frames
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

WORKER = """
import json, resource, sys, time
import manipret
from manipret.scene.workplace import workplace_of
from manipret.synth.poses import synthesize_clip

frames = int(sys.argv[1])
src, tgt = manipret.bundled_scene("office"), manipret.bundled_scene("drafting")
# Not settled (settle=False): the settle is a whole-motion solve of the input clip, whose own
# peak would hide the retargeting's in ru_maxrss; the retargeting's memory is what is measured.
motion, _ = synthesize_clip(["typing", "leaning_back"], workplace_of(src), frames=frames,
                            fps=30.0, seed=7, settle=False)
clf, gen = manipret.ManipulationClassifier.default(), manipret.ReferencePoseGenerator.default()
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
t = time.perf_counter()
res = manipret.retarget(motion, src, tgt, classifier=clf, generator=gen)
seconds = time.perf_counter() - t
after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
assert len(res.motion) == frames and res.report.bone_length_error < 1e-5
print(json.dumps({"frames": frames, "before_kib": before, "after_kib": after,
                  "seconds": seconds}))
"""


def measure(frames: int) -> dict[str, float]:
    """Run the worker on a ``frames``-frame clip; its JSON line as a dict."""
    out = subprocess.run(
        [sys.executable, "-c", WORKER, str(frames)],
        capture_output=True,
        text=True,
        check=False,
        env=dict(os.environ),
    )
    if out.returncode != 0:
        raise RuntimeError(f"long-clip worker failed: {out.stderr.strip()[-800:]}")
    result: dict[str, float] = json.loads(out.stdout.strip().splitlines()[-1])
    return result


def test_long_clip_peak_memory(request):
    quick = request.config.getoption("benchmark_disable", False)
    frames = 200 if quick else int(os.environ.get("MANIPRET_LONG_FRAMES", "5000"))
    r = measure(frames)
    assert r["frames"] == frames and r["after_kib"] >= r["before_kib"] > 0
    grown = (r["after_kib"] - r["before_kib"]) / 1024
    print(
        f"\nlong clip, {frames} frames: peak RSS {r['after_kib'] / 1024:,.0f} MiB "
        f"({grown:,.0f} MiB above the {r['before_kib'] / 1024:,.0f} MiB after imports and "
        f"synthesis), retarget {r['seconds']:.1f} s ({frames / r['seconds']:.1f} frames/s)"
    )
