"""experiments.metrics: MAE, Kendall tau_a (ties count as neither), sigma_view, paired bootstrap."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from experiments.metrics import clip_mae, paired_bootstrap, paired_bootstrap_seeds, sigma_view, summarize, tau_a


# ---- tau_a -----------------------------------------------------------------------------------

def test_tau_a_with_ties_in_prediction_and_label():
    # pred [0.1, 0.2, 0.2, 0.4], label [0, 0.5, 1, 1]; the 6 pairs (i < j):
    #   (0,1) pred +  label +  C
    #   (0,2) pred +  label +  C
    #   (0,3) pred +  label +  C
    #   (1,2) pred 0  label +  tie -> neither
    #   (1,3) pred +  label +  C
    #   (2,3) pred +  label 0  tie -> neither
    # C = 4, D = 0 -> tau_a = 4 / 6 (tau_b would be larger: ties are not removed from the denominator)
    assert tau_a([0.1, 0.2, 0.2, 0.4], [0, 0.5, 1, 1]) == pytest.approx(4 / 6, abs=1e-15)


def test_tau_a_with_discordant_pairs_and_a_double_tie():
    # pred [0.3, 0.1, 0.2, 0.2], label [0, 0.5, 1, 1]:
    #   (0,1) - +  D    (0,2) - +  D    (0,3) - +  D
    #   (1,2) + +  C    (1,3) + +  C    (2,3) 0 0  neither
    # C = 2, D = 3 -> (2 - 3) / 6
    assert tau_a([0.3, 0.1, 0.2, 0.2], [0, 0.5, 1, 1]) == pytest.approx(-1 / 6, abs=1e-15)


def test_tau_a_extremes():
    up = np.linspace(0, 1, 7)
    assert tau_a(up, up) == 1.0
    assert tau_a(up[::-1], up) == -1.0
    assert tau_a(np.full(7, 0.3), up) == 0.0          # a constant prediction ties every pair
    assert tau_a([0.2, 0.9], [0.5, 0.5]) == 0.0       # a constant label too


@pytest.mark.parametrize("n", [0, 1])
def test_tau_a_needs_two_steps(n):
    with pytest.raises(ValueError, match="two steps"):
        tau_a(np.zeros(n), np.zeros(n))


def brute_tau_a(x, y):
    n = len(x)
    c = d = 0
    for i in range(n):
        for j in range(i + 1, n):
            if (x[i] < x[j] and y[i] < y[j]) or (x[i] > x[j] and y[i] > y[j]):
                c += 1
            elif (x[i] < x[j] and y[i] > y[j]) or (x[i] > x[j] and y[i] < y[j]):
                d += 1
    return (c - d) / (n * (n - 1) / 2)


# few distinct values so that ties are common, plus arbitrary floats
_values = st.one_of(st.sampled_from([0.0, 0.25, 0.5, 1.0]), st.floats(-2, 2, allow_nan=False))
pairs = st.integers(2, 12).flatmap(lambda n: st.tuples(st.lists(_values, min_size=n, max_size=n),
                                                       st.lists(_values, min_size=n, max_size=n)))


@settings(max_examples=200, deadline=None)
@given(pairs)
def test_tau_a_matches_brute_force_bounded_and_symmetric(xy):
    x, y = xy
    t = tau_a(x, y)
    assert t == pytest.approx(brute_tau_a(x, y), abs=1e-12)
    assert -1.0 <= t <= 1.0
    assert t == tau_a(y, x)


# ---- MAE, sigma_view, summarize --------------------------------------------------------------

def test_clip_mae():
    assert clip_mae([0.1, 0.5, 0.7], [0.0, 0.5, 1.0]) == pytest.approx(0.4 / 3, abs=1e-15)
    assert clip_mae([1.0, 0.0], [0.0, 1.0]) == 1.0
    assert clip_mae([0.3, 0.3], [0.3, 0.3]) == 0.0


def test_sigma_view_population_std_averaged_over_steps():
    # step 0: {0, 1} -> std 0.5; step 1: {1, 1} -> 0  => mean 0.25 (ddof 1 would give 0.354)
    assert sigma_view([np.array([0.0, 1.0]), np.array([1.0, 1.0])]) == pytest.approx(0.25, abs=1e-15)
    # three views at one step: {0, 0, 3}: mean 1, variance (1 + 1 + 4) / 3 = 2
    assert sigma_view([[0.0], [0.0], [3.0]]) == pytest.approx(math.sqrt(2), abs=1e-15)
    assert sigma_view([[0.2, 0.4], [0.2, 0.4]]) == 0.0


def test_sigma_view_of_one_view_is_nan():
    assert math.isnan(sigma_view([np.array([0.1, 0.2, 0.3])]))


def test_summarize_skips_unlabeled_clips():
    clips = [{"pred": [0.1, 0.5, 0.7], "label": [0.0, 0.5, 1.0]},       # MAE 0.4/3, tau 1
             {"pred": [0.6, 0.4, 0.5], "label": [0.0, 0.5, 1.0]},       # MAE 0.4,   tau (1 - 2) / 3
             {"pred": [9.0, -9.0, 9.0], "label": None}]                 # not counted
    s = summarize(clips)
    assert s["clips"] == 2
    assert s["mae"] == pytest.approx((0.4 / 3 + 0.4) / 2, abs=1e-15)
    assert s["tau_a"] == pytest.approx((1 - 1 / 3) / 2, abs=1e-15)


def test_summarize_without_labels():
    s = summarize([{"pred": [0.1, 0.2], "label": None}])
    assert s["clips"] == 0 and math.isnan(s["mae"]) and math.isnan(s["tau_a"])


# ---- paired trajectory bootstrap -------------------------------------------------------------

LABEL = [0.0, 0.25, 0.5, 0.75, 1.0]


def clip(episode, views, pred, label=LABEL):
    return {"episode": episode, "views": list(views), "pred": list(pred),
            "label": None if label is None else list(label)}


def some_clips():
    rng = np.random.default_rng(1)
    return [clip(f"e{i}", [v], np.clip(np.array(LABEL) + rng.normal(0, 0.1, len(LABEL)), 0, 1))
            for i in range(4) for v in ("cam0", "cam1")]


@pytest.mark.parametrize("metric", ["mae", "tau_a"])
def test_bootstrap_identical_methods(metric):
    a = some_clips()
    r = paired_bootstrap(a, [dict(c) for c in a], metric=metric, n_boot=500)
    assert r == {"diff": 0.0, "low": 0.0, "high": 0.0, "n_episodes": 4}


def test_bootstrap_constant_shift_of_the_error():
    # b is off by +0.2 / -0.2 alternately (errors 0.2); a by +0.3 / -0.3 (errors 0.3): every
    # clip's MAE is larger by exactly 0.1, so every resample's difference is 0.1
    b, a = [], []
    for i in range(5):
        s = np.where(np.arange(len(LABEL)) % 2 == 0, 1.0, -1.0) * (1 if i % 2 else -1)
        b.append(clip(f"e{i}", ["cam0"], np.array(LABEL) + 0.2 * s))
        a.append(clip(f"e{i}", ["cam0"], np.array(LABEL) + 0.3 * s))
    r = paired_bootstrap(a, b, n_boot=300, seed=3)
    assert r["n_episodes"] == 5
    for k in ("diff", "low", "high"):
        assert r[k] == pytest.approx(0.1, abs=1e-12), k
    r = paired_bootstrap(b, a, n_boot=300, seed=3)                       # metric(a) - metric(b): sign flips
    assert r["diff"] == pytest.approx(-0.1, abs=1e-12)


def test_bootstrap_two_episodes_three_atoms():
    # e1: MAE a 0.3, b 0.1 -> d1 = 0.2; e2: MAE a 0.1, b 0.15 -> d2 = -0.05.
    # Resamples: (e1, e1) p 1/4 -> d1; mixed p 1/2 -> (d1 + d2) / 2; (e2, e2) p 1/4 -> d2,
    # so the 2.5 % and 97.5 % quantiles of 20000 draws are d2 and d1 exactly.
    lab = [0.0, 1.0]
    a = [clip("e1", ["cam0"], [0.3, 0.7], lab), clip("e2", ["cam0"], [0.1, 0.9], lab)]
    b = [clip("e1", ["cam0"], [0.1, 0.9], lab), clip("e2", ["cam0"], [0.15, 0.85], lab)]
    d1, d2 = 0.3 - 0.1, 0.1 - 0.15
    r = paired_bootstrap(a, b, n_boot=20000, seed=0)
    assert r["n_episodes"] == 2
    assert r["diff"] == pytest.approx((d1 + d2) / 2, abs=1e-12)
    assert r["low"] == pytest.approx(min(d1, d2), abs=1e-12)
    assert r["high"] == pytest.approx(max(d1, d2), abs=1e-12)
    # a 40 % interval lies inside the middle atom (mass 1/2 around the median)
    r40 = paired_bootstrap(a, b, n_boot=20000, seed=0, level=0.4)
    assert r40["low"] == pytest.approx((d1 + d2) / 2, abs=1e-12)
    assert r40["high"] == pytest.approx((d1 + d2) / 2, abs=1e-12)


def test_bootstrap_matches_by_episode_and_first_view():
    # a joint model's (cam0, canonical) clip pairs with the one-view model's cam0 clip, not canonical
    lab = [0.0, 1.0]
    a = [clip("e1", ["cam0", "canonical"], [0.0, 1.0], lab), clip("e2", ["cam0", "canonical"], [0.0, 1.0], lab)]
    b = [clip("e1", ["canonical"], [0.0, 1.0], lab), clip("e1", ["cam0"], [0.5, 0.5], lab),
         clip("e2", ["canonical"], [0.0, 1.0], lab), clip("e2", ["cam0"], [0.5, 0.5], lab),
         clip("e3", ["cam0"], [0.5, 0.5], lab)]                          # e3 has no partner in a
    r = paired_bootstrap(a, b, n_boot=200)
    assert r["n_episodes"] == 2
    assert r["diff"] == pytest.approx(0.0 - 0.5, abs=1e-12)
    assert r["low"] == r["high"] == pytest.approx(-0.5, abs=1e-12)
    t = paired_bootstrap(a, b, metric="tau_a", n_boot=200)
    assert t["diff"] == pytest.approx(1.0 - 0.0, abs=1e-12)


def test_bootstrap_pools_clips_of_an_episode():
    # the observed difference is over clips (e1 has two clips, e2 one), not over episodes
    lab = [0.0, 1.0]
    a = [clip("e1", ["c0"], [0.3, 0.7], lab), clip("e1", ["c1"], [0.3, 0.7], lab), clip("e2", ["c0"], [0.0, 1.0], lab)]
    b = [clip(c["episode"], c["views"], lab, lab) for c in a]
    r = paired_bootstrap(a, b, n_boot=2000)
    assert r["diff"] == pytest.approx((0.3 + 0.3 + 0.0) / 3, abs=1e-12)
    assert r["low"] == pytest.approx(0.0, abs=1e-12) and r["high"] == pytest.approx(0.3, abs=1e-12)


def test_bootstrap_is_seeded():
    a = some_clips()
    b = [dict(c, pred=list(np.array(c["pred"]) * 0.9)) for c in a]
    assert paired_bootstrap(a, b, seed=5, n_boot=300) == paired_bootstrap(a, b, seed=5, n_boot=300)


def test_bootstrap_without_labeled_clips_in_common():
    lab = [0.0, 1.0]
    with pytest.raises(ValueError, match="no labeled clips in common"):
        paired_bootstrap([clip("e1", ["cam0"], lab, lab)], [clip("e2", ["cam0"], lab, lab)])
    with pytest.raises(ValueError, match="no labeled clips in common"):
        paired_bootstrap([clip("e1", ["cam0"], lab, None)], [clip("e1", ["cam0"], lab, lab)])
    with pytest.raises(ValueError, match="no labeled clips in common"):
        paired_bootstrap([clip("e1", ["cam0"], lab, lab)], [clip("e1", ["cam0"], lab, None)])


# ---- bootstrap over executions and training seeds --------------------------------------------

def test_seed_bootstrap_with_one_seed_is_the_trajectory_bootstrap():
    a = some_clips()
    rng = np.random.default_rng(7)
    b = [dict(c, pred=list(np.clip(np.array(c["pred"]) + rng.normal(0, 0.05, len(c["pred"])), 0, 1))) for c in a]
    for metric in ("mae", "tau_a"):
        r1 = paired_bootstrap(a, b, metric=metric, n_boot=400, seed=2)
        rs = paired_bootstrap_seeds([a], [b], metric=metric, n_boot=400, seed=2)
        assert {k: rs[k] for k in r1} == r1
        assert rs["n_seeds"] == 1 and rs["per_seed"] == [r1["diff"]]


def test_seed_bootstrap_two_seeds_two_episodes_exact_atoms():
    # Seed 0: every clip of a is worse by 0.2; seed 1: a is better by 0.1 (same on both episodes,
    # so resampling episodes changes nothing). Resampling 2 seeds: (s0, s0) p 1/4 -> 0.2,
    # mixed p 1/2 -> 0.05, (s1, s1) p 1/4 -> -0.1: the 95 % interval is [-0.1, 0.2], the observed
    # difference the mean over seeds 0.05.
    lab = [0.0, 1.0]

    def runs(err_a, err_b):
        a = [clip(e, ["cam0"], [err_a, 1 - err_a], lab) for e in ("e1", "e2")]
        b = [clip(e, ["cam0"], [err_b, 1 - err_b], lab) for e in ("e1", "e2")]
        return a, b
    (a0, b0), (a1, b1) = runs(0.3, 0.1), runs(0.1, 0.2)
    r = paired_bootstrap_seeds([a0, a1], [b0, b1], n_boot=20000, seed=0)
    assert r["n_seeds"] == 2 and r["n_episodes"] == 2
    assert r["per_seed"] == pytest.approx([0.2, -0.1], abs=1e-12)
    assert r["diff"] == pytest.approx(0.05, abs=1e-12)
    assert r["low"] == pytest.approx(-0.1, abs=1e-12)
    assert r["high"] == pytest.approx(0.2, abs=1e-12)


def test_seed_bootstrap_interval_covers_the_spread_between_seeds():
    # Monte Carlo: each seed's true difference is -0.02 + N(0, 0.02) (training noise), executions
    # add N(0, 0.01) per episode. Over 200 simulated studies with 3 seeds x 12 episodes, the
    # interval over seeds and executions must cover the true mean (-0.02) more often than one that
    # resamples executions alone from the seeds' pooled clips (which ignores training noise).
    rng = np.random.default_rng(11)
    lab = [0.0, 1.0]
    cover_seeds = cover_pooled = 0
    n = 200
    for _ in range(n):
        runs_a, runs_b = [], []
        for s in range(3):
            d_seed = -0.02 + rng.normal(0, 0.02)
            a, b = [], []
            for e in range(12):
                base = 0.15 + rng.normal(0, 0.01)
                ea, eb = base + d_seed / 2 + rng.normal(0, 0.01), base - d_seed / 2
                a.append(clip(f"e{e}", ["cam0"], [ea, 1 - ea], lab))
                b.append(clip(f"e{e}", ["cam0"], [eb, 1 - eb], lab))
            runs_a.append(a)
            runs_b.append(b)
        r = paired_bootstrap_seeds(runs_a, runs_b, n_boot=400, seed=1)
        cover_seeds += r["low"] <= -0.02 <= r["high"]
        pa = [dict(c, episode=f"{k}:{c['episode']}") for k, run in enumerate(runs_a) for c in run]
        pb = [dict(c, episode=f"{k}:{c['episode']}") for k, run in enumerate(runs_b) for c in run]
        q = paired_bootstrap(pa, pb, n_boot=400, seed=1)
        cover_pooled += q["low"] <= -0.02 <= q["high"]
    assert cover_seeds / n > 0.75            # 3 seeds make a crude but honest interval
    assert cover_seeds > cover_pooled + 0.15 * n


def test_seed_bootstrap_needs_the_same_number_of_runs():
    a = some_clips()
    with pytest.raises(ValueError, match="same number of runs"):
        paired_bootstrap_seeds([a, a], [a])


# ---- upstream metrics (GVL, Robometer) on small exact cases ---------------------------------------

from experiments.metrics import (average_precision, kendall_tau_b, pearson, spearman,  # noqa: E402
                                 upstream_metrics, value_order_correlation)


def test_pearson_spearman_kendall_hand_values():
    # x [1,2,3], y [1,2,4]: dx [-1,0,1], dy [-4/3,-1/3,5/3] -> 3 / sqrt(2 * 42/9)
    assert pearson([1, 2, 3], [1, 2, 4]) == pytest.approx(9 / math.sqrt(84), abs=1e-15)
    assert math.isnan(pearson([0.5, 0.5, 0.5], [0, 1, 2]))           # constant: undefined
    # ties take the average rank: x ranks [1, 2.5, 2.5, 4], y ranks [1, 2, 3, 4] -> 4.5 / sqrt(4.5 * 5)
    assert spearman([0.1, 0.4, 0.4, 0.9], [0, 1, 2, 3]) == pytest.approx(math.sqrt(0.9), abs=1e-15)
    # pairs C C D, no ties: tau_b = tau_a = 1/3
    assert kendall_tau_b([1, 2, 3], [1, 3, 2]) == pytest.approx(1 / 3, abs=1e-15)


def test_value_order_correlation_on_shuffled_frames():
    frames = [2, 0, 3, 1]                                              # displayed frame indices
    assert value_order_correlation([0.5, 0.1, 0.9, 0.3], frames) == pytest.approx(1.0, abs=1e-15)
    # pred ranks [4,1,2,3] vs frame ranks [3,1,4,2]: sum d^2 = 6 -> 1 - 6*6 / (4*15) = 0.4
    assert value_order_correlation([0.5, 0.1, 0.2, 0.3], frames) == pytest.approx(0.4, abs=1e-15)
    # the clock rises with the position in the clip: on this permutation sum d^2 = 10 -> 0
    assert value_order_correlation([0.1, 0.2, 0.3, 0.4], frames) == pytest.approx(0.0, abs=1e-15)


def test_average_precision_hand_values():
    # thresholds high to low: (P, R) = (1, .5), (.5, .5), (2/3, 1), (.5, 1) -> .5 * 1 + .5 * 2/3
    assert average_precision([0.9, 0.8, 0.7, 0.6], [1, 0, 1, 0]) == pytest.approx(5 / 6, abs=1e-15)
    # a tied score is one threshold: (1, .5), (2/3, 1), (.5, 1)
    assert average_precision([0.9, 0.5, 0.5, 0.1], [1, 1, 0, 0]) == pytest.approx(5 / 6, abs=1e-15)
    assert average_precision([0.1, 0.9], [1, 0]) == pytest.approx(0.5, abs=1e-15)
    assert math.isnan(average_precision([0.2, 0.3], [1, 1]))           # one class only


def _up(episode, pred, label, outcome, clip_type="normal", frames=None, views=("a",)):
    return {"episode": episode, "views": list(views), "group": "g", "clip_type": clip_type, "pred": pred,
            "label": label, "outcome": outcome, "task": "pick", "frames": frames}


def test_upstream_metrics_hand_case():
    clips = [
        _up("e1", [0.1, 0.5, 0.8], [0, 0.5, 1], "success"),
        _up("e1", [0.1, 0.4, 0.6], [0, 0.5, 1], "success", views=("b",)),      # final of e1: (0.8 + 0.6) / 2
        _up("e2", [0.0, 0.2, 0.3], [0, 0.3, 0.4], "failure"),
        _up("e3", [0.2, 0.6, 0.9], None, "failure"),                           # unlabeled failure
        _up("e4", [0.0, 0.5, 0.5], [0, 0.6, 1.0], "success"),
        _up("e4", [0.5, 0.5, 0.5], [1.0, 0.6, 0], "success", clip_type="reversed", frames=[2, 1, 0]),
        _up("e1", [0.9, 0.1, 0.5], [1, 0, 0.5], "success", clip_type="shuffled", frames=[2, 0, 1]),
        _up("e2", [0.3, 0.2, 0.1], [0.3, 0.4, 0], "failure", clip_type="shuffled", frames=[1, 2, 0]),
    ]
    m = upstream_metrics(clips)
    # VOC on the shuffled clips only: 1 and 1 - 6*2 / (3*8) = 0.5
    assert m["voc"] == pytest.approx(0.75, abs=1e-15)
    # reward alignment: Pearson per labelled success clip (every clip type); a constant prediction counts 0
    r = lambda a, b: np.corrcoef(a, b)[0, 1]  # noqa: E731
    expect = [r([0, .5, 1], [.1, .5, .8]), r([0, .5, 1], [.1, .4, .6]), r([0, .6, 1], [0, .5, .5]), 0.0,
              r([1, 0, .5], [.9, .1, .5])]
    assert m["reward_alignment"] == pytest.approx(np.mean(expect), abs=1e-12)
    # policy ranking over labelled executions' finals: pred [0.7, 0.3, 0.5], true [1, 0.4, 1]
    # pairs C, tie in true, C -> tau_b = 2 / sqrt(3 * 2); Spearman of ranks [3,1,2] vs [2.5,1,2.5] = sqrt(3)/2
    assert m["policy_ranking_executions"] == 3
    assert m["policy_ranking_kendall"] == pytest.approx(2 / math.sqrt(6), abs=1e-12)
    assert m["policy_ranking_spearman"] == pytest.approx(math.sqrt(3) / 2, abs=1e-12)
    # success AUPRC over all executions' finals (e3 unlabeled too): e3 .9 F, e1 .7 S, e4 .5 S, e2 .3 F
    # -> (P, R) = (0, 0), (.5, .5), (2/3, 1), (.5, 1): .5 * .5 + .5 * 2/3
    assert m["success_auprc"] == pytest.approx(7 / 12, abs=1e-12)


def test_upstream_metrics_undefined_without_their_clips():
    m = upstream_metrics([_up("e1", [0.1, 0.5], [0, 1], "success")])
    assert math.isnan(m["voc"]) and math.isnan(m["success_auprc"])       # no shuffled clip; one outcome
    assert math.isnan(m["policy_ranking_kendall"]) and m["policy_ranking_executions"] == 0
    assert m["reward_alignment"] == pytest.approx(1.0, abs=1e-12)
    s = summarize([_up("e1", [0.1, 0.5], [0, 1], "success")])
    assert s["clips"] == 1 and s["reward_alignment"] == pytest.approx(1.0, abs=1e-12) and "voc" in s
    assert all(isinstance(v, (int, float)) for v in s.values())          # numbers only (scripts round them)

def test_auroc_is_the_mann_whitney_probability():
    from experiments.metrics import auroc

    assert auroc([0.9, 0.8], [0.1, 0.2]) == 1.0 and auroc([0.1], [0.9]) == 0.0
    assert auroc([0.5, 0.5], [0.5]) == 0.5                       # ties count one half: a constant predictor
    assert auroc([0.3, 0.9], [0.5, 0.1]) == 0.75                 # 3 of the 4 pairs ordered
    assert np.isnan(auroc([], [0.1]))


def test_auroc_standard_error_hand_values():
    from experiments.metrics import auroc_standard_error

    # A = 0.5: Q1 = Q2 = 1/3, so SE^2 = (1/4 + 11/12 + 11/12) / 144 for 12 + 12 examples
    assert auroc_standard_error(0.5, 12, 12) == pytest.approx(math.sqrt((0.25 + 22 / 12) / 144), abs=1e-15)
    # A = 0.8, 5 + 5: Q1 = 0.8 / 1.2, Q2 = 1.28 / 1.8
    q1, q2 = 0.8 / 1.2, 1.28 / 1.8
    assert auroc_standard_error(0.8, 5, 5) == pytest.approx(math.sqrt((0.16 + 4 * (q1 - 0.64) + 4 * (q2 - 0.64)) / 25),
                                                            abs=1e-15)
    assert auroc_standard_error(1.0, 3, 4) == 0.0                      # perfect separation: no spread left
    assert auroc_standard_error(0.5, 24, 24) < auroc_standard_error(0.5, 12, 12)
    assert math.isnan(auroc_standard_error(0.5, 0, 3))
