"""Scene files from strangers: every bad file a SceneError naming file, part and field, and
mesh paths kept inside the scene's folder (issue 11, defects 4 and 8)."""

from __future__ import annotations

import json
from pathlib import Path

import manipret
import numpy as np
import pytest
from manipret.errors import SceneError
from manipret.scene.scene import Part, Scene, bundled_scene_names

BOX_OBJ = """v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
v 0 0 1
v 1 0 1
v 1 1 1
v 0 1 1
f 1 2 3
f 1 3 4
f 5 6 7
f 5 7 8
"""


def scene_file(folder: Path, part: dict | None = None, top: dict | None = None,
               obj: str = BOX_OBJ, mesh_name: str = "box.obj") -> Path:  # fmt: skip
    folder.mkdir(parents=True, exist_ok=True)
    if obj is not None:
        (folder / mesh_name).write_text(obj)
    spec = {"name": "box", "role": "other", "mesh": mesh_name, **(part or {})}
    doc = {"floor": None, "parts": [spec], **(top or {})}
    p = folder / "s.json"
    p.write_text(json.dumps(doc))
    return p


@pytest.mark.parametrize(
    "top, part, obj, fragments",
    [
        ({"units": ["m"]}, {}, BOX_OBJ, ["field 'units'", "unknown unit ['m']"]),
        ({"up": {"z": 1}}, {}, BOX_OBJ, ["field 'up'"]),
        ({}, {"role": ["task"]}, BOX_OBJ, ["part 'box'", "field 'role'"]),
        (
            {},
            {"mesh": "a" * 300 + ".obj"},
            None,
            ["part 'box'", "field 'mesh'", "unusable mesh path"],
        ),
        ({}, {"mesh": "box\u0000.obj"}, BOX_OBJ, ["field 'mesh'", "NUL byte"]),
        (
            {},
            {},
            "v 0 1\nv 1 0 0\nv 0 0 1\nf 1 2 3\n",
            ["part 'box'", "field 'mesh'", "box.obj", "expected (V, 3)"],
        ),
        ({}, {}, BOX_OBJ.replace("v 1 1 1", "v 1e39 1 1"), ["field 'mesh'", "box.obj", "beyond"]),
        ({}, {"scale": 1e12}, BOX_OBJ, ["field 'mesh'", "box.obj", "beyond ±100000 m"]),
        ({}, {"position": [1e300, 0, 0]}, BOX_OBJ, ["field 'position'"]),
        ({"floor": 1e300}, {}, BOX_OBJ, ["field 'floor'"]),
        ({"floor": 10**400}, {}, BOX_OBJ, ["field 'floor'"]),  # was OverflowError (fuzzing)
        ({}, {"yaw_deg": -(10**400)}, BOX_OBJ, ["field 'yaw_deg'"]),
    ],
)
def test_bad_fields_are_scene_errors_naming_file_part_and_field(
    tmp_path, top, part, obj, fragments
):
    path = scene_file(tmp_path / "scene", part, top, obj)
    with pytest.raises(SceneError) as info:
        Scene.from_file(path)
    msg = str(info.value)
    assert str(path) in msg, msg
    for frag in fragments:
        assert frag in msg, msg


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("[" * 100_000 + "]" * 100_000, "nested more than"),
        ("[" + "9" * 5000 + "]", "not valid JSON"),
    ],
)
def test_deep_or_huge_json_is_a_scene_error(tmp_path, text, fragment):
    p = tmp_path / "s.json"
    p.write_text(text)
    with pytest.raises(SceneError, match=fragment):
        Scene.from_file(p)


def test_a_float32_overflow_in_a_part_is_refused_when_built():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1e39, 0]], dtype=np.float64)
    with pytest.raises(SceneError, match="part 'p': field 'mesh'.*NaN or infinite"):
        Part("p", "other", v, [[0, 1, 2]])


# ------------------------------------------------------------------ 8. mesh paths


@pytest.mark.parametrize("exists", [True, False])
@pytest.mark.parametrize("kind", ["dotdot", "absolute"])
def test_meshes_outside_the_scene_folder_are_refused_alike(tmp_path, kind, exists):
    outside = tmp_path / "secret" / "box.obj"
    outside.parent.mkdir()
    if exists:
        outside.write_text(BOX_OBJ)
    rel = "../secret/box.obj" if kind == "dotdot" else str(outside)
    path = scene_file(tmp_path / "scene", {"mesh": rel}, obj=None)
    with pytest.raises(SceneError) as info:
        Scene.from_file(path)
    msg = str(info.value)
    assert "field 'mesh'" in msg and "leads outside the mesh root" in msg and "--mesh-root" in msg
    assert "not found" not in msg  # the same answer whether the file exists or not


def test_mesh_root_allows_a_folder_above(tmp_path):
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "box.obj").write_text(BOX_OBJ)
    path = scene_file(tmp_path / "scenes", {"mesh": "../meshes/box.obj"}, obj=None)
    with pytest.raises(SceneError, match="outside the mesh root"):
        Scene.from_file(path)
    s = Scene.from_file(path, mesh_root=tmp_path)
    assert s.parts[0].name == "box" and len(s.parts[0].vertices) == 8


def test_bundled_scenes_still_load_their_shared_meshes():
    # They live in data/scenes and use ../furniture: the package data folder is their root.
    for name in bundled_scene_names():
        assert manipret.bundled_scene(name).parts
    office = manipret.data_path("scenes", "office.json")
    assert Scene.from_file(office).name == "office"


def test_a_symlink_out_of_the_folder_is_refused(tmp_path):
    (tmp_path / "secret").mkdir()
    (tmp_path / "secret" / "box.obj").write_text(BOX_OBJ)
    path = scene_file(tmp_path / "scene", obj=None)
    (tmp_path / "scene" / "box.obj").symlink_to(tmp_path / "secret" / "box.obj")
    with pytest.raises(SceneError, match="leads outside the mesh root"):
        Scene.from_file(path)


def test_a_loaded_scene_knows_its_file_and_keeps_its_task_cells_in_its_cache():
    from manipret.classify.features import scene_task_cells
    from manipret.scene.scene import data_path

    path = data_path("scenes", "office.json")
    scene = Scene.from_file(path)
    assert scene.path == str(path) and scene.has_auto_floor
    assert Scene(scene.parts[:-1], floor=0.0).path is None
    cells, area = scene_task_cells(scene, 0.05)
    again = scene_task_cells(scene, 0.05)
    assert again[0] is cells and again[1] == area  # computed once for every pose
    assert scene_task_cells(scene, 0.1)[0].shape[0] < cells.shape[0]
    # Moving the desk changes the cells (Scene.cached keys on the geometry).
    k = scene.part_index(next(p.name for p in scene.parts if p.role == "task"))
    desk = scene.parts[k]
    scene.parts[k] = Part(desk.name, desk.role, desk.vertices + np.float32(0.5), desk.faces)
    moved, _ = scene_task_cells(scene, 0.05)
    assert np.allclose(moved[:, 0], cells[:, 0] + 0.5, atol=1e-5)
