"""AnyviewMeter: a Qwen3-VL reward model with LoRA, ray conditioning and synchronous block
attention, predicting per-frame progress from one or several calibrated views.

Shapes: B clips, T time steps, V views, N tokens per frame (64 at 256 x 256), H x W the model
input, D the text hidden size, K = 10 progress bins.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import asdict, dataclass
from typing import Literal, get_args

import torch
from torch import nn

from rigtools.errors import InputError
from rigtools.rays import TOKEN_STRIDE_PX

from .backbone import build_backbone
from .geometry import QKRayAdapter, RayEncoder, register_attention
from .sequence import AttentionMode, additive_mask, attention_allowed, block_mask_from_allowed, input_ids

Geometry = Literal["none", "patch", "qk", "patch+qk"]
N_BINS = 10
QK_GAIN_LR_SCALE = 10.0    # learning rate of the Q/K gains alpha over the geometry rate (parameter_groups)
LORA_TARGETS = r".*language_model\.layers\.\d+\.(self_attn\.(q|k|v|o)_proj|mlp\.(gate|up|down)_proj)"


def bin_centres(convention: Literal["paper", "robometer"]) -> torch.Tensor:
    """(K,) bin centres: the paper's (b + 0.5) / 10, or Robometer's linspace(0, 1, 10) = b / 9."""
    b = torch.arange(N_BINS, dtype=torch.float32)
    if convention == "paper":
        return (b + 0.5) / N_BINS
    if convention == "robometer":
        return b / (N_BINS - 1)
    raise ValueError(f"bin centres must be paper or robometer, got {convention!r}")


@dataclass(frozen=True)
class AdapterConfig:
    """Everything that defines an AnyviewMeter model (saved beside its weights as JSON).

    Attributes:
        backbone: ``tiny``, ``tiny-base`` (the shipped base model), ``qwen3-vl-4b`` or a local
            checkpoint folder.
        geometry: ray paths: none, patch (visual tokens), qk (attention) or both.
        attention: ``causal`` (Robometer), ``block``, ``block+self-readout``.
        readout: progress from the ``last`` view's token, or the ``mean`` over views.
        qk_layers: decoder layers with Q/K adapters (default 27, 31, 35 for 36 layers; the last
            two for smaller backbones).
        bin_centres: ``paper`` or ``robometer``; None: the backbone's own (``robometer`` for a
            Robometer checkpoint, ``paper`` otherwise; ``adapter.backbone.backbone_defaults``).
        ray_offset_scale: the patch ray encoder's output is multiplied by this before it is added
            to the visual tokens (1: the encoder as it was; checkpoints without the setting read 1).
            Below 1 its offsets grow more slowly relative to the visual features: at 0.1 the demo's
            P1 no longer failed to learn in some seeds (bench/RESULTS.md, "rays in the demo").
        inner_attention: the attention kernel under the Q/K adapters: ``sdpa`` with the dense
            additive mask, ``eager``, or ``flex_attention`` with a BlockMask of the same visibility
            (GPU training; on CPU inference only, compiled).
    """

    backbone: str = "tiny"
    geometry: Geometry = "none"
    attention: AttentionMode = "causal"
    readout: Literal["last", "mean"] = "last"
    qk_layers: tuple[int, ...] | None = None
    bin_centres: Literal["paper", "robometer"] | None = None
    ray_hidden: int | None = None        # default D / 2 (1280 for the 4B: 5.02M geometry parameters)
    ray_offset_scale: float = 1.0
    image_size: int = 256
    lora_rank: int = 32
    lora_alpha: int = 32
    lora_dropout: float = 0.05
    use_lora: bool = True
    inner_attention: Literal["sdpa", "eager", "flex_attention"] = "sdpa"
    image_mean: float = 0.5
    image_std: float = 0.5
    seed: int = 0

    def __post_init__(self):
        # a checkpoint's JSON reaches here unchecked: a wrong choice or size would otherwise surface
        # as a traceback deep in the model, or not at all (an unknown readout read as "mean")
        choices = {"geometry": get_args(Geometry), "attention": get_args(AttentionMode), "readout": ("last", "mean"),
                   "bin_centres": (None, "paper", "robometer"), "inner_attention": ("sdpa", "eager", "flex_attention")}
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {', '.join(map(str, allowed))}, got {getattr(self, name)!r}")
        is_int = lambda v: isinstance(v, int) and not isinstance(v, bool)  # noqa: E731
        is_num = lambda v: isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)  # noqa: E731
        if not isinstance(self.backbone, str):
            raise ValueError(f"backbone must be a name or a folder, got {self.backbone!r}")
        if not (is_int(self.image_size) and self.image_size > 0 and self.image_size % TOKEN_STRIDE_PX == 0):
            raise ValueError(f"image_size must be a positive multiple of {TOKEN_STRIDE_PX} px, got {self.image_size!r}")
        for name in ("lora_rank", "lora_alpha"):
            if not (is_int(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"{name} must be a positive integer, got {getattr(self, name)!r}")
        if not (is_int(self.seed) and is_int(self.ray_hidden or 1) and (self.ray_hidden or 1) > 0):
            raise ValueError(f"seed and ray_hidden must be integers (ray_hidden positive), got {self.seed!r}, "
                             f"{self.ray_hidden!r}")
        if not (is_num(self.lora_dropout) and 0 <= self.lora_dropout < 1):
            raise ValueError(f"lora_dropout must be in [0, 1), got {self.lora_dropout!r}")
        if not (is_num(self.ray_offset_scale) and self.ray_offset_scale > 0):
            raise ValueError(f"ray_offset_scale must be a positive number, got {self.ray_offset_scale!r}")
        if not (is_num(self.image_mean) and is_num(self.image_std) and self.image_std > 0):
            raise ValueError(f"image_mean and image_std must be numbers, image_std positive, got {self.image_mean!r}, "
                             f"{self.image_std!r}")
        if not isinstance(self.use_lora, bool):
            raise ValueError(f"use_lora must be true or false, got {self.use_lora!r}")
        if self.qk_layers is not None and not (isinstance(self.qk_layers, (tuple, list))
                                               and all(is_int(i) and i >= 0 for i in self.qk_layers)):
            raise ValueError(f"qk_layers must be layer indices, got {self.qk_layers!r}")

    def to_dict(self) -> dict:
        return asdict(self)


def default_image_size(backbone: str) -> int:
    """The square input (px) ``backbone`` is read at unless one is given: a project base's pretraining
    size (its anyview_base.json ``image_size``: 128 for tiny-base), else ``AdapterConfig``'s."""
    from .backbone import backbone_defaults

    return backbone_defaults(backbone).image_size or AdapterConfig.image_size


class ProgressHead(nn.Module):
    """Robometer's head: Linear(D, D/2) -> LayerNorm -> GELU -> Dropout -> Linear(D/2, K)."""

    def __init__(self, d_model: int, dropout: float = 0.1):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(d_model, d_model // 2), nn.LayerNorm(d_model // 2), nn.GELU(),
                                 nn.Dropout(dropout), nn.Linear(d_model // 2, N_BINS))

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        return self.net(h)


def patchify(images: torch.Tensor, *, patch: int = 16, merge: int = 2, temporal: int = 2) -> torch.Tensor:
    """Images (n, 3, H, W) -> Qwen-VL patch rows (n * H/patch * W/patch, 3 * temporal * patch^2).

    The row order is Qwen2-VL's image processor's: merge groups of 2 x 2 neighbouring patches,
    groups row-major, so the merged tokens follow the token grid (row i, column j).
    """
    n, C, H, W = images.shape
    gh, gw = H // patch, W // patch
    x = images[:, None].expand(n, temporal, C, H, W)                  # a still image fills both slots
    x = x.reshape(n, temporal, C, gh // merge, merge, patch, gw // merge, merge, patch)
    x = x.permute(0, 3, 6, 4, 7, 2, 1, 5, 8)                          # (n, gh/m, gw/m, m, m, C, t, p, p)
    return x.reshape(n * gh * gw, C * temporal * patch * patch)


class AnyviewMeter(nn.Module):
    """The model. ``forward`` takes frames, rays and prompts; returns progress per step."""

    def __init__(self, config: AdapterConfig, *, meta: bool = False):
        super().__init__()
        self.config = config
        backbone, ids = build_backbone(config.backbone, seed=config.seed, meta=meta)
        self.token_ids = ids
        tc = backbone.config.text_config
        self.d_model = tc.hidden_size
        n_layers = tc.num_hidden_layers
        self._use_attention(backbone, config.inner_attention)
        if config.use_lora:
            from peft import LoraConfig, inject_adapter_in_model
            lora = LoraConfig(r=config.lora_rank, lora_alpha=config.lora_alpha, lora_dropout=config.lora_dropout,
                              target_modules=LORA_TARGETS, bias="none")
            torch.manual_seed(config.seed)
            backbone = inject_adapter_in_model(lora, backbone)
        for name, p in backbone.named_parameters():
            p.requires_grad = "lora_" in name
        self.backbone = backbone
        vc = backbone.config.vision_config
        # the tower's patch and merge may differ (a finer patch, a larger merge) as long as one merged
        # token still covers TOKEN_STRIDE_PX: the rays (rigtools.rays) and the layout assume that stride
        self.patch_px, self.merge = int(vc.patch_size), int(vc.spatial_merge_size)
        if self.patch_px * self.merge != TOKEN_STRIDE_PX:
            raise ValueError(f"vision tower patch {self.patch_px} x merge {self.merge} must cover the token stride "
                             f"{TOKEN_STRIDE_PX} px")
        dev = "meta" if meta else None
        with torch.device(dev) if dev else contextlib.nullcontext():
            torch.manual_seed(config.seed + 1)
            self.head = ProgressHead(self.d_model)
            if not meta:
                self._load_pretrained_head()
            self.ray_encoder = (RayEncoder(self.d_model, config.ray_hidden or self.d_model // 2,
                                           scale=config.ray_offset_scale) if "patch" in config.geometry else None)
            layers = config.qk_layers
            if layers is None:
                layers = (27, 31, 35) if n_layers == 36 else tuple(range(max(0, n_layers - 2), n_layers))
            if "qk" in config.geometry:
                self.qk = nn.ModuleDict({str(i): QKRayAdapter(tc.num_attention_heads, tc.num_key_value_heads,
                                                              tc.head_dim, seed=config.seed + i) for i in layers})
            else:
                self.qk = None
        from .backbone import backbone_defaults
        self.bin_convention = config.bin_centres or backbone_defaults(config.backbone).bin_centres
        self.register_buffer("centres", bin_centres(self.bin_convention), persistent=False)

    def _use_attention(self, backbone, inner: str) -> None:
        self.attn_name = register_attention(inner)
        backbone.config.text_config._attn_implementation = self.attn_name
        backbone.language_model.config._attn_implementation = self.attn_name
        for layer in backbone.language_model.layers:
            layer.self_attn.config._attn_implementation = self.attn_name

    def set_inner_attention(self, inner: Literal["sdpa", "eager", "flex_attention"]) -> None:
        """Switch the attention kernel in place (same weights, same visibility)."""
        from dataclasses import replace

        self.config = replace(self.config, inner_attention=inner)
        self._use_attention(self.backbone, inner)

    def _load_pretrained_head(self) -> None:
        """A local backbone folder may carry its progress head: ``progress_head.safetensors``
        (this project's base models) or Robometer's ``progress_head.{0,1,4}.*`` tensors beside
        the backbone (its head is the same Linear-LayerNorm-GELU-Dropout-Linear stack)."""
        import re

        from .backbone import HEAD_WEIGHTS, backbone_folder, open_safetensors

        folder = backbone_folder(self.config.backbone)
        if folder is None:
            return
        state = {}
        own = folder / HEAD_WEIGHTS
        files = [own] if own.is_file() else sorted(folder.glob("*.safetensors"))
        pattern = re.compile(r"(?:^|\.)progress_head\.(\d+)\.(weight|bias)$")
        for f in files:
            with open_safetensors(f) as sf:
                for key in sf.keys():
                    if f == own:
                        state[key] = sf.get_tensor(key)
                    elif (m := pattern.search(key)) is not None:
                        state[f"net.{m.group(1)}.{m.group(2)}"] = sf.get_tensor(key)
        if not state:
            return
        expected = self.head.state_dict()
        bad = sorted(set(expected) ^ set(state)) or [k for k in expected if state[k].shape != expected[k].shape]
        if bad:
            raise InputError(f"progress-head weights do not match Robometer's head (e.g. {bad[0]})", source=folder)
        self.head.load_state_dict({k: v.float() for k, v in state.items()})

    # -- parameter bookkeeping ------------------------------------------------------------------
    def parameter_counts(self) -> dict[str, int]:
        """Trainable parameters by group (integers)."""
        lora = sum(p.numel() for n, p in self.backbone.named_parameters() if "lora_" in n)
        head = sum(p.numel() for p in self.head.parameters())
        geo = sum(p.numel() for m in (self.ray_encoder, self.qk) if m is not None for p in m.parameters())
        trainable = sum(p.numel() for p in self.parameters() if p.requires_grad)
        frozen = sum(p.numel() for p in self.parameters() if not p.requires_grad)
        return {"lora": lora, "head": head, "geometry": geo, "trainable": trainable, "frozen": frozen}

    def geometry_norms(self) -> dict[str, float]:
        """How far the zero-initialised geometry has moved: both are 0 at initialisation.

        Returns:
            ``patch_out_norm``: Frobenius norm of the ray encoder's output layer (weight and bias),
            ``qk_alpha_abs``: mean |alpha| over the Q/K adapters' layers; NaN for a path the model
            does not have.
        """
        out = {"patch_out_norm": float("nan"), "qk_alpha_abs": float("nan")}
        with torch.no_grad():
            if self.ray_encoder is not None:
                last = self.ray_encoder.net[-1]
                out["patch_out_norm"] = float(torch.sqrt(last.weight.float().square().sum()
                                                         + last.bias.float().square().sum()))
            if self.qk is not None:
                out["qk_alpha_abs"] = float(torch.stack([a.alpha.float().abs().squeeze() for a in self.qk.values()])
                                            .mean())
        return out

    def parameter_groups(self, *, lr_lora_head: float = 2e-5, lr_geometry: float = 3e-4,
                         qk_gain_lr_scale: float = QK_GAIN_LR_SCALE) -> list[dict]:
        """AdamW groups: LoRA and head at one rate, geometry at another (the paper's settings), and
        the Q/K adapters' gains ``alpha`` at ``qk_gain_lr_scale`` times the geometry rate, without
        weight decay.

        ``alpha`` starts at 0 and gates everything else in its adapter (its projections get no
        gradient while it is 0), and Adam moves a scalar by about its learning rate per step: at
        the geometry rate it stays near 0 for hundreds of steps, and in a short run the Q/K path
        reaches the prediction late or not at all (the positive controls in bench/RESULTS.md).
        """
        gains = [a.alpha for a in self.qk.values()] if self.qk is not None else []
        gain_ids = {id(p) for p in gains}
        geo = [p for m in (self.ray_encoder, self.qk) if m is not None for p in m.parameters() if id(p) not in gain_ids]
        base = [p for n, p in self.backbone.named_parameters() if p.requires_grad] + list(self.head.parameters())
        groups = [{"params": base, "lr": lr_lora_head, "name": "lora+head"}]
        if geo:
            groups.append({"params": geo, "lr": lr_geometry, "name": "geometry"})
        if gains:
            groups.append({"params": gains, "lr": lr_geometry * qk_gain_lr_scale, "weight_decay": 0.0,
                           "name": "qk-gain"})
        return groups

    # -- inputs -------------------------------------------------------------------------------
    def _pixels(self, frames: torch.Tensor) -> torch.Tensor:
        """(n, 3, H, W) in [0, 1] -> normalised Qwen patch rows."""
        x = (frames - self.config.image_mean) / self.config.image_std
        return patchify(x, patch=self.patch_px, merge=self.merge)

    def image_grid(self, n: int, H: int, W: int, *, device=None) -> torch.Tensor:
        """(n, 3) Qwen-VL image grids (t, h, w in patches) of n images of H x W."""
        return torch.tensor([[1, H // self.patch_px, W // self.patch_px]] * n, device=device)

    def visual_features(self, pixel_values: torch.Tensor, grid: torch.Tensor, rays: torch.Tensor | None):
        """Merged visual tokens of n images, with the ray encoder's offsets added when present.

        Args:
            pixel_values: patch rows of n images (``patchify``).
            grid: (n, 3) image grids.
            rays: (..., N, 6) rays of the n images in order, or None.
        """
        vis = self.backbone.get_image_features(pixel_values, grid, return_dict=True)
        if self.ray_encoder is not None:
            n, N = grid.shape[0], rays.shape[-2]
            offsets = self.ray_encoder(rays.float()).reshape(n, N, -1)                 # (n, N, D)
            vis.pooler_output = tuple(f + o.to(f.dtype) for f, o in zip(vis.pooler_output, offsets))
        return vis

    def forward(self, frames: torch.Tensor, prompt_ids: list[list[int]], rays: torch.Tensor | None = None) -> dict:
        """Score clips.

        Args:
            frames: (B, T, V, 3, H, W) images in [0, 1], already resized to the model input.
            prompt_ids: B prompts: lists of token ids, or ``PromptIds`` (text labels before frames).
            rays: (B, T, V, N, 6) token rays (required when the model uses geometry).

        Returns:
            dict with ``logits`` (B, T, V, K), ``probs`` (B, T, V, K), ``per_view`` (B, T, V)
            progress of each view's token, ``progress`` (B, T) the readout, ``readout_probs`` (B, T, K).
        """
        B, T, V, C, H, W = frames.shape
        N = (H // TOKEN_STRIDE_PX) * (W // TOKEN_STRIDE_PX)
        dev = frames.device
        bb = self.backbone
        ids, layout = input_ids(prompt_ids, T, V, tokens_per_image=N, token_ids=self.token_ids)
        L = layout.shape[1]
        kind = layout.kind
        ids = ids.to(dev)
        mm_types = (kind == 2).to(torch.int32).to(dev)
        grid = self.image_grid(B * T * V, H, W, device=dev)
        pixel_values = self._pixels(frames.reshape(B * T * V, C, H, W)).to(bb.dtype)
        valid2d = layout.valid.to(torch.long).to(dev)
        position_ids, _ = bb.get_rope_index(ids, mm_types, image_grid_thw=grid, attention_mask=valid2d)
        if self.ray_encoder is not None or self.qk is not None:
            if rays is None:
                raise ValueError(f"geometry '{self.config.geometry}' needs rays (B, T, V, N, 6)")
            rays = rays.to(dev, torch.float32)
        vis = self.visual_features(pixel_values, grid, rays)
        kwargs = {}
        if self.qk is not None:
            tok_rays = torch.zeros(B, L, 6, device=dev)
            has = (kind == 2).to(dev)
            tok_rays[has] = rays.reshape(-1, 6)                                        # (b, t, v, n) order
            kwargs = dict(qk_adapters=self.qk, q_rays=tok_rays, q_has=has.float(), k_rays=tok_rays,
                          k_has=has.float())
        if self.config.inner_attention == "flex_attention":
            mask = block_mask_from_allowed(attention_allowed(layout, self.config.attention), device=dev)
        else:
            mask = additive_mask(layout, self.config.attention, dtype=bb.dtype).to(dev)
        out = bb(input_ids=ids, attention_mask=mask, position_ids=position_ids, mm_token_type_ids=mm_types,
                 image_grid_thw=grid, mm_encoder_outputs={"image": vis}, **kwargs)
        hidden = out.last_hidden_state                                                 # (B, L, D)
        pos = layout.progress_pos.to(dev)                                               # (B, T, V)
        h = torch.gather(hidden, 1, pos.reshape(B, T * V, 1).expand(-1, -1, hidden.shape[-1]))
        logits = self.head(h.reshape(B, T, V, -1).float())                             # (B, T, V, K)
        probs = logits.softmax(-1)
        centres = self.centres.to(dev)
        per_view = probs @ centres
        readout = probs[:, :, -1] if self.config.readout == "last" else probs.mean(dim=2)
        return {"logits": logits, "probs": probs, "per_view": per_view, "progress": readout @ centres,
                "readout_probs": readout}
