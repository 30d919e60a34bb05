"""course_lib.preferences: properties of BT / Davidson / PL / Thurstone, stability, MLE fits."""

import itertools

import numpy as np
import pytest
import scipy.optimize
from scipy.stats import norm

from course_lib import preferences as pf

BIG = 1e3  # score differences at which a naive exp overflows


# --------------------------------------------------------------------------- #
# Bradley-Terry                                                               #
# --------------------------------------------------------------------------- #
def test_bt_closed_form_shift_invariance_and_symmetry(rng):
    r_i, r_j = rng.normal(size=50), rng.normal(size=50)
    for beta in (0.3, 1.0, 4.0):
        p = pf.bt_probability(r_i, r_j, beta)
        s_i, s_j = np.exp(beta * r_i), np.exp(beta * r_j)
        np.testing.assert_allclose(p, s_i / (s_i + s_j), rtol=1e-12)
        np.testing.assert_allclose(p + pf.bt_probability(r_j, r_i, beta), 1.0, atol=1e-14)
        np.testing.assert_allclose(pf.bt_probability(r_i + 7.5, r_j + 7.5, beta), p, atol=1e-13)
    assert pf.bt_probability(2.0, 2.0) == 0.5


def test_bt_is_stable_at_large_differences():
    p = pf.bt_probability(np.array([BIG, -BIG, 0.0]), np.array([0.0, 0.0, BIG]))
    np.testing.assert_array_equal(p, [1.0, 0.0, 0.0])
    lp = pf.bt_log_probability(np.array([-BIG, BIG]), 0.0)
    np.testing.assert_allclose(lp, [-BIG, 0.0], atol=1e-12)
    assert np.isfinite(pf.bt_log_likelihood(np.array([BIG, -BIG]), [[0, 1], [1, 0]], [0.0, 1.0]))


def test_bt_beta_limits():
    assert pf.bt_probability(3.0, 1.0, beta=1e-9) == pytest.approx(0.5, abs=1e-8)
    assert pf.bt_probability(3.0, 1.0, beta=1e3) == pytest.approx(1.0, abs=1e-12)


def test_bt_log_likelihood_matches_explicit_sum(rng):
    scores = rng.normal(size=6)
    pairs = pf.random_pairs(6, 40, rng)
    y = rng.choice([0.0, 0.5, 1.0], size=40)
    p = 1 / (1 + np.exp(-(scores[pairs[:, 0]] - scores[pairs[:, 1]])))
    expected = np.sum(y * np.log(p) + (1 - y) * np.log(1 - p))
    assert pf.bt_log_likelihood(scores, pairs, y) == pytest.approx(expected, rel=1e-12)


# --------------------------------------------------------------------------- #
# Davidson                                                                    #
# --------------------------------------------------------------------------- #
def test_davidson_sums_to_one_closed_form_and_nu_zero_is_bt(rng):
    r_i, r_j = rng.normal(size=30) * 3, rng.normal(size=30) * 3
    for nu, beta in itertools.product((0.0, 0.4, 2.0), (0.5, 1.0)):
        p = pf.davidson_probabilities(r_i, r_j, nu, beta)
        assert p.shape == (30, 3)
        np.testing.assert_allclose(p.sum(axis=1), 1.0, atol=1e-13)
        a, b = np.exp(beta * r_i), np.exp(beta * r_j)
        z = a + b + nu * np.sqrt(a * b)
        np.testing.assert_allclose(
            p, np.stack([a / z, nu * np.sqrt(a * b) / z, b / z], 1), rtol=1e-11
        )
    p0 = pf.davidson_probabilities(r_i, r_j, 0.0)
    np.testing.assert_allclose(p0[:, 0], pf.bt_probability(r_i, r_j), atol=1e-14)
    np.testing.assert_array_equal(p0[:, 1], 0.0)


def test_davidson_ties_peak_at_equal_scores_and_shift_invariance():
    d = np.linspace(-5, 5, 101)
    tie = pf.davidson_probabilities(d, 0.0, 1.5)[:, 1]
    assert tie.argmax() == 50 and tie[50] == pytest.approx(1.5 / 3.5)
    np.testing.assert_allclose(pf.davidson_probabilities(d + 40, 40.0, 1.5)[:, 1], tie, atol=1e-12)


def test_davidson_is_stable_at_large_differences():
    lp = pf.davidson_log_probabilities(np.array([BIG, -BIG]), 0.0, 0.7)
    assert np.isfinite(lp).all()
    p = np.exp(lp)
    np.testing.assert_allclose(p, [[1, 0, 0], [0, 0, 1]], atol=1e-200)


def test_bad_parameters_raise_naming_them():
    with pytest.raises(ValueError, match="nu"):
        pf.davidson_probabilities(0.0, 1.0, -0.1)
    with pytest.raises(ValueError, match="beta"):
        pf.bt_probability(0.0, 1.0, beta=0.0)
    with pytest.raises(ValueError, match="sigma"):
        pf.thurstone_probability(0.0, 1.0, sigma=-1)
    with pytest.raises(ValueError, match=r"pairs must have shape \(n, 2\)"):
        pf.bt_log_likelihood(np.zeros(3), np.zeros((4, 3), int), np.zeros(4))
    with pytest.raises(ValueError, match="y must hold 1"):
        pf.davidson_log_likelihood(np.zeros(3), 0.5, [[0, 1]], [0.3])
    with pytest.raises(ValueError, match="lists an item twice"):
        pf.plackett_luce_log_likelihood(np.zeros(3), [[0, 0, 1]])
    with pytest.raises(TypeError, match="Generator"):
        pf.random_pairs(3, 4, 0)


# --------------------------------------------------------------------------- #
# Plackett-Luce                                                               #
# --------------------------------------------------------------------------- #
def test_pl_with_two_items_is_bt(rng):
    theta = rng.normal(size=5) * 2
    rankings = pf.random_subsets(5, 20, 2, rng)
    ll = pf.plackett_luce_log_likelihood(theta, rankings, beta=0.7)
    expected = pf.bt_log_probability(theta[rankings[:, 0]], theta[rankings[:, 1]], 0.7)
    np.testing.assert_allclose(ll, expected, atol=1e-13)


def test_pl_shift_invariance_and_a_distribution_over_rankings(rng):
    theta = rng.normal(size=4)
    perms = np.array(list(itertools.permutations(range(4))))  # all 24 rankings
    ll = pf.plackett_luce_log_likelihood(theta, perms)
    assert np.exp(ll).sum() == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(pf.plackett_luce_log_likelihood(theta - 30.0, perms), ll, atol=1e-12)
    # the explicit product of stage-wise choice probabilities
    s = np.exp(theta)
    explicit = [np.log(np.prod([s[p[m]] / s[p[m:]].sum() for m in range(4)])) for p in perms]
    np.testing.assert_allclose(ll, explicit, atol=1e-12)


def test_pl_is_stable_at_large_scores():
    theta = np.array([BIG, 0.0, -BIG])
    ll = pf.plackett_luce_log_likelihood(theta, [[0, 1, 2], [2, 1, 0]])
    np.testing.assert_allclose(ll, [0.0, -3 * BIG], atol=1e-9)


def test_gumbel_max_rankings_follow_plackett_luce():
    theta = np.array([0.8, 0.0, -0.5])
    rng = np.random.default_rng(3)
    rk = pf.sample_rankings(theta, np.tile([0, 1, 2], (40_000, 1)), rng)
    perms = np.array(list(itertools.permutations(range(3))))
    freq = np.array([(rk == p).all(axis=1).mean() for p in perms])
    prob = np.exp(pf.plackett_luce_log_likelihood(theta, perms))
    np.testing.assert_allclose(freq, prob, atol=0.01)


def test_samplers_are_seeded():
    scores = np.linspace(-1, 1, 8)

    def sample(seed: int) -> np.ndarray:
        pairs = pf.random_pairs(8, 50, np.random.default_rng(1))
        return pf.sample_preferences(
            scores, pairs, np.random.default_rng(seed), model="davidson", nu=1.0
        )

    a, b, c = sample(2), sample(2), sample(3)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert set(np.unique(a)) <= {0.0, 0.5, 1.0}
    items = pf.random_subsets(8, 30, 4, np.random.default_rng(0))
    r1 = pf.sample_rankings(scores, items, np.random.default_rng(5))
    r2 = pf.sample_rankings(scores, items, np.random.default_rng(5))
    np.testing.assert_array_equal(r1, r2)
    np.testing.assert_array_equal(np.sort(r1, axis=1), np.sort(items, axis=1))


def test_annotator_rates_match_the_model_and_flip_noise():
    pairs = np.tile([[0, 1]], (40_000, 1))
    scores = np.array([0.6, -0.4])
    for model, expected in (
        ("bradley_terry", pf.bt_probability(0.6, -0.4, 2.0)),
        ("thurstone", pf.thurstone_probability(0.6, -0.4, 0.5)),
    ):
        y = pf.sample_preferences(
            scores, pairs, np.random.default_rng(0), model=model, beta=2.0, sigma=0.5
        )
        assert y.mean() == pytest.approx(expected, abs=0.01), model
        y = pf.sample_preferences(
            scores, pairs, np.random.default_rng(0), model=model, beta=2.0, sigma=0.5, flip=0.2
        )
        assert y.mean() == pytest.approx(0.8 * expected + 0.2 * (1 - expected), abs=0.01)
    y = pf.sample_preferences(scores, pairs, np.random.default_rng(0), model="davidson", nu=1.0)
    p = pf.davidson_probabilities(0.6, -0.4, 1.0)
    np.testing.assert_allclose([(y == 1).mean(), (y == 0.5).mean(), (y == 0).mean()], p, atol=0.01)


# --------------------------------------------------------------------------- #
# Thurstone                                                                   #
# --------------------------------------------------------------------------- #
def test_thurstone_closed_form_monotone_and_stable():
    d = np.linspace(-6, 6, 121)
    p = pf.thurstone_probability(d, 0.0, sigma=1.3)
    np.testing.assert_allclose(p, norm.cdf(d / (np.sqrt(2) * 1.3)), atol=1e-14)
    assert (np.diff(p) > 0).all()
    np.testing.assert_allclose(p + pf.thurstone_probability(0.0, d, 1.3), 1.0, atol=1e-14)
    lp = pf.thurstone_log_probability(np.array([-BIG, BIG]), 0.0)
    assert np.isfinite(lp).all() and lp[1] == 0.0
    assert lp[0] == pytest.approx(norm.logcdf(-BIG / np.sqrt(2)), rel=1e-10)


# --------------------------------------------------------------------------- #
# Maximum likelihood: agreement with an independent scipy fit                 #
# --------------------------------------------------------------------------- #
def _independent_fit(nll, n_params):
    """Plain BFGS with finite-difference gradients on ``nll``; item 0 pinned at 0."""
    res = scipy.optimize.minimize(
        lambda x: nll(np.concatenate([[0.0], x])),
        np.zeros(n_params - 1),
        method="BFGS",
        options=dict(gtol=1e-9, maxiter=5000),
    )
    full = np.concatenate([[0.0], res.x])
    return full


def _data(seed, n_items=6, n=400):
    rng = np.random.default_rng(seed)
    scores = rng.normal(size=n_items)
    pairs = pf.random_pairs(n_items, n, rng)
    return rng, scores, pairs


@pytest.mark.parametrize("seed", [0, 1])
def test_bt_fit_matches_independent_mle(seed):
    rng, scores, pairs = _data(seed)
    y = pf.sample_preferences(scores, pairs, rng, beta=1.5)

    def nll(r):
        d = 1.5 * (r[pairs[:, 0]] - r[pairs[:, 1]])
        p = 1 / (1 + np.exp(-d))
        return -np.sum(y * np.log(p) + (1 - y) * np.log(1 - p))

    full = _independent_fit(nll, 6)
    fit = pf.fit_bradley_terry(pairs, y, 6, beta=1.5)
    assert fit.converged
    assert abs(fit.scores.mean()) < 1e-12, "scores are fixed to mean zero"
    np.testing.assert_allclose(fit.scores, full - full.mean(), atol=2e-5)
    assert fit.log_likelihood == pytest.approx(-nll(full), abs=1e-7)


@pytest.mark.parametrize("seed", [0, 1])
def test_davidson_fit_matches_independent_mle(seed):
    rng, scores, pairs = _data(seed)
    y = pf.sample_preferences(scores, pairs, rng, model="davidson", nu=0.8)
    win, tie = (y == 1), (y == 0.5)

    def nll(x):  # x = (r_0 .. r_5, log nu)
        r, nu = x[:6], np.exp(x[6])
        a, b = np.exp(r[pairs[:, 0]]), np.exp(r[pairs[:, 1]])
        z = a + b + nu * np.sqrt(a * b)
        num = np.where(win, a, np.where(tie, nu * np.sqrt(a * b), b))
        return -np.sum(np.log(num / z))

    res = scipy.optimize.minimize(
        lambda x: nll(np.concatenate([[0.0], x])),
        np.zeros(6),
        method="BFGS",
        options=dict(gtol=1e-9),
    )
    r_ref = np.concatenate([[0.0], res.x[:5]])
    fit = pf.fit_davidson(pairs, y, 6)
    np.testing.assert_allclose(fit.scores, r_ref - r_ref.mean(), atol=2e-5)
    assert fit.nu == pytest.approx(np.exp(res.x[5]), rel=1e-4)
    fixed = pf.fit_davidson(pairs, y, 6, nu=fit.nu)
    np.testing.assert_allclose(fixed.scores, fit.scores, atol=2e-5)


@pytest.mark.parametrize("seed", [0, 1])
def test_thurstone_fit_matches_independent_mle(seed):
    rng, scores, pairs = _data(seed)
    y = pf.sample_preferences(scores, pairs, rng, model="thurstone", sigma=0.7)

    def nll(r):
        z = (r[pairs[:, 0]] - r[pairs[:, 1]]) / (np.sqrt(2) * 0.7)
        return -np.sum(y * norm.logcdf(z) + (1 - y) * norm.logcdf(-z))

    full = _independent_fit(nll, 6)
    fit = pf.fit_thurstone(pairs, y, 6, sigma=0.7)
    np.testing.assert_allclose(fit.scores, full - full.mean(), atol=2e-5)


@pytest.mark.parametrize("seed", [0, 1])
def test_pl_fit_matches_independent_mle(seed):
    rng = np.random.default_rng(seed)
    theta = rng.normal(size=6)
    rankings = pf.sample_rankings(theta, pf.random_subsets(6, 300, 4, rng), rng)

    def nll(t):
        total = 0.0
        for row in rankings:
            s = np.exp(t[row])
            total -= np.sum(np.log(s / np.cumsum(s[::-1])[::-1]))
        return total

    full = _independent_fit(nll, 6)
    fit = pf.fit_plackett_luce(rankings, 6)
    np.testing.assert_allclose(fit.scores, full - full.mean(), atol=2e-5)
    assert fit.log_likelihood == pytest.approx(
        pf.plackett_luce_log_likelihood(fit.scores, rankings).sum(), rel=1e-12
    )


def test_fits_recover_true_scores_with_lots_of_data():
    rng = np.random.default_rng(7)
    n_items = 20
    scores = rng.normal(size=n_items)
    scores -= scores.mean()
    pairs = pf.random_pairs(n_items, 20_000, rng)
    fits = {
        "BT": pf.fit_bradley_terry(pairs, pf.sample_preferences(scores, pairs, rng), n_items),
        "Thurstone": pf.fit_thurstone(
            pairs, pf.sample_preferences(scores, pairs, rng, model="thurstone"), n_items
        ),
        "Davidson": pf.fit_davidson(
            pairs, pf.sample_preferences(scores, pairs, rng, model="davidson", nu=0.5), n_items
        ),
        "PL": pf.fit_plackett_luce(
            pf.sample_rankings(scores, pf.random_subsets(n_items, 8000, 4, rng), rng), n_items
        ),
    }
    for name, fit in fits.items():
        err = np.abs(fit.scores - scores).max()
        assert err < 0.15, f"{name}: max score error {err:.3f}"
    assert fits["Davidson"].nu == pytest.approx(0.5, abs=0.05)


def test_l2_keeps_separable_data_finite():
    pairs = np.array([[0, 1], [1, 2], [0, 2]])  # item 0 never loses: no finite MLE
    y = np.ones(3)
    fit = pf.fit_bradley_terry(pairs, y, 3, l2=0.1)
    assert np.isfinite(fit.scores).all()
    assert fit.scores[0] > fit.scores[1] > fit.scores[2]
    # stationarity of the penalised objective: gradient of ll equals l2 * r
    p = pf.bt_probability(fit.scores[pairs[:, 0]], fit.scores[pairs[:, 1]])
    g = np.bincount(pairs[:, 0], y - p, 3) - np.bincount(pairs[:, 1], y - p, 3)
    np.testing.assert_allclose(g, 0.1 * fit.scores, atol=1e-6)
