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


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


def test_predict_refuses_a_checkpoint_whose_rebuilt_tiny_backbone_changed(tmp_path, capsys):
    """Exit 2 and one line naming the checkpoint, not a plausible progress from other frozen weights."""
    ep = make_episode(tmp_path / "ep", T=2)
    ck = tmp_path / "ck"
    assert main(["model", "init", "--backbone", "tiny", "--out", str(ck)]) == 0
    capsys.readouterr()
    path = ck / "adapter_config.json"
    data = json.loads(path.read_text())
    data["backbone_fingerprint"]["projections"][0] += 1.0  # weights drawn again
    data["backbone_fingerprint"]["sha256"] = "0" * 64          # as after a torch/transformers upgrade
    path.write_text(json.dumps(data))
    out = tmp_path / "pred.json"
    assert main(["predict", "--checkpoint", str(ck), "--episode", str(ep), "--out", str(out)]) == 2
    line = _one_line(capsys)
    assert f"error: {ck}: the builtin tiny backbone rebuilt from seed 0 no longer matches" in line, line
    assert "predictions would be wrong" in line
    assert not out.exists()


def test_predict_refuses_outputs_inside_its_inputs_twice_given_views_and_a_rig_naming_none(tmp_path, capsys):
    """The output never lands on (or inside) the episode, the checkpoint or the rig; a view given twice and
    a rig whose cameras match no view (it would be ignored) are refused."""
    ep = make_episode(tmp_path / "ep")
    ck = tmp_path / "ck"
    assert main(["model", "init", "--backbone", "tiny", "--out", str(ck)]) == 0
    capsys.readouterr()
    before = {p: p.read_bytes() for p in (*ep.rglob("*.*"), *ck.rglob("*.*"))}
    for out in (ep / "episode.json", ep / "front" / "000000.png", ep / "new.json", ck / "adapter_config.json"):
        assert main(["predict", "--checkpoint", str(ck), "--episode", str(ep), "--out", str(out)]) == 2
        assert "choose another --out" in _one_line(capsys)
    assert {p: p.read_bytes() for p in (*ep.rglob("*.*"), *ck.rglob("*.*"))} == before
    assert main(["predict", "--checkpoint", str(ck), "--episode", str(ep), "--views", "front,front", "--out",
                 str(tmp_path / "p.json")]) == 2
    assert "front given twice" in _one_line(capsys)
    assert main(["predict", "--checkpoint", str(ck), "--episode", str(ep), "--rig", "examples/franka_rig.yaml",
                 "--out", str(tmp_path / "p.json")]) == 2
    assert "the rig has no camera named like the views (front, side" in _one_line(capsys)
    assert not (tmp_path / "p.json").exists()


def test_predict_refuses_joints_that_are_not_finite_instead_of_writing_nan(tmp_path, capsys):
    """One NaN joint makes one NaN ray, and through attention every step's progress NaN (and the JSON
    invalid): refused, naming the step."""
    rig = load_rig("examples/franka_rig.yaml")
    wrist = rig.cameras["wrist"]
    names = rig.joint_names("wrist")
    T = 3
    q = np.tile([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785], (T, 1))
    ep = tmp_path / "ep"
    (ep / "wrist").mkdir(parents=True)
    for t in range(T):
        cv2.imwrite(str(ep / "wrist" / f"{t:06d}.png"), np.full((480, 640, 3), 40 * t, np.uint8))
    cams = {"wrist": (wrist.camera, np.stack([np.eye(4)] * T))}
    d = episode_to_dict(task="pick the cube", views=["wrist"], timestamps=np.arange(T) * 0.1, cameras=cams,
                        progress=np.linspace(0, 1, T), outcome="success",
                        joints={"names": names, "values": q.tolist()})
    (ep / "episode.json").write_text(json.dumps(d))
    ck = tmp_path / "ck"
    assert main(["model", "init", "--backbone", "tiny", "--geometry", "patch+qk", "--out", str(ck)]) == 0
    capsys.readouterr()
    args = ["predict", "--checkpoint", str(ck), "--episode", str(ep), "--rig", "examples/franka_rig.yaml", "--out"]
    assert main(args + [str(tmp_path / "ok.json")]) == 0
    assert all(np.isfinite(json.loads((tmp_path / "ok.json").read_text())["progress"]))
    d["joints"]["values"][2][3] = float("nan")
    (ep / "episode.json").write_text(json.dumps(d))
    capsys.readouterr()
    assert main(args + [str(tmp_path / "nan.json")]) == 2
    assert "joints of view 'wrist' are not finite at step(s) 2" in _one_line(capsys)
    d["joints"]["values"] = d["joints"]["values"][:2]
    (ep / "episode.json").write_text(json.dumps(d))
    assert main(args + [str(tmp_path / "short.json")]) == 2
    assert "expected 3 steps x 7 joints" in _one_line(capsys)
    assert not (tmp_path / "nan.json").exists() and not (tmp_path / "short.json").exists()
