"""A character that sits in the source sits in the target (issue 10): manipulating frames keep
the seat however far the generated pelvis is (RetargetOptions.keep_seat), and the perch never
slides a seated pelvis past its seat's edge (retargeting.perch)."""

import manipret
import numpy as np
import pytest
import trimesh
from manipret.report import evaluation as E
from manipret.report.fidelity import sitting_frames
from manipret.retargeting import perch as F
from manipret.retargeting import pipeline as P
from manipret.retargeting.options import RetargetOptions
from manipret.scene.scene import Part, Scene
from testkit import box_mesh


@pytest.fixture(scope="module")
def looking_away():
    """The eval's synth_looking_away case (looking away, then using the mouse; office chair →
    trestle table and folding stool): on its manipulating frames the generated pelvis is
    about 25 cm behind the seat."""
    case = next(c for c in E.default_cases() if c.name == "synth_looking_away")
    loaded = E._load_case(case, None, None)
    assert not isinstance(loaded, str), loaded
    return loaded


def _pelvis_statuses(plan) -> list[str]:
    """The pelvis seat contact's status on every frame where the source pelvis sits."""
    sc = plan.sc
    kp = sc.index("pelvis")
    return [s for f in np.flatnonzero(sc.seated()) for k, s in plan.statuses[f] if k == kp]


def test_manipulating_seated_frames_keep_the_seat_and_the_output_sits(looking_away):
    motion, source, target = looking_away
    clf = manipret.ManipulationClassifier.default()
    gen = manipret.ReferencePoseGenerator.default()
    span = (0, len(motion))
    # The paper's rule (the seat only within seat_reach of the generated pelvis) lets the
    # seat go on the manipulating frames: this clip exercises it.
    old = P._plan(motion, span, source, target, clf, gen, None, RetargetOptions(keep_seat=False))
    assert old.labels.any() and "sacrificed" in _pelvis_statuses(old)
    plan = P._plan(motion, span, source, target, clf, gen, None, RetargetOptions())
    statuses = _pelvis_statuses(plan)
    assert statuses and all(s == "kept" for s in statuses)
    res = P.retarget(motion, source, target, classifier=clf, generator=gen)
    sk = motion.skeleton
    src_sit = sitting_frames(sk, motion.positions(), source)
    out_sit = sitting_frames(sk, res.motion.positions(), target)
    assert src_sit.all()
    # Before: 27 % (the pelvis rose 20 cm off the stool while the hands used the mouse).
    assert out_sit[src_sit].mean() >= 0.95
    assert res.report.sitting_kept_ratio >= 0.95


def test_the_perch_keeps_the_pelvis_over_the_seat():
    """A 0.75 m stool (a 15 cm thick, 36 cm deep slab, its front edge at z = -0.57) in front
    of a table, a 1.75 m body seated 7 cm inside the front edge, the feet landing under the
    seat's back: the thighs bent down to them pass through the slab, so the perch slides the
    pelvis forward. Before, it slid it 6 cm, to 1 cm from the seat's edge (the distance to
    the slab hardly changes up to the edge: synth_leaning_back's pelvis went 1.3 cm past the
    stacking chair's rounded edge, where nothing was under it); now it stops
    PERCH_EDGE_MARGIN inside the seat region."""
    table = box_mesh([-0.6, 1.01, -0.35], [0.6, 1.05, 0.35])
    seat = box_mesh([-0.18, 0.6, -0.93], [0.18, 0.75, -0.57])
    post = box_mesh([-0.025, 0.0, -0.775], [0.025, 0.6, -0.725])
    scene = Scene(
        [
            Part("table", "task", table),
            Part("stool", "support", trimesh.util.concatenate([seat, post])),
        ],
        floor=0.0,
    )
    sk = manipret.Skeleton.default(1.75)
    n = 4
    rot = sk.rest_rotations(n).astype(np.float32)
    pelvis = np.tile([0.0, 0.86, -0.64], (n, 1))
    moved = sk.forward(rot, pelvis.astype(np.float32)).astype(np.float64)
    pin_h = np.zeros((n, len(sk)))
    for r in ("left_foot", "right_foot"):
        moved[:, sk.role(r), 2] = -0.8
        pin_h[:, sk.role(r)] = 0.08
    part = scene.part_index("stool")
    fwd = np.array([0.0, 0.0, 1.0])
    need, bound = F._perch_needs(sk, rot, pelvis, moved, pin_h, 0.0, scene, part, fwd, 0.3)
    s = float(need.max())
    region = next(r for r in scene.support_regions().seats if r.part == part)
    q = np.abs((pelvis[0] + bound.max() * fwd - region.center) @ region.axes[:, :2])
    assert s > 0.0  # the perch acts here
    assert np.all(need <= bound)
    assert np.all(q <= region.half_extent[:2] - F.PERCH_EDGE_MARGIN + 1e-9)
    # On the seat: straight below the pelvis joint is the slab.
    moved_pelvis = pelvis[:1] + s * fwd
    hit = scene.raycast(moved_pelvis.astype(np.float32), np.array([[0.0, -1.0, 0.0]], np.float32),
                        max_distance=0.2)  # fmt: skip
    assert int(np.asarray(hit.part)[0]) == part


def test_the_perch_line_is_reached_by_every_frame_behind_it():
    """Frames at u = 0, 0.1, 0.2 m; the first two need 0.15 and 0.1 m of slide (to 0.15 and
    0.2), the last none. The line is where the farthest need ends (0.2) unless a frame
    behind it cannot get there: with the first frame allowed only 0.12 m, 0.12. Frames ahead
    of the line stay; the rounded corner is continuous and never below max(u, line)."""
    u = np.array([0.0, 0.1, 0.2])
    need = np.array([0.15, 0.1, 0.0])
    assert F._perch_line(u, need, np.array([0.3, 0.3, 0.3])) == pytest.approx(0.2)
    assert F._perch_line(u, need, np.array([0.12, 0.3, 0.3])) == pytest.approx(0.12)
    assert F._perch_line(u, need, np.array([0.0, 0.3, 0.3])) is None
    assert F._perch_line(u, np.zeros(3), np.ones(3)) is None
    x = np.linspace(-0.1, 0.1, 2001)
    y = F._perch_blend(x, 0.0, 0.02)
    assert np.all(y >= np.maximum(x, 0.0) - 1e-12)
    assert np.all(y <= np.maximum(x, 0.0) + 0.02 / 8 + 1e-12)
    assert np.max(np.abs(np.diff(y))) <= (x[1] - x[0]) + 1e-12


def _wedge(z0: float, z1: float, top0: float, top1: float) -> trimesh.Trimesh:
    """A 40 cm wide seat slab from ``z0`` to ``z1`` (m), its underside at 0.55 m, its top
    rising from ``top0`` at the back to ``top1`` at the front."""
    back = [[x, y, z0] for x in (-0.2, 0.2) for y in (0.55, top0)]
    front = [[x, y, z1] for x in (-0.2, 0.2) for y in (0.55, top1)]
    return trimesh.convex.convex_hull(np.array(back + front))


def test_a_slid_pelvis_follows_a_rising_seat_top():
    """A seat whose top rises 2.5 cm over its 40 cm depth (a cushion crowned toward the
    front, as 75_17's piano bench), a 1.75 m body seated 20 cm behind the front edge, the
    feet landing in front of the seat: the thighs slope down through the slab. Before, the
    slide stopped after 8 cm, where the pelvis was 5 mm nearer the seat than it started
    (the legs 4 cm less deep, 6 cm still in the slab); now the pelvis rises with the top
    and slides on to PERCH_EDGE_MARGIN inside the front edge (16 cm)."""
    scene = Scene([Part("bench", "support", _wedge(-0.95, -0.55, 0.70, 0.725))], floor=0.0)
    sk = manipret.Skeleton.default(1.75)
    rot = sk.rest_rotations(1).astype(np.float32)
    pelvis = np.array([[0.0, 0.86, -0.75]])
    moved = sk.forward(rot, pelvis.astype(np.float32)).astype(np.float64)
    pin_h = np.zeros((1, len(sk)))
    for r in ("left_foot", "right_foot"):
        moved[:, sk.role(r), 2] = -0.4
        pin_h[:, sk.role(r)] = 0.08
    fwd = np.array([0.0, 0.0, 1.0])
    need, bound = F._perch_needs(sk, rot, pelvis, moved, pin_h, 0.0, scene, 0, fwd, 0.3)
    assert bound[0] >= 0.15 and need[0] >= 0.15  # before: 0.08 and 0.07
    rise = F._seat_rise(scene, 0, pelvis)(pelvis + need[0] * fwd)
    assert 0.005 < rise[0] < 0.015  # the top is higher ahead, the pelvis goes up with it
