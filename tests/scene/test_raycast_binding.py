"""The ray-casting binding reads the numpy buffers directly: strided inputs give the same
hits as contiguous ones, bad shapes are InputErrors, misses are (inf, -1, -1, NaN)."""

import numpy as np
import pytest
from manipret.errors import InputError
from manipret.report.bench import _cone_rays
from manipret.scene.scene import bundled_scene


@pytest.fixture(scope="module")
def office():
    return bundled_scene("office")


def test_strided_input_gives_the_same_hits(office):
    o, d = _cone_rays(office, 8, seed=3)
    wide_o = np.zeros((len(o), 6), np.float32)
    wide_o[:, ::2] = o
    wide_d = np.asfortranarray(d)
    a = office.core.raycast(o, d, 4.0, threads=1)
    b = office.core.raycast(wide_o[:, ::2], wide_d, 4.0, threads=2)
    assert np.isfinite(a[0]).mean() > 0.5  # the rays hit the desk mostly
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)


def test_misses_and_bad_shapes(office):
    o = np.array([[0.0, 50.0, 0.0], [0.0, 1.0, 0.0]], np.float32)
    d = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0]], np.float32)  # away; zero length
    t, part, tri, pt = office.core.raycast(o, d, np.inf, threads=1)
    assert np.isinf(t).all() and (part == -1).all() and (tri == -1).all()
    assert np.isnan(pt).all() and pt.shape == (2, 3)
    with pytest.raises(InputError, match="origin and .* direction"):
        office.core.raycast(o, d[:1], np.inf, threads=1)
    with pytest.raises(InputError, match=r"expected shape \(n, 3\)"):
        office.core.raycast(o[:, :2].copy(), d[:, :2].copy(), np.inf, threads=1)
    with pytest.raises(InputError, match="max_distance"):
        office.core.raycast(o, d, -1.0, threads=1)
