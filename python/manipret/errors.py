"""The exceptions of manipret.

Every error manipret raises is a :class:`ManipretError`. Errors caused by wrong input
(a malformed file, a bad shape, an unknown name) also subclass :class:`ValueError`, so
``except ValueError`` keeps working for callers who do not know manipret.
"""

from __future__ import annotations

__all__ = [
    "ManipretError",
    "InputError",
    "BvhError",
    "SceneError",
    "ModelError",
    "SkeletonError",
]


class ManipretError(Exception):
    """Base class of every error raised by manipret."""


class InputError(ManipretError, ValueError):
    """The caller's input is wrong: shape, dtype, value or name."""


class SkeletonError(InputError):
    """A skeleton is malformed, or lacks a semantic role the method needs."""


class BvhError(InputError):
    """A BVH file cannot be read; the message names the file, the line and the problem."""


class SceneError(InputError):
    """A scene, a part or a mesh is unusable; the message names the file, part and field."""


class ModelError(InputError):
    """A model file is tampered with, of another format version, or inconsistent."""
