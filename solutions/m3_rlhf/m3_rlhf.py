# ---
# jupyter:
#   kernelspec: {display_name: Python 3, language: python, name: python3}
#   jupytext: {formats: "py:percent"}
#   course_kit:
#     # Each exercise declared once, in the order of the intro table (docs/conventions.md,
#     # "Declaring an exercise"): `course-kit build` writes the exercise headers, the intro
#     # table, the points of the graded cells and the instructor notes' points from it.
#     exercises: |
#       exercise                  | title                                   | lecture                      | stars | minutes | points | part
#       expected_information_gain | which question next                     | (M3-1.1), (M3-1.3)           | ★★    | 20      | 3 + 7  |
#       kl_regularized_optimum    | the KL closed form                      | (M3-2.2), (M3-3.1)           | ★     | 10      | 2 + 6  |
#       dpo_implicit_reward       | DPO's implicit reward                   | (M3-4.2)                     | ★     | 5       | 1 + 3  |
#       dpo_loss                  | the DPO loss and its gradient           | (M3-4.1), (M3-4.5)           | ★★    | 20      | 2 + 7  |
#       ipo_loss                  | the IPO loss                            | (M3-4.3)                     | ★     | 10      | 2 + 4  |
#       kto_loss                  | the KTO loss                            | (M3-4.4)                     | ★★    | 20      | 2 + 7  |
#       reward_model_weights      | RLHF stage 1, the reward model          | (M3-2.1)                     | ★★    | 15      | 2 + 7  |
#       kl_shaped_reward          | RLHF stage 2, the KL-shaped reward      | (M3-2.3)                     | ★     | 5       | 1 + 4  |
#       rlhf_policy_step          | one RLHF policy step, stage by stage    | (M3-2.3), (M3-2.4), (M3-2.5) | ★★★   | 30      | 3 + 9  |
#       constraint_metrics        | trajectory constraint metrics           | (M3-7.2)-(M3-7.4)            | ★★    | 15      | 2 + 6  |
#       slic_hf_loss              | one more direct-alignment loss, SLiC-HF | (M3x-4.1)                    | ★     | 10      | 1 + 5  |
#       q_dpo                     | what DPO converges to                   | (M3-4.5)                     | ★     | 5       | 2      |
#       q_bon                     | best-of-n and over-optimisation         | (M3-5.1)-(M3-5.4)            | ★     | 5       | 2      |
#       explain_overoptimisation  | why the gold reward falls               | (M3-5.4)                     | ★★    | 10      | 10     |
# ---

# %% [markdown] assignment__intro
# # Assignment M3 — active reward learning, RLHF and direct alignment, constraint metrics
#
# *Reward and Constraint Learning: Foundations for Human-AI Alignment*, session 3.
#
# You will choose comparison queries by expected information gain, compute the optimum of the
# KL-regularised RLHF objective in closed form, write the DPO, IPO, KTO and SLiC-HF losses (with
# their gradients) and train a toy language model with your DPO loss, take one RLHF policy step
# stage by stage (reward model, KL-shaped reward, policy loss), and measure a cost sample
# against a budget as a CMDP, a chance and a CVaR constraint would.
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
#   functions outside its allow-list are switched off; a function that merely
#   calls the course's version gets 0 points for that exercise.
# * Warnings or messages your code prints never cost points.
# * Graded functions take and return **numpy** arrays and Python numbers. Inside
#   them you may use torch (e.g. autograd for a gradient), but convert the results back
#   (`float(loss)`, `grad.numpy()`).
# * Arrays: a toy "language model" has `X` prompts and `Y` responses per prompt; policies
#   `pi[x, y]` have shape `(X, Y)` with rows summing to one, response features
#   `phi[x, y, k]` shape `(X, Y, K)`, prompt weights `rho[x]` shape `(X,)`; log-probabilities
#   of a batch of responses are `(B,)` arrays. Everything is `float64`.
# * Equation numbers such as (M3-3.1) refer to the M3 lecture notebook (`lectures/m3_rlhf.ipynb`).
#
# | # | function | lecture | difficulty | time | points |
# |---|---|---|---|---|---|
# | 1 | `expected_information_gain` | (M3-1.1), (M3-1.3) | ★★ | 20 min | 10 |
# | 2 | `kl_regularized_optimum` | (M3-2.2), (M3-3.1) | ★ | 10 min | 8 |
# | 3 | `dpo_implicit_reward` | (M3-4.2) | ★ | 5 min | 4 |
# | 4 | `dpo_loss` | (M3-4.1), (M3-4.5) | ★★ | 20 min | 9 |
# | 5 | `ipo_loss` | (M3-4.3) | ★ | 10 min | 6 |
# | 6 | `kto_loss` | (M3-4.4) | ★★ | 20 min | 9 |
# | 7 | `reward_model_weights` | (M3-2.1) | ★★ | 15 min | 9 |
# | 8 | `kl_shaped_reward` | (M3-2.3) | ★ | 5 min | 5 |
# | 9 | `rlhf_policy_step` | (M3-2.3), (M3-2.4), (M3-2.5) | ★★★ | 30 min | 12 |
# | 10 | `constraint_metrics` | (M3-7.2)-(M3-7.4) | ★★ | 15 min | 8 |
# | 11 | `slic_hf_loss` | (M3x-4.1) | ★ | 10 min | 6 |
# | Q1 | what DPO converges to | (M3-4.5) | ★ | 5 min | 2 |
# | Q2 | best-of-n and over-optimisation | (M3-5.1)-(M3-5.4) | ★ | 5 min | 2 |
# | W1 | why the gold reward falls (written) | (M3-5.4) | ★★ | 10 min | 10 |
#
# The whole notebook runs in well under a minute.

# %% assignment__setup
# Setup: libraries and the course library (run this cell first).
import numpy as np
import scipy.optimize
import scipy.special
import torch

from course_lib import active_reward, direct_alignment, grading, reward_learning, toy_lm
from course_lib import constraint_metrics as cm

# %% [markdown] expected_information_gain__intro
# ## Exercise 1 — which question next: `expected_information_gain` ★★ (about 20 min, 10 points)
#
# The posterior over the reward direction `w` is a set of particles `W` of shape `(M, d)`
# (unit vectors) with weights `weights` `(M,)` summing to one. A candidate query is a
# feature difference `psi` (a row of `candidates`, shape `(n, d)`), answered "first
# preferred" with probability `p_m = sigmoid(beta * W[m] @ psi)` under particle `m`
# (M3-1.1). Return, for every candidate, the expected information gain (M3-1.3)
#
# `IG(psi) = H(sum_m weights[m] p_m) - sum_m weights[m] H(p_m)`,
#
# with the binary entropy `H(p) = -p log p - (1 - p) log(1 - p)` in nats and `0 log 0 = 0`.
# The result has shape `(n,)` and lies in `[0, log 2]`.
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[not-just-uncertainty]` Subtract the expected entropy of each particle's own answer:
#   `H(mean p)` alone rates a question whose answer is a coin flip for everyone as the best.
# * `[weights]` Average with the particle `weights`, not a plain mean.
# * `[beta]` The answer probability is `sigmoid(beta * w . psi)`.
# * `[zero-log-zero]` For very decisive questions `p` is exactly 0 or 1: no NaN.
#
# </details>
#
# <details><summary>Hint: an entropy with 0 log 0 = 0</summary>
#
# `scipy.special.entr(p)` computes `-p log p` with `0 log 0 = 0`, so
# `H(p) = entr(p) + entr(1 - p)`; both work on whole arrays.
#
# </details>
#
# *Allowed:* numpy, scipy. Everything else in course_lib is switched off while graded.
# *Graded on:* values against the reference on seeded posteriors, the range `[0, log 2]`,
# and an active-learning run that selects queries with your function: it must reach
# alignment 0.9 with fewer answers than random queries (mean over 6 seeded problems).


# %% expected_information_gain__solution allow=[]
def expected_information_gain(W, weights, candidates, beta):
    """Expected information gain (M3-1.3) of each candidate ``(n, d)``: shape ``(n,)``, nats."""
    ### BEGIN SOLUTION
    p = scipy.special.expit(beta * (W @ candidates.T))  # (M, n) answer probabilities

    def entropy(q):
        return scipy.special.entr(q) + scipy.special.entr(1.0 - q)

    return entropy(weights @ p) - weights @ entropy(p)
    ### END SOLUTION


# %% expected_information_gain__visible points=3
# Visible tests: two-particle posteriors where IG is known by hand, weights, beta and saturation.
report = grading.Report("expected_information_gain", points=3)


def _ig_ref(W, weights, candidates, beta):
    post = active_reward.SpherePosterior(np.asarray(W, float), np.asarray(weights, float))
    return active_reward.expected_information_gain(post, candidates, beta)


def _ig_check(W, weights, cand, beta, hint=""):
    out = report.call(expected_information_gain, W, weights, cand, beta)
    report.require(grading.array_message(out, "IG", (cand.shape[0],)))
    report.require(grading.compare(out, _ig_ref(W, weights, cand, beta), "IG", atol=1e-8,
                                   hint=hint))


_W2 = np.array([[1.0, 0.0], [-1.0, 0.0]])  # two opposite hypotheses
with report.case("[not-just-uncertainty] psi = 0 (identical trajectories): IG = 0"):
    _ig_check(_W2, np.array([0.5, 0.5]), np.array([[0.0, 0.0], [0.0, 3.0]]), 1.0, hint=(
        "both particles predict p = 1/2, so H(mean p) = log 2 but also mean H(p) = log 2: "
        "subtract the expected entropy of each particle's answer"))
with report.case("[weights] particles with weights 0.9 and 0.1"):
    _ig_check(_W2, np.array([0.9, 0.1]), np.array([[2.0, 0.0], [0.5, 1.0]]), 1.0, hint=(
        "average over particles with the given weights, not a plain mean"))
with report.case("[beta] beta = 3"):
    _ig_check(_W2, np.array([0.5, 0.5]), np.array([[0.3, 0.0], [1.0, 1.0]]), 3.0, hint=(
        "p_m = sigmoid(beta * W[m] @ psi)"))
with report.case("[zero-log-zero] a decisive query, |psi| = 1000: p is exactly 0 or 1"):
    _ig_check(_W2, np.array([0.5, 0.5]), np.array([[1000.0, 0.0]]), 1.0, hint=(
        "0 log 0 = 0: use scipy.special.entr or mask p in {0, 1}; the IG is log 2 here"))
report.score()


# %% expected_information_gain__hidden points=7
# Hidden tests: random posteriors; an active learner that selects by your IG beats random queries.
grading.require_attempted(expected_information_gain)  # fails until it is written
### BEGIN HIDDEN TESTS
report = grading.Report("expected_information_gain", points=7)
for seed in grading.seeds("expected_information_gain", 4):
    rng = np.random.default_rng(seed)
    d = int(rng.integers(2, 6))
    W = active_reward.sphere_samples(300, d, rng)
    weights = rng.dirichlet(np.ones(300) * 0.5)
    cand = rng.normal(size=(40, d)) * rng.uniform(0.5, 3)
    beta = float(rng.uniform(0.5, 4))
    with report.case(f"random weighted posterior (seed={seed}, d={d}, beta={beta:.2f})"):
        out = report.call(expected_information_gain, W, weights, cand, beta)
        report.require(grading.array_message(out, "IG", (40,)))
        if np.min(out) < -1e-10 or np.max(out) > np.log(2) + 1e-10:
            raise grading.GradingFailure(
                f"IG ranges over [{np.min(out):.4g}, {np.max(out):.4g}]; a mutual information "
                "between a yes/no answer and w lies in [0, log 2]")
        report.require(grading.compare(out, _ig_ref(W, weights, cand, beta), "IG", atol=1e-8))
_rng_ig = np.random.default_rng(grading.seeds("expected_information_gain", 5)[-1])
_W_ig = active_reward.sphere_samples(200, 3, _rng_ig)
_w_ig = _rng_ig.dirichlet(np.ones(200))
_cand_ig = np.vstack([_rng_ig.normal(size=(8, 3)) * 1000, np.zeros((1, 3)),
                      _rng_ig.normal(size=(4, 3))])
with report.case("decisive questions (|psi| ~ 1000, every p exactly 0 or 1), psi = 0 and "
                 "ordinary questions, beta = 2"):
    out = report.call(expected_information_gain, _W_ig, _w_ig, _cand_ig, 2.0)
    report.require(grading.array_message(out, "IG", (13,)))
    report.require(grading.compare(out, _ig_ref(_W_ig, _w_ig, _cand_ig, 2.0), "IG", atol=1e-8))
_W_same = np.tile([[0.6, 0.8]], (5, 1))
with report.case("all particles agree (p = 1 for every particle): the answer tells nothing, IG = 0"):
    out = report.call(expected_information_gain, _W_same, np.full(5, 0.2),
                      np.array([[600.0, 800.0], [-3.0, 4.0]]), 1.0)
    report.require(grading.array_message(out, "IG", (2,)))
    report.require(grading.compare(out, [0.0, 0.0], "IG", atol=1e-10))


def _run_active(w_true, cand, rng, select, n_queries=30, beta=2.0):
    """Answers needed to reach alignment 0.9 (n_queries + 1 if never), reference posterior."""
    W = active_reward.sphere_samples(500, w_true.size, rng)
    post = active_reward.SpherePosterior(W, np.full(500, 1 / 500))
    asked, y = [], []
    for k in range(n_queries):
        scores = select(post)
        scores = np.where(np.isin(np.arange(cand.shape[0]), asked), -np.inf, scores)
        asked.append(int(np.argmax(scores)))
        y.append(float(rng.random() < 1 / (1 + np.exp(-beta * w_true @ cand[asked[-1]]))))
        post = active_reward.update(post, cand[asked], np.array(y), rng, beta=beta)
        if active_reward.alignment(w_true, post) >= 0.9:
            return k + 1
    return n_queries + 1


need_ig, need_random = [], []
for seed in grading.seeds("expected_information_gain_active", 6):
    rng = np.random.default_rng(seed)
    w_true = active_reward.sphere_samples(1, 4, rng)[0]
    _, cand = active_reward.queries_from_features(rng.normal(size=(40, 4)), 100, rng)
    def _by_ig(post, cand=cand):
        return report.call(expected_information_gain, post.W, post.weights, cand, 2.0)

    _noise = np.random.default_rng(seed + 2)

    def _at_random(post, noise=_noise):
        return noise.random(100)

    try:
        need_ig.append(_run_active(w_true, cand, np.random.default_rng(seed + 1), _by_ig))
    except grading.GradingFailure:
        need_ig.append(31)
    need_random.append(_run_active(w_true, cand, np.random.default_rng(seed + 1), _at_random))
with report.case("active learning with your IG vs random queries (6 seeded problems, d=4, beta=2)"):
    if np.mean(need_ig) >= np.mean(need_random):
        raise grading.GradingFailure(
            f"selecting queries by your IG needs {np.mean(need_ig):.1f} answers on average to reach "
            f"alignment 0.9, random queries {np.mean(need_random):.1f}: information gain should "
            "need fewer")
report.score()
### END HIDDEN TESTS


# %% [markdown] kl_regularized_optimum__intro
# ## Exercise 2 — the KL closed form: `kl_regularized_optimum` ★ (about 10 min, 8 points)
#
# The KL-regularised objective (M3-2.2),
# `J(pi) = sum_x rho[x] (sum_y pi[x, y] r[x, y] - beta KL(pi[x] || pi_ref[x]))`,
# is maximised by (M3-3.1)
#
# `pi*[x, y] = pi_ref[x, y] exp(r[x, y] / beta) / Z(x)`,
#
# normalised over the responses `y` of each prompt. Return `pi*` of shape `(X, Y)`.
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[beta]` Divide the reward by `beta`; `beta -> inf` gives back `pi_ref`.
# * `[pi-ref]` Multiply by `pi_ref`: with `r = 0` the optimum *is* `pi_ref`.
# * `[per-prompt]` Normalise each row (over the responses of one prompt, `axis=1`).
# * `[stable]` For small `beta`, `exp(r / beta)` overflows: normalise in log space.
#
# </details>
#
# <details><summary>Hint: a normalisation that cannot overflow</summary>
#
# Form the logits `z = log pi_ref + r / beta` `(X, Y)`, subtract each row's maximum
# (`z.max(axis=1, keepdims=True)`), then exponentiate and divide by the row sums.
#
# </details>
#
# *Allowed:* numpy, scipy. Everything else in course_lib is switched off while graded.
# *Graded on:* the closed form against a numerical maximiser of (M3-2.2) (scipy's L-BFGS over
# logits) and the reference on seeded toy models, limits in `beta`, rows summing to one.


# %% kl_regularized_optimum__solution allow=[]
def kl_regularized_optimum(pi_ref, r, beta):
    """The maximiser (M3-3.1) of the KL-regularised objective (M3-2.2), shape ``(X, Y)``."""
    ### BEGIN SOLUTION
    z = np.log(pi_ref) + r / beta
    z = z - z.max(axis=1, keepdims=True)
    p = np.exp(z)
    return p / p.sum(axis=1, keepdims=True)
    ### END SOLUTION


# %% kl_regularized_optimum__visible points=2
# Visible tests: r = 0, two responses by hand, row sums with 3 prompts, beta = 1e-3.
report = grading.Report("kl_regularized_optimum", points=2)
_lm = toy_lm.make_toy_lm(0, 3, 5)


def _opt_check(pi_ref, r, beta, hint=""):
    out = report.call(kl_regularized_optimum, pi_ref, r, beta)
    report.require(grading.array_message(out, "pi*", pi_ref.shape))
    report.require(grading.compare(out, toy_lm.kl_regularized_optimum(pi_ref, r, beta), "pi*",
                                   atol=1e-8, hint=hint))


with report.case("[pi-ref] r = 0: the optimum is pi_ref"):
    _opt_check(_lm.pi_ref, np.zeros((3, 5)), 0.7, hint="pi* = pi_ref exp(r / beta) / Z")
with report.case("[beta] one prompt, pi_ref = (1/2, 1/2), r = (1, 0), beta = 0.5: pi* = sigmoid(2)"):
    _opt_check(np.array([[0.5, 0.5]]), np.array([[1.0, 0.0]]), 0.5,
               hint="exp(r / beta): the answer is (e^2, 1) / (e^2 + 1)")
with report.case("[per-prompt] three prompts: every row of pi* sums to one"):
    out = report.call(kl_regularized_optimum, _lm.pi_ref, _lm.r_gold, 1.0)
    report.require(grading.array_message(out, "pi*", (3, 5)))
    report.require(grading.distribution_message(out, "pi*[x, :]"))
    _opt_check(_lm.pi_ref, _lm.r_gold, 1.0)
with report.case("[stable] beta = 1e-3: almost greedy, no overflow"):
    _opt_check(_lm.pi_ref, _lm.r_gold, 1e-3, hint="subtract the row maximum before np.exp")
report.score()


# %% kl_regularized_optimum__hidden points=6
# Hidden tests: against numerical optimisation of (M3-2.2) and the reference; limits in beta.
grading.require_attempted(kl_regularized_optimum)  # fails until it is written
### BEGIN HIDDEN TESTS
report = grading.Report("kl_regularized_optimum", points=6)


def _numerical_optimum(pi_ref, r, beta):
    X, Y = r.shape

    def negative_J(z):
        z = z.reshape(X, Y)
        pi = np.exp(z - z.max(1, keepdims=True))
        pi /= pi.sum(1, keepdims=True)
        return -np.sum(pi * r - beta * pi * (np.log(pi) - np.log(pi_ref)))

    res = scipy.optimize.minimize(negative_J, np.log(pi_ref).ravel(), method="L-BFGS-B",
                                  options={"ftol": 1e-14, "gtol": 1e-10, "maxiter": 5000})
    z = res.x.reshape(X, Y)
    pi = np.exp(z - z.max(1, keepdims=True))
    return pi / pi.sum(1, keepdims=True)


for seed, beta in zip(grading.seeds("kl_regularized_optimum", 3), (0.3, 1.0, 4.0), strict=True):
    lm = toy_lm.make_toy_lm(seed, 3, 6)
    with report.case(f"toy LM (seed={seed}), beta={beta}: the maximiser of J_beta (M3-2.2)"):
        out = report.call(kl_regularized_optimum, lm.pi_ref, lm.r_gold, beta)
        report.require(grading.array_message(out, "pi*", (3, 6)))
        report.require(grading.compare(out, _numerical_optimum(lm.pi_ref, lm.r_gold, beta),
                                       "pi*", atol=1e-4, hint=(
                                           "a numerical maximiser of (M3-2.2) finds this policy")))
        report.require(grading.compare(out, toy_lm.kl_regularized_optimum(lm.pi_ref, lm.r_gold,
                                                                          beta), "pi*", atol=1e-9))
lm = toy_lm.make_toy_lm(7, 4, 8)
with report.case("beta = 1e6: pi* = pi_ref; beta = 1e-6: greedy on r"):
    report.require(grading.compare(report.call(kl_regularized_optimum, lm.pi_ref, lm.r_gold, 1e6),
                                   lm.pi_ref, "pi* at beta = 1e6", atol=1e-5))
    greedy = report.call(kl_regularized_optimum, lm.pi_ref, lm.r_gold, 1e-6)
    report.require(grading.compare(greedy, np.eye(8)[lm.r_gold.argmax(1)], "pi* at beta = 1e-6",
                                   atol=1e-6))
report.score()
### END HIDDEN TESTS


# %% [markdown] dpo_implicit_reward__intro
# ## Exercise 3 — DPO's implicit reward: `dpo_implicit_reward` ★ (about 5 min, 4 points)
#
# Solving (M3-3.1) for the reward gives DPO's implicit reward (M3-4.2),
# `r_hat(x, y) = beta (log pi(y|x) - log pi_ref(y|x))` (the prompt-only term `beta log Z(x)`
# cancels in every comparison and is left out). Given the log-probabilities `logp` and
# `ref_logp` (same shape), return `r_hat` of that shape.
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[beta]` Multiply by `beta`.
# * `[ratio]` It is the log-*ratio* to the reference: `logp - ref_logp`, in that order.
#
# </details>
#
# *Allowed:* numpy. Everything else in course_lib is switched off while graded.
# *Graded on:* values on random log-probabilities of several shapes.


# %% dpo_implicit_reward__solution allow=[]
def dpo_implicit_reward(logp, ref_logp, beta):
    """DPO's implicit reward (M3-4.2) ``beta (logp - ref_logp)``, the shape of ``logp``."""
    ### BEGIN SOLUTION
    return beta * (np.asarray(logp, dtype=float) - np.asarray(ref_logp, dtype=float))
    ### END SOLUTION


# %% dpo_implicit_reward__visible points=1
# Visible tests: a hand-computed pair.
report = grading.Report("dpo_implicit_reward", points=1)
with report.case("[beta] [ratio] logp = (-1, -2), ref_logp = (-1.5, -1), beta = 0.5"):
    out = report.call(dpo_implicit_reward, np.array([-1.0, -2.0]), np.array([-1.5, -1.0]), 0.5)
    report.require(grading.compare(out, [0.25, -0.5], "r_hat", atol=1e-12, hint=(
        "beta * (logp - ref_logp) = 0.5 * (0.5, -1)")))
report.score()


# %% dpo_implicit_reward__hidden points=3
# Hidden tests: random log-probabilities of shapes (7,), (3, 4); beta in {0.1, 2}.
grading.require_attempted(dpo_implicit_reward)  # fails until it is written
### BEGIN HIDDEN TESTS
report = grading.Report("dpo_implicit_reward", points=3)
for seed, shape, beta in zip(grading.seeds("dpo_implicit_reward", 3), [(7,), (3, 4), (1,)],
                             (0.1, 2.0, 1.0), strict=True):
    rng = np.random.default_rng(seed)
    lp, ref = -rng.random(shape) * 4, -rng.random(shape) * 4
    with report.case(f"random log-probabilities, shape {shape}, beta={beta}"):
        out = report.call(dpo_implicit_reward, lp, ref, beta)
        report.require(grading.compare(out, beta * (lp - ref), "r_hat", atol=1e-12))
report.score()
### END HIDDEN TESTS


# %% [markdown] dpo_loss__intro
# ## Exercise 4 — the DPO loss and its gradient: `dpo_loss` ★★ (about 20 min, 9 points)
#
# For a batch of `B` comparisons with log-probabilities `logp_chosen`, `logp_rejected`
# under the policy and `ref_chosen`, `ref_rejected` under the reference (all `(B,)`), the DPO
# loss (M3-4.1) is
#
# `L = -mean_b log sigmoid(m_b)`, `m_b = r_hat(chosen_b) - r_hat(rejected_b)`,
#
# with the implicit reward `r_hat` of exercise 3. Return `(L, grad_chosen, grad_rejected)`:
# the loss as a float and its gradients with respect to `logp_chosen` and `logp_rejected`
# (two `(B,)` arrays; derive them by hand with the chain rule through `m_b`, or use torch
# autograd). You may call your `dpo_implicit_reward`.
#
# The grader then **trains** a tabular toy policy with your loss and gradient (Adam, full
# batch, 150 steps) and checks that it reaches the closed form (M3-4.5): exercise 2's
# optimum with the Bradley-Terry reward of the same comparisons and the same `beta`.
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[log-sigmoid]` The loss is `-log sigmoid(m)`, not `1 - sigmoid(m)` or `-sigmoid(m)`:
#   at `pi = pi_ref` it equals `log 2`.
# * `[chosen-rejected]` The margin is chosen minus rejected: raising `logp_chosen` must
#   *lower* the loss (`grad_chosen < 0`).
# * `[stable]` Margins of `1e4` must give a finite loss: never take the log of a sigmoid that
#   has rounded to 0.
# * `[ref]` The reference log-probabilities enter the margin.
# * `[mean]` Average over the batch (the gradient of a mean has a `1 / B`).
#
# </details>
#
# <details><summary>Hint: a stable loss and its derivative</summary>
#
# `-log sigmoid(m) = np.logaddexp(0, -m)` for any `m`, and
# `d/dm [-log sigmoid(m)] = -sigmoid(-m)` (`scipy.special.expit(-m)`); `m_b` depends on
# `logp_chosen[b]` with slope `beta` and on `logp_rejected[b]` with slope `-beta`.
#
# </details>
#
# *Allowed:* numpy, scipy, torch, `direct_alignment.dpo_implicit_reward`. Everything else in
# course_lib is switched off while graded.
# *Graded on:* loss and gradients against the reference on random batches, and the trained
# policy against the closed form (total variation below `1e-3` on 2 seeded toy models).


# %% dpo_loss__solution allow=[direct_alignment.dpo_implicit_reward]
def dpo_loss(logp_chosen, logp_rejected, ref_chosen, ref_rejected, beta):
    """DPO loss (M3-4.1) ``(L, dL/dlogp_chosen (B,), dL/dlogp_rejected (B,))``."""
    ### BEGIN SOLUTION
    margin = beta * ((logp_chosen - ref_chosen) - (logp_rejected - ref_rejected))  # (B,)
    loss = float(np.mean(np.logaddexp(0.0, -margin)))  # -log sigmoid(m), stable
    g = -scipy.special.expit(-margin) * beta / margin.size  # dL/dm * dm/dlogp_chosen
    return loss, g, -g
    ### END SOLUTION


# %% dpo_loss__visible points=2
# Visible tests: pi = pi_ref, the gradient's sign and size, huge margins, the reference, the mean.
report = grading.Report("dpo_loss", points=2)


def _torch_loss(fn, *arrays, n_grad=2, **kw):
    """Reference loss and gradients (w.r.t. the first ``n_grad`` arrays) by autograd."""
    ts = [torch.tensor(np.asarray(a, dtype=float), requires_grad=i < n_grad)
          for i, a in enumerate(arrays)]
    value = fn(*ts, **kw)
    grads = torch.autograd.grad(value, ts[:n_grad], allow_unused=True)
    return float(value.detach()), [np.zeros(a.shape) if g is None else g.numpy() for g, a in
                                   zip(grads, ts[:n_grad], strict=True)]


def _sigmoid_sign_message(got, args, beta):
    """A message if grad_chosen is -beta sigmoid(+m) / B, the derivative of -log sigmoid(m)
    taken with the wrong sign inside (it is -beta sigmoid(-m) / B), else None."""
    m = beta * ((args[0] - args[2]) - (args[1] - args[3]))
    wrong = -beta * scipy.special.expit(m) / m.size
    right = -beta * scipy.special.expit(-m) / m.size
    got = np.asarray(got, dtype=float)
    if got.shape == m.shape and np.allclose(got, wrong, atol=1e-8) and not np.allclose(
            wrong, right, atol=1e-6):
        return ("your grad_chosen is -beta sigmoid(m) / B, at the margin m itself: the "
                "derivative of -log sigmoid(m) is -sigmoid(-m) = -(1 - sigmoid(m)), so "
                "grad_chosen = -beta sigmoid(-m) / B (M3-4.1)")
    return None


def _pair_loss_check(fn, name, ref_fn, args, beta, names=("grad_chosen", "grad_rejected"),
                     hint=""):
    out = grading.unpack(report.call(fn, *args, beta), name, ("loss", *names))
    value, grads = _torch_loss(ref_fn, *args, beta=beta)
    report.require(grading.compare(out[0], value, "loss", atol=1e-8, hint=hint))
    for got, want, name in zip(out[1:], grads, names, strict=True):
        report.require(grading.array_message(got, name, want.shape))
        if name == "grad_chosen" and ref_fn is direct_alignment.dpo_loss:
            report.require(_sigmoid_sign_message(got, args, beta))
        report.require(grading.compare(got, want, name, atol=1e-8, hint=hint))
    return out


_rng = np.random.default_rng(3)
_batch = [-_rng.random(4) * 3 for _ in range(4)]
with report.case("[log-sigmoid] pi = pi_ref (logp = ref): the loss is log 2"):
    lc, lr = _batch[2], _batch[3]
    out = grading.unpack(report.call(dpo_loss, lc, lr, lc, lr, 0.5), "dpo_loss",
                         ("loss", "grad_chosen", "grad_rejected"))
    report.require(grading.compare(out[0], np.log(2), "loss", atol=1e-10, hint=(
        "-log sigmoid(0) = log 2")))
with report.case("[chosen-rejected] raising logp_chosen lowers the loss"):
    out = _pair_loss_check(dpo_loss, "dpo_loss", direct_alignment.dpo_loss, _batch, 1.0, hint=(
        "the margin is r_hat(chosen) - r_hat(rejected)"))
    if np.any(np.asarray(out[1]) >= 0):
        raise grading.GradingFailure("grad_chosen has entries >= 0: the loss must fall when the "
                                     "chosen response becomes more likely")
with report.case("[stable] margins of +-1e4: a finite loss"):
    big = np.array([0.0, -1e4]), np.array([-1e4, 0.0]), np.zeros(2), np.zeros(2)
    out = grading.unpack(report.call(dpo_loss, *big, 1.0), "dpo_loss",
                         ("loss", "grad_chosen", "grad_rejected"))
    report.require(grading.compare(out[0], 1e4 / 2, "loss", atol=1e-6, hint=(
        "-log sigmoid(-1e4) = 1e4; compute it as np.logaddexp(0, -m)")))
with report.case("[ref] the reference log-probabilities shift the margin"):
    _pair_loss_check(dpo_loss, "dpo_loss", direct_alignment.dpo_loss,
                     [_batch[0], _batch[1], _batch[0] + 1.0, _batch[1] - 0.5], 2.0,
                     hint="m = beta ((logp_c - ref_c) - (logp_r - ref_r))")
with report.case("[mean] the mean over a batch of 4 and its 1/B in the gradient"):
    _pair_loss_check(dpo_loss, "dpo_loss", direct_alignment.dpo_loss, _batch, 0.3,
                     hint="L is the mean over the batch, so each gradient entry carries 1/B")
report.score()


# %% dpo_loss__hidden points=7
# Hidden tests: random batches; training a tabular toy policy with your loss reaches (M3-4.5).
grading.require_attempted(dpo_loss)  # fails until dpo_loss is written
### BEGIN HIDDEN TESTS
report = grading.Report("dpo_loss", points=7)


def _implicit_reward_ref(logp, ref_logp, beta):
    """The course's implicit reward (M3-4.2) as a numpy array (the reference of exercise 3)."""
    return direct_alignment.dpo_implicit_reward(logp, ref_logp, beta).numpy()


_sub_dpo = {"dpo_implicit_reward": _implicit_reward_ref}
for seed in grading.seeds("dpo_loss", 3):
    rng = np.random.default_rng(seed)
    B = int(rng.integers(1, 30))
    args = [-rng.random(B) * 5 for _ in range(4)]
    beta = float(rng.uniform(0.05, 3))
    with report.case(f"random batch (seed={seed}, B={B}, beta={beta:.2f})"):
        out = grading.unpack(report.call(dpo_loss, *args, beta, substitute=_sub_dpo), "dpo_loss",
                             ("loss", "grad_chosen", "grad_rejected"))
        value, grads = _torch_loss(direct_alignment.dpo_loss, *args, beta=beta)
        report.require(grading.compare(out[0], value, "loss", atol=1e-8))
        report.require(grading.compare(out[1], grads[0], "grad_chosen", atol=1e-8))
        report.require(grading.compare(out[2], grads[1], "grad_rejected", atol=1e-8))
_large = [np.array([0.0, -800.0, -50.0, 0.0, -3.0]), np.array([-800.0, 0.0, 0.0, -50.0, -1.0]),
          np.zeros(5), np.zeros(5)]
with report.case("large margins (m = +-800, +-50, -2; beta = 1): a finite loss and its gradients"):
    out = grading.unpack(report.call(dpo_loss, *_large, 1.0, substitute=_sub_dpo), "dpo_loss",
                         ("loss", "grad_chosen", "grad_rejected"))
    value, grads = _torch_loss(direct_alignment.dpo_loss, *_large, beta=1.0)
    report.require(grading.compare(out[0], value, "loss", atol=1e-8))
    report.require(grading.compare(out[1], grads[0], "grad_chosen", atol=1e-8))
    report.require(grading.compare(out[2], grads[1], "grad_rejected", atol=1e-8))


def _train_tabular(loss_fn, data, pi_ref, beta, n_steps=150, lr=0.3, sub=None):
    """Adam on tabular logits with the student's loss and gradient (chain rule through log-softmax)."""
    logits = np.log(pi_ref).copy()
    m, v = np.zeros_like(logits), np.zeros_like(logits)
    x, yw, yl = data.x, data.chosen, data.rejected
    log_ref = np.log(pi_ref)
    for t in range(1, n_steps + 1):
        logp = logits - scipy.special.logsumexp(logits, axis=1, keepdims=True)
        out = grading.unpack(report.call(loss_fn, logp[x, yw], logp[x, yl], log_ref[x, yw],
                                         log_ref[x, yl], beta, substitute=sub),
                             "dpo_loss", ("loss", "grad_chosen", "grad_rejected"))
        G = np.zeros_like(logits)
        np.add.at(G, (x, yw), np.asarray(out[1], dtype=float))
        np.add.at(G, (x, yl), np.asarray(out[2], dtype=float))
        grad = G - np.exp(logp) * G.sum(axis=1, keepdims=True)  # through log-softmax
        m = 0.9 * m + 0.1 * grad
        v = 0.999 * v + 0.001 * grad ** 2
        logits -= lr * (m / (1 - 0.9 ** t)) / (np.sqrt(v / (1 - 0.999 ** t)) + 1e-8)
    p = np.exp(logits - logits.max(1, keepdims=True))
    return p / p.sum(1, keepdims=True)


for seed in grading.seeds("dpo_loss_training", 2):
    lm = toy_lm.make_toy_lm(seed, 4, 8)
    data = toy_lm.preference_data(lm.r_gold, 2000, np.random.default_rng(seed))
    target = direct_alignment.dpo_optimum(data, lm.pi_ref, 0.5)
    with report.case(f"DPO training on a toy LM (seed={seed}, 2000 comparisons, beta=0.5): "
                     "reaches pi_ref exp(r_BT / beta) / Z"):
        pi = _train_tabular(dpo_loss, data, lm.pi_ref, 0.5, sub=_sub_dpo)
        tv = 0.5 * np.abs(pi - target).sum(axis=1).max()
        if not tv < 1e-3:
            raise grading.GradingFailure(
                f"after 150 Adam steps with your loss the policy is {tv:.3g} (total variation) "
                "away from the closed form of exercise 2 with the Bradley-Terry reward (the "
                "reference gets below 1e-3)")
report.score()
### END HIDDEN TESTS


# %% [markdown] ipo_loss__intro
# ## Exercise 5 — the IPO loss: `ipo_loss` ★ (about 10 min, 6 points)
#
# IPO (M3-4.3) regresses the log-ratio margin onto a finite target:
#
# `L = mean_b (h_b - 1 / (2 beta))^2`, `h_b = (logp_chosen - ref_chosen) - (logp_rejected - ref_rejected)`.
#
# Return `(L, grad_chosen, grad_rejected)` as in exercise 4.
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[target]` The target is `1 / (2 beta)`, not `1 / beta`: the loss is 0 exactly at `h = 1 / (2 beta)`.
# * `[square]` It is a squared error, not an absolute one.
# * `[no-beta-in-h]` `beta` enters only through the target: `h` is the plain log-ratio margin.
#
# </details>
#
# <details><summary>Hint: the gradient of a mean of squares</summary>
#
# `dL/dh_b = 2 (h_b - 1 / (2 beta)) / B`, and `h_b` has slope `+1` in `logp_chosen[b]` and
# `-1` in `logp_rejected[b]`.
#
# </details>
#
# *Allowed:* numpy, scipy, torch. Everything else in course_lib is switched off while graded.
# *Graded on:* loss and gradients against the reference on random batches.


# %% ipo_loss__solution allow=[]
def ipo_loss(logp_chosen, logp_rejected, ref_chosen, ref_rejected, beta):
    """IPO loss (M3-4.3) ``(L, dL/dlogp_chosen (B,), dL/dlogp_rejected (B,))``."""
    ### BEGIN SOLUTION
    h = (logp_chosen - ref_chosen) - (logp_rejected - ref_rejected)  # (B,)
    diff = h - 1.0 / (2.0 * beta)
    g = 2.0 * diff / h.size
    return float(np.mean(diff ** 2)), g, -g
    ### END SOLUTION


# %% ipo_loss__visible points=2
# Visible tests: the minimum at the target, the squared error, beta only in the target.
report = grading.Report("ipo_loss", points=2)
_z = np.zeros(3)


def _ipo_target_message(out, args, beta):
    """A message if your (L, grad_chosen) are those of a squared error onto another target."""
    lc, lr, rc, rr = (np.asarray(a, dtype=float) for a in args)
    h = (lc - rc) - (lr - rr)
    loss, g = out[0], np.asarray(out[1], dtype=float)
    if np.ndim(loss) != 0 or g.shape != h.shape or not np.all(np.isfinite(g)):
        return None
    targets = h - h.size * g / 2  # dL/dh_b = 2 (h_b - c) / B: the target c of each entry
    c, want = float(np.mean(targets)), 1 / (2 * beta)
    if (np.ptp(targets) > 1e-9 or abs(float(loss) - np.mean((h - c) ** 2)) > 1e-9
            or abs(c - want) < 1e-9):
        return None
    # With h the same in every entry the loss is that of the target c and of 2 h - c: a right
    # loss with a sign-flipped gradient looks like another target. Name it only if h varies
    # and your loss is not already the one onto 1 / (2 beta).
    if np.ptp(h) == 0 or abs(float(loss) - np.mean((h - want) ** 2)) <= 1e-9:
        return None
    names = {"beta / 2": beta / 2, "1 / beta": 1 / beta, "beta": beta, "2 beta": 2 * beta,
             "0": 0.0, "1 / 2": 0.5}
    named = [n for n, v in names.items() if abs(c - v) < 1e-9]
    also = f" (= {' = '.join(named)} for beta = {beta:g})" if named else ""
    hint = " (in Python 1.0 / 2.0 * beta is beta / 2)" if "beta / 2" in named else ""
    return (
        f"your loss and gradient are those of the squared error onto the target {c:.6g}{also}, "
        f"not 1 / (2 beta) = {want:.6g}{hint}"
    )


with report.case("[target] h = 1 / (2 beta) = 2 for beta = 0.25: the loss is 0"):
    out = grading.unpack(report.call(ipo_loss, np.full(3, 2.0), _z, _z, _z, 0.25), "ipo_loss",
                         ("loss", "grad_chosen", "grad_rejected"))
    report.require(_ipo_target_message(out, (np.full(3, 2.0), _z, _z, _z), 0.25))
    report.require(grading.compare(out[0], 0.0, "loss", atol=1e-12, hint=(
        "the IPO target is 1 / (2 beta), Azar et al. eq. (17)")))


def _ipo_check(args, beta, hint=""):
    """Your loss and gradients against the reference (torch), after looking for a squared
    error onto another target; one call, recorded by this cell's report."""
    out = grading.unpack(report.call(ipo_loss, *args, beta), "ipo_loss",
                         ("loss", "grad_chosen", "grad_rejected"))
    report.require(_ipo_target_message(out, args, beta))
    value, grads = _torch_loss(direct_alignment.ipo_loss, *args, beta=beta)
    report.require(grading.compare(out[0], value, "loss", atol=1e-8, hint=hint))
    for got, want, name in zip(out[1:], grads, ("grad_chosen", "grad_rejected"), strict=True):
        report.require(grading.array_message(got, name, want.shape))
        report.require(grading.compare(got, want, name, atol=1e-8, hint=hint))
    return out


with report.case("[square] h = 0, beta = 0.25: loss (1 / (2 beta))^2 = 4, gradient -4 / B"):
    _ipo_check([_z, _z, _z, _z], 0.25)
with report.case("[no-beta-in-h] random batch, beta = 2"):
    _ipo_check(_batch, 2.0, hint="h is the log-ratio margin without beta")
report.score()


# %% ipo_loss__hidden points=4
# Hidden tests: random batches against the reference (value and gradients).
grading.require_attempted(ipo_loss)  # fails until ipo_loss is written
### BEGIN HIDDEN TESTS
report = grading.Report("ipo_loss", points=4)
for seed in grading.seeds("ipo_loss", 4):
    rng = np.random.default_rng(seed)
    B = int(rng.integers(1, 25))
    args = [-rng.random(B) * 4 for _ in range(4)]
    beta = float(rng.uniform(0.1, 3))
    with report.case(f"random batch (seed={seed}, B={B}, beta={beta:.2f})"):
        _ipo_check(args, beta)
report.score()
### END HIDDEN TESTS


# %% [markdown] kto_loss__intro
# ## Exercise 6 — the KTO loss: `kto_loss` ★★ (about 20 min, 9 points)
#
# KTO (M3-4.4) learns from single responses labelled desirable or not. With
# `h = logp - ref_logp` (shape `(B,)`) and the reference point
# `z0 = max(0, mean(kl_logp - kl_ref_logp))` computed from log-probabilities of mismatched
# pairs (shape `(B',)`) and treated as a **constant** (no gradient flows through it):
#
# `v_b = lambda_d sigmoid(beta (h_b - z0))` if `desirable[b]`, else `lambda_u sigmoid(beta (z0 - h_b))`,
#
# `L = mean_b (lambda_b - v_b)` with `lambda_b` the weight of `b`'s class.
# Return `(L, grad_logp, grad_kl_logp)`: the loss and its gradients with respect to `logp`
# `(B,)` and to `kl_logp` `(B',)`.
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[detach]` `z0` is a constant: `grad_kl_logp` is all zeros.
# * `[clamp]` `z0 = max(0, ...)`: a negative KL estimate is replaced by 0.
# * `[labels]` Desirable responses gain from a *larger* `h`, undesirable ones from a smaller one.
# * `[weights]` Use `lambda_d` and `lambda_u` in both `lambda_b` and `v_b`.
#
# </details>
#
# *Allowed:* numpy, scipy, torch. Everything else in course_lib is switched off while graded.
# *Graded on:* loss and gradients against the reference on random batches with both labels.


# %% kto_loss__solution allow=[]
def kto_loss(logp, ref_logp, desirable, kl_logp, kl_ref_logp, beta, lambda_d, lambda_u):
    """KTO loss (M3-4.4) ``(L, dL/dlogp (B,), dL/dkl_logp (B',))``; ``z0`` is detached."""
    ### BEGIN SOLUTION
    z0 = max(0.0, float(np.mean(kl_logp - kl_ref_logp)))  # a constant
    h = logp - ref_logp
    sign = np.where(desirable, 1.0, -1.0)  # desirable: sigmoid(beta (h - z0))
    lam = np.where(desirable, lambda_d, lambda_u)
    s = scipy.special.expit(sign * beta * (h - z0))
    loss = float(np.mean(lam - lam * s))
    grad = -lam * s * (1 - s) * sign * beta / h.size
    return loss, grad, np.zeros(np.shape(kl_logp))
    ### END SOLUTION


# %% kto_loss__visible points=2
# Visible tests: z0 detached and clamped, labels, weights.
report = grading.Report("kto_loss", points=2)


def _kto_check(args, beta, lambda_d, lambda_u, hint=""):
    out = grading.unpack(report.call(kto_loss, *args, beta, lambda_d, lambda_u), "kto_loss",
                         ("loss", "grad_logp", "grad_kl_logp"))
    lp, ref, good, kl, kl_ref = args
    ts = [torch.tensor(a, requires_grad=True) for a in (lp, kl)]
    value = direct_alignment.kto_loss(ts[0], ref, good, ts[1], kl_ref, beta, lambda_d=lambda_d,
                                      lambda_u=lambda_u)
    g_lp, g_kl = torch.autograd.grad(value, ts, allow_unused=True)
    g_kl = np.zeros(kl.shape) if g_kl is None else g_kl.numpy()
    good = np.asarray(good, dtype=bool)
    if np.ndim(out[0]) == 0 and not good.all():  # undesirable responses scored as desirable?
        z0 = max(0.0, float(np.mean(kl - kl_ref)))
        lam = np.where(good, lambda_d, lambda_u)
        as_good = float(np.mean(lam - lam * scipy.special.expit(beta * (lp - ref - z0))))
        right = float(value.detach())
        if abs(as_good - right) > 1e-8 and abs(float(out[0]) - as_good) < 1e-9:
            raise grading.GradingFailure(
                f"your loss {float(out[0]):.6g} scores all {good.size} responses as desirable, "
                f"v_b = lambda_b sigmoid(beta (h_b - z0)), the {int((~good).sum())} undesirable "
                f"ones included; they get lambda_u sigmoid(beta (z0 - h_b)) (L = {right:.6g})",
                hint=hint,
            )
    report.require(grading.compare(out[0], float(value.detach()), "loss", atol=1e-8, hint=hint))
    report.require(grading.compare(out[1], g_lp.numpy(), "grad_logp", atol=1e-8, hint=hint))
    report.require(grading.compare(out[2], g_kl, "grad_kl_logp", atol=1e-10, hint=hint))


_lp = np.array([-1.0, -2.0, -0.5, -1.5])
_ref = np.array([-1.5, -1.0, -1.0, -1.2])
_good = np.array([True, False, True, False])
with report.case("[detach] z0 > 0: no gradient flows into kl_logp"):
    _kto_check((_lp, _ref, _good, np.array([-0.2, -0.4, -0.1]), np.array([-1.0, -1.2, -0.9])),
               1.0, 1.0, 1.0, hint="z0 is a constant (detached): grad_kl_logp = 0")
with report.case("[clamp] a negative KL estimate: z0 = 0"):
    _kto_check((_lp, _ref, _good, np.array([-3.0, -2.5, -4.0]), np.array([-1.0, -1.2, -0.9])),
               2.0, 1.0, 1.0, hint="z0 = max(0, mean(kl_logp - kl_ref_logp))")
with report.case("[labels] all desirable, then all undesirable"):
    for flag in (True, False):
        _kto_check((_lp, _ref, np.full(4, flag), _lp[:3], _ref[:3]), 1.5, 1.0, 1.0, hint=(
            "desirable: sigmoid(beta (h - z0)); undesirable: sigmoid(beta (z0 - h))"))
with report.case("[weights] lambda_d = 1.0, lambda_u = 1.5"):
    _kto_check((_lp, _ref, _good, _lp[:3], _ref[:3]), 0.7, 1.0, 1.5,
               hint="L = mean(lambda_y - v), v = lambda_y sigmoid(...)")
report.score()


# %% kto_loss__hidden points=7
# Hidden tests: random batches (mixed labels, z0 positive or clamped, several weights).
grading.require_attempted(kto_loss)  # fails until kto_loss is written
### BEGIN HIDDEN TESTS
report = grading.Report("kto_loss", points=7)
for seed in grading.seeds("kto_loss", 5):
    rng = np.random.default_rng(seed)
    B, Bk = int(rng.integers(2, 20)), int(rng.integers(1, 10))
    lp, ref = -rng.random(B) * 4, -rng.random(B) * 4
    kl, kl_ref = -rng.random(Bk) * 3, -rng.random(Bk) * 3
    good = rng.random(B) < 0.5
    beta, ld, lu = float(rng.uniform(0.1, 3)), float(rng.uniform(0.5, 2)), float(rng.uniform(0.5, 2))
    with report.case(f"random batch (seed={seed}, B={B}, beta={beta:.2f}, lambda_d={ld:.2f}, "
                     f"lambda_u={lu:.2f})"):
        _kto_check((lp, ref, good, kl, kl_ref), beta, ld, lu)
report.score()
### END HIDDEN TESTS


# %% [markdown] reward_model_weights__intro
# ## Exercise 7 — RLHF stage 1, the reward model: `reward_model_weights` ★★ (about 15 min, 9 points)
#
# Annotators compared `n` pairs of responses; `F_chosen[i]` and `F_rejected[i]` (shape
# `(n, K)`) are the features of the preferred and the other response. Fit the linear reward
# model `r_w = w . phi` (M3-2.1) by minimising the mean Bradley-Terry negative log-likelihood
# plus a ridge term,
#
# `L(w) = mean_i log(1 + exp(-(F_chosen[i] - F_rejected[i]) @ w)) + (l2 / 2) ||w||^2`,
#
# and return `w` of shape `(K,)`. The objective is strictly convex for `l2 > 0`, so it has
# one minimiser; any method that reaches it works. **Required precision**: the tests check
# optimality itself, `L(w)` within `1e-8` of the minimum and every component of the gradient of
# `L` at your `w` at most `1e-4` in size (then `w` is within about `1e-3` of the minimiser, which
# is checked too). `scipy.optimize.minimize` at its default settings reaches this; a few
# gradient steps do not.
#
# <details><summary>Hint: the gradient and an optimiser</summary>
#
# With `m_i = (F_chosen[i] - F_rejected[i]) @ w`, the gradient is
# `-mean_i sigmoid(-m_i) (F_chosen[i] - F_rejected[i]) + l2 w`. Newton's method converges in a
# few steps; or `scipy.optimize.minimize(fun, np.zeros(K), jac=True, method="L-BFGS-B",
# options={"gtol": 1e-12, "ftol": 1e-15, "maxiter": 10_000})` with `fun` returning
# `(L, gradient)`; `np.logaddexp(0, -m)` is a stable `log(1 + exp(-m))`.
#
# </details>
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[chosen-rejected]` The chosen response should get the higher reward: `m = (F_chosen - F_rejected) @ w`.
# * `[ridge]` Include `(l2 / 2) ||w||^2`: with separable data the weights would grow without bound.
# * `[mean]` Average the log-likelihood over the `n` pairs (a sum changes the balance with `l2`).
# * `[converge]` Optimise to convergence (gradient components at most `1e-4`), not a few
#   gradient steps.
#
# </details>
#
# *Allowed:* numpy, scipy. Everything else in course_lib is switched off while graded.
# *Graded on:* the weights against the reference on seeded preference data, and the gradient of
# `L` at your `w` being zero.


# %% reward_model_weights__solution allow=[]
def reward_model_weights(F_chosen, F_rejected, l2):
    """Linear Bradley-Terry reward model (M3-2.1): the minimiser ``w (K,)`` of the ridge loss."""
    ### BEGIN SOLUTION
    D = F_chosen - F_rejected  # (n, K)
    n, K = D.shape

    def loss_grad(w):
        m = D @ w
        loss = np.mean(np.logaddexp(0.0, -m)) + 0.5 * l2 * w @ w
        grad = -(scipy.special.expit(-m) @ D) / n + l2 * w
        return loss, grad

    res = scipy.optimize.minimize(loss_grad, np.zeros(K), jac=True, method="L-BFGS-B",
                                  options={"gtol": 1e-12, "ftol": 1e-15, "maxiter": 10_000})
    return res.x
    ### END SOLUTION


# %% reward_model_weights__visible points=2
# Visible tests: a symmetric two-pair problem by hand, separable data, sum vs mean, convergence.
report = grading.Report("reward_model_weights", points=2)


def _rm_ref(Fc, Fr, l2):
    y = np.ones(Fc.shape[0])
    return reward_learning.fit_reward_from_preferences(Fc[:, None], Fr[:, None], y, l2=l2,
                                                       max_iter=200)


def _without_ridge_note(Fc, Fr, l2):
    """If the same pairs with l2 = 0 have a minimiser and your w there is it, say so; else ''."""
    D = Fc - Fr
    if l2 <= 0:
        return ""

    def grad0(v):
        return -(scipy.special.expit(-(D @ v)) @ D) / D.shape[0]

    fit = scipy.optimize.minimize(
        lambda v: (np.mean(np.logaddexp(0.0, -(D @ v))), grad0(v)), np.zeros(D.shape[1]),
        jac=True, method="L-BFGS-B", options={"gtol": 1e-12, "ftol": 1e-15, "maxiter": 10_000})
    s = scipy.special.expit(D @ fit.x)
    curvature = np.linalg.eigvalsh((D * (s * (1 - s))[:, None]).T @ D / D.shape[0]).min()
    if not (np.abs(grad0(fit.x)).max() < 1e-7 and curvature > 1e-4):
        return ""  # separable pairs (a flat valley at infinity): no minimiser without the ridge
    try:
        w0 = np.asarray(report.call(reward_model_weights, Fc, Fr, 0.0), dtype=float)
    except grading.GradingFailure:
        return ""
    if w0.shape != fit.x.shape or not np.all(np.isfinite(w0)):
        return ""
    g0 = np.abs(grad0(w0)).max()
    if g0 > 1e-4 or np.abs(w0 - fit.x).max() > 1e-3:
        return ""
    return (
        f"; with l2 = 0 on the same pairs your w is the minimiser (largest gradient component "
        f"{g0:.2g}): the difference comes with the ridge, so check (l2 / 2) ||w||^2 in L, l2 w "
        "in its gradient, and that the log-likelihood is the mean (a sum weighs the ridge n "
        "times less)"
    )


def _rm_check(Fc, Fr, l2, hint=""):
    """Optimality (L within 1e-8 of its minimum, gradient <= 1e-4), then w within 1e-3."""
    w = report.call(reward_model_weights, Fc, Fr, l2)
    report.require(grading.array_message(w, "w", (Fc.shape[1],)))
    D, w_ref = Fc - Fr, _rm_ref(Fc, Fr, l2)

    def L(v):
        return np.mean(np.logaddexp(0.0, -(D @ v))) + 0.5 * l2 * v @ v

    gap = L(w) - L(w_ref)
    nll_grad = -(scipy.special.expit(-(D @ w)) @ D) / D.shape[0]
    grad = np.abs(nll_grad + l2 * w).max()
    if gap > 1e-8 or grad > 1e-4:
        grad2 = np.abs(nll_grad + 2 * l2 * w).max()  # of mean ... + l2 ||w||^2
        if l2 > 0 and grad2 < 1e-6 and grad > 100 * grad2:
            note = (f"; your w minimises mean_i log(1 + exp(-m_i)) + l2 ||w||^2 instead (its "
                    f"gradient there is {grad2:.2g}): the ridge term is counted twice, (M3-2.1) "
                    "has (l2 / 2) ||w||^2, whose gradient is l2 w")
        else:
            note = _without_ridge_note(Fc, Fr, l2)
        raise grading.GradingFailure(
            f"w does not minimise L: L(w) = {L(w):.8g} is {gap:.3g} above the minimum "
            f"{L(w_ref):.8g} and the largest gradient component is {grad:.3g} (required: at "
            f"most 1e-8 and 1e-4){note}", hint=hint)
    report.require(grading.compare(w, w_ref, "w", atol=1e-3, hint=hint))
    return w


with report.case("[chosen-rejected] chosen responses have feature 0 = 1, rejected 0"):
    w = _rm_check(np.array([[1.0, 0.0], [1.0, 1.0]]), np.array([[0.0, 0.0], [0.0, 1.0]]), 0.1)
    if w[0] <= 0:
        raise grading.GradingFailure(f"w[0] = {w[0]:.3g}: feature 0 marks the chosen responses, "
                                     "so its weight must be positive")
with report.case("[ridge] separable data, l2 = 0.5: finite weights"):
    _rm_check(np.eye(3), np.zeros((3, 3)), 0.5, hint="the ridge term keeps w finite")
_rng = np.random.default_rng(5)
_Fc, _Fr = _rng.normal(size=(40, 3)), _rng.normal(size=(40, 3))
with report.case("[mean] 40 random pairs, l2 = 0.05: the mean, not the sum, of the log-likelihood"):
    _rm_check(_Fc + np.array([0.5, 0, 0]), _Fr, 0.05, hint="L = mean_i ... + (l2 / 2) ||w||^2")
with report.case("[converge] 40 random pairs, l2 = 1e-3: optimised to convergence"):
    _rm_check(_Fc + np.array([0.3, -0.2, 0]), _Fr, 1e-3, hint="iterate until the gradient vanishes")
report.score()


# %% reward_model_weights__hidden points=7
# Hidden tests: preference data from toy LMs (BT annotators), several l2; zero gradient at w.
grading.require_attempted(reward_model_weights)  # fails until it is written
### BEGIN HIDDEN TESTS
report = grading.Report("reward_model_weights", points=7)
for seed, l2 in zip(grading.seeds("reward_model_weights", 4), (1e-3, 1e-2, 0.1, 1.0), strict=True):
    lm = toy_lm.make_toy_lm(seed, 4, 12)
    data = toy_lm.preference_data(lm.r_gold, 500, np.random.default_rng(seed), pi=lm.pi_ref)
    Fc, Fr = lm.phi[data.x, data.chosen], lm.phi[data.x, data.rejected]
    with report.case(f"toy LM preferences (seed={seed}, 500 pairs, l2={l2}): L at its minimum"):
        _rm_check(Fc, Fr, l2)
report.score()
### END HIDDEN TESTS


# %% [markdown] kl_shaped_reward__intro
# ## Exercise 8 — RLHF stage 2, the KL-shaped reward: `kl_shaped_reward` ★ (about 5 min, 5 points)
#
# The objective (M3-2.2) is the expectation under `pi` of the KL-shaped reward (M3-2.3)
#
# `A[x, y] = r[x, y] - beta (log_pi[x, y] - log_pi_ref[x, y])`.
#
# Return `A` (the shape of `r`). Check: `sum_y pi[x, y] A[x, y]` is the per-prompt objective
# `E_pi r - beta KL(pi || pi_ref)`.
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[reverse-kl]` The penalty is the log-ratio `log pi - log pi_ref` of the *policy* to the
#   reference (reverse KL, `KL(pi || pi_ref)`), not `log pi_ref - log pi` and not a
#   forward-KL term `(pi_ref / pi) log(pi_ref / pi)`.
# * `[beta]` Multiply the log-ratio by `beta`.
#
# </details>
#
# *Allowed:* numpy. Everything else in course_lib is switched off while graded.
# *Graded on:* values on toy models, and `sum_y pi A` against `E_pi r - beta KL(pi || pi_ref)`.


# %% kl_shaped_reward__solution allow=[]
def kl_shaped_reward(r, log_pi, log_pi_ref, beta):
    """The KL-shaped reward (M3-2.3) ``r - beta (log_pi - log_pi_ref)``, the shape of ``r``."""
    ### BEGIN SOLUTION
    return r - beta * (log_pi - log_pi_ref)
    ### END SOLUTION


# %% kl_shaped_reward__visible points=1
# Visible tests: its expectation is the objective; beta scales the penalty.
report = grading.Report("kl_shaped_reward", points=1)


def _shaped_check(lm, pi, beta, hint=""):
    A = report.call(kl_shaped_reward, lm.r_gold, np.log(pi), np.log(lm.pi_ref), beta)
    report.require(grading.array_message(A, "A", lm.shape))
    log_ratio = np.log(pi) - np.log(lm.pi_ref)
    if np.allclose(A, lm.r_gold - beta * pi * log_ratio, atol=1e-10) and not np.allclose(
            pi * log_ratio, log_ratio, atol=1e-6):
        raise grading.GradingFailure(
            "your A is r - beta pi (log pi - log pi_ref): the penalty carries the weight pi of "
            "the KL's summand; the shaped reward of one response is r - beta (log pi - "
            "log pi_ref) (M3-2.3), and the expectation sum_y pi A puts the weights pi in")
    per_prompt = (pi * A).sum(axis=1)
    want = (pi * lm.r_gold).sum(1) - beta * toy_lm.kl_divergence(pi, lm.pi_ref)
    report.require(grading.compare(per_prompt, want, "sum_y pi A", atol=1e-8, hint=hint))
    report.require(grading.compare(A, toy_lm.kl_shaped_reward(lm.r_gold, np.log(pi),
                                                              np.log(lm.pi_ref), beta), "A",
                                   atol=1e-10, hint=hint))


_lm = toy_lm.make_toy_lm(1, 3, 5)
_pi = toy_lm.kl_regularized_optimum(_lm.pi_ref, _lm.r_gold, 2.0)
with report.case("[reverse-kl] sum_y pi A = E_pi r - beta KL(pi || pi_ref), beta = 0.5"):
    _shaped_check(_lm, _pi, 0.5, hint="A = r - beta (log pi - log pi_ref)")
with report.case("[beta] the same with beta = 3"):
    _shaped_check(_lm, _pi, 3.0, hint="the log-ratio is multiplied by beta")
report.score()


# %% kl_shaped_reward__hidden points=4
# Hidden tests: random policies on seeded toy models, several beta.
grading.require_attempted(kl_shaped_reward)  # fails until it is written
### BEGIN HIDDEN TESTS
report = grading.Report("kl_shaped_reward", points=4)
for seed, beta in zip(grading.seeds("kl_shaped_reward", 3), (0.1, 1.0, 5.0), strict=True):
    lm = toy_lm.make_toy_lm(seed, 4, 7)
    pi = np.random.default_rng(seed).dirichlet(np.ones(7), size=4)
    with report.case(f"toy LM (seed={seed}), a random policy, beta={beta}"):
        _shaped_check(lm, pi, beta)
report.score()
### END HIDDEN TESTS


# %% [markdown] rlhf_policy_step__intro
# ## Exercise 9 — one RLHF policy step, stage by stage: `rlhf_policy_step` ★★★ (about 30 min, 12 points)
#
# The feature policy (M3-2.5) is `pi_theta[x, y] ∝ pi_ref[x, y] exp(theta @ phi[x, y])`, one
# weight vector `theta` `(K,)` for all prompts. One RLHF step runs the three stages of the
# pipeline at the current `theta`:
#
# 1. **reward model**: fit the linear reward on the comparisons (exercise 7) and score every
#    response, `r` of shape `(X, Y)`;
# 2. **KL-shaped reward**: `A` `(X, Y)` (exercise 8) at the current `pi_theta`;
# 3. **policy loss**: `L(theta) = -sum_x rho[x] sum_y pi_theta[x, y] A[x, y]` with `A` held
#    fixed (M3-2.4); its gradient is `-grad J_beta(theta)`. Derive it by hand (what is the
#    gradient of `pi_theta[x, y]` for this softmax policy?) or use torch autograd with `A`
#    detached;
#
# and return `theta_new = theta - lr * grad L` (shape `(K,)`). **Call your functions of
# exercises 7 and 8** for stages 1 and 2 (the grader swaps in the reference versions to grade
# stage 3, and uses yours to tell you which stage goes wrong first).
#
# <details><summary>Hint: the calls of stages 1 and 2, and the gradient of stage 3</summary>
#
# `w = reward_model_weights(F_chosen, F_rejected, l2)`, `r = phi @ w`;
# `A = kl_shaped_reward(r, log_pi, np.log(pi_ref), beta)` with `log_pi` the log-softmax over
# `y` of `log pi_ref + phi @ theta`. By hand,
# `grad L = -sum_x rho[x] sum_y pi[x, y] A[x, y] (phi[x, y] - phi_bar[x])` with
# `phi_bar[x] = sum_y pi[x, y] phi[x, y]` (one `np.einsum`).
#
# </details>
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[descent]` `L` is a loss: step *against* its gradient, `theta - lr * grad`.
# * `[weights-pi]` Weight by the current `pi_theta`, not by `pi_ref` and not unweighted.
# * `[rho]` Weight the prompts by `rho` (the tests use a non-uniform one).
# * `[log-softmax]` `log_pi` is `log pi_ref + phi @ theta` minus each prompt's log-normaliser.
#
# </details>
#
# *Allowed:* numpy, scipy, torch. Everything else in course_lib is switched off while graded.
# *Graded on:* `theta_new` with the reference stages 1 and 2 swapped in, against the
# reference step and against finite differences of `J_beta`; repeated steps reach the closed
# form. Stage-wise blame (no points): with your own stages, the first stage that differs.


# %% rlhf_policy_step__solution allow=[]
def rlhf_policy_step(theta, phi, pi_ref, rho, F_chosen, F_rejected, beta, lr, l2):
    """One RLHF step of the feature policy (M3-2.3)-(M3-2.5); returns ``theta_new`` ``(K,)``."""
    ### BEGIN SOLUTION
    w = reward_model_weights(F_chosen, F_rejected, l2)  # stage 1
    r = phi @ w  # (X, Y)
    z = np.log(pi_ref) + phi @ theta  # (X, Y) logits
    log_pi = z - scipy.special.logsumexp(z, axis=1, keepdims=True)
    A = kl_shaped_reward(r, log_pi, np.log(pi_ref), beta)  # stage 2
    pi = np.exp(log_pi)
    phi_bar = np.einsum("xy,xyk->xk", pi, phi)  # (X, K)
    grad = -np.einsum("x,xy,xyk->k", rho, pi * A, phi - phi_bar[:, None, :])  # stage 3
    return theta - lr * grad
    ### END SOLUTION


# %% rlhf_policy_step__visible points=3
# Visible tests: one step on a small toy LM (reference stages swapped in), against finite differences.
report = grading.Report("rlhf_policy_step", points=3)
_sub_rlhf = {"reward_model_weights": _rm_ref, "kl_shaped_reward": toy_lm.kl_shaped_reward}


def _rlhf_setting(seed, X=3, Y=5):
    lm = toy_lm.make_toy_lm(seed, X, Y)
    data = toy_lm.preference_data(lm.r_gold, 300, np.random.default_rng(seed), pi=lm.pi_ref)
    rho = np.random.default_rng(seed + 1).dirichlet(np.ones(X) * 2)
    return lm, rho, lm.phi[data.x, data.chosen], lm.phi[data.x, data.rejected]


def _rlhf_ref_step(theta, lm, rho, Fc, Fr, beta, lr, l2):
    w = _rm_ref(Fc, Fr, l2)
    r = lm.phi @ w
    pol = toy_lm.FeaturePolicy(lm.phi, lm.pi_ref, theta)
    log_pi = pol.log_probs()
    A = toy_lm.kl_shaped_reward(torch.tensor(r), log_pi, torch.log(torch.tensor(lm.pi_ref)), beta)
    toy_lm.policy_loss(log_pi, A, rho).backward()
    return theta - lr * pol.theta.grad.numpy(), r


def _J(theta, lm, rho, r, beta):
    z = np.log(lm.pi_ref) + lm.phi @ theta
    pi = np.exp(z - scipy.special.logsumexp(z, axis=1, keepdims=True))
    return toy_lm.kl_regularized_objective(pi, lm.pi_ref, r, beta, rho)


def _pi_ref_weights_message(out, want, theta, lm, rho, r, beta, lr):
    """A message if theta_new is the step weighted by pi_ref instead of the current pi_theta
    (in sum_y pi A (phi - phi_bar) and in phi_bar), else None."""
    z = np.log(lm.pi_ref) + lm.phi @ theta
    log_pi = z - scipy.special.logsumexp(z, axis=1, keepdims=True)
    A = r - beta * (log_pi - np.log(lm.pi_ref))  # (X, Y), at the current pi_theta
    phi_bar = np.einsum("xy,xyk->xk", lm.pi_ref, lm.phi)
    grad = -np.einsum("x,xy,xyk->k", rho, lm.pi_ref * A, lm.phi - phi_bar[:, None, :])
    alt = theta - lr * grad
    out = np.asarray(out, dtype=float)
    if np.allclose(out, alt, atol=1e-7) and not np.allclose(alt, want, atol=1e-6):
        return ("your theta_new is the step with pi_ref's weights: pi_ref in place of pi_theta "
                "in sum_y pi[x, y] A[x, y] (phi[x, y] - phi_bar[x]) and in phi_bar; the gradient "
                "is taken at the current policy pi_theta = softmax(log pi_ref + phi @ theta) "
                "(M3-2.5)")
    return None


def _logits_without_ref_message(out, want, theta, lm, rho, r, beta, lr):
    """A message if theta_new is the step of the policy softmax(phi @ theta), the logits
    without log pi_ref (the rest of the step as the reference's), else None."""
    z = lm.phi @ theta
    log_pi = z - scipy.special.logsumexp(z, axis=1, keepdims=True)
    pi = np.exp(log_pi)
    A = r - beta * (log_pi - np.log(lm.pi_ref))
    phi_bar = np.einsum("xy,xyk->xk", pi, lm.phi)
    alt = theta + lr * np.einsum("x,xy,xyk->k", rho, pi * A, lm.phi - phi_bar[:, None, :])
    out = np.asarray(out, dtype=float)
    if np.allclose(out, alt, atol=1e-7) and not np.allclose(alt, want, atol=1e-6):
        return ("your theta_new is the step of the policy softmax(phi @ theta), whose logits "
                "leave out log pi_ref: the feature policy (M3-2.5) is pi_theta proportional to "
                "pi_ref exp(theta . phi), logits log pi_ref + phi @ theta")
    return None


def _step_check(seed, theta, beta, lr, l2=1e-3, hint=""):
    lm, rho, Fc, Fr = _rlhf_setting(seed)
    out = report.call(rlhf_policy_step, theta, lm.phi, lm.pi_ref, rho, Fc, Fr, beta, lr, l2,
                      substitute=_sub_rlhf)
    report.require(grading.array_message(out, "theta_new", theta.shape))
    want, r = _rlhf_ref_step(theta, lm, rho, Fc, Fr, beta, lr, l2)
    report.require(_pi_ref_weights_message(out, want, theta, lm, rho, r, beta, lr))
    report.require(_logits_without_ref_message(out, want, theta, lm, rho, r, beta, lr))
    report.require(grading.compare(out, want, "theta_new", atol=1e-7, hint=(
        "with the reference reward model and KL-shaped reward swapped in, the difference is in "
        "stage 3 (the policy loss and its gradient step). " + hint)))
    return out, lm, rho, r


with report.case("[descent] one step from theta = 0 raises J_beta"):
    out, lm, rho, r = _step_check(0, np.zeros(4), 0.5, 0.1, hint="theta_new = theta - lr grad L")
    if _J(out, lm, rho, r, 0.5) <= _J(np.zeros(4), lm, rho, r, 0.5):
        raise grading.GradingFailure("your step lowers the objective J_beta: step against the "
                                     "gradient of the loss L = -J_beta")
with report.case("[weights-pi] [log-softmax] a step from theta = (0.5, -0.3, 0.2, 0.1): pi_theta "
                 "differs from pi_ref"):
    _step_check(1, np.array([0.5, -0.3, 0.2, 0.1]), 0.5, 0.2,
                hint="weight by pi_theta = softmax(log pi_ref + phi @ theta) over each prompt")
with report.case("[rho] non-uniform prompt weights rho: finite differences of J_beta"):
    theta0 = np.array([0.2, 0.1, -0.4, 0.3])
    out, lm, rho, r = _step_check(2, theta0, 1.0, 1e-3, hint="weight each prompt by rho[x]")
    eps = 1e-6
    fd = np.array([(_J(theta0 + eps * e, lm, rho, r, 1.0) - _J(theta0 - eps * e, lm, rho, r, 1.0))
                   / (2 * eps) for e in np.eye(4)])
    report.require(grading.compare((out - theta0) / 1e-3, fd, "(theta_new - theta) / lr",
                                   atol=1e-5, hint="the step is lr times the gradient of J_beta"))
report.score()


# %% rlhf_policy_step__hidden points=9
# Hidden tests: steps on toy LMs (reference stages), 200 steps reach the closed form; stage blame.
grading.require_attempted(rlhf_policy_step)  # fails until rlhf_policy_step is written
### BEGIN HIDDEN TESTS
report = grading.Report("rlhf_policy_step", points=9)
for seed, beta in zip(grading.seeds("rlhf_policy_step", 3), (0.3, 1.0, 2.0), strict=True):
    theta = np.random.default_rng(seed).normal(size=4) * 0.5
    with report.case(f"one step on a toy LM (seed={seed}, beta={beta}), reference stages 1-2"):
        _step_check(seed, theta, beta, 0.3, l2=0.01)
lm, rho, Fc, Fr = _rlhf_setting(11, X=4, Y=6)
with report.case("200 steps from theta = 0 (beta = 0.5, lr = 2) reach the closed form (M3-3.1)"):
    theta = np.zeros(4)
    for _ in range(200):
        theta = report.call(rlhf_policy_step, theta, lm.phi, lm.pi_ref, rho, Fc, Fr, 0.5, 2.0,
                            1e-3, substitute=_sub_rlhf)
        report.require(grading.array_message(theta, "theta_new", (4,)))
    w = _rm_ref(Fc, Fr, 1e-3)
    report.require(grading.compare(theta, w / 0.5, "theta after 200 steps", atol=1e-4, hint=(
        "the optimum of the feature policy for r = phi @ w is theta = w / beta")))

# Stage-wise blame (no points): your own stages 1 and 2 with your step.
lm, rho, Fc, Fr = _rlhf_setting(5)
theta0 = np.array([0.3, -0.1, 0.2, 0.0])
want, r_ref = _rlhf_ref_step(theta0, lm, rho, Fc, Fr, 0.5, 0.2, 1e-3)
try:
    own = report.call(rlhf_policy_step, theta0, lm.phi, lm.pi_ref, rho, Fc, Fr, 0.5, 0.2, 1e-3)
    own_ok = grading.compare(own, want, "theta_new", atol=1e-7) is None
except grading.GradingFailure:
    own_ok = False
if not own_ok:
    stage = "stage 3, the policy loss and its gradient step (this exercise)"
    try:
        w_own = report.call(reward_model_weights, Fc, Fr, 1e-3)
        if grading.compare(w_own, _rm_ref(Fc, Fr, 1e-3), "w", atol=1e-5) is not None:
            stage = "stage 1, the reward model (exercise 7)"
        else:
            z = np.log(lm.pi_ref) + lm.phi @ theta0
            log_pi = z - scipy.special.logsumexp(z, axis=1, keepdims=True)
            A_own = report.call(kl_shaped_reward, r_ref, log_pi, np.log(lm.pi_ref), 0.5)
            A_ref = toy_lm.kl_shaped_reward(r_ref, log_pi, np.log(lm.pi_ref), 0.5)
            if grading.compare(A_own, A_ref, "A", atol=1e-8) is not None:
                stage = "stage 2, the KL-shaped reward (exercise 8)"
    except grading.GradingFailure:
        stage = "an earlier stage that raised an error (exercise 7 or 8)"
    report.notes.append(
        "with your own reward model and KL-shaped reward, your step differs from the reference "
        f"step; the first stage that differs is {stage}. Each stage is graded in its own "
        "exercise: no points lost here for the others.")
report.score()
### END HIDDEN TESTS


# %% [markdown] constraint_metrics__intro
# ## Exercise 10 — trajectory constraint metrics: `constraint_metrics` ★★ (about 15 min, 8 points)
#
# Given the costs `c_1, ..., c_N` of `N` sampled episodes (shape `(N,)`, equally likely), a
# budget `d` and a tail fraction `alpha` in `(0, 1]`, return the three statistics that a
# budget, a chance and a CVaR constraint bound (M3-7.2)-(M3-7.4):
#
# * `expected`: the mean cost `E[c]`;
# * `violation`: `Pr(c > d)`, the fraction of episodes **strictly** above the budget;
# * `cvar`: `CVaR_alpha(c)`, the mean of the worst `alpha` fraction of the probability mass,
#   the **upper** tail (large cost is bad). Each episode carries mass `1 / N`; the tail is
#   filled from the costliest episode down, and the episode at its boundary counts only with
#   the *fraction* of its mass that still fits: e.g.
#   `CVaR_0.3([0, 1, 2, 3]) = (3 * 0.25 + 2 * 0.05) / 0.3`. `CVaR_1 = E[c]`.
#
# Return the tuple `(expected, violation, cvar)` of floats.
#
# <details><summary>Hint: the tail weights without a loop</summary>
#
# Sort the costs in decreasing order; the `k`-th of them (from 0) has mass `k / N` before it,
# so its weight in the tail is `min(1 / N, max(0, alpha - k / N))` (`np.minimum`, `np.clip`),
# and `CVaR = sum_k weight_k c_k / alpha`.
#
# </details>
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[upper-tail]` CVaR averages the *largest* costs, not the smallest.
# * `[strict]` `Pr(c > d)` counts episodes strictly above `d` (a cost equal to `d` is within budget).
# * `[fraction]` When `alpha N` is not an integer, only a fraction of the boundary episode counts.
# * `[not-var]` CVaR is a tail *mean*, not the quantile (VaR) itself.
#
# </details>
#
# *Allowed:* numpy. Everything else in course_lib is switched off while graded.
# *Graded on:* the three statistics against `course_lib.constraint_metrics` on seeded samples
# (continuous, integer-valued with ties, `alpha` from `0.01` to `1`).


# %% constraint_metrics__solution allow=[]
def constraint_metrics(costs, budget, alpha):
    """``(E[c], Pr(c > budget), CVaR_alpha(c))`` of a cost sample ``(N,)`` (M3-7.2)-(M3-7.4)."""
    ### BEGIN SOLUTION
    c = np.sort(np.asarray(costs, dtype=float))[::-1]  # decreasing
    N = c.size
    before = np.arange(N) / N  # mass of the strictly larger episodes
    take = np.minimum(1.0 / N, np.clip(alpha - before, 0.0, None))  # mass inside the tail
    return float(c.mean()), float(np.mean(c > budget)), float(c @ take / alpha)
    ### END SOLUTION


# %% constraint_metrics__visible points=2
# Visible tests: [0, 1, 2, 3] by hand; ties at the budget; alpha = 1.
report = grading.Report("constraint_metrics", points=2)


def _metrics_check(costs, budget, alpha, hint=""):
    out = grading.unpack(report.call(constraint_metrics, costs, budget, alpha),
                         "constraint_metrics", ("expected", "violation", "cvar"))
    ref = cm.constraint_metrics(costs, budget, alpha)
    for got, want, name in zip(out, (ref.expected, ref.violation_probability, ref.cvar),
                               ("expected", "violation", "cvar"), strict=True):
        report.require(grading.compare(got, want, name, atol=1e-10, hint=hint))


_c4 = np.array([2.0, 0.0, 3.0, 1.0])
with report.case("[upper-tail] [fraction] costs (2, 0, 3, 1), alpha = 0.3: CVaR = (3 * 0.25 + "
                 "2 * 0.05) / 0.3"):
    _metrics_check(_c4, 1.5, 0.3, hint="the worst 30% of the mass: all of the 3 and a fifth of the 2")
with report.case("[strict] costs (1, 1, 2, 0) with budget 1: Pr(c > 1) = 1/4"):
    _metrics_check(np.array([1.0, 1.0, 2.0, 0.0]), 1.0, 0.5, hint="strictly above the budget")
with report.case("[not-var] costs 0..9, alpha = 0.2: CVaR is the mean of the two largest, 8.5"):
    _metrics_check(np.arange(10.0), 5.0, 0.2, hint="a tail mean, not the 80% quantile")
with report.case("alpha = 1: CVaR = E[c]"):
    _metrics_check(_c4, 0.5, 1.0)
report.score()


# %% constraint_metrics__hidden points=6
# Hidden tests: seeded samples (continuous, integer with ties), alpha in [0.01, 1].
grading.require_attempted(constraint_metrics)  # fails until it is written
### BEGIN HIDDEN TESTS
report = grading.Report("constraint_metrics", points=6)
for k, seed in enumerate(grading.seeds("constraint_metrics", 6)):
    rng = np.random.default_rng(seed)
    N = int(rng.integers(5, 300))
    costs = rng.exponential(size=N) if k % 2 else rng.poisson(1.5, size=N).astype(float)
    alpha = float([0.01, 0.05, 0.1, 0.37, 0.5, 1.0][k])
    budget = float(np.quantile(costs, 0.7)) if k % 2 else 2.0
    with report.case(f"sample of {N} ({'exponential' if k % 2 else 'Poisson, ties'}), "
                     f"budget {budget:.3g}, alpha={alpha}"):
        _metrics_check(costs, budget, alpha)
report.score()
### END HIDDEN TESTS


# %% [markdown] q_dpo__intro
# ## Question 1 — what DPO converges to ★ (about 5 min, 2 points)
#
# A tabular toy policy is trained with DPO to convergence on a fixed set of comparisons, in
# which every pair of responses of each prompt was compared many times (so the Bradley-Terry
# fit exists). Which statement is true?
#
# * **a)** It converges to the response the annotators preferred most often, for each prompt,
#   with probability one, whatever `beta` is.
# * **b)** It converges to `pi_ref exp(r_BT / beta) / Z`, where `r_BT` is the Bradley-Terry
#   maximum-likelihood reward of the same comparisons: the optimum of the KL-regularised
#   objective for that reward.
# * **c)** It converges to `pi_ref` itself, because the DPO loss contains the reference
#   log-probabilities and is minimised when the log-ratios vanish.
# * **d)** It converges to `pi_ref exp(r_gold / beta) / Z` with the annotators' true reward,
#   for any amount of data.
#
# Set `answer_dpo` to the letter of your choice, e.g. `answer_dpo = "a"`.


# %% q_dpo__answer
# Replace the next line by answer_dpo = "<letter>", one of "a", "b", "c", "d".
### BEGIN SOLUTION
answer_dpo = "b"
### END SOLUTION


# %% q_dpo__hidden points=2
# Hidden test: the answer to question 1; every wrong option explains why it is wrong.
grading.require_attempted(answer_dpo)  # fails until answer_dpo is written
### BEGIN HIDDEN TESTS
_why_not = {
    "a": ("a) is wrong: with comparisons that go both ways the Bradley-Terry reward is finite, "
          "and DPO's implicit reward beta log(pi / pi_ref) must equal it up to a prompt "
          "constant; the policy keeps mass on every response in proportion to "
          "pi_ref exp(r / beta). Only beta -> 0 (or one-sided data) makes it greedy."),
    "c": ("c) is wrong: at pi = pi_ref every margin is 0 and each pair costs log 2, but that "
          "is not the minimum. Summed over the data, the gradient of the loss in the logit of "
          "response y is -(beta / 2) (wins_y - losses_y) / N, so training raises the responses "
          "that win more often than they lose. DPO stays at pi_ref only if every response wins "
          "exactly as often as it loses; then r_BT is constant and b) gives pi_ref too."),
    "d": ("d) is wrong: DPO only sees the comparisons. It fits the Bradley-Terry reward of "
          "this data set, which equals the true reward only in the limit of infinite data "
          "(and a correct Bradley-Terry model of the annotators)."),
}
grading.multiple_choice(
    "q_dpo", "answer_dpo", answer_dpo, _why_not, points=2, title="Question 1 (what DPO converges to)"
)
### END HIDDEN TESTS


# %% [markdown] q_bon__intro
# ## Question 2 — best-of-n and over-optimisation ★ (about 5 min, 2 points)
#
# Best-of-`n` sampling against a proxy reward model: draw `n` responses from `pi_ref` and keep
# the one the proxy scores highest. Which statement is true?
#
# * **a)** Because best-of-`n` never changes `pi_ref`'s parameters, its KL from `pi_ref` is zero
#   and it cannot over-optimise the proxy.
# * **b)** Its KL from `pi_ref` grows like `n` itself, so even `n = 4` moves it far from the
#   reference.
# * **c)** Its KL from `pi_ref` is at most `log n - (n - 1) / n`; as `n` grows, the proxy score of
#   the kept response keeps rising, while the gold reward can peak and then fall.
# * **d)** The gold reward of best-of-`n` always increases with `n` when the proxy was fitted on
#   human comparisons, because the proxy and the gold reward agree on average over the
#   responses that `pi_ref` produces, so a higher proxy score always selects a higher gold reward.
#
# Set `answer_bon` to the letter of your choice.


# %% q_bon__answer
# Replace the next line by answer_bon = "<letter>", one of "a", "b", "c", "d".
### BEGIN SOLUTION
answer_bon = "c"
### END SOLUTION


# %% q_bon__hidden points=2
# Hidden test: the answer to question 2; every wrong option explains why it is wrong.
grading.require_attempted(answer_bon)  # fails until answer_bon is written
### BEGIN HIDDEN TESTS
_why_not = {
    "a": ("a) is wrong: best-of-n defines a new distribution over responses (the best of n "
          "samples), with KL up to log n - (n - 1) / n from pi_ref; selecting on a proxy is "
          "optimisation pressure, and it over-optimises like RL does (Gao et al. 2023)."),
    "b": ("b) is wrong: the KL grows only logarithmically, log n - (n - 1) / n (0.64 nats at "
          "n = 4); that is why best-of-n is a cheap, gentle baseline."),
    "d": ("d) is wrong: agreeing on average (on the responses pi_ref produces) says nothing "
          "about the extreme responses large n selects; there the proxy's errors dominate, and "
          "the gold reward falls while the proxy keeps rising (lecture, section 5)."),
}
grading.multiple_choice(
    "q_bon", "answer_bon", answer_bon, _why_not, points=2, title="Question 2 (best-of-n)"
)
### END HIDDEN TESTS


# %% [markdown] explain_overoptimisation__intro
# ## Written answer 1 — why the gold reward falls ★★ (about 10 min, 10 points)
#
# In the lecture's over-optimisation figure (section 5), the proxy reward of best-of-`n` and of
# KL-penalised RL keeps rising with `d = sqrt(KL)`, while the gold reward rises, peaks and
# falls. In 5-8 sentences: explain *why* the gold reward falls on this toy model (what does the
# linear proxy get wrong, and where do the optimised policies put their mass?), what the
# functional forms `d (alpha - beta d)` and `d (alpha - beta log d)` describe and what they do
# not, and name two things a practitioner can do about it.
#
# *Graded by hand* (a TA reads it in the formgrader): a few sentences, in your own words.
# Write your answer in the next cell, replacing `YOUR ANSWER HERE`.

# %% [markdown] explain_overoptimisation__written points=10
# ### BEGIN SOLUTION
# *Model answer.* The proxy is a linear reward model fitted on a few hundred comparisons of
# responses from `pi_ref`, which prefers short answers. Within that range longer answers are
# better under the gold reward, so the proxy learns a positive weight on length; but the gold
# reward penalises length quadratically, which a linear model cannot represent. Optimising the
# proxy hard (large `n`, small KL coefficient) moves the policy's mass to the extreme responses
# the proxy likes most, long ones outside the data's range, where the proxy's error is largest
# and the gold reward is low: Goodhart's law. Limited data adds noise weights (e.g. on
# "confident") that optimisation exploits too. The functional forms of Gao et al. are empirical
# fits of the gold-reward gain as a function of `sqrt(KL)`: a rise that is linear at first and
# a bend (quadratic for best-of-n, `d log d` for RL) whose coefficients depend on the reward
# model's size and data; they describe the shape, not the cause, and on our toy they miss the
# sharp final drop. Remedies: stop early / keep a larger KL coefficient (choose `beta` or `n`
# by held-out gold or human evaluation), collect more and more diverse comparisons (also of
# the optimised policy's own outputs, iterated RLHF), use a better-specified or larger reward
# model, ensembles with uncertainty penalties, or constrain the policy.
#
# **Rubric** (10 points)
#
# * 3 points: the mechanism (misspecified / limited-data proxy; optimisation moves mass to
#   responses outside the data where the proxy errs; here: length).
# * 2 points: optimisation pressure grows with `n` / falls with `beta`; KL as the distance.
# * 2 points: what the functional forms are (empirical fits of the gold gain vs `sqrt(KL)`,
#   coefficients depend on the reward model) and a limit (shape, not cause; misses the drop).
# * 3 points: two sensible remedies (early stopping / KL budget chosen on held-out evaluation,
#   more or on-policy data, ensembles / uncertainty, better reward model, constraints), 1.5 each.
# ### END SOLUTION


# %% [markdown] slic_hf_loss__intro
# ## Exercise 11 — one more direct-alignment loss, SLiC-HF: `slic_hf_loss` ★ (about 10 min, 6 points)
#
# SLiC-HF (Zhao et al. 2023; section 4 of the self-study notebook M3x,
# `lectures/m3x_beyond_preferences.ipynb`) belongs to the family of exercises 4-6 but works
# with the policy's own log-likelihoods, not log-ratios to `pi_ref`. It asks the chosen
# response to be at least `delta` nats more likely than the rejected one (a hinge) and
# regularises with the cross-entropy of reference targets `y_ref` (the SFT data) (M3x-4.1):
#
# `L = mean_b max(0, delta - logp_chosen[b] + logp_rejected[b]) - lam * mean_j logp_reg[j]`.
#
# Arguments: `logp_chosen`, `logp_rejected` `(B,)` (one entry per comparison), `logp_reg`
# `(B',)` the log-probabilities of the regularisation targets (`B'` need not equal `B`),
# `delta > 0`, `lam >= 0`. Return `(L, grad_chosen, grad_rejected, grad_reg)`: the loss as a
# float and its gradients with respect to the three arrays (shapes `(B,)`, `(B,)`, `(B',)`).
# Where the hinge is exactly at its kink any subgradient is accepted (the tests avoid it).
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[margin]` The margin is chosen minus rejected: the hinge is
#   `max(0, delta - (logp_chosen - logp_rejected))`, and raising `logp_chosen` lowers it.
# * `[clamp]` A comparison whose margin already exceeds `delta` costs nothing: clamp at 0, never
#   reward it with a negative hinge.
# * `[reg-sign]` The regulariser *subtracts* `lam * mean(logp_reg)`: likely targets lower the loss.
# * `[reg-targets]` The regulariser uses the reference targets `logp_reg` (their own length
#   `B'`), not the chosen responses.
# * `[mean]` Average the hinge over **all** `B` comparisons, including those that cost nothing.
#
# </details>
#
# <details><summary>Hint: the gradients</summary>
#
# The hinge of comparison `b` has slope `-1 / B` in `logp_chosen[b]` and `+1 / B` in
# `logp_rejected[b]` where it is positive, 0 where it is clamped; the regulariser has slope
# `-lam / B'` in every `logp_reg[j]`.
#
# </details>
#
# *Allowed:* numpy, scipy, torch. Everything else in course_lib is switched off while graded.
# *Graded on:* loss and gradients against the course's SLiC-HF loss (torch autograd) on random
# batches, a batch with every margin satisfied, one with none, `lam = 0` and single comparisons.


# %% slic_hf_loss__solution allow=[]
def slic_hf_loss(logp_chosen, logp_rejected, logp_reg, delta, lam):
    """SLiC-HF loss (M3x-4.1) ``(L, dL/dlogp_chosen (B,), dL/dlogp_rejected (B,), dL/dlogp_reg (B',))``."""
    ### BEGIN SOLUTION
    slack = delta - (logp_chosen - logp_rejected)  # (B,) how far each margin falls short
    B, B_reg = slack.size, np.size(logp_reg)
    loss = float(np.mean(np.maximum(slack, 0.0)) - lam * np.mean(logp_reg))
    g = np.where(slack > 0, -1.0 / B, 0.0)  # the hinge pushes only where it is positive
    return loss, g, -g, np.full(B_reg, -lam / B_reg)
    ### END SOLUTION


# %% slic_hf_loss__visible points=1
# Visible tests: the margin's sign, the clamp, the regulariser's sign and data, the mean.
report = grading.Report("slic_hf_loss", points=1)
_SLIC_NAMES = ("loss", "grad_chosen", "grad_rejected", "grad_reg")


def _slic_check(args, delta, lam, hint=""):
    """Your loss and gradients against the course's SLiC-HF loss differentiated by torch."""
    out = grading.unpack(report.call(slic_hf_loss, *args, delta, lam), "slic_hf_loss",
                         _SLIC_NAMES)
    ts = [torch.tensor(np.asarray(a, dtype=float), requires_grad=True) for a in args]
    value = direct_alignment.slic_hf_loss(*ts, delta=delta, lam=lam)
    grads = torch.autograd.grad(value, ts, allow_unused=True)
    want = [float(value.detach())] + [np.zeros(t.shape) if g is None else g.numpy()
                                      for g, t in zip(grads, ts, strict=True)]
    reg = lam * float(np.mean(args[2]))
    flipped = want[0] + 2 * reg  # the hinge + lam mean(logp_reg)
    if np.ndim(out[0]) == 0 and abs(reg) > 1e-9 and abs(float(out[0]) - flipped) < 1e-9:
        raise grading.GradingFailure(
            f"your L = {float(out[0]):.6g} is mean hinge + lam mean(logp_reg): the regulariser "
            f"enters with a plus sign; (M3x-4.1) subtracts it, L = mean hinge - lam "
            f"mean(logp_reg) = {want[0]:.6g} (here lam mean(logp_reg) = {reg:.6g})", hint=hint
        )
    margin = np.asarray(args[0], dtype=float) - np.asarray(args[1], dtype=float)
    idle = delta - margin < -1e-9  # comparisons whose hinge max(0, delta - margin) is clamped
    for got, ref, name in zip(out, want, _SLIC_NAMES, strict=True):
        if name != "loss":
            report.require(grading.array_message(got, name, ref.shape))
        if name in ("grad_chosen", "grad_rejected") and idle.any() and np.shape(got) == idle.shape:
            moved = np.abs(np.asarray(got, dtype=float)[idle]) > 1e-12
            if moved.any():
                k = int(np.flatnonzero(idle)[np.argmax(moved)])
                raise grading.GradingFailure(
                    f"your {name}[{k}] is {float(np.asarray(got)[k]):.6g}, but comparison {k} has "
                    f"margin {margin[k]:.6g} > delta = {delta:g}: its hinge max(0, delta - "
                    "margin) is 0 there and does not move with the log-probabilities, so its "
                    "gradient is 0 (the hinge's derivative is 0 where it is clamped)", hint=hint)
        report.require(grading.compare(got, ref, name, atol=1e-10, hint=hint))
    return out


with report.case("[margin] margin 0.3 < delta = 1, lam = 0: L = 0.7 and grad_chosen = -1"):
    _slic_check((np.array([-1.0]), np.array([-1.3]), np.array([-2.0])), 1.0, 0.0, hint=(
        "the hinge is max(0, delta - (logp_chosen - logp_rejected))"))
with report.case("[clamp] margins 2 and 0.5, delta = 1: only the second comparison pays"):
    _slic_check((np.array([-1.0, -1.0]), np.array([-3.0, -1.5]), np.array([-2.0])), 1.0, 0.0,
                hint="max(0, 1 - 2) = 0: a satisfied margin costs nothing")
with report.case("[reg-sign] margins satisfied, lam = 0.5: L = -lam mean(logp_reg) = 1.5"):
    _slic_check((np.array([-1.0, -1.0]), np.array([-5.0, -6.0]), np.array([-2.0, -4.0])), 1.0,
                0.5, hint="the regulariser is minus lam times the mean log-likelihood")
with report.case("[reg-targets] B = 2 comparisons, B' = 3 regularisation targets"):
    _slic_check((np.array([-1.0, -2.0]), np.array([-1.5, -1.8]), np.array([-0.5, -3.0, -2.5])),
                0.8, 0.3, hint="the cross-entropy term uses logp_reg, of length B'")
with report.case("[mean] B = 4 comparisons, one of them violating: the mean over all four"):
    _slic_check((np.array([-1.0, -1.0, -1.0, -1.0]), np.array([-1.5, -3.0, -3.0, -4.0]),
                 np.array([-1.0])), 1.0, 0.0, hint="the hinge is averaged over all B comparisons")
report.score()


# %% slic_hf_loss__hidden points=5
# Hidden tests: random batches, all or no margins satisfied, lam = 0, single comparisons.
grading.require_attempted(slic_hf_loss)  # fails until slic_hf_loss is written
### BEGIN HIDDEN TESTS
report = grading.Report("slic_hf_loss", points=5)
# _slic_check: from the visible test cell above (it runs first, here and when graded); it
# reports to this cell's report


def _slic_batch(rng, B, B_reg, shift=0.0):
    """Random log-probabilities; ``shift`` moves the margins (positive: more satisfied)."""
    lc = -rng.random(B) * 4
    lr = lc - shift - rng.normal(size=B) * 1.5
    return lc, lr, -rng.random(B_reg) * 5


for _seed in grading.seeds("slic_hf_loss", 4):
    _rng = np.random.default_rng(_seed)
    _B, _Br = int(_rng.integers(2, 25)), int(_rng.integers(1, 15))
    _delta, _lam = float(_rng.uniform(0.2, 3.0)), float(_rng.uniform(0.0, 1.0))
    with report.case(f"random batch (seed={_seed}, B={_B}, B'={_Br}, delta={_delta:.2f}, "
                     f"lam={_lam:.2f}): loss and gradients"):
        _slic_check(_slic_batch(_rng, _B, _Br), _delta, _lam)
_rng = np.random.default_rng(grading.seeds("slic_hf_loss", 5)[-1])
with report.case("every margin exceeds delta: only the regulariser is left, no hinge gradient"):
    _slic_check(_slic_batch(_rng, 12, 5, shift=8.0), 1.0, 0.2)
with report.case("no margin reaches delta (all comparisons violate): the mean slack"):
    _slic_check(_slic_batch(_rng, 9, 4, shift=-8.0), 0.5, 0.7)
with report.case("lam = 0: the hinge alone, grad_reg is zero"):
    _slic_check(_slic_batch(_rng, 7, 6), 1.5, 0.0)
with report.case("edge: single comparisons (B = 1) with one and with three targets"):
    _slic_check(_slic_batch(_rng, 1, 1, shift=-1.0), 1.0, 0.4)
    _slic_check(_slic_batch(_rng, 1, 3, shift=-1.0), 2.0, 0.1)
report.score()
### END HIDDEN TESTS
