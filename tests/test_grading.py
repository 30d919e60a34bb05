"""The grading helpers: partial credit, the reference guard, stderr capture, messages."""

import json
import linecache
import os
import sys
import warnings

import numpy as np
import pytest

from course_lib import grading, mdp
from course_lib.mdp import value_iteration as aliased_value_iteration


def good_vi(P, R, gamma, tol=1e-8):
    V = np.zeros(P.shape[0])
    for _ in range(5000):
        V = (R + gamma * P @ V).max(axis=1)
    return V, (R + gamma * P @ V).argmax(axis=1)


@pytest.fixture(autouse=True)
def allow_table(tmp_path, monkeypatch):
    """The allow-lists a release puts next to the notebook (here: value_iteration allows nothing,
    soft_value_iteration allows mdp.bellman_backup); other exercises of these tests are not
    listed, so they allow nothing either."""
    path = tmp_path / "allow_lists.json"
    table = {"value_iteration": [], "soft_value_iteration": ["course_lib.mdp.bellman_backup"]}
    path.write_text(json.dumps({"allow": table}))
    monkeypatch.setenv("COURSE_KIT_ALLOW", str(path))
    return path


def run_vi_report(fn, n_cases=4):
    report = grading.Report("value_iteration", points=6)
    for seed, gamma in grading.cases("value_iteration", per_gamma=1)[:n_cases]:
        M = grading.random_mdp(seed, gamma=gamma)
        V_ref, _ = mdp.value_iteration(M.P, M.R, M.gamma)
        with report.case(f"seed={seed}, gamma={gamma}"):
            V, _ = report.call(fn, M.P, M.R, M.gamma)
            report.require(grading.compare(V, V_ref, "V"))
    return report


def test_correct_function_gets_full_points(capsys):
    assert run_vi_report(good_vi).score() == 6
    assert "4 of 4 cases passed" in capsys.readouterr().out


def test_partial_credit_is_the_fraction_of_cases_passed(capsys):
    def no_gamma(P, R, gamma, tol=1e-8):
        return R.max(axis=1), None  # right only when gamma == 0

    assert run_vi_report(no_gamma).score() == pytest.approx(6 * 1 / 4)
    out = capsys.readouterr().out
    assert "FAILED" in out and "V differs from the reference" in out


def test_nothing_passed_raises_with_the_summary():
    def broken(P, R, gamma, tol=1e-8):
        raise ValueError("shapes do not match")

    with pytest.raises(grading.GradingFailure, match="raised ValueError: shapes do not match"):
        run_vi_report(broken).score()


@pytest.mark.parametrize(
    "cheat",
    [
        lambda P, R, gamma, tol=1e-8: mdp.value_iteration(P, R, gamma),
        lambda P, R, gamma, tol=1e-8: aliased_value_iteration(P, R, gamma),
        lambda P, R, gamma, tol=1e-8: mdp.policy_iteration(P, R, gamma),
        mdp.value_iteration,
    ],
    ids=["module-call", "alias-import", "equivalent-reference", "the-function-itself"],
)
def test_delegating_to_the_reference_gets_zero(cheat):
    with pytest.raises(grading.GradingFailure, match="switched off while this exercise is graded"):
        run_vi_report(cheat).score()
    # and the reference works again afterwards, with its own answers
    M = grading.random_mdp(0)
    np.testing.assert_allclose(
        mdp.value_iteration(M.P, M.R, 0.5)[0], good_vi(M.P, M.R, 0.5)[0], atol=1e-6
    )


def test_call_failure_messages_are_one_vocabulary():
    """The kernel and the judge build every call failure from call_failure_message."""
    msg = grading.call_failure_message
    assert (
        msg("vi", "timeout", limit=10)
        == "vi took longer than 10 s of CPU time on this case and was stopped: an endless loop?"
    )
    assert "V (NaN" in msg(
        "vi",
        "timeout",
        limit=10,
        note="your code produced non-finite values: `V (NaN in 3 of 3 entries)`",
    )
    assert msg("vi", "mutated", "argument 1, shape (3,)").startswith(
        "vi changed one of its input arrays (argument 1, shape (3,))"
    )
    assert "is not defined in your notebook" in msg("vi", "missing")


def test_a_time_out_with_nan_says_so():
    namespace = {"np": np}  # defined as in a notebook cell: the student's own frame
    exec(
        compile(
            "def diverging(P, R, gamma, tol=1e-8):\n    V = np.zeros(P.shape[0])\n"
            "    while True:  # never converges once V is NaN\n"
            "        V = np.log(np.exp(1e3 * (R + gamma * P @ V)).sum(axis=1))\n"
            "        if np.abs(V).max() < -1:\n            return V, None\n",
            "<ipython-input-7-abc>",
            "exec",
        ),
        namespace,
    )
    diverging = namespace["diverging"]

    report = grading.Report("soft_value_iteration", 1, call_timeout=0.5)
    M = grading.random_mdp(0)
    with report.case("diverging"), np.errstate(all="ignore"):
        report.call(diverging, M.P, M.R, 0.9)
    text = report.failed[0][1]
    assert "took longer than 0.5 s of CPU time" in text
    assert "non-finite values: `V` (" in text and "logsumexp" in text


def test_a_blank_multiple_choice_answer_says_it_is_unanswered():
    class Missing:
        __grading_missing__ = True

    text = grading.choice_message("answer_shaping", Missing(), {"a": "no"})
    assert text.startswith(
        "you have not answered this question yet: set answer_shaping to one of 'a', 'b', 'c', 'd'"
    )


def test_tracebacks_name_the_students_line():
    from course_lib import _call_guard as calls

    namespace = {"np": np}
    exec(
        compile(
            "def f(x):\n    y = x + 1\n    return np.zeros(2)[y]\n", "<ipython-input-3-abc>", "exec"
        ),
        namespace,
    )
    report = grading.Report("f", 1)
    with report.case("index"):
        report.call(namespace["f"], 5)
    assert "IndexError" in report.failed[0][1]
    assert "(line 3 in f" in report.failed[0][1]
    assert calls.describe(ValueError("x")) == "ValueError: x"


def test_an_index_error_names_the_argument_it_ran_past_only_with_evidence():
    namespace = {"np": np}
    code = (
        "def visit(P, pi, T):\n"
        "    d = np.ones(P.shape[0])\n"
        "    for t in range(T):\n"
        "        d = d * pi[t].sum(axis=-1)\n"
        "    return d\n"
        "def both(P, pi, T):\n"
        "    return P[T] + pi[T]\n"
    )
    name = "<ipython-input-4-abc>"
    linecache.cache[name] = (len(code), None, code.splitlines(True), name)  # as IPython does
    exec(compile(code, name, "exec"), namespace)
    report = grading.Report("visit", 1)
    with report.case("stationary pi"):
        report.call(namespace["visit"], np.zeros((3, 2, 3)), np.full((3, 2), 0.5), 4)
    assert (
        "in this call pi has shape (3, 2): index 3 on its axis 0 (3 entries)"
        in (report.failed[0][1])
    )
    with report.case("P and pi both of size 3 on axis 0: no single suspect"):
        report.call(namespace["both"], np.zeros((3, 2, 3)), np.full((3, 2), 0.5), 3)
    assert "IndexError" in report.failed[1][1] and "has shape" not in report.failed[1][1]
    # the note needs the sizes to match: an index past another array says nothing
    assert (
        grading.index_error_note(
            "f raised IndexError: index 5 is out of bounds for axis 0 with size 5 "
            "(line 2 in f: `return pi[t]`)",
            ("pi", "t"),
            (np.ones((3, 2)), 5),
            {},
        )
        is None
    )
    assert (
        grading.index_error_note("f raised ValueError: x (line 2 in f: `pi[t]`)", (), (), {})
        is None
    )


def test_a_none_from_cvxpy_says_the_problem_had_no_solution():
    namespace = {"np": np}
    code = "def lp(x):\n    return np.maximum(x.value, 0.0)\n"
    name = "<ipython-input-5-abc>"
    linecache.cache[name] = (len(code), None, code.splitlines(True), name)
    exec(compile(code, name, "exec"), namespace)

    class Unsolved:  # a cvxpy variable after an infeasible solve
        value = None

    report = grading.Report("lp", 1)
    with report.case("infeasible"):
        report.call(namespace["lp"], Unsolved())
    assert (
        "x.value is None there: cvxpy leaves a value None until a solve()" in (report.failed[0][1])
    )
    # a None from anything else is not said to be cvxpy's
    text = "f raised TypeError: 'NoneType' object is not subscriptable (line 2 in f: `x[0]`)"
    assert grading.none_value_note(text) is None


def test_flow_conservation_names_a_transition_tensor_with_its_states_swapped():
    from course_lib import mdp

    M = grading.random_mdp(3, n_states=4, n_actions=2, gamma=0.9)
    pi = np.full((4, 2), 0.5)
    Q = M.P.transpose(2, 1, 0)  # current and next state swapped (its rows need not sum to 1)
    d = np.linalg.solve(np.eye(4) - 0.9 * np.einsum("sat,sa->st", Q, pi).T, M.rho0)
    x = d[:, None] * pi  # conserves the flow of Q exactly
    message = grading.flow_conservation_message(M.P, x, M.rho0, 0.9)
    assert "x violates flow conservation" in message and "P[s', a, s] in place of" in message
    right = mdp.occupancy_measure(M.P, pi, M.rho0, 0.9)
    assert grading.flow_conservation_message(M.P, right, M.rho0, 0.9) is None
    # another wrong x: the violation alone, no swapped states claimed
    wrong = grading.flow_conservation_message(M.P, right * 1.1, M.rho0, 0.9)
    assert "violates" in wrong and "swapped" not in wrong


def test_warnings_and_stderr_never_cost_points(capfd):
    def noisy(P, R, gamma, tol=1e-8):
        warnings.warn("harmless", RuntimeWarning, stacklevel=1)
        print("python-level stderr", file=sys.stderr)
        os.write(2, b"fd-level stderr\n")
        np.log(np.zeros(1))  # a numpy RuntimeWarning
        return good_vi(P, R, gamma)

    report = run_vi_report(noisy)
    assert report.score() == 6
    captured = capfd.readouterr()
    assert captured.err == ""
    assert "no points lost" in captured.out


def test_substitute_swaps_dependencies_and_restores_them():
    namespace = {"helper": lambda: "student"}
    exec("def outer():\n    return helper()", namespace)
    report = grading.Report("outer", 1)
    with report.case("x"):
        assert (
            report.call(namespace["outer"], substitute={"helper": lambda: "reference"})
            == "reference"
        )
    assert namespace["outer"]() == "student"


def test_student_cannot_mutate_the_graders_arrays():
    M = grading.random_mdp(0)
    P = np.array(M.P)
    before = P.copy()

    def vandal(P, R, gamma):
        P[:] = 0.0
        return np.zeros(P.shape[0]), None

    report = grading.Report("value_iteration", 1)
    with report.case("x"):
        report.call(vandal, P, M.R, 0.9)
    np.testing.assert_array_equal(P, before)


def test_compare_messages_name_shape_location_and_values():
    expected = np.array([1.0, 2.0, 3.0])
    assert grading.compare(expected + 1e-9, expected, "V") is None
    assert "shape (2,); expected (3,)" in grading.compare(expected[:2], expected, "V")
    msg = grading.compare([1.0, 2.5, 3.0], expected, "V")
    assert "largest error 0.5 at index (1,)" in msg and "yours 2.5, expected 2" in msg
    assert "NaN" in grading.compare([1.0, np.nan, 3.0], expected, "V")
    assert "numpy array" in grading.compare(object(), expected, "V")


def test_compare_says_where_a_result_blew_up():
    """inf or NaN where the reference is finite, for arrays and for scalars (a loss)."""
    msg = grading.compare(np.inf, 333.5, "L")
    assert msg.startswith("L is inf where the reference is finite (333.5)"), msg
    assert "exp of a large number" in msg
    msg = grading.compare(np.array([1.0, -np.inf, np.nan]), [1.0, 2.0, 3.0], "V")
    assert msg.startswith("V contains -inf (first at index (1,))"), msg
    # where the reference itself is inf (or NaN), an equal entry is no error
    assert grading.compare(np.array([1.0, np.inf]), [1.0, np.inf], "V") is None
    assert "differs" in grading.compare(np.array([1.0, -np.inf]), [1.0, np.inf], "V")


def test_property_messages_catch_wrong_answers():
    M = grading.random_mdp(3, gamma=0.9)
    V, pi = mdp.value_iteration(M.P, M.R, M.gamma)
    assert grading.bellman_optimality_message(M.P, M.R, M.gamma, V) is None
    msg = grading.bellman_optimality_message(M.P, M.R, M.gamma, V + np.eye(6)[4])
    assert "largest residual" in msg and "at state 4" in msg
    assert grading.policy_evaluation_message(M.P, M.R, M.gamma, pi, V) is None
    assert "largest residual" in grading.policy_evaluation_message(M.P, M.R, M.gamma, pi, 0.9 * V)
    x = mdp.occupancy_measure(M.P, pi, M.rho0, M.gamma)
    assert grading.flow_conservation_message(M.P, x, M.rho0, M.gamma) is None
    assert grading.flow_conservation_message(M.P, (1 - M.gamma) * x, M.rho0, M.gamma)
    assert grading.distribution_message(pi, "pi") is None
    assert "sum to 2" in grading.distribution_message(2 * pi, "pi")


def test_stopped_early_names_only_an_iterate_of_the_exercises_backup():
    M = grading.random_mdp(1, n_states=5, n_actions=3, gamma=0.99)
    pi = grading.random_policy(1, 5, 3)
    P_pi, r_pi = np.einsum("sa,sat->st", pi, M.P), (pi * M.R).sum(axis=1)

    def backup(V, gamma=0.99):
        return r_pi + gamma * P_pi @ V

    V = np.zeros(5)
    for _ in range(200):  # a fixed number of sweeps, computed another way
        V = (pi * (M.R + 0.99 * M.P @ V)).sum(axis=1)
    msg = grading.stopped_early_message(backup, V, 1e-8)
    assert "after 200 backup(s) from V = 0" in msg and "(the stopping rule asks < 1e-8)" in msg
    residual = np.abs(backup(V) - V).max()
    assert f"changes it by up to {residual:.3g}" in msg
    exact = np.linalg.solve(np.eye(5) - 0.99 * P_pi, r_pi)
    assert grading.stopped_early_message(backup, exact, 1e-8) is None  # a fixed point
    # the fixed point of another operator (gamma 0.9) is far from a fixed point of this one,
    # but it is no iterate of it: no sentence, the other checks say what differs
    other = np.linalg.solve(np.eye(5) - 0.9 * P_pi, r_pi)
    assert np.abs(backup(other) - other).max() > 0.1
    assert grading.stopped_early_message(backup, other, 1e-8) is None
    assert grading.stopped_early_message(backup, 0.5 * V, 1e-8) is None  # wrong in another way
    # an iterate whose residual is below atol is not evidence
    W = np.zeros(5)
    for _ in range(3000):
        W = backup(W)
    assert grading.stopped_early_message(backup, W, 1e-8) is None
    assert grading.stopped_early_message(backup, V + np.nan, 1e-8) is None
    start = np.ones(5)
    from_one = start
    for _ in range(6):
        from_one = backup(from_one)
    assert "after 6 backup(s) from V = V0" in grading.stopped_early_message(
        backup, from_one, 1e-8, V0=start
    )
    # the first few iterates are no evidence (exact finite sums on small instances)
    assert grading.stopped_early_message(backup, backup(backup(np.zeros(5))), 1e-8) is None


def test_seeds_are_stable_and_distinct_per_exercise():
    assert grading.seeds("value_iteration", 3) == grading.seeds("value_iteration", 3)
    assert grading.seeds("value_iteration", 3) != grading.seeds("policy_evaluation", 3)
    assert grading.seeds("value_iteration", 3) == [
        grading.seeds("value_iteration", 1)[0] + 7919 * i for i in range(3)
    ]


def test_random_mdp_is_seeded_and_valid():
    a, b = grading.random_mdp(7, n_terminal=2), grading.random_mdp(7, n_terminal=2)
    np.testing.assert_array_equal(a.P, b.P)
    assert not np.array_equal(a.P, grading.random_mdp(8).P)
    assert a.terminal[-2:].all() and (a.rho0[a.terminal] == 0).all()
    sparse = grading.random_mdp(7, sparse=True)
    np.testing.assert_array_equal(sparse.dense_P(), grading.random_mdp(7).P)


def test_require_attempted_recognises_the_release_stub_only():
    def stub(P, R, gamma):
        """Docstring kept by the release."""
        # YOUR CODE HERE
        raise NotImplementedError()

    def answered(P, R, gamma):
        return P

    def answered_with_leftover_raise(P, R, gamma):
        return np.zeros(3)
        raise NotImplementedError()

    with pytest.raises(grading.GradingFailure, match="stub is not implemented yet"):
        grading.require_attempted(stub)
    for fn in (answered, answered_with_leftover_raise, "b", 3):
        grading.require_attempted(fn)


def test_checking_inputs_catches_a_function_that_mutates_them():
    M = grading.random_mdp(0)

    def mutating(P, R, gamma):
        R += 1.0
        return R.max(axis=1), None

    report = grading.Report("value_iteration", 1)
    with report.case("mutation"):
        report.call(mutating, np.array(M.P), np.array(M.R), 0.9, check_inputs=True)
    assert "changed one of its input arrays" in report.failed[0][1]
    with report.case("no check"):
        report.call(mutating, np.array(M.P), np.array(M.R), 0.9)
    assert report.passed == ["no check"]


def test_endless_loops_are_stopped_and_budget_is_enforced():
    def endless(*args):
        while True:
            try:
                pass
            except Exception:  # noqa: BLE001  (a student's blanket except cannot swallow the alarm)
                pass

    report = grading.Report("value_iteration", 1, call_timeout=0.2, budget=0.3)
    with report.case("first"):
        report.call(endless)
    assert "longer than 0.2 s of CPU time" in report.failed[0][1]
    with report.case("second"):
        report.call(endless)
    with report.case("third"):
        report.call(lambda: 1)
    assert "time budget" in report.failed[2][1]


def test_errors_in_checking_code_fail_only_the_case():
    report = grading.Report("f", 2)
    with report.case("bad shape"):
        np.zeros(2)[5]
    with report.case("fine"):
        pass
    assert report.score() == 1.0
    assert "could not be checked: IndexError" in report.failed[0][1]


def test_choice_message_explains_each_wrong_option():
    why_not = {"a": "a) is wrong: ...", "c": "c) is wrong: ...", "d": "d) is wrong: ..."}
    assert grading.choice_message("answer", "b", why_not) is None
    assert grading.choice_message("answer", " (B) ", why_not) is None
    assert grading.choice_message("answer", "c", why_not) == "c) is wrong: ..."
    assert "one of 'a', 'b', 'c', 'd'" in grading.choice_message("answer", "e", why_not)
    assert "got None" in grading.choice_message("answer", None, why_not)


def test_an_unanswered_exercise_says_so():
    def stub(P, R, gamma):
        raise NotImplementedError()

    with pytest.raises(grading.GradingFailure, match="is not implemented yet"):
        run_vi_report(stub).score()


def test_mutated_inputs_are_found_inside_nested_arguments():
    M = grading.random_mdp(1)

    def mutates_kwarg(P, R, gamma, *, extras):
        extras["pi"][0] = 0.0
        return None

    report = grading.Report("f", 1)
    with report.case("kwarg dict"):
        report.call(
            mutates_kwarg,
            np.array(M.P),
            np.array(M.R),
            0.9,
            extras={"pi": mdp.uniform_policy(6, 3)},
            check_inputs=True,
        )
    assert (
        "changed one of its input arrays (argument extras['pi'], shape (6, 3))"
        in report.failed[0][1]
    )


def test_multiple_choice_scores_the_answer_and_explains_a_wrong_one():
    why_not = {"a": "a) is wrong: because", "b": "b) is wrong: also", "d": "d) is wrong: no"}
    assert grading.multiple_choice("q", "answer_q", " (C) ", why_not, points=2, title="Q1") == 2
    with pytest.raises(grading.GradingFailure, match=r"b\) is wrong: also"):
        grading.multiple_choice("q", "answer_q", "b", why_not, points=2, title="Q1")
    with pytest.raises(grading.GradingFailure, match="set answer_q to one of 'a', 'b', 'c', 'd'"):
        grading.multiple_choice("q", "answer_q", "e", why_not, points=2, title="Q1")


def test_the_judges_stand_ins_follow_the_documented_hook():
    """course_lib.grading.JudgedValue is what the trusted judge's stand-ins implement."""
    from autograder.judge import trusted

    for cls in (trusted.SandboxObject, trusted.StudentFunction, trusted.Unanswered):
        assert issubclass(cls, grading.JudgedValue), cls
    assert not isinstance(lambda: None, grading.JudgedValue)  # a plain function runs here


# --------------------------------------------------------------------------- #
# one allow-list: the kernel switches off what the judge switches off          #
# --------------------------------------------------------------------------- #
def test_the_kernel_switches_off_what_the_judge_would():
    from course_lib import _allow

    def uses_a_helper(P, R, gamma, tol=1e-8):
        Q = mdp.bellman_backup(P, R, gamma, np.zeros(P.shape[0]))
        return Q.max(axis=1), Q.argmax(axis=1)

    M = grading.random_mdp(0)
    report = grading.Report("value_iteration", 1)
    with report.case("a helper value_iteration does not allow"):
        report.call(uses_a_helper, M.P, M.R, 0.9)
    assert set(report._off) == set(_allow.plan("value_iteration", []).disabled)
    assert "course_lib.mdp.bellman_backup" in report._off
    assert "calls course_lib.mdp.bellman_backup" in report.failed[0][1]
    assert "not allowed in exercise value_iteration" in report.failed[0][1]
    allowed = grading.Report("soft_value_iteration", 1)  # allows mdp.bellman_backup
    with allowed.case("the allowed helper"):
        allowed.call(uses_a_helper, M.P, M.R, 0.9)
    assert allowed.passed and not allowed.failed
    assert "course_lib.mdp.bellman_backup" not in allowed._off
    assert mdp.bellman_backup(M.P, M.R, 0.9, np.zeros(M.P.shape[0])).shape == M.R.shape


def test_what_a_test_hands_over_runs_with_everything_on():
    """Substitutes, lambdas and bound methods run in the judge with the real course_lib; in
    the kernel too, while the student's own call of the same reference is refused."""
    M = grading.random_mdp(1)
    namespace = {"np": np}
    exec(
        "def student(P, R, gamma, planner, tol=1e-8):\n"
        "    return planner(P, R, gamma)[0], helper(P, R, gamma)[0]\n",
        namespace,
    )
    report = grading.Report("value_iteration", 1)
    with report.case("handed over"):
        V, V2 = report.call(
            namespace["student"],
            M.P,
            M.R,
            0.9,
            lambda P, R, gamma: mdp.value_iteration(P, R, gamma),
            substitute={"helper": mdp.policy_iteration},
        )
    assert report.passed, report.failed
    np.testing.assert_allclose(V, V2, atol=1e-5)
    with report.case("called directly"):
        report.call(lambda P, R, gamma: mdp.value_iteration(P, R, gamma), M.P, M.R, 0.9)
    assert "calls course_lib.mdp.value_iteration" in report.failed[0][1]


def test_a_module_first_imported_during_the_call_is_switched_off_too(monkeypatch):
    import course_lib

    monkeypatch.delitem(sys.modules, "course_lib.calibration", raising=False)
    monkeypatch.delattr(course_lib, "calibration", raising=False)

    def imports_late(P, R, gamma, tol=1e-8):
        from course_lib import calibration

        return calibration.brier_score(np.array([0.5]), np.array([1.0])), None

    report = grading.Report("value_iteration", 1)
    with report.case("late import"):
        report.call(imports_late, np.zeros((1, 1, 1)), np.zeros((1, 1)), 0.9)
    assert "calls course_lib.calibration.brier_score" in report.failed[0][1]
    from course_lib import calibration  # and it works again afterwards

    assert calibration.brier_score(np.array([0.5]), np.array([1.0])) == pytest.approx(0.25)


def test_without_an_allow_table_nothing_is_switched_off(monkeypatch, tmp_path):
    monkeypatch.delenv("COURSE_KIT_ALLOW")
    (tmp_path / "elsewhere").mkdir()
    monkeypatch.chdir(tmp_path / "elsewhere")  # no allow_lists.json here
    M = grading.random_mdp(0)
    report = grading.Report("value_iteration", 1)
    with report.case("delegates"):
        report.call(mdp.value_iteration, M.P, M.R, 0.9)
    assert report.passed and report._off == ()


def test_compare_names_an_exact_relation_as_evidence():
    """A wrong array that is the reference times gamma (or transposed) says so; noise does not."""
    rng = np.random.default_rng(0)
    ref = rng.normal(size=(4, 4)) + 1.0
    assert "0.9 times the reference" in grading.compare(0.9 * ref, ref, "V")
    assert "transposed" in grading.compare(ref.T, ref, "P")
    noisy = grading.compare(ref + rng.normal(size=ref.shape), ref, "V")
    assert "differs from the reference" in noisy and "; yours" not in noisy
    hinted = grading.compare(-ref, ref, "V", hint="check the sign")
    assert "opposite sign" in hinted.bare and hinted.hint == "check the sign"
