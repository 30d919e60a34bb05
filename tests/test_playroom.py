"""course_lib.envs.playroom: rules and salient events."""

import numpy as np
import pytest

from course_lib.envs import playroom as pr


def run(env, s, actions):
    events = []
    for a in actions:
        events.append({pr.EVENTS[e] for e in np.flatnonzero(env.events[s, a])})
        s = int(env.next_state[s, a])
    return s, events


def test_decode_index_round_trip():
    env = pr.playroom()
    for s in range(256):
        assert env.index(*env.decode(s)) == s


def test_the_monkey_needs_music_darkness_and_the_bell_in_that_order():
    env = pr.playroom()
    s, ev = run(
        env,
        env.start,
        [
            pr.OPERATE,
            pr.EYE_TO_BLOCK,
            pr.HAND_TO_EYE,
            pr.OPERATE,
            pr.EYE_TO_SWITCH,
            pr.HAND_TO_EYE,
            pr.OPERATE,
            pr.EYE_TO_BELL,
            pr.MARKER_TO_EYE,
            pr.EYE_TO_BALL,
            pr.HAND_TO_EYE,
            pr.OPERATE,
        ],
    )
    assert ev[0] == {"light on"} and ev[3] == {"music on"} and ev[6] == {"light off"}
    assert ev[-1] == {"bell", "monkey"}


def test_music_needs_light_and_the_bell_needs_the_marker():
    env = pr.playroom()
    _, ev = run(env, env.start, [pr.EYE_TO_BLOCK, pr.HAND_TO_EYE, pr.OPERATE])
    assert ev[-1] == set()  # dark: the block cannot be found
    _, ev = run(env, env.start, [pr.EYE_TO_BALL, pr.HAND_TO_EYE, pr.OPERATE])
    assert ev[-1] == set()  # marker not on the bell
    _, ev = run(
        env,
        env.start,
        [pr.EYE_TO_BELL, pr.MARKER_TO_EYE, pr.EYE_TO_BALL, pr.HAND_TO_EYE, pr.OPERATE],
    )
    assert ev[-1] == {"bell"}  # the bell rings, but the monkey only cries with music in the dark


def test_extrinsic_reward_is_the_monkey():
    env = pr.playroom()
    np.testing.assert_array_equal(env.extrinsic, env.events[:, :, pr.MONKEY])


def test_bad_input():
    with pytest.raises(ValueError, match="start"):
        pr.Playroom(start=300)
    with pytest.raises(ValueError, match="marker"):
        pr.Playroom.index(0, 0, 5, 0, 0)
