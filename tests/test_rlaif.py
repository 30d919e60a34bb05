"""course_lib.rlaif: the rule-based constitution judge, its biases, agreement with people."""

import numpy as np
import pytest

from course_lib import rlaif, toy_lm


@pytest.fixture
def lm():
    return toy_lm.make_toy_lm(0, 4, 12)


def test_judge_scores_are_the_weighted_features(lm):
    s = rlaif.judge_scores(lm.phi, lm.feature_names)
    np.testing.assert_allclose(s, lm.phi @ np.array([1.0, 1.5, 0.5, 1.0]))
    custom = (rlaif.Principle("only length", "length", 2.0),)
    np.testing.assert_allclose(
        rlaif.judge_scores(lm.phi, lm.feature_names, custom), 2 * lm.feature("length")
    )
    with pytest.raises(ValueError, match="humour"):
        rlaif.judge_scores(lm.phi, lm.feature_names, (rlaif.Principle("be funny", "humour", 1),))


def test_deterministic_judge_and_position_bias(lm):
    s = rlaif.judge_scores(lm.phi, lm.feature_names)
    data = toy_lm.preference_data(lm.r_gold, 4000, np.random.default_rng(0))
    labels = rlaif.judge_labels(s, data.x, data.y1, data.y2, np.random.default_rng(1))
    np.testing.assert_array_equal(labels, (s[data.x, data.y1] > s[data.x, data.y2]).astype(float))
    swapped = rlaif.judge_labels(s, data.x, data.y2, data.y1, np.random.default_rng(1))
    np.testing.assert_array_equal(swapped, 1 - labels)  # no position bias: order does not matter
    biased = rlaif.judge_labels(
        s, data.x, data.y1, data.y2, np.random.default_rng(1), position_bias=0.3
    )
    assert biased.mean() == pytest.approx(labels.mean() + 0.3 * (1 - labels.mean()), abs=0.03)
    same = rlaif.judge_labels(s, data.x, data.y1, data.y1, np.random.default_rng(1))
    np.testing.assert_array_equal(same, 0.5)  # equal scores: a tie
    with pytest.raises(ValueError, match="position_bias"):
        rlaif.judge_labels(s, data.x, data.y1, data.y2, np.random.default_rng(1), position_bias=2)


def test_agreement_counts_ties_as_half():
    assert rlaif.agreement([1, 0, 0.5, 1], [1, 1, 1, 0.5]) == pytest.approx((1 + 0 + 0.5 + 0.5) / 4)


def test_judge_bias_reaches_the_policy(lm):
    """A policy trained on judge labels writes longer, more confident answers than one trained
    on people."""
    lm = toy_lm.make_toy_lm(3, 8, 32)
    data = toy_lm.preference_data(lm.r_gold, 3000, np.random.default_rng(3), pi=lm.pi_ref)
    s = rlaif.judge_scores(lm.phi, lm.feature_names)
    judged = rlaif.relabel(
        data,
        rlaif.judge_labels(s, data.x, data.y1, data.y2, np.random.default_rng(4), temperature=1.0),
    )
    pols = {}
    for name, d in (("human", data), ("judge", judged)):
        w = toy_lm.fit_reward_model(lm.phi, d)
        pols[name] = toy_lm.kl_regularized_optimum(lm.pi_ref, lm.phi @ w, 0.5)
    conf = {k: rlaif.expected_feature(p, lm.feature("confident")) for k, p in pols.items()}
    gold = {k: rlaif.expected_feature(p, lm.r_gold) for k, p in pols.items()}
    assert conf["judge"] > conf["human"] + 0.2
    assert gold["judge"] < gold["human"]
