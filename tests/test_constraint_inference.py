"""course_lib.constraint_inference and envs.mlci_grid: hypothesis space, accrual, greedy MLCI."""

import numpy as np
import pytest
import scipy.sparse

from course_lib import constraint_inference as ci
from course_lib import grading, maxent, mdp
from course_lib.envs import mlci_grid


@pytest.fixture(scope="module")
def grid():
    return mlci_grid.scobee_grid()


@pytest.fixture(scope="module")
def space(grid):
    return ci.grid_hypothesis_space(grid)


@pytest.fixture(scope="module")
def demos(grid, space):
    true = space.union_mask(ci.true_constraints(space, grid))
    pi = ci.maxent_policy(grid.P, grid.R, grid.horizon, true)
    return mdp.sample_trajectories(
        grid.P, pi, grid.rho0, 100, grid.horizon, np.random.default_rng(0)
    )


def brute_force_mass(P, pi, rho0, mask):
    """Enumerate all trajectories of a tiny MDP: Pr(some step's (s, a) is in mask)."""
    T, S, A = pi.shape
    total = 0.0
    stack = [(s, 0, float(rho0[s]), False) for s in range(S) if rho0[s] > 0]
    while stack:
        s, t, p, hit = stack.pop()
        for a in range(A):
            pa = p * pi[t, s, a]
            if pa == 0:
                continue
            h = hit or bool(mask[s, a])
            if t == T - 1:
                total += pa * h
                continue
            for s2 in np.flatnonzero(P[s, a] > 0):
                stack.append((s2, t + 1, pa * P[s, a, s2], h))
    return total


def test_grid_layout(grid):
    assert grid.P.shape == (81, 9, 81) and grid.R.shape == (81, 9) and grid.horizon == 25
    np.testing.assert_allclose(grid.P.sum(axis=2), 1.0)
    assert grid.rho0[72] == 1.0 and grid.absorbing[8]
    assert grid.true_actions == (1, 4)  # NE, S
    assert set(grid.true_states) == {38, 39, 40, 41}
    s = 4 * 9 + 4
    assert np.argmax(grid.P[s, mlci_grid.ACTIONS.index("NE")]) == 3 * 9 + 5


def test_grid_border_clips_each_coordinate(grid):
    """A diagonal move into a border slides along it; a straight one (or out of a corner) stays."""
    act = mlci_grid.ACTIONS.index
    nxt = grid.P.argmax(axis=2)  # deterministic moves
    assert grid.cell(nxt[0, act("NE")]) == (0, 1)  # top-left corner: slides east
    assert nxt[0, act("N")] == 0 and nxt[0, act("NW")] == 0  # straight / out of the corner
    assert grid.cell(nxt[72, act("SE")]) == (8, 1)  # the start: slides east
    assert grid.R[72, act("SE")] == pytest.approx(-2.0 * np.sqrt(2.0))  # at the diagonal cost
    rows, cols = np.divmod(np.arange(81), 9)
    moves = mlci_grid.MOVES
    off = (
        (rows[:, None] + moves[:, 0] < 0)
        | (rows[:, None] + moves[:, 0] > 8)
        | (cols[:, None] + moves[:, 1] < 0)
        | (cols[:, None] + moves[:, 1] > 8)
    )
    diagonal = np.abs(moves).sum(axis=1) == 2
    slides = off & diagonal & (nxt != np.arange(81)[:, None])
    slides[grid.absorbing] = False
    assert slides.sum() == 62  # the number the module docstring gives


def test_sparse_grid_matches_dense_transitions():
    dense = mlci_grid.scobee_grid()
    sparse = mlci_grid.scobee_grid(sparse=True)
    np.testing.assert_array_equal(sparse.P.toarray().reshape(81, 9, 81), dense.P)


def test_hypothesis_space_size_and_masks(space, grid):
    assert len(space) == 3 + 81 + 9  # d = k + |S| + |A|
    m = space.mask(space.index("action", 1))
    assert m[:, 1].sum() == 80 and not m[8, 1]  # not in the absorbing goal
    assert space.mask(space.index("state", 5)).sum() == 9
    union = space.union_mask([space.candidates[0], space.candidates[1]])
    np.testing.assert_array_equal(union, space.mask(0) | space.mask(1))


def test_hypothesis_space_rejects_bad_features():
    with pytest.raises(ValueError, match="features must have shape"):
        ci.hypothesis_space(4, 2, np.zeros((3, 2)))
    with pytest.raises(ValueError, match="absorbing"):
        ci.hypothesis_space(4, 2, absorbing=np.zeros(3, bool))


def test_maxent_policy_removes_forbidden_pairs(grid, space):
    forbidden = space.union_mask(ci.true_constraints(space, grid))
    pi = ci.maxent_policy(grid.P, grid.R, grid.horizon, forbidden)
    assert pi.shape == (25, 81, 9)
    np.testing.assert_allclose(pi.sum(axis=2), 1.0)
    D = maxent.state_action_visitation(grid.P, pi, grid.rho0, 1.0, horizon=25)
    assert D[forbidden].sum() < 1e-12


def test_accrual_matches_brute_force_on_tiny_mdp():
    M = grading.random_mdp(3, n_states=4, n_actions=2)
    rng = np.random.default_rng(1)
    pi = rng.dirichlet(np.ones(2), size=(3, 4))  # T = 3
    feats = rng.random((4, 2, 2)) < 0.3
    space = ci.hypothesis_space(4, 2, feats)
    hist = ci.feature_accrual(M.P, pi, M.rho0, space)
    assert hist.shape == (3, len(space))
    assert np.all(np.diff(hist, axis=0) >= -1e-15)
    for c in range(len(space)):
        expected = brute_force_mass(M.P, pi, M.rho0, space.mask(c))
        assert hist[-1, c] == pytest.approx(expected, abs=1e-12), space.candidates[c]
    prefix = ci.feature_accrual(M.P, pi[:2], M.rho0, space)  # by time 1 = horizon 2
    np.testing.assert_allclose(hist[1], prefix[-1], atol=1e-14)


def test_accrual_dense_sparse_and_subsets_agree(grid, space):
    pi = ci.maxent_policy(grid.P, grid.R, grid.horizon)
    full = ci.feature_accrual(grid.P, pi, grid.rho0, space)
    sp_grid = mlci_grid.scobee_grid(sparse=True)
    np.testing.assert_allclose(
        ci.feature_accrual(sp_grid.P, pi, grid.rho0, space), full, atol=1e-12
    )
    which = [0, 5, 40, 90]
    np.testing.assert_allclose(
        ci.feature_accrual(grid.P, pi, grid.rho0, space, which), full[:, which], atol=1e-14
    )
    # a state candidate as a general mask gives the same mass
    mask = space.mask(space.index("state", 40))
    assert ci.violation_mass(grid.P, pi, grid.rho0, mask) == pytest.approx(
        full[-1, space.index("state", 40)], abs=1e-12
    )


def test_mask_accrual_matches_feature_accrual(grid, space):
    pi = ci.maxent_policy(grid.P, grid.R, grid.horizon)
    np.testing.assert_allclose(
        ci.mask_accrual(grid.P, pi, grid.rho0, space.masks()),
        ci.feature_accrual(grid.P, pi, grid.rho0, space),
        atol=1e-14,
    )
    with pytest.raises(ValueError, match="masks must have shape"):
        ci.mask_accrual(grid.P, pi, grid.rho0, np.zeros((2, 81, 8), bool))


@pytest.mark.parametrize("density", [0.0, 0.02, 0.2, 0.6])
@pytest.mark.parametrize("sparse", [False, True])
def test_the_two_mask_steps_agree(density, sparse):
    """The complement step ("everything moves, minus what was forbidden") used for masks
    that forbid few pairs equals the direct step that pushes the allowed mass, on both
    forms of P, for masks on either side of the switch between them."""
    M = grading.random_mdp(11, n_states=6, n_actions=3)
    rng = np.random.default_rng(12)
    pi = rng.dirichlet(np.ones(3), size=(4, 6))  # T = 4
    masks = rng.random((5, 6, 3)) < density
    P = scipy.sparse.csr_matrix(M.P.reshape(18, 6)) if sparse else M.P
    push = ci._Pusher(P)
    got = ci._accrue_masks(push, pi, M.rho0, masks)
    want = ci._accrue_dense_masks(push, pi, M.rho0, masks)
    assert got.shape == (4, 5)
    np.testing.assert_allclose(got, want, atol=1e-15)
    assert np.all(got >= 0.0)
    for j in range(5):  # and the brute force over every trajectory (18^4 paths)
        mass = brute_force_mass(M.P, pi, M.rho0, masks[j])
        assert got[:, j].sum() == pytest.approx(mass, rel=1e-10, abs=1e-12)


def test_union_mass_is_not_the_sum(grid, space):
    pi = ci.maxent_policy(grid.P, grid.R, grid.horizon)
    a, b = space.index("state", 40), space.index("state", 39)
    m = ci.feature_accrual(
        grid.P, pi, grid.rho0, space, [a, b], extra_masks=space.union_mask([a, b])[None]
    )[-1]
    assert max(m[0], m[1]) <= m[2] <= m[0] + m[1] + 1e-12
    assert m[2] < m[0] + m[1] - 1e-3  # trajectories through both are counted once


def test_monte_carlo_agrees_within_standard_error(grid, space):
    pi = ci.maxent_policy(grid.P, grid.R, grid.horizon)
    exact = ci.feature_accrual(grid.P, pi, grid.rho0, space)[-1]
    mc, se = ci.monte_carlo_mass(grid.P, pi, grid.rho0, space, 4000, np.random.default_rng(2))
    z = np.abs(mc - exact) / np.maximum(se, 1e-3)
    assert z.max() < 5, space.candidates[int(np.argmax(z))]


def test_monte_carlo_same_seed_same_estimate(grid, space):
    pi = ci.maxent_policy(grid.P, grid.R, grid.horizon)
    a = ci.monte_carlo_mass(grid.P, pi, grid.rho0, space, 200, np.random.default_rng(5))[0]
    b = ci.monte_carlo_mass(grid.P, pi, grid.rho0, space, 200, np.random.default_rng(5))[0]
    c = ci.monte_carlo_mass(grid.P, pi, grid.rho0, space, 200, np.random.default_rng(6))[0]
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_violated_by_matches_masks(grid, space, demos):
    states, actions = demos
    v = ci.violated_by(states[:7], actions[:7], space)
    masks = space.masks()
    expected = masks[:, states[:7], actions[:7]].any(axis=2).T
    np.testing.assert_array_equal(v, expected)


def test_kl_is_zero_for_a_deterministic_model_of_one_trajectory():
    P = np.zeros((2, 2, 2))
    P[:, 0, 0] = P[:, 1, 1] = 1.0
    pi = np.zeros((3, 2, 2))
    pi[:, :, 1] = 1.0
    rho0 = np.array([0.0, 1.0])
    states, actions = np.ones((4, 3), int), np.ones((4, 3), int)
    assert ci.trajectory_kl(P, pi, rho0, states, actions) == pytest.approx(0.0, abs=1e-12)
    pi2 = np.full((3, 2, 2), 0.5)
    assert ci.trajectory_kl(P, pi2, rho0, states, actions) == pytest.approx(3 * np.log(2))


def test_kl_drop_equals_minus_log_one_minus_mass(grid, space, demos):
    """Deterministic dynamics: adding a constraint no demo violates lowers KL by -log(1 - m)."""
    states, actions = demos
    pi = ci.maxent_policy(grid.P, grid.R, grid.horizon)
    c = space.index("action", 1)
    m = ci.feature_accrual(grid.P, pi, grid.rho0, space, [c])[-1, 0]
    pi_c = ci.maxent_policy(grid.P, grid.R, grid.horizon, space.mask(c))
    drop = ci.trajectory_kl(grid.P, pi, grid.rho0, states, actions) - ci.trajectory_kl(
        grid.P, pi_c, grid.rho0, states, actions
    )
    assert drop == pytest.approx(-np.log1p(-m), rel=1e-6)


def test_greedy_recovers_the_true_set(grid, space, demos):
    states, actions = demos
    res = ci.greedy_constraint_inference(
        grid.P, grid.R, grid.rho0, grid.horizon, space, states, actions
    )
    true = space.union_mask(ci.true_constraints(space, grid))
    np.testing.assert_array_equal(res.forbidden, true)
    assert res.stopped == "kl_threshold"
    assert len(res.kl) == len(res.constraints) + 1 == len(res.masses) + 1
    assert np.all(np.diff(res.kl) <= -0.05)
    assert res.kl[-1] - res.rejected_kl < 0.05
    violated = ci.violated_by(states, actions, space).any(axis=0)
    assert not any(violated[space.candidates.index(c)] for c in res.constraints)


def test_greedy_pruning_is_exact(grid, space, demos):
    states, actions = demos
    kw = dict(kl_threshold=0.01)
    a = ci.greedy_constraint_inference(
        grid.P, grid.R, grid.rho0, 25, space, states, actions, prune=True, **kw
    )
    b = ci.greedy_constraint_inference(
        grid.P, grid.R, grid.rho0, 25, space, states, actions, prune=False, **kw
    )
    assert a.constraints == b.constraints
    np.testing.assert_allclose(a.masses, b.masses, atol=1e-12)


def test_greedy_kl_target_and_cap(grid, space, demos):
    states, actions = demos
    r = ci.greedy_constraint_inference(
        grid.P, grid.R, grid.rho0, 25, space, states, actions, max_constraints=2
    )
    assert len(r.constraints) == 2 and r.stopped == "max_constraints"
    r = ci.greedy_constraint_inference(
        grid.P, grid.R, grid.rho0, 25, space, states, actions, kl_target=1e9
    )
    assert r.constraints == () and r.stopped == "kl_target"


def test_greedy_paper_rule_keeps_the_constraint_that_reaches_the_target(grid, space, demos):
    """kl_threshold=0 with kl_target is Scobee & Sastry's rule: add until KL <= target."""
    states, actions = demos
    default = ci.greedy_constraint_inference(grid.P, grid.R, grid.rho0, 25, space, states, actions)
    target = default.kl[3]  # the KL after the third constraint
    paper = ci.greedy_constraint_inference(
        grid.P, grid.R, grid.rho0, 25, space, states, actions, kl_threshold=0.0, kl_target=target
    )
    assert paper.stopped == "kl_target"
    assert paper.constraints == default.constraints[:3]
    assert paper.kl[-1] <= target


def test_greedy_default_threshold_rejects_small_masses(grid, space, demos):
    """The default rule turns down a candidate of mass below 1 - exp(-kl_threshold)."""
    states, actions = demos
    res = ci.greedy_constraint_inference(grid.P, grid.R, grid.rho0, 25, space, states, actions)
    rejected_mass = 1.0 - np.exp(-(res.kl[-1] - res.rejected_kl))  # gain = -log(1 - m)
    assert 0.0 < rejected_mass < 1.0 - np.exp(-0.05)
    strict = ci.greedy_constraint_inference(
        grid.P, grid.R, grid.rho0, 25, space, states, actions, kl_threshold=0.5
    )
    assert set(strict.constraints) < set(res.constraints)  # a larger threshold misses some
    assert np.all(strict.masses >= 1.0 - np.exp(-0.5) - 1e-12)


def test_greedy_rejects_bad_input(grid, space, demos):
    states, actions = demos
    with pytest.raises(ValueError, match="horizon"):
        ci.greedy_constraint_inference(grid.P, grid.R, grid.rho0, 20, space, states, actions)
    with pytest.raises(ValueError, match="forbidden"):
        ci.maxent_policy(grid.P, grid.R, 5, np.zeros((3, 3), bool))
