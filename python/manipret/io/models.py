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
import math
import os
import struct
import tokenize
import zipfile
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from manipret.errors import ModelError
from manipret.io.atomic import atomic_write
from manipret.io.jsonfile import read_json

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "ModelFile",
    "model_paths",
    "default_model_path",
    "save_model",
    "load_model",
    "MAX_ARRAY_BYTES",
]

FORMAT_NAME = "manipret-model"
FORMAT_VERSION = 1
# Only plain numeric arrays are stored.
_DTYPES = ("float64", "float32", "int64", "int32", "bool")

#: The arrays of one model may hold at most this many bytes (decompressed), checked against
#: the manifest before the NPZ is decompressed.
MAX_ARRAY_BYTES = 256 * 2**20
_MAX_NPY_HEADER = 10_000
# What a damaged NPZ can raise from zipfile, zlib and numpy's header parser.
_NPZ_ERRORS = (
    OSError,
    ValueError,
    EOFError,
    KeyError,
    zipfile.BadZipFile,
    zlib.error,
    NotImplementedError,
    RuntimeError,
    SyntaxError,
    tokenize.TokenError,
    struct.error,
    OverflowError,
)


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
    doc = read_json(jpath, ModelError, str(jpath), "model file")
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
    specs = _manifest(manifest, jpath)
    arrays = _read_arrays(npath, jpath, specs)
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


def _manifest(
    manifest: Mapping[str, Any], jpath: Path
) -> dict[str, tuple[tuple[int, ...], str, str]]:
    """``name → (shape, dtype, sha256)`` from the manifest, checked, with the total size capped
    at :data:`MAX_ARRAY_BYTES` before anything is decompressed."""
    out: dict[str, tuple[tuple[int, ...], str, str]] = {}
    total = 0
    for name, entry in manifest.items():
        where = f"{jpath}: arrays.{name}"
        if not isinstance(entry, dict):
            raise ModelError(f"{where}: manifest entry is not an object")
        shape, dtype, sha = entry.get("shape"), entry.get("dtype"), entry.get("sha256")
        if not isinstance(shape, list) or not isinstance(dtype, str) or not isinstance(sha, str):
            raise ModelError(f"{where}: manifest entry needs shape, dtype and sha256")
        if len(shape) > 8 or not all(
            isinstance(n, int) and not isinstance(n, bool) and 0 <= n <= MAX_ARRAY_BYTES
            for n in shape
        ):
            raise ModelError(f"{where}: shape {shape!r} is not a list of at most 8 sizes")
        if dtype not in _DTYPES:
            raise ModelError(f"{where}: dtype {dtype!r} is not one of {_DTYPES}")
        total += math.prod(shape) * np.dtype(dtype).itemsize
        if total > MAX_ARRAY_BYTES:
            raise ModelError(
                f"{where}: the arrays add up to more than {MAX_ARRAY_BYTES} bytes, the limit"
            )
        out[name] = (tuple(shape), dtype, sha)
    return out


def _read_arrays(
    npath: Path, jpath: Path, specs: Mapping[str, tuple[tuple[int, ...], str, str]]
) -> dict[str, NDArray[Any]]:
    """The arrays of the NPZ, each checked against its manifest entry (declared size and NPY
    header before its data is decompressed, then the SHA-256 and finiteness)."""
    try:
        with zipfile.ZipFile(npath) as z:
            infos = {i.filename: i for i in z.infolist()}
            names = {n[: -len(".npy")] for n in infos if n.endswith(".npy")}
            if len(names) != len(infos):
                odd = sorted(n for n in infos if not n.endswith(".npy"))[0]
                raise ModelError(f"{npath}: member {odd!r} is not an .npy array")
            missing, extra = sorted(set(specs) - names), sorted(names - set(specs))
            if missing:
                raise ModelError(f"{npath}: array {missing[0]!r} listed in {jpath.name} is missing")
            if extra:
                raise ModelError(f"{npath}: array {extra[0]!r} is not listed in {jpath.name}")
            return {
                name: _read_array(z, infos[name + ".npy"], spec, npath, f"{jpath}: arrays.{name}")
                for name, spec in specs.items()
            }
    except FileNotFoundError:
        raise ModelError(f"{npath}: array file not found (it goes with {jpath.name})") from None
    except _NPZ_ERRORS as e:
        raise ModelError(
            f"{npath}: cannot read the arrays (truncated or not an NPZ?): {type(e).__name__}: {e}"
        ) from None


def _read_array(
    z: zipfile.ZipFile,
    info: zipfile.ZipInfo,
    spec: tuple[tuple[int, ...], str, str],
    npath: Path,
    where: str,
) -> NDArray[Any]:
    shape, dtype, sha = spec
    nbytes = math.prod(shape) * np.dtype(dtype).itemsize
    if info.file_size > nbytes + _MAX_NPY_HEADER:
        raise ModelError(
            f"{where}: {info.file_size} bytes in {npath.name}, the manifest's {shape} {dtype} "
            f"needs {nbytes}"
        )
    with z.open(info) as f:
        version = np.lib.format.read_magic(f)
        if version == (1, 0):
            header = np.lib.format.read_array_header_1_0
        elif version == (2, 0):
            header = np.lib.format.read_array_header_2_0
        else:
            raise ModelError(f"{where}: unknown NPY format version {version}")
        hshape, fortran, hdtype = header(f, max_header_size=_MAX_NPY_HEADER)
        if hdtype.hasobject or hdtype.name != dtype or hdtype.byteorder == ">":
            raise ModelError(f"{where}: dtype is {hdtype} in {npath.name}, manifest {dtype}")
        if tuple(hshape) != shape:
            raise ModelError(
                f"{where}: shape is {list(hshape)} in {npath.name}, manifest {list(shape)}"
            )
        data = f.read(nbytes + 1)
    if len(data) != nbytes:
        raise ModelError(f"{where}: {len(data)} data bytes in {npath.name}, expected {nbytes}")
    a = np.frombuffer(data, dtype=hdtype).reshape(shape, order="F" if fortran else "C")
    a = np.ascontiguousarray(a).copy()
    if _digest(a) != sha:
        raise ModelError(f"{where}: SHA-256 mismatch, {npath.name} was modified or corrupted")
    if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
        raise ModelError(f"{where}: holds NaN or infinite values")
    return a
