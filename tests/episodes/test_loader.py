"""The loader (episodes.loader) on hand-written episode folders.

Every frame is one solid colour that encodes its frame and view, so resizing (INTER_AREA of a
solid image) keeps it exactly and the frame that comes back can be checked to the value.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from episodes.loader import DatasetStore, make_clip, read_manifest
from rigtools.camera import Camera
from rigtools.episode import episode_to_dict
from rigtools.errors import InputError
from rigtools.rays import camera_token_rays
from rigtools.se3 import make_transform, matrix_from_rotvec

S = 64  # model input size: 2 x 2 tokens of 32 px
T = 5
VIEWS = ["front", "wrist", "canonical"]
CAMERAS = {
    "front": Camera(64, 48, "pinhole", np.array([[60.0, 0, 31.5], [0, 60.0, 23.5], [0, 0, 1]])),
    "wrist": Camera(48, 48, "pinhole", np.array([[40.0, 0, 23.5], [0, 40.0, 23.5], [0, 0, 1]])),
    "canonical": Camera(40, 30, "pinhole", np.array([[35.0, 0, 19.5], [0, 35.0, 14.5], [0, 0, 1]])),
}
POSES = {
    "front": make_transform(matrix_from_rotvec(np.array([2.0, 0.3, -0.2])), np.array([1.2, 0.0, 0.6])),
    # a moving camera: one pose per frame
    "wrist": np.stack([make_transform(matrix_from_rotvec(np.array([3.0, 0.1 * k, 0.0])), np.array([0.5, 0.02 * k, 0.4]))
                       for k in range(T)]),
    "canonical": make_transform(matrix_from_rotvec(np.array([-2.0, 0.0, 0.5])), np.array([0.0, 1.0, 0.7])),
}
GROUPS = {"front": "seen-azimuth", "wrist": "wrist", "canonical": "canonical"}


def colour(ep: int, k: int, v: int) -> list[int]:
    """RGB of frame k of view v in episode ep."""
    return [10 + 40 * k, 30 + 60 * v, 50 + 100 * ep]


def write_episode(folder: Path, ep: int, *, progress, outcome: str, split: str) -> None:
    for v, view in enumerate(VIEWS):
        (folder / view).mkdir(parents=True)
        cam = CAMERAS[view]
        for k in range(T):
            img = np.empty((cam.height, cam.width, 3), np.uint8)
            img[:] = colour(ep, k, v)
            assert cv2.imwrite(str(folder / view / f"{k:06d}.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    rec = episode_to_dict(task="pick up the cube", views=VIEWS, timestamps=0.1 * np.arange(T),
                          cameras={v: (CAMERAS[v], POSES[v]) for v in VIEWS}, progress=progress, outcome=outcome,
                          meta={"split": split, "execution": f"exec-{ep}", "groups": GROUPS})
    (folder / "episode.json").write_text(json.dumps(rec))


LABELS = [0.0, 0.25, 0.5, 0.75, 1.0]


def make_dataset(root: Path, *, manifest: bool = True) -> Path:
    write_episode(root / "a", 0, progress=LABELS, outcome="success", split="train")
    write_episode(root / "b", 1, progress=None, outcome="failure", split="test")
    if manifest:
        entries = [{"name": "a", "kind": "success", "outcome": "success", "split": "train", "execution": "exec-0",
                    "labeled": True},
                   {"name": "b", "kind": "failure", "outcome": "failure", "split": "test", "execution": "exec-1",
                    "labeled": False}]
        (root / "dataset.json").write_text(json.dumps({"version": 1, "kind": "sim", "episodes": entries}))
    return root


def tree_hash(root: Path) -> dict[str, tuple[str, int]]:
    return {str(p.relative_to(root)): (hashlib.sha256(p.read_bytes()).hexdigest(), p.stat().st_mtime_ns)
            for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture
def dataset(tmp_path) -> Path:
    return make_dataset(tmp_path / "data")


@pytest.fixture
def store(dataset) -> DatasetStore:
    return DatasetStore(dataset, image_size=S)


# ---- DatasetStore.load -----------------------------------------------------------------------

def test_load_frames(store):
    data = store.load("a")
    assert data.views == VIEWS
    assert data.frames.shape == (T, 3, S, S, 3) and data.frames.dtype == np.uint8
    for k in range(T):
        for v in range(3):
            assert np.all(data.frames[k, v] == colour(0, k, v)), (k, v)
    assert data.groups == GROUPS
    assert data.task == "pick up the cube" and data.outcome == "success"
    np.testing.assert_allclose(data.timestamps, 0.1 * np.arange(T))


def test_load_rays_are_the_token_rays_of_the_stored_cameras(store):
    data = store.load("a")
    assert data.rays.shape == (T, 3, 4, 6) and data.rays.dtype == np.float32
    for v, view in enumerate(VIEWS):
        Ts = np.broadcast_to(POSES[view], (T, 4, 4))
        expected = camera_token_rays(CAMERAS[view], Ts, image_size=(S, S)).numpy()
        np.testing.assert_allclose(data.rays[:, v], expected, atol=1e-6)
    # the moving camera has rays of its own per frame, the fixed ones the same at every frame
    assert not np.allclose(data.rays[0, 1], data.rays[-1, 1])
    assert np.array_equal(data.rays[0, 0], data.rays[-1, 0])


def test_load_labels(store):
    a, b = store.load("a"), store.load("b")
    assert a.progress.dtype == np.float32 and a.progress.tolist() == LABELS and a.labeled
    assert b.progress.shape == (T,) and np.all(np.isnan(b.progress)) and not b.labeled
    assert [e.name for e in store.split("train")] == ["a"] and [e.name for e in store.split("test")] == ["b"]


def test_memory_cache_is_bounded(dataset):
    store = DatasetStore(dataset, image_size=S, cache_items=1)
    a = store.load("a")
    assert store.load("a") is a
    store.load("b")
    assert store.load("a") is not a  # evicted, decoded again
    assert np.array_equal(store.load("a").frames, a.frames)


# ---- clips -----------------------------------------------------------------------------------

def test_make_clip_reverses_frames_and_labels_together(store):
    data = store.load("a")
    order = np.arange(T)[::-1]
    clip = make_clip(data, views=["wrist", "front"], order=order)
    assert clip.views == ("wrist", "front") and clip.groups == ("wrist", "seen-azimuth")
    assert clip.frames.shape == (T, 2, 3, S, S) and clip.frames.dtype == np.float32
    for i, k in enumerate(order):
        for j, v in enumerate([1, 0]):
            np.testing.assert_allclose(clip.frames[i, j, :, 0, 0], np.array(colour(0, k, v)) / 255.0, atol=1e-7)
            assert np.array_equal(clip.rays[i, j], data.rays[k, v])
    assert clip.progress.tolist() == LABELS[::-1]
    assert clip.order.tolist() == order.tolist() and clip.labeled
    # the clip holds copies: changing it leaves the cached episode alone
    clip.progress[0] = 0.5
    assert store.load("a").progress[-1] == 1.0


def test_make_clip_default_order_and_missing_view(store):
    data = store.load("a")
    clip = make_clip(data, views=["front"])
    assert clip.order.tolist() == list(range(T)) and clip.progress.tolist() == LABELS
    with pytest.raises(InputError, match="side"):
        make_clip(data, views=["side"])


def test_iter_clips_single_and_paired(store):
    from episodes.loader import iter_clips

    single = list(iter_clips(store, split="train"))
    assert [(c.name, c.views) for c in single] == [("a", ("front",)), ("a", ("wrist",)), ("a", ("canonical",))]
    paired = list(iter_clips(store, split="train", pair_with="canonical"))
    assert [(c.name, c.views) for c in paired] == [("a", ("front", "canonical")), ("a", ("wrist", "canonical"))]
    for c in paired:
        assert c.frames.shape == (T, 2, 3, S, S) and c.rays.shape == (T, 2, 4, 6)
        assert c.groups[1] == "canonical"
        np.testing.assert_allclose(c.frames[:, 1, :, 0, 0], np.array([colour(0, k, 2) for k in range(T)]) / 255.0,
                                   atol=1e-7)
    test = list(iter_clips(store, split="test", views=["front", "side"], pair_with="canonical"))
    assert [(c.name, c.views, c.labeled) for c in test] == [("b", ("front", "canonical"), False)]


# ---- disk cache ------------------------------------------------------------------------------

def test_disk_cache_round_trips_and_stays_outside_the_dataset(dataset, tmp_path):
    before = tree_hash(dataset)
    cache = tmp_path / "cache"
    first = DatasetStore(dataset, image_size=S, cache_dir=cache).load("a")
    assert tree_hash(dataset) == before  # nothing written inside the dataset
    files = list(cache.iterdir())
    assert len(files) == 1 and files[0].suffix == ".npz" and files[0].name.startswith("a-")
    # the frames are not decoded again: remove them from the dataset and load in a fresh store
    for p in (dataset / "a" / "front").iterdir():
        p.unlink()
    again = DatasetStore(dataset, image_size=S, cache_dir=cache).load("a")
    for key in ("frames", "rays", "progress"):
        a, b = getattr(first, key), getattr(again, key)
        assert a.dtype == b.dtype and np.array_equal(a, b), key
    assert again.views == first.views and again.groups == first.groups and again.labeled
    # another image size is another cache entry
    DatasetStore(dataset, image_size=32, cache_dir=cache).load("b")
    assert len(list(cache.iterdir())) == 2


def test_disk_cache_is_keyed_on_the_episode_file(dataset, tmp_path):
    cache = tmp_path / "cache"
    DatasetStore(dataset, image_size=S, cache_dir=cache).load("a")
    for p in (dataset / "a" / "front").iterdir():
        p.unlink()
    st = (dataset / "a" / "episode.json").stat()
    os.utime(dataset / "a" / "episode.json", ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))  # edited episode
    with pytest.raises(InputError, match="front"):  # decoded again, and its frames are gone
        DatasetStore(dataset, image_size=S, cache_dir=cache).load("a")


# ---- manifests -------------------------------------------------------------------------------

def test_read_manifest_from_dataset_json(dataset):
    entries = read_manifest(dataset)
    assert [(e.name, e.split, e.outcome, e.labeled, e.execution) for e in entries] == [
        ("a", "train", "success", True, "exec-0"), ("b", "test", "failure", False, "exec-1")]
    assert entries[0].path == dataset / "a"


def test_read_manifest_without_dataset_json(tmp_path):
    root = make_dataset(tmp_path / "data", manifest=False)
    (root / "notes").mkdir()  # a folder without episode.json is not an episode
    entries = read_manifest(root)
    assert [(e.name, e.split, e.outcome, e.labeled, e.execution) for e in entries] == [
        ("a", "train", "success", True, "exec-0"), ("b", "test", "failure", False, "exec-1")]


def test_manifest_listing_a_missing_episode(dataset):
    d = json.loads((dataset / "dataset.json").read_text())
    d["episodes"].append({"name": "c", "split": "val"})
    (dataset / "dataset.json").write_text(json.dumps(d))
    with pytest.raises(InputError, match="'c'") as exc:
        DatasetStore(dataset, image_size=S)
    assert "dataset.json" in str(exc.value)


def test_manifest_listing_an_episode_twice(dataset):
    d = json.loads((dataset / "dataset.json").read_text())
    d["episodes"].append(dict(d["episodes"][0]))
    (dataset / "dataset.json").write_text(json.dumps(d))
    with pytest.raises(InputError, match="episode a listed twice") as exc:
        read_manifest(dataset)
    assert "dataset.json" in str(exc.value)


@pytest.mark.parametrize("text, match", [("{", "invalid JSON"), ('{"episodes": {}}', "no episode list"),
                                         ('{"episodes": []}', "no episodes"),
                                         ('{"episodes": [{"split": "train"}]}', "entry 0 must be a mapping with a name"),
                                         ('{"episodes": ["a"]}', "entry 0 must be a mapping with a name .*, got 'a'")])
def test_bad_manifests(dataset, text, match):
    (dataset / "dataset.json").write_text(text)
    with pytest.raises(InputError, match=match) as exc:
        read_manifest(dataset)
    assert "dataset.json" in str(exc.value)


def test_not_a_dataset(tmp_path):
    with pytest.raises(InputError, match="not a dataset folder"):
        read_manifest(tmp_path / "missing")
    with pytest.raises(InputError, match="neither dataset.json nor episode folders"):
        read_manifest(tmp_path)
