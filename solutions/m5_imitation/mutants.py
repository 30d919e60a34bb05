"""Mutant catalogue of assignment M5 (constrained and multi-agent imitation).

Built with :class:`autograder.qa.mutants.CatalogueBuilder` like M1's and M4's;
``tests/test_assignments.py`` grades every entry: each mutant must lose points in
its own exercise only, each variant must get full marks everywhere.
"""

from pathlib import Path

from autograder.qa.mutants import CatalogueBuilder

_build = CatalogueBuilder(Path(__file__).with_name("m5_imitation.py"))
_edit, _full = _build.edit, _build.full


# ---- exercise 1: feature accrual ----------------------------------------------------
MASS = [
    _edit(
        "constraint_violation_mass/one_step_late",
        "[one-step-late] h[t] only counts what was violated before step t (shifted by one step)",
        (
            "    return np.cumsum(hits, axis=0)\n",
            "    return np.concatenate([np.zeros((1, n)), np.cumsum(hits, axis=0)[:-1]])\n",
        ),
    ),
    _edit(
        "constraint_violation_mass/counts_visits",
        "[count-not-probability] pushes all the mass forward, violating or not: h counts visits "
        "(a union of pairs becomes the sum of their masses)",
        ("u = free.reshape(n, S * A) @ P_flat", "u = x.reshape(n, S * A) @ P_flat"),
    ),
    _edit(
        "constraint_violation_mass/stationary_pi",
        "[time-varying] uses pi[0] at every step",
        ("x = u[:, :, None] * pi[t][None]", "x = u[:, :, None] * pi[0][None]"),
    ),
    _edit(
        "constraint_violation_mass/action_major_P",
        "flattens P action-major (a * S + s) while x is flattened state-major",
        ("P_flat = P.reshape(S * A, S)", "P_flat = P.transpose(1, 0, 2).reshape(S * A, S)"),
    ),
    _edit(
        "constraint_violation_mass/per_step_not_cumulative",
        "returns the mass that violates at step t itself, not the cumulative mass that has "
        "violated by step t (no running sum)",
        ("return np.cumsum(hits, axis=0)", "return hits"),
    ),
    _edit(
        "constraint_violation_mass/keep_inverted",
        "keeps the pairs the mask forbids and counts the complement as violating (keep = masks "
        "instead of ~masks)",
        ("keep = ~masks.astype(bool)", "keep = masks.astype(bool)"),
    ),
    _edit(
        "constraint_violation_mass/renormalised_survivors",
        "renormalises the not-yet-violated mass u to sum to one after every step, so the "
        "mass that has violated is put back",
        (
            "        u = free.reshape(n, S * A) @ P_flat  # (n, S)\n",
            "        u = free.reshape(n, S * A) @ P_flat  # (n, S)\n"
            "        u = u / np.maximum(u.sum(axis=1, keepdims=True), 1e-300)\n",
        ),
    ),
    _edit(
        "constraint_violation_mass/reversed_pi",
        "indexes the time-varying policy backwards, pi[T - 1 - t] at step t (as in the backward "
        "pass) instead of pi[t]",
        ("x = u[:, :, None] * pi[t][None]", "x = u[:, :, None] * pi[T - 1 - t][None]"),
    ),
    _edit(
        "constraint_violation_mass/transposed_P",
        "reads the transition tensor as P[s', a, s] (P transposed): the mass moves with "
        "sum_(s, a) u_t[s] pi_t[s, a] P[s', a, s] instead of P[s, a, s']",
        ("u = free.reshape(n, S * A) @ P_flat", 'u = np.einsum("nsa,tas->nt", free, P)'),
    ),
]

VARIANTS_MASS = [
    _full(
        "constraint_violation_mass/variant_per_candidate_loop",
        "one forward pass per candidate with einsum",
        """
def constraint_violation_mass(P, pi, rho0, masks):
    '''Feature accrual (M5-2.5): ``h[t, j] = Pr(tau violates masks[j] by step t)``, shape (T, n).'''
    T = pi.shape[0]
    h = np.zeros((T, len(masks)))
    for j, mask in enumerate(masks):
        u = rho0.astype(float)
        total = 0.0
        for t in range(T):
            x = u[:, None] * pi[t]
            total += x[mask].sum()
            h[t, j] = total
            u = np.einsum("sa,sat->t", np.where(mask, 0.0, x), P)
    return h
""",
    ),
    _full(
        "constraint_violation_mass/variant_survival",
        "tracks the surviving mass: h[t] = 1 - sum of u after step t",
        """
def constraint_violation_mass(P, pi, rho0, masks):
    '''Feature accrual (M5-2.5): ``h[t, j] = Pr(tau violates masks[j] by step t)``, shape (T, n).'''
    T, S, A = pi.shape
    allowed = 1.0 - masks.astype(float)  # (n, S, A)
    u = np.repeat(rho0[None, :], len(masks), axis=0)
    h = np.empty((T, len(masks)))
    for t in range(T):
        free = u[:, :, None] * pi[t] * allowed
        u = np.tensordot(free, P, axes=([1, 2], [0, 1]))  # (n, S)
        h[t] = rho0.sum() - u.sum(axis=1)
    return h
""",
    ),
]

# ---- exercise 2: greedy inference ---------------------------------------------------
GREEDY = [
    _edit(
        "greedy_constraint_inference/no_exclusion",
        "[exclude-violated] does not exclude the candidates a demonstration violates",
        ("eligible = list(np.flatnonzero(~violated))", "eligible = list(range(len(masks)))"),
    ),
    _edit(
        "greedy_constraint_inference/no_recompute",
        "[recompute] ranks the candidates once by their nominal masses and never recomputes them",
        (
            "    kl = [constraint_inference.trajectory_kl(P, pi, rho0, states, actions)]\n",
            "    kl = [constraint_inference.trajectory_kl(P, pi, rho0, states, actions)]\n"
            "    nominal = constraint_violation_mass(P, pi, rho0, masks)[-1]\n",
        ),
        (
            "m = constraint_violation_mass(P, pi, rho0, masks[eligible])[-1]",
            "m = nominal[eligible]",
        ),
    ),
    _edit(
        "greedy_constraint_inference/adds_rejected",
        "[stop-without-adding] adds the candidate that fails the KL test before stopping",
        (
            "        if kl[-1] - new_kl < kl_threshold:\n            break\n",
            "        if kl[-1] - new_kl < kl_threshold:\n"
            "            chosen.append(int(j))\n"
            "            masses.append(float(m[k]))\n"
            "            kl.append(new_kl)\n"
            "            break\n",
        ),
    ),
    _edit(
        "greedy_constraint_inference/kl_direction",
        "[kl-direction] tests kl_after - kl_before against the threshold (stops at once)",
        ("if kl[-1] - new_kl < kl_threshold:", "if new_kl - kl[-1] < kl_threshold:"),
    ),
    _edit(
        "greedy_constraint_inference/argmin",
        "takes the candidate with the smallest mass",
        ("k = int(np.argmax(m))", "k = int(np.argmin(np.where(m > 0, m, np.inf)))"),
    ),
    _edit(
        "greedy_constraint_inference/ties_to_last",
        "[smallest-index] breaks ties in the mass towards the largest index",
        ("k = int(np.argmax(m))", "k = len(m) - 1 - int(np.argmax(m[::-1]))"),
    ),
    _edit(
        "greedy_constraint_inference/mass_by_first_step",
        "takes each candidate's mass by the first step (row 0 of constraint_violation_mass) "
        "instead of by the horizon (the last row)",
        (
            "m = constraint_violation_mass(P, pi, rho0, masks[eligible])[-1]",
            "m = constraint_violation_mass(P, pi, rho0, masks[eligible])[0]",
        ),
    ),
    _edit(
        "greedy_constraint_inference/zero_mass_added",
        "stops only when the best mass is negative (m < 0): with kl_threshold = 0 it adds "
        "candidates that remove no mass",
        ("if m[k] <= 0:", "if m[k] < 0:"),
    ),
    _edit(
        "greedy_constraint_inference/mass_summed_over_time",
        "takes each candidate's mass as the sum of h over the time steps (h.sum(axis=0)) "
        "instead of h[-1], the probability of violating it by the horizon",
        (
            "m = constraint_violation_mass(P, pi, rho0, masks[eligible])[-1]",
            "m = constraint_violation_mass(P, pi, rho0, masks[eligible]).sum(axis=0)",
        ),
    ),
]

VARIANTS_GREEDY = [
    _full(
        "greedy_constraint_inference/variant_masked_argmax",
        "calls its own constraint_violation_mass on all candidates and masks the ineligible ones",
        """
def greedy_constraint_inference(P, R, rho0, masks, states, actions, kl_threshold):
    '''Greedy MLCI (M5-2.7): ``(chosen, masses, kl)``, a list of indices, (n,) and (n + 1,).'''
    T = states.shape[1]
    d = len(masks)
    available = np.array([not masks[j][states, actions].any() for j in range(d)])
    forbidden = np.zeros(masks.shape[1:], dtype=bool)
    pi = constraint_inference.maxent_policy(P, R, T, forbidden)
    kls = [constraint_inference.trajectory_kl(P, pi, rho0, states, actions)]
    chosen, masses = [], []
    while available.any():
        m = np.where(available, constraint_violation_mass(P, pi, rho0, masks)[-1], -1.0)
        j = int(np.argmax(m))
        if m[j] <= 0:
            break
        trial = forbidden | masks[j].astype(bool)
        pi_trial = constraint_inference.maxent_policy(P, R, T, trial)
        kl_trial = constraint_inference.trajectory_kl(P, pi_trial, rho0, states, actions)
        if kls[-1] - kl_trial < kl_threshold:
            break
        chosen.append(j)
        masses.append(m[j])
        kls.append(kl_trial)
        forbidden, pi = trial, pi_trial
        available[j] = False
    return chosen, np.array(masses, dtype=float), np.array(kls)
""",
    ),
    _full(
        "greedy_constraint_inference/variant_explicit_loops",
        "checks the demonstrations pair by pair and keeps the candidates in a Python set",
        """
def greedy_constraint_inference(P, R, rho0, masks, states, actions, kl_threshold):
    '''Greedy MLCI (M5-2.7): ``(chosen, masses, kl)``, a list of indices, (n,) and (n + 1,).'''
    N, T = states.shape
    open_set = set()
    for j in range(len(masks)):
        if not any(masks[j, states[n, t], actions[n, t]] for n in range(N) for t in range(T)):
            open_set.add(j)
    forbidden = np.zeros(masks.shape[1:], dtype=bool)
    pi = constraint_inference.maxent_policy(P, R, T, forbidden)
    kl = [constraint_inference.trajectory_kl(P, pi, rho0, states, actions)]
    chosen, masses = [], []
    while open_set:
        order = sorted(open_set)
        h = constraint_violation_mass(P, pi, rho0, masks[order])
        best = max(range(len(order)), key=lambda i: (h[-1, i], -order[i]))
        if h[-1, best] <= 0:
            break
        j = order[best]
        pi_new = constraint_inference.maxent_policy(P, R, T, forbidden | masks[j])
        kl_new = constraint_inference.trajectory_kl(P, pi_new, rho0, states, actions)
        if not kl[-1] - kl_new >= kl_threshold:
            break
        chosen.append(j)
        masses.append(float(h[-1, best]))
        kl.append(kl_new)
        forbidden = forbidden | masks[j]
        pi = pi_new
        open_set.discard(j)
    return chosen, np.asarray(masses), np.asarray(kl)
""",
    ),
]

# ---- exercise 3: ICRL ---------------------------------------------------------------
ICRL = [
    _edit(
        "icrl_feasibility_step/inverted_weight",
        "[is-weight] uses phi_old / phi as the importance weight",
        ("weight = phi / phi_old", "weight = phi_old / phi"),
    ),
    _edit(
        "icrl_feasibility_step/regulariser_sign",
        "[regulariser-sign] the regulariser's gradient pushes phi down",
        (
            "+ delta * (x_E + x_old) * phi * (1.0 - phi)",
            "- delta * (x_E + x_old) * phi * (1.0 - phi)",
        ),
    ),
    _edit(
        "icrl_feasibility_step/descent",
        "[ascent] steps down the gradient, w - lr * grad",
        ("return w + lr * grad, grad", "return w - lr * grad, grad"),
    ),
    _edit(
        "icrl_feasibility_step/grad_phi_not_log_phi",
        "differentiates phi instead of log phi in the expert and model terms",
        (
            "per_pair = (x_E - x_old * weight) * (1.0 - phi)",
            "per_pair = (x_E - x_old * weight) * phi * (1.0 - phi)",
        ),
    ),
    _edit(
        "icrl_feasibility_step/no_importance_weight",
        "[is-weight] leaves out the importance weights phi_w / phi_w_old: the old policy's "
        "occupancy is used as if it came from the current w",
        ("weight = phi / phi_old  # importance weights (M5-3.5)", "weight = np.ones_like(phi)"),
    ),
    _edit(
        "icrl_feasibility_step/no_sigmoid_derivative",
        "leaves out the sigmoid's derivative in the expert and model terms: (x_E - x_old "
        "weight) F instead of (x_E - x_old weight) (1 - phi) F (grad log phi = (1 - phi) F)",
        (
            "per_pair = (x_E - x_old * weight) * (1.0 - phi)",
            "per_pair = (x_E - x_old * weight)",
        ),
    ),
]

VARIANTS_ICRL = [
    _full(
        "icrl_feasibility_step/variant_chain_rule",
        "writes grad log phi and grad phi as (S, A, m) arrays and sums them with tensordot",
        """
def icrl_feasibility_step(w, w_old, F, x_E, x_old, lr, delta):
    '''One ICRL ascent step (M5-3.3 - M5-3.5): ``(w_new, grad)``, both of shape (m,).'''
    z = np.tensordot(F, w, axes=1)
    phi = 1.0 / (1.0 + np.exp(-z))
    phi_old = 1.0 / (1.0 + np.exp(-np.tensordot(F, w_old, axes=1)))
    dlog = (1.0 - phi)[:, :, None] * F  # grad log phi
    dphi = (phi * (1.0 - phi))[:, :, None] * F  # grad phi
    expert = np.tensordot(x_E, dlog, axes=2)
    model = np.tensordot(x_old * phi / phi_old, dlog, axes=2)
    reg = delta * np.tensordot(x_E + x_old, dphi, axes=2)
    grad = expert - model + reg
    return w + lr * grad, grad
""",
    ),
    _full(
        "icrl_feasibility_step/variant_pair_loop",
        "loops over the state-action pairs",
        """
def icrl_feasibility_step(w, w_old, F, x_E, x_old, lr, delta):
    '''One ICRL ascent step (M5-3.3 - M5-3.5): ``(w_new, grad)``, both of shape (m,).'''
    S, A, m = F.shape
    grad = np.zeros(m)
    for s in range(S):
        for a in range(A):
            p = expit(F[s, a] @ w)
            p_old = expit(F[s, a] @ w_old)
            coef = x_E[s, a] * (1 - p) - x_old[s, a] * (p / p_old) * (1 - p)
            coef += delta * (x_E[s, a] + x_old[s, a]) * p * (1 - p)
            grad += coef * F[s, a]
    return w + lr * grad, grad
""",
    ),
]

# ---- exercise 4: role assignment ----------------------------------------------------
ROLES = [
    _full(
        "assign_roles/greedy",
        "[optimal-not-greedy] slot 0 takes its cheapest role, slot 1 the cheapest of the rest, ...",
        """
def assign_roles(obs, actions, log_q, log_pi, alpha):
    '''Hungarian role assignment (M5-5.1) and per-role cloning (M5-5.2): ``(roles, log_q, log_pi)``.'''
    T, K = obs.shape
    _, X, A = log_pi.shape
    cost = -(log_q[:, obs] + log_pi[:, obs, actions])  # (K roles, T, K slots)
    roles = np.empty((T, K), dtype=np.int64)
    for t in range(T):
        free = list(range(K))
        for i in range(K):
            k = min(free, key=lambda r: cost[r, t, i])
            roles[t, i] = k
            free.remove(k)
    counts = np.zeros((K, X, A))
    np.add.at(counts, (roles.ravel(), obs.ravel(), actions.ravel()), 1.0)
    q = counts.sum(axis=2) + alpha
    pi = counts + alpha
    return (roles, np.log(q / q.sum(axis=1, keepdims=True)),
            np.log(pi / pi.sum(axis=2, keepdims=True)))
""",
    ),
    _edit(
        "assign_roles/maximise",
        "[minimise-cost] maximises the cost (the argmax of the negative log-likelihood)",
        (
            "linear_sum_assignment(cost[:, t, :].T)",
            "linear_sum_assignment(cost[:, t, :].T, maximize=True)",
        ),
    ),
    _edit(
        "assign_roles/independent_argmin",
        "[one-role-each] gives every slot its own cheapest role, independently",
        (
            "        rows, cols = linear_sum_assignment(cost[:, t, :].T)  # rows: slots, cols: roles\n"
            "        roles[t, rows] = cols\n",
            "        roles[t] = cost[:, t, :].argmin(axis=0)\n",
        ),
    ),
    _edit(
        "assign_roles/normalise_over_obs",
        "[normalise-actions] normalises the policy counts over the observations",
        (
            "np.log(pi / pi.sum(axis=2, keepdims=True))",
            "np.log(pi / pi.sum(axis=1, keepdims=True))",
        ),
    ),
    _edit(
        "assign_roles/inverse_permutation",
        "solves the transposed problem (rows = roles) and reads the result as rows = slots",
        ("linear_sum_assignment(cost[:, t, :].T)", "linear_sum_assignment(cost[:, t, :])"),
    ),
    _edit(
        "assign_roles/role_model_smoothed_per_action",
        "smooths the role model from the smoothed action counts, (counts + alpha).sum(axis=2): "
        "alpha A per observation instead of alpha",
        ("q = counts.sum(axis=2) + alpha", "q = (counts + alpha).sum(axis=2)"),
    ),
    _edit(
        "assign_roles/cost_role_model_only",
        "assigns the roles by the role model alone, cost -log q, and leaves out the policy's "
        "-log pi(a | o)",
        ("cost = -(log_q[:, obs] + log_pi[:, obs, actions])", "cost = -log_q[:, obs]"),
    ),
    _edit(
        "assign_roles/no_smoothing",
        "leaves out the Laplace smoothing alpha: a count of 0 gives log 0 = -inf",
        ("q = counts.sum(axis=2) + alpha", "q = counts.sum(axis=2)"),
        ("pi = counts + alpha", "pi = counts"),
    ),
]

VARIANTS_ROLES = [
    _full(
        "assign_roles/variant_brute_force",
        "tries every permutation with itertools (K is small) and counts with bincount",
        """
def assign_roles(obs, actions, log_q, log_pi, alpha):
    '''Hungarian role assignment (M5-5.1) and per-role cloning (M5-5.2): ``(roles, log_q, log_pi)``.'''
    T, K = obs.shape
    _, X, A = log_pi.shape
    perms = np.array(list(itertools.permutations(range(K))))  # (K!, K): perm[i] = role of slot i
    slots = np.arange(K)
    roles = np.empty((T, K), dtype=int)
    for t in range(T):
        o, a = obs[t], actions[t]
        ll = log_q[perms, o[slots]] + log_pi[perms, o[slots], a[slots]]  # (K!, K)
        roles[t] = perms[np.argmax(ll.sum(axis=1))]
    flat = (roles * X + obs) * A + actions
    counts = np.bincount(flat.ravel(), minlength=K * X * A).reshape(K, X, A).astype(float)
    q = counts.sum(axis=2) + alpha
    return roles, np.log(q) - np.log(q.sum(axis=1))[:, None], \\
        np.log(counts + alpha) - np.log((counts + alpha).sum(axis=2))[:, :, None]
""",
    ),
    _full(
        "assign_roles/variant_maximise_likelihood",
        "maximises the log-likelihood with linear_sum_assignment(maximize=True), one cost matrix per step",
        """
def assign_roles(obs, actions, log_q, log_pi, alpha):
    '''Hungarian role assignment (M5-5.1) and per-role cloning (M5-5.2): ``(roles, log_q, log_pi)``.'''
    T, K = obs.shape
    n_roles, X, A = log_pi.shape
    roles = np.zeros((T, K), dtype=np.int64)
    for t in range(T):
        ll = np.array([[log_q[k, obs[t, i]] + log_pi[k, obs[t, i], actions[t, i]]
                        for k in range(n_roles)] for i in range(K)])  # (slots, roles)
        slot_idx, role_idx = linear_sum_assignment(ll, maximize=True)
        roles[t, slot_idx] = role_idx
    counts = np.full((n_roles, X, A), float(alpha))
    for t in range(T):
        for i in range(K):
            counts[roles[t, i], obs[t, i], actions[t, i]] += 1
    q = counts.sum(axis=2) - (A - 1) * alpha  # alpha once per (role, obs)
    return (roles, np.log(q / q.sum(axis=1, keepdims=True)),
            np.log(counts / counts.sum(axis=2, keepdims=True)))
""",
    ),
]

# ---- exercise 5: MA-GAIL ------------------------------------------------------------
MAGAIL = [
    _edit(
        "ma_gail_discriminator_step/marginal_axes_swapped",
        "[joint-index] sums over a1 for agent 1's marginal and over a2 for agent 2's",
        (
            "w1 = step(logits[0], e3.sum(axis=2), p3.sum(axis=2))\n"
            "    w2 = step(logits[1], e3.sum(axis=1), p3.sum(axis=1))",
            "w1 = step(logits[0], e3.sum(axis=1), p3.sum(axis=1))\n"
            "    w2 = step(logits[1], e3.sum(axis=2), p3.sum(axis=2))",
        ),
    ),
    _edit(
        "ma_gail_discriminator_step/product_reward",
        "[additive-reward] multiplies the agents' rewards",
        (
            "reward = np.logaddexp(0.0, w1)[:, :, None] + np.logaddexp(0.0, w2)[:, None, :]",
            "reward = np.logaddexp(0.0, w1)[:, :, None] * np.logaddexp(0.0, w2)[:, None, :]",
        ),
    ),
    _edit(
        "ma_gail_discriminator_step/ascends_loss",
        "[expert-label] steps up the loss (the policy's pairs get the expert's label)",
        (
            "return w - lr * ((pe + pp) * expit(w) - pe)",
            "return w + lr * ((pe + pp) * expit(w) - pe)",
        ),
    ),
    _edit(
        "ma_gail_discriminator_step/unnormalised",
        "uses the occupancies without normalising them to distributions",
        ("pe, pp = xe / xe.sum(), xp / xp.sum()", "pe, pp = xe, xp"),
    ),
    _edit(
        "ma_gail_discriminator_step/reward_log_d",
        "returns the centralised reward log D (the non-saturating alternative) instead of "
        "-log(1 - D)",
        (
            "        w = step(logits, x_E, x_pi)\n        return w, np.logaddexp(0.0, w)",
            "        w = step(logits, x_E, x_pi)\n        return w, -np.logaddexp(0.0, -w)",
        ),
    ),
    _edit(
        "ma_gail_discriminator_step/naive_softplus",
        "computes log(1 + exp(w)) as written: exp(w) overflows to inf for logits above ~710",
        (
            "        w = step(logits, x_E, x_pi)\n        return w, np.logaddexp(0.0, w)",
            "        w = step(logits, x_E, x_pi)\n        return w, np.log(1.0 + np.exp(w))",
        ),
    ),
    _edit(
        "ma_gail_discriminator_step/reward_from_input_logits",
        "computes the centralised reward from the input logits instead of the updated ones",
        (
            "        w = step(logits, x_E, x_pi)\n        return w, np.logaddexp(0.0, w)",
            "        w = step(logits, x_E, x_pi)\n        return w, np.logaddexp(0.0, logits)",
        ),
    ),
    _edit(
        "ma_gail_discriminator_step/reward_from_input_logits_both",
        "computes the reward from the input logits instead of the updated ones, in the "
        "centralised and the decentralised branch",
        (
            "        w = step(logits, x_E, x_pi)\n        return w, np.logaddexp(0.0, w)",
            "        w = step(logits, x_E, x_pi)\n        return w, np.logaddexp(0.0, logits)",
        ),
        (
            "reward = np.logaddexp(0.0, w1)[:, :, None] + np.logaddexp(0.0, w2)[:, None, :]",
            "reward = np.logaddexp(0.0, logits[0])[:, :, None] + np.logaddexp(0.0, logits[1])[:, None, :]",
        ),
    ),
]

VARIANTS_MAGAIL = [
    _full(
        "ma_gail_discriminator_step/variant_einsum_marginals",
        "marginals with einsum over one-hot joint-action maps",
        """
def ma_gail_discriminator_step(logits, x_E, x_pi, n_actions, lr, centralised):
    '''One MA-GAIL discriminator step (M5-4.1 / M5-4.2): ``(new_logits, reward (S, A1*A2))``.'''
    A1, A2 = n_actions
    pe, pp = x_E / x_E.sum(), x_pi / x_pi.sum()
    if centralised:
        D = 1.0 / (1.0 + np.exp(-logits))
        w = logits - lr * ((pe + pp) * D - pe)
        return w, np.log1p(np.exp(-np.abs(w))) + np.maximum(w, 0.0)
    a = np.arange(A1 * A2)
    M1 = (a[:, None] // A2 == np.arange(A1)[None]).astype(float)  # (A1*A2, A1)
    M2 = (a[:, None] % A2 == np.arange(A2)[None]).astype(float)  # (A1*A2, A2)
    new = []
    for w, M in ((logits[0], M1), (logits[1], M2)):
        e, p = np.einsum("sj,jk->sk", pe, M), np.einsum("sj,jk->sk", pp, M)
        new.append(w - lr * ((e + p) * expit(w) - e))
    r1, r2 = np.logaddexp(0, new[0]), np.logaddexp(0, new[1])
    return tuple(new), r1 @ M1.T + r2 @ M2.T
""",
    ),
    _full(
        "ma_gail_discriminator_step/variant_loops",
        "loops over joint actions to build the marginals and the reward",
        """
def ma_gail_discriminator_step(logits, x_E, x_pi, n_actions, lr, centralised):
    '''One MA-GAIL discriminator step (M5-4.1 / M5-4.2): ``(new_logits, reward (S, A1*A2))``.'''
    A1, A2 = n_actions
    S = x_E.shape[0]
    pe = x_E / np.sum(x_E)
    pp = x_pi / np.sum(x_pi)
    if centralised:
        new = logits + lr * (pe - (pe + pp) * expit(logits))
        return new, np.logaddexp(0.0, new)
    m_e = [np.zeros((S, A1)), np.zeros((S, A2))]
    m_p = [np.zeros((S, A1)), np.zeros((S, A2))]
    for a1 in range(A1):
        for a2 in range(A2):
            j = a1 * A2 + a2
            m_e[0][:, a1] += pe[:, j]
            m_p[0][:, a1] += pp[:, j]
            m_e[1][:, a2] += pe[:, j]
            m_p[1][:, a2] += pp[:, j]
    new = tuple(logits[i] + lr * (m_e[i] - (m_e[i] + m_p[i]) * expit(logits[i])) for i in (0, 1))
    reward = np.zeros((S, A1 * A2))
    for a1 in range(A1):
        for a2 in range(A2):
            reward[:, a1 * A2 + a2] = np.logaddexp(0, new[0][:, a1]) + np.logaddexp(0, new[1][:, a2])
    return new, reward
""",
    ),
]

# ---- the concept questions ----------------------------------------------------------
QUESTIONS = [
    _full("q_kl/unchanged", 'answers "a": the KL does not change', 'answer_kl = "a"'),
    _full("q_kl/by_m", 'answers "c": the KL falls by m', 'answer_kl = "c"'),
    _full(
        "q_marginals/slowly",
        'answers "a": the discriminators detect collisions slowly',
        'answer_marginals = "a"',
    ),
    _full(
        "q_marginals/next_state",
        'answers "b": they see the collisions in the next state',
        'answer_marginals = "b"',
    ),
]

VARIANTS_QUESTIONS = [
    _full("q_kl/variant_upper_case", 'answers "B" (upper case)', 'answer_kl = "B"'),
    _full("q_marginals/variant_parenthesis", 'answers "(d)"', 'answer_marginals = "(d)"'),
]


#: Mutants the QA does not require to be diagnosed as themselves (why).
UNDIAGNOSED = {
    "greedy_constraint_inference/zero_mass_added": (
        "it fails only the kl_threshold = 0 case, where it adds candidates of mass 0 in an order "
        "set by rounding noise (masses of 0 or 1e-17), which differs between processes"
    ),
}

MUTANTS = [*MASS, *GREEDY, *ICRL, *ROLES, *MAGAIL, *QUESTIONS]
VARIANTS = [
    *VARIANTS_MASS,
    *VARIANTS_GREEDY,
    *VARIANTS_ICRL,
    *VARIANTS_ROLES,
    *VARIANTS_MAGAIL,
    *VARIANTS_QUESTIONS,
]

#: Sample students of the main job: a reference, a blank, and three with two or
#: three mistakes each (in different exercises).
SAMPLES = {
    "ref_alice": [],
    "blank_bob": None,
    # counts visits instead of probabilities, and keeps demonstrated candidates
    "carol": [
        "constraint_violation_mass/counts_visits",
        "greedy_constraint_inference/no_exclusion",
    ],
    # inverts the importance weight, and assigns roles greedily
    "dave": ["icrl_feasibility_step/inverted_weight", "assign_roles/greedy"],
    # never recomputes the masses, multiplies the agents' rewards, answers Q1 with "c"
    "erin": [
        "greedy_constraint_inference/no_recompute",
        "ma_gail_discriminator_step/product_reward",
        "q_kl/by_m",
    ],
}
