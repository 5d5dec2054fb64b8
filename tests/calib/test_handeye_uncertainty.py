"""Issue 22: the whole-procedure uncertainty and the selection among estimators and closed forms."""

import numpy as np
import pytest
from scipy.stats import chi2

from calib.handeye import (AXES, CLOSED_FORM, ESTIMATORS, HAND_EYE_METHODS, ROBOT_WORLD_METHODS, TIED_MEAN,
                           HandEyeConfig, _from_theta, _theta, calibrate_handeye, closed_forms, honest_covariance, mean_transform,
                           near_tie, select_candidate, select_with_mean, spread_at_board_mm,
                           whole_procedure_jackknife)
from calib.intrinsics import fit_T_cam_board
from rigtools.se3 import make_transform, matrix_from_rotvec

from conftest import TRUE_OPENCV
from test_handeye_poses import GRID, exact_captures


def _loo(px: dict[str, float]) -> dict:
    return {"per_capture": {n: {"px": v, "mm": 0.0} for n, v in px.items()}}


def test_selection_takes_the_best_unless_a_tie_moves_less():
    rng = np.random.default_rng(0)
    names = [f"{k:02d}" for k in range(12)]
    base = 2.0 + rng.normal(0, 0.3, 12)
    # A best; B higher by 0.05 px^2 on average, its paired standard error 0.075 (a tie); C far worse
    jitter = 0.25 * (-1.0) ** np.arange(12)
    loos = {"A": _loo(dict(zip(names, base))),
            "B": _loo(dict(zip(names, np.sqrt(base**2 + 0.05 + jitter)))),
            "C": _loo(dict(zip(names, base + 3.0)))}
    chosen, info = select_candidate(loos, {"A": 2.0, "B": 1.0, "C": 0.1})
    assert info["best_leave_one_out"] == "A" and set(info["ties"]) == {"A", "B"}
    assert chosen == "B"                                         # tied and moves less
    p = info["paired_vs_best"]["B"]
    assert 0 < p["mean_diff_px2"] <= p["se_px2"]
    # the same B, but clearly worse (beyond one standard error): the best is kept, spread or not
    loos["B"] = _loo(dict(zip(names, np.sqrt(base**2 + 1.0 + 0.1 * jitter))))
    chosen, info = select_candidate(loos, {"A": 2.0, "B": 1.0, "C": 0.1})
    assert chosen == "A" and info["ties"] == ["A"]
    # no leave-one-out: the fallback
    assert select_candidate({}, {}) == ("errors-in-variables", None)


def test_a_drifting_closed_form_wins_on_error_only():
    """Andreff and Li (outside CONSISTENT_FORMS) may be chosen as the lowest error, never by the
    spread tie-break: kuka_1's loss to a closed form came from Andreff entering the tie in folds."""
    rng = np.random.default_rng(1)
    names = [f"{k:02d}" for k in range(12)]
    base = 2.0 + rng.normal(0, 0.3, 12)
    jitter = 0.25 * (-1.0) ** np.arange(12)
    tied = np.sqrt(base**2 + 0.05 + jitter)                       # within one paired SE of the best
    horaud, andreff = CLOSED_FORM + "horaud", CLOSED_FORM + "andreff"
    loos = {horaud: _loo(dict(zip(names, base))), andreff: _loo(dict(zip(names, tied))),
            "reprojection": _loo(dict(zip(names, base + 3.0)))}
    chosen, info = select_candidate(loos, {horaud: 2.0, andreff: 1.0, "reprojection": 0.1})
    assert chosen == horaud and info["tied_not_eligible"] == [andreff] and info["ties"] == [horaud]
    # the same tie with a consistent form: the smaller spread wins, as before
    tsai = CLOSED_FORM + "tsai"
    loos2 = {horaud: loos[horaud], tsai: loos[andreff]}
    assert select_candidate(loos2, {horaud: 2.0, tsai: 1.0})[0] == tsai
    # Andreff as the lowest error is chosen
    loos3 = {horaud: _loo(dict(zip(names, base + 1.0))), andreff: loos[horaud]}
    assert select_candidate(loos3, {horaud: 0.5, andreff: 1.0})[0] == andreff


def test_spread_at_board_combines_rotation_and_translation():
    cov = np.diag([0.1**2, 0, 0, 0.3**2, 0.4**2, 0])     # 0.1 deg about x; 0.5 mm in all
    expect = np.hypot(0.5, np.deg2rad(0.1) * 800.0)
    assert spread_at_board_mm(cov, 800.0) == pytest.approx(expect)


def test_cr2_is_hc2_for_singleton_clusters_and_unbiased_where_the_sandwich_is_low():
    """``cluster_cov_cr2``: with one row per cluster it is MacKinnon and White's HC2 exactly; with 6 clusters
    of 5 rows and 3 parameters its mean over draws of iid noise is the true covariance (Bell and
    McCaffrey: exactly unbiased for a linear model), where the plain cluster sandwich is 20-30 % low."""
    from calib.uncertainty import cluster_cov_cr2

    rng = np.random.default_rng(0)
    X = rng.normal(size=(30, 3))
    M = np.linalg.inv(X.T @ X)
    e = rng.normal(size=30)
    r = e - X @ (M @ X.T @ e)
    h = np.einsum("ij,jk,ik->i", X, M, X)
    hc2 = M @ (X.T * (r**2 / (1 - h))) @ X @ M
    np.testing.assert_allclose(cluster_cov_cr2(X, r, np.arange(31)), hc2, rtol=1e-10, atol=1e-14)
    edges = np.arange(0, 31, 5)
    E = rng.normal(size=(3000, 30))
    R = E - E @ (X @ M @ X.T)                                   # the residuals of each draw's fit
    cr2 = np.mean([cluster_cov_cr2(X, rr, edges, M) for rr in R], axis=0)
    sw = np.mean([M @ sum(np.outer(X[a:b].T @ rr[a:b], X[a:b].T @ rr[a:b]) for a, b in zip(edges[:-1], edges[1:])) @ M
                  for rr in R], axis=0)
    ratio_cr2, ratio_sw = np.diag(cr2) / np.diag(M), np.diag(sw) / np.diag(M)
    assert np.all(np.abs(ratio_cr2 - 1) < 0.06), ratio_cr2                # MC error about 3 % at 3000 draws
    assert np.all(ratio_sw < 0.92), ratio_sw


def _clustered_draw(rng, Jf, Jr, Jn, s_random: float, tau: float, sigma: float, s_fit: float = 0.5):
    """Residuals and random effects of a penalised fit (prior ``s_fit`` on the tested effects) to data with
    tested effects of std ``s_random``, per-group effects of std ``tau`` and noise ``sigma``."""
    F, K = Jf.shape[1], Jr.shape[1]
    y = (Jf @ rng.normal(size=F) + Jr @ (s_random * rng.normal(size=K)) + Jn @ (tau * rng.normal(size=Jn.shape[1]))
         + sigma * rng.normal(size=len(Jf)))
    A = np.c_[Jf, Jr]
    Aa = np.r_[A, np.c_[np.zeros((K, F)), np.eye(K) * sigma / s_fit]]
    x = np.linalg.lstsq(Aa, np.r_[y, np.zeros(K)], rcond=None)[0]
    return A @ x - y, x[F:]                                     # residuals as least_squares has them: model - data


def test_variance_component_lr_holds_its_level_only_with_the_correlated_errors_modelled():
    """``variance_component_lr``: 12 clusters of 10 rows, each cluster with its own 2 random effects (the
    captures' pose noise), 6 tested effects shared by all rows (link errors), two of them confounded with
    the fixed effects. With none of the tested effects present it rejects at about its 5 % level when the
    clusters' effects are in the model, and almost always when they are left out (what made every simulated
    session without link errors "show" them); with them present it rejects and estimates their std."""
    from calib.uncertainty import variance_component_bound, variance_component_lr

    rng = np.random.default_rng(1)
    R, F, K, n = 120, 5, 6, 12
    Jf = rng.normal(size=(R, F))
    Jn = np.zeros((R, 2 * n))
    Jr = np.zeros((R, K))
    for g in range(n):          # a cluster's own effects move its rows as the tested ones do (both: the link's pose)
        Jn[10 * g:10 * g + 10, 2 * g:2 * g + 2] = rng.normal(size=(10, 2))
        Jr[10 * g:10 * g + 10] = Jn[10 * g:10 * g + 10, 2 * g:2 * g + 2] @ rng.normal(size=(2, K))
    Jr[:, :2] = Jf[:, :2]                                        # confounded: the fixed effects absorb these
    groups = np.zeros(2 * n, int)
    bound = variance_component_bound()
    assert abs(bound - chi2.ppf(0.90, 1)) < 1e-9
    with_, without = [], []
    for _ in range(60):
        r, u = _clustered_draw(rng, Jf, Jr, Jn, 0.0, 0.5, 0.3)
        with_.append(variance_component_lr(Jf, Jr, r, u, 0.3, J_nuisance=Jn, nuisance_groups=groups)[0] > bound)
        without.append(variance_component_lr(Jf, Jr, r, u, 0.3)[0] > bound)
    assert np.mean(with_) < 0.12, np.mean(with_)                 # 5 % (2-4 % seen at 400 draws): SE 2.8 % at 60
    assert np.mean(without) > 0.5, np.mean(without)
    hits, s_hat = [], []
    for _ in range(20):
        r, u = _clustered_draw(rng, Jf, Jr, Jn, 1.0, 0.5, 0.3)
        stat, s, var = variance_component_lr(Jf, Jr, r, u, 0.3, J_nuisance=Jn, nuisance_groups=groups)
        hits.append(stat > bound)
        s_hat.append(s)
        assert var.shape == (3,) and np.isclose(var[1], s**2)
    assert np.mean(hits) > 0.8, np.mean(hits)
    assert 0.6 < np.median(s_hat) < 1.5, np.median(s_hat)      # four effects identifiable: a rough estimate


def test_variance_components_recover_the_noise_and_each_clusters_effect_variance():
    """``variance_components`` (REML, no tested block): 30 clusters of 12 rows, each with its own 3 effects in
    two groups of different variance; over 20 draws the median estimates are within 15 % of the truth, and
    leaving the clusters' effects out of the model would put their variance into the noise."""
    from calib.uncertainty import variance_components

    rng = np.random.default_rng(4)
    n, m, F = 30, 12, 6
    R = n * m
    Jf = rng.normal(size=(R, F))
    Jn = np.zeros((R, 3 * n))
    for g in range(n):
        Jn[m * g:m * g + m, 3 * g:3 * g + 3] = rng.normal(size=(m, 3))
    groups = np.tile([0, 0, 1], n)
    taus = np.tile([0.6, 0.6, 0.2], n)
    est = []
    for _ in range(20):
        y = Jf @ rng.normal(size=F) + Jn @ (taus * rng.normal(size=3 * n)) + 0.3 * rng.normal(size=R)
        r = Jf @ np.linalg.lstsq(Jf, y, rcond=None)[0] - y
        v = variance_components(Jf, r, 0.5, J_nuisance=Jn, nuisance_groups=groups)
        assert v.shape == (3,)
        est.append(v)
        if len(est) == 1:       # the clusters' effects left out of the model: their variance read as the noise's
            alone = variance_components(Jf, r, 0.5, J_nuisance=np.zeros((R, 0)), nuisance_groups=np.zeros(0, int))
            assert alone.shape == (1,) and alone[0] > 3 * 0.09
    med = np.median(est, axis=0)
    np.testing.assert_allclose(med, [0.09, 0.36, 0.04], rtol=0.15)


def _leverage_session(rng, n=9, m=6, P=8):
    """n captures of m rows over P parameters, capture 0 alone determining the last one; within a capture the
    rows share two random effects (a capture's pose error), so its score's covariance is not its H."""
    A = [rng.standard_normal((m, P)) for _ in range(n)]
    for a in A[1:]:
        a[:, -1] *= 0.15
    Z = [rng.standard_normal((m, 2)) for _ in range(n)]
    Sig = [0.3 * np.eye(m) + 0.5 * z @ z.T for z in Z]
    return A, Sig


def test_jackknife_null_is_the_jackknife_of_the_linear_fit_under_its_noise_model():
    """``jackknife_null``: the leave-one-out jackknife of a least-squares fit with one high-leverage capture
    and correlated rows within captures, simulated fit by fit (each fold solved), has the null's mean and
    upper quantile, both for the ratio to the model variance and to the cluster sandwich; its mean is well
    above 1 (the jackknife's upward bias that the chi-square bound ignores)."""
    from calib.uncertainty import CaptureScores, jackknife_cov, jackknife_null, leave_out_groups

    rng = np.random.default_rng(1)
    A, Sig = _leverage_session(rng)
    n, P = len(A), A[0].shape[1]
    H = np.stack([a.T @ a for a in A])
    Hp = 0.5 * np.eye(P)
    scores = CaptureScores(H, np.stack([a.T @ S @ a for a, S in zip(A, Sig)]), Hp, Hp)
    groups = leave_out_groups(n, 40)
    Jq = np.eye(P)[[0, P - 1]]
    null = jackknife_null(scores, groups, Jq)
    null_c = jackknife_null(scores, groups, Jq, reported="cluster")
    Htot = H.sum(0) + Hp
    M = np.linalg.inv(Htot)
    R = np.linalg.cholesky(Hp).T
    est, vj, vr = [], [], []
    for _ in range(6000):
        e = [np.linalg.cholesky(S) @ rng.standard_normal(len(S)) for S in Sig]
        s = [a.T @ x for a, x in zip(A, e)]
        S = sum(s) + R.T @ rng.standard_normal(P)
        th = M @ S
        folds = np.array([np.linalg.solve(Htot - H[g[0]], S - s[g[0]]) for g in groups])
        r = [a.T @ (x - a @ th) for a, x in zip(A, e)]
        est.append(Jq @ th)
        vj.append(np.diag(Jq @ jackknife_cov(folds) @ Jq.T))
        vr.append(np.diag(Jq @ M @ sum(np.outer(x, x) for x in r) @ M @ Jq.T) * n / (n - 1))
    est, vj, vr = map(np.array, (est, vj, vr))
    np.testing.assert_allclose(est.var(0), null["model_var"], rtol=0.06)
    np.testing.assert_allclose(vj.mean(0) / null["model_var"], null["mean_ratio"], rtol=0.05)
    assert null["mean_ratio"][1] > 1.4 and null["mean_ratio"][0] > 1.15            # biased upward
    np.testing.assert_allclose(vr.mean(0) / null["model_var"], null_c["reported_mean"], rtol=0.05)
    np.testing.assert_allclose(vj.mean(0) / vr.mean(0), null_c["mean_ratio"], rtol=0.06)
    np.testing.assert_allclose(null_c["excess"], null["mean_ratio"], rtol=1e-12)   # E v_jk / v_model, either way
    with pytest.raises(ValueError, match="disjoint"):
        jackknife_null(scores, [[0, 1], [1, 2], [3]], Jq)
    # the bound: about 0.05 / 2 of the simulated ratios above it, per coordinate (binomial SE 0.002)
    for ratio, b in ((vj / null["model_var"], null["bound_ratio"]), (vj / vr, null_c["bound_ratio"])):
        assert np.all(np.abs(np.mean(ratio > b, axis=0) - 0.025) < 0.01), np.mean(ratio > b, axis=0)
    # equal leverage and iid rows: the mean tends to 1 and the bound to the chi-square's (G - 1 = 29)
    Ae = [rng.standard_normal((40, 3)) for _ in range(30)]
    He = np.stack([a.T @ a for a in Ae])
    flat = jackknife_null(CaptureScores(He, He, np.zeros((3, 3)), np.zeros((3, 3))), leave_out_groups(30, 40),
                          np.eye(3), draws=20000)
    np.testing.assert_allclose(flat["mean_ratio"], 1.0, atol=0.06)
    np.testing.assert_allclose(flat["bound_ratio"], chi2.ppf(1 - 0.05 / 3, 29) / 29, rtol=0.08)


def test_honest_covariance_with_the_fits_scores_takes_the_jackknife_without_its_bias():
    """With ``scores``, an axis fails only beyond the null's bound, and a failed axis gets the jackknife's
    variance over the null's mean ratio, the model's correlations kept."""
    from calib.uncertainty import CaptureScores, jackknife_null

    rng = np.random.default_rng(4)
    A, Sig = _leverage_session(rng, n=10, m=8, P=12)
    H = np.stack([a.T @ a for a in A])
    scores = CaptureScores(H, np.stack([a.T @ S @ a for a, S in zip(A, Sig)]), 1e-3 * np.eye(12), 1e-3 * np.eye(12))
    T = make_transform(matrix_from_rotvec(np.array([0.3, -0.2, 1.0])), np.array([0.05, -0.02, 0.1]))
    J = np.zeros((6, 6))
    J[:3, :3] = np.rad2deg(1.0) * np.eye(3)
    J[3:, 3:] = 1e3 * T[:3, :3]
    groups = [[k] for k in range(10)]
    null = jackknife_null(scores, groups, np.concatenate([J, np.zeros((6, 6))], axis=1))
    M = np.linalg.inv(H.sum(0) + 1e-3 * np.eye(12))
    cov = (M @ (scores.B.sum(0) + scores.B_prior) @ M)[:6, :6]
    C = J @ cov @ J.T
    np.testing.assert_allclose(np.diag(C), null["model_var"], rtol=1e-6)
    factors = null["bound_ratio"] * np.array([0.9, 1.1, 0.5, 2.0, 0.99, 1.5])
    C_jk = np.diag(np.diag(C) * factors)
    new, rec = honest_covariance(cov, T, {"cov_deg_mm": C_jk, "folds": 10, "folds_refused": 0, "chosen": {},
                                          "groups": groups}, scores=scores)
    assert rec["inflated"] == ["ry_deg", "tx_mm", "tz_mm"]
    v_new = np.diag(J @ new @ J.T)
    expect = np.where(np.isin(AXES, rec["inflated"]), np.diag(C_jk) / null["excess"], np.diag(C))
    np.testing.assert_allclose(v_new, expect, rtol=1e-9)
    assert np.all(v_new >= np.diag(C) * (1 - 1e-12))
    corr = lambda M: M / np.sqrt(np.outer(np.diag(M), np.diag(M)))   # noqa: E731
    np.testing.assert_allclose(corr(J @ new @ J.T), corr(C), atol=1e-12)
    np.testing.assert_allclose(list(rec["expected_std_ratio"].values()), np.sqrt(null["excess"]), rtol=1e-12)
    # the given intrinsics' term: no fold sees it, so it is added after the test, not tested
    extra = 0.5 * cov
    with_extra, rec_x = honest_covariance(cov, T, {"cov_deg_mm": C_jk, "folds": 10, "folds_refused": 0, "chosen": {},
                                                   "groups": groups}, scores=scores, cov_extra=extra)
    assert rec_x["inflated"] == rec["inflated"]
    np.testing.assert_allclose(with_extra, new + extra, rtol=1e-12)


def test_honest_covariance_raises_only_the_axes_beyond_the_bound():
    T = make_transform(matrix_from_rotvec(np.array([0.3, -0.2, 1.0])), np.array([0.05, -0.02, 0.1]))
    # model covariance in gtsam local coordinates: 0.01 rad-ish rotation, 1 mm translation, correlated
    A = np.random.default_rng(3).normal(size=(6, 6))
    cov = (A @ A.T + 6 * np.eye(6)) * np.r_[[1e-6] * 3, [1e-6] * 3]
    J = np.zeros((6, 6))
    J[:3, :3] = np.rad2deg(1.0) * np.eye(3)
    J[3:, 3:] = 1e3 * T[:3, :3]
    C = J @ cov @ J.T
    G = 8
    bound = chi2.ppf(1 - 0.05 / 6, G - 1) / (G - 1)
    factors = np.array([1.0, 0.5 * bound, 1.2 * bound, 1.0, 4.0 * bound, 0.9])   # jackknife / model variance
    C_jk = np.diag(np.diag(C) * factors)
    new, rec = honest_covariance(cov, T, {"cov_deg_mm": C_jk, "folds": G, "folds_refused": 0, "chosen": {"x": G}})
    assert rec["inflated"] == ["rz_deg", "ty_mm"]
    assert rec["bound_std_ratio"] == pytest.approx(np.sqrt(bound))
    s_new = np.sqrt(np.diag(J @ new @ J.T))
    s_model, s_jk = np.sqrt(np.diag(C)), np.sqrt(np.diag(C_jk))
    np.testing.assert_allclose(s_new, np.where(np.isin(AXES, rec["inflated"]), s_jk, s_model), rtol=1e-9)
    # the model's correlations are kept
    corr = lambda M: M / np.sqrt(np.outer(np.diag(M), np.diag(M)))   # noqa: E731
    np.testing.assert_allclose(corr(J @ new @ J.T), corr(C), atol=1e-12)
    # nothing beyond the bound: the model's covariance unchanged
    same, rec = honest_covariance(cov, T, {"cov_deg_mm": C * 0.9 * bound, "folds": G, "folds_refused": 0,
                                          "chosen": {}})
    assert rec["inflated"] == [] and same is cov
    # no model (a closed form): the jackknife's
    jk_only, rec = honest_covariance(None, T, {"cov_deg_mm": C_jk, "folds": G, "folds_refused": 0, "chosen": {}})
    np.testing.assert_allclose(J @ jk_only @ J.T, C_jk, atol=1e-12)
    assert rec["model_std"] is None


def test_simulated_session_with_real_robot_noise_never_loses_to_a_closed_form():
    """10 captures, logged poses off by 2 mm / 0.3 deg (real-robot level): every closed form is a
    candidate; the chosen one predicts the left-out captures within one paired standard error of
    the best of all (closed forms included), and the whole procedure is refitted without each
    capture (10 folds) with its own choice in each."""
    T_true, caps = exact_captures(GRID, TRUE_OPENCV, "eye-in-hand", 10, 104, link_noise=(0.3, 0.002))
    res = calibrate_handeye(TRUE_OPENCV, caps, mode="eye-in-hand")
    sel = res.selection
    forms = [k for k in sel["leave_one_out_rms_px"] if k.startswith(CLOSED_FORM)]
    assert len(forms) >= 5 and {"errors-in-variables", "reprojection"} <= set(sel["leave_one_out_rms_px"])
    p = sel["paired_vs_best"][res.estimator]
    assert p["mean_diff_px2"] <= p["se_px2"]
    best_form = min(sel["leave_one_out_rms_px"][k] for k in forms)
    assert sel["leave_one_out_rms_px"][res.estimator] <= best_form or res.estimator in sel["ties"]
    w = res.whole_procedure
    assert w["folds"] == 10 and sum(w["chosen"].values()) == 10
    # the reported std is never below the model's, and at least the jackknife's where raised
    s = res.std_deg_mm
    if w["model_std"] is not None:
        for a in AXES:
            assert s[a] >= w["model_std"][a] * (1 - 1e-9)
            if a in w["inflated"]:
                assert s[a] == pytest.approx(w["std"][a], rel=1e-6)
    block = res.summary()
    assert block["whole_procedure_jackknife"] is w and block["std_source"] == res.std_source


def test_whole_procedure_off_keeps_the_model_std():
    _, caps = exact_captures(GRID, TRUE_OPENCV, "eye-in-hand", 8, 3, link_noise=(0.3, 0.002))
    cfg = HandEyeConfig(whole_procedure_folds=0, estimator="errors-in-variables")
    res = calibrate_handeye(TRUE_OPENCV, caps, mode="eye-in-hand", config=cfg)
    assert res.whole_procedure is None and res.std_source == "model" and res.estimator == "errors-in-variables"


def test_near_tie_names_the_rivals_a_fold_could_choose():
    rng = np.random.default_rng(1)
    names = [f"{k:02d}" for k in range(12)]
    base = 2.0 + rng.normal(0, 0.3, 12)
    jitter = 0.25 * (-1.0) ** np.arange(12)
    loos = {"A": _loo(dict(zip(names, base))), "C": _loo(dict(zip(names, base + 3.0)))}
    for shift, rivals in ((0.05, ["A"]), (0.15, ["B"]), (1.0, [])):
        # B behind A by `shift` px^2 (paired SE 0.075): tied (chosen, moves less), 2 SE behind, 13 SE behind
        loos["B"] = _loo(dict(zip(names, np.sqrt(base**2 + shift + jitter))))
        chosen, info = select_candidate(loos, {"A": 2.0, "B": 1.0, "C": 0.1})
        assert near_tie(info) == rivals, shift
    assert near_tie(None) == []


def test_a_near_tie_makes_each_fold_choose_as_the_tool_does_on_it():
    """8 captures with real-robot pose noise, 4 folds of 2: with ``nested`` each fold's choice is the
    one ``calibrate_handeye`` makes on the fold's captures from scratch (its own leave-one-out)."""
    _, caps = exact_captures(GRID, TRUE_OPENCV, "eye-in-hand", 8, 104, link_noise=(0.3, 0.002))
    cfg = HandEyeConfig(whole_procedure_folds=4)
    meas = [fit_T_cam_board(TRUE_OPENCV, c.obj, c.uv) for c in caps]
    every = [*ESTIMATORS, *(CLOSED_FORM + m for m in (*HAND_EYE_METHODS, *ROBOT_WORLD_METHODS))]
    wp = whole_procedure_jackknife(TRUE_OPENCV, "eye-in-hand", caps, meas, cfg, np.eye(4), loos={}, spreads={},
                                   nested=every)
    expect = {}
    for g in range(4):
        sub = [c for k, c in enumerate(caps) if k % 4 != g]
        pick = calibrate_handeye(TRUE_OPENCV, sub, mode="eye-in-hand",
                                 config=HandEyeConfig(whole_procedure_folds=0)).estimator
        expect[pick] = expect.get(pick, 0) + 1
    assert wp["nested"] == sorted(every) and wp["folds"] == 4 and wp["chosen"] == expect
    # restricted to the near-tied (``near_tie``): the folds choose among those only (or their mean, when tied)
    few = ["reprojection", CLOSED_FORM + "tsai"]
    wp = whole_procedure_jackknife(TRUE_OPENCV, "eye-in-hand", caps, meas, cfg, np.eye(4), loos={}, spreads={},
                                   nested=few)
    assert set(wp["chosen"]) <= {*few, TIED_MEAN} and sum(wp["chosen"].values()) == 4


def test_a_tie_is_averaged_when_the_mean_is_itself_within_it():
    """``select_with_mean`` on exact per-capture errors: A best, B tied (paired diff 0.05 px^2, SE 0.075),
    C far worse. The mean of A and B (its leave-one-out given) replaces the spread tie-break when its
    own paired difference from A is within its SE; otherwise B (the smaller spread) stays chosen; with
    a clear winner the mean is never asked for."""
    names = [f"{k:02d}" for k in range(12)]
    base = 2.0 + 0.1 * np.arange(12)
    jitter = 0.25 * (-1.0) ** np.arange(12)
    loos = {"A": _loo(dict(zip(names, base))), "B": _loo(dict(zip(names, np.sqrt(base**2 + 0.05 + jitter)))),
            "C": _loo(dict(zip(names, base + 3.0)))}
    spreads = {"A": 2.0, "B": 1.0, "C": 0.1}
    asked = []

    def mean_of(sq_shift):
        def mean_loo(members):
            asked.append(sorted(members))
            return _loo(dict(zip(names, np.sqrt(base**2 + sq_shift))))
        return mean_loo

    # the mean 0.02 px^2 behind A on every capture: SE 0, so 0.02 > 0 is outside the tie -> B by spread
    chosen, info = select_with_mean(loos, spreads, mean_of(0.02))
    assert chosen == "B" and asked == [["A", "B"]] and TIED_MEAN not in info["ties"]
    assert info["paired_vs_best"][TIED_MEAN] == pytest.approx({"mean_diff_px2": 0.02, "se_px2": 0.0}, abs=1e-12)
    assert info["tied_mean"] == {"members": ["A", "B"], "tie_break_choice": "B"}
    # the mean better than A on every capture: chosen, and named among the ties
    chosen, info = select_with_mean(loos, spreads, mean_of(-0.03))
    assert chosen == TIED_MEAN == info["chosen"] and info["ties"] == ["A", "B", TIED_MEAN]
    assert info["leave_one_out_rms_px"][TIED_MEAN] == pytest.approx(np.sqrt(np.mean(base**2 - 0.03)))
    # the mean behind A by less than its own paired SE: within the tie, chosen
    jit = np.sqrt(base**2 + 0.01 + jitter)
    chosen, info = select_with_mean(loos, spreads, lambda m: _loo(dict(zip(names, jit))))
    p = info["paired_vs_best"][TIED_MEAN]
    assert chosen == TIED_MEAN and 0 < p["mean_diff_px2"] <= p["se_px2"]
    # a clear winner: no tie, the mean is not asked for, select_candidate's answer
    asked.clear()
    loos["B"] = _loo(dict(zip(names, np.sqrt(base**2 + 1.0 + 0.1 * jitter))))
    assert select_with_mean(loos, spreads, mean_of(-1.0))[0] == "A" and asked == []
    # no mean_loo: exactly select_candidate
    assert select_with_mean(loos, spreads) == select_candidate(loos, spreads)


def test_mean_transform_and_theta_round_trip():
    rng = np.random.default_rng(3)
    T = make_transform(matrix_from_rotvec(rng.normal(0, 1, 3)), rng.normal(0, 0.1, 3))
    th = np.r_[rng.normal(0, 0.5, 3), rng.normal(0, 2.0, 3)]           # deg, mm
    assert _from_theta(T, _theta(T, _from_theta(T, th))) == pytest.approx(_from_theta(T, th), abs=1e-12)
    assert _theta(T, _from_theta(T, th)) == pytest.approx(th, abs=1e-9)
    # symmetric offsets about T average back to T; translations average arithmetically
    M = mean_transform([_from_theta(T, th), _from_theta(T, -th)])
    assert _theta(T, M) == pytest.approx(np.zeros(6), abs=1e-9)
    M = mean_transform([T, _from_theta(T, np.r_[0, 0, 0, 3.0, 0, 0])])
    assert _theta(T, M) == pytest.approx([0, 0, 0, 1.5, 0, 0], abs=1e-12)


def test_simulated_session_with_a_tie_of_closed_forms_reports_their_mean():
    """10 captures with real-robot pose noise where five closed forms tie: ``auto`` reports their mean
    (rotations' chordal mean, mean translation of the forms OpenCV gives on the captures), which
    predicts the left-out captures no worse than the members on average (the Jensen argument of
    ``select_with_mean``); its whole-procedure folds average the members refitted on them, without
    nesting, and the reported std is at least the mean's own leave-one-out jackknife."""
    T_true, caps = exact_captures(GRID, TRUE_OPENCV, "eye-in-hand", 10, 105, link_noise=(0.3, 0.002))
    res = calibrate_handeye(TRUE_OPENCV, caps, mode="eye-in-hand")
    sel = res.selection
    members = sel["tied_mean"]["members"]
    assert res.estimator == TIED_MEAN and len(members) >= 2 and all(m.startswith(CLOSED_FORM) for m in members)
    meas = [fit_T_cam_board(TRUE_OPENCV, c.obj, c.uv) for c in caps if c.name in res.captures_used]
    forms = closed_forms("eye-in-hand", [c.T_world_link for c in caps if c.name in res.captures_used], meas)
    assert res.T == pytest.approx(mean_transform(forms[m[len(CLOSED_FORM):]][0] for m in members), abs=1e-12)
    rms = sel["leave_one_out_rms_px"]
    assert rms[TIED_MEAN] ** 2 <= np.mean([rms[m] ** 2 for m in members])
    p = sel["paired_vs_best"][TIED_MEAN]
    assert p["mean_diff_px2"] <= p["se_px2"] and TIED_MEAN in sel["ties"]
    w = res.whole_procedure
    assert w["nested_choice"] == [] and w["folds"] == 10 and w["chosen"].get(TIED_MEAN, 0) >= 1
    own = res.jackknife_std
    assert all(res.std_deg_mm[a] >= own[a] * (1 - 1e-9) for a in AXES)


def test_gtsam_capture_scores_give_back_the_errors_in_variables_marginal():
    """``gtsam_capture_scores``: each capture's link pose profiled out by its Schur complement, the per-capture
    information sums to the graph's, so its inverse's T block is gtsam's marginal covariance of T (the
    covariance errors-in-variables reports); and the leave-one-out of a capture drops exactly its rows."""
    from calib.handeye import _fit_candidates, diagnose, gtsam_capture_scores

    _, caps = exact_captures(GRID, TRUE_OPENCV, "eye-in-hand", 8, 7, link_noise=(0.1, 0.001))
    meas = [fit_T_cam_board(TRUE_OPENCV, c.obj, c.uv) for c in caps]
    cfg = HandEyeConfig(estimator="errors-in-variables")
    d = diagnose(TRUE_OPENCV, "eye-in-hand", caps, meas)
    fit = _fit_candidates(TRUE_OPENCV, "eye-in-hand", caps, cfg, d, marginals=True)["errors-in-variables"]
    sc = gtsam_capture_scores(TRUE_OPENCV, "eye-in-hand", caps, cfg, fit)
    assert sc.H.shape == (8, 12, 12) and np.array_equal(sc.H, sc.B)
    C = np.linalg.inv(sc.H.sum(0) + sc.H_prior)[:6, :6]
    np.testing.assert_allclose(C, fit[3], rtol=1e-5, atol=1e-14)
    # without capture 3: the same graph over the other captures, at the same values
    sub = caps[:3] + caps[4:]
    noise = fit[6]
    from calib.handeye import NoiseModel
    nz = NoiseModel(noise.sigma_px, noise.prior_rot_rad, noise.prior_trans_m,
                    tuple(w for k, w in enumerate(noise.corner_weights) if k != 3), noise.prior_axis)
    sub_fit = (fit[0], fit[1], fit[2], None, None, fit[5][:3] + fit[5][4:], nz)
    sc_sub = gtsam_capture_scores(TRUE_OPENCV, "eye-in-hand", sub, cfg, sub_fit)
    np.testing.assert_allclose(sc_sub.H, np.delete(sc.H, 3, axis=0), rtol=1e-9, atol=1e-9)


def test_gtsam_capture_scores_under_another_noise_model_of_the_data():
    """``noise_of_data``: each profiled score's covariance under the data's own noise model. The fit's own model
    gives back ``H``; scaling every corner and pose sigma of the data by c scales it by c^2; and data whose
    link poses are noisier than the fit's encoder-floor priors (reprojection's) give scores the pose rows
    dominate, far above ``H``."""
    from dataclasses import replace

    from calib.handeye import _fit_candidates, diagnose, gtsam_capture_scores

    _, caps = exact_captures(GRID, TRUE_OPENCV, "eye-in-hand", 8, 7, link_noise=(0.1, 0.001))
    meas = [fit_T_cam_board(TRUE_OPENCV, c.obj, c.uv) for c in caps]
    cfg = HandEyeConfig()
    d = diagnose(TRUE_OPENCV, "eye-in-hand", caps, meas)
    cands = _fit_candidates(TRUE_OPENCV, "eye-in-hand", caps, cfg, d, marginals=True)
    for name in ("errors-in-variables", "reprojection"):
        fit = cands[name]
        own = fit[6]
        sc = gtsam_capture_scores(TRUE_OPENCV, "eye-in-hand", caps, cfg, fit)
        same = gtsam_capture_scores(TRUE_OPENCV, "eye-in-hand", caps, cfg, fit, noise_of_data=own)
        np.testing.assert_allclose(same.B, sc.H, rtol=1e-6, atol=1e-9 * np.abs(sc.H).max())
        np.testing.assert_array_equal(same.H, sc.H)
        c = 1.7
        scaled = replace(own, sigma_px=c * own.sigma_px, prior_rot_rad=c * own.prior_rot_rad,
                         prior_trans_m=c * own.prior_trans_m,
                         prior_axis=None if own.prior_axis is None else tuple(c * np.asarray(own.prior_axis)))
        big = gtsam_capture_scores(TRUE_OPENCV, "eye-in-hand", caps, cfg, fit, noise_of_data=scaled)
        np.testing.assert_allclose(big.B, c**2 * sc.H, rtol=1e-6, atol=1e-9 * np.abs(sc.H).max())
    learned = cands["errors-in-variables"][6]
    rep = gtsam_capture_scores(TRUE_OPENCV, "eye-in-hand", caps, cfg, cands["reprojection"], noise_of_data=learned)
    assert np.all(np.trace(rep.B, axis1=1, axis2=2) > 3 * np.trace(rep.H, axis1=1, axis2=2))
    # the ratios meet their own rows: each capture's 6 prior rows come first (``_capture_rows``), rotation then
    # translation in ``prior_sigmas``' order (whitened: the link block of its prior rows is diag(1 / sigma)) ...
    from calib.handeye import _capture_rows, _linearized
    T, N, cam, _, _, links, own = cands["reprojection"]
    per_axis = replace(own, prior_axis=(1e-4, 2e-4, 3e-4, 1e-5, 2e-5, 3e-5))
    A, _ = _linearized(TRUE_OPENCV, "eye-in-hand", caps, cfg, per_axis, T, N, links, cam)
    for i, (a, b) in enumerate(_capture_rows(caps)):
        # (the prior's Jacobian at the link pose, off the logged one by the fit: diagonal to 1e-3)
        np.testing.assert_allclose(np.abs(A[a:a + 6, 12 + 6 * i:18 + 6 * i]),
                                   np.diag(1 / np.asarray(per_axis.prior_axis)), rtol=1e-3, atol=1e-3 * 1e5)
        assert not np.any(A[a:a + 6, :12])
    # ... so data noisier on one axis of the pose alone (rx by c) add to each score's covariance one rank-one term,
    # the profiled score of that row: (c^2 - 1) p p^T
    fit = (T, N, cam, None, None, links, per_axis)
    base = gtsam_capture_scores(TRUE_OPENCV, "eye-in-hand", caps, cfg, fit)
    for axis in (0, 4):
        sig = np.asarray(per_axis.prior_axis).copy()
        sig[axis] *= c
        one = gtsam_capture_scores(TRUE_OPENCV, "eye-in-hand", caps, cfg, fit,
                                   noise_of_data=replace(per_axis, prior_axis=tuple(sig)))
        for i, ((a, b), H, B) in enumerate(zip(_capture_rows(caps), base.H, one.B)):
            As, Al = A[a:b][:, :12], A[a:b, 12 + 6 * i:18 + 6 * i]
            W = As.T @ Al
            p = As[axis] - W @ np.linalg.solve(Al.T @ Al, Al[axis])                       # that row's profiled score
            np.testing.assert_allclose(B - H, (c**2 - 1) * np.outer(p, p), rtol=1e-6, atol=1e-9 * np.abs(H).max())
