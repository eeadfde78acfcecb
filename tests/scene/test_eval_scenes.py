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
}


def _seat_front_z(scene: Scene, seat_part: int, triangles: np.ndarray) -> float:
    p = scene.parts[seat_part]
    return float(p.vertices[p.faces[triangles]][..., 2].max())


def test_every_eval_scene_is_checked() -> None:
    on_disk = {p.stem for p in EVAL.glob("*.json")}
    targets = {n for n in on_disk if not n.startswith("source_")}
    assert targets == set(TARGETS), "eval scenes and TARGETS differ"
    assert len(targets) >= 8


def test_documented() -> None:
    doc = DOC.read_text(encoding="utf-8")
    for name in TARGETS:
        assert f"`{name}`" in doc, f"{name} not described in EVAL_FURNITURE.md"
    for folder in sorted(p.parent.name for p in data_path("furniture").glob("*/*.obj")):
        if folder != "synthetic":
            assert f"`{folder}`" in doc, f"furniture {folder} missing from EVAL_FURNITURE.md"


def check_target(path: Path, exp: Expect) -> None:
    """Assert the documented placement of the target scene at ``path``."""
    scene = Scene.from_file(path)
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
