"""``anyview demo``: the whole toolkit on data it makes itself, on a laptop-class CPU.

A simulated Franka setup with a wrist camera (on ``panda_link8``) and a fixed camera that is moved
between recording sessions to ``fixed_placements`` positions around the workspace (``fixed0``,
``fixed1``, ...; the same lens, its pose calibrated again at each placement). The placements are
what gives the rays something to do: with one fixed pose per camera an RGB model matches P1, and
with several, P1's rays tell it where the fixed camera stands (bench/RESULTS.md, "rays in the demo").

1. synthetic AprilGrid captures of each lens -> ``calib intrinsics``;
2. a synthetic hand-eye session per camera placement -> ``calib handeye`` (eye-in-hand for the
   wrist, eye-to-hand for each fixed placement); the sessions of stages 1 and 2 are made and
   calibrated two at a time, in worker processes;
3. wrist poses from a joint log -> ``rig wrist-poses``;
4. a small PickCube dataset rendered by ManiSkill from the calibrated rig -> ``data sim``, each
   execution seen by the wrist camera and by the fixed camera at one of its placements, at the
   model's input size (128 x 128) with exactly rescaled intrinsics, so the rays are those of the
   calibrated 640 x 480 cameras and nothing is rendered only to be shrunk;
5. LoRA adaptation of the shipped base model (``tiny-base``) as R1 (RGB, one view), P1 (rays,
   both views jointly) and P1 without rays (``rays-none``: P1's steps, clips and attention) ->
   ``train``, the arms as parallel one-thread processes (the tiny model's matrices are too small
   for two threads to pay);
6. R0 (the base model unadapted), R1 (one view), R1 late fusion (both views averaged), P1 and P1
   without rays on the test split's full clip mix (normal, reversed, frozen, recovery, shuffled),
   beside the image-free constant and clock baselines fitted on the training split -> ``eval`` and
   ``compare`` (paired trajectory bootstrap: P1 against R1 late fusion and P1 without rays; P1, R1
   and R1 late fusion against the clock, on normal clips and on the whole mix);
7. a calibration-error sweep of P1, with the calibration's own uncertainty marked -> ``sweep``;
8. ``OUT/report.html`` (figures; the results table, with baseline rows and a column per clip type,
   comes first) and ``OUT/report.json``.

Every stage runs the user-facing command; the ground truth of the simulated setup is known, so
the report also states the calibration errors. Training, evaluation and the sweep reuse the frozen
vision tower's output per image (``experiments.vision_cache``). ``--quick`` is the reduced demo
run in CI. An interrupted demo (Ctrl-C, SIGTERM) exits 130 / 143 with one line; the next run into
the same folder starts afresh.
"""

from __future__ import annotations

import contextlib
import html
import io
import json
import math
import os
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from rigtools.errors import InputError

MARKER = ".anyview-demo"


@dataclass(frozen=True)
class DemoSize:
    """How much work each stage does.

    Attributes:
        fixed_placements: positions the fixed camera is moved to between sessions (each calibrated).
        handeye_folds: ``calib handeye --whole-procedure-folds`` (the command's default is 10; 5
            halves the demo's hand-eye stage and still tests the std against the refits).
        workers: processes making and calibrating sessions, rendering episodes, training (the
            demo's machine class has 2 cores).
    """

    intrinsics_images: int = 10
    handeye_captures: int = 14
    handeye_folds: int = 5
    fixed_placements: int = 4
    episodes: int = 48
    frames: int = 8
    steps_r1: int = 300
    steps_p1: int = 300
    sweep_seeds: int = 2
    sweep_rot_deg: str = "0,2,10,30,60"
    sweep_trans_mm: str = "0,20,100,300,1000"
    sweep_cov: str = "0,1,3"
    workers: int = 2


FULL = DemoSize()
QUICK = DemoSize(intrinsics_images=8, handeye_captures=10, handeye_folds=3, fixed_placements=2, episodes=8, frames=6, steps_r1=6,
                 steps_p1=6,
                 sweep_seeds=1, sweep_rot_deg="0,2", sweep_trans_mm="0,10", sweep_cov="0,1")

IMAGE_SIZE = 128
WIDTH, HEIGHT = 640, 480


def fixed_placement(k: int, n: int) -> np.ndarray:
    """T_world_cam of the fixed camera's placement ``k`` of ``n``: around the workspace at 1.2 m,
    azimuths spread over 100 deg and heights 0.45-0.75 m; ``n = 1`` is the single pose of earlier
    demos."""
    from episodes.batteries import look_at

    target, first = np.array([0.55, 0.0, 0.12]), np.array([1.25, 0.35, 0.55])
    rel = first - target
    radius, az0 = float(np.hypot(rel[0], rel[1])), math.atan2(rel[1], rel[0])
    offsets_deg = [0.0] if n == 1 else np.linspace(-50.0, 50.0, n)
    heights = (0.55, 0.75, 0.45, 0.65, 0.5, 0.7)
    if n > len(heights):
        raise ValueError(f"at most {len(heights)} fixed placements")
    a = az0 + math.radians(float(offsets_deg[k]))
    centre = np.array([target[0] + radius * math.cos(a), target[1] + radius * math.sin(a), heights[k]])
    return look_at(centre, target)


def true_cameras(placements: int = 1):
    """The simulated setup's truth: two 640x480 OpenCV lenses and where they are.

    Returns:
        ``(grid, truth)``: the AprilGrid and ``{camera: (lens name, Camera, T)}`` with ``wrist``
        (T = T_link_cam on panda_link8) and the fixed lens's placements (T = T_world_cam), named
        ``fixed`` for one placement, else ``fixed0``, ``fixed1``, ...
    """
    from calib.synthetic import default_handeye_geometry
    from calib.targets import AprilGrid
    from rigtools.camera import Camera

    grid = AprilGrid(6, 6, 0.04, 0.3)
    wrist = Camera(WIDTH, HEIGHT, "opencv", [[524.0, 0, 320.6], [0, 526.0, 239.2], [0, 0, 1]],
                   [-0.08, 0.03, 0.0008, -0.0004, 0.0])
    fixed = Camera(WIDTH, HEIGHT, "opencv", [[600.0, 0, 318.4], [0, 602.0, 240.8], [0, 0, 1]],
                   [-0.05, 0.02, -0.0005, 0.0003, 0.0])
    T_link_cam, _ = default_handeye_geometry(grid, "eye-in-hand")
    truth = {"wrist": ("wrist", wrist, T_link_cam)}
    for k in range(placements):
        truth["fixed" if placements == 1 else f"fixed{k}"] = ("fixed", fixed, fixed_placement(k, placements))
    return grid, truth


def _calibration_job(job: dict) -> tuple[str, int, str]:
    """Make one synthetic session and run its ``calib`` command, in a pool worker.

    Returns:
        (job name, exit code, the command's stdout and stderr).
    """
    from calib.synthetic import synthetic_handeye_session, synthetic_intrinsics_session, write_handeye_session, \
        write_session
    from rigtools.cli import main

    if job["kind"] == "intrinsics":
        write_session(synthetic_intrinsics_session(job["grid"], job["camera"], job["n"], seed=job["seed"]),
                      job["folder"])
    else:
        session = synthetic_handeye_session(job["grid"], job["camera"], mode=job["mode"], n_captures=job["n"],
                                            seed=job["seed"], T=job["T"])
        write_handeye_session(session, job["folder"])
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(buf):
        code = main(job["argv"])
    return job["name"], code, buf.getvalue()


def _pool_init() -> None:
    """Ctrl-C reaches the whole process group; the demo alone handles it (it stops the pool, whose
    SIGTERM then ends each worker: ``rigtools.cli.main`` installs no handler in a worker)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _run_calibrations(jobs: list[dict], *, workers: int) -> None:
    """Run calibration jobs ``workers`` at a time (spawned processes, one BLAS thread each); print
    each command and its output in job order; a failure stops the demo with its last line."""
    import multiprocessing as mp

    from episodes.sim import worker_environment

    for job in jobs:
        print("   $ anyview " + " ".join(job["argv"]), flush=True)
    if workers <= 1:
        results = map(_calibration_job, jobs)
        _report_calibrations(results, jobs)
        return
    with worker_environment(), mp.get_context("spawn").Pool(min(workers, len(jobs)), initializer=_pool_init) as pool:
        _report_calibrations(pool.imap(_calibration_job, jobs), jobs)


def _report_calibrations(results, jobs: list[dict]) -> None:
    for (name, code, text), job in zip(results, jobs):
        print(f"   [{name}]\n" + "".join("   " + ln + "\n" for ln in text.splitlines()), end="", flush=True)
        if code != 0:
            last = (text.strip().splitlines() or ["(no message)"])[-1]
            raise RuntimeError(f"anyview {job['argv'][0]} {job['argv'][1]} ({name}) failed: {last}")


def render_camera(rc, size: int):
    """A rig camera as the episodes render it: stretched to ``size x size`` (CONTRACT.md resize).

    ``fx' = sx*fx``, ``cx' = sx*(cx + 0.5) - 0.5`` (same for y), distortion and pose unchanged, so
    the camera's rays at the model's input size are those of the calibrated camera. The
    ``calibration.covariance`` entries for fx, fy, cx, cy are rescaled the same way (a sweep that
    samples it perturbs the rendered camera by the calibration's own uncertainty).

    Args:
        rc: a ``RigCamera``; size: the model's input size S.

    Returns:
        The ``RigCamera`` at S x S.
    """
    from dataclasses import replace

    cam = rc.camera
    sx, sy = size / cam.width, size / cam.height
    calibration = dict(rc.calibration or {})
    cov = calibration.get("covariance")
    if isinstance(cov, dict) and "names" in cov and "matrix" in cov:
        factor = {"fx": sx, "cx": sx, "fy": sy, "cy": sy}
        J = np.diag([factor.get(str(n), 1.0) for n in cov["names"]])
        M = J @ np.asarray(cov["matrix"], dtype=np.float64) @ J
        calibration["covariance"] = dict(cov, matrix=M.tolist())
    calibration["rendered_from"] = {"width": cam.width, "height": cam.height}
    return replace(rc, camera=cam.resized(size, size), calibration=calibration)


class _Stage:
    def __init__(self, report: dict, name: str, title: str):
        self.report, self.name, self.title = report, name, title

    def __enter__(self):
        print(f"\n== {self.title}", flush=True)
        self.report.setdefault("stages", {}).setdefault(self.name, {})
        self.t0 = time.time()
        self.c0 = _cpu_seconds()
        return self

    def __exit__(self, *exc):
        dt = time.time() - self.t0
        entry = self.report.setdefault("stages", {}).setdefault(self.name, {})
        entry["seconds"] = round(dt, 1)
        entry["cpu_seconds"] = round(_cpu_seconds() - self.c0, 1)
        if exc[0] is None:
            print(f"   done in {dt:.0f} s", flush=True)
        return False


def _cpu_seconds() -> float:
    """User + system CPU seconds of this process and of its finished children (render workers)."""
    import resource

    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _run(argv: list[str]) -> None:
    """Run one ``anyview`` command; a failure stops the demo with that command's message."""
    from rigtools.cli import main

    print("   $ anyview " + " ".join(argv), flush=True)
    err = io.StringIO()
    with contextlib.redirect_stderr(_Tee(sys.stderr, err)):
        code = main(argv)
    if code != 0:
        last = (err.getvalue().strip().splitlines() or ["(no message)"])[-1]
        raise RuntimeError(f"anyview {argv[0]} {argv[1] if len(argv) > 1 else ''} failed: {last}")


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def run_parallel(jobs: list[tuple[str, list[str]]], *, logs: Path, slots: int) -> None:
    """Run ``anyview`` commands as ``slots`` processes at a time, each on ``cores // slots`` threads.

    The tiny model's matrices are too small for two threads to beat two processes. Each command's
    output goes to ``logs/NAME.log`` (its last line is printed when it ends). An interrupt (Ctrl-C
    reaches the children too; SIGTERM is forwarded) stops every child before it propagates.

    Args:
        jobs: (name, argv) pairs, started in this order (put the longest first).
    """
    import rigtools

    logs.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ)
    env["OMP_NUM_THREADS"] = str(max(1, _cores() // slots))
    root = str(Path(rigtools.__file__).resolve().parents[1])   # the children import this same code
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    queue, running = list(jobs), {}
    try:
        while queue or running:
            while queue and len(running) < slots:
                name, argv = queue.pop(0)
                print("   $ anyview " + " ".join(argv) + f"   (log: {logs.name}/{name}.log)", flush=True)
                f = open(logs / f"{name}.log", "w")
                running[name] = (subprocess.Popen([sys.executable, "-m", "rigtools.cli", *argv], stdout=f,
                                                  stderr=subprocess.STDOUT, env=env), f)
            time.sleep(0.2)
            for name, (proc, f) in list(running.items()):
                if proc.poll() is None:
                    continue
                f.close()
                del running[name]
                lines = [ln.split("\r")[-1] for ln in (logs / f"{name}.log").read_text().splitlines()]
                last = next((ln for ln in reversed(lines) if ln.strip()), "(no output)")
                if proc.returncode != 0:
                    raise RuntimeError(f"anyview {dict(jobs)[name][0]} ({name}) failed: {last}")
                print(f"   {name}: {last}", flush=True)
    finally:
        for proc, f in running.values():
            if proc.poll() is None:
                proc.terminate()
        for proc, f in running.values():
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
            f.close()


class _Tee(io.TextIOBase):
    def __init__(self, *streams):
        self.streams = streams

    def write(self, s):
        for st in self.streams:
            st.write(s)
        return len(s)

    def flush(self):
        for st in self.streams:
            st.flush()


def _prepare_out(out: Path) -> None:
    if out.exists():
        if not out.is_dir():
            raise InputError("exists and is not a folder", source=out)
        if any(out.iterdir()) and not (out / MARKER).is_file():
            raise InputError("is a non-empty folder that is not a demo folder; use a new --out", source=out)
        # a previous (possibly interrupted) demo's folder: start afresh, the marker removed last so
        # that a demo interrupted here still finds its own folder next time
        for child in out.iterdir():
            if child.name != MARKER:
                shutil.rmtree(child) if child.is_dir() and not child.is_symlink() else child.unlink()
    out.mkdir(parents=True, exist_ok=True)
    (out / MARKER).write_text("made by anyview demo; the next demo run replaces this folder\n")


def _rot_deg(R) -> float:
    from rigtools.se3 import rotation_angle
    return float(np.degrees(rotation_angle(R)))


def run_demo(out: str | Path, *, size: DemoSize = FULL) -> dict:
    """Run every stage into ``out``; returns the report (also written as report.json / report.html)."""
    from dataclasses import replace

    from calib.targets import target_to_dict
    from rigtools.rig import Rig, dump_rig, load_rig, save_rig
    from rigtools.se3 import invert

    out = Path(out).resolve()
    _prepare_out(out)
    t_start = time.time()
    report: dict = {"version": 1, "size": size.__dict__, "out": str(out)}
    grid, truth = true_cameras(size.fixed_placements)
    lenses = {lens: cam for lens, cam, _ in truth.values()}
    target = out / "target.yaml"
    target.write_text(yaml.safe_dump(target_to_dict(grid), sort_keys=False))
    rigs = out / "rigs"       # one rig file per calibration step (a command never overwrites its input)
    rigs.mkdir()
    rig = out / "rig.yaml"    # the calibrated rig

    with _Stage(report, "intrinsics", "1/8 camera intrinsics from synthetic AprilGrid captures"):
        jobs = []
        for k, (lens, cam) in enumerate(lenses.items()):
            step = rigs / f"{k + 1}_intrinsics_{lens}.yaml"
            folder = out / "captures" / f"{lens}_intrinsics"
            jobs.append({"name": lens, "kind": "intrinsics", "grid": grid, "camera": cam, "n": size.intrinsics_images,
                         "seed": 10 + k, "folder": str(folder), "step": step,
                         "argv": ["calib", "intrinsics", "--target", str(target), "--images", str(folder),
                                  "--camera", lens, "--out", str(step), "--quiet"]})
            report.setdefault("links", {})[f"{lens} intrinsics"] = f"rigs/{step.stem}_{lens}_intrinsics_report/index.html"
        _run_calibrations(jobs, workers=size.workers)
        calibrated = {j["name"]: load_rig(j["step"]).cameras[j["name"]] for j in jobs}
        # every placement of the fixed camera has the fixed lens's intrinsics (one physical camera)
        intr = rigs / f"{len(jobs) + 1}_intrinsics.yaml"
        save_rig(Rig(cameras={name: replace(calibrated[lens], name=name) for name, (lens, _, _) in truth.items()},
                     urdf="builtin:franka_panda"), intr)
        report["stages"]["intrinsics"]["cameras"] = {
            n: {"fx_error_pct": float(100 * (calibrated[n].camera.K[0, 0] / c.K[0, 0] - 1)),
                "fy_error_pct": float(100 * (calibrated[n].camera.K[1, 1] / c.K[1, 1] - 1)),
                "cx_error_px": float(calibrated[n].camera.K[0, 2] - c.K[0, 2]),
                "cy_error_px": float(calibrated[n].camera.K[1, 2] - c.K[1, 2]),
                "rms_px": calibrated[n].calibration.get("intrinsics", {}).get("rms_px")}
            for n, c in lenses.items()}

    with _Stage(report, "handeye", "2/8 hand-eye calibration through the robot's kinematics"):
        jobs = []
        for k, (name, (lens, cam, T_true)) in enumerate(truth.items()):
            mode = "eye-in-hand" if lens == "wrist" else "eye-to-hand"
            step = rigs / f"{k + 4}_handeye_{name}.yaml"
            folder = out / "captures" / f"{name}_handeye"
            jobs.append({"name": name, "kind": "handeye", "grid": grid, "camera": cam, "n": size.handeye_captures,
                         "seed": 20 + k, "mode": mode, "T": T_true, "folder": str(folder), "step": step,
                         "argv": ["calib", "handeye", "--rig", str(intr), "--camera", name, "--mode", mode,
                                  "--target", str(target), "--captures", str(folder / "captures.csv"),
                                  "--images", str(folder / "images"), "--out", str(step),
                                  "--whole-procedure-folds", str(size.handeye_folds), "--quiet"]})
            report["links"][f"{name} hand-eye"] = f"rigs/{step.stem}_{name}_handeye_report/index.html"
        _run_calibrations(jobs, workers=size.workers)
        # each session calibrated one camera of the same intrinsics rig: the rig takes each from its own
        save_rig(Rig(cameras={j["name"]: load_rig(j["step"]).cameras[j["name"]] for j in jobs},
                     urdf="builtin:franka_panda"), rig)
        cal = load_rig(rig)
        he = {}
        for name, (_, _, T_true) in truth.items():
            T = cal.cameras[name].T_parent_cam
            D = invert(T_true) @ T
            he[name] = {"rotation_error_deg": _rot_deg(D[:3, :3]),
                        "translation_error_mm": float(1e3 * np.linalg.norm(T[:3, 3] - T_true[:3, 3])),
                        "std": cal.cameras[name].calibration.get("handeye", {}).get("std")}
        report["stages"]["handeye"]["cameras"] = he

    with _Stage(report, "wrist_poses", "3/8 wrist-camera poses from a joint log"):
        log = out / "joint_log.csv"
        _write_joint_log(log)
        _run(["rig", "wrist-poses", "--rig", str(rig), "--camera", "wrist", "--joints", str(log), "--out",
              str(out / "wrist.tum")])
        report["stages"]["wrist_poses"]["poses"] = len((out / "wrist.tum").read_text().splitlines())

    with _Stage(report, "data", "4/8 PickCube episodes rendered by ManiSkill from the calibrated rig"):
        # Rendered at the model's input size with exactly rescaled intrinsics: the same rays as the
        # 640x480 cameras resized (CONTRACT.md), a fifth of the pixels to render and decode.
        cal = load_rig(rig)
        sim = Rig(cameras={n: render_camera(c, IMAGE_SIZE) for n, c in cal.cameras.items()}, urdf=cal.urdf)
        groups = {"groups": {"fixed": [n for n in truth if n != "wrist"], "wrist": ["wrist"]}}
        sim_rig = out / "sim_rig.yaml"
        sim_rig.write_text(dump_rig(sim, relative_to=out) + yaml.safe_dump(groups))
        # every execution: the wrist camera and the fixed camera at one of its placements (drawn)
        _run(["data", "sim", "--task", "PickCube-v1", "--cameras", str(sim_rig), "--episodes", str(size.episodes),
              "--frames", str(size.frames), "--split", "train=0.5,val=0.2,test=0.3", "--seed", "1",
              "--views-per-episode", "1", "--always-group", "wrist",
              "--workers", str(size.workers), "--out", str(out / "data")])
        manifest = json.loads((out / "data" / "dataset.json").read_text())
        report["stages"]["data"]["episodes"] = {s: sum(e["split"] == s for e in manifest["episodes"])
                                                for s in ("train", "val", "test")}

    cfg = out / "train.yaml"
    # The paper's learning rates (2e-5 / 3e-4) are for 24k steps on the 4B model; a few hundred
    # CPU steps on the tiny model need larger ones. Whole augmented clips (the length evaluation
    # uses, reversed / frozen / stepped back so frame position is no help) and the plain MSE
    # objective: with 5-frame draws and the paper's objective the tiny model's validation error
    # only grew (bench/RESULTS.md, "Why the first tiny-base learned nothing"). The geometry rate
    # 5e-3 is the one at which the positive controls learn in 100-150 steps; at 2e-3 the demo's P1
    # ended at MAE 0.126 against 0.091 at 5e-3 on the same data (bench/RESULTS.md, demo stage budget).
    # Patch-ray offsets at a tenth of the encoder's output: at full size they reach the visual
    # features' size within ~100 steps and P1 failed to leave the early plateau in some seeds
    # (bench/RESULTS.md, "rays in the demo").
    cfg.write_text(yaml.safe_dump({"image_size": IMAGE_SIZE, "frames_per_step": size.frames, "augment": "real",
                                   "objective": "mse",
                                   "lr_lora_head": 5e-4, "lr_geometry": 5e-3, "ray_offset_scale": 0.1,
                                   "eval_every": max(size.steps_r1 // 3, 2), "save_every": 50, "pair_with": None,
                                   "select_exclude_groups": []}))
    # P1 without rays: the same steps, clips (the sampler's seed) and attention as P1 (the preset
    # rays-none, Table IV), so the comparison isolates what the rays add.
    arms = (("r0", "r0", 0), ("r1", "r1", size.steps_r1), ("p1", "p1", size.steps_p1),
            ("p1_norays", "rays-none", size.steps_p1))
    with _Stage(report, "train", "5/8 LoRA adaptation of the shipped base model: R1 (RGB), P1 (rays, joint) "
                                 "and P1 without rays"):
        jobs = [(run, ["train", "--data", str(out / "data"), "--preset", preset, "--backbone", "tiny-base", "--steps",
                       str(steps), "--config", str(cfg), "--out", str(out / "runs" / run)])
                for run, preset, steps in sorted(arms, key=lambda a: -a[2] * (2 if a[1] != "r1" else 1))]
        run_parallel(jobs, logs=out / "logs", slots=min(size.workers, _cores()))

    methods = {"R0 (1 view)": ("r0", ["--views", "1"]), "R1 (1 view)": ("r1", ["--views", "1"]),
               "R1 (2 views, avg.)": ("r1", ["--views", "2", "--fusion", "late"]), "P1 (2 views)": ("p1", []),
               "P1 without rays (2 views)": ("p1_norays", [])}
    # The five evaluations (every clip type: about 6x the frames of normal clips alone) and the sweep
    # of P1 are independent: they run as processes side by side, one thread each (the tiny model's
    # matrices are too small for two threads to beat two processes), the sweep first (the longest).
    with _Stage(report, "eval", "6/8 evaluation: R0, R1, R1 late fusion, P1, P1 without rays and the "
                                "constant and clock baselines (test split, every clip type), with 7/8 "
                                "the calibration-error sweep of P1 beside it"):
        results = {}
        jobs = [("sweep", ["sweep", "--checkpoint", str(out / "runs" / "p1" / "best"), "--data", str(out / "data"),
                           "--out", str(out / "sweep"), "--rot-deg", size.sweep_rot_deg, "--trans-mm",
                           size.sweep_trans_mm, "--covariance-scale", size.sweep_cov, "--rig", str(sim_rig),
                           "--seeds", str(size.sweep_seeds)])]
        for label, (run, extra) in methods.items():
            path = out / "eval" / f"{label.split()[0].lower()}_{'late' if 'avg' in label else run}.json"
            path.parent.mkdir(exist_ok=True)
            jobs.append((f"eval_{path.stem}", ["eval", "--checkpoint", str(out / "runs" / run / "best"), "--data",
                                              str(out / "data"), "--name", label, "--out", str(path)] + extra))
            results[label] = path
        run_parallel(jobs, logs=out / "logs", slots=min(size.workers, _cores()))
        report["stages"]["eval"].update(run_comparisons(results, out / "eval"))
        metrics = {k: json.loads(p.read_text()) for k, p in results.items()}
        report["stages"]["eval"].update(eval_summary(metrics))

    with _Stage(report, "sweep", "7/8 calibration-error sweep of P1 (it ran beside the evaluations: its "
                                 "time is in stage eval)"):
        sweep = json.loads((out / "sweep" / "sweep.json").read_text())
        report["stages"]["sweep"].update({"rows": sweep["rows"], "sigma": sweep["sigma"], "ran_with": "eval",
                                          "budget": json.loads((out / "sweep" / "budget.json").read_text()),
                                          "clock": {"mae": sweep.get("clock_mae"),
                                                    "reached_at": {k: b.get("clock_reached_at")
                                                                   for k, b in sweep["budget"].items()}}})

    with _Stage(report, "report", "8/8 report"):
        report["total_seconds"] = round(time.time() - t_start, 1)
        write_report(out, report, metrics)
    # report.json again, now that the report stage has its own seconds (CONTRACT: every stage has them)
    _write_report_json(out, report)
    print(f"\nreport: {out / 'report.html'} ({report['total_seconds']:.0f} s in all)")
    return report


def _write_joint_log(path: Path) -> None:
    """A 2-second joint log at 10 Hz sweeping the first joints (CONTRACT.md "Robot logs")."""
    t = np.arange(21) * 0.1
    q0 = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8])
    lines = ["t," + ",".join(f"panda_joint{i}" for i in range(1, 8))]
    for ti in t:
        q = q0 + np.array([0.4, 0.2, -0.2, 0.3, 0.1, -0.2, 0.3]) * math.sin(ti)
        lines.append(f"{ti:.3f}," + ",".join(f"{x:.6f}" for x in q))
    path.write_text("\n".join(lines) + "\n")


def method_summary(m: dict) -> dict:
    """An evaluation's numbers for report.json: overall, per camera group and per clip type (no per-clip lists)."""
    from .evaluate import UPSTREAM_KEYS

    keys = ("mae", "tau_a", "sigma_view", "clips", *UPSTREAM_KEYS, "groups", "clip_types")
    return {k: m[k] for k in keys if k in m}


COMPARISONS = (("p1_vs_r1_late", "P1 (2 views)", "R1 (2 views, avg.)"),
               ("p1_vs_p1_norays", "P1 (2 views)", "P1 without rays (2 views)"),
               ("p1_vs_clock", "P1 (2 views)", "baseline:clock"), ("r1_vs_clock", "R1 (1 view)", "baseline:clock"),
               ("r1_late_vs_clock", "R1 (2 views, avg.)", "baseline:clock"))


def run_comparisons(results: dict, folder: Path) -> dict:
    """``anyview compare`` for each of ``COMPARISONS`` into ``folder/KEY.json``; prints each model
    minus the clock (whole mix, normal clips).

    Args:
        results: method label -> its METRICS.json path (``baseline:NAME`` sides are read from the
            other side's file).

    Returns:
        KEY -> the comparison as compare wrote it.
    """
    got = {}
    for key, a, b in COMPARISONS:
        _run(["compare", "--a", str(results[a]), "--b", str(results.get(b, b)), "--out", str(folder / f"{key}.json")])
        got[key] = json.loads((folder / f"{key}.json").read_text())
    for key in (k for k, _, b in COMPARISONS if b.startswith("baseline:")):
        normal = got[key]["clip_types"].get("normal", {}).get("mae")
        print(f"   {key}: MAE diff {_interval(got[key]['overall']['mae'])} on the whole test mix"
              + ("" if normal is None else f", {_interval(normal)} on normal clips"), flush=True)
    return got


def eval_summary(metrics: dict, *, baselines_from: str = "P1 (2 views)") -> dict:
    """report.json's ``stages.eval`` numbers: ``methods`` (label -> ``method_summary``) and
    ``baselines`` (name -> ``method_summary``), the image-free baselines as scored on the clips of
    ``baselines_from`` (every method's clips show the same executions and clip types, and a
    baseline predicts the same for every camera, so its scores are the same on any of them).

    Args:
        metrics: method label -> its eval METRICS.json content.
    """
    return {"methods": {k: method_summary(m) for k, m in metrics.items()},
            "baselines": {name: method_summary(b) for name, b in
                          (metrics.get(baselines_from) or {}).get("baselines", {}).items()}}


def _interval(d: dict) -> str:
    return f"{d['diff']:+.4f} [{d['low']:+.4f}, {d['high']:+.4f}]"


BASELINE_ROWS = {"constant": "constant (training median)", "clock": "clock (mean training label per frame index)"}


def results_section(report: dict, metrics: dict) -> str:
    """The report's results, before any calibration figure: every method and the constant and clock
    baselines per test clip type (MAE / tau_a), then each model minus the clock (paired trajectory
    bootstrap, 95 %) on normal clips alone and on the whole test mix.

    Args:
        report: the demo's report (``stages.eval`` with ``baselines`` and the ``*_vs_clock`` comparisons).
        metrics: method label -> its eval METRICS.json content.
    """
    from .evaluate import results_table

    e = html.escape
    ev = report["stages"]["eval"]
    rows = list(metrics.items()) + [(label, ev["baselines"][name]) for name, label in BASELINE_ROWS.items()
                                    if name in ev.get("baselines", {})]
    lines = []
    for key, label in (("p1_vs_clock", "P1 (2 views)"), ("r1_vs_clock", "R1 (1 view)"),
                       ("r1_late_vs_clock", "R1 (2 views, avg.)")):
        c = ev.get(key)
        if c is None:
            continue
        normal = c.get("clip_types", {}).get("normal", {}).get("mae")
        lines.append(f"<tr><td>{e(label)} - clock</td><td class='num'>{e(_interval(normal)) if normal else '-'}</td>"
                     f"<td class='num'>{e(_interval(c['overall']['mae']))}</td></tr>")
    n = next((c["overall"]["mae"]["n_episodes"] for k, c in ev.items() if k.endswith("_vs_clock")), 0)
    return (f"<h2>Results: progress on the test split against image-free baselines</h2>\n"
            f"<p>MAE / tau_a per test clip type (labels follow the displayed frames). The baselines never look "
            f"at the images: fitted on the training split, they predict from a frame's position in the clip "
            f"alone (on a reversed or shuffled clip the clock still predicts the forward curve).</p>\n"
            f"{results_table(rows, fmt='html', by='clip_types')}"
            f"<p>Model minus the clock baseline, MAE, paired trajectory bootstrap 95 % over {n} test "
            f"executions (below 0: the model is better than the clock):</p>\n"
            f"<table><tr><th>comparison</th><th>normal clips</th><th>whole test mix</th></tr>{''.join(lines)}</table>\n")


def _write_report_json(out: Path, report: dict) -> None:
    from rigtools.io import write_text_atomic

    from .evaluate import json_safe

    write_text_atomic(out / "report.json", json.dumps(json_safe(report), indent=1, default=float))


def write_report(out: Path, report: dict, metrics: dict) -> None:
    from rigtools.io import write_text_atomic

    from .evaluate import results_table

    _write_report_json(out, report)
    st = report["stages"]
    e = html.escape
    links = report.get("links", {})
    rows = []
    for name, c in st["intrinsics"]["cameras"].items():
        rows.append(f"<tr><td>{e(name)}</td><td>{c['fx_error_pct']:+.3f} % / {c['fy_error_pct']:+.3f} %</td>"
                    f"<td>{c['cx_error_px']:+.2f} / {c['cy_error_px']:+.2f} px</td>"
                    f"<td><a href='{e(links.get(name + ' intrinsics', ''))}'>residuals and uncertainty</a></td></tr>")
    he_rows = []
    for name, c in st["handeye"]["cameras"].items():
        he_rows.append(f"<tr><td>{e(name)}</td><td>{c['rotation_error_deg']:.3f} deg</td>"
                       f"<td>{c['translation_error_mm']:.2f} mm</td>"
                       f"<td><a href='{e(links.get(name + ' hand-eye', ''))}'>residuals</a></td></tr>")
    table = results_table(list(metrics.items()), fmt="html")
    cmp = st["eval"]["p1_vs_r1_late"]["overall"]
    nr = st["eval"]["p1_vs_p1_norays"]["overall"]
    figures = "".join(f"<figure><img src='eval/{p.name}' width='720'><figcaption>{e(p.stem)}</figcaption></figure>"
                      for p in sorted((out / "eval").glob("*.png")))
    calib_figs = ""
    for key, rel in links.items():
        folder = Path(rel).parent
        for fig in ("residuals.png", "handeye.png", "rig.png"):
            if (out / folder / fig).is_file():
                calib_figs += (f"<figure><img src='{e(str(folder / fig))}' width='460'>"
                               f"<figcaption>{e(key)}: {e(fig[:-4])}</figcaption></figure>")
    clock = st["sweep"].get("clock") or {}
    clock_text = "" if clock.get("mae") is None else (
        f" ({clock['mae']:.4f}); P1's MAE reaches it at " + ", ".join(
            f"{e(k)} {'(not within the swept range)' if v is None else f'{v:g}'}"
            for k, v in clock["reached_at"].items()))
    stage_rows = "".join(f"<tr><td>{e(k)}</td><td>{v.get('seconds', 0):.0f} s</td></tr>" for k, v in st.items())
    page = f"""<!doctype html><html><head><meta charset='utf-8'><title>anyview demo</title>
<style>body{{font-family:sans-serif;max-width:980px;margin:2em auto}}table{{border-collapse:collapse}}
td,th{{border:1px solid #ccc;padding:3px 8px}}pre{{background:#f6f6f6;padding:8px}}</style></head><body>
<h1>anyview demo report</h1>
<p>A simulated Franka Panda with a wrist camera and a fixed camera moved between recording sessions to
{len(st['handeye']['cameras']) - 1} placements (each calibrated), then a reward model adapted to it: every
execution is seen by the wrist camera and by the fixed camera at one of its placements.
Total {report['total_seconds']:.0f} s.</p>
{results_section(report, metrics)}
<h2>1. Intrinsics (error against the simulated truth)</h2>
<table><tr><th>camera</th><th>fx / fy</th><th>cx / cy</th><th>figures</th></tr>{''.join(rows)}</table>
<h2>2. Hand-eye (error against the simulated truth)</h2>
<table><tr><th>camera</th><th>rotation</th><th>translation</th><th>figures</th></tr>{''.join(he_rows)}</table>
<div style='display:flex;flex-wrap:wrap'>{calib_figs}</div>
<h2>3. Wrist poses</h2><p>{st['wrist_poses']['poses']} TUM poses in <code>wrist.tum</code>.</p>
<h2>4. Data</h2><p>PickCube episodes per split: {e(json.dumps(st['data']['episodes']))}</p>
<h2>5-6. Progress prediction on the test split (MAE / tau_a per camera, every clip type)</h2>
{table}
<p>P1 minus R1 late fusion on the whole test mix, paired trajectory bootstrap 95 %: MAE {cmp['mae']['diff']:+.4f}
[{cmp['mae']['low']:+.4f}, {cmp['mae']['high']:+.4f}], tau_a {cmp['tau_a']['diff']:+.4f}
[{cmp['tau_a']['low']:+.4f}, {cmp['tau_a']['high']:+.4f}] over {cmp['mae']['n_episodes']} test episodes.
<p>P1 minus P1 without rays (same steps, clips and attention): MAE {nr['mae']['diff']:+.4f}
[{nr['mae']['low']:+.4f}, {nr['mae']['high']:+.4f}], tau_a {nr['tau_a']['diff']:+.4f}
[{nr['tau_a']['low']:+.4f}, {nr['tau_a']['high']:+.4f}].
At this size (a few minutes of CPU) these numbers show the pipeline working, not the paper's effect sizes.
With the patch rays' offsets at full size, P1 failed to leave the early loss plateau in some training seeds;
at a tenth (<code>ray_offset_scale: 0.1</code>, what this demo trains with) it did not, and over three seeds
P1 minus P1 without rays was -0.015 [-0.034, +0.005] (bench/RESULTS.md, "rays in the demo").</p>
{figures}
<h2>7. Calibration-error sweep (P1)</h2>
<p>MAE and tau_a against the size of a calibration error; the dashed line is the rig's own calibration sigma,
the solid grey line the clock baseline's MAE on the same (normal) clips{clock_text}.</p>
<img src='sweep/sweep.png' width='900'>
<h2>Stages</h2><table>{stage_rows}</table>
</body></html>"""
    write_text_atomic(out / "report.html", page)
