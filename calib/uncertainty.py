"""Whole-procedure uncertainty: the jackknife of a calibration rerun from scratch on leave-out
subsets, and the test that decides whether it or the model's std is reported (issue 22).

Pure functions (no IO), shared by ``calib.handeye`` and ``calib.intrinsics``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

LEVEL = 0.95   # family-wise level of the test over the parameters compared


def leave_out_groups(n: int, max_folds: int) -> list[list[int]]:
    """Indices of the left-out items per fold: one item each when ``n <= max_folds``, else
    ``max_folds`` interleaved groups (item k in group ``k % max_folds``)."""
    G = min(n, max_folds)
    return [list(range(g, n, G)) for g in range(G)]


def jackknife_cov(estimates: np.ndarray) -> np.ndarray:
    """(G, P) estimates of G leave-out fits (one item or one group each) -> (P, P) jackknife
    covariance ``(G - 1) / G sum (theta_g - mean)(theta_g - mean)^T``."""
    th = np.asarray(estimates, dtype=float)
    d = th - th.mean(0)
    return (len(th) - 1) / len(th) * d.T @ d


def cluster_cov_cr2(J: np.ndarray, r: np.ndarray, edges: np.ndarray, M: np.ndarray | None = None) -> np.ndarray:
    """Cluster-robust covariance with Bell and McCaffrey's bias-reduced correction (CR2).

    A least-squares fit (linearised at its solution) whose residuals are correlated within clusters and
    independent between them. The plain sandwich ``M (sum_g J_g^T r_g r_g^T J_g) M`` is biased low
    with few clusters, because each cluster's residual is shrunk by its own leverage
    (``r_g = (I - H_gg) e_g``, ``H_gg = J_g M J_g^T``). CR2 undoes that shrinkage in expectation:
    ``r_g <- (I - H_gg)^(-1/2) r_g`` (exactly unbiased for a linear model with independent homoskedastic
    errors); the jackknife's ``(I - H_gg)^(-1)`` overcorrects.

    Args:
        J: (R, P) Jacobian of the residuals; rows past ``edges[-1]`` (a prior's) belong to no cluster but
            count in ``M``.
        r: (R,) residuals at the solution.
        edges: (G + 1,) row offsets of the G clusters (``edges[0] = 0``).
        M: (P, P) ``(J^T J)^-1`` when already computed.

    Returns:
        (P, P) covariance.
    """
    M = np.linalg.inv(J.T @ J) if M is None else M
    w, V = np.linalg.eigh((M + M.T) / 2)
    L = V * np.sqrt(np.clip(w, 0.0, None))                              # L L^T = M (robust where ill-conditioned)
    S = []
    for a, b in zip(edges[:-1], edges[1:]):
        Jg, rg = J[a:b], r[a:b]
        U, sv, _ = np.linalg.svd(Jg @ L, full_matrices=False)          # H_gg = U diag(sv^2) U^T
        lam = np.clip(sv**2, 0.0, 1.0 - 1e-9)
        S.append(Jg.T @ (rg + U @ ((1.0 / np.sqrt(1.0 - lam) - 1.0) * (U.T @ rg))))
    S = np.stack(S)                                                      # (G, P) adjusted scores
    return M @ (S.T @ S) @ M


def variance_component_lr(J_fixed: np.ndarray, J_random: np.ndarray, r: np.ndarray, u: np.ndarray, sigma: float, *,
                          J_nuisance: np.ndarray | None = None, nuisance_groups: np.ndarray | None = None
                          ) -> tuple[float, float, np.ndarray]:
    """Likelihood-ratio test that a block of random effects has zero variance (REML, linearised).

    The model about a penalised least-squares solution: residuals ``e = J_fixed b + J_random u +
    J_nuisance v + eps``, ``b`` free, ``u ~ N(0, s^2 I)`` (the effects tested), ``v`` other random effects
    with one variance per group of columns (``nuisance_groups``: e.g. each capture's pose noise, one
    variance for its rotations and one for its translations), ``eps ~ N(0, sigma^2 I)``. Residuals that
    share a random effect are correlated: without ``J_nuisance`` a per-capture error would read as
    evidence for ``u``. With ``b`` projected out (``Q``, the residual maker of ``J_fixed``; REML) the
    residual at ``u = 0`` (``v`` at 0 in the solution) is ``y = r - Q J_random u`` (``r`` the solution's
    residuals, orthogonal to ``J_fixed``), ``y ~ N(0, sigma^2 Q + Q Z D Z^T Q)`` with ``Z = [J_random,
    J_nuisance]``, ``D`` the variances. The restricted log-likelihood is maximised over every variance with
    ``s`` free and with ``s = 0`` (Woodbury: only matrices of Z's width are factored). ``s = 0`` lies on the
    boundary, so the statistic (twice the difference) is a 50:50 mixture of chi-square with 0 and 1
    degrees of freedom under ``s = 0`` (Self and Liang 1987; the other variances inside their range):
    ``variance_component_bound``.

    Args:
        J_fixed: (R, F) Jacobian of the residuals with respect to the free parameters.
        J_random: (R, K) ... with respect to the random effects tested.
        r: (R,) residuals at the solution.
        u: (K,) the tested random effects at the solution.
        sigma: the residuals' noise std where the search starts.
        J_nuisance: (R, P) ... with respect to the other random effects (zero at the solution).
        nuisance_groups: (P,) integer group of each of J_nuisance's columns (one variance each group).

    Returns:
        (the statistic; the maximising ``s``; (1 + G,) the variances that maximise it with ``s`` free:
        ``sigma^2``, ``s^2``, then one per nuisance group).
    """
    lik = _RestrictedLikelihood(J_fixed, J_random, r, u, sigma, J_nuisance, nuisance_groups)
    h0 = lik.fit_without_tested()
    h1 = lik.fit(True, [np.r_[h0.x[0], k, h0.x[1:]] for k in (-6.0, 0.0, 3.0)])
    stat = float(max(2.0 * (h0.fun - h1.fun), 0.0))
    return stat, float(np.sqrt(lik.unit[0] * np.exp(h1.x[1]))), np.r_[np.exp(h1.x[0]), lik.unit * np.exp(h1.x[1:])]


def variance_components(J_fixed: np.ndarray, r: np.ndarray, sigma: float, *, J_nuisance: np.ndarray,
                        nuisance_groups: np.ndarray) -> np.ndarray:
    """The REML variances of a least-squares fit's residuals with random effects (linearised): the model of
    ``variance_component_lr`` without the tested block, ``e = J_fixed b + J_nuisance v + eps``, ``v`` one
    variance per group of columns, ``eps ~ N(0, sigma^2 I)``.

    Args:
        J_fixed: (R, F) Jacobian of the residuals with respect to the free parameters.
        r: (R,) residuals at the solution.
        sigma: the residuals' noise std where the search starts.
        J_nuisance: (R, P) ... with respect to the random effects (zero at the solution).
        nuisance_groups: (P,) integer group of each of J_nuisance's columns.

    Returns:
        (1 + G,) ``sigma^2``, then one variance per group.
    """
    lik = _RestrictedLikelihood(J_fixed, np.zeros((len(r), 0)), r, np.zeros(0), sigma, J_nuisance, nuisance_groups)
    h0 = lik.fit_without_tested()
    return np.r_[np.exp(h0.x[0]), lik.unit[1:] * np.exp(h0.x[1:])]


class _RestrictedLikelihood:
    """The restricted (REML) likelihood of ``variance_component_lr``'s model, variances as free parameters
    (group 0: the tested effects, then one group per nuisance group)."""

    def __init__(self, J_fixed, J_random, r, u, sigma, J_nuisance, nuisance_groups):
        Qf, _ = np.linalg.qr(J_fixed)

        def proj(A):
            return A - Qf @ (Qf.T @ A)
        B_u = proj(J_random)
        y = r - B_u @ u
        if J_nuisance is None:
            J_nuisance, nuisance_groups = np.zeros((len(r), 0)), np.zeros(0, int)
        B = np.concatenate([B_u, proj(J_nuisance)], axis=1)                # (R, K + P)
        self.groups = np.r_[np.zeros(B_u.shape[1], int), np.asarray(nuisance_groups, int) + 1]   # 0: the tested
        self.G = int(self.groups.max()) + 1 if self.groups.size else 1
        self.BtB, self.Bty, self.yty = B.T @ B, B.T @ y, float(y @ y)
        self.dof = len(r) - J_fixed.shape[1]
        # each group's variance at which its effects would add sigma^2 to a row: where the search starts
        tr = [float(np.trace(self.BtB[np.ix_(self.groups == g, self.groups == g)])) for g in range(self.G)]
        self.unit = np.array([len(r) * sigma**2 / t if t > 0 else 1.0 for t in tr])   # 1.0: a group without columns
        self.ls2 = np.log(sigma**2)

    def nll(self, theta, tested: bool):
        # theta: log sigma^2, then log(variance / unit) per group (the tested one only if ``tested``)
        s2 = np.exp(theta[0])
        v = self.unit * np.exp(np.r_[theta[1:] if tested else np.r_[-np.inf, theta[1:]]])
        c = np.sqrt(v[self.groups])                                      # (K + P,) D^(1/2)
        H = np.eye(len(c)) + (c[:, None] * self.BtB * c[None, :]) / s2
        try:
            L = np.linalg.cholesky(H)
        except np.linalg.LinAlgError:       # a variance so large that H lost its conditioning: not the maximum
            return np.inf
        w = np.linalg.solve(L, c * self.Bty)
        return 0.5 * (self.dof * np.log(s2) + 2 * np.sum(np.log(np.diag(L))) + (self.yty - float(w @ w) / s2) / s2)

    def fit_without_tested(self):
        """The maximum with the tested effects' variance at zero (from two starts of the nuisance variances)."""
        return self.fit(False, [np.r_[self.ls2, np.full(self.G - 1, k)] for k in (-6.0, 0.0)])

    def fit(self, tested: bool, start):
        from scipy.optimize import minimize
        best = None
        for x0 in start:
            res = minimize(self.nll, x0, args=(tested,), method="Nelder-Mead",
                           options=dict(xatol=1e-6, fatol=1e-9, maxiter=4000, maxfev=8000))
            if best is None or res.fun < best.fun:
                best = res
        return best


def variance_component_bound(*, level: float = LEVEL) -> float:
    """``variance_component_lr``'s critical value at ``level``: ``chi2.ppf(2 level - 1, 1)``."""
    from scipy.special import chdtri      # chi2.isf(q, df) = chdtri(df, q), without importing scipy.stats

    return float(chdtri(1, 2 * (1 - level)))


def variance_ratio_bound(folds: int, n_params: int, *, level: float = LEVEL) -> float:
    """The largest jackknife / model variance ratio that ``folds`` folds explain when the model's
    variance is right: under it ``(G - 1) v_jk / v_model`` is about chi-square with G - 1 degrees
    of freedom, so the bound is ``chi2.ppf(1 - (1 - level) / P, G - 1) / (G - 1)`` (Bonferroni over
    the P parameters compared)."""
    from scipy.special import gammaincinv     # chi2.ppf(q, k) = 2 gammaincinv(k / 2, q), as scipy.stats
                                               # computes it (bit-identical), without importing scipy.stats (~1-3 s)

    return float(2 * gammaincinv((folds - 1) / 2, 1 - (1 - level) / n_params) / (folds - 1))


@dataclass(frozen=True)
class CaptureScores:
    """A least-squares fit linearised at its solution, capture by capture: what the distribution of its
    leave-out jackknife under the fit's own noise model needs (``jackknife_null``). The fit solves
    ``min |A x - y|^2`` (``A`` the weighted Jacobian, P parameters: capture-local ones profiled out), so
    ``x_hat - x = (sum_i H_i + H_prior)^-1 (sum_i s_i + s_prior)`` with capture i's score ``s_i = A_i^T e_i``;
    without capture i, ``H_i`` and ``s_i`` drop out.

    Attributes:
        H: (n, P, P) each capture's ``A_i^T A_i``.
        B: (n, P, P) the covariance of each capture's score under the model (``A_i^T Cov(e_i) A_i``; ``H``
            itself for whitened rows); scores of different captures independent.
        H_prior, B_prior: (P, P) the same for rows no leave-out removes (priors).
    """

    H: np.ndarray
    B: np.ndarray
    H_prior: np.ndarray
    B_prior: np.ndarray


def jackknife_null(scores: CaptureScores, groups: list[list[int]], J: np.ndarray, *,
                   reported: Literal["model", "cluster"] = "model", draws: int = 4000, seed: int = 0,
                   level: float = LEVEL) -> dict[str, np.ndarray]:
    """The distribution of the delete-a-group jackknife variance when the model is right, for a fit whose
    captures differ in leverage.

    ``variance_ratio_bound`` takes the jackknife as unbiased, ``(G - 1) v_jk / v_model ~ chi2(G - 1)``. With
    few captures and many unknowns it is not: leaving out a capture that determines a direction moves the
    estimate by more than its share (its score is divided by the information left, ``(H - H_g)^-1``, not
    ``H^-1``), so ``E v_jk`` exceeds the model variance (for least squares exactly the leverage factor of
    MacKinnon and White's HC3 over HC0; Efron and Stein: the jackknife variance is biased upward). Here the
    fold estimates are the linear model's, ``x_g - x = (H - H_g)^-1 (S - s_g)``, ``S = sum_i s_i + s_prior``:
    the mean exactly, the upper quantile by ``draws`` draws of the scores (``s_i ~ N(0, B_i)``; fixed
    ``seed``: the same answer every call).

    Args:
        scores: the fit's ``CaptureScores`` (n captures, P parameters).
        groups: the captures left out per fold (the folds the jackknife fitted).
        J: (Q, P) the reported coordinates' Jacobian with respect to the parameters.
        reported: the variance the jackknife is compared with: ``model`` (fixed: ``model_var``) or ``cluster``
            (the cluster-robust sandwich ``n / (n - 1) M (sum_i r_i r_i^T) M``, ``r_i = s_i - H_i M S`` each
            capture's score at the estimate: random, and biased low as the jackknife is biased high; the
            ratio of the two is what is simulated).
        draws, seed: the Monte Carlo of the quantile.
        level: family-wise over the Q coordinates (Bonferroni).

    Returns:
        ``{"model_var": (Q,) the model's variances (J M (sum B) M^T J^T, M = H^-1), "reported_mean": (Q,)
        E v_reported / model_var (1 for ``model``), "mean_ratio": (Q,) E v_jk / E v_reported, "excess": (Q,)
        E v_jk / model_var (the jackknife's expected excess over the true variance), "bound_ratio": (Q,) the
        (1 - (1 - level) / Q) quantile of v_jk / v_reported}``.
    """
    flat = [i for g in groups for i in g]
    if len(flat) != len(set(flat)):
        raise ValueError("jackknife_null: the groups must be disjoint (each capture left out by one fold at most)")
    H, B = np.asarray(scores.H, float), np.asarray(scores.B, float)
    Htot = H.sum(0) + scores.H_prior
    Btot = B.sum(0) + scores.B_prior
    M = np.linalg.pinv(Htot)
    quad = lambda X, Bm, Y: np.einsum("qp,pr,qr->q", X, Bm, Y)           # noqa: E731  diag(X Bm Y^T)
    model_var = quad(J @ M, Btot, J @ M)
    G = len(groups)
    Hg = np.stack([H[g].sum(0) for g in groups])                          # (G, P, P)
    Bg = np.stack([B[g].sum(0) for g in groups])
    K = np.stack([J @ np.linalg.pinv(Htot - h) for h in Hg])              # (G, Q, P) fold g: x_g = M_g (S - s_g)
    # E v_jk = (G - 1) / G [sum_g E t_g^2 - (1 / G) E (sum_g t_g)^2], t_g = K_g (S - s_g), groups disjoint:
    # E (S - s_g)(S - s_h)^T = Btot - B_g - B_h (+ B_g when g = h)
    Ks = K.sum(0)
    own = sum(quad(K[g], Btot - Bg[g], K[g]) for g in range(G))
    cross = (quad(Ks, Btot, Ks) - 2 * sum(quad(K[g], Bg[g], Ks) for g in range(G))
             + sum(quad(K[g], Bg[g], K[g]) for g in range(G)))
    mean = (G - 1) / G * (own - cross / G)
    # the quantile: draws of every capture's score (a factor of each B_i), the fold estimates, their jackknife
    rng = np.random.default_rng(seed)

    def factor(Bm):
        w, V = np.linalg.eigh((Bm + Bm.T) / 2)
        return V * np.sqrt(np.clip(w, 0.0, None))
    n, P = H.shape[0], H.shape[1]
    s = np.einsum("ipk,dik->dip", np.stack([factor(b) for b in B]), rng.standard_normal((draws, n, P)))
    S = s.sum(1) + rng.standard_normal((draws, P)) @ factor(scores.B_prior).T      # (draws, P)
    t_sum = np.zeros((draws, len(J)))
    t_sq = np.zeros((draws, len(J)))
    for g, idx in enumerate(groups):
        t = (S - s[:, idx].sum(1)) @ K[g].T                                # (draws, Q)
        t_sum += t
        t_sq += t**2
    v = (G - 1) / G * (t_sq - t_sum**2 / G)                                # (draws, Q) the jackknife variances
    mv = np.clip(model_var, 1e-300, None)
    if reported == "cluster":
        JM = J @ M
        HM = H @ M                                                         # (n, P, P)
        # E r_i r_i^T = B_i - B_i M H_i - H_i M B_i + H_i M Btot M H_i
        Er = B - B @ np.swapaxes(HM, 1, 2) - HM @ B + HM @ Btot @ np.swapaxes(HM, 1, 2)
        rep_mean = n / (n - 1) * sum(quad(JM, e, JM) for e in Er)
        r = s - np.einsum("ipq,dq->dip", H, S @ M.T)                     # (draws, n, P) scores at the estimate
        v_rep = n / (n - 1) * np.sum((r @ JM.T) ** 2, axis=1)             # (draws, Q)
    else:
        rep_mean, v_rep = mv, mv
    q = 1 - (1 - level) / len(J)
    return {"model_var": model_var, "reported_mean": rep_mean / mv, "mean_ratio": mean / rep_mean,
            "excess": mean / mv, "bound_ratio": np.quantile(v / v_rep, q, axis=0)}


def larger_where_beyond(C_model: np.ndarray, C_jk: np.ndarray, folds: int, *, level: float = LEVEL,
                        null: dict[str, np.ndarray] | None = None
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The reported covariance from a model's ``C_model`` and a whole-procedure jackknife ``C_jk``
    (both (P, P), same coordinates): each parameter whose variance ratio ``v_jk / v_model`` exceeds
    the bound is scaled up (the model's correlations kept); the others stay.

    Without ``null`` the bound is ``variance_ratio_bound`` (the jackknife taken as unbiased) and a failed
    parameter gets the jackknife's std. With ``null`` (``jackknife_null``: the jackknife's distribution
    under the model, the captures' leverage in it) the bound is its ``bound_ratio`` and a failed parameter
    gets the jackknife's variance over its expected excess over the true variance (``excess``): the jackknife
    without its known upward bias (whether ``C_model`` is the model's variance or a sandwich biased low).
    Returns the covariance, the std ratios ``sqrt(v_jk / v_model)`` (P,), the failed mask (P,) and the bound
    on the std ratio (P,)."""
    P = len(C_model)
    if null is None:
        bound = np.full(P, variance_ratio_bound(folds, P, level=level))
        excess = np.ones(P)
    else:
        bound, excess = np.asarray(null["bound_ratio"], float), np.asarray(null["excess"], float)
    F = np.diag(C_jk) / np.clip(np.diag(C_model), 1e-300, None)
    fail = F > bound
    # the failed parameter's variance v_jk / excess, never below the reported one
    S = np.diag(np.where(fail, np.sqrt(np.maximum(F / excess, 1.0)), 1.0))
    return (S @ C_model @ S if fail.any() else C_model), np.sqrt(F), fail, np.sqrt(bound)
