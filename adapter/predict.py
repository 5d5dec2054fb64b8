"""Offline prediction on an episode folder (``anyview predict``)."""

from __future__ import annotations

import cv2
import numpy as np
import torch

from rigtools.episode import Episode
from rigtools.errors import InputError
from rigtools.rays import camera_token_rays

from .model import AnyviewMeter

# Robometer's progress prompt (robometer/data/collators/rbm_heads.py; LeRobot's processor_robometer.py)
PROGRESS_PROMPT = ("The task for the robot is '{task}'. Given the trajectory video, predict the task progress at "
                   "each frame, how far along the robot is towards completing the task, a float between 0 and 1, "
                   "where 0 is the starting state and 1 is when the task is completed. If the robot is not "
                   "performing the same task, predict 0 progress.")
# With a real tokenizer the prompt opens Qwen's user turn, as Robometer's chat template does.
CHAT_USER_PREFIX = "<|im_start|>user\n"
# Byte-level backbones without a tokenizer (tiny, tiny-base, random 4B) use a short prompt: one
# token per byte would make Robometer's 330-character prompt longer than a clip's frames.
SHORT_PROMPT = "Task: {task}\nPredict the task progress, from 0 to 1, after each frame."


def encode_prompt(model: AnyviewMeter, task: str) -> list[int]:
    """Prompt token ids: Robometer's prompt through the checkpoint's tokenizer, or the short
    prompt as bytes for backbones without one."""
    backbone = model.config.backbone
    from .backbone import backbone_folder, read_base_info

    folder = backbone_folder(backbone)
    info = None if folder is None else read_base_info(folder)
    if backbone in ("tiny", "qwen3-vl-4b") or (info is not None and info.get("prompt") == "bytes"):
        limit = 151_000 if backbone == "qwen3-vl-4b" else 255
        return [min(b, limit) for b in SHORT_PROMPT.format(task=task).encode("utf-8")]
    from transformers import AutoTokenizer
    try:
        tok = AutoTokenizer.from_pretrained(str(folder), local_files_only=True)
    except Exception as exc:  # noqa: BLE001
        raise InputError(f"cannot load the tokenizer: {str(exc).splitlines()[0]}", source=backbone) from None
    return tok(CHAT_USER_PREFIX + PROGRESS_PROMPT.format(task=task), add_special_tokens=False)["input_ids"]


def episode_inputs(episode: Episode, views: list[str], *, image_size: int = 256, rig=None
                   ) -> tuple[torch.Tensor, torch.Tensor]:
    """Frames (1, T, V, 3, S, S) in [0, 1] (plain stretch) and rays (1, T, V, N, 6).

    With ``rig``, a view named like a rig camera takes that camera's intrinsics and pose (a
    mounted one through the episode's recorded joints).
    """
    frames, rays = [], []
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
                q = np.asarray(episode.joints["values"], dtype=np.float64)[:, [jn.index(n) for n in names]]
                T_world_cam = rig.T_world_cam(view, q)
            else:
                T_world_cam = np.broadcast_to(rig.T_world_cam(view), (episode.T, 4, 4))
        imgs = episode.frames(view)
        if (imgs.shape[2], imgs.shape[1]) != (cam.width, cam.height):
            raise InputError(f"view '{view}' frames are {imgs.shape[2]}x{imgs.shape[1]}, the camera is "
                             f"{cam.width}x{cam.height}", source=episode.path)
        small = np.stack([cv2.resize(im, (image_size, image_size), interpolation=cv2.INTER_AREA) for im in imgs])
        frames.append(torch.from_numpy(small).permute(0, 3, 1, 2).float() / 255.0)        # (T, 3, S, S)
        rays.append(camera_token_rays(cam, T_world_cam, image_size=(image_size, image_size)))  # (T, N, 6)
    return torch.stack(frames, dim=1)[None], torch.stack(rays, dim=1)[None]


@torch.no_grad()
def predict_episode(model: AnyviewMeter, episode: Episode, *, views: list[str] | None = None, rig=None) -> dict:
    """``{"progress": [T], "views": [...], "per_view": {view: [T]}}`` (causal at every step)."""
    views = views or episode.views
    unknown = [v for v in views if v not in episode.cameras]
    if unknown:
        raise InputError(f"unknown view(s) {', '.join(unknown)} (episode has {', '.join(episode.views)})",
                         source=episode.path)
    frames, rays = episode_inputs(episode, views, image_size=model.config.image_size, rig=rig)
    model.eval()
    out = model(frames, [encode_prompt(model, episode.task)], rays)
    per_view = out["per_view"][0]                                                       # (T, V)
    return {"progress": out["progress"][0].tolist(), "views": views,
            "per_view": {v: per_view[:, k].tolist() for k, v in enumerate(views)}}


def cmd_predict(args) -> int:
    import json

    from rigtools.episode import read_episode
    from rigtools.io import check_output, write_text_atomic
    from rigtools.rig import load_rig

    from .checkpoint import load_checkpoint

    out = check_output(args.out, args.episode)
    episode = read_episode(args.episode)
    rig = load_rig(args.rig) if args.rig else None
    model = load_checkpoint(args.checkpoint)
    views = [v.strip() for v in args.views.split(",")] if args.views else None
    pred = predict_episode(model, episode, views=views, rig=rig)
    write_text_atomic(out, json.dumps(pred))
    print(f"wrote progress for {episode.T} steps of {', '.join(pred['views'])} to {out}")
    return 0


def register(cli) -> None:
    p = cli.command("predict", handler=cmd_predict,
                    help="Predict per-frame progress of an episode (causal: progress[t] uses frames 0..t only).",
                    example="anyview predict --checkpoint runs/p1/best --episode data/ep_0001 --out pred.json")
    p.add_argument("--checkpoint", required=True, help="adapter checkpoint folder")
    p.add_argument("--episode", required=True, help="episode folder (episode.json + frames)")
    p.add_argument("--views", help="comma-separated views (default: all, in the episode's order)")
    p.add_argument("--rig", help="rig file whose cameras override the episode's (by view name)")
    p.add_argument("--out", required=True, help="output JSON")
