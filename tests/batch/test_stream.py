"""Streamed retargeting (manipret.batch.stream) and its block-wise BVH reader and writer
(manipret.io.bvh_stream): what is read and written equals load_bvh / save_bvh bit for bit, a
failure midway leaves no output (nor a temporary) and any previous file as it was, bad
arguments are refused before any work, naming what is wrong. The equality of the streamed and
the batch-chunked output is in test_chunks.py (it shares that module's long clip)."""

from __future__ import annotations

import gc
import json
import os
import subprocess
import sys
import tracemalloc

import manipret
import numpy as np
import pytest
from manipret.batch import stream
from manipret.errors import BvhError, InputError
from manipret.io.bvh_stream import BvhWriter, load_bvh_blocks
from manipret.scene.scene import data_path
from manipret.scene.workplace import workplace_of
from manipret.synth.poses import synthesize_clip


@pytest.fixture(scope="module")
def clip():
    motion, _ = synthesize_clip(["typing", "leaning_back"],
                                workplace_of(manipret.bundled_scene("office")), frames=40,
                                fps=24.0, seed=5, settle=False)  # fmt: skip
    return motion


def test_block_reader_and_writer_equal_load_and_save(clip, tmp_path):
    manipret.save_bvh(clip, tmp_path / "a.bvh", scale=0.01)
    whole = manipret.load_bvh(tmp_path / "a.bvh", scale=0.01)
    for block in (1, 7, 4096):
        got = load_bvh_blocks(tmp_path / "a.bvh", scale=0.01, block=block)
        assert got.skeleton.names == whole.skeleton.names and got.fps == whole.fps
        assert np.array_equal(got.rotations, whole.rotations)
        assert np.array_equal(got.root_positions, whole.root_positions)
    with BvhWriter(tmp_path / "b.bvh", whole.skeleton, len(whole), whole.fps, scale=0.01) as w:
        for s in range(0, len(whole), 9):
            w.write(whole.rotations[s : s + 9], whole.root_positions[s : s + 9])
    manipret.save_bvh(whole, tmp_path / "c.bvh", scale=0.01)
    assert (tmp_path / "b.bvh").read_bytes() == (tmp_path / "c.bvh").read_bytes()


def test_block_reader_names_the_file_line_and_problem(clip, tmp_path):
    path = tmp_path / "bad.bvh"
    manipret.save_bvh(clip, path)
    lines = path.read_text().splitlines()
    first = lines.index("MOTION") + 3
    lines[first + 5] = lines[first + 5].replace(" ", " nan ", 1)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(BvhError, match=rf"bad\.bvh:{first + 6}: "):
        load_bvh_blocks(path)
    path.write_text("\n".join(lines[: first + 3]) + "\n")  # truncated
    with pytest.raises(BvhError, match="truncated MOTION"):
        load_bvh_blocks(path)
    with pytest.raises(BvhError, match="missing.bvh: cannot read"):
        load_bvh_blocks(tmp_path / "missing.bvh")


def test_a_writer_left_early_or_by_an_error_leaves_no_file(clip, tmp_path):
    out = tmp_path / "out.bvh"
    out.write_text("old")
    with pytest.raises(BvhError, match="10 frames written of the 40 announced"):
        with BvhWriter(out, clip.skeleton, len(clip), clip.fps) as w:
            w.write(clip.rotations[:10], clip.root_positions[:10])
    with pytest.raises(RuntimeError, match="boom"):
        with BvhWriter(out, clip.skeleton, len(clip), clip.fps) as w:
            w.write(clip.rotations[:10], clip.root_positions[:10])
            raise RuntimeError("boom")
    assert out.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["out.bvh"]


def test_a_failure_in_a_later_chunk_leaves_no_half_written_output(clip, tmp_path, monkeypatch):
    """The first chunk is solved and its frames written; the second fails: the output is not
    there (a previous file stays as it was) and no temporary is left."""
    real, calls = stream.retarget, []

    def fail_second(*args, **kwargs):
        calls.append(kwargs["frames"])
        if len(calls) == 2:
            raise InputError("chunk 1: something wrong")
        return real(*args, **kwargs)

    monkeypatch.setattr(stream, "retarget", fail_second)
    out = tmp_path / "out.bvh"
    out.write_text("old")
    seen = []
    office, drafting = manipret.bundled_scene("office"), manipret.bundled_scene("drafting")
    with pytest.raises(InputError, match="chunk 1: something wrong"):
        manipret.retarget_stream_to_bvh(clip, office, drafting, out, chunk_frames=24,
                                        overlap=8, on_part=lambda p, d: seen.append(d))  # fmt: skip
    assert calls == [(0, 24), (16, 40)] and [d["range"] for d in seen] == [[0, 16]]
    assert out.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["out.bvh"]


def test_bad_stream_arguments_are_refused_before_any_work(clip, tmp_path, monkeypatch):
    monkeypatch.setattr(stream, "retarget", None)  # any chunk solved would fail loudly
    office = manipret.bundled_scene("office")
    out = tmp_path / "out.bvh"
    with pytest.raises(InputError, match="chunk_frames 20 and chunk_overlap 8"):
        manipret.retarget_stream_to_bvh(clip, office, office, out, chunk_frames=20, overlap=8)
    with pytest.raises(InputError, match="overlap: expected an int of frames, got 2.5"):
        manipret.retarget_stream(clip, office, office, overlap=2.5)
    with pytest.raises(InputError, match="retarget: target: expected a Scene, got str"):
        manipret.retarget_stream(clip, office, "drafting")
    assert not out.exists() and not list(tmp_path.iterdir())


def test_the_command_streams_and_refuses_what_needs_the_whole_motion(clip, tmp_path, capsys):
    from manipret.cli import main

    src = tmp_path / "in.bvh"
    manipret.save_bvh(clip, src)
    args = ["retarget", str(src), "--source", "office", "--target", "drafting", "-o",
            str(tmp_path / "out.bvh"), "--quiet"]  # fmt: skip
    assert main([*args, "--chunk-frames", "24", "--glb", str(tmp_path / "x.glb")]) == 2
    assert "--glb and --render need the whole motion" in capsys.readouterr().err
    assert main([*args, "--chunk-frames", "20", "--chunk-overlap", "8"]) == 1
    assert "chunk_frames 20 and chunk_overlap 8" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.bvh"]
    code = main([*args, "--chunk-frames", "24", "--chunk-overlap", "8", "--report",
                 str(tmp_path / "r.json")])  # fmt: skip
    assert code in (0, 3), capsys.readouterr().err
    doc = json.loads((tmp_path / "r.json").read_text())
    assert doc["streamed"] and doc["frames"] == 40
    assert [p["range"] for p in doc["parts"]] == [[0, 16], [16, 40]]
    assert len(manipret.load_bvh(tmp_path / "out.bvh")) == 40


def test_streamed_and_batch_outputs_come_back_in_the_input_units(clip, tmp_path):
    """--bvh-scale: the output BVH is written in the input's units (centimetres here), by the
    streamed command and by manipret batch (which wrote metres / 100 / 100 before)."""
    from manipret.cli import main

    (tmp_path / "lib").mkdir()
    src = tmp_path / "lib" / "in.bvh"
    short = manipret.Motion(clip.skeleton, clip.rotations[:12], clip.root_positions[:12], clip.fps)
    manipret.save_bvh(short, src, scale=0.01)
    common = ["--source", "office", "--target", "drafting", "--bvh-scale", "0.01"]
    args = ["retarget", str(src), *common, "-o", str(tmp_path / "s.bvh"), "--quiet"]
    assert main([*args, "--chunk-frames", "40", "--chunk-overlap", "8"]) in (0, 3)
    files = ["--source", str(data_path("scenes", "office.json")), "--target",
             str(data_path("scenes", "drafting.json")), "--bvh-scale", "0.01"]  # fmt: skip
    batch_args = ["batch", str(tmp_path / "lib"), *files, "--out", str(tmp_path / "b")]
    assert main([*batch_args, "--workers", "0", "--quiet"]) in (0, 3)
    pelvis = short.skeleton.role("pelvis")
    for out in (tmp_path / "s.bvh", tmp_path / "b" / "in.bvh"):
        got = manipret.load_bvh(out, scale=0.01)
        assert np.array_equal(got.skeleton.offsets, short.skeleton.offsets)
        # The pelvis stays within a metre of where the input has it (the scenes are alike).
        move = np.linalg.norm(got.positions()[:, pelvis] - short.positions()[:, pelvis], axis=-1)
        assert move.max() < 1.0, (out, move.max())


HEAP_PROBE = """
import sys
import numpy as np
from manipret.batch.heap import release_free_memory

def rss():
    with open("/proc/self/status") as fh:
        return next(int(l.split()[1]) for l in fh if l.startswith("VmRSS:")) / 1024

big = np.ones(30 * 2**20 // 8)
del big  # a freed mapped block raises glibc's mmap threshold: 2 MiB arrays now come from the heap
keep, tmp = [], []
for _ in range(40):
    tmp.append(np.ones(2**20 // 4))  # 2 MiB
    keep.append(np.ones(12800))  # 100 kB above it, alive: the heap cannot shrink by itself
r0 = rss()
del tmp
r1 = rss()
ran = release_free_memory()
print(r0, r1, rss(), ran)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc_trim only")
def test_the_heap_freed_by_a_chunk_goes_back_to_the_system():
    """80 MiB of arrays freed below a live block stay resident (glibc keeps them in its heap:
    the per-part growth of a streamed run's resident set); release_free_memory hands them back.
    glibc's defaults: no MALLOC_* tuning (dask's nanny leaks MALLOC_TRIM_THRESHOLD_ into the
    environment of the process that starts a cluster, and it turns the dynamic threshold off)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_")}
    env["PYTHONPATH"] = os.pathsep.join(sys.path)
    out = subprocess.run([sys.executable, "-c", HEAP_PROBE], capture_output=True, text=True,
                         check=True, env=env).stdout.split()  # fmt: skip
    full, freed, released, ran = float(out[0]), float(out[1]), float(out[2]), out[3]
    assert ran == "True"
    assert freed > full - 10  # freed, yet still resident
    assert released < freed - 60  # handed back


def test_a_streamed_run_keeps_no_memory_per_part(clip, tmp_path, monkeypatch):
    """Five parts: the heap is handed back after each one, and the Python memory traced after
    each part (tracemalloc: objects and numpy arrays) does not grow with the parts done."""
    calls: list[int] = []
    real = stream.release_free_memory
    monkeypatch.setattr(stream, "release_free_memory", lambda: calls.append(1) or real())
    office, drafting = manipret.bundled_scene("office"), manipret.bundled_scene("drafting")
    traced: list[int] = []

    def seen(part, doc):
        gc.collect()
        traced.append(tracemalloc.get_traced_memory()[0])

    tracemalloc.start()
    try:
        docs = manipret.retarget_stream_to_bvh(clip, office, drafting, tmp_path / "o.bvh",
                                               chunk_frames=12, overlap=4, on_part=seen)  # fmt: skip
    finally:
        tracemalloc.stop()
    assert len(docs) == len(traced) == 5 and len(calls) == 10  # before and after each part
    growth = np.diff(traced[1:])  # the first part also warms caches (scene samples, models)
    assert growth.max() < 64 * 1024, traced
