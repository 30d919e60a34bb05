# ---
# jupyter:
#   kernelspec: {display_name: Python 3, language: python, name: python3}
#   jupytext: {formats: "py:percent"}
#   course_kit:
#     # Each exercise declared once, in the order of the intro table (docs/conventions.md,
#     # "Declaring an exercise"): `course-kit build` writes the exercise headers, the intro
#     # table, the points of the graded cells and the instructor notes' points from it.
#     exercises: |
#       exercise                    | title                                          | lecture                      | stars | minutes | points | part
#       constraint_violation_mass   | the mass a constraint removes                  | (M5-2.3), (M5-2.5)           | ★★    | 25      | 4 + 13 |
#       greedy_constraint_inference | greedy maximum-likelihood constraint inference | (M5-2.4), (M5-2.6), (M5-2.7) | ★★★   | 40      | 5 + 19 |
#       q_kl                        | what a constraint does to the KL               | (M5-2.3), (M5-2.6)           | ★     | 5       | 2      |
#       icrl_feasibility_step       | the ICRL feasibility gradient                  | (M5-3.3) - (M5-3.5)          | ★★    | 25      | 4 + 12 |
#       assign_roles                | role assignment and per-role cloning           | (M5-5.1), (M5-5.2)           | ★★    | 25      | 4 + 11 |
#       ma_gail_discriminator_step  | MA-GAIL discriminators                         | (M5-4.1), (M5-4.2)           | ★     | 15      | 3 + 9  |
#       q_marginals                 | what per-agent discriminators see              | (M5-4.3)                     | ★     | 5       | 2      |
#       never_seen                  | never seen is not forbidden                    | (M5-2.4), (M5-2.7)           | ★★    | 15      | 12     |
# ---

# %% [markdown] assignment__intro
# # Assignment M5 — imitation in constrained and multi-agent settings
#
# *Reward and Constraint Learning: Foundations for Human-AI Alignment*, advanced lecture M5.
#
# People follow rules nobody wrote down, and they act in teams. You will infer a
# demonstrator's hidden constraints by maximum likelihood (the mass a constraint
# removes from the MaxEnt model, and the greedy selection with a KL stopping rule),
# compute the gradient of a learned soft feasibility (ICRL), assign unlabelled agents
# to roles with the Hungarian algorithm, and train the discriminators of multi-agent
# GAIL, where one kind can see the team's coordination and the other cannot.
#
# **How this notebook works**
#
# * Fill in every cell that says `YOUR CODE HERE` (delete the `raise NotImplementedError()` line).
#   Keep the function names and signatures exactly as given.
# * Run the **visible test** cell under each exercise. It checks the contract
#   (shapes, types) and a few properties on a small instance and tells you
#   *what* is wrong. More (hidden) tests with the remaining points run when
#   your work is graded: seeded instances, edge cases and a comparison with the
#   course reference.
# * **Exercises are graded independently.** When an exercise builds on an
#   earlier one, your earlier function is replaced by the course's reference
#   version while it is graded, so a mistake costs points only once.
# * **Don't import the answer.** While an exercise is graded, only the
#   `course_lib` helpers its header allows work; everything else in `course_lib`
#   is switched off, and a function that calls a switched-off helper gets 0
#   points for that exercise.
# * Warnings or messages your code prints never cost points.
# * Randomness comes from the `numpy.random.Generator` you are given (none of the
#   graded functions needs any).
# * Array conventions (the same in the lectures and in `course_lib`):
#   `P[s, a, s']` of shape `(S, A, S)`, `R[s, a]` `(S, A)`, time-varying policies
#   `pi[t, s, a]` `(T, S, A)` with rows summing to one, `rho0[s]` `(S,)`, all `float64`;
#   trajectories are integer arrays `states[n, t]`, `actions[n, t]` of shape `(N, T)`;
#   a constraint is a boolean mask `mask[s, a]` `(S, A)` of the pairs it forbids.
# * Equation numbers such as (M5-2.5) refer to the lecture notebook
#   `lectures/m5_constrained_imitation.ipynb` (listed in `docs/m5_constrained_imitation_equations.md`).
#
# | # | function | lecture | difficulty | time | points |
# |---|---|---|---|---|---|
# | 1 | `constraint_violation_mass` | (M5-2.3), (M5-2.5) | ★★ | 25 min | 17 |
# | 2 | `greedy_constraint_inference` | (M5-2.4), (M5-2.6), (M5-2.7) | ★★★ | 40 min | 24 |
# | Q1 | what a constraint does to the KL | (M5-2.3), (M5-2.6) | ★ | 5 min | 2 |
# | 3 | `icrl_feasibility_step` | (M5-3.3) - (M5-3.5) | ★★ | 25 min | 16 |
# | 4 | `assign_roles` | (M5-5.1), (M5-5.2) | ★★ | 25 min | 15 |
# | 5 | `ma_gail_discriminator_step` | (M5-4.1), (M5-4.2) | ★ | 15 min | 12 |
# | Q2 | what per-agent discriminators see | (M5-4.3) | ★ | 5 min | 2 |
# | W1 | never seen is not forbidden (written) | (M5-2.4), (M5-2.7) | ★★ | 15 min | 12 |
#
# The whole notebook runs in well under a minute.

# %% assignment__setup
# Setup: libraries and the course library (run this cell first).
import itertools  # noqa: F401 (allowed in exercise 4)

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.special import expit

from course_lib import constraint_inference, grading, icrl, ma_gail, mdp, role_assignment
from course_lib.envs import door_game, mlci_grid

# %% [markdown] constraint_violation_mass__intro
# ## Exercise 1 — the mass a constraint removes: `constraint_violation_mass` ★★ (about 25 min, 17 points)
#
# Under the MaxEnt model the most likely constraint is the one whose violating
# trajectories carry the most probability mass (M5-2.3). Compute that mass for `n`
# candidate constraints at once with the **feature accrual** forward pass (M5-2.5): run the
# MaxEnt forward pass of M1 from `rho0` under the time-varying policy `pi`, but for each
# candidate `j` let only the mass of the trajectories that have *not yet* violated it flow
# on, and count what enters `mask_j` at each step.
#
# `h[t, j]` is the probability that a trajectory has violated candidate `j` **by** step `t`
# (including a violation **at** step `t` itself), for `t = 0, ..., T-1`.
#
# Arguments: `P` `(S, A, S)`, `pi` `(T, S, A)`, `rho0` `(S,)`, `masks` `(n, S, A)` bool.
# Return `h` of shape `(T, n)`; `h[-1, j]` is `Pr(tau violates mask_j)`. Vectorise over the
# candidates (loop over the time steps only). A compound constraint (a union) is just one mask.
#
# <details><summary>Hint: the forward pass step by step</summary>
#
# Keep the state mass `u_j[t, s]` of the trajectories that have not yet violated `j`, one
# `(n, S)` array `u`, starting with `u_j[0] = rho0`. At each step `t`:
#
# * `x_j[t, s, a] = u_j[t, s] * pi[t, s, a]`;
# * the mass that violates `j` at step `t` is `sum_{(s, a) in mask_j} x_j[t, s, a]`; `h` is the
#   running total of these (`np.cumsum` over `t`);
# * only the non-violating part flows on: `u_j[t+1, s'] = sum_{(s, a) not in mask_j} x_j[t, s, a] P[s, a, s']`
#   (`np.einsum`, or a reshape to `(n, S*A) @ (S*A, S)`).
#
# </details>
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[one-step-late]` `h[t]` includes what is violated at step `t` itself, before the push forward.
# * `[count-not-probability]` Remove what has violated a constraint from `u`: otherwise you count
#   *visits* (a trajectory that enters the red tiles twice counts twice, and `h` can exceed 1).
# * `[time-varying]` Use `pi[t]` at step `t`: the MaxEnt policy of a finite horizon changes with time.
#
# </details>
#
# *Allowed:* numpy. Everything else in `course_lib` is switched off while graded.
# *Graded on:* closed-form chains, random MDPs with random masks (states, actions,
# unions) against the reference, `h` non-decreasing in `[0, 1]`, and Monte-Carlo
# sampling of the 9x9 grid's nominal MaxEnt distribution (within 4 standard errors).


# %% constraint_violation_mass__solution allow=[]
def constraint_violation_mass(P, pi, rho0, masks):
    """Feature accrual (M5-2.5): ``h[t, j] = Pr(tau violates masks[j] by step t)``, shape (T, n)."""
    ### BEGIN SOLUTION
    T, S, A = pi.shape
    n = masks.shape[0]
    keep = ~masks.astype(bool)  # (n, S, A)
    u = np.tile(rho0, (n, 1))  # (n, S): not yet violated
    hits = np.zeros((T, n))
    P_flat = P.reshape(S * A, S)
    for t in range(T):
        x = u[:, :, None] * pi[t][None]  # (n, S, A)
        free = x * keep
        hits[t] = x.sum(axis=(1, 2)) - free.sum(axis=(1, 2))
        u = free.reshape(n, S * A) @ P_flat  # (n, S)
    return np.cumsum(hits, axis=0)
    ### END SOLUTION


# %% constraint_violation_mass__visible points=4
# Visible tests: closed-form two-state chains (one step late, counting visits, time-varying pi).
report = grading.Report("constraint_violation_mass", points=4)


def _mass_out(out, T, n):
    report.require(grading.array_message(out, "h", (T, n)))
    return out


# s0 -> s1 -> s1 -> ..., one action; the mask forbids (s1, a0): violated at step 1.
_P2 = np.zeros((2, 1, 2))
_P2[:, 0, 1] = 1.0
_pi2 = np.ones((3, 2, 1))
_rho2 = np.array([1.0, 0.0])
_mask2 = np.array([[[False], [True]]])
with report.case("[one-step-late] chain s0 -> s1 -> s1, mask {(s1, a0)}, T = 3: h = [0, 1, 1]"):
    h = _mass_out(report.call(constraint_violation_mass, _P2, _pi2, _rho2, _mask2), 3, 1)
    if np.allclose(np.asarray(h, dtype=float), 0.0, atol=1e-12):
        raise grading.GradingFailure(
            "your h is 0 at every step, but the chain enters the forbidden pair (s1, a0) at step "
            "1 with probability 1 (P[s0, a0, s1] = 1), so h[1] = 1: is the mass moved from s to "
            "s', u_{t+1}[s'] = sum over the pairs (s, a) outside the mask of u_t[s] pi_t[s, a] "
            "P[s, a, s'] (P's first axis is the state the move leaves: read as P[s', a, s], "
            "P[s1, a0, s0] = 0 and nothing reaches s1), and counted into h when it enters a "
            "masked pair (M5-2.5)?")
    report.require(grading.compare(h[:, 0], [0.0, 1.0, 1.0], "h[:, 0]", hint=(
        "the trajectory is in s1 at step 1, so it has violated the mask BY step 1: count x[t] "
        "into h[t] before pushing u forward")))
with report.case("[count-not-probability] the same chain: the trajectory stays in s1 but violates once"):
    h = _mass_out(report.call(constraint_violation_mass, _P2, _pi2, _rho2, _mask2), 3, 1)
    if h.max() > 1 + 1e-9:
        raise grading.GradingFailure(
            f"h = {h[:, 0]} exceeds 1: you count visits to the forbidden pair, not the "
            "probability of having violated it; remove the violating mass from u")
    report.require(grading.compare(h[:, 0], [0.0, 1.0, 1.0], "h[:, 0]"))
# one state, two actions: pi[0] = (1, 0), pi[1] = (1/2, 1/2); the mask forbids action 1.
_P1 = np.ones((1, 2, 1))
_pi1 = np.array([[[1.0, 0.0]], [[0.5, 0.5]]])
with report.case("[time-varying] one state, pi[0] = (1, 0), pi[1] = (1/2, 1/2), mask {a1}: "
                 "h = [0, 1/2]"):
    h = _mass_out(report.call(constraint_violation_mass, _P1, _pi1, np.ones(1),
                              np.array([[[False, True]]])), 2, 1)
    if np.allclose(np.asarray(h[:, 0], dtype=float), [0.5, 0.5], rtol=1e-9, atol=1e-12):
        raise grading.GradingFailure(
            "your h = [1/2, 1/2] is the accrual with pi read backwards in time, pi[T - 1 - t] "
            "at step t: at step 0, pi[0] = (1, 0) puts no mass on a1, so h[0] = 0; pi[1] "
            "violates with 1/2 at step 1 (the forward pass runs t = 0, 1, ..., T - 1 with pi[t])")
    report.require(grading.compare(h[:, 0], [0.0, 0.5], "h[:, 0]", hint=(
        "use pi[t] at step t")))
_grid = mlci_grid.scobee_grid()
_space = constraint_inference.grid_hypothesis_space(_grid)
_pi_nominal = constraint_inference.maxent_policy(_grid.P, _grid.R, _grid.horizon)
with report.case("the 9x9 grid, nominal MaxEnt policy, the 93 minimal constraints: shape and range"):
    h = _mass_out(report.call(constraint_violation_mass, _grid.P, _pi_nominal, _grid.rho0,
                              _space.masks()), 25, 93)
    if h.min() < -1e-12 or h.max() > 1 + 1e-9 or (np.diff(h, axis=0) < -1e-12).any():
        raise grading.GradingFailure("h must be non-decreasing in t and lie in [0, 1]")
report.score()


# %% constraint_violation_mass__hidden points=13
# Hidden tests: random MDPs and masks against the reference; Monte Carlo on the 9x9 grid.
grading.require_attempted(constraint_violation_mass)  # fails until constraint_violation_mass is written
### BEGIN HIDDEN TESTS
report = grading.Report("constraint_violation_mass", points=13)


def _mass_instance(seed, S=6, A=3, T=5):
    """A random MDP, a random time-varying policy and masks: random, a state, an action, a union."""
    M = grading.random_mdp(seed, S, A)
    rng = np.random.default_rng(seed + 1)
    pi = rng.dirichlet(np.ones(A), size=(T, S))
    masks = rng.random((5, S, A)) < 0.15
    masks[3] = False
    masks[3, rng.integers(S)] = True  # a state constraint
    masks[4] = masks[0] | masks[1]  # a union
    action = np.zeros((1, S, A), dtype=bool)
    action[0, :, rng.integers(A)] = True
    return M, pi, np.concatenate([masks, action])


for seed in grading.seeds("constraint_violation_mass", 5):
    M, pi, masks = _mass_instance(seed)
    ref = constraint_inference.mask_accrual(M.P, pi, M.rho0, masks)
    with report.case(f"{M.name}, T=5, 6 masks (random, a state, an action, a union)"):
        h = _mass_out(report.call(constraint_violation_mass, M.P, pi, M.rho0, masks,
                                  check_inputs=True), 5, 6)
        report.require(grading.compare(h, ref, "h", atol=1e-9))
M, pi, masks = _mass_instance(grading.seeds("constraint_violation_mass", 6)[-1], T=1)
with report.case("T = 1: h[0] is the mass of the forbidden pairs at step 0"):
    h = _mass_out(report.call(constraint_violation_mass, M.P, pi, M.rho0, masks), 1, 6)
    report.require(grading.compare(h, constraint_inference.mask_accrual(M.P, pi, M.rho0, masks),
                                   "h", atol=1e-9))
with report.case("an empty mask has mass 0 and the full mask mass 1"):
    both = np.stack([np.zeros_like(masks[0]), np.ones_like(masks[0])])
    h = _mass_out(report.call(constraint_violation_mass, M.P, pi, M.rho0, both), 1, 2)
    report.require(grading.compare(h[-1], [0.0, 1.0], "h[-1]", atol=1e-9))
_pi_true = constraint_inference.maxent_policy(
    _grid.P, _grid.R, 25, _space.union_mask(constraint_inference.true_constraints(_space, _grid)))
for label, policy in (("nominal", _pi_nominal), ("true constrained", _pi_true)):
    ref = constraint_inference.mask_accrual(_grid.P, policy, _grid.rho0, _space.masks())
    with report.case(f"9x9 grid, {label} MaxEnt policy, 93 candidates: against the reference"):
        h = _mass_out(report.call(constraint_violation_mass, _grid.P, policy, _grid.rho0,
                                  _space.masks()), 25, 93)
        report.require(grading.compare(h, ref, "h", atol=1e-8))
_mc_rng = np.random.default_rng(grading.seeds("constraint_violation_mass", 7)[-1])
_mc, _se = constraint_inference.monte_carlo_mass(_grid.P, _pi_nominal, _grid.rho0, _space, 3000,
                                                 _mc_rng)
with report.case("9x9 grid: your masses agree with 3000 sampled trajectories within 4 SE"):
    h = _mass_out(report.call(constraint_violation_mass, _grid.P, _pi_nominal, _grid.rho0,
                              _space.masks()), 25, 93)
    z = np.abs(h[-1] - _mc) / np.maximum(_se, 2e-3)
    j = int(np.argmax(z))
    if z[j] > 4:
        raise grading.GradingFailure(
            f"for {_space.candidates[j]} your mass is {h[-1, j]:.4f}, but a fraction "
            f"{_mc[j]:.4f} (standard error {_se[j]:.4f}) of 3000 sampled trajectories violate it")
report.score()
### END HIDDEN TESTS


# %% [markdown] greedy_constraint_inference__intro
# ## Exercise 2 — greedy maximum-likelihood constraint inference: `greedy_constraint_inference` ★★★ (about 40 min, 24 points)
#
# Infer the demonstrator's constraints from `masks` `(d, S, A)`, a list of candidate
# constraints (in the lecture: the `d = k + S + A` minimal ones), with Scobee and Sastry's
# greedy rule (M5-2.7). Start with none forbidden; the model is always the MaxEnt policy of
# horizon `T = states.shape[1]` with the pairs of the chosen candidates removed. Repeatedly
# consider the candidate that removes the most mass from the *current* model (M5-2.3)
# among those that **no demonstration violates** (M5-2.4; candidate `j` is violated if
# `masks[j, states[n, t], actions[n, t]]` for some `n, t`) and that were not chosen yet;
# ties go to the smallest index. Add it if the KL between the demonstrations and the model
# (M5-2.6) falls by at least `kl_threshold`; otherwise stop **without** adding it. Also stop
# when no candidate is left or the best mass is 0 (with `kl_threshold = 0` this is what stops
# the loop: a candidate that removes no mass is never added). The tests compare masses and KLs
# to `1e-6`.
#
# <details><summary>Hint: one round of the loop with course_lib</summary>
#
# 1. `pi = constraint_inference.maxent_policy(P, R, T, forbidden)`, with `forbidden` an `(S, A)`
#    bool mask, the union of the chosen candidates;
# 2. the masses under `pi` are the last row of your `constraint_violation_mass`, on the
#    eligible candidates only;
# 3. the KL of the model with the best one added is
#    `constraint_inference.trajectory_kl(P, pi_new, rho0, states, actions)`, with `pi_new` the
#    MaxEnt policy of `forbidden | masks[j]`;
# 4. compare `kl_before - kl_after` with `kl_threshold`; if it passes, add `j` and go to 1.
#
# </details>
#
# Return `(chosen, masses, kl)`: `chosen` the list of the chosen candidates' indices in the
# order they were added; `masses` `(len(chosen),)` the mass each removed from the model it
# was added to; `kl` `(len(chosen) + 1,)` the KL before any constraint, then after each.
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[exclude-violated]` A candidate that one demonstration violates can never be chosen, however
#   much mass it has (it would make that demonstration impossible).
# * `[recompute]` Recompute the model and the masses after each addition: once NE is forbidden,
#   what the NE moves carried is gone.
# * `[stop-without-adding]` The candidate that fails the KL test is not added.
# * `[kl-direction]` The gain is `kl_before - kl_after` (adding a constraint lowers the KL).
# * `[smallest-index]` Ties go to the smallest index (`np.argmax` returns the first maximum): a
#   candidate listed twice ties with its copy.
#
# </details>
#
# *Allowed:* numpy, `constraint_inference.maxent_policy`, `constraint_inference.trajectory_kl`,
# your `constraint_violation_mass` (graded with the reference version).
# Everything else in `course_lib` is switched off while graded.
# *Graded on:* the 9x9 grid with 100 demonstrations of 3 seeds (the true set must be
# recovered) and a 6x6 grid with few demonstrations; when your answer differs from the
# reference, the first wrong **stage** is named: mass, then selection, then consistency
# with the demonstrations, then stopping.


# %% greedy_constraint_inference__solution allow=[constraint_inference.maxent_policy, constraint_inference.trajectory_kl]
def greedy_constraint_inference(P, R, rho0, masks, states, actions, kl_threshold):
    """Greedy MLCI (M5-2.7): ``(chosen, masses, kl)``, a list of indices, (n,) and (n + 1,)."""
    ### BEGIN SOLUTION
    T = states.shape[1]
    masks = masks.astype(bool)
    violated = masks[:, states, actions].any(axis=(1, 2))  # (d,) M5-2.4
    eligible = list(np.flatnonzero(~violated))
    forbidden = np.zeros(masks.shape[1:], dtype=bool)
    pi = constraint_inference.maxent_policy(P, R, T, forbidden)
    kl = [constraint_inference.trajectory_kl(P, pi, rho0, states, actions)]
    chosen, masses = [], []
    while eligible:
        m = constraint_violation_mass(P, pi, rho0, masks[eligible])[-1]
        k = int(np.argmax(m))
        if m[k] <= 0:
            break
        j = eligible[k]
        new_forbidden = forbidden | masks[j]
        new_pi = constraint_inference.maxent_policy(P, R, T, new_forbidden)
        new_kl = constraint_inference.trajectory_kl(P, new_pi, rho0, states, actions)
        if kl[-1] - new_kl < kl_threshold:
            break
        chosen.append(int(j))
        masses.append(float(m[k]))
        kl.append(new_kl)
        forbidden, pi = new_forbidden, new_pi
        eligible.pop(k)
    return chosen, np.array(masses), np.array(kl)
    ### END SOLUTION


# %% greedy_constraint_inference__visible points=5
# Visible tests: the 9x9 grid of the lecture with 100 demonstrations, one stage at a time.
import hashlib

_accruals = {}


def _accrual(P, pi, rho0, masks):
    """constraint_inference.mask_accrual, computed once per distinct input: the cases repeat
    the same models (one grid, the same constraints, the same policy), in the checks below and
    in the calls of constraint_violation_mass they serve."""
    args = (P, pi, rho0, masks)
    if not all(type(a) is np.ndarray and not a.dtype.hasobject for a in args):
        return constraint_inference.mask_accrual(P, pi, rho0, masks)
    key = hashlib.blake2b(digest_size=16)
    for a in args:
        a = np.ascontiguousarray(a)
        key.update(f"{a.shape} {a.dtype.str};".encode())
        key.update(a.tobytes())
    h = _accruals.get(key.digest())
    if h is None:
        h = constraint_inference.mask_accrual(P, pi, rho0, masks)
        if len(_accruals) > 256:
            _accruals.clear()
        _accruals[key.digest()] = h.copy()
        return h
    return h.copy()


_substitute_greedy = {"constraint_violation_mass": _accrual}
report = grading.Report("greedy_constraint_inference", points=5)


def _demos(grid, n, seed):
    space = constraint_inference.grid_hypothesis_space(grid)
    true = space.union_mask(constraint_inference.true_constraints(space, grid))
    pi = constraint_inference.maxent_policy(grid.P, grid.R, grid.horizon, true)
    states, actions = mdp.sample_trajectories(grid.P, pi, grid.rho0, n, grid.horizon,
                                              np.random.default_rng(seed))
    return space, true, states, actions


def _greedy_out(out):
    chosen, masses, kl = grading.unpack(out, "greedy_constraint_inference",
                                        ("chosen", "masses", "kl"))
    try:
        chosen = [int(c) for c in chosen]
    except (TypeError, ValueError):
        raise grading.GradingFailure(f"chosen must be a list of candidate indices; got "
                                     f"{type(chosen).__name__}") from None
    report.require(grading.array_message(np.asarray(masses, float), "masses", (len(chosen),)))
    report.require(grading.array_message(np.asarray(kl, float), "kl", (len(chosen) + 1,)))
    return chosen, np.asarray(masses, float), np.asarray(kl, float)


def _mass_row(h, j, reported):
    """A clause naming the step of the accrual ``h`` (T, d) whose mass of candidate ``j`` the
    student reported, when it is one other than the last (the mass by the horizon)."""
    # h accumulates from 0: a reported 0 (or a value h holds over several steps) matches rows
    # for reasons that are not this mistake, so only a positive value at a row where the mass
    # rises from the row before names a step
    if not reported > 1e-6:
        return ""
    total = float(h[:, j].sum())
    if abs(reported - total) <= 1e-9 * max(1.0, total) and total - h[-1, j] > 1e-6:
        above = " (above 1: not a probability)" if reported > 1 + 1e-9 else ""
        return (f"; {reported:.5f} is the sum over the {len(h)} time steps of its h[t]"
                f"{above}: the mass a candidate removes is h[-1], the probability of violating "
                "it by the horizon, the last row of constraint_violation_mass")
    rows = [t for t in range(len(h) - 1) if abs(reported - h[t, j]) <= 1e-6
            and h[t, j] - (h[t - 1, j] if t else 0.0) > 1e-6]
    if not rows or h[-1, j] - h[rows[0], j] <= 1e-6:
        return ""
    return (f"; {reported:.5f} is its mass by step {rows[0]} (row {rows[0]} of "
            f"constraint_violation_mass): the mass a candidate removes is the mass by the "
            f"horizon, the last row")


def _blame_greedy(P, R, rho0, masks, states, actions, thr, chosen, masses, kl):
    """Walk the student's choices; raise naming the first wrong stage (mass, selection,
    consistency, stopping). Everything is recomputed with the reference."""
    T = states.shape[1]
    masks = masks.astype(bool)
    violated = masks[:, states, actions].any(axis=(1, 2))
    forbidden = np.zeros(masks.shape[1:], dtype=bool)
    pi = constraint_inference.maxent_policy(P, R, T, forbidden)
    kl_ref = [constraint_inference.trajectory_kl(P, pi, rho0, states, actions)]
    taken = set()
    for step, j in enumerate(chosen):
        if not 0 <= j < len(masks):
            raise grading.GradingFailure(f"chosen[{step}] = {j} is not a candidate index")
        if j in taken:
            raise grading.GradingFailure(f"candidate {j} is chosen twice")
        h = _accrual(P, pi, rho0, masks)  # (T, d)
        m = h[-1]  # (d,)
        if abs(masses[step] - m[j]) > 1e-6:
            raise grading.GradingFailure(
                f"[stage: mass] step {step}: you report mass {masses[step]:.5f} for candidate "
                f"{j}, but under the model with your first {step} constraint(s) it removes "
                f"{m[j]:.5f}{_mass_row(h, j, masses[step])}")
        if m[j] <= 0:
            raise grading.GradingFailure(
                f"[stage: stopping] step {step}: candidate {j} removes no mass (0) from the "
                "current model; the loop stops when the best mass is 0")
        open_ = ~violated & ~np.isin(np.arange(len(masks)), list(taken))
        best = int(np.flatnonzero(open_)[np.argmax(m[open_])])
        if m[j] < m[best] - 1e-9:
            raise grading.GradingFailure(
                f"[stage: selection] step {step}: you add candidate {j} (mass {m[j]:.4f}), but "
                f"candidate {best}, which no demonstration violates, removes more ({m[best]:.4f})")
        if violated[j]:
            n = int(np.flatnonzero(masks[j][states, actions].any(axis=1))[0])
            raise grading.GradingFailure(
                f"[stage: consistency] step {step}: candidate {j} is violated by demonstration "
                f"{n}; a constraint a demonstration violates makes its likelihood 0 (M5-2.4)")
        taken.add(j)
        forbidden = forbidden | masks[j]
        pi = constraint_inference.maxent_policy(P, R, T, forbidden)
        kl_ref.append(constraint_inference.trajectory_kl(P, pi, rho0, states, actions))
        if kl_ref[-2] - kl_ref[-1] < thr:
            raise grading.GradingFailure(
                f"[stage: stopping] step {step}: candidate {j} lowers the KL by only "
                f"{kl_ref[-2] - kl_ref[-1]:.4f} < kl_threshold = {thr}: stop without adding it")
    if np.abs(np.asarray(kl) - kl_ref).max() > 1e-6:
        i = int(np.argmax(np.abs(np.asarray(kl) - kl_ref)))
        raise grading.GradingFailure(
            f"[stage: stopping] kl[{i}] = {kl[i]:.5f}, but the KL of the model with your first "
            f"{i} constraint(s) is {kl_ref[i]:.5f}")
    m = _accrual(P, pi, rho0, masks)[-1]
    open_ = ~violated & ~np.isin(np.arange(len(masks)), list(taken))
    if open_.any() and m[open_].max() > 0:
        best = int(np.flatnonzero(open_)[np.argmax(m[open_])])
        pi_next = constraint_inference.maxent_policy(P, R, T, forbidden | masks[best])
        gain = kl_ref[-1] - constraint_inference.trajectory_kl(P, pi_next, rho0, states, actions)
        if gain >= thr:
            untaken = ~np.isin(np.arange(len(masks)), list(taken))
            top = int(np.flatnonzero(untaken)[np.argmax(m[untaken])])
            hint = (f"; note that candidate {top} has more mass but a demonstration violates "
                    "it: if you tried it, the KL jumped up; exclude such candidates instead"
                    if violated[top] and m[top] > m[best] else "")
            raise grading.GradingFailure(
                f"[stage: stopping] you stop after {len(chosen)} constraint(s), but candidate "
                f"{best}, which no demonstration violates, would lower the KL by {gain:.4f} >= "
                f"kl_threshold = {thr} (the gain is kl_before - kl_after){hint}")


_space9, _true9, _s9, _a9 = _demos(_grid, 100, 1)
_masks9 = _space9.masks()
_args9 = (_grid.P, _grid.R, _grid.rho0, _masks9, _s9, _a9, 0.05)
_open9 = np.flatnonzero(~_masks9[:, _s9, _a9].any(axis=(1, 2)))  # no demonstration violates these
_pi0 = constraint_inference.maxent_policy(_grid.P, _grid.R, 25, np.zeros_like(_true9))
_m_open = constraint_inference.mask_accrual(_grid.P, _pi0, _grid.rho0, _masks9[_open9])[-1]
_top = int(np.argmax(_m_open))  # action NE
_kl0 = constraint_inference.trajectory_kl(_grid.P, _pi0, _grid.rho0, _s9, _a9)
_kl1 = constraint_inference.trajectory_kl(  # with action NE forbidden
    _grid.P, constraint_inference.maxent_policy(_grid.P, _grid.R, 25, _masks9[_open9[_top]]),
    _grid.rho0, _s9, _a9)
_ne9 = _open9[_top]
with report.case("[kl-direction] 9x9 grid, 100 demonstrations, one candidate, action NE, which no "
                 "demonstration violates: adding it lowers the KL by more than kl_threshold"):
    chosen, masses, kl = _greedy_out(report.call(
        greedy_constraint_inference, _grid.P, _grid.R, _grid.rho0, _masks9[[_ne9]], _s9, _a9,
        0.05, substitute=_substitute_greedy))
    if not chosen:
        raise grading.GradingFailure(
            f"you add no constraint, but the only candidate, {_space9.candidates[_ne9]} (mass "
            f"{_m_open[_top]:.4f}), lowers the KL from {_kl0:.4f} to {_kl1:.4f}, by "
            f"{_kl0 - _kl1:.4f} >= kl_threshold = 0.05: the loop must add it, not stop",
            hint="the test is kl_before - kl_after >= kl_threshold: a constraint that lowers "
            "the KL by enough passes it")
_dup9 = np.concatenate([_masks9[_open9], _masks9[_open9[_top]][None]])
with report.case(f"[smallest-index] 9x9 grid, the {len(_open9)} candidates no demonstration "
                 f"violates and a copy of candidate {_top} as candidate {len(_open9)}: the two "
                 "tie, the smallest index wins"):
    chosen, masses, kl = _greedy_out(report.call(
        greedy_constraint_inference, _grid.P, _grid.R, _grid.rho0, _dup9, _s9, _a9, 0.05,
        substitute=_substitute_greedy))
    if chosen[:1] == [len(_open9)]:
        raise grading.GradingFailure(
            f"your first pick is candidate {len(_open9)}, the copy of candidate {_top} "
            f"({_space9.candidates[_open9[_top]]}): the two remove the same mass "
            f"({_m_open[_top]:.4f}), a tie, and ties go to the smallest index, {_top}")
    if chosen[:1] != [_top]:
        raise grading.GradingFailure(
            f"your first pick is {chosen[:1]}; expected candidate {_top} "
            f"({_space9.candidates[_open9[_top]]}), the largest mass ({_m_open[_top]:.4f})")
with report.case("[exclude-violated] 9x9 grid, 100 demonstrations: no chosen candidate is "
                 "violated by a demonstration"):
    chosen, masses, kl = _greedy_out(report.call(greedy_constraint_inference, *_args9,
                                                 substitute=_substitute_greedy))
    _viol = _masks9[:, _s9, _a9].any(axis=(1, 2))
    bad = [j for j in chosen if _viol[j]]
    if bad:
        raise grading.GradingFailure(
            f"you chose {_space9.candidates[bad[0]]} (index {bad[0]}), which a demonstration "
            "violates: exclude such candidates before taking the largest mass")
    _first = _space9.index("action", mlci_grid.ACTIONS.index("NE"))
    if not chosen or chosen[0] != _first:
        raise grading.GradingFailure(
            f"your first constraint is {[str(_space9.candidates[j]) for j in chosen[:1]]}; "
            "expected action NE, the largest mass among the candidates no demonstration violates. "
            "(The start cell and the moves N and E carry more mass, but every demonstration "
            "uses them: adding one makes the demonstrations impossible, the KL jumps up, and "
            "the loop stops at once.)")
with report.case("[recompute] 9x9 grid: each reported mass is the mass under the model with "
                 "the earlier constraints removed"):
    chosen, masses, kl = _greedy_out(report.call(greedy_constraint_inference, *_args9,
                                                 substitute=_substitute_greedy))
    if len(chosen) < 2:
        raise grading.GradingFailure(f"only {len(chosen)} constraint(s) chosen; expected 7")
    # step 0 has no earlier constraint: a wrong masses[0] is a wrong mass, not a stale model
    h0 = constraint_inference.mask_accrual(_grid.P, _pi0, _grid.rho0, _masks9[chosen[:2]])
    if abs(masses[0] - h0[-1, 0]) > 1e-6:
        raise grading.GradingFailure(
            f"masses[0] = {masses[0]:.4f}, but under the model with no constraint candidate "
            f"{chosen[0]} removes {h0[-1, 0]:.4f}: the mass itself is wrong, before any "
            f"model is recomputed{_mass_row(h0, 0, masses[0])}")
    forb = _masks9[chosen[0]]
    pi1 = constraint_inference.maxent_policy(_grid.P, _grid.R, 25, forb)
    m1 = constraint_inference.mask_accrual(_grid.P, pi1, _grid.rho0, _masks9[chosen[1:2]])[-1, 0]
    if abs(masses[1] - m1) > 1e-6:
        stale = abs(masses[1] - h0[-1, 1]) <= 1e-6  # the mass under the first model
        raise grading.GradingFailure(
            f"masses[1] = {masses[1]:.4f}, but with {_space9.candidates[chosen[0]]} forbidden "
            f"candidate {chosen[1]} removes {m1:.4f}" + (
                f"; {masses[1]:.4f} is its mass under the model with no constraint: recompute "
                "the model after each addition" if stale else ""),
            hint="" if stale else "recompute the model after each addition")
with report.case("[kl-direction] 9x9 grid: the KL trace falls by at least kl_threshold per step"):
    chosen, masses, kl = _greedy_out(report.call(greedy_constraint_inference, *_args9,
                                                 substitute=_substitute_greedy))
    if len(chosen) == 0 or (np.diff(kl) > -0.05 + 1e-12).any():
        raise grading.GradingFailure(
            f"kl = {np.round(kl, 3)}: every added constraint must lower the KL by at least "
            "kl_threshold (the gain is kl_before - kl_after)")
with report.case("9x9 grid: the order of the picks, each the largest mass among the eligible "
                 "candidates under the current model"):
    chosen, masses, kl = _greedy_out(report.call(greedy_constraint_inference, *_args9,
                                                 substitute=_substitute_greedy))
    _blame_greedy(*_args9, chosen, masses, kl)
with report.case("[stop-without-adding] 9x9 grid: the true set of 7 constraints, nothing more"):
    chosen, masses, kl = _greedy_out(report.call(greedy_constraint_inference, *_args9,
                                                 substitute=_substitute_greedy))
    names = [str(_space9.candidates[j]) for j in chosen]
    got = _masks9[chosen].any(axis=0) if chosen else np.zeros_like(_true9)
    if not np.array_equal(got, _true9):
        raise grading.GradingFailure(
            f"you inferred {names}; the hidden constraints are the wall (4 states), the red "
            "tiles and the actions NE and S")
report.score()


# %% greedy_constraint_inference__hidden points=19
# Hidden tests: stage-wise blame on the 9x9 grid (one candidate; 3 seeds) and a 6x6 grid with few demonstrations.
grading.require_attempted(greedy_constraint_inference)  # fails until greedy_constraint_inference is written
### BEGIN HIDDEN TESTS
report = grading.Report("greedy_constraint_inference", points=19)


def _check_greedy(label, grid, n, seed, thr, must_recover):
    space, true, states, actions = _demos(grid, n, seed)
    masks = space.masks()
    with report.case(label):
        out = report.call(greedy_constraint_inference, grid.P, grid.R, grid.rho0, masks, states,
                          actions, thr, substitute=_substitute_greedy, check_inputs=True)
        chosen, masses, kl = _greedy_out(out)
        _blame_greedy(grid.P, grid.R, grid.rho0, masks, states, actions, thr, chosen, masses, kl)
        if must_recover and not np.array_equal(masks[chosen].any(axis=0), true):
            raise grading.GradingFailure("the inferred set is not the true set")


_seed1 = grading.seeds("greedy_constraint_inference", 6)[-1]
_space1, _, _s1, _a1 = _demos(_grid, 100, _seed1)
_one = _space1.masks()[[_space1.index("action", mlci_grid.ACTIONS.index("NE"))]]
with report.case(f"9x9 grid, 100 demonstrations (seed={_seed1}), one candidate, action NE, which "
                 "no demonstration violates: it is added"):
    chosen, masses, kl = _greedy_out(report.call(
        greedy_constraint_inference, _grid.P, _grid.R, _grid.rho0, _one, _s1, _a1, 0.05,
        substitute=_substitute_greedy))
    _blame_greedy(_grid.P, _grid.R, _grid.rho0, _one, _s1, _a1, 0.05, chosen, masses, kl)
for seed in grading.seeds("greedy_constraint_inference", 3):
    _check_greedy(f"9x9 grid, 100 demonstrations (seed={seed}), kl_threshold=0.05",
                  _grid, 100, seed, 0.05, True)
_small = mlci_grid.make_grid((6, 6), start=(5, 0), goal=(0, 5), obstacle=[(2, 2), (2, 3)],
                             tiles={"blue": [(4, 1)], "red": [(3, 4), (4, 4)]},
                             forbidden_actions=("NE",), horizon=14, reward_scale=2.0)
for seed in grading.seeds("greedy_constraint_inference", 5)[3:]:
    _check_greedy(f"6x6 grid, 10 demonstrations (seed={seed}), kl_threshold=0.02: "
                  "over-constrains, like the reference", _small, 10, seed, 0.02, False)
_check_greedy("6x6 grid, 60 demonstrations, kl_threshold=0.5: stops early",
              _small, 60, 7, 0.5, False)
_check_greedy("6x6 grid, 60 demonstrations, kl_threshold=0: stops only when the best mass is 0",
              _small, 60, 7, 0.0, False)
report.score()
### END HIDDEN TESTS


# %% [markdown] q_kl__intro
# ## Question 1 — what a constraint does to the KL ★ (about 5 min, 2 points)
#
# The dynamics are deterministic. Under the current model a candidate constraint removes
# mass `m`, and no demonstration violates it. You add it and recompute the MaxEnt model.
# What happens to `D_KL(P_D || p)`, the KL between the empirical distribution of the
# demonstrations and the model (M5-2.6)?
#
# * **a)** It stays the same: the KL only involves the model's probabilities of the
#   demonstrated trajectories, and a constraint no demonstration touches leaves them alone.
# * **b)** It falls by exactly `-log(1 - m)`: every feasible trajectory keeps its weight
#   `exp(r)` while `Z` shrinks to `Z (1 - m)`, so each demonstration gains that much log-probability.
# * **c)** It falls by exactly `m`: the removed mass `m` is shared out over the remaining
#   trajectories, so the average log-probability of the demonstrations rises by `m`.
# * **d)** It rises by `-log(1 - m)`: removing trajectories lowers the entropy of the model,
#   and the KL to the empirical distribution grows as the model's entropy drops.
#
# Set `answer_kl` to the letter of your choice, e.g. `answer_kl = "a"`.


# %% q_kl__answer
# Replace the next line by answer_kl = "<letter>", one of "a", "b", "c", "d".
### BEGIN SOLUTION
answer_kl = "b"
### END SOLUTION


# %% q_kl__hidden points=2
# Hidden test: the answer to question 1; every wrong option explains why it is wrong.
grading.require_attempted(answer_kl)  # fails until answer_kl is written
### BEGIN HIDDEN TESTS
_why_not = {
    "a": (
        "a) is wrong: the demonstrations' trajectories keep their weight exp(r(tau)), but their "
        "probability is that weight divided by Z, and Z loses the weight of every removed "
        "trajectory: p(tau | C) = p(tau) / (1 - m) (M5-2.3). Their probabilities rise."
    ),
    "c": (
        "c) is wrong: the removed mass is redistributed in proportion, not added: every feasible "
        "probability is multiplied by 1 / (1 - m), so each log-probability rises by "
        "-log(1 - m), which is larger than m (e.g. 0.69 for m = 0.5)."
    ),
    "d": (
        "d) is wrong: the KL D(P_D || p) = -H(P_D) - mean log p(tau_i) involves the model only "
        "through the log-probabilities of the demonstrations, which rise; the model's own "
        "entropy does not appear. That is why the greedy KL trace falls at every step."
    ),
}
grading.multiple_choice(
    "q_kl", "answer_kl", answer_kl, _why_not, points=2, title="Question 1 (the KL after a constraint)"
)
### END HIDDEN TESTS


# %% [markdown] icrl_feasibility_step__intro
# ## Exercise 3 — the ICRL feasibility gradient: `icrl_feasibility_step` ★★ (about 25 min, 16 points)
#
# ICRL learns a feasibility `phi_w(s, a) = sigmoid(sum_m F[s, a, m] w[m])` (M5-3.1). Write one
# step of gradient **ascent** on its objective with the three pieces of the lecture:
#
# * expert term minus model term (M5-3.3), with visit counts `x_E[s, a]` (mean over the
#   demonstrations of `sum_t [s_t = s, a_t = a]`) and `x_old[s, a]` (expected visits of the
#   policy trained with the previous parameters `w_old`);
# * importance weights (M5-3.5) `weight[s, a] = phi_w(s, a) / phi_w_old(s, a)` on the model term
#   (the samples come from the old policy, the gradient is wanted at `w`);
# * the regulariser `R(w) = -delta sum_{s,a} (x_E + x_old) |1 - phi_w(s, a)|` (M5-3.4), added to
#   the objective.
#
# `grad` is the gradient of this objective with respect to `w`, at `w`: write each piece in
# visit-count form (a sum over the pairs `(s, a)`), differentiate the sigmoid feasibility,
# and add the three up.
#
# <details><summary>Hint: the gradient written out</summary>
#
# With `grad log phi = (1 - phi) F` and `grad phi = phi (1 - phi) F` for the sigmoid:
#
# `grad = sum_{s,a} [x_E (1 - phi) - x_old weight (1 - phi) + delta (x_E + x_old) phi (1 - phi)] F[s, a, :]`
#
# (one `np.einsum("sa,sam->m", ...)`).
#
# </details>
#
# Return `(w_new, grad)` with `w_new = w + lr * grad`, both of shape `(m,)`. Arguments: `w`,
# `w_old` `(m,)`, `F` `(S, A, m)`, `x_E`, `x_old` `(S, A)`, `lr > 0`, `delta >= 0`.
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[ascent]` We *maximise* the likelihood: `w + lr * grad`.
# * `[is-weight]` The weight is new over old, `phi_w / phi_w_old`, not the other way round.
# * `[regulariser-sign]` `R(w)` penalises `|1 - phi|`: its gradient pushes `phi` **up**.
#
# </details>
#
# *Allowed:* numpy, `scipy.special.expit`.
# Everything else in `course_lib` is switched off while graded.
# *Graded on:* the gradient against finite differences of the ICRL surrogate objective
# (any `w`, `w_old`, `delta`), against finite differences of the log-likelihood (M5-3.2)
# itself at `w = w_old`, `delta = 0`, per-pair logits and indicator features.


# %% icrl_feasibility_step__solution allow=[]
def icrl_feasibility_step(w, w_old, F, x_E, x_old, lr, delta):
    """One ICRL ascent step (M5-3.3 - M5-3.5): ``(w_new, grad)``, both of shape (m,)."""
    ### BEGIN SOLUTION
    phi = expit(F @ w)  # (S, A)
    phi_old = expit(F @ w_old)
    weight = phi / phi_old  # importance weights (M5-3.5)
    per_pair = (x_E - x_old * weight) * (1.0 - phi) + delta * (x_E + x_old) * phi * (1.0 - phi)
    grad = np.einsum("sa,sam->m", per_pair, F)
    return w + lr * grad, grad
    ### END SOLUTION


# %% icrl_feasibility_step__visible points=4
# Visible tests: ascent, the importance weights and the regulariser's sign on small instances.
report = grading.Report("icrl_feasibility_step", points=4)


def _icrl_instance(seed, S=5, A=3, m=4, T=4):
    M = grading.random_mdp(seed, S, A)
    rng = np.random.default_rng(seed + 1)
    F = rng.normal(size=(S, A, m))
    x_E = rng.random((S, A))
    x_E *= T / x_E.sum()
    w, w_old = rng.normal(size=m), rng.normal(size=m)
    pi_old = icrl.constrained_policy(M.P, M.R, T, icrl.feasibility(w_old, F))
    return M, F, x_E, icrl.visit_counts(M.P, pi_old, M.rho0), w, w_old, T


def _icrl_out(out, m):
    w_new, grad = grading.unpack(out, "icrl_feasibility_step", ("w_new", "grad"))
    report.require(grading.array_message(np.asarray(w_new), "w_new", (m,)))
    report.require(grading.array_message(np.asarray(grad), "grad", (m,)))
    return np.asarray(w_new, float), np.asarray(grad, float)


def _icrl_alternative_message(grad, w, w_old, F, x_E, x_old, delta):
    """A message if grad is the gradient with the derivative of log sigmoid taken as phi, with
    the (1 - phi) factor at w_old instead of w, or without it (exact alternatives), else None."""
    phi, phi_old = expit(F @ w), expit(F @ w_old)
    gap = x_E - x_old * phi / phi_old  # (S, A)
    reg = delta * (x_E + x_old) * phi * (1.0 - phi)
    right = np.einsum("sa,sam->m", gap * (1.0 - phi) + reg, F)
    for factor, shown, why in (
        (phi, " phi", "d log sigmoid(z) / dz is 1 - sigmoid(z) = 1 - phi, not phi"),
        (1.0 - phi_old, " (1 - phi_old)",
         "the factor 1 - phi belongs at the current w, where phi is taken"),
        (np.ones_like(phi), "",
         "the factor (1 - phi) of the sigmoid's derivative is missing: the expert and model "
         "terms differentiate log phi, and grad log phi = (1 - phi) F"),
    ):
        alt = np.einsum("sa,sam->m", gap * factor + reg, F)
        if np.allclose(grad, alt, rtol=1e-8, atol=1e-10) and not np.allclose(alt, right,
                                                                             atol=1e-6):
            return (f"your grad is sum (x_E - x_old phi / phi_old){shown} F exactly: {why} "
                    "(M5-3.3)")
    return None


def _fd(f, w, h=1e-6):
    return np.array([(f(w + h * e) - f(w - h * e)) / (2 * h) for e in np.eye(w.size)])


_M, _F, _xE, _xold, _w, _wold, _T = _icrl_instance(21)
with report.case("[ascent] w_new = w + lr * grad"):
    w_new, grad = _icrl_out(report.call(icrl_feasibility_step, _w, _wold, _F, _xE, _xold, 0.1,
                                        0.2), 4)
    report.require(grading.compare(w_new, _w + 0.1 * grad, "w_new", atol=1e-10, hint=(
        "a step of gradient ASCENT: the log-likelihood is maximised")))
with report.case("[is-weight] w != w_old, delta = 0: grad matches finite differences of the "
                 "importance-weighted objective"):
    w_new, grad = _icrl_out(report.call(icrl_feasibility_step, _w, _wold, _F, _xE, _xold, 0.1,
                                        0.0), 4)
    num = _fd(lambda v: icrl.icrl_surrogate(v, _wold, _F, _xE, _xold, 0.0), _w)
    report.require(_icrl_alternative_message(grad, _w, _wold, _F, _xE, _xold, 0.0))
    report.require(grading.compare(grad, num, "grad", atol=1e-5, hint=(
        "the model term is sum x_old * (phi / phi_old) * (1 - phi) F: new over old")))
with report.case("[regulariser-sign] x_E = x_old and w = w_old: only the regulariser is left, "
                 "and it must raise phi"):
    w_new, grad = _icrl_out(report.call(icrl_feasibility_step, _w, _w, _F, _xold, _xold, 0.1,
                                        0.5), 4)
    phi, phi_new = icrl.feasibility(_w, _F), icrl.feasibility(_w + 1e-4 * grad, _F)
    if (2 * _xold * (phi_new - phi)).sum() <= 0:
        raise grading.GradingFailure(
            "a small step along your gradient lowers the visited feasibility: the regulariser "
            "R(w) = -delta sum (x_E + x_old) |1 - phi| is maximised by raising phi, its gradient "
            "is + delta (x_E + x_old) phi (1 - phi) F")
    num = _fd(lambda v: icrl.icrl_surrogate(v, _w, _F, _xold, _xold, 0.5), _w)
    report.require(grading.compare(grad, num, "grad", atol=1e-5))
report.score()


# %% icrl_feasibility_step__hidden points=12
# Hidden tests: finite differences of the surrogate and of the log-likelihood (M5-3.2).
grading.require_attempted(icrl_feasibility_step)  # fails until icrl_feasibility_step is written
### BEGIN HIDDEN TESTS
report = grading.Report("icrl_feasibility_step", points=12)
for k, seed in enumerate(grading.seeds("icrl_feasibility_step", 4)):
    M, F, xE, xold, w, wold, T = _icrl_instance(seed, m=3 + k)
    delta = [0.0, 0.1, 0.5, 0.9][k]
    with report.case(f"{M.name}, m={3 + k} features, delta={delta}: finite differences of the "
                     "surrogate objective"):
        w_new, grad = _icrl_out(report.call(icrl_feasibility_step, w, wold, F, xE, xold, 0.05,
                                            delta, check_inputs=True), 3 + k)
        num = _fd(lambda v, a=(wold, F, xE, xold, delta): icrl.icrl_surrogate(v, *a), w)
        report.require(_icrl_alternative_message(grad, w, wold, F, xE, xold, delta))
        report.require(grading.compare(grad, num, "grad", atol=1e-5))
        report.require(grading.compare(w_new, w + 0.05 * grad, "w_new", atol=1e-10))
for seed in grading.seeds("icrl_feasibility_step", 6)[4:]:
    M, F, xE, _, w, _, T = _icrl_instance(seed)
    x = icrl.visit_counts(M.P, icrl.constrained_policy(M.P, M.R, T, icrl.feasibility(w, F)),
                          M.rho0)
    with report.case(f"{M.name}, w = w_old, delta = 0: the gradient of the log-likelihood "
                     "(M5-3.2) through soft value iteration"):
        _, grad = _icrl_out(report.call(icrl_feasibility_step, w, w, F, xE, x, 0.1, 0.0), 4)
        num = _fd(lambda v, a=(M.P, M.R, M.rho0, T, F, xE): icrl.icrl_objective(*a, v), w)
        report.require(grading.compare(grad, num, "grad", atol=1e-5))
_Fp = icrl.pair_features(4, 2)
_rng = np.random.default_rng(grading.seeds("icrl_feasibility_step", 7)[-1])
_wp, _wpo = _rng.normal(size=8), _rng.normal(size=8)
_xEp, _xop = _rng.random((4, 2)), _rng.random((4, 2))
with report.case("per-pair logits (F = identity): each entry of grad is its own pair's term"):
    _, grad = _icrl_out(report.call(icrl_feasibility_step, _wp, _wpo, _Fp, _xEp, _xop, 1.0, 0.3),
                        8)
    num = _fd(lambda v: icrl.icrl_surrogate(v, _wpo, _Fp, _xEp, _xop, 0.3), _wp)
    report.require(_icrl_alternative_message(grad, _wp, _wpo, _Fp, _xEp, _xop, 0.3))
    report.require(grading.compare(grad, num, "grad", atol=1e-5))
_F9 = icrl.indicator_features(_space)
_w9 = np.zeros(_F9.shape[2])
_w9[0] = 3.0
_x9 = icrl.visit_counts(_grid.P, _pi_nominal, _grid.rho0)
with report.case("9x9 grid, bias + 93 indicator features, the first step from phi = 0.95"):
    _xE9 = np.zeros((81, 9))
    np.add.at(_xE9, (_s9.ravel(), _a9.ravel()), 1 / 100)
    _wo9 = _w9.copy()
    _wo9[0] = 2.0
    _, grad = _icrl_out(report.call(icrl_feasibility_step, _w9, _wo9, _F9, _xE9, _x9, 0.5, 0.05),
                        94)
    ref = icrl.icrl_gradient(_w9, _wo9, _F9, _xE9, _x9, 0.05)
    report.require(grading.compare(grad, ref, "grad", atol=1e-8))
report.score()
### END HIDDEN TESTS


# %% [markdown] assign_roles__intro
# ## Exercise 4 — role assignment and per-role cloning: `assign_roles` ★★ (about 25 min, 15 points)
#
# `K` agents are recorded without identities: `obs[t, i]` and `actions[t, i]` (integer arrays
# of shape `(T, K)`) are the observation and action of whoever is in slot `i` at step `t`.
# Per-role models give `log_q[k, o]` `(K, X)` (how likely role `k` is to be at `o`) and
# `log_pi[k, o, a]` `(K, X, A)` (its policy). One step of the lecture's simplified version of
# Le et al.'s alternation (their assignment uses the role model alone):
#
# 1. **assignment** (M5-5.1): at every step, give the `K` slots the `K` roles one-to-one,
#    minimising `sum_i cost[t, i, roles[t, i]]` with
#    `cost[t, i, k] = -log_q[k, obs[t, i]] - log_pi[k, obs[t, i], actions[t, i]]`
#    (one linear assignment problem per step);
# 2. **per-role cloning** (M5-5.2): refit the models on the assigned data with Laplace
#    smoothing `alpha`: `q_k(o) ∝ alpha + #{(t, i): roles[t, i] = k, obs[t, i] = o}` and
#    `pi_k(a | o) ∝ alpha + #{(t, i): roles[t, i] = k, obs[t, i] = o, actions[t, i] = a}`.
#
# Return `(roles, new_log_q, new_log_pi)`: `roles` int `(T, K)` (every row a permutation of
# `0..K-1`), and the logs of the refitted models, shapes `(K, X)` and `(K, X, A)`.
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[one-role-each]` Each role exactly once per step: an independent argmin per slot can give
#   two slots the same role.
# * `[minimise-cost]` The cost is a *negative* log-likelihood: minimise it.
# * `[optimal-not-greedy]` Letting slot 0 take its best role, then slot 1 the best of the rest, ...
#   is not optimal.
# * `[normalise-actions]` `pi_k(. | o)` is a distribution over the actions.
#
# </details>
#
# <details><summary>Hint: the Hungarian algorithm and the counts</summary>
#
# `rows, cols = scipy.optimize.linear_sum_assignment(C)` on each step's `(K, K)` cost matrix
# `C[i, k] = cost[t, i, k]` (rows: slots, columns: roles) gives `roles[t, rows] = cols`.
# `np.add.at(counts, (roles.ravel(), obs.ravel(), actions.ravel()), 1)` counts all steps at once.
#
# </details>
#
# *Allowed:* numpy, `scipy.optimize.linear_sum_assignment`, `itertools`.
# Everything else in `course_lib` is switched off while graded.
# *Graded on:* optimality of each step's assignment (ties allowed), equivariance under
# permuting the slots, the refitted models against counts of your own assignment, and a
# shuffled team of three roles where the assignment recovers the roles.


# %% assign_roles__solution allow=[]
def assign_roles(obs, actions, log_q, log_pi, alpha):
    """Hungarian role assignment (M5-5.1) and per-role cloning (M5-5.2): ``(roles, log_q, log_pi)``."""
    ### BEGIN SOLUTION
    T, K = obs.shape
    _, X, A = log_pi.shape
    cost = -(log_q[:, obs] + log_pi[:, obs, actions])  # (K roles, T, K slots)
    roles = np.empty((T, K), dtype=np.int64)
    for t in range(T):
        rows, cols = linear_sum_assignment(cost[:, t, :].T)  # rows: slots, cols: roles
        roles[t, rows] = cols
    counts = np.zeros((K, X, A))
    np.add.at(counts, (roles.ravel(), obs.ravel(), actions.ravel()), 1.0)
    q = counts.sum(axis=2) + alpha
    pi = counts + alpha
    return (roles, np.log(q / q.sum(axis=1, keepdims=True)),
            np.log(pi / pi.sum(axis=2, keepdims=True)))
    ### END SOLUTION


# %% assign_roles__visible points=4
# Visible tests: a two-slot case where greedy is not optimal, permutations, normalised models.
report = grading.Report("assign_roles", points=4)


def _unsmoothed_message(lq, lp, roles, obs, actions, X, A):
    """When a refitted model holds -inf, test whether it is the count estimate of the student's
    own roles without the + alpha (a count of 0 gives log 0); None if it is not."""
    if lq.dtype.kind not in "biuf" or lp.dtype.kind not in "biuf":
        return None
    if np.isfinite(lq).all() and np.isfinite(lp).all():
        return None  # no model holds -inf: nothing to count
    if roles.ndim != 2 or roles.shape != np.shape(obs) or roles.dtype.kind not in "biuf":
        return None
    K = roles.shape[1]
    if not (np.isfinite(roles).all() and (np.sort(roles, axis=1) == np.arange(K)).all()):
        return None
    roles = roles.astype(np.int64)  # a permutation of 0..K-1 in every row: exact integers
    counts = np.zeros((K, X, A))
    np.add.at(counts, (roles.ravel(), obs.ravel(), actions.ravel()), 1.0)
    for name, got, c, axis in (("new_log_q", lq, counts.sum(axis=2), 1),
                               ("new_log_pi", lp, counts, 2)):
        if np.isfinite(got).all() or got.shape != c.shape:
            continue
        with np.errstate(divide="ignore", invalid="ignore"):
            bare = np.log(c / c.sum(axis=axis, keepdims=True))
        zero = c == 0
        if (np.isfinite(got) == ~zero).all() and np.allclose(got[~zero], bare[~zero], atol=1e-9):
            where = tuple(int(i) for i in np.argwhere(zero)[0])
            return (f"{name} is -inf exactly where your assignment has a count of 0 (first at "
                    f"index {where}) and elsewhere the log of the raw frequencies: the Laplace "
                    "smoothing is missing, add alpha to every count before normalising (M5-5.2)")
    return None


def _roles_out(out, T, K, X, A, obs=None, actions=None):
    roles, lq, lp = grading.unpack(out, "assign_roles", ("roles", "new_log_q", "new_log_pi"))
    roles = np.asarray(roles)
    report.require(grading.array_message(roles, "roles", (T, K)))
    if obs is not None and isinstance(lq, np.ndarray) and isinstance(lp, np.ndarray):
        report.require(_unsmoothed_message(lq, lp, roles, obs, actions, X, A))
    report.require(grading.array_message(np.asarray(lq), "new_log_q", (K, X)))
    report.require(grading.array_message(np.asarray(lp), "new_log_pi", (K, X, A)))
    if not (np.sort(roles, axis=1) == np.arange(K)).all():
        t = int(np.flatnonzero((np.sort(roles, axis=1) != np.arange(K)).any(axis=1))[0])
        raise grading.GradingFailure(
            f"roles[{t}] = {roles[t]} is not a permutation of 0..{K - 1}: at each step every role "
            "is played by exactly one slot (solve an assignment problem)")
    if roles.dtype.kind not in "iu":  # a permutation in every row, but not an int array
        raise grading.GradingFailure(
            f"roles is a {roles.dtype} array; its rows are permutations of 0..{K - 1}, but roles "
            "should be an int array (T, K), as the exercise asks: the roles index the models "
            "(create it with dtype=int, or return roles.astype(int))")
    return roles, np.asarray(lq, float), np.asarray(lp, float)


def _step_costs(obs, actions, log_q, log_pi, roles):
    cost = -(log_q[:, obs] + log_pi[:, obs, actions])  # (K, T, Ks)
    return np.take_along_axis(np.moveaxis(cost, 0, -1), roles[:, :, None], axis=2)[..., 0].sum(1)


def _optimal_costs(obs, actions, log_q, log_pi):
    cost = np.moveaxis(-(log_q[:, obs] + log_pi[:, obs, actions]), 0, -1)  # (T, Ks, K)
    K = obs.shape[1]
    perms = np.array(list(itertools.permutations(range(K))))
    return np.array([cost[t][np.arange(K), perms].sum(axis=1).min() for t in range(len(obs))])


# slot 0 at o=0, slot 1 at o=1; costs [[1, 2], [1, 100]]: greedy 1 + 100, optimal 2 + 1.
_lq2 = -np.array([[1.0, 1.0], [2.0, 100.0]])  # log_q[k, o]
_lp2 = np.zeros((2, 2, 1))
_obs2, _act2 = np.array([[0, 1]]), np.zeros((1, 2), dtype=np.int64)
with report.case("[optimal-not-greedy] two slots, costs [[1, 2], [1, 100]]: the optimum is "
                 "slot 0 -> role 1, slot 1 -> role 0"):
    roles, _, _ = _roles_out(report.call(assign_roles, _obs2, _act2, _lq2, _lp2, 1.0), 1, 2, 2, 1,
                             _obs2, _act2)
    if roles[0].tolist() != [1, 0]:
        raise grading.GradingFailure(
            f"roles = {roles[0].tolist()} costs {_step_costs(_obs2, _act2, _lq2, _lp2, roles)[0]:g}"
            "; [1, 0] costs 3: the roles minimise the total cost over all one-to-one "
            "assignments, slot i in role k costing -(log_q[k, o_i] + log_pi[k, o_i, a_i]); "
            "here log_pi is 0 and log_q alone sets the costs")
with report.case("[one-role-each] [minimise-cost] a shuffled team of 3 roles: optimal "
                 "assignments at every step"):
    _obs3, _act3, _roles3 = role_assignment.role_team_data(5, 10, np.random.default_rng(3))
    _true3 = role_assignment.fit_role_models(_obs3, _act3, _roles3, 9, 3)
    roles, _, _ = _roles_out(report.call(assign_roles, _obs3, _act3, _true3.log_q, _true3.log_pi,
                                         1.0), 50, 3, 9, 3, _obs3, _act3)
    mine = _step_costs(_obs3, _act3, _true3.log_q, _true3.log_pi, roles)
    best = _optimal_costs(_obs3, _act3, _true3.log_q, _true3.log_pi)
    t = int(np.argmax(mine - best))
    if mine[t] > best[t] + 1e-9:
        raise grading.GradingFailure(
            f"step {t}: your assignment costs {mine[t]:.4f}, the best one {best[t]:.4f}")
with report.case("[normalise-actions] the refitted models are distributions"):
    roles, lq, lp = _roles_out(report.call(assign_roles, _obs3, _act3, _true3.log_q,
                                           _true3.log_pi, 1.0), 50, 3, 9, 3, _obs3, _act3)
    report.require(grading.distribution_message(np.exp(lp), "exp(new_log_pi)[k, o, :]"))
    report.require(grading.distribution_message(np.exp(lq), "exp(new_log_q)[k, :]"))
report.score()


# %% assign_roles__hidden points=11
# Hidden tests: optimal per-step costs, slot permutations, models from your own roles, recovery.
grading.require_attempted(assign_roles)  # fails until assign_roles is written
### BEGIN HIDDEN TESTS
report = grading.Report("assign_roles", points=11)
for seed in grading.seeds("assign_roles", 3):
    obs, act, true_roles = role_assignment.role_team_data(10, 12, np.random.default_rng(seed))
    models = role_assignment.fit_role_models(obs, act, true_roles, 9, 3, alpha=0.5)
    with report.case(f"shuffled 3-role team (seed={seed}): optimal assignment, models from "
                     "your roles"):
        roles, lq, lp = _roles_out(report.call(assign_roles, obs, act, models.log_q,
                                               models.log_pi, 0.5, check_inputs=True),
                                   120, 3, 9, 3, obs, act)
        mine = _step_costs(obs, act, models.log_q, models.log_pi, roles)
        best = _optimal_costs(obs, act, models.log_q, models.log_pi)
        t = int(np.argmax(mine - best))
        if mine[t] > best[t] + 1e-9:
            raise grading.GradingFailure(
                f"step {t}: your assignment costs {mine[t]:.4f}, the best one {best[t]:.4f}")
        ref = role_assignment.fit_role_models(obs, act, roles, 9, 3, alpha=0.5)
        report.require(grading.compare(lp, ref.log_pi, "new_log_pi", atol=1e-9, hint=(
            "count (role, obs, action) over YOUR assignment, add alpha, normalise over actions")))
        report.require(grading.compare(lq, ref.log_q, "new_log_q", atol=1e-9))
    perm = np.array([2, 0, 1])
    with report.case(f"seed={seed}: permuting the slots permutes the assignment"):
        r1, _, _ = _roles_out(report.call(assign_roles, obs, act, models.log_q, models.log_pi,
                                          0.5), 120, 3, 9, 3, obs, act)
        r2, _, _ = _roles_out(report.call(assign_roles, obs[:, perm], act[:, perm],
                                          models.log_q, models.log_pi, 0.5), 120, 3, 9, 3,
                              obs[:, perm], act[:, perm])
        distinct = np.array([len(set(row)) == 3 for row in obs * 3 + act])
        if not np.array_equal(r2[distinct], r1[distinct][:, perm]):
            raise grading.GradingFailure(
                "with the slots permuted, the roles do not travel with the agents; the "
                "assignment should depend on the slots' data only")
obs4 = np.random.default_rng(5).integers(0, 4, size=(30, 4))
act4 = np.random.default_rng(6).integers(0, 2, size=(30, 4))
lq4 = np.log(np.random.default_rng(7).dirichlet(np.ones(4), size=4))
lp4 = np.log(np.random.default_rng(8).dirichlet(np.ones(2), size=(4, 4)))
with report.case("random models, K = 4 slots, alpha = 2: optimal costs and refit"):
    roles, lq, lp = _roles_out(report.call(assign_roles, obs4, act4, lq4, lp4, 2.0), 30, 4, 4, 2,
                               obs4, act4)
    mine, best = _step_costs(obs4, act4, lq4, lp4, roles), _optimal_costs(obs4, act4, lq4, lp4)
    if (mine > best + 1e-9).any():
        raise grading.GradingFailure("some step's assignment is not optimal")
    report.require(grading.compare(lp, role_assignment.fit_role_models(
        obs4, act4, roles, 4, 2, alpha=2.0).log_pi, "new_log_pi", atol=1e-9))
obs5, act5, roles5 = role_assignment.role_team_data(30, 20, np.random.default_rng(9))
true5 = role_assignment.RoleModels(
    np.log(np.full((3, 9), 1 / 9)), np.log(role_assignment.role_policies(9, (1, 4, 7))))
with report.case("the true role policies: your assignment recovers most true roles"):
    roles, _, _ = _roles_out(report.call(assign_roles, obs5, act5, true5.log_q, true5.log_pi, 1.0),
                             600, 3, 9, 3, obs5, act5)
    acc = float((roles == roles5).mean())
    if acc < 0.75:
        raise grading.GradingFailure(f"only {acc:.0%} of the slots get their true role")
report.score()
### END HIDDEN TESTS


# %% [markdown] ma_gail_discriminator_step__intro
# ## Exercise 5 — MA-GAIL discriminators: `ma_gail_discriminator_step` ★ (about 15 min, 12 points)
#
# Two agents act jointly: joint occupancies `x[s, a]` have shape `(S, A1 * A2)` with the joint
# action `a = a1 * A2 + a2`. Write one discriminator step of MA-GAIL, of either kind, with the
# labels of M2 (`D = sigmoid(w)` is the probability that a pair is the **expert's**), on the
# normalised occupancies `p_E = x_E / sum x_E`, `p_pi = x_pi / sum x_pi`:
#
# * **centralised** (M5-4.1): `logits` is one array `(S, A1*A2)`; step
#   `w <- w - lr * ((p_E + p_pi) D - p_E)`; reward `r = -log(1 - D) = log(1 + exp(w))`;
# * **decentralised** (M5-4.2): `logits` is a pair `(w1, w2)` of shapes `(S, A1)` and `(S, A2)`;
#   each `w_i` takes the same step on the agent's **marginal** occupancies
#   `x_i[s, a_i] = sum_{a_-i} x[s, a]`; the joint reward is `r(s, a1, a2) = r_1(s, a1) + r_2(s, a2)`.
#
# Return `(new_logits, reward)`: `new_logits` of the same kind as `logits` (an array, or a tuple
# `(w1, w2)`), `reward` `(S, A1*A2)`, the reward of the **updated** discriminator (computed from
# `new_logits`, not from the input `logits`); compute `log(1 + exp(w))` stably (as in M2's
# `gail_reward`). The occupancies may have any positive total mass (`1/(1-gamma)` from
# `mdp.occupancy_measure`): normalise each before the step. The tests allow an error of `1e-10`.
#
# <details><summary>Hint: marginals, a stable reward and the joint reward</summary>
#
# `x.reshape(S, A1, A2).sum(axis=2)` is agent 1's marginal, `.sum(axis=1)` agent 2's;
# `np.logaddexp(0, w)` computes `log(1 + exp(w))` for any `w`; and
# `(r1[:, :, None] + r2[:, None, :]).reshape(S, A1 * A2)` is the joint reward.
#
# </details>
#
# (Why this exercise rather than only the centralised step? The centralised step is M2's
# discriminator step on a longer action axis. Writing the decentralised one makes you
# marginalise and rebuild a joint reward, and the visible test shows what it cannot see.)
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[joint-index]` `a = a1 * A2 + a2`: agent 1's marginal sums over `a2`, the *last* axis of
#   `x.reshape(S, A1, A2)`.
# * `[additive-reward]` The decentralised reward is the **sum** of the agents' rewards.
# * `[expert-label]` Descend the loss: `D` rises where the expert has more mass than the policy.
#
# </details>
#
# *Allowed:* numpy, `scipy.special.expit`.
# Everything else in `course_lib` is switched off while graded.
# *Graded on:* both kinds against the reference on random occupancies and at logits of
# +-800 (where a naive `log(1 + exp(w))` overflows), and the door game of the lecture (the
# decentralised step cannot see the independent agents' collisions).


# %% ma_gail_discriminator_step__solution allow=[]
def ma_gail_discriminator_step(logits, x_E, x_pi, n_actions, lr, centralised):
    """One MA-GAIL discriminator step (M5-4.1 / M5-4.2): ``(new_logits, reward (S, A1*A2))``."""
    ### BEGIN SOLUTION
    A1, A2 = n_actions
    S = x_E.shape[0]

    def step(w, xe, xp):
        pe, pp = xe / xe.sum(), xp / xp.sum()
        return w - lr * ((pe + pp) * expit(w) - pe)

    if centralised:
        w = step(logits, x_E, x_pi)
        return w, np.logaddexp(0.0, w)
    e3, p3 = x_E.reshape(S, A1, A2), x_pi.reshape(S, A1, A2)
    w1 = step(logits[0], e3.sum(axis=2), p3.sum(axis=2))
    w2 = step(logits[1], e3.sum(axis=1), p3.sum(axis=1))
    reward = np.logaddexp(0.0, w1)[:, :, None] + np.logaddexp(0.0, w2)[:, None, :]
    return (w1, w2), reward.reshape(S, A1 * A2)
    ### END SOLUTION


# %% ma_gail_discriminator_step__visible points=3
# Visible tests: a one-state game with asymmetric marginals; the door game's blind spot.
report = grading.Report("ma_gail_discriminator_step", points=3)


def _ma_out(out, S, n_actions, centralised):
    new, reward = grading.unpack(out, "ma_gail_discriminator_step", ("new_logits", "reward"))
    A1, A2 = n_actions
    report.require(grading.array_message(np.asarray(reward), "reward", (S, A1 * A2)))
    if centralised:
        report.require(grading.array_message(np.asarray(new), "new_logits", (S, A1 * A2)))
        return np.asarray(new, float), np.asarray(reward, float)
    if not isinstance(new, tuple | list) or len(new) != 2:
        raise grading.GradingFailure("for the decentralised step new_logits must be a pair (w1, w2)")
    report.require(grading.array_message(np.asarray(new[0]), "new_logits[0]", (S, A1)))
    report.require(grading.array_message(np.asarray(new[1]), "new_logits[1]", (S, A2)))
    return (np.asarray(new[0], float), np.asarray(new[1], float)), np.asarray(reward, float)


def _reward_message(reward, w, name="reward"):
    """Compare the reward with -log(1 - D) of the logits ``w`` (an array, or the pair of the
    decentralised step), naming log D or -log D when the reward is exactly one of them."""
    def joint(f):
        if isinstance(w, tuple | list):
            return (f(w[0])[:, :, None] + f(w[1])[:, None, :]).reshape(len(w[0]), -1)
        return f(w)

    msg = grading.compare(reward, joint(lambda v: np.logaddexp(0.0, v)), name, atol=1e-10)
    if msg is None:
        return None
    per = " per agent" if isinstance(w, tuple | list) else ""
    if np.allclose(reward, joint(lambda v: -np.logaddexp(0.0, -v)), rtol=0, atol=1e-10):
        return (f"{name}: you returned log D{per}, the non-saturating alternative; the GAIL "
                "reward is -log(1 - D) = log(1 + e^w) with D = sigmoid(w) (M5-4.1)")
    if np.allclose(reward, joint(lambda v: np.logaddexp(0.0, -v)), rtol=0, atol=1e-10):
        return (f"{name}: you returned -log D{per}, a cost; the GAIL reward is -log(1 - D) = "
                "log(1 + e^w) with D = sigmoid(w) = Pr(expert) (M5-4.1)")
    return msg


def _swapped_marginals_message(w1, w2, logits, x_E, x_pi, n_actions, lr):
    """None unless agent 1's logits took the step on agent 2's marginal and vice versa
    (A1 = A2: the step of the reference on x with the axes a1, a2 exchanged)."""
    S, (A1, A2) = x_E.shape[0], n_actions
    e3, p3 = x_E.reshape(S, A1, A2), x_pi.reshape(S, A1, A2)
    if A1 != A2 or np.allclose(e3.sum(axis=2), e3.sum(axis=1)):
        return None
    swapped = ma_gail.decentralised_step(list(logits), e3.transpose(0, 2, 1).reshape(S, -1),
                                         p3.transpose(0, 2, 1).reshape(S, -1), n_actions, lr)
    if np.allclose(w1, swapped[0], rtol=0, atol=1e-10) and np.allclose(
            w2, swapped[1], rtol=0, atol=1e-10):
        return ("your new_logits[0] took the step on the sum over a1 (axis 1 of "
                "x.reshape(S, A1, A2)), which is agent 2's marginal, and new_logits[1] on agent "
                "1's: with a = a1 * A2 + a2, agent 1's marginal sums over a2, the last axis")
    return None


# one state, A1 = 2, A2 = 3; the expert's agent 1 always plays 0, the policy's always 1.
_xE1 = np.array([[0.3, 0.2, 0.5, 0.0, 0.0, 0.0]])
_xP1 = np.array([[0.0, 0.0, 0.0, 0.2, 0.3, 0.5]])
_w0 = (np.zeros((1, 2)), np.zeros((1, 3)))
with report.case("[joint-index] one state, A1 = 2, A2 = 3: agent 1's marginals are (1, 0) and "
                 "(0, 1)"):
    (w1, w2), _ = _ma_out(report.call(ma_gail_discriminator_step, _w0, _xE1, _xP1, (2, 3), 1.0,
                                      False), 1, (2, 3), False)
    ref1, ref2 = ma_gail.decentralised_step(list(_w0), _xE1, _xP1, (2, 3), 1.0)
    report.require(grading.compare(w1, ref1, "new_logits[0]", atol=1e-10, hint=(
        "x.reshape(S, A1, A2).sum(axis=2) is agent 1's marginal (a = a1 * A2 + a2)")))
    report.require(grading.compare(w2, ref2, "new_logits[1]", atol=1e-10))
# one state, A1 = A2 = 2, four different marginals: a swapped sum runs and shows
_xE2 = np.array([[0.5, 0.2, 0.1, 0.2]])  # agent 1 (0.7, 0.3), agent 2 (0.6, 0.4)
_xP2 = np.array([[0.1, 0.1, 0.2, 0.6]])  # agent 1 (0.2, 0.8), agent 2 (0.3, 0.7)
with report.case("[joint-index] one state, A1 = A2 = 2: agent 1's marginals (0.7, 0.3) and "
                 "(0.2, 0.8), agent 2's (0.6, 0.4) and (0.3, 0.7)"):
    _z2 = (np.zeros((1, 2)), np.zeros((1, 2)))
    (w1, w2), _ = _ma_out(report.call(ma_gail_discriminator_step, _z2, _xE2, _xP2, (2, 2), 1.0,
                                      False), 1, (2, 2), False)
    ref1, ref2 = ma_gail.decentralised_step(list(_z2), _xE2, _xP2, (2, 2), 1.0)
    if grading.compare(w1, ref1, "w", atol=1e-10) or grading.compare(w2, ref2, "w", atol=1e-10):
        report.require(_swapped_marginals_message(w1, w2, _z2, _xE2, _xP2, (2, 2), 1.0))
    report.require(grading.compare(w1, ref1, "new_logits[0]", atol=1e-10, hint=(
        "x.reshape(S, A1, A2).sum(axis=2) is agent 1's marginal (a = a1 * A2 + a2)")))
    report.require(grading.compare(w2, ref2, "new_logits[1]", atol=1e-10))
with report.case("[expert-label] centralised, one step from w = 0: D rises where the expert is"):
    w, _ = _ma_out(report.call(ma_gail_discriminator_step, np.zeros((1, 6)), _xE1, _xP1, (2, 3),
                               1.0, True), 1, (2, 3), True)
    if not (w[0, :3] > 0).all() or not (w[0, 3:] < 0).all():
        raise grading.GradingFailure(
            f"new logits {np.round(w[0], 3)}: the expert's pairs (a1 = 0) must move up and the "
            "policy's down; the gradient of the loss is (p_E + p_pi) D - p_E, and you descend it")
with report.case("[additive-reward] decentralised reward is r_1(s, a1) + r_2(s, a2)"):
    _wr = (np.array([[0.5, -1.0]]), np.array([[2.0, 0.0, -3.0]]))
    (w1, w2), reward = _ma_out(report.call(ma_gail_discriminator_step, _wr, _xE1, _xP1, (2, 3),
                                           1.0, False), 1, (2, 3), False)
    report.require(_reward_message(reward, (w1, w2)))
_game = door_game.make_door_game()
_xEg = mdp.occupancy_measure(_game.P, _game.expert_pi, _game.rho0, _game.gamma)
_p1 = _game.expert_pi.reshape(-1, 2, 2).sum(axis=2)
_p2 = _game.expert_pi.reshape(-1, 2, 2).sum(axis=1)
_indep = (_p1[:, :, None] * _p2[:, None, :]).reshape(-1, 4)
_xIg = mdp.occupancy_measure(_game.P, _indep, _game.rho0, _game.gamma)
with report.case("one state, occupancies of total mass 5 (expert) and 2 (policy), centralised: "
                 "each is normalised before the step"):
    w, reward = _ma_out(report.call(ma_gail_discriminator_step, np.zeros((1, 6)), 5 * _xE1,
                                    2 * _xP1, (2, 3), 1.0, True), 1, (2, 3), True)
    report.require(grading.compare(w, ma_gail.centralised_step(np.zeros((1, 6)), _xE1, _xP1, 1.0),
                                   "new_logits", atol=1e-10))
    report.require(_reward_message(reward, w, "reward from the new logits"))
with report.case("door game, independent agents with the expert's marginals: the per-agent "
                 "discriminators do not move (M5-4.3)"):
    (w1, w2), _ = _ma_out(report.call(ma_gail_discriminator_step,
                                      (np.zeros((8, 2)), np.zeros((8, 2))), _xEg, _xIg, (2, 2),
                                      8.0, False), 8, (2, 2), False)
    if max(np.abs(w1).max(), np.abs(w2).max()) > 1e-10:
        raise grading.GradingFailure(
            "the marginal occupancies of expert and policy are equal here, so each D_i must "
            "stay at 1/2 (logits 0)")
report.score()


# %% ma_gail_discriminator_step__hidden points=9
# Hidden tests: both kinds against the reference on random occupancies; the door game.
grading.require_attempted(ma_gail_discriminator_step)  # fails until ma_gail_discriminator_step is written
### BEGIN HIDDEN TESTS
report = grading.Report("ma_gail_discriminator_step", points=9)
for k, seed in enumerate(grading.seeds("ma_gail_discriminator_step", 4)):
    rng = np.random.default_rng(seed)
    S, n_act = 5, [(2, 2), (2, 3), (3, 2), (3, 3)][k]
    A = n_act[0] * n_act[1]
    xE, xP = rng.random((S, A)) * 3, rng.random((S, A))
    wc = rng.normal(size=(S, A))
    wd = (rng.normal(size=(S, n_act[0])), rng.normal(size=(S, n_act[1])))
    with report.case(f"random occupancies (seed={seed}), n_actions={n_act}, centralised"):
        w, reward = _ma_out(report.call(ma_gail_discriminator_step, wc, xE, xP, n_act, 3.0, True,
                                        check_inputs=True), S, n_act, True)
        ref = ma_gail.centralised_step(wc, xE, xP, 3.0)
        report.require(grading.compare(w, ref, "new_logits", atol=1e-10))
        report.require(_reward_message(reward, ref))
    with report.case(f"random occupancies (seed={seed}), n_actions={n_act}, decentralised"):
        (w1, w2), reward = _ma_out(report.call(ma_gail_discriminator_step, wd, xE, xP, n_act,
                                               3.0, False), S, n_act, False)
        ref = ma_gail.decentralised_step(list(wd), xE, xP, n_act, 3.0)
        if grading.compare(w1, ref[0], "w", atol=1e-10) or grading.compare(w2, ref[1], "w",
                                                                            atol=1e-10):
            report.require(_swapped_marginals_message(w1, w2, wd, xE, xP, n_act, 3.0))
        report.require(grading.compare(w1, ref[0], "new_logits[0]", atol=1e-10))
        report.require(grading.compare(w2, ref[1], "new_logits[1]", atol=1e-10))
        report.require(_reward_message(reward, tuple(ref)))
# a confident discriminator: logits of +-800, where exp(w) overflows (the header asks for a
# stable log(1 + exp(w)))
_big = np.where(np.random.default_rng(grading.seeds("ma_gail_discriminator_step", 1)[0])
                .random((4, 4)) < 0.5, -800.0, 800.0)
_xEb, _xPb = np.full((4, 4), 0.5), np.full((4, 4), 0.25)
with report.case("logits of +-800, centralised: the reward log(1 + exp(w)) stays finite"):
    w, reward = _ma_out(report.call(ma_gail_discriminator_step, _big, _xEb, _xPb, (2, 2), 1.0,
                                    True), 4, (2, 2), True)
    ref = ma_gail.centralised_step(_big, _xEb, _xPb, 1.0)
    report.require(grading.compare(w, ref, "new_logits", atol=1e-10))
    report.require(_reward_message(reward, ref))
with report.case("logits of +-800, decentralised: the agents' rewards stay finite"):
    _bigd = (_big[:, :2], _big[:, 2:])
    (w1, w2), reward = _ma_out(report.call(ma_gail_discriminator_step, _bigd, _xEb, _xPb, (2, 2),
                                           1.0, False), 4, (2, 2), False)
    ref = ma_gail.decentralised_step(list(_bigd), _xEb, _xPb, (2, 2), 1.0)
    report.require(_reward_message(reward, tuple(ref)))
with report.case("door game, independent agents: the centralised discriminator sees the "
                 "collisions"):
    w, _ = _ma_out(report.call(ma_gail_discriminator_step, np.zeros((8, 4)), _xEg, _xIg, (2, 2),
                               8.0, True), 8, (2, 2), True)
    collide = door_game.joint_action(door_game.GO, door_game.GO)
    if not (w[_game.door_states, collide] < -1e-6).all():
        raise grading.GradingFailure(
            "at every door the policy collides (GO, GO) and the expert never does, so the joint "
            "discriminator's logit of (GO, GO) must go down")
report.score()
### END HIDDEN TESTS


# %% [markdown] q_marginals__intro
# ## Question 2 — what per-agent discriminators see ★ (about 5 min, 2 points)
#
# In the door game (lecture section 4) the experts pass each door in turn. Two *independent*
# agents each go with the expert's probability (agent 1 with `p_k` at door `k`, agent 2 with
# `1 - p_k`), so they collide with probability `p_k (1 - p_k)`, up to a quarter of the time.
# Which statement about MA-GAIL with **decentralised** discriminators `D_i(s, a_i)` is true?
#
# * **a)** The discriminators detect the collisions after enough steps: `(GO, GO)` is more
#   frequent under the policy, so `D_1(door, GO)` slowly falls below one half.
# * **b)** They detect them through the next state: a collision leaves the team in a state
#   the expert never visits, and each `D_i` sees that state as well as its own action.
# * **c)** They detect them only with a larger learning rate: with the default step the
#   signal is there but too weak to move the logits within 60 iterations.
# * **d)** They cannot: each agent's marginal occupancy matches the expert's, so every `D_i`
#   stays at one half and the additive reward cannot prefer taking turns.
#
# Set `answer_marginals` to the letter of your choice, e.g. `answer_marginals = "a"`.


# %% q_marginals__answer
# Replace the next line by answer_marginals = "<letter>", one of "a", "b", "c", "d".
### BEGIN SOLUTION
answer_marginals = "d"
### END SOLUTION


# %% q_marginals__hidden points=2
# Hidden test: the answer to question 2; every wrong option explains why it is wrong.
grading.require_attempted(answer_marginals)  # fails until answer_marginals is written
### BEGIN HIDDEN TESTS
_why_not = {
    "a": (
        "a) is wrong: D_1 only sees (s, a_1). How often agent 1 goes at a door is the same for "
        "the expert and the independent agents; that the other agent goes at the same time is "
        "invisible to it. Its gradient (p_E + p_pi) D - p_E is exactly 0 at D = 1/2."
    ),
    "b": (
        "b) is wrong in this game: the door admits both agents whatever they do, so the next "
        "state does not depend on the joint action, and the state occupancies of expert and "
        "policy agree. (In a game where a collision blocked the door, b) would be right.)"
    ),
    "c": (
        "c) is wrong: there is no signal to amplify. With equal marginal occupancies the "
        "gradient of each D_i is 0, and any learning rate times 0 is 0 (M5-4.3)."
    ),
}
grading.multiple_choice(
    "q_marginals", "answer_marginals", answer_marginals, _why_not, points=2,
    title="Question 2 (what per-agent discriminators see)",
)
### END HIDDEN TESTS


# %% [markdown] never_seen__intro
# ## Written answer 1 — never seen is not forbidden ★★ (about 15 min, 12 points)
#
# In the lecture, greedy MLCI on the 9x9 grid infers 12-19 constraints from 5
# demonstrations, but exactly the 7 true ones from 100. In at most 200 words: (i) explain
# why few demonstrations make the inferred set too large, in terms of (M5-2.4) and the
# masses; (ii) name a kind of *true* constraint that is missed however many demonstrations
# there are (think of the stopping test, section 2.4), and say whether that matters for
# imitating the demonstrator; (iii) say what could go wrong if constraints inferred this way
# were used to restrict an AI system acting among people, and propose one remedy.
#
# *Graded by hand* (a TA reads it in the formgrader): in your own words.
# Write your answer in the next cell, replacing `YOUR ANSWER HERE`.

# %% [markdown] never_seen__written points=12
# ### BEGIN SOLUTION
# *Model answer.* (i) A candidate is eligible if no demonstration violates it (M5-2.4). With
# five demonstrations most allowed cells are never visited, so they are eligible, and many
# carry enough mass under the MaxEnt model (a KL gain above the threshold) to be added: the
# model then reproduces the few paths it saw. "Not seen where the model expected visits" is
# the only evidence for "forbidden", and with few samples it is mostly chance. (ii) A true
# constraint of small mass: a candidate is added only if it removes at least
# 1 - exp(-epsilon) (4.9% at 0.05) of the current model's mass. N enters neither side of
# that test, so no number of demonstrations brings it back (e.g. a rule about a cell the
# demonstrator rarely gets near). Sealed pockets are not such a case: under the model with
# the sealing constraints they have mass 0 and are never added. For imitation the miss is
# cheap (under 4.9% of the model's mass on behaviour never shown); for enforcement it is
# not. (iii) A system restricted by such constraints is needlessly conservative in rarely
# demonstrated situations, and treating the list as complete gives false confidence: the
# low-mass constraints are violated, rarely but for real. Remedies: more and more diverse
# demonstrations, a prior or a penalty on the number of constraints, confidence from
# bootstrapped demonstration sets, asking a person to confirm each inferred constraint
# (active queries), or treating inferred constraints as soft and uncertain.
#
# **Rubric** (12 points)
#
# * 4 points: (i) eligibility = never violated; with few demonstrations many allowed cells are
#   unvisited by chance, carry mass, pass the KL test, and are added.
# * 3 points: (ii) true constraints of small mass under the model (below 1 - exp(-epsilon)) are
#   missed for every N, because the stopping test depends on the model's mass and not on N
#   (2 points); cheap for imitation, a real gap for enforcement (1 point). Saying that
#   sealed pockets are *not* added (mass 0 under the constrained model) is correct but not
#   required; "pockets are forbidden however many demonstrations there are" is wrong (the
#   greedy step ranks candidates under the current constrained model) and earns nothing.
# * 3 points: (iii) a concrete risk: over-conservatism in rare situations and/or missed low-mass
#   constraints giving false confidence.
# * 2 points: one sensible remedy (more/diverse data, sparsity prior, bootstrap confidence,
#   human confirmation, soft constraints).
# ### END SOLUTION
