"""What the mistake diagnosis costs: its share of the test cells' time on wrong submissions.

Usage::

    python benchmarks/bench_diagnosis.py [m1_mdp_irl m3_rlhf ...]   (default: every assignment)

For every catalogue mutant of an assignment, in this process and in the way
``autograder.qa.fingerprints.build`` runs them, the mutant's answer cell is run
on the namespace kept before its exercise's first test cell, and then that
exercise's test cells (visible and hidden) with the grader's table
(``solutions/<a>/fingerprints.json``). Every failed cell compares the mutant's
outputs with the table (``course_lib._diagnosis.diagnose_detail``, which also
loads and decodes the table the first time); the figure is the seconds spent
there over the seconds of the test cells. Each mutant fails its cells, so this
is the worst case; a real grading also starts sandboxes, executes the notebook
and renders the feedback, none of which is counted here, so the share of a
whole grading is smaller still.
"""

from __future__ import annotations

import contextlib
import io
import os
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from autograder.paths import Layout  # noqa: E402
from autograder.qa import fingerprints as fp  # noqa: E402
from autograder.qa.mutants import read_catalogue  # noqa: E402
from course_lib import _diagnosis  # noqa: E402


def measure(assignment: str, root: Path = REPO) -> tuple[int, float, float, int]:
    """(mutant gradings, test-cell seconds, diagnosis seconds, diagnosis calls)."""
    os.environ["COURSE_KIT_FINGERPRINTS"] = str(fp.grader_path(assignment, root))
    spent = [0.0, 0]
    original = _diagnosis.diagnose_detail

    def timed(*args, **kwargs):
        t = time.perf_counter()
        try:
            return original(*args, **kwargs)
        finally:
            spent[0] += time.perf_counter() - t
            spent[1] += 1

    _diagnosis.diagnose_detail = timed
    cells = fp._cells(assignment, root)
    catalogue = read_catalogue(assignment, root)
    first: dict[str, int] = {}
    for i, (gid, kind, _) in enumerate(cells):
        ex = fp._test_exercise(gid, kind)
        if ex is not None:
            first.setdefault(ex, i)
    cwd = os.getcwd()
    n, seconds = 0, 0.0
    try:
        with tempfile.TemporaryDirectory(prefix="course-kit-bench-") as tmp:
            files = Layout(root).files(assignment)
            for f in files.glob("*") if files.is_dir() else ():
                if f.is_file() and f.name != fp.VISIBLE_FILE:
                    (Path(tmp) / f.name).write_bytes(f.read_bytes())
            os.chdir(tmp)
            ns: dict = {"__name__": "__main__"}
            snapshots: dict[str, dict] = {}
            with contextlib.redirect_stdout(io.StringIO()):
                for i, cell in enumerate(cells):
                    ex = fp._test_exercise(cell[0], cell[1])
                    if ex is not None and first[ex] == i:
                        snapshots[ex] = dict(ns)
                    fp._run_cells([cell], ns, *([ex] if ex is not None else []))
                for m in catalogue.mutants:
                    for ex in fp.targets(m):
                        if ex not in snapshots:
                            continue
                        tests = [c for c in cells if fp._test_exercise(c[0], c[1]) == ex]
                        ns_m = dict(snapshots[ex])
                        fp._run_cells([(m.cell, "answer", m.code)], ns_m)
                        t = time.perf_counter()
                        fp._run_cells(tests, ns_m, ex)
                        seconds += time.perf_counter() - t
                        n += 1
    finally:
        os.chdir(cwd)
        _diagnosis.diagnose_detail = original
        _diagnosis.RECORDER = None
    return n, seconds, spent[0], spent[1]


def main(argv: list[str]) -> None:
    names = argv or sorted(p.parent.name for p in REPO.glob("solutions/*/mutants.py"))
    for a in names:
        n, seconds, diag, calls = measure(a)
        print(
            f"{a}: {n} mutant gradings, test cells {seconds:.1f} s, diagnosis {diag:.2f} s "
            f"in {calls} calls = {100 * diag / seconds:.1f} % of the test cells",
            flush=True,
        )


if __name__ == "__main__":
    main(sys.argv[1:])
