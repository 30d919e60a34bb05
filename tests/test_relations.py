"""course_lib._relations: exact relations between a wrong array and the reference."""

from __future__ import annotations

import numpy as np
import pytest

from course_lib import _relations
from course_lib._relations import FACTOR_MENU, NO_QUANTITY, explain_factor, relation


@pytest.fixture
def ref():
    rng = np.random.default_rng(0)
    return rng.normal(size=(5, 4)) + 2.0


def test_no_relation_for_a_right_answer(ref):
    assert relation(ref.copy(), ref) is None


def test_no_relation_for_unrelated_noise(ref):
    rng = np.random.default_rng(1)
    assert relation(ref + rng.normal(size=ref.shape), ref) is None


def test_scalars_say_nothing_two_entries_need_one_ratio():
    assert relation(0.9, 1.0) is None
    assert relation(np.array([0.9, 1.7]), np.array([1.0, 2.0])) is None
    assert "0.1 times" in relation(np.array([0.7, 0.3]), np.array([7.0, 3.0]))


def test_one_wrong_slice_only_when_every_other_entry_is_right():
    """Right except at one entry needs the others right well inside the tolerance: an
    iteration stopped early is off a little everywhere, and only its largest error passes
    the tolerance (blind round H's iterative option model was sent to one index)."""
    ref = np.linspace(1.0, 2.0, 8)
    one = ref.copy()
    one[5] += 0.5
    assert relation(one, ref).startswith("is right except at index 5 entry")
    last = ref.copy()
    last[-1] = 0.0
    assert "except at the last entry" in relation(last, ref)
    spread = ref + np.array([1e-7, 3e-7, 5e-7, 8e-7, 2e-7, 4e-6, 6e-7, 9e-7])
    assert relation(spread, ref) is None


def test_sign_flip(ref):
    assert "opposite sign" in relation(-ref, ref)


@pytest.mark.parametrize(
    "c, shown", [(0.9, "0.9 times"), (1 / 3, "(= 1/3) times"), (3.0, "3 times")]
)
def test_constant_factor(ref, c, shown):
    assert shown in relation(c * ref, ref)


def test_constant_offset(ref):
    text = relation(ref + 0.25, ref)
    assert "plus 0.25" in text


def test_transpose_of_a_square_array():
    rng = np.random.default_rng(2)
    ref = rng.normal(size=(4, 4))
    assert "transposed" in relation(ref.T, ref)


def test_swapped_axes_of_a_3d_array():
    rng = np.random.default_rng(3)
    P = rng.dirichlet(np.ones(4), size=(4, 2))  # (S, A, S')
    P = np.moveaxis(P, 1, 2).copy()  # (S, S', A)-shaped reference, S = S'
    assert "axes 0 and 1 swapped" in relation(np.swapaxes(P, 0, 1), P)


def test_not_normalised_along_the_right_axis():
    rng = np.random.default_rng(4)
    w = rng.random((3, 5)) + 0.1
    ref = w / w.sum(axis=1, keepdims=True)
    text = relation(w, ref)
    assert "along axis 1" in text and "not 1" in text


def test_normalised_where_the_reference_is_not():
    rng = np.random.default_rng(5)
    x = rng.random(6) + 0.1  # occupancy measure summing to 1/(1-gamma), say
    x = 10 * x / x.sum()
    text = relation(x / x.sum(), x)
    # a constant factor is the first relation that holds (and the truer one: 1/10)
    assert "times the reference" in text


def test_shift_by_one_in_time():
    ref = np.array([1.0, 0.9, 0.81, 0.729, 0.6561])
    later = np.concatenate([[0.0], ref[:-1]])
    assert "one place later" in relation(later, ref)


def test_a_shift_is_named_only_where_the_matched_part_varies():
    # [1, 1, 1] against [0, 1, 1] "is shifted earlier" on two equal entries: no evidence
    # (a blind tester's inverted mask got "an index off by one?")
    assert relation(np.array([1.0, 1.0, 1.0]), np.array([0.0, 1.0, 1.0])) is None
    assert "one place earlier" in relation(np.array([1.0, 2.0, 2.0]), np.array([0.0, 1.0, 2.0]))


def test_log_of_the_reference():
    rng = np.random.default_rng(6)
    ref = rng.random(6) + 0.5
    assert "log of the reference" in relation(np.log(ref), ref)


def test_only_the_last_state_differs():
    rng = np.random.default_rng(7)
    ref = rng.normal(size=(6, 3))
    wrong = ref.copy()
    wrong[-1] = rng.normal(size=3)
    assert "the last entry on axis 0" in relation(wrong, ref)


def test_nonfinite_or_wrong_shape_says_nothing(ref):
    bad = ref.copy()
    bad[0, 0] = np.nan
    assert relation(bad, ref) is None
    assert relation(ref[:, :3], ref) is None


def test_complement_of_a_probability():
    p = np.array([0.1, 0.7, 0.35, 0.9])
    assert "1 minus the reference" in relation(1 - p, p)
    # not for values outside [0, 1], and not where 1 - p equals p
    assert "1 minus" not in (relation(1 - 3 * p, 3 * p) or "")
    assert relation(np.full(3, 0.5), np.full(3, 0.5)) is None
    # two 0/1 entries (a one-hot policy of one state, two actions): no evidence of a swap,
    # any other wrong answer is the complement too (a blind tester's argmax over the wrong axis)
    assert relation(np.array([[1.0, 0.0]]), np.array([[0.0, 1.0]])) is None
    mask = np.array([0.0, 1.0, 1.0, 0.0])
    assert "1 minus the reference" in relation(1 - mask, mask)


def test_increments_and_running_totals_along_an_axis():
    rng = np.random.default_rng(8)
    steps = rng.random((5, 4))
    total = np.cumsum(steps, axis=0)
    assert "increments of the reference along axis 0" in relation(steps, total)
    assert "running total of the reference along axis 0" in relation(total, steps)
    h = np.array([0.0, 0.2, 0.5, 0.5, 0.9])  # a violation mass by step t
    assert "increments" in relation(np.diff(h, prepend=0.0), h)


def test_an_offset_names_no_cause():
    rng = np.random.default_rng(9)
    ref = rng.normal(size=6)
    said = relation(ref - 0.48, ref)
    assert said == "equals the reference plus -0.48 in every entry"


def test_a_change_of_log_base_is_named():
    rng = np.random.default_rng(10)
    nats = rng.random(5) + 0.1
    assert "1/ln 2: a log in the wrong base" in relation(nats / np.log(2), nats)
    assert "= ln 2" in relation(nats * np.log(2), nats)


def test_same_entries_in_another_order():
    picks = np.array([4.0, 1.0, 7.0, 2.0])
    assert "reverse order" in relation(picks[::-1], picks)
    assert "same entries as the reference in a different order" in relation(
        np.array([1.0, 4.0, 2.0, 7.0]), picks
    )
    assert "order" not in (relation(np.array([1.0, 4.0, 2.0, 5.0]), picks) or "")


# --------------------------------------------------------------------------- #
# a constant factor that equals something of the call                         #
# --------------------------------------------------------------------------- #
def _plain(line):
    """``line`` as it is shown when nothing of the call equals its factor."""
    return line.replace(FACTOR_MENU, NO_QUANTITY)


def _factor_line(c, ref):
    return "L differs; yours " + relation(c * ref, ref)


def test_a_factor_equal_to_a_batch_length_is_named(ref):
    named = [("logp_chosen", np.zeros(4)), ("logp_rejected", np.zeros(4)), ("beta", 0.1)]
    text = explain_factor(_factor_line(4.0, ref), named)
    assert FACTOR_MENU not in text
    assert "4 equals the length of logp_chosen and of logp_rejected: a sum" in text
    assert "a sum over it where the mean belongs?" in text


def test_a_factor_of_one_over_a_count_or_an_axis(ref):
    text = explain_factor(_factor_line(1 / 1000, ref), [("lifetime", 1000)])
    assert "equals 1/lifetime: a mean (a division by lifetime) where the sum belongs?" in text
    text = explain_factor(_factor_line(1 / 3, ref), [("trajs", np.zeros((3, 5)))])
    assert "1/3 equals 1 over the length of axis 0 of trajs" in text


def test_a_factor_of_a_discount_lists_every_quantity_it_equals(ref):
    text = explain_factor(_factor_line(0.5, ref), [("gamma", 0.5)])
    assert "0.5 equals gamma: one factor gamma too many?" in text
    assert "Or 1 - gamma" in text and "Or it is a plain constant: a 2 missing" in text
    text = explain_factor(_factor_line(10.0, ref), [("mdp", _MDP(0.9, 3))])
    assert "10 equals 1/(1 - mdp.gamma): a factor 1 - mdp.gamma missing?" in text


def test_a_factor_of_a_count_behind_a_bound_method(ref):
    """M6's search gets ``agent.lifetime``; a mean over the lifetime where the sum belongs is
    a factor 1/n_steps of the agent behind that method."""
    text = explain_factor(_factor_line(1 / 1500, ref), [("agent", _MDP(0.9, 1500).lifetime)])
    assert "equals 1/agent.n_states: a mean (a division by agent.n_states) where the sum" in text


def test_a_factor_is_compared_exactly_not_as_printed(ref):
    """0.9004 prints as 0.9004 and is no gamma = 0.9; 12345.6 prints as 1.235e+04 and is no
    count of 12,350; a printed factor without its exact value is used only when its digits
    are all there."""
    line = _factor_line(0.9004, ref)
    assert explain_factor(line, [("gamma", 0.9)]) == _plain(line)
    big = _factor_line(12345.6, ref)
    assert "equals 1.235e+04 " in big
    assert explain_factor(big, [("n", 12350)]) == big.replace(FACTOR_MENU, NO_QUANTITY)
    assert "equals 1 - gamma" in explain_factor(_factor_line(0.1, ref), [("gamma", 0.9)])
    # a line printed elsewhere (no exact value in this process)
    elsewhere = "x differs; yours equals 0.25 times the reference in every entry " + FACTOR_MENU
    _relations._EXACT.clear()
    assert "0.25 equals 1 over the length of x" in explain_factor(elsewhere, [("x", np.zeros(4))])
    rounded = elsewhere.replace("0.25 times", "0.3333 (= 1/3) times")
    assert explain_factor(rounded, [("x", np.zeros(3))]) == rounded.replace(
        FACTOR_MENU, NO_QUANTITY
    )


def test_seeds_and_huge_numbers_are_no_counts(ref):
    line = _factor_line(7.0, ref)
    assert explain_factor(line, [("seed", 7), ("big", 10**400)]) == _plain(line)


def test_a_factor_that_equals_nothing_of_the_call_keeps_the_menu(ref):
    line = _factor_line(0.6734, ref)
    assert explain_factor(line, [("gamma", 0.9), ("P", np.zeros((3, 2, 3)))]) == _plain(line)
    assert explain_factor(line, []) == _plain(line)
    assert explain_factor("no factor here", [("gamma", 0.9)]) == "no factor here"


class _MDP:
    def __init__(self, gamma, n_states):
        self.gamma, self.n_states, self._hidden = gamma, n_states, 7.0

    def lifetime(self, w, seed):
        return np.zeros(self.n_states)


def test_a_report_names_the_argument_its_case_called_with():
    """End to end: the gradient of a mean loss summed instead, on a batch of 4."""
    from course_lib import grading

    def grad(logp, beta):
        return beta * logp  # the reference is beta * logp / len(logp)

    report = grading.Report("grad", 1)
    x = np.array([1.0, 2.0, 3.0, 4.0])
    with report.case("batch of 4"):
        out = report.call(grad, x, 0.5)
        grading.require(grading.compare(out, 0.5 * x / 4, "gradient"))
    lines = "\n".join(report._failure_lines())
    assert "4 equals the length of logp: a sum over it where the mean belongs?" in lines


def test_across_cases_only_the_quantity_every_factor_equals_is_named():
    """A factor 2 with a batch of 2 and gamma = 0.5, then a factor 4 with a batch of 4: only
    the batch explains both, so neither line offers gamma or a 1/2."""
    from course_lib import grading

    def total(x, gamma):
        return np.full(x.shape, x.sum())  # the reference: the mean, x.sum() / len(x)

    report = grading.Report("total", 2)
    for n in (2, 4):
        x = np.arange(1.0, n + 1)
        with report.case(f"batch of {n}"):
            out = report.call(total, x, 0.5)
            grading.require(grading.compare(out, np.full(n, x.mean()), "mean"))
    lines = [line for line in report._failure_lines() if "FAILED" in line]
    assert len(lines) == 2
    for line in lines:
        assert "equals the length of x: a sum over it where the mean belongs?)" in line, line
        assert "gamma" not in line and "1/2" not in line and FACTOR_MENU not in line
    # one case alone keeps every quantity its factor equals
    alone = grading.Report("total", 1)
    with alone.case("batch of 2"):
        out = alone.call(total, np.array([1.0, 2.0]), 0.5)
        grading.require(grading.compare(out, np.array([1.5, 1.5]), "mean"))
    (line,) = [x for x in alone._failure_lines() if "FAILED" in x]
    assert "Or 1/gamma" in line and "Or it is a plain constant: a 1/2 missing" in line


def test_a_result_that_is_an_argument_as_passed_in_is_said():
    """The filter that lets u_ref through when one barrier holds (a blind tester's np.any):
    the line says the result is the input, a fact, since the right answer differs."""
    from course_lib import grading

    def cbf_filter(u_ref, grad_h, h, alpha):
        return u_ref.copy()

    report = grading.Report("cbf_filter", 1)
    u_ref = np.array([0.5, -1.0])
    with report.case("unsafe u_ref"):
        out = report.call(cbf_filter, u_ref, np.eye(2), np.ones(2), 1.0)
        grading.require(grading.compare(out, np.array([0.25, 0.0]), "u"))
    assert "your result is the argument u_ref exactly as it was passed in" in report.failed[0][1]
    # of a tuple, the value the case failed on is not known; an all-zero input is no evidence
    report = grading.Report("two", 1)
    with report.case("pair"):
        out = report.call(lambda x, z: (x * 2, x.copy()), u_ref, np.zeros(2))
        grading.require(grading.compare(out[0], u_ref, "first"))
    assert "passed in" not in report.failed[0][1]
    report = grading.Report("zeros", 1)
    with report.case("zeros"):
        out = report.call(lambda z: z.copy(), np.zeros(3))
        grading.require(grading.compare(out, np.ones(3), "out"))
    assert "passed in" not in report.failed[0][1]


def test_a_case_ending_in_an_error_says_nothing_of_its_earlier_call():
    from course_lib import grading

    def h(x, fail):
        if fail:
            raise ValueError("boom")
        return x.copy()

    report = grading.Report("h", 1)
    x = np.array([1.0, 2.0])
    with report.case("two calls"):
        report.call(h, x, False)
        report.call(h, x, True)
    assert "ValueError" in report.failed[0][1] and "passed in" not in report.failed[0][1]


def test_a_case_without_a_call_of_its_own_names_nothing_when_the_cell_made_several():
    """Case A calls f(x, 0.9), case B f(x, 0.5) and passes, case C checks A's result: which
    call C checks is not known, so gamma is not named (it would be 0.5's)."""
    from course_lib import grading

    def f(x, gamma):
        return 0.5 * x

    report = grading.Report("f", 3)
    x = np.array([1.0, 2.0, 3.0])
    with report.case("A"):
        a = report.call(f, x, 0.9)
    with report.case("B"):
        report.call(f, x, 0.5)
    with report.case("C"):
        grading.require(grading.compare(a, x, "A's result"))
    (line,) = [x for x in report._failure_lines() if "FAILED" in x]
    assert "gamma" not in line


def test_a_factor_is_named_only_when_every_failed_factor_is_explained(ref):
    """Case 1: factor 0.9 with gamma = 0.9; case 2: factor 0.7 that nothing explains. Neither
    line names gamma; and a coefficient the probe found unused is never the factor."""
    from course_lib import grading

    factors = {0.9: 0.9, 0.5: 0.7}  # gamma -> the factor of the student's mistake

    def scaled(x, gamma):
        return factors[gamma] * x

    report = grading.Report("scaled", 2)
    x = np.array([1.0, 2.0, 3.0])
    for gamma in factors:
        with report.case(f"gamma {gamma}"):
            out = report.call(scaled, x, gamma)
            grading.require(grading.compare(out, x, "y"))
    lines = [x for x in report._failure_lines() if "FAILED" in x]
    assert len(lines) == 2 and all("equals gamma" not in line for line in lines), lines
    assert all(NO_QUANTITY in line for line in lines)

    def ignores_gamma(x, gamma):
        return 0.9 * x  # the factor is 0.9 = gamma in the first case, but gamma is unused

    report = grading.Report("ignores_gamma", 2)
    for k, gamma in enumerate((0.9, 0.9)):
        with report.case(f"case {k}"):
            out = report.call(ignores_gamma, x + k, gamma)
            grading.require(grading.compare(out, x + k, "y"))
    text = " ".join(report._failure_lines())
    assert "did not change at all when gamma" in text and "equals gamma" not in text


def test_a_result_that_is_an_argument_is_not_probed_for_coefficients():
    """Handing u_ref back ignores alpha by construction: the line says the input came back,
    not that alpha is unused (a blind tester's np.any shortcut got the alpha sentence)."""
    from course_lib import grading

    def cbf_filter(u_ref, grad_h, h, alpha):
        return u_ref.copy()

    report = grading.Report("cbf_filter", 2)
    for k in range(2):
        u_ref = np.array([0.5, -1.0 - k])
        with report.case(f"unsafe u_ref {k}"):
            out = report.call(cbf_filter, u_ref, np.eye(2), np.ones(2), 1.0)
            grading.require(grading.compare(out, np.array([0.25, 0.0]), "u"))
    text = " ".join(msg for _, msg in report.failed)
    assert "exactly as it was passed in" in text
    assert "did not change at all when alpha" not in text


def test_a_result_handed_back_replaces_the_relations_guess():
    """A posterior that is the prior (two candidates) equals "1 minus" the right posterior by
    chance; "two labels swapped?" would then be a false lead (a blind tester's cirl update
    normalised over a single state)."""
    from course_lib import grading

    report = grading.Report("update", 1)
    prior = np.array([0.25, 0.75])
    with report.case("two candidates"):
        out = report.call(lambda prior, beta: prior.copy(), prior, 1.0)
        grading.require(grading.compare(out, np.array([0.75, 0.25]), "posterior"))
    msg = report.failed[0][1]
    assert "1 minus" not in msg and "the argument prior exactly as it was passed in" in msg


def test_a_few_yes_no_answers_make_a_known_mistake_a_possibility_only(monkeypatch):
    """Dropping gamma answers False where averaging over actions does (a blind tester's M6
    consistency check): a match on a few booleans is said as "perhaps", its hint not shown."""
    from course_lib import _diagnosis, grading

    monkeypatch.setattr(_diagnosis, "diagnose_detail", lambda *a, **k: (["ex/averaged"], False))
    monkeypatch.setattr(
        _diagnosis, "mistake", lambda ex, n: {"words": "averages over actions", "tag": "avg"}
    )
    monkeypatch.setattr(_diagnosis, "exercise_table", lambda ex: {"mutants": {}})
    report = grading.Report("ex", 2)
    for k in range(2):
        with report.case(f"[avg] case {k}"):
            out = report.call(lambda r: False, k)
            if out is not True:
                raise grading.GradingFailure("R: you return False", hint="do not average")
    lines = report._failure_lines()
    assert "perhaps averages over actions [known mistake: ex/averaged]" in lines[0]
    assert report.diagnosis()[1] == set(), "the hint's tag is not confirmed"
    # many yes/no answers are evidence again
    report = grading.Report("ex", 2)
    with report.case("[avg] seven rewards"):
        report.call(lambda r: [False] * 7, 0)
        raise grading.GradingFailure("3 of 7 wrong")
    assert "match a known mistake: averages over actions" in report._failure_lines()[0]


def test_a_distribution_over_the_wrong_axis_is_named_with_both_axes():
    """M6 blind round E: a softmax over states (axis 0) instead of actions (axis 1)."""
    u = np.exp(np.random.default_rng(0).normal(size=(6, 4)))
    text = relation(u / u.sum(axis=0), u / u.sum(axis=1, keepdims=True))
    assert text is not None and "sums to 1 along axis 0" in text and "along axis 1" in text
    # one state (M1's blind round E): a softmax over the states makes every entry 1
    one = relation(np.ones((1, 2)), np.array([[0.25, 0.75]]))
    assert one is not None and "sums to 1 along axis 0" in one
    # no claim when the student's slices do not sum to 1 along any axis, or when the
    # reference also sums to 1 along the student's axis (a doubly stochastic reference)
    unrelated = np.random.default_rng(1).uniform(0.1, 0.2, size=(6, 4))
    assert relation(unrelated, u / u.sum(axis=1, keepdims=True)) is None
    doubly = np.array([[0.5, 0.3, 0.2], [0.2, 0.5, 0.3], [0.3, 0.2, 0.5]])
    other = np.array([[0.4, 0.4, 0.2], [0.3, 0.3, 0.4], [0.3, 0.3, 0.4]])  # columns sum to 1
    assert "wrong index" not in (relation(other, doubly) or "")


def test_a_single_yes_no_answer_names_no_mistake(monkeypatch):
    """Blind round E (M4a): a hull test with a loose tolerance answered True for one point just
    outside, as the known mistake "an inequality instead of an equality" does; one flipped
    answer agrees with every mistake that flips it, so no mistake is named, not even "perhaps"."""
    from course_lib import _diagnosis, grading

    monkeypatch.setattr(_diagnosis, "diagnose_detail", lambda *a, **k: (["ex/inequality"], False))
    monkeypatch.setattr(
        _diagnosis, "mistake", lambda ex, n: {"words": "an inequality", "tag": "ineq"}
    )
    monkeypatch.setattr(_diagnosis, "exercise_table", lambda ex: {"mutants": {}})
    report = grading.Report("ex", 2)
    with report.case("[ineq] a point next to the hull"):
        if report.call(lambda mu: True, 0) is not False:
            raise grading.GradingFailure("mu is outside; you returned True", hint="an equality")
    lines = report._failure_lines()
    assert "a single yes/no answer" in lines[0] and "inequality" not in lines[0], lines
    assert report.diagnosis()[1] == set()


def test_a_factor_equal_to_the_ratio_of_two_lengths_is_named(ref):
    """Blind round E (M3): SLiC-HF's regulariser gradient divided by B (the comparisons)
    instead of B' (its own targets) is B'/B times the right one."""
    named = [("margins", np.zeros(2)), ("targets", np.zeros(3)), ("lam", 0.1)]
    text = explain_factor(_factor_line(1.5, ref), named)
    assert "the length of targets over the length of margins" in text, text
    assert "a division by the length of margins where that of targets belongs?" in text


def test_a_running_total_needs_two_steps_that_add_up():
    """Blind round E (M3): an unclamped hinge gradient, -1/B in every entry, against the right
    one, -1/B in its first entry and 0 after, was "the running total of the reference"."""
    assert relation(np.full(4, -0.5), np.array([-0.5, 0.0, 0.0, 0.0])) is None
    assert "running total" in relation(np.cumsum([1.0, 2, 3, 4]), np.array([1.0, 2, 3, 4]))
    assert "increments" in relation(np.array([1.0, 2, 3, 4]), np.cumsum([1.0, 2, 3, 4]))


def test_one_flipped_answer_among_right_ones_names_no_mistake(monkeypatch):
    """The M4a case itself: the point of the hull (True, right) and a point next to it (True,
    wrong). Two answers, but only the flipped one tells mistakes apart."""
    from course_lib import _diagnosis, grading

    label = "[ineq] a point of the hull, and one next to it"
    reference = {
        _diagnosis.case_key(2, label): [("a()", "full", np.ones(1)), ("a()", "full", np.zeros(1))]
    }
    monkeypatch.setattr(_diagnosis, "diagnose_detail", lambda *a, **k: (["ex/inequality"], False))
    monkeypatch.setattr(
        _diagnosis, "mistake", lambda ex, n: {"words": "an inequality", "tag": "ineq"}
    )
    monkeypatch.setattr(
        _diagnosis, "exercise_table", lambda ex: {"mutants": {}, "reference": reference}
    )

    def graded(second):
        report = grading.Report("ex", 2)
        with report.case(label):
            first = report.call(lambda mu: True, 0)
            if (first, report.call(lambda mu: second, 1)) != (True, False):
                raise grading.GradingFailure("mu is outside; you returned True")
        return report._failure_lines()[0]

    assert "a single yes/no answer" in graded(True)
