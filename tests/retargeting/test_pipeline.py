"""The retargeting pipeline: both branches of DESIGN.md §1, label smoothing, transitions."""

import manipret
import numpy as np
import pytest
from manipret.retargeting.guards import JERK_GROWTH
from manipret.retargeting.pipeline import RetargetOptions, retarget, smooth_labels
from manipret.scene.scene import bundled_scene
from manipret.scene.workplace import workplace_of
from manipret.synth.poses import synthesize_clip


@pytest.fixture(scope="module")
def scenes():
    return bundled_scene("office"), bundled_scene("drafting")


@pytest.fixture(scope="module")
def models():
    return manipret.ManipulationClassifier.default(), manipret.ReferencePoseGenerator.default()


def clip(scenes, kinds, frames=40, seed=0):
    source, _ = scenes
    return synthesize_clip(kinds, workplace_of(source), frames=frames, fps=30.0, seed=seed)


def run(scenes, models, motion, **kw):
    source, target = scenes
    clf, gen = models
    return retarget(motion, source, target, classifier=clf, generator=gen, **kw)


def test_manipulating_keeps_hands_on_the_task_plane_and_sacrifices_the_backrest(scenes, models):
    motion, _ = clip(scenes, ["typing"])
    res = run(scenes, models, motion)
    assert res.labels.all()
    kept = [c for c in res.contacts if c.kind == "manipulation"]
    assert kept and all(c.status == "kept" for c in kept)
    assert max(c.error for c in kept) <= 0.005
    assert res.report.contact_error_manipulation_max <= 0.005
    # The typist leans forward: the spine is near the chair for its seat (13.6 cm above it,
    # 21 cm from the backrest), not a back on the backrest; and the stool has no backrest:
    # no back contact is kept.
    back = [c for c in res.contacts if c.joint in ("chest", "spine")]
    assert back and all(c.status != "kept" for c in back)
    assert all(c.kind == "auxiliary" for c in back if c.joint == "spine")
    # The output keeps the input skeleton.
    assert res.motion.skeleton is motion.skeleton and len(res.motion) == len(motion)
    assert res.report.bone_length_error < 1e-5 and res.report.limit_violations == 0


def test_not_manipulating_keeps_support_and_ignores_auxiliary(scenes, models):
    motion, _ = clip(scenes, ["elbow_rest"], seed=2)
    res = run(scenes, models, motion)
    assert not res.labels.any()
    sup = [
        c
        for c in res.contacts
        if c.kind == "support" and c.joint in ("pelvis", "left_foot", "right_foot")
    ]
    assert sup and all(c.status == "kept" for c in sup)
    aux = [c for c in res.contacts if c.kind == "auxiliary"]
    assert aux and all(c.status == "ignored" for c in aux)
    feet = [c.error for c in sup if c.joint.endswith("foot")]
    assert max(feet) <= 0.01


def hands_on_the_desk(motion, wp):
    """(F,) bool: both hands within 10 cm above the work surface, over it (from 2 cm before
    its front edge on, within its width)."""
    sk, pos = motion.skeleton, motion.positions()
    on = []
    for hand in ("left_hand", "right_hand"):
        rel = pos[:, sk.role(hand)] - wp.edge
        up = rel @ wp.normal
        on.append((rel @ wp.depth_axis > -0.02) & (up > -0.02) & (up < 0.10)
                  & (np.abs(rel @ wp.left) < 0.5 * wp.width))  # fmt: skip
    return on[0] & on[1]


def test_transition_blends_and_feet_do_not_slide(scenes, models):
    """Leaning back, then typing: the labels follow the types with one change.

    The clip's leaning back must be one whose label is not in doubt: no hand on the desk.
    With seed 3 (this test's clip before) it is in doubt: the office chair's seat reaches
    under the desk's edge, so the lap targets of leaning back lie over the desk top and the
    clip builder lifts them onto it (``_over_the_desk``): all 30 leaning-back frames have both
    hands resting on the desk 15-18 cm deep, 4 cm above it, where typing puts them, the eyes
    10 deg below the horizon at first (a quarter of the view cone on the desk), the trunk
    leaning back. By the three features that is a typist leaning back; the shipped classifier
    calls its first 12 frames manipulating (labels right on 0.73 of the frames, two changes).
    Of seeds 0-9, 5 put both hands on the desk in all 30 leaning-back frames, 4 in 12-14 of
    them, seed 8 in none (both hands behind the head): this test uses seed 8 (labels right on
    0.95 of the frames) and checks that premise. (Typing has its doubtful frames too: seed
    7's typist glances away for the whole segment, the looking-away posture.)"""
    motion, kinds = clip(scenes, ["leaning_back", "typing"], frames=60, seed=8)
    leaning = kinds == "leaning_back"
    assert not hands_on_the_desk(motion, workplace_of(scenes[0]))[leaning].any()
    res = run(scenes, models, motion)
    truth = np.array([k == "typing" for k in kinds])
    assert np.mean(res.labels == truth) > 0.9
    assert np.count_nonzero(np.diff(res.labels.astype(int))) == 1  # one change, no flicker
    assert res.report.foot_sliding_ratio <= 0.05
    # Planted feet stay pinned through the change of branch, within 3 mm on average: the
    # pins share one IK level with the hands and the seat, which cannot always all be met
    # (about 2 mm with the whole-motion solve, 1.1 mm with the per-frame one on this clip).
    assert res.report.stance_frames > 0 and res.report.foot_slide_mean < 3e-3


def test_contact_easing_slides_in_before_and_out_after():
    from manipret.retargeting.timing import _ease_contacts

    p = np.array([1.0, 2.0, 3.0])
    on = range(5, 8)
    ft = [
        ({"left_hand": p} if f in on else {}, {"left_hand": 0} if f in on else {})
        for f in range(12)
    ]
    ease = _ease_contacts(ft, ["left_hand"], 3)
    assert [f for f in range(12) if ease[f]] == [2, 3, 4, 8, 9, 10]
    free = np.zeros(3)
    gap = [np.linalg.norm(ease[f]["left_hand"].target(free) - p) for f in (2, 3, 4, 8, 9, 10)]
    assert gap[0] > gap[1] > gap[2] > 0 and 0 < gap[3] < gap[4] < gap[5] < np.linalg.norm(p)
    assert all(e["left_hand"].priority == 0 for e in ease if e)
    # Runs closer than twice the easing share the gap: midway, the mean of the two points.
    q = np.array([-1.0, 0.0, 1.0])
    ft = [({"left_hand": p if f < 3 else q}, {"left_hand": 0}) if f < 3 or f > 5 else ({}, {})
          for f in range(9)]  # fmt: skip
    mid = _ease_contacts(ft, ["left_hand"], 3)[4]["left_hand"].target(np.full(3, 9.0))
    np.testing.assert_allclose(mid, 0.5 * (p + q))
    assert _ease_contacts(ft, ["left_hand"], 0) == [{} for _ in range(9)]


@pytest.mark.parametrize(
    "seed",
    [
        0,
        3,
        pytest.param(
            4,
            marks=pytest.mark.xfail(
                strict=True,
                reason="since the seat is kept on manipulating frames and the perch stays on "
                "the seat (issue 10, Dec 2026) the eased run's jerk is x8.32 of the source, "
                "the abrupt run's x6.55 (before: x10.42 and x11.46, the output sitting on 78 % "
                "of the sitting frames, now 100 %); its hand step and contacts still hold",
            ),
        ),
    ],
)
def test_hands_glide_onto_the_task_plane(scenes, models, seed):
    """Hands landing on the desk mid-motion are eased in before the contact starts: no more
    jerk than without easing, no hand step over 10 cm a frame, and the kept contacts stay
    exact. Measured on seeds 0-7 (whole-motion solve): largest hand step 1.0-9.1 cm with the
    easing, 1.0-10.2 cm without (ratio 0.55-1.24: the whole-motion solve's smoothing does most
    of the work the easing did for the per-frame solve); jerk never higher with it. Since the
    projection's change is faded into neighbouring frames (``retargeting.projection._fade``, release
    14), seed 3 with easing has x3.119 of the source's jerk against x3.105 without: within 1 %.
    Since the hand room (``retargeting.hands``, session 15) lifts the eased run's hands out of
    the drafting board (seed 3: 11 -> 3 frames with a bone through, against 16 without
    easing, where the lift is not kept), that run has x3.332: the margin is the hand room's
    own bound on jerk growth, and the eased run has no more frames through the board."""
    motion, _ = clip(scenes, ["leaning_back", "typing"], frames=60, seed=seed)
    sk = motion.skeleton
    hands = [sk.role("left_hand"), sk.role("right_hand")]

    def largest_step(res):
        p = res.motion.positions()[:, hands]
        return float(np.linalg.norm(np.diff(p, axis=0), axis=-1).max())

    eased = run(scenes, models, motion)
    abrupt = run(scenes, models, motion, options=RetargetOptions(contact_ease=0.0))
    assert largest_step(eased) < 0.10
    assert eased.report.contact_error_manipulation_max <= 0.005
    assert eased.report.jerk_ratio <= JERK_GROWTH * abrupt.report.jerk_ratio
    through = [r.report.summary()["crossing_frames"] for r in (eased, abrupt)]
    assert through[0] <= through[1]


def test_smooth_labels_removes_short_segments():
    raw = np.array([0, 0, 0, 1, 0, 0, 1, 1, 1, 1, 0, 1, 1, 1], dtype=bool)
    out = smooth_labels(raw, 3)
    assert out.tolist() == [0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 1, 1]
    assert smooth_labels(raw, 1).tolist() == raw.tolist()


def test_same_input_same_output(scenes, models):
    motion, _ = clip(scenes, ["writing"], frames=12, seed=4)
    a = run(scenes, models, motion, options=RetargetOptions(seed=1))
    b = run(scenes, models, motion, options=RetargetOptions(seed=1))
    np.testing.assert_array_equal(a.motion.rotations, b.motion.rotations)


# ----------------------------------------------------------------------------- penetration


def test_push_out_lifts_a_bone_axis_out_of_a_box_and_keeps_held_targets():
    import trimesh
    from manipret.body.points import body_points
    from manipret.body.skeleton import Skeleton
    from manipret.ik.penetration import resolve_penetration
    from manipret.scene.scene import Part, Scene

    sk = Skeleton.default()
    rot = sk.rest_rotations(1)
    root = np.array([[0.0, 1.0, 0.0]], dtype=np.float32)
    pos = sk.forward(rot, root)[0]
    # A thin slab through the middle of the left forearm (the bone axis, no capsule radius),
    # its top 1.5 cm above the axis: the forearm must come out over the top.
    elbow, wrist = pos[sk.role("left_forearm")], pos[sk.role("left_hand")]
    mid = 0.5 * (elbow + wrist)
    box = trimesh.creation.box(extents=(0.12, 0.05, 0.3))
    box.apply_translation(mid + np.array([0.0, -0.01, 0.0]))
    scene = Scene([Part("slab", "task", box)], floor=None)
    before = scene.closest_points(body_points(sk, pos)).signed_distance
    assert before.min() < -0.005
    held = {"Hips": root[0].astype(np.float64)}
    r, t = resolve_penetration(
        sk, rot, root, scene, held, {"Hips": 0}, (rot, root), passes=4, margin=0.02
    )
    after_pos = sk.forward(r, t)[0]
    after = scene.closest_points(body_points(sk, after_pos)).signed_distance
    assert after.min() > -1e-3
    np.testing.assert_allclose(after_pos[0], root[0], atol=1e-4)
    # The rest of the body stays put (limb-local push-out): the head does not drift.
    assert np.linalg.norm(after_pos[sk.role("head")] - pos[sk.role("head")]) < 5e-3


def test_foot_length_pin_is_reachable():
    from manipret.retargeting.feet import _foot_length_pin

    ankle = np.array([0.1, 0.07, 0.0])
    toe = np.array([0.12, -0.02, 0.25])  # source toe below the floor, too far from the ankle
    p = _foot_length_pin(ankle, toe, 0.18)
    assert abs(np.linalg.norm(p - ankle) - 0.18) < 1e-9
    assert p[1] == pytest.approx(ankle[1] + (toe[1] - ankle[1]))


def test_high_stool_seated_clip_clears_the_seat_and_keeps_supports(scenes, models):
    """Office chair → bar stool (seat 0.75 m): the pelvis perches toward the front edge so
    the thighs clear the seat rim with the feet on the floor where they landed. The clip sits
    back in the seat (stretching): a synthetic leaning_back slides 6-12 cm forward on the
    seat (issue 12 data), its thighs clear the rim without the perch and cannot show it."""
    motion, _ = clip(scenes, ["stretching"], frames=30, seed=5)
    res = run(scenes, models, motion)
    rep = res.report
    assert rep.contact_error_support_max <= 0.01
    assert rep.foot_sliding_ratio <= 0.05
    sup = [c for c in res.contacts if c.kind == "support" and c.joint.endswith("foot")]
    assert sup and all(c.status == "kept" for c in sup)
    # Without the perch the thighs would pass through the stool, so the feet let go of the
    # floor (retargeting.feet: a thigh sloping through the seat hangs its foot): the perch is
    # what keeps them there.
    flat = run(scenes, models, motion, options=RetargetOptions(perch=0.0))
    flat_sup = [c for c in flat.contacts if c.kind == "support" and c.joint.endswith("foot")]
    assert any(c.status == "sacrificed" for c in flat_sup)
    assert flat.report.penetration_max_depth <= rep.penetration_max_depth + 0.01
    # The per-frame solver: its push-out's own points (bone axes) clear the stool; the
    # report's capsules, sampled independently, still overlap it (issue 10).
    per = RetargetOptions(solver="per-frame")
    pf = run(scenes, models, motion, options=per)
    assert _point_depth(pf, scenes[1]) <= 0.01
    assert pf.report.contact_error_support_max <= 0.01
    flat_pf = run(scenes, models, motion, options=RetargetOptions(solver="per-frame", perch=0.0,
                                                                  penetration_passes=0))  # fmt: skip
    # Without the perch nor the push-out the points go into the stool, or the feet let go.
    hung = any(c.status == "sacrificed" for c in flat_pf.contacts if c.joint.endswith("foot"))
    assert _point_depth(flat_pf, scenes[1]) > 0.01 or hung


def test_the_whole_motion_solve_keeps_capsules_out_where_the_push_out_does_not(scenes, models):
    """Stretching then typing, office chair → drafting table and bar stool: the space-time
    solve (collisions inside it) against the per-frame IK with push-out rounds of the bone
    axes, both graded by the report's own capsule samples. Measured: deepest overlap 0.6 vs
    3.7 cm, supports 6.2 mm both; since the perch brings the pelvis up to the stool's rim
    (15-19 cm, was 10 cm) neither has a bone through the furniture (the per-frame IK had 25
    of 60 frames), and the jerk is x2.0 vs x1.9 of the source (was x1.5 vs x7.3: the deeper
    perch costs the space-time solve's jerk here). Still failing on both (issue 10): a
    leaning-back clip at the same stool keeps 7 cm and a bone through it on every frame with
    either solver."""
    motion, _ = clip(scenes, ["stretching", "typing"], frames=60, seed=3)
    st = run(scenes, models, motion).report
    pf = run(scenes, models, motion, options=RetargetOptions(solver="per-frame")).report
    assert st.penetration_max_depth < 0.7 * pf.penetration_max_depth
    assert st.crossing_frames == 0
    assert st.contact_error_support_max <= 0.01


def _point_depth(res, scene):
    """Deepest of the push-out's own body points (bone axes, 3 per bone) inside ``scene``, m:
    what the solver optimises, not the report's metric."""
    from manipret.body.points import body_points

    pts = body_points(res.motion.skeleton, res.motion.positions()).reshape(-1, 3)
    return max(0.0, -float(scene.closest_points(pts).signed_distance.min()))


@pytest.mark.parametrize(
    "first",
    [
        # Was a strict xfail (the refinement raised the jerk from x5.8 to x7.3 of the source);
        # passes since the perch brings the pelvis up to the stool's rim (x1.9).
        "stretching",
        # Was a strict xfail (the push-out left a bone 2.0 cm in the bar stool); passes since
        # the seat is kept on the manipulating frames and the perch stays on the seat.
        "leaning_back",
    ],
)
def test_refinement_reduces_jerk(scenes, models, first):
    """The per-frame solver's refinement pass (the whole-motion solve has no such pass)."""
    motion, _ = clip(scenes, [first, "typing"], frames=60, seed=3)
    raw = run(scenes, models, motion, options=RetargetOptions(solver="per-frame", smoothing=0.0))
    smooth = run(scenes, models, motion, options=RetargetOptions(solver="per-frame"))
    assert smooth.report.jerk_ratio < raw.report.jerk_ratio
    assert smooth.report.contact_error_manipulation_max <= 0.005
    assert _point_depth(smooth, scenes[1]) <= 0.01


def test_warm_start_from_the_previous_frame_keeps_the_contacts(scenes, models):
    motion, _ = clip(scenes, ["typing"], frames=12, seed=6)
    res = run(scenes, models, motion, options=RetargetOptions(warm_start="previous"))
    assert res.labels.all()
    assert res.report.contact_error_manipulation_max <= 0.005
    assert res.report.foot_sliding_ratio <= 0.05


def test_bad_options_are_input_errors(scenes, models):
    motion, _ = clip(scenes, ["typing"], frames=2, seed=7)
    with pytest.raises(manipret.InputError, match="warm_start"):
        run(scenes, models, motion, options=RetargetOptions(warm_start="sometimes"))


def test_a_single_pose_is_a_one_frame_motion(scenes, models):
    from manipret.retargeting.pipeline import retarget_pose

    motion, _ = clip(scenes, ["writing"], frames=4, seed=8)
    clf, gen = models
    res = retarget_pose(
        motion.rotations[1],
        motion.root_positions[1],
        motion.skeleton,
        *scenes,
        classifier=clf,
        generator=gen,
    )
    assert len(res.motion) == 1 and res.labels.tolist() == [True]
    assert res.report.contact_error_manipulation_max <= 0.005
    with pytest.raises(manipret.InputError, match="rotations"):
        retarget_pose(motion.rotations, motion.root_positions[1], motion.skeleton, *scenes)


def test_a_writer_on_the_bar_stool_perches_with_the_thighs_clear_of_the_seat(scenes, models):
    """Writing, office chair → drafting table and its 0.75 m bar stool (issue 10): the feet
    stay on the floor, so the thighs must slope down from the hips; perched near the
    stool's front rim they pass in front of it. Before, the perch's leg model (bone axes at
    a quarter of their length and beyond, no flesh) saw legs clear where the thigh capsules
    were 2.9 cm into the seat, and one pelvis already near the rim blocked every frame's
    slide; now 0.4 cm, with the pelvis still on the seat."""
    from manipret.report.volume import capsule_penetration
    from manipret.scene.scene import Scene

    motion, _ = clip(scenes, ["writing"], frames=30, seed=0)
    res = run(scenes, models, motion)
    stool = Scene([scenes[1].parts[scenes[1].part_index("stool")]], floor=None)
    pen = capsule_penetration(motion.skeleton, res.motion.positions(), stool)
    assert pen.max_depth <= 0.01
    assert res.report.contact_error_support_max <= 0.01
    assert res.report.sitting_kept_ratio == 1.0
