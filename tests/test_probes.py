"""The parameter probe (course_lib._probes) and how a Report shows what it finds.

A probe's sentence is evidence about the student's own code: it must appear exactly when
the result does not move with a coefficient, and never change points or the budget.
"""

from __future__ import annotations

import numpy as np
import pytest

from course_lib import _probes, grading


def bt_ref(r1, r2, beta=1.0):
    return 1.0 / (1.0 + np.exp(-beta * (np.asarray(r1) - np.asarray(r2))))


def bt_no_beta(r1, r2, beta=1.0):  # the mistake: beta never used
    return 1.0 / (1.0 + np.exp(-(np.asarray(r1) - np.asarray(r2))))


def bt_beta_squared(r1, r2, beta=1.0):  # a different mistake: beta used, wrongly
    return 1.0 / (1.0 + np.exp(-beta * beta * (np.asarray(r1) - np.asarray(r2))))


R1, R2 = np.array([0.3, -1.2, 2.0]), np.array([1.0, 0.5, -0.4])


def _graded(fn, beta, *, positional=True):
    report = grading.Report("bt_probability", points=2)
    for label, b in (("first", beta), ("second", beta)):
        with report.case(label):
            out = report.call(fn, R1, R2, b) if positional else report.call(fn, R1, R2, beta=b)
            report.require(grading.compare(out, bt_ref(R1, R2, b), "p"))
    return report


@pytest.mark.parametrize("positional", [True, False], ids=["positional", "keyword"])
def test_an_ignored_coefficient_is_named_with_the_experiment(positional):
    report = _graded(bt_no_beta, 2.0, positional=positional)
    first = report.failed[0][1]
    assert "did not change at all when beta went from 2 to 1.6" in first, first
    # once per cell: the second failed case keeps the plain comparison
    assert "did not change" not in report.failed[1][1]
    assert report.elapsed < report.budget


def test_a_coefficient_used_wrongly_is_not_called_ignored():
    report = _graded(bt_beta_squared, 2.0)
    assert report.failed and all("did not change" not in m for _, m in report.failed)


def test_a_right_answer_is_never_probed():
    calls = []

    def counted(r1, r2, beta=1.0):
        calls.append(beta)
        return bt_ref(r1, r2, beta)

    report = _graded(counted, 2.0)
    assert not report.failed and calls == [2.0, 2.0]


def test_the_probe_gives_its_calls_time_back(monkeypatch):
    """Each call 'takes' exactly 1 s (a fake clock): the probed cell has spent the time of
    its own two calls only, as an unprobed one, so no later case can run out of budget."""
    ticks = iter(range(10_000))
    monkeypatch.setattr(grading.time, "perf_counter", lambda: float(next(ticks)))
    monkeypatch.setattr(grading.Report, "PROBE_CALL_SECONDS", 5.0)
    probed = _graded(bt_no_beta, 2.0)
    assert "did not change" in probed.failed[0][1]
    unprobed = grading.Report("bt_probability", points=2)
    unprobed._probed = 2  # as if already probed: no extra calls
    for label in ("first", "second"):
        with unprobed.case(label):
            out = unprobed.call(bt_no_beta, R1, R2, 2.0)
            unprobed.require(grading.compare(out, bt_ref(R1, R2, 2.0), "p"))
    assert probed.elapsed == unprobed.elapsed == 2.0
    assert len(probed.failed) == len(unprobed.failed) == 2 and not probed.passed


def test_a_random_result_proves_nothing():
    rng = np.random.default_rng(0)

    def noisy(r1, r2, beta=1.0):  # ignores beta, but its result changes from call to call
        return bt_no_beta(r1, r2) + rng.normal(0, 1e-3, size=3)

    report = _graded(noisy, 2.0)
    assert report.failed and all("did not change" not in m for _, m in report.failed)


def test_discrete_results_are_not_probed():
    def picks(scores, beta=1.0):  # argmax picks may rightly stay when beta changes
        return np.argsort(-np.asarray(scores))[:2]

    report = grading.Report("select", points=1)
    with report.case("only"):
        out = report.call(picks, np.array([0.1, 0.9, 0.5]), 3.0)
        report.require(grading.compare(out, np.array([2, 1]), "picks"))
    assert report.failed and "did not change" not in report.failed[0][1]


def test_an_expensive_call_is_not_repeated(monkeypatch):
    monkeypatch.setattr(grading.Report, "PROBE_CALL_SECONDS", -1.0)
    report = _graded(bt_no_beta, 2.0)
    assert report.failed and all("did not change" not in m for _, m in report.failed)


def test_parameter_names_and_sameness():
    assert _probes.parameter_names(bt_ref) == ("r1", "r2", "beta")

    class Proxy:
        __grading_parameters__ = ("P", "R", "gamma")

    assert _probes.parameter_names(Proxy()) == ("P", "R", "gamma")
    assert _probes.parameter_names(len) in ((), ("obj",))
    assert _probes.same((np.array([1.0, np.nan]), 2), (np.array([1.0, np.nan]), 2))
    assert not _probes.same(np.zeros(2), np.zeros(3))
    assert not _probes.same({"a": 1.0}, {"a": 1.5})
    assert _probes.continuous(np.array([0.5, 1.0])) and not _probes.continuous(np.arange(3.0))


def test_zero_gamma_is_probed_from_zero_and_counts_are_not():
    def vi(P, R, gamma, n_iter=10):  # ignores gamma
        return R.max(axis=1).astype(float) + 0.25

    calls = []

    def call(a, kw):
        calls.append((a, kw))
        return vi(*a, **kw)

    R = np.array([[0.1, 0.2], [0.4, 0.3]])
    args = (np.ones((2, 2, 2)) / 2, R, 0.0)
    out = vi(*args, n_iter=5)
    found = _probes.insensitive_parameters(call, ("P", "R", "gamma"), args, {"n_iter": 5}, out)
    assert found == [("gamma", 0.0, 0.5)]
    assert "gamma went from 0 to 0.5" in _probes.sentence(found)
    assert len(calls) == 2  # the control and one probe: n_iter is not a coefficient


def test_a_special_input_where_nothing_depends_on_beta_proves_nothing():
    """Equal returns: P = 1/2 + 0.1 whatever beta (the right answer, 1/2, does not depend on
    beta there either); the second failed case moves with beta, so beta is not named."""

    def offset(r1, r2, beta=1.0):  # a mistake that has nothing to do with beta
        return bt_ref(r1, r2, beta) + 0.1

    report = grading.Report("bt_probability", points=2)
    with report.case("equal returns"):
        out = report.call(offset, R1, R1, 2.0)
        report.require(grading.compare(out, bt_ref(R1, R1, 2.0), "p"))
    with report.case("different returns"):
        out = report.call(offset, R1, R2, 2.0)
        report.require(grading.compare(out, bt_ref(R1, R2, 2.0), "p"))
    assert len(report.failed) == 2
    assert all("did not change" not in m for _, m in report.failed)


def test_one_failed_case_alone_names_nothing():
    report = grading.Report("bt_probability", points=1)
    with report.case("only"):
        out = report.call(bt_no_beta, R1, R2, 2.0)
        report.require(grading.compare(out, bt_ref(R1, R2, 2.0), "p"))
    assert report.failed and "did not change" not in report.failed[0][1]


def test_a_coefficient_the_case_answer_ignores_is_never_asked_about():
    """The M6 blind round's misleading case: softmax over the wrong axis at look-ahead depth 1,
    where the right answer does not depend on gamma either. The test says so
    (``answer_ignores``), and the probe leaves gamma alone there, without a call spent."""
    calls = []

    def softmax_wrong_axis(R, gamma, depth):  # never uses gamma: right only at depth 1
        calls.append(gamma)
        z = np.exp(R - R.max(axis=0))
        return z / z.sum(axis=0)

    def right(R):
        z = np.exp(R - R.max(axis=1, keepdims=True))
        return z / z.sum(axis=1, keepdims=True)

    R = np.random.default_rng(0).normal(size=(5, 3))

    def graded(ignores):
        report = grading.Report("pgrd_gradient", points=2)
        for label in ("first", "second"):
            with report.case(label, answer_ignores=ignores):
                out = report.call(softmax_wrong_axis, R, 0.9, 1)
                report.require(grading.compare(out, right(R), "mu"))
        return report

    calls.clear()
    told = graded(("gamma",))
    assert len(told.failed) == 2 and all("gamma" not in m for _, m in told.failed), told.failed
    assert calls == [0.9, 0.9]  # the two graded calls only: no probe was run
    untold = graded(())  # the same cases without the test's word: the probe asks
    assert "did not change at all when gamma went from 0.9 to 0.72" in untold.failed[0][1]
