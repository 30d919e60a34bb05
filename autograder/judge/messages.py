"""The messages between grading processes, as frozen dataclasses.

Every message crosses its process boundary through
:func:`autograder.sandbox.wire.send` / :func:`~autograder.sandbox.wire.receive`:
plain JSON data in a framed header (:func:`dump`), read back into its class with its
shape checked (:func:`load`), so no side reads a dict by string keys. Binary parts
travel as blobs next to the header: student values as plain data
(:mod:`autograder.judge.plain`: a JSON tree plus ``.npy`` blobs, never pickle), the
judge's trusted call arguments as one pickle.

Worker and trusted judge (one each per submission)::

    JudgeJob(setup_cells, student_cells, test_cells, limits, ...)     --> judge
    JudgeVerdict(test_outputs, student_outputs, cell_seconds, ...)    <-- judge

Judge and the sandbox of one exercise (the judge asks, the sandbox answers; every
answer carries the audit events seen since the last one, ``events``)::

    SandboxJob(cells, disabled, restore, exercise, ...)   --> sandbox    <-- SandboxReady
    RunCells(upto, skip)                                  --> sandbox    <-- CellStarted*, CellsRan
    GetNames(names)                                       --> sandbox    <-- NameValues
    CallFunction(call_timeout, shm) + pickle              --> sandbox    <-- CallbackRequest*,
        (per CallbackRequest:) CallbackResult + pickle | CallbackError   --> CallOutcome
    Goodbye()                                             --> sandbox    <-- Goodbye
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from autograder.sandbox.limits import Limits
from autograder.sandbox.wire import MessageError, dump, load

__all__ = [
    "CallFunction",
    "CallOutcome",
    "CallbackError",
    "CallbackRequest",
    "CallbackResult",
    "CellError",
    "CellRecord",
    "CellStarted",
    "CellsRan",
    "GetNames",
    "Goodbye",
    "JobCell",
    "JudgeJob",
    "JudgeVerdict",
    "MessageError",
    "NameInfo",
    "NameValues",
    "RunCells",
    "SandboxJob",
    "SandboxReady",
    "dump",
    "load",
]


@dataclass(frozen=True)
class JobCell:
    """One code cell of the submission in grading form.

    Attributes:
        index: the cell's index in the notebook.
        source: its code.
        kind: ``"setup"`` (a locked cell of the master), ``"student"`` (the student's
            code) or ``"test"`` (a test cell of the master).
        count: the execution count the student sees (``In[29]``), for tracebacks.
        grade_id: the nbgrader grade id (test cells).
        exercise: the exercise the test cell grades (test cells).
    """

    index: int
    source: str
    kind: str
    count: int | None = None
    grade_id: str = ""
    exercise: str = ""


@dataclass(frozen=True)
class JudgeJob:
    """What the trusted judge grades: the cells, the limits, where things are.

    Attributes:
        setup_cells: the master's locked setup cells, run in the judge.
        student_cells: every cell the sandboxes run (setup and student code), in order.
        test_cells: the master's test cells, run in the judge.
        limits: the limits of every sandbox (memory, CPU, wall clock, processes).
        zygote: the zygote's socket path (sandboxes are forked from it).
        files: the assignment's ``files/`` copy for the sandboxes, or None.
        scratch: the folder under which each sandbox gets its throw-away folder.
        cell_timeout: CPU seconds one student cell may take.
        allow: ``{exercise: allow-list}`` from the master (None: it declares none, so
            nothing is allowed in any exercise).
        reflib_cache: the folder of the filtered course_lib copies, or None (default).
        exercises: QA only (:mod:`autograder.qa.rounds`): grade only these exercises.
            The test cells of every other exercise are not run and get no outputs
            (the worker scores them as not graded, never as points); no sandbox
            starts for them. ``None`` (every grading of a student): every exercise.
    """

    setup_cells: tuple[JobCell, ...]
    student_cells: tuple[JobCell, ...]
    test_cells: tuple[JobCell, ...]
    limits: Limits
    zygote: str
    files: str | None
    scratch: str
    cell_timeout: float
    allow: dict[str, tuple[str, ...]] | None = None
    reflib_cache: str | None = None
    exercises: tuple[str, ...] | None = None


@dataclass(frozen=True)
class JudgeVerdict:
    """Everything the judge decided about one submission.

    Outputs are nbformat output dicts (``{"output_type": ...}``), keyed by cell index.

    Attributes:
        test_outputs: the outputs of each test cell (the scores are read from them).
        setup_outputs: the outputs of the setup cells in the judge.
        student_outputs: per student cell, what its sandbox recorded (:class:`CellRecord`).
        cell_seconds: per test cell, (CPU seconds of the student's calls, budget).
        exercise_seconds: CPU seconds per exercise, all its sandboxes together.
        deaths: per exercise, why its sandboxes ended (when they did).
        bad_cells: cells skipped in later runs, with the reason.
        events: what the sandboxes reported at run time (audit events).
        observed: what the judge saw from outside (processes, sockets).
        near_copies: near-copy flags (student code vs the references).
        extra_output: output the sandboxes printed outside any cell, cut.
        disabled: per exercise, the course_lib callables switched off.
        allowed: per exercise, the allow-list that was used.
        warnings: problems of the judge itself (never the student's).
        student_names: the names the test cells read from the student's notebook.
        timing: per test cell grade id, (seconds to run the sandbox, seconds of the test).
    """

    test_outputs: dict[int, tuple[dict[str, Any], ...]]
    setup_outputs: dict[int, tuple[dict[str, Any], ...]] = field(default_factory=dict)
    student_outputs: dict[int, CellRecord] = field(default_factory=dict)
    cell_seconds: dict[int, tuple[float, float]] = field(default_factory=dict)
    exercise_seconds: dict[str, float] = field(default_factory=dict)
    deaths: dict[str, tuple[str, ...]] = field(default_factory=dict)
    bad_cells: dict[int, str] = field(default_factory=dict)
    events: tuple[str, ...] = ()
    observed: tuple[str, ...] = ()
    near_copies: tuple[str, ...] = ()
    extra_output: tuple[str, ...] = ()
    disabled: dict[str, tuple[str, ...]] = field(default_factory=dict)
    allowed: dict[str, tuple[str, ...]] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    student_names: tuple[str, ...] = ()
    timing: dict[str, tuple[float, float]] = field(default_factory=dict)


# --------------------------------------------------------------------------- #
# judge <-> sandbox                                                           #
# --------------------------------------------------------------------------- #
@dataclass(frozen=True)
class SandboxJob:
    """The first message to a sandbox: what it runs and what it switches off.

    Attributes:
        cells: every cell the sandbox may run (setup and student code), in order.
        disabled: the course_lib callables switched off for this exercise.
        restore: the callables whose real code the stub copy gets back (the usable set).
        exercise: the exercise this sandbox serves.
        course_lib: the folder of this exercise's course_lib copy.
        workdir: the sandbox's throw-away working folder.
        allowed_read: path prefixes the student's code may open without a flag.
        cell_timeout: CPU seconds one cell may take.
        output_chars: characters of one cell's output kept.
    """

    cells: tuple[JobCell, ...]
    disabled: tuple[str, ...]
    restore: tuple[str, ...]
    exercise: str
    course_lib: str
    workdir: str
    allowed_read: tuple[str, ...]
    cell_timeout: float
    output_chars: int


@dataclass(frozen=True)
class RunCells:
    """Run the cells before index ``upto`` not run yet; those in ``skip`` are not run again."""

    upto: int
    skip: tuple[int, ...] = ()


@dataclass(frozen=True)
class GetNames:
    """Describe the student's names that the next test cell reads."""

    names: tuple[str, ...]


@dataclass(frozen=True)
class CallFunction:
    """Call a student's function: ``(fn, args, kwargs, substitute)`` pickled in blob 0.

    Attributes:
        call_timeout: CPU seconds the call may take.
        shm: sizes of the input arrays handed over in shared memory (their file
            descriptors follow on the socket).
    """

    call_timeout: float
    shm: tuple[int, ...] = ()


@dataclass(frozen=True)
class CallbackResult:
    """What a trusted callable returned to the sandbox (pickled in blob 0)."""


@dataclass(frozen=True)
class CallbackError:
    """A trusted callable raised: its exception type's name and message."""

    type: str
    message: str


@dataclass(frozen=True)
class Goodbye:
    """The end of the conversation (the judge asks, the sandbox answers the same)."""

    events: tuple[str, ...] = field(default=(), kw_only=True)


@dataclass(frozen=True)
class SandboxReady:
    """The sandbox switched off what it must and waits for the judge."""

    events: tuple[str, ...] = field(default=(), kw_only=True)


@dataclass(frozen=True)
class CellStarted:
    """The sandbox starts to run cell ``index`` (the judge's clocks restart)."""

    index: int
    events: tuple[str, ...] = field(default=(), kw_only=True)


@dataclass(frozen=True)
class CellError:
    """The exception that ended a cell."""

    ename: str
    evalue: str


@dataclass(frozen=True)
class CellRecord:
    """What running one student cell left (or why it was not run).

    Attributes:
        index: the cell's index in the notebook.
        stdout: what it printed (capped by the sandbox).
        error: the exception that ended it, or None.
        timeout: it ran out of CPU time.
        seconds: wall-clock seconds it took.
        skipped: not run again (it hung or ended the sandbox in an earlier run).
    """

    index: int
    stdout: str = ""
    error: CellError | None = None
    timeout: bool = False
    seconds: float = 0.0
    skipped: bool = False


@dataclass(frozen=True)
class CellsRan:
    """The cells a :class:`RunCells` ran, in order."""

    cells: tuple[CellRecord, ...]
    events: tuple[str, ...] = field(default=(), kw_only=True)


@dataclass(frozen=True)
class NameInfo:
    """One name of the student's namespace, as the sandbox describes it.

    Attributes:
        kind: ``"value"`` (plain data in ``value``), ``"callable"``, ``"object"``
            (not plain data: ``what`` says what) or ``"missing"``.
        value: the plain-data tree of a value (:func:`autograder.judge.plain.encode`).
        what: for an object, what it is.
        stub: for a callable, it still only raises ``NotImplementedError``.
        type: for a callable, its type's name.
        code: for a callable, the bytecode summary of the near-copy flag.
        parameters: for a callable, the names of its positional parameters (what the
            judge's parameter probe changes, :mod:`course_lib._probes`).
    """

    kind: str
    value: Any = None
    what: str = ""
    stub: bool = False
    type: str = ""
    code: Any = None
    parameters: tuple[str, ...] = ()


@dataclass(frozen=True)
class NameValues:
    """The answer to :class:`GetNames` (plain-data blobs next to it)."""

    values: dict[str, NameInfo]
    events: tuple[str, ...] = field(default=(), kw_only=True)


@dataclass(frozen=True)
class CallbackRequest:
    """The student's code called a trusted callable: its token and the plain-data arguments."""

    token: str
    args: Any
    events: tuple[str, ...] = field(default=(), kw_only=True)


@dataclass(frozen=True)
class CallOutcome:
    """How a :class:`CallFunction` ended, as the sandbox says (the judge decides the verdict).

    Attributes:
        outcome: ``ok``, ``timeout``, ``disabled``, ``failure``, ``notimpl``,
            ``notplain`` or ``error``.
        value: (``ok``) the plain-data tree of the return value.
        note: (``timeout``) a diagnosis of non-finite values.
        what: (``disabled``) the switched-off function; (``notplain``) what the value was.
        message: (``failure``) the grading failure's text; (``error``) the exception's.
        describe: (``error``) the exception as the student reads it.
        type: (``error``) the exception type's name.
        stderr: the first line the call wrote to stderr.
    """

    outcome: str
    value: Any = None
    note: str = ""
    what: str = ""
    message: str = ""
    describe: str = ""
    type: str = ""
    stderr: str = ""
    events: tuple[str, ...] = field(default=(), kw_only=True)
