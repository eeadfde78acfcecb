"""Scene queries: ray casting and closest points against the NumPy twin and trimesh,
watertightness on shared edges and vertices, signed distance, determinism."""

from __future__ import annotations

import math
import os
import subprocess
import sys

import manipret as mp
import numpy as np
import pytest
import trimesh
from manipret import twins
from manipret.scene.scene import Part, Scene


@pytest.fixture(scope="module")
def office() -> Scene:
    return mp.bundled_scene("office")


@pytest.fixture(scope="module")
def drafting() -> Scene:
    return mp.bundled_scene("drafting")


def _rays_at(scene: Scene, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Rays from a shell around the furniture toward random points of its bounding box."""
    rng = np.random.default_rng(seed)
    lo, hi = scene.bounds
    centre, radius = (lo + hi) / 2, float(np.linalg.norm(hi - lo))
    o = centre + rng.normal(size=(n, 3)) * radius
    d = rng.uniform(lo, hi, (n, 3)) - o
    return o.astype(np.float32), d.astype(np.float32)


def _assert_same_hits(core: mp.RayHits, ref: mp.RayHits, scene: Scene, tol: float = 2e-5) -> None:
    np.testing.assert_array_equal(core.hit, ref.hit)
    h = core.hit
    np.testing.assert_allclose(core.distance[h], ref.distance[h], atol=tol)
    np.testing.assert_allclose(core.point[h], ref.point[h], atol=tol)
    # A different part or triangle is allowed only for an exact tie (coplanar duplicates,
    # shared edges): then the twin's triangle is at the same distance along the ray.
    diff = h & ((core.part != ref.part) | (core.triangle != ref.triangle))
    assert diff.mean() < 0.03
    assert np.all(np.abs(core.distance[diff] - ref.distance[diff]) < tol)


# -- parity -----------------------------------------------------------------------------------


@pytest.mark.parametrize(("name", "n"), [("office", 800), ("drafting", 3000)])
def test_raycast_matches_twin(name, n):
    scene = mp.bundled_scene(name)
    o, d = _rays_at(scene, n, seed=1)
    core = scene.raycast(o, d)
    ref = twins.raycast(scene, o, d)
    assert 0.3 < core.hit.mean() < 0.99
    _assert_same_hits(core, ref, scene)
    # Hits lie on their triangle's plane and along the ray.
    h = core.hit
    dn = d[h] / np.linalg.norm(d[h], axis=1, keepdims=True)
    np.testing.assert_allclose(o[h] + core.distance[h, None] * dn, core.point[h], atol=5e-5)


def test_raycast_max_distance_matches_twin(drafting):
    o, d = _rays_at(drafting, 2000, seed=2)
    core = drafting.raycast(o, d, max_distance=1.5)
    ref = twins.raycast(drafting, o, d, max_distance=1.5)
    _assert_same_hits(core, ref, drafting)
    assert core.hit.any() and np.all(core.distance[core.hit] <= 1.5)
    full = drafting.raycast(o, d)
    np.testing.assert_array_equal(core.hit, full.hit & (full.distance <= 1.5))


@pytest.mark.parametrize("part", ["desk", "chair"])
def test_raycast_matches_trimesh_on_real_meshes(office, part):
    p = office.parts[office.part_index(part)]
    one = Scene([p], floor=None)
    o, d = _rays_at(one, 1000, seed=3)
    core = one.raycast(o, d)
    tm = p.to_trimesh()
    dn = (d / np.linalg.norm(d, axis=1, keepdims=True)).astype(np.float64)
    inter = trimesh.ray.ray_triangle.RayMeshIntersector(tm)
    tri, ray, loc = inter.intersects_id(
        o.astype(np.float64), dn, multiple_hits=False, return_locations=True
    )
    hit = np.zeros(len(o), bool)
    hit[ray] = True
    dist = np.full(len(o), np.inf)
    dist[ray] = np.linalg.norm(loc - o[ray], axis=1)
    assert 0.3 < hit.mean() < 0.95
    np.testing.assert_array_equal(core.hit, hit)
    np.testing.assert_allclose(core.distance[hit], dist[hit], atol=5e-5)


def test_closest_points_match_twin(office, drafting):
    rng = np.random.default_rng(4)
    for scene, n in ((office, 300), (drafting, 1500)):
        lo, hi = scene.bounds
        p = rng.uniform(lo - 0.2, hi + 0.2, (n, 3)).astype(np.float32)
        core = scene.closest_points(p)
        ref = twins.closest_points(scene, p)
        np.testing.assert_allclose(core.distance, ref.distance, atol=2e-6)
        np.testing.assert_allclose(core.point, ref.point, atol=2e-5)
        np.testing.assert_allclose(np.linalg.norm(core.point - p, axis=1), core.distance, atol=2e-6)
        same = (core.part == ref.part) & (core.triangle == ref.triangle)
        assert same.mean() > 0.9
        np.testing.assert_allclose(core.normal[same], ref.normal[same], atol=1e-5)
        np.testing.assert_allclose(np.linalg.norm(core.normal, axis=1), 1, atol=1e-5)
        clear = core.distance > 1e-4
        np.testing.assert_array_equal(
            np.sign(core.signed_distance[clear]), np.sign(ref.signed_distance[clear])
        )


def test_closest_distance_matches_trimesh(office):
    chair = office.parts[office.part_index("chair")]
    rng = np.random.default_rng(5)
    lo, hi = chair.bounds
    p = rng.uniform(lo - 0.1, hi + 0.1, (300, 3))
    _, dist, _ = trimesh.proximity.closest_point(chair.to_trimesh(), p)
    core = Scene([chair], floor=None).closest_points(p)
    np.testing.assert_allclose(core.distance, dist, atol=2e-6)


# -- watertightness ---------------------------------------------------------------------------


def _rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.diag(r))


def _weld(part: Part) -> trimesh.Trimesh:
    """The part with vertices welded by exact (float32) position only: its adjacency is that
    of the geometry the core sees, no tolerance hides a real crack."""
    uniq, inv = np.unique(part.vertices, axis=0, return_inverse=True)
    return trimesh.Trimesh(uniq.astype(np.float64), inv.reshape(-1)[part.faces], process=False)


def _edge_targets(tm: trimesh.Trimesh, per_edge: int, rng: np.random.Generator) -> np.ndarray:
    a, b = tm.vertices[tm.edges_unique[:, 0]], tm.vertices[tm.edges_unique[:, 1]]
    s = rng.uniform(0, 1, (len(a), per_edge, 1))
    s[:, 0] = 0.5
    return (a[:, None] + s * (b - a)[:, None]).reshape(-1, 3)


def test_watertight_closed_meshes_million_rays():
    """Rays from inside closed convex meshes, aimed exactly at vertices and at points of
    shared edges: every one must hit, at or before its target."""
    rng = np.random.default_rng(6)
    meshes = [
        trimesh.creation.box(extents=(0.8, 0.5, 1.3)),
        trimesh.creation.icosphere(subdivisions=3, radius=0.4),
        trimesh.creation.cylinder(radius=0.3, height=0.9, sections=40),
        trimesh.creation.capsule(height=0.5, radius=0.2, count=[16, 16]),
    ]
    total = misses = 0
    for k, m in enumerate(meshes):
        tf = np.eye(4)
        tf[:3, :3] = _rotation(rng)
        tf[:3, 3] = rng.uniform(-2, 2, 3)
        part = Part(f"m{k}", "other", m, transform=tf)
        scene = Scene([part], floor=None)
        assert scene.closed_parts() == [True]
        welded = _weld(part)
        n_edge = max(1, 200_000 // len(welded.edges_unique))
        targets = np.concatenate(
            [welded.vertices.repeat(20, axis=0), _edge_targets(welded, n_edge, rng)]
        )
        targets = targets.astype(np.float32)
        # Origins: random convex combinations of the vertices, pulled toward the centroid.
        w = rng.dirichlet(np.ones(len(welded.vertices)) * 0.3, size=len(targets))
        centre = welded.vertices.mean(axis=0)
        origins = (centre + 0.9 * (w @ welded.vertices - centre)).astype(np.float32)
        hits = scene.raycast(origins, targets - origins)
        reach = np.linalg.norm(targets.astype(np.float64) - origins, axis=1)
        total += len(targets)
        misses += int((~hits.hit).sum())
        assert np.all(hits.distance[hits.hit] <= reach[hits.hit] * (1 + 1e-5) + 1e-6)
    assert total >= 700_000
    assert misses == 0, f"{misses} of {total} rays slipped through"


def test_edge_rays_defeat_a_naive_triangle_test():
    """Control: the edge/vertex rays above are hard. A plain float32 Möller–Trumbore test lets
    some slip through a closed box; the core lets none."""
    rng = np.random.default_rng(10)
    tf = np.eye(4)
    tf[:3, :3] = _rotation(rng)
    tf[:3, 3] = rng.uniform(-2, 2, 3)
    part = Part("box", "other", trimesh.creation.box(extents=(0.8, 0.5, 1.3)), transform=tf)
    welded = _weld(part)
    tgt = np.concatenate([welded.vertices.repeat(200, axis=0), _edge_targets(welded, 2000, rng)])
    tgt = tgt.astype(np.float32)
    w = rng.dirichlet(np.ones(8) * 0.3, size=len(tgt))
    centre = welded.vertices.mean(axis=0)
    o = (centre + 0.9 * (w @ welded.vertices - centre)).astype(np.float32)
    d = tgt - o
    tri = part.vertices[part.faces]
    a, e1, e2 = tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        p = np.cross(d[:, None], e2)
        inv = np.float32(1) / np.sum(e1 * p, -1)
        tv = o[:, None] - a
        u = np.sum(tv * p, -1) * inv
        q = np.cross(tv, e1)
        v = np.sum(d[:, None] * q, -1) * inv
        t = np.sum(e2 * q, -1) * inv
    naive = np.any((u >= 0) & (v >= 0) & (u + v <= 1) & (t >= 0), axis=1)
    assert (~naive).sum() > 100
    assert Scene([part], floor=None).raycast(o, d).hit.all()


def test_watertight_furniture_edges_and_vertices(office, drafting):
    """Rays from outside the real (open) furniture meshes at points of interior shared edges and
    at interior vertices, from directions that see every adjacent face from the front: the
    surface around the target covers the ray, so each must hit at or before the target."""
    rng = np.random.default_rng(7)
    total = misses = 0
    for scene, name in (
        (office, "desk"),
        (office, "chair"),
        (drafting, "table"),
        (drafting, "stool"),
    ):
        part = scene.parts[scene.part_index(name)]
        one = Scene([part], floor=None)
        tm = _weld(part)
        fn = tm.face_normals
        # Edges with exactly two faces, consistently oriented, not too sharp.
        pairs, edges = tm.face_adjacency, tm.face_adjacency_edges
        n1, n2 = fn[pairs[:, 0]], fn[pairs[:, 1]]
        bis = n1 + n2
        ok = np.linalg.norm(bis, axis=1) > 0.5
        pairs, edges, n1, n2, bis = pairs[ok], edges[ok], n1[ok], n2[ok], bis[ok]
        bis /= np.linalg.norm(bis, axis=1, keepdims=True)
        per = max(1, 150_000 // len(edges))
        s = rng.uniform(0, 1, (len(edges), per, 1))
        s[:, 0] = 0.5
        a, b = tm.vertices[edges[:, 0]], tm.vertices[edges[:, 1]]
        tgt = (a[:, None] + s * (b - a)[:, None]).reshape(-1, 3)
        view = (bis[:, None] + 0.3 * rng.normal(size=(len(edges), per, 3))).reshape(-1, 3)
        view /= np.linalg.norm(view, axis=1, keepdims=True)
        front = (np.sum(view * n1.repeat(per, 0), 1) > 0.1) & (
            np.sum(view * n2.repeat(per, 0), 1) > 0.1
        )
        tgt, view = tgt[front], view[front]
        # Interior vertices: every incident edge has two faces; seen from the front by all faces.
        counts = np.bincount(tm.edges_unique_inverse, minlength=len(tm.edges_unique))
        bad_v = np.unique(tm.edges_unique[counts != 2])
        vf = tm.vertex_faces
        interior = np.setdiff1d(np.arange(len(tm.vertices)), bad_v)
        vn = tm.vertex_normals[interior]
        inc = vf[interior]
        dots = np.where(inc >= 0, np.einsum("ij,ikj->ik", vn, fn[np.maximum(inc, 0)]), 1.0)
        good = interior[np.all(dots > 0.1, axis=1)]
        vt = np.repeat(tm.vertices[good], 10, axis=0)
        vview = np.repeat(tm.vertex_normals[good], 10, axis=0)
        tgt = np.concatenate([tgt, vt]).astype(np.float32)
        view = np.concatenate([view, vview])
        dist = rng.uniform(0.05, 2.0, (len(tgt), 1))
        origins = (tgt + view * dist).astype(np.float32)
        hits = one.raycast(origins, tgt - origins)
        reach = np.linalg.norm(tgt.astype(np.float64) - origins, axis=1)
        total += len(tgt)
        misses += int((~hits.hit).sum())
        assert np.all(hits.distance[hits.hit] <= reach[hits.hit] * (1 + 1e-5) + 1e-6)
    assert total >= 300_000
    assert misses == 0, f"{misses} of {total} rays slipped through"


# -- signed distance, edge cases, determinism ------------------------------------------------------


def test_signed_distance_of_a_rotated_box_is_exact():
    rng = np.random.default_rng(8)
    ext = np.array([0.6, 0.3, 0.9])
    tf = np.eye(4)
    tf[:3, :3] = _rotation(rng)
    tf[:3, 3] = [0.2, 1.0, -0.4]
    scene = Scene(
        [Part("box", "other", trimesh.creation.box(extents=ext), transform=tf)], floor=None
    )
    p_local = rng.uniform(-0.8, 0.8, (4000, 3))
    p = p_local @ tf[:3, :3].T + tf[:3, 3]
    q = np.abs(p_local) - ext / 2
    sdf = np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)
    c = scene.closest_points(p)
    np.testing.assert_allclose(c.signed_distance, sdf, atol=2e-6)
    ref = twins.closest_points(scene, p)
    np.testing.assert_allclose(ref.signed_distance, sdf, atol=2e-6)


def test_signed_distance_on_real_furniture(office):
    # Just above the desk top: outside; inside the top board (69.5 to 72.1 cm): inside.
    c = office.closest_points([[0.1, 0.73, 0.05], [0.1, 0.705, 0.05], [0.0, 2.0, -0.58]])
    assert c.signed_distance[0] > 0 and c.signed_distance[1] < 0 < c.signed_distance[2]
    assert office.parts[c.part[0]].name == "desk" and office.parts[c.part[2]].name == "chair"
    # Below the floor: behind its +Y normal.
    below = office.closest_points([[5.0, -0.1, 5.0]])
    assert office.parts[below.part[0]].name == "floor" and below.signed_distance[
        0
    ] == pytest.approx(-0.1)


def test_degenerate_rays_and_bad_input(drafting):
    hits = drafting.raycast(
        [[0, 3, 0], [0, 3, 0], [np.nan, 3, 0]], [[0, 0, 0], [0, np.inf, 0], [0, -1, 0]]
    )
    assert not hits.hit.any() and np.all(np.isinf(hits.distance)) and np.all(hits.triangle == -1)
    assert np.all(np.isnan(hits.point))
    with pytest.raises(mp.InputError, match="origins"):
        drafting.raycast(np.zeros((2, 2)), np.zeros((2, 3)))
    with pytest.raises(mp.InputError):
        drafting.raycast(np.zeros((2, 3)), np.zeros((3, 3)))
    with pytest.raises(ValueError):
        drafting.raycast(np.zeros((1, 3)), [[0, 1, 0]], max_distance=-1)
    assert len(drafting.raycast(np.zeros((0, 3)), np.zeros((0, 3)))) == 0
    c = drafting.closest_points([[np.nan, 0, 0]])
    assert c.part[0] == -1 and math.isinf(c.distance[0])
    # One point is (3,) → one row.
    assert len(drafting.raycast([0, 3, 0], [0, -1, 0])) == 1


def test_results_do_not_depend_on_thread_count(drafting, tmp_path):
    code = (
        "import numpy as np, manipret as mp, hashlib\n"
        "s = mp.bundled_scene('drafting')\n"
        "rng = np.random.default_rng(9)\n"
        "o = rng.uniform(-1, 2, (20000, 3)); d = rng.normal(size=(20000, 3))\n"
        "h = s.raycast(o, d); c = s.closest_points(o)\n"
        "b = b''.join(a.tobytes() for a in (h.distance, h.part, h.triangle, h.point, c.distance, c.signed_distance, c.point))\n"
        "print(hashlib.sha256(b).hexdigest())\n"
    )
    digests = set()
    for threads in ("1", "2", "3"):
        env = dict(os.environ, RAYON_NUM_THREADS=threads)
        out = subprocess.run(
            [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
        )
        digests.add(out.stdout.strip())
    assert len(digests) == 1
