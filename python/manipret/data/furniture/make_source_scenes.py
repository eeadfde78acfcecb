"""Write the source scenes of the real captures, ``../scenes/eval/source_*.json``.

Usage (the package importable; the BVH files are not in the repository)::

    PYTHONPATH=python python make_source_scenes.py ../shared/data/mocap

- ``75_17.bvh``, ``75_18.bvh`` (CMU sits): the seated frames are those whose pelvis (``Hips``)
  is within ``STEADY`` of its median over the lowest frames (pelvis within 3 cm of its minimum);
  a procedural seat without backrest (:func:`manipret.synth.furniture.chair`) is put under the
  hip joints, facing the knees, its top at the median over those frames of the thighs' lowest
  capsule point (hip or knee joint height minus the thigh capsule radius of
  :mod:`manipret.body.capsules`), i.e. where the thighs rest. The seat meshes are written to
  ``captureSeats/`` (metres, Y up).
- ``cmu_12_01_walk.bvh`` (a walk along +Z): the bundled ``lbDesk`` beside the path, its knee
  side toward the path, ``WALK_GAP`` beyond the widest any joint gets from the path; no seat.
  (A scene with no furniture at all cannot be written: the scene format needs a non-empty
  ``parts`` list.)
Deterministic; the output is committed. Prints the figures quoted in EVAL_FURNITURE.md.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any

import manipret as mp
import numpy as np
import trimesh
from manipret.body.capsules import body_capsules
from manipret.report.volume import capsule_penetration
from manipret.scene.scene import Scene
from manipret.synth.furniture import chair

HERE = Path(__file__).resolve().parent
OUT = HERE.parent / "scenes" / "eval"
SEATS = HERE / "captureSeats"

#: BVH scale of the CMU captures (inches × 0.056444 → metres, as used throughout).
CMU_SCALE = 0.056444
#: Seated frames: pelvis within this of its median over the lowest frames, metres.
STEADY = 0.01
#: Seat size, metres: width (X), depth (Z); the seat's centre is SEAT_FORWARD ahead of the
#: hip joints, so it carries the buttocks and the back of the thighs and stays clear of the
#: calves while the subject stands in front of it.
SEAT_WIDTH, SEAT_DEPTH, SEAT_FORWARD = 0.44, 0.30, -0.01
#: Gap between the walk's widest joint and the desk, metres.
WALK_GAP = 0.30

SITS = {"75_17": "a CMU sit-down / stand-up on a very low seat", "75_18": "a CMU sit on a low seat"}


def sit_scene(mocap: Path, take: str) -> dict[str, Any]:
    """Source scene of a CMU sit: a seat under the seated pelvis, top where the thighs rest."""
    motion = mp.load_bvh(mocap / f"{take}.bvh", scale=CMU_SCALE)
    pos = motion.positions().astype(np.float64)
    names = list(motion.skeleton.names)
    j = names.index
    hips = pos[:, j("Hips"), 1]
    low = hips < hips.min() + 0.03
    seated = np.nonzero(np.abs(hips - np.median(hips[low])) <= STEADY)[0]
    bones, radii = body_capsules(motion.skeleton)
    r_thigh = float(radii[[k for k, (_, c) in enumerate(bones) if names[c] == "LeftLeg"][0]])
    legs = ["LeftUpLeg", "LeftLeg", "RightUpLeg", "RightLeg"]
    thigh_low = np.minimum.reduce([pos[:, j(n), 1] for n in legs]) - r_thigh
    top = round(float(np.median(thigh_low[seated])), 3)
    hip_mid = (pos[:, j("LeftUpLeg")] + pos[:, j("RightUpLeg")]) / 2
    knee_mid = (pos[:, j("LeftLeg")] + pos[:, j("RightLeg")]) / 2
    c = np.median(hip_mid[seated], axis=0)
    fwd = np.median(knee_mid[seated] - hip_mid[seated], axis=0)
    yaw = round(math.degrees(math.atan2(fwd[0], fwd[2])))
    ahead = np.array([math.sin(math.radians(yaw)), 0.0, math.cos(math.radians(yaw))])
    centre = np.round(np.array([c[0], 0.0, c[2]]) + SEAT_FORWARD * ahead, 3)
    seat = chair(seat_height=top, seat_width=SEAT_WIDTH, seat_depth=SEAT_DEPTH, backrest=False)
    mesh = trimesh.Trimesh(seat.vertices.astype(np.float64), seat.faces, process=False)
    SEATS.mkdir(exist_ok=True)
    mesh_name = f"seat_{take}.obj"
    blob = mesh.export(file_type="obj", header=None, include_normals=False)
    (SEATS / mesh_name).write_text(
        f"# {mesh_name}: procedural seat (manipret.synth.furniture.chair, no backrest), top at "
        f"{top} m, {SEAT_WIDTH} x {SEAT_DEPTH} m; made by make_source_scenes.py; CC0.\n"
        + str(blob),
        encoding="utf-8",
    )
    doc = {
        "name": f"source_{take}",
        "description": f"Source scene of {take}.bvh ({SITS[take]}, scale {CMU_SCALE}): a "
        f"procedural seat without backrest, top at {top} m where the thighs rest in the seated "
        f"frames {seated.min()}-{seated.max()}, under the hip joints, facing the knees "
        f"(yaw {yaw} deg). Metres.",
        "units": "m",
        "up": "y",
        "floor": 0.0,
        "parts": [
            {
                "name": "seat",
                "role": "support",
                "mesh": f"../../furniture/captureSeats/{mesh_name}",
                "position": [float(centre[0]), 0.0, float(centre[2])],
                "yaw_deg": yaw,
            }
        ],
    }
    placed = Scene.from_file(_write(doc))
    scene = Scene([p for p in placed.parts if p.name != "floor"], floor=None)
    cp = capsule_penetration(motion.skeleton, pos, scene, floor=False)
    pen = cp.depth
    bad = np.nonzero(pen > cp.threshold)[0]
    print(
        f"{take}: {motion.n_frames} frames, seated {seated.min()}-{seated.max()} "
        f"({len(seated)}), pelvis {np.median(hips[seated]):.3f} m, hip joints "
        f"{np.median(hip_mid[seated, 1]):.3f} m, seat top {top} m, centre {centre.tolist()}, "
        f"yaw {yaw}; capsule overlap median {np.median(pen[seated]) * 100:.1f} cm on the seated "
        f"frames, max {cp.max_depth * 100:.1f} cm (frame {cp.worst_frame}, {cp.worst_bone}), "
        f"> {cp.threshold * 100:g} cm on frames {bad.tolist()} ({cp.per_bone}), > 1 cm on "
        f"{np.nonzero(pen > 0.01)[0].tolist()}"
    )
    return doc


def walk_scene(mocap: Path) -> dict[str, Any]:
    """Source scene of the walk: a desk beside the path, no seat."""
    motion = mp.load_bvh(mocap / "cmu_12_01_walk.bvh", scale=CMU_SCALE)
    pos = motion.positions().astype(np.float64)
    path_x = float(np.median(pos[:, 0, 0]))
    reach = float(np.abs(pos[:, :, 0] - path_x).max())
    z_mid = float((pos[:, 0, 2].min() + pos[:, 0, 2].max()) / 2)
    # lbDesk: 160 × 80 cm, knee side toward native +Z; yaw -90 turns it toward -X (the path).
    x = round((path_x + reach + WALK_GAP + 0.40) * 100, 1)
    doc = {
        "name": "source_12_01_walk_desk",
        "description": "Source scene of cmu_12_01_walk.bvh (a walk along +Z, scale "
        f"{CMU_SCALE}): the lbDesk beside the path, its knee side toward the path, its near edge "
        f"{WALK_GAP * 100:.0f} cm beyond the widest joint ({reach:.2f} m from the path); no "
        "seat. Centimetres.",
        "units": "cm",
        "up": "y",
        "floor": 0.0,
        "parts": [
            {
                "name": "desk",
                "role": "task",
                "mesh": "../../furniture/lbDesk/lbDesk.obj",
                "position": [x, 0, round(z_mid * 100, 1)],
                "yaw_deg": -90,
            }
        ],
    }
    placed = Scene.from_file(_write(doc))
    scene = Scene([p for p in placed.parts if p.name != "floor"], floor=None)
    d = scene.closest_points(pos.reshape(-1, 3)).distance
    print(
        f"walk: {motion.n_frames} frames, path x {path_x:.3f} m, z {pos[:, 0, 2].min():.2f} to "
        f"{pos[:, 0, 2].max():.2f} m, widest joint {reach:.2f} m from the path, desk at x "
        f"{x / 100:.3f} m; nearest joint to the desk {float(d.min()):.3f} m"
    )
    return doc


def _write(doc: dict[str, Any]) -> Path:
    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / f"{doc['name']}.json"
    path.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    return path


def main(mocap: str) -> None:
    for take in SITS:
        sit_scene(Path(mocap), take)
    walk_scene(Path(mocap))


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    main(sys.argv[1])
