"""The kit's array convention, written once, and the checks that enforce it.

Every function in ``course_lib`` (and every exercise of the assignments) uses
these shapes and names; all arrays are ``float64`` unless they hold indices.

==================  ==================  ===============================================
name                shape               meaning
==================  ==================  ===============================================
``P``               ``(S, A, S)``       ``P[s, a, s'] = Pr(s' | s, a)``; rows sum to one.
``P`` (sparse)      ``(S*A, S)``        ``scipy.sparse`` matrix, row ``s*A + a``.
``R``               ``(S, A)``          reward ``R[s, a]``; a state reward ``(S,)`` is
                                        broadcast to all actions.
``phi``             ``(S, A, K)``       features ``phi[s, a, k]``; reward ``R = phi @ theta``.
``pi``              ``(S, A)``          stochastic policy, ``pi[s, a] = Pr(a | s)``.
``pi`` (timed)      ``(T, S, A)``       time-varying policy, time axis first.
``V``, ``Q``        ``(S,)``, ``(S, A)``  values; finite horizon: ``V[t, s]``, ``Q[t, s, a]``.
``x``               ``(S, A)``          discounted occupancy
                                        ``x[s, a] = sum_t gamma^t Pr(s_t=s, a_t=a)``;
                                        it sums to ``1 / (1 - gamma)``.  Where a
                                        normalised ``(1 - gamma) x`` is used, we say so.
``rho0``            ``(S,)``            initial state distribution.
``states``          ``(N, T)`` int      ``N`` trajectories of ``T`` steps ...
``actions``         ``(N, T)`` int      ... with ``actions[n, t]`` taken in ``states[n, t]``.
==================  ==================  ===============================================

Terminal states are absorbing (``P[s, a, s] = 1``) with zero reward unless a
module says otherwise.

The ``check_*`` functions raise ``ValueError`` with a message that names the
argument, the expected and the actual shape, or the offending row.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

__all__ = [
    "as_transitions",
    "check_distribution",
    "check_features",
    "check_gamma",
    "check_policy",
    "check_reward",
    "check_trajectories",
    "freeze",
    "is_sparse",
    "n_states_actions",
]

ATOL = 1e-8  # tolerance for "sums to one"


def is_sparse(P) -> bool:
    """True if ``P`` is a ``scipy.sparse`` matrix or array."""
    return sp.issparse(P)


def n_states_actions(P) -> tuple[int, int]:
    """Return ``(S, A)`` for a dense ``(S, A, S)`` or sparse ``(S*A, S)`` ``P``."""
    if is_sparse(P):
        rows, S = P.shape
        if S == 0 or rows % S:
            raise ValueError(
                f"sparse P must have shape (S*A, S); got {P.shape}, and {rows} is not a "
                f"multiple of S={S}"
            )
        return S, rows // S
    P = np.asarray(P)
    if P.ndim != 3 or P.shape[0] != P.shape[2]:
        raise ValueError(f"P must have shape (S, A, S) (or be sparse (S*A, S)); got {P.shape}")
    return P.shape[0], P.shape[1]


def as_transitions(P, *, atol: float = ATOL):
    """Validate ``P`` and return it as float64 (dense ndarray or CSR matrix).

    Checks the shape, that entries are non-negative and that every row
    ``P[s, a, :]`` sums to one; the error names the first bad ``(s, a)``.
    The input is never modified (a copy is made when a conversion is needed).
    """
    S, A = n_states_actions(P)
    if is_sparse(P):
        P = sp.csr_matrix(P, dtype=np.float64)
        if P.nnz and P.data.min() < 0:
            raise ValueError("P has negative entries: transition probabilities must be >= 0")
        sums = np.asarray(P.sum(axis=1)).ravel()
    else:
        P = np.asarray(P, dtype=np.float64)
        if not np.all(np.isfinite(P)):
            raise ValueError("P contains NaN or inf")
        if (P < 0).any():
            s, a, t = np.argwhere(P < 0)[0]
            raise ValueError(f"P[{s}, {a}, {t}] = {P[s, a, t]:.3g} < 0: probabilities must be >= 0")
        sums = P.sum(axis=2).ravel()
    bad = np.flatnonzero(np.abs(sums - 1.0) > atol)
    if bad.size:
        s, a = divmod(int(bad[0]), A)
        raise ValueError(
            f"P[{s}, {a}, :] sums to {sums[bad[0]]:.6g}, not 1 ({bad.size} of {S * A} rows are "
            "not probability distributions)"
        )
    return P


def _number_for_array(x) -> str:
    """A hint for a shape error whose culprit is a plain number (a stale positional call)."""
    if np.ndim(x) != 0:
        return ""
    return " (a number was passed where an array goes: check the argument order)"


def check_reward(R, S: int, A: int, name: str = "R") -> np.ndarray:
    """Return ``R`` as a float64 ``(S, A)`` array; a state reward ``(S,)`` is broadcast."""
    R = np.asarray(R, dtype=np.float64)
    if R.shape == (S,):
        R = np.repeat(R[:, None], A, axis=1)
    if R.shape != (S, A):
        raise ValueError(
            f"{name} must have shape (S, A) = ({S}, {A}) or (S,) = ({S},); got {R.shape}"
            + _number_for_array(R)
        )
    if not np.all(np.isfinite(R)):
        raise ValueError(f"{name} contains NaN or inf")
    return R


def check_gamma(gamma: float, *, allow_one: bool = False) -> float:
    """Return ``gamma`` as a float after checking ``0 <= gamma < 1`` (or ``<= 1``).

    An array in ``gamma``'s place is named as such: a function that takes both
    ``rho0`` and ``gamma`` takes ``rho0`` first (docs/conventions.md), and a call
    written in the other order passes an array here.
    """
    bound = "[0, 1]" if allow_one else "[0, 1) (an infinite-horizon discount)"
    if np.ndim(gamma) != 0:
        raise ValueError(
            f"gamma must be a number in {bound}; got an array of shape {np.shape(gamma)}: "
            "check the argument order (rho0 comes before gamma)"
        )
    gamma = float(gamma)
    upper_ok = gamma <= 1.0 if allow_one else gamma < 1.0
    if not (gamma >= 0.0 and upper_ok):
        raise ValueError(f"gamma must lie in {bound}; got {gamma}")
    return gamma


def check_distribution(p, S: int, name: str = "rho0", *, atol: float = ATOL) -> np.ndarray:
    """Return ``p`` as a float64 ``(S,)`` probability vector, or raise naming the problem."""
    p = np.asarray(p, dtype=np.float64)
    if p.shape != (S,):
        raise ValueError(
            f"{name} must have shape (S,) = ({S},); got {p.shape}" + _number_for_array(p)
        )
    if (p < -atol).any():
        raise ValueError(f"{name} has negative entries (min {p.min():.3g})")
    if abs(p.sum() - 1.0) > atol:
        raise ValueError(f"{name} sums to {p.sum():.6g}, not 1")
    return p


def check_policy(pi, S: int, A: int, *, timed: bool | None = None, atol: float = 1e-6):
    """Return ``pi`` as float64 ``(S, A)`` (or ``(T, S, A)`` if ``timed``), rows summing to one.

    ``timed=None`` accepts both layouts.
    """
    pi = np.asarray(pi, dtype=np.float64)
    ok_shapes = {False: pi.ndim == 2, True: pi.ndim == 3, None: pi.ndim in (2, 3)}[timed]
    if not ok_shapes or pi.shape[-2:] != (S, A):
        want = {False: "(S, A)", True: "(T, S, A)", None: "(S, A) or (T, S, A)"}[timed]
        raise ValueError(
            f"pi must have shape {want} with S={S}, A={A}; got {pi.shape}" + _number_for_array(pi)
        )
    if (pi < -atol).any():
        raise ValueError(f"pi has negative entries (min {pi.min():.3g})")
    sums = pi.sum(axis=-1)
    bad = np.argwhere(np.abs(sums - 1.0) > atol)
    if bad.size:
        where = ", ".join(str(int(i)) for i in bad[0])
        raise ValueError(
            f"pi[{where}, :] sums to {sums[tuple(bad[0])]:.6g}, not 1: each row of pi must be a "
            "distribution over actions"
        )
    return pi


def check_features(phi, S: int, A: int) -> np.ndarray:
    """Return ``phi`` as float64 ``(S, A, K)``; state features ``(S, K)`` are broadcast."""
    phi = np.asarray(phi, dtype=np.float64)
    if phi.ndim == 2 and phi.shape[0] == S:
        phi = np.repeat(phi[:, None, :], A, axis=1)
    if phi.ndim != 3 or phi.shape[:2] != (S, A):
        raise ValueError(
            f"phi must have shape (S, A, K) = ({S}, {A}, K) or (S, K); got {phi.shape}"
        )
    return phi


def check_trajectories(states, actions, S: int, A: int) -> tuple[np.ndarray, np.ndarray]:
    """Return ``states, actions`` as int arrays of equal shape ``(N, T)`` with valid indices."""
    states = np.asarray(states)
    actions = np.asarray(actions)
    if states.ndim == 1:
        states, actions = states[None], actions[None]
    if states.shape != actions.shape or states.ndim != 2:
        raise ValueError(
            f"states and actions must both have shape (N, T); got {states.shape} and "
            f"{actions.shape}"
        )
    for name, arr, n in (("states", states, S), ("actions", actions, A)):
        if not np.issubdtype(arr.dtype, np.integer):
            raise ValueError(f"{name} must be an integer array; got dtype {arr.dtype}")
        if arr.size and (arr.min() < 0 or arr.max() >= n):
            raise ValueError(
                f"{name} must lie in [0, {n}); got values in [{arr.min()}, {arr.max()}]"
            )
    return states.astype(np.int64), actions.astype(np.int64)


def freeze(instance, **fields) -> None:
    """Set ``fields`` on a frozen dataclass ``instance``, numpy arrays as read-only views.

    The one place where the library's frozen dataclasses store their validated
    fields (in ``__post_init__``): every ``numpy.ndarray`` value, also inside a
    tuple, is stored as a read-only *view*, so the instance cannot be changed
    through its attributes and the caller's own array keeps its flags; other
    values are stored as given.
    """

    def readonly(value):
        if isinstance(value, np.ndarray):
            view = value.view()
            view.flags.writeable = False
            return view
        if isinstance(value, tuple):
            return tuple(readonly(v) for v in value)
        return value

    for key, value in fields.items():
        object.__setattr__(instance, key, readonly(value))
