"""Evaluating judges and reward models: calibration, ranking and behavioural metrics (M4, §4).

A reward model trained on preferences predicts, for a held-out pair ``(a, b)``,
the probability ``p = sigmoid(r(a) - r(b))`` that ``a`` is preferred; the label
``y`` is 1 if the human preferred ``a``. This module scores such predictions:

* **Brier score** (M4b-4.2) ``mean((p - y)^2)``;
* **expected calibration error** (M4b-4.3) with a stated binning: ``B`` equal-width
  bins on ``[0, 1]`` with edges ``np.linspace(0, 1, B + 1)``, **right-closed**
  (bin ``b`` holds ``edges[b] < p <= edges[b + 1]``; ``p = 0`` goes to bin 0),
  weights ``n_b / n``, empty bins contribute 0; optionally equal-mass bins;
* the **reliability curve** (M4b-4.4) (per-bin mean confidence, empirical frequency,
  count) and the reliability diagram that plots it;
* **AUC** on held-out preference pairs (M4b-4.5): the probability that a positive
  (preferred) example gets a higher score than a negative one, ties counting
  1/2 -- the Mann-Whitney ``U`` statistic divided by ``n_1 n_0``, computed from
  mid-ranks in ``O(n log n)``;
* behavioural metrics of a preference model (M4b-4.1): accuracy and log-loss.

Constraint metrics of behaviour (expected cost, violation probability, CVaR)
live in :mod:`course_lib.constraint_metrics`.

References:
    Brier, G. W. (1950). Verification of forecasts expressed in terms of
    probability. *Monthly Weather Review* 78(1).
    Naeini, M. P., Cooper, G. and Hauskrecht, M. (2015). Obtaining well
    calibrated probabilities using Bayesian binning. *AAAI* (ECE).
    Guo, C., Pleiss, G., Sun, Y. and Weinberger, K. Q. (2017). On calibration
    of modern neural networks. *ICML* (reliability diagrams, temperature scaling).
    Hanley, J. A. and McNeil, B. J. (1982). The meaning and use of the area
    under a ROC curve. *Radiology* 143 (AUC = Mann-Whitney U / (n_1 n_0)).
"""

from __future__ import annotations

import numpy as np
from scipy import stats
from scipy.special import expit, log_expit

__all__ = [
    "bin_edges",
    "bin_indices",
    "brier_score",
    "expected_calibration_error",
    "preference_accuracy",
    "preference_auc",
    "preference_log_loss",
    "preference_metrics",
    "reliability_curve",
    "reliability_diagram",
]


# --------------------------------------------------------------------------- #
# validation                                                                  #
# --------------------------------------------------------------------------- #
def _check_labels(labels, n: int | None = None) -> np.ndarray:
    y = np.asarray(labels)
    if y.ndim != 1:
        raise ValueError(f"labels must have shape (n,); got {y.shape}")
    if n is not None and y.shape != (n,):
        raise ValueError(f"labels must have the shape of the predictions ({n},); got {y.shape}")
    if y.dtype == bool:
        return y.astype(np.float64)
    if not np.issubdtype(y.dtype, np.number):
        raise ValueError(f"labels must be numbers 0/1; got dtype {y.dtype}")
    bad = ~np.isin(y, (0, 1))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"labels must be 0 or 1; labels[{i}] = {y[i].item()!r}")
    return y.astype(np.float64)


def _check_probs(probs, labels) -> tuple[np.ndarray, np.ndarray]:
    p = np.asarray(probs, dtype=np.float64)
    if p.ndim != 1 or p.size == 0:
        raise ValueError(f"probs must have shape (n,) with n >= 1; got {p.shape}")
    if not np.all(np.isfinite(p)) or (p < 0).any() or (p > 1).any():
        i = int(np.flatnonzero(~((p >= 0) & (p <= 1)))[0])
        raise ValueError(f"probs must lie in [0, 1]; probs[{i}] = {p[i].item()!r}")
    return p, _check_labels(labels, p.shape[0])


def _check_n_bins(n_bins) -> int:
    if isinstance(n_bins, bool) or int(n_bins) != n_bins or n_bins < 1:
        raise ValueError(f"n_bins must be a positive integer; got {n_bins!r}")
    return int(n_bins)


# --------------------------------------------------------------------------- #
# Brier score and binning                                                     #
# --------------------------------------------------------------------------- #
def brier_score(probs, labels) -> float:
    """Brier score (M4b-4.2) ``(1/n) sum_i (p_i - y_i)^2`` of binary forecasts.

    Args:
        probs: ``(n,)`` predicted probabilities of ``y = 1``, in ``[0, 1]``.
        labels: ``(n,)`` outcomes in ``{0, 1}`` (bools accepted).

    Returns:
        a float in ``[0, 1]``; 0 for perfect certain forecasts, 0.25 for always
        saying 1/2. For a constant forecast ``p`` and label frequency ``f`` it is
        ``(p - f)^2 + f (1 - f)`` (calibration + irreducible uncertainty).
    """
    p, y = _check_probs(probs, labels)
    return float(np.mean((p - y) ** 2))


def bin_edges(n_bins: int = 10) -> np.ndarray:
    """Edges ``np.linspace(0, 1, n_bins + 1)`` of the equal-width bins, shape ``(B + 1,)``."""
    return np.linspace(0.0, 1.0, _check_n_bins(n_bins) + 1)


def bin_indices(probs, n_bins: int = 10, *, strategy: str = "uniform") -> np.ndarray:
    """The bin of each forecast, shape ``(n,)``, values in ``0..B-1``.

    ``strategy="uniform"``: equal-width, right-closed bins
    ``(edges[b], edges[b + 1]]`` with ``p = 0`` in bin 0 (so ``p = 1`` is in the last
    bin). ``strategy="quantile"``: equal-mass bins: the forecasts sorted
    (stable) and cut into ``B`` consecutive groups of sizes differing by at most
    one (``np.array_split``); tied forecasts may fall into neighbouring bins.
    """
    p = np.asarray(probs, dtype=np.float64)
    B = _check_n_bins(n_bins)
    if strategy == "uniform":
        return np.clip(np.searchsorted(bin_edges(B), p, side="left") - 1, 0, B - 1)
    if strategy == "quantile":
        idx = np.empty(p.shape[0], dtype=np.int64)
        for b, chunk in enumerate(np.array_split(np.argsort(p, kind="stable"), B)):
            idx[chunk] = b
        return idx
    raise ValueError(f"strategy must be 'uniform' or 'quantile'; got {strategy!r}")


def reliability_curve(probs, labels, n_bins: int = 10, *, strategy: str = "uniform"):
    """Reliability curve (M4b-4.4): per bin, mean confidence, empirical frequency and count.

    Args:
        probs: ``(n,)`` in ``[0, 1]``; labels: ``(n,)`` in ``{0, 1}``.
        n_bins: ``B``; strategy: the binning of :func:`bin_indices`.

    Returns:
        ``(confidence, frequency, counts)``, each ``(B,)``:
        ``confidence[b]`` the mean forecast in bin ``b``, ``frequency[b]`` the
        fraction of ``y = 1`` in it, ``counts[b]`` (int) its size. An empty bin
        has count 0 and ``np.nan`` confidence and frequency (so a plot skips it).
    """
    p, y = _check_probs(probs, labels)
    B = _check_n_bins(n_bins)
    idx = bin_indices(p, B, strategy=strategy)
    counts = np.bincount(idx, minlength=B)
    sum_p = np.bincount(idx, weights=p, minlength=B)
    sum_y = np.bincount(idx, weights=y, minlength=B)
    full = counts > 0
    confidence = np.full(B, np.nan)
    frequency = np.full(B, np.nan)
    confidence[full] = sum_p[full] / counts[full]
    frequency[full] = sum_y[full] / counts[full]
    return confidence, frequency, counts


def expected_calibration_error(
    probs, labels, n_bins: int = 10, *, strategy: str = "uniform"
) -> float:
    """Expected calibration error (M4b-4.3) ``sum_b (n_b / n) |conf_b - freq_b|``.

    The bins are those of :func:`bin_indices` (default: ``B`` equal-width,
    right-closed bins on ``[0, 1]``); the weights are the bin counts over ``n``,
    so empty bins contribute 0. It is 0 when, in every bin, the mean forecast
    equals the frequency of ``y = 1``.

    Returns:
        a float in ``[0, 1]``.
    """
    confidence, frequency, counts = reliability_curve(probs, labels, n_bins, strategy=strategy)
    full = counts > 0
    gaps = np.abs(confidence[full] - frequency[full])
    return float(np.sum(counts[full] * gaps) / counts.sum())


# --------------------------------------------------------------------------- #
# Ranking: AUC                                                                #
# --------------------------------------------------------------------------- #
def preference_auc(scores, labels) -> float:
    """AUC (M4b-4.5): ``P(s_i > s_j) + P(s_i = s_j) / 2`` for a positive ``i`` and a negative ``j``.

    Computed from mid-ranks (``scipy.stats.rankdata``, ties get their average
    rank) as ``U / (n_1 n_0)`` with the Mann-Whitney statistic
    ``U = sum_{i: y_i = 1} rank_i - n_1 (n_1 + 1) / 2``: ``O(n log n)``.

    On held-out preference pairs either ``scores`` are the model's predicted
    logits ``r(a) - r(b)`` with ``labels`` 1 where ``a`` was preferred, or
    ``scores`` are item rewards with ``labels`` 1 for the preferred item of each
    pair. Invariant to any strictly increasing transformation of the scores.

    Args:
        scores: ``(n,)`` finite real scores.
        labels: ``(n,)`` in ``{0, 1}``, both classes present.

    Returns:
        a float in ``[0, 1]``.
    """
    s = np.asarray(scores, dtype=np.float64)
    if s.ndim != 1 or not np.all(np.isfinite(s)):
        raise ValueError(f"scores must be a finite array of shape (n,); got shape {s.shape}")
    y = _check_labels(labels, s.shape[0]).astype(bool)
    n1, n0 = int(y.sum()), int((~y).sum())
    if n1 == 0 or n0 == 0:
        raise ValueError(f"AUC needs both classes; got {n1} positives and {n0} negatives")
    ranks = stats.rankdata(s)  # mid-ranks, 1..n
    U = ranks[y].sum() - n1 * (n1 + 1) / 2.0
    return float(U / (n1 * n0))


# --------------------------------------------------------------------------- #
# Behavioural metrics of a preference model                                   #
# --------------------------------------------------------------------------- #
def _check_logits(logits, labels):
    z = np.asarray(logits, dtype=np.float64)
    if z.ndim != 1 or z.size == 0 or not np.all(np.isfinite(z)):
        raise ValueError(f"logits must be a finite array of shape (n,), n >= 1; got {z.shape}")
    return z, _check_labels(labels, z.shape[0])


def preference_accuracy(logits, labels) -> float:
    """Accuracy (M4b-4.1): the fraction of pairs whose preferred side has the larger reward.

    ``logits[i] = r(a_i) - r(b_i)``, ``labels[i] = 1`` if ``a_i`` was preferred;
    a pair with logit 0 (no prediction) counts 1/2.
    """
    z, y = _check_logits(logits, labels)
    return float(np.mean(np.where(z == 0, 0.5, (z > 0) == (y == 1))))


def preference_log_loss(logits, labels) -> float:
    """Held-out log-loss (M4b-4.1) ``-mean(y log sigmoid(z) + (1 - y) log sigmoid(-z))``.

    The Bradley-Terry negative log-likelihood per pair, with the stable
    ``log_expit``.
    """
    z, y = _check_logits(logits, labels)
    return float(-np.mean(y * log_expit(z) + (1 - y) * log_expit(-z)))


def preference_metrics(logits, labels, n_bins: int = 10) -> dict[str, float]:
    """All held-out metrics of a preference model on pairs: a dict of floats.

    Keys: ``accuracy``, ``log_loss`` (M4b-4.1), ``brier`` (M4b-4.2), ``ece`` (4.2,
    equal-width bins), ``auc`` (M4b-4.5) of ``p = sigmoid(logits)``.
    """
    z, y = _check_logits(logits, labels)
    p = expit(z)
    out = {
        "accuracy": preference_accuracy(z, y),
        "log_loss": preference_log_loss(z, y),
        "brier": brier_score(p, y),
        "ece": expected_calibration_error(p, y, n_bins),
    }
    out["auc"] = preference_auc(z, y) if 0 < y.sum() < len(y) else float("nan")
    return out


# --------------------------------------------------------------------------- #
# Plot                                                                        #
# --------------------------------------------------------------------------- #
def reliability_diagram(
    probs,
    labels,
    n_bins: int = 10,
    ax=None,
    *,
    label: str | None = None,
    color: str | None = None,
    show_counts: bool = True,
):
    """Reliability diagram: empirical frequency vs mean confidence per bin (M4b-4.4).

    Draws the diagonal (perfect calibration), the bins' frequencies as bars on
    the equal-width bins, their ``(confidence, frequency)`` points, and, with
    ``show_counts``, the share of forecasts per bin as a grey histogram at the
    bottom. The legend names the ECE. No global state is changed; ``show`` is
    not called.

    Args:
        probs, labels: ``(n,)`` forecasts in ``[0, 1]`` and outcomes in ``{0, 1}``.
        n_bins: ``B``.
        ax: a matplotlib Axes, or ``None`` for a new figure.

    Returns:
        the Axes.
    """
    import matplotlib.pyplot as plt

    conf, freq, counts = reliability_curve(probs, labels, n_bins)
    ece = expected_calibration_error(probs, labels, n_bins)
    if ax is None:
        _, ax = plt.subplots(figsize=(4, 4), layout="constrained")
    edges = bin_edges(n_bins)
    width = np.diff(edges)
    full = counts > 0
    ax.plot([0, 1], [0, 1], ls="--", color="0.5", lw=1, label="perfect calibration")
    bars = ax.bar(
        edges[:-1][full],
        freq[full],
        width=width[full],
        align="edge",
        alpha=0.35,
        color=color,
        edgecolor="k",
        lw=0.5,
    )
    colour = bars.patches[0].get_facecolor()[:3] if bars.patches else color
    name = f"{label}: " if label else ""
    ax.plot(conf[full], freq[full], "o-", color=colour, ms=4, label=f"{name}ECE = {ece:.3f}")
    if show_counts:
        share = counts / counts.sum()
        ax.bar(
            edges[:-1],
            0.25 * share / max(share.max(), 1e-12),
            width=width,
            align="edge",
            color="0.6",
            alpha=0.6,
            label="share of forecasts (scaled)",
        )
    ax.set(
        xlim=(0, 1),
        ylim=(0, 1),
        xlabel="mean predicted probability (confidence)",
        ylabel="empirical frequency of y = 1",
        title="reliability diagram",
    )
    ax.set_aspect("equal")
    ax.legend(loc="upper left", fontsize=8)
    return ax
