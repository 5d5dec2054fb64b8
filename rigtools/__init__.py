"""rigtools: the shared vocabulary of anyviewmeter.

Transforms (``T_a_b`` maps points in frame b to frame a), camera models (OpenCV convention),
rig files, robot kinematics, Plücker rays and calibration-noise injection. No calibration
procedures and no model code live here; ``calib`` and ``adapter`` build on this package.
See CONVENTIONS.md for frames, pixel origin, units and shapes.
"""

__version__ = "0.1.0"
