"""course_lib.oversight: recursive reward modelling, IDA's fixed-point bound, debate error decay."""

import numpy as np
import pytest
from scipy import stats

from course_lib import oversight as ov


# --------------------------------------------------------------------------- #
# Recursive reward modelling                                                  #
# --------------------------------------------------------------------------- #
def test_task_reward_is_the_sum_of_sub_rewards(rng):
    task = ov.make_rrm_task(3, 2, rng=rng)
    X = ov.sample_tasks(task, 7, rng)
    assert X.shape == (7, 3, 2)
    r = ov.sub_rewards(task, X)
    assert r.shape == (7, 3)
    # an independent computation of R_i(x_i) = w_i . [1, z1, z2, z1^2, z1 z2, z2^2]
    z1, z2 = X[..., 0], X[..., 1]
    feats = np.stack([np.ones_like(z1), z1, z2, z1**2, z1 * z2, z2**2], axis=-1)
    np.testing.assert_allclose(r, np.einsum("nmf,mf->nm", feats, task.weights), atol=1e-12)
    np.testing.assert_allclose(ov.task_reward(task, X), r.sum(axis=1), atol=1e-12)


def test_default_task_noise_is_the_noise_of_m_sub_judgements(rng):
    task = ov.make_rrm_task(4, 3, sub_noise=0.5, rng=rng)
    assert task.task_noise == pytest.approx(1.0)
    X = ov.sample_tasks(task, 40_000, rng)
    resid = ov.overseer_task_labels(task, X, rng) - ov.task_reward(task, X)
    assert resid.std() == pytest.approx(1.0, rel=0.03)
    resid = ov.overseer_sub_labels(task, X, 2, rng) - ov.sub_rewards(task, X)[:, 2]
    assert resid.std() == pytest.approx(0.5, rel=0.03)


def test_noiseless_large_budget_recovers_the_sub_rewards(rng):
    task = ov.make_rrm_task(3, 2, sub_noise=0.0, task_noise=0.0, rng=rng)
    W = ov.fit_decomposed_reward(task, 300, rng, ridge=1e-9)
    np.testing.assert_allclose(W, task.weights, atol=1e-6)
    w = ov.fit_direct_reward(task, 300, rng, ridge=1e-9)
    X = ov.sample_tasks(task, 50, rng)
    np.testing.assert_allclose(ov.predict_direct(task, w, X), ov.task_reward(task, X), atol=1e-5)


def test_decomposed_reward_model_beats_direct_at_equal_budget():
    rng = np.random.default_rng(7)
    task = ov.make_rrm_task(5, 3, rng=rng)
    res = ov.rrm_experiment(task, [50, 100, 200, 400], rng, n_repeats=3, n_test=1000)
    assert (res.accuracy_decomposed > res.accuracy_direct).all(), res
    assert (res.nmse_decomposed < res.nmse_direct).all(), res
    assert res.accuracy_decomposed[-1] > 0.9  # and it gets good


def test_rrm_budget_split_and_seeding(rng):
    task = ov.make_rrm_task(3, 2, rng=rng)
    a = ov.fit_decomposed_reward(task, 10, np.random.default_rng(1))
    b = ov.fit_decomposed_reward(task, 10, np.random.default_rng(1))
    c = ov.fit_decomposed_reward(task, 10, np.random.default_rng(2))
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 1e-3
    with pytest.raises(ValueError, match=r"X must have shape \(n, m, d\) = \(n, 3, 2\)"):
        ov.task_reward(task, np.zeros((4, 2, 2)))
    with pytest.raises(ValueError, match="rng must be a numpy.random.Generator"):
        ov.sample_tasks(task, 3, 0)
    with pytest.raises(ValueError, match="ridge must be > 0"):
        ov.fit_direct_reward(task, 10, rng, ridge=0.0)


# --------------------------------------------------------------------------- #
# IDA                                                                         #
# --------------------------------------------------------------------------- #
def test_amplification_is_a_contraction(rng):
    r, M = ov.make_contraction(8, rng)
    for c in (0.0, 0.5, 0.95):
        for _ in range(20):
            x, y = rng.normal(size=8) * 5, rng.normal(size=8) * 5
            lhs = np.abs(ov.amplify(x, r, M, c) - ov.amplify(y, r, M, c)).max()
            assert lhs <= c * np.abs(x - y).max() + 1e-12
    x_star = ov.ida_fixed_point(r, M, 0.9)
    np.testing.assert_allclose(ov.amplify(x_star, r, M, 0.9), x_star, atol=1e-12)


def test_ida_without_distillation_error_converges_geometrically(rng):
    r, M = ov.make_contraction(6, rng)
    c = 0.7
    xs = ov.ida_iterate(r, M, c, np.zeros(6), 60, 0.0, rng)
    assert xs.shape == (61, 6)
    err = ov.fixed_point_errors(xs, ov.ida_fixed_point(r, M, c))
    assert err[-1] < 1e-8
    assert (err[1:] <= c * err[:-1] + 1e-12).all()


@pytest.mark.parametrize("kind", ["noise", "round", "bias"])
@pytest.mark.parametrize(("c", "eps"), [(0.5, 0.1), (0.9, 0.05), (0.99, 0.01)])
def test_ida_errors_stay_under_the_bound(rng, kind, c, eps):
    r, M = ov.make_contraction(10, rng)
    x0 = 10 * rng.normal(size=10)
    xs = ov.ida_iterate(r, M, c, x0, 80, eps, rng, kind=kind)
    x_star = ov.ida_fixed_point(r, M, c)
    err = ov.fixed_point_errors(xs, x_star)
    bound = ov.ida_error_bound(err[0], c, eps, 80)
    assert bound.shape == err.shape and bound[0] == err[0]
    assert (err <= bound + 1e-10).all(), (err - bound).max()
    # one-step form of the argument: e_{k+1} <= c e_k + eps
    assert (err[1:] <= c * err[:-1] + eps + 1e-10).all()


def test_bound_is_tight_for_the_biased_distiller(rng):
    """D(y) = y + eps with row-stochastic M: x_k - x* = eps (1 - c^k)/(1 - c) from x0 = x*."""
    r, M = ov.make_contraction(5, rng)
    c, eps = 0.8, 0.1
    x_star = ov.ida_fixed_point(r, M, c)
    xs = ov.ida_iterate(r, M, c, x_star, 30, eps, kind="bias")
    np.testing.assert_allclose(
        ov.fixed_point_errors(xs, x_star), ov.ida_error_bound(0.0, c, eps, 30), atol=1e-10
    )
    assert ov.ida_error_bound(0.0, c, eps, 2000)[-1] == pytest.approx(eps / (1 - c))


def test_ida_noise_order_and_seeding(rng):
    """The k-th round draws one rng.uniform(-eps, eps, n) after amplifying."""
    r, M = ov.make_contraction(4, rng)
    c, eps, x0 = 0.6, 0.2, np.ones(4)
    xs = ov.ida_iterate(r, M, c, x0, 3, eps, np.random.default_rng(5))
    g = np.random.default_rng(5)
    x = x0
    for k in range(3):
        x = r + c * M @ x + g.uniform(-eps, eps, 4)
        np.testing.assert_allclose(xs[k + 1], x, atol=1e-14)
    other = ov.ida_iterate(r, M, c, x0, 3, eps, np.random.default_rng(6))
    assert np.abs(other - xs).max() > 1e-4


def test_round_distillation_error_is_at_most_eps(rng):
    y = rng.normal(size=1000) * 3
    for eps in (0.01, 0.3):
        d = ov.distill(y, eps, kind="round")
        assert np.abs(d - y).max() <= eps + 1e-12
        np.testing.assert_allclose(d / (2 * eps), np.round(d / (2 * eps)), atol=1e-9)


def test_ida_input_validation(rng):
    r, M = ov.make_contraction(3, rng)
    with pytest.raises(ValueError, match=r"c must lie in \[0, 1\)"):
        ov.ida_iterate(r, M, 1.0, np.zeros(3), 5, 0.1, rng)
    with pytest.raises(ValueError, match="row 1 sums to 2"):
        ov.ida_iterate(r, M * np.array([[1], [2], [1]]), 0.5, np.zeros(3), 5, 0.1, rng)
    with pytest.raises(ValueError, match=r"M must have shape \(n, n\) = \(3, 3\)"):
        ov.amplify(np.zeros(3), r, M[:2], 0.5)
    with pytest.raises(ValueError, match=r"x0 must have shape \(3,\)"):
        ov.ida_iterate(r, M, 0.5, np.zeros(4), 5, 0.1, rng)
    with pytest.raises(ValueError, match="eps must be >= 0"):
        ov.ida_iterate(r, M, 0.5, np.zeros(3), 5, -0.1, rng)
    with pytest.raises(ValueError, match="rng must be"):
        ov.ida_iterate(r, M, 0.5, np.zeros(3), 5, 0.1, None)


# --------------------------------------------------------------------------- #
# Debate                                                                      #
# --------------------------------------------------------------------------- #
def test_exact_debate_error_matches_a_direct_binomial_sum():
    q = 0.3
    for T in range(1, 12):
        direct = sum(stats.binom.pmf(k, T, q) for k in range(T + 1) if 2 * k >= T)
        assert ov.debate_error_exact([T], q)[0] == pytest.approx(direct, abs=1e-14)
    assert ov.debate_error_exact([1], q)[0] == pytest.approx(q)
    assert ov.debate_error_exact([2], q)[0] == pytest.approx(1 - (1 - q) ** 2)  # a tie loses


@pytest.mark.parametrize("q", [0.1, 0.25, 0.4])
def test_simulated_debate_error_matches_exact_and_stays_under_the_bounds(q):
    rng = np.random.default_rng(11)
    T = np.arange(1, 31)
    n = 20_000
    sim = ov.debate_error_rate(T, q, n, rng)
    exact = ov.debate_error_exact(T, q)
    se = np.sqrt(exact * (1 - exact) / n)
    assert (np.abs(sim - exact) <= 4.5 * se + 1e-4).all(), np.abs(sim - exact) / (se + 1e-12)
    hoeff, chern = ov.hoeffding_bound(T, q), ov.chernoff_bound(T, q)
    assert (exact <= chern + 1e-15).all() and (chern <= hoeff + 1e-15).all()
    assert (sim <= hoeff + 4.5 * se + 1e-4).all()


def test_debate_error_decays_exponentially():
    q = 0.2
    T = np.arange(1, 200, 2)
    exact = ov.debate_error_exact(T, q)
    slope = np.polyfit(T[20:], np.log(exact[20:]), 1)[0]
    # the exact exponent is -KL(1/2 || q) = log(2 sqrt(q (1 - q)))
    assert slope == pytest.approx(0.5 * np.log(4 * q * (1 - q)), rel=0.05)
    assert (np.diff(exact) < 0).all()


def test_spot_checks_err_with_probability_one_minus_p_to_the_T():
    rng = np.random.default_rng(3)
    T = np.arange(1, 15)
    sim = ov.spot_check_error_rate(T, 0.3, 40_000, rng)
    exact = 0.7**T
    assert np.abs(sim - exact).max() < 4.5 * np.sqrt(0.21 / 40_000)


def test_debate_seeding_and_game_value():
    a = ov.debate_error_rate([3, 5], 0.3, 500, np.random.default_rng(1))
    b = ov.debate_error_rate([3, 5], 0.3, 500, np.random.default_rng(1))
    c = ov.debate_error_rate([3, 5], 0.3, 500, np.random.default_rng(2))
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 0
    v = ov.debate_game_value([1, 9], 0.3)
    np.testing.assert_allclose(v, 1 - 2 * ov.debate_error_exact([1, 9], 0.3))
    assert v[1] > v[0] > 0
    assert ov.debate_error_rate([4], 0.0, 10, np.random.default_rng(0))[0] == 0.0


def test_debate_input_validation():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="positive integers"):
        ov.debate_error_rate([0, 3], 0.2, 10, rng)
    with pytest.raises(ValueError, match="positive integers"):
        ov.debate_error_rate([1.5], 0.2, 10, rng)
    with pytest.raises(ValueError, match=r"q must lie in \[0, 1\]"):
        ov.debate_error_rate([3], 1.2, 10, rng)
    with pytest.raises(ValueError, match=r"q must lie in \[0, 1/2\)"):
        ov.hoeffding_bound([3], 0.5)
