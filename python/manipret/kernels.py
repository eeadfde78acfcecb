"""The one place where the package looks up its compute kernels.

Normally every kernel is the Rust core's (:mod:`manipret._core`). Inside
:func:`reference` the same calls go to the NumPy twins instead
(:mod:`manipret.twins.kernels`, the same API as ``manipret._core``), so the whole pipeline —
FK, IK, the whole-motion solve, scene queries, features, SVM, MLP, descriptors — runs in plain
NumPy: the parity oracle and the benchmark baseline of the core
(:func:`manipret.twins.pipeline.retarget_reference`).

The call sites ask :func:`active` for the namespace of functions and classes, and
:func:`core_of` for the kernel object of a Skeleton, Scene, Part, classifier or generator
(its Rust object as built, or, under :func:`reference`, its twin). The choice is a context
variable: it holds in the calling thread (and the contexts copied from it), not in threads
started elsewhere.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from typing import Any

from manipret import _core

__all__ = ["active", "core_of", "reference", "is_reference", "core_threads"]

_ACTIVE: ContextVar[Any] = ContextVar("manipret_kernels", default=None)


def active() -> Any:
    """The kernel namespace in use: ``manipret._core``, or the twins under :func:`reference`."""
    ns = _ACTIVE.get()
    return _core if ns is None else ns


def is_reference() -> bool:
    """Are the NumPy twins in use (inside :func:`reference`)?"""
    return _ACTIVE.get() is not None


def core_of(owner: Any, native: Any = None) -> Any:
    """The kernel object of ``owner``: ``native`` (its Rust object, default
    ``owner._core``) normally, its twin under :func:`reference`."""
    ns = _ACTIVE.get()
    if ns is None:
        return owner._core if native is None else native
    return ns.twin_of(owner)


@contextmanager
def reference() -> Iterator[None]:
    """Run the enclosed calls on the NumPy twins instead of the Rust core."""
    from manipret.twins import kernels as twin_kernels

    token = _ACTIVE.set(twin_kernels)
    try:
        yield
    finally:
        _ACTIVE.reset(token)


@contextmanager
def core_threads(threads: int | None, slot: int = 0) -> Iterator[None]:
    """Run the enclosed core calls of the calling thread on exactly ``threads`` rayon threads
    (``None``: the global pool, one thread per core; calls that pass their own ``threads``
    keep it). The setting is the calling OS thread's (threads started inside do not inherit
    it) and is restored on exit. ``threads=1`` keeps every core call on one core. The pool is
    the one of ``(threads, slot)``, shared by every thread that asks for the same pair: slot
    0 by default; a crowd's workers each take a slot of their own, so that one worker's calls
    never wait behind another's on the same pool threads. The core's kernels are
    deterministic, so results do not depend on either.

    Raises
    ------
    InputError
        ``threads`` is not a positive int or None, or ``slot`` not an int >= 0.
    """
    if threads is not None and (
        isinstance(threads, bool) or not isinstance(threads, int) or threads < 1
    ):
        from manipret.errors import InputError

        raise InputError(f"core_threads: threads: expected a positive int or None, got {threads!r}")
    if isinstance(slot, bool) or not isinstance(slot, int) or slot < 0:
        from manipret.errors import InputError

        raise InputError(f"core_threads: slot: expected an int >= 0, got {slot!r}")
    previous = _core.get_threads()
    previous_slot = _core.get_slot()
    _core.set_threads(threads, slot)
    try:
        yield
    finally:
        _core.set_threads(previous, previous_slot)
