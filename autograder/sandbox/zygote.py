"""Run untrusted code in a throw-away Linux sandbox, forked from a warm zygote.

Layout of the processes (see ``docs/grader_security.md``)::

    grading worker ──unix socket──▶ zygote (one per worker process; numpy, scipy,
                                     cvxpy, course_lib ... imported; never runs
                                     student or test code)
                                      └─ fork: keeper (root; wall-clock timer, reaps,
                                          reports the exit status)
                                           └─ fork: child (the sandbox or a trusted judge)

A **sandbox** child, when the machine allows it (``probe()`` says what it
does), lives in new PID, mount and network namespaces (PID 1 of its own PID
namespace: when it exits or is killed every process it started dies with it,
double-forked daemons included), sees a file system made of read-only bind
mounts of the system and Python directories, the generated course_lib copy
and its own writable work directory (a tmpfs root, then ``chroot``), runs as
an unprivileged uid of its own (``100000 + keeper pid``) with
``PR_SET_NO_NEW_PRIVS``, and has resource limits (address space, CPU time,
processes, file size, no core files). Its stdout and stderr go to pipes that
the caller drains and caps. A **trusted** child (the judge) is forked the
same way but without the isolation: it needs the master copy.

What is used where this machine does not allow it is written in
``probe()``'s answer and ``docs/grader_security.md``; nothing here silently
pretends to isolate.

Public API: :class:`Limits`, :func:`probe`, :func:`zygote` (the per-process
zygote), :meth:`Zygote.spawn` -> :class:`Child`, ``_exec_entry`` (the entry
that runs a code string: the tests' ``run_code`` in ``tests/_sandbox_helpers.py``
uses it), and the framing helpers
:func:`send_msg` / :func:`recv_msg`.
"""

from __future__ import annotations

import atexit
import contextlib
import errno
import importlib
import json
import os
import select
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from autograder.sandbox import cgroups
from autograder.sandbox.isolation import (  # re-exported: the keeper's tools
    CLONE_NEWIPC,
    CLONE_NEWNET,
    CLONE_NEWNS,
    CLONE_NEWPID,
    CLONE_NEWUTS,
    PR_SET_NO_NEW_PRIVS,
    PR_SET_PDEATHSIG,
    ROOT_MOUNTPOINT,  # noqa: F401
    _prctl,
    _python_dirs,  # noqa: F401
    _set_limits,
    _unshare,
    build_view,
    isolation_summary,
    probe,
)
from autograder.sandbox.limits import (  # noqa: F401
    ENV_ALLOWED,
    Limits,
    allowed_environment,
    load_factor,
)
from autograder.sandbox.wire import (  # noqa: F401  (re-exported: the framing helpers)
    MAX_MESSAGE,
    ChannelClosed,
    MessageError,
    pack,
    receive,
    recv_msg,
    send,
    send_msg,
    unpack,
)


# --------------------------------------------------------------------------- #
# the messages of the zygote, its keepers and the caller                      #
# --------------------------------------------------------------------------- #
@dataclass(frozen=True)
class ZygoteReady:
    """The zygote's first line on its ready pipe: it listens, with this isolation probe."""

    probe: dict[str, str]


@dataclass(frozen=True)
class Preload:
    """Caller -> zygote: import these modules too (once)."""

    modules: tuple[str, ...]


@dataclass(frozen=True)
class Preloaded:
    """Zygote -> caller: :class:`Preload` done."""


@dataclass(frozen=True)
class SpawnRequest:
    """Caller -> zygote (with four file descriptors): fork a keeper and a child.

    Attributes:
        kind: ``"sandbox"`` (isolated) or ``"trusted"``.
        entry: the child's entry point, ``module:function``.
        limits: the child's resource limits.
        payload: the entry's second argument.
        workdir: the child's working folder (a sandbox's only writable one).
        readable: extra read-only paths of a sandbox.
        wall: the keeper's wall-clock guard, seconds.
        group: the submission's parent cgroup's name, or None.
        cgroup: give a sandbox a cgroup of its own.
    """

    kind: str
    entry: str
    limits: Limits
    payload: dict[str, Any] = field(default_factory=dict)
    workdir: str | None = None
    readable: tuple[str, ...] = ()
    wall: float = 150.0
    group: str | None = None
    cgroup: bool = True


@dataclass(frozen=True)
class Spawned:
    """Zygote -> caller: the keeper's pid."""

    keeper: int


@dataclass(frozen=True)
class KeeperStarted:
    """Keeper -> caller, first line on the status pipe: the child runs.

    Attributes:
        pid: the child's pid.
        uid: a sandbox's own uid (None for a trusted child).
        cgroup: the sandbox's cgroup, ``{"cpu": (path, version), ...}``, or None.
    """

    pid: int
    uid: int | None = None
    cgroup: dict[str, tuple[str, int]] | None = None


@dataclass(frozen=True)
class ChildExit:
    """Keeper -> caller, last line on the status pipe: how the child ended.

    Attributes:
        timeout: stopped at the wall-clock guard.
        seconds: wall-clock seconds it ran.
        cpu: CPU seconds (its cgroup's, every process it ever had, where there is one).
        maxrss: peak resident memory of the child, bytes.
        memory_peak: its cgroup's memory peak, bytes (None: no cgroup).
        oom_kills: processes the kernel's OOM killer ended in its cgroup.
        signal: the signal that ended it, or None.
        exit: its exit code, or None.
        lost: the caller gave up waiting for the keeper's report.
        error: why it could not be run (the keeper failed), or "".
    """

    timeout: bool = False
    seconds: float = 0.0
    cpu: float = 0.0
    maxrss: int = 0
    memory_peak: int | None = None
    oom_kills: int = 0
    signal: int | None = None
    exit: int | None = None
    lost: bool = False
    error: str = ""


# --------------------------------------------------------------------------- #
# the zygote                                                                  #
# --------------------------------------------------------------------------- #
def _zygote_main(path: str, ready_fd: int, preload: list[str]) -> None:
    """Import the libraries once, then fork a keeper+child per request.

    Listens on the unix socket ``path`` (in a root-only folder, invisible in
    sandboxes); every connection may send spawn and preload requests.
    """
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    os.environ.setdefault("MPLBACKEND", "Agg")
    parent = os.getppid()
    try:
        _prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    except OSError:
        pass
    if os.getppid() != parent:
        os._exit(0)
    stub = [p.split("=", 1)[1] for p in preload if p.startswith("--stub=")]
    preload = [p for p in preload if not p.startswith("--")]
    if stub:
        _use_stub_course_lib(stub[0])
    for name in preload:
        try:
            importlib.import_module(name)
        except BaseException:  # noqa: BLE001  (a missing optional library is the child's problem)
            pass
    for name in preload if not stub else [SANDBOX_WARM]:
        warm = getattr(sys.modules.get(name), "_zygote_warm", None)
        if warm is not None:
            try:
                warm()
            except BaseException:  # noqa: BLE001
                pass
    probe()
    if not stub:
        _freeze_heap()
    signal.signal(signal.SIGCHLD, signal.SIG_IGN)  # keepers are reaped automatically
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    listener.bind(path)
    os.chmod(path, 0o600)
    listener.listen(64)
    os.write(ready_fd, pack(ZygoteReady(probe())) + b"\n")
    os.close(ready_fd)
    clients: list[socket.socket] = []
    while True:
        ready, _, _ = select.select([listener, *clients], [], [])
        for sock in ready:
            if sock is listener:
                conn, _ = listener.accept()
                clients.append(conn)
                continue
            try:
                msg, fds, _, _ = socket.recv_fds(sock, 1 << 20, 8)
            except OSError:
                msg, fds = b"", []
            if not msg:
                clients.remove(sock)
                sock.close()
                continue
            try:
                request = unpack(msg, Preload, SpawnRequest)
            except MessageError:  # (only this user's own processes can connect)
                for fd in fds:
                    os.close(fd)
                continue
            if isinstance(request, Preload):
                for name in request.modules:
                    try:
                        importlib.import_module(name)
                    except BaseException:  # noqa: BLE001
                        pass
                if not stub:
                    _freeze_heap()
                sock.send(pack(Preloaded()))
                continue
            assert isinstance(request, SpawnRequest)  # (what unpack admits)
            pid = os.fork()
            if pid == 0:
                listener.close()
                for other in clients:
                    other.close()
                _keeper(request, fds)  # never returns
            for fd in fds:
                os.close(fd)
            sock.send(pack(Spawned(pid)))


def _freeze_heap() -> None:
    """The trusted zygote: move what it has imported into the collector's permanent generation.

    A judge forked from it then never walks those objects in a full collection (about 0.08 s
    of CPU per M5 grading, and the copy-on-write of every page the walk touches). Only the
    trusted zygote: ``gc.get_objects()`` does not list frozen objects, and what student code
    (and the tests' memory scans) sees in a sandbox stays as it was (one forked from the trusted
    zygote, when there is no stub zygote, unfreezes first: :func:`_child`).
    """
    import gc

    gc.collect()
    gc.freeze()


def _use_stub_course_lib(folder: str) -> None:
    """The sandbox zygote: course_lib comes from the stub build (every function raises).

    Before anything imports course_lib: the editable-install finder goes, the
    copy comes first on ``sys.path``. The real course_lib is never read by this
    process, so no sandbox forked from it holds a byte of its code.
    """
    sys.meta_path[:] = [
        f
        for f in sys.meta_path
        if "editable" not in type(f).__name__.lower()
        and "editable" not in getattr(f, "__name__", "").lower()
    ]
    for name in [m for m in sys.modules if m == "course_lib" or m.startswith("course_lib.")]:
        del sys.modules[name]
    sys.path.insert(0, folder)
    importlib.invalidate_caches()
    sys.path_importer_cache.clear()


def _keeper(request: SpawnRequest, fds: list[int]) -> None:
    """Keeper process: set up namespaces, fork the child, enforce the wall clock, report."""
    try:
        signal.signal(signal.SIGCHLD, signal.SIG_DFL)
        os.setsid()
        chan_fd, out_fd, err_fd, status_fd = fds
        limits = request.limits
        kind = request.kind
        isolation = probe() if kind == "sandbox" else {}
        uid = 100000 + os.getpid()
        flags = 0
        if isolation.get("pidns") == "yes":
            flags |= CLONE_NEWPID
        if isolation.get("netns") == "yes":
            flags |= CLONE_NEWNET
        if isolation.get("mountns") == "yes":
            flags |= CLONE_NEWNS | CLONE_NEWIPC | CLONE_NEWUTS
        workdir = request.workdir
        if kind == "sandbox" and isolation.get("root") == "yes" and workdir:
            for base, dirs, files in os.walk(workdir):
                os.chown(base, uid, uid)
                for name in dirs + files:
                    os.lchown(os.path.join(base, name), uid, uid)
            os.chmod(workdir, 0o700)
        cgroup = None
        if kind == "sandbox" and request.cgroup:
            cgroup = cgroups.create(
                f"sandbox-{os.getpid()}",
                limits.memory_bytes,
                limits.processes,
                group=_group_name(request.group),
            )
        if flags:
            _unshare(flags)
        child = os.fork()
        if child == 0:
            _child(request, chan_fd, out_fd, err_fd, status_fd, limits, isolation, uid, cgroup)
        os.close(chan_fd)
        os.close(out_fd)
        os.close(err_fd)
        started = KeeperStarted(
            child,
            uid if kind == "sandbox" else None,
            None if cgroup is None else {r: (p, int(v)) for r, (p, v) in cgroup.describe().items()},
        )
        os.write(status_fd, pack(started) + b"\n")
        timed_out = []
        wall = request.wall

        def _expire(signum, frame):
            # a guard against hangs, stretched by the machine's load when it fires
            # (limits.load_factor): a busy machine never ends a child that computes
            left = wall * load_factor() - (time.monotonic() - start)
            if left > 0.05:
                signal.setitimer(signal.ITIMER_REAL, left)
                return
            timed_out.append(True)
            try:
                os.kill(child, signal.SIGKILL)
            except ProcessLookupError:
                pass
            if cgroup is not None:
                cgroup.kill()

        start = time.monotonic()
        signal.signal(signal.SIGALRM, _expire)
        signal.setitimer(signal.ITIMER_REAL, wall)
        _, wstatus, usage = os.wait4(child, 0)
        signal.setitimer(signal.ITIMER_REAL, 0)
        if flags & CLONE_NEWPID == 0 and kind == "sandbox":
            _kill_all_of(uid if isolation.get("root") == "yes" else None, child)
        cpu = round(usage.ru_utime + usage.ru_stime, 3)
        peak = oom_kills = None
        if cgroup is not None:
            cgroup.kill()
            cgroup_cpu = cgroup.cpu_seconds()
            if cgroup_cpu is not None:  # every process it ever had, reaped or not
                cpu = round(max(cgroup_cpu, cpu), 3)
            peak, oom_kills = cgroup.memory_peak(), cgroup.oom_kills()
            cgroup.remove()
        sig = code = None
        if os.WIFSIGNALED(wstatus):
            sig = os.WTERMSIG(wstatus)
        elif flags & CLONE_NEWPID and os.WEXITSTATUS(wstatus) > 128:
            sig = os.WEXITSTATUS(wstatus) - 128  # reported by the init
        else:
            code = os.WEXITSTATUS(wstatus)
        report = ChildExit(
            timeout=bool(timed_out),
            seconds=round(time.monotonic() - start, 3),
            cpu=cpu,
            maxrss=usage.ru_maxrss * 1024,
            memory_peak=peak,
            oom_kills=oom_kills or 0,
            signal=sig,
            exit=code,
        )
        os.write(status_fd, pack(report) + b"\n")
    except BaseException as exc:  # noqa: BLE001
        try:
            os.write(fds[3], pack(ChildExit(error=repr(exc))) + b"\n")
        except Exception:  # noqa: BLE001
            pass
    os._exit(0)


def _group_name(group) -> str | None:
    """The submission's parent cgroup: a plain name only (it becomes a directory name)."""
    if not isinstance(group, str) or not group:
        return None
    return "".join(c for c in group if c.isalnum() or c in "-_")[:64] or None


def _kill_all_of(uid: int | None, child: int) -> None:
    """Without a PID namespace: kill the child's process group, and every process of ``uid``."""
    try:
        os.killpg(child, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass
    if uid is None:
        return
    pid = os.fork()
    if pid == 0:
        try:
            os.setresuid(uid, uid, uid)
            os.kill(-1, signal.SIGKILL)  # every process of this uid but this one
        except OSError:
            pass
        os._exit(0)
    os.waitpid(pid, 0)


def _become_init() -> None:
    """Split PID 1 of the new PID namespace off as a minimal init.

    The kernel does not deliver default-action signals (SIGXCPU, SIGINT ...)
    to a namespace's init, so student code must not run as PID 1. The init
    reaps every process and exits with the sandboxed process's status
    (``128 + signal`` when it was killed); when it exits, the kernel kills
    everything left in the namespace.
    """
    pid = os.fork()
    if pid == 0:
        return
    for fd in range(0, 1024):
        try:
            os.close(fd)
        except OSError:
            pass
    code = 70
    while True:
        try:
            done, status = os.waitpid(-1, 0)
        except ChildProcessError:
            break
        except InterruptedError:
            continue
        if done == pid:
            code = 128 + os.WTERMSIG(status) if os.WIFSIGNALED(status) else os.WEXITSTATUS(status)
            break
    os._exit(code)


def _child(request, chan_fd, out_fd, err_fd, status_fd, limits, isolation, uid, cgroup=None):
    """The sandbox (or trusted) process: set up its view, drop privileges, run the entry."""
    code = 0
    try:
        if cgroup is not None:  # first, before anything it runs can fork
            cgroup.join()
        os.close(status_fd)
        os.dup2(out_fd, 1)
        os.dup2(err_fd, 2)
        os.close(out_fd)
        os.close(err_fd)
        if request.kind == "sandbox":
            import gc

            gc.unfreeze()  # forked from the trusted zygote (no stub zygote): as if never frozen
            env = allowed_environment(
                {"HOME": request.workdir or "/tmp", "MPLCONFIGDIR": "/tmp", "TMPDIR": "/tmp"}
            )
            os.environ.clear()
            os.environ.update(env)
            with contextlib.suppress(OSError, AttributeError):
                os.sched_setscheduler(0, os.SCHED_BATCH, os.sched_param(0))
            with contextlib.suppress(OSError):
                os.nice(5)
            if isolation.get("mountns") == "yes" and isolation.get("root") == "yes":
                build_view(
                    request.workdir,
                    list(request.readable),
                    limits,
                    uid if isolation.get("root") == "yes" else None,
                )
            elif request.workdir:
                os.chdir(request.workdir)
            if isolation.get("root") == "yes":
                os.setgroups([])
                os.setresgid(uid, uid, uid)
                os.setresuid(uid, uid, uid)
            try:
                _prctl(PR_SET_NO_NEW_PRIVS, 1)
            except OSError:
                pass
            if isolation.get("pidns") != "yes":
                os.setpgid(0, 0)
        elif request.workdir:
            os.chdir(request.workdir)
        _set_limits(
            limits
            if request.kind == "sandbox"
            else Limits(
                wall_seconds=limits.wall_seconds,
                cpu_seconds=10 * limits.cpu_seconds,
                memory_bytes=2 * limits.memory_bytes,
                processes=4096,
                output_bytes=limits.output_bytes,
                file_bytes=8 * limits.file_bytes,
            )
        )
        if request.kind == "sandbox" and isolation.get("pidns") == "yes":
            _become_init()  # returns in the sandboxed process (PID 2)
        module, _, func = request.entry.partition(":")
        entry = getattr(importlib.import_module(module), func)
        chan = socket.socket(fileno=chan_fd)
        entry(chan, dict(request.payload))
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    except BaseException:  # noqa: BLE001
        import traceback

        traceback.print_exc()
        code = 70
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except Exception:  # noqa: BLE001
        pass
    os._exit(code)


# --------------------------------------------------------------------------- #
# the caller's side                                                           #
# --------------------------------------------------------------------------- #
class _Drain(threading.Thread):
    """Read a pipe to its end, keeping the first ``cap`` bytes and counting the rest."""

    def __init__(self, fd: int, cap: int):
        super().__init__(daemon=True)
        self.fd, self.cap = fd, cap
        self.kept = bytearray()
        self.dropped = 0
        self.start()

    def run(self) -> None:
        try:
            while True:
                chunk = os.read(self.fd, 1 << 16)
                if not chunk:
                    break
                room = self.cap - len(self.kept)
                if room > 0:
                    self.kept += chunk[:room]
                self.dropped += max(0, len(chunk) - max(room, 0))
        except OSError:
            pass
        finally:
            os.close(self.fd)

    def text(self) -> str:
        out = self.kept.decode(errors="replace")
        if self.dropped:
            out += f"\n[... {self.dropped} more bytes of output dropped (limit {self.cap} bytes)]"
        return out


@dataclass
class Child:
    """A running sandbox or trusted child.

    Attributes:
        chan: the child's end of the conversation (framed messages).
        pid: the child's pid (in the caller's PID namespace).
    """

    chan: socket.socket
    pid: int
    uid: int | None
    _status_fd: int
    _out: _Drain
    _err: _Drain
    _status: ChildExit | None = None
    _status_buf: bytes = b""
    killed_by_us: str | None = None
    started: float = field(default_factory=time.monotonic)
    #: the sandbox's cgroup as the keeper made it, ``{"cpu": (path, version), ...}`` (or None)
    cgroup: dict[str, tuple[str, int]] | None = None

    def kill(self, why: str = "killed") -> None:
        """SIGKILL the child (with a PID namespace: everything it started, too)."""
        if self.killed_by_us is None:
            self.killed_by_us = why
        try:
            os.kill(self.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass

    def wait(self, timeout: float = 30.0) -> ChildExit:
        """The keeper's report of how the child ended (:class:`ChildExit`)."""
        if self._status is not None:
            return self._status
        deadline = time.monotonic() + timeout
        while self._status is None:
            report = self._next_report(deadline)
            if isinstance(report, ChildExit):
                self._status = report
            elif report == "timeout":
                self.kill("did not exit")
                self._status = ChildExit(timeout=True, signal=9, lost=True)
            elif report == "closed":
                self._status = ChildExit(error="keeper vanished")
        try:
            os.close(self._status_fd)
        except OSError:
            pass
        self._out.join(5)
        self._err.join(5)
        try:
            self.chan.close()
        except OSError:
            pass
        return self._status

    def _next_report(self, deadline: float) -> KeeperStarted | ChildExit | str:
        """The keeper's next line on the status pipe, read back; ``"timeout"`` when none came
        before ``deadline``, ``"closed"`` when the keeper closed the pipe first."""
        while b"\n" not in self._status_buf:
            left = deadline - time.monotonic()
            if left <= 0:
                return "timeout"
            ready, _, _ = select.select([self._status_fd], [], [], min(left, 1.0))
            if ready:
                chunk = os.read(self._status_fd, 4096)
                if not chunk:
                    return "closed"
                self._status_buf += chunk
        line, _, self._status_buf = self._status_buf.partition(b"\n")
        try:
            return unpack(line, KeeperStarted, ChildExit)
        except MessageError as exc:
            return ChildExit(error=f"an unreadable report from the keeper ({exc})")

    @property
    def stdout(self) -> str:
        return self._out.text()

    @property
    def stderr(self) -> str:
        return self._err.text()


def describe_exit(status: ChildExit, limits: Limits | None = None) -> str:
    """A plain sentence for a child's end (for messages and reasons)."""
    if status.timeout:
        wall = f" of {limits.wall_seconds:g} s" if limits else ""
        return f"it was stopped at the wall-clock limit{wall} (an endless loop?)"
    if status.oom_kills:
        mem = f" of {limits.memory_bytes / 2**30:.3g} GiB" if limits else ""
        return (
            f"it used more than its memory limit{mem} (all its processes together) and the "
            "kernel stopped a process"
        )
    if status.signal is not None:
        sig = status.signal
        name = signal.Signals(sig).name if sig in signal.Signals._value2member_map_ else str(sig)
        if sig == signal.SIGXCPU or (
            sig == signal.SIGKILL and limits and status.cpu >= limits.cpu_seconds - 0.5
        ):
            return "it used up its CPU-time limit"
        if sig == signal.SIGXFSZ:
            return "it wrote a file larger than the file-size limit"
        if sig == signal.SIGSEGV:
            return "it crashed (segmentation fault, e.g. through ctypes or a C extension)"
        return f"it was killed by signal {name}"
    if status.exit is not None:
        return f"the Python process exited (exit code {status.exit}, e.g. os._exit or sys.exit)"
    return f"it could not be run ({status.error or 'unknown error'})"


class Zygote:
    """A connection to a warm process that forks sandboxes (see :func:`zygote`).

    ``Zygote(preload)`` starts one (owned by this process); ``Zygote.connect(path)``
    connects to an existing one (the trusted judge does this).
    """

    def __init__(self, preload: Sequence[str] = (), *, _path: str | None = None):
        self._lock = threading.Lock()
        self.preloaded: set[str] = set(preload)
        self.proc = None
        self.sandbox_proc = None
        #: why sandboxes come from the trusted zygote (None: from the stub zygote)
        self.stub_warning: str | None = None
        if _path is None:
            folder = tempfile.mkdtemp(prefix="course-kit-zygote-")
            os.chmod(folder, 0o700)
            _path = os.path.join(folder, "sock")
            stub = None
            try:
                stub = str(_stub_build())
            except Exception as exc:  # noqa: BLE001  (said loudly: sandboxes then hold real code)
                self.stub_warning = f"the stub course_lib could not be built ({exc!r})"
            self.proc, ready = self._start(_path, list(preload))
            if stub is not None:
                self.sandbox_proc, sandbox_ready = self._start(
                    os.path.join(folder, SANDBOX_SOCKET), [f"--stub={stub}", *preload]
                )
                if sandbox_ready() is None:
                    self.sandbox_proc = None
                    self.stub_warning = "the sandbox zygote did not start"
            line = ready()
            if line is None:
                raise RuntimeError("the sandbox zygote did not start")
            self.probe = line.probe
            atexit.register(self.close)
        self.path = _path
        self.owner = os.getpid()
        self.ctl = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        self.ctl.connect(_path)
        self.sandbox_ctl = None
        sandbox_path = os.path.join(os.path.dirname(_path), SANDBOX_SOCKET)
        if os.path.exists(sandbox_path):
            self.sandbox_ctl = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
            self.sandbox_ctl.connect(sandbox_path)
        elif self.stub_warning is None:
            self.stub_warning = "no sandbox zygote next to this one"
        if self.stub_warning is not None:
            print(
                f"course-kit WARNING: sandboxes are forked from the trusted zygote: "
                f"{self.stub_warning}; the real course_lib code is in their memory",
                file=sys.stderr,
            )
        if self.proc is None:
            self.probe = probe()

    @staticmethod
    def _start(path: str, args: list[str]):
        """Start one zygote process; returns it and a function that waits for its ready line."""
        ready_r, ready_w = os.pipe()
        # only an allow-listed environment: the sandboxes are forked from this process, and
        # /proc/self/environ shows the environment it was started with
        env = allowed_environment({"PYTHONHASHSEED": "0"})
        code = (
            "import sys; from autograder.sandbox.zygote import _zygote_main; "
            "_zygote_main(sys.argv[1], int(sys.argv[2]), sys.argv[3:])"
        )
        repo = str(Path(__file__).resolve().parents[2])
        env["PYTHONPATH"] = repo + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        proc = subprocess.Popen(
            [sys.executable, "-c", code, path, str(ready_w), *args],
            pass_fds=[ready_w],
            env=env,
            cwd="/",
            stdin=subprocess.DEVNULL,
        )
        os.close(ready_w)

        def ready() -> ZygoteReady | None:
            with os.fdopen(ready_r, "rb") as fh:
                line = fh.readline()
            return unpack(line, ZygoteReady) if line else None

        return proc, ready

    @classmethod
    def connect(cls, path: str) -> Zygote:
        return cls(_path=path)

    def alive(self) -> bool:
        return (self.proc is None or self.proc.poll() is None) and (
            self.sandbox_proc is None or self.sandbox_proc.poll() is None
        )

    def preload(self, modules: list[str]) -> None:
        """Import more modules in the zygote (once)."""
        todo = [m for m in modules if m not in self.preloaded]
        if not todo:
            return
        with self._lock:
            for ctl in filter(None, (self.ctl, self.sandbox_ctl)):
                ctl.send(pack(Preload(tuple(todo))))
            for ctl in filter(None, (self.ctl, self.sandbox_ctl)):
                unpack(ctl.recv(65536), Preloaded)
            self.preloaded.update(todo)

    def spawn(
        self,
        entry: Callable[[socket.socket, dict], None] | str,
        payload: dict,
        *,
        kind: str = "sandbox",
        limits: Limits = Limits(),  # noqa: B008  (frozen)
        workdir: str | None = None,
        readable: Sequence[str] = (),
        wall: float | None = None,
        group: str | None = None,
    ) -> Child:
        """Fork a child running ``entry(channel, payload)``.

        ``entry`` is a module-level function (the zygote imports it by its
        ``module:qualname`` in the child), or that name as a string.

        ``kind="sandbox"``: isolated (see the module doc), ``workdir`` is its
        only writable folder, ``readable`` extra read-only paths.
        ``kind="trusted"``: same process tree and limits, no isolation.
        ``group``: the submission's name for its sandboxes' common parent cgroup
        (their memory together stays under ``limits.memory_bytes``).
        Sandboxes are forked from the stub zygote (no real course_lib code).
        """
        chan, child_end = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
        out_r, out_w = os.pipe()
        err_r, err_w = os.pipe()
        st_r, st_w = os.pipe()
        request = SpawnRequest(
            kind=kind,
            entry=entry if isinstance(entry, str) else f"{entry.__module__}:{entry.__name__}",
            limits=limits,
            payload=payload,
            workdir=workdir,
            readable=tuple(readable),
            wall=wall if wall is not None else limits.wall_seconds,
            group=group,
        )
        data = pack(request)
        if len(data) > 100_000:
            raise ValueError("spawn request too large (send big payloads over the channel)")
        ctl = self.sandbox_ctl if kind == "sandbox" and self.sandbox_ctl is not None else self.ctl
        with self._lock:
            socket.send_fds(ctl, [data], [child_end.fileno(), out_w, err_w, st_w])
            unpack(ctl.recv(65536), Spawned)
        child_end.close()
        for fd in (out_w, err_w, st_w):
            os.close(fd)
        cap = limits.output_bytes
        out, err = _Drain(out_r, cap), _Drain(err_r, cap)
        child = Child(chan, -1, None, st_r, out, err)
        started = child._next_report(time.monotonic() + 30)
        if isinstance(started, KeeperStarted):
            child.pid, child.uid, child.cgroup = started.pid, started.uid, started.cgroup
        elif isinstance(started, ChildExit):  # the keeper failed before the child ran
            child._status = started
        else:
            child._status = ChildExit(error="no keeper answer")
        return child

    def close(self) -> None:
        if os.getpid() != self.owner:  # a forked copy (pool worker): not ours to stop
            return
        for ctl in filter(None, (self.ctl, self.sandbox_ctl)):
            try:
                ctl.close()
            except OSError:
                pass
        for proc in filter(None, (self.proc, self.sandbox_proc)):
            if proc.poll() is None:
                proc.kill()
                try:
                    proc.wait(5)
                except subprocess.TimeoutExpired:
                    pass
        if self.proc is not None:
            import shutil

            shutil.rmtree(os.path.dirname(self.path), ignore_errors=True)


#: The socket of the sandbox zygote, next to the trusted zygote's ``sock``.
SANDBOX_SOCKET = "sandbox.sock"
#: The module whose ``_zygote_warm`` the sandbox zygote runs (a warm IPython shell only).
SANDBOX_WARM = "autograder.judge.student_side"
#: ``module:function`` that builds the stub course_lib copy for the sandbox zygote.
STUB_BUILDER = "autograder.judge.reflib:stub_build"


def _stub_build():
    module, _, func = STUB_BUILDER.partition(":")
    return getattr(importlib.import_module(module), func)(os.environ.get("COURSE_KIT_REFLIB"))


_ZYGOTES: dict[int, Zygote] = {}
_ZLOCK = threading.Lock()

#: Modules every zygote imports (the kit's setup cells add theirs).
BASE_PRELOAD = [
    "numpy",
    "scipy",
    "scipy.sparse",
    "scipy.special",
    "IPython.core.interactiveshell",
    "course_lib",
    "course_lib.grading",
    "autograder.judge.trusted",
]


def _sweep_dead_zygote_dirs() -> None:
    """Remove socket folders of zygotes that are gone (a pool worker ends without atexit)."""
    import glob
    import shutil

    for folder in glob.glob(os.path.join(tempfile.gettempdir(), "course-kit-zygote-*")):
        try:
            if time.time() - os.stat(folder).st_mtime < 600:  # may be a zygote starting up
                continue
        except OSError:
            continue
        probe_sock = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        try:
            probe_sock.connect(os.path.join(folder, "sock"))
        except OSError:
            shutil.rmtree(folder, ignore_errors=True)
        finally:
            probe_sock.close()


def zygote(preload: Sequence[str] = ()) -> Zygote:
    """The zygote of this process (started on first use, restarted if it died)."""
    with _ZLOCK:
        z = _ZYGOTES.get(os.getpid())
        if z is None or not z.alive():
            _sweep_dead_zygote_dirs()
            z = Zygote([*BASE_PRELOAD, *[m for m in preload if m not in BASE_PRELOAD]])
            _ZYGOTES[os.getpid()] = z
    z.preload(list(preload))
    return z


# --------------------------------------------------------------------------- #
# run a code string in a sandbox (the entry the tests use)                     #
# --------------------------------------------------------------------------- #
@dataclass(frozen=True)
class ExecCode:
    """To :func:`_exec_entry`: the code to run."""

    code: str


@dataclass(frozen=True)
class ExecDone:
    """From :func:`_exec_entry`: the code's ``RESULT`` (JSON data, else its ``repr``)."""

    result: Any = None


def _exec_entry(chan: socket.socket, payload: dict) -> None:
    request, _ = receive(chan, ExecCode)
    namespace = {"__name__": "__main__"}
    exec(compile(request.code, "<sandboxed>", "exec"), namespace)  # noqa: S102
    result = namespace.get("RESULT")
    try:
        send(chan, ExecDone(result))
    except (TypeError, ValueError):
        send(chan, ExecDone(repr(result)))


if __name__ == "__main__":  # pragma: no cover
    print(json.dumps(probe(), indent=2))
    print(isolation_summary())
    _ = errno
