"""Mutant catalogue of assignment M1: plausible student mistakes, one solution cell each.

A mutant is the full replacement source of one solution cell. Most are small
edits of the reference solution in the master copy (``_edit`` applies them and
fails loudly if the master no longer contains the text it edits, so the
catalogue cannot silently drift from the master); the others are written out
in full. ``tests/test_m1_assignment.py`` grades every mutant with the fast path
and checks that it loses points in its own exercise and keeps full marks
everywhere else (the exercises are isolated).

Loops that a mistake would make endless are capped, as a student's would be
after the first hang: a mutant must cost points, not the grading run.
"""

from pathlib import Path

from autograder.qa.mutants import CatalogueBuilder

_build = CatalogueBuilder(Path(__file__).with_name("m1_mdp_irl.py"))
_edit, _full = _build.edit, _build.full


FROZEN_LAKE = [
    _edit(
        "frozen_lake_mdp/assign_duplicates",
        "[wall-duplicates] assigns P[s, a, s'] = prob, so a next state listed twice at a wall keeps only 1/3",
        ("P[s, a, s_next] += prob", "P[s, a, s_next] = prob"),
    ),
    _edit(
        "frozen_lake_mdp/terminal_restarts",
        "[terminal-absorbing] treats the end of an episode as a restart: holes and the goal jump back to the start",
        (
            "        P[s, :, s] = 1.0  # absorbing ...\n",
            "        P[s, :, :] = env.initial_state_distrib  # the episode restarts\n",
        ),
    ),
    _edit(
        "frozen_lake_mdp/reward_on_next_state",
        "[reward-from-state] stores the reward at the next state's index, R[s_next, a], not at the state moved from",
        ("R[s, a] += prob * reward", "R[s_next, a] += prob * reward"),
    ),
    _edit(
        "frozen_lake_mdp/uniform_rho0",
        "starts uniformly in every state instead of gymnasium's initial distribution",
        (
            "rho0 = np.array(env.initial_state_distrib, dtype=np.float64)",
            "rho0 = np.full(S, 1.0 / S)",
        ),
    ),
]

VALUE_ITERATION = [
    _edit(
        "value_iteration/no_gamma",
        "drops the discount in the backup, Q = R + P V (gives up after 2000 sweeps)",
        (
            "        V_new = (R + gamma * P @ V)",
            "        V_new = (R + P @ V)",
        ),
        ("range(100_000)", "range(2000)"),
    ),
    _edit(
        "value_iteration/argmin",
        "picks the worst action (argmin) for the policy",
        ("Q.argmax(axis=1)", "Q.argmin(axis=1)"),
    ),
    _edit(
        "value_iteration/policy_as_indices",
        "[one-hot-pi] returns the greedy actions as an (S,) index array instead of a one-hot (S, A) policy",
        (
            "    pi = np.zeros((S, A))\n    pi[np.arange(S), Q.argmax(axis=1)] = 1.0\n",
            "    pi = Q.argmax(axis=1)\n",
        ),
    ),
    _edit(
        "value_iteration/fixed_sweeps",
        "[stop-rule] runs a fixed 50 sweeps instead of the stopping rule",
        ("range(100_000)", "range(50)"),
        ("        if delta <= threshold:\n            break\n", ""),
    ),
    _edit(
        "value_iteration/own_state_value",
        "multiplies P[s, a, s'] by V[s] instead of V[s'] (P * V[:, None, None]): every backup "
        "sees the value of the state it starts from, so V = max_a R / (1 - gamma)",
        (
            "V_new = (R + gamma * P @ V).max(axis=1)",
            "V_new = (R + gamma * (P * V[:, None, None]).sum(axis=2)).max(axis=1)",
        ),
    ),
    _edit(
        "value_iteration/greedy_without_gamma",
        "computes the greedy policy from Q = R + P V, without gamma: V is right, but pi is "
        "greedy for another Q (clearest at gamma = 0, where Q = R)",
        ("    Q = R + gamma * P @ V  # (S, A)", "    Q = R + P @ V  # (S, A)"),
    ),
]

POLICY_EVALUATION = [
    _full(
        "policy_evaluation/few_sweeps",
        "[exact] iterates the expectation backup only 100 times",
        '''
def policy_evaluation(P, R, gamma, pi):
    """``V^pi`` (S,) from the linear system ``(I - gamma P_pi) V = r_pi`` (M1-1.3)."""
    V = np.zeros(P.shape[0])
    for _ in range(100):
        V = (pi * (R + gamma * P @ V)).sum(axis=1)
    return V
''',
    ),
    _edit(
        "policy_evaluation/transposed_P_pi",
        "builds P_pi transposed, P_pi[s', s]",
        ('"sa,sat->st"', '"sa,sat->ts"'),
    ),
    _full(
        "policy_evaluation/loose_stop",
        "iterates the expectation backup until the change is below 1e-4, not solving the "
        "system (or iterating to 1e-8): V is off by about 1e-4 gamma / (1 - gamma)",
        '''
def policy_evaluation(P, R, gamma, pi):
    """``V^pi`` (S,) from the linear system ``(I - gamma P_pi) V = r_pi`` (M1-1.3)."""
    P_pi = np.einsum("sa,sat->st", pi, P)
    r_pi = (pi * R).sum(axis=1)
    V = np.zeros(P.shape[0])
    for _ in range(100_000):
        V_new = r_pi + gamma * P_pi @ V
        if np.abs(V_new - V).max() < 1e-4:
            return V_new
        V = V_new
    return V
''',
    ),
    _edit(
        "policy_evaluation/r_pi_ignores_pi",
        "[r-pi] averages the reward over the actions instead of weighting it by pi",
        ("(pi * R).sum(axis=1)", "R.mean(axis=1)"),
    ),
    _edit(
        "policy_evaluation/no_gamma",
        "forgets gamma in the system matrix, I - P_pi",
        ("np.eye(S) - gamma * P_pi", "np.eye(S) - P_pi"),
    ),
]

OCCUPANCY_MEASURE = [
    _edit(
        "occupancy_measure/no_gamma",
        "drops gamma from flow conservation, d = rho0 + P_pi^T d",
        ("gamma * P_pi.T", "P_pi.T"),
    ),
    _edit(
        "occupancy_measure/ignores_rho0",
        "[rho0] starts from the uniform distribution, not rho0",
        ("P_pi.T, rho0)", "P_pi.T, np.full(S, 1.0 / S))"),
    ),
    _edit(
        "occupancy_measure/no_transpose",
        "[transpose] solves with P_pi instead of P_pi^T, so the mass flows backwards",
        ("gamma * P_pi.T", "gamma * P_pi"),
    ),
    _edit(
        "occupancy_measure/normalised",
        "[not-normalised] returns the normalised (1 - gamma) x, which sums to one",
        ("return d[:, None] * pi", "return (1 - gamma) * d[:, None] * pi"),
    ),
    _edit(
        "occupancy_measure/uniform_over_actions",
        "spreads the state occupancy d(s) evenly over the actions, d(s) / A, instead of "
        "multiplying it by pi(a|s)",
        (
            "return d[:, None] * pi  # (S, A)",
            "return np.repeat(d[:, None], pi.shape[1], axis=1) / pi.shape[1]  # (S, A)",
        ),
    ),
]

FEATURE_EXPECTATIONS = [
    _edit(
        "feature_expectations/no_discount",
        "[discount] adds up the features without the weights gamma^t",
        ("discounts = gamma ** np.arange(T)", "discounts = np.ones(T)"),
    ),
    _edit(
        "feature_expectations/sum_over_demos",
        "[mean-over-demos] sums over the N demonstrations instead of averaging",
        ("phi[states, actions]) / N", "phi[states, actions])"),
    ),
    _edit(
        "feature_expectations/discount_over_demos",
        "discounts along the demonstration axis (gamma^n) instead of time",
        ("discounts = gamma ** np.arange(T)", "discounts = gamma ** np.arange(N)"),
        ('"t,ntk->k"', '"n,ntk->k"'),
    ),
    _edit(
        "feature_expectations/ignores_actions",
        "uses the features of action 0 in every state",
        ("phi[states, actions]", "phi[states, 0]"),
    ),
    _edit(
        "feature_expectations/discount_from_one",
        "[discount] weights step t by gamma^(t+1): the first step gets gamma instead of 1",
        ("discounts = gamma ** np.arange(T)", "discounts = gamma ** np.arange(1, T + 1)"),
    ),
]

MAX_MARGIN = [
    _edit(
        "max_margin_irl/no_norm_constraint",
        "[unit-ball] drops ||theta|| <= 1, so the program is unbounded whenever the expert is separable",
        ("[G @ theta >= t, cp.norm(theta, 2) <= 1]", "[G @ theta >= t]"),
    ),
    _edit(
        "max_margin_irl/sign_flipped",
        "[sign] writes the constraints as theta . (mu_i - mu_E) >= t",
        ("G = mu_E - np.array(mus)", "G = np.array(mus) - mu_E"),
    ),
    _edit(
        "max_margin_irl/single_cut",
        "returns after the first master problem, with its optimistic margin t",
        (
            "        _, pi = value_iteration(",
            "        return theta_k, float(t.value)\n        _, pi = value_iteration(",
        ),
    ),
    _edit(
        "max_margin_irl/best_by_t",
        "goes on adding cuts, but keeps the first iterate as the best: it stores the master "
        "problem's t as best_margin instead of the true margin theta_k . (mu_E - mu_new), and "
        "no later true margin beats the first t",
        (
            "best_theta, best_margin = theta_k, margin\n",
            "best_theta, best_margin = theta_k, float(t.value)\n",
        ),
    ),
    _edit(
        "max_margin_irl/l1_ball",
        "constrains ||theta||_1 <= 1 (the L1 ball) instead of ||theta||_2 <= 1",
        ("cp.norm(theta, 2) <= 1", "cp.norm(theta, 1) <= 1"),
    ),
    _edit(
        "max_margin_irl/normalised_occupancy",
        "compares mu_E with the feature expectations of the normalised (1 - gamma) x",
        (
            'return np.einsum("sa,sak->k", x, phi)',
            'return (1 - gamma) * np.einsum("sa,sak->k", x, phi)',
        ),
    ),
    _edit(
        "max_margin_irl/returns_last_iterate",
        "returns the last iterate theta_k and its margin, not the best one found (the same at "
        "convergence, worse when max_iter stops the loop)",
        ("return best_theta, best_margin", "return theta_k, margin"),
    ),
]

SOFT_VALUE_ITERATION = [
    _edit(
        "soft_value_iteration/hard_max_in_loop",
        "iterates the hard backup V = max_a Q to value iteration's fixed point, then takes one "
        "soft maximum of that Q: Q solves Q = R + gamma P max_a Q",
        (
            "V_new = tau * logsumexp((R + gamma * P @ V) / tau, axis=1)",
            "V_new = (R + gamma * P @ V).max(axis=1)",
        ),
    ),
    _edit(
        "soft_value_iteration/policy_without_tau",
        "[temperature] pi = exp(Q - V) without the / tau: right at temperature 1, rows that do "
        "not sum to one at any other temperature",
        ("np.exp((Q - V[:, None]) / tau)", "np.exp(Q - V[:, None])"),
        ("np.exp((Q[t] - V[t][:, None]) / tau)", "np.exp(Q[t] - V[t][:, None])"),
    ),
    _edit(
        "soft_value_iteration/hard_max",
        "backs up the hard maximum V = max_a Q (value iteration) but acts with the softmax",
        (
            "V_new = tau * logsumexp((R + gamma * P @ V) / tau, axis=1)",
            "V_new = (R + gamma * P @ V).max(axis=1)",
        ),
        (
            "        V = tau * logsumexp(Q / tau, axis=1)\n        return V, Q, np.exp((Q - V[:, None]) / tau)",
            "        pi = np.exp((Q - tau * logsumexp(Q / tau, axis=1)[:, None]) / tau)\n"
            "        return Q.max(axis=1), Q, pi",
        ),
        (
            "        V[t] = tau * logsumexp(Q[t] / tau, axis=1)  # (S,)\n"
            "        pi[t] = np.exp((Q[t] - V[t][:, None]) / tau)  # (S, A)\n",
            "        pi[t] = np.exp((Q[t] - tau * logsumexp(Q[t] / tau, axis=1)[:, None]) / tau)\n"
            "        V[t] = Q[t].max(axis=1)\n",
        ),
    ),
    _edit(
        "soft_value_iteration/ignores_temperature",
        "[temperature] computes everything at temperature 1",
        ("tau = temperature", "tau = 1.0"),
    ),
    _edit(
        "soft_value_iteration/no_tau_factor",
        "[temperature] V = log sum_a exp(Q / tau) without the factor tau in front: right at "
        "temperature 1 only",
        (
            "V_new = tau * logsumexp((R + gamma * P @ V) / tau, axis=1)",
            "V_new = logsumexp((R + gamma * P @ V) / tau, axis=1)",
        ),
        ("V = tau * logsumexp(Q / tau, axis=1)", "V = logsumexp(Q / tau, axis=1)"),
        ("V[t] = tau * logsumexp(Q[t] / tau, axis=1)", "V[t] = logsumexp(Q[t] / tau, axis=1)"),
    ),
    _edit(
        "soft_value_iteration/no_gamma",
        "drops the discount in the backups (gives up after 3000 sweeps)",
        (
            "            V_new = tau * logsumexp((R + gamma * P @ V)",
            "            V_new = tau * logsumexp((R + P @ V)",
        ),
        ("range(100_000)", "range(3000)"),
        ("        Q = R + gamma * P @ V  # (S, A)", "        Q = R + P @ V  # (S, A)"),
        ("Q[t] = R + gamma * P @ V[t + 1]", "Q[t] = R + P @ V[t + 1]"),
    ),
    _edit(
        "soft_value_iteration/unnormalised_policy",
        "[pi-rows] uses exp((Q - max_a Q) / tau) as the policy, without normalising it",
        ("np.exp((Q - V[:, None]) / tau)", "np.exp((Q - Q.max(axis=1, keepdims=True)) / tau)"),
        (
            "np.exp((Q[t] - V[t][:, None]) / tau)",
            "np.exp((Q[t] - Q[t].max(axis=1, keepdims=True)) / tau)",
        ),
    ),
    _edit(
        "soft_value_iteration/naive_logsumexp",
        "[stable-lse] computes log(sum(exp(Q / tau))) without subtracting the maximum (overflows)",
        (
            "tau * logsumexp((R + gamma * P @ V) / tau, axis=1)",
            "tau * np.log(np.exp((R + gamma * P @ V) / tau).sum(axis=1))",
        ),
        ("tau * logsumexp(Q / tau, axis=1)", "tau * np.log(np.exp(Q / tau).sum(axis=1))"),
        ("tau * logsumexp(Q[t] / tau, axis=1)", "tau * np.log(np.exp(Q[t] / tau).sum(axis=1))"),
    ),
    _edit(
        "soft_value_iteration/policy_at_temperature_one",
        "[temperature] V and Q use the temperature, but pi = softmax(Q) leaves out the / tau: "
        "the policy is the Boltzmann policy at temperature 1",
        ("np.exp((Q - V[:, None]) / tau)", "np.exp(Q - logsumexp(Q, axis=1)[:, None])"),
        ("np.exp((Q[t] - V[t][:, None]) / tau)", "np.exp(Q[t] - logsumexp(Q[t], axis=1)[:, None])"),
    ),
]

STATE_ACTION_VISITATION = [
    _edit(
        "state_action_visitation/no_gamma",
        "[discount-d] propagates the mass without the discount",
        ("d = gamma * np.einsum", "d = np.einsum"),
    ),
    _edit(
        "state_action_visitation/first_policy_throughout",
        "[pi-t] uses pi[0] at every time step",
        ("(pi[t] if pi.ndim == 3 else pi)", "(pi[0] if pi.ndim == 3 else pi)"),
    ),
    _edit(
        "state_action_visitation/backward_propagation",
        "propagates with P_pi d instead of P_pi^T d (mass flows backwards)",
        (
            'd = gamma * np.einsum("sa,sat->t", x_t, P)',
            'd = gamma * np.einsum("sa,sa->s", pi[t] if pi.ndim == 3 else pi, P @ d)',
        ),
    ),
    _edit(
        "state_action_visitation/one_step_too_many",
        "[exactly-T] sums T + 1 terms, t = 0, ..., T, for a finite horizon",
        ("n_steps = horizon\n", "n_steps = horizon + 1\n"),
        ("(pi[t] if pi.ndim == 3 else pi)", "(pi[min(t, len(pi) - 1)] if pi.ndim == 3 else pi)"),
    ),
    _edit(
        "state_action_visitation/mass_stays",
        "sums the propagated mass over the next state s' and keeps s (einsum '->s'): "
        "d_{t+1} = gamma d_t, so the mass never leaves the start states",
        ('"sa,sat->t"', '"sa,sat->s"'),
    ),
]

MAXENT_IRL = [
    _edit(
        "maxent_irl/sign_flipped",
        "[ascent] descends instead of ascending: theta -= lr * (mu_E - mu)",
        ("theta = theta + lr * (mu_E - mu)", "theta = theta - lr * (mu_E - mu)"),
    ),
    _edit(
        "maxent_irl/lr_ignored",
        "forgets the step size: theta += mu_E - mu",
        ("theta = theta + lr * (mu_E - mu)", "theta = theta + (mu_E - mu)"),
    ),
    _edit(
        "maxent_irl/visitation_without_gamma",
        "[pass-gamma] runs the forward pass with gamma = 1, not gamma (a convention mismatch "
        "with mu_E)",
        (
            "state_action_visitation(P, pi, rho0, gamma=gamma, horizon=horizon)",
            "state_action_visitation(P, pi, rho0, 1.0, horizon=horizon)",
        ),
    ),
    _edit(
        "maxent_irl/reward_not_updated",
        "[recompute-R] computes R = phi @ theta once, before the loop",
        (
            "    for _ in range(n_iter):\n        R = phi @ theta  # (S, A)\n",
            "    R = phi @ theta  # (S, A)\n    for _ in range(n_iter):\n",
        ),
    ),
    _edit(
        "maxent_irl/stationary_policy",
        "does not pass the horizon to soft value iteration (a stationary, discounted policy)",
        ("soft_value_iteration(P, R, gamma, horizon=horizon)", "soft_value_iteration(P, R, gamma)"),
    ),
    _edit(
        "maxent_irl/normalised_visitation",
        "normalises the visitation D to sum to one before computing mu: the expert's mu_E sums "
        "over the horizon, the model's mu is then a per-step average",
        (
            '        mu = np.einsum("sa,sak->k", D, phi)  # (K,)',
            '        D = D / D.sum()\n        mu = np.einsum("sa,sak->k", D, phi)  # (K,)',
        ),
    ),
]

QUESTIONS = [
    _full(
        "q_shaping/same_values", "answers b): potential shaping keeps V*", 'answer_shaping = "b"'
    ),
    _full(
        "q_occupancy/terminal_states",
        "answers d): terminal states reduce the mass",
        'answer_occupancy = "d"',
    ),
]

#: Mutants exempt from the QA's diagnosed-as-itself check (autograder.qa.fingerprints.undiagnosed).
UNDIAGNOSED = {
    "policy_evaluation/no_gamma": (
        "I - P_pi is singular for a stochastic P_pi: the solve returns rounding noise of order "
        "1e15, which changes with the BLAS and its thread count, so no fingerprint can match it; "
        "the message says how far V is off"
    ),
    "occupancy_measure/no_gamma": (
        "I - P_pi^T is singular for a stochastic P_pi: the solve returns rounding noise of order "
        "1e15, which changes with the BLAS and its thread count; the message says how far d is off"
    ),
}

MUTANTS = [
    *FROZEN_LAKE,
    *VALUE_ITERATION,
    *POLICY_EVALUATION,
    *OCCUPANCY_MEASURE,
    *FEATURE_EXPECTATIONS,
    *MAX_MARGIN,
    *SOFT_VALUE_ITERATION,
    *STATE_ACTION_VISITATION,
    *MAXENT_IRL,
    *QUESTIONS,
]

SAMPLES = {
    "ref_alice": [],
    "blank_bob": None,
    # stops value iteration early and overflows at low temperature
    "carol": ["value_iteration/fixed_sweeps", "soft_value_iteration/naive_logsumexp"],
    # the wall duplicate, the transpose in the flow equations, and the step size
    "dave": [
        "frozen_lake_mdp/assign_duplicates",
        "occupancy_measure/no_transpose",
        "maxent_irl/lr_ignored",
    ],
    # sums instead of averaging, stops after one cut, and picks the wrong shaping statement
    "erin": [
        "feature_expectations/sum_over_demos",
        "max_margin_irl/single_cut",
        "q_shaping/same_values",
    ],
}


# --------------------------------------------------------------------------- #
# correct alternatives                                                        #
# --------------------------------------------------------------------------- #
# ``VARIANTS`` are the opposite of mutants: solutions written differently from
# the reference (other loops, solvers, formulations, tie-breaks) that are
# correct per the exercise text and must get FULL marks on every exercise.
# They use the same ``Mutant`` shape; their ``loses`` field is not used.
# ``tests/test_m1_assignment.py`` grades each one with the fast path.

VARIANTS_FROZEN_LAKE = [
    _full(
        "frozen_lake_mdp/variant_add_at",
        "collects the table into index arrays and accumulates with np.add.at",
        '''
def frozen_lake_mdp(map_name="4x4", is_slippery=True):
    """Gymnasium's FrozenLake as ``(P, R, rho0)``: shapes ``(S, A, S)``, ``(S, A)``, ``(S,)``."""
    env = gym.make("FrozenLake-v1", map_name=map_name, is_slippery=is_slippery).unwrapped
    S, A = env.observation_space.n, env.action_space.n
    rows = [
        (s, a, p, s2, r) for s in range(S) for a in range(A) for p, s2, r, _ in env.P[s][a]
    ]
    s_idx, a_idx, probs, nxt, rewards = (np.array(column) for column in zip(*rows))
    s_idx, a_idx, nxt = s_idx.astype(int), a_idx.astype(int), nxt.astype(int)
    P = np.zeros((S, A, S))
    np.add.at(P, (s_idx, a_idx, nxt), probs)  # unbuffered: repeated indices add up
    R = np.zeros((S, A))
    np.add.at(R, (s_idx, a_idx), probs * rewards)
    desc = env.desc.flatten()
    terminal = (desc == b"H") | (desc == b"G")
    P[terminal] = 0.0
    for s in np.where(terminal)[0]:
        P[s, :, s] = 1.0
    R[terminal] = 0.0
    rho0 = env.initial_state_distrib.astype(np.float64)
    return P, R, rho0
''',
    ),
    _full(
        "frozen_lake_mdp/variant_dict_loop",
        "walks the dict of dicts with .items(), skips terminal rows, rho0 from the 'S' tile",
        '''
def frozen_lake_mdp(map_name="4x4", is_slippery=True):
    """Gymnasium's FrozenLake as ``(P, R, rho0)``: shapes ``(S, A, S)``, ``(S, A)``, ``(S,)``."""
    env = gym.make("FrozenLake-v1", map_name=map_name, is_slippery=is_slippery)
    table, desc = env.unwrapped.P, env.unwrapped.desc
    n_states, n_actions = len(table), len(table[0])
    ncol = desc.shape[1]
    P = np.zeros((n_states, n_actions, n_states))
    R = np.zeros((n_states, n_actions))
    for s, moves in table.items():
        row, col = divmod(s, ncol)
        if desc[row, col] in (b"H", b"G"):  # terminal: absorbing, zero reward
            P[s, :, s] = 1.0
            continue
        for a, outcomes in moves.items():
            for prob, s_next, reward, _done in outcomes:
                P[s, a, s_next] = P[s, a, s_next] + prob
                R[s, a] = R[s, a] + prob * reward
    start = (desc == b"S").ravel().astype(np.float64)
    rho0 = start / start.sum()
    return P, R, rho0
''',
    ),
]

VARIANTS_VALUE_ITERATION = [
    _full(
        "value_iteration/variant_gauss_seidel",
        "in-place (Gauss-Seidel) sweeps state by state; ties broken towards the highest action",
        '''
def value_iteration(P, R, gamma, tol=1e-8):
    """Optimal values ``V`` (S,) and a greedy one-hot ``pi`` (S, A) by value iteration (M1-1.2)."""
    S, A, _ = P.shape
    V = np.zeros(S)
    while True:
        delta = 0.0
        for s in range(S):
            v_new = np.max(R[s] + gamma * P[s] @ V)
            delta = max(delta, abs(v_new - V[s]))
            V[s] = v_new  # used at once by the later states of this sweep
        if gamma == 0 or delta <= tol * (1 - gamma) / gamma:
            break
    Q = R + gamma * P @ V
    pi = np.zeros((S, A))
    for s in range(S):
        best = A - 1 - int(np.argmax(Q[s, ::-1]))  # ties: the highest index
        pi[s, best] = 1.0
    return V, pi
''',
    ),
    _full(
        "value_iteration/variant_while_residual",
        "a while loop on the Bellman residual with einsum, np.eye one-hot, highest-index ties",
        '''
def value_iteration(P, R, gamma, tol=1e-8):
    """Optimal values ``V`` (S,) and a greedy one-hot ``pi`` (S, A) by value iteration (M1-1.2)."""
    n_actions = R.shape[1]
    threshold = tol * (1 - gamma) / gamma if gamma > 0 else np.inf
    V = np.zeros(P.shape[0])
    Q = R + gamma * np.einsum("sat,t->sa", P, V)
    while True:
        V_new = Q.max(axis=1)
        residual = np.max(np.abs(V_new - V))
        V = V_new
        Q = R + gamma * np.einsum("sat,t->sa", P, V)  # Q of the final V when the loop ends
        if residual <= threshold:
            break
    actions = n_actions - 1 - np.argmax(Q[:, ::-1], axis=1)
    return V, np.eye(n_actions)[actions]
''',
    ),
]

VARIANTS_POLICY_EVALUATION = [
    _full(
        "policy_evaluation/variant_inverse",
        "P_pi and r_pi by broadcasting, V = inv(I - gamma P_pi) r_pi",
        '''
def policy_evaluation(P, R, gamma, pi):
    """``V^pi`` (S,) from the linear system ``(I - gamma P_pi) V = r_pi`` (M1-1.3)."""
    S = len(pi)
    P_pi = np.sum(pi[:, :, None] * P, axis=1)  # (S, S)
    r_pi = np.sum(pi * R, axis=1)
    return np.linalg.inv(np.identity(S) - gamma * P_pi) @ r_pi
''',
    ),
    _full(
        "policy_evaluation/variant_iterate_1e-12",
        "iterates the expectation backup until the change is below 1e-12",
        '''
def policy_evaluation(P, R, gamma, pi):
    """``V^pi`` (S,) from the linear system ``(I - gamma P_pi) V = r_pi`` (M1-1.3)."""
    P_pi = np.einsum("sa,sat->st", pi, P)
    r_pi = (pi * R).sum(axis=1)
    V = np.zeros(len(r_pi))
    while True:
        V_new = r_pi + gamma * P_pi @ V
        if np.max(np.abs(V_new - V)) < 1e-12:
            return V_new
        V = V_new
''',
    ),
    _full(
        "policy_evaluation/variant_loops_lstsq",
        "builds P_pi and r_pi with loops and solves with np.linalg.lstsq",
        '''
def policy_evaluation(P, R, gamma, pi):
    """``V^pi`` (S,) from the linear system ``(I - gamma P_pi) V = r_pi`` (M1-1.3)."""
    S, A, _ = P.shape
    P_pi, r_pi = np.zeros((S, S)), np.zeros(S)
    for s in range(S):
        for a in range(A):
            P_pi[s] += pi[s, a] * P[s, a]
            r_pi[s] += pi[s, a] * R[s, a]
    V, *_ = np.linalg.lstsq(np.eye(S) - gamma * P_pi, r_pi, rcond=None)
    return V
''',
    ),
]

VARIANTS_OCCUPANCY_MEASURE = [
    _full(
        "occupancy_measure/variant_forward_iteration",
        "sums gamma^t Pr(s_t, a_t) forward in time until the mass left is below 1e-12",
        '''
def occupancy_measure(P, pi, rho0, gamma):
    """Discounted occupancy ``x`` (S, A), ``x[s, a] = sum_t gamma^t Pr(s_t=s, a_t=a)`` (M1-1.5)."""
    d_t = np.array(rho0, dtype=np.float64)  # gamma^t Pr(s_t = s)
    x = np.zeros(pi.shape)
    t = 0
    while True:
        x_t = d_t[:, None] * pi
        x += x_t
        t += 1
        if gamma == 0 or gamma**t / (1 - gamma) < 1e-12:  # mass still to come
            return x
        d_t = gamma * np.einsum("sa,sat->t", x_t, P)
''',
    ),
    _full(
        "occupancy_measure/variant_state_action_system",
        "solves the (S*A)-dimensional flow equations x = pi * (rho0 + gamma P^T x) directly",
        '''
def occupancy_measure(P, pi, rho0, gamma):
    """Discounted occupancy ``x`` (S, A), ``x[s, a] = sum_t gamma^t Pr(s_t=s, a_t=a)`` (M1-1.5)."""
    S, A = pi.shape
    M = P.reshape(S * A, S)  # row s*A + a
    B = np.repeat(np.eye(S), A, axis=0) * pi.reshape(-1, 1)  # (S*A, S): pi[s, a] [s == s']
    x = np.linalg.solve(np.eye(S * A) - gamma * B @ M.T, B @ rho0)
    return x.reshape(S, A)
''',
    ),
    _full(
        "occupancy_measure/variant_transposed_solve",
        "builds A = I - gamma P_pi and solves A^T d = rho0",
        '''
def occupancy_measure(P, pi, rho0, gamma):
    """Discounted occupancy ``x`` (S, A), ``x[s, a] = sum_t gamma^t Pr(s_t=s, a_t=a)`` (M1-1.5)."""
    n = P.shape[0]
    P_pi = (pi[:, :, None] * P).sum(axis=1)
    system = np.eye(n) - gamma * P_pi
    d = np.linalg.solve(system.T, rho0)
    return pi * d.reshape(-1, 1)
''',
    ),
]

VARIANTS_FEATURE_EXPECTATIONS = [
    _full(
        "feature_expectations/variant_loops",
        "explicit loops over demonstrations and time",
        '''
def feature_expectations(states, actions, phi, gamma):
    """Empirical discounted feature expectations ``mu_E`` (K,) of ``N`` demonstrations (M1-3.2)."""
    N, T = np.shape(states)
    mu = np.zeros(phi.shape[2])
    for n in range(N):
        for t in range(T):
            mu += gamma**t * phi[states[n][t], actions[n][t]]
    return mu / N
''',
    ),
    _full(
        "feature_expectations/variant_broadcast_mean",
        "weights by broadcasting, sums over time, then the mean over demonstrations",
        '''
def feature_expectations(states, actions, phi, gamma):
    """Empirical discounted feature expectations ``mu_E`` (K,) of ``N`` demonstrations (M1-3.2)."""
    states, actions = np.asarray(states), np.asarray(actions)
    weights = np.power(float(gamma), np.arange(states.shape[1]))  # (T,), 0.0 ** 0 == 1
    features = phi[states, actions]  # (N, T, K)
    return (features * weights[None, :, None]).sum(axis=1).mean(axis=0)
''',
    ),
    _full(
        "feature_expectations/variant_running_discount",
        "a running discount factor multiplied by gamma after each step",
        '''
def feature_expectations(states, actions, phi, gamma):
    """Empirical discounted feature expectations ``mu_E`` (K,) of ``N`` demonstrations (M1-3.2)."""
    total = np.zeros(phi.shape[-1])
    for traj_s, traj_a in zip(states, actions):
        discount = 1.0
        for s, a in zip(traj_s, traj_a):
            total = total + discount * phi[s, a]
            discount *= gamma
    return total / len(states)
''',
    ),
]

VARIANTS_MAX_MARGIN = [
    _full(
        "max_margin_irl/variant_constraint_list",
        "one constraint per cut in a list, sum_squares(theta) <= 1, Clarabel named explicitly",
        '''
def max_margin_irl(P, phi, rho0, mu_E, gamma, eps=1e-6, max_iter=50):
    """Max-Margin IRL (M1-3.3) by cutting planes (M1-3.4); returns ``(theta, margin)``."""
    S, A, K = phi.shape

    def features_of(pi):
        x = occupancy_measure(P, pi, rho0, gamma)
        return (x[:, :, None] * phi).sum(axis=(0, 1))

    mus = [features_of(np.ones((S, A)) / A)]
    best_theta, best_margin = np.zeros(K), -np.inf
    for _ in range(max_iter):
        w, t = cp.Variable(K), cp.Variable()
        constraints = [w @ (mu_E - m) >= t for m in mus] + [cp.sum_squares(w) <= 1]
        cp.Problem(cp.Maximize(t), constraints).solve(solver=cp.CLARABEL)
        w_k = w.value / max(1.0, np.linalg.norm(w.value))
        _, pi = value_iteration(P, phi @ w_k, gamma)
        mu_new = features_of(pi)
        true_margin = float(w_k @ (mu_E - mu_new))
        if true_margin > best_margin:
            best_theta, best_margin = w_k, true_margin
        if true_margin >= t.value - eps:
            break
        mus.append(mu_new)
    return best_theta, best_margin
''',
    ),
    _full(
        "max_margin_irl/variant_projection_dual",
        "solves the dual of each master problem: the distance from mu_E to the hull of the cuts",
        '''
def max_margin_irl(P, phi, rho0, mu_E, gamma, eps=1e-6, max_iter=50):
    """Max-Margin IRL (M1-3.3) by cutting planes (M1-3.4); returns ``(theta, margin)``."""
    S, A, K = phi.shape

    def features_of(pi):
        x = occupancy_measure(P, pi, rho0, gamma)
        return np.einsum("sa,sak->k", x, phi)

    mus = [features_of(np.full((S, A), 1.0 / A))]
    best = (np.zeros(K), -np.inf)
    for _ in range(max_iter):
        # By duality the master's optimal t is the distance from mu_E to the convex hull
        # of the cuts, and theta points from the closest point of the hull to mu_E.
        M = np.array(mus)  # (n, K)
        lam = cp.Variable(len(mus), nonneg=True)
        cp.Problem(cp.Minimize(cp.norm(mu_E - M.T @ lam, 2)), [cp.sum(lam) == 1]).solve()
        gap = mu_E - M.T @ lam.value
        t = float(np.linalg.norm(gap))
        if t > eps:
            theta = gap / t
        else:  # mu_E is (numerically) in the hull: margin 0, theta = 0 attains it
            theta, t = np.zeros(K), 0.0
        _, pi = value_iteration(P, phi @ theta, gamma)
        mu_new = features_of(pi)
        margin = float(theta @ (mu_E - mu_new))
        if margin > best[1]:
            best = (theta, margin)
        if margin >= t - eps:
            break
        mus.append(mu_new)
    return best
''',
    ),
]

VARIANTS_MAX_MARGIN.append(
    _full(
        "max_margin_irl/variant_svm_qp",
        "the QP form min ||w||^2 s.t. w . (mu_E - mu_i) >= 1 (theta = w / ||w||, t = 1 / ||w||); "
        "an infeasible QP means margin 0",
        '''
def max_margin_irl(P, phi, rho0, mu_E, gamma, eps=1e-6, max_iter=50):
    """Max-Margin IRL (M1-3.3) by cutting planes (M1-3.4); returns ``(theta, margin)``."""
    S, A, K = phi.shape

    def features_of(pi):
        x = occupancy_measure(P, pi, rho0, gamma)
        return np.einsum("sa,sak->k", x, phi)

    mus = [features_of(np.full((S, A), 1.0 / A))]
    best_theta, best_margin = np.zeros(K), -np.inf
    for _ in range(max_iter):
        w = cp.Variable(K)
        problem = cp.Problem(cp.Minimize(cp.sum_squares(w)), [(mu_E - np.array(mus)) @ w >= 1])
        problem.solve()
        if problem.status == cp.OPTIMAL:
            t = 1.0 / np.linalg.norm(w.value)
            theta = w.value * t
        else:  # infeasible: no theta separates mu_E from the cuts, the margin is 0
            theta, t = np.zeros(K), 0.0
        _, pi = value_iteration(P, phi @ theta, gamma)
        mu_new = features_of(pi)
        margin = float(theta @ (mu_E - mu_new))
        if margin > best_margin:
            best_theta, best_margin = theta, margin
        if margin >= t - eps:
            break
        mus.append(mu_new)
    return best_theta, best_margin
''',
    )
)

VARIANTS_SOFT_VALUE_ITERATION = [
    _full(
        "soft_value_iteration/variant_manual_stable_lse",
        "a hand-written stable log-sum-exp (subtracting the max), mdp.bellman_backup, while loop",
        '''
def soft_value_iteration(P, R, gamma, temperature=1.0, horizon=None):
    """Soft value iteration (M1-4.3) and the Boltzmann policy (M1-4.4); returns ``(V, Q, pi)``."""
    tau = temperature

    def soft_max(Q):
        m = Q.max(axis=-1, keepdims=True)
        return (m + tau * np.log(np.sum(np.exp((Q - m) / tau), axis=-1, keepdims=True)))[..., 0]

    def boltzmann(Q):
        z = np.exp((Q - Q.max(axis=-1, keepdims=True)) / tau)
        return z / z.sum(axis=-1, keepdims=True)

    S, A, _ = P.shape
    if horizon is None:
        V = np.zeros(S)
        while True:
            V_new = soft_max(mdp.bellman_backup(P, R, gamma, V))
            done = gamma == 0 or np.abs(V_new - V).max() <= 1e-8 * (1 - gamma) / gamma
            V = V_new
            if done:
                break
        Q = mdp.bellman_backup(P, R, gamma, V)
        V = soft_max(Q)
        return V, Q, boltzmann(Q)
    V = np.zeros((horizon + 1, S))
    Q = np.zeros((horizon, S, A))
    for t in range(horizon - 1, -1, -1):
        Q[t] = mdp.bellman_backup(P, R, gamma, V[t + 1])
        V[t] = soft_max(Q[t])
    return V, Q, boltzmann(Q)
''',
    ),
    _full(
        "soft_value_iteration/variant_scaled_units",
        "folds the temperature into the reward: runs at temperature 1 on R / tau, rescales by tau",
        '''
def soft_value_iteration(P, R, gamma, temperature=1.0, horizon=None):
    """Soft value iteration (M1-4.3) and the Boltzmann policy (M1-4.4); returns ``(V, Q, pi)``."""
    tau = temperature
    r = R / tau  # v = V / tau and q = Q / tau solve the soft backup at temperature 1
    S = P.shape[0]
    if horizon is None:
        v = np.zeros(S)
        for _ in range(1_000_000):
            q = r + gamma * np.einsum("sat,t->sa", P, v)
            v_new = logsumexp(q, axis=1)
            change = tau * np.max(np.abs(v_new - v))  # the change of V = tau v
            v = v_new
            if gamma == 0 or change <= 1e-8 * (1 - gamma) / gamma:
                break
        q = r + gamma * np.einsum("sat,t->sa", P, v)
        v = logsumexp(q, axis=1)
        return tau * v, tau * q, np.exp(q - v[:, None])
    v = np.zeros((horizon + 1, S))
    Q, pi = [], []
    for t in reversed(range(horizon)):
        Q_t = R + gamma * np.einsum("sat,t->sa", P, tau * v[t + 1])
        v[t] = logsumexp(Q_t / tau, axis=1)
        Q.insert(0, Q_t)
        pi.insert(0, np.exp(Q_t / tau - v[t][:, None]))
    return tau * v, np.array(Q), np.array(pi)
''',
    ),
]

VARIANTS_STATE_ACTION_VISITATION = [
    _full(
        "state_action_visitation/variant_explicit_loops",
        "explicit loops over t, s, a and s'; a while loop on the mass left",
        '''
def state_action_visitation(P, pi, rho0, gamma, horizon=None):
    """Forward pass (M1-4.5): ``D[s, a] = sum_t gamma^t Pr(s_t=s, a_t=a)``, shape ``(S, A)``."""
    S, A, _ = P.shape
    D = np.zeros((S, A))
    d = [float(p) for p in rho0]
    t = 0
    while True:
        pi_t = pi[t] if pi.ndim == 3 else pi
        d_next = [0.0] * S
        for s in range(S):
            for a in range(A):
                x = d[s] * pi_t[s, a]
                D[s, a] += x
                for s2 in range(S):
                    d_next[s2] += gamma * x * P[s, a, s2]
        d = d_next
        t += 1
        if horizon is not None:
            if t >= horizon:
                break
        elif gamma == 0 or gamma**t / (1 - gamma) < 1e-10:
            break
    return D
''',
    ),
    _full(
        "state_action_visitation/variant_push_forward_and_solve",
        "mdp.push_forward for a finite horizon, the exact linear solve for horizon=None",
        '''
def state_action_visitation(P, pi, rho0, gamma, horizon=None):
    """Forward pass (M1-4.5): ``D[s, a] = sum_t gamma^t Pr(s_t=s, a_t=a)``, shape ``(S, A)``."""
    S, A, _ = P.shape
    if horizon is None:  # the infinite sum in closed form: (I - gamma P_pi^T) d = rho0
        P_pi = np.einsum("sa,sat->st", pi, P)
        d = np.linalg.solve(np.eye(S) - gamma * P_pi.T, rho0)
        return d[:, None] * pi
    policies = pi if pi.ndim == 3 else np.broadcast_to(pi, (horizon, S, A))
    D = np.zeros((S, A))
    d = np.asarray(rho0, dtype=np.float64)
    for pi_t in policies[:horizon]:
        x_t = d[:, None] * pi_t
        D = D + x_t
        d = gamma * mdp.push_forward(P, x_t)
    return D
''',
    ),
]

VARIANTS_MAXENT_IRL = [
    _full(
        "maxent_irl/variant_while_tensordot",
        "a while loop with a step counter, positional stage arguments, tensordot for R and mu",
        '''
def maxent_irl(P, phi, rho0, mu_E, gamma, horizon=None, lr=0.1, n_iter=200):
    """MaxEnt IRL (M1-4.2): ``n_iter`` steps ``theta += lr * (mu_E - mu(pi_theta))``; returns theta."""
    theta = np.zeros(phi.shape[-1])
    step = 0
    while step < n_iter:
        R = np.tensordot(phi, theta, axes=1)  # (S, A)
        V, Q, pi = soft_value_iteration(P, R, gamma, 1.0, horizon)
        D = state_action_visitation(P, pi, rho0, gamma, horizon)
        mu = np.tensordot(D, phi, axes=([0, 1], [0, 1]))  # (K,)
        theta += lr * (mu_E - mu)
        step += 1
    return theta
''',
    ),
    _full(
        "maxent_irl/variant_flattened_features",
        "flattens phi to (S*A, K) once; keeps the gradient history",
        '''
def maxent_irl(P, phi, rho0, mu_E, gamma, horizon=None, lr=0.1, n_iter=200):
    """MaxEnt IRL (M1-4.2): ``n_iter`` steps ``theta += lr * (mu_E - mu(pi_theta))``; returns theta."""
    S, A, K = phi.shape
    features = phi.reshape(S * A, K)
    theta = np.zeros(K)
    gradients = []
    for _ in range(n_iter):
        R = (features @ theta).reshape(S, A)
        pi = soft_value_iteration(P, R, gamma, temperature=1.0, horizon=horizon)[2]
        D = state_action_visitation(P, pi, rho0, gamma=gamma, horizon=horizon)
        gradients.append(mu_E - features.T @ D.reshape(-1))
        theta = theta + lr * gradients[-1]
    return theta
''',
    ),
]

VARIANTS_QUESTIONS = [
    _full("q_shaping/variant_upper_case", 'answers "C" (upper case)', 'answer_shaping = "C"'),
    _full("q_occupancy/variant_parenthesised", 'answers " (a) "', 'answer_occupancy = " (a) "'),
]

VARIANTS = [
    *VARIANTS_FROZEN_LAKE,
    *VARIANTS_VALUE_ITERATION,
    *VARIANTS_POLICY_EVALUATION,
    *VARIANTS_OCCUPANCY_MEASURE,
    *VARIANTS_FEATURE_EXPECTATIONS,
    *VARIANTS_MAX_MARGIN,
    *VARIANTS_SOFT_VALUE_ITERATION,
    *VARIANTS_STATE_ACTION_VISITATION,
    *VARIANTS_MAXENT_IRL,
    *VARIANTS_QUESTIONS,
]
