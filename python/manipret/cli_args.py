"""Argument checks of the ``manipret`` command line: option types, output paths, scene
names, all checked before the work starts; a failure is a :class:`UsageError` (exit code 2)."""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from manipret.errors import ManipretError

__all__ = ["UsageError", "Outputs", "Progress", "check_outputs", "check_scene_arg"]


class UsageError(ManipretError):
    """A bad option value found before the work starts (exit code 2)."""


@dataclass(frozen=True)
class Outputs:
    """Where a retargeting result goes (None: not written) and the BVH's metres per unit."""

    bvh: Path | None = None
    report: Path | None = None
    glb: Path | None = None
    render: Path | None = None
    bvh_scale: float = 1.0

    @classmethod
    def of(
        cls,
        bvh: str | None,
        report: str | None,
        glb: str | None,
        render: str | None,
        bvh_scale: float | None,
    ) -> Outputs:
        """From option values (None or "" = not written; ``bvh_scale`` None = metres)."""

        def path(v: str | None) -> Path | None:
            return Path(v) if v else None

        scale = 1.0 if bvh_scale is None else bvh_scale
        return cls(path(bvh), path(report), path(glb), path(render), scale)

    def paths(self) -> list[Path]:
        return [p for p in (self.bvh, self.report, self.glb, self.render) if p is not None]


class Progress:
    """A one-line progress bar on stderr (silent when stderr is not a terminal and ``quiet``)."""

    def __init__(self, label: str, total: int, enabled: bool = True) -> None:
        self.label, self.total, self.enabled = label, max(1, total), enabled and sys.stderr.isatty()
        self.t0 = time.perf_counter()
        self._last = -1

    def __call__(self, done: int, total: int | None = None) -> None:
        if not self.enabled:
            return
        total = total or self.total
        pct = int(100 * done / max(1, total))
        if pct == self._last and done < total:
            return
        self._last = pct
        bar = "#" * (pct // 4) + "-" * (25 - pct // 4)
        el = time.perf_counter() - self.t0
        sys.stderr.write(f"\r{self.label} [{bar}] {done}/{total} {el:5.1f}s")
        if done >= total:
            sys.stderr.write("\n")
        sys.stderr.flush()


def bundled_names() -> list[str]:
    from manipret.scene.scene import bundled_scene_names

    return bundled_scene_names()


def _is(test: str, path: Path) -> bool:
    """``path.is_file()``/``is_dir()``, False for names the OS refuses (too long, NUL bytes)."""
    try:
        return bool(getattr(path, test)())
    except (OSError, ValueError):
        return False


def _name_problem(path: Path) -> str | None:
    """Why the OS would refuse ``path`` as a name (NUL byte, a part over 255 bytes), or None."""
    if "\0" in str(path):
        return "a file name cannot hold a NUL byte"
    if any(len(os.fsencode(part)) > 255 for part in path.parts):
        return "a name in the path is over 255 bytes"
    return None


def check_scene_arg(value: str, what: str) -> None:
    """A scene option names an existing file or a bundled scene (else UsageError)."""
    if _is("is_file", Path(value)) or value in bundled_names():
        return
    raise UsageError(
        f"{what}: {value!r} is neither a scene file nor a bundled scene "
        f"({', '.join(bundled_names())})"
    )


def check_out_folder(out: Path) -> None:
    """``--out`` is a folder or can be made in an existing one (UsageError otherwise)."""
    problem = _name_problem(out)
    if problem:
        raise UsageError(f"--out: {problem}")
    if _is("is_file", out):
        raise UsageError(f"--out: {str(out)!r} is a file, not a folder")
    if not _is("is_dir", out) and not _is("is_dir", out.parent):
        raise UsageError(f"--out: the folder {str(out.parent)!r} does not exist")


def check_outputs(**paths: str | Path | None) -> None:
    """Each output's folder exists and the output is not a folder (UsageError otherwise);
    what a killed earlier run left in those folders is cleaned up (:func:`clean_stale`)."""
    from manipret.io.atomic import clean_stale

    for opt, value in paths.items():
        if value is None:
            continue
        p, flag = Path(value), "--" + opt.replace("_", "-")
        problem = _name_problem(p)
        if problem:
            raise UsageError(f"{flag}: {problem}")
        if _is("is_dir", p):
            raise UsageError(f"{flag}: {str(p)!r} is a folder; give a file name")
        if not _is("is_dir", p.parent):
            raise UsageError(f"{flag}: the folder {str(p.parent)!r} does not exist")
        clean_stale(p.parent)


def number(kind: type, low: float, *, strict: bool = True) -> Callable[[str], float]:
    """An argparse type: a ``kind`` number above ``low`` (at least ``low`` if not strict)."""

    def parse(text: str) -> float:
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{text!r} is not {'an integer' if kind is int else 'a number'}"
            ) from None
        if not (np.isfinite(v) and (v > low if strict else v >= low)):
            raise argparse.ArgumentTypeError(f"{text}: must be {'>' if strict else '>='} {low:g}")
        return v

    parse.__name__ = kind.__name__  # argparse names the type in its messages
    return parse


def kinds(text: str) -> list[str]:
    """``--kind``: a comma-separated list of interaction types, no empty entries."""
    kinds = [k.strip() for k in text.split(",")]
    if any(not k for k in kinds):
        raise argparse.ArgumentTypeError(f"{text!r}: an empty entry in the list")
    return kinds


def version() -> str:
    from manipret._core import __version__

    return f"manipret {__version__}"
