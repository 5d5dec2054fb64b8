"""LeRobot v3 datasets built in LeRobot's exact on-disk format, for the tests of every package that
reads them (``from lerobotfiles import ...``): ``meta/info.json``, ``meta/episodes`` and
``meta/tasks.parquet``, data files with per-frame ``task_index``, state and action, cameras as image
features (PNG bytes embedded in the data file, as ``LeRobotDataset.create(use_videos=False)`` writes).
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

W, H, FPS = 64, 48, 10
LENGTHS = (10, 12)
FRONT, WRIST = "observation.images.front", "observation.images.wrist"
CAMERA_MAP = f"{FRONT}=front,{WRIST}=wrist"
JOINTS = [f"panda_joint{i}" for i in range(1, 8)]
HOME = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])

RIG_YAML = f"""\
version: 1
robot: {{urdf: 'builtin:franka_panda'}}
cameras:
  front:
    width: {W}
    height: {H}
    model: pinhole
    K: [[60.0, 0.0, 31.5], [0.0, 60.0, 23.5], [0.0, 0.0, 1.0]]
    T_world_cam:
    - [0.0, 0.5547001962252291, -0.8320502943378437, 1.2]
    - [1.0, 0.0, 0.0, 0.0]
    - [0.0, -0.8320502943378437, -0.5547001962252291, 0.6]
    - [0.0, 0.0, 0.0, 1.0]
  wrist:
    width: {W}
    height: {H}
    model: pinhole
    K: [[50.0, 0.0, 31.5], [0.0, 50.0, 23.5], [0.0, 0.0, 1.0]]
    mount: panda_link8
    T_link_cam:
    - [0.0, -1.0, 0.0, 0.05]
    - [1.0, 0.0, 0.0, 0.0]
    - [0.0, 0.0, 1.0, 0.04]
    - [0.0, 0.0, 0.0, 1.0]
"""


def front_level(k: int) -> int:
    """Gray level of the front video's k-th frame (counted over the concatenated episodes)."""
    return 10 + 10 * k


def wrist_level(k: int) -> int:
    return 230 - 10 * k


def joints_at(k: int) -> np.ndarray:
    return HOME + 0.02 * k * np.array([1.0, 0.5, -1.0, 0.3, 1.0, -0.5, 1.0])


def write_video(path: Path, levels) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), FPS, (W, H))
    assert writer.isOpened()
    for g in levels:
        writer.write(np.full((H, W, 3), g, np.uint8))
    writer.release()


def write_parquet(path: Path, columns: dict) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.table(columns), path)


def write_info(root: Path, *, version: str = "v3.0") -> Path:
    """``meta/info.json`` alone: enough for the checks made before any parquet is read."""
    info = {
        "codebase_version": version, "robot_type": "franka", "fps": FPS, "total_episodes": len(LENGTHS),
        "total_frames": sum(LENGTHS), "chunks_size": 1000,
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4",
        "features": {
            "observation.state": {"dtype": "float32", "shape": [7], "names": JOINTS},
            FRONT: {"dtype": "video", "shape": [H, W, 3], "names": ["height", "width", "channels"]},
            WRIST: {"dtype": "video", "shape": [H, W, 3], "names": ["height", "width", "channels"]},
            "timestamp": {"dtype": "float32", "shape": [1], "names": None},
            "frame_index": {"dtype": "int64", "shape": [1], "names": None},
            "episode_index": {"dtype": "int64", "shape": [1], "names": None},
            "index": {"dtype": "int64", "shape": [1], "names": None},
        },
    }
    (root / "meta").mkdir(parents=True)
    (root / "meta" / "info.json").write_text(json.dumps(info, indent=1))
    return root


# ---- the four import fixes (issue 24), on v3 datasets laid out as LeRobot writes them --------------
# One episode of 10 frames (plus a second of 4 with one task), cameras as image features
# (``use_videos=False``: each frame a PNG embedded in the data file as {"bytes", "path"}), a state
# with a gripper entry and an ``action`` feature.
TASKS = ("pick the cube", "place the cube")
TASK_OF_FRAME = [0] * 5 + [1] * 5 + [1] * 4                        # episode 0: pick then place; episode 1: place
IMG_LENGTHS = (10, 4)
POSE_STATE = ["x", "y", "z", "qx", "qy", "qz", "qw", "gripper"]


def image_at(k: int, view: str) -> np.ndarray:
    """A frame no two of which are alike (RGB gradients keyed by frame and view: PNG keeps it exactly)."""
    rng = np.random.default_rng([k, len(view)])
    return rng.integers(0, 256, (H, W, 3), dtype=np.uint8)


def png(img: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    assert ok
    return buf.tobytes()


def tcp_pose_state(k: int) -> list[float]:
    """x, y, z, qx, qy, qz, qw of T_world_panda_hand_tcp at joints_at(k) (as libfranka's O_T_EE), then the gripper."""
    from rigtools.robot import load_robot
    from rigtools.se3 import qxyzw_from_matrix

    T = load_robot().fk(joints_at(k), "panda_hand_tcp")
    return [*T[:3, 3], *qxyzw_from_matrix(T[:3, :3]), 0.04 - 0.001 * k]


def make_lerobot_images(root: Path, *, state_names, state_at, names_listed: bool = True) -> Path:
    """A v3 dataset as ``LeRobotDataset.create(use_videos=False)`` + ``add_frame`` / ``save_episode``
    lay it out: per-frame ``task_index`` (episode 0 holds two tasks, listed out of frame order in
    meta/episodes as the writer's set gives them), images in the data file, float32 state and action.
    ``names_listed=False`` writes the state's ``names`` as null (a feature declared by shape only)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    total = sum(IMG_LENGTHS)
    info = json.loads(write_info(root).joinpath("meta", "info.json").read_text())
    width = len(state_names)
    listed = state_names if names_listed else None
    info.update(total_episodes=len(IMG_LENGTHS), total_frames=total, total_tasks=len(TASKS), video_path=None)
    info["features"].update({
        "observation.state": {"dtype": "float32", "shape": [width], "names": listed},
        "action": {"dtype": "float32", "shape": [width], "names": listed},
        FRONT: {"dtype": "image", "shape": [H, W, 3], "names": ["height", "width", "channels"]},
        WRIST: {"dtype": "image", "shape": [H, W, 3], "names": ["height", "width", "channels"]},
        "task_index": {"dtype": "int64", "shape": [1], "names": None}})
    (root / "meta" / "info.json").write_text(json.dumps(info, indent=1))
    starts = [0, IMG_LENGTHS[0]]
    write_parquet(root / "meta" / "episodes" / "chunk-000" / "file-000.parquet", {
        "episode_index": [0, 1], "tasks": [[TASKS[1], TASKS[0]], [TASKS[1]]], "length": list(IMG_LENGTHS),
        "data/chunk_index": [0, 0], "data/file_index": [0, 0], "dataset_from_index": starts,
        "dataset_to_index": [s + n for s, n in zip(starts, IMG_LENGTHS)]})
    write_parquet(root / "meta" / "tasks.parquet", {"task_index": [0, 1], "task": list(TASKS)})
    frame_idx = [k for n in IMG_LENGTHS for k in range(n)]
    image_type = pa.struct([("bytes", pa.binary()), ("path", pa.string())])
    columns = {
        "episode_index": pa.array([e for e, n in enumerate(IMG_LENGTHS) for _ in range(n)], pa.int64()),
        "frame_index": pa.array(frame_idx, pa.int64()),
        "timestamp": pa.array([k / FPS for k in frame_idx], pa.float32()),
        "index": pa.array(range(total), pa.int64()), "task_index": pa.array(TASK_OF_FRAME, pa.int64()),
        "observation.state": pa.array([np.float32(state_at(g)).tolist() for g in range(total)],
                                      pa.list_(pa.float32(), width)),
        "action": pa.array([np.float32(state_at(g + 1)).tolist() for g in range(total)],
                           pa.list_(pa.float32(), width)),
    }
    for key, view in ((FRONT, "front"), (WRIST, "wrist")):
        columns[key] = pa.array([{"bytes": png(image_at(g, view)), "path": f"frame_{g:06d}.png"} for g in range(total)],
                                image_type)
    path = root / "data" / "chunk-000" / "file-000.parquet"
    path.parent.mkdir(parents=True)
    pq.write_table(pa.table(columns), path)
    return root




def rewrite_data(src: Path, change) -> Path:
    """Apply ``change(columns)`` to the columns (a dict of lists) of ``make_lerobot_images``' data
    file, keeping its schema; returns the file."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = src / "data" / "chunk-000" / "file-000.parquet"
    table = pq.read_table(path)
    columns = table.to_pydict()
    change(columns)
    pq.write_table(pa.table(columns, schema=table.schema), path)
    return path
