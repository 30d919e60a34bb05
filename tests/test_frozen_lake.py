"""Tests of course_lib.envs.frozen_lake: the conversion of gymnasium's FrozenLake table."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

from course_lib.envs import frozen_lake
from course_lib.envs.frozen_lake import DOWN, LEFT, RIGHT, UP

CASES = [("4x4", True), ("4x4", False), ("8x8", True), ("8x8", False)]
IDS = [f"{m}-{'slippery' if s else 'det'}" for m, s in CASES]


def _terminal_mask(map_name):
    desc = np.asarray(frozen_lake.frozen_lake(map_name).desc)
    return np.isin(desc.ravel(), ["H", "G"])


@pytest.mark.parametrize(("map_name", "slippery"), CASES, ids=IDS)
def test_shapes_dtypes_and_rows_sum_to_one(map_name, slippery):
    """P is (S, 4, S), R is (S, 4), rho0 is (S,), all float64, and every P[s, a] sums to one."""
    P, R, rho0 = frozen_lake.frozen_lake_mdp(map_name, slippery)
    S = 16 if map_name == "4x4" else 64
    assert (P.shape, R.shape, rho0.shape) == ((S, 4, S), (S, 4), (S,))
    assert P.dtype == R.dtype == rho0.dtype == np.float64
    np.testing.assert_allclose(P.sum(axis=2), 1.0, atol=1e-12, err_msg="rows of P do not sum to 1")
    assert P.min() >= 0


@pytest.mark.parametrize(("map_name", "slippery"), CASES, ids=IDS)
def test_agrees_with_gymnasium_by_sampling(map_name, slippery):
    """From every non-terminal (s, a), n steps of the real env match P[s, a] and R[s, a].

    Tolerance: an empirical frequency of n draws has standard deviation
    sqrt(p (1 - p) / n) <= 0.5 / sqrt(n) = 0.025 for n = 400; we allow 5 of them
    per entry (the seeded test is deterministic; a fresh seed would fail with
    probability ~1e-3 over all entries). Entries with P = 0 must never be drawn.
    The bugs this catches (assigning instead of accumulating, a wrong action
    order, swapped rows and columns) are off by at least 1/3.
    """
    P, R, _ = frozen_lake.frozen_lake_mdp(map_name, slippery)
    env = gymnasium.make("FrozenLake-v1", map_name=map_name, is_slippery=slippery).unwrapped
    env.reset(seed=2024)
    S, A, n = P.shape[0], P.shape[1], 400
    terminal = _terminal_mask(map_name)
    for s in np.flatnonzero(~terminal):
        for a in range(A):
            counts, reward_sum = np.zeros(S), 0.0
            for _ in range(n):
                env.s = s
                s_next, r, terminated, _, _ = env.step(a)
                counts[s_next] += 1
                reward_sum += r
                assert terminated == terminal[s_next], f"terminated flag differs at s'={s_next}"
            p = P[s, a]
            sigma = np.sqrt(p * (1 - p) / n)
            bad = np.flatnonzero(np.abs(counts / n - p) > 5 * sigma + 1e-12)
            assert bad.size == 0, (
                f"(s={s}, a={a}): gymnasium went to {bad.tolist()} with frequencies "
                f"{(counts[bad] / n).tolist()}, but P gives {p[bad].tolist()}"
            )
            r_sigma = np.sqrt(R[s, a] * (1 - R[s, a]) / n)  # rewards are 0/1 here
            assert abs(reward_sum / n - R[s, a]) <= 5 * r_sigma + 1e-12, f"R[{s}, {a}] is off"


def test_duplicate_next_states_are_accumulated():
    """At the border, gymnasium lists the same s' twice: the converter must add them up.

    State 0 (top-left corner), slippery LEFT lists (UP -> 0), (LEFT -> 0), (DOWN -> 4):
    P[0, LEFT] = {0: 2/3, 4: 1/3}. An "assign" converter would give P[0, LEFT, 0] = 1/3.
    """
    P, _, _ = frozen_lake.frozen_lake_mdp("4x4", is_slippery=True)
    np.testing.assert_allclose(P[0, LEFT, [0, 4]], [2 / 3, 1 / 3])
    np.testing.assert_allclose(P[0, UP, [0, 1]], [2 / 3, 1 / 3])  # UP, LEFT stay; RIGHT -> 1
    P8, _, _ = frozen_lake.frozen_lake_mdp("8x8", is_slippery=True)
    np.testing.assert_allclose(P8[7, RIGHT, [7, 15]], [2 / 3, 1 / 3])  # top-right corner

    table = gymnasium.make("FrozenLake-v1", map_name="4x4").unwrapped.P
    naive = np.zeros(16)
    for prob, s_next, _, _ in table[0][LEFT]:
        naive[s_next] = prob  # the bug we guard against
    assert naive[0] == pytest.approx(1 / 3), "this case no longer distinguishes += from ="


def test_deterministic_corner_stays_put():
    """Without slipping, walking into the border keeps the agent in place with probability 1."""
    P, _, _ = frozen_lake.frozen_lake_mdp("4x4", is_slippery=False)
    assert P[0, LEFT, 0] == 1.0 and P[0, UP, 0] == 1.0
    assert P[0, RIGHT, 1] == 1.0 and P[0, DOWN, 4] == 1.0


@pytest.mark.parametrize(("map_name", "slippery"), CASES, ids=IDS)
def test_terminal_states_absorbing_with_zero_reward(map_name, slippery):
    """Holes and the goal: P[s, a, s] = 1 and R[s, a] = 0; the goal pays 1 on entry only."""
    P, R, _ = frozen_lake.frozen_lake_mdp(map_name, slippery)
    terminal = np.flatnonzero(_terminal_mask(map_name))
    assert terminal.size == (5 if map_name == "4x4" else 11)
    for s in terminal:
        np.testing.assert_array_equal(P[s, :, s], 1.0, err_msg=f"terminal state {s} leaks")
        np.testing.assert_array_equal(R[s], 0.0, err_msg=f"terminal state {s} pays a reward")
    goal = P.shape[0] - 1
    np.testing.assert_allclose(R, P[:, :, goal] * (np.arange(P.shape[0]) != goal)[:, None])


def test_rho0_is_the_start_tile():
    """rho0 is a float64 point mass on the S tile (state 0 in the built-in maps)."""
    for map_name in ("4x4", "8x8"):
        _, _, rho0 = frozen_lake.frozen_lake_mdp(map_name)
        assert rho0.dtype == np.float64 and rho0[0] == 1.0 and rho0.sum() == 1.0


def test_conversion_is_deterministic():
    """Two conversions give bit-identical arrays (no randomness, no shared mutable state)."""
    first = frozen_lake.frozen_lake_mdp("8x8", True)
    second = frozen_lake.frozen_lake_mdp("8x8", True)
    for x, y in zip(first, second, strict=True):
        np.testing.assert_array_equal(x, y)
        assert x is not y


def test_custom_desc_row_major_index_and_start():
    """A custom 2x3 map: s = row * ncol + col, rho0 on S, reward for entering G."""
    P, R, rho0 = frozen_lake.frozen_lake_mdp(desc=["FFG", "SHF"], is_slippery=False)
    assert P.shape == (6, 4, 6)
    np.testing.assert_array_equal(rho0, [0, 0, 0, 1, 0, 0])  # S at (1, 0) -> 3
    assert P[3, UP, 0] == 1.0 and P[3, RIGHT, 4] == 1.0  # (1, 0) up -> (0, 0); right -> hole
    assert P[1, RIGHT, 2] == 1.0 and R[1, RIGHT] == 1.0  # (0, 1) right -> G at state 2
    assert R[5, UP] == 1.0 and R[1, LEFT] == 0.0
    np.testing.assert_array_equal(P[4, :, 4], 1.0)  # the hole is absorbing


def test_success_rate_and_reward_schedule_are_passed_through():
    """gymnasium 1.x's extra parameters reach the table; terminal rows still pay nothing."""
    P, _, _ = frozen_lake.frozen_lake_mdp("4x4", True, success_rate=0.8)
    np.testing.assert_allclose(P[6, DOWN, [10, 5, 7]], [0.8, 0.1, 0.1])  # holes at 5 and 7
    _, R, _ = frozen_lake.frozen_lake_mdp("4x4", True, reward_schedule=(1, -1, 0))
    assert R[6, DOWN] == pytest.approx(-2 / 3)  # LEFT and RIGHT slip into holes
    np.testing.assert_array_equal(R[[5, 7, 11, 12, 15]], 0.0)


def test_random_map_without_seed_is_refused():
    """map_name=None without desc would be an unseeded random map: a clear error instead."""
    with pytest.raises(ValueError, match="generate_random_map"):
        frozen_lake.frozen_lake_mdp(map_name=None)


def test_frozen_lake_bundle():
    """FrozenLake holds the MDP with its terminal mask, the map, and one-hot features."""
    lake = frozen_lake.frozen_lake("4x4", gamma=0.9)
    P, R, rho0 = frozen_lake.frozen_lake_mdp("4x4")
    np.testing.assert_array_equal(lake.mdp.P, P)
    np.testing.assert_array_equal(lake.mdp.R, R)
    assert lake.mdp.gamma == 0.9 and lake.shape == (4, 4)
    assert "".join(lake.desc.ravel()) == "SFFFFHFHFFFHHFFG"
    np.testing.assert_array_equal(lake.mdp.terminal, np.isin(lake.desc.ravel(), ["H", "G"]))
    assert lake.phi.shape == (16, 4, 16)
    np.testing.assert_array_equal(lake.phi[:, 2, :], np.eye(16))
    assert lake.feature_names[5] == "(1, 1) H"
    assert lake.index(2, 3) == 11 and lake.coords(11) == (2, 3)
    with pytest.raises(ValueError):
        lake.phi[0, 0, 0] = 5.0  # read-only


def test_frozen_lake_custom_features():
    """An (H, W, K) feature array is broadcast over actions and copied; bad shapes are refused."""
    feats = np.zeros((4, 4, 2))
    feats[..., 0] = 1.0
    feats[3, 3, 1] = 1.0
    lake = frozen_lake.frozen_lake("4x4", features=feats)
    assert lake.phi.shape == (16, 4, 2)
    np.testing.assert_array_equal(lake.phi[15, 3], [1.0, 1.0])
    feats[0, 0, 0] = 7.0
    assert lake.phi[0, 0, 0] == 1.0, "phi must not alias the caller's array"
    with pytest.raises(ValueError, match=r"\(H, W, K\) = \(4, 4, K\)"):
        frozen_lake.frozen_lake("4x4", features=np.zeros((16, 2)))
