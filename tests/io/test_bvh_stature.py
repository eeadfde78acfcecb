"""The performer's stature given with a BVH file (``load_bvh(stature=)``, ``retarget
--stature``): a BVH file has no field for it, and the rest-pose estimate of a synthetic 1.75 m
person read back is 1.84 m, which rescales the classifier's features and the body."""

import subprocess
import sys
from pathlib import Path

import manipret
import numpy as np
import pytest
from manipret.classify.features import manipulation_features
from manipret.io.bvh_stream import load_bvh_blocks
from manipret.scene.scene import bundled_scene
from manipret.scene.workplace import workplace_of
from manipret.synth.poses import synthesize_clip

SCENES = Path(manipret.__file__).parent / "data" / "scenes"


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    """(in-memory synthetic clip, its BVH file, the office scene)."""
    office = bundled_scene("office")
    motion, _ = synthesize_clip(["typing"], workplace_of(office), frames=12, fps=30.0, seed=2)
    path = tmp_path_factory.mktemp("stature") / "clip.bvh"
    manipret.save_bvh(motion, path)
    return motion, path, office


def features(motion, scene):
    pos, glob = motion.skeleton.forward(motion.rotations, motion.root_positions, with_globals=True)
    return manipulation_features(pos, scene, skeleton=motion.skeleton, rotations=glob)


def test_a_stated_stature_gives_the_in_memory_features_back(written):
    motion, path, office = written
    assert motion.skeleton.stature == pytest.approx(1.75)
    guessed = manipret.load_bvh(path)
    stated = manipret.load_bvh(path, stature=motion.skeleton.stature)
    assert guessed.skeleton.stature > 1.8  # the estimate: the cause of the difference
    assert stated.skeleton.stature == pytest.approx(1.75)
    want = features(motion, office)
    np.testing.assert_allclose(features(stated, office), want, atol=1e-5)
    assert np.abs(features(guessed, office) - want).max() > 1e-2
    streamed = load_bvh_blocks(path, stature=1.75)
    assert streamed.skeleton.stature == pytest.approx(1.75)
    np.testing.assert_array_equal(streamed.rotations, stated.rotations)


@pytest.mark.parametrize("bad", [0.2, 3.5, float("nan")])
def test_a_stature_out_of_range_is_refused_naming_the_file(written, bad):
    _, path, _ = written
    for load in (manipret.load_bvh, load_bvh_blocks):
        with pytest.raises(manipret.BvhError, match=r"clip\.bvh: stature must be"):
            load(path, stature=bad)


def test_retarget_takes_the_stature_and_refuses_a_wrong_one(written, tmp_path):
    _, path, _ = written
    r = subprocess.run(
        [sys.executable, "-m", "manipret", "retarget", str(path), "--source",
         str(SCENES / "office.json"), "--target", str(SCENES / "drafting.json"),
         "-o", str(tmp_path / "out.bvh"), "--stature", "4", "--quiet"],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert r.returncode == 1 and "clip.bvh: stature must be 0.5-2.8 m, got 4.0" in r.stderr
    assert not (tmp_path / "out.bvh").exists()
