"""Scripted, non-learning controllers to compare learners against (no training, no checkpoints)."""
