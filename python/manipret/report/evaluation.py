"""``manipret eval``: a fixed, documented set of retargeting cases, measured by the quality
report (:mod:`manipret.report.metrics`), with a table per case and one over all cases.

The default set (:func:`default_cases`; ``quick=True`` a small subset that runs in about a
minute):

* **the demo**: the demo's synthetic clip (leaning back → typing → writing → phone call, 240
  frames, seed 0) from the bundled office to the bundled drafting table and bar stool;
* **synthetic clips of all 12 interaction types**: for kind ``i`` of
  :data:`~manipret.synth.poses.INTERACTION_TYPES`, the clip ``kind_i → kind_(i+5)`` (every
  clip mixes types; manipulating and not), seed ``i + 1``, 45/60/90 frames in turn,
  participant ``i`` of :func:`~manipret.synth.poses.participants` (1.52–1.92 m), synthesised
  at the bundled office and retargeted to the real furniture pairs of :data:`TARGETS` in turn;
  one more goes to the office desk with only a foot bar added, and two are synthesised at real
  scenes (a pedestal desk with an armchair, and a standing table with no seat) and retargeted
  to other ones;
* **real captures** (CMU, ``--bvh-scale 0.056444``) from ``../shared/data/mocap`` when the
  files are there: the sits ``75_17`` and ``75_18`` into three targets each and the walk
  ``cmu_12_01_walk`` (every 4th frame: 30 fps) into two (their furniture moved beside the path
  like the source's desk: :data:`WALK_TARGET_OFFSET`), each from its source scene (:data:`CAPTURE_SOURCES`). A missing
  file or scene skips its cases with a printed note.

Scenes are named ``office`` / ``drafting`` (bundled) or ``eval/NAME`` (the evaluation scenes
in ``manipret/data/scenes/eval/``, real CC0 furniture with their licence).
"""

from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from manipret.errors import ManipretError
from manipret.report.eval_tables import format_case, format_summary, results_dict, save_results
from manipret.report.metrics import GOALS, _clean

__all__ = [
    "TARGETS",
    "CAPTURE_SOURCES",
    "CMU_SCALE",
    "Case",
    "CaseResult",
    "default_cases",
    "find_mocap",
    "run_case",
    "evaluate",
    "format_case",
    "format_summary",
    "case_pictures",
    "results_dict",
    "save_results",
]

#: The real furniture pairs synthetic clips are retargeted to, in turn (``eval/`` scenes).
TARGETS: tuple[str, ...] = (
    "eval/pedestal_desk_office_armchair",
    "eval/lb_desk_club_armchair",
    "eval/tilted_table_bar_stool",
    "eval/standing_table_wood_stool",
    "eval/technical_table_swivel_stool",
    "eval/round_table_tulip_armchair",
    "eval/trestle_table_stacking_chair",
    "eval/island_counter_swivel_stool",
    "eval/pedestal_desk_lounge_armchair",
    "eval/round_table_piano_bench",
    "eval/trestle_table_folding_stool",
    "eval/standing_table",
)

#: Source scene of each real capture, and the targets it is retargeted to.
CAPTURE_SOURCES: dict[str, tuple[str, tuple[str, ...]]] = {
    "75_17": (
        "eval/source_75_17",
        (
            "eval/lb_desk_club_armchair",
            "eval/tilted_table_bar_stool",
            "eval/round_table_piano_bench",
        ),
    ),
    "75_18": (
        "eval/source_75_18",
        (
            "eval/pedestal_desk_office_armchair",
            "eval/island_counter_swivel_stool",
            "eval/trestle_table_folding_stool",
        ),
    ),  # fmt: skip
    "cmu_12_01_walk": (
        "eval/source_12_01_walk_desk",
        ("eval/standing_table", "eval/round_table_tulip_armchair"),
    ),
}

#: Where the walk's target furniture is moved (m): beside the path, where its source desk
#: stands (``eval/source_12_01_walk_desk``: 1.4 m to the side), not on the path.
WALK_TARGET_OFFSET = (1.4, 0.0, 0.49)

#: Metres per unit of the CMU BVH files.
CMU_SCALE = 0.056444

DEMO_KINDS = ("leaning_back", "typing", "writing", "phone_call")


@dataclass(frozen=True)
class Case:
    """One retargeting case.

    name : short unique name; source, target : scene names (``office``, ``drafting`` or
    ``eval/NAME``); capture : BVH file name in the mocap folder (real capture), or ``None``
    for a synthetic clip of ``kinds`` (``frames`` at 30 fps, ``seed``, ``participant`` index,
    synthesised in the source scene); max_frames : use only the first frames of a capture;
    step : keep every ``step``-th frame of a capture (the 120 fps walk at 30 fps);
    target_offset : (3,) metres the target's furniture is moved by (the walk's targets stand
    beside its path, where its source desk stands, not on it).
    """

    name: str
    source: str
    target: str
    capture: str | None = None
    kinds: tuple[str, ...] = ()
    frames: int = 0
    seed: int = 0
    participant: int | None = None
    max_frames: int | None = None
    step: int = 1
    target_offset: tuple[float, float, float] | None = None

    @property
    def description(self) -> str:
        clip = (
            f"capture {self.capture}"
            if self.capture
            else f"synth {'→'.join(self.kinds)} seed {self.seed}"
            + ("" if self.participant is None else f" p{self.participant:02d}")
        )
        return f"{clip}: {self.source} → {self.target}"


def default_cases(quick: bool = False) -> list[Case]:
    """The fixed evaluation set (see the module docstring)."""
    from manipret.synth.poses import INTERACTION_TYPES

    kinds = list(INTERACTION_TYPES)
    out = [Case("demo", "office", "drafting", kinds=DEMO_KINDS, frames=60 if quick else 240)]
    picks = range(0, 12, 3) if quick else range(12)
    lengths = (45, 60, 90)
    for n, i in enumerate(picks):
        pair = (kinds[i], kinds[(i + 5) % 12])
        out.append(
            Case(
                f"synth_{kinds[i]}", "office", TARGETS[n % len(TARGETS)] if quick else TARGETS[i],
                kinds=pair, frames=40 if quick else lengths[i % 3], seed=i + 1, participant=i % 10,
            )
        )  # fmt: skip
    if not quick:
        out.append(Case("synth_at_pedestal_desk", "eval/pedestal_desk_office_armchair",
                        "eval/tilted_table_bar_stool", kinds=("typing", "leaning_back"),
                        frames=60, seed=21, participant=3))  # fmt: skip
        out.append(Case("synth_foot_bar", "office", "eval/foot_bar_desk_osaka_chair",
                        kinds=("typing", "leaning_back"), frames=60, seed=23, participant=8))  # fmt: skip
        out.append(Case("synth_standing", "eval/standing_table", "eval/lb_desk_club_armchair",
                        kinds=("writing", "phone_call"), frames=60, seed=22, participant=6))  # fmt: skip
    for cap, (src, targets) in CAPTURE_SOURCES.items():
        use = targets[:1] if quick else targets
        if quick and cap == "75_17":
            continue
        for t in use:
            walk = cap == "cmu_12_01_walk"
            out.append(Case(f"{cap}_to_{t.split('/')[-1]}", src, t, capture=cap,
                            max_frames=60 if quick else None, step=4 if walk else 1,
                            target_offset=WALK_TARGET_OFFSET if walk else None))  # fmt: skip
    return out


def find_mocap(explicit: str | os.PathLike[str] | None = None) -> Path | None:
    """The folder of the CMU captures: ``explicit``, else ``$MANIPRET_MOCAP``, else
    ``../shared/data/mocap`` from the current directory or from the repository; ``None``
    when none exists."""
    cands = [explicit, os.environ.get("MANIPRET_MOCAP")]
    cands += [Path.cwd().parent / "shared" / "data" / "mocap"]
    cands += [p / "shared" / "data" / "mocap" for p in Path(__file__).resolve().parents[3:5]]
    for c in cands:
        if c and Path(c).is_dir():
            return Path(c)
    return None


def _scene_path(name: str, scenes: Path | None = None) -> Path | None:
    """The file of scene ``name``; ``eval/NAME`` is looked up in ``scenes`` when given (a
    folder of evaluation scenes), else in the package's ``data/scenes/eval/``."""
    from manipret.scene.scene import data_path

    if name in ("office", "drafting"):
        return data_path("scenes", f"{name}.json")
    head, _, rest = name.partition("/")
    if head == "eval" and scenes is not None:
        p = Path(scenes) / f"{rest}.json"
    else:
        p = data_path("scenes", *name.split("/")).with_suffix(".json")
    return p if p.exists() else None


@dataclass
class CaseResult:
    """What one case gave: the report's goals and summary, the per-goal medians over frames,
    the failing goals, wall time (s); or ``skipped`` with the reason; or ``error``: the
    retargeting raised (a failed case: every goal counts as missed)."""

    case: Case
    frames: int = 0
    seconds: float = 0.0
    goals: dict[str, dict[str, Any]] = field(default_factory=dict)
    medians: dict[str, float] = field(default_factory=dict)
    summary: dict[str, Any] = field(default_factory=dict)
    failed: list[str] = field(default_factory=list)
    skipped: str | None = None
    error: str | None = None
    result: Any = field(default=None, repr=False)

    def to_dict(self) -> dict[str, Any]:
        c = self.case
        return _clean({
            "name": c.name, "description": c.description, "source": c.source, "target": c.target,
            "capture": c.capture, "kinds": list(c.kinds), "seed": c.seed, "frames": self.frames,
            "seconds": self.seconds, "skipped": self.skipped, "error": self.error,
            "failed": self.failed,
            "goals": self.goals, "medians": self.medians, "summary": self.summary,
        })  # fmt: skip


#: Goal → the per-frame series whose median over frames the tables show.
_MEDIAN_OF = {
    "no_bone_through_furniture": "crossings",
    "penetration_depth": "penetration",
    "kept_manipulation_contacts": "contact_error_manipulation",
    "kept_support_contacts": "contact_error_support",
    "foot_sliding": "foot_slide",
    "joint_jump": "joint_jump",
}


def _load_case(case: Case, mocap: Path | None, scenes: Path | None) -> tuple[Any, Any, Any] | str:
    """(motion, source scene, target scene) of a case, or the reason it is skipped."""
    from manipret.body.motion import Motion
    from manipret.io.bvh import load_bvh
    from manipret.scene.scene import Part, Scene
    from manipret.scene.workplace import workplace_of
    from manipret.synth.poses import participants, synthesize_clip

    paths = {}
    for role, name in (("source", case.source), ("target", case.target)):
        p = _scene_path(name, scenes)
        if p is None:
            where = scenes or "manipret/data/scenes/eval"
            return f"{role} scene {name} is not there ({where})"
        paths[role] = p
    src, tgt = Scene.from_file(paths["source"]), Scene.from_file(paths["target"])
    if case.target_offset is not None:
        off = np.asarray(case.target_offset, dtype=np.float64)
        moved = []
        for part in tgt.parts:
            if tgt.has_auto_floor and part.name == "floor":
                continue
            tp: dict[str, Any] | None = None
            if part.task_plane is not None:
                tp = {"point": part.task_plane["point"] + off, "normal": part.task_plane["normal"]}
            moved.append(Part(part.name, part.role, part.vertices + off, part.faces, tp))
        tgt = Scene(moved, floor=tgt.floor, name=f"{tgt.name} (moved by {off.round(2).tolist()} m)")
    if case.capture:
        if mocap is None or not (mocap / f"{case.capture}.bvh").exists():
            where = mocap or "../shared/data/mocap"
            return f"capture {case.capture}.bvh is not in {where} (CMU data is never committed)"
        # Frame 0 of a CMU take is the calibration T-pose, 0.6-0.7 m from frame 1: kept, it
        # would be the source's "largest joint jump" and let the output pop 1 m a frame.
        motion = load_bvh(mocap / f"{case.capture}.bvh", scale=CMU_SCALE)[1:]
        if case.step > 1:
            motion = Motion(motion.skeleton, motion.rotations[:: case.step],
                            motion.root_positions[:: case.step], motion.fps / case.step)  # fmt: skip
        if case.max_frames and len(motion) > case.max_frames:
            motion = motion[: case.max_frames]
        return motion, src, tgt
    person = None if case.participant is None else participants(10, 0)[case.participant]
    motion, _ = synthesize_clip(
        list(case.kinds), workplace_of(src), person, frames=case.frames, fps=30.0, seed=case.seed
    )
    return motion, src, tgt


def run_case(
    case: Case,
    *,
    mocap: Path | None = None,
    scenes: Path | None = None,
    classifier: Any = None,
    generator: Any = None,
    progress: Callable[[int, int], None] | None = None,
    keep_result: bool = False,
    pictures: Path | None = None,
    solver: str = "space-time",
) -> CaseResult:
    """Run one case through :func:`manipret.retarget` and its quality report.

    pictures : a folder; when given, :func:`case_pictures` writes the case's pictures there.
    solver : :attr:`RetargetOptions.solver` (``"space-time"`` or ``"per-frame"``).
    """
    from manipret.retargeting.options import RetargetOptions
    from manipret.retargeting.pipeline import retarget

    t0 = time.perf_counter()
    loaded = _load_case(case, mocap, scenes)
    if isinstance(loaded, str):
        return CaseResult(case, skipped=loaded)
    motion, src, tgt = loaded
    try:
        res = retarget(motion, src, tgt, classifier=classifier, generator=generator,
                       progress=progress, options=RetargetOptions(solver=solver))  # fmt: skip
    except ManipretError as e:
        return CaseResult(case, frames=len(motion), seconds=time.perf_counter() - t0,
                          failed=list(GOALS), error=f"{type(e).__name__}: {e}")  # fmt: skip
    rep = res.report
    med: dict[str, float] = {}
    for goal, key in _MEDIAN_OF.items():
        s = rep.per_frame.get(key)
        if s is not None and len(s):
            v = np.asarray(s, dtype=float)
            v = v[np.isfinite(v)]
            med[goal] = float(np.median(v)) if v.size else math.nan
    if pictures is not None:
        case_pictures(case.name, res, src, tgt, Path(pictures))
    return CaseResult(
        case, frames=len(motion), seconds=time.perf_counter() - t0, goals=rep.goals(),
        medians=med, summary=rep.summary(), failed=rep.failed(),
        result=res if keep_result else None,
    )  # fmt: skip


def case_pictures(name: str, result: Any, source: Any, target: Any, folder: Path) -> list[str]:
    """Pictures of one case in ``folder``: ``NAME.png`` (+ ``_not_manipulating``,
    ``_timeline``: :func:`manipret.report.files.save_pictures`) and, when something penetrates,
    ``NAME_deepest.png``: the frame of the deepest capsule overlap from three sides, the
    overlapping and crossing bones red (:func:`manipret.report.render.render_volume`)."""
    from manipret.report import render, volume
    from manipret.report.files import save_pictures

    folder.mkdir(parents=True, exist_ok=True)
    written = save_pictures(result, source, target, folder / f"{name}.png")
    sk, pos = result.motion.skeleton, result.motion.positions()
    depth = np.asarray(result.report.per_frame.get("penetration", np.zeros(len(pos))))
    if len(depth) and depth.max() > 0:
        f = int(np.argmax(depth))
        pen = volume.capsule_penetration(sk, pos[f : f + 1], target)
        cr = volume.bone_crossings(sk, pos[f : f + 1], target)
        a, b = (pen.worst_bone or f"{sk.names[0]}>{sk.names[0]}").split(">")
        focus = 0.5 * (pos[f, sk.index(a)] + pos[f, sk.index(b)])
        path = folder / f"{name}_deepest.png"
        render.render_volume(
            path, target, pos[f], sk, focus=focus, half=0.4,
            highlight=[*pen.per_bone, *cr.per_bone],
            title=f"{name}, frame {f}: {100 * pen.max_depth:.1f} cm, {pen.worst_bone} in "
            f"{pen.worst_part} (red: bones overlapping or through furniture)",
        )  # fmt: skip
        written.append(str(path))
    return written


class _Bar:
    """A one-line progress bar over all frames of all cases, on stderr when it is a terminal."""

    def __init__(self, total: int, enabled: bool) -> None:
        self.total, self.done, self.enabled = max(1, total), 0, enabled and sys.stderr.isatty()
        self.t0, self.label = time.perf_counter(), ""

    def frame(self, base: int) -> Callable[[int, int], None]:
        def cb(done: int, total: int) -> None:
            self.show(base + done)

        return cb

    def show(self, done: int) -> None:
        self.done = done
        if not self.enabled:
            return
        pct = min(100, int(100 * done / self.total))
        bar = "#" * (pct // 4) + "-" * (25 - pct // 4)
        el = time.perf_counter() - self.t0
        sys.stderr.write(f"\reval [{bar}] {pct:3d}% {el:5.0f}s {self.label[:40]:40s}")
        sys.stderr.flush()

    def clear(self) -> None:
        if self.enabled:
            sys.stderr.write("\r" + " " * 100 + "\r")
            sys.stderr.flush()


def _expected_frames(case: Case) -> int:
    if not case.capture:
        return case.frames
    n = {"75_17": 82, "75_18": 76, "cmu_12_01_walk": 524}.get(case.capture, 100)
    n = -(-n // case.step)
    return min(n, case.max_frames or n)


_QUEUE: Any = None  # a worker's progress queue (set by _init_worker)


def _init_worker(queue: Any) -> None:
    global _QUEUE
    _QUEUE = queue


def _work(index: int, case: Case, mocap: Path | None, scenes: Path | None,
          models: tuple[str | None, str | None], pictures: Path | None,
          solver: str = "space-time") -> CaseResult:  # fmt: skip
    """One case in a worker process; progress goes to the parent through the queue."""
    clf, gen = _models(models)

    def progress(done: int, total: int) -> None:
        if _QUEUE is not None:
            _QUEUE.put((index, done))

    return run_case(case, mocap=mocap, scenes=scenes, classifier=clf, generator=gen,
                    progress=progress, pictures=pictures, solver=solver)  # fmt: skip


def _models(paths: tuple[str | None, str | None]) -> tuple[Any, Any]:
    from manipret.classify.classifier import ManipulationClassifier
    from manipret.refpose.generator import ReferencePoseGenerator

    c, g = paths
    clf = ManipulationClassifier.load(c) if c else ManipulationClassifier.default()
    gen = ReferencePoseGenerator.load(g) if g else ReferencePoseGenerator.default()
    return clf, gen


def evaluate(
    cases: Sequence[Case],
    *,
    mocap: Path | None = None,
    scenes: Path | None = None,
    models: tuple[str | None, str | None] = (None, None),
    jobs: int = 1,
    progress: bool = True,
    echo: Callable[[str], None] | None = print,
    pictures: Path | None = None,
    solver: str = "space-time",
) -> list[CaseResult]:
    """Run ``cases`` (``jobs`` worker processes; 1: in this process) and print each case's
    table through ``echo`` in case order as soon as it and all before it are done (a progress
    bar over all frames on stderr meanwhile, when ``progress`` and stderr is a terminal).

    models : paths of the classifier and generator JSON (``None``: the shipped ones).
    pictures : a folder for every case's pictures (:func:`case_pictures`), or ``None``.
    solver : the motion solver of every case (:attr:`RetargetOptions.solver`).
    """
    sizes = [_expected_frames(c) for c in cases]
    bar = _Bar(sum(sizes), progress)
    results: dict[int, CaseResult] = {}
    done_frames = [0] * len(cases)
    printed = 0

    def flush() -> None:
        nonlocal printed
        while printed in results:
            bar.clear()
            if echo is not None:
                for line in format_case(results[printed], printed + 1, len(cases)):
                    echo(line)
            printed += 1

    if jobs <= 1:
        clf, gen = _models(models)
        for k, case in enumerate(cases):
            bar.label = case.name
            base = sum(sizes[:k])
            results[k] = run_case(case, mocap=mocap, scenes=scenes, classifier=clf,
                                  generator=gen, progress=bar.frame(base),
                                  pictures=pictures, solver=solver)  # fmt: skip
            flush()
    else:
        _run_parallel(cases, sizes, (mocap, scenes, models, pictures, solver), jobs, bar, results,
                      done_frames, flush)  # fmt: skip
    bar.clear()
    return [results[k] for k in range(len(cases))]


def _run_parallel(cases: Sequence[Case], sizes: list[int], where: tuple[Any, ...], jobs: int,
                  bar: _Bar, results: dict[int, CaseResult], done_frames: list[int],
                  flush: Callable[[], None]) -> None:  # fmt: skip
    """Cases in ``jobs`` spawned worker processes; ``where`` is (mocap, scenes, models,
    pictures, solver) as for :func:`evaluate`."""
    import multiprocessing as mp
    import queue as queue_mod
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    ctx = mp.get_context("spawn")  # no forked copies of the parent's Rust objects
    q = ctx.Manager().Queue()
    # Longest cases first, so that the two workers finish together.
    order = sorted(range(len(cases)), key=lambda k: -sizes[k])
    with ProcessPoolExecutor(jobs, mp_context=ctx, initializer=_init_worker, initargs=(q,)) as ex:
        pending = {ex.submit(_work, k, cases[k], *where): k for k in order}
        while pending:
            finished, _ = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
            try:
                while True:
                    k, n = q.get_nowait()
                    done_frames[k] = n
            except queue_mod.Empty:
                pass
            for fut in finished:
                k = pending.pop(fut)
                results[k] = fut.result()
                done_frames[k] = sizes[k]
            bar.label = f"{len(results)}/{len(cases)} cases"
            bar.show(sum(done_frames))
            flush()
