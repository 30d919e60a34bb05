"""Constrained MDPs and their linear program over occupancy measures (lecture M4a, section 1).

A constrained MDP (CMDP; Altman 1999) is an MDP ``(P, R, rho0, gamma)`` with
``m`` cost functions ``C[i, s, a]`` (shape ``(m, S, A)``) and budgets
``d[i]`` (shape ``(m,)``). We want the policy of largest return whose
expected discounted costs stay within the budgets (M4a-1.1):

    max_pi  J_R(pi)   s.t.   J_{C_i}(pi) = E[sum_t gamma^t C_i(s_t, a_t)] <= d_i.

Returns and costs are linear in the discounted occupancy
``x[s, a] = sum_t gamma^t Pr(s_t = s, a_t = a)`` (total mass ``1 / (1 - gamma)``;
*not* normalised anywhere in this module), so the CMDP is the linear program (M4a-1.3)

    max_{x >= 0}  sum x R
    s.t.  sum_a x[s', a] - gamma sum_{s,a} P[s, a, s'] x[s, a] = rho0[s']   (flow, 1.2)
          sum x C_i <= d_i                                                    (budgets)

written here with one sparse ``(S, S*A)`` matrix ``E - gamma P^T`` (see
:func:`flow_matrix`) and one ``(m, S*A)`` cost matrix. The policy is read
off the occupancy (M4a-1.4); the multipliers ``lambda_i >= 0`` of the budget rows
are the penalties of the augmented reward ``R - sum_i lambda_i C_i`` (M4a-1.5),
and the multipliers ``V`` of the flow rows solve the dual LP (M4a-1.6)

    min_{V, lambda >= 0}  rho0 . V + lambda . d
    s.t.  V(s) >= R(s, a) - sum_i lambda_i C_i(s, a) + gamma sum_s' P[s, a, s'] V(s').

Strong duality holds (the LP is feasible and bounded), so
``value = rho0 . V + lambda . d``, and complementary slackness gives
``lambda_i (J_{C_i} - d_i) = 0``. In general no deterministic policy is
optimal (see :func:`randomised_example`): an optimal vertex of the LP has at
most ``S + m`` positive entries, so up to ``m`` states randomise.

Solvers: :func:`solve_cmdp` uses cvxpy with HiGHS (dual simplex: an exact
vertex, duals included; CLARABEL, an interior-point method, also works);
:func:`solve_cmdp_linprog` is an independent formulation through
``scipy.optimize.linprog(method="highs")`` used by the tests and the benchmark.

Sign convention: ``lambda >= 0`` is the increase of the optimal value per unit
of extra budget, ``lambda_i = d value / d d_i``.

References:
    Altman, E. (1999). *Constrained Markov Decision Processes*. Chapman & Hall,
    chapters 3 (the LP over occupation measures) and 3.2 (the dual).
    Puterman, M. L. (1994). *Markov Decision Processes*, section 6.9.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from course_lib import arrays, mdp

__all__ = [
    "CMDP",
    "CMDPSolution",
    "InfeasibleBudgetError",
    "augmented_reward",
    "check_costs",
    "extract_policy",
    "flow_matrix",
    "hazard_gridworld",
    "min_cost",
    "policy_costs",
    "randomised_example",
    "solve_cmdp",
    "solve_cmdp_linprog",
]

VISIT_TOL = 1e-10  # a state with occupancy sum_a x[s, a] <= VISIT_TOL counts as unvisited


# --------------------------------------------------------------------------- #
# Containers and validation                                                   #
# --------------------------------------------------------------------------- #
def check_costs(C, d, S: int, A: int) -> tuple[np.ndarray, np.ndarray]:
    """Return ``C`` as float64 ``(m, S, A)`` and ``d`` as ``(m,)``.

    A single cost ``(S, A)`` (or state cost ``(S,)``) becomes ``(1, S, A)``; a
    scalar budget becomes ``(1,)``.
    """
    C = np.asarray(C, dtype=np.float64)
    if C.shape == (S,):
        C = np.repeat(C[:, None], A, axis=1)
    if C.shape == (S, A):
        C = C[None]
    if C.ndim != 3 or C.shape[1:] != (S, A):
        raise ValueError(
            f"C must have shape (m, S, A) = (m, {S}, {A}) (or (S, A) for one cost); got {C.shape}"
        )
    if not np.all(np.isfinite(C)):
        raise ValueError("C contains NaN or inf")
    d = np.atleast_1d(np.asarray(d, dtype=np.float64))
    if d.shape != (C.shape[0],):
        raise ValueError(
            f"d must have shape (m,) = ({C.shape[0]},), one budget per cost; got {d.shape}"
        )
    if not np.all(np.isfinite(d)):
        raise ValueError("d contains NaN or inf")
    return C, d


@dataclass(frozen=True, eq=False)
class CMDP:
    """A constrained MDP: an MDP, costs ``C`` ``(m, S, A)`` and budgets ``d`` ``(m,)`` (M4a-1.1).

    Attributes:
        mdp: the underlying :class:`course_lib.mdp.TabularMDP` (dense or sparse ``P``).
        C: costs ``(m, S, A)`` (read-only).
        d: budgets ``(m,)`` on the expected discounted costs (read-only).
        name: free-text label.
    """

    mdp: mdp.TabularMDP
    C: np.ndarray
    d: np.ndarray
    name: str = ""

    def __post_init__(self):
        C, d = check_costs(self.C, self.d, self.mdp.n_states, self.mdp.n_actions)
        arrays.freeze(self, C=C.copy(), d=d.copy())

    @property
    def args(self) -> tuple:
        """``(P, R, C, d, rho0, gamma)``, the argument list of :func:`solve_cmdp`."""
        M = self.mdp
        return M.P, M.R, self.C, self.d, M.rho0, M.gamma

    def with_budget(self, d) -> CMDP:
        """The same CMDP with other budgets ``d`` ``(m,)``."""
        return CMDP(self.mdp, self.C, d, self.name)


@dataclass(frozen=True, eq=False)
class CMDPSolution:
    """Result of the occupancy LP (M4a-1.3).

    Attributes:
        x: optimal occupancy ``(S, A)``, total mass ``1 / (1 - gamma)``.
        pi: extracted policy ``(S, A)`` (M4a-1.4); unvisited states get the uniform policy.
        value: optimal return ``sum x R`` (= ``rho0 . V^pi``).
        costs: ``(m,)`` expected discounted costs ``sum x C_i`` of ``pi``.
        lam: ``(m,)`` Lagrange multipliers ``lambda_i >= 0`` of the budgets
            (``d value / d d_i``), the penalties of the augmented reward (M4a-1.5).
        V: ``(S,)`` multipliers of the flow rows: a solution of the dual LP (M4a-1.6),
            equal to the optimal values of the augmented MDP where ``rho0 > 0``.
        status: the solver's status (``"optimal"``).
        solver: which solver produced it.
    """

    x: np.ndarray
    pi: np.ndarray
    value: float
    costs: np.ndarray
    lam: np.ndarray
    V: np.ndarray
    status: str
    solver: str


class InfeasibleBudgetError(ValueError):
    """No policy meets the budgets.

    Attributes:
        index: the first budget that cannot be met even alone (``None`` if every
            budget can be met alone but not all together).
        budgets: ``(m,)`` the budgets ``d``.
        min_costs: ``(m,)`` the smallest achievable cost ``min_pi J_{C_i}(pi)`` of each
            constraint on its own (the min-cost LP).
    """

    def __init__(self, index: int | None, budgets: np.ndarray, min_costs: np.ndarray):
        self.index, self.budgets, self.min_costs = index, budgets, min_costs
        if index is not None:
            msg = (
                f"the CMDP is infeasible: budget d[{index}] = {budgets[index]:.6g} cannot be "
                f"met; the smallest achievable expected discounted cost J_C{index} of any "
                f"policy is {min_costs[index]:.6g}"
            )
        else:
            msg = (
                "the CMDP is infeasible: each budget can be met on its own (smallest costs "
                f"{np.array2string(min_costs, precision=4)} <= d = "
                f"{np.array2string(budgets, precision=4)}), but no policy meets all together"
            )
        super().__init__(msg)


# --------------------------------------------------------------------------- #
# The pieces of the LP                                                        #
# --------------------------------------------------------------------------- #
def _sparse_P(P) -> sp.csr_matrix:
    """``P`` as a CSR ``(S*A, S)`` matrix (a reshape of a dense ``(S, A, S)`` array)."""
    if arrays.is_sparse(P):
        return sp.csr_matrix(P)
    S, A, _ = P.shape
    return sp.csr_matrix(P.reshape(S * A, S))


def flow_matrix(P, gamma: float) -> sp.csr_matrix:
    """The flow-conservation matrix ``E - gamma P^T`` of shape ``(S, S*A)`` (eq. M4a-1.2).

    Column ``s*A + a`` belongs to ``x[s, a]`` (the row-major ravel of ``x``);
    ``E[s', s*A + a] = [s == s']`` sums the occupancy of a state over its
    actions and ``P^T[s', s*A + a] = P[s, a, s']`` pushes it forward, so
    ``flow_matrix(P, gamma) @ x.ravel() == rho0`` is (M4a-1.2). Built from sparse
    blocks without a per-state loop.
    """
    P = arrays.as_transitions(P)
    S, A = arrays.n_states_actions(P)
    gamma = arrays.check_gamma(gamma)
    E = sp.kron(sp.identity(S, format="csr"), np.ones((1, A)), format="csr")  # (S, S*A)
    return (E - gamma * _sparse_P(P).T).tocsr()


def extract_policy(x, *, visit_tol: float = VISIT_TOL) -> np.ndarray:
    """Policy of an occupancy, ``pi(a|s) = x[s, a] / sum_a' x[s, a']`` (eq. M4a-1.4).

    Normalises over the **actions** of each state. States with
    ``sum_a x[s, a] <= visit_tol`` are never visited, the occupancy says nothing
    about them, and they get the **uniform** policy (any distribution gives the
    same return and costs). Tiny negative entries from a solver are clipped to 0.

    Args:
        x: occupancy ``(S, A)``.
        visit_tol: occupancy below which a state counts as unvisited.

    Returns:
        ``pi`` of shape ``(S, A)``, every row a distribution.
    """
    x = np.clip(np.asarray(x, dtype=np.float64), 0.0, None)
    if x.ndim != 2:
        raise ValueError(f"x must have shape (S, A); got {x.shape}")
    d = x.sum(axis=1, keepdims=True)  # (S, 1) state occupancy
    visited = d > visit_tol
    return np.where(visited, x / np.where(visited, d, 1.0), 1.0 / x.shape[1])


def augmented_reward(R, C, lam) -> np.ndarray:
    """The Lagrangian (augmented) reward ``R_lambda = R - sum_i lambda_i C_i`` (eq. M4a-1.5).

    Args:
        R: ``(S, A)``; C: ``(m, S, A)`` or ``(S, A)``; lam: ``(m,)`` or a scalar.

    Returns:
        ``(S, A)``.
    """
    R = np.asarray(R, dtype=np.float64)
    S, A = R.shape
    C, lam = check_costs(C, lam, S, A)
    return R - np.tensordot(lam, C, axes=1)  # (S, A)


def policy_costs(P, C, pi, rho0, gamma: float) -> np.ndarray:
    """Expected discounted costs ``J_{C_i}(pi) = sum x^pi C_i``, shape ``(m,)`` (eq. M4a-1.1).

    Args:
        P: transitions ``(S, A, S)`` or sparse ``(S*A, S)``.
        C: costs ``(m, S, A)`` (or one cost ``(S, A)``).
        pi: stochastic policy ``(S, A)``.
        rho0: initial distribution ``(S,)``.
        gamma: discount in ``[0, 1)``.

    Returns:
        ``J_C`` of shape ``(m,)``, from the occupancy ``x^pi`` (mass ``1 / (1 - gamma)``).
    """
    P = arrays.as_transitions(P)
    S, A = arrays.n_states_actions(P)
    C, _ = check_costs(C, np.zeros(np.asarray(C).shape[0] if np.ndim(C) == 3 else 1), S, A)
    pi = arrays.check_policy(pi, S, A, timed=False)
    rho0 = arrays.check_distribution(rho0, S)
    gamma = arrays.check_gamma(gamma)
    x = mdp.occupancy_measure(P, pi, rho0, gamma)  # (S, A)
    return np.tensordot(C, x, axes=([1, 2], [0, 1]))  # (m,)


def _validate(P, R, C, d, rho0, gamma):
    P = arrays.as_transitions(P)
    S, A = arrays.n_states_actions(P)
    R = arrays.check_reward(R, S, A)
    if C is None and d is None:  # an unconstrained MDP: m = 0 costs
        C, d = np.zeros((0, S, A)), np.zeros(0)
    elif C is None or d is None:
        raise ValueError("give both the costs C and the budgets d, or neither (C=None, d=None)")
    C, d = check_costs(C, d, S, A)
    rho0 = arrays.check_distribution(rho0, S)
    gamma = arrays.check_gamma(gamma)
    return P, R, C, d, rho0, gamma, S, A


def _solution(x_flat, V, lam, R, C, S, A, status, solver) -> CMDPSolution:
    x = np.clip(np.asarray(x_flat, dtype=np.float64).reshape(S, A), 0.0, None)  # (S, A)
    costs = np.tensordot(C, x, axes=([1, 2], [0, 1]))  # (m,)
    lam = np.clip(np.asarray(lam, dtype=np.float64).ravel(), 0.0, None)  # solver noise ~ -1e-12
    return CMDPSolution(
        x=x,
        pi=extract_policy(x),
        value=float((x * R).sum()),
        costs=costs,
        lam=lam,
        V=np.asarray(V, dtype=np.float64).ravel(),
        status=status,
        solver=solver,
    )


_BANNER = {"silenced": False}


def _silence_highs_banner() -> None:
    """HiGHS prints a copyright banner to stdout (fd 1) when its first solver object is made;
    make that first object here with fd 1 pointed at /dev/null, once per process."""
    if _BANNER["silenced"]:
        return
    _BANNER["silenced"] = True
    try:
        import highspy
    except ImportError:
        return
    sys.stdout.flush()
    saved, devnull = os.dup(1), os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        highspy.Highs()
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


def _raise_infeasible(P, C, d, rho0, gamma):
    """Solve the min-cost LP of every constraint and raise :class:`InfeasibleBudgetError`."""
    mins = np.array([min_cost(P, C[i], rho0, gamma) for i in range(C.shape[0])])
    over = np.flatnonzero(mins > d + 1e-9 * (1 + np.abs(d)))
    raise InfeasibleBudgetError(int(over[0]) if over.size else None, d, mins)


# --------------------------------------------------------------------------- #
# Solvers                                                                     #
# --------------------------------------------------------------------------- #
def solve_cmdp(
    P, R, C, d, rho0, gamma: float, *, solver: str = "HIGHS", solver_options: dict | None = None
) -> CMDPSolution:
    """Solve the CMDP (M4a-1.1) as the occupancy LP (M4a-1.3) with cvxpy.

    The LP has one variable vector ``x`` ``(S*A,)``, one sparse equality block
    ``flow_matrix(P, gamma) @ x == rho0`` (M4a-1.2) and one inequality block
    ``C_mat @ x <= d`` with ``C_mat`` of shape ``(m, S*A)``.

    Args:
        P: transitions ``(S, A, S)`` or sparse ``(S*A, S)``.
        R: rewards ``(S, A)`` or ``(S,)``.
        C: costs ``(m, S, A)`` (or ``(S, A)`` for a single cost); ``None`` (with
            ``d=None``) for an unconstrained MDP, whose LP optimum is value iteration's.
        d: budgets ``(m,)`` (or a scalar).
        rho0: initial distribution ``(S,)``.
        gamma: discount in ``[0, 1)``.
        solver: a cvxpy LP solver; ``"HIGHS"`` (default: dual simplex, an exact
            vertex and its duals) or ``"CLARABEL"`` (interior point).
        solver_options: passed to ``problem.solve``; for large grids HiGHS' interior
            point method with crossover is much faster than its simplex:
            ``{"highs_options": {"solver": "ipm"}}``.

    Returns:
        A :class:`CMDPSolution` (occupancy, policy, value, costs, multipliers).

    Raises:
        InfeasibleBudgetError: no policy meets the budgets; it names the budget
            and the smallest achievable cost (from :func:`min_cost`).
    """
    import cvxpy as cp  # imported here: cvxpy is slow to import and only this needs it

    P, R, C, d, rho0, gamma, S, A = _validate(P, R, C, d, rho0, gamma)
    if solver == "HIGHS":
        _silence_highs_banner()
    x = cp.Variable(S * A, nonneg=True)
    flow = flow_matrix(P, gamma) @ x == rho0  # (S,) rows of (M4a-1.2)
    budget = C.reshape(C.shape[0], S * A) @ x <= d if C.shape[0] else None  # (m,) rows
    rows = [flow] if budget is None else [flow, budget]
    problem = cp.Problem(cp.Maximize(R.ravel() @ x), rows)
    problem.solve(solver=solver, **(solver_options or {}))
    if problem.status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
        _raise_infeasible(P, C, d, rho0, gamma)
    if problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        raise RuntimeError(f"the CMDP LP ended with status {problem.status!r} ({solver})")
    # cvxpy's duals of a Maximize problem: flow.dual_value = V (value of one more unit of
    # initial mass), budget.dual_value = lambda >= 0 (value of one more unit of budget).
    lam = budget.dual_value if budget is not None else np.zeros(0)
    return _solution(x.value, flow.dual_value, lam, R, C, S, A, problem.status, f"cvxpy/{solver}")


def solve_cmdp_linprog(P, R, C, d, rho0, gamma: float, *, method: str = "highs") -> CMDPSolution:
    """The occupancy LP (M4a-1.3) through ``scipy.optimize.linprog(method="highs")``.

    An independent formulation of :func:`solve_cmdp` (no cvxpy): minimise
    ``-R.x`` with ``A_eq = flow_matrix(P, gamma)``, ``A_ub = C_mat``, ``x >= 0``.
    HiGHS' marginals are derivatives of the *minimised* objective, so
    ``V = -eqlin.marginals`` and ``lambda = -ineqlin.marginals``.
    ``method`` is linprog's: ``"highs"`` (HiGHS chooses, simplex on these LPs),
    ``"highs-ds"`` or ``"highs-ipm"`` (interior point + crossover, faster on large grids).
    Same arguments, result and errors as :func:`solve_cmdp`.
    """
    from scipy.optimize import linprog

    P, R, C, d, rho0, gamma, S, A = _validate(P, R, C, d, rho0, gamma)
    m = C.shape[0]
    res = linprog(
        -R.ravel(),
        A_ub=sp.csr_matrix(C.reshape(m, S * A)) if m else None,
        b_ub=d if m else None,
        A_eq=flow_matrix(P, gamma),
        b_eq=rho0,
        bounds=(0, None),
        method=method,
    )
    if res.status == 2:
        _raise_infeasible(P, C, d, rho0, gamma)
    if res.status != 0:
        raise RuntimeError(f"linprog ended with status {res.status}: {res.message}")
    lam = -res.ineqlin.marginals if m else np.zeros(0)
    return _solution(res.x, -res.eqlin.marginals, lam, R, C, S, A, "optimal", "scipy.linprog/highs")


def min_cost(P, C_i, rho0, gamma: float) -> float:
    """Smallest achievable expected discounted cost ``min_pi J_C(pi)`` of one cost ``(S, A)``.

    The min-cost LP ``min sum x C  s.t. flow (M4a-1.2), x >= 0``, solved with
    ``scipy.optimize.linprog`` (HiGHS). A budget below this number is infeasible.
    """
    from scipy.optimize import linprog

    P = arrays.as_transitions(P)
    S, A = arrays.n_states_actions(P)
    C_i = arrays.check_reward(C_i, S, A)
    res = linprog(
        C_i.ravel(),
        A_eq=flow_matrix(P, gamma),
        b_eq=arrays.check_distribution(rho0, S),
        bounds=(0, None),
        method="highs",
    )
    if res.status != 0:
        raise RuntimeError(f"the min-cost LP ended with status {res.status}: {res.message}")
    return float(res.fun)


# --------------------------------------------------------------------------- #
# Examples                                                                    #
# --------------------------------------------------------------------------- #
def randomised_example(gamma: float = 0.9, budget: float = 0.5) -> CMDP:
    """A one-state CMDP whose only optimal policies randomise (lecture section 1).

    One state, two actions: ``work`` (reward 1, cost 1) and ``rest`` (reward 0,
    cost 0). The budget allows a fraction ``budget`` of the discounted time to
    be spent working, ``d = budget / (1 - gamma)``. Deterministic policies earn
    either ``0`` (always rest) or violate the budget (always work, cost
    ``1 / (1 - gamma)``); the optimum works with probability ``budget`` and
    earns ``budget / (1 - gamma)``, with multiplier ``lambda = 1``.
    """
    if not 0.0 < budget < 1.0:
        raise ValueError(f"budget is a fraction of time and must lie in (0, 1); got {budget}")
    M = mdp.TabularMDP(
        np.ones((1, 2, 1)), np.array([[1.0, 0.0]]), np.ones(1), gamma, name="work or rest"
    )
    return CMDP(
        M,
        np.array([[[1.0, 0.0]]]),
        np.array([budget / (1.0 - gamma)]),
        name="work or rest (one state)",
    )


def hazard_gridworld(
    height: int = 5,
    width: int = 7,
    *,
    hazards=None,
    goal=None,
    start=None,
    slip: float = 0.1,
    gamma: float = 0.95,
    budget: float = 1.0,
    step_cost: float = 0.0,
    sparse: bool = False,
):
    """A gridworld CMDP: reach the goal fast, but hazard cells cost 1 per visit.

    The short route crosses the hazards, the safe route is a detour; the
    budget ``d`` on the expected discounted number of hazard visits sets the
    trade-off. Defaults: a ``5 x 7`` grid, start bottom-left, goal (terminal,
    reward +1 on entering) bottom-right, hazards in the middle of the bottom
    two rows.

    Args:
        height, width: grid size.
        hazards: ``(r, c)`` cells with cost 1 (default: columns ``1..W-2`` of the bottom
            two rows).
        goal, start: cells (defaults bottom-right and bottom-left).
        slip, gamma: as in :func:`course_lib.envs.gridworld.make_gridworld`.
        budget: the budget ``d`` (a scalar: one constraint).
        step_cost: reward ``-step_cost`` on every non-terminal cell.
        sparse: build ``P`` as a CSR matrix (for large grids).

    Returns:
        ``(world, cmdp)``: the :class:`course_lib.envs.gridworld.GridWorld` (its one feature
        ``phi[..., 0]`` is the hazard indicator) and the :class:`CMDP`.
    """
    from course_lib.envs import gridworld

    H, W = int(height), int(width)
    goal = (H - 1, W - 1) if goal is None else tuple(goal)
    start = (H - 1, 0) if start is None else tuple(start)
    if hazards is None:
        hazards = [(r, c) for r in (H - 2, H - 1) for c in range(1, W - 1)]
    rewards = np.full((H, W), -float(step_cost))
    rewards[goal] = 1.0
    hazard_map = np.zeros((H, W, 1))
    for r, c in hazards:
        hazard_map[r, c, 0] = 1.0
    world = gridworld.make_gridworld(
        H,
        W,
        rewards=rewards,
        terminal=[goal],
        slip=slip,
        start=start,
        gamma=gamma,
        features=hazard_map,
        feature_names=("hazard",),
        sparse=sparse,
    )
    C = np.ascontiguousarray(world.phi[:, :, 0])[None]  # (1, S, A): 1 in hazard cells
    return world, CMDP(world.mdp, C, np.array([float(budget)]), name=f"hazard grid {H}x{W}")
