"""Solving the batches of :func:`manipret.synth.poses.synthesize_poses` in several processes.

The random draws are made first, in one pass (:class:`Task`), so the poses do not depend on
how many processes solve them (:func:`map_items` serves the classifier's motion clips too): each batch is a pure function of its draws, solved by the
same code in one process or another (the core's results do not depend on its thread count
either). Workers are spawned (never forked: the core's thread pool does not survive a fork);
each rebuilds the skeletons from their arrays (:func:`skeleton_state`) and unpickles the
workplaces once.
"""

from __future__ import annotations

import copy
import dataclasses
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from manipret.body.skeleton import Skeleton
from manipret.scene.workplace import Workplace
from manipret.synth.steps import Batch

__all__ = ["Task", "map_items", "solve_batches", "skeleton_state", "skeleton_from_state"]

Made = tuple[NDArray, NDArray, NDArray, NDArray, NDArray, NDArray]
R = TypeVar("R")


@dataclass
class Task:
    """One batch to solve: participant and workplace indices, interaction type, the rules'
    IK problems and the capture noise drawn for them (``(n, J, 3)`` rad, or ``None``)."""

    pi: int
    wi: int
    kind: str
    b: Batch
    noise: NDArray[np.float64] | None


def skeleton_state(sk: Skeleton) -> dict[str, Any]:
    """The arrays a :class:`Skeleton` is built from (it holds a core object that does not
    pickle)."""
    return {
        "names": sk.names, "parents": sk.parents, "offsets": sk.offsets, "lower": sk.lower,
        "upper": sk.upper, "end_sites": sk.end_sites, "roles": sk.roles,
        "channels": sk.channels, "rest_root": sk.rest_root, "height": sk.height,
    }  # fmt: skip


def skeleton_from_state(state: dict[str, Any]) -> Skeleton:
    """The skeleton of :func:`skeleton_state`."""
    st = dict(state)
    rest_root, height = st.pop("rest_root"), st.pop("height")
    sk = Skeleton(
        st["names"], st["parents"], st["offsets"], st["lower"], st["upper"],
        end_sites=st["end_sites"], roles=st["roles"], channels=st["channels"], find=False,
    )  # fmt: skip
    sk.rest_root, sk.height = rest_root, height
    return sk


def _picklable(wp: Workplace) -> Workplace:
    """``wp`` with a shallow copy of its scene that holds no built BVH or cached regions
    (core objects, which do not pickle: the worker builds its own)."""
    if wp.scene is None:
        return wp
    sc = copy.copy(wp.scene)
    sc._core, sc._core_key, sc._surface_cache = None, [], {}
    return dataclasses.replace(wp, scene=sc)


_WORKER: dict[str, Any] = {}


def _init(people: list[tuple[str, dict[str, Any]]], workplaces: list[Workplace]) -> None:
    from manipret.synth.poses import Participant

    os.environ.setdefault("RAYON_NUM_THREADS", "1")  # one process per core
    _WORKER["people"] = [Participant(name, skeleton_from_state(st)) for name, st in people]
    _WORKER["wp"] = workplaces


def _call(fn: Callable[[Sequence[Any], Sequence[Workplace], Any], Any], item: Any) -> Any:
    return fn(_WORKER["people"], _WORKER["wp"], item)


def map_items(
    fn: Callable[[Sequence[Any], Sequence[Workplace], Any], R],
    items: Sequence[Any],
    people: Sequence[Any],
    workplaces: Sequence[Workplace],
    *,
    jobs: int = 1,
    progress: Callable[[int, int], None] | None = None,
) -> list[R]:
    """``[fn(people, workplaces, item) for item in items]``, in order, in ``jobs`` spawned
    processes (1: in this one). ``fn`` is a module-level function (it is sent by name);
    ``people`` are :class:`~manipret.synth.poses.Participant` s, rebuilt in each worker."""
    out: list[R] = []
    if jobs <= 1 or len(items) < 2:
        for it in items:
            out.append(fn(people, workplaces, it))
            if progress is not None:
                progress(len(out), len(items))
        return out
    import functools
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    states = [(p.name, skeleton_state(p.skeleton)) for p in people]
    with ProcessPoolExecutor(
        max_workers=jobs,
        mp_context=mp.get_context("spawn"),
        initializer=_init,
        initargs=(states, [_picklable(w) for w in workplaces]),
    ) as ex:
        for r in ex.map(
            functools.partial(_call, fn), items, chunksize=max(1, min(4, len(items) // (4 * jobs)))
        ):
            out.append(r)
            if progress is not None:
                progress(len(out), len(items))
    return out


def _solve_task(people: Sequence[Any], workplaces: Sequence[Workplace], t: Task) -> Made:
    from manipret.synth.poses import make_batch

    return make_batch(people[t.pi].skeleton, workplaces[t.wi], t.b, t.noise)


def solve_batches(
    people: Sequence[Any],
    workplaces: Sequence[Workplace],
    tasks: Sequence[Task],
    *,
    jobs: int = 1,
    progress: Callable[[int, int], None] | None = None,
) -> list[Made]:
    """Every task solved and checked (:func:`manipret.synth.poses.make_batch`), in order, in
    ``jobs`` processes (:func:`map_items`). ``people`` are the participants the tasks index."""
    return map_items(_solve_task, tasks, people, workplaces, jobs=jobs, progress=progress)
