"""Where the body is in the furniture on a seated case, per phase (issue 10, session 19).

Run: ``python benches/bench_seated_thighs.py [CASE ...] [--mocap ../shared/data/mocap]``
(default: the six CMU sits of ``manipret eval``).

Each case is run as ``manipret eval`` runs it (:func:`manipret.report.evaluation.run_case`)
and its output measured with the metric's own capsules (:mod:`manipret.report.volume`). Every
frame is put in a phase: *seated* (the pelvis's kept support contact on the seat),
*landing* (within :data:`LANDING` of sitting down or standing up) or *standing*; per phase
it prints the frames deeper than the metric's 1 mm, the deepest overlap (bone, part, where
along the bone) and the bones most often in. For the seated frames it also prints, per
thigh, where the thigh meets the seat's front rim: the distance of the thigh's axis from the
seat part there against its capsule radius, the hip joint's height above the seat's top
and the knee's height against it (a knee below the seat's top makes the thigh slope down over
the rim), and how far the ankle is behind the knee (a foot tucked back lowers the knee).

Measured at main 5af2fdb (session 19, helper rim19): frames deeper than 1 mm per phase
(standing / landing / seated, of 28 / 24 / 29 frames on 75_17, 35 / 24 / 16 on 75_18), the
deepest of each, and the seated thighs (medians):

* 75_17 -> club armchair: 10 / 4 / 0; thighs 7.5 mm under the desk's top standing, a hip
  joint 8.5 mm in the seat on landing frame 23; seated, the thighs rest 0.6-1.1 cm clear
  (the knees 8-11 cm above the seat: the feet are ahead of the knees);
* 75_17 -> tilted table + bar stool: 18 / 12 / 4; thighs 13.8 mm under the table standing
  (frame 70), a knee 13.4 mm in the table's frame on landing; seated, the hip end of the
  thigh 2.8 mm in the seat (the hip joints 4.8-4.9 cm above it against a 4.4 cm radius);
* 75_17 -> round table + piano bench: 19 / 13 / 19; knees 15.5 mm in the bench's front and
  thighs under the table's top standing (the bench stands 8.6 cm under the table: the body
  stands over the bench), 28.4 mm on landing frame 22; seated, 2-10 mm where the thigh
  crosses the bench's front rim: hip joints 8.2-8.7 cm above the cushion, knees 5.7-6.1 cm
  below its top, the ankles 17-20 cm behind the knees (the feet stay where the body stood:
  the capture never moves them), the thigh's axis 3.8-4.0 cm from the rim against 4.4;
* 75_18 -> pedestal desk + office armchair: 5 / 23 / 16; forearms 15.4 mm in the armrests
  sitting down, thighs 17.7 mm on landing; seated, every frame 2-4 mm at 71 % of the thigh
  (the seat's front roll), the ankles 10-11 cm behind the knees, the axis 4.1-4.2 cm from
  the seat;
* 75_18 -> island counter + swivel stool: 20 / 9 / 4; the thighs 17.9 mm in the stool and
  the counter standing, 33.5 mm on landing frame 16; seated 2.0 mm by the hip joint;
* 75_18 -> trestle table + folding stool: 15 / 5 / 8; thighs 12.2 mm under the table
  standing, 12.7 mm on landing; seated, thighs 1-2 mm at 40 % (the knees level with the
  seat's top, the ankles 17 cm behind them) and the left ankle 7.2 mm in the stool's frame.

Tried in session 19 on these six (none kept; the full eval's figures against main's 256
goals): the collision samples every 2 cm instead of 4 (seated-frame overlaps fell on all six,
e.g. pedestal frames with penetration 58.7 -> 32 %, trestle 37 -> 21 %, island depth 3.35 ->
2.60 cm; 247 goals, synthetic cases lost penetration frames, contacts and jumps); the same
with the collision weight scaled to keep its total (the gains went, 250); the thighs' collision
weight doubled alone (piano bench 63 -> 53 %, 2.84 -> 2.26 cm; 246: synth_typing and
synth_writing got bones through the desk); hip room judging the thighs down to the feet's
landing points (tilts saturated at 40°, deeper on four cases); a post-solve extra tilt for
the solved thighs (piano landing 2.84 -> 2.01 cm, seated frames 8 -> 7 mm, jerk lost); a perch
whose landing frames no longer hold every seated frame back (demo depth 3.12 -> 1.82 cm,
frames 71 -> 28 %, but its jerk ×1.99 -> ×2.53 and the piano bench's ×1.42 -> ×1.66); a 4 mm
higher seated pelvis (little change, a support error 7.9 mm); the feet pins shifted 6-12 cm
forward for the whole clip (no effect: leg room scales the shift to zero where the standing
frames' legs cannot reach it).
"""

from __future__ import annotations

import argparse
from collections import Counter
from pathlib import Path

import numpy as np
from manipret.body.capsules import CAPSULE_RADII, capsule_samples
from manipret.constants import DEFAULT_HEIGHT, PENETRATION_TOLERANCE
from manipret.report import evaluation as ev
from manipret.report.volume import _depths
from manipret.retargeting.legs import seat_parts
from manipret.scene.scene import Scene
from manipret.scene.workplace import workplace_of

#: Frames (s) either side of sitting down or standing up that count as landing.
LANDING = 0.2
CMU_SITS = [c.name for c in ev.default_cases() if c.capture and c.capture.startswith("75_")]


def phases(seated: np.ndarray, width: int) -> np.ndarray:
    """``(F,)`` str: ``landing`` within ``width`` frames of a change of ``seated (F,)`` (on
    either side: sitting down, standing up), else ``seated`` or ``standing``."""
    change = np.flatnonzero(np.diff(seated.astype(int))) + 0.5
    out = np.where(seated, "seated", "standing").astype(object)
    for f in range(len(seated)):
        if change.size and np.min(np.abs(change - f)) <= width:
            out[f] = "landing"
    return out


def rim_report(sk, pos: np.ndarray, seats: Scene, forward: np.ndarray) -> list[str]:
    """Per thigh of the frames ``pos (n, J, 3)``: medians (cm) of the thigh axis's least
    distance to the seats, the hip joint's and the knee's heights above the seat's top
    straight under the hip joint and the ankle's distance behind the knee along
    ``forward``."""
    r = CAPSULE_RADII["thigh"] * sk.stature / DEFAULT_HEIGHT
    down = np.tile(np.array([0.0, -1.0, 0.0], dtype=np.float32), (len(pos), 1))
    lines = []
    for side in ("left", "right"):
        h, k, a = (sk.role(f"{side}_{x}") for x in ("thigh", "shin", "foot"))
        t = np.linspace(0.0, 1.0, 41)[None, :, None]
        axis = pos[:, h, None] + (pos[:, k, None] - pos[:, h, None]) * t
        cp = seats.closest_points(axis.reshape(-1, 3).astype(np.float32))
        d = np.asarray(cp.distance, dtype=np.float64).reshape(len(pos), -1).min(axis=1)
        hit = seats.raycast(pos[:, h].astype(np.float32), down, max_distance=1.0)
        top = pos[:, h, 1] - np.asarray(hit.distance, dtype=np.float64)
        below = np.isfinite(top)
        behind = (pos[:, k] - pos[:, a]) @ forward
        heights = "no seat straight below the hip joint"
        if below.any():
            hip = np.median(pos[below, h, 1] - top[below]) * 100
            knee = np.median(pos[below, k, 1] - top[below]) * 100
            heights = f"hip {hip:+.1f} cm and knee {knee:+.1f} cm above the seat's top"
        lines.append(
            f"    {side} thigh: axis {np.median(d) * 100:.1f} cm from the seat (radius "
            f"{r * 100:.1f}), {heights}, ankle {np.median(behind) * 100:.1f} cm behind the knee"
        )
    return lines


def report(name: str, mocap: Path | None) -> None:
    """Print the phases' overlaps of case ``name``."""
    case = next(c for c in ev.default_cases() if c.name == name)
    loaded = ev._load_case(case, mocap, None)
    if isinstance(loaded, str):
        print(f"{name}: skipped ({loaded})")
        return
    _, _, target = loaded
    res = ev.run_case(case, mocap=mocap, keep_result=True).result
    sk = res.motion.skeleton
    pos = np.asarray(res.motion.positions(), dtype=np.float64)
    seated = np.zeros(len(pos), dtype=bool)
    for c in res.contacts:
        if c.joint == "pelvis" and c.status == "kept":
            seated[c.frame] = True
    width = int(round(LANDING * res.motion.fps))
    phase = phases(seated, width)
    cs = capsule_samples(sk)
    depth, part = _depths(cs, cs.points(pos), target, True)
    names = [f"{sk.names[a]}>{sk.names[b]}" for a, b in cs.bones]
    print(f"{name} ({len(pos)} frames)")
    for ph in ("standing", "landing", "seated"):
        rows = np.flatnonzero(phase == ph)
        deep = rows[depth[rows].max(axis=1, initial=-1.0) > PENETRATION_TOLERANCE]
        line = f"  {ph}: {len(rows)} frames, {len(deep)} deeper than 1 mm"
        if len(deep):
            f, s = np.unravel_index(int(np.argmax(depth[deep])), depth[deep].shape)
            fr, pi = int(deep[f]), int(part[deep[f], s])
            where = "floor" if pi < 0 else target.parts[pi].name
            line += (f"; deepest {depth[fr, s] * 1000:.1f} mm, {names[cs.bone[s]]} "
                     f"(t = {cs.t[s]:.2f}) in {where}, frame {fr}")  # fmt: skip
            bones = Counter()
            for fr in deep:
                for b in {names[cs.bone[s]] for s in np.flatnonzero(depth[fr] > 0.001)}:
                    bones[b] += 1
            line += "; " + ", ".join(f"{b} {n}" for b, n in bones.most_common(3))
        print(line)
        seats = seat_parts(target)
        if ph == "seated" and len(rows) and seats is not None:
            fwd = np.asarray(workplace_of(target).forward, dtype=np.float64) * [1.0, 0.0, 1.0]
            print("\n".join(rim_report(sk, pos[rows], seats, fwd / np.linalg.norm(fwd))))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cases", nargs="*", default=CMU_SITS)
    ap.add_argument("--mocap", default=None)
    args = ap.parse_args()
    mocap = ev.find_mocap(args.mocap)
    for name in args.cases:
        report(name, mocap)


if __name__ == "__main__":
    main()
