"""The hands' features (classify.hands) and models that record their feature columns."""

import json

import manipret
import numpy as np
import pytest
from manipret.body.skeleton import Skeleton
from manipret.classify.classifier import ManipulationClassifier
from manipret.classify.features import (
    FEATURE_NAMES,
    PAPER_FEATURE_NAMES,
    classifier_features,
    manipulation_features,
)
from manipret.classify.hands import HAND_FEATURE_NAMES, hand_features, polygon_signed_distance
from manipret.errors import ModelError
from manipret.synth.poses import Participant, synthesize_poses, synthetic_workplace


def _constructed(height: float):
    """One pose at a flat desk of a body ``height`` m tall: the left wrist 5 cm above the
    desk's centre, the right wrist on the desk's plane 10 cm beyond the middle of the edge
    nearest the centre, the head 40 cm above the left wrist looking straight down. Returns
    the features and the expected values (lengths for a 1.75 m body)."""
    wp = synthetic_workplace(0.74, 0.0, "chair")
    tp = wp.scene.task_plane()
    c, n = np.asarray(tp.center), np.asarray(tp.normal)
    poly = np.asarray(tp.polygon)
    mids = 0.5 * (poly + np.roll(poly, -1, axis=0))
    m = mids[np.argmin(np.linalg.norm(mids - c, axis=1))]
    r = float(np.linalg.norm(m - c))  # the centre's distance to the nearest edge
    out = (m - c) / r
    sk = Skeleton.default(height=height)
    pos = np.zeros((1, len(sk), 3))
    left, right = c + 0.05 * n, m + 0.10 * out
    pos[0, sk.role("left_hand")], pos[0, sk.role("right_hand")] = left, right
    head = (left + 0.40 * n)[None]
    got = hand_features(sk, pos, head, -n[None], wp.scene)
    k = 1.75 / height
    right_angle = np.arctan2(r + 0.10, 0.45)
    want = {
        "gaze_hand_angle_mean": 0.5 * right_angle,
        "gaze_hand_angle_min": 0.0,
        "hand_surface_distance_scaled": 0.05 * k,
        "hand_inside_scaled": r * k,
        "hands_apart_scaled": float(np.linalg.norm(left - right)) * k,
        "head_hand_scaled": 0.40 * k,
    }
    return got, want


@pytest.mark.parametrize("height", [1.75, 1.5])
def test_hand_features_of_a_constructed_pose(height):
    got, want = _constructed(height)
    assert got.shape == (1, len(HAND_FEATURE_NAMES)) and got.dtype == np.float32
    for j, name in enumerate(HAND_FEATURE_NAMES):
        assert got[0, j] == pytest.approx(want[name], abs=1e-5), name


def test_polygon_signed_distance_inside_and_outside():
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    pts = np.array([[0.5, 0.5], [0.5, 0.1], [1.3, 0.5], [1.3, 1.4]])
    np.testing.assert_allclose(
        polygon_signed_distance(pts, square), [0.5, 0.1, -0.3, -0.5], atol=1e-12
    )
    np.testing.assert_allclose(
        polygon_signed_distance(pts, square[::-1]), [0.5, 0.1, -0.3, -0.5], atol=1e-12
    )


@pytest.fixture(scope="module")
def poses():
    wp = synthetic_workplace(0.74, 15.0, "chair")
    sk = Skeleton.default(height=1.7)
    p = synthesize_poses(["typing", "looking_away", "stretching"], [wp], [Participant("a", sk)],
                         8, seed=4, check=False)  # fmt: skip
    _, glob = sk.forward(p.rotations, p.root_positions, with_globals=True)
    return wp, sk, p, glob


def test_extended_columns_are_the_paper_three_then_the_hands(poses):
    wp, sk, p, glob = poses
    x = classifier_features(p.positions, wp.scene, skeleton=sk, rotations=glob)
    assert x.shape == (len(p), len(FEATURE_NAMES)) and FEATURE_NAMES[:3] == PAPER_FEATURE_NAMES
    three = manipulation_features(p.positions, wp.scene, skeleton=sk, rotations=glob)
    np.testing.assert_array_equal(x[:, :3], three)
    np.testing.assert_array_equal(
        classifier_features(p.positions, wp.scene, skeleton=sk, rotations=glob,
                            names=PAPER_FEATURE_NAMES), three,
    )  # fmt: skip
    m = manipret.Motion(sk, p.rotations, p.root_positions, 30.0)
    np.testing.assert_array_equal(classifier_features(m, wp.scene), x)
    with pytest.raises(manipret.InputError, match="known sets"):
        classifier_features(m, wp.scene, names=("visual_field_ratio",))


def test_eyes_on_the_hands_tell_typing_from_looking_away(poses):
    """Typing and looking away both have the hands on the keyboard; the eyes are on them
    only when typing (the rule turns the eyes 40-77 degrees away when looking away)."""
    wp, sk, p, glob = poses
    x = classifier_features(p.positions, wp.scene, skeleton=sk, rotations=glob)
    col = {n: x[:, j] for j, n in enumerate(FEATURE_NAMES)}
    typing, away = p.kind == "typing", p.kind == "looking_away"
    angle = col["gaze_hand_angle_mean"]
    assert np.median(angle[away]) > np.median(angle[typing]) + 0.3
    # Both rest the hands on the work surface; stretching holds them far above it.
    near = col["hand_surface_distance_scaled"]
    assert near[typing | away].max() < 0.15 < near[p.kind == "stretching"].min()


def _fitted(width: int) -> ManipulationClassifier:
    rng = np.random.default_rng(0)
    x = rng.normal(size=(60, width))
    y = x[:, 0] + 0.3 * rng.normal(size=60) > 0
    return ManipulationClassifier(C_grid=(1.0,), gamma_grid=(0.3,), n_jobs=1).fit(x, y)


def test_a_model_records_its_feature_columns(tmp_path):
    ext, paper = _fitted(len(FEATURE_NAMES)), _fitted(3)
    assert ext.feature_names == FEATURE_NAMES and paper.feature_names == PAPER_FEATURE_NAMES
    ext.save(tmp_path / "ext")
    doc = json.loads((tmp_path / "ext.json").read_text())
    assert doc["metadata"]["feature_names"] == list(FEATURE_NAMES)
    assert ManipulationClassifier.load(tmp_path / "ext.json").feature_names == FEATURE_NAMES
    with pytest.raises(manipret.InputError, match=r"\(n, 9\)"):
        ext.decision_function(np.zeros((2, 3)))
    with pytest.raises(manipret.InputError, match=r"\(n, 3\)"):
        ManipulationClassifier(n_jobs=1).fit(np.zeros((10, 5)), np.arange(10) % 2)


@pytest.mark.parametrize(
    "names, match",
    [
        (list(PAPER_FEATURE_NAMES), "takes 9 features, expected 3|shape"),
        (["visual_field_ratio", "head_distance", "projected_area"], "not a feature set"),
        (list(FEATURE_NAMES[:8]), "not a feature set"),
    ],
)
def test_a_model_with_other_feature_columns_is_refused(tmp_path, names, match):
    _fitted(len(FEATURE_NAMES)).save(tmp_path / "m")
    doc = json.loads((tmp_path / "m.json").read_text())
    doc["metadata"]["feature_names"] = names
    (tmp_path / "m.json").write_text(json.dumps(doc))
    with pytest.raises(ModelError, match=match) as e:
        ManipulationClassifier.load(tmp_path / "m.json")
    assert "m.json" in str(e.value)


def test_the_shipped_classifier_reads_the_shipped_feature_set():
    """``manipret train`` fits the shipped model on SHIPPED_FEATURES (the paper's three)."""
    from manipret.classify.features import FEATURE_SETS, SHIPPED_FEATURES

    assert ManipulationClassifier.default().feature_names == FEATURE_SETS[SHIPPED_FEATURES]
