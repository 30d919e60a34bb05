# ---
# jupyter:
#   kernelspec: {display_name: Python 3, language: python, name: python3}
#   jupytext: {formats: "py:percent"}
#   course_kit:
#     # Each exercise declared once, in the order of the intro table (docs/conventions.md,
#     # "Declaring an exercise"): `course-kit build` writes the exercise headers, the intro
#     # table, the points of the graded cells and the instructor notes' points from it.
#     exercises: |
#       exercise                | title                              | lecture            | stars | minutes | points | part
#       frozen_lake_mdp         | FrozenLake as arrays               | conventions        | ★     | 20      | 2 + 6  |
#       value_iteration         | value iteration                    | (M1-1.2)           | ★     | 15      | 2 + 6  |
#       policy_evaluation       | policy evaluation                  | (M1-1.3)           | ★     | 15      | 2 + 5  |
#       occupancy_measure       | discounted occupancy measure       | (M1-1.5)           | ★★    | 20      | 2 + 8  |
#       feature_expectations    | empirical feature expectations     | (M1-3.2)           | ★     | 10      | 1 + 5  |
#       max_margin_irl          | Max-Margin IRL with cutting planes | (M1-3.3), (M1-3.4) | ★★★   | 40      | 2 + 11 |
#       soft_value_iteration    | soft value iteration               | (M1-4.3), (M1-4.4) | ★★    | 30      | 2 + 9  |
#       state_action_visitation | forward pass                       | (M1-4.5), (M1-1.6) | ★★    | 25      | 2 + 9  |
#       maxent_irl              | Maximum-Entropy IRL                | (M1-4.2), (M1-5.1) | ★★★   | 35      | 2 + 12 |
#       q_shaping               | potential-based shaping            | (M1-2.2)           | ★     | 5       | 2      |
#       q_occupancy             | occupancy measures                 | (M1-1.5)           | ★     | 5       | 2      |
#       explain_identifiability | what IRL can and cannot recover    | (M1-2.2), (M1-5.1) | ★★    | 10      | 8      |
# ---

# %% [markdown] assignment__intro
# # Assignment M1 — MDPs, Max-Margin IRL and Maximum-Entropy IRL
#
# *Reward and Constraint Learning: Foundations for Human-AI Alignment*, session 1.
#
# You will build the pieces of the M1 lecture one function at a time: turn
# gymnasium's FrozenLake into arrays, plan in it (value iteration, policy
# evaluation, occupancy measures), and then go the other way — from
# demonstrations back to a reward, first with Max-Margin IRL and then with
# Maximum-Entropy IRL.
#
# **How this notebook works**
#
# * Fill in every cell that says `YOUR CODE HERE` (delete the `raise NotImplementedError()` line).
#   Keep the function names and signatures exactly as given.
# * Run the **visible test** cell under each exercise. It checks the contract
#   (shapes, types) and a few properties on a small instance and tells you
#   *what* is wrong. More (hidden) tests with the remaining points run when
#   your work is graded: random seeded MDPs, edge cases and a comparison with
#   the course reference.
# * **Exercises are graded independently.** When exercise 6 or 9 is graded,
#   your functions from the exercises it builds on (2 and 4, or 7 and 8) are
#   replaced by the course's reference versions, so a mistake costs points only once.
# * **Don't import the answer.** While an exercise is graded, the `course_lib`
#   function that computes the same thing is switched off; a function that
#   merely calls it gets 0 points for that exercise. Each exercise says which
#   helpers you may use.
# * Warnings or messages your code prints never cost points.
# * Array conventions (the same in the lecture and in `course_lib`):
#   `P[s, a, s']` of shape `(S, A, S)`, `R[s, a]` `(S, A)`, `pi[s, a]` `(S, A)`
#   with rows summing to one, time-varying `pi[t, s, a]` `(T, S, A)`,
#   `phi[s, a, k]` `(S, A, K)`, `rho0[s]` `(S,)`, all `float64`;
#   trajectories are integer arrays `states[n, t]`, `actions[n, t]` of shape `(N, T)`.
#   Terminal states are absorbing (`P[s, a, s] = 1`) with zero reward.
# * Equation numbers such as (M1-1.2) refer to the M1 lecture notebook.
#
# | # | function | lecture | difficulty | time | points |
# |---|---|---|---|---|---|
# | 1 | `frozen_lake_mdp` | conventions | ★ | 20 min | 8 |
# | 2 | `value_iteration` | (M1-1.2) | ★ | 15 min | 8 |
# | 3 | `policy_evaluation` | (M1-1.3) | ★ | 15 min | 7 |
# | 4 | `occupancy_measure` | (M1-1.5) | ★★ | 20 min | 10 |
# | 5 | `feature_expectations` | (M1-3.2) | ★ | 10 min | 6 |
# | 6 | `max_margin_irl` | (M1-3.3), (M1-3.4) | ★★★ | 40 min | 13 |
# | 7 | `soft_value_iteration` | (M1-4.3), (M1-4.4) | ★★ | 30 min | 11 |
# | 8 | `state_action_visitation` | (M1-4.5), (M1-1.6) | ★★ | 25 min | 11 |
# | 9 | `maxent_irl` | (M1-4.2), (M1-5.1) | ★★★ | 35 min | 14 |
# | Q1 | potential-based shaping | (M1-2.2) | ★ | 5 min | 2 |
# | Q2 | occupancy measures | (M1-1.5) | ★ | 5 min | 2 |
# | W1 | what IRL can and cannot recover (written) | (M1-2.2), (M1-5.1) | ★★ | 10 min | 8 |
#
# The whole notebook runs in well under a minute; if one of your functions
# takes longer than a few seconds on these tiny problems, something loops
# too often.

# %% assignment__setup
# Setup: libraries and the course library (run this cell first).
import cvxpy as cp
import gymnasium as gym
import numpy as np
from scipy.special import logsumexp

from course_lib import feature_matching, grading, max_margin, maxent, mdp
from course_lib.envs import frozen_lake

LEFT, DOWN, RIGHT, UP = 0, 1, 2, 3  # FrozenLake's action indices


# %% [markdown] frozen_lake_mdp__intro
# ## Exercise 1 — FrozenLake as arrays: `frozen_lake_mdp` ★ (about 20 min, 8 points)
#
# Gymnasium's `FrozenLake-v1` keeps its dynamics in a dictionary,
# `env.unwrapped.P[s][a]`, a list of tuples `(prob, next_state, reward, terminated)`.
# Turn that table into the kit's arrays (the array conventions of the lecture):
#
# * `P` of shape `(S, A, S)` with `P[s, a, s'] = Pr(s' | s, a)`;
# * `R` of shape `(S, A)`, the **expected immediate reward**
#   `R[s, a] = sum of prob * reward over the listed moves` (FrozenLake pays +1
#   on the move *into* the goal, so `R` lives on the state you move from);
# * `rho0` of shape `(S,)`, gymnasium's `env.unwrapped.initial_state_distrib`.
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[wall-duplicates]` On a slippery lake each action lists three moves (intended
#   direction and the two perpendicular ones). A move into the border keeps you where
#   you are, so **the same next state can be listed two or three times**: add the
#   probabilities up, don't overwrite them.
# * `[terminal-absorbing]` Holes `H` and the goal `G` end an episode. In the kit, terminal
#   states are **absorbing with zero reward** (`P[s, a, s] = 1`, `R[s, a] = 0` for every
#   `a`), whatever the table says (an episode does not restart); `env.unwrapped.desc`
#   holds the map (bytes such as `b"H"`).
# * `[reward-from-state]` The reward belongs to the state you move *from*: `R[s, a]`,
#   not `R[s_next, a]`.
#
# </details>
#
# States are numbered row by row, `s = row * ncol + col`; actions are
# `LEFT = 0, DOWN = 1, RIGHT = 2, UP = 3`. Create the environment with
# `gym.make("FrozenLake-v1", map_name=map_name, is_slippery=is_slippery)`.
#
# *Allowed:* numpy, gymnasium. Everything else in course_lib is switched off while graded.
# *Graded on:* the 4x4 and 8x8 maps, slippery or not, including a comparison
# with transitions **sampled from gymnasium's own `step`**.


# %% frozen_lake_mdp__solution allow=[]
def frozen_lake_mdp(map_name="4x4", is_slippery=True):
    """Gymnasium's FrozenLake as ``(P, R, rho0)``: shapes ``(S, A, S)``, ``(S, A)``, ``(S,)``."""
    ### BEGIN SOLUTION
    env = gym.make("FrozenLake-v1", map_name=map_name, is_slippery=is_slippery).unwrapped
    S, A = env.observation_space.n, env.action_space.n
    P = np.zeros((S, A, S))
    R = np.zeros((S, A))
    for s in range(S):
        for a in range(A):
            for prob, s_next, reward, _terminated in env.P[s][a]:
                P[s, a, s_next] += prob  # accumulate: walls list the same s' twice
                R[s, a] += prob * reward
    terminal = np.isin(np.asarray(env.desc).ravel(), [b"H", b"G"])  # (S,)
    for s in np.flatnonzero(terminal):
        P[s] = 0.0
        P[s, :, s] = 1.0  # absorbing ...
        R[s] = 0.0  # ... with zero reward
    rho0 = np.array(env.initial_state_distrib, dtype=np.float64)
    return P, R, rho0
    ### END SOLUTION


# %% frozen_lake_mdp__visible points=2
# Visible tests: shapes, probability rows, a wall duplicate, the goal reward, a hole, rho0 (4x4).
report = grading.Report("frozen_lake_mdp", points=2)


def _lake_4x4():
    """Your 4x4 slippery lake, after checking the shapes."""
    out = report.call(frozen_lake_mdp, "4x4", True)
    P, R, rho0 = grading.unpack(out, "frozen_lake_mdp", ("P", "R", "rho0"))
    report.require(grading.array_message(P, "P", (16, 4, 16)))
    report.require(grading.array_message(R, "R", (16, 4)))
    report.require(grading.array_message(rho0, "rho0", (16,)))
    return P, R, rho0


with report.case("4x4 slippery: shapes and probability rows"):
    P, R, rho0 = _lake_4x4()
    report.require(grading.distribution_message(P, "P[s, a, :]"))
with report.case("[wall-duplicates] 4x4 slippery: LEFT from the start corner"):
    P, R, rho0 = _lake_4x4()
    if abs(P[0, LEFT, 0] - 2 / 3) > 1e-9:
        raise grading.GradingFailure(
            f"P[0, LEFT, 0] = {P[0, LEFT, 0]:.4g}; expected 2/3: gymnasium lists 'stay in 0' "
            "twice (slipping left and slipping up both hit the wall), add them up"
        )
with report.case("[reward-from-state] 4x4 slippery: reward for RIGHT next to the goal"):
    P, R, rho0 = _lake_4x4()
    if abs(R[14, RIGHT] - 1 / 3) > 1e-9:
        raise grading.GradingFailure(
            f"R[14, RIGHT] = {R[14, RIGHT]:.4g}; expected 1/3 (the move into the goal happens "
            "with probability 1/3 and pays 1)"
        )
with report.case("[terminal-absorbing] 4x4 slippery: the hole at state 5 is absorbing with zero reward"):
    P, R, rho0 = _lake_4x4()
    if not (np.allclose(P[5, :, 5], 1) and np.allclose(R[5], 0)):
        raise grading.GradingFailure(
            "state 5 is a hole: expected P[5, a, 5] = 1 and R[5, a] = 0 for all a; got "
            f"P[5, :, 5] = {np.round(P[5, :, 5], 3)}, R[5] = {np.round(R[5], 3)}"
        )
with report.case("4x4 slippery: rho0"):
    P, R, rho0 = _lake_4x4()
    report.require(grading.compare(rho0, np.eye(16)[0], "rho0", hint="episodes start in state 0"))
report.score()

# %% frozen_lake_mdp__hidden points=6
# Hidden tests: 4x4/8x8, slippery or not: reference arrays, terminal rows, gymnasium's own step.
grading.require_attempted(frozen_lake_mdp)  # fails until frozen_lake_mdp is written
### BEGIN HIDDEN TESTS
report = grading.Report("frozen_lake_mdp", points=6)


def _sample_gymnasium(map_name, is_slippery, pairs, n, seed):
    """Empirical next-state frequencies and mean rewards of ``(s, a)`` pairs from ``env.step``."""
    env = gym.make("FrozenLake-v1", map_name=map_name, is_slippery=is_slippery).unwrapped
    env.reset(seed=seed)
    freq, reward = np.zeros((len(pairs), env.observation_space.n)), np.zeros(len(pairs))
    for i, (s, a) in enumerate(pairs):
        for _ in range(n):
            env.s = s
            s_next, r, *_ = env.step(a)
            freq[i, s_next] += 1 / n
            reward[i] += r / n
    return freq, reward


def _lake(map_name, slippery):
    out = report.call(frozen_lake_mdp, map_name, slippery)
    P, R, rho0 = grading.unpack(out, "frozen_lake_mdp", ("P", "R", "rho0"))
    S = 16 if map_name == "4x4" else 64
    report.require(grading.array_message(P, "P", (S, 4, S)))
    report.require(grading.array_message(R, "R", (S, 4)))
    report.require(grading.array_message(rho0, "rho0", (S,)))
    return P, R, rho0


maps = [("4x4", True), ("4x4", False), ("8x8", True), ("8x8", False)]
for seed, (map_name, slippery) in zip(grading.seeds("frozen_lake_mdp", 4), maps, strict=True):
    label = f"{map_name}, is_slippery={slippery}"
    P_ref, R_ref, rho0_ref = frozen_lake.frozen_lake_mdp(map_name, slippery)
    desc = np.asarray(gym.make("FrozenLake-v1", map_name=map_name).unwrapped.desc).ravel()
    ends = np.isin(desc, [b"H", b"G"])
    terminal, live = np.flatnonzero(ends), np.flatnonzero(~ends)
    rng = np.random.default_rng(seed)
    random_pairs = zip(rng.choice(live, 30), rng.integers(0, 4, 30), strict=True)
    pairs = [(0, LEFT), (0, UP), *((int(s), int(a)) for s, a in random_pairs)]
    pairs.append((int(terminal[0]), RIGHT))
    n = 300 if slippery else 1  # without slip every step of a pair lands on the same state
    freq, mean_reward = _sample_gymnasium(map_name, slippery, pairs, n, seed)
    with report.case(f"{label}: shapes, and every P[s, a, :] is a distribution"):
        P, R, rho0 = _lake(map_name, slippery)
        report.require(grading.distribution_message(P, "P[s, a, :]"))
    with report.case(f"{label}: P equals the reference"):
        P, R, rho0 = _lake(map_name, slippery)
        hint = "Repeated next states must be added up; holes and the goal are absorbing."
        report.require(grading.compare(P, P_ref, "P", hint=hint))
    with report.case(f"{label}: R equals the reference"):
        P, R, rho0 = _lake(map_name, slippery)
        hint = "R[s, a] = sum of prob * reward over the listed moves; 0 in holes and at the goal."
        report.require(grading.compare(R, R_ref, "R", hint=hint))
    with report.case(f"{label}: rho0 equals gymnasium's initial distribution"):
        P, R, rho0 = _lake(map_name, slippery)
        report.require(grading.compare(rho0, rho0_ref, "rho0"))
    with report.case(f"{label}: holes and the goal are absorbing with zero reward"):
        P, R, rho0 = _lake(map_name, slippery)
        for s in terminal:
            if not (np.allclose(P[s, :, s], 1) and np.allclose(R[s], 0)):
                raise grading.GradingFailure(
                    f"state {s} ({desc[s].decode()}) must be absorbing with zero reward; got "
                    f"P[{s}, :, {s}] = {np.round(P[s, :, s], 3)}, R[{s}] = {np.round(R[s], 3)}"
                )
    steps = f"{n} sampled steps" if n > 1 else "one sampled step"
    with report.case(f"{label}: {len(pairs)} (s, a) pairs, {steps} each from env.step"):
        P, R, rho0 = _lake(map_name, slippery)
        for (s, a), f, r in zip(pairs, freq, mean_reward, strict=True):
            gap = np.abs(P[s, a] - f)
            if gap.max() > 0.1:
                t = int(gap.argmax())
                raise grading.GradingFailure(
                    f"P[{s}, {a}, :] disagrees with gymnasium: next state {t} has probability "
                    f"{P[s, a, t]:.3f} in your P but was reached in {f[t]:.1%} of {steps}"
                )
            if abs(R[s, a] - r) > 0.1:
                raise grading.GradingFailure(
                    f"R[{s}, {a}] = {R[s, a]:.3f}, but gymnasium paid {r:.3f} on average over "
                    f"{steps}"
                )
report.score()
### END HIDDEN TESTS

# %% [markdown] value_iteration__intro
# ## Exercise 2 — value iteration: `value_iteration` ★ (about 15 min, 8 points)
#
# Implement the Bellman optimality backup (M1-1.2), `Q = R + gamma P V` and
# `V = max_a Q`, iterated from `V = 0`:
#
# * `P V` is the expected value of the next state, `sum_{s'} P[s, a, s'] V[s']`, for
#   every pair `(s, a)`: one array operation, no loop over states;
# * stop when the largest change `delta = max_s |V_new(s) - V(s)|` satisfies
#   `delta <= tol * (1 - gamma) / gamma`; this guarantees `max_s |V(s) - V*(s)| <= tol`
#   (with `gamma = 0` one backup is exact);
# * return `V` of shape `(S,)` and the **greedy** policy as a one-hot array
#   `pi` of shape `(S, A)` (`pi[s, a] = 1` for one maximising action of `Q`
#   computed from the final `V`, zeros elsewhere; any maximiser is fine on ties).
#
# `gamma` lies in `[0, 1)`. Don't change the arrays you are given.
#
# <details><summary>Hint: the backup in numpy</summary>
#
# `P @ V` multiplies the last axis of `P` `(S, A, S)` with `V` `(S,)` and gives `(S, A)`;
# `.max(axis=1)` and `.argmax(axis=1)` then work over the actions.
#
# </details>
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[stop-rule]` Iterate until the stopping rule holds, not a fixed number of sweeps:
#   at `gamma = 0.9` fifty sweeps leave an error of about `0.9^50` of the values.
# * `[one-hot-pi]` `pi` is an `(S, A)` array of zeros with one 1 per row, not the
#   `(S,)` array of greedy action indices.
#
# </details>
#
# *Allowed:* numpy. Everything else in course_lib is switched off while graded.


# %% value_iteration__solution allow=[]
def value_iteration(P, R, gamma, tol=1e-8):
    """Optimal values ``V`` (S,) and a greedy one-hot ``pi`` (S, A) by value iteration (M1-1.2)."""
    ### BEGIN SOLUTION
    S, A, _ = P.shape
    threshold = tol * (1 - gamma) / gamma if gamma > 0 else np.inf
    V = np.zeros(S)
    for _ in range(100_000):  # a safety cap: convergence takes far fewer sweeps
        V_new = (R + gamma * P @ V).max(axis=1)  # (S, A) -> (S,)
        delta = np.abs(V_new - V).max()
        V = V_new
        if delta <= threshold:
            break
    Q = R + gamma * P @ V  # (S, A)
    pi = np.zeros((S, A))
    pi[np.arange(S), Q.argmax(axis=1)] = 1.0
    return V, pi
    ### END SOLUTION


# %% value_iteration__visible points=2
# Visible tests: a one-state MDP with a known answer, the Bellman residual on a random MDP, gamma = 0.
report = grading.Report("value_iteration", points=2)


def _own_state_message(P, R, gamma, V):
    """A message if V is max_a R / (1 - gamma) and not V*: the fixed point of a backup in which
    each state sees its own value, V(s) = max_a [R(s, a) + gamma V(s)] (V over the wrong axis)."""
    V = np.asarray(V, dtype=float)
    own = np.asarray(R).max(axis=1) / (1 - gamma)
    if V.shape != own.shape or not np.all(np.isfinite(V)):
        return None
    residual = np.abs((R + gamma * P @ V).max(axis=1) - V).max()
    if residual > 1e-6 and np.allclose(V, own, rtol=1e-6, atol=1e-6):
        return (
            "your V is max_a R(s, a) / (1 - gamma): the fixed point of V(s) = max_a [R(s, a) + "
            "gamma V(s)], in which each state backs up its own value; P V sums P[s, a, s'] V[s'] "
            "over the next states s' (P @ V, M1-1.2), not P[s, a, s'] V[s]"
        )
    return None


def _greedy_message(P, R, gamma, V, pi):
    """A message if pi is not greedy for Q = R + gamma P V (your V), naming Q = R + P V
    (gamma left out) when pi is greedy for that one instead; None if pi is greedy."""
    pi = np.asarray(pi, dtype=float)
    Q = R + gamma * P @ np.asarray(V, dtype=float)  # (S, A)
    loss = Q.max(axis=1) - (pi * Q).sum(axis=1)  # (S,), 0 for a greedy policy
    if loss.max() <= 1e-6:
        return None
    s = int(loss.argmax())
    Q_1 = R + P @ np.asarray(V, dtype=float)  # gamma left out
    if gamma != 1 and (Q_1.max(axis=1) - (pi * Q_1).sum(axis=1)).max() <= 1e-9 * (
        1 + np.abs(Q_1).max()
    ):
        return (
            f"pi is greedy for Q = R + P V, without gamma: in state {s} it picks an action with "
            f"R + gamma P V = {Q[s].max() - loss[s]:.4f}, but the best action has "
            f"{Q[s].max():.4f} (gamma = {gamma:g}); the greedy Q is R + gamma P V (M1-1.2)"
        )
    return (
        f"pi is not greedy: in state {s} it picks an action with Q = "
        f"{Q[s].max() - loss[s]:.4f}, but the best action has Q = {Q[s].max():.4f}"
    )


with report.case("one state, rewards (1, 2), gamma = 0.5: V = 2 / (1 - 0.5) = 4, pi = (0, 1)"):
    out = report.call(value_iteration, np.ones((1, 2, 1)), np.array([[1.0, 2.0]]), 0.5)
    V, pi = grading.unpack(out, "value_iteration", ("V", "pi"))
    report.require(grading.array_message(V, "V", (1,)) or grading.array_message(pi, "pi", (1, 2)))
    report.require(grading.compare(V, [4.0], "V"))
    report.require(grading.compare(pi, [[0.0, 1.0]], "pi"))
M = grading.random_mdp(0, n_states=5, n_actions=3, gamma=0.9)
with report.case(f"[stop-rule] {M.name}, gamma = 0.9: V is a fixed point of (M1-1.2)"):
    V, pi = grading.unpack(report.call(value_iteration, M.P, M.R, 0.9), "value_iteration", ("V", "pi"))
    report.require(grading.array_message(V, "V", (5,)))
    report.require(_own_state_message(M.P, M.R, 0.9, V))
    report.require(grading.bellman_optimality_message(M.P, M.R, 0.9, V))
with report.case(f"[one-hot-pi] {M.name}, gamma = 0.9: pi is a one-hot (S, A) array"):
    V, pi = grading.unpack(report.call(value_iteration, M.P, M.R, 0.9), "value_iteration", ("V", "pi"))
    if np.shape(pi) == (5,):
        raise grading.GradingFailure(
            "pi has shape (5,): these look like action indices; return the one-hot (S, A) "
            "policy, pi[s, Q[s].argmax()] = 1"
        )
    report.require(grading.array_message(pi, "pi", (5, 3)))
    if not set(np.unique(pi)) <= {0.0, 1.0}:
        raise grading.GradingFailure("pi should be one-hot (entries 0 or 1)")
    report.require(grading.distribution_message(pi, "pi"))
with report.case(f"{M.name}, gamma = 0: one backup is exact, V = max_a R and pi is greedy for R"):
    V, pi = grading.unpack(report.call(value_iteration, M.P, M.R, 0.0), "value_iteration", ("V", "pi"))
    report.require(grading.array_message(V, "V", (5,)) or grading.array_message(pi, "pi", (5, 3)))
    report.require(grading.compare(V, M.R.max(axis=1), "V"))
    report.require(_greedy_message(M.P, M.R, 0.0, V, pi))
report.score()

# %% value_iteration__hidden points=6
# Hidden tests: random MDPs (gamma 0 to 0.99, with/without terminal states): V, residual, greedy pi.
grading.require_attempted(value_iteration)  # fails until value_iteration is written
### BEGIN HIDDEN TESTS
report = grading.Report("value_iteration", points=6)
for i, (seed, gamma) in enumerate(grading.cases("value_iteration")):
    n_terminal = 2 * (i % 2)
    M = grading.random_mdp(seed, n_states=7, n_actions=3, gamma=gamma, n_terminal=n_terminal)
    V_ref, _ = mdp.value_iteration(M.P, M.R, gamma, tol=1e-10)
    Q_ref = mdp.bellman_backup(M.P, M.R, gamma, V_ref)  # (S, A)
    with report.case(f"{M.name}, gamma={gamma}, {n_terminal} terminal states"):
        out = report.call(value_iteration, M.P, M.R, gamma)
        V, pi = grading.unpack(out, "value_iteration", ("V", "pi"))
        report.require(grading.array_message(V, "V", (7,)) or grading.array_message(pi, "pi", (7, 3)))
        report.require(_own_state_message(M.P, M.R, gamma, V) if gamma > 0 else None)
        report.require(grading.compare(V, V_ref, "V", atol=1e-6, rtol=0))
        report.require(grading.bellman_optimality_message(M.P, M.R, gamma, V, atol=1e-6))
        if not set(np.unique(pi)) <= {0.0, 1.0}:
            raise grading.GradingFailure("pi should be a one-hot policy (entries 0 or 1)")
        report.require(grading.distribution_message(pi, "pi"))
        loss = Q_ref.max(axis=1) - (pi * Q_ref).sum(axis=1)  # (S,), 0 for a greedy policy
        if loss.max() > 1e-6:
            report.require(_greedy_message(M.P, M.R, gamma, V, pi))  # _greedy_message: visible cell
            s = int(loss.argmax())
            raise grading.GradingFailure(
                f"pi is not greedy: in state {s} it picks an action with Q = "
                f"{Q_ref[s].max() - loss[s]:.4f}, but the best action has Q = {Q_ref[s].max():.4f}"
            )
M = grading.random_mdp(grading.seeds("value_iteration_tol", 1)[0], n_states=7, gamma=0.9)
V_star, _ = mdp.value_iteration(M.P, M.R, 0.9, tol=1e-12)
with report.case(f"{M.name}, gamma=0.9, tol=0.05: V is within about tol of V*"):
    V, pi = grading.unpack(report.call(value_iteration, M.P, M.R, 0.9, tol=0.05), "value_iteration", ("V", "pi"))
    report.require(grading.array_message(V, "V", (7,)))
    gap = float(np.abs(V - V_star).max())
    if gap > 2 * 0.05:  # the rule guarantees 0.05; twice that leaves room for the last sweep
        raise grading.GradingFailure(
            f"with tol = 0.05, max |V - V*| = {gap:.3g}: the stopping rule "
            "delta <= tol * (1 - gamma) / gamma guarantees at most tol; check the threshold"
        )
M = grading.random_mdp(grading.seeds("value_iteration", 9)[-1], n_states=7, n_terminal=1)
with report.case(f"{M.name}: the input arrays are left unchanged"):
    report.call(value_iteration, M.P, M.R, 0.9, check_inputs=True)
report.score()
### END HIDDEN TESTS

# %% [markdown] policy_evaluation__intro
# ## Exercise 3 — policy evaluation: `policy_evaluation` ★ (about 15 min, 7 points)
#
# Compute `V^pi` **exactly** by solving the linear system (M1-1.3)
#
# `(I - gamma P_pi) V = r_pi`, with `P_pi[s, s'] = sum_a pi[s, a] P[s, a, s']` `(S, S)`
# and `r_pi[s] = sum_a pi[s, a] R[s, a]` `(S,)`.
#
# `pi` is any stochastic policy `(S, A)` (rows sum to one), `gamma` in `[0, 1)`.
# Return `V` of shape `(S,)`. The system is linear in `V`: solve it directly
# (iterating the backup also works if you iterate until the error is below
# `1e-8`, but a direct solve is simpler and exact).
#
# <details><summary>Hint: P_pi and the solve in numpy</summary>
#
# `np.einsum("sa,sat->st", pi, P)` writes `P_pi` in one line, and
# `np.linalg.solve(np.eye(S) - gamma * P_pi, r_pi)` solves the system.
#
# </details>
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[exact]` A fixed number of backup sweeps is not exact: at `gamma = 0.99` a hundred
#   sweeps leave most of the value out.
# * `[r-pi]` `r_pi` weights the rewards by the policy, `sum_a pi[s, a] R[s, a]`; the plain
#   mean over actions is the uniform policy's.
#
# </details>
#
# *Allowed:* numpy. Everything else in course_lib is switched off while graded.


# %% policy_evaluation__solution allow=[]
def policy_evaluation(P, R, gamma, pi):
    """``V^pi`` (S,) from the linear system ``(I - gamma P_pi) V = r_pi`` (M1-1.3)."""
    ### BEGIN SOLUTION
    S = P.shape[0]
    P_pi = np.einsum("sa,sat->st", pi, P)  # (S, S)
    r_pi = (pi * R).sum(axis=1)  # (S,)
    return np.linalg.solve(np.eye(S) - gamma * P_pi, r_pi)
    ### END SOLUTION


# %% policy_evaluation__visible points=2
# Visible tests: a two-state chain with a known answer, and the residual of (M1-1.3) on a random MDP.
report = grading.Report("policy_evaluation", points=2)


def _pe_backup(P, R, gamma, pi):
    """The expectation backup of pi (M1-1.3), V -> r_pi + gamma P_pi V (for the evidence of an
    iteration stopped too early)."""
    P_pi, r_pi = np.einsum("sa,sat->st", pi, P), (pi * R).sum(axis=1)
    return lambda V: r_pi + gamma * P_pi @ V


P2 = np.array([[[0.0, 1.0]], [[0.0, 1.0]]])  # state 0 -> state 1 -> state 1 (one action)
with report.case("chain 0 -> 1 -> 1, rewards (1, 2), gamma = 0.5: V = (1 + 0.5 * 4, 4) = (3, 4)"):
    V = report.call(policy_evaluation, P2, np.array([[1.0], [2.0]]), 0.5, np.ones((2, 1)))
    report.require(grading.array_message(V, "V", (2,)))
    backup = _pe_backup(P2, np.array([[1.0], [2.0]]), 0.5, np.ones((2, 1)))
    report.require(grading.stopped_early_message(backup, V, 1e-8))
    report.require(grading.compare(V, [3.0, 4.0], "V"))
M = grading.random_mdp(1, n_states=5, n_actions=3, gamma=0.9)
pi = grading.random_policy(1, 5, 3)
with report.case(f"[r-pi] {M.name}, a random stochastic pi, gamma = 0.9: V satisfies (M1-1.3)"):
    V = report.call(policy_evaluation, M.P, M.R, 0.9, pi)
    report.require(grading.array_message(V, "V", (5,)))
    report.require(grading.stopped_early_message(_pe_backup(M.P, M.R, 0.9, pi), V, 1e-8))
    report.require(grading.policy_evaluation_message(M.P, M.R, 0.9, pi, V))
with report.case(f"[exact] {M.name}, a random stochastic pi, gamma = 0.99: V satisfies (M1-1.3)"):
    V = report.call(policy_evaluation, M.P, M.R, 0.99, pi)
    report.require(grading.array_message(V, "V", (5,)))
    report.require(grading.stopped_early_message(_pe_backup(M.P, M.R, 0.99, pi), V, 1e-8))
    report.require(grading.policy_evaluation_message(M.P, M.R, 0.99, pi, V))
report.score()

# %% policy_evaluation__hidden points=5
# Hidden tests: random MDPs and policies (gamma 0 to 0.99, with/without terminal states).
grading.require_attempted(policy_evaluation)  # fails until policy_evaluation is written
### BEGIN HIDDEN TESTS
report = grading.Report("policy_evaluation", points=5)
# _pe_backup: defined in the visible cell above
for i, (seed, gamma) in enumerate(grading.cases("policy_evaluation")):
    n_terminal = 2 * (i % 2)
    M = grading.random_mdp(seed, n_states=7, n_actions=3, gamma=gamma, n_terminal=n_terminal)
    pi = grading.random_policy(seed + 1, 7, 3)
    V_ref = mdp.policy_evaluation(M.P, M.R, gamma, pi)
    with report.case(
        f"{M.name}, random pi (seed={seed + 1}), gamma={gamma}, {n_terminal} terminal"
    ):
        V = report.call(policy_evaluation, M.P, M.R, gamma, pi)
        report.require(grading.array_message(V, "V", (7,)))
        report.require(grading.stopped_early_message(_pe_backup(M.P, M.R, gamma, pi), V, 1e-8))
        report.require(grading.policy_evaluation_message(M.P, M.R, gamma, pi, V, atol=1e-6))
        report.require(grading.compare(V, V_ref, "V", atol=1e-6, rtol=0))
seed = grading.seeds("policy_evaluation", 9)[-1]
M = grading.random_mdp(seed, n_states=7, n_actions=3, gamma=0.95)
V_star, pi_star = mdp.value_iteration(M.P, M.R, 0.95, tol=1e-10)
with report.case(f"{M.name}, gamma=0.95, the deterministic optimal policy: V^pi = V*"):
    V = report.call(policy_evaluation, M.P, M.R, 0.95, pi_star)
    report.require(grading.array_message(V, "V", (7,)))
    # a residual above (1 + gamma) 1e-6 < 2e-6: never fails a V within 1e-6 of V*
    report.require(grading.stopped_early_message(_pe_backup(M.P, M.R, 0.95, pi_star), V, 1e-8,
                                                 atol=2e-6))
    report.require(grading.compare(V, V_star, "V", atol=1e-6))
pi = grading.random_policy(seed, 7, 3)
with report.case(f"{M.name}: the input arrays are left unchanged"):
    report.call(policy_evaluation, M.P, M.R, 0.95, pi, check_inputs=True)
report.score()
### END HIDDEN TESTS

# %% [markdown] occupancy_measure__intro
# ## Exercise 4 — discounted occupancy measure: `occupancy_measure` ★★ (about 20 min, 10 points)
#
# The discounted state-action occupancy of a policy is
# `x[s, a] = sum_t gamma^t Pr(s_t = s, a_t = a)` (M1-1.5). Compute it from the
# **flow-conservation** equations for the state occupancy `d[s] = sum_a x[s, a]`:
#
# `d = rho0 + gamma P_pi^T d` (with `P_pi` of exercise 3): the mass that starts in a state
# plus the discounted mass that flows into it. This is a linear system for `d`; then
# `x[s, a] = d[s] pi[s, a]`.
#
# <details><summary>Hint: the solve in numpy</summary>
#
# `d = np.linalg.solve(np.eye(S) - gamma * P_pi.T, rho0)` `(S,)`, then `x = d[:, None] * pi`.
#
# </details>
#
# The return is linear in `x`, `(x * R).sum() == rho0 @ V^pi`. Return `x` of shape `(S, A)`.
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[transpose]` Mass flows *from* `s` *to* `s'`: the system is `(I - gamma P_pi^T) d = rho0`
#   with the transpose (`P_pi[s, s']` is a row per *source* state).
# * `[not-normalised]` The result is **not** normalised: `x.sum() == 1 / (1 - gamma)`,
#   not 1.
# * `[rho0]` Start from the given `rho0`, not from the uniform distribution.
#
# </details>
#
# *Allowed:* numpy. Everything else in course_lib is switched off while graded.


# %% occupancy_measure__solution allow=[]
def occupancy_measure(P, pi, rho0, gamma):
    """Discounted occupancy ``x`` (S, A), ``x[s, a] = sum_t gamma^t Pr(s_t=s, a_t=a)`` (M1-1.5)."""
    ### BEGIN SOLUTION
    S = P.shape[0]
    P_pi = np.einsum("sa,sat->st", pi, P)  # (S, S)
    d = np.linalg.solve(np.eye(S) - gamma * P_pi.T, rho0)  # (S,) state occupancy
    return d[:, None] * pi  # (S, A)
    ### END SOLUTION


# %% occupancy_measure__visible points=2
# Visible tests: a two-state chain with a known answer; mass, flow and linearity on a random MDP.
report = grading.Report("occupancy_measure", points=2)
P2 = np.array([[[0.0, 1.0]], [[0.0, 1.0]]])  # state 0 -> state 1 -> state 1 (one action)
with report.case("[transpose] chain 0 -> 1 -> 1 from state 0, gamma = 0.5: x = (1, 0.5 + 0.25 + ...) = (1, 1)"):
    x = report.call(occupancy_measure, P2, np.ones((2, 1)), np.array([1.0, 0.0]), 0.5)
    report.require(grading.array_message(x, "x", (2, 1)))
    if np.allclose(x, [[1.0], [0.0]]):
        raise grading.GradingFailure(
            "x = (1, 0): no mass reached state 1. That is what (I - gamma P_pi) d = rho0 gives; "
            "mass flows from s to s', so solve (I - gamma P_pi^T) d = rho0 (mind the transpose)"
        )
    report.require(grading.compare(x, [[1.0], [1.0]], "x"))
M = grading.random_mdp(2, n_states=5, n_actions=3, gamma=0.9)
pi = grading.random_policy(2, 5, 3)
with report.case(f"[not-normalised] {M.name}, random pi, gamma = 0.9: mass 10, flow, linearity"):
    x = report.call(occupancy_measure, M.P, pi, M.rho0, 0.9)
    report.require(grading.array_message(x, "x", (5, 3)))
    if abs(x.sum() - 10) > 1e-6:
        why = (" (you normalised it: the discounted occupancy is not a distribution)"
               if abs(x.sum() - 1) < 1e-6 else "")
        raise grading.GradingFailure(
            f"x sums to {x.sum():.6g}; it should sum to 1 / (1 - 0.9) = 10{why}"
        )
    report.require(grading.flow_conservation_message(M.P, x, M.rho0, 0.9))
    J = M.rho0 @ mdp.policy_evaluation(M.P, M.R, 0.9, pi)
    if abs((x * M.R).sum() - J) > 1e-6:
        raise grading.GradingFailure(f"sum x * R = {(x * M.R).sum():.6g} but rho0 . V^pi = {J:.6g}")
with report.case(f"[rho0] {M.name}, random pi, gamma = 0.9, all initial mass on state 3"):
    x = report.call(occupancy_measure, M.P, pi, np.eye(5)[3], 0.9)
    report.require(grading.array_message(x, "x", (5, 3)))
    report.require(grading.compare(x, mdp.occupancy_measure(M.P, pi, np.eye(5)[3], 0.9), "x",
                                   hint="does your x depend on rho0? d_0 = rho0"))
report.score()

# %% occupancy_measure__hidden points=8
# Hidden tests: random MDPs and policies (gamma 0 to 0.99, terminal states): mass, flow, linearity.
grading.require_attempted(occupancy_measure)  # fails until occupancy_measure is written
### BEGIN HIDDEN TESTS
report = grading.Report("occupancy_measure", points=8)
for i, (seed, gamma) in enumerate(grading.cases("occupancy_measure")):
    n_terminal = 2 * (i % 2)
    M = grading.random_mdp(seed, n_states=7, n_actions=3, gamma=gamma, n_terminal=n_terminal)
    pi = grading.random_policy(seed + 1, 7, 3)
    x_ref = mdp.occupancy_measure(M.P, pi, M.rho0, gamma)
    J = M.rho0 @ mdp.policy_evaluation(M.P, M.R, gamma, pi)  # the return, rho0 . V^pi
    mass = 1 / (1 - gamma)
    with report.case(
        f"{M.name}, random pi (seed={seed + 1}), gamma={gamma}, {n_terminal} terminal"
    ):
        x = report.call(occupancy_measure, M.P, pi, M.rho0, gamma)
        report.require(grading.array_message(x, "x", (7, 3)))
        if abs(x.sum() - mass) > 1e-6 * (1 + mass):
            P_pi = np.einsum("sa,sat->st", pi, M.P)
            no_t = np.linalg.solve(np.eye(7) - gamma * P_pi, M.rho0)[:, None] * pi
            if abs(x.sum() - 1) < 1e-6:
                why = " (you normalised it: the discounted occupancy is not a distribution)"
            elif np.allclose(x, no_t, atol=1e-6):
                why = (" (you solved (I - gamma P_pi) d = rho0; mass flows from s to s', so the "
                       "system needs the transpose, (I - gamma P_pi^T) d = rho0)")
            else:
                why = ""
            raise grading.GradingFailure(
                f"x sums to {x.sum():.6g}; the total mass of a discounted occupancy is "
                f"1 / (1 - gamma) = {mass:.6g}{why}"
            )
        report.require(grading.flow_conservation_message(M.P, x, M.rho0, gamma, atol=1e-6))
        if abs((x * M.R).sum() - J) > 1e-6 * (1 + abs(J)):
            raise grading.GradingFailure(
                f"sum x * R = {(x * M.R).sum():.6g}, but the return rho0 . V^pi is {J:.6g}"
            )
        report.require(grading.compare(x, x_ref, "x", atol=1e-6))
seed = grading.seeds("occupancy_measure", 9)[-1]
M = grading.random_mdp(seed, n_states=7, n_actions=3, gamma=0.9)
pi = grading.random_policy(seed, 7, 3)
rho0 = np.eye(7)[3]
with report.case(f"{M.name}, gamma=0.9, all initial mass on state 3"):
    x = report.call(occupancy_measure, M.P, pi, rho0, 0.9)
    x_ref = mdp.occupancy_measure(M.P, pi, rho0, 0.9)
    report.require(grading.array_message(x, "x", (7, 3)))
    report.require(grading.compare(x, x_ref, "x", atol=1e-6, hint="Does your x depend on rho0?"))
with report.case(f"{M.name}: the input arrays are left unchanged"):
    report.call(occupancy_measure, M.P, pi, rho0, 0.9, check_inputs=True)
report.score()
### END HIDDEN TESTS

# %% [markdown] feature_expectations__intro
# ## Exercise 5 — empirical feature expectations: `feature_expectations` ★ (about 10 min, 6 points)
#
# With a linear reward `R = phi @ theta`, a policy's return is `theta . mu(pi)`
# with feature expectations `mu(pi) = sum_{s,a} x[s, a] phi[s, a, :]` (M1-3.1). From
# `N` demonstrations of `T` steps we estimate the expert's `mu_E` by (M1-3.2):
#
# `mu_E[k] = (1 / N) sum_n sum_{t < T} gamma^t phi[s^n_t, a^n_t, k]`.
#
# `states` and `actions` are integer arrays of shape `(N, T)` (`actions[n, t]`
# is taken in `states[n, t]`), `phi` has shape `(S, A, K)`, `gamma` lies in
# `[0, 1]` (1 gives plain feature counts; `gamma^0 = 1` also for `gamma = 0`).
# Return `mu_E` of shape `(K,)`.
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[discount]` Weight step `t` by `gamma^t` (counting from `t = 0` in every trajectory).
# * `[mean-over-demos]` Average over the `N` demonstrations; the sum grows with `N`.
#
# </details>
#
# <details><summary>Hint</summary>
#
# Fancy indexing `phi[states, actions]` gives an `(N, T, K)` array.
# </details>
#
# *Allowed:* numpy. Everything else in course_lib is switched off while graded.


# %% feature_expectations__solution allow=[]
def feature_expectations(states, actions, phi, gamma):
    """Empirical discounted feature expectations ``mu_E`` (K,) of ``N`` demonstrations (M1-3.2)."""
    ### BEGIN SOLUTION
    states, actions = np.asarray(states), np.asarray(actions)
    N, T = states.shape
    discounts = gamma ** np.arange(T)  # (T,)
    return np.einsum("t,ntk->k", discounts, phi[states, actions]) / N  # (N, T, K) -> (K,)
    ### END SOLUTION


# %% feature_expectations__visible points=1
# Visible test: two hand-made trajectories with one-hot state-action features.
report = grading.Report("feature_expectations", points=1)
phi = np.eye(6).reshape(3, 2, 6)  # feature k = 2 s + a: the one-hot of the pair (s, a)
states, actions = np.array([[0, 1, 2], [2, 2, 2]]), np.array([[1, 0, 0], [1, 1, 1]])
first = np.array([0, 1, 0.5, 0, 0.25, 0])  # (0, 1), (1, 0), (2, 0) with weights 1, 0.5, 0.25
second = np.array([0, 0, 0, 0, 0, 1.75])  # (2, 1) three times
with report.case("[discount] one trajectory of T = 3 steps, gamma = 0.5, one-hot (s, a) features"):
    mu = report.call(feature_expectations, states[:1], actions[:1], phi, 0.5)
    report.require(grading.array_message(mu, "mu_E", (6,)))
    hint = "step t is weighted by gamma^t = 1, 0.5, 0.25"
    steps = [1, 2, 4]  # the one-hot index 2 s + a of the pair visited at t = 0, 1, 2
    others = np.delete(np.asarray(mu, dtype=float), steps)
    if grading.compare(mu, first, "mu_E") and np.allclose(others, 0, atol=1e-9):
        mine = np.asarray(mu, dtype=float)[steps]
        weights = ", ".join(f"{w:.4g}" for w in mine)
        ratio = mine / np.array([1.0, 0.5, 0.25])
        same = np.allclose(ratio, ratio[0], rtol=1e-9) and not np.isclose(ratio[0], 1)
        factor = {1 / 3: "1/T = 1/3 (a mean over the T = 3 steps where their discounted sum "
                         "belongs?)", 3.0: "T = 3"}
        said = next((f"; each is {w} times the expected weight" for c, w in factor.items()
                     if same and np.isclose(ratio[0], c, rtol=1e-9)), "")
        raise grading.GradingFailure(
            f"with one-hot (s, a) features mu_E lists the weight of each step: yours weights "
            f"steps t = 0, 1, 2 by {weights}, expected 1, 0.5, 0.25{said}",
            hint=hint,
        )
    report.require(grading.compare(mu, first, "mu_E", hint=hint))
with report.case("[mean-over-demos] N = 2 trajectories of T = 3 steps, gamma = 0.5"):
    mu = report.call(feature_expectations, states, actions, phi, 0.5)
    report.require(grading.array_message(mu, "mu_E", (6,)))
    if np.allclose(mu, first + second):
        raise grading.GradingFailure("mu_E is the sum over the N = 2 demonstrations; "
                                     "(M1-3.2) takes their mean (divide by N)")
    hint = "weights gamma^t = 1, 0.5, 0.25, and the mean over the N = 2 demonstrations"
    report.require(grading.compare(mu, (first + second) / 2, "mu_E", hint=hint))
report.score()

# %% feature_expectations__hidden points=5
# Hidden tests: random demonstrations, action-dependent features, gamma 0 to 1, N != T.
grading.require_attempted(feature_expectations)  # fails until feature_expectations is written
### BEGIN HIDDEN TESTS
report = grading.Report("feature_expectations", points=5)
hint = "weights gamma^t over time (axis 1), the mean over demonstrations (axis 0), phi[s_t, a_t]"
for seed, gamma in grading.cases("feature_expectations", gammas=(0.0, 0.5, 0.9, 1.0)):
    rng = np.random.default_rng(seed)
    N, T = int(rng.integers(2, 6)), int(rng.integers(6, 11))
    phi = rng.normal(size=(6, 3, 4))
    states, actions = rng.integers(0, 6, size=(N, T)), rng.integers(0, 3, size=(N, T))
    mu_ref = feature_matching.feature_expectations(states, actions, phi, gamma)
    with report.case(f"random demonstrations (seed={seed}), N={N}, T={T}, gamma={gamma}"):
        mu = report.call(feature_expectations, states, actions, phi, gamma)
        report.require(grading.array_message(mu, "mu_E", (4,)))
        if gamma == 0 and np.allclose(mu, 0, atol=1e-12) and not np.allclose(mu_ref, 0):
            raise grading.GradingFailure(
                "at gamma = 0 mu_E is the mean of phi[s_0, a_0] over the demonstrations (the "
                "first step has weight gamma^0 = 1); yours is 0 in every entry", hint=hint
            )
        report.require(grading.compare(mu, mu_ref, "mu_E", hint=hint))
seed = grading.seeds("feature_expectations", 9)[-1]
rng = np.random.default_rng(seed)
phi = rng.normal(size=(6, 3, 4))
states, actions = rng.integers(0, 6, size=(1, 12)), rng.integers(0, 3, size=(1, 12))
mu_ref = feature_matching.feature_expectations(states, actions, phi, 0.9)
with report.case(f"a single demonstration (N=1, T=12, seed={seed}), gamma=0.9"):
    mu = report.call(feature_expectations, states, actions, phi, 0.9)
    report.require(grading.array_message(mu, "mu_E", (4,)) or grading.compare(mu, mu_ref, "mu_E"))
report.score()
### END HIDDEN TESTS

# %% [markdown] max_margin_irl__intro
# ## Exercise 6 — Max-Margin IRL with cutting planes: `max_margin_irl` ★★★ (about 40 min, 13 points)
#
# Find reward weights under which the expert beats every policy by the largest margin (M1-3.3):
#
# `maximise_{theta, t} t`  subject to  `theta . (mu_E - mu(pi)) >= t` for all policies `pi`,
# and `||theta||_2 <= 1`.
#
# There are too many policies to list, so add them one at a time (M1-3.4):
#
# 1. start with the uniformly random policy, `mus = [mu(pi_uniform)]`;
# 2. solve the problem above over the policies in `mus` only — a small
#    second-order cone program in cvxpy (what are its variables and constraints?);
# 3. find the most violated constraint: the optimal policy for the reward
#    `R = phi @ theta` (your `value_iteration`), and its feature expectations
#    `mu_new = sum_{s,a} x[s, a] phi[s, a, :]` (M1-3.1) from your `occupancy_measure`;
# 4. the **true** margin of `theta` is `theta . (mu_E - mu_new)` (no policy does
#    better against `theta`). Stop when it is at least `t - eps`; otherwise add
#    `mu_new` to `mus` and go back to 2 (at most `max_iter` times).
#
# **Return** `(theta, margin)`: the `theta` (shape `(K,)`) with the largest true
# margin you found, and that margin (a float). Solvers may overshoot the ball by
# about `1e-9`; rescale with `theta / max(1, ||theta||)`.
#
# By duality the optimal margin is the distance from `mu_E` to the set of
# feature expectations that policies can achieve: it is `0` when some (possibly
# stochastic) policy achieves `mu_E` (the optimal `theta` is then not unique),
# and positive when `mu_E` lies outside that set (e.g. estimated from a few
# demonstrations); then `theta` points from the closest achievable `mu` to `mu_E`.
# The tests check that your `theta` really separates the expert by the margin
# you report, that `||theta|| <= 1` and that the margin is the optimal one.
#
# <details><summary>Hint: the master problem in cvxpy</summary>
#
# With `G = mu_E - np.array(mus)` `(n, K)` and `theta, t = cp.Variable(K), cp.Variable()`,
# maximise `t` subject to `G @ theta >= t` and `cp.norm(theta, 2) <= 1`.
# </details>
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[unit-ball]` Keep `||theta||_2 <= 1` in the master problem: without it the margin is
#   unbounded whenever the expert is separable.
# * `[sign]` The constraints are `theta . (mu_E - mu_i) >= t`: the expert must beat the
#   other policies, not the other way round.
#
# </details>
#
# *Allowed:* numpy, cvxpy, your `value_iteration` and `occupancy_measure` (they
# are replaced by the reference versions while this exercise is graded).
# Everything else in course_lib is switched off while graded.


# %% max_margin_irl__solution allow=[]
def max_margin_irl(P, phi, rho0, mu_E, gamma, eps=1e-6, max_iter=50):
    """Max-Margin IRL (M1-3.3) by cutting planes (M1-3.4); returns ``(theta, margin)``."""
    ### BEGIN SOLUTION
    S, A, K = phi.shape

    def mu_of(pi):
        x = occupancy_measure(P, pi, rho0, gamma)  # (S, A)
        return np.einsum("sa,sak->k", x, phi)  # (K,), eq. (M1-3.1)

    mus = [mu_of(np.full((S, A), 1.0 / A))]
    best_theta, best_margin = np.zeros(K), -np.inf
    for _ in range(max_iter):
        G = mu_E - np.array(mus)  # (n, K): one cutting plane per row
        theta, t = cp.Variable(K), cp.Variable()
        cp.Problem(cp.Maximize(t), [G @ theta >= t, cp.norm(theta, 2) <= 1]).solve()
        theta_k = theta.value / max(1.0, np.linalg.norm(theta.value))
        _, pi = value_iteration(P, phi @ theta_k, gamma)  # most violating policy
        mu_new = mu_of(pi)
        margin = float(theta_k @ (mu_E - mu_new))  # true margin of theta_k
        if margin > best_margin:
            best_theta, best_margin = theta_k, margin
        if margin >= t.value - eps:
            break
        mus.append(mu_new)
    return best_theta, best_margin
    ### END SOLUTION


# %% max_margin_irl__visible points=2
# Visible test: an expert a little better than the optimal policy of a known reward.
report = grading.Report("max_margin_irl", points=2)
_stages = {  # while graded, your planner and occupancy measure are replaced by the references
    "value_iteration": lambda P, R, gamma, tol=1e-8: mdp.value_iteration(P, R, gamma, tol=tol),
    "occupancy_measure": lambda P, pi, rho0, gamma: mdp.occupancy_measure(P, pi, rho0, gamma),
}
M = grading.random_mdp(3, n_states=5, n_actions=2, gamma=0.9)
phi = np.random.default_rng(3).normal(size=(5, 2, 3))
theta_true = np.array([0.6, -0.8, 0.0])
pi_star = mdp.value_iteration(M.P, phi @ theta_true, 0.9)[1]
x_star = mdp.occupancy_measure(M.P, pi_star, M.rho0, 0.9)
mu_E = feature_matching.policy_feature_expectations(x_star, phi) + 0.5 * theta_true
def _recording(planned):
    """The reference planner, keeping in ``planned`` every reward your loop hands to it."""
    def planner(P, R, gamma, tol=1e-8):
        planned.append(np.array(R, dtype=float))
        return mdp.value_iteration(P, R, gamma, tol=tol)
    return planner


def _first_cut_message(theta, margin, P, phi, rho0, mu_E, gamma, theta_ref, planned, best):
    """A message if theta is the answer of the first master problem, the one with the uniform
    policy's cut only: (mu_E - mu_uniform) / ||mu_E - mu_uniform||, while the answer differs.
    ``planned``: the rewards your loop handed to value_iteration, which tell a loop that stopped
    after the first master problem from one that went on but kept the first iterate."""
    S, A, _ = phi.shape
    x_u = mdp.occupancy_measure(P, np.full((S, A), 1.0 / A), rho0, gamma)
    g = np.asarray(mu_E) - feature_matching.policy_feature_expectations(x_u, phi)
    first = g / np.linalg.norm(g)
    theta = np.asarray(theta, dtype=float)
    if not np.allclose(theta, first, atol=1e-4) or np.allclose(first, theta_ref, atol=1e-3):
        return None
    head = ("your theta is (mu_E - mu_uniform) / ||mu_E - mu_uniform||, the answer of the first "
            "master problem, whose only cut is the uniform policy's")
    rewards = []  # the different rewards your loop handed to value_iteration, in order
    for R_k in planned:
        if not any(R_k.shape == r.shape and np.allclose(R_k, r, atol=1e-9) for r in rewards):
            rewards.append(R_k)
    if not rewards:
        return (f"{head}: your loop never handed a reward to value_iteration, so no policy "
                "after the uniform one was ever checked (M1-3.4, step 3): does it return after "
                "the first master problem?")
    if len(rewards) == 1:
        return (f"{head}: the cuts of the later iterations never changed it (M1-3.4): is each "
                "new policy's mu added to the cuts, and does the loop go on until the margin "
                "reaches t?")
    x_1 = mdp.occupancy_measure(P, mdp.value_iteration(P, phi @ first, gamma)[1], rho0, gamma)
    true_1 = float(first @ (mu_E - feature_matching.policy_feature_expectations(x_1, phi)))
    t_1 = float(np.linalg.norm(g))  # the first master problem's optimum t
    if np.ndim(margin) == 0 and np.isfinite(margin) and abs(float(margin) - t_1) <= 1e-5 * (
        1 + t_1
    ):
        told = (f"you report margin {float(margin):.6g}, that problem's t (an upper bound), "
                f"while the true margin theta . (mu_E - mu(pi_theta)) of this theta is "
                f"{true_1:.6g}")
    else:
        told = f"the true margin theta . (mu_E - mu(pi_theta)) of this theta is {true_1:.6g}"
    return (f"{head}, although your loop went on: it handed {len(rewards)} different rewards "
            f"phi @ theta to value_iteration, so cuts were added. But {told}, below the "
            f"optimum {best:.6g}: is the best iterate chosen and reported by its true margin "
            "theta_k . (mu_E - mu_new) (M1-3.4, step 4), not by t?")


def _l1_ball_message(theta, margin, best):
    """A message if theta lies on the L1 sphere inside the L2 ball and the margin is not the
    optimum: the master problem constrained ||theta||_1 <= 1 instead of ||theta||_2 <= 1."""
    if np.ndim(margin) != 0:
        return None
    theta = np.asarray(theta, dtype=float)
    l1, l2 = float(np.abs(theta).sum()), float(np.linalg.norm(theta))
    wrong = abs(float(margin) - best) > 1e-4 * (1 + abs(best))
    if wrong and abs(l1 - 1) <= 1e-6 and l2 < 1 - 1e-4:
        return (f"your theta has ||theta||_1 = {l1:.6g} and ||theta||_2 = {l2:.4g}, margin "
                f"{float(margin):.6g}: it lies on the L1 ball; the ball of (M1-3.3) is the L2 "
                f"ball ||theta||_2 <= 1 (cp.norm(theta, 2)), where the optimal margin is "
                f"{best:.6g}")
    return None


with report.case("[unit-ball] mu_E 0.5 beyond the best policy for theta_true: ||theta|| <= 1"):
    out = report.call(max_margin_irl, M.P, phi, M.rho0, mu_E, gamma=0.9, substitute=_stages)
    theta, margin = grading.unpack(out, "max_margin_irl", ("theta", "margin"))
    report.require(grading.array_message(theta, "theta", (3,)))
    if np.linalg.norm(theta) > 1 + 1e-6:
        raise grading.GradingFailure(f"||theta|| = {np.linalg.norm(theta):.4g} > 1: keep the "
                                     "constraint cp.norm(theta, 2) <= 1 (M1-3.3)")
with report.case("[sign] mu_E 0.5 beyond the best policy for theta_true = (0.6, -0.8, 0)"):
    planned = []  # the rewards your loop hands to value_iteration
    out = report.call(max_margin_irl, M.P, phi, M.rho0, mu_E, gamma=0.9,
                      substitute={**_stages, "value_iteration": _recording(planned)})
    theta, margin = grading.unpack(out, "max_margin_irl", ("theta", "margin"))
    report.require(grading.array_message(theta, "theta", (3,)))
    if np.linalg.norm(theta) > 1 + 1e-6:
        raise grading.GradingFailure(f"||theta|| = {np.linalg.norm(theta):.4g} > 1")
    report.require(_first_cut_message(theta, margin, M.P, phi, M.rho0, mu_E, 0.9, theta_true,
                                      planned, 0.5))
    report.require(_l1_ball_message(theta, margin, 0.5))
    if np.ndim(margin) != 0 or abs(float(margin) - 0.5) > 1e-4:
        raise grading.GradingFailure(
            f"margin = {margin}; expected 0.5, the distance from mu_E to the best achievable mu"
        )
    report.require(grading.compare(theta, theta_true, "theta", atol=1e-3,
                                   hint="theta points from the best achievable mu towards mu_E"))
report.score()

# %% max_margin_irl__hidden points=11
# Hidden tests: known-answer, sampled and non-separable experts; separation, norm, optimal margin.
grading.require_attempted(max_margin_irl)  # fails until max_margin_irl is written
### BEGIN HIDDEN TESTS
report = grading.Report("max_margin_irl", points=11)
_stages = {  # the exercises this one builds on, as references
    "value_iteration": lambda P, R, gamma, tol=1e-8: mdp.value_iteration(P, R, gamma, tol=tol),
    "occupancy_measure": lambda P, pi, rho0, gamma: mdp.occupancy_measure(P, pi, rho0, gamma),
    "policy_evaluation": lambda P, R, gamma, pi: mdp.policy_evaluation(P, R, gamma, pi),
    "feature_expectations": lambda s, a, phi, gamma: feature_matching.feature_expectations(
        s, a, phi, gamma
    ),
}


def _mu(P, pi, rho0, gamma, phi):
    x = mdp.occupancy_measure(P, pi, rho0, gamma)
    return feature_matching.policy_feature_expectations(x, phi)


def _check_max_margin(label, P, phi, rho0, mu_E, gamma, theta_expected=None):
    """One case: separation by the reported margin, ||theta|| <= 1, the optimal margin."""
    K = phi.shape[2]
    best = max_margin.max_margin_irl(P, phi, rho0, mu_E, gamma).margin
    with report.case(label):
        planned = []  # the rewards your loop hands to value_iteration (_recording: visible cell)
        out = report.call(max_margin_irl, P, phi, rho0, mu_E, gamma=gamma,
                          substitute={**_stages, "value_iteration": _recording(planned)})
        theta, margin = grading.unpack(out, "max_margin_irl", ("theta", "margin"))
        report.require(grading.array_message(theta, "theta", (K,)))
        if np.ndim(margin) != 0 or not np.isfinite(margin):
            raise grading.GradingFailure(f"margin should be a finite number; got {margin!r}")
        margin = float(margin)
        if theta_expected is not None:
            report.require(_first_cut_message(theta, margin, P, phi, rho0, mu_E, gamma,
                                              theta_expected, planned, best))
        if np.linalg.norm(theta) > 1 + 1e-6:
            raise grading.GradingFailure(
                f"||theta||_2 = {np.linalg.norm(theta):.6g} > 1: the program (M1-3.3) keeps theta "
                "in the unit ball"
            )
        pi_hat = mdp.value_iteration(P, phi @ theta, gamma)[1]  # the most violating policy
        achieved = float(theta @ (mu_E - _mu(P, pi_hat, rho0, gamma, phi)))
        if achieved < margin - 1e-5 * (1 + abs(margin)):
            raise grading.GradingFailure(
                f"you report margin {margin:.6g}, but the optimal policy for R = phi @ theta has "
                f"theta . (mu_E - mu) = {achieved:.6g}: theta does not separate the expert by "
                "that margin (did the loop stop before the most violated constraint was "
                "satisfied, or is the margin you report the master problem's t rather than the "
                "true margin theta . (mu_E - mu_new)?)"
            )
        report.require(_l1_ball_message(theta, margin, best))
        if abs(margin - best) > 1e-4 * (1 + abs(best)):
            raise grading.GradingFailure(
                f"margin {margin:.6g} is not the optimum {best:.6g} of (M1-3.3)"
            )
        if theta_expected is not None:
            hint = "here the optimal theta is unique"
            report.require(grading.compare(theta, theta_expected, "theta", atol=2e-3, hint=hint))


for i, seed in enumerate(grading.seeds("max_margin_irl", 3)):
    rng = np.random.default_rng(seed)
    gamma, delta = [(0.5, 0.3), (0.9, 1.0), (0.9, 0.05)][i]
    M = grading.random_mdp(seed, n_states=8, n_actions=3, gamma=gamma, n_terminal=i % 2)
    phi = rng.normal(size=(8, 3, 4))
    theta_true = rng.normal(size=4)
    theta_true /= np.linalg.norm(theta_true)
    pi_star = mdp.value_iteration(M.P, phi @ theta_true, gamma)[1]
    mu_E = _mu(M.P, pi_star, M.rho0, gamma, phi) + delta * theta_true
    label = f"{M.name}, gamma={gamma}: expert {delta} beyond the optimal policy of a known theta"
    _check_max_margin(label, M.P, phi, M.rho0, mu_E, gamma, theta_expected=theta_true)
    if i == 1:  # a finite sample of the expert: mu_E lies outside the achievable set
        demos = mdp.sample_trajectories(M.P, pi_star, M.rho0, 30, 80, np.random.default_rng(seed))
        mu_E = feature_matching.feature_expectations(*demos, phi, gamma)
        label = f"{M.name}, gamma={gamma}: mu_E from 30 sampled demonstrations (seed={seed})"
        _check_max_margin(label, M.P, phi, M.rho0, mu_E, gamma)
    if i == 2:  # a stochastic expert inside the achievable set: the optimal margin is 0
        pi_mix = 0.5 * pi_star + 0.5 * grading.random_policy(seed, 8, 3)
        mu_E = _mu(M.P, pi_mix, M.rho0, gamma, phi)
        label = f"{M.name}, gamma={gamma}: a stochastic expert, not separable (margin 0)"
        _check_max_margin(label, M.P, phi, M.rho0, mu_E, gamma)
lake = frozen_lake.frozen_lake("4x4", is_slippery=True, gamma=0.9)
tiles = lake.desc.ravel()
state_phi = np.stack([tiles == "G", tiles == "H", np.isin(tiles, ["F", "S"])], axis=-1)
phi = np.repeat(state_phi[:, None, :].astype(float), 4, axis=1)  # (S, A, 3): goal, hole, frozen
pi_lake = mdp.value_iteration(lake.mdp.P, phi @ np.array([1.0, -1.0, 0.0]), 0.9)[1]
demos = mdp.sample_trajectories(
    lake.mdp.P, pi_lake, lake.mdp.rho0, 40, 60, np.random.default_rng(7)
)
mu_E = feature_matching.feature_expectations(*demos, phi, 0.9)
label = "FrozenLake 4x4 slippery, gamma=0.9, goal/hole/frozen features, 40 sampled demonstrations"
_check_max_margin(label, lake.mdp.P, phi, lake.mdp.rho0, mu_E, 0.9)
# max_iter = 3 stops the loop before it converges: the best iterate is the first, not the last.
M = grading.random_mdp(2, n_states=6, n_actions=3, gamma=0.9)
rng = np.random.default_rng(2)
phi = rng.normal(size=(6, 3, 3))
theta_true = rng.normal(size=3)
theta_true /= np.linalg.norm(theta_true)
pi_star = mdp.value_iteration(M.P, phi @ theta_true, 0.9)[1]
mu_E = _mu(M.P, pi_star, M.rho0, 0.9, phi) + 0.3 * theta_true
planned = []  # the rewards R = phi @ theta_k your loop hands to value_iteration


def _recording_planner(P, R, gamma, tol=1e-8):
    planned.append(np.array(R, dtype=float))
    return mdp.value_iteration(P, R, gamma, tol=tol)


with report.case(f"{M.name}, gamma=0.9, max_iter=3 (stopped before convergence): the best iterate"):
    out = report.call(max_margin_irl, M.P, phi, M.rho0, mu_E, gamma=0.9, max_iter=3,
                      substitute={**_stages, "value_iteration": _recording_planner})
    theta, margin = grading.unpack(out, "max_margin_irl", ("theta", "margin"))
    report.require(grading.array_message(theta, "theta", (3,)))
    if np.ndim(margin) != 0 or not np.isfinite(margin):
        raise grading.GradingFailure(f"margin should be a finite number; got {margin!r}")
    margin, features = float(margin), phi.reshape(-1, 3)
    iterates = []  # (theta_k, its true margin) for every planned reward of the form phi @ theta
    for R_k in planned:
        theta_k = np.linalg.lstsq(features, R_k.reshape(-1), rcond=None)[0]
        if R_k.shape == (6, 3) and np.allclose(features @ theta_k, R_k.reshape(-1), atol=1e-9):
            pi_k = mdp.value_iteration(M.P, R_k, 0.9)[1]
            iterates.append((theta_k, float(theta_k @ (mu_E - _mu(M.P, pi_k, M.rho0, 0.9, phi)))))
    distinct = []  # the thetas in the order first handed to value_iteration, each once
    for theta_k, m_k in iterates:
        if not any(np.allclose(theta_k, d, atol=1e-9) for d, _ in distinct):
            distinct.append((theta_k, m_k))
    if distinct:
        k_best = int(np.argmax([m for _, m in distinct]))
        best_k, n = distinct[k_best][1], len(distinct)
        if margin < best_k - 1e-5 * (1 + abs(best_k)):
            theta_last, margin_last = iterates[-1]
            yours = [j for j, (d, _) in enumerate(distinct) if np.allclose(theta, d, atol=1e-6)]
            if (np.allclose(theta, theta_last, atol=1e-6)
                    and abs(margin - margin_last) <= 1e-5 * (1 + abs(margin_last))):
                raise grading.GradingFailure(  # theta and margin of the last iterate
                    f"you return margin {margin:.6g} with the last of the {n} thetas whose "
                    f"rewards your loop handed to value_iteration (its true margin), but theta "
                    f"number {k_best + 1} of them has the true margin {best_k:.6g}: when "
                    "max_iter stops the loop, return the theta with the largest true margin found"
                )
            own = (
                f"theta number {yours[0] + 1} of them (true margin {distinct[yours[0]][1]:.6g})"
                if yours else "a theta none of them equals"
            )
            raise grading.GradingFailure(
                f"of the {n} thetas whose rewards your loop handed to value_iteration, number "
                f"{k_best + 1} has the largest true margin theta @ (mu_E - mu(pi_theta)), "
                f"{best_k:.6g}; you return margin {margin:.6g} with {own}"
            )
report.score()
### END HIDDEN TESTS

# %% [markdown] soft_value_iteration__intro
# ## Exercise 7 — soft value iteration: `soft_value_iteration` ★★ (about 30 min, 11 points)
#
# The backward pass of MaxEnt IRL replaces the `max` of value iteration by a
# soft maximum with temperature `tau` (M1-4.3), and acts with the Boltzmann policy (M1-4.4):
#
# * `Q = R + gamma P V`,
# * `V(s) = tau log sum_a exp(Q(s, a) / tau)`,
# * `pi(a | s) = exp((Q(s, a) - V(s)) / tau)`.
#
# Two modes:
#
# * `horizon=None` (discounted, `gamma < 1`): iterate from `V = 0` until the
#   largest change is at most `1e-8 * (1 - gamma) / gamma` (as in exercise 2);
#   return `V` `(S,)`, `Q` `(S, A)`, `pi` `(S, A)`.
# * `horizon=T` (finite, `gamma` may be 1): `V[T] = 0`, then for `t = T-1, ..., 0`:
#   `Q[t] = R + gamma P V[t+1]`, `V[t] = tau logsumexp(Q[t] / tau)`,
#   `pi[t] = exp((Q[t] - V[t]) / tau)`;
#   return `V` `(T+1, S)` (its last row is zero), `Q` `(T, S, A)`, `pi` `(T, S, A)`.
#
# With `gamma = 0` one backup is exact (as in exercise 2; the hidden tests use it).
# As `tau -> 0` you should recover value iteration.
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[stable-lse]` Use a **numerically stable** log-sum-exp (`scipy.special.logsumexp`, or
#   subtract the maximum before `np.exp`): at low temperature or with large rewards `Q / tau`
#   is large and `exp` overflows to `inf`, then `inf - inf = nan`.
# * `[temperature]` Divide by `tau` inside the exponential *and* multiply the log by `tau`.
# * `[pi-rows]` `pi = exp((Q - V) / tau)` with the soft `V`; every row sums to one. Subtracting
#   `max_a Q` instead leaves it unnormalised.
#
# </details>
#
# *Allowed:* numpy, `scipy.special.logsumexp`, `mdp.bellman_backup`.
# Everything else in course_lib is switched off while graded.


# %% soft_value_iteration__solution allow=[mdp.bellman_backup]
def soft_value_iteration(P, R, gamma, temperature=1.0, horizon=None):
    """Soft value iteration (M1-4.3) and the Boltzmann policy (M1-4.4); returns ``(V, Q, pi)``."""
    ### BEGIN SOLUTION
    S, A, _ = P.shape
    tau = temperature
    if horizon is None:
        if gamma >= 1:
            raise ValueError("the discounted fixed point needs gamma < 1; pass a horizon")
        threshold = 1e-8 * (1 - gamma) / gamma if gamma > 0 else np.inf
        V = np.zeros(S)
        for _ in range(100_000):  # a safety cap: convergence takes far fewer sweeps
            V_new = tau * logsumexp((R + gamma * P @ V) / tau, axis=1)  # (S,)
            delta = np.abs(V_new - V).max()
            V = V_new
            if delta <= threshold:
                break
        Q = R + gamma * P @ V  # (S, A)
        V = tau * logsumexp(Q / tau, axis=1)
        return V, Q, np.exp((Q - V[:, None]) / tau)
    T = horizon
    V, Q, pi = np.zeros((T + 1, S)), np.zeros((T, S, A)), np.zeros((T, S, A))
    for t in reversed(range(T)):
        Q[t] = R + gamma * P @ V[t + 1]  # (S, A)
        V[t] = tau * logsumexp(Q[t] / tau, axis=1)  # (S,)
        pi[t] = np.exp((Q[t] - V[t][:, None]) / tau)  # (S, A)
    return V, Q, pi
    ### END SOLUTION


# %% soft_value_iteration__visible points=2
# Visible tests: a one-state MDP with a closed form, and finite-horizon shapes with V[T] = 0.
report = grading.Report("soft_value_iteration", points=2)


def _one_state_message(R, gamma, tau, V, Q, pi):
    """What a one-state answer's own V, Q and pi satisfy instead of (M1-4.3)-(M1-4.4), or None."""
    V, Q, pi = (np.asarray(x, dtype=float) for x in (V, Q, pi))
    if Q.shape != R.shape or not np.all(np.isfinite(Q)):
        return None
    soft = tau * logsumexp(Q / tau, axis=1)  # (1,): the soft maximum of your Q
    hard = Q.max(axis=1)
    if np.allclose(Q, R + gamma * hard[:, None], atol=1e-6) and not np.allclose(
        Q, R + gamma * V[:, None], atol=1e-6
    ):
        return (
            f"your Q = {np.round(Q[0], 5).tolist()} solves the hard Bellman equation "
            f"Q = R + gamma max_a Q (value iteration's fixed point, max_a Q = {hard[0]:.6g}), not "
            f"Q = R + gamma V with your soft V = {V[0]:.6g}: the backup inside the loop must be "
            "V = tau log sum_a exp(Q / tau) (M1-4.3)"
        )
    if np.allclose(V, hard, atol=1e-6) and not np.allclose(V, soft, atol=1e-6):
        return (
            f"your V = {V[0]:.6g} is max_a Q, the hard maximum of your Q; the soft maximum "
            f"tau log sum_a exp(Q / tau) is {soft[0]:.6g} (M1-4.3)"
        )
    no_tau = tau * logsumexp(Q, axis=1)  # the / tau inside the log-sum-exp left out
    if tau != 1 and np.allclose(V, no_tau, rtol=1e-9, atol=0) and not np.allclose(V, soft):
        return (
            f"your V = {V[0]:.6g} is tau log sum_a exp(Q) of your Q, without the / tau inside; "
            f"the soft maximum tau log sum_a exp(Q / tau) is {soft[0]:.6g} (M1-4.3)"
        )
    no_factor = logsumexp(Q / tau, axis=1)  # the factor tau in front left out
    if tau != 1 and np.allclose(V, no_factor, rtol=1e-9, atol=0) and not np.allclose(V, soft):
        return (
            f"your V = {V[0]:.6g} is log sum_a exp(Q / tau) of your Q, without the factor tau "
            f"in front; the soft maximum tau log sum_a exp(Q / tau) is {soft[0]:.6g} (M1-4.3)"
        )
    unnormalised = not np.allclose(pi.sum(axis=1), 1, atol=1e-6)
    informative = np.abs(pi).max() > 1e-6  # entries that underflowed to 0 match any formula
    if tau != 1 and unnormalised and informative and np.allclose(
        pi, np.exp(Q - V[:, None]), rtol=1e-6, atol=1e-12
    ):
        return (
            f"your pi = {np.round(pi[0], 5).tolist()} is exp(Q - V) without the / tau; at "
            f"temperature {tau:g} its entries sum to {pi.sum():.4g}, not 1: "
            "pi = exp((Q - V) / tau) (M1-4.4)"
        )
    return None


with report.case("[pi-rows] one state, rewards (0, log 3), gamma = 0.5: V = 2 log 4, pi = (1/4, 3/4)"):
    out = report.call(soft_value_iteration, np.ones((1, 2, 1)), np.array([[0.0, np.log(3)]]), 0.5)
    V, Q, pi = grading.unpack(out, "soft_value_iteration", ("V", "Q", "pi"))
    report.require(grading.array_message(V, "V", (1,)) or grading.array_message(pi, "pi", (1, 2)))
    report.require(_one_state_message(np.array([[0.0, np.log(3)]]), 0.5, 1.0, V, Q, pi))
    report.require(grading.compare(V, [2 * np.log(4)], "V", hint="V = log(1 + 3) / (1 - 0.5)"))
    report.require(grading.compare(pi, [[0.25, 0.75]], "pi"))
with report.case("[temperature] one state, rewards (0, 2 log 3), temperature 2, gamma = 0.5"):
    out = report.call(soft_value_iteration, np.ones((1, 2, 1)), np.array([[0.0, 2 * np.log(3)]]),
                      0.5, temperature=2.0)
    V, Q, pi = grading.unpack(out, "soft_value_iteration", ("V", "Q", "pi"))
    report.require(grading.array_message(V, "V", (1,)) or grading.array_message(pi, "pi", (1, 2)))
    report.require(_one_state_message(np.array([[0.0, 2 * np.log(3)]]), 0.5, 2.0, V, Q, pi))
    hint = "V = tau log sum_a exp(Q / tau): here 2 log 4 / (1 - 0.5), pi = (1/4, 3/4)"
    report.require(grading.compare(V, [4 * np.log(4)], "V", hint=hint))
    report.require(grading.compare(pi, [[0.25, 0.75]], "pi"))
with report.case("[stable-lse] one state, rewards (0, 800), horizon = 1: V[0] = 800, pi = (0, 1)"):
    out = report.call(soft_value_iteration, np.ones((1, 2, 1)), np.array([[0.0, 800.0]]), 1.0,
                      horizon=1)
    V, Q, pi = grading.unpack(out, "soft_value_iteration", ("V", "Q", "pi"))
    report.require(grading.array_message(V, "V", (2, 1)) or grading.array_message(pi, "pi", (1, 1, 2)))
    report.require(grading.compare(V, [[800.0], [0.0]], "V",
                                   hint="use a stable log-sum-exp: subtract the maximum before exp"))
M = grading.random_mdp(4, n_states=5, n_actions=3)
with report.case(f"{M.name}, horizon = 4, gamma = 1: shapes, V[4] = 0, pi rows sum to one"):
    out = report.call(soft_value_iteration, M.P, M.R, 1.0, horizon=4)
    V, Q, pi = grading.unpack(out, "soft_value_iteration", ("V", "Q", "pi"))
    report.require(grading.array_message(V, "V", (5, 5)))
    report.require(grading.array_message(Q, "Q", (4, 5, 3)))
    report.require(grading.array_message(pi, "pi", (4, 5, 3)))
    if np.any(V[4] != 0):
        raise grading.GradingFailure("V[T] (the last row of V) must be zero")
    report.require(grading.distribution_message(pi, "pi[t, s, :]"))
report.score()

# %% soft_value_iteration__hidden points=9
# Hidden tests: soft fixed points, temperatures, the low-temperature limit, large rewards, horizons.
grading.require_attempted(soft_value_iteration)  # fails until soft_value_iteration is written
### BEGIN HIDDEN TESTS
report = grading.Report("soft_value_iteration", points=9)
S, A = 7, 3


def _soft(*args, shapes, **kwargs):
    """Your (V, Q, pi), after checking the shapes and that pi holds distributions."""
    out = report.call(soft_value_iteration, *args, **kwargs)
    V, Q, pi = grading.unpack(out, "soft_value_iteration", ("V", "Q", "pi"))
    for value, name, shape in zip((V, Q, pi), ("V", "Q", "pi"), shapes, strict=True):
        report.require(grading.array_message(value, name, shape))
    report.require(grading.distribution_message(pi, "pi(. | s)"))
    return V, Q, pi


discounted = [(s, g, 1.0) for s, g in grading.cases("soft_value_iteration", per_gamma=1)]
discounted += [
    (s, 0.9, tau) for s, tau in zip(grading.seeds("soft_tau", 2), (0.3, 3.0), strict=True)
]
for i, (seed, gamma, tau) in enumerate(discounted):
    M = grading.random_mdp(seed, n_states=S, n_actions=A, gamma=gamma, n_terminal=i % 2)
    V_ref, Q_ref, pi_ref = maxent.soft_value_iteration(M.P, M.R, gamma, temperature=tau, tol=1e-10)
    with report.case(f"{M.name}, gamma={gamma}, temperature={tau}, discounted"):
        V, Q, pi = _soft(M.P, M.R, gamma, temperature=tau, shapes=[(S,), (S, A), (S, A)])
        residual = np.abs(V - tau * logsumexp(Q / tau, axis=1))
        if residual.max() > 1e-6:
            no_factor = tau != 1 and np.allclose(V, logsumexp(Q / tau, axis=1), rtol=1e-9, atol=0)
            raise grading.GradingFailure(
                f"V is not the soft maximum of Q (M1-4.3): |V - tau logsumexp(Q / tau)| = "
                f"{residual.max():.3g} at state {int(residual.argmax())}"
                + ("; your V is log sum_a exp(Q / tau), without the factor tau in front"
                   if no_factor else "")
            )
        backup = np.abs(Q - mdp.bellman_backup(M.P, M.R, gamma, V))
        if backup.max() > 1e-6:
            hard = np.abs(Q - mdp.bellman_backup(M.P, M.R, gamma, Q.max(axis=1))).max()
            also = (
                f"; it solves the hard Bellman equation Q = R + gamma P max_a Q to {hard:.2g} "
                "(value iteration's fixed point): the backup inside the loop must be the soft "
                "maximum"
            ) if hard <= 1e-6 else ""
            raise grading.GradingFailure(
                f"Q is not R + gamma P V (M1-4.3): residual {backup.max():.3g}{also}"
            )
        report.require(grading.compare(V, V_ref, "V", atol=1e-6, rtol=0))
        report.require(grading.compare(pi, pi_ref, "pi", hint="pi = exp((Q - V) / tau) (M1-4.4)"))
seed = grading.seeds("soft_value_iteration_cold", 1)[0]
M = grading.random_mdp(seed, n_states=S, n_actions=A, gamma=0.9)
V_star, pi_star = mdp.value_iteration(M.P, M.R, 0.9, tol=1e-10)
tau, bound = 0.01, 0.01 * np.log(A) / (1 - 0.9)
with report.case(f"{M.name}, gamma=0.9, temperature={tau}: the low-temperature limit"):
    V, Q, pi = _soft(M.P, M.R, 0.9, temperature=tau, shapes=[(S,), (S, A), (S, A)])
    excess = np.maximum(V_star - V, V - V_star - bound)  # > 0 outside [V*, V* + bound]
    if excess.max() > 1e-6:
        raise grading.GradingFailure(
            f"at temperature {tau} the soft values must satisfy V* <= V <= V* + tau log(A) / "
            f"(1 - gamma) = V* + {bound:.3g}; violated at state {int(excess.argmax())}"
        )
    if np.abs(pi - pi_star).max() > 0.05:
        raise grading.GradingFailure("at low temperature pi should be (almost) greedy")
R_big = 800 * M.R  # exp(Q / tau) overflows here unless the log-sum-exp is stable
V_ref, Q_ref, pi_ref = maxent.soft_value_iteration(M.P, R_big, 0.5)
with report.case(f"{M.name}, gamma=0.5, rewards scaled by 800 (numerical stability)"):
    V, Q, pi = _soft(M.P, R_big, 0.5, shapes=[(S,), (S, A), (S, A)])
    hint = "use a stable log-sum-exp: subtract the maximum before exp"
    report.require(grading.compare(V, V_ref, "V", hint=hint))
    report.require(grading.compare(pi, pi_ref, "pi"))
finite = [(1, 1.0, 1.0), (6, 1.0, 0.5), (8, 0.9, 2.0)]
for seed, (T, gamma, tau) in zip(grading.seeds("soft_horizon", 3), finite, strict=True):
    M = grading.random_mdp(seed, n_states=S, n_actions=A, n_terminal=1)
    V_ref, _, pi_ref = maxent.soft_value_iteration(M.P, M.R, gamma, temperature=tau, horizon=T)
    with report.case(f"{M.name}, horizon={T}, gamma={gamma}, temperature={tau}"):
        shapes = [(T + 1, S), (T, S, A), (T, S, A)]
        V, Q, pi = _soft(M.P, M.R, gamma, temperature=tau, horizon=T, shapes=shapes)
        if np.any(V[T] != 0):
            raise grading.GradingFailure("V[T] (the last row of V) must be zero")
        for t in range(T):
            backup = np.abs(Q[t] - mdp.bellman_backup(M.P, M.R, gamma, V[t + 1]))
            if backup.max() > 1e-8:
                raise grading.GradingFailure(
                    f"Q[{t}] is not R + gamma P V[{t + 1}]: largest residual {backup.max():.3g}"
                )
        report.require(grading.compare(V, V_ref, "V", hint="V[t] = tau logsumexp(Q[t] / tau)"))
        report.require(grading.compare(pi, pi_ref, "pi", hint="pi[t] = exp((Q[t] - V[t]) / tau)"))
report.score()
### END HIDDEN TESTS

# %% [markdown] state_action_visitation__intro
# ## Exercise 8 — forward pass: `state_action_visitation` ★★ (about 25 min, 11 points)
#
# The forward pass of MaxEnt IRL computes how often the soft-optimal policy
# visits each state-action pair (M1-4.5):
#
# * `d_0 = rho0`,
# * `x_t[s, a] = d_t[s] pi_t[s, a]`,
# * `d_{t+1}[s'] = gamma sum_{s,a} x_t[s, a] P[s, a, s']`,
# * `D = sum_t x_t`.
#
# So `D[s, a] = sum_t gamma^t Pr(s_t = s, a_t = a)` (M1-1.6), shape `(S, A)`:
#
# * `horizon=T`: sum over `t = 0, ..., T-1` (exactly `T` terms); `pi` is either
#   stationary `(S, A)` or time-varying `(T, S, A)` (use `pi[t]` at step `t`);
#   `gamma` may be 1. The total mass is `sum_{t<T} gamma^t`.
# * `horizon=None`: the infinite discounted sum (`gamma < 1`, stationary `pi`);
#   keep adding terms until the mass left, `gamma^t / (1 - gamma)`, is below
#   `1e-10` (for `gamma = 0` one term is exact). The result equals the occupancy
#   measure of exercise 4.
#
# `gamma` has no default: pass it explicitly (`gamma=1.0` for the undiscounted sum).
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[discount-d]` The discount goes into the propagation, `d_{t+1} = gamma * ...`; without
#   it the finite-horizon sum is undiscounted.
# * `[exactly-T]` A horizon `T` has exactly `T` terms, `t = 0, ..., T-1`.
# * `[pi-t]` A time-varying `pi` `(T, S, A)` is used as `pi[t]` at step `t`.
#
# </details>
#
# *Allowed:* numpy, `mdp.push_forward`. Everything else in course_lib is switched off while graded.


# %% state_action_visitation__solution allow=[mdp.push_forward]
def state_action_visitation(P, pi, rho0, gamma, horizon=None):
    """Forward pass (M1-4.5): ``D[s, a] = sum_t gamma^t Pr(s_t=s, a_t=a)``, shape ``(S, A)``."""
    ### BEGIN SOLUTION
    S, A, _ = P.shape
    if horizon is not None:
        n_steps = horizon
    elif gamma >= 1:
        raise ValueError("the infinite discounted sum needs gamma < 1; pass a horizon")
    elif gamma == 0:
        n_steps = 1
    else:  # smallest n with gamma^n / (1 - gamma) <= 1e-10
        n_steps = max(1, int(np.ceil(np.log(1e-10 * (1 - gamma)) / np.log(gamma))))
    D = np.zeros((S, A))
    d = np.asarray(rho0, dtype=np.float64)  # (S,) discounted state mass at time t
    for t in range(n_steps):
        x_t = d[:, None] * (pi[t] if pi.ndim == 3 else pi)  # (S, A)
        D += x_t
        d = gamma * np.einsum("sa,sat->t", x_t, P)  # (S,)
    return D
    ### END SOLUTION


# %% state_action_visitation__visible points=2
# Visible tests: a deterministic chain with a known answer; total mass, finite and infinite horizon.
report = grading.Report("state_action_visitation", points=2)
P3 = np.array([[[0.0, 1.0, 0.0]], [[0.0, 0.0, 1.0]], [[0.0, 0.0, 1.0]]])  # 0 -> 1 -> 2 -> 2


def _mass_stays_message(D, D_ref, rho0, mass):
    """A message if every state keeps exactly its initial mass (D.sum(1) = rho0 * mass), else None."""
    stays = np.asarray(rho0, dtype=float) * mass
    D = np.asarray(D, dtype=float)
    if np.allclose(D.sum(axis=1), stays, atol=1e-8) and not np.allclose(
        np.asarray(D_ref).sum(axis=1), stays, atol=1e-8
    ):
        shown = ", ".join(f"{m:.4g}" for m in D.sum(axis=1)[:5])
        return (
            f"the mass of your D never leaves the start states: D.sum(axis=1) = ({shown}"
            f"{', ...' if len(D) > 5 else ''}) = rho0 * {mass:.4g} (the total mass): the propagation "
            "d_{t+1}[s'] = gamma sum_(s,a) x_t[s, a] P[s, a, s'] sums over s and a and keeps "
            "the next state s' (M1-4.5)"
        )
    return None


with report.case("[discount-d] chain 0 -> 1 -> 2 -> 2, horizon = 4, gamma = 0.5: D = (1, 0.5, 0.25 + 0.125)"):
    D = report.call(state_action_visitation, P3, np.ones((3, 1)), np.eye(3)[0], 0.5, 4)
    report.require(grading.array_message(D, "D", (3, 1)))
    report.require(_mass_stays_message(D, [[1.0], [0.5], [0.375]], np.eye(3)[0], 1.875))
    if np.allclose(D, [[1.0], [1.0], [2.0]]):
        raise grading.GradingFailure("D = (1, 1, 2) is the undiscounted count: multiply the "
                                     "propagated mass by gamma, d_{t+1} = gamma sum x_t P (M1-4.5)")
    for n_terms in (3, 5):  # one step too few or too many: the total mass says which
        if np.isclose(np.sum(D), sum(0.5**t for t in range(n_terms)), rtol=1e-9, atol=0):
            raise grading.GradingFailure(
                f"D sums to {np.sum(D):.6g} = sum of gamma^t over {n_terms} steps t = 0, ..., "
                f"{n_terms - 1}; a horizon of T = 4 has exactly 4 steps, t = 0, ..., 3 "
                "(total 1.875)")
    report.require(grading.compare(D, [[1.0], [0.5], [0.375]], "D"))
M = grading.random_mdp(5, n_states=5, n_actions=3)
pi = grading.random_policy(5, 5, 3)
with report.case(f"[exactly-T] {M.name}, random pi, horizon = 6, gamma = 1: total mass 6"):
    D = report.call(state_action_visitation, M.P, pi, M.rho0, gamma=1.0, horizon=6)
    report.require(grading.array_message(D, "D", (5, 3)))
    if abs(D.sum() - 6) > 1e-8:
        raise grading.GradingFailure(f"D sums to {D.sum():.6g}; with T = 6, gamma = 1 it sums to 6 "
                                     "(exactly T terms, t = 0, ..., T-1)")
pi_t = np.random.default_rng(5).dirichlet(np.ones(3), size=(3, 5))  # (T, S, A)
with report.case(f"[pi-t] {M.name}, time-varying pi (T = 3), gamma = 1: pi[t] at step t"):
    D = report.call(state_action_visitation, M.P, pi_t, M.rho0, gamma=1.0, horizon=3)
    report.require(grading.array_message(D, "D", (5, 3)))
    D_ref = maxent.state_action_visitation(M.P, pi_t, M.rho0, gamma=1.0, horizon=3)
    report.require(_mass_stays_message(D, D_ref, M.rho0, 3.0))
    report.require(grading.compare(D, D_ref, "D", hint="use pi[t] at time t, x_t = d_t pi[t]"))
with report.case(f"{M.name}, random pi, horizon = None, gamma = 0.8: total mass 1 / (1 - 0.8) = 5"):
    D = report.call(state_action_visitation, M.P, pi, M.rho0, gamma=0.8)
    report.require(grading.array_message(D, "D", (5, 3)))
    if abs(D.sum() - 5) > 1e-8:
        raise grading.GradingFailure(f"D sums to {D.sum():.6g}; with horizon=None it sums to 5")
report.score()

# %% state_action_visitation__hidden points=9
# Hidden tests: finite horizons (stationary and time-varying pi) and the discounted sum.
grading.require_attempted(state_action_visitation)  # fails until state_action_visitation is written
### BEGIN HIDDEN TESTS
report = grading.Report("state_action_visitation", points=9)
S, A = 7, 3
finite = [
    (1, 1.0, False),
    (7, 1.0, False),
    (7, 0.9, False),
    (5, 1.0, True),
    (6, 0.8, True),
    (1, 0.9, True),
]  # (horizon, gamma, time-varying pi)
hint = "use pi[t] at time t; mass flows from s to s' as sum_(s,a) x_t[s, a] P[s, a, s']"
for seed, (T, gamma, timed) in zip(
    grading.seeds("state_action_visitation", 6), finite, strict=True
):
    M = grading.random_mdp(seed, n_states=S, n_actions=A, n_terminal=1)
    rng = np.random.default_rng(seed)
    pi = rng.dirichlet(np.ones(A), size=(T, S)) if timed else grading.random_policy(seed, S, A)
    D_ref = maxent.state_action_visitation(M.P, pi, M.rho0, gamma=gamma, horizon=T)
    mass = sum(gamma**t for t in range(T))
    kind = "time-varying pi (T, S, A)" if timed else "stationary pi (S, A)"
    with report.case(f"{M.name}, horizon={T}, gamma={gamma}, {kind}"):
        D = report.call(state_action_visitation, M.P, pi, M.rho0, gamma=gamma, horizon=T)
        report.require(grading.array_message(D, "D", (S, A)))
        if abs(D.sum() - mass) > 1e-8:
            raise grading.GradingFailure(
                f"D sums to {D.sum():.6g}; with horizon {T} and gamma {gamma} the mass is "
                f"sum_(t<T) gamma^t = {mass:.6g} (exactly T terms, each discounted)"
            )
        report.require(_mass_stays_message(D, D_ref, M.rho0, mass))
        report.require(grading.compare(D, D_ref, "D", atol=1e-8, hint=hint))
for i, (seed, gamma) in enumerate(grading.cases("visitation_discounted", per_gamma=1)):
    M = grading.random_mdp(seed, n_states=S, n_actions=A, n_terminal=i % 2)
    pi = grading.random_policy(seed, S, A)
    x_ref = mdp.occupancy_measure(M.P, pi, M.rho0, gamma)
    mass = 1 / (1 - gamma)
    with report.case(f"{M.name}, horizon=None, gamma={gamma}: mass, flow conservation"):
        D = report.call(state_action_visitation, M.P, pi, M.rho0, gamma=gamma)
        report.require(grading.array_message(D, "D", (S, A)))
        if abs(D.sum() - mass) > 1e-8 * (1 + mass):
            raise grading.GradingFailure(
                f"D sums to {D.sum():.6g}; with horizon=None it sums to 1 / (1 - gamma) = "
                f"{mass:.6g}"
            )
        report.require(_mass_stays_message(D, x_ref, M.rho0, mass))
        report.require(grading.flow_conservation_message(M.P, D, M.rho0, gamma, atol=1e-8))
        report.require(grading.compare(D, x_ref, "D", atol=1e-8))
report.score()
### END HIDDEN TESTS

# %% [markdown] maxent_irl__intro
# ## Exercise 9 — Maximum-Entropy IRL: `maxent_irl` ★★★ (about 35 min, 14 points)
#
# MaxEnt IRL fits `theta` of a linear reward `R = phi @ theta` by maximising the
# likelihood of the demonstrations under the Boltzmann trajectory model (M1-4.1).
# Its gradient is the feature-matching gap (M1-4.2): `grad = mu_E - mu(pi_theta)`,
# where `pi_theta` is the soft-optimal policy of `R` (temperature 1) and
# `mu(pi_theta) = sum_{s,a} D[s, a] phi[s, a, :]` uses its visitation `D`.
#
# Starting from `theta = 0`, make **exactly `n_iter` gradient-ascent steps** of size `lr`
# on this log-likelihood and **return** the final `theta` `(K,)`. Every step needs the
# gradient at the current `theta`, so it needs the soft-optimal policy of the current
# reward (the backward pass of MaxEnt IRL, M1-4.3 and M1-4.4) and that policy's
# visitation `D` (the forward pass, M1-4.5, with the same `gamma` and `horizon` as
# `mu_E`): your exercises 7 and 8 compute exactly these.
#
# <details><summary>Hint: one gradient step in code</summary>
#
# 1. `R = phi @ theta` `(S, A)`;
# 2. `pi = soft_value_iteration(P, R, gamma, horizon=horizon)[2]` (your exercise 7);
# 3. `D = state_action_visitation(P, pi, rho0, gamma=gamma, horizon=horizon)` (your exercise 8);
# 4. `theta = theta + lr * (mu_E - sum_{s,a} D[s, a] phi[s, a, :])`.
#
# </details>
#
# <details open><summary><b>Watch out</b>: the mistakes the visible tests name</summary>
#
# * `[pass-gamma]` Pass `gamma` and `horizon` on to **both** stages: `mu_E` was computed
#   with the same convention (exercise 5 with this `gamma`, demonstrations of
#   `T = horizon` steps). `gamma` has no default, in this function and in exercise 8.
# * `[ascent]` The log-likelihood is *maximised*: `theta + lr * (mu_E - mu)`, not minus.
# * `[recompute-R]` Recompute `R = phi @ theta` (and the policy) in every iteration.
#
# </details>
#
# The hidden tests run your function on FrozenLake with demonstrations sampled
# from a soft-optimal expert of a known reward, finite-horizon and discounted.
# They require that the soft-optimal policy of your learned reward has an
# **expected value difference** (M1-5.1) `EVD = J(pi_E) - J(pi_theta)`, measured with
# the true reward, of at most 10% of `J(pi_E) - J(uniform policy)`; that the
# feature-matching gap `||mu_E - mu(pi_theta)||` shrinks to at most a quarter of
# its value at `theta = 0`; and that your first iterates match the reference.
# While graded, your `soft_value_iteration` and `state_action_visitation` are
# replaced by the reference versions; if your own versions change the result,
# you get a note naming the first stage that differs (it costs nothing here).
#
# *Allowed:* numpy, your functions from exercises 5, 7 and 8 (and the helpers those
# allow, `mdp.bellman_backup` and `mdp.push_forward`).
# Everything else in course_lib is switched off while graded.


# %% maxent_irl__solution allow=[mdp.bellman_backup, mdp.push_forward]
def maxent_irl(P, phi, rho0, mu_E, gamma, horizon=None, lr=0.1, n_iter=200):
    """MaxEnt IRL (M1-4.2): ``n_iter`` steps ``theta += lr * (mu_E - mu(pi_theta))``; returns theta."""
    ### BEGIN SOLUTION
    theta = np.zeros(phi.shape[2])
    for _ in range(n_iter):
        R = phi @ theta  # (S, A)
        _, _, pi = soft_value_iteration(P, R, gamma, horizon=horizon)  # backward pass
        D = state_action_visitation(P, pi, rho0, gamma=gamma, horizon=horizon)  # forward pass
        mu = np.einsum("sa,sak->k", D, phi)  # (K,)
        theta = theta + lr * (mu_E - mu)
    return theta
    ### END SOLUTION


# %% maxent_irl__visible points=2
# Visible tests: a small random MDP, horizon 5: one step from theta = 0, and the gap shrinks.
report = grading.Report("maxent_irl", points=2)
_NO_GAMMA = object()


def _soft_stage(P, R, gamma=_NO_GAMMA, temperature=1.0, horizon=None):
    """The reference soft value iteration, standing in for your exercise 7."""
    if gamma is _NO_GAMMA:
        raise grading.GradingFailure("maxent_irl calls soft_value_iteration without gamma: "
                                     "pass gamma on to both stages")
    out = maxent.soft_value_iteration(P, R, gamma, temperature=temperature, horizon=horizon)
    _passed["soft"] = (np.array(R, dtype=float), np.array(out[2], dtype=float))
    return out


_passed = {}  # the last R and pi of the backward pass; the last pi handed to the forward pass


def _visitation_stage(P, pi, rho0, gamma=_NO_GAMMA, horizon=None):
    """The reference forward pass, standing in for your exercise 8."""
    _passed["pi"] = np.array(pi, dtype=float)
    _passed["pi_soft"] = _passed.get("soft")  # the backward pass's (R, pi) before this one
    if gamma is _NO_GAMMA:
        raise grading.GradingFailure(
            "maxent_irl calls state_action_visitation without gamma: pass gamma on to both "
            "stages (mu_E was computed with this gamma, so mu(pi_theta) must be too)")
    return maxent.state_action_visitation(P, pi, rho0, gamma=gamma, horizon=horizon)


_stages = {  # while graded, your stages are replaced by these reference versions
    "soft_value_iteration": _soft_stage,
    "state_action_visitation": _visitation_stage,
}
M = grading.random_mdp(6, n_states=5, n_actions=2)
phi = np.random.default_rng(6).normal(size=(5, 2, 3))
x_E = mdp.finite_horizon_occupancy(M.P, grading.random_policy(6, 5, 2), M.rho0, 5)
mu_E = feature_matching.policy_feature_expectations(x_E, phi)


def _mu(theta):
    """mu(pi_theta) with the reference stages (horizon 5, gamma 1)."""
    pi = maxent.soft_value_iteration(M.P, phi @ theta, 1.0, horizon=5)[2]
    x = maxent.state_action_visitation(M.P, pi, M.rho0, gamma=1.0, horizon=5)
    return feature_matching.policy_feature_expectations(x, phi)


with report.case(f"[ascent] {M.name}, horizon=5, gamma=1, n_iter=1: one step from theta = 0"):
    _passed.clear()
    theta = report.call(
        maxent_irl,
        M.P,
        phi,
        M.rho0,
        mu_E,
        gamma=1.0,
        horizon=5,
        lr=0.05,
        n_iter=1,
        substitute=_stages,
    )
    report.require(grading.array_message(theta, "theta", (3,)))
    hint = "at theta = 0 the soft-optimal policy is uniform: theta = lr * (mu_E - mu(uniform))"
    differs = grading.compare(theta, 0.05 * (mu_E - _mu(np.zeros(3))), "theta", hint=hint)
    seen, (R_soft, pi_soft) = _passed.get("pi"), _passed.get("pi_soft") or (None, None)
    if (differs and seen is not None and seen.shape == (5, 5, 2) and not np.allclose(seen, 0.5)
            and R_soft is not None and not np.any(R_soft) and seen.shape == pi_soft.shape
            and not np.allclose(seen, pi_soft)):  # R = 0 went in, another pi came out
        one_hot = int(np.isclose(seen.max(axis=-1), 1.0).sum())
        raise grading.GradingFailure(
            "at theta = 0 the soft-optimal policy (the third output of soft_value_iteration) is "
            "uniform, 0.5 for both actions at every step; the pi your maxent_irl passed to "
            f"state_action_visitation is not (largest entry {seen.max():.3g}; one action with "
            f"probability 1 in {one_hot} of the 25 (t, s) rows): pass that soft policy on "
            "unchanged (M1-4.4)", hint=hint
        )
    report.require(differs)
with report.case(f"{M.name}, horizon=5, gamma=1, lr=0.05, n_iter=100: the gap shrinks"):
    theta = report.call(
        maxent_irl,
        M.P,
        phi,
        M.rho0,
        mu_E,
        gamma=1.0,
        horizon=5,
        lr=0.05,
        n_iter=100,
        substitute=_stages,
    )
    report.require(grading.array_message(theta, "theta", (3,)))
    gap, gap0 = np.linalg.norm(mu_E - _mu(theta)), np.linalg.norm(mu_E - _mu(np.zeros(3)))
    if gap > 0.5 * gap0:
        raise grading.GradingFailure(
            f"||mu_E - mu(pi_theta)|| = {gap:.4g} after 100 steps, but {gap0:.4g} at theta = 0: "
            "the gradient steps should reduce the feature-matching gap"
        )
with report.case(f"[recompute-R] {M.name}, horizon=5, gamma=1, n_iter=2: two steps"):
    theta = report.call(maxent_irl, M.P, phi, M.rho0, mu_E, gamma=1.0, horizon=5, lr=0.05,
                        n_iter=2, substitute=_stages)
    report.require(grading.array_message(theta, "theta", (3,)))
    theta_1 = 0.05 * (mu_E - _mu(np.zeros(3)))
    hint = "the second step uses the policy of R = phi @ theta_1: recompute R in every iteration"
    report.require(grading.compare(theta, theta_1 + 0.05 * (mu_E - _mu(theta_1)), "theta",
                                   hint=hint))


def _mu_discounted(theta, gamma):
    """mu(pi_theta) with the reference stages (horizon 5, discount gamma)."""
    pi = maxent.soft_value_iteration(M.P, phi @ theta, gamma, horizon=5)[2]
    x = maxent.state_action_visitation(M.P, pi, M.rho0, gamma=gamma, horizon=5)
    return feature_matching.policy_feature_expectations(x, phi)


x_E9 = mdp.finite_horizon_occupancy(M.P, grading.random_policy(6, 5, 2), M.rho0, 5, gamma=0.9)
mu_E9 = feature_matching.policy_feature_expectations(x_E9, phi)
with report.case(f"[pass-gamma] {M.name}, horizon=5, gamma=0.9, n_iter=1: one step"):
    theta = report.call(maxent_irl, M.P, phi, M.rho0, mu_E9, gamma=0.9, horizon=5, lr=0.05,
                        n_iter=1, substitute=_stages)
    report.require(grading.array_message(theta, "theta", (3,)))
    hint = "pass gamma=gamma to soft_value_iteration and to state_action_visitation"
    report.require(grading.compare(theta, 0.05 * (mu_E9 - _mu_discounted(np.zeros(3), 0.9)),
                                   "theta", hint=hint))
report.score()

# %% maxent_irl__hidden points=12
# Hidden tests: FrozenLake, sampled soft-optimal demonstrations: EVD, gap, iterates; stage blame.
grading.require_attempted(maxent_irl)  # fails until maxent_irl is written
### BEGIN HIDDEN TESTS
report = grading.Report("maxent_irl", points=12)
# _soft_stage and _visitation_stage: the reference stages of the visible test cell above
_stages = {  # the exercises this one builds on, as references
    "soft_value_iteration": _soft_stage,
    "state_action_visitation": _visitation_stage,
    "feature_expectations": lambda s, a, phi, gamma: feature_matching.feature_expectations(
        s, a, phi, gamma
    ),
    "value_iteration": lambda P, R, gamma, tol=1e-8: mdp.value_iteration(P, R, gamma, tol=tol),
    "occupancy_measure": lambda P, pi, rho0, gamma: mdp.occupancy_measure(P, pi, rho0, gamma),
}
lake = frozen_lake.frozen_lake("4x4", is_slippery=True)
P, rho0, phi = lake.mdp.P, lake.mdp.rho0, np.array(lake.phi)  # phi: one-hot state, K = 16
tiles = lake.desc.ravel()
theta_true = np.where(tiles == "G", 2.0, np.where(tiles == "H", -2.0, -0.1))  # goal, holes, steps


def _soft_policy(theta, gamma, T):
    return maxent.soft_value_iteration(P, phi @ theta, gamma, horizon=T)[2]


def _visits(pi, gamma, T):
    return maxent.state_action_visitation(P, pi, rho0, gamma=gamma, horizon=T)


def _return(pi, gamma, T):
    """J(pi) under the true reward, as sum x R (M1-1.5)."""
    return float((_visits(pi, gamma, T) * (phi @ theta_true)).sum())


def _gap(theta, mu_E, gamma, T):
    """The feature-matching gap ||mu_E - mu(pi_theta)||."""
    x = _visits(_soft_policy(theta, gamma, T), gamma, T)
    return float(np.linalg.norm(mu_E - feature_matching.policy_feature_expectations(x, phi)))


def _first_wrong_stage(theta, gamma, T):
    """Which of the student's own stages first disagrees with the reference at ``theta``."""
    V_ref, Q_ref, pi_ref = maxent.soft_value_iteration(P, phi @ theta, gamma, horizon=T)
    try:
        out = report.call(soft_value_iteration, P, phi @ theta, gamma, horizon=T)
        V, Q, pi = grading.unpack(out, "soft_value_iteration", ("V", "Q", "pi"))
        if grading.compare(V, V_ref, "V", atol=1e-5) or grading.compare(Q, Q_ref, "Q", atol=1e-5):
            return "the soft backup (V or Q of your soft_value_iteration)"
        if grading.compare(pi, pi_ref, "pi", atol=1e-5):
            return "the policy (pi of your soft_value_iteration)"
        D = report.call(state_action_visitation, P, pi_ref, rho0, gamma=gamma, horizon=T)
        if grading.compare(D, _visits(pi_ref, gamma, T), "D", atol=1e-5):
            return "the forward visitation (your state_action_visitation)"
    except grading.GradingFailure as failure:
        return f"a stage that raised an error ({str(failure)[:150]})"
    return None  # the stages agree: the difference is in maxent_irl itself


lr, n_iter, blame = 0.2, 100, None
settings = [(1.0, 15), (0.9, None), (0.95, 12)]  # (gamma, horizon): finite, discounted, both
for seed, (gamma, T) in zip(grading.seeds("maxent_irl", 3), settings, strict=True):
    pi_E = _soft_policy(theta_true, gamma, T)  # the expert: soft-optimal for theta_true
    demos = mdp.sample_trajectories(P, pi_E, rho0, 300, T or 120, np.random.default_rng(seed))
    mu_E = feature_matching.feature_expectations(*demos, phi, gamma)
    args, kwargs = (P, phi, rho0, mu_E), dict(gamma=gamma, horizon=T, lr=lr)
    theta_3 = maxent.maxent_irl(*args, **kwargs, n_iter=3, tol=0.0).theta  # after 3 steps
    J_E, J_U = _return(pi_E, gamma, T), _return(np.full((16, 4), 0.25), gamma, T)
    label = f"FrozenLake 4x4, {f'horizon {T}' if T else 'discounted'}, gamma={gamma}, 300 demos"
    theta_sub3 = None  # the student's loop on the reference stages: what their own stages change
    with report.case(f"{label} (seed={seed}): the first 3 iterates"):
        _passed.clear()
        theta = theta_sub3 = report.call(maxent_irl, *args, **kwargs, n_iter=3, substitute=_stages)
        report.require(grading.array_message(theta, "theta", (16,)))
        hint = (
            "start from theta = 0 and make exactly n_iter steps theta += lr * (mu_E - mu), "
            "passing gamma and horizon to both stages"
        )
        differs = grading.compare(theta, theta_3, "theta after 3 steps", atol=1e-5, hint=hint)
        seen, (_, pi_soft) = _passed.get("pi"), _passed.get("pi_soft") or (None, None)
        if (differs and seen is not None and seen.size and seen.shape[-1] == 4 and seen.min() == 0
                and pi_soft is not None and pi_soft.min() > 0):  # not the backward pass's pi
            rows = seen.reshape(-1, 4)
            one_hot = int(np.isclose(rows.max(axis=1), 1.0).sum())
            raise grading.GradingFailure(
                "the pi your maxent_irl passed to state_action_visitation has entries equal to 0 "
                f"(one action with probability 1 in {one_hot} of its {len(rows)} rows); the "
                "soft-optimal policy exp((Q - V) / tau) gives every action a positive "
                "probability: pass the third output of soft_value_iteration on unchanged",
                hint=hint,
            )
        report.require(differs)
    with report.case(f"{label} (seed={seed}): {n_iter} steps of size {lr}: EVD and feature gap"):
        theta = report.call(maxent_irl, *args, **kwargs, n_iter=n_iter, substitute=_stages)
        report.require(grading.array_message(theta, "theta", (16,)))
        evd = J_E - _return(_soft_policy(theta, gamma, T), gamma, T)
        if evd > 0.1 * (J_E - J_U):
            raise grading.GradingFailure(
                f"EVD = J(pi_E) - J(pi_theta) = {evd:.4g} under the true reward, more than 10% "
                f"of J(pi_E) - J(uniform) = {J_E - J_U:.4g}"
            )
        gap, gap0 = _gap(theta, mu_E, gamma, T), _gap(np.zeros(16), mu_E, gamma, T)
        if gap > 0.25 * gap0:
            raise grading.GradingFailure(
                f"the feature-matching gap ||mu_E - mu(pi_theta)|| is {gap:.4g}, but {gap0:.4g} "
                "at theta = 0: it should shrink to a quarter or less"
            )
    if blame is None:  # stage-wise blame: the same run with the student's own stages (free)
        delegated = report.delegated  # this run is a note only: it may not zero the exercise
        try:
            theta_own = report.call(maxent_irl, *args, **kwargs, n_iter=3)
            same = grading.compare(theta_own, theta_3 if theta_sub3 is None else theta_sub3,
                                   "theta", atol=1e-5) is None
        except grading.GradingFailure:
            same = False
        blame = (_first_wrong_stage(theta_3, gamma, T) or "none") if not same else None
        report.delegated = delegated
        if not same:
            if blame == "none":
                report.notes.append(
                    f"with your own soft_value_iteration and state_action_visitation ({label}) "
                    "the result changes, although both agree with the reference when called "
                    "with gamma and horizon: check how maxent_irl calls them with your own "
                    "functions (arguments, defaults). No points lost for this note."
                )
            else:
                report.notes.append(
                    f"with your own soft_value_iteration and state_action_visitation ({label}) "
                    f"the result changes; the first stage that differs from the reference is "
                    f"{blame}. That stage is graded in its own exercise: no points lost here."
                )
with report.case("the same inputs give the same theta (deterministic)"):
    first = report.call(maxent_irl, *args, **kwargs, n_iter=5, substitute=_stages)
    second = report.call(maxent_irl, *args, **kwargs, n_iter=5, substitute=_stages)
    report.require(grading.array_message(first, "theta", (16,)))
    if not np.array_equal(first, second):
        raise grading.GradingFailure("two calls with the same inputs returned different theta")
report.score()
### END HIDDEN TESTS

# %% [markdown] explain_identifiability__intro
# ## Written answer 1 — what IRL can and cannot recover ★★ (about 10 min, 8 points)
#
# Your `maxent_irl` (exercise 9) passes when the learned reward's soft-optimal policy has a
# small **expected value difference** (M1-5.1), not when `theta` is close to `theta_true`.
# In 4-6 sentences: why is "close to `theta_true`" the wrong test (name one transformation
# of the reward from the lecture that leaves the expert's behaviour unchanged), what does a
# small EVD guarantee, and what does it *not* guarantee when the learned reward is used
# somewhere else (other dynamics, other start states)? Relate your answer to aligning an AI
# system with what a person wants.
#
# *Graded by hand* (a TA reads it in the formgrader): a few sentences, in your own words.
# Write your answer in the next cell, replacing `YOUR ANSWER HERE`.

# %% [markdown] explain_identifiability__written points=8
# ### BEGIN SOLUTION
# *Model answer.* The reward is not identifiable from behaviour: potential-based shaping
# `R + gamma Phi(s') - Phi(s)` (M1-2.2), adding a constant, or (for MaxEnt, up to temperature)
# scaling, give the same optimal (soft-optimal) policy, so many `theta` explain the
# demonstrations equally well and a distance to `theta_true` measures an arbitrary choice.
# EVD measures what matters in *this* MDP: the true return lost by acting on the learned
# reward. It does not guarantee that the learned reward agrees with the true one elsewhere:
# with other dynamics or start states the shaping term no longer cancels and the two rewards
# can rank behaviours differently (the learned reward may even be exploited there). For
# alignment: a system that imitates well here has not necessarily learned *why* the person
# acts, so transfer needs checks (new environments, more diverse demonstrations, active queries).
#
# **Rubric** (8 points)
#
# * 2 points: non-identifiability named with a concrete transformation (shaping, constant, scale).
# * 2 points: EVD = return lost under the true reward in this MDP, from behaviour, not parameters.
# * 2 points: no guarantee under other dynamics/start states (shaping does not cancel; the reward
#   can be exploited or rank behaviours differently).
# * 2 points: a clear link to alignment (imitation vs understanding intent; a remedy such as
#   diverse demonstrations, transfer tests or queries). Deduct 1 for a factual error.
# ### END SOLUTION

# %% [markdown] q_shaping__intro
# ## Question 1 — potential-based shaping ★ (about 5 min, 2 points)
#
# Take an MDP with reward `R(s, a, s')` and any function `Phi` of the state, and define the
# shaped reward (M1-2.2) `R'(s, a, s') = R(s, a, s') + gamma Phi(s') - Phi(s)`.
# Which statement is true?
#
# * **a)** With enough demonstrations, MaxEnt IRL recovers `R` itself and never a shaped version of
#   it.
# * **b)** `R` and `R'` have the same optimal value function `V*`.
# * **c)** `R` and `R'` have the same optimal policies, so optimal demonstrations cannot tell them
#   apart.
# * **d)** `R` and `R'` have the same optimal policies only if `Phi` is constant: any other `Phi`
#   rewards some moves more than others and so changes the ranking of some actions.
#
# Set `answer_shaping` to the letter of your choice, e.g. `answer_shaping = "a"`.

# %% q_shaping__answer
# Replace the next line by answer_shaping = "<letter>", one of "a", "b", "c", "d".
### BEGIN SOLUTION
answer_shaping = "c"
### END SOLUTION

# %% q_shaping__hidden points=2
# Hidden test: the answer to question 1; every wrong option explains why it is wrong.
grading.require_attempted(answer_shaping)  # fails until answer_shaping is written
### BEGIN HIDDEN TESTS
_why_not = {
    "a": (
        "a) is wrong: R and R' have the same optimal policies (and, discounted, the same "
        "soft-optimal policy), so no number of demonstrations can tell them apart: this is "
        "the unidentifiability of IRL (Ng & Russell's set of consistent rewards, M1-2.1). "
        "MaxEnt IRL settles which of the rewards that match the features to pick, not this "
        "ambiguity."
    ),
    "b": (
        "b) is wrong: shaping changes the values. Along a trajectory the Phi terms telescope, "
        "so every return changes by -Phi(s_0) and V'*(s) = V*(s) - Phi(s). Only the ranking "
        "of the actions, Q'*(s, .) = Q*(s, .) - Phi(s), is kept, which is why the optimal "
        "policies agree."
    ),
    "d": (
        "d) is wrong: every potential Phi keeps the optimal policies, since Q'*(s, a) = Q*(s, "
        "a) - Phi(s) shifts all actions of a state by the same amount. A constant Phi is only "
        "the special case in which the reward changes by the constant (gamma - 1) Phi."
    ),
}
grading.multiple_choice(
    "q_shaping", "answer_shaping", answer_shaping, _why_not, points=2, title="Question 1 (shaping)"
)
### END HIDDEN TESTS

# %% [markdown] q_occupancy__intro
# ## Question 2 — occupancy measures ★ (about 5 min, 2 points)
#
# For every policy `pi` of a discounted MDP, the occupancy measure of exercise 4 satisfies
# `sum_{s,a} x[s, a] = 1 / (1 - gamma)` and `J(pi) = sum_{s,a} x[s, a] R[s, a]`. Why?
#
# * **a)** At each time `t` the probabilities `Pr(s_t = s, a_t = a)` sum to one and are weighted by
#   `gamma^t`, so the mass is `sum_t gamma^t`; and `sum_t gamma^t E[R(s_t, a_t)]` regroups
#   as `sum_{s,a} R[s, a] x[s, a]`.
# * **b)** The flow-conservation constraints normalise `x` so that it sums to `1 / (1 - gamma)` and
#   hence make the return linear in `x`; without them the return would be quadratic in `x`.
# * **c)** The policy is deterministic: for a stochastic policy both identities fail.
# * **d)** The MDP has no terminal states: with absorbing terminal states the episode stops early,
#   the later time steps are missing and the mass would be smaller.
#
# Set `answer_occupancy` to the letter of your choice.

# %% q_occupancy__answer
# Replace the next line by answer_occupancy = "<letter>", one of "a", "b", "c", "d".
### BEGIN SOLUTION
answer_occupancy = "a"
### END SOLUTION

# %% q_occupancy__hidden points=2
# Hidden test: the answer to question 2; every wrong option explains why it is wrong.
grading.require_attempted(answer_occupancy)  # fails until answer_occupancy is written
### BEGIN HIDDEN TESTS
_why_not = {
    "b": (
        "b) is wrong: flow conservation does not normalise anything; it follows from the "
        "definition x[s, a] = sum_t gamma^t Pr(s_t = s, a_t = a). The return is linear in x "
        "because the expectation can be exchanged with the two sums (and the mass follows "
        "from R = 1)."
    ),
    "c": (
        "c) is wrong: nothing in the argument uses determinism. At each time t the "
        "probabilities Pr(s_t, a_t) of any (stochastic) policy sum to one, and expectation is "
        "linear."
    ),
    "d": (
        "d) is wrong: an absorbing terminal state keeps its probability mass (the agent stays "
        "there and collects zero reward), so Pr(s_t, a_t) still sums to one at every t and "
        "the mass is still 1 / (1 - gamma)."
    ),
}
grading.multiple_choice(
    "q_occupancy", "answer_occupancy", answer_occupancy, _why_not, points=2, title="Question 2 (occupancy)"
)
### END HIDDEN TESTS
