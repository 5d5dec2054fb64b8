"""``anyview train | eval | sweep | compare | score | demo``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from rigtools.errors import InputError


def _floats(text: str | None, flag: str) -> tuple[float, ...] | None:
    if text is None:
        return None
    try:
        vals = tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise InputError(f"must be comma-separated numbers, got '{text}'", key=flag) from None
    if not vals or not all(0 <= v < float("inf") for v in vals):              # NaN fails too
        raise InputError("needs one or more finite numbers >= 0", key=flag)
    return tuple(dict.fromkeys(vals))                                        # a magnitude given twice is one


def _backbone(text: str) -> str:
    if text not in ("tiny", "tiny-base", "qwen3-vl-4b") and not Path(text).is_dir():
        raise InputError("--backbone must be tiny, tiny-base, qwen3-vl-4b or a local checkpoint folder", source=text)
    return text


def cmd_train(args: argparse.Namespace) -> int:
    from .presets import load_config
    from .train import train

    cfg = load_config(args.preset, args.config, steps=args.steps)
    result = train(cfg, data=args.data, out=args.out, backbone=_backbone(args.backbone), resume=args.resume,
                   val_data=args.val_data, cache_dir=args.cache_dir)
    best = result["best"]
    if "note" in result:
        print(f"note: {result['note']}")
    mae = best.get("val_mae")
    print(f"trained {args.preset} to step {result['step']}; best at step {best.get('step')} "
          f"(val MAE {float('nan') if mae is None else mae:.4f}) in {Path(args.out) / 'best'}")
    return 0


def _eval_spec(args, checkpoint_meta: dict, split: str):
    from .evaluate import EvalSpec

    train_cfg = checkpoint_meta.get("train") or {}
    views = args.views or int(train_cfg.get("views", 1))
    if args.fusion == "late" and views != 2:
        views = 2
    types = tuple(t.strip() for t in args.clip_types.split(",") if t.strip())
    from episodes.clips import CLIP_TYPES
    bad = [t for t in types if t not in CLIP_TYPES]
    if bad or not types:
        raise InputError(f"unknown clip type(s) {', '.join(bad) or '(none)'} (known: {', '.join(CLIP_TYPES)})",
                         key="--clip-types")
    return EvalSpec(views=views, pair_with=args.pair_with or train_cfg.get("pair_with", "canonical"),
                    fusion=args.fusion, split=split, max_clips=args.max_clips, max_episodes=args.max_episodes,
                    clip_types=types)


def _load(args):
    from adapter.backbone import backbone_defaults
    from adapter.checkpoint import load_checkpoint, read_config
    from episodes.loader import DatasetStore

    meta = read_config(args.checkpoint)
    model = load_checkpoint(args.checkpoint)
    store = DatasetStore(args.data, image_size=model.config.image_size,
                         resize=backbone_defaults(model.config.backbone).resize)   # as predict feeds the backbone
    return model, meta, store


def fitted_baselines(store, baseline_data: str | None = None):
    """The image-free baselines fitted on the training split of ``baseline_data`` (a dataset
    folder; default: the evaluated dataset); None when that split has no labels."""
    from episodes.loader import read_manifest

    from .baselines import fit_baselines, training_labels

    entries = store.split("train") if baseline_data is None else [e for e in read_manifest(baseline_data)
                                                                   if e.split == "train"]
    labels = training_labels(entries)
    return fit_baselines(labels) if labels else None


def cmd_eval(args: argparse.Namespace) -> int:
    from rigtools.io import check_output

    from .evaluate import evaluate, metrics_beside, write_metrics

    out = check_output(args.out, args.checkpoint, args.data, args.baseline_data,
                       also_writes=tuple(metrics_beside(args.out).values()))
    model, meta, store = _load(args)
    spec = _eval_spec(args, meta, args.split)
    if not store.split(args.split):
        raise InputError(f"has no episodes in split '{args.split}'", source=store.root)
    if not any(e.labeled for e in store.split(args.split)):
        raise InputError(f"has no labelled episode in split '{args.split}': nothing to score", source=store.root)
    baselines = fitted_baselines(store, args.baseline_data)
    metrics = evaluate(model, store, spec, progress=True, baselines=baselines)
    if not metrics["clips"]:
        # MAE and tau_a over no clip are NaN: say so instead of writing them
        raise InputError(f"has no labelled episode in split '{args.split}': nothing to score (unlabelled "
                         "episodes have progress null)", source=store.root)
    if baselines is None:
        metrics["baselines"] = {}
        print(f"note: {args.baseline_data or store.root} has no labelled training episodes: no baselines fitted "
              "(--baseline-data DIR takes them from another dataset)")
    metrics["spec"] = {"views": spec.views, "pair_with": spec.pair_with, "fusion": spec.fusion, "split": spec.split,
                       "clip_types": list(spec.clip_types)}
    metrics["checkpoint"] = str(args.checkpoint)
    write_metrics(out, metrics, name=args.name or Path(args.checkpoint).parent.name or "model")
    print(f"MAE {metrics['mae']:.4f}, tau_a {metrics['tau_a']:.4f}, sigma_view {metrics['sigma_view']:.4f} over "
          f"{metrics['clips']} labeled clips ({', '.join(spec.clip_types)}) -> {out}")
    if metrics["baselines"]:
        b = metrics["baselines"]
        print("same clips, image-free baselines fitted on the training split: " + ", ".join(
            f"{name} MAE {b[name]['mae']:.4f}" for name in b))
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    from rigtools.io import check_output, check_outside
    from rigtools.rig import load_rig

    from .sweep import DEFAULT_MAGNITUDES, SWEEP_FILES, SweepSpec, run_sweep, write_sweep

    given = {"rot_deg": _floats(args.rot_deg, "--rot-deg"), "trans_mm": _floats(args.trans_mm, "--trans-mm"),
             "focal_pct": _floats(args.focal_pct, "--focal-pct"),
             "principal_px": _floats(args.principal_px, "--principal-px"),
             "covariance": _floats(args.covariance_scale, "--covariance-scale")}
    mags = {k: v for k, v in given.items() if v is not None}
    if not mags:
        mags = dict(DEFAULT_MAGNITUDES)
    rig = load_rig(args.rig) if args.rig else None
    if "covariance" in mags and rig is None:
        raise InputError("--covariance-scale needs --rig RIG.yaml with calibration covariances")
    if rig is not None:                       # checked before any evaluation, not after the whole sweep
        from rigtools.perturb import covariance_of
        try:
            with_cov = [n for n, rc in rig.cameras.items() if covariance_of(rc) is not None]
        except ValueError as exc:
            raise InputError(str(exc), source=args.rig) from None
        if "covariance" in mags and not with_cov:
            raise InputError("no camera has a calibration covariance (calibration.covariance: names, matrix) for "
                             "--covariance-scale", source=args.rig)
    if args.seeds <= 0:
        raise InputError(f"--seeds must be positive, got {args.seeds}")
    if not args.budget_threshold > 0:
        raise InputError(f"--budget-threshold must be a positive MAE cost, got {args.budget_threshold}")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise InputError("exists and is not a folder", source=out)
    check_outside(out, *(p for p in (args.checkpoint, args.data, args.baseline_data) if p), what="an input folder")
    # its files are replaced: never the rig it reads, and in a folder holding other files only a sweep's
    for name in SWEEP_FILES:
        check_output(out / name, args.rig, parent_must_exist=False)
    if out.is_dir() and any(out.iterdir()) and not (out / "sweep.json").is_file():
        raise InputError("is a non-empty folder that is not a sweep's (no sweep.json); use a new --out", source=out)
    model, meta, store = _load(args)
    if model.config.geometry == "none":
        # the rays are all a calibration error changes: every magnitude would score the same
        raise InputError("the checkpoint uses no rays (geometry none): a calibration-error sweep cannot change its "
                         "predictions; sweep a model trained with rays (e.g. preset p1)", source=args.checkpoint)
    spec = _eval_spec(args, meta, args.split)
    if not store.split(args.split):
        raise InputError(f"has no episodes in split '{args.split}'", source=store.root)
    result = run_sweep(model, store, spec, SweepSpec(magnitudes=mags, seeds=args.seeds), rig=rig,
                       baselines=fitted_baselines(store, args.baseline_data))
    budget = write_sweep(out, result, threshold=args.budget_threshold)
    print(f"wrote {len(result['rows'])} evaluations to {out / 'sweep.csv'} and {out / 'sweep.png'}; error budget "
          f"(MAE cost < {args.budget_threshold:g}) in {out / 'budget.json'}:")
    for kind, b in budget.items():
        where = f", {b['sigmas_inside']:.1f}x the rig's sigma" if b["sigmas_inside"] else ""
        print(f"  {kind}: {'>= ' if not b['reached'] else ''}{b['budget']:g} [{b['low']:g}, {b['high']:g}]{where}")
    clock = result.get("clock_mae")
    if clock is not None:
        at = {k: b["clock_reached_at"] for k, b in budget.items()}
        print(f"clock baseline MAE {clock:.4f} on the same clips; the model's mean MAE reaches it at: "
              + ", ".join(f"{k} {'never (up to the largest swept)' if v is None else f'{v:g}'}" for k, v in at.items()))
    return 0


BASELINE_PREFIX = "baseline:"


def check_per_clip(per_clip, *, source, what: str = "per_clip") -> None:
    """Refuse a METRICS.json's clip list that ``compare`` cannot pair and score: each clip an object
    with ``episode``, a non-empty ``views`` list, ``pred`` finite numbers and ``label`` null or as
    many numbers in [0, 1]."""
    import math

    if not isinstance(per_clip, list):
        raise InputError(f"{what} must be a list of clips", source=source)

    def numbers(x) -> bool:
        return isinstance(x, list) and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                           and math.isfinite(v) for v in x)

    for k, c in enumerate(per_clip):
        where = f"{what}[{k}]"
        if not isinstance(c, dict):
            raise InputError(f"{where} is not an object", source=source)
        missing = [f for f in ("episode", "views", "pred") if f not in c]
        if missing:
            raise InputError(f"{where} has no {', '.join(missing)}", source=source)
        if not isinstance(c["views"], list) or not c["views"]:
            raise InputError(f"{where}.views must be a non-empty list", source=source)
        if not numbers(c["pred"]) or not c["pred"]:
            raise InputError(f"{where}.pred must be a non-empty list of finite numbers", source=source)
        label = c.get("label")
        if label is not None and not (numbers(label) and len(label) == len(c["pred"])
                                      and all(0 <= v <= 1 for v in label)):
            raise InputError(f"{where}.label must be null or {len(c['pred'])} numbers in [0, 1], as many as "
                             "pred", source=source)


def _compare_sides(a: list[str], b: list[str]) -> tuple[list[list[dict]], list[list[dict]]]:
    """Per-clip predictions of both sides of ``compare``: a METRICS.json each, or ``baseline:NAME``
    read from the METRICS.json on the other side at the same seed position (one ``baseline:NAME``
    serves every file of the other side)."""
    from .baselines import BASELINES

    def is_base(x: str) -> bool:
        return x.startswith(BASELINE_PREFIX)

    if all(map(is_base, a)) and all(map(is_base, b)):
        raise InputError("--a and --b are both baselines: give a METRICS.json (from anyview eval) on one side; "
                         "the baseline is read from it")
    for side in (a, b):
        if any(map(is_base, side)) and len(side) > 1:
            raise InputError("a baseline is given alone (one baseline:NAME serves every METRICS.json on the other "
                             "side), not beside other entries", key="--a" if side is a else "--b")
    a = a * len(b) if len(a) == 1 and is_base(a[0]) else a
    b = b * len(a) if len(b) == 1 and is_base(b[0]) else b
    if len(a) != len(b):
        raise InputError(f"--a has {len(a)} files and --b {len(b)}: give one METRICS.json per training "
                         f"seed on each side, in the same seed order")

    def read(p: str) -> dict:
        try:
            m = json.loads(Path(p).read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise InputError(f"cannot read metrics: {exc}", source=p) from None
        if not isinstance(m, dict) or "per_clip" not in m:
            raise InputError("has no per_clip predictions (write it with anyview eval)", source=p)
        check_per_clip(m["per_clip"], source=p)
        for name, b in (m.get("baselines") or {}).items():
            if isinstance(b, dict) and "per_clip" in b:
                check_per_clip(b["per_clip"], source=p, what=f"baselines.{name}.per_clip")
        return m

    def clips(x: str, other: str) -> list[dict]:
        if not is_base(x):
            return read(x)["per_clip"]
        name = x[len(BASELINE_PREFIX):]
        if name not in BASELINES:
            raise InputError(f"unknown baseline '{name}' (known: {', '.join(BASELINES)})", source=x)
        got = (read(other).get("baselines") or {}).get(name)
        if not isinstance(got, dict) or "per_clip" not in got:
            raise InputError(f"has no per-clip predictions of baseline '{name}' (re-run anyview eval: it writes "
                             "baselines when the dataset has a labelled training split)", source=other)
        return got["per_clip"]

    return [clips(x, y) for x, y in zip(a, b)], [clips(y, x) for x, y in zip(a, b)]


def cmd_compare(args: argparse.Namespace) -> int:
    from rigtools.io import check_output, write_text_atomic

    from .metrics import paired_bootstrap_seeds, unpaired_label

    if args.n_boot < 1:
        raise InputError(f"--n-boot must be at least 1, got {args.n_boot}", key="--n-boot")
    files = [p for p in (*args.a, *args.b) if not p.startswith(BASELINE_PREFIX)]
    a, b = _compare_sides(list(args.a), list(args.b))
    out = check_output(args.out, *files)
    pa = [args.a[0]] * len(a) if len(args.a) == 1 else list(args.a)
    pb = [args.b[0]] * len(b) if len(args.b) == 1 else list(args.b)
    for ra, rb, fa, fb in zip(a, b, pa, pb):
        bad = unpaired_label(ra, rb)
        if bad is not None:
            raise InputError(f"clip {bad[0]} ({bad[1]}, {bad[2]}) has other labels or frames in {fa} than in {fb}: "
                             "the two were not evaluated on the same data", source=fb)
    one = len(a) == 1
    res = {"a": str(args.a[0]) if len(args.a) == 1 else [str(p) for p in args.a],
           "b": str(args.b[0]) if len(args.b) == 1 else [str(p) for p in args.b], "overall": {}, "groups": {},
           "clip_types": {}}

    def boot(ra, rb, metric):
        r = paired_bootstrap_seeds(ra, rb, metric=metric, seed=args.seed, n_boot=args.n_boot)
        return {k: r[k] for k in ("diff", "low", "high", "n_episodes")} if one else r

    try:
        for metric in ("mae", "tau_a"):
            res["overall"][metric] = boot(a, b, metric)
            for part, key in (("groups", "group"), ("clip_types", "clip_type")):
                for g in sorted({c.get(key, "normal") for run in a for c in run}):
                    ga = [[c for c in run if c.get(key, "normal") == g] for run in a]
                    if any(c["label"] is not None for run in ga for c in run):
                        try:
                            r = boot(ga, b, metric)
                        except ValueError:
                            # no partner clips in b for this group (a one-view model's canonical clips
                            # against a joint or late-fusion run): the group is left out, not an error
                            continue
                        res[part].setdefault(g, {})[metric] = r
    except ValueError as exc:
        raise InputError(f"{exc} (were both evaluated on the same data?)", source=files[-1]) from None
    write_text_atomic(out, json.dumps(res, indent=1))
    o = res["overall"]
    n_eps = o['mae']['n_episodes']
    over = f"{n_eps} episode{'' if n_eps == 1 else 's'}" + ("" if one else f" and {len(a)} seeds")
    print(f"MAE a-b {o['mae']['diff']:+.4f} [{o['mae']['low']:+.4f}, {o['mae']['high']:+.4f}], tau_a a-b "
          f"{o['tau_a']['diff']:+.4f} [{o['tau_a']['low']:+.4f}, {o['tau_a']['high']:+.4f}] (95 %, paired "
          f"{'trajectory ' if one else ''}bootstrap over {over}) -> {out}")
    return 0


def _score_rules(args):
    from .score import ScoreRules

    rules = ScoreRules(success_threshold=args.success_threshold, stall_fraction=args.stall_fraction,
                       stall_gain=args.stall_gain, backward_drop=args.backward_drop, success_rule=args.success_rule,
                       success_frames=args.success_frames)
    if not 0 < rules.stall_fraction <= 1:
        raise InputError(f"--stall-fraction must be in (0, 1], got {rules.stall_fraction:g}")
    if not 0 <= rules.success_threshold <= 1:                       # NaN fails too
        raise InputError(f"--success-threshold must be a progress in [0, 1], got {rules.success_threshold:g}",
                         key="--success-threshold")
    for flag, v in (("--stall-gain", rules.stall_gain), ("--backward-drop", rules.backward_drop)):
        if not 0 <= v <= 1:
            raise InputError(f"{flag} must be a progress change in [0, 1], got {v:g}", key=flag)
    if rules.success_frames < 1:
        raise InputError(f"--success-frames must be at least 1, got {rules.success_frames}", key="--success-frames")
    return rules


def cmd_score(args: argparse.Namespace) -> int:
    from adapter.checkpoint import load_checkpoint
    from episodes.commands import _show_progress, state_spec
    from rigtools.io import check_outside
    from rigtools.rig import load_rig

    from .score import prepare_out, run_settings, score_dataset, success_rule_text, write_outputs

    rules = _score_rules(args)
    views = [v.strip() for v in args.views.split(",") if v.strip()] if args.views else None
    out = Path(args.out)
    source = Path(args.data or args.lerobot)
    if not source.is_dir():
        raise InputError("is not a folder", source=source)
    check_outside(out, source, what="the dataset it scores")
    check_outside(out, args.checkpoint, what="the checkpoint it scores with")
    extra = {}
    if args.lerobot:
        if not args.rig or not args.cameras:
            raise InputError("--lerobot needs --rig RIG.yaml and --cameras key=rig_camera pairs (the cameras' "
                             "intrinsics and poses)", key="--lerobot")
        spec = state_spec(args)
        extra = {"import": {"rig": str(Path(args.rig).resolve()), "cameras": args.cameras, "task": args.task,
                            "task_rule": args.task_rule, "state": {k: (list(v) if isinstance(v, tuple) else v)
                                                                   for k, v in vars(spec).items()}}}
    elif args.cameras:
        raise InputError("--cameras is for --lerobot (a dataset folder's episodes name their views)", key="--cameras")
    rig = load_rig(args.rig) if args.rig else None
    model = load_checkpoint(args.checkpoint)
    if args.window is not None and args.window < 2:
        raise InputError(f"--window must be at least 2 frames, got {args.window}", key="--window")
    if args.window is not None:
        extra["window"] = args.window
    fresh = not out.exists()
    prepare_out(out, run_settings(checkpoint=args.checkpoint, data=source, views=views, rules=rules,
                                  sequence=args.sequence, resize=args.resize, extra=extra))
    data = source
    try:
        if args.lerobot:
            from episodes.real import import_lerobot

            data = out / "imported"
            if not (data / "dataset.json").is_file():         # imported once; a resumed run reuses it
                import_lerobot(source, rig_path=args.rig, out=data, camera_map=args.cameras, task=args.task,
                               task_rule=args.task_rule, state=spec, progress=_show_progress())
            rig = None                                         # the imported cameras already come from the rig
        results = score_dataset(model, data, out, views=views, rig=rig, rules=rules, sequence=args.sequence,
                                resize=args.resize, tokenizer=args.tokenizer, window=args.window,
                                progress=_show_progress())
    except InputError:
        # refused before any episode was scored: leave no folder (and no import) to block the fix; a
        # refusal later keeps what was scored (a rerun resumes it, rescoring an episode fixed since)
        if fresh and not any((out / "episodes").glob("*.json")):
            import shutil
            shutil.rmtree(out, ignore_errors=True)
        raise
    paths = write_outputs(results, out, rules=rules, title=f"anyview score: {source.name}",
                          reward_model_path=str(args.checkpoint) if args.lerobot else None)
    n_fail = sum(r["summary"]["likely_failure"] for r in results)
    n_stall = sum(r["summary"]["stalls"] for r in results)
    n_back = sum(r["summary"]["goes_backwards"] for r in results)
    print(f"scored {len(results)} episodes ({sum(len(r['progress']) for r in results)} frames): {n_fail} likely "
          f"failures (success score: {success_rule_text(rules)}), {n_stall} stall, {n_back} go backwards -> "
          f"{', '.join(str(p) for p in paths.values())}")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from .demo import FULL, QUICK, run_demo

    try:
        run_demo(args.out, size=QUICK if args.quick else FULL)
    except RuntimeError as exc:
        raise InputError(str(exc)) from None
    return 0


def _eval_flags(p, *, clip_types: str) -> None:
    p.add_argument("--checkpoint", required=True, help="adapter checkpoint folder (e.g. RUN_DIR/best)")
    p.add_argument("--data", required=True, help="dataset folder (e.g. a test-battery rendering)")
    p.add_argument("--split", default="test", help="split to evaluate")
    p.add_argument("--views", type=int, choices=(1, 2), default=None, help="cameras per clip (default: as trained)")
    p.add_argument("--pair-with", default=None, help="camera group paired with every battery camera (canonical)")
    p.add_argument("--fusion", choices=("none", "late"), default="none",
                   help="late: average a one-view model over the two cameras of a clip")
    p.add_argument("--max-clips", type=int, default=0, help="stop after this many clips (0: all)")
    p.add_argument("--max-episodes", type=int, default=0,
                   help="only the split's first N episodes, the same ones for every method (0: all)")
    p.add_argument("--baseline-data", default=None,
                   help="dataset whose training split fits the constant and clock baselines (default: --data; "
                        "e.g. the training dataset when --data is a test-battery rendering)")
    p.add_argument("--clip-types", default=clip_types,
                   help=f"test clips, any of normal,reversed,frozen,recovery,shuffled (labels follow the frames; "
                        f"default {clip_types})")


def register(cli) -> None:
    p = cli.command("train", handler=cmd_train, help="Adapt a reward model to a dataset with a paper preset.",
                    example="anyview train --data data/pick --preset p1 --out runs/p1 --steps 2000")
    p.add_argument("--data", required=True, help="dataset folder (splits train and val)")
    p.add_argument("--preset", required=True, help="r0 | r1 | p1-single | p1 | abl-a..abl-d | rays-none|patch|qk|both")
    p.add_argument("--out", required=True, help="run folder (RUN_DIR/best is the best checkpoint)")
    p.add_argument("--backbone", default="tiny", help="tiny | tiny-base (the shipped base model) | qwen3-vl-4b | PATH to a local checkpoint folder")
    p.add_argument("--steps", type=int, default=None, help="optimisation steps (default: the preset's)")
    p.add_argument("--config", default=None, help="YAML file overriding any TrainConfig setting")
    p.add_argument("--val-data", default=None, help="dataset for validation (its split val), e.g. a battery rendering")
    p.add_argument("--cache-dir", default=None, help="folder for decoded frames (default: memory only)")
    p.add_argument("--resume", action="store_true", help="continue a killed run from RUN_DIR/last")

    p = cli.command("eval", handler=cmd_eval, help="Evaluate a checkpoint on every test clip type: MAE, tau_a, sigma_view, VOC, "
                    "reward alignment, policy ranking, success AUPRC, per camera group and clip type, beside the "
                    "constant and clock baselines fitted on the training split.",
                    example="anyview eval --checkpoint runs/p1/best --data data/pick_battery --out p1_battery.json\n"
                            "  anyview eval --checkpoint runs/p1/best --data data/pick --clip-types normal --out p1.json")
    from episodes.clips import TEST_MIX
    _eval_flags(p, clip_types=",".join(TEST_MIX))
    p.add_argument("--name", default=None, help="method name in the tables")
    p.add_argument("--out", required=True, help="METRICS.json (tables .md/.csv and curves .png beside it)")

    p = cli.command("sweep", handler=cmd_sweep, help="Calibration-error sweep: perturb the cameras, recompute rays, "
                    "evaluate; sweep.csv, sweep.png and the error budget (budget.json).",
                    example="anyview sweep --checkpoint runs/p1/best --data data/pick_battery --out sweeps/p1 "
                            "--rot-deg 0,0.5,1,2 --trans-mm 0,2,5,10")
    _eval_flags(p, clip_types="normal")
    p.add_argument("--rot-deg", default=None, help="rotation magnitudes (deg)")
    p.add_argument("--trans-mm", default=None, help="translation magnitudes (mm)")
    p.add_argument("--focal-pct", default=None, help="focal-length magnitudes (%%)")
    p.add_argument("--principal-px", default=None, help="principal-point magnitudes (px)")
    p.add_argument("--covariance-scale", default=None, help="scales of the rig's calibration covariance")
    p.add_argument("--rig", default=None, help="rig file: covariances to sample, sigmas marked on the plot")
    p.add_argument("--seeds", type=int, default=3, help="random directions per magnitude")
    p.add_argument("--budget-threshold", type=float, default=0.01,
                   help="MAE cost over magnitude 0 that the error budget allows (budget.json)")
    p.add_argument("--out", required=True, help="sweep folder")

    from episodes.commands import add_lerobot_flags

    from .score import SUCCESS_RULES, ScoreRules, rules_text
    p = cli.command("score", handler=cmd_score,
                    help="Score every episode of a dataset: per-frame progress (as anyview predict), predicted "
                         "success, a ranking (CSV + JSON), flags, curves.png, index.html; for --lerobot also "
                         "rabc_progress.parquet for lerobot-train --sample_weighting.type=rabc. Rules (defaults): "
                         + rules_text(ScoreRules()) + ". Resumes an interrupted run (re-run the same command).",
                    example="anyview score --checkpoint runs/p1/best --lerobot ~/lerobot/franka_pick --rig rig.yaml "
                            "--cameras observation.images.front=fixed --out scores/franka_pick")
    p.add_argument("--checkpoint", required=True, help="adapter checkpoint folder")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--data", help="dataset folder (dataset.json + episode folders, or episode folders)")
    src.add_argument("--lerobot", help="LeRobot v3 dataset root (imported into SCORES_DIR/imported first)")
    p.add_argument("--rig", help="rig file: with --data, its cameras override the episodes' (by view name); with "
                   "--lerobot, the cameras of --cameras")
    p.add_argument("--views", help="comma-separated views (default: every view of each episode)")
    p.add_argument("--tokenizer", help="local folder of the base model's tokenizer (Robometer checkpoints ship none)")
    p.add_argument("--sequence", choices=("robometer", "short", "labelled"), help="as anyview predict")
    p.add_argument("--resize", choices=("smart", "square"), help="as anyview predict")
    p.add_argument("--window", type=int, default=None,
                   help="score frame t from this many frames spread over 0..t (LeRobot's frame-steps rule, cost "
                        "linear in the episode's length, for long recordings); default: each episode in one causal "
                        "forward, the numbers of anyview predict")
    d = ScoreRules()
    p.add_argument("--success-threshold", type=float, default=d.success_threshold,
                   help="predicted success when the success score reaches this")
    p.add_argument("--success-rule", choices=SUCCESS_RULES, default=d.success_rule,
                   help="success score: last = progress at the last frame; mean / max = of the progress over the "
                        "last --success-frames frames")
    p.add_argument("--success-frames", type=int, default=d.success_frames,
                   help="frames at the end that --success-rule mean|max reads")
    p.add_argument("--stall-fraction", type=float, default=d.stall_fraction,
                   help="stalls: the final fraction of the frames looked at")
    p.add_argument("--stall-gain", type=float, default=d.stall_gain,
                   help="stalls: progress gained over that fraction below this (and no success)")
    p.add_argument("--backward-drop", type=float, default=d.backward_drop,
                   help="goes backwards: progress falls this far below its running maximum")
    add_lerobot_flags(p)
    p.add_argument("--out", required=True, help="scores folder (re-run the same command to resume)")

    p = cli.command("demo", handler=cmd_demo,
                    help="The whole toolkit on a simulated Franka setup: calibrate, wrist poses, simulate, adapt R1 "
                         "and P1 from the shipped base model, evaluate against the baselines, sweep; report.html.",
                    example="anyview demo --out runs/demo")
    p.add_argument("--out", default="runs/demo", help="demo folder (a previous demo's folder is replaced)")
    p.add_argument("--quick", action="store_true", help="the reduced demo (about 3 minutes; run in CI)")

    p = cli.command("compare", handler=cmd_compare,
                    help="Paired trajectory-bootstrap 95 %% intervals of MAE and tau_a between two evaluations "
                         "(or two sets of training seeds: executions and seeds are resampled).",
                    example="anyview compare --a p1.json --b r1_late.json --out p1_vs_r1.json\n"
                            "  anyview compare --a p1.json --b baseline:clock --out p1_vs_clock.json\n"
                            "  anyview compare --a p1_s0.json p1_s1.json p1_s2.json --b r1_s0.json r1_s1.json "
                            "r1_s2.json --out p1_vs_r1.json")
    p.add_argument("--a", required=True, nargs="+",
                   help="METRICS.json of method a (one per training seed), or baseline:constant|clock|clock_normalised "
                        "(read from the other side's METRICS.json: the same clips)")
    p.add_argument("--b", required=True, nargs="+",
                   help="METRICS.json of method b (same data; as many as --a, in the same seed order), or a baseline")
    p.add_argument("--n-boot", type=int, default=2000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="comparison JSON")
