"""State-derived progress labels (episodes.labels) on small hand-made state dicts.

Every expected value is worked out by hand from the stage weights in the module docstring;
distances are chosen so that the fractions come out round.
"""

from __future__ import annotations

import numpy as np
import pytest

from episodes.labels import FAILURE_MAX, LABELERS, covered_fraction, peg_insertion_side, pick_cube, progress_labels, push_cube, \
    stack_cube


def close(a, b):
    np.testing.assert_allclose(np.asarray(a, float), np.asarray(b, float), atol=1e-12, rtol=0)


def along_x(*xs):
    return np.array([[x, 0.0, 0.0] for x in xs])


def along_z(*zs):
    return np.array([[0.0, 0.0, z] for z in zs])


def const(p, n):
    return np.tile(np.asarray(p, float), (n, 1))


# ---- covered_fraction ------------------------------------------------------------------------

def test_covered_fraction_hand_values():
    d = [0.5, 0.3, 0.1, 0.05, 0.6]
    # from d[0] = 0.5 to 0.1: span 0.4; closer than 0.1 is done, further than the start is 0
    close(covered_fraction(d, d_done=0.1), [0.0, 0.5, 1.0, 1.0, 0.0])
    # explicit start 0.9: span 0.8
    close(covered_fraction(d, d_done=0.1, d_start=0.9), [0.5, 0.75, 1.0, 1.0, 0.375])


def test_covered_fraction_starting_inside_done_distance_is_done():
    # a stage that starts already within d_done is done while it stays there (no 0/1 flicker)
    close(covered_fraction([0.03, 0.0299999, 0.031, 0.02, 0.05], d_done=0.045), [1, 1, 1, 1, 0])


# ---- one labeller per task --------------------------------------------------------------------

def pick_state():
    """Reach half-way, reach, grasp, carry half-way, carry within 2.5 cm of the goal."""
    n = 6
    obj = along_z(0.0, 0.0, 0.0, 0.0, 0.0875, 0.18)
    tcp = along_x(0.1, 0.055, 0.01, 0.01, 0.01, 0.01) + obj * [0, 0, 1]
    return {"tcp_pos": tcp, "obj_pos": obj, "goal_pos": const([0, 0, 0.2], n),
            "is_grasped": np.array([False, False, False, True, True, True]),
            "success": np.zeros(n, bool)}


def test_pick_cube_hand_values():
    # reach: 0.1 -> 0.01 (span 0.09) weight 0.3; carry: 0.2 -> 0.025 (span 0.175) weight 0.6
    close(pick_cube(pick_state()), [0.0, 0.15, 0.3, 0.4, 0.4 + 0.6 * 0.5, 1.0])


def test_pick_cube_ignores_grasp_reported_at_reset():
    s = pick_state()
    s["is_grasped"][0] = True  # ManiSkill's contact test right after a reset
    s_before = {k: v.copy() for k, v in s.items()}
    p = pick_cube(s)
    close(p, [0.0, 0.15, 0.3, 0.4, 0.7, 1.0])  # t=0 in the reach stage; carry starts at t=3 as before
    assert s["is_grasped"][0]  # the caller's state is not modified
    for k in s:
        assert np.array_equal(s[k], s_before[k])


def test_push_cube_hand_values():
    n = 6
    # the push point is 5 cm behind the cube (-x); "moved" and the goal distance count the cube's xy only
    obj = np.array([[0, 0, 0.02], [0, 0, 0.02], [0, 0, 0.03], [0.1, 0, 0.02], [0, 0, 0.02], [0.22, 0, 0.02]])
    tcp = np.array([[-0.05, 0, 0.12], [-0.05, 0, 0.075], [-0.05, 0, 0.03], [0.055, 0, 0.02], [0.5, 0.5, 0.5],
                    [0.175, 0, 0.02]])
    s = {"tcp_pos": tcp, "obj_pos": obj, "goal_pos": const([0.3, 0, 0], n), "success": np.zeros(n, bool)}
    # reach: 0.1 -> 0.01 m of the push point (span 0.09) weight 0.3; push: xy 0.3 -> 0.1 (span 0.2) weight 0.7.
    # t=2: the cube's z changed but not its xy: not moved yet, and the push point follows the cube.
    # t=4: the cube is back where it started and the TCP far away, but it has moved once: push stage.
    close(push_cube(s), [0.0, 0.15, 0.3, 0.3 + 0.7 * 0.5, 0.3, 1.0])


def test_push_cube_reach_is_behind_the_cube_not_onto_it():
    n = 2
    obj = const([0, 0, 0.02], n)
    # from 0.1 m above the push point to right on top of the cube: further from the push point, no progress
    tcp = np.array([[-0.05, 0, 0.12], [0, 0, 0.12]])
    s = {"tcp_pos": tcp, "obj_pos": obj, "goal_pos": const([0.3, 0, 0], n), "success": np.zeros(n, bool)}
    close(push_cube(s), [0.0, 0.0])


def test_stack_cube_hand_values():
    n = 6
    obj = along_z(0.0, 0.0, 0.0, 0.055, 0.1, 0.1)
    tcp = along_x(0.1, 0.01, 0.01, 0.01, 0.3, 0.3) + obj * [0, 0, 1]
    s = {"tcp_pos": tcp, "obj_pos": obj, "goal_pos": const([0, 0, 0.105], n),
         "is_grasped": np.array([False, False, True, True, False, False]),
         # on B while still held (t=3) is not the release stage; released on B (t=4, 5) is 0.9
         "is_on_target": np.array([False, False, False, True, True, True]),
         "success": np.zeros(n, bool)}
    # reach 0.25; grasp 0.1; carry 0.105 -> 0.005 (span 0.1) weight 0.55; released on B 0.9
    close(stack_cube(s), [0.0, 0.25, 0.35, 0.35 + 0.55 * 0.55, 0.9, 0.9])


def test_peg_insertion_side_uses_the_peg_head():
    n = 5
    # obj_pos (the peg centre) runs away from the hole: only carry_pos (the head) may count
    obj = along_x(0.0, 0.0, 0.0, 0.5, 0.6)
    tcp = along_x(0.12, 0.07, 0.02, 0.52, 0.62)
    head = along_x(0.3, 0.3, 0.205, 0.105, 0.004)
    s = {"tcp_pos": tcp, "obj_pos": obj, "carry_pos": head, "goal_pos": const([0, 0, 0], n),
         "is_grasped": np.array([False, False, True, True, True]), "success": np.zeros(n, bool)}
    # reach 0.12 -> 0.02 (span 0.1) weight 0.25; head 0.205 -> 0.005 (span 0.2) weight 0.65
    close(peg_insertion_side(s), [0.0, 0.125, 0.35, 0.35 + 0.65 * 0.5, 1.0])


def test_every_task_has_a_labeller():
    assert set(LABELERS) == {"PickCube-v1", "PushCube-v1", "StackCube-v1", "PegInsertionSide-v1"}


# ---- progress_labels ---------------------------------------------------------------------------

def drop_state():
    """Reach, grasp, carry half-way, drop the cube (back on the table), re-grasp, carry, succeed."""
    n = 7
    obj = along_z(0.0, 0.0, 0.0, 0.0875, 0.0, 0.0875, 0.19)
    tcp = np.array([[0.1, 0, 0], [0.01, 0, 0], [0, 0, 0], [0, 0, 0.0875], [0, 0, 0.0775], [0, 0, 0.0875],
                    [0, 0, 0.19]])
    return {"tcp_pos": tcp, "obj_pos": obj, "goal_pos": const([0, 0, 0.2], n),
            "is_grasped": np.array([False, False, True, True, False, True, True]),
            "success": np.array([False] * 6 + [True])}


def test_failure_is_not_labelled():
    assert progress_labels("PickCube-v1", drop_state(), outcome="failure") is None
    assert progress_labels("PickCube-v1", drop_state(), outcome="failure", failures="masked") is None


def test_failure_stage_labels_keep_the_loss_and_never_reach_success():
    s = drop_state()
    s["success"] = np.zeros(7, bool)           # a failure: the task never reports success
    p = progress_labels("PickCube-v1", s, outcome="failure", failures="stages")
    # the recovery's stage values (no running maximum: the drop at t=4 stays a drop), except the
    # last step: carried within 2.5 cm of the goal (stage value 1.0) is held at FAILURE_MAX
    close(p, [0.0, 0.3, 0.4, 0.7, 0.075, 0.7, FAILURE_MAX])
    assert FAILURE_MAX < 1.0
    # a success or recovery is labelled as before whatever the failure rule
    close(progress_labels("PickCube-v1", drop_state(), outcome="recovery", failures="stages"),
          progress_labels("PickCube-v1", drop_state(), outcome="recovery"))


def test_failure_stage_labels_ignore_a_success_flag():
    s = pick_state()
    s["success"] = np.array([False, False, True, False, False, False])
    # a failure's label is the stage value: a stray success flag does not make a step 1
    close(progress_labels("PickCube-v1", s, outcome="failure", failures="stages"), [0.0, 0.15, 0.3, 0.4, 0.7, 0.95])


def test_unknown_failure_rule_is_an_error():
    with pytest.raises(ValueError, match="masked, stages"):
        progress_labels("PickCube-v1", drop_state(), outcome="failure", failures="clock")


def test_recovery_keeps_the_dip_when_the_object_is_dropped():
    p = progress_labels("PickCube-v1", drop_state(), outcome="recovery")
    # t=4: dropped, back in the reach stage at 0.0775 m of the cube: 0.3 * (0.1 - 0.0775) / 0.09
    # t=5: re-grasped, the carry stage still measured from the first grasp (0.2 m)
    close(p, [0.0, 0.3, 0.4, 0.7, 0.075, 0.7, 1.0])
    assert p[4] < p[3]


def test_success_labels_are_monotone_and_one_where_successful():
    s = drop_state()
    s["success"] = np.array([False] * 5 + [True, True])  # success reported from t=5
    p = progress_labels("PickCube-v1", s, outcome="success")
    close(p, [0.0, 0.3, 0.4, 0.7, 0.7, 1.0, 1.0])
    assert np.all(np.diff(p) >= 0)


def test_success_overrides_the_stage_value():
    s = pick_state()
    s["success"] = np.array([False, False, True, False, False, False])
    p = progress_labels("PickCube-v1", s, outcome="recovery")
    close(p, [0.0, 0.15, 1.0, 0.4, 0.7, 1.0])  # no running maximum for a recovery


def test_unknown_task_is_an_error():
    with pytest.raises(KeyError):
        progress_labels("OpenDoor-v1", pick_state(), outcome="success")
