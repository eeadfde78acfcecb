"""The command line: help, exit codes, bad input in one line, outputs written whole."""

import json
import subprocess
import sys
from pathlib import Path

import manipret
import pytest
from manipret.cli import EXIT_GOALS_FAILED, main
from manipret.report.metrics import GOALS

SCENES = Path(manipret.__file__).parent / "data" / "scenes"


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "manipret", *args], capture_output=True, text=True, timeout=600
    )


@pytest.mark.parametrize("cmd", ["demo", "retarget", "eval", "synth", "dataset", "train"])
def test_every_command_has_help(cmd):
    r = cli(cmd, "--help")
    assert r.returncode == 0 and "usage: manipret " + cmd in r.stdout


def test_bad_usage_exits_2():
    assert cli().returncode == 2
    r = cli("retarget", "in.bvh")
    assert r.returncode == 2 and "required" in r.stderr


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    d = tmp_path_factory.mktemp("clip")
    out = d / "clip.bvh"
    assert main(["synth", "--scene", str(SCENES / "office.json"), "--kind", "stretching,typing",
                 "--frames", "30", "--seed", "1", "-o", str(out)]) == 0  # fmt: skip
    return out


def test_synth_writes_a_clip_and_its_labels(clip):
    m = manipret.load_bvh(clip)
    assert len(m) == 30
    rows = clip.with_suffix(".labels.csv").read_text().splitlines()
    assert (
        rows[0] == "frame,manipulating,kind"
        and rows[1].endswith(",0,stretching")
        and rows[-1].endswith(",1,typing")
    )


def test_retarget_end_to_end(clip, tmp_path):
    out = tmp_path / "out.bvh"
    rep = tmp_path / "report.json"
    r = cli("retarget", str(clip), "--source", str(SCENES / "office.json"), "--target", str(SCENES / "drafting.json"),
            "-o", str(out), "--report", str(rep), "--glb", str(tmp_path / "o.glb"), "--render", str(tmp_path / "o.png"), "--quiet")  # fmt: skip
    # Outputs are written whether or not the goals are met; exit 3 says they are not.
    assert r.returncode in (0, EXIT_GOALS_FAILED), r.stderr
    m = manipret.load_bvh(out)
    assert len(m) == 30 and m.skeleton.names == manipret.load_bvh(clip).skeleton.names
    data = json.loads(rep.read_text())
    assert data["passed"] is (r.returncode == 0)
    assert data["failed"] == [k for k, g in data["goals"].items() if g["passed"] is False]
    if data["failed"]:
        assert "goals not met: " + ", ".join(data["failed"]) in r.stderr
    assert len(data["labels"]["per_frame"]) == 30
    for name in ("o.glb", "o.png", "o_not_manipulating.png", "o_timeline.png"):
        assert (tmp_path / name).stat().st_size > 1000


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (
            [
                "retarget",
                "missing.bvh",
                "--source",
                "office",
                "--target",
                "drafting",
                "-o",
                "x.bvh",
            ],
            "missing.bvh",
        ),
        (["synth", "--scene", "bad.json", "--kind", "typing", "-o", "x.bvh"], "bad.json"),
    ],
)  # an unknown --kind or a scene neither file nor bundled name: exit 2, test_cli_safety.py
def test_failed_work_exits_1_with_one_line(tmp_path, args, message):
    (tmp_path / "bad.json").write_text("{not json")
    r = subprocess.run(
        [sys.executable, "-m", "manipret", *args],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=300,
    )
    assert r.returncode == 1
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "error" in lines[0]
    assert not (tmp_path / "x.bvh").exists()


def test_bad_bvh_leaves_no_output(tmp_path):
    bad = tmp_path / "bad.bvh"
    bad.write_text(
        "HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation\n}\nMOTION\nFrames: 2\nFrame Time: 0.03\n0 0 0 0 0 0\n"
    )
    out = tmp_path / "out.bvh"
    code = main(["retarget", str(bad), "--source", str(SCENES / "office.json"), "--target",
                 str(SCENES / "drafting.json"), "-o", str(out), "--quiet"])  # fmt: skip
    assert code == 1 and not out.exists()
    assert [p.name for p in tmp_path.iterdir()] == ["bad.bvh"]


def test_demo_writes_everything(tmp_path):
    out = tmp_path / "demo"
    r = cli("demo", "--out", str(out), "--frames", "40", "--quiet")
    assert r.returncode in (0, EXIT_GOALS_FAILED), r.stderr
    names = {p.name for p in out.iterdir()}
    assert {
        "source.bvh",
        "retargeted.bvh",
        "retargeted.glb",
        "report.json",
        "comparison.png",
        "comparison_timeline.png",
    } <= names
    assert "labels agree" in r.stdout and "goals" in r.stdout
    rep = json.loads((out / "report.json").read_text())
    assert rep["summary"]["bone_length_error"] < 1e-5 and "kept_support_contacts" in rep["goals"]
    assert rep["passed"] is (r.returncode == 0)
    assert ("NOT all met" in r.stdout) is (r.returncode == EXIT_GOALS_FAILED)


def test_goal_status_is_0_when_met_and_3_with_the_failing_goals(capsys):
    from manipret.cli import _goal_status
    from manipret.report.metrics import QualityReport

    sk = manipret.Skeleton.default()
    rest = manipret.Motion(sk, sk.rest_rotations(5), [[0.0, 1.0, 0.0]] * 5, 30.0)
    assert _goal_status(QualityReport.compute(rest, source=rest), "retarget") == 0
    rot = sk.rest_rotations(5)
    rot[:, sk.index("LeftShoulder")] = [0.0, 0.0, 0.0998, 0.995]  # never rotated in the input
    bad = manipret.Motion(sk, rot, rest.root_positions, 30.0)
    assert _goal_status(QualityReport.compute(bad, source=rest), "demo") == EXIT_GOALS_FAILED == 3
    err = capsys.readouterr().err
    assert "manipret demo: outputs written, but goals not met: unrotated_joints (exit" in err


def test_eval_runs_a_case_prints_its_table_and_writes_json(tmp_path):
    out = tmp_path / "eval.json"
    r = cli("eval", "--quick", "--only", "demo", "--jobs", "1", "--out", str(out), "--quiet",
            "--mocap", str(tmp_path))  # fmt: skip
    assert r.returncode in (0, EXIT_GOALS_FAILED), r.stderr
    assert "[1/1] demo" in r.stdout and "cases meeting every goal" in r.stdout
    data = json.loads(out.read_text())
    (case,) = data["cases"]
    assert case["name"] == "demo" and case["frames"] == 60 and set(case["goals"]) == set(GOALS)
    assert (r.returncode == 0) is (data["cases_meeting_every_goal"] == 1)
    bad = cli("eval", "--only", "nonesuch", "--out", str(tmp_path / "x.json"))
    assert bad.returncode == 1 and "nonesuch" in bad.stderr
