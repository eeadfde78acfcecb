"""The generator's poses measured from the pose alone (:func:`manipret.training.train_generator`):
hands against the task surface and the body against the furniture, at workplaces it never saw."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from manipret.scene.scene import Scene
from manipret.scene.workplace import Workplace
from manipret.synth.poses import participants, synthetic_workplace

__all__ = ["hand_gap", "evaluate_generator", "seat_for"]


def seat_for(desk_height: float) -> str:
    """The seat of :func:`manipret.training.generator_workplaces` at a desk this high: a
    chair below 0.86 m, a stool up to 1.0 m, none (standing) above."""
    return "chair" if desk_height < 0.86 else ("stool" if desk_height <= 1.0 else "none")


def hand_gap(skeleton: Any, positions: NDArray, wp: Workplace) -> NDArray[np.float64]:
    """Gap ``(n, 2)`` (m) between each hand's capsule and the task surface, from the pose
    alone: the smallest signed distance of the hand bone's axis (hand joint to hand end,
    9 samples) to the task part, less the hand capsule's radius (0: resting on it; > 0:
    above it; < 0: in it)."""
    from manipret.body.capsules import body_capsules

    assert wp.scene is not None
    task = Scene([p for p in wp.scene.parts if p.role == "task"], floor=None)
    bones, radii = body_capsules(skeleton)
    out = np.zeros((positions.shape[0], 2))
    t = np.linspace(0.0, 1.0, 9)
    for k, (hand, end) in enumerate((("left_hand", "left_hand_end"),
                                     ("right_hand", "right_hand_end"))):  # fmt: skip
        a, b = skeleton.role(hand), skeleton.role(end)
        r = float(radii[[i for i, (p, c) in enumerate(bones) if p == a and c == b][0]])
        pts = positions[:, a, None] + (positions[:, b] - positions[:, a])[:, None] * t[:, None]
        sd = task.closest_points(pts.reshape(-1, 3).astype(np.float32)).signed_distance
        out[:, k] = np.asarray(sd, dtype=np.float64).reshape(len(pts), -1).min(axis=1) - r
    return out


def evaluate_generator(gen: Any, seed: int = 0) -> tuple[float, float, float]:
    """Median and largest |hand gap| to the task surface (:func:`hand_gap`, m) and deepest
    capsule penetration (m) of generated poses at unseen workplaces (desk heights between
    the training ones, tilts 7.5° and 22.5°, seats not in the training set)."""
    from manipret.report.volume import capsule_penetration

    people = participants(10, seed=seed)
    rng = np.random.default_rng(seed + 7)
    gaps, worst_pen = [], 0.0
    for h in (0.655, 0.805, 0.955, 1.105):
        for tilt in (7.5, 22.5):
            wp = synthetic_workplace(h, tilt, seat_for(h), h - 0.25)
            assert wp.scene is not None
            for person in people[::3]:
                n = 4
                lat = rng.uniform(0.08, 0.16, n)
                dep = rng.uniform(0.12, 0.26, n)
                hands = {
                    "left_hand": wp.on_plane(lat, dep, 0.04),
                    "right_hand": wp.on_plane(-lat, dep, 0.04),
                }
                rot, root, _ = gen.generate(
                    person.skeleton, wp.edge, wp.forward, wp.normal, wp.floor, hands, scene=wp.scene
                )
                pos = person.skeleton.forward(rot, root)
                gaps.append(np.abs(hand_gap(person.skeleton, pos, wp)).ravel())
                pen = capsule_penetration(person.skeleton, pos, wp.scene)
                worst_pen = max(worst_pen, pen.max_depth)
    g = np.concatenate(gaps)
    return float(np.median(g)), float(g.max()), worst_pen
