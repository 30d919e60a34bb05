"""Benchmark: one Deep MaxEnt IRL step on a 32x32 ObjectWorld (numbers: docs/benchmarks.md).

Run from the repository root (a plain script, not a test):

    python benchmarks/bench_deep_maxent.py             # all cases, well under a minute
    python benchmarks/bench_deep_maxent.py --repeat 3  # fewer repeats

Case: ObjectWorld 32x32 (1024 states, 5 actions, 40 objects, C = 2 colours,
continuous features K = 4, slip 0.3), the reward network of the lecture (MLP
4 -> 32 -> 32 -> 1, float64, Adam). One step = network forward, soft value
iteration (backward pass), forward visitation, visitation difference (1.4),
backward through the network (1.5) and the optimiser step, i.e. one call of
:func:`course_lib.deep_maxent.deep_maxent_step`. Reported as the median over
``--repeat`` runs of ``--steps`` consecutive steps, divided by ``--steps``, for

* dense ``P`` (``(S, A, S)``, 42 MB) and sparse CSR ``P`` (``(S*A, S)``);
* finite horizon ``T = 64`` (gamma 1; the 32x32 grid's diameter is 62) and
  discounted ``gamma = 0.9`` (``horizon=None``: soft value iteration to
  ``1e-8``, forward pass to a tail mass below ``1e-10``, about 240 steps each).

The network's share (forward + backward + Adam, without the MaxEnt passes) is
timed separately.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import numpy as np
import torch

from course_lib import deep_maxent, mdp
from course_lib.envs import objectworld


def median_time(fn, repeat: int) -> tuple[float, float]:
    """Median wall-clock and CPU seconds of ``fn()`` over ``repeat`` runs (after one warm-up).

    CPU time (all threads of this process) is less sensitive to other jobs on a shared
    machine than wall time.
    """
    fn()
    wall, cpu = [], []
    for _ in range(repeat):
        start, start_cpu = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    return statistics.median(wall), statistics.median(cpu)


def machine() -> str:
    return (
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} logical CPUs, "
        f"Python {platform.python_version()}, numpy {np.__version__}, torch {torch.__version__}"
        f" ({torch.get_num_threads()} torch threads), load average "
        f"{', '.join(f'{x:.1f}' for x in os.getloadavg())}"
    )


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--steps", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)

    dense = objectworld.make_objectworld(32, 40, 2, np.random.default_rng(0))
    sparse = objectworld.make_objectworld(32, 40, 2, np.random.default_rng(0), sparse=True)
    S = dense.mdp.n_states
    features = dense.continuous / 32
    _, pi_E = mdp.value_iteration(sparse.P, sparse.R, 0.9)
    demos = mdp.sample_trajectories(sparse.P, pi_E, sparse.rho0, 64, 64, np.random.default_rng(1))
    print(f"ObjectWorld 32x32: S = {S}, A = 5, K = {features.shape[1]}; {machine()}")
    print(f"median of {args.repeat} runs of {args.steps} steps, per step:", flush=True)
    for horizon, gamma in ((64, 1.0), (None, 0.9)):
        mu = deep_maxent.empirical_visitation(*demos, S, 5, gamma)
        for name, world in (("dense ", dense), ("sparse", sparse)):
            net = deep_maxent.make_reward_net(4, (32, 32), seed=0)
            opt = torch.optim.Adam(net.parameters(), lr=0.01)

            def steps(world=world, net=net, opt=opt, mu=mu, gamma=gamma, horizon=horizon):
                for _ in range(args.steps):
                    deep_maxent.deep_maxent_step(
                        net, opt, features, world.P, world.rho0, mu, gamma=gamma, horizon=horizon
                    )

            wall, cpu = (s / args.steps for s in median_time(steps, args.repeat))
            label = f"horizon T = {horizon}, gamma {gamma}" if horizon else "discounted, gamma 0.9"
            print(f"  {name} P, {label:<28} wall {1e3 * wall:8.1f} ms   cpu {1e3 * cpu:8.1f} ms")

    net = deep_maxent.make_reward_net(4, (32, 32), seed=0)
    opt = torch.optim.Adam(net.parameters(), lr=0.01)
    f = torch.as_tensor(features)
    upstream = torch.ones(S, dtype=torch.float64)

    def network_only():
        for _ in range(args.steps):
            opt.zero_grad()
            net(f).backward(gradient=upstream)
            opt.step()

    wall, cpu = (s / args.steps for s in median_time(network_only, args.repeat))
    print(
        f"  network only (forward + backward + Adam) wall {1e3 * wall:8.2f} ms   cpu "
        f"{1e3 * cpu:8.2f} ms"
    )


if __name__ == "__main__":
    main()
