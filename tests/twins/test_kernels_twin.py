"""The reference kernels (:mod:`manipret.twins.kernels`) that have no twin elsewhere — the
RBF SVM and the MLP — against the core on the shipped models, and the seam
(:mod:`manipret.kernels`) that switches between them."""

import manipret
import numpy as np
import pytest
from manipret import _core, kernels
from manipret.classify.classifier import ManipulationClassifier
from manipret.refpose.generator import ReferencePoseGenerator
from manipret.twins import kernels as twin_kernels


def test_svm_twin_matches_the_core():
    clf = ManipulationClassifier.default()
    x = np.random.default_rng(3).normal([0.3, 0.6, 0.1], [0.3, 0.3, 0.1], size=(200, 3))
    core = clf.decision_function(x)
    with kernels.reference():
        twin = clf.decision_function(x)
    assert np.abs(core).max() > 0.1
    # A decision value is a sum over the support vectors of terms up to C = 1000 (the shipped
    # model's) that largely cancel; the core and the twin add them in different orders, so
    # they agree to about 1e-9 of a value of order 1 (measured: 7.9e-10), not to machine
    # precision.
    np.testing.assert_allclose(twin, core, rtol=1e-8, atol=1e-8)


def test_mlp_twin_matches_the_core():
    reg = ReferencePoseGenerator.default().regressor
    x = np.random.default_rng(4).normal(0.0, 1.0, size=(50, reg.n_inputs))
    x = reg._arrays["x_mean"] + x * reg._arrays["x_scale"]
    core = reg.predict(x)
    with kernels.reference():
        twin = reg.predict(x)
    assert twin.shape == core.shape
    np.testing.assert_allclose(twin, core, rtol=1e-9, atol=1e-9)


def test_the_seam_switches_and_restores():
    sk = manipret.Skeleton.default()
    assert kernels.active() is _core and kernels.core_of(sk) is sk._core
    rot, root = sk.rest_rotations(2), np.tile(sk.rest_root, (2, 1))
    with pytest.raises(RuntimeError), kernels.reference():
        assert kernels.active() is twin_kernels and kernels.is_reference()
        assert isinstance(kernels.core_of(sk), twin_kernels.CoreSkeleton)
        np.testing.assert_allclose(sk.forward(rot, root), sk._core.forward(rot, root)[0], atol=1e-6)
        raise RuntimeError("leaves the block")
    assert kernels.active() is _core and not kernels.is_reference()
