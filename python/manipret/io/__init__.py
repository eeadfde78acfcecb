"""Files: BVH, glTF/GLB, model files, atomic writes."""
