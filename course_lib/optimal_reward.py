"""The optimal reward problem: a bounded agent, internal rewards and the designer's search
(lecture M6, section 3).

The designer cares about an **objective utility** ``U_O(h) = sum_t r_O(h_t)``
of the agent's lifetime ``h``; the agent maximises its own **internal reward**
``r_I``. The optimal internal reward (M6-3.1) is

    r_I* = argmax_{r_I in R_I}  E_h~<Env, G(r_I)> [ U_O(h) ]

where ``G(r_I)`` is the agent, here a bounded learner: tabular Q-learning with
an epsilon-greedy policy and a finite lifetime of ``n_steps`` steps. On the
fish-or-bait world (:mod:`course_lib.envs.fish_bait`) the internal rewards are
hunger-feature rewards ``r_I(s') = w[hunger(s')]`` (M6-3.2), the designer's own
reward is ``w_O = (1, 0.04, 0)``, and the search is a grid search over ``w``
scored by the mean objective utility over seeded lifetimes.

The learner (M6-3.3), for every agent in a batch (one row per internal reward
and seed), runs

    a_t ~ epsilon-greedy(Q[s_t]),   s_{t+1} = next_state[s_t, a_t],
    Q[s_t, a_t] += alpha (r_I(s_{t+1}) + gamma max_b Q[s_{t+1}, b] - Q[s_t, a_t]).

Greedy ties are broken uniformly at random. The batch is simulated in lock-step
with numpy, so hundreds of lifetimes cost about as much as one.

References:
    Singh, S., Lewis, R. L. and Barto, A. G. (2009). Where do rewards come from?
    *CogSci*.
    Singh, S., Lewis, R. L., Barto, A. G. and Sorg, J. (2010). Intrinsically motivated
    reinforcement learning: an evolutionary perspective. *IEEE Transactions on
    Autonomous Mental Development* 2(2).
    Watkins, C. J. C. H. and Dayan, P. (1992). Q-learning. *Machine Learning* 8.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from course_lib.envs import fish_bait

__all__ = [
    "Lifetime",
    "QLearner",
    "SearchResult",
    "hunger_grid",
    "hunger_histories",
    "objective_utility",
    "optimal_reward_search",
    "run_lifetimes",
]


@dataclass(frozen=True)
class QLearner:
    """The bounded agent ``G``: tabular epsilon-greedy Q-learning (eq. M6-3.3).

    Attributes:
        alpha: step size in ``(0, 1]``.
        gamma: the agent's own discount in ``[0, 1)``.
        epsilon: exploration probability in ``[0, 1]``.
        q_init: initial value of every ``Q[s, a]``.
    """

    alpha: float = 0.1
    gamma: float = 0.9
    epsilon: float = 0.1
    q_init: float = 0.0

    def __post_init__(self):
        if not 0 < self.alpha <= 1:
            raise ValueError(f"alpha must lie in (0, 1]; got {self.alpha}")
        if not 0 <= self.gamma < 1:
            raise ValueError(f"gamma must lie in [0, 1); got {self.gamma}")
        if not 0 <= self.epsilon <= 1:
            raise ValueError(f"epsilon must lie in [0, 1]; got {self.epsilon}")


@dataclass(frozen=True, eq=False)
class Lifetime:
    """Lifetimes of a batch of ``N`` agents.

    Attributes:
        fish, bait: ``(N,)`` number of fish and of baits eaten.
        utility: ``(N,)`` objective utility ``U_O = sum_t w_O[hunger(s_{t+1})]``.
        curve: ``(n_checkpoints, N)`` cumulative objective utility at ``steps``.
        steps: ``(n_checkpoints,)`` step counts of the curve.
        Q: ``(N, S, A)`` final action values.
    """

    fish: np.ndarray
    bait: np.ndarray
    utility: np.ndarray
    curve: np.ndarray
    steps: np.ndarray
    Q: np.ndarray


def _weights(W) -> np.ndarray:
    W = np.asarray(W, dtype=np.float64)
    if W.ndim == 1:
        W = W[None]
    if W.ndim != 2 or W.shape[1] != 3:
        raise ValueError(
            f"internal reward weights must have shape (3,) or (N, 3), one weight "
            f"per hunger level; got {np.shape(W)}"
        )
    if not np.all(np.isfinite(W)):
        raise ValueError("internal reward weights contain NaN or inf")
    return W


def objective_utility(fish, bait, w_objective=fish_bait.OBJECTIVE_WEIGHTS) -> np.ndarray:
    """``U_O = w_O[0] * fish + w_O[1] * bait`` (1 per fish, 0.04 per bait by default)."""
    w_objective = np.asarray(w_objective, dtype=np.float64)
    return w_objective[0] * np.asarray(fish) + w_objective[1] * np.asarray(bait)


def run_lifetimes(
    env: fish_bait.FishBait,
    W,
    n_steps: int,
    rng: np.random.Generator,
    agent: QLearner = QLearner(),
    *,
    n_checkpoints: int = 20,
) -> Lifetime:
    """Simulate one lifetime of ``n_steps`` per row of ``W``, all in lock-step (eq. M6-3.3).

    Args:
        env: the fish-or-bait world.
        W: internal reward weights, ``(3,)`` or ``(N, 3)``: agent ``n`` is rewarded
            ``W[n, hunger(s')]`` (eq. M6-3.2).
        n_steps: lifetime in steps (> 0).
        rng: a ``numpy.random.Generator``; the same state gives the same lifetimes.
        agent: the learner's parameters.
        n_checkpoints: number of points of the cumulative-utility curve.

    Returns:
        A :class:`Lifetime` with the fish and bait counts, the objective utility and
        its curve.
    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError("rng must be a numpy.random.Generator, e.g. np.random.default_rng(0)")
    if int(n_steps) < 1:
        raise ValueError(f"n_steps must be >= 1; got {n_steps}")
    W = _weights(W)
    N, S, A = W.shape[0], env.n_states, env.n_actions
    n_steps = int(n_steps)
    NS, hunger = env.next_state, env.hunger
    Q = np.full((N * S, A), float(agent.q_init))  # row n * S + s holds Q_n[s, :]
    s = np.full(N, env.start, dtype=np.int64)
    base = np.arange(N) * S
    fish, bait = np.zeros(N), np.zeros(N)
    steps = np.unique(np.linspace(0, n_steps, n_checkpoints + 1).astype(int)[1:])
    curve = np.empty((steps.size, N))
    k = 0
    for t in range(n_steps):
        row = base + s
        noisy = Q[row] + 1e-9 * rng.random((N, A))  # (N, A); random tie-breaking
        a = np.where(rng.random(N) < agent.epsilon, rng.integers(A, size=N), noisy.argmax(axis=1))
        s2 = NS[s, a]  # (N,)
        h = hunger[s2]
        fish += h == fish_bait.NOT_HUNGRY
        bait += h == fish_bait.MEDIUM
        target = W[np.arange(N), h] + agent.gamma * Q[base + s2].max(axis=1)  # r_I + gamma max Q
        Q[row, a] += agent.alpha * (target - Q[row, a])
        s = s2
        if t + 1 == steps[k]:
            curve[k] = objective_utility(fish, bait)
            k += 1
    Q = Q.reshape(N, S, A)
    return Lifetime(
        fish=fish, bait=bait, utility=objective_utility(fish, bait), curve=curve, steps=steps, Q=Q
    )


def hunger_histories(
    env: fish_bait.FishBait, W, seeds, n_steps: int, agent: QLearner = QLearner()
) -> np.ndarray:
    """Hunger levels ``h(s_{t+1})`` ``(N, n_steps)`` of one lifetime per row of ``W`` (eq. M6-3.3).

    Unlike :func:`run_lifetimes`, lifetime ``n`` draws all its randomness from
    ``numpy.random.default_rng(seeds[n])`` alone, so a row depends only on
    ``(W[n], seeds[n])``, not on the rest of the batch: the "seeded bounded agent"
    of the assignment. The objective utility of a row is ``w_O[h].sum()``.

    Args:
        env: the fish-or-bait world; W: ``(3,)`` or ``(N, 3)`` hunger weights;
        seeds: ``N`` integer seeds; n_steps: lifetime; agent: the learner.
    """
    W = _weights(W)
    seeds = np.atleast_1d(np.asarray(seeds, dtype=np.int64))
    N, S, A = W.shape[0], env.n_states, env.n_actions
    if seeds.shape != (N,):
        raise ValueError(f"seeds must hold one seed per row of W, shape ({N},); got {seeds.shape}")
    n_steps = int(n_steps)
    if n_steps < 1:
        raise ValueError(f"n_steps must be >= 1; got {n_steps}")
    noise = np.empty((N, n_steps, A))
    explore = np.empty((N, n_steps))
    random_a = np.empty((N, n_steps), dtype=np.int64)
    for n, seed in enumerate(seeds):  # each lifetime's own random stream
        rng = np.random.default_rng(int(seed))
        noise[n], explore[n] = rng.random((n_steps, A)), rng.random(n_steps)
        random_a[n] = rng.integers(A, size=n_steps)
    Q = np.full((N * S, A), float(agent.q_init))
    base = np.arange(N) * S
    s = np.full(N, env.start, dtype=np.int64)
    out = np.empty((N, n_steps), dtype=np.int64)
    rows = np.arange(N)
    for t in range(n_steps):
        row = base + s
        greedy = (Q[row] + 1e-9 * noise[:, t]).argmax(axis=1)
        a = np.where(explore[:, t] < agent.epsilon, random_a[:, t], greedy)
        s2 = env.next_state[s, a]
        h = env.hunger[s2]
        target = W[rows, h] + agent.gamma * Q[base + s2].max(axis=1)
        Q[row, a] += agent.alpha * (target - Q[row, a])
        out[:, t] = h
        s = s2
    return out


def hunger_grid(
    fish_values: Sequence[float],
    bait_values: Sequence[float],
    hungry_values: Sequence[float] = (0.0,),
) -> np.ndarray:
    """All combinations ``(w_not_hungry, w_medium, w_hungry)`` as a ``(G, 3)`` array."""
    grid = np.array(np.meshgrid(fish_values, bait_values, hungry_values, indexing="ij"))
    return grid.reshape(3, -1).T.copy()


@dataclass(frozen=True, eq=False)
class SearchResult:
    """Result of :func:`optimal_reward_search`.

    Attributes:
        grid: ``(G, 3)`` candidate internal rewards.
        utility: ``(G, n_seeds)`` objective utility of every candidate and seed.
        mean: ``(G,)`` mean objective utility (the designer's score).
        best: index of the best candidate; ``w_best`` its weights ``(3,)``.
        objective: ``(n_seeds,)`` utility of the agent that uses the objective reward itself.
    """

    grid: np.ndarray
    utility: np.ndarray
    mean: np.ndarray
    best: int
    w_best: np.ndarray
    objective: np.ndarray


def optimal_reward_search(
    env: fish_bait.FishBait,
    grid,
    n_steps: int,
    rng: np.random.Generator,
    n_seeds: int = 10,
    agent: QLearner = QLearner(),
) -> SearchResult:
    """The designer's search for the optimal internal reward (eq. M6-3.1) over ``grid``.

    Every candidate ``w`` (row of ``grid``, ``(G, 3)``) and the objective reward
    ``w_O`` live ``n_seeds`` lifetimes of ``n_steps`` steps; all
    ``(G + 1) * n_seeds`` agents are simulated in one lock-step batch driven by
    ``rng``. The designer's score of a candidate is its mean objective utility;
    ties go to the lowest index.

    Args:
        env: the fish-or-bait world.
        grid: ``(G, 3)`` candidate hunger weights (see :func:`hunger_grid`).
        n_steps: lifetime.
        rng: a ``numpy.random.Generator`` (same state, same result).
        n_seeds: lifetimes per candidate.
        agent: the bounded learner.

    Returns:
        A :class:`SearchResult`.
    """
    grid = _weights(grid)
    if int(n_seeds) < 1:
        raise ValueError(f"n_seeds must be >= 1; got {n_seeds}")
    n_seeds = int(n_seeds)
    W = np.vstack([grid, fish_bait.OBJECTIVE_WEIGHTS[None]])  # last row: the objective reward
    life = run_lifetimes(env, np.repeat(W, n_seeds, axis=0), n_steps, rng, agent, n_checkpoints=1)
    utility = life.utility.reshape(W.shape[0], n_seeds)  # (G + 1, n_seeds)
    mean = utility[:-1].mean(axis=1)
    best = int(np.argmax(mean))
    return SearchResult(
        grid=grid,
        utility=utility[:-1],
        mean=mean,
        best=best,
        w_best=grid[best].copy(),
        objective=utility[-1],
    )
