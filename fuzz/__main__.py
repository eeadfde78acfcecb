"""``python3 -m fuzz [TARGET ...] [--runs N] [--seconds S]``: fuzz manipret's readers.

Targets: bvh, scene, mesh, model, cli (default: all, one after the other). Each runs
``fuzz.run`` under atheris/libFuzzer in its own process, from the seed corpus
``fuzz/corpus/TARGET`` and the regression inputs ``fuzz/crashes/TARGET``, with new corpus
entries kept in ``fuzz/work/TARGET`` (not committed) and findings written to
``fuzz/findings/TARGET/`` (crash-*, timeout-*, oom-*). A finding is any exception other than
a ManipretError, an input that runs over ``--timeout`` seconds (default 10), or an allocation
over 1 GiB (see fuzz/run.py). Prints one line per target and exits 1 if anything was found.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).parent
TARGETS = ("bvh", "scene", "mesh", "model", "cli")
#: Longest generated input per target (bytes): room for the seeds, short enough to stay fast
#: (the regression inputs longer than this are replayed whole by tests/test_fuzz.py).
MAX_LEN = {"bvh": 8192, "scene": 4096, "mesh": 8192, "model": 16384, "cli": 1024}


def source_tree() -> list[str]:
    """``[python/]`` when the checkout's package has its Rust extension built in place (an
    editable install or a developer build); else ``[]``, so the installed package is used."""
    src = HERE.parent / "python"
    return [str(src)] if any((src / "manipret").glob("_core*.so")) else []


def run_target(target: str, runs: int | None, seconds: int | None, seed: int, timeout: int,
               work: Path, max_len: int, findings: Path) -> dict:  # fmt: skip
    """Fuzz one target; returns its counts (inputs, findings, slowest input, ...)."""
    findings.mkdir(parents=True, exist_ok=True)
    work.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as td:
        stats = Path(td) / "stats.json"
        flags = [f"-seed={seed}", f"-timeout={timeout}", "-rss_limit_mb=0",
                 f"-max_len={max_len}", "-len_control=0", f"-artifact_prefix={findings}/",
                 "-print_final_stats=1"]  # fmt: skip
        if runs is not None:
            flags.append(f"-runs={runs}")
        if seconds is not None:
            flags.append(f"-max_total_time={seconds}")
        dirs = [str(work), str(HERE / "corpus" / target), str(HERE / "crashes" / target)]
        env = {**os.environ, "MALLOC_ARENA_MAX": "2", "PYTHONWARNINGS": "ignore"}
        root = str(HERE.parent)
        env["PYTHONPATH"] = os.pathsep.join([root, *source_tree(), env.get("PYTHONPATH", "")])
        t0 = time.perf_counter()
        p = subprocess.run(
            [sys.executable, "-m", "fuzz.run", target, str(stats), "--", *flags, *dirs],
            capture_output=True, text=True, env=env, cwd=root,
        )  # fmt: skip
        elapsed = time.perf_counter() - t0
        counts = json.loads(stats.read_text()) if stats.exists() else {}
    log = p.stderr
    done = re.search(r"Done (\d+) runs in (\d+) second", log)
    units = re.findall(r"Test unit written to \S*/(crash|timeout|oom|leak)-", log)
    kinds = {
        "exceptions": units.count("crash") + units.count("leak"),
        "hangs": units.count("timeout"),
        "oom": units.count("oom") + len(re.findall(r"MemoryError", log)),
    }
    out = {
        "target": target,
        "inputs": int(done.group(1)) if done else counts.get("inputs", 0),
        "accepted": counts.get("accepted", 0),
        "refused_with_ManipretError": counts.get("refused", 0),
        **kinds,
        "slowest_input_s": round(counts.get("slowest_s", 0.0), 3),
        "largest_input_bytes": counts.get("largest_input", 0),
        "seconds": round(elapsed, 1),
        "exit": p.returncode,
    }
    if p.returncode != 0 or any(kinds.values()):
        tail = "\n".join(log.splitlines()[-40:])
        out["log_tail"] = tail
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python3 -m fuzz", description=__doc__.split("\n\n")[1])
    ap.add_argument("targets", nargs="*", metavar="TARGET",
                    help=f"one or more of {', '.join(TARGETS)} (default: all)")  # fmt: skip
    ap.add_argument("--runs", type=int, help="inputs per target (libFuzzer -runs)")
    ap.add_argument("--seconds", type=int, help="time per target (libFuzzer -max_total_time)")
    ap.add_argument("--seed", type=int, default=1, help="libFuzzer's random seed (default 1)")
    ap.add_argument("--timeout", type=int, default=10, help="a hang: one input over this (s)")
    ap.add_argument(
        "--max-len", type=int, help=f"longest generated input, bytes (default {MAX_LEN})"
    )
    ap.add_argument("--fresh", action="store_true",
                    help="start from the committed corpus only (clear fuzz/work/TARGET)")  # fmt: skip
    ap.add_argument("--json", action="store_true", help="print the counts as JSON lines")
    ap.add_argument("--work", type=Path, default=HERE / "work",
                    help="folder of the growing corpora, one per target (default: fuzz/work)")  # fmt: skip
    ap.add_argument("--findings", type=Path, default=HERE / "findings",
                    help="folder for crash-/timeout-/oom- inputs (default: fuzz/findings)")  # fmt: skip
    a = ap.parse_args(argv)
    unknown = sorted(set(a.targets) - set(TARGETS))
    if unknown:
        ap.error(f"unknown target(s) {', '.join(unknown)}; known: {', '.join(TARGETS)}")
    if a.runs is None and a.seconds is None:
        a.runs = 100_000
    bad = 0
    for t in a.targets or TARGETS:
        work = a.work / t
        if a.fresh:
            shutil.rmtree(work, ignore_errors=True)
        max_len = a.max_len or MAX_LEN[t]
        r = run_target(t, a.runs, a.seconds, a.seed, a.timeout, work, max_len, a.findings / t)
        found = r["exit"] != 0 or r["exceptions"] or r["hangs"] or r["oom"]
        bad += bool(found)
        if a.json:
            print(json.dumps(r), flush=True)
        else:
            print(f"{t:6s} {r['inputs']:>8d} inputs in {r['seconds']:>7.1f} s: "
                  f"{r['accepted']} accepted, {r['refused_with_ManipretError']} ManipretError, "
                  f"{r['exceptions']} other exceptions, {r['hangs']} hangs > {a.timeout} s, "
                  f"{r['oom']} allocations > 1 GiB; slowest input {r['slowest_input_s']} s",
                  flush=True)  # fmt: skip
        if found:
            print(r.get("log_tail", ""), file=sys.stderr)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
