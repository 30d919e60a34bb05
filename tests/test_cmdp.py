"""course_lib.cmdp: the occupancy LP of a CMDP, its dual, policy extraction, infeasibility."""

import numpy as np
import pytest
import scipy.sparse as sp

from course_lib import cmdp, grading, mdp


def random_cmdp(
    seed: int,
    S: int = 6,
    A: int = 3,
    m: int = 1,
    gamma: float = 0.9,
    tightness: float = 0.5,
    sparse: bool = False,
):
    """A random CMDP, feasible by construction, with budgets that bind.

    The budgets mix the costs of the unconstrained optimum with those of the policy
    of least total cost; the same mixture of their occupancies meets all budgets.
    """
    M = grading.random_mdp(seed, S, A, gamma, sparse=sparse)
    rng = np.random.default_rng(seed + 1)
    C = rng.random((m, S, A))
    _, pi = mdp.value_iteration(M.P, M.R, gamma)
    free = cmdp.policy_costs(M.P, C, pi, M.rho0, gamma)  # costs of the unconstrained optimum
    _, pi_low = mdp.value_iteration(M.P, -C.sum(axis=0), gamma)
    low = cmdp.policy_costs(M.P, C, pi_low, M.rho0, gamma)
    return cmdp.CMDP(M, C, low + tightness * (free - low))


def slack(P, R, C, rho0, gamma):
    """Budgets that the unconstrained optimum meets with room to spare."""
    _, pi = mdp.value_iteration(P, R, gamma)
    return cmdp.policy_costs(P, C, pi, rho0, gamma) + 1.0


# --------------------------------------------------------------------------- #
# The flow matrix and policy extraction                                       #
# --------------------------------------------------------------------------- #
@pytest.mark.parametrize("gamma", [0.0, 0.5, 0.9, 0.99])
def test_flow_matrix_holds_for_every_policy_occupancy(random_mdp, gamma):
    M = random_mdp(7, 3, gamma=gamma, seed=3)
    pi = grading.random_policy(3, 7, 3)
    x = mdp.occupancy_measure(M.P, pi, M.rho0, gamma)
    F = cmdp.flow_matrix(M.P, gamma)
    assert sp.issparse(F) and F.shape == (7, 21)
    np.testing.assert_allclose(F @ x.ravel(), M.rho0, atol=1e-10)


def test_flow_matrix_dense_and_sparse_agree(random_mdp):
    dense = random_mdp(5, 2, seed=4)
    sparse = random_mdp(5, 2, seed=4, sparse=True)
    diff = cmdp.flow_matrix(dense.P, 0.8) - cmdp.flow_matrix(sparse.P, 0.8)
    assert abs(diff).max() == 0.0


def test_flow_matrix_entries_closed_form():
    P = np.array([[[0.0, 1.0], [1.0, 0.0]], [[0.0, 1.0], [0.5, 0.5]]])  # (2, 2, 2)
    F = cmdp.flow_matrix(P, 0.5).toarray()
    expected = np.array(
        [
            [1.0, 1.0 - 0.5, 0.0, -0.25],  # column s*A + a
            [-0.5, 0.0, 1.0 - 0.5, 1.0 - 0.25],
        ]
    )
    np.testing.assert_allclose(F, expected)


def test_extract_policy_normalises_over_actions_and_fills_unvisited_rows():
    x = np.array([[2.0, 6.0, 0.0], [0.0, 0.0, 0.0], [1e-14, 0.0, 0.0], [0.0, -1e-12, 3.0]])
    pi = cmdp.extract_policy(x)
    np.testing.assert_allclose(pi[0], [0.25, 0.75, 0.0])
    np.testing.assert_allclose(pi[1], np.full(3, 1 / 3))  # unvisited: uniform
    np.testing.assert_allclose(pi[2], np.full(3, 1 / 3))  # below the visit tolerance
    np.testing.assert_allclose(pi[3], [0.0, 0.0, 1.0])  # solver noise clipped
    assert not np.isnan(pi).any()


# --------------------------------------------------------------------------- #
# The LP solution: feasibility, agreement, duality                           #
# --------------------------------------------------------------------------- #
@pytest.mark.parametrize("seed,m,gamma", [(0, 1, 0.9), (1, 2, 0.5), (2, 3, 0.95), (3, 2, 0.0)])
def test_lp_solution_is_a_feasible_occupancy(seed, m, gamma):
    problem = random_cmdp(seed, m=m, gamma=gamma)
    P, R, C, d, rho0, _ = problem.args
    sol = cmdp.solve_cmdp(*problem.args)
    assert sol.status == "optimal"
    assert sol.x.min() >= 0
    assert abs(sol.x.sum() - 1 / (1 - gamma)) < 1e-7
    assert grading.flow_conservation_message(P, sol.x, rho0, gamma, atol=1e-8) is None
    assert np.all(sol.costs <= d + 1e-7), f"costs {sol.costs} exceed budgets {d}"
    assert grading.distribution_message(sol.pi, "pi", atol=1e-9) is None
    x_pi = mdp.occupancy_measure(P, sol.pi, rho0, gamma)  # the extracted policy realises x
    np.testing.assert_allclose(x_pi, sol.x, atol=1e-7)
    assert abs(mdp.policy_return(P, R, sol.pi, rho0, gamma) - sol.value) < 1e-7
    np.testing.assert_allclose(cmdp.policy_costs(P, C, sol.pi, rho0, gamma), sol.costs, atol=1e-7)


@pytest.mark.parametrize("seed", range(5))
def test_cvxpy_agrees_with_linprog_on_random_cmdps(seed):
    problem = random_cmdp(
        10 + seed, S=8, A=3, m=1 + seed % 3, gamma=[0.5, 0.9, 0.99][seed % 3], tightness=0.3
    )
    a = cmdp.solve_cmdp(*problem.args)
    b = cmdp.solve_cmdp_linprog(*problem.args)
    assert a.solver.startswith("cvxpy") and b.solver.startswith("scipy")
    assert abs(a.value - b.value) < 1e-6 * (1 + abs(b.value))
    np.testing.assert_allclose(a.lam, b.lam, atol=1e-5)


def test_clarabel_agrees_with_highs():
    problem = random_cmdp(20, m=2, gamma=0.9)
    a = cmdp.solve_cmdp(*problem.args, solver="CLARABEL")
    b = cmdp.solve_cmdp(*problem.args, solver="HIGHS")
    assert abs(a.value - b.value) < 1e-6
    np.testing.assert_allclose(a.lam, b.lam, atol=1e-5)


@pytest.mark.parametrize("gamma", [0.0, 0.5, 0.9, 0.99])
def test_slack_budget_gives_the_value_iteration_optimum(random_mdp, gamma):
    M = random_mdp(6, 3, gamma=gamma, seed=5)
    C = np.random.default_rng(5).random((2, 6, 3))
    d = slack(M.P, M.R, C, M.rho0, gamma)
    sol = cmdp.solve_cmdp(M.P, M.R, C, d, M.rho0, gamma)
    V_star, _ = mdp.value_iteration(M.P, M.R, gamma, tol=1e-12)
    assert abs(sol.value - M.rho0 @ V_star) < 1e-7 * (1 + abs(M.rho0 @ V_star))
    np.testing.assert_allclose(sol.lam, 0.0, atol=1e-9)  # slack budgets cost nothing


def test_sparse_and_dense_P_give_the_same_solution():
    dense = random_cmdp(30, m=2)
    M = dense.mdp
    P_sparse = sp.csr_matrix(M.P.reshape(M.n_states * M.n_actions, M.n_states))
    a = cmdp.solve_cmdp(*dense.args)
    b = cmdp.solve_cmdp(P_sparse, M.R, dense.C, dense.d, M.rho0, M.gamma)
    assert abs(a.value - b.value) < 1e-9
    np.testing.assert_allclose(a.x, b.x, atol=1e-8)


@pytest.mark.parametrize("seed", range(4))
def test_complementary_slackness(seed):
    problem = random_cmdp(40 + seed, m=3, gamma=0.9, tightness=0.4)
    d = problem.d.copy()
    d[seed % 3] += 100.0  # one budget far from active: its multiplier must vanish
    sol = cmdp.solve_cmdp(*problem.with_budget(d).args)
    assert np.all(sol.lam >= 0)
    assert sol.lam[seed % 3] < 1e-9
    gap = sol.lam * (sol.costs - d)
    assert np.abs(gap).max() < 1e-6, f"lambda_i (J_Ci - d_i) = {gap}"
    assert sol.lam.max() > 1e-3, "with tight budgets some multiplier should be positive"


@pytest.mark.parametrize("seed", range(4))
def test_strong_duality_and_augmented_reward(seed):
    """V solves the dual LP (1.6); the LP policy is optimal for R - lambda C; values agree."""
    problem = random_cmdp(50 + seed, m=2, gamma=0.9, tightness=0.3)
    P, R, C, d, rho0, gamma = problem.args
    sol = cmdp.solve_cmdp(*problem.args)
    R_lam = cmdp.augmented_reward(R, C, sol.lam)
    np.testing.assert_allclose(R_lam, R - sol.lam[0] * C[0] - sol.lam[1] * C[1])
    dual_value = rho0 @ sol.V + sol.lam @ d
    assert abs(dual_value - sol.value) < 1e-7 * (1 + abs(sol.value))
    Q = mdp.bellman_backup(P, R_lam, gamma, sol.V)
    assert (sol.V[:, None] - Q).min() > -1e-7, "V must satisfy V >= R_lambda + gamma P V"
    V_aug, _ = mdp.value_iteration(P, R_lam, gamma, tol=1e-12)
    assert abs(rho0 @ V_aug + sol.lam @ d - sol.value) < 1e-6  # g(lambda*) = value
    V_pi = mdp.policy_evaluation(P, R_lam, gamma, sol.pi)
    assert abs(rho0 @ V_pi - rho0 @ V_aug) < 1e-6, "the LP policy is optimal for R_lambda"


def test_multiplier_is_the_slope_of_the_value_in_the_budget():
    problem = random_cmdp(60, m=1, gamma=0.9, tightness=0.5)
    sol = cmdp.solve_cmdp(*problem.args)
    h = 1e-4
    up = cmdp.solve_cmdp(*problem.with_budget(problem.d + h).args)
    down = cmdp.solve_cmdp(*problem.with_budget(problem.d - h).args)
    assert down.value <= sol.value <= up.value
    assert abs((up.value - down.value) / (2 * h) - sol.lam[0]) < 1e-4


def test_randomised_optimum_example():
    problem = cmdp.randomised_example(gamma=0.9, budget=0.3)
    sol = cmdp.solve_cmdp(*problem.args)
    np.testing.assert_allclose(sol.pi, [[0.3, 0.7]], atol=1e-9)
    assert abs(sol.value - 3.0) < 1e-9 and abs(sol.lam[0] - 1.0) < 1e-9
    M = problem.mdp
    for a in range(2):  # neither deterministic policy is feasible and optimal
        pi = np.eye(2)[[a]]
        J_C = cmdp.policy_costs(M.P, problem.C, pi, M.rho0, M.gamma)[0]
        J_R = mdp.policy_return(M.P, M.R, pi, M.rho0, M.gamma)
        assert J_C > problem.d[0] or J_R < sol.value - 1


def test_hazard_gridworld_trades_return_for_cost():
    world, problem = cmdp.hazard_gridworld(budget=1.0)
    assert problem.C.shape == (1, 35, 4) and problem.C.sum() == 4 * 10
    M = problem.mdp
    lowest = cmdp.min_cost(M.P, problem.C[0], M.rho0, M.gamma)  # slipping into hazards
    assert 0 < lowest < 1
    values = []
    for budget in (lowest, 0.5, 2.0, 50.0):
        values.append(cmdp.solve_cmdp(*problem.with_budget([budget]).args).value)
    assert np.all(np.diff(values) >= -1e-9), f"value must grow with the budget: {values}"
    assert values[-1] > values[0] + 0.05


# --------------------------------------------------------------------------- #
# Infeasibility and input checks                                              #
# --------------------------------------------------------------------------- #
def test_infeasible_budget_names_the_budget_and_the_minimum_cost():
    problem = random_cmdp(70, m=2, gamma=0.9)
    lowest = cmdp.min_cost(problem.mdp.P, problem.C[1], problem.mdp.rho0, 0.9)
    d = problem.d.copy()
    d[1] = 0.5 * lowest
    for solve in (cmdp.solve_cmdp, cmdp.solve_cmdp_linprog):
        with pytest.raises(cmdp.InfeasibleBudgetError, match=r"d\[1\]") as info:
            solve(*problem.with_budget(d).args)
        assert info.value.index == 1
        assert abs(info.value.min_costs[1] - lowest) < 1e-8
        assert f"{lowest:.6g}" in str(info.value)


def test_min_cost_equals_value_iteration_on_the_negated_cost(random_mdp):
    M = random_mdp(6, 3, gamma=0.9, seed=8)
    C = np.random.default_rng(8).random((6, 3))
    V, _ = mdp.value_iteration(M.P, -C, 0.9, tol=1e-12)
    assert abs(cmdp.min_cost(M.P, C, M.rho0, 0.9) + M.rho0 @ V) < 1e-8


def test_jointly_infeasible_budgets():
    # one state, two actions; cost 0 penalises action 0, cost 1 penalises action 1
    M = mdp.TabularMDP(np.ones((1, 2, 1)), np.zeros((1, 2)), np.ones(1), 0.5)
    C = np.array([[[1.0, 0.0]], [[0.0, 1.0]]])  # (2, 1, 2); J_C0 + J_C1 = 2 for every policy
    with pytest.raises(cmdp.InfeasibleBudgetError, match="no policy meets all together") as info:
        cmdp.solve_cmdp(M.P, M.R, C, [0.5, 0.5], M.rho0, 0.5)
    assert info.value.index is None
    np.testing.assert_allclose(info.value.min_costs, [0.0, 0.0], atol=1e-12)


def test_bad_shapes_are_reported():
    problem = random_cmdp(80)
    P, R, C, d, rho0, gamma = problem.args
    with pytest.raises(ValueError, match=r"C must have shape \(m, S, A\)"):
        cmdp.solve_cmdp(P, R, C[:, :4], d, rho0, gamma)
    with pytest.raises(ValueError, match="d must have shape"):
        cmdp.solve_cmdp(P, R, C, [1.0, 2.0], rho0, gamma)
    with pytest.raises(ValueError, match="gamma"):
        cmdp.solve_cmdp(P, R, C, d, rho0, 1.0)
    with pytest.raises(ValueError, match="d contains NaN"):
        cmdp.CMDP(problem.mdp, C, d).with_budget([np.nan])
    with pytest.raises(ValueError, match="rho0"):
        cmdp.solve_cmdp(P, R, C, d, rho0[:-1], gamma)


def test_single_cost_and_scalar_budget_are_promoted():
    problem = random_cmdp(90)
    P, R, C, d, rho0, gamma = problem.args
    a = cmdp.solve_cmdp(P, R, C[0], float(d[0]), rho0, gamma)
    b = cmdp.solve_cmdp(*problem.args)
    assert a.lam.shape == (1,) and abs(a.value - b.value) < 1e-12
