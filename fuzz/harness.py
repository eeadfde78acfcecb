"""One harness per reader: ``TARGETS[name](data: bytes)`` feeds ``data`` to the reader.

A harness returns normally when the reader accepted the input or refused it with a
:class:`~manipret.ManipretError` (and, for an accepted input, the result passed its checks:
e.g. a BVH that loads also saves and loads again). Anything else (another exception, a
MemoryError from the address-space cap, a hang) is a finding: it propagates, so that atheris
reports it and keeps the input.

:class:`Stats` counts inputs, accepted, refused and the slowest input; ``fuzz.run`` writes the
counts to a JSON file that ``python3 -m fuzz`` reads when the run ends.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import struct
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from manipret.errors import ManipretError

__all__ = ["TARGETS", "Stats", "MESH_FORMATS", "pack_model", "BOX_OBJ"]

_TMP = Path(
    tempfile.mkdtemp(prefix="manipret-fuzz-", dir="/dev/shm" if os.path.isdir("/dev/shm") else None)
)

BOX_OBJ = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\nv 1 1 1\nv 0 1 1\n" \
    "f 1 2 3\nf 1 3 4\nf 5 6 7\nf 5 7 8\nf 1 2 6\nf 1 6 5\nf 4 3 7\nf 4 7 8\n"  # fmt: skip

#: Mesh file suffixes the mesh harness picks from with the input's first byte.
MESH_FORMATS = (".obj", ".ply", ".stl", ".off", ".glb")


@dataclass
class Stats:
    target: str = ""
    inputs: int = 0
    accepted: int = 0
    refused: int = 0  # a ManipretError
    slowest_s: float = 0.0
    largest_input: int = 0

    def save(self, path: str | None) -> None:
        if path:
            tmp = f"{path}.tmp"
            with open(tmp, "w") as f:
                json.dump(asdict(self), f)
            os.replace(tmp, path)


STATS = Stats()


def _write(name: str, data: bytes) -> Path:
    p = _TMP / name
    p.write_bytes(data)
    return p


def bvh(data: bytes) -> None:
    """``load_bvh`` on the bytes; an accepted file must save and load back alike."""
    from manipret.io.bvh import load_bvh, save_bvh

    p = _write("in.bvh", data)
    require = bool(data[:1]) and data[0] % 2 == 0
    with _quiet():
        try:
            m = load_bvh(p, require_roles=require)
        except ManipretError:
            STATS.refused += 1
            return
        out = _TMP / "out.bvh"
        save_bvh(m, out)
        back = load_bvh(out, require_roles=False)
    if back.skeleton.names != m.skeleton.names or len(back) != len(m):
        raise AssertionError("save_bvh → load_bvh changed the joints or the frame count")
    STATS.accepted += 1


def _scene_folder() -> Path:
    d = _TMP / "scene"
    if not d.is_dir():
        d.mkdir()
        (d / "box.obj").write_text(BOX_OBJ)
    return d


def scene(data: bytes) -> None:
    """``Scene.from_file`` on the bytes as a scene JSON beside a valid box mesh ``box.obj``."""
    from manipret.scene.scene import Scene

    p = _scene_folder() / "s.json"
    p.write_bytes(data)
    with _quiet():
        try:
            s = Scene.from_file(p)
        except ManipretError:
            STATS.refused += 1
            return
    if not all(np.isfinite(part.vertices).all() for part in s.parts):
        raise AssertionError("a loaded scene has non-finite vertices")
    STATS.accepted += 1


def mesh(data: bytes) -> None:
    """The bytes after the first as a mesh file (format by the first byte) of a one-part scene."""
    from manipret.scene.scene import Scene

    if not data:
        STATS.refused += 1  # nothing to read: counts as refused
        return
    suffix = MESH_FORMATS[data[0] % len(MESH_FORMATS)]
    d = _scene_folder()
    (d / f"m{suffix}").write_bytes(data[1:])
    p = d / f"mesh{suffix}.json"
    if not p.exists():
        p.write_text(
            json.dumps(
                {"floor": None, "parts": [{"name": "m", "role": "other", "mesh": f"m{suffix}"}]}
            )
        )
    with _quiet():
        try:
            s = Scene.from_file(p)
        except ManipretError:
            STATS.refused += 1
            return
        hits = s.raycast(np.zeros((1, 3), np.float32), np.array([[0, 1, 0]], np.float32))
    if len(hits) != 1:
        raise AssertionError("raycast on a loaded mesh")
    STATS.accepted += 1


def pack_model(json_bytes: bytes, npz_bytes: bytes) -> bytes:
    """A model input: 4-byte little-endian length of the JSON, the JSON, the NPZ."""
    return struct.pack("<I", len(json_bytes)) + json_bytes + npz_bytes


def model(data: bytes) -> None:
    """A model file pair (see :func:`pack_model`) through ``load_model`` and both estimators'
    ``load``; a loaded estimator must predict finite values or refuse."""
    from manipret.classify.classifier import ManipulationClassifier
    from manipret.io.models import load_model
    from manipret.refpose.regressor import ReferencePoseRegressor

    if len(data) < 4:
        STATS.refused += 1  # no JSON length: counts as refused
        return
    n = struct.unpack("<I", data[:4])[0]
    _write("m.json", data[4 : 4 + n])
    _write("m.npz", data[4 + n :])
    stem = _TMP / "m"
    accepted = False
    with _quiet():
        try:
            load_model(stem)
        except ManipretError:
            STATS.refused += 1
            return
        for cls in (ManipulationClassifier, ReferencePoseRegressor):
            try:
                est = cls.load(stem)
            except ManipretError:
                continue
            accepted = True
            try:
                n_in = getattr(est, "n_inputs", 3)
                x = np.linspace(-1, 1, 4 * n_in).reshape(4, n_in)
                y = (
                    est.decision_function(x)
                    if hasattr(est, "decision_function")
                    else est.predict(x)
                )
            except ManipretError:
                continue
            if not np.isfinite(np.asarray(y, dtype=float)).all():
                raise AssertionError(
                    f"{cls.__name__} loaded from a file predicts non-finite values"
                )
    STATS.accepted += accepted
    STATS.refused += not accepted


def cli(data: bytes) -> None:
    """The bytes as an argument list (split at NUL bytes) for the CLI parser, then the checks
    that run before any work (scene names, output paths inside a scratch folder)."""
    from manipret.cli import _parser
    from manipret.cli_args import check_outputs, check_scene_arg

    argv = data.decode("utf-8", "replace").split("\0")
    with _quiet():
        try:
            args = _parser().parse_args(argv)
        except SystemExit:  # usage error (2) or --help/--version (0)
            STATS.refused += 1
            return
        try:
            for opt in ("source", "target", "scene"):
                if isinstance(getattr(args, opt, None), str):
                    check_scene_arg(getattr(args, opt), "--" + opt)
            outs = {k: getattr(args, k, None) for k in ("output", "report", "glb", "render")}
            if all(v is None or _relative(v) for v in outs.values()):
                with contextlib.chdir(_scratch()):
                    check_outputs(**outs)
        except ManipretError:
            STATS.refused += 1
            return
    STATS.accepted += 1


def _relative(v: str) -> bool:
    return not os.path.isabs(v) and ".." not in v and "\0" not in v


def _scratch() -> Path:
    d = _TMP / "cwd"
    d.mkdir(exist_ok=True)
    return d


@contextlib.contextmanager
def _quiet():
    import warnings

    with (
        warnings.catch_warnings(),
        contextlib.redirect_stdout(io.StringIO()),
        contextlib.redirect_stderr(io.StringIO()),
    ):
        warnings.simplefilter("ignore")
        yield


TARGETS: dict[str, Callable[[bytes], None]] = {
    "bvh": bvh,
    "scene": scene,
    "mesh": mesh,
    "model": model,
    "cli": cli,
}


def run_one(target: str, data: bytes) -> None:
    """Run one input through ``target``, counting it (the timing includes refusals)."""
    t0 = time.perf_counter()
    STATS.target = target
    STATS.inputs += 1
    STATS.largest_input = max(STATS.largest_input, len(data))
    try:
        TARGETS[target](data)
    finally:
        STATS.slowest_s = max(STATS.slowest_s, time.perf_counter() - t0)
