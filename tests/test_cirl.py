"""course_lib.cirl: the Boltzmann human, the robot's belief update, pedagogic demonstrations."""

import itertools

import numpy as np
import pytest
import scipy.sparse as sp

from course_lib import cirl, grading, mdp
from course_lib.envs import gridworld


def random_Q(rng, M=4, S=5, A=3, scale=2.0):
    return scale * rng.normal(size=(M, S, A))


def naive_posterior(prior, Q, beta, states, actions):
    """Independent reference: products of probabilities, no logs (fine for small beta * Q)."""
    post = np.array(prior, dtype=float)
    for s, a in zip(np.ravel(states), np.ravel(actions), strict=True):
        e = np.exp(beta * Q[:, s, :])  # (M, A)
        post = post * e[:, a] / e.sum(axis=1)
    return post / post.sum()


# --------------------------------------------------------------------------- #
# The human model                                                             #
# --------------------------------------------------------------------------- #
def test_human_log_policy_is_a_distribution_over_actions(rng):
    Q = random_Q(rng)
    logpi = cirl.human_log_policy(Q, 3.0)
    assert grading.distribution_message(np.exp(logpi), "pi", atol=1e-12) is None
    ratio = logpi[:, :, 0] - logpi[:, :, 1]
    np.testing.assert_allclose(ratio, 3.0 * (Q[:, :, 0] - Q[:, :, 1]), atol=1e-12)


def test_human_log_policy_limits(rng):
    Q = random_Q(rng)
    np.testing.assert_allclose(cirl.human_log_policy(Q, 0.0), np.log(1 / 3), atol=1e-15)
    logpi = cirl.human_log_policy(Q, 1e6)  # beta Q ~ 1e6: would overflow without logsumexp
    assert np.all(np.isfinite(logpi.max(axis=-1)))
    greedy = np.exp(logpi).argmax(axis=-1)
    np.testing.assert_array_equal(greedy, Q.argmax(axis=-1))
    np.testing.assert_allclose(np.exp(logpi).max(axis=-1), 1.0, atol=1e-12)


def test_human_q_values_are_bellman_optimal(random_mdp, rng):
    M = random_mdp(6, 3, gamma=0.8, seed=4)
    phi = rng.normal(size=(6, 3, 2))
    Theta = rng.normal(size=(3, 2))
    Q = cirl.human_q_values(M.P, phi, Theta, 0.8)
    assert Q.shape == (3, 6, 3)
    for m in range(3):
        R = phi @ Theta[m]
        assert grading.bellman_optimality_message(M.P, R, 0.8, Q[m].max(axis=1), atol=1e-8) is None
        np.testing.assert_allclose(
            Q[m], mdp.bellman_backup(M.P, R, 0.8, Q[m].max(axis=1)), atol=1e-9
        )
        V_ref, _ = mdp.value_iteration(M.P, R, 0.8, tol=1e-11)
        np.testing.assert_allclose(Q[m].max(axis=1), V_ref, atol=1e-9)
    sparse_P = sp.csr_matrix(M.P.reshape(18, 6))
    np.testing.assert_allclose(cirl.human_q_values(sparse_P, phi, Theta, 0.8), Q, atol=1e-8)


# --------------------------------------------------------------------------- #
# Belief update                                                               #
# --------------------------------------------------------------------------- #
def test_belief_update_closed_form_one_step():
    # one state, two actions; theta_0 prefers action 0 by 1, theta_1 prefers action 1 by 1
    Q = np.array([[[1.0, 0.0]], [[0.0, 1.0]]])  # (M=2, S=1, A=2)
    prior = np.array([0.25, 0.75])
    beta = np.log(3.0)  # P(preferred action) = 3/4
    post = cirl.belief_update(prior, Q, beta, 0, 0)
    # P(a=0 | theta_0) = 3/4, P(a=0 | theta_1) = 1/4: posterior ∝ (0.25 * 0.75, 0.75 * 0.25)
    np.testing.assert_allclose(post, [0.5, 0.5], atol=1e-12)
    post2 = cirl.belief_update(prior, Q, beta, [0, 0], [0, 0])
    np.testing.assert_allclose(post2, [0.75, 0.25], atol=1e-12)


def test_belief_update_agrees_with_a_naive_implementation(rng):
    Q = random_Q(rng, M=5, S=6, A=4)
    prior = rng.dirichlet(np.ones(5))
    states, actions = rng.integers(6, size=7), rng.integers(4, size=7)
    post = cirl.belief_update(prior, Q, 0.7, states, actions)
    np.testing.assert_allclose(post, naive_posterior(prior, Q, 0.7, states, actions), atol=1e-12)
    assert abs(post.sum() - 1) < 1e-12


def test_uniform_likelihood_leaves_the_prior_unchanged(rng):
    Q1 = rng.normal(size=(1, 5, 3))
    Q = np.repeat(Q1, 4, axis=0)  # every candidate predicts the same actions
    prior = rng.dirichlet(np.ones(4))
    post = cirl.belief_update(prior, Q, 2.0, rng.integers(5, size=6), rng.integers(3, size=6))
    np.testing.assert_allclose(post, prior, atol=1e-12)
    post0 = cirl.belief_update(prior, random_Q(rng), 0.0, [1, 2], [0, 2])  # beta = 0: no info
    np.testing.assert_allclose(post0, prior, atol=1e-12)


def test_sequential_updates_equal_the_batch_update_and_the_trajectory(rng):
    Q = random_Q(rng, M=6, S=5, A=3)
    prior = rng.dirichlet(np.ones(6))
    states, actions = rng.integers(5, size=8), rng.integers(3, size=8)
    b = prior
    for s, a in zip(states, actions, strict=True):
        b = cirl.belief_update(b, Q, 1.5, s, a)
    batch = cirl.belief_update(prior, Q, 1.5, states, actions)
    np.testing.assert_allclose(b, batch, atol=1e-12)
    traj = cirl.belief_trajectory(prior, Q, 1.5, states, actions)
    assert traj.shape == (9, 6)
    np.testing.assert_allclose(traj[0], prior, atol=1e-15)
    np.testing.assert_allclose(traj[-1], batch, atol=1e-12)
    np.testing.assert_allclose(
        traj[3], cirl.belief_update(prior, Q, 1.5, states[:3], actions[:3]), atol=1e-12
    )


def test_belief_update_is_stable_for_large_beta_q(rng):
    Q = 1000.0 * random_Q(rng, M=4, S=5, A=3)
    prior = np.full(4, 0.25)
    s = 2
    a = int(Q[1, s].argmax())  # the action candidate 1 would take
    post = cirl.belief_update(prior, Q, 50.0, s, a)
    assert np.all(np.isfinite(post)) and abs(post.sum() - 1) < 1e-12
    agree = Q[:, s].argmax(axis=1) == a  # candidates whose greedy action is a
    assert post[agree].sum() > 1 - 1e-9 and post[1] > 0.2


def test_zero_prior_mass_stays_zero(rng):
    Q = random_Q(rng)
    prior = np.array([0.0, 0.5, 0.5, 0.0])
    post = cirl.belief_update(prior, Q, 1.0, [0, 1, 4], [2, 0, 1])
    assert post[0] == 0.0 and post[3] == 0.0 and abs(post.sum() - 1) < 1e-12


def test_log_posteriors_match_belief_update(rng):
    Q = random_Q(rng, M=3, S=4, A=2)
    prior = rng.dirichlet(np.ones(3))
    cs, ca = rng.integers(4, size=(10, 5)), rng.integers(2, size=(10, 5))
    lp = cirl.log_posteriors(prior, Q, 2.0, cs, ca)
    assert lp.shape == (10, 3)
    for c in (0, 4, 9):
        np.testing.assert_allclose(
            np.exp(lp[c]), cirl.belief_update(prior, Q, 2.0, cs[c], ca[c]), atol=1e-12
        )


@pytest.mark.parametrize(
    "prior, Q_shape, states, actions, match",
    [
        ([0.5, 0.6], (2, 3, 2), [0], [0], "prior sums to"),
        ([0.5, 0.5], (3, 3, 2), [0], [0], r"prior must have shape \(S,\) = \(3,\)"),
        ([0.5, 0.5], (2, 3), [0], [0], r"Q must have shape \(M, S, A\)"),
        ([0.5, 0.5], (2, 3, 2), [0, 1], [0], "same shape"),
        ([0.5, 0.5], (2, 3, 2), [3], [0], r"states must lie in \[0, 3\)"),
        ([0.5, 0.5], (2, 3, 2), [0.0], [0], "integer"),
    ],
)
def test_belief_update_rejects_bad_input(prior, Q_shape, states, actions, match):
    with pytest.raises(ValueError, match=match):
        cirl.belief_update(prior, np.zeros(Q_shape), 1.0, states, actions)


def test_belief_update_rejects_negative_beta():
    with pytest.raises(ValueError, match="beta"):
        cirl.belief_update([0.5, 0.5], np.zeros((2, 3, 2)), -1.0, 0, 0)


# --------------------------------------------------------------------------- #
# Demonstrations                                                              #
# --------------------------------------------------------------------------- #
def test_enumerate_demonstrations_follows_the_dynamics():
    world = gridworld.make_gridworld(3, 3)
    P = world.mdp.P
    states, actions = cirl.enumerate_demonstrations(P, 4, 3)
    assert states.shape == actions.shape == (64, 3)
    assert len({tuple(a) for a in actions}) == 64
    np.testing.assert_array_equal(actions, list(itertools.product(range(4), repeat=3)))
    np.testing.assert_array_equal(states[:, 0], 4)
    for t in range(2):
        probs = P[states[:, t], actions[:, t], states[:, t + 1]]
        np.testing.assert_array_equal(probs, 1.0)


def test_enumerate_demonstrations_refuses_stochastic_dynamics():
    world = gridworld.make_gridworld(3, 3, slip=0.2)
    with pytest.raises(ValueError, match="deterministic"):
        cirl.enumerate_demonstrations(world.mdp.P, 0, 2)


def test_expert_demonstration_is_greedy_and_a_candidate():
    p = cirl.make_navigation_problem(3)
    Q_true = p.Q[p.true_index]
    states, actions = cirl.expert_demonstration(Q_true, p.world.mdp.P, p.start, p.horizon)
    np.testing.assert_array_equal(actions, Q_true[states].argmax(axis=1))
    cs, ca = cirl.enumerate_demonstrations(p.world.mdp.P, p.start, p.horizon)
    match = np.flatnonzero((ca == actions).all(axis=1))
    assert match.size == 1
    np.testing.assert_array_equal(cs[match[0]], states)


def test_pedagogic_demonstration_maximises_the_posterior_on_the_truth(rng):
    Q = random_Q(rng, M=4, S=5, A=3)
    prior = rng.dirichlet(np.ones(4))
    cs, ca = rng.integers(5, size=(30, 4)), rng.integers(3, size=(30, 4))
    c = cirl.pedagogic_demonstration(prior, Q, 1.2, cs, ca, 2)
    brute = [naive_posterior(prior, Q, 1.2, cs[i], ca[i])[2] for i in range(30)]
    assert c == int(np.argmax(brute))
    with pytest.raises(ValueError, match="true_index"):
        cirl.pedagogic_demonstration(prior, Q, 1.2, cs, ca, 4)


def test_pedagogic_beats_expert_over_seeds():
    """The paper's qualitative result (Fig. 1): instructive demos teach a better reward estimate."""
    post, err, regret = [], [], []
    for seed in range(15):
        out = cirl.compare_demonstrations(cirl.make_navigation_problem(seed))
        e, p = out["expert"][2], out["pedagogic"][2]
        assert p.posterior_true >= e.posterior_true - 1e-12  # by construction (same candidates)
        post.append(p.posterior_true - e.posterior_true)
        err.append(e.reward_error - p.reward_error)
        regret.append(e.regret - p.regret)
    assert np.mean(post) > 0.1, f"mean posterior gain {np.mean(post):.3f}"
    assert np.mean(err) > 0.05 and np.mean(np.array(err) >= 0) >= 0.8
    assert np.mean(regret) > 0 and min(regret) > -1e-9


def test_evaluate_belief_of_a_certain_robot_is_perfect():
    p = cirl.make_navigation_problem(1)
    certain = np.eye(len(p.Theta))[p.true_index]
    ev = cirl.evaluate_belief(certain, p.Theta, p.true_index, p.world)
    assert ev.posterior_true == 1.0 and ev.reward_error < 1e-12 and ev.regret < 1e-8


def test_navigation_problem_is_seeded():
    a, b, c = (cirl.make_navigation_problem(s) for s in (7, 7, 8))
    np.testing.assert_array_equal(a.Theta, b.Theta)
    np.testing.assert_array_equal(a.Q, b.Q)
    assert not np.array_equal(a.Theta, c.Theta)
    assert a.Q.shape == (8, 25, 4) and abs(a.prior.sum() - 1) < 1e-12
    with pytest.raises(ValueError):
        a.Theta[0, 0] = 1.0  # read-only
    with pytest.raises(ValueError, match="true_index"):
        cirl.CIRLProblem(a.world, a.Theta, 8, a.Q, 5.0, 12, 6, a.prior)
    with pytest.raises(ValueError, match=r"Q must have shape \(M, S, A\)"):
        cirl.CIRLProblem(a.world, a.Theta, 0, a.Q[:3], 5.0, 12, 6, a.prior)


def test_rbf_features_peak_at_the_centres():
    phi = cirl.rbf_features((4, 5), [[0, 0], [3, 4]], sigma=1.0)
    assert phi.shape == (20, 2)
    assert phi[0, 0] == 1.0 and phi[19, 1] == 1.0
    np.testing.assert_allclose(phi[1, 0], np.exp(-0.5))
