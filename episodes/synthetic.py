"""A small synthetic dataset in the dataset-folder format (no simulator needed)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from rigtools.episode import episode_to_dict

from .batteries import orbit_camera


def synthetic_dataset(root, *, n_train: int = 6, n_val: int = 2, n_test: int = 3, seed: int = 0,
                      unlabeled_train: int = 1, size_px: int = 64, frames: int = 8) -> Path:
    """Write a synthetic dataset to ``root`` (created); returns it.

    Each episode shows a bright bar whose position encodes progress, from two cameras (``cam0``
    of group ``seen-azimuth`` and ``canonical``), ``frames`` frames of ``size_px`` squared. The first
    ``unlabeled_train`` training episodes are unlabeled failures. For tests and benchmarks of the
    trainer, evaluation and sweeps without a simulator; not a stand-in for real data.
    """
    S, T = size_px, frames
    root = Path(root)
    rng = np.random.default_rng(seed)
    cams = {"cam0": orbit_camera("cam0", centre=(0.6, 0, 0.05), azimuth_deg=30, elevation_deg=30, radius_m=1.0,
                                 fov_deg=45, size_px=S),
            "canonical": orbit_camera("canonical", centre=(0.6, 0, 0.05), azimuth_deg=0, elevation_deg=30,
                                      radius_m=1.05, fov_deg=45, size_px=S)}
    groups = {"cam0": "seen-azimuth", "canonical": "canonical"}
    entries = []
    splits = ["train"] * n_train + ["val"] * n_val + ["test"] * n_test
    for i, split in enumerate(splits):
        name = f"ep{i:03d}"
        d = root / name
        labeled = not (split == "train" and i < unlabeled_train)
        speed = rng.uniform(0.8, 1.2)
        progress = np.clip(np.linspace(0, 1, T) * speed, 0, 1)
        for k, view in enumerate(cams):
            (d / view).mkdir(parents=True)
            for t in range(T):
                img = np.full((S, S, 3), 40, np.uint8)
                x = int(4 + progress[t] * (S - 16)) if k == 0 else int(S - 16 - progress[t] * (S - 20))
                img[S // 3 + 4 * k:S // 3 + 12 + 4 * k, x:x + 12] = (230, 60, 60)
                cv2.imwrite(str(d / view / f"{t:06d}.png"), img[..., ::-1])
        rec = episode_to_dict(task="Pick up the red cube.", views=list(cams), timestamps=np.arange(T) * 0.1,
                              cameras={v: (c.camera, c.T_world_cam) for v, c in cams.items()},
                              progress=progress if labeled else None, outcome="success" if labeled else "failure",
                              meta={"groups": groups, "split": split, "execution": name})
        (d / "episode.json").write_text(json.dumps(rec))
        entries.append({"name": name, "kind": rec["outcome"], "outcome": rec["outcome"], "split": split,
                        "execution": name, "labeled": labeled})
    (root / "dataset.json").write_text(json.dumps({"version": 1, "kind": "synthetic", "settings": {},
                                                   "episodes": entries}))
    return root
