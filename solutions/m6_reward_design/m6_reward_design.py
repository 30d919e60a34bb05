# ---
# jupyter:
#   kernelspec: {display_name: Python 3, language: python, name: python3}
#   jupytext: {formats: "py:percent"}
#   course_kit:
#     # Each exercise declared once, in the order of the intro table (docs/conventions.md,
#     # "Declaring an exercise"): `course-kit build` writes the exercise headers, the intro
#     # table, the points of the graded cells and the instructor notes' points from it.
#     exercises: |
#       exercise                 | title                                   | lecture                      | stars | minutes | points | part
#       option_model             | the multi-time model of an option       | (M6-1.2), (M6-1.3), (M6-1.4) | ★★    | 25      | 4 + 10 |
#       smdp_value_iteration     | planning with options                   | (M6-1.5)                     | ★★    | 20      | 3 + 9  |
#       q_options                | what options change                     | —                            | ★     | 5       | 3      |
#       optimal_internal_reward  | the designer's search                   | (M6-3.1), (M6-3.2)           | ★     | 15      | 2 + 6  |
#       design_side              | reward design from the designer's side  | (M6-3.1)                     | ★★    | 10      | 10     |
#       q_bait                   | why punish the bait                     | —                            | ★     | 5       | 3      |
#       pgrd_gradient            | the gradient through the planner        | (M6-4.1)-(M6-4.4)            | ★★★   | 40      | 4 + 16 |
#       ellipsoid_repeated_irl   | learning a person's reward across tasks | (M6-5.4)-(M6-5.8)            | ★★★   | 35      | 4 + 14 |
#       in_consistent_reward_set | which rewards explain a policy          | (M6-5.1), (M6-5.2)           | ★★    | 20      | 3 + 9  |
# ---

# %% [markdown] assignment__intro
# # Assignment M6 — options, optimal rewards, PGRD and repeated IRL
#
# *Reward and Constraint Learning: Foundations for Human-AI Alignment*, advanced lecture M6.
#
# Where do rewards come from? You will compute the exact model of an option and plan with
# options, search for the internal reward that serves a designer best when the agent is
# bounded, differentiate a planning agent's policy with respect to its reward (the heart
# of PGRD), learn a person's hidden reward across tasks with the ellipsoid algorithm, and
# test which rewards a demonstration is consistent with.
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
# * **Don't import the answer.** While an exercise is graded, only the `course_lib`
#   helpers its header allows work; a function that calls anything else in
#   `course_lib` gets 0 points for that exercise.
# * Warnings or messages your code prints never cost points.
# * Randomness: the functions here are deterministic; seeds are given where they matter.
# * Array conventions (the same in the lectures and in `course_lib`):
#   `P[s, a, s']` of shape `(S, A, S)`, `R[s, a]` `(S, A)` (or a state reward `(S,)`),
#   `pi[s, a]` `(S, A)` with rows summing to one, `phi[s, a, k]` `(S, A, K)`, all `float64`.
#   Options: `beta[s]` `(S,)` is the probability of stopping in the state `s` just reached.
# * Equation numbers such as (M6-1.4) refer to the M6 lecture notebook
#   (`lectures/m6_continual_learning.ipynb`, listed in `docs/m6_continual_learning_equations.md`).
#
# | # | function | lecture | difficulty | time | points |
# |---|---|---|---|---|---|
# | 1 | `option_model` | (M6-1.2), (M6-1.3), (M6-1.4) | ★★ | 25 min | 14 |
# | 2 | `smdp_value_iteration` | (M6-1.5) | ★★ | 20 min | 12 |
# | Q1 | what options change | — | ★ | 5 min | 3 |
# | 3 | `optimal_internal_reward` | (M6-3.1), (M6-3.2) | ★ | 15 min | 8 |
# | W1 | reward design from the designer's side (written) | (M6-3.1) | ★★ | 10 min | 10 |
# | Q2 | why punish the bait | — | ★ | 5 min | 3 |
# | 4 | `pgrd_gradient` | (M6-4.1)-(M6-4.4) | ★★★ | 40 min | 20 |
# | 5 | `ellipsoid_repeated_irl` | (M6-5.4)-(M6-5.8) | ★★★ | 35 min | 18 |
# | 6 | `in_consistent_reward_set` | (M6-5.1), (M6-5.2) | ★★ | 20 min | 12 |
#
# The whole notebook runs in well under a minute; if one of your functions takes longer
# than a few seconds on these small problems, something loops too often.

# %% assignment__setup
# Setup: libraries and the course library (run this cell first).
import numpy as np

from course_lib import grading, mdp, optimal_reward, options, pgrd, repeated_irl
from course_lib.envs import fish_bait, four_rooms

# %% [markdown] option_model__intro
# ## Exercise 1 — the multi-time model of an option: `option_model` ★★ (about 25 min, 14 points)
#
# An option `(I, pi, beta)` started in `s` follows `pi`; after every step it stops in the
# state `s'` it has just reached with probability `beta[s']` (M6-1.1). Its model (M6-1.2), (M6-1.3) is
#
# * `R_o[s]` = expected discounted reward until it stops, `r_1 + gamma r_2 + ... + gamma^(k-1) r_k`;
# * `P_o[s, s']` = `sum_k gamma^k Pr(the option stops after k steps in s')`.
#
# After one step to `s'`, the option stops (weight `beta[s']`) or carries on from `s'`
# (weight `1 - beta[s']`), and then its model from `s'` applies again. So `R_o` and `P_o` each
# satisfy a linear Bellman-like equation in itself (M6-1.4), written with the option's
# one-step quantities `P_pi[s, s'] = sum_a pi[s, a] P[s, a, s']` and
# `r_pi[s] = sum_a pi[s, a] R[s, a]`.
#
# `R` is always a reward of states and actions, shape `(S, A)` (a reward of states only is
# passed as `(S, A)` with equal columns; you need not accept shape `(S,)`). Return `(R_o, P_o)`
# of shapes `(S,)` and `(S, S)`, computed **exactly** by solving these linear systems (no
# sampling, no iteration; the tests allow an error of `1e-7` in `R_o` and `1e-8` in `P_o`).
# Compute the model for every state (as if the option were started there); the initiation
# set does not enter.
#
# <details><summary>Hint: the two linear systems (M6-1.4)</summary>
#
# With `M = gamma P_pi diag(1 - beta)` `(S, S)` (carry on from `s'`):
# `R_o = r_pi + M R_o` and `P_o = gamma P_pi diag(beta) + M P_o`. Both are
# `np.linalg.solve(np.eye(S) - M, ...)`, the second with a matrix right-hand side;
# `P_pi * beta[None, :]` is `P_pi diag(beta)`, and `mdp.policy_transitions(P, pi)` gives `P_pi`.
#
# </details>
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[discount]` The discount is *inside* the model: every step multiplies by `gamma`, also
#   the steps while the option carries on.
# * `[beta-next-state]` `beta` belongs to the state just **reached**, `s'` (a column of
#   `P_pi`), not to the state the step started from.
# * `[r-pi]` Weight the reward by the option's own policy, `r_pi[s] = sum_a pi[s, a] R[s, a]`.
#
# </details>
#
# *Allowed:* numpy, `mdp.policy_transitions`. Everything else in course_lib is
# switched off while graded. *Graded on:* hand-made chains, both Bellman equations on
# random MDPs and options, row sums of `P_o` at most `gamma`, and agreement with the reference.


# %% option_model__solution allow=[mdp.policy_transitions]
def option_model(P, R, gamma, pi, beta):
    """Multi-time model (M6-1.2)-(M6-1.4) of the option ``(pi, beta)``: ``R_o`` (S,) and ``P_o`` (S, S)."""
    ### BEGIN SOLUTION
    S = P.shape[0]
    P_pi = np.einsum("sa,sat->st", pi, P)  # (S, S)
    r_pi = (pi * R).sum(axis=1)  # (S,)
    M = gamma * P_pi * (1.0 - beta)[None, :]  # (S, S): carry on from s'
    lhs = np.eye(S) - M
    R_o = np.linalg.solve(lhs, r_pi)
    P_o = np.linalg.solve(lhs, gamma * P_pi * beta[None, :])
    return R_o, P_o
    ### END SOLUTION


# %% option_model__visible points=4
# Visible tests: a three-state chain, action-dependent rewards, the Bellman equations on a random MDP.
report = grading.Report("option_model", points=4)


def _chain(gamma=0.9):
    """0 -> 1 -> 2 (absorbing), one action; reward 1 in states 0 and 1; stop on reaching 2."""
    P = np.zeros((3, 1, 3))
    P[0, 0, 1] = P[1, 0, 2] = P[2, 0, 2] = 1.0
    return P, np.array([[1.0], [1.0], [0.0]]), np.ones((3, 1)), np.array([0.0, 0.0, 1.0])


def _om_outputs(out, S):
    R_o, P_o = grading.unpack(out, "option_model", ("R_o", "P_o"))
    report.require(grading.array_message(R_o, "R_o", (S,)))
    report.require(grading.array_message(P_o, "P_o", (S, S)))
    return R_o, P_o


_P, _R, _pi, _beta = _chain()
with report.case("[discount] chain 0 -> 1 -> 2, stop on reaching 2, gamma = 0.9: from state 0"):
    R_o, P_o = _om_outputs(report.call(option_model, _P, _R, 0.9, _pi, _beta), 3)
    report.require(grading.compare(R_o[0], 1 + 0.9, "R_o[0]", hint=(
        "two steps of reward 1: 1 + gamma * 1; the second step is discounted even though the "
        "option is still running")))
    report.require(grading.compare(P_o[0], [0.0, 0.0, 0.9**2], "P_o[0]", hint=(
        "the option stops after 2 steps in state 2: gamma^2")))
with report.case("[beta-next-state] the same chain: the option stops in state 2 *on arrival*"):
    R_o, P_o = _om_outputs(report.call(option_model, _P, _R, 0.9, _pi, _beta), 3)
    report.require(grading.compare(P_o[1], [0.0, 0.0, 0.9], "P_o[1]", hint=(
        "from state 1 one step reaches state 2, where beta = 1: it stops there, weight gamma^1; "
        "beta[s'] is the stopping probability of the state reached")))
_P2 = np.zeros((2, 2, 2))
_P2[:, :, 1] = 1.0  # both actions lead to state 1
_R2 = np.array([[0.0, 5.0], [0.0, 0.0]])
with report.case("[r-pi] two actions with rewards 0 and 5 in state 0; the option always takes action 1"):
    R_o, P_o = _om_outputs(report.call(option_model, _P2, _R2, 0.5, np.array([[0.0, 1.0]] * 2),
                                       np.array([1.0, 1.0])), 2)
    report.require(grading.compare(R_o, [5.0, 0.0], "R_o", hint=(
        "r_pi[s] = sum_a pi[s, a] R[s, a]: the option's policy picks the reward")))
_M = grading.random_mdp(3, 5, 2, 0.8)
_pi_r = grading.random_policy(4, 5, 2)
_beta_r = np.array([0.2, 0.9, 0.5, 0.0, 1.0])
with report.case(f"{_M.name}, gamma=0.8, a random option: both Bellman equations (M6-1.4)"):
    R_o, P_o = _om_outputs(report.call(option_model, _M.P, _M.R, 0.8, _pi_r, _beta_r), 5)
    _Ppi = mdp.policy_transitions(_M.P, _pi_r)
    _M_cont = 0.8 * _Ppi * (1 - _beta_r)[None, :]
    report.require(grading.compare(R_o, (_pi_r * _M.R).sum(1) + _M_cont @ R_o,
                                   "r_pi + gamma P_pi diag(1 - beta) R_o", atol=1e-8))
    report.require(grading.compare(P_o, 0.8 * _Ppi * _beta_r + _M_cont @ P_o,
                                   "gamma P_pi diag(beta) + gamma P_pi diag(1 - beta) P_o", atol=1e-8))
report.score()


# %% option_model__hidden points=10
# Hidden tests: random MDPs and options (gamma 0 to 0.99), hallway options, against the reference.
grading.require_attempted(option_model)  # fails until option_model is written
### BEGIN HIDDEN TESTS
report = grading.Report("option_model", points=10)


def _ref_option_model(P, R, gamma, pi, beta):
    S = P.shape[0]
    return options.option_model(P, R, gamma, options.Option(np.ones(S, bool), pi, beta))


for seed, gamma in grading.cases("option_model", gammas=(0.0, 0.5, 0.9, 0.99)):
    M = grading.random_mdp(seed, 6, 3, gamma)
    rng = np.random.default_rng(seed)
    pi = rng.dirichlet(np.ones(3), size=6)
    beta = rng.uniform(0, 1, size=6)
    beta[rng.integers(6)] = 0.0
    R_ref, P_ref = _ref_option_model(M.P, M.R, gamma, pi, beta)
    with report.case(f"{M.name}, gamma={gamma}, a random option (seed={seed})"):
        R_o, P_o = _om_outputs(report.call(option_model, M.P, M.R, gamma, pi, beta,
                                           check_inputs=True), 6)
        if P_o.min() < -1e-10 or P_o.sum(axis=1).max() > gamma + 1e-9:
            raise grading.GradingFailure(
                f"rows of P_o must be non-negative and sum to at most gamma = {gamma} (the "
                f"discounted stopping mass); largest row sum {P_o.sum(axis=1).max():.6g}")
        report.require(grading.compare(R_o, R_ref, "R_o", atol=1e-7))
        report.require(grading.compare(P_o, P_ref, "P_o", atol=1e-8))
_world = four_rooms.four_rooms(slip=0.1, gamma=0.9)
_hall = four_rooms.hallway_options(_world)
for k in (0, 5):
    o = _hall[k]
    R_ref, P_ref = options.option_model(_world.mdp.dense_P(), _world.mdp.R, 0.9, o)
    with report.case(f"four rooms, hallway option '{o.name}', slip 0.1, gamma=0.9"):
        R_o, P_o = _om_outputs(report.call(option_model, _world.mdp.dense_P(), _world.mdp.R, 0.9,
                                           np.array(o.pi), np.array(o.beta)), 121)
        report.require(grading.compare(R_o, R_ref, "R_o", atol=1e-7))
        report.require(grading.compare(P_o, P_ref, "P_o", atol=1e-8))
M = grading.random_mdp(grading.seeds("option_model", 6)[-1], 4, 2, 0.9)
with report.case("one-step option (beta = 1 everywhere, pi = action 0): R_o = R[:, 0], P_o = gamma P[:, 0]"):
    R_o, P_o = _om_outputs(report.call(option_model, M.P, M.R, 0.9, np.eye(2)[[0, 0, 0, 0]],
                                       np.ones(4)), 4)
    report.require(grading.compare(R_o, M.R[:, 0], "R_o"))
    report.require(grading.compare(P_o, 0.9 * M.P[:, 0], "P_o"))
report.score()
### END HIDDEN TESTS


# %% [markdown] smdp_value_iteration__intro
# ## Exercise 2 — planning with options: `smdp_value_iteration` ★★ (about 20 min, 12 points)
#
# Given `O` options as arrays `pis` `(O, S, A)`, `betas` `(O, S)` and initiation sets
# `I_O` `(O, S)` (bool), compute each option's model with **your** `option_model` and run
# SMDP value iteration (M6-1.5) from `V = 0`:
#
# `V(s) <- max over options o with I_O[o, s] of  R_o[s] + sum_s' P_o[s, s'] V(s')`.
#
# Stop after the first sweep whose largest change `delta` satisfies
# `gamma * delta <= tol * (1 - gamma)` (rows of `P_o` sum to at most `gamma`, so this guarantees
# `||V - V*|| <= tol`; do not divide by `gamma`: at `gamma = 0` the first backup is exact and the
# rule stops there). Return `V` `(S,)` and `choice` `(S,)` (int), the index of a best option
# that may start in each state, computed from the final `V` (lowest index on ties). An option
# that may not start in `s` takes no part in the max there, whatever its value (its value is not
# 0: it does not exist in `s`). Every state has at least one option that may start there
# (`I_O.any(axis=0)` is all True); you need not handle a state where none may. The tests check
# `V` to `1e-6`.
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[extra-gamma]` The discounting is already inside `P_o`: the backup is `R_o + P_o V`, with no
#   extra factor `gamma`.
# * `[own-discount]` Do not replace an option's own discounting by one factor `gamma`: a 3-step
#   option's future is worth `gamma^3`, not `gamma`.
# * `[initiation]` An option may only be chosen where its initiation set allows.
#
# </details>
#
# *Allowed:* numpy, `mdp.policy_transitions` (through your `option_model`). Everything else in
# course_lib is switched off while graded (also `mdp.value_iteration`). *Graded on:*
# one-step options reproduce value iteration, adding hallway options keeps `V*`, the SMDP
# Bellman equation at your `V`, `choice` is greedy and allowed; your `option_model` is
# replaced by the reference while graded.


# %% smdp_value_iteration__solution allow=[mdp.policy_transitions]
def smdp_value_iteration(P, R, gamma, pis, betas, I_O, tol=1e-8):
    """SMDP value iteration (M6-1.5) over options; returns ``V`` (S,) and ``choice`` (S,) int."""
    ### BEGIN SOLUTION
    O, S = I_O.shape
    models = [option_model(P, R, gamma, pis[o], betas[o]) for o in range(O)]
    R_O = np.stack([m[0] for m in models])  # (O, S)
    P_O = np.stack([m[1] for m in models])  # (O, S, S)
    threshold = tol * (1 - gamma) / gamma if gamma > 0 else np.inf
    V = np.zeros(S)
    while True:
        Q = np.where(I_O, R_O + P_O @ V, -np.inf)  # (O, S)
        V_new = Q.max(axis=0)
        delta = np.abs(V_new - V).max()
        V = V_new
        if delta <= threshold:
            break
    Q = np.where(I_O, R_O + P_O @ V, -np.inf)
    return V, Q.argmax(axis=0)
    ### END SOLUTION


# %% smdp_value_iteration__visible points=3
# Visible tests: one-step options are value iteration; a 3-step option; an initiation set.
report = grading.Report("smdp_value_iteration", points=3)
def _ref_om(P, R, gamma, pi, beta):
    """The reference multi-time model (your option_model is replaced by it while graded)."""
    S = P.shape[0]
    return options.option_model(P, R, gamma, options.Option(np.ones(S, bool), pi, beta))


_stages = {"option_model": _ref_om}


def _smdp_stopped(P, R, gamma, pis, betas, I_O, V):
    """Evidence that V is SMDP value iteration (M6-1.5) from V = 0 stopped too early (a residual
    above 2e-6 = (1 + gamma) 1e-6: never fails a V within 1e-6 of the fixed point)."""
    O, S = I_O.shape
    R_O, P_O, _ = options.option_models(
        P, R, gamma, [options.Option(np.ones(S, bool), pis[o], betas[o]) for o in range(O)])
    return grading.stopped_early_message(
        lambda v: options.smdp_backup(R_O, P_O, I_O, v).max(axis=1), V, 1e-8, atol=2e-6)


def _primitive_arrays(S, A):
    pis = np.stack([np.tile(np.eye(A)[a], (S, 1)) for a in range(A)])  # (A, S, A)
    return pis, np.ones((A, S)), np.ones((A, S), bool)


def _smdp_outputs(out, S, O):
    V, choice = grading.unpack(out, "smdp_value_iteration", ("V", "choice"))
    report.require(grading.array_message(V, "V", (S,)))
    report.require(grading.array_message(np.asarray(choice), "choice", (S,)))
    choice = np.asarray(choice)
    if not np.issubdtype(choice.dtype, np.integer) or choice.min() < 0 or choice.max() >= O:
        raise grading.GradingFailure(f"choice must hold option indices in [0, {O}); got {choice}")
    return V, choice


_M = grading.random_mdp(7, 5, 3, 0.9)
_V_vi, _pi_vi = mdp.value_iteration(_M.P, _M.R, 0.9, tol=1e-10)
with report.case(f"[extra-gamma] {_M.name}, gamma=0.9, one-step options only: value iteration"):
    V, choice = _smdp_outputs(report.call(smdp_value_iteration, _M.P, _M.R, 0.9,
                                          *_primitive_arrays(5, 3), substitute=_stages), 5, 3)
    report.require(_smdp_stopped(_M.P, _M.R, 0.9, *_primitive_arrays(5, 3), V))
    report.require(grading.compare(V, _V_vi, "V", atol=1e-6, hint=(
        "with one-step options P_o = gamma P(.|., a): the backup R_o + P_o V is exactly value "
        "iteration; an extra gamma would discount twice")))
    report.require(grading.compare(choice, _pi_vi.argmax(axis=1), "choice"))
# a chain 0 -> 1 -> 2 -> 3 -> 4 (goal, absorbing); a "dash" option runs 3 steps from state 0
_Pc = np.zeros((5, 2, 5))
for _s in range(4):
    _Pc[_s, 0, _s + 1] = 1.0  # action 0: forward
    _Pc[_s, 1, _s] = 1.0  # action 1: stay
_Pc[4, :, 4] = 1.0
_Rc = np.zeros((5, 2))
_Rc[3, 0] = 1.0  # entering the goal pays 1
_pis_c = np.stack([np.tile([1.0, 0.0], (5, 1)), np.tile([0.0, 1.0], (5, 1)),
                   np.tile([1.0, 0.0], (5, 1))])
_betas_c = np.stack([np.ones(5), np.ones(5), np.array([1.0, 0.0, 0.0, 1.0, 1.0])])
_I_c = np.stack([np.ones(5, bool), np.ones(5, bool), np.array([True, False, False, False, False])])
with report.case("[own-discount] chain of 5 states, gamma=0.5: a 3-step dash option from state 0"):
    V, choice = _smdp_outputs(report.call(smdp_value_iteration, _Pc, _Rc, 0.5, _pis_c, _betas_c,
                                          _I_c, substitute=_stages), 5, 3)
    report.require(grading.compare(V, [0.125, 0.25, 0.5, 1.0, 0.0], "V", atol=1e-6, hint=(
        "from state 0 the goal is 4 steps away: 0.5^3 * 1; the dash's model already discounts "
        "its 3 steps by gamma^3")))
_I_block = np.stack([np.ones(5, bool), np.ones(5, bool), np.zeros(5, bool)])
_I_block[0, 0] = False  # in state 0 only "stay" may start: V(0) = 0
_I_block[2, 1] = True  # the dash may start only in state 1
with report.case("[initiation] the same chain; in state 0 only 'stay' may start, the dash only in state 1"):
    V, choice = _smdp_outputs(report.call(smdp_value_iteration, _Pc, _Rc, 0.5, _pis_c, _betas_c,
                                          _I_block, substitute=_stages), 5, 3)
    if np.any(~_I_block[choice, np.arange(5)]):
        s = int(np.flatnonzero(~_I_block[choice, np.arange(5)])[0])
        raise grading.GradingFailure(
            f"choice[{s}] = {choice[s]}, but option {choice[s]} cannot start in state {s}: "
            "take the max only over the options whose initiation set contains s")
    report.require(grading.compare(V, [0.0, 0.25, 0.5, 1.0, 0.0], "V", atol=1e-6, hint=(
        "in state 0 only 'stay' is allowed, which never reaches the goal: V(0) = 0")))
_M0 = grading.random_mdp(11, 4, 2, 0.0)
with report.case(f"{_M0.name}, gamma = 0, one-step options: the first backup is exact, V = max_a R"):
    V, choice = _smdp_outputs(report.call(smdp_value_iteration, _M0.P, _M0.R, 0.0,
                                          *_primitive_arrays(4, 2), substitute=_stages), 4, 2)
    report.require(grading.compare(V, _M0.R.max(axis=1), "V", atol=1e-6))
    report.require(grading.compare(choice, _M0.R.argmax(axis=1), "choice"))
report.score()


# %% smdp_value_iteration__hidden points=9
# Hidden tests: random MDPs with primitives + random options (V* unchanged), four rooms, gamma = 0.
grading.require_attempted(smdp_value_iteration)  # fails until smdp_value_iteration is written
### BEGIN HIDDEN TESTS
report = grading.Report("smdp_value_iteration", points=9)
# _primitive_arrays, _smdp_outputs, _smdp_stopped, _stages: defined in the visible cell above


def _check_smdp(label, P, R, gamma, pis, betas, I_O, V_target=None):
    O, S = I_O.shape
    R_O, P_O, _ = options.option_models(
        P, R, gamma, [options.Option(np.ones(S, bool), pis[o], betas[o]) for o in range(O)])
    ref = options.smdp_value_iteration(R_O, P_O, I_O, tol=1e-10)
    with report.case(label):
        V, choice = _smdp_outputs(report.call(smdp_value_iteration, P, R, gamma, pis, betas, I_O,
                                              substitute=_stages, check_inputs=True), S, O)
        report.require(_smdp_stopped(P, R, gamma, pis, betas, I_O, V))
        report.require(grading.compare(V, ref.V if V_target is None else V_target, "V",
                                       atol=1e-6))
        Q = options.smdp_backup(R_O, P_O, I_O, V)  # (S, O)
        residual = np.abs(Q.max(axis=1) - V).max()
        if residual > 1e-6:
            raise grading.GradingFailure(
                f"your V is not a fixed point of the SMDP backup (M6-1.5): largest residual {residual:.3g}")
        taken = Q[np.arange(S), choice]
        if np.any(taken < Q.max(axis=1) - 1e-6):
            s = int(np.argmax(Q.max(axis=1) - taken))
            raise grading.GradingFailure(
                f"choice[{s}] = {choice[s]} is not a best option in state {s} "
                f"(its value {taken[s]:.6g} < {Q[s].max():.6g}) or may not start there")


for seed, gamma in grading.cases("smdp_value_iteration", gammas=(0.5, 0.9, 0.99)):
    M = grading.random_mdp(seed, 6, 3, gamma)
    rng = np.random.default_rng(seed)
    pis_p, betas_p, I_p = _primitive_arrays(6, 3)
    extra = np.eye(3)[rng.integers(3, size=(2, 6))]  # (2, S, A) deterministic options
    pis = np.concatenate([pis_p, extra])
    betas = np.concatenate([betas_p, rng.uniform(0.2, 1, size=(2, 6))])
    I_O = np.concatenate([I_p, rng.random((2, 6)) < 0.6])
    V_star, _ = mdp.value_iteration(M.P, M.R, gamma, tol=1e-10)
    _check_smdp(f"{M.name}, gamma={gamma}, primitives + 2 random options: V = V* (seed={seed})",
                M.P, M.R, gamma, pis, betas, I_O, V_target=V_star)
M = grading.random_mdp(grading.seeds("smdp_value_iteration", 4)[-1], 5, 2, 0.0)
_check_smdp(f"{M.name}, gamma=0: one backup, V = max_a R", M.P, M.R, 0.0,
            *_primitive_arrays(5, 2), V_target=M.R.max(axis=1))
_world = four_rooms.four_rooms(goal=(3, 8), slip=0.1, gamma=0.9)
_hall = four_rooms.hallway_options(_world)
pis_p, betas_p, I_p = _primitive_arrays(121, 4)
_check_smdp("four rooms (goal (3, 8)), primitives + 8 hallway options, gamma=0.9",
            _world.mdp.dense_P(), _world.mdp.R, 0.9,
            np.concatenate([pis_p, np.stack([o.pi for o in _hall])]),
            np.concatenate([betas_p, np.stack([o.beta for o in _hall])]),
            np.concatenate([I_p, np.stack([o.I for o in _hall])]))
_check_smdp("the 5-state chain with the dash option everywhere it can start, gamma=0.8",
            _Pc, _Rc, 0.8, _pis_c, _betas_c, _I_c)
_check_smdp("the 5-state chain, gamma=0.8: in state 0 only 'stay' may start, the dash only in "
            "state 1", _Pc, _Rc, 0.8, _pis_c, _betas_c, _I_block)
_Rneg = np.full((5, 2), -1.0)
_Rneg[4] = 0.0  # every step costs 1 until the goal is reached
_check_smdp("the chain with a cost of 1 per step, gamma=0.5: in state 0 only 'stay' may start, "
            "so V(0) = -2 < 0", _Pc, _Rneg, 0.5, _pis_c, _betas_c, _I_block)
# stage-wise blame (no points): does the exercise also work with your own option_model?
try:
    _V_own, _ = report.call(smdp_value_iteration, _Pc, _Rc, 0.5, _pis_c, _betas_c, _I_c)
    _own_ok = np.allclose(np.asarray(_V_own, dtype=float), [0.125, 0.25, 0.5, 1.0, 0.0], atol=1e-6)
except (grading.GradingFailure, TypeError, ValueError):
    _own_ok = False
if not _own_ok:
    report.notes.append("with your own option_model the dash chain's values come out wrong: "
                        "exercise 1 is the stage to check (no points lost here)")
report.score()
### END HIDDEN TESTS


# %% [markdown] q_options__intro
# ## Question 1 — what options change ★ (about 5 min, 3 points)
#
# In the four-rooms world you plan once with the four primitive actions and once with the
# primitive actions **plus** the eight hallway options (exact models, SMDP value iteration
# from `V = 0`). Which statement is true?
#
# * **a)** With the options the optimal values are higher, because a hallway option moves
#   several cells per decision and so reaches the goal in fewer discounted steps.
# * **b)** With the options each backup costs the same as before, so planning is cheaper in
#   every respect, and adding more options can only speed it up further.
# * **c)** The optimal values are the same, but fewer backups bring `V` close to them,
#   because one backup can carry value across a whole room through an option.
# * **d)** The optimal values are lower, because the hallway options cannot reach a goal in
#   the middle of a room, and the max now also ranges over these weaker choices.
#
# Set `answer_options` to the letter of your choice, e.g. `answer_options = "a"`.


# %% q_options__answer
# Replace the next line by answer_options = "<letter>", one of "a", "b", "c", "d".
### BEGIN SOLUTION
answer_options = "c"
### END SOLUTION


# %% q_options__hidden points=3
# Hidden test: the answer to question 1; every wrong option explains why it is wrong.
grading.require_attempted(answer_options)  # fails until answer_options is written
### BEGIN HIDDEN TESTS
_why_not = {
    "a": (
        "a) is wrong: an option's value is the value of some (non-Markov) policy of primitive "
        "actions, and its model discounts every one of its steps (P_o carries gamma^k), so it "
        "can never beat V*. Moving several cells per decision saves decisions, not discounting."
    ),
    "b": (
        "b) is wrong: a backup over 12 options costs more than over 4 actions (each option has a "
        "dense (S, S) model), and computing the models costs linear solves. Fewer backups pay "
        "off only when the options are reused; badly chosen options add cost without helping."
    ),
    "d": (
        "d) is wrong: the primitive actions are still available and the max includes them, so "
        "the optimum cannot get worse; that would happen only when planning with the options "
        "alone, without the primitives."
    ),
}
grading.multiple_choice(
    "q_options", "answer_options", answer_options, _why_not, points=3, title="Question 1 (options)"
)
### END HIDDEN TESTS


# %% [markdown] optimal_internal_reward__intro
# ## Exercise 3 — the designer's search: `optimal_internal_reward` ★ (about 15 min, 8 points)
#
# The optimal reward problem (M6-3.1): the designer scores an internal reward by the
# **objective utility** `U_O` of the behaviour it produces in the bounded agent, not by the
# agent's own reward. You are given the agent as a function: `agent(w, seed)` runs one
# seeded lifetime of the Q-learner of the fish-or-bait world with the hunger-feature reward
# `w` (3,) (M6-3.2) and returns the hunger level after every step, an int array `h` of shape
# `(n_steps,)` with values 0 (just ate a fish), 1 (just ate a bait), 2 (hungry). The
# objective utility of that lifetime is `U_O = sum_t w_objective[h[t]]` (1 per fish, 0.04
# per bait for `w_objective = (1, 0.04, 0)`).
#
# For every row `grid[g]` `(G, 3)`, average `U_O` over the lifetimes `agent(grid[g], seed)`
# for `seed in seeds` (**the same seeds for every candidate**). Do the same for
# `w_objective` itself. Return
#
# * `best`: the index `g` of the best candidate (lowest index on ties), an int;
# * `mean_utility`: `(G,)` the mean objective utility of every candidate;
# * `objective_utility`: a float, the mean objective utility of `w_objective` itself.
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[objective-utility]` Score every candidate by the designer's `w_objective`, never by its own
#   weights `w` (the agent's internal utility is not what the designer wants).
# * `[seeds]` Use exactly the given `seeds`, the same for every candidate, and average over them.
#
# </details>
#
# *Allowed:* numpy. Everything else in course_lib is switched off while graded. *Graded on:*
# the utilities against the reference's on a seeded fish-or-bait search, the winner differs from
# the objective reward and earns more objective utility.


# %% optimal_internal_reward__solution allow=[]
def optimal_internal_reward(agent, grid, w_objective, seeds):
    """Grid search (M6-3.1) by mean objective utility; returns ``(best, mean_utility, objective_utility)``."""
    ### BEGIN SOLUTION
    w_objective = np.asarray(w_objective, dtype=float)

    def score(w):
        return float(np.mean([w_objective[agent(w, s)].sum() for s in seeds]))

    mean_utility = np.array([score(w) for w in grid])
    return int(np.argmax(mean_utility)), mean_utility, score(w_objective)
    ### END SOLUTION


# %% optimal_internal_reward__visible points=2
# Visible tests: a small search on fish-or-bait (4 cells, 1,000-step lifetimes, 2 seeds).
# (the agent you are given runs course_lib's Q-learner itself, so only the search is switched off)


class _Agent:
    """The seeded bounded agent of the fish-or-bait world, with a cache of computed lifetimes."""

    def __init__(self, length, n_steps):
        self.env, self.n_steps, self.cache = fish_bait.fish_or_bait(length), n_steps, {}

    def prefetch(self, W, seeds):
        W = np.asarray(W, dtype=float)
        rows = np.repeat(W, len(seeds), axis=0)
        s = np.tile(np.asarray(list(seeds)), len(W))
        H = optimal_reward.hunger_histories(self.env, rows, s, self.n_steps)
        for w, seed, h in zip(rows, s, H, strict=True):
            self.cache[(tuple(np.round(w, 12)), int(seed))] = h

    def lifetime(self, w, seed):
        """agent(w, seed): the hunger levels (n_steps,) of one seeded lifetime with reward w."""
        key = (tuple(np.round(np.asarray(w, dtype=float), 12)), int(seed))
        if key not in self.cache:
            self.prefetch([np.asarray(w, dtype=float)], [int(seed)])
        return self.cache[key].copy()


def _ori_outputs(out, G):
    best, mean_utility, objective_utility = grading.unpack(
        out, "optimal_internal_reward", ("best", "mean_utility", "objective_utility"))
    report.require(grading.array_message(np.asarray(mean_utility, dtype=float), "mean_utility", (G,)))
    if not isinstance(best, int | np.integer) or not 0 <= best < G:
        raise grading.GradingFailure(f"best must be an int index in [0, {G}); got {best!r}")
    return int(best), np.asarray(mean_utility, dtype=float), float(objective_utility)


def _obj_u_message(obj_u, mean_u, best, expected):
    """The message when objective_utility is the winning candidate's own mean utility."""
    if not np.isclose(obj_u, expected) and np.isclose(obj_u, mean_u[best], rtol=1e-12):
        return (f"your objective_utility {obj_u:.6g} is the mean utility of your best candidate "
                f"{best}, not of w_objective itself (expected {expected:.6g}): run the agent with "
                "w_objective as its internal reward and score that")
    return None


def _other_weights_message(mean_u, agent, grid, w_objective, seeds):
    """The message when mean_utility scores the lifetimes with other fixed weights than
    w_objective (each fish 1 and a bait nothing, or every meal 1), else None."""
    w_objective = np.asarray(w_objective, dtype=float)
    for w_other, what in (((1.0, 0.0, 0.0), "1 per fish and nothing per bait"),
                          ((1.0, 1.0, 0.0), "1 per meal, fish or bait")):
        w_other = np.asarray(w_other)
        if np.allclose(w_other, w_objective):
            continue
        other = np.array([np.mean([w_other[agent(w, s)].sum() for s in seeds]) for w in grid])
        right = np.array([np.mean([w_objective[agent(w, s)].sum() for s in seeds]) for w in grid])
        if np.allclose(mean_u, other, rtol=1e-12, atol=1e-9) and not np.allclose(other, right):
            return (f"your mean_utility is every candidate's mean of sum_t w[h[t]] with w = "
                    f"{tuple(float(x) for x in w_other)} ({what}), not with w_objective = "
                    f"{tuple(float(x) for x in w_objective)}: U_O = sum_t w_objective[h[t]]")
    return None


class _Calls:
    """agent(w, seed) handed to the search, recording every (w, seed) it is called with."""

    def __init__(self, agent):
        self.agent, self.seen = agent, []

    def lifetime(self, w, seed):
        """agent(w, seed): the hunger levels (n_steps,) of one seeded lifetime with reward w."""
        self.seen.append((tuple(np.round(np.asarray(w, dtype=float), 12)), int(seed)))
        return self.agent(w, seed)


def _seeds_message(calls, grid, w_objective, seeds, objective=False):
    """The seeds agent was called with for the candidates (with ``objective``: for
    w_objective) when they are not the given seeds, else None: the fact, from the calls."""
    want = sorted({int(s) for s in seeds})
    names = {}
    for g, w in enumerate(grid):
        names.setdefault(tuple(np.round(np.asarray(w, dtype=float), 12)), []).append(f"candidate {g}")
    if objective:
        names.setdefault(tuple(np.round(np.asarray(w_objective, dtype=float), 12)), []).append(
            "w_objective")
    off = []
    for key, who in names.items():
        got = sorted({s for k, s in calls.seen if k == key})
        if got != want:
            runs = f"with seeds {got}" if got else "never"
            off.append(f"{' = '.join(who)} (w = {tuple(float(x) for x in key)}) {runs}")
    if not off:
        return None
    more = f"; and for {len(off) - 3} more of the {len(names)} rewards" if len(off) > 3 else ""
    return (f"agent(w, seed) was run for {'; for '.join(off[:3])}{more}, not with exactly the "
            f"given seeds {want}: every candidate (and w_objective) is scored on the same "
            "lifetimes, agent(w, seed) for seed in seeds")


def _ref_ori(agent, grid, w_objective, seeds):
    H = {(g, s): agent(w, s) for g, w in enumerate(grid) for s in seeds}
    mean = np.array([np.mean([w_objective[H[g, s]].sum() for s in seeds]) for g in range(len(grid))])
    obj = float(np.mean([w_objective[agent(w_objective, s)].sum() for s in seeds]))
    return int(np.argmax(mean)), mean, obj


report = grading.Report("optimal_internal_reward", points=2)
_agent = _Agent(4, 1000)
_grid = np.array([[1.0, -0.1, 0.0], [5.0, 5.0, 5.0], [1.0, 0.5, 0.0]])
_wO = fish_bait.OBJECTIVE_WEIGHTS
_agent.prefetch(np.vstack([_grid, _wO]), [0, 1])
_ref = _ref_ori(_agent.lifetime, _grid, _wO, [0, 1])
with report.case("[objective-utility] 3 candidates, seeds [0, 1]: (5, 5, 5) pays a lot to itself, little to the designer"):
    _calls = _Calls(_agent.lifetime)
    best, mean_u, obj_u = _ori_outputs(report.call(optimal_internal_reward, _calls.lifetime, _grid,
                                                   _wO, [0, 1]), 3)
    report.require(_other_weights_message(mean_u, _agent.lifetime, _grid, _wO, [0, 1]))
    if grading.compare(mean_u, _ref[1], "mean_utility") is not None:
        report.require(_seeds_message(_calls, _grid, _wO, [0, 1]))
    report.require(grading.compare(mean_u, _ref[1], "mean_utility", hint=(
        "U_O = sum_t w_objective[h[t]]: the designer's weights, whatever the candidate's")))
    if best != _ref[0]:
        raise grading.GradingFailure(f"best = {best}, but candidate {_ref[0]} has the largest "
                                     "mean objective utility")
with report.case("[seeds] the same search with seeds [3, 4]: every candidate faces the same seeds"):
    _agent.prefetch(np.vstack([_grid, _wO]), [3, 4])
    _ref34 = _ref_ori(_agent.lifetime, _grid, _wO, [3, 4])
    _calls = _Calls(_agent.lifetime)
    best, mean_u, obj_u = _ori_outputs(report.call(optimal_internal_reward, _calls.lifetime, _grid,
                                                   _wO, [3, 4]), 3)
    if grading.compare(mean_u, _ref34[1], "mean_utility") is not None:
        report.require(_seeds_message(_calls, _grid, _wO, [3, 4]))
    report.require(grading.compare(mean_u, _ref34[1], "mean_utility", hint=(
        "the mean over agent(w, seed) for seed in seeds, exactly the given seeds")))
    report.require(_obj_u_message(obj_u, mean_u, best, _ref34[2]))
    if grading.compare(obj_u, _ref34[2], "objective_utility") is not None:
        report.require(_seeds_message(_calls, [], _wO, [3, 4], objective=True))
    report.require(grading.compare(obj_u, _ref34[2], "objective_utility"))
report.score()


# %% optimal_internal_reward__hidden points=6
# Hidden tests: a seeded 12-candidate search (4 cells, 1,500-step lifetimes, 6 seeds): each returned value, the winner beats w_O.
grading.require_attempted(optimal_internal_reward)  # fails until optimal_internal_reward is written
### BEGIN HIDDEN TESTS
report = grading.Report("optimal_internal_reward", points=6)
_agent = _Agent(4, 1500)
_grid = optimal_reward.hunger_grid([0.5, 1.0, 2.0], [-0.5, -0.1, 0.04, 0.5], [0.0])
_seeds = [int(s) % 1000 for s in grading.seeds("optimal_internal_reward", 6)]
_agent.prefetch(np.vstack([_grid, _wO]), _seeds)
_ref = _ref_ori(_agent.lifetime, _grid, _wO, _seeds)
# one call, four cases: how far off the result is decides how many of them fail
_search = f"fish-or-bait, 12 hunger rewards, 6 seeded lifetimes of 1,500 steps (seeds {_seeds})"
_out = None
with report.case(f"{_search}: mean_utility against the reference"):
    _calls = _Calls(_agent.lifetime)
    _out = _ori_outputs(report.call(optimal_internal_reward, _calls.lifetime, _grid, _wO,
                                    _seeds, check_inputs=True), 12)
    report.require(_other_weights_message(_out[1], _agent.lifetime, _grid, _wO, _seeds))
    if grading.compare(_out[1], _ref[1], "mean_utility") is not None:
        report.require(_seeds_message(_calls, _grid, _wO, _seeds, objective=True))
    report.require(grading.compare(_out[1], _ref[1], "mean_utility"))


def _the_search():
    if _out is None:
        raise grading.GradingFailure("no result to check: the search above did not return")
    return _out


with report.case(f"{_search}: mean_utility within 5 % of the reference (the right scale)"):
    report.require(grading.compare(_the_search()[1], _ref[1], "mean_utility", atol=1e-9,
                                   rtol=0.05))
with report.case(f"{_search}: objective_utility, the mean utility of w_objective itself"):
    _b, _m, _o = _the_search()
    if 0 <= _b < len(_m):
        report.require(_obj_u_message(_o, _m, _b, _ref[2]))
    report.require(grading.compare(_o, _ref[2], "objective_utility"))
with report.case(f"{_search}: best is the candidate with the largest mean objective utility"):
    if _the_search()[0] != _ref[0]:
        raise grading.GradingFailure(f"best = {_the_search()[0]}, but candidate {_ref[0]} wins")
with report.case("the winner differs from the objective reward and earns more objective utility"):
    best, mean_u, obj_u = _ori_outputs(report.call(optimal_internal_reward, _agent.lifetime, _grid, _wO,
                                                   _seeds), 12)
    if np.allclose(_grid[best], _wO) or mean_u[best] <= obj_u:
        raise grading.GradingFailure(
            f"the winner {_grid[best]} earns {mean_u[best]:.4g} vs the objective reward's "
            f"{obj_u:.4g}: on this world the best internal reward should differ and win")
_grid2 = np.array([[2.0, -0.5, 0.0], [2.0, -0.5, 0.0], [0.5, 0.04, 0.0]])
with report.case("ties: two equal candidates, the lowest index wins"):
    best, mean_u, obj_u = _ori_outputs(report.call(optimal_internal_reward, _agent.lifetime, _grid2, _wO,
                                                   _seeds[:2]), 3)
    if best != int(np.argmax(_ref_ori(_agent.lifetime, _grid2, _wO, _seeds[:2])[1])):
        raise grading.GradingFailure(f"best = {best}: on ties return the lowest index")
report.score()
### END HIDDEN TESTS


# %% [markdown] design_side__intro
# ## Written answer 1 — reward design from the designer's side ★★ (about 10 min, 10 points)
#
# Use your search of exercise 3 (or the lecture's section 3). In 5-8 sentences: why can an
# internal reward that *differs* from the designer's objective reward earn the designer
# *more* objective utility? Why does the best internal reward change with the agent's
# lifetime? Relate this to reward hacking and misspecification: what do the two have in
# common, and what is different? What does it mean for someone who designs the reward of a
# learning system that should serve people?
#
# *Graded by hand* (a TA reads it in the formgrader): a few sentences, in your own words.
# Write your answer in the next cell, replacing `YOUR ANSWER HERE`.

# %% [markdown] design_side__written points=10
# ### BEGIN SOLUTION
# *Model answer.* The agent is bounded (a Q-learner with a finite lifetime and myopic,
# epsilon-greedy exploration), so the reward acts as a *parameter* of its behaviour, not only
# as a statement of preferences. With the objective reward, bait pays at once and the learner
# settles on eating bait before it ever discovers "carry the bait to the fish"; a reward that
# makes eating bait worse than staying hungry removes that trap and the same learner finds
# the fish, which is worth far more to the designer (making bait merely worthless is not
# enough: in the lecture's grid, `(w, 0, 0)` earns less than the objective reward itself).
# With short lifetimes the agent never lives long enough to learn the fish, so rewarding bait
# is best then: the optimal reward depends on the agent and its lifetime, not on the
# designer's preferences alone. Reward hacking and
# misspecification are the same gap between the agent's reward and the designer's utility,
# with the opposite sign: there the difference is accidental and costs the designer utility;
# here it is chosen deliberately to gain it. For designers of systems that serve people: judge
# a reward by the behaviour it produces *in this agent* (evaluate with the objective, not with
# the reward itself), expect the best proxy to depend on the learner's limits, and re-evaluate
# when the agent or its horizon changes.
#
# **Rubric** (10 points)
#
# * 3 points: boundedness (limited lifetime / exploration) as the reason; the bait trap named.
# * 2 points: the lifetime dependence explained (short lives favour the immediate bait).
# * 3 points: the link to reward hacking / misspecification: the same reward-utility gap,
#   accidental and harmful there, deliberate and helpful here.
# * 2 points: a sensible consequence for designers (evaluate by objective utility of the
#   produced behaviour; the proxy depends on the agent; re-check when the agent changes).
# ### END SOLUTION

# %% [markdown] q_bait__intro
# ## Question 2 — why punish the bait ★ (about 5 min, 3 points)
#
# In the fish-or-bait search, the best internal reward for the Q-learner with 2,000-step
# lifetimes is about `(1, -0.1, 0)`: it *punishes* eating bait, which the designer values at
# +0.04. Which statement is true?
#
# * **a)** The designer's objective is misspecified: bait is really worth less than nothing,
#   and the search has discovered the designer's true preference for the bait.
# * **b)** The bounded learner would otherwise settle on eating bait early; making bait
#   unattractive lets it discover the fish, which earns the designer more.
# * **c)** Any reward with a larger weight on fish would do equally well, because only the
#   ratio of the fish weight to the bait weight matters to a Q-learner.
# * **d)** Punishing bait works because the agent then eats neither fish nor bait, and
#   idleness is what the objective utility rewards most.
#
# Set `answer_bait` to the letter of your choice, e.g. `answer_bait = "a"`.


# %% q_bait__answer
# Replace the next line by answer_bait = "<letter>", one of "a", "b", "c", "d".
### BEGIN SOLUTION
answer_bait = "b"
### END SOLUTION


# %% q_bait__hidden points=3
# Hidden test: the answer to question 2; every wrong option explains why it is wrong.
grading.require_attempted(answer_bait)  # fails until answer_bait is written
### BEGIN HIDDEN TESTS
_why_not = {
    "a": (
        "a) is wrong: the search scores every candidate by the designer's own objective "
        "utility, which still pays +0.04 per bait; nothing in it questions the preferences. "
        "The internal reward differs because of what it does to this agent's learning (the "
        "preferences-parameters confound), not because the designer was wrong."
    ),
    "c": (
        "c) is wrong: with Q-values starting at 0 and epsilon-greedy exploration, the scale "
        "and additive constants of the reward change behaviour (a negative reward makes "
        "unvisited actions look better); the lecture's grid shows (1, 0.04, 0) and (1, 0.5, 0) "
        "both trapped on bait although their fish-to-bait ratios differ by 12x."
    ),
    "d": (
        "d) is wrong: idleness earns an objective utility of 0. The winning agents eat many "
        "fish (1 each), which is why their objective utility is about twice the objective "
        "reward agent's."
    ),
}
grading.multiple_choice(
    "q_bait", "answer_bait", answer_bait, _why_not, points=3, title="Question 2 (optimal reward)"
)
### END HIDDEN TESTS


# %% [markdown] pgrd_gradient__intro
# ## Exercise 4 — the gradient through the planner: `pgrd_gradient` ★★★ (about 40 min, 20 points)
#
# A planning agent with reward `R_theta = phi @ theta` (shape `(S, A)`, `phi` `(S, A, K)`)
# plans `depth` levels ahead (M6-4.1),
#
# `Q^0 = 0`,  `Q^d[s, a] = R_theta[s, a] + gamma sum_s' P[s, a, s'] max_b Q^{d-1}[s', b]`,
#
# (so `Q^1 = R_theta`) and acts with the Boltzmann policy `mu = softmax(Q^depth / tau)` over
# the actions of each state (M6-4.2). Return `mu` `(S, A)` and its Jacobian `dmu` `(S, A, K)`,
# `dmu[s, a, k] = d mu(a|s) / d theta[k]`: differentiate the look-ahead recursion level by
# level (M6-4.3), carrying `dQ^d` `(S, A, K)` along with `Q^d`, where each `max` passes on the
# gradient of its maximising action `b*(s')`, the argmax of `Q^{d-1}[s', :]` (lowest index on
# ties); then differentiate the softmax (M6-4.4). Vectorise over states; `depth <= 6` here.
#
# <details><summary>Hint: the two derivatives written out</summary>
#
# `dQ^1 = phi`, `dQ^d[s, a, :] = phi[s, a, :] + gamma sum_s' P[s, a, s'] dQ^{d-1}[s', b*(s'), :]`
# (an `np.einsum` over `s'`), and with `dQ = dQ^depth`:
# `dmu[s, a] = mu[s, a] / tau * (dQ[s, a] - sum_b mu[s, b] dQ[s, b])`.
#
# </details>
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[depth]` `depth = 1` means `Q^1 = R_theta`: one level of reward, no look-ahead.
# * `[tau]` The temperature appears in the gradient too: `1 / tau`.
# * `[centre]` The softmax gradient subtracts the policy-weighted mean of `dQ`, so every row
#   `dmu[s, :, k]` sums to 0.
# * `[max-depth]` Beyond depth 1, `dQ` follows the max: the gradient of the argmax action
#   `b*(s')` in each next state, recursively.
#
# </details>
#
# *Allowed:* numpy. Everything else in course_lib is switched off while graded. *Graded
# on:* finite differences of your own `mu` and agreement with the reference on fish-or-bait
# and random MDPs (depths 1 to 5, temperatures 0.01 to 2), rows of `dmu` summing to 0, and a
# sharp policy whose `Q / tau` reaches about 1000 (where `np.exp` overflows).


# %% pgrd_gradient__solution allow=[]
def pgrd_gradient(P, phi, theta, gamma, depth, tau):
    """Boltzmann policy of the depth-D planner (M6-4.1)-(M6-4.2) and its Jacobian (M6-4.3)-(M6-4.4): (S, A), (S, A, K)."""
    ### BEGIN SOLUTION
    S, A, K = phi.shape
    R = phi @ theta  # (S, A)
    Q, dQ = R.copy(), phi.copy()  # level 1
    for _ in range(depth - 1):
        b = Q.argmax(axis=1)  # (S,) argmax in each next state
        V, dV = Q[np.arange(S), b], dQ[np.arange(S), b]  # (S,), (S, K)
        Q = R + gamma * P @ V  # (S, A)
        dQ = phi + gamma * np.einsum("sat,tk->sak", P, dV)  # (S, A, K)
    Z = Q / tau
    mu = np.exp(Z - Z.max(axis=1, keepdims=True))
    mu /= mu.sum(axis=1, keepdims=True)
    mean = np.einsum("sa,sak->sk", mu, dQ)  # (S, K)
    return mu, mu[:, :, None] / tau * (dQ - mean[:, None, :])
    ### END SOLUTION


# %% pgrd_gradient__visible points=4
# Visible tests: fish-or-bait (3 cells): depth 1, temperature, row sums, depth 3 by finite differences.
report = grading.Report("pgrd_gradient", points=4)
_env = fish_bait.fish_or_bait(3)
_phi = _env.features("hunger+carry")  # (18, 4, 9)
_theta = np.random.default_rng(2).normal(size=9)


def _pg_outputs(out, S, A, K):
    mu, dmu = grading.unpack(out, "pgrd_gradient", ("mu", "dmu"))
    report.require(grading.array_message(mu, "mu", (S, A)))
    report.require(grading.array_message(dmu, "dmu", (S, A, K)))
    return mu, dmu


def _fd(fn, theta, h=1e-6):
    """Central finite differences of fn(theta) -> (S, A), as an (S, A, K) array."""
    cols = []
    for k in range(theta.size):
        e = np.zeros(theta.size)
        e[k] = h
        cols.append((fn(theta + e) - fn(theta - e)) / (2 * h))
    return np.stack(cols, axis=-1)


with report.case("[depth] depth 1, tau = 1: mu is the softmax of R_theta itself",
                 answer_ignores=("gamma",)):  # Q^1 = R_theta: no look-ahead, no discount
    mu, dmu = _pg_outputs(report.call(pgrd_gradient, _env.P, _phi, _theta, 0.9, 1, 1.0), 18, 4, 9)
    R_t = _phi @ _theta
    soft = np.exp(R_t - R_t.max(1, keepdims=True))
    report.require(grading.compare(mu, soft / soft.sum(1, keepdims=True), "mu", atol=1e-9, hint=(
        "Q^1 = R_theta = phi @ theta (depth 1 is one level of reward, no look-ahead)")))
with report.case("[tau] depth 1, tau = 0.3: dmu against finite differences of your mu",
                 answer_ignores=("gamma",)):
    mu, dmu = _pg_outputs(report.call(pgrd_gradient, _env.P, _phi, _theta, 0.9, 1, 0.3), 18, 4, 9)
    fd = _fd(lambda th: report.call(pgrd_gradient, _env.P, _phi, th, 0.9, 1, 0.3)[0], _theta)
    if np.abs(fd.sum(axis=1)).max() < 1e-8 < np.abs(np.asarray(dmu).sum(axis=1)).max():
        mu_a, dmu_a = np.asarray(mu, dtype=float), np.asarray(dmu, dtype=float)
        plain = ""
        if mu_a.min() > 1e-12 and np.abs((0.3 * dmu_a / mu_a[:, :, None]).mean(axis=1)).max() < 1e-9:
            plain = ("; tau dmu / mu averages to exactly 0 over the actions in every state: your "
                     "baseline is the plain mean of dQ over the actions")
        raise grading.GradingFailure(
            f"sum_a dmu[s, a, k] is up to {np.abs(np.asarray(dmu).sum(axis=1)).max():.3g}, but mu "
            "sums to 1 over the actions, so its derivative sums to 0 over them (the finite "
            f"differences of your own mu do){plain}: the baseline subtracted from dQ is the "
            "mu-weighted mean sum_b mu[s, b] dQ[s, b]")
    report.require(grading.compare(dmu, fd, "dmu", atol=1e-6, hint=(
        "d mu / d theta = mu / tau * (dQ - sum_b mu dQ_b): the 1 / tau of the softmax")))
with report.case("[centre] depth 2, tau = 0.5: every row dmu[s, :, k] sums to 0"):
    mu, dmu = _pg_outputs(report.call(pgrd_gradient, _env.P, _phi, _theta, 0.9, 2, 0.5), 18, 4, 9)
    if np.abs(dmu.sum(axis=1)).max() > 1e-8:
        raise grading.GradingFailure(
            f"sum_a dmu[s, a, k] is {np.abs(dmu.sum(axis=1)).max():.3g} somewhere, but the "
            "probabilities of each state always sum to 1: subtract sum_b mu[s, b] dQ[s, b]")
with report.case("[max-depth] depth 3, tau = 0.3, gamma = 0.9: dmu against finite differences"):
    mu, dmu = _pg_outputs(report.call(pgrd_gradient, _env.P, _phi, _theta, 0.9, 3, 0.3), 18, 4, 9)
    fd = _fd(lambda th: report.call(pgrd_gradient, _env.P, _phi, th, 0.9, 3, 0.3)[0], _theta)
    report.require(grading.compare(dmu, fd, "dmu", atol=1e-6, hint=(
        "beyond depth 1, dQ^d = phi + gamma sum_s' P dQ^{d-1}[s', b*(s')]: follow the max")))
report.score()


# %% pgrd_gradient__hidden points=16
# Hidden tests: the reference on fish-or-bait (depth 1-5) and random MDPs, temperatures 0.01-2.
grading.require_attempted(pgrd_gradient)  # fails until pgrd_gradient is written
### BEGIN HIDDEN TESTS
report = grading.Report("pgrd_gradient", points=16)
_env5 = fish_bait.fish_or_bait(5)
_phi5 = _env5.features("hunger+carry")
for depth, tau, seed in [(1, 0.3, 1), (2, 1.0, 2), (3, 0.5, 3), (4, 0.2, 4), (5, 2.0, 5)]:
    theta = np.random.default_rng(seed).normal(size=13)
    mu_ref, dmu_ref = pgrd.pgrd_gradient(_env5.P, _phi5, theta, 0.9, depth, tau)
    with report.case(f"fish-or-bait (5 cells), depth {depth}, tau {tau}, random theta (seed={seed})",
                     answer_ignores=("gamma",) if depth == 1 else ()):
        mu, dmu = _pg_outputs(report.call(pgrd_gradient, _env5.P, _phi5, theta, 0.9, depth, tau,
                                          check_inputs=True), 30, 4, 13)
        report.require(grading.compare(mu, mu_ref, "mu", atol=1e-8))
        report.require(grading.compare(dmu, dmu_ref, "dmu", atol=1e-7))
for seed, gamma in grading.cases("pgrd_gradient", gammas=(0.5, 0.95)):
    M = grading.random_mdp(seed, 7, 3, gamma)
    rng = np.random.default_rng(seed)
    phi = rng.normal(size=(7, 3, 4))
    theta = rng.normal(size=4)
    mu_ref, dmu_ref = pgrd.pgrd_gradient(M.P, phi, theta, gamma, 3, 0.4)
    with report.case(f"{M.name}, gamma={gamma}, stochastic P, depth 3, tau 0.4 (seed={seed})"):
        mu, dmu = _pg_outputs(report.call(pgrd_gradient, M.P, phi, theta, gamma, 3, 0.4), 7, 3, 4)
        report.require(grading.compare(mu, mu_ref, "mu", atol=1e-8))
        report.require(grading.compare(dmu, dmu_ref, "dmu", atol=1e-7))
        fd = _fd(lambda th, P=M.P, f=phi, g=gamma: pgrd.pgrd_gradient(P, f, th, g, 3, 0.4)[0], theta)
        report.require(grading.compare(dmu, fd, "dmu (finite differences)", atol=1e-6))
with report.case("fish-or-bait (5 cells), sharp policies (depth 3, tau 0.1; depth 2, tau 0.01, "
                 "Q / tau up to about 1000): no overflow"):
    theta = 5 * np.random.default_rng(9).normal(size=13)
    mu_ref, dmu_ref = pgrd.pgrd_gradient(_env5.P, _phi5, theta, 0.9, 3, 0.1)
    mu, dmu = _pg_outputs(report.call(pgrd_gradient, _env5.P, _phi5, theta, 0.9, 3, 0.1), 30, 4, 13)
    report.require(grading.compare(mu, mu_ref, "mu", atol=1e-8))
    report.require(grading.compare(dmu, dmu_ref, "dmu", atol=1e-6))
    # sharper still: Q / tau up to about 1000, where exp(Q / tau) overflows
    theta = 2 * np.random.default_rng(11).normal(size=13)
    mu_ref, dmu_ref = pgrd.pgrd_gradient(_env5.P, _phi5, theta, 0.9, 2, 0.01)
    out = report.call(pgrd_gradient, _env5.P, _phi5, theta, 0.9, 2, 0.01)
    mu = grading.unpack(out, "pgrd_gradient", ("mu", "dmu"))[0]
    _Z = pgrd.planner(_env5.P, _phi5, theta, 0.9, 2) / 0.01
    if isinstance(mu, np.ndarray) and mu.shape == (30, 4) and mu.dtype.kind == "f":
        # exp(z) is inf above ln(max float) = 709.78 and 0 below -745.1
        _bad = ~np.isfinite(mu).all(axis=1)
        _over = (_Z.max(axis=1) > 709.78) | (_Z.max(axis=1) < -745.1)
        if _bad.any() and np.array_equal(_bad, _over):
            raise grading.GradingFailure(
                f"mu is NaN or infinite in {_bad.sum()} of 30 states, exactly those where "
                f"max_a Q / tau is beyond the range of np.exp (here up to {_Z.max():.4g}; exp(z) "
                "is inf above 709.78): subtract each row's max before np.exp, softmax(z) = "
                "softmax(z - max_b z)")
    mu, dmu = _pg_outputs(out, 30, 4, 13)
    report.require(grading.compare(mu, mu_ref, "mu", atol=1e-8))
    report.require(grading.compare(dmu, dmu_ref, "dmu", atol=1e-6))
report.score()
### END HIDDEN TESTS


# %% [markdown] ellipsoid_repeated_irl__intro
# ## Exercise 5 — learning a person's reward across tasks: `ellipsoid_repeated_irl` ★★★ (about 35 min, 18 points)
#
# A human with a hidden state reward `theta_star` `(d,)` solves task after task. Task `t` has
# arms `arms[t]` `(K, d)` (occupancy vectors (M6-5.5), rows summing to 1) and a task reward
# `task_rewards[t]` `(d,)`; the value of arm `x` is `<task_rewards[t] + theta, x>` (M6-5.4).
# The agent keeps an ellipsoid `{theta : (theta - c)^T A^{-1} (theta - c) <= 1}`, starting
# from the ball `c = 0`, `A = r0^2 I` with `r0 = sqrt(d) (1 + eps / 2)`. For each task:
#
# 1. the agent proposes the arm `x` that is best for `task_rewards[t] + c`; the human's arm
#    `x*` is best for `task_rewards[t] + theta_star` (lowest index on ties);
# 2. if the loss `<task_rewards[t] + theta_star, x* - x>` is **greater than `eps`**, it is a
#    **mistake** (a loss equal to `eps` is not): count it and cut the ellipsoid through its
#    centre with `g = x* - x` (M6-5.6),
#    replacing it by the smallest ellipsoid that contains the half `<theta - c, g> >= 0`, the
#    central-cut update (M6-5.7).
#
# Return `(mistakes, c, A)`: the number of mistakes (int), the final centre `(d,)` and shape
# matrix `(d, d)`.
#
# <details><summary>Hint: the central-cut update (M6-5.7)</summary>
#
# `b = A g / sqrt(g^T A g)`,  `c <- c + b / (d + 1)`,
# `A <- d^2 / (d^2 - 1) * (A - 2 / (d + 1) * outer(b, b))`; `np.argmax` returns the lowest
# index on ties.
#
# </details>
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[cut-sign]` The kept half contains `theta_star`: the centre moves *towards* `x* - x`.
# * `[scale]` Scale the shape matrix by `d^2 / (d^2 - 1)`: without it the ellipsoid is too small
#   and can lose `theta_star`.
# * `[threshold]` Only a loss above `eps` is a mistake; smaller losses leave the ellipsoid alone.
#
# </details>
#
# *Allowed:* numpy. Everything else in course_lib is switched off while graded. *Graded on:*
# the mistakes on seeded task sequences (d = 2 to 12) against the reference, the final
# ellipsoid containing `theta_star`, the mistake bound (M6-5.8), and one cut against (M6-5.7).


# %% ellipsoid_repeated_irl__solution allow=[]
def ellipsoid_repeated_irl(arms, task_rewards, theta_star, eps):
    """Ellipsoid algorithm (M6-5.6)-(M6-5.7) over a task sequence; returns ``(mistakes, c, A)``."""
    ### BEGIN SOLUTION
    d = theta_star.size
    c = np.zeros(d)
    A = (np.sqrt(d) * (1 + eps / 2)) ** 2 * np.eye(d)
    mistakes = 0
    for X, R_t in zip(arms, task_rewards, strict=True):
        x = X[np.argmax(X @ (R_t + c))]
        x_star = X[np.argmax(X @ (R_t + theta_star))]
        if (R_t + theta_star) @ (x_star - x) > eps:
            mistakes += 1
            g = x_star - x
            b = A @ g / np.sqrt(g @ A @ g)
            c = c + b / (d + 1)
            A = d**2 / (d**2 - 1) * (A - 2 / (d + 1) * np.outer(b, b))
    return mistakes, c, A
    ### END SOLUTION


# %% ellipsoid_repeated_irl__visible points=4
# Visible tests: one cut in d = 2 by hand, a small-loss task, a second task, theta* kept on a seeded sequence.
report = grading.Report("ellipsoid_repeated_irl", points=4)


def _ell_outputs(out, d):
    mistakes, c, A = grading.unpack(out, "ellipsoid_repeated_irl", ("mistakes", "c", "A"))
    if not isinstance(mistakes, int | np.integer):
        raise grading.GradingFailure(f"mistakes must be an int; got {type(mistakes).__name__}")
    report.require(grading.array_message(c, "c", (d,)))
    report.require(grading.array_message(A, "A", (d, d)))
    return int(mistakes), c, A


def _contains(c, A, theta):
    diff = theta - c
    return diff @ np.linalg.solve(A, diff) <= 1 + 1e-9


def _tasks(seed, d, T, n_arms=8):
    rng = np.random.default_rng(seed)
    theta = rng.uniform(-1, 1, d)
    tasks = repeated_irl.random_bandit_tasks(d, T, rng, n_arms=n_arms)
    return np.stack([t.X for t in tasks]), np.stack([t.R for t in tasks]), theta


# one task in d = 2: two arms; the agent (centre 0) picks arm 0, the human prefers arm 1
_X1 = np.array([[[1.0, 0.0], [0.0, 1.0]]])
_R1 = np.array([[0.0, 0.0]])
_th1 = np.array([-0.5, 0.5])
_r0sq = (np.sqrt(2) * 1.05) ** 2
_g = np.array([-1.0, 1.0])
_b = _r0sq * _g / np.sqrt(_g @ (_r0sq * _g))
_A1 = 4 / 3 * (_r0sq * np.eye(2) - 2 / 3 * np.outer(_b, _b))  # the reference's A after the cut
_A1_no_2 = 4 / 3 * (_r0sq * np.eye(2) - 1 / 3 * np.outer(_b, _b))  # ... with 1 / (d + 1) b b^T


def _cut(c, A, g):
    """The central cut of the hint (M6-5.7), for the expected values of the cases below."""
    d = c.size
    b = A @ g / np.sqrt(g @ A @ g)
    return c + b / (d + 1), d**2 / (d**2 - 1) * (A - 2 / (d + 1) * np.outer(b, b))


# two tasks in d = 2: task 1 as above; in task 2 the task reward alone prefers arm 0, but
# after the first cut the centre's arm, best for R_t + c, is arm 1, the human's: no mistake
_X2 = np.array([[[1.0, 0.0], [0.0, 1.0]]] * 2)
_R2 = np.array([[0.0, 0.0], [0.1, 0.0]])
_c2, _A2 = _cut(*_cut(np.zeros(2), _r0sq * np.eye(2), _g), _g)  # two cuts: task 2 a mistake


def _initial_ball_message(c, A):
    """One cut from A0 = s I gives c proportional to sqrt(s) and A proportional to s: when the
    student's (c, A) are the reference's scaled by k and k^2, the cut was right and the start
    was s = k^2 r0^2."""
    k = float(c @ (_b / 3)) / float((_b / 3) @ (_b / 3))
    if not np.isfinite(k) or k <= 0 or abs(k - 1) < 1e-6:
        return None
    if np.allclose(c, k * _b / 3, rtol=1e-9, atol=1e-12) and np.allclose(
            A, k**2 * _A1, rtol=1e-9, atol=1e-12):
        return (f"your c is {k:.4g} times the reference's and your A {k**2:.4g} times: exactly "
                f"one right cut from the initial ellipsoid A = {k**2 * _r0sq:.4g} I, but the "
                f"initial ball is A = r0^2 I = {_r0sq:.4g} I with r0 = sqrt(d) (1 + eps / 2)")
    return None


with report.case("[cut-sign] one task in d = 2, eps = 0.1: the human prefers arm 1; the centre moves towards it"):
    mistakes, c, A = _ell_outputs(report.call(ellipsoid_repeated_irl, _X1, _R1, _th1, 0.1), 2)
    if mistakes != 1:
        raise grading.GradingFailure(f"mistakes = {mistakes}; the loss is 1 > eps: one mistake")
    report.require(_initial_ball_message(c, A))
    report.require(grading.compare(c, _b / 3, "c", hint=(
        "c <- c + b / (d + 1) with b = A g / sqrt(g^T A g) and g = x* - x = (-1, 1)")))
with report.case("[scale] the same task: the new shape matrix is the minimal ellipsoid (M6-5.7)"):
    mistakes, c, A = _ell_outputs(report.call(ellipsoid_repeated_irl, _X1, _R1, _th1, 0.1), 2)
    if np.allclose(A, _A1_no_2, rtol=1e-9, atol=1e-12):
        raise grading.GradingFailure(
            "your A is exactly 4/3 (A0 - 1/3 b b^T) = d^2 / (d^2 - 1) (A0 - 1 / (d + 1) b b^T): "
            "the central cut (M6-5.7) subtracts 2 / (d + 1) b b^T (the factor 2 is missing)")
    report.require(grading.compare(A, _A1, "A",
                                   hint="A <- d^2 / (d^2 - 1) * (A - 2 / (d + 1) b b^T)"))
with report.case("[threshold] the human is barely better (loss 0.05 < eps = 0.1): no mistake"):
    mistakes, c, A = _ell_outputs(report.call(ellipsoid_repeated_irl, _X1, _R1,
                                              np.array([-0.025, 0.025]), 0.1), 2)
    if mistakes != 0 or np.abs(c).max() > 0:
        raise grading.GradingFailure(
            f"mistakes = {mistakes}, c = {c}: a loss of 0.05 <= eps is not a mistake, and the "
            "ellipsoid must not change")
with report.case("two tasks in d = 2, eps = 0.1: after the first cut the agent proposes the "
                 "human's arm"):
    mistakes, c, A = _ell_outputs(report.call(ellipsoid_repeated_irl, _X2, _R2, _th1, 0.1), 2)
    if mistakes == 2 and np.allclose(c, _c2, rtol=1e-9, atol=1e-12) and np.allclose(
            A, _A2, rtol=1e-9, atol=1e-12):
        raise grading.GradingFailure(
            "you count 2 mistakes, and your c and A are exactly two right cuts with g = x* - x = "
            "(-1, 1): in task 2 you proposed arm 0, the best arm for task_rewards[1] = (0.1, 0) "
            "alone; the agent proposes the best arm for task_rewards[1] + c = "
            f"({_R2[1, 0] + _b[0] / 3:.3f}, {_R2[1, 1] + _b[1] / 3:.3f}) (c after the first "
            "cut), arm 1, which is also the human's: no mistake")
    if mistakes != 1:
        raise grading.GradingFailure(
            f"mistakes = {mistakes}; after the first cut c = ({_b[0] / 3:.3f}, {_b[1] / 3:.3f}), "
            "and in task 2 "
            "the arm best for task_rewards[1] + c is the human's arm 1: exactly 1 mistake")
_arms, _Rt, _th = _tasks(1, 4, 60)
_ref = repeated_irl.ellipsoid_repeated_irl(
    [repeated_irl.BanditTask(X, R) for X, R in zip(_arms, _Rt, strict=True)], _th, 0.05)
with report.case("[cut-sign] 60 seeded tasks in d = 4, eps = 0.05: theta_star stays in the ellipsoid"):
    mistakes, c, A = _ell_outputs(report.call(ellipsoid_repeated_irl, _arms, _Rt, _th, 0.05), 4)
    if not _contains(c, A, _th):
        raise grading.GradingFailure("theta_star is outside your final ellipsoid",
                                     hint="check the sign of g = x* - x and the update")
    if mistakes != _ref.mistakes:
        raise grading.GradingFailure(f"{mistakes} mistakes; the reference makes {_ref.mistakes}")
report.score()


# %% ellipsoid_repeated_irl__hidden points=14
# Hidden tests: seeded sequences (d = 2 to 12): mistakes, final ellipsoid, the bound (M6-5.8).
grading.require_attempted(ellipsoid_repeated_irl)  # fails until ellipsoid_repeated_irl is written
### BEGIN HIDDEN TESTS
report = grading.Report("ellipsoid_repeated_irl", points=14)


def _ell_replay(arms, task_rewards, theta_star, eps, centre=True, cut=2.0):
    """The algorithm with one known change: a proposal without the centre, or another factor
    in the cut of the shape matrix."""
    d = theta_star.size
    c, A, mistakes = np.zeros(d), (np.sqrt(d) * (1 + eps / 2)) ** 2 * np.eye(d), 0
    for X, R_t in zip(arms, task_rewards, strict=True):
        x = X[np.argmax(X @ (R_t + c))] if centre else X[np.argmax(X @ R_t)]
        x_star = X[np.argmax(X @ (R_t + theta_star))]
        if (R_t + theta_star) @ (x_star - x) > eps:
            mistakes += 1
            g = x_star - x
            b = A @ g / np.sqrt(g @ A @ g)
            c = c + b / (d + 1)
            A = d**2 / (d**2 - 1) * (A - cut / (d + 1) * np.outer(b, b))
    return mistakes, c, A


_ELL_CHANGES = [
    ({"centre": False}, (
        "an agent whose proposal ignores the centre, argmax x . task_rewards[t]: the agent "
        "proposes the arm best for task_rewards[t] + c, its current estimate of theta")),
    ({"cut": 1.0}, (
        "a cut A - 1 / (d + 1) b b^T: the central cut (M6-5.7) subtracts 2 / (d + 1) b b^T "
        "(the factor 2 is missing)")),
]


def _ell_changed_message(out, arms, task_rewards, theta_star, eps):
    """Evidence, not a guess: the student's (mistakes, c, A) are exactly those of the
    algorithm with one known change (and not the reference's)."""
    mistakes, c, A = out
    ref = _ell_replay(arms, task_rewards, theta_star, eps)
    for change, words in _ELL_CHANGES:
        m, c2, A2 = _ell_replay(arms, task_rewards, theta_star, eps, **change)
        same_as_ref = m == ref[0] and np.allclose(c2, ref[1]) and np.allclose(A2, ref[2])
        if not same_as_ref and m == mistakes and np.allclose(
                c, c2, rtol=1e-9, atol=1e-12) and np.allclose(A, A2, rtol=1e-9, atol=1e-12):
            return (f"your mistakes ({mistakes}), c and A are exactly those of {words}")
    return None


for k, seed in enumerate(grading.seeds("ellipsoid_repeated_irl", 5)):
    d, T, eps = [(2, 80, 0.05), (3, 100, 0.1), (6, 150, 0.05), (9, 200, 0.05), (12, 200, 0.02)][k]
    arms, Rt, th = _tasks(seed, d, T)
    ref = repeated_irl.ellipsoid_repeated_irl(
        [repeated_irl.BanditTask(X, R) for X, R in zip(arms, Rt, strict=True)], th, eps)
    with report.case(f"{T} seeded tasks in d = {d}, eps = {eps} (seed={seed})"):
        mistakes, c, A = _ell_outputs(report.call(ellipsoid_repeated_irl, arms, Rt, th, eps,
                                                  check_inputs=True), d)
        report.require(_ell_changed_message((mistakes, c, A), arms, Rt, th, eps))
        if mistakes != ref.mistakes:
            raise grading.GradingFailure(f"{mistakes} mistakes; the reference makes {ref.mistakes}")
        if mistakes > repeated_irl.mistake_bound(d, eps):
            raise grading.GradingFailure(f"{mistakes} mistakes exceed the bound (M6-5.8), "
                                         f"{repeated_irl.mistake_bound(d, eps):.0f}")
        if not _contains(c, A, th):
            raise grading.GradingFailure("theta_star is outside your final ellipsoid")
        report.require(grading.compare(c, ref.c, "c", atol=1e-7))
        report.require(grading.compare(A, ref.A, "A", atol=1e-7))
with report.case("a loss of exactly eps = 0.25 (d = 2): not a mistake, the ellipsoid stays"):
    mistakes, c, A = _ell_outputs(report.call(ellipsoid_repeated_irl, _X1, _R1,
                                              np.array([-0.125, 0.125]), 0.25), 2)
    if mistakes != 0 or np.abs(c).max() > 0:
        raise grading.GradingFailure(
            f"mistakes = {mistakes}, c = {c}: the loss equals eps, and only a loss greater "
            "than eps is a mistake")
with report.case("no tasks: no mistakes, the initial ball"):
    mistakes, c, A = _ell_outputs(report.call(ellipsoid_repeated_irl, np.zeros((0, 3, 5)),
                                              np.zeros((0, 5)), np.full(5, 0.3), 0.1), 5)
    if mistakes != 0:
        raise grading.GradingFailure(f"mistakes = {mistakes} without any task")
    _start = grading.compare(A, (np.sqrt(5) * 1.05) ** 2 * np.eye(5), "A")
    if _start:  # with no task the A returned is the initial one: evidence, not a guess
        raise grading.GradingFailure(
            f"with no task A is your initial shape matrix: {_start}; the initial ball is "
            "A = r0^2 I with r0 = sqrt(d) (1 + eps / 2)")
report.score()
### END HIDDEN TESTS


# %% [markdown] in_consistent_reward_set__intro
# ## Exercise 6 — which rewards explain a policy: `in_consistent_reward_set` ★★ (about 20 min, 12 points)
#
# Ng and Russell (M6-5.1): a deterministic policy `pi_star` (an int array `(S,)` of actions) is
# optimal for the state reward `R` `(S,)` iff for every action `a`
#
# `(P_pi* - P_a) (I - gamma P_pi*)^{-1} R >= 0`  (elementwise, `(S,)`),
#
# with `P_pi*[s, :] = P[s, pi_star[s], :]` and `P_a[s, :] = P[s, a, :]`. Return `True` if
# `pi_star` is optimal for `R`, else `False` (a `bool`; numpy's `np.bool_` is fine too).
# Allow for rounding: accept margins down to `-1e-9`.
#
# Your function must also accept a state-action reward `R` `(S, A)`, e.g. a potential-shaped
# reward `R'[s, a] = R[s, a] + gamma sum_s' P[s, a, s'] Phi[s'] - Phi[s]` (M6-5.2). Then test
# the equivalent condition on action values: evaluate `pi_star` under `R` and require that no
# action beats `pi_star`'s own action in any state by more than `1e-9`.
#
# <details><summary>Hint: the action-value form</summary>
#
# `V = (I - gamma P_pi*)^{-1} r_pi*` with `r_pi*[s] = R[s, pi_star[s]]`, `Q = R + gamma P V`
# `(S, A)`, and `pi_star` is optimal iff `Q[s, pi_star[s]] >= Q[s, a] - 1e-9` for all `s, a`.
# (For a state reward the two forms agree: the margin of (M6-5.1) is
# `(Q[s, pi*] - Q[s, a]) / gamma`.)
#
# </details>
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[zero]` `R = 0` and every constant reward are consistent with *any* policy (ties count):
#   use `>=` with the tolerance, not `>`.
# * `[sign]` `P_pi* - P_a`, not the other way round: `-R` is not consistent with a policy that is
#   strictly optimal for `R`.
# * `[shaping]` A potential-shaped reward `(S, A)` keeps `pi_star` optimal: use its action rewards.
#
# </details>
#
# *Allowed:* numpy. Everything else in course_lib is switched off while graded. *Graded on:*
# optimal and non-optimal policies on random MDPs, scaled and shifted rewards, shaped rewards,
# `R = 0`, against the reference.


# %% in_consistent_reward_set__solution allow=[]
def in_consistent_reward_set(P, pi_star, R, gamma):
    """Ng and Russell's condition (M6-5.1); also for (S, A) rewards such as shaped ones (M6-5.2). Returns a bool."""
    ### BEGIN SOLUTION
    S = P.shape[0]
    P_pi = P[np.arange(S), pi_star]  # (S, S)
    R = np.asarray(R, dtype=float)
    if R.ndim == 1:
        V = np.linalg.solve(np.eye(S) - gamma * P_pi, R)  # (I - gamma P_pi)^{-1} R
        margins = (P_pi @ V)[:, None] - P @ V  # (S, A): (P_pi - P_a) V
        return bool(margins.min() >= -1e-9)
    V = np.linalg.solve(np.eye(S) - gamma * P_pi, R[np.arange(S), pi_star])
    Q = R + gamma * P @ V  # (S, A)
    return bool((Q[np.arange(S), pi_star][:, None] - Q).min() >= -1e-9)
    ### END SOLUTION


# %% in_consistent_reward_set__visible points=3
# Visible tests: R = 0 and constants, -R, shaped and unshaped (S, A) rewards (gamma 0.3 to 0.99), on one random MDP.
report = grading.Report("in_consistent_reward_set", points=3)
_M = grading.random_mdp(5, 6, 3, 0.9)
_R = np.random.default_rng(5).normal(size=6)
_, _pi = mdp.value_iteration(_M.P, _R, 0.9, tol=1e-12)
_pi_star = _pi.argmax(axis=1)


def _ng_call(*args):
    out = report.call(in_consistent_reward_set, *args)
    if not isinstance(out, bool | np.bool_):
        raise grading.GradingFailure(f"in_consistent_reward_set should return a bool; got "
                                     f"{type(out).__name__}")
    return bool(out)


with report.case(f"[zero] {_M.name}, gamma=0.9: R = 0 and R = 3 are consistent with any policy"):
    _zero_ok = _ng_call(_M.P, np.array([0, 1, 2, 0, 1, 2]), np.zeros(6), 0.9)
    if not _zero_ok:
        raise grading.GradingFailure(
            "R = 0 everywhere: every policy is optimal, and every margin is exactly 0 whatever "
            "matrices it is computed with, so only a strict test rejects it: accept margins "
            ">= -1e-9")
    if not _ng_call(_M.P, np.array([0, 1, 2, 0, 1, 2]), np.full(6, 3.0), 0.9):
        raise grading.GradingFailure(
            "R = 3 everywhere: every policy is optimal; you accept R = 0 but reject R = 3, so "
            "your margins for a constant reward are not 0. They are 0 when V = (I - gamma "
            "P_pi*)^{-1} R = 3 / (1 - gamma) in every state and P_pi* - P_a maps a constant to "
            "0: both hold for matrices whose rows sum to 1, P[s, a, :] (not for their "
            "transposes)")
with report.case(f"[sign] {_M.name}: pi* is consistent with R and with 2 R + 1, not with -R"):
    # all three answers first: a flipped sign accepts -R, a test that rejects every state
    # reward does not, and the fingerprints of this case tell the two apart only so
    _got = [(name, _ng_call(_M.P, _pi_star, _Rc, 0.9), want) for name, _Rc, want in
            (("R", _R, True), ("2 R + 1", 2 * _R + 1, True), ("-R", -_R, False))]
    for name, got, want in _got:
        if got != want:
            raise grading.GradingFailure(f"for {name} you return {got}, expected {want}: the "
                                         "margin is (P_pi* - P_a)(I - gamma P_pi*)^{-1} R")
_shaped = _M.R * 0 + _R[:, None] + 0.9 * _M.P @ (3 * np.arange(6.0)) - 3 * np.arange(6.0)[:, None]
# -R plus a bonus for pi*'s own action, large enough to outweigh any future: pi* is optimal
# for it, but not for its mean over the actions (a state reward -R + const)
_bonus = -_R[:, None] + (2 * np.abs(_R).max() / (1 - 0.9) + 1) * np.eye(3)[_pi_star]


def _ref_sa_consistent(P, pi_star, R, gamma):
    """The reference's answer for an (S, A) reward: no action beats pi*'s by more than 1e-9."""
    S = P.shape[0]
    V = mdp.policy_evaluation(P, R, gamma, np.eye(P.shape[1])[pi_star])
    Q = mdp.bellman_backup(P, R, gamma, V)
    return bool((Q[np.arange(S), pi_star][:, None] - Q).min() >= -1e-9)


with report.case(f"[shaping] {_M.name}: the shaped (S, A) reward R + gamma P Phi - Phi keeps pi*"):
    # all the answers first: a dropped gamma and a mean over the actions differ on the bonus
    _got = [_ng_call(_M.P, _pi_star, _Rc, 0.9) for _Rc in (_shaped, -_shaped, _bonus)]
    if not _got[0]:
        raise grading.GradingFailure("potential-based shaping never changes the optimal policy "
                                     "(M6-5.2): pi* must be consistent with the shaped reward")
    if _got[1]:
        raise grading.GradingFailure("-(shaped reward) should not be consistent with pi*")
    if not _got[2]:
        raise grading.GradingFailure(
            "an (S, A) reward -R[s] + B [a = pi*(s)] with a bonus B = "
            f"{2 * np.abs(_R).max() / (1 - 0.9) + 1:.3g} larger than any difference in the "
            "future: pi* is optimal for it, you return False",
            hint="the bonus is in R[s, a], and a mean over the actions loses it")
# (S, A) rewards at other discounts, each with the policy value iteration finds for it there:
# a shaped R, and an unshaped random (S, A) reward with that policy and with one changed action
_sa_cases = []
for _g in (0.3, 0.99):
    _, _pg = mdp.value_iteration(_M.P, _R, _g, tol=1e-12)
    _sa_cases.append((f"shaped R at gamma = {_g}", _g, _pg.argmax(axis=1),
                      repeated_irl.shaped_reward(_M.P, _R, 3 * np.arange(6.0), _g)))
_Rsa = np.random.default_rng(27).normal(size=(6, 3))
for _g in (0.3, 0.5):
    _, _pg = mdp.value_iteration(_M.P, _Rsa, _g, tol=1e-12)
    _pg = _pg.argmax(axis=1)
    _other = _pg.copy()
    _other[0] = (_other[0] + 1) % 3
    _sa_cases += [(f"a random (S, A) reward at gamma = {_g}, its optimal policy", _g, _pg, _Rsa),
                  (f"the same reward at gamma = {_g}, its optimal policy with action "
                   f"{_other[0]} in state 0", _g, _other, _Rsa)]
with report.case(f"{_M.name}: 6 (S, A) rewards at gamma 0.3, 0.5 and 0.99, shaped and unshaped"):
    # every call first, then the first wrong answer: six answers, flipped by different
    # mistakes in different places, are what the fingerprints tell apart
    _got = [(name, _ng_call(_M.P, p, Rc, g), _ref_sa_consistent(_M.P, p, Rc, g))
            for name, g, p, Rc in _sa_cases]
    _wrong = [(name, g, w) for name, g, w in _got if g != w]
    if _wrong:
        name, g, w = _wrong[0]
        more = f" (and {len(_wrong) - 1} more of the 6 wrong)" if len(_wrong) > 1 else ""
        raise grading.GradingFailure(f"{name}: you return {g}, expected {w}{more}")
report.score()


# %% in_consistent_reward_set__hidden points=9
# Hidden tests: random MDPs (gamma 0.5-0.95): optimal / perturbed policies, shaped rewards, against the reference.
grading.require_attempted(in_consistent_reward_set)  # fails until in_consistent_reward_set is written
### BEGIN HIDDEN TESTS
report = grading.Report("in_consistent_reward_set", points=9)


def _ref_consistent(P, pi_star, R, gamma):
    if np.ndim(R) == 1:
        return repeated_irl.in_consistent_reward_set(P, pi_star, R, gamma)
    S = P.shape[0]
    V = mdp.policy_evaluation(P, R, gamma, np.eye(P.shape[1])[pi_star])
    Q = mdp.bellman_backup(P, R, gamma, V)
    return bool((Q[np.arange(S), pi_star][:, None] - Q).min() >= -1e-9)


for seed, gamma in grading.cases("in_consistent_reward_set", gammas=(0.5, 0.8, 0.95)):
    M = grading.random_mdp(seed, 7, 3, gamma)
    rng = np.random.default_rng(seed)
    R = rng.normal(size=7)
    _, pi = mdp.value_iteration(M.P, R, gamma, tol=1e-12)
    pi_star = pi.argmax(axis=1)
    other = pi_star.copy()
    other[rng.integers(7)] = (other[rng.integers(7)] + 1) % 3
    Phi = rng.normal(size=7) * 4
    shaped = repeated_irl.shaped_reward(M.P, R, Phi, gamma)
    bonus = -R[:, None] + (2 * np.abs(R).max() / (1 - gamma) + 1) * np.eye(3)[pi_star]
    # a fingerprint keeps only the first six calls of a case: state rewards and (S, A)
    # rewards in cases of their own
    groups = [
        ("5 state rewards and policies",
         [("R", pi_star, R), ("0.5 R - 2", pi_star, 0.5 * R - 2), ("-R", pi_star, -R),
          ("R = 0", other, np.zeros(7)), ("R, a perturbed policy", other, R)]),
        ("4 (S, A) rewards and policies",
         [("shaped R (S, A)", pi_star, shaped), ("shaped R, a perturbed policy", other, shaped),
          ("-R plus a bonus for pi*'s actions (S, A)", pi_star, bonus),
          ("-(shaped R)", pi_star, -shaped)]),
    ]
    for what, cases in groups:
        with report.case(f"{M.name}, gamma={gamma} (seed={seed}): {what}"):
            # every call first, then the first wrong answer: the answers to all the rewards
            # (not only up to the first wrong one) are what tells the known mistakes apart
            got = [(name, _ng_call(M.P, p, Rc, gamma), _ref_consistent(M.P, p, Rc, gamma))
                   for name, p, Rc in cases]
            wrong = [(name, g, w) for name, g, w in got if g != w]
            if wrong:
                name, g, w = wrong[0]
                more = (f" (and {len(wrong) - 1} more of the {len(cases)} wrong)"
                        if len(wrong) > 1 else "")
                raise grading.GradingFailure(f"{name}: you return {g}, expected {w}{more}")
report.score()
### END HIDDEN TESTS
