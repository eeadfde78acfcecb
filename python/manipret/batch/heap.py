"""The C heap's free memory handed back to the system between the parts of a streamed clip.

Why: measured on a streamed 20,000-frame clip (chunks of 300 frames; glibc 2.36), the memory
in use did not grow from part to part (``mallinfo2().uordblks`` 52.0 → 52.1 MiB, Python
objects traced by :mod:`tracemalloc` flat at 1.5 MiB over 10 parts of a 1,200-frame clip), yet
the resident set grew by 9–10 MiB a part: the free bytes *inside* the heap grew by as much
(41 → 49 → 59 MiB). Each chunk allocates and frees arrays of a few MiB (its solve's per-frame
tables, the whole clip's joint positions for the stance detection); once glibc has freed one
large block it raises its mmap threshold (up to 32 MiB), so later arrays of that size come
from the heap instead of their own mappings, and a small block left alive above them keeps
the heap from shrinking when they are freed. ``malloc_trim(0)`` returns every free page of the
heap to the system (``madvise``), wherever it lies: after each part the resident set is then
what is in use (143 → 150 → 152 MiB instead of 180 → 189 → 199 MiB over the first three parts
of that clip, side by side). Without it the climb slows as the heap reaches its high-water
mark (a second run: 194 → 197 → 199 → 200 MiB): retention, not a leak.

Only glibc has ``malloc_trim``; elsewhere :func:`release_free_memory` does nothing and says so.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys
from typing import Any

__all__ = ["release_free_memory"]

_LIBC: list[Any] = []  # [the loaded libc, or None where there is no malloc_trim]


def _libc() -> Any:
    if not _LIBC:
        lib = None
        if sys.platform.startswith("linux"):
            try:
                cand = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
                if hasattr(cand, "malloc_trim"):
                    cand.malloc_trim.argtypes = [ctypes.c_size_t]
                    cand.malloc_trim.restype = ctypes.c_int
                    lib = cand
            except OSError:
                lib = None
        _LIBC.append(lib)
    return _LIBC[0]


def release_free_memory() -> bool:
    """Hand the C heap's free pages back to the system (glibc ``malloc_trim(0)``; about a
    millisecond for a heap of 100 MiB). Returns True where it ran (glibc), False where the C
    library has no such call (nothing is done there)."""
    lib = _libc()
    if lib is None:
        return False
    lib.malloc_trim(0)
    return True
