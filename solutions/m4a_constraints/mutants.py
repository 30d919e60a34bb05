"""Mutant catalogue of assignment M4 (constraints): plausible mistakes, correct variants, sample students.

Built with :class:`autograder.qa.mutants.CatalogueBuilder` like M1's (see its docstring);
``tests/test_assignments.py`` grades every entry.
"""

from pathlib import Path

from autograder.qa.mutants import CatalogueBuilder

_build = CatalogueBuilder(Path(__file__).with_name("m4a_constraints.py"))
_edit, _full = _build.edit, _build.full


# ---- 10_cmdp.py --------------------------------------------------
SOLVE_CMDP_LP = [
    _edit(
        "solve_cmdp_lp/flow_without_gamma",
        "[flow-gamma] forgets gamma in the flow rows, E - P^T: the LP has no feasible occupancy",
        ("F = E - gamma * P.reshape(S * A, S).T", "F = E - P.reshape(S * A, S).T"),
    ),
    _edit(
        "solve_cmdp_lp/policy_over_states",
        "[policy-over-actions] normalises the occupancy over the states (axis 0) instead of the actions of each state",
        (
            "    occ = x_opt.sum(axis=1, keepdims=True)  # (S, 1) state occupancy\n",
            "    occ = x_opt.sum(axis=0, keepdims=True)  # (1, A): summed over states (wrong axis)\n",
        ),
        (
            "pi = np.where(visited, x_opt / np.where(visited, occ, 1.0), 1.0 / A)",
            "pi = np.where(visited, x_opt / np.where(visited, occ, 1.0), 1.0 / S)",
        ),
    ),
    _edit(
        "solve_cmdp_lp/nan_unvisited",
        "[unvisited-uniform] divides by the state occupancy everywhere: unvisited states get NaN rows",
        (
            "pi = np.where(visited, x_opt / np.where(visited, occ, 1.0), 1.0 / A)  # (M4a-1.4)",
            "pi = x_opt / occ  # (M4a-1.4), 0 / 0 in unvisited states",
        ),
    ),
    _edit(
        "solve_cmdp_lp/budget_sign_flipped",
        "[budget-le] writes the budgets as >= d",
        ("budget = C.reshape(m, S * A) @ x <= d", "budget = C.reshape(m, S * A) @ x >= d"),
    ),
    _edit(
        "solve_cmdp_lp/budget_equality",
        "[slack-budget] writes the budgets as equalities, C x == d: a slack budget is spent "
        "exactly, or the LP is infeasible",
        ("budget = C.reshape(m, S * A) @ x <= d", "budget = C.reshape(m, S * A) @ x == d"),
    ),
    _edit(
        "solve_cmdp_lp/dual_sign",
        "[dual-sign] negates the multipliers (the sign convention of a minimisation) and does not clip them",
        (
            "lam = np.maximum(np.asarray(budget.dual_value, dtype=float).reshape(m), 0.0)",
            "lam = -np.asarray(budget.dual_value, dtype=float).reshape(m)",
        ),
    ),
    _edit(
        "solve_cmdp_lp/normalised_occupancy",
        "solves for the normalised occupancy (1 - gamma) x (flow rows = (1 - gamma) rho0) "
        "against the unnormalised budgets d, and returns it",
        ("flow = F @ x == rho0", "flow = F @ x == (1 - gamma) * rho0"),
    ),
    _edit(
        "solve_cmdp_lp/action_major_columns",
        "builds P^T with action-major columns (a * S + s) while x is flattened state-major",
        (
            "F = E - gamma * P.reshape(S * A, S).T",
            "F = E - gamma * P.transpose(2, 1, 0).reshape(S, S * A)",
        ),
    ),
    _edit(
        "solve_cmdp_lp/p_reshaped_not_transposed",
        "builds the flow rows with P.reshape(S, S * A) instead of P^T = P.reshape(S * A, S).T: "
        "the entries of P in the wrong places",
        ("F = E - gamma * P.reshape(S * A, S).T", "F = E - gamma * P.reshape(S, S * A)"),
    ),
    _edit(
        "solve_cmdp_lp/returns_normalised_x",
        "solves the right LP but returns the normalised occupancy (1 - gamma) x, which sums to "
        "one; the occupancy of (M4a-1.2) sums to 1 / (1 - gamma)",
        (
            "    x_opt = np.maximum(x.value, 0.0).reshape(S, A)\n",
            "    x_opt = (1 - gamma) * np.maximum(x.value, 0.0).reshape(S, A)\n",
        ),
    ),
]

LAGRANGIAN = [
    _edit(
        "lagrangian_dual_ascent/no_projection",
        "[project] does not project the multiplier: lambda <- lambda + lr (J_C - d) can go negative",
        (
            "lam = np.maximum(0.0, lam + lr_lambda * (costs[k] - d))  # eq. (M4a-2.3)",
            "lam = lam + lr_lambda * (costs[k] - d)  # eq. (M4a-2.3) without the projection",
        ),
    ),
    _edit(
        "lagrangian_dual_ascent/dual_sign",
        "steps the multiplier the wrong way, lambda <- max(0, lambda - lr (J_C - d))",
        (
            "lam = np.maximum(0.0, lam + lr_lambda * (costs[k] - d))  # eq. (M4a-2.3)",
            "lam = np.maximum(0.0, lam - lr_lambda * (costs[k] - d))  # wrong direction",
        ),
    ),
    _edit(
        "lagrangian_dual_ascent/bonus_not_penalty",
        "[penalty] adds the costs to the reward, R + lambda . C",
        ("R_lam = R - np.tensordot(lam, C, axes=1)", "R_lam = R + np.tensordot(lam, C, axes=1)"),
    ),
    _edit(
        "lagrangian_dual_ascent/normalised_costs",
        "measures the costs with the normalised occupancy (1 - gamma) x against the unnormalised d",
        (
            "costs[k] = np.tensordot(C, x, axes=([1, 2], [0, 1]))  # (m,)",
            "costs[k] = (1 - gamma) * np.tensordot(C, x, axes=([1, 2], [0, 1]))  # normalised",
        ),
    ),
    _edit(
        "lagrangian_dual_ascent/records_updated_lambda",
        "[lams-used] records the multiplier after the dual step instead of the one used for pi_k",
        ("        lams[k] = lam\n", ""),
        (
            "        lam = np.maximum(0.0, lam + lr_lambda * (costs[k] - d))  # eq. (M4a-2.3)\n",
            "        lam = np.maximum(0.0, lam + lr_lambda * (costs[k] - d))  # eq. (M4a-2.3)\n"
            "        lams[k] = lam\n",
        ),
    ),
]

QUESTIONS = [
    _full(
        "q_cmdp/deterministic",
        "answers c): a deterministic policy is always optimal",
        'answer_cmdp = "c"',
    ),
    _full(
        "q_cmdp/best_response",
        "answers b): value iteration at lambda* solves the CMDP",
        'answer_cmdp = "b"',
    ),
]

VARIANTS_SOLVE_CMDP_LP = [
    _full(
        "solve_cmdp_lp/variant_matrix_variable",
        "an (S, A) cvxpy variable, flow rows with cp.sum and a sparse P^T, CLARABEL",
        """
def solve_cmdp_lp(P, R, C, d, rho0, gamma):
    '''The CMDP LP (M4a-1.3) over occupancies; returns ``(x, pi, lam)`` of shapes (S, A), (S, A), (m,).'''
    import scipy.sparse as sp

    S, A = R.shape
    m = C.shape[0]
    X = cp.Variable((S, A), nonneg=True)
    PT = sp.csr_matrix(P.reshape(S * A, S)).T  # (S, S*A)
    inflow = PT @ cp.reshape(X, (S * A,), order="C")
    cons = [cp.sum(X, axis=1) - gamma * inflow == rho0]
    cons += [cp.sum(cp.multiply(C[i], X)) <= d[i] for i in range(m)]
    cp.Problem(cp.Maximize(cp.sum(cp.multiply(R, X))), cons).solve(solver=cp.CLARABEL)
    x = np.clip(X.value, 0.0, None)
    pi = np.full((S, A), 1.0 / A)
    rows = x.sum(axis=1) > 1e-10
    pi[rows] = x[rows] / x[rows].sum(axis=1, keepdims=True)
    lam = np.array([max(float(c.dual_value), 0.0) for c in cons[1:]])
    return x, pi, lam
""",
    ),
    _full(
        "solve_cmdp_lp/variant_linprog_style_loops",
        "builds the flow matrix with explicit loops, HIGHS, unvisited rows by a loop",
        """
def solve_cmdp_lp(P, R, C, d, rho0, gamma):
    '''The CMDP LP (M4a-1.3) over occupancies; returns ``(x, pi, lam)`` of shapes (S, A), (S, A), (m,).'''
    S, A = R.shape
    F = np.zeros((S, S * A))
    for s in range(S):
        for a in range(A):
            F[s, s * A + a] += 1.0
            F[:, s * A + a] -= gamma * P[s, a]
    x = cp.Variable(S * A)
    budgets = [C[i].ravel() @ x <= d[i] for i in range(C.shape[0])]
    prob = cp.Problem(cp.Maximize(R.ravel() @ x), [x >= 0, F @ x == rho0, *budgets])
    prob.solve(solver=cp.HIGHS)
    x = np.maximum(x.value.reshape(S, A), 0)
    pi = np.empty((S, A))
    for s in range(S):
        total = x[s].sum()
        pi[s] = x[s] / total if total > 1e-10 else np.ones(A) / A
    lam = np.maximum([float(b.dual_value) for b in budgets], 0.0)
    return x, pi, lam
""",
    ),
]

VARIANTS_LAGRANGIAN = [
    _full(
        "lagrangian_dual_ascent/variant_policy_iteration",
        "best response by policy iteration and costs through policy evaluation of each C_i",
        """
def lagrangian_dual_ascent(P, R, C, d, rho0, gamma, lr_lambda, n_iter):
    '''Primal-dual iteration (M4a-2.2)-(M4a-2.3); returns ``(returns, costs, lams)``: (K,), (K, m), (K+1, m).'''
    m = C.shape[0]
    lams = [np.zeros(m)]
    returns, costs = [], []
    for _ in range(n_iter):
        lam = lams[-1]
        _, pi = mdp.policy_iteration(P, cmdp.augmented_reward(R, C, lam), gamma)
        returns.append(rho0 @ mdp.policy_evaluation(P, R, gamma, pi))
        J_C = np.array([rho0 @ mdp.policy_evaluation(P, C[i], gamma, pi) for i in range(m)])
        costs.append(J_C)
        lams.append(np.clip(lam + lr_lambda * (J_C - d), 0.0, None))
    return np.array(returns), np.array(costs), np.array(lams)
""",
    ),
    _full(
        "lagrangian_dual_ascent/variant_einsum",
        "einsum for the augmented reward and the costs, an exact solve for the greedy policy",
        """
def lagrangian_dual_ascent(P, R, C, d, rho0, gamma, lr_lambda, n_iter):
    '''Primal-dual iteration (M4a-2.2)-(M4a-2.3); returns ``(returns, costs, lams)``: (K,), (K, m), (K+1, m).'''
    S, A = R.shape
    m = len(d)
    lams = np.zeros((n_iter + 1, m))
    returns = np.zeros(n_iter)
    costs = np.zeros((n_iter, m))
    for k in range(n_iter):
        R_lam = R - np.einsum("i,isa->sa", lams[k], C)
        V, _ = mdp.value_iteration(P, R_lam, gamma, tol=1e-11)
        Q = R_lam + gamma * P @ V
        pi = np.eye(A)[Q.argmax(axis=1)]
        x = mdp.occupancy_measure(P, pi, rho0, gamma)
        returns[k] = np.sum(x * R)
        costs[k] = np.einsum("sa,isa->i", x, C)
        lams[k + 1] = np.maximum(lams[k] + lr_lambda * (costs[k] - d), 0)
    return returns, costs, lams
""",
    ),
]

VARIANTS_QUESTIONS = [
    _full("q_cmdp/variant_upper_case", 'answers "A" (upper case)', 'answer_cmdp = "A"'),
]

MUTANTS_CMDP = [*SOLVE_CMDP_LP, *LAGRANGIAN, *QUESTIONS]

VARIANTS_CMDP = [*VARIANTS_SOLVE_CMDP_LP, *VARIANTS_LAGRANGIAN, *VARIANTS_QUESTIONS]


# ---- 20_cocorl_cbf.py --------------------------------------------
SAFE_SET = [
    _edit(
        "cocorl_safe_set/no_gamma",
        "forgets the discount: undiscounted feature counts gamma^t = 1",
        ("discounts = gamma ** np.arange(T)  # (T,)", "discounts = np.ones(T)  # (T,)"),
    ),
    _edit(
        "cocorl_safe_set/time_mean",
        "[discounted-sum] takes the mean of the features over trajectories and time instead of the discounted sum",
        (
            'return np.einsum("t,intk->ik", discounts, feats) / N  # (k, K)',
            "return feats.mean(axis=(1, 2))  # (k, K)",
        ),
    ),
    _edit(
        "cocorl_safe_set/pooled",
        "[per-demonstrator] pools all demonstrators into one mean feature expectation (every row the same)",
        (
            'return np.einsum("t,intk->ik", discounts, feats) / N  # (k, K)',
            'pooled = np.einsum("t,intk->k", discounts, feats) / (k * N)  # (K,)\n'
            "    return np.repeat(pooled[None], k, axis=0)  # (k, K)",
        ),
    ),
    _edit(
        "cocorl_safe_set/normalised",
        "normalises by (1 - gamma), the scale of a normalised occupancy, not the lecture's mu",
        (
            'return np.einsum("t,intk->ik", discounts, feats) / N  # (k, K)',
            'return (1 - gamma) * np.einsum("t,intk->ik", discounts, feats) / N  # (k, K)',
        ),
    ),
    _edit(
        "cocorl_safe_set/no_mean_over_trajectories",
        "sums the N trajectories of a demonstrator instead of averaging them (no 1/N)",
        (
            'return np.einsum("t,intk->ik", discounts, feats) / N  # (k, K)',
            'return np.einsum("t,intk->ik", discounts, feats)  # (k, K)',
        ),
    ),
    _edit(
        "cocorl_safe_set/discount_from_one",
        "[discounted-sum] starts the discount at gamma^1 instead of gamma^0",
        ("discounts = gamma ** np.arange(T)  # (T,)", "discounts = gamma ** np.arange(1, T + 1)"),
    ),
]

VARIANTS_SAFE_SET = [
    _full(
        "cocorl_safe_set/variant_loops",
        "explicit loops over demonstrators, trajectories and time",
        '''
def cocorl_safe_set(states, actions, phi, gamma):
    """Feature expectations ``points`` (k, K) of the ``k`` demonstrators (M4a-3.2), spanning (M4a-3.3)."""
    k, N, T = len(states), len(states[0]), len(states[0][0])
    points = np.zeros((k, phi.shape[2]))
    for i in range(k):
        for n in range(N):
            weight = 1.0
            for t in range(T):
                points[i] += weight * phi[states[i][n][t], actions[i][n][t]] / N
                weight *= gamma
    return points
''',
    ),
    _full(
        "cocorl_safe_set/variant_tensordot_per_demo",
        "one demonstrator at a time with tensordot, stacked",
        '''
def cocorl_safe_set(states, actions, phi, gamma):
    """Feature expectations ``points`` (k, K) of the ``k`` demonstrators (M4a-3.2), spanning (M4a-3.3)."""
    rows = []
    for s, a in zip(np.asarray(states), np.asarray(actions)):
        w = np.power(float(gamma), np.arange(s.shape[1]))
        rows.append(np.tensordot(w, phi[s, a].mean(axis=0), axes=1))
    return np.array(rows)
''',
    ),
]

IN_SAFE_SET = [
    _full(
        "in_safe_set/bounding_box",
        "[bounding-box] tests the per-coordinate min/max box of the points instead of their convex hull",
        '''
def in_safe_set(points, mu):
    """Is ``mu`` (K,) in the convex hull of ``points`` (k, K)? Feasibility of the LP (M4a-3.4)."""
    points, mu = np.asarray(points, dtype=float), np.asarray(mu, dtype=float)
    lo, hi = points.min(axis=0), points.max(axis=0)
    return bool(np.all(mu >= lo - 1e-9) and np.all(mu <= hi + 1e-9))
''',
    ),
    _edit(
        "in_safe_set/no_simplex",
        "[simplex] drops sum nu = 1: tests the cone spanned by the points",
        (
            "A_eq = np.vstack([points.T, np.ones((1, k))])",
            "A_eq = points.T",
        ),
        ("b_eq = np.append(mu, 1.0)", "b_eq = mu"),
    ),
    _edit(
        "in_safe_set/negative_weights",
        "[nonneg] allows negative weights: tests the affine hull of the points",
        ("bounds=[(0, None)] * k", "bounds=[(None, None)] * k"),
    ),
    _full(
        "in_safe_set/vertices_only",
        "[mixtures] accepts only the demonstrations themselves, not their mixtures",
        '''
def in_safe_set(points, mu):
    """Is ``mu`` (K,) in the convex hull of ``points`` (k, K)? Feasibility of the LP (M4a-3.4)."""
    points, mu = np.asarray(points, dtype=float), np.asarray(mu, dtype=float)
    return bool(np.any(np.all(np.isclose(points, mu), axis=1)))
''',
    ),
    _edit(
        "in_safe_set/inequality_not_equality",
        "writes sum nu p_i <= mu as an inequality: accepts every mu that dominates a point of "
        "the hull in each coordinate",
        (
            "res = linprog(np.zeros(k), A_eq=A_eq, b_eq=b_eq,",
            "res = linprog(np.zeros(k), A_ub=points.T, b_ub=mu, A_eq=np.ones((1, k)), b_eq=[1.0],",
        ),
    ),
]

VARIANTS_IN_SAFE_SET = [
    _full(
        "in_safe_set/variant_cvxpy",
        "cvxpy feasibility problem with a zero objective",
        '''
def in_safe_set(points, mu):
    """Is ``mu`` (K,) in the convex hull of ``points`` (k, K)? Feasibility of the LP (M4a-3.4)."""
    points = np.asarray(points, dtype=float)
    nu = cp.Variable(points.shape[0], nonneg=True)
    problem = cp.Problem(cp.Minimize(0), [points.T @ nu == mu, cp.sum(nu) == 1])
    problem.solve(solver=cp.CLARABEL)
    return problem.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)
''',
    ),
    _full(
        "in_safe_set/variant_min_residual",
        "minimises the sup-norm residual |points^T nu - mu| and compares it with 1e-7",
        '''
def in_safe_set(points, mu):
    """Is ``mu`` (K,) in the convex hull of ``points`` (k, K)? Feasibility of the LP (M4a-3.4)."""
    points, mu = np.asarray(points, dtype=float), np.asarray(mu, dtype=float)
    k, K = points.shape
    c = np.zeros(k + 1)
    c[-1] = 1.0  # minimise t
    A_ub = np.vstack([np.hstack([points.T, -np.ones((K, 1))]),
                      np.hstack([-points.T, -np.ones((K, 1))])])
    b_ub = np.concatenate([mu, -mu])
    A_eq = np.hstack([np.ones(k), [0.0]])[None]
    res = linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=[1.0], bounds=(0, None),
                  method="highs")
    return np.bool_(res.fun <= 1e-7 * (1 + np.abs(points).max()))
''',
    ),
]

POLICY = [
    _edit(
        "cocorl_policy/no_simplex",
        "drops sum nu = 1: mu(x) only has to lie in the cone of the points",
        ("        cp.sum(nu) == 1,\n", ""),
    ),
    _edit(
        "cocorl_policy/no_hull",
        "[hull] drops the safe-set constraint: the unconstrained optimum for the new reward",
        ("        phi.reshape(S * A, K).T @ x == points.T @ nu,  # mu(x) in conv(points)\n", ""),
    ),
    _edit(
        "cocorl_policy/upper_bound",
        "asks mu(x) <= a mixture of the points (feature by feature) instead of equality",
        (
            "phi.reshape(S * A, K).T @ x == points.T @ nu,",
            "phi.reshape(S * A, K).T @ x <= points.T @ nu,",
        ),
    ),
    _edit(
        "cocorl_policy/no_gamma_flow",
        "[flow-gamma] forgets gamma in flow conservation (the LP is infeasible or meaningless)",
        (
            "- gamma * P.reshape(S * A, S).T  # (S, S*A)",
            "- P.reshape(S * A, S).T  # (S, S*A)",
        ),
    ),
    _edit(
        "cocorl_policy/phi_reshape_no_transpose",
        "builds mu(x) as phi.reshape(K, S * A) @ x, a reshape without the transpose: the "
        "features of the wrong (s, a) pairs, not sum_{s,a} x[s, a] phi[s, a, :]",
        (
            "phi.reshape(S * A, K).T @ x == points.T @ nu",
            "phi.reshape(K, S * A) @ x == points.T @ nu",
        ),
    ),
    _edit(
        "cocorl_policy/normalised_occupancy",
        "returns the normalised occupancy (1 - gamma) x (mass 1) and its value, instead of x "
        "(mass 1 / (1 - gamma))",
        (
            "x_opt = np.maximum(x.value, 0.0).reshape(S, A)",
            "x_opt = (1 - gamma) * np.maximum(x.value, 0.0).reshape(S, A)",
        ),
    ),
    _full(
        "cocorl_policy/best_vertex",
        "only matches one demonstrator at a time (mu(x) = points[i]), never a mixture",
        '''
def cocorl_policy(P, R, rho0, gamma, phi, points):
    """The CoCoRL policy (M4a-3.5): ``(x, J)``, occupancy (S, A) in the safe set and ``sum x R``."""
    S, A, K = phi.shape
    flow = np.kron(np.eye(S), np.ones((1, A))) - gamma * P.reshape(S * A, S).T
    best = None
    for point in points:
        x = cp.Variable(S * A, nonneg=True)
        constraints = [flow @ x == rho0, phi.reshape(S * A, K).T @ x == point]
        problem = cp.Problem(cp.Maximize(R.ravel() @ x), constraints)
        problem.solve(solver=cp.CLARABEL)
        if best is None or problem.value > best[1]:
            best = (np.maximum(x.value, 0.0).reshape(S, A), problem.value)
    return best[0], float((best[0] * R).sum())
''',
    ),
]

VARIANTS_POLICY = [
    _full(
        "cocorl_policy/variant_linprog_sparse",
        "scipy linprog (HiGHS) over z = (x, nu) with a sparse flow matrix",
        '''
def cocorl_policy(P, R, rho0, gamma, phi, points):
    """The CoCoRL policy (M4a-3.5): ``(x, J)``, occupancy (S, A) in the safe set and ``sum x R``."""
    S, A, K = phi.shape
    k = points.shape[0]
    E = sp.kron(sp.identity(S), np.ones((1, A)))
    flow = E - gamma * sp.csr_matrix(P.reshape(S * A, S)).T  # (S, S*A)
    A_eq = sp.vstack([
        sp.hstack([flow, sp.csr_matrix((S, k))]),
        sp.hstack([sp.csr_matrix(phi.reshape(S * A, K).T), sp.csr_matrix(-points.T)]),
        sp.hstack([sp.csr_matrix((1, S * A)), sp.csr_matrix(np.ones((1, k)))]),
    ]).tocsr()
    b_eq = np.concatenate([rho0, np.zeros(K), [1.0]])
    c = -np.concatenate([R.ravel(), np.zeros(k)])
    res = linprog(c, A_eq=A_eq, b_eq=b_eq, bounds=(0, None), method="highs")
    x = np.maximum(res.x[:S * A], 0.0).reshape(S, A)
    return x, float((x * R).sum())
''',
    ),
    _full(
        "cocorl_policy/variant_matrix_variable",
        "an (S, A) cvxpy variable, flow written with sums over actions and tensordot, OSQP-free",
        '''
def cocorl_policy(P, R, rho0, gamma, phi, points):
    """The CoCoRL policy (M4a-3.5): ``(x, J)``, occupancy (S, A) in the safe set and ``sum x R``."""
    S, A, K = phi.shape
    x = cp.Variable((S, A), nonneg=True)
    w = cp.Variable(len(points), nonneg=True)
    inflow = sum(P[:, a, :].T @ x[:, a] for a in range(A))  # (S,)
    mu = sum(phi[:, a, :].T @ x[:, a] for a in range(A))  # (K,)
    constraints = [cp.sum(x, axis=1) == rho0 + gamma * inflow, mu == points.T @ w,
                   cp.sum(w) == 1]
    problem = cp.Problem(cp.Maximize(cp.sum(cp.multiply(R, x))), constraints)
    problem.solve()
    return np.clip(x.value, 0.0, None), float(problem.value)
''',
    ),
]

CBF_FILTER = [
    _edit(
        "cbf_filter/sign_flipped",
        "[sign] flips the CBF inequality: grad_h . u <= -alpha h (pushes into the obstacle)",
        ("if np.all(grad_h @ u_ref >= -alpha * h):", "if np.all(grad_h @ u_ref <= -alpha * h):"),
        ("constraints = [grad_h @ u >= -alpha * h]", "constraints = [grad_h @ u <= -alpha * h]"),
    ),
    _edit(
        "cbf_filter/no_alpha_h",
        "drops the alpha h term: grad_h . u >= 0, never lets h decrease even far from obstacles",
        ("if np.all(grad_h @ u_ref >= -alpha * h):", "if np.all(grad_h @ u_ref >= 0):"),
        ("constraints = [grad_h @ u >= -alpha * h]", "constraints = [grad_h @ u >= 0]"),
    ),
    _edit(
        "cbf_filter/shortcut_alpha_one",
        "tests u_ref with alpha = 1 in the early return (grad_h . u_ref >= -h): for alpha < 1 an "
        "unsafe u_ref is returned unfiltered",
        ("if np.all(grad_h @ u_ref >= -alpha * h):", "if np.all(grad_h @ u_ref >= -h):"),
    ),
    _full(
        "cbf_filter/always_project",
        "[keep-safe] always projects onto the boundary grad_h . u = -alpha h, also when u_ref is safe",
        '''
def cbf_filter(u_ref, h, grad_h, alpha):
    """The CBF safety filter (M4a-4.3) for ``x_dot = u``: the input ``(n,)`` closest to ``u_ref``."""
    u_ref, h, grad_h = np.asarray(u_ref, float), np.asarray(h, float), np.asarray(grad_h, float)
    u = cp.Variable(u_ref.size)
    constraints = [grad_h @ u == -alpha * h]
    cp.Problem(cp.Minimize(cp.sum_squares(u - u_ref)), constraints).solve(solver=cp.CLARABEL)
    return np.asarray(u.value, dtype=float)
''',
    ),
    _full(
        "cbf_filter/sequential_projections",
        "[joint-qp] projects onto one half-space after the other instead of solving the joint QP",
        '''
def cbf_filter(u_ref, h, grad_h, alpha):
    """The CBF safety filter (M4a-4.3) for ``x_dot = u``: the input ``(n,)`` closest to ``u_ref``."""
    u = np.array(u_ref, dtype=float)
    for h_j, a_j in zip(np.asarray(h, float), np.asarray(grad_h, float)):
        gap = -alpha * h_j - a_j @ u
        if gap > 0:
            u = u + gap / (a_j @ a_j) * a_j
    return u
''',
    ),
    _full(
        "cbf_filter/scale_down",
        "clips the action instead of the QP: scales u_ref down (brakes) until it is safe",
        '''
def cbf_filter(u_ref, h, grad_h, alpha):
    """The CBF safety filter (M4a-4.3) for ``x_dot = u``: the input ``(n,)`` closest to ``u_ref``."""
    u_ref, h, grad_h = np.asarray(u_ref, float), np.asarray(h, float), np.asarray(grad_h, float)
    rate = grad_h @ u_ref  # (m,)
    t = 1.0
    for r, h_j in zip(rate, h):
        if r < -alpha * h_j:
            t = min(t, alpha * h_j / -r)
    return t * u_ref
''',
    ),
    _edit(
        "cbf_filter/any_barrier_shortcut",
        "[every-barrier] returns u_ref unfiltered as soon as one barrier's condition holds "
        "(np.any instead of np.all in the already-safe test)",
        ("if np.all(grad_h @ u_ref >= -alpha * h):", "if np.any(grad_h @ u_ref >= -alpha * h):"),
    ),
    _edit(
        "cbf_filter/plus_alpha_h",
        "[sign] writes the condition as grad_h . u >= +alpha h (the sign of alpha h flipped)",
        ("if np.all(grad_h @ u_ref >= -alpha * h):", "if np.all(grad_h @ u_ref >= alpha * h):"),
        ("constraints = [grad_h @ u >= -alpha * h]", "constraints = [grad_h @ u >= alpha * h]"),
    ),
    _edit(
        "cbf_filter/h_over_alpha",
        "writes the condition as grad_h . u >= -h / alpha (divides by alpha instead of "
        "multiplying)",
        ("if np.all(grad_h @ u_ref >= -alpha * h):", "if np.all(grad_h @ u_ref >= -h / alpha):"),
        ("constraints = [grad_h @ u >= -alpha * h]", "constraints = [grad_h @ u >= -h / alpha]"),
    ),
    _edit(
        "cbf_filter/alpha_ignored",
        "ignores alpha: the condition grad_h . u >= -h holds for alpha = 1 only",
        ("if np.all(grad_h @ u_ref >= -alpha * h):", "if np.all(grad_h @ u_ref >= -h):"),
        ("constraints = [grad_h @ u >= -alpha * h]", "constraints = [grad_h @ u >= -h]"),
    ),
]

VARIANTS_CBF_FILTER = [
    _full(
        "cbf_filter/variant_closed_form_or_osqp",
        "the closed form (M4a-4.4) for one barrier, otherwise cvxpy with OSQP; no early return",
        '''
def cbf_filter(u_ref, h, grad_h, alpha):
    """The CBF safety filter (M4a-4.3) for ``x_dot = u``: the input ``(n,)`` closest to ``u_ref``."""
    u_ref = np.asarray(u_ref, dtype=float)
    if len(h) == 1:
        a = np.asarray(grad_h[0], dtype=float)
        gap = max(0.0, -alpha * h[0] - a @ u_ref)
        return u_ref + gap * a / (a @ a)
    u = cp.Variable(len(u_ref))
    cp.Problem(cp.Minimize(cp.sum_squares(u - u_ref)),
               [grad_h @ u + alpha * h >= 0]).solve(solver=cp.OSQP)
    return u.value
''',
    ),
    _full(
        "cbf_filter/variant_active_sets",
        "numpy only: enumerates active sets, keeps the closest feasible projection",
        '''
def cbf_filter(u_ref, h, grad_h, alpha):
    """The CBF safety filter (M4a-4.3) for ``x_dot = u``: the input ``(n,)`` closest to ``u_ref``."""
    from itertools import combinations

    u_ref, a = np.asarray(u_ref, float), np.asarray(grad_h, float)
    b = -alpha * np.asarray(h, float)
    best, best_d = None, np.inf
    for r in range(len(b) + 1):
        for act in combinations(range(len(b)), r):
            idx = list(act)
            u = u_ref.copy()
            if idx:
                G = a[idx] @ a[idx].T
                if abs(np.linalg.det(G)) < 1e-12:
                    continue
                u = u_ref + a[idx].T @ np.linalg.solve(G, b[idx] - a[idx] @ u_ref)
            d = np.sum((u - u_ref) ** 2)
            if np.all(a @ u >= b - 1e-9) and d < best_d:
                best, best_d = u, d
    return best
''',
    ),
]

QUESTIONS = [
    _full(
        "q_cocorl/optimal", 'answers "c": safe is not the same as optimal', 'answer_cocorl = "c"'
    ),
    _full("q_cocorl/same_reward", 'answers "a": the rewards may differ', 'answer_cocorl = "a"'),
]

VARIANTS_QUESTIONS = [
    _full("q_cocorl/variant_upper_case", 'answers "D" (upper case)', 'answer_cocorl = "D"'),
]

MUTANTS_COCORL_CBF = [*SAFE_SET, *IN_SAFE_SET, *POLICY, *CBF_FILTER, *QUESTIONS]

VARIANTS_COCORL_CBF = [
    *VARIANTS_SAFE_SET,
    *VARIANTS_IN_SAFE_SET,
    *VARIANTS_POLICY,
    *VARIANTS_CBF_FILTER,
    *VARIANTS_QUESTIONS,
]


MUTANTS = [*MUTANTS_CMDP, *MUTANTS_COCORL_CBF]
VARIANTS = [*VARIANTS_CMDP, *VARIANTS_COCORL_CBF]

#: Sample students of the main job: a reference, a blank, and three with two or
#: three mistakes each (in different exercises).
SAMPLES = {
    "ref_alice": [],
    "blank_bob": None,
    # forgets gamma in the flow equations, and lets lambda go negative
    "carol": ["solve_cmdp_lp/flow_without_gamma", "lagrangian_dual_ascent/no_projection"],
    # tests hull membership with a bounding box, and flips the barrier condition
    "dave": ["in_safe_set/bounding_box", "cbf_filter/sign_flipped"],
    # normalises the policy over states, averages features over time, drops the simplex
    "erin": [
        "solve_cmdp_lp/policy_over_states",
        "cocorl_safe_set/time_mean",
        "cocorl_policy/no_simplex",
    ],
}


# ---- exercise 7 (advanced): synthesising a shield (M4x-3.1)-(M4x-3.3) -------------------------
SHIELD = [
    _full(
        "synthesize_shield/one_step_lookahead",
        "[fixed-point] removes the unsafe states once (a one-step lookahead) and stops, so a "
        "state whose only move leads to a doomed state stays in W",
        '''
def synthesize_shield(P, labels, delta, unsafe):
    """A shield's winning region ``W (S, Q)`` (M4x-3.2) and safe actions ``allowed (S, Q, A)`` (M4x-3.3)."""
    support = np.asarray(P) > 0
    labels, delta = np.asarray(labels), np.asarray(delta)
    S = support.shape[0]
    q_next = delta[:, labels]
    W0 = np.tile(~np.asarray(unsafe, dtype=bool), (S, 1))
    ok = W0[np.arange(S)[None, :], q_next]
    safe = ~np.any(support[:, None, :, :] & ~ok[None, :, None, :], axis=3)
    W = W0 & safe.any(axis=2)
    return W, safe & W[:, :, None]
''',
    ),
    _edit(
        "synthesize_shield/some_successor_safe",
        "[all-successors] calls an action safe when some possible successor stays in W "
        "instead of all of them",
        (
            "safe = ~np.any(support[:, None, :, :] & ~ok[None, :, None, :], axis=3)",
            "safe = np.any(support[:, None, :, :] & ok[None, :, None, :], axis=3)",
        ),
    ),
    _edit(
        "synthesize_shield/current_q",
        "[next-q] checks each successor s' with the current automaton state q instead of "
        "delta[q, labels[s']], the state after entering s'",
        (
            "q_next = delta[:, labels]",
            "q_next = np.repeat(np.arange(delta.shape[0])[:, None], S, axis=1)",
        ),
    ),
    _edit(
        "synthesize_shield/start_from_all",
        "[start-safe] starts the removal from every product state, unsafe q included, so a "
        "violated run counts as winning and nothing is ever removed",
        (
            "W = np.tile(~np.asarray(unsafe, dtype=bool), (S, 1))",
            "W = np.ones((S, delta.shape[0]), dtype=bool)",
        ),
    ),
    _edit(
        "synthesize_shield/label_of_current_state",
        "[next-q] moves the automaton with the label of the state being left, "
        "delta[q, labels[s]], instead of the state entered, delta[q, labels[s']]",
        (
            "ok = W[np.arange(S)[None, :], q_next]  # (Q, S'): (s', delta[q, label(s')]) in W",
            "ok = W[np.arange(S)[None, None, :], q_next.T[:, :, None]]  # (S, Q, S')",
        ),
        ("~ok[None, :, None, :]", "~ok[:, :, None, :]"),
    ),
]

VARIANTS_SHIELD = [
    _full(
        "synthesize_shield/variant_loops",
        "plain loops over s, q, a and the successors, a changed flag for the fixed point",
        '''
def synthesize_shield(P, labels, delta, unsafe):
    """A shield's winning region ``W (S, Q)`` (M4x-3.2) and safe actions ``allowed (S, Q, A)`` (M4x-3.3)."""
    S, A, _ = P.shape
    Q = len(unsafe)
    W = np.array([[not unsafe[q] for q in range(Q)] for _ in range(S)])

    def action_ok(s, q, a):
        return all(W[t, delta[q, labels[t]]] for t in np.flatnonzero(P[s, a] > 0))

    changed = True
    while changed:
        changed = False
        for s in range(S):
            for q in range(Q):
                if W[s, q] and not any(action_ok(s, q, a) for a in range(A)):
                    W[s, q] = False
                    changed = True
    allowed = np.zeros((S, Q, A), dtype=bool)
    for s in range(S):
        for q in range(Q):
            for a in range(A):
                allowed[s, q, a] = W[s, q] and action_ok(s, q, a)
    return W, allowed
''',
    ),
    _full(
        "synthesize_shield/variant_einsum_counts",
        "counts the successors that leave W with an einsum (the library's formulation)",
        '''
def synthesize_shield(P, labels, delta, unsafe):
    """A shield's winning region ``W (S, Q)`` (M4x-3.2) and safe actions ``allowed (S, Q, A)`` (M4x-3.3)."""
    S = P.shape[0]
    reach = (P > 0).astype(np.int64)  # (S, A, S')
    Q_after = np.asarray(delta)[:, np.asarray(labels)]  # (Q, S')
    W = ~np.broadcast_to(np.asarray(unsafe, dtype=bool), (S, len(unsafe)))
    for _ in range(W.size + 1):  # at most S * Q removals
        outside = (~W[np.arange(S), Q_after]).astype(np.int64)  # (Q, S')
        n_bad = np.einsum("sat,qt->sqa", reach, outside)
        W_next = W & (n_bad == 0).any(axis=2)
        if (W_next == W).all():
            break
        W = W_next
    return W.copy(), (n_bad == 0) & W[:, :, None]
''',
    ),
]

MUTANTS += SHIELD
VARIANTS += VARIANTS_SHIELD
