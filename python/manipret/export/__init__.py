"""Exporters of motions and scenes to formats other tools open (glTF binary)."""

from __future__ import annotations

from .gltf import ROLE_COLOURS, build_gltf, save_glb

__all__ = ["ROLE_COLOURS", "build_gltf", "save_glb"]
