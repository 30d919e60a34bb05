"""course_lib.ma_gail and envs.door_game: centralised vs decentralised discriminators."""

import numpy as np
import pytest

from course_lib import gail, ma_gail, mdp
from course_lib.envs import door_game


@pytest.fixture(scope="module")
def game():
    return door_game.make_door_game()


def test_door_game_is_an_mdp_over_joint_actions(game):
    assert game.P.shape == (8, 4, 8)
    np.testing.assert_allclose(game.P.sum(axis=2), 1.0)
    np.testing.assert_allclose(game.expert_pi.sum(axis=1), 1.0)
    assert door_game.collision_rate(game, game.expert_pi) == 0.0
    # door transitions do not depend on the joint action
    for d in game.door_states:
        assert (game.P[d] == game.P[d, 0]).all()


def test_door_game_rejects_bad_probabilities():
    with pytest.raises(ValueError, match="first"):
        door_game.make_door_game((0.5, 1.0))


def test_marginals_sum_the_other_agent_out(game):
    x = mdp.occupancy_measure(game.P, game.expert_pi, game.rho0, game.gamma)
    m1 = ma_gail.marginal_occupancy(x, (2, 2), 0)
    m2 = ma_gail.marginal_occupancy(x, (2, 2), 1)
    np.testing.assert_allclose(m1.sum(axis=1), x.sum(axis=1))
    np.testing.assert_allclose(m1[:, 0], x[:, 0] + x[:, 1])  # agent 1 goes: (GO, GO), (GO, WAIT)
    np.testing.assert_allclose(m2[:, 0], x[:, 0] + x[:, 2])


def test_product_of_marginals_fools_decentralised_discriminators(game):
    """The independent policy with the expert's marginals: every D_i stays at 1/2."""
    pi = game.expert_pi
    p1 = pi.reshape(-1, 2, 2).sum(axis=2)
    p2 = pi.reshape(-1, 2, 2).sum(axis=1)
    indep = (p1[:, :, None] * p2[:, None, :]).reshape(-1, 4)
    x_E = mdp.occupancy_measure(game.P, pi, game.rho0, game.gamma)
    x = mdp.occupancy_measure(game.P, indep, game.rho0, game.gamma)
    w = ma_gail.decentralised_step([np.zeros((8, 2)), np.zeros((8, 2))], x_E, x, (2, 2), 10.0)
    assert max(np.abs(wi).max() for wi in w) < 1e-12
    wc = ma_gail.centralised_step(np.zeros((8, 4)), x_E, x, 10.0)
    assert np.abs(wc).max() > 0.05  # the centralised one sees the collisions
    assert door_game.collision_rate(game, indep) > 0.15


def test_decentralised_reward_is_additive():
    rng = np.random.default_rng(0)
    w = [rng.normal(size=(3, 2)), rng.normal(size=(3, 2))]
    r = ma_gail.decentralised_reward(w, (2, 2)).reshape(3, 2, 2)
    expected = gail.gail_reward(w[0])[:, :, None] + gail.gail_reward(w[1])[:, None]
    np.testing.assert_allclose(r, expected)


def test_centralised_recovers_coordination_decentralised_does_not(game):
    x_E = mdp.occupancy_measure(game.P, game.expert_pi, game.rho0, game.gamma)
    cen = ma_gail.ma_gail(game.P, game.rho0, game.gamma, x_E, (2, 2), centralised=True, n_iter=60)
    dec = ma_gail.ma_gail(game.P, game.rho0, game.gamma, x_E, (2, 2), centralised=False, n_iter=60)
    assert cen.tv[-1] < 0.06 < 0.12 < dec.tv[-1]
    assert door_game.collision_rate(game, cen.pi) < 0.05
    assert door_game.collision_rate(game, dec.pi) > 0.15


def test_ma_gail_rejects_mismatched_shapes(game):
    with pytest.raises(ValueError, match="joint occupancy"):
        ma_gail.ma_gail(game.P, game.rho0, game.gamma, np.ones((8, 3)), (2, 2))
