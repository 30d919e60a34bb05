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

from autograder import notebooks as nbs
from autograder.mutants import Mutant, solution_code

_MASTER = {
    nbs.grade_id(cell): solution_code(cell.source)
    for cell in nbs.read_source(Path(__file__).with_name("m1_mdp_irl.py")).cells
    if nbs.nbgrader_meta(cell).get("solution")
}


def _cell(exercise: str) -> str:
    return f"{exercise}__answer" if exercise.startswith("q_") else f"{exercise}__solution"


def _edit(name: str, description: str, *edits: tuple[str, str]) -> Mutant:
    """The reference solution of ``name``'s exercise with each ``(old, new)`` text replaced once."""
    cell = _cell(name.split("/", 1)[0])
    code = _MASTER[cell]
    for old, new in edits:
        if code.count(old) != 1:
            raise ValueError(f"mutant {name}: {old!r} occurs {code.count(old)} times in {cell}")
        code = code.replace(old, new)
    return Mutant(name=name, cell=cell, description=description, code=code)


def _full(name: str, description: str, code: str) -> Mutant:
    """A mutant written out in full."""
    return Mutant(
        name=name,
        cell=_cell(name.split("/", 1)[0]),
        description=description,
        code=code.strip() + "\n",
    )


FROZEN_LAKE = [
    _edit(
        "frozen_lake_mdp/assign_duplicates",
        "assigns P[s, a, s'] = prob, so a next state listed twice at a wall keeps only 1/3",
        ("P[s, a, s_next] += prob", "P[s, a, s_next] = prob"),
    ),
    _edit(
        "frozen_lake_mdp/terminal_restarts",
        "treats the end of an episode as a restart: holes and the goal jump back to the start",
        (
            "        P[s, :, s] = 1.0  # absorbing ...\n",
            "        P[s, :, :] = env.initial_state_distrib  # the episode restarts\n",
        ),
    ),
    _edit(
        "frozen_lake_mdp/reward_on_next_state",
        "stores the reward at the next state's index, R[s_next, a], not at the state moved from",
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
        "returns the greedy actions as an (S,) index array instead of a one-hot (S, A) policy",
        (
            "    pi = np.zeros((S, A))\n    pi[np.arange(S), Q.argmax(axis=1)] = 1.0\n",
            "    pi = Q.argmax(axis=1)\n",
        ),
    ),
    _edit(
        "value_iteration/fixed_sweeps",
        "runs a fixed 50 sweeps instead of the stopping rule",
        ("range(100_000)", "range(50)"),
        ("        if delta <= threshold:\n            break\n", ""),
    ),
]

POLICY_EVALUATION = [
    _full(
        "policy_evaluation/few_sweeps",
        "iterates the expectation backup only 100 times",
        '''
def policy_evaluation(P, R, gamma, pi):
    """``V^pi`` (S,) from the linear system ``(I - gamma P_pi) V = r_pi`` (1.3)."""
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
    _edit(
        "policy_evaluation/r_pi_ignores_pi",
        "averages the reward over the actions instead of weighting it by pi",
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
        "starts from the uniform distribution, not rho0",
        ("P_pi.T, rho0)", "P_pi.T, np.full(S, 1.0 / S))"),
    ),
    _edit(
        "occupancy_measure/no_transpose",
        "solves with P_pi instead of P_pi^T, so the mass flows backwards",
        ("gamma * P_pi.T", "gamma * P_pi"),
    ),
    _edit(
        "occupancy_measure/normalised",
        "returns the normalised (1 - gamma) x, which sums to one",
        ("return d[:, None] * pi", "return (1 - gamma) * d[:, None] * pi"),
    ),
]

FEATURE_EXPECTATIONS = [
    _edit(
        "feature_expectations/no_discount",
        "adds up the features without the weights gamma^t",
        ("discounts = gamma ** np.arange(T)", "discounts = np.ones(T)"),
    ),
    _edit(
        "feature_expectations/sum_over_demos",
        "sums over the N demonstrations instead of averaging",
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
]

MAX_MARGIN = [
    _edit(
        "max_margin_irl/no_norm_constraint",
        "drops ||theta|| <= 1, so the program is unbounded whenever the expert is separable",
        ("[G @ theta >= t, cp.norm(theta, 2) <= 1]", "[G @ theta >= t]"),
    ),
    _edit(
        "max_margin_irl/sign_flipped",
        "writes the constraints as theta . (mu_i - mu_E) >= t",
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
        "max_margin_irl/normalised_occupancy",
        "compares mu_E with the feature expectations of the normalised (1 - gamma) x",
        (
            'return np.einsum("sa,sak->k", x, phi)',
            'return (1 - gamma) * np.einsum("sa,sak->k", x, phi)',
        ),
    ),
]

SOFT_VALUE_ITERATION = [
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
        "computes everything at temperature 1",
        ("tau = temperature", "tau = 1.0"),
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
        "uses exp((Q - max_a Q) / tau) as the policy, without normalising it",
        ("np.exp((Q - V[:, None]) / tau)", "np.exp((Q - Q.max(axis=1, keepdims=True)) / tau)"),
        (
            "np.exp((Q[t] - V[t][:, None]) / tau)",
            "np.exp((Q[t] - Q[t].max(axis=1, keepdims=True)) / tau)",
        ),
    ),
    _edit(
        "soft_value_iteration/naive_logsumexp",
        "computes log(sum(exp(Q / tau))) without subtracting the maximum (overflows)",
        (
            "tau * logsumexp((R + gamma * P @ V) / tau, axis=1)",
            "tau * np.log(np.exp((R + gamma * P @ V) / tau).sum(axis=1))",
        ),
        ("tau * logsumexp(Q / tau, axis=1)", "tau * np.log(np.exp(Q / tau).sum(axis=1))"),
        ("tau * logsumexp(Q[t] / tau, axis=1)", "tau * np.log(np.exp(Q[t] / tau).sum(axis=1))"),
    ),
]

STATE_ACTION_VISITATION = [
    _edit(
        "state_action_visitation/no_gamma",
        "propagates the mass without the discount",
        ("d = gamma * np.einsum", "d = np.einsum"),
    ),
    _edit(
        "state_action_visitation/first_policy_throughout",
        "uses pi[0] at every time step",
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
        "sums T + 1 terms, t = 0, ..., T, for a finite horizon",
        ("n_steps = horizon\n", "n_steps = horizon + 1\n"),
        ("(pi[t] if pi.ndim == 3 else pi)", "(pi[min(t, len(pi) - 1)] if pi.ndim == 3 else pi)"),
    ),
]

MAXENT_IRL = [
    _edit(
        "maxent_irl/sign_flipped",
        "descends instead of ascending: theta -= lr * (mu_E - mu)",
        ("theta = theta + lr * (mu_E - mu)", "theta = theta - lr * (mu_E - mu)"),
    ),
    _edit(
        "maxent_irl/lr_ignored",
        "forgets the step size: theta += mu_E - mu",
        ("theta = theta + lr * (mu_E - mu)", "theta = theta + (mu_E - mu)"),
    ),
    _edit(
        "maxent_irl/visitation_without_gamma",
        "does not pass gamma to the forward pass (a convention mismatch with mu_E)",
        (
            "state_action_visitation(P, pi, rho0, gamma=gamma, horizon=horizon)",
            "state_action_visitation(P, pi, rho0, horizon=horizon)",
        ),
    ),
    _edit(
        "maxent_irl/reward_not_updated",
        "computes R = phi @ theta once, before the loop",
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
]

QUESTIONS = [
    _full(
        "q_shaping/same_values", "answers a): potential shaping keeps V*", 'answer_shaping = "a"'
    ),
    _full(
        "q_occupancy/terminal_states",
        "answers d): terminal states reduce the mass",
        'answer_occupancy = "d"',
    ),
]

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
