"""course_lib.envs.objectworld: dynamics, features and the non-linear reward against brute force."""

import gymnasium
import numpy as np
import pytest

from course_lib.envs import objectworld as ow


def world(seed=0, size=8, n_objects=6, n_colours=3, **kwargs):
    return ow.make_objectworld(size, n_objects, n_colours, np.random.default_rng(seed), **kwargs)


def brute_force_distances(shape, objects, n_colours):
    """Nearest-object distances by an explicit loop over cells and objects."""
    H, W = shape
    out = np.full((H * W, 2 * n_colours), 2.0 * max(H, W))
    for s in range(H * W):
        r, c = divmod(s, W)
        for row, col, inner, outer in objects:
            d = np.sqrt((r - row) ** 2 + (c - col) ** 2)
            out[s, outer] = min(out[s, outer], d)
            out[s, n_colours + inner] = min(out[s, n_colours + inner], d)
    return out


def test_transitions_are_distributions_and_dense_equals_sparse():
    dense, sparse = world(1), world(1, sparse=True)
    P = dense.P
    assert P.shape == (64, 5, 64)
    np.testing.assert_allclose(P.sum(axis=2), 1.0, atol=1e-12)
    np.testing.assert_array_equal(sparse.P.toarray().reshape(64, 5, 64), P)
    np.testing.assert_array_equal(sparse.objects, dense.objects)


def test_slip_semantics_in_an_interior_cell():
    w = world(2, slip=0.3)
    s = 3 * 8 + 4  # cell (3, 4): all four moves stay inside the grid
    succ = {ow.LEFT: s - 1, ow.DOWN: s + 8, ow.RIGHT: s + 1, ow.UP: s - 8, ow.STAY: s}
    for a, target in succ.items():
        assert w.P[s, a, target] == pytest.approx(0.7 + 0.3 / 5)
        for b, other in succ.items():
            if b != a:
                assert w.P[s, a, other] == pytest.approx(0.3 / 5)
    corner = 0  # LEFT and UP bump into the border: they stay, like STAY
    assert w.P[corner, ow.STAY, corner] == pytest.approx(0.7 + 3 * 0.3 / 5)


def test_continuous_features_match_brute_force():
    w = world(3)
    np.testing.assert_allclose(w.continuous, brute_force_distances(w.shape, w.objects, 3))
    assert w.continuous.shape == (64, 6)


def test_discrete_features_are_distance_thresholds():
    w = world(4)
    N = 8
    assert w.discrete.shape == (64, 2 * 3 * N)
    assert set(np.unique(w.discrete)) <= {0.0, 1.0}
    for j in range(6):
        for d in range(1, N + 1):
            np.testing.assert_array_equal(w.discrete[:, j * N + d - 1], w.continuous[:, j] <= d)


def test_reward_follows_levine_et_al():
    w = world(5, size=10, n_objects=8, n_colours=2)
    dist = brute_force_distances(w.shape, w.objects, 2)
    for s in range(100):
        near0, near1 = dist[s, 0] <= 3, dist[s, 1] <= 2
        expected = 1.0 if (near0 and near1) else (-1.0 if near0 else 0.0)
        assert w.reward[s] == expected, f"state {s}"
    np.testing.assert_array_equal(w.R, np.repeat(w.reward[:, None], 5, axis=1))
    assert {-1.0, 0.0, 1.0} <= set(w.reward)  # this seed has all three levels


def test_the_reward_is_not_linear_in_the_continuous_features():
    """A least-squares linear fit (with a constant) leaves much of the reward unexplained."""
    w = world(0, size=10, n_objects=8, n_colours=2)
    X = np.c_[w.continuous, np.ones(100)]
    coef, *_ = np.linalg.lstsq(X, w.reward, rcond=None)
    r2 = 1 - ((X @ coef - w.reward) ** 2).sum() / ((w.reward - w.reward.mean()) ** 2).sum()
    assert r2 < 0.6, f"R^2 of the linear fit is {r2:.2f}"


def test_objects_are_seeded_distinct_and_cover_all_outer_colours():
    a, b, c = world(7), world(7), world(8)
    np.testing.assert_array_equal(a.objects, b.objects)
    assert not np.array_equal(a.objects, c.objects)
    cells = a.objects[:, 0] * 8 + a.objects[:, 1]
    assert len(set(cells)) == len(cells)
    assert set(a.objects[:, 3]) == {0, 1, 2}


def test_feature_views_and_switching():
    w = world(9)
    assert w.phi.shape == (64, 5, 6)
    np.testing.assert_array_equal(w.phi[:, 3], w.continuous)
    d = w.with_features("discrete")
    np.testing.assert_array_equal(d.features, w.discrete)
    np.testing.assert_allclose(d.rho0, np.full(64, 1 / 64))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(n_colours=1), "n_colours"),
        (dict(n_objects=2), "n_objects"),
        (dict(slip=1.5), "slip"),
        (dict(feature_type="image"), "feature_type"),
    ],
)
def test_bad_arguments_are_named(kwargs, match):
    args = dict(size=6, n_objects=4, n_colours=3) | kwargs
    size, n_objects, n_colours = args.pop("size"), args.pop("n_objects"), args.pop("n_colours")
    with pytest.raises(ValueError, match=match):
        ow.make_objectworld(size, n_objects, n_colours, np.random.default_rng(0), **args)


def test_rng_must_be_a_generator():
    with pytest.raises(TypeError, match="Generator"):
        ow.make_objectworld(5, 3, 2, 0)


def test_objects_are_validated():
    with pytest.raises(ValueError, match="outside"):
        ow.objectworld_features((4, 4), np.array([[4, 0, 0, 0]]), 2)
    with pytest.raises(ValueError, match="colours"):
        ow.objectworld_reward((4, 4), np.array([[0, 0, 0, 5]]), 2)


def test_gymnasium_environment():
    env = gymnasium.make(ow.ENV_ID, size=5, n_objects=3, n_colours=2, seed=1)
    inner = env.unwrapped
    s0, _ = env.reset(seed=3)
    s0_again, _ = env.reset(seed=3)
    assert s0 == s0_again
    s1, reward, terminated, truncated, info = env.step(ow.STAY)
    assert reward == inner.world.reward[s0]
    assert not terminated and not truncated and info["prob"] > 0
    np.testing.assert_array_equal(inner.world.objects, world(1, 5, 3, 2).objects)
