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
    assert FEATURE_NAMES == manipret.ManipulationClassifier.feature_names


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
