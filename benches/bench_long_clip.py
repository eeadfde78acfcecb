"""Peak memory and speed of retargeting long clips, streamed (the "memory for a long clip" row
of the issue "Crowds at speed": cost linear in frames, peak memory < 1 GiB at 100,000 frames).

The clip is synthetic: :func:`manipret.synth.poses.synthesize_clip` of typing, leaning back,
writing and a phone call (1,000 frames at 30 fps at the office desk, not settled), played
forward and backward in turn to the length asked (so it is continuous: no jump where a copy
ends), written as a BVH file a block at a time by a first subprocess. A second, fresh
subprocess then does what ``manipret retarget IN.bvh --chunk-frames N`` does: reads the file a
block at a time (:func:`manipret.io.bvh_stream.load_bvh_blocks`), retargets it office →
drafting stool chunk by chunk (:func:`manipret.retarget_stream_to_bvh`) and writes the output
as the parts come; it reports its peak resident set (``ru_maxrss``) after the imports and
after each part, and its wall and CPU time.

    MANIPRET_LONG_FRAMES=1000,5000,20000 python -m pytest benches/bench_long_clip.py -s
    MANIPRET_CHUNK_FRAMES=1000   # chunk length (default 1000; the command's default is 3600)
    MANIPRET_LONG_MODE=whole     # one retarget() of the whole clip in memory instead (before)
    MANIPRET_LONG_LOG=FILE       # append each part's figures to FILE as a JSON line as it comes
                                 # (peak and current RSS, C heap in use and free, CPU so far)
    python -m pytest benches/bench_long_clip.py --benchmark-disable     # CI: 120 frames

Lengths run one after the other, each in its own processes; the figures of a run are printed
as a table, with the CPU seconds per frame of each length (flat when the cost is linear).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

MAKER = """
import sys
import numpy as np
import manipret
from manipret.io.bvh_stream import BvhWriter
from manipret.scene.workplace import workplace_of
from manipret.synth.poses import synthesize_clip

frames, path = int(sys.argv[1]), sys.argv[2]
base_n = min(frames, 1000)
base, _ = synthesize_clip(["typing", "leaning_back", "writing", "phone_call"],
                          workplace_of(manipret.bundled_scene("office")), frames=base_n,
                          fps=30.0, seed=7, settle=False)
with BvhWriter(path, base.skeleton, frames, base.fps) as w:
    done, k = 0, 0
    while done < frames:
        n = min(base_n, frames - done)
        idx = np.arange(n) if k % 2 == 0 else np.arange(base_n - 1, base_n - 1 - n, -1)
        w.write(base.rotations[idx], base.root_positions[idx])
        done, k = done + n, k + 1
"""

WORKER = """
import ctypes, json, os, resource, sys, time
import manipret
from manipret.io.bvh_stream import load_bvh_blocks

path, out, chunk, mode = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]
log = os.environ.get("MANIPRET_LONG_LOG")  # a file to append each part's line to, as it comes
class _MI(ctypes.Structure):
    _fields_ = [(n, ctypes.c_size_t) for n in "arena ordblks smblks hblks hblkhd usmblks "
                "fsmblks uordblks fordblks keepcost".split()]
try:
    _mi = ctypes.CDLL("libc.so.6").mallinfo2
    _mi.restype = _MI
    heap = lambda: (lambda m: ((m.uordblks + m.hblkhd) // 1024, m.fordblks // 1024))(_mi())
except (OSError, AttributeError):  # not glibc: no figures of the C heap
    heap = lambda: (None, None)
src, tgt = manipret.bundled_scene("office"), manipret.bundled_scene("drafting")
clf, gen = manipret.ManipulationClassifier.default(), manipret.ReferencePoseGenerator.default()
rss = lambda: resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
def now():  # current resident set, KiB
    with open("/proc/self/status") as fh:
        return next(int(l.split()[1]) for l in fh if l.startswith("VmRSS:"))
before = rss()
t, c = time.perf_counter(), time.process_time()
motion = load_bvh_blocks(path)
loaded = rss()
parts = []
if mode == "whole":
    res = manipret.retarget(motion, src, tgt, classifier=clf, generator=gen)
    manipret.save_bvh(res.motion, out)
    failed = res.report.failed()
else:
    def seen(part, doc):
        used, free = heap()
        parts.append({"range": doc["range"], "maxrss_kib": rss(), "rss_kib": now(),
                      "heap_used_kib": used, "heap_free_kib": free,
                      "cpu": round(time.process_time() - c, 2), "failed": doc["failed"]})
        if log:
            with open(log, "a") as fh:
                fh.write(json.dumps({"frames": len(motion), **parts[-1]}) + "\\n")
    manipret.retarget_stream_to_bvh(motion, src, tgt, out, chunk_frames=chunk, classifier=clf,
                                    generator=gen, on_part=seen)
    failed = sorted({g for p in parts for g in p["failed"]})
print(json.dumps({"frames": len(motion), "before_kib": before, "loaded_kib": loaded,
                  "after_kib": rss(), "seconds": time.perf_counter() - t,
                  "cpu": time.process_time() - c, "parts": parts, "failed": failed}))
"""


def _run(code: str, *args: str) -> str:
    out = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True,
                         check=False, env=dict(os.environ))  # fmt: skip
    if out.returncode != 0:
        raise RuntimeError(f"long-clip subprocess failed: {out.stderr.strip()[-800:]}")
    return out.stdout


def measure(frames: int, chunk: int, mode: str = "stream") -> dict:
    """Make a ``frames``-frame clip, retarget it in a fresh process (streamed in chunks of
    ``chunk`` frames, or whole); the worker's JSON line as a dict."""
    with tempfile.TemporaryDirectory(prefix="manipret-long-") as d:
        src, dst = Path(d) / "in.bvh", Path(d) / "out.bvh"
        _run(MAKER, str(frames), str(src))
        line = _run(WORKER, str(src), str(dst), str(chunk), mode).strip().splitlines()[-1]
        result: dict = json.loads(line)
        result["out_bytes"] = dst.stat().st_size
    return result


def test_long_clip_peak_memory(request):
    quick = request.config.getoption("benchmark_disable", False)
    env = os.environ.get("MANIPRET_LONG_FRAMES", "1000,5000")
    lengths = [120] if quick else [int(x) for x in env.split(",") if x.strip()]
    chunk = 90 if quick else int(os.environ.get("MANIPRET_CHUNK_FRAMES", "1000"))
    mode = os.environ.get("MANIPRET_LONG_MODE", "stream")
    print(f"\nlong clips, {mode}" + (f", chunks of {chunk} frames" if mode == "stream" else ""))
    print("frames | peak RSS MiB | above imports | after reading | s wall | s CPU | frames/s "
          "| CPU ms/frame | peak RSS after first / last part (current) | goals missed")  # fmt: skip
    for frames in lengths:
        r = measure(frames, chunk, mode)
        assert r["frames"] == frames and r["after_kib"] >= r["before_kib"] > 0
        assert r["out_bytes"] > 0
        mib = lambda k: k / 1024  # noqa: E731
        parts = r["parts"]
        trail = "-"
        if parts:
            p0, p1 = parts[0], parts[-1]
            trail = (f"{mib(p0['maxrss_kib']):,.0f} / {mib(p1['maxrss_kib']):,.0f} "
                     f"(now {mib(p0['rss_kib']):,.0f} / {mib(p1['rss_kib']):,.0f})")  # fmt: skip
        print(
            f"{frames:,} | {mib(r['after_kib']):,.0f} | {mib(r['after_kib'] - r['before_kib']):,.0f}"
            f" | {mib(r['loaded_kib'] - r['before_kib']):,.0f} | {r['seconds']:.0f} | "
            f"{r['cpu']:.0f} | {frames / r['seconds']:.1f} | {1000 * r['cpu'] / frames:.0f} | "
            f"{trail} | {', '.join(r['failed']) or 'none'}",
            flush=True,
        )
