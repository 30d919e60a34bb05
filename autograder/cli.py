"""``course-kit`` (also ``python -m autograder``): the command line of the kit.

Usage::

    course-kit check-env                 # versions vs pyproject.toml; exit 1 if missing
    course-kit build [--check]           # releases + lecture notebooks (write, or check sync)
    course-kit grade ASSIGNMENT SUBMISSIONS [--workers N] [--scheduler ADDR] [--db-url URL]
                     [--no-progress] [--csv PATH] [--cohort PATH] [--no-feedback]
    course-kit samples ASSIGNMENT OUT    # sample + malformed submissions, LMS zip
    course-kit mutants ASSIGNMENT [--workers N]  # every mutant must lose points (fast path)
    course-kit main                      # everything, end to end (see autograder.mainjob)

Every command takes ``--root`` (default: this checkout).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from autograder.paths import REPO_ROOT, discover_assignments


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="course-kit", description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--root", type=Path, default=REPO_ROOT, help="repository root (default: %(default)s)"
    )
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser(
        "check-env", help="report Python and dependency versions; exit 1 if something is missing"
    )
    b = sub.add_parser("build", help="generate releases and lecture notebooks")
    b.add_argument(
        "--check", action="store_true", help="only check that the committed files are in sync"
    )
    b.add_argument("assignments", nargs="*", help="assignments to build (default: all)")
    g = sub.add_parser("grade", help="autograde submissions (in parallel) into the gradebook")
    g.add_argument("assignment")
    g.add_argument("submissions", type=Path, help="folder, LMS zip or single notebook")
    g.add_argument(
        "--workers", type=int, default=None,
        help="submissions graded at once (default: the number of cores; 1 = in this process)",
    )
    g.add_argument(
        "--scheduler", metavar="ADDR",
        help="grade on a Dask cluster: scheduler address tcp://host:8786, or 'local'",
    )
    g.add_argument(
        "--db-url", metavar="URL",
        help="nbgrader database URL (default: sqlite:///build/course/gradebook.db; "
        "postgresql://user@host:port/db for several graders)",
    )
    g.add_argument("--no-progress", action="store_true", help="no progress bar")
    g.add_argument("--csv", type=Path, help="write the grades to this CSV file")
    g.add_argument(
        "--cohort", type=Path, metavar="PATH",
        help="cohort report (Markdown; CSV next to it) instead of build/reports/cohort_<a>.md",
    )
    g.add_argument("--no-feedback", action="store_true", help="skip the feedback HTML")
    s = sub.add_parser("samples", help="write sample submissions (incl. malformed ones and a zip)")
    s.add_argument("assignment")
    s.add_argument("out", type=Path)
    m = sub.add_parser("mutants", help="check that every mutant loses points (fast path)")
    m.add_argument("assignment")
    m.add_argument("--workers", type=int, default=2, help="kernels at a time (default: 2)")
    mj = sub.add_parser("main", help="the whole pipeline end to end")
    mj.add_argument("--no-mutants", action="store_true", help="skip the fast-path mutant checks")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``course-kit``; returns the exit code."""
    args = _parser().parse_args(argv)
    root = args.root.resolve()
    try:
        return _COMMANDS[args.command](args, root)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001  (one clear line, not a traceback)
        from autograder.release import ReleaseError, SyncError

        if isinstance(exc, (ReleaseError, SyncError, FileNotFoundError, KeyError, ValueError)):
            print(f"error: {exc}", file=sys.stderr)
            return 1
        raise


def _check_env(args, root: Path) -> int:
    from autograder.env import check_environment, environment_ok, format_checks

    checks = check_environment()
    print(format_checks(checks))
    ok = environment_ok(checks)
    bad = [c for c in checks if c.required and not c.ok]
    print(
        "environment ok"
        if ok
        else "missing or incompatible: " + ", ".join(f"{c.name} {c.wanted}" for c in bad)
    )
    return 0 if ok else 1


def _build(args, root: Path) -> int:
    from autograder.release import SyncError, build_lectures, build_release

    failed = 0
    for a in args.assignments or discover_assignments(root):
        try:
            path = build_release(a, check=args.check, root=root)
            print(f"{a}: {'in sync' if args.check else 'wrote'} {path.relative_to(root)}")
        except SyncError as exc:
            print(f"{a}: {exc}", file=sys.stderr)
            failed += 1
    if not args.assignments:
        try:
            lectures = build_lectures(check=args.check, root=root)
            print(f"lectures: {len(lectures)} {'in sync' if args.check else 'written'}")
        except SyncError as exc:
            print(f"lectures: {exc}", file=sys.stderr)
            failed += 1
    return 1 if failed else 0


def _grade(args, root: Path) -> int:
    from autograder.batch import grade_batch
    from autograder.cohort import write_cohort_report
    from autograder.paths import Layout
    from autograder.report import export_csv, format_table

    bar = not args.no_progress and sys.stderr.isatty()
    rows = grade_batch(
        args.assignment,
        args.submissions,
        root=root,
        workers=args.workers,
        scheduler=args.scheduler,
        db_url=args.db_url,
        progress=bar,
        feedback=not args.no_feedback,
        say=None if bar else print,
    )
    print(format_table(rows))
    if args.csv:
        print(f"wrote {export_csv(rows, args.csv)}")
    md, csv_path = write_cohort_report(
        args.assignment, rows, Layout(root).reports, markdown=args.cohort,
        test_ids=_test_ids(args.assignment, root),
    )
    print(f"wrote {md} and {csv_path}")
    failed = sum(not r.graded for r in rows)
    flagged = sum(bool(r.flags) for r in rows)
    print(
        f"{len(rows)} submission(s): {len(rows) - failed} graded, {failed} failed to grade"
        + (f", {flagged} flagged" if flagged else "")
    )
    return 0


def _test_ids(assignment: str, root: Path) -> list[str] | None:
    from autograder import notebooks as nbs
    from autograder.cohort import test_cell_ids
    from autograder.paths import Layout

    release = Layout(root).course_release(assignment) / f"{assignment}.ipynb"
    return test_cell_ids(nbs.read_notebook(release)) if release.is_file() else None


def _samples(args, root: Path) -> int:
    from autograder.mutants import write_samples

    for s in write_samples(args.assignment, args.out, root):
        print(f"{s.student_id:<24} {s.expect:<7} {s.path}")
    return 0


def _mutants(args, root: Path) -> int:
    from autograder.mutants import check_mutants
    from autograder.release import build_source, generate_release

    build_source(args.assignment, root)
    generate_release(args.assignment, root)
    bad = 0
    for result in check_mutants(args.assignment, root, workers=args.workers):
        print(f"{result.mutant.name:<44} {'caught' if result.ok else 'NOT OK'}  {result.exercises}")
        for p in result.problems:
            print(f"    {p}")
        bad += not result.ok
    return 1 if bad else 0


def _main_job(args, root: Path) -> int:
    from autograder.mainjob import run

    return run(root, run_mutants=not args.no_mutants)


_COMMANDS = {
    "check-env": _check_env,
    "build": _build,
    "grade": _grade,
    "samples": _samples,
    "mutants": _mutants,
    "main": _main_job,
}
