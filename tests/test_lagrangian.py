"""course_lib.lagrangian: primal-dual iteration, its averaged iterate and its failure modes."""

import numpy as np
import pytest

from course_lib import cmdp, grading, lagrangian, mdp


def random_cmdp(seed: int, m: int = 1, gamma: float = 0.9, tightness: float = 0.5):
    """A random 6-state CMDP, feasible by construction, whose budgets bind."""
    M = grading.random_mdp(seed, 6, 3, gamma)
    C = np.random.default_rng(seed + 1).random((m, 6, 3))
    _, pi = mdp.value_iteration(M.P, M.R, gamma)
    free = cmdp.policy_costs(M.P, C, pi, M.rho0, gamma)
    _, pi_low = mdp.value_iteration(M.P, -C.sum(axis=0), gamma)
    low = cmdp.policy_costs(M.P, C, pi_low, M.rho0, gamma)
    return cmdp.CMDP(M, C, low + tightness * (free - low))


@pytest.mark.parametrize("seed,m", [(0, 1), (1, 1), (2, 2)])
def test_averaged_best_response_iterate_reaches_the_lp_value(seed, m):
    problem = random_cmdp(seed, m=m)
    lp = cmdp.solve_cmdp(*problem.args)
    out = lagrangian.lagrangian_primal_dual(*problem.args, n_iter=800, lr_lambda=0.1, burn_in=200)
    assert abs(out.avg_return - lp.value) < 0.01 * (1 + abs(lp.value))
    assert np.all(out.avg_costs <= problem.d + 0.01)
    M = problem.mdp  # the averaged iterate is a real policy with exactly those numbers
    assert abs(mdp.policy_return(M.P, M.R, out.pi_avg, M.rho0, M.gamma) - out.avg_return) < 1e-8
    np.testing.assert_allclose(out.lam[-1], lp.lam, atol=0.5)


def test_npg_primal_dual_stays_close_to_the_lp_value():
    problem = random_cmdp(0)
    lp = cmdp.solve_cmdp(*problem.args)
    out = lagrangian.lagrangian_primal_dual(
        *problem.args, n_iter=300, lr_lambda=0.2, policy_step="npg", lr_policy=1.0, burn_in=100
    )
    assert grading.distribution_message(out.pi, "pi", atol=1e-12) is None
    assert abs(out.avg_return - lp.value) < 0.05 * (1 + abs(lp.value))
    assert out.avg_costs[0] < problem.d[0] + 0.05


@pytest.mark.parametrize("policy_step", ["best_response", "npg"])
def test_slack_budget_keeps_lambda_at_zero_and_finds_the_unconstrained_optimum(policy_step):
    problem = random_cmdp(3, tightness=3.0)  # budget above the unconstrained optimum's cost
    M = problem.mdp
    out = lagrangian.lagrangian_primal_dual(
        *problem.args, n_iter=150, lr_lambda=0.5, policy_step=policy_step, lr_policy=2.0
    )
    np.testing.assert_array_equal(out.lam, 0.0)
    V_star, _ = mdp.value_iteration(M.P, M.R, M.gamma, tol=1e-12)
    assert abs(out.returns[-1] - M.rho0 @ V_star) < 1e-6


def test_history_shapes_and_the_dual_step():
    problem = random_cmdp(4, m=2)
    out = lagrangian.lagrangian_primal_dual(*problem.args, n_iter=30, lr_lambda=0.3, lam0=[1, 0])
    assert out.returns.shape == (30,) and out.costs.shape == (30, 2) and out.lam.shape == (31, 2)
    np.testing.assert_array_equal(out.lam[0], [1.0, 0.0])
    step = np.maximum(0.0, out.lam[:-1] + 0.3 * (out.costs - problem.d))  # (2.3), projected
    np.testing.assert_allclose(out.lam[1:], step, atol=1e-12)
    assert out.lam.min() >= 0.0


def test_average_violation_identity():
    """Summing (2.3) without projection: mean_k J_C(pi_k) - d = (lambda_K - lambda_0) / (eta K)."""
    problem = random_cmdp(5)
    eta, K = 0.05, 400
    out = lagrangian.lagrangian_primal_dual(*problem.args, n_iter=K, lr_lambda=eta)
    assert out.lam[1:].min() > 0, "this run never hits the projection"
    lhs = out.costs.mean(axis=0) - problem.d
    np.testing.assert_allclose(lhs, (out.lam[-1] - out.lam[0]) / (eta * K), atol=1e-10)
    _, running_costs = out.running_average()
    np.testing.assert_allclose(running_costs[-1], out.costs.mean(axis=0))


def test_best_response_overshoots_and_oscillates_around_the_budget():
    problem = random_cmdp(0)
    d = problem.d[0]
    out = lagrangian.lagrangian_primal_dual(*problem.args, n_iter=200, lr_lambda=2.0)
    over = out.costs[:, 0] - d
    assert over[0] > 0.5, "lambda starts at 0: the first policy ignores the cost"
    crossings = int((np.diff(np.sign(over[20:])) != 0).sum())
    assert crossings > 60, f"the cost should keep crossing the budget; {crossings} crossings"
    assert np.abs(over[100:]).min() > 1e-3, "deterministic best responses never sit on the budget"
    assert out.lam[100:, 0].std() > 0.3, "a large dual step makes lambda oscillate"


def test_infeasible_budget_makes_lambda_explode():
    problem = random_cmdp(6)
    M = problem.mdp
    lowest = cmdp.min_cost(M.P, problem.C[0], M.rho0, M.gamma)
    bad = problem.with_budget([0.5 * lowest])
    eta, K = 0.1, 100
    out = lagrangian.lagrangian_primal_dual(*bad.args, n_iter=K, lr_lambda=eta)
    assert np.all(np.diff(out.lam[:, 0]) > 0), "lambda grows at every step"
    assert out.lam[-1, 0] >= eta * K * (lowest - bad.d[0]) - 1e-9  # at least linearly
    assert lowest <= out.costs[-1, 0] < 1.05 * lowest  # driven to the least-cost policy


def test_dual_function_is_an_upper_bound_minimised_by_the_lp_multiplier():
    problem = random_cmdp(7)
    lp = cmdp.solve_cmdp(*problem.args)
    g = [lagrangian.dual_function(*problem.args, lam) for lam in np.linspace(0, 3 * lp.lam[0], 7)]
    assert min(g) >= lp.value - 1e-7
    assert lagrangian.dual_function(*problem.args, lp.lam) == pytest.approx(lp.value, abs=1e-7)
    second = np.diff(g, 2)
    assert second.min() > -1e-7, "g(lambda) is convex"
    br = lagrangian.best_response(*problem.args, 0.0)
    M = problem.mdp
    V_star, _ = mdp.value_iteration(M.P, M.R, M.gamma, tol=1e-12)
    assert br.value == pytest.approx(M.rho0 @ V_star, abs=1e-7)


def test_estimate_returns_matches_the_exact_values():
    problem = random_cmdp(8, m=2)
    P, R, C, d, rho0, gamma = problem.args
    pi = grading.random_policy(8, 6, 3)
    states, actions = mdp.sample_trajectories(P, pi, rho0, 3000, 80, np.random.default_rng(8))
    J_R, J_C = lagrangian.estimate_returns(states, actions, R, C, gamma)
    exact_R = mdp.policy_return(P, R, pi, rho0, gamma)
    exact_C = cmdp.policy_costs(P, C, pi, rho0, gamma)
    assert abs(J_R - exact_R) < 0.15 and np.abs(J_C - exact_C).max() < 0.1


def test_sampled_variant_is_seeded_and_close_to_the_lp():
    problem = random_cmdp(0)
    lp = cmdp.solve_cmdp(*problem.args)
    kw = dict(n_iter=80, lr_lambda=1.0, n_trajectories=100, horizon=50, burn_in=30)
    a = lagrangian.lagrangian_primal_dual(*problem.args, rng=np.random.default_rng(1), **kw)
    b = lagrangian.lagrangian_primal_dual(*problem.args, rng=np.random.default_rng(1), **kw)
    c = lagrangian.lagrangian_primal_dual(*problem.args, rng=np.random.default_rng(2), **kw)
    assert a.sampled
    np.testing.assert_array_equal(a.lam, b.lam)
    assert not np.array_equal(a.lam, c.lam)
    assert abs(a.avg_return - lp.value) < 0.1 * (1 + abs(lp.value))


def test_bad_arguments():
    args = random_cmdp(9).args
    with pytest.raises(ValueError, match="policy_step"):
        lagrangian.lagrangian_primal_dual(*args, policy_step="adam")
    with pytest.raises(ValueError, match=">= 0"):
        lagrangian.lagrangian_primal_dual(*args, lam0=-1.0)
    with pytest.raises(TypeError, match="rng"):
        lagrangian.lagrangian_primal_dual(*args, n_trajectories=10)
    with pytest.raises(ValueError, match="burn_in"):
        lagrangian.lagrangian_primal_dual(*args, n_iter=10, burn_in=10)
