"""The frozen vision tower's output, computed once per image and reused.

With LoRA on the decoder only (``adapter.model.LORA_TARGETS``) the vision tower is frozen: its
output for an image is the same in every training step, every evaluation and every sweep point
(a calibration error changes the rays, never the pixels). ``attach(model)`` wraps the model's
``backbone.get_image_features`` so that each image's merged tokens and deepstack features are
looked up by (the tower's weights, the image's token grid, i.e. its input size, and its pixel
rows) and only images not seen before go
through the tower, in one batch. The result is exactly the uncached one (tests compare them
bit for bit): the tower treats the images of a batch independently.

One cache per process (``CACHE``), so the demo's in-process commands (train R1, P1, P1 without
rays; eval; sweep) share it: they all start from the same frozen base tower. A model whose tower
has a trainable parameter is never attached.
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict

import torch

_ATTR = "_anyview_vision_cache"


class VisionFeatureCache:
    """LRU map (tower fingerprint, image grid (t, h, w), pixel digest) -> (merged tokens, deepstack features).

    Args:
        max_bytes: bound on the stored tensors (least recently used dropped first).
    """

    def __init__(self, *, max_bytes: int = 512 * 2**20):
        self.max_bytes = max_bytes
        self._items: OrderedDict[tuple[str, tuple, bytes], tuple[torch.Tensor, tuple[torch.Tensor, ...]]] = OrderedDict()
        self._bytes = 0
        self.hits = 0
        self.misses = 0

    def __len__(self) -> int:
        return len(self._items)

    def clear(self) -> None:
        self._items.clear()
        self._bytes = 0
        self.hits = self.misses = 0

    def get(self, key):
        got = self._items.get(key)
        if got is not None:
            self._items.move_to_end(key)
        return got

    def put(self, key, value) -> None:
        if key in self._items:
            return
        size = sum(t.numel() * t.element_size() for t in (value[0], *value[1]))
        self._items[key] = value
        self._bytes += size
        while self._bytes > self.max_bytes and len(self._items) > 1:
            _, old = self._items.popitem(last=False)
            self._bytes -= sum(t.numel() * t.element_size() for t in (old[0], *old[1]))


CACHE = VisionFeatureCache()


def tower_fingerprint(visual: torch.nn.Module) -> str:
    """A digest of the vision tower's parameters and buffers (names, dtypes, values)."""
    h = hashlib.blake2b(digest_size=16)
    for name, t in list(visual.named_parameters()) + list(visual.named_buffers()):
        h.update(name.encode())
        h.update(str(t.dtype).encode())
        h.update(t.detach().cpu().contiguous().view(torch.uint8).numpy().tobytes()
                 if t.dtype != torch.bfloat16 else t.detach().float().cpu().numpy().tobytes())
    return h.hexdigest()


def _digest(rows: torch.Tensor) -> bytes:
    return hashlib.blake2b(rows.detach().cpu().contiguous().numpy().tobytes(), digest_size=16).digest()


def attach(model, cache: VisionFeatureCache | None = None) -> bool:
    """Route ``model``'s vision tower through ``cache`` (default: the process-wide one).

    Returns:
        True when attached (or already attached); False when the model has no Qwen3-VL vision
        tower, when the tower has a trainable parameter (its output then changes with training
        and must not be cached) or when it is not on the CPU.
    """
    cache = CACHE if cache is None else cache
    bb = getattr(model, "backbone", None)
    visual = getattr(bb, "visual", None)
    if visual is None:
        return False
    if getattr(bb, _ATTR, None) is not None:
        return True
    params = list(visual.parameters())
    if any(p.requires_grad for p in params) or any(p.device.type != "cpu" for p in params):
        return False  # a trained tower changes; on a GPU the tower is cheap and hashing would copy pixels back
    original = bb.get_image_features
    tensors = list(visual.parameters()) + list(visual.buffers())
    digests: dict[tuple, str] = {}

    def fingerprint() -> str:
        # weights loaded or changed in place after attach (a new storage, or a bumped version
        # counter) give a new digest, so features of the old weights are never served
        state = tuple((t.data_ptr(), t._version) for t in tensors)
        if state not in digests:
            digests.clear()
            digests[state] = tower_fingerprint(visual)
        return digests[state]

    def get_image_features(pixel_values: torch.Tensor, image_grid_thw: torch.Tensor, **kwargs):
        from transformers.models.qwen3_vl.modeling_qwen3_vl import BaseModelOutputWithDeepstackFeatures

        rows = image_grid_thw.prod(-1).tolist()
        chunks = torch.split(pixel_values, rows)
        tower = fingerprint()
        # the grid is in the key: the same pixel rows at another input size (a square 256 x 320
        # stretch and a smart 320 x 256 one of a flat image) meet other position embeddings
        keys = [(tower, tuple(g), _digest(c)) for g, c in zip(image_grid_thw.tolist(), chunks)]
        found = [cache.get(k) for k in keys]
        missing = [i for i, f in enumerate(found) if f is None]
        cache.hits += len(keys) - len(missing)
        cache.misses += len(missing)
        if missing:
            with torch.no_grad():
                out = original(torch.cat([chunks[i] for i in missing]), image_grid_thw[missing], **kwargs)
            deep = out.deepstack_features or []
            for j, i in enumerate(missing):
                value = (out.pooler_output[j].detach(), tuple(d[j].detach() for d in deep))
                cache.put(keys[i], value)
                found[i] = value
        n_deep = len(found[0][1]) if found else 0
        return BaseModelOutputWithDeepstackFeatures(
            pooler_output=tuple(f[0] for f in found),
            deepstack_features=[tuple(f[1][d] for f in found) for d in range(n_deep)])

    bb.get_image_features = get_image_features
    setattr(bb, _ATTR, cache)
    return True
