"""Tests of course_lib.envs.gridworld: dynamics, rewards, features, sparse build, input checks."""

from __future__ import annotations

import time
import tracemalloc

import numpy as np
import pytest
import scipy.sparse as sp

from course_lib import mdp
from course_lib.envs import gridworld
from course_lib.envs.gridworld import DOWN, LEFT, RIGHT, UP

MAZE = dict(walls=[(1, 1), (1, 2), (3, 2)], terminal=[(3, 3), (0, 3)])


def _dense(world) -> np.ndarray:
    return world.mdp.dense_P()


@pytest.mark.parametrize("sparse", [False, True], ids=["dense", "sparse"])
@pytest.mark.parametrize("slip", [0.0, 0.3, 1.0])
def test_rows_sum_to_one(slip, sparse):
    """Every P[s, a, :] is a distribution, with walls, terminals, borders and slipping."""
    world = gridworld.make_gridworld(4, 5, slip=slip, sparse=sparse, **MAZE)
    P = _dense(world)
    assert P.shape == (20, 4, 20) and P.min() >= 0
    np.testing.assert_allclose(P.sum(axis=2), 1.0, atol=1e-12)
    assert world.mdp.is_sparse == sparse


def test_moves_borders_and_walls_without_slip():
    """Deterministic moves follow LEFT, DOWN, RIGHT, UP; borders and walls keep the agent."""
    world = gridworld.make_gridworld(3, 4, walls=[(1, 1)])
    P, s = _dense(world), world.index
    assert P[s(0, 2), LEFT, s(0, 1)] == 1 and P[s(0, 2), DOWN, s(1, 2)] == 1
    assert P[s(0, 2), RIGHT, s(0, 3)] == 1 and P[s(1, 2), UP, s(0, 2)] == 1
    assert P[s(0, 0), LEFT, s(0, 0)] == 1 and P[s(0, 0), UP, s(0, 0)] == 1  # off the grid
    assert P[s(2, 3), DOWN, s(2, 3)] == 1 and P[s(2, 3), RIGHT, s(2, 3)] == 1
    assert P[s(1, 0), RIGHT, s(1, 0)] == 1 and P[s(0, 1), DOWN, s(0, 1)] == 1  # into the wall


def test_walls_are_never_entered_nor_started_in():
    """No transition leads into a wall from outside; walls are absorbing and have rho0 = 0."""
    world = gridworld.make_gridworld(4, 5, slip=0.5, **MAZE)
    P, walls = _dense(world), world.walls
    assert walls.sum() == 3 and walls[world.index(1, 2)]
    np.testing.assert_array_equal(P[~walls][:, :, walls], 0.0)
    for w in np.flatnonzero(walls):
        np.testing.assert_array_equal(P[w, :, w], 1.0)
    np.testing.assert_array_equal(world.mdp.rho0[walls], 0.0)
    np.testing.assert_array_equal(world.mdp.R[walls], 0.0)


def test_slip_semantics():
    """slip = 0.2: the intended move has 0.8 + 0.2/4, each other move 0.2/4 (borders merge)."""
    world = gridworld.make_gridworld(3, 3, slip=0.2)
    P, s = _dense(world), world.index
    centre = P[s(1, 1), RIGHT]
    assert centre[s(1, 2)] == pytest.approx(0.85)
    np.testing.assert_allclose(centre[[s(1, 0), s(2, 1), s(0, 1)]], 0.05)
    corner = P[s(0, 0), RIGHT]  # LEFT and UP both bump into the border and stay
    np.testing.assert_allclose(corner[[s(0, 0), s(0, 1), s(1, 0)]], [0.1, 0.85, 0.05])
    uniform = _dense(gridworld.make_gridworld(3, 3, slip=1.0))[s(1, 1)]  # (A, S)
    np.testing.assert_allclose(uniform, 0.25 * (P[s(1, 1)] > 0))  # the action no longer matters


def test_terminal_cells_absorbing_zero_reward_paid_on_entry():
    """Terminal cells are absorbing with R = 0; their reward is paid on the step into them."""
    rewards = np.zeros((2, 3))
    rewards[0, 2] = 5.0  # terminal
    rewards[1, 0] = -1.0  # ordinary state reward
    world = gridworld.make_gridworld(2, 3, rewards=rewards, terminal=[(0, 2)], slip=0.4)
    P, R, g = _dense(world), world.mdp.R, world.index(0, 2)
    np.testing.assert_array_equal(P[g, :, g], 1.0)
    np.testing.assert_array_equal(R[g], 0.0)
    assert world.mdp.terminal[g] and world.mdp.terminal.sum() == 1
    expected = rewards.ravel()[:, None] * (np.arange(6) != g)[:, None] + 5.0 * P[:, :, g]
    expected[g] = 0.0
    np.testing.assert_allclose(R, expected)
    assert world.mdp.rho0[g] == 0.0


def test_corridor_values_match_closed_form():
    """1 x N corridor, reward 1 on entering the terminal right end: V[c] = gamma^(N-2-c)."""
    N, gamma = 6, 0.8
    rewards = np.zeros((1, N))
    rewards[0, -1] = 1.0
    world = gridworld.make_gridworld(1, N, rewards=rewards, terminal=[(0, N - 1)], gamma=gamma)
    V, pi = mdp.value_iteration(world.mdp.P, world.mdp.R, gamma, tol=1e-12)
    expected = np.append(gamma ** (N - 2 - np.arange(N - 1)), 0.0)
    np.testing.assert_allclose(V, expected, atol=1e-10)
    np.testing.assert_array_equal(pi[:-1].argmax(axis=1), RIGHT)


def test_rewarding_non_terminal_end_accumulates_forever():
    """A rewarding cell one can stay in (bumping the border): V[c] = gamma^(N-1-c) / (1-gamma)."""
    N, gamma = 5, 0.9
    rewards = np.zeros((1, N))
    rewards[0, -1] = 1.0
    world = gridworld.make_gridworld(1, N, rewards=rewards, gamma=gamma, sparse=True)
    V, _ = mdp.value_iteration(world.mdp.P, world.mdp.R, gamma, tol=1e-12)
    np.testing.assert_allclose(V, gamma ** (N - 1 - np.arange(N)) / (1 - gamma), atol=1e-9)


def test_rewards_broadcast_to_all_actions():
    """Without rewarded terminals, R[s, a] is exactly the state reward map."""
    rewards = np.arange(12.0).reshape(3, 4)
    R = gridworld.make_gridworld(3, 4, rewards=rewards, slip=0.1).mdp.R
    np.testing.assert_array_equal(R, np.repeat(rewards.ravel()[:, None], 4, axis=1))


@pytest.mark.parametrize("slip", [0.0, 0.1, 0.37])
def test_sparse_and_dense_builds_agree_exactly(slip):
    """The CSR (S*A, S) build holds exactly the numbers of the dense (S, A, S) build."""
    rng = np.random.default_rng(7)
    kwargs = dict(rewards=rng.normal(size=(5, 6)), slip=slip, start=(4, 0), **MAZE)
    dense = gridworld.make_gridworld(5, 6, **kwargs)
    sparse = gridworld.make_gridworld(5, 6, sparse=True, **kwargs)
    assert sp.issparse(sparse.mdp.P) and sparse.mdp.P.shape == (30 * 4, 30)
    np.testing.assert_array_equal(sparse.mdp.P.toarray().reshape(30, 4, 30), dense.mdp.P)
    np.testing.assert_array_equal(sparse.mdp.R, dense.mdp.R)
    np.testing.assert_array_equal(sparse.mdp.rho0, dense.mdp.rho0)
    assert sparse.mdp.P.nnz == np.count_nonzero(dense.mdp.P), "explicit zeros stored"


def test_large_sparse_build_is_fast_and_small():
    """A 100x100 sparse grid (10,000 states) builds in < 2 CPU s and well under 100 MB.

    The dense (S, A, S) array alone would take 3.2 GB.
    """
    features = np.ones((100, 100, 3))
    tracemalloc.start()
    start = time.process_time()
    world = gridworld.make_gridworld(
        100, 100, slip=0.1, walls=[(50, c) for c in range(90)], features=features, sparse=True
    )
    elapsed = time.process_time() - start
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert elapsed < 2.0, f"100x100 sparse build took {elapsed:.2f} CPU s"
    assert peak < 100e6, f"100x100 sparse build peaked at {peak / 1e6:.0f} MB"
    assert world.mdp.P.shape == (40_000, 10_000) and world.mdp.P.nnz <= 40_000 * 5
    assert world.phi.shape == (10_000, 4, 3)


def test_start_distribution():
    """start=None is uniform over free cells; start=(r, c) is a point mass."""
    world = gridworld.make_gridworld(4, 5, **MAZE)
    free = ~world.walls & ~world.mdp.terminal
    np.testing.assert_allclose(world.mdp.rho0, free / free.sum())
    assert free.sum() == 15
    point = gridworld.make_gridworld(4, 5, start=(2, 4), **MAZE).mdp.rho0
    assert point[2 * 5 + 4] == 1.0 and point.sum() == 1.0


def test_onehot_and_array_features():
    """One-hot phi[s, a, k] = [s == k]; an (H, W, K) array is broadcast over actions and copied."""
    world = gridworld.make_gridworld(2, 3)
    assert world.phi.shape == (6, 4, 6)
    for a in range(4):
        np.testing.assert_array_equal(world.phi[:, a], np.eye(6))
    assert world.feature_names[4] == "cell (1, 1)"
    feats = np.arange(12.0).reshape(2, 3, 2)
    world = gridworld.make_gridworld(2, 3, features=feats, feature_names=("x", "y"))
    np.testing.assert_array_equal(world.phi[4, 3], feats[1, 1])
    assert world.feature_names == ("x", "y")
    feats[1, 1] = -1.0
    assert world.phi[4, 0, 0] == 8.0, "phi must not alias the caller's array"
    with pytest.raises(ValueError):
        world.phi[0, 0, 0] = 1.0  # read-only


def test_index_coords_and_tiles():
    """index/coords are inverse row-major maps; tiles mark walls, terminals and the start."""
    world = gridworld.make_gridworld(4, 5, start=(3, 0), **MAZE)
    for s in range(20):
        assert world.index(*world.coords(s)) == s
    assert world.index(2, 3) == 13 and world.coords(13) == (2, 3)
    tiles = world.tiles()
    assert tiles[1, 1] == "#" and tiles[3, 3] == "T" and tiles[3, 0] == "S" and tiles[0, 0] == "."
    with pytest.raises(ValueError, match="outside"):
        world.index(4, 0)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(walls=[(3, 0)]), r"walls contains \(3, 0\), which is outside the 3x3 grid"),
        (dict(terminal=[(0, -1)]), "outside the 3x3 grid"),
        (dict(walls=[(1, 1)], start=(1, 1)), r"start \(1, 1\) is a wall"),
        (dict(terminal=[(0, 0)], start=(0, 0)), "is a terminal cell"),
        (dict(walls=[(1, 1)], terminal=[(1, 1)]), "both a wall and terminal"),
        (dict(features=np.zeros((3, 2, 4))), r"features must have shape \(H, W, K\) = \(3, 3, K\)"),
        (dict(features="tabular"), 'features must be "onehot"'),
        (dict(rewards=np.zeros(9)), r"rewards must be an \(H, W\) = \(3, 3\) map"),
        (dict(slip=1.5), r"slip is a probability and must lie in \[0, 1\]"),
        (dict(walls=[(r, c) for r in range(3) for c in range(3)]), "no cell to start in"),
    ],
)
def test_bad_inputs_are_rejected_with_clear_messages(kwargs, message):
    """Each inconsistent input raises a ValueError that names the problem."""
    with pytest.raises(ValueError, match=message):
        gridworld.make_gridworld(3, 3, **kwargs)


def test_onehot_on_a_big_grid_is_refused():
    """One-hot features of a 100x100 grid would be 4e8 entries: refused with a hint."""
    with pytest.raises(ValueError, match=r"one-hot is for small grids.*\(H, W, K\)"):
        gridworld.make_gridworld(100, 100, sparse=True)


def test_random_feature_gridworld():
    """Colour features are one-hot per cell and R = phi @ theta_true exactly."""
    world, theta = gridworld.random_feature_gridworld(6, 7, 4, np.random.default_rng(3))
    assert world.phi.shape == (42, 4, 4) and theta.shape == (4,)
    np.testing.assert_array_equal(world.phi.sum(axis=2), 1.0)
    np.testing.assert_allclose(world.mdp.R, world.phi @ theta, atol=1e-15)
    assert world.feature_names == ("colour 0", "colour 1", "colour 2", "colour 3")
    assert world.mdp.P[0, RIGHT, 1] == pytest.approx(0.925)  # default slip 0.1
    assert len(np.unique(world.phi[:, 0].argmax(axis=1))) > 1


def test_random_feature_gridworld_seeding():
    """Same seed, same world and theta (dense or sparse); another seed, another world."""
    w1, t1 = gridworld.random_feature_gridworld(5, 5, 3, np.random.default_rng(11))
    w2, t2 = gridworld.random_feature_gridworld(5, 5, 3, np.random.default_rng(11), sparse=True)
    w3, t3 = gridworld.random_feature_gridworld(5, 5, 3, np.random.default_rng(12))
    np.testing.assert_array_equal(t1, t2)
    np.testing.assert_array_equal(w1.phi, w2.phi)
    np.testing.assert_array_equal(w1.mdp.R, w2.mdp.R)
    assert not np.array_equal(t1, t3) and not np.array_equal(w1.phi, w3.phi)
    with pytest.raises(TypeError, match="Generator"):
        gridworld.random_feature_gridworld(5, 5, 3, 11)
