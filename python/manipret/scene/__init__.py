"""The furniture: scenes of parts, task plane and support regions, sample points."""
