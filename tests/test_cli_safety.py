"""The command line as a careless user meets it: output units, usage errors (exit 2 before any
work), outputs written as a set, SIGKILL at random moments (issue 11, defects 1, 7 and 9)."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import manipret
import numpy as np
import pytest
from manipret.cli import EXIT_GOALS_FAILED, main
from manipret.io.atomic import OutputSet, clean_stale
from manipret.scene.scene import bundled_scene_names

ENV = {**os.environ, "PYTHONPATH": str(Path(manipret.__file__).parents[1])}


def cli(*args: str, cwd: Path | None = None, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "manipret", *args], capture_output=True,
                          text=True, timeout=timeout, env=ENV, cwd=cwd)  # fmt: skip


@pytest.fixture(scope="module")
def clip_cm(tmp_path_factory) -> Path:
    """A 12-frame synthetic clip saved in centimetres (scale 0.01)."""
    d = tmp_path_factory.mktemp("clip")
    assert main(["synth", "--scene", "office", "--kind", "leaning_back,typing", "--frames", "12",
                 "-o", str(d / "m.bvh")]) == 0  # fmt: skip
    cm = d / "cm.bvh"
    manipret.save_bvh(manipret.load_bvh(d / "m.bvh"), cm, scale=0.01)
    return cm


#: Exit statuses with every output written: done, or done with a quality goal missed.
WRITTEN = (0, EXIT_GOALS_FAILED)


def stray(folder: Path) -> list[str]:
    return sorted(n for n in os.listdir(folder) if "manipret-" in n or n.endswith(".tmp"))


# ---------------------------------------------------------------- 1. output units


def test_bvh_scale_output_comes_back_in_the_input_units(clip_cm, tmp_path):
    # Was: save_bvh got scale=1/S, so OFFSET 1.41261 came out as 0.0045 (a 4.7 mm person).
    out = tmp_path / "out.bvh"
    r = cli("retarget", str(clip_cm), "--source", "office", "--target", "drafting",
            "--bvh-scale", "0.01", "-o", str(out), "--quiet")  # fmt: skip
    assert r.returncode in WRITTEN, r.stderr
    src = manipret.load_bvh(clip_cm, scale=0.01)
    back = manipret.load_bvh(out, scale=0.01)
    np.testing.assert_allclose(back.skeleton.offsets, src.skeleton.offsets, rtol=1e-5, atol=1e-7)
    assert 1.5 < back.skeleton.stature < 2.0


# ---------------------------------------------------------------- 9. usage errors


#: (arguments, fragment of the message): usage errors that exit 2 before any work (their time
#: to refusal is in benches/bench_cli_refusal.py).
USAGE_ERRORS = [
    (["demo", "--frames", "-5"], "argument --frames: -5: must be > 0"),
    (["synth", "--scene", "office", "--kind", "typing,,writing", "-o", "x.bvh"], "an empty entry"),
    (["synth", "--scene", "office", "--kind", "typing,dancing", "-o", "x.bvh"], "dancing; known:"),
    (["synth", "--scene", "office", "--kind", "typing", "--fps", "nan", "-o", "x.bvh"], "--fps"),
    (["retarget", "in.bvh", "--source", "office", "--target", "nowhere", "-o", "o.bvh"],
     f"--target: 'nowhere' is neither a scene file nor a bundled scene ({', '.join(bundled_scene_names())})"),
    (["retarget", "in.bvh", "--source", "office", "--target", "drafting", "-o", "no/such/o.bvh"],
     "--output: the folder 'no/such' does not exist"),
    (["retarget", "in.bvh", "--source", "office", "--target", "drafting", "-o", "."],
     "--output: '.' is a folder"),
    (["retarget", "in.bvh", "--source", "office", "--target", "drafting", "-o", "o.bvh",
      "--glb", "missing/o.glb"], "--glb: the folder 'missing' does not exist"),
    (["demo", "--out", "made", "--target", "nowhere"], "--target: 'nowhere'"),
    (["train", "--out", "a/b"], "--out: the folder 'a' does not exist"),
    (["retarget", "in.bvh", "--source", "office", "--target", "é" * 200, "-o", "o.bvh"],
     "is neither a scene file nor a bundled scene"),  # was: exit 1, raw [Errno 36] (fuzzing)
    (["demo", "--out", "d" * 300], "--out: a name in the path is over 255 bytes"),
    # were accepted: eval ran with --jobs -3, batch took a negative BVH scale
    (["eval", "--jobs", "-3", "--only", "demo"], "argument --jobs: -3: must be > 0"),
    # was "must be > 1": train refused --jobs 1
    (["train", "--jobs", "0"], "argument --jobs: 0: must be > 0"),
    (["batch", "clips", "--out", "o", "--bvh-scale", "-1"], "argument --bvh-scale: -1: must be > 0"),
    (["batch", "clips", "--out", "o", "--workers", "-1"], "argument --workers: -1: must be >= 0"),
    (["batch", "clips", "--out", "o", "--threads-per-worker", "0"],
     "argument --threads-per-worker: 0: must be > 0"),
]  # fmt: skip


@pytest.mark.parametrize("args, fragment", USAGE_ERRORS)
def test_usage_errors_exit_2_before_any_work_and_leave_nothing(tmp_path, args, fragment):
    r = cli(*args, cwd=tmp_path)
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert fragment in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert os.listdir(tmp_path) == []  # no empty output folder, no temporaries


def test_bundled_scene_names_work_everywhere_and_are_listed(tmp_path, clip_cm):
    names = ", ".join(bundled_scene_names())
    for cmd in ("retarget", "synth", "demo"):
        assert f"bundled scene name ({names})" in " ".join(cli(cmd, "--help").stdout.split())


def test_synth_with_a_bvh_skeleton_is_one_line_not_a_traceback(tmp_path, clip_cm):
    # Was: a raw AssertionError traceback (Participant.height assumed the default skeleton).
    r = cli("synth", "--scene", "office", "--kind", "typing", "--frames", "5", "--skeleton",
            str(clip_cm), "--bvh-scale", "0.01", "-o", str(tmp_path / "s.bvh"))  # fmt: skip
    assert "Traceback" not in r.stderr and "AssertionError" not in r.stderr, r.stderr
    if r.returncode == 0:  # written in the skeleton's own units
        assert manipret.load_bvh(tmp_path / "s.bvh", scale=0.01).skeleton.stature > 1.5
    else:
        assert r.returncode == 1 and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_version():
    r = cli("--version")
    assert r.returncode == 0 and r.stdout.strip() == f"manipret {manipret.__version__}"


# ---------------------------------------------------------------- 7. outputs as a set


def test_output_set_renames_together_and_removes_temporaries_on_failure(tmp_path):
    (tmp_path / "a.txt").write_text("old")
    with pytest.raises(RuntimeError), OutputSet() as out:
        out.stage(tmp_path / "a.txt").write_text("new")
        out.stage(tmp_path / "b.txt").write_text("new")
        raise RuntimeError("the work failed")
    assert (tmp_path / "a.txt").read_text() == "old" and sorted(os.listdir(tmp_path)) == ["a.txt"]
    with OutputSet(create=tmp_path / "new") as out:
        out.stage(tmp_path / "new" / "x.png").write_text("x")
    assert not (tmp_path / "new").exists()  # made for the set, empty, removed
    with OutputSet() as out:
        for n in ("a.txt", "b.txt"):
            out.stage(tmp_path / n).write_text("new")
        out.commit()
    assert [(tmp_path / n).read_text() for n in ("a.txt", "b.txt")] == ["new", "new"]
    assert stray(tmp_path) == []


KILLED_MID_RENAME = """
import os, signal, sys
from pathlib import Path
from manipret.io.atomic import OutputSet
d = Path(sys.argv[1])
real = os.replace
calls = []
def replace(a, b):
    real(a, b)
    calls.append(b)
    if str(b).endswith("a.txt"):
        os.kill(os.getpid(), signal.SIGKILL)
with OutputSet() as out:
    for n in ("a.txt", "b.txt", "c.txt"):
        out.stage(d / n).write_text("new")
    os.replace = replace
    out.commit()
"""


def test_a_kill_between_renames_is_completed_on_the_next_start(tmp_path):
    for n in ("a.txt", "b.txt", "c.txt"):
        (tmp_path / n).write_text("old")
    p = subprocess.run([sys.executable, "-c", KILLED_MID_RENAME, str(tmp_path)], env=ENV)
    assert p.returncode == -signal.SIGKILL
    texts = {n: (tmp_path / n).read_text() for n in ("a.txt", "b.txt", "c.txt")}
    assert sorted(texts.values()) == ["new", "old", "old"]  # the kill left a mix ...
    clean_stale(tmp_path)  # ... that the next run's start completes
    assert {(tmp_path / n).read_text() for n in texts} == {"new"} and stray(tmp_path) == []


def test_sigkill_at_random_moments_leaves_a_whole_set(clip_cm, tmp_path):
    """Kill ``retarget -o … --glb … --report …`` at seeded random moments: every time the three
    outputs are all of the old run or all of the new one, and a rerun leaves no temporaries."""
    outs = [tmp_path / n for n in ("out.bvh", "out.glb", "report.json")]
    args = ["retarget", str(clip_cm), "--source", "office", "--target", "drafting", "--bvh-scale",
            "0.01", "-o", str(outs[0]), "--glb", str(outs[1]), "--report", str(outs[2]), "--quiet"]  # fmt: skip
    t0 = time.perf_counter()
    assert cli(*args).returncode in WRITTEN
    full = time.perf_counter() - t0
    first = {p: p.read_bytes() for p in outs}
    for p in outs:  # mark them, so that a new set is told from the old one
        p.write_bytes(b"old " + p.name.encode())
    rng = random.Random(11)
    kinds = []
    for i in range(6):
        # Half the kills aimed at the last 30 % of the run, where the outputs are written.
        at = full * (rng.uniform(0.7, 1.05) if i % 2 == 0 else rng.uniform(0.2, 0.7))
        proc = subprocess.Popen([sys.executable, "-m", "manipret", *args], env=ENV,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
        time.sleep(at)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        clean_stale(tmp_path)  # what the next run does first
        state = ["old" if p.read_bytes().startswith(b"old ") else "new" for p in outs]
        assert len(set(state)) == 1, f"kill {i} at {at:.1f} s left a mixed set {state}"
        if state[0] == "new":
            assert {p: p.read_bytes() for p in outs} == first
            for p in outs:
                p.write_bytes(b"old " + p.name.encode())
        kinds.append(state[0])
        assert stray(tmp_path) == [], stray(tmp_path)
    assert cli(*args).returncode in WRITTEN and stray(tmp_path) == []
    assert {p: p.read_bytes() for p in outs} == first
