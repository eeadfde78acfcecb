"""Training on synthetic data and on the user's own captures (small runs)."""

import manipret
import numpy as np
import pytest
from manipret.classify.features import FEATURE_SETS, SHIPPED_FEATURES
from manipret.cli import main
from manipret.constants import SEATED_PELVIS_HEIGHT
from manipret.refpose.generator import GENERATOR_INPUTS, GENERATOR_OUTPUTS, ReferencePoseGenerator
from manipret.synth.poses import (
    INTERACTION_TYPES,
    participants,
    synthesize_poses,
    synthetic_workplace,
)
from manipret.training import (
    best_single_feature_error,
    generator_dataset,
    pose_dataset_features,
    read_labels_csv,
)


def test_small_classifier_run_separates_the_classes(tmp_path):
    wps = [synthetic_workplace(0.7, 0.0, "chair"), synthetic_workplace(0.9, 20.0, "stool")]
    poses = synthesize_poses(list(INTERACTION_TYPES), wps, participants(4, seed=1), 6, seed=3)
    x = pose_dataset_features(poses)
    rng = np.random.default_rng(0)
    order = rng.permutation(len(x))
    tr, te = order[: len(x) * 3 // 4], order[len(x) * 3 // 4 :]
    clf = manipret.ManipulationClassifier(
        seed=0, n_splits=3, C_grid=(1.0, 10.0), gamma_grid=(0.3, 1.0)
    ).fit(x[tr], poses.label[tr])
    err = np.mean(clf.predict(x[te]) != poses.label[te])
    single = best_single_feature_error(x[tr], poses.label[tr], x[te], poses.label[te])
    assert err < 0.1
    assert min(single.values()) > err  # the three features together beat any one alone
    clf.save(tmp_path / "c.json")
    back = manipret.ManipulationClassifier.load(tmp_path / "c.json")
    np.testing.assert_array_equal(back.predict(x[te]), clf.predict(x[te]))


def test_generator_learns_and_generates_hands_on_the_plane(tmp_path):
    x, y, _ = generator_dataset(seed=0, per_combination=1)
    assert x.shape[1] == len(GENERATOR_INPUTS) and y.shape[1] == len(GENERATOR_OUTPUTS)
    gen = ReferencePoseGenerator(seed=0).fit(x, y)
    assert gen.score(x, y) > 0.6
    wp = synthetic_workplace(0.83, 12.0, "chair")  # a height and tilt not in the training set
    sk = participants(10)[4].skeleton
    hands = {"left_hand": wp.on_plane(np.array([0.12]), np.array([0.2]), 0.04),
             "right_hand": wp.on_plane(np.array([-0.12]), np.array([0.2]), 0.04)}  # fmt: skip
    rot, root, res = gen.generate(
        sk, wp.edge, wp.forward, wp.normal, wp.floor, hands, scene=wp.scene
    )
    assert max(res["left_hand"].max(), res["right_hand"].max()) <= 0.005
    gen.save(tmp_path / "g.json")
    np.testing.assert_allclose(
        ReferencePoseGenerator.load(tmp_path / "g.json").predict(x[:5]),
        gen.predict(x[:5]),
        atol=1e-9,
    )


def test_generator_file_with_another_output_layout_is_refused(tmp_path):
    from manipret.refpose.regressor import ReferencePoseRegressor

    rng = np.random.default_rng(0)
    x, y = rng.normal(size=(40, 5)), rng.normal(size=(40, 11))  # the old 11-output layout
    ReferencePoseRegressor(seed=0, max_iter=20).fit(x, y, input_names=GENERATOR_INPUTS).save(
        tmp_path / "old.json"
    )
    with pytest.raises(manipret.ModelError, match="retrain"):
        ReferencePoseGenerator.load(tmp_path / "old.json")


def test_generator_outputs_are_the_chest_and_head_directions():
    x, y, poses = generator_dataset(seed=0, per_combination=1)
    assert GENERATOR_OUTPUTS[-2:] == ("chest_forward", "head_forward")
    # Forward components of unit vectors, varying with the workplace.
    assert np.all(np.abs(y[:, -2:]) < 1.0) and np.all(y[:, -2:].std(axis=0) > 0.01)


def test_labels_csv_errors_name_the_line(tmp_path):
    p = tmp_path / "l.csv"
    p.write_text("frame,manipulating\n0,1\n1,maybe\n")
    with pytest.raises(manipret.InputError, match=r"l.csv:3: field 'manipulating'"):
        read_labels_csv(p, 2)
    p.write_text("frame,manipulating\n0,1\n")
    with pytest.raises(manipret.InputError, match="1 frames have no label"):
        read_labels_csv(p, 2)


def test_train_on_own_captures(tmp_path):
    scene = manipret.data_path("scenes", "office.json")
    clips = []
    for i, kinds in enumerate(["typing,leaning_back", "phone_call,writing", "stretching,reading"]):
        out = tmp_path / f"c{i}.bvh"
        assert (
            main(
                [
                    "synth",
                    "--scene",
                    str(scene),
                    "--kind",
                    kinds,
                    "--frames",
                    "40",
                    "--seed",
                    str(i),
                    "-o",
                    str(out),
                ]
            )
            == 0
        )
        clips.append(
            {"bvh": out.name, "scene": str(scene), "labels": out.with_suffix(".labels.csv").name}
        )
    import json

    (tmp_path / "m.json").write_text(json.dumps({"clips": clips}))
    assert (
        main(["train", "--data", str(tmp_path / "m.json"), "--out", str(tmp_path / "models")]) == 0
    )
    clf = manipret.ManipulationClassifier.load(tmp_path / "models" / "classifier.json")
    assert clf.best_params_ is not None
    import json as _json

    rep = _json.loads((tmp_path / "models" / "training_report.json").read_text())
    # Whole clips of 40 frames go to training or test, never frames of one clip to both.
    assert rep["n_test"] % 40 == 0 and rep["n_train"] % 40 == 0 and rep["n_test"] > 0


@pytest.mark.parametrize(
    "height, tilt, person",
    [(0.955, 22.5, 6), (0.955, 7.5, 3), (0.655, 7.5, 3), (1.105, 7.5, 0), (0.805, 22.5, 9)],
)
def test_default_generator_keeps_the_seat_and_stays_out_of_the_furniture(height, tilt, person):
    """Shipped model, unseen heights and tilts: hands on their points, a seated pelvis on the
    seat (the IK may not drag it toward the hands), no bone deeper than 1 cm in the furniture.
    These cases once put a thigh 2.5 cm into a stool and a forearm 1.3 cm into a desk."""
    from manipret.body.points import body_points
    from manipret.training import _seat_for

    wp = synthetic_workplace(height, tilt, _seat_for(height))
    sk = participants(10, seed=0)[person].skeleton
    rng = np.random.default_rng(3)
    lat, dep = rng.uniform(0.08, 0.16, 4), rng.uniform(0.12, 0.26, 4)
    hands = {"left_hand": wp.on_plane(lat, dep, 0.04), "right_hand": wp.on_plane(-lat, dep, 0.04)}
    rot, root, res = ReferencePoseGenerator.default().generate(
        sk, wp.edge, wp.forward, wp.normal, wp.floor, hands, scene=wp.scene
    )
    assert max(res["left_hand"].max(), res["right_hand"].max()) <= 0.005
    pos = sk.forward(rot, root)
    if wp.seat is not None:
        seat_top = wp.seat[1] + SEATED_PELVIS_HEIGHT * sk.height / 1.75
        np.testing.assert_allclose(pos[:, sk.role("pelvis"), 1], seat_top, atol=0.01)
    sd = wp.scene.closest_points(body_points(sk, pos).reshape(-1, 3)).signed_distance
    assert -sd.min() <= 0.01


def test_protocols_keep_groups_apart_and_report_baselines():
    from types import SimpleNamespace

    from manipret.training import GROUP_FURNITURE, GROUP_PEOPLE, N_PROCEDURAL, classifier_protocols

    rng = np.random.default_rng(0)
    n = 2400
    kinds = list(INTERACTION_TYPES)
    kind = np.array([kinds[i] for i in rng.integers(0, 12, n)])
    label = np.array([INTERACTION_TYPES[k] for k in kind])
    poses = SimpleNamespace(
        kind=kind, label=label, participant=rng.integers(0, 12, n),
        workplace=rng.integers(0, N_PROCEDURAL + 2, n),
    )  # fmt: skip
    x = rng.normal(size=(n, 9))  # the extended features' columns
    x[:, 0] += 3.0 * label  # one informative feature, among the paper's three
    real = poses.workplace >= N_PROCEDURAL
    results = classifier_protocols(poses, x, real)
    res = {r.name: r for r in results if r.features == "extended"}
    paper = {r.name: r for r in results if r.features == "paper"}
    assert len(res) == len(paper) == len(results) // 2 and set(res) == set(paper)
    assert all(r.errors["svm"] < 0.2 for r in paper.values())
    assert {"paper", "grouped", "grouped_cv", "heights", "furniture", "real"} <= set(res)
    assert {f"type:{k}" for k in kinds} <= set(res)
    for r in res.values():
        assert set(r.errors) == {"svm", "tree", "knn"} == set(r.validation_errors)
        assert r.errors["svm"] < 0.2  # the informative feature is found
    g = res["grouped"]
    test_people = set(GROUP_PEOPLE["test"])
    assert g.n_test == int(
        (np.isin(poses.participant, list(test_people))
         & np.isin(poses.workplace, list(GROUP_FURNITURE["test"]))).sum()
    )  # fmt: skip
    # Validation rows: a validation person or furniture model, never a test one, never a
    # training row (whose person and furniture are both training ones).
    from manipret.training import _mask

    va = _mask(poses, GROUP_PEOPLE, GROUP_FURNITURE, real, "validation")
    tr = _mask(poses, GROUP_PEOPLE, GROUP_FURNITURE, real, "train")
    assert g.n_validation == int(va.sum()) and not (va & tr).any()
    assert not np.isin(poses.participant[va], GROUP_PEOPLE["test"]).any()
    assert not np.isin(poses.workplace[va], GROUP_FURNITURE["test"]).any() and not real[va].any()
    assert (np.isin(poses.participant[va], GROUP_PEOPLE["validation"])
            | np.isin(poses.workplace[va], GROUP_FURNITURE["validation"])).all()  # fmt: skip
    # The paper protocol has the paper's proportions when there are fewer poses.
    p = res["paper"]
    assert abs(p.n_train / p.n_test - 3136 / 2043) < 0.01


def test_grouped_folds_keep_people_furniture_apart_and_test_each_row_once():
    from types import SimpleNamespace

    from manipret.classify.protocols import N_FOLDS, grouped_folds
    from manipret.training import N_PROCEDURAL

    rng = np.random.default_rng(3)
    n = 3000
    pi, wi = rng.integers(0, 12, n), rng.integers(0, N_PROCEDURAL + 3, n)
    real = wi >= N_PROCEDURAL
    folds = grouped_folds(SimpleNamespace(participant=pi, workplace=wi), real)
    assert len(folds) == 2 * N_FOLDS
    seen = np.zeros(n, dtype=int)
    for tr, va, te in folds:
        seen += te
        assert te.any() and tr.any() and va.any() and not (tr & (va | te)).any()
        assert not real[tr | va | te].any()
        # No person and no furniture model of the test rows in training or validation.
        for g in (pi, wi):
            assert not np.isin(g[tr | va], g[te]).any()
        # Each validation row has a person or a furniture model never in training.
        new_p, new_w = ~np.isin(pi[va], pi[tr]), ~np.isin(wi[va], wi[tr])
        assert (new_p | new_w).all()
    assert seen.max() == 1
    # A third of the procedural rows are tested, every person and furniture model among them.
    tested = seen == 1
    assert abs(tested.sum() / (~real).sum() - 1 / 3) < 0.03
    assert set(pi[tested]) == set(range(12)) and set(wi[tested]) == set(range(N_PROCEDURAL))


def test_run_folds_pools_the_test_rows_of_every_fold():
    from manipret.classify.protocols import run_folds, run_protocol

    rng = np.random.default_rng(4)
    n = 600
    x = rng.normal(size=(n, 3))
    y = x[:, 0] + 0.8 * rng.normal(size=n) > 0
    kind = np.where(y, "typing", "looking_away")
    part = np.arange(n) % 6
    folds = [(part >= 4, part == 2 + k, part == k) for k in (0, 1)]
    pooled = run_folds("cv", "", x, y, kind, folds)
    each = [run_protocol("f", "", x, y, kind, *f) for f in folds]
    assert pooled.n_test == sum(r.n_test for r in each)
    for m in ("svm", "tree", "knn"):
        wrong = sum(r.errors[m] * r.n_test for r in each)
        assert pooled.errors[m] == pytest.approx(wrong / pooled.n_test)
    with pytest.raises(manipret.InputError, match="two folds"):
        run_folds("cv", "", x, y, kind, [folds[0], folds[0]])


def test_run_protocol_refuses_overlapping_rows():
    from manipret.classify.protocols import run_protocol

    x = np.random.default_rng(0).normal(size=(40, 3))
    y = np.arange(40) % 2 == 0
    m = np.ones(40, dtype=bool)
    with pytest.raises(manipret.InputError, match="overlap"):
        run_protocol("p", "", x, y, np.array(["a"] * 40), m, ~m, m)


def test_classifier_chooses_on_validation_rows():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(300, 3))
    y = x[:, 0] + 0.3 * rng.normal(size=300) > 0
    clf = manipret.ManipulationClassifier(C_grid=(0.1, 10.0), gamma_grid=(0.1, 1.0)).fit(
        x[:200], y[:200], validation=(x[200:], y[200:])
    )
    errs = {}
    from sklearn.preprocessing import StandardScaler
    from sklearn.svm import SVC

    sc = StandardScaler().fit(x[:200])
    for c in (0.1, 10.0):
        for g in (0.1, 1.0):
            m = SVC(C=c, gamma=g).fit(sc.transform(x[:200]), y[:200])
            errs[(c, g)] = np.mean(m.predict(sc.transform(x[200:])) != y[200:])
    assert clf.validation_error_ == pytest.approx(min(errs.values()))
    assert clf.cv_error_ is None


def test_cone_choice_moves_only_beyond_one_standard_error():
    from manipret.training import choose_cone

    # 0.05 on 1000 rows: one standard error is 0.0069.
    assert choose_cone({30.0: 0.07, 45.0: 0.05, 60.0: 0.046}, 1000, 45.0) == 45.0
    assert choose_cone({30.0: 0.07, 45.0: 0.05, 60.0: 0.04}, 1000, 45.0) == 60.0
    assert choose_cone({30.0: 0.07, 45.0: 0.05, 60.0: 0.06}, 1000, 45.0) == 45.0


def test_shipped_training_report_has_every_protocol_and_the_clip_split():
    """The shipped training_report.json is the run that built the shipped classifier: every
    protocol :func:`classifier_protocols` runs (the README's table, grouped_cv among them),
    the clip errors split into steady and in-between frames, and the shipped model's C and
    gamma."""
    import json

    from manipret.classify.classifier import ManipulationClassifier
    from manipret.scene.scene import data_path

    rep = json.loads(data_path("models", "training_report.json").read_text())
    names = [p["name"] for p in rep["protocols"]]
    rows = ["paper", "grouped", "grouped_cv", "heights", "furniture", "real"]
    rows += [f"type:{k}" for k in INTERACTION_TYPES]
    # Every protocol on the extended features, then on the paper's three alone.
    assert names == rows + rows
    assert [p["features"] for p in rep["protocols"]] == ["extended"] * 18 + ["paper"] * 18
    cv = rep["protocols"][2]
    assert cv["n_test"] > rep["protocols"][1]["n_test"] and set(cv["errors"]) == {
        "svm",
        "tree",
        "knn",
    }
    c = rep["clip_errors"]
    assert c["n_steady"] + c["n_between"] == c["n_frames"] > 0
    assert set(c["steady"]) == set(c["between"]) == {"raw", "smoothed"}
    assert set(c["per_type"]) <= set(INTERACTION_TYPES) and len(c["per_type"]) >= 6
    clf = ManipulationClassifier.default()
    assert clf.best_params_ == {"C": rep["C"], "gamma": rep["gamma"]}
    # The headline figures and the shipped model are the shipped set's (the paper's three),
    # not the extended rows that come first in the report.
    assert clf.feature_names == FEATURE_SETS[SHIPPED_FEATURES]
    shipped = [p for p in rep["protocols"] if p["features"] == SHIPPED_FEATURES]
    assert rep["test_error"] == shipped[0]["errors"]["svm"]
    assert {"C": rep["C"], "gamma": rep["gamma"]} == shipped[1]["params"]["svm"]
    assert rep["per_type_test_error"] == shipped[1]["per_type"]


def test_train_prints_the_grouped_cv_row_and_the_clip_split(capsys):
    """What ``manipret train`` prints from its report: every protocol row (grouped_cv among
    them) and the clip errors of steady and in-between frames, per type."""
    import json

    from manipret.cli import _print_clip_split, _print_protocols
    from manipret.scene.scene import data_path

    rep = json.loads(data_path("models", "training_report.json").read_text())
    _print_protocols(rep["protocols"])
    _print_clip_split(rep["clip_errors"])
    out = capsys.readouterr().out.splitlines()
    cv = [ln for ln in out if ln.split()[:1] == ["grouped_cv"]]
    assert [ln.split()[1] for ln in cv] == ["extended", "paper"]
    assert f"{rep['protocols'][2]['errors']['svm']:.4f}" in cv[0]
    assert f"{rep['protocols'][20]['errors']['svm']:.4f}" in cv[1]
    c = rep["clip_errors"]
    assert any(ln.strip().startswith(f"steady frames ({c['n_steady']})") for ln in out)
    assert sum(ln.split()[0] in c["per_type"] for ln in out if ln.strip()) == len(c["per_type"])
