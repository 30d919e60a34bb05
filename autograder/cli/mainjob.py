"""``course-kit main``: the kit end to end, lean (the README's first command).

What a user who runs it wants to see: the kit work. It

1. checks the environment against ``pyproject.toml``;
2. checks that every committed release (``assignments/``) and lecture
   notebook is in sync with its source;
3. executes every lecture and every solved assignment (the master copy, hidden
   tests included) in a fresh kernel; budgets are **CPU** seconds of the
   kernel (:data:`LECTURE_BUDGET`, :data:`SOLVED_BUDGET`; wall seconds are
   reported next to them), so a loaded machine does not fail the job; the
   executed lectures become the static site ``build/site/``;
4. grades a small **sample class** per assignment (:func:`autograder.qa.mutants.write_samples`
   with ``lean=True``: the reference, the blank release, two students with
   mistakes and the malformed submissions; the first assignment also gets the
   two repairable samples and an LMS zip) on the sandboxed path,
   all assignments on one worker pool; prints each grade table, writes the
   CSV, the cohort report and the feedback, and compares every row with what
   it should be;
5. writes ``build/reports/timings.{json,md}``.

The catalogue QA (every mutant and variant) is not part of it: that is
``course-kit qa`` (:mod:`autograder.qa.rounds`), which the test suite runs.

It returns a non-zero exit code if anything essential failed: an out-of-sync
or unbuildable release, a notebook that raises or exceeds its CPU budget, a
reference that does not get full marks, a blank release that gets points, a
sample graded the wrong way.
"""

from __future__ import annotations

import shutil
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path

import nbformat

from autograder.cli.env import check_environment, environment_ok, format_checks
from autograder.course.release import ReleaseError, SyncError, build_lectures, build_release
from autograder.notebook import notebooks as nbs
from autograder.notebook.execution import NotebookExecutionError, RunTime, run_notebook
from autograder.paths import REPO_ROOT, Layout, discover_assignments, discover_lectures
from autograder.qa import mutants as mut
from autograder.reporting.report import Timing, export_csv, format_table, write_timing_report

#: CPU seconds of the kernel per lecture (SYLLABUS.md: at most 60 s; the timing report
#: marks lectures over the 30 s goal of an idle machine, see LECTURE_GOAL).
LECTURE_BUDGET = 60.0
#: The per-lecture goal on an idle 2-core machine (reported, not enforced: CPU time of a
#: kernel grows with the load on shared VMs).
LECTURE_GOAL = 30.0
#: CPU seconds of the kernel per solved assignment (SYLLABUS.md: at most 60 s).
SOLVED_BUDGET = 60.0
#: Wall-clock seconds a cell may run before the job calls it hung.
CELL_TIMEOUT = 300.0
#: A submission's wall-clock limit (reported next to each sample's grading time).
GRADING_WALL = 150.0
COURSE_TITLE = "Reward and Constraint Learning: Foundations for Human-AI Alignment"


def check_sample(row, sample: mut.Sample) -> str | None:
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


def forget_students(assignment: str, students: list[str], root: str | Path = REPO_ROOT) -> None:
    """Remove the given students' grading of ``assignment`` (folders and gradebook rows).

    The sample students are graded again by every run; dropping them before
    the release is rebuilt lets nbgrader regenerate it even when the master
    copy's cells changed.
    """
    from autograder.course import gradebook

    layout = Layout(root)
    if not (layout.course / "gradebook.db").is_file():
        return
    with gradebook.open_gradebook(layout.gradebook_url) as gb:
        for student in students:
            gradebook.clear_student(gb, layout, assignment, student)


def run(
    root: str | Path = REPO_ROOT,
    say: Callable[[str], None] = print,
    workers: int | None = None,
) -> int:
    """Run the main job (see the module docstring); return the exit code."""
    from autograder.batch.executor import start_pool

    layout = Layout(root)
    failures: list[str] = []
    timings: list[Timing] = []
    t_start = time.perf_counter()
    stages: dict[str, float] = {}

    say("== environment")
    checks = check_environment()  # the environment of this code (its pyproject.toml)
    for c in checks:
        if not c.ok:
            say(f"  {c.name}: wanted {c.wanted}, found {c.found} ({c.status})")
    if not environment_ok(checks):
        say(format_checks(checks))
        say("FAILED: the environment does not match pyproject.toml")
        return 1
    say(f"  {len(checks)} checks ok")

    import os

    workers = max(1, workers or os.cpu_count() or 1)
    pool = start_pool(workers, root=layout.root) if workers > 1 else None  # warms up meanwhile
    try:
        t0 = time.perf_counter()
        built = _build(layout, failures, say)
        stages["build"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        say(
            f"== execute (fresh kernels, {workers} at a time; budgets in CPU s: lectures "
            f"{LECTURE_BUDGET:g}, solved assignments {SOLVED_BUDGET:g})"
        )
        jobs = [("lecture", src.stem, str(src)) for src in discover_lectures(layout.root)]
        jobs += [("solution", a, str(layout.course_source(a) / f"{a}.ipynb")) for a in built]
        executed = {}
        for (kind, name, _), (took, text, error) in zip(
            jobs, _execute_all(jobs, pool), strict=True
        ):
            timing = _timing(name, kind, took, error, say)
            timings.append(timing)
            if kind == "lecture" and text:
                executed[name] = nbformat.reads(text, as_version=4)
        failures += [
            f"{t.kind} {t.name}: {t.error or f'{t.seconds:.1f} CPU s > {t.budget:g} s'}"
            for t in timings
            if not t.ok
        ]
        stages["execute"] = time.perf_counter() - t0

        # the site is the coordinator's work and the grading the pool's: build it meanwhile
        # (its lines are printed after the grade tables)
        site_lines: list[str] = []
        site_failures: list[str] = []

        def build_site() -> None:
            t = time.perf_counter()
            _site(layout, executed, site_failures, site_lines.append)
            stages["site (during grading)"] = time.perf_counter() - t

        site_thread = threading.Thread(target=build_site, name="course-kit-site", daemon=True)
        site_thread.start()
        t0 = time.perf_counter()
        for n, a in enumerate(built):  # the repairs and the LMS zip: first assignment only
            timings += _grade_samples(a, layout, pool, workers, failures, say, tour=n == 0)
        stages["grade"] = time.perf_counter() - t0
        site_thread.join()
        say("== static site (built while the samples were graded)")
        for line in site_lines:
            say(line)
        failures += site_failures
    finally:
        if pool is not None:
            pool.shutdown(wait=False, cancel_futures=True)

    json_path, md_path = write_timing_report(timings, layout.reports)
    say(f"== wrote {json_path.relative_to(layout.root)}, {md_path.relative_to(layout.root)}")
    split = ", ".join(f"{k} {v:.0f} s" for k, v in stages.items())
    say(f"== done in {time.perf_counter() - t_start:.0f} s ({split})")
    if failures:
        say(f"FAILED ({len(failures)}):")
        for f in failures:
            say(f"  - {f}")
        return 1
    say("OK")
    return 0


def _build(layout: Layout, failures: list[str], say) -> list[str]:
    """Check every release and the lectures; returns the assignments that can be graded."""
    assignments = discover_assignments(layout.root)
    say(f"== build ({len(assignments)} assignment(s): {', '.join(assignments) or 'none'})")
    built = []
    for a in assignments:
        forget_students(a, mut.sample_student_ids(a, layout.root), layout.root)
        try:
            build_release(a, check=True, root=layout.root)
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
        lectures = build_lectures(check=True, root=layout.root)
        say(f"  {len(lectures)} lecture notebook(s) in sync")
    except SyncError as exc:
        failures.append(str(exc))
        say(f"  lectures OUT OF SYNC: {exc}")
    return built


def _site(layout: Layout, executed: dict, failures: list[str], say) -> None:
    """The static site from the executed lectures (:func:`autograder.services.site.build_site`)."""
    from autograder.services import site

    if not executed:
        return
    try:
        report = site.build_site(layout.root, layout.build / "site", executed, title=COURSE_TITLE)
    except Exception as exc:  # noqa: BLE001  (the job goes on; the failure is reported)
        failures.append(f"static site: {type(exc).__name__}: {exc}")
        say(f"  static site FAILED: {exc}")
        return
    for note in getattr(report, "notes", ()):
        say(f"  site note: {note}")
    say(f"  static site: {report.index.relative_to(layout.root)}")


def _grade_samples(
    a: str, layout: Layout, pool, workers: int, failures: list[str], say, *, tour: bool = True
) -> list[Timing]:
    from autograder.batch.executor import grade_batch
    from autograder.reporting.cohort import test_cell_ids, write_cohort_report

    say(
        f"== grade the sample class of {a} (sandboxed, {workers} worker(s); "
        "gradebook, cohort report, feedback)"
    )
    out = layout.build / "samples" / a
    if out.exists():
        shutil.rmtree(out)  # no stale samples from an earlier catalogue
    samples = mut.write_samples(a, out, layout.root, lean=True, tour=tour)
    inputs = [out / "folder"] + ([out / "lms.zip"] if tour else [])  # one batch
    rows = grade_batch(
        a, inputs, root=layout.root, workers=workers, say=say, pool=pool, rebuild=False
    )
    say(format_table(rows))
    csv_path = export_csv(rows, layout.reports / f"grades_{a}.csv")
    release_nb = nbs.read_notebook(layout.course_release(a) / f"{a}.ipynb")
    md_path, _ = write_cohort_report(a, rows, layout.reports, test_ids=test_cell_ids(release_nb))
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
    return [Timing(f"{a}/{r.student_id}", "grading", r.seconds, GRADING_WALL) for r in rows]


def execute_job(kind: str, path: str) -> tuple[RunTime | None, str, str]:
    """Execute a lecture source or a solved assignment; ``(time, executed JSON, error)``.

    Module level, so that the main job's worker pool can run it: the
    notebooks run two (or ``workers``) at a time, each in its own kernel,
    whose CPU time is what the budgets check.
    """
    try:
        if kind == "lecture":
            source = Path(path)
            executed, took = run_notebook(
                nbs.read_source(source), timeout=CELL_TIMEOUT, cwd=source.parent
            )
            return took, nbformat.writes(executed), ""
        master = Path(path)
        with tempfile.TemporaryDirectory(prefix="course-kit-solved-") as tmp:
            shutil.copytree(master.parent, tmp, dirs_exist_ok=True)
            _, took = run_notebook(nbs.read_notebook(master), timeout=CELL_TIMEOUT, cwd=tmp)
        return took, "", ""
    except NotebookExecutionError as exc:
        return None, "", str(exc)


def _execute_all(jobs: list[tuple[str, str, str]], pool) -> list:
    if pool is None:
        return [execute_job(kind, path) for kind, _, path in jobs]
    futures = [pool.submit(execute_job, kind, path) for kind, _, path in jobs]
    return [f.result() for f in futures]


def _timing(name: str, kind: str, took: RunTime | None, error: str, say) -> Timing:
    budget = LECTURE_BUDGET if kind == "lecture" else SOLVED_BUDGET
    if took is None:
        say(f"  {kind:<8} {name:<32} ERROR {error}")
        return Timing(name, kind, None, budget, error=error)
    flag = "ok" if took.cpu_seconds <= budget else "OVER BUDGET"
    if flag == "ok" and kind == "lecture" and took.cpu_seconds > LECTURE_GOAL:
        flag = f"ok (over the {LECTURE_GOAL:g} s goal of an idle machine)"
    waited = took.wall_seconds - took.cpu_seconds
    if waited > 10 and waited > took.cpu_seconds:  # the kernel mostly waited: say where
        flag += f"; cell {took.slowest_cell} took {took.slowest_seconds:.1f} s wall"
    say(
        f"  {kind:<8} {name:<32} {took.cpu_seconds:6.1f} CPU s ({took.wall_seconds:5.1f} s wall)"
        f"  {flag}"
    )
    return Timing(name, kind, took.cpu_seconds, budget)
