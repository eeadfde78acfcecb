"""Long clips as several tasks: overlapping chunks, their blend, and the chunks kept on disk.

A clip longer than ``chunk_frames`` is split into ``n`` overlapping chunks of equal length
(:func:`chunk_ranges`; every overlap is at least ``overlap`` frames, by default one second);
each chunk is retargeted by one task (``manipret.retarget`` on the frames of the chunk, as if
it were a clip of its own, held at its start to the chunk before it: the lead below), and the
chunks are stitched back into one clip of the input's length (:func:`stitch`).

The lead. The whole-motion solve is not determined by its targets on every clip: from the same
plan (references, targets, roots) a chunk's solve settled on a pelvis yaw 27° from the
unchunked run's (the 200-frame clip of ``tests/batch/test_chunks.py``, frame 56; the head 30 cm
apart through the overlap, the crossfade's largest step 3.8 cm against 2.6 cm unchunked). So
chunks run in order, and chunk ``k`` is started from, and held to, chunk ``k - 1``'s solved
poses on the first half of their overlap (:func:`lead_of`, ``retarget``'s ``lead``): the
solve continues the motion before it. Half, not all of it: a chunk's last frames are solved
without the frames after them, and chunk 0's drift from the unchunked run over its last window
(up to 5 cm at its end) held over the whole overlap carried into chunk 1 (median 5.3 cm off the
unchunked run, against 1.7 cm with half; 5.9 cm started from the overlap but not held; 11 cm
neither). The first quarter of the overlap is the earlier chunk's anyway, so the crossfade
starts on equal poses.

The blend. Near its ends a chunk lacks the context the method looks at on both sides of a
frame (label smoothing and transitions, reference smoothing, the refinement's Gaussian, the
contact easing: together about half a second either side, see ``RetargetOptions``), so the
outer quarter of every overlap is taken from the chunk that does not end there, and the middle
half is a smooth crossfade, weight ``w = 3u² − 2u³`` of the later chunk (``u`` going from 0 to
1 across the middle half): root positions are interpolated linearly, every joint rotation by
slerp (shortest path). Per-frame labels, classifier scores and contact records come from the
chunk whose weight is larger (:func:`owners`). The stitched motion is then measured as a whole
(the quality report of the clip against the whole input).

Chunks are kept in ``OUT_DIR/.chunks/<input hash>/<k>.npz`` (:class:`ChunkStore`, written
atomically as each result arrives), so that a run killed mid-clip loses only the chunks in
flight: a rerun retargets only the missing ones. The clip's record in the manifest is written
when the stitched outputs are, and then its chunk folder is removed. A folder left by a clip
whose inputs changed before it was finished stays (it is named by the old input hash and
never read again); ``.chunks/`` can be deleted whenever no batch runs into OUT_DIR.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from manipret.batch.seams import blend_overlap
from manipret.body.skeleton import Skeleton
from manipret.errors import InputError
from manipret.ik.solve import IkOptions
from manipret.io.atomic import atomic_write

__all__ = [
    "DEFAULT_CHUNK_FRAMES",
    "chunk_ranges",
    "blend_weights",
    "owners",
    "stitch",
    "bvh_frames",
    "ChunkStore",
    "LongClip",
    "CHUNKS_DIR",
]

#: Default longest clip retargeted as one task: 30 s at 120 fps (the CMU rate), 2 min at 30 fps;
#: most library clips are shorter and go as one task, as they did before chunking.
DEFAULT_CHUNK_FRAMES = 3600
#: Folder of OUT_DIR that keeps the finished chunks of clips not yet stitched.
CHUNKS_DIR = ".chunks"

_HEADER = re.compile(rb"\bMOTION\s+Frames:\s*(\d+)\s+Frame\s+Time:\s*([0-9.eE+-]+)")


def chunk_ranges(frames: int, chunk_frames: int, overlap: int) -> list[tuple[int, int]]:
    """``[(start, end), ...]`` frame ranges (end exclusive) of the chunks of a clip.

    One range ``(0, frames)`` when ``frames <= chunk_frames``; otherwise the fewest chunks of
    at most ``chunk_frames`` frames each, all of one length (±0), consecutive ones overlapping
    by at least ``overlap`` frames, the first starting at 0 and the last ending at ``frames``.
    Raises InputError unless ``overlap >= 4`` and ``chunk_frames >= 3 * overlap`` (with
    shorter chunks the two overlaps of a middle chunk could meet; with these bounds they never
    do, checked for every length up to six chunks of 3–6 overlaps).
    """
    if overlap < 4 or chunk_frames < 3 * overlap:
        raise InputError(
            f"chunk_frames {chunk_frames} and chunk_overlap {overlap}: expected an overlap of "
            "at least 4 frames and chunks of at least 3 overlaps"
        )
    if frames <= chunk_frames:
        return [(0, frames)]
    n = -(-(frames - overlap) // (chunk_frames - overlap))
    length = -(-(frames + (n - 1) * overlap) // n)
    starts = [k * (frames - length) // (n - 1) for k in range(n)]
    ranges = [(s, s + length) for s in starts]
    for (_, e0), (s2, _) in zip(ranges, ranges[2:], strict=False):
        assert e0 <= s2, (frames, chunk_frames, overlap, ranges)  # overlaps never meet
    return ranges


def default_overlap(fps: float) -> int:
    """One second of frames (at least 8)."""
    return max(8, int(round(fps)))


def blend_weights(start: int, end: int) -> NDArray[np.float64]:
    """(end - start,) weights in [0, 1] of the later chunk over the overlap ``[start, end)``:
    0 on the first quarter, a smoothstep on the middle half, 1 on the last quarter."""
    n = end - start
    m = n // 4
    u = (np.arange(n, dtype=np.float64) - m + 1.0) / (n - 2 * m + 1.0)
    u = np.clip(u, 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def lead_of(
    ranges: list[tuple[int, int]],
    k: int,
    prev: tuple[NDArray[np.float32], NDArray[np.float32]],
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """The ``lead`` of chunk ``k >= 1`` (see :func:`~manipret.retargeting.pipeline.
    retarget`): chunk ``k - 1``'s solved (rotations (n, J, 4), roots (n, 3)) ``prev`` on the
    first half of their overlap, ((m // 2, J, 4), (m // 2, 3)) for an overlap of ``m`` frames
    (the module doc says why half)."""
    (s_prev, e_prev), (s, _) = ranges[k - 1], ranges[k]
    off, h = s - s_prev, (e_prev - s) // 2
    return prev[0][off : off + h], prev[1][off : off + h]


def owners(ranges: list[tuple[int, int]]) -> NDArray[np.int64]:
    """(F,) index of the chunk each frame's labels, scores and contacts come from (the chunk
    with the larger blend weight)."""
    own = np.zeros(ranges[-1][1], dtype=np.int64)
    for k in range(1, len(ranges)):
        s, _ = ranges[k]
        e_prev = ranges[k - 1][1]
        w = blend_weights(s, e_prev)
        own[s:e_prev] = np.where(w >= 0.5, k, k - 1)
        own[e_prev:] = k
    return own


def stitch(
    ranges: list[tuple[int, int]],
    rotations: list[NDArray[np.float32]],
    root_positions: list[NDArray[np.float32]],
    hold: tuple[Skeleton, list[list[frozenset[str]]], IkOptions] | None = None,
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """The chunks' motions blended into one: ``rotations[k]`` (n_k, J, 4) float32 xyzw and
    ``root_positions[k]`` (n_k, 3) float32 m of chunk ``k`` over ``ranges[k]``; returns
    ((F, J, 4) float32, (F, 3) float32). Overlaps are crossfaded (see the module doc) by
    :func:`~manipret.batch.seams.blend_overlap`; ``hold = (skeleton, kept, ik options)``, with
    ``kept[k]`` chunk ``k``'s kept contact roles per frame of its range
    (:func:`~manipret.batch.seams.kept_by_frame`), holds the contacts both chunks keep through
    each fade; without it the crossfade is plain."""
    frames = ranges[-1][1]
    j = rotations[0].shape[1]
    rot = np.zeros((frames, j, 4), dtype=np.float32)
    root = np.zeros((frames, 3), dtype=np.float32)
    s0, e0 = ranges[0]
    rot[s0:e0], root[s0:e0] = rotations[0], root_positions[0]
    for k in range(1, len(ranges)):
        s, e = ranges[k]
        s_prev, e_prev = ranges[k - 1]
        n = e_prev - s
        a = (rotations[k - 1][s - s_prev :], root_positions[k - 1][s - s_prev :])
        b = (rotations[k][:n], root_positions[k][:n])
        h = None
        if hold is not None:
            sk, kept, ik = hold
            h = (sk, kept[k - 1][s - s_prev :], kept[k][:n], ik)
        rot[s:e_prev], root[s:e_prev] = blend_overlap(blend_weights(s, e_prev), a, b, h)
        rot[e_prev:e], root[e_prev:e] = rotations[k][n:], root_positions[k][n:]
    return rot, root


def bvh_frames(path: str | os.PathLike[str]) -> tuple[int, float] | None:
    """``(frames, frame time in s)`` from a BVH file's ``MOTION`` header (read from the first
    4 MiB only), or ``None`` when it is not found there (the clip then goes as one task, whose
    loader reports what is wrong with the file)."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(4 << 20)
    except OSError:
        return None
    m = _HEADER.search(head)
    if m is None:
        return None
    try:
        frames, dt = int(m.group(1)), float(m.group(2))
    except ValueError:
        return None
    return (frames, dt) if frames > 0 and dt > 0 else None


class ChunkStore:
    """The finished chunks of one clip (one input hash) in ``OUT_DIR/.chunks/<hash>/``.

    A chunk is an ``.npz`` of ``rotations`` (n, J, 4) float32, ``root_positions`` (n, 3)
    float32, ``labels`` (n,) bool, ``scores`` (n,) float32 and ``meta`` (JSON bytes: range,
    worker, seconds, contact records with frames relative to the chunk).
    """

    ARRAYS = ("rotations", "root_positions", "labels", "scores")

    def __init__(self, out: str | os.PathLike[str], input_hash: str) -> None:
        self.dir = Path(out) / CHUNKS_DIR / input_hash[:32]

    def path(self, k: int) -> Path:
        return self.dir / f"{k:04d}.npz"

    def save(self, k: int, result: dict[str, Any]) -> None:
        """Keep chunk ``k``'s result (a ``done`` result of ``retarget_chunk``), atomically."""
        self.dir.mkdir(parents=True, exist_ok=True)
        meta = {key: result[key] for key in ("range", "worker", "seconds", "contacts")}
        buf = io.BytesIO()
        arrays = {key: np.asarray(result[key]) for key in self.ARRAYS}
        arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
        np.savez(buf, **arrays)  # type: ignore[arg-type]
        with atomic_write(self.path(k), "wb") as fh:
            fh.write(buf.getvalue())

    def load(self, k: int, expected: tuple[int, int]) -> dict[str, Any] | None:
        """Chunk ``k``'s result, or ``None`` when it is missing, unreadable or of another range."""
        try:
            with np.load(self.path(k), allow_pickle=False) as z:
                out: dict[str, Any] = {key: z[key] for key in self.ARRAYS}
                out.update(json.loads(z["meta"].tobytes().decode()))
        except (OSError, ValueError, KeyError, EOFError):
            return None
        if (
            tuple(out["range"]) != tuple(expected)
            or len(out["rotations"]) != expected[1] - expected[0]
        ):
            return None
        return dict(out, status="done", chunk=k)

    def clear(self) -> None:
        """Remove the clip's chunk folder (once its stitched outputs are recorded)."""
        shutil.rmtree(self.dir, ignore_errors=True)
        with contextlib.suppress(OSError):
            self.dir.parent.rmdir()  # only when no other clip has chunks there


@dataclass
class LongClip:
    """A long clip in progress (on the client): its chunks' results as they come, or from the
    :class:`ChunkStore` of a previous run. ``spec`` is the clip's task spec (with ``chunks``,
    its ranges); ``source``/``target`` its scene payloads; ``index`` its place in the plan."""

    index: int
    spec: dict[str, Any]
    source: Any
    target: Any
    store: ChunkStore
    parts: dict[int, dict[str, Any]] = field(default_factory=dict)
    missing: set[int] = field(default_factory=set)
    error: str | None = None
    resumed: int = 0

    @classmethod
    def start(cls, index: int, spec: dict[str, Any], s: Any, t: Any,
              out: Path) -> LongClip:  # fmt: skip
        """The clip with the chunks a previous run kept already in."""
        clip = cls(index, spec, s, t, ChunkStore(out, spec["input_hash"]))
        for k, rng in enumerate(spec["chunks"]):
            got = clip.store.load(k, tuple(rng))
            if got is None:
                clip.missing.add(k)
            else:
                clip.parts[k] = got
        clip.resumed = len(clip.parts)
        return clip

    def arrived(self, res: dict[str, Any]) -> bool:
        """Take chunk ``res["chunk"]``'s result (kept on disk when done); True when the clip
        needs no more chunks (none missing, or this one failed)."""
        k = int(res["chunk"])
        if res["status"] == "done":
            self.store.save(k, res)
            self.parts[k] = res
        elif self.error is None:
            s, e = self.spec["chunks"][k]
            self.error = f"chunk {k} (frames {s}-{e}): {res.get('error')}"
        self.missing.discard(k)
        return not self.missing or self.error is not None

    def next_chunk(self) -> int | None:
        """The chunk to retarget next: the first missing one (the one before it is in, so its
        :meth:`lead` is known); ``None`` when none is missing or a chunk failed."""
        if self.error is not None or not self.missing:
            return None
        return min(self.missing)

    def lead(self, k: int) -> tuple[NDArray[np.float32], NDArray[np.float32]] | None:
        """Chunk ``k``'s ``lead`` (:func:`lead_of` chunk ``k - 1``'s result); ``None`` for 0."""
        if k == 0:
            return None
        prev = self.parts[k - 1]
        return lead_of(self.spec["chunks"], k, (prev["rotations"], prev["root_positions"]))

    def failed(self) -> dict[str, Any]:
        """The clip's failed result (the first failed chunk's error)."""
        return {"name": self.spec["name"], "status": "failed",
                "input_hash": self.spec["input_hash"], "error": self.error}  # fmt: skip

    def finish(self, res: dict[str, Any]) -> dict[str, Any]:
        """The stitch task's result as the clip's: seconds of all its tasks, chunks resumed."""
        if res["status"] == "done":
            work = sum(float(p.get("seconds") or 0.0) for p in self.parts.values())
            res = dict(res, seconds=round(work + float(res.get("seconds") or 0.0), 4),
                       chunks_resumed=self.resumed)  # fmt: skip
        return res

    def sorted_parts(self) -> list[dict[str, Any]]:
        """The chunks' results in order (all must have arrived)."""
        return [self.parts[k] for k in range(len(self.spec["chunks"]))]
