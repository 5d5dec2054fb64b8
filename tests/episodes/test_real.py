"""Real-robot imports (episodes.real) on a tiny LeRobot v3 dataset and a plain folder built by hand.

The LeRobot dataset holds two episodes (10 and 12 frames at 10 fps) whose videos are concatenated
in one mp4 per camera, every frame a solid gray level of its own, so that the frame that comes
back can be told from its mean intensity (mp4v is lossy: levels are 10 apart, the tolerance 5).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from episodes.clips import time_linear_progress
from episodes.real import StateSpec, import_folder, import_lerobot, instruction, resolve_state, task_runs
from rigtools.cli import main
from rigtools.episode import read_episode
from rigtools.errors import InputError
from rigtools.rig import load_rig
from clitools import assert_one_line_error, run_cli  # noqa: E402
from lerobotfiles import (CAMERA_MAP, FPS, FRONT, H, IMG_LENGTHS, JOINTS, LENGTHS, POSE_STATE,  # noqa: E402
                          RIG_YAML, W, WRIST, front_level, image_at, joints_at, make_lerobot_images, tcp_pose_state,
                          png, rewrite_data, wrist_level, write_info, write_parquet, write_video)


def make_lerobot(root: Path) -> Path:
    """A LeRobot v3 dataset with two episodes, a front and a wrist video, joint states."""
    total = sum(LENGTHS)
    write_info(root)
    starts = [0, LENGTHS[0]]
    eps = {"episode_index": [0, 1], "tasks": [["pick up the cube"], ["pick up the cube"]],
           "length": list(LENGTHS), "data/chunk_index": [0, 0], "data/file_index": [0, 0],
           "dataset_from_index": starts, "dataset_to_index": [s + n for s, n in zip(starts, LENGTHS)]}
    for key in (FRONT, WRIST):
        eps[f"videos/{key}/chunk_index"] = [0, 0]
        eps[f"videos/{key}/file_index"] = [0, 0]
        eps[f"videos/{key}/from_timestamp"] = [s / FPS for s in starts]
        eps[f"videos/{key}/to_timestamp"] = [(s + n) / FPS for s, n in zip(starts, LENGTHS)]
    write_parquet(root / "meta" / "episodes" / "chunk-000" / "file-000.parquet", eps)
    ep_idx = [e for e, n in enumerate(LENGTHS) for _ in range(n)]
    frame_idx = [k for n in LENGTHS for k in range(n)]
    write_parquet(root / "data" / "chunk-000" / "file-000.parquet", {
        "episode_index": ep_idx, "frame_index": frame_idx, "timestamp": [k / FPS for k in frame_idx],
        "index": list(range(total)),
        "observation.state": [joints_at(g).astype(np.float32).tolist() for g in range(total)]})
    write_video(root / "videos" / FRONT / "chunk-000" / "file-000.mp4", [front_level(k) for k in range(total)])
    write_video(root / "videos" / WRIST / "chunk-000" / "file-000.mp4", [wrist_level(k) for k in range(total)])
    return root


def tree_hash(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture
def rig_path(tmp_path) -> Path:
    p = tmp_path / "rig.yaml"
    p.write_text(RIG_YAML)
    return p


@pytest.fixture(scope="module")
def imported(tmp_path_factory):
    """(source, rig path, out, manifest, source hash before) of one import shared by the tests."""
    tmp = tmp_path_factory.mktemp("lerobot")
    src = make_lerobot(tmp / "franka_pick")
    rig = tmp / "rig.yaml"
    rig.write_text(RIG_YAML)
    before = tree_hash(src)
    out = tmp / "out"
    manifest = import_lerobot(src, rig_path=rig, out=out, camera_map=CAMERA_MAP, progress=False)
    return src, rig, out, manifest, before


# ---- LeRobot v3 ------------------------------------------------------------------------------

def test_lerobot_import_writes_one_episode_folder_per_episode(imported):
    src, _, out, manifest, before = imported
    assert sorted(p.name for p in out.iterdir()) == ["dataset.json", "episode-000000", "episode-000001"]
    assert json.loads((out / "dataset.json").read_text()) == manifest
    assert manifest["kind"] == "real"
    assert [e["name"] for e in manifest["episodes"]] == ["episode-000000", "episode-000001"]
    for e in manifest["episodes"]:
        assert e["split"] in {"train", "val", "test"}
        ep = read_episode(out / e["name"])
        assert ep.meta["split"] == e["split"] and ep.meta["execution"] == e["execution"]
        assert ep.task == "pick up the cube" and ep.outcome == "demo"
        assert ep.views == ["front", "wrist"]
    assert tree_hash(src) == before  # the source is only read


@pytest.mark.parametrize("episode", [0, 1])
def test_lerobot_frames_come_back_in_order(imported, episode):
    _, _, out, _, _ = imported
    ep = read_episode(out / f"episode-{episode:06d}")
    n, first = LENGTHS[episode], sum(LENGTHS[:episode])  # episode 1 starts 10 frames into the videos
    assert ep.T == n
    np.testing.assert_allclose(ep.timestamps, np.arange(n) / FPS, atol=1e-6)
    for view, level in (("front", front_level), ("wrist", wrist_level)):
        frames = ep.frames(view)
        assert frames.shape == (n, H, W, 3) and frames.dtype == np.uint8
        means = frames.reshape(n, -1).mean(axis=1)
        np.testing.assert_allclose(means, [level(first + k) for k in range(n)], atol=5)


@pytest.mark.parametrize("episode", [0, 1])
def test_lerobot_camera_poses(imported, episode):
    _, rig_file, out, _, _ = imported
    rig = load_rig(rig_file)
    ep = read_episode(out / f"episode-{episode:06d}")
    first = sum(LENGTHS[:episode])
    q = np.stack([joints_at(first + k).astype(np.float32).astype(np.float64) for k in range(ep.T)])
    assert ep.joints["names"] == JOINTS
    np.testing.assert_allclose(ep.joints["values"], q, atol=1e-12)
    np.testing.assert_allclose(ep.cameras["wrist"].T_world_cam, rig.T_world_cam("wrist", q), atol=1e-12)
    assert not np.allclose(ep.cameras["wrist"].T_world_cam[0], ep.cameras["wrist"].T_world_cam[-1])  # it moves
    np.testing.assert_allclose(ep.cameras["front"].T_world_cam, np.broadcast_to(rig.T_world_cam("front"),
                                                                                (ep.T, 4, 4)), atol=0)
    assert ep.cameras["wrist"].camera == rig.cameras["wrist"].camera


@pytest.mark.parametrize("episode", [0, 1])
def test_lerobot_labels_are_time_linear(imported, episode):
    _, _, out, _, _ = imported
    ep = read_episode(out / f"episode-{episode:06d}")
    n = LENGTHS[episode]
    np.testing.assert_allclose(ep.progress, time_linear_progress(n, full_at=0.95), atol=1e-15)
    assert ep.progress[-1] == 1.0 and np.all(ep.progress[:-1] < 1.0)
    np.testing.assert_allclose(ep.progress[:-1], np.arange(n - 1) / (n - 1) / 0.95, atol=1e-12)


def test_lerobot_frames_subsample(tmp_path, rig_path):
    src = make_lerobot(tmp_path / "ds")
    out = tmp_path / "out"
    import_lerobot(src, rig_path=rig_path, out=out, camera_map=f"{FRONT}=front", frames=4, progress=False)
    ep = read_episode(out / "episode-000001")
    assert ep.views == ["front"] and ep.joints["names"] == JOINTS  # named joints are kept, though no view needs them
    assert len(ep.joints["values"]) == 4 and np.asarray(ep.state["observation.state"]).shape == (4, 7)
    keep = [0, 4, 7, 11]  # uniform 4 of 12
    np.testing.assert_allclose(ep.timestamps, np.array(keep) / FPS, atol=1e-6)
    np.testing.assert_allclose(ep.frames("front").reshape(4, -1).mean(axis=1), [front_level(10 + k) for k in keep],
                               atol=5)
    assert ep.meta["frames_kept"] == keep and ep.meta["frames_total"] == 12


def test_cli_import_lerobot(tmp_path, rig_path, capsys):
    src = make_lerobot(tmp_path / "ds")
    out = tmp_path / "out"
    rc, stdout, err = run_cli(["data", "import-lerobot", "--dataset", src, "--rig", rig_path, "--cameras", CAMERA_MAP,
                               "--task", "put the cube away", "--full-at", "0.5", "--out", out], capsys)
    assert rc == 0, err
    assert "imported 2 episodes" in stdout
    ep = read_episode(out / "episode-000000")
    assert ep.task == "put the cube away"
    np.testing.assert_allclose(ep.progress, time_linear_progress(10, full_at=0.5), atol=1e-15)


@pytest.mark.parametrize("command", ["import-lerobot", "import-folder"])
@pytest.mark.parametrize("full_at", ["0", "-1", "nan", "inf", "2"])
def test_full_at_outside_0_1_is_refused_before_any_work(tmp_path, rig_path, capsys, command, full_at):
    src = tmp_path / "missing"              # not read: the flag is refused first
    given = (["--dataset", src, "--cameras", CAMERA_MAP] if command == "import-lerobot"
             else ["--folder", src, "--task", "pick"])
    rc, _, err = run_cli(["data", command, *given, "--rig", rig_path, "--full-at", full_at, "--out", tmp_path / "out"],
                         capsys)
    assert_one_line_error(rc, err, "--full-at", "(0, 1]", full_at)
    assert not (tmp_path / "out").exists()
    with pytest.raises(InputError, match="--full-at"):
        time_linear_progress(5, full_at=float(full_at))
    assert time_linear_progress(3, full_at=1).tolist() == [0.0, 0.5, 1.0]


def test_lerobot_v21_is_refused(tmp_path, rig_path, capsys):
    src = write_info(tmp_path / "ds", version="v2.1")
    with pytest.raises(InputError, match="v2.1"):
        import_lerobot(src, rig_path=rig_path, out=tmp_path / "out", camera_map=CAMERA_MAP, progress=False)
    rc, _, err = run_cli(["data", "import-lerobot", "--dataset", src, "--rig", rig_path, "--cameras", CAMERA_MAP,
                          "--out", tmp_path / "out"], capsys)
    assert_one_line_error(rc, err, "info.json", "codebase_version", "lerobot.scripts.convert_dataset_v21_to_v30")
    assert not (tmp_path / "out").exists()


def test_lerobot_unknown_video_key_is_refused(tmp_path, rig_path, capsys):
    src = write_info(tmp_path / "ds")  # refused before any parquet is read
    rc, _, err = run_cli(["data", "import-lerobot", "--dataset", src, "--rig", rig_path, "--cameras",
                          "observation.images.side=front", "--out", tmp_path / "out"], capsys)
    assert_one_line_error(rc, err, "observation.images.side", FRONT)  # names the videos it has
    assert not (tmp_path / "out").exists()


def test_lerobot_bad_camera_map_and_out(tmp_path, rig_path, capsys):
    src = write_info(tmp_path / "ds")  # refused before any parquet is read
    for cameras, name in ((f"{FRONT}=side", "side"), (FRONT, "video_key=rig_camera")):
        rc, _, err = run_cli(["data", "import-lerobot", "--dataset", src, "--rig", rig_path, "--cameras", cameras,
                              "--out", tmp_path / "out"], capsys)
        assert_one_line_error(rc, err, name)
    for cameras, name in ((f"{FRONT}=front,{WRIST}=front", "rig camera 'front' is given twice"),
                          (f"{FRONT}=front,{FRONT}=wrist", f"'{FRONT}' is given twice")):
        rc, _, err = run_cli(["data", "import-lerobot", "--dataset", src, "--rig", rig_path, "--cameras", cameras,
                              "--out", tmp_path / "out"], capsys)
        assert_one_line_error(rc, err, "--cameras", name)
    assert not (tmp_path / "out").exists()
    with pytest.raises(InputError, match="inside"):
        import_lerobot(src, rig_path=rig_path, out=src / "imported", camera_map=CAMERA_MAP, progress=False)
    with pytest.raises(InputError, match="no meta/info.json"):
        import_lerobot(tmp_path, rig_path=rig_path, out=tmp_path / "out2", camera_map=CAMERA_MAP, progress=False)


def test_state_joints_by_name_never_by_position():
    names = ["gripper"] + [f"robot/{j}" for j in reversed(JOINTS)]
    info = {"features": {"observation.state": {"shape": [8], "names": {"motors": names}}}}
    plan = resolve_state(info, Path("info.json"), spec=StateSpec(), mounted=["wrist"])
    assert plan.kind == "joints" and plan.index == (7, 6, 5, 4, 3, 2, 1) and "by name" in plan.how
    unnamed = {"features": {"observation.state": {"shape": [9], "names": None}}}
    with pytest.raises(InputError, match="9 unnamed values"):
        resolve_state(unnamed, Path("info.json"), spec=StateSpec(), mounted=["wrist"])
    plan = resolve_state(unnamed, Path("info.json"), spec=StateSpec(joint_columns=tuple("8765432")), mounted=["wrist"])
    assert plan.index == (8, 7, 6, 5, 4, 3, 2)
    assert resolve_state(unnamed, Path("info.json"), spec=StateSpec(), mounted=[]).kind == "none"  # fixed views only
    twice = {"features": {"observation.state": {"shape": [8], "names": JOINTS + ["left/panda_joint3"]}}}
    with pytest.raises(InputError, match="panda_joint3, left/panda_joint3 all name panda_joint3"):
        resolve_state(twice, Path("info.json"), spec=StateSpec(), mounted=["wrist"])


# ---- plain folders ---------------------------------------------------------------------------

def make_folder(root: Path, *, n: int = 5, joints: bool = True, names=lambda k: f"{k:06d}.png") -> Path:
    for ep in ("ep0",):
        for view, level in (("front", front_level), ("wrist", wrist_level)):
            d = root / ep / view
            d.mkdir(parents=True)
            for k in range(n):
                img = np.zeros((H, W, 3), np.uint8)
                img[..., 0], img[..., 1], img[..., 2] = level(k), k, 255 - k  # RGB, exact in PNG
                assert cv2.imwrite(str(d / names(k)), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        if joints:
            rows = ["t," + ",".join(JOINTS)] + [f"{0.5 + 0.2 * k}," + ",".join(f"{v:.6f}" for v in joints_at(k))
                                                for k in range(n)]
            (root / ep / "joints.csv").write_text("\n".join(rows) + "\n")
    return root


def test_import_folder(tmp_path, rig_path):
    src = make_folder(tmp_path / "rec")
    before = tree_hash(src)
    out = tmp_path / "out"
    manifest = import_folder(src, rig_path=rig_path, out=out, task="stack the cubes", progress=False)
    assert [e["name"] for e in manifest["episodes"]] == ["ep0"]
    assert manifest["episodes"][0]["split"] in {"train", "val", "test"}
    ep = read_episode(out / "ep0")
    assert ep.task == "stack the cubes" and ep.views == ["front", "wrist"]
    np.testing.assert_allclose(ep.timestamps, 0.5 + 0.2 * np.arange(5), atol=1e-12)
    frames = ep.frames("front")
    assert frames[:, 0, 0].tolist() == [[front_level(k), k, 255 - k] for k in range(5)]  # RGB order kept
    q = np.stack([np.round(joints_at(k), 6) for k in range(5)])
    rig = load_rig(rig_path)
    np.testing.assert_allclose(ep.cameras["wrist"].T_world_cam, rig.T_world_cam("wrist", q), atol=1e-12)
    np.testing.assert_allclose(ep.progress, time_linear_progress(5), atol=1e-15)
    assert tree_hash(src) == before


@pytest.mark.parametrize("names", [lambda k: f"{k}.png", lambda k: f"{9.5 + 0.1 * k:.1f}.png"],
                         ids=["unpadded", "times"])
def test_import_folder_pairs_frames_with_joint_rows_in_number_order(tmp_path, rig_path, names):
    """``10.png`` is the eleventh frame, not the third (as text it sorts before ``2.png``): each
    frame stays with its own joint row; time-named frames 9.5 ... 10.6 s likewise."""
    src = make_folder(tmp_path / "rec", n=12, names=names)
    import_folder(src, rig_path=rig_path, out=tmp_path / "out", task="pick", progress=False)
    ep = read_episode(tmp_path / "out" / "ep0")
    assert ep.frames("front")[:, 0, 0, 1].tolist() == list(range(12))      # green = frame number
    np.testing.assert_allclose(ep.joints["values"], np.round([joints_at(k) for k in range(12)], 6), atol=1e-12)


def test_import_folder_refuses_an_ambiguous_frame_order(tmp_path, rig_path, capsys):
    src = make_folder(tmp_path / "rec", n=12, names=lambda k: f"{'a' if k < 11 else 'b'}_{k}.png")
    rc, _, err = run_cli(["data", "import-folder", "--folder", src, "--rig", rig_path, "--task", "pick",
                          "--out", tmp_path / "out"], capsys)
    assert_one_line_error(rc, err, str(src / "ep0" / "front"), "a_10.png", "a_2.png")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("frames, want", [(range(5), "frame 000000.png of view 'wrist' is 32x24"),
                                          ([3], "frame 000003.png of view 'wrist' is 32x24")],
                         ids=["whole view", "one frame"])
def test_import_folder_frames_of_another_size_than_the_rig_camera_are_refused(tmp_path, rig_path, capsys, frames,
                                                                               want):
    src = make_folder(tmp_path / "rec")
    for k in frames:
        assert cv2.imwrite(str(src / "ep0" / "wrist" / f"{k:06d}.png"), np.zeros((24, 32, 3), np.uint8))
    rc, _, err = run_cli(["data", "import-folder", "--folder", src, "--rig", rig_path, "--task", "pick",
                          "--out", tmp_path / "out"], capsys)
    assert_one_line_error(rc, err, str(src / "ep0" / "wrist"), want, f"rig camera 'wrist' is {W}x{H}")
    assert not (tmp_path / "out").exists()


def test_import_folder_without_joints_is_refused(tmp_path, rig_path, capsys):
    src = make_folder(tmp_path / "rec", joints=False)
    rc, _, err = run_cli(["data", "import-folder", "--folder", src, "--rig", rig_path, "--task", "pick",
                          "--out", tmp_path / "out"], capsys)
    assert_one_line_error(rc, err, "joints.csv")
    assert not (tmp_path / "out").exists()                       # nothing half-written
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".out")]


# ---- a LeRobot v3 recording as its writer lays it out, AV1 video ----------------------------------
AV1_LENGTHS = (6, 5, 7)


def encode_av1(path: Path, levels) -> list[float]:
    """Encode solid frames with libsvtav1 (LeRobot's default vcodec) at FPS; returns each frame's
    presentation time read back from the file."""
    import av

    path.parent.mkdir(parents=True, exist_ok=True)
    with av.open(str(path), "w") as out:
        s = out.add_stream("libsvtav1", rate=FPS)
        s.width, s.height, s.pix_fmt = W, H, "yuv420p"
        for g in levels:
            for p in s.encode(av.VideoFrame.from_ndarray(np.full((H, W, 3), g, np.uint8), format="rgb24")):
                out.mux(p)
        for p in s.encode():
            out.mux(p)
    with av.open(str(path)) as f:
        st = f.streams.video[0]
        return sorted(float(fr.pts * st.time_base) for fr in f.decode(st))


def make_lerobot_av1(root: Path) -> Path:
    """Three episodes over two data files and two video chunks: episode 0 alone in
    data/chunk-000/file-000 and videos/.../chunk-000/file-000, episodes 1 and 2 concatenated in
    data/chunk-000/file-001 and videos/.../chunk-001/file-000 (from_timestamp measured from the
    encoded file, as the writer does); meta/tasks.parquet indexed by task; per-video info blocks."""
    lengths = AV1_LENGTHS
    info = json.loads(write_info(root).joinpath("meta", "info.json").read_text())
    info.update(total_episodes=3, total_frames=sum(lengths), total_tasks=1, chunks_size=1)
    info["features"] = {k: v for k, v in info["features"].items() if k != WRIST}
    info["features"]["task_index"] = {"dtype": "int64", "shape": [1], "names": None}
    rows = {"episode_index": [], "frame_index": [], "timestamp": [], "index": [], "task_index": [],
            "observation.state": []}
    eps = {k: [] for k in ("episode_index", "tasks", "length", "data/chunk_index", "data/file_index",
                           "dataset_from_index", "dataset_to_index", f"videos/{FRONT}/chunk_index",
                           f"videos/{FRONT}/file_index", f"videos/{FRONT}/from_timestamp",
                           f"videos/{FRONT}/to_timestamp")}
    level = lambda e, k: 20 + 60 * e + 10 * k  # noqa: E731
    files = {0: [0], 1: [1, 2]}                                   # video chunk -> episodes
    g = 0
    for chunk, members in files.items():
        stamps = encode_av1(root / "videos" / FRONT / f"chunk-{chunk:03d}" / "file-000.mp4",
                            [level(e, k) for e in members for k in range(lengths[e])])
        at = 0
        for e in members:
            eps["episode_index"].append(e), eps["tasks"].append(["stack the blocks"]), eps["length"].append(lengths[e])
            eps["data/chunk_index"].append(0), eps["data/file_index"].append(0 if e == 0 else 1)
            eps["dataset_from_index"].append(g), eps["dataset_to_index"].append(g + lengths[e])
            eps[f"videos/{FRONT}/chunk_index"].append(chunk), eps[f"videos/{FRONT}/file_index"].append(0)
            eps[f"videos/{FRONT}/from_timestamp"].append(stamps[at])
            eps[f"videos/{FRONT}/to_timestamp"].append(stamps[at + lengths[e] - 1] + 1 / FPS)
            for k in range(lengths[e]):
                for col, v in (("episode_index", e), ("frame_index", k), ("timestamp", k / FPS), ("index", g),
                               ("task_index", 0), ("observation.state", joints_at(g).astype(np.float32).tolist())):
                    rows[col].append(v)
                g += 1
            at += lengths[e]
    for f in (0, 1):
        sel = [i for i, e in enumerate(rows["episode_index"]) if (e == 0) == (f == 0)]
        write_parquet(root / "data" / "chunk-000" / f"file-{f:03d}.parquet",
                      {k: [v[i] for i in sel] for k, v in rows.items()})
    write_parquet(root / "meta" / "episodes" / "chunk-000" / "file-000.parquet", eps)
    # pandas writes the task index as a column named "task"
    write_parquet(root / "meta" / "tasks.parquet", {"task_index": [0], "task": ["stack the blocks"]})
    info["features"][FRONT]["info"] = {"video.height": H, "video.width": W, "video.codec": "av1",
                                       "video.pix_fmt": "yuv420p", "video.is_depth_map": False, "video.fps": FPS,
                                       "video.channels": 3, "has_audio": False}
    (root / "meta" / "info.json").write_text(json.dumps(info, indent=1))
    return root


def test_lerobot_av1_multi_file_import(tmp_path, rig_path):
    import av

    src = make_lerobot_av1(tmp_path / "ds")
    with av.open(str(src / "videos" / FRONT / "chunk-001" / "file-000.mp4")) as f:
        assert f.streams.video[0].codec_context.name in ("libdav1d", "av1")
    out = tmp_path / "out"
    manifest = import_lerobot(src, rig_path=rig_path, out=out, camera_map=f"{FRONT}=front", progress=False)
    assert [e["name"] for e in manifest["episodes"]] == [f"episode-{e:06d}" for e in range(3)]
    for e, n in enumerate(AV1_LENGTHS):
        ep = read_episode(out / f"episode-{e:06d}")
        assert ep.T == n and ep.task == "stack the blocks"
        means = ep.frames("front").reshape(n, -1).mean(axis=1)
        np.testing.assert_allclose(means, [20 + 60 * e + 10 * k for k in range(n)], atol=4)


def test_lerobot_undecodable_codec_is_named_up_front(tmp_path, rig_path, capsys):
    src = write_info(tmp_path / "ds")
    info = json.loads((src / "meta" / "info.json").read_text())
    info["features"][FRONT]["info"] = {"video.codec": "nosuchcodec"}
    (src / "meta" / "info.json").write_text(json.dumps(info))
    rc, _, err = run_cli(["data", "import-lerobot", "--dataset", src, "--rig", rig_path, "--cameras",
                          f"{FRONT}=front", "--out", tmp_path / "out"], capsys)  # before any parquet or video
    assert_one_line_error(rc, err, "nosuchcodec", FRONT)
    assert not (tmp_path / "out").exists()


def test_lerobot_tasks_kept_per_frame_with_a_stated_instruction(tmp_path, rig_path):
    src = make_lerobot_images(tmp_path / "ds", state_names=JOINTS + ["gripper"],
                              state_at=lambda g: [*joints_at(g), 0.04])
    out = tmp_path / "out"
    import_lerobot(src, rig_path=rig_path, out=out, camera_map=f"{FRONT}=front", progress=False)
    ep = read_episode(out / "episode-000000")
    assert ep.meta["tasks"] == [{"task": "pick the cube", "frames": [0, 5]},
                                {"task": "place the cube", "frames": [5, 10]}]
    assert ep.task == "pick the cube, then place the cube" and ep.meta["task_rule"] == "join"
    assert read_episode(out / "episode-000001").task == "place the cube"
    for rule, want in (("first", "pick the cube"), ("last", "place the cube")):
        o = tmp_path / f"out-{rule}"
        import_lerobot(src, rig_path=rig_path, out=o, camera_map=f"{FRONT}=front", task_rule=rule, progress=False)
        assert read_episode(o / "episode-000000").task == want
    runs = task_runs([0, 0, 1, 0], {0: "a", 1: "b"}, source=Path("d.parquet"))
    assert [r["frames"] for r in runs] == [[0, 2], [2, 3], [3, 4]] and instruction(runs, "join") == "a, then b, then a"
    with pytest.raises(InputError, match="task_index 7"):
        task_runs([0, 7], {0: "a"}, source=Path("d.parquet"))


def test_lerobot_image_features_read_exactly_and_state_action_kept(tmp_path, rig_path):
    src = make_lerobot_images(tmp_path / "ds", state_names=JOINTS + ["gripper"],
                              state_at=lambda g: [*joints_at(g), 0.04 - 0.001 * g])
    before = tree_hash(src)
    out = tmp_path / "out"
    import_lerobot(src, rig_path=rig_path, out=out, camera_map=CAMERA_MAP, progress=False)
    assert tree_hash(src) == before
    rig = load_rig(rig_path)
    for e, n in enumerate(IMG_LENGTHS):
        ep = read_episode(out / f"episode-{e:06d}")
        first = sum(IMG_LENGTHS[:e])
        for view in ("front", "wrist"):
            np.testing.assert_array_equal(ep.frames(view), np.stack([image_at(first + k, view) for k in range(n)]))
        state = np.float32([[*joints_at(first + k), 0.04 - 0.001 * (first + k)] for k in range(n)])
        np.testing.assert_array_equal(ep.state["observation.state"], state.astype(np.float64))  # gripper included
        action = np.float32([[*joints_at(first + k + 1), 0.04 - 0.001 * (first + k + 1)] for k in range(n)])
        np.testing.assert_array_equal(ep.state["action"], action.astype(np.float64))
        assert ep.meta["state_names"]["observation.state"] == JOINTS + ["gripper"]
        q = state[:, :7].astype(np.float64)
        np.testing.assert_array_equal(ep.joints["values"], q)
        np.testing.assert_allclose(ep.cameras["wrist"].T_world_cam, rig.T_world_cam("wrist", q), atol=1e-12)


def test_lerobot_cartesian_state_is_refused_without_state_format(tmp_path, rig_path, capsys):
    src = make_lerobot_images(tmp_path / "ds", state_names=POSE_STATE, state_at=tcp_pose_state)
    rc, _, err = run_cli(["data", "import-lerobot", "--dataset", src, "--rig", rig_path, "--cameras", CAMERA_MAP,
                          "--out", tmp_path / "out"], capsys)
    assert_one_line_error(rc, err, "info.json", "x, y, z, qx, qy, qz, qw, gripper", "wrist", "--state-format",
                          "--joint-columns")
    assert not (tmp_path / "out").exists()
    rc, _, err = run_cli(["data", "import-lerobot", "--dataset", src, "--rig", rig_path, "--cameras", CAMERA_MAP,
                          "--joint-columns", "x,y,z,qx,qy,qz,roll", "--out", tmp_path / "out"], capsys)
    assert_one_line_error(rc, err, "--joint-columns", "'roll'", "x, y, z, qx, qy, qz, qw, gripper")
    rc, _, err = run_cli(["data", "import-lerobot", "--dataset", src, "--rig", rig_path, "--cameras", CAMERA_MAP,
                          "--state-format", "xyzq", "--out", tmp_path / "out"], capsys)
    assert_one_line_error(rc, err, "--state-link")
    rc, _, err = run_cli(["data", "import-lerobot", "--dataset", src, "--rig", rig_path, "--cameras", CAMERA_MAP,
                          "--state-format", "xyzq", "--state-link", "panda_link3", "--out", tmp_path / "out"], capsys)
    assert_one_line_error(rc, err, "panda_link3", "panda_link8", "panda_joint4")     # not rigidly attached
    assert not (tmp_path / "out").exists()


def test_lerobot_cartesian_state_through_state_format(tmp_path, rig_path, capsys):
    src = make_lerobot_images(tmp_path / "ds", state_names=POSE_STATE, state_at=tcp_pose_state)
    out = tmp_path / "out"
    rc, stdout, err = run_cli(["data", "import-lerobot", "--dataset", src, "--rig", rig_path, "--cameras", CAMERA_MAP,
                               "--state-format", "xyzq", "--state-link", "panda_hand_tcp", "--out", out], capsys)
    assert rc == 0, err
    rig = load_rig(rig_path)
    for e, n in enumerate(IMG_LENGTHS):
        ep = read_episode(out / f"episode-{e:06d}")
        first = sum(IMG_LENGTHS[:e])
        q = np.stack([joints_at(first + k) for k in range(n)])
        # the same wrist poses as the joints through FK (the state is float32: ~1e-7 m)
        np.testing.assert_allclose(ep.cameras["wrist"].T_world_cam, rig.T_world_cam("wrist", q), atol=2e-6)
        assert ep.joints is None and "T_world_panda_hand_tcp (xyzq)" in ep.meta["state_from"]
        assert np.asarray(ep.state["observation.state"]).shape == (n, 8)


def test_lerobot_several_listed_tasks_without_task_index_are_refused(tmp_path, rig_path, capsys):
    import pyarrow.parquet as pq

    src = make_lerobot_images(tmp_path / "ds", state_names=JOINTS + ["gripper"], state_at=lambda g: [*joints_at(g), 0])
    path = src / "data" / "chunk-000" / "file-000.parquet"
    pq.write_table(pq.read_table(path).drop(["task_index"]), path)
    rc, _, err = run_cli(["data", "import-lerobot", "--dataset", src, "--rig", rig_path, "--cameras", f"{FRONT}=front",
                          "--out", tmp_path / "out"], capsys)
    assert_one_line_error(rc, err, "file-000.parquet", "2 tasks", "--task")


def test_lerobot_pose_state_that_is_not_a_pose_is_refused(tmp_path, rig_path, capsys):
    bad = lambda g: [*tcp_pose_state(g)[:3], 0.5, 0.5, 0.5, 0.9, 0.0] if g == 3 else tcp_pose_state(g)  # noqa: E731
    src = make_lerobot_images(tmp_path / "ds", state_names=POSE_STATE, state_at=bad)
    rc, _, err = run_cli(["data", "import-lerobot", "--dataset", src, "--rig", rig_path, "--cameras", CAMERA_MAP,
                          "--state-format", "xyzq", "--state-link", "panda_hand_tcp", "--out", tmp_path / "out"], capsys)
    assert_one_line_error(rc, err, "file-000.parquet", "episode 0, frame 3", "quaternion norm")
    assert not (tmp_path / "out").exists()



# ---- a wrong or ambiguous state never imports silently (issue 24, done-when 3) ---------------------
GENERIC = [f"q{i}" for i in range(1, 8)]


def _import_argv(src, rig_path, out, *extra):
    return ["data", "import-lerobot", "--dataset", src, "--rig", rig_path, "--cameras", CAMERA_MAP, *extra,
            "--out", out]


@pytest.mark.parametrize("case", ["generic names", "unnamed", "ambiguous", "one joint missing", "joint columns count",
                                  "joint column out of range"])
def test_lerobot_wrong_or_ambiguous_state_exits_2_naming_the_columns(tmp_path, rig_path, capsys, case):
    names, extra, want = {
        "generic names": (["gripper", *GENERIC], [], ["info.json", "gripper, q1, q2, q3, q4, q5, q6, q7", "wrist",
                                                      "--joint-columns"]),
        "unnamed": (["gripper", *GENERIC], [], ["info.json", "8 unnamed values", "--joint-columns"]),
        "ambiguous": ([*JOINTS, "left/panda_joint3"], [], ["info.json", "panda_joint3, left/panda_joint3",
                                                           "--joint-columns"]),
        "one joint missing": ([*JOINTS[:6], "gripper"], [], ["info.json", ", ".join([*JOINTS[:6], "gripper"]),
                                                             "panda_joint1..panda_joint7"]),
        "joint columns count": (["gripper", *GENERIC], ["--joint-columns", "q1,q2,q3"],
                                ["--joint-columns", "needs 7", "got 3"]),
        "joint column out of range": (["gripper", *GENERIC], ["--joint-columns", "1,2,3,4,5,6,8"],
                                      ["--joint-columns", "'8'", "8 unnamed values"]),
    }[case]
    src = make_lerobot_images(tmp_path / "ds", state_names=names, state_at=lambda g: [0.0] * len(names),
                              names_listed=case not in ("unnamed", "joint column out of range"))
    before = tree_hash(src)
    rc, _, err = run_cli(_import_argv(src, rig_path, tmp_path / "out", *extra), capsys)
    assert_one_line_error(rc, err, *want)
    assert not (tmp_path / "out").exists() and tree_hash(src) == before


def test_lerobot_joint_columns_place_the_wrist_by_the_named_entries(tmp_path, rig_path, capsys):
    """A state whose entries do not name the joints (gripper first, then q1..q7), read through
    --joint-columns: the joints are those entries, the gripper is kept, the wrist is placed by FK."""
    names = ["gripper", *GENERIC]
    src = make_lerobot_images(tmp_path / "ds", state_names=names, state_at=lambda g: [0.04 - 0.001 * g, *joints_at(g)])
    out = tmp_path / "out"
    rc, _, err = run_cli(_import_argv(src, rig_path, out, "--joint-columns", ",".join(GENERIC)), capsys)
    assert rc == 0, err
    rig = load_rig(rig_path)
    for e, n in enumerate(IMG_LENGTHS):
        ep = read_episode(out / f"episode-{e:06d}")
        first = sum(IMG_LENGTHS[:e])
        q = np.float32([joints_at(first + k) for k in range(n)]).astype(np.float64)
        np.testing.assert_array_equal(ep.joints["values"], q)
        assert ep.joints["names"] == JOINTS and "--joint-columns" in ep.meta["state_from"]
        np.testing.assert_array_equal(np.asarray(ep.state["observation.state"])[:, 0],
                                      np.float32([0.04 - 0.001 * (first + k) for k in range(n)]).astype(np.float64))
        np.testing.assert_allclose(ep.cameras["wrist"].T_world_cam, rig.T_world_cam("wrist", q), atol=1e-12)
    # unnamed entries are chosen by position (0-based): the same import
    src2 = make_lerobot_images(tmp_path / "ds2", state_names=names, state_at=lambda g: [0.04 - 0.001 * g, *joints_at(g)],
                               names_listed=False)
    rc, _, err = run_cli(_import_argv(src2, rig_path, tmp_path / "out2", "--joint-columns", "1,2,3,4,5,6,7"), capsys)
    assert rc == 0, err
    np.testing.assert_array_equal(read_episode(tmp_path / "out2" / "episode-000001").joints["values"],
                                  read_episode(out / "episode-000001").joints["values"])


# ---- a recording that would import into an unreadable dataset is refused at import ----------------

def _set_state(g: int, j: int, v: float):
    return lambda c: c["observation.state"][g].__setitem__(j, v)


def _set_time(g: int, v: float):
    return lambda c: c["timestamp"].__setitem__(g, v)


def _swap_times(g: int):
    return lambda c: c["timestamp"].__setitem__(slice(g, g + 2), c["timestamp"][g:g + 2][::-1])


@pytest.mark.parametrize("change, want", [
    (_set_state(3, 2, float("nan")), ["episode 0, frame 3, column observation.state[panda_joint3]", "NaN"]),
    (_set_state(12, 0, float("inf")), ["episode 1, frame 2, column observation.state[panda_joint1]", "inf"]),
    (_set_state(5, 0, 10.0), ["episode 0, frame 5, column observation.state[panda_joint1]", "outside the joint limits"]),
    (_set_time(4, 0.3), ["episode 0, frame 4, column timestamp", "does not increase"]),         # frame 3's time
    (_swap_times(6), ["episode 0, frame 7, column timestamp", "does not increase"]),
    (_set_time(2, float("nan")), ["episode 0, frame 2, column timestamp", "NaN"]),
], ids=["nan joint", "inf joint", "joint beyond limits", "time twice", "times swapped", "nan time"])
def test_lerobot_bad_joints_or_timestamps_are_refused_naming_file_episode_frame_column(tmp_path, rig_path, capsys,
                                                                                      change, want):
    src = make_lerobot_images(tmp_path / "ds", state_names=JOINTS + ["gripper"], state_at=lambda g: [*joints_at(g), 0])
    path = rewrite_data(src, change)
    rc, _, err = run_cli(_import_argv(src, rig_path, tmp_path / "out"), capsys)
    assert_one_line_error(rc, err, path, *want)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("extra, flag", [(["--units", "mm,deg"], "--units"),
                                         (["--state-link", "panda_hand_tcp"], "--state-link")])
def test_lerobot_pose_state_flags_without_state_format_are_refused(tmp_path, rig_path, capsys, extra, flag):
    """--units (or --state-link) without --state-format would be ignored: the state read as joints."""
    src = make_lerobot_images(tmp_path / "ds", state_names=JOINTS + ["gripper"], state_at=lambda g: [*joints_at(g), 0])
    rc, _, err = run_cli(_import_argv(src, rig_path, tmp_path / "out", *extra), capsys)
    assert_one_line_error(rc, err, f"key '{flag}'", "describes a pose state: give --state-format too")
    assert not (tmp_path / "out").exists()


def _rig_with_urdf(tmp_path: Path, rename: dict[str, str]) -> Path:
    """RIG_YAML with the builtin Franka URDF copied beside it, names replaced as in ``rename``."""
    from rigtools.robot import resolve_urdf

    text = resolve_urdf("builtin:franka_panda").read_text()
    rig = RIG_YAML.replace("'builtin:franka_panda'", "arm.urdf")
    for old, new in rename.items():
        text, rig = text.replace(f'"{old}"', f'"{new}"'), rig.replace(f"mount: {old}", f"mount: {new}")
    (tmp_path / "arm.urdf").write_text(text)
    (tmp_path / "rig.yaml").write_text(rig)
    return tmp_path / "rig.yaml"


def test_lerobot_joint_limits_are_read_by_joint_name_not_through_panda_link8(tmp_path, capsys):
    """A rig URDF whose flange is not called panda_link8 (the wrist on 'tool0'): the joints' limits
    come from panda_joint1..7 by name, so the import runs and a joint beyond its limit is still refused."""
    rig = _rig_with_urdf(tmp_path, {"panda_link8": "tool0"})
    src = make_lerobot_images(tmp_path / "ds", state_names=JOINTS + ["gripper"], state_at=lambda g: [*joints_at(g), 0])
    rc, _, err = run_cli(_import_argv(src, rig, tmp_path / "out"), capsys)
    assert rc == 0, err
    path = rewrite_data(src, _set_state(5, 0, 10.0))
    rc, _, err = run_cli(_import_argv(src, rig, tmp_path / "out2"), capsys)
    assert_one_line_error(rc, err, path, "panda_joint1", "outside the joint limits")


def test_lerobot_rig_urdf_without_the_arm_joints_is_refused_naming_the_rig(tmp_path, capsys):
    rig = _rig_with_urdf(tmp_path, {"panda_joint7": "fr3_joint7"})
    src = make_lerobot_images(tmp_path / "ds", state_names=JOINTS + ["gripper"], state_at=lambda g: [*joints_at(g), 0])
    rc, _, err = run_cli(_import_argv(src, rig, tmp_path / "out"), capsys)
    assert_one_line_error(rc, err, rig, "no joint panda_joint7")
    assert not (tmp_path / "out").exists()


def test_lerobot_state_rows_shorter_than_declared_are_refused(tmp_path, rig_path, capsys):
    src = make_lerobot_images(tmp_path / "ds", state_names=JOINTS + ["gripper"], state_at=lambda g: [*joints_at(g), 0])
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = src / "data" / "chunk-000" / "file-000.parquet"
    table = pq.read_table(path)
    short = table.to_pydict()["observation.state"]
    short[3] = short[3][:5]
    pq.write_table(table.set_column(table.schema.get_field_index("observation.state"), "observation.state",
                                    pa.array(short, pa.list_(pa.float32()))), path)
    rc, _, err = run_cli(_import_argv(src, rig_path, tmp_path / "out"), capsys)
    assert_one_line_error(rc, err, path, "episode 0, frame 3, column observation.state", "5 values", "declares 8")


def test_lerobot_episode_listed_twice_in_meta_episodes_is_refused(tmp_path, rig_path, capsys):
    import pyarrow.parquet as pq

    src = make_lerobot_images(tmp_path / "ds", state_names=JOINTS + ["gripper"], state_at=lambda g: [*joints_at(g), 0])
    path = src / "meta" / "episodes" / "chunk-000" / "file-000.parquet"
    eps = pq.read_table(path).to_pydict()
    write_parquet(path, {k: v + v[:1] for k, v in eps.items()})              # episode 0 again
    rc, _, err = run_cli(_import_argv(src, rig_path, tmp_path / "out"), capsys)
    assert_one_line_error(rc, err, str(src / "meta" / "episodes"), "episode 0 listed twice")
    assert not (tmp_path / "out").exists()


def test_lerobot_frame_of_another_size_than_the_rig_camera_is_refused(tmp_path, rig_path, capsys):
    src = make_lerobot_images(tmp_path / "ds", state_names=JOINTS + ["gripper"], state_at=lambda g: [*joints_at(g), 0])
    small = {"bytes": png(np.zeros((24, 32, 3), np.uint8)), "path": "frame_000003.png"}
    path = rewrite_data(src, lambda c: c[WRIST].__setitem__(3, small))
    rc, _, err = run_cli(_import_argv(src, rig_path, tmp_path / "out"), capsys)
    assert_one_line_error(rc, err, path, "frame 3 of view 'wrist' is 32x24", f"rig camera 'wrist' is {W}x{H}")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("change, want", [
    ({"features": [1, 2]}, ["key 'features'", "must be a mapping"]),
    ({"features": {FRONT: ["video"]}}, ["key 'features'", "must be a mapping"]),
    ({"fps": None}, ["key 'fps'", "None"]), ({"fps": "ten"}, ["key 'fps'", "'ten'"]), ({"fps": 0}, ["key 'fps'"]),
    ({"data_path": None}, ["key 'data_path'", "{chunk_index}, {file_index}"]),
    ({"data_path": "data/{chunk}.parquet"}, ["key 'data_path'", "'data/{chunk}.parquet'"]),
], ids=["features list", "feature list", "no fps", "fps text", "fps 0", "no data_path", "data_path fields"])
def test_lerobot_bad_info_json_is_one_line(tmp_path, rig_path, capsys, change, want):
    src = make_lerobot_images(tmp_path / "ds", state_names=JOINTS + ["gripper"], state_at=lambda g: [*joints_at(g), 0])
    info_path = src / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    info.update(change)
    info_path.write_text(json.dumps({k: v for k, v in info.items() if v is not None}))
    rc, _, err = run_cli(_import_argv(src, rig_path, tmp_path / "out"), capsys)
    assert_one_line_error(rc, err, info_path, *want)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("file, column", [("data/chunk-000/file-000.parquet", "timestamp"),
                                          ("data/chunk-000/file-000.parquet", "frame_index"),
                                          ("data/chunk-000/file-000.parquet", "observation.state"),
                                          ("data/chunk-000/file-000.parquet", WRIST),
                                          ("meta/episodes/chunk-000/file-000.parquet", "data/chunk_index")])
def test_lerobot_missing_column_is_one_line(tmp_path, rig_path, capsys, file, column):
    import pyarrow.parquet as pq

    src = make_lerobot_images(tmp_path / "ds", state_names=JOINTS + ["gripper"], state_at=lambda g: [*joints_at(g), 0])
    pq.write_table(pq.read_table(src / file).drop([column]), src / file)
    rc, _, err = run_cli(_import_argv(src, rig_path, tmp_path / "out"), capsys)
    where = src / file if file.startswith("data") else src / "meta" / "episodes"
    assert_one_line_error(rc, err, where, f"has no column {column} (columns: ")
    assert not (tmp_path / "out").exists()


# ---- units a state's numbers belie are asked for, never guessed -----------------------------------

def _mm_pose_state(g: int) -> list[float]:
    """``tcp_pose_state`` with the position in mm (as many robot SDKs log it)."""
    s = tcp_pose_state(g)
    return [*(np.array(s[:3]) * 1e3), *s[3:]]


def _euler_state(*, degrees: bool, scale: float = 1.0):
    """x, y, z (times ``scale``), fixed-axis xyz angles of T_world_panda_hand_tcp, then the gripper."""
    from scipy.spatial.transform import Rotation

    from rigtools.robot import load_robot

    def state_at(g: int) -> list[float]:
        T = load_robot().fk(joints_at(g), "panda_hand_tcp")
        return [*(T[:3, 3] * scale), *Rotation.from_matrix(T[:3, :3]).as_euler("xyz", degrees=degrees), 0.0]
    return state_at


EULER_STATE = ["x", "y", "z", "a", "b", "c", "gripper"]
EULER_FLAGS = ("--state-format", "xyzeuler", "--state-link", "panda_hand_tcp", "--state-columns", "x,y,z,a,b,c")


def _check_tcp_poses(out: Path, rig_path: Path) -> None:
    """The wrist poses of every episode are those of the joints through FK (float32 states: ~1e-7)."""
    rig = load_rig(rig_path)
    for e, n in enumerate(IMG_LENGTHS):
        q = np.stack([joints_at(sum(IMG_LENGTHS[:e]) + k) for k in range(n)])
        np.testing.assert_allclose(read_episode(out / f"episode-{e:06d}").cameras["wrist"].T_world_cam,
                                   rig.T_world_cam("wrist", q), atol=2e-6)


def test_lerobot_pose_state_in_mm_is_asked_for_units(tmp_path, rig_path, capsys):
    """x, y, z in mm read as metres put the wrist camera 575 m from the base: refused naming
    --units mm; given, the same poses as in metres."""
    src = make_lerobot_images(tmp_path / "ds", state_names=POSE_STATE, state_at=_mm_pose_state)
    path = src / "data" / "chunk-000" / "file-000.parquet"
    flags = ("--state-format", "xyzq", "--state-link", "panda_hand_tcp")
    rc, _, err = run_cli(_import_argv(src, rig_path, tmp_path / "out", *flags), capsys)
    d_m = np.linalg.norm(np.float32(_mm_pose_state(0)[:3]).astype(np.float64))
    line = assert_one_line_error(rc, err, path)
    assert line.endswith(f"{path}: episode 0, frame 0, column observation.state: panda_hand_tcp is {d_m:.1f} m from "
                         "the world origin, more than 50 m: are the positions in mm? give --units mm,deg (poses in a "
                         "world frame that far from the robot are not supported: give them in the robot base "
                         "frame)"), line
    assert not (tmp_path / "out").exists()
    rc, _, err = run_cli(_import_argv(src, rig_path, tmp_path / "out", *flags, "--units", "mm,deg"), capsys)
    assert rc == 0, err
    _check_tcp_poses(tmp_path / "out", rig_path)


def test_lerobot_xyzeuler_state_needs_units(tmp_path, rig_path, capsys):
    """Euler angles have no default unit (radians read as degrees were up to 177 deg off): refused
    before any work without --units; in radians or degrees, given, the FK poses; positions in mm
    read as metres refused as for xyzq."""
    src = make_lerobot_images(tmp_path / "rad", state_names=EULER_STATE, state_at=_euler_state(degrees=False))
    rc, _, err = run_cli(_import_argv(src, rig_path, tmp_path / "out", *EULER_FLAGS), capsys)
    line = assert_one_line_error(rc, err)
    assert line.endswith("--state-format xyzeuler needs --units m,deg or m,rad (mm,... for positions in mm): the "
                         "angles' unit cannot be told from the numbers"), line
    assert not (tmp_path / "out").exists()
    rc, _, err = run_cli(_import_argv(src, rig_path, tmp_path / "out", *EULER_FLAGS, "--units", "m,rad"), capsys)
    assert rc == 0, err
    _check_tcp_poses(tmp_path / "out", rig_path)
    src = make_lerobot_images(tmp_path / "deg", state_names=EULER_STATE, state_at=_euler_state(degrees=True))
    rc, _, err = run_cli(_import_argv(src, rig_path, tmp_path / "out2", *EULER_FLAGS, "--units", "m,deg"), capsys)
    assert rc == 0, err
    _check_tcp_poses(tmp_path / "out2", rig_path)
    rc, _, err = run_cli(_import_argv(src, rig_path, tmp_path / "out3", *EULER_FLAGS, "--units", "m,rad"), capsys)
    assert_one_line_error(rc, err, "episode 0, frame 0, column observation.state", "more than a turn",
                          "are the angles in degrees? give --units m,deg")
    src = make_lerobot_images(tmp_path / "mm", state_names=EULER_STATE,
                              state_at=_euler_state(degrees=True, scale=1e3))
    rc, _, err = run_cli(_import_argv(src, rig_path, tmp_path / "out3", *EULER_FLAGS, "--units", "m,deg"), capsys)
    assert_one_line_error(rc, err, "episode 0, frame 0, column observation.state: panda_hand_tcp is",
                          "are the positions in mm? give --units mm,deg")
    assert not (tmp_path / "out3").exists()


# ---- import-folder: a view folder no rig camera names, or views that differ, are asked about ----------

def _folder_argv(src, rig_path, out, *extra):
    return ["data", "import-folder", "--folder", src, "--rig", rig_path, "--task", "pick", *extra, "--out", out]


def test_import_folder_view_folder_named_like_no_rig_camera_is_refused(tmp_path, rig_path, capsys):
    """``Wrist`` beside the rig camera ``wrist`` was skipped in silence: refused naming the folder, the
    rig's cameras and the --cameras value that reads it; with it, the wrist view is imported."""
    src = make_folder(tmp_path / "rec")
    (src / "ep0" / "wrist").rename(src / "ep0" / "Wrist")
    rc, _, err = run_cli(_folder_argv(src, rig_path, tmp_path / "out"), capsys)
    line = assert_one_line_error(rc, err)
    assert line.endswith(f"{src / 'ep0' / 'Wrist'}: holds images but no rig camera is named 'Wrist' (rig cameras: "
                         "front, wrist; 'wrist' differs only in case): give --cameras front,Wrist=wrist to read it as "
                         "camera 'wrist'"), line
    assert not (tmp_path / "out").exists()
    rc, _, err = run_cli(_folder_argv(src, rig_path, tmp_path / "out", "--cameras", "front,Wrist=wrist"), capsys)
    assert rc == 0, err
    ep = read_episode(tmp_path / "out" / "ep0")
    assert ep.views == ["front", "wrist"]
    assert ep.frames("wrist")[:, 0, 0].tolist() == [[wrist_level(k), k, 255 - k] for k in range(5)]
    q = np.stack([np.round(joints_at(k), 6) for k in range(5)])
    np.testing.assert_allclose(ep.cameras["wrist"].T_world_cam, load_rig(rig_path).T_world_cam("wrist", q), atol=1e-12)
    manifest = json.loads((tmp_path / "out" / "dataset.json").read_text())
    assert manifest["settings"]["cameras"] == {"front": "front", "Wrist": "wrist"}


def test_import_folder_other_image_folders_are_refused_unless_cameras_are_given(tmp_path, rig_path, capsys):
    src = make_folder(tmp_path / "rec")
    (src / "ep0" / "depth").mkdir()
    assert cv2.imwrite(str(src / "ep0" / "depth" / "000000.png"), np.zeros((H, W), np.uint8))
    (src / "ep0" / "notes").mkdir()                            # no images: not a view, never asked about
    (src / "ep0" / "notes" / "a.txt").write_text("x")
    rc, _, err = run_cli(_folder_argv(src, rig_path, tmp_path / "out"), capsys)
    assert_one_line_error(rc, err, str(src / "ep0" / "depth"), "no rig camera is named 'depth'",
                          "(rig cameras: front, wrist)", "--cameras front,wrist to import only those")
    rc, _, err = run_cli(_folder_argv(src, rig_path, tmp_path / "out", "--cameras", "front,wrist"), capsys)
    assert rc == 0, err
    assert read_episode(tmp_path / "out" / "ep0").views == ["front", "wrist"]


def test_import_folder_episodes_with_different_views_are_refused(tmp_path, rig_path, capsys):
    """An episode without its wrist folder would give a dataset whose episodes have different views:
    refused naming it and the --cameras that imports the views all share; given, every episode has
    those; --cameras naming a folder an episode lacks is refused."""
    import shutil

    src = make_folder(tmp_path / "rec")
    shutil.copytree(src / "ep0", src / "ep1")
    shutil.rmtree(src / "ep1" / "wrist")
    rc, _, err = run_cli(_folder_argv(src, rig_path, tmp_path / "out"), capsys)
    line = assert_one_line_error(rc, err)
    assert line.endswith(f"{src / 'ep1'}: has views front, episode ep0 has front, wrist: give --cameras front to "
                         "import the views every episode has"), line
    rc, _, err = run_cli(_folder_argv(src, rig_path, tmp_path / "out", "--cameras", "wrist"), capsys)
    assert_one_line_error(rc, err, str(src / "ep1"), "no folder 'wrist' for camera 'wrist'")
    rc, _, err = run_cli(_folder_argv(src, rig_path, tmp_path / "out", "--cameras", "front,front=wrist"), capsys)
    assert_one_line_error(rc, err, "--cameras", "folder 'front' is given twice")
    assert not (tmp_path / "out").exists()
    rc, _, err = run_cli(_folder_argv(src, rig_path, tmp_path / "out", "--cameras", "front"), capsys)
    assert rc == 0, err
    assert [read_episode(tmp_path / "out" / e).views for e in ("ep0", "ep1")] == [["front"], ["front"]]


def test_import_folder_joints_in_unix_milliseconds_are_refused(tmp_path, rig_path, capsys):
    """joints.csv had no unit check: ``t`` in Unix ms was read as seconds; now refused as the other
    joint-log readers refuse nanoseconds, naming the unit."""
    src = make_folder(tmp_path / "rec")
    log = src / "ep0" / "joints.csv"
    lines = log.read_text().splitlines()
    rows = [f"{1712345678000 + 200 * k}," + r.split(",", 1)[1] for k, r in enumerate(lines[1:])]
    log.write_text("\n".join([lines[0], *rows]) + "\n")
    rc, _, err = run_cli(_folder_argv(src, rig_path, tmp_path / "out"), capsys)
    line = assert_one_line_error(rc, err)
    assert line.endswith(f"{log}: line 2, column t: 1712345678000 is not a time in seconds (at most 1e+11 s; "
                         "milliseconds? divide by 1e3)"), line
    assert not (tmp_path / "out").exists()
