import json

import pytest

from rigtools.cli import main
from rigtools.errors import InputError


def test_model_summary_4b_matches_paper_counts(capsys):
    assert main(["model", "summary", "--backbone", "qwen3-vl-4b", "--geometry", "patch+qk", "--attention",
                 "block+self-readout"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["lora"] == 66_060_288 and out["head"] == 3_293_450
    assert out["qk_layers"] == [27, 31, 35]
    assert out["trainable"] == out["lora"] + out["head"] + out["geometry"]


def test_model_init_then_summary(tmp_path, capsys):
    assert main(["model", "init", "--backbone", "tiny", "--geometry", "patch", "--out", str(tmp_path / "ck")]) == 0
    init = json.loads(capsys.readouterr().out)
    assert main(["model", "summary", "--checkpoint", str(tmp_path / "ck")]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert {k: summary[k] for k in ("lora", "head", "geometry", "trainable")} == \
        {k: init[k] for k in ("lora", "head", "geometry", "trainable")}


def test_bad_model_inputs(tmp_path, capsys):
    assert main(["model", "summary", "--checkpoint", str(tmp_path)]) == 2
    assert "not an adapter checkpoint" in capsys.readouterr().err
    assert main(["model", "init", "--backbone", str(tmp_path / "nope"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--backbone" in err[0]


def test_model_init_reads_a_base_at_its_pretraining_size(tmp_path, capsys):
    """tiny-base was pretrained on 128 x 128 frames (its anyview_base.json): a checkpoint made from it is
    read at 128, not at AdapterConfig's 256 (at 256 every frame becomes 64 tokens the base never saw); a
    builtin architecture keeps 256, and a training config's image_size 0 resolves the same way."""
    from adapter.checkpoint import read_config
    from adapter.model import AdapterConfig
    from experiments.presets import load_config
    from experiments.train import resolve_image_size

    assert main(["model", "init", "--backbone", "tiny-base", "--out", str(tmp_path / "base")]) == 0
    assert main(["model", "init", "--backbone", "tiny", "--out", str(tmp_path / "tiny")]) == 0
    capsys.readouterr()
    assert read_config(tmp_path / "base")["config"]["image_size"] == 128
    assert read_config(tmp_path / "tiny")["config"]["image_size"] == AdapterConfig.image_size == 256
    cfg = load_config("r1")
    assert cfg.image_size == 0
    assert resolve_image_size(cfg, "tiny-base").image_size == 128
    assert resolve_image_size(cfg, "tiny").image_size == 256
    assert resolve_image_size(load_config("r1", image_size=64), "tiny-base").image_size == 64
    # both small backbones are fingerprinted: one rebuilt from its seed, one re-read from its folder
    assert "backbone_fingerprint" in read_config(tmp_path / "base")
    assert "backbone_fingerprint" in read_config(tmp_path / "tiny")


def test_a_checkpoint_whose_backbone_folder_was_replaced_is_refused(tmp_path, capsys):
    """A base folder pretrained again under the same name: a checkpoint trained on the old weights
    would read the new ones with exit 0. Refused on load (predict) and reported by inspect; the same
    weights copied elsewhere (another folder, other file times) still load."""
    import shutil

    from safetensors.torch import load_file, save_file

    from adapter.backbone import backbone_folder
    from adapter.checkpoint import load_checkpoint

    base = tmp_path / "my-base"
    shutil.copytree(backbone_folder("tiny-base"), base)
    ck = tmp_path / "ck"
    assert main(["model", "init", "--backbone", str(base), "--out", str(ck)]) == 0
    capsys.readouterr()
    shutil.copytree(base, tmp_path / "copy")
    load_checkpoint(ck)                                           # unchanged: loads
    weights = load_file(base / "model.safetensors")
    name = sorted(k for k in weights if weights[k].ndim == 2 and "layers" in k)[0]
    weights[name] = weights[name] * 1.01                           # one matrix moved by 1 %: another base
    save_file(weights, str(base / "model.safetensors"))
    with pytest.raises(InputError, match=r"ck: its backbone .*my-base.* no longer holds the weights it was trained"):
        load_checkpoint(ck)
    assert main(["model", "inspect", "--checkpoint", str(ck)]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["usable"] is False and "no longer holds the weights" in info["refused"]


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


def test_model_init_never_replaces_a_folder_that_is_not_a_checkpoint(tmp_path, capsys):
    """``--out`` is replaced whole: a dataset, a backbone or any other folder given by mistake is refused
    (before: deleted, exit 0); an adapter checkpoint is replaced as before."""
    data = tmp_path / "mydata"
    data.mkdir()
    (data / "dataset.json").write_text("{}")
    assert main(["model", "init", "--backbone", "tiny", "--out", str(data)]) == 2
    assert "is not an adapter checkpoint" in _one_line(capsys)
    assert (data / "dataset.json").read_text() == "{}" and sorted(p.name for p in data.iterdir()) == ["dataset.json"]
    import shutil
    from adapter.backbone import backbone_folder
    bb = tmp_path / "bb"
    shutil.copytree(backbone_folder("tiny-base"), bb)
    before = sorted(p.name for p in bb.iterdir())
    assert main(["model", "init", "--backbone", str(bb), "--out", str(bb)]) == 2
    _one_line(capsys)
    assert main(["model", "init", "--backbone", str(bb), "--out", str(bb / "ck")]) == 2
    assert "inside the backbone" in _one_line(capsys)
    assert sorted(p.name for p in bb.iterdir()) == before
    ck = tmp_path / "ck"
    assert main(["model", "init", "--backbone", "tiny", "--out", str(ck)]) == 0
    assert main(["model", "init", "--backbone", "tiny", "--geometry", "patch", "--out", str(ck)]) == 0
    capsys.readouterr()


def _edit_config(ck, **changes):
    path = ck / "adapter_config.json"
    data = json.loads(path.read_text())
    data["config"].update(changes)
    path.write_text(json.dumps(data))


def test_a_checkpoint_with_a_wrong_setting_or_broken_weights_is_one_line_naming_the_file(tmp_path, capsys):
    import pytest
    import torch
    from safetensors.torch import load_file, save_file

    from adapter.checkpoint import load_checkpoint
    from rigtools.errors import InputError

    ck = tmp_path / "ck"
    assert main(["model", "init", "--backbone", "tiny", "--geometry", "patch", "--out", str(ck)]) == 0
    capsys.readouterr()
    good = (ck / "adapter_config.json").read_text()
    for changes, said in [({"readout": "foo"}, "readout must be one of last, mean, got 'foo'"),
                          ({"attention": "foo"}, "attention must be one of"),
                          ({"bin_centres": "foo"}, "bin_centres must be one of"),
                          ({"inner_attention": "foo"}, "inner_attention must be one of"),
                          ({"image_size": 100}, "image_size must be a positive multiple of 32"),
                          ({"image_size": "256"}, "image_size must be a positive multiple of 32"),
                          ({"image_std": 0}, "image_std positive")]:
        (ck / "adapter_config.json").write_text(good)
        _edit_config(ck, **changes)
        assert main(["model", "summary", "--checkpoint", str(ck)]) == 2
        line = _one_line(capsys)
        assert "adapter_config.json" in line and said in line, line
    (ck / "adapter_config.json").write_text("[]")
    assert main(["model", "inspect", "--checkpoint", str(ck)]) == 2
    assert "a JSON object with a 'config' object" in _one_line(capsys)
    (ck / "adapter_config.json").write_text(good)
    weights = ck / "adapter.safetensors"
    state = load_file(str(weights))
    name = sorted(state)[0]
    for broken, said in [({**state, name: torch.full_like(state[name], float("nan"))}, "NaN or infinite"),
                         ({**state, name: state[name].to(torch.int32)}, "is int32, not floating point")]:
        save_file(broken, str(weights))
        with pytest.raises(InputError, match=said):
            load_checkpoint(ck)
    save_file(state, str(weights))
    data = weights.read_bytes()
    weights.write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match="adapter.safetensors: cannot read safetensors"):
        load_checkpoint(ck)
    assert main(["model", "inspect", "--checkpoint", str(ck)]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["usable"] is False and "cannot read safetensors" in info["refused"]
    weights.write_bytes(data)
    assert main(["model", "inspect", "--checkpoint", str(ck)]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["tensors"] == len(state) and info["usable"] is True


def test_inspect_says_a_backbone_whose_config_is_not_its_weights_is_unusable(tmp_path, capsys):
    import shutil

    from adapter.backbone import backbone_folder

    bb = tmp_path / "bb"
    shutil.copytree(backbone_folder("tiny-base"), bb)
    assert main(["model", "inspect", "--checkpoint", str(bb)]) == 0
    assert json.loads(capsys.readouterr().out)["usable"] is True
    (bb / "config.json").write_text("{}")                     # Qwen3-VL's defaults: a 4096-wide model
    assert main(["model", "inspect", "--checkpoint", str(bb)]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["usable"] is False and "hidden_size 4096 is not the weights' 256" in info["refused"]


def test_inspect_says_a_checkpoint_whose_rebuilt_tiny_backbone_changed_is_unusable(tmp_path, capsys):
    """A tiny checkpoint's backbone is rebuilt from its seed: one whose recorded fingerprint the rebuilt
    weights no longer match (a changed torch/transformers initialisation) is reported, not crashed on."""
    ck = tmp_path / "ck"
    assert main(["model", "init", "--backbone", "tiny", "--out", str(ck)]) == 0
    capsys.readouterr()
    assert main(["model", "inspect", "--checkpoint", str(ck)]) == 0
    assert json.loads(capsys.readouterr().out)["usable"] is True
    path = ck / "adapter_config.json"
    data = json.loads(path.read_text())
    data["backbone_fingerprint"]["projections"][0] += 1.0  # weights drawn again
    data["backbone_fingerprint"]["sha256"] = "0" * 64
    path.write_text(json.dumps(data))
    assert main(["model", "inspect", "--checkpoint", str(ck)]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["usable"] is False and str(ck) in info["refused"]
    assert "tiny backbone rebuilt from seed 0 no longer matches the weights it was trained with" in info["refused"]
