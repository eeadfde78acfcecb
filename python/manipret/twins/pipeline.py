"""The whole pipeline on the NumPy twins: the parity oracle and the benchmark baseline of
:func:`manipret.retarget` (the design card's pure-Python reference).

:func:`retarget_reference` runs :func:`manipret.retarget` itself, step for step, with every
call into the Rust core — FK, scene queries, manipulation features, the SVM, the generator's
MLP, the relationship descriptors, the prioritised IK and the whole-motion solve — replaced
by its twin (:func:`manipret.kernels.reference`, :mod:`manipret.twins.kernels`). Nothing of
the pipeline is written twice: only the kernels differ.

What a scene keeps in :meth:`~manipret.Scene.cached` (its task plane, support regions,
sample points, task cells, the correspondence of a scene pair) is derived from its geometry
once, by whichever kernels ran first; pass scene objects that have not been used yet for a
reference run from scratch (``fresh_scenes=True`` copies them).
"""

from __future__ import annotations

from typing import Any

from manipret.body.motion import Motion
from manipret.kernels import reference
from manipret.retargeting.options import RetargetOptions
from manipret.scene.scene import Part, Scene

__all__ = ["retarget_reference", "fresh_copy"]


def fresh_copy(scene: Scene) -> Scene:
    """A new Scene of the same parts (new Part objects over the same arrays), roles, floor
    and name, with nothing cached."""
    auto = scene._auto_floor  # the floor part the scene adds for its floor height
    parts = [
        Part(p.name, p.role, p.vertices, p.faces, task_plane=dict(p.task_plane or {}) or None)
        for p in scene.parts
        if not (auto and p.name == "floor")
    ]
    return Scene(parts, floor=scene.floor, name=scene.name)


def retarget_reference(
    motion: Motion,
    source: Scene,
    target: Scene,
    options: RetargetOptions | None = None,
    *,
    fresh_scenes: bool = False,
    **kwargs: Any,
):
    """:func:`manipret.retarget` (same arguments and result) with every core kernel replaced
    by its NumPy twin. Slow on purpose: seconds per frame."""
    from manipret.retargeting.pipeline import retarget

    if fresh_scenes:
        source, target = fresh_copy(source), fresh_copy(target)
    with reference():
        return retarget(motion, source, target, options=options, **kwargs)
