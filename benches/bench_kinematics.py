"""Throughput of FK and IK: Rust core vs the NumPy twin, and the IK accuracy figure.

Run: ``python -m pytest benches/bench_kinematics.py -s`` (``-s`` shows the figures).
Each benchmark checks its result before it times it.

IK problems: random poses within the default skeleton's joint limits (every limited joint's
Euler angles uniform in its box with ``|y| <= π/2 − 0.05``; pelvis any yaw, ±0.3 rad pitch and
roll; root ±1 m horizontally, −0.3…+0.1 m vertically), for heights 1.55, 1.75 and 1.95 m. The
targets are the hands, feet and pelvis of those poses, all at priority 0; every solve starts
from the rest pose, with the default posture term toward it.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import manipret
import numpy as np
from manipret import kernels, twins
from manipret.body.rotations import limits_euler, quat_from_euler

HEIGHTS = (1.55, 1.75, 1.95)
ROLES = ("left_hand", "right_hand", "left_foot", "right_foot", "pelvis")
F_FK, F_FK_REF = 20000, 20000
N_IK, N_IK_REF = 1000, 6  # per height; the twin solves the first N_IK_REF of them


def _best_of(fn: Callable[[], Any], repeat: int = 3) -> float:
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return float(best)


def _poses(sk: manipret.Skeleton, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Random poses within the limits (see the module docstring): rotations, root positions."""
    rng = np.random.default_rng(seed)
    lo, hi = sk.lower.astype(float), sk.upper.astype(float)
    cap = np.pi / 2 - 0.05
    lo[:, 1], hi[:, 1] = np.clip(lo[:, 1], -cap, cap), np.clip(hi[:, 1], -cap, cap)
    eul = rng.uniform(lo, hi, size=(n, len(sk), 3))
    eul[:, 0] = np.stack(
        [rng.uniform(-0.3, 0.3, n), rng.uniform(-np.pi, np.pi, n), rng.uniform(-0.3, 0.3, n)], -1
    )
    rot = quat_from_euler(eul[..., ::-1], "ZYX").astype(np.float32)
    shift = np.stack(
        [rng.uniform(-1, 1, n), rng.uniform(-0.3, 0.1, n), rng.uniform(-1, 1, n)], axis=-1
    )
    return rot, (sk.rest_root + shift).astype(np.float32)


def _violation(sk: manipret.Skeleton, rotations: np.ndarray) -> float:
    e = limits_euler(rotations)
    return float(max(np.max(sk.lower - e, initial=0.0), np.max(e - sk.upper, initial=0.0)))


def test_fk_throughput(benchmark):
    sk = manipret.Skeleton.default()
    rot, root = _poses(sk, F_FK, seed=0)
    ref_pos, _ = twins.forward(sk.parents, sk.offsets, rot[:F_FK_REF], root[:F_FK_REF])
    np.testing.assert_allclose(sk.forward(rot[:F_FK_REF], root[:F_FK_REF]), ref_pos, atol=2e-5)

    def fk(threads: int):
        with kernels.core_threads(threads):
            return sk.forward(rot, root, with_globals=True)

    one, two = fk(1), fk(2)
    assert all(np.array_equal(a, b) for a, b in zip(one, two, strict=True))
    benchmark(sk.forward, rot, root)
    t1 = _best_of(lambda: fk(1))
    t2 = _best_of(lambda: fk(2))
    t_ref = _best_of(lambda: twins.forward(sk.parents, sk.offsets, rot[:F_FK_REF], root[:F_FK_REF]))
    core, ref = F_FK / t1, F_FK_REF / t_ref
    print(
        f"\nFK, {len(sk)} joints, {F_FK} poses (best of 3, wall time): Skeleton.forward {core:,.0f} poses/s "
        f"at 1 thread, {F_FK / t2:,.0f} at 2 threads (x{t1 / t2:.2f}); NumPy twin "
        f"{ref:,.0f} poses/s (core at 1 thread x{core / ref:,.1f})"
    )


def test_ik_accuracy_and_throughput(benchmark):
    problems = []
    for i, h in enumerate(HEIGHTS):
        sk = manipret.Skeleton.default(height=h)
        rot, root = _poses(sk, N_IK, seed=100 + i)
        pos = sk.forward(rot, root)
        problems.append((sk, {r: pos[:, sk.role(r)] for r in ROLES}))

    # Correctness first: accuracy over every height, limits, reported residuals.
    errs, viol, t_core = [], 0.0, 0.0
    for sk, targets in problems:
        t = time.perf_counter()
        res = manipret.solve_ik(sk, targets)
        t_core += time.perf_counter() - t
        err = np.stack([res.residuals[r] for r in ROLES], axis=1)
        got = sk.forward(res.rotations, res.root_positions)
        for k, r in enumerate(ROLES):
            d = np.linalg.norm(got[:, sk.role(r)] - targets[r], axis=-1)
            np.testing.assert_allclose(d, err[:, k], atol=2e-6)
        errs.append(err)
        viol = max(viol, _violation(sk, res.rotations))
    err = np.concatenate(errs)
    within = float((err < 1e-3).mean())
    assert within >= 0.99, f"{within:.4f} of the targets within 1 mm"
    assert viol <= 1e-4, f"joint limits exceeded by {viol} rad"

    sk, targets = problems[1]
    benchmark(manipret.solve_ik, sk, targets)

    # The NumPy twin on the first problems of every height (it is slow).
    t_ref, ref_errs = 0.0, []
    for sk, targets in problems:
        few = {r: v[:N_IK_REF] for r, v in targets.items()}
        t = time.perf_counter()
        res = twins.solve_ik(sk, few)
        t_ref += time.perf_counter() - t
        ref_errs.append(np.stack([res.residuals[r] for r in ROLES], axis=1))
        assert _violation(sk, res.rotations) <= 1e-4
    ref_err = np.concatenate(ref_errs)
    n_core, n_ref = len(err), len(ref_err)
    core, ref = n_core / t_core, n_ref / t_ref
    print(
        f"\nIK, 5 targets (hands, feet, pelvis), from the rest pose, heights {HEIGHTS}:\n"
        f"  core: {core:,.0f} problems/s; {100 * within:.2f} % of {err.size} targets within 1 mm "
        f"({100 * (err.max(1) < 1e-3).mean():.2f} % of {n_core} problems fully), "
        f"median error {np.median(err) * 1e3:.4f} mm, max joint-limit violation {viol:.2e} rad\n"
        f"  NumPy twin (DLS only): {ref:,.2f} problems/s (x{core / ref:,.0f} slower); "
        f"{100 * (ref_err < 1e-3).mean():.1f} % of {ref_err.size} targets within 1 mm"
    )
