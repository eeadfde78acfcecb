"""Training the two learned parts on synthetic data, evaluated the way a reviewer would.

**Data** (:mod:`manipret.synth`): the 12 interaction types by :data:`N_PARTICIPANTS` people of
1.46–1.98 m at :data:`N_PROCEDURAL` procedural workplaces (desk heights at equal intervals,
flat and tilted tops, chairs, stools, standing; seat heights, widths and depths varied) and at
the real CC0 furniture scenes (:func:`real_workplaces`), with the spread within each type of
:data:`manipret.synth.rules.CLASSIFIER_RULES` (the clips' rules, wider within some types),
capture-like rotation noise (:data:`NOISE_DEG`), and every pose that misses its hard targets
by more than 1 cm or enters the furniture dropped (counted).

**View cone**: the half-angles of :data:`CONE_GRID` are compared on the grouped validation
rows (:func:`cone_validation_errors`, :func:`~manipret.classify.protocols.choose_cone`: the
features' default cone stays unless another is better by more than one standard error); the
run says so when it would choose another.

**Classifier protocols** (:func:`classifier_protocols`; SVM, decision tree and k-NN on each,
hyperparameters chosen on the validation rows, never on the test rows):

* ``paper``: a random split of all poses into the paper's 3136 / 784 / 2043 (rows of the same
  person, furniture and batch on both sides: the optimistic figure);
* ``grouped``: no participant, furniture model or batch in both training and test; the
  validation rows have a person or a furniture model (or both) never in training;
* ``grouped_cv``: the grouped split cross-validated (:func:`~manipret.classify.protocols.grouped_folds`,
  :func:`~manipret.classify.protocols.run_folds`): 12 folds of people and furniture groups,
  each fold's hyperparameters on its own validation rows, errors pooled over 1/3 of the
  procedural poses (the grouped split's test set alone is 296 poses: 0.0034 a pose);
* ``type:<kind>`` (leave one type out): trained on the other 11 types (the grouped split's
  training rows), tested on that type's poses by the people not in training (any furniture);
  hyperparameters chosen on the grouped validation rows without that type;
* ``heights``: trained on people of 1.55–1.89 m, tested on the shorter and taller ones;
* ``furniture``: tested on procedural furniture models never seen in training;
* ``real``: trained on procedural furniture only, tested on the real CC0 furniture;
* clips (:func:`~manipret.classify.clips.clip_errors`): the grouped SVM on a motion clip per test
  person and test furniture model, per frame before and after the pipeline's label smoothing.

**Generator** (:func:`train_generator`): typing and writing poses of 10 people at 39
workplaces; R² (uniform, variance-weighted, per output) on a grouped split (held-out people at
held-out workplaces); generated poses at unseen workplaces measured against the task plane
(hand capsule to the surface, from the pose alone) and the furniture (capsule penetration).

Everything is seeded. The figures go into a :class:`TrainingReport`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from manipret.classify.captures import read_labels_csv
from manipret.classify.classifier import ManipulationClassifier
from manipret.classify.clips import clip_errors
from manipret.classify.features import (
    FEATURE_NAMES,
    FEATURE_SETS,
    PAPER_FEATURE_NAMES,
    SHIPPED_FEATURES,
    FeatureParams,
    classifier_features,
)
from manipret.classify.protocols import (
    ProtocolResult,
    best_single_feature_error,
    choose_cone,
    grouped_folds,
    run_folds,
    run_protocol,
)
from manipret.errors import ManipretError
from manipret.refpose.evaluate import evaluate_generator, hand_gap
from manipret.refpose.evaluate import seat_for as _seat_for
from manipret.refpose.generator import GENERATOR_OUTPUTS, ReferencePoseGenerator, pose_features
from manipret.scene.scene import Scene, data_path
from manipret.scene.workplace import Workplace, workplace_of
from manipret.synth.poses import (
    INTERACTION_TYPES,
    Participant,
    Poses,
    participants,
    synthesize_poses,
    synthetic_workplace,
)
from manipret.synth.rules import CLASSIFIER_RULES

__all__ = [
    "PAPER_SPLIT",
    "classifier_workplaces",
    "real_workplaces",
    "generator_workplaces",
    "classifier_dataset",
    "pose_dataset_features",
    "best_single_feature_error",
    "classifier_protocols",
    "train_classifier",
    "train_generator",
    "TrainingReport",
    "read_labels_csv",
    "choose_cone",
    "cone_validation_errors",
    "hand_gap",
    "evaluate_generator",
]

Progress = Callable[[str, int, int], None]

#: The paper's split: training, validation and test poses.
PAPER_SPLIT = (3136, 784, 2043)
N_PARTICIPANTS = 12
PARTICIPANT_HEIGHTS = (1.46, 1.98)
#: Participants outside the training height range of the ``heights`` protocol (indices).
OUT_OF_RANGE = (0, 1, 10, 11)
N_PROCEDURAL = 18
#: Capture-like rotation noise of the classifier data, degrees per axis component.
NOISE_DEG = 0.5
#: Poses made per (participant, workplace, type) before the checks: procedural, real.
PER_COMBINATION = 3
PER_COMBINATION_REAL = 1
#: Grouped split: participant and procedural-workplace indices of validation and test.
GROUP_PEOPLE = {"validation": (3, 8), "test": (1, 5, 10)}
GROUP_FURNITURE = {"validation": (4, 13), "test": (2, 7, 11, 16)}
#: Half-angles (degrees) of the view cone compared on the grouped validation rows
#: (:func:`cone_validation_errors`): the paper models the visual field as rays from the head
#: and gives no angle.
CONE_GRID: tuple[float, ...] = (30.0, 45.0, 60.0, 75.0)
SPLITS = ("train", "validation", "test")


def classifier_workplaces(seed: int = 0) -> list[Workplace]:
    """:data:`N_PROCEDURAL` procedural workplaces: 9 desk heights at equal intervals
    (0.62–1.10 m) × flat and 20° tops; chairs below 0.82 m, stools below 0.98 m, standing
    above; seat drop below the desk 0.22–0.32 m, desk width 1.0–1.6 m and depth 0.6–0.8 m,
    seat distance 0.28–0.40 m (seeded); yaw and position vary."""
    rng = np.random.default_rng([seed, 11])
    out = []
    for i, h in enumerate(np.linspace(0.62, 1.10, 9)):
        for tilt in (0.0, 20.0):
            seat = "chair" if h < 0.82 else ("stool" if h < 0.98 else "none")
            drop, width, depth, dist = (
                rng.uniform(0.22, 0.32), rng.uniform(1.0, 1.6), rng.uniform(0.6, 0.8),
                rng.uniform(0.28, 0.40),
            )  # fmt: skip
            out.append(
                synthetic_workplace(
                    float(h),
                    tilt,
                    seat,
                    seat_height=float(h - drop),
                    width=float(width),
                    depth=float(depth),
                    yaw=0.35 * i,
                    offset=(0.3 * i, 0.0, -0.2 * i),
                    seat_distance=float(dist),
                )  # fmt: skip
            )
    return out


def real_workplaces() -> list[Workplace]:
    """Workplaces of the real CC0 furniture: the bundled office scene and every scene in
    ``manipret/data/scenes/eval/`` (when present) that has a work surface."""
    paths = [data_path("scenes", "office.json")]
    ev = data_path("scenes", "eval")
    if ev.is_dir():  # the source scenes of the real captures are placed for them: not here
        paths += sorted(p for p in ev.glob("*.json") if not p.name.startswith("source_"))
    out = []
    for p in paths:
        scene = Scene.from_file(p)
        try:
            out.append(workplace_of(scene))
        except ManipretError:  # a scene without a task plane (a seat alone) has no workplace
            continue
    return out


def generator_workplaces(
    heights: NDArray | None = None, tilts: tuple[float, ...] = (0.0, 15.0, 30.0)
) -> list[Workplace]:
    """Desk heights at equal intervals (default 0.60–1.20 m, 13 of them) × tilts. The user
    sits on a chair at desks below 0.86 m, on a stool up to 1.0 m (seat 0.22, 0.27 or 0.32 m
    below the desk, in turn), and stands at higher ones."""
    heights = np.linspace(0.60, 1.20, 13) if heights is None else heights
    out = []
    for i, h in enumerate(heights):
        for j, t in enumerate(tilts):
            drop = (0.22, 0.27, 0.32)[(i + j) % 3]
            out.append(synthetic_workplace(float(h), t, _seat_for(float(h)), float(h) - drop))
    return out


def _seat_height(wp: Workplace) -> float:
    return 0.0 if wp.seat is None else float(wp.seat[1] - wp.floor)


def pose_dataset_features(
    poses: Poses, params: FeatureParams | None = None, names: tuple[str, ...] = FEATURE_NAMES
) -> NDArray[np.float32]:
    """Features ``(n, len(names))`` (``names`` one of :data:`FEATURE_SETS`; by default the
    extended set, whose first columns are the paper's three) of every pose in its own
    workplace's scene."""
    out = np.zeros((len(poses), len(names)), dtype=np.float32)
    for wi, wp in enumerate(poses.workplaces):
        for pi, sk in enumerate(poses.skeletons):
            m = (poses.workplace == wi) & (poses.participant == pi)
            if not m.any():
                continue
            assert wp.scene is not None
            _, glob = sk.forward(poses.rotations[m], poses.root_positions[m], with_globals=True)
            out[m] = classifier_features(
                poses.positions[m], wp.scene, skeleton=sk, rotations=glob, params=params,
                names=names,
            )  # fmt: skip
    return out


@dataclass
class TrainingReport:
    """Figures of a training run (errors are misclassification rates, lengths in m unless
    the name says otherwise)."""

    n_poses: int = 0
    n_real_poses: int = 0
    dropped: dict[str, dict[str, int]] = field(default_factory=dict)
    n_train: int = 0
    n_validation: int = 0
    n_test: int = 0
    C: float = 0.0
    gamma: float = 0.0
    cv_error: float | None = None
    cone_validation_error: dict[str, float] = field(default_factory=dict)
    cone_chosen_deg: float = 0.0
    cone_default_deg: float = 0.0
    validation_error: float = 0.0
    test_error: float = 0.0
    single_feature_test_error: dict[str, float] = field(default_factory=dict)
    protocols: list[dict[str, Any]] = field(default_factory=list)
    generator_r2: float = 0.0
    generator_r2_variance_weighted: float = 0.0
    generator_r2_per_output: dict[str, float] = field(default_factory=dict)
    generator_n_train: int = 0
    generator_n_test: int = 0
    generator_dropped: int = 0
    generator_hand_gap_median_mm: float = 0.0
    generator_hand_gap_max_mm: float = 0.0
    generator_penetration_cm: float = 0.0
    per_type_test_error: dict[str, float] = field(default_factory=dict)
    #: The grouped split's SVM on motion clips of its test people at its test furniture,
    #: per frame before and after the pipeline's label smoothing, all frames, steady and
    #: in-between frames, per type (:class:`~manipret.classify.clips.ClipErrors`).
    clip_errors: dict[str, Any] = field(default_factory=dict)
    seconds: float = 0.0

    def to_dict(self) -> dict:
        return asdict(self)


def classifier_dataset(
    seed: int = 0,
    progress: Progress | None = None,
    per_combination: int | None = None,
    jobs: int = 1,
) -> tuple[Poses, NDArray[np.float32], NDArray[np.bool_]]:
    """The classifier's poses, their features ``(n, len(FEATURE_NAMES))`` and whether each was made at real
    furniture ``(n,)`` (see the module docstring); ``jobs`` processes solve the poses (the
    same poses at any count)."""
    people = participants(N_PARTICIPANTS, seed=seed, heights=PARTICIPANT_HEIGHTS)
    proc, real = classifier_workplaces(seed), real_workplaces()
    per = per_combination or PER_COMBINATION
    counts = [per] * len(proc) + [per_combination or PER_COMBINATION_REAL] * len(real)
    poses = synthesize_poses(
        list(INTERACTION_TYPES), proc + real, people, counts, seed=seed, noise_deg=NOISE_DEG,
        table=CLASSIFIER_RULES, jobs=jobs, progress=None if progress is None else (lambda d, t: progress("poses", d, t)),
    )  # fmt: skip
    x = pose_dataset_features(poses)
    return poses, x, poses.workplace >= N_PROCEDURAL


def classifier_protocols(
    poses: Poses, x: NDArray, real: NDArray, seed: int = 0, progress: Progress | None = None
) -> list[ProtocolResult]:
    """Every protocol of the module docstring on one pose set, on the extended features
    ``x (n, len(FEATURE_NAMES))`` (results named as the protocols, ``features`` "extended"),
    then the same protocols on the paper's three alone (its first columns; ``features``
    "paper"), so that what the hands' features add is read on every row."""
    ext = _protocols_of(poses, x, real, seed, progress, 2)
    paper = _protocols_of(
        poses, x[:, feature_columns(PAPER_FEATURE_NAMES)], real, seed, progress, 2, len(ext)
    )
    for r in paper:
        r.features = "paper"
    return ext + paper


def _protocols_of(
    poses: Poses,
    x: NDArray,
    real: NDArray,
    seed: int,
    progress: Progress | None,
    runs: int = 1,
    before: int = 0,
) -> list[ProtocolResult]:
    """The protocols of :func:`classifier_protocols` on one feature matrix; ``progress``
    counts ``runs`` such calls, ``before`` results already done."""
    y, kind, pi, wi = poses.label, poses.kind, poses.participant, poses.workplace
    proc = ~real
    p_va, p_te = np.isin(pi, GROUP_PEOPLE["validation"]), np.isin(pi, GROUP_PEOPLE["test"])
    w_va, w_te = np.isin(wi, GROUP_FURNITURE["validation"]), np.isin(wi, GROUP_FURNITURE["test"])
    p_tr, w_tr = ~p_va & ~p_te, proc & ~w_va & ~w_te
    # Validation: rows whose person or furniture model (or both) is a validation one and
    # neither is a test one: unseen in training in at least one factor (the test rows in both).
    g_va = (p_va | w_va) & (p_va | p_tr) & (w_va | w_tr)
    specs: list[tuple[str, str, NDArray, NDArray, NDArray]] = []
    order = np.random.default_rng(seed).permutation(len(y))
    total = len(y)
    sizes = (
        PAPER_SPLIT
        if total >= sum(PAPER_SPLIT)
        else tuple(int(total * k / sum(PAPER_SPLIT)) for k in PAPER_SPLIT)
    )
    rows = [np.zeros(total, dtype=bool) for _ in range(3)]
    cut = np.cumsum((0,) + sizes)
    for r, a, b in zip(rows, cut[:-1], cut[1:], strict=True):
        r[order[a:b]] = True
    specs.append(
        (
            "paper",
            f"random split {sizes[0]}/{sizes[1]}/{sizes[2]} of all poses",
            rows[0],
            rows[1],
            rows[2],
        )
    )
    grouped = (p_tr & w_tr, g_va, p_te & w_te)
    specs.append(("grouped", "people, furniture models and batches disjoint", *grouped))
    inr = ~np.isin(pi, OUT_OF_RANGE)
    specs.append(("heights", "trained on 1.55-1.89 m, tested on 1.46-1.51 and 1.93-1.98 m",
                  inr & proc & ~w_va, inr & w_va, ~inr & proc))  # fmt: skip
    specs.append(("furniture", "procedural furniture models never seen in training",
                  w_tr, w_va, w_te))  # fmt: skip
    if real.any():
        specs.append(("real", "trained on procedural furniture, tested on real CC0 furniture",
                      proc & ~w_va, w_va, real))  # fmt: skip
    steps = runs * (len(specs) + 1 + len(INTERACTION_TYPES))
    out: list[ProtocolResult] = []

    def done(res: ProtocolResult) -> None:
        out.append(res)
        if progress is not None:
            progress("protocols", before + len(out), steps)

    for name, desc, tr, va, te in specs:
        done(run_protocol(name, desc, x, y, kind, tr, va, te, seed=seed))
        if name == "grouped":
            folds = grouped_folds(poses, real)
            done(run_folds(
                "grouped_cv", f"grouped split, {len(folds)} folds pooled: a third of the "
                "procedural poses, each tested once by a model without its person, furniture "
                "model or batch",
                x, y, kind, folds, seed=seed,
            ))  # fmt: skip
    for t in INTERACTION_TYPES:
        other = kind != t
        done(run_protocol(
            f"type:{t}", f"trained without {t}, tested on it", x, y, kind,
            grouped[0] & other, grouped[1] & other, ~p_tr & ~other, seed=seed,
        ))  # fmt: skip
    return out


def feature_columns(names: tuple[str, ...]) -> list[int]:
    """Columns of :data:`FEATURE_NAMES` (the extended features) that hold ``names``."""
    return [FEATURE_NAMES.index(n) for n in names]


def cone_validation_errors(
    poses: Poses,
    real: NDArray,
    seed: int = 0,
    grid: tuple[float, ...] = CONE_GRID,
    default_x: NDArray | None = None,
) -> dict[float, float]:
    """Grouped-split validation error of the SVM with the view cone of each half-angle of
    ``grid`` (degrees): features computed again with that cone (``default_x``: the default
    features, already computed, for the default cone), C and gamma chosen on the same
    validation rows. Never looks at the test rows."""
    from manipret.classify.protocols import SVM_C_GRID, SVM_GAMMA_GRID

    tr = _mask(poses, GROUP_PEOPLE, GROUP_FURNITURE, real, "train")
    va = _mask(poses, GROUP_PEOPLE, GROUP_FURNITURE, real, "validation")
    y = poses.label
    out = {}
    for angle in grid:
        if default_x is not None and FeatureParams(half_angle_deg=angle) == FeatureParams():
            x = default_x
        else:
            # The shipped columns only: the hands' features do not depend on the cone.
            cone = FeatureParams(half_angle_deg=angle)
            x = pose_dataset_features(poses, cone, FEATURE_SETS[SHIPPED_FEATURES])
        clf = ManipulationClassifier(C_grid=SVM_C_GRID, gamma_grid=SVM_GAMMA_GRID, seed=seed)
        clf.fit(x[tr], y[tr], validation=(x[va], y[va]))
        out[float(angle)] = float(clf.validation_error_ or 0.0)
    return out


def train_classifier(
    seed: int = 0,
    report: TrainingReport | None = None,
    progress: Progress | None = None,
    jobs: int = 1,
) -> tuple[ManipulationClassifier, TrainingReport]:
    """Build the data, compare view cones on the grouped validation rows
    (:func:`cone_validation_errors`, :func:`choose_cone`; the protocols and the shipped model
    use the features' default cone, which inference uses too), run every protocol, score the
    grouped protocol's SVM on motion clips (:func:`clip_errors`), and fit the shipped
    classifier on all poses with the C and gamma the grouped protocol chose on its
    validation rows."""
    report = report or TrainingReport()
    poses, x_all, real = classifier_dataset(seed, progress, jobs=jobs)
    y = poses.label
    report.n_poses, report.n_real_poses, report.dropped = len(poses), int(real.sum()), poses.dropped
    x = x_all[:, feature_columns(FEATURE_SETS[SHIPPED_FEATURES])]
    cones = cone_validation_errors(poses, real, seed, default_x=x)
    report.cone_validation_error = {f"{k:g}": v for k, v in cones.items()}
    report.cone_default_deg = FeatureParams().half_angle_deg
    n_va = int(_mask(poses, GROUP_PEOPLE, GROUP_FURNITURE, real, "validation").sum())
    report.cone_chosen_deg = choose_cone(cones, n_va, report.cone_default_deg)
    results = classifier_protocols(poses, x_all, real, seed, progress)
    report.protocols = [r.to_dict() for r in results]
    paper, grouped = [r for r in results if r.features == SHIPPED_FEATURES][:2]
    report.n_train, report.n_validation, report.n_test = (
        paper.n_train, paper.n_validation, paper.n_test,
    )  # fmt: skip
    report.test_error = paper.errors["svm"]
    report.per_type_test_error = grouped.per_type
    p = grouped.params["svm"]
    report.C, report.gamma = p["C"], p["gamma"]
    g_tr, g_va, g_te = (_mask(poses, GROUP_PEOPLE, GROUP_FURNITURE, real, w) for w in SPLITS)
    report.single_feature_test_error = best_single_feature_error(x[g_tr], y[g_tr], x[g_te], y[g_te])
    clf = ManipulationClassifier(C_grid=(p["C"],), gamma_grid=(p["gamma"],), seed=seed)
    clf.fit(x[g_tr], y[g_tr], validation=(x[g_va], y[g_va]))  # the grouped protocol's SVM
    people = [Participant(f"p{i}", poses.skeletons[i]) for i in GROUP_PEOPLE["test"]]
    wps = [poses.workplaces[i] for i in GROUP_FURNITURE["test"]]
    clips = clip_errors(clf, people, wps, seed=seed, jobs=jobs, progress=progress and (lambda d, t: progress("clips", d, t)))  # fmt: skip
    report.clip_errors = clips.to_dict()
    clf = ManipulationClassifier(C_grid=(p["C"],), gamma_grid=(p["gamma"],), seed=seed)
    clf.fit(x, y, validation=(x[g_va], y[g_va]))
    report.validation_error = float(clf.validation_error_ or 0.0)
    return clf, report


def _mask(
    poses: Poses, people: dict, furniture: dict, real: NDArray, which: str
) -> NDArray[np.bool_]:
    """Rows of the grouped split's ``which`` part (train, validation or test)."""
    pi, wi = poses.participant, poses.workplace
    if which == "train":
        p = ~np.isin(pi, people["validation"] + people["test"])
        w = ~np.isin(wi, furniture["validation"] + furniture["test"]) & ~real
        return np.asarray(p & w, dtype=bool)
    p, w = np.isin(pi, people[which]), np.isin(wi, furniture[which])
    if which == "test":
        return np.asarray(p & w, dtype=bool)
    # Validation: a validation person or furniture model, no test one (see classifier_protocols).
    p_ok = ~np.isin(pi, people["test"])
    w_ok = ~np.isin(wi, furniture["test"]) & ~real
    return np.asarray((p | w) & p_ok & w_ok, dtype=bool)


#: Interaction types and variation of the generator's training poses: the paper's
#: participants worked at each desk height; here they type and write, each settling into
#: a steady posture (no glance away, no hands on their way: not a function of the task plane)
#: with a quarter of the classifier data's random spread.
GENERATOR_KINDS = ("typing", "writing")
GENERATOR_VARIATION = 0.25
#: Random restarts of the MLP fit (the best on the training data is kept).
GENERATOR_RESTARTS = 4
#: Generator grouped split: held-out participants and desk-height indices (all tilts).
GENERATOR_TEST_PEOPLE = (2, 7)
GENERATOR_TEST_HEIGHTS = (1, 5, 9)


def generator_dataset(
    seed: int = 0, per_combination: int = 3, workplaces: list[Workplace] | None = None
) -> tuple[NDArray, NDArray, Poses]:
    """Generator inputs and outputs from manipulating poses of the 10 participants."""
    people = participants(10, seed=seed)
    wps = workplaces if workplaces is not None else generator_workplaces()
    poses = synthesize_poses(
        list(GENERATOR_KINDS),
        wps,
        people,
        per_combination,
        seed=seed + 1,
        variation=GENERATOR_VARIATION,
        transients=False,
    )
    xs, ys = [], []
    order = []
    for wi, wp in enumerate(poses.workplaces):
        for pi, sk in enumerate(poses.skeletons):
            m = (poses.workplace == wi) & (poses.participant == pi)
            if not m.any():
                continue
            pos, glob = sk.forward(poses.rotations[m], poses.root_positions[m], with_globals=True)
            xx, yy = pose_features(
                sk, pos, glob, wp.edge, wp.forward, wp.normal, wp.floor, _seat_height(wp)
            )
            xs.append(xx)
            ys.append(yy)
            order.append(np.flatnonzero(m))
    idx = np.concatenate(order)
    x, y = np.empty((len(poses), xs[0].shape[1])), np.empty((len(poses), ys[0].shape[1]))
    x[idx], y[idx] = np.concatenate(xs), np.concatenate(ys)
    return x, y, poses


def train_generator(
    seed: int = 0, report: TrainingReport | None = None
) -> tuple[ReferencePoseGenerator, TrainingReport]:
    """Fit the generator; report R² on a grouped split (held-out people at held-out
    workplaces), and hand placement / penetration of generated poses at unseen workplaces."""
    from sklearn.metrics import r2_score

    report = report or TrainingReport()
    x, y, poses = generator_dataset(seed)
    n_tilts = 3
    held_w = np.isin(poses.workplace // n_tilts, GENERATOR_TEST_HEIGHTS)
    held_p = np.isin(poses.participant, GENERATOR_TEST_PEOPLE)
    tr, te = ~held_w & ~held_p, held_w & held_p
    gen = ReferencePoseGenerator(seed=seed, n_init=GENERATOR_RESTARTS).fit(x[tr], y[tr])
    pred = gen.predict(x[te])
    report.generator_n_train, report.generator_n_test = int(tr.sum()), int(te.sum())
    report.generator_dropped = poses.n_dropped
    report.generator_r2 = float(r2_score(y[te], pred))
    report.generator_r2_variance_weighted = float(
        r2_score(y[te], pred, multioutput="variance_weighted")
    )
    per = r2_score(y[te], pred, multioutput="raw_values")
    report.generator_r2_per_output = {
        k: float(v) for k, v in zip(GENERATOR_OUTPUTS, per, strict=True)
    }
    gap_med, gap_max, pen = evaluate_generator(gen, seed=seed)
    report.generator_hand_gap_median_mm = gap_med * 1000.0
    report.generator_hand_gap_max_mm = gap_max * 1000.0
    report.generator_penetration_cm = pen * 100.0
    # Refit on everything for the shipped model.
    gen = ReferencePoseGenerator(seed=seed, n_init=GENERATOR_RESTARTS).fit(x, y)
    return gen, report


def train_on_captures(
    manifest: str | Path, seed: int = 0, report: TrainingReport | None = None
) -> tuple[ManipulationClassifier, TrainingReport]:
    """Train the classifier on the user's own captures.

    ``manifest`` is a JSON file ``{"clips": [{"bvh": "a.bvh", "scene": "office.json",
    "labels": "a.labels.csv", "bvh_scale": 0.01}, ...]}`` (paths relative to the manifest;
    ``bvh_scale`` optional). Whole clips go to training, validation or test (seeded, about
    the paper's proportions 3136 : 784 : 2043 of the clips; at least one clip each for
    training and test), never frames of one clip to both; C and gamma are chosen on the
    validation clips (by CV on the training clips when there are none).
    """
    import json

    from manipret.errors import InputError
    from manipret.io.bvh import load_bvh
    from manipret.scene.scene import Scene

    report = report or TrainingReport()
    mp = Path(manifest)
    try:
        spec = json.loads(mp.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise InputError(f"{mp}: cannot read the manifest: {e}") from None
    clips = spec.get("clips") if isinstance(spec, dict) else None
    if not isinstance(clips, list) or not clips:
        raise InputError(f"{mp}: field 'clips': a non-empty list of clips is required")
    xs, ys = [], []
    for k, c in enumerate(clips):
        for key in ("bvh", "scene", "labels"):
            if not isinstance(c, dict) or not isinstance(c.get(key), str):
                raise InputError(f"{mp}: clips[{k}]: field {key!r} (a path) is required")
        motion = load_bvh(mp.parent / c["bvh"], scale=c.get("bvh_scale"))
        scene = Scene.from_file(mp.parent / c["scene"])
        xs.append(classifier_features(motion, scene, names=FEATURE_SETS[SHIPPED_FEATURES]))
        ys.append(read_labels_csv(mp.parent / c["labels"], len(motion)))
    x, y = np.concatenate(xs), np.concatenate(ys)
    clip = np.concatenate([np.full(len(v), k) for k, v in enumerate(ys)])
    n_clips = len(clips)
    if n_clips < 2:
        raise InputError(f"{mp}: at least 2 clips are needed (whole clips go to training or test)")
    order = np.random.default_rng(seed).permutation(n_clips)
    total = sum(PAPER_SPLIT)
    n_te = max(1, int(round(n_clips * PAPER_SPLIT[2] / total)))
    n_va = int(round(n_clips * PAPER_SPLIT[1] / total)) if n_clips - n_te >= 2 else 0
    n_va = min(n_va, n_clips - n_te - 1)
    te_c, va_c, tr_c = order[:n_te], order[n_te : n_te + n_va], order[n_te + n_va :]
    tr, va, te = np.isin(clip, tr_c), np.isin(clip, va_c), np.isin(clip, te_c)
    if len(np.unique(y[tr])) < 2:
        raise InputError(f"{mp}: the training clips need both manipulating and other frames")
    clf = ManipulationClassifier(seed=seed)
    if va.any():
        clf.fit(x[tr], y[tr], validation=(x[va], y[va]))
    else:
        clf.fit(x[tr], y[tr])
    report.n_train, report.n_validation, report.n_test = int(tr.sum()), int(va.sum()), int(te.sum())
    assert clf.best_params_ is not None
    report.C, report.gamma = float(clf.best_params_["C"]), float(clf.best_params_["gamma"])
    report.cv_error = clf.cv_error_
    report.validation_error = (
        float(np.mean(clf.predict(x[va]) != y[va])) if va.any() else float("nan")
    )
    report.test_error = float(np.mean(clf.predict(x[te]) != y[te]))
    report.single_feature_test_error = best_single_feature_error(x[tr], y[tr], x[te], y[te])
    return clf, report
