"""Tamper-proof judging: student code in sandboxes, every verdict in a trusted judge.

One submission is graded by one **trusted judge** process (forked from the
zygote, never runs student code) and, per exercise, one **sandbox** process
(forked from the same zygote, isolated by :mod:`autograder.sandbox.zygote`; its side
is :mod:`autograder.judge.student_side`):

* the sandbox of exercise ``e`` starts with every course_lib function outside
  ``e``'s allow-list switched off (:mod:`autograder.judge.reflib`) *before any
  student code runs*; it runs the setup cell and the student's cells up to
  each test cell of ``e``; it never sees a test cell;
* the judge runs the master's test cells itself, with the real numpy and
  course_lib. The student's names the test cells read are *proxies*: a plain
  value, a :class:`StudentFunction` (``report.call(f, ...)`` makes the sandbox
  call it and send the return value back as plain data,
  :mod:`autograder.judge.plain`), an :class:`Unanswered` name, or "an object of
  type X".

The judge decides every verdict itself; nothing the sandbox says is believed:

* **time**: the CPU time of the sandbox's process tree, read by the judge
  from ``/proc`` (:class:`autograder.judge.calls.ProcessWatch`), against
  ``Report.call_timeout``; the judge kills the sandbox at that limit, or at a
  wall-clock guard for code that sleeps. A slow machine therefore costs no
  points;
* **input mutation**: arrays of a ``check_inputs`` call are handed over in
  shared memory (``memfd``); after the call the judge reads that memory
  itself and compares it with the arrays it kept;
* **substitutes** (reference stages of earlier exercises) and every other
  trusted callable a test passes run in the judge, with their real course_lib
  dependencies; the sandbox gets a stub that calls back with a token made
  for that call only (``secrets.token_hex``); no other token is served;
* **flags**: processes and sockets of the sandbox are observed from outside
  ("seen by the grader"); what the sandbox's audit hook reports is labelled
  "self-reported"; a near-copy of course_lib is found from the student's
  source (:mod:`autograder.judge.similarity`).

Entry points: :func:`judge_entry` (trusted) and
:func:`autograder.judge.student_side.sandbox_entry` (sandbox), both run by
:mod:`autograder.grading.worker` through the zygote.
"""

from __future__ import annotations

import ast
import builtins
import contextlib
import functools
import io
import os
import pickle
import re
import secrets
import select
import shutil
import socket
import sys
import time
import traceback
import types
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from autograder.judge import accounting, calls, reflib, similarity, student_side
from autograder.judge.messages import (
    CallbackError,
    CallbackRequest,
    CallbackResult,
    CallFunction,
    CallOutcome,
    CellError,
    CellRecord,
    CellsRan,
    CellStarted,
    GetNames,
    Goodbye,
    JudgeJob,
    JudgeVerdict,
    NameInfo,
    NameValues,
    RunCells,
    SandboxJob,
    SandboxReady,
)
from autograder.judge.plain import NotPlain, SandboxObject, decode, encode  # noqa: F401  (re-exported)
from autograder.judge.student_side import sandbox_entry  # noqa: F401  (the sandboxes' entry point)
from autograder.sandbox.limits import load_factor
from autograder.sandbox.wire import ChannelClosed, receive, send
from autograder.sandbox.zygote import Child, describe_exit
from course_lib.grading import GradingFailure, call_failure_message

M = TypeVar("M")

#: Slack of the judge's CPU verdict over ``Report.call_timeout`` (encoding the reply costs).
CPU_SLACK = 0.5
#: Why a sandbox that broke the channel's protocol was stopped.
PROTOCOL_BROKEN = "it wrote data the judge could not read onto the channel"
_CONTROL = re.compile(r"[\x00-\x08\x0b-\x1f\x7f\x1b]")


def _clean(text: str, cap: int = 2000) -> str:
    """Student-controlled text for a message: control characters removed, capped."""
    return _CONTROL.sub("", str(text))[:cap]


@dataclass(frozen=True)
class Verdict:
    """The judge's decision about one call of a student's function.

    Attributes:
        outcome: ``ok``, ``timeout``, ``wall``, ``disabled``, ``notimpl``, ``error``,
            ``mutated``, ``notplain``, ``failure``, ``died``.
        detail: the text for :func:`course_lib.grading.call_failure_message`.
        cpu: CPU seconds of the sandbox during the call (measured by the judge).
        note: a diagnosis for the student (non-finite values on a time-out).
        delegated: the switched-off course_lib function the student's code called.
        stderr: the first line the call wrote to stderr or warned.
    """

    outcome: str
    detail: str = ""
    cpu: float = 0.0
    note: str = ""
    delegated: str | None = None
    stderr: str = ""
    value: object = None


# --------------------------------------------------------------------------- #
# the test cells, analysed and run in the judge                               #
# --------------------------------------------------------------------------- #
def parse_cell(source: str) -> ast.Module:
    """Parse a cell, turning IPython syntax (magics) into Python first if needed."""
    try:
        return ast.parse(source)
    except SyntaxError:
        from IPython.core.inputtransformer2 import TransformerManager

        return ast.parse(TransformerManager().transform_cell(source))


def bound_names(tree: ast.AST) -> set[str]:
    """Names a cell binds at its top level (assignments, defs, imports, loops, with)."""
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store | ast.Del):
            out.add(node.id)
        elif isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            out.add(node.name)
        elif isinstance(node, ast.Import | ast.ImportFrom):
            for alias in node.names:
                out.add((alias.asname or alias.name).split(".")[0])
    return out


def loaded_names(tree: ast.AST) -> set[str]:
    return {n.id for n in ast.walk(tree) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Load)}


@dataclass(frozen=True)
class _MasterCell:
    """A master cell parsed once: its code (``last``: a final expression's, or None) and names."""

    body: types.CodeType
    last: types.CodeType | None
    bound: frozenset[str]
    loaded: frozenset[str]


@functools.lru_cache(maxsize=512)
def _master_cell(source: str, label: str) -> _MasterCell:
    """Cached (code objects are immutable): the judge's analysis of the cells and their run
    both need the parse, which was a tenth of a grading's CPU for the long test cells of M3."""
    tree = parse_cell(source)
    bound, loaded = frozenset(bound_names(tree)), frozenset(loaded_names(tree))
    tail = tree.body[-1] if tree.body else None
    last = tail if isinstance(tail, ast.Expr) else None
    if last is not None:
        tree.body.pop()
    body = compile(tree, label, "exec")
    expr = None if last is None else compile(ast.Expression(last.value), label, "eval")
    return _MasterCell(body, expr, bound, loaded)


def run_trusted_cell(source: str, ns: dict, label: str) -> list[dict]:
    """Execute a master cell in the judge as IPython would: nbformat outputs."""
    out, err = io.StringIO(), io.StringIO()
    outputs: list[dict] = []
    value, error = None, None
    with (
        warnings.catch_warnings(record=True) as caught,
        contextlib.redirect_stdout(out),
        contextlib.redirect_stderr(err),
    ):
        warnings.simplefilter("always")
        try:
            cell = _master_cell(source, label)
            exec(cell.body, ns)  # noqa: S102  (master code, trusted)
            if cell.last is not None:
                value = eval(cell.last, ns)  # noqa: S307
        except BaseException as exc:  # noqa: BLE001
            error = exc
    text = out.getvalue()
    notes = err.getvalue().strip()
    for w in caught:
        notes += f"\n{w.category.__name__}: {w.message}"
    if notes.strip():  # test-side warnings never zero a cell (nbgrader scores stderr as 0)
        text += "\n[test-code warnings, no points lost]\n" + notes.strip() + "\n"
    if text:
        outputs.append({"output_type": "stream", "name": "stdout", "text": text})
    if error is not None:
        ename = type(error).__name__
        evalue = str(error)
        tb = (
            [f"{ename}: {evalue}"]
            if not isinstance(error, SyntaxError)
            else traceback.format_exception_only(type(error), error)
        )
        outputs.append({"output_type": "error", "ename": ename, "evalue": evalue, "traceback": tb})
    elif value is not None:
        outputs.append(
            {
                "output_type": "execute_result",
                "execution_count": None,
                "metadata": {},
                "data": {"text/plain": repr(value)},
            }
        )
    return outputs


# --------------------------------------------------------------------------- #
# judge side: proxies                                                         #
# --------------------------------------------------------------------------- #
class StudentFunction:
    """In the judge: a callable defined by the student, living in a sandbox.

    ``info`` is the sandbox's description of it (:class:`NameInfo`), or None when the
    student's code could not be run (every call then fails with the reason).
    """

    def __init__(self, backend: RemoteBackend, name: str, info: NameInfo | None):
        self._backend, self._name, self._info = backend, name, info
        self.__name__ = name
        self.__qualname__ = name

    def __repr__(self) -> str:
        return f"<student function {self._name}>"

    def __call__(self, *args, **kwargs):
        """A direct call from test code (outside ``report.call``)."""
        return self._backend.direct_call(self, args, kwargs)

    def __reduce__(self):
        raise TypeError("student functions are passed by reference")

    # the grading protocol of course_lib.grading (Report.call, require_attempted)
    def __grading_call__(self, report, args, kwargs, *, substitute=None, check_inputs=False):
        return self._backend.call(
            report, self, args, kwargs, substitute=substitute, check_inputs=check_inputs
        )

    @property
    def __grading_parameters__(self) -> tuple[str, ...]:
        """The student's parameter names as the sandbox described them (identifiers only:
        what a sandbox sends is data, never trusted further than a message's words)."""
        names = self._info.parameters if self._info is not None else ()
        return tuple(n for n in names[:32] if n.isidentifier())

    def __grading_attempted__(self) -> None:
        if self._info is not None and self._info.stub:
            raise GradingFailure(
                f"{self._name} is not implemented yet (it still raises NotImplementedError)"
            )


class Unanswered:
    """In the judge: a name the test cells read that the student's notebook does not define."""

    __grading_missing__ = True

    def __init__(self, name: str):
        self._name = name

    def __repr__(self) -> str:
        return f"<{self._name}: not defined in your notebook>"

    __str__ = __repr__

    def __call__(self, *args, **kwargs):
        raise NameError(f"name '{self._name}' is not defined")

    def _message(self) -> str:
        if self._name.startswith("answer"):  # the course's multiple-choice convention
            return (
                f"you have not answered this question yet: set {self._name} = '<letter>' "
                "(one of the options) in its answer cell"
            )
        return call_failure_message(self._name, "missing")

    def __grading_call__(self, report, args, kwargs, **_):
        raise GradingFailure(self._message())

    def __grading_attempted__(self) -> None:
        raise GradingFailure(self._message())

    def __bool__(self) -> bool:
        return False


def _sandbox_object_call(self, report, args, kwargs, **_):
    raise GradingFailure(call_failure_message(report.exercise, "notfunction", self._what))


SandboxObject.__grading_call__ = _sandbox_object_call  # type: ignore[attr-defined]


def _runs_in_judge(obj) -> bool:
    """Trusted callables a test passes that must run in the judge (called back)."""
    if isinstance(obj, functools.partial | types.MethodType):
        return True
    if isinstance(obj, types.FunctionType) or type(obj).__name__ == "_lru_cache_wrapper":
        module = getattr(obj, "__module__", None) or ""
        qual = getattr(obj, "__qualname__", "") or ""
        return module in ("__main__", "") or module.startswith("course_lib") or "<" in qual
    return False


class _JudgePickler(pickle.Pickler):
    """Pickle trusted arguments for the sandbox: student functions by name, trusted callables
    as per-call callback tokens, and (for a ``check_inputs`` call) arrays in shared memory."""

    def __init__(self, buf, call: _Call):
        super().__init__(buf, protocol=pickle.HIGHEST_PROTOCOL)
        self._call = call

    def persistent_id(self, obj):
        if isinstance(obj, StudentFunction):
            return ("student", obj._name)
        if isinstance(obj, Unanswered):
            raise pickle.PicklingError(f"{obj._name} is not defined in your notebook")
        if (
            self._call.share_arrays
            and type(obj) is np.ndarray
            and obj.size
            and not obj.dtype.hasobject
        ):
            return ("shm", self._call.share(obj))
        if _runs_in_judge(obj):
            name = self._call.names.get(id(obj)) or getattr(obj, "__name__", "callable")
            return ("callback", (self._call.register(obj, name), name))
        return None


@dataclass
class _Shared:
    fd: int
    original: bytes
    where: str


@dataclass
class _Call:
    """One call in flight: its callback tokens and shared input arrays (gone after the call)."""

    share_arrays: bool
    labels: dict[int, str] = field(default_factory=dict)
    names: dict[int, str] = field(default_factory=dict)
    tokens: dict[str, tuple[Any, str]] = field(default_factory=dict)
    shared: list[_Shared] = field(default_factory=list)

    def register(self, obj, name: str) -> str:
        token = secrets.token_hex(16)
        self.tokens[token] = (obj, name)
        return token

    def share(self, arr: np.ndarray):
        data = np.ascontiguousarray(arr)
        raw = data.tobytes()
        fd = os.memfd_create("course-kit-input", os.MFD_CLOEXEC)
        os.write(fd, raw)
        where = self.labels.get(id(arr), f"shape {arr.shape}")
        self.shared.append(_Shared(fd, raw, where))
        return (len(self.shared) - 1, data.dtype.str, list(data.shape))

    def changed(self) -> str | None:
        for s in self.shared:
            now = os.pread(s.fd, len(s.original), 0)
            if now != s.original:
                return s.where
        return None

    def close(self) -> None:
        for s in self.shared:
            with contextlib.suppress(OSError):
                os.close(s.fd)
        self.shared.clear()
        self.tokens.clear()


def _label_arrays(args, kwargs) -> dict[int, str]:
    """``id(array) -> "argument 2, shape (6, 3)"`` for arrays in the arguments' containers."""
    labels: dict[int, str] = {}

    def walk(v, where):
        if type(v) is np.ndarray:
            labels.setdefault(id(v), f"{where}, shape {v.shape}")
        elif isinstance(v, list | tuple):
            for i, x in enumerate(v):
                walk(x, f"{where}[{i}]")
        elif isinstance(v, dict):
            for k, x in v.items():
                walk(x, f"{where}[{k!r}]")

    for i, a in enumerate(args):
        walk(a, f"argument {i + 1}")
    for k, a in kwargs.items():
        walk(a, f"argument {k}")
    return labels


# --------------------------------------------------------------------------- #
# judge side: the sandbox of one exercise                                     #
# --------------------------------------------------------------------------- #
class _CpuExceeded(Exception):
    pass


class _WallExceeded(Exception):
    pass


class _SandboxGone(Exception):
    pass


class _Exercise:
    """The sandbox of one exercise (re-spawned if it dies)."""

    def __init__(self, backend: RemoteBackend, exercise: str, plan: reflib.Plan):
        self.backend, self.exercise, self.plan = backend, exercise, plan
        self.child: Child | None = None
        self.watch: calls.ProcessWatch | None = None
        self.upto = 0
        self.spawns = 0
        self.deaths: list[str] = []
        self.seconds = 0.0

    def ensure(self) -> bool:
        """A live sandbox that has run the cells before the current test cell."""
        if self.child is not None:
            return True
        if self.spawns >= 3 or self.backend.time_left() <= 1:
            return False
        self.spawns += 1
        self.child = self.backend.spawn_sandbox(self)
        if self.child is None:
            return False
        first = self.backend.first_student_cell
        if first is not None and self.upto > first:
            # the setup cells first (master code; their libraries may start helper
            # processes), then the outside view's baseline, then the student's cells
            if not self.run(first) or self.child is None:
                return self.child is not None
            if self.watch is not None:
                self.watch = accounting.watch(self.child)
        if self.upto:
            return self.run(self.upto)
        return True

    def cpu(self) -> float:
        return self.watch.cpu() if self.watch is not None else 0.0

    @property
    def chan(self) -> socket.socket:
        """The live sandbox's channel (:class:`ChannelClosed` when there is none)."""
        if self.child is None:
            raise ChannelClosed("the sandbox is not running")
        return self.child.chan

    def died(self, during: str, kill: str | None = None) -> str:
        """Collect why the sandbox ended; returns the sentence for messages.

        ``kill``: the sandbox may still be alive (it broke the protocol or overran a
        limit): stop it first, with this reason, instead of waiting for it to exit.
        """
        child, self.child = self.child, None
        if child is None:
            return "the sandbox is not running"
        if kill is not None:
            child.kill(kill)
        self.observe()
        status = child.wait(10)
        text = child.killed_by_us or describe_exit(status, self.backend.limits)
        self.backend.absorb_output(self, child)
        sentence = f"{text} while {during}"
        self.deaths.append(sentence)
        return sentence

    def observe(self, final: bool = False) -> None:
        if self.watch is not None:
            self.watch.observe(final)
            self.backend.add_observed(self.watch.flags())

    def read(
        self,
        *kinds: type[M],
        cpu_start: float | None = None,
        cpu_limit: float | None = None,
        wall_limit: float = 30.0,
        wall_start: float | None = None,
    ) -> tuple[M, list[bytes]]:
        """The sandbox's next message, one of ``kinds``, waiting while its CPU time and the
        wall guard allow; its audit events are kept.

        Raises :class:`_CpuExceeded` (the judge's CPU verdict), :class:`_WallExceeded`,
        :class:`~autograder.sandbox.wire.MessageError` (another message, or a malformed
        one: the sandbox broke the protocol), or the channel's errors.
        """
        chan = self.chan
        wall_start = time.monotonic() if wall_start is None else wall_start
        polls = 0
        while True:
            left = min(wall_limit - (time.monotonic() - wall_start), self.backend.time_left())
            if left <= 0:
                raise _WallExceeded()
            ready, _, _ = select.select([chan], [], [], min(0.2, left))
            if ready:
                chan.settimeout(max(5.0, min(60.0, self.backend.time_left())))
                message, blobs = receive(chan, *kinds)
                self.backend.add_events(getattr(message, "events", ()))
                return message, blobs
            polls += 1
            if polls % 5 == 1:
                self.observe()
            if (
                cpu_limit is not None
                and cpu_start is not None
                and self.cpu() - cpu_start > cpu_limit + CPU_SLACK
            ):
                raise _CpuExceeded()

    def run(self, upto: int) -> bool:
        """Run the student's cells before cell ``upto``; skip cells that hung or killed it."""
        self.upto = max(self.upto, upto)
        if self.child is None:
            return self.ensure()
        current = None
        limit = self.backend.cell_timeout
        wall = max(60.0, 4 * limit) * load_factor()
        try:
            send(self.chan, RunCells(upto, tuple(sorted(self.backend.bad_cells))))
            cpu_start, wall_start = self.cpu(), time.monotonic()
            while True:
                message, _ = self.read(
                    CellStarted,
                    CellsRan,
                    cpu_start=cpu_start,
                    cpu_limit=limit + 2,
                    wall_limit=wall,
                    wall_start=wall_start,
                )
                if isinstance(message, CellStarted):
                    current = message.index
                    cpu_start, wall_start = self.cpu(), time.monotonic()
                elif isinstance(message, CellsRan):
                    for cell in message.cells:
                        self.backend.student_outputs.setdefault(cell.index, cell)
                        if cell.timeout:
                            self.backend.bad_cells[cell.index] = "it timed out"
                    self.observe(final=True)
                    return True
        except (_CpuExceeded, _WallExceeded) as exc:
            what = (
                f"it used more than {limit:g} s of CPU time"
                if isinstance(exc, _CpuExceeded)
                else f"it did not finish within {wall:g} s of wall-clock time"
            )
            why = self.died(f"running cell {current}", kill=what)
        except (ValueError, KeyError):
            why = self.died(f"running cell {current}", kill=PROTOCOL_BROKEN)
        except (ChannelClosed, OSError):
            why = self.died(f"running cell {current}")
        if current is not None:
            self.backend.bad_cells[current] = why
            self.backend.student_outputs.setdefault(
                current,
                CellRecord(
                    current,
                    error=CellError("SandboxDied", f"this cell ended the grading process: {why}"),
                ),
            )
        return self.ensure()

    def close(self) -> None:
        child, self.child = self.child, None
        if child is None:
            return
        self.observe(final=True)
        with contextlib.suppress(Exception):
            send(child.chan, Goodbye())
            child.chan.settimeout(5)
            receive(child.chan, Goodbye)
        child.kill("closed")
        child.wait(10)
        self.backend.absorb_output(self, child)


# --------------------------------------------------------------------------- #
# judge side: the backend of Report.call                                      #
# --------------------------------------------------------------------------- #
class RemoteBackend:
    """Runs the student's functions in the exercises' sandboxes and judges each call."""

    def __init__(self, job: JudgeJob, plans: dict[str, reflib.Plan]):
        from autograder.sandbox.zygote import Zygote

        self.job = job
        self.plans = plans
        self.limits = job.limits
        self.zygote = Zygote.connect(job.zygote)
        self.deadline = time.monotonic() + self.limits.wall_seconds
        self.cell_timeout = float(job.cell_timeout)
        self.exercises: dict[str, _Exercise] = {}
        self.current: _Exercise | None = None
        self.bad_cells: dict[int, str] = {}
        self.student_outputs: dict[int, CellRecord] = {}
        self.events: dict[str, None] = {}
        self.observed: dict[str, None] = {}
        self.extra_output: list[str] = []
        self.call_seconds = 0.0
        self.n_calls = 0
        self.reports: list = []
        self.functions: set[str] = set()
        self.codes: dict[str, object] = {}  # the sandbox's bytecode summaries (near-copy flag)
        students = [c.index for c in job.student_cells if c.kind == "student"]
        self.first_student_cell = min(students) if students else None

    # -- plumbing --
    def time_left(self) -> float:
        # the submission's wall clock is a guard against hangs: it stretches with the load
        return self.deadline - time.monotonic() + (load_factor() - 1) * self.limits.wall_seconds

    def add_events(self, events: Sequence[str]) -> None:
        for e in events[:50]:
            if len(self.events) < 50:
                self.events.setdefault(_clean(e, 300), None)

    def add_observed(self, flags: list[str]) -> None:
        for f in flags:
            self.observed.setdefault(f, None)

    def absorb_output(self, ex: _Exercise, child) -> None:
        for name, text in (("stdout", child.stdout), ("stderr", child.stderr)):
            text = text.strip()
            if text:
                self.extra_output.append(f"[{ex.exercise}: {name} outside cells]\n{text[:2000]}")

    def plan(self, exercise: str) -> reflib.Plan:
        return self.plans.get(exercise) or reflib.plan(exercise, [])

    def spawn_sandbox(self, ex: _Exercise):
        job = self.job
        course_lib_copy = str(reflib.filtered_course_lib(ex.plan.disabled, cache=job.reflib_cache))
        work = Path(job.scratch) / f"{ex.exercise}-{ex.spawns}"
        shutil.rmtree(work, ignore_errors=True)
        shutil.copytree(job.files, work) if job.files else work.mkdir(parents=True)
        allowed = [
            "/usr/",
            "/lib/",
            "/lib64/",
            "/etc/",
            "/proc/",
            "/sys/",
            "/dev/",
            str(work),
            course_lib_copy,
            sys.prefix,
            sys.base_prefix,
            os.path.realpath(sys.prefix),
            os.path.realpath(sys.base_prefix),
        ]
        limits = self.limits
        child = self.zygote.spawn(
            sandbox_entry,
            {},
            kind="sandbox",
            limits=limits,
            workdir=str(work),
            readable=[course_lib_copy],
            wall=max(1.0, self.time_left()),
            group=f"judge-{os.getpid()}",  # one parent cgroup: the submission's memory
        )
        sandbox_job = SandboxJob(
            cells=job.student_cells,
            disabled=tuple(ex.plan.disabled),
            restore=tuple(reflib.restorable(ex.plan)),  # real code for the usable set only
            exercise=ex.exercise,
            course_lib=course_lib_copy,
            workdir=str(work),
            allowed_read=tuple(allowed),
            cell_timeout=self.cell_timeout,
            output_chars=min(limits.output_bytes, 200_000),
        )
        try:
            send(child.chan, sandbox_job)
            ex.child = child
            ex.watch = accounting.watch(child)
            ex.read(SandboxReady, wall_limit=60)
            if ex.watch is not None:
                ex.watch = accounting.watch(child)  # the baseline: a ready sandbox
        except (ValueError, _WallExceeded):
            ex.child = child
            ex.died("starting", kill="it did not start properly")
            return None
        except (ChannelClosed, OSError):
            ex.child = child
            ex.died("starting")
            return None
        return child

    def use(self, exercise: str) -> _Exercise:
        ex = self.exercises.get(exercise)
        if ex is None:
            ex = self.exercises[exercise] = _Exercise(self, exercise, self.plan(exercise))
        self.current = ex
        return ex

    # -- names the test cells read --
    def resolve(self, names: list[str]) -> dict[str, object]:
        ex = self.current
        if not names or ex is None:
            return {}
        # when the student's code cannot run, every name is a function whose calls fail
        # with the reason ("not run: ..."), so each case says why instead of a NameError
        unavailable: dict[str, object] = {name: StudentFunction(self, name, None) for name in names}
        if not ex.ensure():
            return unavailable
        try:
            send(ex.chan, GetNames(tuple(names)))
            answer, blobs = ex.read(NameValues, wall_limit=60)
        except ValueError:  # a MessageError: not our protocol
            ex.died("reading your variables", kill=PROTOCOL_BROKEN)
            return unavailable
        except _WallExceeded:
            ex.died("reading your variables", kill="it did not answer within 60 s")
            return unavailable
        except (ChannelClosed, OSError):
            ex.died("reading your variables")
            return unavailable
        out: dict[str, object] = {}
        for name in names:
            info = answer.values.get(name, NameInfo("missing"))
            try:
                if info.kind == "value":
                    out[name] = decode(info.value, blobs)
                elif info.kind == "callable":
                    out[name] = StudentFunction(self, name, info)
                    self.functions.add(name)
                    self.codes[name] = info.code
                elif info.kind == "object":
                    out[name] = SandboxObject(_clean(info.what or "object", 200))
                else:
                    out[name] = Unanswered(name)
            except Exception:  # noqa: BLE001  (malformed data from the sandbox)
                out[name] = SandboxObject("a value that could not be read")
        return out

    # -- one call --
    def _remote(
        self, fn: StudentFunction, args, kwargs, substitute, check_inputs: bool, call_timeout: float
    ) -> Verdict:
        """One call in the sandbox, judged: the :class:`Verdict` (raises _SandboxGone)."""
        ex = self.current
        if fn._info is None or ex is None or not ex.ensure():
            why = ex.deaths[-1] if ex and ex.deaths else "the sandbox could not be started"
            raise _SandboxGone(f"not run: your code could not be run ({why})")
        call = _Call(
            share_arrays=check_inputs,
            labels=_label_arrays(args, kwargs) if check_inputs else {},
            names={id(v): str(k) for k, v in (substitute or {}).items()},
        )
        try:
            buf = io.BytesIO()
            try:
                _JudgePickler(buf, call).dump((fn, args, kwargs, substitute))
            except pickle.PicklingError as exc:
                return Verdict("error", _clean(str(exc)))
            request = CallFunction(call_timeout, tuple(len(s.original) for s in call.shared))
            wall = max(30.0, 6 * call_timeout) * load_factor()
            cpu_start, wall_start = ex.cpu(), time.monotonic()
            try:
                send(ex.chan, request, [buf.getvalue()])
                if call.shared:
                    socket.send_fds(ex.chan, [b"F"], [s.fd for s in call.shared])
                reply = None
                while reply is None:  # the call's trusted callables are served until it ends
                    message, blobs = ex.read(
                        CallbackRequest,
                        CallOutcome,
                        cpu_start=cpu_start,
                        cpu_limit=call_timeout,
                        wall_limit=wall,
                        wall_start=wall_start,
                    )
                    if isinstance(message, CallbackRequest):
                        self._serve_callback(ex, call, message, blobs)
                    elif isinstance(message, CallOutcome):
                        reply = message
            except _CpuExceeded:
                ex.died(f"{fn._name} ran", kill=f"it used more than {call_timeout:g} s of CPU time")
                return Verdict("timeout", cpu=call_timeout)
            except _WallExceeded:
                ex.died(f"{fn._name} ran", kill=f"it did not finish within {wall:g} s")
                return Verdict("wall", f"{wall:g} s", cpu=ex.cpu() - cpu_start)
            except ValueError:  # alive, but what it sent is not our protocol (MessageError)
                return Verdict("died", ex.died(f"{fn._name} ran", kill=PROTOCOL_BROKEN))
            except (ChannelClosed, OSError):  # it went away: describe how it ended
                return Verdict("died", ex.died(f"{fn._name} ran"))
            used = max(0.0, ex.cpu() - cpu_start)
            ex.observe(final=True)
            return self._judge_reply(reply, blobs, call, used, call_timeout)
        finally:
            call.close()

    def _judge_reply(
        self, reply: CallOutcome, blobs, call: _Call, used: float, limit: float
    ) -> Verdict:
        outcome = reply.outcome
        stderr = _clean(reply.stderr, 200)
        if outcome == "timeout" or used > limit + CPU_SLACK:
            return Verdict("timeout", cpu=used, note=_clean(reply.note, 1000))
        if outcome == "ok":
            changed = call.changed()
            if changed:
                return Verdict("mutated", changed, cpu=used, stderr=stderr)
            try:
                value = decode(reply.value, blobs)
            except Exception:  # noqa: BLE001  (malformed plain data)
                return Verdict("notplain", "data that could not be read", cpu=used)
            return Verdict("ok", cpu=used, stderr=stderr, value=value)
        if outcome == "disabled":
            what = _clean(reply.what, 300)
            return Verdict("disabled", what, cpu=used, delegated=what, stderr=stderr)
        if outcome in ("notimpl", "notplain", "failure", "error"):
            detail = {"error": reply.describe, "notplain": reply.what}.get(outcome, reply.message)
            return Verdict(outcome, _clean(detail, 3000), cpu=used, stderr=stderr)
        return Verdict(
            "error", f"an unexpected answer from the sandbox ({_clean(str(outcome), 40)})", cpu=used
        )

    def _serve_callback(self, ex: _Exercise, call: _Call, reply: CallbackRequest, blobs) -> None:
        fn, name = call.tokens.get(reply.token, (None, ""))
        try:
            if fn is None:
                raise PermissionError("this reference stage is not available in this call")
            args, kwargs = decode(reply.args, blobs)
            result = fn(*args, **kwargs)
            data = pickle.dumps(result, protocol=pickle.HIGHEST_PROTOCOL)
            send(ex.chan, CallbackResult(), [data])
        except Exception as exc:  # noqa: BLE001  (the student called the reference wrongly)
            text = str(exc).replace("<lambda>()", f"{name}()").replace("<lambda>", name)
            send(ex.chan, CallbackError(type(exc).__name__, text[:2000]))

    def _message(self, exercise: str, report, v: Verdict) -> str:
        limit = report.call_timeout if report is not None else self.cell_timeout
        if v.outcome == "disabled":
            plan = self.current.plan if self.current is not None else self.plan(exercise)
            return call_failure_message(exercise, "disabled", plan.message(v.detail))
        if v.outcome == "failure":
            return v.detail
        return call_failure_message(exercise, v.outcome, v.detail, limit=limit, note=v.note)

    def call(self, report, fn, args, kwargs, *, substitute=None, check_inputs=False):
        """``Report.call`` for a student's function: the judge's verdict, or the value."""
        if report not in self.reports:
            self.reports.append(report)
        if report.elapsed > report.budget:
            raise GradingFailure(
                call_failure_message(report.exercise, "budget", limit=report.budget)
            )
        try:
            v = self._remote(fn, args, kwargs, substitute, check_inputs, report.call_timeout)
        except _SandboxGone as gone:
            raise GradingFailure(str(gone)) from None
        self.n_calls += 1
        report.elapsed += v.cpu
        self.call_seconds += v.cpu
        if self.current is not None:
            self.current.seconds += v.cpu
        if v.stderr:
            report.note_stderr(v.stderr)
        if v.outcome == "ok":
            return v.value
        if v.delegated:
            report.delegated = v.delegated
        raise GradingFailure(self._message(report.exercise, report, v))

    def direct_call(self, fn: StudentFunction, args, kwargs):
        """A test cell called the student's function directly (toy-course style)."""
        try:
            v = self._remote(fn, args, kwargs, None, False, self.cell_timeout)
        except _SandboxGone as gone:
            raise RuntimeError(str(gone)) from None
        self.call_seconds += v.cpu
        self.n_calls += 1
        if v.outcome == "ok":
            return v.value
        if v.outcome == "notplain":
            return SandboxObject(v.detail or "object")
        if v.outcome == "error":
            name = v.detail.split(":", 1)[0]
            cls = getattr(builtins, name, None)
            if not (isinstance(cls, type) and issubclass(cls, Exception)):
                cls = RuntimeError
            raise cls(v.detail.split(":", 1)[-1].strip())
        if v.outcome == "notimpl":
            raise NotImplementedError()
        raise GradingFailure(self._message(fn._name, None, v))


def _zygote_warm() -> None:
    """Called once in the trusted zygote: a warm IPython shell, the index of course_lib and
    the list of what the stub build switches off (each judge needs it for every sandbox's
    ``restore``; computed in each judge, it cost 0.25-0.5 s of CPU per grading). Not run in the
    sandbox zygote."""
    student_side._zygote_warm()
    similarity.prepare_index()
    reflib.stub_build_disabled()


def judge_entry(chan: socket.socket, payload: dict) -> None:
    """Trusted judge main: run the master's setup and test cells against the sandboxes."""
    job, _ = receive(chan, JudgeJob)
    send(chan, judge(job))


def judge(job: JudgeJob) -> JudgeVerdict:
    """Grade one submission (in the trusted judge process). See :func:`judge_entry`."""
    ns: dict = {"__name__": "__main__", "__builtins__": builtins}
    test_cells = job.test_cells
    setup_outputs = {}
    for cell in job.setup_cells:
        setup_outputs[cell.index] = run_trusted_cell(cell.source, ns, f"<setup cell {cell.index}>")
    setup_parsed = [_parsed(c.source, f"<setup cell {c.index}>") for c in job.setup_cells]
    test_parsed = [_parsed(c.source, f"<test cell {c.grade_id}>") for c in test_cells]
    bound: set[str] = set()
    wanted: set[str] = set()
    for parsed in setup_parsed + test_parsed:
        if parsed is not None:
            bound |= parsed.bound
    for parsed in test_parsed:
        if parsed is not None:
            wanted |= parsed.loaded
    student_names = sorted(wanted - bound - set(dir(builtins)))
    warnings_out: list[str] = []
    allow = job.allow or {}  # a master without any allow=[...]: nothing is allowed
    plans = {
        e: reflib.plan(e, allow.get(e, [])) for e in dict.fromkeys(c.exercise for c in test_cells)
    }
    backend = RemoteBackend(job, plans)
    if job.exercises is not None:  # QA grading a subset: the others' test cells are not run
        chosen = set(job.exercises)
        test_cells = tuple(c for c in test_cells if c.exercise in chosen)
    last_of = {}
    for cell in test_cells:
        last_of[cell.exercise] = cell.index
    outputs: dict[int, tuple[dict, ...]] = {}
    cell_seconds: dict[int, tuple[float, float]] = {}
    timing: dict[str, tuple[float, float]] = {}
    for cell in test_cells:
        t0 = time.perf_counter()
        ex = backend.use(cell.exercise)
        ex.run(cell.index)
        inserted = backend.resolve(student_names)
        t1 = time.perf_counter()
        ns.update(inserted)
        before, calls_before = backend.call_seconds, backend.n_calls
        n_reports = len(backend.reports)
        outputs[cell.index] = tuple(
            run_trusted_cell(cell.source, ns, f"<test cell {cell.grade_id}>")
        )
        budgets = [r.budget for r in backend.reports[n_reports:]] or [
            r.budget for r in backend.reports[-1:]
        ]
        spent = round(backend.call_seconds - before, 3)
        if backend.n_calls > calls_before:  # CPU ticks are 10 ms: never "no time" for a call
            spent = max(spent, 0.001)
        cell_seconds[cell.index] = (spent, float(budgets[0]) if budgets else 0.0)
        timing[cell.grade_id] = (round(t1 - t0, 3), round(time.perf_counter() - t1, 3))
        for name, value in inserted.items():
            if ns.get(name) is value:
                del ns[name]
        if last_of[cell.exercise] == cell.index:
            ex.close()
    for ex in backend.exercises.values():
        ex.close()
    sources = [c.source for c in job.student_cells if c.kind == "student"]
    try:
        copies = similarity.near_copies(sources, sorted(backend.functions), codes=backend.codes)
    except Exception as exc:  # noqa: BLE001  (a flag is never worth a failed grading)
        copies = []
        warnings_out.append(f"near-copy check failed: {type(exc).__name__}: {exc}")
    return JudgeVerdict(
        test_outputs=outputs,
        setup_outputs={k: tuple(v) for k, v in setup_outputs.items()},
        student_outputs=dict(backend.student_outputs),
        cell_seconds=cell_seconds,
        exercise_seconds={e: round(x.seconds, 3) for e, x in backend.exercises.items()},
        deaths={e: tuple(x.deaths) for e, x in backend.exercises.items() if x.deaths},
        bad_cells=dict(backend.bad_cells),
        events=tuple(backend.events),
        observed=tuple(backend.observed),
        near_copies=tuple(copies),
        extra_output=tuple(backend.extra_output),
        disabled={e: tuple(p.disabled) for e, p in plans.items()},
        allowed={e: tuple(p.allowed) for e, p in plans.items()},
        warnings=tuple(warnings_out),
        student_names=tuple(student_names),
        timing=timing,
    )


def _parsed(source: str, label: str) -> _MasterCell | None:
    try:
        return _master_cell(source, label)
    except SyntaxError:
        return None
