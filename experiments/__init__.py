"""Training, evaluation against the paper's baselines, and calibration-error sweeps."""
