"""Ingest student submissions and pre-validate them before nbgrader sees them.

Accepted inputs (:func:`collect`):

(a) a folder of ``<student_id>.ipynb`` files;
(b) a folder of ``<student_id>/<assignment>.ipynb`` folders;
(c) an LMS-style zip: Canvas-like names ``lastfirst[_LATE]_<userid>_<subid>_<file>``
    (``<file>`` may carry a resubmission suffix, ``m1-2.ipynb``), or the layouts
    (a)/(b) inside, possibly under one wrapping folder. ``__MACOSX``, ``._*``
    and other hidden files are ignored.

Student ids are sanitised to ``[A-Za-z0-9_-]`` (:func:`safe_student_id`).
Canvas submissions get the id ``<lastfirst>_<userid>``.

Every problem becomes a precise *reason* string (:class:`SubmissionError`):
empty file, not UTF-8, not valid JSON (with line and column), not a notebook,
nbformat validation error, wrong file name, a missing or renamed solution cell,
duplicate grade ids. :func:`prepare` also *repairs* what can be repaired
without guessing: duplicate cell ids are made unique and deleted locked cells
(tests, locked setup/markdown cells) are put back from the release, where
nbgrader then restores their hidden tests.
"""

from __future__ import annotations

import copy
import json
import re
import shutil
import warnings
import zipfile
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

import nbformat
from nbformat import NotebookNode

from autograder import notebooks as nbs

_CANVAS = re.compile(
    r"^(?P<name>[A-Za-z0-9-]+?)(?P<late>_LATE)?_(?P<userid>\d+)_(?P<subid>\d+)_(?P<file>.+)$"
)
_RESUBMISSION = re.compile(r"^(?P<stem>.+?)-\d+$")
_UNSAFE = re.compile(r"[^A-Za-z0-9_-]+")


class SubmissionError(ValueError):
    """A submission that cannot be graded; ``str(error)`` is the reason."""


@dataclass(frozen=True)
class Submission:
    """One student's submission as found in the input.

    Attributes:
        student_id: sanitised id used in the gradebook and course folders.
        origin: where it came from (relative path inside the folder or zip).
        path: the notebook file on disk, or ``None`` if none was usable.
        problem: a reason why it cannot be graded (known at ingestion), else ``None``.
        late: the LMS marked it late (``_LATE``); recorded in the notes only.
    """

    student_id: str
    origin: str
    path: Path | None
    problem: str | None = None
    late: bool = False


@dataclass
class Prepared:
    """A pre-validated notebook ready for ``submitted/`` plus what was repaired."""

    nb: NotebookNode
    notes: list[str] = field(default_factory=list)


# --------------------------------------------------------------------------- #
# ingestion
# --------------------------------------------------------------------------- #
def safe_student_id(raw: str) -> str:
    """Sanitise a student id to ``[A-Za-z0-9_-]`` (runs of others become ``_``)."""
    text = _UNSAFE.sub("_", raw.strip()).strip("_-")
    return text or "student"


def _ignored(rel: PurePosixPath) -> bool:
    return any(
        part.startswith(".") or part == "__MACOSX" or part == ".ipynb_checkpoints"
        for part in rel.parts
    )


def _canonical_name(filename: str) -> str:
    """``m1-2.ipynb`` -> ``m1.ipynb`` (LMS resubmission suffix), else unchanged."""
    stem, dot, ext = filename.rpartition(".")
    match = _RESUBMISSION.match(stem) if dot else None
    return f"{match['stem']}.{ext}" if match else filename


def collect(path: str | Path, assignment: str, workdir: str | Path) -> list[Submission]:
    """Find the submissions of ``assignment`` in a folder, a zip or one notebook.

    Args:
        path: a folder in layout (a) or (b), an LMS zip (c), a single
            ``<student_id>.ipynb``, or one student's folder holding
            ``<assignment>.ipynb`` (the folder name is the student id).
        assignment: the assignment name; the expected file name is ``<assignment>.ipynb``.
        workdir: an empty scratch folder (zips are extracted there).

    Returns:
        One :class:`Submission` per student, sorted by student id. Problems
        found here (wrong file name, no notebook, two submissions for one
        student) are recorded in ``problem``; nothing is raised per student.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"submissions not found: {path}")
    if path.is_file() and path.suffix == ".ipynb":
        found = [_from_top_file(path, PurePosixPath(path.name), assignment)]
        return found
    if path.is_dir() and (path / f"{assignment}.ipynb").is_file():
        # one student's folder (layout (b) for a single student)
        return [_from_student_dir(path, PurePosixPath(path.name), assignment)]
    if path.is_file() and zipfile.is_zipfile(path):
        root = _extract(path, Path(workdir) / "unzipped")
    elif path.is_dir():
        root = path
    else:
        raise ValueError(f"{path} is neither a folder, a zip file nor a notebook")
    root = _unwrap(root, assignment)

    found: list[Submission] = []
    for entry in sorted(root.iterdir()):
        rel = PurePosixPath(entry.relative_to(root).as_posix())
        if _ignored(rel):
            continue
        if entry.is_dir():
            found.append(_from_student_dir(entry, rel, assignment))
        elif entry.suffix == ".ipynb" or _CANVAS.match(entry.name):
            found.append(_from_top_file(entry, rel, assignment))
    return _merge_duplicates(found)


def _extract(zip_path: Path, dest: Path) -> Path:
    """Extract a zip safely (no absolute paths or ``..``), skipping ignored entries."""
    dest.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(zip_path) as zf:
        for info in zf.infolist():
            rel = PurePosixPath(info.filename)
            if info.is_dir() or _ignored(rel) or rel.is_absolute() or ".." in rel.parts:
                continue
            target = dest.joinpath(*rel.parts)
            target.parent.mkdir(parents=True, exist_ok=True)
            with zf.open(info) as src, open(target, "wb") as out:
                shutil.copyfileobj(src, out)
    return dest


def _unwrap(root: Path, assignment: str) -> Path:
    """Descend into a single wrapping folder (``submissions/...`` inside a zip).

    A lone folder is a wrapper when it holds several submission-like entries
    (folders, notebooks, LMS-named files), or just one sub-folder and no
    ``<assignment>.ipynb`` of its own; otherwise it is one student's folder.
    """
    while True:
        entries = [e for e in root.iterdir() if not _ignored(PurePosixPath(e.name))]
        if len(entries) != 1 or not entries[0].is_dir():
            return root
        inner = [e for e in entries[0].iterdir() if not _ignored(PurePosixPath(e.name))]
        likely = [e for e in inner if e.is_dir() or e.suffix == ".ipynb" or _CANVAS.match(e.name)]
        own = any(_canonical_name(e.name) == f"{assignment}.ipynb" for e in inner)
        if len(likely) > 1 or (len(likely) == 1 and likely[0].is_dir() and not own):
            root = entries[0]
            continue
        return root


def _from_top_file(entry: Path, rel: PurePosixPath, assignment: str) -> Submission:
    expected = f"{assignment}.ipynb"
    match = _CANVAS.match(entry.name)
    if match:  # (c) lastfirst[_LATE]_userid_subid_file
        sid = safe_student_id(f"{match['name']}_{match['userid']}")
        late = bool(match["late"])
        name = _canonical_name(match["file"])
        if name != expected:
            reason = f"wrong file name '{match['file']}' (expected '{expected}')"
            return Submission(sid, str(rel), entry, problem=reason, late=late)
        return Submission(sid, str(rel), entry, late=late)
    # (a) <student_id>.ipynb
    return Submission(safe_student_id(entry.stem), str(rel), entry)


def _from_student_dir(entry: Path, rel: PurePosixPath, assignment: str) -> Submission:
    """(b) ``<student_id>/<assignment>.ipynb`` (the folder may hold other files)."""
    sid = safe_student_id(entry.name)
    expected = f"{assignment}.ipynb"
    notebooks = sorted(
        p
        for p in entry.rglob("*.ipynb")
        if not _ignored(PurePosixPath(p.relative_to(entry).as_posix()))
    )
    exact = [p for p in notebooks if p.name == expected]
    if exact:
        best = min(exact, key=lambda p: len(p.parts))
        return Submission(sid, str(rel / best.relative_to(entry).as_posix()), best)
    loose = [p for p in notebooks if _canonical_name(p.name) == expected]
    if loose:
        return Submission(sid, str(rel / loose[-1].relative_to(entry).as_posix()), loose[-1])
    if notebooks:
        names = ", ".join(f"'{p.name}'" for p in notebooks)
        reason = f"wrong file name {names} (expected '{expected}')"
        return Submission(sid, str(rel), notebooks[0], problem=reason)
    return Submission(
        sid, str(rel), None, problem=f"no notebook in the folder (expected '{expected}')"
    )


def _merge_duplicates(found: list[Submission]) -> list[Submission]:
    """One submission per student: a usable one wins; two usable ones are a problem."""
    by_id: dict[str, list[Submission]] = {}
    for sub in found:
        by_id.setdefault(sub.student_id, []).append(sub)
    merged = []
    for sid, subs in sorted(by_id.items()):
        usable = [s for s in subs if s.problem is None]
        if len(usable) == 1:
            merged.append(usable[0])
        elif len(usable) > 1:
            origins = ", ".join(s.origin for s in usable)
            merged.append(
                Submission(
                    sid, origins, None, problem=f"several submissions for one student: {origins}"
                )
            )
        else:
            merged.append(subs[0])
    return merged


# --------------------------------------------------------------------------- #
# validation
# --------------------------------------------------------------------------- #
def load_submission(path: str | Path) -> Prepared:
    """Read a submitted file as an nbformat 4.5 notebook, or say precisely why not.

    Duplicate cell ids are made unique (noted in ``notes``), cells without
    ids get deterministic ones; nothing else is changed.

    Raises:
        SubmissionError: empty file, not UTF-8, invalid JSON (line/column), not
            a notebook, or an nbformat validation error.
    """
    raw = Path(path).read_bytes()
    if not raw.strip():
        raise SubmissionError("empty file (0 bytes)" if not raw else "empty file (only whitespace)")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise SubmissionError(f"not a text file (not UTF-8: byte {exc.start})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise SubmissionError(
            f"not valid JSON: {exc.msg.removesuffix(' at')} at line {exc.lineno} column {exc.colno}"
        ) from None
    if not isinstance(data, dict) or "cells" not in data and "worksheets" not in data:
        keys = ", ".join(sorted(data)) if isinstance(data, dict) else type(data).__name__
        raise SubmissionError(f"not a Jupyter notebook (JSON without 'cells'; found: {keys})")
    if "nbformat" not in data:
        raise SubmissionError("not a Jupyter notebook (no 'nbformat' version field)")
    try:
        nb = nbformat.from_dict(data)
        if nb.nbformat != 4:
            nb = nbformat.convert(nb, 4)
    except Exception as exc:
        raise SubmissionError(
            f"not a readable notebook (nbformat {data.get('nbformat')}): {exc}"
        ) from None
    duplicates = _fix_cell_ids(nb)
    notes = (
        ["renamed duplicate cell id(s) " + ", ".join(sorted(set(duplicates)))] if duplicates else []
    )
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            nbformat.validate(nb)
    except nbformat.ValidationError as exc:
        where = "/".join(str(p) for p in exc.absolute_path) or "top level"
        raise SubmissionError(
            f"notebook does not follow nbformat 4: {exc.message} (at {where})"
        ) from None
    return Prepared(nb, notes)


def _fix_cell_ids(nb: NotebookNode) -> list[str]:
    """Make cell ids unique and present (nbformat 4.5); return the duplicates fixed."""
    nb.nbformat_minor = max(int(nb.get("nbformat_minor", 5)), 5)
    seen: set[str] = set()
    fixed = []
    for index, cell in enumerate(nb.cells):
        cid = cell.get("id")
        if not isinstance(cid, str) or not cid or cid in seen:
            if isinstance(cid, str) and cid in seen:
                fixed.append(cid)
            base = cid if isinstance(cid, str) and cid else f"cell-{index}"
            new, k = f"{base[:58]}-dup", 1
            while new in seen:
                k += 1
                new = f"{base[:58]}-dup{k}"
            cell["id"] = new
        seen.add(cell["id"])
    return fixed


def prepare(nb: NotebookNode, release: NotebookNode) -> Prepared:
    """Check a submission against the release and repair what is safe to repair.

    Args:
        nb: the submitted notebook (``load_submission(path).nb``).
        release: the student release of the assignment.

    Returns:
        A :class:`Prepared` notebook (a copy) and notes on what was repaired:
        deleted locked cells (tests, locked setup/markdown cells) restored
        from the release after the cell that precedes them there.

    Raises:
        SubmissionError: a grade id used twice, or a solution cell of the
            release missing (deleted, or its nbgrader metadata changed).
    """
    nb = copy.deepcopy(nb)
    notes: list[str] = []

    positions: dict[str, list[int]] = {}
    for index, cell in enumerate(nb.cells):
        gid = nbs.grade_id(cell)
        if gid:
            positions.setdefault(gid, []).append(index)
    duplicated = {g: p for g, p in positions.items() if len(p) > 1}
    if duplicated:
        parts = [f"'{g}' in cells {', '.join(map(str, p))}" for g, p in sorted(duplicated.items())]
        raise SubmissionError(
            "duplicate grade_id " + "; ".join(parts) + " (a copied nbgrader cell?)"
        )

    release_ids = [nbs.grade_id(c) for c in release.cells]
    known = {g for g in release_ids if g}
    unknown = sorted(set(positions) - known)
    missing_solutions = [
        c.grade_id for c in nbs.solution_cells(release) if c.grade_id not in positions
    ]
    if missing_solutions:
        reason = "missing solution cell(s) " + ", ".join(f"'{g}'" for g in missing_solutions)
        reason += " (deleted, or their nbgrader metadata was changed)"
        if unknown:
            reason += "; unknown grade_id(s) found: " + ", ".join(f"'{g}'" for g in unknown)
        raise SubmissionError(reason)
    if unknown:
        notes.append("ignored cell(s) with unknown grade_id " + ", ".join(unknown))

    restored = _restore_locked(nb, release)
    if restored:
        notes.append("restored deleted cell(s) " + ", ".join(restored))
    _fix_cell_ids(nb)  # a restored cell may reuse an id the student gave another cell
    return Prepared(nb, notes)


def _restore_locked(nb: NotebookNode, release: NotebookNode) -> list[str]:
    """Insert locked release cells missing from ``nb`` after their predecessor (in place)."""
    restored = []
    for r_index, r_cell in enumerate(release.cells):
        gid = nbs.grade_id(r_cell)
        meta = nbs.nbgrader_meta(r_cell)
        if not gid or not (meta.get("locked") or meta.get("grade")) or meta.get("solution"):
            continue
        present = {nbs.grade_id(c): i for i, c in enumerate(nb.cells) if nbs.grade_id(c)}
        if gid in present:
            continue
        insert_at = 0
        for prev in reversed(release.cells[:r_index]):
            prev_id = nbs.grade_id(prev)
            if prev_id in present:
                insert_at = present[prev_id] + 1
                break
        nb.cells.insert(insert_at, copy.deepcopy(r_cell))
        restored.append(gid)
    return restored
