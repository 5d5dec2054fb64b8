"""Adapter checkpoints: trainable weights as safetensors plus a JSON config (never pickle).

A checkpoint folder holds ``adapter_config.json`` (the AdapterConfig) and
``adapter.safetensors`` (LoRA, head and geometry tensors only; the frozen backbone comes from
``config.backbone``: builtin architectures are rebuilt from their seed, a checkpoint folder is
re-read).
"""

from __future__ import annotations

import json
import shutil
import tempfile
from pathlib import Path

import torch

from rigtools.errors import InputError
from rigtools.io import replace_folder

from .model import AdapterConfig, AnyviewMeter

CONFIG_NAME = "adapter_config.json"
WEIGHTS_NAME = "adapter.safetensors"


def trainable_state(model: AnyviewMeter) -> dict[str, torch.Tensor]:
    names = {n for n, p in model.named_parameters() if p.requires_grad}
    return {n: t.detach().contiguous().cpu() for n, t in model.state_dict().items() if n in names}


def save_checkpoint(model: AnyviewMeter, folder: str | Path, *, extra: dict | None = None) -> Path:
    """Write a checkpoint folder atomically (a temporary folder renamed into place)."""
    from safetensors.torch import save_file

    folder = Path(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", dir=folder.parent))
    try:
        meta = {"config": model.config.to_dict(), "format": "anyviewmeter-adapter-1", **(extra or {})}
        (tmp / CONFIG_NAME).write_text(json.dumps(meta, indent=2))
        save_file(trainable_state(model), str(tmp / WEIGHTS_NAME))
        replace_folder(tmp, folder)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return folder


def read_config(folder: str | Path) -> dict:
    folder = Path(folder)
    path = folder / CONFIG_NAME
    if not path.is_file():
        raise InputError(f"not an adapter checkpoint (no {CONFIG_NAME})", source=folder)
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise InputError(f"invalid JSON: {exc}", source=path) from None


def load_checkpoint(folder: str | Path, *, meta: bool = False) -> AnyviewMeter:
    """Rebuild the model of a checkpoint and load its trainable weights (strictly)."""
    from safetensors.torch import load_file

    folder = Path(folder)
    data = read_config(folder)
    cfg = data["config"]
    if cfg.get("qk_layers") is not None:
        cfg["qk_layers"] = tuple(cfg["qk_layers"])
    try:
        config = AdapterConfig(**cfg)
    except TypeError as exc:
        raise InputError(f"unknown adapter settings: {exc}", source=folder / CONFIG_NAME) from None
    model = AnyviewMeter(config, meta=meta)
    if meta:
        return model
    weights = folder / WEIGHTS_NAME
    if not weights.is_file():
        raise InputError(f"{WEIGHTS_NAME} is missing", source=folder)
    state = load_file(str(weights))
    expected = trainable_state(model)
    missing = sorted(set(expected) - set(state))
    unexpected = sorted(set(state) - set(expected))
    if missing or unexpected:
        raise InputError(f"weights do not match the config ({len(missing)} missing, {len(unexpected)} unexpected, "
                         f"e.g. {(missing or unexpected)[0]})", source=weights)
    for n, t in state.items():
        if t.shape != expected[n].shape:
            raise InputError(f"tensor {n} has shape {tuple(t.shape)}, expected {tuple(expected[n].shape)}",
                             source=weights)
    model.load_state_dict(state, strict=False)
    return model
