"""Benchmark of the M3 hot paths (numbers: the M3 section at the end of docs/benchmarks.md).

Run from the repository root (a plain script, not a test):

    python benchmarks/bench_m3.py             # a few seconds
    python benchmarks/bench_m3.py --repeat 9

Cases (seeded):

* **DPO epoch** (target <= 0.5 s): one epoch of :func:`course_lib.direct_alignment.train_direct`
  over 10,000 preference pairs on the toy LM (4 prompts x 16 responses), for the tabular and
  the feature policy, with minibatches of 1,000 (10 Adam steps) and full batch (1 step);
  IPO and KTO epochs for comparison;
* the closed form (M3-3.1) and one exact RLHF policy-gradient step (M3-2.4);
* one query selection by expected information gain (1,000 particles x 200 candidates, M3-1.3)
  and one resample-move posterior update after 30 answers;
* one best-of-n sweep (11 values of n) on 8 prompts x 128 responses (M3-5.1).

Reported: median wall-clock and CPU seconds over ``--repeat`` runs after one warm-up.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import numpy as np
import torch

from course_lib import active_reward, direct_alignment, overoptimisation, toy_lm


def timed(fn, repeat: int) -> tuple[float, float]:
    """Median (wall, CPU) seconds of ``fn()`` over ``repeat`` runs after one warm-up."""
    fn()
    wall, cpu = [], []
    for _ in range(repeat):
        w0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - w0)
        cpu.append(time.process_time() - c0)
    return statistics.median(wall), statistics.median(cpu)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--pairs", type=int, default=10_000)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args(argv)

    lm = toy_lm.make_toy_lm(0, 4, 16)
    data = toy_lm.preference_data(lm.r_gold, args.pairs, np.random.default_rng(0), pi=lm.pi_ref)
    rows = []

    def epoch(policy_kind, loss, batch):
        def run():
            pol = (
                toy_lm.TabularPolicy(lm.pi_ref)
                if policy_kind == "tabular"
                else toy_lm.FeaturePolicy(lm.phi, lm.pi_ref)
            )
            direct_alignment.train_direct(
                pol, lm.pi_ref, data, 0.5, loss=loss, n_epochs=1, batch_size=batch
            )

        return run

    for kind in ("tabular", "feature"):
        for batch in (1000, args.pairs):
            rows.append(
                (
                    f"DPO epoch, {kind} policy, batch {batch}",
                    *timed(epoch(kind, "dpo", batch), args.repeat),
                )
            )
    for loss in ("ipo", "kto"):
        rows.append(
            (
                f"{loss.upper()} epoch, tabular policy, batch 1000",
                *timed(epoch("tabular", loss, 1000), args.repeat),
            )
        )

    r = lm.phi @ np.array([1.0, 0.5, 0.3, 0.0])
    rows.append(
        (
            "closed form (M3-3.1), 4 x 16",
            *timed(lambda: toy_lm.kl_regularized_optimum(lm.pi_ref, r, 0.5), args.repeat),
        )
    )
    rows.append(
        (
            "exact RLHF step (M3-2.4), feature policy",
            *timed(
                lambda: toy_lm.rlhf_exact(
                    toy_lm.FeaturePolicy(lm.phi, lm.pi_ref), r, lm.pi_ref, 0.5, n_steps=1
                ),
                args.repeat,
            ),
        )
    )

    rng = np.random.default_rng(1)
    post = active_reward.SpherePosterior(
        active_reward.sphere_samples(1000, 4, rng), np.full(1000, 1e-3)
    )
    cand = rng.normal(size=(200, 4))
    rows.append(
        (
            "IG query selection, 1000 particles x 200 candidates",
            *timed(lambda: active_reward.select_query(post, cand), args.repeat),
        )
    )
    psi = rng.normal(size=(30, 4))
    y = (rng.random(30) < 0.5).astype(float)
    rows.append(
        (
            "resample-move update after 30 answers (10 MH moves)",
            *timed(
                lambda: active_reward.resample_move(post, psi, y, np.random.default_rng(2)),
                args.repeat,
            ),
        )
    )
    big = toy_lm.make_toy_lm(0, 8, 128)
    ns = 2 ** np.arange(11)
    rows.append(
        (
            "best-of-n sweep, 11 n, 8 x 128",
            *timed(
                lambda: overoptimisation.best_of_n_sweep(big.pi_ref, big.r_gold, big.r_gold, ns),
                args.repeat,
            ),
        )
    )

    print("| case | wall s | CPU s |\n|---|---|---|")
    for name, wall, cpu in rows:
        print(f"| {name} | {wall:.4f} | {cpu:.4f} |")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"\nPython {platform.python_version()}, torch {torch.__version__}, "
        f"numpy {np.__version__}, {os.cpu_count()} CPUs, "
        f"torch threads {torch.get_num_threads()}, "
        f"1-min load average {load:.1f}"
    )


if __name__ == "__main__":
    main()
