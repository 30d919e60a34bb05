"""course_lib.feature_matching: hand-computed counts, conventions, sampling, errors."""

import numpy as np
import pytest

from course_lib import feature_matching as fm
from course_lib import mdp


def test_hand_computed_example():
    # 3 states, 2 actions, K = 2; phi[s, a] = (s, a)
    phi = np.stack(np.meshgrid(np.arange(3), np.arange(2), indexing="ij"), axis=-1)
    states = np.array([[0, 1, 2], [2, 2, 0]])
    actions = np.array([[1, 0, 1], [0, 1, 1]])
    # trajectory 1: (0,1) + .5 (1,0) + .25 (2,1) = (1.0, 1.25)
    # trajectory 2: (2,0) + .5 (2,1) + .25 (0,1) = (3.0, 0.75)
    mu = fm.feature_expectations(states, actions, phi, 0.5)
    np.testing.assert_allclose(mu, [2.0, 1.0], err_msg="mean of the two discounted sums")
    assert mu.dtype == np.float64 and mu.shape == (2,)


@pytest.mark.parametrize("gamma", [0.0, 0.5, 0.9, 1.0])
def test_discount_convention_and_single_trajectory(gamma, rng):
    phi = rng.normal(size=(4, 2, 3))
    s, a = rng.integers(4, size=7), rng.integers(2, size=7)
    expected = sum(gamma**t * phi[s[t], a[t]] for t in range(7))
    np.testing.assert_allclose(fm.feature_expectations(s, a, phi, gamma), expected, atol=1e-12)
    np.testing.assert_allclose(
        fm.feature_expectations(s[None], a[None], phi, gamma),
        expected,
        atol=1e-12,
        err_msg="(T,) and (1, T) must agree",
    )


def test_state_features_are_broadcast_over_actions(rng):
    phi_s = rng.normal(size=(5, 2))
    states, actions = rng.integers(5, size=(3, 6)), rng.integers(4, size=(3, 6))
    phi_sa = np.repeat(phi_s[:, None, :], 4, axis=1)
    np.testing.assert_allclose(
        fm.feature_expectations(states, actions, phi_s, 0.9),
        fm.feature_expectations(states, actions, phi_sa, 0.9),
    )
    x = rng.random((5, 4))
    np.testing.assert_allclose(
        fm.policy_feature_expectations(x, phi_s), fm.policy_feature_expectations(x, phi_sa)
    )


def test_policy_feature_expectations_give_the_return(random_mdp, rng):
    """theta . mu(pi) = sum x R for R = phi @ theta (linearity of the return in x)."""
    M = random_mdp(6, 3, gamma=0.9)
    phi, theta = rng.normal(size=(6, 3, 4)), rng.normal(size=4)
    pi = rng.dirichlet(np.ones(3), size=6)
    x = mdp.occupancy_measure(M.P, pi, M.rho0, M.gamma)
    mu = fm.policy_feature_expectations(x, phi)
    assert theta @ mu == pytest.approx(
        mdp.policy_return(M.P, phi @ theta, pi, M.rho0, M.gamma), rel=1e-10
    )
    x_t = mdp.finite_horizon_occupancy(M.P, pi, M.rho0, 5, M.gamma)  # (T, S, A)
    np.testing.assert_allclose(
        fm.policy_feature_expectations(x_t, phi),
        fm.policy_feature_expectations(x_t.sum(0), phi),
        atol=1e-12,
    )


def test_empirical_counts_converge_to_the_policy_expectation(random_mdp, rng):
    M = random_mdp(5, 2, gamma=0.8, seed=3)
    phi = rng.normal(size=(5, 2, 3))
    pi = rng.dirichlet(np.ones(2), size=5)
    states, actions = mdp.sample_trajectories(M.P, pi, M.rho0, 4000, 12, rng)
    mu_hat = fm.feature_expectations(states, actions, phi, 0.8)
    mu = fm.policy_feature_expectations(mdp.finite_horizon_occupancy(M.P, pi, M.rho0, 12, 0.8), phi)
    np.testing.assert_allclose(mu_hat, mu, atol=0.1, err_msg="Monte-Carlo estimate of mu(pi)")


def test_inputs_are_not_mutated(rng):
    phi = rng.normal(size=(4, 2, 3))
    states, actions = rng.integers(4, size=(2, 5)), rng.integers(2, size=(2, 5))
    x = rng.random((4, 2))
    copies = [a.copy() for a in (phi, states, actions, x)]
    fm.feature_expectations(states, actions, phi, 0.9)
    fm.policy_feature_expectations(x, phi)
    for before, after in zip(copies, (phi, states, actions, x), strict=True):
        np.testing.assert_array_equal(before, after)


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda phi: fm.feature_expectations([[0, 1]], [[0]], phi, 0.9), "must both have shape"),
        (lambda phi: fm.feature_expectations([[0.0, 1.0]], [[0, 0]], phi, 0.9), "integer"),
        (lambda phi: fm.feature_expectations([[0, 9]], [[0, 0]], phi, 0.9), r"states must lie"),
        (lambda phi: fm.feature_expectations([[0, 1]], [[0, 5]], phi, 0.9), r"actions must lie"),
        (lambda phi: fm.feature_expectations([[0, 1]], [[0, 1]], phi, 1.5), "gamma"),
        (lambda phi: fm.feature_expectations([[0, 1]], [[0, 1]], phi[..., 0, 0], 0.9), "phi"),
        (lambda phi: fm.policy_feature_expectations(np.ones(4), phi), "x must have shape"),
        (lambda phi: fm.policy_feature_expectations(np.ones((3, 2)), phi), "phi must have shape"),
    ],
)
def test_bad_inputs_are_rejected_with_messages(call, match, rng):
    phi = rng.normal(size=(4, 2, 3))
    with pytest.raises(ValueError, match=match):
        call(phi)
