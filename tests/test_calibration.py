"""course_lib.calibration: Brier, ECE binning, reliability curve, AUC, preference metrics."""

import matplotlib

matplotlib.use("Agg")  # tests never open a window (conftest sets MPLBACKEND as well)

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from scipy import stats  # noqa: E402
from scipy.special import expit  # noqa: E402

from course_lib import calibration as cal  # noqa: E402


def perfectly_calibrated(n_bins=10, per_bin=20):
    """Forecasts p = (2k + 1) / (2 B) and, in each bin, exactly p * per_bin positives."""
    probs, labels = [], []
    for k in range(n_bins):
        p = (2 * k + 1) / (2 * n_bins)
        n_pos = round(p * per_bin)
        assert abs(n_pos - p * per_bin) < 1e-9  # per_bin chosen so that this is exact
        probs += [p] * per_bin
        labels += [1] * n_pos + [0] * (per_bin - n_pos)
    return np.array(probs), np.array(labels)


def ece_brute_force(p, y, B):
    """ECE with the right-closed bins written as explicit interval tests."""
    edges = np.linspace(0, 1, B + 1)
    total = 0.0
    for b in range(B):
        lo, hi = edges[b], edges[b + 1]
        inside = (p > lo) & (p <= hi) if b > 0 else (p >= lo) & (p <= hi)
        if inside.any():
            total += inside.sum() / len(p) * abs(p[inside].mean() - y[inside].mean())
    return total


# --------------------------------------------------------------------------- #
# Brier                                                                       #
# --------------------------------------------------------------------------- #
def test_brier_closed_forms(rng):
    y = (rng.random(1000) < 0.3).astype(int)
    f = y.mean()
    for p in (0.0, 0.3, 0.5, 0.9):
        expected = (p - f) ** 2 + f * (1 - f)  # calibration + uncertainty
        assert cal.brier_score(np.full(1000, p), y) == pytest.approx(expected, abs=1e-12)
    assert cal.brier_score(y.astype(float), y) == 0.0
    assert cal.brier_score(1.0 - y, y) == 1.0
    assert cal.brier_score(np.full(4, 0.5), [0, 1, 0, 1]) == 0.25


def test_brier_expected_value_under_the_true_model(rng):
    """If y ~ Bernoulli(p), E[Brier] = mean p (1 - p)."""
    p = rng.random(200_000)
    y = (rng.random(p.size) < p).astype(int)
    assert cal.brier_score(p, y) == pytest.approx(np.mean(p * (1 - p)), abs=3e-3)


# --------------------------------------------------------------------------- #
# binning, reliability curve, ECE                                              #
# --------------------------------------------------------------------------- #
def test_bins_are_right_closed_and_keep_zero_and_one():
    p = np.array([0.0, 0.25, 0.2500001, 0.5, 0.75, 1.0])
    np.testing.assert_array_equal(cal.bin_indices(p, 4), [0, 0, 1, 1, 2, 3])
    edges = cal.bin_edges(10)
    assert edges.shape == (11,) and edges[0] == 0 and edges[-1] == 1


def test_reliability_curve_counts_and_empty_bins():
    p = np.array([0.1, 0.2, 0.9, 1.0, 0.95])
    y = np.array([0, 1, 1, 1, 0])
    conf, freq, counts = cal.reliability_curve(p, y, n_bins=4)
    np.testing.assert_array_equal(counts, [2, 0, 0, 3])
    assert counts.dtype.kind == "i"
    np.testing.assert_allclose(conf[[0, 3]], [0.15, (0.9 + 1.0 + 0.95) / 3])
    np.testing.assert_allclose(freq[[0, 3]], [0.5, 2 / 3])
    assert np.isnan(conf[1:3]).all() and np.isnan(freq[1:3]).all()


def test_ece_is_zero_on_perfectly_calibrated_data():
    p, y = perfectly_calibrated(10, 20)
    assert cal.expected_calibration_error(p, y, 10) == pytest.approx(0.0, abs=1e-12)
    conf, freq, counts = cal.reliability_curve(p, y, 10)
    np.testing.assert_allclose(conf, freq, atol=1e-12)
    np.testing.assert_array_equal(counts, np.full(10, 20))


def test_ece_matches_brute_force_and_is_finite_with_empty_bins(rng):
    for B in (1, 4, 10, 15):
        p = np.concatenate([rng.random(300) * 0.4, [0.0, 0.25, 0.5, 1.0]])  # many empty bins
        y = (rng.random(p.size) < 0.6).astype(int)
        ece = cal.expected_calibration_error(p, y, B)
        assert np.isfinite(ece)
        assert ece == pytest.approx(ece_brute_force(p, y, B), abs=1e-12)


def test_ece_with_one_bin_is_the_gap_of_the_means(rng):
    p = rng.random(100)
    y = rng.integers(0, 2, 100)
    assert cal.expected_calibration_error(p, y, 1) == pytest.approx(abs(p.mean() - y.mean()))


def test_ece_weighted_by_counts_differs_from_the_unweighted_mean(rng):
    p = np.concatenate([np.full(90, 0.05), np.full(10, 0.95)])
    y = np.concatenate([np.zeros(90), np.zeros(10)])  # the rare high bin is badly calibrated
    conf, freq, counts = cal.reliability_curve(p, y, 10)
    full = counts > 0
    unweighted = np.mean(np.abs(conf[full] - freq[full]))  # (0.05 + 0.95) / 2
    ece = cal.expected_calibration_error(p, y, 10)
    assert ece == pytest.approx(0.9 * 0.05 + 0.1 * 0.95)
    assert unweighted == pytest.approx(0.5) and abs(ece - unweighted) > 0.3


def test_overconfidence_raises_ece_and_brier(rng):
    logit = rng.normal(scale=1.5, size=20_000)
    y = (rng.random(logit.size) < expit(logit)).astype(int)
    calibrated, over = expit(logit), expit(3 * logit)
    assert cal.expected_calibration_error(calibrated, y) < 0.02
    assert cal.expected_calibration_error(over, y) > 0.08
    assert cal.brier_score(over, y) > cal.brier_score(calibrated, y)


def test_quantile_bins_have_equal_mass(rng):
    p = rng.random(103)
    y = rng.integers(0, 2, 103)
    _, _, counts = cal.reliability_curve(p, y, 10, strategy="quantile")
    assert counts.sum() == 103 and counts.max() - counts.min() <= 1
    idx = cal.bin_indices(p, 10, strategy="quantile")
    order = np.argsort(p)
    assert (np.diff(idx[order]) >= 0).all()  # bins are consecutive in sorted order
    assert np.isfinite(cal.expected_calibration_error(p, y, 10, strategy="quantile"))


# --------------------------------------------------------------------------- #
# AUC                                                                         #
# --------------------------------------------------------------------------- #
def auc_brute_force(s, y):
    pos, neg = s[y == 1], s[y == 0]
    diff = pos[:, None] - neg[None, :]
    return ((diff > 0) + 0.5 * (diff == 0)).mean()


def test_auc_agrees_with_brute_force_and_mann_whitney(rng):
    for n, levels in ((50, None), (200, 5), (31, 2)):
        s = rng.normal(size=n) if levels is None else rng.integers(0, levels, n).astype(float)
        y = rng.integers(0, 2, n)
        y[:2] = [0, 1]
        auc = cal.preference_auc(s, y)
        assert auc == pytest.approx(auc_brute_force(s, y), abs=1e-12)
        U = stats.mannwhitneyu(s[y == 1], s[y == 0]).statistic
        assert auc == pytest.approx(U / ((y == 1).sum() * (y == 0).sum()), abs=1e-12)


def test_auc_limits_and_invariance(rng):
    s = rng.normal(size=100)
    y = (s > 0).astype(int)
    assert cal.preference_auc(s, y) == 1.0
    assert cal.preference_auc(-s, y) == 0.0
    assert cal.preference_auc(np.zeros(100), y) == 0.5  # all ties
    y2 = rng.integers(0, 2, 100)
    y2[:2] = [0, 1]
    a = cal.preference_auc(s, y2)
    assert cal.preference_auc(np.exp(3 * s) + 7, y2) == pytest.approx(a, abs=1e-12)
    assert cal.preference_auc(s, 1 - y2) == pytest.approx(1 - a, abs=1e-12)


def test_auc_of_probabilities_is_unchanged_by_temperature(rng):
    z = rng.normal(size=500)
    y = (rng.random(500) < expit(z)).astype(int)
    assert cal.preference_auc(expit(z), y) == pytest.approx(cal.preference_auc(expit(4 * z), y))


def test_auc_scales_n_log_n(rng):
    """A million-element AUC runs quickly (no pairwise matrix)."""
    s = rng.normal(size=1_000_000)
    y = (rng.random(s.size) < expit(s)).astype(int)
    assert 0.5 < cal.preference_auc(s, y) < 1.0


# --------------------------------------------------------------------------- #
# preference metrics                                                          #
# --------------------------------------------------------------------------- #
def test_preference_accuracy_and_log_loss():
    z = np.array([2.0, -1.0, 0.0, 3.0])
    y = np.array([1, 0, 1, 0])
    assert cal.preference_accuracy(z, y) == pytest.approx((1 + 1 + 0.5 + 0) / 4)
    ll = -np.mean([np.log(expit(2.0)), np.log(expit(1.0)), np.log(0.5), np.log(expit(-3.0))])
    assert cal.preference_log_loss(z, y) == pytest.approx(ll, abs=1e-12)
    assert np.isfinite(cal.preference_log_loss(np.array([800.0, -800.0]), np.array([0, 1])))
    assert cal.preference_log_loss(np.array([800.0]), np.array([0])) == pytest.approx(800.0)


def test_preference_metrics_dict(rng):
    z = rng.normal(size=400)
    y = (rng.random(400) < expit(z)).astype(int)
    m = cal.preference_metrics(z, y)
    assert set(m) == {"accuracy", "log_loss", "brier", "ece", "auc"}
    assert m["brier"] == pytest.approx(cal.brier_score(expit(z), y))
    assert m["auc"] == pytest.approx(cal.preference_auc(z, y))
    assert m["log_loss"] < np.log(2) < cal.preference_log_loss(-z, y)


# --------------------------------------------------------------------------- #
# validation and plotting                                                     #
# --------------------------------------------------------------------------- #
@pytest.mark.parametrize(
    ("probs", "labels", "match"),
    [
        ([0.2, 1.2], [0, 1], r"probs\[1\]"),
        ([0.2, np.nan], [0, 1], "probs must lie in"),
        ([-0.1, 0.5], [0, 1], r"probs\[0\]"),
        ([0.2, 0.5], [0, 2], r"labels\[1\] = 2"),
        ([0.2, 0.5], [-1, 1], "labels must be 0 or 1"),
        ([0.2, 0.5], [0, 1, 1], r"shape of the predictions \(2,\)"),
        ([[0.2, 0.5]], [[0, 1]], r"probs must have shape \(n,\)"),
        ([], [], "n >= 1"),
    ],
)
def test_bad_inputs_are_named(probs, labels, match):
    for fn in (cal.brier_score, cal.expected_calibration_error, cal.reliability_curve):
        with pytest.raises(ValueError, match=match):
            fn(probs, labels)


def test_bad_bins_and_auc_inputs():
    with pytest.raises(ValueError, match="n_bins"):
        cal.expected_calibration_error([0.5], [1], n_bins=0)
    with pytest.raises(ValueError, match="n_bins"):
        cal.reliability_curve([0.5], [1], n_bins=2.5)
    with pytest.raises(ValueError, match="strategy"):
        cal.bin_indices([0.5], 3, strategy="log")
    with pytest.raises(ValueError, match="both classes"):
        cal.preference_auc([0.1, 0.3], [1, 1])
    with pytest.raises(ValueError, match="labels must be 0 or 1"):
        cal.preference_auc([0.1, 0.3], [1, -1])
    with pytest.raises(ValueError, match="finite"):
        cal.preference_auc([0.1, np.inf], [1, 0])
    assert cal.brier_score([0.25, 0.75], [False, True]) == pytest.approx(0.0625)


def test_reliability_diagram_draws_on_the_given_axes(rng):
    p = rng.random(300)
    y = (rng.random(300) < p).astype(int)
    fig, ax = plt.subplots()
    before = plt.rcParams.copy()
    out = cal.reliability_diagram(p, y, n_bins=5, ax=ax, label="model")
    assert out is ax and plt.rcParams == before
    texts = [t.get_text() for t in ax.get_legend().get_texts()]
    ece = cal.expected_calibration_error(p, y, 5)
    assert any(f"ECE = {ece:.3f}" in t for t in texts)
    line = next(ln for ln in ax.lines if ln.get_marker() == "o")
    conf, freq, _ = cal.reliability_curve(p, y, 5)
    np.testing.assert_allclose(line.get_xdata(), conf)
    np.testing.assert_allclose(line.get_ydata(), freq)
    plt.close(fig)
    ax2 = cal.reliability_diagram(p, y)  # a new figure when ax is None
    assert ax2.figure is not fig
    plt.close(ax2.figure)
