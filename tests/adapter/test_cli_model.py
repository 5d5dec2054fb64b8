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
