"""course_lib.intrinsic: intrinsically motivated option creation and skill learning."""

import numpy as np
import pytest

from course_lib import intrinsic
from course_lib.envs import playroom as pr


@pytest.fixture(scope="module")
def runs():
    env = pr.playroom()
    return env, [
        intrinsic.run_intrinsic_agent(env, 3000, np.random.default_rng(s)) for s in range(3)
    ]


def test_options_are_created_at_the_first_occurrence_of_their_event(runs):
    _, lives = runs
    for life in lives:
        for e in range(6):
            hits = np.flatnonzero(life.events[:, e])
            assert life.created[e] == (hits[0] if hits.size else -1)


def test_first_event_gets_full_surprise_and_surprise_fades(runs):
    _, lives = runs
    for life in lives:
        t0 = int(life.created[pr.LIGHT_ON])
        assert life.intrinsic[t0] >= 1.0 - 1e-12
        hits = np.flatnonzero(life.events[:, pr.LIGHT_ON])
        assert life.intrinsic[hits[-20:]].mean() < 0.5 * life.intrinsic[hits[:3]].mean()


def test_easy_skills_come_first_and_are_mastered(runs):
    env, lives = runs
    for life in lives:
        assert 0 <= life.created[pr.LIGHT_ON] < life.created[pr.MUSIC_ON]  # music needs light
        assert life.skill[-1, pr.LIGHT_ON] == 1  # one OPERATE from the start state
        if life.created[pr.MONKEY] >= 0:
            assert life.created[pr.MONKEY] > max(
                life.created[pr.MUSIC_ON], life.created[pr.LIGHT_OFF]
            )


def test_skill_steps_of_a_hand_made_option():
    env = pr.playroom()
    Q = np.zeros((6, 256, 7))
    Q[pr.LIGHT_ON, :, pr.OPERATE] = 1.0
    steps = intrinsic.skill_steps(env, Q, np.eye(6, dtype=bool)[pr.LIGHT_ON])
    assert steps[pr.LIGHT_ON] == 1 and np.isinf(steps[pr.BELL_RINGS])


def test_same_seed_same_lifetime():
    env = pr.playroom()
    a = intrinsic.run_intrinsic_agent(env, 500, np.random.default_rng(9))
    b = intrinsic.run_intrinsic_agent(env, 500, np.random.default_rng(9))
    c = intrinsic.run_intrinsic_agent(env, 500, np.random.default_rng(10))
    np.testing.assert_array_equal(a.events, b.events)
    assert not np.array_equal(a.events, c.events)


def test_bad_input():
    env = pr.playroom()
    with pytest.raises(ValueError, match="alpha"):
        intrinsic.run_intrinsic_agent(env, 10, np.random.default_rng(0), alpha=0)
    with pytest.raises(TypeError, match="Generator"):
        intrinsic.run_intrinsic_agent(env, 10, 0)
