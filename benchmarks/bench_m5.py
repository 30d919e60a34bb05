"""Benchmark: maximum-likelihood constraint inference (M5) on the 9x9 and 50x50 grids.

Run from the repository root (a plain script, not a test):

    python benchmarks/bench_m5.py              # all three rows, about 10 s on an idle laptop
    python benchmarks/bench_m5.py --no-prune   # also the 50x50 greedy without bound pruning (slow)

Rows (wall-clock; the 9x9 rows are the median of ``--repeat`` runs, the 50x50 row one run):

* ``accrual 9x9``: :func:`course_lib.constraint_inference.feature_accrual` of all
  ``d = 3 + 81 + 9 = 93`` candidates of ``mlci_grid.scobee_grid()`` (T = 25) under the
  nominal MaxEnt policy, one pass. Target <= 50 ms.
* ``greedy 9x9``: :func:`greedy_constraint_inference` from 100 seeded demonstrations of
  the true constrained MaxEnt policy (soft value iterations, accruals, KLs). Target <= 2 s.
* ``greedy 50x50``: the same on ``mlci_grid.sparse_grid(50)`` (2,500 states, 9 actions,
  sparse CSR transitions, T = 110, d = 2,512 candidates). Target <= 60 s.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np
import scipy

from course_lib import constraint_inference as ci
from course_lib import mdp
from course_lib.envs import mlci_grid


def machine_info() -> list[str]:
    model = platform.processor() or "unknown CPU"
    if os.path.exists("/proc/cpuinfo"):
        with open("/proc/cpuinfo") as f:
            names = [line.split(":", 1)[1].strip() for line in f if line.startswith("model name")]
        model = names[0] if names else model
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return [
        f"CPU: {model}, nproc = {os.cpu_count()}, 1-min load average at start {load:.1f}",
        f"Python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}",
    ]


def setup(grid, seed: int = 0, n_demos: int = 100):
    space = ci.grid_hypothesis_space(grid)
    true = space.union_mask(ci.true_constraints(space, grid))
    pi_true = ci.maxent_policy(grid.P, grid.R, grid.horizon, true)
    states, actions = mdp.sample_trajectories(
        grid.P, pi_true, grid.rho0, n_demos, grid.horizon, np.random.default_rng(seed)
    )
    return space, true, states, actions


def timed(fn, repeat: int = 1):
    times, out = [], None
    for _ in range(repeat):
        start = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times)), out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument(
        "--no-prune", action="store_true", help="also run the 50x50 greedy with prune=False"
    )
    args = parser.parse_args(argv)
    for line in machine_info():
        print(line)

    g = mlci_grid.scobee_grid()
    space, true, states, actions = setup(g)
    pi0 = ci.maxent_policy(g.P, g.R, g.horizon)
    ci.feature_accrual(g.P, pi0, g.rho0, space)  # warm-up
    t, hist = timed(lambda: ci.feature_accrual(g.P, pi0, g.rho0, space), args.repeat)
    print(
        f"accrual 9x9   ({len(space)} candidates, T={g.horizon}) {1e3 * t:8.1f} ms  "
        f"(target <= 50 ms); shape {hist.shape}"
    )

    def greedy(grid, sp, s, a, **kw):
        return ci.greedy_constraint_inference(
            grid.P, grid.R, grid.rho0, grid.horizon, sp, s, a, **kw
        )

    t, res = timed(lambda: greedy(g, space, states, actions), args.repeat)
    print(
        f"greedy 9x9    (100 demos)                 {t:8.3f} s   (target <= 2 s); "
        f"{len(res.constraints)} constraints, recovered={np.array_equal(res.forbidden, true)}"
    )

    big = mlci_grid.sparse_grid(50)
    bspace, btrue, bs, ba = setup(big)
    t, res = timed(lambda: greedy(big, bspace, bs, ba))
    print(
        f"greedy 50x50  ({len(bspace)} candidates, T={big.horizon}) {t:8.2f} s   "
        f"(target <= 60 s); {len(res.constraints)} constraints "
        f"{[str(c) for c in res.constraints]}, recovered={np.array_equal(res.forbidden, btrue)}"
    )
    if args.no_prune:
        t, res = timed(lambda: greedy(big, bspace, bs, ba, prune=False))
        print(f"greedy 50x50 without pruning              {t:8.2f} s")


if __name__ == "__main__":
    main()
