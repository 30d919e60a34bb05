"""Generative Adversarial Imitation Learning, tabular and exact (lecture M2, section 2).

GAIL (Ho & Ermon 2016) never writes a reward down. A discriminator ``D(s, a)``
learns to tell the expert's state-action pairs from the policy's, and the
policy is trained on the reward proxy ``-log(1 - D)``: high where the expert
goes and the policy does not. On a tabular MDP every piece is exact and small:

* **convention**: ``D(s, a) = sigmoid(w[s, a])`` is the probability that
  ``(s, a)`` came from the **expert** (label 1); policy pairs have label 0.
  (The deck writes the minimax game with the opposite labels,
  ``E_pi[log D] + E_E[log(1 - D)]``; swapping ``D <-> 1 - D`` turns one into the other.)
* **discriminator** (eq. M2-2.2): weighted logistic regression on the normalised
  occupancies ``p_E = x_E / sum x_E`` and ``p_pi = x_pi / sum x_pi``
  (for exact discounted occupancies, ``p = (1 - gamma) x``),
  ``loss(w) = -sum_{s,a} [p_E log D + p_pi log(1 - D)]``, gradient
  ``(p_E + p_pi) D - p_E`` (eq. M2-2.3), minimised at ``D* = p_E / (p_E + p_pi)`` (eq. M2-2.4);
* **reward proxy** (eq. M2-2.5): ``r(s, a) = -log(1 - D(s, a)) = softplus(w[s, a])``,
  computed as ``logaddexp(0, w)`` so that it never overflows;
* **policy step** (eq. M2-2.6): one step of entropy-regularised natural policy
  gradient with exact evaluation (soft policy iteration when the step is 1);
* **occupancy matching** (eq. M2-2.1): at ``D*`` the discriminator's objective is
  ``2 JS(p_E || p_pi) - log 4``, so the policy minimises the Jensen-Shannon
  divergence between the occupancy measures; :func:`occupancy_divergence`
  reports it (and the total variation) from :func:`course_lib.mdp.occupancy_measure`.

Shapes follow :mod:`course_lib.arrays`: logits ``w[s, a]`` ``(S, A)``, occupancies
``x[s, a]`` ``(S, A)`` (any non-negative mass: exact discounted occupancies with
mass ``1 / (1 - gamma)`` or visit counts; each is normalised to sum to 1).

References:
    Ho, J. and Ermon, S. (2016). Generative adversarial imitation learning.
    *NeurIPS*, eqs. (14)-(17) and Algorithm 1.
    Goodfellow, I. et al. (2014). Generative adversarial nets. *NeurIPS* (Prop. 1, Thm. 1).
    Cen, S. et al. (2021). Fast global convergence of natural policy gradient
    methods with entropy regularization. *Operations Research* (the policy step).

Notes:
    Deviations from Ho & Ermon: exact occupancies instead of sampled
    trajectories, a tabular discriminator instead of a network, and an exact
    entropy-regularised NPG step instead of TRPO.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import expit

from course_lib import arrays, mdp

__all__ = [
    "GailHistory",
    "GailResult",
    "OccupancyGap",
    "discriminator_loss",
    "discriminator_probability",
    "discriminator_step",
    "empirical_occupancy",
    "fit_discriminator",
    "gail",
    "gail_reward",
    "normalise_occupancy",
    "occupancy_divergence",
    "optimal_discriminator",
    "policy_step",
]


# --------------------------------------------------------------------------- #
# Occupancies                                                                 #
# --------------------------------------------------------------------------- #
def normalise_occupancy(x, name: str = "x") -> np.ndarray:
    """``p = x / sum(x)``: an occupancy (or visit counts) as a distribution over ``(s, a)``.

    For an exact discounted occupancy this is ``(1 - gamma) x``. Raises
    ``ValueError`` for negative entries, NaN or zero total mass.
    """
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2:
        raise ValueError(f"{name} must be an (S, A) occupancy; got shape {x.shape}")
    if not np.all(np.isfinite(x)) or (x < 0).any():
        raise ValueError(f"{name} must be finite and non-negative (min {np.nanmin(x):.3g})")
    total = x.sum()
    if not total > 0:
        raise ValueError(f"{name} has zero total mass: it is not an occupancy")
    return x / total


def empirical_occupancy(states, actions, n_states: int, n_actions: int, gamma: float) -> np.ndarray:
    """Normalised discounted visit frequencies of trajectories, ``(S, A)``, summing to 1.

    ``sum_n sum_t gamma^t [s^n_t = s, a^n_t = a]``, divided by its total: the
    sample estimate of ``(1 - gamma) x`` for long trajectories.
    """
    states, actions = arrays.check_trajectories(states, actions, n_states, n_actions)
    gamma = arrays.check_gamma(gamma, allow_one=True)
    N, T = states.shape
    w = np.broadcast_to(gamma ** np.arange(T), (N, T)).ravel()
    counts = np.bincount((states * n_actions + actions).ravel(), w, minlength=n_states * n_actions)
    return normalise_occupancy(counts.reshape(n_states, n_actions), "trajectory counts")


@dataclass(frozen=True)
class OccupancyGap:
    """How far two occupancy measures are apart (both normalised first).

    Attributes:
        js: Jensen-Shannon divergence ``JS(p_E || p_pi)`` in nats, in ``[0, log 2]`` (eq. M2-2.1).
        tv: total variation ``(1/2) sum |p_E - p_pi|``, in ``[0, 1]``.
    """

    js: float
    tv: float


def _xlogy_ratio(p: np.ndarray, m: np.ndarray) -> float:
    """``sum p log(p / m)`` with ``0 log 0 = 0``."""
    keep = p > 0
    return float((p[keep] * np.log(p[keep] / m[keep])).sum())


def occupancy_divergence(x_E, x_pi) -> OccupancyGap:
    """Jensen-Shannon divergence and total variation between two occupancies (eq. M2-2.1).

    Args:
        x_E, x_pi: ``(S, A)`` occupancies or visit counts (normalised here).

    Returns:
        :class:`OccupancyGap`. ``js = 0`` and ``tv = 0`` iff the normalised measures agree.
    """
    p, q = normalise_occupancy(x_E, "x_E"), normalise_occupancy(x_pi, "x_pi")
    if p.shape != q.shape:
        raise ValueError(f"x_E and x_pi must have the same shape; got {p.shape} and {q.shape}")
    m = 0.5 * (p + q)
    js = 0.5 * _xlogy_ratio(p, m) + 0.5 * _xlogy_ratio(q, m)
    return OccupancyGap(js=max(js, 0.0), tv=float(0.5 * np.abs(p - q).sum()))


# --------------------------------------------------------------------------- #
# Discriminator (eqs. M2-2.2-M2-2.4) and reward proxy (eq. M2-2.5)                     #
# --------------------------------------------------------------------------- #
def _check_logits(logits, shape=None) -> np.ndarray:
    w = np.asarray(logits, dtype=np.float64)
    if w.ndim != 2 or (shape is not None and w.shape != shape):
        want = "(S, A)" if shape is None else str(shape)
        raise ValueError(f"logits must have shape {want}; got {w.shape}")
    if not np.all(np.isfinite(w)):
        raise ValueError("logits contain NaN or inf")
    return w


def discriminator_probability(logits) -> np.ndarray:
    """``D(s, a) = sigmoid(w[s, a])``, the probability that ``(s, a)`` is the expert's."""
    return expit(_check_logits(logits))


def gail_reward(logits) -> np.ndarray:
    """GAIL's reward proxy ``r = -log(1 - D) = softplus(w)`` (eq. M2-2.5), shape ``(S, A)``.

    Computed as ``numpy.logaddexp(0, w)``: exact for large ``|w|`` (``r -> w`` as
    ``w -> inf``, ``r -> exp(w)`` as ``w -> -inf``), never ``inf``. Always ``>= 0``.
    """
    return np.logaddexp(0.0, _check_logits(logits))


def discriminator_loss(logits, x_E, x_pi) -> float:
    """Logistic loss ``-sum [p_E log D + p_pi log(1 - D)]`` of the discriminator (eq. M2-2.2).

    Stable form: ``sum p_E softplus(-w) + p_pi softplus(w)``. At the optimal
    discriminator it equals ``log 4 - 2 JS(p_E || p_pi)``.
    """
    p, q = normalise_occupancy(x_E, "x_E"), normalise_occupancy(x_pi, "x_pi")
    w = _check_logits(logits, p.shape)
    return float((p * np.logaddexp(0.0, -w) + q * np.logaddexp(0.0, w)).sum())


def discriminator_step(logits, x_E, x_pi, lr: float) -> np.ndarray:
    """One gradient-descent step on the discriminator's logistic loss (eqs. M2-2.2-M2-2.3).

    ``w <- w - lr * ((p_E + p_pi) D - p_E)`` with ``D = sigmoid(w)``, expert label 1.

    Args:
        logits: current logits ``w`` ``(S, A)``.
        x_E, x_pi: expert and policy occupancies (or counts) ``(S, A)``, normalised here.
        lr: step size ``> 0``. The gradient of entry ``(s, a)`` scales with its
            probability, so useful step sizes are of the order of ``S * A``.

    Returns:
        The new logits ``(S, A)`` (the input is not modified).
    """
    p, q = normalise_occupancy(x_E, "x_E"), normalise_occupancy(x_pi, "x_pi")
    w = _check_logits(logits, p.shape)
    if not lr > 0:
        raise ValueError(f"lr must be > 0; got {lr}")
    grad = (p + q) * expit(w) - p  # d loss / d w, (S, A)
    return w - lr * grad


def fit_discriminator(x_E, x_pi, *, lr: float, n_steps: int, logits0=None) -> np.ndarray:
    """``n_steps`` of :func:`discriminator_step` from ``logits0`` (zeros: ``D = 1/2``)."""
    p = normalise_occupancy(x_E, "x_E")
    w = np.zeros_like(p) if logits0 is None else _check_logits(logits0, p.shape).copy()
    for _ in range(int(n_steps)):
        w = discriminator_step(w, x_E, x_pi, lr)
    return w


def optimal_discriminator(x_E, x_pi) -> np.ndarray:
    """The loss minimiser ``D* = p_E / (p_E + p_pi)`` (eq. M2-2.4); ``1/2`` where both are 0."""
    p, q = normalise_occupancy(x_E, "x_E"), normalise_occupancy(x_pi, "x_pi")
    total = p + q
    return np.divide(p, total, out=np.full_like(p, 0.5), where=total > 0)


# --------------------------------------------------------------------------- #
# Policy step (eq. M2-2.6)                                                       #
# --------------------------------------------------------------------------- #
def policy_step(
    P, R, gamma: float, pi, *, entropy: float = 0.1, step_size: float = 1.0
) -> np.ndarray:
    """One entropy-regularised natural-policy-gradient step with exact evaluation (eq. M2-2.6).

    Evaluates the current policy on the entropy-regularised reward
    ``R - entropy * log pi`` (:func:`course_lib.mdp.policy_evaluation`), forms
    ``Q = R + gamma P V`` and moves the policy geometrically towards the soft-greedy one:

        log pi_new = (1 - step_size) log pi + step_size * Q / entropy + const(s).

    ``step_size = 1`` is soft policy iteration; ``step_size = eta * entropy / (1 - gamma)``
    is NPG with step ``eta`` on the softmax parameterisation (Cen et al. 2021).

    Args:
        P: transitions ``(S, A, S)`` or sparse ``(S*A, S)``.
        R: reward ``(S, A)`` (GAIL: :func:`gail_reward` of the discriminator).
        gamma: discount in ``[0, 1)``.
        pi: current policy ``(S, A)`` with positive entries.
        entropy: weight ``> 0`` of the causal-entropy bonus (Ho & Ermon's lambda).
        step_size: in ``(0, 1]``.

    Returns:
        The new policy ``(S, A)``, strictly positive, rows summing to 1.
    """
    P = arrays.as_transitions(P)
    S, A = arrays.n_states_actions(P)
    R = arrays.check_reward(R, S, A)
    pi = arrays.check_policy(pi, S, A, timed=False)
    if not entropy > 0 or not 0 < step_size <= 1:
        raise ValueError(f"need entropy > 0 and step_size in (0, 1]; got {entropy}, {step_size}")
    log_pi = np.log(np.maximum(pi, 1e-300))
    V = mdp.policy_evaluation(P, R - entropy * log_pi, gamma, pi)  # soft value of pi
    Q = mdp.bellman_backup(P, R, gamma, V)  # (S, A)
    z = (1.0 - step_size) * log_pi + step_size * Q / entropy
    z -= z.max(axis=1, keepdims=True)
    e = np.exp(z)
    return e / e.sum(axis=1, keepdims=True)


# --------------------------------------------------------------------------- #
# The training loop (Ho & Ermon 2016, Algorithm 1)                            #
# --------------------------------------------------------------------------- #
@dataclass(frozen=True)
class GailHistory:
    """Per-iteration record of :func:`gail` (row ``i``: after iteration ``i``'s policy step).

    Attributes:
        js, tv: :func:`occupancy_divergence` between expert and policy, ``(n,)``.
        disc_loss: discriminator loss before the policy step, ``(n,)``.
    """

    js: np.ndarray
    tv: np.ndarray
    disc_loss: np.ndarray

    def __len__(self) -> int:
        return len(self.js)


@dataclass(frozen=True)
class GailResult:
    """Output of :func:`gail`: final policy ``(S, A)``, logits ``(S, A)``, occupancy, history."""

    pi: np.ndarray
    logits: np.ndarray
    x: np.ndarray
    history: GailHistory


def gail(
    P,
    rho0,
    gamma: float,
    x_E,
    *,
    n_iter: int = 60,
    disc_steps: int = 10,
    disc_lr: float | None = None,
    entropy: float = 0.5,
    step_size: float = 0.2,
    pi0=None,
    progress: bool = False,
) -> GailResult:
    """Tabular GAIL with exact occupancies (Ho & Ermon 2016, Algorithm 1; eqs. M2-2.1-M2-2.6).

    Each iteration: ``x_pi = occupancy_measure(P, pi, rho0, gamma)``;
    ``disc_steps`` discriminator steps (warm-started); ``R = gail_reward(w)``;
    one :func:`policy_step`; record the JS divergence and total variation.

    Args:
        P, rho0, gamma: the MDP (``gamma < 1``).
        x_E: expert occupancy ``(S, A)`` (exact or visit counts).
        n_iter: number of iterations.
        disc_steps: discriminator steps per iteration.
        disc_lr: discriminator step size (default ``S * A``).
        entropy, step_size: of :func:`policy_step`.
        pi0: initial policy (default uniform).
        progress: show a ``tqdm`` progress bar.

    Returns:
        :class:`GailResult`. Deterministic.
    """
    P = arrays.as_transitions(P)
    S, A = arrays.n_states_actions(P)
    rho0 = arrays.check_distribution(rho0, S)
    gamma = arrays.check_gamma(gamma)
    p_E = normalise_occupancy(x_E, "x_E")
    if p_E.shape != (S, A):
        raise ValueError(f"x_E must have shape (S, A) = ({S}, {A}); got {p_E.shape}")
    pi = mdp.uniform_policy(S, A) if pi0 is None else arrays.check_policy(pi0, S, A, timed=False)
    lr = float(S * A) if disc_lr is None else float(disc_lr)
    w = np.zeros((S, A))
    n = int(n_iter)
    js, tv, loss = np.empty(n), np.empty(n), np.empty(n)
    steps = range(n)
    if progress:
        from tqdm.auto import tqdm

        steps = tqdm(steps, desc="GAIL", leave=False)
    x = mdp.occupancy_measure(P, pi, rho0, gamma)
    for i in steps:
        for _ in range(int(disc_steps)):
            w = discriminator_step(w, p_E, x, lr)
        loss[i] = discriminator_loss(w, p_E, x)
        pi = policy_step(P, gail_reward(w), gamma, pi, entropy=entropy, step_size=step_size)
        x = mdp.occupancy_measure(P, pi, rho0, gamma)
        gap = occupancy_divergence(p_E, x)
        js[i], tv[i] = gap.js, gap.tv
    return GailResult(pi=pi, logits=w, x=x, history=GailHistory(js, tv, loss))
