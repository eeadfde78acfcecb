"""Furniture scenes: named parts, each a triangle mesh with a role, and the geometric queries.

Roles: ``task`` (desk, table: where manipulation happens), ``support`` (chair, stool, sofa,
floor: what carries the body), ``other``. All geometry is in metres, Y up, in world space.

Queries (ray casting, closest points; :mod:`manipret.scene.queries`) run in the Rust core on
one BVH per part, over the whole scene (:meth:`Scene.raycast`) or one part alone
(:meth:`Part.raycast`); the BVHs are built lazily on the first query and rebuilt when the list
of parts (or a part's arrays) is replaced. Part arrays are read-only so that they cannot change
under a built BVH. The analysis (task plane, support regions: :mod:`manipret.scene.regions`;
sample points: :mod:`manipret.scene.samples`) is offered as cached methods; it imports this
module for annotations only.

Scene files (JSON)::

    {"name": "office", "units": "cm", "up": "y", "floor": 0.0,
     "parts": [
       {"name": "desk", "role": "task", "mesh": "lbDesk/lbDesk.obj",
        "position": [0, 0, 75], "yaw_deg": 180, "scale": 1,
        "task_plane": {"point": [0, 72.1, 75], "normal": [0, 1, 0]}}]}

``units`` m, cm, mm or in (default m) applies to meshes, positions, floor and task-plane
points; ``up`` y or z (default y); ``floor`` the floor height in scene units, or null for no
floor. Per part, the mesh (any format trimesh reads; a path relative to the JSON file) is
scaled (a number or three per-axis factors), turned by ``yaw_deg`` about the up axis
(counter-clockwise seen from above) and moved to ``position``. A ``task_plane`` override is
given in scene coordinates (units and up axis of the file).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from manipret import kernels
from manipret._core import CoreScene
from manipret.errors import SceneError
from manipret.scene import regions, samples
from manipret.scene.queries import ClosestPoints, RayHits, closest_points, raycast
from manipret.scene.regions import SupportRegions, TaskPlane
from manipret.scene.samples import SamplePoints

__all__ = [
    "ROLES",
    "UNITS",
    "Part",
    "Scene",
    "RayHits",
    "ClosestPoints",
    "data_path",
    "bundled_scene",
    "bundled_scene_names",
]

#: The roles a part can have.
ROLES: tuple[str, ...] = ("task", "support", "other")

#: Scene units and their length in metres.
UNITS: dict[str, float] = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254}

#: Side of the automatic floor quad, metres, centred under the scene.
FLOOR_SIZE = 20.0

_T = TypeVar("_T")

_DATA = Path(__file__).resolve().parents[1] / "data"


def data_path(*parts: str) -> Path:
    """Path of a file shipped in ``manipret/data`` (e.g. ``data_path("scenes", "office.json")``)."""
    return _DATA.joinpath(*parts)


def bundled_scene_names() -> list[str]:
    """Names of the scenes shipped with the package (``office``, ``drafting``, …)."""
    return sorted(p.stem for p in data_path("scenes").glob("*.json"))


def bundled_scene(name: str) -> Scene:
    """Load a bundled scene by name (see :func:`bundled_scene_names`)."""
    path = data_path("scenes", f"{name}.json")
    if not path.is_file():
        raise SceneError(f"no bundled scene {name!r}; available: {bundled_scene_names()}")
    return Scene.from_file(path)


def _frozen(a: NDArray[Any]) -> NDArray[Any]:
    a.flags.writeable = False
    return a


class Part:
    """One named piece of furniture: a triangle mesh in world space (metres, Y up).

    ``Part(name, role, vertices, faces)`` or ``Part(name, role, mesh)`` where ``mesh`` is a
    ``trimesh.Trimesh`` or a ``(vertices, faces)`` pair. ``transform`` (4, 4), if given, is
    applied once to the vertices (column vectors, metres); the part then stores world
    coordinates and ``transform`` is not kept.

    Attributes
    ----------
    name : unique within the scene (``"floor"`` is the floor plane).
    role : one of :data:`ROLES`.
    vertices : (V, 3) float32, world coordinates, metres; read-only.
    faces : (T, 3) int32, indices into ``vertices``, counter-clockwise seen from outside; read-only.
    task_plane : optional ``{"point": (3,), "normal": (3,)}`` override of task-plane detection
        (float64, metres, unit normal).
    """

    name: str
    role: str
    vertices: NDArray[np.float32]
    faces: NDArray[np.int32]
    task_plane: dict[str, NDArray[np.float64]] | None

    def __init__(
        self,
        name: str,
        role: str,
        vertices: ArrayLike | Any,
        faces: ArrayLike | None = None,
        task_plane: dict[str, ArrayLike] | None = None,
        transform: ArrayLike | None = None,
    ) -> None:
        if not isinstance(name, str) or not name:
            raise SceneError(f"part {name!r}: field 'name': expected a non-empty string")
        self.name = name
        if role not in ROLES:
            raise SceneError(
                f"part {name!r}: field 'role': unknown role {role!r}; expected one of {ROLES}"
            )
        self.role = role
        if faces is None:
            vertices, faces = _unpack_mesh(name, vertices)
        where = f"part {name!r}: field 'mesh'"
        try:
            v = np.array(vertices, dtype=np.float64)
            f = np.array(faces)
        except (TypeError, ValueError) as e:
            raise SceneError(f"{where}: not numeric arrays ({e})") from None
        if v.ndim != 2 or v.shape[1] != 3 or len(v) == 0:
            raise SceneError(f"{where}: vertices must be (V, 3) with V > 0, got {v.shape}")
        if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
            raise SceneError(
                f"{where}: faces must be (T, 3) with T > 0 (empty mesh?), got {f.shape}"
            )
        if not np.issubdtype(f.dtype, np.integer):
            raise SceneError(f"{where}: faces must be integers, got {f.dtype}")
        if transform is not None:
            m = np.asarray(transform, dtype=np.float64)
            if m.shape != (4, 4) or not np.all(np.isfinite(m)):
                raise SceneError(
                    f"part {name!r}: field 'transform': expected a finite (4, 4) matrix"
                )
            v = v @ m[:3, :3].T + m[:3, 3]
        bad = ~(np.abs(v) <= np.finfo(np.float32).max).all(axis=1)  # NaN, Inf, float32 overflow
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise SceneError(
                f"{where}: {int(bad.sum())} vertices are NaN or infinite (first: {i}: {v[i]})"
            )
        if f.min() < 0 or f.max() >= len(v):
            raise SceneError(f"{where}: face indices out of range 0..{len(v) - 1}")
        v32 = np.ascontiguousarray(v, dtype=np.float32)
        f32 = np.ascontiguousarray(f, dtype=np.int32)
        tri = v32[f32].astype(np.float64)
        area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        if not np.any(area2 > 0):
            raise SceneError(f"{where}: degenerate mesh: all {len(f32)} triangles have zero area")
        self.vertices = _frozen(v32)
        self.faces = _frozen(f32)
        self.task_plane = _task_plane(name, task_plane)
        self._core: Any = None
        self._core_key: tuple[object, ...] = ()

    @classmethod
    def from_mesh(
        cls,
        name: str,
        role: str,
        mesh: Any,
        transform: ArrayLike | None = None,
        task_plane: dict[str, ArrayLike] | None = None,
    ) -> Part:
        """A part from a ``trimesh.Trimesh`` or a ``(vertices, faces)`` pair."""
        return cls(name, role, mesh, None, task_plane=task_plane, transform=transform)

    def to_trimesh(self) -> Any:
        """The part as a ``trimesh.Trimesh`` (float64 copy, not processed)."""
        import trimesh

        return trimesh.Trimesh(self.vertices.astype(np.float64), self.faces, process=False)

    @property
    def bounds(self) -> NDArray[np.float32]:
        """(2, 3) float32: minimum and maximum corner, metres."""
        return np.stack([self.vertices.min(axis=0), self.vertices.max(axis=0)])

    # -- part-level queries -------------------------------------------------------------

    @property
    def core(self) -> Any:
        """A :class:`manipret._core.CoreScene` of this part alone (its own BVH), built on the
        first part-level query and rebuilt when ``vertices`` or ``faces`` are replaced."""
        if kernels.is_reference():
            return kernels.core_of(self)
        if self._core is None or not (
            self._core_key[0] is self.vertices and self._core_key[1] is self.faces
        ):
            self._core = CoreScene([(self.name, self.vertices, self.faces)])
            self._core_key = (self.vertices, self.faces)
        return self._core

    def raycast(
        self, origins: ArrayLike, directions: ArrayLike, max_distance: float = math.inf
    ) -> RayHits:
        """First hit of each ray on this part alone, as :meth:`Scene.raycast` (``part`` is 0
        on a hit, -1 on a miss)."""
        return raycast(self.core, origins, directions, max_distance)

    def closest_points(self, points: ArrayLike) -> ClosestPoints:
        """Nearest point of this part's surface to each point, as :meth:`Scene.closest_points`
        (``part`` is 0, or -1 for a non-finite point)."""
        return closest_points(self.core, points)

    def __repr__(self) -> str:
        return (
            f"Part({self.name!r}, {self.role!r}, {len(self.vertices)} vertices, "
            f"{len(self.faces)} faces{', task_plane' if self.task_plane else ''})"
        )


def _unpack_mesh(name: str, mesh: Any) -> tuple[Any, Any]:
    if hasattr(mesh, "vertices") and hasattr(mesh, "faces"):
        return mesh.vertices, mesh.faces
    if isinstance(mesh, tuple | list) and len(mesh) == 2:
        return mesh[0], mesh[1]
    raise SceneError(
        f"part {name!r}: field 'mesh': expected a trimesh.Trimesh or a (vertices, faces) pair, "
        f"got {type(mesh).__name__}"
    )


def _task_plane(
    name: str, tp: dict[str, ArrayLike] | None
) -> dict[str, NDArray[np.float64]] | None:
    if tp is None:
        return None
    where = f"part {name!r}: field 'task_plane'"
    if not isinstance(tp, dict) or set(tp) != {"point", "normal"}:
        raise SceneError(f"{where}: expected {{'point': [x, y, z], 'normal': [x, y, z]}}")
    point = np.asarray(tp["point"], dtype=np.float64)
    normal = np.asarray(tp["normal"], dtype=np.float64)
    if point.shape != (3,) or normal.shape != (3,):
        raise SceneError(f"{where}: point and normal must have 3 components")
    length = float(np.linalg.norm(normal))
    if not (np.all(np.isfinite(point)) and math.isfinite(length) and length > 0):
        raise SceneError(f"{where}: point and normal must be finite, normal non-zero")
    return {"point": point, "normal": normal / length}


@dataclass(eq=False)
class Scene:
    """A set of parts. ``floor`` is the floor height in metres (``None``: no floor).

    With a floor and no part named ``"floor"``, a support part ``"floor"`` is appended: a
    :data:`FLOOR_SIZE` square quad at that height centred under the other parts, normal +Y.
    ``path``: the scene file it was read from (:meth:`from_file`), ``None`` for a scene made
    in code; for messages only, nothing is computed from it.
    """

    parts: Sequence[Part]
    floor: float | None = 0.0
    name: str = "scene"
    path: str | None = field(default=None, repr=False)
    _auto_floor: bool = field(default=False, init=False, repr=False)
    _core: Any = field(default=None, init=False, repr=False)
    _core_key: list[tuple[object, ...]] = field(default_factory=list, init=False, repr=False)
    # Derived data (task plane, support regions, …; see cached()) with the key it was computed for.
    _surface_cache: dict[Hashable, tuple[object, Any]] = field(
        default_factory=dict, init=False, repr=False
    )

    def __post_init__(self) -> None:
        self.parts = list(self.parts)
        for p in self.parts:
            if not isinstance(p, Part):
                raise SceneError(f"scene {self.name!r}: parts must be Part, got {type(p).__name__}")
        names = [p.name for p in self.parts]
        if len(set(names)) != len(names):
            raise SceneError(f"scene {self.name!r}: duplicate part names {names}")
        if self.floor is not None:
            if not isinstance(self.floor, int | float) or not math.isfinite(self.floor):
                raise SceneError(
                    f"scene {self.name!r}: field 'floor': expected a finite number or None"
                )
            self.floor = float(self.floor)
            if "floor" not in names:
                self.parts.append(self._floor_part(self.floor))
                self._auto_floor = True

    def _floor_part(self, height: float) -> Part:
        if self.parts:
            lo = np.min([p.vertices.min(axis=0) for p in self.parts], axis=0)
            hi = np.max([p.vertices.max(axis=0) for p in self.parts], axis=0)
            cx, cz = float(lo[0] + hi[0]) / 2, float(lo[2] + hi[2]) / 2
        else:
            cx = cz = 0.0
        h = FLOOR_SIZE / 2
        v = np.array(
            [
                [cx - h, height, cz - h],
                [cx + h, height, cz - h],
                [cx + h, height, cz + h],
                [cx - h, height, cz + h],
            ]
        )
        return Part("floor", "support", v, np.array([[0, 2, 1], [0, 3, 2]]))

    @property
    def has_auto_floor(self) -> bool:
        """The ``floor`` part was generated from :attr:`floor` (and is not written by to_file)."""
        return self._auto_floor and any(p.name == "floor" for p in self.parts)

    # -- lookup -------------------------------------------------------------------------

    def part_index(self, name: str) -> int:
        """Index of part ``name`` in ``parts``."""
        for i, p in enumerate(self.parts):
            if p.name == name:
                return i
        raise SceneError(f"scene {self.name!r}: no part named {name!r}")

    def parts_with_role(self, role: str) -> list[int]:
        """Indices of the parts that have ``role``."""
        return [i for i, p in enumerate(self.parts) if p.role == role]

    def validate(self) -> None:
        """Check that the scene can be analysed: a scene with a task part has a usable task
        plane (:func:`manipret.scene.regions.check_task_surface`; the plane found is cached).

        Raises
        ------
        SceneError
            naming the part and the field.
        """
        regions.check_task_surface(self)

    @property
    def bounds(self) -> NDArray[np.float32]:
        """(2, 3) float32 bounds of all parts except an automatic floor, metres."""
        ps = [p for p in self.parts if not (self.has_auto_floor and p.name == "floor")] or list(
            self.parts
        )
        return np.stack(
            [np.min([p.vertices.min(0) for p in ps], 0), np.max([p.vertices.max(0) for p in ps], 0)]
        )

    # -- geometry core ------------------------------------------------------------------

    @property
    def core(self) -> Any:
        """The built :class:`manipret._core.CoreScene` (one BVH per part), built on first use
        and rebuilt when ``parts`` or a part's arrays are replaced."""
        if kernels.is_reference():
            return kernels.core_of(self)
        key: list[tuple[object, ...]] = [(p, p.vertices, p.faces) for p in self.parts]
        same = len(key) == len(self._core_key) and all(
            all(a is b for a, b in zip(k1, k2, strict=True))
            for k1, k2 in zip(key, self._core_key, strict=True)
        )
        if self._core is None or not same:
            if not self.parts:
                raise SceneError(f"scene {self.name!r}: no parts to query")
            self._core = CoreScene([(p.name, p.vertices, p.faces) for p in self.parts])
            self._core_key = key
        return self._core

    def invalidate(self) -> None:
        """Drop the built BVHs and everything :meth:`cached` (the next query rebuilds them)."""
        self._core = None
        self._core_key = []
        self._surface_cache = {}

    def _surface_key(self) -> tuple[object, ...]:
        # What derived data depends on: the parts and their arrays (as for the BVHs), each
        # part's role and override (plain attributes, so compared by value), and the floor.
        parts = tuple(
            (
                p,
                p.vertices,
                p.faces,
                p.role,
                None
                if p.task_plane is None
                else tuple(tuple(float(x) for x in p.task_plane[k]) for k in ("point", "normal")),
            )
            for p in self.parts
        )
        return (parts, self.floor)

    def _same_key(self, a: tuple[object, ...], b: tuple[object, ...]) -> bool:
        pa, pb = a[0], b[0]
        assert isinstance(pa, tuple) and isinstance(pb, tuple)
        return (
            a[1] == b[1]
            and len(pa) == len(pb)
            and all(
                x[0] is y[0] and x[1] is y[1] and x[2] is y[2] and x[3:] == y[3:]
                for x, y in zip(pa, pb, strict=True)
            )
        )

    def cached(self, what: Hashable, compute: Callable[[], _T]) -> _T:
        """``compute()``, computed once per ``what`` and kept on the scene: derived data of
        its geometry (the task plane, support regions, a feature grid of the task surface…).
        Recomputed when the parts, their arrays, roles or ``task_plane`` overrides, or the
        floor change, or after :meth:`invalidate`."""
        key = self._surface_key()
        hit = self._surface_cache.get(what)
        if hit is not None and isinstance(hit[0], tuple) and self._same_key(hit[0], key):
            value: _T = hit[1]
            return value
        value = compute()
        self._surface_cache[what] = (key, value)
        return value

    def task_plane(self, *, _meshes_cache: Any = None) -> TaskPlane:
        """The work surface (see :func:`manipret.scene.regions.task_plane`): ``center``, ``normal``,
        ``polygon``, ``area``; :meth:`cached` on the scene.

        Raises
        ------
        SceneError
            no task part, or a task part with no usable upward surface.
        """
        return self.cached(
            "task_plane", lambda: regions.task_plane(self, _meshes_cache=_meshes_cache)
        )

    def support_regions(self) -> SupportRegions:
        """Seats, backrests and floor (see :func:`manipret.scene.regions.support_regions`),
        :meth:`cached` on the scene."""
        return self.cached("support_regions", lambda: regions.support_regions(self))

    def sample_points(self, count: int, seed: int = 0) -> SamplePoints:
        """``count`` seeded, area-even sample points on every part, with normal, tangent frame,
        part and region (see :func:`manipret.scene.samples.sample_points`)."""
        return samples.sample_points(self, count, seed)

    def closed_parts(self) -> list[bool]:
        """Per part: a closed, consistently oriented surface (vertices welded by position)."""
        return list(self.core.closed())

    def raycast(
        self, origins: ArrayLike, directions: ArrayLike, max_distance: float = math.inf
    ) -> RayHits:
        """First hit of each ray over all parts (watertight: no ray slips through a shared
        edge or vertex).

        Parameters
        ----------
        origins : (n, 3), metres.
        directions : (n, 3), need not be unit; zero or non-finite rays miss.
        max_distance : hits farther than this (metres, along the unit direction) are misses.
        """
        return raycast(self.core, origins, directions, max_distance)

    def closest_points(self, points: ArrayLike) -> ClosestPoints:
        """Nearest surface point of each point over all parts; see :class:`ClosestPoints`.

        Parameters
        ----------
        points : (n, 3), metres. Non-finite points get part -1 and infinite distance.
        """
        return closest_points(self.core, points)

    # -- files --------------------------------------------------------------------------

    @classmethod
    def from_file(
        cls, path: str | os.PathLike[str], *, mesh_root: str | os.PathLike[str] | None = None
    ) -> Scene:
        """Read a scene JSON file (schema in the module docstring); meshes relative to it.

        mesh_root : the folder mesh paths must resolve into (``None``: the scene file's own
            folder; the package's data folder for the bundled scenes). See
            :func:`manipret.io.scenefile.read_scene`.
        """
        from manipret.io.scenefile import read_scene  # io.scenefile builds Scenes

        return read_scene(Path(path), mesh_root)

    def to_file(self, path: str | os.PathLike[str]) -> None:
        """Write the scene as JSON, atomically, with every part's world-space mesh as binary
        PLY in ``<stem>_meshes/`` next to it (units m, up y, position 0, yaw 0, scale 1), so
        that :meth:`from_file` gives back the same vertices and faces bit for bit. An automatic
        floor is written as the ``floor`` height, not as a mesh."""
        from manipret.io.scenefile import write_scene

        write_scene(self, Path(path))
