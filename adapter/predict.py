"""Offline prediction on an episode folder (``anyview predict``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from rigtools.episode import Episode
from rigtools.errors import InputError
from rigtools.rays import camera_token_rays
from rigtools.resize import (QWEN_FACTOR_PX, QWEN_MAX_PIXELS, QWEN_MIN_PIXELS, input_hw, resize_frames,  # noqa: F401
                             resize_qwen, smart_resize)

from .backbone import ResizeMode, SequenceForm
from .model import AnyviewMeter
from .sequence import PromptIds

# Robometer's progress prompt (robometer/data/collators/rbm_heads.py; LeRobot's processor_robometer.py)
PROGRESS_PROMPT = ("The task for the robot is '{task}'. Given the trajectory video, predict the task progress at "
                   "each frame, how far along the robot is towards completing the task, a float between 0 and 1, "
                   "where 0 is the starting state and 1 is when the task is completed. If the robot is not "
                   "performing the same task, predict 0 progress.")
# The prompt opens Qwen's user turn, as Robometer's chat template renders it.
CHAT_USER_PREFIX = "<|im_start|>user\n"
# Byte-level backbones without a tokenizer (tiny, tiny-base, random 4B) use a short prompt (the
# ``short`` form): one token per byte would make Robometer's 330-character prompt longer than a
# clip's frames.
SHORT_PROMPT = "Task: {task}\nPredict the task progress, from 0 to 1, after each frame."
# The ``labelled`` byte form: the short prompt, and this label before every time step after the
# first (1-based, as Robometer counts its pictures), so a step's position in the clip is text the
# model reads rather than only a rotary distance.
STEP_LABEL = "Frame {k}: "
# "Picture k: " labels are precomputed for this many images per clip (T x V).
MAX_LABELED_FRAMES = 512
def robometer_prompt(tokenizer, task: str, *, n_frames: int = MAX_LABELED_FRAMES) -> PromptIds:
    """Robometer's progress prompt, token for token as its collator builds it for up to
    ``n_frames`` images: Qwen's chat template with ``add_vision_id=True`` renders
    ``<|im_start|>user\\n{prompt}Picture 1: <|vision_start|>...<|vision_end|><|prog_token|>Picture 2: ...``.

    The text before the first frame is tokenized as one piece ("Picture 1: " joins the prompt's
    final "." in the byte-level pre-tokenizer); each later label follows ``<|prog_token|>``, a
    special token, which splits the text, so it is tokenized on its own. The template's closing
    ``<|im_end|>\\n`` follows the last progress token; causal attention never lets it reach a
    progress token, so it is not fed.
    """
    head = tokenizer(CHAT_USER_PREFIX + PROGRESS_PROMPT.format(task=task) + "Picture 1: ",
                     add_special_tokens=False)["input_ids"]
    labels = tokenizer([f"Picture {k}: " for k in range(2, n_frames + 1)], add_special_tokens=False)["input_ids"]
    return PromptIds(tuple(head), tuple(tuple(x) for x in labels))


def prompt_tokenizer(model: AnyviewMeter, tokenizer: str | Path | None = None):
    """The tokenizer for a model's prompt: ``tokenizer`` (a local base-tokenizer folder), else
    the one saved in the adapter checkpoint (``model.tokenizer_dir``), else the backbone
    folder's own. Robometer's five tokens are added at load (``backbone.load_tokenizer``) and
    must land on the ids the checkpoint's vocabulary has."""
    from .backbone import backbone_folder, has_tokenizer, load_tokenizer

    folder = backbone_folder(model.config.backbone)
    if tokenizer is not None and not has_tokenizer(Path(tokenizer)):
        raise InputError("has no tokenizer files (tokenizer.json, tokenizer_config.json or vocab.json)",
                         source=tokenizer, key="--tokenizer")
    tried = [Path(tokenizer)] if tokenizer is not None else []
    if getattr(model, "tokenizer_dir", None) is not None:
        tried.append(Path(model.tokenizer_dir))
    if folder is not None:
        tried.append(folder)
    for d in tried:
        tok = load_tokenizer(d)
        if tok is None:
            continue
        for name, token in (("progress", "<|prog_token|>"), ("vision_start", "<|vision_start|>"),
                            ("vision_end", "<|vision_end|>"), ("image_pad", "<|image_pad|>")):
            got, want = tok.convert_tokens_to_ids(token), getattr(model.token_ids, name)
            if got != want:
                raise InputError(f"the tokenizer gives {token} id {got}, the checkpoint expects {want} (use the base "
                                 "model's own tokenizer: Qwen/Qwen3-VL-4B-Instruct for Robometer-4B)", source=d)
        return tok
    where = folder if folder is not None else model.config.backbone
    raise InputError("has no tokenizer (Robometer and LeRobot checkpoints ship none): give --tokenizer DIR, a local "
                     "copy of the base model's tokenizer (Qwen/Qwen3-VL-4B-Instruct), or --sequence short",
                     source=where)


def encode_prompt(model: AnyviewMeter, task: str, *, sequence: SequenceForm | None = None,
                  tokenizer: str | Path | None = None) -> list[int] | PromptIds:
    """A model's prompt: Robometer's sequence (``robometer_prompt``, through a tokenizer), the
    short prompt as bytes (``short``, for backbones without a tokenizer) or the short prompt with a
    byte label before each time step (``labelled``, ``byte_step_labels``). The default form is
    ``model.sequence_form`` when set, else the backbone's (``backbone_defaults``)."""
    from .backbone import backbone_defaults

    form = sequence or getattr(model, "sequence_form", None) or backbone_defaults(model.config.backbone).sequence
    if form in ("short", "labelled"):
        ids = byte_ids(model, SHORT_PROMPT.format(task=task))
        return ids if form == "short" else PromptIds(tuple(ids), byte_step_labels(model), per_step=True)
    return robometer_prompt(prompt_tokenizer(model, tokenizer), task)


def byte_ids(model: AnyviewMeter, text: str) -> list[int]:
    """UTF-8 bytes as token ids (byte-level backbones; capped below the special tokens of a small vocabulary)."""
    limit = 255 if model.backbone.config.text_config.vocab_size < 151_000 else 151_000
    return [min(b, limit) for b in text.encode("utf-8")]


def byte_step_labels(model: AnyviewMeter, *, n_steps: int = MAX_LABELED_FRAMES) -> tuple[tuple[int, ...], ...]:
    """``STEP_LABEL`` as bytes before time steps 2..n_steps (``PromptIds.labels`` with ``per_step``)."""
    return tuple(tuple(byte_ids(model, STEP_LABEL.format(k=k))) for k in range(2, n_steps + 1))


def sequence_name(prompt) -> str:
    """The form of an encoded prompt (``SequenceForm``), as reports record it."""
    if isinstance(prompt, PromptIds):
        return "labelled" if prompt.per_step else "robometer"
    return "short"


def episode_inputs(episode: Episode, views: list[str], *, image_size: int = 256, rig=None,
                   resize: ResizeMode = "square") -> tuple[torch.Tensor, torch.Tensor]:
    """Frames (1, T, V, 3, H, W) in [0, 1] and rays (1, T, V, N, 6), N = (H / 32) (W / 32).

    ``square``: every view stretched to S x S (S = ``image_size``, OpenCV INTER_AREA). ``smart``:
    the camera's size through Qwen's ``smart_resize`` (aspect kept, PIL bicubic), as Robometer
    feeds frames; the rays follow that (possibly non-square) token grid, and the views must
    share one input size. With ``rig``, a view named like a rig camera takes that camera's
    intrinsics and pose (a mounted one through the episode's recorded joints).
    """
    frames, rays, sizes = [], [], {}
    for view in views:
        ev = episode.cameras[view]
        cam, T_world_cam = ev.camera, ev.T_world_cam
        if rig is not None and view in rig.cameras:
            rc = rig.cameras[view]
            cam = rc.camera
            if rc.is_mounted:
                if not episode.joints:
                    raise InputError(f"rig camera '{view}' is mounted but the episode has no joints", source=episode.path)
                names = rig.joint_names(view)
                jn = episode.joints["names"]
                missing = [n for n in names if n not in jn]
                if missing:
                    raise InputError(f"episode joints lack {', '.join(missing)}", source=episode.path)
                try:
                    q = np.asarray(episode.joints["values"], dtype=np.float64)
                except (TypeError, ValueError):
                    raise InputError("joints.values must be a table of numbers", source=episode.path) from None
                if q.ndim != 2 or q.shape != (episode.T, len(jn)):
                    raise InputError(f"joints.values is {'x'.join(map(str, q.shape))}, expected {episode.T} steps x "
                                     f"{len(jn)} joints", source=episode.path)
                q = q[:, [jn.index(n) for n in names]]
                bad = np.flatnonzero(~np.isfinite(q).all(axis=1))
                if bad.size:
                    # one NaN ray reaches every step through attention: refuse rather than predict NaN
                    raise InputError(f"joints of view '{view}' are not finite at step(s) "
                                     f"{', '.join(map(str, bad[:5]))}", source=episode.path)
                T_world_cam = rig.T_world_cam(view, q)
            else:
                T_world_cam = np.broadcast_to(rig.T_world_cam(view), (episode.T, 4, 4))
        imgs = episode.frames(view)
        if (imgs.shape[2], imgs.shape[1]) != (cam.width, cam.height):
            raise InputError(f"view '{view}' frames are {imgs.shape[2]}x{imgs.shape[1]}, the camera is "
                             f"{cam.width}x{cam.height}", source=episode.path)
        hw = input_hw(cam, resize=resize, image_size=image_size)
        small = resize_frames(imgs, hw, resize=resize)
        sizes[view] = hw
        frames.append(torch.from_numpy(small).permute(0, 3, 1, 2).float() / 255.0)        # (T, 3, H, W)
        rays.append(camera_token_rays(cam, T_world_cam, image_size=hw))                     # (T, N, 6)
    if len(set(sizes.values())) > 1:
        raise InputError("views resize to different model inputs ("
                         + ", ".join(f"{v} {h}x{w}" for v, (h, w) in sizes.items())
                         + "); predict one view at a time (--views) or use --resize square", source=episode.path)
    return torch.stack(frames, dim=1)[None], torch.stack(rays, dim=1)[None]


def _prepared(model: AnyviewMeter, episode: Episode, *, views, rig, sequence, resize, tokenizer):
    """(views, prompt, frames (1, T, V, 3, H, W), rays (1, T, V, N, 6), settings) of an episode,
    as ``predict_episode`` feeds it."""
    from .backbone import backbone_defaults

    views = views or episode.views
    twice = sorted({v for v in views if list(views).count(v) > 1})
    if twice:
        raise InputError(f"view(s) {', '.join(twice)} given twice", source=episode.path)
    if rig is not None and not any(v in rig.cameras for v in views):
        # the rig overrides cameras by view name: one that names none of them would be ignored
        raise InputError(f"the rig has no camera named like the views ({', '.join(views)}; rig: "
                         f"{', '.join(rig.cameras)})", source=rig.source or episode.path)
    unknown = [v for v in views if v not in episode.cameras]
    if unknown:
        raise InputError(f"unknown view(s) {', '.join(unknown)} (episode has {', '.join(episode.views)})",
                         source=episode.path)
    defaults = backbone_defaults(model.config.backbone)
    resize = resize or defaults.resize
    prompt = encode_prompt(model, episode.task, sequence=sequence, tokenizer=tokenizer)
    frames, rays = episode_inputs(episode, views, image_size=model.config.image_size, rig=rig, resize=resize)
    settings = {"backbone": defaults.kind, "bin_centres": model.bin_convention,
                "sequence": sequence_name(prompt), "resize": resize,
                "input_hw": list(frames.shape[-2:])}
    return views, prompt, frames, rays, settings


@torch.no_grad()
def predict_episode(model: AnyviewMeter, episode: Episode, *, views: list[str] | None = None, rig=None,
                    sequence: SequenceForm | None = None, resize: ResizeMode | None = None,
                    tokenizer: str | Path | None = None) -> dict:
    """``{"progress": [T], "views": [...], "per_view": {view: [T]}, "settings": {...}}`` (causal at
    every step). ``sequence`` / ``resize`` default to the backbone's (``backbone_defaults``)."""
    views, prompt, frames, rays, settings = _prepared(model, episode, views=views, rig=rig, sequence=sequence,
                                                      resize=resize, tokenizer=tokenizer)
    model.eval()
    out = model(frames, [prompt], rays)
    check_finite_progress(out["progress"], source=episode.path)
    per_view = out["per_view"][0]                                                       # (T, V)
    return {"progress": out["progress"][0].tolist(), "views": views,
            "per_view": {v: per_view[:, k].tolist() for k, v in enumerate(views)}, "settings": settings}


def check_finite_progress(progress: torch.Tensor, *, source) -> None:
    """Refuse NaN or infinite predicted progress (a non-finite input or weight upstream) rather
    than write it: JSON has no NaN, and a NaN score would rank or average silently."""
    if not torch.isfinite(progress).all():
        raise InputError("the model's progress is not finite (NaN or inf): a non-finite input or weight",
                         source=source)


def window_indices(t: int, window: int) -> np.ndarray:
    """(window,) frame indices of the clip that scores frame ``t``: ``linspace(0, t, window)``
    rounded, first and last frame always in (LeRobot's ``compute_rabc_weights`` frame-steps rule)."""
    return np.linspace(0, t, window).round().astype(np.int64)


@torch.no_grad()
def predict_episode_windows(model: AnyviewMeter, episode: Episode, *, window: int, batch: int = 8,
                            views: list[str] | None = None, rig=None, sequence: SequenceForm | None = None,
                            resize: ResizeMode | None = None, tokenizer: str | Path | None = None) -> dict:
    """``predict_episode``'s output where ``progress[t]`` is the last frame's readout of a clip of
    ``window`` frames spread over 0..t (``window_indices``): one fixed-size forward per frame, so
    the cost grows linearly with the episode's length (the whole-episode forward grows with its
    square), batched ``batch`` clips at a time. Still causal: frame t's value sees frames <= t."""
    if window < 2:
        raise InputError(f"--window must be at least 2 frames, got {window}", key="--window")
    views, prompt, frames, rays, settings = _prepared(model, episode, views=views, rig=rig, sequence=sequence,
                                                      resize=resize, tokenizer=tokenizer)
    model.eval()
    T = frames.shape[1]
    progress, per_view = np.empty(T), np.empty((T, len(views)))
    for start in range(0, T, batch):
        ts = list(range(start, min(T, start + batch)))
        idx = torch.from_numpy(np.stack([window_indices(t, window) for t in ts]))          # (b, window)
        out = model(frames[0][idx], [prompt] * len(ts), rays[0][idx])                      # (b, window, V, ...)
        check_finite_progress(out["progress"], source=episode.path)
        progress[ts] = out["progress"][:, -1].float().numpy()
        per_view[ts] = out["per_view"][:, -1].float().numpy()                              # (b, V)
    return {"progress": progress.tolist(), "views": views,
            "per_view": {v: per_view[:, k].tolist() for k, v in enumerate(views)},
            "settings": dict(settings, window=window)}
