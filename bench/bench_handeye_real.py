"""Hand-eye on real sessions: leave-one-capture-out held-out error and time, ours against every
OpenCV closed form, and ours' reported std against its jackknife std.

Run:  python bench/bench_handeye_real.py [--quick] [--realdata DIR]

Prints machine info and one Markdown table per session on stdout (progress on stderr). A
benchmark, not a test: it asserts nothing.

Sessions:

- ``kuka_eye_in_hand`` (real: 28 images of a KUKA wrist camera, 24x17 checkerboard of 15 mm, the
  robot's T_base_flange per image): corners from ``tests/calib/data/kuka_corners.npz`` (the
  project's detector on all 28 images, cached) with that file's plain ``cv2.calibrateCamera``
  intrinsics; poses from the set's ``poses.csv``.
- ``doosan_charuco/handeye`` (real: 31 flange poses and the board pose the original author
  measured in each capture, no images): the corners are the 24 inner ChArUco corners (7x5 squares
  of 30 mm) projected through each measured board pose with the published intrinsics, so every
  method sees exactly the measured board poses (no pixel noise; the inconsistency is the robot's
  and the original pose estimates').
- ``real-like`` (simulated Panda, 20 captures, AprilGrid, 0.3 px corner noise, each logged link
  pose off by N(0, 2 mm) per axis and 0.3 deg rms): the truth is known, so the table adds the error.

Held-out error: for each capture k, every method is fitted on the other captures (a closed form,
then the nuisance board pose fitted to their corners, as ``calibrate_handeye`` scores closed forms;
ours: ``calibrate_handeye`` from scratch on the other captures, noise model re-estimated: the
default ``auto`` with its own leave-one-out over those captures, which picks the estimator (so
the choice is made without capture k: nested), and ``errors-in-variables`` and ``reprojection``
alone, without a leave-one-out) and predicts capture k's corners from its logged pose: rms px
over the left-out captures, and rms mm of the left-out board corners (predicted board pose
against its PnP pose, in the camera). Time: one fit on the whole session (median of the folds'
fit times for the closed forms). Jackknife std: the spread of the leave-one-out estimates,
(n-1)/n scaled. ``--session`` runs one session (each takes 1-3 minutes with ``--quick``).

``--selection-analysis`` (issue 22, minutes per session): every capture held out, the nested choice
approximated as the tool's own whole-procedure jackknife makes it where the session's choice is clear
(``select_candidate`` on the session's leave-one-out errors of the fold's captures; on a near tie the
tool's folds now choose from their own nested leave-one-out, this analysis does not; real nested reruns agreed on 25 of 30 kuka_1
folds and 25 of 29 kuka_3 folds, missing switches where a high-influence capture is left out, so it is
optimistic): held-out ratio against the best closed form with the choice rerun per fold and
held fixed, the folds whose choice differs (and where the left-out capture ranks for the
whole-session choice), and the reported std against the jackknife of those folds per axis (a
closed form refitted from scratch, an estimator from its warm leave-one-out fit). Every 4th
capture alone gives a jackknife that moves 4-12x with the offset on kuka_1 (two captures dominate).

``--every-capture-rerun [--cache DIR]`` (issue 22, the real nested protocol; about n x one fit of CPU
per session, resumable): ``calibrate_handeye`` (default ``auto``, whole-procedure jackknife off) rerun
from scratch on every leave-one-out subset, what its selection saw cached per fold, and the selection
rules replayed on those folds (``replay``: the rule before the tied mean, the tool's rule now and three
alternatives): held-out rms of each against the best closed form on the same folds (paired difference
of squared px and its SE), the folds' choices, the from-scratch jackknife per axis of the folds' T, and
the tool's reported std on the whole session against it. A fold's cache holds only what does not
depend on the rule (every candidate's fit and leave-one-out), so it stays valid when the rule changes.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from bench_handeye import machine_info  # noqa: E402

from calib.handeye import (AXES, Capture, HandEyeConfig, HandEyeError, _nuisance_guess, _predict,  # noqa: E402
                           _theta, calibrate_handeye, closed_forms, fit_nuisance, resolve_symmetric_views)
from calib.intrinsics import fit_T_cam_board  # noqa: E402
from calib.uncertainty import jackknife_cov  # noqa: E402
from calib.render import project_points  # noqa: E402
from calib.targets import AprilGrid, Charuco, Checkerboard  # noqa: E402
from rigtools.camera import Camera  # noqa: E402
from rigtools.logs import read_pose_table  # noqa: E402
from rigtools.se3 import invert, rotvec_from_matrix, se3_exp, transform_points  # noqa: E402

METHODS = ("tsai", "park", "horaud", "andreff", "daniilidis", "shah", "li")
DATA = ROOT / "tests" / "calib" / "data"


def kuka_session(realdata: Path | None):
    z = np.load(DATA / "kuka_corners.npz")
    cam = Camera(1920, 1200, "opencv", z["K"], z["dist"])
    poses = realdata / "kuka_eye_in_hand" / "poses.csv" if realdata else DATA / "kuka_poses.csv"
    t = read_pose_table(poses)
    P = dict(zip(t.images, t.T_world_link))
    obj = Checkerboard(24, 17, 0.015, 0.015).object_points()
    return cam, [Capture(str(n), P[str(n)], obj, u.astype(np.float64)) for n, u in zip(z["images"], z["uv"])], None


def doosan_session(realdata: Path | None):
    base = realdata / "doosan_charuco" / "handeye" if realdata else DATA
    fl = read_pose_table(base / ("flange_poses.csv" if realdata else "doosan_flange_poses.csv"))
    bd = read_pose_table(base / ("board_poses_T_cam_board.csv" if realdata else "doosan_board_poses_T_cam_board.csv"))
    cam = Camera(1280, 720, "opencv", np.array([[898.290, 0, 649.372], [0, 901.070, 362.527], [0, 0, 1]]),
                 np.array([0.011921, 0.723206, 0.00036175, -0.00038162, -2.467262]))
    board = Charuco(7, 5, 0.030, 0.022, "DICT_4X4_50")
    obj = board.object_points()
    caps = []
    for n, L, C in zip(fl.images, fl.T_world_link, bd.T_world_link):
        uv = cam.project(transform_points(C, obj))
        ok = np.all(np.isfinite(uv), axis=1)
        caps.append(Capture(n, L, obj[ok], uv[ok]))
    return cam, caps, None


def real_like_session(seed: int = 1):
    import bench_handeye as B
    T, N, q, Tcbs = B.sample_configurations("eye-in-hand", 20, seed)
    rng = np.random.default_rng(100 + seed)
    L = B.ROBOT.fk(q, B.LINK)
    caps = []
    for k, Tcb in enumerate(Tcbs):
        uv = project_points(B.GRID, B.CAMERA, Tcb)
        ok = np.all(np.isfinite(uv), axis=1)
        xi = np.r_[rng.normal(0, np.deg2rad(0.3) / np.sqrt(3), 3), rng.normal(0, 0.002, 3)]
        caps.append(Capture(f"{k:02d}", L[k] @ se3_exp(xi), B.GRID.object_points()[ok],
                            uv[ok] + rng.normal(0, 0.3, (ok.sum(), 2))))
    return B.CAMERA, caps, T


def _closed_fits(camera, mode, caps, meas):
    """method -> (T, N) fitted on caps (None when the form fails or returns a reflection), seconds."""
    links = [c.T_world_link for c in caps]
    t0 = time.perf_counter()
    forms = closed_forms(mode, links, meas)
    t_forms = (time.perf_counter() - t0) / len(forms)
    out = {}
    for name, (T, N) in forms.items():
        t1 = time.perf_counter()
        if T is None or not np.isfinite(T).all() or abs(np.linalg.det(T[:3, :3]) - 1) > 1e-6:
            out[name] = (None, None, t_forms)
            continue
        N = fit_nuisance(camera, mode, T, caps, N if N is not None else _nuisance_guess(mode, T, links, meas))
        out[name] = (T, N, t_forms + time.perf_counter() - t1)
    return out


def _sq(camera, mode, T, N, c, meas_c):
    """(mean squared px, mean squared mm) of a capture predicted from its logged pose."""
    p = _predict(camera, mode, T, N, c, meas_c)
    return p["px"] ** 2, p["mm"] ** 2


def image_session(realdata: Path, name: str):
    """A real eye-in-hand session from its images (the project's detector, corner order fixed by the
    robot's motion, plain ``cv2.calibrateCamera`` intrinsics on the same corners) and poses.csv."""
    import cv2

    from calib.pipeline import detect_images, list_images
    from calib.targets import load_target
    root = realdata / name
    target = load_target(root / "target.yaml")
    found, _, size = detect_images(target, list_images(root / "images"), progress=False)
    t = read_pose_table(root / "poses.csv")
    P = dict(zip(t.images, t.T_world_link))
    names = [n for n in sorted(found) if n in P]
    obj = target.object_points()
    _, K, dist, _, _ = cv2.calibrateCamera([obj[found[n].ids].astype(np.float32) for n in names],
                                           [found[n].uv.astype(np.float32) for n in names], size, None, None)
    cam = Camera(size[0], size[1], "opencv", K, dist.reshape(-1)[:5])
    caps = [Capture(n, P[n], obj[found[n].ids], found[n].uv.astype(np.float64)) for n in names]
    caps, flipped = resolve_symmetric_views(cam, caps, centre=obj.mean(axis=0))
    print(f"  [{name}] {len(caps)} captures, corner order reversed in {len(flipped)}", file=sys.stderr)
    return cam, caps, None


def _jk_std(th, n):
    """Leave-one-out jackknife std per axis from the folds run (all n, or a subset with --quick:
    the sum over the subset scaled by n / folds)."""
    return np.sqrt((n - 1) / n * n / len(th) * np.sum((th - th.mean(0)) ** 2, axis=0))


def _norms(s):
    return np.linalg.norm(s[:3]), np.linalg.norm(s[3:])


def bench_session(name, camera, caps, T_true, mode="eye-in-hand", *, quick=False, fold_step=None, alone=True):
    meas = [fit_T_cam_board(camera, c.obj, c.uv) for c in caps]
    n = len(caps)
    step = fold_step or (3 if quick else 1)
    folds = range(0, n, step)
    OURS = ("ours", "ours_eiv", "ours_rep")
    sq = {m: [] for m in METHODS + OURS}
    est = {m: [] for m in METHODS + OURS}
    secs = {m: [] for m in METHODS}
    # the folds' estimates do not depend on the whole-procedure jackknife (it changes the std only)
    cfgs = {"ours": HandEyeConfig(whole_procedure_folds=0),
            "ours_eiv": HandEyeConfig(leave_one_out=False, estimator="errors-in-variables", whole_procedure_folds=0),
            "ours_rep": HandEyeConfig(leave_one_out=False, estimator="reprojection", whole_procedure_folds=0)}
    if not alone:
        cfgs = {"ours": cfgs["ours"]}
    cfg = HandEyeConfig(leave_one_out=False, whole_procedure_folds=0)
    chosen = []
    for k in folds:
        keep = [i for i in range(n) if i != k]
        sub, msub = [caps[i] for i in keep], [meas[i] for i in keep]
        for m, (T, N, s) in _closed_fits(camera, mode, sub, msub).items():
            secs[m].append(s)
            if T is None:
                continue
            sq[m].append(_sq(camera, mode, T, N, caps[k], meas[k]))
            est[m].append(T)
        for key, c in cfgs.items():
            try:
                r = calibrate_handeye(camera, sub, mode=mode, config=c)
                sq[key].append(_sq(camera, mode, r.T, r.T_nuisance, caps[k], meas[k]))
                est[key].append(r.T)
                if key == "ours":
                    chosen.append(r.estimator)
            except HandEyeError as exc:
                print(f"  fold {k}: {key} refused: {exc}", file=sys.stderr)
        print(f"  [{name}] fold {k + 1}/{n}", file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    full = calibrate_handeye(camera, caps, mode=mode)
    t_ours = time.perf_counter() - t0
    t0 = time.perf_counter()
    calibrate_handeye(camera, caps, mode=mode, config=HandEyeConfig(whole_procedure_folds=0))
    t_ours_nowp = time.perf_counter() - t0
    t0 = time.perf_counter()
    calibrate_handeye(camera, caps, mode=mode, config=cfg)
    t_ours_nolo = time.perf_counter() - t0
    full_cf = _closed_fits(camera, mode, caps, meas)
    t0 = time.perf_counter()
    full_rep = calibrate_handeye(camera, caps, mode=mode, config=HandEyeConfig(estimator="reprojection",
                                                                                whole_procedure_folds=0))
    t_rep = time.perf_counter() - t0
    t0 = time.perf_counter()
    full_eiv = calibrate_handeye(camera, caps, mode=mode, config=HandEyeConfig(estimator="errors-in-variables",
                                                                                whole_procedure_folds=0))
    t_eiv = time.perf_counter() - t0
    lines = [f"### {name}: {n} captures ({len(list(folds))} held out, every {step})\n",
             "| Method | Held-out rms (px) | Held-out rms at the board (mm) | Folds solved | Time per fit (s) "
             "| Jackknife std rot / trans (deg / mm) |" + (" Error vs truth rot / trans (deg / mm) |" if T_true is not None else ""),
             "|---|---:|---:|---:|---:|---:|" + ("---:|" if T_true is not None else "")]
    best_cf = None
    for m in METHODS + OURS:
        if not sq[m]:
            lines.append(f"| {m} | - | - | 0/{len(list(folds))} | - | - |" + (" - |" if T_true is not None else ""))
            continue
        a = np.array(sq[m])
        px, mm = np.sqrt(a[:, 0].mean()), np.sqrt(a[:, 1].mean())
        fulls = {"ours": full, "ours_eiv": full_eiv, "ours_rep": full_rep}
        ref = fulls[m].T if m in fulls else (full_cf[m][0] if full_cf[m][0] is not None else est[m][0])
        jk = _jk_std(np.array([_theta(ref, T) for T in est[m]]), n)
        jr, jt = _norms(jk)
        t = (f"{t_ours:.2f} ({t_ours_nowp:.2f} without the whole-procedure jackknife, {t_ours_nolo:.2f} without "
             "either leave-one-out)" if m == "ours"
             else f"{t_rep:.2f}" if m == "ours_rep" else f"{t_eiv:.2f}" if m == "ours_eiv" else f"{np.median(secs[m]):.3f}")
        picks = ", ".join(f"{chosen.count(e)} {e}" for e in sorted(set(chosen)))
        label = {"ours": f"**ours** (default `auto`; folds chose {picks})", "ours_eiv": "ours, `errors-in-variables`",
                 "ours_rep": "ours, `reprojection`"}.get(m, "OpenCV " + m)
        row = f"| {label} | {px:.3f} | {mm:.2f} | {len(a)}/{len(list(folds))} | {t} | {jr:.4f} / {jt:.3f} |"
        if T_true is not None:
            T_fit = fulls[m].T if m in fulls else full_cf[m][0]
            if T_fit is None:
                row += " - |"
            else:
                e = _theta(T_true, T_fit)
                row += f" {np.linalg.norm(e[:3]):.4f} / {np.linalg.norm(e[3:]):.3f} |"
        lines.append(row)
        if m not in OURS and (best_cf is None or px < best_cf[1]):
            best_cf = (m, px)
    s = full.std_deg_mm
    rep = np.array([s[k] for k in AXES])
    # the whole-procedure jackknife: `calib handeye` from scratch on each fold, as a user would run it
    jk = _jk_std(np.array([_theta(full.T, T) for T in est["ours"]]), n)
    rr, rt = _norms(rep)
    jr, jt = _norms(jk)
    lines.append("")
    sel = full.selection or {}
    lines.append(f"- `auto` on the whole session chose `{full.estimator}` (own leave-one-out rms "
                 + ", ".join(f"{k} {v:.3f} px" for k, v in sel.get("leave_one_out_rms_px", {}).items())
                 + f"; tied with the best: {', '.join(sel.get('ties', []))}).")
    lines.append(f"- Ours on the whole session: rms {full.rms_px:.3f} px, own leave-one-out prediction "
                 f"{full.loo['rms_px']:.3f} px / {full.loo['rms_mm']:.2f} mm; noise model estimated: corner "
                 f"{full.noise['sigma_px']:.3f} px, robot pose {full.noise['robot_pose_mm']:.3f} mm / "
                 f"{full.noise['robot_pose_deg']:.4f} deg per axis; board scatter {full.consistency['board_scatter_mm']:.2f} mm"
                 f" / {full.consistency['board_scatter_deg']:.3f} deg; warnings: {len(full.warnings)}.")
    w = full.whole_procedure
    if w is not None:
        lines.append(f"- Reported std: {full.std_source} (the tool's own whole-procedure jackknife over {w['folds']} "
                     f"folds: rotation {_norms([w['std'][k] for k in AXES])[0]:.4f} deg, translation "
                     f"{_norms([w['std'][k] for k in AXES])[1]:.3f} mm; bound {w['bound_std_ratio']:.2f}x)."
                     + (" Model std: rotation {:.4f} deg, translation {:.3f} mm.".format(
                         *_norms([w['model_std'][k] for k in AXES])) if w["model_std"] else ""))
    lines.append(f"- Reported std vs the whole-procedure jackknife of the held-out folds (`calib handeye` from "
                 f"scratch on each, nested estimator choice; norm over axes): rotation {rr:.4f} vs {jr:.4f} deg "
                 f"(**{rr / jr:.2f}x**), translation {rt:.3f} vs {jt:.3f} mm (**{rt / jt:.2f}x**); per axis "
                 + ", ".join(f"{k.split('_')[0]} {a / b:.2f}x" for k, a, b in zip(s, rep, jk)) + " (target 0.5-2x).")
    if best_cf is not None and sq["ours"]:
        a = np.array(sq["ours"])
        b = np.array(sq[best_cf[0]])
        if len(a) == len(b):
            d = a[:, 0] - b[:, 0]
            se = float(np.std(d, ddof=1) / np.sqrt(len(d)))
            paired = (f"; paired per-fold difference of squared px {d.mean():+.3f} +- {se:.3f} (one standard error): "
                      + ("within one standard error or better" if d.mean() <= se else "WORSE beyond one standard error"))
        else:
            paired = ""
        lines.append(f"- Held-out rms ours / best closed form ({best_cf[0]}): "
                     f"**{np.sqrt(a[:, 0].mean()) / best_cf[1]:.3f}x**{paired}.")
    for label, f in (("errors-in-variables", full_eiv), ("reprojection", full_rep)):
        s2 = f.std_deg_mm
        rep2 = np.array([s2[k] for k in AXES])
        jk2 = np.array([f.jackknife_std[k] for k in AXES])
        lines.append(f"- `{label}` alone: reported std vs its internal jackknife std: rotation "
                     f"{_norms(rep2)[0] / _norms(jk2)[0]:.2f}x, translation {_norms(rep2)[1] / _norms(jk2)[1]:.2f}x; "
                     f"own leave-one-out {f.loo['rms_px']:.3f} px.")
    lines.append("")
    return lines


def selection_analysis(name, camera, caps, mode="eye-in-hand"):
    """Markdown lines of ``--selection-analysis`` (see the module docstring)."""
    import calib.handeye as H
    seen = {}

    def spy(loos, spreads, **kw):              # the session's own selection inputs (not the folds')
        if len(next(iter(loos.values()))["per_capture"]) == len(caps):
            seen["loos"], seen["spreads"] = loos, dict(spreads)
        return select(loos, spreads, **kw)

    select, H.select_candidate = H.select_candidate, spy
    try:
        t0 = time.process_time()
        full = calibrate_handeye(camera, caps, mode=mode)
        cpu = time.process_time() - t0
    finally:
        H.select_candidate = select
    loos, spreads = seen["loos"], seen["spreads"]
    names = [c.name for c in caps]
    meas = [fit_T_cam_board(camera, c.obj, c.uv) for c in caps]
    E = {k: np.array([v["per_capture"][n]["px"] ** 2 for n in names]) for k, v in loos.items()}
    forms = [k for k in E if k.startswith(H.CLOSED_FORM)]
    best = min(forms, key=lambda k: E[k].mean())
    picks, th = [], []
    for k in range(len(caps)):
        pick, _ = select(H._restrict(loos, names[:k] + names[k + 1:]), spreads)
        picks.append(pick)
        if pick.startswith(H.CLOSED_FORM):
            sub = caps[:k] + caps[k + 1:]
            T = closed_forms(mode, [c.T_world_link for c in sub], meas[:k] + meas[k + 1:])[pick[len(H.CLOSED_FORM):]][0]
            th.append(_theta(full.T, T))
        elif pick == full.estimator:
            th.append(full.loo["thetas"][k])
        else:
            th.append(np.full(6, np.nan))       # an estimator other than the session's: no warm fold fit here

    def versus(e):
        d = e - E[best]
        se = float(np.std(d, ddof=1) / np.sqrt(len(d)))
        return f"{np.sqrt(e.mean() / E[best].mean()):.3f}x ({d.mean():+.3f} +- {se:.3f} sq. px, {d.mean() / se:+.2f} SE)"

    rerun = np.array([E[p][k] for k, p in enumerate(picks)])
    counts = ", ".join(f"{picks.count(p)} {p}" for p in sorted(set(picks)))
    lines = [f"### {name}: selection analysis, all {len(caps)} captures held out\n",
             f"- `auto` chose `{full.estimator}` ({cpu:.1f} s CPU for `calibrate_handeye`); best closed form on "
             f"held-out error: {best}. Held-out ours / best: choice rerun per fold ({counts}) {versus(rerun)}; "
             f"the session's choice held fixed {versus(E[full.estimator])}."]
    for k, p in enumerate(picks):
        if p != full.estimator:
            d = E[full.estimator] - E[p]
            rank = int(np.sum(d < d[k])) + 1
            lines.append(f"- fold {names[k]} chose `{p}`: at the left-out capture {p} {E[p][k]:.2f} sq. px, "
                         f"{full.estimator} {E[full.estimator][k]:.2f}; that capture ranks {rank} of {len(caps)} "
                         f"for {full.estimator} against it (1: where {full.estimator} is best)")
    th = np.array(th)
    if np.isfinite(th).all():
        jk = np.sqrt(np.diag(jackknife_cov(th)))
        rep = np.array([full.std_deg_mm[a] for a in AXES])
        own = np.array([full.whole_procedure["std"][a] for a in AXES]) if full.whole_procedure else np.full(6, np.nan)
        lines.append(f"- Reported std ({full.std_source}) / jackknife of these folds: rotation "
                     f"{_norms(rep)[0] / _norms(jk)[0]:.2f}x, translation {_norms(rep)[1] / _norms(jk)[1]:.2f}x; per axis "
                     + ", ".join(f"{a.split('_')[0]} {x:.2f}x" for a, x in zip(AXES, rep / jk))
                     + "; reported " + " ".join(f"{x:.4g}" for x in rep) + ", all-fold jackknife "
                     + " ".join(f"{x:.4g}" for x in jk) + ", the tool's own 10-group one "
                     + " ".join(f"{x:.4g}" for x in own) + " (deg, mm).")
    lines.append("")
    return lines


def rerun_fold(camera, caps, meas, k, mode="eye-in-hand"):
    """One fold of the every-capture rerun protocol: ``calibrate_handeye`` (default ``auto``, no
    whole-procedure jackknife: it changes the std only) from scratch on every capture but ``k``, as a
    user would run it, with what its selection saw recorded (each candidate's T, N on the fold, its own
    leave-one-out over the fold's captures and spread), each candidate's and each bench closed form's
    prediction of capture k. Everything a selection rule needs to be replayed offline on this fold."""
    import calib.handeye as H
    seen = {}
    inner = H.candidate_leave_one_out

    def spy(camera_, mode_, captures_, meas_, config_, cands_):
        loos, spreads = inner(camera_, mode_, captures_, meas_, config_, cands_)
        seen.update(captures=[c.name for c in captures_], cands=cands_, loos=loos, spreads=spreads)
        return loos, spreads

    sub, msub = caps[:k] + caps[k + 1:], meas[:k] + meas[k + 1:]
    H.candidate_leave_one_out = spy
    try:
        t0 = time.process_time()
        r = calibrate_handeye(camera, sub, mode=mode, config=HandEyeConfig(whole_procedure_folds=0))
        cpu = time.process_time() - t0
    finally:
        H.candidate_leave_one_out = inner
    pred = {m: _predict(v[2], mode, v[0], v[1], caps[k], meas[k]) for m, v in seen["cands"].items()}
    bench_cf = {}
    for m, (T, N, _) in _closed_fits(camera, mode, sub, msub).items():
        if T is not None:
            bench_cf[m] = {"T": T, "N": N, **_predict(camera, mode, T, N, caps[k], meas[k])}
    return {"left_out": caps[k].name, "chosen": r.estimator, "T": r.T, "cpu_s": cpu,
            "captures_used": seen["captures"], "rejected": dict(r.captures_rejected),
            "cands": {m: {"T": v[0], "N": v[1], "K": v[2].K, "dist": np.asarray(v[2].dist)}
                      for m, v in seen["cands"].items()},
            "pred": pred, "bench_closed_forms": bench_cf,
            "loos": {m: {"per_capture": v[0]["per_capture"], "thetas": v[0]["thetas"]} for m, v in seen["loos"].items()},
            "spreads": seen["spreads"]}


def every_capture_rerun(key, camera, caps, cache: Path, mode="eye-in-hand"):
    """``--every-capture-rerun``: ``rerun_fold`` for every capture, each fold cached as
    ``cache/<session>/<k>.pkl`` (a rerun resumes; delete the folder after changing the code). Returns
    the folds."""
    import pickle
    d = cache / key
    d.mkdir(parents=True, exist_ok=True)
    meas = [fit_T_cam_board(camera, c.obj, c.uv) for c in caps]
    folds = []
    for k in range(len(caps)):
        f = d / f"{k:03d}.pkl"
        if f.exists():
            folds.append(pickle.loads(f.read_bytes()))
            continue
        r = rerun_fold(camera, caps, meas, k, mode)
        tmp = f.with_suffix(".tmp")
        tmp.write_bytes(pickle.dumps(r))
        tmp.rename(f)
        folds.append(r)
        print(f"  [{key}] fold {k + 1}/{len(caps)}: chose {r['chosen']} ({r['cpu_s']:.1f} s CPU)",
              file=sys.stderr, flush=True)
    return folds


RULES = ("current", "rank", "mean-regular", "mean-if-lowest", "tied-mean")


def replay(camera, caps, fold, rule, mode="eye-in-hand"):
    """The choice ``rule`` makes on one cached fold (``rerun_fold``) and its T and prediction of the
    left-out capture: ``current`` (``select_candidate`` alone, what the cache was made with), ``tied-mean``
    (``choose``: the mean of the tied as a candidate, the tool's rule now) or ``rank`` (among the tied,
    the smallest mean rank of the per-capture errors; for comparison)."""
    import calib.handeye as H
    byname = {c.name: c for c in caps}
    sub = [byname[n] for n in fold["captures_used"]]
    meas = [fit_T_cam_board(camera, c.obj, c.uv) for c in sub]
    k = next(i for i, c in enumerate(caps) if c.name == fold["left_out"])
    # (a cache made by code that has the tied mean may hold it: the rules here start from the others)
    cands = {m: (v["T"], v["N"], Camera(camera.width, camera.height, camera.model, v["K"], v["dist"]),
                 None, None, None, None) for m, v in fold["cands"].items() if m != H.TIED_MEAN}
    loos = {m: (v, None) for m, v in fold["loos"].items() if m != H.TIED_MEAN}
    spreads = fold["spreads"]
    if rule == "tied-mean":
        pick, _ = H.choose(camera, mode, sub, meas, loos, spreads, cands)
        if pick == H.TIED_MEAN:
            T, N = cands[pick][0], cands[pick][1]
            return pick, T, _predict(camera, mode, T, N, caps[k], fit_T_cam_board(camera, caps[k].obj, caps[k].uv))
        return pick, fold["cands"][pick]["T"], fold["pred"][pick]
    pick, info = H.select_candidate({m: v[0] for m, v in loos.items()}, spreads)
    if rule in ("mean-regular", "mean-if-lowest") and info is not None and len(info["ties"]) > 1:
        # the tied mean as one more candidate of select_candidate (spread tie-break and all), or chosen
        # only when its leave-one-out error is the lowest
        members = info["ties"]
        T, (loo, _) = H.tied_mean_leave_one_out(camera, mode, {m: cands[m][0] for m in members},
                                                {m: loos[m][0] for m in members}, sub, meas)
        dist = 1e3 * float(np.median([np.linalg.norm(C[:3, 3]) for C in meas]))
        all_loos = {**{m: v[0] for m, v in loos.items()}, H.TIED_MEAN: loo}
        all_spreads = {**spreads, H.TIED_MEAN: H.spread_at_board_mm(jackknife_cov(loo["thetas"]), dist)}
        p2, info2 = H.select_candidate(all_loos, all_spreads)
        if rule == "mean-if-lowest":
            p2 = H.TIED_MEAN if info2["best_leave_one_out"] == H.TIED_MEAN else pick
        if p2 == H.TIED_MEAN:
            N = fit_nuisance(camera, mode, T, sub, _nuisance_guess(mode, T, [c.T_world_link for c in sub], meas))
            return p2, T, _predict(camera, mode, T, N, caps[k], fit_T_cam_board(camera, caps[k].obj, caps[k].uv))
        pick = p2
    if rule == "rank" and info is not None and len(info["ties"]) > 1:
        names = sorted(fold["loos"][pick]["per_capture"])
        E = np.array([[fold["loos"][m]["per_capture"][n]["px"] for n in names] for m in info["ties"]])
        ranks = np.argsort(np.argsort(E, axis=0), axis=0).mean(1)
        pick = info["ties"][int(np.argmin(ranks))]
    return pick, fold["cands"][pick]["T"], fold["pred"][pick]


def rerun_report(name, camera, caps, folds, *, full: dict | None = None):
    """Markdown lines of ``--every-capture-rerun``: per rule, the held-out rms against the best closed
    form on the same folds (paired per-capture difference of squared px, its SE), the folds' choices,
    and the from-scratch jackknife per axis of the folds' T (against ``full``'s reported std when
    given: rule -> {"T": (4, 4), "std": (6,)})."""
    bench = {m: np.array([f["bench_closed_forms"][m]["px"] ** 2 if m in f["bench_closed_forms"] else np.nan
                          for f in folds]) for m in METHODS}
    bench = {m: v for m, v in bench.items() if np.isfinite(v).all()}
    best = min(bench, key=lambda m: bench[m].mean())
    lines = [f"### {name}: every capture held out, `calibrate_handeye` rerun from scratch on each of {len(folds)} "
             f"subsets", "", f"Best closed form on these folds: {best} ({np.sqrt(bench[best].mean()):.3f} px); "
             f"CPU per fold {np.median([f['cpu_s'] for f in folds]):.1f} s (median).", "",
             "| Rule | folds chose | held-out rms (px) | ratio | paired diff of sq. px +- SE | in SE | "
             "from-scratch jackknife rx ry rz (deg) tx ty tz (mm) | reported / jackknife per axis |",
             "|---|---|---:|---:|---:|---:|---|---|"]
    out = {}
    for rule in RULES:
        picks, Ts, e = [], [], []
        for f in folds:
            p, T, pr = replay(camera, caps, f, rule)
            picks.append(p)
            Ts.append(T)
            e.append(pr["px"] ** 2)
        e = np.array(e)
        d = e - bench[best]
        se = float(np.std(d, ddof=1) / np.sqrt(len(d)))
        ref = full[rule]["T"] if full and rule in full else Ts[0]
        jk = np.sqrt(np.diag(jackknife_cov(np.array([_theta(ref, T) for T in Ts]))))
        counts = ", ".join(f"{picks.count(p)} {p}" for p in sorted(set(picks), key=lambda p: -picks.count(p)))
        ratio = (" ".join(f"{a:.2f}" for a in np.asarray(full[rule]["std"]) / jk)
                 if full and rule in full else "-")
        lines.append(f"| {rule} | {counts} | {np.sqrt(e.mean()):.3f} | {np.sqrt(e.mean() / bench[best].mean()):.3f}x | "
                     f"{d.mean():+.3f} +- {se:.3f} | {d.mean() / se:+.2f} | " + " ".join(f"{x:.4g}" for x in jk)
                     + f" | {ratio} |")
        out[rule] = {"picks": picks, "sq_px": e.tolist(), "jk_std": jk.tolist()}
    lines.append("")
    return lines


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="hold out every third capture only")
    ap.add_argument("--fold-step", type=int, default=None, help="hold out every N-th capture (overrides --quick)")
    ap.add_argument("--skip-alone", action="store_true",
                    help="no held-out folds for the two estimators alone (ours and the closed forms only)")
    ap.add_argument("--selection-analysis", action="store_true",
                    help="instead of the held-out folds: the selection analysis over every capture (see above)")
    ap.add_argument("--every-capture-rerun", action="store_true",
                    help="instead of the held-out folds: calibrate_handeye rerun from scratch without each capture in "
                         "turn, its selection's inputs cached (--cache), scored by replaying the selection rules")
    ap.add_argument("--cache", type=Path, default=Path("/tmp/handeye_rerun_cache"),
                    help="folder of --every-capture-rerun's per-fold results (resumable)")
    ap.add_argument("--realdata", type=Path, default=None, help="the realdata folder (default: the cached fixtures)")
    ap.add_argument("--session", choices=("kuka", "doosan", "real-like", "kuka_1", "kuka_3"), action="append",
                    help="run only this session (repeatable; default: kuka, doosan, real-like; kuka_1 and kuka_3 "
                         "need --realdata: their images are detected)")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    info = machine_info()
    t0 = time.perf_counter()
    out = ["Machine: " + "; ".join(f"{k} {v}" for k, v in info.items() if k != "date"), ""]
    sessions = (("kuka", "kuka_eye_in_hand (real)", kuka_session),
                ("doosan", "doosan_charuco/handeye (real poses)", doosan_session),
                ("real-like", "real-like simulated session (2 mm / 0.3 deg robot-pose noise)", lambda _: real_like_session()),
                ("kuka_1", "kuka_1_eye_in_hand (real, images detected)",
                 lambda r: image_session(r, "kuka_1_eye_in_hand")),
                ("kuka_3", "kuka_3_eye_in_hand (real, images detected, corner order fixed)",
                 lambda r: image_session(r, "kuka_3_eye_in_hand")))
    for key, name, make in sessions:
        if (args.session and key not in args.session) or (not args.session and key.startswith("kuka_")):
            continue
        cam, caps, T_true = make(args.realdata)
        if args.every_capture_rerun:
            folds = every_capture_rerun(key, cam, caps, args.cache)
            t0 = time.process_time()
            whole = calibrate_handeye(cam, caps, mode="eye-in-hand")     # the reported std, the tool's rule
            cpu = time.process_time() - t0
            out += rerun_report(name, cam, caps, folds,
                                full={"tied-mean": {"T": whole.T, "std": [whole.std_deg_mm[a] for a in AXES]}})
            out.append(f"- On the whole session `auto` chose `{whole.estimator}`; reported std ({whole.std_source}) "
                       + " ".join(f"{whole.std_deg_mm[a]:.4g}" for a in AXES) + f" (deg, mm); `calibrate_handeye` "
                       f"{cpu:.1f} s CPU; warnings {len(whole.warnings)}.\n")
            print("\n".join(out[-12:]), file=sys.stderr, flush=True)
            continue
        if args.selection_analysis:
            out += selection_analysis(name, cam, caps)
            print("\n".join(out[-8:]), file=sys.stderr, flush=True)
            continue
        out += bench_session(name, cam, caps, T_true, quick=args.quick, fold_step=args.fold_step,
                             alone=not args.skip_alone)
        print("\n".join(out[-40:]), file=sys.stderr, flush=True)
    out.append(f"Date: {info['date']}; total run time {time.perf_counter() - t0:.0f} s; load average at end "
               + " ".join(f"{x:.2f}" for x in os.getloadavg()))
    print("\n".join(out))


if __name__ == "__main__":
    main()
