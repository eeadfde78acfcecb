"""Atomic file writing: every output manipret writes appears whole or not at all, and a set of
outputs (:class:`OutputSet`) appears together or not at all."""

from __future__ import annotations

import contextlib
import errno
import json
import os
import re
import secrets
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

__all__ = ["atomic_write", "OutputSet", "clean_stale"]


def _read_umask() -> int:
    # os.umask can only be read by setting it; done once, at import, before any threads write.
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


_UMASK = _read_umask()


@contextlib.contextmanager
def atomic_write(
    path: str | os.PathLike[str], mode: str = "w", *, encoding: str | None = None
) -> Iterator[IO[Any]]:
    """Open a temporary file beside ``path`` for writing; on success rename it over ``path``.

    ``mode`` is ``"w"`` (text, UTF-8 unless ``encoding``) or ``"wb"``. The temporary file is
    in the same folder (so :func:`os.replace` is atomic on POSIX and Windows), flushed and
    fsynced before the rename, and removed if the block raises; ``path`` is then untouched.
    The file gets the permissions a plain ``open(path, "w")`` would give (umask applied).

    >>> with atomic_write("report.json") as f:  # doctest: +SKIP
    ...     f.write("{}")
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_write: mode must be 'w' or 'wb', got {mode!r}")
    target = Path(path)
    folder = target.parent if str(target.parent) else Path(".")
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{target.name}.", suffix=".tmp")
    try:
        if mode == "wb":
            f: IO[Any] = os.fdopen(fd, "wb")
        else:
            f = os.fdopen(fd, "w", encoding=encoding or "utf-8", newline="")
    except BaseException:
        os.close(fd)
        os.unlink(tmp)
        raise
    try:
        with f:
            # mkstemp makes the file 0600; give it what open() would have given.
            os.chmod(tmp, 0o666 & ~_UMASK)
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


# ------------------------------------------------------------------------ sets of outputs

_STAGED = re.compile(r"\.manipret-(\d+)-[0-9a-f]{8}")


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def clean_stale(folder: str | os.PathLike[str]) -> list[Path]:
    """Remove what a killed :class:`OutputSet` left in ``folder``: temporaries of a process
    that no longer runs. A journal of a set that was being renamed is completed first (the
    set then appears whole). Returns the paths removed or completed."""
    folder = Path(folder)
    done: list[Path] = []
    try:
        names = os.listdir(folder)
    except OSError:
        return done
    for name in sorted(names, key=lambda n: not n.endswith(".journal")):
        m = _STAGED.search(name)
        if m is None or _alive(int(m.group(1))):
            continue
        path = folder / name
        if name.endswith(".journal"):
            done += _roll_forward(path)
        with contextlib.suppress(OSError):
            path.unlink()
            done.append(path)
    return done


def _roll_forward(journal: Path) -> list[Path]:
    try:
        pairs = json.loads(journal.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return []
    out = []
    for tmp, final in pairs:
        if os.path.exists(tmp):
            with contextlib.suppress(OSError):
                os.replace(tmp, final)
                out.append(Path(final))
    return out


class OutputSet:
    """Outputs that appear together or not at all.

    ``stage(path)`` gives the temporary path to write ``path`` to (same folder, same suffix,
    so writers that look at the extension still work); :meth:`commit` renames every staged
    file onto its target at the end; leaving the ``with`` block without committing (an error,
    Ctrl-C) removes every temporary. The renames are journalled: if the process is killed
    while renaming, :func:`clean_stale` (run on the next start in each folder) completes
    them, and it removes the temporaries of any killed run.

    ``create`` : a folder to make for the outputs; removed again if the set is not committed
    and it was made here and is empty.
    """

    def __init__(self, create: str | os.PathLike[str] | None = None) -> None:
        self._staged: list[tuple[Path, Path]] = []
        self._token = f"manipret-{os.getpid()}-{secrets.token_hex(4)}"
        self._create = Path(create) if create is not None else None
        self._made = False
        self.committed = False

    def __enter__(self) -> OutputSet:
        if self._create is not None and not self._create.exists():
            self._create.mkdir(parents=True)
            self._made = True
        return self

    def stage(self, path: str | os.PathLike[str]) -> Path:
        """The temporary to write instead of ``path`` (whose folder must exist)."""
        final = Path(path)
        if not final.parent.is_dir():
            raise OSError(errno.ENOENT, f"output folder {str(final.parent)!r} does not exist")
        clean_stale(final.parent)
        tmp = final.with_name(f".{final.stem}.{self._token}{final.suffix}")
        self._staged.append((tmp, final))
        return tmp

    def commit(self) -> list[str]:
        """Rename every staged file onto its target; returns the targets."""
        missing = [str(f) for t, f in self._staged if not t.exists()]
        if missing:
            raise OSError(errno.ENOENT, f"outputs not written: {', '.join(missing)}")
        folders = {f.parent for _, f in self._staged}
        journals = []
        for d in folders:
            j = d / f".outputs.{self._token}.journal"
            with atomic_write(j, "w") as fh:
                json.dump([[str(t), str(f)] for t, f in self._staged], fh)
            journals.append(j)
        for tmp, final in self._staged:
            os.replace(tmp, final)
        for j in journals:
            j.unlink()
        self.committed = True
        return [str(f) for _, f in self._staged]

    def __exit__(self, *exc: object) -> None:
        if self.committed:
            return
        for tmp, _ in self._staged:
            with contextlib.suppress(OSError):
                tmp.unlink()
        if self._made and self._create is not None:
            with contextlib.suppress(OSError):
                self._create.rmdir()  # only if empty
