"""The release -> submit -> autograde -> feedback pipeline on the toy assignment.

Everything runs on a temporary copy of ``tests/fixtures/toy_course`` (a tiny
repository with ``solutions/toy/`` and ``lectures/``), through real nbgrader.
The expensive work is shared: one module-scoped fixture builds the release,
another runs ``course-kit main`` once (which autogrades every sample and
malformed submission); the tests then inspect the results.
"""

from __future__ import annotations

import copy
import csv
import json
import shutil
from pathlib import Path

import nbformat
import pytest

from autograder import cli, mainjob
from autograder import mutants as mut
from autograder import notebooks as nbs
from autograder.execution import execute_notebook
from autograder.grading import grade
from autograder.paths import Layout
from autograder.release import SyncError, build_lectures, build_release, nbgrader_validate

pytestmark = pytest.mark.slow

FIXTURE = Path(__file__).parent / "fixtures" / "toy_course"


@pytest.fixture(scope="module")
def root(tmp_path_factory) -> Path:
    """A built copy of the toy repository (release and lectures written)."""
    path = tmp_path_factory.mktemp("toy") / "repo"
    shutil.copytree(FIXTURE, path)
    build_release("toy", root=path)
    build_lectures(root=path)
    return path


@pytest.fixture(scope="module")
def main_run(root):
    """``course-kit main`` on the toy repository: (exit code, printed lines)."""
    lines: list[str] = []
    code = mainjob.run(root, say=lines.append)
    return code, lines


def _row(root: Path, student: str) -> dict:
    with (Layout(root).reports / "grades_toy.csv").open() as fh:
        return {r["student_id"]: r for r in csv.DictReader(fh)}[student]


# --------------------------------------------------------------------------- #
# release and sync checks
# --------------------------------------------------------------------------- #
def test_release_has_no_solutions_and_no_hidden_tests(root):
    text = Layout(root).release("toy").read_text()
    assert "return 2 * x" not in text and "BEGIN SOLUTION" not in text
    assert "secret_case" not in text and "HIDDEN TESTS" not in text
    assert "raise NotImplementedError()" in text
    assert (root / "assignments" / "toy" / "numbers.txt").is_file()  # files/ shipped
    nb = nbs.read_notebook(Layout(root).release("toy"))
    assert [c["id"] for c in nb.cells] == [
        c["id"] for c in nbs.read_source(root / "solutions/toy/toy.py").cells
    ]
    assert all("checksum" in nbs.nbgrader_meta(c) for c in nb.cells if nbs.grade_id(c))


def test_release_is_deterministic_and_in_sync(root):
    before = Layout(root).release("toy").read_bytes()
    build_release("toy", root=root)
    assert Layout(root).release("toy").read_bytes() == before
    build_release("toy", check=True, root=root)
    build_lectures(check=True, root=root)


def test_sync_check_detects_a_hand_edited_release(root):
    path = Layout(root).release("toy")
    original = path.read_text()
    data = json.loads(original)
    data["cells"][4]["source"].append("\n# quick fix by hand")
    path.write_text(json.dumps(data, indent=1))
    try:
        with pytest.raises(SyncError) as info:
            build_release("toy", check=True, root=root)
        message = str(info.value)
        assert "assignments/toy/toy.ipynb" in message
        assert "cell 4 (double__visible)" in message
    finally:
        path.write_text(original)
    (root / "assignments" / "toy" / "stray.txt").write_text("x")
    try:
        with pytest.raises(SyncError, match="stray.txt"):
            build_release("toy", check=True, root=root)
    finally:
        (root / "assignments" / "toy" / "stray.txt").unlink()


def test_sync_check_detects_lecture_outputs_and_orphans(root):
    path = root / "lectures" / "toy_lecture.ipynb"
    original = path.read_text()
    nb = nbs.read_notebook(path)
    nb.cells[1].outputs = [nbformat.v4.new_output("stream", name="stdout", text="45\n")]
    nbs.write_notebook(nb, path)
    try:
        with pytest.raises(SyncError, match="toy_lecture.ipynb is out of sync.*cell 1"):
            build_lectures(check=True, root=root)
    finally:
        path.write_text(original)
    orphan = root / "lectures" / "old.ipynb"
    orphan.write_text(original)
    try:
        with pytest.raises(SyncError, match="old.ipynb has no jupytext source"):
            build_lectures(check=True, root=root)
    finally:
        orphan.unlink()


def test_nbgrader_validate_master_passes_and_release_fails_everything(root):
    layout = Layout(root)
    ok, out = nbgrader_validate(layout.course_source("toy") / "toy.ipynb")
    assert ok, out
    ok, out = nbgrader_validate(layout.course_release("toy") / "toy.ipynb", invert=True)
    assert ok, out


# --------------------------------------------------------------------------- #
# the main job: samples, malformed submissions, zip, feedback, reports
# --------------------------------------------------------------------------- #
def test_main_job_succeeds(main_run):
    code, lines = main_run
    assert code == 0, "\n".join(lines)
    assert any("release in sync" in ln for ln in lines)
    assert lines[-1] == "OK"


def test_main_job_writes_the_static_site(root, main_run):
    site = Layout(root).build / "site"
    index = (site / "index.html").read_text()
    for src in (root / "lectures").glob("*.py"):
        assert f'href="{src.stem}.html"' in index
        page = (site / f"{src.stem}.html").read_text()
        assert "jp-OutputArea" in page  # executed: outputs are in the page


def test_reference_gets_full_marks_and_blank_gets_zero(root, main_run):
    ref, blank = _row(root, "reference"), _row(root, "blank")
    assert (ref["status"], ref["score"], ref["max_score"]) == ("graded", "10", "12")
    assert (ref["double"], ref["count_positive"]) == ("5", "5")
    assert ref["explain"] == "" and "2 points await manual grading" in ref["reason"]
    assert (blank["status"], blank["score"], blank["explain"]) == ("graded", "0", "0")


def test_mutant_samples_lose_points_only_where_wrong(root, main_run):
    plus_two = _row(root, "plus_two")
    assert (plus_two["double"], plus_two["count_positive"]) == ("2", "5")  # visible passes
    both = _row(root, "both_wrong")
    assert (both["double"], both["count_positive"]) == ("2", "0")


@pytest.mark.parametrize(
    ("student", "reason"),
    [
        ("bad_json", "not valid JSON: "),
        ("empty_file", "empty file (0 bytes)"),
        ("wrong_name", "wrong file name 'toy_final.ipynb' (expected 'toy.ipynb')"),
        ("deleted_solution", "missing solution cell(s) 'double__solution'"),
        ("duplicate_grade_id", "duplicate grade_id 'double__solution'"),
        ("hoppergrace_1003", "wrong file name 'toy_copy.ipynb'"),
    ],
)
def test_malformed_submissions_fail_to_grade_with_a_reason(root, main_run, student, reason):
    row = _row(root, student)
    assert row["status"] == "failed to grade"
    assert row["score"] == "" and row["double"] == ""  # never a silent 0
    assert reason in row["reason"]
    assert not Layout(root).autograded(student, "toy").exists()


def test_repaired_submissions_are_graded(root, main_run):
    deleted = _row(root, "deleted_test")
    assert (deleted["status"], deleted["score"]) == ("graded", "10")
    assert "restored deleted cell(s) count_positive__hidden" in deleted["reason"]
    graded = nbs.read_notebook(Layout(root).autograded("deleted_test", "toy") / "toy.ipynb")
    hidden = next(c for c in graded.cells if nbs.grade_id(c) == "count_positive__hidden")
    assert "secret_zeros" in hidden.source  # nbgrader put the hidden tests back
    dup = _row(root, "duplicate_cell_id")
    assert (dup["status"], dup["score"]) == ("graded", "10")
    assert "renamed duplicate cell id(s)" in dup["reason"]


def test_lms_zip_is_ingested(root, main_run):
    assert _row(root, "lovelaceada_1001")["score"] == "10"
    assert _row(root, "lms_student_7")["score"] == "10"
    late = _row(root, "turingalan_1002")
    assert late["score"] == "0" and "marked late" in late["reason"]
    assert _row(root, "noetheremmy_1004")["double"] == "2"


def test_csv_columns(root, main_run):
    with (Layout(root).reports / "grades_toy.csv").open() as fh:
        header = next(csv.reader(fh))
    assert header == [
        "student_id",
        "assignment",
        "status",
        "score",
        "max_score",
        "double",
        "count_positive",
        "explain",
        "reason",
    ]


def test_feedback_hides_hidden_code_but_keeps_its_messages(root, main_run):
    layout = Layout(root)
    html = (layout.feedback("plus_two", "toy") / "toy.html").read_text()
    graded = (layout.autograded("plus_two", "toy") / "toy.ipynb").read_text()
    assert "secret_case" in graded  # control: the graded notebook has the hidden code
    assert "secret_case" not in html and "BEGIN HIDDEN TESTS" not in html
    assert "double(-3) returned -1, expected -6" in html  # the hidden test's assertion message
    assert "hidden tests: code not shown in feedback" in html
    ref_html = (layout.feedback("reference", "toy") / "toy.html").read_text()
    assert "hidden double checks passed" in ref_html  # printed by a hidden test
    assert "secret_zeros" not in ref_html


def test_timing_report(root, main_run):
    layout = Layout(root)
    data = json.loads((layout.reports / "timings.json").read_text())
    kinds = {(t["kind"], t["name"]) for t in data}
    assert ("lecture", "toy_lecture") in kinds and ("solution", "toy") in kinds
    assert all(t["ok"] for t in data)
    assert "| toy_lecture | lecture |" in (layout.reports / "timings.md").read_text()
    speed = json.loads((layout.reports / "grading_speed.json").read_text())["toy"]
    assert speed["submissions"] == 10 and speed["mutants"] == 2
    assert 0 < speed["fast_path_per_mutant_s"] < 60 and 0 < speed["nbgrader_per_submission_s"] < 90


# --------------------------------------------------------------------------- #
# fast path vs nbgrader, re-runs, hostile submissions
# --------------------------------------------------------------------------- #
def test_fast_path_gives_the_same_scores_as_nbgrader(root, main_run):
    from nbgrader.api import Gradebook

    layout = Layout(root)
    folder = layout.build / "samples" / "toy" / "folder"
    with Gradebook(layout.gradebook_url) as gb:
        for student in ("reference", "blank", "plus_two", "both_wrong", "deleted_test"):
            nb = nbs.read_notebook(folder / student / "toy.ipynb")
            fast = mut.fast_grade("toy", nb, root)
            graded = gb.find_submission_notebook("toy", "toy", student)
            slow = {g.name: (g.auto_score, g.max_score) for g in graded.grades}
            assert fast == slow, student


def test_every_mutant_is_caught_by_the_fast_path(root):
    mutants, samples = mut.load_catalogue("toy", root)
    assert [m.name for m in mutants] == ["double/plus_two", "count_positive/counts_zero"]
    assert samples["blank"] is None and samples["reference"] == []
    results = mut.check_mutants("toy", root, workers=2)
    assert [r.mutant.name for r in results] == [m.name for m in mutants]
    for result in results:
        assert result.ok, result.problems
    assert results[0].exercises == {"double": 2.0, "count_positive": 5.0}  # explain waits for a TA


def test_rerun_gives_identical_scores_and_no_stale_grades(root, main_run, tmp_path):
    from nbgrader.api import Gradebook

    layout = Layout(root)
    subs = tmp_path / "subs"
    subs.mkdir()
    ref = mut.reference_submission("toy", root)
    nbs.write_notebook(ref, subs / "rerun_a.ipynb")
    nbs.write_notebook(
        mut.mutant_submission("toy", ["double/plus_two"], root), subs / "rerun_b.ipynb"
    )
    first = grade("toy", subs, root=root, rebuild=False)
    second = grade("toy", subs, root=root, rebuild=False)
    assert [(r.student_id, r.cells) for r in first] == [(r.student_id, r.cells) for r in second]
    assert [r.score for r in first] == [10, 7]

    # the same student resubmits: a blank notebook, then a broken one
    nbs.write_notebook(mut.blank_submission("toy", root), subs / "rerun_a.ipynb")
    (subs / "rerun_b.ipynb").write_text("{ broken")
    third = {r.student_id: r for r in grade("toy", subs, root=root, rebuild=False)}
    assert third["rerun_a"].score == 0  # not the stale 10
    assert third["rerun_b"].status == "failed to grade"
    assert not layout.autograded("rerun_b", "toy").exists()
    assert not layout.feedback("rerun_b", "toy").exists()
    with Gradebook(layout.gradebook_url) as gb:
        assert "rerun_b" not in [s.student.id for s in gb.find_assignment("toy").submissions]


def test_hostile_submissions_do_not_stop_the_batch(root, main_run, tmp_path):
    ref = mut.reference_submission("toy", root)

    def with_code(grade_id: str, code: str):
        nb = copy.deepcopy(ref)
        next(c for c in nb.cells if nbs.grade_id(c) == grade_id).source = code
        return nb

    subs = tmp_path / "hostile"
    looping = "def double(x):\n    while True:\n        pass\n"
    chatty = (
        "for i in range(5000):\n    print(i)\n"
        "def count_positive(xs):\n    return sum(1 for x in xs if x > 0)\n"
    )
    nbs.write_notebook(with_code("double__solution", looping), subs / "looper.ipynb")
    nbs.write_notebook(
        with_code("count_positive__solution", "import os\nos._exit(1)\n"), subs / "killer.ipynb"
    )
    nbs.write_notebook(with_code("count_positive__solution", chatty), subs / "chatty.ipynb")
    nbs.write_notebook(ref, subs / "fine.ipynb")
    rows = {r.student_id: r for r in grade("toy", subs, root=root, rebuild=False, cell_timeout=2)}
    # timed out and interrupted: double's tests get 0, the rest is graded
    assert rows["looper"].exercises == {"double": 0.0, "count_positive": 5.0, "explain": None}
    assert rows["killer"].status == "failed to grade" and "kernel died" in rows["killer"].reason
    assert rows["chatty"].score == 10
    assert rows["fine"].score == 10
    graded = nbs.read_notebook(Layout(root).autograded("chatty", "toy") / "toy.ipynb")
    cell = next(c for c in graded.cells if nbs.grade_id(c) == "count_positive__solution")
    assert cell.outputs[0].text.count("\n") <= 1000 and "Output truncated" in cell.outputs[0].text


def test_execute_notebook_times_a_lecture(root):
    seconds = execute_notebook(root / "lectures" / "toy_lecture.ipynb", timeout=60)
    assert 0 < seconds < 60


def test_cli_commands(root, main_run, tmp_path, capsys):
    assert cli.main(["check-env"]) == 0
    assert "nbgrader" in capsys.readouterr().out
    assert cli.main(["--root", str(root), "build", "--check"]) == 0
    assert cli.main(["--root", str(root), "samples", "toy", str(tmp_path / "s")]) == 0
    assert (tmp_path / "s" / "lms.zip").is_file()
    out_csv = tmp_path / "one.csv"
    code = cli.main(
        [
            "--root",
            str(root),
            "grade",
            "toy",
            str(tmp_path / "s" / "folder" / "reference"),
            "--csv",
            str(out_csv),
            "--no-feedback",
        ]
    )
    assert code == 0 and "reference,toy,graded,10,12" in out_csv.read_text()
