"""Model files: fitted parameters as plain data, never pickle or joblib.

A model is two files side by side, ``NAME.json`` and ``NAME.npz``:

- the JSON holds the format name and version, the model kind, the scikit-learn and manipret
  versions that wrote it, the hyperparameters, free metadata (feature names, scores) and a
  manifest of the arrays: for each, its shape, dtype and the SHA-256 of its bytes;
- the NPZ holds the arrays, read with ``allow_pickle=False`` so that loading a file from a
  stranger cannot run code.

Loading checks everything the manifest states; a missing, truncated or tampered file, another
format version, a shape or dtype that differs from the manifest, or a non-finite value raises
:class:`manipret.ModelError` naming the file and the field. Both files are written atomically
(a temporary file in the same directory, then :func:`os.replace`), the NPZ first, so a crash
leaves either the old model or a mismatch that loading reports — never a silent mix.
"""

from __future__ import annotations

import hashlib
import json
import os
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from manipret.errors import ModelError
from manipret.io.atomic import atomic_write

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "ModelFile",
    "model_paths",
    "default_model_path",
    "save_model",
    "load_model",
]

FORMAT_NAME = "manipret-model"
FORMAT_VERSION = 1
# Only plain numeric arrays are stored.
_DTYPES = ("float64", "float32", "int64", "int32", "bool")


@dataclass
class ModelFile:
    """The content of a model file pair.

    arrays : name → array, as stored (dtypes of ``_DTYPES``).
    """

    kind: str
    arrays: dict[str, NDArray[Any]]
    hyperparameters: dict[str, Any] = field(default_factory=dict)
    metadata: dict[str, Any] = field(default_factory=dict)
    sklearn_version: str | None = None
    manipret_version: str | None = None
    path: Path | None = None

    def array(self, name: str, ndim: int, *, shape: tuple[int | None, ...] | None = None) -> Any:
        """Array ``name`` checked to have ``ndim`` dimensions (and ``shape``, None = any)."""
        where = self.path if self.path is not None else "<model>"
        if name not in self.arrays:
            raise ModelError(f"{where}: array {name!r} is missing")
        a = self.arrays[name]
        if a.ndim != ndim or (
            shape is not None
            and any(w is not None and w != g for w, g in zip(shape, a.shape, strict=False))
        ):
            want = shape if shape is not None else f"{ndim} dimensions"
            raise ModelError(f"{where}: array {name!r} has shape {a.shape}, expected {want}")
        return a


def model_paths(path: str | os.PathLike[str]) -> tuple[Path, Path]:
    """``(json, npz)`` paths of a model given either file or the stem."""
    p = Path(path)
    if p.suffix in (".json", ".npz"):
        p = p.with_suffix("")
    return p.with_name(p.name + ".json"), p.with_name(p.name + ".npz")


def default_model_path(name: str) -> Path:
    """Path of a model that ships with the package (``manipret/data/models/NAME.json``)."""
    return Path(__file__).resolve().parents[1] / "data" / "models" / f"{name}.json"


def _digest(a: NDArray[Any]) -> str:
    return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()


def save_model(
    path: str | os.PathLike[str],
    kind: str,
    arrays: Mapping[str, Any],
    hyperparameters: Mapping[str, Any] | None = None,
    metadata: Mapping[str, Any] | None = None,
) -> tuple[Path, Path]:
    """Write ``path.json`` + ``path.npz`` atomically and return the two paths.

    arrays : name → numeric array (float64, float32, int64, int32 or bool), stored exactly.
    hyperparameters, metadata : JSON-serialisable mappings.
    """
    import sklearn

    from manipret import __version__

    jpath, npath = model_paths(path)
    stored: dict[str, NDArray[Any]] = {}
    manifest: dict[str, Any] = {}
    for name, value in arrays.items():
        a = np.ascontiguousarray(value)
        if a.dtype.name not in _DTYPES:
            raise ModelError(f"{jpath}: array {name!r} has dtype {a.dtype}, not one of {_DTYPES}")
        a = a.astype(a.dtype.newbyteorder("<"), copy=False)
        stored[name] = a
        manifest[name] = {"shape": list(a.shape), "dtype": a.dtype.name, "sha256": _digest(a)}
    doc = {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "kind": kind,
        "sklearn_version": sklearn.__version__,
        "manipret_version": __version__,
        "hyperparameters": dict(hyperparameters or {}),
        "metadata": dict(metadata or {}),
        "arrays_file": npath.name,
        "arrays": manifest,
    }
    try:
        text = json.dumps(doc, indent=2, sort_keys=True, allow_nan=False) + "\n"
    except (TypeError, ValueError) as e:
        raise ModelError(f"{jpath}: hyperparameters or metadata are not plain JSON: {e}") from e
    jpath.parent.mkdir(parents=True, exist_ok=True)
    savez: Any = np.savez  # its stub mistakes **arrays for its keyword flags
    with atomic_write(npath, "wb") as fh:
        savez(fh, allow_pickle=False, **stored)
    with atomic_write(jpath, "wb") as fh:
        fh.write(text.encode("utf-8"))
    return jpath, npath


def _field(doc: Mapping[str, Any], name: str, typ: type | tuple[type, ...], where: Path) -> Any:
    if name not in doc:
        raise ModelError(f"{where}: field {name!r} is missing")
    v = doc[name]
    if not isinstance(v, typ) or (isinstance(v, bool) and typ is int):
        raise ModelError(f"{where}: field {name!r} has the wrong type ({type(v).__name__})")
    return v


def load_model(path: str | os.PathLike[str], kind: str | None = None) -> ModelFile:
    """Read and verify a model written by :func:`save_model`.

    kind : expected model kind, or None to accept any.
    Raises ModelError (naming the file and the field) on any inconsistency.
    """
    jpath, npath = model_paths(path)
    try:
        text = jpath.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ModelError(f"{jpath}: model file not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ModelError(f"{jpath}: cannot read the model file: {e}") from e
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise ModelError(f"{jpath}: not valid JSON (truncated?): {e}") from e
    if not isinstance(doc, dict):
        raise ModelError(f"{jpath}: the top level is not a JSON object")
    fmt = _field(doc, "format", str, jpath)
    if fmt != FORMAT_NAME:
        raise ModelError(f"{jpath}: field 'format' is {fmt!r}, expected {FORMAT_NAME!r}")
    version = _field(doc, "format_version", int, jpath)
    if version != FORMAT_VERSION:
        raise ModelError(
            f"{jpath}: field 'format_version' is {version}, this manipret reads version "
            f"{FORMAT_VERSION}; retrain or convert the model"
        )
    got_kind = _field(doc, "kind", str, jpath)
    if kind is not None and got_kind != kind:
        raise ModelError(f"{jpath}: field 'kind' is {got_kind!r}, expected {kind!r}")
    manifest = _field(doc, "arrays", dict, jpath)
    hyper = _field(doc, "hyperparameters", dict, jpath)
    meta = _field(doc, "metadata", dict, jpath)

    try:
        with np.load(npath, allow_pickle=False) as z:
            raw = {name: z[name] for name in z.files}
    except FileNotFoundError:
        raise ModelError(f"{npath}: array file not found (it goes with {jpath.name})") from None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as e:
        raise ModelError(f"{npath}: cannot read the arrays (truncated or not an NPZ?): {e}") from e

    missing = sorted(set(manifest) - set(raw))
    extra = sorted(set(raw) - set(manifest))
    if missing:
        raise ModelError(f"{npath}: array {missing[0]!r} listed in {jpath.name} is missing")
    if extra:
        raise ModelError(f"{npath}: array {extra[0]!r} is not listed in {jpath.name}")
    arrays: dict[str, NDArray[Any]] = {}
    for name, entry in manifest.items():
        a = raw[name]
        where = f"{jpath}: arrays.{name}"
        if not isinstance(entry, dict):
            raise ModelError(f"{where}: manifest entry is not an object")
        shape, dtype, sha = entry.get("shape"), entry.get("dtype"), entry.get("sha256")
        if not isinstance(shape, list) or not isinstance(dtype, str) or not isinstance(sha, str):
            raise ModelError(f"{where}: manifest entry needs shape, dtype and sha256")
        if dtype not in _DTYPES or a.dtype.name != dtype:
            raise ModelError(f"{where}: dtype is {a.dtype.name} in {npath.name}, manifest {dtype}")
        if list(a.shape) != shape:
            raise ModelError(f"{where}: shape is {list(a.shape)} in {npath.name}, manifest {shape}")
        if _digest(a) != sha:
            raise ModelError(f"{where}: SHA-256 mismatch, {npath.name} was modified or corrupted")
        if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
            raise ModelError(f"{where}: holds NaN or infinite values")
        arrays[name] = a
    sk = doc.get("sklearn_version")
    mv = doc.get("manipret_version")
    return ModelFile(
        kind=got_kind,
        arrays=arrays,
        hyperparameters=hyper,
        metadata=meta,
        sklearn_version=sk if isinstance(sk, str) else None,
        manipret_version=mv if isinstance(mv, str) else None,
        path=jpath,
    )
