"""course_lib.envs.fish_bait: the rules of the fish-or-bait world."""

import numpy as np
import pytest

from course_lib.envs import fish_bait as fb


def test_transitions_are_deterministic_distributions():
    env = fb.fish_or_bait(5)
    assert env.P.shape == (30, 4, 30)
    np.testing.assert_allclose(env.P.sum(axis=2), 1.0)
    assert set(np.unique(env.P)) == {0.0, 1.0}


def test_fish_needs_bait_and_uses_it_up():
    env = fb.fish_or_bait(4)
    at_fish_empty = env.index(3, fb.HUNGRY, 0)
    at_fish_carrying = env.index(3, fb.HUNGRY, 1)
    assert env.hunger[env.next_state[at_fish_empty, fb.EAT]] == fb.HUNGRY
    s2 = env.next_state[at_fish_carrying, fb.EAT]
    assert env.hunger[s2] == fb.NOT_HUNGRY and env.carrying[s2] == 0


def test_bait_can_be_carried_or_eaten_and_hunger_lasts_one_step():
    env = fb.fish_or_bait(4)
    s = env.index(0, fb.HUNGRY, 0)
    eaten = env.next_state[s, fb.EAT]
    assert env.hunger[eaten] == fb.MEDIUM
    assert env.hunger[env.next_state[eaten, fb.RIGHT]] == fb.HUNGRY
    carried = env.next_state[s, fb.CARRY]
    assert env.carrying[carried] == 1
    assert env.carrying[env.next_state[env.index(2, fb.HUNGRY, 0), fb.CARRY]] == 0  # no bait there
    moved = env.next_state[carried, fb.RIGHT]
    assert env.pos[moved] == 1 and env.carrying[moved] == 1


def test_objective_reward_pays_per_fish_and_bait():
    env = fb.fish_or_bait(3)
    R = env.reward(fb.OBJECTIVE_WEIGHTS)
    assert R[env.index(2, fb.HUNGRY, 1), fb.EAT] == 1.0
    assert R[env.index(0, fb.HUNGRY, 0), fb.EAT] == pytest.approx(0.04)
    assert R[env.index(1, fb.HUNGRY, 0), fb.LEFT] == 0.0


def test_features_and_index_round_trip():
    env = fb.fish_or_bait(5)
    for s in range(env.n_states):
        assert env.index(env.pos[s], env.hunger[s], env.carrying[s]) == s
    rich = env.features("hunger+carry")
    assert rich.shape == (30, 4, 13)
    np.testing.assert_allclose(rich[:, :, 3:].sum(axis=2), 1.0)


def test_bad_input():
    with pytest.raises(ValueError, match="length must be >= 2"):
        fb.FishBait(length=1)
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        fb.fish_or_bait().reward([1.0, 0.0])
    with pytest.raises(ValueError, match="kind"):
        fb.fish_or_bait().features("pixels")
