"""BVH (Biovision Hierarchy) files: :func:`load_bvh` and :func:`save_bvh`.

What is read and how it maps onto :class:`~manipret.Motion`:

* **Joints** in file order (a depth-first pre-order, parents before children). Every
  ``End Site`` becomes a joint of its own with ``skeleton.end_sites[j] = True`` and no channels,
  named ``"<Parent>_End"`` (``"<Parent>_End2"``… if that name is taken); BVH stores no name for
  it, so a saved skeleton's end-site names come back in this form.
* **Channels**: any subset and order of ``Xposition Yposition Zposition Xrotation Yrotation
  Zrotation`` per joint. Rotation channels compose left to right in file order
  (``Zrotation Yrotation Xrotation`` means ``R = Rz · Ry · Rx``, see :mod:`manipret.body.rotations`),
  angles in degrees. Each joint's channel list is kept in ``skeleton.channels`` so that
  :func:`save_bvh` writes the same layout back.
* **Position channels replace the joint's OFFSET** for that frame (components that have no
  channel keep the OFFSET value). For the root this gives ``motion.root_positions`` and the
  root's skeleton offset is then zero; for any other joint the per-frame local offsets go to
  ``motion.joint_offsets`` ``(F, J, 3)`` (``None`` when no non-root joint has position
  channels), while ``skeleton.offsets`` keeps the file's OFFSET as the rest offset.
  ``skeleton.forward`` uses the rest offsets; :meth:`Motion.positions` uses ``joint_offsets``.
* **Units**: every length is multiplied by ``scale``. ``scale=None`` means 1.0, i.e. the file is
  taken to be in metres; a :class:`UserWarning` says so when the rest skeleton is then taller
  than 3 m or shorter than 0.3 m. CMU files need ``scale=0.056444``; centimetre files ``0.01``.
* **Frame rate**: ``fps = 1 / Frame Time``, snapped to the nearest integer when within 1e-4
  relative (CMU's ``.0083333`` is 120 fps).
* Line endings LF, CRLF or CR; tabs, blank lines and trailing spaces anywhere; braces on their
  own line or at the end of a ``ROOT``/``JOINT``/``End Site`` line.

Anything else raises :class:`~manipret.BvhError` naming the file, the line and the problem;
no partial Motion is ever returned.
"""

from __future__ import annotations

import os
import re
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from manipret.body.motion import Motion
from manipret.body.roles import REQUIRED_ROLES, find_roles
from manipret.body.rotations import quat_multiply, quat_normalize
from manipret.body.skeleton import Skeleton
from manipret.constants import FPS_RANGE, MAX_COORDINATE
from manipret.errors import BvhError, InputError

__all__ = [
    "load_bvh",
    "save_bvh",
    "CHANNEL_NAMES",
    "MAX_FRAMES",
    "MAX_JOINTS",
    "MAX_DEPTH",
    "MAX_SAMPLES",
    "MAX_LENGTH",
]

#: The six channel names BVH knows (case as written; matched case-insensitively on read).
CHANNEL_NAMES: tuple[str, ...] = (
    "Xposition",
    "Yposition",
    "Zposition",
    "Xrotation",
    "Yrotation",
    "Zrotation",
)
_CANON = {c.lower(): c for c in CHANNEL_NAMES}
_AXIS = {"X": 0, "Y": 1, "Z": 2}

#: A Frames count above this is refused before anything is allocated (about 2.3 days at 120 fps).
MAX_FRAMES = 24_000_000

#: More joints (End Sites included) than this are refused while the HIERARCHY is read.
MAX_JOINTS = 10_000

#: A joint nested deeper than this (the root is at depth 0) is refused.
MAX_DEPTH = 1_000

#: ``Frames × joints`` above this is refused before the motion arrays are allocated (the
#: float32 rotations then stay under 512 MiB: 2 hours at 120 fps for a 38-joint CMU rig).
MAX_SAMPLES = 2**25

#: Largest length (metres, after ``scale``) an OFFSET or a position channel may have.
MAX_LENGTH = MAX_COORDINATE


_DEFAULT_ROOT = ("Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation")
_DEFAULT_JOINT = ("Zrotation", "Yrotation", "Xrotation")
_NUM_RE = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$")


@dataclass
class _Node:
    name: str
    parent: int
    line: int
    end_site: bool
    offset: tuple[float, float, float] | None = None
    offset_line: int = 0
    channels: tuple[str, ...] | None = None
    children: list[int] = field(default_factory=list)


class _Parser:
    """Line-based reader of the HIERARCHY section; every error names ``file:line``."""

    def __init__(self, source: str, lines: list[str]) -> None:
        self.source = source
        self.lines = lines
        self.names: set[str] = set()
        self.depth: list[int] = []  # per node, 0 for the root

    def fail(self, line: int, problem: str) -> BvhError:
        return BvhError(f"{self.source}:{line}: {problem}")

    def number(self, tok: str, line: int, what: str) -> float:
        if not _NUM_RE.match(tok) or not np.isfinite(float(tok)):
            raise self.fail(line, f"{what}: {tok!r} is not a (finite) number")
        if abs(float(tok)) > 1e30:
            raise self.fail(line, f"{what}: {tok!r} is out of range (|x| > 1e30)")
        return float(tok)

    def statements(self) -> tuple[list[tuple[int, list[str]]], int]:
        """Statements of the hierarchy (braces split lines) and the index of the MOTION line."""
        out: list[tuple[int, list[str]]] = []
        for i, raw in enumerate(self.lines):
            toks = raw.split()
            if not toks:
                continue
            if toks[0].upper() == "MOTION":
                if len(toks) > 1:
                    raise self.fail(i + 1, f"unexpected {' '.join(toks[1:])!r} after MOTION")
                return out, i
            cur: list[str] = []
            for t in toks:
                if t in ("{", "}"):
                    if cur:
                        out.append((i + 1, cur))
                    out.append((i + 1, [t]))
                    cur = []
                else:
                    cur.append(t)
            if cur:
                out.append((i + 1, cur))
        last = out[-1][0] if out else 1
        raise self.fail(last, "no MOTION section (file ends inside or after the HIERARCHY)")

    def hierarchy(self) -> tuple[list[_Node], int]:
        stmts, motion_index = self.statements()
        if not stmts or stmts[0][1][0].upper() != "HIERARCHY" or len(stmts[0][1]) != 1:
            line = stmts[0][0] if stmts else 1
            raise self.fail(line, "the file must start with HIERARCHY")
        nodes: list[_Node] = []
        stack: list[int] = []  # open nodes (their "{" was read)
        pending: int | None = None  # node declared, waiting for its "{"
        root_closed = False
        for line, st in stmts[1:]:
            key = st[0]
            ukey = key.upper()
            if pending is not None:
                if st != ["{"]:
                    raise self.fail(
                        line, f"expected '{{' after {nodes[pending].name!r}, got {key!r}"
                    )
                stack.append(pending)
                pending = None
                continue
            if root_closed:
                if ukey == "ROOT":
                    raise self.fail(line, "a second ROOT: only one skeleton per file is supported")
                raise self.fail(line, f"unexpected {key!r} after the root joint was closed")
            if ukey in ("ROOT", "JOINT"):
                if ukey == "ROOT" and (nodes or stack):
                    raise self.fail(line, "ROOT inside a joint (missing '}'?)")
                if ukey == "JOINT" and not stack:
                    raise self.fail(line, "JOINT outside the ROOT (missing ROOT or extra '}')")
                if stack and nodes[stack[-1]].end_site:
                    raise self.fail(line, "an End Site cannot have child joints (missing '}'?)")
                if len(st) < 2:
                    raise self.fail(line, f"{key} without a joint name")
                parent = stack[-1] if stack else -1
                self._add(nodes, _Node(" ".join(st[1:]), parent, line, False))
                pending = len(nodes) - 1
            elif ukey == "END":
                if len(st) != 2 or st[1].upper() != "SITE":
                    raise self.fail(line, f"expected 'End Site', got {' '.join(st)!r}")
                if not stack:
                    raise self.fail(line, "End Site outside the ROOT")
                parent = stack[-1]
                if nodes[parent].end_site:
                    raise self.fail(line, "an End Site inside an End Site (missing '}'?)")
                self._add(nodes, _Node(self._end_name(nodes, parent), parent, line, True))
                pending = len(nodes) - 1
            elif ukey == "OFFSET":
                node = self._open(stack, nodes, line, key)
                if node.offset is not None:
                    raise self.fail(line, f"a second OFFSET for {node.name!r}")
                if len(st) != 4:
                    raise self.fail(line, f"OFFSET needs 3 numbers, got {len(st) - 1}")
                x, y, z = (self.number(t, line, "OFFSET") for t in st[1:])
                node.offset = (x, y, z)
                node.offset_line = line
            elif ukey == "CHANNELS":
                node = self._open(stack, nodes, line, key)
                node.channels = self._channels(node, st, line)
            elif key == "}":
                if not stack:
                    raise self.fail(line, "'}' without a matching '{'")
                node = nodes[stack.pop()]
                if node.offset is None:
                    raise self.fail(line, f"joint {node.name!r} (line {node.line}) has no OFFSET")
                if not stack:
                    root_closed = True
            elif key == "{":
                raise self.fail(line, "'{' without a ROOT, JOINT or End Site before it")
            else:
                raise self.fail(line, f"unexpected {' '.join(st)!r} in the HIERARCHY")
        if pending is not None or stack:
            name = nodes[pending if pending is not None else stack[-1]].name
            raise self.fail(
                motion_index + 1, f"MOTION before joint {name!r} was closed (missing '}}')"
            )
        if not nodes:
            raise self.fail(motion_index + 1, "the HIERARCHY has no ROOT")
        return nodes, motion_index

    def _open(self, stack: list[int], nodes: list[_Node], line: int, key: str) -> _Node:
        if not stack:
            raise self.fail(line, f"{key} outside any joint")
        return nodes[stack[-1]]

    def _add(self, nodes: list[_Node], node: _Node) -> None:
        if node.name in self.names:
            raise self.fail(node.line, f"duplicate joint name {node.name!r}")
        if len(nodes) >= MAX_JOINTS:
            raise self.fail(node.line, f"more than {MAX_JOINTS} joints (End Sites included)")
        depth = self.depth[node.parent] + 1 if node.parent >= 0 else 0
        if depth > MAX_DEPTH:
            raise self.fail(node.line, f"joints nested more than {MAX_DEPTH} deep")
        if node.parent >= 0:
            nodes[node.parent].children.append(len(nodes))
        nodes.append(node)
        self.names.add(node.name)
        self.depth.append(depth)

    def _end_name(self, nodes: list[_Node], parent: int) -> str:
        base = f"{nodes[parent].name}_End"
        name, k = base, 1
        while name in self.names:
            k += 1
            name = f"{base}{k}"
        return name

    def _channels(self, node: _Node, st: list[str], line: int) -> tuple[str, ...]:
        if node.end_site:
            raise self.fail(line, "an End Site has no CHANNELS")
        if node.channels is not None:
            raise self.fail(line, f"a second CHANNELS line for {node.name!r}")
        if len(st) < 2 or not re.fullmatch(r"[0-9]+", st[1]):
            got = st[1] if len(st) > 1 else "nothing"
            raise self.fail(line, f"CHANNELS must be followed by a count, got {got!r}")
        n = int(st[1])
        names = st[2:]
        if n > 6 or len(names) != n:
            raise self.fail(
                line, f"CHANNELS {n} for {node.name!r} lists {len(names)} channel names"
            )
        out = []
        for c in names:
            if c.lower() not in _CANON:
                raise self.fail(
                    line, f"unknown channel name {c!r} (known: {', '.join(CHANNEL_NAMES)})"
                )
            out.append(_CANON[c.lower()])
        if len(set(out)) != len(out):
            raise self.fail(line, f"a channel is listed twice for {node.name!r}: {' '.join(names)}")
        return tuple(out)


def _header(parser: _Parser, lines: list[str], start: int) -> tuple[int, float, int]:
    """``(frames, frame_time, first_data_line_index)`` after the MOTION line."""
    i = start + 1
    found: dict[str, tuple[str, int]] = {}
    patterns = {
        "frames": re.compile(r"^\s*Frames\s*:\s*(.*?)\s*$", re.I),
        "time": re.compile(r"^\s*Frame\s+Time\s*:\s*(.*?)\s*$", re.I),
    }
    for key in ("frames", "time"):
        while i < len(lines) and not lines[i].strip():
            i += 1
        if i >= len(lines):
            raise parser.fail(len(lines), "file ends before 'Frames:' and 'Frame Time:'")
        m = patterns[key].match(lines[i])
        if not m:
            want = "Frames: <count>" if key == "frames" else "Frame Time: <seconds>"
            raise parser.fail(i + 1, f"expected {want!r}, got {lines[i].strip()!r}")
        found[key] = (m.group(1), i + 1)
        i += 1
    tok, line = found["frames"]
    if not re.fullmatch(r"\+?\d+", tok):
        raise parser.fail(line, f"Frames: {tok!r} is not a whole number of frames")
    frames = int(tok)
    if frames < 1:
        raise parser.fail(line, f"Frames: {frames}: a motion needs at least one frame")
    if frames > MAX_FRAMES:
        raise parser.fail(line, f"Frames: {frames} is absurd (more than {MAX_FRAMES})")
    tok, line = found["time"]
    ft = parser.number(tok, line, "Frame Time")
    lo, hi = FPS_RANGE
    if not (1.0 / hi <= ft <= 1.0 / lo):
        raise parser.fail(
            line,
            f"Frame Time: {tok} must be a positive number of seconds, {1.0 / hi:g} to {1.0 / lo:g} "
            f"({lo:g} to {hi:g} frames per second)",
        )
    return frames, ft, i


def _data(
    parser: _Parser, lines: list[str], start: int, frames: int, n_channels: int
) -> NDArray[np.float64]:
    """The ``(frames, n_channels)`` table of channel values, parsed by NumPy in one go."""
    rows: list[list[str]] = []
    numbers: list[int] = []
    for i in range(start, len(lines)):
        toks = lines[i].split()
        if toks:
            if len(toks) != n_channels:
                if len(rows) == frames:
                    raise parser.fail(
                        i + 1, f"more frame lines than 'Frames: {frames}' (extra data)"
                    )
                raise parser.fail(
                    i + 1,
                    f"frame {len(rows)} has {len(toks)} values, expected {n_channels} "
                    "(the channel count of the HIERARCHY)",
                )
            rows.append(toks)
            numbers.append(i + 1)
    if n_channels == 0:
        return np.zeros((frames, 0))
    if len(rows) < frames:
        raise parser.fail(
            len(lines), f"truncated MOTION: 'Frames: {frames}' but only {len(rows)} frame lines"
        )
    if len(rows) > frames:
        raise parser.fail(numbers[frames], f"more frame lines than 'Frames: {frames}' (extra data)")
    flat = [t for r in rows for t in r]
    try:
        values = np.array(flat, dtype=np.float64).reshape(frames, n_channels)
    except ValueError:
        values = None
    if values is None or not np.isfinite(values).all():
        for r, toks in enumerate(rows):  # slow path, only to name the culprit
            for t in toks:
                if not _NUM_RE.match(t) or not np.isfinite(float(t)):
                    raise parser.fail(
                        numbers[r], f"frame {r}: {t!r} is not a (finite) number"
                    ) from None
        raise parser.fail(numbers[0], "frame values are not all finite numbers")
    return values


def _compose(degrees: NDArray[np.float64], axes: str) -> NDArray[np.float32]:
    """float32 unit quaternions (``w >= 0``) of Euler ``degrees (F, n)`` about ``axes`` (left
    to right). The reader and the writer's read-back check share it, so they agree bit for bit."""
    q = None
    for i, a in enumerate(axes):
        half = 0.5 * np.deg2rad(degrees[:, i])
        r = np.zeros((len(half), 4))
        r[:, _AXIS[a]] = np.sin(half)
        r[:, 3] = np.cos(half)
        q = r if q is None else quat_multiply(q, r)
    assert q is not None
    return quat_normalize(q).astype(np.float32)


def load_bvh(
    path: str | os.PathLike[str],
    scale: float | None = None,
    *,
    roles: Mapping[str, str] | None = None,
    require_roles: bool = True,
    stature: float | None = None,
) -> Motion:
    """Read a BVH file into a :class:`~manipret.Motion` (metres, xyzw; see the module doc).

    Parameters
    ----------
    path : the ``.bvh`` file.
    scale : metres per file unit (CMU: ``0.056444``, centimetres: ``0.01``); ``None`` = 1.0.
    roles : ``{role: joint_name}`` overrides for :func:`manipret.body.roles.find_roles`.
    require_roles : when true (default) a skeleton lacking a role the method needs raises
        :class:`~manipret.SkeletonError` listing them; false keeps whatever roles were found
        (for non-human rigs).
    stature : the performer's standing height, metres (:meth:`Skeleton.with_stature`);
        ``None`` = estimated from the rest pose (:attr:`Skeleton.stature`).

    Returns a Motion: ``rotations (F, J, 4) float32`` (identity for end sites),
    ``root_positions (F, 3) float32`` metres, ``fps``, and ``joint_offsets (F, J, 3)`` when
    non-root joints carry position channels.

    Raises :class:`~manipret.BvhError` for an unreadable or malformed file (the message names
    the file, the line and the problem) and :class:`~manipret.SkeletonError` for missing roles.
    """
    source = os.fspath(path)
    if scale is not None and not (np.isfinite(scale) and scale > 0):
        raise BvhError(f"{source}: scale must be a positive number, got {scale!r}")
    check_stature(source, stature)
    try:
        raw = Path(source).read_bytes()
    except OSError as e:
        raise BvhError(f"{source}: cannot read the file: {e.strerror or e}") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        text = raw.decode("latin-1")
    lines = text.splitlines()
    parser = _Parser(source, lines)
    nodes, motion_index = parser.hierarchy()
    frames, frame_time, data_start = _header(parser, lines, motion_index)
    n_channels = sum(len(n.channels or ()) for n in nodes)
    if n_channels == 0:
        raise parser.fail(
            motion_index + 1, "no joint has CHANNELS: the file holds no motion to read"
        )
    if frames * len(nodes) > MAX_SAMPLES:
        raise parser.fail(
            motion_index + 2,
            f"Frames: {frames} × {len(nodes)} joints is more than {MAX_SAMPLES} joint samples",
        )
    values = _data(parser, lines, data_start, frames, n_channels)
    s = 1.0 if scale is None else float(scale)
    _check_lengths(parser, nodes, values, s, data_start, lines)
    try:
        motion = _build(source, nodes, values, frames, frame_time, scale, roles, require_roles)
    except InputError as e:  # Skeleton/Motion checks: say which file
        raise type(e)(f"{source}: {e}") from None
    return with_stature(motion, stature)


#: Statures (m) a performer may be given: a toddler to the tallest people measured.
STATURE_RANGE = (0.5, 2.8)


def check_stature(source: str, stature: float | None) -> None:
    """Raise :class:`~manipret.BvhError` naming ``source`` unless ``stature`` is ``None`` or a
    number of metres within :data:`STATURE_RANGE`."""
    if stature is None:
        return
    lo, hi = STATURE_RANGE
    if not (isinstance(stature, (int, float)) and np.isfinite(stature) and lo <= stature <= hi):
        raise BvhError(f"{source}: stature must be {lo:g}-{hi:g} m, got {stature!r}")


def with_stature(motion: Motion, stature: float | None) -> Motion:
    """``motion`` with its skeleton's stature set (unchanged when ``stature`` is ``None``)."""
    if stature is None:
        return motion
    return Motion(motion.skeleton.with_stature(stature), motion.rotations, motion.root_positions,
                  motion.fps, motion.joint_offsets)  # fmt: skip


def _check_lengths(
    parser: _Parser,
    nodes: list[_Node],
    values: NDArray[np.float64],
    s: float,
    data_start: int,
    lines: list[str],
) -> None:
    """Refuse OFFSETs and position channels longer than :data:`MAX_LENGTH` metres."""
    for n in nodes:
        assert n.offset is not None
        if max(abs(x) for x in n.offset) * s > MAX_LENGTH:
            raise parser.fail(
                n.offset_line, f"OFFSET of {n.name!r} is over {MAX_LENGTH:g} m (× scale {s:g})"
            )
    cols = [c.endswith("position") for n in nodes for c in (n.channels or ())]
    if any(cols):
        big = np.abs(values[:, np.array(cols)]).max(axis=1) * s > MAX_LENGTH
        if big.any():
            r = int(np.flatnonzero(big)[0])
            raise parser.fail(
                _frame_line(lines, data_start, r),
                f"frame {r}: a position channel is over {MAX_LENGTH:g} m (× scale {s:g})",
            )


def _frame_line(lines: list[str], start: int, frame: int) -> int:
    """1-based line number of data frame ``frame`` (blank lines skipped)."""
    seen = -1
    for i in range(start, len(lines)):
        if lines[i].strip():
            seen += 1
            if seen == frame:
                return i + 1
    return len(lines)


def _build(
    source: str,
    nodes: list[_Node],
    values: NDArray[np.float64],
    frames: int,
    frame_time: float,
    scale: float | None,
    roles: Mapping[str, str] | None,
    require_roles: bool,
) -> Motion:
    s = 1.0 if scale is None else float(scale)
    j = len(nodes)
    offsets = np.array([n.offset for n in nodes], dtype=np.float64) * s
    quats = np.zeros((frames, j, 4), dtype=np.float32)
    quats[..., 3] = 1.0
    root_positions = np.zeros((frames, 3), dtype=np.float32)
    moved = [any(c.endswith("position") for c in (n.channels or ())) for n in nodes]
    joint_offsets = None
    if any(moved[1:]):
        joint_offsets = np.empty((frames, j, 3), dtype=np.float32)
        joint_offsets[:] = offsets.astype(np.float32)
    col = 0
    for k, node in enumerate(nodes):
        axes, cols = "", []
        local = np.broadcast_to(offsets[k], (frames, 3)).copy() if moved[k] else None
        for c in node.channels or ():
            if c.endswith("position"):
                assert local is not None
                local[:, _AXIS[c[0]]] = values[:, col] * s
            else:
                axes += c[0]
                cols.append(col)
            col += 1
        if axes:
            quats[:, k] = _compose(values[:, cols], axes)
        if local is not None and k == 0:
            root_positions[:] = local
        elif local is not None and joint_offsets is not None:
            joint_offsets[:, k] = local
    if moved[0]:
        offsets[0] = 0.0
        if joint_offsets is not None:
            joint_offsets[:, 0] = 0.0

    names = [n.name for n in nodes]
    found = find_roles(names, roles, required=REQUIRED_ROLES if require_roles else ())
    skeleton = Skeleton(
        names,
        [n.parent for n in nodes],
        offsets,
        end_sites=[n.end_site for n in nodes],
        roles=found,
        channels=[n.channels or () for n in nodes],
        find=False,
    )
    fps = 1.0 / frame_time
    if abs(fps - round(fps)) <= 1e-4 * fps:
        fps = float(round(fps))
    height = _rest_height(skeleton)
    if scale is None and not (0.3 <= height <= 3.0):
        warnings.warn(
            f"{source}: the rest skeleton is {height:.3g} units tall; load_bvh took them as "
            "metres (scale=None). Pass scale= (CMU: 0.056444, centimetres: 0.01) if not.",
            UserWarning,
            stacklevel=3,
        )
    return Motion(skeleton, quats, root_positions, fps, joint_offsets=joint_offsets)


def _rest_height(skeleton: Skeleton) -> float:
    pos = skeleton.forward(skeleton.rest_rotations(), np.zeros(3, dtype=np.float32))
    return float(pos[:, 1].max() - pos[:, 1].min())


# The writer lives in its own module; it is part of this one's API.
from manipret.io.bvh_write import save_bvh  # noqa: E402
