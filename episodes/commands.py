"""``anyview data ...``: simulated datasets, camera batteries, real-robot imports."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from rigtools.errors import InputError

GROUP_HELP = "Datasets: simulated episodes, camera batteries, real-robot imports."


def _fractions(text: str, names: tuple[str, ...], flag: str) -> tuple[float, ...]:
    """``a,b,c`` or ``name=a,name=b,...`` into fractions summing to 1."""
    parts = [p.strip() for p in text.split(",") if p.strip()]
    values = dict.fromkeys(names, 0.0)
    try:
        if all("=" in p for p in parts):
            for p in parts:
                k, v = p.split("=", 1)
                if k not in values:
                    raise InputError(f"unknown name '{k}' (known: {', '.join(names)})", key=flag)
                values[k] = float(v)
        elif len(parts) == len(names):
            values = dict(zip(names, map(float, parts)))
        else:
            raise InputError(f"needs {len(names)} numbers ({','.join(names)}) or name=value pairs", key=flag)
    except InputError:
        raise                                  # an InputError is a ValueError: keep its own message
    except ValueError:
        raise InputError(f"cannot read '{text}' as numbers", key=flag) from None
    total = sum(values.values())
    if not math.isfinite(total) or total <= 0 or not all(v >= 0 for v in values.values()):     # NaN fails both
        raise InputError("needs finite non-negative numbers with a positive sum", key=flag)
    return tuple(values[k] / total for k in names)


def _show_progress() -> bool:
    """Progress bars only on a terminal: piped or captured, stderr carries just the one-line error."""
    return sys.stderr.isatty()


def cmd_sim(args: argparse.Namespace) -> int:
    from rigtools.rig import check_camera_name, load_rig

    from .batteries import rig_groups
    from .sim import SimSettings, generate, task_spec

    task_spec(args.task)
    rig = load_rig(args.cameras)
    for name in rig.cameras:                  # each names a view folder of every episode
        check_camera_name(name, source=args.cameras)
    if args.episodes <= 0:
        raise InputError(f"--episodes must be positive, got {args.episodes}")
    if args.frames < 2:
        raise InputError(f"--frames must be at least 2, got {args.frames}")
    if args.only_split not in (None, "train", "val", "test"):
        raise InputError("--only-split must be train, val or test")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise InputError("exists and is not a folder", source=out)
    if out.is_dir() and not (out / "dataset.json").exists() and any(out.iterdir()):
        raise InputError("is a non-empty folder that is not a dataset (no dataset.json); use a new --out", source=out)
    settings = SimSettings(task=args.task, episodes=args.episodes, frames=args.frames, seed=args.seed,
                           mix=_fractions(args.mix, ("success", "recovery", "failure"), "--mix"),
                           split=_fractions(args.split, ("train", "val", "test"), "--split"),
                           only_split=args.only_split, show_goal=not args.hide_goal,
                           views_per_episode=args.views_per_episode,
                           always_groups=tuple(g for g in args.always_group.split(",") if g),
                           failure_labels=args.failure_labels)
    if args.views_per_episode is not None and args.views_per_episode <= 0:
        raise InputError(f"--views-per-episode must be positive, got {args.views_per_episode}")
    groups = rig_groups(args.cameras, rig.cameras)
    if settings.always_groups != SimSettings.always_groups:   # a rig need not have a canonical group
        known = set(groups.values())
        missing = next((g for g in settings.always_groups if g not in known), None) if settings.always_groups else ""
        if missing is not None:
            raise InputError(f"--always-group {args.always_group}: the rig has no camera group '{missing}' "
                             f"(groups: {', '.join(sorted(known))})", source=args.cameras)
    manifest = generate(settings, rig=rig, rig_text=Path(args.cameras).read_text(), out=out, workers=args.workers,
                        groups=groups)
    eps = manifest["episodes"]
    by = {k: sum(e["kind"] == k for e in eps) for k in ("success", "recovery", "failure")}
    print(f"wrote {len(eps)} episodes ({by['success']} success, {by['recovery']} recovery, {by['failure']} failure; "
          f"views {', '.join(rig.cameras)}) to {out}")
    print(split_summary(settings))
    return 0


def split_summary(settings) -> str:
    """One line: executions per split, and the splits the fractions left empty that were given one."""
    from .clips import SPLITS
    from .sim import planned_executions

    items = planned_executions(settings)
    counts = {s: sum(it["split"] == s for it in items) for s in SPLITS}
    line = "splits: " + ", ".join(f"{counts[s]} {s}" for s in SPLITS) + " executions"
    filled = sorted({it["split"] for it in items if it["filled"]})
    if filled:
        line += (f" ({', '.join(filled)}: none at these fractions, so one execution was moved there; every split "
                 "has at least one)")
    return line


def cmd_cameras(args: argparse.Namespace) -> int:
    from rigtools.io import check_output

    from .batteries import BatteryConfig, battery, save_battery

    out = check_output(args.out)
    if args.size_px < 16:
        raise InputError(f"--size-px {args.size_px}: cameras need at least 16 x 16 pixels")
    cams, groups = battery(args.kind, task=args.task, n=args.n, wrist=args.wrist, seed=args.seed,
                           canonical=args.canonical, config=BatteryConfig(size_px=args.size_px))
    save_battery(out, cams, groups)
    print(f"wrote {len(cams)} cameras ({', '.join(f'{g}: {len(v)}' for g, v in groups.items())}) to {out}")
    return 0


def state_spec(args: argparse.Namespace):
    """The ``StateSpec`` of the import flags (``--joint-columns``, ``--state-format`` ...)."""
    from .real import StateSpec

    split = lambda text: tuple(c.strip() for c in text.split(",") if c.strip()) if text else None  # noqa: E731
    return StateSpec(joint_columns=split(args.joint_columns), state_format=args.state_format,
                     state_link=args.state_link, state_columns=split(args.state_columns), euler=args.euler,
                     units=args.units)


def add_lerobot_flags(p) -> None:
    """The flags that say how a LeRobot dataset is read (``data import-lerobot``, ``score --lerobot``)."""
    from rigtools.logs import POSE_FORMATS

    from .real import TASK_RULES

    p.add_argument("--cameras", help="camera key=rig camera pairs, comma separated (video or image features)")
    p.add_argument("--task", default=None, help="instruction text for every episode (default: by --task-rule)")
    p.add_argument("--task-rule", choices=tuple(TASK_RULES), default="join",
                   help="the instruction when an episode's frames carry tasks: "
                        + "; ".join(f"{k}: {v}" for k, v in TASK_RULES.items())
                        + " (each task and its frame range is kept in episode.json meta.tasks)")
    p.add_argument("--joint-columns", help="observation.state entries holding panda_joint1..7, in order (names, or "
                   "0-based positions for an unnamed state); default: found by name, never by position")
    p.add_argument("--state-format", choices=tuple(f for f in POSE_FORMATS if f != "tum"),
                   help="the state holds the pose T_world_<--state-link>, read as calib handeye --poses reads a row: "
                        "xyzq: x,y,z,qx,qy,qz,qw; matrix4x4: 16 numbers, row-major; libfranka: 16 numbers, "
                        "column-major (O_T_EE); xyzeuler: x,y,z and three angles (--euler); xyzrotvec: x,y,z and a "
                        "rotation vector")
    p.add_argument("--state-link", help="with --state-format: the link whose pose the state holds (e.g. panda_hand_tcp "
                   "for libfranka's O_T_EE), rigidly attached to the wrist camera's mount")
    p.add_argument("--state-columns", help="with --state-format: the state entries holding the pose, in the format's "
                   "order (default for xyzq: x,y,z,qx,qy,qz,qw by name)")
    p.add_argument("--euler", default="xyz", help="axis order of the angles for --state-format xyzeuler")
    p.add_argument("--units", default=None, help="LENGTH,ANGLE of a pose state, e.g. mm,deg (default m, and rad "
                   "for xyzrotvec; xyzeuler needs it: its angles may be either)")


def cmd_import_lerobot(args: argparse.Namespace) -> int:
    from .real import import_lerobot

    if not args.cameras:
        raise InputError("needs --cameras key=rig_camera pairs", key="--cameras")
    manifest = import_lerobot(args.dataset, rig_path=args.rig, out=args.out, camera_map=args.cameras,
                              task=args.task, task_rule=args.task_rule, state=state_spec(args), seed=args.seed,
                              full_at=args.full_at, progress=_show_progress())
    print(f"imported {len(manifest['episodes'])} episodes to {args.out}")
    return 0


def cmd_import_folder(args: argparse.Namespace) -> int:
    from .real import import_folder

    manifest = import_folder(args.folder, rig_path=args.rig, out=args.out, task=args.task, seed=args.seed,
                             full_at=args.full_at, cameras=args.cameras, progress=_show_progress())
    print(f"imported {len(manifest['episodes'])} episodes to {args.out}")
    return 0


def register(cli) -> None:
    from .labels import FAILURE_LABELS

    p = cli.command("sim", group="data", group_help=GROUP_HELP, handler=cmd_sim,
                    help="Simulate a task on ManiSkill's CPU backend and render it from a rig's cameras.",
                    example="anyview data sim --task PickCube-v1 --cameras rigs/train.yaml --episodes 600 "
                            "--workers 2 --out data/pick_train")
    p.add_argument("--task", required=True, help="PickCube-v1 | PushCube-v1 | StackCube-v1 | PegInsertionSide-v1")
    p.add_argument("--cameras", required=True, help="rig file: its cameras are the rendered views")
    p.add_argument("--episodes", type=int, required=True, help="number of executions")
    p.add_argument("--frames", type=int, default=32, help="frames per episode (uniform subsample)")
    p.add_argument("--seed", type=int, default=0, help="base seed (the same seed plans the same executions)")
    p.add_argument("--mix", default="success=0.6,recovery=0.2,failure=0.2", help="kinds of executions")
    p.add_argument("--split", default="train=0.7,val=0.1,test=0.2", help="split fractions (by execution)")
    p.add_argument("--only-split", default=None, help="render only this split's executions (e.g. test, for a battery)")
    p.add_argument("--views-per-episode", type=int, default=None,
                   help="render each execution from this many rig cameras drawn at random (plus the cameras of "
                        "--always-group); default all")
    p.add_argument("--always-group", default="canonical",
                   help="camera groups rendered in every execution when --views-per-episode draws the others "
                        "(comma-separated; e.g. wrist)")
    p.add_argument("--workers", type=int, default=1, help="parallel processes")
    p.add_argument("--hide-goal", action="store_true", help="keep the goal marker hidden as ManiSkill does")
    p.add_argument("--failure-labels", choices=FAILURE_LABELS, default="masked",
                   help="masked: failures unlabelled (progress null, the paper's masking); stages: labelled by the "
                        "task's stage progress (no running maximum, at most 0.95, never success), outcome failure "
                        "and meta.failure_labels kept so they stay told apart from successes")
    p.add_argument("--out", required=True, help="dataset folder (re-run the same command to resume)")

    p = cli.command("cameras", group="data", group_help=GROUP_HELP, handler=cmd_cameras,
                    help="Write a camera battery (training cameras, the 17-camera test battery, or the canonical "
                         "camera) as a rig file with group names.",
                    example="anyview data cameras --kind test --task PickCube-v1 --out battery.yaml")
    p.add_argument("--kind", choices=("train", "test", "canonical"), required=True)
    p.add_argument("--task", default="PickCube-v1", help="picks the workspace centre and seen elevations")
    p.add_argument("--n", type=int, default=16, help="number of training cameras")
    p.add_argument("--wrist", action="store_true", help="add a wrist camera on panda_hand")
    p.add_argument("--canonical", action="store_true", help="add the canonical camera to a training battery")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--size-px", type=int, default=256,
                   help="square image size of every camera (render at the model's input size, e.g. 128, instead "
                        "of rendering 256 and stretching; same rays)")
    p.add_argument("--out", required=True, help="rig file to write")

    p = cli.command("import-lerobot", group="data", group_help=GROUP_HELP, handler=cmd_import_lerobot,
                    help="Import a LeRobot v3 dataset (parquet + mp4 or embedded images, joint or pose states) as "
                         "episode folders; every per-frame feature (gripper, action) kept under episode.json state.",
                    example="anyview data import-lerobot --dataset ~/lerobot/franka_pick --rig rig.yaml "
                            "--cameras observation.images.front=fixed,observation.images.wrist=wrist --out data/real  "
                            "(a Cartesian state: --state-format xyzq --state-link panda_hand_tcp)")
    p.add_argument("--dataset", required=True, help="LeRobot v3 dataset root (meta/info.json, data/, videos/)")
    p.add_argument("--rig", required=True, help="rig file with the cameras' intrinsics and poses")
    add_lerobot_flags(p)
    p.add_argument("--seed", type=int, default=0, help="split seed")
    p.add_argument("--full-at", type=float, default=0.95, help="fraction of an episode where progress reaches 1")
    p.add_argument("--out", required=True, help="dataset folder")

    p = cli.command("import-folder", group="data", group_help=GROUP_HELP, handler=cmd_import_folder,
                    help="Import recordings stored as FOLDER/<episode>/<camera>/*.png + joints.csv.",
                    example="anyview data import-folder --folder recordings/ --rig rig.yaml --task \"pick the cube\" --out data/real")
    p.add_argument("--folder", required=True, help="one sub-folder per episode")
    p.add_argument("--rig", required=True, help="rig file; its camera names are the view folders")
    p.add_argument("--cameras", default=None,
                   help="the rig cameras to import, comma separated, each CAMERA or FOLDER=CAMERA (a view folder "
                        "named otherwise, e.g. Wrist=wrist); each in every episode, other folders ignored. Default: "
                        "every episode sub-folder holding images, each named as a rig camera, the same in every "
                        "episode")
    p.add_argument("--task", required=True, help="instruction text")
    p.add_argument("--seed", type=int, default=0, help="split seed")
    p.add_argument("--full-at", type=float, default=0.95, help="fraction of an episode where progress reaches 1")
    p.add_argument("--out", required=True, help="dataset folder")
