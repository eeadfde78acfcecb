"""The regressor of the reference-pose generator (DESIGN.md §3.4): a small MLP.

``MLPRegressor(hidden_layer_sizes=(5,))`` — the paper's one hidden layer of five cells — between
a ``StandardScaler`` on the inputs and one on the outputs, trained with L-BFGS (the right solver
for a few thousand rows) from a seeded start. The default hidden activation is ``tanh``: the
paper does not name one, and a smooth map gives smooth poses as the task plane moves (ReLU
works too and is accepted). Once fitted, the weights go to the Rust core
(:class:`manipret._core.CoreMlp`), which computes every prediction.

It is generic over the input and output dimensions and keeps the feature names given to
``fit``; the generator (FK + IK) decides what the columns mean.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from manipret import kernels
from manipret._core import CoreMlp
from manipret.errors import InputError, ModelError
from manipret.io.models import ModelFile, default_model_path, load_model, save_model

__all__ = ["ReferencePoseRegressor"]

KIND = "reference-pose-regressor"
_ACTIVATIONS = ("identity", "logistic", "tanh", "relu")

#: Largest magnitude of a stored parameter (and inverse of the smallest scale) accepted.
_MAX_PARAMETER = 1e12


def _matrix(a: ArrayLike, name: str, cols: int | None = None) -> NDArray[np.float64]:
    x = np.asarray(a, dtype=np.float64)
    if x.ndim == 1 and name == "Y":
        x = x[:, None]
    if x.ndim != 2 or (cols is not None and x.shape[1] != cols):
        want = f"(n, {cols})" if cols is not None else "(n, d)"
        raise InputError(f"{name}: expected shape {want}, got {x.shape}")
    bad = ~np.isfinite(x)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise InputError(f"{name}: non-finite value in row {r}, column {c}")
    return np.ascontiguousarray(x)


def _names(given: Sequence[str] | None, n: int, prefix: str, what: str) -> list[str]:
    if given is None:
        return [f"{prefix}{k}" for k in range(n)]
    names = [str(s) for s in given]
    if len(names) != n or len(set(names)) != n:
        raise InputError(f"{what}: {len(names)} distinct names needed for {n} columns")
    return names


class ReferencePoseRegressor:
    """Task-plane description → pose features, an MLP with standardised inputs and outputs.

    Parameters
    ----------
    hidden_layer_sizes : hidden layer widths (the paper's ``(5,)``).
    activation : hidden activation, one of identity, logistic, tanh, relu.
    alpha : L2 penalty of the MLP.
    max_iter : L-BFGS iterations.
    n_init : fits from ``n_init`` seeded starts; the lowest training loss wins.
    seed : seeds the weight initialisation.

    Attributes (after ``fit`` or ``load``)
    ----------
    input_names_, output_names_ : column names given to ``fit``.
    train_r2_ : R² on the training data.
    mlp_ : the fitted scikit-learn MLPRegressor (after ``fit`` only).
    """

    def __init__(
        self,
        *,
        hidden_layer_sizes: Sequence[int] = (5,),
        activation: str = "tanh",
        alpha: float = 1e-4,
        max_iter: int = 5000,
        n_init: int = 1,
        seed: int = 0,
    ) -> None:
        sizes = tuple(int(h) for h in hidden_layer_sizes)
        if not sizes or min(sizes) < 1:
            raise InputError(f"hidden_layer_sizes: {hidden_layer_sizes!r} needs positive widths")
        if activation not in _ACTIVATIONS:
            raise InputError(f"activation: {activation!r} is not one of {', '.join(_ACTIVATIONS)}")
        if n_init < 1 or max_iter < 1 or alpha < 0:
            raise InputError("n_init and max_iter must be positive and alpha non-negative")
        self.hidden_layer_sizes = sizes
        self.activation = activation
        self.alpha = float(alpha)
        self.max_iter = int(max_iter)
        self.n_init = int(n_init)
        self.seed = int(seed)
        self.input_names_: list[str] = []
        self.output_names_: list[str] = []
        self.train_r2_: float | None = None
        self.mlp_: Any = None
        self.metadata_: dict[str, Any] = {}
        self._core: CoreMlp | None = None
        self._arrays: dict[str, NDArray[np.float64]] = {}

    # -- training -------------------------------------------------------------------------

    def fit(
        self,
        X: ArrayLike,
        Y: ArrayLike,
        *,
        input_names: Sequence[str] | None = None,
        output_names: Sequence[str] | None = None,
    ) -> ReferencePoseRegressor:
        """Fit on inputs ``X (n, d_in)`` and targets ``Y (n, d_out)`` (or ``(n,)``)."""
        from sklearn.exceptions import ConvergenceWarning
        from sklearn.neural_network import MLPRegressor
        from sklearn.preprocessing import StandardScaler

        x = _matrix(X, "X")
        y = _matrix(Y, "Y")
        if len(x) != len(y):
            raise InputError(f"X has {len(x)} rows and Y {len(y)}")
        if len(x) < 2:
            raise InputError(f"X: {len(x)} rows, need at least 2 to fit")
        self.input_names_ = _names(input_names, x.shape[1], "x", "input_names")
        self.output_names_ = _names(output_names, y.shape[1], "y", "output_names")
        xs, ys = StandardScaler().fit(x), StandardScaler().fit(y)
        xz, yz = xs.transform(x), ys.transform(y)
        best: Any = None
        converged = True
        for k in range(self.n_init):
            mlp = MLPRegressor(
                hidden_layer_sizes=self.hidden_layer_sizes,
                activation=self.activation,
                solver="lbfgs",
                alpha=self.alpha,
                max_iter=self.max_iter,
                random_state=self.seed + k,
            )
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always", ConvergenceWarning)
                mlp.fit(xz, yz)
            if best is None or mlp.loss_ < best.loss_:
                best = mlp
                converged = not any(issubclass(w.category, ConvergenceWarning) for w in caught)
        self.mlp_ = best
        arrays: dict[str, Any] = {
            "x_mean": xs.mean_,
            "x_scale": xs.scale_,
            "y_mean": ys.mean_,
            "y_scale": ys.scale_,
        }
        for i, (w, b) in enumerate(zip(best.coefs_, best.intercepts_, strict=True)):
            arrays[f"coef_{i}"] = w
            arrays[f"intercept_{i}"] = b
        self._set_arrays(arrays)
        self.metadata_ = {
            "n_train": len(x),
            "n_iter": int(best.n_iter_),
            "loss": float(best.loss_),
            "converged": converged,
        }
        self.train_r2_ = self.score(x, y)
        return self

    def _set_arrays(self, arrays: dict[str, Any], where: str = "model") -> None:
        a = {k: np.ascontiguousarray(v, dtype=np.float64) for k, v in arrays.items()}
        for k, v in a.items():  # a tiny scale or a huge weight turns every output into NaN
            if not (np.abs(v) <= _MAX_PARAMETER).all():
                raise ModelError(f"{where}: array {k!r} has values beyond ±{_MAX_PARAMETER:g}")
            if k in ("x_scale", "y_scale") and not (np.abs(v) >= 1 / _MAX_PARAMETER).all():
                raise ModelError(f"{where}: array {k!r} has scales below {1 / _MAX_PARAMETER:g}")
        n_layers = len(self.hidden_layer_sizes) + 1
        try:
            coefs = [a[f"coef_{i}"] for i in range(n_layers)]
            intercepts = [a[f"intercept_{i}"] for i in range(n_layers)]
            self._core = CoreMlp(
                coefs,
                intercepts,
                self.activation,
                a["x_mean"],
                a["x_scale"],
                a["y_mean"],
                a["y_scale"],
            )
        except KeyError as e:
            raise ModelError(f"{where}: array {e.args[0]!r} is missing") from None
        except ModelError as e:
            raise ModelError(f"{where}: {e}") from None
        for name, n in (
            ("input_names", self._core.n_inputs),
            ("output_names", self._core.n_outputs),
        ):
            got = getattr(self, name + "_")
            if len(got) != n:
                raise ModelError(f"{where}: field '{name}' has {len(got)} names for {n} columns")
        self._arrays = a

    # -- inference ------------------------------------------------------------------------

    @property
    def is_fitted(self) -> bool:
        return self._core is not None

    @property
    def n_inputs(self) -> int:
        return self._require().n_inputs

    @property
    def n_outputs(self) -> int:
        return self._require().n_outputs

    def _require(self) -> CoreMlp:
        if self._core is None:
            raise ModelError("ReferencePoseRegressor is not fitted: call fit() or load()")
        return self._core

    def predict(self, X: ArrayLike) -> NDArray[np.float64]:
        """``X (n, d_in)`` → ``(n, d_out)`` float64, in the units of the training targets."""
        core = kernels.core_of(self, self._require())
        return core.predict(_matrix(X, "X", core.n_inputs))

    def score(self, X: ArrayLike, Y: ArrayLike) -> float:
        """R² of the predictions, averaged uniformly over the outputs (scikit-learn's default)."""
        from sklearn.metrics import r2_score

        core = self._require()
        y = _matrix(Y, "Y", core.n_outputs)
        return float(r2_score(y, self.predict(X)))

    # -- files ----------------------------------------------------------------------------

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write ``path.json`` + ``path.npz`` (plain data, atomic)."""
        self._require()
        save_model(
            path,
            KIND,
            self._arrays,
            hyperparameters={
                "hidden_layer_sizes": list(self.hidden_layer_sizes),
                "activation": self.activation,
                "alpha": self.alpha,
                "max_iter": self.max_iter,
                "n_init": self.n_init,
                "seed": self.seed,
                "solver": "lbfgs",
            },
            metadata={
                "input_names": self.input_names_,
                "output_names": self.output_names_,
                "train_r2": self.train_r2_,
                **self.metadata_,
            },
        )

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> ReferencePoseRegressor:
        """Read a model written by :meth:`save`; ModelError names the file and field on failure."""
        return cls._from_file(load_model(path, KIND))

    @classmethod
    def _from_file(cls, mf: ModelFile) -> ReferencePoseRegressor:
        where = str(mf.path)
        hp, meta = mf.hyperparameters, mf.metadata
        try:
            obj = cls(
                hidden_layer_sizes=hp["hidden_layer_sizes"],
                activation=hp["activation"],
                alpha=float(hp.get("alpha", 1e-4)),
                max_iter=int(hp.get("max_iter", 5000)),
                n_init=int(hp.get("n_init", 1)),
                seed=int(hp.get("seed", 0)),
            )
        except (KeyError, TypeError, ValueError, InputError) as e:
            raise ModelError(f"{where}: field 'hyperparameters' is unusable: {e}") from None
        for name in ("input_names", "output_names"):
            v = meta.get(name)
            if not isinstance(v, list) or not all(isinstance(s, str) for s in v):
                raise ModelError(f"{where}: field 'metadata.{name}' is not a list of names")
            setattr(obj, name + "_", list(v))
        n_layers = len(obj.hidden_layer_sizes) + 1
        arrays = {
            "x_mean": mf.array("x_mean", 1),
            "x_scale": mf.array("x_scale", 1),
            "y_mean": mf.array("y_mean", 1),
            "y_scale": mf.array("y_scale", 1),
        }
        for i in range(n_layers):
            arrays[f"coef_{i}"] = mf.array(f"coef_{i}", 2)
            arrays[f"intercept_{i}"] = mf.array(f"intercept_{i}", 1)
        obj._set_arrays(arrays, where)
        r2 = meta.get("train_r2")
        obj.train_r2_ = float(r2) if isinstance(r2, (int, float)) else None
        obj.metadata_ = {
            k: v for k, v in meta.items() if k not in ("input_names", "output_names", "train_r2")
        }
        return obj

    @classmethod
    def default(cls) -> ReferencePoseRegressor:
        """The regressor that ships with the package (``manipret/data/models/regressor``)."""
        path = default_model_path("regressor")
        if not path.exists():
            raise ModelError(
                f"{path}: the default reference-pose regressor is not installed; train it with "
                "`manipret train`, or load your own with ReferencePoseRegressor.load(path)"
            )
        return cls.load(path)

    def __repr__(self) -> str:
        if not self.is_fitted:
            return "ReferencePoseRegressor(unfitted)"
        return (
            f"ReferencePoseRegressor({self.n_inputs} → {self.hidden_layer_sizes} → "
            f"{self.n_outputs}, activation={self.activation!r}, train_r2={self.train_r2_})"
        )
