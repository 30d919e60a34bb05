"""Mutant catalogue of assignment M6 (reward design): plausible mistakes, correct variants, sample students.

Built with :class:`autograder.qa.mutants.CatalogueBuilder` like M1's and M4's;
``tests/test_assignments.py`` grades every entry. A description that starts with a
``[tag]`` embodies a mistake the exercise header warns about; it must fail the
visible case of the same tag (``tests/test_teaching_quality.py``).
"""

from pathlib import Path

from autograder.qa.mutants import CatalogueBuilder

_build = CatalogueBuilder(Path(__file__).with_name("m6_reward_design.py"))
_edit, _full = _build.edit, _build.full


# ---- exercise 1: option_model ------------------------------------------------
OPTION_MODEL = [
    _edit(
        "option_model/no_discount_inside",
        "[discount] forgets gamma while the option carries on: M = P_pi diag(1 - beta)",
        ("M = gamma * P_pi * (1.0 - beta)[None, :]", "M = P_pi * (1.0 - beta)[None, :]"),
    ),
    _edit(
        "option_model/beta_of_current_state",
        "[beta-next-state] applies the termination of the state the step starts from, "
        "diag(beta) P_pi: termination one step late",
        ("M = gamma * P_pi * (1.0 - beta)[None, :]", "M = gamma * (1.0 - beta)[:, None] * P_pi"),
        (
            "P_o = np.linalg.solve(lhs, gamma * P_pi * beta[None, :])",
            "P_o = np.linalg.solve(lhs, gamma * beta[:, None] * P_pi)",
        ),
    ),
    _edit(
        "option_model/reward_not_policy_weighted",
        "[r-pi] averages the reward over all actions instead of weighting it by the option's policy",
        ("r_pi = (pi * R).sum(axis=1)  # (S,)", "r_pi = R.mean(axis=1)  # (S,)"),
    ),
    _edit(
        "option_model/stop_mass_without_beta",
        "forgets diag(beta) in the stopping mass: P_o = (I - M)^{-1} gamma P_pi",
        (
            "P_o = np.linalg.solve(lhs, gamma * P_pi * beta[None, :])",
            "P_o = np.linalg.solve(lhs, gamma * P_pi)",
        ),
    ),
    _edit(
        "option_model/p_o_without_gamma",
        "[discount] leaves the gamma of the final step out of P_o: gamma P_pi diag(beta) "
        "becomes P_pi diag(beta)",
        (
            "P_o = np.linalg.solve(lhs, gamma * P_pi * beta[None, :])",
            "P_o = np.linalg.solve(lhs, P_pi * beta[None, :])",
        ),
    ),
    _edit(
        "option_model/beta_and_one_minus_beta_swapped",
        "swaps the continuation and the stopping weights: carries on with beta and stops "
        "with 1 - beta",
        ("M = gamma * P_pi * (1.0 - beta)[None, :]", "M = gamma * P_pi * beta[None, :]"),
        (
            "P_o = np.linalg.solve(lhs, gamma * P_pi * beta[None, :])",
            "P_o = np.linalg.solve(lhs, gamma * P_pi * (1.0 - beta)[None, :])",
        ),
    ),
    _edit(
        "option_model/p_pi_transposed",
        "builds P_pi transposed, P_pi[s', s] (einsum 'sa,sat->ts')",
        ('P_pi = np.einsum("sa,sat->st", pi, P)', 'P_pi = np.einsum("sa,sat->ts", pi, P)'),
    ),
    _edit(
        "option_model/r_o_never_stops",
        "computes R_o as if the option never stopped, (I - gamma P_pi)^{-1} r_pi, without "
        "the continuation weights 1 - beta",
        (
            "R_o = np.linalg.solve(lhs, r_pi)",
            "R_o = np.linalg.solve(np.eye(S) - gamma * P_pi, r_pi)",
        ),
    ),
]

VARIANTS_OPTION_MODEL = [
    _full(
        "option_model/variant_fixed_point",
        "iterates both Bellman equations to a fixed point (1e-14) instead of solving them",
        """
def option_model(P, R, gamma, pi, beta):
    '''Multi-time model (M6-1.2)-(M6-1.4) of the option ``(pi, beta)``: ``R_o`` (S,) and ``P_o`` (S, S).'''
    P_pi = mdp.policy_transitions(P, pi)
    r_pi = np.sum(pi * R, axis=1)
    cont = gamma * P_pi * (1 - beta)
    stop = gamma * P_pi * beta
    R_o, P_o = np.zeros_like(r_pi), np.zeros_like(P_pi)
    for _ in range(100_000):
        R_new, P_new = r_pi + cont @ R_o, stop + cont @ P_o
        done = max(np.abs(R_new - R_o).max(), np.abs(P_new - P_o).max()) < 1e-14
        R_o, P_o = R_new, P_new
        if done:
            break
    return R_o, P_o
""",
    ),
    _full(
        "option_model/variant_inverse_loops",
        "builds P_pi and r_pi with loops over actions and uses one explicit inverse",
        """
def option_model(P, R, gamma, pi, beta):
    '''Multi-time model (M6-1.2)-(M6-1.4) of the option ``(pi, beta)``: ``R_o`` (S,) and ``P_o`` (S, S).'''
    S, A, _ = P.shape
    P_pi = np.zeros((S, S))
    r_pi = np.zeros(S)
    for a in range(A):
        P_pi += pi[:, a:a + 1] * P[:, a, :]
        r_pi += pi[:, a] * R[:, a]
    inv = np.linalg.inv(np.eye(S) - gamma * P_pi @ np.diag(1 - beta))
    return inv @ r_pi, inv @ (gamma * P_pi @ np.diag(beta))
""",
    ),
]

# ---- exercise 2: smdp_value_iteration ----------------------------------------
SMDP = [
    _edit(
        "smdp_value_iteration/extra_gamma",
        "[extra-gamma] discounts the option models a second time: R_o + gamma P_o V",
        (
            "Q = np.where(I_O, R_O + P_O @ V, -np.inf)  # (O, S)",
            "Q = np.where(I_O, R_O + gamma * P_O @ V, -np.inf)  # (O, S)",
        ),
        (
            "Q = np.where(I_O, R_O + P_O @ V, -np.inf)\n    return",
            "Q = np.where(I_O, R_O + gamma * P_O @ V, -np.inf)\n    return",
        ),
    ),
    _edit(
        "smdp_value_iteration/gamma_not_own_discount",
        "[own-discount] replaces each option's own discounting by one factor gamma (normalises "
        "the rows of P_o and multiplies by gamma)",
        (
            "P_O = np.stack([m[1] for m in models])  # (O, S, S)",
            "P_O = np.stack([m[1] for m in models])  # (O, S, S)\n"
            "    P_O = gamma * P_O / np.maximum(P_O.sum(axis=2, keepdims=True), 1e-300)",
        ),
    ),
    _edit(
        "smdp_value_iteration/ignores_initiation",
        "[initiation] takes the max over all options, ignoring their initiation sets",
        ("Q = np.where(I_O, R_O + P_O @ V, -np.inf)  # (O, S)", "Q = R_O + P_O @ V  # (O, S)"),
        ("Q = np.where(I_O, R_O + P_O @ V, -np.inf)\n    return", "Q = R_O + P_O @ V\n    return"),
    ),
    _edit(
        "smdp_value_iteration/ten_backups",
        "stops after 10 backups instead of the stopping rule",
        ("    while True:\n", "    for _ in range(10):\n"),
    ),
    _edit(
        "smdp_value_iteration/disallowed_as_zero",
        "gives an option that may not start the value 0 instead of leaving it out of the max",
        (
            "Q = np.where(I_O, R_O + P_O @ V, -np.inf)  # (O, S)",
            "Q = np.where(I_O, R_O + P_O @ V, 0.0)  # (O, S)",
        ),
        (
            "Q = np.where(I_O, R_O + P_O @ V, -np.inf)\n    return",
            "Q = np.where(I_O, R_O + P_O @ V, 0.0)\n    return",
        ),
    ),
    _edit(
        "smdp_value_iteration/choice_unmasked",
        "computes V over the allowed options but picks choice among all options, also those "
        "that may not start",
        ("Q = np.where(I_O, R_O + P_O @ V, -np.inf)\n    return", "Q = R_O + P_O @ V\n    return"),
    ),
    _edit(
        "smdp_value_iteration/divides_by_gamma",
        "writes the stopping rule as delta <= tol (1 - gamma) / gamma: a division by zero at "
        "gamma = 0",
        (
            "threshold = tol * (1 - gamma) / gamma if gamma > 0 else np.inf",
            "threshold = tol * (1 - gamma) / gamma",
        ),
    ),
]

VARIANTS_SMDP = [
    _full(
        "smdp_value_iteration/variant_state_loops_own_models",
        "calls the student's own option_model per option and takes the max state by state",
        """
def smdp_value_iteration(P, R, gamma, pis, betas, I_O, tol=1e-8):
    '''SMDP value iteration (M6-1.5) over options; returns ``V`` (S,) and ``choice`` (S,) int.'''
    O, S = I_O.shape
    R_O, P_O = [], []
    for o in range(O):
        r, p = option_model(P, R, gamma, pis[o], betas[o])
        R_O.append(r)
        P_O.append(p)
    V = np.zeros(S)
    choice = np.zeros(S, dtype=int)
    for _ in range(1_000_000):
        V_new = np.empty(S)
        for s in range(S):
            vals = [R_O[o][s] + P_O[o][s] @ V if I_O[o, s] else -np.inf for o in range(O)]
            choice[s] = int(np.argmax(vals))
            V_new[s] = vals[choice[s]]
        delta = np.max(np.abs(V_new - V))
        V = V_new
        if gamma == 0 or delta <= tol * (1 - gamma) / gamma:
            break
    for s in range(S):
        vals = [R_O[o][s] + P_O[o][s] @ V if I_O[o, s] else -np.inf for o in range(O)]
        choice[s] = int(np.argmax(vals))
    return V, choice
""",
    ),
    _full(
        "smdp_value_iteration/variant_einsum_big_negative",
        "einsum backups, a large negative number for unavailable options, a tighter stopping rule",
        """
def smdp_value_iteration(P, R, gamma, pis, betas, I_O, tol=1e-8):
    '''SMDP value iteration (M6-1.5) over options; returns ``V`` (S,) and ``choice`` (S,) int.'''
    models = [option_model(P, R, gamma, pi, beta) for pi, beta in zip(pis, betas)]
    R_O = np.array([r for r, _ in models])
    P_O = np.array([p for _, p in models])
    penalty = np.where(I_O, 0.0, -1e12)
    V = np.zeros(R_O.shape[1])
    while True:
        V_new = (R_O + np.einsum("ost,t->os", P_O, V) + penalty).max(axis=0)
        if np.max(np.abs(V_new - V)) <= 0.1 * tol * (1 - gamma):
            V = V_new
            break
        V = V_new
    return V, np.argmax(R_O + np.einsum("ost,t->os", P_O, V) + penalty, axis=0)
""",
    ),
]

# ---- exercise 3: optimal_internal_reward -------------------------------------
ORI = [
    _edit(
        "optimal_internal_reward/internal_utility",
        "[objective-utility] scores each candidate by its own internal reward w instead of the "
        "designer's objective utility",
        (
            "        return float(np.mean([w_objective[agent(w, s)].sum() for s in seeds]))",
            "        return float(np.mean([np.asarray(w, dtype=float)[agent(w, s)].sum() for s in seeds]))",
        ),
    ),
    _edit(
        "optimal_internal_reward/range_seeds",
        "[seeds] uses seeds 0, 1, ... (range(len(seeds))) instead of the given seeds",
        ("for s in seeds]))", "for s in range(len(seeds))]))"),
    ),
    _edit(
        "optimal_internal_reward/argmin",
        "returns the worst candidate (argmin)",
        ("return int(np.argmax(mean_utility))", "return int(np.argmin(mean_utility))"),
    ),
    _edit(
        "optimal_internal_reward/sum_not_mean",
        "sums the utilities over the seeds instead of averaging them",
        (
            "        return float(np.mean([w_objective[agent(w, s)].sum() for s in seeds]))",
            "        return float(np.sum([w_objective[agent(w, s)].sum() for s in seeds]))",
        ),
    ),
    _edit(
        "optimal_internal_reward/seeds_shifted_per_candidate",
        "[seeds] runs candidate g with the seeds s + g, so the candidates are not compared "
        "on the same lifetimes",
        ("    def score(w):\n", "    def score(w, g=0):\n"),
        ("agent(w, s)", "agent(w, s + g)"),
        ("[score(w) for w in grid]", "[score(w, g) for g, w in enumerate(grid)]"),
    ),
    _edit(
        "optimal_internal_reward/ties_to_last",
        "breaks ties towards the highest index instead of the lowest",
        (
            "return int(np.argmax(mean_utility)),",
            "return int(np.flatnonzero(mean_utility == mean_utility.max())[-1]),",
        ),
    ),
]

VARIANTS_ORI = [
    _full(
        "optimal_internal_reward/variant_counts",
        "counts fish, bait and hungry steps with np.bincount; explicit loops",
        """
def optimal_internal_reward(agent, grid, w_objective, seeds):
    '''Grid search (M6-3.1) by mean objective utility; returns ``(best, mean_utility, objective_utility)``.'''
    def utility(w):
        total = 0.0
        for seed in seeds:
            counts = np.bincount(agent(w, seed), minlength=3)
            total += float(np.dot(counts, w_objective))
        return total / len(seeds)

    mean_utility = np.zeros(len(grid))
    for g in range(len(grid)):
        mean_utility[g] = utility(grid[g])
    best = 0
    for g in range(1, len(grid)):
        if mean_utility[g] > mean_utility[best]:
            best = g
    return best, mean_utility, utility(np.asarray(w_objective))
""",
    ),
    _full(
        "optimal_internal_reward/variant_matrix",
        "collects all histories into one (G, n_seeds, T) array and scores them with np.take",
        """
def optimal_internal_reward(agent, grid, w_objective, seeds):
    '''Grid search (M6-3.1) by mean objective utility; returns ``(best, mean_utility, objective_utility)``.'''
    w_O = np.array(w_objective, dtype=float)
    H = np.array([[agent(w, s) for s in seeds] for w in grid])
    mean_utility = np.take(w_O, H).sum(axis=2).mean(axis=1)
    H_O = np.array([agent(w_O, s) for s in seeds])
    return int(mean_utility.argmax()), mean_utility, float(np.take(w_O, H_O).sum(axis=1).mean())
""",
    ),
]

# ---- exercise 4: pgrd_gradient -----------------------------------------------
PGRD = [
    _edit(
        "pgrd_gradient/one_level_too_many",
        "[depth] runs depth backups on top of Q^1 = R (one level too deep)",
        ("for _ in range(depth - 1):", "for _ in range(depth):"),
    ),
    _edit(
        "pgrd_gradient/no_temperature",
        "[tau] forgets the 1 / tau of the softmax in the gradient",
        (
            "return mu, mu[:, :, None] / tau * (dQ - mean[:, None, :])",
            "return mu, mu[:, :, None] * (dQ - mean[:, None, :])",
        ),
    ),
    _edit(
        "pgrd_gradient/no_centring",
        "[centre] differentiates the softmax as mu / tau * dQ, without subtracting the mean",
        (
            "return mu, mu[:, :, None] / tau * (dQ - mean[:, None, :])",
            "return mu, mu[:, :, None] / tau * dQ",
        ),
    ),
    _edit(
        "pgrd_gradient/ignores_max",
        "[max-depth] a planner gradient that ignores the max at depth > 1: dQ = phi at every depth",
        (
            'dQ = phi + gamma * np.einsum("sat,tk->sak", P, dV)  # (S, A, K)',
            "dQ = phi  # (S, A, K): the recursion ignored",
        ),
    ),
    _edit(
        "pgrd_gradient/mean_not_argmax",
        "[max-depth] follows the average of dQ over the next actions instead of the argmax",
        (
            "b = Q.argmax(axis=1)  # (S,) argmax in each next state\n"
            "        V, dV = Q[np.arange(S), b], dQ[np.arange(S), b]  # (S,), (S, K)",
            "b = Q.argmax(axis=1)  # (S,) argmax in each next state\n"
            "        V, dV = Q[np.arange(S), b], dQ.mean(axis=1)  # (S,), (S, K)",
        ),
    ),
    _edit(
        "pgrd_gradient/max_of_gradient",
        "[max-depth] takes the elementwise max of dQ over the next actions instead of dQ at "
        "the maximising action b*(s')",
        (
            "V, dV = Q[np.arange(S), b], dQ[np.arange(S), b]  # (S,), (S, K)",
            "V, dV = Q[np.arange(S), b], dQ.max(axis=1)  # (S,), (S, K)",
        ),
    ),
    _edit(
        "pgrd_gradient/softmax_without_max_shift",
        "exponentiates Q / tau without subtracting each row's max: np.exp overflows (NaN "
        "probabilities) once Q / tau passes about 710",
        (
            "mu = np.exp(Z - Z.max(axis=1, keepdims=True))",
            "mu = np.exp(Z)",
        ),
    ),
    _edit(
        "pgrd_gradient/recursion_without_phi",
        "leaves the immediate reward's gradient phi out of the recursion: dQ = gamma P dV",
        ("dQ = phi + gamma * np.einsum(", "dQ = gamma * np.einsum("),
    ),
]

VARIANTS_PGRD = [
    _full(
        "pgrd_gradient/variant_state_loop_jacobian",
        "softmax Jacobian (diag(mu) - mu mu^T) / tau per state, levels kept in a list",
        """
def pgrd_gradient(P, phi, theta, gamma, depth, tau):
    '''Boltzmann policy of the depth-D planner (M6-4.1)-(M6-4.2) and its Jacobian (M6-4.3)-(M6-4.4): (S, A), (S, A, K).'''
    S, A, K = phi.shape
    R = np.tensordot(phi, theta, axes=([2], [0]))
    Qs, dQs = [R], [phi]
    for d in range(1, depth):
        Q_prev, dQ_prev = Qs[-1], dQs[-1]
        best = np.argmax(Q_prev, axis=1)
        V = Q_prev[np.arange(S), best]
        dV = dQ_prev[np.arange(S), best, :]
        Qs.append(R + gamma * np.tensordot(P, V, axes=([2], [0])))
        dQs.append(phi + gamma * np.tensordot(P, dV, axes=([2], [0])))
    Q, dQ = Qs[-1], dQs[-1]
    mu = np.zeros((S, A))
    dmu = np.zeros((S, A, K))
    for s in range(S):
        z = Q[s] / tau
        p = np.exp(z - z.max())
        p = p / p.sum()
        mu[s] = p
        J = (np.diag(p) - np.outer(p, p)) / tau
        dmu[s] = J @ dQ[s]
    return mu, dmu
""",
    ),
    _full(
        "pgrd_gradient/variant_reshape_matmul",
        "flattens P to (S*A, S) and uses matrix products; log-sum-exp softmax",
        """
def pgrd_gradient(P, phi, theta, gamma, depth, tau):
    '''Boltzmann policy of the depth-D planner (M6-4.1)-(M6-4.2) and its Jacobian (M6-4.3)-(M6-4.4): (S, A), (S, A, K).'''
    S, A, K = phi.shape
    P2 = P.reshape(S * A, S)
    R = phi.reshape(S * A, K) @ theta
    Q = R.reshape(S, A)
    dQ = phi.reshape(S * A, K)
    for _ in range(depth - 1):
        idx = np.arange(S) * A + Q.argmax(axis=1)
        V, dV = Q.ravel()[idx], dQ[idx]
        Q = (R + gamma * P2 @ V).reshape(S, A)
        dQ = phi.reshape(S * A, K) + gamma * P2 @ dV
    dQ = dQ.reshape(S, A, K)
    z = Q / tau
    log_mu = z - (z.max(axis=1, keepdims=True)
                  + np.log(np.exp(z - z.max(axis=1, keepdims=True)).sum(axis=1, keepdims=True)))
    mu = np.exp(log_mu)
    dlog = (dQ - (mu[:, :, None] * dQ).sum(axis=1, keepdims=True)) / tau
    return mu, mu[:, :, None] * dlog
""",
    ),
]

# ---- exercise 5: ellipsoid_repeated_irl --------------------------------------
ELLIPSOID = [
    _edit(
        "ellipsoid_repeated_irl/cut_sign",
        "[cut-sign] cuts with the wrong sign (g = x - x* instead of x* - x, or the centre "
        "moved by -b / (d + 1)): keeps the half without theta_star",
        ("g = x_star - x\n", "g = x - x_star\n"),
    ),
    _edit(
        "ellipsoid_repeated_irl/no_scale",
        "[scale] leaves out the factor d^2 / (d^2 - 1) of the shape matrix",
        (
            "A = d**2 / (d**2 - 1) * (A - 2 / (d + 1) * np.outer(b, b))",
            "A = A - 2 / (d + 1) * np.outer(b, b)",
        ),
    ),
    _edit(
        "ellipsoid_repeated_irl/any_loss_is_a_mistake",
        "[threshold] counts every positive loss as a mistake (loss > 0 instead of > eps)",
        (
            "if (R_t + theta_star) @ (x_star - x) > eps:",
            "if (R_t + theta_star) @ (x_star - x) > 0:",
        ),
    ),
    _edit(
        "ellipsoid_repeated_irl/centre_step_over_d",
        "moves the centre by b / d instead of b / (d + 1)",
        ("c = c + b / (d + 1)", "c = c + b / d"),
    ),
    _edit(
        "ellipsoid_repeated_irl/radius_not_squared",
        "starts from A = r0 I instead of r0^2 I: the shape matrix holds the squared radius",
        (
            "A = (np.sqrt(d) * (1 + eps / 2)) ** 2 * np.eye(d)",
            "A = np.sqrt(d) * (1 + eps / 2) * np.eye(d)",
        ),
    ),
    _edit(
        "ellipsoid_repeated_irl/unit_ball",
        "starts from the unit ball A = I instead of A = r0^2 I with r0 = sqrt(d) (1 + eps / 2)",
        ("A = (np.sqrt(d) * (1 + eps / 2)) ** 2 * np.eye(d)", "A = np.eye(d)"),
    ),
    _edit(
        "ellipsoid_repeated_irl/loss_at_least_eps",
        "counts a loss equal to eps as a mistake (loss >= eps instead of > eps)",
        (
            "if (R_t + theta_star) @ (x_star - x) > eps:",
            "if (R_t + theta_star) @ (x_star - x) >= eps:",
        ),
    ),
    _edit(
        "ellipsoid_repeated_irl/proposal_without_task_reward",
        "proposes the arm that is best for the centre c alone, argmax x . c, forgetting the "
        "task reward R_t",
        ("x = X[np.argmax(X @ (R_t + c))]", "x = X[np.argmax(X @ c)]"),
    ),
]

ELLIPSOID += [
    _edit(
        "ellipsoid_repeated_irl/cut_factor_one",
        "subtracts 1 / (d + 1) b b^T in the cut of the shape matrix instead of 2 / (d + 1) b b^T "
        "(the factor 2 of (M6-5.7) missing)",
        ("A - 2 / (d + 1) * np.outer(b, b)", "A - 1 / (d + 1) * np.outer(b, b)"),
    ),
    _edit(  # blind round E
        "ellipsoid_repeated_irl/cut_constants_from_arms",
        "uses the number of arms K of the task, len(X), where the dimension d belongs in the "
        "cut's constants: c + b / (K + 1) and K^2 / (K^2 - 1) (A - 2 / (K + 1) b b^T)",
        ("c = c + b / (d + 1)", "c = c + b / (len(X) + 1)"),
        (
            "A = d**2 / (d**2 - 1) * (A - 2 / (d + 1) * np.outer(b, b))",
            "A = len(X) ** 2 / (len(X) ** 2 - 1) * (A - 2 / (len(X) + 1) * np.outer(b, b))",
        ),
    ),
    _edit(
        "ellipsoid_repeated_irl/proposal_ignores_centre",
        "proposes the arm best for the task reward alone, argmax x . R_t, ignoring the centre c "
        "(the agent's current estimate of theta)",
        ("x = X[np.argmax(X @ (R_t + c))]", "x = X[np.argmax(X @ R_t)]"),
    ),
]

VARIANTS_ELLIPSOID = [
    _full(
        "ellipsoid_repeated_irl/variant_indexed_loop",
        "an indexed loop over tasks, the arm values compared explicitly, outer product by broadcasting",
        """
def ellipsoid_repeated_irl(arms, task_rewards, theta_star, eps):
    '''Ellipsoid algorithm (M6-5.6)-(M6-5.7) over a task sequence; returns ``(mistakes, c, A)``.'''
    d = len(theta_star)
    r0 = np.sqrt(d) * (1.0 + 0.5 * eps)
    c, A = np.zeros(d), np.eye(d) * r0 * r0
    mistakes = 0
    for t in range(len(arms)):
        X, R_t = arms[t], task_rewards[t]
        agent_values = X @ (R_t + c)
        human_values = X @ (R_t + theta_star)
        i, j = int(np.argmax(agent_values)), int(np.argmax(human_values))
        loss = human_values[j] - human_values[i]
        if loss > eps:
            mistakes = mistakes + 1
            g = X[j] - X[i]
            Ag = A @ g
            b = Ag / np.sqrt(g @ Ag)
            c = c + b / (d + 1.0)
            A = (A - (2.0 / (d + 1.0)) * b[:, None] * b[None, :]) * (d * d / (d * d - 1.0))
    return mistakes, c, A
""",
    ),
    _full(
        "ellipsoid_repeated_irl/variant_helper_function",
        "the cut in a helper function (defined inside), arms chosen with max over a list",
        """
def ellipsoid_repeated_irl(arms, task_rewards, theta_star, eps):
    '''Ellipsoid algorithm (M6-5.6)-(M6-5.7) over a task sequence; returns ``(mistakes, c, A)``.'''
    d = theta_star.shape[0]

    def cut(c, A, g):
        b = A.dot(g) / np.sqrt(g.dot(A).dot(g))
        return c + b / (d + 1), d**2 / (d**2 - 1) * (A - 2 * np.outer(b, b) / (d + 1))

    c, A = np.zeros(d), d * (1 + eps / 2) ** 2 * np.identity(d)
    count = 0
    for X, R_t in zip(arms, task_rewards):
        x = X[max(range(len(X)), key=lambda k: (X[k] @ (R_t + c), -k))]
        x_star = X[max(range(len(X)), key=lambda k: (X[k] @ (R_t + theta_star), -k))]
        if np.dot(R_t + theta_star, x_star - x) > eps:
            count += 1
            c, A = cut(c, A, x_star - x)
    return count, c, A
""",
    ),
]

# ---- exercise 6: in_consistent_reward_set ------------------------------------
NG = [
    _edit(
        "in_consistent_reward_set/strict_inequality",
        "[zero] demands a strictly positive margin for every other action (> 0): rewards with ties, "
        "such as R = 0, are rejected",
        (
            "        return bool(margins.min() >= -1e-9)",
            "        others = np.ones(margins.shape, bool)\n"
            "        others[np.arange(S), pi_star] = False\n"
            "        return bool(margins[others].min() > 0)",
        ),
    ),
    _edit(
        "in_consistent_reward_set/strict_with_own_action",
        "[zero] demands margins.min() > 0 over all actions, pi*'s own action included: its "
        "margin is always 0, so no state reward is ever consistent",
        ("return bool(margins.min() >= -1e-9)", "return bool(margins.min() > 0)"),
    ),
    _edit(
        "in_consistent_reward_set/sign_flipped",
        "[sign] uses P_a - P_pi* instead of P_pi* - P_a",
        (
            "margins = (P_pi @ V)[:, None] - P @ V  # (S, A): (P_pi - P_a) V",
            "margins = P @ V - (P_pi @ V)[:, None]  # (S, A): (P_a - P_pi) V",
        ),
    ),
    _edit(
        "in_consistent_reward_set/state_reward_only",
        "[shaping] turns an (S, A) reward into a state reward by averaging over actions",
        (
            "    R = np.asarray(R, dtype=float)\n    if R.ndim == 1:",
            "    R = np.asarray(R, dtype=float)\n    if R.ndim == 2:\n        R = R.mean(axis=1)\n"
            "    if R.ndim == 1:",
        ),
    ),
    _edit(
        "in_consistent_reward_set/shaped_no_gamma",
        "drops the discount in the action values of an (S, A) reward: Q = R + P V instead of "
        "R + gamma P V",
        ("Q = R + gamma * P @ V", "Q = R + P @ V"),
    ),
    _edit(
        "in_consistent_reward_set/one_step_margin",
        "checks the one-step margin (P_pi* - P_a) R without (I - gamma P_pi*)^{-1}",
        (
            "V = np.linalg.solve(np.eye(S) - gamma * P_pi, R)  # (I - gamma P_pi)^{-1} R",
            "V = R  # the inverse forgotten",
        ),
    ),
]

VARIANTS_NG = [
    _full(
        "in_consistent_reward_set/variant_q_form_always",
        "always uses the Q-value form (a state reward broadcast to (S, A))",
        """
def in_consistent_reward_set(P, pi_star, R, gamma):
    '''Ng and Russell's condition (M6-5.1); also for (S, A) rewards such as shaped ones (M6-5.2). Returns a bool.'''
    S, A, _ = P.shape
    R = np.asarray(R, dtype=float)
    if R.ndim == 1:
        R = np.repeat(R[:, None], A, axis=1)
    rows = np.arange(S)
    V = np.linalg.solve(np.eye(S) - gamma * P[rows, pi_star], R[rows, pi_star])
    Q = R + gamma * np.einsum("sat,t->sa", P, V)
    return bool(np.all(Q[rows, pi_star][:, None] >= Q - 1e-9))
""",
    ),
    _full(
        "in_consistent_reward_set/variant_inverse_per_action",
        "explicit inverse and one margin vector per action, as written in (M6-5.1)",
        """
def in_consistent_reward_set(P, pi_star, R, gamma):
    '''Ng and Russell's condition (M6-5.1); also for (S, A) rewards such as shaped ones (M6-5.2). Returns a bool.'''
    S, A, _ = P.shape
    P_pi = np.array([P[s, pi_star[s]] for s in range(S)])
    inv = np.linalg.inv(np.eye(S) - gamma * P_pi)
    R = np.array(R, dtype=float)
    if R.ndim == 1:
        for a in range(A):
            if np.min((P_pi - P[:, a, :]) @ inv @ R) < -1e-9:
                return False
        return True
    V = inv @ np.array([R[s, pi_star[s]] for s in range(S)])
    for a in range(A):
        gap = R[np.arange(S), pi_star] - R[:, a] + gamma * (P_pi - P[:, a, :]) @ V
        if np.min(gap) < -1e-9:
            return False
    return True
""",
    ),
]

# ---- concept questions ---------------------------------------------------------
QUESTIONS = [
    _full("q_options/higher_values", 'answers "a": options raise V*', 'answer_options = "a"'),
    _full("q_options/lower_values", 'answers "d": options lower V*', 'answer_options = "d"'),
    _full(
        "q_bait/misspecified", 'answers "a": the objective was misspecified', 'answer_bait = "a"'
    ),
    _full("q_bait/ratio", 'answers "c": only the ratio matters', 'answer_bait = "c"'),
]

VARIANTS_QUESTIONS = [
    _full("q_options/variant_upper_case", 'answers "C" (upper case)', 'answer_options = "C"'),
    _full("q_bait/variant_parenthesised", 'answers "(b)"', 'answer_bait = "(b)"'),
]

MUTANTS = [*OPTION_MODEL, *SMDP, *ORI, *PGRD, *ELLIPSOID, *NG, *QUESTIONS]
VARIANTS = [
    *VARIANTS_OPTION_MODEL,
    *VARIANTS_SMDP,
    *VARIANTS_ORI,
    *VARIANTS_PGRD,
    *VARIANTS_ELLIPSOID,
    *VARIANTS_NG,
    *VARIANTS_QUESTIONS,
]

#: Sample students of the main job: a reference, a blank, and three with two mistakes each
#: (in different exercises).
SAMPLES = {
    "ref_ada": [],
    "blank_ben": None,
    # forgets the discount inside the option model, and the 1 / tau of the softmax
    "cleo": ["option_model/no_discount_inside", "pgrd_gradient/no_temperature"],
    # discounts the SMDP backup twice, and cuts the ellipsoid with the wrong sign
    "dan": ["smdp_value_iteration/extra_gamma", "ellipsoid_repeated_irl/cut_sign"],
    # scores candidates by their own reward, and flips the Ng-Russell margin
    "eve": ["optimal_internal_reward/internal_utility", "in_consistent_reward_set/sign_flipped"],
}
