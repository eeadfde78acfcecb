"""Retarget many clips on ``dask.distributed``, resumably: :func:`run`.

One task per clip, or per chunk of a clip longer than ``chunk_frames`` (the chunks of a clip
run one after the other, each held to the one before it, and are stitched back into one clip
by one more task; see :mod:`manipret.batch.chunks`). With no scheduler :func:`run` starts a
local cluster of worker processes (each pinned to ``threads_per_worker`` threads, for the Rust
core's pool and BLAS alike); with ``scheduler="tcp://host:port"`` it joins an existing
cluster, and with ``client=`` it uses a :class:`distributed.Client` the caller made.
``workers=0`` runs every clip in this process, one after the other, through the same task
function (no Dask).

Tasks are submitted in a bounded window (a few per worker thread), so that a library of tens of
thousands of clips never sits in the scheduler's memory at once. Each result is written to
OUT_DIR (outputs atomically, then its record; :mod:`manipret.batch.state`) as it arrives, so an
interrupted batch loses only the clips in flight; a rerun skips what is done. A worker that dies
mid-task loses that task only (a chunk, for a long clip: the chunks already finished are kept
in OUT_DIR): the scheduler runs it again on another worker (up to Dask's
``distributed.scheduler.allowed-failures`` times, then the clip is reported as failed).
"""

from __future__ import annotations

import json
import logging
import os
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from manipret.batch.chunks import (
    DEFAULT_CHUNK_FRAMES,
    LongClip,
    bvh_frames,
    chunk_ranges,
    default_overlap,
)
from manipret.batch.jobs import (
    ClipJob,
    ModelPayload,
    ScenePayload,
    file_sha256,
    input_hash,
    jobs_from_dir,
    jobs_from_manifest,
    model_payload,
    options_dict,
    scene_payload,
)
from manipret.batch.state import SUMMARY, BatchState
from manipret.batch.summary import summarize
from manipret.batch.task import retarget_chunk, retarget_clip, stitch_clip
from manipret.errors import InputError, ManipretError
from manipret.io.atomic import atomic_write

__all__ = ["run", "BatchResult", "thread_env"]

Handler = Callable[[dict[str, Any]], None]


@dataclass
class BatchResult:
    """What :func:`run` returns.

    out : OUT_DIR. records : ``{clip name: record}`` of this batch's clips (see
    :mod:`manipret.batch.state`). ran / skipped : names retargeted in this run / already done.
    summary : the aggregated report (:func:`manipret.batch.summary.summarize`), also in
    ``OUT_DIR/summary.json``. seconds : wall time of this run. dashboard : the Dask
    dashboard's address, when one was up.
    """

    out: Path
    records: dict[str, dict[str, Any]]
    ran: list[str]
    skipped: list[str]
    summary: dict[str, Any]
    seconds: float
    dashboard: str | None = None
    workers: int = 0

    @property
    def failed(self) -> list[str]:
        """Names of the clips that failed (their errors are in ``records``)."""
        return [n for n, r in self.records.items() if r.get("status") != "done"]


def thread_env(threads: int) -> dict[str, str]:
    """Environment that pins a worker process to ``threads`` threads (Rust core and BLAS)."""
    t = str(threads)
    return {
        "RAYON_NUM_THREADS": t,
        "OMP_NUM_THREADS": t,
        "MKL_NUM_THREADS": t,
        "OPENBLAS_NUM_THREADS": t,
    }


class _Bar:
    """A one-line progress bar on stderr (only when stderr is a terminal)."""

    def __init__(self, total: int, enabled: bool) -> None:
        self.total, self.enabled = total, enabled and sys.stderr.isatty()
        self.done = self.failed = 0
        self.t0 = time.perf_counter()

    def __call__(self, rec: dict[str, Any]) -> None:
        self.done += 1
        self.failed += rec.get("status") != "done"
        if not self.enabled:
            return
        n = max(1, self.total)
        fill = int(25 * self.done / n)
        el = time.perf_counter() - self.t0
        sys.stderr.write(
            f"\rbatch [{'#' * fill}{'-' * (25 - fill)}] {self.done}/{self.total}"
            f" ({self.failed} failed) {self.done / max(el, 1e-9):.2f} clips/s"
        )
        if self.done >= self.total:
            sys.stderr.write("\n")
        sys.stderr.flush()


def _jobs(
    clips: Any, source: Any, target: Any, bvh_scale: float | None, out: Path
) -> list[ClipJob]:
    if isinstance(clips, str | os.PathLike):
        p = Path(clips)
        if p.is_file() and p.suffix.lower() == ".json":
            return jobs_from_manifest(p, source, target, bvh_scale)
        if source is None or target is None:
            raise InputError(f"clips folder '{p}': --source and --target are required")
        jobs = jobs_from_dir(p, source, target, bvh_scale)
        o = out.resolve()
        return [j for j in jobs if o not in j.bvh.resolve().parents]  # never our own outputs
    jobs = list(clips)
    if not all(isinstance(j, ClipJob) for j in jobs):
        raise InputError("clips: expected a folder, a manifest JSON or a list of ClipJob")
    names = [j.name for j in jobs]
    if len(set(names)) != len(names):
        raise InputError("clips: two jobs have the same name")
    return jobs


def _scenes(jobs: list[ClipJob], given: set[Path]) -> dict[Path, ScenePayload | str]:
    """Each distinct scene file loaded once; a scene given as an argument must load, one named
    by a manifest entry fails that entry's clips only."""
    from manipret.scene.scene import Scene

    out: dict[Path, ScenePayload | str] = {}
    for path in dict.fromkeys(p for j in jobs for p in (j.source, j.target)):
        try:
            out[path] = scene_payload(Scene.from_file(path))
        except ManipretError as e:
            if path in given:
                raise
            out[path] = str(e)
    return out


#: A unit of work: ("clip", index, spec, source, target), ("chunk", LongClip, k) or
#: ("stitch", LongClip).
Unit = tuple[Any, ...]


@dataclass
class _Plan:
    specs: list[tuple[dict[str, Any], ScenePayload, ScenePayload]] = field(default_factory=list)
    failures: list[dict[str, Any]] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)

    def units(self, out: Path) -> Iterator[Unit]:
        """The tasks to run, in order: each short clip, the first missing chunk of a long clip
        (each is held to the one before it), or its stitch when every chunk is kept already."""
        for i, (spec, s, t) in enumerate(self.specs):
            if "chunks" not in spec:
                yield ("clip", i, spec, s, t)
                continue
            clip = LongClip.start(i, spec, s, t, out)
            k = clip.next_chunk()  # the next one is run when this one arrives
            yield ("stitch", clip) if k is None else ("chunk", clip, k)


def _chunks_of(
    job: ClipJob, chunking: tuple[int | None, int | None]
) -> tuple[int, list[tuple[int, int]]] | None:
    """(frames, chunk ranges) of a clip longer than the chunk length, else None."""
    chunk_frames, overlap = chunking
    if chunk_frames is None:
        return None
    head = bvh_frames(job.bvh)
    if head is None or head[0] <= chunk_frames:
        return None
    frames, dt = head
    ranges = chunk_ranges(frames, chunk_frames, overlap or default_overlap(1.0 / dt))
    return frames, ranges


def _plan(
    jobs: list[ClipJob],
    scenes: dict[Path, ScenePayload | str],
    models: tuple[ModelPayload, ModelPayload],
    opts: dict[str, Any],
    state: BatchState,
    chunking: tuple[int | None, int | None] = (None, None),
) -> _Plan:
    from manipret import __version__

    plan = _Plan()
    for j in jobs:
        s, t = scenes[j.source], scenes[j.target]
        rec = {"name": j.name, "status": "failed", "input_hash": None}
        if isinstance(s, str) or isinstance(t, str):
            plan.failures.append(dict(rec, error=s if isinstance(s, str) else t))
            continue
        try:
            sha = file_sha256(j.bvh)
        except OSError as e:
            plan.failures.append(
                dict(rec, error=f"{j.bvh}: cannot read the file: {e.strerror or e}")
            )
            continue
        chunks = _chunks_of(j, chunking)
        h = input_hash(sha, [s.key, t.key], [m.key for m in models], opts, j.bvh_scale,
                       chunks=None if chunks is None else chunks[1])  # fmt: skip
        if state.is_done(j.name, h):
            plan.skipped.append(j.name)
            continue
        spec: dict[str, Any] = {
            "name": j.name, "bvh": str(j.bvh), "sha256": sha, "bvh_scale": j.bvh_scale,
            "input_hash": h, "version": __version__,
        }  # fmt: skip
        if chunks is not None:
            spec["frames"], spec["chunks"] = chunks[0], [list(r) for r in chunks[1]]
        plan.specs.append((spec, s, t))
    return plan


def _with_data(spec: dict[str, Any]) -> dict[str, Any]:
    """The spec with the clip's bytes (read now, not when planning: a window at a time), or a
    failed result when the file cannot be read or changed since it was hashed."""
    import hashlib

    try:
        data = Path(spec["bvh"]).read_bytes()
    except OSError as e:
        return {"name": spec["name"], "status": "failed", "input_hash": spec["input_hash"],
                "error": f"{spec['bvh']}: cannot read the file: {e.strerror or e}"}  # fmt: skip
    if hashlib.sha256(data).hexdigest() != spec["sha256"]:
        return {"name": spec["name"], "status": "failed", "input_hash": spec["input_hash"],
                "error": f"{spec['bvh']}: the file changed while the batch ran; run again"}  # fmt: skip
    return dict(spec, data=data)


def _serial(
    plan: _Plan,
    models: tuple[ModelPayload, ModelPayload],
    opts: dict[str, Any],
    handle: Handler,
    out: Path,
) -> None:
    for unit in plan.units(out):
        if unit[0] == "clip":
            _, _, spec, s, t = unit
            full = _with_data(spec)
            handle(retarget_clip(full, s, t, models, opts) if "data" in full else full)
            continue
        clip: LongClip = unit[1]
        full = _with_data(clip.spec)
        if unit[0] == "chunk":
            k: int | None = unit[2]
            while k is not None:
                rng = tuple(clip.spec["chunks"][k])
                res = (retarget_chunk(full, k, rng, clip.source, clip.target, models, opts,
                                      clip.lead(k))
                       if "data" in full else dict(full, chunk=k))  # fmt: skip
                clip.arrived(res)
                k = clip.next_chunk()
            if clip.error is not None:
                handle(clip.failed())
                continue
        if "data" not in full:
            handle(full)
            continue
        res = stitch_clip(full, clip.sorted_parts(), clip.source, clip.target, opts)
        _finished(clip, res, handle)


def _finished(clip: LongClip, res: dict[str, Any], handle: Handler) -> None:
    """Record a long clip's stitched result; once it is recorded its chunks are dropped."""
    res = clip.finish(res)
    handle(res)
    if res["status"] == "done":
        clip.store.clear()


def _dashboard(client: Any) -> str | None:
    try:
        info = client.scheduler_info()
        port = info.get("services", {}).get("dashboard")
        if port is None:
            return None
        host = client.scheduler.address.split("://")[-1].rsplit(":", 1)[0]
        return f"http://{host}:{port}/status"
    except Exception:  # noqa: BLE001 - the address is a courtesy, never a failure
        return None


def _bokeh_hint(cluster: Any) -> str:
    """A note when the local dashboard cannot show its pages (Dask needs bokeh for them)."""
    import importlib.util

    if cluster is None or importlib.util.find_spec("bokeh") is not None:
        return ""
    return " (its pages need bokeh: pip install 'bokeh>=3.1')"


def _client(scheduler: str | None, workers: int, threads: int) -> tuple[Any, Any]:
    try:
        from distributed import Client, LocalCluster
    except ImportError as e:
        raise ManipretError(
            f"manipret batch needs dask.distributed ({e}): pip install 'dask[distributed]'"
        ) from None
    if scheduler:
        return Client(scheduler), None
    cluster = LocalCluster(
        n_workers=workers,
        threads_per_worker=threads,
        processes=True,
        host="127.0.0.1",
        dashboard_address="127.0.0.1:0",
        silence_logs=logging.ERROR,
        env=thread_env(threads),
    )
    return Client(cluster), cluster


def _shared(
    client: Any, plan: _Plan, models: tuple[ModelPayload, ModelPayload]
) -> tuple[dict[str, Any], Any]:
    """Each distinct scene payload and the models, shipped once as futures (by key)."""
    scene_futs: dict[str, Any] = {}
    for _, s, t in plan.specs:
        for p in (s, t):
            if p.key not in scene_futs:
                scene_futs[p.key] = client.submit(
                    _identity, p, key=f"manipret-scene-{p.key[:16]}", pure=False
                )
    model_fut = client.submit(
        _identity, models, key=f"manipret-models-{models[0].key[:8]}{models[1].key[:8]}",
        pure=False,
    )  # fmt: skip
    return scene_futs, model_fut


def _submit_all(
    client: Any,
    plan: _Plan,
    models: tuple[ModelPayload, ModelPayload],
    opts: dict[str, Any],
    handle: Handler,
    window: int | None,
    out: Path,
) -> None:
    """Submit the plan's tasks a window at a time and hand each clip's result to ``handle``
    (a long clip's once its stitch task, submitted when its last chunk arrives, is done)."""
    from distributed import as_completed

    scene_futs, model_fut = _shared(client, plan, models)
    if window is None:
        client.wait_for_workers(1)

    def wanted() -> int:
        # Re-read each time: workers may join (or leave) a shared cluster during the run.
        return window if window is not None else max(8, 4 * sum(client.nthreads().values()))

    todo = plan.units(out)
    futures = as_completed()
    names: dict[str, Unit] = {}

    def scenes_of(s: ScenePayload, t: ScenePayload) -> tuple[Any, Any]:
        return scene_futs[s.key], scene_futs[t.key]

    def submit_stitch(clip: LongClip) -> None:
        full = _with_data(clip.spec)
        if "data" not in full:
            handle(full)
            return
        key = f"stitch-{clip.index:06d}-{clip.spec['input_hash'][:12]}"
        names[key] = ("stitch", clip)
        futures.add(client.submit(stitch_clip, full, clip.sorted_parts(),
                                  *scenes_of(clip.source, clip.target), opts, key=key,
                                  pure=False))  # fmt: skip

    def submit_next() -> None:
        for unit in todo:
            if unit[0] == "stitch":
                submit_stitch(unit[1])
                return
            if unit[0] == "chunk":
                if submit_chunk(unit[1], unit[2], _with_data(unit[1].spec)):
                    return
                continue
            spec = unit[2]
            full = _with_data(spec)
            if "data" not in full:
                handle(full)
                continue
            key = f"retarget-{unit[1]:06d}-{spec['input_hash'][:12]}"
            names[key] = unit
            futures.add(client.submit(retarget_clip, full, *scenes_of(unit[3], unit[4]),
                                      model_fut, opts, key=key, pure=False))  # fmt: skip
            return

    def submit_chunk(clip: LongClip, k: int, full: dict[str, Any]) -> bool:
        """Submit chunk ``k`` of ``clip`` (``full``: its spec with data, or a failed result,
        taken as the chunk's); False when nothing was submitted."""
        if "data" not in full:
            _chunk_result(clip, dict(full, chunk=k))
            return False
        key = f"chunk-{clip.index:06d}-{k:04d}-{clip.spec['input_hash'][:12]}"
        names[key] = ("chunk", clip, k)
        futures.add(client.submit(retarget_chunk, full, k, tuple(clip.spec["chunks"][k]),
                                  *scenes_of(clip.source, clip.target), model_fut, opts,
                                  clip.lead(k), key=key, pure=False))  # fmt: skip
        return True

    def _chunk_result(clip: LongClip, res: dict[str, Any]) -> None:
        if not clip.arrived(res):
            nxt = clip.next_chunk()
            assert nxt is not None
            submit_chunk(clip, nxt, _with_data(clip.spec))
        elif clip.error is not None:
            handle(clip.failed())
        else:
            submit_stitch(clip)

    for _ in range(wanted()):
        submit_next()
    for fut in futures:
        unit = names.pop(fut.key)
        spec = unit[2] if unit[0] == "clip" else unit[1].spec
        try:
            res = fut.result()
        except Exception as e:  # noqa: BLE001 - KilledWorker and the like: that task fails
            res = {"name": spec["name"], "status": "failed", "input_hash": spec["input_hash"],
                   "error": f"{type(e).__name__}: {e}".splitlines()[0]}  # fmt: skip
        fut.release()
        if unit[0] == "clip":
            handle(res)
        elif unit[0] == "chunk":
            _chunk_result(unit[1], dict(res, chunk=unit[2]))
        else:
            _finished(unit[1], res, handle)
        for _ in range(max(1, wanted() - len(names))):
            submit_next()


def _identity(x: Any) -> Any:
    return x


def _on_dask(
    where: tuple[Any, str | None, int, int],
    plan: _Plan,
    models: tuple[ModelPayload, ModelPayload],
    opts: dict[str, Any],
    handle: Handler,
    window: int | None,
    progress: bool,
    out: Path,
) -> tuple[str | None, int]:
    """Run the plan on the caller's client, a scheduler's cluster or a new local cluster
    (``where`` = client, scheduler, workers, threads); returns (dashboard, workers)."""
    client, scheduler, n_workers, threads = where
    own, cluster = (client, None) if client is not None else _client(scheduler, n_workers, threads)
    try:
        dashboard = _dashboard(own)
        if progress and dashboard:
            print(f"dask dashboard: {dashboard}{_bokeh_hint(cluster)}", file=sys.stderr)
        _submit_all(own, plan, models, opts, handle, window, out)
        return dashboard, len(own.nthreads())
    finally:
        if client is None:
            own.close()
            if cluster is not None:
                cluster.close()


def _write_summary(
    out: Path, records: dict[str, dict[str, Any]], run_info: dict[str, Any]
) -> dict[str, Any]:
    """The batch's summary, written to ``OUT_DIR/summary.json`` (atomically)."""
    summary = summarize(records.values(), run=run_info)
    with atomic_write(out / SUMMARY, "w") as fh:
        json.dump(summary, fh, indent=1, allow_nan=False)
        fh.write("\n")
    return summary


def run(
    clips: str | os.PathLike[str] | Sequence[ClipJob],
    out: str | os.PathLike[str],
    *,
    source: str | os.PathLike[str] | None = None,
    target: str | os.PathLike[str] | None = None,
    bvh_scale: float | None = None,
    options: Any = None,
    classifier: str | os.PathLike[str] | None = None,
    generator: str | os.PathLike[str] | None = None,
    scheduler: str | None = None,
    client: Any = None,
    workers: int | None = None,
    threads_per_worker: int = 1,
    window: int | None = None,
    progress: bool = True,
    on_result: Handler | None = None,
    chunk_frames: int | None = DEFAULT_CHUNK_FRAMES,
    chunk_overlap: int | None = None,
) -> BatchResult:
    """Retarget every clip of ``clips`` into ``out``, resuming what a previous run left.

    Parameters
    ----------
    clips : a folder of ``.bvh`` files (recursively; then ``source`` and ``target`` are
        required), a manifest JSON pairing each clip with its own scenes (see
        :func:`manipret.batch.jobs.jobs_from_manifest`; ``source``/``target`` are defaults),
        or a list of :class:`~manipret.batch.jobs.ClipJob`.
    out : OUT_DIR: ``<name>.bvh`` and ``<name>.report.json`` per clip, ``manifest.json``,
        ``summary.json``.
    bvh_scale : metres per BVH unit (CMU: 0.056444); outputs are written in the same units.
    options : a :class:`~manipret.RetargetOptions` (default: the defaults).
    classifier, generator : model files (default: the shipped models).
    scheduler : address of a running Dask scheduler (``tcp://host:8786``) to join.
    client : a :class:`distributed.Client` to use instead (left open).
    workers : local worker processes when no scheduler is given (default: the CPU count);
        0 runs the clips one after another in this process, without Dask.
    threads_per_worker : threads of each local worker (and of its Rust and BLAS pools).
    window : tasks in flight at once (default: 4 per worker thread, at least 8).
    progress : a progress bar and the dashboard address on stderr (a terminal only).
    on_result : called with each clip's record as it is written (in this process).
    chunk_frames : a clip of more frames is retargeted as overlapping chunks, one task each in
        order, stitched back into one clip (see :mod:`manipret.batch.chunks`); ``None``: never.
    chunk_overlap : frames shared by consecutive chunks (default: one second of frames).

    A script that starts a local cluster must call this under ``if __name__ == "__main__":``
    (Dask starts worker processes with ``spawn``, which imports the main module again).

    Returns a :class:`BatchResult`. Raises :class:`~manipret.InputError` for unusable
    arguments (no clips, an unreadable manifest, a bad ``source``/``target`` scene); a clip's
    own failure is in its record and in the summary, never raised.
    """
    t0, outp = time.perf_counter(), Path(out)
    jobs = _jobs(clips, source, target, bvh_scale, outp)
    given = {Path(p) for p in (source, target) if p is not None}
    scenes = _scenes(jobs, given)
    models = (model_payload("classifier", classifier), model_payload("generator", generator))
    opts = options_dict(options)
    n_workers = (os.cpu_count() or 1) if workers is None else int(workers)
    if n_workers < 0 or threads_per_worker < 1:
        raise InputError(
            f"workers: {workers!r} and threads_per_worker: {threads_per_worker!r} must be ≥ 0 and ≥ 1"
        )
    dashboard = None
    with BatchState(outp) as state:
        plan = _plan(jobs, scenes, models, opts, state, (chunk_frames, chunk_overlap))
        if progress:
            print(
                f"batch: {len(jobs)} clips, {len(plan.skipped)} already done, "
                f"{len(plan.specs) + len(plan.failures)} to run",
                file=sys.stderr,
            )
        bar = _Bar(len(plan.specs) + len(plan.failures), progress)
        ran: list[str] = []

        def handle(res: dict[str, Any]) -> None:
            rec = state.record(res)
            ran.append(rec["name"])
            bar(rec)
            if on_result is not None:
                on_result(rec)

        for f in plan.failures:
            handle(f)
        if plan.specs and (client is not None or scheduler or n_workers > 0):
            where = (client, scheduler, n_workers, threads_per_worker)
            dashboard, n_workers = _on_dask(
                where, plan, models, opts, handle, window, progress, outp
            )
        elif plan.specs:
            _serial(plan, models, opts, handle, outp)
        records = {j.name: state.records[j.name] for j in jobs if j.name in state.records}
    seconds = time.perf_counter() - t0
    run_info = {"ran": len(ran), "skipped": len(plan.skipped), "seconds": round(seconds, 3),
                "workers": n_workers, "dashboard": dashboard}  # fmt: skip
    summary = _write_summary(outp, records, run_info)
    return BatchResult(outp, records, ran, plan.skipped, summary, seconds, dashboard, n_workers)
