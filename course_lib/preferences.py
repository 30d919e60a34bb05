"""Preference models: Bradley-Terry, Davidson, Plackett-Luce, Thurstone (lecture M2, section 3).

Each model turns real-valued item scores (rewards, "log-strengths") ``r[i]``
into outcome probabilities of a comparison. All functions work on whole
arrays of comparisons at once and are numerically stable: they go through
log-sigmoid, log-sum-exp and ``scipy.special.log_ndtr``, so score differences
of ``1e3`` give exact 0/1 probabilities and finite log-probabilities (no
overflow, no NaN).

Data layout (used by the log-likelihoods, the fits and the annotators):

==================  ==============  ===============================================
name                shape           meaning
==================  ==============  ===============================================
``scores``          ``(n_items,)``  item scores ``r[i]`` (Plackett-Luce: log-scores)
``pairs``           ``(n, 2)`` int  comparison ``k`` shows items ``pairs[k, 0]``
                                    ("first") and ``pairs[k, 1]`` ("second")
``y``               ``(n,)``        label: ``1`` first preferred, ``0`` second
                                    preferred, ``0.5`` a tie (Davidson); the
                                    binary models read ``0.5`` as a soft label
``rankings``        ``(n, K)`` int  each row a ranking of ``K`` distinct items,
                                    best first
==================  ==============  ===============================================

Lecture equations (M2 notebook, section 3), with ``d = beta (r_i - r_j)``:

* (M2-3.1) Bradley-Terry  ``P(i > j) = e^{beta r_i} / (e^{beta r_i} + e^{beta r_j}) = sigmoid(d)``
* (M2-3.2) BT log-likelihood ``sum_k y_k log sigmoid(d_k) + (1 - y_k) log sigmoid(-d_k)``
* (M2-3.3) Davidson ties  ``P(i > j) = e^{d/2} / Z``, ``P(i ~ j) = nu / Z``,
  ``Z = e^{d/2} + e^{-d/2} + nu``, i.e. ``P(i > j) = e^{r_i} / (e^{r_i} + e^{r_j}
  + nu e^{(r_i + r_j)/2})`` at ``beta = 1``; ``nu = 0`` is Bradley-Terry
* (M2-3.4) Plackett-Luce ``log P(pi) = sum_m [theta_{pi_m} - logsumexp_{l >= m} theta_{pi_l}]``
* (M2-3.5) Gumbel-max sampling of a PL ranking: sort ``theta_i + G_i``, ``G_i ~ Gumbel(0, 1)``
* (M2-3.6) Thurstone case V ``P(i > j) = Phi((r_i - r_j) / (sqrt(2) sigma))``
* (M2-3.7) maximum-likelihood fit; scores are identifiable only up to a shift,
  fixed here by ``mean(scores) = 0``
* (M2-3.8) synthetic annotator: a label drawn from one of the models, then
  flipped with probability ``flip`` (label noise)

Notes:
    The deck writes the Davidson tie term as ``2 nu sqrt(s_i s_j)``; we follow
    Davidson (1970) and write ``nu sqrt(s_i s_j)``, so the deck's ``nu`` is half
    of ours. ``beta`` (rationality, inverse annotator temperature) multiplies
    the score difference; in the fits it is fixed (it only sets the scale of
    the fitted scores), as is Thurstone's ``sigma``.

References:
    Bradley, R. A. and Terry, M. E. (1952). Rank analysis of incomplete block
    designs: I. The method of paired comparisons. *Biometrika* 39.
    Davidson, R. R. (1970). On extending the Bradley-Terry model to accommodate
    ties in paired comparison experiments. *JASA* 65.
    Luce, R. D. (1959). *Individual Choice Behavior*; Plackett, R. L. (1975).
    The analysis of permutations. *Applied Statistics* 24.
    Thurstone, L. L. (1927). A law of comparative judgment. *Psychological Review* 34.
    Hunter, D. R. (2004). MM algorithms for generalized Bradley-Terry models.
    *Annals of Statistics* 32.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.optimize
from scipy.special import log_ndtr

from course_lib import arrays

__all__ = [
    "PreferenceFit",
    "bt_log_likelihood",
    "bt_log_probability",
    "bt_probability",
    "davidson_log_likelihood",
    "davidson_log_probabilities",
    "davidson_probabilities",
    "fit_bradley_terry",
    "fit_davidson",
    "fit_plackett_luce",
    "fit_thurstone",
    "plackett_luce_log_likelihood",
    "random_pairs",
    "random_subsets",
    "sample_preferences",
    "sample_rankings",
    "thurstone_log_likelihood",
    "thurstone_log_probability",
    "thurstone_probability",
]

_SQRT2 = np.sqrt(2.0)


# --------------------------------------------------------------------------- #
# Validation                                                                  #
# --------------------------------------------------------------------------- #
def _positive(value: float, name: str) -> float:
    value = float(value)
    if not value > 0 or not np.isfinite(value):
        raise ValueError(f"{name} must be a positive finite number; got {value}")
    return value


def _check_nu(nu: float) -> float:
    nu = float(nu)
    if not nu >= 0 or not np.isfinite(nu):
        raise ValueError(f"the Davidson tie parameter nu must be finite and >= 0; got {nu}")
    return nu


def _check_scores(scores, name: str = "scores") -> np.ndarray:
    scores = np.asarray(scores, dtype=np.float64)
    if scores.ndim != 1:
        raise ValueError(f"{name} must have shape (n_items,); got {scores.shape}")
    if not np.isfinite(scores).all():
        raise ValueError(f"{name} must be finite")
    return scores


def _check_pairs(pairs, n_items: int) -> np.ndarray:
    pairs = np.asarray(pairs)
    if pairs.ndim != 2 or pairs.shape[1] != 2:
        raise ValueError(f"pairs must have shape (n, 2); got {pairs.shape}")
    if not np.issubdtype(pairs.dtype, np.integer):
        raise ValueError(f"pairs must be an integer array of item indices; got dtype {pairs.dtype}")
    if pairs.size and (pairs.min() < 0 or pairs.max() >= n_items):
        raise ValueError(
            f"pairs must index items in [0, {n_items}); got values in [{pairs.min()}, "
            f"{pairs.max()}]"
        )
    return pairs.astype(np.int64)


def _check_labels(y, n: int, *, ties: bool) -> np.ndarray:
    y = np.asarray(y, dtype=np.float64)
    if y.shape != (n,):
        raise ValueError(f"y must have shape (n,) = ({n},), one label per pair; got {y.shape}")
    if ties:
        if not np.isin(y, (0.0, 0.5, 1.0)).all():
            raise ValueError("y must hold 1 (first preferred), 0.5 (tie) or 0 (second preferred)")
    elif y.size and (y.min() < 0 or y.max() > 1):
        raise ValueError(f"y must lie in [0, 1]; got values in [{y.min()}, {y.max()}]")
    return y


def _check_rankings(rankings, n_items: int) -> np.ndarray:
    rankings = np.asarray(rankings)
    if rankings.ndim != 2 or rankings.shape[1] < 2:
        raise ValueError(f"rankings must have shape (n, K) with K >= 2; got {rankings.shape}")
    if not np.issubdtype(rankings.dtype, np.integer):
        raise ValueError(f"rankings must be an integer array; got dtype {rankings.dtype}")
    if rankings.min() < 0 or rankings.max() >= n_items:
        raise ValueError(
            f"rankings must index items in [0, {n_items}); got values in "
            f"[{rankings.min()}, {rankings.max()}]"
        )
    srt = np.sort(rankings, axis=1)
    if (srt[:, 1:] == srt[:, :-1]).any():
        row = int(np.flatnonzero((srt[:, 1:] == srt[:, :-1]).any(axis=1))[0])
        raise ValueError(f"ranking {row} lists an item twice: {rankings[row].tolist()}")
    return rankings.astype(np.int64)


def _log(x: float) -> float:
    return -np.inf if x == 0 else float(np.log(x))


# --------------------------------------------------------------------------- #
# Outcome probabilities (elementwise, broadcasting)                           #
# --------------------------------------------------------------------------- #
def bt_log_probability(r_i, r_j, beta: float = 1.0) -> np.ndarray:
    """``log P(i > j) = log sigmoid(beta (r_i - r_j))`` under Bradley-Terry (eq. M2-3.1), stable.

    Args:
        r_i, r_j: scores of the first and second item; any broadcastable shapes.
        beta: rationality (inverse annotator temperature), ``> 0``.

    Returns:
        The log-probability that the first item is preferred, broadcast shape.
    """
    beta = _positive(beta, "beta")
    d = beta * (np.asarray(r_i, dtype=np.float64) - np.asarray(r_j, dtype=np.float64))
    return -np.logaddexp(0.0, -d)  # log sigmoid(d), finite for |d| = 1e3


def bt_probability(r_i, r_j, beta: float = 1.0) -> np.ndarray:
    """Bradley-Terry ``P(i > j) = sigmoid(beta (r_i - r_j))`` (eq. M2-3.1).

    Equal to ``s_i / (s_i + s_j)`` with strengths ``s = exp(beta r)``; depends on
    the scores only through their difference (adding a constant changes
    nothing) and ``P(i > j) + P(j > i) = 1``.

    Args:
        r_i, r_j: scores of the first and second item; broadcastable arrays.
        beta: rationality (inverse temperature); ``beta -> 0`` gives 1/2 everywhere.

    Returns:
        ``P(i > j)`` in ``[0, 1]``, broadcast shape.
    """
    return np.exp(bt_log_probability(r_i, r_j, beta))


def davidson_log_probabilities(r_i, r_j, nu: float, beta: float = 1.0) -> np.ndarray:
    """Log-probabilities of (first preferred, tie, second preferred) under Davidson (eq. M2-3.3).

    With ``d = beta (r_i - r_j)`` and ``Z = e^{d/2} + e^{-d/2} + nu``:
    ``P(i > j) = e^{d/2} / Z``, ``P(i ~ j) = nu / Z``, ``P(j > i) = e^{-d/2} / Z``
    (the lecture's form divided through by ``e^{beta (r_i + r_j)/2}``).

    Args:
        r_i, r_j: scores, broadcastable arrays of shape ``B``.
        nu: tie parameter ``>= 0``; ``nu = 0`` gives Bradley-Terry and no ties.
        beta: rationality (inverse temperature).

    Returns:
        Array of shape ``B + (3,)``; the last axis is (first, tie, second).
        The tie entry is ``-inf`` when ``nu = 0``.
    """
    nu, beta = _check_nu(nu), _positive(beta, "beta")
    half = 0.5 * beta * (np.asarray(r_i, dtype=np.float64) - np.asarray(r_j, dtype=np.float64))
    log_nu = np.full_like(half, _log(nu))
    log_z = np.logaddexp(np.logaddexp(half, -half), log_nu)
    return np.stack([half - log_z, log_nu - log_z, -half - log_z], axis=-1)


def davidson_probabilities(r_i, r_j, nu: float, beta: float = 1.0) -> np.ndarray:
    """Davidson's tie-aware Bradley-Terry: (P(i > j), P(i ~ j), P(j > i)) (eq. M2-3.3).

    ``P(i > j) = e^{r_i} / (e^{r_i} + e^{r_j} + nu e^{(r_i + r_j)/2})`` (at
    ``beta = 1``); the three outcomes sum to one; ``nu = 0`` is Bradley-Terry.
    The tie probability is largest for equal scores, ``nu / (2 + nu)``.

    Returns:
        Array of shape ``B + (3,)`` (see :func:`davidson_log_probabilities`).
    """
    return np.exp(davidson_log_probabilities(r_i, r_j, nu, beta))


def thurstone_log_probability(r_i, r_j, sigma: float = 1.0) -> np.ndarray:
    """``log P(i > j) = log Phi((r_i - r_j) / (sqrt(2) sigma))`` (eq. M2-3.6), via ``log_ndtr``."""
    sigma = _positive(sigma, "sigma")
    z = (np.asarray(r_i, dtype=np.float64) - np.asarray(r_j, dtype=np.float64)) / (_SQRT2 * sigma)
    return log_ndtr(z)


def thurstone_probability(r_i, r_j, sigma: float = 1.0) -> np.ndarray:
    """Thurstone case V: ``P(i > j) = Phi((r_i - r_j) / (sqrt(2) sigma))`` (eq. M2-3.6).

    The annotator perceives ``u_i = r_i + sigma eps_i`` with independent
    standard normal ``eps`` and prefers the larger; the difference of two
    such noises has standard deviation ``sqrt(2) sigma``.

    Args:
        r_i, r_j: scores, broadcastable arrays.
        sigma: perception noise per item, ``> 0``.

    Returns:
        ``P(i > j)``, broadcast shape; increasing in ``r_i - r_j``.
    """
    return np.exp(thurstone_log_probability(r_i, r_j, sigma))


def _suffix_logsumexp(x: np.ndarray) -> np.ndarray:
    """``out[..., m] = logsumexp(x[..., m:])`` along the last axis, stable."""
    return np.flip(np.logaddexp.accumulate(np.flip(x, axis=-1), axis=-1), axis=-1)


def plackett_luce_log_likelihood(log_scores, rankings, beta: float = 1.0) -> np.ndarray:
    """Log-probability of each ranking under Plackett-Luce (eq. M2-3.4).

    ``log P(pi) = sum_{m=1}^{K} [beta theta_{pi_m} - logsumexp_{l >= m} beta theta_{pi_l}]``:
    the best item is chosen from all ``K`` shown items with probability
    proportional to ``exp(beta theta)``, the next from those left, and so on
    (the last factor is 1). ``K = 2`` is Bradley-Terry; adding a constant to
    all log-scores changes nothing.

    Args:
        log_scores: ``theta`` of shape ``(n_items,)``.
        rankings: ``(n, K)`` int, each row ``K`` distinct items, best first.
        beta: rationality (inverse temperature).

    Returns:
        ``(n,)`` log-likelihoods, one per ranking.
    """
    theta = _check_scores(log_scores, "log_scores")
    rankings = _check_rankings(rankings, theta.size)
    beta = _positive(beta, "beta")
    x = beta * theta[rankings]  # (n, K), in ranked order
    return (x - _suffix_logsumexp(x)).sum(axis=1)


# --------------------------------------------------------------------------- #
# Log-likelihoods of a data set and their gradients                           #
# --------------------------------------------------------------------------- #
def _bt_value_grad(scores, pairs, y, beta):
    d = beta * (scores[pairs[:, 0]] - scores[pairs[:, 1]])
    ll = -(y * np.logaddexp(0.0, -d) + (1.0 - y) * np.logaddexp(0.0, d)).sum()
    g_d = beta * (y - np.exp(-np.logaddexp(0.0, -d)))  # d ll / d d * beta
    n = scores.size
    grad = np.bincount(pairs[:, 0], g_d, n) - np.bincount(pairs[:, 1], g_d, n)
    return ll, grad


def bt_log_likelihood(scores, pairs, y, beta: float = 1.0) -> float:
    """Sum over comparisons of the Bradley-Terry log-likelihood (eq. M2-3.2).

    ``sum_k y_k log P(first > second) + (1 - y_k) log P(second > first)``; a
    tie label ``y = 0.5`` counts as half a win for each side.

    Args:
        scores: ``(n_items,)``. pairs: ``(n, 2)`` int. y: ``(n,)`` in ``[0, 1]``.
        beta: rationality.

    Returns:
        The total log-likelihood (a float, ``<= 0``).
    """
    scores = _check_scores(scores)
    pairs = _check_pairs(pairs, scores.size)
    y = _check_labels(y, pairs.shape[0], ties=False)
    return float(_bt_value_grad(scores, pairs, y, _positive(beta, "beta"))[0])


def _davidson_value_grad(scores, nu, pairs, y, beta):
    half = 0.5 * beta * (scores[pairs[:, 0]] - scores[pairs[:, 1]])
    log_z = np.logaddexp(np.logaddexp(half, -half), _log(nu))
    sign = 2.0 * y - 1.0  # +1 first wins, 0 tie, -1 second wins
    tie = y == 0.5
    with np.errstate(divide="ignore"):
        ll = (sign * half).sum() + tie.sum() * _log(nu) - log_z.sum()
    p_w, p_l = np.exp(half - log_z), np.exp(-half - log_z)
    g_half = 0.5 * beta * (sign - (p_w - p_l))
    n = scores.size
    grad_r = np.bincount(pairs[:, 0], g_half, n) - np.bincount(pairs[:, 1], g_half, n)
    inv_z = np.exp(-log_z)
    grad_nu = (tie.sum() / nu if tie.any() else 0.0) - inv_z.sum()
    return ll, grad_r, grad_nu


def davidson_log_likelihood(scores, nu: float, pairs, y, beta: float = 1.0) -> float:
    """Total Davidson log-likelihood of labelled comparisons (eq. M2-3.3).

    Args:
        scores: ``(n_items,)``. nu: tie parameter ``>= 0``.
        pairs: ``(n, 2)`` int. y: ``(n,)`` with 1 (first), 0.5 (tie), 0 (second).

    Returns:
        ``sum_k log P(outcome_k)`` (``-inf`` if there are ties and ``nu = 0``).
    """
    scores = _check_scores(scores)
    pairs = _check_pairs(pairs, scores.size)
    y = _check_labels(y, pairs.shape[0], ties=True)
    return float(_davidson_value_grad(scores, _check_nu(nu), pairs, y, _positive(beta, "beta"))[0])


def _thurstone_value_grad(scores, pairs, y, sigma):
    c = 1.0 / (_SQRT2 * sigma)
    z = c * (scores[pairs[:, 0]] - scores[pairs[:, 1]])
    lp, lq = log_ndtr(z), log_ndtr(-z)
    ll = (y * lp + (1.0 - y) * lq).sum()
    log_pdf = -0.5 * z**2 - 0.5 * np.log(2 * np.pi)
    g_z = y * np.exp(log_pdf - lp) - (1.0 - y) * np.exp(log_pdf - lq)  # inverse Mills ratios
    n = scores.size
    g = c * g_z
    grad = np.bincount(pairs[:, 0], g, n) - np.bincount(pairs[:, 1], g, n)
    return ll, grad


def thurstone_log_likelihood(scores, pairs, y, sigma: float = 1.0) -> float:
    """Thurstone log-likelihood ``sum_k y_k log Phi(z_k) + (1 - y_k) log Phi(-z_k)`` (M2-3.6)."""
    scores = _check_scores(scores)
    pairs = _check_pairs(pairs, scores.size)
    y = _check_labels(y, pairs.shape[0], ties=False)
    return float(_thurstone_value_grad(scores, pairs, y, _positive(sigma, "sigma"))[0])


def _pl_value_grad(theta, rankings, beta):
    x = beta * theta[rankings]  # (n, K)
    lse = _suffix_logsumexp(x)  # (n, K): normaliser of stage m
    ll = (x - lse).sum()
    K = rankings.shape[1]
    # item at position m is a candidate in stages l <= m, with choice prob exp(x_m - lse_l)
    prob = np.exp(x[:, None, :] - lse[:, :, None])  # (n, l, m)
    prob *= np.triu(np.ones((K, K)))[None]  # keep l <= m
    g = beta * (1.0 - prob.sum(axis=1))  # (n, K)
    grad = np.bincount(rankings.ravel(), g.ravel(), theta.size)
    return ll, grad


# --------------------------------------------------------------------------- #
# Maximum-likelihood fits                                                     #
# --------------------------------------------------------------------------- #
@dataclass(frozen=True)
class PreferenceFit:
    """Result of a maximum-likelihood fit (eq. M2-3.7).

    Attributes:
        scores: fitted scores ``(n_items,)`` with mean zero (the shift is not
            identifiable from comparisons).
        log_likelihood: data log-likelihood at ``scores`` (without the L2 term).
        nu: fitted Davidson tie parameter (``None`` for the other models).
        converged: the optimiser's success flag.
        n_iter: optimiser iterations.
    """

    scores: np.ndarray
    log_likelihood: float
    nu: float | None
    converged: bool
    n_iter: int

    def __post_init__(self):
        arrays.freeze(self, scores=np.array(self.scores, dtype=np.float64))


def _minimise(value_grad, x0, l2, n_scores, bounds=None, tol=1e-10, max_iter=2000):
    """L-BFGS(-B) on ``-ll + l2/2 ||scores||^2`` with the analytic gradient."""

    def objective(x):
        f, g = value_grad(x)
        s = x[:n_scores]
        g = np.asarray(g, dtype=np.float64).copy()
        g[:n_scores] -= l2 * s
        return -f + 0.5 * l2 * float(s @ s), -g

    res = scipy.optimize.minimize(
        objective,
        x0,
        jac=True,
        method="L-BFGS-B",
        bounds=bounds,
        options=dict(maxiter=max_iter, gtol=tol, ftol=1e-15, maxcor=20),
    )
    return res


def _check_fit_args(n_items, l2):
    n_items = int(n_items)
    if n_items < 2:
        raise ValueError(f"n_items must be >= 2; got {n_items}")
    l2 = float(l2)
    if l2 < 0:
        raise ValueError(f"l2 must be >= 0; got {l2}")
    return n_items, l2


def fit_bradley_terry(
    pairs, y, n_items: int, *, beta: float = 1.0, l2: float = 0.0
) -> PreferenceFit:
    """Maximum-likelihood Bradley-Terry scores from labelled pairs (eqs. M2-3.2, M2-3.7).

    Maximises :func:`bt_log_likelihood` minus ``l2/2 ||r||^2`` with L-BFGS and
    the analytic gradient ``d ll / d r_i = beta sum_k (y_k - P_k) (+1 first / -1 second)``.
    The likelihood is unchanged by a common shift of the scores; we start at
    zero (every gradient sums to zero, so the iterates keep mean zero) and
    return mean-zero scores. Without ``l2`` the MLE exists only if the
    comparison graph is strongly connected (Hunter 2004): for separable data,
    e.g. an item that never lost, use a small ``l2``.

    Args:
        pairs: ``(n, 2)`` int. y: ``(n,)`` in ``[0, 1]`` (0.5 = tie as a soft label).
        n_items: number of items. beta: fixed rationality. l2: ridge weight ``>= 0``.

    Returns:
        A :class:`PreferenceFit` (``nu=None``).
    """
    n_items, l2 = _check_fit_args(n_items, l2)
    pairs = _check_pairs(pairs, n_items)
    y = _check_labels(y, pairs.shape[0], ties=False)
    beta = _positive(beta, "beta")
    res = _minimise(lambda r: _bt_value_grad(r, pairs, y, beta), np.zeros(n_items), l2, n_items)
    r = res.x - res.x.mean()
    return PreferenceFit(
        r, float(_bt_value_grad(r, pairs, y, beta)[0]), None, bool(res.success), int(res.nit)
    )


def fit_thurstone(pairs, y, n_items: int, *, sigma: float = 1.0, l2: float = 0.0) -> PreferenceFit:
    """Maximum-likelihood Thurstone case V scores (M2-3.6, M2-3.7); mean-zero, ``sigma`` fixed."""
    n_items, l2 = _check_fit_args(n_items, l2)
    pairs = _check_pairs(pairs, n_items)
    y = _check_labels(y, pairs.shape[0], ties=False)
    sigma = _positive(sigma, "sigma")
    res = _minimise(
        lambda r: _thurstone_value_grad(r, pairs, y, sigma), np.zeros(n_items), l2, n_items
    )
    r = res.x - res.x.mean()
    return PreferenceFit(
        r,
        float(_thurstone_value_grad(r, pairs, y, sigma)[0]),
        None,
        bool(res.success),
        int(res.nit),
    )


def fit_davidson(
    pairs, y, n_items: int, *, beta: float = 1.0, l2: float = 0.0, nu: float | None = None
) -> PreferenceFit:
    """Maximum-likelihood Davidson scores and tie parameter (eqs. M2-3.3, M2-3.7).

    Jointly maximises over the scores and ``nu >= 0`` (L-BFGS-B, ``nu`` bounded
    below by ``1e-12``), or over the scores alone if ``nu`` is given. The
    starting ``nu`` solves ``nu / (2 + nu) = `` the fraction of ties.

    Args:
        pairs: ``(n, 2)`` int. y: ``(n,)`` with 1, 0.5 (tie) or 0.
        n_items: number of items. beta: rationality. l2: ridge on the scores.
        nu: fix the tie parameter instead of fitting it.

    Returns:
        A :class:`PreferenceFit` with mean-zero scores and the fitted ``nu``.
    """
    n_items, l2 = _check_fit_args(n_items, l2)
    pairs = _check_pairs(pairs, n_items)
    y = _check_labels(y, pairs.shape[0], ties=True)
    beta = _positive(beta, "beta")
    if nu is not None:
        nu = _check_nu(nu)
        res = _minimise(
            lambda r: _davidson_value_grad(r, nu, pairs, y, beta)[:2],
            np.zeros(n_items),
            l2,
            n_items,
        )
        r, nu_hat = res.x, nu
    else:
        tie_frac = float(np.mean(y == 0.5)) if y.size else 0.0
        nu0 = max(2 * tie_frac / max(1 - tie_frac, 1e-3), 1e-3)

        def value_grad(x):
            f, g_r, g_nu = _davidson_value_grad(x[:-1], x[-1], pairs, y, beta)
            return f, np.append(g_r, g_nu)

        bounds = [(None, None)] * n_items + [(1e-12, None)]
        res = _minimise(value_grad, np.append(np.zeros(n_items), nu0), l2, n_items, bounds)
        r, nu_hat = res.x[:-1], float(res.x[-1])
    r = r - r.mean()
    ll = float(_davidson_value_grad(r, nu_hat, pairs, y, beta)[0])
    return PreferenceFit(r, ll, nu_hat, bool(res.success), int(res.nit))


def fit_plackett_luce(
    rankings, n_items: int, *, beta: float = 1.0, l2: float = 0.0
) -> PreferenceFit:
    """Maximum-likelihood Plackett-Luce log-scores from rankings (eqs. M2-3.4, M2-3.7).

    The gradient of (M2-3.4) for the item at position ``m`` of a ranking is
    ``beta (1 - sum_{l <= m} P(stage l picks it))``; it is accumulated over
    rankings with ``np.bincount``. Mean-zero log-scores are returned.

    Args:
        rankings: ``(n, K)`` int, best first. n_items: number of items.
        beta: rationality. l2: ridge weight.

    Returns:
        A :class:`PreferenceFit` (``nu=None``).
    """
    n_items, l2 = _check_fit_args(n_items, l2)
    rankings = _check_rankings(rankings, n_items)
    beta = _positive(beta, "beta")
    res = _minimise(lambda t: _pl_value_grad(t, rankings, beta), np.zeros(n_items), l2, n_items)
    t = res.x - res.x.mean()
    return PreferenceFit(
        t, float(_pl_value_grad(t, rankings, beta)[0]), None, bool(res.success), int(res.nit)
    )


# --------------------------------------------------------------------------- #
# Synthetic annotators                                                        #
# --------------------------------------------------------------------------- #
def _check_rng(rng) -> np.random.Generator:
    if not isinstance(rng, np.random.Generator):
        raise TypeError("rng must be a numpy.random.Generator, e.g. np.random.default_rng(0)")
    return rng


def random_pairs(n_items: int, n_pairs: int, rng: np.random.Generator) -> np.ndarray:
    """``(n_pairs, 2)`` int array of uniformly random pairs of two *different* items."""
    rng = _check_rng(rng)
    if n_items < 2:
        raise ValueError(f"n_items must be >= 2; got {n_items}")
    first = rng.integers(n_items, size=n_pairs)
    second = (first + rng.integers(1, n_items, size=n_pairs)) % n_items
    return np.stack([first, second], axis=1)


def random_subsets(n_items: int, n_sets: int, K: int, rng: np.random.Generator) -> np.ndarray:
    """``(n_sets, K)`` int array, each row ``K`` distinct items drawn uniformly."""
    rng = _check_rng(rng)
    if not 2 <= K <= n_items:
        raise ValueError(f"K must lie in [2, n_items={n_items}]; got {K}")
    return np.argsort(rng.random((n_sets, n_items)), axis=1)[:, :K]


def sample_preferences(
    scores,
    pairs,
    rng: np.random.Generator,
    *,
    model: str = "bradley_terry",
    beta: float = 1.0,
    nu: float = 0.0,
    sigma: float = 1.0,
    flip: float = 0.0,
) -> np.ndarray:
    """A synthetic annotator: labels for ``pairs`` given the true ``scores`` (eq. M2-3.8).

    ``model`` is ``"bradley_terry"`` (eq. M2-3.1 with rationality ``beta``),
    ``"davidson"`` (eq. M2-3.3, tie parameter ``nu``, labels 1 / 0.5 / 0) or
    ``"thurstone"`` (perceived utilities ``r + sigma eps``, eq. M2-3.6). After
    that, each label is replaced by ``1 - y`` with probability ``flip``
    (label noise: a careless click; ties stay ties).

    Args:
        scores: true scores ``(n_items,)``. pairs: ``(n, 2)`` int.
        rng: a ``numpy.random.Generator`` (same state, same labels).

    Returns:
        ``y`` of shape ``(n,)``, float64.
    """
    rng = _check_rng(rng)
    scores = _check_scores(scores)
    pairs = _check_pairs(pairs, scores.size)
    flip = float(flip)
    if not 0.0 <= flip <= 1.0:
        raise ValueError(f"flip is a probability and must lie in [0, 1]; got {flip}")
    r_i, r_j = scores[pairs[:, 0]], scores[pairs[:, 1]]
    n = pairs.shape[0]
    if model == "bradley_terry":
        y = (rng.random(n) < bt_probability(r_i, r_j, beta)).astype(np.float64)
    elif model == "davidson":
        p = davidson_probabilities(r_i, r_j, nu, beta)  # (n, 3)
        u = rng.random(n)[:, None]
        outcome = np.minimum((np.cumsum(p, axis=1) <= u).sum(axis=1), 2)
        y = np.array([1.0, 0.5, 0.0])[outcome]
    elif model == "thurstone":
        sigma = _positive(sigma, "sigma")
        u = scores[pairs] + sigma * rng.standard_normal((n, 2))
        y = (u[:, 0] > u[:, 1]).astype(np.float64)
    else:
        raise ValueError(f"model must be 'bradley_terry', 'davidson' or 'thurstone'; got {model!r}")
    flipped = rng.random(n) < flip
    return np.where(flipped, 1.0 - y, y)


def sample_rankings(
    log_scores, items, rng: np.random.Generator, *, beta: float = 1.0
) -> np.ndarray:
    """Plackett-Luce rankings of the shown ``items`` by the Gumbel-max trick (eq. M2-3.5).

    Sorting ``beta theta_i + G_i`` with independent standard Gumbel ``G_i`` in
    decreasing order gives an exact sample of (M2-3.4): the first item is the
    arg-max, distributed as the softmax; by memorylessness of the Gumbel
    maximum, the rest is a PL ranking of the remaining items.

    Args:
        log_scores: ``theta`` ``(n_items,)``.
        items: ``(n, K)`` int, the items shown in each query (e.g. from
            :func:`random_subsets`).
        rng: a ``numpy.random.Generator``.
        beta: rationality.

    Returns:
        ``(n, K)`` int rankings, best first.
    """
    rng = _check_rng(rng)
    theta = _check_scores(log_scores, "log_scores")
    items = _check_rankings(items, theta.size)
    beta = _positive(beta, "beta")
    keys = beta * theta[items] + rng.gumbel(size=items.shape)
    order = np.argsort(-keys, axis=1, kind="stable")
    return np.take_along_axis(items, order, axis=1)
