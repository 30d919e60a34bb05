"""course_lib.optimal_reward: the bounded Q-learner and the designer's search."""

import numpy as np
import pytest

from course_lib import optimal_reward as orw
from course_lib.envs import fish_bait as fb


def test_same_seed_same_lifetime_different_seed_differs():
    env = fb.fish_or_bait(4)
    W = np.tile(fb.OBJECTIVE_WEIGHTS, (3, 1))
    a = orw.run_lifetimes(env, W, 300, np.random.default_rng(0))
    b = orw.run_lifetimes(env, W, 300, np.random.default_rng(0))
    c = orw.run_lifetimes(env, W, 300, np.random.default_rng(1))
    np.testing.assert_array_equal(a.utility, b.utility)
    assert not np.array_equal(a.Q, c.Q)


def test_utility_counts_fish_and_bait_and_curve_ends_at_total():
    env = fb.fish_or_bait(3)
    life = orw.run_lifetimes(env, [[1.0, -0.2, 0.0]] * 4, 2000, np.random.default_rng(2))
    np.testing.assert_allclose(life.utility, life.fish + 0.04 * life.bait)
    np.testing.assert_allclose(life.curve[-1], life.utility)
    assert np.all(np.diff(life.curve, axis=0) >= 0)
    assert life.fish.min() > 0


def test_greedy_agent_without_exploration_learns_the_q_fixed_point_of_a_loop():
    env = fb.fish_or_bait(2)
    agent = orw.QLearner(alpha=1.0, gamma=0.5, epsilon=0.0)
    life = orw.run_lifetimes(env, [0.0, 1.0, 0.0], 200, np.random.default_rng(0), agent)
    assert life.bait[0] > 150  # greedy on a bait reward: eats bait nearly every step


def test_best_internal_reward_differs_from_objective_and_earns_more():
    env = fb.fish_or_bait(5)
    grid = orw.hunger_grid([0.5, 1.0, 2.0], [-0.5, -0.1, 0.04, 0.5], [0.0])
    res = orw.optimal_reward_search(env, grid, 2000, np.random.default_rng(0), n_seeds=6)
    assert res.utility.shape == (12, 6)
    assert not np.allclose(res.w_best, fb.OBJECTIVE_WEIGHTS)
    assert res.mean[res.best] > res.objective.mean() + 2 * res.objective.std()
    assert res.w_best[1] < 0.04  # it discourages eating the bait


def test_hunger_histories_depend_only_on_their_own_weights_and_seed():
    env = fb.fish_or_bait(4)
    W = np.array([[1.0, -0.1, 0.0], [1.0, 0.04, 0.0], [2.0, 0.5, -0.05]])
    batch = orw.hunger_histories(env, W, [3, 4, 5], 300)
    alone = orw.hunger_histories(env, W[1], [4], 300)
    np.testing.assert_array_equal(batch[1], alone[0])
    assert set(np.unique(batch)) <= {0, 1, 2}
    other = orw.hunger_histories(env, W[1], [6], 300)
    assert not np.array_equal(alone, other)
    long = orw.hunger_histories(env, np.tile([1.0, -0.1, 0.0], (4, 1)), range(4), 1500)
    bait_trap = orw.hunger_histories(env, np.tile(fb.OBJECTIVE_WEIGHTS, (4, 1)), range(4), 1500)
    utility = fb.OBJECTIVE_WEIGHTS[long].sum(axis=1)
    assert utility.mean() > 1.5 * fb.OBJECTIVE_WEIGHTS[bait_trap].sum(axis=1).mean()


def test_bad_input():
    env = fb.fish_or_bait(3)
    with pytest.raises(ValueError, match="one weight per hunger level"):
        orw.run_lifetimes(env, np.zeros((2, 4)), 10, np.random.default_rng(0))
    with pytest.raises(ValueError, match="n_steps"):
        orw.run_lifetimes(env, np.zeros(3), 0, np.random.default_rng(0))
    with pytest.raises(TypeError, match="Generator"):
        orw.run_lifetimes(env, np.zeros(3), 10, 0)
    with pytest.raises(ValueError, match="epsilon"):
        orw.QLearner(epsilon=1.5)
