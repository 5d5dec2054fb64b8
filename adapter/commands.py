"""``anyview model init|summary|inspect``."""

from __future__ import annotations

import json
from pathlib import Path

from rigtools.errors import InputError

GROUP_HELP = "The reward-model adapter: build, inspect."


def _config_from_args(args):
    from .model import AdapterConfig, default_image_size

    backbone = args.backbone
    if backbone not in ("tiny", "tiny-base", "qwen3-vl-4b") and not Path(backbone).is_dir():
        raise InputError("--backbone must be tiny, tiny-base, qwen3-vl-4b or a local checkpoint folder",
                         source=backbone)
    return AdapterConfig(backbone=backbone, geometry=args.geometry, attention=args.attention, readout=args.readout,
                         seed=args.seed, bin_centres=getattr(args, "bin_centres", None),
                         image_size=default_image_size(backbone))


def _add_model_flags(p, *, required: bool):
    p.add_argument("--backbone", required=required, help="tiny | tiny-base (the shipped base model) | qwen3-vl-4b | PATH to a local checkpoint folder")
    p.add_argument("--geometry", choices=("none", "patch", "qk", "patch+qk"), default="none",
                   help="ray conditioning: none, patch (visual tokens), qk (attention), or both")
    p.add_argument("--attention", choices=("causal", "block", "block+self-readout"), default="causal",
                   help="causal (Robometer), synchronous block, or block with the self-readout mask")
    p.add_argument("--readout", choices=("last", "mean"), default="last", help="progress from the last view or the mean")
    p.add_argument("--seed", type=int, default=0, help="initialisation seed")
    p.add_argument("--bin-centres", choices=("paper", "robometer"),
                   help="progress bin centres: paper (b+0.5)/10 or robometer b/9 (default: robometer for a Robometer "
                        "checkpoint, paper otherwise)")


def cmd_init(args) -> int:
    from rigtools.io import check_outside

    from .checkpoint import check_replaceable, save_checkpoint
    from .model import AnyviewMeter

    out = Path(args.out)
    check_replaceable(out)
    check_outside(out, *(p for p in (args.backbone, args.tokenizer) if p and Path(p).is_dir()),
                  what="the backbone or tokenizer folder it reads")
    from .backbone import has_tokenizer

    model = AnyviewMeter(_config_from_args(args))
    if args.tokenizer:
        if not has_tokenizer(Path(args.tokenizer)):
            raise InputError("has no tokenizer files (tokenizer.json, tokenizer_config.json or vocab.json)",
                             source=args.tokenizer, key="--tokenizer")
        model.tokenizer_dir = Path(args.tokenizer)
        from .predict import prompt_tokenizer
        prompt_tokenizer(model)  # its special tokens must match the checkpoint's ids, before anything is written
    save_checkpoint(model, out)
    print(json.dumps({"checkpoint": str(out), **model.parameter_counts()}))
    return 0


def cmd_summary(args) -> int:
    from .checkpoint import load_checkpoint
    from .model import AnyviewMeter

    if args.checkpoint:
        model = load_checkpoint(args.checkpoint, meta=True)
    else:
        if not args.backbone:
            raise InputError("give --checkpoint CKPT or --backbone (with the init flags)")
        config = _config_from_args(args)
        # builtin architectures are counted on the meta device (no memory, no weights)
        model = AnyviewMeter(config, meta=config.backbone in ("tiny", "qwen3-vl-4b"))
    counts = model.parameter_counts()
    print(json.dumps({**counts, "config": model.config.to_dict(),
                      "qk_layers": sorted(int(k) for k in model.qk) if model.qk is not None else []}, indent=2))
    return 0


def cmd_inspect(args) -> int:
    from .backbone import describe_folder
    from .checkpoint import CONFIG_NAME, FINGERPRINT_KEY, WEIGHTS_NAME, load_checkpoint, read_config

    folder = Path(args.checkpoint)
    if (folder / CONFIG_NAME).is_file():
        data = read_config(folder)
        cfg = data.get("config", {})
        info = {"folder": str(folder), "kind": "adapter checkpoint", "config": cfg,
                "tokenizer": "present (tokenizer/)" if (folder / "tokenizer").is_dir() else "from the backbone"}
        backbone = cfg.get("backbone", "tiny")
        from .backbone import backbone_folder
        bf = backbone_folder(backbone)
        if bf is not None:
            info["backbone"] = describe_folder(bf)
        if cfg.get("bin_centres"):
            info["bin_centres"] = cfg["bin_centres"]
        weights = folder / WEIGHTS_NAME
        from .backbone import open_safetensors
        try:
            if not weights.is_file():
                raise InputError(f"{WEIGHTS_NAME} is missing", source=folder)
            with open_safetensors(weights) as sf:
                info["tensors"] = len(list(sf.keys()))      # the header only
            if data.get(FINGERPRINT_KEY) is not None:
                # a fingerprinted backbone is small (FINGERPRINT_MAX_PARAMS): the checkpoint is loaded to
                # tell whether its backbone is still the one trained with
                load_checkpoint(folder)
            info["usable"] = True
        except InputError as exc:                          # a diagnosis reports what it finds
            info["usable"], info["refused"] = False, str(exc)
    else:
        info = describe_folder(folder)
    print(json.dumps(info, indent=2))
    return 0


def register(cli) -> None:
    _register_predict(cli)
    p = cli.command("init", group="model", group_help=GROUP_HELP, handler=cmd_init,
                    help="Build an adapter model (backbone + LoRA + head + geometry) and save it as a checkpoint.",
                    example="anyview model init --backbone tiny --geometry patch+qk --attention block+self-readout "
                            "--out runs/p1_init")
    _add_model_flags(p, required=True)
    p.add_argument("--out", required=True, help="checkpoint folder")
    p.add_argument("--tokenizer", help="local folder of the base model's tokenizer, copied into the checkpoint "
                                       "(Robometer and LeRobot checkpoints ship none)")
    p = cli.command("summary", group="model", group_help=GROUP_HELP, handler=cmd_summary,
                    help="Print trainable parameter counts (lora, head, geometry, trainable) as JSON.",
                    example="anyview model summary --backbone qwen3-vl-4b --geometry patch+qk --attention "
                            "block+self-readout")
    p.add_argument("--checkpoint", help="checkpoint folder (instead of the flags)")
    _add_model_flags(p, required=False)
    p = cli.command("inspect", group="model", group_help=GROUP_HELP, handler=cmd_inspect,
                    help="Say what a folder is (adapter checkpoint, Robometer / LeRobot / Qwen3-VL / base model), its "
                         "layout, head and tokenizer, and the settings it will be read with, as JSON; no weights are "
                         "loaded, but for a checkpoint whose small backbone is fingerprinted (loaded to check it).",
                    example="anyview model inspect --checkpoint /models/robometer-4b")
    p.add_argument("--checkpoint", required=True, help="adapter checkpoint or backbone folder")


# `predict` lives here, not in adapter.predict, so that building the CLI never imports torch.
def cmd_predict(args) -> int:
    import json

    from rigtools.episode import read_episode
    from rigtools.io import check_output, write_text_atomic
    from rigtools.rig import load_rig

    from .checkpoint import load_checkpoint
    from .predict import predict_episode

    out = check_output(args.out, args.episode, args.checkpoint, args.rig, args.tokenizer)
    episode = read_episode(args.episode)
    rig = load_rig(args.rig) if args.rig else None
    model = load_checkpoint(args.checkpoint)
    views = [v.strip() for v in args.views.split(",")] if args.views else None
    pred = predict_episode(model, episode, views=views, rig=rig, sequence=args.sequence, resize=args.resize,
                           tokenizer=args.tokenizer)
    write_text_atomic(out, json.dumps(pred))
    s = pred["settings"]
    print(f"wrote progress for {episode.T} steps of {', '.join(pred['views'])} to {out} ({s['backbone']} backbone: "
          f"bin centres {s['bin_centres']}, {s['sequence']} sequence, {s['resize']} resize to "
          f"{s['input_hw'][0]}x{s['input_hw'][1]})")
    return 0


def _register_predict(cli) -> None:
    p = cli.command("predict", handler=cmd_predict,
                    help="Predict per-frame progress of an episode (causal: progress[t] uses frames 0..t only).",
                    example="anyview predict --checkpoint runs/p1/best --episode data/ep_0001 --out pred.json")
    p.add_argument("--checkpoint", required=True, help="adapter checkpoint folder")
    p.add_argument("--episode", required=True, help="episode folder (episode.json + frames)")
    p.add_argument("--views", help="comma-separated views (default: all, in the episode's order)")
    p.add_argument("--rig", help="rig file whose cameras override the episode's (by view name)")
    p.add_argument("--tokenizer", help="local folder of the base model's tokenizer (Robometer checkpoints ship none)")
    p.add_argument("--sequence", choices=("robometer", "short", "labelled"),
                   help="robometer: Robometer's chat prompt with 'Picture k: ' labels (needs a tokenizer); short: the "
                        "byte prompt of the tiny models; labelled: it with 'Frame k: ' before each step (default: the "
                        "backbone's; see anyview model inspect)")
    p.add_argument("--resize", choices=("smart", "square"),
                   help="smart: Qwen's aspect-keeping resize to multiples of 32; square: stretch to the checkpoint's "
                        "image_size (default: the backbone's)")
    p.add_argument("--out", required=True, help="output JSON")
