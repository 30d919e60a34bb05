"""Maximum-likelihood constraint inference (Scobee & Sastry 2020) (lecture M5, section 2).

A demonstrator acts in a *constrained* MDP whose reward ``R`` we know; some
state-action pairs are forbidden, and we must find which. Under the MaxEnt
model a trajectory has probability ``exp(r(tau)) 1[tau feasible] / Z_C``
(M5-2.1), so adding a constraint ``C`` that no demonstration violates multiplies
the likelihood of the demonstrations by ``1 / (1 - m(C))``, where ``m(C)`` is
the probability mass of the trajectories it makes infeasible (M5-2.3). The most
likely constraint is the one that removes the most mass and is violated by no
demonstration (M5-2.4).

Pieces, one function each:

* :func:`hypothesis_space` -- the minimal constraints of the deck: one per
  feature, one per state, one per action (``d = k + |S| + |A|``, M5-1.2), each an
  indicator set ``C_i = {(s, a) : f_i(s, a) = 1}`` (M5-1.3); unions are compound
  constraints (:meth:`HypothesisSpace.union_mask`);
* :func:`maxent_policy` -- the time-varying MaxEnt policy of the MDP with
  forbidden pairs removed: :func:`course_lib.maxent.soft_value_iteration` on
  ``R`` with a prohibitive penalty on forbidden pairs (M5-2.2);
* :func:`feature_accrual` -- the deck's "feature accrual history": for every
  candidate at once, the probability that a trajectory has accrued it by time
  ``t`` (M5-2.5), from a forward pass on the MDP augmented with a "has accrued"
  flag per candidate; :func:`monte_carlo_mass` estimates the same masses by sampling;
* :func:`trajectory_kl` -- ``D_KL(P_D || P_model)`` between the empirical
  distribution of the demonstrations and the model's (M5-2.6);
* :func:`greedy_constraint_inference` -- the greedy iterative selection (M5-2.7).

Shapes follow :mod:`course_lib.arrays`; finite horizon ``T``, time axis first:
``pi[t, s, a]``; demonstrations ``states[n, t]``, ``actions[n, t]``.

References:
    Scobee, D. R. R. and Sastry, S. S. (2020). Maximum likelihood constraint
    inference for inverse reinforcement learning. *ICLR*, sections 3-4 (eqs. 6-11,
    Algorithm 1 "feature accrual history", the greedy iterative procedure).
    Ziebart, B. D. et al. (2008). Maximum entropy inverse reinforcement learning. *AAAI*.

Notes:
    Deviations: the paper adds constraints until ``D_KL(P_D || P_model) <= epsilon``
    and keeps the constraint that brings the KL below ``epsilon``. With ``N``
    distinct demonstrations the empirical KL at the *true* constraint set is still
    about ``H(P_true) - log N`` (25.7 nats for 100 demonstrations of the lecture's
    grid), which depends on ``N``: no fixed ``epsilon`` suits all ``N``. The default
    rule here is therefore relative: it stops when the best remaining candidate
    would lower the KL by less than ``kl_threshold``, and it does **not** add that
    candidate (for
    deterministic dynamics the decrease is exactly ``-log(1 - m)``, so the
    default ``kl_threshold = 0.05`` drops every candidate whose mass under the
    current model is below ``1 - exp(-0.05) = 4.9%``, a true constraint
    included). The paper's absolute rule is ``kl_target`` with
    ``kl_threshold = 0``. The threshold trades false positives (a small one
    adds allowed cells that the demonstrations missed by chance) against
    misses (a large one drops true constraints of small mass); see
    :func:`greedy_constraint_inference`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from course_lib import arrays, maxent, mdp

__all__ = [
    "FORBIDDEN_PENALTY",
    "Constraint",
    "GreedyResult",
    "HypothesisSpace",
    "feature_accrual",
    "grid_hypothesis_space",
    "greedy_constraint_inference",
    "hypothesis_space",
    "mask_accrual",
    "maxent_policy",
    "monte_carlo_mass",
    "trajectory_kl",
    "trajectory_log_likelihood",
    "violated_by",
    "violation_mass",
]

FORBIDDEN_PENALTY = 1e4  # reward subtracted on forbidden pairs: exp(-1e4) == 0.0 in float64


# --------------------------------------------------------------------------- #
# The hypothesis space (M5-1.2, M5-1.3)                                       #
# --------------------------------------------------------------------------- #
@dataclass(frozen=True)
class Constraint:
    """A minimal constraint: ``kind`` in ``{"feature", "state", "action"}`` and its ``index``."""

    kind: str
    index: int
    label: str

    def __post_init__(self):
        if self.kind not in ("feature", "state", "action"):
            raise ValueError(f"kind must be 'feature', 'state' or 'action'; got {self.kind!r}")

    def __str__(self) -> str:
        return self.label


@dataclass(frozen=True, eq=False)
class HypothesisSpace:
    """The candidates ``C_1..C_d`` in the deck's order: ``k`` features, ``S`` states, ``A`` actions.

    Attributes:
        features: augmented indicator features ``(S, A, k)`` bool (``f_i(s, a) > 0``).
        action_scope: ``(S,)`` bool, the states where action indicators fire
            (all but absorbing states, where every action is the same no-op).
        candidates: the ``d = k + S + A`` :class:`Constraint` objects.
    """

    features: np.ndarray
    action_scope: np.ndarray
    candidates: tuple[Constraint, ...]

    @property
    def n_states(self) -> int:
        return self.features.shape[0]

    @property
    def n_actions(self) -> int:
        return self.features.shape[1]

    @property
    def n_features(self) -> int:
        return self.features.shape[2]

    def __len__(self) -> int:
        return len(self.candidates)

    def index(self, kind: str, i: int) -> int:
        """Position in :attr:`candidates` of constraint ``(kind, i)``."""
        offset = {
            "feature": 0,
            "state": self.n_features,
            "action": self.n_features + self.n_states,
        }[kind]
        return offset + int(i)

    def mask(self, c) -> np.ndarray:
        """The indicator set ``C_i`` as an ``(S, A)`` bool array (``c``: Constraint or position)."""
        c = self.candidates[c] if not isinstance(c, Constraint) else c
        S, A = self.n_states, self.n_actions
        if c.kind == "feature":
            return self.features[:, :, c.index].copy()
        m = np.zeros((S, A), dtype=bool)
        if c.kind == "state":
            m[c.index] = True
        else:
            m[:, c.index] = self.action_scope
        return m

    def masks(self, which=None) -> np.ndarray:
        """Indicator sets of the candidates at positions ``which`` (all): ``(n, S, A)`` bool."""
        which = range(len(self)) if which is None else which
        return (
            np.stack([self.mask(int(i)) for i in which])
            if len(which)
            else np.zeros((0, self.n_states, self.n_actions), dtype=bool)
        )

    def union_mask(self, constraints) -> np.ndarray:
        """The compound constraint ``C = U_i C_i`` (M5-1.3) as an ``(S, A)`` bool array."""
        m = np.zeros((self.n_states, self.n_actions), dtype=bool)
        for c in constraints:
            m |= self.mask(c)
        return m


def hypothesis_space(
    n_states: int,
    n_actions: int,
    features=None,
    *,
    feature_names=None,
    absorbing=None,
    action_names=None,
) -> HypothesisSpace:
    """The deck's hypothesis space of minimal constraints (M5-1.2, M5-1.3).

    Args:
        n_states, n_actions: ``S`` and ``A``.
        features: ``f(s, a)``, shape ``(S, A, k)`` or state features ``(S, k)``
            (broadcast to actions); indicators are ``f > 0``. ``None``: ``k = 0``.
        feature_names: ``k`` labels (default ``f0, f1, ...``).
        absorbing: ``(S,)`` bool; action indicators do not fire there.
        action_names: ``A`` labels (default ``a0, a1, ...``).

    Returns:
        :class:`HypothesisSpace` with ``d = k + S + A`` candidates.
    """
    S, A = int(n_states), int(n_actions)
    if features is None:
        f = np.zeros((S, A, 0), dtype=bool)
    else:
        f = np.asarray(features)
        if f.ndim == 2 and f.shape[0] == S:
            f = np.broadcast_to(f[:, None, :], (S, A, f.shape[1]))
        if f.ndim != 3 or f.shape[:2] != (S, A):
            raise ValueError(
                f"features must have shape (S, A, k) or (S, k) with S={S}, A={A}; "
                f"got {np.shape(features)}"
            )
        f = np.ascontiguousarray(f > 0)
    k = f.shape[2]
    names = [f"f{i}" for i in range(k)] if feature_names is None else list(feature_names)
    acts = [f"a{i}" for i in range(A)] if action_names is None else list(action_names)
    if len(names) != k or len(acts) != A:
        raise ValueError(
            f"need {k} feature names and {A} action names; got {len(names)} and {len(acts)}"
        )
    scope = np.ones(S, dtype=bool)
    if absorbing is not None:
        absorbing = np.asarray(absorbing, dtype=bool)
        if absorbing.shape != (S,):
            raise ValueError(f"absorbing must have shape (S,) = ({S},); got {absorbing.shape}")
        scope = ~absorbing
    cands = (
        [Constraint("feature", i, f"feature {names[i]}") for i in range(k)]
        + [Constraint("state", s, f"state {s}") for s in range(S)]
        + [Constraint("action", a, f"action {acts[a]}") for a in range(A)]
    )
    f.flags.writeable = False
    scope.flags.writeable = False
    return HypothesisSpace(features=f, action_scope=scope, candidates=tuple(cands))


def grid_hypothesis_space(grid) -> HypothesisSpace:
    """:func:`hypothesis_space` of a :class:`course_lib.envs.mlci_grid.ConstraintGrid`.

    State labels read ``state (row, col)``.
    """
    from course_lib.envs import mlci_grid

    space = hypothesis_space(
        grid.n_states,
        grid.n_actions,
        grid.tiles,
        feature_names=grid.feature_names,
        absorbing=grid.absorbing,
        action_names=mlci_grid.ACTIONS,
    )
    cands = tuple(
        Constraint("state", c.index, f"state {grid.cell(c.index)}") if c.kind == "state" else c
        for c in space.candidates
    )
    return HypothesisSpace(space.features, space.action_scope, cands)


def true_constraints(space: HypothesisSpace, grid) -> tuple[Constraint, ...]:
    """The hidden constraints of a ``ConstraintGrid`` as candidates of ``space``."""
    return tuple(
        space.candidates[space.index(kind, i)]
        for kind, idx in (
            ("feature", grid.true_features),
            ("state", grid.true_states),
            ("action", grid.true_actions),
        )
        for i in idx
    )


__all__.append("true_constraints")


# --------------------------------------------------------------------------- #
# The nominal and constrained MaxEnt distributions (M5-2.1, M5-2.2)           #
# --------------------------------------------------------------------------- #
def _check_forbidden(forbidden, S: int, A: int) -> np.ndarray:
    if forbidden is None:
        return np.zeros((S, A), dtype=bool)
    forbidden = np.asarray(forbidden)
    if forbidden.shape != (S, A):
        raise ValueError(
            f"forbidden must be an (S, A) = ({S}, {A}) bool mask; got shape {forbidden.shape}"
        )
    return forbidden.astype(bool)


def maxent_policy(P, R, horizon: int, forbidden=None) -> np.ndarray:
    """Time-varying MaxEnt policy ``pi[t, s, a]`` with the ``forbidden`` pairs removed (M5-2.2).

    Soft value iteration (:func:`course_lib.maxent.soft_value_iteration`,
    ``gamma = 1``, horizon ``T``) on ``R - FORBIDDEN_PENALTY * forbidden``:
    ``exp(-1e4)`` is exactly 0 in float64, so forbidden pairs get probability 0
    wherever a feasible alternative exists. For deterministic ``P`` the
    trajectory distribution is ``exp(r(tau)) 1[tau feasible] / Z`` (M5-2.1).

    Args:
        P: ``(S, A, S)`` or sparse ``(S*A, S)``; R: ``(S, A)``; horizon: ``T``;
        forbidden: ``(S, A)`` bool mask (``None``: the nominal MDP).

    Returns:
        ``pi`` of shape ``(T, S, A)``.
    """
    S, A = arrays.n_states_actions(P)
    R = arrays.check_reward(R, S, A)
    bad = _check_forbidden(forbidden, S, A)
    _, _, pi = maxent.soft_value_iteration(P, R - FORBIDDEN_PENALTY * bad, 1.0, horizon=horizon)
    return pi


# --------------------------------------------------------------------------- #
# Feature accrual history (M5-2.5)                                            #
# --------------------------------------------------------------------------- #
class _Pusher:
    """``d'[s'] = sum_{s,a} x[., s, a] P[s, a, s']`` for a batch ``x`` ``(n, S, A)``."""

    def __init__(self, P):
        self.S, self.A = arrays.n_states_actions(P)
        self.sparse = arrays.is_sparse(P)
        self.given = P  # (S, A, S) or sparse (S*A, S), for P_pi
        self.P = P if self.sparse else P.reshape(self.S * self.A, self.S)
        self.PT = P.T.tocsr() if self.sparse else None

    def __call__(self, x: np.ndarray) -> np.ndarray:
        X = x.reshape(x.shape[0], self.S * self.A)  # (n, S*A)
        if self.sparse:
            return np.asarray(self.PT @ X.T).T  # (n, S)
        return X @ self.P


def _policy_matrix(P, pi_t: np.ndarray, sparse: bool):
    """``P_pi[s, s']`` for one time step; sparse in, CSR transpose out (for ``M @ u.T``)."""
    Ppi = mdp.policy_transitions(P, pi_t)
    return Ppi.T.tocsr() if sparse else Ppi


_SPARSE_MASKS = 0.25  # below this fraction of forbidden pairs, push the complement (below)


def _accrue_masks(push: _Pusher, pi: np.ndarray, rho0: np.ndarray, masks: np.ndarray):
    """Per-step accrued mass ``(T, n)`` for general masks ``(n, S, A)``.

    Augmented state: ``u[c, s]`` = Pr(``s_t = s`` and candidate ``c`` not accrued yet).
    Candidates forbid few pairs (a state's actions, one action, a colour), so the step is
    written as "everything moves, minus what was forbidden":

        u_c[t+1] = u_c[t] P_pi[t] - sum_{(s,a) in C_c} x_c[t, s, a] P[s, a, .],

    one ``(n, S) @ (S, S)`` product and a sparse one over the forbidden pairs instead of a
    dense ``(n, S*A) @ (S*A, S)`` (3x faster on the 9x9 grid's 93 candidates). Masks that
    forbid a quarter of the pairs or more take the direct dense step.
    """
    T, n = pi.shape[0], masks.shape[0]
    S, A = push.S, push.A
    flat = masks.reshape(n, S * A)
    c, sa = np.nonzero(flat)  # the forbidden pairs, candidate by candidate
    if c.size >= _SPARSE_MASKS * flat.size:
        return _accrue_dense_masks(push, pi, rho0, masks)
    s = sa // A
    indptr = np.searchsorted(c, np.arange(n + 1))
    P = push.P  # (S*A, S), dense or CSR
    u = np.broadcast_to(rho0, (n, S)).copy()  # (n, S)
    hit = np.empty((T, n))
    for t in range(T):
        x = u[c, s] * pi[t].reshape(-1)[sa]  # x_c[t, s, a] at the forbidden pairs
        hit[t] = np.bincount(c, weights=x, minlength=n)  # accrued at step t
        X = sp.csr_matrix((x, sa, indptr), shape=(n, S * A))
        Ppi = _policy_matrix(push.given, pi[t], push.sparse)
        moved = np.asarray(Ppi @ u.T).T if push.sparse else u @ Ppi  # (n, S)
        forbidden = X @ P
        forbidden = forbidden.toarray() if sp.issparse(forbidden) else forbidden
        u = np.maximum(moved - forbidden, 0.0)  # (cancellation can leave -1e-17)
    return hit


def _accrue_dense_masks(push: _Pusher, pi: np.ndarray, rho0: np.ndarray, masks: np.ndarray):
    """:func:`_accrue_masks` for dense masks: keep the allowed mass and push it."""
    T = pi.shape[0]
    n = masks.shape[0]
    keep = ~masks  # (n, S, A)
    u = np.broadcast_to(rho0, (n, rho0.size)).copy()  # (n, S)
    hit = np.empty((T, n))
    for t in range(T):
        x = u[:, :, None] * pi[t][None]  # (n, S, A) mass taking each (s, a) now
        free = x * keep
        hit[t] = x.sum(axis=(1, 2)) - free.sum(axis=(1, 2))  # accrued at step t
        u = push(free)  # (n, S): not accrued, next state
    return hit


def _accrue_states(P, pi: np.ndarray, rho0: np.ndarray, states: np.ndarray):
    """Per-step accrued mass ``(T, n)`` for state constraints (every action of ``states[j]``)."""
    T = pi.shape[0]
    sparse = arrays.is_sparse(P)
    n = states.size
    rows = np.arange(n)
    u = np.broadcast_to(rho0, (n, rho0.size)).copy()  # (n, S)
    hit = np.empty((T, n))
    for t in range(T):
        hit[t] = u[rows, states]  # in the forbidden state now: accrued
        u[rows, states] = 0.0
        M = _policy_matrix(P, pi[t], sparse)
        u = np.asarray(M @ u.T).T if sparse else u @ M  # (n, S)
    return hit


def feature_accrual(
    P, pi, rho0, space: HypothesisSpace, which=None, *, extra_masks=None
) -> np.ndarray:
    """Feature accrual history for all candidates in one pass (M5-2.5; Scobee & Sastry Alg. 1).

    ``history[t, c] = Pr(exists t' <= t : (s_t', a_t') in C_c)`` for trajectories
    of the policy ``pi``. It is the forward pass (M1's eq. 4.5) on the MDP
    augmented with one "has accrued" flag per candidate, keeping only the
    not-yet-accrued mass ``u_c[t, s]``:

        x_c[t, s, a] = u_c[t, s] pi[t, s, a],
        accrued_c[t] = sum_{(s,a) in C_c} x_c[t, s, a],
        u_c[t+1, s'] = sum_{(s,a) not in C_c} x_c[t, s, a] P[s, a, s'].

    Feature and action candidates run as one batch of masks ``(n, S, A)``;
    state candidates use the state-to-state matrix ``P_pi[t]`` (a state
    constraint covers every action of its state), which is what makes the
    50x50 grid affordable.

    Args:
        P: ``(S, A, S)`` or sparse ``(S*A, S)``.
        pi: time-varying policy ``(T, S, A)``.
        rho0: ``(S,)``.
        space: the :class:`HypothesisSpace`.
        which: positions of the candidates to compute (default: all ``d``).
        extra_masks: optional ``(m, S, A)`` bool compound constraints, appended as
            the last ``m`` columns.

    Returns:
        ``history`` of shape ``(T, n)`` (``n = len(which) + m``), non-decreasing in ``t``;
        ``history[-1]`` is the violation mass ``m(C)`` (M5-2.3).
    """
    P = arrays.as_transitions(P)
    S, A = arrays.n_states_actions(P)
    pi = arrays.check_policy(pi, S, A, timed=True)
    rho0 = arrays.check_distribution(rho0, S)
    if (space.n_states, space.n_actions) != (S, A):
        raise ValueError(
            f"space is for S={space.n_states}, A={space.n_actions}; P has S={S}, A={A}"
        )
    which = np.arange(len(space)) if which is None else np.asarray(which, dtype=np.int64)
    kinds = np.array([space.candidates[i].kind for i in which])
    is_state = kinds == "state"
    T = pi.shape[0]
    hit = np.zeros((T, which.size))
    if is_state.any():
        states = np.array([space.candidates[i].index for i in which[is_state]])
        hit[:, is_state] = _accrue_states(P, pi, rho0, states)
    push = _Pusher(P)
    if (~is_state).any():
        hit[:, ~is_state] = _accrue_masks(push, pi, rho0, space.masks(which[~is_state]))
    if extra_masks is not None:
        extra = np.asarray(extra_masks, dtype=bool)
        if extra.ndim != 3 or extra.shape[1:] != (S, A):
            raise ValueError(f"extra_masks must have shape (m, S, A); got {extra.shape}")
        hit = np.concatenate([hit, _accrue_masks(push, pi, rho0, extra)], axis=1)
    return np.minimum(np.cumsum(hit, axis=0), 1.0)


def mask_accrual(P, pi, rho0, masks) -> np.ndarray:
    """Accrual history ``(T, n)`` of ``n`` arbitrary (compound) constraints ``masks`` ``(n, S, A)``.

    :func:`feature_accrual` without a hypothesis space (M5-2.5): column ``j`` is
    ``Pr(exists t' <= t : (s_t', a_t') in masks[j])``.
    """
    S, A = arrays.n_states_actions(P)
    masks = np.asarray(masks)
    if masks.ndim != 3 or masks.shape[1:] != (S, A):
        raise ValueError(f"masks must have shape (n, S, A) = (n, {S}, {A}); got {masks.shape}")
    return feature_accrual(P, pi, rho0, hypothesis_space(S, A), which=[], extra_masks=masks)


def violation_mass(P, pi, rho0, mask) -> float:
    """The mass ``m(C) = Pr(tau violates C)`` of one constraint ``mask`` ``(S, A)`` (M5-2.3)."""
    S, A = arrays.n_states_actions(P)
    space = hypothesis_space(S, A)
    return float(
        feature_accrual(P, pi, rho0, space, which=[], extra_masks=np.asarray(mask)[None])[-1, 0]
    )


# --------------------------------------------------------------------------- #
# Demonstrations: violations, Monte-Carlo masses, likelihood and KL           #
# --------------------------------------------------------------------------- #
def violated_by(states, actions, space: HypothesisSpace) -> np.ndarray:
    """``V[n, c]``: trajectory ``n`` visits a pair of ``C_c`` at some step; ``(N, d)`` bool."""
    states, actions = arrays.check_trajectories(states, actions, space.n_states, space.n_actions)
    N = states.shape[0]
    S, A, k = space.n_states, space.n_actions, space.n_features
    rows = np.repeat(np.arange(N), states.shape[1])
    v_feat = space.features[states, actions].any(axis=1)  # (N, k)
    v_state = np.zeros((N, S), dtype=bool)
    v_state[rows, states.ravel()] = True
    v_act = np.zeros((N, A), dtype=bool)
    scoped = space.action_scope[states].ravel()
    v_act[rows[scoped], actions.ravel()[scoped]] = True
    out = np.concatenate([v_feat, v_state, v_act], axis=1)
    assert out.shape[1] == k + S + A
    return out


def monte_carlo_mass(P, pi, rho0, space: HypothesisSpace, n_samples: int, rng: np.random.Generator):
    """Monte-Carlo estimate of the violation masses ``m(C_c)`` and their standard errors.

    Samples ``n_samples`` trajectories of ``pi`` (:func:`course_lib.mdp.sample_trajectories`)
    and averages :func:`violated_by`.

    Returns:
        ``(mass, stderr)``, both ``(d,)``; ``stderr = sqrt(m (1 - m) / n)``.
    """
    states, actions = mdp.sample_trajectories(P, pi, rho0, int(n_samples), pi.shape[0], rng)
    v = violated_by(states, actions, space).mean(axis=0)
    return v, np.sqrt(v * (1 - v) / int(n_samples))


def trajectory_log_likelihood(P, pi, rho0, states, actions) -> np.ndarray:
    """Log-likelihood of each trajectory under the policy ``pi[t, s, a]``.

    ``log p(tau) = log rho0(s_0) + sum_t log pi[t, s_t, a_t]
    + sum_{t<T-1} log P(s_{t+1} | s_t, a_t)``.

    Returns ``(N,)``; ``-inf`` for trajectories the model cannot produce.
    """
    S, A = arrays.n_states_actions(P)
    states, actions = arrays.check_trajectories(states, actions, S, A)
    pi = arrays.check_policy(pi, S, A, timed=True)
    N, T = states.shape
    if pi.shape[0] != T:
        raise ValueError(f"pi has {pi.shape[0]} steps but the trajectories have {T}")
    with np.errstate(divide="ignore"):
        ll = np.log(np.asarray(rho0, dtype=np.float64)[states[:, 0]])
        ll = ll + np.log(pi[np.arange(T)[None, :], states, actions]).sum(axis=1)
        if T > 1:
            s, a, s2 = states[:, :-1].ravel(), actions[:, :-1].ravel(), states[:, 1:].ravel()
            if arrays.is_sparse(P):
                p = np.asarray(P[s * A + a, s2]).ravel()
            else:
                p = P[s, a, s2]
            ll = ll + np.log(p).reshape(N, T - 1).sum(axis=1)
    return ll


def trajectory_kl(P, pi, rho0, states, actions) -> float:
    """``D_KL(P_D || P_model) = sum_tau P_D(tau) log(P_D(tau) / p(tau))`` (M5-2.6).

    ``P_D`` is the empirical distribution of the demonstrations (repeated
    trajectories counted), ``p`` the model of ``pi``. Returns ``inf`` if a
    demonstration is impossible under the model.
    """
    states = np.asarray(states)
    actions = np.asarray(actions)
    ll = trajectory_log_likelihood(P, pi, rho0, states, actions)
    _, counts = np.unique(np.concatenate([states, actions], axis=1), axis=0, return_counts=True)
    p_D = counts / counts.sum()
    return float((p_D * np.log(p_D)).sum() - ll.mean())


# --------------------------------------------------------------------------- #
# Greedy iterative constraint inference (M5-2.7)                              #
# --------------------------------------------------------------------------- #
@dataclass(frozen=True, eq=False)
class GreedyResult:
    """Output of :func:`greedy_constraint_inference`.

    Attributes:
        constraints: the chosen constraints, in the order they were added.
        masses: ``(n,)``, the mass each removed from the model it was added to.
        kl: ``(n + 1,)``, ``D_KL(P_D || P_model)`` before any constraint, then after each.
        forbidden: ``(S, A)`` bool, the union of the chosen constraints.
        pi: ``(T, S, A)``, the final constrained MaxEnt policy.
        stopped: why the loop ended: ``"kl_threshold"``, ``"kl_target"``,
            ``"no_candidates"`` or ``"max_constraints"``.
        rejected: the candidate examined last and not added (``None`` if none).
        rejected_kl: the KL the model would have had with ``rejected`` added.
    """

    constraints: tuple[Constraint, ...]
    masses: np.ndarray
    kl: np.ndarray
    forbidden: np.ndarray
    pi: np.ndarray
    stopped: str
    rejected: Constraint | None = None
    rejected_kl: float = float("nan")


def _best_candidate(P, pi, rho0, space, eligible, prune: bool, batch: int = 64):
    """``(j, m)``: position in ``eligible`` of the candidate of largest violation mass, its mass.

    With ``prune``, the union bound ``m(C) <= sum_{(s,a) in C} D[s, a]``
    (``D`` the expected visit counts, one forward pass) ranks the candidates;
    exact masses are computed in batches, largest bound first, until no
    remaining bound reaches the best exact mass. Same answer, far fewer
    accruals when a few candidates carry the mass (the 50x50 grid).
    Ties go to the earliest candidate in ``space`` order either way.
    """
    if not prune:
        m = feature_accrual(P, pi, rho0, space, eligible)[-1]
        j = int(np.argmax(m))
        return j, float(m[j])
    D = maxent.state_action_visitation(P, pi, rho0, 1.0, horizon=pi.shape[0])  # (S, A)
    cand = [space.candidates[i] for i in eligible]
    bound = np.array(
        [
            D[c.index].sum()
            if c.kind == "state"
            else D[:, c.index] @ space.action_scope
            if c.kind == "action"
            else D[space.features[:, :, c.index]].sum()
            for c in cand
        ]
    )
    order = np.argsort(-bound, kind="stable")
    exact = np.full(eligible.size, -1.0)
    best = -1.0
    for start in range(0, order.size, batch):
        chunk = order[start : start + batch]
        if bound[chunk[0]] < best:
            break
        exact[chunk] = feature_accrual(P, pi, rho0, space, eligible[chunk])[-1]
        best = exact.max()
    j = int(np.argmax(exact))  # first maximum in eligible (space) order
    return j, float(exact[j])


def greedy_constraint_inference(
    P,
    R,
    rho0,
    horizon: int,
    space: HypothesisSpace,
    states,
    actions,
    *,
    kl_threshold: float = 0.05,
    kl_target=None,
    max_constraints: int | None = None,
    prune: bool = True,
) -> GreedyResult:
    """Greedy iterative constraint inference (M5-2.7; Scobee & Sastry 2020, section 4).

    Start with no constraint. Repeat:

    1. keep the candidates that no demonstration violates (M5-2.4);
    2. compute their violation masses under the current constrained MaxEnt
       model (:func:`feature_accrual` of :func:`maxent_policy`) and take the
       largest: the one covering the most still-uncovered probability mass;
    3. recompute the model with its pairs removed and the KL
       ``D_KL(P_D || P_model)`` (M5-2.6);
    4. if the KL fell by less than ``kl_threshold``, stop *without* it;
       otherwise keep it, and stop if the KL is ``<= kl_target``.

    Args:
        P, R, rho0, horizon: the nominal MDP (``gamma = 1``, ``T = horizon``).
        space: the candidates.
        states, actions: demonstrations ``(N, T)``.
        kl_threshold: the smallest KL decrease worth a constraint (nats). Not
            the paper's rule (see the module notes): a candidate whose gain
            ``-log(1 - m)`` is below it is rejected and the search stops, so
            true constraints of mass below ``1 - exp(-kl_threshold)`` (4.9%
            at the default 0.05) are missed silently, while a smaller value
            admits more allowed cells that the demonstrations happen not to
            visit (false positives, more of them the fewer demonstrations).
            ``GreedyResult.rejected`` and ``rejected_kl`` say what was turned
            down. ``0`` disables the test.
        kl_target: optional absolute KL at which to stop, after adding the
            constraint that reaches it. The paper's rule (Scobee & Sastry:
            add constraints until ``D_KL <= epsilon``) is
            ``kl_threshold=0, kl_target=epsilon``.
        max_constraints: optional cap on the number of constraints.
        prune: skip exact accruals of candidates whose union bound
            (expected visits of their pairs) is below the best exact mass
            (:func:`_best_candidate`); exact, only faster.

    Returns:
        :class:`GreedyResult`.
    """
    P = arrays.as_transitions(P)
    S, A = arrays.n_states_actions(P)
    states, actions = arrays.check_trajectories(states, actions, S, A)
    if states.shape[1] != horizon:
        raise ValueError(f"demonstrations have {states.shape[1]} steps but horizon={horizon}")
    if not kl_threshold >= 0:
        raise ValueError(f"kl_threshold must be >= 0; got {kl_threshold}")
    eligible = np.flatnonzero(~violated_by(states, actions, space).any(axis=0))  # M5-2.4
    forbidden = np.zeros((S, A), dtype=bool)
    pi = maxent_policy(P, R, horizon, forbidden)
    kls = [trajectory_kl(P, pi, rho0, states, actions)]
    chosen: list[Constraint] = []
    masses: list[float] = []
    stopped, rejected, rejected_kl = "no_candidates", None, float("nan")
    cap = len(space) if max_constraints is None else int(max_constraints)
    if kl_target is not None and kls[0] <= kl_target:
        eligible, stopped = eligible[:0], "kl_target"
    while eligible.size:
        if len(chosen) >= cap:
            stopped = "max_constraints"
            break
        j, m = _best_candidate(P, pi, rho0, space, eligible, prune)
        if m <= 0.0:
            break
        c = space.candidates[eligible[j]]
        new_forbidden = forbidden | space.mask(c)
        new_pi = maxent_policy(P, R, horizon, new_forbidden)
        new_kl = trajectory_kl(P, new_pi, rho0, states, actions)
        if kls[-1] - new_kl < kl_threshold:
            stopped, rejected, rejected_kl = "kl_threshold", c, new_kl
            break
        chosen.append(c)
        masses.append(m)
        kls.append(new_kl)
        forbidden, pi = new_forbidden, new_pi
        eligible = np.delete(eligible, j)
        if kl_target is not None and new_kl <= kl_target:
            stopped = "kl_target"
            break
    return GreedyResult(
        tuple(chosen),
        np.array(masses),
        np.array(kls),
        forbidden,
        pi,
        stopped,
        rejected,
        rejected_kl,
    )
