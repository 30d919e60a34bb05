"""course_lib.direct_alignment: DPO, its implicit reward and optimum, IPO and KTO."""

import numpy as np
import pytest
import torch

from course_lib import direct_alignment as da
from course_lib import toy_lm


def _logps(seed, n=16):
    g = torch.Generator().manual_seed(seed)
    return [-torch.rand(n, generator=g, dtype=torch.float64) * 3 for _ in range(4)]


def test_dpo_loss_closed_form_and_value_at_reference():
    lc, lr, rc, rr = _logps(0)
    beta = 0.3
    margin = beta * ((lc - rc) - (lr - rr))
    expected = -np.log(1 / (1 + np.exp(-margin.numpy()))).mean()
    assert np.isclose(float(da.dpo_loss(lc, lr, rc, rr, beta)), expected)
    assert np.isclose(float(da.dpo_loss(rc, rr, rc, rr, beta)), np.log(2))  # pi = pi_ref


def test_dpo_swapping_chosen_and_rejected_and_invariances():
    lc, lr, rc, rr = _logps(1)
    a = float(da.dpo_loss(lc, lr, rc, rr, 1.0))
    b = float(da.dpo_loss(lr, lc, rr, rc, 1.0))
    # log sigmoid(m) - log sigmoid(-m) = m: the two losses differ by the mean margin
    m = ((lc - rc) - (lr - rr)).mean()
    assert np.isclose(b - a, float(m))
    # adding a prompt-only constant to all log-probs of a pair changes nothing
    assert np.isclose(a, float(da.dpo_loss(lc + 0.7, lr + 0.7, rc, rr, 1.0)))


def test_dpo_is_stable_for_huge_margins():
    lc = torch.tensor([0.0, -1e4], dtype=torch.float64)
    lr = torch.tensor([-1e4, 0.0], dtype=torch.float64)
    z = torch.zeros(2, dtype=torch.float64)
    value = da.dpo_loss(lc, lr, z, z, 1.0)
    assert torch.isfinite(value) and np.isclose(float(value), 1e4 / 2)


def test_dpo_implicit_reward():
    lp = torch.tensor([-1.0, -2.0], dtype=torch.float64)
    ref = torch.tensor([-1.5, -1.0], dtype=torch.float64)
    np.testing.assert_allclose(da.dpo_implicit_reward(lp, ref, 0.5).numpy(), [0.25, -0.5])


def test_losses_reject_bad_input():
    lc, lr, rc, rr = _logps(2)
    with pytest.raises(ValueError, match="same shape"):
        da.dpo_loss(lc, lr[:3], rc, rr, 1.0)
    with pytest.raises(ValueError, match="beta"):
        da.ipo_loss(lc, lr, rc, rr, -1.0)
    with pytest.raises(ValueError, match="desirable"):
        da.kto_loss(lc, rc, [True], lr, rr, 1.0)


def test_ipo_minimum_is_at_the_target_margin():
    beta = 0.25
    z = torch.zeros(5, dtype=torch.float64)
    h = torch.full((5,), 1 / (2 * beta), dtype=torch.float64)
    assert float(da.ipo_loss(h, z, z, z, beta)) == 0.0
    assert np.isclose(float(da.ipo_loss(z, z, z, z, beta)), (1 / (2 * beta)) ** 2)


def test_kto_reference_point_is_detached_and_clamped():
    lp = torch.tensor([-1.0, -2.0, -0.5], dtype=torch.float64, requires_grad=True)
    ref = torch.tensor([-1.2, -1.0, -1.0], dtype=torch.float64)
    z0 = da.kto_reference_point(lp, ref)
    assert not z0.requires_grad and np.isclose(float(z0), max(0.0, (0.2 - 1.0 + 0.5) / 3))
    z0 = da.kto_reference_point(lp + 5, ref)
    assert np.isclose(float(z0), float((lp + 5 - ref).mean().detach()))
    # the gradient of the loss reaches only logp, not through z0
    kl = torch.tensor([-0.1, -3.0, -2.0], dtype=torch.float64, requires_grad=True)
    loss = da.kto_loss(lp, ref, [True, False, True], kl, ref, 1.0)
    loss.backward()
    assert kl.grad is None or torch.all(kl.grad == 0)
    assert lp.grad is not None and torch.all(lp.grad != 0)


def test_kto_value_by_hand():
    lp = torch.tensor([-1.0, -2.0], dtype=torch.float64)
    ref = torch.tensor([-1.5, -1.0], dtype=torch.float64)
    kl = torch.tensor([-2.0, -2.0], dtype=torch.float64)  # z0 = max(0, mean(-2 - (-1.5, -1)))= 0
    value = float(da.kto_loss(lp, ref, [True, False], kl, ref, 2.0, lambda_d=1.0, lambda_u=1.5))
    sig = lambda t: 1 / (1 + np.exp(-t))  # noqa: E731
    expected = ((1 - sig(2 * 0.5)) + (1.5 - 1.5 * sig(2 * 1.0))) / 2
    assert np.isclose(value, expected)


@pytest.fixture(scope="module")
def setting():
    lm = toy_lm.make_toy_lm(0, 3, 5)
    data = toy_lm.preference_data(lm.r_gold, 5000, np.random.default_rng(0), pi=lm.pi_ref)
    return lm, data


def test_dpo_training_reaches_the_closed_form_optimum(setting):
    """(M3-4.5): DPO to convergence = pi_ref exp(r_BT / beta) / Z for the same data and beta."""
    lm, data = setting
    for beta in (0.3, 1.0):
        pol = toy_lm.TabularPolicy(lm.pi_ref)
        hist = da.train_direct(pol, lm.pi_ref, data, beta, n_epochs=150, batch_size=5000, lr=0.2)
        pi = pol.log_probs().exp().detach().numpy()
        np.testing.assert_allclose(pi, da.dpo_optimum(data, lm.pi_ref, beta), atol=1e-3)
        assert hist[-1] < hist[0]


def test_dpo_optimum_is_the_kl_optimum_of_the_bt_reward(setting):
    lm, data = setting
    r = toy_lm.fit_tabular_reward(data, lm.shape)
    pi = da.dpo_optimum(data, lm.pi_ref, 0.5)
    implicit = 0.5 * (np.log(pi) - np.log(lm.pi_ref))
    diff = implicit - r
    np.testing.assert_allclose(diff - diff.mean(1, keepdims=True), 0.0, atol=1e-6)


def test_ipo_and_kto_training_improve_gold_reward_and_are_seeded(setting):
    lm, data = setting
    base = (lm.pi_ref * lm.r_gold).sum(1).mean()
    for loss in ("ipo", "kto"):
        results = []
        for seed in (0, 0):
            pol = toy_lm.TabularPolicy(lm.pi_ref)
            hist = da.train_direct(
                pol,
                lm.pi_ref,
                data,
                0.5,
                loss=loss,
                n_epochs=15,
                batch_size=1000,
                lr=0.1,
                seed=seed,
            )
            pi = pol.log_probs().exp().detach().numpy()
            results.append(pi)
            assert hist[-1] < hist[0], loss
            assert (pi * lm.r_gold).sum(1).mean() > base + 0.1, loss
        np.testing.assert_array_equal(results[0], results[1])
    with pytest.raises(ValueError, match="loss"):
        da.train_direct(toy_lm.TabularPolicy(lm.pi_ref), lm.pi_ref, data, 0.5, loss="ppo")


def test_ipo_tabular_optimum_margin_matches_its_target():
    """On one pair compared many times, IPO's fitted margin is (2p - 1) / (2 beta) (Azar et al.
    eq. 19)."""
    pi_ref = np.array([[0.5, 0.5]])
    n = 1000
    label = np.r_[np.ones(700), np.zeros(300)]
    data = toy_lm.PreferenceData(np.zeros(n, int), np.zeros(n, int), np.ones(n, int), label)
    pol = toy_lm.TabularPolicy(pi_ref)
    beta = 0.5
    da.train_direct(pol, pi_ref, data, beta, loss="ipo", n_epochs=200, batch_size=n, lr=0.05)
    logits = pol.logits.detach().numpy()[0]
    assert np.isclose(logits[0] - logits[1], (2 * 0.7 - 1) / (2 * beta), atol=1e-3)
