"""Bad arguments at the API edge: an InputError naming the argument, never silent garbage or
an AttributeError (issue 11, defect 6)."""

from __future__ import annotations

import manipret
import numpy as np
import pytest
from manipret import InputError, Motion, RetargetOptions, Skeleton
from manipret.classify.features import manipulation_features
from manipret.retargeting.checks import OPTION_RANGES


@pytest.fixture(scope="module")
def sk() -> Skeleton:
    return Skeleton.default()


def rest(sk: Skeleton, frames: int = 2) -> tuple[np.ndarray, np.ndarray]:
    rot = np.tile(sk.rest_rotations(), (frames, 1, 1)).astype(np.float32)
    return rot, np.tile([0.0, 1.0, 0.0], (frames, 1)).astype(np.float32)


@pytest.mark.parametrize("value", [np.nan, np.inf, 1e39])
def test_forward_refuses_non_finite_rotations_and_roots(sk, value):
    rot, root = rest(sk)
    bad = rot.copy()
    bad[1, 3, 0] = value  # was: NaN spread to 13 of 27 joints
    with pytest.raises(InputError, match=r"forward: rotations: 1 values are NaN.*\(1, 3, 0\)"):
        sk.forward(bad, root)
    bad_root = root.copy()
    bad_root[0, 1] = value
    with pytest.raises(InputError, match="forward: root_positions"):
        sk.forward(rot, bad_root)


def test_forward_refuses_zero_quaternions(sk):
    rot, root = rest(sk)
    rot[0, 5] = 0.0  # was: every joint at the origin
    with pytest.raises(
        InputError,
        match=r"forward: rotations: 1 are not unit quaternions, 1 of them zero \(first: frame 0, joint 5",
    ):
        sk.forward(rot, root)


def test_complex_input_is_refused_not_truncated(sk):
    rot, root = rest(sk)
    with pytest.raises(
        InputError, match="forward: rotations: expected real numbers, got dtype complex"
    ):
        sk.forward(rot.astype(np.complex64) + 1j, root)
    with pytest.raises(InputError, match="Motion: root_positions: expected real numbers"):
        Motion(sk, rot, root.astype(complex))


def test_manipulation_features_refuse_nan_positions(sk):
    rot, root = rest(sk)
    pos, glob = sk.forward(rot, root, with_globals=True)
    scene = manipret.bundled_scene("office")
    ok = manipulation_features(pos, scene, skeleton=sk, rotations=glob)
    assert np.isfinite(ok).all()
    with pytest.raises(InputError, match="manipulation_features: positions: .* NaN"):
        manipulation_features(np.full_like(pos, np.nan), scene, skeleton=sk, rotations=glob)


@pytest.mark.parametrize("fps", [1e300, 0.0, -30.0, np.nan, "30", True])
def test_motion_fps_out_of_range(sk, fps):
    rot, root = rest(sk)
    with pytest.raises(InputError, match="Motion: fps"):
        Motion(sk, rot, root, fps)


@pytest.mark.parametrize(
    "field, value",
    [("penetration_passes", -3), ("contact_ease", -1.0), ("samples", 0), ("samples", 2.5),
     ("smoothing", float("nan")), ("seed", -1), ("posture_weight", float("inf"))],
)  # fmt: skip
def test_retarget_options_out_of_range(field, value):
    with pytest.raises(InputError, match=f"RetargetOptions.{field}: "):
        RetargetOptions(**{field: value})


def test_every_numeric_option_has_a_range():
    import dataclasses

    numeric = {f.name for f in dataclasses.fields(RetargetOptions) if f.type in ("int", "float")}
    assert numeric == set(OPTION_RANGES)
    RetargetOptions()  # the defaults are in range


def test_retarget_argument_types_and_empty_motion(sk):
    office = manipret.bundled_scene("office")
    with pytest.raises(InputError, match="retarget: motion: expected a Motion, got str"):
        manipret.retarget("str", office, office)
    rot, root = rest(sk)
    m = Motion(sk, rot, root)
    with pytest.raises(InputError, match="retarget: target: expected a Scene, got str"):
        manipret.retarget(m, office, "drafting")
    with pytest.raises(InputError, match=r"retarget: motion: it has no frames \(F = 0\)"):
        manipret.retarget(m[0:0], office, office)
    with pytest.raises(InputError, match="retarget: options: expected RetargetOptions, got dict"):
        manipret.retarget(m, office, office, options={"samples": 10})


def test_a_regressor_with_a_vanishing_scale_is_refused(tmp_path):
    from manipret.refpose.regressor import ReferencePoseRegressor

    rng = np.random.default_rng(0)
    x = rng.normal(size=(40, 3))
    reg = ReferencePoseRegressor(hidden_layer_sizes=(4,), max_iter=50, n_init=1).fit(
        x, x @ [1.0, 2, 3]
    )
    arrays = dict(reg._arrays)
    arrays["x_scale"] = np.full(3, 1e-310)  # was: accepted, every output NaN
    with pytest.raises(manipret.ModelError, match="array 'x_scale' has scales below"):
        reg._set_arrays(arrays, "m.json")
