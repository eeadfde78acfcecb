"""Synthetic labelled poses and clips for training and tests (12 interaction types)."""
