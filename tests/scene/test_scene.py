"""Scene objects and files: construction, units and axes, round trip, validation."""

from __future__ import annotations

import json
import math
from pathlib import Path

import manipret as mp
import numpy as np
import pytest
import trimesh
from manipret.scene import regions, samples
from manipret.scene import scene as scene_mod
from manipret.scene.scene import Part, Scene

BOX_OBJ = """v 0 0 0
v 2 0 0
v 2 1 0
v 0 1 0
v 0 0 3
v 2 0 3
v 2 1 3
v 0 1 3
f 1 4 3
f 1 3 2
f 5 6 7
f 5 7 8
f 1 2 6
f 1 6 5
f 4 8 7
f 4 7 3
f 1 5 8
f 1 8 4
f 2 3 7
f 2 7 6
"""


def _write(tmp: Path, doc: dict | str, mesh: str | None = BOX_OBJ, name: str = "s.json") -> Path:
    if mesh is not None:
        (tmp / "box.obj").write_text(mesh)
    p = tmp / name
    p.write_text(doc if isinstance(doc, str) else json.dumps(doc))
    return p


def _box_obj(ex: float, ey: float, ez: float) -> str:
    """BOX_OBJ resized to extents (ex, ey, ez) metres, corner at the origin."""
    lines = []
    for ln in BOX_OBJ.splitlines():
        if ln.startswith("v "):
            x, y, z = (float(c) for c in ln.split()[1:])
            ln = f"v {x / 2 * ex} {y * ey} {z / 3 * ez}"
        lines.append(ln)
    return "\n".join(lines) + "\n"


# A vertical board 1 m wide, 1.2 m tall, 3 cm thick: its only upward face is 0.03 m^2.
BOARD_OBJ = _box_obj(1.0, 1.2, 0.03)


def _one(**part: object) -> dict:
    # Role "other": a task part must have a work surface at reach height (tested below).
    spec = {"name": "box", "role": "other", "mesh": "box.obj"}
    spec.update(part)
    return {"floor": None, "parts": [spec]}


# -- construction -------------------------------------------------------------------------


def test_part_from_arrays_trimesh_and_pair_agree():
    tm = trimesh.creation.box(extents=(1, 2, 3))
    a = Part("a", "other", tm.vertices, tm.faces)
    b = Part("b", "other", tm)
    c = Part.from_mesh("c", "other", (tm.vertices, tm.faces))
    for p in (a, b, c):
        assert p.vertices.dtype == np.float32 and p.faces.dtype == np.int32
        np.testing.assert_array_equal(p.vertices, a.vertices)
        np.testing.assert_array_equal(p.faces, a.faces)
    with pytest.raises(ValueError):
        a.vertices[0, 0] = 5.0  # read-only: a built BVH cannot go stale behind our back


def test_part_transform_is_applied_once():
    tm = trimesh.creation.box(extents=(1, 1, 1))
    m = np.eye(4)
    m[:3, 3] = [1, 2, 3]
    m[:3, :3] = trimesh.transformations.rotation_matrix(math.pi / 2, [0, 1, 0])[:3, :3]
    p = Part.from_mesh("p", "task", tm, transform=m)
    np.testing.assert_allclose(p.vertices, tm.vertices @ m[:3, :3].T + m[:3, 3], atol=1e-6)


def test_floor_part_is_added_once_and_faces_up():
    tm = trimesh.creation.box(extents=(1, 1, 1))
    s = Scene([Part("t", "task", tm)], floor=-0.5)
    assert [p.name for p in s.parts] == ["t", "floor"] and s.has_auto_floor
    fl = s.parts[1]
    assert fl.role == "support"
    np.testing.assert_allclose(fl.vertices[:, 1], -0.5)
    np.testing.assert_allclose(np.ptp(fl.vertices[:, [0, 2]], axis=0), [20, 20])
    hit = s.raycast([[0.3, 3, 4]], [[0, -1, 0]])
    assert hit.part[0] == 1 and math.isclose(hit.distance[0], 3.5, rel_tol=1e-6)
    assert len(Scene([Part("t", "task", tm)], floor=None).parts) == 1
    own = Part("floor", "support", tm)
    assert len(Scene([own], floor=0.0).parts) == 1


def test_bvh_is_cached_and_rebuilt_when_parts_change():
    tm = trimesh.creation.box(extents=(1, 1, 1))
    s = Scene([Part("t", "task", tm)], floor=None)
    core = s.core
    assert s.core is core
    s.parts[0] = Part("t", "task", tm, transform=np.diag([1.0, 1, 1, 1]) + np.eye(4, k=3) * 0)
    assert s.core is not core
    core = s.core
    s.parts.append(Part("u", "other", trimesh.creation.icosphere()))
    assert s.core is not core and len(s.core) == 2


def test_scene_rejects_duplicates_and_non_parts():
    tm = trimesh.creation.box()
    with pytest.raises(mp.SceneError, match="duplicate"):
        Scene([Part("a", "task", tm), Part("a", "other", tm)])
    with pytest.raises(mp.SceneError):
        Scene([tm])  # type: ignore[list-item]


# -- files --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("units", "factor"), [("m", 1.0), ("cm", 0.01), ("mm", 0.001), ("in", 0.0254)]
)
def test_units(tmp_path, units, factor):
    s = Scene.from_file(_write(tmp_path, {"units": units, **_one(position=[1, 0, 0])}))
    lo, hi = s.parts[0].bounds
    np.testing.assert_allclose(lo, [factor, 0, 0], atol=1e-7)
    np.testing.assert_allclose(hi, [3 * factor, factor, 3 * factor], rtol=1e-6)


def test_z_up_becomes_y_up(tmp_path):
    doc = {
        "up": "z",
        "floor": 0.5,
        "parts": [{"name": "b", "role": "other", "mesh": "box.obj", "position": [0, 0, 1]}],
    }
    s = Scene.from_file(_write(tmp_path, doc))
    lo, hi = s.parts[0].bounds
    # (x, y, z) -> (x, z, -y): the 3-long z extent becomes the height; lifted by 1 along up.
    np.testing.assert_allclose(lo, [0, 1, -1], atol=1e-6)
    np.testing.assert_allclose(hi, [2, 4, 0], atol=1e-6)
    np.testing.assert_allclose(s.parts[1].vertices[:, 1], 0.5)  # floor height along up
    # Still outward: a ray from above hits the top face from outside.
    h = s.raycast([[1, 10, -0.5]], [[0, -1, 0]])
    n = s.closest_points([[1, 10, -0.5]]).normal[0]
    assert h.distance[0] == pytest.approx(6) and n[1] > 0.99


def test_yaw_scale_and_mirror(tmp_path):
    s = Scene.from_file(_write(tmp_path, _one(yaw_deg=90, scale=[1, 1, -1])))
    lo, hi = s.parts[0].bounds
    # scale z by -1: z in [-3, 0]; yaw +90 about +Y maps (x, z) -> (z, -x).
    np.testing.assert_allclose(lo, [-3, 0, -2], atol=1e-6)
    np.testing.assert_allclose(hi, [0, 1, 0], atol=1e-6)
    assert s.closed_parts() == [True]
    c = s.closest_points([[-1.5, 0.5, -1.0], [5, 0.5, 0]])
    assert c.signed_distance[0] < 0 < c.signed_distance[1]  # winding flipped with the mirror


def test_task_plane_override_in_scene_units(tmp_path):
    doc = {
        "units": "cm",
        "up": "z",
        **_one(role="task", task_plane={"point": [10, 20, 30], "normal": [0, 0, 2]}),
    }
    tp = Scene.from_file(_write(tmp_path, doc)).parts[0].task_plane
    assert tp is not None
    np.testing.assert_allclose(tp["point"], [0.1, 0.3, -0.2])
    np.testing.assert_allclose(tp["normal"], [0, 1, 0])


def test_bundled_scenes_are_real_and_different():
    assert {"office", "drafting"} <= set(scene_mod.bundled_scene_names())
    office, draft = mp.bundled_scene("office"), mp.bundled_scene("drafting")
    assert [p.role for p in office.parts] == ["task", "support", "support"]
    # The desk top is at 72.1 cm, the bar stool's seat at 75 cm, the drafting board tilted.
    top = office.raycast([[0.0, 2, 0.0]], [[0, -1, 0]])
    assert office.parts[top.part[0]].name == "desk" and top.point[0, 1] == pytest.approx(
        0.721, abs=0.003
    )
    seat = office.raycast([[0.0, 2, -0.58]], [[0, -1, 0]])
    assert office.parts[seat.part[0]].name == "chair" and 0.4 < seat.point[0, 1] < 0.5
    board = draft.raycast([[0.0, 3, 0.0]], [[0, -1, 0]])
    n = draft.closest_points(board.point).normal[0]
    assert draft.parts[board.part[0]].name == "table"
    assert math.degrees(math.acos(n[1])) == pytest.approx(20, abs=0.5) and n[2] < 0
    stool = draft.raycast([[0.0, 3, -0.58]], [[0, -1, 0]])
    assert draft.parts[stool.part[0]].name == "stool" and stool.point[0, 1] == pytest.approx(
        0.75, abs=1e-4
    )
    assert mp.data_path("scenes", "office.json").is_file()
    with pytest.raises(mp.SceneError, match="no bundled scene"):
        mp.bundled_scene("nope")


def test_round_trip_is_exact(tmp_path):
    src = mp.bundled_scene("office")
    src.parts[0].task_plane = {
        "point": np.array([0.0, 0.721, 0.0]),
        "normal": np.array([0.0, 1.0, 0.0]),
    }
    out = tmp_path / "sub" / "copy.json"
    src.to_file(out)
    src.to_file(out)  # overwrite in place
    back = Scene.from_file(out)
    assert [(p.name, p.role) for p in back.parts] == [(p.name, p.role) for p in src.parts]
    for a, b in zip(src.parts, back.parts, strict=True):
        np.testing.assert_array_equal(a.vertices, b.vertices)
        np.testing.assert_array_equal(a.faces, b.faces)
    assert back.floor == src.floor and back.has_auto_floor
    assert back.parts[0].task_plane is not None
    np.testing.assert_allclose(back.parts[0].task_plane["point"], [0, 0.721, 0])
    assert not [p for p in out.parent.rglob("*") if p.name.startswith(".")]  # no temp files left
    doc = json.loads(out.read_text())
    assert doc["units"] == "m" and all(not Path(p["mesh"]).is_absolute() for p in doc["parts"])


def test_round_trip_without_floor_and_with_own_floor(tmp_path):
    tm = trimesh.creation.icosphere()
    for s in (
        Scene([Part("ball", "other", tm)], floor=None),
        Scene(
            [Part("ball", "other", tm), Part("floor", "support", trimesh.creation.box())], floor=0.0
        ),
    ):
        s.to_file(tmp_path / "x.json")
        back = Scene.from_file(tmp_path / "x.json")
        assert [p.name for p in back.parts] == [p.name for p in s.parts]
        assert back.floor == s.floor


# -- validation (table-driven) ----------------------------------------------------------------

NAN_OBJ = BOX_OBJ.replace("v 2 1 3", "v nan 1 3")
FLAT_OBJ = "v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\nf 1 1 2\n"
EMPTY_OBJ = "v 0 0 0\nv 1 0 0\n"

BAD = [
    # (case id, document, mesh text, fragments the message must contain)
    ("bad json", "{parts: [", BOX_OBJ, ["not valid JSON"]),
    ("top not object", "[1, 2]", BOX_OBJ, ["JSON object"]),
    ("unknown top key", {"parts": [], "unit": "cm"}, BOX_OBJ, ["unknown keys", "unit"]),
    ("unknown unit", {"units": "furlong", **_one()}, BOX_OBJ, ["'units'", "furlong"]),
    ("unknown up", {"up": "x", **_one()}, BOX_OBJ, ["'up'"]),
    ("floor type", {"floor": "low", "parts": _one()["parts"]}, BOX_OBJ, ["'floor'"]),
    ("parts not list", {"parts": {"a": 1}}, BOX_OBJ, ["'parts'"]),
    ("part name missing", {"parts": [{"role": "task", "mesh": "box.obj"}]}, BOX_OBJ, ["'name'"]),
    ("unknown role", _one(role="seat"), BOX_OBJ, ["part 'box'", "'role'", "seat"]),
    ("position type", _one(position="0 0 0"), BOX_OBJ, ["part 'box'", "'position'"]),
    ("position NaN", _one(position=[0, float("nan"), 0]), BOX_OBJ, ["part 'box'", "'position'"]),
    ("yaw type", _one(yaw_deg="90"), BOX_OBJ, ["part 'box'", "'yaw_deg'"]),
    ("yaw bool", _one(yaw_deg=True), BOX_OBJ, ["part 'box'", "'yaw_deg'"]),
    ("scale zero", _one(scale=0), BOX_OBJ, ["part 'box'", "'scale'"]),
    ("scale length", _one(scale=[1, 2]), BOX_OBJ, ["part 'box'", "'scale'"]),
    ("unknown part key", _one(colour="red"), BOX_OBJ, ["part 'box'", "colour"]),
    (
        "task plane keys",
        _one(task_plane={"point": [0, 0, 0]}),
        BOX_OBJ,
        ["part 'box'", "'task_plane'"],
    ),
    (
        "task plane zero normal",
        _one(task_plane={"point": [0, 0, 0], "normal": [0, 0, 0]}),
        BOX_OBJ,
        ["part 'box'", "'task_plane'"],
    ),
    ("mesh missing", _one(mesh="nowhere.obj"), BOX_OBJ, ["part 'box'", "'mesh'", "not found"]),
    ("mesh not a string", _one(mesh=3), BOX_OBJ, ["part 'box'", "'mesh'"]),
    ("mesh NaN", _one(), NAN_OBJ, ["part 'box'", "'mesh'", "NaN"]),
    ("mesh empty", _one(), EMPTY_OBJ, ["part 'box'", "'mesh'", "empty"]),
    ("mesh degenerate", _one(), FLAT_OBJ, ["part 'box'", "'mesh'", "zero area"]),
    ("mesh unreadable", _one(mesh="s.json"), BOX_OBJ, ["part 'box'", "'mesh'"]),
    (
        "task part is a vertical board",
        _one(name="board", role="task"),
        BOARD_OBJ,
        ["part 'board'", "'mesh'", "no upward-facing planar surface", "'task_plane' override"],
    ),
    (
        "task top out of reach",
        {"floor": 0.0, "parts": [_one(role="task", position=[0, 2, 0])["parts"][0]]},
        BOX_OBJ,
        ["part 'box'", "'mesh'", "no upward-facing planar surface"],
    ),
    (
        "duplicate names",
        {"parts": [_one()["parts"][0], _one()["parts"][0]]},
        BOX_OBJ,
        ["duplicate"],
    ),
]


@pytest.mark.parametrize(
    ("doc", "mesh", "fragments"), [b[1:] for b in BAD], ids=[b[0] for b in BAD]
)
def test_bad_scene_files(tmp_path, doc, mesh, fragments):
    path = _write(tmp_path, doc, mesh)
    with pytest.raises(mp.SceneError) as info:
        Scene.from_file(path)
    msg = str(info.value)
    assert str(path) in msg, msg
    for frag in fragments:
        assert frag in msg, msg
    assert isinstance(info.value, ValueError)


def test_missing_scene_file(tmp_path):
    with pytest.raises(mp.SceneError, match="file not found"):
        Scene.from_file(tmp_path / "absent.json")


@pytest.mark.parametrize(
    ("vertices", "faces", "fragment"),
    [
        (np.zeros((0, 3)), np.zeros((0, 3), int), "(V, 3)"),
        (np.eye(3), np.zeros((0, 3), int), "empty"),
        (np.array([[0, 0, 0], [1, 0, 0], [0, np.inf, 0]]), [[0, 1, 2]], "NaN or infinite"),
        (np.eye(3), [[0, 1, 3]], "out of range"),
        (np.eye(3), [[0, 1, 1]], "zero area"),
        (np.eye(3), [[0.5, 1, 2]], "integers"),
    ],
)
def test_bad_parts(vertices, faces, fragment):
    with pytest.raises(mp.SceneError, match="part 'p': field 'mesh'") as info:
        Part("p", "task", vertices, faces)
    assert fragment in str(info.value)


def test_validate_errors_name_the_file_on_load(tmp_path, monkeypatch):
    def no_task_up(scene: Scene) -> None:
        raise mp.SceneError(
            f"part {scene.parts[0].name!r}: field 'mesh': task part has no upward surface"
        )

    monkeypatch.setattr(regions, "check_task_surface", no_task_up)
    path = _write(tmp_path, _one())
    with pytest.raises(mp.SceneError, match="no upward surface") as info:
        Scene.from_file(path)
    assert str(path) in str(info.value)


def test_validate_checks_the_task_surface_of_a_scene_in_memory():
    board = Part("board", "task", np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.0]]), [[0, 1, 2]])
    with pytest.raises(mp.SceneError, match="part 'board': field 'mesh': no upward-facing"):
        Scene([board]).validate()
    Scene([Part("board", "other", board.vertices, board.faces)]).validate()


@pytest.mark.parametrize(
    ("spec", "loads"),
    [
        ({"role": "task"}, False),
        ({"role": "other"}, True),  # only task parts need a work surface
        ({"role": "task", "task_plane": {"point": [0.5, 1.2, 0], "normal": [0, 1, 0]}}, True),
    ],
    ids=["task", "other", "task with override"],
)
def test_vertical_board_needs_a_task_plane_only_as_task(tmp_path, spec, loads):
    path = _write(tmp_path, _one(name="board", **spec), BOARD_OBJ)
    if loads:
        s = Scene.from_file(path)
        if spec["role"] == "task":
            assert s.task_plane().source == "override"
    else:
        with pytest.raises(mp.SceneError, match="part 'board': field 'mesh'") as info:
            Scene.from_file(path)
        assert str(path) in str(info.value)


# -- task plane and sample points as scene methods ----------------------------------------


def _desk_scene() -> Scene:
    top = trimesh.creation.box((1.2, 0.03, 0.6))
    top.apply_translation([0, 0.735, 0])
    return Scene([Part("desk", "task", top)], name="desk")


def test_task_plane_is_cached_and_invalidated(monkeypatch):
    s = _desk_scene()
    calls = []
    real = regions.task_plane

    def counting(scene, **kw):
        calls.append(scene.name)
        return real(scene, **kw)

    monkeypatch.setattr(regions, "task_plane", counting)
    tp = s.task_plane()
    assert tp.center[1] == pytest.approx(0.75) and tp.area == pytest.approx(0.72)
    assert s.task_plane() is tp and len(calls) == 1
    # A new floor height, a role or override change, new parts or invalidate() recompute it.
    s.floor = 0.1
    assert s.task_plane().center[1] == pytest.approx(0.75) and len(calls) == 2
    s.parts[0].task_plane = {"point": np.array([0, 0.7, 0.0]), "normal": np.array([0, 1, 0.0])}
    assert s.task_plane().source == "override" and len(calls) == 3
    s.parts[0].task_plane = None
    assert s.task_plane().source == "detected" and len(calls) == 4
    s.parts = [Part("desk", "task", s.parts[0].vertices + [0, 0.05, 0], s.parts[0].faces)]
    assert s.task_plane().center[1] == pytest.approx(0.80) and len(calls) == 5
    s.invalidate()
    s.task_plane()
    assert len(calls) == 6
    s.task_plane()
    assert len(calls) == 6


def test_from_file_computes_the_task_plane_once(tmp_path, monkeypatch):
    s = mp.bundled_scene("office")
    monkeypatch.setattr(regions, "task_plane", lambda *a, **k: pytest.fail("recomputed"))
    assert s.task_plane().center[1] == pytest.approx(0.721, abs=0.02)  # cached by the check
    samples.sample_points(s, 10, seed=0)  # the analysis reuses the cached plane too


def test_scene_sample_points_delegates_and_is_seeded():
    s = _desk_scene()
    a, b, c = s.sample_points(200, seed=3), s.sample_points(200, seed=3), s.sample_points(200, 4)
    ref = samples.sample_points(s, 200, seed=3)
    assert len(a) == 200 and a.seed == 3
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.positions, ref.positions)
    np.testing.assert_array_equal(a.frames, ref.frames)
    assert not np.array_equal(a.positions, c.positions)
    assert a.count_by_region["task_plane"] > 0


# -- part-level queries and the analysis cache ---------------------------------------------


def test_part_queries_match_the_scene_of_that_part_alone():
    office = mp.bundled_scene("office")
    desk = office.parts[office.part_index("desk")]
    rng = np.random.default_rng(0)
    lo, hi = desk.bounds
    points = rng.uniform(lo - 0.3, hi + 0.3, size=(300, 3))
    alone = Scene([desk], floor=None, name="desk only")
    got, want = desk.closest_points(points), alone.closest_points(points)
    for name in ("distance", "part", "triangle", "point", "normal", "signed_distance"):
        np.testing.assert_array_equal(getattr(got, name), getattr(want, name), err_msg=name)
    # The other parts of the office are not seen: the chair is nearer to some points.
    assert (office.closest_points(points).part != office.part_index("desk")).any()
    assert set(np.unique(got.part)) == {0}
    origins = np.column_stack([points[:, 0], np.full(300, 2.0), points[:, 2]])
    down = np.tile([0.0, -1.0, 0.0], (300, 1))
    hits, want_hits = desk.raycast(origins, down), alone.raycast(origins, down)
    np.testing.assert_array_equal(hits.distance, want_hits.distance)
    np.testing.assert_array_equal(hits.triangle, want_hits.triangle)
    assert hits.hit.any() and not hits.hit.all()
    with pytest.raises(mp.InputError, match="origins but"):
        desk.raycast(origins[:2], down[:3])


def test_part_core_is_built_once_and_rebuilt_for_new_arrays():
    p = Part("t", "task", trimesh.creation.box((1.0, 0.1, 1.0)))
    core = p.core
    assert p.core is core
    p.vertices = scene_mod._frozen(p.vertices + np.float32(1.0))
    assert p.core is not core
    assert p.closest_points([1.0, 2.0, 1.0]).distance[0] == pytest.approx(0.95, abs=1e-6)


def test_cached_derived_data_follows_the_geometry():
    s = _desk_scene()
    calls: list[int] = []

    def grid() -> int:
        calls.append(1)
        return len(calls)

    assert s.cached(("grid", 0.02), grid) == 1
    assert s.cached(("grid", 0.02), grid) == 1 and len(calls) == 1
    assert s.cached(("grid", 0.05), grid) == 2  # another key, another value
    s.floor = 0.2
    assert s.cached(("grid", 0.02), grid) == 3
    s.invalidate()
    assert s.cached(("grid", 0.02), grid) == 4
