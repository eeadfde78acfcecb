"""The whole-motion solve against its NumPy twin (:mod:`manipret.twins.motion`) on small
synthetic problems: a few frames, several windows, hard targets, a closed box and an open
mesh the body starts in, the floor; and every term of the cost matters (zeroing its weight
changes the result, in the core and in the twin alike).

Tolerance: joint positions within 2e-5 m of each other (measured: 4e-7 m, the float32
rounding of the output; the twin is float64 throughout, as the core's solve, whose inputs
and outputs are float32), the same LM iteration count."""

import dataclasses

import manipret
import numpy as np
import pytest
import trimesh
from manipret import _core
from manipret.body.rotations import quat_from_axis_angle, quat_multiply
from manipret.errors import InputError
from manipret.ik.motion import MotionOptions, motion_batch
from manipret.report import volume
from manipret.scene.scene import Part, Scene
from manipret.twins.collide import mesh_closed
from manipret.twins.motion import solve_motion_batch
from testkit import box_mesh

TOL = 2e-5  # m, joint positions of the core against the twin


@pytest.fixture(scope="module")
def sk():
    return manipret.Skeleton.default(1.75)


def problem(sk, frames=5, scene="box", seed=0, **opts):
    """A standing body whose per-frame start is noisy (each joint turned by ~0.1 rad), the
    right hand pulled 2–7 cm off (hard), the left foot held (soft), optionally with a box
    3 cm into the left forearm's capsule or an open tray around the thighs, and a floor."""
    rot = sk.rest_rotations(frames).astype(np.float64)
    root = np.tile([0.0, 1.0, 0.0], (frames, 1))
    rng = np.random.default_rng(seed)
    init = rot.copy()
    for j in range(1, len(sk)):
        turn = quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), rng.normal(0, 0.1, frames))
        init[:, j] = quat_multiply(turn, init[:, j])
    pos = sk.forward(rot, root)
    if scene == "box":
        mid = (pos[0, sk.role("left_forearm")] + pos[0, sk.role("left_hand")]) / 2
        lo = mid + np.array([-0.05, -0.05, 0.035 - 0.03])
        furniture = box_mesh(lo, lo + np.array([0.1, 0.1, 0.3]))
    elif scene == "cushion":  # a single-sided sheet facing down, 2 cm under the left arm
        arm = [sk.role(r) for r in ("left_forearm", "left_hand", "left_hand_end")]
        y = sk.forward(init, root)[:, arm, 1].min() - 0.02
        v = np.array([[0.3, y, -0.4], [1.3, y, -0.4], [1.3, y, 0.4], [0.3, y, 0.4]])
        furniture = trimesh.Trimesh(v, np.array([[0, 1, 2], [0, 2, 3]]), process=False)
    elif scene == "doubled":  # a box doubled back to back (twins first), the forearm 1 cm in
        mid = (pos[0, sk.role("left_forearm")] + pos[0, sk.role("left_hand")]) / 2
        lo = mid + np.array([-0.05, -0.05, -0.01])
        m = box_mesh(lo, lo + np.array([0.1, 0.1, 0.3]))
        faces = np.vstack([m.faces[:, ::-1], m.faces])
        furniture = trimesh.Trimesh(m.vertices, faces, process=False)
    elif scene == "open":
        m = box_mesh([-0.25, 0.82, -0.15], [0.25, 0.92, 0.35])
        m = trimesh.Trimesh(m.vertices, m.faces[m.face_normals[:, 1] < 0.5], process=False)
        furniture = m
    sc = None if scene is None else Scene([Part("board", "task", furniture)], floor=0.02)
    hand, foot = sk.names[sk.role("right_hand")], sk.names[sk.role("left_foot")]
    shift = np.array([0.05, 0.0, 0.02])
    targets = [
        {hand: pos[f, sk.role("right_hand")] + shift * (1 + f) / frames,
         foot: pos[f, sk.role("left_foot")]}
        for f in range(frames)
    ]  # fmt: skip
    batch = motion_batch(
        sk, targets, [{hand: 0, foot: 1}] * frames, (rot, root), (init, root), sc, 30.0,
        options=MotionOptions(**{"window": 4, "overlap": 1, **opts}),
        hard=[frozenset([hand])] * frames,
    )  # fmt: skip
    return batch, sc


def both(sk, batch, sc):
    """(core, twin) results: ((F, J, 3) joint positions, iterations) each."""
    rc, tc, ic = _core.solve_motion_batch(sk._core, batch)
    twin_batch = dataclasses.replace(
        batch, furniture=None if sc is None else volume.furniture_of(sc)
    )
    rt, tt, it = solve_motion_batch(sk, twin_batch)
    assert rt.dtype == np.float32 and rt.shape == rc.shape and tt.shape == tc.shape
    return (sk.forward(rc, tc), ic), (sk.forward(rt, tt), it)


@pytest.mark.parametrize(
    "scene, frames", [(None, 6), ("box", 5), ("open", 5), ("box", 1), ("doubled", 5)], ids=str
)
def test_core_and_twin_agree(sk, scene, frames):
    batch, sc = problem(sk, frames=frames, scene=scene)
    (pc, ic), (pt, it) = both(sk, batch, sc)
    start = sk.forward(batch.init_rot, batch.init_root)
    assert np.abs(pc - start).max() > 0.05  # the solve does move the body
    assert np.abs(pc - pt).max() < TOL, np.abs(pc - pt).max()
    assert ic == it


def test_the_collision_term_is_active_and_twinned(sk):
    # The box reaches 3 cm into the forearm's capsule at the start; both solves take it out
    # (the metric's own samples), and agree.
    batch, sc = problem(sk, frames=4, scene="box")
    before = volume.capsule_penetration(sk, sk.forward(batch.init_rot, batch.init_root), sc)
    assert before.max_depth > 0.02
    (pc, _), (pt, _) = both(sk, batch, sc)
    for pos in (pc, pt):
        assert volume.capsule_penetration(sk, pos, sc).max_depth < 5e-3


def test_a_flipped_cushion_is_no_phantom_volume(sk):
    # A single-sided sheet facing down 2 cm under the left arm (as the bar stool's layered
    # cushion of the eval's tilted-table scene): its face normal says "behind" and two of the
    # three parity rays cross it, but the arm sees out upward and sideways, so the metric
    # calls it outside. Core and twin use the metric's rule: they lift the hand end out of
    # the 1 cm capsule overlap and keep the arm above the sheet (on parity alone they pushed
    # it down through the sheet, 18 cm below it).
    batch, sc = problem(sk, frames=4, scene="cushion")
    y = float(sc.parts[0].vertices[0, 1])
    arm = [sk.role(r) for r in ("left_forearm", "left_hand", "left_hand_end")]
    before = volume.capsule_penetration(sk, sk.forward(batch.init_rot, batch.init_root), sc)
    assert before.max_depth > 5e-3
    (pc, ic), (pt, it) = both(sk, batch, sc)
    assert np.abs(pc - pt).max() < TOL and ic == it
    for pos in (pc, pt):
        assert volume.capsule_penetration(sk, pos, sc).max_depth < 1e-3
        assert pos[:, arm, 1].min() - y > 0.02


@pytest.mark.parametrize(
    "weight",
    ["acceleration_weight", "velocity_weight", "collision_weight", "posture_weight",
     "root_weight"],
)  # fmt: skip
def test_each_term_matters(sk, weight):
    # Zeroing one weight moves the twin's result by more than 1 mm, and the core follows it.
    base, sc = problem(sk, frames=4, scene="box", seed=1)
    _, (p_base, _) = both(sk, base, sc)
    off = dataclasses.replace(base, **{weight: 0.0})
    (pc, _), (pt, _) = both(sk, off, sc)
    assert np.abs(pt - p_base).max() > 1e-3, (weight, np.abs(pt - p_base).max())
    assert np.abs(pc - pt).max() < TOL


def test_hard_targets_weigh_more(sk):
    # The hard hand ends nearer its target than with the top priority's weight alone.
    batch, sc = problem(sk, frames=4, scene="box")
    soft = dataclasses.replace(batch, target_weights=np.minimum(batch.target_weights, 100.0))
    hand = int(np.flatnonzero(batch.target_weights[0] == 1000.0)[0])
    j = int(batch.target_joints[hand])
    miss = []
    for b in (batch, soft):
        (pc, _), (pt, _) = both(sk, b, sc)
        assert np.abs(pc - pt).max() < TOL
        miss.append(np.linalg.norm(pt[:, j] - batch.targets[:, hand], axis=-1).max())
    assert miss[0] < 0.5 * miss[1], miss


def test_closedness_as_the_core(sk):
    closed = box_mesh([0, 0, 0], [1, 1, 1])
    tray = trimesh.Trimesh(closed.vertices, closed.faces[2:], process=False)
    for m in (closed, tray):
        core = Scene([Part("p", "task", m)]).core.closed()[0]
        assert mesh_closed(m.vertices, m.faces) == core
    assert mesh_closed(closed.vertices, closed.faces) and not mesh_closed(tray.vertices, tray.faces)


def test_bad_input_names_the_field(sk):
    batch, _ = problem(sk, frames=3, scene=None)
    with pytest.raises(InputError, match="ref_rot"):
        solve_motion_batch(sk, dataclasses.replace(batch, ref_rot=batch.ref_rot[:2]))
    with pytest.raises(InputError, match="window"):
        solve_motion_batch(sk, dataclasses.replace(batch, window=2))
