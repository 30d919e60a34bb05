"""course_lib.teaching: constrained feature-matching learner, aware vs unaware teachers."""

import numpy as np
import pytest

from course_lib import cmdp, grading, mdp, teaching
from course_lib import feature_matching as fm
from course_lib.envs import gridworld


@pytest.fixture(scope="module")
def problem():
    return teaching.make_teaching_problem(3)


def _occupancy(p, pi):
    M = p.world.mdp
    return mdp.occupancy_measure(M.P, pi, M.rho0, M.gamma)


def test_learner_output_is_a_feasible_occupancy(problem):
    M = problem.world.mdp
    mu_T = teaching.unaware_teacher(problem)
    L = teaching.feature_matching_learner(
        M.P, problem.world.phi, M.rho0, M.gamma, mu_T, problem.phi_c, problem.budget
    )
    assert grading.flow_conservation_message(M.P, L.x, M.rho0, M.gamma, atol=1e-5) is None
    assert L.x.min() >= 0
    assert (L.x * problem.phi_c[:, :, 0]).sum() <= problem.budget[0] + 1e-5
    np.testing.assert_allclose(L.mu, fm.policy_feature_expectations(L.x, problem.world.phi))
    assert grading.distribution_message(L.pi, "pi") is None
    # the policy read off x generates x again (where states are visited)
    np.testing.assert_allclose(_occupancy(problem, L.pi), L.x, atol=1e-4)


def test_learner_reproduces_a_feasible_demonstration(problem):
    """A demonstration the learner can execute is matched exactly (zero gap)."""
    M = problem.world.mdp
    sol = cmdp.solve_cmdp(M.P, M.R - 0.3, problem.costs, problem.budget, M.rho0, M.gamma)
    mu_T = fm.policy_feature_expectations(sol.x, problem.world.phi)
    L = teaching.feature_matching_learner(
        M.P, problem.world.phi, M.rho0, M.gamma, mu_T, problem.phi_c, problem.budget
    )
    assert L.gap < 1e-3 * np.linalg.norm(mu_T)


def test_learner_is_the_closest_feasible_point(problem):
    """No feasible policy (random ones that meet the budget) gets closer to mu^T (eq. 2.2)."""
    M = problem.world.mdp
    mu_T = teaching.unaware_teacher(problem)
    L = teaching.feature_matching_learner(
        M.P, problem.world.phi, M.rho0, M.gamma, mu_T, problem.phi_c, problem.budget
    )
    rng = np.random.default_rng(0)
    checked = 0
    for _ in range(300):
        R = rng.normal(size=M.R.shape)
        try:
            x = cmdp.solve_cmdp(
                M.P, R, problem.costs, problem.budget, M.rho0, M.gamma, solver="CLARABEL"
            ).x
        except cmdp.InfeasibleBudgetError:  # pragma: no cover - the budget is feasible
            continue
        mu = fm.policy_feature_expectations(np.clip(x, 0, None), problem.world.phi)
        assert np.linalg.norm(mu - mu_T) >= L.gap - 1e-4
        checked += 1
        if checked == 15:
            break
    assert checked == 15


def test_aware_teacher_demonstrates_the_best_feasible_policy(problem):
    M = problem.world.mdp
    mu_T = teaching.aware_teacher(problem)
    best = cmdp.solve_cmdp_linprog(M.P, M.R, problem.costs, problem.budget, M.rho0, M.gamma)
    assert abs(problem.w_true @ mu_T - best.value) < 1e-5
    # optimal among feasible policies, and below the unconstrained optimum
    V_star, _ = mdp.value_iteration(M.P, M.R, M.gamma)
    assert best.value <= M.rho0 @ V_star + 1e-8


def test_unaware_teacher_matches_sampled_demonstrations(problem):
    M = problem.world.mdp
    mu_T = teaching.unaware_teacher(problem)
    _, pi_star = mdp.value_iteration(M.P, M.R, M.gamma)
    assert (
        abs(problem.w_true @ mu_T - M.rho0 @ mdp.policy_evaluation(M.P, M.R, M.gamma, pi_star))
        < 1e-8
    )
    mu_hat = teaching.demonstrated_features(problem, pi_star, 3000, 80, np.random.default_rng(1))
    # discounted counts lie in [0, 10]; 3000 trajectories: standard error about 0.05
    np.testing.assert_allclose(mu_hat, mu_T, atol=0.3)


def test_aware_teaching_never_loses_and_usually_wins():
    """Eq. (2.5): J(learner | aware) = best feasible return >= J(learner | unaware)."""
    gains = []
    for seed in range(6):
        out = teaching.compare_teachers(teaching.make_teaching_problem(seed))
        a, u = out["aware"], out["unaware"]
        assert abs(a.learner_return - a.best_feasible_return) < 1e-3
        assert a.learner.gap < 1e-3
        assert u.learner_return <= a.learner_return + 1e-3
        assert a.best_feasible_return <= a.optimal_return + 1e-8
        gains.append(a.learner_return - u.learner_return)
    assert np.mean(np.array(gains) > 0.1) >= 0.8, gains


def test_without_a_binding_constraint_both_teachers_agree():
    p = teaching.make_teaching_problem(4)
    loose = teaching.TeachingProblem(p.world, p.w_true, p.phi_c, [1e3])
    out = teaching.compare_teachers(loose)
    for outcome in out.values():
        assert abs(outcome.learner_return - outcome.optimal_return) < 1e-3
    np.testing.assert_allclose(out["aware"].mu_T, out["unaware"].mu_T, atol=1e-3)


def test_teach_with_given_demonstrations():
    p = teaching.make_teaching_problem(5)
    mu_T = teaching.unaware_teacher(p)
    a = teaching.teach(p, "unaware")
    b = teaching.teach(p, "unaware", mu_T=mu_T)
    np.testing.assert_allclose(a.learner.mu, b.learner.mu, atol=1e-6)


def test_bad_inputs(problem):
    M = problem.world.mdp
    with pytest.raises(ValueError, match=r"mu_T must be a finite array of shape \(K,\)"):
        teaching.feature_matching_learner(
            M.P, problem.world.phi, M.rho0, M.gamma, np.zeros(2), problem.phi_c, problem.budget
        )
    with pytest.raises(ValueError, match="budget must have shape"):
        teaching.TeachingProblem(problem.world, problem.w_true, problem.phi_c, [1.0, 2.0])
    with pytest.raises(ValueError, match="w_true must have shape"):
        teaching.TeachingProblem(problem.world, np.zeros(7), problem.phi_c, [1.0])
    with pytest.raises(ValueError, match="teacher must be"):
        teaching.teach(problem, "clever")
    with pytest.raises(cmdp.InfeasibleBudgetError):
        teaching.feature_matching_learner(
            M.P, problem.world.phi, M.rho0, M.gamma, np.zeros(4), np.ones((M.n_states, 1)), [0.5]
        )


def test_problem_is_seeded_and_read_only():
    a, b, c = (teaching.make_teaching_problem(s) for s in (2, 2, 9))
    np.testing.assert_array_equal(a.w_true, b.w_true)
    np.testing.assert_array_equal(a.budget, b.budget)
    assert not np.array_equal(a.w_true, c.w_true)
    assert isinstance(a.world, gridworld.GridWorld)
    with pytest.raises(ValueError):
        a.budget[0] = 0.0
