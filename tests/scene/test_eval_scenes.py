"""The evaluation scenes (python/manipret/data/scenes/eval): every scene loads, its work surface
and seat are found at the heights documented in python/manipret/data/furniture/EVAL_FURNITURE.md,
and the seat stands where people put it: in front of the table, centred on the knee space, facing
the table, its front edge a few cm under the table's front edge, not touching the table."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from manipret.scene.scene import Scene, data_path

EVAL = data_path("scenes", "eval")
DOC = data_path("furniture", "EVAL_FURNITURE.md")
MOCAP = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "mocap"
CMU_SCALE = 0.056444


@dataclass(frozen=True)
class Expect:
    """Documented ranges, metres (user side toward -Z, seat facing +Z)."""

    task_y: tuple[float, float]
    seat_y: tuple[float, float] | None = None
    #: Seat front edge minus table front edge along +Z: > 0 is under the table.
    under: tuple[float, float] = (-0.05, 0.08)
    seat_x: float = 0.0
    #: The task surface tilts toward the user by about this much, degrees.
    tilt_deg: float = 0.0


TARGETS: dict[str, Expect] = {
    "pedestal_desk_office_armchair": Expect((0.72, 0.77), (0.40, 0.48), seat_x=-0.115),
    "pedestal_desk_lounge_armchair": Expect((0.72, 0.77), (0.30, 0.40), seat_x=-0.115),
    "trestle_table_stacking_chair": Expect((0.72, 0.76), (0.40, 0.48)),
    "trestle_table_folding_stool": Expect((0.72, 0.76), (0.42, 0.50)),
    "tilted_table_bar_stool": Expect((1.00, 1.15), (0.70, 0.78), tilt_deg=15.0),
    "technical_table_swivel_stool": Expect((0.93, 0.97), (0.53, 0.62)),
    "standing_table": Expect((0.98, 1.05)),
    "standing_table_wood_stool": Expect((0.98, 1.05), (0.75, 0.81)),
    "round_table_tulip_armchair": Expect((0.72, 0.76), (0.42, 0.50)),
    "round_table_piano_bench": Expect((0.72, 0.76), (0.47, 0.54)),
    "island_counter_swivel_stool": Expect((0.86, 0.90), (0.53, 0.62)),
    "lb_desk_club_armchair": Expect((0.70, 0.74), (0.34, 0.42)),
    "foot_bar_desk_osaka_chair": Expect((0.70, 0.74), (0.42, 0.47)),
}


def _seat_front_z(scene: Scene, seat_part: int, triangles: np.ndarray) -> float:
    p = scene.parts[seat_part]
    return float(p.vertices[p.faces[triangles]][..., 2].max())


def test_every_eval_scene_is_checked() -> None:
    on_disk = {p.stem for p in EVAL.glob("*.json")}
    targets = {n for n in on_disk if not n.startswith("source_")}
    assert targets == set(TARGETS), "eval scenes and TARGETS differ"
    assert len(targets) >= 8
    assert on_disk - targets == {*SITS, "source_12_01_walk_desk"}


def test_documented() -> None:
    doc = DOC.read_text(encoding="utf-8")
    for name in [*TARGETS, *SITS, "source_12_01_walk_desk"]:
        assert f"`{name}`" in doc, f"{name} not described in EVAL_FURNITURE.md"
    for folder in sorted(p.parent.name for p in data_path("furniture").glob("*/*.obj")):
        if folder != "synthetic":
            assert f"`{folder}`" in doc, f"furniture {folder} missing from EVAL_FURNITURE.md"


def check_target(path: Path, exp: Expect) -> None:
    """Assert the documented placement of the target scene at ``path``."""
    scene = Scene.from_file(path, mesh_root=data_path())
    tp = scene.task_plane()
    assert scene.parts[scene.part_index(tp.part)].role == "task"
    assert exp.task_y[0] <= tp.center[1] <= exp.task_y[1], f"task plane at {tp.center[1]:.3f} m"
    tilt = float(np.degrees(np.arccos(np.clip(tp.normal[1], -1, 1))))
    assert abs(tilt - exp.tilt_deg) < 3.0, f"task plane tilt {tilt:.1f} deg"
    if exp.tilt_deg:
        assert tp.normal[2] < 0, "tilted top must face the user (-Z)"
    edge_z = float(tp.polygon[:, 2].min())
    sr = scene.support_regions()
    if exp.seat_y is None:
        assert [scene.parts[i].name for i in scene.parts_with_role("support")] == ["floor"]
        assert sr.seats == [] and sr.floor is not None
        return
    seat = sr.seats[0]
    assert scene.parts[seat.part].role == "support"
    assert exp.seat_y[0] <= seat.center[1] <= exp.seat_y[1], f"seat at {seat.center[1]:.3f} m"
    assert seat.center[1] < tp.center[1] - 0.15, "seat must be well below the work surface"
    # In front of the table (user side, -Z), centred on the knee space.
    assert seat.center[2] < edge_z, "seat centre must be in front of the table edge"
    assert abs(seat.center[0] - exp.seat_x) < 0.05, f"seat off the knee space: x={seat.center[0]}"
    under = _seat_front_z(scene, seat.part, seat.triangles) - edge_z
    assert exp.under[0] <= under <= exp.under[1], f"seat front {under * 100:.1f} cm under the edge"
    # Facing the table: a backrest, if any, is behind the seat (further from the table).
    back = sr.backrests.get(seat.part)
    if back is not None:
        assert back.center[2] < seat.center[2] - 0.02, "backrest must be away from the table"
    # Not touching the table anywhere.
    ti = scene.part_index(tp.part)
    table_only = Scene([scene.parts[ti]], floor=None)
    d = table_only.closest_points(scene.parts[seat.part].vertices).distance
    assert float(d.min()) >= 0.01, f"seat within {float(d.min()) * 100:.1f} cm of the table"


@pytest.mark.parametrize("name", sorted(TARGETS))
def test_target_scene(name: str) -> None:
    check_target(EVAL / f"{name}.json", TARGETS[name])


@pytest.mark.parametrize(
    ("field", "change"), [("yaw_deg", 180), ("position", 0.25), ("position", -0.3)]
)
def test_broken_placement_fails(tmp_path: Path, field: str, change: float) -> None:
    """The checks catch a seat turned around, pushed into the table or left far from it."""
    name = "trestle_table_stacking_chair"
    src = EVAL / f"{name}.json"
    doc = json.loads(src.read_text(encoding="utf-8"))
    for part in doc["parts"]:
        part["mesh"] = str((src.parent / part["mesh"]).resolve())
        if part["role"] == "support":
            if field == "yaw_deg":
                part["yaw_deg"] = change
            else:
                part["position"][2] += change * 100  # the file is in cm
    path = tmp_path / f"{name}.json"
    path.write_text(json.dumps(doc), encoding="utf-8")
    check_target(src, TARGETS[name])  # the original passes
    with pytest.raises(AssertionError):
        check_target(path, TARGETS[name])


@pytest.mark.parametrize(
    "name",
    [
        pytest.param(
            n,
            marks=pytest.mark.xfail(
                strict=True,
                reason="regions._make_region snaps the seat front (here the backrest normal, "
                "right) to the seat outline's minimum bounding rectangle axes, which are "
                "arbitrary on a round seat: 38 deg off on this bar stool",
            ),
        )
        if n == "tilted_table_bar_stool"
        else n
        for n in sorted(n for n, e in TARGETS.items() if e.seat_y is not None)
    ],
)
def test_detected_seat_front_faces_the_table(name: str) -> None:
    """The seat front that support_regions reports points at the table (+Z) within 10 deg."""
    sr = Scene.from_file(EVAL / f"{name}.json").support_regions()
    v = sr.seats[0].axes[:, 1]
    yaw = float(np.degrees(np.arctan2(v[0], v[2])))
    assert abs(yaw) < 10.0, f"seat front {yaw:.0f} deg off the table direction"


# -- source scenes of the real captures ------------------------------------------------------

#: Seat top (m) documented per capture: where the thighs rest in the seated frames.
SITS: dict[str, tuple[float, float]] = {
    "source_75_17": (0.25, 0.28),
    "source_75_18": (0.37, 0.41),
}


def _seat_top(scene: Scene) -> tuple[float, np.ndarray, np.ndarray]:
    """Top height, XZ min and XZ max of the scene's one seat part."""
    (k,) = [i for i in scene.parts_with_role("support") if scene.parts[i].name != "floor"]
    v = scene.parts[k].vertices.astype(np.float64)
    return float(v[:, 1].max()), v[:, [0, 2]].min(0), v[:, [0, 2]].max(0)


def _bvh(take: str) -> Path:
    path = MOCAP / f"{take}.bvh"
    if not path.is_file():
        pytest.skip(f"the shared CMU mocap file {path} is not there (it is never committed)")
    return path


@pytest.mark.parametrize(
    "name",
    [
        "source_75_17",  # a 24.5 cm seat: seats down to 25 cm count (issue 10 section 3)
        "source_75_18",
    ],
)
def test_sit_seat_is_found(name: str) -> None:
    scene = Scene.from_file(EVAL / f"{name}.json")
    seats = scene.support_regions().seats
    assert seats, f"{name}: support_regions found no seat"
    top, _, _ = _seat_top(scene)
    assert abs(seats[0].center[1] - top) < 0.02


@pytest.mark.parametrize("name", sorted(SITS))
def test_sit_seat_under_the_seated_pelvis(name: str) -> None:
    import manipret as mp
    from manipret.body.capsules import body_capsules

    scene = Scene.from_file(EVAL / f"{name}.json")
    top, lo, hi = _seat_top(scene)
    assert SITS[name][0] <= top <= SITS[name][1], f"seat top at {top:.3f} m"
    assert len(scene.parts_with_role("task")) == 0
    motion = mp.load_bvh(_bvh(name.removeprefix("source_")), scale=CMU_SCALE)
    pos = motion.positions().astype(np.float64)
    names = list(motion.skeleton.names)
    hips = pos[:, names.index("Hips"), 1]
    seated = np.abs(hips - np.median(hips[hips < hips.min() + 0.03])) <= 0.01
    assert seated.sum() >= 20
    hip_mid = (pos[:, names.index("LeftUpLeg")] + pos[:, names.index("RightUpLeg")]) / 2
    c = np.median(hip_mid[seated][:, [0, 2]], axis=0)
    assert np.all(c > lo + 0.05) and np.all(c < hi - 0.05), "hip joints not above the seat"
    # The thighs rest on the top: their capsules' lowest point is at the top, within 1 cm.
    bones, radii = body_capsules(motion.skeleton)
    r = float(radii[[k for k, (_, b) in enumerate(bones) if names[b] == "LeftLeg"][0]])
    legs = ["LeftUpLeg", "LeftLeg", "RightUpLeg", "RightLeg"]
    thigh_low = np.minimum.reduce([pos[:, names.index(n), 1] for n in legs]) - r
    assert abs(float(np.median(thigh_low[seated])) - top) < 0.01
    # Standing frames are well above and in front of the seat, not on it.
    standing = hips > hips.max() - 0.05
    assert np.all(hips[standing] > top + 0.5)


def test_walk_scene_desk_beside_the_path() -> None:
    import manipret as mp

    scene = Scene.from_file(EVAL / "source_12_01_walk_desk.json")
    tp = scene.task_plane()
    assert 0.70 <= tp.center[1] <= 0.74
    assert [scene.parts[i].name for i in scene.parts_with_role("support")] == ["floor"]
    motion = mp.load_bvh(_bvh("cmu_12_01_walk"), scale=CMU_SCALE)
    pos = motion.positions().reshape(-1, 3)
    desk = Scene([scene.parts[scene.part_index(tp.part)]], floor=None)
    d = desk.closest_points(pos).distance
    assert float(d.min()) > 0.25, f"a joint comes within {float(d.min()):.2f} m of the desk"
    # Beside the path, not across it: the walk's root passes the desk along its length.
    root = motion.root_positions
    z0, z1 = tp.polygon[:, 2].min(), tp.polygon[:, 2].max()
    assert root[:, 2].min() < z0 and root[:, 2].max() > z1
