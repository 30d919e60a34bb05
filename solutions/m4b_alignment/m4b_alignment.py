# ---
# jupyter:
#   kernelspec: {display_name: Python 3, language: python, name: python3}
#   jupytext: {formats: "py:percent"}
#   course_kit:
#     # Each exercise declared once, in the order of the intro table (docs/conventions.md,
#     # "Declaring an exercise"): `course-kit build` writes the exercise headers, the intro
#     # table, the points of the graded cells and the instructor notes' points from it.
#     exercises: |
#       exercise                   | title                                     | lecture                         | stars | minutes | points | part
#       cirl_belief_update         | the robot's belief in CIRL                | (M4b-1.2), (M4b-1.3), (M4b-1.4) | ★★    | 20      | 4 + 10 |
#       pedagogic_demonstration    | teaching by demonstration                 | (M4b-1.3), (M4b-1.5), (M4b-1.6) | ★★    | 15      | 3 + 7  |
#       q_cirl                     | why instructive demonstrations teach more | (M4b-1.6)                       | ★     | 5       | 2      |
#       debate_error_rate          | debate with a noisy judge                 | (M4b-3.5), (M4b-3.6)            | ★★    | 20      | 2 + 8  |
#       ida_iterate                | iterated distillation and amplification   | (M4b-3.2), (M4b-3.3), (M4b-3.4) | ★★    | 20      | 2 + 8  |
#       brier_score                | the Brier score                           | (M4b-4.2)                       | ★     | 5       | 1 + 4  |
#       expected_calibration_error | expected calibration error                | (M4b-4.3)                       | ★★    | 25      | 2 + 10 |
#       reliability_curve          | the reliability curve                     | (M4b-4.4)                       | ★★    | 20      | 2 + 8  |
#       preference_auc             | AUC on held-out preference pairs          | (M4b-4.5)                       | ★★    | 20      | 2 + 8  |
#       q_calibration              | calibration vs ranking                    | —                               | ★     | 5       | 2      |
#       explain_pedagogy_risk      | when teaching misleads                    | (M4b-1.2), (M4b-1.6)            | ★★    | 10      | 8      |
#       explain_reliability        | reading a reliability diagram             | (M4b-4.4)                       | ★     | 10      | 7      |
# ---

# %% [markdown] assignment__intro
# # Assignment M4b — cooperative IRL, scalable oversight and evaluation
#
# *Reward and Constraint Learning: Foundations for Human-AI Alignment*, session 4 (alignment).
#
# How can a machine learn what a person wants when the person knows the robot
# is watching, and how can we oversee a system that is better than us at the
# task? You will implement the robot's belief update in Cooperative IRL and
# choose instructive (pedagogic) demonstrations, simulate debate with a noisy
# judge and iterated distillation and amplification against their error
# bounds, and write the evaluation metrics used throughout the course:
# Brier score, expected calibration error, reliability curves and AUC on
# preference pairs.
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
# * Equation numbers such as (M4b-1.2) refer to the M4 alignment lecture notebook (`lectures/m4b_alignment.ipynb`).
#
# | # | function | lecture | difficulty | time | points |
# |---|---|---|---|---|---|
# | 1 | `cirl_belief_update` | (M4b-1.2), (M4b-1.3), (M4b-1.4) | ★★ | 20 min | 14 |
# | 2 | `pedagogic_demonstration` | (M4b-1.3), (M4b-1.5), (M4b-1.6) | ★★ | 15 min | 10 |
# | Q1 | why instructive demonstrations teach more | (M4b-1.6) | ★ | 5 min | 2 |
# | 3 | `debate_error_rate` | (M4b-3.5), (M4b-3.6) | ★★ | 20 min | 10 |
# | 4 | `ida_iterate` | (M4b-3.2), (M4b-3.3), (M4b-3.4) | ★★ | 20 min | 10 |
# | 5 | `brier_score` | (M4b-4.2) | ★ | 5 min | 5 |
# | 6 | `expected_calibration_error` | (M4b-4.3) | ★★ | 25 min | 12 |
# | 7 | `reliability_curve` | (M4b-4.4) | ★★ | 20 min | 10 |
# | 8 | `preference_auc` | (M4b-4.5) | ★★ | 20 min | 10 |
# | Q2 | calibration vs ranking | — | ★ | 5 min | 2 |
# | W1 | when teaching misleads (written) | (M4b-1.2), (M4b-1.6) | ★★ | 10 min | 8 |
# | W2 | reading a reliability diagram (written) | (M4b-4.4) | ★ | 10 min | 7 |
#
# The whole notebook runs in well under a minute; if one of your functions
# takes longer than a few seconds on these small problems, something loops
# too often.

# %% assignment__setup
# Setup: libraries and the course library (run this cell first).
import numpy as np
from scipy import stats
from scipy.special import logsumexp

from course_lib import calibration, cirl, grading, oversight

# %% [markdown] cirl_belief_update__intro
# ## Exercise 1 — the robot's belief in CIRL: `cirl_belief_update` ★★ (about 20 min, 14 points)
#
# In the learning phase of a CIRL game the robot does not know the reward parameter
# `theta`; it keeps a belief over a finite set of candidates `Theta[0], ..., Theta[M-1]`
# and updates it every time it sees the human act. The human is Boltzmann-rational (M4b-1.2):
#
# * `P(a | s, theta_m) = exp(beta Q_m(s, a)) / sum_a' exp(beta Q_m(s, a'))`,
#
# where `Q[m]` is the human's optimal `Q*` for candidate `m`. Bayes' rule (M4b-1.3) over a
# whole demonstration `(s_0, a_0), ..., (s_{T-1}, a_{T-1})` (M4b-1.4) gives
#
# * `b(theta_m) ∝ prior[m] * prod_t P(a_t | s_t, theta_m)`, normalised over the `M` candidates.
#
# Arguments: `prior` `(M,)` (non-negative, sums to one), `Q` `(M, S, A)`, `beta >= 0`,
# `states` and `actions` int arrays of shape `(T,)` with `T >= 1` (`actions[t]` is taken in
# `states[t]`). Return the posterior `(M,)`.
#
# A prior of zero stays zero (`np.log(0) = -inf` is fine inside a log-sum-exp).
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[log-space]` With `beta * Q` in the thousands, `np.exp(beta * Q)` overflows: work **in log
#   space**, summing log-probabilities and normalising with a log-sum-exp
#   (`scipy.special.logsumexp`) over the actions (M4b-1.2) and over the candidates (M4b-1.3).
# * `[prior]` The posterior multiplies the likelihood by the prior.
# * `[normalise]` Normalise over the `M` candidates: the posterior sums to one.
# * `[same-policy]` Normalise `exp(beta Q)` over the **actions** of a state (M4b-1.2): two
#   candidates whose `Q` differ by a constant have the same policy and are indistinguishable.
# * `[whole-demo]` The likelihood of a demonstration is the product over **all** its steps
#   (M4b-1.4): sum the log-probabilities, neither averaging them nor keeping one step.
#
# </details>
#
# *Allowed:* numpy, `scipy.special.logsumexp`. Everything else in course_lib is switched off while graded.
# *Graded on:* random instances against the reference, posteriors summing to one, a
# likelihood that is the same for every candidate (the prior must come back unchanged),
# step-by-step updates against one batch update, `beta = 0`, zero prior mass, and
# `beta * Q` of order 10^4.


# %% cirl_belief_update__solution allow=[]
def cirl_belief_update(prior, Q, beta, states, actions):
    """Posterior ``(M,)`` over the candidates after the observed actions (M4b-1.2)-(M4b-1.4)."""
    ### BEGIN SOLUTION
    z = beta * Q  # (M, S, A)
    log_pi = z - logsumexp(z, axis=2, keepdims=True)  # (M4b-1.2), normalised over the actions
    log_lik = log_pi[:, states, actions].sum(axis=1)  # (M,): sum over the demonstration
    with np.errstate(divide="ignore"):
        log_post = np.log(prior) + log_lik  # log prior is -inf where the prior is 0
    return np.exp(log_post - logsumexp(log_post))  # (M4b-1.3), normalised over the candidates
    ### END SOLUTION


# %% cirl_belief_update__visible points=4
# Visible tests: two-candidate closed forms (a repeated action, a mixed demonstration, Q shifted by a
# constant), a posterior that sums to one, an uninformative action.
report = grading.Report("cirl_belief_update", points=4)
_Q2 = np.array([[[1.0, 0.0]], [[0.0, 1.0]]])  # (M=2, S=1, A=2): opposite preferences
with report.case("[prior] one state, beta = log 3, prior (1/4, 3/4), action 0 seen twice"):
    b = report.call(cirl_belief_update, np.array([0.25, 0.75]), _Q2, np.log(3.0),
                    np.array([0, 0]), np.array([0, 0]))
    report.require(grading.array_message(b, "posterior", (2,)))
    report.require(grading.compare(
        b, [0.75, 0.25], "posterior",
        hint="P(a=0 | theta_0) = 3/4 and P(a=0 | theta_1) = 1/4, so the posterior is "
             "proportional to (1/4 * 3/4 * 3/4, 3/4 * 1/4 * 1/4)"))
_rng = np.random.default_rng(0)
_Qr, _prior = _rng.normal(size=(4, 5, 3)), _rng.dirichlet(np.ones(4))
with report.case("[normalise] random 4 candidates, 5 states, 3 actions: a distribution over theta"):
    b = report.call(cirl_belief_update, _prior, _Qr, 2.0, np.array([0, 3, 1]),
                    np.array([2, 2, 0]))
    report.require(grading.array_message(b, "posterior", (4,)))
    report.require(grading.distribution_message(b, "posterior over theta"))
with report.case("every candidate has the same Q: the posterior equals the prior"):
    b = report.call(cirl_belief_update, _prior, np.repeat(_Qr[:1], 4, axis=0), 2.0,
                    np.array([0, 3, 1]), np.array([2, 2, 0]))
    report.require(grading.compare(
        b, _prior, "posterior",
        hint="when all candidates predict the same action probabilities the action carries "
             "no information about theta"))
with report.case("[whole-demo] one state, beta = log 3, prior (1/4, 3/4), actions 0, 0, 1"):
    b = report.call(cirl_belief_update, np.array([0.25, 0.75]), _Q2, np.log(3.0),
                    np.array([0, 0, 0]), np.array([0, 0, 1]))
    report.require(grading.array_message(b, "posterior", (2,)))
    report.require(grading.compare(
        b, [0.5, 0.5], "posterior",
        hint="the likelihood is the product over all three steps: (3/4)^2 (1/4) under theta_0 "
             "and (1/4)^2 (3/4) under theta_1, so the posterior is proportional to "
             "(1/4 * 9/64, 3/4 * 3/64) = (9/256, 9/256)"))
with report.case("[same-policy] one state, Q_1 = Q_0 + 1 (the same Boltzmann policy), prior "
                 "(1/4, 3/4), actions 0, 1: the posterior equals the prior"):
    b = report.call(cirl_belief_update, np.array([0.25, 0.75]),
                    np.array([[[1.0, 0.0]], [[2.0, 1.0]]]), np.log(3.0), np.array([0, 0]),
                    np.array([0, 1]))
    report.require(grading.array_message(b, "posterior", (2,)))
    report.require(grading.compare(
        b, [0.25, 0.75], "posterior",
        hint="exp(beta Q) normalised over the actions is (3/4, 1/4) for both candidates, so "
             "the actions carry no information about theta"))
with report.case("[log-space] one state, Q of order 1000, beta = 10: no overflow"):
    b = report.call(cirl_belief_update, np.array([0.5, 0.5]), 1000 * _Q2, 10.0, np.array([0]),
                    np.array([1]))
    report.require(grading.array_message(b, "posterior", (2,)))
    report.require(grading.compare(b, [0.0, 1.0], "posterior", atol=1e-12, hint=(
        "exp(beta Q) = exp(10^4) overflows: sum log-probabilities and normalise with "
        "scipy.special.logsumexp")))
report.score()


# %% cirl_belief_update__hidden points=10
# Hidden tests: reference posteriors, sequential = batch, beta = 0, zero prior mass, large beta * Q.
grading.require_attempted(cirl_belief_update)  # fails until cirl_belief_update is written
### BEGIN HIDDEN TESTS
report = grading.Report("cirl_belief_update", points=10)


def _belief_instance(seed, M=5, S=6, A=3, T=7, scale=2.0):
    """A seeded random (prior, Q, states, actions)."""
    rng = np.random.default_rng(seed)
    return (rng.dirichlet(np.ones(M)), scale * rng.normal(size=(M, S, A)),
            rng.integers(S, size=T), rng.integers(A, size=T))


def _posterior(*args):
    """Your posterior, after checking its shape and that it is a distribution over theta."""
    b = report.call(cirl_belief_update, *args)
    report.require(grading.array_message(b, "posterior", (len(args[0]),)))
    report.require(grading.distribution_message(b, "posterior over theta"))
    return b


_seeds = grading.seeds("cirl_belief_update", 8)
for seed, beta in zip(_seeds[:5], (0.5, 1.0, 2.0, 4.0, 0.1), strict=True):
    prior, Q, s, a = _belief_instance(seed)
    ref = cirl.belief_update(prior, Q, beta, s, a)
    with report.case(f"random instance (seed={seed}, beta={beta}): against the reference"):
        b = _posterior(prior, Q, beta, s, a)
        report.require(grading.compare(
            b, ref, "posterior", atol=1e-8,
            hint="b(theta_m) ∝ prior[m] prod_t exp(beta Q_m(s_t, a_t)) / sum_a' exp(beta "
                 "Q_m(s_t, a'))"))
prior, Q, s, a = _belief_instance(_seeds[5], T=6)
with report.case(f"sequential updates equal one batch update (seed={_seeds[5]}, beta=1.5)"):
    batch = _posterior(prior, Q, 1.5, s, a)
    b = prior
    for t in range(len(s)):
        b = _posterior(b, Q, 1.5, s[t:t + 1], a[t:t + 1])
    if np.abs(b - batch).max() > 1e-8:
        raise grading.GradingFailure(
            "updating one action at a time (each posterior the next prior) should give the "
            f"batch posterior (M4b-1.4); largest difference {np.abs(b - batch).max():.3g}")
prior, Q, s, a = _belief_instance(_seeds[6])
with report.case(f"beta = 0 (a random human): the posterior equals the prior (seed={_seeds[6]})"):
    b = _posterior(prior, Q, 0.0, s, a)
    report.require(grading.compare(b, prior, "posterior", atol=1e-10,
                                   hint="at beta = 0 every action is equally likely"))
with report.case(f"identical candidates: the posterior equals the prior (seed={_seeds[6]})"):
    b = _posterior(prior, np.repeat(Q[2:3], 5, axis=0), 3.0, s, a)
    report.require(grading.compare(b, prior, "posterior", atol=1e-10))
zero_prior = np.array([0.0, 0.4, 0.0, 0.35, 0.25])
with report.case("a candidate with prior 0 keeps posterior 0"):
    b = _posterior(zero_prior, Q, 1.0, s, a)
    report.require(grading.compare(b, cirl.belief_update(zero_prior, Q, 1.0, s, a),
                                   "posterior", atol=1e-8))
prior, Q, s, a = _belief_instance(_seeds[7], scale=50.0)
a = Q[1, s].argmax(axis=1)  # candidate 1 acts greedily: beta * Q ~ 1e4
with report.case(f"beta * Q of order 10^4: numerical stability (seed={_seeds[7]}, beta=200)"):
    b = _posterior(prior, Q, 200.0, s, a)
    report.require(grading.compare(
        b, cirl.belief_update(prior, Q, 200.0, s, a), "posterior", atol=1e-8,
        hint="use log-sum-exp (or subtract the maximum) before exponentiating"))
report.score()
### END HIDDEN TESTS


# %% [markdown] pedagogic_demonstration__intro
# ## Exercise 2 — teaching by demonstration: `pedagogic_demonstration` ★★ (about 15 min, 10 points)
#
# An *expert* demonstrates as if the robot were not there: it acts optimally for the true
# `theta*` (M4b-1.5). A *pedagogic* human knows that the robot updates its belief with (M4b-1.3)
# and picks, among candidate demonstrations, the one that leaves the robot with the
# highest posterior on the truth (M4b-1.6):
#
# * `c* = argmax_c b(theta* | states[c], actions[c])`.
#
# Arguments: `prior`, `Q`, `beta` as in exercise 1; `cand_states`, `cand_actions`, int
# arrays `(C, T)` holding `C` candidate demonstrations of `T` steps; `true_index`, the index
# `m*` of the human's true `theta` in `Theta`. Return the index `c*` (a Python `int`); if
# several candidates tie, any of them is fine.
#
# Use your `cirl_belief_update` from exercise 1 for the posterior of each candidate.
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[posterior-not-likelihood]` Rank the candidates by the robot's **posterior** on `theta*`,
#   not by their likelihood under `theta*` (that is the expert's choice).
# * `[given-prior]` The posterior uses the prior you are given, not a uniform one.
#
# </details>
#
# *Allowed:* numpy, your `cirl_belief_update`. Everything else in course_lib is switched off while graded.
# *Graded on:* random instances and CIRL navigation games with all `4^5` demonstrations
# of five steps (the robot's posterior on `theta*` after your choice must be the best
# possible, and at least as high as after the expert's demonstration). While this
# exercise is graded, your `cirl_belief_update` is replaced by the reference.


# %% pedagogic_demonstration__solution allow=[]
def pedagogic_demonstration(prior, Q, beta, cand_states, cand_actions, true_index):
    """Index of the candidate demonstration with the highest posterior on ``theta*`` (M4b-1.6)."""
    ### BEGIN SOLUTION
    scores = [
        cirl_belief_update(prior, Q, beta, s, a)[true_index]  # b(theta* | candidate)
        for s, a in zip(cand_states, cand_actions, strict=True)
    ]
    return int(np.argmax(scores))
    ### END SOLUTION


# %% pedagogic_demonstration__visible points=3
# Visible tests: one state, one-step candidates; the most likely action is not the best teacher, and the
# prior matters.
report = grading.Report("pedagogic_demonstration", points=3)
_Q3 = np.array([[[1.0, 0.9, 0.0]], [[1.0, 0.0, 0.9]]])  # (M=2, S=1, A=3)
# candidates (actions 2, 1, 0): the most likely action (0) is not candidate 0, which an argmax of
# constant or NaN scores returns, and neither is the answer (candidate 1, action 1)
with report.case("[posterior-not-likelihood] theta_0 is true, three one-step candidates (actions "
                 "2, 1, 0); action 0 is its favourite, but theta_1 likes it as much"):
    c = report.call(pedagogic_demonstration, np.array([0.5, 0.5]), _Q3, 5.0,
                    np.zeros((3, 1), dtype=int), np.array([[2], [1], [0]]), 0,
                    substitute={"cirl_belief_update": cirl.belief_update})
    if not isinstance(c, int | np.integer):
        raise grading.GradingFailure(f"return the index as an int; got {type(c).__name__}")
    if c != 1:
        _why = (
            ". Action 0 is the most likely one under theta_0, but it is just as likely under "
            "theta_1, so it leaves the posterior at (1/2, 1/2)" if int(c) == 2 else "")
        raise grading.GradingFailure(
            f"you chose candidate {c}{_why}; candidate 1 (action 1) is likely only under theta_0 "
            "and gives b(theta_0) = 0.99 (M4b-1.6)")
_Q4 = np.array([[[1.0, 0.0, 1.0, 2.0]], [[0.0, 0.0, 1.0, 2.0]], [[1.0, 2.0, 0.0, 2.0]]])
# candidate 0 (action 1) teaches nothing: an argmax of constant or NaN scores is not taken for
# the uniform-prior answer (candidate 1) or the most likely one (candidate 3)
with report.case("[given-prior] theta_0 is true, prior (0.2, 0.1, 0.7), beta = 2, four one-step "
                 "candidates (actions 1, 0, 2, 3): the prior decides which one teaches best"):
    c = report.call(pedagogic_demonstration, np.array([0.2, 0.1, 0.7]), _Q4, 2.0,
                    np.zeros((4, 1), dtype=int), np.array([[1], [0], [2], [3]]), 0,
                    substitute={"cirl_belief_update": cirl.belief_update})
    if not isinstance(c, int | np.integer):
        raise grading.GradingFailure(f"return the index as an int; got {type(c).__name__}")
    _why = {
        1: "candidate 1 is the best one under a UNIFORM prior (b(theta_0) = 0.572 there, 0.316 "
           "with the given prior): the posterior (M4b-1.6) uses the prior you are given",
        3: "candidate 3 (action 3) is the most likely one under theta_0 (probability 0.776), but "
           "it is likely under the others too (0.853 under theta_1, 0.464 under theta_2): it "
           "leaves b(theta_0) = 0.274",
    }
    if c != 2:
        raise grading.GradingFailure(
            f"you chose candidate {c}; candidate 2 gives the highest posterior b(theta_0) = "
            "0.545 under the given prior" + (f": {_why[int(c)]}" if int(c) in _why else ""))
report.score()


# %% pedagogic_demonstration__hidden points=7
# Hidden tests: best posterior on theta* over random candidates and navigation games; beats the expert.
grading.require_attempted(pedagogic_demonstration)  # fails until pedagogic_demonstration is written
### BEGIN HIDDEN TESTS
report = grading.Report("pedagogic_demonstration", points=7)
_reference = {"cirl_belief_update": cirl.belief_update}


def _check_choice(c, prior, Q, beta, cs, ca, m, expert=None):
    """Fail unless candidate ``c`` reaches the best posterior on theta* (and beats the expert)."""
    if not isinstance(c, int | np.integer) or not 0 <= c < len(cs):
        raise grading.GradingFailure(f"return a candidate index in [0, {len(cs)}); got {c!r}")
    post = np.exp(cirl.log_posteriors(prior, Q, beta, cs, ca)[:, m])  # (C,)
    best = int(post.argmax())
    if post[c] < post[best] - 1e-9:
        what = (f"your candidate {c} leaves b(theta*) = {post[c]:.4f}, but candidate {best} gives "
                f"{post[best]:.4f}")
        flat = np.full(len(prior), 1.0 / len(prior))
        uniform = np.exp(cirl.log_posteriors(flat, Q, beta, cs, ca)[:, m])  # (C,)
        z = beta * Q[m]  # (S, A)
        lik = (z - logsumexp(z, axis=1, keepdims=True))[cs, ca].sum(axis=1)  # (C,)
        # candidate 0 is also what an argmax of constant or NaN scores returns: no evidence
        if c != 0 and uniform[c] >= uniform.max() - 1e-9:
            raise grading.GradingFailure(
                f"{what}. Yours is the best candidate under a UNIFORM prior (b(theta*) = "
                f"{uniform[c]:.4f} there), but the given prior is not uniform: the posterior "
                "(M4b-1.6) uses the prior you are given")
        if c != 0 and lik[c] >= lik.max() - 1e-9:
            raise grading.GradingFailure(
                f"{what}. Yours is the candidate most likely under theta* (the expert's choice): "
                "pick the candidate with the highest POSTERIOR on theta* (M4b-1.6)")
        raise grading.GradingFailure(
            f"{what}: pick the candidate with the highest posterior on theta* (M4b-1.6)")
    if expert is not None:
        b_expert = cirl.belief_update(prior, Q, beta, *expert)[m]
        if post[c] < b_expert - 1e-9:
            raise grading.GradingFailure(
                f"after your demonstration b(theta*) = {post[c]:.4f}, below the expert's "
                f"{b_expert:.4f}")


_seeds = grading.seeds("pedagogic_demonstration", 7)
for seed in _seeds[:4]:
    rng = np.random.default_rng(seed)
    M, S, A, C, T = 5, 6, 3, 40, 4
    prior, Q = rng.dirichlet(np.ones(M)), 2.0 * rng.normal(size=(M, S, A))
    cs, ca = rng.integers(S, size=(C, T)), rng.integers(A, size=(C, T))
    m = int(rng.integers(M))
    with report.case(f"random instance (seed={seed}): {C} candidates, theta* = Theta[{m}]"):
        c = report.call(pedagogic_demonstration, prior, Q, 1.5, cs, ca, m, substitute=_reference)
        _check_choice(c, prior, Q, 1.5, cs, ca, m)
for seed in _seeds[4:]:
    p = cirl.make_navigation_problem(seed, horizon=5)
    cs, ca = cirl.enumerate_demonstrations(p.world.mdp.P, p.start, p.horizon)
    expert = cirl.expert_demonstration(p.Q[p.true_index], p.world.mdp.P, p.start, p.horizon)
    with report.case(f"navigation game (seed={seed}): all {len(cs)} five-step demonstrations"):
        c = report.call(pedagogic_demonstration, p.prior, p.Q, p.beta, cs, ca, p.true_index,
                        substitute=_reference)
        _check_choice(c, p.prior, p.Q, p.beta, cs, ca, p.true_index, expert=expert)
report.score()
### END HIDDEN TESTS


# %% [markdown] q_cirl__intro
# ## Question 1 — why instructive demonstrations teach more ★ (about 5 min, 2 points)
#
# In the lecture's navigation game the expert demonstration walks straight to the
# largest reward bump, while the pedagogic demonstration (M4b-1.6) often makes a detour past
# another bump, and the robot ends up with a higher posterior on `theta*` and a better
# reward estimate. Why?
#
# * **a)** It only works because the robot's prior is uniform; with a non-uniform prior the expert
#   demonstration would always teach more.
# * **b)** The detour has a higher likelihood `P(demo | theta*)` than the expert's path, and the
#   posterior on `theta*` grows with that likelihood alone.
# * **c)** The posterior is normalised over all candidates: a demonstration teaches when it is
#   likely under `theta*` and unlikely under the others. The expert's path is near-optimal
#   for every candidate with the same largest bump.
# * **d)** The robot assumes a larger rationality `beta` for a pedagogic human, so it trusts the
#   detour more than the expert's path and weighs each of its steps more heavily.
#
# Set `answer_cirl` to the letter of your choice, e.g. `answer_cirl = "a"`.


# %% q_cirl__answer
# Replace the next line by answer_cirl = "<letter>", one of "a", "b", "c", "d".
### BEGIN SOLUTION
answer_cirl = "c"
### END SOLUTION


# %% q_cirl__hidden points=2
# Hidden test: the answer to question 1; every wrong option explains why it is wrong.
grading.require_attempted(answer_cirl)  # fails until answer_cirl is written
### BEGIN HIDDEN TESTS
_why_not = {
    "a": (
        "a) is wrong: the pedagogic demonstration maximises the posterior for whatever prior "
        "the robot has (the prior is an argument of (M4b-1.6)), so it is never worse than the "
        "expert's on b(theta*); a non-uniform prior changes which demonstration is best, not "
        "that argument."
    ),
    "b": (
        "b) is wrong: the expert's path is (close to) the MOST likely demonstration under "
        "theta*, so a detour cannot beat it on likelihood. The posterior divides by sum_m "
        "P(demo | theta_m) P(theta_m): what matters is the likelihood RATIO against the other "
        "candidates, and that is where the detour wins."
    ),
    "d": (
        "d) is wrong: the robot uses one and the same Boltzmann model (M4b-1.2), with one "
        "beta, for every demonstration it sees; it does not even know which kind of human it "
        "watches. The pedagogic human exploits that model; the robot does not change it."
    ),
}
grading.multiple_choice(
    "q_cirl", "answer_cirl", answer_cirl, _why_not, points=2, title="Question 1 (CIRL)"
)
### END HIDDEN TESTS


# %% [markdown] explain_pedagogy_risk__intro
# ## Written answer 1 — when teaching misleads ★★ (about 10 min, 8 points)
#
# The robot of exercise 1 interprets every demonstration *literally*, as the actions of a
# Boltzmann-rational expert (M4b-1.2). In 4-6 sentences: what goes wrong when the human is in
# fact *pedagogic* (exercise 2) but the robot does not model that, and what goes wrong in the
# opposite case (the robot assumes pedagogy, the human just acts)? Why does this matter for
# learning human values from behaviour?
#
# *Graded by hand* (a TA reads it in the formgrader): a few sentences, in your own words.
# Write your answer in the next cell, replacing `YOUR ANSWER HERE`.

# %% [markdown] explain_pedagogy_risk__written points=8
# ### BEGIN SOLUTION
# *Model answer.* A pedagogic human exaggerates: the detour past a second bump is chosen to
# rule out competing hypotheses, not because it is optimal. A literal robot still gains
# (the demonstration is informative), but it can also infer wrong preferences from the
# exaggeration (e.g. that the human values the detour's cells), and its beta is mis-specified,
# so its confidence is wrong. A robot that assumes pedagogy while the human simply acts reads
# intent into incidental actions and becomes over-confident in the wrong theta. In both cases
# the inference is only as good as the *model of the human* (rationality, whether they teach,
# what they believe the robot knows); misspecified human models are a central source of value
# misalignment, so a robot should keep uncertainty over the human model itself or ask.
#
# **Rubric** (8 points)
#
# * 3 points: pedagogic human, literal robot: exaggeration misread / wrong beta / miscalibrated
#   belief (some gain is also fine to mention).
# * 2 points: literal human, pedagogic robot: over-interpretation, over-confidence.
# * 3 points: general lesson: inference depends on the human model; misspecification ->
#   misalignment; a remedy (model uncertainty over the human, queries, calibration checks).
# ### END SOLUTION

# %% [markdown] debate_error_rate__intro
# ## Exercise 3 — debate with a noisy judge: `debate_error_rate` ★★ (about 20 min, 10 points)
#
# In the debate model of the lecture (section 3, (M4b-3.5)) the honest debater's
# certificate consists of `T` atomic claims. The judge checks every one of them
# and gets each check wrong **independently with probability `q`**. The honest
# side wins the zero-sum game only with a **strict majority** of correct
# checks; when the wrong checks are at least half, `2 * n_wrong >= T` (a tie
# included), the judge errs and the dishonest debater wins.
#
# Estimate the judge's error probability by Monte-Carlo simulation, for every
# `T` in `T_values` (in that order):
#
# * simulate `n_trials` debates at once (no loop over debates), drawing every check from
#   the **given generator** `rng`: which boolean array of which shape says where the judge
#   errs?
# * count `n_wrong` per debate and return the fraction of debates with `2 * n_wrong >= T`.
#
# Return a float array of shape `(len(T_values),)`. The exact error is the binomial tail
# `P(Bin(T, q) >= T/2)` (M4b-3.5); for `q < 1/2` it decays exponentially in `T`,
# below the Hoeffding bound `exp(-2 T (1/2 - q)^2)` (M4b-3.6).
#
# <details><summary>Hint: one draw per T</summary>
#
# `wrong = rng.random((n_trials, T)) < q` has shape `(n_trials, T)`;
# `n_wrong = wrong.sum(axis=1)` has shape `(n_trials,)`, and `np.mean(2 * n_wrong >= T)` is the rate.
#
# </details>
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[tie-is-error]` A tie, `2 * n_wrong = T`, is an error of the judge.
# * `[given-rng]` Use only `rng` for randomness (no `np.random.seed`, no new generators): the
#   same generator state must give the same answer, and another state another sample.
#
# </details>
#
# *Allowed:* numpy. Everything else in course_lib is switched off while graded.
# *Graded on:* `q` in {0.1, 0.3, 0.45}, `T` from 1 to 25 (odd and even), 20,000 trials:
# agreement with the exact tail within Monte-Carlo error, the bound (M4b-3.6), and
# reproducibility from the generator.


# %% debate_error_rate__solution allow=[]
def debate_error_rate(T_values, q, n_trials, rng):
    """Monte-Carlo judge error rate (M4b-3.5) for each number of checked claims; shape ``(L,)``."""
    ### BEGIN SOLUTION
    rates = np.zeros(len(T_values))
    for i, T in enumerate(T_values):
        wrong = rng.random((n_trials, T)) < q  # (n_trials, T): the judge errs on a claim
        n_wrong = wrong.sum(axis=1)  # (n_trials,)
        rates[i] = np.mean(2 * n_wrong >= T)  # a tie is a judge error
    return rates
    ### END SOLUTION


# %% debate_error_rate__visible points=2
# Visible tests: shape, one claim (error = q), odd and even T against the exact tail, reproducibility.
report = grading.Report("debate_error_rate", points=2)


def _debate_rates(T_values, q, n_trials, seed):
    """Your error rates after checking the shape and the range."""
    out = report.call(debate_error_rate, T_values, q, n_trials, np.random.default_rng(seed))
    report.require(grading.array_message(np.asarray(out) if isinstance(out, list) else out,
                                         "the error rates", (len(T_values),)))
    out = np.asarray(out, dtype=np.float64)
    if (out < 0).any() or (out > 1).any():
        raise grading.GradingFailure(f"error rates must lie in [0, 1]; got {np.round(out, 3)}")
    return out


with report.case("T = 1, q = 0.3, 40,000 trials: the error rate is about q"):
    rate = _debate_rates(np.array([1]), 0.3, 40_000, 0)
    if rate[0] in (0.0, 1.0):  # no trial decides otherwise: the rule ignores the claim
        right = "also when the one claim is right" if rate[0] == 1 else "even when it is wrong"
        raise grading.GradingFailure(
            f"with a single claim your judge errs in {'every' if rate[0] == 1 else 'no'} trial, "
            f"{right}: with T = 1 it errs exactly when that claim is wrong (1 wrong claim of 1 "
            "reaches T/2 = 0.5), so the rate is about q = 0.3")
    if abs(rate[0] - 0.3) > 0.01:
        raise grading.GradingFailure(
            f"with a single claim the judge errs with probability q = 0.3; you got {rate[0]:.4f}")
with report.case("[tie-is-error] T = 1..6, q = 0.2, 40,000 trials: close to P(Bin(T, q) >= T/2)"):
    T = np.arange(1, 7)
    rate = _debate_rates(T, 0.2, 40_000, 1)
    exact = oversight.debate_error_exact(T, 0.2)
    gap = np.abs(rate - exact)
    if gap.max() > 0.012 and np.abs(rate - 0.2).max() <= 0.012:
        raise grading.GradingFailure(
            f"your error rate is about q = 0.2 for every T ({rate.min():.4f} to {rate.max():.4f}): "
            "that is the rate of one wrong claim; the judge errs when the majority of its T "
            f"checks is wrong (2 n_wrong >= T), P(Bin(T, 0.2) >= T/2) = {np.round(exact, 4)}")
    if gap.max() > 0.012:
        t = int(gap.argmax())
        raise grading.GradingFailure(
            f"at T = {T[t]} your error rate is {rate[t]:.4f}, but the exact P(Bin({T[t]}, 0.2) >= "
            f"{T[t]}/2) is {exact[t]:.4f}", hint="is a tie (2 n_wrong = T) counted as an error?")
with report.case("[given-rng] the same generator seed gives the same rates, another seed others"):
    a = _debate_rates(np.array([3, 4]), 0.3, 1000, 5)
    b = _debate_rates(np.array([3, 4]), 0.3, 1000, 5)
    if not np.array_equal(a, b):
        raise grading.GradingFailure("two generators with the same seed gave different rates: "
                                     "draw all randomness from rng")
    c = _debate_rates(np.array([3, 4]), 0.3, 1000, 6)
    if np.array_equal(a, c):
        raise grading.GradingFailure(
            f"generators with seeds 5 and 6 gave identical rates {np.round(a, 4).tolist()}: the "
            "rates do not depend on the draws", hint="your function ignores the rng it is given")
report.score()


# %% debate_error_rate__hidden points=8
# Hidden tests: T = 1..25 for q in {0.1, 0.3, 0.45}: exact tail within Monte-Carlo error, bound, seeding.
grading.require_attempted(debate_error_rate)  # fails until debate_error_rate is written
### BEGIN HIDDEN TESTS
report = grading.Report("debate_error_rate", points=8)
seeds = grading.seeds("debate_error_rate", 6)
T = np.arange(1, 26)
n = 20_000
for seed, q in zip(seeds, (0.1, 0.3, 0.45), strict=False):
    exact = oversight.debate_error_exact(T, q)
    tol = 4.5 * np.sqrt(exact * (1 - exact) / n) + 1e-3
    with report.case(f"q = {q}, T = 1..25, {n} trials (seed={seed}): Monte-Carlo vs exact (M4b-3.5)"):
        rate = _debate_rates(T, q, n, seed)
        bad = np.flatnonzero(np.abs(rate - exact) > tol)
        if bad.size and np.abs(rate - q).max() <= 4.5 * np.sqrt(q * (1 - q) / n) + 1e-3:
            raise grading.GradingFailure(
                f"your error rate is about q = {q} for every T ({rate.min():.4f} to "
                f"{rate.max():.4f}): that is the rate of one wrong claim; the judge errs when the "
                f"majority of its T checks is wrong, P(Bin(T, {q}) >= T/2), {exact[1]:.4f} at "
                "T = 2")
        if bad.size:
            t = int(bad[0])
            raise grading.GradingFailure(
                f"at T = {T[t]} your error rate is {rate[t]:.4f}, but P(Bin({T[t]}, {q}) >= "
                f"{T[t]}/2) = {exact[t]:.4f} (Monte-Carlo tolerance {tol[t]:.4f}); {bad.size} of "
                f"25 values of T are off. Check that the judge checks exactly T claims, each "
                f"wrong with probability q, and that a tie 2 n_wrong = T counts as an error")
    with report.case(f"q = {q}: below the Hoeffding bound exp(-2 T (1/2 - q)^2) (M4b-3.6)"):
        rate = _debate_rates(T, q, n, seed)
        bound = oversight.hoeffding_bound(T, q)
        over = np.flatnonzero(rate > bound + tol)
        if over.size:
            t = int(over[0])
            raise grading.GradingFailure(
                f"at T = {T[t]} your error rate {rate[t]:.4f} exceeds the bound (M4b-3.6) "
                f"{bound[t]:.4f}: the judge's error must decay exponentially in T")
with report.case("reproducible: two generators with the same seed give identical rates"):
    a = _debate_rates(np.array([2, 5, 9]), 0.3, 3000, seeds[3])
    b = _debate_rates(np.array([2, 5, 9]), 0.3, 3000, seeds[3])
    if not np.array_equal(a, b):
        raise grading.GradingFailure(
            f"same seed, different results ({a} vs {b}): take every random number from rng "
            "(no np.random.* functions, no new unseeded generator)")
with report.case("the randomness comes from rng: different seeds give different rates"):
    a = _debate_rates(np.array([2, 5, 9]), 0.3, 3000, seeds[4])
    b = _debate_rates(np.array([2, 5, 9]), 0.3, 3000, seeds[5])
    if np.array_equal(a, b):
        raise grading.GradingFailure(
            f"generators with different seeds gave identical rates {a}: the simulation must use "
            "the rng it is given, not a generator of its own with a fixed seed")
with report.case("q = 0: a perfect judge never errs; q = 1: it always errs"):
    zero = _debate_rates(np.array([1, 2, 7]), 0.0, 200, seeds[0])
    one = _debate_rates(np.array([1, 2, 7]), 1.0, 200, seeds[1])
    report.require(grading.compare(zero, np.zeros(3), "error rate with q = 0"))
    report.require(grading.compare(one, np.ones(3), "error rate with q = 1"))
report.score()
### END HIDDEN TESTS


# %% [markdown] ida_iterate__intro
# ## Exercise 4 — iterated distillation and amplification: `ida_iterate` ★★ (about 20 min, 10 points)
#
# In the IDA model of the lecture the overseer is a vector `x` of shape `(n,)`.
#
# * **Amplification** (M4b-3.2): `A(x) = r + c M x` with `M` of shape `(n, n)` whose
#   absolute row sums are at most 1 and `0 <= c < 1`, so that `A` is a
#   `c`-contraction in the max-norm (like a Bellman backup with discount `c`).
# * **Distillation** (M4b-3.3): the student imitates `A(x)` up to an error of at most `eps`
#   in every entry: `D(y) = y + e` with `e = rng.uniform(-eps, eps, size=n)`.
#
# Starting from `x_0 = x0`, compute `n_iter` rounds `x_{k+1} = D(A(x_k))` —
# **amplify first, then distil**, with one call `rng.uniform(-eps, eps, size=n)`
# per round, in order — and return all iterates stacked, `x_0` included, as an
# array of shape `(n_iter + 1, n)`.
#
# Your iterates must satisfy the fixed-point bound (M4b-3.4) of the lecture,
# `||x_k - x*|| <= c^k ||x_0 - x*|| + eps (1 - c^k) / (1 - c)` with `x* = A(x*)`.
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[amplify-then-distil]` Each round is `D(A(x_k))`: amplify first, then add the error.
# * `[include-x0]` Return `x_0` as the first row: `n_iter + 1` rows in all.
# * `[noise-bound]` The distillation error is uniform on `[-eps, eps]`: never larger than `eps`
#   in any entry.
#
# </details>
#
# *Allowed:* numpy. Everything else in course_lib is switched off while graded.
# *Graded on:* random contractions with `c` in {0, 0.5, 0.9, 0.99} and `eps` in {0, 0.01, 0.2}:
# the iterates against the reference (same generator seed), the bound (M4b-3.4), and the
# error-free limit `eps = 0`.


# %% ida_iterate__solution allow=[]
def ida_iterate(r, M, c, x0, n_iter, eps, rng):
    """IDA iterates ``x_{k+1} = D(A(x_k))`` (M4b-3.3), ``x_0`` included; shape ``(n_iter + 1, n)``."""
    ### BEGIN SOLUTION
    x = np.array(x0, dtype=np.float64)
    iterates = [x]
    for _ in range(n_iter):
        amplified = r + c * M @ x  # A(x_k) (M4b-3.2)
        x = amplified + rng.uniform(-eps, eps, size=x.shape)  # D(A(x_k)) (M4b-3.3)
        iterates.append(x)
    return np.array(iterates)
    ### END SOLUTION


# %% ida_iterate__visible points=2
# Visible tests: shape, x_0 in the first row, convergence to x* without distillation error, the bound.
report = grading.Report("ida_iterate", points=2)


def _ida_run(r, M, c, x0, n_iter, eps, seed):
    """Your iterates after checking the shape."""
    out = report.call(ida_iterate, r, M, c, x0, n_iter, eps, np.random.default_rng(seed))
    report.require(grading.array_message(out, "the iterates", (n_iter + 1, len(r))))
    return out


r, M = oversight.make_contraction(5, np.random.default_rng(0))
x_star = oversight.ida_fixed_point(r, M, 0.5)
with report.case("[include-x0] n = 5, c = 0.5, eps = 0, 60 rounds: x_0 first, then converges to x* = A(x*)"):
    xs = _ida_run(r, M, 0.5, np.zeros(5), 60, 0.0, 0)
    report.require(grading.compare(xs[0], np.zeros(5), "the first row (x_0)"))
    report.require(grading.compare(xs[1], r, "x_1 = A(0) = r"))
    report.require(grading.compare(xs[-1], x_star, "x_60", atol=1e-9,
                                   hint="without distillation error IDA converges to x*"))
with report.case("[noise-bound] n = 5, c = 0.5, eps = 0.1: the fixed-point error stays under the "
                 "bound (M4b-3.4)"):
    xs = _ida_run(r, M, 0.5, np.zeros(5), 20, 0.1, 1)
    _noise = xs[1:] - (r + 0.5 * xs[:-1] @ M.T)  # x_{k+1} - A(x_k): your distillation errors
    if np.abs(_noise).max() > 0.1 + 1e-9:
        k, j = np.unravel_index(int(np.abs(_noise).argmax()), _noise.shape)
        raise grading.GradingFailure(
            f"x_{k + 1} - A(x_{k}) = x_{k + 1} - (r + c M x_{k}) is {_noise[k, j]:.4f} in entry "
            f"{j}, larger than eps = 0.1 in absolute value ({int((np.abs(_noise) > 0.1).sum())} "
            f"of {_noise.size} entries are)", hint="draw the error with rng.uniform(-eps, eps)")
    err = oversight.fixed_point_errors(xs, x_star)
    bound = oversight.ida_error_bound(err[0], 0.5, 0.1, 20)
    if (err > bound + 1e-9).any():
        k = int(np.argmax(err - bound))
        raise grading.GradingFailure(
            f"||x_{k} - x*|| = {err[k]:.4f} exceeds the bound (M4b-3.4) {bound[k]:.4f}")
with report.case("[amplify-then-distil] n = 5, c = 0.5, eps = 0.1, x_0 = 0: the first two rounds"):
    xs = _ida_run(r, M, 0.5, np.zeros(5), 2, 0.1, 2)
    _e = np.random.default_rng(2).uniform(-0.1, 0.1, size=(2, 5))  # the two draws, in order
    _x1 = r + _e[0]
    report.require(grading.compare(xs[1], _x1, "x_1", hint="x_1 = D(A(x_0)) = r + c M 0 + e_0"))
    report.require(grading.compare(xs[2], r + 0.5 * M @ _x1 + _e[1], "x_2",
                                   hint="x_2 = A(x_1) + e_1: amplify first, then distil"))
report.score()


# %% ida_iterate__hidden points=8
# Hidden tests: random contractions: iterates vs the reference (same seed), bound (M4b-3.4), eps = 0, seeding.
grading.require_attempted(ida_iterate)  # fails until ida_iterate is written
### BEGIN HIDDEN TESTS
report = grading.Report("ida_iterate", points=8)
settings = [(0.0, 0.2), (0.5, 0.01), (0.9, 0.2), (0.99, 0.01), (0.9, 0.0)]


def _noise_isolated(noise, r, M, c, x0, n_iter, eps, seed):
    """Whether residuals ``noise`` above eps are the distillation error's own: with eps = 0 the
    iterates are the reference's (A is right), and they are not c M e of the reference's draws
    e (amplifying after distilling, x_{k+1} = A(x_k + e_k))."""
    if eps > 0:
        draws = np.random.default_rng(seed).uniform(-eps, eps, size=noise.shape)  # in order
        if np.allclose(noise, c * draws @ M.T, rtol=0, atol=1e-8):
            return False
    xs0 = np.asarray(report.call(ida_iterate, r, M, c, x0, n_iter, 0.0,
                                 np.random.default_rng(seed)))
    plain = oversight.ida_iterate(r, M, c, x0, n_iter, 0.0, np.random.default_rng(seed))
    return bool(xs0.shape == plain.shape and np.allclose(xs0, plain, rtol=0, atol=1e-8))
for seed, (c, eps) in zip(grading.seeds("ida_iterate", 5), settings, strict=True):
    gen = np.random.default_rng(seed)
    n = 8
    r, M = oversight.make_contraction(n, gen)
    if seed % 2:  # a signed M with absolute row sums 1 is a contraction too
        M = M * gen.choice([-1.0, 1.0], size=M.shape)
    x0 = 5 * gen.normal(size=n)
    n_iter = 40
    x_star = oversight.ida_fixed_point(r, M, c)
    ref = oversight.ida_iterate(r, M, c, x0, n_iter, eps, np.random.default_rng(seed))
    label = f"n = {n}, c = {c}, eps = {eps}, {n_iter} rounds (seed={seed})"
    with report.case(f"{label}: iterates equal the reference"):
        xs = _ida_run(r, M, c, x0, n_iter, eps, seed)
        diff = np.abs(xs - ref).max(axis=1)
        noise = xs[1:] - (r + c * xs[:-1] @ M.T)  # x_{k+1} - A(x_k): the distillation errors
        if diff.max() > 1e-8 and np.abs(noise).max() > eps + 1e-9 and _noise_isolated(
                noise, r, M, c, x0, n_iter, eps, seed):
            k, j = np.unravel_index(int(np.abs(noise).argmax()), noise.shape)
            raise grading.GradingFailure(
                f"x_{k + 1} - (r + c M x_{k}) is {noise[k, j]:.4g} in entry {j}, larger than eps "
                f"= {eps} in absolute value ({int((np.abs(noise) > eps + 1e-9).sum())} of "
                f"{noise.size} entries are): each round adds one rng.uniform(-eps, eps, size=n) "
                "to A(x) = r + c M x")
        if diff.max() > 1e-8:
            k = int(np.flatnonzero(diff > 1e-8)[0])
            raise grading.GradingFailure(
                f"your iterates first differ from the reference at x_{k} (largest gap "
                f"{diff[k]:.3g}). Row 0 is x0; each round computes A(x) = r + c M x first and "
                "then adds one rng.uniform(-eps, eps, size=n)")
    with report.case(f"{label}: measured fixed-point error under the bound (M4b-3.4)"):
        xs = _ida_run(r, M, c, x0, n_iter, eps, seed)
        err = oversight.fixed_point_errors(xs, x_star)
        bound = oversight.ida_error_bound(err[0], c, eps, n_iter)
        if (err > bound + 1e-8).any():
            k = int(np.argmax(err - bound))
            raise grading.GradingFailure(
                f"||x_{k} - x*|| = {err[k]:.4f} exceeds c^k ||x_0 - x*|| + eps (1 - c^k)/(1 - c) "
                f"= {bound[k]:.4f}: each round must contract by c and add at most eps")
with report.case("different generator seeds give different iterates (eps = 0.1)"):
    r, M = oversight.make_contraction(4, np.random.default_rng(3))
    a = _ida_run(r, M, 0.5, np.zeros(4), 5, 0.1, 11)
    b = _ida_run(r, M, 0.5, np.zeros(4), 5, 0.1, 12)
    if np.abs(a - b).max() < 1e-12:
        raise grading.GradingFailure("the distillation noise must come from the rng you are "
                                     "given (different seeds gave identical iterates)")
with report.case("n_iter = 0 returns just x_0 with shape (1, n); the inputs are left unchanged"):
    r, M = oversight.make_contraction(4, np.random.default_rng(4))
    x0 = np.arange(4.0)
    xs = _ida_run(r, M, 0.5, x0, 0, 0.1, 13)
    report.require(grading.compare(xs, x0[None, :], "the iterates"))
    report.call(ida_iterate, r, M, 0.5, x0, 3, 0.1, np.random.default_rng(1), check_inputs=True)
report.score()
### END HIDDEN TESTS


# %% [markdown] brier_score__intro
# ## Exercise 5 — the Brier score: `brier_score` ★ (about 5 min, 5 points)
#
# A preference model predicts, for each held-out pair, the probability `p_i`
# that the first item is preferred; `y_i` is 1 if it was, 0 otherwise.
# The Brier score (M4b-4.2) is the mean squared error of the forecast
#
# `Brier = (1/n) sum_i (p_i - y_i)^2`.
#
# `probs` and `labels` have shape `(n,)`; `labels` holds 0/1 (ints or bools).
# Return a float.
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[mean]` The **mean** of the squared errors (not the sum, not its square root).
# * `[own-label]` Compare each forecast with its own label `y_i` (`p` is the probability of `y = 1`).
#
# </details>
#
# *Allowed:* numpy. Everything else in course_lib is switched off while graded.
# *Graded on:* closed forms (constant forecasts), random forecasts, boolean labels.


# %% brier_score__solution allow=[]
def brier_score(probs, labels):
    """Brier score (M4b-4.2): the mean of ``(p_i - y_i)^2`` over the ``n`` forecasts; a float."""
    ### BEGIN SOLUTION
    probs = np.asarray(probs, dtype=np.float64)
    labels = np.asarray(labels, dtype=np.float64)
    return float(np.mean((probs - labels) ** 2))
    ### END SOLUTION


# %% brier_score__visible points=1
# Visible tests: two small cases with known Brier scores.
report = grading.Report("brier_score", points=1)


def _oe_float(value, name, hint=""):
    """``value`` as a float, or fail saying what came back (shared by exercises 5, 6 and 8)."""
    if isinstance(value, bool | np.bool_) or np.ndim(value) != 0:
        raise grading.GradingFailure(f"{name} should be a single float; got {value!r:.80}")
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise grading.GradingFailure(f"{name} should be a float; got {type(value).__name__}") \
            from None
    if not np.isfinite(number):
        raise grading.GradingFailure(f"{name} is {number}. {hint}".strip())
    return number


def _brier_square_of_mean(b, probs, labels):
    """The message when ``b`` is the square of the mean error (and that is not the mean of the
    squared errors, nor 0, which many wrong answers give); None otherwise."""
    e = np.asarray(probs, dtype=np.float64) - np.asarray(labels, dtype=np.float64)
    square, mean_sq = float(np.mean(e)) ** 2, float(np.mean(e**2))
    if square > 1e-9 and abs(mean_sq - square) > 1e-9 and abs(b - square) <= 1e-12 + 1e-9 * square:
        return (f"your Brier score equals the square of the mean error, (mean(p - y))^2 = "
                f"{square:.6g}: the Brier score is the mean of the squared errors, "
                f"mean((p - y)^2) = {mean_sq:.6g} (M4b-4.2)")
    return None


with report.case("[mean] forecasts (0.5, 0.5, 0.5, 0.5), labels (0, 1, 0, 1): Brier = 0.25"):
    b = _oe_float(report.call(brier_score, np.full(4, 0.5), np.array([0, 1, 0, 1])), "Brier")
    report.require(grading.compare(b, 0.25, "Brier"))
with report.case("[own-label] forecasts (0.9, 0.2), labels (1, 0): Brier = (0.1^2 + 0.2^2) / 2 = 0.025"):
    b = _oe_float(report.call(brier_score, np.array([0.9, 0.2]), np.array([1, 0])), "Brier")
    report.require(_brier_square_of_mean(b, np.array([0.9, 0.2]), np.array([1, 0])))
    report.require(grading.compare(b, 0.025, "Brier",
                                   hint="compare each forecast with its own label y_i"))
report.score()


# %% brier_score__hidden points=4
# Hidden tests: constant forecasts (p - f)^2 + f (1 - f), random forecasts, bool labels, inputs kept.
grading.require_attempted(brier_score)  # fails until brier_score is written
### BEGIN HIDDEN TESTS
report = grading.Report("brier_score", points=4)
seeds = grading.seeds("brier_score", 4)
gen = np.random.default_rng(seeds[0])
y = (gen.random(500) < 0.3).astype(int)
f = y.mean()
for p in (0.0, 0.3, 0.8, 1.0):
    with report.case(f"constant forecast p = {p}, label frequency f = {f:.3f}: (p - f)^2 + f(1 - f)"):
        b = _oe_float(report.call(brier_score, np.full(500, p), y), "Brier")
        report.require(_brier_square_of_mean(b, np.full(500, p), y))
        report.require(grading.compare(b, (p - f) ** 2 + f * (1 - f), "Brier", atol=1e-10,
                                       hint="Brier = mean of (p_i - y_i)^2 with y_i in {0, 1}"))
for seed in seeds[1:3]:
    gen = np.random.default_rng(seed)
    p = gen.random(300)
    y = (gen.random(300) < p).astype(int)
    with report.case(f"300 random forecasts (seed={seed})"):
        b = _oe_float(report.call(brier_score, p, y), "Brier")
        report.require(_brier_square_of_mean(b, p, y))
        report.require(grading.compare(b, calibration.brier_score(p, y), "Brier", atol=1e-10))
gen = np.random.default_rng(seeds[3])
p = gen.random(50)
y = gen.random(50) < 0.5
with report.case("labels given as booleans; the input arrays are left unchanged"):
    b = _oe_float(report.call(brier_score, p, y, check_inputs=True), "Brier")
    report.require(grading.compare(b, calibration.brier_score(p, y), "Brier", atol=1e-10))
with report.case("perfect forecasts score 0, completely wrong ones 1"):
    y = np.array([0, 1, 1, 0, 1])
    best = _oe_float(report.call(brier_score, y.astype(float), y), "Brier")
    worst = _oe_float(report.call(brier_score, 1.0 - y, y), "Brier")
    report.require(grading.compare(np.array([best, worst]), np.array([0.0, 1.0]),
                                   "Brier of (perfect, wrong) forecasts"))
report.score()
### END HIDDEN TESTS


# %% [markdown] expected_calibration_error__intro
# ## Exercise 6 — expected calibration error: `expected_calibration_error` ★★ (about 25 min, 12 points)
#
# Implement the ECE (M4b-4.3) with **this** binning (the lecture's):
#
# * `B = n_bins` **equal-width** bins on `[0, 1]` with edges `edges = np.linspace(0, 1, B + 1)`;
# * bins are **right-closed**: bin `b` holds the forecasts with
#   `edges[b] < p <= edges[b + 1]`; `p = 0` goes to bin 0 (so `p = 1` is in the last bin);
# * for each non-empty bin, `conf_b` = mean forecast, `freq_b` = mean label (fraction of `y = 1`),
#   `n_b` = number of forecasts;
# * `ECE = sum_b (n_b / n) |conf_b - freq_b|` — **weighted by the bin counts**;
#   empty bins contribute nothing (and must not produce NaN).
#
# `probs`, `labels` have shape `(n,)`; return a float.
#
# <details><summary>Hint: bin indices and per-bin sums</summary>
#
# `np.searchsorted(edges, p, side="left") - 1`, clipped to `[0, B - 1]`, gives right-closed bin
# indices; `np.bincount(..., weights=..., minlength=B)` sums per bin.
#
# </details>
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[weighted]` Weight each bin by its share of the forecasts, `n_b / n`.
# * `[right-closed]` Bins are right-closed: `p = 0.25` with 4 bins is in bin 0, not bin 1.
# * `[empty-bins]` An empty bin contributes nothing: no `0 / 0 = NaN`.
# * `[p-equal-one]` `p = 1` belongs to the last bin; don't drop it.
#
# </details>
#
# *Allowed:* numpy. Everything else in course_lib is switched off while graded.
# *Graded on:* perfectly calibrated data (ECE = 0), random forecasts with `B` in
# {1, 4, 10, 15}, forecasts exactly on bin edges (0, 1/8, ..., 1), forecasts over- and
# under-confident in alternate bins, empty bins.


# %% expected_calibration_error__solution allow=[]
def expected_calibration_error(probs, labels, n_bins=10):
    """ECE (M4b-4.3) with ``n_bins`` equal-width right-closed bins, weights ``n_b / n``; a float."""
    ### BEGIN SOLUTION
    probs = np.asarray(probs, dtype=np.float64)
    labels = np.asarray(labels, dtype=np.float64)
    edges = np.linspace(0.0, 1.0, n_bins + 1)
    idx = np.clip(np.searchsorted(edges, probs, side="left") - 1, 0, n_bins - 1)  # (n,)
    counts = np.bincount(idx, minlength=n_bins)  # (B,)
    sum_p = np.bincount(idx, weights=probs, minlength=n_bins)
    sum_y = np.bincount(idx, weights=labels, minlength=n_bins)
    full = counts > 0
    gaps = np.abs(sum_p[full] - sum_y[full]) / counts[full]  # |conf_b - freq_b|
    return float(np.sum(counts[full] / len(probs) * gaps))
    ### END SOLUTION


# %% expected_calibration_error__visible points=2
# Visible tests: ECE = 0 on perfectly calibrated data; one hand-computed case with an empty bin.
report = grading.Report("expected_calibration_error", points=2)
_ece_hint = "an empty bin must contribute 0 (no 0/0)"


def _ece_one_bin_too_few(ece, probs, labels, B):
    """The message when ``ece`` is the ECE with B - 1 bins (edges np.linspace(0, 1, B)) and
    that differs from the ECE with B bins; None otherwise (for the hidden cases: the visible
    ones give the same ECE with B - 1 bins)."""
    fewer = calibration.expected_calibration_error(probs, labels, B - 1) if B > 1 else np.nan
    right = calibration.expected_calibration_error(probs, labels, B)
    if abs(fewer - right) > 1e-9 and abs(ece - fewer) <= 1e-9:
        return (f"your ECE {ece:.6g} is that of {B - 1} bins, not {B} (the right one is "
                f"{right:.6g}): np.linspace(0, 1, {B}) gives {B} edges, {B - 1} bins; B bins "
                "need B + 1 edges, np.linspace(0, 1, n_bins + 1)")
    return None


with report.case("10 bins, forecasts 0.05, 0.15, ..., 0.95, 20 each with p * 20 positives: ECE = 0"):
    p = np.repeat((2 * np.arange(10) + 1) / 20, 20)
    y = np.concatenate([[1] * k + [0] * (20 - k) for k in range(1, 20, 2)])
    ece = _oe_float(report.call(expected_calibration_error, p, y, 10), "ECE", _ece_hint)
    report.require(grading.compare(ece, 0.0, "ECE", atol=1e-10))
with report.case("[empty-bins] 4 bins, forecasts (0.1, 0.2, 0.9, 1.0) with labels (0, 1, 1, 1): ECE = 0.2"):
    # bin 0 holds 0.1 and 0.2 (conf 0.15, freq 0.5); bins 1 and 2 are empty; bin 3 holds 0.9
    # and 1.0 (conf 0.95, freq 1): ECE = 2/4 * 0.35 + 2/4 * 0.05 = 0.2
    ece = _oe_float(report.call(expected_calibration_error, np.array([0.1, 0.2, 0.9, 1.0]),
                                np.array([0, 1, 1, 1]), 4), "ECE", _ece_hint)
    report.require(grading.compare(ece, 0.2, "ECE", atol=1e-10,
                                   hint="ECE = sum over non-empty bins of (n_b / n) |conf_b - freq_b|"))
with report.case("[weighted] 4 bins, forecasts (0.1, 0.2, 0.22, 1.0), labels (0, 1, 1, 1): ECE = 0.37"):
    # bin 0: conf 0.52 / 3, freq 2/3, n_b = 3; bin 3: conf 1 = freq: ECE = 3/4 (2/3 - 0.52 / 3)
    ece = _oe_float(report.call(expected_calibration_error, np.array([0.1, 0.2, 0.22, 1.0]),
                                np.array([0, 1, 1, 1]), 4), "ECE", _ece_hint)
    report.require(grading.compare(ece, 0.75 * (2 / 3 - 0.52 / 3), "ECE", atol=1e-10, hint=(
        "weight each bin by n_b / n: here 3/4 and 1/4, not 1/2 each")))
with report.case("[right-closed] 4 bins, forecasts (0.2, 0.25) on and below an edge, labels (1, 0)"):
    # both in bin 0 (0.25 <= edges[1]): conf 0.225, freq 0.5: ECE = 0.275
    ece = _oe_float(report.call(expected_calibration_error, np.array([0.2, 0.25]),
                                np.array([1, 0]), 4), "ECE", _ece_hint)
    report.require(grading.compare(ece, 0.275, "ECE", atol=1e-10, hint=(
        "bins are right-closed, edges[b] < p <= edges[b + 1]: p = 0.25 is in bin 0")))
with report.case("[p-equal-one] 2 bins, forecasts (1.0, 0.6), labels (0, 1): ECE = 0.3"):
    ece = _oe_float(report.call(expected_calibration_error, np.array([1.0, 0.6]),
                                np.array([0, 1]), 2), "ECE", _ece_hint)
    report.require(grading.compare(ece, 0.3, "ECE", atol=1e-10, hint=(
        "p = 1.0 is in the last bin: conf 0.8, freq 0.5")))
report.score()


# %% expected_calibration_error__hidden points=10
# Hidden tests: random forecasts and bin counts, bin edges, alternating gaps, empty bins, weighting by counts.
grading.require_attempted(expected_calibration_error)  # fails until it is written
### BEGIN HIDDEN TESTS
report = grading.Report("expected_calibration_error", points=10)
seeds = grading.seeds("expected_calibration_error", 8)
for seed, B in zip(seeds, (1, 4, 10, 15), strict=False):
    gen = np.random.default_rng(seed)
    p = gen.random(400)
    y = (gen.random(400) < p**2).astype(int)  # over-confident forecasts
    with report.case(f"400 random forecasts, {B} bins (seed={seed})"):
        ece = _oe_float(report.call(expected_calibration_error, p, y, B), "ECE", _ece_hint)
        report.require(_ece_one_bin_too_few(ece, p, y, B))
        report.require(grading.compare(ece, calibration.expected_calibration_error(p, y, B), "ECE",
                                       atol=1e-10))
for seed, B in zip(seeds[4:6], (8, 4), strict=True):
    gen = np.random.default_rng(seed)
    p = gen.integers(0, 9, 300) / 8  # 0, 1/8, ..., 1: many forecasts exactly on bin edges
    y = gen.integers(0, 2, 300)
    with report.case(f"forecasts on the bin edges 0, 1/8, ..., 1, {B} bins (seed={seed})"):
        ece = _oe_float(report.call(expected_calibration_error, p, y, B), "ECE", _ece_hint)
        report.require(grading.compare(
            ece, calibration.expected_calibration_error(p, y, B), "ECE", atol=1e-10,
            hint="Bins are right-closed: p = edges[b + 1] belongs to bin b, p = 0 to bin 0, and "
                 "p = 1 to the last bin."))
gen = np.random.default_rng(seeds[6])
p = np.concatenate([gen.random(200) * 0.3, np.ones(5)])  # bins 0.3 .. 0.9 empty, p = 1 present
y = gen.integers(0, 2, 205)
with report.case(f"forecasts in [0, 0.3) and five at p = 1, 10 bins: empty bins (seed={seeds[6]})"):
    ece = _oe_float(report.call(expected_calibration_error, p, y, 10), "ECE", _ece_hint)
    report.require(grading.compare(ece, calibration.expected_calibration_error(p, y, 10), "ECE",
                                   atol=1e-10, hint="Don't drop p = 1.0: it is in the last bin."))
for seed, B in zip(grading.seeds("expected_calibration_error_alternating", 2), (10, 6), strict=True):
    gen = np.random.default_rng(seed)
    p = gen.random(600)
    sign = np.where(np.minimum(np.floor(B * p), B - 1) % 2 == 0, 1.0, -1.0)  # bin parity
    y = (gen.random(600) < np.clip(p + 0.3 * sign, 0, 1)).astype(int)  # gaps alternate in sign
    with report.case(f"600 forecasts, {B} bins, under- and over-confident in alternate bins "
                     f"(seed={seed})"):
        ece = _oe_float(report.call(expected_calibration_error, p, y, B), "ECE", _ece_hint)
        report.require(grading.compare(
            ece, calibration.expected_calibration_error(p, y, B), "ECE", atol=1e-10,
            hint="Neighbouring bins have gaps of opposite sign here: every one of the B bins "
                 "(edges[b], edges[b + 1]] must be kept apart, or their gaps cancel."))
p = np.concatenate([np.full(90, 0.05), np.full(10, 0.95)])
y = np.zeros(100, dtype=int)
with report.case("90 forecasts 0.05 and 10 forecasts 0.95, all labels 0: ECE = 0.9*0.05 + 0.1*0.95"):
    ece = _oe_float(report.call(expected_calibration_error, p, y, 10), "ECE", _ece_hint)
    report.require(grading.compare(
        ece, 0.14, "ECE", atol=1e-10,
        hint="Weight each bin by its share of the forecasts n_b / n (a plain mean over the "
             "bins gives 0.5 here)."))
gen = np.random.default_rng(seeds[7])
p = gen.random(100)
y = gen.integers(0, 2, 100)
with report.case("the default n_bins is 10; the input arrays are left unchanged"):
    ece = _oe_float(report.call(expected_calibration_error, p, y, check_inputs=True), "ECE")
    report.require(grading.compare(ece, calibration.expected_calibration_error(p, y, 10), "ECE",
                                   atol=1e-10))
report.score()
### END HIDDEN TESTS


# %% [markdown] reliability_curve__intro
# ## Exercise 7 — the reliability curve: `reliability_curve` ★★ (about 20 min, 10 points)
#
# A reliability diagram (M4b-4.4) plots, per bin, the empirical frequency of `y = 1`
# against the mean forecast. Return the three arrays it needs, each of shape `(n_bins,)`,
# with **the binning of exercise 6** (equal-width, right-closed, `p = 0` in bin 0):
#
# * `confidence[b]`: mean forecast in bin `b`;
# * `frequency[b]`: fraction of `y = 1` in bin `b`;
# * `counts[b]`: number of forecasts in bin `b` (integers);
# * an **empty bin** has `counts[b] = 0` and `np.nan` as confidence and frequency
#   (so that a plot skips it) — and no warning is needed for it.
#
# Return the tuple `(confidence, frequency, counts)`.
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[empty-nan]` An empty bin has `np.nan` confidence and frequency, not 0.
# * `[p-equal-one]` `p = 1` is counted in the last bin.
#
# </details>
#
# *Allowed:* numpy. Everything else in course_lib is switched off while graded.
# *Graded on:* random forecasts with several bin counts, forecasts on the bin edges,
# empty bins, and the property `sum_b counts[b] |confidence[b] - frequency[b]| / n = ECE`.


# %% reliability_curve__solution allow=[]
def reliability_curve(probs, labels, n_bins=10):
    """Per-bin mean confidence, frequency of ``y = 1`` and count (M4b-4.4); three ``(n_bins,)`` arrays."""
    ### BEGIN SOLUTION
    probs = np.asarray(probs, dtype=np.float64)
    labels = np.asarray(labels, dtype=np.float64)
    edges = np.linspace(0.0, 1.0, n_bins + 1)
    idx = np.clip(np.searchsorted(edges, probs, side="left") - 1, 0, n_bins - 1)  # (n,)
    counts = np.bincount(idx, minlength=n_bins)  # (B,) int
    confidence = np.full(n_bins, np.nan)
    frequency = np.full(n_bins, np.nan)
    full = counts > 0
    confidence[full] = np.bincount(idx, weights=probs, minlength=n_bins)[full] / counts[full]
    frequency[full] = np.bincount(idx, weights=labels, minlength=n_bins)[full] / counts[full]
    return confidence, frequency, counts
    ### END SOLUTION


# %% reliability_curve__visible points=2
# Visible tests: a small hand-computed case with empty bins and p = 1.0.
report = grading.Report("reliability_curve", points=2)


def _rc_curve(probs, labels, n_bins):
    """Your (confidence, frequency, counts) after checking shapes, counts and the empty bins."""
    out = report.call(reliability_curve, probs, labels, n_bins)
    conf, freq, counts = grading.unpack(out, "reliability_curve",
                                        ("confidence", "frequency", "counts"))
    for name, arr in (("confidence", conf), ("frequency", freq), ("counts", counts)):
        if not isinstance(arr, np.ndarray) or arr.shape != (n_bins,):
            got = arr.shape if isinstance(arr, np.ndarray) else type(arr).__name__
            raise grading.GradingFailure(f"{name} should be an array of shape ({n_bins},); "
                                         f"got {got}")
    counts = counts.astype(np.float64)
    empty = counts == 0
    for name, arr in (("confidence", conf), ("frequency", freq)):
        arr = arr.astype(np.float64)
        if np.isnan(arr[~empty]).any():
            b = int(np.flatnonzero(np.isnan(arr) & ~empty)[0])
            raise grading.GradingFailure(f"{name}[{b}] is NaN, but your counts say bin {b} holds "
                                         f"{counts[b]:g} forecasts")
        if empty.any() and not np.isnan(arr[empty]).all():
            b = int(np.flatnonzero(empty & ~np.isnan(arr))[0])
            raise grading.GradingFailure(f"bin {b} is empty, so {name}[{b}] should be np.nan; "
                                         f"got {arr[b]:.4g}")
    return conf.astype(np.float64), freq.astype(np.float64), counts


def _rc_swapped(conf, freq, c_ref, f_ref, where="the non-empty bins"):
    """A message if confidence and frequency are exactly the other one's right values."""
    if (np.allclose(conf, f_ref, rtol=1e-9, atol=1e-12)
            and np.allclose(freq, c_ref, rtol=1e-9, atol=1e-12)
            and not np.allclose(conf, c_ref, atol=1e-10)):
        return (f"on {where} your confidence is the fraction of y = 1 and your frequency the "
                "mean forecast, exactly: the two are swapped; return (confidence, frequency, "
                "counts) in this order (M4b-4.4)")
    return None


def _rc_compare(mine, probs, labels, n_bins, hint=""):
    """Compare with the reference, counts first (they locate binning mistakes)."""
    conf, freq, counts = mine
    c_ref, f_ref, n_ref = calibration.reliability_curve(probs, labels, n_bins)
    report.require(grading.compare(counts, n_ref, "counts", hint=hint))
    full = n_ref > 0
    report.require(_rc_swapped(conf[full], freq[full], c_ref[full], f_ref[full]))
    report.require(grading.compare(conf[full], c_ref[full], "confidence (non-empty bins)",
                                   atol=1e-10))
    report.require(grading.compare(freq[full], f_ref[full], "frequency (non-empty bins)",
                                   atol=1e-10, hint="frequency[b] = mean of the labels in bin b"))


with report.case("[empty-nan] 4 bins, forecasts (0.1, 0.2, 0.9), labels (0, 1, 1): bins 1, 2 empty"):
    conf, freq, counts = _rc_curve(np.array([0.1, 0.2, 0.9]), np.array([0, 1, 1]), 4)
with report.case("[p-equal-one] 4 bins, forecasts (0.1, 0.2, 0.9, 1.0, 0.95), labels (0, 1, 1, 1, 0)"):
    p, y = np.array([0.1, 0.2, 0.9, 1.0, 0.95]), np.array([0, 1, 1, 1, 0])
    conf, freq, counts = _rc_curve(p, y, 4)
    report.require(grading.compare(counts, [2, 0, 0, 3], "counts",
                                   hint="p = 1.0 belongs to the last bin"))
    report.require(_rc_swapped(conf[[0, 3]], freq[[0, 3]], [0.15, 0.95], [0.5, 2 / 3],
                               where="bins 0 and 3"))
    report.require(grading.compare(conf[[0, 3]], [0.15, 0.95], "confidence of bins 0 and 3"))
    if np.allclose(np.asarray(freq, dtype=float)[[0, 3]], [1 / 5, 2 / 5]):
        raise grading.GradingFailure(
            "your frequencies of bins 0 and 3 are 1/5 and 2/5: the positives of each bin over "
            "all n = 5 forecasts; a bin's frequency is over its own forecasts: 1/2 and 2/3")
    report.require(grading.compare(freq[[0, 3]], [0.5, 2 / 3], "frequency of bins 0 and 3"))
report.score()


# %% reliability_curve__hidden points=8
# Hidden tests: random forecasts, bin edges, empty bins, and consistency with the ECE of exercise 6.
grading.require_attempted(reliability_curve)  # fails until reliability_curve is written
### BEGIN HIDDEN TESTS
report = grading.Report("reliability_curve", points=8)
seeds = grading.seeds("reliability_curve", 6)
for seed, B in zip(seeds, (1, 5, 10), strict=False):
    gen = np.random.default_rng(seed)
    p = gen.random(300) ** 2
    y = (gen.random(300) < p).astype(int)
    with report.case(f"300 random forecasts, {B} bins (seed={seed})"):
        _rc_compare(_rc_curve(p, y, B), p, y, B)
for seed, B in zip(seeds[3:5], (8, 4), strict=True):
    gen = np.random.default_rng(seed)
    p = gen.integers(0, 9, 200) / 8  # forecasts exactly on the edges 0, 1/8, ..., 1
    y = gen.integers(0, 2, 200)
    with report.case(f"forecasts on the bin edges 0, 1/8, ..., 1, {B} bins (seed={seed})"):
        _rc_compare(_rc_curve(p, y, B), p, y, B,
                       hint="bins are right-closed (edges[b], edges[b + 1]]; p = 0 is in bin 0 "
                            "and p = 1 in the last bin")
gen = np.random.default_rng(seeds[5])
p = np.concatenate([0.6 + 0.1 * gen.random(50), np.ones(3), np.zeros(2)])
y = gen.integers(0, 2, 55)
with report.case(f"forecasts in [0.6, 0.7], three at 1 and two at 0: empty bins (seed={seeds[5]})"):
    _rc_compare(_rc_curve(p, y, 10), p, y, 10, hint="p = 1.0 is in the last bin, p = 0 in the first")
with report.case("the counts reproduce the ECE: sum_b counts[b] |conf[b] - freq[b]| / n = ECE"):
    conf, freq, counts = _rc_curve(p, y, 10)
    full = counts > 0
    ece = float(np.sum(counts[full] * np.abs(conf[full] - freq[full])) / len(p))
    report.require(grading.compare(ece, calibration.expected_calibration_error(p, y, 10),
                                   "the ECE computed from your curve", atol=1e-10))
with report.case("the default n_bins is 10; the input arrays are left unchanged"):
    out = report.call(reliability_curve, p, y, check_inputs=True)
    conf, freq, counts = grading.unpack(out, "reliability_curve",
                                        ("confidence", "frequency", "counts"))
    report.require(grading.compare(np.asarray(counts, dtype=np.float64),
                                   calibration.reliability_curve(p, y, 10)[2], "counts"))
report.score()
### END HIDDEN TESTS


# %% [markdown] explain_reliability__intro
# ## Written answer 2 — reading a reliability diagram ★ (about 10 min, 7 points)
#
# A reward model's reliability curve (exercise 7) lies *below* the diagonal for forecasts
# above 0.5 and *above* it below 0.5, while its AUC on held-out pairs is high (0.9). In 3-5
# sentences: what does this say about the model, which of the metrics of exercises 5-8 detect it
# and which do not, and why would it matter when the model's probabilities are used downstream
# (for example to decide which preference queries to ask, or how much to trust a reward)?
#
# *Graded by hand* (a TA reads it in the formgrader): a few sentences, in your own words.
# Write your answer in the next cell, replacing `YOUR ANSWER HERE`.

# %% [markdown] explain_reliability__written points=7
# ### BEGIN SOLUTION
# *Model answer.* The model ranks pairs well (AUC 0.9) but is over-confident: when it says
# 0.9 the annotator agrees less often, and symmetrically below 0.5. Brier score, ECE and the
# reliability curve detect it; AUC (and accuracy) do not, since they depend only on the ranking /
# sign (the calibration-vs-ranking question). Downstream, over-confidence makes disagreement-based
# query selection and any risk-sensitive use of the reward (abstaining, asking a human, KL or
# uncertainty penalties) trust the model where it is wrong; recalibration (temperature scaling on
# held-out pairs) fixes the probabilities without changing the ranking.
#
# **Rubric** (7 points)
#
# * 2 points: over-confident (forecasts more extreme than frequencies), ranking still good.
# * 2 points: Brier/ECE/curve detect it; AUC/accuracy do not, with the reason.
# * 2 points: a concrete downstream consequence (queries, trust, abstention, reward uncertainty).
# * 1 point: a remedy (temperature scaling / recalibration on held-out data).
# ### END SOLUTION

# %% [markdown] preference_auc__intro
# ## Exercise 8 — AUC on held-out preference pairs: `preference_auc` ★★ (about 20 min, 10 points)
#
# Score held-out preference pairs with a reward model: `scores[i]` is the model's
# logit `r(a_i) - r(b_i)` and `labels[i]` is 1 if the annotator preferred `a_i`
# (0 otherwise). The AUC (M4b-4.5) is the probability that a positive example
# (`y = 1`) gets a higher score than a negative one (`y = 0`), **ties counting 1/2**:
#
# `AUC = (1 / (n_1 n_0)) sum_{i: y_i = 1} sum_{j: y_j = 0} ( [s_i > s_j] + 1/2 [s_i = s_j] )`.
#
# It equals the Mann-Whitney statistic `U = R_1 - n_1 (n_1 + 1) / 2` divided by `n_1 n_0`,
# where `R_1` is the sum of the **mid-ranks** (tied scores share their average rank) of the
# positives. The rank form runs in `O(n log n)`; the double sum works as well for the sizes
# graded here.
#
# <details><summary>Hint: mid-ranks</summary>
#
# `scipy.stats.rankdata(scores)` returns the ranks `1..n` with ties averaged (its default
# `method="average"`); sum them over the positives.
#
# </details>
#
# `scores`, `labels` have shape `(n,)` with both classes present; return a float.
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[ties-half]` A tie between a positive and a negative counts 1/2 (not 0, not 1).
# * `[mid-ranks]` In the rank form, tied scores share their average rank (mid-ranks).
#
# </details>
#
# *Allowed:* numpy, `scipy.stats.rankdata`. Everything else in course_lib is switched off while graded.
# *Graded on:* random scores with and without ties, perfect and reversed rankings,
# invariance under increasing transformations, up to 4,000 pairs.


# %% preference_auc__solution allow=[]
def preference_auc(scores, labels):
    """AUC (M4b-4.5): ``P(score of a positive > score of a negative)``, ties 1/2; a float."""
    ### BEGIN SOLUTION
    scores = np.asarray(scores, dtype=np.float64)
    positive = np.asarray(labels) == 1  # (n,)
    n1, n0 = positive.sum(), (~positive).sum()
    ranks = stats.rankdata(scores)  # mid-ranks 1..n, ties averaged
    U = ranks[positive].sum() - n1 * (n1 + 1) / 2
    return float(U / (n1 * n0))
    ### END SOLUTION


# %% preference_auc__visible points=2
# Visible tests: a perfect ranking (AUC = 1), a small case with a tie, 2 positives and 3 negatives, all scores equal (AUC = 1/2).
report = grading.Report("preference_auc", points=2)


def _auc_plus_one_over_n0(auc, expected, labels, scores=None):
    """The message when ``auc`` is the reference's plus 1/n_0 (the rank sum centred with
    n_1 (n_1 - 1) / 2, which adds n_1 to U), when (given the ``scores``) it is the rank
    formula with n_0 where n_1 belongs, or when it is outside [0, 1]; None otherwise."""
    n0 = int((np.asarray(labels) != 1).sum())
    n1 = len(labels) - n0
    if scores is not None and n0 and n1 and n0 != n1:
        R1 = float(stats.rankdata(scores)[np.asarray(labels) == 1].sum())
        if abs(auc - (R1 - n0 * (n0 + 1) / 2) / (n1 * n0)) <= 1e-9:
            return (f"your AUC {auc:.6g} is (R_1 - n_0 (n_0 + 1) / 2) / (n_1 n_0) exactly, with "
                    f"n_0 = {n0} negatives where the n_1 = {n1} positives belong: R_1 is the "
                    "positives' rank sum, so U = R_1 - n_1 (n_1 + 1) / 2 subtracts the smallest "
                    "rank sum n_1 positives can have (M4b-4.5)")
    if n0 and abs(auc - (expected + 1 / n0)) <= 1e-9:
        return (f"your AUC {auc:.6g} is the right one, {expected:.6g}, plus 1/n_0 = 1/{n0} "
                "exactly: U = n_1 too many, as when the rank sum is centred with "
                "n_1 (n_1 - 1) / 2; subtract n_1 (n_1 + 1) / 2, the smallest rank sum n_1 "
                "positives can have (M4b-4.5)")
    if not 0 <= auc <= 1:
        return (f"your AUC is {auc:.6g}, but an AUC is the fraction of positive-negative pairs "
                "ranked right, between 0 and 1: U / (n_1 n_0), with U = R_1 - n_1 (n_1 + 1) / 2 "
                "from the positives' rank sum R_1 (M4b-4.5)")
    return None


with report.case("scores (1, 2, 3, 4), labels (0, 0, 1, 1): AUC = 1"):
    auc = _oe_float(report.call(preference_auc, np.array([1.0, 2, 3, 4]), np.array([0, 0, 1, 1])),
                    "AUC")
    report.require(_auc_plus_one_over_n0(auc, 1.0, np.array([0, 0, 1, 1])))
    report.require(grading.compare(auc, 1.0, "AUC", hint="positives above negatives give AUC = 1"))
with report.case("[ties-half] scores (0.2, 0.5, 0.5, 0.9), labels (0, 1, 0, 1): AUC = (1 + 1/2 + 1 + 1) / 4"):
    auc = _oe_float(report.call(preference_auc, np.array([0.2, 0.5, 0.5, 0.9]),
                                np.array([0, 1, 0, 1])), "AUC")
    report.require(_auc_plus_one_over_n0(auc, 0.875, np.array([0, 1, 0, 1])))
    report.require(grading.compare(auc, 0.875, "AUC", hint="a tie counts 1/2"))
# n_1 = 2, n_0 = 3: n_0 (n_0 + 1) / 2, n_1 (n_1 - 1) / 2 and n_1 (n_1 + 1) / 2 all differ (with
# n_0 = n_1 - 1 the first two are equal, and two different mistakes would give one answer)
with report.case("two positives, three negatives: scores (0.1, 0.4, 0.35, 0.8, 0.2), labels "
                 "(0, 0, 1, 1, 0): AUC = 5/6"):
    s5, y5 = np.array([0.1, 0.4, 0.35, 0.8, 0.2]), np.array([0, 0, 1, 1, 0])
    auc = _oe_float(report.call(preference_auc, s5, y5), "AUC")
    report.require(_auc_plus_one_over_n0(auc, 5 / 6, y5, s5))
    report.require(grading.compare(auc, 5 / 6, "AUC", hint=(
        "5 of the 6 positive-negative pairs are ranked right (0.35 < 0.4 is the one that is not)")))
with report.case("[mid-ranks] all scores equal: AUC = 1/2"):
    auc = _oe_float(report.call(preference_auc, np.zeros(6), np.array([0, 1, 1, 0, 1, 0])), "AUC")
    report.require(_auc_plus_one_over_n0(auc, 0.5, np.array([0, 1, 1, 0, 1, 0])))
    report.require(grading.compare(auc, 0.5, "AUC", hint="every pair is a tie and counts 1/2"))
report.score()


# %% preference_auc__hidden points=8
# Hidden tests: random scores with/without ties vs a pairwise count and Mann-Whitney U, limits, invariance.
grading.require_attempted(preference_auc)  # fails until preference_auc is written
### BEGIN HIDDEN TESTS
report = grading.Report("preference_auc", points=8)
seeds = grading.seeds("preference_auc", 6)
for seed, (n, levels) in zip(seeds, ((300, None), (300, 4), (2000, 7), (4000, None)), strict=False):
    gen = np.random.default_rng(seed)
    z = gen.normal(size=n)
    y = (gen.random(n) < 1 / (1 + np.exp(-2 * z))).astype(int)
    s = z if levels is None else np.round(z * levels / 3)  # rounding makes many ties
    U = stats.mannwhitneyu(s[y == 1], s[y == 0]).statistic
    expected = U / ((y == 1).sum() * (y == 0).sum())
    ties = "no ties" if levels is None else "many ties"
    with report.case(f"{n} held-out pairs, {ties} (seed={seed}): AUC = U / (n_1 n_0)"):
        auc = _oe_float(report.call(preference_auc, s, y), "AUC")
        report.require(_auc_plus_one_over_n0(auc, expected, y, s))
        report.require(grading.compare(
            auc, expected, "AUC", atol=1e-10,
            hint="Count [s_pos > s_neg] + 1/2 [s_pos = s_neg] over all positive-negative pairs "
                 "(mid-ranks handle the ties)."))
gen = np.random.default_rng(seeds[4])
s = gen.normal(size=200)
y = (s > 0.3).astype(int)
with report.case("a perfect ranking gives 1 and the reversed ranking 0"):
    auc = _oe_float(report.call(preference_auc, s, y), "AUC")
    rev = _oe_float(report.call(preference_auc, -s, y), "AUC")
    report.require(grading.compare(np.array([auc, rev]), np.array([1.0, 0.0]),
                                   "AUC of (perfect, reversed) scores",
                                   hint="AUC is the chance that a POSITIVE scores higher"))
gen = np.random.default_rng(seeds[5])
s = np.round(gen.normal(size=500), 1)
y = gen.integers(0, 2, 500)
with report.case("invariant under increasing maps (logits vs probabilities); labels as booleans"):
    a = _oe_float(report.call(preference_auc, s, y), "AUC")
    b = _oe_float(report.call(preference_auc, 1 / (1 + np.exp(-3 * s)), y.astype(bool)), "AUC")
    expected = calibration.preference_auc(s, y)
    report.require(grading.compare(np.array([a, b]), np.array([expected, expected]),
                                   "AUC of (logits, sigmoid(3 logits))"))
with report.case("the input arrays are left unchanged"):
    report.call(preference_auc, s, y, check_inputs=True)
report.score()
### END HIDDEN TESTS


# %% [markdown] q_calibration__intro
# ## Question 2 — calibration vs ranking ★ (about 5 min, 2 points)
#
# A Bradley-Terry reward model predicts `p_i = sigmoid(z_i)` with logits
# `z_i = r(a_i) - r(b_i)` on held-out preference pairs. You multiply every logit by
# 3 (the same model, three times as confident). Which statement is true?
#
# * **a)** Every metric of section 4 changes, because every predicted probability changes.
# * **b)** The AUC and the accuracy stay the same; the Brier score, the ECE and the log-loss
#   can change.
# * **c)** The ECE stays the same, because it depends only on how the pairs are ranked;
#   the AUC changes, because the scores of the pairs change.
# * **d)** Nothing changes: a reward model is only defined up to a positive scale.
#
# Set `answer_calibration` to the letter of your choice, e.g. `answer_calibration = "a"`.


# %% q_calibration__answer
# Replace the next line by answer_calibration = "<letter>", one of "a", "b", "c", "d".
### BEGIN SOLUTION
answer_calibration = "b"
### END SOLUTION


# %% q_calibration__hidden points=2
# Hidden test: the answer to question 2; every wrong option explains why it is wrong.
grading.require_attempted(answer_calibration)  # fails until answer_calibration is written
### BEGIN HIDDEN TESTS
_why_not = {
    "a": (
        "a) is wrong: z -> 3 z is strictly increasing and keeps the sign of every logit, so the "
        "order of the pairs (hence the AUC) and which side is predicted to win (hence the "
        "accuracy) do not change. Only the metrics that read the probabilities themselves "
        "(Brier, ECE, log-loss) do."
    ),
    "c": (
        "c) is wrong the other way round: the AUC depends only on the ranking of the scores, which "
        "an increasing map keeps. The ECE compares the probabilities with the observed frequencies; "
        "making the model three times as confident typically makes it over-confident, and the "
        "ECE grows."
    ),
    "d": (
        "d) is wrong: the Bradley-Terry probability sigmoid(r(a) - r(b)) fixes the scale of r (only "
        "adding a constant leaves it unchanged). Scaling r changes the predicted probabilities and "
        "so the calibration metrics; only the ranking metrics (AUC, accuracy) are scale-free."
    ),
}
grading.multiple_choice(
    "q_calibration", "answer_calibration", answer_calibration, _why_not, points=2, title="Question 2 (calibration)"
)
### END HIDDEN TESTS
