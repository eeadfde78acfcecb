"""What a batch has done, kept in OUT_DIR so that a rerun resumes: :class:`BatchState`.

* ``OUT_DIR/<name>.bvh`` and ``OUT_DIR/<name>.report.json`` — each clip's outputs, written
  atomically (:func:`manipret.io.atomic.atomic_write`) before its record;
* ``OUT_DIR/manifest.journal.jsonl`` — one JSON record per finished (or failed) clip, appended
  and fsynced as results arrive; a torn last line (the client killed mid-write) is ignored;
* ``OUT_DIR/manifest.json`` — the journal folded in, written atomically at the end of a run
  (then the journal is removed; replaying it again would give the same records);
* ``OUT_DIR/.manipret-batch.lock`` — held (``flock``) while a run writes, so that a second run
  into the same OUT_DIR stops at once instead of mixing records.

A record: ``name``, ``status`` (``done``/``failed``), ``input_hash`` (see
:func:`manipret.batch.jobs.input_hash`), ``error``, ``outputs`` (``{"bvh": path, "report":
path}`` relative to OUT_DIR), ``sha256`` of each output, ``frames``, ``seconds``, ``worker``,
``summary``, ``goals``, ``passed``; a clip retargeted in chunks (:mod:`manipret.batch.chunks`)
also has ``chunks`` (their frame ranges), ``chunk_workers`` and ``chunks_resumed`` (chunks a
previous run had finished). A clip counts as done on a rerun only when its record is
``done`` with the same input hash and both outputs are there with the recorded hashes; anything
else (changed inputs or options, a failure, a deleted or damaged output) is done again.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
from pathlib import Path
from typing import IO, Any

from manipret.errors import InputError
from manipret.io.atomic import atomic_write

__all__ = ["BatchState", "MANIFEST", "JOURNAL", "SUMMARY"]

MANIFEST = "manifest.json"
JOURNAL = "manifest.journal.jsonl"
SUMMARY = "summary.json"
LOCK = ".manipret-batch.lock"
FORMAT = 1


def _lock(path: Path) -> IO[Any]:
    """An exclusive lock on ``path`` for this process (two runs into one OUT_DIR would mix
    their journals); InputError when another run holds it."""
    fh = open(path, "a")  # noqa: SIM115 - held until close()
    try:
        import fcntl
    except ImportError:  # not POSIX: no lock
        return fh
    try:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        fh.close()
        raise InputError(f"{path.parent}: another manipret batch is writing into it") from None
    return fh


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


class BatchState:
    """The records of one OUT_DIR (see the module doc); only the client writes them."""

    def __init__(self, out: str | os.PathLike[str]) -> None:
        self.out = Path(out)
        self.out.mkdir(parents=True, exist_ok=True)
        self._lock = _lock(self.out / LOCK)
        self.records: dict[str, dict[str, Any]] = {}
        self._load()
        self._journal = open(self.out / JOURNAL, "a", encoding="utf-8")  # noqa: SIM115

    def _load(self) -> None:
        mpath = self.out / MANIFEST
        if mpath.exists():
            try:
                doc = json.loads(mpath.read_text(encoding="utf-8"))
                clips = doc["clips"]
                if doc.get("format") != FORMAT or not isinstance(clips, dict):
                    raise ValueError("unknown format")
            except (OSError, ValueError, KeyError, TypeError) as e:
                raise InputError(
                    f"{mpath}: not a manipret batch manifest ({e}); move it away or choose another --out"
                ) from None
            self.records.update(clips)
        jpath = self.out / JOURNAL
        if jpath.exists():
            for line in jpath.read_text(encoding="utf-8").splitlines():
                with contextlib.suppress(ValueError):  # a torn last line: that clip is redone
                    rec = json.loads(line)
                    if isinstance(rec, dict) and isinstance(rec.get("name"), str):
                        self.records[rec["name"]] = rec

    def is_done(self, name: str, input_hash: str) -> bool:
        """The clip's record is ``done`` for these inputs and its outputs are intact."""
        rec = self.records.get(name)
        if not rec or rec.get("status") != "done" or rec.get("input_hash") != input_hash:
            return False
        for what, rel in rec.get("outputs", {}).items():
            p = self.out / rel
            try:
                if _sha(p.read_bytes()) != rec["sha256"][what]:
                    return False
            except (OSError, KeyError):
                return False
        return bool(rec.get("outputs"))

    def outputs_of(self, name: str) -> dict[str, str]:
        """Output paths of clip ``name``, relative to OUT_DIR."""
        return {"bvh": f"{name}.bvh", "report": f"{name}.report.json"}

    def record(self, result: dict[str, Any]) -> dict[str, Any]:
        """Write a task's outputs (when done) atomically, then append its record; returns it."""
        name = result["name"]
        rec: dict[str, Any] = {
            k: result.get(k)
            for k in ("name", "status", "input_hash", "error", "frames", "seconds", "worker")
        }
        if result["status"] == "done":
            outs = self.outputs_of(name)
            hashes: dict[str, str] = {}
            for what, rel in outs.items():
                path = self.out / rel
                path.parent.mkdir(parents=True, exist_ok=True)
                with atomic_write(path, "wb") as fh:
                    fh.write(result[what])
                hashes[what] = _sha(result[what])
            rec.update(outputs=outs, sha256=hashes)
            rec.update(summary=result["summary"], goals=result["goals"], passed=result["passed"])
            for k in ("chunks", "chunk_workers", "chunks_resumed"):  # a clip done in chunks
                if k in result:
                    rec[k] = result[k]
        line = json.dumps(rec, allow_nan=False, sort_keys=True)
        self._journal.write(line + "\n")
        self._journal.flush()
        os.fsync(self._journal.fileno())
        self.records[name] = rec
        return rec

    def close(self) -> None:
        """Fold the journal into ``manifest.json`` (atomically) and remove the journal."""
        if self._journal.closed:
            return
        self._journal.close()
        doc = {"format": FORMAT, "clips": dict(sorted(self.records.items()))}
        with atomic_write(self.out / MANIFEST, "w") as fh:
            json.dump(doc, fh, indent=1, allow_nan=False)
            fh.write("\n")
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.out / JOURNAL)
        self._lock.close()  # releases the lock

    def __enter__(self) -> BatchState:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
