"""course_lib.cbf: barriers, the CBF condition, the QP filter, its closed form, invariance."""

import itertools

import numpy as np
import pytest

from course_lib import cbf


def brute_force_qp(u_ref, a, b):
    """Independent QP solver: min ||u - u_ref||^2 s.t. a u >= b by enumerating active sets."""
    best, best_cost = None, np.inf
    m = len(b)
    for r in range(m + 1):
        for active in itertools.combinations(range(m), r):
            idx = list(active)
            if idx:
                Aa, ba = a[idx], b[idx]
                if np.linalg.matrix_rank(Aa) < len(idx):
                    continue
                lam = np.linalg.solve(Aa @ Aa.T, ba - Aa @ u_ref)
                u = u_ref + Aa.T @ lam
            else:
                u = u_ref.copy()
            if (a @ u >= b - 1e-9).all() and np.sum((u - u_ref) ** 2) < best_cost:
                best, best_cost = u, np.sum((u - u_ref) ** 2)
    return best


def random_instance(rng, m, n=2, safe=True):
    h = rng.uniform(0.05, 2.0, m) if safe else rng.normal(size=m)
    return rng.normal(size=n) * 2, h, rng.normal(size=(m, n))


# --------------------------------------------------------------------------- #
# Barriers                                                                    #
# --------------------------------------------------------------------------- #
def test_circle_barrier_values_and_gradients_by_finite_differences(rng):
    centers, radii = rng.normal(size=(3, 2)), np.array([0.5, 1.0, 0.2])
    x = rng.normal(size=2)
    h, grad = cbf.circle_barrier(x, centers, radii)
    np.testing.assert_allclose(h, np.linalg.norm(x - centers, axis=1) ** 2 - radii**2)
    eps = 1e-6
    for i in range(2):
        e = np.eye(2)[i] * eps
        fd = (
            cbf.circle_barrier(x + e, centers, radii)[0]
            - cbf.circle_barrier(x - e, centers, radii)[0]
        ) / (2 * eps)
        np.testing.assert_allclose(grad[:, i], fd, atol=1e-6)
    assert cbf.circle_barrier(centers[0], centers, radii)[0][0] == pytest.approx(-0.25)


def test_halfspace_and_combined_barriers():
    h, grad = cbf.halfspace_barrier(np.array([1.0, 2.0]), [[0.0, 1.0]], [0.5])
    np.testing.assert_allclose(h, [1.5])
    np.testing.assert_allclose(grad, [[0.0, 1.0]])
    both = cbf.combine_barriers(
        lambda x: cbf.circle_barrier(x, [[0.0, 0.0]], 1.0),
        lambda x: cbf.halfspace_barrier(x, [[1.0, 0.0]], 3.0),
    )
    h, grad = both(np.array([2.0, 0.0]))
    np.testing.assert_allclose(h, [3.0, -1.0])
    assert grad.shape == (2, 2)
    with pytest.raises(ValueError, match=r"centers must have shape \(m, n\) = \(m, 2\)"):
        cbf.circle_barrier(np.zeros(2), np.zeros((1, 3)), 1.0)


# --------------------------------------------------------------------------- #
# The filter                                                                  #
# --------------------------------------------------------------------------- #
@pytest.mark.parametrize("m", [1, 2, 4])
def test_filtered_input_keeps_the_cbf_condition_and_is_the_closest(rng, m):
    for _ in range(10):
        u_ref, h, grad_h = random_instance(rng, m)
        u = cbf.cbf_filter(u_ref, h, grad_h, 1.5)
        a, b = cbf.cbf_constraints(h, grad_h, 1.5)
        assert (grad_h @ u >= -1.5 * h - 1e-7).all()  # (4.2)
        np.testing.assert_allclose(u, brute_force_qp(u_ref, a, b), atol=1e-6)


def test_filter_returns_the_nominal_input_exactly_when_it_is_safe(rng):
    for _ in range(20):
        u_ref, h, grad_h = random_instance(rng, 3)
        grad_h = -np.sign(grad_h @ u_ref)[:, None] * grad_h * -1  # make grad_h . u_ref >= 0
        assert (grad_h @ u_ref >= 0).all()
        u = cbf.cbf_filter(u_ref, h, grad_h, 1.0)
        np.testing.assert_array_equal(u, u_ref)
        assert u is not u_ref


def test_closed_form_equals_the_qp_for_one_barrier(rng):
    n_active = 0
    for _ in range(30):
        u_ref, h, grad_h = random_instance(rng, 1, n=3, safe=False)
        u_qp = cbf.cbf_filter(u_ref, h, grad_h, 0.7)
        u_cf = cbf.project_halfspace(u_ref, h[0], grad_h[0], 0.7)
        np.testing.assert_allclose(u_cf, u_qp, atol=1e-6)
        n_active += not np.allclose(u_cf, u_ref)
        # the correction is along the gradient (the normal of the half-space)
        delta = u_cf - u_ref
        assert abs(delta @ grad_h[0]) == pytest.approx(
            np.linalg.norm(delta) * np.linalg.norm(grad_h[0]), rel=1e-9
        )
    assert 5 < n_active < 30  # both cases occurred


def test_filter_with_drift_and_input_matrix(rng):
    f, g = rng.normal(size=3), rng.normal(size=(3, 2))
    for _ in range(10):
        h, grad_h = rng.uniform(0.1, 1, 2), rng.normal(size=(2, 3))
        u_ref = rng.normal(size=2) * 3
        u = cbf.cbf_filter(u_ref, h, grad_h, 2.0, f=f, g=g)
        assert (grad_h @ (f + g @ u) >= -2.0 * h - 1e-7).all()
        a, b = cbf.cbf_constraints(h, grad_h, 2.0, f, g)
        np.testing.assert_allclose(u, brute_force_qp(u_ref, a, b), atol=1e-6)


def test_input_box_is_respected_and_changes_the_answer():
    h, grad_h = np.array([0.1]), np.array([[-1.0, 0.0]])  # needs u_0 <= 0.1
    u_ref = np.array([1.0, 3.0])
    np.testing.assert_allclose(cbf.cbf_filter(u_ref, h, grad_h, 1.0), [0.1, 3.0], atol=1e-7)
    u = cbf.cbf_filter(u_ref, h, grad_h, 1.0, u_min=-1.0, u_max=1.0)
    np.testing.assert_allclose(u, [0.1, 1.0], atol=1e-7)


def test_infeasible_filters_say_so():
    grad_h = np.array([[-1.0, 0.0], [1.0, 0.0]])
    with pytest.raises(cbf.CBFInfeasibleError, match="infeasible"):
        cbf.cbf_filter(np.ones(2), np.array([-1.0, -1.0]), grad_h, 1.0)
    with pytest.raises(cbf.CBFInfeasibleError, match="input box"):
        cbf.cbf_filter(
            np.ones(2), np.array([-0.5]), np.array([[1.0, 0.0]]), 1.0, u_min=-0.1, u_max=0.1
        )
    with pytest.raises(cbf.CBFInfeasibleError, match="cannot change h"):
        cbf.project_halfspace(np.ones(2), -1.0, np.zeros(2), 1.0)
    assert issubclass(cbf.CBFInfeasibleError, ValueError)


def test_bad_arguments_raise_value_errors():
    with pytest.raises(ValueError, match="alpha must be > 0"):
        cbf.cbf_filter(np.ones(2), np.ones(1), np.ones((1, 2)), 0.0)
    with pytest.raises(ValueError, match="same m"):
        cbf.cbf_filter(np.ones(2), np.ones(2), np.ones((1, 2)), 1.0)
    with pytest.raises(ValueError, match="u_ref has p = 3"):
        cbf.cbf_filter(np.ones(3), np.ones(1), np.ones((1, 2)), 1.0)
    with pytest.raises(ValueError, match="one barrier"):
        cbf.project_halfspace(np.ones(2), np.ones(2), np.ones((2, 2)), 1.0)
    with pytest.raises(ValueError, match="u_min must be <= u_max"):
        cbf.cbf_filter(np.ones(2), np.ones(1), -np.ones((1, 2)), 1.0, u_min=1.0, u_max=0.0)


# --------------------------------------------------------------------------- #
# Rollouts and forward invariance                                             #
# --------------------------------------------------------------------------- #
CENTERS = np.array([[2.0, 0.1], [3.6, -0.9], [3.4, 1.2]])
RADII = np.array([0.8, 0.5, 0.6])


def _obstacles(x):
    return cbf.circle_barrier(x, CENTERS, RADII)


def test_nominal_controller_alone_enters_the_obstacle():
    out = cbf.rollout(
        [0.0, 0.0],
        cbf.go_to_goal([5.0, 0.0], speed=1.0),
        0.05,
        150,
        barrier=_obstacles,
        method="none",
    )
    assert out.H.min() < -0.3
    np.testing.assert_array_equal(out.U, out.U_ref)


def test_filtered_rollouts_from_random_safe_starts_stay_safe():
    rng = np.random.default_rng(2024)
    starts = rng.uniform([-1, -2], [1, 2], size=(6, 2))
    for x0 in starts:
        goal = rng.uniform([5, -1.5], [6, 1.5])
        alpha, dt = 2.0, 0.05
        out = cbf.rollout(
            x0, cbf.go_to_goal(goal, speed=1.5), dt, 120, barrier=_obstacles, alpha=alpha
        )
        assert out.X.shape == (121, 2) and out.H.shape == (121, 3)
        assert out.H.min() >= -1e-7, f"start {x0}: h fell to {out.H.min():.3g}"
        # discrete-time decay bound (4.5): h(x_{t+1}) >= (1 - alpha dt) h(x_t)
        assert (out.H[1:] >= (1 - alpha * dt) * out.H[:-1] - 1e-7).all()
        for x, u in zip(out.X[:-1], out.U, strict=True):  # every applied input keeps (4.2)
            h, grad_h = _obstacles(x)
            assert (grad_h @ u >= -alpha * h - 1e-7).all()


def test_closed_form_rollout_equals_the_qp_rollout_for_one_obstacle():
    def one(x):
        return cbf.circle_barrier(x, CENTERS[:1], RADII[:1])

    ctrl = cbf.go_to_goal([5.0, 0.0], speed=1.0)
    qp = cbf.rollout([0.0, 0.0], ctrl, 0.05, 100, barrier=one, alpha=1.0)
    cf = cbf.rollout([0.0, 0.0], ctrl, 0.05, 100, barrier=one, alpha=1.0, method="closed_form")
    np.testing.assert_allclose(cf.X, qp.X, atol=1e-6)
    assert cf.H.min() >= 0


def test_go_to_goal_caps_the_speed_and_rollout_checks_arguments():
    ctrl = cbf.go_to_goal([3.0, 4.0], gain=2.0, speed=1.0)
    assert np.linalg.norm(ctrl(np.zeros(2))) == pytest.approx(1.0)
    np.testing.assert_allclose(ctrl(np.array([3.0, 3.9])), [0.0, 0.2])
    with pytest.raises(ValueError, match="dt must be > 0"):
        cbf.rollout([0.0, 0.0], ctrl, 0.0, 10)
    with pytest.raises(ValueError, match="method must be"):
        cbf.rollout([0.0, 0.0], ctrl, 0.1, 10, method="clip")


def test_enumerated_active_sets_agree_with_the_cvxpy_qp(rng):
    for m in (1, 2, 3, 5):
        for _ in range(5):
            u_ref, h, grad_h = random_instance(rng, m, n=3)
            u_qp = cbf.cbf_filter(u_ref, h, grad_h, 1.3)
            u_en = cbf.cbf_filter(u_ref, h, grad_h, 1.3, solver="enumerate")
            np.testing.assert_allclose(u_en, u_qp, atol=1e-8)
    with pytest.raises(ValueError, match="no input box"):
        cbf.cbf_filter(
            np.ones(2), np.array([-1.0]), np.ones((1, 2)), 1.0, u_max=1.0, solver="enumerate"
        )
    with pytest.raises(cbf.CBFInfeasibleError, match="infeasible"):
        cbf.cbf_filter(
            np.ones(2),
            np.array([-1.0, -1.0]),
            np.array([[-1.0, 0.0], [1.0, 0.0]]),
            1.0,
            solver="enumerate",
        )


def test_margin_tightens_the_condition_by_its_amount():
    h, grad_h = np.array([0.5]), np.array([[-1.0, 0.0]])  # needs -u_0 >= -0.5 + margin
    u = cbf.cbf_filter(np.array([2.0, 1.0]), h, grad_h, 1.0, margin=0.2)
    np.testing.assert_allclose(u, [0.3, 1.0], atol=1e-8)
    a, b = cbf.cbf_constraints(h, grad_h, 1.0, margin=0.2)
    np.testing.assert_allclose(b, [-0.3])
