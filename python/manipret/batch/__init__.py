"""Retarget whole motion libraries on ``dask.distributed``, resumably (``manipret batch``).

``manipret.batch.run(clips, out, source=..., target=...)`` retargets every clip of a folder
(or of a manifest that pairs each clip with its own scenes) into OUT_DIR, one Dask task per
clip (or per overlapping chunk of a long clip, stitched back: :mod:`manipret.batch.chunks`),
on a local cluster of processes or an existing cluster (``scheduler=``). Scenes (with their
BVH trees), models and correspondences are built once per worker. OUT_DIR keeps a
manifest of what is done with a hash of each clip's inputs and options: a rerun skips it and
redoes what changed or failed. See :mod:`manipret.batch.runner`.
"""

from __future__ import annotations

from manipret.batch.jobs import ClipJob, jobs_from_dir, jobs_from_manifest
from manipret.batch.runner import BatchResult, run
from manipret.batch.summary import summarize, table

__all__ = [
    "run",
    "BatchResult",
    "ClipJob",
    "jobs_from_dir",
    "jobs_from_manifest",
    "summarize",
    "table",
]
