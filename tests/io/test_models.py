"""Model inference in the Rust core against scikit-learn, the two estimators, and model files."""

import hashlib
import json

import manipret
import numpy as np
import pytest
from manipret import ManipulationClassifier, ModelError, ReferencePoseRegressor
from manipret._core import CoreMlp, CoreSvc
from manipret.io.models import load_model, model_paths, save_model
from sklearn.neural_network import MLPRegressor
from sklearn.preprocessing import StandardScaler
from sklearn.svm import SVC


def blobs(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Overlapping classes in 3 features with different scales (like the paper's)."""
    rng = np.random.default_rng(seed)
    y = rng.random(n) < 0.4
    x = rng.normal(0, 1, (n, 3)) + y[:, None] * np.array([2.0, -1.5, 1.5])
    return x * np.array([0.3, 0.5, 0.2]) + np.array([0.2, 0.6, 0.05]), y


# -- Rust inference against scikit-learn ----------------------------------------------------


@pytest.mark.parametrize(("C", "gamma"), [(1.0, 0.3), (100.0, 3.0), (0.1, "scale")])
def test_core_svc_matches_sklearn(C, gamma):
    x, y = blobs(400, seed=1)
    sc = StandardScaler().fit(x)
    svc = SVC(kernel="rbf", C=C, gamma=gamma).fit(sc.transform(x), y)
    core = CoreSvc(
        sc.mean_, sc.scale_, svc.support_vectors_, svc.dual_coef_[0], svc.intercept_[0], svc._gamma
    )
    xt = np.random.default_rng(2).normal(0.3, 0.6, (1000, 3))
    want = svc.decision_function(sc.transform(xt))
    got = core.decision_function(xt)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-5)
    # Positive decision is the second class, as scikit-learn predicts.
    np.testing.assert_array_equal(got > 0, svc.predict(sc.transform(xt)))
    assert core.n_support == len(svc.support_vectors_)


# Convergence does not matter for parity: a short fit keeps the test fast.
@pytest.mark.filterwarnings("ignore::sklearn.exceptions.ConvergenceWarning")
@pytest.mark.parametrize("activation", ["relu", "tanh", "logistic", "identity"])
@pytest.mark.parametrize("hidden", [(5,), (7, 4)])
def test_core_mlp_matches_sklearn(activation, hidden):
    rng = np.random.default_rng(3)
    x = rng.normal(0, 1, (300, 4)) * [1, 10, 0.1, 3]
    y = np.stack([np.sin(x[:, 0]) + x[:, 1] * 0.1, x[:, 2] * x[:, 3], x[:, 0] - x[:, 3]], 1)
    xs, ys = StandardScaler().fit(x), StandardScaler().fit(y)
    mlp = MLPRegressor(
        hidden_layer_sizes=hidden,
        activation=activation,
        solver="lbfgs",
        max_iter=100,
        random_state=0,
    )
    mlp.fit(xs.transform(x), ys.transform(y))
    core = CoreMlp(
        mlp.coefs_, mlp.intercepts_, activation, xs.mean_, xs.scale_, ys.mean_, ys.scale_
    )
    xt = rng.normal(0, 1, (777, 4)) * [1, 10, 0.1, 3]
    want = ys.inverse_transform(mlp.predict(xs.transform(xt)))
    np.testing.assert_allclose(core.predict(xt), want, rtol=0, atol=1e-5)
    assert (core.n_inputs, core.n_outputs) == (4, 3)


def test_core_models_reject_bad_parameters_and_input():
    z = np.zeros(3)
    with pytest.raises(ModelError, match="scale"):
        CoreSvc(z, z, np.zeros((2, 3)), np.ones(2), 0.0, 1.0)
    with pytest.raises(ModelError, match="support"):
        CoreSvc(z, np.ones(3), np.zeros((2, 3)), np.ones(3), 0.0, 1.0)
    with pytest.raises(ModelError, match="activation"):
        CoreMlp([np.zeros((3, 1))], [np.zeros(1)], "swish", z, np.ones(3), z[:1], np.ones(1))
    with pytest.raises(ModelError, match="coefs"):
        CoreMlp(
            [np.zeros((3, 2)), np.zeros((3, 1))],
            [np.zeros(2), np.zeros(1)],
            "relu",
            z,
            np.ones(3),
            z[:1],
            np.ones(1),
        )
    svc = CoreSvc(z, np.ones(3), np.zeros((1, 3)), np.ones(1), 0.0, 1.0)
    with pytest.raises(manipret.InputError, match=r"\(n, 3\)"):
        svc.decision_function(np.zeros((2, 4)))
    with pytest.raises(manipret.InputError, match="non-finite"):
        svc.decision_function(np.full((2, 3), np.nan))


# -- the classifier -------------------------------------------------------------------------


@pytest.fixture(scope="module")
def fitted_classifier() -> tuple[ManipulationClassifier, np.ndarray, np.ndarray]:
    x, y = blobs(300, seed=4)
    clf = ManipulationClassifier(C_grid=(0.1, 1, 10), gamma_grid=(0.1, 1.0), n_jobs=1)
    return clf.fit(x, y), x, y


def test_classifier_runs_in_core_and_matches_sklearn(fitted_classifier):
    clf, x, y = fitted_classifier
    assert clf.best_params_["C"] in (0.1, 1, 10) and clf.best_params_["gamma"] in (0.1, 1.0)
    assert 0.0 <= clf.cv_error_ < 0.15
    xt, _ = blobs(500, seed=5)
    np.testing.assert_allclose(
        clf.decision_function(xt), clf.pipeline_.decision_function(xt), atol=1e-5
    )
    np.testing.assert_array_equal(clf.predict(xt), clf.pipeline_.predict(xt))
    assert clf.predict(xt).dtype == np.bool_
    assert clf.score(x, y) > 0.9


def test_classifier_is_deterministic():
    x, y = blobs(200, seed=6)
    kw = {"C_grid": (1, 10), "gamma_grid": (0.3, 1.0), "n_jobs": 1, "seed": 3}
    a = ManipulationClassifier(**kw).fit(x, y)
    b = ManipulationClassifier(**kw).fit(x, y.astype(int))
    assert a.best_params_ == b.best_params_ and a.cv_error_ == b.cv_error_
    np.testing.assert_array_equal(a.decision_function(x), b.decision_function(x))


@pytest.mark.parametrize(
    ("X", "y", "match"),
    [
        (np.zeros((10, 2)), np.zeros(10), r"\(n, 3\)"),
        (np.full((10, 3), np.nan), np.zeros(10), "non-finite visual_field_ratio"),
        (np.zeros((10, 3)), np.full(10, 2), "0/1"),
        (np.zeros((10, 3)), np.zeros(9), r"\(10,\)"),
        (np.zeros((10, 3)), np.r_[np.ones(1), np.zeros(9)], "at least 2"),
    ],
)
def test_classifier_rejects_bad_training_data(X, y, match):
    with pytest.raises(manipret.InputError, match=match):
        ManipulationClassifier(n_jobs=1).fit(X, y)


def test_unfitted_models_say_so():
    with pytest.raises(ModelError, match="not fitted"):
        ManipulationClassifier().predict(np.zeros((1, 3)))
    with pytest.raises(ModelError, match="not fitted"):
        ReferencePoseRegressor().predict(np.zeros((1, 3)))


def test_classifier_round_trip(fitted_classifier, tmp_path):
    clf, x, _ = fitted_classifier
    clf.save(tmp_path / "clf")
    doc = json.loads((tmp_path / "clf.json").read_text())
    assert doc["format"] == "manipret-model" and doc["format_version"] == 1
    assert doc["kind"] == "manipulation-classifier" and doc["sklearn_version"]
    assert doc["metadata"]["feature_names"] == list(clf.feature_names)
    assert set(doc["arrays"]) >= {"support_vectors", "dual_coef", "scaler_mean"}
    # No temporary files left behind.
    assert sorted(p.name for p in tmp_path.iterdir()) == ["clf.json", "clf.npz"]
    back = ManipulationClassifier.load(tmp_path / "clf.json")
    assert back.best_params_ == clf.best_params_ and back.cv_error_ == clf.cv_error_
    assert back.pipeline_ is None
    np.testing.assert_array_equal(back.decision_function(x), clf.decision_function(x))


def test_default_models(fitted_classifier, tmp_path, monkeypatch):
    import manipret.classify.classifier
    import manipret.refpose.regressor

    monkeypatch.setattr(
        manipret.classify.classifier, "default_model_path", lambda n: tmp_path / f"{n}.json"
    )
    monkeypatch.setattr(
        manipret.refpose.regressor, "default_model_path", lambda n: tmp_path / f"{n}.json"
    )
    with pytest.raises(
        ModelError, match="classifier.json: the default classifier is not installed"
    ):
        ManipulationClassifier.default()
    with pytest.raises(ModelError, match="regressor.json: the default reference-pose regressor"):
        ReferencePoseRegressor.default()
    clf, x, _ = fitted_classifier
    clf.save(tmp_path / "classifier")
    np.testing.assert_array_equal(
        ManipulationClassifier.default().decision_function(x), clf.decision_function(x)
    )


# -- model files: everything that can go wrong -----------------------------------------------


def _rewrite(stem, change_array=None, change_doc=None, rehash=True):
    """Modify a saved model: arrays through ``change_array(dict)``, JSON through ``change_doc``."""
    jpath, npath = model_paths(stem)
    doc = json.loads(jpath.read_text())
    if change_array is not None:
        with np.load(npath, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        change_array(arrays)
        np.savez(npath, **arrays)
        if rehash:
            for k, a in arrays.items():
                doc["arrays"][k] = {
                    "shape": list(a.shape),
                    "dtype": a.dtype.name,
                    "sha256": hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest(),
                }
    if change_doc is not None:
        change_doc(doc)
    jpath.write_text(json.dumps(doc))


def _set(d, k, v):
    d[k] = v


def _nan(a):
    a["dual_coef"] = a["dual_coef"].copy()
    a["dual_coef"][0] = np.nan


CASES = [
    ("tampered", lambda s: _rewrite(s, lambda a: a["dual_coef"].__imul__(2), rehash=False),
     r"clf\.json: arrays\.dual_coef: SHA-256 mismatch"),
    ("nan", lambda s: _rewrite(s, _nan), r"arrays\.dual_coef: holds NaN"),
    ("wrong_shape", lambda s: _rewrite(s, lambda a: _set(a, "support_vectors", a["support_vectors"][:, :2].copy())),
     r"clf\.json: array 'support_vectors' has shape"),
    ("manifest_shape", lambda s: _rewrite(s, change_doc=lambda d: _set(d["arrays"]["gamma"], "shape", [2])),
     r"arrays\.gamma: shape is \[1\]"),
    ("inconsistent", lambda s: _rewrite(s, lambda a: _set(a, "dual_coef", a["dual_coef"][:-1].copy())),
     r"clf\.json: array 'dual_coef' has shape"),
    ("version", lambda s: _rewrite(s, change_doc=lambda d: _set(d, "format_version", 99)),
     r"clf\.json: field 'format_version' is 99"),
    ("format", lambda s: _rewrite(s, change_doc=lambda d: _set(d, "format", "joblib")),
     r"clf\.json: field 'format'"),
    ("kind", lambda s: _rewrite(s, change_doc=lambda d: _set(d, "kind", "reference-pose-regressor")),
     r"clf\.json: field 'kind'"),
    ("missing_field", lambda s: _rewrite(s, change_doc=lambda d: d.pop("arrays")),
     r"clf\.json: field 'arrays' is missing"),
    ("missing_array", lambda s: _rewrite(s, lambda a: a.pop("gamma"), rehash=False),
     r"clf\.npz: array 'gamma' listed in clf\.json is missing"),
    ("truncated_npz", lambda s: model_paths(s)[1].write_bytes(model_paths(s)[1].read_bytes()[:200]),
     r"clf\.npz: cannot read the arrays"),
    ("truncated_json", lambda s: model_paths(s)[0].write_text(model_paths(s)[0].read_text()[:50]),
     r"clf\.json: not valid JSON"),
    ("no_npz", lambda s: model_paths(s)[1].unlink(), r"clf\.npz: array file not found"),
    ("no_json", lambda s: model_paths(s)[0].unlink(), r"clf\.json: model file not found"),
]  # fmt: skip


@pytest.mark.parametrize(("name", "damage", "match"), CASES, ids=[c[0] for c in CASES])
def test_damaged_model_files_raise_model_error(fitted_classifier, tmp_path, name, damage, match):
    clf, _, _ = fitted_classifier
    stem = tmp_path / "clf"
    clf.save(stem)
    damage(stem)
    with pytest.raises(ModelError, match=match):
        ManipulationClassifier.load(stem)


def test_pickled_arrays_are_refused(tmp_path):
    save_model(tmp_path / "m", "test", {"a": np.ones(3)})
    np.savez(tmp_path / "m.npz", a=np.array([object()], dtype=object))
    with pytest.raises(ModelError, match=r"m\.npz: cannot read the arrays"):
        load_model(tmp_path / "m")
    with pytest.raises(ModelError, match="dtype object"):
        save_model(tmp_path / "m2", "test", {"a": np.array([None], dtype=object)})


def test_model_files_keep_exact_values(tmp_path):
    arrays = {"f": np.random.default_rng(0).normal(size=(4, 5)), "i": np.arange(3, dtype=np.int32)}
    save_model(tmp_path / "m.json", "test", arrays, {"h": 1}, {"names": ["a"]})
    mf = load_model(tmp_path / "m.npz", "test")
    assert mf.hyperparameters == {"h": 1} and mf.metadata == {"names": ["a"]}
    for k, a in arrays.items():
        np.testing.assert_array_equal(mf.arrays[k], a)
        assert mf.arrays[k].dtype == a.dtype


# -- the regressor --------------------------------------------------------------------------


def plane_data(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A smooth made-up map from 'task plane' inputs (m, unit normal, rad) to pose features."""
    rng = np.random.default_rng(seed)
    h = rng.uniform(0.6, 1.1, n)
    tilt = rng.uniform(0, 0.5, n)
    ang = rng.uniform(0, 0.8, n)
    x = np.stack([np.zeros(n), h, 0.4 + 0.1 * tilt, np.sin(tilt), np.cos(tilt), ang], 1)
    y = np.stack([0.3 + 0.5 * h, -0.9 * np.ones(n) + 0.2 * h**2, 0.1 * tilt + 0.05 * ang], 1)
    return x, y + rng.normal(0, 0.002, y.shape)


def test_regressor_fits_and_predicts_in_core():
    x, y = plane_data(400, seed=7)
    names_in = ["px", "py", "pz", "ny", "nz", "hand_angle"]
    reg = ReferencePoseRegressor(seed=1).fit(x, y, input_names=names_in)
    assert reg.input_names_ == names_in and reg.output_names_ == ["y0", "y1", "y2"]
    xt, yt = plane_data(200, seed=8)
    assert reg.score(xt, yt) > 0.95
    assert reg.hidden_layer_sizes == (5,) and reg.mlp_.coefs_[0].shape == (6, 5)
    # The Rust forward pass reproduces scikit-learn's (through the two scalers).
    xs = StandardScaler().fit(x)
    ys = StandardScaler().fit(y)
    want = ys.inverse_transform(reg.mlp_.predict(xs.transform(xt)))
    np.testing.assert_allclose(reg.predict(xt), want, atol=1e-5)


def test_regressor_round_trip_and_1d_targets(tmp_path):
    x, y = plane_data(200, seed=9)
    reg = ReferencePoseRegressor(activation="relu", n_init=2).fit(x, y[:, 0], output_names=["h"])
    assert reg.predict(x).shape == (200, 1)
    reg.save(tmp_path / "reg")
    back = ReferencePoseRegressor.load(tmp_path / "reg")
    assert back.output_names_ == ["h"] and back.activation == "relu"
    assert back.train_r2_ == reg.train_r2_
    np.testing.assert_array_equal(back.predict(x), reg.predict(x))
    with pytest.raises(manipret.InputError, match=r"\(n, 6\)"):
        back.predict(x[:, :5])


def test_regressor_file_with_wrong_layer_shapes(tmp_path):
    x, y = plane_data(100, seed=10)
    ReferencePoseRegressor().fit(x, y).save(tmp_path / "reg")
    _rewrite(tmp_path / "reg", lambda a: _set(a, "coef_1", a["coef_1"][:3].copy()))
    with pytest.raises(ModelError, match=r"reg\.json: mlp coefs\[1\]"):
        ReferencePoseRegressor.load(tmp_path / "reg")
