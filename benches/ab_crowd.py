"""The bench's crowd on two builds side by side, interleaved round by round (a script):

    python benches/ab_crowd.py OLD_PYTHONPATH NEW_PYTHONPATH [rounds [N FRAMES]]

Each side is a worker process (``PYTHONPATH`` = that build's ``python`` directory) holding the
bench's crowd (:func:`manipret.report.crowd_bench._crowd`, default 8 people x 40 frames) after
one untimed job (the scenes' shared data). Each round asks both workers (the order
alternating) to run :func:`manipret.retarget_many` at ``threads=1`` and then ``2``. Prints per
build and thread count the median wall and process CPU time, the per-round 1 -> 2 thread
ratios, the old/new time ratios per round (median), the load average, and whether the two builds'
joints are equal bit for bit.
"""

import os
import sys

import numpy as np
from _ab import interleaved, worker

WORKER = r"""
import hashlib, json, sys, time
import manipret
from manipret.report.crowd_bench import _crowd
from manipret.retargeting.crowd import retarget_many
n, frames = int(sys.argv[1]), int(sys.argv[2])
_, jobs = _crowd(n, frames)
clf, gen = manipret.ManipulationClassifier.default(), manipret.ReferencePoseGenerator.default()
retarget_many(jobs[:1], threads=1, classifier=clf, generator=gen)
print("ready", flush=True)
for line in sys.stdin:
    out = {}
    for th in (1, 2):
        w, c = time.perf_counter(), time.process_time()
        res = retarget_many(jobs, threads=th, classifier=clf, generator=gen)
        out[th] = (time.perf_counter() - w, time.process_time() - c)
        h = hashlib.sha256()
        for r in res:
            h.update(r.motion.rotations.tobytes()); h.update(r.motion.root_positions.tobytes())
        out[f"hash{th}"] = h.hexdigest()
    print(json.dumps(out), flush=True)
"""


def main():
    old, new = sys.argv[1], sys.argv[2]
    rounds = int(sys.argv[3]) if len(sys.argv) > 3 else 5
    n, frames = (int(sys.argv[4]), int(sys.argv[5])) if len(sys.argv) > 5 else (8, 40)
    ws = {k: worker(py, WORKER, [str(n), str(frames)]) for k, py in (("old", old), ("new", new))}
    load0 = os.getloadavg()
    res = interleaved(ws, rounds)
    poses = n * frames
    print(
        f"{n} x {frames} frames, {rounds} rounds, load average {load0[0]:.2f} -> {os.getloadavg()[0]:.2f}"
    )
    for name, rs in res.items():
        for th in ("1", "2"):
            wall = np.median([x[th][0] for x in rs])
            cpu = np.median([x[th][1] for x in rs])
            print(
                f"  {name} threads={th}: wall {wall:.2f} s ({poses / wall:.1f} poses/s), "
                f"CPU {cpu:.2f} s ({poses / cpu:.1f} poses/s of CPU)"
            )
        sc = [x["1"][0] / x["2"][0] for x in rs]
        print(
            f"  {name} 1 -> 2 threads (wall, per round): median x{np.median(sc):.2f} "
            f"({min(sc):.2f}-{max(sc):.2f})"
        )
    for th in ("1", "2"):
        for i, what in ((0, "wall"), (1, "CPU")):
            q = [o[th][i] / nw[th][i] for o, nw in zip(res["old"], res["new"], strict=True)]
            print(
                f"  old/new {what} at threads={th}: median x{np.median(q):.2f} ({min(q):.2f}-{max(q):.2f})"
            )
    hashes = {x[f"hash{t}"] for rs in res.values() for x in rs for t in "12"}
    print(
        f"  joints bit-identical between the builds, rounds and thread counts: {len(hashes) == 1}"
    )


if __name__ == "__main__":
    main()
