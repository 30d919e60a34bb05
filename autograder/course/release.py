"""Build the student release and the lecture notebooks; check them in sync.

``build_release(a)``::

    solutions/<a>/<a>.py  --jupytext-->  build/course/source/<a>/<a>.ipynb (+ files/)
                          --nbgrader generate_assignment --force-->  build/course/release/<a>/
                          --compare or copy-->  assignments/<a>/

Only the generated notebook and the contents of ``solutions/<a>/files/`` go
into nbgrader's ``source/<a>/`` folder (nbgrader ships every other file found
there, solutions and all). The files are placed next to the notebook, so a
notebook opens ``numbers.txt``, not ``files/numbers.txt``.

``build_release`` ends by recording what it built from (a digest of the master copy,
of ``solutions/<a>/files/`` and of the committed ``assignments/<a>/``) in
``build/releases/<a>.json``. Grading does not build: :func:`check_built` compares
those digests with the checkout and raises :class:`StaleRelease`, naming
``course-kit build <a>``, when anything changed since (or nothing was built).

``build_lectures()`` writes ``lectures/<name>.ipynb`` (no outputs) from
``lectures/<name>.py``. With ``check=True`` both only compare and raise
:class:`SyncError` naming the file and the first differing cell.
"""

from __future__ import annotations

import filecmp
import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import nbformat
from nbformat import NotebookNode

from autograder.course.errors import ReleaseError, StaleRelease, SyncError
from autograder.course.nbgrader_config import nbgrader_api
from autograder.notebook import notebooks as nbs
from autograder.paths import REPO_ROOT, Layout, discover_lectures
from autograder.reporting.feedback import BEGIN_HIDDEN


# --------------------------------------------------------------------------- #
# master copy -> nbgrader source
# --------------------------------------------------------------------------- #
def check_master(nb: NotebookNode, name: str = "master copy") -> None:
    """Check the conventions the pipeline relies on; raise :class:`ReleaseError`.

    * every grade id is unique;
    * every graded or answer cell's grade id is ``<exercise>__<kind>``;
    * every grade cell has ``points``;
    * hidden-test markers only appear in grade cells;
    * a solution cell of the master copy is not locked.
    """
    problems = []
    seen: dict[str, int] = {}
    for index, cell in enumerate(nb.cells):
        meta = nbs.nbgrader_meta(cell)
        gid = meta.get("grade_id")
        if gid is None:
            if meta:
                problems.append(f"cell {index}: nbgrader metadata without grade_id")
            if BEGIN_HIDDEN in cell.source:
                problems.append(f"cell {index}: hidden tests in a cell that is not a grade cell")
            continue
        if gid in seen:
            problems.append(f"cell {index}: grade_id '{gid}' already used by cell {seen[gid]}")
        seen[gid] = index
        kind = nbs.cell_kind(cell)
        if kind in {"test", "answer", "manual", "task"} and "__" not in gid:
            problems.append(f"cell {index}: grade_id '{gid}' is not '<exercise>__<kind>'")
        if meta.get("grade") and "points" not in meta:
            problems.append(f"cell {index} ({gid}): grade cell without 'points'")
        if BEGIN_HIDDEN in cell.source and not meta.get("grade"):
            problems.append(
                f"cell {index} ({gid}): hidden tests in a cell that is not a grade cell"
            )
        if meta.get("solution") and meta.get("locked"):
            problems.append(f"cell {index} ({gid}): a solution cell must not be locked")
    if problems:
        raise ReleaseError(f"{name}: " + "; ".join(problems))


def build_source(assignment: str, root: str | Path = REPO_ROOT) -> Path:
    """Write ``build/course/source/<a>/`` from the master copy; return the notebook path."""
    layout = Layout(root)
    master = layout.master(assignment)
    if not master.is_file():
        raise ReleaseError(f"no master copy {master}")
    nb = nbs.read_source(master)
    check_master(nb, str(master.relative_to(layout.root)))
    source_dir = layout.course_source(assignment)
    if source_dir.exists():
        shutil.rmtree(source_dir)
    source_dir.mkdir(parents=True)
    if layout.files(assignment).is_dir():
        shutil.copytree(layout.files(assignment), source_dir, dirs_exist_ok=True)
    write_allow_lists(nb, source_dir)
    return nbs.write_notebook(nb, source_dir / f"{assignment}.ipynb")


def write_allow_lists(nb: NotebookNode, folder: Path) -> Path:
    """Write ``allow_lists.json`` (:data:`course_lib._allow.ALLOW_FILE`) into ``folder``.

    It ships next to the student's notebook, and the visible tests read it: in the
    student's own kernel a call of an exercise's function runs with the same
    course_lib functions switched off as when it is graded (everything its
    ``allow=[...]`` does not allow; :func:`course_lib._allow.switched_off_names`).
    """
    import json

    from course_lib._allow import ALLOW_FILE

    table = {
        "about": "allow=[...] of each exercise (course-kit build writes this; do not edit)",
        "allow": nbs.allow_lists(nb),
    }
    path = folder / ALLOW_FILE
    path.write_text(json.dumps(table, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    return path


def generate_release(assignment: str, root: str | Path = REPO_ROOT) -> Path:
    """Run ``nbgrader generate_assignment --force`` on the built source.

    Returns:
        The release folder ``build/course/release/<a>/``.
    """
    layout = Layout(root)
    with nbgrader_api(layout.course) as api:
        result = api.generate_assignment(assignment, force=True, create=True)
    if not result["success"]:
        log = result.get("log", "") + result.get("error", "")
        hint = ""
        if "there are submissions associated" in log:
            hint = (
                " (the gradebook holds submissions of this assignment and the master copy's "
                "nbgrader cells changed: remove them first, e.g. delete build/course/gradebook.db "
                "if it only holds test or sample grades)"
            )
        raise ReleaseError(
            f"nbgrader generate_assignment failed for '{assignment}'{hint}:\n{_tail(log)}"
        )
    return layout.course_release(assignment)


def _tail(log: str, lines: int = 40) -> str:
    """The log from its first traceback on (that is where nbgrader names the cause), capped."""
    all_lines = log.strip().splitlines()
    first = next((i for i, ln in enumerate(all_lines) if "Traceback" in ln), 0)
    return "\n".join(all_lines[first : first + lines])


# --------------------------------------------------------------------------- #
# release -> assignments/ (write or check)
# --------------------------------------------------------------------------- #
def _release_files(folder: Path) -> dict[str, Path]:
    return {
        p.relative_to(folder).as_posix(): p
        for p in sorted(folder.rglob("*"))
        if p.is_file() and ".ipynb_checkpoints" not in p.parts
    }


def build_release(assignment: str, check: bool = False, root: str | Path = REPO_ROOT) -> Path:
    """Generate the student release of ``assignment`` and write or check ``assignments/<a>/``.

    Args:
        assignment: name of ``solutions/<a>/``.
        check: only compare with the committed ``assignments/<a>/``.
        root: repository root (a temporary copy in tests).

    Returns:
        The committed release notebook path ``assignments/<a>/<a>.ipynb``.

    Raises:
        ReleaseError: malformed master copy or nbgrader failure.
        SyncError: (``check=True``) the committed release is missing or differs, or a line
            written from the master's exercises table does not say what the table says
            (:mod:`autograder.course.authoring`); the message names the file and where.
    """
    layout = Layout(root)
    from autograder.course.authoring import sync_declaration  # headers, points from the table

    sync_declaration(assignment, check=check, root=root)
    build_source(assignment, root)
    release_dir = generate_release(assignment, root)
    notebook = f"{assignment}.ipynb"
    fresh = {notebook: nbs.dumps(nbs.read_notebook(release_dir / notebook))}
    extra = {k: p for k, p in _release_files(release_dir).items() if k != notebook}
    target = layout.assignments / assignment
    if check:
        _check_release(target, fresh[notebook], extra, layout)
    else:
        if target.exists():
            shutil.rmtree(target)
        target.mkdir(parents=True)
        (target / notebook).write_text(fresh[notebook], encoding="utf-8")
        for rel, src in extra.items():
            (target / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, target / rel)
    record_build(assignment, root)
    return layout.release(assignment)


# --------------------------------------------------------------------------- #
# is the built release current? (grading checks, never builds)
# --------------------------------------------------------------------------- #
def _digest(path: Path) -> str:
    """sha256 of a file, or of a folder's files with their relative paths ("" if absent)."""
    if path.is_file():
        return hashlib.sha256(path.read_bytes()).hexdigest()
    if not path.is_dir():
        return ""
    h = hashlib.sha256()
    for rel, p in _release_files(path).items():
        h.update(rel.encode() + b"\0" + hashlib.sha256(p.read_bytes()).digest())
    return h.hexdigest()


def _inputs(assignment: str, layout: Layout) -> dict[str, tuple[str, str]]:
    """What a build depends on: ``{key: (shown path, digest)}``."""
    a = assignment
    return {
        "master": (f"solutions/{a}/{a}.py", _digest(layout.master(a))),
        "files": (f"solutions/{a}/files/", _digest(layout.files(a))),
        "release": (f"assignments/{a}/", _digest(layout.assignments / a)),
    }


def build_record(assignment: str, root: str | Path = REPO_ROOT) -> Path:
    """``build/releases/<a>.json``: what the last ``course-kit build`` of ``a`` built from."""
    return Layout(root).build / "releases" / f"{assignment}.json"


def record_build(assignment: str, root: str | Path = REPO_ROOT) -> Path:
    """Write :func:`build_record` for the checkout as it is now (after a successful build)."""
    layout = Layout(root)
    path = build_record(assignment, root)
    path.parent.mkdir(parents=True, exist_ok=True)
    digests = {k: d for k, (_, d) in _inputs(assignment, layout).items()}
    path.write_text(json.dumps(digests, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    return path


def check_built(assignment: str, root: str | Path = REPO_ROOT) -> Path:
    """Check that the built release of ``assignment`` is current; return the committed notebook.

    Current: ``course-kit build <a>`` (or ``build --check``) succeeded in this checkout,
    and neither the master copy, nor ``solutions/<a>/files/``, nor the committed
    ``assignments/<a>/`` changed since. Cheap: digests, no nbgrader.

    Raises:
        StaleRelease: naming what changed and ``course-kit build <a>``.
    """
    layout = Layout(root)
    fix = f"run `course-kit build {assignment}` first (and commit assignments/{assignment}/)"
    built = layout.course_release(assignment) / f"{assignment}.ipynb"
    try:
        recorded = json.loads(build_record(assignment, root).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        recorded = None
    if not isinstance(recorded, dict) or not built.is_file():
        raise StaleRelease(
            f"{assignment}: the release has not been built in this checkout "
            f"({built.relative_to(layout.root)} is missing); {fix}"
        )
    now = _inputs(assignment, layout)
    changed = [shown for key, (shown, digest) in now.items() if recorded.get(key) != digest]
    if changed:
        raise StaleRelease(
            f"{assignment}: the built release is stale: {', '.join(changed)} changed since "
            f"it was built; {fix}"
        )
    return layout.release(assignment)


def _check_release(target: Path, text: str, extra: dict[str, Path], layout: Layout) -> None:
    name = target.name
    nb_path = target / f"{name}.ipynb"
    shown = nb_path.relative_to(layout.root)
    fix = "run `course-kit build` and commit the result; never edit it by hand"
    if not nb_path.is_file():
        raise SyncError(f"{shown} is missing ({fix})")
    committed = nb_path.read_text(encoding="utf-8")
    if committed != text:
        where = _describe(committed, text)
        raise SyncError(f"{shown} is out of sync with solutions/{name}/{name}.py: {where} ({fix})")
    committed_files = {k for k in _release_files(target) if k != f"{name}.ipynb"}
    missing = sorted(set(extra) - committed_files)
    stale = sorted(committed_files - set(extra))
    differ = sorted(
        k
        for k in set(extra) & committed_files
        if not filecmp.cmp(extra[k], target / k, shallow=False)
    )
    if missing or stale or differ:
        parts = [
            f"{label}: {', '.join(items)}"
            for label, items in (
                ("missing", missing),
                ("not in solutions/files", stale),
                ("differ", differ),
            )
            if items
        ]
        raise SyncError(
            f"{target.relative_to(layout.root)}/ files out of sync ({'; '.join(parts)}; {fix})"
        )


def _describe(committed: str, expected: str) -> str:
    import nbformat

    try:
        actual = nbformat.reads(committed, as_version=4)
    except Exception as exc:  # noqa: BLE001  (any unreadable file is simply "differs")
        return f"the committed file is not a readable notebook ({exc})"
    return nbs.first_difference(nbformat.reads(expected, as_version=4), actual)


# --------------------------------------------------------------------------- #
# lectures
# --------------------------------------------------------------------------- #
def build_lectures(check: bool = False, root: str | Path = REPO_ROOT) -> list[Path]:
    """Write (or, with ``check``, compare) ``lectures/<name>.ipynb`` from ``lectures/<name>.py``.

    Raises:
        SyncError: (``check=True``) a generated lecture is missing or differs,
            or a committed ``.ipynb`` has no ``.py`` source.
    """
    layout = Layout(root)
    written = []
    problems = []
    sources = discover_lectures(layout.root)
    for src in sources:
        target = src.with_suffix(".ipynb")
        text = nbs.dumps(nbs.read_source(src))
        shown = target.relative_to(layout.root)
        if check:
            if not target.is_file():
                problems.append(f"{shown} is missing")
            elif target.read_text(encoding="utf-8") != text:
                problems.append(
                    f"{shown} is out of sync with {src.name}: "
                    f"{_describe(target.read_text(encoding='utf-8'), text)}"
                )
        else:
            target.write_text(text, encoding="utf-8")
        written.append(target)
    orphans = (
        sorted(set(layout.lectures.glob("*.ipynb")) - {s.with_suffix(".ipynb") for s in sources})
        if layout.lectures.is_dir()
        else []
    )
    problems += [
        f"{p.relative_to(layout.root)} has no jupytext source {p.with_suffix('.py').name}"
        for p in orphans
    ]
    if problems:
        raise SyncError("; ".join(problems) + " (run `course-kit build` and commit the result)")
    return written


# --------------------------------------------------------------------------- #
# nbgrader validate
# --------------------------------------------------------------------------- #
def nbgrader_validate(notebook: str | Path, invert: bool = False) -> tuple[bool, str]:
    """Run ``nbgrader validate [--invert]`` on a notebook.

    Returns:
        ``(ok, output)``: for the master copy ``ok`` means every test passes;
        with ``invert`` (the release) it means no test passes.
    """
    notebook = Path(notebook).resolve()
    return nbgrader_validate_all([notebook], invert)[notebook]


def nbgrader_validate_all(
    notebooks: list[str | Path], invert: bool = False
) -> dict[Path, tuple[bool, str]]:
    """:func:`nbgrader_validate` of several notebooks in one ``nbgrader validate`` process.

    nbgrader validates the files one after the other, each in its own folder
    and kernel; importing nbgrader (about 3 s) is paid once. The output is cut
    at nbgrader's "Validating '<path>'" lines. A notebook whose part is missing
    (the process died before it) is not ok, with the whole output as its text.
    """
    paths = [Path(n).resolve() for n in notebooks]
    cmd = [
        sys.executable,
        "-m",
        "nbgrader",
        "validate",
        *map(str, paths),
        "--KernelManager.transport_encryption=auto",
    ]
    if invert:
        cmd.append("--invert")
    # one stream, unbuffered: the log lines (stderr) and the verdicts (stdout) stay in order
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.run(
        cmd,
        cwd=os.path.commonpath([p.parent for p in paths]),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        check=False,
        env=env,
    )
    out = proc.stdout
    parts: dict[Path, str] = {}
    current = None
    for line in out.splitlines(keepends=True):
        m = re.search(r"Validating '(.+)'\s*$", line)
        if m and Path(m.group(1)) in paths:
            current = Path(m.group(1))
            parts[current] = ""
        if current is not None:
            parts[current] += line
    good = (
        "Success! The notebook does not pass any tests."
        if invert
        else "Success! Your notebook passes all the tests."
    )
    return {
        p: (proc.returncode == 0 and good in parts[p], parts[p]) if p in parts else (False, out)
        for p in paths
    }


# --------------------------------------------------------------------------- #
# readable solution notebooks (course-kit build --solutions)
# --------------------------------------------------------------------------- #
SOLUTION_NOTE = (
    "**Solution notebook** of *{name}*, generated from the master copy for self-study: "
    "the reference solutions and the visible tests, **without the hidden tests**. Try the "
    "exercises in the student copy first."
)


def solution_notebook(nb: NotebookNode, name: str = "assignment") -> NotebookNode:
    """A readable solution notebook from the master copy ``nb`` (not modified).

    Solution regions keep their code with the ``### BEGIN/END SOLUTION`` marker
    lines removed; every hidden-test region is cut out (a test cell left with
    nothing but comments and blank lines goes); nbgrader and course-kit
    metadata are dropped so that nbgrader does not take it for a master copy.

    Raises:
        ReleaseError: a hidden-test region is not closed (the master copy is malformed).
    """
    from autograder.reporting.feedback import END_HIDDEN

    out = nbs.strip_outputs(nb)
    cells = []
    for index, cell in enumerate(out.cells):
        lines, hidden = [], False
        for line in cell.source.splitlines():
            marker = line.strip().lstrip("#").strip()
            if marker == BEGIN_HIDDEN:
                hidden = True
            elif marker == END_HIDDEN:
                if not hidden:
                    raise ReleaseError(f"cell {index}: '{END_HIDDEN}' without '{BEGIN_HIDDEN}'")
                hidden = False
            elif marker in {"BEGIN SOLUTION", "END SOLUTION"}:
                continue
            elif not hidden:
                lines.append(line)
        if hidden:
            raise ReleaseError(f"cell {index}: '{BEGIN_HIDDEN}' is never closed")
        had_hidden = BEGIN_HIDDEN in cell.source
        source = "\n".join(lines).rstrip()
        meaningful = [ln for ln in lines if ln.strip() and not ln.lstrip().startswith("#")]
        if had_hidden and not meaningful:
            continue  # a hidden-only test cell
        cell.source = source
        cell.metadata.pop("nbgrader", None)
        cell.metadata.pop("course_kit", None)
        cells.append(cell)
    out.cells = [nbformat.v4.new_markdown_cell(SOLUTION_NOTE.format(name=name)), *cells]
    return nbs.assign_ids(out)


def write_solution_notebook(assignment: str, root: str | Path = REPO_ROOT) -> Path:
    """Write ``build/solutions/<a>/<a>.ipynb`` (and the assignment's files); return its path."""
    layout = Layout(root)
    master = layout.master(assignment)
    if not master.is_file():
        raise ReleaseError(f"no master copy {master}")
    nb = solution_notebook(nbs.read_source(master), assignment)
    folder = layout.build / "solutions" / assignment
    folder.mkdir(parents=True, exist_ok=True)
    if layout.files(assignment).is_dir():
        shutil.copytree(layout.files(assignment), folder, dirs_exist_ok=True)
    return nbs.write_notebook(nb, folder / f"{assignment}.ipynb")
