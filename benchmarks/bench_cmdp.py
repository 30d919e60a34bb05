"""Benchmark: the CMDP occupancy LP on a 100x100 gridworld, cvxpy vs HiGHS directly.

Run from the repository root (a plain script, not a test):

    python benchmarks/bench_cmdp.py            # 100x100, about a minute on an idle laptop
    python benchmarks/bench_cmdp.py --size 40  # a quick check

The problem: ``gridworld.random_feature_gridworld(100, 100, 4, slip=0.1, gamma=0.9,
sparse=True)`` (10,000 states x 4 actions = 40,000 occupancy variables, uniform
start), one cost constraint: the discounted time spent on the colour with the
largest reward, with a budget of half of what the unconstrained optimum spends.

Rows (wall-clock seconds, one run each after a small warm-up that imports cvxpy
and HiGHS; LP times on a shared machine vary by 2x, so compare rows of one run):

* ``cvxpy HIGHS ipm``  : ``cmdp.solve_cmdp`` with ``solver_options={"highs_options":
  {"solver": "ipm"}}``: model build (sparse flow matrix, one matrix constraint per
  block) + canonicalisation + HiGHS interior point with crossover;
* ``cvxpy HIGHS``      : the same with HiGHS' default (dual simplex), optional (slow);
* ``cvxpy CLARABEL``   : the same LP through CLARABEL (interior point);
* ``linprog highs-ipm``: ``cmdp.solve_cmdp_linprog(..., method="highs-ipm")``, the same
  matrices handed to ``scipy.optimize.linprog`` (HiGHS, no modelling layer).

Target: cvxpy within 3x of the direct HiGHS call (build + solve).
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np
import scipy

from course_lib import cmdp, mdp
from course_lib.envs import gridworld


def machine_info() -> list[str]:
    model = platform.processor() or "unknown CPU"
    if os.path.exists("/proc/cpuinfo"):
        with open("/proc/cpuinfo") as f:
            names = [line.split(":", 1)[1].strip() for line in f if line.startswith("model name")]
        model = names[0] if names else model
    import cvxpy

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return [
        f"CPU: {model}, nproc = {os.cpu_count()}, 1-min load average at start {load:.1f}",
        f"Python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}, "
        f"cvxpy {cvxpy.__version__}",
    ]


def problem(size: int):
    """The benchmark CMDP: ``(P, R, C, d, rho0, gamma)`` on a ``size x size`` grid."""
    world, theta = gridworld.random_feature_gridworld(
        size, size, 4, np.random.default_rng(0), gamma=0.9, slip=0.1, sparse=True
    )
    M = world.mdp
    C = np.ascontiguousarray(world.phi[:, :, int(np.argmax(theta))])[None]  # (1, S, A)
    _, pi = mdp.value_iteration(M.P, M.R, M.gamma)
    free = cmdp.policy_costs(M.P, C, pi, M.rho0, M.gamma)
    return M.P, M.R, C, 0.5 * free, M.rho0, M.gamma


def timed(fn):
    start = time.perf_counter()
    out = fn()
    return time.perf_counter() - start, out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=100, help="grid side (default 100)")
    parser.add_argument(
        "--simplex",
        action="store_true",
        help="also time HiGHS' dual simplex through cvxpy (minutes at 100x100)",
    )
    args = parser.parse_args(argv)
    for line in machine_info():
        print(line)
    small = problem(5)
    cmdp.solve_cmdp(*small)  # warm-up: imports cvxpy, HiGHS, CLARABEL
    cmdp.solve_cmdp(*small, solver="CLARABEL")
    cmdp.solve_cmdp_linprog(*small, method="highs-ipm")

    lp = problem(args.size)
    S, A = lp[1].shape
    print(
        f"\nCMDP LP on a {args.size}x{args.size} grid: {S * A:,} variables, {S:,} flow rows, "
        "1 budget row"
    )
    ipm = {"highs_options": {"solver": "ipm"}}
    cases = [
        ("linprog highs-ipm", lambda: cmdp.solve_cmdp_linprog(*lp, method="highs-ipm")),
        ("cvxpy HIGHS ipm", lambda: cmdp.solve_cmdp(*lp, solver_options=ipm)),
        ("cvxpy CLARABEL", lambda: cmdp.solve_cmdp(*lp, solver="CLARABEL")),
    ]
    if args.simplex:
        cases.append(("cvxpy HIGHS (simplex)", lambda: cmdp.solve_cmdp(*lp)))
    results = {}
    for name, fn in cases:
        seconds, sol = timed(fn)
        results[name] = (seconds, sol)
        print(
            f"{name:24s} {seconds:8.2f} s   value {sol.value:.8f}   lambda {sol.lam[0]:.6f}   "
            f"cost {sol.costs[0]:.5f} (d = {lp[3][0]:.5f})",
            flush=True,
        )
    base = results["linprog highs-ipm"][0]
    ratio = results["cvxpy HIGHS ipm"][0] / base
    print(f"\ncvxpy HIGHS ipm / linprog highs-ipm = {ratio:.2f} (target <= 3)")
    values = [sol.value for _, sol in results.values()]
    print(f"largest value difference between solvers: {max(values) - min(values):.2e}")


if __name__ == "__main__":
    main()
