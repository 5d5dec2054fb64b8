"""Monte Carlo coverage of ``calibrate_handeye``'s reported std on simulated Franka sessions with
real sessions' errors (issue 22 item 3).

Run:  python bench/bench_handeye_coverage.py run --scenario clean joints all --seeds 0-59 --out DIR [--folds N]
      python bench/bench_handeye_coverage.py table --out DIR [DIR ...]
      python bench/bench_handeye_coverage.py complete --runs OLD_DIR --out DIR
      python bench/bench_handeye_coverage.py retruth --runs OLD_DIR --out DIR

``run`` appends one JSON line per session to ``DIR/<scenario>.jsonl``, seed by seed over the scenarios
given, and skips the (scenario, seed) pairs already there (resumable; processes may split the seeds). ``table`` prints
the Markdown coverage table over every line found. A benchmark: it asserts nothing.

Sessions (``calib.synthetic.franka_session_with_errors``): eye-in-hand on the builtin Panda's
``panda_link8``, a 9x6 checkerboard of 30 mm on the table, a 640x480 RealSense-like camera
(fx 615, k1 -0.04, k2 0.02), 8-15 captures, corners projected with 0.10 px noise per coordinate,
1e-4 rad encoder noise. Scenarios (``SCENARIOS``): each error source alone and all together.

Per session and axis (rx ry rz in deg about the camera's axes, tx ty tz in mm in the link frame)
the true error of ours and whether it lies within 1 and 2 std of: the model (gtsam marginal or
sandwich; a chosen closed form has none), the internal jackknife (warm-started leave-one-out),
the whole-procedure jackknife, the std after the whole-procedure test (``before_lens_test``: what
``calibrate_handeye`` reported before the lens test, ``calib.handeye.intrinsics_bias``; where the lens
is rejected and refitted, the first pass's, with the given lens, beside the refitted T's error), and the
reported std. Baseline on the same sessions: the OpenCV
closed form that ``calibrate_handeye`` scores best (lowest corner rms after fitting the board
pose, truth-free), and every closed form's error.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without install
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_handeye import axis_errors, machine_info  # noqa: E402

from calib.handeye import (AXES, HandEyeConfig, _deg_mm_jacobian, _nuisance_guess, calibrate_handeye,  # noqa: E402
                           diagnose, intrinsics_bias)
from calib.intrinsics import fit_T_cam_board  # noqa: E402
from calib.synthetic import SessionErrors, franka_session_with_errors  # noqa: E402
from calib.targets import Checkerboard  # noqa: E402
from rigtools.camera import Camera  # noqa: E402
from rigtools.se3 import make_transform, matrix_from_rotvec  # noqa: E402

CAMERA = Camera(640, 480, "opencv", [[615.0, 0, 321.3], [0, 615.5, 238.2], [0, 0, 1]], [-0.04, 0.02, 0.0, 0.0, 0.0])
TARGET = Checkerboard(9, 6, 0.03, 0.03)
JOINTS = {"joint_offset_deg": (0.1, 0.3)}
LINKS = {"link_length_mm": 0.5}
LENS = {"given_distortion": "none"}          # the true K without distortion (one real session's rig)
BOARD = {"board_sag_mm": 0.3}
SCENARIOS = {"clean": SessionErrors(), "joints": SessionErrors(**JOINTS), "links": SessionErrors(**LINKS),
             "intrinsics": SessionErrors(**LENS), "k1-off": SessionErrors(given_distortion="k1-off", k1_error=0.03),
             "board": SessionErrors(**BOARD), "all": SessionErrors(**JOINTS, **LINKS, **LENS, **BOARD)}
STDS = ("model", "internal_jackknife", "whole_procedure", "before_lens_test", "reported")


def run_one(scenario: str, seed: int, folds: int, link_origins: bool | str = "auto") -> dict:
    s = franka_session_with_errors(TARGET, CAMERA, errors=SCENARIOS[scenario], seed=seed)
    t0 = time.process_time()
    res = calibrate_handeye(s.camera_given, s.captures, mode="eye-in-hand",
                            config=HandEyeConfig(whole_procedure_folds=folds, link_origins=link_origins))
    cpu = time.process_time() - t0
    meas = [fit_T_cam_board(s.camera_given, c.obj, c.uv) for c in s.captures]
    d = diagnose(s.camera_given, "eye-in-hand", s.captures, meas)
    w = res.whole_procedure
    vec = lambda dct: None if dct is None else [dct[a] for a in AXES]   # noqa: E731
    return {"scenario": scenario, "seed": seed, "captures": len(s.captures), "folds": folds, "cpu_s": cpu,
            "link_origins": link_origins,
            "link_error_test": (res.joint_offsets or {}).get("link_error_test"),
            "estimator": res.estimator, "rms_px": res.rms_px, "warnings": res.warnings,
            "error": axis_errors(res.T, s.T_link_cam).tolist(),
            "error_identifiable": axis_errors(res.T, s.T_link_cam_identifiable).tolist(),
            "std": {"model": vec(w["model_std"]) if w is not None else vec(res.std_deg_mm),
                    "internal_jackknife": vec(res.jackknife_std),
                    "whole_procedure": vec(w["std"]) if w is not None else None,
                    "before_lens_test": vec(res.intrinsics_bias["std_before"]) if res.intrinsics_bias else None,
                    "reported": vec(res.std_deg_mm)},
            "lens_rejected": bool(res.intrinsics_bias and res.intrinsics_bias["rejected"]),
            "closed_form_best": d["best"][1],
            "closed_form_error": {m: axis_errors(T, s.T_link_cam).tolist() for m, (T, _) in d["fits"].items()},
            "closed_form_error_identifiable": {m: axis_errors(T, s.T_link_cam_identifiable).tolist()
                                               for m, (T, _) in d["fits"].items()}}


def complete_with_lens_test(row: dict) -> dict:
    """A record of a run made before the lens test existed, completed with it: the session rebuilt
    from its seed, the estimate rebuilt from its recorded error, ``calib.handeye.intrinsics_bias``
    on them (board pose started from the captures' PnP poses), and the reported std per axis as
    ``calibrate_handeye`` forms it (``sqrt(std^2 + (J b)^2)`` when rejected, ``b`` the bias estimate
    ``intrinsics_bias`` gives, J to deg / mm)."""
    s = franka_session_with_errors(TARGET, CAMERA, errors=SCENARIOS[row["scenario"]], seed=row["seed"])
    e = np.asarray(row["error"])
    T = make_transform(s.T_link_cam[:3, :3] @ matrix_from_rotvec(np.deg2rad(e[:3])), s.T_link_cam[:3, 3] + e[3:] / 1e3)
    meas = [fit_T_cam_board(s.camera_given, c.obj, c.uv) for c in s.captures]
    N = _nuisance_guess("eye-in-hand", T, [c.T_world_link for c in s.captures], meas)
    b = intrinsics_bias(s.camera_given, "eye-in-hand", s.captures, T, N)
    before = np.asarray(row["std"]["reported"])
    after = np.sqrt(before**2 + (_deg_mm_jacobian(T) @ np.asarray(b["b_local"])) ** 2) if b["rejected"] else before
    std = {**row["std"], "before_lens_test": before.tolist(), "reported": after.tolist()}
    return {**row, "std": std, "lens_rejected": b["rejected"], "lens_test": "applied to the saved estimate"}


def retruth(row: dict) -> dict:
    """A record's errors against the identifiable truth recomputed from its errors against the nominal
    one (``error``, ``closed_form_error``), with the session rebuilt from its seed: session 15 found the
    truth missing the last joint's origin error along its axis (``franka_session_with_errors``)."""
    s = franka_session_with_errors(TARGET, CAMERA, errors=SCENARIOS[row["scenario"]], seed=row["seed"])

    def again(e):
        e = np.asarray(e)
        T = make_transform(s.T_link_cam[:3, :3] @ matrix_from_rotvec(np.deg2rad(e[:3])), s.T_link_cam[:3, 3] + e[3:] / 1e3)
        return axis_errors(T, s.T_link_cam_identifiable).tolist()
    return {**row, "error_identifiable": again(row["error"]),
            "closed_form_error_identifiable": {m: again(e) for m, e in row["closed_form_error"].items()},
            "truth": "identifiable, session 15"}


def _seeds(spec: str) -> list[int]:
    a, _, b = spec.partition("-")
    return list(range(int(a), int(b or a) + 1))


def _load(out: Path) -> list[dict]:
    rows = []
    for f in sorted(out.glob("*.jsonl")):
        rows += [json.loads(x) for x in f.read_text().splitlines() if x.strip()]
    return rows


def _frac(hits: np.ndarray) -> str:
    p = float(np.mean(hits))
    return f"{100 * p:.1f} +- {100 * np.sqrt(p * (1 - p) / hits.size):.1f}"


def _norm_mm(e: np.ndarray) -> np.ndarray:
    return np.linalg.norm(np.asarray(e)[..., 3:], axis=-1)


def table(rows: list[dict], *, truth: str = "identifiable") -> list[str]:
    """Coverage per scenario and std source (1 / 2 std, +- the binomial standard error, over the
    sessions x 6 axes) and the translation error of ours against the closed forms, against the
    ``identifiable`` truth (``FrankaSession.T_link_cam_identifiable``) or the ``nominal`` one."""
    key = "error_identifiable" if truth == "identifiable" else "error"
    cf_key = "closed_form_" + key
    order = [k for k in SCENARIOS if any(r["scenario"] == k for r in rows)]
    out = ["| Scenario | Sessions (axes) | Folds | " + " | ".join(f"{k}: 1 / 2 std (%)" for k in STDS)
           + " | per axis, reported, 1 std (%) rx ry rz tx ty tz |",
           "|---|---:|---|" + "---:|" * len(STDS) + "---|"]
    acc = ["| Scenario | `auto` chose | |t err| ours, median / mean (mm) | best-scored closed form | "
           "best closed form in hindsight (median mm) | ours / that | |rot err| ours / best-scored (deg, median) |",
           "|---|---|---:|---:|---:|---:|---:|"]
    for sc in order:
        rs = [r for r in rows if r["scenario"] == sc]
        err = np.abs(np.array([r[key] for r in rs]))
        cells = []
        for k in STDS:
            have = [i for i, r in enumerate(rs) if r["std"][k] is not None]
            if not have:
                cells.append("-")
                continue
            z = err[have] / np.maximum(np.array([rs[i]["std"][k] for i in have]), 1e-300)
            note = "" if len(have) == len(rs) else f" ({len(have)})"
            cells.append(f"{_frac(z < 1)} / {_frac(z < 2)}{note}")
        zr = err / np.maximum(np.array([r["std"]["reported"] for r in rs]), 1e-300)
        per_axis = " ".join(f"{100 * np.mean(zr[:, j] < 1):.0f}" for j in range(6))
        folds = sorted({r["folds"] for r in rs})
        rej = sum(r.get("lens_rejected", False) for r in rs)
        out.append(f"| {sc} | {len(rs)} ({err.size}); lens rejected in {rej} | {','.join(map(str, folds))} | "
                   + " | ".join(cells)
                   + f" | {per_axis} |")
        ours = _norm_mm(err)
        scored = _norm_mm(np.array([r[cf_key][r["closed_form_best"]] for r in rs]))
        forms = sorted(set.intersection(*(set(r[cf_key]) for r in rs)))
        med = {m: float(np.median(_norm_mm(np.array([r[cf_key][m] for r in rs])))) for m in forms}
        hind = min(med, key=med.get)
        chose = {}
        for r in rs:
            chose[r["estimator"]] = chose.get(r["estimator"], 0) + 1
        rot = np.linalg.norm(err[:, :3], axis=1)
        rot_cf = np.linalg.norm(np.array([r[cf_key][r["closed_form_best"]] for r in rs])[:, :3], axis=1)
        acc.append(f"| {sc} | {', '.join(f'{k} {v}' for k, v in sorted(chose.items(), key=lambda x: -x[1]))} | "
                   f"{np.median(ours):.2f} / {np.mean(ours):.2f} | {np.median(scored):.2f} / {np.mean(scored):.2f} | "
                   f"{hind} {med[hind]:.2f} | {np.median(ours) / med[hind]:.2f}x | "
                   f"{np.median(rot):.3f} / {np.median(rot_cf):.3f} |")
    cpu = [r["cpu_s"] for r in rows]
    return out + ["", *acc, "", f"`calibrate_handeye` CPU s per session: median {np.median(cpu):.1f}, "
                  f"max {np.max(cpu):.1f} ({len(rows)} sessions)"]


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--scenario", choices=list(SCENARIOS), nargs="+", required=True)
    r.add_argument("--seeds", default="0-59", help="inclusive range, e.g. 0-59")
    r.add_argument("--folds", type=int, default=HandEyeConfig.whole_procedure_folds,
                   help="whole-procedure folds (default: HandEyeConfig's)")
    r.add_argument("--out", type=Path, required=True)
    r.add_argument("--link-origins", choices=("auto", "always", "never"), default="auto",
                   help="HandEyeConfig(link_origins=auto / True / False)")
    t = sub.add_parser("table")
    t.add_argument("--out", type=Path, nargs="+", required=True, help="folders of run (their records pooled)")
    c = sub.add_parser("complete", help="complete the records of a run made before the lens test with it")
    c.add_argument("--runs", type=Path, required=True)
    c.add_argument("--out", type=Path, required=True)
    rt = sub.add_parser("retruth", help="recompute a run's errors against the identifiable truth (session 15's)")
    rt.add_argument("--runs", type=Path, required=True)
    rt.add_argument("--out", type=Path, required=True)
    a = ap.parse_args(argv)
    if a.cmd == "retruth":
        a.out.mkdir(parents=True, exist_ok=True)
        for row in _load(a.runs):
            with (a.out / f"{row['scenario']}.jsonl").open("a") as fh:
                fh.write(json.dumps(retruth(row)) + "\n")
        return
    if a.cmd == "complete":
        a.out.mkdir(parents=True, exist_ok=True)
        for row in _load(a.runs):
            if "before_lens_test" not in row["std"]:
                with (a.out / f"{row['scenario']}.jsonl").open("a") as fh:
                    fh.write(json.dumps(complete_with_lens_test(row)) + "\n")
        return
    if a.cmd == "table":
        print(json.dumps(machine_info()))
        rows = [r for o in a.out for r in _load(o)]
        for truth in ("identifiable", "nominal"):
            print(f"\nAgainst the {truth} truth\n")
            print("\n".join(table(rows, truth=truth)))
        return
    a.out.mkdir(parents=True, exist_ok=True)
    done = {(r["scenario"], r["seed"]) for r in _load(a.out)}
    for seed in _seeds(a.seeds):                 # seed-major: every scenario's table grows together
        for sc in a.scenario:
            if (sc, seed) in done:
                continue
            row = run_one(sc, seed, a.folds, {"always": True, "never": False}.get(a.link_origins, "auto"))
            with (a.out / f"{sc}.jsonl").open("a") as fh:
                fh.write(json.dumps(row) + "\n")
            print(f"{sc} seed {seed}: {row['estimator']}, {row['cpu_s']:.1f} s", file=sys.stderr, flush=True)


if __name__ == "__main__":
    main()
