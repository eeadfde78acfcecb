"""Step 2: the reference pose for the target task plane (MLP + FK/IK)."""
