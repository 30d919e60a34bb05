"""Properties of course_lib.mdp on small random MDPs, dense and sparse, plus closed forms."""

import numpy as np
import pytest
import scipy.sparse as sp

from course_lib import grading, mdp


def sparse_P(M):
    return sp.csr_matrix(M.P.reshape(M.n_states * M.n_actions, M.n_states))


def test_value_iteration_is_a_bellman_fixed_point(small_mdp):
    M = small_mdp
    V, pi = mdp.value_iteration(M.P, M.R, M.gamma, tol=1e-10)
    assert grading.bellman_optimality_message(M.P, M.R, M.gamma, V, atol=1e-8) is None
    assert grading.distribution_message(pi, "pi") is None
    np.testing.assert_allclose(mdp.policy_evaluation(M.P, M.R, M.gamma, pi), V, atol=1e-8)


def test_value_iteration_meets_its_tolerance(small_mdp):
    M = small_mdp
    V_exact, _ = mdp.policy_iteration(M.P, M.R, M.gamma)
    V, _ = mdp.value_iteration(M.P, M.R, M.gamma, tol=1e-6)
    assert np.abs(V - V_exact).max() <= 1e-6


def test_policy_iteration_agrees_with_value_iteration(small_mdp):
    M = small_mdp
    V_pi, pi_pi = mdp.policy_iteration(M.P, M.R, M.gamma)
    V_vi, _ = mdp.value_iteration(M.P, M.R, M.gamma, tol=1e-10)
    np.testing.assert_allclose(V_pi, V_vi, atol=1e-8)
    # the policy is optimal: it attains the max in every state
    Q = mdp.bellman_backup(M.P, M.R, M.gamma, V_pi)
    np.testing.assert_allclose((pi_pi * Q).sum(1), Q.max(1), atol=1e-10)


def test_policy_evaluation_solves_the_bellman_expectation_equation(small_mdp, rng):
    M = small_mdp
    pi = grading.random_policy(rng, M.n_states, M.n_actions)
    V = mdp.policy_evaluation(M.P, M.R, M.gamma, pi)
    assert grading.policy_evaluation_message(M.P, M.R, M.gamma, pi, V, atol=1e-9) is None
    # terminal states are absorbing with zero reward: their value is zero
    np.testing.assert_allclose(V[M.terminal], 0.0, atol=1e-12)


def test_occupancy_flow_mass_and_linearity_of_return(small_mdp, rng):
    M = small_mdp
    pi = grading.random_policy(rng, M.n_states, M.n_actions)
    x = mdp.occupancy_measure(M.P, pi, M.rho0, M.gamma)
    assert grading.flow_conservation_message(M.P, x, M.rho0, M.gamma, atol=1e-9) is None
    assert x.sum() == pytest.approx(1 / (1 - M.gamma), rel=1e-9)
    assert (x * M.R).sum() == pytest.approx(
        mdp.policy_return(M.P, M.R, pi, M.rho0, M.gamma), rel=1e-9, abs=1e-9
    )
    assert (x >= -1e-12).all()


def test_finite_horizon_occupancy_mass_and_limit(small_mdp, rng):
    M = small_mdp
    pi = grading.random_policy(rng, M.n_states, M.n_actions)
    x = mdp.finite_horizon_occupancy(M.P, pi, M.rho0, 40, gamma=M.gamma)
    np.testing.assert_allclose(x.sum(axis=(1, 2)), M.gamma ** np.arange(40), atol=1e-12)
    if M.gamma <= 0.5:  # 40 steps are plenty for the discounted sum to converge
        np.testing.assert_allclose(
            x.sum(0), mdp.occupancy_measure(M.P, pi, M.rho0, M.gamma), atol=1e-10
        )


def test_time_varying_policy_is_used_step_by_step(small_mdp, rng):
    M = small_mdp
    pis = np.stack([grading.random_policy(rng, M.n_states, M.n_actions) for _ in range(3)])
    x = mdp.finite_horizon_occupancy(M.P, pis, M.rho0, 3, gamma=1.0)
    np.testing.assert_allclose(x[0], M.rho0[:, None] * pis[0])
    d1 = mdp.push_forward(M.P, x[0])
    np.testing.assert_allclose(x[1], d1[:, None] * pis[1])


@pytest.mark.parametrize("fn", ["value_iteration", "policy_iteration"])
def test_sparse_equals_dense_planning(small_mdp, fn):
    M = small_mdp
    dense = getattr(mdp, fn)(M.P, M.R, M.gamma)
    sparse = getattr(mdp, fn)(sparse_P(M), M.R, M.gamma)
    np.testing.assert_allclose(sparse[0], dense[0], atol=1e-9)
    np.testing.assert_array_equal(sparse[1], dense[1])


def test_sparse_equals_dense_evaluation_and_occupancy(small_mdp, rng):
    M = small_mdp
    pi = grading.random_policy(rng, M.n_states, M.n_actions)
    Ps = sparse_P(M)
    np.testing.assert_allclose(
        mdp.policy_evaluation(Ps, M.R, M.gamma, pi),
        mdp.policy_evaluation(M.P, M.R, M.gamma, pi),
        atol=1e-10,
    )
    np.testing.assert_allclose(
        mdp.occupancy_measure(Ps, pi, M.rho0, M.gamma),
        mdp.occupancy_measure(M.P, pi, M.rho0, M.gamma),
        atol=1e-10,
    )
    np.testing.assert_allclose(
        mdp.finite_horizon_occupancy(Ps, pi, M.rho0, 5, M.gamma),
        mdp.finite_horizon_occupancy(M.P, pi, M.rho0, 5, M.gamma),
        atol=1e-12,
    )


def test_closed_form_two_state_chain():
    # state 0 --(reward 1)--> state 1 (absorbing, reward 0); one action
    P = np.array([[[0.0, 1.0]], [[0.0, 1.0]]])
    R = np.array([[1.0], [0.0]])
    V, _ = mdp.value_iteration(P, R, 0.9)
    np.testing.assert_allclose(V, [1.0, 0.0], atol=1e-8)
    # a self-loop with reward 1 is worth 1 / (1 - gamma)
    P_loop = np.array([[[1.0]]])
    for gamma in (0.0, 0.5, 0.9, 0.99):
        V, _ = mdp.value_iteration(P_loop, np.ones((1, 1)), gamma, tol=1e-10)
        assert V[0] == pytest.approx(1 / (1 - gamma), rel=1e-8)
        assert mdp.policy_evaluation(P_loop, np.ones((1, 1)), gamma, np.ones((1, 1)))[
            0
        ] == pytest.approx(1 / (1 - gamma))


def test_gamma_zero_is_greedy_in_immediate_reward(rng):
    M = grading.random_mdp(5, gamma=0.0)
    V, pi = mdp.value_iteration(M.P, M.R, 0.0)
    np.testing.assert_allclose(V, M.R.max(1))
    np.testing.assert_array_equal(pi.argmax(1), M.R.argmax(1))


def test_evd_is_zero_for_the_optimal_policy_and_positive_otherwise(small_mdp):
    M = small_mdp
    _, pi_star = mdp.value_iteration(M.P, M.R, M.gamma)
    assert mdp.expected_value_difference(M.P, M.R, pi_star, M.rho0, M.gamma) == pytest.approx(
        0.0, abs=1e-6
    )
    worst = mdp.greedy_policy(
        -mdp.bellman_backup(M.P, M.R, M.gamma, mdp.value_iteration(M.P, M.R, M.gamma)[0])
    )
    evd = mdp.expected_value_difference(M.P, M.R, worst, M.rho0, M.gamma, pi_expert=pi_star)
    assert evd > 0


def test_inputs_are_not_mutated(small_mdp, rng):
    M = small_mdp
    P, R, rho0 = np.array(M.P), np.array(M.R), np.array(M.rho0)
    pi = grading.random_policy(rng, M.n_states, M.n_actions)
    copies = [a.copy() for a in (P, R, rho0, pi)]
    mdp.value_iteration(P, R, M.gamma)
    mdp.policy_evaluation(P, R, M.gamma, pi)
    mdp.occupancy_measure(P, pi, rho0, M.gamma)
    mdp.sample_trajectories(P, pi, rho0, 3, 4, rng)
    for before, after in zip(copies, (P, R, rho0, pi), strict=True):
        np.testing.assert_array_equal(before, after)


def test_sampling_is_seeded_and_matches_the_occupancy(small_mdp):
    M = small_mdp
    pi = grading.random_policy(0, M.n_states, M.n_actions)
    a = mdp.sample_trajectories(M.P, pi, M.rho0, 5, 6, np.random.default_rng(1))
    b = mdp.sample_trajectories(M.P, pi, M.rho0, 5, 6, np.random.default_rng(1))
    c = mdp.sample_trajectories(M.P, pi, M.rho0, 5, 6, np.random.default_rng(2))
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert not (np.array_equal(a[0], c[0]) and np.array_equal(a[1], c[1]))
    # empirical visitation frequencies at t = 0..2 match the finite-horizon occupancy
    states, actions = mdp.sample_trajectories(M.P, pi, M.rho0, 20_000, 3, np.random.default_rng(3))
    x = mdp.finite_horizon_occupancy(M.P, pi, M.rho0, 3, gamma=1.0)
    for t in range(3):
        counts = np.zeros((M.n_states, M.n_actions))
        np.add.at(counts, (states[:, t], actions[:, t]), 1)
        # 5 standard errors of a frequency estimated from 20,000 samples
        assert np.abs(counts / 20_000 - x[t]).max() < 5 * np.sqrt(0.25 / 20_000)


def test_sparse_sampling_equals_dense_sampling(small_mdp):
    M = small_mdp
    pi = grading.random_policy(0, M.n_states, M.n_actions)
    dense = mdp.sample_trajectories(M.P, pi, M.rho0, 50, 8, np.random.default_rng(4))
    sparse = mdp.sample_trajectories(sparse_P(M), pi, M.rho0, 50, 8, np.random.default_rng(4))
    # both samplers consume the generator identically and invert the same CDF
    np.testing.assert_array_equal(dense[0], sparse[0])
    np.testing.assert_array_equal(dense[1], sparse[1])


def test_bad_inputs_are_rejected_with_messages():
    M = grading.random_mdp(0)
    with pytest.raises(ValueError, match=r"shape \(S, A, S\)"):
        mdp.value_iteration(M.P[:, :, :3], M.R, 0.9)
    bad = np.array(M.P)
    bad[2, 1, 0] += 0.5
    with pytest.raises(ValueError, match=r"P\[2, 1, :\] sums to"):
        mdp.value_iteration(bad, M.R, 0.9)
    with pytest.raises(ValueError, match="gamma must lie in"):
        mdp.policy_evaluation(M.P, M.R, 1.0, mdp.uniform_policy(6, 3))
    with pytest.raises(ValueError, match=r"R must have shape"):
        mdp.value_iteration(M.P, M.R[:, :2], 0.9)
    with pytest.raises(ValueError, match=r"pi\[0, :\] sums to"):
        mdp.policy_evaluation(M.P, M.R, 0.9, np.ones((6, 3)))
    with pytest.raises(ValueError, match="rho0 sums to"):
        mdp.occupancy_measure(M.P, mdp.uniform_policy(6, 3), np.ones(6), 0.9)
    with pytest.raises(TypeError, match="numpy.random.Generator"):
        mdp.sample_trajectories(M.P, mdp.uniform_policy(6, 3), M.rho0, 2, 2, 0)


def test_tabular_mdp_validates_and_is_read_only():
    M = grading.random_mdp(0, n_terminal=1)
    with pytest.raises(ValueError):
        M.R[0, 0] = 5.0
    P = np.array(M.P)
    P[5, 0] = 0.0
    P[5, 0, 0] = 1.0  # terminal state 5 now leaks to state 0
    with pytest.raises(ValueError, match="terminal state 5 is not absorbing"):
        mdp.TabularMDP(P, M.R, M.rho0, 0.9, M.terminal)
    state_reward = mdp.TabularMDP(M.P, np.arange(6.0), M.rho0, 0.9)
    np.testing.assert_array_equal(state_reward.R[:, 1], np.arange(6.0))


def test_bellman_backup_broadcasts_a_state_reward():
    M = grading.random_mdp(2)
    V = np.arange(6.0)
    r = np.arange(6.0) - 2
    np.testing.assert_allclose(
        mdp.bellman_backup(M.P, r, 0.9, V),
        mdp.bellman_backup(M.P, np.repeat(r[:, None], 3, 1), 0.9, V),
    )
