"""Write the evaluation target scenes ``../scenes/eval/*.json`` (desk/table + seat pairs).

Run with the package importable (``PYTHONPATH=python python make_eval_scenes.py``) after
``make_eval_furniture.py``. Deterministic; the output is committed.

Placement, as people place furniture: the table is turned 180° so that its user side faces -Z
(as in the bundled ``office`` scene); the seat faces +Z, centred on the knee space, and is pushed
toward the table until its seat's front edge is ``UNDER`` under the table's front edge, or until
any part of it comes within ``CLEARANCE`` of the table (armrests against the top, a seat against
a pedestal), whichever comes first. A standing table gets no seat (or a bar stool).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import trimesh
from manipret.scene.scene import Part, Scene

HERE = Path(__file__).resolve().parent
OUT = HERE.parent / "scenes" / "eval"

#: Seat front edge this far under the table's front edge, metres.
UNDER = 0.05
#: Smallest gap between seat and table, metres.
CLEARANCE = 0.015
#: Step when pulling the seat back, metres.
STEP = 0.005


@dataclass(frozen=True)
class Pair:
    """One scene: table folder, seat folder (or None), knee-space centre (native X, cm)."""

    name: str
    table: str
    seat: str | None
    tests: str
    knee_x_cm: float = 0.0


PAIRS: tuple[Pair, ...] = (
    Pair(
        "pedestal_desk_office_armchair",
        "raziDesk",
        "officeArmchair",
        "a desk with a drawer pedestal and a side tower with shelves (narrow 54 cm knee space "
        "under a drawer whose underside is at 65 cm, a 31 cm deep shelf board at 37 cm in the "
        "back of the knee space, its front 20 cm behind the desk edge); an office chair whose "
        "armrests (top ~66 cm) stop at that drawer",
        knee_x_cm=11.5,
    ),
    Pair(
        "pedestal_desk_lounge_armchair",
        "raziDesk",
        "loungeArmchair",
        "the pedestal desk with a low, reclined lounge armchair (seat ~35 cm) that is wider than "
        "the knee space, so it stays in front of the desk",
        knee_x_cm=11.5,
    ),
    Pair(
        "trestle_table_stacking_chair",
        "trestleTable",
        "stackingChair",
        "a long (2.35 m) trestle table: a stretcher at 29-37 cm and V braces up to the top, "
        "all in its middle plane 50 cm behind the edge (a foot rest within reach of the feet); "
        "a plain stacking chair",
    ),
    Pair(
        "trestle_table_folding_stool",
        "trestleTable",
        "foldingStool",
        "the trestle table with a folding camp stool: no backrest, X legs, seat ~46 cm",
    ),
    Pair(
        "tilted_table_bar_stool",
        "technicalTableTilted",
        "barStoolBackrest",
        "a technical table whose board tilts 15° toward the user (front edge ~95 cm, back ~124 "
        "cm); a bar stool with a small backrest and a foot ring (seat ~74 cm)",
    ),
    Pair(
        "technical_table_swivel_stool",
        "technicalTable",
        "swivelStool",
        "a wide, flat, 95 cm technical table on T-legs with a crank under the front; a swivel "
        "stool with a backrest on a central column (seat ~60 cm)",
    ),
    Pair(
        "standing_table",
        "standingTable",
        None,
        "a standing-height (1.01 m) technical table with a cross bar and no seat: the support is "
        "the floor only",
    ),
    Pair(
        "standing_table_wood_stool",
        "standingTable",
        "woodStool",
        "the standing table with a tall wooden stool without backrest (seat 78 cm, two rungs)",
    ),
    Pair(
        "round_table_tulip_armchair",
        "oakTable",
        "tulipArmchair",
        "a round dining table on a central pedestal (no front edge, a wide foot); a tulip "
        "armchair on a single foot with arms curving into the backrest",
    ),
    Pair(
        "round_table_piano_bench",
        "oakTable",
        "pianoBench",
        "the round pedestal table with a wide piano bench (no backrest, seat ~52 cm)",
    ),
    Pair(
        "island_counter_swivel_stool",
        "islandCounter",
        "swivelStool",
        "a kitchen island (88.5 cm) with shelves below and only a 30 cm counter overhang as "
        "knee space; the swivel stool",
    ),
    Pair(
        "foot_bar_desk_osaka_chair",
        "footBarDesk",
        "osakaChair",
        "the source scene's own desk and chair (office), with a 3 cm foot bar added 10 cm above "
        "the floor and 25 cm behind the desk edge, where the feet go",
    ),
    Pair(
        "lb_desk_club_armchair",
        "lbDesk",
        "clubArmchair",
        "the source scene's desk (lbDesk) with a wide upholstered club armchair (seat ~39 cm, "
        "armrests 71 cm high, so it stays in front of the desk)",
    ),
)


def _mesh_cm(folder: str) -> Any:
    return trimesh.load(
        HERE / folder / f"{folder}.obj",
        force="mesh",
        process=False,
        skip_materials=True,
    )


def _world(mesh: Any, yaw_deg: float, pos_m: np.ndarray) -> np.ndarray:
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    rot = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.asarray(mesh.vertices, np.float64) * 0.01 @ rot.T + pos_m


def place(pair: Pair) -> dict[str, Any]:
    """The scene document of ``pair`` (centimetres, Y up)."""
    table = _mesh_cm(pair.table)
    tv = _world(table, 180.0, np.zeros(3))
    desk_only = Scene([Part("table", "task", tv, np.asarray(table.faces))], floor=None)
    edge_z = float(desk_only.task_plane().polygon[:, 2].min())
    mesh_rel = f"../../furniture/{pair.table}/{pair.table}.obj"
    parts: list[dict[str, Any]] = [
        {"name": "table", "role": "task", "mesh": mesh_rel, "position": [0, 0, 0], "yaw_deg": 180}
    ]
    if pair.seat is not None:
        seat = _mesh_cm(pair.seat)
        x = -pair.knee_x_cm * 0.01  # the 180° yaw mirrors native X
        sv0 = _world(seat, 0.0, np.zeros(3))
        alone = Scene([Part("seat", "support", sv0, np.asarray(seat.faces))], floor=0.0)
        reg = alone.support_regions().seats[0]
        front_z = float(sv0[np.asarray(seat.faces)[reg.triangles]][..., 2].max())
        pts, _ = trimesh.sample.sample_surface(seat, 20000, seed=0)
        pts = np.vstack([np.asarray(seat.vertices), pts]) * 0.01
        z = edge_z + UNDER - front_z
        for _ in range(200):
            d = desk_only.closest_points(pts + np.array([x, 0.0, z])).distance
            if float(d.min()) >= CLEARANCE:
                break
            z -= STEP
        else:
            raise RuntimeError(f"{pair.name}: no clear seat position within 1 m")
        parts.append(
            {
                "name": "seat",
                "role": "support",
                "mesh": f"../../furniture/{pair.seat}/{pair.seat}.obj",
                "position": [round(x * 100, 1) + 0.0, 0, round(z * 100, 1)],
                "yaw_deg": 0,
            }
        )
    return {
        "name": pair.name,
        "description": f"Evaluation target scene: {pair.tests}. User side toward -Z, seat facing "
        "+Z. Real CC0 meshes (python/manipret/data/furniture/EVAL_FURNITURE.md), centimetres.",
        "units": "cm",
        "up": "y",
        "floor": 0.0,
        "parts": parts,
    }


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    for pair in PAIRS:
        doc = place(pair)
        (OUT / f"{pair.name}.json").write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
        print(pair.name, [p.get("position") for p in doc["parts"]])


if __name__ == "__main__":
    main()
