"""``manipret bench``: the headline performance table, measured side by side in one run.

Rows (each contender is checked against the core on the same input before it is timed):

- **rays, view cone**: the classifier's cone (:func:`manipret.classify.features.view_cone`,
  :class:`~manipret.classify.features.FeatureParams` defaults: 256 rays, 45°, 4 m) cast from
  2,000 heads in front of the desk of the bundled office scene (12.8k triangles), gaze toward
  the desk with 0.2 rad of jitter; 512k rays, all 256 rays of a head share its origin.
- **rays, random**: 1M rays from a shell around the furniture toward random points of its box.
- **rays vs triangle count**: 200k random rays on the office scene subdivided 0, 1, 2 times
  (each subdivision ×4 triangles).
- **FK**: :meth:`~manipret.Skeleton.forward` (positions and world rotations) on 20k random
  poses of the default skeleton (Euler angles uniform in the joint limits); the NumPy twin on
  2k of them.
- **IK**: hands, feet and pelvis targets of random poses, from the rest pose; the core in a
  subprocess per thread count (``RAYON_NUM_THREADS``), the NumPy twin on 6 problems.
- **crowd**: :func:`manipret.retarget_many` on synthetic people of different heights at 1
  and 2 threads, and the quality goals of every crowd member
  (:mod:`manipret.report.crowd_bench`), and beside the core the pure-NumPy reference
  pipeline (:func:`manipret.twins.pipeline.retarget_reference`) on the first job's first
  frames at 1 thread; the long-clip memory figure takes minutes and is
  measured by ``benches/bench_long_clip.py`` (the row says so).

Timing: medians over rounds, the contenders of a row interleaved round by round. Rows at one
thread report **process CPU time** (for single-threaded work it is the work done, even on a
busy machine); the 1 → 2 thread rows report **wall time**, the only measure of scaling, and
the load average is printed with them. On a shared machine wall-time scaling says little, so
the FK row also gives the serial share of the call's CPU time (the calling thread's CPU over
the process's) and the Amdahl bound it implies. Peers that are not installed are named.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["Row", "run_bench", "format_table"]


@dataclass(frozen=True)
class Row:
    """One line of the table: a figure, manipret's value, the peer's, their ratio."""

    figure: str
    manipret: str
    peer: str
    ratio: str
    how: str


def _median_times(fns: dict[str, Callable[[], Any]], rounds: int, clock: Callable[[], float]):
    """Median seconds per call of each function, the functions interleaved round by round."""
    times: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(rounds):
        for k, fn in fns.items():
            t = clock()
            fn()
            times[k].append(clock() - t)
    return {k: float(np.median(v)) for k, v in times.items()}


def _rate(n: int, seconds: float, unit: float = 1e6, suffix: str = "M/s") -> str:
    return f"{n / seconds / unit:,.2f} {suffix}"


# -- rays ---------------------------------------------------------------------------------


def _random_rays(scene, n: int, seed: int) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    rng = np.random.default_rng(seed)
    lo, hi = scene.bounds
    centre, radius = (lo + hi) / 2, float(np.linalg.norm(hi - lo))
    o = (centre + rng.normal(size=(n, 3)) * radius).astype(np.float32)
    d = (rng.uniform(lo, hi, (n, 3)) - o).astype(np.float32)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return o, d


def _cone_rays(scene, heads: int, seed: int) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """The classifier's view cone from ``heads`` heads around the desk (see the docstring)."""
    from manipret.classify.features import FeatureParams, view_cone

    p = FeatureParams()
    cone = view_cone(p.rays, p.half_angle_deg).astype(np.float64)
    rng = np.random.default_rng(seed)
    desk = scene.parts[scene.parts_with_role("task")[0]]
    lo, hi = desk.vertices.min(0), desk.vertices.max(0)
    centre = (lo + hi) / 2
    o = np.stack(
        [
            rng.uniform(lo[0], hi[0], heads),
            rng.uniform(1.1, 1.7, heads),
            rng.uniform(hi[2] + 0.1, hi[2] + 0.6, heads),
        ],
        axis=1,
    )
    z = centre - o + rng.normal(size=(heads, 3)) * 0.2 * np.linalg.norm(centre - o, axis=1)[:, None]
    z /= np.linalg.norm(z, axis=1, keepdims=True)
    x = np.cross([0.0, 1.0, 0.0], z)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    frames = np.stack([x, np.cross(z, x), z], axis=2)
    d = np.einsum("nij,rj->nri", frames, cone).reshape(-1, 3)
    return np.repeat(o, len(cone), axis=0).astype(np.float32), d.astype(np.float32)


class _Embree:
    """embreex called directly: one triangle geometry per part (geomID = part)."""

    def __init__(self, scene) -> None:
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh

        self.scene = rtcore_scene.EmbreeScene()
        for p in scene.parts:
            TriangleMesh(self.scene, p.vertices.astype(np.float32), p.faces.astype(np.int32))

    def cast(self, o, d, max_distance: float):
        dists = None if np.isinf(max_distance) else np.full(len(o), max_distance, np.float32)
        return self.scene.run(o, d, dists=dists, output=1)

    def hits(self, o, d, max_distance: float) -> tuple[NDArray, NDArray]:
        r = self.cast(o, d, max_distance)
        part = r["geomID"].astype(np.int64)
        return part, np.where(part >= 0, r["tfar"], np.inf)


class _Open3d:
    """Open3D's RaycastingScene on one thread (``nthreads=1``)."""

    def __init__(self, scene) -> None:
        import open3d as o3d

        self.o3d = o3d
        self.scene = o3d.t.geometry.RaycastingScene()
        for p in scene.parts:
            self.scene.add_triangles(
                o3d.core.Tensor(p.vertices.astype(np.float32)),
                o3d.core.Tensor(p.faces.astype(np.uint32)),
            )

    def cast(self, o, d, max_distance: float):
        rays = self.o3d.core.Tensor(np.concatenate([o, d], axis=1))
        return self.scene.cast_rays(rays, nthreads=1)

    def hits(self, o, d, max_distance: float) -> tuple[NDArray, NDArray]:
        r = self.cast(o, d, max_distance)
        t = r["t_hit"].numpy()
        part = np.where(np.isfinite(t) & (t <= max_distance), r["geometry_ids"].numpy(), -1)
        return part.astype(np.int64), np.where(part >= 0, t, np.inf)


def _peers(scene) -> tuple[dict[str, Any], list[str]]:
    peers: dict[str, Any] = {}
    absent: list[str] = []
    for name, cls in (("embreex", _Embree), ("Open3D", _Open3d)):
        try:
            peers[name] = cls(scene)
        except ImportError:
            absent.append(name)
    return peers, absent


def _check_peer(name: str, core_hit, peer_part, peer_dist, core_dist) -> None:
    """The peer must agree with the core before it is timed (its test is not watertight, so a
    few grazing rays may differ)."""
    agree = float(np.mean((peer_part >= 0) == core_hit))
    both = core_hit & (peer_part >= 0)
    err = float(np.percentile(np.abs(core_dist[both] - peer_dist[both]), 99.9)) if both.any() else 0
    if agree < 0.999 or err > 1e-4:
        raise RuntimeError(f"bench: {name} disagrees with the core ({agree:.4f} hits, {err} m)")


def _ray_rows(label: str, scene, o, d, max_distance: float, rounds: int, peers) -> list[Row]:
    core = scene.core
    t, part, *_ = core.raycast(o, d, max_distance, threads=1)
    fns: dict[str, Callable[[], Any]] = {
        "core": lambda: core.raycast(o, d, max_distance, threads=1)
    }
    for name, peer in peers.items():
        peer_part, peer_dist = peer.hits(o, d, max_distance)
        _check_peer(name, part >= 0, peer_part, peer_dist, t)
        fns[name] = (lambda p: lambda: p.cast(o, d, max_distance))(peer)
    med = _median_times(fns, rounds, time.process_time)
    return [
        Row(label, _rate(len(o), med["core"]), f"{name} {_rate(len(o), med[name])}",
            f"{med[name] / med['core']:.2f}x", f"1 thread, CPU time, median of {rounds}")
        for name in peers
    ]  # fmt: skip


def _subdivided(scene, levels: int):
    import trimesh

    from manipret.scene.scene import Part, Scene

    parts = []
    for p in scene.parts:
        v, f = p.vertices.astype(np.float64), p.faces
        for _ in range(levels):
            v, f = trimesh.remesh.subdivide(v, f)
        parts.append(Part(p.name, "other", np.asarray(v, np.float32), np.asarray(f, np.int32)))
    return Scene(parts, floor=None, name=f"{scene.name}x{4**levels}")


def ray_table(quick: bool = False) -> list[Row]:
    """Rows of the ray-casting figures (see the module docstring)."""
    from manipret.scene.scene import bundled_scene

    office = bundled_scene("office")
    peers, absent = _peers(office)
    rounds = 3 if quick else 5
    n_cone, n_rand, n_tri = (500, 200_000, 50_000) if quick else (2000, 1_000_000, 200_000)
    o, d = _cone_rays(office, n_cone, seed=1)
    rows = _ray_rows(f"rays, view cone ({len(o) // 1000}k)", office, o, d, 4.0, rounds, peers)
    o, d = _random_rays(office, n_rand, seed=2)
    rows += _ray_rows(f"rays, random ({n_rand // 1000}k)", office, o, d, np.inf, rounds, peers)
    for levels in (0, 1, 2):
        scene = office if levels == 0 else _subdivided(office, levels)
        tris = sum(len(p.faces) for p in scene.parts)
        peers_s = _peers(scene)[0] if levels else peers
        o, d = _random_rays(scene, n_tri, seed=3)
        label = f"rays, random, {tris / 1000:.1f}k triangles"
        rows += _ray_rows(label, scene, o, d, np.inf, rounds, peers_s)
    return rows + [Row(f"rays: {name}", "-", "not installed", "-", "") for name in absent]


# -- kinematics ---------------------------------------------------------------------------


def _poses(sk, n: int, seed: int) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Random poses: every joint's Euler angles uniform in its limits, root within 1 m."""
    from manipret.body.rotations import quat_from_euler

    rng = np.random.default_rng(seed)
    eul = rng.uniform(sk.lower, sk.upper, size=(n, len(sk), 3))
    rot = quat_from_euler(eul[..., ::-1], "ZYX").astype(np.float32)
    root = (sk.rest_root + rng.uniform(-1, 1, (n, 3)) * [1.0, 0.1, 1.0]).astype(np.float32)
    return rot, root


def fk_table(quick: bool = False) -> list[Row]:
    """FK rows: :meth:`Skeleton.forward` (the public call: conversion, checks and the core's
    kernel) at 1 and 2 threads (wall time) against the NumPy twin."""
    from manipret import kernels, twins
    from manipret.body.skeleton import Skeleton

    sk = Skeleton.default()
    n, n_twin = (5000, 500) if quick else (20_000, 2000)
    rot, root = _poses(sk, n, seed=4)

    def fk(threads: int):
        with kernels.core_threads(threads):
            return sk.forward(rot, root, with_globals=True)

    one, two = fk(1), fk(2)
    if not all(np.array_equal(a, b) for a, b in zip(one, two, strict=True)):
        raise RuntimeError("bench: FK differs between 1 and 2 threads")
    twin_pos, _ = twins.forward(sk.parents, sk.offsets, rot[:n_twin], root[:n_twin])
    np.testing.assert_allclose(one[0][:n_twin], twin_pos, atol=2e-5)
    rounds = 7 if quick else 15
    med = _median_times(
        {
            "1": lambda: fk(1),
            "2": lambda: fk(2),
            "twin": lambda: twins.forward(sk.parents, sk.offsets, rot[:n_twin], root[:n_twin]),
        },
        rounds,
        time.perf_counter,
    )
    how = f"wall time, median of {rounds}, {len(sk)} joints"
    serial, cores = _serial_share(lambda: fk(2), rounds)
    bound = 1 / (serial + (1 - serial) / 2)
    how2 = f"{how}; serial {100 * serial:.1f} % of CPU: bound {bound:.2f}x; {cores:.2f} cores used"
    twin = f"NumPy twin {_rate(n_twin, med['twin'], 1e3, 'k poses/s')}"
    return [
        Row(f"FK, {n // 1000}k poses, 1 thread", _rate(n, med["1"], 1e3, "k poses/s"), twin,
            f"{n / med['1'] / (n_twin / med['twin']):,.0f}x", how),
        Row(f"FK, {n // 1000}k poses, 2 threads", _rate(n, med["2"], 1e3, "k poses/s"),
            "1 thread", f"{med['1'] / med['2']:.2f}x", how2),
    ]  # fmt: skip


def _serial_share(fn: Callable[[], Any], rounds: int) -> tuple[float, float]:
    """The share of a call's CPU time spent in the calling thread (its serial part: the
    rayon workers do the rest; independent of the machine's load) and the cores it used
    (process CPU time over wall time: below 2 at 2 threads when other jobs took a core),
    medians over rounds."""
    shares, cores = [], []
    for _ in range(rounds):
        w, t, p = time.perf_counter(), time.thread_time(), time.process_time()
        fn()
        cpu = max(time.process_time() - p, 1e-9)
        shares.append((time.thread_time() - t) / cpu)
        cores.append(cpu / max(time.perf_counter() - w, 1e-9))
    return float(np.median(shares)), float(np.median(cores))


def _ik_problems(n: int, seed: int):
    from manipret.body.skeleton import Skeleton

    sk = Skeleton.default()
    rot, root = _poses(sk, n, seed)
    pos = sk.forward(rot, root)
    roles = ("left_hand", "right_hand", "left_foot", "right_foot", "pelvis")
    return sk, {r: pos[:, sk.role(r)] for r in roles}


def ik_worker(n: int, rounds: int) -> dict[str, float]:
    """Median wall seconds of ``solve_ik`` on ``n`` problems (run in a subprocess whose
    ``RAYON_NUM_THREADS`` sets the thread count), and the share of targets within 1 mm."""
    from manipret.ik.solve import solve_ik

    sk, targets = _ik_problems(n, seed=5)
    res = solve_ik(sk, targets)
    err = np.stack(list(res.residuals.values()), axis=1)
    med = _median_times({"ik": lambda: solve_ik(sk, targets)}, rounds, time.perf_counter)
    return {"seconds": med["ik"], "within_1mm": float((err < 1e-3).mean())}


def _ik_in_subprocess(threads: int, n: int, rounds: int) -> dict[str, float]:
    env = dict(os.environ, RAYON_NUM_THREADS=str(threads))
    code = f"import json, manipret.report.bench as b; print(json.dumps(b.ik_worker({n}, {rounds})))"
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=False
    )
    if out.returncode != 0:
        raise RuntimeError(f"bench: IK worker failed: {out.stderr.strip()[-500:]}")
    result: dict[str, float] = json.loads(out.stdout.strip().splitlines()[-1])
    return result


def ik_table(quick: bool = False) -> list[Row]:
    """IK rows: the core at 1 and 2 threads against the NumPy twin (DLS, 6 problems)."""
    from manipret import twins

    n, rounds = (200, 3) if quick else (500, 5)
    one = _ik_in_subprocess(1, n, rounds)
    two = _ik_in_subprocess(2, n, rounds)
    sk, targets = _ik_problems(6, seed=5)
    t = time.perf_counter()
    twins.solve_ik(sk, targets)
    twin = 6 / (time.perf_counter() - t)
    how = f"wall time, median of {rounds}; {100 * one['within_1mm']:.1f} % of targets within 1 mm"
    return [
        Row(f"IK, {n} problems, 1 thread", f"{n / one['seconds']:,.0f} problems/s",
            f"NumPy twin {twin:,.2f} problems/s", f"{n / one['seconds'] / twin:,.0f}x", how),
        Row(f"IK, {n} problems, 2 threads", f"{n / two['seconds']:,.0f} problems/s",
            "core at 1 thread", f"{one['seconds'] / two['seconds']:.2f}x", how),
    ]  # fmt: skip


# -- the table ----------------------------------------------------------------------------


def run_bench(
    quick: bool = False,
    progress: Callable[[str], None] | None = None,
    only: str | None = None,
) -> list[Row]:
    """Measure every row; ``quick`` uses smaller inputs (for tests); ``only`` ("rays", "FK",
    "IK" or "crowd") measures that group alone, without the long-clip row."""
    from manipret.report.crowd_bench import crowd_table, long_clip_row

    say = progress or (lambda _msg: None)
    rows: list[Row] = []
    for name, part in (
        ("rays", ray_table),
        ("FK", fk_table),
        ("IK", ik_table),
        ("crowd", crowd_table),
    ):
        if only is not None and name != only:
            continue
        say(f"measuring {name} ...")
        rows += part(quick)
    return rows if only is not None else rows + [long_clip_row()]


def format_table(rows: list[Row]) -> str:
    """A Markdown table of ``rows``."""
    head = ("figure", "manipret", "peer", "ratio", "how")
    cells = [head] + [(r.figure, r.manipret, r.peer, r.ratio, r.how) for r in rows]
    width = [max(len(c[i]) for c in cells) for i in range(len(head))]
    lines = [
        "| " + " | ".join(c[i].ljust(width[i]) for i in range(len(head))) + " |" for c in cells
    ]
    lines.insert(1, "|" + "|".join("-" * (w + 2) for w in width) + "|")
    return "\n".join(lines)
