"""Source→target correspondence of sample points between very different scenes."""

from pathlib import Path

import manipret
import numpy as np
import pytest
import trimesh
from manipret.scene.regions import REGION_NAMES, support_regions, task_plane
from manipret.scene.samples import sample_points
from manipret.scene.scene import Part, Scene
from manipret.transfer import snap
from manipret.transfer.correspond import correspond

FURNITURE = Path(manipret.__file__).parent / "data" / "furniture"
TASK, SEAT, BACK, FLOOR, OTHER = (
    REGION_NAMES.index(k) for k in ("task_plane", "seat", "backrest", "floor", "other")
)


def yaw(deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def box(extents, center) -> trimesh.Trimesh:
    t = np.eye(4)
    t[:3, 3] = center
    return trimesh.creation.box(extents, t)


def floor(size: float = 8.0) -> Part:
    return Part("floor", "support", *mesh_arrays([box((size, 0.02, size), (0, -0.01, 0))]))


def mesh_arrays(boxes, rot=None, offset=(0.0, 0.0, 0.0)):
    m = trimesh.util.concatenate(boxes)
    rot = np.eye(3) if rot is None else rot
    return np.asarray(m.vertices) @ rot.T + offset, np.asarray(m.faces)


def real_scene() -> Scene:
    """lbDesk turned to face a chair at the origin; the desk's front edge is at z = 0.35 m."""
    d = trimesh.load(FURNITURE / "lbDesk/lbDesk.obj", force="mesh")
    c = trimesh.load(FURNITURE / "osakaChair/osakaChair.obj", force="mesh")
    dv = np.asarray(d.vertices) * 0.01 @ yaw(180).T + [0, 0, 0.75]
    return Scene(
        [
            Part("desk", "task", dv, d.faces),
            Part("chair", "support", np.asarray(c.vertices) * 0.01, c.faces),
            floor(),
        ],
        name="office",
    )


# The synthetic target: a 1.2 × 0.6 m table at 0.9 m and a box chair (or a stool) in front of
# it at local z = -0.6, everything turned by 30° about Y and moved to (2, 0, 1).
ROT, OFF = yaw(30.0), np.array([2.0, 0.0, 1.0])
TOP_Y, HALF_D = 0.9, 0.3
SEAT_LOCAL = np.array([0.0, 0.5, -0.6])


def target_scene(backrest: bool = True) -> Scene:
    top = [box((1.2, 0.03, 0.6), (0, TOP_Y - 0.015, 0))]
    legs = [
        box((0.04, 0.87, 0.04), (sx * 0.55, 0.435, sz * 0.25)) for sx in (-1, 1) for sz in (-1, 1)
    ]
    chair = [box((0.45, 0.04, 0.45), SEAT_LOCAL - [0, 0.02, 0])]
    chair += [
        box((0.03, 0.48, 0.03), (sx * 0.2, 0.24, -0.6 + sz * 0.2))
        for sx in (-1, 1)
        for sz in (-1, 1)
    ]
    if backrest:
        chair.append(box((0.45, 0.4, 0.03), (0, 0.75, -0.6 - 0.21)))
    return Scene(
        [
            Part("table", "task", *mesh_arrays(top + legs, ROT, OFF)),
            Part("chair" if backrest else "stool", "support", *mesh_arrays(chair, ROT, OFF)),
            floor(),
        ],
        name="target",
    )


def to_target_local(p: np.ndarray) -> np.ndarray:
    return (p - OFF) @ ROT


@pytest.fixture(scope="module")
def office():
    s = real_scene()
    return s, sample_points(s, 3000, seed=11)


def test_front_edge_maps_to_front_edge(office):
    src, samples = office
    co = correspond(src, target_scene(), samples)
    on_top = samples.region == TASK
    z = samples.positions[:, 2]
    front = on_top & (z < 0.35 + 0.02)  # within 2 cm of the source front edge (2.5 % of 0.8 m)
    back = on_top & (z > 1.15 - 0.02)
    assert front.sum() > 10 and back.sum() > 10
    assert co.matched[on_top].all()
    lf, lb = to_target_local(co.positions[front]), to_target_local(co.positions[back])
    # On the target top, at its front edge (local z = -0.3, toward the chair) and back edge.
    np.testing.assert_allclose(lf[:, 1], TOP_Y, atol=1e-5)
    assert np.all(lf[:, 2] < -HALF_D + 0.02) and np.all(lf[:, 2] >= -HALF_D - 1e-5)
    assert np.all(lb[:, 2] > HALF_D - 0.02) and np.all(lb[:, 2] <= HALF_D + 1e-5)
    # The lateral coordinate scales by width (1.6 m → 1.2 m) and keeps its side.
    # Seen by the sitter both desks have the same right (world +X for the source).
    src_x = samples.positions[front, 0]
    np.testing.assert_allclose(
        to_target_local(co.positions[front])[:, 0], src_x * (0.6 / 0.8), atol=0.02
    )


def test_seat_centre_maps_to_seat_centre(office):
    src, samples = office
    seat = support_regions(src).seats[0]
    on_seat = np.flatnonzero(samples.region == SEAT)
    i = on_seat[
        np.argmin(np.linalg.norm((samples.positions[on_seat] - seat.center)[:, [0, 2]], axis=1))
    ]
    assert np.linalg.norm((samples.positions[i] - seat.center)[[0, 2]]) < 0.03
    co = correspond(src, target_scene(), samples)
    assert co.matched[i]
    local = to_target_local(co.positions[i])
    assert np.linalg.norm(local[[0, 2]] - SEAT_LOCAL[[0, 2]]) < 0.03
    assert abs(local[1] - SEAT_LOCAL[1]) < 1e-5
    # Target frame at the seat: normal up, tangent the target seat's lateral axis.
    np.testing.assert_allclose(co.frames[i][:, 2], [0, 1, 0], atol=1e-5)
    assert abs(co.frames[i][:, 0] @ (ROT @ [1.0, 0, 0])) > 0.999


def test_backrest_to_stool_is_unmatched_and_reported(office):
    src, samples = office
    co = correspond(src, target_scene(backrest=False), samples)
    back = samples.region == BACK
    assert back.sum() == 300
    assert not co.matched[back].any()
    assert np.isnan(co.positions[back]).all() and np.isnan(co.frames[back]).all()
    assert np.all(co.part[back] == -1) and np.all(co.triangle[back] == -1)
    rep = co.report["backrest"]
    assert rep.matched == 0 and rep.unmatched == 300
    assert any("'stool' has no backrest" in r for r in rep.reasons)
    # Everything else still maps.
    assert co.matched[~back].all()
    assert co.report["seat"].unmatched == 0 and co.report["task_plane"].matched == 900


def test_identity_correspondence_returns_the_samples(office):
    src, samples = office
    co = correspond(src, src, samples)
    assert co.matched.all()
    np.testing.assert_allclose(co.positions, samples.positions, atol=2e-5)
    np.testing.assert_allclose(co.frames, samples.frames, atol=1e-4)
    np.testing.assert_array_equal(co.part, samples.part)
    for arr, dt in (
        (co.positions, np.float32),
        (co.normals, np.float32),
        (co.frames, np.float32),
        (co.part, np.int32),
        (co.triangle, np.int32),
    ):
        assert arr.dtype == dt and arr.flags.c_contiguous


def test_yawed_copy_maps_by_the_yaw(office):
    """The same scene turned by 50° and moved: every correspondence is the turned sample."""
    src, samples = office
    r, t = yaw(50.0), np.array([-1.0, 0.0, 3.0])
    moved = Scene(
        [
            Part(p.name, p.role, p.vertices @ r.T + (t if p.name != "floor" else 0), p.faces)
            for p in src.parts
            if p.name != "floor"
        ]
        + [floor(20.0)]
    )
    co = correspond(src, moved, samples)
    furn = samples.region != FLOOR
    assert co.matched.all()
    np.testing.assert_allclose(co.positions[furn], samples.positions[furn] @ r.T + t, atol=2e-3)
    # Floor points keep their place relative to the seat.
    np.testing.assert_allclose(co.positions[~furn], samples.positions[~furn] @ r.T + t, atol=2e-3)


def test_task_plane_of_targets():
    tp = task_plane(target_scene())
    np.testing.assert_allclose(tp.center, OFF + [0, TOP_Y, 0], atol=1e-6)
    np.testing.assert_allclose(tp.front, ROT @ [0, 0, -1.0], atol=1e-6)


def test_user_pairs_win_and_auto_off(office):
    src, samples = office
    tgt = target_scene()
    idx = np.array([0, 5, 2999])
    pos = np.array([[2.0, 0.9, 1.0], [2.1, 0.5, 0.5], [1.0, 0.0, 1.0]])
    co = correspond(src, tgt, samples, pairs=(idx, pos))
    np.testing.assert_allclose(co.positions[idx], pos, atol=1e-6)
    np.testing.assert_allclose(co.normals[0], [0, 1, 0], atol=1e-6)  # nearest surface: the top
    assert co.part[0] == 0 and co.part[2999] == 2
    assert co.report["user"].matched == 3
    only = correspond(
        src,
        tgt,
        samples,
        pairs={"index": idx, "position": pos, "normal": np.tile([0, 0, 2.0], (3, 1))},
        auto=False,
    )
    assert only.matched.sum() == 3 and only.matched[idx].all()
    np.testing.assert_allclose(only.normals[idx], np.tile([0, 0, 1.0], (3, 1)), atol=1e-6)
    assert all(r.matched == 0 for k, r in only.report.items() if k != "user")


@pytest.mark.parametrize(
    "pairs, field",
    [
        ((np.array([0.5]), np.zeros((1, 3))), "pairs.index"),
        ((np.array([-1]), np.zeros((1, 3))), "pairs.index"),
        ((np.array([1, 1]), np.zeros((2, 3))), "pairs.index"),
        ((np.array([1]), np.zeros((2, 3))), "pairs.position"),
        ((np.array([1]), np.full((1, 3), np.nan)), "pairs.position"),
        ((np.array([1]), np.zeros((1, 3)), np.zeros((1, 3))), "pairs.normal"),
        ("nonsense", "pairs"),
    ],
)
def test_bad_pairs_raise(office, pairs, field):
    src, samples = office
    with pytest.raises(manipret.InputError, match=field):
        correspond(src, src, samples, pairs=pairs, auto=False)


# -- the bundled scenes: office desk (real mesh) → drafting table (synthetic) ---------------

# The drafting table of python/manipret/data/furniture/synthetic/make_synthetic.py: a 90 × 65 cm
# board, 2.5 cm thick, tilted 20° toward the user (-Z), top front edge at 0.95 m.
DRAFT_W, DRAFT_D, DRAFT_TH, DRAFT_FRONT_Y, DRAFT_TILT = 0.90, 0.65, 0.025, 0.95, np.radians(20.0)
# Top front edge line (x free), up-slope direction from it, and the board's top normal.
DRAFT_FRONT = np.array(
    [
        0.0,
        DRAFT_FRONT_Y,
        -(DRAFT_D / 2) * np.cos(DRAFT_TILT) - (DRAFT_TH / 2) * np.sin(DRAFT_TILT),
    ]
)
DRAFT_UPSLOPE = np.array([0.0, np.sin(DRAFT_TILT), np.cos(DRAFT_TILT)])
DRAFT_NORMAL = np.array([0.0, np.cos(DRAFT_TILT), -np.sin(DRAFT_TILT)])
# The office desk (lbDesk, yaw 180°): a 1.6 × 0.8 m top at 0.721 m, its front edge (toward the
# chair) at z = -0.40 m.
DESK_HALF_W, DESK_FRONT_Z, DESK_BACK_Z = 0.80, -0.40, 0.40


@pytest.fixture(scope="module")
def bundled():
    office, drafting = manipret.bundled_scene("office"), manipret.bundled_scene("drafting")
    samples = office.sample_points(3000, seed=5)
    return office, drafting, samples, correspond(office, drafting, samples)


def test_bundled_desk_front_edge_maps_to_drafting_front_edge(bundled):
    office, drafting, samples, co = bundled
    on_top = samples.region == TASK
    z = samples.positions[:, 2]
    near = 0.02  # 2 cm of 0.8 m depth: 1.6 cm of the board's 0.65 m
    front = on_top & (z < DESK_FRONT_Z + near)
    back = on_top & (z > DESK_BACK_Z - near)
    assert front.sum() >= 10 and back.sum() >= 10
    np.testing.assert_allclose(samples.positions[on_top, 1], 0.721, atol=0.003)
    assert co.matched[on_top].all() and (co.part[on_top] == drafting.part_index("table")).all()
    depth_f = (co.positions[front] - DRAFT_FRONT) @ DRAFT_UPSLOPE
    depth_b = (co.positions[back] - DRAFT_FRONT) @ DRAFT_UPSLOPE
    # On the board's top face...
    for sel in (front, back):
        np.testing.assert_allclose((co.positions[sel] - DRAFT_FRONT) @ DRAFT_NORMAL, 0, atol=1e-4)
        np.testing.assert_allclose(co.normals[sel] @ DRAFT_NORMAL, 1, atol=1e-4)
    # ... at its front edge (0.95 m high, toward the stool) and at its back edge.
    assert np.all(depth_f > -1e-4) and np.all(depth_f < near * DRAFT_D / 0.8 + 0.005)
    assert np.all(depth_b < DRAFT_D + 1e-4) and np.all(
        depth_b > DRAFT_D - near * DRAFT_D / 0.8 - 0.005
    )
    assert np.all(np.abs(co.positions[front, 1] - DRAFT_FRONT_Y) < 0.01)
    # Lateral: scaled by width (1.6 m → 0.9 m), same side.
    np.testing.assert_allclose(
        co.positions[front, 0], samples.positions[front, 0] * (DRAFT_W / 2) / DESK_HALF_W, atol=0.02
    )


def test_bundled_correspondence_same_with_numpy_snapping(bundled, monkeypatch):
    office, drafting, samples, co = bundled
    monkeypatch.setattr(snap, "CORE_MIN_POINTS", 10**12)  # every snap on the NumPy path
    ref = correspond(office, drafting, samples)
    np.testing.assert_array_equal(ref.matched, co.matched)
    np.testing.assert_array_equal(ref.triangle, co.triangle)
    np.testing.assert_allclose(ref.positions, co.positions, atol=1e-7, equal_nan=True)
    np.testing.assert_allclose(ref.frames, co.frames, atol=1e-6, equal_nan=True)
