"""The manipulation classifier (DESIGN.md §3.3): an RBF C-SVM on the manipulation features.

Its columns are one of :data:`~manipret.classify.features.FEATURE_SETS` (the shipped model:
:data:`~manipret.classify.features.SHIPPED_FEATURES`, the paper's three); a
model records them, and a model file whose columns are no feature set, or whose arrays do
not match them, is refused (:class:`~manipret.errors.ModelError`).

Training uses scikit-learn — ``Pipeline(StandardScaler, SVC(kernel="rbf"))`` with C and gamma
chosen by ``GridSearchCV`` over a 10-fold stratified, shuffled (seeded) split. Once fitted, the
scaler and the support vectors are copied into the Rust core (:class:`manipret._core.CoreSvc`),
which computes every decision value: no scikit-learn call at inference time, GIL released,
batched. Models are saved as plain data (:mod:`manipret.io.models`).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from manipret import kernels
from manipret._core import CoreSvc
from manipret.classify.features import FEATURE_NAMES, FEATURE_SETS, feature_set_of
from manipret.errors import InputError, ModelError
from manipret.io.models import ModelFile, default_model_path, load_model, save_model

__all__ = ["ManipulationClassifier", "FEATURE_NAMES"]

KIND = "manipulation-classifier"
DEFAULT_C_GRID: tuple[float, ...] = (0.1, 1.0, 10.0, 100.0, 1000.0)
#: gamma acts on standardised features, so values around 1/3 (one over the feature count) matter.
DEFAULT_GAMMA_GRID: tuple[float, ...] = (0.01, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0)


def _features(
    X: ArrayLike, name: str = "X", names: tuple[str, ...] = FEATURE_NAMES
) -> NDArray[np.float64]:
    x = np.asarray(X, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != len(names):
        raise InputError(
            f"{name}: expected shape (n, {len(names)}) with columns "
            f"{', '.join(names)}; got {x.shape}"
        )
    bad = ~np.isfinite(x)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise InputError(f"{name}: non-finite {names[c]} in row {r}")
    return np.ascontiguousarray(x)


def _feature_set(names: Sequence[str], where: str) -> tuple[str, ...]:
    """``names`` as a tuple when it is one of :data:`FEATURE_SETS`, else ModelError."""
    t = tuple(names)
    if t not in FEATURE_SETS.values():
        known = "; ".join(f"{k}: {list(v)}" for k, v in FEATURE_SETS.items())
        raise ModelError(
            f"{where}: field 'metadata.feature_names' is {list(t)!r}, not a feature set this "
            f"version computes ({known}); retrain the model with `manipret train`"
        )
    return t


def _labels(y: ArrayLike, n: int) -> NDArray[np.bool_]:
    a = np.asarray(y)
    if a.shape != (n,):
        raise InputError(f"y: expected shape ({n},), got {a.shape}")
    if a.dtype != np.bool_:
        if not np.issubdtype(a.dtype, np.number) or not np.all(np.isin(a, (0, 1))):
            raise InputError("y: labels must be bool or 0/1 (1 = manipulating)")
    return a.astype(bool)


class ManipulationClassifier:
    """Is a pose a manipulating interaction? RBF C-SVM on the columns ``feature_names``.

    Parameters
    ----------
    feature_names : the columns of ``X``, one of
        :data:`~manipret.classify.features.FEATURE_SETS`; by default the set with as many
        columns as the ``X`` given to :meth:`fit`. Saved with the model, and what the
        pipeline computes for it (:func:`~manipret.classify.features.classifier_features`).
    C_grid, gamma_grid : the values searched by cross-validation.
    n_splits : folds of the stratified cross-validation (the paper's 10).
    seed : seeds the fold shuffle, so the same data gives the same model.
    n_jobs : parallel fits of the grid search (keep it small on small machines).

    Attributes (after ``fit`` or ``load``)
    ----------
    best_params_ : {"C": float, "gamma": float}
    cv_error_ : float, cross-validated error rate of the best parameters (None when they were
        chosen on a validation set).
    validation_error_ : float, validation error of the best parameters (None after CV).
    n_support_ : int, number of support vectors.
    pipeline_ : the fitted scikit-learn pipeline (after ``fit`` only; None after ``load``).
    """

    def __init__(
        self,
        *,
        feature_names: Sequence[str] | None = None,
        C_grid: Sequence[float] = DEFAULT_C_GRID,
        gamma_grid: Sequence[float] = DEFAULT_GAMMA_GRID,
        n_splits: int = 10,
        seed: int = 0,
        n_jobs: int = 2,
    ) -> None:
        if not C_grid or not gamma_grid or min(C_grid) <= 0 or min(gamma_grid) <= 0:
            raise InputError("C_grid and gamma_grid must be non-empty lists of positive numbers")
        if n_splits < 2:
            raise InputError(f"n_splits: {n_splits} folds, need at least 2")
        self.feature_names: tuple[str, ...] | None = None
        if feature_names is not None:
            try:
                self.feature_names = _feature_set(feature_names, "ManipulationClassifier")
            except ModelError as e:
                raise InputError(str(e)) from None
        self.C_grid = tuple(float(c) for c in C_grid)
        self.gamma_grid = tuple(float(g) for g in gamma_grid)
        self.n_splits = int(n_splits)
        self.seed = int(seed)
        self.n_jobs = int(n_jobs)
        self.best_params_: dict[str, float] | None = None
        self.cv_error_: float | None = None
        self.validation_error_: float | None = None
        self.n_support_: int | None = None
        self.pipeline_: Any = None
        self.metadata_: dict[str, Any] = {}
        self._core: CoreSvc | None = None
        self._params: dict[str, NDArray[np.float64]] = {}

    # -- training -------------------------------------------------------------------------

    def fit(
        self,
        X: ArrayLike,
        y: ArrayLike,
        *,
        validation: tuple[ArrayLike, ArrayLike] | None = None,
    ) -> ManipulationClassifier:
        """Fit on features ``X (n, len(feature_names))`` (any real dtype) and labels ``y (n,)`` bool or 0/1.

        C and gamma are chosen on ``validation = (X_val, y_val)`` when given (the lowest
        validation error; the first in grid order on a tie), else by stratified k-fold CV on
        ``X``. The fold count drops to the size of the smaller class when that class is
        smaller than ``n_splits`` (stratification needs one member per fold); each class
        needs two members.
        """
        if validation is not None:
            return self._fit_on_validation(X, y, validation)
        from sklearn.model_selection import GridSearchCV, StratifiedKFold
        from sklearn.pipeline import Pipeline
        from sklearn.preprocessing import StandardScaler
        from sklearn.svm import SVC

        x = _features(X, names=self._names_for(X))
        lab = _labels(y, len(x))
        smaller = int(min(lab.sum(), (~lab).sum()))
        if smaller < 2:
            raise InputError(
                f"y: each class needs at least 2 poses to cross-validate; got {int(lab.sum())} "
                f"manipulating and {int((~lab).sum())} not"
            )
        folds = StratifiedKFold(min(self.n_splits, smaller), shuffle=True, random_state=self.seed)
        pipe = Pipeline([("scaler", StandardScaler()), ("svc", SVC(kernel="rbf"))])
        search = GridSearchCV(
            pipe,
            {"svc__C": list(self.C_grid), "svc__gamma": list(self.gamma_grid)},
            cv=folds,
            scoring="accuracy",
            n_jobs=self.n_jobs,
            refit=True,
        )
        search.fit(x, lab)
        best = search.best_estimator_
        self.pipeline_ = best
        self.best_params_ = {
            "C": float(search.best_params_["svc__C"]),
            "gamma": float(search.best_params_["svc__gamma"]),
        }
        self.cv_error_ = float(1.0 - search.best_score_)
        self.metadata_ = {"n_train": len(x), "n_folds": folds.get_n_splits()}
        self._adopt(best)
        return self

    def _fit_on_validation(
        self, X: ArrayLike, y: ArrayLike, validation: tuple[ArrayLike, ArrayLike]
    ) -> ManipulationClassifier:
        from sklearn.pipeline import Pipeline
        from sklearn.preprocessing import StandardScaler
        from sklearn.svm import SVC

        x = _features(X, names=self._names_for(X))
        lab = _labels(y, len(x))
        xv = _features(validation[0], "X_val", self._names_for(X))
        yv = _labels(validation[1], len(xv))
        if lab.all() or not lab.any():
            raise InputError("y: both classes are needed to fit")
        best: Any = None
        best_err = np.inf
        for c in self.C_grid:
            for g in self.gamma_grid:
                pipe = Pipeline([("scaler", StandardScaler()), ("svc", SVC(C=c, gamma=g))])
                pipe.fit(x, lab)
                err = float(np.mean(pipe.predict(xv) != yv))
                if err < best_err:
                    best, best_err = pipe, err
                    self.best_params_ = {"C": float(c), "gamma": float(g)}
        self.pipeline_ = best
        self.cv_error_ = None
        self.validation_error_ = best_err
        self.metadata_ = {"n_train": len(x), "n_validation": len(xv), "selection": "validation"}
        self._adopt(best)
        return self

    def _names_for(self, X: ArrayLike) -> tuple[str, ...]:
        """The columns of ``X`` to fit on: ``feature_names`` when given, else the feature set
        with as many columns as ``X`` (set on the model)."""
        if self.feature_names is None:
            self.feature_names = feature_set_of(X)
        return self.feature_names

    def _adopt(self, best: Any) -> None:
        """Copy a fitted scaler + SVC pipeline into the Rust core."""
        scaler, svc = best.named_steps["scaler"], best.named_steps["svc"]
        if list(svc.classes_) != [False, True]:  # pragma: no cover - guarded by _labels
            raise ModelError(f"fit: unexpected classes {svc.classes_}")
        self._set_params(
            {
                "scaler_mean": scaler.mean_,
                "scaler_scale": scaler.scale_,
                "support_vectors": svc.support_vectors_,
                "dual_coef": svc.dual_coef_[0],
                "intercept": svc.intercept_[:1],
                "gamma": np.array([svc._gamma]),
            }
        )

    def _set_params(self, p: dict[str, Any], where: str = "model") -> None:
        params = {k: np.ascontiguousarray(v, dtype=np.float64) for k, v in p.items()}
        try:
            self._core = CoreSvc(
                params["scaler_mean"],
                params["scaler_scale"],
                params["support_vectors"],
                params["dual_coef"],
                float(params["intercept"][0]),
                float(params["gamma"][0]),
            )
        except ModelError as e:
            raise ModelError(f"{where}: {e}") from None
        assert self.feature_names is not None
        if self._core.n_features != len(self.feature_names):
            raise ModelError(
                f"{where}: the model takes {self._core.n_features} features, expected "
                f"{len(self.feature_names)} ({', '.join(self.feature_names)})"
            )
        self._params = params
        self.n_support_ = self._core.n_support

    # -- inference ------------------------------------------------------------------------

    @property
    def is_fitted(self) -> bool:
        return self._core is not None

    def _require(self) -> CoreSvc:
        if self._core is None:
            raise ModelError("ManipulationClassifier is not fitted: call fit() or load()")
        return self._core

    def decision_function(self, X: ArrayLike) -> NDArray[np.float64]:
        """Signed distance-like score ``(n,)`` float64; positive means manipulating."""
        core = kernels.core_of(self, self._require())
        assert self.feature_names is not None
        return core.decision_function(_features(X, names=self.feature_names))

    def predict(self, X: ArrayLike) -> NDArray[np.bool_]:
        """``(n,)`` bool: True for manipulating poses."""
        return self.decision_function(X) > 0.0

    def score(self, X: ArrayLike, y: ArrayLike) -> float:
        """Accuracy on ``X (n, len(feature_names))``, ``y (n,)``."""
        self._require()
        assert self.feature_names is not None
        x = _features(X, names=self.feature_names)
        return float(np.mean(self.predict(x) == _labels(y, len(x))))

    # -- files ----------------------------------------------------------------------------

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write ``path.json`` + ``path.npz`` (plain data, atomic)."""
        self._require()
        assert self.best_params_ is not None
        save_model(
            path,
            KIND,
            self._params,
            hyperparameters={
                "C": self.best_params_["C"],
                "gamma": self.best_params_["gamma"],
                "C_grid": list(self.C_grid),
                "gamma_grid": list(self.gamma_grid),
                "n_splits": self.n_splits,
                "seed": self.seed,
            },
            metadata={
                "feature_names": list(self.feature_names or ()),
                "cv_error": self.cv_error_,
                **self.metadata_,
            },
        )

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> ManipulationClassifier:
        """Read a model written by :meth:`save`; ModelError names the file and field on failure."""
        mf = load_model(path, KIND)
        return cls._from_file(mf)

    @classmethod
    def _from_file(cls, mf: ModelFile) -> ManipulationClassifier:
        where = str(mf.path)
        names = mf.metadata.get("feature_names")
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise ModelError(f"{where}: field 'metadata.feature_names' is {names!r}")
        feature_names = _feature_set(names, where)
        d = len(feature_names)
        sv = mf.array("support_vectors", 2, shape=(None, d))
        p = {
            "scaler_mean": mf.array("scaler_mean", 1, shape=(d,)),
            "scaler_scale": mf.array("scaler_scale", 1, shape=(d,)),
            "support_vectors": sv,
            "dual_coef": mf.array("dual_coef", 1, shape=(sv.shape[0],)),
            "intercept": mf.array("intercept", 1, shape=(1,)),
            "gamma": mf.array("gamma", 1, shape=(1,)),
        }
        hp = mf.hyperparameters
        try:
            obj = cls(
                feature_names=feature_names,
                C_grid=hp.get("C_grid", DEFAULT_C_GRID),
                gamma_grid=hp.get("gamma_grid", DEFAULT_GAMMA_GRID),
                n_splits=int(hp.get("n_splits", 10)),
                seed=int(hp.get("seed", 0)),
            )
            obj.best_params_ = {"C": float(hp["C"]), "gamma": float(hp["gamma"])}
        except (KeyError, TypeError, ValueError) as e:
            raise ModelError(f"{where}: field 'hyperparameters' is incomplete: {e}") from None
        obj._set_params(p, where)
        cv = mf.metadata.get("cv_error")
        obj.cv_error_ = float(cv) if isinstance(cv, (int, float)) else None
        obj.metadata_ = {
            k: v for k, v in mf.metadata.items() if k not in ("feature_names", "cv_error")
        }
        return obj

    @classmethod
    def default(cls) -> ManipulationClassifier:
        """The classifier that ships with the package (``manipret/data/models/classifier``)."""
        path = default_model_path("classifier")
        if not path.exists():
            raise ModelError(
                f"{path}: the default classifier is not installed; train it with "
                "`manipret train`, or load your own with ManipulationClassifier.load(path)"
            )
        return cls.load(path)

    def __repr__(self) -> str:
        if not self.is_fitted:
            return "ManipulationClassifier(unfitted)"
        return (
            f"ManipulationClassifier(C={self.best_params_ and self.best_params_['C']}, "
            f"gamma={self.best_params_ and self.best_params_['gamma']}, "
            f"n_support={self.n_support_}, cv_error={self.cv_error_})"
        )
