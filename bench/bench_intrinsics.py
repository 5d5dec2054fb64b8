"""Intrinsics accuracy of ``calib`` against plain OpenCV and mrcal, on the project's own renders.

Run:  python bench/bench_intrinsics.py [--quick] [--out-json results.json] [--no-mrcal]
      python bench/bench_intrinsics.py --from-json results.json   # reprint a saved run's report
      python bench/bench_intrinsics.py --real [--realdata DIR] [--sets opencv_left,...]   # real photos
      python bench/bench_intrinsics.py --wide [--lenses a,b] [--seeds 0,1] [--views N]   # 110-120 deg lenses

``--real``: the three real sets of ``shared/realdata`` (README there). Per set, plain OpenCV
(``imread`` + ``findChessboardCorners`` + ``cornerSubPix`` 11x11, or ``CharucoDetector``, +
``calibrateCamera`` with 5 terms or k3 fixed) against ours (``calibrate_folder``: reading,
detection, refinement, rejection, selection, diagnostics), timed in the same process
(interleaved repeats, median), and the 4-fold held-out PnP rms of each (on each pipeline's own
corners, and every fit on our corners). About 1 minute.

``--wide``: 640x480 renders through ``calib.synthetic.WIDE_LENSES`` (110 and 120 degrees across,
OpenCV's rational model, the second with thin-prism terms) of a ChArUco board over the whole image,
two seeds: ours against plain ``cv2.calibrateCamera`` with CALIB_RATIONAL_MODEL, with and without
CALIB_THIN_PRISM_MODEL, and mrcal with LENSMODEL_OPENCV8 and splined stereographic models (16x12 and
8x6 knots), all on
our detected corners; the same whole-image metric. About 5 minutes.

Prints machine info and Markdown tables on stdout (progress on stderr). This is a benchmark,
not a test: it asserts nothing and only reports numbers and verdicts against the targets of the
intrinsics issue ("never worse than plain OpenCV" and "95th-percentile error at most 0.8x
OpenCV's where OpenCV overfits distortion", i.e. the central-coverage scenario).

Set-up: a true 640x480 OpenCV camera with realistic distortion; for each target type
(checkerboard 9x6 30 mm; ChArUco 9x7 squares 30/22 mm DICT_5X5_100; Kalibr AprilGrid 6x5 tags
30 mm spacing 0.3), three noise levels (blur/noise of ``RenderSettings``), two coverage
scenarios and two seeds, ``N_VIEWS`` exact renders (``calib.render``) at random board poses:

- ``full``: ``calib.synthetic.sample_board_poses`` defaults (board centres over 10-90 % of the
  image, board width 35-70 % of the image width);
- ``central``: small boards (width 30-45 % of the image) kept inside the central 60 % of the
  image in both axes (poses from ``sample_board_poses`` rejected while any target point lands
  outside that box). Nothing is observed near the image edges, which is where a 5-coefficient
  OpenCV fit (k3 free) extrapolates badly.

The poses of a (target, coverage, seed) are the same at every noise level; only the image noise
changes.

Methods (each with its own detections; images where a detector finds nothing are left out):

- ours: ``calib.detect.detect`` + ``calib.intrinsics.calibrate_intrinsics`` (default config:
  opencv model, distortion terms selected by cross-validation, diagnostics on);
- plain OpenCV: checkerboard ``findChessboardCorners`` + ``cornerSubPix`` (11x11) +
  ``calibrateCamera`` (default flags, 5 coefficients); ChArUco ``CharucoDetector.detectBoard``
  (default parameters) + ``calibrateCamera``; AprilGrid: OpenCV has no AprilGrid detector, so
  ``ArucoDetector`` (DICT_APRILTAG_36h11, ``markerBorderBits = 2``, otherwise defaults) with
  aruco corners [1, 0, 3, 2] as Kalibr's (lower-left, lower-right, upper-right, upper-left) --
  Kalibr prints each code turned by 180 degrees -- + ``calibrateCamera``;
- mrcal 2.2 (Debian package, system Python, subprocess): ``mrcal-calibrate-cameras`` with
  ``LENSMODEL_OPENCV5`` on OUR detected corners (a corners-cache vnl, full grid per image with
  ``-`` for missing corners); checkerboard and ChArUco only, because mrcal's board model is a
  uniform grid and Kalibr's AprilGrid corners are not (tag size vs gap). A missing corner is
  written ``nan nan -``: mrcal 2.2's PnP seeding keeps ``- - -`` corners as pixel (-1, -1) and
  the solve then diverges on partial views. If mrcal is missing, one ``apt-get install -y mrcal
  python3-mrcal`` is tried (3 min limit); without it the mrcal columns are skipped.

Metric: ``projection_difference(estimated, true, grid=(32, 24), fit_rotation=True)`` over the
WHOLE image (median and 95th percentile, px), plus |fx - fx_true| and |cx - cx_true|. Seconds
per image = (detection of all images + calibration) / number of images rendered.
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without install
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import cpu_model  # noqa: E402

from rigtools.camera import Camera  # noqa: E402

from calib.detect import Detection, detect  # noqa: E402
from calib.intrinsics import (IntrinsicsConfig, calibrate_intrinsics, grid_pixels, projection_difference,  # noqa: E402
                              ray_projection_difference, views_from_detections)
from calib.render import RenderSettings, project_points, render_target  # noqa: E402
from calib.synthetic import WIDE_LENSES, sample_board_poses  # noqa: E402
from calib.targets import AprilGrid, Charuco, Checkerboard, Target  # noqa: E402

TRUE_CAMERA = Camera(640, 480, "opencv", np.array([[600.0, 0.0, 320.5], [0.0, 602.0, 239.5], [0.0, 0.0, 1.0]]),
                     np.array([-0.12, 0.06, 0.0008, -0.0005, -0.01]))
TARGETS: dict[str, Target] = {
    "checkerboard": Checkerboard(cols=9, rows=6, col_spacing_m=0.03, row_spacing_m=0.03),
    "charuco": Charuco(squares_x=9, squares_y=7, square_size_m=0.03, marker_size_m=0.022, dictionary="DICT_5X5_100"),
    "aprilgrid": AprilGrid(tag_cols=6, tag_rows=5, tag_size_m=0.03, tag_spacing=0.3),
}
NOISE = {
    "low": RenderSettings(blur_sigma_px=0.5, noise_sigma=1.0),
    "mid": RenderSettings(blur_sigma_px=0.8, noise_sigma=3.0),
    "high": RenderSettings(blur_sigma_px=1.2, noise_sigma=6.0),
}
COVERAGES = ("full", "central")
SEEDS = (0, 1)
N_VIEWS = 16
CENTRAL_BOX = 0.6            # central fraction of the image (both axes) the boards must stay in
CENTRAL_FILL = (0.3, 0.45)   # board width / image width in the central scenario
GRID = (32, 24)
MIN_VIEW_POINTS = 8          # plain OpenCV: views with fewer corners are not used (as ours)
MRCAL_TOOL = "/usr/bin/mrcal-calibrate-cameras"
MRCAL_TARGETS = ("checkerboard", "charuco")
MRCAL_FOCAL_SEED = 550.0
LOAD_SAMPLES: list[float] = []     # mrcal needs a rough focal length to start; deliberately not the truth


# ---- scenes ---------------------------------------------------------------------------------

def central_poses(target: Target, camera: Camera, n: int, rng: np.random.Generator) -> list[np.ndarray]:
    """Board poses whose every target point projects inside the central ``CENTRAL_BOX`` of the image."""
    lo = (1 - CENTRAL_BOX) / 2
    umin, umax = lo * camera.width, (1 - lo) * camera.width
    vmin, vmax = lo * camera.height, (1 - lo) * camera.height
    poses: list[np.ndarray] = []
    for _ in range(2000 * n):
        if len(poses) == n:
            break
        T = sample_board_poses(target, camera, 1, rng, fill=CENTRAL_FILL, min_visible=1.0)[0]
        uv = project_points(target, camera, T)
        if np.isfinite(uv).all() and (uv[:, 0] >= umin).all() and (uv[:, 0] <= umax).all() \
                and (uv[:, 1] >= vmin).all() and (uv[:, 1] <= vmax).all():
            poses.append(T)
    if len(poses) < n:
        raise RuntimeError(f"could only place {len(poses)} of {n} central board poses")
    return poses


def scene_poses(target_name: str, coverage: str, seed: int, n: int) -> list[np.ndarray]:
    target = TARGETS[target_name]
    rng = np.random.default_rng([seed, list(TARGETS).index(target_name), COVERAGES.index(coverage)])
    if coverage == "full":
        return sample_board_poses(target, TRUE_CAMERA, n, rng)
    return central_poses(target, TRUE_CAMERA, n, rng)


def render_images(target_name: str, poses: list[np.ndarray], noise: str, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng([seed, list(TARGETS).index(target_name), 100 + list(NOISE).index(noise)])
    return [render_target(TARGETS[target_name], TRUE_CAMERA, T, settings=NOISE[noise], rng=rng) for T in poses]


# ---- metric ---------------------------------------------------------------------------------

def evaluate(camera: Camera, truth: Camera = TRUE_CAMERA) -> dict:
    d = projection_difference(camera, truth, grid=GRID, fit_rotation=True)
    return {**summarise_difference(d), "dfx_px": abs(camera.fx - truth.fx), "dcx_px": abs(camera.cx - truth.cx),
            "fx": camera.fx, "fy": camera.fy, "cx": camera.cx, "cy": camera.cy,
            "dist": [float(x) for x in camera.dist]}


def summarise_difference(d: np.ndarray) -> dict:
    """Median and 95th percentile (px) of a whole-image projection difference map. A NaN cell (the
    estimated model has no ray through that pixel: an over-fitted polynomial folding over) counts
    as infinitely wrong, so a model that gives up on the image corners cannot score better there;
    ``nan_cells`` counts them."""
    x = np.where(np.isfinite(d), d, np.inf).reshape(-1)

    def pct(q):
        with np.errstate(invalid="ignore"):
            v = float(np.percentile(x, q))
        return v if not np.isnan(v) else float("inf")          # inf - inf between two bad cells
    return {"median_px": pct(50), "p95_px": pct(95), "nan_cells": int(np.sum(~np.isfinite(d)))}


def failed(reason: str, n_views: int, seconds: float, n_images: int) -> dict:
    return {"ok": False, "reason": reason, "views": n_views, "s_per_image": seconds / n_images}


# ---- ours -----------------------------------------------------------------------------------

def run_ours(target: Target, images: list[np.ndarray], *, truth: Camera = TRUE_CAMERA,
             config: IntrinsicsConfig = IntrinsicsConfig()) -> tuple[dict, dict[str, Detection], float]:
    """Returns (result row, detections by name, detection seconds)."""
    t0 = time.perf_counter()
    dets = {}
    for k, img in enumerate(images):
        d = detect(target, img)
        if isinstance(d, Detection):
            dets[f"{k:04d}.png"] = d
    t_det = time.perf_counter() - t0
    views = views_from_detections(dets, target.object_points())
    try:
        res = calibrate_intrinsics(views, width=truth.width, height=truth.height, config=config)
    except ValueError as exc:
        return failed(str(exc), len(views), time.perf_counter() - t0, len(images)), dets, t_det
    elapsed = time.perf_counter() - t0
    row = {"ok": True, "views": len(views), "views_used": len(res.views_used), "terms": list(res.distortion_terms),
           "rms_px": res.rms_px, "s_per_image": elapsed / len(images), "s_calibration": elapsed - t_det,
           "selection": res.selection, **evaluate(res.camera, truth)}
    return row, dets, t_det


# ---- plain OpenCV ---------------------------------------------------------------------------

_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.001)


def opencv_checkerboard(target: Checkerboard, gray: np.ndarray):
    found, corners = cv2.findChessboardCorners(gray, (target.cols, target.rows), None)
    if not found:
        return None
    corners = cv2.cornerSubPix(gray, corners, (11, 11), (-1, -1), _SUBPIX_CRITERIA)
    return target.object_points(), corners.reshape(-1, 2)


def opencv_charuco(detector, target: Charuco, gray: np.ndarray):
    ch_corners, ch_ids, _, _ = detector.detectBoard(gray)
    if ch_ids is None or len(ch_ids) == 0:
        return None
    ids = ch_ids.reshape(-1)
    return target.object_points()[ids], ch_corners.reshape(-1, 2)


def aruco_aprilgrid_detector():
    params = cv2.aruco.DetectorParameters()
    params.markerBorderBits = 2
    return cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11), params)


# aruco corner k of a tag printed by Kalibr (code turned by 180 degrees) -> Kalibr corner order
ARUCO_TO_KALIBR = [1, 0, 3, 2]   # Kalibr (LL, LR, UR, UL) = aruco corners [1, 0, 3, 2]


def opencv_aprilgrid(detector, target: AprilGrid, gray: np.ndarray):
    corners, ids, _ = detector.detectMarkers(gray)
    if ids is None or len(ids) == 0:
        return None
    ids = ids.reshape(-1)
    keep = ids < target.tag_cols * target.tag_rows
    if not keep.any():
        return None
    c = np.stack([np.asarray(x).reshape(4, 2) for x in corners])[keep][:, ARUCO_TO_KALIBR]   # (T, 4, 2)
    pids = target.corner_ids(ids[keep])                                                        # (T, 4)
    return target.object_points()[pids.reshape(-1)], c.reshape(-1, 2)


def run_opencv(target_name: str, images: list[np.ndarray]) -> dict:
    target = TARGETS[target_name]
    t0 = time.perf_counter()
    if target_name == "checkerboard":
        find = lambda g: opencv_checkerboard(target, g)  # noqa: E731
    elif target_name == "charuco":
        det = cv2.aruco.CharucoDetector(target.board())
        find = lambda g: opencv_charuco(det, target, g)  # noqa: E731
    else:
        det = aruco_aprilgrid_detector()
        find = lambda g: opencv_aprilgrid(det, target, g)  # noqa: E731
    obj, img = [], []
    for gray in images:
        out = find(gray)
        if out is not None and len(out[0]) >= MIN_VIEW_POINTS:
            obj.append(out[0].astype(np.float32))
            img.append(out[1].astype(np.float32).reshape(-1, 1, 2))
    if len(obj) < 3:
        return failed(f"{len(obj)} views with >= {MIN_VIEW_POINTS} corners", len(obj),
                      time.perf_counter() - t0, len(images))
    try:
        rms, K, dist, _, _ = cv2.calibrateCamera(obj, img, (TRUE_CAMERA.width, TRUE_CAMERA.height), None, None)
    except cv2.error as exc:
        return failed(f"calibrateCamera: {str(exc).strip().splitlines()[-1]}", len(obj),
                      time.perf_counter() - t0, len(images))
    elapsed = time.perf_counter() - t0
    cam = Camera(TRUE_CAMERA.width, TRUE_CAMERA.height, "opencv", K, dist.reshape(-1)[:5])
    return {"ok": True, "views": len(obj), "rms_px": float(rms), "s_per_image": elapsed / len(images),
            **evaluate(cam)}


# ---- mrcal ----------------------------------------------------------------------------------

def _clean_env() -> dict[str, str]:
    """The environment without this virtual environment (mrcal runs on the system Python)."""
    env = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "PYTHONPATH", "PYTHONHOME")}
    venv = os.environ.get("VIRTUAL_ENV") or sys.prefix
    env["PATH"] = os.pathsep.join(p for p in env.get("PATH", "/usr/bin:/bin").split(os.pathsep)
                                  if not p.startswith(venv)) or "/usr/bin:/bin"
    return env


def mrcal_available() -> tuple[bool, str]:
    """Check for mrcal-calibrate-cameras; try ``apt-get install`` once (3 min limit) if missing."""
    def probe():
        if not Path(MRCAL_TOOL).exists():
            return False, ""
        r = subprocess.run(["/usr/bin/python3", "-c", "import mrcal"], env=_clean_env(), capture_output=True)
        if r.returncode != 0:
            return False, ""
        v = subprocess.run(["dpkg-query", "-W", "-f", "${Version}", "mrcal"], capture_output=True, text=True)
        return True, v.stdout.strip() or "?"
    ok, ver = probe()
    if ok:
        return True, ver
    if shutil.which("apt-get") is None:
        return False, "no apt-get"
    print("installing mrcal (apt-get install -y mrcal python3-mrcal) ...", file=sys.stderr, flush=True)
    try:
        subprocess.run(["apt-get", "install", "-y", "mrcal", "python3-mrcal"], env=_clean_env(),
                       capture_output=True, text=True, timeout=180)
    except subprocess.TimeoutExpired:
        return False, "apt-get install took more than 3 min"
    ok, ver = probe()
    return ok, (ver if ok else "apt-get install mrcal python3-mrcal failed")


def mrcal_grid(target: Target) -> tuple[int, int, float]:
    """(width_n, height_n, spacing) of mrcal's board model; point id = row * width_n + col."""
    if isinstance(target, Checkerboard):
        assert target.col_spacing_m == target.row_spacing_m
        return target.cols, target.rows, target.col_spacing_m
    if isinstance(target, Charuco):
        return target.squares_x - 1, target.squares_y - 1, target.square_size_m
    raise ValueError("mrcal's board model is a uniform grid; Kalibr's AprilGrid is not")


def run_mrcal(target: Target, dets: dict[str, Detection], n_images: int, t_det: float, *,
              truth: Camera = TRUE_CAMERA, lensmodel: str = "LENSMODEL_OPENCV5",
              focal: float = MRCAL_FOCAL_SEED) -> dict:
    """``mrcal-calibrate-cameras`` on our detections; an OpenCV lens model is read back as a
    Camera, any other (splined) is judged through ``mrcal.unproject`` of the same grid."""
    W, H, spacing = mrcal_grid(target)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="bench_mrcal_") as tmp:
        tmp = Path(tmp)
        lines = ["# filename x y level"]
        for k in range(n_images):
            name = f"{k:04d}.png"
            d = dets.get(name)
            if d is None:
                lines.append(f"{name} - - -")
                continue
            uv = np.full((W * H, 2), np.nan)
            uv[d.ids] = d.uv
            for x, y in uv:
                # a missing corner as "nan nan -", not "- - -": mrcal 2.2 reads "- - -" as pixel
                # (-1, -1) with weight -1, and its PnP seeding (estimate_monocular_calobject_poses_
                # Rt_tocam) drops only NaN points, so every missing corner would pull the seed
                # pose towards (-1, -1) and the solve diverges on partial (ChArUco) views
                lines.append(f"{name} nan nan -" if not np.isfinite(x) else f"{name} {x:.6f} {y:.6f} 0")
        (tmp / "corners.vnl").write_text("\n".join(lines) + "\n")
        cmd = ["/usr/bin/python3", MRCAL_TOOL, "--corners-cache", str(tmp / "corners.vnl"),
               "--lensmodel", lensmodel, "--focal", f"{focal:g}",
               "--imagersize", str(truth.width), str(truth.height),
               "--object-spacing", f"{spacing:g}", "--object-width-n", str(W), "--object-height-n", str(H),
               "--outdir", str(tmp), "*.png"]
        r = subprocess.run(cmd, cwd=tmp, env=_clean_env(), capture_output=True, text=True)
        model = tmp / "camera-0.cameramodel"
        elapsed = time.perf_counter() - t0
        if r.returncode != 0 or not model.exists():
            tail = (r.stderr or r.stdout).strip().splitlines()[-1:] or ["?"]
            return failed(f"mrcal rc {r.returncode}: {tail[0][:200]}", len(dets), t_det + elapsed, n_images)
        text = model.read_text()
        n_dist = {"LENSMODEL_OPENCV5": 5, "LENSMODEL_OPENCV8": 8, "LENSMODEL_OPENCV12": 12}.get(lensmodel)
        if n_dist is None:     # not an OpenCV model: mrcal itself unprojects the metric's grid
            q = grid_pixels(truth.width, truth.height, GRID).reshape(-1, 2)
            try:
                d = mrcal_unproject(model, q)
            except RuntimeError as exc:
                return failed(str(exc), len(dets), t_det + elapsed, n_images)
    # the .cameramodel is a Python-literal dict with comments; its binary 'optimization_inputs' may
    # hold '#', so read only the entries needed
    lens = re.search(r"'lensmodel'\s*:\s*'([^']*)'", text)
    intr = re.search(r"'intrinsics'\s*:\s*(\[[^\]]*\])", text)
    if lens is None or intr is None or lens.group(1) != lensmodel:
        return failed("cannot read lensmodel/intrinsics from camera-0.cameramodel", len(dets), t_det + elapsed, n_images)
    intr = np.asarray(ast.literal_eval(intr.group(1)), dtype=float)
    if n_dist is None:
        metrics = {**summarise_difference(ray_projection_difference(d, q, truth)), "dfx_px": float("nan"),
                   "dcx_px": float("nan"), "intrinsics": len(intr)}
    else:
        K = np.array([[intr[0], 0.0, intr[2]], [0.0, intr[1], intr[3]], [0.0, 0.0, 1.0]])
        metrics = evaluate(Camera(truth.width, truth.height, "opencv", K, intr[4:4 + n_dist]), truth)
    rms = None
    for line in r.stdout.splitlines():
        if line.startswith("RMS reprojection error"):
            rms = float(line.split(":")[1].split()[0])
    return {"ok": True, "views": len(dets), "rms_px": rms, "s_per_image": (t_det + elapsed) / n_images,
            "s_solve": elapsed, **metrics}


def mrcal_unproject(model: Path, uv: np.ndarray) -> np.ndarray:
    """Unit directions (N, 3) through pixels ``uv`` (N, 2) of an mrcal ``.cameramodel`` (mrcal's
    own ``unproject``, in the system Python); NaN where mrcal gives none."""
    with tempfile.TemporaryDirectory(prefix="bench_mrcal_uv_") as tmp:
        np.save(Path(tmp) / "uv.npy", np.ascontiguousarray(uv, dtype=np.float64))
        code = ("import sys, numpy as np, mrcal; m = mrcal.cameramodel(sys.argv[1]); "
                "v = mrcal.unproject(np.load(sys.argv[2]), *m.intrinsics(), normalize=True); np.save(sys.argv[3], v)")
        r = subprocess.run(["/usr/bin/python3", "-c", code, str(model), str(Path(tmp) / "uv.npy"),
                            str(Path(tmp) / "d.npy")], env=_clean_env(), capture_output=True, text=True)
        if r.returncode != 0:
            raise RuntimeError(f"mrcal.unproject rc {r.returncode}: {(r.stderr.strip().splitlines() or ['?'])[-1][:200]}")
        return np.load(Path(tmp) / "d.npy")


# ---- driver ---------------------------------------------------------------------------------

@dataclass
class Config:
    targets: tuple[str, ...]
    noises: tuple[str, ...]
    coverages: tuple[str, ...]
    seeds: tuple[int, ...]
    n_views: int


def run_all(cfg: Config, use_mrcal: bool) -> list[dict]:
    rows = []
    for tname in cfg.targets:
        for coverage in cfg.coverages:
            for seed in cfg.seeds:
                poses = scene_poses(tname, coverage, seed, cfg.n_views)
                for noise in cfg.noises:
                    t0 = time.perf_counter()
                    images = render_images(tname, poses, noise, seed)
                    t_render = time.perf_counter() - t0
                    ours, dets, t_det = run_ours(TARGETS[tname], images)
                    cv = run_opencv(tname, images)
                    mr = (run_mrcal(TARGETS[tname], dets, len(images), t_det)
                          if use_mrcal and tname in MRCAL_TARGETS else None)
                    row = {"target": tname, "noise": noise, "coverage": coverage, "seed": seed,
                           "n_images": len(images), "render_s": t_render, "ours": ours, "opencv": cv, "mrcal": mr}
                    rows.append(row)
                    LOAD_SAMPLES.append(os.getloadavg()[0])

                    def fmt(r):
                        if r is None:
                            return "-"
                        if not r["ok"]:
                            return f"FAILED ({r['reason']})"
                        return f"{r['median_px']:.3f}/{r['p95_px']:.3f} px ({r['views']} views)"
                    print(f"[{time.strftime('%H:%M:%S')}] {tname:12s} {coverage:7s} {noise:4s} seed {seed}: "
                          f"ours {fmt(ours)} terms {','.join(ours.get('terms', []))}; opencv {fmt(cv)}; "
                          f"mrcal {fmt(mr)}; load {os.getloadavg()[0]:.2f}", file=sys.stderr, flush=True)
    return rows


def aggregate(rows: list[dict], cfg: Config) -> list[dict]:
    """Per (target, noise, coverage): means over seeds of each method's metrics."""
    out = []
    for tname in cfg.targets:
        for noise in cfg.noises:
            for coverage in cfg.coverages:
                group = [r for r in rows if (r["target"], r["noise"], r["coverage"]) == (tname, noise, coverage)]
                agg = {"target": tname, "noise": noise, "coverage": coverage, "seeds": len(group)}
                for m in ("ours", "opencv", "mrcal"):
                    rs = [r[m] for r in group if r[m] is not None]
                    if not rs:
                        agg[m] = None
                        continue
                    good = [r for r in rs if r["ok"]]
                    a = {"runs": len(rs), "failed": len(rs) - len(good),
                         "reasons": sorted({r["reason"] for r in rs if not r["ok"]}),
                         "views": float(np.mean([r["views"] for r in rs])),
                         "s_per_image": float(np.mean([r["s_per_image"] for r in rs]))}
                    for k in ("median_px", "p95_px", "dfx_px", "dcx_px"):
                        a[k] = float(np.mean([r[k] for r in good])) if good else float("nan")
                    if m == "ours":
                        a["terms"] = sorted({",".join(r["terms"]) for r in good})
                        cal = [g["ours"]["s_calibration"] / g["n_images"] for g in group if g["ours"]["ok"]]
                        a["s_calibrate_per_image"] = float(np.mean(cal)) if cal else float("nan")
                        a["s_detect_per_image"] = a["s_per_image"] - a["s_calibrate_per_image"]
                    agg[m] = a
                # ratios over the seeds where both methods calibrated (ours always did so far)
                for base in ("opencv", "mrcal"):
                    pairs = [(r["ours"], r[base]) for r in group
                             if r[base] is not None and r[base]["ok"] and r["ours"]["ok"]]
                    for k in ("p95_px", "median_px"):
                        key = f"ratio_{base}" + ("" if k == "p95_px" else "_median")
                        agg[key] = (float(np.mean([o[k] for o, _ in pairs]) / np.mean([b[k] for _, b in pairs]))
                                    if pairs else float("nan"))
                    agg[f"pairs_{base}"] = len(pairs)
                out.append(agg)
    return out


def _num(x, fmt=".3f"):
    return "n/a" if x is None or not np.isfinite(x) else format(x, fmt)


def _acc(a):
    if a is None:
        return "-"
    if a["failed"] == a["runs"]:
        return "failed"
    s = f"{_num(a['median_px'])} / {_num(a['p95_px'])}"
    return s + (f" ({a['failed']} of {a['runs']} failed)" if a["failed"] else "")


def _ratio(a: dict, base: str) -> str:
    if a[base] is None:
        return "-"
    if a[f"pairs_{base}"] == 0:
        return f"{base} failed"
    x = a[f"ratio_{base}"]
    r = "<0.01" if np.isfinite(x) and x < 0.005 else _num(x, ".2f")
    return r if a[f"pairs_{base}"] == a["seeds"] else f"{r} ({a[f'pairs_{base}']} of {a['seeds']} seeds)"


def noise_label(name: str) -> str:
    s = NOISE[name]
    return f"{name} (blur {s.blur_sigma_px:g}, noise {s.noise_sigma:g})"


def print_report(agg: list[dict], info: dict, cfg: Config, mrcal_note: str, command: str, t_total: float) -> None:
    print("## calib: intrinsics accuracy against plain OpenCV and mrcal (bench/bench_intrinsics.py)\n")
    print(f"Date: {info['date']}\n")
    print("Machine: " + "; ".join(f"{k} {v}" for k, v in info.items() if k != "date") + "\n")
    print(f"Command: `{command}`\n")
    c = TRUE_CAMERA
    print(f"True camera: 640x480 opencv, fx {c.fx:g}, fy {c.fy:g}, cx {c.cx:g}, cy {c.cy:g}, "
          f"dist {list(c.dist)}. {cfg.n_views} views per session, seeds {list(cfg.seeds)}; coverage `full` = "
          f"`sample_board_poses` defaults, `central` = boards {CENTRAL_FILL[0]:g}-{CENTRAL_FILL[1]:g} of the "
          f"image width kept inside the central {CENTRAL_BOX:.0%} of the image. mrcal: {mrcal_note}.\n")
    print("Projection difference to the true camera over the whole image (32x24 grid, best-fit rotation), "
          "median / p95 in px, mean over seeds. Ratio = ours p95 / baseline p95 (< 1: ours better).\n")
    print("| Target | Noise | Coverage | ours med / p95 | OpenCV med / p95 | mrcal med / p95 | p95 ours/OpenCV "
          "| p95 ours/mrcal | terms chosen (ours) |")
    print("|---|---|---|---:|---:|---:|---:|---:|---|")
    for a in agg:
        print(f"| {a['target']} | {noise_label(a['noise'])} | {a['coverage']} | {_acc(a['ours'])} | "
              f"{_acc(a['opencv'])} | {_acc(a['mrcal'])} | {_ratio(a, 'opencv')} | "
              f"{_ratio(a, 'mrcal')} | {'; '.join(a['ours']['terms'])} |")
    print("\nFocal length and principal point errors, abs(fx - 600) and abs(cx - 320.5) (px, mean over seeds), "
          "views used (mean; mrcal uses ours' detections) and seconds per image (detection of every image + "
          "calibration, divided by the images rendered; mrcal: ours' detection + the mrcal subprocess):\n")
    print("| Target | Noise | Coverage | fx error ours / OpenCV / mrcal | cx error ours / OpenCV / mrcal "
          "| views ours / OpenCV / mrcal | s/image ours / OpenCV / mrcal | ours s/image: detect + calibrate |")
    print("|---|---|---|---:|---:|---:|---:|---:|")
    for a in agg:
        ms = [a[m] for m in ("ours", "opencv", "mrcal")]

        def trip(key, fmt):
            return " / ".join("-" if m is None else _num(m[key], fmt) for m in ms)
        print(f"| {a['target']} | {a['noise']} | {a['coverage']} | {trip('dfx_px', '.2f')} | {trip('dcx_px', '.2f')} "
              f"| {trip('views', '.1f')} | {trip('s_per_image', '.3f')} | {_num(a['ours']['s_detect_per_image'])} + "
              f"{_num(a['ours']['s_calibrate_per_image'])} |")
    for a in agg:
        for m in ("ours", "opencv", "mrcal"):
            if a[m] and a[m]["reasons"]:
                print(f"\nFailures, {m}, {a['target']} {a['noise']} {a['coverage']}: " + "; ".join(a[m]["reasons"]))

    print("\n### Verdict (computed)\n")
    cv_failed = [a for a in agg if a["pairs_opencv"] == 0]
    if cv_failed:
        print("- Plain OpenCV calibrated in no seed of: " + ", ".join(
            f"{a['target']}/{a['noise']}/{a['coverage']}" for a in cv_failed) + " (ours did: counted as met below).")
    worse = [a for a in agg if np.isfinite(a["ratio_opencv"]) and (a["ratio_opencv"] > 1.0 or a["ratio_opencv_median"] > 1.0)]
    n_cmp = len(agg)
    print(f"- Never worse than plain OpenCV (median and p95): {'met' if not worse else 'NOT met'}; ours at least "
          f"as good in {n_cmp - len(worse)} of {n_cmp} cells" + ("" if not worse else "; worse in: " + ", ".join(
              f"{a['target']}/{a['noise']}/{a['coverage']} (p95 {a['ratio_opencv']:.2f}x, median "
              f"{a['ratio_opencv_median']:.2f}x)" for a in worse)) + ".")
    central = [a for a in agg if a["coverage"] == "central"]
    miss = [a for a in central if a["ratio_opencv"] > 0.8]
    print(f"- p95 <= 0.8x OpenCV where OpenCV overfits (central coverage): {'met' if not miss else 'NOT met'}; "
          f"met in {len(central) - len(miss)} of {len(central)} cells" + ("" if not miss else "; missed in: " + ", ".join(
              f"{a['target']}/{a['noise']} ({a['ratio_opencv']:.2f}x)" for a in miss)) + ".")
    mr = [a for a in agg if np.isfinite(a["ratio_mrcal"])]
    if mr:
        print(f"- Against mrcal (p95 ratio ours/mrcal): " + ", ".join(
            f"{a['target']}/{a['noise']}/{a['coverage']} {a['ratio_mrcal']:.2f}" for a in mr) + ".")
    print(f"\n(total benchmark time {t_total:.0f} s; 1-min load average at end {LOAD_SAMPLES[-1]:.2f}, "
          f"sampled after each session: {min(LOAD_SAMPLES):.2f}-{max(LOAD_SAMPLES):.2f}, mean "
          f"{np.mean(LOAD_SAMPLES):.2f})")


# ---- wide lenses: rational / thin-prism terms against OpenCV's best flags and mrcal ------------

WIDE_TARGET = Charuco(squares_x=11, squares_y=8, square_size_m=0.04, marker_size_m=0.03, dictionary="DICT_5X5_100")
WIDE_RENDER = RenderSettings(supersample=2, blur_sigma_px=0.7, noise_sigma=2.0)
WIDE_N_VIEWS = 20
WIDE_SEEDS = (0, 1)
WIDE_FOCAL_SEED = 280.0          # mrcal's rough start, deliberately not the truth (320, 333 px)
WIDE_OPENCV = {"opencv_rational": cv2.CALIB_RATIONAL_MODEL,
               "opencv_rational_thin_prism": cv2.CALIB_RATIONAL_MODEL | cv2.CALIB_THIN_PRISM_MODEL}
WIDE_MRCAL = {"mrcal_opencv8": "LENSMODEL_OPENCV8",
              "mrcal_splined": "LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx=16_Ny=12_fov_x_deg=130",
              "mrcal_splined_8x6": "LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx=8_Ny=6_fov_x_deg=130"}
WIDE_METHODS = ("ours", *WIDE_OPENCV, *WIDE_MRCAL)


def wide_poses(lens: str, seed: int, n: int) -> list[np.ndarray]:
    """Board poses over the whole image, up to its corners, the boards facing back along their rays."""
    rng = np.random.default_rng([seed, 200 + list(WIDE_LENSES).index(lens)])
    return sample_board_poses(WIDE_TARGET, WIDE_LENSES[lens], n, rng, fill=(0.3, 0.6), centre_box=(0.03, 0.97),
                              face="ray", max_tilt_deg=40)


def run_wide(lenses: tuple[str, ...], seeds: tuple[int, ...], n_views: int, use_mrcal: bool) -> list[dict]:
    """Per (lens, seed): render, our detection + calibration, and on OUR detected corners plain
    ``cv2.calibrateCamera`` with each of ``WIDE_OPENCV``'s flags and mrcal with ``WIDE_MRCAL``."""
    rows = []
    for lens in lenses:
        truth = WIDE_LENSES[lens]
        for seed in seeds:
            poses = wide_poses(lens, seed, n_views)
            rng = np.random.default_rng([seed, 300 + list(WIDE_LENSES).index(lens)])
            t0 = time.perf_counter()
            images = [render_target(WIDE_TARGET, truth, T, settings=WIDE_RENDER, rng=rng) for T in poses]
            t_render = time.perf_counter() - t0
            ours, dets, t_det = run_ours(WIDE_TARGET, images, truth=truth, config=IntrinsicsConfig(diagnostics=False))
            row = {"lens": lens, "seed": seed, "n_images": len(images), "render_s": t_render, "ours": ours}
            views = {k: (WIDE_TARGET.object_points()[d.ids].astype(np.float64), d.uv) for k, d in dets.items()
                     if len(d.ids) >= MIN_VIEW_POINTS}
            uv = np.concatenate([v[1] for v in views.values()])
            row["corners_reach_px"] = {"u": [float(uv[:, 0].min()), float(uv[:, 0].max())],
                                       "v": [float(uv[:, 1].min()), float(uv[:, 1].max())]}
            for name, flags in WIDE_OPENCV.items():
                t1 = time.perf_counter()
                try:
                    cam = opencv_fit(views, (truth.width, truth.height), flags)
                    row[name] = {"ok": True, "views": len(views), "s_solve": time.perf_counter() - t1,
                                 **evaluate(cam, truth)}
                except cv2.error as exc:
                    row[name] = failed(f"calibrateCamera: {str(exc).strip().splitlines()[-1]}", len(views),
                                       time.perf_counter() - t1, len(images))
            for name, lensmodel in WIDE_MRCAL.items():
                row[name] = (run_mrcal(WIDE_TARGET, dets, len(images), t_det, truth=truth, lensmodel=lensmodel,
                                       focal=WIDE_FOCAL_SEED) if use_mrcal else None)
            rows.append(row)
            LOAD_SAMPLES.append(os.getloadavg()[0])
            print(f"[{time.strftime('%H:%M:%S')}] {lens} seed {seed}: " + "; ".join(
                f"{m} " + ("-" if row[m] is None else f"{row[m]['p95_px']:.3f}" if row[m]["ok"] else "FAILED")
                for m in WIDE_METHODS) + f"; ours terms {','.join(ours.get('terms', []))}; load "
                f"{os.getloadavg()[0]:.2f}", file=sys.stderr, flush=True)
    return rows


def print_wide_report(rows: list[dict], info: dict, mrcal_note: str, command: str, t_total: float) -> None:
    print("## calib: wide lenses (110-120 degrees) against OpenCV's rational / thin-prism fits and mrcal "
          "(bench/bench_intrinsics.py --wide)\n")
    print(f"Date: {info['date']}\n")
    print("Machine: " + "; ".join(f"{k} {v}" for k, v in info.items() if k != "date") + "\n")
    print(f"Command: `{command}`\n")
    print(f"True lenses: `calib.synthetic.WIDE_LENSES` (640x480): " + "; ".join(
        f"{k} fx {c.fx:g}, dist {list(c.dist)}" for k, c in WIDE_LENSES.items() if k in {r['lens'] for r in rows})
        + f". ChArUco 11x8 squares 40/30 mm, {rows[0]['n_images']} renders per session (supersample "
        f"{WIDE_RENDER.supersample}, blur {WIDE_RENDER.blur_sigma_px:g}, noise {WIDE_RENDER.noise_sigma:g}), board "
        "centres over 3-97 % of the image, boards facing their rays, tilt up to 40 deg. Ours: detection + "
        "`calibrate_intrinsics` (distortion selected by held-out error among 2/4/5/8/12 terms; diagnostics off, "
        "which changes only the reported uncertainty). OpenCV: `cv2.calibrateCamera` on OUR detected corners "
        "with CALIB_RATIONAL_MODEL, and with CALIB_RATIONAL_MODEL | CALIB_THIN_PRISM_MODEL (its own start). "
        f"mrcal: {mrcal_note}.\n")
    print("Whole-image projection difference to the true lens (32x24 grid over the whole image, best-fit "
          "rotation), p95 / median px; a grid pixel through which the estimated model has no ray (it folds over "
          "there) counts as infinitely wrong. Ratio = ours p95 / that method's p95 (< 1: ours better).\n")
    print("| lens | seed | corners reach (u, v px) | ours (terms) | " + " | ".join(WIDE_METHODS[1:])
          + " | ours / OpenCV best | ours / mrcal best |")
    print("|---|---|---|---|" + "---:|" * (len(WIDE_METHODS) - 1) + "---:|---:|")

    def cell(r):
        if r is None:
            return "-"
        if not r["ok"]:
            return "failed"
        return f"{r['p95_px']:.3f} / {r['median_px']:.3f}" + (f" ({r['nan_cells']} cells without a ray)"
                                                              if r.get("nan_cells") else "")

    def best(row, names):
        vals = [row[m]["p95_px"] for m in names if row[m] is not None and row[m]["ok"]]
        return min(vals) if vals else float("nan")
    ratios = {"opencv": [], "mrcal": []}
    for row in rows:
        o = row["ours"]
        cv_best, mr_best = best(row, WIDE_OPENCV), best(row, WIDE_MRCAL)
        ratios["opencv"].append(o["p95_px"] / cv_best)
        ratios["mrcal"].append(o["p95_px"] / mr_best)
        reach = row["corners_reach_px"]
        print(f"| {row['lens']} | {row['seed']} | {reach['u'][0]:.0f}-{reach['u'][1]:.0f}, {reach['v'][0]:.0f}-"
              f"{reach['v'][1]:.0f} | {cell(o)} ({len(o.get('terms', []))}) | "
              + " | ".join(cell(row[m]) for m in WIDE_METHODS[1:])
              + f" | {_num(ratios['opencv'][-1], '.2f')} | {_num(ratios['mrcal'][-1], '.2f')} |")
    print("\nMean p95 over sessions, and the ratio of the means:\n")
    means = {m: float(np.mean([r[m]["p95_px"] for r in rows if r[m] is not None and r[m]["ok"]]))
             if any(r[m] is not None and r[m]["ok"] for r in rows) else float("nan") for m in WIDE_METHODS}
    print("| " + " | ".join(WIDE_METHODS) + " |")
    print("|" + "---:|" * len(WIDE_METHODS))
    print("| " + " | ".join(_num(means[m]) for m in WIDE_METHODS) + " |")
    print("Ours p95 / each method's p95 over sessions, geometric mean (median) (< 1: ours better; sessions "
          "won): " + ", ".join(f"{m} {_num(geo_ratio(rows, m), '.2f')} ({_num(geo_ratio(rows, m, median=True), '.2f')}; "
                               f"{wins(rows, m)})" for m in WIDE_METHODS[1:]) + ".\n")
    print(f"ours / OpenCV best per session (the better of its two flags, chosen knowing the truth): {', '.join(_num(x, '.2f') for x in ratios['opencv'])} (geometric mean "
          f"{_num(float(np.exp(np.mean(np.log(ratios['opencv'])))), '.2f')}); ours / mrcal best per session: "
          f"{', '.join(_num(x, '.2f') for x in ratios['mrcal'])} (geometric mean "
          f"{_num(float(np.exp(np.nanmean(np.log(ratios['mrcal'])))), '.2f')}). Issue's starting point: 1.10x OpenCV, "
          "1.9x mrcal.\n")
    print("Model selection (ours, held-out rms px per term count): " + "; ".join(
        f"{r['lens']} seed {r['seed']}: " + ", ".join(f"{len(x['distortion'])} {_num(x['heldout_rms_px'])}"
                                                      + ("*" if x["chosen"] else "") for x in r["ours"]["selection"])
        for r in rows) + " (* chosen).\n")
    print(f"(total {t_total:.0f} s; 1-min load average sampled after each session "
          f"{min(LOAD_SAMPLES):.2f}-{max(LOAD_SAMPLES):.2f})")


def _session_ratios(rows: list[dict], method: str) -> list[float]:
    return [row["ours"]["p95_px"] / row[method]["p95_px"] for row in rows
            if row[method] is not None and row[method]["ok"] and row["ours"]["ok"]]


def geo_ratio(rows: list[dict], method: str, *, median: bool = False) -> float:
    """Geometric mean (or median) over sessions of ours p95 / ``method``'s p95 (sessions where both ran)."""
    r = _session_ratios(rows, method)
    if not r:
        return float("nan")
    return float(np.median(r)) if median else float(np.exp(np.mean(np.log(r))))


def wins(rows: list[dict], method: str) -> str:
    r = _session_ratios(rows, method)
    return f"{sum(x < 1 for x in r)} of {len(r)}"


def main_wide(args) -> None:
    lenses = tuple(WIDE_LENSES) if not args.lenses else tuple(x.strip() for x in args.lenses.split(","))
    seeds = WIDE_SEEDS if not args.seeds else tuple(int(x) for x in args.seeds.split(","))
    t0 = time.perf_counter()
    if args.no_mrcal:
        use_mrcal, version = False, "skipped (--no-mrcal)"
    else:
        use_mrcal, version = mrcal_available()
    note = (f"`mrcal-calibrate-cameras` {version} (Debian package, system Python), default options (outlier "
            f"rejection, regularization, board-warp solve), --focal {WIDE_FOCAL_SEED:g} as the seed, on OUR "
            "detected corners, " + " and ".join(f"`{v}`" for v in WIDE_MRCAL.values())
            + " (the splined model judged through mrcal's own unproject of the same grid)") if use_mrcal else version
    info = machine_info(version)
    rows = run_wide(lenses, seeds, args.views or WIDE_N_VIEWS, use_mrcal)
    command = " ".join(["python bench/bench_intrinsics.py"] + sys.argv[1:])
    print_wide_report(rows, info, note, command, time.perf_counter() - t0)
    if args.out_json:
        args.out_json.write_text(json.dumps({"info": info, "command": command, "mrcal_note": note, "rows": rows,
                                             "load_samples": LOAD_SAMPLES, "total_s": time.perf_counter() - t0},
                                            indent=1, default=float))


# ---- real data: held-out error and time against plain OpenCV ---------------------------------

REAL_SETS = ("opencv_left", "doosan_charuco", "kuka_eye_in_hand")
HELDOUT_FOLDS = 4
REAL_REPEATS = 3


def realdata_dir(arg: Path | None) -> Path:
    """The real-data folder: ``--realdata``, $ANYVIEW_REALDATA, or ``shared/realdata`` beside the checkout."""
    here = Path(__file__).resolve().parents[1]
    for cand in ([arg] if arg else []) + ([Path(os.environ["ANYVIEW_REALDATA"])] if "ANYVIEW_REALDATA" in os.environ
                                          else []) + [here.parent / "shared" / "realdata",
                                                      here.parent.parent / "shared" / "realdata"]:
        if cand is not None and (cand / "opencv_left").is_dir():
            return cand
    raise SystemExit("real data not found: pass --realdata DIR (the folder holding opencv_left/ ...)")


def plain_opencv(target: Target, paths: list[Path], flags: int) -> tuple[float, dict, tuple[int, int], Camera]:
    """Plain OpenCV as a user would write it: imread, detector (+ cornerSubPix 11x11 for checkerboards),
    calibrateCamera. Returns (seconds, {image: (obj, uv)}, size, camera)."""
    t0 = time.perf_counter()
    charuco = cv2.aruco.CharucoDetector(target.board()) if isinstance(target, Charuco) else None
    found = {}
    for path in paths:
        gray = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        out = opencv_charuco(charuco, target, gray) if charuco else opencv_checkerboard(target, gray)
        if out is not None and len(out[0]) >= MIN_VIEW_POINTS:
            found[path.name] = (out[0].astype(np.float64), out[1].astype(np.float64))
    size = (gray.shape[1], gray.shape[0])
    cam = opencv_fit(found, size, flags)
    return time.perf_counter() - t0, found, size, cam


def opencv_fit(views: dict, size: tuple[int, int], flags: int) -> Camera:
    """``cv2.calibrateCamera`` on {image: (obj, uv)}; the camera keeps the coefficients ``flags``
    estimate (12 with CALIB_THIN_PRISM_MODEL, 8 with CALIB_RATIONAL_MODEL, else 5)."""
    obj = [o.astype(np.float32) for o, _ in views.values()]
    img = [u.astype(np.float32).reshape(-1, 1, 2) for _, u in views.values()]
    _, K, dist, _, _ = cv2.calibrateCamera(obj, img, size, None, None, flags=flags)
    n = 12 if flags & cv2.CALIB_THIN_PRISM_MODEL else 8 if flags & cv2.CALIB_RATIONAL_MODEL else 5
    return Camera(size[0], size[1], "opencv", K, dist.reshape(-1)[:n])


def ours_fit(views: dict, size: tuple[int, int]) -> Camera:
    from calib.intrinsics import View
    vs = [View(n, np.arange(len(o)), o, u) for n, (o, u) in sorted(views.items())]
    return calibrate_intrinsics(vs, width=size[0], height=size[1], config=IntrinsicsConfig(diagnostics=False)).camera


def heldout_rms(views: dict, size: tuple[int, int], fit) -> float:
    """4-fold cross-validation over views (image i in fold i mod 4, name order): fit on three folds,
    refit each held-out view's board pose with the intrinsics fixed (``fit_pose``: IPPE +
    ``solvePnPRefineLM``), rms over every held-out corner (px)."""
    from calib.intrinsics import fit_pose
    names = sorted(views)
    sq, n = 0.0, 0
    for f in range(HELDOUT_FOLDS):
        train = {k: views[k] for i, k in enumerate(names) if i % HELDOUT_FOLDS != f}
        cam = fit(train, size)
        for i, k in enumerate(names):
            if i % HELDOUT_FOLDS == f:
                obj, uv = views[k]
                pose = fit_pose(cam, obj, uv)
                p = obj @ cv2.Rodrigues(pose[:3])[0].T + pose[3:]
                r = cam.project(p) - uv
                sq += float(np.sum(r**2))
                n += len(r)
    return float(np.sqrt(sq / n))


def run_real_set(root: Path, name: str, repeats: int) -> dict:
    from calib.pipeline import calibrate_folder, list_images
    from calib.targets import load_target
    folder = root / name
    target = load_target(folder / "target.yaml")
    paths = list_images(folder / "images")
    times = {"opencv5": [], "opencv_k3fixed": [], "ours": []}
    for _ in range(repeats):        # interleaved, so a change of machine load hits every method alike
        t, plain, size, cam5 = plain_opencv(target, paths, 0)
        times["opencv5"].append(t)
        t, _, _, cam3 = plain_opencv(target, paths, cv2.CALIB_FIX_K3)
        times["opencv_k3fixed"].append(t)
        t0 = time.perf_counter()
        res, missing = calibrate_folder(target, folder / "images", progress=False)
        times["ours"].append(time.perf_counter() - t0)
    # the whole command in-process (report figures and rig file included): twice, the second run
    # timed (the first imports every command group's modules, torch included)
    from rigtools.cli import main as cli_main
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(2):
            t0 = time.perf_counter()
            with open(os.devnull, "w") as devnull:
                old, sys.stdout = sys.stdout, devnull
                try:
                    cli_main(["calib", "intrinsics", "--target", str(folder / "target.yaml"), "--images",
                              str(folder / "images"), "--camera", "c", "--out", str(Path(tmp) / "rig.yaml"),
                              "--quiet"])
                finally:
                    sys.stdout = old
            t_cmd = time.perf_counter() - t0
    from calib.pipeline import detect_images
    found, _, _ = detect_images(target, paths, progress=False)
    ours_views = {k: (target.object_points()[d.ids].astype(np.float64), d.uv) for k, d in found.items()}
    held = {
        "opencv5": heldout_rms(plain, size, lambda v, s: opencv_fit(v, s, 0)),
        "opencv_k3fixed": heldout_rms(plain, size, lambda v, s: opencv_fit(v, s, cv2.CALIB_FIX_K3)),
        "ours": heldout_rms(ours_views, size, ours_fit),
    }
    held_common = {    # the same corners (ours) for every fit: the fits alone compared
        "opencv5": heldout_rms(ours_views, size, lambda v, s: opencv_fit(v, s, 0)),
        "opencv_k3fixed": heldout_rms(ours_views, size, lambda v, s: opencv_fit(v, s, cv2.CALIB_FIX_K3)),
        "ours": held["ours"],
    }
    cams = {"opencv5": cam5, "opencv_k3fixed": cam3, "ours": res.camera}
    return {"set": name, "images": len(paths), "views": {"opencv5": len(plain), "opencv_k3fixed": len(plain),
                                                          "ours": len(res.views_used)},
            "missing": missing, "rejected": res.views_rejected, "terms": list(res.distortion_terms),
            "selection": res.selection, "rms_px": res.rms_px, "std": res.std, "warnings": list(res.warnings),
            "methods": sorted({d.method for d in found.values()}),
            "times_s": times, "command_s": t_cmd, "heldout_px": held, "heldout_common_px": held_common,
            "cameras": {k: {"fx": c.fx, "fy": c.fy, "cx": c.cx, "cy": c.cy, "dist": [float(x) for x in c.dist]}
                        for k, c in cams.items()},
            "cv_diff_px": {k: v for k, v in (res.cross_validation or {}).items() if k != "map_px"}}


def print_real_report(rows: list[dict], info: dict, command: str) -> None:
    print("## calib intrinsics on real photos: held-out error and time against plain OpenCV "
          "(bench/bench_intrinsics.py --real)\n")
    print(f"Date: {info['date']}\n")
    print("Machine: " + "; ".join(f"{k} {v}" for k, v in info.items() if k != "date") + "\n")
    print(f"Command: `{command}`\n")
    print("Plain OpenCV = `imread` + `findChessboardCorners` + `cornerSubPix` (11x11) or `CharucoDetector."
          "detectBoard` (defaults) + `calibrateCamera` (5 terms, or `CALIB_FIX_K3`). Ours = `calibrate_folder` "
          "(reading, detection with fallbacks, refinement, outlier rejection, distortion selection by "
          "cross-validation, uncertainty map and cross-validation diff). Times: median of "
          f"{REAL_REPEATS} interleaved runs in this process; `command` = the whole `anyview calib intrinsics` "
          "in-process, report figures and rig file included (the second of two runs: the first imports every command group). Held-out: 4-fold over "
          "views (image i in fold i mod 4), each held-out view's pose refitted with the intrinsics fixed, rms over "
          "all held-out corners; 'own corners' = each pipeline on its own detections, 'our corners' = every fit on "
          "our detections (the fits alone compared).\n")
    for r in rows:
        t = {k: float(np.median(v)) for k, v in r["times_s"].items()}
        best_plain = min(r["heldout_px"]["opencv5"], r["heldout_px"]["opencv_k3fixed"])
        best_common = min(r["heldout_common_px"]["opencv5"], r["heldout_common_px"]["opencv_k3fixed"])
        print(f"### {r['set']} ({r['images']} images)\n")
        print("| method | views | held-out rms, own corners (px) | held-out rms, our corners (px) | time (s) | "
              "time / plain 5-term | fx | fy | cx | cy | dist |")
        print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|")
        labels = {"opencv5": "plain OpenCV, 5 terms", "opencv_k3fixed": "plain OpenCV, k3 fixed",
                  "ours": f"ours ({', '.join(r['terms'])})"}
        for k in ("opencv5", "opencv_k3fixed", "ours"):
            c = r["cameras"][k]
            print(f"| {labels[k]} | {r['views'][k]} | {r['heldout_px'][k]:.4f} | {r['heldout_common_px'][k]:.4f} | "
                  f"{t[k]:.2f} | {t[k] / t['opencv5']:.2f} | {c['fx']:.2f} | {c['fy']:.2f} | {c['cx']:.2f} | "
                  f"{c['cy']:.2f} | {', '.join(f'{x:.4g}' for x in c['dist'])} |")
        print(f"\nWhole command in-process (report figures included): {r['command_s']:.2f} s = "
              f"{r['command_s'] / t['opencv5']:.1f}x plain. Ours held-out / best plain: own corners "
              f"{r['heldout_px']['ours'] / best_plain:.3f}, our corners {r['heldout_px']['ours'] / best_common:.3f}. "
              f"Model selection (held-out rms, excess over the best +- its standard error): " + "; ".join(
                  f"{'+'.join(s['distortion'])} {s['heldout_rms_px']:.4f} (+{s['excess_px']:.4f} +- "
                  f"{s['excess_se_px']:.4f}){' chosen' if s['chosen'] else ''}" for s in r["selection"]) + ". "
              f"Detection methods: {', '.join(r['methods'])}. "
              + (f"Images without the target: {len(r['missing'])}. " if r["missing"] else "")
              + (f"Views rejected: {', '.join(sorted(r['rejected']))}. " if r["rejected"] else "")
              + ("Warnings: " + " | ".join(r["warnings"]) if r["warnings"] else "No warnings.") + "\n")
    print("### Verdict (computed; done-when: held-out within 5 % of plain OpenCV's best, time at most 3x)\n")
    for r in rows:
        t = {k: float(np.median(v)) for k, v in r["times_s"].items()}
        best_plain = min(r["heldout_px"]["opencv5"], r["heldout_px"]["opencv_k3fixed"])
        best_common = min(r["heldout_common_px"]["opencv5"], r["heldout_common_px"]["opencv_k3fixed"])
        ok_h = r["heldout_px"]["ours"] <= 1.05 * best_plain
        ok_c = r["heldout_px"]["ours"] <= 1.05 * best_common
        ok_t = t["ours"] <= 3.0 * t["opencv5"]
        print(f"- {r['set']}: held-out {'met' if ok_h else 'NOT met'} on own corners "
              f"({r['heldout_px']['ours']:.4f} vs {best_plain:.4f} px), {'met' if ok_c else 'NOT met'} on our corners "
              f"({r['heldout_px']['ours']:.4f} vs {best_common:.4f} px); time {'met' if ok_t else 'NOT met'} "
              f"({t['ours']:.2f} s vs {t['opencv5']:.2f} s, {t['ours'] / t['opencv5']:.2f}x; whole command with "
              f"report {r['command_s'] / t['opencv5']:.1f}x).")
    print(f"\n(1-min load average at end {os.getloadavg()[0]:.2f})")


def main_real(args) -> None:
    root = realdata_dir(args.realdata)
    sets = REAL_SETS if not args.sets else tuple(x.strip() for x in args.sets.split(","))
    info = machine_info("not used")
    info.pop("mrcal", None)
    rows = []
    for name in sets:
        print(f"[{time.strftime('%H:%M:%S')}] {name} ...", file=sys.stderr, flush=True)
        rows.append(run_real_set(root, name, args.repeats))
    command = " ".join(["python bench/bench_intrinsics.py"] + sys.argv[1:])
    print_real_report(rows, info, command)
    if args.out_json:
        args.out_json.write_text(json.dumps({"info": info, "command": command, "rows": rows}, indent=1, default=float))


def machine_info(mrcal_version: str) -> dict[str, str]:
    import scipy
    return {
        "date": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC"),
        "platform": platform.platform(),
        "cpu": cpu_model(),
        "nproc": str(len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()),
        "load average at start": " ".join(f"{x:.2f}" for x in os.getloadavg()),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "opencv": cv2.__version__,
        "mrcal": mrcal_version,
        "git": git_revision(),
    }


def git_revision() -> str:
    root = Path(__file__).resolve().parents[1]
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "calib", "rigtools"], cwd=root,
                               capture_output=True, text=True).stdout.strip()
    except OSError:
        return "?"
    return (rev or "?") + (" (calib/rigtools modified)" if dirty else "")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short smoke run: one seed, mid noise, 8 views")
    ap.add_argument("--out-json", type=Path, help="write per-run rows and aggregates here")
    ap.add_argument("--no-mrcal", action="store_true", help="skip mrcal")
    ap.add_argument("--from-json", type=Path, help="reprint the report of an earlier --out-json run; runs nothing")
    ap.add_argument("--targets", help="comma-separated subset of " + ",".join(TARGETS))
    ap.add_argument("--noises", help="comma-separated subset of " + ",".join(NOISE))
    ap.add_argument("--coverages", help="comma-separated subset of " + ",".join(COVERAGES))
    ap.add_argument("--seeds", help="comma-separated seeds (default " + ",".join(map(str, SEEDS)) + ")")
    ap.add_argument("--real", action="store_true",
                    help="the real photo sets instead of renders: held-out error and time against plain OpenCV")
    ap.add_argument("--realdata", type=Path, help="with --real: the folder holding opencv_left/ doosan_charuco/ ...")
    ap.add_argument("--sets", help="with --real: comma-separated subset of " + ",".join(REAL_SETS))
    ap.add_argument("--repeats", type=int, default=REAL_REPEATS, help="with --real: timing repeats")
    ap.add_argument("--wide", action="store_true",
                    help="wide-lens renders (calib.synthetic.WIDE_LENSES) against OpenCV's rational / thin-prism "
                         "fits and mrcal (OPENCV8, splined)")
    ap.add_argument("--lenses", help="with --wide: comma-separated subset of the wide lenses")
    ap.add_argument("--views", type=int, help=f"with --wide: renders per session (default {WIDE_N_VIEWS})")
    args = ap.parse_args(argv)
    if args.wide:
        main_wide(args)
        return
    if args.real:
        main_real(args)
        return
    if args.from_json:
        data = json.loads(args.from_json.read_text())
        if data["rows"] and "lens" in data["rows"][0]:        # a --wide run
            LOAD_SAMPLES[:] = data.get("load_samples") or [float("nan")]
            print_wide_report(data["rows"], data["info"], data["mrcal_note"], data["command"], data.get("total_s", 0.0))
            return
        cfg = Config(**{k: tuple(v) if isinstance(v, list) else v for k, v in data["config"].items()})
        LOAD_SAMPLES[:] = data["load_samples"]
        print_report(aggregate(data["rows"], cfg), data["info"], cfg, data["mrcal_note"], data["command"],
                     data["total_s"])
        return
    if args.quick:
        cfg = Config(tuple(TARGETS), ("mid",), COVERAGES, (0,), 8)
    else:
        def pick(arg, default):
            return default if not arg else tuple(x.strip() for x in arg.split(","))
        cfg = Config(pick(args.targets, tuple(TARGETS)), pick(args.noises, tuple(NOISE)),
                     pick(args.coverages, COVERAGES), tuple(int(x) for x in pick(args.seeds, SEEDS)), N_VIEWS)
    t0 = time.perf_counter()
    if args.no_mrcal:
        use_mrcal, mrcal_version = False, "skipped (--no-mrcal)"
    else:
        use_mrcal, mrcal_version = mrcal_available()
        if not use_mrcal:
            mrcal_version = f"not available ({mrcal_version}); mrcal columns skipped"
    info = machine_info(mrcal_version)
    note = (f"`mrcal-calibrate-cameras` {mrcal_version} (Debian package, system Python), LENSMODEL_OPENCV5, "
            f"default options (outlier rejection, regularization, board-warp solve), --focal "
            f"{MRCAL_FOCAL_SEED:g} as the seed, on OUR detected corners; checkerboard and ChArUco only "
            "(its board model is a uniform grid, Kalibr's AprilGrid is not)") if use_mrcal else mrcal_version
    rows = run_all(cfg, use_mrcal)
    agg = aggregate(rows, cfg)
    command = " ".join(["python bench/bench_intrinsics.py"] + list(sys.argv[1:] if argv is None else argv))
    total = time.perf_counter() - t0
    print_report(agg, info, cfg, note, command, total)
    if args.out_json:
        args.out_json.write_text(json.dumps({"info": info, "config": cfg.__dict__, "command": command, "mrcal_note": note,
                                             "total_s": total, "load_samples": LOAD_SAMPLES, "rows": rows,
                                             "aggregate": agg}, indent=1, default=float))


if __name__ == "__main__":
    main()
