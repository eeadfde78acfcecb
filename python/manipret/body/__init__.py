"""The character: skeleton and FK, joint roles, motions, rotations, posture helpers, gaze."""
