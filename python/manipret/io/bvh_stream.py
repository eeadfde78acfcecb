"""BVH files of long clips, read and written a block of frames at a time.

:func:`load_bvh_blocks` gives the :class:`~manipret.Motion` that
:func:`~manipret.io.bvh.load_bvh` gives (bit for bit), but parses the MOTION section a block
of frames at a time, so its peak memory is the motion's own arrays and one block of text:
``load_bvh`` holds the whole text, its lines and every number as a Python string at once
(about 0.8 GiB for 100,000 frames of a 31-joint rig). A file it cannot read is read again by
``load_bvh``, whose error names the file, the line and the problem.

:class:`BvhWriter` writes a motion's frames as they come (:meth:`BvhWriter.write`), into a
temporary file beside the output that is renamed onto it only when every frame announced in
the header was written (:meth:`BvhWriter.close`); a failure before leaves no output and any
previous file untouched. Its numbers are :func:`~manipret.io.bvh.save_bvh`'s (the shortest
that read back to the same float32), so the file reads back to the frames written.
"""

from __future__ import annotations

import contextlib
import itertools
import os
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import numpy as np

from manipret.body.motion import Motion
from manipret.body.skeleton import Skeleton
from manipret.errors import BvhError
from manipret.io.atomic import atomic_write
from manipret.io.bvh import (
    MAX_SAMPLES,
    _build,
    _check_lengths,
    _header,
    _Parser,
    check_stature,
    load_bvh,
    with_stature,
)
from manipret.io.bvh_write import _hierarchy, _layout, _rows

__all__ = ["load_bvh_blocks", "BvhWriter", "BLOCK_FRAMES"]

#: Frames parsed (and written) at a time.
BLOCK_FRAMES = 2048


def _head(fh: IO[bytes]) -> list[str]:
    """The lines up to and including ``Frame Time:`` (the rest of ``fh`` is the frames)."""
    lines: list[str] = []
    motion_seen = False
    for raw in fh:
        line = raw.decode("utf-8-sig" if not lines else "utf-8").rstrip("\r\n")
        lines.append(line)
        toks = line.split()
        if toks and toks[0].upper() == "MOTION":
            motion_seen = True
        elif motion_seen and toks and toks[0].lower() == "frame" and "time" in line.lower():
            break
    return lines


def load_bvh_blocks(
    path: str | os.PathLike[str],
    scale: float | None = None,
    *,
    block: int = BLOCK_FRAMES,
    stature: float | None = None,
) -> Motion:
    """Read a BVH file as :func:`~manipret.io.bvh.load_bvh` does (same arguments and result:
    ``rotations (F, J, 4) float32``, ``root_positions (F, 3) float32`` m, ...), parsing
    ``block`` frames at a time. The channel values are kept as an ``(F, C)`` float64 table
    until the motion is built. Errors are ``load_bvh``'s (the file is read again by it)."""
    source = os.fspath(path)
    check_stature(source, stature)
    try:
        return with_stature(_read(source, scale, block), stature)
    except (BvhError, ValueError, UnicodeDecodeError):
        return load_bvh(source, scale, stature=stature)  # raises, naming the file, line and problem
    except OSError as e:
        raise BvhError(f"{source}: cannot read the file: {e.strerror or e}") from None


def _read(source: str, scale: float | None, block: int) -> Motion:
    if scale is not None and not (np.isfinite(scale) and scale > 0):
        raise BvhError(f"{source}: scale must be a positive number, got {scale!r}")
    with open(source, "rb") as fh:
        lines = _head(fh)
        parser = _Parser(source, lines)
        nodes, motion_index = parser.hierarchy()
        frames, frame_time, data_start = _header(parser, lines, motion_index)
        n_ch = sum(len(n.channels or ()) for n in nodes)
        if n_ch == 0 or frames * len(nodes) > MAX_SAMPLES:
            raise BvhError("no channels, or too many samples")
        values = np.empty((frames, n_ch), dtype=np.float64)
        done = 0
        while True:
            chunk = [ln for ln in itertools.islice(fh, block) if ln.strip()]
            if not chunk:
                break
            if done + len(chunk) > frames:
                raise BvhError("extra data")
            flat = np.array(b" ".join(chunk).split(), dtype=np.float64)
            if flat.size != len(chunk) * n_ch or not np.isfinite(flat).all():
                raise BvhError("bad frame line")
            values[done : done + len(chunk)] = flat.reshape(len(chunk), n_ch)
            done += len(chunk)
    if done != frames:
        raise BvhError("truncated")
    s = 1.0 if scale is None else float(scale)
    _check_lengths(parser, nodes, values, s, data_start, lines)
    return _build(source, nodes, values, frames, frame_time, scale, None, True)


class BvhWriter:
    """A BVH file of ``frames`` frames of ``skeleton`` at ``fps``, written as they come.

    Channels: the layout :func:`~manipret.io.bvh.save_bvh` gives a motion of ``skeleton``
    that moves its root and turns every joint about every axis (a joint's stored channels when
    they hold three rotations, otherwise all three; the root always with positions), fixed
    before the first frame. ``scale`` is metres per file unit. Use as a context manager:
    leaving the block by an exception, or with fewer frames written than announced, removes
    the temporary file and leaves ``path`` as it was.
    """

    def __init__(self, path: str | os.PathLike[str], skeleton: Skeleton, frames: int,
                 fps: float, *, scale: float = 1.0) -> None:  # fmt: skip
        if not (np.isfinite(scale) and scale > 0):
            raise BvhError(f"{os.fspath(path)}: scale must be a positive number, got {scale!r}")
        self.path, self.skeleton, self.frames, self.scale = Path(path), skeleton, frames, scale
        self.written = 0
        # A motion that needs every channel: two frames, a moving root, every joint turned.
        rng = np.random.default_rng(0)
        q = rng.normal(size=(2, len(skeleton), 4)).astype(np.float32)
        q /= np.linalg.norm(q, axis=-1, keepdims=True)
        probe = Motion(skeleton, q, np.ones((2, 3), np.float32), fps)
        chans, as_end, children, order = _layout(probe)
        self._chans, self._order = chans, order
        self._head = _hierarchy(skeleton, chans, as_end, children, order, float(scale))
        self._head += ["MOTION", f"Frames: {frames}", f"Frame Time: {1.0 / fps:.10g}"]
        self._fps = fps
        self._ctx: contextlib.AbstractContextManager[IO[Any]] | None = None
        self._fh: IO[Any] | None = None

    def __enter__(self) -> BvhWriter:
        self._ctx = atomic_write(self.path, "wb")
        self._fh = self._ctx.__enter__()
        self._fh.write(("\n".join(self._head) + "\n").encode("utf-8"))
        return self

    def write(self, rotations: np.ndarray, root_positions: np.ndarray) -> None:
        """Append frames: ``rotations (n, J, 4)`` float32 xyzw, ``root_positions (n, 3)`` m."""
        assert self._fh is not None, "BvhWriter.write outside its with block"
        n = len(rotations)
        if self.written + n > self.frames:
            raise BvhError(f"{self.path}: more than the {self.frames} frames announced")
        part = Motion(self.skeleton, np.asarray(rotations, np.float32),
                      np.asarray(root_positions, np.float32), self._fps)  # fmt: skip
        rows = _rows(part, self._chans, self._order, float(self.scale))
        self._fh.write(("\n".join(rows) + "\n").encode("utf-8"))
        self.written += n

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:  # fmt: skip
        assert self._ctx is not None
        if kind is None and self.written != self.frames:
            exc = BvhError(f"{self.path}: {self.written} frames written of the "
                           f"{self.frames} announced")  # fmt: skip
            self._ctx.__exit__(BvhError, exc, None)
            raise exc
        self._ctx.__exit__(kind, exc, tb)
