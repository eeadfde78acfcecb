"""Shapes the tests build scenes from (``pythonpath = ["tests"]`` in pyproject.toml makes
this importable as ``testkit`` from every test directory)."""

from __future__ import annotations

import numpy as np
import trimesh


def box_mesh(lo, hi) -> trimesh.Trimesh:
    """An axis-aligned box between corners ``lo`` and ``hi`` (each 3 floats, m)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    m = trimesh.creation.box(extents=hi - lo)
    m.apply_translation((lo + hi) / 2)
    return m
