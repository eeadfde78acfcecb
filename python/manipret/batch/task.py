"""The work of one clip, as a worker runs it: :func:`retarget_clip`.

Scenes (with their BVH trees), models and scene correspondences are built once per worker
process and kept in :data:`_CACHE`, keyed by their payloads' content hashes; every later task
of the same scenes reuses them. A task never raises for a clip's own problem (a bad BVH, a
skeleton without the roles the method needs, a failed solve): it returns a ``failed`` result
with the error, so the clip is reported and the rest go on. Only the death of the worker
process loses a task; Dask then runs it again elsewhere.
"""

from __future__ import annotations

import hashlib
import json
import os
import socket
import tempfile
import time
import traceback
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from manipret.batch.jobs import ModelPayload, ScenePayload, build_scene

__all__ = ["retarget_clip", "clear_cache", "build_counts", "report_document"]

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


def _run(
    spec: dict[str, Any],
    source: ScenePayload,
    target: ScenePayload,
    models: tuple[ModelPayload, ModelPayload],
    options: dict[str, Any],
) -> dict[str, Any]:
    from manipret.io.bvh import load_bvh, save_bvh
    from manipret.retargeting.pipeline import RetargetOptions, retarget

    opt = RetargetOptions(**options)
    clf, gen = _model(models[0]), _model(models[1])
    src, tgt = _scene(source), _scene(target)
    corr = _correspondence(source, target, opt.samples, opt.seed)
    scale = spec["bvh_scale"]
    with tempfile.TemporaryDirectory(prefix="manipret-clip-") as d:
        tmp_in = Path(d) / "in.bvh"
        tmp_in.write_bytes(spec["data"])
        try:
            motion = load_bvh(tmp_in, scale=scale)
        except Exception as e:
            # Name the clip's own file, not the worker's temporary copy.
            msg = str(e).replace(str(tmp_in), spec["bvh"])
            try:
                renamed = type(e)(msg)
            except Exception:
                raise e from None
            raise renamed from None
        result = retarget(
            motion, src, tgt, classifier=clf, generator=gen, correspondence=corr, options=opt
        )
        tmp_out = Path(d) / "out.bvh"
        save_bvh(result.motion, tmp_out, scale=1.0 / scale if scale else 1.0)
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
        out = _run(spec, source, target, models, options)
        out.update(base, error=None)
    except Exception as e:  # a clip's own failure: reported, never fatal for the batch
        tb = traceback.extract_tb(e.__traceback__)
        at = f" (at {Path(tb[-1].filename).name}:{tb[-1].lineno})" if tb else ""
        msg = f"{type(e).__name__}: {e}".splitlines()[0] if str(e) else type(e).__name__
        out = dict(base, status="failed", error=msg + ("" if isinstance(e, ValueError) else at))
    out["seconds"] = round(time.perf_counter() - t0, 4)
    return out
