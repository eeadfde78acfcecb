"""Property tests of the array API (hypothesis, fixed seed): any finite input gives a finite
output or an InputError, and the same input gives the same output at 1 and 2 threads."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import manipret
import numpy as np
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from manipret import InputError, Motion, Skeleton
from manipret.classify.features import manipulation_features

SK = Skeleton.default()
J = len(SK)
OFFICE = manipret.bundled_scene("office")
SETTINGS = settings(max_examples=150, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])  # fmt: skip

finite32 = st.floats(allow_nan=False, allow_infinity=False, width=32)
moderate = st.floats(-1024, 1024, allow_nan=False, allow_infinity=False, width=32)


def frames_of(n: int, elements=finite32, last: int = 4):
    return arrays(np.float32, (n, J, last), elements=elements)


def finite_or_input_error(fn, *args, **kw):
    try:
        out = fn(*args, **kw)
    except InputError:
        return None
    for a in out if isinstance(out, tuple) else (out,):
        assert np.isfinite(np.asarray(a, dtype=np.float64)).all(), "finite input, non-finite output"
    return out


@seed(1)
@SETTINGS
@given(
    st.integers(1, 3).flatmap(
        lambda n: st.tuples(frames_of(n), arrays(np.float32, (n, 3), elements=finite32))
    )
)
def test_forward_finite_in_finite_out(data):
    rot, root = data
    finite_or_input_error(SK.forward, rot, root, with_globals=True)


@seed(2)
@SETTINGS
@given(
    st.integers(1, 3).flatmap(
        lambda n: st.tuples(frames_of(n, moderate), arrays(np.float32, (n, 3), elements=moderate))
    )
)
def test_motion_positions_finite_in_finite_out(data):
    rot, root = data
    try:
        m = Motion(SK, rot, root, 30.0)
    except InputError:
        return
    finite_or_input_error(m.positions)


@seed(3)
@SETTINGS
@given(
    st.integers(1, 3).flatmap(
        lambda n: st.tuples(frames_of(n, finite32, 3), frames_of(n, finite32, 4))
    )
)
def test_features_finite_in_finite_out(data):
    pos, rot = data
    finite_or_input_error(manipulation_features, pos, OFFICE, skeleton=SK, rotations=rot)


@seed(4)
@SETTINGS
@given(arrays(np.float32, (5, 3), elements=finite32), arrays(np.float32, (5, 3), elements=finite32))
def test_scene_queries_finite_in_finite_out(points, dirs):
    try:
        cp = OFFICE.closest_points(points)
    except InputError:
        return
    assert np.isfinite(cp.distance).all() and np.isfinite(cp.point).all()
    try:
        hits = OFFICE.raycast(points, dirs)
    except InputError:
        return
    assert np.isfinite(hits.distance[hits.hit]).all()


@seed(5)
@SETTINGS
@given(arrays(np.float64, (4, 3), elements=st.floats(-1e300, 1e300, allow_nan=False)))
def test_models_finite_in_finite_out(x):
    clf = manipret.ManipulationClassifier.default()
    finite_or_input_error(clf.decision_function, x)


# ------------------------------------------------------------------ 1 and 2 threads

THREADS_SCRIPT = r"""
import sys
import numpy as np
import manipret
from manipret import Skeleton
from manipret.classify.features import manipulation_features
from manipret.transfer.descriptors import RelationshipDescriptors

rng = np.random.default_rng(7)
sk = Skeleton.default()
n = 257
rot = rng.normal(size=(n, len(sk), 4))
rot = (rot / np.linalg.norm(rot, axis=-1, keepdims=True)).astype(np.float32)
root = rng.normal(0, 0.05, (n, 3)).astype(np.float32) + np.float32([0, 0.95, -0.5])
pos, glob = sk.forward(rot, root, with_globals=True)
office = manipret.bundled_scene("office")
feats = manipulation_features(pos, office, skeleton=sk, rotations=glob)
pts = rng.uniform(-1.5, 1.5, (4000, 3)).astype(np.float32)
dirs = rng.normal(size=(4000, 3)).astype(np.float32)
cp = office.closest_points(pts)
hits = office.raycast(pts, dirs)
samples = office.sample_points(500, seed=3)
desc = RelationshipDescriptors.encode(pos[:40], samples.positions, samples.frames, None, 1.75)
ik = manipret.solve_ik(sk, {"left_hand": pos[:64, sk.index("LeftHand")] + 0.05}, init=(rot[:64], root[:64]))
np.savez(sys.argv[1], pos=pos, glob=glob, feats=feats, cd=cp.distance, cpt=cp.point,
         hd=hits.distance, desc=desc.weights, ik=ik.rotations)
"""


def test_same_output_at_1_and_2_threads(tmp_path):
    out = {}
    for threads in (1, 2):
        env = {**os.environ, "RAYON_NUM_THREADS": str(threads),
               "PYTHONPATH": str(Path(manipret.__file__).parents[1])}  # fmt: skip
        path = tmp_path / f"t{threads}.npz"
        r = subprocess.run([sys.executable, "-c", THREADS_SCRIPT, str(path)], env=env,
                           capture_output=True, text=True, timeout=600)  # fmt: skip
        assert r.returncode == 0, r.stderr
        out[threads] = dict(np.load(path))
    for k in out[1]:
        assert out[1][k].tobytes() == out[2][k].tobytes(), f"{k} differs between 1 and 2 threads"


@seed(6)
@SETTINGS
@given(
    st.integers(1, 3).flatmap(
        lambda n: st.tuples(
            frames_of(n, moderate),
            arrays(np.float32, (n, 3), elements=st.floats(-1e5, 1e5, width=32)),
        )
    )
)
def test_forward_of_unit_quaternions_is_finite(data):
    rot, root = data
    rot = rot.astype(np.float64)
    rot[np.linalg.norm(rot, axis=-1) < 1e-3] = (0, 0, 0, 1)
    rot = (rot / np.linalg.norm(rot, axis=-1, keepdims=True)).astype(np.float32)
    pos = SK.forward(rot, root)  # never an error here
    assert np.isfinite(pos).all()
