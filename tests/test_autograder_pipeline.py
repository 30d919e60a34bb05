"""The release -> submit -> autograde -> feedback pipeline on the toy assignment.

Everything runs on a temporary copy of ``tests/fixtures/toy_course`` (a tiny
repository with ``solutions/toy/`` and ``lectures/``). The expensive work is
shared: one module-scoped fixture builds the release, another runs
``course-kit main`` once (which grades the lean sample class, malformed
submissions and an LMS zip on the sandboxed path); the tests then inspect the
results. One test checks that plain nbgrader (``nbgrader autograde`` in a
temporary course) gives the kit's scores for the reference and the blank release.
"""

from __future__ import annotations

import csv
import json
import shutil
import textwrap
from pathlib import Path

import nbformat
import pytest

from autograder.cli import commands as cli
from autograder.cli import mainjob
from autograder.course.release import (
    SyncError,
    build_lectures,
    build_release,
    nbgrader_validate,
    nbgrader_validate_all,
)
from autograder.notebook import notebooks as nbs
from autograder.notebook.execution import NotebookExecutionError, execute_notebook, run_notebook
from autograder.paths import Layout
from autograder.qa import mutants as mut
from autograder.qa import rounds as qa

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


def test_nbgrader_validate_all_gives_each_notebook_its_own_verdict(root):
    """One process, two notebooks: the master passes, the blank release does not, and each
    text is that notebook's part of the output."""
    layout = Layout(root)
    master = (layout.course_source("toy") / "toy.ipynb").resolve()
    blank = (layout.course_release("toy") / "toy.ipynb").resolve()
    got = nbgrader_validate_all([master, blank])
    assert got[master][0] and str(master) in got[master][1] and str(blank) not in got[master][1]
    assert not got[blank][0] and str(blank) in got[blank][1]
    assert "failed" in got[blank][1].lower()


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
        assert f'href="lectures/{src.stem}.html"' in index
        page = (site / "lectures" / f"{src.stem}.html").read_text()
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
    # the lean class repairs the blank release: 0 points, the repair noted
    deleted = _row(root, "deleted_test")
    assert (deleted["status"], deleted["score"]) == ("graded", "0")
    assert "restored deleted cell(s) count_positive__hidden" in deleted["reason"]
    graded = nbs.read_notebook(Layout(root).autograded("deleted_test", "toy") / "toy.ipynb")
    hidden = next(c for c in graded.cells if nbs.grade_id(c) == "count_positive__hidden")
    assert "secret_zeros" in hidden.source  # the hidden tests were put back
    dup = _row(root, "duplicate_cell_id")
    assert (dup["status"], dup["score"]) == ("graded", "0")
    assert "renamed duplicate cell id(s)" in dup["reason"]


def test_lms_zip_is_ingested(root, main_run):
    lovelace = _row(root, "lovelaceada_1001")  # the first sample student with a mistake
    assert (lovelace["score"], lovelace["double"], lovelace["count_positive"]) == ("7", "2", "5")
    assert _row(root, "lms_student_7")["score"] == "0"
    late = _row(root, "turingalan_1002")
    assert late["score"] == "0" and "marked late" in late["reason"]
    assert _row(root, "hoppergrace_1003")["status"] == "failed to grade"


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
    assert ("grading", "toy/reference") in kinds
    assert all(t["ok"] for t in data)
    assert "| toy_lecture | lecture |" in (layout.reports / "timings.md").read_text()
    code, lines = main_run
    assert any("CPU s" in ln and "toy_lecture" in ln for ln in lines)


def test_main_job_runs_no_catalogue_qa(main_run):
    _, lines = main_run
    assert not any("mutants of" in ln or "round" in ln for ln in lines)


# --------------------------------------------------------------------------- #
# plain nbgrader and the kit agree; QA in rounds on the toy
# --------------------------------------------------------------------------- #
def test_plain_nbgrader_and_the_kit_agree_on_reference_and_blank(tmp_path):
    """``nbgrader autograde`` (in the student's kernel, no sandbox) gives the kit's scores."""
    from nbgrader.api import Gradebook

    from autograder.course.nbgrader_config import nbgrader_api
    from autograder.grading.worker import SubmissionTask, grade_one

    repo = tmp_path / "repo"
    shutil.copytree(FIXTURE, repo)
    build_release("toy", root=repo)
    layout = Layout(repo)
    students = {
        "ref": mut.reference_submission("toy", repo),
        "blank": mut.blank_submission("toy", repo),
    }
    kit = {}
    with nbgrader_api(layout.course) as api:
        for student, nb in students.items():
            path = layout.submitted(student, "toy") / "toy.ipynb"
            nbs.write_notebook(nb, path)
            with api.gradebook as gb:
                gb.update_or_create_student(student)
            result = api.autograde("toy", student, force=True, create=True)
            assert result["success"], result.get("log", "")[-2000:]
            kit[student] = grade_one(SubmissionTask("toy", student, path, None, repo)).cells
    with Gradebook(layout.gradebook_url) as gb:
        for student in students:
            graded = gb.find_submission_notebook("toy", "toy", student)
            plain = {g.name: (g.auto_score, float(g.max_score)) for g in graded.grades}
            assert plain == kit[student], student
    assert kit["ref"]["double__hidden"] == (3.0, 3.0) and kit["blank"]["double__hidden"][0] == 0


def test_qa_grades_the_toy_catalogue_in_rounds(root):
    verdicts = qa.run_qa(["toy"], root, workers=2)
    by_name = {v.check.name: v for v in verdicts}
    assert set(by_name) == {
        "reference",
        "blank",
        "double/plus_two",
        "count_positive/counts_zero",
        "double/variant_sum",
    }
    assert all(v.ok for v in verdicts), [v.problems for v in verdicts]
    # the two mutants of different exercises share a round; the variant of double cannot
    assert by_name["double/plus_two"].decided_by == "round 0 (2 entries)"
    assert by_name["count_positive/counts_zero"].decided_by == "round 0 (2 entries)"
    # alone in its round, and its names reach no test of count_positive: only double is graded
    assert by_name["double/variant_sum"].points == {"double": 5.0}


def test_qa_splits_an_inconclusive_round_and_names_the_culprit(root):
    """A 'variant' that is wrong makes the round inconclusive: graded alone, it is named."""
    wrong = mut.Mutant(
        "double/variant_wrong",
        "double__solution",
        "not actually correct",
        'def double(x):\n    """Return 2 * x."""\n    return x + 2\n',
    )
    checks = [
        qa.Check("toy", "variant", wrong),
        qa.Check("toy", "mutant", mut.load_catalogue("toy", root)[0][1]),
    ]
    (rnd,) = qa.plan_rounds("toy", root, entries=checks)
    verdicts = qa.check_round(rnd, root)
    assert [v.check.name for v in verdicts] == [
        "double/variant_wrong",
        "count_positive/counts_zero",
    ]
    bad, good = verdicts
    assert bad.decided_by.startswith("alone (round 0 split: double/variant_wrong loses points")
    assert not bad.ok and "is correct but loses points in 'double'" in bad.problems[0]
    assert good.ok and good.decided_by.startswith("alone (round 0 split")


# --------------------------------------------------------------------------- #
# notebooks: wall and CPU time
# --------------------------------------------------------------------------- #
def test_execute_notebook_times_a_lecture(root):
    took = execute_notebook(root / "lectures" / "toy_lecture.ipynb", timeout=60)
    assert took.wall_seconds > 0 and took.cpu_seconds >= 0
    assert "CPU" in str(took)


def test_run_notebook_measures_the_kernels_cpu_time_children_included():
    burn = "import time\nt = time.process_time()\nwhile time.process_time() - t < 0.6:\n    pass\n"
    child = textwrap.dedent("""
        import subprocess, sys
        subprocess.run([sys.executable, "-c",
                        "import time\\nt = time.process_time()\\n"
                        "while time.process_time() - t < 0.6:\\n    pass"], check=True)
    """)
    nb = nbformat.v4.new_notebook(
        cells=[
            nbformat.v4.new_code_cell(burn),
            nbformat.v4.new_code_cell("import time\ntime.sleep(1.0)"),
            nbformat.v4.new_code_cell(child),
        ]
    )
    _, took = run_notebook(nb, timeout=120)
    # 0.6 s in the kernel + 0.6 s in a child (+ the child's start-up); the sleep is not CPU
    assert 1.2 <= took.cpu_seconds < took.wall_seconds
    assert took.wall_seconds >= 1.0


def test_run_notebook_names_the_slowest_cell():
    """Only sleeps differ here, so the answer does not depend on machine load (a CPU burn can
    take any wall time on a busy machine: CI once saw a 0.6 CPU-s cell take 1.6 s)."""
    nb = nbformat.v4.new_notebook(
        cells=[
            nbformat.v4.new_code_cell("x = 1"),
            nbformat.v4.new_code_cell("import time\ntime.sleep(2.5)"),
            nbformat.v4.new_code_cell("y = 2"),
        ]
    )
    _, took = run_notebook(nb, timeout=120)
    assert took.slowest_cell == 1
    assert took.slowest_seconds >= 2.5


def test_run_notebook_fails_a_cell_that_only_an_interrupt_released():
    """nbclient interrupts a cell that exceeds the timeout; if the cell then ends without an
    error (here it swallows the KeyboardInterrupt), the notebook still fails, naming the cell."""
    stubborn = textwrap.dedent("""
        import time
        t = time.monotonic()
        while time.monotonic() - t < 4:
            try:
                time.sleep(0.05)
            except KeyboardInterrupt:
                pass
    """)
    nb = nbformat.v4.new_notebook(
        cells=[nbformat.v4.new_code_cell("x = 1"), nbformat.v4.new_code_cell(stubborn)]
    )
    with pytest.raises(NotebookExecutionError, match=r"cell 1: no reply within 2 s"):
        run_notebook(nb, timeout=2)


# --------------------------------------------------------------------------- #
# the command line
# --------------------------------------------------------------------------- #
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
    capsys.readouterr()
    assert cli.main(["--root", str(root), "qa", "toy", "--workers", "1"]) == 0
    out = capsys.readouterr().out
    assert "toy:double/plus_two" in out and "5 check(s): 5 hold, 0 NOT OK" in out
