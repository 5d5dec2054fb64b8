import json

import cv2
import numpy as np

from rigtools.cli import main
from rigtools.episode import episode_to_dict, read_episode
from rigtools.rig import load_rig


def make_episode(folder, T=4):
    rig = load_rig("examples/franka_rig.yaml")
    fixed = rig.cameras["fixed"]
    small = fixed.camera.resized(320, 240)
    cams = {"front": (small, fixed.T_world_cam),
            "side": (small, np.stack([fixed.T_world_cam] * T))}
    folder.mkdir()
    rng = np.random.default_rng(0)
    for v in cams:
        (folder / v).mkdir()
        for t in range(T):
            cv2.imwrite(str(folder / v / f"{t:06d}.png"), rng.integers(0, 255, (240, 320, 3), dtype=np.uint8))
    d = episode_to_dict(task="pick the cube", views=list(cams), timestamps=np.arange(T) * 0.1, cameras=cams,
                        progress=np.linspace(0, 1, T), outcome="success")
    (folder / "episode.json").write_text(json.dumps(d))
    return folder


def test_predict_cli_writes_causal_progress(tmp_path, capsys):
    ep = make_episode(tmp_path / "ep")
    assert read_episode(ep).T == 4
    assert main(["model", "init", "--backbone", "tiny", "--geometry", "patch+qk", "--attention",
                 "block+self-readout", "--out", str(tmp_path / "ck")]) == 0
    capsys.readouterr()
    assert main(["predict", "--checkpoint", str(tmp_path / "ck"), "--episode", str(ep), "--out",
                 str(tmp_path / "pred.json")]) == 0
    pred = json.loads((tmp_path / "pred.json").read_text())
    assert pred["views"] == ["front", "side"] and len(pred["progress"]) == 4
    assert set(pred["per_view"]) == {"front", "side"}
    assert all(0.05 <= p <= 0.95 for p in pred["progress"])
    assert main(["predict", "--checkpoint", str(tmp_path / "ck"), "--episode", str(ep), "--views", "front,top",
                 "--out", str(tmp_path / "p2.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "top" in err[0] and not (tmp_path / "p2.json").exists()
