"""experiments.presets: the paper's presets, YAML overrides, one-line errors (and ``anyview train``)."""

from __future__ import annotations

from dataclasses import replace

import pytest

from experiments.presets import PRESETS, load_config, preset, with_overrides
from rigtools.cli import main
from rigtools.errors import InputError
from clitools import assert_one_line_error, run_cli  # noqa: E402

# (geometry, attention, readout, views, steps) as in the presets docstring / the paper's tables
PAPER = {
    "r0": ("none", "causal", "last", 1, 0),
    "r1": ("none", "causal", "last", 1, 12000),
    "p1-single": ("patch", "causal", "last", 1, 12000),
    "p1": ("patch+qk", "block+self-readout", "last", 2, 24000),
    "abl-a": ("none", "causal", "mean", 2, 12000),
    "abl-b": ("patch+qk", "causal", "mean", 2, 24000),
    "abl-c": ("patch+qk", "block", "last", 2, 24000),
    "abl-d": ("patch+qk", "block+self-readout", "last", 2, 24000),
    "rays-none": ("none", "block+self-readout", "last", 2, 24000),
    "rays-patch": ("patch", "block+self-readout", "last", 2, 24000),
    "rays-qk": ("qk", "block+self-readout", "last", 2, 24000),
    "rays-both": ("patch+qk", "block+self-readout", "last", 2, 24000),
}


def test_exactly_the_paper_presets():
    assert set(PRESETS) == set(PAPER)


@pytest.mark.parametrize("name", list(PAPER))
def test_preset_settings(name):
    c = preset(name)
    assert c.preset == name
    assert (c.geometry, c.attention, c.readout, c.views, c.steps) == PAPER[name]
    # the paper's optimiser for every arm: AdamW, lr 2e-5 (LoRA + head) / 3e-4 (rays), wd 0.01, clip 1.0
    assert (c.lr_lora_head, c.lr_geometry, c.weight_decay, c.grad_clip) == (2e-5, 3e-4, 0.01, 1.0)
    assert c.pair_with == "canonical"
    assert c.select_exclude_groups == ("changed-fov",)
    assert c.consistency_weight == 0.0


@pytest.mark.parametrize("same", ["abl-d", "rays-both"])
def test_final_arms_equal_p1(same):
    assert PRESETS[same] == replace(PRESETS["p1"], preset=same)


def test_unknown_preset():
    with pytest.raises(InputError) as exc:
        preset("p2")
    assert exc.value.key == "--preset"
    assert "'p2'" in str(exc.value) and "p1" in str(exc.value)


# ---- YAML and command-line overrides ---------------------------------------------------------

def test_load_config_yaml_overrides(tmp_path):
    path = tmp_path / "run.yaml"
    path.write_text("steps: 300\nlr_geometry: 1.0e-3\nselect_exclude_groups: [changed-fov, far-azimuth]\n"
                    "pair_with: null\n")
    c = load_config("p1", path)
    assert c.steps == 300 and c.lr_geometry == 1e-3
    assert c.select_exclude_groups == ("changed-fov", "far-azimuth") and c.pair_with is None
    # everything else is the preset's
    assert c == replace(PRESETS["p1"], steps=300, lr_geometry=1e-3, pair_with=None,
                        select_exclude_groups=("changed-fov", "far-azimuth"))
    # the command line wins over the file; None means "not given"
    assert load_config("p1", path, steps=7).steps == 7
    assert load_config("p1", path, steps=None).steps == 300
    assert load_config("p1").steps == 24000


def test_yaml_float_in_exponent_notation(tmp_path):
    # PyYAML reads "3e-4" (no dot) as a string; the paper's learning rates are written that way
    path = tmp_path / "run.yaml"
    path.write_text("lr_geometry: 5e-4\nlr_lora_head: 1E-5\n")
    c = load_config("r1", path)
    assert (c.lr_geometry, c.lr_lora_head) == (5e-4, 1e-5)


def test_int_for_a_float_setting_is_fine():
    c = with_overrides(PRESETS["r1"], {"grad_clip": 2, "steps": 10})
    assert c.grad_clip == 2.0 and isinstance(c.grad_clip, float) and c.steps == 10


def test_empty_yaml_is_the_preset(tmp_path):
    path = tmp_path / "empty.yaml"
    path.write_text("# nothing\n")
    assert load_config("abl-a", path) == PRESETS["abl-a"]


@pytest.mark.parametrize("text, key, words", [
    ("lr: 0.1\n", "lr", "unknown setting"),
    ("steps: many\n", "steps", "wrong type"),
    ("steps: 1.5\n", "steps", "wrong type"),
    ("steps: true\n", "steps", "wrong type"),
    ("lr_geometry: fast\n", "lr_geometry", "wrong type"),
    ("gradient_checkpointing: 1\n", "gradient_checkpointing", "wrong type"),
    ("select_exclude_groups: changed-fov\n", "select_exclude_groups", "wrong type"),
    ("geometry: rgb\n", "geometry", "must be one of"),
    ("attention: full\n", "attention", "must be one of"),
    ("readout: first\n", "readout", "must be one of"),
    ("views: 3\n", "views", "1 or 2"),
    ("steps: -1\n", "steps", "must be at least 0, got -1"),
    ("eval_every: 0\n", "eval_every", "must be at least 1, got 0"),
])
def test_bad_setting_names_file_and_key(tmp_path, text, key, words):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(InputError) as exc:
        load_config("p1", path)
    msg = str(exc.value)
    assert exc.value.key == key and f"key '{key}'" in msg
    assert str(path) in msg and words in msg
    assert "\n" not in msg


@pytest.mark.parametrize("text, words", [(None, "not found"), ("steps: [1\n", "invalid YAML"),
                                         ("- steps\n", "mapping")])
def test_bad_yaml_file(tmp_path, text, words):
    path = tmp_path / "bad.yaml"
    if text is not None:
        path.write_text(text)
    with pytest.raises(InputError) as exc:
        load_config("r1", path)
    assert str(path) in str(exc.value) and words in str(exc.value) and "\n" not in str(exc.value)


def test_bad_command_line_override():
    with pytest.raises(InputError) as exc:
        load_config("r1", steps=-5)
    assert exc.value.key == "steps"


# ---- anyview train ---------------------------------------------------------------------------


def test_cli_unknown_preset(tmp_path, capsys):
    rc, _, err = run_cli(["train", "--data", tmp_path / "data", "--preset", "nope", "--out", tmp_path / "run"],
                         capsys)
    assert_one_line_error(rc, err, "--preset", "'nope'")
    assert list(tmp_path.iterdir()) == []


def test_cli_bad_config_file(tmp_path, capsys):
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text("stepz: 10\n")
    rc, _, err = run_cli(["train", "--data", tmp_path / "data", "--preset", "r1", "--config", cfg,
                          "--out", tmp_path / "run"], capsys)
    assert_one_line_error(rc, err, cfg, "stepz")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cfg.yaml"]


def test_cli_preset_is_required(tmp_path, capsys):
    rc, _, err = run_cli(["train", "--data", tmp_path, "--out", tmp_path / "run"], capsys)
    assert_one_line_error(rc, err, "--preset")
