"""Small units of the autograder (no kernel): mutants, QA rounds and verdicts, grade rows and
reports, check-env, the command line on bad input."""

from __future__ import annotations

import csv
import shutil
import sys
from pathlib import Path

import pytest

from autograder.cli import commands as cli
from autograder.cli.env import check_environment, environment_ok, format_checks
from autograder.paths import REPO_ROOT, Layout, discover_assignments
from autograder.qa.mutants import CatalogueBuilder, Mutant, load_catalogue, solution_code
from autograder.reporting.report import (
    FAILED,
    GRADED,
    GradeRow,
    by_exercise,
    export_csv,
    format_table,
)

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


def test_check_env_requires_the_grader_extra_and_not_the_cluster_one(tmp_path):
    fake = tmp_path / "pyproject.toml"
    fake.write_text(
        '[project]\nname = "x"\nrequires-python = ">=3.11"\ndependencies = []\n'
        "[project.optional-dependencies]\n"
        'grader = ["surely-not-installed-grader-pkg>=1"]\n'
        'cluster = ["surely-not-installed-cluster-pkg>=1"]\n'
    )
    checks = {c.name: c for c in check_environment(fake)}
    assert checks["surely-not-installed-grader-pkg"].required
    assert not checks["surely-not-installed-cluster-pkg"].required
    assert not environment_ok(list(checks.values()))
    assert "(cluster, optional)" in format_checks(list(checks.values()))


def test_nbgrader_tools_are_found_without_an_activated_venv(monkeypatch):
    """nbgrader runs `alembic` by name; CI calls .venv/bin/... without activating the venv."""
    import shutil

    from autograder.course import nbgrader_config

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


# --------------------------------------------------------------------------- #
# the command line refuses bad input before anything slow starts
# --------------------------------------------------------------------------- #
@pytest.fixture
def toy_repo(tmp_path) -> Path:
    repo = tmp_path / "repo"
    shutil.copytree(FIXTURE, repo)
    reports = Layout(repo).reports
    reports.mkdir(parents=True)
    (reports / "cohort_toy.md").write_text("earlier report\n")
    return repo


@pytest.mark.parametrize(
    ("files", "ignored"),
    [
        ({}, "(it is empty)"),
        ({"readme.txt": "hello"}, "(ignored: readme.txt)"),
        ({"notes/\x1b[31mred.txt": "x"}, "(ignored: notes/\\x1b[31mred.txt)"),
    ],
)
def test_grade_without_notebooks_fails_and_keeps_the_reports(
    toy_repo, tmp_path, capsys, files, ignored
):
    folder = tmp_path / "subs"
    folder.mkdir()
    for name, text in files.items():
        (folder / name).parent.mkdir(parents=True, exist_ok=True)
        (folder / name).write_text(text)
    assert cli.main(["--root", str(toy_repo), "grade", "toy", str(folder)]) == 2
    err = capsys.readouterr().err
    assert f"no notebooks found in {folder} {ignored}" in err
    assert (Layout(toy_repo).reports / "cohort_toy.md").read_text() == "earlier report\n"
    assert not Layout(toy_repo).course.exists()  # nothing started


def test_grade_of_a_zip_without_notebooks_fails(toy_repo, tmp_path, capsys):
    import zipfile

    path = tmp_path / "lms.zip"
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("readme.txt", "x")
    assert cli.main(["--root", str(toy_repo), "grade", "toy", str(path)]) == 2
    assert "no notebooks found" in capsys.readouterr().err


def test_unknown_assignment_fails_at_once_listing_the_valid_names(toy_repo, tmp_path):
    """Checked before the slow start: nbgrader, the worker and the pool are never imported."""
    import subprocess
    import sys

    (tmp_path / "subs").mkdir()
    code = (
        "import sys\nfrom autograder.cli import commands as cli\n"
        f"rc = cli.main(['--root', {str(toy_repo)!r}, 'grade', 'nosuch', "
        f"{str(tmp_path / 'subs')!r}])\n"
        "heavy = [m for m in ('nbgrader', 'autograder.batch.executor', "
        "'autograder.grading.worker') if m in sys.modules]\nprint('heavy:', heavy)\nsys.exit(rc)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, timeout=120
    )
    assert out.returncode == 2, out.stderr
    assert "unknown assignment(s) nosuch; valid: toy" in out.stderr
    assert "heavy: []" in out.stdout
    assert cli.main(["--root", str(toy_repo), "qa", "toy", "nosuch"]) == 2


def test_grade_uses_the_built_release_and_refuses_a_stale_one(toy_repo, tmp_path, capsys):
    """``course-kit grade`` never builds: it checks the record of the last build instead."""
    from autograder.course import release

    nb_path = tmp_path / "alice.ipynb"
    nb_path.write_text("{}")
    assert cli.main(["--root", str(toy_repo), "grade", "toy", str(nb_path)]) == 1
    err = capsys.readouterr().err
    assert "toy: the release has not been built in this checkout" in err
    assert "run `course-kit build toy` first" in err
    assert not Layout(toy_repo).course_source("toy").exists()  # nothing was built
    # what a build leaves behind (without running nbgrader): the release and its record
    built = Layout(toy_repo).course_release("toy") / "toy.ipynb"
    built.parent.mkdir(parents=True)
    built.write_text("{}")
    release.record_build("toy", toy_repo)
    assert release.check_built("toy", toy_repo) == Layout(toy_repo).release("toy")
    master = Layout(toy_repo).master("toy")
    master.write_text(master.read_text() + "\n# %%\nx = 1\n")
    with pytest.raises(release.StaleRelease, match=r"solutions/toy/toy.py changed") as info:
        release.check_built("toy", toy_repo)
    assert "`course-kit build toy`" in str(info.value)
    assert cli.main(["--root", str(toy_repo), "grade", "toy", str(nb_path)]) == 1
    assert "the built release is stale: solutions/toy/toy.py changed" in capsys.readouterr().err
    (Layout(toy_repo).files("toy") / "numbers.txt").write_text("1 2 3\n")
    with pytest.raises(release.StaleRelease, match=r"toy.py, solutions/toy/files/ changed"):
        release.check_built("toy", toy_repo)


@pytest.mark.parametrize("command", [["grade", "toy", "subs"], ["qa"], ["main"]])
def test_workers_must_be_at_least_one(toy_repo, command, capsys):
    with pytest.raises(SystemExit) as info:
        cli.main(["--root", str(toy_repo), *command, "--workers", "0"])
    assert info.value.code == 2
    assert "--workers: must be at least 1, got 0" in capsys.readouterr().err


def test_course_kit_refuses_to_grade_another_checkout(tmp_path, monkeypatch, capsys):
    """Run from a second clone, this clone's course-kit must not write into its own build/."""
    import subprocess

    clone = tmp_path / "clone"
    shutil.copytree(FIXTURE, clone)
    shutil.copy(REPO_ROOT / "pyproject.toml", clone / "pyproject.toml")
    (clone / "autograder").mkdir()
    (clone / "subs").mkdir()
    nb_path = clone / "subs" / "alice.ipynb"
    nb_path.write_text("{}")
    monkeypatch.chdir(clone / "subs")
    build_before = (
        sorted(p.name for p in (REPO_ROOT / "build").glob("*"))
        if (REPO_ROOT / "build").exists()
        else []
    )
    assert cli.main(["grade", "toy", str(nb_path)]) == 2
    err = capsys.readouterr().err
    assert f"the current directory is in another checkout, {clone.resolve()}" in err
    assert f"--root {clone.resolve()}" in err
    after = (
        sorted(p.name for p in (REPO_ROOT / "build").glob("*"))
        if (REPO_ROOT / "build").exists()
        else []
    )
    assert after == build_before
    script = Path(sys.executable).with_name("course-kit")
    if script.is_file():  # the console script as users run it
        out = subprocess.run(
            [str(script), "grade", "toy", str(nb_path)],
            capture_output=True,
            text=True,
            cwd=clone,
            timeout=120,
        )
        assert out.returncode == 2 and "another checkout" in out.stderr
    assert cli.resolve_root(None, cwd=REPO_ROOT / "tests") == REPO_ROOT
    assert cli.resolve_root(None, cwd=tmp_path) == REPO_ROOT  # outside any checkout
    assert cli.resolve_root(clone) == clone.resolve()  # --root is always obeyed


# --------------------------------------------------------------------------- #
# QA: round planning (name channels) and round verdicts (no grading)
# --------------------------------------------------------------------------- #
def test_cell_names_sees_bindings_reads_and_top_level_effects():
    from autograder.qa import rounds as qa

    setup = qa.read_master("toy", FIXTURE).setup_bindings
    plain = qa.cell_names(
        "import math\nfrom pathlib import Path\nK = 3\n\n"
        "def f(x, k=K):\n    '''doc'''\n    return math.floor(x) + g(x)\n",
        setup,
    )
    assert set(plain.bound) == {"math", "K", "f"}  # `from pathlib import Path` is the setup's
    assert {"math", "g", "x", "K"} <= plain.loaded and not plain.effects
    assert qa.cell_names("print('hi')\ndef f():\n    pass\n").effects
    assert qa.cell_names("X = compute()\n").effects
    assert qa.cell_names("import numpy as np\nnp.seterr(all='ignore')\n").effects
    assert "*" in qa.cell_names("def f():\n    return globals()['g']()\n").loaded
    assert "*" in qa.cell_names("import sys\ndef f():\n    return sys.modules\n").loaded
    assert "*" not in qa.cell_names("import sys\ndef f():\n    print(1, file=sys.stderr)\n").loaded
    ref = qa.cell_names("def f(x):\n    return 2 * x\n")
    other = qa.cell_names("def f(x):\n    return x + x\n\ndef helper():\n    pass\n")
    assert qa.changed_names(other, ref) == {"f", "helper"}
    assert qa.changed_names(ref, ref) == frozenset()


def test_rounds_keep_entries_that_can_reach_each_other_apart():
    from autograder.qa import rounds as qa

    plus_two, counts_zero = load_catalogue("toy", FIXTURE)[0]
    calls_double = Mutant(
        "count_positive/variant_via_double",
        "count_positive__solution",
        "uses double",
        'def count_positive(xs):\n    """Number of entries of ``xs`` that are > 0."""\n'
        "    return sum(double(x) > 0 for x in xs)\n",
    )
    checks = [
        qa.Check("toy", "mutant", plus_two),
        qa.Check("toy", "mutant", counts_zero),
        qa.Check("toy", "variant", calls_double),
    ]
    rounds = qa.plan_rounds("toy", FIXTURE, entries=checks)
    # counts_zero shares the round of plus_two; the variant reads `double`, which plus_two
    # changes, so it waits for a round without a mutant of double
    assert [[c.entry.name for c in r.checks] for r in rounds] == [
        ["double/plus_two", "count_positive/counts_zero"],
        ["count_positive/variant_via_double"],
    ]
    master = qa.read_master("toy", FIXTURE)
    assert "double" in qa.reach(
        master, "count_positive", {calls_double.cell: qa.cell_names(calls_double.code)}
    )
    assert "double" not in qa.reach(master, "count_positive", {})


def test_substituted_names_cut_the_channel():
    import ast

    from autograder.qa import rounds as qa

    tree = ast.parse(
        "_stages = {'double': ref_double}\n"
        "report.call(count_positive, [1], substitute=_stages)\n"
        "report.call(count_positive, [2], substitute={'double': ref_double})\n"
    )
    assert qa.substituted([tree], {"report", "ref_double", "_stages"}) == {"double"}
    one_without = ast.parse(
        "report.call(count_positive, [1], substitute={'double': r})\n"
        "report.call(count_positive, [2])\n"
    )
    assert qa.substituted([one_without], {"report", "r"}) == frozenset()
    direct = ast.parse("report.call(f, substitute={'double': r})\ncount_positive([1])\n")
    assert qa.substituted([direct], {"report", "r", "f"}) == frozenset()


def _result(cells, notes=(), seconds=5.0, graded=True, messages=None):
    from types import SimpleNamespace

    return SimpleNamespace(
        graded=graded,
        cells=cells,
        notes=tuple(notes),
        seconds=seconds,
        reason="; ".join(notes),
        messages=messages or {},
    )


def test_round_verdicts_and_the_reasons_to_split():
    from autograder.qa import rounds as qa

    plus_two, counts_zero = load_catalogue("toy", FIXTURE)[0]
    rnd = qa.Round(
        "toy", 0, (qa.Check("toy", "mutant", plus_two), qa.Check("toy", "mutant", counts_zero))
    )
    full = {
        "double__visible": (2.0, 2.0),
        "double__hidden": (3.0, 3.0),
        "count_positive__visible": (2.0, 2.0),
        "count_positive__hidden": (3.0, 3.0),
        "explain__answer": (None, 2.0),
    }
    both_lose = full | {"double__hidden": (0.0, 3.0), "count_positive__hidden": (0.0, 3.0)}
    verdicts, why = qa.judge_round(rnd, _result(both_lose))
    assert why == "" and [v.ok for v in verdicts] == [True, True]
    assert verdicts[0].points == {"double": 2.0, "count_positive": 2.0}  # explain waits for a TA
    _, why = qa.judge_round(rnd, _result(full | {"double__hidden": (0.0, 3.0)}))
    assert why == "count_positive/counts_zero keeps full marks in 'count_positive'"
    _, why = qa.judge_round(rnd, _result(both_lose, notes=["double: the sandbox ended (x)"]))
    assert why.startswith("exercises shared a fate")
    _, why = qa.judge_round(rnd, _result(both_lose, seconds=10_000))
    assert "more than 0.6 of its 450 s limit" in why
    _, why = qa.judge_round(rnd, _result({}, graded=False, notes=["boom"]))
    assert why == "the round failed to grade (boom)"
    lone = qa.Round("toy", 1, (qa.Check("toy", "mutant", plus_two),))
    (verdict,), _ = qa.judge_round(
        lone,
        _result(
            full | {"count_positive__visible": (0.0, 2.0), "double__hidden": (0.0, 3.0)},
            messages={"count_positive__visible": ["FAILED count_positive([]) raised"]},
        ),
    )
    assert verdict.decided_by == "alone" and not verdict.ok
    assert (
        "loses points in 'count_positive' (3/5): exercises should be isolated"
        in verdict.problems[0]
    )
    assert "[count_positive__visible: FAILED count_positive([]) raised]" in verdict.problems[0]
    untargeted = qa.Round("toy", 2, (qa.Check("toy", "mutant", plus_two),))
    assert qa.judge_round(untargeted, _result(full))[0][0].problems == (
        "double/plus_two (adds 2 instead of multiplying by 2 (passes the visible test "
        "double(2) == 4)) keeps full marks in 'double'",
    )


# --------------------------------------------------------------------------- #
# operator mutants (no grading)
# --------------------------------------------------------------------------- #
def test_operator_mutants_change_one_operator_inside_the_solution_region():
    import ast

    from autograder.qa import opmutate

    found = opmutate.sites("toy", FIXTURE)
    names = [s.name for s, _ in found]
    assert len(set(names)) == len(names)
    by_name = dict((s.name, code) for s, code in found)
    # double: `return 2 * x` -> the constant 2 becomes 0 or 1, `*` becomes `/`
    assert ast.unparse(ast.parse(by_name["double/op_arith_L3C11"])).endswith("return 2 / x")
    assert "return 0 * x" in by_name["double/op_constant_L3C11_to0"]
    # count_positive: `x > 0` -> `x >= 0` (the docstring's "> 0" is outside the region)
    assert "x >= 0" in by_name["count_positive/op_compare_L3C32"]
    for site, code in found:
        assert site.operator in opmutate.OPERATORS
        assert '"""Return 2 * x."""' in code or "Number of entries" in code  # docstring kept
    again = opmutate.operator_mutants("toy", FIXTURE, n=2, seed=3)
    assert [m.name for m in again] == [
        m.name for m in opmutate.operator_mutants("toy", FIXTURE, n=2, seed=3)
    ]
    assert all(m.loses == (m.name.split("/")[0],) for m in again)
    # a draw of two is spread over the two answer cells (one QA round), whatever the seed
    for seed in range(8):
        drawn = opmutate.operator_mutants("toy", FIXTURE, n=2, seed=seed)
        assert sorted(m.cell for m in drawn) == ["count_positive__solution", "double__solution"]


def test_untriaged_only_leaves_out_the_mutants_listed_as_equivalent(tmp_path):
    import json

    from autograder.qa import opmutate

    repo = tmp_path / "repo"
    shutil.copytree(FIXTURE, repo)
    every = [m.name for m in opmutate.operator_mutants("toy", repo)]
    listed = every[:2]
    path = repo / "solutions" / "toy" / "equivalent_mutants.json"
    path.write_text(json.dumps({name: "kept full marks; the same function" for name in listed}))
    rest = [m.name for m in opmutate.operator_mutants("toy", repo, untriaged_only=True)]
    assert rest == every[2:]
    drawn = opmutate.operator_mutants("toy", repo, n=2, seed=0, untriaged_only=True)
    assert len(drawn) == 2 and not {m.name for m in drawn} & set(listed)


def test_equivalent_mutants_need_a_reason(tmp_path):
    import json

    from autograder.qa import opmutate

    repo = tmp_path / "repo"
    shutil.copytree(FIXTURE, repo)
    path = repo / "solutions" / "toy" / "equivalent_mutants.json"
    path.write_text(json.dumps({"double/op_arith_L3C11": ""}))
    with pytest.raises(ValueError, match="give a reason"):
        opmutate.equivalent("toy", repo)
    path.write_text(json.dumps({"double/op_arith_L3C11": "x / 2 ... no, never"}))
    assert opmutate.equivalent("toy", repo) == {"double/op_arith_L3C11": "x / 2 ... no, never"}
