"""A motion: a skeleton and per-frame local rotations and root positions."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from manipret.body.rotations import quat_rotate
from manipret.body.skeleton import Skeleton
from manipret.checks import positive_number, real_array
from manipret.constants import FPS_RANGE
from manipret.errors import InputError

__all__ = ["Motion"]


@dataclass
class Motion:
    """A skeletal motion of F frames.

    Attributes
    ----------
    skeleton : the :class:`Skeleton`; ``skeleton.names`` and ``skeleton.parents`` give the
        joint order of every array below.
    rotations : (F, J, 4) float32, local joint rotations, xyzw.
    root_positions : (F, 3) float32, root joint position per frame, metres.
    fps : frames per second.
    joint_offsets : optional (F, J, 3) float32, per-frame local offsets of every joint from its
        parent, metres, replacing ``skeleton.offsets`` frame by frame (BVH position channels on
        non-root joints); ``None`` (the usual case) means ``skeleton.offsets`` in every frame.
        :meth:`positions` honours it; ``skeleton.forward`` does not.
    """

    skeleton: Skeleton
    rotations: NDArray[np.float32]
    root_positions: NDArray[np.float32]
    fps: float = 30.0
    joint_offsets: NDArray[np.float32] | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.skeleton, Skeleton):
            raise InputError(
                f"Motion: skeleton: expected a Skeleton, got {type(self.skeleton).__name__}"
            )
        self.rotations = np.ascontiguousarray(real_array(self.rotations, "Motion: rotations"))
        self.root_positions = np.ascontiguousarray(
            real_array(self.root_positions, "Motion: root_positions")
        )
        j = len(self.skeleton)
        if self.rotations.ndim == 2:
            self.rotations = self.rotations[None]
        if self.root_positions.ndim == 1:
            self.root_positions = self.root_positions[None]
        f = self.rotations.shape[0]
        if self.rotations.shape != (f, j, 4) or self.root_positions.shape != (f, 3):
            raise InputError(
                f"Motion: rotations {self.rotations.shape} and root_positions "
                f"{self.root_positions.shape}; expected ({f}, {j}, 4) and ({f}, 3)"
            )
        if not (np.isfinite(self.rotations).all() and np.isfinite(self.root_positions).all()):
            raise InputError("Motion: rotations or root_positions contain NaN or Inf")
        if self.joint_offsets is not None:
            self.joint_offsets = np.ascontiguousarray(
                real_array(self.joint_offsets, "Motion: joint_offsets")
            )
            if self.joint_offsets.ndim == 2:
                self.joint_offsets = self.joint_offsets[None]
            if self.joint_offsets.shape != (f, j, 3):
                raise InputError(
                    f"Motion: joint_offsets {self.joint_offsets.shape}; expected ({f}, {j}, 3)"
                )
            if not np.isfinite(self.joint_offsets).all():
                raise InputError("Motion: joint_offsets contain NaN or Inf")
        lo, hi = FPS_RANGE
        self.fps = positive_number(self.fps, "Motion: fps", lo, hi, allow_lo=True)

    def __len__(self) -> int:
        return int(self.rotations.shape[0])

    @property
    def n_frames(self) -> int:
        return len(self)

    def positions(self) -> NDArray[np.float32]:
        """World joint positions ``(F, J, 3)`` float32, metres (with ``joint_offsets`` if set)."""
        if self.joint_offsets is None:
            return self.skeleton.forward(self.rotations, self.root_positions)
        _, glob = self.skeleton.forward(self.rotations, self.root_positions, with_globals=True)
        # Per-frame offsets: p_j = p_parent + G_parent · offset_j(frame), in NumPy.
        pos = np.zeros(self.joint_offsets.shape, dtype=np.float64)
        pos[:, 0] = self.root_positions + self.joint_offsets[:, 0]
        for k in range(1, len(self.skeleton)):
            p = int(self.skeleton.parents[k])
            pos[:, k] = pos[:, p] + quat_rotate(glob[:, p], self.joint_offsets[:, k])
        return pos.astype(np.float32)

    def __getitem__(self, index: slice | int) -> Motion:
        """Frames ``index`` as a new Motion (an int gives a one-frame motion)."""
        if isinstance(index, int):
            index = slice(index, index + 1 if index != -1 else None)
        jo = None if self.joint_offsets is None else self.joint_offsets[index]
        return Motion(
            self.skeleton, self.rotations[index], self.root_positions[index], self.fps, jo
        )

    @classmethod
    def from_pose(
        cls, skeleton: Skeleton, rotations: NDArray, root_position: NDArray, fps: float = 30.0
    ) -> Motion:
        """A one-frame motion from ``rotations (J, 4)`` and ``root_position (3,)``."""
        return cls(
            skeleton, np.asarray(rotations)[None], np.asarray(root_position).reshape(1, 3), fps
        )
