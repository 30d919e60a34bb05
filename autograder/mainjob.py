"""``course-kit main``: the whole kit end to end (the README's first command).

1. check the environment against ``pyproject.toml``;
2. build every assignment's release and every lecture, checking that the
   committed ``assignments/`` and ``lectures/*.ipynb`` are in sync;
3. execute every lecture and every solved assignment (the master copy, hidden
   tests included) in a fresh kernel, timed against the 60 s budget; the
   executed lectures become the static site ``build/site/`` (HTML + index);
4. write sample submissions (reference, blank, mutants, malformed ones, an LMS
   zip), autograde them with nbgrader, print the grade table, write the CSV
   and feedback HTML, and compare each outcome with what it should be;
5. check every mutant of the catalogue with the fast path;
6. write ``build/reports/timings.{json,md}``.

It returns a non-zero exit code if anything essential failed: an out-of-sync
or unbuildable release, a notebook that raises or exceeds its budget, a
reference that does not get full marks, a blank release that gets points,
a malformed submission graded the wrong way, a mutant that is not caught.
"""

from __future__ import annotations

import json
import shutil
import statistics
import time
from collections.abc import Callable
from pathlib import Path

from autograder import mutants as mut
from autograder import notebooks as nbs
from autograder import site
from autograder.batch import grade_batch
from autograder.cohort import test_cell_ids, write_cohort_report
from autograder.env import check_environment, environment_ok, format_checks
from autograder.execution import NotebookExecutionError, run_notebook
from autograder.grading import forget_students
from autograder.paths import REPO_ROOT, Layout, discover_assignments, discover_lectures
from autograder.release import ReleaseError, SyncError, build_lectures, build_release
from autograder.report import GradeRow, Timing, export_csv, format_table, write_timing_report

NOTEBOOK_BUDGET = 60.0
COURSE_TITLE = "Reward and Constraint Learning: Foundations for Human-AI Alignment"
GRADING_BUDGET = 90.0


def check_sample(row: GradeRow, sample: mut.Sample) -> str | None:
    """What is wrong with a sample's grade row, or ``None`` if it is as expected."""
    who = f"sample '{sample.student_id}'"
    if sample.expect == "failed":
        if row.graded:
            return f"{who} should fail to grade ({sample.reason}) but got {row.score:g}"
        if sample.reason and sample.reason not in row.reason:
            return f"{who} failed with '{row.reason}', expected a reason with '{sample.reason}'"
        return None
    if not row.graded:
        return f"{who} should be graded but failed: {row.reason}"
    if sample.reason and sample.reason not in row.reason:
        return f"{who}: expected a note mentioning '{sample.reason}', got '{row.reason}'"
    if sample.expect == "full" and row.score + row.pending_manual < row.max_score:
        got = f"{row.score:g}/{row.max_score:g}"
        return f"{who} (reference solution) got {got}, not full marks: {row.cells}"
    if sample.expect == "zero" and row.score != 0:
        return f"{who} (blank release) got {row.score:g} points instead of 0: {row.cells}"
    if sample.expect == "mutant":
        for ex, top in row.max_exercises.items():
            got = row.exercises.get(ex)
            if got is None:  # awaits manual grading
                continue
            if ex in sample.loses and got >= top:
                return (
                    f"{who} keeps full marks in '{ex}' although its mutant should lose points there"
                )
            if ex not in sample.loses and got < top:
                return (
                    f"{who} loses points in '{ex}' ({got:g}/{top:g}) outside its mutants' exercises"
                )
    return None


def run(
    root: str | Path = REPO_ROOT,
    say: Callable[[str], None] = print,
    run_mutants: bool = True,
    workers: int | None = None,
) -> int:
    """Run the main job (see the module docstring); return the exit code."""
    layout = Layout(root)
    failures: list[str] = []
    timings: list[Timing] = []
    speed: dict[str, dict[str, float]] = {}
    t_start = time.perf_counter()

    say("== environment")
    checks = check_environment()
    for c in checks:
        if not c.ok:
            say(f"  {c.name}: wanted {c.wanted}, found {c.found} ({c.status})")
    if not environment_ok(checks):
        say(format_checks(checks))
        say("FAILED: the environment does not match pyproject.toml")
        return 1
    say(f"  {len(checks)} checks ok")

    assignments = discover_assignments(root)
    say(f"== build ({len(assignments)} assignment(s): {', '.join(assignments) or 'none'})")
    built = []
    for a in assignments:
        # sample students are regraded below; dropping them first lets nbgrader
        # regenerate the release even if the master copy's cells changed
        forget_students(a, mut.sample_student_ids(a, root), root)
        try:
            build_release(a, check=True, root=root)
            say(f"  {a}: release in sync")
            built.append(a)
        except SyncError as exc:
            failures.append(str(exc))
            say(f"  {a}: OUT OF SYNC: {exc}")
            if layout.release(a).is_file():
                built.append(a)  # still grade samples from the committed release
        except ReleaseError as exc:
            failures.append(str(exc))
            say(f"  {a}: RELEASE FAILED: {exc}")
    try:
        lectures = build_lectures(check=True, root=root)
        say(f"  {len(lectures)} lecture notebook(s) in sync")
    except SyncError as exc:
        failures.append(str(exc))
        say(f"  lectures OUT OF SYNC: {exc}")

    say(f"== execute (budget {NOTEBOOK_BUDGET:g} s each, fresh kernel)")
    site_dir = layout.build / "site"
    for src in discover_lectures(root):
        timings.append(
            _timed(src.stem, "lecture", lambda s=src: _run_lecture(s, site_dir), say)
        )
    if any(site_dir.glob("*.html")):
        index = site.write_index(site_dir, COURSE_TITLE)
        say(f"  static site: {index.relative_to(layout.root)}")
    for a in built:
        master = layout.course_source(a) / f"{a}.ipynb"
        timings.append(_timed(a, "solution", lambda m=master: _run_solved(m), say))
    failures += [
        f"{t.kind} {t.name}: {t.error or f'{t.seconds:.1f} s > {t.budget:g} s'}"
        for t in timings
        if not t.ok
    ]

    for a in built:
        pool = f"{workers} worker(s)" if workers else "one worker per core"
        say(f"== grade {a} (batch grading, {pool}; gradebook + feedback)")
        out = layout.build / "samples" / a
        if out.exists():
            shutil.rmtree(out)  # no stale samples from an earlier catalogue
        samples = mut.write_samples(a, out, root)
        inputs = [out / "folder", out / "lms.zip"]  # one batch: one worker pool
        rows = grade_batch(a, inputs, root=root, workers=workers, say=say)
        say(format_table(rows))
        csv_path = export_csv(rows, layout.reports / f"grades_{a}.csv")
        release_nb = nbs.read_notebook(layout.course_release(a) / f"{a}.ipynb")
        md_path, _ = write_cohort_report(
            a, rows, layout.reports, test_ids=test_cell_ids(release_nb)
        )
        say(
            f"  wrote {csv_path.relative_to(layout.root)}, {md_path.relative_to(layout.root)} "
            f"(+ .csv) and feedback under {(layout.course / 'feedback').relative_to(layout.root)}/"
        )
        by_id = {r.student_id: r for r in rows}
        for sample in samples:
            row = by_id.get(sample.student_id)
            problem = (
                f"sample '{sample.student_id}' has no grade row"
                if row is None
                else check_sample(row, sample)
            )
            if problem:
                failures.append(problem)
                say(f"  UNEXPECTED: {problem}")
        for r in rows:
            timings.append(Timing(f"{a}/{r.student_id}", "grading", r.seconds, GRADING_BUDGET))
            if r.seconds > GRADING_BUDGET:
                failures.append(
                    f"grading {a}/{r.student_id} took {r.seconds:.0f} s > {GRADING_BUDGET:g} s"
                )

        if run_mutants:
            n = len(mut.load_catalogue(a, root)[0])
            say(f"== mutants of {a} ({n}, fast path, 2 kernels at a time)")
            t0 = time.perf_counter()
            results = mut.check_mutants(a, root, workers=2)
            for result in results:
                flag = "caught" if result.ok else "NOT OK"
                say(f"  {result.mutant.name:<44} {flag} ({result.seconds:.1f} s)")
                failures += list(result.problems)
            wall = time.perf_counter() - t0
            say(f"  {n} mutants in {wall:.0f} s")
            speed[a] = _speed(rows, results) | {"mutants_wall_s": wall}

    if speed:
        (layout.reports / "grading_speed.json").write_text(json.dumps(speed, indent=2) + "\n")
        for a, numbers in speed.items():
            slow, fast = numbers["nbgrader_per_submission_s"], numbers["fast_path_per_mutant_s"]
            say(f"== {a}: median {slow:.2f} s per submission (nbgrader), {fast:.2f} s per mutant")
    json_path, md_path = write_timing_report(timings, layout.reports)
    say(f"== wrote {json_path.relative_to(layout.root)}, {md_path.relative_to(layout.root)}")
    say(f"== done in {time.perf_counter() - t_start:.0f} s")
    if failures:
        say(f"FAILED ({len(failures)}):")
        for f in failures:
            say(f"  - {f}")
        return 1
    say("OK")
    return 0


def _speed(rows: list[GradeRow], results: list[mut.MutantResult]) -> dict[str, float]:
    """Median seconds per graded submission (nbgrader, one at a time) and per mutant
    (fast path, two kernels at a time, so each takes longer than alone)."""
    graded = [r.seconds for r in rows if r.graded]
    fast = [r.seconds for r in results]
    return {
        "nbgrader_per_submission_s": statistics.median(graded) if graded else 0.0,
        "fast_path_per_mutant_s": statistics.median(fast) if fast else 0.0,
        "submissions": len(graded),
        "mutants": len(fast),
    }


def _run_lecture(source: Path, site_dir: Path) -> float:
    """Execute a lecture in a fresh kernel (in its folder) and keep it as a site page."""
    executed, seconds = run_notebook(nbs.read_source(source), timeout=NOTEBOOK_BUDGET,
                                     cwd=source.parent)
    site.write_page(executed, source.stem, site_dir)
    return seconds


def _run_solved(master_notebook: Path) -> float:
    """Execute the solved assignment (master with hidden tests) next to its files."""
    import tempfile

    with tempfile.TemporaryDirectory(prefix="course-kit-solved-") as tmp:
        shutil.copytree(master_notebook.parent, tmp, dirs_exist_ok=True)
        _, seconds = run_notebook(
            nbs.read_notebook(master_notebook), timeout=NOTEBOOK_BUDGET, cwd=tmp
        )
    return seconds


def _timed(name: str, kind: str, fn: Callable[[], float], say: Callable[[str], None]) -> Timing:
    try:
        seconds = fn()
    except NotebookExecutionError as exc:
        say(f"  {kind:<8} {name:<32} ERROR {exc}")
        return Timing(name, kind, None, NOTEBOOK_BUDGET, error=str(exc))
    flag = "ok" if seconds <= NOTEBOOK_BUDGET else "OVER BUDGET"
    say(f"  {kind:<8} {name:<32} {seconds:6.1f} s  {flag}")
    return Timing(name, kind, seconds, NOTEBOOK_BUDGET)
