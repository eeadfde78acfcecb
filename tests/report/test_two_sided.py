"""Back-to-back twin faces (a thin panel modelled as two faces with the same corners and
opposite normals): the side of a point next to them is the inside test's, whichever twin the
closest-point query meets (`scene.mesh.two_sided_faces`, the metric's trusted sign; the core's
collision term has the same rule, `rust/core/src/motion/collide.rs`)."""

import numpy as np
import pytest
import trimesh
from manipret.report.volume import trusted_signed_distance
from manipret.scene.mesh import two_sided_faces
from manipret.scene.scene import Part, Scene
from testkit import box_mesh


def _doubled(twins_first: bool) -> Scene:
    m = box_mesh([0.0, 0.0, 0.0], [0.6, 0.4, 0.6])
    twins = m.faces[:, ::-1]
    faces = np.vstack([twins, m.faces] if twins_first else [m.faces, twins])
    mesh = trimesh.Trimesh(m.vertices, faces, process=False)
    return Scene([Part("box", "task", mesh)], floor=None)


@pytest.mark.parametrize("twins_first", [True, False])
def test_a_point_inside_a_doubled_box_is_inside_whichever_twin_is_listed_first(twins_first):
    scene = _doubled(twins_first)
    assert not scene.closed_parts()[0]  # every edge has four faces: an open part
    inside = np.array([[0.01, 0.2, 0.3], [0.59, 0.2, 0.3], [0.3, 0.01, 0.3], [0.3, 0.2, 0.59]])
    outside = inside + np.array([[-0.02, 0, 0], [0.02, 0, 0], [0, -0.02, 0], [0, 0, 0.02]])
    sd_in, _ = trusted_signed_distance(scene, inside)
    sd_out, _ = trusted_signed_distance(scene, outside)
    np.testing.assert_allclose(sd_in, -0.01, atol=1e-5)
    np.testing.assert_allclose(sd_out, 0.01, atol=1e-5)


def test_two_sided_faces():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [-0.0, 2, 0]], np.float32)
    faces = np.array([
        [0, 1, 2],  # 0: and its reversed twin 1
        [0, 2, 1],
        [0, 1, 3],  # 2: and a duplicate with the same orientation (3): not two-sided
        [1, 3, 0],
        [0, 2, 4],  # 4: degenerate (collinear corners) and its reverse: no normal, not two-sided
        [0, 4, 2],
        [1, 2, 3],  # 6: a single face
    ])  # fmt: skip
    got = two_sided_faces(v, faces)
    assert got.tolist() == [True, True, False, False, False, False, False]
    # -0.0 and 0.0 are the same position
    v2 = v.copy()
    v2 = np.vstack([v2, [[-0.0, 0.0, 0.0]]]).astype(np.float32)
    assert two_sided_faces(v2, np.array([[0, 1, 2], [5, 2, 1]])).tolist() == [True, True]
