"""manipret batch: a real LocalCluster of processes, a killed worker, a killed run, resuming.

The library is a few very short synthetic clips (8 frames) and one bad file, so that the
whole module runs in well under two minutes on 2 cores. Every cluster result is compared byte
for byte with a serial run (``workers=0``: the same task function in this process, no Dask),
and one serial output with a plain ``manipret.retarget`` call.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import manipret
import pytest
from manipret import batch
from manipret.batch.jobs import build_scene, jobs_from_manifest, scene_payload
from manipret.batch.state import JOURNAL, MANIFEST, BatchState
from manipret.cli import main
from manipret.scene.scene import data_path
from manipret.scene.workplace import workplace_of
from manipret.synth.poses import synthesize_clip

OFFICE = data_path("scenes", "office.json")
DRAFTING = data_path("scenes", "drafting.json")
CLIPS = {"c0": ["typing"], "c1": ["leaning_back"], "sub/c2": ["writing"], "c3": ["phone_call"]}
FRAMES = 8
LONG = 96  # frames of the clip whose worker is killed (at 32 the short clips, 8 frames, came to take as long: fixed costs dominate)
BAD = "bad"


def _write_clip(path: Path, kinds: list[str], seed: int) -> None:
    motion, _ = synthesize_clip(
        kinds, workplace_of(manipret.bundled_scene("office")), frames=FRAMES, seed=seed
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    manipret.save_bvh(motion, path)


@pytest.fixture(scope="module")
def library(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("library")
    for seed, (name, kinds) in enumerate(CLIPS.items()):
        _write_clip(d / f"{name}.bvh", kinds, seed)
    (d / f"{BAD}.bvh").write_text("HIERARCHY\nROOT Hips\n{\n")
    return d


@pytest.fixture(scope="module")
def serial(library, tmp_path_factory) -> batch.BatchResult:
    out = tmp_path_factory.mktemp("serial")
    return batch.run(library, out, source=OFFICE, target=DRAFTING, workers=0, progress=False)


def _outputs(out: Path) -> dict[str, bytes]:
    return {
        p.relative_to(out).as_posix(): p.read_bytes()
        for p in out.rglob("*")
        if p.suffix in (".bvh", ".json") and p.name not in (MANIFEST, "summary.json")
    }


def _assert_same_outputs(out: Path, serial: batch.BatchResult) -> None:
    got, want = _outputs(out), _outputs(serial.out)
    assert sorted(got) == sorted(want) and len(want) == 2 * len(CLIPS)
    for k in want:
        assert got[k] == want[k], f"{k} differs from the serial run"


def test_serial_run_outputs_report_and_failures(serial, library, tmp_path):
    assert sorted(serial.ran) == sorted([*CLIPS, BAD]) and serial.skipped == []
    assert serial.failed == [BAD]
    err = serial.records[BAD]["error"]
    assert err.startswith("BvhError") and str(library / "bad.bvh") in err
    for name in CLIPS:
        rec = serial.records[name]
        assert rec["status"] == "done" and rec["frames"] == FRAMES
        assert (serial.out / f"{name}.bvh").is_file() and (
            serial.out / f"{name}.report.json"
        ).is_file()
    # The batch gives exactly what one plain retarget call gives.
    motion = manipret.load_bvh(library / "sub/c2.bvh")
    res = manipret.retarget(
        motion, manipret.Scene.from_file(OFFICE), manipret.Scene.from_file(DRAFTING)
    )
    manipret.save_bvh(res.motion, tmp_path / "plain.bvh")
    assert (tmp_path / "plain.bvh").read_bytes() == (serial.out / "sub/c2.bvh").read_bytes()
    report = json.loads((serial.out / "sub/c2.report.json").read_text())
    assert report["goals"] == json.loads(json.dumps(res.report.to_dict()["goals"]))


def test_summary_aggregates_the_clip_reports(serial):
    s = json.loads((serial.out / "summary.json").read_text())
    assert s == json.loads(json.dumps(serial.summary))
    assert (s["clips"], s["done"], s["failed"]) == (len(CLIPS) + 1, len(CLIPS), 1)
    assert s["errors"][0]["clip"] == BAD
    reports = {n: json.loads((serial.out / f"{n}.report.json").read_text()) for n in CLIPS}
    goal_names = next(iter(reports.values()))["goals"].keys()
    assert set(s["goals"]) == set(goal_names)
    for g in goal_names:
        per = [r["goals"][g] for r in reports.values()]
        a = s["goals"][g]
        assert a["passed"] == sum(p["passed"] is True for p in per)
        assert a["failed"] == sum(p["passed"] is False for p in per)
        assert a["not_measured"] == sum(p["passed"] is None for p in per)
        vals = [p["value"] for p in per if p["passed"] is not None]
        if vals:
            assert a["max"] == pytest.approx(max(vals))
    failing = {n for n, r in reports.items() if not r["passed"]}
    assert {e["clip"] for e in s["goals_failed"]} == failing
    text = batch.table(s)
    assert all(g in text for g in goal_names) and "bad: BvhError" in text
    assert s["frames"] == FRAMES * len(CLIPS)


def _pids(client) -> dict[str, int]:
    return client.run(os.getpid)


@pytest.fixture(scope="module")
def long_job(tmp_path_factory) -> tuple[batch.ClipJob, dict[str, bytes]]:
    """A clip several times longer than the others (submitted first, so its task key is
    ``retarget-000000-…``): still running when a short clip's result comes, so killing its
    worker then surely kills a task mid-run. Returns the job and its serial outputs."""
    d = tmp_path_factory.mktemp("long")
    motion, _ = synthesize_clip(
        ["typing", "leaning_back"],
        workplace_of(manipret.bundled_scene("office")),
        frames=LONG,
        seed=7,
    )
    manipret.save_bvh(motion, d / "long.bvh")
    job = batch.ClipJob("long", d / "long.bvh", OFFICE, DRAFTING)
    ref = batch.run([job], d / "serial", workers=0, progress=False)
    assert not ref.failed
    return job, _outputs(ref.out)


def _cluster():
    from distributed import LocalCluster

    return LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                        dashboard_address="127.0.0.1:0", env=batch.runner.thread_env(1))  # fmt: skip


def _killer(client, killed: dict):
    """An on_result hook: at the first result, SIGKILL the worker running the long clip.
    Waits for both workers first, so that the long clip and a short one run side by side
    (a worker registering late would queue all clips on the other)."""
    client.wait_for_workers(2, timeout=120)
    pids = _pids(client)

    def kill_long(rec: dict) -> None:
        if killed:
            return
        for addr, keys in client.processing().items():
            if any(str(k).startswith("retarget-000000-") for k in keys) and addr in pids:
                os.kill(pids[addr], signal.SIGKILL)
                killed.update(addr=addr, pid=pids[addr], first=rec["name"])
                return

    return kill_long


def test_cluster_run_with_a_killed_worker_is_complete_and_identical(
    serial, library, long_job, tmp_path
):
    from distributed import Client
    from manipret.batch.task import build_counts

    job, long_ref = long_job
    jobs = [job, *batch.jobs_from_dir(library, OFFICE, DRAFTING)]
    killed: dict = {}
    with _cluster() as cluster, Client(cluster) as client:
        # run() joins the cluster by its address, as `manipret batch --scheduler` does.
        res = batch.run(jobs, tmp_path, scheduler=cluster.scheduler_address, window=16,
                        progress=False, on_result=_killer(client, killed))  # fmt: skip
        builds = client.run(build_counts)
    assert killed, "the long clip was not running when the first result came"
    assert sorted(res.ran) == sorted(["long", *CLIPS, BAD]) and res.failed == [BAD]
    # The long clip's task died with its worker and was run again by another worker process.
    assert not res.records["long"]["worker"].endswith(f":{killed['pid']}")
    got = _outputs(tmp_path)
    assert {k: got.pop(k) for k in list(long_ref)} == long_ref
    want = _outputs(serial.out)
    assert sorted(got) == sorted(want) and all(got[k] == want[k] for k in want)
    # Scenes, models and correspondences were built at most once per worker process (the
    # worker started in place of the killed one may have had nothing left to do).
    used = [counts for counts in builds.values() if counts]
    assert used and all(max(counts.values()) == 1 for counts in used)
    assert all(sum(k.startswith("scene:") for k in counts) == 2 for counts in used)


def test_a_clip_whose_worker_always_dies_is_reported_and_the_rest_go_on(
    serial, library, long_job, tmp_path
):
    import dask
    from distributed import Client

    job, long_ref = long_job
    short = [j for j in batch.jobs_from_dir(library, OFFICE, DRAFTING) if j.name in ("c0", "c1")]
    killed: dict = {}
    with (
        dask.config.set({"distributed.scheduler.allowed-failures": 0}),  # no second try
        _cluster() as cluster,
        Client(cluster) as client,
    ):
        res = batch.run(
            [job, *short],
            tmp_path,
            client=client,
            window=3,
            progress=False,
            on_result=_killer(client, killed),
        )
    assert killed
    # A short clip that the scheduler had already queued on the same worker dies with it
    # (timing-dependent); it is then reported like the long one. The others finish.
    assert "long" in res.failed and "KilledWorker" in res.records["long"]["error"]
    assert all("KilledWorker" in res.records[n]["error"] for n in res.failed)
    assert sorted(res.records) == ["c0", "c1", "long"] and len(res.failed) < 3
    assert res.summary["errors"] == [
        {"clip": n, "error": res.records[n]["error"]} for n in sorted(res.failed)
    ] or sorted(e["clip"] for e in res.summary["errors"]) == sorted(res.failed)
    done = sorted(set(res.records) - set(res.failed))
    again = batch.run([job, *short], tmp_path, workers=0, progress=False)  # the rerun redoes it
    assert sorted(again.ran) == sorted(res.failed) and not again.failed
    assert sorted(again.skipped) == done
    got = _outputs(tmp_path)
    assert all(got[k] == v for k, v in long_ref.items())
    for n in ("c0", "c1"):
        assert (tmp_path / f"{n}.bvh").read_bytes() == (serial.out / f"{n}.bvh").read_bytes()


def _journal_done(out: Path) -> int:
    try:
        lines = (out / JOURNAL).read_text().splitlines()
    except FileNotFoundError:
        return 0
    return sum('"status": "done"' in ln for ln in lines)


def test_rerun_after_killing_the_run_finishes_the_rest(serial, library, tmp_path):
    args = [sys.executable, "-m", "manipret", "batch", str(library), "--source", str(OFFICE),
            "--target", str(DRAFTING), "--out", str(tmp_path), "--workers", "2", "--quiet"]  # fmt: skip
    proc = subprocess.Popen(
        args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True
    )
    try:
        deadline = time.monotonic() + 240
        while _journal_done(tmp_path) < 1 and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the client, the cluster and its workers
        proc.wait()
    done_before = _journal_done(tmp_path)
    assert 1 <= done_before < len(CLIPS), "the run was not killed in the middle"
    r = subprocess.run(args, capture_output=True, text=True, timeout=600)
    assert r.returncode == 1, r.stderr  # the bad clip fails; everything else is done
    assert f"{done_before} already done" in r.stdout, r.stdout
    _assert_same_outputs(tmp_path, serial)
    again = batch.run(library, tmp_path, source=OFFICE, target=DRAFTING, workers=0, progress=False)
    assert sorted(again.skipped) == sorted(CLIPS) and again.ran == [BAD]


def test_rerun_redoes_what_changed_failed_or_was_damaged(serial, library, tmp_path):
    lib, out = tmp_path / "lib", tmp_path / "out"
    shutil.copytree(library, lib)
    shutil.copytree(serial.out, out)
    _write_clip(lib / "c0.bvh", ["typing"], seed=99)  # changed input
    _write_clip(lib / "bad.bvh", ["reading"], seed=5)  # fixed the bad file
    (out / "c1.bvh").write_bytes(b"damaged")  # a damaged output
    res = batch.run(lib, out, source=OFFICE, target=DRAFTING, workers=0, progress=False)
    assert sorted(res.ran) == ["bad", "c0", "c1"]
    assert sorted(res.skipped) == ["c3", "sub/c2"] and res.failed == []
    assert (out / "c1.bvh").read_bytes() == (serial.out / "c1.bvh").read_bytes()
    assert (out / "c0.bvh").read_bytes() != (serial.out / "c0.bvh").read_bytes()
    assert res.summary["run"]["skipped"] == 2 and res.summary["done"] == len(CLIPS) + 1
    # Other options change every clip's input hash.
    opts = manipret.RetargetOptions(smoothing=0.0)
    plan = batch.runner._plan(
        batch.jobs_from_dir(lib, OFFICE, DRAFTING),
        batch.runner._scenes(batch.jobs_from_dir(lib, OFFICE, DRAFTING), set()),
        (batch.jobs.model_payload("classifier", None), batch.jobs.model_payload("generator", None)),
        batch.jobs.options_dict(opts),
        BatchState(out),
    )
    assert len(plan.specs) == len(CLIPS) + 1 and not plan.skipped


def test_manifest_pairs_each_clip_with_its_scenes(serial, library, tmp_path):
    m = tmp_path / "clips.json"
    m.write_text(json.dumps({"clips": [
        {"bvh": str(library / "c1.bvh"), "name": "to_drafting", "target": str(DRAFTING)},
        {"bvh": str(library / "c1.bvh"), "name": "to_office", "target": str(OFFICE)},
        {"bvh": str(library / "c3.bvh"), "name": "nowhere", "target": "missing.json"},
    ]}))  # fmt: skip
    res = batch.run(m, tmp_path / "out", source=OFFICE, workers=0, progress=False)
    assert res.failed == ["nowhere"]
    assert "missing.json" in res.records["nowhere"]["error"]
    assert (tmp_path / "out/to_drafting.bvh").read_bytes() == (serial.out / "c1.bvh").read_bytes()
    assert (tmp_path / "out/to_office.bvh").read_bytes() != (serial.out / "c1.bvh").read_bytes()
    assert res.records["to_office"]["input_hash"] != res.records["to_drafting"]["input_hash"]


def test_bad_arguments_name_the_file_entry_and_field(tmp_path, library):
    m = tmp_path / "m.json"
    m.write_text(
        json.dumps(
            {"clips": [{"bvh": "a.bvh", "source": "s.json", "target": "t.json"}, {"bvh": 3}]}
        )
    )
    with pytest.raises(manipret.InputError, match=r"m.json'?: clips\[1\]: field 'bvh'"):
        jobs_from_manifest(m)
    m.write_text(json.dumps({"clips": [{"bvh": "a.bvh", "sorce": "s.json"}]}))
    with pytest.raises(manipret.InputError, match=r"clips\[0\]: unknown keys \['sorce'\]"):
        jobs_from_manifest(m)
    m.write_text(
        json.dumps({"clips": [{"bvh": "a.bvh", "source": "s", "target": "t", "name": "../x"}]})
    )
    with pytest.raises(manipret.InputError, match="relative path inside OUT_DIR"):
        jobs_from_manifest(m)
    with pytest.raises(manipret.InputError, match="--source and --target are required"):
        batch.run(library, tmp_path / "o", workers=0)
    (tmp_path / "empty").mkdir()
    with pytest.raises(manipret.InputError, match="no .bvh files"):
        batch.run(tmp_path / "empty", tmp_path / "o", source=OFFICE, target=DRAFTING, workers=0)
    with pytest.raises(manipret.SceneError, match="nope.json"):
        batch.run(
            library, tmp_path / "o", source=tmp_path / "nope.json", target=DRAFTING, workers=0
        )
    assert (
        main(
            [
                "batch",
                str(library),
                "--out",
                str(tmp_path / "o"),
                "--source",
                str(tmp_path / "nope.json"),
                "--target",
                str(DRAFTING),
            ]
        )
        == 1
    )
    r = subprocess.run(
        [sys.executable, "-m", "manipret", "batch", "--help"], capture_output=True, text=True
    )
    assert r.returncode == 0 and "--scheduler" in r.stdout


def test_journal_survives_a_torn_line_and_folds_into_the_manifest(tmp_path):
    ok = {
        "name": "a",
        "status": "failed",
        "input_hash": "h",
        "error": "x",
        "frames": None,
        "seconds": 0.1,
        "worker": "w",
    }
    with BatchState(tmp_path) as st:
        st.record(ok)
    assert (tmp_path / MANIFEST).is_file() and not (tmp_path / JOURNAL).exists()
    st = BatchState(tmp_path)
    st.record(dict(ok, name="b"))
    st._journal.write('{"name": "c", "sta')  # the client killed mid-line
    st._journal.flush()
    st._journal.close()
    st._lock.close()
    again = BatchState(tmp_path)
    assert sorted(again.records) == ["a", "b"]
    with pytest.raises(manipret.InputError, match="another manipret batch is writing into it"):
        BatchState(tmp_path)
    again.close()
    assert sorted(json.loads((tmp_path / MANIFEST).read_text())["clips"]) == ["a", "b"]


def test_scene_payload_rebuilds_the_same_scene_and_hashes_its_content():
    office = manipret.Scene.from_file(OFFICE)
    p = scene_payload(office)
    again = build_scene(p)
    assert [q.name for q in again.parts] == [q.name for q in office.parts]
    for a, b in zip(again.parts, office.parts, strict=True):
        assert (
            a.vertices.tobytes() == b.vertices.tobytes() and a.faces.tobytes() == b.faces.tobytes()
        )
        assert a.role == b.role
    assert scene_payload(again).key == p.key
    parts = list(office.parts[:-1])
    parts[0] = manipret.Part(
        parts[0].name, parts[0].role, parts[0].vertices * 1.001, parts[0].faces
    )
    moved = manipret.Scene(parts, floor=office.floor, name=office.name)
    assert scene_payload(moved).key != p.key


def test_summary_is_generic_over_the_goals():
    recs = [
        {"name": "a", "status": "done", "frames": 3, "summary": {"x": 1.0, "k": "s"}, "goals": {"new_goal": {"value": 2.0, "limit": 1.0, "unit": "m", "passed": False}}},
        {"name": "b", "status": "done", "frames": 2, "summary": {"x": 3.0}, "goals": {"new_goal": {"value": 0.5, "limit": 1.0, "unit": "m", "passed": True}}},
        {"name": "c", "status": "failed", "error": "boom"},
    ]  # fmt: skip
    s = batch.summarize(recs)
    g = s["goals"]["new_goal"]
    assert (g["passed"], g["failed"], g["measured"], g["max"], g["median"]) == (1, 1, 2, 2.0, 1.25)
    assert s["metrics"]["x"] == {"clips": 2, "median": 2.0, "mean": 2.0, "max": 3.0}
    assert s["goals_failed"] == [{"clip": "a", "goals": ["new_goal"]}]
    assert s["errors"] == [{"clip": "c", "error": "boom"}] and s["frames"] == 5


def test_outputs_do_not_depend_on_the_process_hash_seed(long_job, tmp_path):
    """Workers are other processes with other string hash seeds: a clip must come out the same
    in all of them (set iteration order once made the soft push-out targets differ)."""
    job, long_ref = long_job
    for seed in ("0", "2"):
        out = tmp_path / seed
        args = [sys.executable, "-m", "manipret", "batch", str(job.bvh.parent), "--source", str(OFFICE),
                "--target", str(DRAFTING), "--out", str(out), "--workers", "0", "--quiet"]  # fmt: skip
        r = subprocess.run(
            args,
            env=dict(os.environ, PYTHONHASHSEED=seed),
            capture_output=True,
            text=True,
            timeout=600,
        )
        assert r.returncode == 0, r.stderr
        assert (out / "long.bvh").read_bytes() == long_ref["long.bvh"], f"PYTHONHASHSEED={seed}"
