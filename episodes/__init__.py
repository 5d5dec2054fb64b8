"""Datasets: simulated multi-camera episodes with state-derived progress, real-robot imports,
camera batteries, clips, splits and the loader used by training and evaluation."""
