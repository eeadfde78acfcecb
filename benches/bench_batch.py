"""Batch throughput (clips/s): ``manipret.batch.run`` on 1 and 2 Dask workers against a plain
serial loop of ``manipret.retarget`` calls, side by side in one run.

Synthetic clips (typing, then leaning back), office → drafting. Every process doing the work is
pinned to one thread (``RAYON_NUM_THREADS=1``, ``OMP_NUM_THREADS=1``, …), so that two workers
on two cores are compared fairly with one:

* serial loop — a fresh Python process (pinned likewise) loads the scenes and models once,
  then loads, retargets and saves each clip; only the loop is timed;
* batch, N workers — a ``LocalCluster`` of N worker processes (1 thread each) is started and
  the packages imported on its workers before the rounds (startup is not timed; it is printed
  once for 2 workers, cold), then each round runs ``batch.run`` into a fresh OUT_DIR. The first
  round also builds each worker's scene/model/correspondence cache, as any batch does once.

Rounds interleave the three, and the figures are medians over rounds: clips/s (wall clock) and
CPU seconds per clip, of the worker processes (or of the loop's process) and of this process
(the client, with the local cluster's scheduler). The CPU figures show what the parallel work
costs when other load makes wall-clock ratios meaningless — e.g. on a Linux machine shared with
other login sessions, where the scheduler's autogroups give each session an equal share of the
cores however many processes it runs. Every output of every
round is checked to be byte-identical to the serial loop's. The goal (issue 14) is 2 workers
≥ 1.8× one on 2 cores; the bench prints the ratio and does not assert it (the machine is
shared, timings are noisy).

    python -m pytest benches/bench_batch.py -s                      # 8 clips × 30 frames, 3 rounds
    MANIPRET_BENCH=full python -m pytest benches/bench_batch.py -s  # 16 clips × 60 frames
    python -m pytest benches/bench_batch.py --benchmark-disable     # CI: 2 tiny clips, one round
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import manipret
import numpy as np
import pytest
from manipret import batch
from manipret.batch.runner import thread_env
from manipret.scene.scene import data_path
from manipret.scene.workplace import workplace_of
from manipret.synth.poses import synthesize_clip

OFFICE = data_path("scenes", "office.json")
DRAFTING = data_path("scenes", "drafting.json")
#: size name -> (clips, frames per clip, rounds)
SIZES = {"ci": (2, 8, 1), "small": (8, 30, 3), "full": (16, 60, 3)}

_SERIAL_LOOP = """
import json, sys, time
from pathlib import Path
import manipret
out = Path(sys.argv[1])
source, target = manipret.Scene.from_file(sys.argv[2]), manipret.Scene.from_file(sys.argv[3])
clf, gen = manipret.ManipulationClassifier.default(), manipret.ReferencePoseGenerator.default()
t, c = time.perf_counter(), time.process_time()
for p in map(Path, sys.argv[4:]):
    res = manipret.retarget(manipret.load_bvh(p), source, target, classifier=clf, generator=gen)
    manipret.save_bvh(res.motion, out / p.name)
print(json.dumps({"seconds": time.perf_counter() - t, "cpu": time.process_time() - c}))
"""


def _size(config: pytest.Config) -> str:
    if os.environ.get("MANIPRET_BENCH") == "full" or config.getoption("benchmark_enable", False):
        return "full"
    return "ci" if config.getoption("benchmark_disable", False) else "small"


def _serial_loop(clips: list[Path], out: Path) -> tuple[float, float]:
    """(wall seconds, CPU seconds) of the plain loop in a fresh process pinned to 1 thread."""
    out.mkdir(parents=True)
    env = dict(os.environ, **thread_env(1))
    args = [sys.executable, "-c", _SERIAL_LOOP, str(out), str(OFFICE), str(DRAFTING)]
    args += [str(c) for c in clips]
    r = subprocess.run(args, env=env, capture_output=True, text=True, timeout=3600, check=True)
    d = json.loads(r.stdout.strip().splitlines()[-1])
    return float(d["seconds"]), float(d["cpu"])


def _cpu_seconds() -> float:
    return time.process_time()


def _cluster_cpu(client) -> tuple[float, float]:
    """CPU seconds used so far by the worker processes of ``client`` (summed) and by this
    process (the client, and the local cluster's scheduler)."""
    return sum(client.run(_cpu_seconds).values()), time.process_time()


def _warm(client) -> None:
    def imports() -> int:
        import manipret.batch.task  # noqa: F401
        import manipret.retargeting.pipeline  # noqa: F401

        return os.getpid()

    client.run(imports)


def _same(out: Path, reference: Path, clips: list[Path]) -> None:
    for c in clips:
        got, want = (out / c.name).read_bytes(), (reference / c.name).read_bytes()
        assert got == want, f"{out / c.name} differs from the serial loop's output"


def test_batch_throughput(request, benchmark, tmp_path, capsys):
    from distributed import Client, LocalCluster

    size = _size(request.config)
    n_clips, frames, rounds = SIZES[size]
    lib = tmp_path / "clips"
    lib.mkdir()
    wp = workplace_of(manipret.bundled_scene("office"))
    clips = []
    for i in range(n_clips):
        motion, _ = synthesize_clip(["typing", "leaning_back"], wp, frames=frames, seed=i)
        clips.append(lib / f"clip{i:03d}.bvh")
        manipret.save_bvh(motion, clips[-1])

    load = os.getloadavg()
    t = time.perf_counter()
    clusters = {}
    for n in (1, 2):
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address="127.0.0.1:0", env=thread_env(1))  # fmt: skip
        clusters[n] = (cluster, Client(cluster))
        if n == 2:
            startup = time.perf_counter() - t
        _warm(clusters[n][1])
        t = time.perf_counter()
    names = ["serial loop", "batch, 1 worker", "batch, 2 workers"]
    rates: dict[str, list[float]] = {n: [] for n in names}
    cpu: dict[str, list[float]] = {n: [] for n in names}  # workers' (or the loop's) CPU s/clip
    client_cpu: dict[str, list[float]] = {n: [0.0] for n in names}  # client + scheduler
    k = iter(range(1000))

    def one_round() -> None:
        r = next(k)
        ref = tmp_path / f"serial{r}"
        wall, c = _serial_loop(clips, ref)
        rates[names[0]].append(n_clips / wall)
        cpu[names[0]].append(c / n_clips)
        for n in (1, 2):
            out, client = tmp_path / f"batch{n}_{r}", clusters[n][1]
            c0 = _cluster_cpu(client)
            res = batch.run(lib, out, source=OFFICE, target=DRAFTING, client=client, progress=False)
            c1 = _cluster_cpu(client)
            cpu[names[n]].append((c1[0] - c0[0]) / n_clips)
            client_cpu[names[n]].append((c1[1] - c0[1]) / n_clips)
            assert len(res.ran) == n_clips and not res.failed and not res.skipped
            rates[names[n]].append(n_clips / res.seconds)
            _same(out, ref, clips)

    try:
        benchmark.pedantic(one_round, rounds=rounds, iterations=1)
    finally:
        for cluster, client in clusters.values():
            client.close()
            cluster.close()
    med = {name: float(np.median(v)) for name, v in rates.items()}
    med_cpu = {name: float(np.median(v)) for name, v in cpu.items()}
    med_client = {name: float(np.median(v[1:] or v)) for name, v in client_cpu.items()}
    with capsys.disabled():
        print(f"\nbatch throughput: {n_clips} clips × {frames} frames (office → drafting), "
              f"median of {len(rates['serial loop'])} round(s), 1 thread per process")  # fmt: skip
        for name, v in med.items():
            each = ", ".join(f"{x:.3f}" for x in rates[name])
            print(
                f"  {name:<17} {v:7.3f} clips/s, CPU s/clip: {med_cpu[name]:5.2f} worker + "
                f"{med_client[name]:4.2f} client  (rounds: {each} clips/s)"
            )
        print(f"  2 workers / 1 worker: ×{med['batch, 2 workers'] / med['batch, 1 worker']:.2f} (goal ≥ 1.8); "
              f"1 worker / serial loop: ×{med['batch, 1 worker'] / med['serial loop']:.2f}")  # fmt: skip
        print(f"  starting a 2-worker LocalCluster (not in the rates): {startup:.1f} s; "
              f"load average before: {load[0]:.1f}, after: {os.getloadavg()[0]:.1f}")  # fmt: skip
