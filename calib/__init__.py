"""calib: calibration procedures (intrinsics, hand-eye) built on rigtools. Never imports adapter."""
