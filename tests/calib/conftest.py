import pytest

from calib.render import RenderSettings
from calib.synthetic import synthetic_intrinsics_session
from calib.targets import AprilGrid, Charuco, Checkerboard
from rigtools.camera import Camera

TRUE_OPENCV = Camera(640, 480, "opencv", [[600.0, 0, 320.5], [0, 602.0, 239.5], [0, 0, 1]],
                     [-0.1, 0.05, 0.001, -0.0005, 0.0])
TARGETS = {
    "checkerboard": Checkerboard(9, 6, 0.03, 0.03),
    "aprilgrid": AprilGrid(6, 5, 0.03, 0.3),
    "charuco": Charuco(11, 8, 0.028, 0.018, "DICT_5X5_100"),
}
# realistic: slight defocus and sensor noise
REALISTIC = RenderSettings(supersample=2, blur_sigma_px=0.8, noise_sigma=3.0)


@pytest.fixture(scope="session")
def sessions():
    """Rendered 20-view sessions per target (cached for the whole test run)."""
    cache = {}

    def get(kind, camera=TRUE_OPENCV, n=20, seed=1, settings=REALISTIC):
        key = (kind, id(camera), n, seed, settings)
        if key not in cache:
            cache[key] = synthetic_intrinsics_session(TARGETS[kind], camera, n, seed=seed, settings=settings)
        return cache[key]

    return get
