"""Qwen3-VL backbones: the real 4B architecture, a tiny one with the same classes, or a local
checkpoint folder. Nothing is ever downloaded.

Shapes: B batch, L sequence length, D text hidden size.
"""

from __future__ import annotations

import contextlib
import functools
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import torch

from rigtools.errors import InputError
from rigtools.resize import ResizeMode  # noqa: F401 - one definition, shared with episodes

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


SequenceForm = Literal["robometer", "short", "labelled"]
# anyview_base.json's "prompt" (how a pretrained tiny base encodes its text) -> the sequence form it is read with
BASE_PROMPT_FORMS: dict[str, SequenceForm] = {"bytes": "short", "bytes-labelled": "labelled"}


@dataclass(frozen=True)
class BackboneDefaults:
    """Settings a backbone is read with unless the user overrides them.

    Attributes:
        kind: ``builtin`` (tiny, qwen3-vl-4b) or the folder's kind (``folder_kind``).
        bin_centres: ``robometer`` (b / 9) for Robometer checkpoints, ``paper`` ((b + 0.5) / 10) else.
        sequence: ``robometer``: Robometer's progress prompt in Qwen's chat template with
            "Picture k: " before each frame (needs a tokenizer); ``short``: the short byte prompt;
            ``labelled``: the short byte prompt with "Frame k: " before each time step (a base
            pretrained with it records ``"prompt": "bytes-labelled"`` in anyview_base.json).
        resize: ``smart``: Qwen's smart_resize (aspect kept, sides multiples of 32, bicubic);
            ``square``: a plain stretch to the model's square input.
        image_size: the square input (px) a project base was pretrained at (its anyview_base.json
            ``image_size``: 128 for ``tiny-base``); None: ``AdapterConfig``'s default.
    """

    kind: str
    bin_centres: Literal["paper", "robometer"]
    sequence: SequenceForm
    resize: ResizeMode
    image_size: int | None = None


def backbone_defaults(backbone: str) -> BackboneDefaults:
    """How a backbone (``tiny``, ``qwen3-vl-4b``, a shipped name or a folder) is read by default."""
    folder = backbone_folder(backbone)
    if folder is None:
        return BackboneDefaults("builtin", "paper", "short", "square")
    kind = folder_kind(folder)
    if kind == "anyview-base":
        info = read_base_info(folder) or {}
        size = info.get("image_size")
        return BackboneDefaults(kind, "paper", BASE_PROMPT_FORMS.get(info.get("prompt"), "robometer"), "square",
                                size if isinstance(size, int) and size > 0 else None)
    if kind.startswith("robometer"):
        return BackboneDefaults(kind, "robometer", "robometer", "smart")
    return BackboneDefaults(kind, "paper", "robometer", "square")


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


def _read_json(path: Path) -> dict:
    import json

    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise InputError(f"is not JSON: {exc}", source=path) from None


def _qwen_config(path: Path):
    """The Qwen3-VL config of a folder: a plain HF ``config.json``, or LeRobot's Robometer config
    whose ``vlm_config`` / ``vlm_backbone_config`` holds it."""
    from transformers import Qwen3VLConfig

    raw = _read_json(path / "config.json")
    try:
        for key in ("vlm_config", "vlm_backbone_config"):
            if isinstance(raw.get(key), dict):
                return Qwen3VLConfig.from_dict(raw[key])
        return Qwen3VLConfig.from_pretrained(str(path), local_files_only=True)
    except Exception as exc:  # noqa: BLE001 - transformers raises many kinds
        raise InputError(f"config.json is not a Qwen3-VL config: {str(exc).splitlines()[0]}", source=path) from None


FolderKind = Literal["anyview-base", "robometer", "robometer-lerobot", "qwen3-vl"]
# Robometer settings this adapter reproduces: (setting, value it must have, what it means)
ROBOMETER_REQUIRED = (
    ("progress_loss_type", "discrete", "a 10-bin discrete progress head"),
    ("progress_discrete_bins", 10, "10 progress bins"),
    ("use_multi_image", True, "frames fed as separate images"),
    ("use_per_frame_progress_token", True, "a <|prog_token|> after every frame"),
)


def upstream_config_file(path: Path) -> Path | None:
    """Robometer's ``config.yaml``: beside the weights, or one folder up (where its training run
    writes it; ``robometer.utils.save`` looks in both places). A YAML file there counts only when
    it reads as Robometer's (a ``model`` section with its settings)."""
    import yaml

    for f in (path / "config.yaml", path.parent / "config.yaml"):
        if not f.is_file():
            continue
        try:
            doc = yaml.safe_load(f.read_text())
        except yaml.YAMLError:
            doc = None
        model = doc.get("model") if isinstance(doc, dict) else None
        if isinstance(model, dict) and ({"base_model_id", *(k for k, *_ in ROBOMETER_REQUIRED)} & set(model)):
            return f
        if f.parent == path and doc is None:
            raise InputError("is not YAML (Robometer's config.yaml expected beside the weights)", source=f)
    return None


def upstream_settings(path: Path) -> tuple[dict, Path | None]:
    """The Robometer settings of a folder, flat, and the file they came from.

    RBM's ``config.yaml`` nests them under ``model`` / ``data`` / ``loss``; LeRobot's
    ``config.json`` (``type: robometer``) holds them at the top level.
    """
    raw = _read_json(path / "config.json") if (path / "config.json").is_file() else {}
    if raw.get("type") == "robometer" or "vlm_config" in raw:
        keys = [k for k, *_ in ROBOMETER_REQUIRED] + ["base_model_id", "use_peft"]
        return {k: raw[k] for k in keys if k in raw}, path / "config.json"
    f = upstream_config_file(path)
    if f is None:
        return {}, None
    import yaml

    doc = yaml.safe_load(f.read_text())  # parsed and checked by upstream_config_file
    flat: dict = {}
    for section in ("loss", "data", "model"):  # model's own values win
        if isinstance(doc.get(section), dict):
            flat.update({k: v for k, v in doc[section].items() if not (isinstance(v, str) and v.startswith("${"))})
    return flat, f


def check_upstream_settings(settings: dict, source: Path | None) -> None:
    """Refuse a Robometer variant this adapter would read wrongly, naming the setting."""
    for key, want, meaning in ROBOMETER_REQUIRED:
        if key in settings and settings[key] != want:
            raise InputError(f"{key} is {settings[key]!r}; this adapter reads Robometer with {key}: {want!r} "
                             f"({meaning})", source=source, key=key)
    if settings.get("use_peft"):
        raise InputError("use_peft is true: the folder holds LoRA adapter weights, not a full model; merge them "
                         "into the base first (peft merge_and_unload, then save_pretrained)", source=source,
                         key="use_peft")
    base = settings.get("base_model_id")
    if base is not None and "Qwen3-VL" not in str(base):
        raise InputError(f"base_model_id is {base!r}; only Qwen3-VL backbones are supported", source=source,
                         key="base_model_id")


def folder_kind(path: Path) -> FolderKind:
    """What a local backbone folder is: a base model written by this project, Robometer's own
    checkpoint (RBM: ``model.*`` keys or a ``config.yaml``), LeRobot's Robometer port, or a
    plain Qwen3-VL folder."""
    if (path / BASE_INFO).is_file():
        return "anyview-base"
    raw = _read_json(path / "config.json") if (path / "config.json").is_file() else {}
    if raw.get("type") == "robometer" or "vlm_config" in raw:
        return "robometer-lerobot"
    if upstream_config_file(path) is not None or any(k.startswith("progress_head.") for k in tensor_names(path)):
        return "robometer"
    return "qwen3-vl"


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


def weight_files(path: Path) -> list[Path]:
    """The backbone's ``*.safetensors`` files (adapters and our head excluded); with a
    ``model.safetensors.index.json`` (a sharded ``save_pretrained``), exactly the shards it names."""
    index = path / "model.safetensors.index.json"
    if index.is_file():
        names = sorted(set(_read_json(index).get("weight_map", {}).values()))
        missing = [n for n in names if not (path / n).is_file()]
        if missing:
            raise InputError(f"shard {missing[0]} named by model.safetensors.index.json is missing", source=path)
        if names:
            return [path / n for n in names]
    return sorted(f for f in path.glob("*.safetensors")
                  if f.name not in ("adapter.safetensors", "adapter_model.safetensors", HEAD_WEIGHTS))


def unreadable_safetensors(f: Path, exc: Exception) -> InputError:
    """The one-line error for a safetensors file that cannot be read (truncated, not safetensors)."""
    said = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    return InputError(f"cannot read safetensors: {said}", source=f)


@contextlib.contextmanager
def open_safetensors(f: str | Path):
    """``safetensors.safe_open`` (headers read, tensors on demand) whose failures, on opening or on
    reading a tensor, are one ``InputError`` naming the file (``unreadable_safetensors``)."""
    from safetensors import safe_open

    try:
        with safe_open(str(f), framework="pt") as sf:
            yield sf
    except Exception as exc:  # noqa: BLE001 - safetensors raises several kinds
        raise unreadable_safetensors(Path(f), exc) from None


def load_tensors(f: str | Path) -> dict[str, torch.Tensor]:
    """All tensors of one safetensors file; an unreadable file is one ``InputError`` naming it."""
    from safetensors.torch import load_file

    try:
        return load_file(str(f))
    except Exception as exc:  # noqa: BLE001 - safetensors raises several kinds
        raise unreadable_safetensors(Path(f), exc) from None


def tensor_names(path: Path) -> list[str]:
    """Tensor names of a folder's weights (headers only, nothing loaded)."""
    names: list[str] = []
    for f in weight_files(path):
        with open_safetensors(f) as sf:
            names.extend(sf.keys())
    return names


def read_safetensors(path: Path) -> dict[str, torch.Tensor]:
    """All tensors of a folder's ``*.safetensors`` files (sharded or not), adapters excluded."""
    files = weight_files(path)
    if not files:
        raise InputError("has no *.safetensors weights", source=path)
    state: dict[str, torch.Tensor] = {}
    for f in files:
        state.update(load_tensors(f))
    return state


EMBED = "language_model.embed_tokens.weight"


def restore_tied_embedding(state: dict, prefix: str, config) -> str | None:
    """Put back the input embedding of a tied checkpoint saved under ``lm_head`` only.

    ``safetensors.torch.save_model`` (LeRobot's save) keeps one name per shared tensor: for a
    Qwen3VLForConditionalGeneration with tied embeddings under ``model.`` that is
    ``model.lm_head.weight`` (first alphabetically), not
    ``model.model.language_model.embed_tokens.weight``. Returns the key used, or None.
    """
    if prefix + EMBED in state:
        return None
    tied = bool(getattr(config, "tie_word_embeddings", False)
                or getattr(config.text_config, "tie_word_embeddings", False))
    owner = prefix[: -len("model.")] if prefix.endswith("model.") else prefix
    head = owner + "lm_head.weight"
    if tied and head in state:
        state[prefix + EMBED] = state[head]
        return head
    return None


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
    kind = folder_kind(path)
    if kind.startswith("robometer"):
        check_upstream_settings(*upstream_settings(path))
    state = read_safetensors(path)
    try:
        prefix = backbone_prefix(state)
    except ValueError as exc:
        raise InputError(f"weights hold no Qwen3-VL backbone ({exc})", source=path) from None
    restore_tied_embedding(state, prefix, config)
    embed = state.get(prefix + EMBED)
    if embed is not None and embed.ndim == 2 and embed.shape[0] != config.text_config.vocab_size:
        # the embedding defines the vocabulary: a resize_token_embeddings (Robometer's five tokens)
        # whose config.json still carries the base model's vocab_size
        config.text_config.vocab_size = int(embed.shape[0])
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
    return model, folder_token_ids(path, config)


def folder_token_ids(path: Path, config) -> TokenIds:
    """Structural token ids of a checkpoint folder that is not a project base model.

    From the folder's tokenizer when it has one. Without one (neither upstream folder ships a
    tokenizer), Robometer's five tokens are the last rows of the resized vocabulary
    (``len(base tokenizer) + 5``: ``<|prog_token|>`` = 151673 for Qwen3-VL-4B's 151674), and the
    padding id is Qwen's ``<|endoftext|>`` (151643) when the vocabulary holds it.
    """
    progress, pad = None, None
    tok = load_tokenizer(path)
    if tok is not None:
        progress = tok.convert_tokens_to_ids("<|prog_token|>")
        if progress == tok.unk_token_id:
            progress = None
        pad = tok.pad_token_id
    vocab = config.text_config.vocab_size
    if progress is None:
        progress = vocab - 1
    if pad is None:
        pad = 151643 if vocab > 151643 else 0
    return TokenIds(config.vision_start_token_id, config.vision_end_token_id, config.image_token_id, int(progress),
                    int(pad))


TOKENIZER_FILES = ("tokenizer.json", "tokenizer_config.json", "vocab.json")
# what a tokenizer folder holds (copied into an adapter checkpoint by ``model init --tokenizer``)
TOKENIZER_COPY = frozenset(TOKENIZER_FILES + ("merges.txt", "special_tokens_map.json", "added_tokens.json",
                                               "chat_template.json", "chat_template.jinja"))


def has_tokenizer(path: Path) -> bool:
    return any((Path(path) / f).is_file() for f in TOKENIZER_FILES)


def load_tokenizer(path: str | Path):
    """The tokenizer of a local folder with Robometer's five special tokens added (as Robometer
    and LeRobot add them at run time, in that order), or None when the folder has none."""
    path = Path(path)
    if not has_tokenizer(path):
        return None
    return _cached_tokenizer(str(path.resolve()))


@functools.lru_cache(maxsize=4)
def _cached_tokenizer(path: str):
    from transformers import AutoTokenizer

    try:
        tok = AutoTokenizer.from_pretrained(path, local_files_only=True)
    except Exception as exc:  # noqa: BLE001 - tokenizers raise many kinds
        raise InputError(f"cannot load the tokenizer: {str(exc).splitlines()[0]}", source=path) from None
    missing = [t for t in ROBOMETER_TOKENS if t not in tok.get_vocab()]
    for t in missing:  # one at a time, in order, like Robometer's setup and LeRobot's processor
        tok.add_special_tokens({"additional_special_tokens": [t]})
    if tok.pad_token is None:
        tok.pad_token = tok.eos_token
    return tok


def _tensor_shapes(path: Path, pattern: str) -> dict[str, tuple[int, ...]]:
    """Shapes of the tensors whose names match ``pattern`` (a regex), read from headers only."""
    import re

    rx = re.compile(pattern)
    out: dict[str, tuple[int, ...]] = {}
    for f in weight_files(path):
        with open_safetensors(f) as sf:
            for k in sf.keys():
                if rx.search(k):
                    out[k] = tuple(sf.get_slice(k).get_shape())
    return out


LAYOUTS = {"": "bare Qwen3VLModel", "model.": "Qwen3VLModel as .model (Robometer's RBM) or a "
           "Qwen3VLForConditionalGeneration", "model.model.": "Qwen3VLForConditionalGeneration inside .model "
           "(LeRobot's Robometer port)"}


def describe_folder(path: str | Path) -> dict:  # noqa: C901 - one report, read top to bottom
    """What a backbone folder is and how it will be read, from its config and tensor headers
    only (no weights loaded): kind, layout, tied embedding, head, tokenizer, Robometer settings
    and the defaults (``backbone_defaults``). Raises InputError when it is no checkpoint."""
    path = Path(path)
    if not path.is_dir():
        raise InputError("is not a folder", source=path)
    if not (path / "config.json").is_file():
        raise InputError("is not a checkpoint folder (no config.json, no adapter_config.json)", source=path)
    config = _qwen_config(path)
    names = tensor_names(path)
    if not names:
        raise InputError("has no *.safetensors weights", source=path)
    try:
        prefix = backbone_prefix(names)
    except ValueError as exc:
        raise InputError(f"weights hold no Qwen3-VL backbone ({exc})", source=path) from None
    kind = folder_kind(path)
    info: dict = {"folder": str(path), "kind": kind, "prefix": prefix, "layout": LAYOUTS.get(prefix, "other"),
                  "weight_files": [f.name for f in weight_files(path)], "vocab_size": config.text_config.vocab_size}
    tied = None if prefix + EMBED in set(names) else restore_tied_embedding({k: None for k in names}, prefix, config)
    info["embedding"] = "stored" if prefix + EMBED in set(names) else (
        f"tied: restored from {tied}" if tied else "MISSING (not tied, no lm_head)")
    rows = _tensor_shapes(path, "^" + re.escape(tied or prefix + EMBED) + "$")
    mismatch = None
    if rows:
        shape = next(iter(rows.values()))
        config.text_config.vocab_size = info["vocab_size"] = int(shape[0])
        if len(shape) == 2 and int(shape[1]) != config.text_config.hidden_size:
            # a config.json that is not the weights' (e.g. {}: Qwen3-VL's defaults) cannot build them
            mismatch = (f"config.json's text hidden_size {config.text_config.hidden_size} is not the weights' "
                        f"{int(shape[1])}")
    shapes = _tensor_shapes(path, r"(?:^|\.)progress_head\.\d+\.weight$")
    own = path / HEAD_WEIGHTS
    if own.is_file():
        info["head"] = f"{HEAD_WEIGHTS} (this project's)"
    elif shapes:
        last = shapes[max(shapes, key=lambda k: int(k.rsplit(".", 2)[-2]))]
        info["head"] = (f"Robometer progress_head, {last[0]} bins" if last[0] > 1
                        else "Robometer progress_head, continuous (1 output): not supported")
    else:
        info["head"] = "none (a new head is initialised)"
    d = backbone_defaults(str(path))
    if has_tokenizer(path):
        info["tokenizer"] = "present"
    elif d.sequence in ("short", "labelled"):
        info["tokenizer"] = f"absent (not needed: the {d.sequence} byte prompt)"
    else:
        info["tokenizer"] = "absent: give predict --tokenizer DIR or model init --tokenizer DIR"
    settings, source = upstream_settings(path) if kind.startswith("robometer") else ({}, None)
    if source is not None:
        info["upstream_settings"] = {"file": str(source), **settings}
    try:
        if kind.startswith("robometer"):
            check_upstream_settings(settings, source)
        if mismatch is not None:
            raise InputError(mismatch, source=path / "config.json")
        info["usable"] = True
    except InputError as exc:
        info["usable"], info["refused"] = False, str(exc)
    if kind == "anyview-base":
        t = (read_base_info(path) or {})["token_ids"]
        ids = TokenIds(int(t["vision_start"]), int(t["vision_end"]), int(t["image_pad"]), int(t["progress"]),
                       int(t["pad"]))
    else:
        ids = folder_token_ids(path, config)
    info["token_ids"] = {"vision_start": ids.vision_start, "vision_end": ids.vision_end, "image_pad": ids.image_pad,
                         "progress": ids.progress, "pad": ids.pad}
    info["will_use"] = {
        "bin_centres": "robometer (b / 9)" if d.bin_centres == "robometer" else "paper ((b + 0.5) / 10)",
        "sequence": ("robometer: <|im_start|>user\\n{prompt}Picture 1: <|vision_start|>...<|vision_end|><|prog_token|>"
                     "Picture 2: ..." if d.sequence == "robometer" else "short byte prompt"),
        "resize": ("smart: Qwen smart_resize (aspect kept, sides multiples of 32, PIL bicubic)" if d.resize == "smart"
                   else "square: stretched to the checkpoint's image_size"),
    }
    return info
