"""Task plane, support regions and sample points on real and synthetic furniture."""

from pathlib import Path

import manipret
import numpy as np
import pytest
import trimesh
from manipret.scene.regions import REGION_NAMES, support_regions, task_plane
from manipret.scene.samples import sample_points
from manipret.scene.scene import Part, Scene

FURNITURE = Path(manipret.__file__).parent / "data" / "furniture"


def yaw(deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def real(
    name: str, position=(0.0, 0.0, 0.0), yaw_deg: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """A vendored mesh (cm, Y up) in metres, turned about Y then moved."""
    m = trimesh.load(FURNITURE / name, force="mesh")
    v = np.asarray(m.vertices) * 0.01 @ yaw(yaw_deg).T + np.asarray(position)
    return v, np.asarray(m.faces)


def box(extents, center, rot=None) -> trimesh.Trimesh:
    t = np.eye(4)
    t[:3, 3] = center
    if rot is not None:
        t[:3, :3] = rot
    return trimesh.creation.box(extents, t)


def part(name: str, role: str, mesh: trimesh.Trimesh | list, **kw) -> Part:
    if isinstance(mesh, list):
        mesh = trimesh.util.concatenate(mesh)
    return Part(name, role, mesh.vertices, mesh.faces, **kw)


def floor() -> Part:
    return part("floor", "support", box((6.0, 0.02, 6.0), (0, -0.01, 0)))


def table(w: float, d: float, h: float) -> list:
    """Top (w × d, upper face at h) on four legs, centred on the origin."""
    legs = [
        box((0.04, h - 0.03, 0.04), (sx * (w / 2 - 0.05), (h - 0.03) / 2, sz * (d / 2 - 0.05)))
        for sx in (-1, 1)
        for sz in (-1, 1)
    ]
    return [box((w, 0.03, d), (0, h - 0.015, 0)), *legs]


def real_scene() -> Scene:
    dv, df = real("lbDesk/lbDesk.obj", (0, 0, 0.75), 180)
    cv, cf = real("osakaChair/osakaChair.obj")
    return Scene(
        [Part("desk", "task", dv, df), Part("chair", "support", cv, cf), floor()], name="real"
    )


def test_real_desk_task_plane_height_and_outline():
    tp = task_plane(real_scene())
    # The data README gives the work surface at 72.1 cm.
    assert abs(tp.center[1] - 0.721) < 0.02
    assert tp.normal[1] > 0.999
    assert tp.part == "desk"
    # 160 × 80 cm top, outline edge-aligned.
    np.testing.assert_allclose(np.sort(2 * tp.region.half_extent[:2]), [0.8, 1.6], atol=0.01)
    assert 1.2 < tp.area < 1.4
    assert tp.polygon.shape[1] == 3 and len(tp.polygon) >= 4
    np.testing.assert_allclose(tp.polygon[:, 1], tp.center[1], atol=0.005)
    # The chair stands at -Z of the desk: that edge is the front.
    np.testing.assert_allclose(tp.front, [0, 0, -1], atol=1e-6)
    assert tp.region.front_source == "support"


def test_real_chair_seat_and_backrest():
    sr = support_regions(real_scene())
    assert [s.part_name for s in sr.seats] == ["chair"]
    seat = sr.seats[0]
    assert abs(seat.center[1] - 0.448) < 0.02  # README: seat 44.8 cm
    # Backrest toward -Z: the seat faces +Z, the backrest's surface faces the seat (+Z).
    assert seat.front[2] > 0.99 and seat.front_source == "backrest"
    back = sr.backrests[1]
    assert (
        back.normal[2] > 0.8
        and back.center[1] > seat.center[1] + 0.1
        and back.center[2] < seat.center[2]
    )
    assert sr.floor is not None and sr.floor.part_name == "floor" and sr.floor.normal[1] > 0.999
    assert sr.ambiguities == []


def test_drafting_top_gets_the_tilted_normal():
    tilt = np.radians(30.0)
    rx = np.array([[1, 0, 0], [0, np.cos(tilt), -np.sin(tilt)], [0, np.sin(tilt), np.cos(tilt)]])
    top = box((1.0, 0.02, 0.7), (0, 0.95, 0), rx)
    base = box((0.1, 0.9, 0.1), (0, 0.45, 0))
    tp = task_plane(Scene([part("drafting", "task", [top, base]), floor()]))
    want = rx @ np.array([0, 1, 0])
    np.testing.assert_allclose(tp.normal, want, atol=1e-6)
    # Downhill (+Z here) is the user's side, and the front is in the plane.
    assert tp.region.front_source == "tilt"
    assert tp.front[2] > 0.8 and tp.front[1] < 0 and abs(tp.front @ tp.normal) < 1e-9
    assert abs(tp.area - 0.7) < 0.01


def test_desk_with_shelves_picks_the_work_surface():
    desk = table(1.4, 0.7, 0.74)
    hutch = [box((1.4, 0.02, 0.3), (0, 1.10, 0.2)), box((1.4, 0.02, 0.3), (0, 1.38, 0.2))]
    posts = [box((0.02, 0.66, 0.3), (sx * 0.69, 1.07, 0.2)) for sx in (-1, 1)]
    low = box((1.3, 0.02, 0.6), (0, 0.45, 0))  # lower shelf under the top, also in reach height
    s = Scene([part("desk", "task", [*desk, *hutch, *posts, low]), floor()])
    tp = task_plane(s)
    assert abs(tp.center[1] - 0.74) < 1e-4
    assert abs(tp.area - 1.4 * 0.7) < 0.01


def test_big_lower_shelf_under_a_small_top_is_not_the_work_surface():
    # The shelf is larger than the top but covered by it within the clearance: not a work surface.
    s = Scene(
        [
            part(
                "desk",
                "task",
                [box((1.0, 0.03, 0.6), (0, 0.9, 0)), box((1.3, 0.02, 0.8), (0, 0.7, 0))],
            )
        ]
    )
    assert abs(task_plane(s).center[1] - 0.915) < 1e-4


def test_two_similar_tables_are_reported():
    a = trimesh.util.concatenate(table(1.0, 0.6, 0.75))
    b = trimesh.util.concatenate(table(1.0, 0.6, 0.76))
    b.vertices += [2.0, 0, 0]
    tp = task_plane(Scene([part("tables", "task", [a, b]), floor()]))
    assert len(tp.ambiguities) == 1 and "two candidate task planes" in tp.ambiguities[0]
    assert task_plane(real_scene()).ambiguities == ()


def test_tall_standing_table():
    tp = task_plane(Scene([part("table", "task", table(0.8, 0.6, 1.1)), floor()]))
    assert abs(tp.center[1] - 1.1) < 1e-4
    assert tp.region.front_source == "default"


def test_floor_offset_sets_reach_height():
    # Same table on a floor at 1 m: still found, relative to that floor.
    mesh = trimesh.util.concatenate(table(0.8, 0.6, 0.75))
    mesh.vertices += [0, 1.0, 0]
    tp = task_plane(Scene([part("t", "task", mesh)], floor=1.0))
    assert abs(tp.center[1] - 1.75) < 1e-4


def test_override_wins():
    over = {"point": np.array([0.1, 0.5, 0.0]), "normal": np.array([0.0, 2.0, 0.0])}
    s = Scene([part("desk", "task", table(1.0, 0.6, 0.75), task_plane=over), floor()])
    tp = task_plane(s)
    assert tp.source == "override"
    np.testing.assert_allclose(tp.center, [0.1, 0.5, 0.0])
    np.testing.assert_allclose(tp.normal, [0, 1, 0])
    assert len(tp.polygon) >= 4


@pytest.mark.parametrize(
    "meshes, why",
    [
        ([box((1.0, 0.8, 0.02), (0, 0.8, 0))], "vertical panel only"),
        ([box((1.0, 0.03, 0.6), (0, 2.0, 0))], "top out of reach"),
        (
            [
                box(
                    (1.0, 0.03, 0.6),
                    (0, 0.75, 0),
                    np.diag([1.0, 1.0, 1.0]) @ np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]]),
                )
            ],
            "top turned on its side",
        ),
    ],
)
def test_task_part_without_upward_surface_raises(meshes, why):
    s = Scene([part("panel", "task", meshes), floor()])
    with pytest.raises(manipret.SceneError, match=r"'panel'.*field 'mesh'"):
        task_plane(s)


def test_no_task_part_raises():
    with pytest.raises(manipret.SceneError, match="role"):
        task_plane(Scene([floor()]))


def test_stool_has_a_seat_and_no_backrest():
    stool = [box((0.35, 0.04, 0.35), (0, 0.62, 0))] + [
        box((0.03, 0.6, 0.03), (sx * 0.15, 0.3, sz * 0.15)) for sx in (-1, 1) for sz in (-1, 1)
    ]
    moved = [m.copy() for m in stool]
    for m in moved:
        m.apply_translation((0.0, 0.0, -0.5))
    s = Scene(
        [part("bar", "task", table(1.2, 0.5, 1.05)), part("stool", "support", moved), floor()]
    )
    sr = support_regions(s)
    assert len(sr.seats) == 1 and sr.backrests == {}
    seat = sr.seats[0]
    np.testing.assert_allclose(seat.center, [0, 0.64, -0.5], atol=1e-4)
    # Without a backrest the seat faces the task plane.
    assert seat.front_source == "task" and seat.front[2] > 0.99


def test_two_similar_seats_are_reported():
    bench = [box((0.4, 0.04, 0.4), (-0.3, 0.45, 0)), box((0.4, 0.04, 0.4), (0.3, 0.45, 0))]
    sr = support_regions(Scene([part("bench", "support", bench), floor()]))
    assert len(sr.seats) == 1
    assert any("two candidate seats" in a and "'bench'" in a for a in sr.ambiguities)


def test_sample_points_are_seeded_on_surface_and_framed():
    s = real_scene()
    a = sample_points(s, 3000, seed=7)
    b = sample_points(s, 3000, seed=7)
    c = sample_points(s, 3000, seed=8)
    assert len(a) == 3000
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.frames, b.frames)
    assert not np.array_equal(a.positions, c.positions)
    for arr, dt in (
        (a.positions, np.float32),
        (a.normals, np.float32),
        (a.frames, np.float32),
        (a.part, np.int32),
        (a.region, np.int32),
        (a.triangle, np.int32),
    ):
        assert arr.dtype == dt and arr.flags.c_contiguous
    # Frames: orthonormal, right-handed, third column the normal.
    f = a.frames.astype(np.float64)
    np.testing.assert_allclose(
        np.einsum("nji,njk->nik", f, f), np.broadcast_to(np.eye(3), f.shape), atol=1e-5
    )
    np.testing.assert_allclose(np.linalg.det(f), 1.0, atol=1e-5)
    np.testing.assert_allclose(f[:, :, 2], a.normals, atol=1e-6)
    # Every point lies on its triangle's plane, inside the triangle's bounds.
    for pi, p in enumerate(s.parts):
        sel = a.part == pi
        tri = p.vertices[p.faces[a.triangle[sel]]].astype(np.float64)
        d = np.einsum("ij,ij->i", a.positions[sel] - tri[:, 0], a.normals[sel])
        assert np.abs(d).max() < 1e-4
        assert np.all(a.positions[sel] >= tri.min(axis=1) - 1e-4) and np.all(
            a.positions[sel] <= tri.max(axis=1) + 1e-4
        )
    # The shares: task plane 30 %, seat 20 %, backrest 10 %, floor 10 %, rest 30 %.
    assert a.count_by_region == {
        "task_plane": 900,
        "seat": 600,
        "backrest": 300,
        "floor": 300,
        "other": 900,
    }
    names = np.array(a.names)[a.region]
    assert np.all(a.part[names == "task_plane"] == 0) and np.all(a.part[names == "seat"] == 1)
    assert np.all(a.part[names == "floor"] == 2)
    # Task-plane points really are on the top; floor points near the furniture.
    assert np.all(np.abs(a.positions[names == "task_plane", 1] - 0.720) < 0.005)
    furn = np.concatenate([p.vertices for p in s.parts[:2]])
    fl = a.positions[names == "floor"]
    assert np.all(fl[:, [0, 2]] >= furn.min(axis=0)[[0, 2]] - 0.6 - 1e-5)
    assert np.all(fl[:, [0, 2]] <= furn.max(axis=0)[[0, 2]] + 0.6 + 1e-5)
    assert a.names == REGION_NAMES


def test_samples_and_frames_turn_with_the_scene():
    """Yawing the whole scene yaws the samples and their frames (tangents transfer)."""
    s = real_scene()
    r = yaw(40.0)
    turned = Scene(
        [Part(p.name, p.role, p.vertices @ r.T.astype(np.float32), p.faces) for p in s.parts]
    )
    a = sample_points(s, 1000, seed=3)
    b = sample_points(turned, 1000, seed=3)
    on_furniture = a.part != 2  # the floor slab is square: its frame need not turn
    np.testing.assert_array_equal(a.triangle[on_furniture], b.triangle[on_furniture])
    np.testing.assert_allclose(
        a.positions[on_furniture] @ r.T, b.positions[on_furniture], atol=1e-4
    )
    np.testing.assert_allclose(
        np.einsum("ij,njk->nik", r, a.frames[on_furniture]), b.frames[on_furniture], atol=1e-4
    )


def test_sample_count_must_be_positive():
    with pytest.raises(manipret.SceneError, match="count"):
        sample_points(real_scene(), 0)


# Real work heights of the bundled scenes: the lbDesk top is at 72.1 cm; the drafting board
# (make_synthetic.py: 65 cm deep, tilted 20°, top front edge at 0.95 m) has its centre at
# 0.95 + 0.325 sin 20° and its top edge at 0.95 + 0.65 sin 20°.
TILT = np.radians(20.0)
BUNDLED_WORK = [
    # (scene, centre height, lowest and highest point of the outline, tilt in degrees)
    ("office", 0.721, 0.721, 0.721, 0.0),
    ("drafting", 0.95 + 0.325 * np.sin(TILT), 0.95, 0.95 + 0.65 * np.sin(TILT), 20.0),
]


@pytest.mark.parametrize(("name", "centre", "low", "high", "tilt"), BUNDLED_WORK)
def test_bundled_task_planes_at_real_work_height(name, centre, low, high, tilt):
    s = manipret.bundled_scene(name)
    tp = s.task_plane()
    assert tp.source == "detected" and tp.part == s.parts[s.parts_with_role("task")[0]].name
    assert abs(tp.center[1] - centre) < 0.02
    assert abs(tp.polygon[:, 1].min() - low) < 0.02 and abs(tp.polygon[:, 1].max() - high) < 0.02
    assert np.degrees(np.arccos(tp.normal[1])) == pytest.approx(tilt, abs=0.5)
    # The front faces the user (toward the chair / stool at -Z).
    assert tp.front[2] < -0.9
    assert s.task_plane() is tp  # cached
    np.testing.assert_allclose(task_plane(s).center, tp.center)
