"""Feature expectations and feature matching (lecture M1, "IRL basics").

A linear reward ``R = phi @ theta`` makes every return linear in the
*feature expectations* of a policy,

    J(pi) = sum_t gamma^t E[R(s_t, a_t)] = theta . mu(pi),
    mu(pi) = sum_t gamma^t E[phi(s_t, a_t)] = sum_{s,a} x[s, a] phi[s, a, :],

so a learner whose ``mu`` matches the expert's ``mu_E`` earns the expert's
return under *every* reward in the span of the features (Abbeel & Ng 2004,
section 3). This module computes both sides of that equation: the empirical
``mu_E`` from demonstrations and ``mu(pi)`` from an occupancy measure.

Use the same convention on both sides: for a discounted occupancy
(:func:`course_lib.mdp.occupancy_measure`) pass ``gamma`` and trajectories long
enough for ``gamma^T`` to be negligible; for a finite-horizon visitation
(:func:`course_lib.maxent.state_action_visitation` with ``horizon=T``) pass
the same ``gamma`` and trajectories of exactly ``T`` steps.

References:
    Abbeel, P. and Ng, A. Y. (2004). Apprenticeship learning via inverse
    reinforcement learning. *ICML*.
    Ziebart, B. D. et al. (2008). Maximum entropy inverse reinforcement
    learning. *AAAI* (feature counts ``f_zeta = sum_t f_{s_t}``, section 3).
"""

from __future__ import annotations

import numpy as np

from course_lib import arrays

__all__ = ["feature_expectations", "policy_feature_expectations"]


def feature_expectations(states, actions, phi, gamma: float) -> np.ndarray:
    """Empirical discounted feature counts of demonstrations (lecture eq. M1-3.2; Abbeel & Ng 2004).

    ``mu_E = (1/N) sum_n sum_{t<T} gamma^t phi[s^n_t, a^n_t, :]``.

    Args:
        states: int array ``(N, T)`` of visited states (a single trajectory
            ``(T,)`` is accepted).
        actions: int array of the same shape; ``actions[n, t]`` is taken in
            ``states[n, t]``.
        phi: features ``(S, A, K)``, or state features ``(S, K)``.
        gamma: discount in ``[0, 1]``; ``1`` gives undiscounted counts of
            finite trajectories.

    Returns:
        ``mu_E`` of shape ``(K,)``, float64.

    Raises:
        ValueError: bad shapes, non-integer or out-of-range indices, bad gamma.
    """
    phi = np.asarray(phi, dtype=np.float64)
    if phi.ndim not in (2, 3):
        raise ValueError(f"phi must have shape (S, A, K) or (S, K); got {phi.shape}")
    S = phi.shape[0]
    if phi.ndim == 3:
        A = phi.shape[1]
    else:  # state features: actions only need to be valid indices
        A = int(np.max(actions, initial=0)) + 1
    phi = arrays.check_features(phi, S, A)
    states, actions = arrays.check_trajectories(states, actions, S, A)
    gamma = arrays.check_gamma(gamma, allow_one=True)
    N, T = states.shape
    if N == 0:
        raise ValueError("feature_expectations needs at least one trajectory; got N = 0")
    discounts = gamma ** np.arange(T)  # (T,), gamma^0 = 1 also for gamma = 0
    return np.einsum("t,ntk->k", discounts, phi[states, actions]) / N  # (N, T, K) -> (K,)


def policy_feature_expectations(x, phi) -> np.ndarray:
    """Feature expectations ``mu(pi) = sum_{s,a} x[s, a] phi[s, a, :]`` of an occupancy (M1-3.1).

    This is the linearity of the return in the occupancy measure (lecture M1,
    eq. M1-1.5) applied to each feature.

    Args:
        x: occupancy ``(S, A)`` (e.g. :func:`course_lib.mdp.occupancy_measure`),
            or a time-indexed occupancy ``(T, S, A)``, which is summed over ``t``.
        phi: features ``(S, A, K)``, or state features ``(S, K)``.

    Returns:
        ``mu`` of shape ``(K,)``. It is not normalised: with a discounted ``x``
        its scale is ``1 / (1 - gamma)`` times that of ``phi``.
    """
    x = np.asarray(x, dtype=np.float64)
    if x.ndim == 3:
        x = x.sum(axis=0)  # (T, S, A) -> (S, A)
    if x.ndim != 2:
        raise ValueError(f"x must have shape (S, A) or (T, S, A); got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("x contains NaN or inf")
    S, A = x.shape
    phi = arrays.check_features(phi, S, A)
    return np.tensordot(x, phi, axes=([0, 1], [0, 1]))  # (S, A) x (S, A, K) -> (K,)
