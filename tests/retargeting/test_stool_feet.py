"""A foot planted beside a bar stool while standing, still planted when the body sits
(retargeting.feet.StancePins): from a hip behind the seat's front edge its leg down to the
floor would put the thigh through the seat, so on the seated frames it hangs where the seated
reference pose has it; on a seat of ordinary height it stays on the floor."""

import manipret
import numpy as np
import trimesh
from manipret.retargeting.feet import StancePins
from manipret.retargeting.legs import two_bone_knee
from manipret.scene.scene import Part, Scene
from testkit import box_mesh

FRAMES, SEATED_FROM = 12, 4


def stool(top: float) -> Scene:
    """A 40 × 40 cm seat slab, its top at ``top`` m, on a thin post; the body faces +z."""
    seat = box_mesh([-0.2, top - 0.04, -0.2], [0.2, top, 0.2])
    post = box_mesh([-0.02, 0.0, -0.02], [0.02, top - 0.04, 0.02])
    return Scene([Part("stool", "support", trimesh.util.concatenate([seat, post]))], floor=0.0)


def pins_on(top: float, start: int = 0):
    """StancePins of a right foot planted under the slab's side on every frame, the body
    standing on frames 0–3 and sitting (hip 22 cm behind the front edge, the reference knee
    up and forward as on a low source seat) from frame 4; with ``start`` > 0, those of the part
    of the clip from frame ``start`` on (the foot landed before it: ``landed_before``)."""
    sk = manipret.Skeleton.default(1.75)
    j = {r: sk.role(r) for r in ("right_thigh", "right_shin", "right_foot", "right_toe")}
    moved = np.zeros((FRAMES, len(sk), 3))
    moved[:, j["right_foot"]] = [-0.15, 0.08, 0.0]
    moved[:, j["right_toe"]] = [-0.15, 0.03, 0.12]
    pin_h = moved[..., 1].copy()
    pose = np.full((FRAMES, len(sk), 3), np.nan)
    pose[SEATED_FROM:] = 0.0
    pose[SEATED_FROM:, 0] = [0.0, top + 0.1, -0.02]
    hip = np.array([-0.09, top, -0.02])
    pose[SEATED_FROM:, j["right_thigh"]] = hip
    pose[SEATED_FROM:, j["right_shin"]] = hip + [-0.03, 0.05, 0.42]
    pose[SEATED_FROM:, j["right_foot"]] = hip + [-0.03, -0.36, 0.46]
    pose[SEATED_FROM:, j["right_toe"]] = hip + [-0.03, -0.39, 0.57]
    stance = np.zeros((FRAMES, 2), dtype=bool)
    stance[:, 1] = True
    scene = stool(top)
    part = slice(start, None)
    pins = StancePins(sk, stance[part], moved[part], pin_h[part], 0.0, scene, 0.005)
    pins.pose = pose[part]
    pins.hips = pose[part][:, [sk.role("left_thigh"), j["right_thigh"]]].copy()
    pins.hips[:, 0] = np.nan
    pins.ramp = 4
    if start:
        pins.landed_before("right_foot", moved[0], pin_h[0], pose[0])
    ankles = []
    for f in range(FRAMES - start):
        targets: dict = {}
        pins.add(f, targets, {})
        ankles.append(targets["right_foot"])
    return sk, scene, hip, pose[SEATED_FROM, j["right_shin"]], np.array(ankles)


def test_a_part_of_the_clip_after_the_landing_hangs_the_foot_as_the_whole_clip_does():
    # A part starting between the standing landing (frame 0) and the first seated frame (4):
    # before, only a landing inside the part looked ahead, so its foot stayed on the floor.
    *_, whole = pins_on(0.80)
    for start in (1, 2, 3):
        *_, part = pins_on(0.80, start)
        np.testing.assert_allclose(part, whole[start:], atol=1e-9)


def crosses(sk, scene: Scene, hip, knee_ref, ankle) -> bool:
    """The two-bone right leg from ``hip`` to ``ankle`` (knee bent toward ``knee_ref``, the
    hip raised by 5 cm of thigh flesh) crosses the stool's surface."""
    lengths = sk.bone_lengths()
    h = hip + [0.0, 0.05, 0.0]
    knee = two_bone_knee(h, ankle, float(lengths[sk.role("right_shin")]),
                         float(lengths[sk.role("right_foot")]), knee_ref - h)  # fmt: skip
    starts, d = np.stack([h, knee]), np.stack([knee - h, ankle - knee])
    hits = scene.raycast(starts, d, max_distance=2.0)
    return bool(np.any((hits.part >= 0) & (hits.distance <= np.linalg.norm(d, axis=1))))


def test_a_foot_planted_under_a_bar_stool_hangs_while_the_body_sits_on_it():
    sk, scene, hip, knee, ankles = pins_on(0.80)
    assert crosses(sk, scene, hip, knee, ankles[0])  # the floor pin: thigh through the seat
    assert ankles[0][1] < 0.1  # standing: on the floor where it landed
    seated = ankles[SEATED_FROM + 2 :]  # past the ramp
    assert np.all(seated[:, 1] > 0.3)  # hanging, not on the floor
    assert np.allclose(seated, seated[0])  # and still
    assert not any(crosses(sk, scene, hip, knee, a) for a in seated)
    # The lift is eased in: no step between frames larger than 40 % of the lift.
    assert np.abs(np.diff(ankles[:, 1])).max() < 0.4 * (seated[0][1] - ankles[0][1])


def test_a_foot_planted_by_a_seat_of_ordinary_height_stays_on_the_floor():
    _, _, _, _, ankles = pins_on(0.45)
    assert np.allclose(ankles, ankles[0]) and ankles[0][1] < 0.1


def test_a_foot_lifting_off_beside_a_base_does_not_step_from_its_cleared_pin():
    """A right foot planted on frames 0–5 where the transferred foot overlaps a box (an
    armchair's base): its pin is moved clear of it. On frames 6–11 the foot is not planted
    and follows its floor target, the transferred foot (which has not moved). Before, that
    target stayed inside the box: the foot stepped ~5 cm at lift-off; now the targets next to
    the run carry the pin's clearing shift, faded out, so no step exceeds 2 cm."""
    from manipret.retargeting.contacts import SourceContacts

    sk = manipret.Skeleton.default(1.75)
    n = 12
    target = Scene([Part("base", "support", box_mesh([0.2, 0.0, -0.6], [0.6, 0.3, -0.33]))],
                   floor=0.0)  # fmt: skip
    source = Scene([Part("seat", "support", box_mesh([-0.2, 0.0, -1.5], [0.2, 0.4, -1.2]))],
                   floor=0.0)  # fmt: skip
    floor = next(i for i, p in enumerate(source.parts) if p.name == "floor")
    ja, jt = sk.role("right_foot"), sk.role("right_toe")
    moved = np.zeros((n, len(sk), 3))
    moved[:, ja] = [0.35, 0.08, -0.34]
    moved[:, jt] = [0.35, 0.03, -0.22]
    pin_h = moved[..., 1].copy()
    stance = np.zeros((n, 2), dtype=bool)
    stance[:6, 1] = True
    sc = SourceContacts(
        roles=["right_foot"], joints=np.array([ja]), distance=np.full((n, 1), 0.08),
        part=np.full((n, 1), floor), near=np.ones((n, 1), dtype=bool),
        snapped=moved[:, [ja]].copy(), part_map={floor: None}, seats=set(), backrests=set(),
        target_backrests=set(), source=source,
    )  # fmt: skip
    pins = StancePins(sk, stance, moved, pin_h, 0.0, target, 0.005)
    pins.seat(sc, np.full((n, len(sk), 3), np.nan), ramp=6)
    ankle = []
    for f in range(n):
        targets: dict = {}
        pins.add(f, targets, {})
        ankle.append(targets.get("right_foot", sc.snapped[f, 0]))
    ankle = np.array(ankle)
    assert np.linalg.norm(ankle[0] - moved[0, ja]) > 0.04  # the pin was cleared of the base
    assert np.abs(np.diff(ankle, axis=0)).max() < 0.02
    assert np.allclose(ankle[-1], moved[-1, ja])  # far from the run: the transferred foot


def sit_down_pins(standing_first: bool, start: int = 0):
    """A right foot planted under the 80 cm slab's side while the body stands (5 frames),
    lifted off one frame before the body sits (6 frames: hip 22 cm behind the front edge, the
    reference knee up and forward); ``standing_first`` False: the same clip played backwards
    (standing up); with ``start`` > 0, the part of the clip from frame ``start`` on, its
    foot planted before it (``landed_before``). Returns the ankle pins of the stance frames
    ``{frame: (3,)}`` (frames of the whole clip) and the floor contact's ``unreachable``
    mask (the part's frames)."""
    from manipret.retargeting.contacts import SourceContacts

    sk = manipret.Skeleton.default(1.75)
    n, top = 12, 0.80
    j = {r: sk.role(r) for r in ("right_thigh", "right_shin", "right_foot", "right_toe")}
    moved = np.zeros((n, len(sk), 3))
    moved[:, j["right_foot"]] = [-0.15, 0.08, 0.0]
    moved[:, j["right_toe"]] = [-0.15, 0.03, 0.12]
    pin_h = moved[..., 1].copy()
    stance = np.zeros((n, 2), dtype=bool)
    stance[:5, 1] = True
    hip = np.array([-0.09, top, -0.02])
    pose = np.full((n, len(sk), 3), np.nan)
    pose[6:] = 0.0
    pose[6:, 0] = [0.0, top + 0.1, -0.02]
    pose[6:, j["right_thigh"]] = hip
    pose[6:, j["right_shin"]] = hip + [-0.03, 0.05, 0.42]
    pose[6:, j["right_foot"]] = hip + [-0.03, -0.36, 0.46]
    pose[6:, j["right_toe"]] = hip + [-0.03, -0.39, 0.57]
    if not standing_first:
        stance, pose = stance[::-1].copy(), pose[::-1].copy()
    source = Scene([Part("seat", "support", box_mesh([-0.2, 0.0, -1.5], [0.2, 0.4, -1.2]))],
                   floor=0.0)  # fmt: skip
    floor = next(i for i, p in enumerate(source.parts) if p.name == "floor")
    ja = j["right_foot"]
    sc = SourceContacts(
        roles=["right_foot"], joints=np.array([ja]), distance=np.full((n, 1), 0.08),
        part=np.full((n, 1), floor), near=stance[:, [1]].copy(),
        snapped=moved[:, [ja]].copy(), part_map={floor: None}, seats=set(), backrests=set(),
        target_backrests=set(), source=source,
    )  # fmt: skip
    sc.near[5 if standing_first else 6, 0] = True  # the foot just off the floor, not seated
    part = np.arange(start, n)
    pins = StancePins(sk, stance[part], moved[part], pin_h[part], 0.0, stool(top), 0.005)
    sc = sc.at(part)
    pins.seat(sc, pose[part], ramp=4)
    if start and stance[start - 1, 1] and stance[start, 1]:
        pins.landed_before("right_foot", moved[0], pin_h[0], pose[0])
    ankles = {}
    for f in range(n - start):
        targets: dict = {}
        pins.add(f, targets, {})
        if "right_foot" in targets:
            ankles[start + f] = targets["right_foot"]
    assert sc.unreachable is not None
    return ankles, sc.unreachable[:, 0]


def test_a_foot_planted_while_sitting_down_onto_a_bar_stool_lifts_as_the_hip_nears_the_seat():
    # Before, only a seated frame inside the stance run hung the foot: a foot lifting off one
    # frame before the body sat stayed on the floor, the thigh crossing the seat (75_17 →
    # bar stool, frames 18-28), and its floor contact pulled it back down on the frame between.
    for standing_first in (True, False):
        ankles, unreachable = sit_down_pins(standing_first)
        far, near = (0, 4) if standing_first else (11, 7)
        gap = 5 if standing_first else 6
        assert ankles[far][1] < 0.1  # away from the seat: on the floor where it landed
        assert ankles[near][1] > ankles[far][1] + 0.1  # next to the seated frames: lifted
        assert unreachable[gap]  # not pulled down to the floor before the seat takes it
        heights = np.array([ankles[f][1] for f in sorted(ankles)])
        rising = np.diff(heights if standing_first else heights[::-1])
        assert np.all(rising >= -1e-9)  # eased in toward the seat, never back down


def test_a_part_of_the_clip_sitting_down_lifts_the_foot_as_the_whole_clip_does():
    # Parts that start inside the stance run (the foot landed before them); a part starting
    # after the run sees it only as context frames (timing.context_frames > the ramp).
    whole, whole_unreachable = sit_down_pins(True)
    for start in (1, 3, 4):
        part, unreachable = sit_down_pins(True, start)
        assert sorted(part) == [f for f in sorted(whole) if f >= start]
        for f in part:
            np.testing.assert_allclose(part[f], whole[f], atol=1e-9)
        np.testing.assert_array_equal(unreachable, whole_unreachable[start:])


def test_a_foot_does_not_hang_where_the_reference_foot_is_sunk_in_a_horizontal_face():
    # The hang's "the foot touches nothing" test was that clearing the reference foot did not
    # move it; the clearing leaves a foot in a horizontal face (a foot rest's top) where it is,
    # so a foot 1 cm deep in it passed as touching nothing and the foot hung there.
    sk = manipret.Skeleton.default(1.75)
    j = {r: sk.role(r) for r in ("right_thigh", "right_shin", "right_foot", "right_toe")}
    hip = np.array([-0.09, 0.86, -0.02])  # over the 80 cm slab, its thigh's flesh on it
    pose = np.zeros((len(sk), 3))
    pose[0] = [0.0, 0.96, -0.02]
    pose[j["right_thigh"]] = hip
    pose[j["right_shin"]] = hip + [-0.03, 0.05, 0.42]
    pose[j["right_foot"]] = hip + [-0.03, -0.36, 0.46]  # the reference foot at y = 0.50
    pose[j["right_toe"]] = hip + [-0.03, -0.36, 0.57]
    pin = np.array([[-0.15, 0.08, 0.0], [-0.15, 0.03, 0.12]])  # under the slab's side
    hangs = []
    for rest in (None, box_mesh([-0.4, 0.44, 0.3], [0.2, 0.475, 0.8])):  # foot bottom: 0.465
        scene = stool(0.80)
        if rest is not None:
            scene = Scene([*[p for p in scene.parts if p.name != "floor"],
                           Part("foot_rest", "support", rest)], floor=0.0)  # fmt: skip
        pins = StancePins(sk, np.ones((1, 2), dtype=bool), np.zeros((1, len(sk), 3)),
                          np.zeros((1, len(sk))), 0.0, scene, 0.005)  # fmt: skip
        hangs.append(pins._hangs_off_seat("right_foot", pin, hip, pose))
    assert hangs == [True, False]
