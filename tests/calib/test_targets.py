import numpy as np
import pytest

from calib.targets import AprilGrid, Charuco, Checkerboard, load_target, target_from_dict
from rigtools.errors import InputError

# the first 36h11 codes of Kalibr's kalibr_create_target_pdf (the AprilTags C++ table)
KALIBR_36H11 = [0xD5D628584, 0xD97F18B49, 0xDD280910E, 0xE479E9C98]


def kalibr_printed_bits(code):
    """Kalibr's drawing: black where bit (6 i + j) is 0, then rot90(., 2); row 0 at the top."""
    M = np.array([[0 if code & (1 << (6 * i + j)) else 1 for j in range(6)] for i in range(6)])
    return np.rot90(M, 2)


def test_aprilgrid_tags_look_like_kalibr_prints():
    g = AprilGrid(2, 2, 0.05, 0.3)
    bits = g.tag_bits()                                   # 1 white, row 0 at the top
    for tag, code in enumerate(KALIBR_36H11):
        black = 1 - bits[tag]
        assert black[:2].all() and black[-2:].all() and black[:, :2].all() and black[:, -2:].all()
        assert np.array_equal(black[2:8, 2:8], kalibr_printed_bits(code))


def test_aprilgrid_point_layout_is_kalibrs():
    g = AprilGrid(6, 5, 0.04, 0.25)
    P = g.object_points()
    assert P.shape == (120, 3)
    pitch = 0.04 * 1.25
    for tag in (0, 7, 29):
        r, c = divmod(tag, 6)
        ll, lr, ur, ul = P[g.corner_ids(np.array([tag]))[0]]
        assert np.allclose(ll[:2], [c * pitch, r * pitch])
        assert np.allclose(lr - ll, [0.04, 0, 0]) and np.allclose(ul - ll, [0, 0.04, 0])
        assert np.allclose(ur - ll, [0.04, 0.04, 0])
    # the analytic pattern: a tag's outer border is black, the gaps white, the crossings black
    assert g.intensity(np.array([[0.001, 0.001], [0.04 + 0.005, 0.02], [0.045, 0.045]])).tolist() == [0, 1, 0]


def test_checkerboard_and_charuco_points():
    cb = Checkerboard(4, 3, 0.02, 0.025)
    P = cb.object_points()
    assert np.allclose(P[5], [1 * 0.02, 1 * 0.025, 0])
    assert cb.intensity(np.array([[-0.01, -0.01], [0.01, -0.01]])).tolist() == [0, 1]
    ch = Charuco(5, 4, 0.04, 0.03, "DICT_4X4_50")
    assert ch.object_points().shape == (12, 3)
    assert np.allclose(ch.object_points()[0], [0.04, 0.04, 0])


@pytest.mark.parametrize("data, key", [
    ({"target_type": "checkerboard", "targetCols": 6, "targetRows": 7, "rowSpacingMeters": 0.06}, "colSpacingMeters"),
    ({"target_type": "checkerboard", "targetCols": 6.5, "targetRows": 7, "rowSpacingMeters": 0.06,
      "colSpacingMeters": 0.06}, "targetCols"),
    ({"target_type": "aprilgrid", "tagCols": 6, "tagRows": 6, "tagSize": -0.088, "tagSpacing": 0.3}, "tagSize"),
    ({"target_type": "charuco", "squaresX": 5, "squaresY": 7, "squareSize": 0.04, "markerSize": 0.05,
      "dictionary": "DICT_5X5_100"}, "markerSize"),
    ({"target_type": "charuco", "squaresX": 5, "squaresY": 7, "squareSize": 0.04, "markerSize": 0.03,
      "dictionary": "DICT_9X9_1"}, "dictionary"),
    ({"target_type": "circlegrid"}, "target_type"),
])
def test_bad_target_files(data, key):
    with pytest.raises(InputError, match=f"key '{key}'") as err:
        target_from_dict(data, source="t.yaml")
    assert "t.yaml" in str(err.value)


def test_load_target_file(tmp_path):
    p = tmp_path / "april.yaml"
    p.write_text("target_type: 'aprilgrid'\ntagCols: 6\ntagRows: 6\ntagSize: 0.088\ntagSpacing: 0.3\n")
    assert load_target(p) == AprilGrid(6, 6, 0.088, 0.3)
    with pytest.raises(InputError, match="not found"):
        load_target(tmp_path / "none.yaml")
