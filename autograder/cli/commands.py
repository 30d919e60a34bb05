"""``course-kit`` (also ``python -m autograder``): the command line of the kit.

Usage::

    course-kit check-env                 # versions vs pyproject.toml; exit 1 if missing
    course-kit build [--check]           # releases + lecture notebooks (write, or check sync)
    course-kit grade ASSIGNMENT SUBMISSIONS [--workers N] [--scheduler ADDR] [--db-url URL]
                     [--no-progress] [--csv PATH] [--cohort PATH] [--no-feedback]
                                         # on the built release: `build` it first
    course-kit samples ASSIGNMENT OUT    # sample + malformed submissions, LMS zip
    course-kit qa [ASSIGNMENT ...] [--workers N] [--mutate N [--seed S] [--no-catalogue]]
                                         # catalogue QA on the grading path (rounds)
    course-kit main [--workers N]        # build, lectures, sample classes, site (mainjob)

Every command takes ``--root`` (default: the checkout this ``course-kit`` belongs
to). Run from inside *another* checkout of the kit, it refuses: it would grade
that checkout with this one's code and write into this one's ``build/``.
Arguments are checked before anything slow starts: an unknown assignment
lists the valid names, ``--workers`` must be at least 1, and a submissions
folder or zip without notebooks is an error that leaves earlier reports alone.
"""

from __future__ import annotations

import argparse
import sys
import zipfile
from pathlib import Path

from autograder.paths import REPO_ROOT, discover_assignments
from autograder.services import kit_commands


class UsageError(Exception):
    """Bad arguments, found before any work starts (exit code 2)."""


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="course-kit", description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--root",
        type=Path,
        default=None,
        help=f"repository root (default: this kit's checkout, {REPO_ROOT})",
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
    b.add_argument(
        "--solutions",
        action="store_true",
        help="also write build/solutions/<a>/<a>.ipynb (readable, no hidden tests)",
    )
    g = sub.add_parser("grade", help="autograde submissions (in parallel) into the gradebook")
    g.add_argument("assignment")
    g.add_argument("submissions", type=Path, help="folder, LMS zip or single notebook")
    g.add_argument(
        "--workers",
        type=_positive_int,
        default=None,
        help="submissions graded at once (default: the number of cores; 1 = in this process)",
    )
    g.add_argument(
        "--scheduler",
        metavar="ADDR",
        help="grade on a Dask cluster: scheduler address tcp://host:8786, or 'local'",
    )
    g.add_argument(
        "--db-url",
        metavar="URL",
        help="nbgrader database URL (default: sqlite:///build/course/gradebook.db; "
        "postgresql://user@host:port/db for several graders)",
    )
    g.add_argument("--no-progress", action="store_true", help="no progress bar")
    g.add_argument("--csv", type=Path, help="write the grades to this CSV file")
    g.add_argument(
        "--cohort",
        type=Path,
        metavar="PATH",
        help="cohort report (Markdown; CSV next to it) instead of build/reports/cohort_<a>.md",
    )
    g.add_argument("--no-feedback", action="store_true", help="skip the feedback HTML")
    s = sub.add_parser("samples", help="write sample submissions (incl. malformed ones and a zip)")
    s.add_argument("assignment")
    s.add_argument("out", type=Path)
    q = sub.add_parser(
        "qa", help="grade the mutant and variant catalogues in rounds on the grading path"
    )
    q.add_argument("assignments", nargs="*", help="assignments to check (default: all)")
    q.add_argument(
        "--workers",
        type=_positive_int,
        default=None,
        help="gradings at once (default: the number of cores; 1 = in this process)",
    )
    q.add_argument(
        "--mutate",
        type=int,
        default=None,
        metavar="N",
        help="also grade N seeded operator mutants per assignment (autograder.qa.opmutate); "
        "0 = all of them",
    )
    q.add_argument("--seed", type=int, default=0, help="seed of --mutate's sample (default: 0)")
    q.add_argument(
        "--no-catalogue", action="store_true", help="with --mutate: grade only the operator mutants"
    )
    mj = sub.add_parser("main", help="the whole pipeline end to end, on small sample classes")
    mj.add_argument(
        "--workers",
        type=_positive_int,
        default=None,
        help="grading processes (default: the number of cores)",
    )
    kit_commands.add_parsers(sub)  # site, formgrader, grades, roster, student-setup
    return parser


def find_checkout(start: Path) -> Path | None:
    """The course-kit checkout holding ``start`` (a folder with the kit's ``pyproject.toml``)."""
    for folder in [start, *start.parents]:
        pyproject = folder / "pyproject.toml"
        if (folder / "autograder").is_dir() and pyproject.is_file():
            try:
                text = pyproject.read_text(encoding="utf-8")
            except OSError:
                continue
            if 'name = "course-lib"' in text:
                return folder.resolve()
    return None


def resolve_root(given: Path | None, cwd: Path | None = None) -> Path:
    """The repository root a command works on (see the module docstring).

    Raises:
        UsageError: the current directory is inside another checkout of the kit
            than the one this code belongs to, and ``--root`` was not given.
    """
    if given is not None:
        return given.resolve()
    here = find_checkout((cwd or Path.cwd()).resolve())
    if here is not None and here != REPO_ROOT.resolve():
        raise UsageError(
            f"this course-kit belongs to the checkout {REPO_ROOT}, but the current directory "
            f"is in another checkout, {here}. Run that checkout's own "
            f"{here / '.venv' / 'bin' / 'course-kit'} (or `python -m autograder` there), "
            f"or pass --root {here} to grade it with this code."
        )
    return REPO_ROOT.resolve()


def _printable(text: str, limit: int = 80) -> str:
    """A file name for a message: control characters escaped, length capped."""
    out = "".join(ch if ch.isprintable() else f"\\x{ord(ch):02x}" for ch in text)
    return out if len(out) <= limit else out[: limit - 1] + "…"


def notebooks_in(path: Path) -> tuple[int, list[str]]:
    """``(number of .ipynb files, other file names)`` in a folder, zip or single file."""
    if path.is_file() and zipfile.is_zipfile(path):
        try:
            with zipfile.ZipFile(path) as zf:
                names = [i.filename for i in zf.infolist() if not i.is_dir()]
        except (OSError, zipfile.BadZipFile) as exc:
            raise UsageError(f"cannot read the zip {path}: {exc}") from None
    elif path.is_file():
        names = [path.name]
    else:
        names = [str(p.relative_to(path)) for p in sorted(path.rglob("*")) if p.is_file()]
    found = [n for n in names if n.endswith(".ipynb")]
    return len(found), [n for n in names if not n.endswith(".ipynb")]


def check_submissions(path: Path) -> None:
    """Fail early when ``path`` is missing or holds no notebook.

    Raises:
        UsageError: ``path`` does not exist, or no ``.ipynb`` file is in it.
    """
    if not path.exists():
        raise UsageError(f"submissions not found: {path}")
    found, other = notebooks_in(path)
    if not found:
        shown = ", ".join(_printable(n) for n in other[:5])
        more = f" and {len(other) - 5} more" if len(other) > 5 else ""
        ignored = f" (ignored: {shown}{more})" if other else " (it is empty)"
        raise UsageError(f"no notebooks found in {path}{ignored}")


def check_assignments(names: list[str], root: Path) -> None:
    """Every name must be an assignment of ``root``.

    Raises:
        UsageError: naming the unknown ones and listing the valid names.
    """
    valid = discover_assignments(root)
    unknown = [n for n in names if n not in valid]
    if unknown:
        listed = ", ".join(valid) if valid else f"none: no solutions/<a>/<a>.py under {root}"
        raise UsageError(
            f"unknown assignment(s) {', '.join(_printable(n) for n in unknown)}; valid: {listed}"
        )


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``course-kit``; returns the exit code."""
    args = _parser().parse_args(argv)
    try:
        root = resolve_root(args.root)
        _check_args(args, root)
        return _COMMANDS[args.command](args, root)
    except UsageError as exc:
        print(f"course-kit: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # one clear line, not a traceback
        from autograder.course.release import ReleaseError, SyncError

        if isinstance(
            exc, (ReleaseError, SyncError, FileNotFoundError, KeyError, ValueError, OSError)
        ):
            print(f"error: {exc}", file=sys.stderr)
            return 1
        raise


def _check_args(args, root: Path) -> None:
    """The cheap checks of the arguments, before any slow start."""
    if args.command in {"grade", "samples", "release", "collect"}:
        check_assignments([args.assignment], root)
    if args.command in {"build", "qa"}:
        check_assignments(args.assignments, root)
    if args.command == "grade":
        check_submissions(args.submissions)
    if args.command == "qa" and args.mutate is not None and args.mutate < 0:
        raise UsageError(f"--mutate must be 0 (all) or a positive number, got {args.mutate}")
    if args.command == "qa" and args.no_catalogue and args.mutate is None:
        raise UsageError("--no-catalogue needs --mutate (otherwise nothing would be checked)")


def _check_env(args, root: Path) -> int:
    from autograder.cli.env import check_environment, environment_ok, format_checks

    checks = check_environment()  # what this code needs (its own pyproject.toml)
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
    from autograder.course.release import SyncError, build_lectures, build_release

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
    if args.solutions and not failed:
        failed += kit_commands.build_solutions(args.assignments, root)
    return 1 if failed else 0


def _grade(args, root: Path) -> int:
    """Grade on the built release (``course-kit build``): checked current, never rebuilt."""
    from autograder.course.release import check_built

    check_built(args.assignment, root)  # StaleRelease names `course-kit build <a>`
    from autograder.batch.executor import grade_batch
    from autograder.paths import Layout
    from autograder.reporting.cohort import write_cohort_report
    from autograder.reporting.report import export_csv, format_table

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
        rebuild=False,
        say=None if bar else print,
    )
    if not rows:  # e.g. only notebooks of another assignment's name inside a zip
        print(
            f"course-kit: error: no submissions of {args.assignment} found in "
            f"{args.submissions}; no report written",
            file=sys.stderr,
        )
        return 1
    print(format_table(rows))
    if args.csv:
        print(f"wrote {export_csv(rows, args.csv)}")
    md, csv_path = write_cohort_report(
        args.assignment,
        rows,
        Layout(root).reports,
        markdown=args.cohort,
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
    from autograder.notebook import notebooks as nbs
    from autograder.paths import Layout
    from autograder.reporting.cohort import test_cell_ids

    release = Layout(root).course_release(assignment) / f"{assignment}.ipynb"
    return test_cell_ids(nbs.read_notebook(release)) if release.is_file() else None


def _samples(args, root: Path) -> int:
    from autograder.qa.mutants import write_samples

    for s in write_samples(args.assignment, args.out, root):
        print(f"{s.student_id:<24} {s.expect:<7} {s.path}")
    return 0


def _qa(args, root: Path) -> int:
    from autograder.qa import rounds as qa

    assignments = args.assignments or discover_assignments(root)
    extra = None
    if args.mutate is not None:
        from autograder.qa import opmutate

        extra = {
            a: opmutate.qa_checks(a, root, n=args.mutate or None, seed=args.seed)
            for a in assignments
        }
    print(f"== QA of {', '.join(assignments)} on the grading path (worker.grade_one)")
    verdicts = qa.run_qa(
        assignments,
        root,
        workers=args.workers,
        extra=extra,
        catalogue=not args.no_catalogue,
        say=print,
    )
    print(qa.format_verdicts(verdicts))
    bad = [v for v in verdicts if not v.ok and v.check.kind != "operator"]
    print(
        f"{len(verdicts)} check(s): {sum(v.ok for v in verdicts)} hold, "
        f"{len(bad)} NOT OK" + (" (operator mutants: see below)" if extra else "")
    )
    if extra is None:
        return 1 if bad else 0
    from autograder.qa import opmutate

    print(opmutate.summary(verdicts, root))
    return 1 if bad or opmutate.untriaged(verdicts, root) else 0


def _main_job(args, root: Path) -> int:
    from autograder.cli.mainjob import run

    return run(root, workers=args.workers)


_COMMANDS = {
    "check-env": _check_env,
    "build": _build,
    "grade": _grade,
    "samples": _samples,
    "qa": _qa,
    "main": _main_job,
    **kit_commands.COMMANDS,
}
