"""A tiny simulated dataset rendered by ManiSkill on the CPU (lavapipe), checked against geometry.

One module-scoped run of ``anyview data sim`` (PickCube, a fixed and a wrist camera, three
executions of a few frames) feeds every test here.
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import yaml

from rigtools.cli import main
from rigtools.episode import read_episode
from rigtools.rig import load_rig
from rigtools.se3 import invert, transform_points

pytest.importorskip("mani_skill")

from episodes.batteries import orbit_camera, save_battery, wrist_camera  # noqa: E402

FRAMES = 6


@pytest.fixture(scope="module")
def sim_rig(tmp_path_factory):
    d = tmp_path_factory.mktemp("rig")
    front = orbit_camera("front", centre=(0.615, 0.0, 0.05), azimuth_deg=20.0, elevation_deg=35.0, radius_m=0.9,
                         fov_deg=45.0, size_px=128)
    cams = {"front": front, "wrist": wrist_camera(size_px=128)}
    path = d / "rig.yaml"
    save_battery(path, cams, {"seen": ["front"], "wrist": ["wrist"]})
    return path


@pytest.fixture(scope="module")
def dataset(sim_rig, tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "pick"
    argv = ["data", "sim", "--task", "PickCube-v1", "--cameras", str(sim_rig), "--episodes", "3",
            "--frames", str(FRAMES), "--mix", "success=2,recovery=0,failure=1", "--split", "0.34,0.33,0.33",
            "--seed", "3", "--out", str(out)]
    assert main(argv) == 0
    return out, argv


def _episodes(out):
    manifest = json.loads((out / "dataset.json").read_text())
    return manifest, [read_episode(out / e["name"]) for e in manifest["episodes"]]


def red_mask(img: np.ndarray) -> np.ndarray:
    """PickCube's cube is pure red ([1, 0, 0]); shading keeps red far above green and blue."""
    r, g, b = (img[..., i].astype(int) for i in range(3))
    return (r > 60) & (r > 2.5 * g) & (r > 2.5 * b)


def test_manifest_counts_and_kinds(dataset):
    out, _ = dataset
    manifest, eps = _episodes(out)
    assert [e["kind"] for e in manifest["episodes"]].count("success") == 2
    assert [e["kind"] for e in manifest["episodes"]].count("failure") == 1
    for entry, ep in zip(manifest["episodes"], eps):
        assert ep.outcome == entry["kind"]
        assert ep.views == ["front", "wrist"]
        assert (ep.progress is None) == (entry["kind"] == "failure")
        assert ep.joints["names"][:7] == [f"panda_joint{i}" for i in range(1, 8)]
        assert np.asarray(ep.joints["values"]).shape == (ep.T, 9)
        assert np.asarray(ep.state["obj_pos"]).shape == (ep.T, 3)
        assert ep.meta["groups"] == {"front": "seen", "wrist": "wrist"}
        assert 2 <= ep.T <= FRAMES
        assert ep.frames("front").shape == (ep.T, 128, 128, 3)


def test_object_projects_onto_the_cube(dataset):
    """The recorded obj_pos through the recorded fixed camera lands on the red cube's pixels.

    Checked on frames where the gripper is more than 8 cm from the cube (nothing occludes it);
    later frames hide the cube between the fingers and inside the goal sphere.
    """
    out, _ = dataset
    _, eps = _episodes(out)
    checked = 0
    for ep in eps:
        view = ep.cameras["front"]
        frames = ep.frames("front")
        p_world = np.asarray(ep.state["obj_pos"])                       # (T, 3)
        tcp = np.asarray(ep.state["tcp_pos"])
        for t in range(ep.T):
            p_cam = transform_points(invert(view.T_world_cam[t]), p_world[t][None])[0]
            u, v = view.camera.project(p_cam)
            assert 0 <= u < 128 and 0 <= v < 128
            if np.linalg.norm(tcp[t] - p_world[t]) < 0.08:
                continue
            ys, xs = np.nonzero(red_mask(frames[t]))
            assert len(xs) >= 10, f"{ep.path.name} frame {t}: no cube pixels"
            d = np.min(np.hypot(xs - u, ys - v))
            assert d <= 1.0, f"{ep.path.name} frame {t}: projection {u:.1f},{v:.1f} is {d:.1f} px off the cube"
            # and near the silhouette's centroid (a 4 cm cube is ~7 px wide here)
            assert np.hypot(xs.mean() - u, ys.mean() - v) < 2.0
            checked += 1
    assert checked >= 3


def test_wrist_pose_is_fk_through_the_mount(dataset, sim_rig):
    out, _ = dataset
    rig = load_rig(sim_rig)
    _, eps = _episodes(out)
    for ep in eps:
        q = np.asarray(ep.joints["values"])[:, :7]
        T_fk = rig.T_world_cam("wrist", q)                                  # (T, 4, 4)
        T_sim = ep.cameras["wrist"].T_world_cam
        # ManiSkill computes poses in float32: agreement to ~1e-6 m / rad
        assert np.abs(T_fk - T_sim).max() < 2e-5
        fixed = ep.cameras["front"].T_world_cam
        assert np.abs(fixed - rig.T_world_cam("front")).max() < 2e-5


def test_labels_monotone_on_successes(dataset):
    out, _ = dataset
    _, eps = _episodes(out)
    for ep in eps:
        if ep.outcome == "success":
            assert np.all(np.diff(ep.progress) >= 0)
            assert ep.progress[0] < 0.2 and ep.progress[-1] == 1.0
            assert np.asarray(ep.state["success"])[-1] == 1


def test_splits_never_share_an_execution(dataset):
    out, _ = dataset
    manifest, eps = _episodes(out)
    by_exec: dict[str, set] = {}
    for entry, ep in zip(manifest["episodes"], eps):
        by_exec.setdefault(entry["execution"], set()).add(entry["split"])
        assert ep.meta["split"] == entry["split"]
    assert all(len(s) == 1 for s in by_exec.values())
    assert len(by_exec) == 3


def test_resume_regenerates_only_what_is_missing(dataset):
    out, argv = dataset
    manifest, _ = _episodes(out)
    names = [e["name"] for e in manifest["episodes"]]
    kept = (out / names[0] / "episode.json").stat().st_mtime_ns
    before = json.loads((out / names[1] / "episode.json").read_text())
    shutil.rmtree(out / names[1])                                            # an interrupted run
    assert main(argv) == 0
    assert (out / names[0] / "episode.json").stat().st_mtime_ns == kept     # untouched
    after = json.loads((out / names[1] / "episode.json").read_text())
    assert after == before                                                   # same seed, same execution
    assert not [p for p in out.iterdir() if p.name.startswith(".")]          # no temporary left behind


def test_other_settings_refuse_the_folder(dataset, capsys):
    out, argv = dataset
    argv = list(argv)
    argv[argv.index("--seed") + 1] = "4"
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "other settings" in err[0] and "seed" in err[0]


def test_unknown_task_and_bad_rig_exit_2(sim_rig, tmp_path, capsys):
    assert main(["data", "sim", "--task", "PickSphere-v9", "--cameras", str(sim_rig), "--episodes", "1",
                 "--out", str(tmp_path / "a")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "PickSphere-v9" in err[0] and "PickCube-v1" in err[0]
    bad = yaml.safe_load(sim_rig.read_text())
    good_value = bad["cameras"]["front"]["T_world_cam"][0][0]
    bad["cameras"]["front"]["T_world_cam"][0][0] = 2.0                       # not a rotation
    bad_path = tmp_path / "bad.yaml"
    bad_path.write_text(yaml.safe_dump(bad))
    assert main(["data", "sim", "--task", "PickCube-v1", "--cameras", str(bad_path), "--episodes", "1",
                 "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.yaml" in err[0] and "front" in err[0] and "T_world_cam" in err[0]
    bad["cameras"]["front"]["T_world_cam"][0][0] = good_value
    bad["cameras"]["wrist"]["mount"] = "panda_link99"
    bad_path.write_text(yaml.safe_dump(bad))
    assert main(["data", "sim", "--task", "PickCube-v1", "--cameras", str(bad_path), "--episodes", "1",
                 "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "panda_link99" in err[0]
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


@pytest.mark.parametrize("flag, value, said", [("--mix", "success=nan", "finite non-negative numbers"),
                                               ("--split", "train=nan", "finite non-negative numbers"),
                                               ("--mix", "sucess=1", "unknown name 'sucess'"),
                                               ("--split", "1,0,0,0", "needs 3 numbers")])
def test_fractions_that_are_nan_misnamed_or_miscounted_say_so(sim_rig, tmp_path, capsys, flag, value, said):
    """NaN passed the old check (wrote 0 episodes and a manifest with NaN, exit 0); a misspelt name or a
    wrong count was reported as 'cannot read ... as numbers'."""
    assert main(["data", "sim", "--task", "PickCube-v1", "--cameras", str(sim_rig), "--episodes", "1", flag, value,
                 "--out", str(tmp_path / "a")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and flag in err[0] and said in err[0], err
    assert not (tmp_path / "a").exists()


def test_a_camera_name_that_is_no_folder_name_is_refused(sim_rig, tmp_path, capsys):
    """A camera named ../../escaped wrote its frames outside --out (exit 0)."""
    rig = yaml.safe_load(sim_rig.read_text())
    rig["cameras"]["../escaped"] = rig["cameras"].pop("front")
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(rig))
    assert main(["data", "sim", "--task", "PickCube-v1", "--cameras", str(bad), "--episodes", "1", "--out",
                 str(tmp_path / "a" / "b")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.yaml" in err[0] and "one folder name" in err[0], err
    assert not (tmp_path / "escaped").exists() and not (tmp_path / "a").exists()


def test_sigterm_stops_the_worker_pool(sim_rig, tmp_path):
    """``kill PID`` of a parallel ``data sim`` ends its workers too instead of orphaning them."""
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    out = tmp_path / "pick"
    proc = subprocess.Popen([sys.executable, "-m", "rigtools.cli", "data", "sim", "--task", "PickCube-v1",
                             "--cameras", str(sim_rig), "--episodes", "4", "--frames", "4", "--workers", "2",
                             "--out", str(out)], stderr=subprocess.PIPE, text=True)
    children_file = Path(f"/proc/{proc.pid}/task/{proc.pid}/children")
    workers: list[int] = []
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None:
        # spawn's resource tracker plus the two pool workers
        workers = [int(p) for p in children_file.read_text().split()] if children_file.exists() else []
        if len(workers) >= 3:
            break
        time.sleep(0.2)
    assert len(workers) >= 3, "the pool never started"
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143 and "anyview: terminated" in err

    def alive(pid: int) -> bool:
        try:
            return Path(f"/proc/{pid}/stat").read_text().split(") ")[1][0] != "Z"
        except (FileNotFoundError, ProcessLookupError):
            return False

    deadline = time.time() + 30
    while time.time() < deadline and any(alive(p) for p in workers):
        time.sleep(0.2)
    left = [p for p in workers if alive(p)]
    for p in left:
        os.kill(p, signal.SIGKILL)
    assert not left, f"worker processes left running: {left}"
    assert not (out / "dataset.json").exists() or json.loads((out / "dataset.json").read_text())["episodes"] == []


def test_a_first_small_dataset_has_every_split():
    """6 executions at the default 70/10/20 leave validation empty by fractions alone: one is moved there."""
    from episodes.commands import split_summary
    from episodes.sim import SimSettings, planned_executions

    small = SimSettings(task="PickCube-v1", episodes=6, split=(0.7, 0.1, 0.2))
    items = planned_executions(small)
    splits = [it["split"] for it in items]
    assert {s: splits.count(s) for s in ("train", "val", "test")} == {"train": 4, "val": 1, "test": 1}
    val = [it for it in items if it["split"] == "val"]
    assert val[0]["kind"] == "success" and val[0]["filled"]      # labeled, so validation can score it
    assert "val: none at these fractions" in split_summary(small)
    # enough executions for every split: nothing moves (the demo's 30 keep their 15 / 6 / 9)
    demo = SimSettings(task="PickCube-v1", episodes=30, seed=1, split=(0.5, 0.2, 0.3))
    assert not any(it["filled"] for it in planned_executions(demo))
    assert split_summary(demo) == "splits: 15 train, 6 val, 9 test executions"
    # too few executions for three splits: left as the fractions give them
    assert [it["split"] for it in planned_executions(SimSettings(task="PickCube-v1", episodes=2))].count("val") == 0


def test_ctrl_c_stops_the_worker_pool_with_one_line(sim_rig, tmp_path):
    """Ctrl-C reaches the whole process group: the parent reports it once, the workers print nothing."""
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    from clitools import sigint_deliverable

    proc = subprocess.Popen([sys.executable, "-m", "rigtools.cli", "data", "sim", "--task", "PickCube-v1",
                             "--cameras", str(sim_rig), "--episodes", "4", "--frames", "4", "--workers", "2",
                             "--out", str(tmp_path / "pick")], stderr=subprocess.PIPE, text=True,
                            start_new_session=True, preexec_fn=sigint_deliverable)
    children_file = Path(f"/proc/{proc.pid}/task/{proc.pid}/children")
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None:
        if children_file.exists() and len(children_file.read_text().split()) >= 3:
            break
        time.sleep(0.2)
    time.sleep(3.0)                                    # the workers are importing or rendering
    os.killpg(proc.pid, signal.SIGINT)                 # what a terminal's Ctrl-C does
    _, err = proc.communicate(timeout=90)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert [ln.split("\r")[-1] for ln in err.splitlines() if ln.split("\r")[-1].strip()][-1] == "anyview: interrupted"


def test_a_planner_that_never_returns_is_abandoned(tmp_path, monkeypatch):
    """mplib's screw planner can loop forever near a singularity: _run_solve gives up on it (the
    caller then draws the next seed) instead of hanging the dataset build."""
    import time
    from types import SimpleNamespace

    import episodes.sim as sim

    (tmp_path / "endless_solution.py").write_text(
        "def solve(rec, seed=None, debug=False, vis=False):\n"
        "    rec.append(seed)\n"
        "    while True:\n"
        "        sum(range(1000))\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(sim, "PLAN_TIMEOUT_S", 0.3)
    rec: list = []
    t0 = time.monotonic()
    sim._run_solve(SimpleNamespace(solution="endless_solution"), rec, 7)
    assert rec == [7] and time.monotonic() - t0 < 5.0
    import signal
    assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)   # the alarm is cleared afterwards


def test_an_over_long_plan_is_refused_before_time_parameterisation():
    """A path of thousands of waypoints would make TOPP's dense spline solve run for minutes in
    LAPACK (out of reach of the timeout): the guarded TOPP refuses it like a failed plan."""
    import numpy as np
    import pytest
    from mplib.planner import Planner

    import episodes.sim as sim

    sim._guard_topp()
    sim._guard_topp()                               # idempotent: wrapped once
    assert getattr(Planner.TOPP, "_anyview_guarded", False)
    with pytest.raises(sim._PlanTimeout, match="waypoints"):
        Planner.TOPP(None, np.zeros((sim.MAX_PLAN_WAYPOINTS + 1, 7)))


# ---- which cameras an execution is rendered from ------------------------------------------------

def _named(*names):
    from types import SimpleNamespace
    return [SimpleNamespace(name=n) for n in names]


def test_views_per_episode_always_adds_the_always_groups():
    from episodes.sim import SimSettings, episode_views

    cams = _named("wrist", "fixed0", "fixed1", "fixed2", "fixed3")
    groups = {"wrist": "wrist", **{f"fixed{k}": "fixed" for k in range(4)}}
    s = SimSettings(task="PickCube-v1", episodes=40, seed=1, views_per_episode=1, always_groups=("wrist",))
    drawn = [[c.name for c in episode_views(s, i, cams, groups)] for i in range(40)]
    assert all(len(v) == 2 and v[0] == "wrist" and v[1].startswith("fixed") for v in drawn)
    assert {v[1] for v in drawn} == {f"fixed{k}" for k in range(4)}          # every placement is used
    assert drawn == [[c.name for c in episode_views(s, i, cams, groups)] for i in range(40)]  # fixed by the seed
    # the default keeps the canonical group: here no camera is in it, so only the drawn one
    d = SimSettings(task="PickCube-v1", episodes=40, seed=1, views_per_episode=1)
    assert all(len(episode_views(d, i, cams, groups)) == 1 for i in range(10))
    assert [c.name for c in episode_views(SimSettings(task="PickCube-v1", episodes=1), 0, cams, groups)] == \
        [c.name for c in cams]


def test_default_always_groups_keep_old_manifests_resumable():
    from episodes.sim import SimSettings, _settings_dict

    cams = _named("front")
    d = _settings_dict(SimSettings(task="PickCube-v1", episodes=2), cams, "rig")
    assert "always_groups" not in d          # a dataset.json written before the setting existed matches
    w = _settings_dict(SimSettings(task="PickCube-v1", episodes=2, always_groups=("wrist",)), cams, "rig")
    assert w["always_groups"] == ["wrist"]


def test_unknown_always_group_is_one_line(sim_rig, tmp_path, capsys):
    out = tmp_path / "d"
    rc = main(["data", "sim", "--task", "PickCube-v1", "--cameras", str(sim_rig), "--episodes", "2",
               "--views-per-episode", "1", "--always-group", "fixed", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "no camera group 'fixed'" in err[0] and "wrist" in err[0]
    assert not out.exists()


def _hand_execution(kind: str):
    """A PickCube execution of five hand-made steps in a scene frame equal to world: reach half-way,
    reach, grasp, carry, drop (the cube back on the table); the task never reports success."""
    from episodes.sim import Execution

    obj = [[0, 0, 0.0], [0, 0, 0.0], [0, 0, 0.0], [0, 0, 0.0875], [0, 0, 0.0]]
    tcp = [[0.1, 0, 0.0], [0.055, 0, 0.0], [0.01, 0, 0.0], [0.01, 0, 0.0875], [0.055, 0, 0.0]]
    grasp = [False, False, True, True, False]
    records = [{"tcp_pos": np.array(t), "obj_pos": np.array(o), "goal_pos": np.array([0, 0, 0.2]),
                "is_grasped": np.array([g]), "success": np.array([False]), "qpos": np.zeros(9)}
               for t, o, g in zip(tcp, obj, grasp)]
    return Execution(env_seed=1, kind=kind, mode="dropped", records=records, sim_states=[None] * 5,
                     joint_names=[f"panda_joint{i}" for i in range(1, 8)] + ["f1", "f2"], T_sim_world=np.eye(4),
                     dt_s=0.05)


def test_failure_labels_stages_are_recorded_and_told_apart(tmp_path):
    from episodes.sim import SimCamera, episode_record, task_spec

    cam = orbit_camera("front", centre=(0.6, 0, 0.05), azimuth_deg=20, elevation_deg=35, radius_m=0.9, fov_deg=45,
                       size_px=32)
    cams = [SimCamera("front", cam.camera, cam.T_world_cam)]
    poses = {"front": np.stack([cam.T_world_cam] * 5)}
    idx = np.arange(5)
    spec = task_spec("PickCube-v1")
    masked = episode_record(spec, _hand_execution("failure"), idx, cams, poses, groups={}, meta={})
    assert masked["progress"] is None and "failure_labels" not in masked["meta"]       # the default: masking
    rec = episode_record(spec, _hand_execution("failure"), idx, cams, poses, groups={}, meta={}, failures="stages")
    # reach 0.3 over 0.1 -> 0.01 m, grasp 0.1, carry 0.6 over 0.2 -> 0.025 m; dropped: back to the reach stage
    np.testing.assert_allclose(rec["progress"], [0.0, 0.15, 0.4, 0.4 + 0.6 * 0.0875 / 0.175, 0.15], atol=1e-12)
    assert rec["outcome"] == "failure" and rec["meta"]["failure_labels"] == "stages"
    (tmp_path / "episode.json").write_text(json.dumps(rec))
    ep = read_episode(tmp_path)                    # a reader sees a labelled failure, not a success
    assert ep.outcome == "failure" and ep.progress is not None and ep.meta["failure_labels"] == "stages"
    ok = episode_record(spec, _hand_execution("recovery"), idx, cams, poses, groups={}, meta={}, failures="stages")
    assert ok["outcome"] == "recovery" and "failure_labels" not in ok["meta"]


def test_failure_labels_setting_keeps_old_manifests_resumable():
    from episodes.sim import SimSettings, _settings_dict

    cams = _named("front")
    assert "failure_labels" not in _settings_dict(SimSettings(task="PickCube-v1", episodes=2), cams, "rig")
    d = _settings_dict(SimSettings(task="PickCube-v1", episodes=2, failure_labels="stages"), cams, "rig")
    assert d["failure_labels"] == "stages"
