"""Adapter checkpoints: trainable weights as safetensors plus a JSON config (never pickle).

A checkpoint folder holds ``adapter_config.json`` (the AdapterConfig) and
``adapter.safetensors`` (LoRA, head and geometry tensors only; the frozen backbone comes from
``config.backbone``: builtin architectures are rebuilt from their seed, a checkpoint folder is
re-read). It may hold ``tokenizer/``: the base model's tokenizer for a backbone folder that has
none (Robometer's and LeRobot's checkpoints), given to ``model init --tokenizer``.

For a backbone of at most ``FINGERPRINT_MAX_PARAMS`` (the builtin ``tiny``, the project's bases such
as ``tiny-base``) ``adapter_config.json`` also records ``backbone_fingerprint``: the frozen weights'
sha256, norm and a few projections (``backbone_fingerprint()``; another CPU may round a rebuilt
initialisation differently, so the same weights are recognised to float rounding) and the torch and
transformers versions that built them. The frozen backbone is rebuilt from its seed or re-read from
its folder on every load, and a torch or transformers release that initialises differently, or a
base folder pretrained again under the same name, would otherwise give another model, silently.
Checkpoints without it (written before it existed, or of the 4B backbones, whose billions of values
are not hashed on every load) load as before.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import tempfile
from pathlib import Path

import numpy as np
import torch

from rigtools.errors import InputError
from rigtools.io import replace_folder

from .model import AdapterConfig, AnyviewMeter

CONFIG_NAME = "adapter_config.json"
WEIGHTS_NAME = "adapter.safetensors"
TOKENIZER_DIR = "tokenizer"
FINGERPRINT_KEY = "backbone_fingerprint"
# backbones up to this size are fingerprinted (about 0.03 s per million values); the 4B ones are not:
# hashing 4e9 values on every load would cost more than the load
FINGERPRINT_MAX_PARAMS = 50_000_000


def trainable_state(model: AnyviewMeter) -> dict[str, torch.Tensor]:
    names = {n for n, p in model.named_parameters() if p.requires_grad}
    return {n: t.detach().contiguous().cpu() for n, t in model.state_dict().items() if n in names}


# a rebuilt backbone whose bytes differ (another CPU's kernels round the initialisation's log and cos
# differently) is still the same model when its projections agree to this fraction of its norm:
# float32 rounding moves them by about 1e-7 of it, weights drawn again by about 1e-2 (their spread
# over the sqrt of the values per tensor)
FINGERPRINT_RTOL = 1e-5
N_PROJECTIONS = 8


def _frozen_state(backbone: torch.nn.Module) -> dict[str, torch.Tensor]:
    """The backbone's weights without LoRA (peft's ``.base_layer`` dropped from the names), so a
    backbone gives the same fingerprint with or without LoRA injected."""
    return {n.replace(".base_layer", ""): t.detach() for n, t in backbone.state_dict().items() if "lora_" not in n}


def backbone_fingerprint(backbone: torch.nn.Module) -> dict:
    """What identifies a backbone's frozen weights.

    Returns:
        dict with ``sha256`` (of every tensor's name, shape and float32 bytes in sorted-name order:
        the exact weights), ``structure_sha256`` (of the names and shapes only), ``norm`` (of all the
        weights) and ``projections`` (``N_PROJECTIONS`` dot products of all the weights with fixed
        cosine patterns), which two builds of the same weights share to float rounding.
    """
    state = _frozen_state(backbone)
    exact, structure = hashlib.sha256(), hashlib.sha256()
    norm_sq, proj = 0.0, np.zeros(N_PROJECTIONS)
    for t_index, name in enumerate(sorted(state)):
        t = state[name].to("cpu", torch.float64)       # one tensor at a time: no float64 copy of the whole model
        head = f"{name}\0{tuple(t.shape)}\0".encode()
        exact.update(head)
        structure.update(head)
        exact.update(t.to(torch.float32).contiguous().numpy().tobytes())
        w = t.reshape(-1).numpy()
        norm_sq += float(w @ w)
        # patterns cos(k theta_i), k = 1.., with a step that differs between tensors, by the recursion
        # cos((k + 1) x) = 2 cos(x) cos(k x) - cos((k - 1) x): one cosine per value
        pattern = np.cos((0.7548776662 + 0.0137 * t_index) * np.arange(w.size, dtype=np.float64))
        two_cos, before = 2.0 * pattern, np.ones(w.size)
        for k in range(N_PROJECTIONS):
            proj[k] += float(w @ pattern)
            before, pattern = pattern, two_cos * pattern - before
    return {"sha256": exact.hexdigest(), "structure_sha256": structure.hexdigest(), "norm": float(np.sqrt(norm_sq)),
            "projections": proj.tolist()}


def fingerprint_record(model: AnyviewMeter) -> dict | None:
    """What ``save_checkpoint`` records under ``backbone_fingerprint``; None for a backbone of more
    than ``FINGERPRINT_MAX_PARAMS`` values."""
    if sum(t.numel() for t in _frozen_state(model.backbone).values()) > FINGERPRINT_MAX_PARAMS:
        return None
    import transformers

    return {**backbone_fingerprint(model.backbone), "torch": torch.__version__,
            "transformers": transformers.__version__}


def _same_weights(record: dict, now: dict) -> bool:
    """Whether a recorded fingerprint and a rebuilt backbone's are the same weights: the same bytes,
    or the same names and shapes with norm and projections within ``FINGERPRINT_RTOL`` of the norm."""
    if record["sha256"] == now["sha256"]:
        return True
    if record.get("structure_sha256") != now["structure_sha256"]:
        return False
    tol = FINGERPRINT_RTOL * now["norm"]
    recorded = np.asarray([record["norm"], *record["projections"]], dtype=np.float64)
    return bool(np.all(np.abs(recorded - np.asarray([now["norm"], *now["projections"]])) <= tol))


def check_backbone_fingerprint(data: dict, backbone: torch.nn.Module, *, config: AdapterConfig,
                               source: str | Path) -> None:
    """Refuse a checkpoint whose rebuilt backbone is not the one it was trained with.

    Args:
        data: the checkpoint's ``adapter_config.json`` (``read_config``).
        backbone: the backbone rebuilt for it (LoRA injected or not).
        config: its AdapterConfig (the backbone's name and seed).
        source: the checkpoint, named in the error.

    Raises:
        InputError: a recorded fingerprint that is malformed or not the rebuilt backbone's.
    """
    record = data.get(FINGERPRINT_KEY)
    if record is None:
        return  # written before fingerprints existed, or a backbone too large to hash
    numbers = record.get("projections") if isinstance(record, dict) else None
    if not (isinstance(record, dict) and isinstance(record.get("sha256"), str)
            and isinstance(record.get("structure_sha256"), str) and isinstance(record.get("norm"), (int, float))
            and isinstance(numbers, list) and len(numbers) == N_PROJECTIONS
            and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in numbers)):
        raise InputError(f"{FINGERPRINT_KEY} must be an object with 'sha256', 'structure_sha256', 'norm' and "
                         f"{N_PROJECTIONS} 'projections'", source=source)
    if _same_weights(record, backbone_fingerprint(backbone)):
        return
    import transformers

    from .backbone import backbone_folder

    folder = backbone_folder(config.backbone)
    if folder is not None:
        raise InputError(f"its backbone {config.backbone} ({folder}) no longer holds the weights it was trained with "
                         "(the folder was replaced, e.g. a base pretrained again under the same name), so its "
                         "predictions would be wrong; give it the backbone it was trained on, or retrain it",
                         source=source)
    then = f"torch {record.get('torch', '?')}, transformers {record.get('transformers', '?')}"
    now = f"torch {torch.__version__}, transformers {transformers.__version__}"
    raise InputError(f"the builtin {config.backbone} backbone rebuilt from seed {config.seed} no longer matches the "
                     f"weights it was trained with (a changed torch/transformers initialisation or {config.backbone} "
                     f"config: saved with {then}, this is {now}), so its predictions would be wrong; load it with "
                     "the versions it was saved with, or retrain it", source=source)


def copy_tokenizer(source: str | Path, dest: Path) -> None:
    """Copy a tokenizer's files (not a model's weights) from ``source`` into ``dest``."""
    from .backbone import TOKENIZER_COPY

    dest.mkdir()
    for f in Path(source).iterdir():
        if f.is_file() and f.name in TOKENIZER_COPY:
            shutil.copy2(f, dest / f.name)


def save_checkpoint(model: AnyviewMeter, folder: str | Path, *, extra: dict | None = None) -> Path:
    """Write a checkpoint folder atomically (a temporary folder renamed into place); the model's
    tokenizer folder (``model.tokenizer_dir``), when set, is copied into it."""
    from safetensors.torch import save_file

    folder = Path(folder)
    check_replaceable(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", dir=folder.parent))
    try:
        meta = {"config": model.config.to_dict(), "format": "anyviewmeter-adapter-1", **(extra or {})}
        record = fingerprint_record(model)
        if record is not None:
            meta[FINGERPRINT_KEY] = record
        (tmp / CONFIG_NAME).write_text(json.dumps(meta, indent=2))
        save_file(trainable_state(model), str(tmp / WEIGHTS_NAME))
        tok = getattr(model, "tokenizer_dir", None)
        if tok is not None:
            copy_tokenizer(tok, tmp / TOKENIZER_DIR)
        replace_folder(tmp, folder)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return folder


def read_config(folder: str | Path) -> dict:
    """A checkpoint's ``adapter_config.json``: a JSON object whose ``config`` is an object."""
    folder = Path(folder)
    path = folder / CONFIG_NAME
    if not path.is_file():
        raise InputError(f"not an adapter checkpoint (no {CONFIG_NAME})", source=folder)
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"invalid JSON: {exc}", source=path) from None
    if not isinstance(data, dict) or not isinstance(data.get("config"), dict):
        raise InputError("is not an adapter config: a JSON object with a 'config' object", source=path)
    return data


def check_replaceable(folder: str | Path) -> None:
    """Refuse to write a checkpoint over a folder that holds anything but a checkpoint (a dataset,
    a backbone, a run): ``save_checkpoint`` replaces the whole folder."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise InputError("exists and is not a folder", source=folder)
    if folder.is_dir() and any(folder.iterdir()) and not (folder / CONFIG_NAME).is_file():
        raise InputError("exists and is not an adapter checkpoint; it would be replaced: choose a new --out",
                         source=folder)


def parse_config(folder: str | Path, data: dict) -> AdapterConfig:
    """The AdapterConfig of a checkpoint's ``adapter_config.json`` (``read_config``'s ``data``)."""
    folder = Path(folder)
    cfg = dict(data["config"])
    if isinstance(cfg.get("qk_layers"), list):
        cfg["qk_layers"] = tuple(cfg["qk_layers"])
    try:
        config = AdapterConfig(**cfg)
    except TypeError as exc:
        raise InputError(f"unknown adapter settings: {exc}", source=folder / CONFIG_NAME) from None
    except ValueError as exc:
        raise InputError(f"adapter setting {exc}", source=folder / CONFIG_NAME) from None
    return config


def load_checkpoint(folder: str | Path, *, meta: bool = False) -> AnyviewMeter:
    """Rebuild the model of a checkpoint and load its trainable weights (strictly): floating-point
    tensors of the config's shapes, every value finite, and a rebuilt or re-read backbone that is
    the one it was saved with (``check_backbone_fingerprint``)."""
    from .backbone import load_tensors

    folder = Path(folder)
    data = read_config(folder)
    config = parse_config(folder, data)
    model = AnyviewMeter(config, meta=meta)
    if (folder / TOKENIZER_DIR).is_dir():
        model.tokenizer_dir = folder / TOKENIZER_DIR
    if meta:
        return model
    check_backbone_fingerprint(data, model.backbone, config=config, source=folder)
    weights = folder / WEIGHTS_NAME
    if not weights.is_file():
        raise InputError(f"{WEIGHTS_NAME} is missing", source=folder)
    state = load_tensors(weights)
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
        if not t.is_floating_point():
            raise InputError(f"tensor {n} is {str(t.dtype).removeprefix('torch.')}, not floating point", source=weights)
        if not torch.isfinite(t).all():
            raise InputError(f"tensor {n} holds NaN or infinite values", source=weights)
    model.load_state_dict(state, strict=False)
    return model
