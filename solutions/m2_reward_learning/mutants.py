"""Mutant catalogue of assignment M2: plausible mistakes, correct variants, sample students.

Built with :class:`autograder.qa.mutants.CatalogueBuilder` like M1's (see its docstring);
``tests/test_assignments.py`` grades every entry.
"""

from pathlib import Path

from autograder.qa.mutants import CatalogueBuilder

_build = CatalogueBuilder(Path(__file__).with_name("m2_reward_learning.py"))
_edit, _full = _build.edit, _build.full


def _adam_stopped_early(lr: float, steps: int) -> str:
    """The right loss, minimised by ``steps`` Adam steps of rate ``lr`` from 0 (too few)."""
    return f'''
def fit_reward_from_preferences(features_1, features_2, y, l2=1e-2, beta=1.0):
    """Linear reward weights ``theta`` ``(K,)`` minimising the mean BT loss (M2-4.4) + ridge."""
    X = torch.as_tensor(features_1.sum(axis=1) - features_2.sum(axis=1))
    y_t = torch.as_tensor(y, dtype=torch.float64)
    theta = torch.zeros(X.shape[1], dtype=torch.float64, requires_grad=True)
    opt = torch.optim.Adam([theta], lr={lr})
    logsig = torch.nn.functional.logsigmoid
    for _ in range({steps}):
        opt.zero_grad()
        z = beta * (X @ theta)
        loss = -(y_t * logsig(z) + (1 - y_t) * logsig(-z)).mean() + 0.5 * l2 * (theta @ theta)
        loss.backward()
        opt.step()
    return theta.detach().numpy().copy()
'''


# ---- 10_preferences.py -------------------------------------------
BT_PROBABILITY = [
    _edit(
        "bt_probability/sign_flipped",
        "sigmoid(beta (R2 - R1)): the segment with the lower return is preferred",
        ("np.exp(-np.logaddexp(0.0, -d))", "np.exp(-np.logaddexp(0.0, d))"),
    ),
    _full(
        "bt_probability/naive_exp_overflow",
        "[stable] exp(beta R1) / (exp(beta R1) + exp(beta R2)): inf / inf = nan at returns of 1e3",
        '''
def bt_probability(returns_1, returns_2, beta=1.0):
    """Bradley-Terry ``P(first preferred) = sigmoid(beta (R1 - R2))`` (M2-3.1), shape ``(n,)``."""
    s1, s2 = np.exp(beta * np.asarray(returns_1)), np.exp(beta * np.asarray(returns_2))
    return s1 / (s1 + s2)
''',
    ),
    _edit(
        "bt_probability/beta_ignored",
        "[beta] forgets the rationality beta (always beta = 1)",
        ("d = beta * (np.asarray", "d = (np.asarray"),
    ),
    _edit(
        "bt_probability/beta_on_first_only",
        "sigmoid(beta R1 - R2): beta multiplies the first return only (right at beta = 1 or R2 = 0)",
        (
            "d = beta * (np.asarray(returns_1, dtype=np.float64) - np.asarray(returns_2, "
            "dtype=np.float64))",
            "d = beta * np.asarray(returns_1, dtype=np.float64) - np.asarray(returns_2, "
            "dtype=np.float64)",
        ),
    ),
    _edit(
        "bt_probability/log_probability",
        "returns log P (the log-sigmoid) instead of the probability",
        ("return np.exp(-np.logaddexp(0.0, -d))", "return -np.logaddexp(0.0, -d)"),
    ),
]

BT_NLL = [
    _edit(
        "bt_nll/sum_not_mean",
        "[mean] sums the losses over the pairs instead of averaging",
        ("float(np.mean(", "float(np.sum("),
    ),
    _edit(
        "bt_nll/sign_flipped",
        "returns the log-likelihood (negative) instead of the negative log-likelihood",
        ("return float(np.mean(", "return -float(np.mean("),
    ),
    _full(
        "bt_nll/naive_log_of_sigmoid",
        "[stable-log] np.log of the probability: log(0) = -inf for a wrong label at differences of 1e3",
        '''
def bt_nll(returns_1, returns_2, y, beta=1.0):
    """Mean Bradley-Terry negative log-likelihood of the labels ``y`` (M2-3.2), a float."""
    p = 1.0 / (1.0 + np.exp(-beta * (np.asarray(returns_1) - np.asarray(returns_2))))
    return float(-np.mean(y * np.log(p) + (1 - y) * np.log(1 - p)))
''',
    ),
    _full(
        "bt_nll/missing_log",
        "averages the probabilities of the labels instead of their logs",
        '''
def bt_nll(returns_1, returns_2, y, beta=1.0):
    """Mean Bradley-Terry negative log-likelihood of the labels ``y`` (M2-3.2), a float."""
    p = np.exp(-np.logaddexp(0.0, -beta * (np.asarray(returns_1) - np.asarray(returns_2))))
    return float(-np.mean(y * p + (1 - y) * (1 - p)))
''',
    ),
    _edit(
        "bt_nll/ties_rounded",
        "[ties] rounds the labels, so a tie (0.5) counts as a win of the second segment",
        ("y = np.asarray(y, dtype=np.float64)", "y = np.round(np.asarray(y, dtype=np.float64))"),
    ),
    _edit(
        "bt_nll/labels_swapped",
        "reads the labels the wrong way round: y = 1 taken to mean that the second segment is "
        "preferred",
        (
            "y * np.logaddexp(0.0, -z) + (1.0 - y) * np.logaddexp(0.0, z)",
            "(1.0 - y) * np.logaddexp(0.0, -z) + y * np.logaddexp(0.0, z)",
        ),
    ),
    _edit(
        "bt_nll/second_term_dropped",
        "keeps only y log sigmoid(z) and drops the (1 - y) log sigmoid(-z) term: a pair labelled "
        "0 costs nothing and a tie only half its loss",
        (
            "y * np.logaddexp(0.0, -z) + (1.0 - y) * np.logaddexp(0.0, z)",
            "y * np.logaddexp(0.0, -z)",
        ),
    ),
]

DAVIDSON = [
    _full(
        "davidson_probabilities/ties_ignored",
        "Bradley-Terry without the nu term: P(tie) = 0 for every nu",
        '''
def davidson_probabilities(returns_1, returns_2, nu, beta=1.0):
    """Davidson (M2-3.3): columns (first preferred, tie, second preferred), shape ``(n, 3)``."""
    d = beta * (np.asarray(returns_1, dtype=np.float64) - np.asarray(returns_2, dtype=np.float64))
    p = np.exp(-np.logaddexp(0.0, -d))
    return np.stack([p, np.zeros_like(p), 1 - p], axis=1)
''',
    ),
    _edit(
        "davidson_probabilities/slides_two_nu",
        "[our-nu] uses the slides' tie term 2 nu sqrt(s1 s2) although the exercise says nu sqrt(s1 s2)",
        ("np.log(nu)", "np.log(2 * nu)"),
    ),
    _full(
        "davidson_probabilities/no_sqrt",
        "tie term nu s1 s2 instead of nu sqrt(s1 s2): depends on R1 + R2, not only R1 - R2",
        '''
def davidson_probabilities(returns_1, returns_2, nu, beta=1.0):
    """Davidson (M2-3.3): columns (first preferred, tie, second preferred), shape ``(n, 3)``."""
    a, b = beta * np.asarray(returns_1, dtype=np.float64), beta * np.asarray(returns_2)
    logits = np.stack([a, np.log(nu + 1e-300) + a + b, b], axis=1)
    return np.exp(logits - scipy.special.logsumexp(logits, axis=1, keepdims=True))
''',
    ),
    _full(
        "davidson_probabilities/naive_exp_overflow",
        "[stable] the formula with exp(beta R) as written: inf / inf = nan at returns of 1e3",
        '''
def davidson_probabilities(returns_1, returns_2, nu, beta=1.0):
    """Davidson (M2-3.3): columns (first preferred, tie, second preferred), shape ``(n, 3)``."""
    s1, s2 = np.exp(beta * np.asarray(returns_1)), np.exp(beta * np.asarray(returns_2))
    tie = nu * np.sqrt(s1 * s2)
    Z = s1 + s2 + tie
    return np.stack([s1 / Z, tie / Z, s2 / Z], axis=1)
''',
    ),
    _edit(
        "davidson_probabilities/columns_swapped",
        "[columns] returns the columns as (first, second, tie)",
        ("np.stack([half, log_nu, -half], axis=1)", "np.stack([half, -half, log_nu], axis=1)"),
    ),
    _edit(
        "davidson_probabilities/no_half",
        "drops the 1/2 of the exponents beta (R1 - R2) / 2: at nu = 0 this is Bradley-Terry "
        "at twice the beta",
        ("half = 0.5 * beta *", "half = beta *"),
    ),
]

PLACKETT_LUCE = [
    _edit(
        "plackett_luce_log_likelihood/all_items_denominator",
        "[not-yet-placed] normalises every step over all K shown items, not only those not yet placed",
        (
            "lse = np.flip(np.logaddexp.accumulate(np.flip(x, axis=1), axis=1), axis=1)",
            "lse = scipy.special.logsumexp(x, axis=1, keepdims=True)",
        ),
    ),
    _edit(
        "plackett_luce_log_likelihood/naive_log_sum_exp",
        "[stable-lse] log(cumsum(exp(theta))): exp(1e3) overflows",
        (
            "lse = np.flip(np.logaddexp.accumulate(np.flip(x, axis=1), axis=1), axis=1)",
            "lse = np.flip(np.log(np.cumsum(np.exp(np.flip(x, axis=1)), axis=1)), axis=1)",
        ),
    ),
    _edit(
        "plackett_luce_log_likelihood/prefix_instead_of_suffix",
        "normalises step m over the items already placed (prefix), as if rankings were worst first",
        (
            "lse = np.flip(np.logaddexp.accumulate(np.flip(x, axis=1), axis=1), axis=1)",
            "lse = np.logaddexp.accumulate(x, axis=1)",
        ),
    ),
    _edit(
        "plackett_luce_log_likelihood/no_normalisation",
        "forgets the denominators: returns the sum of the log-scores",
        ("return (x - lse).sum(axis=1)", "return x.sum(axis=1)"),
    ),
]

THURSTONE = [
    _edit(
        "thurstone_probability/missing_sqrt2",
        "[sqrt2] Phi((R1 - R2) / sigma): forgets that a difference of two noises has std "
        "sqrt(2) sigma (or writes Phi with erf as (1 + erf(d / (sqrt(2) sigma))) / 2: "
        "Phi(z) = (1 + erf(z / sqrt(2))) / 2 takes one more sqrt(2))",
        ("d / (np.sqrt(2.0) * sigma)", "d / sigma"),
    ),
    _edit(
        "thurstone_probability/logistic_not_normal",
        "[normal-cdf] a logistic sigmoid in place of the normal CDF Phi",
        (
            "scipy.special.ndtr(d / (np.sqrt(2.0) * sigma))",
            "1.0 / (1.0 + np.exp(-d / (np.sqrt(2.0) * sigma)))",
        ),
    ),
    _edit(
        "thurstone_probability/sign_flipped",
        "Phi((R2 - R1) / ...): the lower return wins",
        ("ndtr(d / (np.sqrt(2.0) * sigma))", "ndtr(-d / (np.sqrt(2.0) * sigma))"),
    ),
    _edit(
        "thurstone_probability/sigma_multiplies",
        "multiplies by sigma instead of dividing",
        ("d / (np.sqrt(2.0) * sigma)", "d * sigma / np.sqrt(2.0)"),
    ),
    _edit(
        "thurstone_probability/variance_for_std",
        "Phi((R1 - R2) / (sqrt(2) sigma^2)): the variance sigma^2 where the standard deviation "
        "sigma belongs",
        ("d / (np.sqrt(2.0) * sigma)", "d / (np.sqrt(2.0) * sigma**2)"),
    ),
]

FIT_REWARD = [
    _edit(
        "fit_reward_from_preferences/ridge_without_half",
        "the ridge term l2 ||theta||^2 instead of (l2/2) ||theta||^2: twice the shrinkage",
        ("+ 0.5 * l2 * (theta @ theta)", "+ l2 * (theta @ theta)"),
    ),
    _edit(
        "fit_reward_from_preferences/mean_not_sum",
        "[sum-returns] segment return = mean of the step rewards instead of their sum (M2-4.2)",
        (
            "features_1.sum(axis=1) - features_2.sum(axis=1)",
            "features_1.mean(axis=1) - features_2.mean(axis=1)",
        ),
    ),
    _edit(
        "fit_reward_from_preferences/labels_inverted",
        "z = beta (R2 - R1): fits the reward that prefers the rejected segments",
        ("z = beta * (X @ theta)", "z = -beta * (X @ theta)"),
    ),
    _edit(
        "fit_reward_from_preferences/no_ridge",
        "forgets the (l2/2)||theta||^2 term",
        (" + 0.5 * l2 * (theta @ theta)", ""),
    ),
    _full(
        "fit_reward_from_preferences/few_adam_steps",
        "[converge] 30 Adam steps: stops long before the minimiser",
        _adam_stopped_early(lr=0.05, steps=30),
    ),
    _full(
        "fit_reward_from_preferences/adam_not_converged",
        "[converge] 100 Adam steps of lr 0.01 from theta = 0: the right L, but the optimiser "
        "stops long before its minimiser",
        _adam_stopped_early(lr=0.01, steps=100),
    ),
    _full(
        "fit_reward_from_preferences/squared_error",
        "least squares on the probabilities, (sigmoid(z) - y)^2, instead of the log-loss",
        '''
def fit_reward_from_preferences(features_1, features_2, y, l2=1e-2, beta=1.0):
    """Linear reward weights ``theta`` ``(K,)`` minimising the mean BT loss (M2-4.4) + ridge."""
    X = torch.as_tensor(features_1.sum(axis=1) - features_2.sum(axis=1))
    y_t = torch.as_tensor(y, dtype=torch.float64)
    theta = torch.zeros(X.shape[1], dtype=torch.float64, requires_grad=True)
    opt = torch.optim.LBFGS([theta], lr=1.0, max_iter=200, tolerance_grad=1e-10,
                            tolerance_change=1e-14, line_search_fn="strong_wolfe")

    def closure():
        opt.zero_grad()
        p = torch.sigmoid(beta * (X @ theta))
        loss = ((p - y_t) ** 2).mean() + 0.5 * l2 * (theta @ theta)
        loss.backward()
        return loss

    opt.step(closure)
    return theta.detach().numpy().copy()
''',
    ),
]

SELECT_QUERIES = [
    _edit(
        "select_queries_by_disagreement/mean_not_variance",
        "ranks the candidates by the members' mean prediction instead of its variance",
        ("variance = p.var(axis=0)", "variance = p.mean(axis=0)"),
    ),
    _edit(
        "select_queries_by_disagreement/least_disputed",
        "[most-disputed-first] sorts ascending: returns the k pairs the members agree on most",
        ('np.argsort(-variance, kind="stable")', 'np.argsort(variance, kind="stable")'),
    ),
    _edit(
        "select_queries_by_disagreement/return_variance",
        "[variance-of-p] the variance of the return differences instead of the predicted probabilities",
        ("variance = p.var(axis=0)", "variance = (beta * gap).var(axis=0)"),
    ),
    _full(
        "select_queries_by_disagreement/first_member_only",
        "uncertainty of one model (P closest to 1/2 for member 0), no ensemble",
        '''
def select_queries_by_disagreement(thetas, features_1, features_2, k, beta=1.0):
    """Indices ``(k,)`` of the candidates with the largest variance over members of (M2-4.3)."""
    gap = (features_1.sum(axis=1) - features_2.sum(axis=1)) @ thetas[0]
    p = bt_probability(gap, np.zeros_like(gap), beta)
    return np.argsort(np.abs(p - 0.5), kind="stable")[:k]
''',
    ),
    _edit(
        "select_queries_by_disagreement/mean_not_sum",
        "segment return = mean over the steps instead of the sum (M2-4.2)",
        (
            "features_1.sum(axis=1) - features_2.sum(axis=1)",
            "features_1.mean(axis=1) - features_2.mean(axis=1)",
        ),
    ),
    _edit(
        "select_queries_by_disagreement/most_disputed_last",
        "[most-disputed-first] the right k pairs, but in increasing variance: the most disputed "
        "pair comes last",
        ('np.argsort(-variance, kind="stable")[:k]', 'np.argsort(variance, kind="stable")[-k:]'),
    ),
    _edit(
        "select_queries_by_disagreement/beta_ignored",
        "forgets beta in the members' predictions: p[m, n] = sigmoid(R1 - R2), always beta = 1",
        (
            "p = bt_probability(gap, np.zeros_like(gap), beta)",
            "p = bt_probability(gap, np.zeros_like(gap))",
        ),
    ),
]

QUESTIONS = [
    _full("q_iia/reversal", "answers a): a third item can reverse the order", 'answer_iia = "a"'),
    _full("q_iia/thurstone_opposite", "answers c): Thurstone and BT disagree", 'answer_iia = "c"'),
]

MUTANTS_PREFERENCES = [
    *BT_PROBABILITY,
    *BT_NLL,
    *DAVIDSON,
    *PLACKETT_LUCE,
    *THURSTONE,
    *FIT_REWARD,
    *SELECT_QUERIES,
    *QUESTIONS,
]

VARIANTS_PREFERENCES = [
    _full(
        "bt_probability/variant_expit",
        "scipy.special.expit of beta (R1 - R2)",
        '''
def bt_probability(returns_1, returns_2, beta=1.0):
    """Bradley-Terry ``P(first preferred) = sigmoid(beta (R1 - R2))`` (M2-3.1), shape ``(n,)``."""
    return scipy.special.expit(beta * (np.asarray(returns_1) - np.asarray(returns_2)))
''',
    ),
    _full(
        "bt_probability/variant_two_branches",
        "the two-branch stable sigmoid: exp(d) / (1 + exp(d)) for d < 0, 1 / (1 + exp(-d)) else",
        '''
def bt_probability(returns_1, returns_2, beta=1.0):
    """Bradley-Terry ``P(first preferred) = sigmoid(beta (R1 - R2))`` (M2-3.1), shape ``(n,)``."""
    d = beta * (np.asarray(returns_1, dtype=float) - np.asarray(returns_2, dtype=float))
    e = np.exp(-np.abs(d))  # never overflows
    return np.where(d >= 0, 1.0 / (1.0 + e), e / (1.0 + e))
''',
    ),
    _full(
        "bt_probability/variant_tanh",
        "sigmoid(d) = (1 + tanh(d / 2)) / 2",
        '''
def bt_probability(returns_1, returns_2, beta=1.0):
    """Bradley-Terry ``P(first preferred) = sigmoid(beta (R1 - R2))`` (M2-3.1), shape ``(n,)``."""
    return 0.5 * (1.0 + np.tanh(0.5 * beta * (np.asarray(returns_1) - np.asarray(returns_2))))
''',
    ),
    _full(
        "bt_nll/variant_log_expit",
        "scipy.special.log_expit for both log-probabilities",
        '''
def bt_nll(returns_1, returns_2, y, beta=1.0):
    """Mean Bradley-Terry negative log-likelihood of the labels ``y`` (M2-3.2), a float."""
    z = beta * (np.asarray(returns_1) - np.asarray(returns_2))
    ll = y * scipy.special.log_expit(z) + (1 - y) * scipy.special.log_expit(-z)
    return float(-ll.sum() / len(ll))
''',
    ),
    _full(
        "bt_nll/variant_softplus_by_hand",
        "softplus by hand, max(z, 0) + log1p(exp(-|z|)), and the identity log sigmoid(-z) = "
        "log sigmoid(z) - z",
        '''
def bt_nll(returns_1, returns_2, y, beta=1.0):
    """Mean Bradley-Terry negative log-likelihood of the labels ``y`` (M2-3.2), a float."""
    z = beta * (np.asarray(returns_1, dtype=float) - np.asarray(returns_2, dtype=float))
    log_sig = -(np.maximum(-z, 0) + np.log1p(np.exp(-np.abs(z))))  # log sigmoid(z)
    y = np.asarray(y, dtype=float)
    return float(np.mean(-(log_sig - (1 - y) * z)))
''',
    ),
    _full(
        "davidson_probabilities/variant_max_shift",
        "the lecture's formula in log space, shifted by the largest of the three log-terms",
        '''
def davidson_probabilities(returns_1, returns_2, nu, beta=1.0):
    """Davidson (M2-3.3): columns (first preferred, tie, second preferred), shape ``(n, 3)``."""
    a = beta * np.asarray(returns_1, dtype=float)
    b = beta * np.asarray(returns_2, dtype=float)
    m = np.maximum(a, b)  # >= (a + b) / 2 too
    w1, w2 = np.exp(a - m), np.exp(b - m)
    tie = nu * np.exp((a + b) / 2 - m)
    Z = w1 + w2 + tie
    return np.column_stack([w1 / Z, tie / Z, w2 / Z])
''',
    ),
    _full(
        "davidson_probabilities/variant_cosh",
        "divides by sqrt(s1 s2): Z = 2 cosh(d / 2) + nu, row by row in a loop",
        '''
def davidson_probabilities(returns_1, returns_2, nu, beta=1.0):
    """Davidson (M2-3.3): columns (first preferred, tie, second preferred), shape ``(n, 3)``."""
    out = np.zeros((len(returns_1), 3))
    for i, (r1, r2) in enumerate(zip(returns_1, returns_2)):
        h = 0.5 * beta * (r1 - r2)
        if abs(h) > 300:  # exp(h) alone would be fine up to ~700, be safe
            out[i] = [1.0, 0.0, 0.0] if h > 0 else [0.0, 0.0, 1.0]
            continue
        Z = 2 * np.cosh(h) + nu
        out[i] = [np.exp(h) / Z, nu / Z, np.exp(-h) / Z]
    return out
''',
    ),
    _full(
        "plackett_luce_log_likelihood/variant_loop_logsumexp",
        "a loop over the positions with scipy.special.logsumexp of the remaining items",
        '''
def plackett_luce_log_likelihood(log_scores, rankings):
    """Plackett-Luce log-likelihood (M2-3.4) of each ranking (rows best first), shape ``(n,)``."""
    rankings = np.asarray(rankings)
    x = np.asarray(log_scores, dtype=float)[rankings]
    total = np.zeros(len(rankings))
    for m in range(rankings.shape[1] - 1):  # the last factor is 1
        total += x[:, m] - scipy.special.logsumexp(x[:, m:], axis=1)
    return total
''',
    ),
    _full(
        "plackett_luce_log_likelihood/variant_per_ranking",
        "one ranking at a time, shifting by the maximum before exponentiating",
        '''
def plackett_luce_log_likelihood(log_scores, rankings):
    """Plackett-Luce log-likelihood (M2-3.4) of each ranking (rows best first), shape ``(n,)``."""
    out = []
    for row in rankings:
        t = np.array([log_scores[i] for i in row], dtype=float)
        ll = 0.0
        for m in range(len(t)):
            rest = t[m:]
            top = rest.max()
            ll += t[m] - (top + np.log(np.exp(rest - top).sum()))
        out.append(ll)
    return np.array(out)
''',
    ),
    _full(
        "thurstone_probability/variant_norm_cdf",
        "scipy.stats.norm.cdf with scale sqrt(2) sigma",
        '''
def thurstone_probability(returns_1, returns_2, sigma=1.0):
    """Thurstone case V ``Phi((R1 - R2) / (sqrt(2) sigma))`` (M2-3.6), shape ``(n,)``."""
    import scipy.stats

    return scipy.stats.norm.cdf(np.asarray(returns_1) - np.asarray(returns_2),
                                scale=np.sqrt(2) * sigma)
''',
    ),
    _full(
        "thurstone_probability/variant_erfc",
        "Phi(z) = erfc(-z / sqrt 2) / 2, i.e. erfc(-(R1 - R2) / (2 sigma)) / 2",
        '''
def thurstone_probability(returns_1, returns_2, sigma=1.0):
    """Thurstone case V ``Phi((R1 - R2) / (sqrt(2) sigma))`` (M2-3.6), shape ``(n,)``."""
    d = np.asarray(returns_1, dtype=float) - np.asarray(returns_2, dtype=float)
    return 0.5 * scipy.special.erfc(-d / (2.0 * sigma))
''',
    ),
    _full(
        "fit_reward_from_preferences/variant_scipy_bfgs",
        "numpy objective and gradient, minimised with scipy's BFGS (no torch)",
        '''
def fit_reward_from_preferences(features_1, features_2, y, l2=1e-2, beta=1.0):
    """Linear reward weights ``theta`` ``(K,)`` minimising the mean BT loss (M2-4.4) + ridge."""
    import scipy.optimize

    X = np.einsum("nlk->nk", features_1) - np.einsum("nlk->nk", features_2)
    y = np.asarray(y, dtype=float)

    def f(theta):
        z = beta * X @ theta
        loss = np.mean(y * np.logaddexp(0, -z) + (1 - y) * np.logaddexp(0, z))
        grad = beta * X.T @ (scipy.special.expit(z) - y) / len(y)
        return loss + 0.5 * l2 * theta @ theta, grad + l2 * theta

    res = scipy.optimize.minimize(f, np.zeros(X.shape[1]), jac=True, method="BFGS",
                                  options={"gtol": 1e-11, "maxiter": 1000})
    return res.x
''',
    ),
    _full(
        "fit_reward_from_preferences/variant_torch_newton",
        "Newton's method in torch with torch.autograd.functional.hessian and BCE-with-logits",
        '''
def fit_reward_from_preferences(features_1, features_2, y, l2=1e-2, beta=1.0):
    """Linear reward weights ``theta`` ``(K,)`` minimising the mean BT loss (M2-4.4) + ridge."""
    F1 = torch.tensor(features_1, dtype=torch.float64)
    F2 = torch.tensor(features_2, dtype=torch.float64)
    target = torch.tensor(y, dtype=torch.float64)

    def loss(theta):
        logits = beta * (torch.einsum("nlk,k->n", F1, theta) - torch.einsum("nlk,k->n", F2, theta))
        bce = torch.nn.functional.binary_cross_entropy_with_logits(logits, target)
        return bce + 0.5 * l2 * torch.dot(theta, theta)

    theta = torch.zeros(F1.shape[2], dtype=torch.float64)
    for _ in range(30):
        g = torch.autograd.functional.jacobian(loss, theta)
        H = torch.autograd.functional.hessian(loss, theta)
        theta = theta - torch.linalg.solve(H, g)
        if g.abs().max() < 1e-12:
            break
    return theta.numpy()
''',
    ),
    _full(
        "select_queries_by_disagreement/variant_std_loop",
        "a loop over members, the sample standard deviation (ddof=1: same order), argpartition",
        '''
def select_queries_by_disagreement(thetas, features_1, features_2, k, beta=1.0):
    """Indices ``(k,)`` of the candidates with the largest variance over members of (M2-4.3)."""
    R1 = features_1.sum(axis=1)  # (n, K)
    R2 = features_2.sum(axis=1)
    preds = np.array([bt_probability(R1 @ th, R2 @ th, beta) for th in thetas])  # (M, n)
    spread = preds.std(axis=0, ddof=1)
    top = np.argpartition(-spread, k - 1)[:k]
    return top[np.argsort(-spread[top])]
''',
    ),
    _full(
        "select_queries_by_disagreement/variant_expit_einsum",
        "einsum for all members at once, scipy's expit, sorted() on (variance, index) pairs",
        '''
def select_queries_by_disagreement(thetas, features_1, features_2, k, beta=1.0):
    """Indices ``(k,)`` of the candidates with the largest variance over members of (M2-4.3)."""
    gap = np.einsum("mk,nlk->mn", thetas, features_1 - features_2)  # (M, n)
    p = scipy.special.expit(beta * gap)
    var = ((p - p.mean(axis=0)) ** 2).mean(axis=0)
    order = sorted(range(len(var)), key=lambda i: (-var[i], i))
    return np.array(order[:k], dtype=int)
''',
    ),
    _full("q_iia/variant_upper_case", 'answers "D" (upper case)', 'answer_iia = "D"'),
]


# ---- 20_deep_irl.py ----------------------------------------------
DEEP_MAXENT_STEP = [
    _edit(
        "deep_maxent_irl_step/sign_flipped_upstream",
        "[upstream-sign] back-propagates +(mu_E - D): the optimiser then minimises the log-likelihood",
        (
            "r.backward(gradient=torch.as_tensor(-grad_r))",
            "r.backward(gradient=torch.as_tensor(grad_r))",
        ),
    ),
    _edit(
        "deep_maxent_irl_step/expert_and_policy_swapped",
        "swaps the expert's and the policy's visitation: grad_r = D - mu_E (and steps along it)",
        ("grad_r = mu_E - D_sa.sum(axis=1)  # (M2-1.4)", "grad_r = D_sa.sum(axis=1) - mu_E"),
    ),
    _full(
        "deep_maxent_irl_step/reward_as_parameter",
        "the step never reaches the network: theta comes back as it was before the update "
        "(the reward vector updated instead of back-propagating, or theta read before "
        "optimizer.step())",
        '''
def deep_maxent_irl_step(net, optimizer, features, P, rho0, mu_E, gamma, horizon=None):
    """One Deep MaxEnt IRL update (M2-1.4)-(M2-1.5); returns ``(grad_r, theta)`` as numpy arrays."""
    with torch.no_grad():
        r = net(torch.as_tensor(features, dtype=torch.float64))
    R = r.numpy().copy()
    _, _, pi = maxent.soft_value_iteration(P, R, gamma, horizon=horizon)
    D = maxent.state_action_visitation(P, pi, rho0, gamma=gamma, horizon=horizon).sum(axis=1)
    grad_r = mu_E - D
    R = R + 0.05 * grad_r  # a gradient step on the reward itself
    optimizer.zero_grad()
    optimizer.step()
    theta = torch.nn.utils.parameters_to_vector(net.parameters()).detach().numpy().copy()
    return grad_r, theta
''',
    ),
    _edit(
        "deep_maxent_irl_step/visitation_without_gamma",
        "[pass-gamma] runs the forward pass with gamma = 1 (undiscounted visitation against "
        "discounted mu_E)",
        (
            "maxent.state_action_visitation(P, pi, rho0, gamma=gamma, horizon=horizon)",
            "maxent.state_action_visitation(P, pi, rho0, 1.0, horizon=horizon)",
        ),
    ),
    _edit(
        "deep_maxent_irl_step/no_zero_grad",
        "no optimizer.zero_grad() before the backward pass: the gradient the "
        "parameters still hold from an earlier step is added to the new one",
        ("    optimizer.zero_grad()\n", ""),
    ),
]

GAIL_DISCRIMINATOR = [
    _edit(
        "gail_discriminator_step/labels_swapped",
        "[expert-label-1] trains D to recognise the policy: grad = (p_E + p_pi) D - p_pi",
        ("grad = (p_E + p_pi) * D - p_E  # (M2-2.3)", "grad = (p_E + p_pi) * D - p_pi"),
    ),
    _edit(
        "gail_discriminator_step/sigmoid_derivative_twice",
        "multiplies the gradient by D (1 - D) once more: the sigmoid's derivative applied twice "
        "(a quarter of the step at D = 1/2, none at large logits)",
        (
            "grad = (p_E + p_pi) * D - p_E  # (M2-2.3)",
            "grad = D * (1 - D) * ((p_E + p_pi) * D - p_E)",
        ),
    ),
    _edit(
        "gail_discriminator_step/not_normalised",
        "[normalise] uses the occupancies as given (masses 1/(1-gamma) or counts), without normalising",
        ("p_E = x_E / x_E.sum()  # normalised occupancies, each sums to 1", "p_E = x_E"),
        ("p_pi = x_pi / x_pi.sum()", "p_pi = x_pi"),
    ),
    _edit(
        "gail_discriminator_step/gradient_ascent",
        "steps uphill on the logistic loss: w + lr * grad",
        ("return logits - lr * grad", "return logits + lr * grad"),
    ),
    _edit(
        "gail_discriminator_step/unweighted_gradient",
        "drops the occupancy weights: grad = D - p_E / (p_E + p_pi) on every pair",
        (
            "grad = (p_E + p_pi) * D - p_E  # (M2-2.3)",
            "grad = D - p_E / np.maximum(p_E + p_pi, 1e-300)",
        ),
    ),
    _edit(
        "gail_discriminator_step/modifies_input",
        "updates the logits in place (the caller's array changes)",
        ("return logits - lr * grad", "logits -= lr * grad\n    return logits"),
    ),
]

GAIL_REWARD = [
    _edit(
        "gail_reward/log_d",
        "[not-log-d] returns log D (the non-saturating alternative) instead of -log(1 - D)",
        (
            "return np.logaddexp(0.0, logits)  # log(1 + e^w) = -log(1 - D)",
            "return -np.logaddexp(0.0, -logits)",
        ),
    ),
    _edit(
        "gail_reward/minus_log_d",
        "returns -log D, the cost of the opposite label convention",
        (
            "return np.logaddexp(0.0, logits)  # log(1 + e^w) = -log(1 - D)",
            "return np.logaddexp(0.0, -logits)",
        ),
    ),
    _edit(
        "gail_reward/unstable",
        "[stable-softplus] computes -log(1 - sigmoid(w)) literally: inf for w > 37",
        (
            "return np.logaddexp(0.0, logits)  # log(1 + e^w) = -log(1 - D)",
            "return -np.log(1.0 - 1.0 / (1.0 + np.exp(-logits)))",
        ),
    ),
]

QUESTIONS = [
    _full("q_gail/answer_b", 'answers "b" (GAIL recovers the reward)', 'answer_gail = "b"'),
    _full("q_gail/answer_d", 'answers "a" (KL instead of JS)', 'answer_gail = "a"'),
]

MUTANTS_DEEP_IRL = [*DEEP_MAXENT_STEP, *GAIL_DISCRIMINATOR, *GAIL_REWARD, *QUESTIONS]

VARIANTS_DEEP_IRL = [
    _full(
        "deep_maxent_irl_step/variant_surrogate_loss",
        "a surrogate loss -(r . grad_r) with grad_r detached; parameters collected by torch.cat",
        '''
def deep_maxent_irl_step(net, optimizer, features, P, rho0, mu_E, gamma, horizon=None):
    """One Deep MaxEnt IRL update (M2-1.4)-(M2-1.5); returns ``(grad_r, theta)`` as numpy arrays."""
    f = torch.from_numpy(np.array(features, dtype=np.float64))
    r = net(f)
    pi = maxent.soft_value_iteration(P, r.detach().numpy(), gamma, temperature=1.0,
                                     horizon=horizon)[2]
    D = maxent.state_action_visitation(P, pi, rho0, gamma=gamma, horizon=horizon)
    grad_r = np.asarray(mu_E) - D.sum(axis=-1)
    loss = -(r * torch.from_numpy(grad_r)).sum()  # d loss / d r = -grad_r
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()
    theta = torch.cat([p.detach().reshape(-1) for p in net.parameters()]).numpy()
    return grad_r.copy(), theta.copy()
''',
    ),
    _full(
        "deep_maxent_irl_step/variant_exact_occupancy",
        "the exact discounted occupancy (mdp.occupancy_measure) when horizon is None; "
        "torch.autograd.backward",
        '''
def deep_maxent_irl_step(net, optimizer, features, P, rho0, mu_E, gamma, horizon=None):
    """One Deep MaxEnt IRL update (M2-1.4)-(M2-1.5); returns ``(grad_r, theta)`` as numpy arrays."""
    r = net(torch.tensor(features))
    R = r.detach().clone().numpy()
    V, Q, pi = maxent.soft_value_iteration(P, R, gamma, horizon=horizon)
    if horizon is None:
        x = mdp.occupancy_measure(P, pi, rho0, gamma)
    else:
        x = maxent.state_action_visitation(P, pi, rho0, gamma=gamma, horizon=horizon)
    D = x @ np.ones(x.shape[1])
    grad_r = mu_E - D
    optimizer.zero_grad()
    torch.autograd.backward(r, grad_tensors=torch.tensor(D - mu_E))
    optimizer.step()
    with torch.no_grad():
        theta = torch.nn.utils.parameters_to_vector(net.parameters()).numpy().copy()
    return grad_r, theta
''',
    ),
    _full(
        "gail_discriminator_step/variant_tanh_sigmoid",
        "sigmoid via tanh, the gradient written as p_pi D - p_E (1 - D)",
        '''
def gail_discriminator_step(logits, x_E, x_pi, lr):
    """One logistic-regression step (M2-2.2)-(M2-2.3) on the discriminator's logits ``(S, A)``."""
    p_E = np.asarray(x_E, dtype=float) / np.sum(x_E)
    p_pi = np.asarray(x_pi, dtype=float) / np.sum(x_pi)
    D = 0.5 * (1.0 + np.tanh(0.5 * logits))
    return logits - lr * (p_pi * D - p_E * (1.0 - D))
''',
    ),
    _full(
        "gail_discriminator_step/variant_copy_then_update",
        "a copy updated in place, the sigmoid from exp of -|w| (never overflows)",
        '''
def gail_discriminator_step(logits, x_E, x_pi, lr):
    """One logistic-regression step (M2-2.2)-(M2-2.3) on the discriminator's logits ``(S, A)``."""
    w = np.array(logits, dtype=np.float64)
    e = np.exp(-np.abs(w))
    D = np.where(w >= 0, 1.0 / (1.0 + e), e / (1.0 + e))
    total_E, total_pi = x_E.sum(), x_pi.sum()
    w -= lr * ((x_E / total_E + x_pi / total_pi) * D - x_E / total_E)
    return w
''',
    ),
    _full(
        "gail_reward/variant_max_log1p",
        "max(w, 0) + log1p(exp(-|w|))",
        '''
def gail_reward(logits):
    """GAIL's reward proxy ``-log(1 - sigmoid(w))`` (M2-2.5), stable, shape ``(S, A)``."""
    w = np.asarray(logits, dtype=np.float64)
    return np.maximum(w, 0.0) + np.log1p(np.exp(-np.abs(w)))
''',
    ),
    _full(
        "gail_reward/variant_torch_softplus",
        "torch.nn.functional.softplus on a tensor, back to numpy",
        '''
def gail_reward(logits):
    """GAIL's reward proxy ``-log(1 - sigmoid(w))`` (M2-2.5), stable, shape ``(S, A)``."""
    w = torch.as_tensor(np.asarray(logits, dtype=np.float64))
    return torch.nn.functional.softplus(w).numpy()
''',
    ),
    _full("q_gail/variant_upper_case", 'answers "C" (upper case)', 'answer_gail = "C"'),
]


MUTANTS = [*MUTANTS_PREFERENCES, *MUTANTS_DEEP_IRL]
VARIANTS = [*VARIANTS_PREFERENCES, *VARIANTS_DEEP_IRL]

#: Sample students of the main job: a reference, a blank, and three with two or
#: three mistakes each (in different exercises).
SAMPLES = {
    "ref_alice": [],
    "blank_bob": None,
    # takes the log of the sigmoid (infinite at 1e3), and ignores ties
    "carol": ["bt_nll/naive_log_of_sigmoid", "davidson_probabilities/ties_ignored"],
    # normalises over all items, averages segment rewards, swaps the discriminator labels
    "dave": [
        "plackett_luce_log_likelihood/all_items_denominator",
        "fit_reward_from_preferences/mean_not_sum",
        "gail_discriminator_step/labels_swapped",
    ],
    # ranks queries by the mean, flips the Deep MaxEnt gradient, picks the wrong IIA answer
    "erin": [
        "select_queries_by_disagreement/mean_not_variance",
        "deep_maxent_irl_step/sign_flipped_upstream",
        "q_iia/reversal",
    ],
}


# ---- exercise 11 (advanced): the T-REX ranking loss (M3x-1.1), (M3x-1.2) ----------------
TREX = [
    _edit(
        "trex_loss/order_swapped",
        "[order] charges softplus(J_better - J_worse): the ranking is fitted the wrong way round, "
        "so the worse trajectory is the one rewarded",
        ("np.logaddexp(0.0, J[worse] - J[better])", "np.logaddexp(0.0, J[better] - J[worse])"),
    ),
    _full(
        "trex_loss/naive_ratio_overflow",
        "[stable] computes -log(exp J_better / (exp J_worse + exp J_better)) literally: the "
        "exponentials overflow (inf / inf = nan) once predicted returns reach about 700",
        '''
def trex_loss(theta, phi_s, states, ranks):
    """T-REX loss (M3x-1.2) of the reward ``phi_s @ theta`` on ranked trajectories, a float."""
    J = np.asarray(phi_s)[states].sum(axis=1) @ np.asarray(theta)
    ranks = np.asarray(ranks)
    worse, better = np.nonzero(ranks[:, None] < ranks[None, :])
    e_w, e_b = np.exp(J[worse]), np.exp(J[better])
    return float(-np.mean(np.log(e_b / (e_w + e_b))))
''',
    ),
    _edit(
        "trex_loss/naive_softplus",
        "[stable] np.log(1 + np.exp(J_worse - J_better)): exp overflows to inf once a pair is "
        "misranked by more than about 710",
        (
            "np.logaddexp(0.0, J[worse] - J[better])",
            "np.log(1.0 + np.exp(J[worse] - J[better]))",
        ),
    ),
    _edit(
        "trex_loss/counts_averaged",
        "[counts] averages the features over the steps instead of summing them, so every "
        "predicted return is divided by the trajectory length T",
        (".sum(axis=1)  # (N, T, K) -> (N, K) counts", ".mean(axis=1)"),
    ),
    _edit(
        "trex_loss/sum_over_pairs",
        "[mean] sums the pair losses instead of averaging them over the ranked pairs",
        ("return float(np.mean(np.logaddexp(", "return float(np.sum(np.logaddexp("),
    ),
    _edit(
        "trex_loss/ties_as_pairs",
        "[ties] pairs trajectories of equal rank too (ranks[i] <= ranks[j], i != j), so each "
        "tie adds softplus(J_i - J_j) + softplus(J_j - J_i) to the loss",
        (
            "np.nonzero(ranks[:, None] < ranks[None, :])",
            "np.nonzero((ranks[:, None] <= ranks[None, :]) & ~np.eye(len(ranks), dtype=bool))",
        ),
    ),
    _edit(
        "trex_loss/self_pairs_and_ties",
        "[ties] pairs with ranks[i] <= ranks[j]: every trajectory is also paired with itself "
        "(softplus(0) = log 2 each) and the ties in both orders",
        ("ranks[:, None] < ranks[None, :]", "ranks[:, None] <= ranks[None, :]"),
    ),
]

VARIANTS_TREX = [
    _full(
        "trex_loss/variant_own_bt_nll",
        "the student's own bt_nll (exercise 2) on the predicted returns, every label 1",
        '''
def trex_loss(theta, phi_s, states, ranks):
    """T-REX loss (M3x-1.2) of the reward ``phi_s @ theta`` on ranked trajectories, a float."""
    J = np.einsum("ntk,k->n", phi_s[states], theta)  # (N,) predicted returns
    ranks = np.asarray(ranks)
    worse, better = np.nonzero(ranks[:, None] < ranks[None, :])
    return bt_nll(J[better], J[worse], np.ones(len(worse)))  # "better preferred" every time
''',
    ),
    _full(
        "trex_loss/variant_loop_log_expit",
        "a loop over all pairs (i, j), counts by np.add.at, -log_expit of the margin",
        '''
def trex_loss(theta, phi_s, states, ranks):
    """T-REX loss (M3x-1.2) of the reward ``phi_s @ theta`` on ranked trajectories, a float."""
    N, T = states.shape
    F = np.zeros((N, phi_s.shape[1]))
    for t in range(T):
        np.add.at(F, np.arange(N), phi_s[states[:, t]])
    J = F @ theta
    terms = [-scipy.special.log_expit(J[j] - J[i])
             for i in range(N) for j in range(N) if ranks[i] < ranks[j]]
    return float(np.mean(terms))
''',
    ),
    _full(
        "trex_loss/variant_sorted_itertools",
        "pairs from itertools.combinations of the trajectories, the stable softplus by hand",
        '''
def trex_loss(theta, phi_s, states, ranks):
    """T-REX loss (M3x-1.2) of the reward ``phi_s @ theta`` on ranked trajectories, a float."""
    J = (phi_s @ theta)[states].sum(axis=1)  # reward per state first, then the sum over t
    total, count = 0.0, 0
    for i, j in itertools.combinations(range(len(J)), 2):
        if ranks[i] == ranks[j]:
            continue
        w, b = (i, j) if ranks[i] < ranks[j] else (j, i)
        x = J[w] - J[b]
        total += max(x, 0.0) + np.log1p(np.exp(-abs(x)))  # softplus(x), stable
        count += 1
    return float(total / count)
''',
    ),
]

MUTANTS += TREX
VARIANTS += VARIANTS_TREX
