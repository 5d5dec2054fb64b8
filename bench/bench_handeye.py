"""Hand-eye accuracy of ``calib.handeye.calibrate_handeye`` against every OpenCV closed form.

Run:  python bench/bench_handeye.py [--sessions 20] [--focal-sessions 20] [--min-span 0.45] [--quick] [--out-json F]

Prints machine info and Markdown tables on stdout (progress on stderr). A benchmark, not a test:
it asserts nothing, it reports numbers and verdicts against the targets of the hand-eye issue
(mean translation error at most 0.6x the best OpenCV closed form eye-in-hand, 0.3x eye-to-hand).

Set-up (simulated Franka Panda, ``panda_link8``): Kalibr AprilGrid 6x6 tags of 40 mm, spacing 0.3;
a 640x480 OpenCV camera with distortion; the default geometry of each mode
(``calib.synthetic.default_handeye_geometry``: wrist camera 6 cm off the flange axis, board on
the table / fixed camera 1.1 m in front, board on the flange). Per session (seed) 20 captures:

- joint configurations chosen exactly as ``calib.synthetic.synthetic_handeye_session`` chooses
  them (same random draws and acceptance rules: board in view, facing the camera within ~63 deg,
  diagonal >= 45 % of the image width, 0.2-1.5 m away, link above the table, >= 70 % of the
  corners imaged); the images are NOT rendered: corners are the exact projections
  (``calib.render.project_points``, points outside the image dropped) plus N(0, 0.3 px) noise;
- the logged joints are the true ones plus N(0, 1e-4 rad) encoder noise; every ``Capture``
  carries the FK of the LOGGED joints.

Methods on the same captures:

- every OpenCV closed form (``calib.handeye.closed_forms``: Tsai, Park, Horaud, Andreff,
  Daniilidis, Shah, Li) on per-capture PnP board poses from ``calib.intrinsics.fit_pose``, as
  ``calibrate_handeye`` computes them;
- ours: ``calibrate_handeye`` (default ``HandEyeConfig``), which picks the closed form with the
  lowest reprojection rms and refines jointly with gtsam.

Errors against the truth: translation ``|t_est - t_true|`` (mm, parent frame: link for
eye-in-hand, robot base for eye-to-hand) and rotation angle of ``R_true^T R_est`` (deg).
3-sigma coverage: a session counts when all six components of ours' error (rotation about the
camera axes, translation in the parent frame) are within 3x the reported ``std_deg_mm``.

Focal study: the same sessions (or the first ``--focal-sessions``) calibrated with a camera whose
fx and fy are 1.01x the truth (cx, cy, distortion exact): the closed forms, ours, and ours with
``HandEyeConfig(refine_intrinsics=True)``. Every ``calibrate_handeye`` call gets
``intrinsics_rms_px = sqrt(2) x 0.3 = 0.42`` px (the rms an intrinsics calibration reports at this
corner noise: ``calib.intrinsics`` takes the rms of the 2-D residual norm), so the intrinsics warning
can fire; the main comparison also runs ours with ``refine_intrinsics=True`` on the EXACT intrinsics
(a control: the cost of refining when nothing is wrong, and false warnings).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
import warnings
from datetime import datetime, timezone
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without install
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import cpu_model  # noqa: E402

from rigtools.camera import Camera  # noqa: E402
from rigtools.robot import load_robot  # noqa: E402
from rigtools.se3 import invert, rotation_angle, rotvec_from_matrix  # noqa: E402

from calib.handeye import Capture, HandEyeConfig, calibrate_handeye, closed_forms  # noqa: E402
from calib.intrinsics import fit_T_cam_board  # noqa: E402
from calib.render import project_points  # noqa: E402
from calib.synthetic import default_handeye_geometry, sample_handeye_configurations  # noqa: E402
from calib.targets import AprilGrid  # noqa: E402

GRID = AprilGrid(6, 6, 0.04, 0.3)
CAMERA = Camera(640, 480, "opencv", np.array([[600.0, 0, 320.5], [0, 602.0, 239.5], [0, 0, 1]]),
                np.array([-0.1, 0.05, 0.001, -0.0005, 0.0]))
LINK = "panda_link8"
MODES = ("eye-in-hand", "eye-to-hand")
N_CAPTURES = 20
NOISE_PX = 0.3
ENCODER_NOISE_RAD = 1e-4
FOCAL_SCALE = 1.01
INTRINSICS_RMS_PX = float(np.sqrt(2) * NOISE_PX)   # what calibrate_intrinsics reports at this corner noise
METHODS = ("tsai", "park", "horaud", "andreff", "daniilidis", "shah", "li")
TARGET_RATIO = {"eye-in-hand": 0.6, "eye-to-hand": 0.3}
# NOTES reference (simulated Panda, 20 stations, 0.3 px noise, MEDIAN error): best OpenCV closed
# form and a gtsam joint refinement, (deg, mm).
REFERENCE = {"eye-in-hand": {"closed": (0.027, 0.29), "gtsam": (0.023, 0.16)},
             "eye-to-hand": {"closed": (0.26, 4.4), "gtsam": (0.024, 0.34)}}
ROBOT = load_robot("builtin:franka_panda")


# ---- sessions ---------------------------------------------------------------------------------

def sample_configurations(mode: str, n: int, seed: int, *, min_visible: float = 0.7, min_span: float = 0.45):
    """The joint configurations ``synthetic_handeye_session(GRID, CAMERA, mode=mode, seed=seed)``
    would render: the same draws from ``default_rng(seed)`` through the same sampler, no renders."""
    T, N = default_handeye_geometry(GRID, mode)
    q, poses = sample_handeye_configurations(GRID, CAMERA, mode=mode, n=n, rng=np.random.default_rng(seed), T=T,
                                             T_nuisance=N, link=LINK, min_visible=min_visible, min_span=min_span)
    return T, N, q, poses


def simulate_captures(q_true: np.ndarray, Tcbs, rng: np.random.Generator, *,
                      encoder_noise_rad: float = ENCODER_NOISE_RAD) -> list[Capture]:
    """Captures at (N, 7) true joints whose board poses in the camera are ``Tcbs``: exact corner
    projections (points outside the image dropped) + N(0, NOISE_PX) noise, link poses from FK of
    the logged joints (true + N(0, encoder_noise_rad))."""
    q_logged = q_true + rng.normal(0.0, encoder_noise_rad, q_true.shape)
    L_logged = ROBOT.fk(q_logged, LINK)
    obj_all = GRID.object_points()
    caps = []
    for k, Tcb in enumerate(Tcbs):
        uv = project_points(GRID, CAMERA, Tcb)
        ok = np.all(np.isfinite(uv), axis=1)
        caps.append(Capture(f"{k:04d}", L_logged[k], obj_all[ok], uv[ok] + rng.normal(0.0, NOISE_PX, (ok.sum(), 2))))
    return caps


def make_session(mode: str, seed: int, *, min_span: float = 0.45) -> dict:
    T, N, q_true, Tcbs = sample_configurations(mode, N_CAPTURES, seed, min_span=min_span)
    rng = np.random.default_rng([seed, 1000 + MODES.index(mode)])   # noise: separate from the sampling
    return {"mode": mode, "seed": seed, "T_true": T, "captures": simulate_captures(q_true, Tcbs, rng)}


# ---- errors -----------------------------------------------------------------------------------

def errors(T_est, T_true) -> tuple[float, float]:
    if T_est is None or not np.isfinite(T_est).all():
        return float("nan"), float("nan")
    dt = np.linalg.norm(T_est[:3, 3] - T_true[:3, 3]) * 1e3
    dr = float(np.rad2deg(rotation_angle(T_true[:3, :3].T @ T_est[:3, :3])))
    return float(dt), dr


def axis_errors(T_est, T_true) -> np.ndarray:
    """(6,) signed error on the axes of ``std_deg_mm``: rotation (deg, about the camera's axes),
    translation (mm, parent frame)."""
    D = invert(T_true) @ T_est
    return np.r_[np.rad2deg(rotvec_from_matrix(D[:3, :3])), (T_est[:3, 3] - T_true[:3, 3]) * 1e3]


def coverage(res, T_true) -> tuple[bool, list[float]]:
    """Whether all six error components lie within 3 reported sigma; and the six |err|/sigma."""
    s = res.std_deg_mm
    sig = np.array([s["rx_deg"], s["ry_deg"], s["rz_deg"], s["tx_mm"], s["ty_mm"], s["tz_mm"]])
    z = np.abs(axis_errors(res.T, T_true)) / np.maximum(sig, 1e-300)
    return bool(np.all(z < 3)), z.tolist()


def closed_form_estimates(camera: Camera, mode: str, caps) -> dict:
    """Every closed form on PnP poses from ``fit_T_cam_board``, exactly as ``calibrate_handeye`` feeds them."""
    meas = [fit_T_cam_board(camera, c.obj, c.uv) for c in caps]
    return closed_forms(mode, [c.T_world_link for c in caps], meas)


def run_session(sess: dict, camera: Camera, *, with_refine: bool) -> dict:
    mode, T_true, caps = sess["mode"], sess["T_true"], sess["captures"]
    row = {"mode": mode, "seed": sess["seed"], "closed": {}}
    for name, (T, _) in closed_form_estimates(camera, mode, caps).items():
        bad = T is None or not np.isfinite(T).all() or abs(np.linalg.det(T[:3, :3]) - 1) > 1e-6
        dt, dr = (float("nan"), float("nan")) if bad else errors(T, T_true)
        row["closed"][name] = {"t_mm": dt, "r_deg": dr}
    configs = {"ours": HandEyeConfig()}
    if with_refine:
        configs["ours_refine"] = HandEyeConfig(refine_intrinsics=True)
    for key, cfg in configs.items():
        t0 = time.perf_counter()
        try:
            res = calibrate_handeye(camera, caps, mode=mode, config=cfg,
                                    intrinsics_rms_px=INTRINSICS_RMS_PX)
        except Exception as exc:  # report, do not stop the benchmark
            row[key] = {"error": f"{type(exc).__name__}: {exc}"}
            continue
        dt, dr = errors(res.T, T_true)
        cov_ok, z = coverage(res, T_true)
        row[key] = {"t_mm": dt, "r_deg": dr, "cov3": cov_ok, "z": z, "method": res.method, "rms_px": res.rms_px,
                    "rejected": len(res.captures_rejected), "warnings": list(res.warnings),
                    "intrinsics_warning": any("intrinsics" in w for w in res.warnings),
                    "fx": res.camera.fx, "fy": res.camera.fy, "seconds": time.perf_counter() - t0,
                    "std": res.std_deg_mm}
    return row


# ---- tables -----------------------------------------------------------------------------------

def _stats(vals):
    v = np.array([x for x in vals if np.isfinite(x)])
    if not len(v):
        return float("nan"), float("nan"), 0
    return float(np.mean(v)), float(np.median(v)), len(v)


def main_tables(rows_by_mode: dict) -> tuple[list[str], dict]:
    out, verdicts = [], {}
    for mode, rows in rows_by_mode.items():
        n = len(rows)
        ok_rows = [r for r in rows if "error" not in r["ours"]]
        stats = {}
        for m in METHODS:
            stats[m] = (_stats([r["closed"][m]["t_mm"] for r in rows]), _stats([r["closed"][m]["r_deg"] for r in rows]))
        best = min(METHODS, key=lambda m: stats[m][0][0] if np.isfinite(stats[m][0][0]) else np.inf)
        ours = (_stats([r["ours"]["t_mm"] for r in ok_rows]), _stats([r["ours"]["r_deg"] for r in ok_rows]))
        bt, br = stats[best]
        ratio_mean_t = ours[0][0] / bt[0]
        out.append(f"### {mode}: {n} sessions x {N_CAPTURES} captures, {NOISE_PX} px corner noise, "
                   f"{ENCODER_NOISE_RAD:g} rad encoder noise\n")
        out.append("| Method | Sessions solved | Mean trans. err (mm) | Median trans. err (mm) | Mean rot. err (deg) "
                   "| Median rot. err (deg) | Mean trans. ratio ours / this |")
        out.append("|---|---:|---:|---:|---:|---:|---:|")
        for m in METHODS:
            (mt, mdt, k), (mr, mdr, _) = stats[m]
            tag = f"**{m}** (best closed form)" if m == best else m
            out.append(f"| OpenCV {tag} | {k}/{n} | {mt:.3f} | {mdt:.3f} | {mr:.4f} | {mdr:.4f} | {ours[0][0] / mt:.2f}x |")
        (mt, mdt, k), (mr, mdr, _) = ours
        out.append(f"| **ours** (`calibrate_handeye`) | {k}/{n} | {mt:.3f} | {mdt:.3f} | {mr:.4f} | {mdr:.4f} | - |")
        ctl = [r["ours_refine"] for r in rows if "error" not in r["ours_refine"]]
        (ct, cdt, ck), (cr, cdr, _) = _stats([c["t_mm"] for c in ctl]), _stats([c["r_deg"] for c in ctl])
        out.append(f"| control: ours + `refine_intrinsics` (exact intrinsics) | {ck}/{n} | {ct:.3f} | {cdt:.3f} | "
                   f"{cr:.4f} | {cdr:.4f} | - |")
        out.append("")
        # paired bootstrap over sessions of mean(ours) / mean(best closed form)
        pair = np.array([(r["ours"]["t_mm"], r["closed"][best]["t_mm"]) for r in ok_rows
                         if np.isfinite(r["closed"][best]["t_mm"])])
        brng = np.random.default_rng(0)
        idx = brng.integers(0, len(pair), (5000, len(pair)))
        boot = pair[idx, 0].mean(1) / pair[idx, 1].mean(1)
        lo, hi = np.percentile(boot, [5, 95])
        cov = [r["ours"]["cov3"] for r in ok_rows]
        z = np.array([r["ours"]["z"] for r in ok_rows])
        per_axis = (z < 3).mean(axis=0) if len(z) else np.full(6, np.nan)
        methods_used = {}
        for r in ok_rows:
            methods_used[r["ours"]["method"]] = methods_used.get(r["ours"]["method"], 0) + 1
        std_t = np.median([np.linalg.norm([r["ours"]["std"][a] for a in ("tx_mm", "ty_mm", "tz_mm")]) for r in ok_rows])
        fired = sum(r["ours"]["intrinsics_warning"] for r in ok_rows)
        rej = sum(r["ours"]["rejected"] for r in ok_rows)
        z_rms = np.sqrt((z**2).mean(axis=0))
        ctl_fired = sum(c["intrinsics_warning"] for c in ctl)
        secs = np.median([r["ours"]["seconds"] for r in ok_rows])
        target = TARGET_RATIO[mode]
        met = ratio_mean_t <= target
        verdicts[mode] = {"best": best, "ratio_mean_t": ratio_mean_t, "target": target, "met": met,
                          "ratio_median_t": ours[0][1] / bt[1], "ratio_mean_r": ours[1][0] / br[0],
                          "ours_median": (ours[1][1], ours[0][1]), "best_median": (br[1], bt[1]),
                          "coverage": float(np.mean(cov)) if cov else float("nan"),
                          "ratio_ci90": (float(lo), float(hi))}
        ref = REFERENCE[mode]
        out.append(f"- Best closed form (lowest mean translation error): **{best}**; ours / {best}: mean translation "
                   f"**{ratio_mean_t:.2f}x** (target <= {target}x: **{'met' if met else 'NOT met'}**; paired bootstrap over "
                   f"sessions, 90 % interval {lo:.2f}-{hi:.2f}x), median "
                   f"translation {ours[0][1] / bt[1]:.2f}x, mean rotation {ours[1][0] / br[0]:.2f}x, median rotation "
                   f"{ours[1][1] / br[1]:.2f}x.")
        out.append(f"- Median errors beside the NOTES reference (deg / mm): best closed form here {br[1]:.4f} / "
                   f"{bt[1]:.3f} (NOTES {ref['closed'][0]} / {ref['closed'][1]}); ours {ours[1][1]:.4f} / "
                   f"{ours[0][1]:.3f} (NOTES gtsam refinement {ref['gtsam'][0]} / {ref['gtsam'][1]}).")
        out.append(f"- 3-sigma coverage of ours (all 6 components within 3x `std_deg_mm`): **{sum(cov)}/{len(cov)}** "
                   f"sessions; per component (rx, ry, rz, tx, ty, tz): "
                   + ", ".join(f"{x:.2f}" for x in per_axis)
                   + f". RMS of |error| / reported sigma per component (1.0 = calibrated std): "
                   + ", ".join(f"{x:.2f}" for x in z_rms)
                   + f". Median reported translation 1-sigma (norm of tx, ty, tz): {std_t:.3f} mm.")
        out.append(f"- Intrinsics warning with exact intrinsics: ours {fired}/{len(ok_rows)} sessions, "
                   f"control with `refine_intrinsics` {ctl_fired}/{len(ctl)} (false alarms); median ours rms "
                   f"{np.median([r['ours']['rms_px'] for r in ok_rows]):.3f} px vs `intrinsics_rms_px` "
                   f"{INTRINSICS_RMS_PX:.3f}.")
        out.append(f"- Closed form chosen by ours' reprojection score: "
                   + ", ".join(f"{m} {c}" for m, c in sorted(methods_used.items(), key=lambda x: -x[1]))
                   + f"; captures rejected in all sessions: {rej}; failed sessions: {n - len(ok_rows)}; "
                   f"median time per `calibrate_handeye`: {secs:.2f} s.")
        out.append("")
    return out, verdicts


def focal_tables(rows_by_mode: dict) -> list[str]:
    out = [f"### fx, fy {100 * (FOCAL_SCALE - 1):.0f} % too large (cx, cy, distortion exact), "
           f"`intrinsics_rms_px={INTRINSICS_RMS_PX:.3f}` passed\n",
           "| Mode | Sessions | Best closed form: mean / median trans. err (mm) | All closed forms: mean trans. err (mm) "
           "| Ours: mean / median trans. err (mm) | Ours: 3-sigma coverage | Ours: intrinsics warning "
           "| Ours + `refine_intrinsics`: mean / median trans. err (mm) | Refine: 3-sigma coverage "
           "| Refine: warning | Refine: median fx, fy (true 600, 602) |",
           "|---|---:|---|---|---|---:|---:|---|---:|---:|---|"]
    for mode, rows in rows_by_mode.items():
        n = len(rows)
        st = {m: _stats([r["closed"][m]["t_mm"] for r in rows]) for m in METHODS}
        best = min(METHODS, key=lambda m: st[m][0] if np.isfinite(st[m][0]) else np.inf)
        allcf = ", ".join(f"{m} {st[m][0]:.2f}" for m in METHODS)
        cells = []
        for key in ("ours", "ours_refine"):
            ok = [r[key] for r in rows if "error" not in r[key]]
            mt, mdt, k = _stats([o["t_mm"] for o in ok])
            cov = sum(o["cov3"] for o in ok)
            fired = sum(o["intrinsics_warning"] for o in ok)
            cells.append((f"{mt:.3f} / {mdt:.3f}" + ("" if k == n else f" ({n - k} failed)"),
                          f"{cov}/{len(ok)}", f"{fired}/{len(ok)}",
                          f"{np.median([o['fx'] for o in ok]):.2f}, {np.median([o['fy'] for o in ok]):.2f}"))
        out.append(f"| {mode} | {n} | {best} {st[best][0]:.3f} / {st[best][1]:.3f} | {allcf} | {cells[0][0]} | "
                   f"{cells[0][1]} | {cells[0][2]} | {cells[1][0]} | {cells[1][1]} | {cells[1][2]} | {cells[1][3]} |")
    out.append("")
    # rotation too, briefly
    out.append("| Mode | Best closed form mean rot. err (deg) | Ours mean rot. err (deg) | Ours + refine mean rot. err (deg) "
               "| Ours median rms (px) | Ours + refine median rms (px) |")
    out.append("|---|---:|---:|---:|---:|---:|")
    for mode, rows in rows_by_mode.items():
        st = {m: _stats([r["closed"][m]["r_deg"] for r in rows])[0] for m in METHODS}
        best = min(st, key=lambda m: st[m] if np.isfinite(st[m]) else np.inf)
        o = [r["ours"] for r in rows if "error" not in r["ours"]]
        f = [r["ours_refine"] for r in rows if "error" not in r["ours_refine"]]
        out.append(f"| {mode} | {best} {st[best]:.4f} | {_stats([x['r_deg'] for x in o])[0]:.4f} | "
                   f"{_stats([x['r_deg'] for x in f])[0]:.4f} | {np.median([x['rms_px'] for x in o]):.3f} | "
                   f"{np.median([x['rms_px'] for x in f]):.3f} |")
    out.append("")
    out.append("Warning rule of `calibrate_handeye` without refinement: fx, fy, cx or cy would move by more "
               "than 4 sigma if they were free (the old rule, final rms > 3 x `intrinsics_rms_px`, compared "
               "residuals that include robot encoder noise with ones that do not, and was removed).")
    out.append("")
    return out


def machine_info() -> dict[str, str]:
    import scipy
    try:
        import importlib.metadata
        gv = importlib.metadata.version("gtsam")
    except Exception:  # pragma: no cover
        gv = "missing"
    try:
        import torch
        tv, th = torch.__version__, str(torch.get_num_threads())
    except Exception:  # pragma: no cover
        tv, th = "missing", "?"
    cpu = cpu_model()
    return {"date": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC"), "platform": platform.platform(),
            "cpu": cpu, "nproc": str(len(os.sched_getaffinity(0))), "torch threads": th,
            "load average at start": " ".join(f"{x:.2f}" for x in os.getloadavg()),
            "python": platform.python_version(), "numpy": np.__version__, "scipy": scipy.__version__,
            "opencv": cv2.__version__, "gtsam": gv, "torch": tv}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sessions", type=int, default=20, help="sessions (seeds) per mode, main comparison")
    ap.add_argument("--focal-sessions", type=int, default=None, help="sessions per mode in the focal study "
                    "(default: same as --sessions)")
    ap.add_argument("--quick", action="store_true", help="smoke run: 3 sessions per mode")
    ap.add_argument("--min-span", type=float, default=0.45,
                    help="smallest board diagonal in the image, as a fraction of its width (default 0.45: close "
                         "boards; 0.25 is a board seen from further away, as a fixed camera usually sees it)")
    ap.add_argument("--out-json", type=Path)
    args = ap.parse_args(argv)
    n_main = 3 if args.quick else args.sessions
    n_focal = min(n_main, args.focal_sessions if args.focal_sessions is not None else n_main)
    info = machine_info()
    wrong = CAMERA.with_intrinsics(K=CAMERA.K * np.array([[FOCAL_SCALE, 1, 1], [1, FOCAL_SCALE, 1], [1, 1, 1]]))
    t0 = time.perf_counter()
    main_rows: dict[str, list] = {m: [] for m in MODES}
    focal_rows: dict[str, list] = {m: [] for m in MODES}
    warnings.simplefilter("ignore")
    for mode in MODES:
        for seed in range(n_main):
            sess = make_session(mode, seed, min_span=args.min_span)
            main_rows[mode].append(run_session(sess, CAMERA, with_refine=True))
            r = main_rows[mode][-1]
            msg = f"[{time.perf_counter() - t0:6.0f}s] {mode} seed {seed}: ours " + \
                  (f"{r['ours']['t_mm']:.3f} mm {r['ours']['r_deg']:.4f} deg" if "error" not in r["ours"] else r["ours"]["error"])
            if seed < n_focal:
                focal_rows[mode].append(run_session(sess, wrong, with_refine=True))
                f = focal_rows[mode][-1]
                msg += " | focal: ours " + (f"{f['ours']['t_mm']:.2f} mm" if "error" not in f["ours"] else "error") + \
                       ", refine " + (f"{f['ours_refine']['t_mm']:.2f} mm" if "error" not in f["ours_refine"] else "error")
            print(msg, file=sys.stderr, flush=True)
    elapsed = time.perf_counter() - t0
    lines = ["Machine: " + "; ".join(f"{k} {v}" for k, v in info.items() if k != "date"), "",
             f"Date: {info['date']}; total run time {elapsed:.0f} s; load average at end "
             + " ".join(f"{x:.2f}" for x in os.getloadavg()), ""]
    t, verdicts = main_tables(main_rows)
    lines += t + focal_tables(focal_rows)
    lines.append("**Verdict**\n")
    for mode, v in verdicts.items():
        lines.append(f"- {mode}: mean translation error ours / best closed form ({v['best']}) = {v['ratio_mean_t']:.2f}x, "
                     f"target <= {v['target']}x: **{'met' if v['met'] else 'NOT met'}** (90 % bootstrap interval "
                     f"{v['ratio_ci90'][0]:.2f}-{v['ratio_ci90'][1]:.2f}x).")
    print("\n".join(lines))
    if args.out_json:
        args.out_json.write_text(json.dumps({"info": info, "main": main_rows, "focal": focal_rows,
                                             "verdicts": verdicts}, indent=1, default=float))


if __name__ == "__main__":
    main()
