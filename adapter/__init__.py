"""adapter: the geometry-conditioned reward-model adapter built on rigtools. Never imports calib."""
