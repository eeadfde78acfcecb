"""Training the two learned parts on synthetic data, with the paper's protocol.

* classifier: poses of the 12 interaction types by 10 participants at desks whose height
  rises at equal intervals (chairs, stools, standing, tilted tops); 3136 training, 784
  validation and 2043 test poses as in the paper; C and gamma by 10-fold stratified CV.
  Also evaluated on participants *and* furniture held out of training.
* generator: manipulating poses of the 10 participants at equal-interval desk heights and
  tilts; held-out R², and generated poses on unseen heights and tilts checked for hand contact
  error and penetration.

Everything is seeded. The figures go into a :class:`TrainingReport`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from manipret.classify.classifier import ManipulationClassifier
from manipret.classify.features import FEATURE_NAMES, FeatureParams, manipulation_features
from manipret.refpose.generator import ReferencePoseGenerator, pose_features
from manipret.scene.workplace import Workplace
from manipret.synth.poses import (
    INTERACTION_TYPES,
    Poses,
    participants,
    synthesize_poses,
    synthetic_workplace,
)

__all__ = [
    "PAPER_SPLIT",
    "classifier_workplaces",
    "generator_workplaces",
    "pose_dataset_features",
    "best_single_feature_error",
    "train_classifier",
    "train_generator",
    "TrainingReport",
]

#: The paper's split: training, validation and test poses.
PAPER_SPLIT = (3136, 784, 2043)


def classifier_workplaces() -> list[Workplace]:
    """18 workplaces: 9 desk heights at equal intervals (0.62–1.10 m) × flat and 20° tops;
    chairs below 0.82 m, stools below 0.98 m, standing above; yaw varies."""
    out = []
    for i, h in enumerate(np.linspace(0.62, 1.10, 9)):
        for tilt in (0.0, 20.0):
            seat = "chair" if h < 0.82 else ("stool" if h < 0.98 else "none")
            out.append(
                synthetic_workplace(
                    float(h), tilt, seat, yaw=0.35 * i, offset=(0.3 * i, 0.0, -0.2 * i)
                )
            )
    return out


def generator_workplaces(
    heights: NDArray | None = None, tilts: tuple[float, ...] = (0.0, 15.0, 30.0)
) -> list[Workplace]:
    """Desk heights at equal intervals (default 0.60–1.20 m, 13 of them) × tilts. The user
    sits on a chair at desks below 0.86 m, on a stool (seat 0.27 m below the desk) up to
    1.0 m, and stands at higher ones."""
    heights = np.linspace(0.60, 1.20, 13) if heights is None else heights
    return [synthetic_workplace(float(h), t, _seat_for(float(h))) for h in heights for t in tilts]


def _seat_for(desk_height: float) -> str:
    return "chair" if desk_height < 0.86 else ("stool" if desk_height <= 1.0 else "none")


def pose_dataset_features(poses: Poses, params: FeatureParams | None = None) -> NDArray[np.float32]:
    """Features ``(n, 3)`` of every pose in its own workplace's scene."""
    out = np.zeros((len(poses), 3), dtype=np.float32)
    for wi, wp in enumerate(poses.workplaces):
        for pi, sk in enumerate(poses.skeletons):
            m = (poses.workplace == wi) & (poses.participant == pi)
            if not m.any():
                continue
            assert wp.scene is not None
            _, glob = sk.forward(poses.rotations[m], poses.root_positions[m], with_globals=True)
            out[m] = manipulation_features(
                poses.positions[m], wp.scene, skeleton=sk, rotations=glob, params=params
            )
    return out


def best_single_feature_error(
    x_train: NDArray, y_train: NDArray, x_test: NDArray, y_test: NDArray
) -> dict[str, float]:
    """Test error of the best threshold on each feature alone (fitted on the training set):
    how separable the data is without combining features."""
    out = {}
    for k, name in enumerate(FEATURE_NAMES):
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


@dataclass
class TrainingReport:
    """Figures of a training run (all errors are misclassification rates)."""

    n_train: int = 0
    n_validation: int = 0
    n_test: int = 0
    C: float = 0.0
    gamma: float = 0.0
    cv_error: float = 0.0
    validation_error: float = 0.0
    test_error: float = 0.0
    held_out_error: float = 0.0
    n_held_out: int = 0
    single_feature_test_error: dict[str, float] = field(default_factory=dict)
    generator_r2: float = 0.0
    generator_r2_variance_weighted: float = 0.0
    generator_hand_error_mm: float = 0.0
    generator_penetration_cm: float = 0.0
    per_type_test_error: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return asdict(self)


def train_classifier(
    seed: int = 0,
    per_combination: int = 3,
    report: TrainingReport | None = None,
    progress: bool = False,
) -> tuple[ManipulationClassifier, TrainingReport]:
    """The paper's protocol on synthetic data; see the module docstring."""
    report = report or TrainingReport()
    people = participants(10, seed=seed)
    wps = classifier_workplaces()
    poses = synthesize_poses(list(INTERACTION_TYPES), wps, people, per_combination, seed=seed)
    x = pose_dataset_features(poses)
    y = poses.label
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(poses))
    n_tr, n_va, n_te = PAPER_SPLIT
    if len(order) < n_tr + n_va + n_te:
        raise ValueError(
            f"train_classifier: {len(order)} poses are fewer than the paper's {sum(PAPER_SPLIT)}"
        )
    tr, va, te = order[:n_tr], order[n_tr : n_tr + n_va], order[n_tr + n_va : n_tr + n_va + n_te]
    clf = ManipulationClassifier(seed=seed).fit(x[tr], y[tr])
    report.n_train, report.n_validation, report.n_test = len(tr), len(va), len(te)
    assert clf.best_params_ is not None and clf.cv_error_ is not None
    report.C, report.gamma = float(clf.best_params_["C"]), float(clf.best_params_["gamma"])
    report.cv_error = float(clf.cv_error_)
    report.validation_error = float(np.mean(clf.predict(x[va]) != y[va]))
    pred_te = clf.predict(x[te])
    report.test_error = float(np.mean(pred_te != y[te]))
    report.per_type_test_error = {
        k: float(np.mean(pred_te[poses.kind[te] == k] != y[te][poses.kind[te] == k]))
        for k in INTERACTION_TYPES
    }
    report.single_feature_test_error = best_single_feature_error(x[tr], y[tr], x[te], y[te])

    # Held out: two people (the 3rd and 8th of the 10 heights, 1.61 m and 1.79 m) and the
    # workplaces of two desk heights (0.74 m and 0.98 m, flat and tilted), never seen in training.
    held_p = np.isin(poses.participant, [2, 7])
    held_w = np.isin(poses.workplace, [4, 5, 12, 13])
    train_m = ~held_p & ~held_w
    test_m = held_p & held_w
    clf_h = ManipulationClassifier(seed=seed).fit(x[train_m], y[train_m])
    report.held_out_error = float(np.mean(clf_h.predict(x[test_m]) != y[test_m]))
    report.n_held_out = int(test_m.sum())
    return clf, report


#: Interaction types and variation of the generator's training poses: the paper's
#: participants worked at each desk height; here they type and write, each settling into
#: a posture with a quarter of the classifier data's random spread.
GENERATOR_KINDS = ("typing", "writing")
GENERATOR_VARIATION = 0.25
#: Random restarts of the MLP fit (the best on the training data is kept).
GENERATOR_RESTARTS = 4


def generator_dataset(
    seed: int = 0, per_combination: int = 4, workplaces: list[Workplace] | None = None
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
    )
    xs, ys = [], []
    for wi, wp in enumerate(poses.workplaces):
        for pi, sk in enumerate(poses.skeletons):
            m = (poses.workplace == wi) & (poses.participant == pi)
            pos, glob = sk.forward(poses.rotations[m], poses.root_positions[m], with_globals=True)
            xx, yy = pose_features(sk, pos, glob, wp.edge, wp.forward, wp.normal, wp.floor)
            xs.append(xx)
            ys.append(yy)
    return np.concatenate(xs), np.concatenate(ys), poses


def train_generator(
    seed: int = 0, report: TrainingReport | None = None
) -> tuple[ReferencePoseGenerator, TrainingReport]:
    """Fit the generator; report held-out R², and hand error / penetration of generated poses
    on desk heights and tilts that are not in the training set."""
    report = report or TrainingReport()
    x, y, _ = generator_dataset(seed)
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(x))
    cut = int(0.8 * len(x))
    gen = ReferencePoseGenerator(seed=seed, n_init=GENERATOR_RESTARTS).fit(
        x[order[:cut]], y[order[:cut]]
    )
    from sklearn.metrics import r2_score

    held_x, held_y = x[order[cut:]], y[order[cut:]]
    report.generator_r2 = gen.score(held_x, held_y)
    # The same R² with each output weighted by its variance: the share of the pose variation
    # explained (sit/stand and pelvis height dominate; the uniform mean above weighs every
    # output alike, including small trunk-direction changes that vary from person to person).
    report.generator_r2_variance_weighted = float(
        r2_score(held_y, gen.predict(held_x), multioutput="variance_weighted")
    )
    hand_err, pen = evaluate_generator(gen, seed=seed)
    report.generator_hand_error_mm = hand_err * 1000.0
    report.generator_penetration_cm = pen * 100.0
    # Refit on everything for the shipped model.
    gen = ReferencePoseGenerator(seed=seed, n_init=GENERATOR_RESTARTS).fit(x, y)
    return gen, report


def evaluate_generator(gen: ReferencePoseGenerator, seed: int = 0) -> tuple[float, float]:
    """Worst hand contact error (m) and deepest penetration (m) of generated poses on unseen
    workplaces (desk heights between the training ones, tilts 7.5° and 22.5°)."""
    from manipret.body.points import body_points

    people = participants(10, seed=seed)
    rng = np.random.default_rng(seed + 7)
    worst_hand, worst_pen = 0.0, 0.0
    for h in (0.655, 0.805, 0.955, 1.105):
        for tilt in (7.5, 22.5):
            wp = synthetic_workplace(h, tilt, _seat_for(h))
            assert wp.scene is not None
            for person in people[::3]:
                n = 4
                lat = rng.uniform(0.08, 0.16, n)
                dep = rng.uniform(0.12, 0.26, n)
                hands = {
                    "left_hand": wp.on_plane(lat, dep, 0.04),
                    "right_hand": wp.on_plane(-lat, dep, 0.04),
                }
                rot, root, res = gen.generate(
                    person.skeleton, wp.edge, wp.forward, wp.normal, wp.floor, hands, scene=wp.scene
                )
                worst_hand = max(
                    worst_hand, float(max(res["left_hand"].max(), res["right_hand"].max()))
                )
                pos = person.skeleton.forward(rot, root)
                pts = body_points(person.skeleton, pos)
                sd = wp.scene.closest_points(pts.reshape(-1, 3)).signed_distance
                worst_pen = max(worst_pen, float(max(0.0, -np.min(sd))))
    return worst_hand, worst_pen


def read_labels_csv(path: str | Path, frames: int) -> NDArray[np.bool_]:
    """Per-frame labels from a CSV with a header row and columns ``frame,manipulating[,kind]``
    (``manipulating`` is 1/0 or true/false); every frame of the clip must be listed once."""
    from manipret.errors import InputError

    p = Path(path)
    try:
        lines = p.read_text().splitlines()
    except OSError as e:
        raise InputError(f"{p}: cannot read labels: {e}") from None
    if not lines or [c.strip() for c in lines[0].split(",")][:2] != ["frame", "manipulating"]:
        raise InputError(f"{p}:1: header must start with 'frame,manipulating'")
    out = np.zeros(frames, dtype=bool)
    seen = np.zeros(frames, dtype=bool)
    for i, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        cols = [c.strip() for c in line.split(",")]
        try:
            f = int(cols[0])
        except (ValueError, IndexError):
            raise InputError(
                f"{p}:{i}: field 'frame': not an integer: {cols[0] if cols else ''!r}"
            ) from None
        if not 0 <= f < frames:
            raise InputError(f"{p}:{i}: field 'frame': {f} outside the clip's 0..{frames - 1}")
        v = cols[1].lower() if len(cols) > 1 else ""
        if v not in ("0", "1", "true", "false"):
            raise InputError(f"{p}:{i}: field 'manipulating': expected 0/1/true/false, got {v!r}")
        out[f] = v in ("1", "true")
        seen[f] = True
    if not seen.all():
        raise InputError(
            f"{p}: {int((~seen).sum())} frames have no label (first: {int(np.flatnonzero(~seen)[0])})"
        )
    return out


def train_on_captures(
    manifest: str | Path, seed: int = 0, report: TrainingReport | None = None
) -> tuple[ManipulationClassifier, TrainingReport]:
    """Train the classifier on the user's own captures.

    ``manifest`` is a JSON file ``{"clips": [{"bvh": "a.bvh", "scene": "office.json",
    "labels": "a.labels.csv", "bvh_scale": 0.01}, ...]}`` (paths relative to the manifest;
    ``bvh_scale`` optional). Frames are split at random into the paper's proportions
    (3136 : 784 : 2043) of training, validation and test.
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
        xs.append(manipulation_features(motion, scene))
        ys.append(read_labels_csv(mp.parent / c["labels"], len(motion)))
    x, y = np.concatenate(xs), np.concatenate(ys)
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(x))
    total = sum(PAPER_SPLIT)
    n_tr = int(round(len(x) * PAPER_SPLIT[0] / total))
    n_va = int(round(len(x) * PAPER_SPLIT[1] / total))
    tr, va, te = order[:n_tr], order[n_tr : n_tr + n_va], order[n_tr + n_va :]
    if len(np.unique(y[tr])) < 2 or len(te) == 0:
        raise InputError(
            f"{mp}: the captures need both manipulating and other frames, and enough frames to test"
        )
    clf = ManipulationClassifier(seed=seed).fit(x[tr], y[tr])
    report.n_train, report.n_validation, report.n_test = len(tr), len(va), len(te)
    assert clf.best_params_ is not None and clf.cv_error_ is not None
    report.C, report.gamma = float(clf.best_params_["C"]), float(clf.best_params_["gamma"])
    report.cv_error = float(clf.cv_error_)
    report.validation_error = (
        float(np.mean(clf.predict(x[va]) != y[va])) if len(va) else float("nan")
    )
    report.test_error = float(np.mean(clf.predict(x[te]) != y[te]))
    report.single_feature_test_error = best_single_feature_error(x[tr], y[tr], x[te], y[te])
    return clf, report
