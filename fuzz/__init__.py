"""Fuzzing of manipret's readers (BVH, scene, mesh, model files) and of its command-line
parser with atheris; see fuzz/README.md. ``python3 -m fuzz --help``."""
