"""Clips too long to retarget at once, streamed: :func:`retarget_stream` and
:func:`retarget_stream_to_bvh`.

A long clip is cut into the overlapping chunks of ``manipret batch``
(:func:`~manipret.batch.chunks.chunk_ranges`); chunk ``k`` is ``retarget(motion, ...,
frames=(start, end))`` of the whole clip (its targets and references are the whole clip's, see
:func:`~manipret.retargeting.pipeline.retarget`), chunks run one after the other, each held
on its first frames to the previous chunk's solution there (its ``lead``,
:func:`~manipret.batch.chunks.lead_of`), and each overlap is blended as soon as both of its chunks are solved
(:func:`~manipret.batch.seams.blend_overlap`, the contacts both chunks keep held through the
fade), so the frames come out in order, final, while only the previous chunk's overlap is kept.
The frames equal those of ``manipret batch`` with the same chunks (its stitch runs the same
blend on the same chunk results; ``tests/batch/test_stream.py``).

What is O(F) (F = the clip's frames) in memory: the input motion itself (rotations (F, J, 4)
float32, roots (F, 3)), and, while a chunk is planned, the whole clip's joint positions for the
stance detection (F, J, 3) and the input's rotations in float64 for the joints it never rotates
(``kept_joints``), both transient. Everything else (the solve, its targets, the output) is per
chunk. In time, each chunk also repeats those two O(F) passes over the whole clip: measured at
100,000 frames, 0.7 s of CPU and 206 MiB of transient peak per chunk, against about a minute
of CPU for a 1,000-frame chunk's solve (so the cost is linear up to about 1 % there).

Before each part is yielded, and again when the consumer asks for the next one, the C heap's
freed pages are handed back to the system (:func:`~manipret.batch.heap.release_free_memory`):
without it the resident set between parts climbed by 2–10 MiB a part over the first parts
(memory freed by each chunk kept inside glibc's heap, up to its high-water mark; the memory in
use was flat), with it the resident set between parts is what is in use. Measured with it
(20,000 frames in chunks of 300, ``benches/bench_long_clip.py``): the peak resident set rose
over the first four parts (199 → 218 MiB: caches, the heap's high-water mark), then by 0.26
MiB a part over the next 15, the C heap in use by 0.03 MiB a part (the per-part summaries
returned). The peak itself is one chunk's working set plus the O(F) passes above; the heap
handed back does not lower it.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from manipret.batch.chunks import (
    DEFAULT_CHUNK_FRAMES,
    blend_weights,
    chunk_ranges,
    default_overlap,
    lead_of,
)
from manipret.batch.heap import release_free_memory
from manipret.batch.seams import blend_overlap, kept_by_frame
from manipret.body.motion import Motion
from manipret.classify.classifier import ManipulationClassifier
from manipret.errors import InputError
from manipret.ik.solve import IkOptions
from manipret.io.bvh_stream import BvhWriter
from manipret.refpose.generator import ReferencePoseGenerator
from manipret.report.contacts import ContactRecord
from manipret.report.metrics import QualityReport
from manipret.retargeting.checks import check_retarget_args
from manipret.retargeting.contacts import Contact
from manipret.retargeting.options import RetargetOptions
from manipret.retargeting.pipeline import RetargetResult, retarget
from manipret.retargeting.solve import kept_joints
from manipret.scene.scene import Scene
from manipret.transfer.correspond import Correspondence

__all__ = ["StreamPart", "retarget_stream", "retarget_stream_to_bvh", "part_report"]


@dataclass
class StreamPart:
    """Final frames ``start .. start + len(rotations) - 1`` of a streamed clip.

    rotations : (n, J, 4) float32 xyzw; root_positions : (n, 3) float32 m.
    labels : (n,) bool manipulating; scores : (n,) float32 classifier decision values.
    contacts : the contact records of these frames (``frame`` numbered in the whole clip), from
    the chunk whose blend weight is the larger on each frame (as ``manipret batch`` takes them).
    chunk : index of the chunk that ends these frames; chunk_range : its (start, end) frames.
    result : that chunk's own :class:`RetargetResult` (its report measures the chunk as solved,
    before its overlaps were blended).
    """

    start: int
    rotations: NDArray[np.float32]
    root_positions: NDArray[np.float32]
    labels: NDArray[np.bool_]
    scores: NDArray[np.float32]
    contacts: list[Contact]
    chunk: int
    chunk_range: tuple[int, int]
    result: RetargetResult = field(repr=False)

    @property
    def end(self) -> int:
        return self.start + len(self.rotations)


def _owned(contacts: list[Contact], by: int, lo: int, mine: NDArray[np.bool_]) -> list[Contact]:
    """The contacts (chunk frames) renumbered by ``+ by``, of the clip frames ``f`` with
    ``lo <= f < lo + len(mine)`` and ``mine[f - lo]``."""
    out = []
    for c in contacts:
        f = c.frame + by - lo
        if 0 <= f < len(mine) and mine[f]:
            out.append(dataclasses.replace(c, frame=c.frame + by))
    return out


def retarget_stream(
    motion: Motion,
    source: Scene,
    target: Scene,
    *,
    chunk_frames: int = DEFAULT_CHUNK_FRAMES,
    overlap: int | None = None,
    classifier: ManipulationClassifier | None = None,
    generator: ReferencePoseGenerator | None = None,
    correspondence: Correspondence | None = None,
    options: RetargetOptions | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Iterator[StreamPart]:
    """Retarget ``motion`` chunk by chunk, yielding its frames in order as they are final.

    Chunks as ``manipret batch --chunk-frames`` cuts them (``chunk_frames`` frames at most,
    consecutive ones sharing at least ``overlap`` frames, default one second; a clip no longer
    than ``chunk_frames`` is one chunk and one part, ``retarget`` of the whole). Each
    :class:`StreamPart` holds the frames from the start of the previous overlap's blend (or 0)
    to the start of the next overlap; concatenated, the parts are the whole clip's retargeted
    frames. ``progress(done, total)`` is called with frames made final. Other arguments as for
    :func:`~manipret.retargeting.pipeline.retarget`. Raises InputError for bad arguments
    before any chunk is solved.
    """
    check_retarget_args(motion, source, target, options, RetargetOptions)
    n = len(motion)
    ov = default_overlap(motion.fps) if overlap is None else overlap
    for name, v in (("chunk_frames", chunk_frames), ("overlap", ov)):
        if isinstance(v, bool) or not isinstance(v, int | np.integer):
            raise InputError(f"retarget_stream: {name}: expected an int of frames, got {v!r}")
    ranges = chunk_ranges(n, int(chunk_frames), int(ov))
    opt = options or RetargetOptions()
    clf = classifier or ManipulationClassifier.default()
    gen = generator or ReferencePoseGenerator.default()
    if correspondence is None:
        from manipret.retargeting.crowd import pair_correspondence

        correspondence = pair_correspondence(source, target, opt)
    return _stream(motion, source, target, ranges, (clf, gen, correspondence), opt, progress)


def _stream(
    motion: Motion,
    source: Scene,
    target: Scene,
    ranges: list[tuple[int, int]],
    models: tuple[Any, Any, Correspondence],
    opt: RetargetOptions,
    progress: Callable[[int, int], None] | None,
) -> Iterator[StreamPart]:
    clf, gen, corr = models
    sk, n = motion.skeleton, len(motion)
    keep = kept_joints(sk, motion.rotations) if opt.keep_unassigned else ()
    ik = IkOptions(posture_weight=opt.posture_weight, fixed=keep)
    prev: tuple[RetargetResult, int, list[frozenset[str]]] | None = None  # chunk, its start
    for k, (s, e) in enumerate(ranges):
        lead = None if prev is None else lead_of(ranges, k, (prev[0].motion.rotations,
                                                             prev[0].motion.root_positions))  # fmt: skip
        res = retarget(motion, source, target, classifier=clf, generator=gen,
                       correspondence=corr, options=opt, frames=(s, e), lead=lead)  # fmt: skip
        rot, root = res.motion.rotations, res.motion.root_positions
        kept = kept_by_frame(res.contacts, 0, e - s)
        upto = ranges[k + 1][0] if k + 1 < len(ranges) else e  # this part's frames: [.., upto)
        if prev is None:
            p_rot, p_root = rot[: upto - s], root[: upto - s]
            labels, scores = res.labels[: upto - s], res.scores[: upto - s]
            contacts = _owned(res.contacts, s, s, np.ones(upto - s, dtype=bool))
        else:
            a, a_start, a_kept = prev
            m = ranges[k - 1][1] - s  # overlap length
            w = blend_weights(s, s + m)
            tail = (a.motion.rotations[s - a_start :], a.motion.root_positions[s - a_start :])
            o_rot, o_root = blend_overlap(
                w, tail, (rot[:m], root[:m]), (sk, a_kept[s - a_start :], kept[:m], ik)
            )
            later = w >= 0.5  # the owner of labels, scores and contacts (chunks.owners)
            p_rot = np.concatenate([o_rot, rot[m : upto - s]])
            p_root = np.concatenate([o_root, root[m : upto - s]])
            lab_a, sc_a = a.labels[s - a_start :], a.scores[s - a_start :]
            labels = np.concatenate([np.where(later, res.labels[:m], lab_a),
                                     res.labels[m : upto - s]])  # fmt: skip
            scores = np.concatenate([np.where(later, res.scores[:m], sc_a),
                                     res.scores[m : upto - s]]).astype(np.float32)  # fmt: skip
            mine = np.concatenate([later, np.ones(max(0, upto - s - m), dtype=bool)])
            contacts = _owned(a.contacts, a_start, s, ~later)
            contacts += _owned(res.contacts, s, s, mine)
            contacts.sort(key=lambda c: c.frame)
        start = s if prev is not None else 0
        release_free_memory()  # what the chunk freed back to the system (batch/heap.py) ...
        yield StreamPart(start, p_rot, p_root, labels, scores, contacts, k, (s, e), res)
        if progress is not None:
            progress(upto, n)
        prev = (res, s, kept)
        del res, rot, root, lead, p_rot, p_root, labels, scores, contacts
        release_free_memory()  # ... and what the consumer freed of the part (its report)


def part_report(part: StreamPart, motion: Motion, source: Scene, target: Scene) -> QualityReport:
    """The quality report of a part's final frames (blended seams included) against the same
    frames of the input ``motion``, its contacts renumbered from the part's first frame."""
    sk = motion.skeleton
    out = Motion(sk, part.rotations, part.root_positions, motion.fps)
    contacts = [dataclasses.replace(c, frame=c.frame - part.start) for c in part.contacts]
    return QualityReport.compute(
        out, source=motion[part.start : part.end], source_scene=source, target_scene=target,
        contacts=cast("list[ContactRecord]", contacts), labels=part.labels,
    )  # fmt: skip


def retarget_stream_to_bvh(
    motion: Motion,
    source: Scene,
    target: Scene,
    path: str | os.PathLike[str],
    *,
    scale: float = 1.0,
    on_part: Callable[[StreamPart, dict[str, Any]], None] | None = None,
    **kwargs: Any,
) -> list[dict[str, Any]]:
    """:func:`retarget_stream` written to the BVH file ``path`` as the parts come (``scale``
    metres per file unit), into a temporary file renamed onto ``path`` when the last frame is
    written: a failure midway (a bad chunk, Ctrl-C) leaves no output and any previous file
    untouched. Returns one summary per part, each also passed to ``on_part(part, summary)``
    before the part is dropped: ``range`` [start, end) of its frames, ``chunk`` [start, end),
    ``summary`` and ``failed`` (goals) of :func:`part_report` (the part's final frames
    measured against the input's). ``kwargs`` go to :func:`retarget_stream`."""
    parts = retarget_stream(motion, source, target, **kwargs)  # checks before any file
    out: list[dict[str, Any]] = []
    with BvhWriter(path, motion.skeleton, len(motion), motion.fps, scale=scale) as writer:
        for part in parts:
            writer.write(part.rotations, part.root_positions)
            rep = part_report(part, motion, source, target)
            doc = {"range": [part.start, part.end], "chunk": list(part.chunk_range),
                   "summary": rep.to_dict(per_frame=False)["summary"], "failed": rep.failed()}  # fmt: skip
            if on_part is not None:
                on_part(part, doc)
            out.append(doc)
    return out


def run_command(args: Any, scenes: tuple[Scene, Scene], models: tuple[Any, Any],
                progress: Callable[[int, int], None] | None) -> tuple[list[dict[str, Any]], int]:  # fmt: skip
    """``manipret retarget --chunk-frames N``: the input BVH read in blocks
    (:func:`~manipret.io.bvh_stream.load_bvh_blocks`), streamed to ``args.output`` (and the
    per-part report JSON to ``args.report``), both written as one set
    (:class:`~manipret.io.atomic.OutputSet`: nothing is written unless both are). Returns
    (the part summaries, frames)."""
    import json

    from manipret.io.atomic import OutputSet, atomic_write
    from manipret.io.bvh_stream import load_bvh_blocks

    motion = load_bvh_blocks(args.input, scale=args.bvh_scale, stature=args.stature)
    kw = dict(chunk_frames=args.chunk_frames, overlap=args.chunk_overlap,
              classifier=models[0], generator=models[1], progress=progress)  # fmt: skip
    scale = args.bvh_scale or 1.0  # metres per unit of the output, as of the input
    with OutputSet() as staged:
        bvh = staged.stage(args.output)
        parts = retarget_stream_to_bvh(motion, *scenes, bvh, scale=scale, **kw)
        if args.report:
            doc = {"streamed": True, "frames": len(motion), "chunk_frames": args.chunk_frames,
                   "parts": parts}  # fmt: skip
            with atomic_write(staged.stage(args.report), "w") as fh:
                fh.write(json.dumps(doc, indent=1, allow_nan=False) + "\n")
        staged.commit()
    return parts, len(motion)
