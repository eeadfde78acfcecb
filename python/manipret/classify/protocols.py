"""Evaluation protocols of the manipulation classifier, with two baselines beside the SVM.

A protocol is a train / validation / test split of a labelled pose set given as boolean masks.
On each, three models are fitted on the training rows with their hyperparameters chosen on
the validation rows (lowest validation error) and scored on the test rows:

* ``svm``: the RBF C-SVM of :class:`~manipret.classify.classifier.ManipulationClassifier`
  (C and gamma from a grid);
* ``tree``: a decision tree (depth 1–10);
* ``knn``: k-nearest neighbours on standardised features (k from 1 to 45).

Grouped cross-validation folds (:func:`grouped_folds`: people and furniture groups, each
fold tests one cell of them) are pooled by :func:`run_folds`.

The baselines show what the SVM adds: on data whose classes a threshold or a lookup separates,
all three score alike. Errors are misclassification rates on the test rows.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from manipret.classify.classifier import ManipulationClassifier
from manipret.classify.features import feature_set_of
from manipret.errors import InputError

if TYPE_CHECKING:
    from manipret.synth.poses import Poses

__all__ = [
    "MODELS",
    "TREE_DEPTHS",
    "KNN_NEIGHBOURS",
    "ProtocolResult",
    "fit_baseline",
    "run_protocol",
    "run_folds",
    "grouped_folds",
    "N_FOLDS",
    "FOLD_OFFSETS",
    "best_single_feature_error",
    "choose_cone",
]

MODELS = ("svm", "tree", "knn")
TREE_DEPTHS: tuple[int, ...] = tuple(range(1, 11))
KNN_NEIGHBOURS: tuple[int, ...] = (1, 3, 5, 9, 15, 25, 45)
#: The SVM grid the protocols search (smaller than the classifier's default, for time).
SVM_C_GRID: tuple[float, ...] = (1.0, 10.0, 100.0, 1000.0)
SVM_GAMMA_GRID: tuple[float, ...] = (0.03, 0.1, 0.3, 1.0, 3.0)
#: Grouped cross-validation (:func:`grouped_folds`): people and procedural furniture models
#: each in this many groups; the test cells (people group ``a``, furniture group ``a + o``)
#: for each offset ``o`` of :data:`FOLD_OFFSETS`: each group is tested once per offset, and a
#: third of the procedural poses are test rows (all 36 cells took 2 minutes more).
N_FOLDS = 6
FOLD_OFFSETS = (0, 3)


@dataclass
class ProtocolResult:
    """Test errors of the three models on one protocol.

    name, description : what the protocol holds out; n_train, n_validation, n_test : rows;
    errors : model → test error; validation_errors : model → error on the validation rows
    (what chose the hyperparameters; absent with ``fixed`` ones); params : model → the
    chosen hyperparameters; per_type : interaction type → SVM test error on that type's
    test rows; features : the feature set the three models were given ("extended" or
    "paper", :data:`~manipret.classify.features.FEATURE_SETS`).
    """

    name: str
    description: str
    n_train: int
    n_validation: int
    n_test: int
    errors: dict[str, float] = field(default_factory=dict)
    validation_errors: dict[str, float] = field(default_factory=dict)
    params: dict[str, dict[str, float]] = field(default_factory=dict)
    per_type: dict[str, float] = field(default_factory=dict)
    features: str = "extended"

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _baseline(model: str, value: float, seed: int) -> Any:
    from sklearn.neighbors import KNeighborsClassifier
    from sklearn.pipeline import Pipeline
    from sklearn.preprocessing import StandardScaler
    from sklearn.tree import DecisionTreeClassifier

    if model == "tree":
        return DecisionTreeClassifier(max_depth=int(value), random_state=seed)
    return Pipeline(
        [("scaler", StandardScaler()), ("knn", KNeighborsClassifier(n_neighbors=int(value)))]
    )


def fit_baseline(
    model: str,
    x: NDArray,
    y: NDArray,
    xv: NDArray | None = None,
    yv: NDArray | None = None,
    value: float | None = None,
    seed: int = 0,
) -> tuple[Any, float]:
    """A fitted ``"tree"`` or ``"knn"`` and its hyperparameter (depth or k): ``value`` when
    given, else the grid value with the lowest error on ``(xv, yv)``."""
    if model not in ("tree", "knn"):
        raise InputError(f"fit_baseline: model must be tree or knn, got {model!r}")
    grid: Sequence[float] = TREE_DEPTHS if model == "tree" else KNN_NEIGHBOURS
    if value is not None:
        grid = [value]
    best: tuple[float, Any, float] | None = None
    for v in grid:
        if model == "knn" and v > len(x):
            continue
        m = _baseline(model, v, seed).fit(x, y)
        err = float(np.mean(m.predict(xv) != yv)) if xv is not None and len(grid) > 1 else 0.0
        if best is None or err < best[0]:
            best = (err, m, float(v))
    assert best is not None
    return best[1], best[2]


def run_protocol(
    name: str,
    description: str,
    x: NDArray,
    y: NDArray,
    kind: NDArray,
    train: NDArray,
    validation: NDArray,
    test: NDArray,
    *,
    seed: int = 0,
    fixed: dict[str, dict[str, float]] | None = None,
) -> ProtocolResult:
    """Fit the three models on ``x[train]`` (hyperparameters on ``validation``, or ``fixed``
    ``{"svm": {"C", "gamma"}, "tree": {"depth"}, "knn": {"k"}}``) and score them on
    ``test``. x : (n, d) features of a feature set (:func:`feature_set_of`); y : (n,) bool;
    kind : (n,) type names; masks (n,) bool."""
    tr, va, te = (np.asarray(m, dtype=bool) for m in (train, validation, test))
    if (tr & te).any() or (tr & va).any():
        raise InputError(f"protocol {name}: training rows overlap validation or test rows")
    if te.sum() == 0 or len(np.unique(y[tr])) < 2:
        raise InputError(f"protocol {name}: needs test rows and both classes in training")
    out = ProtocolResult(name, description, int(tr.sum()), int(va.sum()), int(te.sum()))
    if fixed is None and va.sum() == 0:
        raise InputError(f"protocol {name}: no validation rows to choose hyperparameters")
    names = feature_set_of(x)
    if fixed is not None:
        p = fixed["svm"]
        clf = ManipulationClassifier(
            feature_names=names, C_grid=(p["C"],), gamma_grid=(p["gamma"],), seed=seed
        )
        clf.fit(x[tr], y[tr], validation=(x[tr][:1], y[tr][:1]))
    else:
        clf = ManipulationClassifier(
            feature_names=names, C_grid=SVM_C_GRID, gamma_grid=SVM_GAMMA_GRID, seed=seed
        )
        clf.fit(x[tr], y[tr], validation=(x[va], y[va]))
    assert clf.best_params_ is not None
    pred = clf.predict(x[te])
    out.errors["svm"] = float(np.mean(pred != y[te]))
    if fixed is None:
        out.validation_errors["svm"] = float(clf.validation_error_ or 0.0)
    out.params["svm"] = dict(clf.best_params_)
    for k in np.unique(kind[te]):
        m = kind[te] == k
        out.per_type[str(k)] = float(np.mean(pred[m] != y[te][m]))
    for model, key in (("tree", "depth"), ("knn", "k")):
        value = fixed[model][key] if fixed is not None else None
        m, v = fit_baseline(model, x[tr], y[tr], x[va], y[va], value=value, seed=seed)
        out.errors[model] = float(np.mean(m.predict(x[te]) != y[te]))
        if fixed is None:
            out.validation_errors[model] = float(np.mean(m.predict(x[va]) != y[va]))
        out.params[model] = {key: v}
    return out


def run_folds(
    name: str,
    description: str,
    x: NDArray,
    y: NDArray,
    kind: NDArray,
    folds: Sequence[tuple[NDArray, NDArray, NDArray]],
    *,
    seed: int = 0,
) -> ProtocolResult:
    """:func:`run_protocol` on each fold ``(train, validation, test)`` (masks ``(n,)`` bool,
    hyperparameters chosen on each fold's own validation rows), pooled: every error is the
    wrong test rows of all folds over their test rows; ``n_train`` and ``n_validation`` are
    the folds' means, ``n_test`` their sum (each row in at most one fold's test rows)."""
    if not folds:
        raise InputError(f"protocol {name}: no folds")
    tests = np.stack([np.asarray(f[2], dtype=bool) for f in folds])
    if (tests.sum(axis=0) > 1).any():
        raise InputError(f"protocol {name}: a row is in the test rows of two folds")
    res = [run_protocol(name, description, x, y, kind, *f, seed=seed) for f in folds]
    n_te = np.array([r.n_test for r in res], dtype=float)
    out = ProtocolResult(
        name, description,
        int(round(np.mean([r.n_train for r in res]))),
        int(round(np.mean([r.n_validation for r in res]))),
        int(n_te.sum()),
    )  # fmt: skip
    for model in MODELS:
        out.errors[model] = float(np.dot([r.errors[model] for r in res], n_te) / n_te.sum())
        out.validation_errors[model] = float(np.mean([r.validation_errors[model] for r in res]))
    out.params = {f"fold{k}:{m}": v for k, r in enumerate(res) for m, v in r.params.items()}
    all_te = tests.any(axis=0)
    for t in np.unique(kind[all_te]):
        wrong = sum(
            r.per_type.get(str(t), 0.0) * np.sum(f[2] & (kind == t))
            for r, f in zip(res, folds, strict=True)
        )
        out.per_type[str(t)] = float(wrong / np.sum(all_te & (kind == t)))
    return out


def grouped_folds(
    poses: Poses, real: NDArray, k: int = N_FOLDS, offsets: tuple[int, ...] = FOLD_OFFSETS
) -> list[tuple[NDArray, NDArray, NDArray]]:
    """Grouped cross-validation folds ``(train, validation, test)`` (masks ``(n,)`` bool) over
    the procedural rows: participant ``p`` is in group ``p % k`` (heights spread over the
    groups), furniture model ``i`` (desk height ``i // 2``, tilt ``i % 2``) in group
    ``(i // 2 + (k // 2) * (i % 2)) % k`` (heights and tilts spread). The fold of cell
    ``(a, b)``, ``b = a + o`` for each offset ``o``, tests people group ``a`` at furniture
    group ``b``; its validation rows have people group ``a + 1`` or furniture group ``b + 1``
    (mod ``k``; the other factor from training), as the grouped split's; it trains on the
    other groups of both. No row is in two folds' test rows; real furniture in none.
    ``poses``: its ``participant`` and ``workplace`` indices ``(n,)`` are used; ``real``
    ``(n,)`` bool: rows at real furniture."""
    pi, wi = poses.participant, poses.workplace
    pg = pi % k
    wg = np.where(real, -1, (wi // 2 + (k // 2) * (wi % 2)) % k)
    out = []
    for o in offsets:
        for a in range(k):
            b = (a + o) % k
            a1, b1 = (a + 1) % k, (b + 1) % k
            p_tr = (pg != a) & (pg != a1)
            w_tr = (wg >= 0) & (wg != b) & (wg != b1)
            va = ((pg == a1) | (wg == b1)) & ((pg == a1) | p_tr) & ((wg == b1) | w_tr)
            out.append((p_tr & w_tr, va, (pg == a) & (wg == b)))
    return out


def best_single_feature_error(
    x_train: NDArray, y_train: NDArray, x_test: NDArray, y_test: NDArray
) -> dict[str, float]:
    """Test error of the best threshold on each feature alone (fitted on the training set):
    how separable the data is without combining features."""
    out = {}
    for k, name in enumerate(feature_set_of(x_train)):
        v = np.sort(np.unique(x_train[:, k]))
        cands = np.concatenate([[v[0] - 1], (v[:-1] + v[1:]) / 2, [v[-1] + 1]]) if v.size > 1 else v
        cands = cands[np.linspace(0, cands.size - 1, min(cands.size, 400)).astype(int)]
        best = (1.0, 0.0, True)
        for t in cands:
            for above in (True, False):
                pred = x_train[:, k] > t if above else x_train[:, k] <= t
                err = float(np.mean(pred != y_train))
                if err < best[0]:
                    best = (err, float(t), above)
        _, t, above = best
        pred = x_test[:, k] > t if above else x_test[:, k] <= t
        out[name] = float(np.mean(pred != y_test))
    return out


def choose_cone(errors: dict[float, float], n_validation: int, default: float) -> float:
    """The half-angle (degrees) the validation rows choose: ``default`` unless another angle
    of ``errors`` (angle → validation error) is lower by more than one standard error of
    ``default``'s error on ``n_validation`` rows (the one-standard-error rule: a difference
    smaller than the noise of the estimate does not move the choice)."""
    e0 = errors[default]
    se = float(np.sqrt(max(e0 * (1.0 - e0), 1e-12) / max(n_validation, 1)))
    best = min(errors, key=lambda k: errors[k])
    return best if errors[best] < e0 - se else default
