"""Closest points on a triangle soup: the core path against the NumPy path and brute force,
ties (duplicates, shared edges, back-to-back sheets) broken alike."""

from pathlib import Path

import manipret
import numpy as np
import pytest
import trimesh
from manipret.transfer.snap import snap_to_surface, snap_to_surface_numpy

FURNITURE = Path(manipret.__file__).parent / "data" / "furniture"


def test_snap_to_surface_matches_brute_force():
    rng = np.random.default_rng(0)
    m = trimesh.load(FURNITURE / "osakaChair/osakaChair.obj", force="mesh")
    tri = np.asarray(m.triangles) * 0.01
    pts = rng.uniform(
        tri.reshape(-1, 3).min(axis=0) - 0.1, tri.reshape(-1, 3).max(axis=0) + 0.1, (200, 3)
    )
    cp, k, d = snap_to_surface(pts, tri)
    brute = np.stack(
        [trimesh.triangles.closest_point(tri, np.repeat(p[None], len(tri), axis=0)) for p in pts]
    )
    bd = np.linalg.norm(brute - pts[:, None], axis=2).min(axis=1)
    # Equally close triangles (within 1 µm) may be preferred by normal: answers agree to 1 µm.
    np.testing.assert_allclose(d, bd, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(cp - pts, axis=1), d, atol=1e-9)
    np.testing.assert_allclose(
        np.linalg.norm(trimesh.triangles.closest_point(tri[k], pts) - pts, axis=1), d, atol=1e-9
    )


def _soup_with_ties() -> np.ndarray:
    """A box whose every face is doubled back to back (reversed winding), plus a coplanar
    sheet on its top triangulated differently: ties at shared edges, duplicates, overlaps."""
    b = trimesh.creation.box((0.6, 0.4, 0.8))
    tri = np.asarray(b.triangles)
    sheet = np.array(
        [
            [[-0.3, 0.2, -0.4], [0.3, 0.2, 0.4], [0.3, 0.2, -0.4]],
            [[-0.3, 0.2, -0.4], [-0.3, 0.2, 0.4], [0.3, 0.2, 0.4]],
        ]
    )
    return np.concatenate([tri, tri[:, ::-1], sheet, sheet[:, ::-1]])


@pytest.mark.parametrize("with_normals", [False, True])
def test_snap_core_matches_numpy_on_ties(with_normals):
    rng = np.random.default_rng(1)
    tri = _soup_with_ties()
    # Points near faces, edges and corners, inside and outside; expected normals random.
    corners = tri.reshape(-1, 3)
    pts = np.concatenate(
        [
            rng.uniform(-0.5, 0.5, (400, 3)),
            corners[rng.integers(0, len(corners), 200)] + rng.normal(scale=0.05, size=(200, 3)),
            rng.uniform(-0.3, 0.3, (200, 3)) * [1, 0, 1] + [0, 0.2, 0],  # on the top
        ]
    )
    want = rng.normal(size=pts.shape) if with_normals else None
    a = snap_to_surface(pts, tri, want, method="core")
    b = snap_to_surface_numpy(pts, tri, want)
    c = snap_to_surface(pts, tri, want, method="numpy")
    np.testing.assert_array_equal(a[1], b[1])
    np.testing.assert_allclose(a[0], b[0], atol=1e-12)
    np.testing.assert_allclose(a[2], b[2], atol=1e-12)
    np.testing.assert_array_equal(c[1], b[1])
    if with_normals:
        # The tie-break is real: the chosen face agrees with the wanted normal at least as well
        # as its back-to-back twin.
        n = np.cross(tri[a[1], 1] - tri[a[1], 0], tri[a[1], 2] - tri[a[1], 0])
        assert np.mean(np.einsum("ij,ij->i", n, want) >= 0) > 0.99


def test_snap_core_matches_numpy_on_real_mesh():
    rng = np.random.default_rng(2)
    desk = manipret.bundled_scene("office").parts[0]
    tri = desk.vertices[desk.faces].astype(np.float64)
    lo, hi = desk.bounds
    pts = rng.uniform(lo - 0.1, hi + 0.1, (500, 3))
    want = rng.normal(size=pts.shape)
    a = snap_to_surface(pts, tri, want, method="core")
    b = snap_to_surface_numpy(pts, tri, want)
    np.testing.assert_array_equal(a[1], b[1])
    np.testing.assert_allclose(a[2], b[2], atol=1e-12)


def test_snap_method_is_checked():
    with pytest.raises(manipret.InputError, match="method"):
        snap_to_surface(np.zeros((1, 3)), _soup_with_ties(), method="gpu")
