"""Benchmark of the fits in ``course_lib.preferences`` (numbers: docs/benchmarks.md).

Run from the repository root (a plain script, not a test):

    python benchmarks/bench_preferences.py            # default sizes, well under a minute
    python benchmarks/bench_preferences.py --repeat 9

Cases (100 items with standard-normal true scores, seeded):

* Bradley-Terry, Davidson (ties, nu = 0.5, fitted jointly) and Thurstone fits
  on 10,000 labelled random pairs;
* Plackett-Luce fit on 10,000 rankings of 4 items.

Each fit is L-BFGS with the analytic gradient (eq. 3.7). Reported: the median
wall-clock time over ``--repeat`` runs (after one warm-up), the optimiser's
iterations, and the RMSE of the fitted (mean-zero) scores against the truth.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import numpy as np
import scipy

from course_lib import preferences


def median_time(fn, repeat: int) -> tuple[float, object]:
    """Median wall-clock seconds of ``fn()`` over ``repeat`` runs (after one warm-up)."""
    result = fn()
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times), result


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--items", type=int, default=100)
    parser.add_argument("--comparisons", type=int, default=10_000)
    parser.add_argument("--K", type=int, default=4, help="items per Plackett-Luce ranking")
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args(argv)

    rng = np.random.default_rng(0)
    n = args.items
    true = rng.normal(size=n)
    true -= true.mean()
    pairs = preferences.random_pairs(n, args.comparisons, rng)
    y_bt = preferences.sample_preferences(true, pairs, rng)
    y_dav = preferences.sample_preferences(true, pairs, rng, model="davidson", nu=0.5)
    y_th = preferences.sample_preferences(true, pairs, rng, model="thurstone")
    items = preferences.random_subsets(n, args.comparisons, args.K, rng)
    rankings = preferences.sample_rankings(true, items, rng)

    cases = {
        f"Bradley-Terry, {args.comparisons} pairs": lambda: preferences.fit_bradley_terry(
            pairs, y_bt, n
        ),
        f"Davidson (nu fitted), {args.comparisons} pairs": lambda: preferences.fit_davidson(
            pairs, y_dav, n
        ),
        f"Thurstone, {args.comparisons} pairs": lambda: preferences.fit_thurstone(pairs, y_th, n),
        f"Plackett-Luce, {args.comparisons} rankings of {args.K}": lambda: (
            preferences.fit_plackett_luce(rankings, n)
        ),
    }
    print(
        f"{n} items; median of {args.repeat} runs; numpy {np.__version__}, scipy "
        f"{scipy.__version__}, Python {platform.python_version()}, {platform.machine()}, "
        f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}"
    )
    print(f"| {'fit':<40} | {'median time':>11} | {'iterations':>10} | {'score RMSE':>10} |")
    print(f"|{'-' * 42}|{'-' * 12}:|{'-' * 11}:|{'-' * 11}:|")
    for name, fit in cases.items():
        seconds, result = median_time(fit, args.repeat)
        rmse = float(np.sqrt(np.mean((result.scores - true) ** 2)))
        print(f"| {name:<40} | {1e3 * seconds:8.1f} ms | {result.n_iter:>10} | {rmse:>10.3f} |")


if __name__ == "__main__":
    main()
