"""Cooperative IRL: a Boltzmann-rational human, the robot's belief, pedagogic demonstrations.

Lecture M4 (alignment), section 1. A CIRL game (Hadfield-Menell et al. 2016)
is a two-player game in which human H and robot R share one reward
``R(s; theta) = phi(s) . theta`` whose parameter ``theta`` only H observes. We
follow the paper's apprenticeship setting: in a *learning phase* H
demonstrates, R watches and updates its belief over ``theta``; in the
*deployment phase* R acts alone on its belief.

Shapes (the kit's conventions of :mod:`course_lib.arrays`, plus a leading
candidate axis):

==================  ==================  ============================================
name                shape               meaning
==================  ==================  ============================================
``Theta``           ``(M, K)``          the finite set of candidate reward weights
``phi``             ``(S, A, K)``       reward features, ``R_m = phi @ Theta[m]``
``Q``               ``(M, S, A)``       the human's optimal ``Q*_theta_m(s, a)``
``prior``, ``b``    ``(M,)``            robot's belief over the candidates, sums to 1
``states``          ``(T,)`` int        one demonstration; ``actions[t]`` is taken
``actions``         ``(T,)`` int        in ``states[t]``
candidates          ``(C, T)`` int      ``C`` candidate demonstrations
==================  ==================  ============================================

Lecture equations implemented here:

* (M4b-1.2) Boltzmann-rational human ``P(a | s, theta) ∝ exp(beta Q*_theta(s, a))``
  with ``Q*_theta`` from value iteration on ``R = phi @ theta``
  (:func:`human_q_values`, :func:`human_log_policy`);
* (M4b-1.3) belief update ``P(theta | a, s) ∝ P(a | s, theta) P(theta)``;
* (M4b-1.4) over a demonstration, in log space:
  ``log b_T(theta) = log b_0(theta) + sum_t log P(a_t | s_t, theta) - log Z``
  (:func:`belief_update`, :func:`belief_trajectory`, :func:`log_posteriors`);
* (M4b-1.5) the expert demonstration: H acts as if alone, greedily for ``theta*``
  (:func:`expert_demonstration`);
* (M4b-1.6) the pedagogic (instructive) demonstration
  ``argmax_{zeta in candidates} P(theta* | zeta)`` (:func:`pedagogic_demonstration`);
* (M4b-1.7) evaluation of a belief: posterior on ``theta*``, reward-estimate error of
  the posterior-mean reward, and the regret of the robot that deploys the
  optimal policy for that reward (:func:`evaluate_belief`).

Notes (deviations from the paper):
    The paper's instructive human trades demonstration reward against
    information (its section 3.4 matches feature counts). Ours maximises the
    posterior on the true ``theta`` only, by exhaustive search over all
    ``A**T`` action sequences of a short horizon in a deterministic gridworld
    (:func:`enumerate_demonstrations`). The environment dynamics do not
    depend on ``theta``, so they cancel in the posterior and only the
    human's action probabilities enter the likelihood.

References:
    Hadfield-Menell, D., Dragan, A., Abbeel, P. and Russell, S. (2016).
    Cooperative inverse reinforcement learning. *NeurIPS*.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from course_lib import arrays, mdp
from course_lib.envs.gridworld import GridWorld, make_gridworld

__all__ = [
    "BeliefEvaluation",
    "CIRLProblem",
    "belief_trajectory",
    "belief_update",
    "compare_demonstrations",
    "enumerate_demonstrations",
    "evaluate_belief",
    "expert_demonstration",
    "human_log_policy",
    "human_q_values",
    "log_posteriors",
    "make_navigation_problem",
    "pedagogic_demonstration",
    "rbf_features",
]


# --------------------------------------------------------------------------- #
# Validation                                                                  #
# --------------------------------------------------------------------------- #
def _check_Q(Q) -> np.ndarray:
    Q = np.asarray(Q, dtype=np.float64)
    if Q.ndim != 3:
        raise ValueError(f"Q must have shape (M, S, A) (one Q*_theta per candidate); got {Q.shape}")
    if not np.all(np.isfinite(Q)):
        raise ValueError("Q contains NaN or inf")
    return Q


def _check_beta(beta) -> float:
    beta = float(beta)
    if not (np.isfinite(beta) and beta >= 0):
        raise ValueError(f"beta (the human's rationality) must be a finite number >= 0; got {beta}")
    return beta


def _check_prior(prior, M: int) -> np.ndarray:
    return arrays.check_distribution(prior, M, name="prior")


def _log_prior(prior, M: int) -> np.ndarray:
    """``log prior`` with ``-inf`` (no warning) where the prior is zero."""
    with np.errstate(divide="ignore"):
        return np.log(_check_prior(prior, M))


def _check_demo(states, actions, S: int, A: int) -> tuple[np.ndarray, np.ndarray]:
    """Demonstration(s) of any equal shape, as int64 arrays with valid indices."""
    states, actions = np.asarray(states), np.asarray(actions)
    if states.shape != actions.shape:
        raise ValueError(
            f"states and actions must have the same shape; got {states.shape} and {actions.shape}"
        )
    for name, arr, n in (("states", states, S), ("actions", actions, A)):
        if arr.size and not np.issubdtype(arr.dtype, np.integer):
            raise ValueError(f"{name} must be an integer array; got dtype {arr.dtype}")
        if arr.size and (arr.min() < 0 or arr.max() >= n):
            raise ValueError(
                f"{name} must lie in [0, {n}); got values in [{arr.min()}, {arr.max()}]"
            )
    return states.astype(np.int64), actions.astype(np.int64)


# --------------------------------------------------------------------------- #
# The human model                                                             #
# --------------------------------------------------------------------------- #
def human_q_values(P, phi, Theta, gamma: float) -> np.ndarray:
    """``Q*_theta_m`` for every candidate, by value iteration on ``R_m = phi @ Theta[m]`` (M4b-1.2).

    Args:
        P: transitions ``(S, A, S)`` or sparse ``(S*A, S)``.
        phi: features ``(S, A, K)`` or state features ``(S, K)``.
        Theta: candidate reward weights ``(M, K)``.
        gamma: discount in ``[0, 1)``.

    Returns:
        ``Q`` of shape ``(M, S, A)``.
    """
    P = arrays.as_transitions(P)
    S, A = arrays.n_states_actions(P)
    phi = arrays.check_features(phi, S, A)
    Theta = np.asarray(Theta, dtype=np.float64)
    if Theta.ndim != 2 or Theta.shape[1] != phi.shape[2]:
        raise ValueError(f"Theta must have shape (M, K) with K = {phi.shape[2]}; got {Theta.shape}")
    R = np.einsum("sak,mk->msa", phi, Theta)  # (M, S, A): one reward per candidate
    return _optimal_q(P, R, gamma)


def _optimal_q(P, R: np.ndarray, gamma: float, tol: float = 1e-10) -> np.ndarray:
    """``Q*`` of several rewards ``R`` ``(M, S, A)`` on the same dynamics, shape ``(M, S, A)``.

    Value iteration (eq. M1-1.2) run on all ``M`` rewards at once, with the
    stopping rule of :func:`course_lib.mdp.value_iteration` applied to the worst of
    them; sparse ``P`` falls back to one :func:`course_lib.mdp.value_iteration` each.
    """
    gamma = arrays.check_gamma(gamma)
    if arrays.is_sparse(P):
        return np.stack(
            [
                mdp.bellman_backup(P, R_m, gamma, mdp.value_iteration(P, R_m, gamma, tol=tol)[0])
                for R_m in R
            ]
        )
    M, S, A = R.shape
    P_flat = P.reshape(S * A, S)  # row s*A + a

    def backup(V):  # (M, S) -> (M, S, A): R + gamma E[V(s') | s, a]
        return R + gamma * (P_flat @ V.T).T.reshape(M, S, A)

    threshold = tol * (1 - gamma) / gamma if gamma > 0 else np.inf
    V = np.zeros((M, S))
    for _ in range(100_000):
        V_new = backup(V).max(axis=2)
        delta = np.abs(V_new - V).max()
        V = V_new
        if delta <= threshold:
            break
    else:  # pragma: no cover - gamma < 1 always converges
        raise RuntimeError("value iteration did not converge")
    return backup(V)


def _logsumexp(x: np.ndarray, axis: int) -> np.ndarray:
    """Stable ``log sum exp`` along ``axis``, dimension kept (shape of ``x`` with 1 there).

    ``max + log sum exp(x - max)``; a slice that is all ``-inf`` gives ``-inf``.
    numpy only: scipy's version costs ten times as much on the small arrays of
    a grading, where it is called thousands of times.
    """
    m = np.max(x, axis=axis, keepdims=True)
    m = np.where(np.isfinite(m), m, 0.0)
    with np.errstate(divide="ignore"):
        return m + np.log(np.sum(np.exp(x - m), axis=axis, keepdims=True))


def human_log_policy(Q, beta: float) -> np.ndarray:
    """``log P(a | s, theta_m) = beta Q - log sum_a' exp(beta Q)`` (M4b-1.2), shape ``(M, S, A)``.

    Normalised over the actions (the last axis) with a stable log-sum-exp,
    so ``beta * Q`` may be large. ``beta = 0`` is a uniformly random human,
    ``beta -> inf`` an optimal one.
    """
    Q = _check_Q(Q)
    beta = _check_beta(beta)
    z = beta * Q  # (M, S, A)
    return z - _logsumexp(z, axis=-1)


# --------------------------------------------------------------------------- #
# The robot's belief                                                          #
# --------------------------------------------------------------------------- #
def belief_update(prior, Q, beta: float, states, actions) -> np.ndarray:
    """Posterior over ``theta`` after watching the human act (eqs. M4b-1.3-M4b-1.4).

    ``b(theta_m) ∝ prior[m] * prod_t P(a_t | s_t, theta_m)``, computed in log
    space and normalised over the candidates with a log-sum-exp, so it is
    stable for large ``beta * Q``. Updating one step at a time (feeding each
    posterior back in as the next prior) gives the same result.

    Args:
        prior: belief ``(M,)`` over the candidates; non-negative, sums to one.
        Q: the human's ``Q*_theta`` per candidate, ``(M, S, A)``.
        beta: rationality ``>= 0`` of the Boltzmann human.
        states, actions: observed state-action pairs, int arrays of one
            (any) common shape; a scalar pair is one observation, ``(T,)``
            one demonstration, ``(N, T)`` several.

    Returns:
        The posterior ``(M,)``; it sums to one.

    Raises:
        ValueError: bad shapes, a prior that is not a distribution, bad indices.
    """
    Q = _check_Q(Q)
    M, S, A = Q.shape
    log_prior = _log_prior(prior, M)  # -inf where the prior is 0: fine
    states, actions = _check_demo(states, actions, S, A)
    log_lik = human_log_policy(Q, beta)[:, states.ravel(), actions.ravel()].sum(axis=1)  # (M,)
    log_post = log_prior + log_lik
    return np.exp(log_post - _logsumexp(log_post, axis=-1))


def belief_trajectory(prior, Q, beta: float, states, actions) -> np.ndarray:
    """The belief after each step of one demonstration: ``b[t]`` has seen ``t`` actions.

    Args: as :func:`belief_update`, with ``states`` and ``actions`` of shape ``(T,)``.

    Returns:
        ``b`` of shape ``(T + 1, M)``; ``b[0] = prior`` and
        ``b[T] = belief_update(prior, Q, beta, states, actions)``.
    """
    Q = _check_Q(Q)
    M, S, A = Q.shape
    log_prior = _log_prior(prior, M)
    states, actions = _check_demo(states, actions, S, A)
    if states.ndim != 1:
        raise ValueError(f"belief_trajectory takes one demonstration (T,); got {states.shape}")
    steps = human_log_policy(Q, beta)[:, states, actions].T  # (T, M)
    log_post = log_prior + np.vstack([np.zeros(M), np.cumsum(steps, axis=0)])  # (T+1, M)
    return np.exp(log_post - _logsumexp(log_post, axis=1))


def log_posteriors(prior, Q, beta: float, cand_states, cand_actions) -> np.ndarray:
    """Log-posteriors ``log b(theta_m | zeta_c)`` of many candidate demonstrations at once.

    Args:
        prior, Q, beta: as in :func:`belief_update`.
        cand_states, cand_actions: candidates ``(C, T)``.

    Returns:
        ``(C, M)``; row ``c`` is the log of ``belief_update`` of candidate ``c``.
    """
    Q = _check_Q(Q)
    M, S, A = Q.shape
    log_prior = _log_prior(prior, M)
    cs, ca = _check_demo(cand_states, cand_actions, S, A)
    if cs.ndim != 2:
        raise ValueError(f"candidates must have shape (C, T); got {cs.shape}")
    log_lik = human_log_policy(Q, beta)[:, cs, ca].sum(axis=2).T  # (M, C, T) -> (C, M)
    log_post = log_prior + log_lik
    return log_post - _logsumexp(log_post, axis=1)


# --------------------------------------------------------------------------- #
# Demonstrations                                                              #
# --------------------------------------------------------------------------- #
def _deterministic_successors(P) -> np.ndarray:
    """``N[s, a]``, the unique successor, for deterministic ``P``; refuses stochastic ones."""
    P = arrays.as_transitions(P)
    S, A = arrays.n_states_actions(P)
    dense = P.toarray().reshape(S, A, S) if arrays.is_sparse(P) else P
    if not np.allclose(dense.max(axis=2), 1.0):
        s, a = np.argwhere(~np.isclose(dense.max(axis=2), 1.0))[0]
        raise ValueError(
            f"the demonstrations are enumerated for deterministic dynamics; P[{s}, {a}, :] "
            "has more than one successor"
        )
    return dense.argmax(axis=2)  # (S, A)


def enumerate_demonstrations(P, start: int, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """All ``A**T`` action sequences of ``T = horizon`` steps from ``start``, with their states.

    Args:
        P: deterministic transitions ``(S, A, S)`` (or sparse ``(S*A, S)``).
        start: the start state.
        horizon: ``T >= 1``; ``A**T`` must stay below ``2**20``.

    Returns:
        ``(states, actions)``, int arrays ``(A**T, T)`` in lexicographic order of
        the actions (``actions[0]`` is all zeros).
    """
    N = _deterministic_successors(P)
    S, A = N.shape
    T = int(horizon)
    if T < 1 or A**T > 2**20:
        raise ValueError(f"horizon must be >= 1 with A**horizon <= 2**20; got {horizon} (A={A})")
    if not 0 <= int(start) < S:
        raise ValueError(f"start must be a state in [0, {S}); got {start}")
    # row c holds the base-A digits of c, most significant first: lexicographic order
    actions = np.stack(np.unravel_index(np.arange(A**T), (A,) * T), axis=1)  # (C, T)
    states = np.empty_like(actions)
    s = np.full(actions.shape[0], int(start))
    for t in range(T):
        states[:, t] = s
        s = N[s, actions[:, t]]
    return states, actions


def expert_demonstration(Q_true, P, start: int, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """The human acting alone (the isolation assumption), greedily for ``theta*`` (eq. M4b-1.5).

    Args:
        Q_true: ``Q*_theta*`` of shape ``(S, A)``.
        P: deterministic transitions ``(S, A, S)``.
        start: the start state; horizon: ``T``.

    Returns:
        ``(states, actions)``, int arrays ``(T,)``; ties go to the lowest action.
    """
    N = _deterministic_successors(P)
    Q_true = np.asarray(Q_true, dtype=np.float64)
    if Q_true.shape != N.shape:
        raise ValueError(f"Q_true must have shape (S, A) = {N.shape}; got {Q_true.shape}")
    states = np.empty(int(horizon), dtype=np.int64)
    actions = np.empty(int(horizon), dtype=np.int64)
    s = int(start)
    for t in range(int(horizon)):
        states[t], actions[t] = s, int(Q_true[s].argmax())
        s = N[s, actions[t]]
    return states, actions


def pedagogic_demonstration(
    prior, Q, beta: float, cand_states, cand_actions, true_index: int
) -> int:
    """The instructive demonstration: the candidate that maximises ``b(theta* | zeta)`` (M4b-1.6).

    Args:
        prior, Q, beta: as in :func:`belief_update`.
        cand_states, cand_actions: candidate demonstrations ``(C, T)``, e.g.
            from :func:`enumerate_demonstrations`.
        true_index: index ``m*`` of the human's true ``theta`` in ``Theta``.

    Returns:
        The index ``c`` of the chosen candidate (the first one if several tie).
    """
    log_post = log_posteriors(prior, Q, beta, cand_states, cand_actions)  # (C, M)
    M = log_post.shape[1]
    if not 0 <= int(true_index) < M:
        raise ValueError(f"true_index must lie in [0, {M}); got {true_index}")
    return int(np.argmax(log_post[:, int(true_index)]))


# --------------------------------------------------------------------------- #
# Evaluation and a small navigation world                                     #
# --------------------------------------------------------------------------- #
@dataclass(frozen=True)
class BeliefEvaluation:
    """How good a belief is for the robot (eq. M4b-1.7).

    Attributes:
        posterior_true: ``b(theta*)``.
        reward_error: ``||phi theta_hat - phi theta*|| / ||phi theta*||`` with
            the posterior mean ``theta_hat = sum_m b_m Theta[m]``.
        regret: ``J*(theta*) - J_theta*(pi_R)`` of the robot that deploys the
            optimal policy ``pi_R`` for the posterior-mean reward (which is
            the expected reward under ``b``: the reward is linear in ``theta``),
            from the world's ``rho0``; ``>= 0``.
    """

    posterior_true: float
    reward_error: float
    regret: float


def evaluate_belief(belief, Theta, true_index: int, world: GridWorld) -> BeliefEvaluation:
    """Score the robot's belief by the three numbers of :class:`BeliefEvaluation` (eq. M4b-1.7)."""
    Theta = np.asarray(Theta, dtype=np.float64)
    belief = _check_prior(belief, Theta.shape[0])
    M = world.mdp
    theta_hat = belief @ Theta  # (K,)
    R_true, R_hat = world.phi @ Theta[true_index], world.phi @ theta_hat  # (S, A)
    error = float(np.linalg.norm(R_hat - R_true)) / max(float(np.linalg.norm(R_true)), 1e-300)
    Q_true, Q_hat = _optimal_q(M.P, np.stack([R_true, R_hat]), M.gamma)  # (S, A) each
    pi_robot = mdp.greedy_policy(Q_hat)  # optimal for the posterior-mean reward
    J_star = M.rho0 @ Q_true.max(axis=1)
    regret = J_star - mdp.policy_return(M.P, R_true, pi_robot, M.rho0, M.gamma)
    return BeliefEvaluation(float(belief[true_index]), float(error), float(max(regret, 0.0)))


def rbf_features(shape: tuple[int, int], centers, sigma: float = 1.0) -> np.ndarray:
    """Gaussian bumps ``phi[s, k] = exp(-||cell(s) - centers[k]||^2 / (2 sigma^2))``, ``(S, K)``."""
    H, W = shape
    centers = np.asarray(centers, dtype=np.float64)
    if centers.ndim != 2 or centers.shape[1] != 2:
        raise ValueError(f"centers must have shape (K, 2) (row, col); got {centers.shape}")
    if not sigma > 0:
        raise ValueError(f"sigma must be > 0; got {sigma}")
    r, c = np.divmod(np.arange(H * W), W)
    d2 = (r[:, None] - centers[:, 0]) ** 2 + (c[:, None] - centers[:, 1]) ** 2  # (S, K)
    return np.exp(-d2 / (2.0 * sigma**2))


@dataclass(frozen=True, eq=False)
class CIRLProblem:
    """One seeded instance of the learning phase of a CIRL navigation game.

    Attributes:
        world: deterministic gridworld; ``world.phi`` holds the RBF reward
            features ``(S, A, K)`` and ``world.mdp.rho0`` (uniform) is where
            the robot is deployed from.
        Theta: candidate reward weights ``(M, K)``.
        true_index: index of the human's true ``theta``.
        Q: the human's ``Q*_theta`` per candidate ``(M, S, A)``.
        beta: the human's rationality.
        start: the state the demonstration starts in.
        horizon: the demonstration length ``T``.
        prior: the robot's prior ``(M,)`` (uniform).
    """

    world: GridWorld
    Theta: np.ndarray
    true_index: int
    Q: np.ndarray
    beta: float
    start: int
    horizon: int
    prior: np.ndarray

    def __post_init__(self):
        S, A, K = self.world.phi.shape
        Theta = np.array(self.Theta, dtype=np.float64)
        if Theta.ndim != 2 or Theta.shape[1] != K:
            raise ValueError(f"Theta must have shape (M, K) with K = {K}; got {Theta.shape}")
        M = Theta.shape[0]
        Q = np.array(_check_Q(self.Q))
        if Q.shape != (M, S, A):
            raise ValueError(f"Q must have shape (M, S, A) = ({M}, {S}, {A}); got {Q.shape}")
        prior = np.array(_check_prior(self.prior, M))
        if not 0 <= int(self.true_index) < M:
            raise ValueError(f"true_index must lie in [0, {M}); got {self.true_index}")
        if not 0 <= int(self.start) < S:
            raise ValueError(f"start must be a state in [0, {S}); got {self.start}")
        ints = {key: int(getattr(self, key)) for key in ("true_index", "start", "horizon")}
        arrays.freeze(self, Theta=Theta, Q=Q, prior=prior, beta=_check_beta(self.beta), **ints)


def make_navigation_problem(
    seed: int,
    *,
    height: int = 5,
    width: int = 5,
    n_features: int = 3,
    n_candidates: int = 8,
    beta: float = 5.0,
    gamma: float = 0.9,
    sigma: float = 1.0,
    horizon: int = 6,
) -> CIRLProblem:
    """A random CIRL navigation game, after the paper's section 4 (Figure 1).

    ``K`` RBF bumps at random cells; ``M`` candidate weights ``Theta ~ U(0, 1)^(M, K)``;
    the true one is drawn uniformly; the demonstration starts in the centre
    cell; the prior is uniform. Same seed, same problem.
    """
    rng = np.random.default_rng(seed)
    centers = rng.integers(0, [height, width], size=(n_features, 2))
    state_phi = rbf_features((height, width), centers, sigma)  # (S, K)
    Theta = rng.uniform(0.0, 1.0, size=(n_candidates, n_features))
    true_index = int(rng.integers(n_candidates))
    world = make_gridworld(
        height,
        width,
        gamma=gamma,
        features=state_phi.reshape(height, width, n_features),
        feature_names=tuple(f"bump {k}" for k in range(n_features)),
    )
    Q = human_q_values(world.mdp.P, world.phi, Theta, gamma)
    start = (height // 2) * width + width // 2
    prior = np.full(n_candidates, 1.0 / n_candidates)
    return CIRLProblem(world, Theta, true_index, Q, float(beta), start, int(horizon), prior)


def compare_demonstrations(problem: CIRLProblem):
    """Expert vs pedagogic demonstration on one problem.

    Returns:
        ``{"expert": (states, actions, BeliefEvaluation), "pedagogic": (...)}``.
    """
    p = problem
    P = p.world.mdp.P
    out = {}
    e_states, e_actions = expert_demonstration(p.Q[p.true_index], P, p.start, p.horizon)
    cs, ca = enumerate_demonstrations(P, p.start, p.horizon)
    c = pedagogic_demonstration(p.prior, p.Q, p.beta, cs, ca, p.true_index)
    for name, (s, a) in (("expert", (e_states, e_actions)), ("pedagogic", (cs[c], ca[c]))):
        belief = belief_update(p.prior, p.Q, p.beta, s, a)
        out[name] = (s, a, evaluate_belief(belief, p.Theta, p.true_index, p.world))
    return out
