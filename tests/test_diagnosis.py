"""Mistake fingerprints: the diagnosis a student reads, and the tables of the seven assignments."""

import json
from pathlib import Path

import numpy as np
import pytest

from autograder.paths import REPO_ROOT, Layout
from autograder.qa import fingerprints
from autograder.qa.mutants import read_catalogue
from course_lib import _diagnosis, grading

ASSIGNMENTS = sorted(p.parent.name for p in (REPO_ROOT / "solutions").glob("*/mutants.py"))


def right(x):
    return 2 * x


def no_double(x):  # the known mistake "forgets the factor 2"
    return x


def plus_one(x):  # a known mistake that is right nowhere
    return 2 * x + 1


def unforeseen(x):  # a mistake the table does not know
    return -x


CASES = [np.arange(3.0), np.array([1.0, -2.0, 5.0]), np.array([0.5])]


def _report(fn, points=4):
    report = grading.Report("double", points=points)
    for i, x in enumerate(CASES):
        label = "[factor] case 0: twice x" if i == 0 else f"case {i}"
        with report.case(label):
            y = report.call(fn, x)
            report.require(
                grading.compare(y, 2 * x, "y", hint="the result is twice x: multiply by 2")
            )
    return report


def _text(report, capsys) -> str:
    """What the cell prints (or raises, with no case passed)."""
    try:
        report.score()
    except grading.GradingFailure as failure:
        return str(failure).strip("\n")
    return capsys.readouterr().out


def _write_table(tmp_path, monkeypatch, exercise, report_of, right_fn, mutants) -> Path:
    """Write a mistake table for ``exercise`` as the generator does, and point the grader at it.

    ``report_of(fn)`` grades ``fn`` on the exercise's cases (a :class:`grading.Report`);
    ``mutants`` maps a name to ``(words, tag, fn)``.
    """

    def encoded(report):
        return {
            _diagnosis.case_key(report.points, label): [_diagnosis.encode(f) for f in fps]
            for label, fps in report.outputs.items()
        }

    entry = {"hash": "x", "visible": [], "reference": encoded(report_of(right_fn)), "mutants": {}}
    for name, (words, tag, fn) in mutants.items():
        report = report_of(fn)
        failed = {label for label, _ in report.failed}
        entry["mutants"][name] = {
            "words": words,
            "tag": tag,
            "cases": {
                key: {"fail": key.split("|", 1)[1] in failed, "out": out}
                for key, out in encoded(report).items()
            },
        }
    path = tmp_path / "fingerprints.json"
    path.write_text(json.dumps({"version": 1, "exercises": {exercise: entry}}))
    monkeypatch.setenv("COURSE_KIT_FINGERPRINTS", str(path))
    return path


@pytest.fixture
def table(tmp_path, monkeypatch):
    """A table for the exercise ``double`` with two known mistakes, as the generator writes it."""
    return _write_table(
        tmp_path,
        monkeypatch,
        "double",
        _report,
        right,
        {
            "double/no_factor": ("forgets the factor 2", "factor", no_double),
            "double/plus_one": ("adds 1", None, plus_one),
        },
    )


def test_a_known_mistake_is_named_first_with_its_tag_and_hint(table, capsys):
    lines = _text(_report(no_double), capsys).splitlines()
    assert lines[1].startswith("  Diagnosis: ") and "forgets the factor 2" in lines[1]
    assert "[known mistake: double/no_factor]" in lines[1]
    assert lines[2].startswith("  FAILED [factor] case 0") and "multiply by 2" in lines[2]


def test_an_unknown_mistake_gets_no_guessed_cause(table, capsys):
    out = _text(_report(unforeseen), capsys)
    assert "match none of the known mistakes" in out
    assert "[factor]" not in out and "multiply by 2" not in out  # unconfirmed: not named
    assert "y differs from the reference" in out  # what differs is still said


def test_a_different_known_mistake_does_not_confirm_another_tag(table, capsys):
    out = _text(_report(plus_one), capsys)
    assert "[known mistake: double/plus_one]" in out
    assert "[factor]" not in out and "multiply by 2" not in out


def test_a_known_mistake_that_fails_a_case_the_student_passed_is_not_named(table, capsys):
    """The student's y equals the no-factor mistake's on the failed cases 0 and 1, but the
    student passed case 2, which that mistake fails: it is not the student's mistake."""

    def right_on_short_inputs(x):
        return x if len(x) > 1 else 2 * x

    report = _report(right_on_short_inputs)
    assert [label for label, _ in report.failed] == ["[factor] case 0: twice x", "case 1"]
    out = _text(report, capsys)
    assert "match none of the known mistakes" in out
    assert "double/no_factor" not in out and "multiply by 2" not in out
    # the same failed results without the passed case: the mistake is named (the control)
    assert _diagnosis.diagnose("double", 4, {k: report.outputs[k] for k, _ in report.failed}) == [
        "double/no_factor"
    ]


def test_mistakes_the_cases_cannot_tell_apart_confirm_no_single_hint(table, capsys):
    """Two candidates with different tags: the diagnosis lists both, no case hint is shown
    (the hint of one would name a cause the evidence does not single out)."""
    data = json.loads(table.read_text())
    mutants = data["exercises"]["double"]["mutants"]
    mutants["double/halved_twice"] = {
        "words": "halves the input, then doubles it twice",
        "tag": "other",
        "cases": mutants["double/no_factor"]["cases"],
    }
    table.write_text(json.dumps(data))
    out = _text(_report(no_double), capsys)
    assert "several known mistakes" in out and "double/halved_twice" in out
    assert "double/no_factor" in out
    assert "multiply by 2" not in out and "[factor]" not in out


def test_a_right_answer_with_noise_is_no_mistake(table, capsys):
    out = _text(_report(lambda x: 2 * x + 1e-3 * (x == 0.5)), capsys)
    assert "known mistake:" not in out


def test_without_a_table_labels_and_hints_are_shown_as_written(monkeypatch, tmp_path, capsys):
    monkeypatch.delenv("COURSE_KIT_FINGERPRINTS", raising=False)
    monkeypatch.chdir(tmp_path)
    out = _text(_report(no_double), capsys)
    assert "Diagnosis" not in out and "FAILED [factor] case 0" in out and "multiply by 2" in out


def test_the_cap_never_hides_the_diagnosis(table, capsys):
    report = grading.Report("double", points=4)
    for i in range(9):
        with report.case(f"case {i}"):
            report.require(grading.compare(report.call(no_double, np.ones(2)), 2.0, "y"))
    with pytest.raises(grading.GradingFailure) as failure:
        report.score()
    text = str(failure.value)
    assert "... and 4 more failed cases" in text
    assert text.index("Diagnosis") < text.index("FAILED")


def test_fingerprints_compare_within_tolerance_and_sample_large_values():
    a = np.linspace(0, 1, 10_000)
    stored = _diagnosis.decode(_diagnosis.encode(_diagnosis.fingerprint((a, 3))))
    assert stored[1].startswith("sample")
    assert _diagnosis.distance(_diagnosis.fingerprint((a + 1e-9, 3)), stored) < 1e-8
    assert _diagnosis.distance(_diagnosis.fingerprint((a * 1.01, 3)), stored) > 1e-3
    assert _diagnosis.distance(_diagnosis.fingerprint((a, 4)), stored) > 1e-3
    assert _diagnosis.distance(_diagnosis.fingerprint(a), stored) == np.inf  # other structure
    nan = _diagnosis.decode(_diagnosis.encode(_diagnosis.fingerprint(np.array([np.nan, 1.0]))))
    assert _diagnosis.distance(_diagnosis.fingerprint(np.array([np.nan, 1.0])), nan) == 0.0
    assert _diagnosis.distance(_diagnosis.fingerprint(np.array([0.0, 1.0])), nan) == np.inf


# --------------------------------------------------------------------------- #
# the committed tables                                                        #
# --------------------------------------------------------------------------- #
@pytest.mark.parametrize("assignment", ASSIGNMENTS)
def test_tables_are_fresh_and_every_mutant_is_diagnosed_as_itself(assignment):
    """Offline: each mutant's own hidden outputs diagnose it (``course-kit qa`` checks the
    same on the grading path)."""
    assert fingerprints.stale(assignment) == [], "rebuild the table: course-kit qa " + assignment
    table = fingerprints.load(assignment)
    names = {m.name for m in read_catalogue(assignment).mutants}
    problems = []
    for entry in table.values():
        for name, m in entry["mutants"].items():
            names.discard(name)
            if fingerprints.comparable(entry, name) and not m["self"]:
                problems.append(f"{name} is not diagnosed as itself")
    assert not problems
    assert not {n for n in names if n.split("/")[0] not in table}, "mutants without fingerprints"


@pytest.mark.parametrize("assignment", ASSIGNMENTS)
def test_the_release_ships_visible_cases_only(assignment):
    """Hidden cases' outputs (the reference's and the mistakes') stay on the grader's side."""
    shipped = Layout(REPO_ROOT).assignments / assignment / fingerprints.VISIBLE_FILE
    data = json.loads(shipped.read_text())
    for ex, entry in data["exercises"].items():
        keys = set(entry["reference"]) | {k for m in entry["mutants"].values() for k in m["cases"]}
        assert keys <= set(entry["visible"]), f"{ex}: hidden cases in the release"
    assert not list((Layout(REPO_ROOT).assignments / assignment).glob(fingerprints.GRADER_FILE))


@pytest.mark.slow
def test_feedback_of_a_graded_submission_shows_the_diagnosis_first(tmp_path):
    """On the grading path (sandbox + judge): the judge finds the grader's table, the message
    names the mistake first, and an unconfirmed watch-out tag is not shown."""
    import html
    import re

    from autograder.grading.worker import SubmissionTask, grade_one
    from autograder.notebook import notebooks as nbs
    from autograder.qa.mutants import submission_with
    from autograder.qa.rounds import DEFAULT_LIMITS

    a = "m6_reward_design"
    cat = {m.name: m for m in read_catalogue(a).mutants}
    nb = submission_with(a, [cat["ellipsoid_repeated_irl/radius_not_squared"]])
    path = nbs.write_notebook(nb, tmp_path / "s" / f"{a}.ipynb")
    row = grade_one(
        SubmissionTask(
            assignment=a,
            student="s",
            notebook=path,
            problem=None,
            root=REPO_ROOT,
            limits=DEFAULT_LIMITS,
            feedback=True,
        )
    )
    for gid in ("ellipsoid_repeated_irl__visible", "ellipsoid_repeated_irl__hidden"):
        lines = row.messages[gid]
        assert lines[0].startswith("Diagnosis:"), lines[:2]
        assert "[known mistake: ellipsoid_repeated_irl/radius_not_squared]" in lines[0]
        assert not any(
            ln.startswith("FAILED [") for ln in lines
        )  # [cut-sign], [scale]: not confirmed
    text = html.unescape(re.sub(r"<[^>]+>", "", row.feedback_html))
    start = text.index("ellipsoid_repeated_irl: 1 of 7 cases passed")
    assert text.index("Diagnosis:", start) < text.index("FAILED", start)


NEAR_CASES = [
    np.array([1.0, 2.0]),
    np.array([3.0, -1.0]),
    np.array([0.5, 4.0]),
    np.array([2.0, 2.0]),
]


def _near_report(fn):
    report = grading.Report("half", points=4)
    for i, x in enumerate(NEAR_CASES):
        with report.case(f"case {i}"):
            report.require(grading.compare(report.call(fn, x), x / 2, "y"))
    return report


def test_a_near_match_needs_results_that_are_not_all_zeros(tmp_path, monkeypatch):
    """Blind round E (M4a): a student whose answer is 0 in every case was told, on "all failed
    cases but one", that they made a different mistake whose answer is 0 in most cases. Zeros
    agree with any such mistake: they no longer count towards a near match."""

    def zero_but_last(x):  # the known mistake: 0, except where both entries are equal
        return x if x[0] == x[1] else np.zeros_like(x)

    def same_but_last(x):  # the known mistake: x itself, except there
        return 3 * x if x[0] == x[1] else x

    _write_table(
        tmp_path,
        monkeypatch,
        "half",
        _near_report,
        lambda x: x / 2,
        {"half/zeros": ("zeros", None, zero_but_last), "half/same": ("same", None, same_but_last)},
    )

    def failed_of(fn):
        report = _near_report(fn)
        return {label: report.outputs[label] for label, _ in report.failed}

    zeros = failed_of(lambda x: np.zeros_like(x))  # the student: zeros everywhere
    assert _diagnosis.diagnose_detail("half", 4, zeros) == ([], False)
    same = failed_of(lambda x: x)  # positive control: informative results still near-match
    assert _diagnosis.diagnose_detail("half", 4, same) == (["half/same"], True)
