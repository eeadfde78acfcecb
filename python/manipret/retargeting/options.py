"""Settings and constants of :func:`manipret.retargeting.pipeline.retarget`."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from manipret.errors import InputError
from manipret.ik.motion import MotionOptions
from manipret.ik.solve import DEFAULT_POSTURE_WEIGHT
from manipret.retargeting.checks import check_options

__all__ = [
    "RetargetOptions",
    "CONTACT_KINDS",
    "CONTACT_CLEARANCE",
    "TOE_CLEARANCE",
    "ContactKind",
    "ContactStatus",
]

#: What a contact does: the task (hands on the task plane of a manipulating frame), carries
#: the body (pelvis on a seat, back on a backrest, feet on the floor), or neither.
ContactKind = Literal["manipulation", "support", "auxiliary"]
#: What the solve did with a contact.
ContactStatus = Literal["kept", "sacrificed", "ignored"]

CONTACT_KINDS = ("manipulation", "support", "auxiliary")


@dataclass(frozen=True)
class RetargetOptions:
    """Tunable parameters of :func:`retarget` (lengths in metres, durations in seconds).

    samples : sample points per scene for the descriptors; seed : their seed.
    contact_distance : extra distance beyond each joint's rest clearance (see
        :data:`CONTACT_CLEARANCE`) under which a joint touches a part.
    label_min_duration : shortest label segment kept; shorter ones join their neighbours.
    transition : blending window at a label change.
    contact_ease : a contact that starts or ends mid-motion (hands landing on the desk) is
        eased in over this long before it starts and out over this long after it ends, so
        its joint glides to and from the contact point instead of jumping; 0 disables it.
    seat_reach : a manipulating frame keeps the seat when the transferred pelvis is this
        close to the generated one; otherwise the seat contact is sacrificed (unless
        ``keep_seat``).
    keep_seat : a manipulating frame whose source pelvis sits on a seat with a target
        counterpart keeps the seat however far the generated pelvis is (a character that
        sits in the source sits in the target); False: only within ``seat_reach`` (the
        paper's rule, under which the eval's manipulating frames rose off the seat:
        synth_looking_away sat on 27 % of its sitting frames).
    penetration_margin : how far out of the furniture a penetrating point is pushed.
    penetration_passes : push-out rounds per frame.
    perch : longest slide (m) of a seated pelvis toward the front of the seat, so that
        thighs clear a seat much higher than the source's (see :mod:`~manipret.retargeting.perch`);
        0 disables it.
    legroom_passes : after the whole-motion solve, stance pins whose legs still overlap the
        furniture are moved to where the legs fit and the motion solved again, up to this many
        times (:mod:`manipret.retargeting.legroom`); 0 disables it.
    trunk_room : a seated pelvis slides back on the seat (at most 6 cm) to where the reference
        trunk clears the furniture: back from under a table's or counter's edge
        (:func:`manipret.retargeting.trunk.trunk_room`).
    posture_weight : strength of the IK's pull toward the reference pose.
    reference_smoothing : Gaussian smoothing (s) of the generated reference poses over time.
    warm_start : where each frame's solve starts: ``"reference"`` (its own reference pose:
        every frame is then a function of its inputs alone, which keeps the motion as smooth
        as its references) or ``"previous"`` (the previous frame's result; the IK's posture
        term then converges over several frames and the motion lags behind its references).
    smoothing : Gaussian sigma (s) of the refinement pass: the solved motion is smoothed over
        time and every frame solved again (contacts, pins, push-out) from and toward its
        smoothed pose, which removes frame-to-frame jumps of per-frame IK solutions (the
        push-out's above all); 0 disables it.
    keep_unassigned : joints without a semantic role that the input never rotates (CMU's
        ``LHipJoint``/``RHipJoint``) keep the input's rotations exactly (see
        :func:`manipret.retargeting.solve.kept_joints`); False lets the solves move them (the
        behaviour before, which turned CMU's hip joints by up to 145°).
    solver : ``"space-time"`` (every frame solved by the per-frame IK without push-out, then
        the whole motion at once with the capsules as a collision term:
        :func:`manipret.ik.motion.solve_motion`, settings ``motion``) or ``"per-frame"`` (the
        per-frame IK with push-out rounds and the refinement pass: the solver before).
    motion : :class:`~manipret.ik.motion.MotionOptions` of the space-time solve.
    """

    samples: int = 3000
    seed: int = 0
    contact_distance: float = 0.05
    label_min_duration: float = 0.4
    transition: float = 0.6
    contact_ease: float = 0.2
    seat_reach: float = 0.12
    keep_seat: bool = True
    penetration_margin: float = 0.02
    penetration_passes: int = 4
    perch: float = 0.3
    legroom_passes: int = 4
    trunk_room: bool = True
    posture_weight: float = DEFAULT_POSTURE_WEIGHT
    reference_smoothing: float = 0.15
    warm_start: str = "reference"
    smoothing: float = 0.05
    keep_unassigned: bool = True
    solver: str = "space-time"
    motion: MotionOptions = field(default_factory=MotionOptions)

    def __post_init__(self) -> None:
        # A dict (options read back from JSON, e.g. a batch manifest) becomes MotionOptions.
        if isinstance(self.motion, dict):
            try:
                object.__setattr__(self, "motion", MotionOptions(**self.motion))
            except TypeError as e:
                raise InputError(f"RetargetOptions.motion: {e}") from None
        if not isinstance(self.motion, MotionOptions):
            raise InputError(
                f"RetargetOptions.motion: expected MotionOptions, got {type(self.motion).__name__}"
            )
        check_options(self)


#: Distance (m, for a 1.75 m body) from a contact joint to the surface it rests on when the
#: contact is tight: the wrist above the desk, the hip joint above the seat, the ankle above
#: the floor. A joint is in contact when it is within this plus ``contact_distance``.
CONTACT_CLEARANCE: dict[str, float] = {
    "left_hand": 0.04,
    "right_hand": 0.04,
    "left_forearm": 0.04,
    "right_forearm": 0.04,
    "pelvis": 0.09,
    "chest": 0.11,
    "spine": 0.11,
    "left_foot": 0.07,
    "right_foot": 0.07,
}


#: Lowest height (m, for a 1.75 m body) of a pinned toe joint above the floor.
TOE_CLEARANCE = 0.015
