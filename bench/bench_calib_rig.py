"""The whole rig from one session (`anyview calib rig`) against per-camera calibration and OpenCV's
closed forms, on simulated sessions with known truth.

Run:  python bench/bench_calib_rig.py [--seeds 3]

Each session (``calib.synthetic.write_rig_session``): a wrist camera on panda_hand and two fixed
cameras (400x300), a fixed 9x6 checkerboard (35 mm), 12 captures, exact renders (blur 0.6 px,
noise 2 grey levels), encoder noise 5e-5 rad, joints.csv at 200 Hz in Unix time; static (the
robot still for 0.6 s at each capture) or streaming (the robot passing each capture at 0.15 rad/s
on its fastest joint) with the camera clock 40 ms ahead of the robot's. Methods:

- ours: ``calib.rig_calib.calibrate_rig`` (one graph, offset estimated when the robot moves);
- per camera: ``calib handeye``'s ``calibrate_handeye`` (eye-in-hand) on the wrist camera's images,
  joints at the image times (offset 0: it has no offset estimate); a fixed camera of a fixed board
  cannot be calibrated on its own, so it gets its PnP pose (the averaged view) composed with the
  board's world pose from that wrist fit (the chain a user would make by hand);
- per camera, true offset given (streaming only): the same with ``--time-offset 0.04``, the truth;
- OpenCV: the best closed form by reprojection (``calibrateHandEye`` / ``calibrateRobotWorldHandEye``
  via ``calib.handeye.diagnose``) with its board pose, fixed cameras chained the same way.

Prints Markdown tables on stdout; writes only temporary files.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import cpu_model  # noqa: E402

from calib import handeye  # noqa: E402
from calib.intrinsics import fit_T_cam_board  # noqa: E402
from calib.rig_calib import (RigCalibConfig, _Problem, _reject_captures, calibrate_rig,  # noqa: E402
                             detect_views)
from calib.session import load_session  # noqa: E402
from calib.synthetic import write_rig_session  # noqa: E402
from rigtools.se3 import compose, invert, rotvec_from_matrix  # noqa: E402

CAMERAS = ("wrist", "left", "right")


def _err(T, T_true):
    e_deg = np.rad2deg(rotvec_from_matrix(T_true[:3, :3].T @ T[:3, :3]))
    e_mm = 1e3 * (T[:3, 3] - T_true[:3, 3])
    return float(np.linalg.norm(e_mm)), float(np.linalg.norm(e_deg)), e_deg, e_mm


def _chain_fixed(problem, views, T_world_board):
    out = {}
    for v in views:
        if v.t_cam_s is None:
            out[v.camera] = compose(T_world_board, invert(fit_T_cam_board(problem.cameras[v.camera], v.obj, v.uv)))
    return out


def run(root: Path, streaming: bool, seed: int) -> dict:
    truth = write_rig_session(root, streaming=streaming, time_offset_s=0.04, n_captures=12, seed=seed)
    s = load_session(root)
    views, _ = detect_views(s)
    rows = {}
    t = time.perf_counter()
    sol = calibrate_rig(s, views, config=RigCalibConfig())
    rows["ours"] = {"T": sol.T_parent_cam, "s": time.perf_counter() - t, "offset": sol.time_offset_s,
                    "std": {c: sol.blocks[c]["std"] for c in CAMERAS}}
    cams = {c: s.rig.cameras[c].camera for c in s.cameras}
    problem = _Problem(s, views, cams, RigCalibConfig())
    kept, _ = _reject_captures(problem, 0.0)          # the same capture rejection for every method
    problem = _Problem(s, kept, cams, RigCalibConfig())
    links = problem.link_poses(0.0)
    caps = [handeye.Capture(kept[i].name, links[i], kept[i].obj, kept[i].uv) for i in problem.link_views]
    t = time.perf_counter()
    res = handeye.calibrate_handeye(cams["wrist"], caps, mode="eye-in-hand")
    rows["per camera"] = {"T": {"wrist": res.T, **_chain_fixed(problem, kept, res.T_nuisance)},
                          "s": time.perf_counter() - t}
    if streaming:       # calib handeye --time-offset 0.04: the true offset given by hand
        links_true = problem.link_poses(0.04)
        caps_true = [handeye.Capture(kept[i].name, links_true[i], kept[i].obj, kept[i].uv) for i in problem.link_views]
        t = time.perf_counter()
        res_true = handeye.calibrate_handeye(cams["wrist"], caps_true, mode="eye-in-hand")
        rows["per camera, true offset given"] = {"T": {"wrist": res_true.T, **_chain_fixed(problem, kept,
                                                                                           res_true.T_nuisance)},
                                                 "s": time.perf_counter() - t}
    t = time.perf_counter()
    meas = [fit_T_cam_board(cams["wrist"], c.obj, c.uv) for c in caps]
    d = handeye.diagnose(cams["wrist"], "eye-in-hand", caps, meas)
    _, method, T, N = d["best"]
    rows["OpenCV"] = {"T": {"wrist": T, **_chain_fixed(problem, kept, N)}, "s": time.perf_counter() - t,
                       "method": method}
    out = {}
    for name, r in rows.items():
        out[name] = {c: _err(r["T"][c], truth.T_parent_cam[c]) for c in CAMERAS}
        out[name]["_s"] = r["s"]
        if "offset" in r:
            out[name]["_offset_ms"] = 1e3 * (r["offset"] - (0.04 if streaming else 0.0))   # static: 0 is right
            z = []
            for c in CAMERAS:
                st = r["std"][c]
                _, _, e_deg, e_mm = out[name][c]
                z.append(max(np.max(np.abs(e_deg) / [st["rx_deg"], st["ry_deg"], st["rz_deg"]]),
                             np.max(np.abs(e_mm) / [st["tx_mm"], st["ty_mm"], st["tz_mm"]])))
            out[name]["_z"] = z
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=3)
    args = ap.parse_args()
    print(f"{datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC, {cpu_model()}")
    for streaming in (False, True):
        results = []
        for seed in range(args.seeds):
            with tempfile.TemporaryDirectory() as tmp:
                results.append(run(Path(tmp) / "s", streaming, seed))
        kind = "streaming, camera clock +40 ms" if streaming else "static captures"
        print(f"\n### {kind} ({args.seeds} sessions; error per session, worst of the {args.seeds} in brackets)\n")
        print("| method | wrist mm | wrist deg | left mm | left deg | right mm | right deg | solve s |")
        print("|---|---|---|---|---|---|---|---|")
        for name in results[0]:
            cells = []
            for c in CAMERAS:
                mm = [r[name][c][0] for r in results]
                deg = [r[name][c][1] for r in results]
                cells += [f"{np.median(mm):.3f} ({max(mm):.3f})", f"{np.median(deg):.4f} ({max(deg):.4f})"]
            print(f"| {name} | " + " | ".join(cells) + f" | {np.median([r[name]['_s'] for r in results]):.1f} |")
        offs = [r["ours"]["_offset_ms"] for r in results]
        zs = [max(r["ours"]["_z"]) for r in results]
        print(f"\nours: clock offset error {', '.join(f'{o:+.2f}' for o in offs)} ms; largest |error| / reported std "
              f"per axis over the cameras {', '.join(f'{z:.2f}' for z in zs)}")


if __name__ == "__main__":
    main()
