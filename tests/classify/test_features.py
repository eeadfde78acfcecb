"""Manipulation features: the Rust kernel against the NumPy twin, and what they mean."""

import manipret
import numpy as np
import pytest
from manipret.classify.features import (
    FEATURE_NAMES,
    FeatureParams,
    manipulation_features,
    view_cone,
)
from manipret.synth.poses import participants, synthesize_poses, synthetic_workplace


@pytest.fixture(scope="module")
def poses():
    wp = synthetic_workplace(0.74, 15.0, "chair")
    people = participants(3, seed=1)
    p = synthesize_poses(
        ["typing", "writing", "leaning_back", "stretching"], [wp], people[:1], 6, seed=2,
        check=False,
    )  # fmt: skip
    sk = p.skeletons[0]
    _, glob = sk.forward(p.rotations, p.root_positions, with_globals=True)
    return wp, sk, p, glob


def test_core_matches_reference(poses):
    wp, sk, p, glob = poses
    core = manipulation_features(p.positions, wp.scene, skeleton=sk, rotations=glob)
    ref = manipulation_features(
        p.positions, wp.scene, skeleton=sk, rotations=glob, backend="reference"
    )
    assert core.shape == (len(p), 3) and core.dtype == np.float32
    np.testing.assert_allclose(core[:, 0], ref[:, 0], atol=1e-6)
    np.testing.assert_allclose(core[:, 1], ref[:, 1], atol=1e-4)
    np.testing.assert_allclose(core[:, 2], ref[:, 2], atol=1e-6)


def test_features_separate_work_from_rest(poses):
    wp, sk, p, glob = poses
    x = manipulation_features(p.positions, wp.scene, skeleton=sk, rotations=glob)
    work = np.isin(p.kind, ["typing", "writing"])
    # Looking at the desk, arms over it, versus leaning back or stretching (each type spreads
    # its gaze: a typist glances away, someone leaning back may look at the desk).
    assert x[work, 0].mean() > 0.25 and x[work, 0].mean() > 2 * x[~work, 0].mean()
    assert x[work, 2].mean() > 0.02 > x[~work, 2].mean()
    assert x[~work, 1].mean() > x[work, 1].mean()


def test_a_motion_gives_the_same_features(poses):
    wp, sk, p, glob = poses
    m = manipret.Motion(sk, p.rotations, p.root_positions, 30.0)
    np.testing.assert_array_equal(
        manipulation_features(m, wp.scene),
        manipulation_features(p.positions, wp.scene, skeleton=sk, rotations=glob),
    )


def test_fewer_rays_are_a_coarser_estimate(poses):
    wp, sk, p, glob = poses
    fine = manipulation_features(p.positions, wp.scene, skeleton=sk, rotations=glob)
    coarse = manipulation_features(
        p.positions, wp.scene, skeleton=sk, rotations=glob, params=FeatureParams(rays=64, cell=0.04)
    )
    assert np.abs(fine[:, 0] - coarse[:, 0]).max() < 0.1
    assert np.abs(fine[:, 2] - coarse[:, 2]).max() < 0.02


def test_view_cone_is_even_and_inside_the_angle():
    c = view_cone(500, 40.0)
    np.testing.assert_allclose(np.linalg.norm(c, axis=1), 1.0, atol=1e-6)
    assert np.degrees(np.arccos(c[:, 2].min())) <= 40.0 + 1e-3
    with pytest.raises(manipret.InputError):
        view_cone(0, 40.0)


def test_bad_input(poses):
    wp, sk, p, glob = poses
    with pytest.raises(manipret.InputError, match="expected"):
        manipulation_features(p.positions[:, :5], wp.scene, skeleton=sk, rotations=glob)
    with pytest.raises(manipret.InputError, match="skeleton"):
        manipulation_features(p.positions, wp.scene)
    no_desk = manipret.Scene([p_ for p_ in wp.scene.parts if p_.role != "task"], floor=0.0)
    with pytest.raises(manipret.InputError, match="task"):
        manipulation_features(p.positions, no_desk, skeleton=sk, rotations=glob)
    assert FEATURE_NAMES[:3] == manipret.ManipulationClassifier.default().feature_names[:3]


def test_a_larger_body_at_larger_furniture_has_the_same_scaled_features():
    """Body and furniture 1.2 times as large (positions and vertices scaled about the origin,
    the skeleton 1.2 times as tall): the ratio is unchanged, the measured distance and area
    grow by 1.2 and 1.44, and the body-scaled features stay as they were (the area up to its
    cells, which do not scale: 5 mm cells here; with the default 2 cm ones areas differ by up
    to 11 %)."""
    from manipret.body.skeleton import Skeleton
    from manipret.classify.features import body_scaled
    from manipret.synth.poses import Participant

    wp = synthetic_workplace(0.74, 15.0, "chair")
    small = Skeleton.default(height=1.6)
    p = synthesize_poses(["typing", "writing", "reading"], [wp], [Participant("a", small)], 4,
                         seed=3, check=False)  # fmt: skip
    _, glob = small.forward(p.rotations, p.root_positions, with_globals=True)
    f = 1.2
    big = Skeleton.default(height=1.6 * f)
    scene = manipret.Scene(
        [manipret.Part(q.name, q.role, q.vertices * f, q.faces) for q in wp.scene.parts], floor=0.0
    )
    fine = FeatureParams(cell=0.005)
    raw = FeatureParams(cell=0.005, body_scale=False)
    a = manipulation_features(p.positions, wp.scene, skeleton=small, rotations=glob, params=raw)
    b = manipulation_features(p.positions * f, scene, skeleton=big, rotations=glob, params=raw)
    assert (a[:, 0] > 0.1).all() and (a[:, 2] > 0.01).all()  # at work: desk seen, arms over it
    np.testing.assert_allclose(b[:, 0], a[:, 0], atol=1e-6)
    np.testing.assert_allclose(b[:, 1], f * a[:, 1], rtol=1e-4)
    np.testing.assert_allclose(b[:, 2], f * f * a[:, 2], rtol=0.03)
    sa = manipulation_features(p.positions, wp.scene, skeleton=small, rotations=glob, params=fine)
    sb = manipulation_features(p.positions * f, scene, skeleton=big, rotations=glob, params=fine)
    np.testing.assert_array_equal(sa, body_scaled(a, small.stature))
    np.testing.assert_allclose(sb[:, 1], sa[:, 1], rtol=1e-4)
    np.testing.assert_allclose(sb[:, 2], sa[:, 2], rtol=0.03)
    # No ray on the desk: the no-hit distance is not scaled.
    none = body_scaled(np.array([[0.0, 4.0, 0.0]], dtype=np.float32), 1.5)
    assert none[0, 1] == 4.0
    with pytest.raises(manipret.InputError, match="stature"):
        body_scaled(a, 0.0)


def _with_pedestal(wp):
    """The workplace's scene with a drawer pedestal, a modesty panel and a foot bar added under
    its (flat) desk top, in the same task part: the top and everything above it unchanged."""
    import trimesh

    task = [q for q in wp.scene.parts if q.role == "task"][0]
    lo, hi = task.bounds
    under = hi[1] - 0.03  # the top's under-side
    cx, cz = (lo[0] + hi[0]) / 2, (lo[2] + hi[2]) / 2
    boxes = [
        trimesh.creation.box((0.42, under, 0.62), trimesh.transformations.translation_matrix(
            (hi[0] - 0.3, under / 2, cz))),  # drawer pedestal under the right side
        trimesh.creation.box((hi[0] - lo[0] - 0.2, under - 0.3, 0.02),
                             trimesh.transformations.translation_matrix(
            (cx, 0.3 + (under - 0.3) / 2, hi[2] - 0.06))),  # modesty panel at the back
        trimesh.creation.box((hi[0] - lo[0] - 0.2, 0.04, 0.04),
                             trimesh.transformations.translation_matrix(
            (cx, 0.12, cz))),  # foot bar
    ]  # fmt: skip
    verts, faces = [task.vertices.astype(np.float64)], [task.faces]
    base = len(task.vertices)
    for b in boxes:
        verts.append(np.asarray(b.vertices))
        faces.append(np.asarray(b.faces) + base)
        base += len(b.vertices)
    solid = manipret.Part(task.name, "task", np.concatenate(verts), np.concatenate(faces))
    parts = [solid if q is task else q for q in wp.scene.parts]
    return manipret.Scene(parts, floor=wp.scene.floor)


def test_what_is_under_the_desk_top_does_not_change_the_surface_features():
    """The same poses over a four-legged desk and over the same top with a drawer pedestal, a
    modesty panel and a foot bar under it give the same features with ``surface_only``: only
    rays that land on the work surface count as seeing the desk (the rest of the desk
    occludes, as any furniture). Counting every first hit on the task part (the default, as
    the shipped classifier was trained) the pedestal desk gives more rays on "the desk"."""
    wp = synthetic_workplace(0.72, 0.0, "chair")
    people = participants(3, seed=1)
    kinds = ["typing", "writing", "reading", "head_rest", "leaning_back", "looking_away"]
    p = synthesize_poses(kinds, [wp], people[:1], 4, seed=5, check=False)
    sk = p.skeletons[0]
    _, glob = sk.forward(p.rotations, p.root_positions, with_globals=True)
    ped = _with_pedestal(wp)
    surface = FeatureParams(surface_only=True)
    for backend in ("core", "reference"):
        legs = manipulation_features(p.positions, wp.scene, skeleton=sk, rotations=glob,
                                     backend=backend, params=surface)  # fmt: skip
        more = manipulation_features(p.positions, ped, skeleton=sk, rotations=glob,
                                     backend=backend, params=surface)  # fmt: skip
        np.testing.assert_allclose(more, legs, atol=1e-5)
    whole = manipulation_features(p.positions, ped, skeleton=sk, rotations=glob)
    assert (whole[:, 0] - legs[:, 0]).max() > 0.05  # the default counts the pedestal
    # The test means something: the first hits of these poses' cones do land on the pedestal
    # part (what the old definition counted as desk).
    from manipret.classify.features import head_frames

    heads, axes = head_frames(sk, p.positions, glob)
    cone = view_cone(256, FeatureParams().half_angle_deg)
    d = np.einsum("nij,rj->nri", axes, cone).reshape(-1, 3)
    o = np.repeat(heads, len(cone), axis=0)
    task_legs = np.isin(wp.scene.raycast(o, d, 4.0).part, wp.scene.parts_with_role("task"))
    task_ped = np.isin(ped.raycast(o, d, 4.0).part, ped.parts_with_role("task"))
    per_pose = (task_ped.reshape(len(p), -1).sum(1) - task_legs.reshape(len(p), -1).sum(1)) / 256
    assert per_pose.max() > 0.05 and (per_pose > 0.01).sum() >= 3


def test_a_desk_top_alone_counts_only_its_upper_face():
    """The visual scene splits a task part into its work surface and the rest (legs, the
    top's edges and under-side); the rest keeps occluding as an 'other' part."""
    from manipret.classify.features import visual_scene

    wp = synthetic_workplace(0.72, 0.0, "chair")
    seen, task = visual_scene(wp.scene)
    names = {q.name: q.role for q in seen.parts}
    assert names["desk:surface"] == "task" and names["desk:body"] == "other"
    assert [seen.parts[i].name for i in task] == ["desk:surface"]
    top = seen.parts[int(task[0])]
    tri = top.vertices[top.faces]
    np.testing.assert_allclose(tri[..., 1], 0.72, atol=1e-5)  # only faces on the top's surface
    assert visual_scene(wp.scene)[0] is seen  # cached on the scene
