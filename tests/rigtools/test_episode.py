"""Episode folders (rigtools.episode): frame order and the checks of episode.json."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from rigtools.camera import Camera
from rigtools.episode import episode_to_dict, frame_files, read_episode
from rigtools.errors import InputError

W, H, T = 8, 6, 3
CAM = Camera(W, H, "pinhole", np.array([[6.0, 0, 3.5], [0, 6.0, 2.5], [0, 0, 1]]))


def touch(folder: Path, names) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for n in names:
        (folder / n).write_bytes(b"")
    return folder


def write_episode(root: Path, *, names=lambda k: f"{k:06d}.png", **change) -> Path:
    """An episode of T frames of one view ``cam0``, frame k a solid level 10 k; ``change`` replaces episode.json keys."""
    (root / "cam0").mkdir(parents=True)
    for k in range(T):
        assert cv2.imwrite(str(root / "cam0" / names(k)), np.full((H, W, 3), 10 * k, np.uint8))
    rec = episode_to_dict(task="pick", views=["cam0"], timestamps=0.1 * np.arange(T), cameras={"cam0": (CAM, np.eye(4))},
                          progress=np.linspace(0, 1, T), outcome="success")
    rec.update(change)
    (root / "episode.json").write_text(json.dumps(rec))
    return root


# ---- frame order ---------------------------------------------------------------------------

@pytest.mark.parametrize("names, order", [
    ([f"{k}.png" for k in range(12)], list(range(12))),                          # not zero-padded
    ([f"{k:06d}.png" for k in range(12)], list(range(12))),                      # the project's own names
    (["9.5.png", "9.75.png", "10.png", "10.25.png"], [0, 1, 2, 3]),                # times in seconds
    (["1700000000.1234567.png", "1700000000.1234568.png"], [0, 1]),                # Unix times, exact
    (["frame_000.png", "frame_001.png", "frame_002.jpg"], [0, 1, 2]),              # text order is the number order
])
def test_frame_files_in_frame_order(tmp_path, names, order):
    folder = touch(tmp_path / "v", reversed(names))
    assert [p.name for p in frame_files(folder)] == [names[k] for k in order]


def test_one_number_between_the_same_text_orders_by_value_and_hidden_files_are_skipped(tmp_path):
    names = [f"frame_{k}.png" for k in range(12)] + ["._frame_0.png"]
    assert [p.name for p in frame_files(touch(tmp_path / "a", names))] == [f"frame_{k}.png" for k in range(12)]
    assert [p.name for p in frame_files(touch(tmp_path / "b", ["rgb_12.5.png", "rgb_12.25.png"]))] == \
        ["rgb_12.25.png", "rgb_12.5.png"]


@pytest.mark.parametrize("names, match", [
    (["cam_a10.png", "cam_a2.png", "cam_b1.png"], "cam_a10.png sorts before cam_a2.png as text"),
    (["1.png", "01.png"], "01.png and 1.png have the same number"),
    (["000000.png", "000000.jpg"], "have the same number"),
])
def test_frame_files_refuses_an_ambiguous_order(tmp_path, names, match):
    folder = touch(tmp_path / "v", names)
    with pytest.raises(InputError, match=match) as exc:
        frame_files(folder)
    assert str(folder) in str(exc.value)


def test_episode_frames_read_in_number_order(tmp_path):
    ep = read_episode(write_episode(tmp_path / "ep", names=lambda k: f"{[8, 9, 10][k]}.png"))
    assert ep.frames("cam0")[:, 0, 0, 0].tolist() == [0, 10, 20]


# ---- episode.json checks ---------------------------------------------------------------------

def refused(tmp_path, match, *, names=lambda k: f"{k:06d}.png", **change) -> str:
    """The one-line message of read_episode (and of the frames of view cam0) on an episode with ``change``."""
    root = write_episode(tmp_path / "ep", names=names, **change)
    with pytest.raises(InputError, match=match) as exc:
        read_episode(root).frames("cam0")
    message = str(exc.value)
    assert "\n" not in message
    return message


@pytest.mark.parametrize("progress, match", [
    ([0.0, float("nan"), 1.0], "frame 1 is nan"), ([0.0, 0.5, 1.5], "frame 2 is 1.5"), ([0, 1], "must be 3 numbers"),
    ([0.0, "half", 1.0], "must be numbers"), ([0.0, None, 1.0], "frame 1 is nan"),
])
def test_progress_must_be_numbers_in_0_1(tmp_path, progress, match):
    message = refused(tmp_path, match, progress=progress)
    assert "episode.json" in message and "key 'progress'" in message


def test_unlabelled_episode_has_null_progress(tmp_path):
    assert read_episode(write_episode(tmp_path / "ep", progress=None)).progress is None


@pytest.mark.parametrize("views, match", [(["cam0", "cam0"], "view 'cam0' is listed twice"),
                                          ("cam0", "must be a list of view names"),
                                          ([], "must be a list of view names, at least one")])
def test_views_must_be_a_list_of_distinct_names(tmp_path, views, match):
    assert "key 'views'" in refused(tmp_path, match, views=views)


def test_every_frame_must_be_the_camera_size(tmp_path):
    root = write_episode(tmp_path / "ep")
    assert cv2.imwrite(str(root / "cam0" / "000001.png"), np.zeros((H + 1, W, 3), np.uint8))
    with pytest.raises(InputError, match=f"frame 000001.png of view 'cam0' is {W}x{H + 1}, its camera is {W}x{H}"):
        read_episode(root).frames("cam0")


def _camera(**change):
    c = {"width": W, "height": H, "model": "pinhole", "K": CAM.K.tolist(), "dist": [], "T_world_cam": np.eye(4).tolist()}
    return {"cam0": {**c, **change}}


@pytest.mark.parametrize("change, match", [
    ({"timestamps": [0.0, "0.1", 0.2]}, "key 'timestamps': must be numbers"),
    ({"timestamps": [0.0, 0.2, 0.1]}, "key 'timestamps': must be increasing"),
    ({"cameras": [_camera()["cam0"]]}, "key 'cameras': must be a mapping from view name to camera"),
    ({"cameras": {"cam0": [1, 2]}}, "camera 'cam0': must be a mapping"),
    ({"cameras": _camera(T_world_cam="eye")}, "camera 'cam0', key 'T_world_cam': must be numbers"),
    ({"cameras": _camera(T_world_cam=[[1, 0], [0, 1]])}, "camera 'cam0', key 'T_world_cam': must be one 4x4"),
    ({"cameras": _camera(K=CAM.resized(3 * W, 3 * H).K.tolist())},
     f"camera 'cam0', key 'K': principal point \\(11.5, 8.5\\) lies outside the {W}x{H} image: a K for another "
     f"resolution \\({3 * W}x{3 * H}\\?\\)"),
    ({"cameras": _camera(K=[[0.0, 0, 3.5], [0, 6.0, 2.5], [0, 0, 1]])}, "camera 'cam0', key 'K': focal lengths"),
    ({"cameras": _camera(K="eye")}, "camera 'cam0', key 'K': must be numbers"),
    ({"cameras": {"cam0": {k: v for k, v in _camera()["cam0"].items() if k != "K"}}},
     "camera 'cam0', key 'K': is missing"),
], ids=["text time", "time backwards", "cameras list", "camera list", "pose text", "pose shape", "K for 3x",
        "K focal zero", "K text", "K missing"])
def test_bad_episode_json_is_one_line_naming_the_key(tmp_path, change, match):
    assert "episode.json" in refused(tmp_path, match, **change)


@pytest.mark.parametrize("change, match", [
    ({"task": None}, "key 'task': must be the instruction text, got null"),
    ({"task": 7}, "key 'task': must be the instruction text, got 7"),
    ({"cameras": _camera(width=W + 0.7)}, f"camera 'cam0', key 'width': must be a positive integer, got {W + 0.7}"),
    ({"cameras": _camera(height="6")}, "camera 'cam0', key 'height': must be a positive integer"),
], ids=["task null", "task number", "width fraction", "height text"])
def test_task_is_text_and_sizes_whole_numbers(tmp_path, change, match):
    refused(tmp_path, match, **change)
    assert read_episode(write_episode(tmp_path / "ok", cameras=_camera(width=float(W)))).cameras["cam0"].camera == CAM
