"""Progress labels from task state (the paper's section IV-A), one function per task.

Every task's progress is a sum of stage weights: a stage that is done contributes its whole
weight, the active one the fraction of its distance already covered. Distances are measured in
the world frame from the state recorded at every control step of the execution:

- PickCube-v1: reach the cube (0.3), grasp it (0.1), carry it to the goal (0.6).
- PushCube-v1: reach the push point behind the cube (0.3), push it into the goal region (0.7).
- StackCube-v1: reach cube A (0.25), grasp it (0.1), carry it onto cube B (0.55), release (0.1).
- PegInsertionSide-v1: reach the peg (0.25), grasp it (0.1), bring its head into the hole (0.65).

A grasp-conditioned stage counts only while the object is held, so dropping it (a recovery
episode's disturbance) makes progress fall back to the reach stage: recovery labels are not
monotone, on purpose. Steps where the task reports success are 1. On a clean success, labels are
made monotone with a running maximum (the small back-and-forth of the planner's last
millimetres is not a loss of progress). Failures are not labelled by default: the caller stores
null (the paper's failure masking). With ``failures="stages"`` a failure is labelled by the same
stage functions, without the running maximum (what it lost, it lost), and never reaches success:
its labels stay at most ``FAILURE_MAX`` (the task never reported success, so no step is done).
"""

from __future__ import annotations

from typing import Callable, Literal

import numpy as np

State = dict[str, np.ndarray]
PUSH_BEHIND_M = 0.05   # PushCube: the bundled planner's push starts this far behind the cube (-x)
FailureLabels = Literal["masked", "stages"]
FAILURE_LABELS: tuple[str, ...] = ("masked", "stages")
FAILURE_MAX = 0.95     # a labelled failure's ceiling: below the success label 1 (in the last of 10 bins)


def covered_fraction(d: np.ndarray, *, d_done: float, d_start: float | None = None) -> np.ndarray:
    """Fraction of a distance covered: 0 at ``d_start`` (default ``d[0]``), 1 at ``d_done`` or closer.

    Args:
        d: (n,) distances in metres.
    """
    d = np.asarray(d, dtype=np.float64)
    d0 = float(d[0]) if d_start is None else float(d_start)
    span = max(d0 - d_done, 1e-6)
    # d <= d_done is done even when the stage starts inside d_done (span clamped), else 0/1 flicker
    return np.where(d <= d_done, 1.0, np.clip((d0 - d) / span, 0.0, 1.0))


def _dist(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.linalg.norm(np.asarray(a, float) - np.asarray(b, float), axis=-1)


def _held(state: State) -> np.ndarray:
    held = np.asarray(state["is_grasped"], dtype=bool).copy()
    held[0] = False  # ManiSkill's contact test can read true right after a reset
    return held


def _start_of(mask: np.ndarray, d: np.ndarray) -> float:
    """Distance at the first step where ``mask`` holds (the start of that stage), else d[0]."""
    idx = np.flatnonzero(mask)
    return float(d[idx[0]]) if len(idx) else float(d[0])


def _pick_like(state: State, *, w_reach: float, w_grasp: float, w_carry: float, carry_done_m: float,
               reach_done_m: float = 0.01) -> np.ndarray:
    held = _held(state)
    d_reach = _dist(state["tcp_pos"], state["obj_pos"])
    d_carry = _dist(state.get("carry_pos", state["obj_pos"]), state["goal_pos"])
    f_reach = covered_fraction(d_reach, d_done=reach_done_m)
    f_carry = covered_fraction(d_carry, d_done=carry_done_m, d_start=_start_of(held, d_carry))
    return np.where(held, w_reach + w_grasp + w_carry * f_carry, w_reach * f_reach)


def pick_cube(state: State) -> np.ndarray:
    """Reach 0.3, grasp 0.1, carry to the goal 0.6 (done within the task's 2.5 cm threshold)."""
    return _pick_like(state, w_reach=0.3, w_grasp=0.1, w_carry=0.6, carry_done_m=0.025)


def push_cube(state: State) -> np.ndarray:
    """Reach the push point 5 cm behind the cube (-x, where the bundled planner starts its push)
    0.3, then push the cube's centre (xy) into the 0.1 m goal region 0.7."""
    obj, goal, tcp = (np.asarray(state[k], float) for k in ("obj_pos", "goal_pos", "tcp_pos"))
    moved = _dist(obj[:, :2], obj[:1, :2]) > 0.005
    moved = np.maximum.accumulate(moved)
    push_point = obj - np.array([PUSH_BEHIND_M, 0.0, 0.0])
    f_reach = covered_fraction(_dist(tcp, push_point), d_done=0.01)
    f_push = covered_fraction(_dist(obj[:, :2], goal[:, :2]), d_done=0.1)
    return np.where(moved, 0.3 + 0.7 * f_push, 0.3 * f_reach)


def stack_cube(state: State) -> np.ndarray:
    """Reach A 0.25, grasp 0.1, carry onto B 0.55, release 0.1 (goal_pos: the top of B)."""
    p = _pick_like(state, w_reach=0.25, w_grasp=0.1, w_carry=0.55, carry_done_m=0.005)
    on_b = np.asarray(state["is_on_target"], dtype=bool)
    return np.where(on_b & ~_held(state), 0.9, p)


def peg_insertion_side(state: State) -> np.ndarray:
    """Reach 0.25, grasp 0.1, head into the hole 0.65 (carry_pos: the peg's head, goal_pos: the hole)."""
    return _pick_like(state, w_reach=0.25, w_grasp=0.1, w_carry=0.65, carry_done_m=0.005, reach_done_m=0.02)


LABELERS: dict[str, Callable[[State], np.ndarray]] = {
    "PickCube-v1": pick_cube,
    "PushCube-v1": push_cube,
    "StackCube-v1": stack_cube,
    "PegInsertionSide-v1": peg_insertion_side,
}


def progress_labels(task: str, state: State, *, outcome: str, failures: FailureLabels = "masked") -> np.ndarray | None:
    """Per-step progress in [0, 1] for a success or recovery; for a failure None (``failures="masked"``,
    the paper's masking) or the stage progress (``"stages"``).

    Args:
        task: ManiSkill env id.
        state: per-step arrays (n, ...) in the world frame; ``success`` (n,) bool is required.
        outcome: ``success`` | ``recovery`` | ``failure``.
        failures: how a failure is labelled: ``masked`` (None) or ``stages`` (the stage functions,
            no running maximum, at most ``FAILURE_MAX``).

    Returns:
        (n,) float64, or None.
    """
    if failures not in FAILURE_LABELS:
        raise ValueError(f"failures must be one of {', '.join(FAILURE_LABELS)}, got {failures!r}")
    if outcome == "failure" and failures == "masked":
        return None
    p = LABELERS[task](state)
    if outcome == "failure":
        return np.clip(p, 0.0, FAILURE_MAX)
    success = np.asarray(state["success"], dtype=bool)
    p = np.where(success, 1.0, p)
    if outcome == "success":
        p = np.maximum.accumulate(p)
    return np.clip(p, 0.0, 1.0)
