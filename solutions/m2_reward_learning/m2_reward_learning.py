# ---
# jupyter:
#   kernelspec: {display_name: Python 3, language: python, name: python3}
#   jupytext: {formats: "py:percent"}
#   course_kit:
#     # Each exercise declared once, in the order of the intro table (docs/conventions.md,
#     # "Declaring an exercise"): `course-kit build` writes the exercise headers, the intro
#     # table, the points of the graded cells and the instructor notes' points from it.
#     exercises: |
#       exercise                       | title                                      | lecture                      | stars | minutes | points | part
#       bt_probability                 | Bradley-Terry preference probability       | (M2-3.1)                     | ★     | 10      | 1 + 4  |
#       bt_nll                         | the preference loss                        | (M2-3.2), (M2-4.4)           | ★     | 15      | 1 + 4  |
#       davidson_probabilities         | ties                                       | (M2-3.3)                     | ★★    | 20      | 2 + 7  |
#       plackett_luce_log_likelihood   | rankings                                   | (M2-3.4)                     | ★★    | 20      | 2 + 7  |
#       thurstone_probability          | Thurstone case V                           | (M2-3.6)                     | ★     | 10      | 1 + 3  |
#       fit_reward_from_preferences    | learning a reward from segment preferences | (M2-4.1), (M2-4.2), (M2-4.4) | ★★★   | 35      | 2 + 10 |
#       select_queries_by_disagreement | active queries                             | (M2-4.5)                     | ★★    | 20      | 2 + 7  |
#       q_iia                          | which model when?                          | (M2-3.3), (M2-3.4)           | ★     | 5       | 2      |
#       deep_maxent_irl_step           | one step of Deep MaxEnt IRL                | (M2-1.2), (M2-1.4), (M2-1.5) | ★★★   | 30      | 3 + 10 |
#       gail_discriminator_step        | the GAIL discriminator                     | (M2-2.2), (M2-2.3), (M2-2.4) | ★★    | 20      | 2 + 6  |
#       gail_reward                    | the GAIL reward                            | (M2-2.5)                     | ★     | 10      | 2 + 3  |
#       q_gail                         | GAIL as occupancy matching                 | (M2-2.4), (M2-2.5)           | ★     | 5       | 2      |
#       explain_proxy_reward           | a learned reward is a proxy                | (M2-4.4), (M2-4.5)           | ★★    | 10      | 5      |
#       explain_deep_vs_linear         | when does a deep reward pay off?           | (M2-1.2)-(M2-1.5)            | ★★    | 10      | 6      |
#       trex_loss                      | the T-REX ranking loss                     | (M3x-1.1), (M3x-1.2)         | ★★    | 15      | 1 + 5  | advanced
# ---

# %% [markdown] assignment__intro
# # Assignment M2 — preference models, reward learning from preferences, Deep MaxEnt IRL and GAIL
#
# *Reward and Constraint Learning: Foundations for Human-AI Alignment*, session 2.
#
# Rewards that people cannot write down can still be learned from what people
# *say* about behaviour. You will implement the preference models of the M2
# lecture (Bradley-Terry, Davidson's ties, Plackett-Luce rankings, Thurstone),
# fit a reward from preferences between trajectory segments, choose the next
# queries by ensemble disagreement, and then move from linear to learned,
# non-linear rewards: one step of Deep MaxEnt IRL and the discriminator and
# reward of GAIL. An advanced last exercise fits a reward to demonstrations
# that are only *ranked*, with T-REX's loss.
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
# * torch exercises run on the CPU in float64 and are seeded: the same submission always gets the same grade.
# * Equation numbers such as (M2-1.2) refer to the M2 lecture notebook (`lectures/m2_reward_learning.ipynb`).
#
# | # | function | lecture | difficulty | time | points |
# |---|---|---|---|---|---|
# | 1 | `bt_probability` | (M2-3.1) | ★ | 10 min | 5 |
# | 2 | `bt_nll` | (M2-3.2), (M2-4.4) | ★ | 15 min | 5 |
# | 3 | `davidson_probabilities` | (M2-3.3) | ★★ | 20 min | 9 |
# | 4 | `plackett_luce_log_likelihood` | (M2-3.4) | ★★ | 20 min | 9 |
# | 5 | `thurstone_probability` | (M2-3.6) | ★ | 10 min | 4 |
# | 6 | `fit_reward_from_preferences` | (M2-4.1), (M2-4.2), (M2-4.4) | ★★★ | 35 min | 12 |
# | 7 | `select_queries_by_disagreement` | (M2-4.5) | ★★ | 20 min | 9 |
# | Q1 | which model when? | (M2-3.3), (M2-3.4) | ★ | 5 min | 2 |
# | 8 | `deep_maxent_irl_step` | (M2-1.2), (M2-1.4), (M2-1.5) | ★★★ | 30 min | 13 |
# | 9 | `gail_discriminator_step` | (M2-2.2), (M2-2.3), (M2-2.4) | ★★ | 20 min | 8 |
# | 10 | `gail_reward` | (M2-2.5) | ★ | 10 min | 5 |
# | Q2 | GAIL as occupancy matching | (M2-2.4), (M2-2.5) | ★ | 5 min | 2 |
# | W1 | a learned reward is a proxy (written) | (M2-4.4), (M2-4.5) | ★★ | 10 min | 5 |
# | W2 | when does a deep reward pay off? (written) | (M2-1.2)-(M2-1.5) | ★★ | 10 min | 6 |
# | 11 | `trex_loss` (advanced, optional in the session) | (M3x-1.1), (M3x-1.2) | ★★ | 15 min | 6 |
#
# The whole notebook runs in well under a minute; if one of your functions
# takes longer than a few seconds on these small problems, something loops
# too often.

# %% assignment__setup
# Setup: libraries and the course library (run this cell first).
import itertools

import numpy as np
import scipy.special
import torch
import torch._dynamo  # noqa: F401  (torch.optim imports it on first use: seconds, done here once)
from scipy.special import expit

from course_lib import deep_maxent, gail, grading, maxent, mdp, preferences, reward_learning
from course_lib.envs import gridworld, objectworld

torch.set_num_threads(1)  # the models here are tiny: one thread is much faster than two


# %% [markdown] bt_probability__intro
# ## Exercise 1 — Bradley-Terry preference probability: `bt_probability` ★ (about 10 min, 5 points)
#
# An annotator compares two trajectory segments with (true or predicted) returns
# `R1 = R(sigma^1)` and `R2 = R(sigma^2)`. Under the Bradley-Terry model (M2-3.1) with
# rationality `beta` (an inverse temperature) the first segment is preferred with
# probability
#
# `P(sigma^1 > sigma^2) = exp(beta R1) / (exp(beta R1) + exp(beta R2)) = sigmoid(beta (R1 - R2))`.
#
# Return this probability for arrays `returns_1`, `returns_2` of the same shape `(n,)`
# (the result has that shape too).
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[stable]` **It must stay exact for return differences of 1e3**: the fraction with two
#   exponentials overflows (`inf / inf = nan`).
# * `[beta]` The rationality multiplies the difference, `sigmoid(beta (R1 - R2))`.
#
# </details>
#
# <details><summary>Hint</summary>
#
# `sigmoid(d) = exp(-log(1 + exp(-d)))`, with `np.logaddexp(0, -d)` for the log, never overflows.
# </details>
#
# *Allowed:* numpy. Everything else in course_lib is switched off while graded.
# *Graded on:* random returns and several `beta`, symmetry `P(1 > 2) + P(2 > 1) = 1`,
# invariance to adding a constant to both returns, differences of `±1e3`.


# %% bt_probability__solution allow=[]
def bt_probability(returns_1, returns_2, beta=1.0):
    """Bradley-Terry ``P(first preferred) = sigmoid(beta (R1 - R2))`` (M2-3.1), shape ``(n,)``."""
    ### BEGIN SOLUTION
    d = beta * (np.asarray(returns_1, dtype=np.float64) - np.asarray(returns_2, dtype=np.float64))
    return np.exp(-np.logaddexp(0.0, -d))  # exp(log sigmoid(d)): no overflow for any d
    ### END SOLUTION


# %% bt_probability__visible points=1
# Visible tests: shape, equal returns give 1/2, one value, symmetry.
report = grading.Report("bt_probability", points=1)
with report.case("returns [1, 0, 2] vs [0, 0, 3]"):
    p = report.call(bt_probability, np.array([1.0, 0.0, 2.0]), np.array([0.0, 0.0, 3.0]))
    report.require(grading.array_message(p, "P", (3,)))
    report.require(grading.compare(p, [1 / (1 + np.exp(-1)), 0.5, 1 / (1 + np.e)], "P"))
with report.case("[stable] return differences of +-1e3 give exactly 1 and 0, never NaN"):
    p = report.call(bt_probability, np.array([1e3, 0.0]), np.array([0.0, 1e3]))
    report.require(grading.array_message(p, "P", (2,)))
    report.require(grading.compare(p, [1.0, 0.0], "P", hint="exp(1e3) overflows: use "
                                   "np.logaddexp(0, -d) or scipy.special.expit"))
with report.case("[beta] beta = 2, returns [1] vs [0]: P = sigmoid(2)"):
    p = report.call(bt_probability, np.array([1.0]), np.array([0.0]), 2.0)
    report.require(grading.array_message(p, "P", (1,)))
    if np.isclose(np.asarray(p, dtype=float)[0], 1 / (1 + np.exp(-0.5)), rtol=1e-9):
        raise grading.GradingFailure(
            f"your P is {float(np.asarray(p)[0]):.6g} = sigmoid((R1 - R2) / beta) = sigmoid(1/2): "
            "beta divides the return difference; it multiplies it, P = sigmoid(beta (R1 - R2)) "
            "= sigmoid(2) (M2-3.1)")
    report.require(grading.compare(p, [1 / (1 + np.exp(-2.0))], "P",
                                   hint="P = sigmoid(beta (R1 - R2))"))
with report.case("symmetry: P(1 > 2) + P(2 > 1) = 1"):
    p12 = report.call(bt_probability, np.array([0.3, -2.0]), np.array([1.0, 0.5]), 2.0)
    p21 = report.call(bt_probability, np.array([1.0, 0.5]), np.array([0.3, -2.0]), 2.0)
    report.require(grading.array_message(p12, "P", (2,)))
    report.require(grading.compare(p12 + p21, [1.0, 1.0], "P(1 > 2) + P(2 > 1)"))
report.score()


# %% bt_probability__hidden points=4
# Hidden tests: reference values for several beta, shift invariance, symmetry, differences of 1e3.
grading.require_attempted(bt_probability)  # fails until bt_probability is written
### BEGIN HIDDEN TESTS
report = grading.Report("bt_probability", points=4)
for _seed, _beta in zip(grading.seeds("bt_probability", 3), (1.0, 0.3, 4.0), strict=True):
    _rng = np.random.default_rng(_seed)
    _r1, _r2 = 3 * _rng.normal(size=40), 3 * _rng.normal(size=40)
    _ref = preferences.bt_probability(_r1, _r2, _beta)
    with report.case(f"40 random pairs (seed={_seed}), beta={_beta}: the reference values"):
        p = report.call(bt_probability, _r1, _r2, _beta)
        report.require(grading.array_message(p, "P", (40,)))
        if (_beta != 1.0 and grading.compare(p, _ref, "P", atol=1e-10, rtol=1e-8) is not None
                and np.allclose(p, scipy.special.expit(_beta * _r1 - _r2), atol=1e-10)):
            raise grading.GradingFailure(
                f"yours is sigmoid(beta R1 - R2) on all 40 pairs (within 1e-10; beta = {_beta}): "
                "beta multiplies R1 only. P = sigmoid(beta (R1 - R2)) scales the difference")
        report.require(grading.compare(p, _ref, "P", atol=1e-10, rtol=1e-8,
                                       hint="P = sigmoid(beta (R1 - R2)), larger R1 wins more"))
    with report.case(f"seed={_seed}, beta={_beta}: adding 5 to both returns changes nothing"):
        p = report.call(bt_probability, _r1 + 5.0, _r2 + 5.0, _beta)
        report.require(grading.array_message(p, "P", (40,)))
        report.require(grading.compare(p, _ref, "P for shifted returns", atol=1e-10, hint=(
            "Bradley-Terry depends only on the difference R1 - R2 (shift invariance)")))
with report.case("symmetry P(1 > 2) + P(2 > 1) = 1 on random pairs, beta = 2"):
    _rng = np.random.default_rng(grading.seeds("bt_probability", 4)[-1])
    _r1, _r2 = _rng.normal(size=30), _rng.normal(size=30)
    p12 = report.call(bt_probability, _r1, _r2, 2.0)
    p21 = report.call(bt_probability, _r2, _r1, 2.0)
    report.require(grading.array_message(p12, "P(1 > 2)", (30,)))
    report.require(grading.array_message(p21, "P(2 > 1)", (30,)))
    report.require(grading.compare(p12 + p21, np.ones(30), "P(1 > 2) + P(2 > 1)", atol=1e-12))
with report.case("stability: return differences of +-1e3 give exactly 1 and 0"):
    p = report.call(bt_probability, np.array([1e3, -1e3, 0.0, 500.0]),
                    np.array([0.0, 0.0, 1e3, -500.0]))
    report.require(grading.array_message(p, "P", (4,)))
    report.require(grading.compare(p, [1.0, 0.0, 0.0, 1.0], "P at differences of 1e3",
                                   atol=1e-12, hint="exp(1e3) overflows: use np.logaddexp"))
report.score()
### END HIDDEN TESTS


# %% [markdown] bt_nll__intro
# ## Exercise 2 — the preference loss: `bt_nll` ★ (about 15 min, 5 points)
#
# Given labels `y[n]` (1: the first segment was preferred, 0: the second, 0.5: a tie,
# read as half a vote for each), the **mean** negative log-likelihood of the labels
# under Bradley-Terry (M2-3.2), the binary cross-entropy of (M2-4.4), is
#
# `NLL = -(1/n) sum_n [ y_n log sigmoid(z_n) + (1 - y_n) log sigmoid(-z_n) ]`,
# with `z_n = beta (R1_n - R2_n)`.
#
# Return it as a float.
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[stable-log]` Taking `np.log` of a probability that has rounded to 0 gives `-inf`: a
#   confidently wrong label at a difference of 1e3 must cost exactly 1e3, not infinity.
#   Compute `log sigmoid` itself, without forming the probability first.
# * `[mean]` The loss is the **mean** over the pairs, not the sum.
# * `[ties]` A tie `y = 0.5` is half a vote for each segment; don't round it.
#
# </details>
#
# <details><summary>Hint: a log-sigmoid that never overflows</summary>
#
# `log sigmoid(z) = -log(1 + exp(-z)) = -np.logaddexp(0, -z)`, exact for any `z`.
#
# </details>
#
# *Allowed:* numpy. Everything else in course_lib is switched off while graded.
# *Graded on:* random returns and labels (0, 1 and 0.5), several `beta`, a case with
# differences of 1e3, and that it is a *mean* (not a sum) over the pairs.


# %% bt_nll__solution allow=[]
def bt_nll(returns_1, returns_2, y, beta=1.0):
    """Mean Bradley-Terry negative log-likelihood of the labels ``y`` (M2-3.2), a float."""
    ### BEGIN SOLUTION
    z = beta * (np.asarray(returns_1, dtype=np.float64) - np.asarray(returns_2, dtype=np.float64))
    y = np.asarray(y, dtype=np.float64)
    # -log sigmoid(z) = logaddexp(0, -z) and -log sigmoid(-z) = logaddexp(0, z)
    return float(np.mean(y * np.logaddexp(0.0, -z) + (1.0 - y) * np.logaddexp(0.0, z)))
    ### END SOLUTION


# %% bt_nll__visible points=1
# Visible tests: a float, log 2 for equal returns, one hand-computed value.
report = grading.Report("bt_nll", points=1)
_bt = {"bt_probability": preferences.bt_probability}  # your exercise 1 is replaced by this
with report.case("equal returns: NLL = log 2 whatever the labels"):
    nll = report.call(bt_nll, np.zeros(3), np.zeros(3), np.array([1.0, 0.0, 0.5]),
                      substitute=_bt)
    report.require(grading.compare(nll, np.log(2), "NLL"))
with report.case("[mean] returns [2, 0] vs [0, 1], labels [1, 0]"):
    nll = report.call(bt_nll, np.array([2.0, 0.0]), np.array([0.0, 1.0]), np.array([1.0, 0.0]),
                      substitute=_bt)
    report.require(grading.compare(nll, np.log1p(np.exp(-2)) / 2 + np.log1p(np.exp(-1)) / 2,
                                   "NLL", hint="the mean over the two pairs"))
with report.case("[stable-log] a confidently wrong label at a difference of 1e3 costs 1e3"):
    nll = report.call(bt_nll, np.array([1e3]), np.array([0.0]), np.array([0.0]), substitute=_bt)
    report.require(grading.compare(nll, 1e3, "NLL", hint="log(sigmoid(-1e3)) underflows to "
                                   "log(0) = -inf: use -np.logaddexp(0, -z)"))
with report.case("[ties] one tie, returns [1] vs [0]: half a vote for each segment"):
    nll = report.call(bt_nll, np.array([1.0]), np.array([0.0]), np.array([0.5]), substitute=_bt)
    report.require(grading.compare(nll, 0.5 * np.logaddexp(0, -1.0) + 0.5 * np.logaddexp(0, 1.0),
                                   "NLL", hint="y = 0.5 weighs both log-probabilities by 1/2"))
report.score()


# %% bt_nll__hidden points=4
# Hidden tests: reference values with ties and several beta; a mean, not a sum; 1e3 differences.
grading.require_attempted(bt_nll)  # fails until bt_nll is written
### BEGIN HIDDEN TESTS
report = grading.Report("bt_nll", points=4)
_bt = {"bt_probability": preferences.bt_probability}


def _nll_ref(r1, r2, y, beta):
    return -preferences.bt_log_likelihood(np.append(r1, r2), np.stack(
        [np.arange(len(r1)), len(r1) + np.arange(len(r1))], 1), y, beta) / len(r1)


for _seed, _beta in zip(grading.seeds("bt_nll", 3), (1.0, 0.5, 3.0), strict=True):
    _rng = np.random.default_rng(_seed)
    _n = 25 + 10 * (_seed % 3)
    _r1, _r2 = 2 * _rng.normal(size=_n), 2 * _rng.normal(size=_n)
    _y = _rng.choice([0.0, 0.5, 1.0], size=_n, p=[0.4, 0.2, 0.4])
    with report.case(f"{_n} random pairs with ties (seed={_seed}), beta={_beta}"):
        nll = report.call(bt_nll, _r1, _r2, _y, _beta, substitute=_bt)
        report.require(grading.compare(nll, _nll_ref(_r1, _r2, _y, _beta), "NLL", atol=1e-10,
                                       hint="-(1/n) sum [y log sigmoid(z) + (1-y) log sigmoid(-z)]"))
with report.case("a mean over pairs: duplicating the data set leaves the NLL unchanged"):
    _rng = np.random.default_rng(grading.seeds("bt_nll", 4)[-1])
    _r1, _r2, _y = _rng.normal(size=10), _rng.normal(size=10), _rng.integers(0, 2, 10) * 1.0
    one = report.call(bt_nll, _r1, _r2, _y, substitute=_bt)
    two = report.call(bt_nll, np.tile(_r1, 2), np.tile(_r2, 2), np.tile(_y, 2), substitute=_bt)
    report.require(grading.compare(two, one, "NLL of the doubled data set", hint=(
        "the loss is the mean (not the sum) over the labelled pairs")))
    report.require(grading.compare(one, _nll_ref(_r1, _r2, _y, 1.0), "NLL"))
with report.case("stability: confidently wrong labels at differences of 1e3 cost 1e3 each"):
    nll = report.call(bt_nll, np.array([1e3, 0.0, 1e3]), np.array([0.0, 1e3, 0.0]),
                      np.array([0.0, 1.0, 1.0]), substitute=_bt)
    report.require(grading.compare(nll, 2e3 / 3, "NLL", atol=1e-9, hint=(
        "log(sigmoid(-1e3)) rounds to log(0) = -inf: use -np.logaddexp(0, 1e3) instead")))
report.score()
### END HIDDEN TESTS


# %% [markdown] davidson_probabilities__intro
# ## Exercise 3 — ties: `davidson_probabilities` ★★ (about 20 min, 9 points)
#
# Davidson's model (M2-3.3) adds a third answer, "about the same", with a tie parameter
# `nu >= 0`. With strengths `s = exp(beta R)`:
#
# `P(1 > 2) = s1 / Z`, `P(tie) = nu sqrt(s1 s2) / Z`, `P(2 > 1) = s2 / Z`, where
# `Z = s1 + s2 + nu sqrt(s1 s2)`.
#
# (We write `nu sqrt(s1 s2)` as Davidson (1970) did; the slides write
# `2 nu sqrt(s1 s2)`, so their `nu` is half of ours. Use the form above.)
#
# Return an array of shape `(n, 3)` whose columns are **(first preferred, tie, second
# preferred)**. The three outcomes sum to one, `nu = 0` is Bradley-Terry (and no ties),
# and only the difference `R1 - R2` matters.
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[our-nu]` The tie term is `nu sqrt(s1 s2)`, not the slides' `2 nu sqrt(s1 s2)`.
# * `[columns]` The columns are (first preferred, **tie**, second preferred), in this order.
# * `[stable]` Returns of 1e3 overflow `exp(beta R)`.
#
# </details>
#
# <details><summary>Hint for stability</summary>
#
# Divide numerator and denominator by `sqrt(s1 s2) = exp(beta (R1 + R2) / 2)`.
# </details>
#
# *Allowed:* numpy, `scipy.special.logsumexp`. Everything else in course_lib is switched off while graded.
# *Graded on:* random returns, `nu` in {0, 0.5, 2} and several `beta`, the sum-to-one and
# `nu = 0` properties, shift invariance, differences of `1e3`.


# %% davidson_probabilities__solution allow=[]
def davidson_probabilities(returns_1, returns_2, nu, beta=1.0):
    """Davidson (M2-3.3): columns (first preferred, tie, second preferred), shape ``(n, 3)``."""
    ### BEGIN SOLUTION
    half = 0.5 * beta * (np.asarray(returns_1, dtype=np.float64)
                         - np.asarray(returns_2, dtype=np.float64))  # (n,)
    with np.errstate(divide="ignore"):
        log_nu = np.full_like(half, np.log(nu))  # -inf for nu = 0
    logits = np.stack([half, log_nu, -half], axis=1)  # (n, 3): divided by sqrt(s1 s2)
    return np.exp(logits - scipy.special.logsumexp(logits, axis=1, keepdims=True))
    ### END SOLUTION


# %% davidson_probabilities__visible points=2
# Visible tests: shape, equal returns, rows sum to one, nu = 0 is Bradley-Terry.
report = grading.Report("davidson_probabilities", points=2)
_bt = {"bt_probability": preferences.bt_probability}


def _doubled_message(p_first, d, beta):
    """A message if P(first) at nu = 0 is sigmoid(2 beta d) (the exponents without the 1/2)."""
    p_first = np.asarray(p_first, dtype=float)
    doubled = 1 / (1 + np.exp(-2 * beta * np.asarray(d, dtype=float)))
    if np.allclose(p_first, doubled, atol=1e-9) and not np.allclose(doubled, 0.5):
        i = int(np.argmax(np.abs(doubled - 0.5)))
        return (
            f"at nu = 0 Davidson is Bradley-Terry, P(first) = sigmoid(beta (R1 - R2)); yours is "
            f"sigmoid(2 beta (R1 - R2)) in every row ({p_first[i]:.6g} for R1 - R2 = {d[i]:g}): "
            "divided by sqrt(s1 s2) the strengths are exp(+-beta (R1 - R2) / 2)"
        )
    return None


with report.case("[our-nu] equal returns, nu = 1: (1/3, 1/3, 1/3)"):
    p = report.call(davidson_probabilities, np.zeros(2), np.zeros(2), 1.0, substitute=_bt)
    report.require(grading.array_message(p, "P", (2, 3)))
    report.require(grading.compare(p, np.full((2, 3), 1 / 3), "P"))
with report.case("nu = 0 is Bradley-Terry, rows sum to one"):
    _r1, _r2 = np.array([1.0, -0.5, 2.0]), np.array([0.0, 0.5, 2.5])
    p = report.call(davidson_probabilities, _r1, _r2, 0.0, substitute=_bt)
    report.require(grading.array_message(p, "P", (3, 3)))
    report.require(grading.distribution_message(p, "P (rows: first, tie, second)"))
    report.require(_doubled_message(p[:, 0], _r1 - _r2, 1.0))
    report.require(grading.compare(p[:, 0], 1 / (1 + np.exp(-(_r1 - _r2))), "P(first) at nu = 0"))
with report.case("[columns] returns [2] vs [0], nu = 1: (first, tie, second)"):
    p = report.call(davidson_probabilities, np.array([2.0]), np.zeros(1), 1.0, substitute=_bt)
    report.require(grading.array_message(p, "P", (1, 3)))
    _z = np.e**2 + 1 + np.e
    report.require(grading.compare(p, [[np.e**2 / _z, np.e / _z, 1 / _z]], "P", hint=(
        "columns (first preferred, tie, second preferred); the tie is nu sqrt(s1 s2) / Z")))
with report.case("[stable] returns +-1e3, nu = 0.7: finite probabilities"):
    p = report.call(davidson_probabilities, np.array([1e3, -1e3]), np.array([1e3 - 1, 1e3]), 0.7,
                    substitute=_bt)
    report.require(grading.array_message(p, "P", (2, 3)))
    report.require(grading.compare(p, preferences.davidson_probabilities(
        np.array([1e3, -1e3]), np.array([1e3 - 1, 1e3]), 0.7), "P", hint=(
        "exp(1e3) overflows: divide by sqrt(s1 s2) first, so only R1 - R2 enters")))
report.score()


# %% davidson_probabilities__hidden points=7
# Hidden tests: reference values for several nu and beta, sum to one, nu = 0, shift, 1e3 differences.
grading.require_attempted(davidson_probabilities)  # fails until davidson_probabilities is written
### BEGIN HIDDEN TESTS
report = grading.Report("davidson_probabilities", points=7)
_bt = {"bt_probability": preferences.bt_probability}
_settings = [(0.5, 1.0), (2.0, 1.0), (0.5, 2.5), (0.0, 0.7)]
for _seed, (_nu, _beta) in zip(grading.seeds("davidson_probabilities", 4), _settings, strict=True):
    _rng = np.random.default_rng(_seed)
    _r1, _r2 = 2 * _rng.normal(size=30), 2 * _rng.normal(size=30)
    _ref = preferences.davidson_probabilities(_r1, _r2, _nu, _beta)
    with report.case(f"30 random pairs (seed={_seed}), nu={_nu}, beta={_beta}"):
        p = report.call(davidson_probabilities, _r1, _r2, _nu, _beta, substitute=_bt)
        report.require(grading.array_message(p, "P", (30, 3)))
        report.require(grading.distribution_message(p, "P (first, tie, second)", atol=1e-10))
        if _nu == 0:
            report.require(_doubled_message(p[:, 0], _r1 - _r2, _beta))
            report.require(grading.compare(p[:, 0], preferences.bt_probability(_r1, _r2, _beta),
                                           "P(first) at nu = 0", atol=1e-10,
                                           hint="with nu = 0 Davidson is Bradley-Terry"))
        report.require(grading.compare(p, _ref, "P", atol=1e-10, rtol=1e-8, hint=(
            "columns (first, tie, second); tie term nu sqrt(s1 s2) with s = exp(beta R)")))
    with report.case(f"seed={_seed}, nu={_nu}: adding 40 to both returns changes nothing"):
        p = report.call(davidson_probabilities, _r1 + 40.0, _r2 + 40.0, _nu, _beta,
                        substitute=_bt)
        report.require(grading.array_message(p, "P", (30, 3)))
        report.require(grading.compare(p, _ref, "P for shifted returns", atol=1e-10, hint=(
            "the model depends only on R1 - R2: the tie term must be sqrt(s1 s2)")))
with report.case("stability: differences of +-1e3 with nu = 0.7"):
    p = report.call(davidson_probabilities, np.array([1e3, -1e3, 0.0]), np.array([0.0, 0.0, 0.0]),
                    0.7, substitute=_bt)
    report.require(grading.array_message(p, "P", (3, 3)))
    _expected = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [1 / 2.7, 0.7 / 2.7, 1 / 2.7]])
    report.require(grading.compare(p, _expected, "P", atol=1e-12, hint=(
        "exp(1e3) overflows: divide by sqrt(s1 s2) or work with log-sum-exp")))
report.score()
### END HIDDEN TESTS


# %% [markdown] plackett_luce_log_likelihood__intro
# ## Exercise 4 — rankings: `plackett_luce_log_likelihood` ★★ (about 20 min, 9 points)
#
# An annotator ranks `K` segments at once. Plackett-Luce (M2-3.4) builds the ranking
# `pi = (pi_1, ..., pi_K)` (best first) by choosing the best among all, then the best
# among the rest, and so on, each time with probability proportional to `exp(theta)`:
#
# `log P(pi) = sum_{m=1}^{K} [ theta_{pi_m} - log sum_{l=m}^{K} exp(theta_{pi_l}) ]`.
#
# Inputs: `log_scores` `(n_items,)` (the `theta` of every item) and `rankings` `(n, K)`,
# integer item indices, each row best first. Return the `(n,)` log-likelihoods, one per
# ranking. For `K = 2` this is Bradley-Terry; adding a constant to all log-scores
# changes nothing.
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[not-yet-placed]` The denominator of step `m` runs over the items **not yet placed**
#   (`m, ..., K`), not over all shown items.
# * `[stable-lse]` The denominators must be a stable log-sum-exp: log-scores of 1e3 occur.
#
# </details>
#
# *Allowed:* numpy, `scipy.special.logsumexp`. Everything else in course_lib is switched off while graded.
# *Graded on:* random rankings with `K` from 2 to 5, the `K = 2` and shift properties,
# that the probabilities of all `K!` rankings sum to one, log-scores of 1e3.


# %% plackett_luce_log_likelihood__solution allow=[]
def plackett_luce_log_likelihood(log_scores, rankings):
    """Plackett-Luce log-likelihood (M2-3.4) of each ranking (rows best first), shape ``(n,)``."""
    ### BEGIN SOLUTION
    x = np.asarray(log_scores, dtype=np.float64)[np.asarray(rankings)]  # (n, K), ranked order
    # suffix log-sum-exp: lse[:, m] = log sum_{l >= m} exp(x[:, l])
    lse = np.flip(np.logaddexp.accumulate(np.flip(x, axis=1), axis=1), axis=1)
    return (x - lse).sum(axis=1)
    ### END SOLUTION


# %% plackett_luce_log_likelihood__visible points=2
# Visible tests: shape, a 3-item ranking by hand, K = 2 is Bradley-Terry.
report = grading.Report("plackett_luce_log_likelihood", points=2)
_theta = np.array([1.0, 0.0, -1.0])
with report.case("[not-yet-placed] theta = (1, 0, -1), ranking (0, 1, 2)"):
    ll = report.call(plackett_luce_log_likelihood, _theta, np.array([[0, 1, 2]]))
    report.require(grading.array_message(ll, "log P", (1,)))
    _by_hand = np.log(np.e / (np.e + 1 + 1 / np.e)) + np.log(1 / (1 + 1 / np.e))
    report.require(grading.compare(ll, [_by_hand], "log P"))
with report.case("K = 2 is Bradley-Terry"):
    ll = report.call(plackett_luce_log_likelihood, _theta, np.array([[0, 2], [2, 1]]))
    report.require(grading.array_message(ll, "log P", (2,)))
    report.require(grading.compare(ll, [-np.log1p(np.exp(-2)), -np.log1p(np.e)], "log P"))
with report.case("[stable-lse] log-scores (1e3, 0, -1e3), ranking (1, 0, 2)"):
    ll = report.call(plackett_luce_log_likelihood, np.array([1e3, 0.0, -1e3]),
                     np.array([[1, 0, 2]]))
    report.require(grading.array_message(ll, "log P", (1,)))
    report.require(grading.compare(ll, [-1e3], "log P", hint=(
        "log(exp(1e3) + ...) overflows: use scipy.special.logsumexp")))
report.score()


# %% plackett_luce_log_likelihood__hidden points=7
# Hidden tests: reference values for K = 2..5, K = 2 is BT, shift invariance, sum over K!, 1e3.
grading.require_attempted(plackett_luce_log_likelihood)  # fails until it is written
### BEGIN HIDDEN TESTS
report = grading.Report("plackett_luce_log_likelihood", points=7)
for _seed, _K in zip(grading.seeds("plackett_luce_log_likelihood", 4), (2, 3, 4, 5), strict=True):
    _rng = np.random.default_rng(_seed)
    _theta = 2 * _rng.normal(size=8)
    _rk = preferences.sample_rankings(_theta, preferences.random_subsets(8, 20, _K, _rng), _rng)
    _ref = preferences.plackett_luce_log_likelihood(_theta, _rk)
    with report.case(f"20 rankings of K={_K} of 8 items (seed={_seed}): the reference"):
        ll = report.call(plackett_luce_log_likelihood, _theta, _rk)
        report.require(grading.array_message(ll, "log P", (20,)))
        if _K == 2:
            _bt_ll = np.log(preferences.bt_probability(_theta[_rk[:, 0]], _theta[_rk[:, 1]]))
            report.require(grading.compare(ll, _bt_ll, "log P for K = 2", atol=1e-10,
                                           hint="with two items Plackett-Luce is Bradley-Terry"))
        report.require(grading.compare(ll, _ref, "log P", atol=1e-10, hint=(
            "step m normalises over the items not yet placed, pi_m, ..., pi_K")))
    with report.case(f"K={_K} (seed={_seed}): subtracting 7 from all log-scores changes nothing"):
        ll = report.call(plackett_luce_log_likelihood, _theta - 7.0, _rk)
        report.require(grading.array_message(ll, "log P", (20,)))
        report.require(grading.compare(ll, _ref, "log P for shifted log-scores", atol=1e-10))
with report.case("the probabilities of all 24 rankings of 4 items sum to one"):
    _theta = np.random.default_rng(grading.seeds("plackett_luce_log_likelihood", 5)[-1]).normal(
        size=4)
    _perms = np.array(list(itertools.permutations(range(4))))
    ll = report.call(plackett_luce_log_likelihood, _theta, _perms)
    report.require(grading.array_message(ll, "log P", (24,)))
    report.require(grading.compare(np.exp(ll).sum(), 1.0, "sum of P over all rankings", hint=(
        "the factors must be choice probabilities among the remaining items")))
with report.case("stability: log-scores (1e3, 0, -1e3)"):
    ll = report.call(plackett_luce_log_likelihood, np.array([1e3, 0.0, -1e3]),
                     np.array([[0, 1, 2], [2, 1, 0], [1, 0, 2]]))
    report.require(grading.array_message(ll, "log P", (3,)))
    report.require(grading.compare(ll, [0.0, -3e3, -1e3], "log P", atol=1e-8, hint=(
        "exp(1e3) overflows: use a log-sum-exp that subtracts the maximum")))
report.score()
### END HIDDEN TESTS


# %% [markdown] thurstone_probability__intro
# ## Exercise 5 — Thurstone case V: `thurstone_probability` ★ (about 10 min, 4 points)
#
# Thurstone's annotator perceives each segment's utility with independent Gaussian
# noise, `u = R + sigma eps`, `eps ~ N(0, 1)`, and prefers the larger. The difference of
# two such noises has standard deviation `sqrt(2) sigma`, so (M2-3.6)
#
# `P(1 > 2) = Phi( (R1 - R2) / (sqrt(2) sigma) )`, with `Phi` the standard normal CDF.
#
# Return it for arrays of shape `(n,)`.
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[sqrt2]` The noise of a *difference* has standard deviation `sqrt(2) sigma`, not `sigma`.
# * `[normal-cdf]` Thurstone uses the normal CDF `Phi`, not the logistic sigmoid of Bradley-Terry.
#
# </details>
#
# *Allowed:* numpy, `scipy.special` (`ndtr`, `erf`, `log_ndtr`), `scipy.stats.norm`.
# Everything else in course_lib is switched off while graded.
# *Graded on:* random returns and `sigma`, monotonicity in `R1 - R2`, symmetry, `1e3`.


# %% thurstone_probability__solution allow=[]
def thurstone_probability(returns_1, returns_2, sigma=1.0):
    """Thurstone case V ``Phi((R1 - R2) / (sqrt(2) sigma))`` (M2-3.6), shape ``(n,)``."""
    ### BEGIN SOLUTION
    d = np.asarray(returns_1, dtype=np.float64) - np.asarray(returns_2, dtype=np.float64)
    return scipy.special.ndtr(d / (np.sqrt(2.0) * sigma))
    ### END SOLUTION


# %% thurstone_probability__visible points=1
# Visible tests: shape, equal returns give 1/2, one value.
report = grading.Report("thurstone_probability", points=1)
with report.case("[sqrt2] returns [0, sqrt(2)] vs [0, 0], sigma = 1"):
    p = report.call(thurstone_probability, np.array([0.0, np.sqrt(2)]), np.zeros(2))
    report.require(grading.array_message(p, "P", (2,)))
    if np.isclose(np.asarray(p, dtype=float)[0], 1 / np.sqrt(2 * np.pi), rtol=1e-9):
        raise grading.GradingFailure(
            f"for equal returns your P is {float(np.asarray(p)[0]):.6g} = 1/sqrt(2 pi), the "
            "normal density at 0; a preference probability there is 1/2, the normal CDF Phi(0) "
            "(scipy.special.ndtr), not its density (M2-3.6)")
    report.require(grading.compare(p, [0.5, scipy.special.ndtr(1.0)], "P",
                                   hint="the noise of a difference has std sqrt(2) sigma"))
with report.case("[normal-cdf] returns [1] vs [0], sigma = 1 / sqrt(2): P = Phi(1) = 0.841"):
    p = report.call(thurstone_probability, np.array([1.0]), np.zeros(1), 1 / np.sqrt(2))
    report.require(grading.array_message(p, "P", (1,)))
    if np.isclose(np.asarray(p, dtype=float)[0], scipy.special.ndtr(2**-0.25), rtol=1e-9):
        raise grading.GradingFailure(
            f"your P is {float(np.asarray(p)[0]):.6g} = Phi((R1 - R2) / sqrt(2 sigma)) = "
            "Phi(0.841): sigma is the standard deviation of each return's noise, not its "
            "variance, so the difference has std sqrt(2) sigma and P = Phi((R1 - R2) / "
            "(sqrt(2) sigma)) = Phi(1) (M2-3.6)")
    if np.isclose(np.asarray(p, dtype=float)[0], scipy.special.ndtr(np.sqrt(2)), rtol=1e-9):
        raise grading.GradingFailure(
            f"your P is {float(np.asarray(p)[0]):.6g} = Phi(sqrt(2)), not Phi(1): at sigma = "
            "1 / sqrt(2) that is both Phi((R1 - R2) / (sqrt(2) sigma^2)), the variance sigma^2 "
            "where the standard deviation sigma belongs, and Phi((R1 - R2) / sigma), the sqrt(2) "
            "of a difference left out (the case with sigma = 1 tells them apart: sigma^2 = sigma "
            "there). P = Phi((R1 - R2) / (sqrt(2) sigma)) (M2-3.6)")
    report.require(grading.compare(p, [scipy.special.ndtr(1.0)], "P", hint=(
        "Phi is the standard normal CDF (scipy.special.ndtr), not the sigmoid")))
report.score()


# %% thurstone_probability__hidden points=3
# Hidden tests: reference values for several sigma, monotone in R1 - R2, symmetry, 1e3.
grading.require_attempted(thurstone_probability)  # fails until thurstone_probability is written
### BEGIN HIDDEN TESTS
report = grading.Report("thurstone_probability", points=3)
for _seed, _sigma in zip(grading.seeds("thurstone_probability", 3), (1.0, 0.4, 2.5), strict=True):
    _rng = np.random.default_rng(_seed)
    _r1, _r2 = 2 * _rng.normal(size=30), 2 * _rng.normal(size=30)
    with report.case(f"30 random pairs (seed={_seed}), sigma={_sigma}"):
        p = report.call(thurstone_probability, _r1, _r2, _sigma)
        report.require(grading.array_message(p, "P", (30,)))
        _ref = preferences.thurstone_probability(_r1, _r2, _sigma)
        if (_sigma != 1.0 and grading.compare(p, _ref, "P", atol=1e-10) is not None
                and np.allclose(p, scipy.special.ndtr((_r1 - _r2) / (np.sqrt(2) * _sigma**2)),
                                rtol=1e-9, atol=1e-12)):
            raise grading.GradingFailure(
                f"yours is Phi((R1 - R2) / (sqrt(2) sigma^2)) on all 30 pairs (sigma = {_sigma}): "
                "the variance sigma^2 where the standard deviation sigma belongs. P = "
                "Phi((R1 - R2) / (sqrt(2) sigma)) (M2-3.6)")
        report.require(grading.compare(p, _ref, "P", atol=1e-10,
                                       hint="Phi((R1 - R2) / (sqrt(2) sigma))"))
with report.case("monotone and symmetric in R1 - R2 (sigma = 0.8)"):
    _d = np.linspace(-4, 4, 41)
    p = report.call(thurstone_probability, _d, np.zeros(41), 0.8)
    q = report.call(thurstone_probability, np.zeros(41), _d, 0.8)
    report.require(grading.array_message(p, "P", (41,)))
    report.require(grading.array_message(q, "P", (41,)))
    if not (np.diff(p) > 0).all():
        _i = int(np.argmax(np.diff(p) <= 0))
        raise grading.GradingFailure(
            f"P should increase with R1 - R2, but P({_d[_i]:.1f}) = {p[_i]:.4g} >= "
            f"P({_d[_i + 1]:.1f}) = {p[_i + 1]:.4g}")
    report.require(grading.compare(p + q, np.ones(41), "P(1 > 2) + P(2 > 1)", atol=1e-12))
with report.case("stability: differences of +-1e3"):
    p = report.call(thurstone_probability, np.array([1e3, -1e3]), np.zeros(2))
    report.require(grading.array_message(p, "P", (2,)))
    report.require(grading.compare(p, [1.0, 0.0], "P", atol=1e-12))
report.score()
### END HIDDEN TESTS


# %% [markdown] fit_reward_from_preferences__intro
# ## Exercise 6 — learning a reward from segment preferences: `fit_reward_from_preferences` ★★★ (about 35 min, 12 points)
#
# The reward model is linear, `r_theta(s, a) = theta . phi[s, a]` (M2-4.1). A segment's
# return is the **sum** of its per-step rewards (M2-4.2), so for a pair of segments with
# per-step features `features_1[n]`, `features_2[n]` (each `(L, K)`)
#
# `z_n = beta (R_theta(sigma^1_n) - R_theta(sigma^2_n)) = beta theta . (sum_t features_1[n, t] - sum_t features_2[n, t])`.
#
# Fit `theta` by minimising the mean BT loss (M2-4.4) plus a small ridge term,
#
# `L(theta) = -(1/n) sum_n [ y_n log sigmoid(z_n) + (1 - y_n) log sigmoid(-z_n) ] + (l2 / 2) ||theta||^2`,
#
# **in torch** (float64), starting from `theta = 0`. `L` is strictly convex, so it has
# one minimiser, and the tests compare with it: run the optimiser to convergence. The
# precision required: `||grad L(theta)|| <= 1e-5` at your `theta` (visible tests), and `theta`
# within `1e-5 + 1e-4 |theta*_k|` of the minimiser `theta*` in every entry `k` (hidden tests);
# L-BFGS as in the hint reaches a gradient of 1e-10.
#
# <details><summary>Hint: an optimiser that converges in one call</summary>
#
# `torch.optim.LBFGS([theta], lr=1, max_iter=200, tolerance_grad=1e-10,
# tolerance_change=1e-14, line_search_fn="strong_wolfe")` with one `step(closure)`, and
# `torch.nn.functional.logsigmoid` for the stable log-sigmoid.
# </details>
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[sum-returns]` A segment's return is the **sum** of its step rewards (M2-4.2), not their mean.
# * `[converge]` A few dozen gradient steps stop far from the minimiser: the tests check that
#   the gradient of `L` vanishes at your `theta`.
#
# </details>
#
# Inputs: `features_1`, `features_2` numpy arrays `(n, L, K)`, labels `y` `(n,)` (0, 1 or
# 0.5). Return `theta` as a numpy array `(K,)`.
#
# *Allowed:* numpy, torch. Everything else in course_lib is switched off while graded.
# *Graded on:* labels from a seeded synthetic oracle (BT on the true segment returns)
# with segment lengths 3 and 6: `theta` equals the minimiser of `L`, points in the
# direction of the true reward (cosine > 0.9), the result is deterministic, and a call
# takes less than 3 s.


# %% fit_reward_from_preferences__solution allow=[]
def fit_reward_from_preferences(features_1, features_2, y, l2=1e-2, beta=1.0):
    """Linear reward weights ``theta`` ``(K,)`` minimising the mean BT loss (M2-4.4) + ridge."""
    ### BEGIN SOLUTION
    X = torch.as_tensor(features_1.sum(axis=1) - features_2.sum(axis=1))  # (n, K): sums (M2-4.2)
    y_t = torch.as_tensor(y, dtype=torch.float64)
    theta = torch.zeros(X.shape[1], dtype=torch.float64, requires_grad=True)
    opt = torch.optim.LBFGS([theta], lr=1.0, max_iter=200, tolerance_grad=1e-10,
                            tolerance_change=1e-14, line_search_fn="strong_wolfe")
    logsig = torch.nn.functional.logsigmoid

    def closure():
        opt.zero_grad()
        z = beta * (X @ theta)
        loss = -(y_t * logsig(z) + (1 - y_t) * logsig(-z)).mean() + 0.5 * l2 * (theta @ theta)
        loss.backward()
        return loss

    opt.step(closure)
    return theta.detach().numpy().copy()
    ### END SOLUTION


# %% fit_reward_from_preferences__visible points=2
# Visible tests: shape and the direction of the true reward on a small oracle-labelled set.
report = grading.Report("fit_reward_from_preferences", points=2, call_timeout=20)
_rng = np.random.default_rng(0)
_theta_true = np.array([1.0, -0.5, 0.0])
_F1, _F2 = _rng.normal(size=(150, 4, 3)), _rng.normal(size=(150, 4, 3))
_y = preferences.sample_preferences(np.concatenate([_F1.sum(1), _F2.sum(1)]) @ _theta_true,
                                    np.stack([np.arange(150), 150 + np.arange(150)], 1), _rng)
def _grad_L(th, F1, F2, y, l2=1e-2, beta=1.0):
    """The gradient of L (M2-4.4) plus the ridge term at theta, in numpy."""
    d = F1.sum(axis=1) - F2.sum(axis=1)  # (n, K): summed features (M2-4.2)
    z = beta * d @ th
    return -((y - 1 / (1 + np.exp(-z))) * beta) @ d / len(y) + l2 * th


def _L(th, F1, F2, y, l2=1e-2, beta=1.0):
    """L (M2-4.4) plus the ridge term at theta, in numpy."""
    z = beta * (F1.sum(axis=1) - F2.sum(axis=1)) @ th
    return float(np.mean(y * np.logaddexp(0, -z) + (1 - y) * np.logaddexp(0, z)) + l2 / 2 * th @ th)


def _not_the_minimiser(th, F1, F2, y, where=""):
    """What the grader can say of a theta at which grad L does not vanish: which other
    objective it minimises, if one of the usual variants; else how far L went from L(0)."""
    g = np.linalg.norm(_grad_L(th, F1, F2, y))
    L_steps = F1.shape[1]
    others = {  # the gradient of each variant of L at the student's theta
        "mean segment returns (M2-4.2 sums the steps)":
            _grad_L(th, F1 / L_steps, F2 / L_steps, y) if L_steps > 1 else None,
        "no ridge term": _grad_L(th, F1, F2, y, l2=0.0),
        "the ridge term l2 ||theta||^2 (no 1/2)": _grad_L(th, F1, F2, y, l2=2e-2),
    }
    others = {k: np.linalg.norm(v) for k, v in others.items() if v is not None}
    head = (f"||grad L(theta)|| = {g:.3g} at your theta{where}: it is not the minimiser of L "
            "(M2-4.4 with its ridge term l2/2 ||theta||^2)")
    for words, g_other in others.items():
        if g_other < 1e-6 and g > 100 * g_other:
            return f"{head}; it minimises L with {words} (gradient {g_other:.2g} there)"
    L_th, L_0 = _L(th, F1, F2, y), float(np.log(2))
    th_min = reward_learning.fit_reward_from_preferences(F1, F2, y)
    L_min = _L(th_min, F1, F2, y)
    tried = "; ".join(f"{words}: {g_other:.2g}" for words, g_other in others.items())
    out = f"{head}, nor of L with a usual change (gradients there: {tried})"
    if L_min < L_th < L_0:
        return (f"{out}. L(theta) = {L_th:.6g} lies between L(0) = log 2 and min L = "
                f"{L_min:.6g} ({L_th - L_min:.2g} above it), {np.linalg.norm(th - th_min):.2g} "
                "from the minimiser: did the "
                "optimiser stop before it? The tests need ||grad L|| <= 1e-5 (L-BFGS as in the "
                "hint reaches 1e-10)")
    return f"{out}. L(theta) = {L_th:.6g}, L(0) = log 2 = {L_0:.4g}, min L = {L_min:.6g}"


with report.case("[sum-returns] 150 oracle-labelled pairs of L = 4 steps: the gradient of L vanishes"):
    th = report.call(fit_reward_from_preferences, _F1, _F2, _y)
    report.require(grading.array_message(th, "theta", (3,)))
    _g = np.linalg.norm(_grad_L(th, _F1, _F2, _y))
    if _g > 1e-5:
        raise grading.GradingFailure(_not_the_minimiser(th, _F1, _F2, _y), hint=(
            "the return of a segment is the sum over its steps (M2-4.2), z = beta theta . "
            "(sum_t features_1 - sum_t features_2)"))
with report.case("[converge] 150 pairs of one step each: the optimiser ran to convergence"):
    th = report.call(fit_reward_from_preferences, _F1[:, :1], _F2[:, :1], _y)
    report.require(grading.array_message(th, "theta", (3,)))
    _g = np.linalg.norm(_grad_L(th, _F1[:, :1], _F2[:, :1], _y))
    if _g > 1e-5:
        raise grading.GradingFailure(_not_the_minimiser(
            th, _F1[:, :1], _F2[:, :1], _y, " with one step per segment"), hint=(
            "the optimiser stopped before the minimiser: run L-BFGS to convergence, or many "
            "more steps"))
with report.case("150 oracle-labelled pairs, L = 4, K = 3: shape and cosine > 0.9"):
    th = report.call(fit_reward_from_preferences, _F1, _F2, _y)
    report.require(grading.array_message(th, "theta", (3,)))
    _cos = th @ _theta_true / (np.linalg.norm(th) * np.linalg.norm(_theta_true) + 1e-300)
    if _cos < 0.9:
        raise grading.GradingFailure(f"cosine(theta, theta_true) = {_cos:.3f} < 0.9: the "
                                     "learned reward does not point towards the true one")
report.score()


# %% fit_reward_from_preferences__hidden points=10
# Hidden tests: seeded oracle data, L = 3 and 6: the minimiser, cosine > 0.9, determinism, time.
grading.require_attempted(fit_reward_from_preferences)  # fails until it is written
### BEGIN HIDDEN TESTS
report = grading.Report("fit_reward_from_preferences", points=10, call_timeout=20)


def _oracle_data(seed, n, L, K, beta):
    """Gaussian per-step features; labels from BT on the true (summed) segment returns."""
    rng = np.random.default_rng(seed)
    theta_true = rng.normal(size=K)
    theta_true /= np.linalg.norm(theta_true)
    F1, F2 = rng.normal(size=(n, L, K)), rng.normal(size=(n, L, K))
    returns = np.concatenate([F1.sum(1), F2.sum(1)]) @ theta_true  # (M2-4.2): sums over steps
    y = preferences.sample_preferences(returns, np.stack([np.arange(n), n + np.arange(n)], 1),
                                       rng, beta=beta)
    return F1, F2, y, theta_true


def _objective_gradient(th, F1, F2, y, l2, beta):
    """Gradient of L at th: zero at the minimiser."""
    X = F1.sum(1) - F2.sum(1)
    p = preferences.bt_probability(beta * (X @ th), 0.0)
    return beta * X.T @ (p - y) / len(y) + l2 * th


_cases = [(3, 4, 1e-2, 1.0, 200), (6, 5, 1e-2, 1.0, 250), (3, 6, 0.1, 2.0, 200)]
for _seed, (_L, _K, _l2, _beta, _n) in zip(grading.seeds("fit_reward_from_preferences", 3),
                                          _cases, strict=True):
    _F1, _F2, _y, _theta_true = _oracle_data(_seed, _n, _L, _K, _beta)
    _ref = reward_learning.fit_reward_from_preferences(_F1, _F2, _y, l2=_l2, beta=_beta)
    _label = f"{_n} pairs, L={_L}, K={_K}, l2={_l2}, beta={_beta} (seed={_seed})"
    with report.case(f"{_label}: theta is the minimiser of L"):
        th = report.call(fit_reward_from_preferences, _F1, _F2, _y, _l2, _beta)
        report.require(grading.array_message(th, "theta", (_K,)))
        _g = np.abs(_objective_gradient(th, _F1, _F2, _y, _l2, _beta)).max()
        _g2 = np.abs(_objective_gradient(th, _F1, _F2, _y, 2 * _l2, _beta)).max()  # l2 ||th||^2
        if (grading.compare(th, _ref, "theta", atol=1e-5, rtol=1e-4) is not None
                and _g2 < 1e-6 and _g > 100 * _g2):
            raise grading.GradingFailure(
                f"your theta minimises the mean BT loss + l2 ||theta||^2 (its gradient there is "
                f"{_g2:.2g}), not L = mean BT loss + (l2/2) ||theta||^2 (gradient {_g:.2g}): "
                "the ridge term is counted twice")
        _g1 = np.abs(_objective_gradient(th, _F1, _F2, _y, _l2, 1.0)).max()  # beta left out
        if (_beta != 1.0 and grading.compare(th, _ref, "theta", atol=1e-5, rtol=1e-4) is not None
                and _g1 < 1e-6 and _g > 100 * _g1):
            raise grading.GradingFailure(
                f"your theta minimises L with beta = 1 (its gradient there is {_g1:.2g}), not "
                f"with beta = {_beta:g} (gradient {_g:.2g}): beta scales the return "
                "difference, P = sigmoid(beta (R1 - R2)) (M2-4.3)")
        _err = float(np.abs(np.asarray(th, dtype=float) - _ref).max())
        if 1e-5 < _err < 1e-3 and _g < 1e-3:
            raise grading.GradingFailure(
                f"your theta is {_err:.2g} from the minimiser at most, and the gradient of L "
                f"there is {_g:.2g}, small but not 0: near the minimiser of the right L, not at "
                "it (did the optimiser stop at its default tolerance? the exercise's hint runs "
                "L-BFGS with tolerance_grad=1e-10)")
        report.require(grading.compare(th, _ref, "theta", atol=1e-5, rtol=1e-4, hint=(
            f"the gradient of L at your theta is {_g:.2g} (0 at the minimiser). Segment "
            "returns are sums over the L steps; the ridge term is (l2/2)||theta||^2")))
    with report.case(f"{_label}: cosine with the true reward > 0.9"):
        th = report.call(fit_reward_from_preferences, _F1, _F2, _y, _l2, _beta)
        report.require(grading.array_message(th, "theta", (_K,)))
        _cos = th @ _theta_true / (np.linalg.norm(th) + 1e-300)
        if _cos < 0.9:
            raise grading.GradingFailure(f"cosine(theta, theta_true) = {_cos:.3f} < 0.9")
with report.case("deterministic and fast: two calls agree, each under 3 s of CPU time"):
    _F1, _F2, _y, _ = _oracle_data(grading.seeds("fit_reward_from_preferences", 4)[-1],
                                   300, 5, 6, 1.0)
    _t0 = report.elapsed  # CPU seconds of your code, measured by the grader (not wall time)
    first = report.call(fit_reward_from_preferences, _F1, _F2, _y)
    _seconds = report.elapsed - _t0
    second = report.call(fit_reward_from_preferences, _F1, _F2, _y)
    report.require(grading.array_message(first, "theta", (6,)))
    if not np.array_equal(first, second):
        raise grading.GradingFailure("two calls with the same inputs returned different theta")
    if _seconds > 3.0:
        raise grading.GradingFailure(f"one call took {_seconds:.1f} s of CPU time (limit 3 s)")
report.score()
### END HIDDEN TESTS


# %% [markdown] explain_proxy_reward__intro
# ## Written answer 1 — a learned reward is a proxy ★★ (about 10 min, 5 points)
#
# The reward you fit in exercise 6 is learned from a finite set of preferences over segments
# the annotator happened to see. In 3-5 sentences: describe one concrete way a policy that is
# optimised hard against `r_theta` could score high under `r_theta` but low under the true reward
# (reward hacking / Goodhart), and name one mechanism from the lecture that reduces the risk and
# say why it helps.
#
# *Graded by hand* (a TA reads it in the formgrader): a few sentences, in your own words.
# Write your answer in the next cell, replacing `YOUR ANSWER HERE`.

# %% [markdown] explain_proxy_reward__written points=5
# ### BEGIN SOLUTION
# *Model answer.* `r_theta` is accurate only where the training segments lie; an optimiser
# seeks out states and actions where `r_theta` is high, and these are often exactly the
# off-distribution regions where no preference constrained it (e.g. a feature combination no
# compared segment contained, so its weight is extrapolated). The policy then scores high on
# the proxy while the true return drops (Goodhart: the measure stops being a good measure once
# optimised). Mitigations: an ensemble with disagreement-based queries (M2-4.5) asks the
# annotator exactly where the members disagree, i.e. where the proxy is unreliable; a KL
# penalty to a reference policy or early stopping keeps the policy near the data; refitting the
# reward on the policy's own new segments (online feedback) closes the gap.
#
# **Rubric** (5 points)
#
# * 2 points: a concrete mechanism of exploitation (off-distribution extrapolation, a feature
#   the annotator never saw varied, spurious correlation), not just "the reward is wrong".
# * 1 point: named as reward hacking / Goodhart (proxy up, true return down).
# * 2 points: one mitigation with the reason it helps (ensemble disagreement queries, KL to a
#   reference policy, online re-labelling, uncertainty penalty).
# ### END SOLUTION

# %% [markdown] select_queries_by_disagreement__intro
# ## Exercise 7 — active queries: `select_queries_by_disagreement` ★★ (about 20 min, 9 points)
#
# Christiano et al. (2017) train a bootstrapped ensemble of `M` reward models and ask
# the annotator about the candidate pairs on which the members disagree most (M2-4.5).
# Here the members are linear, `thetas[m]` of shape `(K,)`. For candidate pair `n`
# (per-step features `features_1[n]`, `features_2[n]`, each `(L, K)`), member `m`
# predicts
#
# `p[m, n] = sigmoid(beta (thetas[m] . sum_t features_1[n, t] - thetas[m] . sum_t features_2[n, t]))`,
#
# and the disagreement on pair `n` is the **variance over members** of `p[m, n]`.
# Return the indices of the `k` candidates with the largest disagreement, **most
# disputed first**, as an int array `(k,)`.
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[variance-of-p]` Disagreement is the variance of the predicted **probabilities**, not of
#   the return differences (see below).
# * `[most-disputed-first]` Sort in *decreasing* variance and keep the first `k`.
# * `[shape-k]` Return exactly `k` integer indices, shape `(k,)`.
#
# </details>
#
# Why the variance of the probabilities and not, say, of the return differences?
# Members that all agree a segment is much better (differences of 10 or 20) disagree
# a lot about the return but not at all about the answer; a query there teaches
# nothing.
#
# *Allowed:* numpy, your `bt_probability` (exercise 1; while graded it is replaced by
# the reference). Everything else in course_lib is switched off while graded.
# *Graded on:* random ensembles and candidate pools (some pairs clear-cut, some
# close), `k` from 1 to 10, compared with the reference.


# %% select_queries_by_disagreement__solution allow=[]
def select_queries_by_disagreement(thetas, features_1, features_2, k, beta=1.0):
    """Indices ``(k,)`` of the candidates with the largest variance over members of (M2-4.3)."""
    ### BEGIN SOLUTION
    diff = features_1.sum(axis=1) - features_2.sum(axis=1)  # (n, K) summed features (M2-4.2)
    gap = thetas @ diff.T  # (M, n) return differences of every member
    p = bt_probability(gap, np.zeros_like(gap), beta)  # (M, n) predicted preferences
    variance = p.var(axis=0)  # (n,) disagreement
    return np.argsort(-variance, kind="stable")[:k]
    ### END SOLUTION


# %% select_queries_by_disagreement__visible points=2
# Visible tests: three candidates, two members: the disputed pair comes first.
report = grading.Report("select_queries_by_disagreement", points=2)
_bt = {"bt_probability": preferences.bt_probability}
_thetas = np.array([[1.0, 0.0], [0.0, 1.0]])  # member 0 likes feature 0, member 1 feature 1
_F1 = np.array([[[1.0, 1.0]], [[2.0, 0.0]], [[0.5, 0.0]]])  # (3 pairs, L = 1, K = 2)
_F2 = np.array([[[0.0, 0.0]], [[0.0, 2.0]], [[0.0, 0.0]]])
with report.case("[shape-k] k = 2 of 3 candidates: an int array of shape (2,)"):
    idx = np.asarray(report.call(select_queries_by_disagreement, _thetas, _F1, _F2, 2,
                                 substitute=_bt))
    if idx.shape != (2,):
        raise grading.GradingFailure(
            f"the result has shape {idx.shape}; return the k = 2 indices of the most disputed "
            "candidates as a 1-d array of shape (k,) (not the variances, not all n indices)")
    if not np.issubdtype(idx.dtype, np.integer):
        raise grading.GradingFailure(f"the indices have dtype {idx.dtype}; return integers "
                                     "(np.argsort gives them)")
with report.case("[most-disputed-first] pair 1 splits the members, pair 0 does not"):
    idx = report.call(select_queries_by_disagreement, _thetas, _F1, _F2, 2, substitute=_bt)
    report.require(grading.compare(np.asarray(idx), [1, 2], "indices", hint=(
        "both members prefer the first segment of pair 0; they disagree most on pair 1: "
        "most disputed first")))
_F1v = np.array([[[10.0, 20.0]], [[1.0, 0.0]]])  # pair 0: both members sure, by 10 and 20
_F2v = np.array([[[0.0, 0.0]], [[0.0, 1.0]]])  # pair 1: differences +1 and -1
with report.case("[variance-of-p] pair 0: differences 10 and 20 (both sure); pair 1: +1 and -1"):
    idx = report.call(select_queries_by_disagreement, _thetas, _F1v, _F2v, 1, substitute=_bt)
    report.require(grading.compare(np.asarray(idx), [1], "indices", hint=(
        "the members disagree about the return differences of pair 0 (10 vs 20) but not "
        "about the answer (both P ~ 1): use the variance of the probabilities")))
report.score()


# %% select_queries_by_disagreement__hidden points=7
# Hidden tests: random ensembles and candidate pools, k from 1 to 10, against the reference.
grading.require_attempted(select_queries_by_disagreement)  # fails until it is written
### BEGIN HIDDEN TESTS
report = grading.Report("select_queries_by_disagreement", points=7)
_bt = {"bt_probability": preferences.bt_probability}
_cases = [(5, 4, 3, 40, 5), (8, 3, 2, 60, 10), (3, 6, 4, 30, 1), (6, 5, 1, 50, 7)]
for _seed, (_M, _K, _L, _n, _k) in zip(grading.seeds("select_queries_by_disagreement", 4),
                                      _cases, strict=True):
    _rng = np.random.default_rng(_seed)
    _thetas = _rng.normal(size=_K) + 0.6 * _rng.normal(size=(_M, _K))  # a common direction
    _scale = np.where(_rng.random(_n) < 0.4, 4.0, 0.4)[:, None, None]  # clear-cut and close
    _F1 = _scale * _rng.normal(size=(_n, _L, _K))
    _F2 = _scale * _rng.normal(size=(_n, _L, _K))
    _ref = reward_learning.select_queries_by_disagreement(_thetas, _F1, _F2, _k)
    _label = f"M={_M} members, {_n} candidates, L={_L}, K={_K}, k={_k} (seed={_seed})"
    with report.case(_label):
        idx = report.call(select_queries_by_disagreement, _thetas, _F1, _F2, _k, substitute=_bt)
        report.require(grading.array_message(np.asarray(idx), "indices", (_k,)))
        _p = reward_learning.linear_preference_probabilities(_thetas, _F1, _F2)
        _var = _p.var(axis=0)
        if set(np.asarray(idx).tolist()) != set(_ref.tolist()):
            _missing = sorted(set(_ref.tolist()) - set(np.asarray(idx).tolist()))[:3]
            raise grading.GradingFailure(
                f"you did not pick the {_k} most disputed pairs: e.g. candidate {_missing[0]} "
                f"has variance {_var[_missing[0]]:.3g} of the predicted P across members, "
                f"more than your pick's smallest, {_var[np.asarray(idx)].min():.3g}")
        report.require(grading.compare(np.asarray(idx), _ref, "indices", hint=(
            "order them from the most to the least disputed")))
# beta < 1: without beta the picks change set (with beta = 3 they kept the set, only the order
# moved), and not as a mean over the steps would change them (that keeps this set)
with report.case("beta = 0.3 changes which pairs are disputed"):
    _rng = np.random.default_rng(grading.seeds("select_queries_by_disagreement", 5)[-1])
    _thetas = _rng.normal(size=(4, 3))
    _F1, _F2 = _rng.normal(size=(40, 2, 3)), _rng.normal(size=(40, 2, 3))
    idx = report.call(select_queries_by_disagreement, _thetas, _F1, _F2, 6, 0.3, substitute=_bt)
    report.require(grading.array_message(np.asarray(idx), "indices", (6,)))
    _ref = reward_learning.select_queries_by_disagreement(_thetas, _F1, _F2, 6, 0.3)
    if not np.array_equal(np.asarray(idx), _ref):
        # evidence for "beta unused": the beta = 1 picks, and no change when beta moves
        _ref1 = reward_learning.select_queries_by_disagreement(_thetas, _F1, _F2, 6)
        idx2 = report.call(select_queries_by_disagreement, _thetas, _F1, _F2, 6, 0.24,
                           substitute=_bt)
        if np.array_equal(np.asarray(idx), _ref1) and np.array_equal(np.asarray(idx2), idx):
            raise grading.GradingFailure(
                f"your indices {np.asarray(idx).tolist()} are the picks for beta = 1, not for "
                f"beta = 0.3 ({_ref.tolist()}), and they did not change at all when beta went "
                "from 0.3 to 0.24: the members' predictions ignore beta; p[m, n] = sigmoid(beta "
                "(thetas[m] . (sum_t features_1[n, t] - sum_t features_2[n, t]))) (M2-4.5)")
    report.require(grading.compare(np.asarray(idx), _ref, "indices",
                                   hint="pass beta on to the predicted probabilities"))
report.score()
### END HIDDEN TESTS


# %% [markdown] q_iia__intro
# ## Question 1 — which model when? ★ (about 5 min, 2 points)
#
# Plackett-Luce (M2-3.4) satisfies Luce's choice axiom: the odds of choosing item `i` over
# item `j` are `exp(theta_i) / exp(theta_j)` in *every* set of shown items that contains
# both (independence of irrelevant alternatives, IIA). Which statement is true?
#
# * **a)** Under Plackett-Luce, showing a third segment can reverse which of two segments an
#   annotator is more likely to pick first.
# * **b)** Davidson's tie parameter `nu` breaks the dependence on `R1 - R2` alone, so a Davidson
#   model can only be fitted if the scores are known up to their scale and shift.
# * **c)** Thurstone case V and Bradley-Terry make opposite predictions: whenever one says `P(1 >
#   2) > 1/2`, the other says `P(1 > 2) < 1/2`.
# * **d)** IIA fails for near-duplicates: a copy of segment `j` should split `j`'s share, but
#   Plackett-Luce takes share from every item in proportion.
#
# Set `answer_iia` to the letter of your choice, e.g. `answer_iia = "a"`.


# %% q_iia__answer
# Replace the next line by answer_iia = "<letter>", one of "a", "b", "c", "d".
### BEGIN SOLUTION
answer_iia = "d"
### END SOLUTION


# %% q_iia__hidden points=2
# Hidden test: the answer to question 1; every wrong option explains why it is wrong.
grading.require_attempted(answer_iia)  # fails until answer_iia is written
### BEGIN HIDDEN TESTS
_why_not = {
    "a": (
        "a) is wrong: that is exactly what IIA rules out. Under Plackett-Luce the first "
        "choice from any shown set S is softmax(theta) over S, so P(i first) / P(j first) = "
        "exp(theta_i - theta_j) whatever else is in S; a third segment can lower both "
        "probabilities but never reverse their order."
    ),
    "b": (
        "b) is wrong: Davidson's probabilities, divided by sqrt(s1 s2), depend only on R1 - "
        "R2 and nu, e.g. P(tie) = nu / (e^{d/2} + e^{-d/2} + nu). Like Bradley-Terry, the "
        "scores are identifiable only up to a shift (we fix the mean to zero) and nu is "
        "fitted together with them by maximum likelihood."
    ),
    "c": (
        "c) is wrong: both are increasing functions of R1 - R2 that equal 1/2 at R1 = R2 "
        "(sigmoid vs. the normal CDF Phi), so they always agree on which segment is more "
        "likely preferred; they differ only in the shape of the curve, mostly in the tails."
    ),
}
grading.multiple_choice(
    "q_iia", "answer_iia", answer_iia, _why_not, points=2, title="Question 1 (IIA and ties)"
)
### END HIDDEN TESTS


# %% [markdown] deep_maxent_irl_step__intro
# ## Exercise 8 — one step of Deep MaxEnt IRL: `deep_maxent_irl_step` ★★★ (about 30 min, 13 points)
#
# Deep MaxEnt IRL (Wulfmeier et al. 2015) keeps the MaxEnt model of M1 but computes the
# state reward with a network, `r = net(features)` (M2-1.2). The log-likelihood depends on the
# network's parameters `theta` only through the reward vector `r`, and its gradient with
# respect to that vector is the **visitation difference** (M2-1.4)
#
# * `grad_r[s] = mu_E[s] - mu_pi[s]`,
#
# the expert's state visitation counts minus those of the soft-optimal policy of `r`. The
# chain rule (M2-1.5) turns it into the gradient for `theta`: one backward pass through the
# network with `grad_r` as the *upstream gradient*. Torch optimisers **minimise**, so you
# minimise `-L` and the upstream gradient is `-grad_r`.
#
# Write one update of the network that raises the likelihood: compute `grad_r` for the
# reward `r` `(S,)` the network gives now, with `mu_pi` `(S,)` the state visitation of its
# soft-optimal policy (M1's backward and forward passes, with the given `gamma` and
# `horizon`), then take one optimiser step on the gradient that the chain rule (M2-1.5)
# gives the parameters. The optimiser may hold gradients from an earlier step: clear them first.
#
# Arguments: `net` a float64 `torch.nn.Module` mapping `(S, K)` features to `(S,)` rewards,
# `optimizer` a torch optimiser over `net.parameters()`, `features` `(S, K)` (numpy),
# `P` `(S, A, S)` (or sparse), `rho0` `(S,)`, `mu_E` `(S,)` (computed with the same `gamma`
# and horizon), `gamma`, `horizon` (`None`: discounted; an int `T`: finite horizon).
#
# **Return** plain numpy data: `(grad_r, theta)` with `grad_r` `(S,)` computed *before* the
# update and `theta` all parameters of the network *after* the update as one vector,
# `torch.nn.utils.parameters_to_vector(net.parameters()).detach().numpy()`.
#
# <details><summary>Hint: the update in four lines of torch and course_lib</summary>
#
# 1. `r = net(torch.as_tensor(features))`, shape `(S,)` (keep it: it is part of the autograd graph);
# 2. with `R = r.detach().numpy()`: `pi = maxent.soft_value_iteration(P, R, gamma, horizon=horizon)[2]`
#    (the backward pass), and `maxent.state_action_visitation(P, pi, rho0, gamma=gamma,
#    horizon=horizon)` (the forward pass, an `(S, A)` array) summed over the actions is `mu_pi`;
# 3. `grad_r = mu_E - mu_pi`;
# 4. `optimizer.zero_grad()`, `r.backward(gradient=torch.as_tensor(-grad_r))`, `optimizer.step()`.
#
# </details>
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[upstream-sign]` Optimisers minimise: back-propagate `-grad_r`, so the step *raises* the
#   likelihood.
# * `[pass-gamma]` Pass `gamma` (and `horizon`) to both passes: `mu_E` was computed with them.
#
# </details>
#
# *Allowed:* numpy, torch, `maxent.soft_value_iteration`, `maxent.state_action_visitation`,
# `mdp.occupancy_measure`, `deep_maxent.RewardNet` (the network you are given). Everything else in course_lib is switched off while graded.
# *Graded on:* seeded ObjectWorlds (dense and sparse `P`), discounted and finite horizon,
# SGD and Adam (also an Adam optimiser that has already taken a step); `grad_r` and
# `theta` are compared with the reference.


# %% deep_maxent_irl_step__solution allow=[maxent.soft_value_iteration, maxent.state_action_visitation, mdp.occupancy_measure, deep_maxent.RewardNet]
def deep_maxent_irl_step(net, optimizer, features, P, rho0, mu_E, gamma, horizon=None):
    """One Deep MaxEnt IRL update (M2-1.4)-(M2-1.5); returns ``(grad_r, theta)`` as numpy arrays."""
    ### BEGIN SOLUTION
    r = net(torch.as_tensor(features, dtype=torch.float64))  # (S,), in the autograd graph
    R = r.detach().numpy()
    _, _, pi = maxent.soft_value_iteration(P, R, gamma, horizon=horizon)  # backward pass
    D_sa = maxent.state_action_visitation(P, pi, rho0, gamma=gamma, horizon=horizon)
    grad_r = mu_E - D_sa.sum(axis=1)  # (M2-1.4)
    optimizer.zero_grad()
    r.backward(gradient=torch.as_tensor(-grad_r))  # minimise -L: chain rule (M2-1.5)
    optimizer.step()
    theta = torch.nn.utils.parameters_to_vector(net.parameters()).detach().numpy().copy()
    return grad_r, theta
    ### END SOLUTION


# %% deep_maxent_irl_step__visible points=3
# Visible tests: a 4x4 ObjectWorld, horizon 6: shapes, grad_r = mu_E - mu_pi, one SGD step of the network.
report = grading.Report("deep_maxent_irl_step", points=3)
_world = objectworld.make_objectworld(4, 3, 2, np.random.default_rng(0))
_f = _world.features / 4
_demo = mdp.sample_trajectories(_world.P, mdp.value_iteration(_world.P, _world.R, 0.9)[1],
                                _world.rho0, 20, 6, np.random.default_rng(1))
_mu = deep_maxent.empirical_visitation(*_demo, 16, 5, 1.0)


def _fresh():
    """A seeded reward network and its SGD optimiser."""
    net = deep_maxent.make_reward_net(4, (8,), seed=2)
    return net, torch.optim.SGD(net.parameters(), lr=0.1)


_net, _opt = _fresh()
_ref = deep_maxent.deep_maxent_step(_net, _opt, _f, _world.P, _world.rho0, _mu, gamma=1.0,
                                    horizon=6)
_theta_ref = deep_maxent.parameter_vector(_net)
with report.case("[upstream-sign] 4x4 ObjectWorld, horizon 6, gamma 1, SGD(lr=0.1): grad_r and theta"):
    _net, _opt = _fresh()
    out = report.call(deep_maxent_irl_step, _net, _opt, _f, _world.P, _world.rho0, _mu, 1.0,
                      horizon=6)
    grad_r, theta = grading.unpack(out, "deep_maxent_irl_step", ("grad_r", "theta"))
    report.require(grading.array_message(grad_r, "grad_r", (16,)))
    report.require(grading.compare(grad_r, _ref.grad_r, "grad_r",
                                   hint="grad_r = mu_E - mu_pi, mu_pi summed over the actions (M2-1.4)"))
    report.require(grading.array_message(theta, "theta", _theta_ref.shape))
    report.require(grading.compare(theta, _theta_ref, "theta after the step",
                                   hint="back-propagate -grad_r from r, then optimizer.step()"))
_mu9 = deep_maxent.empirical_visitation(*_demo, 16, 5, 0.9)
_net, _opt = _fresh()
_ref9 = deep_maxent.deep_maxent_step(_net, _opt, _f, _world.P, _world.rho0, _mu9, gamma=0.9,
                                     horizon=6)
with report.case("[pass-gamma] 4x4 ObjectWorld, horizon 6, gamma 0.9: grad_r = mu_E - mu_pi"):
    _net, _opt = _fresh()
    out = report.call(deep_maxent_irl_step, _net, _opt, _f, _world.P, _world.rho0, _mu9, 0.9,
                      horizon=6)
    grad_r, theta = grading.unpack(out, "deep_maxent_irl_step", ("grad_r", "theta"))
    report.require(grading.array_message(grad_r, "grad_r", (16,)))
    report.require(grading.compare(grad_r, _ref9.grad_r, "grad_r", hint=(
        "mu_E is discounted with gamma = 0.9: pass gamma=gamma to both passes")))
report.score()


# %% deep_maxent_irl_step__hidden points=10
# Hidden tests: ObjectWorlds, discounted/finite horizon, dense/sparse, SGD/Adam, a warm Adam state.
grading.require_attempted(deep_maxent_irl_step)  # fails until deep_maxent_irl_step is written
### BEGIN HIDDEN TESTS
import copy

report = grading.Report("deep_maxent_irl_step", points=10)


def _instance(seed, size, gamma, horizon, sparse=False):
    """A seeded ObjectWorld, scaled continuous features and expert visitation counts."""
    w = objectworld.make_objectworld(size, 4, 2, np.random.default_rng(seed), sparse=sparse)
    _, pi_E = mdp.value_iteration(w.P, w.R, 0.9)
    demo = mdp.sample_trajectories(w.P, pi_E, w.rho0, 30, horizon or 80,
                                   np.random.default_rng(seed + 1))
    mu = deep_maxent.empirical_visitation(*demo, size * size, 5, gamma)
    return w, w.features / size, mu


def _net_and_optimizer(seed, kind, K=4):
    net = deep_maxent.make_reward_net(K, (8, 8), seed=seed)
    if kind == "adam":
        return net, torch.optim.Adam(net.parameters(), lr=0.05)
    return net, torch.optim.SGD(net.parameters(), lr=0.05)


def _check(out, ref_grad, theta0, theta_ref):
    """Diagnose the student's (grad_r, theta) against the reference, in the lecture's terms."""
    grad_r, theta = grading.unpack(out, "deep_maxent_irl_step", ("grad_r", "theta"))
    report.require(grading.array_message(grad_r, "grad_r", ref_grad.shape))
    if grading.compare(grad_r, ref_grad, "grad_r", atol=1e-7) is not None:
        if grading.compare(grad_r, -ref_grad, "grad_r", atol=1e-7) is None:
            raise grading.GradingFailure(
                "grad_r has the wrong sign: it is mu_pi - mu_E, but the log-likelihood gradient (M2-1.4) "
                "is the expert's visitation minus the policy's, mu_E - mu_pi")
        report.require(grading.compare(
            grad_r, ref_grad, "grad_r", atol=1e-7,
            hint="grad_r = mu_E - mu_pi with mu_pi the visitation of the soft-optimal policy of r, summed "
                 "over the actions, with the same gamma and horizon in both passes"))
    report.require(grading.array_message(theta, "theta", theta_ref.shape))
    if np.allclose(theta, theta0, atol=1e-12):
        raise grading.GradingFailure(
            "the network's parameters did not change: the visitation difference must be "
            "back-propagated through the network (M2-1.5) -- r.backward(gradient=...) on the "
            "network's output r, then optimizer.step() -- not applied to the reward vector")
    if np.allclose(theta - theta0, -(theta_ref - theta0), atol=1e-9):
        raise grading.GradingFailure(
            "theta moved in the wrong direction: torch optimisers minimise, so to increase the "
            "log-likelihood back-propagate -grad_r = mu_pi - mu_E")
    report.require(grading.compare(theta, theta_ref, "theta after the step", atol=1e-8,
                                   hint="one optimizer.zero_grad(), one backward, one step"))


settings = [  # (size, gamma, horizon, sparse, optimiser)
    (5, 0.9, None, False, "sgd"),
    (5, 1.0, 8, False, "sgd"),
    (6, 0.9, 10, False, "adam"),
    (6, 0.8, None, True, "sgd"),
    (5, 0.95, 12, True, "adam"),
]
for seed, (size, gamma, T, sparse, kind) in zip(grading.seeds("deep_maxent_irl_step", 5),
                                                  settings, strict=True):
    w, f, mu = _instance(seed, size, gamma, T, sparse)
    net, opt = _net_and_optimizer(seed, kind)
    theta0 = deep_maxent.parameter_vector(net)
    ref = deep_maxent.deep_maxent_step(net, opt, f, w.P, w.rho0, mu, gamma=gamma, horizon=T)
    theta_ref = deep_maxent.parameter_vector(net)
    label = (f"{size}x{size} ObjectWorld ({'sparse' if sparse else 'dense'} P), "
             f"{f'horizon {T}' if T else 'discounted'}, gamma={gamma}, {kind} (seed={seed})")
    with report.case(label):
        net, opt = _net_and_optimizer(seed, kind)
        out = report.call(deep_maxent_irl_step, net, opt, f, w.P, w.rho0, mu, gamma, horizon=T)
        _check(out, ref.grad_r, theta0, theta_ref)

class _StaleGradient:
    """Carries a parameter's ``.grad`` along when the network is copied or pickled (torch's
    own pickle of a Parameter drops it): it unpickles as ``setattr(param, "grad", grad)``, so
    your function gets the network with the gradients of the earlier step still on it."""

    def __init__(self, param):
        self.param = param

    def __reduce__(self):
        return (setattr, (self.param, "grad", self.param.grad))


seed = grading.seeds("deep_maxent_irl_step_twice", 1)[0]
w, f, mu = _instance(seed, 5, 0.9, 10)
net, opt = _net_and_optimizer(seed, "adam")
deep_maxent.deep_maxent_step(net, opt, f, w.P, w.rho0, mu, gamma=0.9, horizon=10)  # step 1
net._stale_gradients = [_StaleGradient(p) for p in net.parameters()]  # step 1's .grad stays
theta1 = deep_maxent.parameter_vector(net)
net_ref, opt_ref = copy.deepcopy((net, opt))  # the same network, Adam state and .grad
ref = deep_maxent.deep_maxent_step(net_ref, opt_ref, f, w.P, w.rho0, mu, gamma=0.9, horizon=10)
theta_ref = deep_maxent.parameter_vector(net_ref)
net_acc, opt_acc = copy.deepcopy((net, opt))  # the step without zero_grad: gradients add up
net_acc(torch.as_tensor(f)).backward(gradient=torch.as_tensor(-ref.grad_r))
opt_acc.step()
theta_acc = deep_maxent.parameter_vector(net_acc)
with report.case(f"5x5 ObjectWorld, horizon 10: a second Adam step, after a first one whose "
                 f"gradients the parameters still hold (seed={seed})"):
    out = report.call(deep_maxent_irl_step, net, opt, f, w.P, w.rho0, mu, 0.9, horizon=10)
    _, _theta = grading.unpack(out, "deep_maxent_irl_step", ("grad_r", "theta"))
    report.require(grading.array_message(_theta, "theta", theta_ref.shape))
    if (np.allclose(_theta, theta_acc, rtol=1e-9, atol=1e-12)
            and not np.allclose(_theta, theta_ref, atol=1e-8)):
        raise grading.GradingFailure(
            "your theta is the Adam step taken on the new gradient plus the one the parameters "
            "still held from the first step (within 1e-9): backward() adds to .grad, so clear "
            "it first, optimizer.zero_grad(), then back-propagate -grad_r and step")
    _check(out, ref.grad_r, theta1, theta_ref)
report.score()
### END HIDDEN TESTS


# %% [markdown] explain_deep_vs_linear__intro
# ## Written answer 2 — when does a deep reward pay off? ★★ (about 10 min, 6 points)
#
# The lecture's ObjectWorld figure compares linear MaxEnt IRL with Deep MaxEnt IRL as the
# number of demonstrations `N` grows (over 10 seeds, with spread). In 4-6 sentences: explain
# from the figure why Deep MaxEnt does worse than linear MaxEnt at `N = 2` and better at large
# `N`, say what the spread across seeds tells you about how much to trust a single run, and
# state one claim the figure does **not** support.
#
# *Graded by hand* (a TA reads it in the formgrader): a few sentences, in your own words.
# Write your answer in the next cell, replacing `YOUR ANSWER HERE`.

# %% [markdown] explain_deep_vs_linear__written points=6
# ### BEGIN SOLUTION
# *Model answer.* The true ObjectWorld reward is non-linear in the features, so linear MaxEnt
# is biased: it stalls at the best linear fit however many demonstrations it sees. The network
# can represent the true reward but has many more parameters; with `N = 2` the expert visitation
# `mu_E` is a noisy estimate from two trajectories and the network fits that noise (high
# variance), while the linear model's strong bias regularises it. As `N` grows the noise shrinks
# and the network's lower bias wins: a bias-variance trade-off. The spread across seeds is
# large at small `N` (the ranking can flip between seeds), so a single run proves little. The
# figure does not show that deep rewards win in general (one world, one network size, one
# training budget) nor that the learned reward is the true one (EVD measures behaviour).
#
# **Rubric** (6 points)
#
# * 2 points: bias of the linear model (true reward non-linear) vs variance/overfitting of the
#   network at small `N`.
# * 2 points: the trade-off shifts with `N` (noise in `mu_E` shrinks), read from the figure.
# * 1 point: the spread across seeds and what it means for a single run.
# * 1 point: one claim the figure does not support (generality, reward identity, other sizes).
# ### END SOLUTION

# %% [markdown] gail_discriminator_step__intro
# ## Exercise 9 — the GAIL discriminator: `gail_discriminator_step` ★★ (about 20 min, 8 points)
#
# GAIL's discriminator `D(s, a) = sigmoid(w[s, a])` is the probability that the pair `(s, a)`
# came from the **expert** (label 1; the policy's pairs have label 0). On a tabular MDP it is
# a table of logits `w` `(S, A)`, trained by logistic regression on the two occupancy
# measures (M2-2.2). First normalise both to probability distributions over `(s, a)`,
#
# * `p_E = x_E / x_E.sum()`, `p_pi = x_pi / x_pi.sum()`
#
# (the inputs may be exact occupancies with mass `1 / (1 - gamma)`, or visit counts of any
# number of trajectories), then take one gradient-**descent** step, of size `lr`, on the
# logistic loss (M2-2.2)
#
# * `L(w) = -sum_{s,a} [p_E log D + p_pi log(1 - D)]`
#
# with respect to the logits `w` (its gradient is (M2-2.3)), and **return** the new logits
# `(S, A)`. Do not modify `logits`. (Check: the loss is smallest at
# `D* = p_E / (p_E + p_pi)` (M2-2.4), where its gradient vanishes.)
#
# <details><summary>Hint: the gradient with respect to the logits</summary>
#
# With `dD / dw = D (1 - D)` for `D = sigmoid(w)`, the gradient is
# `grad[s, a] = (p_E[s, a] + p_pi[s, a]) * D[s, a] - p_E[s, a]`, and the step returns `w - lr * grad`.
#
# </details>
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[normalise]` Normalise both occupancies first: their masses differ (exact occupancies,
#   counts of different numbers of trajectories).
# * `[expert-label-1]` The expert's pairs have label 1: `D` must grow where `p_E > p_pi`.
#
# </details>
#
# *Allowed:* numpy, `scipy.special.expit` (a stable sigmoid).
# Everything else in course_lib is switched off while graded.
# *Graded on:* seeded random occupancies of different masses, large logits, many steps
# (they must approach `D*`), and a **short GAIL run** on a gridworld with your
# discriminator step and the course's reward and policy step: afterwards the policy's
# occupancy must be close to the expert's.


# %% gail_discriminator_step__solution allow=[]
def gail_discriminator_step(logits, x_E, x_pi, lr):
    """One logistic-regression step (M2-2.2)-(M2-2.3) on the discriminator's logits ``(S, A)``."""
    ### BEGIN SOLUTION
    p_E = x_E / x_E.sum()  # normalised occupancies, each sums to 1
    p_pi = x_pi / x_pi.sum()
    D = expit(logits)  # Pr(expert | s, a)
    grad = (p_E + p_pi) * D - p_E  # (M2-2.3)
    return logits - lr * grad
    ### END SOLUTION


# %% gail_discriminator_step__visible points=2
# Visible tests: a 2x2 example by hand, and the direction of the step (D grows where the expert is).
report = grading.Report("gail_discriminator_step", points=2)
with report.case("[normalise] 2x2: logits 0, expert only in (0, 0), policy only in (1, 1), lr = 1"):
    x_E, x_pi = np.array([[2.0, 0.0], [0.0, 0.0]]), np.array([[0.0, 0.0], [0.0, 5.0]])
    w = report.call(gail_discriminator_step, np.zeros((2, 2)), x_E, x_pi, 1.0)
    report.require(grading.array_message(w, "new logits", (2, 2)))
    # D = 1/2 everywhere; grad = (p_E + p_pi) / 2 - p_E = [[-1/2, 0], [0, 1/2]]
    report.require(grading.compare(w, [[0.5, 0.0], [0.0, -0.5]], "new logits",
                                   hint="normalise x_E and x_pi to sum to 1 first"))
with report.case("[expert-label-1] random 4x2 occupancies: D moves towards p_E / (p_E + p_pi)"):
    rng = np.random.default_rng(0)
    x_E, x_pi = rng.random((4, 2)), 10 * rng.random((4, 2))
    w = report.call(gail_discriminator_step, np.zeros((4, 2)), x_E, x_pi, 2.0)
    report.require(grading.array_message(w, "new logits", (4, 2)))
    p, q = x_E / x_E.sum(), x_pi / x_pi.sum()
    if not np.array_equal(np.sign(w), np.sign(p - q)):
        raise grading.GradingFailure(
            "from D = 1/2 the logits should grow where the expert is more frequent (p_E > p_pi) "
            "and shrink where the policy is: the expert has label 1")
report.score()


# %% gail_discriminator_step__hidden points=6
# Hidden tests: random occupancies vs the reference, large logits, convergence to D*, a short GAIL run.
grading.require_attempted(gail_discriminator_step)  # fails until gail_discriminator_step is written
### BEGIN HIDDEN TESTS
report = grading.Report("gail_discriminator_step", points=6)


def _step_message(w, w_ref, logits, p, q, lr):
    """None, or what is wrong with the new logits ``w`` in the lecture's terms."""
    problem = grading.array_message(w, "new logits", w_ref.shape)
    if problem:
        return problem
    if grading.compare(w, w_ref, "new logits", atol=1e-8) is None:
        return None
    D = expit(logits)
    swapped = logits - lr * ((p + q) * D - q)
    if np.allclose(w, swapped, atol=1e-8):
        return ("your step trains D to recognise the policy: the expert's pairs have label 1, "
                "grad = (p_E + p_pi) D - p_E")
    if np.allclose(w, 2 * logits - w_ref, atol=1e-8):
        return "your step goes uphill: gradient descent on the loss is w - lr * grad"
    twice = logits - lr * D * (1 - D) * ((p + q) * D - p)  # the step times D (1 - D)
    if np.ptp(D) > 1e-3 and np.allclose(w, twice, atol=1e-8):
        return ("your step is the reference's times D (1 - D) in every entry (within 1e-8; "
                f"D (1 - D) ranges over [{np.min(D * (1 - D)):.3g}, {np.max(D * (1 - D)):.3g}] "
                "here): the sigmoid's derivative applied twice. grad = (p_E + p_pi) D - p_E is "
                "already the derivative of the loss with respect to the logits (M2-2.3)")
    return grading.compare(w, w_ref, "new logits", atol=1e-8,
                           hint="normalise x_E and x_pi to sum to 1 (their masses differ here)")


for seed in grading.seeds("gail_discriminator_step", 4):
    rng = np.random.default_rng(seed)
    S, A = rng.integers(3, 8), rng.integers(2, 5)
    x_E = rng.random((S, A)) * rng.choice([1.0, 10.0]) * (rng.random((S, A)) < 0.7)
    x_E[0, 0] += 0.1
    x_pi = rng.random((S, A)) * 3.0
    logits = rng.normal(size=(S, A)) * 2
    lr = float(rng.choice([0.5, 5.0, 40.0]))
    w_ref = gail.discriminator_step(logits, x_E, x_pi, lr)
    p, q = x_E / x_E.sum(), x_pi / x_pi.sum()
    with report.case(f"random occupancies {S}x{A}, masses {x_E.sum():.3g} and {x_pi.sum():.3g}, "
                     f"lr={lr:g} (seed={seed})"):
        w = report.call(gail_discriminator_step, logits, x_E, x_pi, lr, check_inputs=True)
        report.require(_step_message(w, w_ref, logits, p, q, lr))

with report.case("large logits (|w| up to 800): no overflow, no NaN"):
    logits = np.array([[800.0, -800.0], [40.0, -40.0]])
    x_E, x_pi = np.array([[1.0, 2.0], [3.0, 4.0]]), np.array([[4.0, 3.0], [2.0, 1.0]])
    w = report.call(gail_discriminator_step, logits, x_E, x_pi, 3.0)
    p, q = x_E / x_E.sum(), x_pi / x_pi.sum()
    report.require(_step_message(w, gail.discriminator_step(logits, x_E, x_pi, 3.0), logits, p,
                                 q, 3.0))

with report.case("150 steps from w = 0 approach the optimal discriminator D* (M2-2.4)"):
    rng = np.random.default_rng(grading.seeds("gail_discriminator_step_fit", 1)[0])
    x_E, x_pi = rng.random((5, 3)) + 0.5, 4 * (rng.random((5, 3)) + 0.5)
    w = np.zeros((5, 3))
    for _ in range(150):
        w = report.call(gail_discriminator_step, w, x_E, x_pi, 40.0)
        report.require(grading.array_message(w, "new logits", (5, 3)))
    report.require(grading.compare(expit(w), gail.optimal_discriminator(x_E, x_pi), "D", atol=1e-3,
                                   hint="at the optimum D* = p_E / (p_E + p_pi)"))

# A short GAIL run: your discriminator step, the course's reward and policy step.
rewards = np.zeros((5, 5))
rewards[4, 4], rewards[2, 2] = 1.0, -1.0
M = gridworld.make_gridworld(5, 5, rewards=rewards, slip=0.1, start=(0, 0)).mdp
x_E = mdp.occupancy_measure(M.P, mdp.value_iteration(M.P, M.R, 0.9)[1], M.rho0, 0.9)
with report.case("GAIL on a 5x5 gridworld, 20 iterations: the policy's occupancy matches the "
                 "expert's"):
    pi, w = mdp.uniform_policy(25, 4), np.zeros((25, 4))
    tv0 = gail.occupancy_divergence(x_E, mdp.occupancy_measure(M.P, pi, M.rho0, 0.9)).tv
    for _ in range(20):
        x = mdp.occupancy_measure(M.P, pi, M.rho0, 0.9)
        for _ in range(10):
            w = report.call(gail_discriminator_step, w, x_E, x, 100.0)
            report.require(grading.array_message(w, "new logits", (25, 4)))
        pi = gail.policy_step(M.P, gail.gail_reward(w), 0.9, pi, entropy=0.5, step_size=0.2)
    tv = gail.occupancy_divergence(x_E, mdp.occupancy_measure(M.P, pi, M.rho0, 0.9)).tv
    if tv > 0.08:
        raise grading.GradingFailure(
            f"after 20 GAIL iterations the total variation between the expert's and the policy's "
            f"normalised occupancies is {tv:.3f} (it was {tv0:.3f} for the uniform policy); with "
            "a correct discriminator it falls below 0.08")
report.score()
### END HIDDEN TESTS


# %% [markdown] gail_reward__intro
# ## Exercise 10 — the GAIL reward: `gail_reward` ★ (about 10 min, 5 points)
#
# The policy is trained on the reward proxy (M2-2.5)
#
# * `r(s, a) = -log(1 - D(s, a))` with `D = sigmoid(w)`,
#
# large where the discriminator believes `(s, a)` is the expert's. Implement it from the
# **logits** `w` `(S, A)` and return `r` `(S, A)`.
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[not-log-d]` The reward is `-log(1 - D)`, not `log D` (the non-saturating alternative)
#   and not `-log D`.
# * `[stable-softplus]` Computed naively, `1 - sigmoid(w)` rounds to 0 for `w > 37` and the
#   reward becomes `inf`. Which identity for `-log(1 - sigmoid(w))` avoids it?
#
# </details>
#
# <details><summary>Hint</summary>
#
# `-log(1 - sigmoid(w)) = log(1 + exp(w))`, the *softplus*; `np.logaddexp(0, w)` computes it
# exactly for any `w`.
# </details>
#
# *Allowed:* numpy. Everything else in course_lib is switched off while graded.
# *Graded on:* random and extreme logits (up to `|w| = 1000`), and a GAIL run with your
# reward and the course's discriminator and policy step. The hidden test also runs GAIL
# with **your** discriminator step and reward together; if that run fails, a note names
# the first stage (discriminator -> reward -> policy step) that differs from the reference
# (no points lost here for the other exercise).


# %% gail_reward__solution allow=[]
def gail_reward(logits):
    """GAIL's reward proxy ``-log(1 - sigmoid(w))`` (M2-2.5), stable, shape ``(S, A)``."""
    ### BEGIN SOLUTION
    return np.logaddexp(0.0, logits)  # log(1 + e^w) = -log(1 - D)
    ### END SOLUTION


# %% gail_reward__visible points=2
# Visible tests: r(0) = log 2, moderate logits against the formula, and w = 50 (finite).
report = grading.Report("gail_reward", points=2)
with report.case("[not-log-d] logits in [-5, 5]"):
    w = np.linspace(-5, 5, 12).reshape(6, 2)
    r = report.call(gail_reward, w)
    report.require(grading.array_message(r, "r", (6, 2)))
    report.require(grading.compare(r, -np.log(1 - 1 / (1 + np.exp(-w))), "r",
                                   hint="r = -log(1 - D), D = sigmoid(w)"))
with report.case("[stable-softplus] w = 0 and w = 50"):
    r = report.call(gail_reward, np.array([[0.0, 50.0]]))
    report.require(grading.array_message(r, "r", (1, 2)))
    report.require(grading.compare(r, [[np.log(2), 50.0]], "r",
                                   hint="-log(1 - sigmoid(50)) = log(1 + e^50) = 50 + 2e-22"))
report.score()


# %% gail_reward__hidden points=3
# Hidden tests: random and extreme logits, a GAIL run with your reward; stage-wise blame (free).
grading.require_attempted(gail_reward)  # fails until gail_reward is written
### BEGIN HIDDEN TESTS
report = grading.Report("gail_reward", points=3)


def _reward_message(r, w):
    problem = grading.array_message(r, "r", w.shape)
    if problem:
        return problem + " (use the stable softplus log(1 + e^w), e.g. np.logaddexp(0, w))"
    ref = gail.gail_reward(w)
    if grading.compare(r, ref, "r", atol=1e-6) is None:
        return None
    if np.allclose(r, -np.logaddexp(0.0, -w), atol=1e-6):
        return ("you returned log D, the non-saturating alternative; the GAIL reward of (M2-2.5) is "
                "-log(1 - D)")
    if np.allclose(r, np.logaddexp(0.0, -w), atol=1e-6):
        return ("you returned -log D, a cost that is low where the discriminator believes the "
                "pair is the expert's; the reward is -log(1 - D) with D = Pr(expert)")
    return grading.compare(r, ref, "r", atol=1e-6, hint="r = -log(1 - sigmoid(w)) = log(1 + e^w)")


for seed in grading.seeds("gail_reward", 3):
    w = np.random.default_rng(seed).normal(size=(7, 4)) * 6
    with report.case(f"random logits 7x4 (seed={seed})"):
        report.require(_reward_message(report.call(gail_reward, w, check_inputs=True), w))
with report.case("extreme logits: +-1000, +-40, +-1e-12"):
    w = np.array([[1000.0, -1000.0], [40.0, -40.0], [1e-12, -1e-12]])
    report.require(_reward_message(report.call(gail_reward, w), w))

rewards = np.zeros((5, 5))
rewards[4, 4], rewards[2, 2] = 1.0, -1.0
M = gridworld.make_gridworld(5, 5, rewards=rewards, slip=0.1, start=(0, 0)).mdp
x_E = mdp.occupancy_measure(M.P, mdp.value_iteration(M.P, M.R, 0.9)[1], M.rho0, 0.9)


def _run_gail(disc_step, reward, n_iter=20):
    """GAIL with the given stages and the course's policy step; returns the final TV gap."""
    pi, w = mdp.uniform_policy(25, 4), np.zeros((25, 4))
    for _ in range(n_iter):
        x = mdp.occupancy_measure(M.P, pi, M.rho0, 0.9)
        for _ in range(10):
            w = disc_step(w, x_E, x, 100.0)
        pi = gail.policy_step(M.P, reward(w), 0.9, pi, entropy=0.5, step_size=0.2)
    return gail.occupancy_divergence(x_E, mdp.occupancy_measure(M.P, pi, M.rho0, 0.9)).tv


def _student_reward(w):
    r = report.call(gail_reward, w)
    report.require(grading.array_message(r, "r", w.shape))
    return r


with report.case("GAIL on a 5x5 gridworld with your reward, 20 iterations: occupancy matched"):
    tv = _run_gail(gail.discriminator_step, _student_reward)
    if tv > 0.08:
        raise grading.GradingFailure(
            f"with your reward, 20 GAIL iterations leave a total variation of {tv:.3f} between "
            "the expert's and the policy's normalised occupancies (the reference reaches < 0.08)")

# Stage-wise blame (no points): your discriminator step and your reward together.
def _student_step(w, x_E, x, lr):
    out = report.call(gail_discriminator_step, w, x_E, x, lr)
    report.require(grading.array_message(out, "new logits", w.shape))
    return out


tv_ref = _run_gail(gail.discriminator_step, gail.gail_reward, n_iter=10)
_delegated = report.delegated  # the blame run is a note only: it may not zero the exercise
try:
    tv_own = _run_gail(_student_step, _student_reward, n_iter=10)
    outcome = f"a total variation of {tv_own:.3f} instead of {tv_ref:.3f}"
    own_ok = abs(tv_own - tv_ref) < 1e-6
except grading.GradingFailure as failure:
    own_ok, outcome = False, f"an error ({str(failure)[:120]})"
if not own_ok:
    rng = np.random.default_rng(0)
    w0, xa, xb = rng.normal(size=(25, 4)), rng.random((25, 4)), rng.random((25, 4))
    try:
        same_step = grading.compare(report.call(gail_discriminator_step, w0, xa, xb, 5.0),
                                    gail.discriminator_step(w0, xa, xb, 5.0), "w") is None
    except grading.GradingFailure:
        same_step = False
    report.delegated = _delegated
    stage = "the discriminator step (exercise 9)" if not same_step else "the reward (this exercise)"
    report.notes.append(
        f"10 GAIL iterations with your own discriminator step and reward end with {outcome}; "
        f"the first stage that differs from the reference is {stage} (the policy step is the "
        "course's). Each stage is graded in its own exercise: no points lost here for the other.")
report.score()
### END HIDDEN TESTS


# %% [markdown] q_gail__intro
# ## Question 2 — GAIL as occupancy matching ★ (about 5 min, 2 points)
#
# Let `D(s, a)` be the probability that `(s, a)` is the expert's, trained to optimality for a
# fixed policy: `D* = p_E / (p_E + p_pi)` (M2-2.4), with `p_E`, `p_pi` the normalised occupancy
# measures. The policy is then improved on the reward `-log(1 - D*)` (M2-2.5). Which statement is true?
#
# * **a)** With the optimal discriminator, the policy step minimises the reverse divergence
#   `KL(p_pi || p_E)`, so the policy is mode-seeking and never visits a state-action the
#   expert never visits.
# * **b)** After training, `-log(1 - D)` is the expert's true reward up to a constant, so GAIL
#   solves the IRL problem as a by-product.
# * **c)** The reward is large where `p_E` exceeds `p_pi`, so the policy moves towards the expert's
#   state-actions; with `D*` it minimises the Jensen-Shannon divergence between the
#   occupancies, and `D* = 1/2` once they agree.
# * **d)** `-log(1 - D)` and `log D` are the same function of `D`, so the choice between them is
#   cosmetic.
#
# Set `answer_gail` to the letter of your choice, e.g. `answer_gail = "a"`.


# %% q_gail__answer
# Replace the next line by answer_gail = "<letter>", one of "a", "b", "c", "d".
### BEGIN SOLUTION
answer_gail = "c"
### END SOLUTION


# %% q_gail__hidden points=2
# Hidden test: the answer to question 2; every wrong option explains why it is wrong.
grading.require_attempted(answer_gail)  # fails until answer_gail is written
### BEGIN HIDDEN TESTS
_why_not = {
    "a": (
        "a) is wrong: with the optimal discriminator the discriminator's loss is log 4 - 2 "
        "JS(p_E || p_pi), so the policy minimises the Jensen-Shannon divergence (M2-2.1), "
        "which is symmetric and bounded; it is not KL(p_pi || p_E), and nothing forbids "
        "visiting pairs the expert never visits (the entropy bonus even encourages some "
        "spread)."
    ),
    "b": (
        "b) is wrong: GAIL recovers a policy, not a reward. At the end of training the "
        "occupancies agree, D* = 1/2 everywhere and -log(1 - D*) = log 2 is a constant, which "
        "says nothing about the expert's reward; the discriminator only measures where the "
        "two occupancies differ."
    ),
    "d": (
        "d) is wrong: both increase with D, but they are different functions: -log(1 - D) >= "
        "0 grows without bound as D -> 1, while log D <= 0 saturates there and diverges as D "
        "-> 0. They push the policy towards the same occupancy but with different gradients, "
        "and a positive or negative per-step reward also matters when episodes can end."
    ),
}
grading.multiple_choice(
    "q_gail", "answer_gail", answer_gail, _why_not, points=2, title="Question 2 (GAIL)"
)
### END HIDDEN TESTS


# %% [markdown] trex_loss__intro
# ## Advanced (optional in the session): learning from *ranked* demonstrations
#
# This last exercise goes with section 1 of the self-study notebook M3x
# (`lectures/m3x_beyond_preferences.ipynb`). It is graded like the others; if the session
# runs out, finish it afterwards.
#
# ## Exercise 11 — the T-REX ranking loss: `trex_loss` ★★ (about 15 min, 6 points)
#
# T-REX (Brown et al. 2019) fits a reward to demonstrations that are only **ranked**,
# worst to best. With a linear state reward `r(s) = theta . phi_s[s]` the predicted return
# of trajectory `n` is its feature count weighted by `theta` (M3x-1.1), undiscounted:
#
# `J_n = theta . f_n`, `f_n = sum_t phi_s[states[n, t]]`,
#
# and for every ranked pair `(i, j)` with `ranks[i] < ranks[j]` (`j` is the better one) the
# loss is the Bradley-Terry negative log-likelihood of the observed order (M3x-1.2):
#
# `L(theta) = (1 / |pairs|) sum_{(i, j): ranks[i] < ranks[j]} -log [exp J_j / (exp J_i + exp J_j)]`
# `= mean softplus(J_i - J_j)`.
#
# Arguments: `theta` `(K,)`, state features `phi_s` `(S, K)`, trajectories `states` `(N, T)`
# (int), `ranks` `(N,)` (any numbers; larger is better, equal ranks are ties). Return `L` as
# a float. You may call your `bt_nll` of exercise 2: it is the same likelihood.
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[order]` The *better* trajectory must win: each pair costs `softplus(J_worse - J_better)`,
#   small when the better one has the larger predicted return.
# * `[counts]` A feature count is the **sum** of the features over the steps, not their mean
#   (the return of (M3x-1.1) is a sum of rewards).
# * `[stable]` Predicted returns can differ by `1e3`: the fraction of two exponentials
#   overflows (`inf / inf`); use a softplus that cannot, `np.logaddexp(0, x)`.
# * `[mean]` The loss is the **mean** over the ranked pairs, not their sum.
# * `[ties]` Two trajectories of equal rank say nothing about the order: they are not a pair.
#
# </details>
#
# <details><summary>Hint: all ranked pairs at once</summary>
#
# `worse, better = np.nonzero(ranks[:, None] < ranks[None, :])` lists every pair with
# `ranks[worse] < ranks[better]` (ties and the diagonal drop out); `phi_s[states]` has shape
# `(N, T, K)`.
#
# </details>
#
# *Allowed:* numpy, scipy, your `bt_nll`. Everything else in course_lib is switched off while graded.
# *Graded on:* random instances with ties against the reference, margins of `1e3`, a single
# pair and one-step trajectories, invariance to how the ranks are written and to a constant
# added to every state's reward, and fitting `theta` with your loss on ranked noisy
# demonstrations: the fitted reward's optimal policy beats the best demonstration.


# %% trex_loss__solution allow=[]
def trex_loss(theta, phi_s, states, ranks):
    """T-REX loss (M3x-1.2) of the reward ``phi_s @ theta`` on ranked trajectories, a float."""
    ### BEGIN SOLUTION
    F = np.asarray(phi_s, dtype=np.float64)[states].sum(axis=1)  # (N, T, K) -> (N, K) counts
    J = F @ np.asarray(theta, dtype=np.float64)  # (N,) predicted returns (M3x-1.1)
    ranks = np.asarray(ranks, dtype=np.float64)
    worse, better = np.nonzero(ranks[:, None] < ranks[None, :])  # ties are no pair
    return float(np.mean(np.logaddexp(0.0, J[worse] - J[better])))  # softplus, stable
    ### END SOLUTION


# %% trex_loss__visible points=1
# Visible tests: a float, log 2 at theta = 0, the order, sums not means, 1e3 margins, ties.
from course_lib import trex  # the reference of this exercise

report = grading.Report("trex_loss", points=1)


def _trex_ref(theta, phi_s, states, ranks):
    """The course's T-REX loss (M3x-1.2) on all ranked pairs of the trajectories."""
    F = trex.trajectory_features(phi_s, states)  # (N, K)
    worse, better = trex.ranked_pairs(ranks)
    return trex.trex_loss(theta, F[worse], F[better])


def _bt_nll_ref(returns_1, returns_2, y, beta=1.0):
    """Exercise 2 (M2-3.2), the course's version: your bt_nll is replaced by this."""
    z = beta * (np.asarray(returns_1, dtype=float) - np.asarray(returns_2, dtype=float))
    y = np.asarray(y, dtype=float)
    return float(np.mean(y * np.logaddexp(0.0, -z) + (1.0 - y) * np.logaddexp(0.0, z)))


_sub_trex = {"bt_nll": _bt_nll_ref}


def _pairs_message(loss, theta, phi_s, states, ranks):
    """A message if ``loss`` is the mean over pairs with ranks[i] <= ranks[j] (ties, self-pairs)."""
    if np.ndim(loss) != 0 or not np.isfinite(loss):
        return None
    J = trex.trajectory_features(phi_s, states) @ np.asarray(theta, dtype=float)
    ranks = np.asarray(ranks, dtype=float)
    ranked = ranks[:, None] < ranks[None, :]
    tied = (ranks[:, None] == ranks[None, :]) & ~np.eye(len(ranks), dtype=bool)
    pair_loss = np.logaddexp(0.0, J[:, None] - J[None, :])  # [i, j]: i worse, j better
    ties = " and the tied pairs in both orders" if tied.any() else ""
    kinds = [
        (ranked | tied | np.eye(len(ranks), dtype=bool),
         f"every trajectory against itself (softplus(0) = log 2 each){ties}"),
        (ranked | tied, "the tied pairs, in both orders"),
    ]
    ref, n_ranked = float(pair_loss[ranked].mean()), int(ranked.sum())
    for mask, what in kinds:
        alt = float(pair_loss[mask].mean())
        if abs(alt - ref) > 1e-8 and abs(float(loss) - alt) <= 1e-9 * (1 + abs(alt)):
            return (
                f"your L = {float(loss):.6g} is the mean over the {int(mask.sum())} pairs with "
                f"ranks[i] <= ranks[j]: it counts {what}; only the {n_ranked} "
                f"pair{'s' if n_ranked != 1 else ''} with ranks[i] < ranks[j] "
                f"{'are' if n_ranked != 1 else 'is a'} ranked pair{'s' if n_ranked != 1 else ''} "
                f"(L = {ref:.6g})"
            )
    return None


_phi2 = np.eye(2)  # two states, one-hot features: r(s) = theta[s]
_run0, _run1 = [0, 0, 0], [1, 1, 1]  # three steps in state 0, three in state 1
with report.case("theta = 0: the loss is log 2 whatever the ranking"):
    loss = report.call(trex_loss, np.zeros(2), _phi2, np.array([_run0, _run1, _run0]),
                       np.array([0.0, 2.0, 1.0]), substitute=_sub_trex)
    report.require(grading.compare(loss, np.log(2), "L"))
with report.case("[order] the better trajectory earns more: L = softplus(J_worse - J_better)"):
    _args = (np.array([0.0, 0.5]), _phi2, np.array([_run0, _run1]), np.array([0.0, 1.0]))
    loss = report.call(trex_loss, *_args, substitute=_sub_trex)
    report.require(_pairs_message(loss, *_args))
    report.require(grading.compare(loss, _trex_ref(*_args), "L", atol=1e-10, hint=(
        "trajectory 1 is ranked better and has the larger return 1.5, so its pair costs "
        "softplus(0 - 1.5) = 0.20, not softplus(1.5)")))
with report.case("[counts] feature counts sum over the steps: f = (0, 3) for three steps in s1"):
    _args = (np.array([0.2, -0.4]), _phi2, np.array([[0, 1, 1], [0, 0, 0]]),
             np.array([0.0, 1.0]))
    loss = report.call(trex_loss, *_args, substitute=_sub_trex)
    report.require(_pairs_message(loss, *_args))
    report.require(grading.compare(loss, _trex_ref(*_args), "L", atol=1e-10, hint=(
        "J = theta . sum_t phi(s_t): returns are sums of rewards, not averages")))
with report.case("[stable] predicted returns 1e3 apart: a finite loss, (1e3 + log 2) / 3"):
    _args = (np.array([0.0, 1e3 / 3]), _phi2, np.array([_run1, _run0, _run1]),
             np.array([0.0, 1.0, 2.0]))
    loss = report.call(trex_loss, *_args, substitute=_sub_trex)
    report.require(grading.compare(loss, (1e3 + np.log(2)) / 3, "L", atol=1e-9, hint=(
        "exp(1e3) overflows: softplus(x) = np.logaddexp(0, x) never does")))
with report.case("[mean] three ranked trajectories, three pairs: the mean over the pairs"):
    _args = (np.array([0.3, -0.2]), _phi2, np.array([_run0, [0, 1, 1], _run1]),
             np.array([1.0, 2.0, 3.0]))
    loss = report.call(trex_loss, *_args, substitute=_sub_trex)
    report.require(_pairs_message(loss, *_args))
    report.require(grading.compare(loss, _trex_ref(*_args), "L", atol=1e-10, hint=(
        "L is the mean over the 3 ranked pairs, not their sum")))
with report.case("[ties] ranks (0, 1, 1): two pairs, the tied trajectories are not compared"):
    _args = (np.array([0.3, -0.2]), _phi2, np.array([_run0, [0, 1, 1], _run1]),
             np.array([0.0, 1.0, 1.0]))
    loss = report.call(trex_loss, *_args, substitute=_sub_trex)
    report.require(_pairs_message(loss, *_args))
    report.require(grading.compare(loss, _trex_ref(*_args), "L", atol=1e-10, hint=(
        "only pairs with ranks[i] < ranks[j] count; equal ranks are no evidence either way")))
report.score()


# %% trex_loss__hidden points=5
# Hidden tests: seeded instances with ties, 1e3 margins, edge cases, invariances, a T-REX fit.
grading.require_attempted(trex_loss)  # fails until trex_loss is written
### BEGIN HIDDEN TESTS
import scipy.optimize

report = grading.Report("trex_loss", points=5)
# trex, _trex_ref and _sub_trex: from the visible test cell above (it runs first, here and
# when graded)


def _trex_instance(seed):
    rng = np.random.default_rng(seed)
    S, K, N, T = (int(rng.integers(6, 13)), int(rng.integers(3, 6)), int(rng.integers(4, 9)),
                  int(rng.integers(3, 13)))
    phi_s = rng.normal(size=(S, K))
    states = rng.integers(S, size=(N, T))
    ranks = rng.integers(0, N - 1, size=N).astype(float)  # fewer levels than trajectories: ties
    ranks[:2] = [0.0, N - 1.0]  # at least one ranked pair
    return rng.normal(size=K), phi_s, states, ranks


def _trex_case(label, args, hint="L = mean over ranked pairs of softplus(J_worse - J_better)"):
    with report.case(label):
        loss = report.call(trex_loss, *args, substitute=_sub_trex)
        report.require(_pairs_message(loss, *args))
        report.require(grading.compare(loss, _trex_ref(*args), "L", atol=1e-10, rtol=1e-9,
                                       hint=hint))


for _seed in grading.seeds("trex_loss", 3):
    _args = _trex_instance(_seed)
    _trex_case(f"random instance with ties (seed={_seed}, N={len(_args[3])}, "
               f"T={_args[2].shape[1]}, K={len(_args[0])}): the reference value", _args)
_theta, _phi, _states, _ranks = _trex_instance(grading.seeds("trex_loss", 4)[-1])
_trex_case("stability: theta scaled by 300 (margins of hundreds to thousands): finite, exact",
           (300 * _theta, _phi, _states, _ranks),
           hint="exp of a return of 1e3 overflows: use np.logaddexp(0, J_worse - J_better)")
_trex_case("edge: one ranked pair of one-step trajectories (N = 2, T = 1)",
           (_theta, _phi, _states[:2, :1], np.array([3.0, -1.0])))
_trex_case("edge: all trajectories tied except the last (N - 1 pairs)",
           (_theta, _phi, _states, np.append(np.zeros(len(_ranks) - 1), 1.0)),
           hint="tied trajectories are never paired with each other")
with report.case("invariance: ranks 0..N-1 or any increasing transform of them give one loss"):
    _order = np.argsort(np.argsort(_ranks + 1e-3 * np.arange(len(_ranks))))  # distinct ranks
    one = report.call(trex_loss, _theta, _phi, _states, _order.astype(float),
                      substitute=_sub_trex)
    two = report.call(trex_loss, _theta, _phi, _states, np.exp(_order) - 40.0,
                      substitute=_sub_trex)
    report.require(grading.compare(two, one, "L for transformed ranks", atol=1e-10, hint=(
        "only the order of the ranks matters")))
    report.require(grading.compare(one, _trex_ref(_theta, _phi, _states, _order), "L",
                                   atol=1e-10))
with report.case("invariance: one-hot features, theta + 1 (every reward + 1) changes nothing"):
    _S = _phi.shape[0]
    _onehot = np.eye(_S)
    _th = np.random.default_rng(_S).normal(size=_S)
    one = report.call(trex_loss, _th, _onehot, _states, _ranks, substitute=_sub_trex)
    two = report.call(trex_loss, _th + 1.0, _onehot, _states, _ranks, substitute=_sub_trex)
    report.require(grading.compare(two, one, "L with every reward + 1", atol=1e-10, hint=(
        "all trajectories have T steps, so a constant reward adds the same to every return")))
    report.require(grading.compare(one, _trex_ref(_th, _onehot, _states, _ranks), "L",
                                   atol=1e-10))
_seed = grading.seeds("trex_loss_fit", 1)[0]
_world = trex.make_trex_world(_seed)
_pi_star = trex.greedy_policy_for(_world.P, _world.r_true)
_S_demo, _, _ = trex.noise_rollouts(_world.P, _pi_star, _world.rho0, [1.0, 0.9, 0.8, 0.7, 0.6],
                                    4, _world.horizon, np.random.default_rng(_seed))
_R_demo = _world.r_true[_S_demo].sum(axis=1)  # ranked by their true return


def _objective(th):
    """Your loss plus (l2 / 2) |theta|^2 with l2 = 1e-2, as in the lecture's fit."""
    value = report.call(trex_loss, th, _world.phi_s, _S_demo, _R_demo, substitute=_sub_trex)
    return float(value) + 0.5e-2 * th @ th


with report.case(f"T-REX fit on 20 ranked noisy demonstrations (seed={_seed}): the optimal "
                 "policy of the fitted reward beats the best demonstration"):
    _fit = scipy.optimize.minimize(_objective, np.zeros(_world.phi_s.shape[1]),
                                   method="L-BFGS-B").x
    _pi = trex.greedy_policy_for(_world.P, _world.phi_s @ _fit)
    _got = trex.expected_return(_world.P, _world.r_true, _pi, _world.rho0, _world.horizon)
    if not _got > _R_demo.max() + 1.0:
        raise grading.GradingFailure(
            f"minimising your loss (plus 0.005 |theta|^2) gives theta = {np.round(_fit, 2)}, "
            f"whose optimal policy earns a true return of {_got:.2f}; the best of the 20 "
            f"demonstrations earns {_R_demo.max():.2f} and the reference fit "
            "extrapolates past it")
report.score()
### END HIDDEN TESTS
