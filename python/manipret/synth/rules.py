"""The interaction rules of the synthetic data: a table of ranges, one row per interaction type.

Each of the paper's **12 interaction types** is a :class:`Rule`: whether it is manipulating,
and an ordered tuple of steps (:class:`Bend`, :class:`HandsOn`, :class:`GazeDesk`, …), each with
the random ranges (:class:`R`) it draws from. :func:`rules` applies the common part (pelvis on
the seat or standing behind the edge, feet on the floor) and then the type's steps, in table
order, to a batch of ``n`` IK problems (:class:`Batch`). Lengths are for a body 1.75 m tall
and scale with the body (``s = height / 1.75``); angles are radians; lateral offsets are to
the user's left, depths into the work surface from its front edge.

* manipulating: ``typing``, ``writing``, ``reading``, ``mouse``, ``handling``, ``eating``;
* not manipulating: ``leaning_back``, ``elbow_rest``, ``phone_call``, ``stretching``,
  ``looking_away``, ``head_rest`` (an elbow may rest on the desk, the eyes are elsewhere).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from manipret.body.rotations import quat_from_axis_angle, quat_multiply
from manipret.body.skeleton import Skeleton
from manipret.constants import SEATED_PELVIS_HEIGHT, UP
from manipret.errors import InputError
from manipret.scene.workplace import Workplace
from manipret.synth.steps import (
    ArmsUp,
    Batch,
    Bend,
    Ctx,
    ElbowOnDesk,
    GazeAway,
    GazeDesk,
    Glance,
    HandsBehindHead,
    HandsOn,
    HandsOnEdge,
    HeadDown,
    LapHand,
    Lean,
    LeanOnElbow,
    LookAtDesk,
    N,
    PhoneAtEar,
    R,
    Reach,
    Rng,
    Shrunk,
    Slide,
    Slouch,
    ToMouth,
    Twist,
    U,
)

__all__ = [
    "INTERACTION_TYPES",
    "MANIPULATING",
    "RULES",
    "CLASSIFIER_RULES",
    "Rule",
    "R",
    "U",
    "N",
    "Batch",
    "Shrunk",
    "rules",
]


@dataclass(frozen=True)
class Rule:
    """One interaction type: manipulating or not, and its steps in the order they draw."""

    manipulating: bool
    steps: tuple[Any, ...]


#: The 12 interaction types of the paper.
RULES: dict[str, Rule] = {
    "typing": Rule(True, (
        Bend(U(0.04, 0.16)),
        HandsOn(U(0.09, 0.17), U(0.09, 0.17, -1), U(0.12, 0.26), U(0.12, 0.26), U(0.04, 0.07), U(0.0, 0.25)),
        GazeDesk(N(0, 0.06), U(0.18, 0.45), U(0.0, 0.2)),
        Glance(0.2, U(0.2, 0.5), U(-0.15, 0.15)),
        Reach(0.1, U(0.4, 0.85)),
        Slouch(N(0.0, 0.06), N(0.0, 0.05)),
    )),
    "writing": Rule(True, (
        Bend(U(0.10, 0.22)),
        HandsOn(U(0.10, 0.25), U(0.02, 0.14, -1), U(0.10, 0.30), U(0.14, 0.30), U(0.03, 0.05), U(0.4, 0.9),
                depth_first=True),
        GazeDesk(U(0.0, 0.12, -1), N(0, 0.04), follow_hand=True),
        Glance(0.2, U(0.2, 0.5), U(-0.15, 0.15)),
        Reach(0.1, U(0.4, 0.85)),
        Slouch(N(0.0, 0.06), N(0.0, 0.05)),
    )),
    "reading": Rule(True, (
        Bend(U(0.06, 0.20)),
        HandsOn(U(0.11, 0.2), U(0.11, 0.2, -1), U(0.08, 0.22), U(0.08, 0.22), U(0.05, 0.10), U(0.3, 1.0)),
        GazeDesk(N(0, 0.05), U(0.18, 0.34), U(0.0, 0.08)),
        Glance(0.2, U(0.2, 0.5), U(-0.15, 0.15)),
        Reach(0.1, U(0.4, 0.85)),
        Slouch(N(0.0, 0.06), N(0.0, 0.05)),
    )),
    "mouse": Rule(True, (
        Bend(U(0.04, 0.14)),
        HandsOn(U(0.08, 0.2), U(0.24, 0.40, -1), U(0.04, 0.16), U(0.14, 0.30), U(0.03, 0.05), U(0.0, 0.15)),
        LapHand(1.0, 0.4),
        Twist(U(-0.15, 0.0)),
        GazeDesk(N(-0.1, 0.1), U(0.2, 0.5), U(0.0, 0.3)),
        Glance(0.2, U(0.2, 0.5), U(-0.15, 0.15)),
        Reach(0.1, U(0.4, 0.85)),
        Slouch(N(0.0, 0.06), N(0.0, 0.05)),
    )),
    "handling": Rule(True, (
        Bend(U(0.08, 0.2)),
        HandsOn(U(0.04, 0.14), U(0.04, 0.14, -1), U(0.18, 0.36), U(0.18, 0.36), U(0.05, 0.14), U(0.6, 1.3)),
        GazeDesk(N(0, 0.04), U(0.22, 0.36), U(0.03, 0.12)),
        Glance(0.2, U(0.2, 0.5), U(-0.15, 0.15)),
        Reach(0.1, U(0.4, 0.85)),
        Slouch(N(0.0, 0.06), N(0.0, 0.05)),
    )),
    "eating": Rule(True, (
        Bend(U(0.08, 0.18)),
        HandsOn(U(0.08, 0.2), U(0.05, 0.15, -1), U(0.08, 0.2), U(0.12, 0.25), U(0.03, 0.06), U(0.2, 0.7)),
        ToMouth(0.5, U(0.3, 1.0)),  # half of the time the fork is on its way to the mouth
        GazeDesk(N(0, 0.06), U(0.12, 0.30)),
        Glance(0.2, U(0.2, 0.5), U(-0.15, 0.15)),
        Reach(0.1, U(0.4, 0.85)),
        Slouch(N(0.0, 0.06), N(0.0, 0.05)),
    )),
    "leaning_back": Rule(False, (
        Slide(U(0.06, 0.12)),  # away from the backrest the trunk leans against
        Lean(U(0.08, 0.22, -1)),
        Bend(U(-0.08, 0.02)),
        HandsBehindHead(0.4),
        GazeAway(N(0, 0.3), U(-0.05, 0.35)),
        LookAtDesk(0.25, N(0, 0.1), U(0.1, 0.4)),
        Slouch(N(0.0, 0.06), N(0.0, 0.05)),
    )),
    "elbow_rest": Rule(False, (
        Slide(U(0.04, 0.09)),  # leaning on an elbow, people slide forward on the seat
        Bend(U(0.15, 0.30)),
        Lean(U(0.05, 0.2)),
        ElbowOnDesk(U(0.10, 0.2), U(0.02, 0.10)),
        GazeAway(N(0, 0.45), U(-0.25, 0.2)),
        LookAtDesk(0.35, N(0, 0.1), U(0.1, 0.4)),
        Slouch(N(0.0, 0.06), N(0.0, 0.05)),
    )),
    "phone_call": Rule(False, (
        Slide(U(0.06, 0.12)),  # away from the backrest the trunk leans against
        Bend(U(-0.05, 0.1)),
        PhoneAtEar(0.6, U(0.1, 0.25), U(0.0, 0.1)),
        GazeAway(U(0.25, 1.0), U(-0.15, 0.25), either_side=True),
        LookAtDesk(0.3, N(0, 0.1), U(0.05, 0.35)),
        Slouch(N(0.0, 0.06), N(0.0, 0.05)),
    )),
    "stretching": Rule(False, (
        Lean(U(0.05, 0.2, -1)),
        Bend(U(-0.15, 0.0)),
        ArmsUp(U(0.25, 0.42), U(0.05, 0.3), U(-0.05, 0.2)),
        GazeAway(N(0, 0.3), U(0.05, 0.6)),
        Slouch(N(0.0, 0.04), N(0.0, 0.04)),
    )),
    "looking_away": Rule(False, (
        Bend(U(0.02, 0.14)),
        HandsOn(U(0.09, 0.2), U(0.09, 0.2, -1), U(0.05, 0.24), U(0.05, 0.24), U(0.04, 0.07), U(0.0, 0.4)),
        GazeAway(U(0.7, 1.35), U(-0.25, 0.15), either_side=True),
        Reach(0.15, U(0.2, 0.8)),
        Slouch(N(0.0, 0.06), N(0.0, 0.05)),
    )),
    "head_rest": Rule(False, (
        Slide(U(0.08, 0.14)),  # slid forward on the seat, trunk folded over the desk
        Bend(U(0.45, 0.6)),
        Lean(U(0.3, 0.5)),
        HeadDown((U(0.2, 0.28), U(0.02, 0.10)), U(0.3, 0.9), (N(0, 0.03), U(0.0, 0.1), U(0.12, 0.2))),
        GazeDesk(N(0, 0.05), U(0.05, 0.2)),
        Glance(0.3, U(0.2, 0.9), U(-0.3, 0.0)),
        Slouch(N(0.0, 0.04), N(0.0, 0.04)),
    )),
}  # fmt: skip

#: The rules of the classifier's training data (:func:`manipret.training.classifier_dataset`):
#: :data:`RULES` with a wider spread within some types, as people vary. The synthetic clips
#: (:func:`manipret.synth.poses.synthesize_clip`, the eval's sources) keep :data:`RULES`.
#:
#: * ``elbow_rest``: :class:`~manipret.synth.steps.LeanOnElbow` (with :data:`RULES`' elbow
#:   rest 99 % of the poses missed their targets or put the upper arm into the desk and were
#:   dropped: the type was all but missing from the data);
#: * ``looking_away``: one hand (or both) on the lap now and then;
#: * ``leaning_back``: the hands that are not behind the head rest on the desk near its edge
#:   a third of the time (as in the clips, where a seat close to the desk puts the lap there);
#: * ``head_rest``: the head turned to one side, the eyes off the desk, a third of the time.
CLASSIFIER_RULES: dict[str, Rule] = {
    **RULES,
    "elbow_rest": Rule(False, (
        Slide(U(0.04, 0.09)),
        Bend(U(0.15, 0.30)),
        Lean(U(0.05, 0.2)),
        LeanOnElbow(U(0.10, 0.2), U(0.03, 0.10)),
        GazeAway(N(0, 0.45), U(-0.25, 0.2)),
        LookAtDesk(0.35, N(0, 0.1), U(0.1, 0.4)),
        Slouch(N(0.0, 0.06), N(0.0, 0.05)),
    )),
    "looking_away": Rule(False, (
        Bend(U(0.02, 0.14)),
        HandsOn(U(0.09, 0.2), U(0.09, 0.2, -1), U(0.05, 0.24), U(0.05, 0.24), U(0.04, 0.07), U(0.0, 0.4)),
        LapHand(1.0, 0.2),
        LapHand(-1.0, 0.15),
        GazeAway(U(0.7, 1.35), U(-0.25, 0.15), either_side=True),
        Reach(0.15, U(0.2, 0.8)),
        Slouch(N(0.0, 0.06), N(0.0, 0.05)),
    )),
    "leaning_back": Rule(False, (
        Slide(U(0.06, 0.12)),
        Lean(U(0.08, 0.22, -1)),
        Bend(U(-0.08, 0.02)),
        HandsBehindHead(0.4),
        HandsOnEdge(0.33, U(0.08, 0.22), U(0.08, 0.2)),
        GazeAway(N(0, 0.3), U(-0.05, 0.35)),
        LookAtDesk(0.25, N(0, 0.1), U(0.1, 0.4)),
        Slouch(N(0.0, 0.06), N(0.0, 0.05)),
    )),
    "head_rest": Rule(False, (
        Slide(U(0.08, 0.14)),
        Bend(U(0.45, 0.6)),
        Lean(U(0.3, 0.5)),
        HeadDown((U(0.2, 0.28), U(0.02, 0.10)), U(0.3, 0.9), (N(0, 0.03), U(0.0, 0.1), U(0.12, 0.2))),
        GazeDesk(N(0, 0.05), U(0.05, 0.2)),
        Glance(0.3, U(0.2, 0.9), U(-0.3, 0.0)),
        Glance(0.33, U(0.9, 1.5), U(-0.1, 0.1)),
        Slouch(N(0.0, 0.04), N(0.0, 0.04)),
    )),
}  # fmt: skip
#: Interaction type → whether it is a manipulating interaction.
INTERACTION_TYPES: dict[str, bool] = {k: r.manipulating for k, r in RULES.items()}
MANIPULATING = tuple(k for k, v in INTERACTION_TYPES.items() if v)


def _base(wp: Workplace, sk: Skeleton, n: int, rng: Rng) -> Ctx:
    """The part common to every type: heading, pelvis (on the seat, or standing behind the
    edge), pelvis pitch, trunk twist and the feet on the floor."""
    h = sk.stature
    s = h / 1.75
    fwd, left = wp.forward, wp.left
    seated = wp.seat is not None
    yaw = np.arctan2(fwd[0], fwd[2]) + rng.normal(0.0, 0.05, n)
    if seated:
        assert wp.seat is not None
        pelvis = (
            wp.seat + UP * (SEATED_PELVIS_HEIGHT * s) + fwd * rng.normal(0.02, 0.03, n)[:, None]
        )
        pelvis = pelvis + left * rng.normal(0.0, 0.02, n)[:, None]
    else:
        stand_back = rng.uniform(0.18, 0.30, n)
        pelvis = wp.edge - fwd * stand_back[:, None]
        pelvis[:, 1] = wp.floor + 0.545 * h - rng.uniform(0.0, 0.02, n)
        pelvis = pelvis + left * rng.normal(0.0, 0.03, n)[:, None]
    pitch = rng.normal(0.0, 0.05, n) + (-0.05 if seated else 0.0)
    twist = rng.normal(0.0, 0.05, n)
    b = Batch(n, pelvis, np.zeros((n, 4)), np.zeros((n, 3)), twist)
    b.target("Hips", pelvis)
    # Feet: in front of a seated pelvis, under a standing one.
    for name, side in (("LeftFoot", 1.0), ("RightFoot", -1.0)):
        spread = rng.uniform(0.09, 0.16, n) * s
        ahead = (rng.uniform(0.36, 0.50, n) if seated else rng.uniform(-0.02, 0.08, n)) * s
        foot = pelvis + fwd * ahead[:, None] + side * left * spread[:, None]
        foot[:, 1] = wp.floor + 0.039 * h
        if seated:
            # On a seat higher than the shin is long the feet dangle: the knee stays level
            # with the hip (whose joint is 5 cm above the seat), the thigh on the seat.
            shin = float(np.linalg.norm(sk.offsets[sk.index(name)]))
            hip_y = pelvis[:, 1] - (SEATED_PELVIS_HEIGHT - 0.05) * s
            foot[:, 1] = np.maximum(foot[:, 1], hip_y - 0.97 * shin)
        b.target(name, foot)
    return Ctx(wp, sk, b, yaw, pitch, seated)


def rules(
    kind: str,
    wp: Workplace,
    sk: Skeleton,
    n: int,
    rng: Rng,
    *,
    transients: bool = True,
    table: dict[str, Rule] | None = None,
) -> Batch:
    """``n`` IK problems of interaction type ``kind`` for skeleton ``sk`` at ``wp``: where
    pelvis, feet, hands and gaze go (world metres), drawn from ``rng``. Without
    ``transients`` the steps that are a moment within the interaction (a glance away, hands
    on their way, eyes resting on the desk) are left out: the steady posture. ``table`` is
    the rule table (default :data:`RULES`; the classifier's data use :data:`CLASSIFIER_RULES`)."""
    rule = (RULES if table is None else table).get(kind)
    if rule is None:
        raise InputError(
            f"unknown interaction type {kind!r}; known: {', '.join(INTERACTION_TYPES)}"
        )
    c = _base(wp, sk, n, rng)
    b = c.b
    for step in rule.steps:
        if transients or not getattr(step, "transient", False):
            step.apply(c, rng, n)
    if rule.manipulating:
        # At a desk below the elbows people bend forward more; above them, less.
        elbow_h = b.pelvis[:, 1] + 0.085 * c.h
        b.spine += np.clip(0.6 * (elbow_h - wp.edge[1]), -0.03, 0.1)[:, None]
    # Any hand no rule placed rests on the lap.
    for name, side in (("LeftHand", 1.0), ("RightHand", -1.0)):
        if name not in b.targets:
            c.lap(side)
        else:
            unset = b.weights[name] == 0
            if unset.any():
                c.lap(side, unset)
    yaw_q = quat_from_axis_angle(np.broadcast_to(UP, (n, 3)), c.yaw)
    b.root_rot = quat_multiply(
        yaw_q, quat_from_axis_angle(np.broadcast_to([1.0, 0.0, 0.0], (n, 3)), c.pitch)
    )
    if b.gaze is None:
        raise AssertionError(f"rule {kind} set no gaze")
    return b
