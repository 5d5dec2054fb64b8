"""The trainer on the tiny backbone: learning, resume after SIGKILL, run-folder guards."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from adapter.checkpoint import load_checkpoint
from rigtools.cli import main

from experiments.presets import load_config


def test_a_few_steps_lower_the_loss_on_a_fixed_batch(synth_data):
    from accelerate import Accelerator

    from adapter.model import AnyviewMeter
    from adapter.predict import encode_prompt
    from episodes.loader import DatasetStore
    from experiments.train import ClipSampler, adapter_config, optimisation_step

    torch.manual_seed(0)
    cfg = load_config("p1", image_size=64, frames_per_step=6, lr_lora_head=2e-3, lr_geometry=3e-3)
    acc = Accelerator(cpu=True)
    model = AnyviewMeter(adapter_config(cfg, "tiny"))
    opt = torch.optim.AdamW(model.parameter_groups(lr_lora_head=cfg.lr_lora_head, lr_geometry=cfg.lr_geometry),
                            weight_decay=cfg.weight_decay)
    model, opt = acc.prepare(model, opt)
    batch = ClipSampler(DatasetStore(synth_data, image_size=64), cfg, np.random.default_rng(0)).sample()
    assert batch.frames.shape[:3] == (1, 6, 2) and batch.labeled.all()
    prompt = encode_prompt(acc.unwrap_model(model), batch.task)
    weights = torch.ones(10)
    losses = [optimisation_step(model, opt, acc, batch, prompt, weights, cfg)[0] for _ in range(12)]
    assert losses[-1] < 0.8 * losses[0], losses
    # only LoRA, head and geometry moved: the frozen base has no gradients
    raw = acc.unwrap_model(model)
    assert all(p.grad is None for n, p in raw.named_parameters() if not p.requires_grad)


def _train_argv(data, out, steps, config):
    return ["train", "--data", str(data), "--preset", "p1", "--out", str(out), "--steps", str(steps),
            "--config", str(config)]


@pytest.fixture()
def small_config(tmp_path):
    path = tmp_path / "cfg.yaml"
    path.write_text(yaml.safe_dump({"image_size": 64, "frames_per_step": 3, "eval_every": 4, "save_every": 2}))
    return path


def test_run_writes_best_last_logs(synth_data, tmp_path, small_config):
    out = tmp_path / "run"
    assert main(_train_argv(synth_data, out, 4, small_config)) == 0
    model = load_checkpoint(out / "best")
    assert model.config.geometry == "patch+qk" and model.config.attention == "block+self-readout"
    meta = json.loads((out / "best" / "adapter_config.json").read_text())
    assert meta["train"]["views"] == 2 and meta["best"]["step"] in (0, 4)
    rows = list(csv.DictReader(open(out / "log.csv")))
    assert [int(r["step"]) for r in rows] == [0, 1, 2, 3, 4]
    # the zero-initialised geometry: exactly 0 at step 0, moved by the validation step 4, blank between
    assert float(rows[0]["patch_out_norm"]) == 0.0 and float(rows[0]["qk_alpha_abs"]) == 0.0
    assert float(rows[4]["patch_out_norm"]) > 0 and float(rows[4]["qk_alpha_abs"]) > 0
    assert rows[2]["patch_out_norm"] == rows[2]["qk_alpha_abs"] == ""
    assert json.loads((out / "last" / "state.json").read_text())["step"] == 4
    assert any((out / "tb").iterdir())
    # a second run into the same folder needs --resume; with --resume at the final step it is a no-op
    assert main(_train_argv(synth_data, out, 4, small_config)) == 2
    assert main(_train_argv(synth_data, out, 4, small_config) + ["--resume"]) == 0
    # fewer steps than were trained would record the run as a shorter one
    config_before = (out / "config.json").read_text()
    assert main(_train_argv(synth_data, out, 2, small_config) + ["--resume"]) == 2
    assert (out / "config.json").read_text() == config_before


def test_other_settings_refuse_resume(synth_data, tmp_path, small_config, capsys):
    out = tmp_path / "run"
    assert main(_train_argv(synth_data, out, 2, small_config)) == 0
    other = tmp_path / "other.yaml"
    cfg = yaml.safe_load(small_config.read_text())
    cfg["lr_geometry"] = 1e-3
    other.write_text(yaml.safe_dump(cfg))
    capsys.readouterr()
    assert main(_train_argv(synth_data, out, 4, other) + ["--resume"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "other settings" in err[0]


def _state_step(out: Path) -> int:
    try:
        return json.loads((out / "last" / "state.json").read_text())["step"]
    except (OSError, ValueError, KeyError):
        return -1


def test_sigkill_then_resume_finishes_the_run(synth_data, tmp_path, small_config):
    """Kill -9 mid-run (after at least one resume state), resume, and end where an unkilled run ends."""
    out = tmp_path / "run"
    steps = 14
    env = dict(os.environ, OMP_NUM_THREADS="1")
    cmd = [sys.executable, "-m", "rigtools.cli"] + _train_argv(synth_data, out, steps, small_config)
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 240
    while _state_step(out) < 4 and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    assert proc.poll() is None, "the run finished before it could be killed; make it longer"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    killed_at = _state_step(out)
    assert 4 <= killed_at < steps
    assert main(_train_argv(synth_data, out, steps, small_config) + ["--resume"]) == 0
    assert _state_step(out) == steps
    rows = list(csv.DictReader(open(out / "log.csv")))
    logged = [int(r["step"]) for r in rows]
    assert logged == list(range(steps + 1))                     # nothing lost, nothing logged twice
    model = load_checkpoint(out / "best")                        # the best checkpoint loads
    assert model.parameter_counts()["geometry"] > 0
    assert not [p for p in out.iterdir() if p.name.startswith(".last.")]


def test_resume_continues_the_same_random_stream(synth_data, tmp_path, small_config):
    """Stopping at step 4 and resuming to 8 gives the same weights as running 8 steps at once."""
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(_train_argv(synth_data, a, 8, small_config)) == 0
    assert main(_train_argv(synth_data, b, 4, small_config)) == 0
    assert main(_train_argv(synth_data, b, 8, small_config) + ["--resume"]) == 0
    from safetensors.torch import load_file
    wa = load_file(str(a / "last" / "model" / "adapter.safetensors"))
    wb = load_file(str(b / "last" / "model" / "adapter.safetensors"))
    assert wa.keys() == wb.keys()
    for k in wa:
        torch.testing.assert_close(wa[k], wb[k], rtol=0, atol=1e-6)


def test_accelerate_launch_two_processes(synth_data, tmp_path, small_config):
    """The same command under ``accelerate launch`` (two CPU processes, gradients all-reduced)."""
    out = tmp_path / "run"
    launcher = Path(sys.executable).with_name("accelerate")
    cmd = [str(launcher), "launch", "--cpu", "--num_processes", "2", "--num_machines", "1", "--mixed_precision", "no",
           "--dynamo_backend", "no", "-m", "rigtools.cli"] + _train_argv(synth_data, out, 4, small_config)
    env = dict(os.environ, OMP_NUM_THREADS="1")
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    rows = list(csv.DictReader(open(out / "log.csv")))
    assert [int(r["step"]) for r in rows] == [0, 1, 2, 3, 4]          # one log, written by the main process
    assert json.loads((out / "last" / "state.json").read_text())["step"] == 4
    load_checkpoint(out / "best")


def test_several_clips_per_step_average_their_gradients(synth_data):
    """Two copies of one clip in a step move the weights exactly as that clip alone does."""
    from accelerate import Accelerator

    from adapter.model import AnyviewMeter
    from adapter.predict import encode_prompt
    from episodes.loader import DatasetStore
    from experiments.train import ClipSampler, adapter_config, optimisation_step

    cfg = load_config("r1", image_size=64, frames_per_step=3, lr_lora_head=1e-3)
    batch = ClipSampler(DatasetStore(synth_data, image_size=64), cfg, np.random.default_rng(1)).sample()
    after = []
    for clips in (1, 2):
        torch.manual_seed(0)
        model = AnyviewMeter(adapter_config(cfg, "tiny"))
        model.eval()  # no dropout: the two copies see the same network
        opt = torch.optim.AdamW(model.parameter_groups(lr_lora_head=1e-3), weight_decay=0.01)
        acc = Accelerator(cpu=True)
        model, opt = acc.prepare(model, opt)
        prompt = encode_prompt(acc.unwrap_model(model), batch.task)
        if clips == 1:
            loss, _ = optimisation_step(model, opt, acc, batch, prompt, torch.ones(10), cfg)
        else:
            loss, _ = optimisation_step(model, opt, acc, [batch, batch], [prompt, prompt], torch.ones(10), cfg)
        after.append((loss, {n: p.detach().clone() for n, p in acc.unwrap_model(model).named_parameters()
                             if p.requires_grad}))
    assert after[0][0] == pytest.approx(after[1][0], rel=1e-6)
    for n in after[0][1]:
        torch.testing.assert_close(after[1][1][n], after[0][1][n], rtol=0, atol=1e-6, msg=n)
    assert load_config("r1").clips_per_step == 1                     # the paper's one clip per step


def test_without_validation_episodes_training_keeps_the_last_step(tmp_path, small_config, capsys):
    """A first small dataset with no validation split trains anyway; best/ is the last step, and it says so."""
    from episodes.synthetic import synthetic_dataset

    data = synthetic_dataset(tmp_path / "data", n_train=3, n_val=0, n_test=1)
    out = tmp_path / "run"
    assert main(_train_argv(data, out, 3, small_config)) == 0
    printed = capsys.readouterr().out
    assert "no labeled validation episodes" in printed and "best/ is the last step" in printed
    meta = json.loads((out / "best" / "adapter_config.json").read_text())
    assert meta["best"]["step"] == 3 and meta["best"]["val_mae"] is None


def test_geometry_lr_factor_ramps_then_holds():
    from experiments.train import geometry_lr_factor

    assert [geometry_lr_factor(s, 4) for s in range(6)] == [0.25, 0.5, 0.75, 1.0, 1.0, 1.0]
    assert geometry_lr_factor(0, 0) == 1.0


def test_geometry_warmup_holds_the_ray_paths_back(synth_data, tmp_path, small_config):
    # same seed, same clips: with a 1000-step warm-up the zero-initialised geometry moves ~1/1000 of
    # what it moves without one over the first 4 steps (rates 1/1000 .. 4/1000), LoRA as before
    cfg = yaml.safe_load(small_config.read_text())
    slow = tmp_path / "slow.yaml"
    slow.write_text(yaml.safe_dump({**cfg, "geometry_warmup_steps": 1000}))
    norms = {}
    for name, c in (("plain", small_config), ("slow", slow)):
        out = tmp_path / name
        assert main(_train_argv(synth_data, out, 4, c)) == 0
        rows = list(csv.DictReader(open(out / "log.csv")))
        norms[name] = (float(rows[4]["patch_out_norm"]), float(rows[4]["qk_alpha_abs"]))
    assert norms["plain"][0] > 0 and norms["plain"][1] > 0
    assert norms["slow"][0] < 0.02 * norms["plain"][0] and norms["slow"][1] < 0.02 * norms["plain"][1]


def test_a_run_started_before_a_setting_existed_resumes(synth_data, tmp_path, small_config):
    out = tmp_path / "run"
    assert main(_train_argv(synth_data, out, 2, small_config)) == 0
    cfg_path = out / "config.json"
    old = json.loads(cfg_path.read_text())
    del old["train"]["geometry_warmup_steps"]          # as written before the setting was added
    cfg_path.write_text(json.dumps(old))
    assert main(_train_argv(synth_data, out, 4, small_config) + ["--resume"]) == 0
    assert json.loads((out / "last" / "state.json").read_text())["step"] == 4


def test_resume_refuses_a_run_whose_rebuilt_tiny_backbone_changed(synth_data, tmp_path, small_config, capsys):
    """The resumed model is rebuilt from its seed: a fingerprint the rebuilt backbone no longer matches
    (a changed torch/transformers initialisation) would continue training on other frozen weights."""
    out = tmp_path / "run"
    assert main(_train_argv(synth_data, out, 2, small_config)) == 0
    path = out / "last" / "model" / "adapter_config.json"
    data = json.loads(path.read_text())
    assert "backbone_fingerprint" in json.loads((out / "best" / "adapter_config.json").read_text())
    data["backbone_fingerprint"]["projections"][0] += 1.0  # weights drawn again
    data["backbone_fingerprint"]["sha256"] = "0" * 64
    path.write_text(json.dumps(data))
    capsys.readouterr()
    assert main(_train_argv(synth_data, out, 4, small_config) + ["--resume"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(out / "last" / "model") in err[0] and "no longer matches" in err[0], err
    assert json.loads((out / "last" / "state.json").read_text())["step"] == 2


def test_ray_offset_scale_reaches_the_trained_checkpoint(synth_data, tmp_path, small_config):
    cfg = tmp_path / "scaled.yaml"
    cfg.write_text(yaml.safe_dump({**yaml.safe_load(small_config.read_text()), "ray_offset_scale": 0.1}))
    out = tmp_path / "run"
    assert main(_train_argv(synth_data, out, 2, cfg)) == 0
    assert load_checkpoint(out / "best").ray_encoder.scale == 0.1


def test_labelled_failures_are_trained_on(tmp_path):
    """A failure labelled by its stages (``data sim --failure-labels stages``) is a training clip with
    its own labels; the same failure masked (progress null) is not."""
    from episodes.loader import DatasetStore
    from episodes.synthetic import synthetic_dataset
    from experiments.train import ClipSampler

    root = synthetic_dataset(tmp_path / "d", n_train=2, n_val=0, n_test=0, unlabeled_train=1, size_px=32, frames=4)
    cfg = load_config("r1", image_size=32, frames_per_step=4)
    masked = ClipSampler(DatasetStore(root, image_size=32), cfg, np.random.default_rng(0))
    assert [e.name for e in masked.entries] == ["ep001"]            # the masked failure ep000 is left out
    rec = json.loads((root / "ep000" / "episode.json").read_text())
    failure_labels = [0.0, 0.3, 0.1, 0.2]                          # rises, then loses what it had: no running max
    rec["progress"], rec["meta"]["failure_labels"] = failure_labels, "stages"
    (root / "ep000" / "episode.json").write_text(json.dumps(rec))
    manifest = json.loads((root / "dataset.json").read_text())
    manifest["episodes"][0]["labeled"] = True
    (root / "dataset.json").write_text(json.dumps(manifest))
    sampler = ClipSampler(DatasetStore(root, image_size=32), cfg, np.random.default_rng(0))
    assert [e.name for e in sampler.entries] == ["ep000", "ep001"]
    batch = next(b for b in iter(sampler.sample, None) if b.name == "ep000")
    assert batch.labeled.all() and sorted(batch.target[0].tolist()) == pytest.approx(sorted(failure_labels))


@pytest.mark.parametrize("key, value, said", [("lr_lora_head", float("nan"), "finite number > 0"),
                                              ("lr_geometry", -1e-3, "finite number > 0"),
                                              ("grad_clip", 0.0, "finite number > 0"),
                                              ("weight_decay", -0.5, "finite number >= 0"),
                                              ("image_size", 33, "multiple of 32"),
                                              ("ray_offset_scale", 0.0, "finite number > 0"),
                                              ("seed", -1, "at least 0")])
def test_a_rate_or_size_that_cannot_train_is_refused_before_training(synth_data, tmp_path, key, value, said, capsys):
    """A NaN rate trained a NaN model and a negative one climbed the loss, both with exit 0; a bad
    image_size or seed was a traceback. One line naming the file and key, and no run folder."""
    cfg = tmp_path / "c.yaml"
    cfg.write_text(yaml.safe_dump({"image_size": 64, key: value}))
    out = tmp_path / "run"
    assert main(_train_argv(synth_data, out, 2, cfg)) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "c.yaml" in err[-1] and key in err[-1] and said in err[-1], err
    assert not out.exists()


def test_train_refuses_outputs_inside_its_inputs_and_leaves_nothing_when_refused(synth_data, tmp_path, small_config,
                                                                                 capsys):
    """--out inside --data, an episode or the backbone is refused; a run refused before it could resume
    (a one-view dataset for a two-view preset, no two-view validation clip) leaves no folder that would
    block the corrected command."""
    import shutil

    before = sorted(p.name for p in synth_data.iterdir())
    for out in (synth_data / "run", sorted(p for p in synth_data.iterdir() if p.is_dir())[0] / "run"):
        assert main(_train_argv(synth_data, out, 2, small_config)) == 2
        assert "inside an input folder" in capsys.readouterr().err
    assert sorted(p.name for p in synth_data.iterdir()) == before
    one = tmp_path / "one"
    shutil.copytree(synth_data, one)
    for ep in one.glob("*/episode.json"):
        d = json.loads(ep.read_text())
        d["views"] = d["views"][:1]
        ep.write_text(json.dumps(d))
    out = tmp_path / "run"
    assert main(_train_argv(one, out, 2, small_config)) == 2
    assert "needs 2" in capsys.readouterr().err and not out.exists()
    assert main(_train_argv(synth_data, out, 2, small_config) + ["--val-data", str(one)]) == 2
    assert "no labelled 2-view validation clip" in capsys.readouterr().err and not out.exists()
    assert main(_train_argv(synth_data, out, 2, small_config)) == 0
    shutil.rmtree(out / "best")
    capsys.readouterr()
    assert main(_train_argv(synth_data, out, 4, small_config) + ["--resume"]) == 2
    assert "best/ is missing" in capsys.readouterr().err
