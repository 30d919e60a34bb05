"""Small units of the autograder: mutants, grade rows and reports, check-env (no kernel)."""

from __future__ import annotations

import csv
import shutil
from pathlib import Path

import pytest

from autograder import cli
from autograder.env import check_environment, environment_ok
from autograder.mutants import CatalogueBuilder, Mutant, load_catalogue, solution_code
from autograder.paths import REPO_ROOT, Layout, discover_assignments
from autograder.report import FAILED, GRADED, GradeRow, by_exercise, export_csv, format_table

FIXTURE = Path(__file__).parent / "fixtures" / "toy_course"


# --------------------------------------------------------------------------- #
# mutants
# --------------------------------------------------------------------------- #
def test_mutant_defaults_and_validation():
    m = Mutant(
        "double/plus_two", "double__solution", "adds 2", "def double(x):\n    return x + 2\n"
    )
    assert m.loses == ("double",)
    with pytest.raises(ValueError, match="<exercise>/<mistake>"):
        Mutant("plus_two", "double__solution", "adds 2", "x")
    with pytest.raises(ValueError, match="grade id"):
        Mutant("double/plus_two", "double", "adds 2", "x")
    with pytest.raises(TypeError, match="tuple"):
        Mutant("double/plus_two", "double__solution", "adds 2", "x", loses="double")


def test_load_catalogue_from_the_fixture():
    mutants, samples = load_catalogue("toy", FIXTURE)
    assert [m.cell for m in mutants] == ["double__solution", "count_positive__solution"]
    assert samples["both_wrong"] == ["double/plus_two", "count_positive/counts_zero"]


def test_catalogue_errors_and_defaults(tmp_path):
    shutil.copytree(FIXTURE, tmp_path / "repo")
    path = tmp_path / "repo" / "solutions" / "toy" / "mutants.py"
    path.write_text(path.read_text() + '\nSAMPLES["typo"] = ["double/plus_too"]\n')
    with pytest.raises(ValueError, match="unknown mutants"):
        load_catalogue("toy", tmp_path / "repo")
    path.unlink()
    assert load_catalogue("toy", tmp_path / "repo") == ([], {"reference": [], "blank": None})


def test_solution_code_drops_only_marker_lines():
    src = "def f(x):\n    ### BEGIN SOLUTION\n    return x\n    ### END SOLUTION\n"
    assert solution_code(src) == "def f(x):\n    return x\n"


def test_assignments_are_discovered_by_folder(tmp_path):
    shutil.copytree(FIXTURE, tmp_path / "repo")
    (tmp_path / "repo" / "solutions" / "m9").mkdir()
    (tmp_path / "repo" / "solutions" / "m9" / "m9.py").write_text("# %%\n1\n")
    (tmp_path / "repo" / "solutions" / "scratch").mkdir()  # no scratch.py: not an assignment
    assert discover_assignments(tmp_path / "repo") == ["m9", "toy"]


# --------------------------------------------------------------------------- #
# grade rows, CSV, table
# --------------------------------------------------------------------------- #
def test_by_exercise_sums_cells_and_marks_manual_ones():
    cells = {"a__visible": (1.0, 2.0), "a__hidden": (3.0, 3.0), "q__answer": (None, 2.0)}
    assert by_exercise(cells) == ({"a": 4.0, "q": None}, {"a": 5.0, "q": 2.0})
    assert by_exercise(cells, autograded_only=True) == ({"a": 4.0}, {"a": 5.0})


def _rows():
    maxima = {"double": 5.0, "count_positive": 5.0}
    good = GradeRow(
        "alice", "toy", GRADED, 7.0, 10.0, {"double": 2.0, "count_positive": 5.0}, maxima
    )
    bad = GradeRow(
        "bob",
        "toy",
        FAILED,
        None,
        10.0,
        {"double": None, "count_positive": None},
        maxima,
        reason="not valid JSON: Expecting value at line 1 column 1",
    )
    return [good, bad]


def test_export_csv(tmp_path):
    path = export_csv(_rows(), tmp_path / "out" / "grades.csv")
    rows = list(csv.reader(path.open()))
    assert rows[0] == [
        "student_id",
        "assignment",
        "status",
        "score",
        "max_score",
        "double",
        "count_positive",
        "reason",
    ]
    assert rows[1] == ["alice", "toy", "graded", "7", "10", "2", "5", ""]
    assert rows[2][:7] == ["bob", "toy", "failed to grade", "", "10", "", ""]
    assert rows[2][7].startswith("not valid JSON")


def test_format_table_is_fixed_width():
    lines = format_table(_rows()).splitlines()
    assert lines[0].split() == ["student", "status", "score", "double", "count_positive", "reason"]
    assert set(lines[1]) <= {"-", " "}
    assert "7/10" in lines[2] and "2/5" in lines[2]
    assert "failed to grade" in lines[3] and "not valid JSON" in lines[3]
    assert lines[2].index("7/10") == lines[3].index("-  ")  # columns line up


# --------------------------------------------------------------------------- #
# check-env
# --------------------------------------------------------------------------- #
def test_check_env_passes_here_and_reports_what_is_missing(tmp_path, capsys):
    assert environment_ok(check_environment())
    fake = tmp_path / "pyproject.toml"
    fake.write_text(
        '[project]\nname = "x"\nrequires-python = ">=3.11"\n'
        'dependencies = ["nbgrader==0.1.0", "surely-not-installed-pkg>=1"]\n'
    )
    checks = {c.name: c for c in check_environment(fake)}
    assert checks["nbgrader"].status == "INCOMPATIBLE"
    assert checks["surely-not-installed-pkg"].status == "MISSING"
    assert not environment_ok(list(checks.values()))
    assert cli.main(["check-env"]) == 0
    assert "environment ok" in capsys.readouterr().out


def test_nbgrader_tools_are_found_without_an_activated_venv(monkeypatch):
    """nbgrader runs `alembic` by name; CI calls .venv/bin/... without activating the venv."""
    import shutil

    from autograder import nbgrader_config

    monkeypatch.setenv("PATH", "/usr/bin:/bin")
    assert shutil.which("alembic") is None  # as on a fresh CI machine
    nbgrader_config._put_interpreter_tools_on_path()
    assert shutil.which("alembic") is not None


def test_catalogue_builder_edits_the_master_and_fails_on_drift():
    build = CatalogueBuilder(Layout(REPO_ROOT).master("m1_mdp_irl"))
    reference = build.solutions["value_iteration__solution"]
    edit = ("Q.argmax(axis=1)", "Q.argmin(axis=1)")
    mutant = build.edit("value_iteration/argmin", "argmin", edit)
    assert mutant.cell == "value_iteration__solution" and mutant.loses == ("value_iteration",)
    assert mutant.code == reference.replace(*edit) != reference
    assert "BEGIN SOLUTION" not in mutant.code
    with pytest.raises(ValueError, match="occurs 0 times"):
        build.edit("value_iteration/x", "text the master does not contain", ("no such text", ""))
    answer = build.full("q_shaping/a", "answers a", 'answer_shaping = "a"')
    assert answer.cell == "q_shaping__answer" and answer.code == 'answer_shaping = "a"\n'

