"""The work of one clip, as a worker runs it: :func:`retarget_clip`.

Scenes (with their BVH trees), models and scene correspondences are built once per worker
process and kept in :data:`_CACHE`, keyed by their payloads' content hashes; every later task
of the same scenes reuses them. A task never raises for a clip's own problem (a bad BVH, a
skeleton without the roles the method needs, a failed solve): it returns a ``failed`` result
with the error, so the clip is reported and the rest go on. Only the death of the worker
process loses a task; Dask then runs it again elsewhere.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import socket
import tempfile
import time
import traceback
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any, cast

import numpy as np

from manipret.batch.jobs import ModelPayload, ScenePayload, build_scene

__all__ = [
    "retarget_clip",
    "retarget_chunk",
    "stitch_clip",
    "clear_cache",
    "build_counts",
    "report_document",
]

#: Per-process cache: ``("scene", key)`` → Scene, ``("model", key)`` → model,
#: ``("corr", source key, target key, samples, seed)`` → Correspondence.
_CACHE: dict[tuple[Any, ...], Any] = {}
#: How many times this process built each cached thing (``"scene:<key>"`` → count).
_BUILDS: Counter[str] = Counter()


def clear_cache() -> None:
    """Forget every cached scene, model and correspondence of this process."""
    _CACHE.clear()


def build_counts() -> dict[str, int]:
    """How many times this process built each scene, model and correspondence (``"scene:<key
    prefix>"`` → count); with the cache working every count is 1."""
    return dict(_BUILDS)


def _scene(p: ScenePayload) -> Any:
    k = ("scene", p.key)
    if k not in _CACHE:
        scene = build_scene(p)
        _ = scene.core  # build the BVH trees now, once
        _CACHE[k] = scene
        _BUILDS[f"scene:{p.key[:12]}"] += 1
    return _CACHE[k]


def _model(p: ModelPayload) -> Any:
    k = ("model", p.key)
    if k not in _CACHE:
        from manipret.classify.classifier import ManipulationClassifier
        from manipret.refpose.generator import ReferencePoseGenerator

        with tempfile.TemporaryDirectory(prefix="manipret-model-") as d:
            stem = Path(d) / p.kind
            stem.with_name(p.kind + ".json").write_bytes(p.json)
            stem.with_name(p.kind + ".npz").write_bytes(p.npz)
            if p.kind == "classifier":
                _CACHE[k] = ManipulationClassifier.load(stem.with_name(p.kind + ".json"))
            else:
                _CACHE[k] = ReferencePoseGenerator.load(stem.with_name(p.kind + ".json"))
        _BUILDS[f"model:{p.key[:12]}"] += 1
    return _CACHE[k]


def _correspondence(src: ScenePayload, tgt: ScenePayload, samples: int, seed: int) -> Any:
    k = ("corr", src.key, tgt.key, samples, seed)
    if k not in _CACHE:
        from manipret.scene.samples import sample_points
        from manipret.transfer.correspond import correspond

        source, target = _scene(src), _scene(tgt)
        _CACHE[k] = correspond(source, target, sample_points(source, samples, seed))
        _BUILDS[f"corr:{src.key[:12]}:{tgt.key[:12]}:{samples}:{seed}"] += 1
    return _CACHE[k]


def _json_default(o: object) -> object:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o).__name__)


def report_document(result: Any) -> dict[str, Any]:
    """The per-clip report JSON: the quality report (summary, goals, passed, per-frame
    arrays) and the per-frame labels and classifier scores."""
    doc = result.report.to_dict(per_frame=True)
    doc["labels"] = {
        "manipulating_frames": int(result.labels.sum()),
        "frames": int(result.labels.size),
        "per_frame": result.labels.astype(int).tolist(),
        "scores": np.round(result.scores.astype(float), 4).tolist(),
    }
    return doc


def _load_clip(spec: dict[str, Any], folder: str) -> Any:
    """The clip of ``spec`` (its bytes in ``data``) as a Motion; errors name its own file."""
    from manipret.io.bvh_stream import load_bvh_blocks

    tmp_in = Path(folder) / "in.bvh"
    tmp_in.write_bytes(spec["data"])
    try:
        # load_bvh's motion and errors, parsed a block of frames at a time (a long clip's
        # text and numbers are never all in memory as Python strings).
        return load_bvh_blocks(tmp_in, scale=spec["bvh_scale"])
    except Exception as e:
        # Name the clip's own file, not the worker's temporary copy.
        msg = str(e).replace(str(tmp_in), spec["bvh"])
        try:
            renamed = type(e)(msg)
        except Exception:
            raise e from None
        raise renamed from None


def _setup(
    source: ScenePayload,
    target: ScenePayload,
    models: tuple[ModelPayload, ModelPayload] | None,
    options: dict[str, Any],
) -> tuple[Any, ...]:
    """(options, source scene, target scene, classifier, generator, correspondence), from this
    worker's cache; no models (``None``): the last three are ``None``."""
    from manipret.retargeting.pipeline import RetargetOptions

    opt = RetargetOptions(**options)
    src, tgt = _scene(source), _scene(target)
    if models is None:
        return opt, src, tgt, None, None, None
    clf, gen = _model(models[0]), _model(models[1])
    return opt, src, tgt, clf, gen, _correspondence(source, target, opt.samples, opt.seed)


def _encode(motion: Any, result: Any, scale: float | None, folder: str) -> dict[str, Any]:
    """A done result: the output BVH's bytes (in the input's units) and the report's."""
    from manipret.io.bvh import save_bvh

    tmp_out = Path(folder) / "out.bvh"
    save_bvh(result.motion, tmp_out, scale=scale or 1.0)  # metres per unit, as read
    bvh = tmp_out.read_bytes()
    doc = report_document(result)
    report = (json.dumps(doc, indent=1, allow_nan=False, default=_json_default) + "\n").encode()
    return {
        "status": "done",
        "bvh": bvh,
        "report": report,
        "frames": len(motion),
        "summary": doc["summary"],
        "goals": doc["goals"],
        "passed": doc["passed"],
    }


def _run(
    spec: dict[str, Any],
    source: ScenePayload,
    target: ScenePayload,
    models: tuple[ModelPayload, ModelPayload],
    options: dict[str, Any],
) -> dict[str, Any]:
    from manipret.retargeting.pipeline import retarget

    opt, src, tgt, clf, gen, corr = _setup(source, target, models, options)
    with tempfile.TemporaryDirectory(prefix="manipret-clip-") as d:
        motion = _load_clip(spec, d)
        result = retarget(
            motion, src, tgt, classifier=clf, generator=gen, correspondence=corr, options=opt
        )
        return _encode(motion, result, spec["bvh_scale"], d)


def _guarded(spec: dict[str, Any], work: Callable[[], dict[str, Any]]) -> dict[str, Any]:
    """``work()``'s result with the task's ``name``, ``input_hash``, ``worker``, ``error`` and
    ``seconds``; a failed result (one line of error) when it raises."""
    from manipret import __version__

    t0 = time.perf_counter()
    base = {
        "name": spec["name"],
        "input_hash": spec["input_hash"],
        "worker": f"{socket.gethostname()}:{os.getpid()}",
    }
    try:
        if spec.get("version") != __version__:
            raise RuntimeError(
                f"this worker has manipret {__version__}, the client {spec.get('version')}; "
                "install the same version on every worker"
            )
        got = hashlib.sha256(spec["data"]).hexdigest()
        if got != spec["sha256"]:
            raise RuntimeError(f"{spec['bvh']}: the bytes changed in transit (sha256 {got})")
        out = work()
        out.update(base, error=None)
    except Exception as e:  # a clip's own failure: reported, never fatal for the batch
        tb = traceback.extract_tb(e.__traceback__)
        at = f" (at {Path(tb[-1].filename).name}:{tb[-1].lineno})" if tb else ""
        msg = f"{type(e).__name__}: {e}".splitlines()[0] if str(e) else type(e).__name__
        out = dict(base, status="failed", error=msg + ("" if isinstance(e, ValueError) else at))
    out["seconds"] = round(time.perf_counter() - t0, 4)
    return out


def retarget_clip(
    spec: dict[str, Any],
    source: ScenePayload,
    target: ScenePayload,
    models: tuple[ModelPayload, ModelPayload],
    options: dict[str, Any],
) -> dict[str, Any]:
    """Retarget one clip; never raises for the clip's own problems.

    ``spec``: ``name``, ``bvh`` (the input's path, for messages), ``data`` (its bytes),
    ``bvh_scale``, ``input_hash``, ``version`` (the client's manipret version). Returns
    ``name``, ``input_hash``, ``status`` (``"done"`` or ``"failed"``), ``error`` (one line, or
    ``None``), ``seconds``, ``worker`` (host:pid) and, when done, ``bvh`` and ``report``
    (bytes of the output files), ``frames``, ``summary``, ``goals``, ``passed``.
    """
    return _guarded(spec, lambda: _run(spec, source, target, models, options))


def _chunk(
    spec: dict[str, Any],
    k: int,
    rng: tuple[int, int],
    source: ScenePayload,
    target: ScenePayload,
    models: tuple[ModelPayload, ModelPayload],
    options: dict[str, Any],
    lead: tuple[Any, Any] | None,
) -> dict[str, Any]:
    from manipret.retargeting.pipeline import retarget

    opt, src, tgt, clf, gen, corr = _setup(source, target, models, options)
    with tempfile.TemporaryDirectory(prefix="manipret-clip-") as d:
        motion = _load_clip(spec, d)
    if len(motion) != spec["frames"]:
        raise RuntimeError(
            f"{spec['bvh']}: {len(motion)} frames, but its header says {spec['frames']}"
        )
    start, end = rng
    # The part of the whole clip: feet planted before the chunk, the perch and the context of
    # its first and last frames come from the whole clip (retarget's ``frames``).
    res = retarget(
        motion, src, tgt, classifier=clf, generator=gen, correspondence=corr, options=opt,
        frames=(start, end), lead=lead,
    )  # fmt: skip
    contacts = [dataclasses.asdict(c) for c in res.contacts]
    return {
        "status": "done", "chunk": k, "range": [start, end],
        "rotations": res.motion.rotations, "root_positions": res.motion.root_positions,
        "labels": res.labels, "scores": res.scores, "contacts": contacts,
    }  # fmt: skip


def retarget_chunk(
    spec: dict[str, Any],
    k: int,
    rng: tuple[int, int],
    source: ScenePayload,
    target: ScenePayload,
    models: tuple[ModelPayload, ModelPayload],
    options: dict[str, Any],
    lead: tuple[Any, Any] | None = None,
) -> dict[str, Any]:
    """Retarget frames ``rng = (start, end)`` of a long clip (chunk ``k``; see
    :mod:`manipret.batch.chunks`) with ``manipret.retarget``, as a clip of its own, its first
    frames held to ``lead`` (chunk ``k - 1``'s poses there, :func:`~manipret.batch.chunks.
    lead_of`; ``None`` for the first chunk); never raises for the clip's own problems.

    ``spec`` as for :func:`retarget_clip`, plus ``frames`` (the clip's frame count from its
    header). Returns the :func:`retarget_clip` fields ``name``, ``input_hash``, ``status``,
    ``error``, ``seconds``, ``worker`` and, when done, ``chunk``, ``range``, ``rotations``
    (n, J, 4) float32, ``root_positions`` (n, 3) float32 m, ``labels`` (n,) bool, ``scores``
    (n,) float32 and ``contacts`` (dicts of the chunk's contact records, frames from 0).
    """
    out = _guarded(spec, lambda: _chunk(spec, k, rng, source, target, models, options, lead))
    out.setdefault("chunk", k)
    return out


def _stitch(
    spec: dict[str, Any],
    parts: list[dict[str, Any]],
    source: ScenePayload,
    target: ScenePayload,
    options: dict[str, Any],
) -> dict[str, Any]:
    from types import SimpleNamespace

    from manipret.batch.chunks import owners, stitch
    from manipret.batch.seams import seam_hold
    from manipret.body.motion import Motion
    from manipret.report.contacts import ContactRecord
    from manipret.report.metrics import QualityReport
    from manipret.retargeting.contacts import Contact

    opt, src, tgt, _, _, _ = _setup(source, target, None, options)
    ranges = [tuple(p["range"]) for p in parts]
    with tempfile.TemporaryDirectory(prefix="manipret-clip-") as d:
        motion = _load_clip(spec, d)
        if len(motion) != ranges[-1][1]:
            raise RuntimeError(f"{spec['bvh']}: {len(motion)} frames, chunks of {ranges[-1][1]}")
        rot, root = stitch(ranges, [p["rotations"] for p in parts],
                           [p["root_positions"] for p in parts],
                           seam_hold(motion, opt, ranges, [p["contacts"] for p in parts]))  # fmt: skip
        own = owners(ranges)
        frames = np.arange(len(motion))
        local = frames - np.array([r[0] for r in ranges])[own]
        labels = np.array([parts[k]["labels"][i] for k, i in zip(own, local, strict=True)])
        scores = np.array([parts[k]["scores"][i] for k, i in zip(own, local, strict=True)],
                          dtype=np.float32)  # fmt: skip
        contacts = [
            Contact(**dict(c, frame=int(c["frame"]) + ranges[k][0]))
            for k, p in enumerate(parts)
            for c in p["contacts"]
            if own[int(c["frame"]) + ranges[k][0]] == k
        ]
        out_motion = Motion(motion.skeleton, rot, root, motion.fps)
        report = QualityReport.compute(
            out_motion, source=motion, source_scene=src, target_scene=tgt,
            contacts=cast("list[ContactRecord]", contacts), labels=labels,
        )  # fmt: skip
        result = SimpleNamespace(motion=out_motion, report=report, labels=labels, scores=scores)
        out = _encode(motion, result, spec["bvh_scale"], d)
    out["chunks"] = [list(r) for r in ranges]
    out["chunk_workers"] = [p.get("worker") for p in parts]
    return out


def stitch_clip(
    spec: dict[str, Any],
    parts: list[dict[str, Any]],
    source: ScenePayload,
    target: ScenePayload,
    options: dict[str, Any],
) -> dict[str, Any]:
    """The outputs of a long clip from its chunks' results (``parts``, in order; see
    :func:`retarget_chunk` and :func:`manipret.batch.chunks.stitch`): the blended motion as
    a BVH and its quality report measured on the whole clip against the whole input. Returns
    what :func:`retarget_clip` returns, plus ``chunks`` (their ranges) and ``chunk_workers``."""
    return _guarded(spec, lambda: _stitch(spec, parts, source, target, options))
