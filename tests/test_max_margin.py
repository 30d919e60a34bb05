"""course_lib.max_margin: the returned weights separate the expert by the reported margin."""

import warnings

import numpy as np
import pytest
import scipy.sparse as sp

from course_lib import feature_matching as fm
from course_lib import max_margin, mdp

GAMMAS = [0.0, 0.5, 0.9, 0.99]


def problem(random_mdp, seed, gamma, S=8, A=3, K=4):
    """A random MDP, random features, a unit reward direction and its optimal policy's mu."""
    M = random_mdp(S, A, gamma=gamma, seed=seed)
    rng = np.random.default_rng(seed)
    phi = rng.normal(size=(S, A, K))
    u = rng.normal(size=K)
    u /= np.linalg.norm(u)
    _, pi_star = mdp.value_iteration(M.P, phi @ u, gamma)
    mu_star = mu_of(M, pi_star, phi)
    return M, phi, u, mu_star


def mu_of(M, pi, phi):
    return fm.policy_feature_expectations(mdp.occupancy_measure(M.P, pi, M.rho0, M.gamma), phi)


def check_separation(res, M, phi, mu_E):
    """The contract: ||theta|| <= 1 and theta separates mu_E by `margin` from every policy."""
    assert np.linalg.norm(res.theta) <= 1 + 1e-12
    found = (mu_E - res.mus) @ res.theta
    assert res.margin == pytest.approx(found.min(), abs=1e-6), "margin != min over found policies"
    assert (found >= res.margin - 1e-6).all()
    _, pi_hat = mdp.value_iteration(M.P, phi @ res.theta, M.gamma)
    oracle = res.theta @ (mu_E - mu_of(M, pi_hat, phi))
    assert oracle >= res.margin - 1e-6, (
        f"the optimal policy of phi @ theta beats the expert: margin {oracle:.3g} < "
        f"reported {res.margin:.3g}"
    )
    for pi, mu in zip(res.policies, res.mus, strict=True):
        np.testing.assert_allclose(mu_of(M, pi, phi), mu, atol=1e-9)


@pytest.mark.parametrize("gamma", GAMMAS)
def test_separable_expert_recovers_the_reward_direction(random_mdp, gamma):
    """mu_E = mu(pi*) + delta u is separated best by theta = u, with margin delta."""
    M, phi, u, mu_star = problem(random_mdp, seed=1, gamma=gamma)
    delta = 0.2 / (1 - gamma)
    res = max_margin.max_margin_irl(M.P, phi, M.rho0, mu_star + delta * u, gamma)
    assert res.converged and res.separable
    assert res.margin == pytest.approx(delta, rel=1e-5)
    np.testing.assert_allclose(res.theta, u, atol=1e-4, err_msg="max-margin theta != u")
    check_separation(res, M, phi, mu_star + delta * u)
    _, pi = mdp.value_iteration(M.P, phi @ res.theta, gamma)
    evd = mdp.expected_value_difference(M.P, phi @ u, pi, M.rho0, gamma)
    assert abs(evd) < 1e-6, f"EVD of the learned reward's optimal policy is {evd:.3g}"


@pytest.mark.parametrize("gamma", [0.5, 0.9, 0.99])
def test_expert_attained_by_a_policy_gives_zero_margin_and_an_explaining_theta(random_mdp, gamma):
    M, phi, u, mu_star = problem(random_mdp, seed=2, gamma=gamma)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = max_margin.max_margin_irl(M.P, phi, M.rho0, mu_star, gamma)
    assert res.converged and not res.separable
    assert abs(res.margin) <= 1e-6
    check_separation(res, M, phi, mu_star)
    # margin 0 against every policy: the expert is optimal for the returned theta
    _, pi = mdp.value_iteration(M.P, phi @ res.theta, gamma)
    assert np.linalg.norm(res.theta) > 0.5, "theta collapsed to zero"
    np.testing.assert_allclose(mu_of(M, pi, phi), mu_star, atol=1e-6 / (1 - gamma))


def test_expert_inside_the_hull_is_handled_without_warnings(random_mdp):
    M, phi, u, mu_star = problem(random_mdp, seed=3, gamma=0.9)
    mu_uniform = mu_of(M, mdp.uniform_policy(8, 3), phi)
    mu_E = 0.5 * mu_uniform + 0.5 * mu_star  # a mixture: strictly achievable
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = max_margin.max_margin_irl(M.P, phi, M.rho0, mu_E, 0.9)
    assert not res.separable and res.margin <= 1e-6
    check_separation(res, M, phi, mu_E)


@pytest.mark.parametrize("gamma", GAMMAS)
def test_margin_histories_bracket_the_optimum(random_mdp, gamma):
    M, phi, u, mu_star = problem(random_mdp, seed=4, gamma=gamma, K=3)
    rng = np.random.default_rng(4)
    mu_E = mu_star + rng.normal(size=3) / (1 - gamma)  # an arbitrary, noisy expert
    res = max_margin.max_margin_irl(M.P, phi, M.rho0, mu_E, gamma)
    assert res.converged
    assert len(res.policies) == len(res.margins) + 1 == len(res.mus)
    np.testing.assert_array_equal(res.policies[0], mdp.uniform_policy(8, 3))
    assert (np.diff(res.margins) <= 1e-7).all(), "master margins must not increase"
    assert (res.oracle_margins <= res.margins + 1e-7).all(), "oracle margin above the master's"
    assert res.margin == pytest.approx(res.oracle_margins.max(), abs=1e-6)
    assert res.margin >= res.margins[-1] - 1e-6
    check_separation(res, M, phi, mu_E)


def test_sparse_equals_dense_and_inputs_are_not_mutated(random_mdp):
    M, phi, u, mu_star = problem(random_mdp, seed=5, gamma=0.9)
    P, mu_E = np.array(M.P), mu_star + 0.5 * u
    copies = [a.copy() for a in (P, phi, mu_E)]
    dense = max_margin.max_margin_irl(P, phi, M.rho0, mu_E, 0.9)
    Ps = sp.csr_matrix(P.reshape(8 * 3, 8))
    sparse = max_margin.max_margin_irl(Ps, phi, M.rho0, mu_E, 0.9)
    np.testing.assert_allclose(sparse.theta, dense.theta, atol=1e-6)
    assert sparse.margin == pytest.approx(dense.margin, abs=1e-8)
    for before, after in zip(copies, (P, phi, mu_E), strict=True):
        np.testing.assert_array_equal(before, after)


def test_max_iter_caps_the_loop(random_mdp):
    M, phi, u, mu_star = problem(random_mdp, seed=6, gamma=0.9)
    mu_E = mu_star + np.random.default_rng(6).normal(size=4) * 10
    res = max_margin.max_margin_irl(M.P, phi, M.rho0, mu_E, 0.9, max_iter=1)
    assert len(res.margins) == 1 and len(res.policies) == 2
    check_separation(res, M, phi, mu_E)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(mu_E=np.ones(3)), "mu_E must"),
        (dict(gamma=1.0), "gamma"),
        (dict(phi=np.ones((7, 3, 4))), "phi must have shape"),
        (dict(rho0=np.ones(8)), "rho0 sums"),
        (dict(max_iter=0), "max_iter"),
    ],
)
def test_bad_inputs_are_rejected_with_messages(random_mdp, kwargs, match):
    M, phi, u, mu_star = problem(random_mdp, seed=7, gamma=0.9)
    args = dict(P=M.P, phi=phi, rho0=M.rho0, mu_E=mu_star, gamma=0.9) | kwargs
    extra = {k: args.pop(k) for k in ("max_iter",) if k in args}
    with pytest.raises(ValueError, match=match):
        max_margin.max_margin_irl(*args.values(), **extra)
