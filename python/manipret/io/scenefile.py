"""Scene files (JSON + meshes): reading with every check, and writing.

The schema is in :mod:`manipret.scene.scene`. Reading a file from a stranger is safe: the
JSON is size- and depth-capped (:func:`manipret.io.jsonfile.read_json`), mesh files must lie
inside the *mesh root* (the scene file's folder unless the caller allows another, see
:func:`read_scene`), are at most :data:`MAX_MESH_BYTES`, and every coordinate must stay within
:data:`manipret.constants.MAX_COORDINATE` metres after units and scale. Every problem raises
:class:`~manipret.SceneError` naming the file, the part and the field.
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from manipret.constants import MAX_COORDINATE
from manipret.errors import SceneError
from manipret.io.atomic import atomic_write
from manipret.io.jsonfile import read_json
from manipret.scene.scene import ROLES, UNITS, Part, Scene, data_path

__all__ = ["read_scene", "write_scene", "MAX_MESH_BYTES", "MAX_PARTS"]

#: Mesh files larger than this (bytes) are refused unread.
MAX_MESH_BYTES = 256 * 2**20

#: A scene with more parts than this is refused.
MAX_PARTS = 1_000

_TOP_KEYS = {"name", "units", "up", "floor", "parts", "description"}
_PART_KEYS = {"name", "role", "mesh", "position", "yaw_deg", "scale", "task_plane", "description"}
_MAX_PATH = 4096

Fail = Callable[..., SceneError]


def _is_num(x: object) -> bool:
    if not isinstance(x, int | float) or isinstance(x, bool):
        return False
    try:
        return math.isfinite(x)
    except OverflowError:  # an int beyond float range
        return False


def _within(x: object, limit: float) -> bool:
    return _is_num(x) and abs(float(x)) <= limit  # type: ignore[arg-type]


def default_mesh_root(path: Path) -> Path:
    """The folder mesh paths of scene file ``path`` must stay in: the file's own folder, or
    the package's data folder for the scenes shipped with manipret."""
    data = data_path().resolve()
    folder = path.resolve().parent
    return data if folder.is_relative_to(data) else folder


def read_scene(path: Path, mesh_root: str | os.PathLike[str] | None = None) -> Scene:
    """Read and check a scene file.

    mesh_root : the folder every mesh path must resolve into (after ``..`` and symbolic
        links); ``None`` = :func:`default_mesh_root`. A mesh outside it is refused before the
        file system is asked whether it exists, so the error reveals nothing about other files.
    """
    src = f"scene file '{path}'"

    def fail(msg: str, part: str | None = None, fld: str | None = None) -> SceneError:
        where = src + (f": part {part!r}" if part is not None else "")
        where += f": field {fld!r}" if fld is not None else ""
        return SceneError(f"{where}: {msg}")

    try:
        is_file = path.is_file()
    except (OSError, ValueError) as e:  # a name too long, a NUL byte
        raise fail(f"unusable path: {e}") from None
    if not is_file:
        raise fail("file not found")
    root = Path(mesh_root).resolve() if mesh_root is not None else default_mesh_root(path)
    doc = read_json(path, SceneError, src)
    if not isinstance(doc, dict):
        raise fail(f"expected a JSON object at the top, got {type(doc).__name__}")
    extra = set(doc) - _TOP_KEYS
    if extra:
        raise fail(f"unknown keys {sorted(extra)}; expected some of {sorted(_TOP_KEYS)}")
    units = doc.get("units", "m")
    if not isinstance(units, str) or units not in UNITS:
        raise fail(f"unknown unit {units!r}; expected one of {list(UNITS)}", fld="units")
    scale_m = UNITS[units]
    up = doc.get("up", "y")
    if not isinstance(up, str) or up not in ("y", "z"):
        raise fail(f"unknown up axis {up!r}; expected 'y' or 'z'", fld="up")
    floor = doc.get("floor", 0.0)
    if floor is not None and not _within(floor, MAX_COORDINATE / scale_m):
        raise fail(f"expected a number within ±{MAX_COORDINATE:g} m or null", fld="floor")
    name = doc.get("name", path.stem)
    if not isinstance(name, str):
        raise fail(f"expected a string, got {_short(name)}", fld="name")
    plist = doc.get("parts")
    if not isinstance(plist, list) or not plist:
        raise fail(f"expected a non-empty list of parts, got {_short(plist)}", fld="parts")
    if len(plist) > MAX_PARTS:
        raise fail(f"{len(plist)} parts, more than {MAX_PARTS}", fld="parts")
    parts = [_read_part(k, spec, path, root, scale_m, up, fail) for k, spec in enumerate(plist)]
    try:
        floor_m = None if floor is None else float(floor) * scale_m
        scene = Scene(parts, floor=floor_m, name=name, path=str(path))
        scene.validate()
    except SceneError as e:
        raise SceneError(f"{src}: {e}") from None
    return scene


def _short(x: object) -> str:
    r = repr(x)
    return r if len(r) <= 80 else r[:77] + "..."


def _to_y_up(a: NDArray[np.float64], up: str) -> NDArray[np.float64]:
    # Z up (x right, y forward) → Y up: (x, y, z) ↦ (x, z, -y); a rotation, so yaw keeps its sign.
    return a if up == "y" else np.stack([a[..., 0], a[..., 2], -a[..., 1]], axis=-1)


def _read_part(
    k: int, spec: object, path: Path, root: Path, scale_m: float, up: str, fail: Fail
) -> Part:
    if not isinstance(spec, dict):
        raise fail(f"parts[{k}] must be an object, got {_short(spec)}", fld="parts")
    pname = spec.get("name")
    if not isinstance(pname, str) or not pname:
        raise fail(f"expected a non-empty string, got {_short(pname)}", part=f"#{k}", fld="name")
    extra = set(spec) - _PART_KEYS
    if extra:
        raise fail(
            f"unknown keys {sorted(extra)}; expected some of {sorted(_PART_KEYS)}", part=pname
        )
    role = spec.get("role")
    if not isinstance(role, str) or role not in ROLES:
        raise fail(f"unknown role {_short(role)}; expected one of {ROLES}", part=pname, fld="role")
    lim = MAX_COORDINATE / scale_m
    pos = spec.get("position", [0, 0, 0])
    if not (isinstance(pos, list) and len(pos) == 3 and all(_within(x, lim) for x in pos)):
        raise fail(
            f"expected 3 numbers within ±{MAX_COORDINATE:g} m, got {_short(pos)}",
            part=pname,
            fld="position",
        )
    yaw = spec.get("yaw_deg", 0.0)
    if not _within(yaw, 1e6):
        raise fail(f"expected a number within ±1e6, got {_short(yaw)}", part=pname, fld="yaw_deg")
    sc = spec.get("scale", 1.0)
    if _is_num(sc):
        scale3 = np.full(3, float(sc))
    elif isinstance(sc, list) and len(sc) == 3 and all(_is_num(x) for x in sc):
        scale3 = np.array(sc, dtype=np.float64)
    else:
        raise fail(f"expected a number or 3 numbers, got {_short(sc)}", part=pname, fld="scale")
    if np.any(scale3 == 0):
        raise fail(f"scale must be non-zero, got {_short(sc)}", part=pname, fld="scale")
    mpath = _mesh_path(spec.get("mesh"), path, root, pname, fail)
    v, f = _load_mesh(mpath, pname, fail)
    if np.any(scale3 < 0) and np.prod(np.sign(scale3)) < 0:
        f = f[:, ::-1]  # a mirror flips the winding; keep normals outward
    c, s = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
    rot_y = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    with np.errstate(over="ignore", invalid="ignore"):
        world = (
            _to_y_up(v * scale3, up) @ rot_y.T + _to_y_up(np.array(pos, dtype=np.float64), up)
        ) * scale_m
    big = ~(np.abs(world) <= MAX_COORDINATE).all(axis=1)
    if big.any():
        raise fail(
            f"{mpath.name}: {int(big.sum())} vertices lie beyond ±{MAX_COORDINATE:g} m after "
            f"units, scale and position (first: vertex {int(np.flatnonzero(big)[0])})",
            part=pname,
            fld="mesh",
        )
    tp_m = _task_plane(spec.get("task_plane"), pname, scale_m, up, fail)
    try:
        return Part(pname, role, world, f, task_plane=tp_m)
    except SceneError as e:
        raise fail(str(e)) from None


def _mesh_path(mrel: object, path: Path, root: Path, pname: str, fail: Fail) -> Path:
    if not isinstance(mrel, str) or not mrel:
        raise fail(f"expected a mesh file path, got {_short(mrel)}", part=pname, fld="mesh")
    if "\0" in mrel or len(mrel) > _MAX_PATH or any(len(c) > 255 for c in re.split(r"[/\\]", mrel)):
        raise fail(
            f"unusable mesh path {_short(mrel)} (a NUL byte, a name over 255 characters or a "
            f"path over {_MAX_PATH})",
            part=pname,
            fld="mesh",
        )
    try:
        mpath = (path.parent / mrel).resolve()
        inside = mpath.is_relative_to(root)
    except (OSError, ValueError, RuntimeError) as e:
        raise fail(f"unusable mesh path {_short(mrel)}: {e}", part=pname, fld="mesh") from None
    if not inside:
        raise fail(
            f"mesh path {_short(mrel)} leads outside the mesh root {str(root)!r}; meshes must lie "
            "in the scene file's folder unless allowed (API: Scene.from_file(path, "
            "mesh_root=...); CLI: --mesh-root DIR)",
            part=pname,
            fld="mesh",
        )
    try:
        ok = mpath.is_file()
    except (OSError, ValueError):
        ok = False
    if not ok:
        raise fail(f"mesh file not found: {mpath}", part=pname, fld="mesh")
    return mpath


def _task_plane(
    tp: object, pname: str, scale_m: float, up: str, fail: Fail
) -> dict[str, ArrayLike] | None:
    if tp is None:
        return None
    if not isinstance(tp, dict) or set(tp) != {"point", "normal"}:
        raise fail(
            "expected {'point': [x, y, z], 'normal': [x, y, z]}", part=pname, fld="task_plane"
        )
    lim = MAX_COORDINATE / scale_m
    for key in ("point", "normal"):
        val = tp[key]
        if not (isinstance(val, list) and len(val) == 3 and all(_within(x, lim) for x in val)):
            raise fail(
                f"{key}: expected 3 numbers within ±{MAX_COORDINATE:g} m, got {_short(val)}",
                part=pname,
                fld="task_plane",
            )
    return {
        "point": _to_y_up(np.array(tp["point"], dtype=np.float64), up) * scale_m,
        "normal": _to_y_up(np.array(tp["normal"], dtype=np.float64), up),
    }


def _load_mesh(path: Path, part: str, fail_: Fail) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    import trimesh

    def fail(msg: str) -> SceneError:
        return fail_(f"{path.name}: {msg}", part=part, fld="mesh")

    try:
        size = path.stat().st_size
    except OSError as e:
        raise fail(f"cannot read mesh: {e.strerror or e}") from None
    if size > MAX_MESH_BYTES:
        raise fail(f"{size} bytes, more than the {MAX_MESH_BYTES} a mesh file may have")
    kwargs: dict[str, Any] = {"force": "mesh", "process": False}
    if path.suffix.lower() == ".obj":
        kwargs["skip_materials"] = True  # geometry only: no texture decoding
    try:
        with np.errstate(all="ignore"):
            mesh = trimesh.load(str(path), **kwargs)
            v = np.asarray(getattr(mesh, "vertices", np.zeros((0, 3))), dtype=np.float64)
            f = np.asarray(getattr(mesh, "faces", np.zeros((0, 3))), dtype=np.int64)
    except Exception as e:  # trimesh raises many kinds on a bad file
        raise fail(f"cannot read mesh: {type(e).__name__}: {str(e)[:200]}") from None
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
        raise fail(
            f"vertices {v.shape} and faces {f.shape}; expected (V, 3) and (T, 3) (a 'v' line "
            "with fewer than 3 numbers?)"
        )
    if len(v) == 0 or len(f) == 0:
        raise fail(f"empty mesh ({len(v)} vertices, {len(f)} faces)")
    bad = ~np.isfinite(v).all(axis=1)
    if bad.any():
        raise fail(f"{int(bad.sum())} vertices are NaN or infinite")
    return v, f


# -- writing ---------------------------------------------------------------------------------


def write_scene(scene: Scene, path: Path) -> None:
    """Write ``scene`` as JSON with one binary PLY per part (see :meth:`Scene.to_file`)."""
    import trimesh

    mesh_dir = f"{path.stem}_meshes"
    entries = []
    for i, p in enumerate(scene.parts):
        if scene.has_auto_floor and p.name == "floor":
            continue
        safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", p.name)[:40]
        rel = f"{mesh_dir}/{i:02d}_{safe}.ply"
        tm = trimesh.Trimesh(p.vertices.astype(np.float64), p.faces, process=False)
        blob = tm.export(file_type="ply", encoding="binary")
        assert isinstance(blob, bytes)
        (path.parent / rel).parent.mkdir(parents=True, exist_ok=True)
        with atomic_write(path.parent / rel, "wb") as fh:
            fh.write(blob)
        e: dict[str, Any] = {"name": p.name, "role": p.role, "mesh": rel}
        if p.task_plane is not None:
            e["task_plane"] = {k: [float(x) for x in p.task_plane[k]] for k in ("point", "normal")}
        entries.append(e)
    doc = {"name": scene.name, "units": "m", "up": "y", "floor": scene.floor, "parts": entries}
    with atomic_write(path, "wb") as fh:
        fh.write((json.dumps(doc, indent=1) + "\n").encode("utf-8"))
