"""Mutant catalogue of assignment M4 (alignment): plausible mistakes, correct variants, sample students.

Built with :class:`autograder.qa.mutants.CatalogueBuilder` like M1's (see its docstring);
``tests/test_assignments.py`` grades every entry.
"""

from pathlib import Path

from autograder.qa.mutants import CatalogueBuilder

_build = CatalogueBuilder(Path(__file__).with_name("m4b_alignment.py"))
_edit, _full = _build.edit, _build.full


# ---- 10_cirl.py --------------------------------------------------
BELIEF_UPDATE = [
    _edit(
        "cirl_belief_update/prior_ignored",
        "[prior] drops the prior: the posterior is the normalised likelihood alone",
        ("log_post = np.log(prior) + log_lik", "log_post = log_lik"),
    ),
    _edit(
        "cirl_belief_update/no_normalisation",
        "[normalise] returns prior * likelihood without normalising over the candidates",
        ("return np.exp(log_post - logsumexp(log_post))", "return np.exp(log_post)"),
    ),
    _edit(
        "cirl_belief_update/beta_ignored",
        "forgets the rationality: exp(Q) instead of exp(beta Q)",
        ("z = beta * Q", "z = Q"),
    ),
    _edit(
        "cirl_belief_update/sign_flip",
        "a sign error: exp(-beta Q), a human who prefers bad actions",
        ("z = beta * Q", "z = -beta * Q"),
    ),
    _edit(
        "cirl_belief_update/max_not_logsumexp",
        "normalises the Boltzmann policy by the max over actions instead of the log-sum-exp",
        ("z - logsumexp(z, axis=2, keepdims=True)", "z - z.max(axis=2, keepdims=True)"),
    ),
    _edit(
        "cirl_belief_update/wrong_axis",
        "[same-policy] does not normalise the Boltzmann policy over the actions (or "
        "normalises it over the candidates, axis 0, which cancels in the posterior: the same "
        "result)",
        ("logsumexp(z, axis=2, keepdims=True)", "logsumexp(z, axis=0, keepdims=True)"),
    ),
    _edit(
        "cirl_belief_update/posterior_max_normalised",
        "subtracts the max of the log-posterior but never divides by its sum",
        ("np.exp(log_post - logsumexp(log_post))", "np.exp(log_post - log_post.max())"),
    ),
    _full(
        "cirl_belief_update/naive_overflow",
        "[log-space] multiplies probabilities computed with a plain exp: overflows for large beta * Q",
        '''
def cirl_belief_update(prior, Q, beta, states, actions):
    """Posterior ``(M,)`` over the candidates after the observed actions (M4b-1.2)-(M4b-1.4)."""
    e = np.exp(beta * Q)  # (M, S, A)
    pi = e / e.sum(axis=2, keepdims=True)
    post = prior * np.prod(pi[:, states, actions], axis=1)
    return post / post.sum()
''',
    ),
    _edit(
        "cirl_belief_update/normalised_over_states",
        "normalises the Boltzmann policy over the states (axis 1) instead of the actions",
        ("logsumexp(z, axis=2, keepdims=True)", "logsumexp(z, axis=1, keepdims=True)"),
    ),
    _edit(
        "cirl_belief_update/last_step_only",
        "[whole-demo] uses only the last observed (state, action) pair instead of the product "
        "over the whole demonstration",
        (
            "log_lik = log_pi[:, states, actions].sum(axis=1)",
            "log_lik = log_pi[:, states[-1], actions[-1]]",
        ),
    ),
]

BELIEF_UPDATE += [
    _edit(
        "cirl_belief_update/mean_log_likelihood",
        "[whole-demo] averages the log-likelihoods over the demonstration instead of summing "
        "them (the product of (M4b-1.4))",
        (
            "log_lik = log_pi[:, states, actions].sum(axis=1)",
            "log_lik = log_pi[:, states, actions].mean(axis=1)",
        ),
    ),
]

PEDAGOGIC = [
    _full(
        "pedagogic_demonstration/likelihood_not_posterior",
        "[posterior-not-likelihood] expert-style: picks the candidate most likely under theta*, not the best posterior",
        '''
def pedagogic_demonstration(prior, Q, beta, cand_states, cand_actions, true_index):
    """Index of the candidate demonstration with the highest posterior on ``theta*`` (M4b-1.6)."""
    z = beta * Q[true_index]  # (S, A)
    log_pi = z - logsumexp(z, axis=1, keepdims=True)
    log_lik = log_pi[cand_states, cand_actions].sum(axis=1)  # (C,)
    return int(np.argmax(log_lik))
''',
    ),
    _edit(
        "pedagogic_demonstration/argmin",
        "argmin instead of argmax: the least instructive demonstration",
        ("return int(np.argmax(scores))", "return int(np.argmin(scores))"),
    ),
    _edit(
        "pedagogic_demonstration/most_confident",
        "maximises the robot's confidence in ANY theta (the MAP posterior), not in theta*",
        (
            "cirl_belief_update(prior, Q, beta, s, a)[true_index]",
            "cirl_belief_update(prior, Q, beta, s, a).max()",
        ),
    ),
    _edit(
        "pedagogic_demonstration/uniform_prior",
        "[given-prior] scores the candidates by the posterior under a uniform prior, ignoring "
        "the given prior",
        (
            "cirl_belief_update(prior, Q, beta, s, a)[true_index]",
            "cirl_belief_update(np.full(len(prior), 1 / len(prior)), Q, beta, s, a)[true_index]",
        ),
    ),
    _edit(
        "pedagogic_demonstration/first_step_only",
        "scores each candidate by its first step only",
        (
            "cirl_belief_update(prior, Q, beta, s, a)[true_index]",
            "cirl_belief_update(prior, Q, beta, s[:1], a[:1])[true_index]",
        ),
    ),
]

QUESTIONS = [
    _full(
        "q_cirl/likelihood",
        "answers b): the detour is more likely under theta*",
        'answer_cirl = "b"',
    ),
    _full("q_cirl/prior", "answers a): only with a uniform prior", 'answer_cirl = "a"'),
]

MUTANTS_ALL = [*BELIEF_UPDATE, *PEDAGOGIC, *QUESTIONS]

# correct alternatives: written differently, must get FULL marks
VARIANTS_BELIEF_UPDATE = [
    _full(
        "cirl_belief_update/variant_sequential_loop",
        "one observation at a time, renormalising after each (log space, max subtracted)",
        '''
def cirl_belief_update(prior, Q, beta, states, actions):
    """Posterior ``(M,)`` over the candidates after the observed actions (M4b-1.2)-(M4b-1.4)."""
    with np.errstate(divide="ignore"):
        log_b = np.log(np.asarray(prior, dtype=float))
    for s, a in zip(states, actions):
        z = beta * Q[:, s, :]  # (M, A)
        m = z.max(axis=1)
        log_b = log_b + z[:, a] - (m + np.log(np.exp(z - m[:, None]).sum(axis=1)))
        log_b = log_b - log_b.max()
    b = np.exp(log_b)
    return b / b.sum()
''',
    ),
    _full(
        "cirl_belief_update/variant_log_softmax",
        "scipy.special.log_softmax over the actions and softmax over the candidates",
        '''
def cirl_belief_update(prior, Q, beta, states, actions):
    """Posterior ``(M,)`` over the candidates after the observed actions (M4b-1.2)-(M4b-1.4)."""
    from scipy.special import log_softmax, softmax

    log_pi = log_softmax(beta * np.asarray(Q), axis=-1)  # (M, S, A)
    steps = np.stack([log_pi[:, s, a] for s, a in zip(states, actions)])  # (T, M)
    with np.errstate(divide="ignore"):
        return softmax(np.log(prior) + steps.sum(axis=0))
''',
    ),
]

VARIANTS_PEDAGOGIC = [
    _full(
        "pedagogic_demonstration/variant_running_best_last_tie",
        "a running maximum that keeps the LAST of tied candidates (>=)",
        '''
def pedagogic_demonstration(prior, Q, beta, cand_states, cand_actions, true_index):
    """Index of the candidate demonstration with the highest posterior on ``theta*`` (M4b-1.6)."""
    best, best_score = 0, -1.0
    for c in range(len(cand_states)):
        score = cirl_belief_update(prior, Q, beta, cand_states[c], cand_actions[c])[true_index]
        if score >= best_score:
            best, best_score = c, score
    return best
''',
    ),
    _full(
        "pedagogic_demonstration/variant_log_scores",
        "ranks the candidates by the log-posterior, np.int64 index returned",
        '''
def pedagogic_demonstration(prior, Q, beta, cand_states, cand_actions, true_index):
    """Index of the candidate demonstration with the highest posterior on ``theta*`` (M4b-1.6)."""
    posts = np.array([cirl_belief_update(prior, Q, beta, s, a)
                      for s, a in zip(cand_states, cand_actions)])  # (C, M)
    with np.errstate(divide="ignore"):
        return np.argmax(np.log(posts[:, true_index]))
''',
    ),
]

VARIANTS_QUESTIONS = [
    _full("q_cirl/variant_upper_case", 'answers "C" (upper case)', 'answer_cirl = "C"'),
]

MUTANTS_CIRL = [*MUTANTS_ALL]
VARIANTS_CIRL = [*VARIANTS_BELIEF_UPDATE, *VARIANTS_PEDAGOGIC, *VARIANTS_QUESTIONS]


# ---- 20_oversight_eval.py ----------------------------------------
DEBATE = [
    _edit(
        "debate_error_rate/wrong_probability_per_claim",
        "draws a wrong check with probability 1 - q instead of q",
        ("wrong = rng.random((n_trials, T)) < q", "wrong = rng.random((n_trials, T)) < 1 - q"),
    ),
    _edit(
        "debate_error_rate/checks_T_minus_1",
        "the judge checks only T - 1 claims (an off-by-one in the number of checks)",
        ("rng.random((n_trials, T))", "rng.random((n_trials, T - 1))"),
    ),
    _edit(
        "debate_error_rate/tie_goes_to_honest",
        "[tie-is-error] a tie 2 n_wrong = T counts as a win of the honest side",
        ("np.mean(2 * n_wrong >= T)", "np.mean(2 * n_wrong > T)"),
    ),
    _edit(
        "debate_error_rate/own_unseeded_generator",
        "[given-rng] ignores the given rng and draws from a fresh unseeded generator",
        ("wrong = rng.random(", "wrong = np.random.default_rng().random("),
    ),
    _edit(
        "debate_error_rate/own_fixed_seed",
        "[given-rng] ignores the given rng and draws from its own generator seeded with 0",
        (
            "    rates = np.zeros(len(T_values))\n",
            "    rates = np.zeros(len(T_values))\n    rng = np.random.default_rng(0)\n",
        ),
    ),
    _edit(
        "debate_error_rate/global_numpy_random",
        "[given-rng] uses the global np.random.random instead of the generator",
        ("wrong = rng.random((n_trials, T)) < q", "wrong = np.random.random((n_trials, T)) < q"),
    ),
    _edit(
        "debate_error_rate/per_claim_rate",
        "returns the error rate of a single claim, mean(wrong), instead of "
        "the rate of a wrong majority verdict",
        ("rates[i] = np.mean(2 * n_wrong >= T)", "rates[i] = np.mean(wrong)"),
    ),
    _edit(
        "debate_error_rate/comparison_flipped",
        "draws a wrong check with rng.random() > q, i.e. with probability 1 - q instead of q",
        ("wrong = rng.random((n_trials, T)) < q", "wrong = rng.random((n_trials, T)) > q"),
    ),
]

IDA = [
    _edit(
        "ida_iterate/no_distillation_error",
        "leaves out the distillation error: x_{k+1} = A(x_k)",
        ("x = amplified + rng.uniform(-eps, eps, size=x.shape)", "x = amplified"),
    ),
    _edit(
        "ida_iterate/distil_before_amplify",
        "[amplify-then-distil] applies amplification after distillation, x_{k+1} = A(D(x_k))",
        (
            "        amplified = r + c * M @ x  # A(x_k) (M4b-3.2)\n"
            "        x = amplified + rng.uniform(-eps, eps, size=x.shape)  # D(A(x_k)) (M4b-3.3)\n",
            "        distilled = x + rng.uniform(-eps, eps, size=x.shape)\n"
            "        x = r + c * M @ distilled\n",
        ),
    ),
    _edit(
        "ida_iterate/drops_x0",
        "[include-x0] returns only x_1..x_K, shape (n_iter, n)",
        ("    iterates = [x]\n", "    iterates = []\n"),
    ),
    _edit(
        "ida_iterate/transposed_M",
        "multiplies by M^T instead of M",
        ("amplified = r + c * M @ x", "amplified = r + c * M.T @ x"),
    ),
    _edit(
        "ida_iterate/normal_noise",
        "[noise-bound] draws the distillation error from a normal distribution "
        "rng.normal(0, eps), not uniform on [-eps, eps]",
        ("rng.uniform(-eps, eps, size=x.shape)", "rng.normal(0.0, eps, size=x.shape)"),
    ),
    _edit(
        "ida_iterate/noise_in_zero_one",
        "draws the distillation error from [0, eps] instead of [-eps, eps]",
        ("rng.uniform(-eps, eps, size=x.shape)", "rng.uniform(0, eps, size=x.shape)"),
    ),
]

BRIER = [
    _edit(
        "brier_score/labels_minus_one_one",
        "compares the forecasts with labels mapped to {-1, 1}",
        ("np.mean((probs - labels) ** 2)", "np.mean((probs - (2 * labels - 1)) ** 2)"),
    ),
    _edit(
        "brier_score/wrong_class",
        "[own-label] squared error against the other class, (p - (1 - y))^2",
        ("np.mean((probs - labels) ** 2)", "np.mean((probs - (1 - labels)) ** 2)"),
    ),
    _edit(
        "brier_score/sum_not_mean",
        "[mean] sums the squared errors instead of averaging them",
        ("np.mean((probs - labels) ** 2)", "np.sum((probs - labels) ** 2)"),
    ),
    _edit(
        "brier_score/root_mean_square",
        "returns the root of the mean squared error",
        ("np.mean((probs - labels) ** 2)", "np.sqrt(np.mean((probs - labels) ** 2))"),
    ),
    _edit(
        "brier_score/square_of_mean_error",
        "the square of the mean error, (mean(p - y))^2, instead of the mean of the squared errors",
        ("np.mean((probs - labels) ** 2)", "np.mean(probs - labels) ** 2"),
    ),
    _edit(
        "brier_score/absolute_error",
        "the mean absolute error |p - y| instead of the squared error (p - y)^2",
        ("np.mean((probs - labels) ** 2)", "np.mean(np.abs(probs - labels))"),
    ),
]

ECE = [
    _edit(
        "expected_calibration_error/one_edge_too_few",
        "edges np.linspace(0, 1, n_bins): one edge too few, so n_bins - 1 bins",
        ("edges = np.linspace(0.0, 1.0, n_bins + 1)", "edges = np.linspace(0.0, 1.0, n_bins)"),
    ),
    _edit(
        "expected_calibration_error/unweighted_bins",
        "[weighted] a plain mean of |conf_b - freq_b| over the non-empty bins (no n_b / n weights)",
        ("return float(np.sum(counts[full] / len(probs) * gaps))", "return float(np.mean(gaps))"),
    ),
    _edit(
        "expected_calibration_error/left_closed_bins",
        "[right-closed] left-closed bins [edges[b], edges[b + 1]) (np.digitize), the last one closed",
        (
            'np.clip(np.searchsorted(edges, probs, side="left") - 1, 0, n_bins - 1)',
            "np.clip(np.digitize(probs, edges) - 1, 0, n_bins - 1)",
        ),
    ),
    _full(
        "expected_calibration_error/drops_p_equal_one",
        "[p-equal-one] floor(p B) as the bin index and keeps only indices < B, so p = 1.0 is dropped",
        '''
def expected_calibration_error(probs, labels, n_bins=10):
    """ECE (M4b-4.3) with ``n_bins`` equal-width right-closed bins, weights ``n_b / n``; a float."""
    probs = np.asarray(probs, dtype=np.float64)
    labels = np.asarray(labels, dtype=np.float64)
    idx = np.floor(probs * n_bins).astype(int)
    keep = idx < n_bins  # p = 1.0 falls outside
    total = 0.0
    for b in range(n_bins):
        inside = keep & (idx == b)
        if inside.any():
            total += inside.sum() / len(probs) * abs(probs[inside].mean() - labels[inside].mean())
    return float(total)
''',
    ),
    _full(
        "expected_calibration_error/empty_bins_nan",
        "[empty-bins] divides by the bin counts without a guard: an empty bin gives 0/0 = NaN in the sum",
        '''
def expected_calibration_error(probs, labels, n_bins=10):
    """ECE (M4b-4.3) with ``n_bins`` equal-width right-closed bins, weights ``n_b / n``; a float."""
    probs = np.asarray(probs, dtype=np.float64)
    labels = np.asarray(labels, dtype=np.float64)
    edges = np.linspace(0.0, 1.0, n_bins + 1)
    idx = np.clip(np.searchsorted(edges, probs, side="left") - 1, 0, n_bins - 1)
    counts = np.bincount(idx, minlength=n_bins)
    with np.errstate(invalid="ignore", divide="ignore"):
        conf = np.bincount(idx, weights=probs, minlength=n_bins) / counts
        freq = np.bincount(idx, weights=labels, minlength=n_bins) / counts
    return float(np.sum(counts / len(probs) * np.abs(conf - freq)))
''',
    ),
    _edit(
        "expected_calibration_error/top_bins_merged",
        "an off-by-one in the clip of the bin index (n_bins - 2): the two highest bins are merged, "
        "so their gaps can cancel",
        (
            'np.clip(np.searchsorted(edges, probs, side="left") - 1, 0, n_bins - 1)',
            'np.clip(np.searchsorted(edges, probs, side="left") - 1, 0, n_bins - 2)',
        ),
    ),
    _edit(
        "expected_calibration_error/signed_gaps",
        "sums the signed gaps conf_b - freq_b (over- and under-confidence cancel)",
        (
            "gaps = np.abs(sum_p[full] - sum_y[full]) / counts[full]",
            "gaps = (sum_p[full] - sum_y[full]) / counts[full]",
        ),
    ),
]

RELIABILITY = [
    _edit(
        "reliability_curve/histogram_bins",
        "bins with np.histogram's convention (left-closed, last bin closed)",
        (
            'np.clip(np.searchsorted(edges, probs, side="left") - 1, 0, n_bins - 1)',
            'np.clip(np.searchsorted(edges, probs, side="right") - 1, 0, n_bins - 1)',
        ),
    ),
    _edit(
        "reliability_curve/empty_bins_zero",
        "[empty-nan] fills empty bins with 0 instead of NaN",
        (
            "    confidence = np.full(n_bins, np.nan)\n    frequency = np.full(n_bins, np.nan)\n",
            "    confidence = np.zeros(n_bins)\n    frequency = np.zeros(n_bins)\n",
        ),
    ),
    _edit(
        "reliability_curve/frequency_is_share",
        "returns the share of forecasts in the bin (count / n) as the frequency",
        (
            "frequency[full] = np.bincount(idx, weights=labels, minlength=n_bins)[full] / "
            "counts[full]",
            "frequency[full] = counts[full] / len(probs)",
        ),
    ),
    _edit(
        "reliability_curve/bin_centres",
        "uses the bin centres as the confidence instead of the mean forecast",
        (
            "confidence[full] = np.bincount(idx, weights=probs, minlength=n_bins)[full] / "
            "counts[full]",
            "confidence[full] = ((edges[:-1] + edges[1:]) / 2)[full]",
        ),
    ),
    _edit(
        "reliability_curve/confidence_frequency_swapped",
        "returns (frequency, confidence, counts): the mean forecast and the fraction of y = 1 "
        "swapped in the tuple (confidence comes first)",
        ("return confidence, frequency, counts", "return frequency, confidence, counts"),
    ),
    _full(
        "reliability_curve/drops_p_equal_one",
        "[p-equal-one] floor(p B) as the bin index; p = 1.0 (index B) is dropped",
        '''
def reliability_curve(probs, labels, n_bins=10):
    """Per-bin mean confidence, frequency of ``y = 1`` and count (M4b-4.4); three ``(n_bins,)`` arrays."""
    probs = np.asarray(probs, dtype=np.float64)
    labels = np.asarray(labels, dtype=np.float64)
    idx = np.floor(probs * n_bins).astype(int)
    conf, freq, counts = np.full(n_bins, np.nan), np.full(n_bins, np.nan), np.zeros(n_bins, int)
    for b in range(n_bins):
        inside = idx == b
        counts[b] = inside.sum()
        if counts[b]:
            conf[b], freq[b] = probs[inside].mean(), labels[inside].mean()
    return conf, freq, counts
''',
    ),
]

AUC = [
    _edit(
        "preference_auc/ordinal_ranks",
        "[mid-ranks] ordinal ranks (ties broken by position) instead of mid-ranks",
        ("stats.rankdata(scores)", 'stats.rankdata(scores, method="ordinal")'),
    ),
    _full(
        "preference_auc/ties_as_one",
        "[ties-half] pairwise count with >=, so a tie counts 1",
        '''
def preference_auc(scores, labels):
    """AUC (M4b-4.5): ``P(score of a positive > score of a negative)``, ties 1/2; a float."""
    scores = np.asarray(scores, dtype=np.float64)
    labels = np.asarray(labels)
    pos, neg = scores[labels == 1], scores[labels == 0]
    return float(np.mean(pos[:, None] >= neg[None, :]))
''',
    ),
    _full(
        "preference_auc/ties_ignored_strict",
        "[ties-half] pairwise count with >, so a tie counts 0",
        '''
def preference_auc(scores, labels):
    """AUC (M4b-4.5): ``P(score of a positive > score of a negative)``, ties 1/2; a float."""
    scores = np.asarray(scores, dtype=np.float64)
    labels = np.asarray(labels)
    pos, neg = scores[labels == 1], scores[labels == 0]
    return float(np.mean(pos[:, None] > neg[None, :]))
''',
    ),
    _edit(
        "preference_auc/reversed_order",
        "uses the ranks of the negatives: P(negative scores higher)",
        (
            "U = ranks[positive].sum() - n1 * (n1 + 1) / 2\n    return float(U / (n1 * n0))",
            "U = ranks[~positive].sum() - n0 * (n0 + 1) / 2\n    return float(U / (n1 * n0))",
        ),
    ),
    _edit(
        "preference_auc/rank_sum_not_centred",
        "forgets to subtract n_1 (n_1 + 1) / 2 from the rank sum",
        ("U = ranks[positive].sum() - n1 * (n1 + 1) / 2", "U = ranks[positive].sum()"),
    ),
    _edit(
        "preference_auc/centred_with_n1_minus_one",
        "subtracts n_1 (n_1 - 1) / 2 from the rank sum instead of n_1 (n_1 + 1) / 2 (AUC + 1/n_0)",
        (
            "U = ranks[positive].sum() - n1 * (n1 + 1) / 2",
            "U = ranks[positive].sum() - n1 * (n1 - 1) / 2",
        ),
    ),
]

QUESTIONS = [
    _full("q_calibration/ece_is_ranking", 'answers "c"', 'answer_calibration = "c"'),
]

VARIANTS_DEBATE = [
    _full(
        "debate_error_rate/variant_binomial_counts",
        "draws the number of wrong checks directly with rng.binomial(T, q, n_trials)",
        '''
def debate_error_rate(T_values, q, n_trials, rng):
    """Monte-Carlo judge error rate (M4b-3.5) for each number of checked claims; shape ``(L,)``."""
    out = []
    for T in T_values:
        n_wrong = rng.binomial(T, q, size=n_trials)
        out.append(np.count_nonzero(n_wrong >= T / 2) / n_trials)
    return np.array(out)
''',
    ),
    _full(
        "debate_error_rate/variant_correct_majority",
        "counts correct checks and a judge error when they are not a strict majority",
        '''
def debate_error_rate(T_values, q, n_trials, rng):
    """Monte-Carlo judge error rate (M4b-3.5) for each number of checked claims; shape ``(L,)``."""
    rates = np.empty(len(T_values), dtype=float)
    for k in range(len(T_values)):
        T = int(T_values[k])
        correct = (rng.random(size=(n_trials, T)) >= q).sum(axis=1)
        honest_wins = correct > T - correct
        rates[k] = 1.0 - honest_wins.mean()
    return rates
''',
    ),
]

VARIANTS_IDA = [
    _full(
        "ida_iterate/variant_preallocated_noise_first",
        "draws all the noise at once, shape (n_iter, n), and fills a preallocated array",
        '''
def ida_iterate(r, M, c, x0, n_iter, eps, rng):
    """IDA iterates ``x_{k+1} = D(A(x_k))`` (M4b-3.3), ``x_0`` included; shape ``(n_iter + 1, n)``."""
    n = len(x0)
    noise = rng.uniform(-eps, eps, size=(n_iter, n))  # the same stream as n_iter draws of n
    xs = np.zeros((n_iter + 1, n))
    xs[0] = x0
    for k in range(n_iter):
        xs[k + 1] = r + c * (M @ xs[k]) + noise[k]
    return xs
''',
    ),
    _full(
        "ida_iterate/variant_helpers_and_random",
        "helper functions for A and D; the noise written as eps * (2 u - 1) with rng.random",
        '''
def ida_iterate(r, M, c, x0, n_iter, eps, rng):
    """IDA iterates ``x_{k+1} = D(A(x_k))`` (M4b-3.3), ``x_0`` included; shape ``(n_iter + 1, n)``."""
    def amplify_(x):
        return r + c * np.dot(M, x)

    def distil_(y):
        return y + (2 * eps * rng.random(len(y)) - eps)

    out = [np.asarray(x0, dtype=float)]
    while len(out) <= n_iter:
        out.append(distil_(amplify_(out[-1])))
    return np.vstack(out)
''',
    ),
]

VARIANTS_BRIER = [
    _full(
        "brier_score/variant_dot",
        "the squared norm of the residual divided by n",
        '''
def brier_score(probs, labels):
    """Brier score (M4b-4.2): the mean of ``(p_i - y_i)^2`` over the ``n`` forecasts; a float."""
    d = np.asarray(probs, float) - np.asarray(labels, float)
    return float(d @ d / d.size)
''',
    ),
    _full(
        "brier_score/variant_python_loop",
        "a Python loop over the forecasts, returning a numpy float",
        '''
def brier_score(probs, labels):
    """Brier score (M4b-4.2): the mean of ``(p_i - y_i)^2`` over the ``n`` forecasts; a float."""
    total = 0.0
    for p, y in zip(probs, labels):
        total += (p - float(y)) ** 2
    return np.float64(total / len(probs))
''',
    ),
]

VARIANTS_ECE = [
    _full(
        "expected_calibration_error/variant_ceil_and_loop",
        "ceil(p B) - 1 as the right-closed index (clipped), a loop over the bins",
        '''
def expected_calibration_error(probs, labels, n_bins=10):
    """ECE (M4b-4.3) with ``n_bins`` equal-width right-closed bins, weights ``n_b / n``; a float."""
    p = np.asarray(probs, dtype=float)
    y = np.asarray(labels, dtype=float)
    idx = np.clip(np.ceil(p * n_bins).astype(int) - 1, 0, n_bins - 1)
    ece = 0.0
    for b in range(n_bins):
        mask = idx == b
        if mask.sum() == 0:
            continue
        ece += mask.mean() * abs(p[mask].mean() - y[mask].mean())
    return ece
''',
    ),
    _full(
        "expected_calibration_error/variant_interval_masks",
        "explicit interval tests lo < p <= hi per bin (p = 0 in the first), sums of gaps",
        '''
def expected_calibration_error(probs, labels, n_bins=10):
    """ECE (M4b-4.3) with ``n_bins`` equal-width right-closed bins, weights ``n_b / n``; a float."""
    probs, labels = np.asarray(probs, float), np.asarray(labels, float)
    edges = np.linspace(0, 1, n_bins + 1)
    total = 0.0
    for b in range(n_bins):
        lo, hi = edges[b], edges[b + 1]
        inside = (probs <= hi) & ((probs > lo) | (b == 0))
        n_b = np.count_nonzero(inside)
        if n_b:
            total += abs(np.sum(probs[inside]) - np.sum(labels[inside]))  # n_b |conf - freq|
    return float(total / probs.size)
''',
    ),
]

VARIANTS_RELIABILITY = [
    _full(
        "reliability_curve/variant_add_at",
        "np.add.at accumulation with a ceil-based right-closed index; NaN from np.divide's where",
        '''
def reliability_curve(probs, labels, n_bins=10):
    """Per-bin mean confidence, frequency of ``y = 1`` and count (M4b-4.4); three ``(n_bins,)`` arrays."""
    p = np.asarray(probs, dtype=float)
    y = np.asarray(labels, dtype=float)
    idx = np.maximum(np.ceil(p * n_bins).astype(int) - 1, 0)
    counts = np.zeros(n_bins, dtype=np.int64)
    sp, sy = np.zeros(n_bins), np.zeros(n_bins)
    np.add.at(counts, idx, 1)
    np.add.at(sp, idx, p)
    np.add.at(sy, idx, y)
    conf = np.divide(sp, counts, out=np.full(n_bins, np.nan), where=counts > 0)
    freq = np.divide(sy, counts, out=np.full(n_bins, np.nan), where=counts > 0)
    return conf, freq, counts
''',
    ),
    _full(
        "reliability_curve/variant_masks_float_counts",
        "interval masks per bin, lists turned into arrays, counts as floats",
        '''
def reliability_curve(probs, labels, n_bins=10):
    """Per-bin mean confidence, frequency of ``y = 1`` and count (M4b-4.4); three ``(n_bins,)`` arrays."""
    probs, labels = np.asarray(probs, float), np.asarray(labels, float)
    edges = np.linspace(0.0, 1.0, n_bins + 1)
    conf, freq, counts = [], [], []
    for b in range(n_bins):
        inside = (probs > edges[b]) & (probs <= edges[b + 1])
        if b == 0:
            inside |= probs == 0.0
        counts.append(float(inside.sum()))
        conf.append(probs[inside].mean() if inside.any() else np.nan)
        freq.append(labels[inside].mean() if inside.any() else np.nan)
    return np.array(conf), np.array(freq), np.array(counts)
''',
    ),
]

VARIANTS_AUC = [
    _full(
        "preference_auc/variant_pairwise",
        "the double sum by broadcasting, ties 1/2",
        '''
def preference_auc(scores, labels):
    """AUC (M4b-4.5): ``P(score of a positive > score of a negative)``, ties 1/2; a float."""
    s = np.asarray(scores, dtype=float)
    y = np.asarray(labels).astype(bool)
    diff = s[y][:, None] - s[~y][None, :]
    return float(np.mean((diff > 0) + 0.5 * (diff == 0)))
''',
    ),
    _full(
        "preference_auc/variant_searchsorted",
        "sorts the negatives and counts smaller and equal ones per positive with searchsorted",
        '''
def preference_auc(scores, labels):
    """AUC (M4b-4.5): ``P(score of a positive > score of a negative)``, ties 1/2; a float."""
    s = np.asarray(scores, dtype=float)
    y = np.asarray(labels) == 1
    neg = np.sort(s[~y])
    below = np.searchsorted(neg, s[y], side="left")
    equal = np.searchsorted(neg, s[y], side="right") - below
    return float((below.sum() + 0.5 * equal.sum()) / (y.sum() * neg.size))
''',
    ),
]

VARIANTS_QUESTIONS = [
    _full(
        "q_calibration/variant_upper_case", 'answers "B" (upper case)', 'answer_calibration = "B"'
    ),
]

MUTANTS_OVERSIGHT_EVAL = [*DEBATE, *IDA, *BRIER, *ECE, *RELIABILITY, *AUC, *QUESTIONS]

VARIANTS_OVERSIGHT_EVAL = [
    *VARIANTS_DEBATE,
    *VARIANTS_IDA,
    *VARIANTS_BRIER,
    *VARIANTS_ECE,
    *VARIANTS_RELIABILITY,
    *VARIANTS_AUC,
    *VARIANTS_QUESTIONS,
]


#: Mutants exempt from the QA's diagnosed-as-itself check (autograder.qa.fingerprints.undiagnosed).
UNDIAGNOSED = {
    "debate_error_rate/own_unseeded_generator": (
        "its draws come from an unseeded generator, so its outputs differ on every run and no "
        "fingerprint can match them; the determinism case says that one seed gave different rates"
    ),
    "debate_error_rate/global_numpy_random": (
        "its draws come from numpy's global generator, whose state differs between processes, "
        "so no fingerprint can match them; the determinism case says that one seed gave different rates"
    ),
}

MUTANTS = [*MUTANTS_CIRL, *MUTANTS_OVERSIGHT_EVAL]
VARIANTS = [*VARIANTS_CIRL, *VARIANTS_OVERSIGHT_EVAL]

#: Sample students of the main job: a reference, a blank, and three with two or
#: three mistakes each (in different exercises).
SAMPLES = {
    "ref_alice": [],
    "blank_bob": None,
    # forgets the prior, and weights every bin equally in the ECE
    "carol": ["cirl_belief_update/prior_ignored", "expected_calibration_error/unweighted_bins"],
    # picks the expert-style demonstration, drops the distillation error, counts ties as 1
    "dave": [
        "pedagogic_demonstration/likelihood_not_posterior",
        "ida_iterate/no_distillation_error",
        "preference_auc/ties_as_one",
    ],
    # lets the judge check T - 1 claims, and scores labels in {-1, 1}
    "erin": ["debate_error_rate/checks_T_minus_1", "brier_score/labels_minus_one_one"],
}
