"""Intrinsics report (calib/report.py) from a hand-built IntrinsicsResult: no calibration is run.

Checks the five files, that the PNGs are real images of plausible size, that the page names the
camera and the rms, escapes user-controlled strings, links only existing figures, and that no
temporary file is left behind; and that a result without diagnostics still gives a valid page.
"""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from calib.intrinsics import IntrinsicsResult, coverage_fraction
from calib.report import write_intrinsics_report
from rigtools.camera import Camera
from rigtools.errors import InputError

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
EXPECTED = {"residuals.png", "coverage.png", "per_view.png", "uncertainty.png", "index.html"}
EVIL = '<script>alert("x")</script> & rms > 3'


def _result(*, diagnostics: bool = True) -> IntrinsicsResult:
    rng = np.random.default_rng(7)
    K = np.array([[600.0, 0.0, 319.5], [0.0, 601.0, 239.5], [0.0, 0.0, 1.0]])
    cam = Camera(640, 480, "opencv", K, np.array([-0.1, 0.05, 0.001, -0.0005, 0.0]))
    names = ["img_003.png", "img_000.png", "img_$2$.png", "img_001.png"]
    uv, res, rms = {}, {}, {}
    for i, n in enumerate(names):
        g = np.stack(np.meshgrid(np.linspace(40 + 30 * i, 400 + 40 * i, 8), np.linspace(30 + 20 * i, 300 + 30 * i, 6)),
                     axis=-1).reshape(-1, 2)
        r = rng.normal(0, 0.2 + 0.05 * i, size=g.shape)
        uv[n], res[n] = g, r
        rms[n] = float(np.sqrt(np.mean(np.sum(r**2, axis=1))))
    allr = np.concatenate(list(res.values()))
    names_p = ["fx", "fy", "cx", "cy", "dist0", "dist1", "dist2", "dist3"]
    cov = np.diag([0.5, 0.4, 0.3, 0.3, 1e-6, 4e-6, 1e-8, 1e-8])
    unc = cv = None
    if diagnostics:
        gw, gh = 32, 24
        yy, xx = np.mgrid[0:gh, 0:gw]
        unc = 0.05 + 0.01 * np.hypot(xx - gw / 2, yy - gh / 2)
        unc[0, 0] = np.nan
        diff = 0.02 + 0.002 * (xx + yy) + np.abs(rng.normal(0, 0.002, size=(gh, gw)))   # smooth, like a real one
        cv = {"median_px": float(np.median(diff)), "p95_px": float(np.percentile(diff, 95)),
              "max_px": float(diff.max()), "map_px": diff}
    return IntrinsicsResult(
        camera=cam, distortion_terms=("k1", "k2", "p1", "p2"), param_names=names_p, covariance=cov,
        rms_px=float(np.sqrt(np.mean(np.sum(allr**2, axis=1)))), per_view_rms_px=rms, views_used=sorted(names),
        views_rejected={"img_bad.png": EVIL, "img_few.png": "only 5 corners (needs 8)"},
        corners_rejected={"img_001.png": 2, "img_<b>.png": 1},
        T_cam_board={n: np.eye(4) for n in names}, residuals_px=res, observed_uv=uv,
        coverage_fraction=coverage_fraction(list(uv.values()), 640, 480),
        selection=[{"distortion": ["k1"], "heldout_rms_px": 0.9},
                   {"distortion": ["k1", "k2"], "heldout_rms_px": 0.41},
                   {"distortion": ["k1", "k2", "p1", "p2"], "heldout_rms_px": 0.30},
                   {"distortion": ["k1", "k2", "p1", "p2", "k3"], "heldout_rms_px": 0.299}],
        uncertainty_px=unc, cross_validation=cv)


def _check_folder(out: Path, page: Path, result: IntrinsicsResult) -> str:
    assert page == out / "index.html"
    assert {p.name for p in out.iterdir()} == EXPECTED          # nothing else: no temporaries left
    for name in EXPECTED - {"index.html"}:
        data = (out / name).read_bytes()
        assert data[:8] == PNG_SIGNATURE, name
        img = cv2.imread(str(out / name))
        assert img is not None, name
        h, w = img.shape[:2]
        assert 150 <= h <= 4000 and 300 <= w <= 6000, (name, img.shape)
    text = page.read_text(encoding="utf-8")
    assert text.startswith("<!DOCTYPE html>")
    srcs = re.findall(r'<img\s+src="([^"]+)"', text)
    assert srcs, "no figures linked"
    for src in srcs:
        assert "/" not in src and not src.startswith(("http:", "https:", "data:"))
        assert (out / src).is_file(), src
    assert not re.search(r"<(link|script)\b", text)             # self-contained, and nothing injected
    assert "cam_front&lt;1&gt;" in text and "cam_front<1>" not in text
    assert f"{result.rms_px:.3f} px" in text
    return text


def test_report_writes_five_files_and_escapes(tmp_path):
    result = _result()
    out = tmp_path / "a" / "report"          # parents are created
    page = write_intrinsics_report(result, out, camera_name="cam_front<1>",
                                   images_not_found={"img_blank.png": "no AprilGrid tags <found>"})
    text = _check_folder(out, page, result)
    assert "<script>" not in text and html_escaped(EVIL) in text
    assert "no AprilGrid tags &lt;found&gt;" in text and "img_&lt;b&gt;.png" in text
    assert "img_$2$.png" in text                                # drawn by matplotlib without mathtext errors
    srcs = re.findall(r'<img\s+src="([^"]+)"', text)
    assert set(srcs) == EXPECTED - {"index.html"}
    # K, distortion and std
    assert "600.0000" in text and "0.707" in text and "-0.1" in text   # fx, std(fx) = sqrt(0.5), k1
    # model selection: the chosen row is marked
    chosen = re.findall(r'<tr class="chosen">(.*?)</tr>', text, flags=re.S)
    assert len(chosen) == 1 and "k1, k2, p1, p2" in chosen[0] and "k3" not in chosen[0]
    cv = result.cross_validation
    assert f"{cv['median_px']:.3f} px" in text and f"{cv['p95_px']:.3f} px" in text
    assert f"{100 * result.coverage_fraction:.1f}%" in text
    assert "not computed" not in text
    # a second run over the same folder replaces the files, still without leftovers
    page2 = write_intrinsics_report(result, out, camera_name="cam_front<1>", images_not_found={}, title="T & U")
    assert {p.name for p in out.iterdir()} == EXPECTED
    assert "<title>T &amp; U</title>" in page2.read_text(encoding="utf-8")


def test_report_without_diagnostics(tmp_path):
    """No uncertainty map and no cross-validation: uncertainty.png is a placeholder, the page says so."""
    result = _result(diagnostics=False)
    result.selection = []
    page = write_intrinsics_report(result, tmp_path, camera_name="cam_front<1>", images_not_found={})
    text = _check_folder(tmp_path, page, result)
    assert "not computed" in text
    assert "no model selection was run" in text
    placeholder = cv2.imread(str(tmp_path / "uncertainty.png"))
    assert placeholder.shape[1] < 1000                          # the small text-only figure


def test_report_refuses_a_file_as_folder(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(InputError):
        write_intrinsics_report(_result(diagnostics=False), f, camera_name="c", images_not_found={})


def html_escaped(s: str) -> str:
    import html
    return html.escape(s, quote=True)
