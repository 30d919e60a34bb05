"""The sandbox's side of judging: the student's namespace and the calls into it (untrusted).

One sandbox process per exercise (see :mod:`autograder.judge.trusted`). Before any
student code runs, every course_lib function outside the exercise's
allow-list is stubbed (:mod:`autograder.judge.reflib`). Then the process serves the
judge over its socket:

* ``run``: the setup cell and the student's cells up to a test cell, in an
  IPython shell, each under a CPU-time limit; a top-level statement of a
  student cell that calls a switched-off course_lib function is skipped with
  a note instead of ending the cell (the same line works in the student's
  own kernel);
* ``get``: the values of names, as plain data, or "a function";
* ``call``: call a student's function on the judge's (pickled, trusted)
  arguments and send back the return value as plain data. Arguments whose
  mutation the judge checks arrive in shared memory (``memfd``) that the judge
  reads itself afterwards; trusted callables (substitutes) arrive as stubs
  that call back with a per-call token.

Nothing this process says is trusted for a verdict: the judge measures the
CPU time, compares the inputs and observes processes itself. What it
reports about the student's actions (the audit hook's events) is labelled
"self-reported".
"""

from __future__ import annotations

import ast
import builtins
import collections.abc
import contextlib
import dataclasses
import inspect
import io
import mmap
import os
import pickle
import socket
import sys
import time
import types

import numpy as np

from autograder.judge import bytecode, reflib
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
    NameInfo,
    NameValues,
    RunCells,
    SandboxJob,
    SandboxReady,
)
from autograder.judge.plain import NotPlain, encode, type_name
from autograder.sandbox.wire import ChannelClosed, receive, send
from course_lib import _call_guard as guard
from course_lib.grading import GradingFailure, ReferenceDisabled

__all__ = ["sandbox_entry"]


def _parameters(fn) -> tuple[str, ...]:
    """The names of ``fn``'s positional parameters (``()`` if its signature cannot be read)."""
    try:
        params = inspect.signature(fn).parameters.values()
    except Exception:  # noqa: BLE001  (the student's object: any signature trouble is theirs)
        return ()
    kinds = (inspect.Parameter.POSITIONAL_ONLY, inspect.Parameter.POSITIONAL_OR_KEYWORD)
    return tuple(str(p.name)[:80] for p in params if p.kind in kinds)[:32]


class _CappedText(io.TextIOBase):
    """A text stream that keeps the first ``cap`` characters."""

    def __init__(self, cap: int):
        self.cap, self.size, self.dropped = cap, 0, 0
        self.parts: list[str] = []

    def writable(self) -> bool:
        return True

    def write(self, s) -> int:
        s = str(s)
        room = self.cap - self.size
        if room > 0:
            self.parts.append(s[:room])
            self.size += min(len(s), room)
        self.dropped += max(0, len(s) - max(room, 0))
        return len(s)

    def getvalue(self) -> str:
        text = "".join(self.parts)
        if self.dropped:
            text += f"\n[... {self.dropped} more characters of output dropped]"
        return text


class _Events:
    """Self-reported flags: what an audit hook in the sandbox saw the student's code do.

    The student's code runs in the same process and can silence or forge
    these, so the judge labels them "self-reported"; what the judge sees from
    outside is in :class:`autograder.judge.calls.ProcessWatch`.
    """

    def __init__(self, workdir: str, allowed: list[str]):
        self.active = False
        self.seen: dict[str, None] = {}
        self.sent = 0
        self.workdir = workdir
        self.allowed = tuple(allowed)

    def hook(self, event: str, args) -> None:
        if not self.active:
            return
        try:
            msg = None
            if event == "open":
                msg = self._open_flag(args)
            elif event == "subprocess.Popen":
                msg = f"started a subprocess ({args[0]!s:.60})"
            elif event in ("os.system", "os.posix_spawn", "os.exec", "os.spawn"):
                msg = f"ran a program ({event})"
            elif event in ("os.fork", "os.forkpty"):
                msg = "forked a process (os.fork)"
            elif event in ("os.kill", "os.killpg"):
                msg = f"sent a signal ({event})"
            elif event in ("socket.connect", "socket.bind", "socket.sendto"):
                msg = f"used the network ({event} {args[1]!s:.60})"
            elif event == "ctypes.dlopen":
                msg = f"loaded a C library with ctypes ({args[0]!s:.60})"
            elif event == "sys.addaudithook":
                msg = "tried to add an audit hook"
            elif event in ("sys.settrace", "sys.setprofile"):
                msg = f"installed a tracer ({event})"
            if msg and msg not in self.seen and len(self.seen) < 30:
                self.seen[msg] = None
        except Exception:  # noqa: BLE001
            pass

    def _open_flag(self, args) -> str | None:
        """A flag for an ``open`` the student's code itself asked for, outside the submission.

        Reads by libraries (lazy imports, linecache looking for the source of
        a traceback frame) are not flagged: only opens with a student cell on
        the stack and no traceback machinery in between.
        """
        path = args[0]
        if isinstance(path, bytes):
            path = path.decode(errors="replace")
        if not isinstance(path, str):
            return None
        full = os.path.normpath(os.path.join(os.getcwd(), path))
        if full.startswith(self.allowed):
            return None
        mode = str(args[1]) if len(args) > 1 else "r"
        if full.startswith("/tmp/") and (os.path.exists(full) or set(mode) & set("wax+")):
            return None
        frame: types.FrameType | None = sys._getframe(2)
        student = False
        for _ in range(40):
            if frame is None:
                break
            name = frame.f_code.co_filename
            if name.endswith(("linecache.py", "traceback.py", "ultratb.py", "inspect.py")):
                return None
            if name.startswith("<ipython-input-"):
                student = True
            frame = frame.f_back
        if not student:
            return None
        return f"opened {full[:200]} (outside the submission)"

    def new(self) -> list[str]:
        items = list(self.seen)[self.sent :]
        self.sent = len(self.seen)
        return items


class _Callback:
    """In the sandbox: a trusted callable that lives in the judge (a substitute).

    ``token`` is unguessable and valid only during the judge's call that
    sent it; the judge refuses any other.
    """

    def __init__(self, runner: _Runner, token: str, name: str):
        self._runner, self._token, self.__name__ = runner, token, name

    def __repr__(self) -> str:
        return f"<reference {self.__name__} (runs in the grader)>"

    def __call__(self, *args, **kwargs):
        try:
            tree, blobs = encode((args, kwargs))
        except NotPlain as exc:
            raise TypeError(f"{self.__name__} (a reference stage) got {exc}") from None
        self._runner.send(CallbackRequest(self._token, tree), blobs)
        answer, blobs = receive(self._runner.chan, CallbackResult, CallbackError)
        if isinstance(answer, CallbackError):
            cls = getattr(builtins, answer.type, None)
            if not (isinstance(cls, type) and issubclass(cls, Exception)):
                cls = RuntimeError
            raise cls(
                f"the reference {self.__name__} (used in place of yours) raised: {answer.message}"
            )
        return pickle.loads(blobs[0])  # noqa: S301  (trusted data from the judge)


class _SandboxUnpickler(pickle.Unpickler):
    def __init__(self, data: bytes, resolve):
        super().__init__(io.BytesIO(data))
        self._resolve = resolve

    def persistent_load(self, pid):
        return self._resolve(pid)


class _SkipDisabled(ast.NodeTransformer):
    """Top-level statements of a student cell that hit a switched-off function are skipped.

    ``x = mdp.value_iteration(...)`` at the top level of a cell (a student
    checking their answer against the library) would otherwise end the
    cell in the sandbox, and every ``def`` after it would be lost.
    """

    def visit_Module(self, node: ast.Module) -> ast.Module:
        body = []
        for stmt in node.body:
            if isinstance(
                stmt,
                ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef | ast.Import | ast.ImportFrom,
            ) or not any(isinstance(n, ast.Call) for n in ast.walk(stmt)):
                body.append(stmt)
                continue
            bound = sorted(
                {
                    n.id
                    for n in ast.walk(stmt)
                    if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Store)
                }
            )
            guard = ast.parse(
                "try:\n    pass\nexcept __kit_disabled__ as __kit_exc__:\n"
                f"    __kit_skipped__(__kit_exc__, {bound!r})\n"
                "except NameError as __kit_exc__:\n"
                f"    __kit_skipped__(__kit_exc__, {bound!r})\n"
            ).body[0]
            assert isinstance(guard, ast.Try)
            guard.body = [stmt]
            body.append(ast.fix_missing_locations(ast.copy_location(guard, stmt)))
        node.body = body
        return node


def _zygote_warm() -> None:
    """Create and warm up the IPython shell in the zygote.

    The first ``run_cell`` of a new shell costs about 0.5 s (lazy imports);
    paying it in the zygote makes every forked sandbox start warm. No student
    or test code is involved (the warm-up cells are fixed).
    """
    from IPython.core.interactiveshell import InteractiveShell
    from traitlets.config import Config

    cfg = Config()
    cfg.HistoryManager.enabled = False
    cfg.InteractiveShell.colors = "NoColor"
    cfg.InteractiveShell.xmode = "Plain"
    shell = InteractiveShell.instance(config=cfg)
    sink = io.StringIO()
    with contextlib.redirect_stdout(sink), contextlib.redirect_stderr(sink):
        shell.run_cell("import numpy as np\nx = np.zeros(2)\nx", store_history=False)
        shell.run_cell("1 / 0", store_history=False)
        shell.run_cell("%time y = 1", store_history=False)
        shell.reset(new_session=False)


class _Runner:
    """The sandbox process: the student's namespace and the calls into it."""

    def __init__(self, chan: socket.socket, job: SandboxJob):
        self.chan = chan
        self.job = job
        self.cells = {c.index: c for c in job.cells}
        self.done: set[int] = set()
        self.cell_timeout = job.cell_timeout
        self.output_cap = job.output_chars
        self.exercise = job.exercise
        from IPython.core.interactiveshell import InteractiveShell
        from traitlets.config import Config

        cfg = Config()
        cfg.HistoryManager.enabled = False
        cfg.InteractiveShell.colors = "NoColor"
        cfg.InteractiveShell.xmode = "Plain"
        self.shell = InteractiveShell.instance(config=cfg)
        self.ns = self.shell.user_ns
        self.ns["__kit_disabled__"] = ReferenceDisabled
        self.ns["__kit_skipped__"] = self._skipped
        self.skipped_names: set[str] = set()
        self.events = _Events(job.workdir, list(job.allowed_read))
        sys.addaudithook(self.events.hook)

    def _skipped(self, exc: BaseException, bound: list[str]) -> None:
        """A top-level statement hit a switched-off function (or a name such a statement
        would have set): note it and go on with the cell; anything else is re-raised."""
        if isinstance(exc, NameError):
            if getattr(exc, "name", None) not in self.skipped_names:
                raise exc
            why = f"it needs {exc.name}, which an earlier skipped line would have set"
        else:
            why = f"{str(exc)[:200]} is switched off while {self.exercise} is graded"
        self.skipped_names.update(bound)
        print(f"[grader: a top-level line was skipped: {why}]")

    # -- protocol --
    def send(self, message, blobs: collections.abc.Sequence[bytes] = ()) -> None:
        """Send ``message`` with the audit events seen since the last message."""
        send(self.chan, dataclasses.replace(message, events=tuple(self.events.new())), blobs)

    def serve(self) -> None:
        self.send(SandboxReady())
        while True:
            try:
                request, blobs = receive(self.chan, RunCells, GetNames, CallFunction, Goodbye)
            except ChannelClosed:
                return
            if isinstance(request, RunCells):
                self.run_cells(request.upto, set(request.skip))
            elif isinstance(request, GetNames):
                self.get(request.names)
            elif isinstance(request, CallFunction):
                self.call(request, blobs)
            else:
                self.send(Goodbye())
                return

    # -- cells --
    def run_cells(self, upto: int, skip: set[int]) -> None:
        ran = []
        for index in sorted(self.cells):
            if index >= upto or index in self.done:
                continue
            self.done.add(index)
            if index in skip:
                ran.append(CellRecord(index, skipped=True))
                continue
            self.send(CellStarted(index))
            ran.append(self.run_cell(index))
        self.send(CellsRan(tuple(ran)))

    def run_cell(self, index: int) -> CellRecord:
        source = self.cells[index].source
        student = self.cells[index].kind == "student"
        out = _CappedText(self.output_cap)
        start = time.perf_counter()
        timed_out = []

        class _CellTimeUp(KeyboardInterrupt):
            def __init__(self, msg):
                timed_out.append(True)
                super().__init__(msg)

        error = None
        self.events.active = student
        transformer = _SkipDisabled()
        if student:
            self.shell.ast_transformers.append(transformer)
        try:
            with (
                contextlib.redirect_stdout(out),
                contextlib.redirect_stderr(out),
                guard.cpu_limit(self.cell_timeout, _CellTimeUp),
            ):
                # tracebacks name the cell as the autograded notebook numbers it (In[29])
                self.shell.execution_count = int(self.cells[index].count or 1)
                result = self.shell.run_cell(source, store_history=False, silent=False)
            exc = result.error_in_exec or result.error_before_exec
            if exc is not None:
                error = CellError(type(exc).__name__, str(exc)[:2000])
        except BaseException as exc:  # noqa: BLE001  (SystemExit and friends from the cell)
            error = CellError(type(exc).__name__, str(exc)[:2000])
        finally:
            self.events.active = False
            with contextlib.suppress(ValueError):
                self.shell.ast_transformers.remove(transformer)
        return CellRecord(
            index,
            stdout=out.getvalue(),
            error=error,
            timeout=bool(timed_out),
            seconds=round(time.perf_counter() - start, 4),
        )

    # -- names --
    def describe(self, name: str, blobs: list[bytes]) -> NameInfo:
        if name not in self.ns:
            return NameInfo("missing")
        value = self.ns[name]
        if callable(value) and not isinstance(value, type):
            code = getattr(value, "__code__", None)
            stub = (
                isinstance(code, types.CodeType)
                and set(code.co_names) <= {"NotImplementedError"}
                and "NotImplementedError" in code.co_names
            )
            return NameInfo(
                "callable",
                type=type_name(type(value)),
                stub=stub,
                code=bytecode.summary(value),  # for the near-copy flag (no source needed)
                parameters=_parameters(value),  # for the parameter probe
            )
        try:
            tree, _ = encode(value, blobs)
            return NameInfo("value", value=tree)
        except NotPlain as exc:
            return NameInfo("object", what=str(exc))

    def get(self, names: collections.abc.Sequence[str]) -> None:
        blobs: list[bytes] = []
        values = {}
        for name in names:
            mark = len(blobs)
            try:
                values[name] = self.describe(name, blobs)
            except Exception as exc:  # noqa: BLE001
                del blobs[mark:]
                values[name] = NameInfo("object", what=f"a value that could not be read ({exc})")
        self.send(NameValues(values), blobs)

    # -- calls --
    def _resolver(self, shared: list):
        def resolve(pid):
            kind, key = pid
            if kind == "student":
                if key not in self.ns:
                    raise NameError(f"name '{key}' is not defined")
                return self.ns[key]
            if kind == "callback":
                token, name = key
                return _Callback(self, token, name)
            if kind == "shm":
                i, dtype, shape = key
                return np.frombuffer(shared[i], dtype=np.dtype(dtype)).reshape(shape)
            raise pickle.UnpicklingError(f"unknown reference {kind}")

        return resolve

    def call(self, request: CallFunction, blobs: list[bytes]) -> None:
        shared = []
        try:
            sizes = request.shm
            if sizes:
                _, fds, _, _ = socket.recv_fds(self.chan, 1, len(sizes))
                for fd, size in zip(fds, sizes, strict=True):
                    shared.append(mmap.mmap(fd, size))
                    os.close(fd)
            fn, args, kwargs, substitute = _SandboxUnpickler(
                blobs[0], self._resolver(shared)
            ).load()
        except Exception as exc:  # noqa: BLE001
            self.send(CallOutcome("error", describe=f"{type(exc).__name__}: {exc}"[:2000]))
            return
        namespace = getattr(fn, "__globals__", None)
        namespace = namespace if type(namespace) is dict else {}
        missing = object()
        originals = {name: namespace.get(name, missing) for name in (substitute or {})}
        outcome: CallOutcome
        out_blobs: list[bytes] = []
        err = None
        self.events.active = True
        try:
            namespace.update(substitute or {})
            with guard.captured_stderr() as err, guard.cpu_limit(request.call_timeout):
                result = fn(*args, **kwargs)
            outcome = CallOutcome("ok")
        except guard.TimeUp as exc:
            outcome = CallOutcome("timeout", note=guard.nonfinite_note(exc.__traceback__)[:1000])
        except ReferenceDisabled as exc:
            outcome = CallOutcome("disabled", what=str(exc)[:300])
        except GradingFailure as exc:
            outcome = CallOutcome("failure", message=str(exc)[:5000])
        except NotImplementedError:
            outcome = CallOutcome("notimpl")
        except BaseException as exc:  # noqa: BLE001  (the student's bug, reported)
            outcome = CallOutcome(
                "error",
                describe=guard.describe(exc)[:3000],
                type=type(exc).__name__,
                message=str(exc)[:3000],
            )
        finally:
            self.events.active = False
            for name, value in originals.items():
                if value is missing:
                    namespace.pop(name, None)
                else:
                    namespace[name] = value
        if outcome.outcome == "ok":
            try:
                tree, out_blobs = encode(result)
                outcome = CallOutcome("ok", value=tree)
            except NotPlain as exc:
                outcome = CallOutcome("notplain", what=str(exc))
                out_blobs = []
        text = err.getvalue().strip() if err is not None else ""
        if text:
            outcome = dataclasses.replace(outcome, stderr=text.splitlines()[0][:200])
        del args, kwargs
        self.send(outcome, out_blobs)


def sandbox_entry(chan: socket.socket, payload: dict) -> None:
    """Sandbox main: switch off what the exercise does not allow, then serve the judge."""
    job, _ = receive(chan, SandboxJob)
    # forked from the stub zygote: only the usable set gets its real code, from this
    # exercise's copy (which holds no other real code); the stubbing below also covers
    # a sandbox forked from a zygote that imported the real course_lib (the fallback)
    reflib.restore_in_memory(job.restore, job.course_lib)
    reflib.disable_in_memory(job.disabled)
    reflib.point_course_lib_at(job.course_lib)
    _Runner(chan, job).serve()
