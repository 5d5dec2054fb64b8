"""``anyview score``: every episode scored as ``anyview predict`` scores it, ranked and flagged, resumable;
for a LeRobot dataset the RA-BC progress Parquet in LeRobot's schema."""

from __future__ import annotations

import csv
import json
import numpy as np
import pytest

from clitools import assert_one_line_error, run_cli
from episodes.synthetic import synthetic_dataset
from experiments.score import ScoreRules, episode_summary, ranking, success_score
from lerobotfiles import (CAMERA_MAP, FRONT, IMG_LENGTHS, JOINTS, RIG_YAML, joints_at, make_lerobot_images,
                          rewrite_data)

# LeRobot's RA-BC progress file, as rewards/robometer/compute_rabc_weights.py writes it (read by
# RABCWeights: columns index, episode_index and progress_<head_mode>; reward_model_path in the metadata)
RABC_SCHEMA = [("index", "int64"), ("episode_index", "int64"), ("frame_index", "int64"),
               ("progress_sparse", "float")]


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    from rigtools.cli import main

    ck = tmp_path_factory.mktemp("ck") / "tiny"
    assert main(["model", "init", "--backbone", "tiny", "--geometry", "patch+qk", "--attention", "block+self-readout",
                 "--out", str(ck)]) == 0
    return ck


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return synthetic_dataset(tmp_path_factory.mktemp("synth") / "data", n_train=2, n_val=0, n_test=1, frames=4,
                             size_px=64)


def test_rules_flag_failures_stalls_and_backward_progress():
    r = ScoreRules()
    rising = episode_summary(np.linspace(0, 1, 8), r)
    assert rising["success_score"] == 1.0 and rising["predicted_success"] and not rising["likely_failure"]
    assert not rising["stalls"] and not rising["goes_backwards"]
    stalled = episode_summary(np.r_[np.linspace(0, 0.3, 6), 0.3, 0.3], r)    # flat over the last quarter, low
    assert stalled["likely_failure"] and stalled["stalls"] and not stalled["goes_backwards"]
    plateau = episode_summary(np.r_[np.linspace(0, 1, 6), 1.0, 1.0], r)      # a finished task may plateau
    assert not plateau["stalls"]
    dropped = episode_summary(np.array([0, 0.3, 0.6, 0.4, 0.7, 0.8]), r)     # 0.2 below the running maximum
    assert dropped["goes_backwards"] and dropped["largest_drop"] == pytest.approx(0.2) and dropped["predicted_success"]
    assert not episode_summary(np.array([0, 0.3, 0.25, 0.7]), r)["goes_backwards"]   # 0.05: within the rule
    rows = ranking([{"episode": n, "progress": [p], "summary": episode_summary(np.array([p]), r)}
                    for n, p in (("a", 0.2), ("b", 0.9), ("c", 0.5))])
    assert [x["episode"] for x in rows] == ["b", "c", "a"] and [x["rank"] for x in rows] == [1, 2, 3]


def test_score_equals_predict_and_writes_the_tables(tmp_path, checkpoint, data, capsys):
    out = tmp_path / "scores"
    rc, stdout, err = run_cli(["score", "--checkpoint", checkpoint, "--data", data, "--out", out], capsys)
    assert rc == 0, err
    assert "scored 3 episodes (12 frames)" in stdout
    names = [e["name"] for e in json.loads((data / "dataset.json").read_text())["episodes"]]
    for name in names:
        rc, _, err = run_cli(["predict", "--checkpoint", checkpoint, "--episode", data / name, "--out",
                              tmp_path / f"{name}.json"], capsys)
        assert rc == 0, err
        want = json.loads((tmp_path / f"{name}.json").read_text())
        got = json.loads((out / "episodes" / f"{name}.json").read_text())
        assert got["progress"] == want["progress"] and got["per_view"] == want["per_view"]   # the same code path
        assert got["summary"]["success_score"] == want["progress"][-1]
    table = list(csv.DictReader((out / "ranking.csv").open()))
    ranked = json.loads((out / "ranking.json").read_text())
    assert [r["episode"] for r in table] == [r["episode"] for r in ranked["episodes"]] and len(table) == 3
    scores = [r["success_score"] for r in ranked["episodes"]]
    assert scores == sorted(scores, reverse=True)
    assert ranked["rules"] == {"success_threshold": 0.5, "stall_fraction": 0.25, "stall_gain": 0.02,
                               "backward_drop": 0.1, "success_rule": "last", "success_frames": 3}
    assert "success score: progress at the last frame" in stdout
    assert (out / "curves.png").stat().st_size > 1000
    page = (out / "index.html").read_text()
    assert "curves.png" in page and all(n in page for n in names)
    assert not (out / "rabc_progress.parquet").exists()                       # only for --lerobot
    assert not list(data.rglob("*.tmp*")) and not (data / "ranking.csv").exists()


def test_score_resumes_and_refuses_other_settings(tmp_path, checkpoint, data, capsys):
    out = tmp_path / "scores"
    assert run_cli(["score", "--checkpoint", checkpoint, "--data", data, "--out", out], capsys)[0] == 0
    kept = out / "episodes" / "ep001.json"
    record = json.loads(kept.read_text())
    record["progress"] = [0.0, 0.0, 0.0, 0.0]                 # marks the episode as scored before an interruption
    record["summary"] = episode_summary(np.zeros(4), ScoreRules())
    kept.write_text(json.dumps(record))
    (out / "episodes" / "ep000.json").unlink()                # the episode the interruption lost
    rc, stdout, err = run_cli(["score", "--checkpoint", checkpoint, "--data", data, "--out", out], capsys)
    assert rc == 0, err
    assert (out / "episodes" / "ep000.json").is_file()
    last = json.loads((out / "ranking.json").read_text())["episodes"][-1]
    assert last["episode"] == "ep001" and last["success_score"] == 0.0 and last["likely_failure"]
    rc, _, err = run_cli(["score", "--checkpoint", checkpoint, "--data", data, "--success-threshold", "0.8",
                          "--out", out], capsys)
    assert_one_line_error(rc, err, "score.json", "rules", "--out")


def test_score_bad_input_is_one_line(tmp_path, checkpoint, data, capsys):
    rc, _, err = run_cli(["score", "--checkpoint", checkpoint, "--data", tmp_path / "nope", "--out",
                          tmp_path / "s"], capsys)
    assert_one_line_error(rc, err, "nope")
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "notes.txt").write_text("mine")
    rc, _, err = run_cli(["score", "--checkpoint", checkpoint, "--data", data, "--out", tmp_path / "busy"], capsys)
    assert_one_line_error(rc, err, "busy", "score.json")
    assert (tmp_path / "busy" / "notes.txt").read_text() == "mine"
    rc, _, err = run_cli(["score", "--checkpoint", checkpoint, "--lerobot", data, "--out", tmp_path / "s2"], capsys)
    assert_one_line_error(rc, err, "--rig", "--cameras")
    rc, _, err = run_cli(["score", "--checkpoint", checkpoint, "--data", data, "--out", data / "scores"], capsys)
    assert_one_line_error(rc, err, "inside")


def test_score_lerobot_names_the_source_frame_of_a_bad_joint(tmp_path, checkpoint, capsys):
    """The import refuses it (not the scoring of an imported episode.json): the line names the parquet."""
    src = make_lerobot_images(tmp_path / "ds", state_names=JOINTS + ["gripper"], state_at=lambda g: [*joints_at(g), 0])
    path = rewrite_data(src, lambda c: c["observation.state"][3].__setitem__(1, float("nan")))
    rig = tmp_path / "rig.yaml"
    rig.write_text(RIG_YAML)
    rc, _, err = run_cli(["score", "--checkpoint", checkpoint, "--lerobot", src, "--rig", rig, "--cameras",
                          CAMERA_MAP, "--out", tmp_path / "scores"], capsys)
    assert_one_line_error(rc, err, path, "episode 0, frame 3, column observation.state[panda_joint2]")
    assert not (tmp_path / "scores").exists()


def test_score_lerobot_writes_the_rabc_progress_parquet(tmp_path, checkpoint, capsys):
    import pyarrow.parquet as pq

    src = make_lerobot_images(tmp_path / "ds", state_names=JOINTS + ["gripper"], state_at=lambda g: [*joints_at(g), 0])
    rig = tmp_path / "rig.yaml"
    rig.write_text(RIG_YAML)
    out = tmp_path / "scores"
    rc, stdout, err = run_cli(["score", "--checkpoint", checkpoint, "--lerobot", src, "--rig", rig, "--cameras",
                               CAMERA_MAP, "--out", out], capsys)
    assert rc == 0, err
    path = out / "rabc_progress.parquet"
    table = pq.read_table(path)
    assert [(f.name, str(f.type)) for f in table.schema] == RABC_SCHEMA
    assert table.schema.metadata[b"reward_model_path"].decode() == str(checkpoint)
    cols = table.to_pydict()
    assert cols["episode_index"] == [0] * IMG_LENGTHS[0] + [1] * IMG_LENGTHS[1]
    assert cols["frame_index"] == [k for n in IMG_LENGTHS for k in range(n)]
    assert cols["index"] == list(range(sum(IMG_LENGTHS)))                      # LeRobot's global frame index
    for e in (0, 1):
        rc, _, err = run_cli(["predict", "--checkpoint", checkpoint, "--episode", out / "imported" / f"episode-{e:06d}",
                              "--out", tmp_path / f"p{e}.json"], capsys)
        assert rc == 0, err
        want = np.float32(json.loads((tmp_path / f"p{e}.json").read_text())["progress"])
        got = np.float32([p for p, ep in zip(cols["progress_sparse"], cols["episode_index"]) if ep == e])
        np.testing.assert_array_equal(got, want)
    assert json.loads((out / "episodes" / "episode-000000.json").read_text())["task"] == \
        "pick the cube, then place the cube"


def test_rabc_parquet_reads_back_with_lerobot(tmp_path, checkpoint, capsys):
    """Where LeRobot is installed, its own reader takes the file (skipped in the project venv). Passed
    on 2026-12-18 with LeRobot 0.4.4's ``lerobot.utils.rabc`` (the wheel unpacked beside pandas
    2.2.3 in a throwaway folder on PYTHONPATH)."""
    rabc = None
    for module in ("lerobot.policies.sarm.rabc", "lerobot.utils.rabc", "lerobot.rewards.sarm.rabc"):
        try:
            rabc = __import__(module, fromlist=["RABCWeights"])
            break
        except ImportError:
            continue
    if rabc is None or "progress_path" not in rabc.RABCWeights.__init__.__code__.co_varnames:
        pytest.skip("LeRobot with the progress_path RABCWeights (0.4.x) is not installed")
    src = make_lerobot_images(tmp_path / "ds", state_names=JOINTS + ["gripper"], state_at=lambda g: [*joints_at(g), 0])
    rig = tmp_path / "rig.yaml"
    rig.write_text(RIG_YAML)
    out = tmp_path / "scores"
    assert run_cli(["score", "--checkpoint", checkpoint, "--lerobot", src, "--rig", rig, "--cameras", f"{FRONT}=front",
                    "--out", out], capsys)[0] == 0
    weights = rabc.RABCWeights(progress_path=out / "rabc_progress.parquet", chunk_size=2, head_mode="sparse")
    assert len(weights.progress_lookup) == sum(IMG_LENGTHS)
    assert weights.episode_boundaries[1] == {"start": IMG_LENGTHS[0], "end": sum(IMG_LENGTHS)}
    w, _ = weights.compute_batch_weights({"index": np.arange(sum(IMG_LENGTHS))})
    assert w.shape == (sum(IMG_LENGTHS),)


def test_score_help_states_the_rules(capsys):
    rc, stdout, _ = run_cli(["score", "--help"], capsys)
    assert rc == 0 and "example:" in stdout and "running maximum" in stdout and "rabc_progress.parquet" in stdout


def test_lerobot_state_refused_through_score(tmp_path, checkpoint, capsys):
    from lerobotfiles import POSE_STATE, tcp_pose_state

    src = make_lerobot_images(tmp_path / "ds", state_names=POSE_STATE, state_at=tcp_pose_state)
    rig = tmp_path / "rig.yaml"
    rig.write_text(RIG_YAML)
    rc, _, err = run_cli(["score", "--checkpoint", checkpoint, "--lerobot", src, "--rig", rig, "--cameras", CAMERA_MAP,
                          "--out", tmp_path / "scores"], capsys)
    assert_one_line_error(rc, err, "x, y, z, qx, qy, qz, qw, gripper", "--state-format")
    assert not (tmp_path / "scores").exists()                  # nothing left to block the corrected command
    rc, _, err = run_cli(["score", "--checkpoint", checkpoint, "--lerobot", src, "--rig", rig, "--cameras", CAMERA_MAP,
                          "--state-format", "xyzq", "--state-link", "panda_hand_tcp", "--out", tmp_path / "scores"],
                         capsys)
    assert rc == 0, err


def test_stall_window_spans_at_least_one_frame_interval():
    r = ScoreRules(stall_fraction=0.01)
    assert episode_summary(np.array([0.0, 0.1, 0.2, 0.3]), r)["final_gain"] == pytest.approx(0.1)
    assert episode_summary(np.array([0.2]), r)["final_gain"] == 0.0
    assert episode_summary(np.linspace(0, 0.4, 9), ScoreRules())["final_gain"] == pytest.approx(0.1)  # frames 6..8


def test_score_window_scores_frame_t_from_a_clip_over_0_to_t(tmp_path, checkpoint, data, capsys):
    """--window K: progress[t] is the last readout of predict on the K frames linspace(0, t, K)."""
    import shutil

    from adapter.predict import window_indices
    from rigtools.episode import episode_to_dict, read_episode

    out = tmp_path / "scores"
    rc, _, err = run_cli(["score", "--checkpoint", checkpoint, "--data", data, "--window", "3", "--out", out], capsys)
    assert rc == 0, err
    got = json.loads((out / "episodes" / "ep002.json").read_text())
    assert got["settings"]["window"] == 3 and len(got["progress"]) == 4
    ep = read_episode(data / "ep002")
    for t in range(4):
        idx = window_indices(t, 3)
        sub = tmp_path / f"sub{t}"
        for view in ep.views:
            (sub / view).mkdir(parents=True)
            for k, i in enumerate(idx):
                shutil.copy(data / "ep002" / view / f"{i:06d}.png", sub / view / f"{k:06d}.png")
        cams = {v: (ep.cameras[v].camera, ep.cameras[v].T_world_cam[idx]) for v in ep.views}
        (sub / "episode.json").write_text(json.dumps(episode_to_dict(
            task=ep.task, views=ep.views, timestamps=np.arange(3) * 0.1, cameras=cams, progress=None,
            outcome="demo")))
        rc, _, err = run_cli(["predict", "--checkpoint", checkpoint, "--episode", sub, "--out",
                              tmp_path / f"p{t}.json"], capsys)
        assert rc == 0, err
        want = json.loads((tmp_path / f"p{t}.json").read_text())
        assert got["progress"][t] == pytest.approx(want["progress"][-1], abs=1e-5)
        for v in ep.views:
            assert got["per_view"][v][t] == pytest.approx(want["per_view"][v][-1], abs=1e-5)
    assert window_indices(0, 4).tolist() == [0, 0, 0, 0] and window_indices(9, 4).tolist() == [0, 3, 6, 9]
    rc, _, err = run_cli(["score", "--checkpoint", checkpoint, "--data", data, "--window", "1", "--out",
                          tmp_path / "s1"], capsys)
    assert_one_line_error(rc, err, "--window")


def test_success_rules_last_mean_max_hand_values():
    p = np.array([0.1, 0.9, 0.6, 0.3])
    assert success_score(p, ScoreRules()) == 0.3                                        # the last frame
    assert success_score(p, ScoreRules(success_rule="mean", success_frames=3)) == pytest.approx(0.6)
    assert success_score(p, ScoreRules(success_rule="max", success_frames=3)) == 0.9
    assert success_score(p, ScoreRules(success_rule="max", success_frames=2)) == 0.6
    assert success_score(p, ScoreRules(success_rule="mean", success_frames=10)) == pytest.approx(0.475)  # all 4
    s = episode_summary(p, ScoreRules(success_rule="max", success_frames=3))
    assert s["success_score"] == 0.9 and s["predicted_success"]
    assert episode_summary(p, ScoreRules())["likely_failure"]


def test_score_success_rule_is_stated_and_used(tmp_path, checkpoint, data, capsys):
    out = tmp_path / "scores"
    rc, stdout, err = run_cli(["score", "--checkpoint", checkpoint, "--data", data, "--success-rule", "mean",
                               "--success-frames", "2", "--out", out], capsys)
    assert rc == 0, err
    assert "success score: mean of the progress over the last 2 frames" in stdout
    for r in json.loads((out / "ranking.json").read_text())["episodes"]:
        p = json.loads((out / "episodes" / f"{r['episode']}.json").read_text())["progress"]
        assert r["success_score"] == pytest.approx(np.mean(p[-2:]), abs=1e-12)
    assert json.loads((out / "score.json").read_text())["rules"]["success_rule"] == "mean"
    assert "mean of the progress over the last 2 frames" in (out / "index.html").read_text()
    rc, _, err = run_cli(["score", "--checkpoint", checkpoint, "--data", data, "--success-rule", "mean",
                          "--success-frames", "0", "--out", tmp_path / "s0"], capsys)
    assert_one_line_error(rc, err, "--success-frames")


def test_default_rules_keep_old_scores_folders_resumable(tmp_path):
    from experiments.score import run_settings

    d = run_settings(checkpoint=tmp_path, data=tmp_path, views=None, rules=ScoreRules())
    assert set(d["rules"]) == {"success_threshold", "stall_fraction", "stall_gain", "backward_drop"}
    assert run_settings(checkpoint=tmp_path, data=tmp_path, views=None,
                        rules=ScoreRules(success_rule="max"))["rules"]["success_rule"] == "max"


def test_score_shows_a_progress_bar(tmp_path, checkpoint, data, capsys):
    from adapter.checkpoint import load_checkpoint
    from experiments.score import prepare_out, run_settings, score_dataset

    out = tmp_path / "scores"
    prepare_out(out, run_settings(checkpoint=checkpoint, data=data, views=None, rules=ScoreRules()))
    score_dataset(load_checkpoint(checkpoint), data, out, progress=True)   # the CLI passes True on a terminal
    err = capsys.readouterr().err
    assert "score" in err and "3/3" in err and "frames_per_s" in err


def test_sigkill_then_rerun_scores_only_what_is_missing(tmp_path, checkpoint):
    """Kill -9 while scoring, re-run the same command: the episodes scored before the kill are kept
    (not rescored), no half-written file is left, every episode ends scored as an unkilled run scores it."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from rigtools.cli import main

    many = synthetic_dataset(tmp_path / "many", n_train=4, n_val=0, n_test=2, frames=4, size_px=32)
    out = tmp_path / "scores"
    argv = ["score", "--checkpoint", str(checkpoint), "--data", str(many), "--out", str(out)]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    proc = subprocess.Popen([sys.executable, "-m", "rigtools.cli", *argv], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline = time.time() + 240
    done = lambda: sorted((out / "episodes").glob("*.json")) if (out / "episodes").is_dir() else []  # noqa: E731
    while not done() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.01)
    assert proc.poll() is None, "the run finished before it could be killed; make it longer"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    before = {p.name: p.stat().st_mtime_ns for p in done()}
    assert 1 <= len(before) < 6
    assert main(argv) == 0
    after = done()
    assert len(after) == 6 and not [p for p in out.rglob("*") if ".tmp" in p.name]
    assert all(p.stat().st_mtime_ns == before[p.name] for p in after if p.name in before)    # kept, not rescored
    fresh = tmp_path / "fresh"
    assert main(argv[:-1] + [str(fresh)]) == 0
    for p in after:
        assert json.loads(p.read_text())["progress"] == json.loads((fresh / "episodes" / p.name).read_text())["progress"]


def test_a_rerun_removes_the_temporary_a_killed_run_left(tmp_path, checkpoint):
    """A kill between a temporary's creation and its rename leaves ".NAME.XXXX.tmp.json" beside the results;
    the resumed run removes it (it is never a result) and scores every episode."""
    from rigtools.cli import main

    data = synthetic_dataset(tmp_path / "d", n_train=2, n_val=0, n_test=1, frames=4, size_px=32)
    out = tmp_path / "scores"
    argv = ["score", "--checkpoint", str(checkpoint), "--data", str(data), "--out", str(out)]
    assert main(argv) == 0
    results = sorted((out / "episodes").glob("*.json"))
    stale = out / "episodes" / f".{results[0].name}.k1ll3d.tmp.json"
    stale.write_text("{")                                      # half-written, as a kill leaves it
    results[0].unlink()                                         # its result never reached its name
    assert main(argv) == 0
    assert not stale.exists()
    assert sorted((out / "episodes").glob("*.json")) == results


def test_score_refuses_to_resume_after_its_checkpoint_or_data_changed(tmp_path, checkpoint, data, capsys):
    """score.json fingerprints the checkpoint's and the data's files: a retrained checkpoint (or a
    recording fixed in place) at the same path is not resumed with the old scores."""
    import shutil

    ck = tmp_path / "ck"
    shutil.copytree(checkpoint, ck)
    out = tmp_path / "scores"
    assert run_cli(["score", "--checkpoint", ck, "--data", data, "--out", out], capsys)[0] == 0
    assert run_cli(["score", "--checkpoint", ck, "--data", data, "--out", out], capsys)[0] == 0   # same: resumes
    weights = ck / "adapter.safetensors"
    weights.write_bytes(weights.read_bytes())                   # rewritten: another modification time
    import os
    os.utime(weights, ns=(1, 1))
    rc, _, err = run_cli(["score", "--checkpoint", ck, "--data", data, "--out", out], capsys)
    assert_one_line_error(rc, err, "score.json", "the checkpoint's files changed since", "--out")


def test_score_rescores_only_an_episode_changed_since_and_checks_every_episode_first(tmp_path, checkpoint, data,
                                                                                    capsys):
    """Each scored episode keeps its folder's fingerprint: one fixed in place is scored again, the others
    resume. Every episode.json is read before anything is scored, so a bad one costs no scores; a scores
    folder written before fingerprints existed still resumes."""
    import os
    import shutil

    d = tmp_path / "d"
    shutil.copytree(data, d)
    out = tmp_path / "scores"
    assert run_cli(["score", "--checkpoint", checkpoint, "--data", d, "--out", out], capsys)[0] == 0
    names = sorted(p.stem for p in (out / "episodes").glob("*.json"))
    marked = {}
    for n in names:                                     # mark every result, to see which are recomputed
        r = json.loads((out / "episodes" / f"{n}.json").read_text())
        r["progress"] = [0.5] * len(r["progress"])
        (out / "episodes" / f"{n}.json").write_text(json.dumps(r))
        marked[n] = r
    ep = d / names[0] / "episode.json"
    os.utime(ep, ns=(1, 1))                             # the first episode "fixed" in place
    assert run_cli(["score", "--checkpoint", checkpoint, "--data", d, "--out", out], capsys)[0] == 0
    again = {n: json.loads((out / "episodes" / f"{n}.json").read_text())["progress"] for n in names}
    assert again[names[0]] != [0.5] * len(again[names[0]])
    assert all(again[n] == [0.5] * len(again[n]) for n in names[1:])
    record = json.loads((out / "score.json").read_text())
    del record["fingerprints"]                           # a folder from before fingerprints
    (out / "score.json").write_text(json.dumps(record))
    assert run_cli(["score", "--checkpoint", checkpoint, "--data", d, "--out", out], capsys)[0] == 0
    bad = json.loads(ep.read_text())
    bad["task"] = None
    ep.write_text(json.dumps(bad))
    rc, _, err = run_cli(["score", "--checkpoint", checkpoint, "--data", d, "--out", tmp_path / "fresh"], capsys)
    assert_one_line_error(rc, err, "episode.json", "task")
    assert not (tmp_path / "fresh").exists()
    rc, _, err = run_cli(["score", "--checkpoint", checkpoint, "--data", d, "--out", checkpoint / "scores"], capsys)
    assert_one_line_error(rc, err, "inside the checkpoint")


def test_score_rule_flags_out_of_range_are_refused(tmp_path, checkpoint, data, capsys):
    for flag, value in (("--success-threshold", "nan"), ("--success-threshold", "1.5"), ("--stall-gain", "-0.1"),
                        ("--backward-drop", "-1")):
        rc, _, err = run_cli(["score", "--checkpoint", checkpoint, "--data", data, flag, value, "--out",
                              tmp_path / "s"], capsys)
        assert_one_line_error(rc, err, flag)
        assert not (tmp_path / "s").exists()
