"""The public entry points of the pipeline, gathered in one place.

Every function takes the repository root as ``root`` (default: this
checkout), so tests run them on a temporary copy::

    from autograder import pipeline
    pipeline.build_release("toy", root=tmp_path)              # solutions/ -> assignments/
    pipeline.build_release("toy", check=True, root=tmp_path)  # raises SyncError if edited
    rows = pipeline.grade("toy", tmp_path / "subs", root=tmp_path)
    pipeline.export_csv(rows, tmp_path / "grades.csv")
    print(pipeline.format_table(rows))
    scores = pipeline.grade_notebook(nb, timeout=120)         # fast path (nbclient)
    seconds = pipeline.execute_notebook("lectures/m1.ipynb", timeout=60)
"""

from autograder.execution import execute_notebook, grade_notebook, grading_form, run_notebook
from autograder.grading import grade
from autograder.mutants import fast_grade
from autograder.release import (
    ReleaseError,
    SyncError,
    build_lectures,
    build_release,
    build_source,
    nbgrader_validate,
)
from autograder.report import GradeRow, Timing, export_csv, format_table, write_timing_report

__all__ = [
    "GradeRow",
    "ReleaseError",
    "SyncError",
    "Timing",
    "build_lectures",
    "build_release",
    "build_source",
    "execute_notebook",
    "export_csv",
    "fast_grade",
    "format_table",
    "grade",
    "grade_notebook",
    "grading_form",
    "nbgrader_validate",
    "run_notebook",
    "write_timing_report",
]
