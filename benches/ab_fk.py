"""FK of two builds side by side, interleaved round by round in one run (a script):

    python benches/ab_fk.py OLD_PYTHONPATH NEW_PYTHONPATH [rounds [core|sk]]

Each side is a worker process (``PYTHONPATH`` = that build's ``python`` directory) holding
the same 20k poses (:func:`manipret.report.bench._poses`, seed 4). Each round asks both
workers (the order alternating) to time one call of each kind: ``CoreSkeleton.forward`` at
``threads=1`` and ``2``, and ``Skeleton.forward(..., with_globals=True)`` under
``kernels.core_threads(1)`` and ``(2)``. Prints, per build and kind, the median wall times,
the per-round 1 -> 2 thread ratios (median, quartiles), process CPU per call, the calling
thread's share of it at 2 threads (the serial part), and the ratio over the rounds where
both calls had their cores (process CPU / wall >= 0.9 at 1 thread and >= 1.8 at 2): on a
shared machine the other jobs, not the code, decide the wall-time ratio of the other rounds.
"""

import os
import sys

import numpy as np
from _ab import interleaved, worker

WORKER = r"""
import json, sys, time
import manipret
from manipret import kernels
from manipret.report.bench import _poses
sk = manipret.Skeleton.default(); rot, root = _poses(sk, 20000, seed=4); core = sk._core
def sk1():
    with kernels.core_threads(1): sk.forward(rot, root, with_globals=True)
def sk2():
    with kernels.core_threads(2): sk.forward(rot, root, with_globals=True)
fns = {"core1": lambda: core.forward(rot, root, threads=1), "core2": lambda: core.forward(rot, root, threads=2), "sk1": sk1, "sk2": sk2}
if len(sys.argv) > 1:
    fns = {k: f for k, f in fns.items() if k.startswith(sys.argv[1])}
for f in fns.values(): f(); f()
print("ready", flush=True)
for line in sys.stdin:
    out = {}
    for k, f in fns.items():
        w, p, t = time.perf_counter(), time.process_time(), time.thread_time()
        f()
        out[k] = (time.perf_counter() - w, time.process_time() - p, time.thread_time() - t)
    print(json.dumps(out), flush=True)
"""


KINDS = sys.argv[4:5]  # "core" or "sk": time only that kind (default both)


def main():
    old, new = sys.argv[1], sys.argv[2]
    rounds = int(sys.argv[3]) if len(sys.argv) > 3 else 41
    ws = {k: worker(py, WORKER, KINDS) for k, py in (("old", old), ("new", new))}
    load0 = os.getloadavg()
    res = interleaved(ws, rounds)
    print(f"{rounds} rounds, load average {load0[0]:.2f} -> {os.getloadavg()[0]:.2f}")
    for name, rs in res.items():
        a = {k: np.array([x[k] for x in rs]) * 1e3 for k in rs[0]}
        for kind in KINDS or ["core", "sk"]:
            t1, t2 = a[kind + "1"], a[kind + "2"]
            ratio = t1[:, 0] / t2[:, 0]
            q1, q3 = np.percentile(ratio, [25, 75])
            share = np.median(t2[:, 2] / t2[:, 1])
            print(
                f"{name:3} {kind:4}: 1 thread {np.median(t1[:, 0]):6.2f} ms, 2 threads {np.median(t2[:, 0]):6.2f} ms wall (medians): "
                f"x{np.median(t1[:, 0]) / np.median(t2[:, 0]):.2f}; per-round ratio median x{np.median(ratio):.2f} (IQR {q1:.2f}-{q3:.2f}), "
                f"best x{t1[:, 0].min() / t2[:, 0].min():.2f}; CPU/call {np.median(t1[:, 1]):.2f} / {np.median(t2[:, 1]):.2f} ms, caller share at 2 threads {100 * share:.1f} %"
            )
            free = (t1[:, 1] / t1[:, 0] >= 0.9) & (t2[:, 1] / t2[:, 0] >= 1.8)
            if free.any():
                print(
                    f"          rounds where both calls had their cores (1-thread call >= 0.9 cores, 2-thread >= 1.8): {free.sum()}, "
                    f"ratio median x{np.median(ratio[free]):.2f} (range {ratio[free].min():.2f}-{ratio[free].max():.2f})"
                )
            else:
                print("          no round where both calls had their cores")


main()
