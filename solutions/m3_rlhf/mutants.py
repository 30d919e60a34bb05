"""Mutant catalogue of assignment M3 (RLHF): plausible mistakes, correct variants, sample students.

Built with :class:`autograder.qa.mutants.CatalogueBuilder` like M1's (see its docstring);
``tests/test_assignments.py`` grades every entry. A mutant tagged ``[tag]`` makes the
mistake that the exercise header's "Watch out" item ``[tag]`` names, and fails the
visible case labelled with that tag.
"""

from pathlib import Path

from autograder.qa.mutants import CatalogueBuilder

_build = CatalogueBuilder(Path(__file__).with_name("m3_rlhf.py"))
_edit, _full = _build.edit, _build.full


# ---- exercise 1: expected information gain ---------------------------------------------
EIG = [
    _edit(
        "expected_information_gain/uncertainty_only",
        "[not-just-uncertainty] returns H(mean p), the posterior's uncertainty about the answer",
        ("return entropy(weights @ p) - weights @ entropy(p)", "return entropy(weights @ p)"),
    ),
    _edit(
        "expected_information_gain/plain_mean",
        "[weights] averages over particles with a plain mean instead of the weights",
        (
            "return entropy(weights @ p) - weights @ entropy(p)",
            "return entropy(p.mean(axis=0)) - entropy(p).mean(axis=0)",
        ),
    ),
    _edit(
        "expected_information_gain/no_beta",
        "[beta] forgets beta: p = sigmoid(w . psi)",
        ("scipy.special.expit(beta * (W @ candidates.T))", "scipy.special.expit(W @ candidates.T)"),
    ),
    _edit(
        "expected_information_gain/nan_entropy",
        "[zero-log-zero] writes the entropy with np.log: NaN when p is exactly 0 or 1",
        (
            "return scipy.special.entr(q) + scipy.special.entr(1.0 - q)",
            "return -(q * np.log(q) + (1.0 - q) * np.log(1.0 - q))",
        ),
    ),
    _edit(
        "expected_information_gain/volume_removal",
        "returns the volume-removal score min(E p, 1 - E p) instead of the information gain",
        (
            "return entropy(weights @ p) - weights @ entropy(p)",
            "return np.minimum(weights @ p, 1.0 - weights @ p)",
        ),
    ),
    _edit(
        "expected_information_gain/entropy_in_bits",
        "measures the entropies in bits (log base 2) instead of nats",
        (
            "return scipy.special.entr(q) + scipy.special.entr(1.0 - q)",
            "return (scipy.special.entr(q) + scipy.special.entr(1.0 - q)) / np.log(2)",
        ),
    ),
]

VARIANTS_EIG = [
    _full(
        "expected_information_gain/variant_log_space",
        "entropies from log-probabilities (np.logaddexp), no scipy.special.entr",
        '''
def expected_information_gain(W, weights, candidates, beta):
    """Expected information gain (M3-1.3) of each candidate ``(n, d)``: shape ``(n,)``, nats."""
    z = beta * W @ candidates.T
    log_p, log_q = -np.logaddexp(0, -z), -np.logaddexp(0, z)  # log p, log (1 - p)
    p = np.exp(log_p)
    h_each = -(p * log_p + (1 - p) * log_q)
    pbar = np.clip(weights @ p, 0.0, 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        h_mean = -(np.where(pbar > 0, pbar * np.log(pbar), 0.0)
                   + np.where(pbar < 1, (1 - pbar) * np.log1p(-pbar), 0.0))
    return h_mean - weights @ h_each
''',
    ),
    _full(
        "expected_information_gain/variant_loop",
        "a loop over candidates with an explicit masked binary entropy",
        '''
def expected_information_gain(W, weights, candidates, beta):
    """Expected information gain (M3-1.3) of each candidate ``(n, d)``: shape ``(n,)``, nats."""
    def H(q):
        q = np.atleast_1d(np.asarray(q, dtype=float))
        out = np.zeros_like(q)
        inner = (q > 0) & (q < 1)
        out[inner] = -(q[inner] * np.log(q[inner]) + (1 - q[inner]) * np.log(1 - q[inner]))
        return out

    gains = []
    for psi in candidates:
        p = 1.0 / (1.0 + np.exp(-beta * (W @ psi)))
        gains.append(H(np.dot(weights, p))[0] - np.dot(weights, H(p)))
    return np.array(gains)
''',
    ),
]

# ---- exercise 2: the KL closed form ---------------------------------------------------
KL_OPT = [
    _edit(
        "kl_regularized_optimum/no_beta",
        "[beta] forgets to divide the reward by beta",
        ("z = np.log(pi_ref) + r / beta", "z = np.log(pi_ref) + r"),
    ),
    _edit(
        "kl_regularized_optimum/times_beta",
        "multiplies the reward by beta instead of dividing",
        ("z = np.log(pi_ref) + r / beta", "z = np.log(pi_ref) + r * beta"),
    ),
    _edit(
        "kl_regularized_optimum/no_pi_ref",
        "[pi-ref] leaves pi_ref out: softmax(r / beta)",
        ("z = np.log(pi_ref) + r / beta", "z = r / beta"),
    ),
    _edit(
        "kl_regularized_optimum/normalise_over_prompts",
        "[per-prompt] normalises over the prompts (axis 0) instead of the responses",
        ("return p / p.sum(axis=1, keepdims=True)", "return p / p.sum(axis=0, keepdims=True)"),
    ),
    _edit(
        "kl_regularized_optimum/overflow",
        "[stable] exponentiates without subtracting the row maximum: overflow for small beta",
        ("    z = z - z.max(axis=1, keepdims=True)\n", ""),
    ),
]

VARIANTS_KL_OPT = [
    _full(
        "kl_regularized_optimum/variant_softmax",
        "scipy.special.softmax over axis 1",
        '''
def kl_regularized_optimum(pi_ref, r, beta):
    """The maximiser (M3-3.1) of the KL-regularised objective (M3-2.2), shape ``(X, Y)``."""
    return scipy.special.softmax(np.log(pi_ref) + r / beta, axis=1)
''',
    ),
    _full(
        "kl_regularized_optimum/variant_logsumexp_loop",
        "one prompt at a time, logsumexp",
        '''
def kl_regularized_optimum(pi_ref, r, beta):
    """The maximiser (M3-3.1) of the KL-regularised objective (M3-2.2), shape ``(X, Y)``."""
    out = np.empty_like(np.asarray(r, dtype=float))
    for x in range(out.shape[0]):
        logits = np.log(pi_ref[x]) + r[x] / beta
        out[x] = np.exp(logits - scipy.special.logsumexp(logits))
    return out
''',
    ),
]

# ---- exercise 3: DPO's implicit reward -------------------------------------------------
IMPLICIT = [
    _edit(
        "dpo_implicit_reward/no_beta",
        "[beta] forgets beta",
        ("return beta * (np.asarray", "return 1.0 * (np.asarray"),
    ),
    _edit(
        "dpo_implicit_reward/no_reference",
        "[ratio] leaves pi_ref out: beta log pi",
        ("- np.asarray(ref_logp, dtype=float))", "- 0.0)"),
    ),
    _edit(
        "dpo_implicit_reward/reversed_ratio",
        "[ratio] takes the ratio the wrong way round",
        (
            "return beta * (np.asarray(logp, dtype=float) - np.asarray(ref_logp, dtype=float))",
            "return beta * (np.asarray(ref_logp, dtype=float) - np.asarray(logp, dtype=float))",
        ),
    ),
    _edit(
        "dpo_implicit_reward/divides_beta",
        "divides by beta",
        ("return beta * (np.asarray", "return (1.0 / beta) * (np.asarray"),
    ),
]

VARIANTS_IMPLICIT = [
    _full(
        "dpo_implicit_reward/variant_ufuncs",
        "np.multiply and np.subtract",
        '''
def dpo_implicit_reward(logp, ref_logp, beta):
    """DPO's implicit reward (M3-4.2) ``beta (logp - ref_logp)``, the shape of ``logp``."""
    return np.multiply(beta, np.subtract(logp, ref_logp))
''',
    ),
    _full(
        "dpo_implicit_reward/variant_log_of_ratio",
        "beta log(pi / pi_ref) from probabilities",
        '''
def dpo_implicit_reward(logp, ref_logp, beta):
    """DPO's implicit reward (M3-4.2) ``beta (logp - ref_logp)``, the shape of ``logp``."""
    logp, ref_logp = np.asarray(logp, dtype=float), np.asarray(ref_logp, dtype=float)
    return beta * logp - beta * ref_logp
''',
    ),
]

# ---- exercise 4: the DPO loss ------------------------------------------------------------
DPO = [
    _full(
        "dpo_loss/sigmoid_not_log_sigmoid",
        "[log-sigmoid] uses 1 - sigmoid(m) instead of -log sigmoid(m)",
        '''
def dpo_loss(logp_chosen, logp_rejected, ref_chosen, ref_rejected, beta):
    """DPO loss (M3-4.1) ``(L, dL/dlogp_chosen (B,), dL/dlogp_rejected (B,))``."""
    margin = beta * ((logp_chosen - ref_chosen) - (logp_rejected - ref_rejected))
    s = scipy.special.expit(margin)
    g = -s * (1 - s) * beta / margin.size
    return float(np.mean(1 - s)), g, -g
''',
    ),
    _full(
        "dpo_loss/swapped",
        "[chosen-rejected] swaps chosen and rejected in the margin",
        '''
def dpo_loss(logp_chosen, logp_rejected, ref_chosen, ref_rejected, beta):
    """DPO loss (M3-4.1) ``(L, dL/dlogp_chosen (B,), dL/dlogp_rejected (B,))``."""
    margin = beta * ((logp_rejected - ref_rejected) - (logp_chosen - ref_chosen))
    g = scipy.special.expit(-margin) * beta / margin.size
    return float(np.mean(np.logaddexp(0.0, -margin))), g, -g
''',
    ),
    _edit(
        "dpo_loss/log_of_sigmoid",
        "[stable] computes np.log(expit(m)): inf for margins of -1e4",
        (
            "loss = float(np.mean(np.logaddexp(0.0, -margin)))",
            "loss = float(np.mean(-np.log(scipy.special.expit(margin))))",
        ),
    ),
    _edit(
        "dpo_loss/no_reference",
        "[ref] leaves the reference log-probabilities out",
        (
            "margin = beta * ((logp_chosen - ref_chosen) - (logp_rejected - ref_rejected))",
            "margin = beta * (logp_chosen - logp_rejected)",
        ),
    ),
    _edit(
        "dpo_loss/sum_not_mean",
        "[mean] sums over the batch instead of averaging",
        (
            "loss = float(np.mean(np.logaddexp(0.0, -margin)))",
            "loss = float(np.sum(np.logaddexp(0.0, -margin)))",
        ),
        ("* beta / margin.size", "* beta"),
    ),
    _edit(
        "dpo_loss/no_beta",
        "forgets beta in the margin (and in the gradient)",
        ("margin = beta * ((logp_chosen", "margin = 1.0 * ((logp_chosen"),
        ("* beta / margin.size", "/ margin.size"),
    ),
]

VARIANTS_DPO = [
    _full(
        "dpo_loss/variant_own_implicit_reward",
        "builds the margin from the student's own dpo_implicit_reward (exercise 3)",
        '''
def dpo_loss(logp_chosen, logp_rejected, ref_chosen, ref_rejected, beta):
    """DPO loss (M3-4.1) ``(L, dL/dlogp_chosen (B,), dL/dlogp_rejected (B,))``."""
    margin = (dpo_implicit_reward(logp_chosen, ref_chosen, beta)
              - dpo_implicit_reward(logp_rejected, ref_rejected, beta))
    B = len(margin)
    loss = -np.mean(scipy.special.log_expit(margin))
    weight = scipy.special.expit(-margin)  # how wrong the implicit reward model is
    return float(loss), -beta * weight / B, beta * weight / B
''',
    ),
    _full(
        "dpo_loss/variant_torch_autograd",
        "torch autograd on -logsigmoid",
        '''
def dpo_loss(logp_chosen, logp_rejected, ref_chosen, ref_rejected, beta):
    """DPO loss (M3-4.1) ``(L, dL/dlogp_chosen (B,), dL/dlogp_rejected (B,))``."""
    lc = torch.tensor(logp_chosen, dtype=torch.float64, requires_grad=True)
    lr = torch.tensor(logp_rejected, dtype=torch.float64, requires_grad=True)
    rc, rr = torch.tensor(ref_chosen), torch.tensor(ref_rejected)
    loss = -torch.nn.functional.logsigmoid(beta * ((lc - rc) - (lr - rr))).mean()
    loss.backward()
    return float(loss.detach()), lc.grad.numpy(), lr.grad.numpy()
''',
    ),
]

# ---- exercise 5: the IPO loss -------------------------------------------------------------
IPO = [
    _edit(
        "ipo_loss/target_one_over_beta",
        "[target] takes the target as 1 / beta",
        ("diff = h - 1.0 / (2.0 * beta)", "diff = h - 1.0 / beta"),
    ),
    _edit(
        "ipo_loss/target_beta_over_two",
        "[target] writes the target as 1.0 / 2.0 * beta, which Python reads as beta / 2, "
        "not 1 / (2 beta)",
        ("diff = h - 1.0 / (2.0 * beta)", "diff = h - 1.0 / 2.0 * beta"),
    ),
    _full(
        "ipo_loss/absolute_error",
        "[square] an absolute instead of a squared error",
        '''
def ipo_loss(logp_chosen, logp_rejected, ref_chosen, ref_rejected, beta):
    """IPO loss (M3-4.3) ``(L, dL/dlogp_chosen (B,), dL/dlogp_rejected (B,))``."""
    h = (logp_chosen - ref_chosen) - (logp_rejected - ref_rejected)
    diff = h - 1.0 / (2.0 * beta)
    g = np.sign(diff) / h.size
    return float(np.mean(np.abs(diff))), g, -g
''',
    ),
    _edit(
        "ipo_loss/beta_in_margin",
        "[no-beta-in-h] multiplies the margin by beta as in DPO",
        (
            "h = (logp_chosen - ref_chosen) - (logp_rejected - ref_rejected)  # (B,)",
            "h = beta * ((logp_chosen - ref_chosen) - (logp_rejected - ref_rejected))",
        ),
        ("g = 2.0 * diff / h.size", "g = 2.0 * beta * diff / h.size"),
    ),
    _edit(
        "ipo_loss/gradient_without_two",
        "drops the factor 2 of the squared error's derivative",
        ("g = 2.0 * diff / h.size", "g = diff / h.size"),
    ),
]

VARIANTS_IPO = [
    _full(
        "ipo_loss/variant_torch",
        "torch autograd",
        '''
def ipo_loss(logp_chosen, logp_rejected, ref_chosen, ref_rejected, beta):
    """IPO loss (M3-4.3) ``(L, dL/dlogp_chosen (B,), dL/dlogp_rejected (B,))``."""
    lc = torch.tensor(logp_chosen, dtype=torch.float64, requires_grad=True)
    lr = torch.tensor(logp_rejected, dtype=torch.float64, requires_grad=True)
    h = (lc - torch.tensor(ref_chosen)) - (lr - torch.tensor(ref_rejected))
    loss = ((h - 0.5 / beta) ** 2).mean()
    loss.backward()
    return loss.item(), lc.grad.numpy(), lr.grad.numpy()
''',
    ),
    _full(
        "ipo_loss/variant_expanded",
        "log-ratios first, np.average",
        '''
def ipo_loss(logp_chosen, logp_rejected, ref_chosen, ref_rejected, beta):
    """IPO loss (M3-4.3) ``(L, dL/dlogp_chosen (B,), dL/dlogp_rejected (B,))``."""
    ratio_w = np.subtract(logp_chosen, ref_chosen)
    ratio_l = np.subtract(logp_rejected, ref_rejected)
    residual = ratio_w - ratio_l - 0.5 / beta
    n = len(residual)
    return float(np.average(residual * residual)), 2 * residual / n, -2 * residual / n
''',
    ),
]

# ---- exercise 6: the KTO loss -------------------------------------------------------------
KTO = [
    _full(
        "kto_loss/reference_point_not_detached",
        "[detach] lets the gradient flow through the reference point z0",
        '''
def kto_loss(logp, ref_logp, desirable, kl_logp, kl_ref_logp, beta, lambda_d, lambda_u):
    """KTO loss (M3-4.4) ``(L, dL/dlogp (B,), dL/dkl_logp (B',))``; ``z0`` is detached."""
    raw = float(np.mean(kl_logp - kl_ref_logp))
    z0 = max(0.0, raw)
    h = logp - ref_logp
    sign = np.where(desirable, 1.0, -1.0)
    lam = np.where(desirable, lambda_d, lambda_u)
    s = scipy.special.expit(sign * beta * (h - z0))
    dv = lam * s * (1 - s) * sign * beta / h.size  # d mean(v) / d h_b
    grad_kl = np.full(np.shape(kl_logp), dv.sum() / np.size(kl_logp) if raw > 0 else 0.0)
    return float(np.mean(lam - lam * s)), -dv, grad_kl
''',
    ),
    _edit(
        "kto_loss/no_clamp",
        "[clamp] does not clamp the reference point at 0",
        (
            "z0 = max(0.0, float(np.mean(kl_logp - kl_ref_logp)))",
            "z0 = float(np.mean(kl_logp - kl_ref_logp))",
        ),
    ),
    _edit(
        "kto_loss/labels_swapped",
        "[labels] rewards undesirable responses and penalises desirable ones",
        ("sign = np.where(desirable, 1.0, -1.0)", "sign = np.where(desirable, -1.0, 1.0)"),
    ),
    _edit(
        "kto_loss/undesirable_as_desirable",
        "[labels] scores every response with sigmoid(beta (h - z0)), the undesirable ones too "
        "(right only when every response is desirable)",
        ("sign = np.where(desirable, 1.0, -1.0)", "sign = np.ones(np.shape(logp))"),
    ),
    _edit(
        "kto_loss/lambda_only_in_v",
        "[weights] uses lambda_y in v but 1 in front: mean(1 - v)",
        ("loss = float(np.mean(lam - lam * s))", "loss = float(np.mean(1.0 - lam * s))"),
    ),
]

VARIANTS_KTO = [
    _full(
        "kto_loss/variant_torch_detached",
        "torch autograd with z0.detach()",
        '''
def kto_loss(logp, ref_logp, desirable, kl_logp, kl_ref_logp, beta, lambda_d, lambda_u):
    """KTO loss (M3-4.4) ``(L, dL/dlogp (B,), dL/dkl_logp (B',))``; ``z0`` is detached."""
    lp = torch.tensor(logp, dtype=torch.float64, requires_grad=True)
    kl = torch.tensor(kl_logp, dtype=torch.float64, requires_grad=True)
    z0 = (kl - torch.tensor(kl_ref_logp)).mean().clamp(min=0).detach()
    h = lp - torch.tensor(ref_logp)
    good = torch.tensor(np.asarray(desirable, dtype=bool))
    v = torch.where(good, lambda_d * torch.sigmoid(beta * (h - z0)),
                    lambda_u * torch.sigmoid(beta * (z0 - h)))
    lam = torch.where(good, torch.tensor(float(lambda_d)), torch.tensor(float(lambda_u)))
    loss = (lam - v).mean()
    loss.backward()
    g_kl = np.zeros(len(kl_logp)) if kl.grad is None else kl.grad.numpy()
    return loss.item(), lp.grad.numpy(), g_kl
''',
    ),
    _full(
        "kto_loss/variant_loop",
        "one example at a time",
        '''
def kto_loss(logp, ref_logp, desirable, kl_logp, kl_ref_logp, beta, lambda_d, lambda_u):
    """KTO loss (M3-4.4) ``(L, dL/dlogp (B,), dL/dkl_logp (B',))``; ``z0`` is detached."""
    z0 = np.mean(np.asarray(kl_logp) - np.asarray(kl_ref_logp))
    z0 = z0 if z0 > 0 else 0.0
    B = len(logp)
    total, grad = 0.0, np.zeros(B)
    for b in range(B):
        h = logp[b] - ref_logp[b]
        if desirable[b]:
            s = 1 / (1 + np.exp(-beta * (h - z0)))
            total += lambda_d * (1 - s)
            grad[b] = -lambda_d * s * (1 - s) * beta / B
        else:
            s = 1 / (1 + np.exp(-beta * (z0 - h)))
            total += lambda_u * (1 - s)
            grad[b] = lambda_u * s * (1 - s) * beta / B
    return total / B, grad, np.zeros(len(kl_logp))
''',
    ),
]

# ---- exercise 7: the reward model -----------------------------------------------------------
REWARD = [
    _edit(
        "reward_model_weights/swapped",
        "[chosen-rejected] uses F_rejected - F_chosen",
        ("D = F_chosen - F_rejected  # (n, K)", "D = F_rejected - F_chosen"),
    ),
    _edit(
        "reward_model_weights/no_ridge",
        "[ridge] drops the ridge term (and its gradient)",
        (
            "loss = np.mean(np.logaddexp(0.0, -m)) + 0.5 * l2 * w @ w",
            "loss = np.mean(np.logaddexp(0.0, -m))",
        ),
        (
            "grad = -(scipy.special.expit(-m) @ D) / n + l2 * w",
            "grad = -(scipy.special.expit(-m) @ D) / n",
        ),
    ),
    _edit(
        "reward_model_weights/ridge_missing_in_gradient",
        "[ridge] keeps (l2 / 2) ||w||^2 in the loss but leaves l2 w out of the gradient handed to "
        "the optimiser: its line search stops away from the minimiser",
        (
            "grad = -(scipy.special.expit(-m) @ D) / n + l2 * w",
            "grad = -(scipy.special.expit(-m) @ D) / n",
        ),
    ),
    _edit(
        "reward_model_weights/ridge_without_half",
        "[ridge] writes the ridge as l2 ||w||^2 (gradient 2 l2 w) instead of (l2 / 2) ||w||^2: "
        "the ridge term is counted twice",
        ("+ 0.5 * l2 * w @ w", "+ l2 * w @ w"),
        ("/ n + l2 * w\n", "/ n + 2 * l2 * w\n"),
    ),
    _edit(
        "reward_model_weights/sum_not_mean",
        "[mean] sums the log-likelihood over the pairs",
        (
            "loss = np.mean(np.logaddexp(0.0, -m)) + 0.5 * l2 * w @ w",
            "loss = np.sum(np.logaddexp(0.0, -m)) + 0.5 * l2 * w @ w",
        ),
        (
            "grad = -(scipy.special.expit(-m) @ D) / n + l2 * w",
            "grad = -(scipy.special.expit(-m) @ D) + l2 * w",
        ),
    ),
    _full(
        "reward_model_weights/five_gradient_steps",
        "[converge] takes five gradient steps of size 0.5 instead of optimising",
        '''
def reward_model_weights(F_chosen, F_rejected, l2):
    """Linear Bradley-Terry reward model (M3-2.1): the minimiser ``w (K,)`` of the ridge loss."""
    D = F_chosen - F_rejected
    w = np.zeros(D.shape[1])
    for _ in range(5):
        w -= 0.5 * (-(scipy.special.expit(-(D @ w)) @ D) / D.shape[0] + l2 * w)
    return w
''',
    ),
]

VARIANTS_REWARD = [
    _full(
        "reward_model_weights/variant_newton",
        "Newton's method on the convex loss",
        '''
def reward_model_weights(F_chosen, F_rejected, l2):
    """Linear Bradley-Terry reward model (M3-2.1): the minimiser ``w (K,)`` of the ridge loss."""
    D = F_chosen - F_rejected
    n, K = D.shape
    w = np.zeros(K)
    for _ in range(100):
        p = scipy.special.expit(D @ w)
        grad = -((1 - p) @ D) / n + l2 * w
        H = (D * (p * (1 - p))[:, None]).T @ D / n + l2 * np.eye(K)
        step = np.linalg.solve(H, grad)
        w = w - step
        if np.abs(step).max() < 1e-14:
            break
    return w
''',
    ),
    _full(
        "reward_model_weights/variant_bfgs_loglik",
        "scipy BFGS on the log-likelihood written with log_expit",
        '''
def reward_model_weights(F_chosen, F_rejected, l2):
    """Linear Bradley-Terry reward model (M3-2.1): the minimiser ``w (K,)`` of the ridge loss."""
    D = np.asarray(F_chosen) - np.asarray(F_rejected)

    def f(w):
        return -np.mean(scipy.special.log_expit(D @ w)) + l2 / 2 * np.sum(w ** 2)

    def g(w):
        return -D.T @ scipy.special.expit(-(D @ w)) / len(D) + l2 * w

    return scipy.optimize.minimize(f, np.zeros(D.shape[1]), jac=g, method="BFGS",
                                   options={"gtol": 1e-12, "maxiter": 10_000}).x
''',
    ),
    _full(
        "reward_model_weights/variant_default_tolerance",
        "scipy.optimize.minimize at its default settings (BFGS, gtol 1e-5, numerical gradient)",
        '''
def reward_model_weights(F_chosen, F_rejected, l2):
    """Linear Bradley-Terry reward model (M3-2.1): the minimiser ``w (K,)`` of the ridge loss."""
    D = F_chosen - F_rejected

    def L(w):
        return np.mean(np.logaddexp(0.0, -(D @ w))) + 0.5 * l2 * w @ w

    return scipy.optimize.minimize(L, np.zeros(D.shape[1])).x
''',
    ),
    _full(
        "reward_model_weights/variant_lbfgsb_default",
        "L-BFGS-B at its default tolerances with the analytic gradient",
        '''
def reward_model_weights(F_chosen, F_rejected, l2):
    """Linear Bradley-Terry reward model (M3-2.1): the minimiser ``w (K,)`` of the ridge loss."""
    D = F_chosen - F_rejected

    def L(w):
        m = D @ w
        grad = -(scipy.special.expit(-m) @ D) / len(D) + l2 * w
        return np.mean(np.logaddexp(0.0, -m)) + 0.5 * l2 * w @ w, grad

    return scipy.optimize.minimize(L, np.zeros(D.shape[1]), jac=True, method="L-BFGS-B").x
''',
    ),
]

# ---- exercise 8: the KL-shaped reward ------------------------------------------------------
SHAPED = [
    _edit(
        "kl_shaped_reward/ratio_flipped",
        "[reverse-kl] uses log pi_ref - log pi (a KL bonus)",
        ("return r - beta * (log_pi - log_pi_ref)", "return r - beta * (log_pi_ref - log_pi)"),
    ),
    _edit(
        "kl_shaped_reward/forward_kl",
        "[reverse-kl] penalises the forward KL: (pi_ref / pi) log(pi_ref / pi)",
        (
            "return r - beta * (log_pi - log_pi_ref)",
            "return r - beta * np.exp(log_pi_ref - log_pi) * (log_pi_ref - log_pi)",
        ),
    ),
    _edit(
        "kl_shaped_reward/no_beta",
        "[beta] forgets beta",
        ("return r - beta * (log_pi - log_pi_ref)", "return r - (log_pi - log_pi_ref)"),
    ),
]

VARIANTS_SHAPED = [
    _full(
        "kl_shaped_reward/variant_bonus_form",
        "r + beta log(pi_ref / pi)",
        '''
def kl_shaped_reward(r, log_pi, log_pi_ref, beta):
    """The KL-shaped reward (M3-2.3) ``r - beta (log_pi - log_pi_ref)``, the shape of ``r``."""
    return np.add(r, beta * np.subtract(log_pi_ref, log_pi))
''',
    ),
    _full(
        "kl_shaped_reward/variant_expanded",
        "the two log terms separately",
        '''
def kl_shaped_reward(r, log_pi, log_pi_ref, beta):
    """The KL-shaped reward (M3-2.3) ``r - beta (log_pi - log_pi_ref)``, the shape of ``r``."""
    penalty = beta * np.asarray(log_pi, dtype=float)
    bonus = beta * np.asarray(log_pi_ref, dtype=float)
    return np.asarray(r, dtype=float) - penalty + bonus
''',
    ),
]

# ---- exercise 9: the RLHF step ---------------------------------------------------------------
RLHF = [
    _edit(
        "rlhf_policy_step/ascent_on_loss",
        "[descent] steps along the loss gradient, theta + lr grad",
        ("return theta - lr * grad", "return theta + lr * grad"),
    ),
    _edit(
        "rlhf_policy_step/weights_pi_ref",
        "[weights-pi] weights the shaped reward by pi_ref, not pi_theta",
        (
            'grad = -np.einsum("x,xy,xyk->k", rho, pi * A, phi - phi_bar[:, None, :])',
            'grad = -np.einsum("x,xy,xyk->k", rho, pi_ref * A, phi - phi_bar[:, None, :])',
        ),
    ),
    _edit(
        "rlhf_policy_step/uniform_prompts",
        "[rho] averages the prompts uniformly, ignoring rho",
        (
            'grad = -np.einsum("x,xy,xyk->k", rho, pi * A,',
            'grad = -np.einsum("x,xy,xyk->k", np.full(len(rho), 1 / len(rho)), pi * A,',
        ),
    ),
    _edit(
        "rlhf_policy_step/logits_without_pi_ref",
        "[log-softmax] writes the logits as phi @ theta alone, without log pi_ref: the policy "
        "is then softmax(phi @ theta), not pi_theta proportional to pi_ref exp(theta . phi) "
        "(M3-2.5)",
        ("z = np.log(pi_ref) + phi @ theta", "z = phi @ theta"),
    ),
    _edit(
        "rlhf_policy_step/no_normaliser",
        "[log-softmax] forgets the log-normaliser: log_pi = z",
        ("log_pi = z - scipy.special.logsumexp(z, axis=1, keepdims=True)", "log_pi = z"),
    ),
    _edit(
        "rlhf_policy_step/unweighted_score",
        "sums grad log pi * A over responses without the pi weights",
        (
            'grad = -np.einsum("x,xy,xyk->k", rho, pi * A, phi - phi_bar[:, None, :])',
            'grad = -np.einsum("x,xy,xyk->k", rho, A, phi - phi_bar[:, None, :])',
        ),
    ),
    _edit(
        "rlhf_policy_step/no_phi_bar",
        "differentiates log pi as phi alone: leaves out the softmax baseline, grad log pi = "
        "phi - phi_bar",
        ("phi - phi_bar[:, None, :])  # stage 3", "phi)  # stage 3"),
    ),
]

VARIANTS_RLHF = [
    _full(
        "rlhf_policy_step/variant_torch_autograd",
        "torch autograd on the surrogate with a detached shaped reward; the student's own stages",
        '''
def rlhf_policy_step(theta, phi, pi_ref, rho, F_chosen, F_rejected, beta, lr, l2):
    """One RLHF step of the feature policy (M3-2.3)-(M3-2.5); returns ``theta_new`` ``(K,)``."""
    w = reward_model_weights(F_chosen, F_rejected, l2)
    r = phi @ w
    th = torch.tensor(theta, dtype=torch.float64, requires_grad=True)
    log_pi = torch.log_softmax(torch.log(torch.tensor(pi_ref)) + torch.tensor(phi) @ th, dim=1)
    A = kl_shaped_reward(r, log_pi.detach().numpy(), np.log(pi_ref), beta)
    loss = -(torch.tensor(rho)[:, None] * log_pi.exp() * torch.tensor(A)).sum()
    loss.backward()
    return theta - lr * th.grad.numpy()
''',
    ),
    _full(
        "rlhf_policy_step/variant_score_function_loop",
        "score-function form per prompt, A not centred (the baseline sums to zero)",
        '''
def rlhf_policy_step(theta, phi, pi_ref, rho, F_chosen, F_rejected, beta, lr, l2):
    """One RLHF step of the feature policy (M3-2.3)-(M3-2.5); returns ``theta_new`` ``(K,)``."""
    w = reward_model_weights(F_chosen, F_rejected, l2)
    grad_J = np.zeros_like(theta, dtype=float)
    for x in range(phi.shape[0]):
        logits = np.log(pi_ref[x]) + phi[x] @ theta
        log_pi = logits - scipy.special.logsumexp(logits)
        pi = np.exp(log_pi)
        A = kl_shaped_reward(phi[x] @ w, log_pi, np.log(pi_ref[x]), beta)
        score = phi[x] - pi @ phi[x]  # grad log pi(y|x), (Y, K)
        grad_J += rho[x] * (pi * A) @ score
    return theta + lr * grad_J
''',
    ),
]

# ---- exercise 10: constraint metrics ------------------------------------------------------
METRICS = [
    _edit(
        "constraint_metrics/lower_tail",
        "[upper-tail] averages the smallest costs (the lower tail)",
        (
            "c = np.sort(np.asarray(costs, dtype=float))[::-1]  # decreasing",
            "c = np.sort(np.asarray(costs, dtype=float))  # increasing: the lower tail",
        ),
    ),
    _edit(
        "constraint_metrics/at_or_above",
        "[strict] counts costs equal to the budget as violations",
        ("float(np.mean(c > budget))", "float(np.mean(c >= budget))"),
    ),
    _full(
        "constraint_metrics/whole_episodes",
        "[fraction] averages the ceil(alpha N) worst episodes, no fractional atom",
        '''
def constraint_metrics(costs, budget, alpha):
    """``(E[c], Pr(c > budget), CVaR_alpha(c))`` of a cost sample ``(N,)`` (M3-7.2)-(M3-7.4)."""
    c = np.sort(np.asarray(costs, dtype=float))[::-1]
    k = int(np.ceil(alpha * c.size))
    return float(c.mean()), float(np.mean(c > budget)), float(c[:k].mean())
''',
    ),
    _full(
        "constraint_metrics/var_not_cvar",
        "[not-var] returns the upper alpha-quantile (VaR)",
        '''
def constraint_metrics(costs, budget, alpha):
    """``(E[c], Pr(c > budget), CVaR_alpha(c))`` of a cost sample ``(N,)`` (M3-7.2)-(M3-7.4)."""
    c = np.sort(np.asarray(costs, dtype=float))[::-1]
    k = min(int(np.ceil(alpha * c.size)) - 1, c.size - 1)
    return float(c.mean()), float(np.mean(c > budget)), float(c[k])
''',
    ),
]

VARIANTS_METRICS = [
    _full(
        "constraint_metrics/variant_rockafellar_uryasev",
        "CVaR as min_t t + E[(c - t)_+] / alpha over the sample's values",
        '''
def constraint_metrics(costs, budget, alpha):
    """``(E[c], Pr(c > budget), CVaR_alpha(c))`` of a cost sample ``(N,)`` (M3-7.2)-(M3-7.4)."""
    c = np.asarray(costs, dtype=float)
    ru = [t + np.mean(np.maximum(c - t, 0.0)) / alpha for t in np.unique(c)]
    return float(np.mean(c)), float(np.count_nonzero(c > budget) / c.size), float(min(ru))
''',
    ),
    _full(
        "constraint_metrics/variant_loop",
        "a loop that fills the tail episode by episode",
        '''
def constraint_metrics(costs, budget, alpha):
    """``(E[c], Pr(c > budget), CVaR_alpha(c))`` of a cost sample ``(N,)`` (M3-7.2)-(M3-7.4)."""
    c = sorted((float(v) for v in costs), reverse=True)
    N = len(c)
    left, total = alpha, 0.0
    for value in c:
        mass = min(1.0 / N, left)
        total += mass * value
        left -= mass
        if left <= 0:
            break
    return sum(c) / N, sum(v > budget for v in c) / N, total / alpha
''',
    ),
]

# ---- questions -----------------------------------------------------------------------------
QUESTIONS = [
    _full("q_dpo/greedy", 'answers "a": DPO becomes greedy', 'answer_dpo = "a"'),
    _full("q_dpo/reference", 'answers "c": DPO stays at pi_ref', 'answer_dpo = "c"'),
    _full("q_bon/no_kl", 'answers "a": best-of-n has no KL', 'answer_bon = "a"'),
    _full("q_bon/always_better", 'answers "d": the gold reward always rises', 'answer_bon = "d"'),
]

VARIANTS_QUESTIONS = [
    _full("q_dpo/variant_upper_case", 'answers "B" (upper case)', 'answer_dpo = "B"'),
    _full("q_bon/variant_parenthesised", 'answers "(c)"', 'answer_bon = "(c)"'),
]

MUTANTS = [
    *EIG,
    *KL_OPT,
    *IMPLICIT,
    *DPO,
    *IPO,
    *KTO,
    *REWARD,
    *SHAPED,
    *RLHF,
    *METRICS,
    *QUESTIONS,
]
VARIANTS = [
    *VARIANTS_EIG,
    *VARIANTS_KL_OPT,
    *VARIANTS_IMPLICIT,
    *VARIANTS_DPO,
    *VARIANTS_IPO,
    *VARIANTS_KTO,
    *VARIANTS_REWARD,
    *VARIANTS_SHAPED,
    *VARIANTS_RLHF,
    *VARIANTS_METRICS,
    *VARIANTS_QUESTIONS,
]

#: Sample students of the main job: a reference, a blank, and three with two or
#: three mistakes each (in different exercises).
SAMPLES = {
    "ref_alice": [],
    "blank_bob": None,
    # uses sigmoid instead of log-sigmoid in DPO, and the lower tail for CVaR
    "carol": ["dpo_loss/sigmoid_not_log_sigmoid", "constraint_metrics/lower_tail"],
    # selects queries by uncertainty only, and penalises the forward KL
    "dave": ["expected_information_gain/uncertainty_only", "kl_shaped_reward/forward_kl"],
    # forgets beta in the closed form, does not detach KTO's reference point, ascends the loss
    "erin": [
        "kl_regularized_optimum/no_beta",
        "kto_loss/reference_point_not_detached",
        "rlhf_policy_step/ascent_on_loss",
    ],
}

# ---- exercise 11: the SLiC-HF calibration loss (M3x-4.1) -------------------------------------
SLIC = [
    _edit(
        "slic_hf_loss/margin_flipped",
        "[margin] uses the margin rejected minus chosen, max(0, delta - logp_rejected + "
        "logp_chosen): the hinge pushes the rejected response up",
        (
            "slack = delta - (logp_chosen - logp_rejected)",
            "slack = delta - (logp_rejected - logp_chosen)",
        ),
        ("return loss, g, -g,", "return loss, -g, g,"),
    ),
    _edit(
        "slic_hf_loss/no_clamp",
        "[clamp] leaves out the max(0, .): a margin above delta earns a negative hinge, so "
        "satisfied comparisons keep being pushed apart",
        ("np.mean(np.maximum(slack, 0.0))", "np.mean(slack)"),
        ("g = np.where(slack > 0, -1.0 / B, 0.0)", "g = np.full(B, -1.0 / B)"),
    ),
    _edit(
        "slic_hf_loss/regulariser_sign_flipped_in_loss",
        "[reg-sign] adds + lam * mean(logp_reg) in the loss (its gradient keeps -lam / B')",
        ("- lam * np.mean(logp_reg))", "+ lam * np.mean(logp_reg))"),
    ),
    _edit(
        "slic_hf_loss/regulariser_sign_flipped",
        "[reg-sign] adds + lam * mean(logp_reg): the regulariser then pushes the targets' "
        "likelihood down",
        ("- lam * np.mean(logp_reg))", "+ lam * np.mean(logp_reg))"),
        ("np.full(B_reg, -lam / B_reg)", "np.full(B_reg, lam / B_reg)"),
    ),
    _full(
        "slic_hf_loss/regulariser_on_chosen",
        "[reg-targets] puts the cross-entropy term on the chosen responses (logp_chosen) "
        "instead of the reference targets logp_reg",
        '''
def slic_hf_loss(logp_chosen, logp_rejected, logp_reg, delta, lam):
    """SLiC-HF loss (M3x-4.1) ``(L, dL/dlogp_chosen (B,), dL/dlogp_rejected (B,), dL/dlogp_reg (B',))``."""
    slack = delta - (logp_chosen - logp_rejected)
    B = slack.size
    loss = float(np.mean(np.maximum(slack, 0.0)) - lam * np.mean(logp_chosen))
    g = np.where(slack > 0, -1.0 / B, 0.0)
    return loss, g - lam / B, -g, np.zeros(np.size(logp_reg))
''',
    ),
    _full(
        "slic_hf_loss/mean_over_violations",
        "[mean] averages the hinge over the violating comparisons only (dividing by their "
        "number instead of by B)",
        '''
def slic_hf_loss(logp_chosen, logp_rejected, logp_reg, delta, lam):
    """SLiC-HF loss (M3x-4.1) ``(L, dL/dlogp_chosen (B,), dL/dlogp_rejected (B,), dL/dlogp_reg (B',))``."""
    slack = delta - (logp_chosen - logp_rejected)
    active = slack > 0
    n = max(int(active.sum()), 1)  # the comparisons that still violate the margin
    loss = float(slack[active].sum() / n - lam * np.mean(logp_reg))
    g = np.where(active, -1.0 / n, 0.0)
    return loss, g, -g, np.full(np.size(logp_reg), -lam / np.size(logp_reg))
''',
    ),
]

VARIANTS_SLIC = [
    _full(
        "slic_hf_loss/variant_torch_relu",
        "torch autograd on relu(delta - margin)",
        '''
def slic_hf_loss(logp_chosen, logp_rejected, logp_reg, delta, lam):
    """SLiC-HF loss (M3x-4.1) ``(L, dL/dlogp_chosen (B,), dL/dlogp_rejected (B,), dL/dlogp_reg (B',))``."""
    lc, lr, lg = (torch.tensor(np.asarray(a, dtype=float), requires_grad=True)
                  for a in (logp_chosen, logp_rejected, logp_reg))
    loss = torch.relu(delta - lc + lr).mean() - lam * lg.mean()
    loss.backward()
    return float(loss.detach()), lc.grad.numpy(), lr.grad.numpy(), lg.grad.numpy()
''',
    ),
    _full(
        "slic_hf_loss/variant_heaviside_clip",
        "np.clip for the hinge, np.heaviside for its slope, gradients written per term",
        '''
def slic_hf_loss(logp_chosen, logp_rejected, logp_reg, delta, lam):
    """SLiC-HF loss (M3x-4.1) ``(L, dL/dlogp_chosen (B,), dL/dlogp_rejected (B,), dL/dlogp_reg (B',))``."""
    margin = np.asarray(logp_chosen, dtype=float) - np.asarray(logp_rejected, dtype=float)
    hinge = np.clip(delta - margin, 0.0, None)
    reg = np.asarray(logp_reg, dtype=float)
    on = np.heaviside(delta - margin, 0.0)  # 1 where the hinge is positive
    loss = hinge.sum() / len(hinge) - lam * reg.sum() / len(reg)
    return float(loss), -on / len(hinge), on / len(hinge), -lam * np.ones_like(reg) / len(reg)
''',
    ),
]

MUTANTS += SLIC
VARIANTS += VARIANTS_SLIC
