"""Crowds: :func:`retarget_many`, many motions retargeted in one call.

A crowd is a list of jobs ``(motion, source_scene, target_scene)``. Scenes are shared by
identity: a classroom of 500 desks of three models passes three :class:`Scene` objects, and
each is analysed once — its BVH trees (:attr:`Scene.core`), task plane and support regions
(:meth:`Scene.cached`), its sample points — and each (source, target) pair gets one sample
correspondence (cached on the source scene, recomputed when either scene changes). The
models are loaded once. Every job then runs the same code as :func:`retarget` (the per-job
work *is* :func:`~manipret.retargeting.pipeline.retarget`, handed the shared
correspondence), so a crowd's results equal the single calls.

Parallelism: ``threads`` is the number of cores the crowd uses. ``threads`` jobs run at once
on a pool of Python threads (workers), and each worker runs its jobs' core calls on a rayon
pool of one thread of its own (:func:`manipret.kernels.core_threads` with the worker's slot),
so ``threads`` workers use ``threads`` cores. Own pools, not one shared pool of ``threads``
threads: a shared pool's thread that waits inside one job's call (for the rest of a parallel
section) may take another job's whole call from the pool's queue and run it first, holding
the first job (and the core its Python thread would use) until it ends; and every parallel
section of two jobs at once split over the two threads paid for the splitting without
gaining a core. With ``threads=1`` the single job in flight runs on a 1-thread pool. The heavy
work of a job is in the Rust core, whose calls release the GIL, so workers overlap; the Python
glue between the calls does not (it holds the GIL), which bounds the speed-up. Results do
not depend on the thread count: every shared thing is built before the pool starts, each
job only reads it, the core's kernels are deterministic at any rayon thread count, and
results are returned in job order.
"""

from __future__ import annotations

import itertools
import os
import threading
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor

from manipret.body.motion import Motion
from manipret.classify.classifier import ManipulationClassifier
from manipret.errors import InputError
from manipret.kernels import core_threads
from manipret.refpose.generator import ReferencePoseGenerator
from manipret.retargeting.checks import check_retarget_args
from manipret.retargeting.options import RetargetOptions
from manipret.retargeting.pipeline import RetargetResult, retarget, scene_samples
from manipret.scene.scene import Scene
from manipret.scene.workplace import workplace_of
from manipret.transfer.correspond import Correspondence, correspond

__all__ = ["Job", "retarget_many", "pair_correspondence"]

#: One crowd member: ``(motion, source_scene, target_scene)``.
Job = tuple[Motion, Scene, Scene]


def pair_correspondence(source: Scene, target: Scene, opt: RetargetOptions) -> Correspondence:
    """The automatic sample correspondence of ``source`` → ``target`` for ``opt.samples`` /
    ``opt.seed`` (what :func:`retarget` computes when given none), computed once per pair
    and kept on the source scene (:meth:`Scene.cached`); recomputed when the target's parts,
    arrays, roles, overrides or floor change, or the source's."""
    table: dict[int, tuple[Scene, object, Correspondence]] = source.cached(
        ("pair_correspondence", opt.samples, opt.seed), dict
    )
    hit = table.get(id(target))
    key = target._surface_key()
    if hit is not None and hit[0] is target and target._same_key(hit[1], key):  # type: ignore[arg-type]
        return hit[2]
    corr = correspond(source, target, scene_samples(source, opt))
    # The entry holds the target: its id cannot be reused while the entry lives.
    table[id(target)] = (target, key, corr)
    return corr


def _check_jobs(jobs: Iterable[object]) -> list[Job]:
    out: list[Job] = []
    for i, job in enumerate(jobs):
        if not isinstance(job, tuple | list) or len(job) != 3:
            raise InputError(
                f"retarget_many: jobs[{i}]: expected (motion, source_scene, target_scene), "
                f"got {type(job).__name__}"
                + (f" of length {len(job)}" if isinstance(job, tuple | list) else "")
            )
        motion, source, target = job
        try:
            check_retarget_args(motion, source, target, None, RetargetOptions)
        except InputError as exc:
            raise InputError(f"retarget_many: jobs[{i}]: {exc}") from None
        out.append((motion, source, target))
    return out


def _thread_count(threads: object, n_jobs: int) -> int:
    if threads is None:
        return max(1, min(os.cpu_count() or 1, n_jobs))
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise InputError(
            f"retarget_many: threads: expected a positive int or None, got {threads!r}"
        )
    return max(1, min(threads, n_jobs))


def _prepare(jobs: Sequence[Job], opt: RetargetOptions) -> dict[tuple[int, int], Correspondence]:
    """Build everything the jobs share, once, before any job runs: each distinct scene's
    BVHs and analysis, each source's samples, each pair's correspondence."""
    scenes: dict[int, Scene] = {}
    for _, source, target in jobs:
        scenes.setdefault(id(source), source)
        scenes.setdefault(id(target), target)
    for scene in scenes.values():
        _ = scene.core
        scene.support_regions()
        if scene.parts_with_role("task"):
            workplace_of(scene)  # the task plane too
    corrs: dict[tuple[int, int], Correspondence] = {}
    for _, source, target in jobs:
        k = (id(source), id(target))
        if k not in corrs:
            corrs[k] = pair_correspondence(source, target, opt)
    return corrs


def retarget_many(
    jobs: Iterable[Job],
    *,
    options: RetargetOptions | None = None,
    threads: int | None = None,
    classifier: ManipulationClassifier | None = None,
    generator: ReferencePoseGenerator | None = None,
) -> list[RetargetResult]:
    """Retarget every job ``(motion, source_scene, target_scene)``; one result per job, in
    job order, each equal to ``retarget(motion, source_scene, target_scene, ...)`` with the
    same options and models.

    Parameters
    ----------
    jobs : iterable of ``(Motion, Scene, Scene)``; a motion is ``(F, J, 4)`` float32 xyzw
        rotations and ``(F, 3)`` float32 root positions in metres (any F ≥ 1, any skeleton
        with the roles :func:`retarget` needs; clips may differ in length and skeleton).
        Scenes are shared by identity (pass the same object for the same furniture).
    options : :class:`RetargetOptions` of every job (default ``RetargetOptions()``).
    threads : cores to use: ``threads`` jobs run at once (never more than the jobs), each
        worker's core calls on a 1-thread rayon pool of its own (``None``:
        ``os.cpu_count()`` jobs at once the same way; a single job then runs on the core's
        global pool, one thread per core). The result does not depend on it.
    classifier, generator : the models (default: those that ship with the package).

    Returns
    -------
    list of :class:`RetargetResult`, ``len(jobs)`` long; ``result.motion`` has the job's
    skeleton, frames and fps.

    Raises
    ------
    InputError
        naming the job (``jobs[i]``) and the argument, or ``threads``.
    """
    todo = _check_jobs(jobs)
    if options is not None and not isinstance(options, RetargetOptions):
        raise InputError(
            f"retarget_many: options: expected RetargetOptions, got {type(options).__name__}"
        )
    n_threads = _thread_count(threads, len(todo))
    if not todo:
        return []
    opt = options or RetargetOptions()
    clf = classifier or ManipulationClassifier.default()
    gen = generator or ReferencePoseGenerator.default()
    core_n = None if threads is None else int(threads)
    with core_threads(core_n):
        corrs = _prepare(todo, opt)

    def run(job: Job, cores: int | None, slot: int) -> RetargetResult:
        motion, source, target = job
        corr = corrs[(id(source), id(target))]
        with core_threads(cores, slot):
            return retarget(
                motion,
                source,
                target,
                classifier=clf,
                generator=gen,
                correspondence=corr,
                options=opt,
            )

    if n_threads == 1:
        return [run(j, core_n, 0) for j in todo]
    return _parallel(todo, n_threads, run)


def _parallel(
    todo: list[Job], n_threads: int, run: Callable[[Job, int | None, int], RetargetResult]
) -> list[RetargetResult]:
    """``run(job, cores, slot)`` of every job on ``n_threads`` worker threads (the longest
    clips first), results in job order: worker ``i`` runs its jobs' core calls on a 1-thread pool of its own (slot ``i +
    1``), so the workers' calls never wait on each other's (a shared pool's thread waiting
    inside one worker's call may run another worker's call whole in the meantime)."""
    slots = itertools.count(1)
    local = threading.local()

    def init() -> None:
        local.slot = next(slots)

    def work(job: Job) -> RetargetResult:
        return run(job, 1, local.slot)

    # Longest clips first (stable), so that a long one does not start last and run alone.
    order = sorted(range(len(todo)), key=lambda i: -len(todo[i][0]))
    with ThreadPoolExecutor(
        max_workers=n_threads, thread_name_prefix="manipret-crowd", initializer=init
    ) as pool:
        done = list(pool.map(work, [todo[i] for i in order]))
    out: list[RetargetResult | None] = [None] * len(todo)
    for i, res in zip(order, done, strict=True):
        out[i] = res
    return [r for r in out if r is not None]
