"""Benchmark: the M6 hot paths (options, playroom, fish-or-bait, PGRD, repeated IRL).

Run from the repository root (a plain script, not a test):

    python benchmarks/bench_m6.py

Rows (wall-clock and process-CPU milliseconds, median of ``repeat`` runs after one
warm-up call):

* ``option_model``: the exact multi-time model of one hallway option of the four-rooms
  world (121 states), one linear solve (M6-1.4);
* ``smdp_value_iteration``: primitives + 8 hallway options to tol 1e-8 (M6-1.5);
* ``intra_option_model_learning``: 8 hallway options, 10,000 steps (M6-1.6);
* ``run_intrinsic_agent``: one playroom lifetime of 5,000 steps (M6-2.1, 2.2);
* ``optimal_reward_search``: 30 hunger rewards x 10 lifetimes of 2,000 steps (M6-3.1);
* ``pgrd_gradient depth 3``: d mu / d theta on fish-or-bait (30 states, 13 features);
  target <= 5 ms;
* ``pgrd_gradient_torch depth 3``: the same by torch autograd (the check);
* ``pgrd online``: 10 agents x 1,000 OLPOMDP steps (per step: plan + gradient for 10 thetas);
* ``ellipsoid_repeated_irl``: d = 32, 400 bandit tasks (M6-5.7).
"""

from __future__ import annotations

import os
import platform
import time

import numpy as np

from course_lib import intrinsic, optimal_reward, options, pgrd, repeated_irl
from course_lib.envs import fish_bait, four_rooms, playroom


def timed(fn, repeat: int):
    fn()  # warm-up
    walls, cpus = [], []
    for _ in range(repeat):
        w0, c0 = time.perf_counter(), time.process_time()
        fn()
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
    return 1e3 * float(np.median(walls)), 1e3 * float(np.median(cpus))


def main():
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"Python {platform.python_version()}, numpy {np.__version__}, nproc {os.cpu_count()}, "
        f"1-min load average at start {load:.1f}"
    )
    world = four_rooms.four_rooms(slip=0.1, gamma=0.9)
    P, R = world.mdp.dense_P(), world.mdp.R
    hall = four_rooms.hallway_options(world)
    prim = options.primitive_options(121, 4)
    models = options.option_models(P, R, 0.9, prim + hall)
    env = fish_bait.fish_or_bait(5)
    phi = env.features("hunger+carry")
    theta = np.random.default_rng(0).normal(size=phi.shape[2])
    grid = optimal_reward.hunger_grid([0.5, 1.0, 2.0], [-0.5, -0.1, 0.0, 0.04, 0.5], [-0.05, 0.0])
    room = playroom.playroom()
    r_O = env.reward(fish_bait.OBJECTIVE_WEIGHTS)
    rng = np.random.default_rng(1)
    theta_star = rng.uniform(-1, 1, 32)
    tasks = repeated_irl.random_bandit_tasks(32, 400, rng)
    cases = [
        ("option_model (121 states)", lambda: options.option_model(P, R, 0.9, hall[0]), 20),
        ("smdp_value_iteration (4 + 8 options)", lambda: options.smdp_value_iteration(*models), 10),
        (
            "intra_option_model_learning (10k steps)",
            lambda: options.intra_option_model_learning(
                P, R, 0.9, hall, 10_000, np.random.default_rng(0), alpha=0.3
            ),
            3,
        ),
        (
            "run_intrinsic_agent (5k steps)",
            lambda: intrinsic.run_intrinsic_agent(room, 5000, np.random.default_rng(0)),
            3,
        ),
        (
            "optimal_reward_search (30 x 10 x 2k)",
            lambda: optimal_reward.optimal_reward_search(
                env, grid, 2000, np.random.default_rng(0), n_seeds=10
            ),
            3,
        ),
        ("pgrd_gradient depth 3", lambda: pgrd.pgrd_gradient(env.P, phi, theta, 0.9, 3, 0.5), 200),
        (
            "pgrd_gradient_torch depth 3",
            lambda: pgrd.pgrd_gradient_torch(env.P, phi, theta, 0.9, 3, 0.5),
            20,
        ),
        (
            "pgrd online (10 agents x 1k steps)",
            lambda: pgrd.pgrd(
                env.P,
                phi,
                r_O,
                np.r_[fish_bait.OBJECTIVE_WEIGHTS, np.zeros(10)],
                0.9,
                3,
                0.3,
                1000,
                np.random.default_rng(0),
                n_agents=10,
            ),
            3,
        ),
        (
            "ellipsoid_repeated_irl (d=32, 400 tasks)",
            lambda: repeated_irl.ellipsoid_repeated_irl(tasks, theta_star, 0.05),
            5,
        ),
    ]
    print(f"\n{'row':44s} {'wall ms':>10s} {'CPU ms':>10s}")
    for name, fn, repeat in cases:
        wall, cpu = timed(fn, repeat)
        print(f"{name:44s} {wall:10.2f} {cpu:10.2f}", flush=True)


if __name__ == "__main__":
    main()
