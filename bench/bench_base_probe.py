"""Does the tiny base's vision tower resolve progress from one frame? (issue 21 item 3, session 8)

Single frames of one pretraining dataset (the train / val split of scripts/pretrain_base.py's data),
each predictor trained from scratch for the same wall-time budget on one thread, then scored on
every val frame (per-frame MAE) beside the two baselines that never look at the image:
the constant (median training label) and the clock (mean training label at the frame's index;
experiments.baselines). Predictors:

- ``tower``: the product path, ``AnyviewMeter`` on the tiny Qwen3-VL (patch 16, merge 2: 16
  tokens per 128 px frame), backbone and head trained, MSE of the expected progress, lr 3e-4.
- ``tower-256``: the same model fed the frames upsampled to 256 px (64 tokens per frame: the
  token grid of an 8 px patch at 128 px, with the code path unchanged).
- ``tower-wide``: the tiny model with a wider, deeper vision tower (``--wide`` preset of
  scripts/pretrain_base.py, a random base folder built by ``init_random_base``), 16 tokens.
- ``tower-fine``: the tiny tower on 8 px patches (256 per frame) merged 4 x 4 into the same 16
  tokens (``fine`` preset); ``tower-PRESET`` for any preset of scripts/pretrain_base.py.
- ``tower-direct`` / ``tower-flat``: the tower alone, the language model bypassed: its 16 merged
  tokens mean-pooled (direct) or concatenated in grid order (flat) into a small MLP (session 12:
  where the path loses the frame's state).
- ``tower-frame``: the full path with one token per frame (32 px patches merged 4 x 4; single
  frames only, the model's token stride set to 128 px while it runs); ``tower-quad``: four tokens
  per frame (16 px patches merged 4 x 4, stride 64 px); ``tower-bare``: the full path with a
  one-byte prompt instead of the task's ~50 bytes; ``NAME-bare`` any full-path probe with it;
  ``tower-heads8``: the language model with 8 attention heads of 32 instead of 4 of 64; ``tower-deep``:
  8 decoder layers instead of 4;
  ``tower-flat-binned``: tower-flat's grid-order read into the product's binned progress head
  (``tower-flat-binned0``: that head without its dropout).
- ``NAME@LR``: any of these with its learning rate replaced (e.g. ``tower@1e-3``); ``NAME~ce``: a
  full-path probe trained with the paper's objective (two-bin cross-entropy + 0.5 MSE) instead of MSE;
  ``NAME+clockbins``: a full-path probe told the frame's index in its bins (the clock's two-bin label
  added to the head's log-probabilities; composable with ``~ce``, e.g. ``tower-bare+clockbins~ce``).
- ``cnn``: a reference probe, not the product: a 5-layer CNN from scratch on the same frames
  (does 128 px hold the information at all?).
- ``NAME+clock``: any probe told the frame's index: its output is a correction to the clock's
  logit at that index (it starts about the clock), so val MAE below the clock's means what it reads
  from the image adds to what the index gives (session 13: can a tiny model beat the clock on
  forward executions, and which part of the path loses what the image adds?).

Run::

    PYTHONPATH=. OMP_NUM_THREADS=1 python bench/bench_base_probe.py --data /work/base-v3/PickCube-v1 \\
        --budget-s 150 --cache /work/base-v3/pick.npz --probes tower,tower-256,tower-wide,cnn --out /work/base-v3/probe-pick.json
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))


def load_frames(store, split: str):
    """Every frame of the labelled executions of a split: frames (n, S, S, 3) uint8, labels (n,), index (n,)."""
    frames, labels, index = [], [], []
    for e in store.split(split):
        if not e.labeled:
            continue
        d = store.load(e.name)                         # frames (T, V, S, S, 3)
        T, V = d.frames.shape[:2]
        frames.append(d.frames.reshape(T * V, *d.frames.shape[2:]))
        labels.append(np.repeat(d.progress, V))
        index.append(np.repeat(np.arange(T), V))
    return np.concatenate(frames), np.concatenate(labels).astype(np.float32), np.concatenate(index)


def as_input(frames: np.ndarray, size: int):
    """(n, S, S, 3) uint8 -> (n, 3, size, size) float in [0, 1] (bilinear when size != S)."""
    import torch
    import torch.nn.functional as F

    x = torch.from_numpy(frames).permute(0, 3, 1, 2).float().div(255)
    if x.shape[-1] != size:
        x = F.interpolate(x, size=(size, size), mode="bilinear", align_corners=False)
    return x


class SmallCNN:
    """The reference probe: conv stride-2 stack to 4x4 x 128, then an MLP to a sigmoid progress."""

    def __new__(cls):
        import torch.nn as nn

        def block(a, b):
            return [nn.Conv2d(a, b, 3, stride=2, padding=1), nn.BatchNorm2d(b), nn.ReLU()]
        return nn.Sequential(*block(3, 32), *block(32, 64), *block(64, 96), *block(96, 128), *block(128, 128),
                             nn.Flatten(), nn.Linear(128 * 4 * 4, 128), nn.ReLU(), nn.Linear(128, 1), nn.Sigmoid())


@contextlib.contextmanager
def _token_stride(px: int):
    """``adapter.model``'s token stride set to ``px`` while inside (the one-token-per-frame probe only)."""
    import adapter.model as AM

    old, AM.TOKEN_STRIDE_PX = AM.TOKEN_STRIDE_PX, px
    try:
        yield
    finally:
        AM.TOKEN_STRIDE_PX = old


def build(probe: str, *, task: str, seed: int, work: Path, backbone: str = "tiny", clock=None, bare: bool = False):
    """(model, predict(x, idx) -> (n,) progress, input size, lr) of a probe (``NAME@LR`` overrides its lr).

    ``clock``: (F,) the clock baseline per frame index (``NAME+clock`` probes only); ``idx``: (n,) frame indices.
    """
    import torch

    if "@" in probe:
        name, lr = probe.split("@")
        model, predict, size, _ = build(name, task=task, seed=seed, work=work, clock=clock)
        return model, predict, size, float(lr)
    if probe.endswith("+clockbins"):
        # the clock told to a full-path probe in its own bins: the head's log-probabilities plus those of the
        # clock's two-bin label at the frame's index (adapter.loss.soft_targets), so it starts about the
        # clock and the image's read is a correction of its distribution (trainable with ~ce, unlike +clock)
        from adapter.loss import soft_targets
        model, predict_inner, size, lr = build(probe[:-len("+clockbins")], task=task, seed=seed, work=work, bare=bare)
        centres = predict_inner.centres
        log_q = torch.log(soft_targets(torch.as_tensor(clock, dtype=torch.float32), centres) + 1e-3)   # (F, K)

        def predict_cb(x, idx):
            predict_inner(x)
            probs = torch.softmax(torch.log(predict_inner.probs.clamp_min(1e-12)) + log_q[torch.as_tensor(idx)], -1)
            predict_cb.probs = probs
            return probs @ centres
        predict_cb.centres = centres
        return model, predict_cb, size, lr
    if probe.endswith("~ce"):
        # the paper's objective (two-bin cross-entropy + 0.5 MSE of the expected value, adapter.loss) in place
        # of plain MSE, for the full-path probes: the head's bins get a classification gradient
        model, predict, size, lr = build(probe[:-len("~ce")], task=task, seed=seed, work=work, clock=clock, bare=bare)
        return model, predict, size, lr
    if probe.endswith("+clock"):
        # the probe's output read as a correction to the clock's logit at the frame's index:
        # sigmoid(logit(clock[k]) + a logit(p) + b[k]), a = 0.1 and b = 0 at the start (about the clock)
        import torch.nn as nn
        inner, predict_inner, size, lr = build(probe[:-len("+clock")], task=task, seed=seed, work=work)
        F_ = len(clock)
        clock_logit = torch.logit(torch.as_tensor(np.clip(clock, 0.01, 0.99), dtype=torch.float32))
        gain, bias = nn.Parameter(torch.tensor(0.1)), nn.Parameter(torch.zeros(F_))
        inner.register_parameter("clock_gain", gain)
        inner.register_parameter("clock_bias", bias)

        def predict_clock(x, idx):
            idx = torch.as_tensor(idx)
            p = predict_inner(x).clamp(1e-4, 1 - 1e-4)
            return torch.sigmoid(clock_logit[idx] + gain * torch.logit(p) + bias[idx])
        return inner, predict_clock, size, lr

    if probe == "cnn":
        torch.manual_seed(seed)
        net = SmallCNN()
        return net, lambda x, idx=None: net(x)[:, 0], 128, 1e-3
    from adapter.model import AdapterConfig, AnyviewMeter
    from adapter.predict import byte_ids, encode_prompt
    from pretrain_base import VISION_PRESETS, init_random_base

    size = 256 if probe == "tower-256" else 128
    if probe.endswith("-bare") and probe != "tower-bare":
        # NAME-bare: that full-path probe with tower-bare's one-byte prompt
        return build(probe[:-len("-bare")], task=task, seed=seed, work=work, bare=True)
    bare = bare or probe == "tower-bare"
    if probe in ("tower-frame", "tower-quad"):
        # fewer, richer tokens through the whole path: the merger reads 4 x 4 patches in grid order (as
        # tower-flat's MLP). frame: 32 px patches, one token per 128 px frame; quad: 16 px patches, 4 tokens
        # (64 px each). Single frames only (the rays' 32 px token stride is not these ones')
        patch, stride = (32, 128) if probe == "tower-frame" else (16, 64)
        backbone = str(init_random_base(work / f"init-{probe}", vision={"patch_size": patch, "spatial_merge_size": 4},
                                        seed=seed))
        with _token_stride(stride):
            model, predict, size, lr = build("tower", task=task, seed=seed, work=work, backbone=backbone, bare=bare)

        def predict_frame(x, idx=None):
            with _token_stride(stride):
                return predict(x)
        return model, predict_frame, size, lr
    if probe == "tower-heads8":
        # the language model with 8 heads of 32 (the same width): more, narrower queries for the progress
        # token, each with its own M-RoPE frequencies over the grid (the sections halved with the head)
        backbone = str(init_random_base(work / "init-heads8", vision={}, seed=seed, text={
            "num_attention_heads": 8, "num_key_value_heads": 4, "head_dim": 32,
            "rope_parameters": {"rope_type": "default", "rope_theta": 10000.0, "mrope_section": [6, 5, 5],
                                "mrope_interleaved": True}}))
        return build("tower", task=task, seed=seed, work=work, backbone=backbone, bare=bare)
    if probe == "tower-deep":
        # the language model 8 layers deep instead of 4 (the same width): can the frame's tokens, attending
        # to each other through more layers, hand the progress token a position-selective read?
        backbone = str(init_random_base(work / "init-deep", vision={}, seed=seed, text={"num_hidden_layers": 8}))
        return build("tower", task=task, seed=seed, work=work, backbone=backbone, bare=bare)
    preset = (probe.split("-", 1)[1] if probe.startswith("tower-") and probe not in ("tower-256", "tower-direct", "tower-flat", "tower-flat-binned", "tower-flat-binned0", "tower-frame", "tower-quad", "tower-bare")
              else None)
    if preset:
        backbone = str(init_random_base(work / f"init-{preset}", vision=VISION_PRESETS[preset], seed=seed))
    model = AnyviewMeter(AdapterConfig(backbone=backbone, use_lora=False, image_size=size, seed=seed))
    for p in model.backbone.parameters():
        p.requires_grad = True
    # tower-bare: a one-byte prompt, so the progress token reads the frame beside one text token, not ~50
    prompt = byte_ids(model, task[:1]) if bare else encode_prompt(model, task)
    if probe in ("tower-direct", "tower-flat", "tower-flat-binned", "tower-flat-binned0"):
        # the tower alone, the language model bypassed: its merged tokens pooled (direct) or
        # concatenated in grid order (flat, as the CNN probe's 4 x 4 map) into a small MLP
        import torch.nn as nn
        D = model.backbone.config.text_config.hidden_size
        N = (size // 32) ** 2
        flat = probe != "tower-direct"
        if probe.startswith("tower-flat-binned"):
            # the grid-order read into the product's binned progress head (expected value over its bins):
            # does the head, not the language model, cost the signal?
            proj = nn.Linear(D * N, D)
            model.add_module("direct_proj", proj)
            if probe == "tower-flat-binned0":          # the head without its dropout
                for m in model.head.modules():
                    if isinstance(m, nn.Dropout):
                        m.p = 0.0

            def readout(f):
                return (model.head(proj(f)).softmax(-1) @ model.centres)[:, None]
        else:
            readout = nn.Sequential(nn.Linear(D * (N if flat else 1), 128), nn.ReLU(), nn.Linear(128, 1),
                                    nn.Sigmoid())
            model.add_module("direct_head", readout)

        def predict(x, idx=None):
            n = x.shape[0]
            grid = model.image_grid(n, x.shape[-2], x.shape[-1])
            vis = model.backbone.get_image_features(model._pixels(x), grid, return_dict=True)
            f = torch.stack([v.float() for v in vis.pooler_output])                        # (n, N, D)
            return readout(f.reshape(n, -1) if flat else f.mean(1))[:, 0]
        return model, predict, size, 3e-4

    def predict(x, idx=None):
        out = model(x[:, None, None], [prompt] * x.shape[0])
        predict.probs = out["readout_probs"][:, 0]                              # (n, K), for the ~ce objective
        return out["progress"][:, 0]
    predict.centres = model.centres
    return model, predict, size, 3e-4


def run_probe(probe: str, *, train, val, task: str, budget_s: float, batch: int, seed: int, work: Path,
              clock=None) -> dict:
    import torch

    model, predict, size, lr = build(probe, task=task, seed=seed, work=work, clock=clock)
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=lr, weight_decay=0.01)
    rng = np.random.default_rng(seed)
    frames, labels = train[0], torch.from_numpy(train[1])
    model.train()
    t0, c0, step, losses = time.time(), time.process_time(), 0, []
    while time.process_time() - c0 < budget_s:       # CPU time: the shared machine's load varies by minutes
        for g in opt.param_groups:                       # 20-step warm-up, then constant
            g["lr"] = lr * min(1.0, (step + 1) / 20)
        i = rng.integers(len(frames), size=batch)
        y_hat = predict(as_input(frames[i], size), train[2][i])
        loss = torch.nn.functional.mse_loss(y_hat, labels[i])
        if "~ce" in probe:
            from adapter.loss import progress_loss
            loss = progress_loss(predict.probs[:, None], y_hat[:, None], labels[i][:, None],
                                 torch.ones(len(i), 1, dtype=torch.bool), predict.centres)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 1.0)
        opt.step()
        losses.append(float(loss.detach()))
        step += 1
    train_s, cpu_s = time.time() - t0, time.process_time() - c0
    model.eval()
    with torch.no_grad():
        pred = np.concatenate([predict(as_input(val[0][k:k + 64], size), val[2][k:k + 64]).numpy()
                               for k in range(0, len(val[0]), 64)])
        tr = rng.integers(len(frames), size=min(512, len(frames)))
        pred_tr = np.concatenate([predict(as_input(frames[tr[k:k + 64]], size), train[2][tr[k:k + 64]]).numpy()
                                  for k in range(0, len(tr), 64)])
    return {"probe": probe, "steps": step, "train_wall_s": round(train_s, 1), "train_cpu_s": round(cpu_s, 1),
            "cpu_s_per_step": round(cpu_s / step, 3),
            "params_M": round(sum(p.numel() for p in model.parameters()) / 1e6, 2),
            "train_loss_last50": round(float(np.mean(losses[-50:])), 4),
            "train_mae": round(float(np.abs(pred_tr - train[1][tr]).mean()), 4),
            "val_mae": round(float(np.abs(pred - val[1]).mean()), 4)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, help="a pretraining dataset folder (train / val splits)")
    ap.add_argument("--probes", default="tower,tower-256,tower-wide,cnn")
    ap.add_argument("--budget-s", type=float, default=300, help="training CPU time per probe (1 thread)")
    ap.add_argument("--cache", help="an .npz of the decoded frames (written when missing)")
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", help="JSON of the results")
    args = ap.parse_args()
    import torch

    from episodes.loader import DatasetStore
    from experiments.baselines import fit_baselines

    torch.set_num_threads(args.threads)
    store = DatasetStore(args.data, image_size=128, cache_items=0)
    if args.cache and Path(args.cache).is_file():
        z = np.load(args.cache)
        train, val = tuple(z[f"train{k}"] for k in range(3)), tuple(z[f"val{k}"] for k in range(3))
        train_labels = list(z["train_episode_labels"])
    else:
        train, val = load_frames(store, "train"), load_frames(store, "val")
        train_labels = [store.load(e.name).progress for e in store.split("train") if e.labeled]
        if args.cache:
            np.savez(args.cache, **{f"train{k}": a for k, a in enumerate(train)},
                     **{f"val{k}": a for k, a in enumerate(val)}, train_episode_labels=np.stack(train_labels))
    base = fit_baselines(train_labels)
    F = len(base.clock)
    rows = [{"probe": "constant (baseline)", "val_mae": round(float(np.abs(base.constant - val[1]).mean()), 4)},
            {"probe": "clock per frame index (baseline)",
             "val_mae": round(float(np.abs(base.predict("clock", F)[val[2]] - val[1]).mean()), 4)}]
    task = json.loads((Path(args.data) / "dataset.json").read_text())["settings"].get("task", Path(args.data).name)
    print(json.dumps({"data": args.data, "train_frames": len(train[1]), "val_frames": len(val[1])}), flush=True)
    for r in rows:
        print(json.dumps(r), flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        for probe in args.probes.split(","):
            r = run_probe(probe, train=train, val=val, task=task, budget_s=args.budget_s, batch=args.batch,
                          seed=args.seed, work=Path(tmp), clock=base.predict("clock", F))
            rows.append(r)
            print(json.dumps(r), flush=True)
    if args.out:
        from rigtools.io import atomic_path
        with atomic_path(Path(args.out)) as tmp_out:
            Path(tmp_out).write_text(json.dumps({"data": args.data, "budget_s": args.budget_s, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
