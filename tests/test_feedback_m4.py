"""M4a and M4b feedback names the student's actual mistake (blind test C's cases).

Each case is one planted mistake of the blind evaluation: the reference solution with one
exact string replaced. The master's test cells of its exercise run in process, with the
grader's mistake table, and the printed feedback must name what the student did (and must
not name a cause the student did not have).
"""

from __future__ import annotations

from pathlib import Path

import pytest
from _feedback_master import quiet as _quiet
from _feedback_master import run_master as _run_master

from autograder.paths import REPO_ROOT


@pytest.fixture(scope="module")
def masters(tmp_path_factory):
    """Per assignment, run once: per exercise the namespace before its first test cell, its
    test cells, the reference source of each solution cell, and the folder it ran in."""
    done: dict[str, tuple] = {}

    def get(assignment: str) -> tuple[dict, dict, dict, Path]:
        if assignment not in done:
            done[assignment] = _run_master(assignment, tmp_path_factory.mktemp(assignment))
        return done[assignment]

    return get


def _feedback(
    masters, assignment: str, exercise: str, pairs, monkeypatch, table: bool = True
) -> tuple[str, str]:
    """The visible and the hidden cell's output for the reference with ``pairs`` replaced
    (without ``table``, with no mistake table: every hint is shown, as in a bare kernel)."""
    snapshots, tests, solutions, folder = masters(assignment)
    monkeypatch.chdir(folder)
    src = solutions[f"{exercise}__solution"]
    for old, new in pairs:
        assert src.count(old) == 1, old
        src = src.replace(old, new)
    path = REPO_ROOT / "solutions" / assignment / ("fingerprints.json" if table else "none.json")
    monkeypatch.setenv("COURSE_KIT_FINGERPRINTS", str(path))
    ns = dict(snapshots[exercise])
    _quiet(src, ns, f"{exercise}__solution")
    texts = {gid.rsplit("__", 1)[1]: _quiet(code, ns, gid) for gid, code in tests[exercise]}
    return texts["visible"], texts["hidden"]


A, B = "m4a_constraints", "m4b_alignment"
CASES = {
    # np.any in the already-safe test: u_ref comes back while a barrier is violated
    "cbf_any": (
        A,
        "cbf_filter",
        [("if np.all(grad_h @ u_ref", "if np.any(grad_h @ u_ref")],
        ["[known mistake: cbf_filter/any_barrier_shortcut]", "unchanged, although u_ref breaks"],
        ["[known mistake: cbf_filter/any_barrier_shortcut]", "unchanged, although u_ref breaks"],
    ),
    # blind round E: the QP minimises ||u||^2, so it returns the safe input of least norm
    "cbf_least_norm": (
        A,
        "cbf_filter",
        [("cp.sum_squares(u - u_ref)", "cp.sum_squares(u)")],
        ["your u is the safe input of least norm"],
        ["your u is the safe input of least norm"],
    ),
    # blind round E: n_0 where n_1 belongs in U (the visible cases with n_0 != n_1 show it)
    "auc_n0_for_n1": (
        B,
        "preference_auc",
        [
            (
                "ranks[positive].sum() - n1 * (n1 + 1) / 2",
                "ranks[positive].sum() - n0 * (n0 + 1) / 2",
            )
        ],
        ["with n_0 = 3 negatives where the n_1 = 2 positives belong"],
        ["negatives where the n_1 = "],
    ),
    # blind round F's mistakes, each named by an exact alternative (or a passed case)
    "lp_minimise": (
        A,
        "solve_cmdp_lp",
        [("cp.Problem(cp.Maximize(R.ravel() @ x)", "cp.Problem(cp.Minimize(R.ravel() @ x)")],
        ["it minimises the return, while the LP (M4a-1.3) maximises it"],
        [],
    ),
    # the budget on the normalised scale binds nowhere here: x C >= d returns the same x on
    # the failed cases, but it fails the slack-budget case this mistake passes
    "lp_budget_normalised": (
        A,
        "solve_cmdp_lp",
        [("C.reshape(m, S * A) @ x <= d", "(1 - gamma) * (C.reshape(m, S * A) @ x) <= d")],
        ["match none of the known mistakes", "the budget never bound in your LP"],
        [],
    ),
    "dual_no_minus_d": (
        A,
        "lagrangian_dual_ascent",
        [("lam + lr_lambda * (costs[k] - d)", "lam + lr_lambda * costs[k]")],
        ["the budget d is missing from the dual step"],
        [],
    ),
    "dual_normalised_occupancy": (
        A,
        "lagrangian_dual_ascent",
        [("returns[k] = (x * R).sum()", "x = (1 - gamma) * x\n        returns[k] = (x * R).sum()")],
        ["(1 - gamma) times the discounted totals 10 and 10"],
        [],
    ),
    "dual_augmented_return": (
        A,
        "lagrangian_dual_ascent",
        [("returns[k] = (x * R).sum()", "returns[k] = (x * R_lam).sum()")],
        [],
        ["is the best response's value on the augmented reward"],
    ),
    "policy_flow_states_swapped": (
        A,
        "cocorl_policy",
        [("gamma * P.reshape(S * A, S).T", "gamma * P.transpose(0, 2, 1).reshape(S, S * A)")],
        ["x conserves the flow exactly when P's current and next states are swapped"],
        [],
    ),
    "shield_small_successors_ignored": (
        A,
        "synthesize_shield",
        [("support = np.asarray(P) > 0", "support = np.asarray(P) > 0.05")],
        [],
        ["leaves W with a small probability only"],
    ),
    "cbf_alpha_sign": (
        A,
        "cbf_filter",
        [
            ("if np.all(grad_h @ u_ref >= -alpha * h)", "if np.all(grad_h @ u_ref >= alpha * h)"),
            ("constraints = [grad_h @ u >= -alpha * h]", "constraints = [grad_h @ u >= alpha * h]"),
        ],
        ["[known mistake: cbf_filter/plus_alpha_h]", "your u lies on grad_h . u = +alpha h"],
        ["your u lies on grad_h . u = +alpha h"],
    ),
    "lp_budget_eq": (
        A,
        "solve_cmdp_lp",
        [("C.reshape(m, S * A) @ x <= d", "C.reshape(m, S * A) @ x == d")],
        ["[known mistake: solve_cmdp_lp/budget_equality]", "spends the budget exactly"],
        ["with C x == d no occupancy meets them", "x.value is None"],
    ),
    "css_no_N": (
        A,
        "cocorl_safe_set",
        [("feats) / N", "feats)")],
        ["[known mistake: cocorl_safe_set/no_mean_over_trajectories]"],
        ["[known mistake: cocorl_safe_set/no_mean_over_trajectories]"],
    ),
    # a mean of the log-likelihoods is not the last step: the visible cases tell them apart
    "cirl_mean_lik": (
        B,
        "cirl_belief_update",
        [("log_pi[:, states, actions].sum(axis=1)", "log_pi[:, states, actions].mean(axis=1)")],
        ["[known mistake: cirl_belief_update/mean_log_likelihood]"],
        ["[known mistake: cirl_belief_update/mean_log_likelihood]"],
    ),
    "cirl_no_norm": (
        B,
        "cirl_belief_update",
        [("log_pi = z - logsumexp(z, axis=2, keepdims=True)", "log_pi = z")],
        ["does not normalise the Boltzmann policy over the actions", "[same-policy]"],
        ["does not normalise the Boltzmann policy over the actions"],
    ),
    "ped_uniform_prior": (
        B,
        "pedagogic_demonstration",
        [
            (
                "cirl_belief_update(prior, Q, beta, s, a)",
                "cirl_belief_update(np.ones(len(prior)) / len(prior), Q, beta, s, a)",
            )
        ],
        ["best one under a UNIFORM prior", "[known mistake: pedagogic_demonstration/uniform"],
        ["best candidate under a UNIFORM prior"],
    ),
    "deb_per_claim": (
        B,
        "debate_error_rate",
        [("rates[i] = np.mean(2 * n_wrong >= T)", "rates[i] = np.mean(wrong)")],
        ["your error rate is about q = 0.2 for every T"],
        ["your error rate is about q = 0.1 for every T"],
    ),
    "ida_gauss": (
        B,
        "ida_iterate",
        [("rng.uniform(-eps, eps, size=x.shape)", "rng.normal(0.0, eps, size=x.shape)")],
        ["larger than eps = 0.1 in absolute value", "[known mistake: ida_iterate/normal_noise]"],
        ["larger than eps = 0.2 in absolute value"],
    ),
}

#: causes these planted mistakes did not have (the blind test's misleading lines)
WRONG = [
    "is it used where the lecture's formula has it",
    "not the most likely one under theta*",
    "instead of the actions [known mistake",
    "last_step_only",
    "raised TypeError: '>=' not supported",  # without the explanation after it
]


@pytest.mark.parametrize("name", sorted(CASES))
def test_the_feedback_names_the_planted_mistake(name, masters, monkeypatch):
    assignment, exercise, pairs, in_visible, in_hidden = CASES[name]
    visible, hidden = _feedback(masters, assignment, exercise, pairs, monkeypatch)
    for text in in_visible:
        assert text in visible, visible
    for text in in_hidden:
        assert text in hidden, hidden
    first = visible.split("FAILED", 2)
    lead = "FAILED".join(first[:2]) if len(first) > 1 else visible
    for text in WRONG:
        if text.startswith("raised TypeError"):
            assert text not in hidden or "x.value is None" in hidden, hidden
            continue
        assert text not in lead, lead


def test_the_reference_passes_every_case_of_these_exercises(masters, monkeypatch):
    for assignment, exercise in sorted({(c[0], c[1]) for c in CASES.values()}):
        visible, hidden = _feedback(masters, assignment, exercise, [], monkeypatch)
        assert "FAILED" not in visible + hidden, (exercise, visible, hidden)


def test_a_flipped_condition_is_not_told_about_the_every_barrier_shortcut(masters, monkeypatch):
    """Blind test C's cbf_le (the QP's condition flipped, the already-safe test right) returns
    u_ref unchanged on one barrier: the hint about several barriers is not shown there."""
    visible, _ = _feedback(
        masters,
        A,
        "cbf_filter",
        [("constraints = [grad_h @ u >= -alpha * h]", "constraints = [grad_h @ u <= -alpha * h]")],
        monkeypatch,
    )
    assert "unchanged, although u_ref breaks" in visible, visible
    assert "every barrier" not in visible, visible


@pytest.mark.parametrize("factor", ["np.nan", "0.0"])
def test_a_broken_scorer_is_not_told_about_the_prior(factor, masters, monkeypatch):
    """NaN or constant scores make np.argmax return candidate 0: that is no evidence of a
    uniform prior or of the expert's choice, whatever candidate 0 happens to be."""
    visible, hidden = _feedback(
        masters,
        B,
        "pedagogic_demonstration",
        [
            (
                "cirl_belief_update(prior, Q, beta, s, a)[true_index]",
                f"{factor} * cirl_belief_update(prior, Q, beta, s, a)[true_index]",
            )
        ],
        monkeypatch,
    )
    assert "you chose candidate 0; candidate 2 gives" in visible, visible
    assert "you chose candidate 0; candidate 1 (action 1) is likely only" in visible, visible
    assert "Action 0 is the most likely one" not in visible, visible
    assert "UNIFORM" not in visible + hidden, visible + hidden
    assert "the expert's choice" not in visible + hidden, visible + hidden


def test_the_most_likely_candidate_is_described_by_its_probabilities(masters, monkeypatch):
    """[given-prior]: action 3 is likely under every theta, not equally likely."""
    visible, _ = _feedback(
        masters,
        B,
        "pedagogic_demonstration",
        [("return int(np.argmax(scores))", "return 3")],
        monkeypatch,
    )
    assert "just as much" not in visible, visible
    assert "(0.853 under theta_1, 0.464 under theta_2)" in visible, visible


@pytest.mark.parametrize("table", [True, False])
def test_a_lower_bound_budget_is_not_told_it_is_an_equality(table, masters, monkeypatch):
    """C x >= d spends a slack budget exactly, as C x == d does; the binding budget tells them
    apart (with or without a mistake table to gate the hint), and the hidden cases' equality
    sentence needs every binding case passed."""
    visible, hidden = _feedback(
        masters,
        A,
        "solve_cmdp_lp",
        [("C.reshape(m, S * A) @ x <= d", "C.reshape(m, S * A) @ x >= d")],
        monkeypatch,
        table=table,
    )
    assert "your x spends the budget exactly" in visible, visible
    assert "at least the budget is spent in both" in visible, visible
    assert "not an equality" not in visible, visible
    assert ("not a lower bound" in visible) is not table, visible  # hint: shown without a table
    assert "with C x == d no occupancy meets them" not in hidden, hidden


def test_a_failure_that_only_says_none_is_not_an_equality(masters, monkeypatch):
    """A slack-budget failure whose message has the word None but no None used as a number
    (x.value) is not evidence of C x == d."""
    check = (
        "x_opt = np.maximum(x.value, 0.0).reshape(S, A)\n"
        "    if (C.reshape(m, S * A) @ x.value < d - 10).all():\n"
        '        raise ValueError("None of the budgets binds")'
    )
    _, hidden = _feedback(
        masters,
        A,
        "solve_cmdp_lp",
        [("x_opt = np.maximum(x.value, 0.0).reshape(S, A)", check)],
        monkeypatch,
    )
    assert "None of the budgets binds" in hidden, hidden
    assert "with C x == d no occupancy meets them" not in hidden, hidden


def test_a_wrong_amplification_is_not_blamed_on_the_noise(masters, monkeypatch):
    """M^T for M makes x_{k+1} - (r + c M x_k) exceed eps, but with eps = 0 the iterates still
    differ: the noise is not isolated, so the hidden cases do not say how to draw it."""
    visible, hidden = _feedback(
        masters,
        B,
        "ida_iterate",
        [("amplified = r + c * M @ x", "amplified = r + c * M.T @ x")],
        monkeypatch,
    )
    assert "your iterates first differ from the reference at x_1" in hidden, hidden
    assert "each round adds one rng.uniform(-eps, eps, size=n) to A(x)" not in hidden, hidden


def test_the_expert_choice_is_told_it_is_the_most_likely_action(masters, monkeypatch):
    """[posterior-not-likelihood]: the most likely candidate (action 0) is candidate 2, not
    candidate 0, so the sentence about action 0 has its evidence."""
    ranking = (
        "z = beta * Q[true_index]\n"
        "    log_pi = z - logsumexp(z, axis=1, keepdims=True)\n"
        "    return int(np.argmax(log_pi[cand_states, cand_actions].sum(axis=1)))"
    )
    visible, _ = _feedback(
        masters,
        B,
        "pedagogic_demonstration",
        [("return int(np.argmax(scores))", ranking)],
        monkeypatch,
    )
    assert "you chose candidate 2. Action 0 is the most likely one under theta_0" in visible


@pytest.mark.parametrize("exercise", ["solve_cmdp_lp", "cocorl_policy"])
def test_a_failure_without_none_is_not_told_the_lp_is_infeasible(exercise, masters, monkeypatch):
    """[flow-gamma]: a call that fails with no None in sight (here a RuntimeError) is not told
    that cvxpy found no solution; the LP without gamma, whose x.value is None, still is."""
    visible, _ = _feedback(
        masters,
        A,
        exercise,
        [
            (
                "x_opt = np.maximum(x.value, 0.0).reshape(S, A)",
                'raise RuntimeError("no solver here")',
            )
        ],
        monkeypatch,
    )
    assert "no solver here" in visible, visible
    assert "x.value is None" not in visible, visible


def test_the_lp_without_gamma_is_told_it_is_infeasible(masters, monkeypatch):
    visible, _ = _feedback(
        masters,
        A,
        "solve_cmdp_lp",
        [("F = E - gamma * P.reshape(S * A, S).T", "F = E - P.reshape(S * A, S).T")],
        monkeypatch,
    )
    assert "If cvxpy found no solution (x.value is None), your LP is infeasible" in visible


def test_the_square_of_the_mean_error_is_named(masters, monkeypatch):
    """Blind test D: (mean(p - y))^2 for the Brier score; the [own-label] case measures it."""
    visible, hidden = _feedback(
        masters,
        B,
        "brier_score",
        [("np.mean((probs - labels) ** 2)", "np.mean(probs - labels) ** 2")],
        monkeypatch,
    )
    told = "your Brier score equals the square of the mean error, (mean(p - y))^2 = 0.0025"
    assert told in visible, visible
    assert "equals the square of the mean error" in hidden, hidden
    assert "[known mistake: brier_score/square_of_mean_error]" in visible, visible


def test_an_auc_one_over_n0_too_high_is_named(masters, monkeypatch):
    """Blind test D: the rank sum centred with n1 (n1 - 1) / 2 gives the AUC plus 1/n_0."""
    visible, hidden = _feedback(
        masters,
        B,
        "preference_auc",
        [("n1 * (n1 + 1) / 2", "n1 * (n1 - 1) / 2")],
        monkeypatch,
    )
    told = "your AUC 1.5 is the right one, 1, plus 1/n_0 = 1/2 exactly"
    assert told in visible, visible
    assert "plus 1/n_0 = 1/" in hidden, hidden
    assert "[known mistake: preference_auc/centred_with_n1_minus_one]" in visible, visible


def test_an_ece_with_one_edge_too_few_is_named(masters, monkeypatch):
    """Blind test D: edges np.linspace(0, 1, n_bins) make n_bins - 1 bins."""
    _, hidden = _feedback(
        masters,
        B,
        "expected_calibration_error",
        [
            (
                "edges = np.linspace(0.0, 1.0, n_bins + 1)",
                "edges = np.linspace(0.0, 1.0, n_bins)",
            )
        ],
        monkeypatch,
    )
    assert "your ECE 0.164128 is that of 14 bins, not 15" in hidden, hidden
    assert "np.linspace(0, 1, 15) gives 15 edges, 14 bins" in hidden, hidden
    assert "[known mistake: expected_calibration_error/one_edge_too_few]" in hidden, hidden
