import json

from rigtools.cli import main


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
