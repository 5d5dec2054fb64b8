"""Whole-procedure uncertainty: the jackknife of a calibration rerun from scratch on leave-out
subsets, and the test that decides whether it or the model's std is reported (issue 22).

Pure functions (no IO), shared by ``calib.handeye`` and ``calib.intrinsics``.
"""

from __future__ import annotations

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


def variance_ratio_bound(folds: int, n_params: int, *, level: float = LEVEL) -> float:
    """The largest jackknife / model variance ratio that ``folds`` folds explain when the model's
    variance is right: under it ``(G - 1) v_jk / v_model`` is about chi-square with G - 1 degrees
    of freedom, so the bound is ``chi2.ppf(1 - (1 - level) / P, G - 1) / (G - 1)`` (Bonferroni over
    the P parameters compared)."""
    from scipy.special import gammaincinv     # chi2.ppf(q, k) = 2 gammaincinv(k / 2, q), as scipy.stats
                                               # computes it (bit-identical), without importing scipy.stats (~1-3 s)

    return float(2 * gammaincinv((folds - 1) / 2, 1 - (1 - level) / n_params) / (folds - 1))


def larger_where_beyond(C_model: np.ndarray, C_jk: np.ndarray, folds: int, *, level: float = LEVEL
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """The reported covariance from a model's ``C_model`` and a whole-procedure jackknife ``C_jk``
    (both (P, P), same coordinates): each parameter whose variance ratio ``v_jk / v_model`` exceeds
    ``variance_ratio_bound`` is scaled to the jackknife's std (the larger), the model's correlations
    kept; the others stay. Returns the covariance, the std ratios (P,), the failed mask (P,) and
    the bound on the std ratio."""
    P = len(C_model)
    bound = variance_ratio_bound(folds, P, level=level)
    F = np.diag(C_jk) / np.clip(np.diag(C_model), 1e-300, None)
    fail = F > bound
    S = np.diag(np.where(fail, np.sqrt(F), 1.0))
    return (S @ C_model @ S if fail.any() else C_model), np.sqrt(F), fail, float(np.sqrt(bound))
