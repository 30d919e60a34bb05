"""Safe exploration with a control barrier function (CBF) safety filter (lecture M4, section 4).

A control-affine system ``x_dot = f(x) + g(x) u`` and a safe set
``{x : h(x) >= 0}`` given by a differentiable barrier ``h``. If every applied
input satisfies the CBF condition

    grad h(x) . (f(x) + g(x) u) >= -alpha h(x),   alpha > 0,               (M4a-4.2)

then ``d/dt h(x(t)) >= -alpha h(x(t))``, so ``h(x(t)) >= h(x(0)) exp(-alpha t) >= 0``:
the safe set is forward invariant (Ames et al. 2017/2019). A *safety filter*
keeps a nominal controller's input ``u_ref`` whenever it satisfies (M4a-4.2) and
otherwise changes it as little as possible, by a quadratic program

    u* = argmin_u ||u - u_ref||^2  s.t.  (M4a-4.2) for every j,  u_min <= u <= u_max. (M4a-4.3)

With one barrier and no input box, (M4a-4.3) is the Euclidean projection onto a
half-space ``{u : a . u >= b}`` and has a closed form (M4a-4.4). The default
dynamics is the single integrator ``x_dot = u`` (``f = 0``, ``g = I``).

Shapes: state ``x`` ``(n,)``, input ``u`` ``(p,)``, barrier values ``h`` ``(m,)``
for ``m`` barriers, their gradients ``grad_h`` ``(m, n)``, drift ``f`` ``(n,)``,
input matrix ``g`` ``(n, p)``; trajectories ``X[t]`` ``(T + 1, n)``, inputs
``U[t]`` ``(T, p)``, barrier values ``H[t]`` ``(T + 1, m)``.

Lecture equations (M4 constraints notebook, section 4):

* barriers for obstacles and walls (M4a-4.1) ``h(x) = ||x - c||^2 - r^2``, ``h(x) = n . x - b``
* CBF condition                    (M4a-4.2) ``grad h . (f + g u) >= -alpha h``
* safety-filter QP                 (M4a-4.3) ``min ||u - u_ref||^2  s.t. (M4a-4.2), box``
* closed form, one barrier         (M4a-4.4) ``u = u_ref + max(0, b - a.u_ref) a / ||a||^2``
* Euler invariance                 (M4a-4.5) ``h(x + dt u) >= (1 - alpha dt) h(x)`` for convex ``h``

References:
    Ames, A. D., Xu, X., Grizzle, J. W. and Tabuada, P. (2017). Control barrier
    function based quadratic programs for safety critical systems. *IEEE TAC* 62(8).
    Ames, A. D. et al. (2019). Control barrier functions: theory and applications.
    *European Control Conference* (the filter (M4a-4.3) and forward invariance).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import cvxpy as cp
import numpy as np

__all__ = [
    "CBFInfeasibleError",
    "Rollout",
    "cbf_constraints",
    "cbf_filter",
    "circle_barrier",
    "combine_barriers",
    "go_to_goal",
    "halfspace_barrier",
    "project_halfspace",
    "rollout",
]

FEAS_TOL = 1e-9  # an input "satisfies" (M4a-4.2) when a . u >= b - FEAS_TOL (1 + |b|)


class CBFInfeasibleError(ValueError):
    """No input satisfies all CBF conditions (M4a-4.2) and the input box at this state."""


# --------------------------------------------------------------------------- #
# Barriers (M4a-4.1)                                                              #
# --------------------------------------------------------------------------- #
def circle_barrier(x, centers, radii) -> tuple[np.ndarray, np.ndarray]:
    """Barriers ``h_j(x) = ||x - c_j||^2 - r_j^2`` of circular obstacles, and gradients (M4a-4.1).

    Args:
        x: state ``(n,)`` (a position).
        centers: ``(m, n)`` obstacle centres (one centre ``(n,)`` is accepted).
        radii: ``(m,)`` radii (a scalar is broadcast).

    Returns:
        ``(h, grad_h)`` of shapes ``(m,)`` and ``(m, n)``; ``h >= 0`` outside the obstacles.
    """
    x = _vector(x, "x")
    centers = np.atleast_2d(np.asarray(centers, dtype=np.float64))
    if centers.shape[1] != x.size:
        raise ValueError(f"centers must have shape (m, n) = (m, {x.size}); got {centers.shape}")
    radii = np.broadcast_to(np.asarray(radii, dtype=np.float64), (centers.shape[0],))
    diff = x - centers  # (m, n)
    return (diff**2).sum(axis=1) - radii**2, 2.0 * diff


def halfspace_barrier(x, normals, offsets) -> tuple[np.ndarray, np.ndarray]:
    """Barriers ``h_j(x) = normals[j] . x - offsets[j]`` of straight walls (M4a-4.1).

    The safe side of wall ``j`` is where ``normals[j]`` points.

    Args:
        x: state ``(n,)``.
        normals: ``(m, n)``.
        offsets: ``(m,)``.

    Returns:
        ``(h, grad_h)`` of shapes ``(m,)`` and ``(m, n)``.
    """
    x = _vector(x, "x")
    normals = np.atleast_2d(np.asarray(normals, dtype=np.float64))
    if normals.shape[1] != x.size:
        raise ValueError(f"normals must have shape (m, n) = (m, {x.size}); got {normals.shape}")
    offsets = np.broadcast_to(np.asarray(offsets, dtype=np.float64), (normals.shape[0],))
    return normals @ x - offsets, normals.copy()


def combine_barriers(*barriers: Callable) -> Callable:
    """One barrier function ``x -> (h, grad_h)`` stacking several (e.g. obstacles and walls)."""

    def barrier(x):
        parts = [b(x) for b in barriers]
        return np.concatenate([h for h, _ in parts]), np.concatenate([g for _, g in parts])

    return barrier


# --------------------------------------------------------------------------- #
# The CBF condition and the filter                                            #
# --------------------------------------------------------------------------- #
def _vector(v, name: str) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    if v.ndim != 1:
        raise ValueError(f"{name} must be a vector of shape (n,); got {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{name} contains NaN or inf")
    return v


def cbf_constraints(
    h, grad_h, alpha: float, f=None, g=None, margin: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """The CBF conditions (M4a-4.2) as linear inequalities ``a @ u >= b`` in the input.

    ``a = grad_h @ g`` ``(m, p)`` and ``b = -alpha h - grad_h @ f + margin`` ``(m,)``.
    A ``margin > 0`` asks for more than (M4a-4.2), e.g. ``L sigma(x, u)`` for a model
    error bounded by ``sigma`` (the lecture's robust variant).

    Args:
        h: barrier values ``(m,)`` (a scalar for one barrier).
        grad_h: gradients ``(m, n)`` (``(n,)`` for one barrier).
        alpha: class-K gain ``> 0``.
        f: drift ``(n,)``; default 0 (single integrator).
        g: input matrix ``(n, p)``; default the identity (single integrator).
        margin: extra safety margin ``>= 0`` added to the right-hand side.

    Returns:
        ``(a, b)``.
    """
    h = np.atleast_1d(np.asarray(h, dtype=np.float64))
    grad_h = np.atleast_2d(np.asarray(grad_h, dtype=np.float64))
    if h.ndim != 1 or grad_h.shape[0] != h.size:
        raise ValueError(
            f"h must have shape (m,) and grad_h (m, n) with the same m; got "
            f"{h.shape} and {grad_h.shape}"
        )
    if not (np.all(np.isfinite(h)) and np.all(np.isfinite(grad_h))):
        raise ValueError("h or grad_h contains NaN or inf")
    alpha = float(alpha)
    if not alpha > 0:
        raise ValueError(f"alpha must be > 0 (the decay rate allowed for h); got {alpha}")
    n = grad_h.shape[1]
    f = np.zeros(n) if f is None else _vector(f, "f")
    g = np.eye(n) if g is None else np.asarray(g, dtype=np.float64)
    if f.shape != (n,) or g.ndim != 2 or g.shape[0] != n:
        raise ValueError(
            f"f must have shape (n,) = ({n},) and g (n, p) = ({n}, p); got {f.shape} and {g.shape}"
        )
    return grad_h @ g, -alpha * h - grad_h @ f + float(margin)


def project_halfspace(u_ref, h, grad_h, alpha: float, f=None, g=None) -> np.ndarray:
    """The closed-form filter (M4a-4.4) for one barrier: projection onto ``{u : a . u >= b}``.

    ``u = u_ref + max(0, b - a . u_ref) a / ||a||^2`` with ``a, b`` from (M4a-4.2)
    (:func:`cbf_constraints`). Equals the QP (M4a-4.3) for one barrier without box.

    Args:
        u_ref: nominal input ``(p,)``.
        h: barrier value (scalar or ``(1,)``); grad_h: ``(n,)`` or ``(1, n)``.
        alpha, f, g: as in :func:`cbf_constraints`.

    Returns:
        ``u`` of shape ``(p,)``.

    Raises:
        CBFInfeasibleError: ``a = 0`` (the input cannot change ``h``) and ``b > 0``.
    """
    u_ref = _vector(u_ref, "u_ref")
    a, b = cbf_constraints(h, grad_h, alpha, f, g)
    if a.shape != (1, u_ref.size):
        raise ValueError(
            f"project_halfspace handles one barrier: a = grad_h @ g must be "
            f"(1, p) = (1, {u_ref.size}); got {a.shape} (use cbf_filter)"
        )
    a, b = a[0], b[0]
    gap = b - a @ u_ref  # > 0: u_ref violates (M4a-4.2)
    if gap <= 0:
        return u_ref.copy()
    norm2 = a @ a
    if norm2 <= 1e-300:
        raise CBFInfeasibleError(
            f"no input satisfies the CBF condition: grad_h . g = 0 (the "
            f"input cannot change h here) but -alpha h - grad_h . f = {b:.3g} "
            "> 0"
        )
    return u_ref + gap / norm2 * a


@lru_cache(maxsize=32)
def _qp(p: int, m: int, box: bool):
    """A parametrised cvxpy problem (M4a-4.3), built once per shape (DPP: re-solved fast)."""
    u = cp.Variable(p)
    u_ref, a, b = cp.Parameter(p), cp.Parameter((m, p)), cp.Parameter(m)
    constraints = [a @ u >= b]
    lo = hi = None
    if box:
        lo, hi = cp.Parameter(p), cp.Parameter(p)
        constraints += [u >= lo, u <= hi]
    problem = cp.Problem(cp.Minimize(cp.sum_squares(u - u_ref)), constraints)
    return problem, u, u_ref, a, b, lo, hi


def cbf_filter(
    u_ref,
    h,
    grad_h,
    alpha: float,
    *,
    f=None,
    g=None,
    u_min=None,
    u_max=None,
    margin: float = 0.0,
    solver: str = "CLARABEL",
) -> np.ndarray:
    """The CBF safety filter (M4a-4.3): the input closest to ``u_ref`` keeping every ``h_j >= 0``.

    ``min_u ||u - u_ref||^2  s.t.  grad_h[j] . (f + g u) >= -alpha h[j]`` for all ``j``,
    and ``u_min <= u <= u_max`` if given. When ``u_ref`` already satisfies all of
    them it is returned unchanged (exactly, without calling the solver).

    Args:
        u_ref: nominal input ``(p,)``.
        h: barrier values ``(m,)``.
        grad_h: gradients ``(m, n)``.
        alpha: class-K gain ``> 0``.
        f, g: dynamics ``x_dot = f + g u`` at the current state; default single integrator.
        u_min, u_max: optional input box ``(p,)`` (scalars are broadcast).
        margin: extra margin on the right-hand side of (M4a-4.2) (:func:`cbf_constraints`).
        solver: a cvxpy QP solver (``"CLARABEL"``, ``"OSQP"``, ...), or ``"enumerate"``:
            an exact numpy solution by enumerating the ``2^m`` active sets (a few
            barriers, no input box; fast inside long rollouts).

    Returns:
        ``u`` of shape ``(p,)``.

    Raises:
        CBFInfeasibleError: the conditions and the box have no common input (the
            message gives the state of each barrier).
    """
    u_ref = _vector(u_ref, "u_ref")
    a, b = cbf_constraints(h, grad_h, alpha, f, g, margin)
    p, m = u_ref.size, b.size
    if a.shape[1] != p:
        raise ValueError(f"grad_h @ g has {a.shape[1]} columns but u_ref has p = {p} entries")
    box = u_min is not None or u_max is not None
    lo = np.broadcast_to(-np.inf if u_min is None else np.asarray(u_min, float), (p,))
    hi = np.broadcast_to(np.inf if u_max is None else np.asarray(u_max, float), (p,))
    if box and (lo > hi).any():
        raise ValueError(f"u_min must be <= u_max; got u_min={lo}, u_max={hi}")
    if box and solver == "enumerate":
        raise ValueError('solver="enumerate" handles no input box; use a cvxpy solver')
    if (
        (a @ u_ref >= b - FEAS_TOL * (1 + np.abs(b))).all()
        and (lo <= u_ref).all()
        and (u_ref <= hi).all()
    ):
        return u_ref.copy()  # already safe: the filter does nothing
    if solver == "enumerate":
        return _enumerate_active_sets(u_ref, a, b, h)
    problem, u, u_ref_par, a_par, b_par, lo_par, hi_par = _qp(p, m, box)
    u_ref_par.value, a_par.value, b_par.value = u_ref, a, b
    if box:
        lo_par.value, hi_par.value = np.maximum(lo, -1e12), np.minimum(hi, 1e12)
    problem.solve(solver=solver)
    if problem.status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE) or u.value is None:
        rows = "; ".join(
            f"barrier {j}: h = {np.atleast_1d(h)[j]:.3g}, needs a.u >= {b[j]:.3g} "
            f"with a = {np.round(a[j], 3)}"
            for j in range(m)
        )
        where = " and the input box" if box else ""
        raise CBFInfeasibleError(
            f"the CBF safety-filter QP is infeasible: no input satisfies "
            f"all CBF conditions{where} ({rows})"
        )
    return _polish(np.asarray(u.value, dtype=np.float64), u_ref, a, b, lo, hi)


def _enumerate_active_sets(u_ref, a, b, h, max_barriers: int = 10) -> np.ndarray:
    """Exact solution of (M4a-4.3) without box: the closest of the projections onto active sets."""
    from itertools import combinations

    m = b.size
    if m > max_barriers:
        raise ValueError(f'solver="enumerate" is for at most {max_barriers} barriers; got {m}')
    best, best_d = None, np.inf
    for r in range(1, m + 1):
        for active in combinations(range(m), r):
            A_E = a[list(active)]  # (r, p)
            G = A_E @ A_E.T
            if np.linalg.matrix_rank(G) < r:
                continue
            u = u_ref + A_E.T @ np.linalg.solve(G, b[list(active)] - A_E @ u_ref)
            d = np.sum((u - u_ref) ** 2)
            if d < best_d and (a @ u >= b - FEAS_TOL * (1 + np.abs(b))).all():
                best, best_d = u, d
    if best is None:
        raise CBFInfeasibleError(
            f"the CBF safety-filter QP is infeasible: no input satisfies all "
            f"CBF conditions (h = {np.round(np.atleast_1d(h), 3)})"
        )
    return best


def _polish(u, u_ref, a, b, lo, hi, tol: float = 1e-6) -> np.ndarray:
    """Refine a solver's QP solution to machine precision on its active set.

    The constraints (nearly) active at ``u`` (CBF rows with ``a u - b <= tol``, box
    coordinates at a bound) are imposed as equalities and the projection of
    ``u_ref`` onto them is solved exactly; a CBF row with a negative multiplier
    is dropped, a violated one added, and the projection repeated (a few steps
    of an active-set method). The result is kept only if it passes the KKT conditions of (M4a-4.3)
    (feasible, multipliers >= 0), so it is optimal; otherwise the solver's ``u``
    is returned.
    """
    active = np.flatnonzero(a @ u - b <= tol * (1 + np.abs(b)))
    at_lo, at_hi = u <= lo + tol, u >= hi - tol
    fixed = at_lo | at_hi
    free = ~fixed
    for _ in range(2 * b.size + 2):
        polished = np.where(at_lo, lo, np.where(at_hi, hi, u_ref))  # (p,)
        lam = np.zeros(active.size)
        if active.size and free.any():
            A_E = a[active][:, free]  # (|E|, |F|)
            rhs = b[active] - a[active][:, fixed] @ polished[fixed]
            lam = np.linalg.lstsq(A_E @ A_E.T, rhs - A_E @ u_ref[free], rcond=None)[0]
            polished[free] = u_ref[free] + A_E.T @ lam
        elif active.size:
            return u  # every coordinate at a bound: keep the solver's answer
        if lam.size and lam.min() < -1e-10:
            active = np.delete(active, int(lam.argmin()))
            continue
        violation = b - a @ polished - FEAS_TOL * (1 + np.abs(b))  # (m,)
        violation[active] = -np.inf
        if violation.max() > 0:
            active = np.append(active, int(violation.argmax()))
            continue
        residual = polished - u_ref - a[active].T @ lam  # (p,): box multipliers mu_lo - mu_hi
        kkt = (
            np.allclose(residual[free], 0.0, atol=1e-9)
            and np.all(residual[at_lo] >= -1e-9)
            and np.all(residual[at_hi] <= 1e-9)
        )
        feasible = (
            (a @ polished >= b - FEAS_TOL * (1 + np.abs(b))).all()
            and (polished >= lo).all()
            and (polished <= hi).all()
        )
        return polished if kkt and feasible else u
    return u


# --------------------------------------------------------------------------- #
# Rollouts                                                                    #
# --------------------------------------------------------------------------- #
@dataclass(frozen=True, eq=False)
class Rollout:
    """An Euler rollout of the single integrator.

    Attributes:
        X: states ``(T + 1, n)``.
        U: applied inputs ``(T, p)``.
        U_ref: nominal inputs ``(T, p)``.
        H: barrier values ``(T + 1, m)`` along the trajectory (``None`` without a barrier).
    """

    X: np.ndarray
    U: np.ndarray
    U_ref: np.ndarray
    H: np.ndarray | None


def go_to_goal(goal, gain: float = 1.0, speed: float | None = None) -> Callable:
    """A nominal controller ``u = gain (goal - x)``, its norm capped at ``speed`` if given."""
    goal = _vector(goal, "goal")

    def controller(x):
        u = gain * (goal - x)
        norm = np.linalg.norm(u)
        return u * (speed / norm) if speed is not None and norm > speed else u

    return controller


def rollout(
    x0,
    controller: Callable,
    dt: float,
    n_steps: int,
    *,
    barrier: Callable | None = None,
    alpha: float = 1.0,
    u_min=None,
    u_max=None,
    method: str = "qp",
    solver: str = "CLARABEL",
) -> Rollout:
    """Simulate ``x_{t+1} = x_t + dt u_t`` (single integrator, Euler) with or without the filter.

    With a barrier, ``u_t`` is the filtered input (M4a-4.3) (``method="qp"``) or the
    closed form (M4a-4.4) (``method="closed_form"``, one barrier, no box). For a
    convex ``h`` (circles, walls) and ``alpha dt <= 1`` the Euler step keeps
    ``h(x_{t+1}) >= (1 - alpha dt) h(x_t) >= 0`` (M4a-4.5): forward invariance also in
    discrete time. ``method="none"`` applies ``u_ref`` and only records ``h``.

    Args:
        x0: initial state ``(n,)``.
        controller: nominal policy ``x -> u_ref`` ``(p,)``, with ``p = n``.
        dt: Euler step ``> 0``.
        n_steps: ``T``.
        barrier: ``x -> (h, grad_h)``, e.g. a :func:`circle_barrier` with fixed obstacles.
        alpha: class-K gain of (M4a-4.2).
        u_min, u_max: optional input box (QP only).
        method: ``"qp"``, ``"closed_form"`` or ``"none"``.
        solver: passed to :func:`cbf_filter` (``"enumerate"`` is exact and fast).

    Returns:
        A :class:`Rollout`.
    """
    x = _vector(x0, "x0").copy()
    dt = float(dt)
    if not dt > 0:
        raise ValueError(f"dt must be > 0; got {dt}")
    if method not in ("qp", "closed_form", "none"):
        raise ValueError(f'method must be "qp", "closed_form" or "none"; got {method!r}')
    T = int(n_steps)
    X, U, U_ref, H = [x.copy()], [], [], []
    for _ in range(T):
        u_ref = np.asarray(controller(x), dtype=np.float64)
        u = u_ref
        if barrier is not None:
            h, grad_h = barrier(x)
            H.append(np.atleast_1d(h))
            if method == "qp":
                u = cbf_filter(u_ref, h, grad_h, alpha, u_min=u_min, u_max=u_max, solver=solver)
            elif method == "closed_form":
                u = project_halfspace(u_ref, h, grad_h, alpha)
        x = x + dt * u
        X.append(x.copy())
        U.append(u)
        U_ref.append(u_ref)
    if barrier is not None:
        H.append(np.atleast_1d(barrier(x)[0]))
    p = x.size
    return Rollout(
        X=np.array(X),
        U=np.array(U).reshape(T, p),
        U_ref=np.array(U_ref).reshape(T, p),
        H=np.array(H) if barrier is not None else None,
    )
