"""Benchmarks of the MaxEnt IRL and planning hot paths (numbers in docs/benchmarks.md).

Run from the repository root (a plain script, not a test):

    python benchmarks/bench_hot_paths.py              # everything, about a minute
    python benchmarks/bench_hot_paths.py --skip-large # FrozenLake only, seconds

Cases (targets from the course's 2-core laptop budget):

(a) FrozenLake 8x8 (slippery, one-hot state features, K = 64): one MaxEnt IRL
    iteration = finite-horizon soft value iteration (T = 50) + forward pass
    (T = 50) + gradient; target <= 1.5 ms. Reported as the median over
    ``--repeat`` runs of a ``--iters-small``-iteration ``maxent_irl`` call,
    divided by the number of iterations.
(b) 100x100 sparse gridworld (10,000 states, 8 random colour features,
    slip 0.1): 100 MaxEnt IRL iterations with horizon T = 100, gamma = 1
    (Ziebart et al. 2008's undiscounted finite-horizon model); target <= 10 s
    and <= 1 GB peak memory.
(c) planning on that grid with gamma = 0.99: value iteration, policy
    evaluation, occupancy measure, discounted soft value iteration and
    visitation.

"naive" rows time the textbook (S, A)-layout loop written with
``mdp.expected_next``, ``scipy.special.logsumexp`` and ``mdp.push_forward``,
to show what the action-major kernels of ``course_lib.maxent`` buy.
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import statistics
import time
import tracemalloc

import numpy as np
import scipy
from scipy.special import logsumexp

from course_lib import feature_matching, maxent, mdp
from course_lib.envs import frozen_lake, gridworld


# --------------------------------------------------------------------------- #
# Helpers                                                                     #
# --------------------------------------------------------------------------- #
def median_time(fn, repeat: int) -> float:
    """Median wall-clock seconds of ``fn()`` over ``repeat`` runs (after one warm-up)."""
    fn()
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def peak_rss_mb() -> float:
    """Peak resident set size of this process so far (Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def traced_peak_mb(fn) -> float:
    """Peak of the memory traced by ``tracemalloc`` (numpy reports its buffers) during ``fn()``."""
    tracemalloc.start()
    fn()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak / 2**20


def naive_iteration(P, phi, rho0, mu_E, theta, T):
    """One MaxEnt IRL iteration in the (S, A) layout with the mdp primitives (reference)."""
    S, A, _ = phi.shape
    R = phi @ theta
    V = np.zeros(S)
    pis = np.empty((T, S, A))
    for t in range(T - 1, -1, -1):
        Q = R + mdp.expected_next(P, V)  # gamma = 1
        V = logsumexp(Q, axis=1)
        pis[t] = np.exp(Q - V[:, None])
    D, d = np.zeros((S, A)), rho0
    for t in range(T):
        x = d[:, None] * pis[t]
        D += x
        d = mdp.push_forward(P, x)
    return mu_E - feature_matching.policy_feature_expectations(D, phi)


def soft_expert(P, R, rho0, phi, T):
    """Feature expectations of the soft-optimal policy of ``R`` (horizon T, gamma 1)."""
    pi = maxent.soft_value_iteration(P, R, 1.0, horizon=T)[2]
    D = maxent.state_action_visitation(P, pi, rho0, gamma=1.0, horizon=T)
    return feature_matching.policy_feature_expectations(D, phi)


def machine_info() -> list[str]:
    blas = np.show_config(mode="dicts")["Build Dependencies"]["blas"]
    model = platform.processor() or "unknown CPU"
    if os.path.exists("/proc/cpuinfo"):
        with open("/proc/cpuinfo") as f:
            names = [line.split(":", 1)[1].strip() for line in f if line.startswith("model name")]
        model = names[0] if names else model
    return [
        f"CPU: {model}, nproc = {os.cpu_count()}",
        f"Python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}",
        f"BLAS: {blas.get('name')} {blas.get('version')} ({blas.get('openblas configuration')})",
        f"OPENBLAS_CORETYPE = {os.environ.get('OPENBLAS_CORETYPE', '(unset)')}",
    ]


# --------------------------------------------------------------------------- #
# The cases                                                                   #
# --------------------------------------------------------------------------- #
def bench_frozen_lake(args, rows):
    lake = frozen_lake.frozen_lake("8x8", is_slippery=True, gamma=0.95)
    P, rho0, phi, T = lake.mdp.P, lake.mdp.rho0, lake.phi, 50
    mu_E = soft_expert(P, lake.mdp.R, rho0, phi, T)
    n = args.iters_small

    def run(n_iter):
        return maxent.maxent_irl(
            P, phi, rho0, mu_E, gamma=1.0, horizon=T, lr=0.05, n_iter=n_iter, tol=0.0
        )

    per_iter = median_time(lambda: run(n), args.repeat) / n
    rows.append(
        (
            "(a) FrozenLake 8x8, T=50: one MaxEnt iteration",
            f"{per_iter * 1e3:.3f} ms",
            "<= 1.5 ms",
            per_iter <= 1.5e-3,
        )
    )
    single = median_time(lambda: run(1), args.repeat)
    rows.append(
        (
            "(a) FrozenLake 8x8: maxent_irl(n_iter=1), incl. validation",
            f"{single * 1e3:.3f} ms",
            "",
            None,
        )
    )
    theta = np.zeros(phi.shape[2])
    naive = median_time(lambda: naive_iteration(P, phi, rho0, mu_E, theta, T), args.repeat)
    rows.append(
        (
            "(a) FrozenLake 8x8: naive (S, A) iteration [reference]",
            f"{naive * 1e3:.3f} ms",
            "",
            None,
        )
    )


def bench_large_grid(args, rows):
    world, theta_true = gridworld.random_feature_gridworld(
        100, 100, 8, np.random.default_rng(0), gamma=0.99, slip=0.1, sparse=True
    )
    M, phi, T = world.mdp, world.phi, 100
    mu_E = soft_expert(M.P, phi @ theta_true, M.rho0, phi, T)
    n = args.iters_large

    def run(n_iter=n):
        return maxent.maxent_irl(
            M.P, phi, M.rho0, mu_E, gamma=1.0, horizon=T, lr=0.01, n_iter=n_iter, tol=0.0
        )

    total = median_time(run, args.repeat_large)
    gap = run(n).history.feature_gap
    rows.append(
        (
            f"(b) 100x100 sparse grid, K=8, T=100: {n} MaxEnt iterations",
            f"{total:.2f} s",
            "<= 10 s",
            total <= 10.0 if n == 100 else None,
        )
    )
    rows.append(("(b)   feature gap: first -> last", f"{gap[0]:.3g} -> {gap[-1]:.3g}", "", None))
    traced = traced_peak_mb(lambda: run(10))
    rows.append(
        ("(b)   tracemalloc peak of maxent_irl (10 iterations)", f"{traced:.0f} MB", "", None)
    )
    naive = median_time(lambda: naive_iteration(M.P, phi, M.rho0, mu_E, np.zeros(8), T), 1)
    rows.append(
        (
            "(b)   naive (S, A) iteration [reference], per iteration",
            f"{naive * 1e3:.0f} ms",
            "",
            None,
        )
    )
    pi_disc = maxent.soft_value_iteration(M.P, phi @ theta_true, 0.9)[2]
    mu_disc = feature_matching.policy_feature_expectations(
        maxent.state_action_visitation(M.P, pi_disc, M.rho0, gamma=0.9), phi
    )
    disc = median_time(
        lambda: maxent.maxent_irl(
            M.P, phi, M.rho0, mu_disc, gamma=0.9, n_iter=10, lr=0.01, tol=0.0
        ),
        1,
    )
    rows.append(
        ("(b)   discounted gamma=0.9 (no horizon): 10 iterations", f"{disc:.2f} s", "", None)
    )
    bench_planning(args, rows, M, phi @ theta_true)


def bench_planning(args, rows, M, R):
    P, rho0, gamma, rep = M.P, M.rho0, 0.99, args.repeat_large
    V, pi = mdp.value_iteration(P, R, gamma)
    timings = [
        ("mdp.value_iteration", lambda: mdp.value_iteration(P, R, gamma)),
        ("mdp.policy_evaluation (sparse LU)", lambda: mdp.policy_evaluation(P, R, gamma, pi)),
        ("mdp.occupancy_measure (sparse LU)", lambda: mdp.occupancy_measure(P, pi, rho0, gamma)),
        (
            "maxent.soft_value_iteration (discounted)",
            lambda: maxent.soft_value_iteration(P, R, gamma),
        ),
        (
            "maxent.state_action_visitation (discounted)",
            lambda: maxent.state_action_visitation(P, pi, rho0, gamma=gamma),
        ),
    ]
    for name, fn in timings:
        rows.append((f"(c) 100x100, gamma=0.99: {name}", f"{median_time(fn, rep):.3f} s", "", None))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7, help="repeats of the small cases")
    parser.add_argument("--repeat-large", type=int, default=3, help="repeats of the large cases")
    parser.add_argument("--iters-small", type=int, default=200, help="iterations per run in (a)")
    parser.add_argument("--iters-large", type=int, default=100, help="iterations in (b)")
    parser.add_argument("--skip-large", action="store_true", help="only run (a)")
    args = parser.parse_args(argv)

    rows = []
    bench_frozen_lake(args, rows)
    if not args.skip_large:
        bench_large_grid(args, rows)
    rss = peak_rss_mb()
    rows.append(
        ("peak RSS of the whole benchmark process", f"{rss:.0f} MB", "<= 1024 MB", rss <= 1024)
    )

    print("\n".join(machine_info()), end="\n\n")
    width = max(len(r[0]) for r in rows)
    print(f"| {'case':<{width}} | {'measured':>16} | {'target':>10} | ok  |")
    print(f"|{'-' * (width + 2)}|{'-' * 18}|{'-' * 12}|-----|")
    for name, value, target, ok in rows:
        mark = {True: "yes", False: "NO", None: ""}[ok]
        print(f"| {name:<{width}} | {value:>16} | {target:>10} | {mark:<3} |")


if __name__ == "__main__":
    main()
