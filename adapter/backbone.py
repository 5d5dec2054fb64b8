"""Qwen3-VL backbones: the real 4B architecture, a tiny one with the same classes, or a local
checkpoint folder. Nothing is ever downloaded.

Shapes: B batch, L sequence length, D text hidden size.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import torch

from rigtools.errors import InputError

BackboneKind = Literal["tiny", "qwen3-vl-4b"]
# Robometer's special tokens, appended after the base vocabulary in its checkpoints
ROBOMETER_TOKENS = ("<|split_token|>", "<|reward_token|>", "<|pref_token|>", "<|sim_token|>", "<|prog_token|>")


@dataclass(frozen=True)
class TokenIds:
    """Ids of the structural tokens of the sequence."""

    vision_start: int
    vision_end: int
    image_pad: int
    progress: int
    pad: int


def qwen3_vl_4b_config():
    """Qwen3-VL-4B's architecture (values from its published config; see NOTES.md)."""
    from transformers import Qwen3VLConfig

    text = dict(vocab_size=151936, hidden_size=2560, intermediate_size=9728, num_hidden_layers=36,
                num_attention_heads=32, num_key_value_heads=8, head_dim=128, hidden_act="silu",
                max_position_embeddings=262144, rms_norm_eps=1e-6, tie_word_embeddings=True,
                rope_parameters={"rope_type": "default", "rope_theta": 5_000_000.0, "mrope_section": [24, 20, 20],
                                 "mrope_interleaved": True})
    vision = dict(depth=24, hidden_size=1024, intermediate_size=4096, num_heads=16, patch_size=16,
                  spatial_merge_size=2, temporal_patch_size=2, out_hidden_size=2560, num_position_embeddings=2304,
                  deepstack_visual_indexes=[5, 11, 17], hidden_act="gelu_pytorch_tanh", in_channels=3)
    return Qwen3VLConfig(text_config=text, vision_config=vision, image_token_id=151655, video_token_id=151656,
                         vision_start_token_id=151652, vision_end_token_id=151653, tie_word_embeddings=True)


TINY_VOCAB = 512
TINY_IDS = TokenIds(vision_start=500, vision_end=501, image_pad=502, progress=508, pad=511)


def tiny_config():
    """A 4-layer Qwen3-VL (text hidden 256, vision depth 3 / hidden 128) for tests and CPU work."""
    from transformers import Qwen3VLConfig

    text = dict(vocab_size=TINY_VOCAB, hidden_size=256, intermediate_size=512, num_hidden_layers=4,
                num_attention_heads=4, num_key_value_heads=2, head_dim=64, hidden_act="silu",
                max_position_embeddings=8192, rms_norm_eps=1e-6, tie_word_embeddings=True,
                rope_parameters={"rope_type": "default", "rope_theta": 10000.0, "mrope_section": [12, 10, 10],
                                 "mrope_interleaved": True})
    vision = dict(depth=3, hidden_size=128, intermediate_size=256, num_heads=4, patch_size=16, spatial_merge_size=2,
                  temporal_patch_size=2, out_hidden_size=256, num_position_embeddings=256,
                  deepstack_visual_indexes=[1], hidden_act="gelu_pytorch_tanh", in_channels=3)
    return Qwen3VLConfig(text_config=text, vision_config=vision, image_token_id=TINY_IDS.image_pad,
                         video_token_id=503, vision_start_token_id=TINY_IDS.vision_start,
                         vision_end_token_id=TINY_IDS.vision_end, tie_word_embeddings=True)


def build_backbone(kind: str, *, seed: int = 0, meta: bool = False, dtype: torch.dtype = torch.float32):
    """The Qwen3VLModel and its structural token ids.

    Args:
        kind: ``tiny``, ``qwen3-vl-4b`` (random weights, or on the meta device with ``meta``), or
            a path to a local Hugging Face checkpoint folder (Robometer or Qwen3-VL layout).
        seed: initialisation seed for random weights.
        meta: build on the meta device (no memory; for parameter counts).
        dtype: parameter dtype.

    Returns:
        (model, TokenIds).
    """
    from transformers import Qwen3VLModel

    if kind in ("tiny", "qwen3-vl-4b"):
        config = tiny_config() if kind == "tiny" else qwen3_vl_4b_config()
        config.text_config._attn_implementation = "eager"
        config._attn_implementation = "eager"
        if meta:
            with torch.device("meta"):
                model = Qwen3VLModel(config)
        else:
            torch.manual_seed(seed)
            model = Qwen3VLModel(config).to(dtype)
        # Robometer appends its five special tokens after Qwen3's 151,669: <|prog_token|> is 151,673
        ids = TINY_IDS if kind == "tiny" else TokenIds(151652, 151653, 151655, 151673, 151643)
        return model, ids
    return load_local_backbone(backbone_folder(kind), dtype=dtype)


BASE_INFO = "anyview_base.json"
HEAD_WEIGHTS = "progress_head.safetensors"
# The shipped base reward model (tiny Qwen3-VL pretrained by scripts/pretrain_base.py), by name.
SHIPPED = {"tiny-base": Path(__file__).resolve().parent / "data" / "tiny-base"}


def backbone_folder(kind: str) -> Path | None:
    """The folder of a local backbone (a shipped name or a path); None for random architectures."""
    if kind in ("tiny", "qwen3-vl-4b"):
        return None
    if kind in SHIPPED:
        if not (SHIPPED[kind] / "config.json").is_file():
            raise InputError(f"the shipped base model '{kind}' is missing; rebuild it with scripts/pretrain_base.py",
                             source=SHIPPED[kind])
        return SHIPPED[kind]
    return Path(kind)


def read_base_info(path: str | Path) -> dict | None:
    """``anyview_base.json`` of a project base model folder (token ids, prompt encoding), or None."""
    import json

    f = Path(path) / BASE_INFO
    if not f.is_file():
        return None
    try:
        info = json.loads(f.read_text())
    except json.JSONDecodeError as exc:
        raise InputError(f"invalid JSON: {exc}", source=f) from None
    if info.get("format") != "anyview-base-1" or "token_ids" not in info:
        raise InputError("is not an anyview base-model description (format anyview-base-1)", source=f)
    return info


def _qwen_config(path: Path):
    """The Qwen3-VL config of a folder: a plain HF ``config.json``, or LeRobot's Robometer config
    whose ``vlm_config`` / ``vlm_backbone_config`` holds it."""
    import json

    from transformers import Qwen3VLConfig

    try:
        raw = json.loads((path / "config.json").read_text())
    except json.JSONDecodeError as exc:
        raise InputError(f"config.json is not JSON: {exc}", source=path) from None
    try:
        for key in ("vlm_config", "vlm_backbone_config"):
            if isinstance(raw.get(key), dict):
                return Qwen3VLConfig.from_dict(raw[key])
        return Qwen3VLConfig.from_pretrained(str(path), local_files_only=True)
    except Exception as exc:  # noqa: BLE001 - transformers raises many kinds
        raise InputError(f"config.json is not a Qwen3-VL config: {str(exc).splitlines()[0]}", source=path) from None


def backbone_prefix(keys) -> str:
    """The prefix before ``language_model.`` / ``visual.`` in a checkpoint's keys.

    ``""`` for a bare Qwen3VLModel, ``"model."`` for Robometer's RBM (``self.model =
    Qwen3VLModel``) and for a Qwen3VLForConditionalGeneration, ``"model.model."`` for LeRobot's
    Robometer port (a ForConditionalGeneration inside ``self.model``).
    """
    from collections import Counter

    seen: Counter = Counter()
    for k in keys:
        for part in ("language_model.", "visual."):
            i = k.find(part)
            if i >= 0 and (i == 0 or k[i - 1] == "."):
                seen[k[:i]] += 1
                break
    if not seen:
        raise ValueError("no language_model.* or visual.* tensors")
    return seen.most_common(1)[0][0]


def read_safetensors(path: Path) -> dict[str, torch.Tensor]:
    """All tensors of a folder's ``*.safetensors`` files (sharded or not), adapters excluded."""
    from safetensors.torch import load_file

    files = sorted(f for f in path.glob("*.safetensors")
                   if f.name not in ("adapter.safetensors", "adapter_model.safetensors", HEAD_WEIGHTS))
    if not files:
        raise InputError("has no *.safetensors weights", source=path)
    state: dict[str, torch.Tensor] = {}
    for f in files:
        try:
            state.update(load_file(str(f)))
        except Exception as exc:  # noqa: BLE001 - safetensors raises several kinds
            raise InputError(f"cannot read safetensors: {str(exc).splitlines()[0]}", source=f) from None
    return state


def load_local_backbone(path: Path, *, dtype: torch.dtype = torch.float32):
    """A local checkpoint folder (config.json + safetensors, optionally a tokenizer).

    Accepts a bare Qwen3-VL model, a Qwen3VLForConditionalGeneration, Robometer's own layout
    (``model.*`` backbone keys, heads beside them) and LeRobot's Robometer port
    (``model.model.*``); the backbone's tensors are found by their prefix (``backbone_prefix``)
    and loaded strictly. The progress token id comes from the tokenizer when present
    (``<|prog_token|>``, Robometer's fifth added token).
    """
    from transformers import Qwen3VLModel

    if not (path / "config.json").is_file():
        raise InputError("not a checkpoint folder (no config.json)", source=path)
    config = _qwen_config(path)
    config._attn_implementation = "eager"
    config.text_config._attn_implementation = "eager"
    state = read_safetensors(path)
    try:
        prefix = backbone_prefix(state)
    except ValueError as exc:
        raise InputError(f"weights hold no Qwen3-VL backbone ({exc})", source=path) from None
    sub = {k[len(prefix):]: v for k, v in state.items()
           if k.startswith(prefix) and k[len(prefix):].split(".", 1)[0] in ("language_model", "visual")}
    try:
        from transformers.initialization import no_init_weights
    except ImportError:  # pragma: no cover - older transformers
        from transformers.modeling_utils import no_init_weights
    with no_init_weights():  # every tensor is overwritten below; buffers (rotary) are still built
        model = Qwen3VLModel(config).to(dtype)
    expected = model.state_dict()
    missing = sorted(set(expected) - set(sub))
    if missing:
        raise InputError(f"backbone weights lack {len(missing)} tensors (e.g. {prefix}{missing[0]})", source=path)
    for k, t in expected.items():
        if tuple(sub[k].shape) != tuple(t.shape):
            raise InputError(f"tensor {prefix}{k} has shape {tuple(sub[k].shape)}, the config needs {tuple(t.shape)}",
                             source=path)
    model.load_state_dict({k: sub[k].to(dtype) for k in expected}, strict=True)
    del state, sub
    base = read_base_info(path)
    if base is not None:  # a base model written by this project (scripts/pretrain_base.py)
        t = base["token_ids"]
        return model, TokenIds(int(t["vision_start"]), int(t["vision_end"]), int(t["image_pad"]), int(t["progress"]),
                               int(t["pad"]))
    progress = None
    try:
        from transformers import AutoTokenizer
        tok = AutoTokenizer.from_pretrained(str(path), local_files_only=True)
        progress = tok.convert_tokens_to_ids("<|prog_token|>")
        pad = tok.pad_token_id if tok.pad_token_id is not None else 0
    except Exception:  # noqa: BLE001 - no tokenizer files: fall back to Robometer's layout
        pad = 151643
    if progress is None or progress == getattr(config, "unk_token_id", -1):
        progress = config.text_config.vocab_size - 1
    return model, TokenIds(config.vision_start_token_id, config.vision_end_token_id, config.image_token_id,
                           int(progress), int(pad))
