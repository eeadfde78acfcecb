"""Long clips as overlapping chunks (manipret.batch.chunks): ranges, blend, store, and the whole
path — serial, on a real LocalCluster with a worker killed mid-chunk, and resumed after the run
itself was stopped.

The long clip is synthetic (typing, leaning back, writing, a phone call; 200 frames at 30 fps,
office → drafting stool), cut into 3 chunks of 87 frames (``chunk_frames=90``, the default
overlap of one second = 30 frames), with the default options. Its reference is the same clip
retargeted as one task. A chunk is retarget's ``frames=(start, end)`` of the whole clip: its
targets and references are the whole clip's (tests/retargeting/test_frames.py), so with the
per-frame solver the chunked output is the unchunked one; the whole-motion solve sees only
its chunk and its windows start elsewhere, so there the chunked output is held to the
unchunked run's quality and seams, not to its poses (README, *Batches*).
"""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from pathlib import Path

import manipret
import numpy as np
import pytest
from manipret import batch
from manipret.batch import chunks as ch
from manipret.batch import runner
from manipret.batch.state import MANIFEST
from manipret.body.rotations import quat_from_axis_angle
from manipret.errors import InputError
from manipret.scene.scene import data_path
from manipret.scene.workplace import workplace_of
from manipret.synth.poses import synthesize_clip

OFFICE = data_path("scenes", "office.json")
DRAFTING = data_path("scenes", "drafting.json")
FRAMES, CHUNK = 200, 90
RANGES = [[0, 87], [56, 143], [113, 200]]
OPTIONS = manipret.RetargetOptions()
PER_FRAME = manipret.RetargetOptions(solver="per-frame")


def quat_angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle (rad) between unit quaternions (xyzw), either sign."""
    d = np.abs(np.sum(np.asarray(a, np.float64) * np.asarray(b, np.float64), axis=-1))
    return 2.0 * np.arccos(np.clip(d, 0.0, 1.0))


# ----------------------------------------------------------------------------- pure parts


@pytest.mark.parametrize("overlap", [4, 7, 30, 120])
def test_chunk_ranges_cover_the_clip_with_overlaps_that_never_meet(overlap):
    for chunk in (3 * overlap, 3 * overlap + 5, 10 * overlap):
        assert ch.chunk_ranges(chunk, chunk, overlap) == [(0, chunk)]
        for frames in range(chunk + 1, 7 * chunk, max(1, chunk // 7)):
            r = ch.chunk_ranges(frames, chunk, overlap)
            lengths = {e - s for s, e in r}
            assert r[0][0] == 0 and r[-1][1] == frames and len(lengths) == 1
            assert max(lengths) <= chunk
            assert all(e0 - s1 >= overlap for (_, e0), (s1, _) in zip(r, r[1:], strict=False))
            assert all(e0 <= s2 for (_, e0), (s2, _) in zip(r, r[2:], strict=False))
            # The fewest chunks: one fewer could not cover the clip with these overlaps.
            n = len(r)
            assert n == 1 or (n - 1) * chunk - (n - 2) * overlap < frames
    assert ch.chunk_ranges(FRAMES, CHUNK, 30) == [tuple(x) for x in RANGES]


def test_chunk_ranges_refuse_overlaps_that_could_meet():
    with pytest.raises(InputError, match="chunk_frames 89 and chunk_overlap 30"):
        ch.chunk_ranges(1000, 89, 30)
    with pytest.raises(InputError, match="at least 4 frames"):
        ch.chunk_ranges(1000, 90, 3)


def test_a_chunks_lead_is_the_previous_chunks_first_half_of_their_overlap(tmp_path):
    ranges = [tuple(r) for r in RANGES]
    rot = np.arange(87 * 2 * 4, dtype=np.float32).reshape(87, 2, 4)
    root = np.arange(87 * 3, dtype=np.float32).reshape(87, 3)
    l_rot, l_root = ch.lead_of(ranges, 1, (rot, root))  # overlap 56-87: frames 56-70
    assert (l_rot == rot[56:71]).all() and (l_root == root[56:71]).all()
    l_rot, _ = ch.lead_of(ranges, 2, (rot, root))  # chunk 1 starts at 56, overlap 113-143
    assert (l_rot == rot[57:72]).all()
    # A long clip runs its chunks in order, each once the one before it is in.
    spec = {"chunks": RANGES, "input_hash": "ab" * 32, "name": "x"}
    clip = ch.LongClip.start(0, spec, None, None, tmp_path)
    assert clip.next_chunk() == 0 and clip.lead(0) is None
    done = {"status": "done", "range": RANGES[0], "worker": "w", "seconds": 0.0,
            "contacts": [], "rotations": rot, "root_positions": root,
            "labels": np.zeros(87, bool), "scores": np.zeros(87, np.float32)}  # fmt: skip
    assert not clip.arrived(dict(done, chunk=0))
    assert clip.next_chunk() == 1 and (clip.lead(1)[1] == root[56:71]).all()
    assert clip.arrived({"status": "failed", "chunk": 1, "error": "boom"})  # no more chunks
    assert clip.next_chunk() is None and "chunk 1 (frames 56-143): boom" in clip.error


def test_a_chunk_held_to_its_lead_continues_the_chunk_before_it(tmp_path):
    """retarget's ``lead``: the chunk's first frames stay within 3 mm of the given poses (the
    long clip as the batch reads it, from its BVH file); the same chunk without it settles
    elsewhere there."""
    motion, _ = synthesize_clip(["typing", "leaning_back", "writing", "phone_call"],
                                workplace_of(manipret.bundled_scene("office")), frames=FRAMES,
                                seed=3)  # fmt: skip
    manipret.save_bvh(motion, tmp_path / "long.bvh")
    motion = manipret.load_bvh(tmp_path / "long.bvh")
    src, tgt = manipret.Scene.from_file(OFFICE), manipret.Scene.from_file(DRAFTING)
    first = manipret.retarget(motion, src, tgt, options=OPTIONS, frames=(0, 87))
    ranges = [tuple(r) for r in RANGES]
    lead = ch.lead_of(ranges, 1, (first.motion.rotations, first.motion.root_positions))
    sk = motion.skeleton
    want = sk.forward(*lead)
    off = {}
    for name, given in (("held", lead), ("free", None)):
        got = manipret.retarget(motion, src, tgt, options=OPTIONS, frames=(56, 143), lead=given)
        pos = sk.forward(got.motion.rotations[:15], got.motion.root_positions[:15])
        off[name] = np.linalg.norm(pos - want, axis=-1).max()
    assert off["held"] < 0.003 and off["free"] > 0.05, off
    with pytest.raises(InputError, match="lead"):
        manipret.retarget(motion, src, tgt, options=OPTIONS, frames=(56, 143),
                          lead=(lead[0][:, :3], lead[1]))  # fmt: skip


def test_blend_weights_fade_over_the_middle_half():
    w = ch.blend_weights(100, 140)  # 40 frames: 10 | 20 | 10
    assert (w[:10] == 0).all() and (w[30:] == 1).all()
    assert (np.diff(w) >= 0).all() and 0 < w[10] < w[29] < 1
    assert np.allclose(w + w[::-1], 1.0)


def test_stitch_of_equal_chunks_is_the_motion_and_of_different_ones_a_smooth_fade():
    rng = np.random.default_rng(0)
    frames, j = 200, 5
    axis = rng.normal(size=(frames, j, 3))
    rot = quat_from_axis_angle(axis / np.linalg.norm(axis, axis=-1, keepdims=True),
                               rng.uniform(0, np.pi, (frames, j))).astype(np.float32)  # fmt: skip
    root = rng.normal(size=(frames, 3)).astype(np.float32)
    ranges = [tuple(r) for r in RANGES]
    got_rot, got_root = ch.stitch(
        ranges, [rot[s:e] for s, e in ranges], [root[s:e] for s, e in ranges]
    )
    assert np.abs(got_root - root).max() < 1e-6
    assert quat_angle_between(got_rot, rot).max() < 1e-3  # float32 slerp of equal quaternions
    # Chunk k holds a constant pose k: the output goes from one to the next in the middle
    # half of each overlap, with no step larger than the smoothstep's steepest (1.5 / span).
    poses = quat_from_axis_angle(np.array([0.0, 1.0, 0.0]), np.array([0.0, 1.0, 2.5]))
    parts = [np.broadcast_to(poses[k], (e - s, j, 4)).astype(np.float32)
             for k, (s, e) in enumerate(ranges)]  # fmt: skip
    roots = [np.full((e - s, 3), float(k), dtype=np.float32) for k, (s, e) in enumerate(ranges)]
    out_rot, out_root = ch.stitch(ranges, parts, roots)
    own = ch.owners(ranges)
    assert (own[:71] == 0).all() and (own[71:128] == 1).all() and (own[128:] == 2).all()
    angle = quat_angle_between(out_rot[:, 0], np.broadcast_to(poses[0], (frames, 4)))
    assert angle[:63].max() < 1e-3 and abs(angle[86] - 1.0) < 1e-3
    span = 30 - 2 * (30 // 4) + 1  # the second overlap's fade (frames 113-143)
    steps = quat_angle_between(out_rot[1:, 0], out_rot[:-1, 0])
    assert steps.max() <= 1.5 * 1.5 / span + 1e-3  # the largest jump is 1.5 rad (pose 1 → 2)
    assert np.abs(np.diff(out_root[:, 0])).max() <= 1.5 / span + 1e-6
    assert out_root[0, 0] == 0 and out_root[-1, 0] == 2


def test_bvh_frames_reads_the_header_and_the_store_round_trips(tmp_path):
    motion, _ = synthesize_clip(["typing"], workplace_of(manipret.bundled_scene("office")),
                                frames=12, fps=24.0, seed=1)  # fmt: skip
    manipret.save_bvh(motion, tmp_path / "a.bvh")
    frames, dt = ch.bvh_frames(tmp_path / "a.bvh")
    assert frames == 12 and abs(dt - 1 / 24) < 1e-6
    (tmp_path / "b.bvh").write_text("HIERARCHY\nROOT Hips\n{\n")
    assert ch.bvh_frames(tmp_path / "b.bvh") is None
    store = ch.ChunkStore(tmp_path / "out", "ab" * 32)
    res = {"range": [10, 14], "worker": "w:1", "seconds": 0.5,
           "contacts": [{"frame": 1, "joint": "left_hand", "error": float("nan")}],
           "rotations": np.zeros((4, 3, 4), np.float32), "root_positions": np.ones((4, 3), np.float32),
           "labels": np.array([0, 1, 1, 0], bool), "scores": np.arange(4, dtype=np.float32)}  # fmt: skip
    store.save(2, res)
    got = store.load(2, (10, 14))
    assert got is not None and got["chunk"] == 2 and got["worker"] == "w:1"
    assert (
        got["labels"].tolist() == [False, True, True, False] and got["root_positions"].sum() == 12
    )
    assert np.isnan(got["contacts"][0]["error"])
    assert store.load(2, (10, 15)) is None and store.load(3, (10, 14)) is None
    store.path(3).write_bytes(b"torn")
    assert store.load(3, (10, 14)) is None
    store.clear()
    assert not (tmp_path / "out" / ch.CHUNKS_DIR).exists()


# ----------------------------------------------------------------------------- whole path


def _whole_and_chunked(d: Path, options) -> dict:
    motion, _ = synthesize_clip(
        ["typing", "leaning_back", "writing", "phone_call"],
        workplace_of(manipret.bundled_scene("office")),
        frames=FRAMES,
        seed=3,
    )
    (d / "lib").mkdir()
    manipret.save_bvh(motion, d / "lib" / "long.bvh")
    job = batch.ClipJob("long", d / "lib" / "long.bvh", OFFICE, DRAFTING)
    common = dict(workers=0, progress=False, options=options)
    whole = batch.run([job], d / "whole", chunk_frames=None, **common)
    chunked = batch.run([job], d / "chunked", chunk_frames=CHUNK, **common)
    assert not whole.failed and not chunked.failed, (whole.records, chunked.records)
    return {"job": job, "dir": d, "whole": whole, "chunked": chunked,
            "bvh": (d / "chunked" / "long.bvh").read_bytes()}  # fmt: skip


@pytest.fixture(scope="module")
def long_clip(tmp_path_factory) -> dict:
    """The long clip, its unchunked and its chunked serial batch outputs (default options)."""
    return _whole_and_chunked(tmp_path_factory.mktemp("chunks"), OPTIONS)


def _positions(path: Path) -> np.ndarray:
    return manipret.load_bvh(path).positions().astype(np.float64)


def _steps(p: np.ndarray) -> np.ndarray:
    """(F - 1,) largest joint step between consecutive frames, m."""
    return np.linalg.norm(np.diff(p, axis=0), axis=-1).max(axis=1)


def _jerk(p: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(p, n=3, axis=0) * 30.0**3, axis=-1).mean())


def test_long_clip_through_chunks_with_the_per_frame_solver_is_the_unchunked_result(
    tmp_path,
):
    """Per-frame solves see only their frame's targets and references, which a chunk gets
    exactly: the chunked output is the unchunked one, but for frames whose push-out batch
    differs (the refinement solves the frames of equal targets together, and a push round
    frees the same limbs for the whole batch): measured median and 95th percentile frame 0
    and 0.3 µm, 8 of 200 frames more than 1 mm off, the worst 12.8 cm (before chunks were
    planned as parts of the whole: median 8.6 mm, 95 % 9.8 cm, the worst 21 cm)."""
    got = _whole_and_chunked(tmp_path, PER_FRAME)
    a = _positions(got["whole"].out / "long.bvh")
    b = _positions(got["chunked"].out / "long.bvh")
    diff = np.linalg.norm(a - b, axis=-1).max(axis=1)
    assert np.median(diff) < 1e-4 and np.percentile(diff, 95) < 1e-3
    assert (diff > 1e-3).sum() <= 0.05 * FRAMES and diff.max() < 0.2


def test_long_clip_through_chunks_keeps_the_quality_of_the_unchunked_run(long_clip):
    """The chunks' whole-motion solves differ (not the same poses), but the stitch holds the
    contacts both chunks keep through each crossfade (manipret.batch.seams): before it, the
    crossfade of the second overlap took a typing hand 9.1 mm off the desk (each chunk alone
    0.08 mm there) and a forearm 4 mm into it on 3 % of the frames (a strict xfail)."""
    whole, chunked = long_clip["whole"], long_clip["chunked"]
    rec = chunked.records["long"]
    assert rec["chunks"] == RANGES and rec["frames"] == FRAMES and rec["chunks_resumed"] == 0
    assert "chunks" not in whole.records["long"]
    assert rec["input_hash"] != whole.records["long"]["input_hash"]
    assert not (chunked.out / ch.CHUNKS_DIR).exists()  # dropped once the clip is recorded
    a, b = _positions(whole.out / "long.bvh"), _positions(chunked.out / "long.bvh")
    assert a.shape == b.shape == (FRAMES, a.shape[1], 3)
    # Jerk within 25 % of the unchunked run's.
    assert _jerk(b) <= 1.25 * _jerk(a)
    ra = json.loads((whole.out / "long.report.json").read_text())
    rb = json.loads((chunked.out / "long.report.json").read_text())
    assert rb["summary"]["n_frames"] == FRAMES and len(rb["labels"]["per_frame"]) == FRAMES
    assert rb["labels"]["per_frame"] == ra["labels"]["per_frame"]
    assert rec["goals"] == json.loads(json.dumps(rb["goals"]))
    # Quality: every goal the unchunked run meets, the chunked one meets; penetration as deep
    # and on as many frames within 1 cm and 10 % of the frames.
    met = {k for k, g in ra["goals"].items() if g["passed"]}
    assert met <= {k for k, g in rb["goals"].items() if g["passed"]}, (ra["goals"], rb["goals"])
    sa, sb = ra["summary"], rb["summary"]
    assert sb["penetration_max_depth"] <= sa["penetration_max_depth"] + 0.01
    assert sb["crossing_frames"] <= sa["crossing_frames"] + 0.1 * FRAMES


def test_long_clip_through_chunks_keeps_the_seams_of_the_unchunked_run(long_clip):
    """Seams: in every overlap the largest per-frame step of any joint is within 1 cm of the
    unchunked run's over the same frames."""
    a = _positions(long_clip["whole"].out / "long.bvh")
    b = _positions(long_clip["chunked"].out / "long.bvh")
    step_a, step_b = _steps(a), _steps(b)
    for (s, _), (_, e) in zip(RANGES[1:], RANGES[:-1], strict=True):
        assert step_b[s - 1 : e].max() <= step_a[s - 1 : e].max() + 0.01, (s, e)


def test_a_clip_within_the_chunk_length_is_one_task_as_before(long_clip, tmp_path):
    """Chunking on (its default length) changes nothing for a clip that is not longer."""
    res = batch.run([long_clip["job"]], tmp_path, workers=0, progress=False, options=OPTIONS,
                    chunk_frames=FRAMES)  # fmt: skip
    assert (tmp_path / "long.bvh").read_bytes() == (
        long_clip["whole"].out / "long.bvh"
    ).read_bytes()
    assert res.records["long"]["input_hash"] == long_clip["whole"].records["long"]["input_hash"]


def test_a_run_stopped_mid_clip_is_resumed_from_its_finished_chunks(
    long_clip, tmp_path, monkeypatch
):
    calls: list[int] = []
    real = runner.retarget_chunk

    def stop_at_the_second(spec, k, *args):
        calls.append(k)
        if len(calls) == 2:
            raise KeyboardInterrupt  # the user stops the run during the second chunk
        return real(spec, k, *args)

    monkeypatch.setattr(runner, "retarget_chunk", stop_at_the_second)
    kw = dict(workers=0, progress=False, options=OPTIONS, chunk_frames=CHUNK)
    with pytest.raises(KeyboardInterrupt):
        batch.run([long_clip["job"]], tmp_path, **kw)
    assert not (tmp_path / "long.bvh").exists()
    kept = sorted((tmp_path / ch.CHUNKS_DIR).rglob("*.npz"))
    assert [p.name for p in kept] == ["0000.npz"]
    monkeypatch.setattr(runner, "retarget_chunk", real)
    calls.clear()
    res = batch.run([long_clip["job"]], tmp_path, **kw)
    assert res.records["long"]["chunks_resumed"] == 1 and not res.failed
    assert (tmp_path / "long.bvh").read_bytes() == long_clip["bvh"]
    assert json.loads((tmp_path / MANIFEST).read_text())["clips"]["long"]["status"] == "done"
    again = batch.run([long_clip["job"]], tmp_path, **kw)
    assert again.skipped == ["long"] and again.ran == []


def _kill_a_chunk_when_one_is_done(client, out: Path, killed: dict, stop: threading.Event):
    """Watch OUT_DIR for the first finished chunk, then SIGKILL a worker running another."""
    pids = client.run(os.getpid)
    while not stop.is_set() and not killed:
        done = sorted((out / ch.CHUNKS_DIR).rglob("*.npz"))
        if done:
            for addr, keys in client.processing().items():
                running = [int(str(k).split("-")[2]) for k in keys if str(k).startswith("chunk-")]
                if running and addr in pids:
                    os.kill(pids[addr], signal.SIGKILL)
                    meta = ch.ChunkStore(out, "x")  # only for its loader
                    meta.dir = done[0].parent
                    first = int(done[0].stem)
                    got = meta.load(first, tuple(RANGES[first]))
                    killed.update(pid=pids[addr], running=running, first=first,
                                  first_worker=got and got["worker"])  # fmt: skip
                    return
        time.sleep(0.02)


def test_cluster_run_with_a_worker_killed_mid_chunk_is_complete_and_identical(long_clip, tmp_path):
    from distributed import Client, LocalCluster
    from manipret.batch.task import build_counts

    killed: dict = {}
    stop = threading.Event()
    with (
        LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                     dashboard_address="127.0.0.1:0", env=runner.thread_env(1)) as cluster,
        Client(cluster) as client,
    ):  # fmt: skip
        watcher = threading.Thread(
            target=_kill_a_chunk_when_one_is_done, args=(client, tmp_path, killed, stop)
        )
        watcher.start()
        try:
            res = batch.run([long_clip["job"]], tmp_path, client=client, progress=False,
                            options=OPTIONS, chunk_frames=CHUNK)  # fmt: skip
        finally:
            stop.set()
            watcher.join()
        builds = client.run(build_counts)
        pids = client.run(os.getpid)
    assert killed, "no chunk was running when the first one finished"
    rec = res.records["long"]
    assert not res.failed and rec["chunks"] == RANGES
    assert (tmp_path / "long.bvh").read_bytes() == long_clip["bvh"]
    # The killed worker lost only the chunk it was running (run again by another worker); the
    # chunk finished before (by whichever worker, maybe the killed one) is not run again.
    workers = rec["chunk_workers"]
    assert all(not workers[k].endswith(f":{killed['pid']}") for k in killed["running"])
    assert workers[killed["first"]] == killed["first_worker"] and killed["first_worker"]
    # Scenes, models and the correspondence: built once per worker process, however many
    # tasks it ran (3 chunks and the stitch on 2 live workers: one ran at least two chunks).
    busiest = max(set(workers), key=workers.count)
    assert workers.count(busiest) >= 2
    addr = next(a for a, p in pids.items() if busiest.endswith(f":{p}"))
    counts = builds[addr]
    assert counts and all(v == 1 for v in counts.values()), counts
    assert sum(k.startswith("scene:") for k in counts) == 2
    assert sum(k.startswith("model:") for k in counts) == 2


def test_the_command_takes_the_chunk_options_and_names_bad_ones(long_clip, tmp_path, capsys):
    from manipret.cli import main

    args = ["batch", str(long_clip["job"].bvh.parent), "--source", str(OFFICE), "--target",
            str(DRAFTING), "--out", str(tmp_path), "--workers", "0", "--quiet"]  # fmt: skip
    assert main([*args, "--chunk-frames", "60"]) == 1  # 60 < 3 × the 30-frame overlap
    assert "chunk_frames 60 and chunk_overlap 30" in capsys.readouterr().err
    assert main([*args, "--chunk-frames", "60", "--chunk-overlap", "3"]) == 1
    assert "at least 4 frames" in capsys.readouterr().err
    models = (batch.jobs.model_payload("classifier", None),
              batch.jobs.model_payload("generator", None))  # fmt: skip
    scenes = runner._scenes([long_clip["job"]], set())
    with batch.state.BatchState(tmp_path) as state:
        plan = runner._plan([long_clip["job"]], scenes, models, batch.jobs.options_dict(OPTIONS),
                            state, (60, 20))  # fmt: skip
    spec = plan.specs[0][0]
    assert spec["chunks"] == [[0, 56], [36, 92], [72, 128], [108, 164], [144, 200]]
    assert spec["frames"] == FRAMES


def test_a_streamed_clip_is_the_batch_chunked_clip(long_clip, tmp_path):
    """manipret.retarget_stream_to_bvh with the batch's chunks writes the batch's stitched
    output byte for byte (the same chunk results, the same blend and seam hold, in order), and
    its parts cover the clip in order."""
    motion = manipret.load_bvh(long_clip["job"].bvh)
    seen: list[tuple[int, int, int]] = []
    labels: list[int] = []
    out = tmp_path / "streamed.bvh"
    parts = manipret.retarget_stream_to_bvh(
        motion, manipret.Scene.from_file(OFFICE), manipret.Scene.from_file(DRAFTING), out,
        chunk_frames=CHUNK, options=OPTIONS,
        on_part=lambda p, doc: (seen.append((p.start, p.end, len(p.labels))),
                                labels.extend(p.labels.astype(int).tolist())),
    )  # fmt: skip
    assert out.read_bytes() == long_clip["bvh"]
    assert [p["range"] for p in parts] == [[0, 56], [56, 113], [113, 200]]
    assert [p["chunk"] for p in parts] == RANGES
    assert seen == [(0, 56, 56), (56, 113, 57), (113, 200, 87)]
    rb = json.loads((long_clip["chunked"].out / "long.report.json").read_text())
    assert labels == rb["labels"]["per_frame"]
