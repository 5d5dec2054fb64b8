"""Simulated multi-camera episodes on ManiSkill's CPU backend (the paper's section IV-A).

One episode is one physical execution, rendered from every camera of a rig file. An execution is
planned first in a state-only environment with ManiSkill's bundled motion planners
(``mani_skill.examples.motionplanning.panda.solutions``), recording the simulator state and the
task state at every control step; labels come from that stepped state (never from re-set states:
ManiSkill's contact tests read false right after ``set_state_dict``). The chosen frames are then
re-set into a second environment that carries the rig's cameras and rendered.

Kinds of execution:
- ``success``: the bundled plan, kept only when the task reports success.
- ``recovery``: a first attempt is disturbed (grasp tasks: the gripper opens while it carries the
  object; PushCube: the joint targets are offset so the push goes astray), then the bundled planner
  re-plans from where things are and completes. Kept only when it ends in success.
- ``failure`` (progress null): ``truncated`` (a success plan stopped before success),
  ``perturbed`` (joint targets offset from some step on, never re-planned) or ``dropped`` (grasp
  tasks: the object is dropped and nothing is re-planned). Kept only when it does not succeed.

Every view is rendered as a pinhole camera with the rig's ``K`` at its own size; a camera whose rig
model has distortion gets its image warped to that lens model (pixels whose ray leaves the
pinhole frame are black). ``world`` is the robot base (``sim_frames``).
"""

from __future__ import annotations

import contextlib
import importlib
import json
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Literal

import numpy as np

from rigtools.camera import Camera
from rigtools.episode import episode_to_dict
from rigtools.errors import InputError
from rigtools.rig import Rig

from .labels import FailureLabels, progress_labels
from .sim_frames import T_from_pq_wxyz, T_sim_cam_for_fixed, T_world_cam_from_extrinsic_cv, points_world_from_sim, \
    sapien_camera_pose, sapien_intrinsic

Kind = Literal["success", "recovery", "failure"]
FAILURE_MODES = ("truncated", "perturbed", "dropped")


# ---- tasks -----------------------------------------------------------------------------------

@dataclass(frozen=True)
class TaskSpec:
    """What the toolkit knows about one ManiSkill task.

    Attributes:
        env_id: ManiSkill id.
        instruction: the task prompt stored in episode.json.
        solution: module of the bundled motion-planning solution (its ``solve(env, seed)``).
        grasps: whether the task holds its object (recovery by dropping it; ``dropped`` failures).
        goal_attr: the scene actor hidden from sensor cameras by default that we show (or None).
    """

    env_id: str
    instruction: str
    solution: str
    grasps: bool = True
    goal_attr: str | None = None

    def env_class(self):
        from mani_skill.envs import tasks
        names = {"PickCube-v1": "PickCubeEnv", "PushCube-v1": "PushCubeEnv", "StackCube-v1": "StackCubeEnv",
                 "PegInsertionSide-v1": "PegInsertionSideEnv"}
        return getattr(tasks, names[self.env_id])


_SOLUTIONS = "mani_skill.examples.motionplanning.panda.solutions"
TASKS: dict[str, TaskSpec] = {
    "PickCube-v1": TaskSpec("PickCube-v1", "Pick up the red cube and move it to the green goal.",
                            f"{_SOLUTIONS}.pick_cube", goal_attr="goal_site"),
    "PushCube-v1": TaskSpec("PushCube-v1", "Push the cube into the red and white target.",
                            f"{_SOLUTIONS}.push_cube", grasps=False),
    "StackCube-v1": TaskSpec("StackCube-v1", "Stack the red cube on top of the green cube.",
                             f"{_SOLUTIONS}.stack_cube"),
    "PegInsertionSide-v1": TaskSpec("PegInsertionSide-v1", "Insert the peg into the hole in the box from the side.",
                                    f"{_SOLUTIONS}.peg_insertion_side"),
}


def task_spec(task: str) -> TaskSpec:
    """The spec of a known task, else an InputError listing them."""
    if task not in TASKS:
        raise InputError(f"unknown task '{task}' (known: {', '.join(TASKS)})", key="--task")
    return TASKS[task]


def _np(x) -> np.ndarray:
    return np.asarray(x.detach().cpu().numpy() if hasattr(x, "detach") else x, dtype=np.float64)


def task_state_sim(env_id: str, env, info: dict) -> dict[str, np.ndarray]:
    """Task state behind the labels at the current step, positions in the scene frame.

    Returns a dict of 1-D arrays: ``tcp_pos``, ``obj_pos`` (the manipulated object's centre),
    ``goal_pos``, ``is_grasped``, ``success`` and, per task, ``carry_pos`` / ``is_on_target``.
    """
    u = env.unwrapped
    tcp = _np(u.agent.tcp.pose.p)[0]
    success = _np(info["success"]).reshape(-1)[:1] > 0.5
    if env_id == "PickCube-v1":
        obj, goal = u.cube, _np(u.goal_site.pose.p)[0]
    elif env_id == "PushCube-v1":
        obj, goal = u.obj, _np(u.goal_region.pose.p)[0]
    elif env_id == "StackCube-v1":
        obj = u.cubeA
        goal = _np(u.cubeB.pose.p)[0] + np.array([0.0, 0.0, 2 * float(_np(u.cube_half_size)[2])])
    elif env_id == "PegInsertionSide-v1":
        obj, goal = u.peg, _np(u.box_hole_pose.p)[0]
    else:  # pragma: no cover - guarded by task_spec
        raise KeyError(env_id)
    out = {"tcp_pos": tcp, "obj_pos": _np(obj.pose.p)[0], "goal_pos": goal, "success": success}
    out["is_grasped"] = (_np(u.agent.is_grasping(obj)).reshape(-1)[:1] > 0.5) if TASKS[env_id].grasps \
        else np.zeros(1, bool)
    if env_id == "StackCube-v1":
        out["is_on_target"] = _np(info["is_cubeA_on_cubeB"]).reshape(-1)[:1] > 0.5
    if env_id == "PegInsertionSide-v1":
        out["carry_pos"] = _np(u.peg_head_pos)[0]
    return out


# ---- cameras ---------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class SimCamera:
    """A rig camera as the simulator renders it.

    Attributes:
        name: view name.
        camera: the rig's lens model (rendered pinhole with its K, then warped if distorted).
        T_parent_cam: (4, 4) OpenCV pose in ``world`` (fixed) or in the ``mount`` link.
        mount: link name or None.
    """

    name: str
    camera: Camera
    T_parent_cam: np.ndarray
    mount: str | None = None


def sim_cameras(rig: Rig) -> list[SimCamera]:
    """The rig's cameras for the simulator, checked (a pose, the builtin Panda)."""
    if rig.urdf not in (None, "builtin:franka_panda"):
        raise InputError(f"data sim simulates ManiSkill's Panda: the rig's robot must be builtin:franka_panda, "
                         f"not {rig.urdf}", source=rig.source, key="robot.urdf")
    out = []
    for name, cam in rig.cameras.items():
        if not cam.has_pose:
            raise InputError("has intrinsics but no pose: calibrate it with anyview calib handeye first",
                             source=rig.source, camera=name)
        out.append(SimCamera(name, cam.camera, np.asarray(cam.T_parent_cam, dtype=np.float64), cam.mount))
    return out


def lens_warp_maps(camera: Camera) -> tuple[np.ndarray, np.ndarray] | None:
    """cv2.remap maps from a pinhole render with ``camera.K`` to ``camera``'s lens model.

    Returns:
        (map_x, map_y), each (H, W) float32, or None for a camera without distortion.
    """
    if camera.model == "pinhole" or not np.any(camera.dist):
        return None
    v, u = np.mgrid[0:camera.height, 0:camera.width].astype(np.float64)
    d_cam = camera.unproject(np.stack([u, v], axis=-1))   # (H, W, 3), NaN where no inverse
    with np.errstate(invalid="ignore", divide="ignore"):
        ok = d_cam[..., 2] > 1e-6
        x = np.where(ok, d_cam[..., 0] / d_cam[..., 2], np.nan)
        y = np.where(ok, d_cam[..., 1] / d_cam[..., 2], np.nan)
    K = camera.K
    map_x = K[0, 0] * x + K[0, 1] * y + K[0, 2]
    map_y = K[1, 1] * y + K[1, 2]
    bad = ~np.isfinite(map_x) | ~np.isfinite(map_y)
    map_x[bad], map_y[bad] = -1e6, -1e6                    # outside: remap's constant border (black)
    return map_x.astype(np.float32), map_y.astype(np.float32)


# ---- environments ----------------------------------------------------------------------------

def make_env(spec: TaskSpec, *, cameras: list[SimCamera] | None, show_goal: bool = True):
    """A ManiSkill env of ``spec`` on the CPU backend (pd_joint_pos), optionally with the rig's cameras.

    With ``cameras=None`` the env observes state only (for planning); otherwise its sensors are
    exactly the rig's cameras (the task's default camera is dropped).
    """
    import gymnasium as gym  # noqa: F401 - ManiSkill registers on import
    import sapien
    from mani_skill.sensors.camera import CameraConfig

    base = spec.env_class()
    cams = list(cameras or [])

    class AnyviewTask(base):
        @property
        def _default_sensor_configs(self):
            if not cams:
                return super()._default_sensor_configs
            T_sim_world = T_from_pq_wxyz(_np(self.agent.robot.pose.raw_pose)[0])
            configs = []
            for c in cams:
                if c.mount is None:
                    pose, mount = T_sim_cam_for_fixed(T_sim_world, c.T_parent_cam), None
                else:
                    links = self.agent.robot.links_map
                    if c.mount not in links:
                        raise InputError(f"link '{c.mount}' is not a link of ManiSkill's Panda "
                                         f"(links: {', '.join(links)})", camera=c.name, key="mount")
                    pose, mount = sapien_camera_pose(c.T_parent_cam), links[c.mount]
                configs.append(CameraConfig(uid=c.name, pose=sapien.Pose(pose), width=c.camera.width,
                                            height=c.camera.height, intrinsic=sapien_intrinsic(c.camera.K), near=0.01, far=10.0,
                                            mount=mount))
            return configs

        def _load_scene(self, options: dict):
            super()._load_scene(options)
            if show_goal and spec.goal_attr is not None:
                goal = getattr(self, spec.goal_attr)
                self._hidden_objects = [o for o in self._hidden_objects if o is not goal]

    AnyviewTask.__name__ = f"Anyview{base.__name__}"
    obs_mode = "rgb" if cams else "state"
    # robot_uids="panda": StackCube / PegInsertionSide default to panda_wristcam, whose camera and
    # its mesh would render beside the rig's cameras (and show up in their images)
    return AnyviewTask(obs_mode=obs_mode, sim_backend="cpu", render_backend="cpu", control_mode="pd_joint_pos",
                       num_envs=1, robot_uids="panda")


def _clone_state(state):
    if isinstance(state, dict):
        return {k: _clone_state(v) for k, v in state.items()}
    return state.clone() if hasattr(state, "clone") else state


class _Abort(Exception):
    """Stops a planner mid-way (a disturbance that ends the first attempt, or a truncation)."""


def _recorder_class():
    import gymnasium as gym

    class Recorder(gym.Wrapper):
        """Records the sim state and task state after every step; can edit actions; can keep state on reset."""

        def __init__(self, env, env_id: str):
            super().__init__(env)
            self.env_id = env_id
            self.hook: Callable | None = None
            self.keep_state = False
            self.max_steps: int | None = None

        def reset(self, **kwargs):
            if self.keep_state:  # a re-plan: the bundled solve() resets first; keep the world as it is
                return None, {}
            # rebuild the scene: PhysX keeps contact caches across plain resets, and executions
            # must not depend on what this process simulated before (resume == fresh run)
            options = dict(kwargs.pop("options", None) or {}, reconfigure=True)
            obs, info = self.env.reset(options=options, **kwargs)
            self.sim_states, self.records = [], []
            self._snap(info)
            return obs, info

        def step(self, action):
            if self.max_steps is not None and len(self.records) - 1 >= self.max_steps:
                raise _Abort("step limit")
            action = np.array(action, dtype=np.float32).reshape(-1)
            if self.hook is not None:
                action = self.hook(len(self.records) - 1, action, self)
            out = self.env.step(action)
            self._snap(out[-1])
            return out

        def _snap(self, info):
            u = self.env.unwrapped
            rec = task_state_sim(self.env_id, self.env, info)
            rec["qpos"] = _np(u.agent.robot.get_qpos())[0]
            self.records.append(rec)
            self.sim_states.append(_clone_state(u.get_state_dict()))

    return Recorder


@dataclass
class Execution:
    """One planned execution: per-step records (scene frame) and simulator states."""

    env_seed: int
    kind: Kind
    mode: str
    records: list[dict]
    sim_states: list[Any]
    joint_names: list[str]
    T_sim_world: np.ndarray
    dt_s: float
    detail: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return len(self.records)

    @property
    def success(self) -> bool:
        return bool(self.records[-1]["success"][0])


# mplib 0.1.1's screw planner loops `while True` until the twist is reached, which near a
# singular configuration it never is: a plan that takes this long is abandoned like a failed one
# (the caller draws the next seed). Normal plans take 0.2-3 s on 2 cores.
PLAN_TIMEOUT_S = 120.0


# A screw plan that crawled near a singularity can come back with a path of thousands of
# waypoints; TOPP's time-parameterisation of it runs in compiled code, where no Python signal (the
# timeout above) interrupts it. Normal plans have tens to a few hundred waypoints. (The hang seen in
# a full test run was not this: it was BLAS threads in spawned workers, see worker_environment.)
MAX_PLAN_WAYPOINTS = 3000


class _PlanTimeout(Exception):
    """A planner ran past PLAN_TIMEOUT_S, or returned a path too long to time-parameterise."""


def _guard_topp() -> None:
    """Wrap mplib's ``Planner.TOPP`` once so that an over-long path fails like a planning failure."""
    from mplib.planner import Planner

    if getattr(Planner.TOPP, "_anyview_guarded", False):
        return
    topp = Planner.TOPP

    def guarded(self, path, *args, **kwargs):
        if len(path) > MAX_PLAN_WAYPOINTS:
            raise _PlanTimeout(f"a plan of {len(path)} waypoints (more than {MAX_PLAN_WAYPOINTS})")
        return topp(self, path, *args, **kwargs)

    guarded._anyview_guarded = True
    Planner.TOPP = guarded


def _run_solve(spec: TaskSpec, rec, seed: int | None) -> None:
    import signal
    import threading

    solve = importlib.import_module(spec.solution).solve
    _guard_topp()
    guard = threading.current_thread() is threading.main_thread() and hasattr(signal, "setitimer")
    if guard:
        def _expired(signum, frame):
            raise _PlanTimeout(f"planning took more than {PLAN_TIMEOUT_S:.0f} s")

        previous = signal.signal(signal.SIGALRM, _expired)
        signal.setitimer(signal.ITIMER_REAL, PLAN_TIMEOUT_S)
    try:
        solve(rec, seed=seed, debug=False, vis=False)
    except (_Abort, _PlanTimeout):
        pass
    finally:
        if guard:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, previous)


def _drop_hook(after_steps: int, hold_steps: int = 25):
    """Open the gripper ``after_steps`` after the first grasp; abort ``hold_steps`` later."""
    st: dict = {"grasp": None, "open": None}

    def hook(i, action, rec):
        if st["grasp"] is None and i > 0 and rec.records[-1]["is_grasped"][0]:
            st["grasp"] = i
        if st["grasp"] is not None and i >= st["grasp"] + after_steps:
            st["open"] = i if st["open"] is None else st["open"]
            action[-1] = 1.0  # pd_joint_pos gripper: 1 opens
            if i >= st["open"] + hold_steps:
                raise _Abort("dropped")
        return action
    return hook, st


def _offset_hook(start_step: int, offset: np.ndarray, stop_after: int | None = None):
    """Add ``offset`` to the 7 joint targets from ``start_step`` on (abort ``stop_after`` steps later)."""
    st: dict = {"start": start_step}

    def hook(i, action, rec):
        if i >= start_step:
            action[:7] += offset.astype(np.float32)
            if stop_after is not None and i >= start_step + stop_after:
                raise _Abort("perturbed")
        return action
    return hook, st


def plan_execution(spec: TaskSpec, env, *, kind: Kind, rng: np.random.Generator, max_tries: int = 32) -> Execution:
    """Plan one execution of ``kind`` (retrying with new env seeds until it is what it claims).

    PegInsertionSide's screw planner fails often enough that 8 seeds in a row all failed on one of 100
    varied-camera episodes (the v9 base's data, session 18); the seeds are drawn in order, so a larger
    ``max_tries`` changes no execution that a smaller one found.

    Raises:
        RuntimeError: when ``max_tries`` seeds in a row did not give the wanted kind.
    """
    Recorder = _recorder_class()
    rec = Recorder(env, spec.env_id)
    u = env.unwrapped
    joint_names = [j.name for j in u.agent.robot.active_joints]
    for _ in range(max_tries):
        seed = int(rng.integers(0, 2**31 - 1))
        rec.hook, rec.keep_state, rec.max_steps = None, False, None
        detail: dict = {}
        mode = kind
        if kind == "success":
            _run_solve(spec, rec, seed)
            ok = rec.records[-1]["success"][0]
        elif kind == "recovery":
            if spec.grasps:
                rec.hook, st = _drop_hook(int(rng.integers(3, 20)))
                mode = "drop-then-replan"
            else:
                off = rng.normal(0.0, 0.08, 7)
                rec.hook, st = _offset_hook(int(rng.integers(10, 40)), off, stop_after=int(rng.integers(15, 35)))
                mode = "offset-then-replan"
                detail["offset_rad"] = off.round(4).tolist()
            _run_solve(spec, rec, seed)
            disturbed = st.get("open") is not None if spec.grasps else len(rec.records) - 1 > st["start"]
            first_ok = bool(rec.records[-1]["success"][0])
            rec.hook, rec.keep_state = None, True
            _run_solve(spec, rec, seed)
            rec.keep_state = False
            detail["first_attempt_steps"] = len(rec.records)
            ok = disturbed and not first_ok and rec.records[-1]["success"][0]
        else:
            modes = [m for m in FAILURE_MODES if spec.grasps or m != "dropped"]
            mode = modes[int(rng.integers(len(modes)))]
            if mode == "truncated":
                _run_solve(spec, rec, seed)
                succ = np.array([r["success"][0] for r in rec.records])
                first = int(np.argmax(succ)) if succ.any() else len(succ)
                cut = int(rng.uniform(0.3, 0.8) * first)
                detail["cut_step"] = cut
                rec.records, rec.sim_states = rec.records[:cut + 1], rec.sim_states[:cut + 1]
            elif mode == "perturbed":
                off = rng.normal(0.0, 0.12, 7)
                rec.hook, _ = _offset_hook(int(rng.integers(5, 40)), off)
                detail["offset_rad"] = off.round(4).tolist()
                _run_solve(spec, rec, seed)
            else:
                rec.hook, _ = _drop_hook(int(rng.integers(3, 20)), hold_steps=30)
                _run_solve(spec, rec, seed)
            ok = len(rec.records) > 8 and not any(r["success"][0] for r in rec.records)
        if ok:
            return Execution(env_seed=seed, kind=kind, mode=mode, records=rec.records, sim_states=rec.sim_states,
                             joint_names=joint_names, T_sim_world=T_from_pq_wxyz(_np(u.agent.robot.pose.raw_pose)[0]),
                             dt_s=float(u.control_timestep), detail=detail)
    raise RuntimeError(f"{spec.env_id}: no {kind} execution in {max_tries} tries")


def frame_indices(n_steps: int, frames: int) -> np.ndarray:
    """Uniform subsample of ``frames`` distinct step indices from 0 to n_steps - 1 (all, if fewer)."""
    if n_steps <= frames:
        return np.arange(n_steps)
    return np.unique(np.round(np.linspace(0, n_steps - 1, frames)).astype(int))


def render_frames(env, execution: Execution, indices: np.ndarray, cameras: list[SimCamera]):
    """Re-set the chosen states into a camera env and render ``cameras`` (a subset of its sensors).

    Returns:
        images: {view: (F, H, W, 3) uint8 RGB}; T_world_cam: {view: (F, 4, 4)} as the simulator placed it.
    """
    import cv2

    u = env.unwrapped
    env.reset(seed=execution.env_seed)
    T_sim_world = T_from_pq_wxyz(_np(u.agent.robot.pose.raw_pose)[0])
    if np.abs(T_sim_world - execution.T_sim_world).max() > 1e-6:
        raise RuntimeError("the robot base moved between planning and rendering")
    warps = {c.name: lens_warp_maps(c.camera) for c in cameras}
    images = {c.name: [] for c in cameras}
    poses = {c.name: [] for c in cameras}
    sensors = u.scene.sensors
    for i in indices:
        u.set_state_dict(execution.sim_states[int(i)])
        # render only the chosen views (ManiSkill's get_obs would capture every sensor of the rig)
        for obj in u._hidden_objects:
            obj.hide_visual()
        u.scene.update_render(update_sensors=True, update_human_render_cameras=False)
        for c in cameras:
            sensors[c.name].capture()
        for c in cameras:
            img = sensors[c.name].get_obs(rgb=True, depth=False, position=False, segmentation=False)["rgb"]
            img = img[0].cpu().numpy()
            if warps[c.name] is not None:
                img = cv2.remap(img, *warps[c.name], interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
            images[c.name].append(img)
            poses[c.name].append(T_world_cam_from_extrinsic_cv(_np(sensors[c.name].get_params()["extrinsic_cv"])[0],
                                                               T_sim_world))
    return {k: np.stack(v) for k, v in images.items()}, {k: np.stack(v) for k, v in poses.items()}


def episode_record(spec: TaskSpec, execution: Execution, indices: np.ndarray, cameras: list[SimCamera],
                   poses: dict[str, np.ndarray], *, groups: dict[str, str], meta: dict,
                   failures: FailureLabels = "masked") -> dict:
    """The episode.json mapping of a rendered execution (state and joints at the chosen frames).

    ``failures`` is how a failure is labelled (``episodes.labels.progress_labels``); a labelled
    failure keeps ``outcome: failure`` and records ``meta.failure_labels: stages``.
    """
    full = {k: np.stack([r[k] for r in execution.records]) for k in execution.records[0]}
    world_state = dict(full)
    for key in ("tcp_pos", "obj_pos", "goal_pos", "carry_pos"):
        if key in world_state:
            world_state[key] = points_world_from_sim(full[key], execution.T_sim_world)
    for key in ("success", "is_grasped", "is_on_target"):
        if key in world_state:
            world_state[key] = world_state[key].reshape(-1)
    progress = progress_labels(spec.env_id, world_state, outcome=execution.kind, failures=failures)
    outcome = execution.kind
    cams = {}
    for c in cameras:
        T = poses[c.name]
        cams[c.name] = (c.camera, T[0] if c.mount is None else T)
    state = {"obj_pos": world_state["obj_pos"][indices].tolist(), "tcp_pos": world_state["tcp_pos"][indices].tolist(),
             "goal_pos": world_state["goal_pos"][indices].tolist(),
             "success": world_state["success"][indices].astype(int).tolist()}
    meta = dict(meta)
    meta.update({"source": "maniskill", "env_id": spec.env_id, "env_seed": execution.env_seed, "mode": execution.mode,
                 "steps": execution.n, "frame_steps": indices.tolist(), "control_dt_s": execution.dt_s,
                 "T_sim_world": execution.T_sim_world.tolist(), "groups": {c.name: groups.get(c.name, c.name)
                                                                           for c in cameras},
                 "detail": execution.detail})
    if outcome == "failure" and progress is not None:
        meta["failure_labels"] = failures
    return episode_to_dict(task=spec.instruction, views=[c.name for c in cameras],
                           timestamps=(indices * execution.dt_s).tolist(), cameras=cams,
                           progress=None if progress is None else progress[indices], outcome=outcome,
                           joints={"names": execution.joint_names,
                                   "values": np.stack([r["qpos"] for r in execution.records])[indices].tolist()},
                           state=state, meta=meta)


def write_episode_folder(out: Path, record: dict, images: dict[str, np.ndarray]) -> None:
    """Write one episode atomically: a hidden temporary folder renamed into place when complete."""
    import cv2

    from rigtools.io import replace_folder

    tmp = out.parent / f".{out.name}.tmp-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    try:
        for view, frames in images.items():
            (tmp / view).mkdir()
            for k, img in enumerate(frames):
                if not cv2.imwrite(str(tmp / view / f"{k:06d}.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR)):
                    raise OSError(f"cannot write {tmp / view / f'{k:06d}.png'}")
        (tmp / "episode.json").write_text(json.dumps(record))
        replace_folder(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


# ---- datasets --------------------------------------------------------------------------------

DATASET_VERSION = 1


@dataclass(frozen=True)
class SimSettings:
    """Everything that decides a simulated dataset (recorded in ``dataset.json``).

    Attributes:
        task: ManiSkill env id.
        episodes: number of executions.
        frames: frames per episode (uniform over the execution's control steps).
        seed: base seed; execution i plans with ``default_rng([seed, i])``.
        mix: fractions of success / recovery / failure executions.
        split: fractions of train / val / test executions (stratified by kind).
        only_split: render only executions of this split (e.g. the test battery), or None.
        show_goal: show the goal marker a task hides from sensor cameras (PickCube).
        views_per_episode: render each execution from this many of the rig's cameras, drawn per
            execution (cameras of the ``always_groups`` always added), or all of them (None).
        always_groups: camera groups in every execution when ``views_per_episode`` draws the rest
            (the paper's canonical camera; a lab's wrist camera).
        failure_labels: ``masked`` (failures unlabelled, the paper's masking) or ``stages`` (labelled
            by the task's stage progress, no running maximum, never reaching success).
    """

    task: str
    episodes: int
    frames: int = 32
    seed: int = 0
    mix: tuple[float, float, float] = (0.6, 0.2, 0.2)
    split: tuple[float, float, float] = (0.7, 0.1, 0.2)
    only_split: str | None = None
    show_goal: bool = True
    views_per_episode: int | None = None
    always_groups: tuple[str, ...] = ("canonical",)
    failure_labels: FailureLabels = "masked"


def episode_views(settings: SimSettings, index: int, cameras: list[SimCamera], groups: dict[str, str]) -> list[SimCamera]:
    """The cameras execution ``index`` is rendered from (rig order kept)."""
    k = settings.views_per_episode
    if k is None:
        return list(cameras)
    fixed = [c.name for c in cameras if groups.get(c.name) in settings.always_groups]
    pool = [c.name for c in cameras if c.name not in fixed]
    rng = np.random.default_rng([settings.seed, index, 1])
    chosen = set(fixed) | {pool[i] for i in rng.choice(len(pool), size=min(k, len(pool)), replace=False)}
    return [c for c in cameras if c.name in chosen]


def planned_executions(settings: SimSettings) -> list[dict]:
    """The dataset's executions: index, kind and split, fixed by the settings alone.

    Kinds are counted exactly from ``mix`` and shuffled; splits are stratified by kind, then
    ``every_split_filled`` (``filled`` marks an execution moved into a split left empty).
    """
    from .clips import assign_counts, stratified_splits

    rng = np.random.default_rng([settings.seed, 2**20])
    counts = assign_counts(settings.episodes, settings.mix)
    kinds = [k for k, c in zip(("success", "recovery", "failure"), counts) for _ in range(c)]
    kinds = [kinds[i] for i in rng.permutation(len(kinds))]
    plain = stratified_splits(kinds, fractions=settings.split, rng=rng)
    splits = every_split_filled(kinds, plain, fractions=settings.split)
    short = settings.task.split("-")[0].lower()
    return [{"index": i, "name": f"{short}-{i:05d}", "kind": k, "split": s, "filled": s != p,
             "execution": f"{settings.task}:{settings.seed}:{i}"}
            for i, (k, s, p) in enumerate(zip(kinds, splits, plain))]


def every_split_filled(kinds: list[str], splits: list[str], *, fractions: tuple[float, float, float]) -> list[str]:
    """Give every split with a positive fraction at least one execution, when there are enough.

    A few executions split by fractions leave a small split empty (6 executions at 70/10/20 have
    no validation execution, and training then has nothing to select its best step by). Each empty
    split takes one execution from the largest split, a labeled kind (success, then recovery)
    where there is one, so it can be scored. Splits that are not empty are left as they are.

    Args:
        kinds: (n,) kind per execution; splits: (n,) split per execution (from stratified_splits).

    Returns:
        (n,) splits; the executions moved are those whose split differs from the input.
    """
    from .clips import SPLITS

    out = list(splits)
    wanted = [s for s, f in zip(SPLITS, fractions) if f > 0]
    if len(out) < len(wanted):
        return out
    for split in wanted:
        if split in out:
            continue
        sizes = {s: out.count(s) for s in SPLITS}
        donor = max((s for s in SPLITS if sizes[s] > 1), key=lambda s: sizes[s])
        pool = [i for i, s in enumerate(out) if s == donor]
        by_kind = {k: [i for i in pool if kinds[i] == k] for k in ("success", "recovery", "failure")}
        pick = next(v for v in by_kind.values() if v)
        out[pick[-1]] = split
    return out


_WORKER: dict = {}


def _worker_init(task: str, cameras: list[SimCamera], show_goal: bool, threads: int = 1) -> None:
    import torch

    torch.set_num_threads(threads)
    spec = task_spec(task)
    _WORKER.update(spec=spec, cameras=cameras, plan_env=make_env(spec, cameras=None, show_goal=show_goal),
                   render_env=make_env(spec, cameras=cameras, show_goal=show_goal))


@contextlib.contextmanager
def worker_environment():
    """The environment spawned render workers start with: one BLAS / OpenMP thread each (the
    workers already fill the cores; in a full test run, two workers that inherited
    OMP_NUM_THREADS=2 spun for tens of minutes inside a 3x3 LAPACK solve of mplib's TOPP), and
    none of torch inductor's variables, which point into this process's memory."""
    saved = dict(os.environ)
    os.environ.update({"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"})
    for key in [k for k in os.environ if k.startswith("_TORCHINDUCTOR")]:
        del os.environ[key]
    try:
        yield
    finally:
        os.environ.clear()
        os.environ.update(saved)


def _pool_worker_init(task: str, cameras: list[SimCamera], show_goal: bool) -> None:
    """A render worker: Ctrl-C reaches the whole process group, but the parent alone handles it
    (it stops the pool); a worker would print a traceback of its own."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _worker_init(task, cameras, show_goal)


def _make_one(job: tuple[dict, SimSettings, str, dict, dict]) -> str:
    item, settings, out, groups, meta = job
    spec, cameras = _WORKER["spec"], _WORKER["cameras"]
    rng = np.random.default_rng([settings.seed, item["index"]])
    execution = plan_execution(spec, _WORKER["plan_env"], kind=item["kind"], rng=rng)
    indices = frame_indices(execution.n, settings.frames)
    cameras = episode_views(settings, item["index"], cameras, groups)
    images, poses = render_frames(_WORKER["render_env"], execution, indices, cameras)
    m = dict(meta, split=item["split"], execution=item["execution"], kind=item["kind"], seed=settings.seed,
             index=item["index"])
    record = episode_record(spec, execution, indices, cameras, poses, groups=groups, meta=m,
                            failures=settings.failure_labels)
    write_episode_folder(Path(out) / item["name"], record, images)
    return item["name"]


def _settings_dict(settings: SimSettings, cameras: list[SimCamera], rig_text: str) -> dict:
    d = {k: (list(v) if isinstance(v, tuple) else v) for k, v in settings.__dict__.items()}
    if settings.always_groups == SimSettings.always_groups:
        del d["always_groups"]   # the default: datasets written before the setting existed still resume
    if settings.failure_labels == SimSettings.failure_labels:
        del d["failure_labels"]  # likewise
    d["cameras"] = [c.name for c in cameras]
    d["rig_sha256"] = __import__("hashlib").sha256(rig_text.encode()).hexdigest()
    return d


def generate(settings: SimSettings, *, rig: Rig, rig_text: str, out: str | Path, workers: int = 1,
             groups: dict[str, str] | None = None, progress: bool = True) -> dict:
    """Plan, render and write a dataset; resumes where a previous run with the same settings stopped.

    Writes ``OUT/<name>/`` per execution (atomically) and ``OUT/dataset.json`` (settings, then the
    episode list when done). Returns the manifest.

    Raises:
        InputError: unknown task, a rig the simulator cannot render, or an OUT made with other settings.
    """
    from tqdm import tqdm

    from rigtools.io import write_text_atomic

    task_spec(settings.task)  # unknown task: InputError before anything is written
    cameras = sim_cameras(rig)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    manifest_path = out / "dataset.json"
    sdict = _settings_dict(settings, cameras, rig_text)
    if manifest_path.exists():
        try:
            old = json.loads(manifest_path.read_text())
        except json.JSONDecodeError:
            raise InputError("is not a dataset manifest (invalid JSON)", source=manifest_path) from None
        if old.get("settings") != sdict:
            diff = sorted(k for k in sdict if old.get("settings", {}).get(k) != sdict[k])
            raise InputError(f"holds a dataset made with other settings ({', '.join(diff)}); use a new --out",
                             source=manifest_path)
    else:
        write_text_atomic(manifest_path, json.dumps({"version": DATASET_VERSION, "kind": "sim", "settings": sdict,
                                                     "episodes": []}, indent=1))
    items = planned_executions(settings)
    if settings.only_split is not None:
        items = [it for it in items if it["split"] == settings.only_split]
    todo = [it for it in items if not (out / it["name"] / "episode.json").is_file()]
    groups = groups or {}
    meta = {"rig": str(rig.source) if rig.source else None}
    jobs = [(it, settings, str(out), groups, meta) for it in todo]
    bar = tqdm(total=len(items), initial=len(items) - len(todo), desc=f"sim {settings.task}", unit="ep",
               disable=not progress)
    if todo:
        if workers <= 1:
            _worker_init(settings.task, cameras, settings.show_goal, threads=2)
            for job in jobs:
                _make_one(job)
                bar.update()
        else:
            import multiprocessing as mp

            ctx = mp.get_context("spawn")
            with worker_environment(), ctx.Pool(workers, initializer=_pool_worker_init,
                                                 initargs=(settings.task, cameras, settings.show_goal)) as pool:
                for _ in pool.imap_unordered(_make_one, jobs):
                    bar.update()
    bar.close()
    episodes = []
    for it in items:
        rec = json.loads((out / it["name"] / "episode.json").read_text())
        episodes.append({"name": it["name"], "kind": it["kind"], "outcome": rec["outcome"], "split": it["split"],
                         "execution": it["execution"], "labeled": rec["progress"] is not None,
                         "env_seed": rec["meta"]["env_seed"], "mode": rec["meta"]["mode"]})
    manifest = {"version": DATASET_VERSION, "kind": "sim", "settings": sdict, "episodes": episodes}
    write_text_atomic(manifest_path, json.dumps(manifest, indent=1))
    return manifest
