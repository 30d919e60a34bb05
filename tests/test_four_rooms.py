"""course_lib.envs.four_rooms: layout, hallways and hallway options."""

import numpy as np
import pytest

from course_lib.envs import four_rooms


def test_layout_has_four_hallways_and_104_free_cells():
    world = four_rooms.four_rooms()
    assert world.walls.sum() == 121 - 104
    for h in four_rooms.HALLWAYS:
        assert not world.walls[world.index(*h)]


def test_hallway_options_terminate_in_their_hallway_or_outside_their_set():
    world = four_rooms.four_rooms(slip=0.2)
    opts = four_rooms.hallway_options(world)
    assert len(opts) == 8
    for o in opts:
        assert set(np.unique(o.beta)) <= {0.0, 1.0}
        assert np.all(o.beta[o.I] == 0.0)


def test_goal_on_a_wall_is_refused():
    with pytest.raises(ValueError, match="wall"):
        four_rooms.four_rooms(goal=(0, 5))
