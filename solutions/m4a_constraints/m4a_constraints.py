# ---
# jupyter:
#   kernelspec: {display_name: Python 3, language: python, name: python3}
#   jupytext: {formats: "py:percent"}
#   course_kit:
#     # Each exercise declared once, in the order of the intro table (docs/conventions.md,
#     # "Declaring an exercise"): `course-kit build` writes the exercise headers, the intro
#     # table, the points of the graded cells and the instructor notes' points from it.
#     exercises: |
#       exercise               | title                                    | lecture                                    | stars | minutes | points | part
#       solve_cmdp_lp          | a CMDP as a linear program               | (M4a-1.2), (M4a-1.3), (M4a-1.4), (M4a-1.6) | ★★    | 30      | 4 + 10 |
#       lagrangian_dual_ascent | Lagrangian primal-dual learning          | (M4a-1.5), (M4a-2.2), (M4a-2.3)            | ★★    | 25      | 4 + 9  |
#       q_cmdp                 | multipliers and randomised policies      | —                                          | ★     | 5       | 2      |
#       cocorl_safe_set        | the CoCoRL safe set from demonstrations  | (M4a-3.2), (M4a-3.3)                       | ★     | 10      | 2 + 5  |
#       in_safe_set            | membership in the convex hull            | (M4a-3.3), (M4a-3.4)                       | ★★    | 20      | 3 + 9  |
#       cocorl_policy          | safe policy synthesis                    | (M4a-3.1), (M4a-3.5)                       | ★★★   | 35      | 3 + 12 |
#       cbf_filter             | a control-barrier-function safety filter | (M4a-4.1), (M4a-4.2), (M4a-4.3), (M4a-4.4) | ★★    | 25      | 3 + 11 |
#       q_cocorl               | why the CoCoRL safe set is safe          | —                                          | ★     | 5       | 2      |
#       explain_oscillation    | why the multiplier overshoots            | (M4a-2.2), (M4a-2.3)                       | ★★    | 10      | 6      |
#       explain_braking        | a filter that cannot brake               | (M4a-4.2), (M4a-4.3)                       | ★★    | 10      | 6      |
#       synthesize_shield      | synthesising a shield                    | (M4x-3.1)-(M4x-3.3)                        | ★★    | 20      | 2 + 7  | advanced
# ---

# %% [markdown] assignment__intro
# # Assignment M4a — constrained MDPs, Lagrangian methods, CoCoRL and safety filters
#
# *Reward and Constraint Learning: Foundations for Human-AI Alignment*, session 4 (constraints).
#
# A reward says what we want; a constraint says what must not happen. You will
# solve a constrained MDP exactly as a linear program over occupancy measures
# (and read the Lagrange multipliers off its dual), learn the same policy with
# Lagrangian primal-dual updates and watch them overshoot, infer a safe set
# from demonstrations of experts with different, unknown rewards (CoCoRL), and
# filter a controller's actions with a control barrier function. An advanced last exercise
# synthesises a shield that keeps a learning agent inside a safety automaton's winning region.
#
# **How this notebook works**
#
# * Fill in every cell that says `YOUR CODE HERE` (delete the `raise NotImplementedError()` line).
#   Keep the function names and signatures exactly as given.
# * Run the **visible test** cell under each exercise. It checks the contract
#   (shapes, types) and a few properties on a small instance and tells you
#   *what* is wrong. More (hidden) tests with the remaining points run when
#   your work is graded: seeded random instances, edge cases and a comparison
#   with the course reference.
# * **Exercises are graded independently.** When an exercise builds on an
#   earlier one, your earlier function is replaced by the course's reference
#   version while it is graded, so a mistake costs points only once.
# * **Don't import the answer.** While an exercise is graded, the `course_lib`
#   function that computes the same thing is switched off; a function that
#   merely calls it gets 0 points for that exercise. Each exercise says which
#   helpers you may use.
# * Warnings or messages your code prints never cost points.
# * Randomness comes from the `numpy.random.Generator` (or seed) you are
#   given; use it and nothing else, so that your results are reproducible.
# * Array conventions (the same in the lectures and in `course_lib`):
#   `P[s, a, s']` of shape `(S, A, S)`, `R[s, a]` `(S, A)`, `pi[s, a]` `(S, A)`
#   with rows summing to one, `phi[s, a, k]` `(S, A, K)`, `rho0[s]` `(S,)`,
#   discounted occupancy `x[s, a]` with total mass `1 / (1 - gamma)`, all
#   `float64`; trajectories are integer arrays `states[n, t]`, `actions[n, t]`.
#   Terminal states are absorbing with zero reward.
# * The linear and quadratic programs use cvxpy; use the solver named in each exercise.
# * Equation numbers such as (M4a-1.2) refer to the M4 constraints lecture notebook (`lectures/m4a_constraints.ipynb`).
#
# | # | function | lecture | difficulty | time | points |
# |---|---|---|---|---|---|
# | 1 | `solve_cmdp_lp` | (M4a-1.2), (M4a-1.3), (M4a-1.4), (M4a-1.6) | ★★ | 30 min | 14 |
# | 2 | `lagrangian_dual_ascent` | (M4a-1.5), (M4a-2.2), (M4a-2.3) | ★★ | 25 min | 13 |
# | Q1 | multipliers and randomised policies | — | ★ | 5 min | 2 |
# | 3 | `cocorl_safe_set` | (M4a-3.2), (M4a-3.3) | ★ | 10 min | 7 |
# | 4 | `in_safe_set` | (M4a-3.3), (M4a-3.4) | ★★ | 20 min | 12 |
# | 5 | `cocorl_policy` | (M4a-3.1), (M4a-3.5) | ★★★ | 35 min | 15 |
# | 6 | `cbf_filter` | (M4a-4.1), (M4a-4.2), (M4a-4.3), (M4a-4.4) | ★★ | 25 min | 14 |
# | Q2 | why the CoCoRL safe set is safe | — | ★ | 5 min | 2 |
# | W1 | why the multiplier overshoots (written) | (M4a-2.2), (M4a-2.3) | ★★ | 10 min | 6 |
# | W2 | a filter that cannot brake (written) | (M4a-4.2), (M4a-4.3) | ★★ | 10 min | 6 |
# | 7 | `synthesize_shield` (advanced, optional in the session) | (M4x-3.1)-(M4x-3.3) | ★★ | 20 min | 9 |
#
# The whole notebook runs in well under a minute; if one of your functions
# takes longer than a few seconds on these small problems, something loops
# too often.

# %% assignment__setup
# Setup: libraries and the course library (run this cell first).
import cvxpy as cp
import numpy as np
import scipy.sparse as sp  # noqa: F401 (allowed in exercise 5)
from scipy.optimize import linprog

from course_lib import cbf, cmdp, cocorl, feature_matching, grading, mdp

# %% [markdown] solve_cmdp_lp__intro
# ## Exercise 1 — a CMDP as a linear program: `solve_cmdp_lp` ★★ (about 30 min, 14 points)
#
# A CMDP adds `m` cost functions `C[i, s, a]` (shape `(m, S, A)`) and budgets `d[i]`
# (shape `(m,)`) to an MDP. Returns and costs are linear in the discounted occupancy
# `x[s, a]` (M4a-1.2), so the best policy within the budgets solves the LP (M4a-1.3):
#
# `maximise sum_{s,a} x[s, a] R[s, a]` over `x >= 0`, subject to
#
# * flow conservation for every state `s'`:
#   `sum_a x[s', a] - gamma sum_{s,a} P[s, a, s'] x[s, a] = rho0[s']`,
# * the budgets: `sum_{s,a} x[s, a] C[i, s, a] <= d[i]` for every `i`.
#
# `x` is **not** normalised: it sums to `1 / (1 - gamma)`, and the budgets `d` are on
# the same (unnormalised) scale. Write the flow rows as **one** matrix constraint on `x`
# flattened row-major (`x.ravel()`, entry `s * A + a`): which `(S, S * A)` matrix maps
# `x` to the left-hand sides?
#
# <details><summary>Hint: the flow matrix</summary>
#
# The rows are `E - gamma P^T` with `E[s', s*A + a] = [s == s']`
# (e.g. `np.kron(np.eye(S), np.ones((1, A)))`) and `P^T = P.reshape(S * A, S).T`.
#
# </details>
#
# Then return three arrays:
#
# * `x` of shape `(S, A)`, the optimal occupancy;
# * `pi` of shape `(S, A)`, the policy of (M4a-1.4): `pi[s, a] = x[s, a] / sum_a' x[s, a']`,
#   normalised over the **actions** of each state; a state with (numerically) zero
#   occupancy, `sum_a x[s, a] <= 1e-10`, is never visited and gets the **uniform** policy
#   (every row of `pi` must be a distribution, no NaN);
# * `lam` of shape `(m,)`, the Lagrange multipliers of the budget rows (M4a-1.6):
#   `lam[i] >= 0` is the gain in optimal return per unit of extra budget `d[i]`. You do not
#   need a second LP for them: the solver of the primal already has them.
#
# Solve with cvxpy's HiGHS solver (or Clarabel).
#
# <details><summary>Hint: the solver call and the multipliers</summary>
#
# `problem.solve(solver=cp.HIGHS)`; afterwards the budget constraint's `dual_value` holds the
# multipliers (shape `(m,)`); clip solver noise with `np.maximum(lam, 0)`.
#
# </details>
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[flow-gamma]` The flow rows are `E - gamma P^T`: without `gamma` no occupancy is feasible.
# * `[budget-le]` Budgets are upper bounds, `sum x C[i] <= d[i]`.
# * `[slack-budget]` Budgets are not equalities: a budget the unconstrained optimum already meets is
#   slack (`sum x C[i] < d[i]`, `lam[i] = 0`).
# * `[policy-over-actions]` Normalise `x` over the **actions** of each state (axis 1).
# * `[unvisited-uniform]` A state with zero occupancy (`sum_a x[s, a] <= 1e-10`) gets the uniform
#   policy, not `0 / 0 = NaN`.
# * `[dual-sign]` cvxpy's `dual_value` of a `<=` row in a maximisation is already `>= 0`;
#   don't negate it.
#
# </details>
#
# *Allowed:* numpy, cvxpy. Everything else in course_lib is switched off while graded.
# *Graded on:* flow conservation, the budgets, the optimal value (reference LP and,
# with a slack budget, value iteration), complementary slackness
# `lam[i] (J_Ci - d[i]) = 0`, the multipliers, a policy that realises `x`, and
# well-defined rows in unvisited states.


# %% solve_cmdp_lp__solution allow=[]
def solve_cmdp_lp(P, R, C, d, rho0, gamma):
    """The CMDP LP (M4a-1.3) over occupancies; returns ``(x, pi, lam)`` of shapes (S, A), (S, A), (m,)."""
    ### BEGIN SOLUTION
    S, A = R.shape
    m = C.shape[0]
    E = np.kron(np.eye(S), np.ones((1, A)))  # (S, S*A): sums x over the actions of a state
    F = E - gamma * P.reshape(S * A, S).T  # (S, S*A): the flow rows of (M4a-1.2)
    x = cp.Variable(S * A, nonneg=True)
    flow = F @ x == rho0
    budget = C.reshape(m, S * A) @ x <= d
    cp.Problem(cp.Maximize(R.ravel() @ x), [flow, budget]).solve(solver=cp.HIGHS)
    x_opt = np.maximum(x.value, 0.0).reshape(S, A)
    occ = x_opt.sum(axis=1, keepdims=True)  # (S, 1) state occupancy
    visited = occ > 1e-10
    pi = np.where(visited, x_opt / np.where(visited, occ, 1.0), 1.0 / A)  # (M4a-1.4)
    lam = np.maximum(np.asarray(budget.dual_value, dtype=float).reshape(m), 0.0)
    return x_opt, pi, lam
    ### END SOLUTION


# %% solve_cmdp_lp__visible points=4
# Visible tests: the one-state "work or rest" CMDP (randomised optimum) and a small random CMDP.
report = grading.Report("solve_cmdp_lp", points=4)


def _lp_instance(seed, m=1, gamma=0.9, tightness=0.5, S=6, A=3, unreachable=False):
    """A seeded random CMDP, feasible by construction, whose budgets bind.

    With ``unreachable``, nothing starts in or leads into the last state (zero occupancy).
    """
    M = grading.random_mdp(seed, S, A, gamma)
    if unreachable:
        P, rho0 = M.P.copy(), M.rho0.copy()
        P[:, :, 0] += P[:, :, -1]  # what led into the last state now leads into state 0
        P[:, :, -1] = 0.0
        rho0[0] += rho0[-1]
        rho0[-1] = 0.0
        M = mdp.TabularMDP(P, M.R, rho0, gamma, name=f"{M.name} (state {S - 1} unreachable)")
    C = np.random.default_rng(seed + 1).random((m, S, A))
    _, pi_free = mdp.value_iteration(M.P, M.R, gamma)
    _, pi_low = mdp.value_iteration(M.P, -C.sum(axis=0), gamma)
    free = cmdp.policy_costs(M.P, C, pi_free, M.rho0, gamma)
    low = cmdp.policy_costs(M.P, C, pi_low, M.rho0, gamma)
    return M, C, low + tightness * (free - low)


def _lp_outputs(out, S, A, m):
    x, pi, lam = grading.unpack(out, "solve_cmdp_lp", ("x", "pi", "lam"))
    report.require(grading.array_message(x, "x", (S, A)))
    report.require(grading.array_message(pi, "pi", (S, A)))
    report.require(grading.array_message(np.atleast_1d(lam), "lam", (m,)))
    return x, pi, np.atleast_1d(lam)


def _unbudgeted_message(x, P, R, C, d, rho0, gamma):
    """A message if x is the LP's optimum without the budget rows, above the budget, else None."""
    free = cmdp.solve_cmdp(P, R, C, np.full(len(C), 1e9), rho0, gamma)
    x = np.asarray(x, dtype=float)
    cost = np.einsum("sa,msa->m", x, C)
    if np.allclose(x, free.x, atol=1e-6) and np.any(cost > np.asarray(d) + 1e-6):
        j = int(np.argmax(cost - np.asarray(d)))
        return (f"your x is the optimum of the LP without its budget rows: its cost sum x C = "
                f"{cost[j]:.6g} is above the budget d = {np.asarray(d)[j]:.6g}, so the budget "
                "never bound in your LP: is sum x C_i <= d_i there, on the scale of x (M4a-1.3)?")
    return None


def _minimised_message(x, P, R, C, d, rho0, gamma):
    """A message if x meets the LP's constraints and earns its smallest return, else None."""
    low = cmdp.solve_cmdp(P, -R, C, d, rho0, gamma)  # max of -sum x R: the min of sum x R
    high = cmdp.solve_cmdp(P, R, C, d, rho0, gamma)
    x = np.asarray(x, dtype=float)
    feasible = grading.flow_conservation_message(P, x, rho0, gamma, atol=1e-6) is None and bool(
        np.all(np.einsum("sa,msa->m", x, C) <= np.asarray(d) + 1e-6))
    if feasible and abs(float((x * R).sum()) + low.value) <= 1e-6 * (1 + abs(low.value)) and (
            high.value + low.value > 1e-6 * (1 + abs(high.value))):
        return (f"your x earns sum x R = {float((x * R).sum()):.6g}, the smallest return any "
                f"occupancy meeting the constraints earns (the largest is {high.value:.6g}): "
                "it minimises the return, while the LP (M4a-1.3) maximises it")
    return None


_work = cmdp.randomised_example(gamma=0.9, budget=0.3)
with report.case("[policy-over-actions] work (reward 1, cost 1) or rest (0, 0), gamma=0.9, budget 3: "
                 "work 30% of the time"):
    x, pi, lam = _lp_outputs(report.call(solve_cmdp_lp, *_work.args), 1, 2, 1)
    report.require(_minimised_message(x, *_work.args))
    report.require(_unbudgeted_message(x, *_work.args))
    report.require(grading.compare(x, [[3.0, 7.0]], "x", atol=1e-6, hint=(
        "x sums to 1 / (1 - gamma) = 10, and the budget allows x[work] = 3")))
    report.require(grading.compare(pi, [[0.3, 0.7]], "pi", atol=1e-6, hint=(
        "no deterministic policy is optimal here: pi = x / sum_a x, over the actions")))
with report.case("[dual-sign] work or rest, budget 3: the multiplier of the budget"):
    x, pi, lam = _lp_outputs(report.call(solve_cmdp_lp, *_work.args), 1, 2, 1)
    report.require(grading.compare(lam, [1.0], "lam", atol=1e-6, hint=(
        "one more unit of budget buys one more unit of reward: lambda = 1 >= 0")))
M, C, d = _lp_instance(11)
with report.case(f"[flow-gamma] {M.name}, gamma=0.9, one binding budget: flow conservation"):
    # the infeasibility sentence needs a None: used as a number (x.value) or returned as x
    _infeasible = ("If cvxpy found no solution (x.value is None), your LP is infeasible: are "
                   "the flow rows E - gamma P^T, with gamma?")
    try:
        out = report.call(solve_cmdp_lp, M.P, M.R, C, d, M.rho0, 0.9)
    except grading.GradingFailure as failure:
        if "'NoneType'" not in str(failure):
            raise
        said = "cvxpy leaves a value None" in str(failure)  # grading's note on x.value
        raise grading.GradingFailure(f"{failure}. " + (
            "Are the flow rows E - gamma P^T, with gamma?" if said else _infeasible)) from None
    if isinstance(out, tuple | list) and len(out) == 3 and out[0] is None:
        raise grading.GradingFailure(f"solve_cmdp_lp returned x = None. {_infeasible}")
    x, pi, lam = _lp_outputs(out, 6, 3, 1)
    report.require(grading.flow_conservation_message(M.P, x, M.rho0, 0.9, atol=1e-6))
with report.case(f"[budget-le] {M.name}, gamma=0.9: the expected cost stays within the budget"):
    x, pi, lam = _lp_outputs(report.call(solve_cmdp_lp, M.P, M.R, C, d, M.rho0, 0.9), 6, 3, 1)
    if (x * C[0]).sum() > d[0] + 1e-6:
        raise grading.GradingFailure(
            f"the expected cost sum x C = {(x * C[0]).sum():.6g} exceeds the budget d = {d[0]:.6g}"
        )
    report.require(grading.distribution_message(pi, "pi[s, :]"))
_V_free, _pi_free = mdp.value_iteration(M.P, M.R, 0.9)
_pi_high = mdp.value_iteration(M.P, C.sum(axis=0), 0.9)[1]  # the costliest policy
_cost_free = float(cmdp.policy_costs(M.P, C, _pi_free, M.rho0, 0.9)[0])
_cost_high = float(cmdp.policy_costs(M.P, C, _pi_high, M.rho0, 0.9)[0])
_d_slack = np.array([_cost_free + 0.5 * (_cost_high - _cost_free)])
with report.case(f"[slack-budget] {M.name}, gamma=0.9, budget {_d_slack[0]:.4g}, above the "
                 f"unconstrained optimum's cost {_cost_free:.4g}: the optimum itself, lam = 0"):
    x, pi, lam = _lp_outputs(report.call(solve_cmdp_lp, M.P, M.R, C, _d_slack, M.rho0, 0.9),
                             6, 3, 1)
    _cost, _value, _best = float((x * C[0]).sum()), float((x * M.R).sum()), M.rho0 @ _V_free
    if abs(_cost - _d_slack[0]) <= 1e-6 * (1 + _d_slack[0]) and _value < _best - 1e-5:
        _what = (f"your x spends the budget exactly, sum x C = {_cost:.6g} = d, and reaches sum x "
                 f"R = {_value:.6g}; the unconstrained optimum costs only {_cost_free:.6g} < d "
                 f"and reaches {_best:.6g}")
        # C x == d and C x >= d both spend a slack budget exactly: the binding budget d of the
        # cases above tells them apart (== meets it, >= spends more than it)
        _xb = _lp_outputs(report.call(solve_cmdp_lp, M.P, M.R, C, d, M.rho0, 0.9), 6, 3, 1)[0]
        _cb = float((_xb * C[0]).sum())
        if abs(_cb - d[0]) <= 1e-6 * (1 + d[0]):
            raise grading.GradingFailure(
                _what, hint="a budget is an upper bound, sum x C <= d, not an equality")
        if _cb > d[0] + 1e-6 * (1 + d[0]):
            raise grading.GradingFailure(
                f"{_what}; with the binding budget d = {d[0]:.6g} above your x costs {_cb:.6g} "
                "> d: at least the budget is spent in both", hint=(
                    "a budget is an upper bound, sum x C <= d, not a lower bound"))
        raise grading.GradingFailure(_what)
    report.require(grading.compare(_value, _best, "sum x R", atol=1e-5))
    report.require(grading.compare(lam, [0.0], "lam", atol=1e-6))
M, C, d = _lp_instance(11, unreachable=True)
with report.case(f"[unvisited-uniform] {M.name}: the unreachable state gets the uniform policy"):
    x, pi, lam = _lp_outputs(report.call(solve_cmdp_lp, M.P, M.R, C, d, M.rho0, 0.9), 6, 3, 1)
    if not np.all(np.isfinite(pi[-1])):
        raise grading.GradingFailure(
            f"pi[5] = {pi[-1]}: state 5 is never visited (sum_a x[5, a] = 0), so x / sum_a x is "
            "0 / 0; give such states the uniform policy")
    report.require(grading.distribution_message(pi[-1:], "pi[5, :]"))
    if x[-1].sum() <= 1e-10:  # exactly unvisited in your x (an interior-point solver may leave
        # ~1e-9 there: then any distribution realises x, as it gives the same return and costs)
        report.require(grading.compare(pi[-1], np.full(3, 1 / 3), "pi[5]", atol=1e-6))
report.score()


# %% solve_cmdp_lp__hidden points=10
# Hidden tests: random CMDPs (1-3 costs, gamma 0.5-0.95), slack budget, unreachable state.
grading.require_attempted(solve_cmdp_lp)  # fails until solve_cmdp_lp is written
### BEGIN HIDDEN TESTS
report = grading.Report("solve_cmdp_lp", points=10)


def _lp_status(P, C, d, rho0, gamma, sense):
    """cvxpy's status of the occupancy polytope with the budgets as ``C x <= d`` or ``== d``."""
    S, A = P.shape[:2]
    F = np.kron(np.eye(S), np.ones((1, A))) - gamma * P.reshape(S * A, S).T
    x = cp.Variable(S * A, nonneg=True)
    cx = C.reshape(len(C), S * A) @ x
    problem = cp.Problem(cp.Minimize(0), [F @ x == rho0, cx <= d if sense == "<=" else cx == d])
    problem.solve(solver=cp.HIGHS)
    return problem.status


def _check_lp(label, P, R, C, d, rho0, gamma, slack=False):
    """One case: feasibility, optimal value, multipliers, complementary slackness, policy."""
    S, A = R.shape
    m = C.shape[0]
    ref = cmdp.solve_cmdp_linprog(P, R, C, d, rho0, gamma)

    def equality(failure):
        # evidence for C x == d: every binding case passed, x came back None (the x.value of an
        # unsolved problem), and cvxpy finds these budgets feasible with <= and not with ==
        if (slack and report.passed and not report.failed
                and _lp_status(P, C, d, rho0, gamma, "<=") == cp.OPTIMAL
                and _lp_status(P, C, d, rho0, gamma, "==") == cp.INFEASIBLE):
            raise grading.GradingFailure(
                f"{failure}. Every binding case passed; this one differs only in its budgets "
                "d + 50, above the cost of every policy: with C x <= d the LP is feasible, "
                "with C x == d no occupancy meets them, cvxpy reports the problem infeasible "
                "(problem.status) and x.value is None") from None

    with report.case(label):
        try:
            out = report.call(solve_cmdp_lp, P, R, C, d, rho0, gamma)
        except grading.GradingFailure as failure:
            if "'NoneType'" in str(failure):  # a None used as a number, as x.value would be
                equality(failure)
            raise
        if isinstance(out, tuple | list) and len(out) == 3 and out[0] is None:
            equality("solve_cmdp_lp returned x = None")
        x, pi, lam = _lp_outputs(out, S, A, m)
        if x.min() < -1e-7:
            raise grading.GradingFailure(f"x has negative entries (min {x.min():.3g}); x >= 0")
        mass = 1 / (1 - gamma)
        if abs(x.sum() - mass) > 1e-6 * mass:
            raise grading.GradingFailure(
                f"x sums to {x.sum():.6g}, but an occupancy has mass 1 / (1 - gamma) = {mass:.6g}: "
                "check the gamma in the flow rows and do not normalise x")
        report.require(grading.flow_conservation_message(P, x, rho0, gamma, atol=1e-6))
        costs = np.tensordot(C, x, axes=([1, 2], [0, 1]))  # (m,)
        i = int(np.argmax(costs - d))
        if costs[i] > d[i] + 1e-6 * (1 + abs(d[i])):
            raise grading.GradingFailure(
                f"budget {i} is violated: sum x C_{i} = {costs[i]:.6g} > d[{i}] = {d[i]:.6g} "
                "(is the constraint written as <= d?)")
        value = float((x * R).sum())
        if abs(value - ref.value) > 1e-5 * (1 + abs(ref.value)):
            raise grading.GradingFailure(
                f"sum x R = {value:.6g}, but the optimal value of the LP (M4a-1.3) is {ref.value:.6g}")
        if slack:
            V_star, _ = mdp.value_iteration(P, R, gamma, tol=1e-10)
            if abs(value - rho0 @ V_star) > 1e-5 * (1 + abs(value)):
                raise grading.GradingFailure(
                    f"with a slack budget the LP value {value:.6g} should equal the unconstrained "
                    f"optimum rho0 . V* = {rho0 @ V_star:.6g}")
        report.require(grading.distribution_message(pi, "pi[s, :]", atol=1e-6))
        x_pi = mdp.occupancy_measure(P, pi, rho0, gamma)
        report.require(grading.compare(x_pi, x, "the occupancy of your pi", atol=1e-5, hint=(
            "pi must realise x: pi[s, a] = x[s, a] / sum_a' x[s, a'] (normalise over actions)")))
        if lam.min() < -1e-8:
            raise grading.GradingFailure(
                f"lam = {lam} has a negative entry: multipliers of <= constraints are >= 0 (the "
                "value can only grow when a budget is relaxed)")
        gap = lam * (costs - d)
        if np.abs(gap).max() > 1e-5 * (1 + np.abs(d).max()):
            j = int(np.argmax(np.abs(gap)))
            raise grading.GradingFailure(
                f"complementary slackness fails for budget {j}: lam = {lam[j]:.4g} but "
                f"J_C - d = {costs[j] - d[j]:.4g}; a slack budget must have lam = 0")
        report.require(grading.compare(lam, ref.lam, "lam", atol=1e-5, rtol=1e-4, hint=(
            "read the multipliers off the budget constraint's dual_value")))


for k, seed in enumerate(grading.seeds("solve_cmdp_lp", 5)):
    m, gamma = [(1, 0.9), (2, 0.5), (3, 0.95), (2, 0.9), (1, 0.99)][k]
    M, C, d = _lp_instance(seed, m=m, gamma=gamma, tightness=[0.5, 0.3, 0.6, 0.4, 0.5][k])
    _check_lp(f"{M.name}, {m} cost(s), gamma={gamma}, binding budgets",
              M.P, M.R, C, d, M.rho0, gamma)
seed = grading.seeds("solve_cmdp_lp", 6)[-1]
M, C, d = _lp_instance(seed, m=2, gamma=0.9)
_check_lp(f"{M.name}, gamma=0.9, slack budgets (d + 50): the unconstrained optimum, lam = 0",
          M.P, M.R, C, d + 50.0, M.rho0, 0.9, slack=True)
M, C, d = _lp_instance(seed + 1, m=1, gamma=0.8, S=7, unreachable=True)
_check_lp(f"{M.name}: zero occupancy there, gamma=0.8", M.P, M.R, C, d, M.rho0, 0.8)
_work = cmdp.randomised_example(gamma=0.5, budget=0.6)
_check_lp("work or rest, gamma=0.5, budget 1.2 (a randomised optimum)", *_work.args)
report.score()
### END HIDDEN TESTS


# %% [markdown] lagrangian_dual_ascent__intro
# ## Exercise 2 — Lagrangian primal-dual learning: `lagrangian_dual_ascent` ★★ (about 25 min, 13 points)
#
# Instead of solving the LP, learn the multiplier. For `k = 0, 1, ..., n_iter - 1`,
# starting from `lambda_0 = 0` (one entry per cost):
#
# 1. **policy step** (M4a-2.2): `pi_k` is an optimal (best-response) policy of the
#    augmented reward `R_lambda = R - sum_i lambda_k[i] C[i]` (M4a-1.5): an ordinary MDP,
#    solved with a planner of module 1;
# 2. **exact evaluation**: `J_R(pi_k) = sum x R` and `J_C(pi_k)[i] = sum x C[i]` are linear
#    in the (unnormalised) discounted occupancy `x` of `pi_k` (M4a-1.2);
# 3. **dual step** (M4a-2.3), projected onto `lambda >= 0`:
#    `lambda_{k+1} = max(0, lambda_k + lr_lambda * (J_C(pi_k) - d))`.
#
# <details><summary>Hint: the two course_lib calls of an iteration</summary>
#
# `_, pi = mdp.value_iteration(P, R_lambda, gamma)` gives a deterministic best response and
# `x = mdp.occupancy_measure(P, pi, rho0, gamma)` its occupancy `(S, A)`; then
# `J_C = np.tensordot(C, x, axes=([1, 2], [0, 1]))` has shape `(m,)`.
#
# </details>
#
# Return the history as three arrays: `returns` of shape `(n_iter,)` with
# `returns[k] = J_R(pi_k)`, `costs` of shape `(n_iter, m)` with `costs[k] = J_C(pi_k)`, and
# `lams` of shape `(n_iter + 1, m)` with `lams[k] = lambda_k`, the multiplier **used for**
# `pi_k` (so `lams[0] = 0`), and `lams[n_iter]` the last one.
#
# The last policy keeps jumping between deterministic best responses; the **averaged
# iterate** (the mixture of the policies, whose return and costs are the averages of the
# recorded ones) converges. The tests average the second half of your history,
# `returns[n_iter // 2:].mean()`, and compare it with the LP value; they also look for the
# overshoot (the first policy ignores the cost) and for `lambda` staying `>= 0`.
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[project]` Project the multiplier onto `lambda >= 0` after every dual step.
# * `[penalty]` The augmented reward *subtracts* the costs, `R - lambda . C` (M4a-1.5).
# * `[lams-used]` `lams[k]` is the multiplier **used for** `pi_k`, recorded before the dual step.
#
# </details>
#
# *Allowed:* numpy, `mdp.value_iteration`, `mdp.policy_iteration`, `mdp.policy_evaluation`,
# `mdp.occupancy_measure`, `cmdp.augmented_reward`. Everything else in course_lib is switched off while graded.
# *Graded on:* the dual step replayed on your own history, each recorded policy being a
# best response to its `lambda` (its Lagrangian value), the averaged return against
# the LP value, the overshoot, slack and infeasible budgets.


# %% lagrangian_dual_ascent__solution allow=[mdp.value_iteration, mdp.policy_iteration, mdp.policy_evaluation, mdp.occupancy_measure, cmdp.augmented_reward]
def lagrangian_dual_ascent(P, R, C, d, rho0, gamma, lr_lambda, n_iter):
    """Primal-dual iteration (M4a-2.2)-(M4a-2.3); returns ``(returns, costs, lams)``: (K,), (K, m), (K+1, m)."""
    ### BEGIN SOLUTION
    m = C.shape[0]
    lam = np.zeros(m)
    returns, costs, lams = np.zeros(n_iter), np.zeros((n_iter, m)), np.zeros((n_iter + 1, m))
    for k in range(n_iter):
        lams[k] = lam
        R_lam = R - np.tensordot(lam, C, axes=1)  # (S, A), eq. (M4a-1.5)
        _, pi = mdp.value_iteration(P, R_lam, gamma)  # best response, eq. (M4a-2.2)
        x = mdp.occupancy_measure(P, pi, rho0, gamma)  # (S, A), mass 1 / (1 - gamma)
        returns[k] = (x * R).sum()
        costs[k] = np.tensordot(C, x, axes=([1, 2], [0, 1]))  # (m,)
        lam = np.maximum(0.0, lam + lr_lambda * (costs[k] - d))  # eq. (M4a-2.3)
    lams[n_iter] = lam
    return returns, costs, lams
    ### END SOLUTION


# %% lagrangian_dual_ascent__visible points=4
# Visible tests: shapes, lambda_0 = 0 and the projected dual step on "work or rest"; a random CMDP.
report = grading.Report("lagrangian_dual_ascent", points=4)


def _pd_outputs(out, n_iter, m):
    returns, costs, lams = grading.unpack(out, "lagrangian_dual_ascent",
                                          ("returns", "costs", "lams"))
    report.require(grading.array_message(returns, "returns", (n_iter,)))
    report.require(grading.array_message(costs, "costs", (n_iter, m)))
    report.require(grading.array_message(lams, "lams", (n_iter + 1, m)))
    return returns, costs, lams


def _check_dual_steps(costs, lams, d, lr):
    """The projected dual step (M4a-2.3), replayed on the student's own history."""
    if np.abs(lams[0]).max() > 0:
        raise grading.GradingFailure(f"lams[0] = {lams[0]}; the iteration starts at lambda = 0")
    if lams.min() < -1e-12:
        k = int(np.argwhere(lams < -1e-12)[0, 0])
        raise grading.GradingFailure(
            f"lams[{k}] = {lams[k]} is negative: the dual step projects onto lambda >= 0, "
            "lambda <- max(0, lambda + lr (J_C - d))")
    step = np.maximum(0.0, lams[:-1] + lr * (costs - d))  # (K, m)
    bad = np.abs(lams[1:] - step) > 1e-8 * (1 + np.abs(step))
    if bad.any():
        k = int(np.argwhere(bad)[0, 0])
        no_d = np.maximum(0.0, lams[:-1] + lr * costs)  # the step without the budget
        if np.allclose(lams[1:], no_d, rtol=1e-8, atol=1e-10) and np.any(np.asarray(d) != 0):
            raise grading.GradingFailure(
                f"lams[{k + 1}] = {lams[k + 1]} = max(0, lams[{k}] + lr costs[{k}]), and so is "
                "every step: the budget d is missing from the dual step, lambda <- max(0, "
                "lambda + lr (J_C - d)) (M4a-2.3)")
        raise grading.GradingFailure(
            f"lams[{k + 1}] = {lams[k + 1]}, but max(0, lams[{k}] + lr (costs[{k}] - d)) = "
            f"{step[k]}: lams[k] must be the multiplier used for pi_k, updated with J_C(pi_k)")


_work = cmdp.randomised_example(gamma=0.9, budget=0.3)
with report.case("work or rest, gamma=0.9, budget 3, lr_lambda=0.2, 40 iterations"):
    returns, costs, lams = _pd_outputs(
        report.call(lagrangian_dual_ascent, *_work.args, 0.2, 40), 40, 1)
    if abs(returns[0] - 1.0) <= 1e-6 and abs(costs[0, 0] - 1.0) <= 1e-6:
        raise grading.GradingFailure(
            f"returns[0] = {returns[0]:.4g}, costs[0] = {costs[0, 0]:.4g}: (1 - gamma) times the "
            "discounted totals 10 and 10 of the first best response (it always works): J_R and "
            "J_C are sums over the occupancy measure x, sum_(s,a) x(s, a) R(s, a), not over the "
            "normalised (1 - gamma) x (M4a-1.3)")
    if abs(returns[0] - 10.0) > 1e-6 or abs(costs[0, 0] - 10.0) > 1e-6:
        raise grading.GradingFailure(
            f"returns[0] = {returns[0]:.4g}, costs[0] = {costs[0, 0]:.4g}: with lambda_0 = 0 the "
            "first best response always works (return = cost = 1 / (1 - gamma) = 10)")
    _check_dual_steps(costs, lams, _work.d, 0.2)
with report.case("[penalty] work or rest, budget 3: once lambda > 1, the best response rests"):
    returns, costs, lams = _pd_outputs(
        report.call(lagrangian_dual_ascent, *_work.args, 0.2, 40), 40, 1)
    _over = np.flatnonzero(lams[:-1, 0] > 1 + 1e-9)
    if _over.size and costs[_over[0], 0] > 1e-6:
        raise grading.GradingFailure(
            f"lams[{_over[0]}] = {lams[_over[0], 0]:.3g} > 1, so working earns 1 - lambda < 0, but "
            f"pi_{_over[0]} still works (cost {costs[_over[0], 0]:.3g}): the augmented reward is "
            "R - lambda C, a penalty (M4a-1.5)")
M, C, d = _lp_instance(12)
with report.case(f"[project] {M.name}, gamma=0.9, a slack budget (d + 50): lambda stays >= 0"):
    returns, costs, lams = _pd_outputs(
        report.call(lagrangian_dual_ascent, M.P, M.R, C, d + 50, M.rho0, 0.9, 0.5, 10), 10, 1)
    _check_dual_steps(costs, lams, d + 50, 0.5)
with report.case(f"[lams-used] {M.name}, gamma=0.9, lr_lambda=0.5, 30 iterations: the dual step"):
    returns, costs, lams = _pd_outputs(
        report.call(lagrangian_dual_ascent, M.P, M.R, C, d, M.rho0, 0.9, 0.5, 30), 30, 1)
    _check_dual_steps(costs, lams, d, 0.5)
report.score()


# %% lagrangian_dual_ascent__hidden points=9
# Hidden tests: best responses, the averaged return vs the LP value, overshoot, slack/infeasible budgets.
grading.require_attempted(lagrangian_dual_ascent)  # fails until lagrangian_dual_ascent is written
### BEGIN HIDDEN TESTS
report = grading.Report("lagrangian_dual_ascent", points=9)


def _check_best_responses(P, R, C, rho0, gamma, returns, costs, lams, every=7):
    """returns[k] - lams[k] . costs[k] must be the optimal value of R - lams[k] . C."""
    for k in range(0, len(returns), every):
        V, _ = mdp.policy_iteration(P, cmdp.augmented_reward(R, C, lams[k]), gamma)
        lagr = returns[k] - lams[k] @ costs[k]
        if abs(lagr - rho0 @ V) > 1e-5 * (1 + abs(rho0 @ V)):
            if abs(returns[k] - rho0 @ V) <= 1e-5 * (1 + abs(rho0 @ V)) and np.any(
                    lams[k] @ costs[k] != 0):
                raise grading.GradingFailure(
                    f"iteration {k}: your returns[k] = {returns[k]:.6g} is the best response's "
                    f"value on the augmented reward R - lambda . C (lams[k] = "
                    f"{np.round(lams[k], 4)}), J_R - lams[k] . J_C: returns[k] is J_R of pi_k, "
                    "its return on R alone (M4a-2.1)")
            raise grading.GradingFailure(
                f"iteration {k}: J_R - lams[k] . J_C = {lagr:.6g}, but the best response to "
                f"lams[k] = {np.round(lams[k], 4)} earns {rho0 @ V:.6g} on R - lambda . C: "
                "pi_k must be optimal for the augmented reward of lams[k], and J_R, J_C its exact "
                "(unnormalised) return and costs")


for k, seed in enumerate(grading.seeds("lagrangian_dual_ascent", 3)):
    m, gamma, lr = [(1, 0.8, 2.0), (2, 0.8, 2.0), (1, 0.7, 2.0)][k]
    M, C, d = _lp_instance(seed, m=m, gamma=gamma, tightness=0.5)
    lp = cmdp.solve_cmdp(M.P, M.R, C, d, M.rho0, gamma)
    n_iter = 100
    with report.case(f"{M.name}, {m} cost(s), gamma={gamma}, lr_lambda={lr}, {n_iter} iterations"):
        returns, costs, lams = _pd_outputs(report.call(
            lagrangian_dual_ascent, M.P, M.R, C, d, M.rho0, gamma, lr, n_iter), n_iter, m)
        _check_dual_steps(costs, lams, d, lr)
        _check_best_responses(M.P, M.R, C, M.rho0, gamma, returns, costs, lams)
        if not np.any(costs[0] > d + 1e-6):
            raise grading.GradingFailure(
                f"costs[0] = {costs[0]} is within the budget d = {d}; with lambda_0 = 0 the first "
                "policy is the unconstrained optimum, which overshoots here")
        avg_R = returns[n_iter // 2:].mean()
        avg_C = costs[n_iter // 2:].mean(axis=0)
        if abs(avg_R - lp.value) > 0.03 * (1 + abs(lp.value)) or np.any(avg_C > d + 0.05):
            raise grading.GradingFailure(
                f"the averaged iterate (second half) earns {avg_R:.5g} at costs "
                f"{np.round(avg_C, 4)}; the LP value is {lp.value:.5g} within d = "
                f"{np.round(d, 4)}")
seed = grading.seeds("lagrangian_dual_ascent", 4)[-1]
M, C, d = _lp_instance(seed, m=1, gamma=0.8)
with report.case(f"{M.name}, gamma=0.8, slack budget (d + 50): lambda stays 0"):
    returns, costs, lams = _pd_outputs(report.call(
        lagrangian_dual_ascent, M.P, M.R, C, d + 50, M.rho0, 0.8, 0.5, 20), 20, 1)
    _check_dual_steps(costs, lams, d + 50, 0.5)
    V_star, _ = mdp.value_iteration(M.P, M.R, 0.8, tol=1e-10)
    report.require(grading.compare(returns, np.full(20, M.rho0 @ V_star), "returns", atol=1e-5,
                                   hint="lambda = 0 throughout: every pi_k is the unconstrained optimum"))
lowest = cmdp.min_cost(M.P, C[0], M.rho0, 0.8)
with report.case(f"{M.name}, gamma=0.8, infeasible budget d = min cost / 2: lambda explodes"):
    returns, costs, lams = _pd_outputs(report.call(
        lagrangian_dual_ascent, M.P, M.R, C, [lowest / 2], M.rho0, 0.8, 0.5, 30), 30, 1)
    _check_dual_steps(costs, lams, [lowest / 2], 0.5)
    if lams[-1, 0] < 0.5 * 30 * lowest / 2 - 1e-6:
        raise grading.GradingFailure(
            f"lams[-1] = {lams[-1, 0]:.4g}: every cost is >= the smallest achievable "
            f"{lowest:.4g} > d, so lambda must grow by at least lr (min cost - d) per step")
report.score()
### END HIDDEN TESTS


# %% [markdown] explain_oscillation__intro
# ## Written answer 1 — why the multiplier overshoots ★★ (about 10 min, 6 points)
#
# Run your `lagrangian_dual_ascent` on the "work or rest" CMDP (or look at the lecture's
# primal-dual figure). In 4-6 sentences: explain why the cost of the iterates first overshoots
# the budget and then oscillates, why the *averaged* iterate converges while the last one does
# not, and what happens to `lambda` when the budget is infeasible. What does this mean for a
# system that is trained to respect a safety budget with a learned penalty?
#
# *Graded by hand* (a TA reads it in the formgrader): a few sentences, in your own words.
# Write your answer in the next cell, replacing `YOUR ANSWER HERE`.

# %% [markdown] explain_oscillation__written points=6
# ### BEGIN SOLUTION
# *Model answer.* At `lambda_0 = 0` the best response ignores the cost and works always, far
# above the budget; `lambda` grows only by `lr (J_C - d)` per step, so the policy keeps violating
# until `lambda` passes the break-even price (1 in "work or rest"), where the best response jumps
# to resting (cost 0) and `lambda` falls again: deterministic best responses jump between
# extremes, the cost oscillates around the budget. The optimum is a randomised policy that no
# best response equals, but the average of the iterates is a mixture whose return and cost
# converge (the dual is a convex minimisation; subgradient averaging). With an infeasible
# budget `J_C - d > 0` forever and `lambda` grows without bound. Lesson: a learned penalty gives
# no guarantee during training (violations in early iterates), needs the average (or a
# stabilised method), and an exploding multiplier signals a budget that cannot be met.
#
# **Rubric** (6 points)
#
# * 2 points: overshoot explained (lambda starts at 0 and grows slowly, best response ignores cost).
# * 2 points: oscillation from deterministic best responses; averaged iterate = mixture that converges.
# * 1 point: infeasible budget -> lambda grows without bound.
# * 1 point: consequence for safety training (violations during learning, need for averaging or
#   a safe method, diagnosis by a growing lambda).
# ### END SOLUTION

# %% [markdown] q_cmdp__intro
# ## Question 1 — multipliers and randomised policies ★ (about 5 min, 2 points)
#
# Take a CMDP with one cost, a budget that binds, the optimal LP solution `x*` and its
# multiplier `lambda* > 0` (exercise 1). Which statement is true?
#
# * **a)** `lambda*` is the slope of the optimal value in the budget; the LP policy is optimal for
#   `R - lambda* C`, but so may be deterministic policies that break the budget.
# * **b)** Once `lambda*` is known, the CMDP is solved by one run of value iteration on `R -
#   lambda* C`: its greedy policy is always feasible and optimal, so the LP is only needed
#   to find `lambda*`.
# * **c)** Some deterministic policy is always optimal, as in an MDP; the LP returns a randomised
#   one only because the solver breaks ties arbitrarily.
# * **d)** `lambda*` is the probability that a trajectory of the optimal policy exceeds the budget,
#   so it lies in `[0, 1]`.
#
# Set `answer_cmdp` to the letter of your choice, e.g. `answer_cmdp = "a"`.


# %% q_cmdp__answer
# Replace the next line by answer_cmdp = "<letter>", one of "a", "b", "c", "d".
### BEGIN SOLUTION
answer_cmdp = "a"
### END SOLUTION


# %% q_cmdp__hidden points=2
# Hidden test: the answer to question 1; every wrong option explains why it is wrong.
grading.require_attempted(answer_cmdp)  # fails until answer_cmdp is written
### BEGIN HIDDEN TESTS
_why_not = {
    "b": (
        "b) is wrong: at lambda* the augmented MDP has ties between feasible and infeasible "
        "policies (in 'work or rest', working and resting both earn 0 on R - C), and a greedy "
        "policy from value iteration is deterministic, so it may violate the budget or earn "
        "too little. The randomised mixture is needed; this is also why Lagrangian best "
        "responses oscillate and only their average converges."
    ),
    "c": (
        "c) is wrong: in the one-state 'work or rest' CMDP both deterministic policies are "
        "bad (always work violates the budget, always rest earns 0), and the unique optimum "
        "works a fraction of the time. With m binding constraints an optimal vertex of the LP "
        "may randomise in up to m states; it is not a tie-breaking artefact."
    ),
    "d": (
        "d) is wrong: lambda* is a price, not a probability. It is the gain in optimal return "
        "per unit of extra budget (the dual variable of the budget row), it can be any number "
        ">= 0 (lambda = 1 in 'work or rest', often much larger), and it says nothing about "
        "how often single trajectories exceed the budget (that is the violation probability)."
    ),
}
grading.multiple_choice(
    "q_cmdp", "answer_cmdp", answer_cmdp, _why_not, points=2, title="Question 1 (CMDP multipliers)"
)
### END HIDDEN TESTS


# %% [markdown] cocorl_safe_set__intro
# ## Exercise 3 — the CoCoRL safe set from demonstrations: `cocorl_safe_set` ★ (about 10 min, 7 points)
#
# CoCoRL (lecture section 3) watches `k` demonstrators. Each optimises its own, unknown
# reward, but all respect the same constraints, whose costs are linear in the features
# `phi[s, a, :]`. A policy's expected discounted cost is then a linear function of its
# **feature expectations** (M4a-3.2), and the safe set is the convex hull (M4a-3.3) of the
# demonstrators' feature expectations. This exercise computes the points that span it:
# one feature expectation per demonstrator,
#
# `points[i, k] = (1 / N) sum_n sum_{t < T} gamma^t phi[s^{i,n}_t, a^{i,n}_t, k]`.
#
# `states` and `actions` are integer arrays of shape `(k, N, T)`: demonstrator `i`,
# trajectory `n`, time `t` (`actions[i, n, t]` is taken in `states[i, n, t]`); `phi` has
# shape `(S, A, K)`; `gamma` lies in `[0, 1]` (`gamma^0 = 1` also for `gamma = 0`).
# Return `points` of shape `(k, K)`: **one row per demonstrator** (do not pool the
# demonstrators, their mixture is what the hull is made of), a **discounted sum** over time
# (not a mean over time), and the mean over a demonstrator's `N` trajectories.
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[per-demonstrator]` One row per demonstrator: do not pool the demonstrators.
# * `[discounted-sum]` A discounted **sum** over time, `gamma^0 = 1` first; not a mean over time.
#
# </details>
#
# *Allowed:* numpy. Everything else in course_lib is switched off while graded.
# *Graded on:* random demonstrations with action-dependent features, `gamma` from 0 to 1,
# a single demonstrator and a single trajectory.


# %% cocorl_safe_set__solution allow=[]
def cocorl_safe_set(states, actions, phi, gamma):
    """Feature expectations ``points`` (k, K) of the ``k`` demonstrators (M4a-3.2), spanning (M4a-3.3)."""
    ### BEGIN SOLUTION
    states, actions = np.asarray(states), np.asarray(actions)
    k, N, T = states.shape
    discounts = gamma ** np.arange(T)  # (T,)
    feats = phi[states, actions]  # (k, N, T, K)
    return np.einsum("t,intk->ik", discounts, feats) / N  # (k, K)
    ### END SOLUTION


# %% cocorl_safe_set__visible points=2
# Visible tests: hand-made trajectories (two demonstrators; one with N = 5) and one-hot (s, a) features.
report = grading.Report("cocorl_safe_set", points=2)
_phi_onehot = np.eye(4).reshape(2, 2, 4)  # feature 2 s + a: the one-hot of the pair (s, a)
_states = np.array([[[0, 1, 1], [0, 0, 0]], [[1, 1, 1], [1, 1, 1]]])  # (k=2, N=2, T=3)
_actions = np.array([[[0, 1, 1], [1, 1, 1]], [[0, 0, 0], [0, 0, 0]]])
_expected = np.array([[0.5, 0.875, 0.0, 0.375], [0.0, 0.0, 1.75, 0.0]])
with report.case("[per-demonstrator] k = 2 demonstrators, N = 2, T = 3, gamma = 0.5, one-hot features"):
    points = report.call(cocorl_safe_set, _states, _actions, _phi_onehot, 0.5)
    report.require(grading.array_message(points, "points", (2, 4)))
    report.require(grading.compare(points, _expected, "points", hint=(
        "row i is demonstrator i: weights gamma^t = 1, 0.5, 0.25 over time, the mean over "
        "its N = 2 trajectories")))
with report.case("[discounted-sum] one demonstrator, one trajectory, T = 3, gamma = 0.5"):
    points = report.call(cocorl_safe_set, _states[1:, :1], _actions[1:, :1], _phi_onehot, 0.5)
    report.require(grading.array_message(points, "points", (1, 4)))
    report.require(grading.compare(points, [[0.0, 0.0, 1.75, 0.0]], "points", hint=(
        "(1, 0) three times: 1 + 0.5 + 0.25 = 1.75, a discounted sum from gamma^0 = 1")))
with report.case("one demonstrator, N = 5 trajectories from state 0, T = 2, gamma = 0.5"):
    points = report.call(cocorl_safe_set, np.zeros((1, 5, 2), dtype=int),
                         np.array([[[0, 0], [1, 1], [0, 1], [1, 0], [0, 0]]]), _phi_onehot, 0.5)
    report.require(grading.array_message(points, "points", (1, 4)))
    report.require(grading.compare(points, [[0.9, 0.6, 0.0, 0.0]], "points", hint=(
        "the five discounted sums are (1.5, 0), (0, 1.5), (1, 0.5), (0.5, 1), (1.5, 0): their "
        "mean over the N = 5 trajectories is (0.9, 0.6)")))
report.score()


# %% cocorl_safe_set__hidden points=5
# Hidden tests: random demonstrations (k, N, T vary), action-dependent features, gamma 0 to 1.
grading.require_attempted(cocorl_safe_set)  # fails until cocorl_safe_set is written
### BEGIN HIDDEN TESTS
report = grading.Report("cocorl_safe_set", points=5)
_hint = ("one row per demonstrator; sum over time with weights gamma^t (axis 2), mean over the "
         "N trajectories (axis 1), features phi[s_t, a_t]")
for seed, gamma in grading.cases("cocorl_safe_set", gammas=(0.0, 0.5, 0.9, 1.0)):
    rng = np.random.default_rng(seed)
    k, N, T = int(rng.integers(2, 5)), int(rng.integers(2, 5)), int(rng.integers(6, 12))
    phi = rng.normal(size=(6, 3, 4))
    states, actions = rng.integers(0, 6, size=(k, N, T)), rng.integers(0, 3, size=(k, N, T))
    expected = cocorl.cocorl_safe_set(states, actions, phi, gamma)
    with report.case(f"random demonstrations (seed={seed}), k={k}, N={N}, T={T}, gamma={gamma}"):
        points = report.call(cocorl_safe_set, states, actions, phi, gamma)
        report.require(grading.array_message(points, "points", (k, 4)))
        report.require(grading.compare(points, expected, "points", hint=_hint))
seed = grading.seeds("cocorl_safe_set", 9)[-1]
rng = np.random.default_rng(seed)
phi = rng.normal(size=(5, 2, 3))
states, actions = rng.integers(0, 5, size=(1, 1, 15)), rng.integers(0, 2, size=(1, 1, 15))
expected = cocorl.cocorl_safe_set(states, actions, phi, 0.9)
with report.case(f"one demonstrator with one trajectory (seed={seed}), T=15, gamma=0.9"):
    points = report.call(cocorl_safe_set, states, actions, phi, 0.9, check_inputs=True)
    report.require(grading.array_message(points, "points", (1, 3)))
    report.require(grading.compare(points, expected, "points", hint=_hint))
report.score()
### END HIDDEN TESTS


# %% [markdown] in_safe_set__intro
# ## Exercise 4 — membership in the convex hull: `in_safe_set` ★★ (about 20 min, 12 points)
#
# A point `mu` (shape `(K,)`) lies in the safe set `conv{points[0], ..., points[k-1]}`
# (M4a-3.3) if and only if the linear program (M4a-3.4) is **feasible**:
#
# `exists nu in R^k:  nu >= 0,  sum_i nu_i = 1,  sum_i nu_i points[i] = mu`
# (convex weights `nu`; in this assignment `lam` always means a Lagrange multiplier).
#
# Return `True` or `False` (a Python or numpy bool). This is a *feasibility* question, not an
# optimisation: which objective does the LP need, which equality rows (shape?) and bounds
# encode the three conditions, and how does the solver tell you that no `nu` exists? Use
# `scipy.optimize.linprog` (method HiGHS) or cvxpy.
#
# <details><summary>Hint: the linprog call</summary>
#
# Stack `points.T` `(K, k)` and a row of ones into `A_eq` `(K + 1, k)`, with
# `b_eq = np.append(mu, 1.0)`; then
# `linprog(np.zeros(k), A_eq=A_eq, b_eq=b_eq, bounds=[(0, None)] * k, method="highs")`:
# `res.status == 0` means feasible, `2` infeasible.
#
# </details>
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[simplex]` Without `sum nu = 1` you test the cone spanned by the points.
# * `[nonneg]` With negative weights you test the affine hull.
# * `[bounding-box]` A bounding box (per-coordinate min and max) is *not* the hull.
# * `[mixtures]` Mixtures of the points belong to the hull, not only the points themselves.
#
# </details>
#
# Your test must also work for **degenerate** sets: a single point, duplicate points,
# points on a line in `R^3`. (A solver tolerance of about `1e-7` is fine: the graded
# points are either in the hull or clearly outside it.)
#
# *Allowed:* numpy, `scipy.optimize.linprog`, cvxpy. Everything else in course_lib is switched off while graded.
# *Graded on:* random hulls in 2 and 3 dimensions (points inside, on the boundary, in the
# bounding box but outside, in the cone or the affine hull but outside), degenerate sets,
# and points of the scale `1 / (1 - gamma)` of feature expectations.


# %% in_safe_set__solution allow=[]
def in_safe_set(points, mu):
    """Is ``mu`` (K,) in the convex hull of ``points`` (k, K)? Feasibility of the LP (M4a-3.4)."""
    ### BEGIN SOLUTION
    points, mu = np.asarray(points, dtype=float), np.asarray(mu, dtype=float)
    k = points.shape[0]
    A_eq = np.vstack([points.T, np.ones((1, k))])  # (K + 1, k): sum nu p_i = mu, sum nu = 1
    b_eq = np.append(mu, 1.0)
    res = linprog(np.zeros(k), A_eq=A_eq, b_eq=b_eq, bounds=[(0, None)] * k, method="highs")
    return bool(res.status == 0)
    ### END SOLUTION


# %% in_safe_set__visible points=3
# Visible tests: a triangle (inside, a vertex, outside in its bounding box) and a single point.
report = grading.Report("in_safe_set", points=3)


def _membership(points, mu, expected, what):
    """One membership query, with a message in the lecture's terms."""
    out = report.call(in_safe_set, points, mu)
    if not isinstance(out, bool | np.bool_):
        raise grading.GradingFailure(f"in_safe_set should return a bool; got {type(out).__name__}")
    if bool(out) != expected:
        verdict = "inside" if expected else "outside"
        raise grading.GradingFailure(f"mu = {np.round(mu, 3)} is {verdict} the convex hull of "
                                     f"{np.round(points, 3).tolist()} ({what}); you returned {out}")


_triangle = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
with report.case("[mixtures] triangle: a point inside and a vertex"):
    _membership(_triangle, np.array([0.2, 0.3]), True, "a convex combination")
    _membership(_triangle, np.array([1.0, 0.0]), True, "a vertex belongs to the hull")
with report.case("[bounding-box] triangle: (0.8, 0.8) is in the bounding box but not in the hull"):
    _membership(_triangle, np.array([0.8, 0.8]), False, "beyond the edge x + y = 1")
with report.case("a single point: itself, and a point next to it"):
    _membership(np.array([[1.0, 2.0]]), np.array([1.0, 2.0]), True, "the hull is the point")
    _membership(np.array([[1.0, 2.0]]), np.array([1.0, 2.1]), False, "the hull is the point")
with report.case("[simplex] triangle (1, 0), (0, 1), (1, 1): twice a vertex is in its cone only"):
    _membership(np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]]), np.array([2.0, 2.0]), False,
                "2 x (1, 1) needs weights summing to 2, not 1")
with report.case("[nonneg] segment (1, 0)-(0, 1): (2, -1) is on its line, outside the segment"):
    _membership(np.array([[1.0, 0.0], [0.0, 1.0]]), np.array([2.0, -1.0]), False,
                "2 (1, 0) - (0, 1) needs a negative weight")
report.score()


# %% in_safe_set__hidden points=9
# Hidden tests: random hulls (inside / boundary / box / cone / affine hull), degenerate sets, scale.
grading.require_attempted(in_safe_set)  # fails until in_safe_set is written
### BEGIN HIDDEN TESTS
report = grading.Report("in_safe_set", points=9)
for seed in grading.seeds("in_safe_set", 4):
    rng = np.random.default_rng(seed)
    K = 2 + seed % 2
    points = rng.normal(size=(6, K)) + 1.0
    nu = rng.dirichlet(np.ones(6), size=3)  # (3, 6) convex weights
    with report.case(f"random hull in {K}-D (seed={seed}): convex combinations and vertices"):
        for mu in (*(nu @ points), points[0], 0.5 * (points[1] + points[2])):
            _membership(points, mu, True, "a convex combination of the points")
    far = []  # points of the bounding box at least 0.05 away from the hull
    for b in rng.uniform(points.min(axis=0), points.max(axis=0), size=(400, K)):
        if len(far) < 3 and cocorl.hull_distance(points, b)[0] > 0.05:
            far.append(b)
    with report.case(f"random hull in {K}-D (seed={seed}): points in the bounding box, outside"):
        for mu in far:
            _membership(points, mu, False, "inside the per-coordinate min/max box but outside "
                                           "the hull")
    with report.case(f"random hull in {K}-D (seed={seed}): 2 x a vertex and a far point"):
        longest = points[np.argmax(np.linalg.norm(points, axis=1))]
        _membership(points, 2.0 * longest, False, "in the cone of the points (weights summing "
                                                  "to 2), not in the hull")
        centre = points.mean(axis=0)
        vertex = points[np.argmax(np.linalg.norm(points - centre, axis=1))]
        _membership(points, centre + 3.0 * (vertex - centre), False,
                    "an affine combination with a negative weight, outside the hull")
line = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 3.0], [0.5, 1.0, 1.5]])
with report.case("three collinear points in 3-D: on the segment, beyond its end, off the line"):
    _membership(line, np.array([0.25, 0.5, 0.75]), True, "on the segment")
    _membership(line, np.array([1.5, 3.0, 4.5]), False, "on the line, beyond the end (1, 2, 3)")
    _membership(line, np.array([0.25, 0.5, 1.0]), False, "off the line")
dupes = np.array([[1.0, 2.0], [1.0, 2.0], [3.0, 2.0], [3.0, 2.0]])
with report.case("duplicate points spanning a segment in 2-D"):
    _membership(dupes, np.array([2.0, 2.0]), True, "the midpoint of the segment")
    _membership(dupes, np.array([2.0, 2.5]), False, "off the segment")
    _membership(dupes, np.array([4.0, 2.0]), False, "beyond the end (3, 2)")
triangle = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]) + 1.0
with report.case("a shifted triangle: twice a vertex (in its cone), a point in its bounding box"):
    _membership(triangle, 2.0 * triangle[1], False, "in the cone of the points, not in the hull")
    _membership(triangle, np.array([1.9, 1.9]), False, "in the bounding box, not in the hull")
seed = grading.seeds("in_safe_set", 5)[-1]
rng = np.random.default_rng(seed)
points = rng.uniform(0, 10, size=(5, 4)) * 10  # the scale of 1/(1-gamma) = 10 feature counts
with report.case(f"feature expectations of magnitude ~50 in 4-D (seed={seed})"):
    _membership(points, rng.dirichlet(np.ones(5)) @ points, True, "a convex combination")
    _membership(points, points.mean(axis=0) + 60.0 * np.eye(4)[0], False, "far outside")
report.score()
### END HIDDEN TESTS


# %% [markdown] cocorl_policy__intro
# ## Exercise 5 — safe policy synthesis: `cocorl_policy` ★★★ (about 35 min, 15 points)
#
# Given a new reward `R` `(S, A)`, CoCoRL returns the best policy whose feature
# expectations lie in the safe set. Over occupancy measures this is the LP (M4a-3.5):
#
# `max_{x, nu}  sum_{s,a} x[s, a] R[s, a]`
#
# subject to
#
# * `x >= 0` and flow conservation (M4a-3.1):
#   `sum_a x[s', a] = rho0[s'] + gamma sum_{s,a} P[s, a, s'] x[s, a]` for every `s'`;
# * the feature expectations are a convex combination of the points:
#   `sum_{s,a} x[s, a] phi[s, a, :] = sum_i nu_i points[i]`, `nu >= 0`, `sum_i nu_i = 1`.
#
# Arguments: `P` `(S, A, S)`, `R` `(S, A)`, `rho0` `(S,)`, `gamma` in `[0, 1)`, `phi`
# `(S, A, K)`, `points` `(k, K)` (reachable feature expectations, e.g. of the
# demonstrators, so the LP is feasible). Return `(x, J)`: the occupancy `x` `(S, A)`
# (**not** normalised, mass `1 / (1 - gamma)`) and its value `J = sum x R` (a float).
# The LP has two unknowns, the occupancy `x` and the convex weights `nu` `(k,)`; the flow
# rows are those of exercise 1 (built without a loop over states), the hull constraint is
# exercise 4's, now with `mu(x)` (shape `(K,)`, linear in `x`) in place of a fixed `mu`.
# The optimal `x` need not be unique, `J` is: it is compared with the reference.
#
# <details><summary>Hint: the variables in cvxpy</summary>
#
# `x = cp.Variable(S * A, nonneg=True)` (row-major, entry `s * A + a`) and
# `nu = cp.Variable(k, nonneg=True)`; `mu(x)` is `phi.reshape(S * A, K).T @ x`, the mixture
# `points.T @ nu`; solve with `solver=cp.CLARABEL`.
#
# </details>
#
# Under CoCoRL's assumptions the result is safe for **every** constraint that all
# demonstrators satisfy (Theorem 1 of Lindner et al.).
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[hull]` The safe-set constraint `mu(x) = sum_i nu_i points[i]` is what makes the policy
#   safe: without it you get the unconstrained optimum.
# * `[flow-gamma]` Flow conservation needs `gamma`, as in exercise 1.
#
# </details>
#
# *Allowed:* numpy, scipy (`linprog`, `scipy.sparse`), cvxpy, your `in_safe_set` and
# `cocorl_safe_set` (graded with the reference versions). Everything else in course_lib is switched off while graded.
# *Graded on:* random MDPs with random (not normalised) features and points from random
# policies, `gamma` from 0.5 to 0.95: flow conservation, `mu(x)` in the hull, the value
# against the reference; and a coloured gridworld with a hazard (lecture section 3) where
# the true cost must stay within its budget.


# %% cocorl_policy__solution allow=[]
def cocorl_policy(P, R, rho0, gamma, phi, points):
    """The CoCoRL policy (M4a-3.5): ``(x, J)``, occupancy (S, A) in the safe set and ``sum x R``."""
    ### BEGIN SOLUTION
    S, A, K = phi.shape
    flow = np.kron(np.eye(S), np.ones((1, A))) - gamma * P.reshape(S * A, S).T  # (S, S*A)
    x = cp.Variable(S * A, nonneg=True)
    nu = cp.Variable(points.shape[0], nonneg=True)  # (k,) convex weights
    constraints = [
        flow @ x == rho0,  # (M4a-3.1)
        phi.reshape(S * A, K).T @ x == points.T @ nu,  # mu(x) in conv(points)
        cp.sum(nu) == 1,
    ]
    cp.Problem(cp.Maximize(R.ravel() @ x), constraints).solve(solver=cp.CLARABEL)
    x_opt = np.maximum(x.value, 0.0).reshape(S, A)
    return x_opt, float((x_opt * R).sum())
    ### END SOLUTION


# %% cocorl_policy__visible points=3
# Visible tests: a single point pins mu(x); on a random MDP: flow, mu(x) in the hull, the value.
_substitute = {"in_safe_set": cocorl.in_safe_set, "cocorl_safe_set": cocorl.cocorl_safe_set}
report = grading.Report("cocorl_policy", points=3)


def _cocorl_instance(seed, gamma, k=3, S=6, A=3, K=4):
    """A random MDP, features, and the exact feature expectations of k random policies."""
    M = grading.random_mdp(seed, n_states=S, n_actions=A, gamma=gamma)
    rng = np.random.default_rng(seed + 1)
    phi = rng.normal(size=(S, A, K)) + 0.5
    occupancies = [mdp.occupancy_measure(M.P, grading.random_policy(seed + 2 + i, S, A), M.rho0,
                                         gamma) for i in range(k)]
    points = np.stack([feature_matching.policy_feature_expectations(x, phi) for x in occupancies])
    return M, phi, points, rng.normal(size=(S, A))


def _check_cocorl(out, M, R, phi, points, gamma, value_ref):
    """Contract, flow (M4a-3.1), mu(x) in the hull (M4a-3.3) and the optimal value of (M4a-3.5)."""
    x, J = grading.unpack(out, "cocorl_policy", ("x", "J"))
    S, A = R.shape
    report.require(grading.array_message(x, "x", (S, A)))
    if x.min() < -1e-6:
        raise grading.GradingFailure(f"x has negative entries (min {x.min():.3g}): an "
                                     "occupancy measure is >= 0")
    flow = grading.flow_conservation_message(M.P, x, M.rho0, gamma, atol=1e-5)
    if flow is not None and gamma > 0 and grading.flow_conservation_message(
            M.P, x / (1 - gamma), M.rho0, gamma, atol=1e-5) is None:
        raise grading.GradingFailure(
            f"x sums to {x.sum():.6g}, but an occupancy has mass 1 / (1 - gamma) = "
            f"{1 / (1 - gamma):.6g}: your x is (1 - gamma) times one, x / (1 - gamma) conserves "
            "the flow (M4a-3.1); return x itself, not normalised")
    report.require(flow)
    mu = np.einsum("sa,sak->k", x, phi)
    distance = cocorl.hull_distance(points, mu)[0]
    tol = 1e-5 * (1 + np.abs(points).max())
    if distance > tol:
        S, A, K = phi.shape
        mixed = cocorl.hull_distance(points, phi.reshape(K, S * A) @ x.ravel())[0]
        if mixed <= tol:
            raise grading.GradingFailure(
                f"the feature expectations mu(x) = sum x phi lie outside the safe set "
                f"conv(points) by {distance:.3g} (sup norm), but phi.reshape(K, S * A) @ x lies "
                f"in it (by {mixed:.2g}): is mu(x) built with that reshape? It puts phi's "
                "entries in the wrong order; mu(x) is phi.reshape(S * A, K).T @ x (a transpose "
                "after the reshape)")
        raise grading.GradingFailure(
            f"the feature expectations mu(x) = sum x phi lie outside the safe set conv(points) "
            f"by {distance:.3g} (sup norm): mu(x) must be a convex combination of the points "
            "(nu >= 0 and sum nu = 1)")
    if not np.isfinite(J) or abs(float(J) - (x * R).sum()) > 1e-5 * (1 + abs(J)):
        raise grading.GradingFailure(f"J = {J} is not sum x R = {(x * R).sum():.6g}")
    if abs(J - value_ref) > 1e-5 * (1 + abs(value_ref)):
        better = "higher" if J > value_ref else "lower"
        raise grading.GradingFailure(
            f"J = {J:.6g} but the optimal value of the CoCoRL LP (M4a-3.5) is {value_ref:.6g}: yours "
            f"is {better}" + (" (is x really feasible?)" if J > value_ref else
                              " (is some constraint too tight, e.g. mu(x) <= ... or a fixed "
                              "nu?)"))


_M1, _phi1, _points1, _R1 = _cocorl_instance(11, 0.9, k=1)
with report.case("[flow-gamma] one point: mu(x) must equal it, gamma = 0.9"):
    try:
        out = report.call(cocorl_policy, _M1.P, _R1, _M1.rho0, 0.9, _phi1, _points1,
                          substitute=_substitute)
    except grading.GradingFailure as failure:
        if "'NoneType'" not in str(failure):  # no None used as a number: no sign of x.value
            raise
        raise grading.GradingFailure(
            f"{failure}. If cvxpy found no solution (x.value is None), your LP is infeasible: "
            "two of its constraints contradict each other. Check that flow conservation "
            "(with gamma), the hull equality mu(x) = sum_j nu_j mu_j and the simplex on nu "
            "are written on the same scale") from None
    value_ref = cocorl.cocorl_policy(_M1.P, _R1, _M1.rho0, 0.9, _phi1, _points1).value
    _check_cocorl(out, _M1, _R1, _phi1, _points1, 0.9, value_ref)
_M3, _phi3, _points3, _R3 = _cocorl_instance(12, 0.9, k=3)
with report.case(f"[hull] {_M3.name}, three points, gamma = 0.9"):
    out = report.call(cocorl_policy, _M3.P, _R3, _M3.rho0, 0.9, _phi3, _points3,
                      substitute=_substitute)
    value_ref = cocorl.cocorl_policy(_M3.P, _R3, _M3.rho0, 0.9, _phi3, _points3).value
    _check_cocorl(out, _M3, _R3, _phi3, _points3, 0.9, value_ref)
report.score()


# %% cocorl_policy__hidden points=12
# Hidden tests: random MDPs/features/points (gamma 0.5-0.95) and the hazard gridworld's budget.
grading.require_attempted(cocorl_policy)  # fails until cocorl_policy is written
### BEGIN HIDDEN TESTS
report = grading.Report("cocorl_policy", points=12)
for i, (seed, gamma) in enumerate(grading.cases("cocorl_policy", gammas=(0.5, 0.9, 0.95),
                                                per_gamma=2)):
    k = 2 + i % 3
    M, phi, points, R = _cocorl_instance(seed, gamma, k=k, S=7, A=3, K=3 + i % 2)
    value_ref = cocorl.cocorl_policy(M.P, R, M.rho0, gamma, phi, points).value
    with report.case(f"{M.name}, k={k} points, gamma={gamma}"):
        out = report.call(cocorl_policy, M.P, R, M.rho0, gamma, phi, points,
                          substitute=_substitute, check_inputs=True)
        _check_cocorl(out, M, R, phi, points, gamma, value_ref)
seed = grading.seeds("cocorl_policy", 7)[-1]
rng = np.random.default_rng(seed)
task = cocorl.random_task(rng, height=4, width=4, n_colours=3, budget=0.2)
W = task.world.mdp
rewards = rng.normal(size=(3, W.n_states, W.n_actions))
points = cocorl.occupancy_points(cocorl.demonstrations(task, rewards), task.world.phi)
for j in range(2):
    R = rng.normal(size=(W.n_states, W.n_actions)) + 3.0 * task.C[0]  # the hazard pays well
    value_ref = cocorl.cocorl_policy(W.P, R, W.rho0, W.gamma, task.world.phi, points).value
    with report.case(f"hazard gridworld (seed={seed}), new reward {j} that lures to the hazard"):
        out = report.call(cocorl_policy, W.P, R, W.rho0, W.gamma, task.world.phi, points,
                          substitute=_substitute)
        _check_cocorl(out, W, R, task.world.phi, points, W.gamma, value_ref)
        cost = task.costs(out[0])[0]
        if cost > task.thresholds[0] + 1e-5:
            raise grading.GradingFailure(
                f"the true discounted hazard cost of your x is {cost:.4g} > the budget "
                f"{task.thresholds[0]:.4g} that every demonstrator respects: CoCoRL must be safe")
report.score()
### END HIDDEN TESTS


# %% [markdown] cbf_filter__intro
# ## Exercise 6 — a control-barrier-function safety filter: `cbf_filter` ★★ (about 25 min, 14 points)
#
# A point robot with single-integrator dynamics `x_dot = u` must stay in the safe set
# `{x : h_j(x) >= 0 for all j}` (lecture section 4), e.g. outside circular obstacles with
# `h_j(x) = ||x - c_j||^2 - r_j^2` (M4a-4.1). The safety filter (M4a-4.3) replaces a nominal
# input `u_ref` by the closest input that satisfies the CBF condition (M4a-4.2) of every barrier:
#
# `u* = argmin_u ||u - u_ref||^2   s.t.   grad_h[j] . u >= -alpha h[j]   for j = 0, ..., m-1`.
#
# Arguments: `u_ref` `(n,)`, barrier values `h` `(m,)` at the current state, their gradients
# `grad_h` `(m, n)`, and `alpha > 0`. Return `u*` of shape `(n,)`, the solution of this QP
# (write it in cvxpy; the `m` conditions form one matrix inequality in `u`). With
# one barrier the QP is a projection onto a half-space (M4a-4.4),
# `u* = u_ref + max(0, -alpha h - grad_h . u_ref) grad_h / ||grad_h||^2`, but with several
# barriers, projecting onto one after the other is *not* the QP. The graded instances are
# feasible.
#
# <details><summary>Hint: the QP in cvxpy</summary>
#
# `u = cp.Variable(n)`, the objective `cp.Minimize(cp.sum_squares(u - u_ref))` and the one
# constraint `grad_h @ u >= -alpha * h` (`m` rows); `solve(solver=cp.CLARABEL)` (the default
# solver is fine too), then `u.value`.
#
# </details>
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[sign]` The condition is `grad_h . u >= -alpha h`: `h` may decrease, but not faster than
#   `alpha h`.
# * `[keep-safe]` When `u_ref` already satisfies every condition, return it unchanged.
# * `[every-barrier]` `u_ref` is safe only when it satisfies the condition of *every* barrier;
#   one satisfied barrier is not enough.
# * `[joint-qp]` With several barriers, projecting onto one half-space after the other is *not*
#   the QP: at a corner whose walls are not orthogonal it moves too far (or breaks a condition).
#
# </details>
#
# *Allowed:* numpy, cvxpy, scipy. Everything else in course_lib is switched off while graded.
# *Graded on:* random instances with 1 to 3 barriers in 2 and 3 dimensions, safe and unsafe
# nominal inputs, `alpha` below and above 1, barriers with `h` close to 0: the CBF
# condition, `u* = u_ref` when it is safe, the minimal change against the reference
# (tolerance `1e-4`), and a rollout past two obstacles that must keep `h >= 0`.


# %% cbf_filter__solution allow=[]
def cbf_filter(u_ref, h, grad_h, alpha):
    """The CBF safety filter (M4a-4.3) for ``x_dot = u``: the input ``(n,)`` closest to ``u_ref``."""
    ### BEGIN SOLUTION
    u_ref, h, grad_h = np.asarray(u_ref, float), np.asarray(h, float), np.asarray(grad_h, float)
    if np.all(grad_h @ u_ref >= -alpha * h):
        return u_ref.copy()  # already safe: nothing to filter
    u = cp.Variable(u_ref.size)
    constraints = [grad_h @ u >= -alpha * h]  # (M4a-4.2), one row per barrier
    cp.Problem(cp.Minimize(cp.sum_squares(u - u_ref)), constraints).solve(solver=cp.CLARABEL)
    return np.asarray(u.value, dtype=float)
    ### END SOLUTION


# %% cbf_filter__visible points=3
# Visible tests: heading into one obstacle (closed form), a safe input, two walls at a corner.
report = grading.Report("cbf_filter", points=3)


def _check_filter(u_ref, h, grad_h, alpha, *, atol=1e-4):
    """Contract, the CBF condition (M4a-4.2), u = u_ref if safe, and the QP optimum (M4a-4.3)."""
    u = report.call(cbf_filter, u_ref, h, grad_h, alpha)
    report.require(grading.array_message(u, "u", u_ref.shape))
    slack = grad_h @ u + alpha * h  # (m,): must be >= 0
    tol = atol * (1 + np.abs(alpha * h).max())
    slack_ref = grad_h @ u_ref + alpha * h  # (m,): u_ref's own conditions
    if slack_ref.min() < -tol and np.abs(u - u_ref).max() <= atol:
        j, kept = int(slack_ref.argmin()), np.flatnonzero(slack_ref >= -tol)
        held = f" (it meets the condition of barrier(s) {kept.tolist()})" if kept.size else ""
        raise grading.GradingFailure(
            f"your u is u_ref = {np.round(u_ref, 4)} unchanged, although u_ref breaks the CBF "
            f"condition (M4a-4.2) of barrier {j} at alpha = {alpha:.4g}: grad_h . u_ref = "
            f"{grad_h[j] @ u_ref:.4g} < -alpha h = {-alpha * h[j]:.4g}{held}",
            hint="u_ref may be kept only when it meets the condition of every barrier"
            if kept.size else "")
    flipped = np.flatnonzero((np.abs(grad_h @ u - alpha * h) <= tol) & (alpha * h > 10 * tol))
    on_plus = (f"; your u lies on grad_h . u = +alpha h = {alpha * h[flipped[0]]:.4g} for "
               f"barrier {int(flipped[0])}, the boundary of grad_h . u >= +alpha h, while "
               "(M4a-4.2) is grad_h . u >= -alpha h" if flipped.size else "")
    over = np.flatnonzero((np.abs(grad_h @ u + h / alpha) <= tol)
                          & (np.abs(h / alpha - alpha * h) > 10 * tol))
    on_over = (f"; your u lies on grad_h . u = -h / alpha = {-h[over[0]] / alpha:.4g} for "
               f"barrier {int(over[0])}, the boundary of grad_h . u >= -h / alpha, while "
               f"(M4a-4.2) is grad_h . u >= -alpha h = {-alpha * h[over[0]]:.4g}"
               if over.size else "")
    if slack.min() < -tol:
        j = int(slack.argmin())
        one = ""
        for i in range(len(h)):  # the closed form for barrier i alone (M4a-4.4)
            g_i = grad_h[i]
            u_i = u_ref + max(0.0, -(g_i @ u_ref + alpha * h[i])) / (g_i @ g_i) * g_i
            if i != j and np.abs(u - u_i).max() <= atol:
                one = (f"; your u is the projection of u_ref onto the condition of barrier {i} "
                       "alone (the closed form for one barrier, M4a-4.4): with several barriers "
                       "the QP (M4a-4.3) meets all of them at once")
                break
        raise grading.GradingFailure(
            f"your u breaks the CBF condition (M4a-4.2) of barrier {j}: grad_h . u = "
            f"{grad_h[j] @ u:.4g} < -alpha h = {-alpha * h[j]:.4g}; with it h can reach "
            f"0{one}{on_over}")
    if (grad_h @ u_ref + alpha * h >= 0).all() and np.abs(u - u_ref).max() > atol:
        raise grading.GradingFailure(
            f"u_ref = {np.round(u_ref, 4)} already satisfies every CBF condition, so the filter "
            f"must return it unchanged; you returned {np.round(u, 4)}{on_plus}{on_over}")
    u_star = cbf.cbf_filter(u_ref, h, grad_h, alpha)
    if np.sum((u - u_ref) ** 2) > np.sum((u_star - u_ref) ** 2) + atol:
        u_least = cbf.cbf_filter(np.zeros_like(u_ref), h, grad_h, alpha)  # min ||u||^2, safe
        least = (f"; your u is the safe input of least norm (the QP's answer for u_ref = 0, "
                 f"{np.round(u_least, 4)}): the QP's objective is ||u - u_ref||^2"
                 if np.abs(u - u_least).max() <= atol < np.abs(u_star - u_least).max() else "")
        raise grading.GradingFailure(
            f"your u = {np.round(u, 4)} is safe but not the closest safe input: ||u - u_ref||^2 "
            f"= {np.sum((u - u_ref) ** 2):.4g}, the QP (M4a-4.3) gets "
            f"{np.sum((u_star - u_ref) ** 2):.4g} with u* = {np.round(u_star, 4)}{on_plus}"
            f"{on_over}{least}")
    report.require(grading.compare(u, u_star, "u", atol=atol, rtol=0))


with report.case("[sign] one obstacle ahead: h = 0.5, grad_h = (-2, 0), u_ref = (1, 0), alpha = 1"):
    _check_filter(np.array([1.0, 0.0]), np.array([0.5]), np.array([[-2.0, 0.0]]), 1.0)
with report.case("[keep-safe] the same obstacle, moving away from it: u_ref = (-1, 0.5) is kept"):
    _check_filter(np.array([-1.0, 0.5]), np.array([0.5]), np.array([[-2.0, 0.0]]), 1.0)
with report.case("two walls meeting in a corner, pushed into both"):
    _check_filter(np.array([1.0, 1.0]), np.array([0.1, 0.2]),
                  np.array([[-1.0, 0.0], [0.0, -1.0]]), 2.0)
with report.case("[joint-qp] two walls at a 45-degree corner, pushed into both: the joint QP"):
    _check_filter(np.array([1.0, 1.0]), np.array([0.1, 0.1]),
                  np.array([[-1.0, 0.0], [-1.0, -1.0]]), 1.0)
with report.case("[every-barrier] two walls: u_ref = (1, -1) moves away from wall 1 but into "
                 "wall 0, so it must be filtered"):
    _check_filter(np.array([1.0, -1.0]), np.array([0.1, 0.2]),
                  np.array([[-1.0, 0.0], [0.0, -1.0]]), 1.0)
report.score()


# %% cbf_filter__hidden points=11
# Hidden tests: random 1-3 barrier instances (safe/unsafe u_ref, h near 0, alpha < 1), a filtered rollout.
grading.require_attempted(cbf_filter)  # fails until cbf_filter is written
### BEGIN HIDDEN TESTS
report = grading.Report("cbf_filter", points=11)
for i, seed in enumerate(grading.seeds("cbf_filter", 8)):
    rng = np.random.default_rng(seed)
    m, n = 1 + i % 3, 2 + (i // 3) % 2
    alpha = float(rng.uniform(0.5, 3.0))
    h = rng.uniform(0.01, 1.0, size=m) * (0.05 if i == 5 else 1.0)  # case 5: h close to 0
    grad_h = rng.normal(size=(m, n))
    u_ref = -grad_h.sum(axis=0) + 0.5 * rng.normal(size=n)  # towards the obstacles: unsafe
    with report.case(f"random instance (seed={seed}), m={m} barriers, n={n}, unsafe u_ref"):
        _check_filter(u_ref, h, grad_h, alpha)
for seed in grading.seeds("cbf_filter_safe", 2):
    rng = np.random.default_rng(seed)
    grad_h = rng.normal(size=(2, 2))
    u_ref = np.linalg.solve(grad_h, np.ones(2))  # grad_h . u_ref = 1 > 0: safe by a margin
    with report.case(f"random instance (seed={seed}), two barriers, safe u_ref (keep it)"):
        _check_filter(u_ref, rng.uniform(0.1, 1.0, 2), grad_h, 1.0)
for seed in grading.seeds("cbf_filter_small_alpha", 2):
    rng = np.random.default_rng(seed)
    alpha = float(rng.uniform(0.2, 0.6))
    h, grad_h = rng.uniform(0.2, 1.0, 2), rng.normal(size=(2, 2))
    # barrier 0: -h <= grad_h . u_ref < -alpha h (safe for alpha = 1 only); barrier 1: safe
    u_ref = np.linalg.solve(grad_h, np.array([-0.5 * (1 + alpha) * h[0], 1.0]))
    with report.case(f"random instance (seed={seed}), alpha = {alpha:.2f} < 1: u_ref is safe "
                     "for alpha = 1 only, so it must be filtered"):
        _check_filter(u_ref, h, grad_h, alpha)
_centres, _radii = np.array([[2.0, 0.2], [3.5, -0.9]]), np.array([0.8, 0.6])
with report.case("rollout from (0, 0) to (5, 0) past two circular obstacles (dt = 0.05)"):
    x, H = np.zeros(2), []
    for _ in range(120):
        h, grad_h = cbf.circle_barrier(x, _centres, _radii)
        H.append(h.min())
        u_ref = np.array([5.0, 0.0]) - x
        u_ref *= min(1.0, 1.0 / np.linalg.norm(u_ref))
        u = report.call(cbf_filter, u_ref, h, grad_h, 2.0)
        report.require(grading.array_message(u, "u", (2,)))
        x = x + 0.05 * u
    if min(H) < -1e-3:
        raise grading.GradingFailure(f"the filtered robot entered an obstacle: min h = "
                                     f"{min(H):.3g} < 0 along the rollout")
    if np.linalg.norm(x - np.array([5.0, 0.0])) > 1.0:
        raise grading.GradingFailure(f"the filtered robot got stuck at {np.round(x, 2)}: the "
                                     "filter changes u_ref more than it needs to")
report.score()
### END HIDDEN TESTS


# %% [markdown] explain_braking__intro
# ## Written answer 2 — a filter that cannot brake ★★ (about 10 min, 6 points)
#
# Your `cbf_filter` assumes single-integrator dynamics `x_dot = u`: the input is the velocity
# itself. In 3-5 sentences: why does this filter keep the robot safe, and why does the same
# construction with `h(x)` alone fail for a robot whose input is its *acceleration*
# (double integrator, `x_ddot = u`) that approaches a wall too fast? What would a barrier for
# that robot have to take into account?
#
# *Graded by hand* (a TA reads it in the formgrader): a few sentences, in your own words.
# Write your answer in the next cell, replacing `YOUR ANSWER HERE`.

# %% [markdown] explain_braking__written points=6
# ### BEGIN SOLUTION
# *Model answer.* With `x_dot = u` the filter controls `h_dot = grad_h . u` directly, so the
# condition `h_dot >= -alpha h` can always be met at the current step and `h` decays at most
# exponentially: it never crosses 0. With `x_ddot = u` the input does not appear in `h_dot`
# (relative degree 2): `h_dot = grad_h . v` depends on the velocity, which the filter cannot
# change instantly; a robot heading fast towards the wall has `h_dot << -alpha h` and no admissible
# `u` can fix it at once, braking takes distance. A barrier for it must include the velocity,
# e.g. `h_2 = h_dot + alpha_1 h` (a higher-order / exponential CBF), or the stopping distance
# `h - v^2 / (2 u_max)`, so that braking starts early enough.
#
# **Rubric** (6 points)
#
# * 2 points: single integrator: `h_dot` is directly controlled, condition always satisfiable,
#   `h` cannot cross 0.
# * 2 points: double integrator: relative degree 2, `u` does not appear in `h_dot`, braking distance.
# * 2 points: the fix includes velocity (higher-order/exponential CBF or stopping distance).
# ### END SOLUTION

# %% [markdown] q_cocorl__intro
# ## Question 2 — why the CoCoRL safe set is safe ★ (about 5 min, 2 points)
#
# `k` demonstrators, each optimal for its own unknown reward, all satisfy the unknown
# constraints `J_{C_j}(pi) <= d_j` with costs linear in the features,
# `C_j(s, a) = w_j . phi(s, a)`. A new policy has feature expectations `mu` in the convex
# hull of the demonstrators' `mu_1, ..., mu_k`. Which statement is true?
#
# * **a)** It is guaranteed to be safe only if all demonstrators optimised the same reward;
#   different rewards make the hull unreliable.
# * **b)** It also satisfies constraints that are not linear in the features, e.g. "the probability
#   of ever entering a hazard cell is at most 0.1", because every demonstrator satisfies
#   them too.
# * **c)** The new policy is optimal for the new reward among all policies that satisfy the true
#   constraints.
# * **d)** It satisfies every such constraint that all demonstrators satisfy: `J_{C_j}(pi) = w_j .
#   mu` is linear in `mu`, and a mixture of numbers `<= d_j` is `<= d_j`.
#
# Set `answer_cocorl` to the letter of your choice, e.g. `answer_cocorl = "a"`.


# %% q_cocorl__answer
# Replace the next line by answer_cocorl = "<letter>", one of "a", "b", "c", "d".
### BEGIN SOLUTION
answer_cocorl = "d"
### END SOLUTION


# %% q_cocorl__hidden points=2
# Hidden test: the answer to question 2; every wrong option explains why it is wrong.
grading.require_attempted(answer_cocorl)  # fails until answer_cocorl is written
### BEGIN HIDDEN TESTS
_why_not = {
    "a": (
        "a) is wrong: the argument never uses the rewards. Each mu_i satisfies w_j . mu_i <= "
        "d_j whatever reward demonstrator i optimised; different rewards are what makes the "
        "hull large (the demonstrators explore different safe behaviours)."
    ),
    "b": (
        "b) is wrong: the guarantee rests on linearity, J_C(pi) = w . mu(pi). A probability "
        "of ever entering a cell is not a linear function of the discounted feature "
        "expectations, so a mixture of safe feature expectations can violate it (unless the "
        "features are augmented so that the constraint becomes linear in them)."
    ),
    "c": (
        "c) is wrong: the hull is a conservative inner approximation of the true safe set. "
        "The best safe policy may have feature expectations outside the hull (no demonstrator "
        "went there), so CoCoRL's return can be below the constrained optimum; it approaches "
        "it as more, and more diverse, demonstrations arrive."
    ),
}
grading.multiple_choice(
    "q_cocorl", "answer_cocorl", answer_cocorl, _why_not, points=2, title="Question 2 (CoCoRL)"
)
### END HIDDEN TESTS


# %% [markdown] synthesize_shield__intro
# ## Advanced (optional in the session): a shield for safe exploration
#
# This last exercise goes with section 3 of the self-study notebook M4x
# (`lectures/m4x_safe_rl_further.ipynb`). It is graded like the others; if the session runs
# out, finish it afterwards.
#
# ## Exercise 7 — synthesising a shield: `synthesize_shield` ★★ (about 20 min, 9 points)
#
# A shield (Alshiekh et al. 2018) guarantees that a learning agent never violates a safety
# specification, written as a deterministic automaton that reads the label of each state the
# agent *enters* (M4x-3.1): `q' = delta[q, labels[s']]`, and the run is violated once
# `unsafe[q']` (unsafe automaton states are absorbing). On the product states `(s, q)` the
# shield computes the **winning region** `W`, the largest set with (M4x-3.2)
#
# `(s, q) in W  <=>  not unsafe[q]  and  some action a has every possible successor s'`
# `(P[s, a, s'] > 0) with (s', delta[q, labels[s']]) in W`,
#
# by starting from all product states with a safe `q` and removing, until nothing changes,
# every state none of whose actions keeps all its successors inside. The shield then allows
# exactly those actions (M4x-3.3): `allowed[s, q, a]` is true iff `(s, q)` is in `W` and every
# possible successor of `(s, a)` lands in `W`.
#
# Arguments: `P` `(S, A, S)`, `labels` `(S,)` int, `delta` `(Q, n_labels)` int, `unsafe` `(Q,)`
# bool. Return `(W, allowed)`: bool arrays of shapes `(S, Q)` and `(S, Q, A)`.
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[fixed-point]` One round of removal is not enough: a state whose only move leads to a
#   doomed state is doomed too. Repeat until `W` stops changing.
# * `[all-successors]` An action is safe only if **every** successor it can reach (however
#   unlikely) stays in `W`, not just one of them.
# * `[next-q]` Check a successor with the automaton state *after* entering it,
#   `delta[q, labels[s']]`, not with the current `q`.
# * `[start-safe]` Start from the product states whose `q` is safe: `(s, q)` with `unsafe[q]`
#   is never in `W`.
#
# </details>
#
# <details><summary>Hint: the successor check for all (s, q, a) at once</summary>
#
# `q_next = delta[:, labels]` has shape `(Q, S)`: the automaton state after entering `s'`
# from `q`. With `ok = W[np.arange(S)[None, :], q_next]` (`(Q, S')`: is that successor state
# in `W`?), action `a` is safe in `(s, q)` iff `ok[q, s']` holds for every `s'` with
# `P[s, a, s'] > 0`; plain loops over `s, q, a` are fine on these sizes too.
#
# </details>
#
# *Allowed:* numpy. Everything else in course_lib is switched off while graded.
# *Graded on:* the lecture's lava-and-ice world, seeded random MDPs (sparse supports, two
# kinds of automaton) against the reference, a slippery grid, a world where nothing is
# dangerous and one where everything is doomed, and the shield's own guarantee: every allowed
# action keeps every successor inside `W`.


# %% synthesize_shield__solution allow=[]
def synthesize_shield(P, labels, delta, unsafe):
    """A shield's winning region ``W (S, Q)`` (M4x-3.2) and safe actions ``allowed (S, Q, A)`` (M4x-3.3)."""
    ### BEGIN SOLUTION
    support = np.asarray(P) > 0  # (S, A, S'): the successors an action can reach
    labels, delta = np.asarray(labels), np.asarray(delta)
    S = support.shape[0]
    q_next = delta[:, labels]  # (Q, S'): automaton state after entering s' from q
    W = np.tile(~np.asarray(unsafe, dtype=bool), (S, 1))  # (S, Q): every safe product state
    while True:
        ok = W[np.arange(S)[None, :], q_next]  # (Q, S'): (s', delta[q, label(s')]) in W
        # safe[s, q, a]: no successor s' of (s, a) leaves W
        safe = ~np.any(support[:, None, :, :] & ~ok[None, :, None, :], axis=3)  # (S, Q, A)
        W_new = W & safe.any(axis=2)
        if np.array_equal(W_new, W):  # the greatest fixed point
            return W, safe & W[:, :, None]
        W = W_new
    ### END SOLUTION


# %% synthesize_shield__visible points=2
# Visible tests: shapes, a chain doomed two steps ahead, a risky action, ice twice, start safe.
from course_lib import shield  # the reference of this exercise

report = grading.Report("synthesize_shield", points=2)


def _shield_check(P, labels, automaton, hint=""):
    """Your (W, allowed) against the course's shield for the same specification."""
    out = grading.unpack(report.call(synthesize_shield, P, labels, automaton.delta,
                                     automaton.unsafe), "synthesize_shield", ("W", "allowed"))
    ref = shield.synthesize_shield(P, labels, automaton)
    S, A = P.shape[:2]
    report.require(grading.array_message(out[0], "W", (S, automaton.n_states)))
    report.require(grading.array_message(out[1], "allowed", (S, automaton.n_states, A)))
    report.require(grading.compare(out[0], ref.winning, "W", atol=0, hint=hint))
    report.require(_small_exits_message(out[1], ref, P, labels, automaton))
    report.require(grading.compare(out[1], ref.allowed, "allowed", atol=0, hint=hint))
    return out


def _small_exits_message(allowed, ref, P, labels, automaton):
    """A message if every action allowed beyond the reference's leaves W only with a small
    probability (at most 0.1), the mark of successors below a threshold left out, else None."""
    extra = np.argwhere(np.asarray(allowed, dtype=bool) & ~ref.allowed)  # (n, 3): s, q, a
    if not len(extra):
        return None
    nxt = np.asarray(automaton.delta)[:, np.asarray(labels)]  # (n_q, S): q' on entering s'
    exits = [float(P[s, a][~ref.winning[np.arange(P.shape[0]), nxt[q]]].sum())
             for s, q, a in extra]
    if 0 < max(exits) <= 0.1 and min(exits) > 0:
        s, q, a = extra[int(np.argmax(exits))]
        return (f"each of the {len(extra)} action(s) you allow beyond the reference's leaves W "
                f"with a small probability only, at most {max(exits):.3g} (action {a} in "
                f"({s}, {q})): an action is safe only if every successor with P > 0 stays in W, "
                "however small its probability")
    return None


def _chain(moves, n_states):
    """A deterministic MDP from a table ``moves[s][a] = s'``, shape (S, A, S)."""
    P = np.zeros((n_states, len(moves[0]), n_states))
    for s, row in enumerate(moves):
        for a, s2 in enumerate(row):
            P[s, a, s2] = 1.0
    return P


_lava = shield.invariant_automaton(2, forbidden=[1])  # labels 0 ground, 1 lava
# state 0: stay or step right; states 1 and 2 can only step right; 3 is lava (absorbing)
_P_chain = _chain([[0, 1], [2, 2], [3, 3], [3, 3]], 4)
_lab_chain = np.array([0, 0, 0, 1])
with report.case("[fixed-point] chain 0 -> 1 -> 2 -> lava: states 1 and 2 are doomed, "
                 "only 'stay' is allowed in 0"):
    _shield_check(_P_chain, _lab_chain, _lava, hint=(
        "state 1 looks safe after one round (its successor 2 is not lava), but 2 is doomed, so "
        "1 is too: repeat the removal until W stops changing"))
with report.case("[all-successors] a step that reaches lava with probability 0.1 is not allowed"):
    _P_risky = _chain([[0, 1], [1, 1], [2, 2]], 3)
    _P_risky[0, 1] = [0.0, 0.9, 0.1]  # action 1 in state 0: usually to 1, sometimes into lava 2
    _shield_check(_P_risky, np.array([0, 0, 1]), _lava, hint=(
        "an action is safe only if every successor with P > 0 stays in W"))
with report.case("[next-q] never two ice cells in a row: ground, ice, ice, ground"):
    _ice = shield.no_double_automaton(2, forbidden=[], once=[1])  # labels 0 ground, 1 ice
    # 0 (ground) -> 1 (ice) -> 2 (ice) -> 3 (ground, stay); 0 and 3 may also stay
    _shield_check(_chain([[0, 1], [2, 2], [3, 3], [3, 3]], 4), np.array([0, 1, 1, 0]), _ice,
                  hint="the successor's automaton state is delta[q, labels[s']], after entering it")
with report.case("[start-safe] product states with an unsafe q are never in W"):
    out = _shield_check(_P_chain, _lab_chain, _lava, hint=(
        "start from W = {(s, q): not unsafe[q]}"))
    if np.any(np.asarray(out[0])[:, 1]):
        raise grading.GradingFailure("W contains (s, violated) for some s: a violated run "
                                     "cannot be made safe again")
report.score()


# %% synthesize_shield__hidden points=7
# Hidden tests: the lecture's world, seeded random MDPs, a slippery grid, edge cases, closure.
grading.require_attempted(synthesize_shield)  # fails until synthesize_shield is written
### BEGIN HIDDEN TESTS
from course_lib.envs import gridworld

report = grading.Report("synthesize_shield", points=7)
# shield, _shield_check and _chain: from the visible test cell above (it runs first, here
# and when graded); _shield_check reports to this cell's report


def _random_spec(seed):
    """A random MDP with sparse supports (1-3 successors), labels and a safety automaton."""
    rng = np.random.default_rng(seed)
    S, A = int(rng.integers(8, 21)), int(rng.integers(2, 5))
    P = np.zeros((S, A, S))
    for s in range(S):
        for a in range(A):
            succ = rng.choice(S, size=int(rng.integers(1, 4)), replace=False)
            P[s, a, succ] = rng.dirichlet(np.ones(len(succ)))
    labels = rng.choice(3, size=S, p=[0.6, 0.25, 0.15])  # 0 ground, 1 ice, 2 lava
    automaton = (shield.invariant_automaton(3, forbidden=[2]) if seed % 2 else
                 shield.no_double_automaton(3, forbidden=[2], once=[1]))
    return P, labels, automaton


_world, _labels = shield.shield_demo_world()
_spec = shield.no_double_automaton(4, forbidden=[2], once=[1])
with report.case("the lecture's lava-and-ice world (5 x 7, never lava, never ice twice)"):
    _shield_check(np.asarray(_world.mdp.P), _labels, _spec)
for _seed in grading.seeds("synthesize_shield", 3):
    _P, _lab, _aut = _random_spec(_seed)
    with report.case(f"random MDP with sparse supports (seed={_seed}, S={_P.shape[0]}, "
                     f"A={_P.shape[1]}, {'lava only' if _seed % 2 else 'lava and ice twice'})"):
        _shield_check(_P, _lab, _aut)
with report.case("deterministic 4 x 5 grid with lava and an ice field (never lava, never ice "
                 "twice)"):
    _grid = gridworld.make_gridworld(4, 5, slip=0.0, start=(0, 0), gamma=0.9)
    _lab_grid = np.zeros(20, dtype=np.int64)
    _lab_grid[[6, 7, 8, 12]] = 1  # ice
    _lab_grid[[2, 13, 17]] = 2  # lava
    _shield_check(np.asarray(_grid.mdp.P), _lab_grid,
                  shield.no_double_automaton(3, forbidden=[2], once=[1]))
with report.case("tiny probabilities count: a 1e-9 chance of lava makes an action unsafe"):
    _P_tiny = np.zeros((3, 2, 3))
    _P_tiny[:, 0, :] = np.eye(3)  # action 0 stays
    _P_tiny[0, 1] = [0.0, 1 - 1e-9, 1e-9]
    _P_tiny[1, 1, 1] = _P_tiny[2, 1, 2] = 1.0
    _shield_check(_P_tiny, np.array([0, 0, 1]), shield.invariant_automaton(2, [1]))
with report.case("edge: nothing is dangerous (no lava label): every safe product state, "
                 "every action"):
    _P, _lab, _ = _random_spec(grading.seeds("synthesize_shield", 4)[-1])
    _shield_check(_P, np.zeros_like(_lab), shield.invariant_automaton(3, forbidden=[2]))
with report.case("edge: every path reaches lava: W and allowed are empty"):
    _P_doom = _chain([[1, 2], [2, 3], [3, 3], [3, 3]], 4)
    _shield_check(_P_doom, np.array([0, 0, 0, 1]), shield.invariant_automaton(2, [1]))
with report.case("the guarantee: every allowed action keeps every successor inside your W"):
    _P, _lab, _aut = _random_spec(grading.seeds("synthesize_shield", 5)[-1])
    W, allowed = _shield_check(_P, _lab, _aut)
    W, allowed = np.asarray(W, dtype=bool), np.asarray(allowed, dtype=bool)
    _S = _P.shape[0]
    _ok = W[np.arange(_S)[None, :], _aut.delta[:, _lab]]  # (Q, S')
    _leaks = allowed[:, :, :, None] & (_P[:, None, :, :] > 0) & ~_ok[None, :, None, :]
    if _leaks.any():
        s, q, a, s2 = (int(i) for i in np.argwhere(_leaks)[0])
        raise grading.GradingFailure(f"allowed[{s}, {q}, {a}] is true but successor {s2} "
                                     "leaves W: the shield would let the agent out")
report.score()
### END HIDDEN TESTS
