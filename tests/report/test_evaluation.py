"""manipret.report.evaluation: the fixed case set, skipped cases say why, a run gives a table."""

import json

import pytest
from manipret.report import eval_tables
from manipret.report import evaluation as ev
from manipret.report.metrics import GOALS
from manipret.synth.poses import INTERACTION_TYPES


def test_the_default_set_covers_every_kind_the_demo_and_the_captures():
    cases = ev.default_cases()
    names = [c.name for c in cases]
    assert len(set(names)) == len(names) and names[0] == "demo"
    kinds = {k for c in cases for k in c.kinds}
    assert kinds == set(INTERACTION_TYPES)
    assert {c.capture for c in cases if c.capture} == set(ev.CAPTURE_SOURCES)
    assert len({c.seed for c in cases if not c.capture}) >= 12
    assert len({c.frames for c in cases if not c.capture}) >= 3
    assert len({c.target for c in cases}) >= 9  # the real furniture pairs and the demo's
    quick = ev.default_cases(quick=True)
    assert len(quick) < len(cases) and quick[0].name == "demo"


def test_missing_captures_and_scenes_are_skipped_with_the_reason(tmp_path):
    cap = ev.Case("c", "office", "drafting", capture="75_17")
    r = ev.run_case(cap, mocap=tmp_path)
    assert r.skipped and "75_17.bvh" in r.skipped and str(tmp_path) in r.skipped
    r = ev.run_case(ev.Case("s", "eval/nowhere", "drafting", kinds=("typing",), frames=4))
    assert r.skipped and "eval/nowhere" in r.skipped
    assert "SKIPPED" in ev.format_case(r, 1, 1)[0]


def test_a_case_runs_and_its_table_and_json_tell_the_goals(tmp_path):
    case = ev.Case("tiny", "office", "drafting", kinds=("typing",), frames=8, seed=1)
    (r,) = ev.evaluate([case], progress=False, echo=None)
    assert r.frames == 8 and not r.skipped and not r.error and set(r.goals) == set(GOALS)
    assert r.failed == [k for k, g in r.goals.items() if g["passed"] is False]
    lines = ev.format_case(r, 1, 1)
    assert lines[0].startswith("[1/1] tiny") and "goals met" in lines[0]
    assert any(ln.strip().startswith(("ok", "FAIL")) for ln in lines[2:])
    summary = ev.format_summary([r])
    assert summary[-1].startswith("cases meeting every goal: ")
    path = tmp_path / "e.json"
    ev.save_results([r], path, seconds=1.0)
    data = json.loads(path.read_text())
    assert data["cases"][0]["name"] == "tiny" and data["seconds"] == 1.0
    assert data["goals"]["bone_lengths"]["measured"] == 1


def test_find_mocap_takes_an_explicit_folder(tmp_path, monkeypatch):
    monkeypatch.delenv("MANIPRET_MOCAP", raising=False)
    assert ev.find_mocap(tmp_path) == tmp_path
    monkeypatch.setenv("MANIPRET_MOCAP", str(tmp_path))
    assert ev.find_mocap() == tmp_path


@pytest.mark.parametrize(("value", "unit", "text"), [(0.0123, "m", "12.3 mm"), (0.25, "m", "25.0 cm"),
                         (0.5, "ratio", "50.0 %"), (2.0, "× source", "×2.00")])  # fmt: skip
def test_figures_are_shown_in_readable_units(value, unit, text):
    assert eval_tables._fmt(value, unit) == text


def test_a_captures_calibration_t_pose_is_not_part_of_the_case(tmp_path):
    """CMU takes open with the calibration T-pose, 0.6-0.7 m from frame 1; as the source's
    largest joint jump it would let the output pop as much. The case starts at frame 1."""
    from manipret.io.bvh import load_bvh
    from manipret.io.bvh_write import save_bvh
    from manipret.scene.scene import bundled_scene
    from manipret.scene.workplace import workplace_of
    from manipret.synth.poses import synthesize_clip

    clip, _ = synthesize_clip(["typing"], workplace_of(bundled_scene("office")), frames=5, seed=0)
    save_bvh(clip, tmp_path / "75_17.bvh", scale=ev.CMU_SCALE)
    whole = load_bvh(tmp_path / "75_17.bvh", scale=ev.CMU_SCALE)
    case = next(c for c in ev.default_cases() if c.capture == "75_17")
    motion, _, _ = ev._load_case(case, tmp_path, None)
    assert len(motion) == len(whole) - 1
    assert abs(motion.positions()[0] - whole.positions()[1]).max() < 1e-6
