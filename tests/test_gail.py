"""course_lib.gail: discriminator, reward proxy, divergences, policy step, training loop."""

import numpy as np
import pytest
from scipy.spatial.distance import jensenshannon

from course_lib import gail, maxent, mdp
from course_lib.envs import gridworld


@pytest.fixture(scope="module")
def grid():
    rewards = np.zeros((5, 5))
    rewards[4, 4], rewards[2, 2] = 1.0, -1.0
    return gridworld.make_gridworld(5, 5, rewards=rewards, slip=0.1, start=(0, 0)).mdp


def random_occupancies(seed, S=6, A=3):
    """Two positive ``(S, A)`` measures with different total masses."""
    rng = np.random.default_rng(seed)
    return (rng.random((S, A)) + 0.5) * 3, (rng.random((S, A)) + 0.5) * 0.2


# --------------------------------------------------------------------------- #
# Reward proxy (2.5)                                                          #
# --------------------------------------------------------------------------- #
def test_reward_is_minus_log_one_minus_d():
    w = np.linspace(-15, 15, 31).reshape(31, 1)  # the naive formula is still accurate here
    D = 1 / (1 + np.exp(-w))
    np.testing.assert_allclose(gail.gail_reward(w), -np.log1p(-D), rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(gail.discriminator_probability(w), D, rtol=1e-12)


def test_reward_is_stable_for_extreme_logits():
    w = np.array([[1000.0, 40.0, -40.0, -1000.0]])
    r = gail.gail_reward(w)
    assert np.all(np.isfinite(r)) and np.all(r >= 0)
    assert r[0, 0] == 1000.0 and r[0, 1] == pytest.approx(40.0)
    assert r[0, 2] == pytest.approx(np.exp(-40.0), rel=1e-12)


# --------------------------------------------------------------------------- #
# Discriminator (2.2)-(2.4)                                                   #
# --------------------------------------------------------------------------- #
def test_step_is_a_gradient_step_on_the_loss():
    x_E, x_pi = random_occupancies(0)
    w = np.random.default_rng(1).normal(size=(6, 3))
    lr = 1e-3
    eps = 1e-6
    fd = np.zeros_like(w)
    for idx in np.ndindex(w.shape):
        e = np.zeros_like(w)
        e[idx] = eps
        fd[idx] = (
            gail.discriminator_loss(w + e, x_E, x_pi) - gail.discriminator_loss(w - e, x_E, x_pi)
        ) / (2 * eps)
    np.testing.assert_allclose(gail.discriminator_step(w, x_E, x_pi, lr), w - lr * fd, atol=1e-12)


def test_occupancies_are_normalised_so_their_masses_do_not_matter():
    x_E, x_pi = random_occupancies(2)
    w = np.random.default_rng(3).normal(size=(6, 3))
    np.testing.assert_allclose(
        gail.discriminator_step(w, x_E, x_pi, 5.0),
        gail.discriminator_step(w, 7 * x_E, 0.1 * x_pi, 5.0),
        atol=1e-12,
    )


def test_fitting_reaches_the_optimal_discriminator_and_the_js_identity():
    x_E, x_pi = random_occupancies(4)
    w = gail.fit_discriminator(x_E, x_pi, lr=50.0, n_steps=4000)
    D_star = gail.optimal_discriminator(x_E, x_pi)
    np.testing.assert_allclose(gail.discriminator_probability(w), D_star, atol=1e-6)
    js = gail.occupancy_divergence(x_E, x_pi).js
    # at D*, the loss is log 4 - 2 JS(p_E || p_pi) (Goodfellow et al. 2014, Theorem 1)
    assert gail.discriminator_loss(w, x_E, x_pi) == pytest.approx(np.log(4) - 2 * js, abs=1e-9)


def test_expert_label_is_one():
    """Where the expert is more frequent than the policy, D > 1/2 and the reward > log 2."""
    x_E, x_pi = random_occupancies(5)
    w = gail.fit_discriminator(x_E, x_pi, lr=20.0, n_steps=200)
    p, q = x_E / x_E.sum(), x_pi / x_pi.sum()
    clear = np.abs(p - q) > 0.01
    D = gail.discriminator_probability(w)
    np.testing.assert_array_equal((D > 0.5)[clear], (p > q)[clear])
    np.testing.assert_array_equal((gail.gail_reward(w) > np.log(2))[clear], (p > q)[clear])


# --------------------------------------------------------------------------- #
# Occupancy matching (2.1)                                                    #
# --------------------------------------------------------------------------- #
def test_divergences_against_scipy_and_limits():
    x_E, x_pi = random_occupancies(6)
    gap = gail.occupancy_divergence(x_E, x_pi)
    assert gap.js == pytest.approx(jensenshannon(x_E.ravel(), x_pi.ravel()) ** 2, rel=1e-9)
    p, q = x_E / x_E.sum(), x_pi / x_pi.sum()
    assert gap.tv == pytest.approx(0.5 * np.abs(p - q).sum())
    same = gail.occupancy_divergence(x_E, 3 * x_E)
    assert same.js == pytest.approx(0, abs=1e-15) and same.tv == pytest.approx(0, abs=1e-15)
    disjoint = gail.occupancy_divergence(np.array([[1.0, 0.0]]), np.array([[0.0, 2.0]]))
    assert disjoint.js == pytest.approx(np.log(2)) and disjoint.tv == pytest.approx(1.0)


def test_empirical_occupancy_estimates_the_normalised_occupancy(grid):
    pi = np.random.default_rng(7).dirichlet(np.ones(4), 25)
    x = mdp.occupancy_measure(grid.P, pi, grid.rho0, 0.9)
    s, a = mdp.sample_trajectories(grid.P, pi, grid.rho0, 4000, 80, np.random.default_rng(8))
    x_hat = gail.empirical_occupancy(s, a, 25, 4, 0.9)
    assert x_hat.sum() == pytest.approx(1.0)
    assert gail.occupancy_divergence(x, x_hat).tv < 0.03


def test_bad_occupancies_are_named():
    with pytest.raises(ValueError, match="x_pi"):
        gail.discriminator_step(np.zeros((2, 2)), np.ones((2, 2)), -np.ones((2, 2)), 1.0)
    with pytest.raises(ValueError, match="zero total mass"):
        gail.occupancy_divergence(np.zeros((2, 2)), np.ones((2, 2)))
    with pytest.raises(ValueError, match="logits"):
        gail.gail_reward(np.array([[np.nan]]))


# --------------------------------------------------------------------------- #
# Policy step (2.6)                                                           #
# --------------------------------------------------------------------------- #
@pytest.mark.parametrize("step_size", [1.0, 0.3])
def test_policy_steps_converge_to_the_soft_optimal_policy(grid, step_size):
    """Iterated on a fixed reward, the step's fixed point is soft value iteration's policy."""
    tau, pi = 0.5, mdp.uniform_policy(25, 4)
    for _ in range(300 if step_size < 1 else 60):
        pi = gail.policy_step(grid.P, grid.R, 0.9, pi, entropy=tau, step_size=step_size)
    _, _, pi_soft = maxent.soft_value_iteration(grid.P, grid.R, 0.9, temperature=tau, tol=1e-12)
    np.testing.assert_allclose(pi, pi_soft, atol=1e-6)


def test_policy_step_improves_the_regularised_return(grid):
    tau = 0.3
    pi = np.random.default_rng(9).dirichlet(np.ones(4), 25)

    def soft_return(pi):
        return grid.rho0 @ mdp.policy_evaluation(grid.P, grid.R - tau * np.log(pi), 0.9, pi)

    new = gail.policy_step(grid.P, grid.R, 0.9, pi, entropy=tau, step_size=0.5)
    np.testing.assert_allclose(new.sum(axis=1), 1.0)
    assert new.min() > 0 and soft_return(new) > soft_return(pi)


# --------------------------------------------------------------------------- #
# The loop                                                                    #
# --------------------------------------------------------------------------- #
def test_gail_matches_the_expert_occupancy(grid):
    _, pi_E = mdp.value_iteration(grid.P, grid.R, 0.9)
    x_E = mdp.occupancy_measure(grid.P, pi_E, grid.rho0, 0.9)
    res = gail.gail(grid.P, grid.rho0, 0.9, x_E, n_iter=60)
    start = gail.occupancy_divergence(
        x_E, mdp.occupancy_measure(grid.P, mdp.uniform_policy(25, 4), grid.rho0, 0.9)
    )
    end = gail.occupancy_divergence(x_E, res.x)
    assert end.tv < 0.05 and end.js < 0.01 * start.js, (start, end)
    np.testing.assert_allclose(res.x, mdp.occupancy_measure(grid.P, res.pi, grid.rho0, 0.9))
    assert res.history.tv[-1] == pytest.approx(end.tv)
    again = gail.gail(grid.P, grid.rho0, 0.9, x_E, n_iter=60)
    np.testing.assert_array_equal(again.pi, res.pi)


def test_gail_from_sampled_demonstrations_gets_close(grid):
    _, pi_E = mdp.value_iteration(grid.P, grid.R, 0.9)
    x_E = mdp.occupancy_measure(grid.P, pi_E, grid.rho0, 0.9)
    s, a = mdp.sample_trajectories(grid.P, pi_E, grid.rho0, 200, 60, np.random.default_rng(10))
    res = gail.gail(grid.P, grid.rho0, 0.9, gail.empirical_occupancy(s, a, 25, 4, 0.9), n_iter=60)
    assert gail.occupancy_divergence(x_E, res.x).tv < 0.1
