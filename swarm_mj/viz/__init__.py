"""Figures (plots.py) and episode videos (video.py) for evaluation outputs."""
