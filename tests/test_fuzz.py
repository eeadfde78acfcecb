"""The fuzz harnesses on the default test path: every seed and every regression input of
issue 11 (fuzz/crashes) replayed, then a short fixed-seed atheris run of each reader.

The long run is ``python3 -m fuzz`` (fuzz/README.md)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the fuzz/ folder is not part of the installed package

from fuzz import harness  # noqa: E402
from fuzz.__main__ import TARGETS  # noqa: E402

#: Inputs of the short run per target: about 10–25 s each on one core, ~1.5 min in all.
SHORT_RUNS = {"bvh": 400, "scene": 400, "mesh": 300, "model": 400, "cli": 1500}


def inputs(kind: str) -> list[tuple[str, Path]]:
    return [(t, p) for t in TARGETS for p in sorted((ROOT / "fuzz" / kind / t).glob("*"))]


@pytest.mark.parametrize(("target", "path"), inputs("crashes"), ids=lambda v: getattr(v, "name", v))
def test_regression_inputs_are_refused_with_manipret_errors(target, path):
    before = harness.STATS.refused
    harness.run_one(target, path.read_bytes())  # anything but a ManipretError propagates
    if path.name not in ("deep_1000_saves.bvh", "target_bundled.txt"):
        assert harness.STATS.refused == before + 1, f"{path.name} was accepted"


@pytest.mark.parametrize("target", TARGETS)
def test_seeds_reach_the_accepting_path(target):
    before = harness.STATS.accepted
    seeds = sorted((ROOT / "fuzz" / "corpus" / target).glob("*"))
    for p in seeds:
        harness.run_one(target, p.read_bytes())
    assert harness.STATS.accepted - before >= max(1, len(seeds) // 2), "seeds mostly refused"


pytest.importorskip("atheris", reason="atheris is in the test extra: pip install '.[test]'")


@pytest.mark.parametrize("target", TARGETS)
def test_short_fuzz_run_finds_nothing(target, tmp_path):
    from fuzz.__main__ import source_tree

    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), *source_tree()])}
    r = subprocess.run(
        [sys.executable, "-m", "fuzz", target, "--runs", str(SHORT_RUNS[target]), "--seed", "1",
         "--work", str(tmp_path / "work"), "--findings", str(tmp_path / "findings"), "--json"],
        capture_output=True, text=True, cwd=ROOT, env=env, timeout=300,
    )  # fmt: skip
    lines = [json.loads(line) for line in r.stdout.splitlines() if line.startswith("{")]
    assert r.returncode == 0 and len(lines) == 1, r.stdout + r.stderr
    (res,) = lines
    assert res["inputs"] == SHORT_RUNS[target], res
    assert res["exceptions"] == res["hangs"] == res["oom"] == 0, res
    assert res["accepted"] + res["refused_with_ManipretError"] == res["inputs"], res
