"""course_lib.reward_learning: segment returns, BT loss, fits, ensembles, queries, the loop."""

import numpy as np
import pytest
import scipy.optimize
import torch

from course_lib import mdp
from course_lib import reward_learning as rl
from course_lib.envs import gridworld


def _world(seed=0, H=6, W=6, K=5):
    rng = np.random.default_rng(seed)
    feat = rng.normal(size=(H, W, K))
    theta = rng.normal(size=K)
    theta /= np.linalg.norm(theta)
    world = gridworld.make_gridworld(H, W, rewards=feat @ theta, features=feat, slip=0.1)
    return world, theta


def _labelled(seed=0, n_pool=60, n_pairs=150, L=4, beta=3.0):
    world, theta = _world(seed)
    M = world.mdp
    rng = np.random.default_rng(seed + 1)
    states, actions = rl.sample_segments(M.P, mdp.uniform_policy(36, 4), M.rho0, n_pool, L, rng)
    pairs = np.stack([rng.integers(n_pool, size=n_pairs), rng.integers(n_pool, size=n_pairs)], 1)
    y = rl.oracle_labels(M.R, states, actions, pairs, rng, beta=beta)
    return world, theta, states, actions, pairs, y


def _numpy_objective(theta, X, y, beta, l2):
    z = beta * X @ theta
    loss = np.mean(y * np.logaddexp(0, -z) + (1 - y) * np.logaddexp(0, z))
    return loss + 0.5 * l2 * theta @ theta


# --------------------------------------------------------------------------- #
# Segment returns and the loss                                                #
# --------------------------------------------------------------------------- #
@pytest.mark.parametrize("kind", ["linear", "mlp"])
def test_segment_return_is_the_sum_of_step_rewards(kind):
    world, _, states, actions, _, _ = _labelled()
    model = rl.make_reward_model(kind, 5, seed=3)
    if kind == "linear":
        with torch.no_grad():
            model.theta.copy_(torch.arange(5, dtype=torch.float64) - 2)
    R = rl.reward_table(model, world.phi)  # (S, A)
    F = rl.step_features(world.phi, states, actions)
    with torch.no_grad():
        returns = rl.segment_returns(model, F).numpy()
    np.testing.assert_allclose(returns, R[states, actions].sum(axis=1), atol=1e-12)
    assert np.abs(returns - R[states, actions].mean(axis=1)).max() > 1e-3  # a sum, not a mean


def test_preference_loss_matches_bce_and_is_stable():
    rng = np.random.default_rng(0)
    r1, r2 = rng.normal(size=20), rng.normal(size=20)
    y = rng.choice([0.0, 0.5, 1.0], size=20)
    p = 1 / (1 + np.exp(-2.0 * (r1 - r2)))
    for eps in (0.0, 0.1):
        ys = (1 - eps) * y + eps / 2
        expected = -np.mean(ys * np.log(p) + (1 - ys) * np.log(1 - p))
        got = rl.preference_loss(
            torch.tensor(r1), torch.tensor(r2), y, beta=2.0, label_smoothing=eps
        )
        assert float(got) == pytest.approx(expected, rel=1e-12)
    big = rl.preference_loss(torch.tensor([1e3, 0.0]), torch.tensor([0.0, 1e3]), [0.0, 1.0])
    assert float(big) == pytest.approx(1e3, rel=1e-12), "loss at differences of 1e3 is |z|"
    assert float(rl.preference_loss(torch.tensor([1e3]), torch.tensor([0.0]), [1.0])) == 0.0


def test_tie_label_is_minimised_at_equal_returns():
    z = torch.tensor([0.0], dtype=torch.float64, requires_grad=True)
    loss = rl.preference_loss(z, torch.zeros(1, dtype=torch.float64), [0.5])
    loss.backward()
    assert abs(float(z.grad)) < 1e-15
    assert float(loss.detach()) == pytest.approx(np.log(2))


# --------------------------------------------------------------------------- #
# Fitting                                                                     #
# --------------------------------------------------------------------------- #
def test_linear_fit_is_the_minimiser_and_recovers_the_direction():
    world, theta_true, states, actions, pairs, y = _labelled()
    F = rl.step_features(world.phi, states, actions)
    F1, F2 = F[pairs[:, 0]], F[pairs[:, 1]]
    theta = rl.fit_reward_from_preferences(F1, F2, y, l2=1e-2)
    X = F1.sum(1) - F2.sum(1)
    ref = scipy.optimize.minimize(
        _numpy_objective,
        np.zeros(5),
        args=(X, y, 1.0, 1e-2),
        method="BFGS",
        options=dict(gtol=1e-10),
    ).x
    np.testing.assert_allclose(theta, ref, atol=1e-6)
    cos = theta @ theta_true / np.linalg.norm(theta)
    assert cos > 0.9, f"cosine with the true reward {cos:.3f}"


def test_optimisers_agree_on_the_linear_model():
    world, _, states, actions, pairs, y = _labelled()
    newton = rl.fit_reward(world.phi, states, actions, pairs, y, optimizer="newton").theta
    lbfgs = rl.fit_reward(world.phi, states, actions, pairs, y, optimizer="lbfgs").theta
    adam = rl.fit_reward(
        world.phi, states, actions, pairs, y, optimizer="adam", n_steps=1500, lr=0.05
    ).theta
    np.testing.assert_allclose(lbfgs.detach(), newton.detach(), atol=1e-5)
    np.testing.assert_allclose(adam.detach(), newton.detach(), atol=1e-2)


def test_mlp_fit_is_deterministic_and_fits_the_labels():
    world, _, states, actions, pairs, y = _labelled()
    kw = dict(kind="mlp", hidden=16, n_steps=300, lr=0.02, l2=1e-4)
    a = rl.reward_table(
        rl.fit_reward(world.phi, states, actions, pairs, y, seed=1, **kw), world.phi
    )
    b = rl.reward_table(
        rl.fit_reward(world.phi, states, actions, pairs, y, seed=1, **kw), world.phi
    )
    c = rl.reward_table(
        rl.fit_reward(world.phi, states, actions, pairs, y, seed=2, **kw), world.phi
    )
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    ret = a[states, actions].sum(1)
    acc = np.mean((ret[pairs[:, 0]] > ret[pairs[:, 1]]) == (y == 1))
    assert acc > 0.85, f"training accuracy {acc:.2f}"


def test_bootstrap_members_use_their_own_resample():
    world, _, states, actions, pairs, y = _labelled()
    members = rl.fit_ensemble(world.phi, states, actions, pairs, y, n_members=3, seed=4)
    F = rl.step_features(world.phi, states, actions)
    rng = np.random.default_rng(4)  # the documented resampling stream
    thetas = np.array([m.theta.detach().numpy() for m in members])
    for m in range(3):
        idx = rng.integers(len(y), size=len(y))
        expected = rl.fit_reward_from_preferences(F[pairs[idx, 0]], F[pairs[idx, 1]], y[idx])
        np.testing.assert_allclose(thetas[m], expected, atol=1e-8)
    assert np.abs(thetas[0] - thetas[1]).max() > 1e-3, "bootstrap members should differ"
    same = rl.fit_ensemble(world.phi, states, actions, pairs, y, n_members=3, bootstrap=False)
    same_thetas = np.array([m.theta.detach().numpy() for m in same])
    np.testing.assert_allclose(same_thetas, same_thetas[[0, 0, 0]], atol=1e-12)


# --------------------------------------------------------------------------- #
# Disagreement and query selection                                            #
# --------------------------------------------------------------------------- #
def test_disagreement_is_the_variance_and_selection_takes_the_top_k():
    world, _, states, actions, pairs, y = _labelled()
    members = rl.fit_ensemble(world.phi, states, actions, pairs[:20], y[:20], n_members=4)
    probs = rl.ensemble_probabilities(members, world.phi, states, actions, pairs)
    assert probs.shape == (4, len(pairs))
    F = rl.step_features(world.phi, states, actions)
    thetas = np.array([m.theta.detach().numpy() for m in members])
    np.testing.assert_allclose(
        rl.linear_preference_probabilities(thetas, F[pairs[:, 0]], F[pairs[:, 1]]),
        probs,
        atol=1e-12,
    )
    var = rl.disagreement(probs)
    np.testing.assert_allclose(var, ((probs - probs.mean(0)) ** 2).mean(0), atol=1e-15)
    chosen = rl.select_queries(probs, 7)
    assert len(set(chosen.tolist())) == 7
    assert var[chosen].min() >= np.sort(var)[-7] - 1e-15
    assert (np.diff(var[chosen]) <= 0).all(), "most disputed first"
    np.testing.assert_array_equal(
        rl.select_queries_by_disagreement(thetas, F[pairs[:, 0]], F[pairs[:, 1]], 7), chosen
    )
    r1 = rl.select_queries(probs, 7, method="random", rng=np.random.default_rng(0))
    r2 = rl.select_queries(probs, 7, method="random", rng=np.random.default_rng(0))
    np.testing.assert_array_equal(r1, r2)
    assert len(set(r1.tolist())) == 7


def test_bad_arguments_raise_with_names():
    with pytest.raises(ValueError, match="method"):
        rl.select_queries(np.zeros((2, 5)), 2, method="entropy")
    with pytest.raises(ValueError, match="k must lie"):
        rl.select_queries(np.zeros((2, 5)), 6)
    with pytest.raises(ValueError, match="kind"):
        rl.make_reward_model("cnn", 3)
    with pytest.raises(ValueError, match="features_1 and features_2"):
        rl.fit_reward_from_preferences(np.zeros((3, 2, 4)), np.zeros((3, 3, 4)), np.zeros(3))
    world, _, states, actions, pairs, y = _labelled()
    with pytest.raises(ValueError, match="pairs must index"):
        rl.fit_reward(world.phi, states, actions, pairs + 1000, y)
    with pytest.raises(ValueError, match="one label per pair"):
        rl.fit_reward(world.phi, states, actions, pairs, y[:-1])


# --------------------------------------------------------------------------- #
# Segments and the oracle                                                     #
# --------------------------------------------------------------------------- #
def test_segments_follow_the_dynamics_and_are_seeded():
    world, _ = _world()
    M = world.mdp
    pi = mdp.uniform_policy(36, 4)
    s1, a1 = rl.sample_segments(M.P, pi, M.rho0, 30, 4, np.random.default_rng(0), horizon=10)
    s2, a2 = rl.sample_segments(M.P, pi, M.rho0, 30, 4, np.random.default_rng(0), horizon=10)
    np.testing.assert_array_equal(s1, s2)
    np.testing.assert_array_equal(a1, a2)
    assert s1.shape == a1.shape == (30, 4)
    assert (M.P[s1[:, :-1], a1[:, :-1], s1[:, 1:]] > 0).all(), "consecutive steps are feasible"


def test_oracle_follows_bradley_terry_on_true_returns():
    world, _ = _world()
    R = world.mdp.R
    states = np.array([[0, 1], [2, 3]])
    actions = np.array([[0, 0], [1, 2]])
    ret = R[states, actions].sum(1)
    pairs = np.tile([[0, 1]], (20_000, 1))
    y = rl.oracle_labels(R, states, actions, pairs, np.random.default_rng(0), beta=2.0)
    assert y.mean() == pytest.approx(1 / (1 + np.exp(-2.0 * (ret[0] - ret[1]))), abs=0.01)
    y = rl.oracle_labels(R, states, actions, pairs[:50], np.random.default_rng(0), beta=1e6)
    np.testing.assert_array_equal(y, float(ret[0] > ret[1]))


# --------------------------------------------------------------------------- #
# The full loop                                                               #
# --------------------------------------------------------------------------- #
def test_loop_is_deterministic_reaches_true_performance_and_reports_evd():
    world, _ = _world(1, 8, 8, 6)
    M = world.mdp
    kw = dict(n_rounds=8, queries_per_round=8, oracle_beta=5.0, seed=3)
    h = rl.preference_learning(M.P, M.R, world.phi, M.rho0, M.gamma, **kw)
    h2 = rl.preference_learning(M.P, M.R, world.phi, M.rho0, M.gamma, **kw)
    np.testing.assert_array_equal(h.true_return, h2.true_return)
    np.testing.assert_array_equal(h.n_labels, 8 * np.arange(1, 9))
    assert h.normalised_return[-1] > 0.9, h.normalised_return
    _, pi_hat = mdp.value_iteration(M.P, h.R_hat, M.gamma)
    evd = mdp.expected_value_difference(M.P, M.R, pi_hat, M.rho0, M.gamma)
    assert h.evd[-1] == pytest.approx(evd, abs=1e-7)
    assert h.true_return[-1] == pytest.approx(
        mdp.policy_return(M.P, M.R, pi_hat, M.rho0, M.gamma), abs=1e-7
    )
    assert h.agreement > 0.85


@pytest.mark.slow
def test_active_queries_beat_random_ones_on_average():
    world, _ = _world(0, 10, 10, 8)
    M = world.mdp
    final = {}
    for selection in ("disagreement", "random"):
        final[selection] = np.mean(
            [
                rl.preference_learning(
                    M.P,
                    M.R,
                    world.phi,
                    M.rho0,
                    M.gamma,
                    n_rounds=6,
                    queries_per_round=5,
                    oracle_beta=5.0,
                    seed=seed,
                    selection=selection,
                ).normalised_return[-1]
                for seed in range(4)
            ]
        )
    assert final["disagreement"] > final["random"], final


def test_loop_with_an_mlp_reward_model_learns_something():
    world, _ = gridworld.random_feature_gridworld(6, 6, 4, np.random.default_rng(0))
    M = world.mdp
    h = rl.preference_learning(
        M.P, M.R, world.phi, M.rho0, M.gamma, n_rounds=3, kind="mlp", n_members=2, seed=0
    )
    assert h.R_hat.shape == (36, 4) and np.isfinite(h.R_hat).all()
    assert h.agreement > 0.8, h.agreement
    with pytest.raises(ValueError, match="selection"):
        rl.preference_learning(M.P, M.R, world.phi, M.rho0, M.gamma, selection="greedy")
