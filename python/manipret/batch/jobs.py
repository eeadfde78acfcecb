"""What a batch retargets: the clip jobs, and the payloads shipped to the workers.

A :class:`ClipJob` names one clip and its two scenes. Jobs come from a folder of BVH files
that share one source and one target scene (:func:`jobs_from_dir`) or from a manifest JSON
that pairs each clip with its own scenes (:func:`jobs_from_manifest`).

The workers need no shared file system: the client reads each clip's bytes and ships them
with its task, and ships each distinct scene and model once as a :class:`ScenePayload` /
:class:`ModelPayload` (world-space arrays and file bytes). Every payload carries ``key``, a
SHA-256 of its content, which names it in the worker-side cache and enters the hash of each
clip's inputs (:func:`input_hash`): a changed mesh file changes the scene's key even when the
scene JSON is the same.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from manipret.errors import InputError
from manipret.scene.scene import Part, Scene

__all__ = [
    "ClipJob",
    "ScenePayload",
    "ModelPayload",
    "jobs_from_dir",
    "jobs_from_manifest",
    "scene_payload",
    "build_scene",
    "model_payload",
    "file_sha256",
    "input_hash",
]

_MANIFEST_KEYS = {"name", "bvh", "source", "target", "bvh_scale"}


@dataclass(frozen=True)
class ClipJob:
    """One clip to retarget.

    name : the clip's id, a relative POSIX path without suffix (``"walk/a01"``); its outputs
        are ``OUT_DIR/<name>.bvh`` and ``OUT_DIR/<name>.report.json``.
    bvh : the input BVH file. source, target : scene JSON files.
    bvh_scale : metres per BVH unit (``None``: 1); the output is written in the same units.
    """

    name: str
    bvh: Path
    source: Path
    target: Path
    bvh_scale: float | None = None


def _check_name(name: str, where: str) -> str:
    parts = Path(name).parts
    if not name or Path(name).is_absolute() or ".." in parts:
        raise InputError(f"{where}: clip name {name!r} must be a relative path inside OUT_DIR")
    return Path(name).as_posix()


def _check_scale(scale: object, where: str) -> float | None:
    if scale is None:
        return None
    if isinstance(scale, bool) or not isinstance(scale, int | float):
        raise InputError(f"{where}: expected a positive number, got {scale!r}")
    if not (np.isfinite(scale) and scale > 0):
        raise InputError(f"{where}: expected a positive number, got {scale!r}")
    return float(scale)


def jobs_from_dir(
    clips_dir: str | os.PathLike[str],
    source: str | os.PathLike[str],
    target: str | os.PathLike[str],
    bvh_scale: float | None = None,
) -> list[ClipJob]:
    """One job per ``*.bvh`` under ``clips_dir`` (recursively, sorted), all with the same
    scenes. A clip's name is its path relative to ``clips_dir`` without ``.bvh``."""
    root = Path(clips_dir)
    if not root.is_dir():
        raise InputError(f"clips folder '{root}': not a folder")
    scale = _check_scale(bvh_scale, "--bvh-scale")
    files = sorted(p for p in root.rglob("*") if p.suffix.lower() == ".bvh" and p.is_file())
    if not files:
        raise InputError(f"clips folder '{root}': no .bvh files in it")
    names = [p.relative_to(root).with_suffix("").as_posix() for p in files]
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise InputError(f"clips folder '{root}': clips {dup} differ only in the suffix's case")
    return [
        ClipJob(
            p.relative_to(root).with_suffix("").as_posix(), p, Path(source), Path(target), scale
        )
        for p in files
    ]


def jobs_from_manifest(
    path: str | os.PathLike[str],
    source: str | os.PathLike[str] | None = None,
    target: str | os.PathLike[str] | None = None,
    bvh_scale: float | None = None,
) -> list[ClipJob]:
    """Jobs from a manifest JSON that pairs each clip with its own scenes::

        {"clips": [{"bvh": "a.bvh", "source": "office.json", "target": "stool.json",
                    "bvh_scale": 0.056444, "name": "a"}, ...]}

    Paths are relative to the manifest. ``source``, ``target`` and ``bvh_scale`` of an entry
    default to the arguments; ``name`` defaults to the ``bvh`` path without suffix.
    """
    mpath = Path(path)
    src = f"manifest '{mpath}'"
    try:
        doc = json.loads(mpath.read_text(encoding="utf-8"))
    except OSError as e:
        raise InputError(f"{src}: cannot read: {e.strerror or e}") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise InputError(f"{src}: not valid JSON: {e}") from None
    clips = doc.get("clips") if isinstance(doc, dict) else None
    if not isinstance(clips, list) or not clips:
        raise InputError(f"{src}: field 'clips': expected a non-empty list of clip entries")
    base = mpath.parent
    jobs: list[ClipJob] = []
    seen: dict[str, int] = {}
    for i, entry in enumerate(clips):
        where = f"{src}: clips[{i}]"
        if not isinstance(entry, dict):
            raise InputError(f"{where}: expected an object, got {entry!r}")
        extra = set(entry) - _MANIFEST_KEYS
        if extra:
            raise InputError(
                f"{where}: unknown keys {sorted(extra)}; expected some of {sorted(_MANIFEST_KEYS)}"
            )
        paths: dict[str, Path] = {}
        for fld, default in (("bvh", None), ("source", source), ("target", target)):
            v = entry.get(fld)
            if v is None and default is not None:
                paths[fld] = Path(default)
            elif isinstance(v, str) and v:
                paths[fld] = base / v
            else:
                raise InputError(f"{where}: field {fld!r}: expected a file path, got {v!r}")
        raw_name = entry.get("name", Path(entry["bvh"]).with_suffix("").as_posix())
        if not isinstance(raw_name, str):
            raise InputError(f"{where}: field 'name': expected a string, got {raw_name!r}")
        name = _check_name(raw_name, f"{where}: field 'name'")
        if name in seen:
            raise InputError(f"{where}: field 'name': {name!r} is also clips[{seen[name]}]")
        seen[name] = i
        scale = _check_scale(entry.get("bvh_scale", bvh_scale), f"{where}: field 'bvh_scale'")
        jobs.append(ClipJob(name, paths["bvh"], paths["source"], paths["target"], scale))
    return jobs


def file_sha256(path: str | os.PathLike[str]) -> str:
    """Hex SHA-256 of a file's bytes (read in 1 MiB blocks)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


@dataclass(frozen=True, eq=False)
class ScenePayload:
    """A scene as plain data for a worker: ``parts`` are ``(name, role, vertices (V, 3)
    float32 m, faces (T, 3) int32, task_plane or None)``; an automatic floor is left out and
    rebuilt from ``floor`` (m). ``key``: SHA-256 of all of it."""

    key: str
    name: str
    floor: float | None
    parts: tuple[tuple[str, str, NDArray[np.float32], NDArray[np.int32], Any], ...]


def scene_payload(scene: Scene) -> ScenePayload:
    """The :class:`ScenePayload` of a loaded scene."""
    h = hashlib.sha256(json.dumps([scene.name, scene.floor]).encode())
    parts = []
    for p in scene.parts:
        if scene.has_auto_floor and p.name == "floor":
            continue
        tp = None
        if p.task_plane is not None:
            tp = {k: np.asarray(v, dtype=np.float64).tolist() for k, v in p.task_plane.items()}
        h.update(json.dumps([p.name, p.role, tp], sort_keys=True).encode())
        h.update(np.ascontiguousarray(p.vertices).tobytes())
        h.update(np.ascontiguousarray(p.faces).tobytes())
        parts.append((p.name, p.role, np.array(p.vertices), np.array(p.faces), tp))
    return ScenePayload(h.hexdigest(), scene.name, scene.floor, tuple(parts))


def build_scene(payload: ScenePayload) -> Scene:
    """The scene a :class:`ScenePayload` describes (the same vertices and faces bit for bit)."""
    parts = [Part(n, r, v, f, task_plane=tp) for n, r, v, f, tp in payload.parts]
    scene = Scene(parts, floor=payload.floor, name=payload.name)
    scene.validate()
    return scene


@dataclass(frozen=True)
class ModelPayload:
    """A model's two files (``NAME.json`` and ``NAME.npz``) as bytes; ``kind`` is
    ``"classifier"`` or ``"generator"``; ``key``: SHA-256 of both."""

    key: str
    kind: str
    json: bytes
    npz: bytes


def model_payload(kind: str, path: str | os.PathLike[str] | None) -> ModelPayload:
    """The payload of a model file (either file of the pair, or the stem); ``None``: the
    model that ships with the package."""
    from manipret.io.models import default_model_path, model_paths

    if path is None:
        path = default_model_path("classifier" if kind == "classifier" else "regressor")
    jpath, npath = model_paths(path)
    try:
        jb, nb = jpath.read_bytes(), npath.read_bytes()
    except OSError as e:
        raise InputError(f"{kind} model '{path}': cannot read: {e}") from None
    key = hashlib.sha256(hashlib.sha256(jb).digest() + hashlib.sha256(nb).digest()).hexdigest()
    return ModelPayload(key, kind, jb, nb)


def options_dict(options: Any) -> dict[str, Any]:
    """A :class:`~manipret.RetargetOptions` as a JSON-safe dict (``None``: the defaults)."""
    from manipret.retargeting.pipeline import RetargetOptions

    return dataclasses.asdict(options if options is not None else RetargetOptions())


def input_hash(
    clip_sha: str,
    scene_keys: Sequence[str],
    model_keys: Sequence[str],
    options: dict[str, Any],
    bvh_scale: float | None,
    *,
    chunks: Sequence[tuple[int, int]] | None = None,
) -> str:
    """Hex SHA-256 of everything a clip's outputs depend on: the clip's bytes (``clip_sha``),
    both scenes' and both models' keys, the options, the BVH scale, manipret's version and,
    for a clip retargeted in chunks, their frame ranges (a clip of one task hashes as before
    chunking existed)."""
    from manipret import __version__

    doc: dict[str, Any] = {
        "clip": clip_sha,
        "scenes": list(scene_keys),
        "models": list(model_keys),
        "options": options,
        "bvh_scale": bvh_scale,
        "version": __version__,
    }
    if chunks is not None and len(chunks) > 1:
        doc["chunks"] = [[int(a), int(b)] for a, b in chunks]
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()
