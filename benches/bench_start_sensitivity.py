"""Sensitivity of the whole-motion solve to its start (issue 10, session 17).

Run: ``python benches/bench_start_sensitivity.py CASE [--shifts 5] [--pipeline]
[--per-iteration K] [--mocap ../shared/data/mocap] [--option name=value ...]``.

The case's first whole-motion solve (:func:`manipret.ik.motion.solve_motion`, as
:mod:`manipret.retargeting.solve` calls it) is captured; it is then solved from its own start
and from starts where one frame's root is moved by 0.1 mm (shift ``k``: frame ``7 k mod F``,
axis ``k mod 3``), and the largest joint distance (cm) of each output from the unshifted one is
printed. ``--option`` overrides a :class:`~manipret.ik.motion.MotionOptions` field (e.g.
``--option collision_weight=0``). ``--pipeline`` instead shifts every whole-motion solve's start
in a whole run of the case (:func:`manipret.report.evaluation.run_case`) and prints the failing
goals of each run: how much of a case's result a 0.1 mm change of a start decides.
``--per-iteration K`` prints, for shift 1, the largest joint distance (mm) from the unshifted
solve after 1..K iterations on the frames the first window alone decides (before the second
window's overlap): where a discrete event (a jump) or a steady growth separates the two.

Measured at main e00ee98 (first solve, 4 shifts, largest distance): the island counter 63-74 cm,
the pedestal desk 21-24 cm, the piano bench 13-31 cm, the trestle table 21-35 cm, the demo
5-31 cm; with the collision weight at 0, 0 cm; a case without contact (synth_typing) 0-1.6 cm.

Measured in session 18 (helper escape18, 4 shifts): with the side of a two-sided face decided
by the inside test (``rust/core/src/motion/collide.rs``, ``TriMesh::two_sided``) the island counter 38-57 cm
(main 63-74); the demo (5-31 cm) and the piano bench (13-31 cm) unchanged, their first solves
meet no twin face. ``--per-iteration`` on the island: main 0.036, 0.015, 39.9 mm after 1-3
iterations (the jump: thigh, spine and upper-arm samples 1-8 mm from the counter's
double-faced panel, inside or outside by which twin face the closest-point query met); with
the inside test 0.03, 0.10, 0.67, 5.5, 63 mm after 1-5: a steady growth with the same
accept/reject sequence of the LM steps, no sample changing side, the same growth on the demo
(0.002, 0.019, 0.07, 0.66, 7 mm) and the piano bench.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
from manipret.ik.motion import MotionOptions, solve_motion
from manipret.report.evaluation import _load_case, default_cases, run_case
from manipret.retargeting import solve as solve_module
from manipret.retargeting.pipeline import retarget

SHIFT = 1e-4  # m


def _shifted(init: tuple[Any, Any], k: int) -> tuple[np.ndarray, np.ndarray]:
    """A float32 copy of a start ``(rotations (F, J, 4), roots (F, 3))``, shift ``k`` applied."""
    rot, root = np.array(init[0], np.float32), np.array(init[1], np.float32)
    if k:
        root[(7 * k) % len(root), k % 3] += SHIFT
    return rot, root


class _Captured(Exception):
    pass


def first_solve(case: Any, mocap: Path) -> tuple[Any, ...]:
    """The arguments of the case's first whole-motion solve."""
    calls: list[tuple[Any, ...]] = []

    def capture(*args: Any, **kw: Any) -> Any:
        calls.append((args, kw))
        raise _Captured

    loaded = _load_case(case, mocap, None)
    if isinstance(loaded, str):
        raise SystemExit(loaded)
    real = solve_module.solve_whole_motion
    solve_module.solve_whole_motion = capture
    try:
        retarget(*loaded)
    except _Captured:
        pass
    finally:
        solve_module.solve_whole_motion = real
    return calls[0]


def solve_sensitivity(case: Any, mocap: Path, shifts: int, options: dict[str, float]) -> None:
    """Print the first solve's output distance (cm) from the unshifted one, per shift."""
    (sk, targets, prios, ref, init, scene, fps), kw = first_solve(case, mocap)
    opt = dataclasses.replace(kw.get("options") or MotionOptions(), **options)
    out = []
    for k in range(shifts + 1):
        r, t = solve_motion(sk, targets, prios, ref, _shifted(init, k), scene, fps,
                            **{**kw, "options": opt})  # fmt: skip
        out.append(sk.forward(r, t))
    dev = [float(np.linalg.norm(o - out[0], axis=-1).max()) * 100 for o in out[1:]]
    print(f"{case.name}: {len(targets)} frames, {opt}")
    print("largest joint distance from the unshifted solve (cm):", np.round(dev, 2).tolist())


def iteration_sensitivity(case: Any, mocap: Path, k_max: int) -> None:
    """Print shift 1's largest joint distance (mm) from the unshifted solve after each of the
    first ``k_max`` iterations, on the first window's own frames."""
    (sk, targets, prios, ref, init, scene, fps), kw = first_solve(case, mocap)
    base = kw.get("options") or MotionOptions()
    own = min(base.window - base.overlap, len(targets))
    for it in range(1, k_max + 1):
        opt = dataclasses.replace(base, iterations=it)
        pos = [sk.forward(*solve_motion(sk, targets, prios, ref, _shifted(init, k), scene, fps,
                                        **{**kw, "options": opt}))
               for k in (0, 1)]  # fmt: skip
        d = np.linalg.norm(pos[1][:own] - pos[0][:own], axis=-1)
        f, j = np.unravel_index(int(np.argmax(d)), d.shape)
        print(f"iteration {it}: {d.max() * 1000:.4f} mm (frame {f}, {sk.names[j]})")


def pipeline_sensitivity(case: Any, mocap: Path, shifts: int) -> None:
    """Print each whole run's failing goals and its output distance (cm) from the first run."""
    real = solve_module._space_time
    first = None
    for k in range(shifts + 1):

        def shifted(sk: Any, targets: Any, prios: Any, ref: Any, init: Any, *a: Any,
                    _k: int = k, **kw: Any) -> Any:  # fmt: skip
            return real(sk, targets, prios, ref, _shifted(init, _k), *a, **kw)

        solve_module._space_time = shifted
        try:
            res = run_case(case, mocap=mocap, keep_result=True)
        finally:
            solve_module._space_time = real
        pos = res.result.motion.positions()
        first = pos if first is None else first
        dev = float(np.linalg.norm(pos - first, axis=-1).max()) * 100
        fails = {g: round(float(res.goals[g]["value"]), 3) for g in res.failed}
        print(f"shift {k}: {dev:6.2f} cm from shift 0; failing {fails}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("case")
    ap.add_argument("--shifts", type=int, default=4)
    ap.add_argument("--mocap", type=Path, default=Path("../shared/data/mocap"))
    ap.add_argument("--pipeline", action="store_true")
    ap.add_argument("--per-iteration", type=int, default=0, metavar="K")
    ap.add_argument("--option", action="append", default=[], metavar="NAME=VALUE")
    a = ap.parse_args()
    case = next((c for c in default_cases() if c.name == a.case), None)
    if case is None:
        raise SystemExit(f"no eval case {a.case}")
    if a.pipeline:
        pipeline_sensitivity(case, a.mocap, a.shifts)
        return
    if a.per_iteration:
        iteration_sensitivity(case, a.mocap, a.per_iteration)
        return
    options: dict[str, float] = {}
    for o in a.option:
        name, _, value = o.partition("=")
        options[name] = int(value) if name in ("iterations", "window", "overlap") else float(value)
    solve_sensitivity(case, a.mocap, a.shifts, options)


if __name__ == "__main__":
    main()
