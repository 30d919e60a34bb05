"""The judge's outside view of a sandbox (autograder/judge/calls.py): only the student's sockets.

"seen by the grader: opened N network socket(s)" is shown to instructors as an
accusation, so the kit's own machinery must never produce it. The channel to
the judge is a unix socket that the judge made in its own network namespace,
so it is not in the sandbox's ``/proc/<pid>/net/unix``; it used to be left out
only through the baseline of sockets the tree held when the watch began. A
baseline read while a fresh sandbox's init forks the student's interpreter
and closes its own descriptors had neither (measured: 12 of 2,960 baselines
read during sandbox starts, and the judge reads one such baseline per
sandbox start), and the next look then flagged the channel as "opened 1
network socket(s)" for a submission that did only numpy work. A socket the
student really opens must still be flagged.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import tempfile
import textwrap
import time

import pytest

from autograder.judge import accounting, calls
from autograder.sandbox import zygote as sandbox
from autograder.sandbox.zygote import ExecCode, ExecDone, Limits, receive, send

PROBE = sandbox.probe()
needs_netns = pytest.mark.skipif(
    PROBE.get("netns") != "yes" or PROBE.get("pidns") != "yes",
    reason=f"network and PID namespaces not available: {PROBE}",
)
SOCKET_FLAG = "seen by the grader: opened"


def _holder(code: str, pass_fds: tuple[int, ...] = (), then: str = "") -> subprocess.Popen:
    """A plain process that runs ``code``, says ``ready``, runs ``then`` when a line comes
    on its stdin (and says ``done``), then waits to be killed."""
    body = textwrap.dedent(f"""\
        import sys, time
        {code}
        print("ready", flush=True)
        sys.stdin.readline()
        {then}
        print("done", flush=True)
        time.sleep(60)
        """)
    proc = subprocess.Popen(
        [sys.executable, "-c", body],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        pass_fds=pass_fds,
    )
    assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
    return proc


def _then(proc: subprocess.Popen) -> None:
    assert proc.stdin is not None and proc.stdout is not None
    proc.stdin.write("go\n")
    proc.stdin.flush()
    assert proc.stdout.readline().strip() == "done"


def _stop(proc: subprocess.Popen) -> None:
    proc.kill()
    proc.wait(10)
    for pipe in (proc.stdin, proc.stdout):
        if pipe is not None:
            pipe.close()


def test_unix_sockets_never_count_even_outside_the_baseline():
    """The channel (made by the judge, inherited) and the process's own socket pairs."""
    mine, theirs = socket.socketpair()
    proc = _holder("import socket; pair = socket.socketpair()", pass_fds=(theirs.fileno(),))
    try:
        watch = calls.ProcessWatch(proc.pid)
        assert len(watch.base_sockets) == 3  # the inherited end and the process's own pair
        watch.base_sockets = set()  # what a baseline read at the wrong moment held
        watch.observe()
        watch.observe(final=True)
        assert watch.flags() == []
    finally:
        _stop(proc)
        mine.close()
        theirs.close()


@pytest.mark.parametrize(
    "code",
    [
        "import socket; s = socket.socket()",
        "import socket; s = socket.socket(socket.AF_INET6, socket.SOCK_DGRAM)",
    ],
)
def test_a_network_socket_opened_after_the_baseline_is_flagged(code):
    proc = _holder("import socket; pair = socket.socketpair()", then=code)
    try:
        watch = calls.ProcessWatch(proc.pid)
        watch.observe()
        assert watch.flags() == []
        _then(proc)
        watch.observe()
        assert watch.flags() == ["seen by the grader: opened 1 network socket(s)"]
    finally:
        _stop(proc)


def test_the_table_fallback_knows_the_judges_own_unix_sockets(monkeypatch):
    """Where the kernel does not name a socket's protocol, the unix tables decide: the
    holder's network namespace and the judge's own (where the channel was made)."""
    monkeypatch.setattr(calls, "_protocol", lambda path: None)
    mine, theirs = socket.socketpair()
    proc = _holder("import socket; s = socket.socket()", pass_fds=(theirs.fileno(),))
    real = calls._unix_inodes

    def sandbox_view(pid):  # the holder's table as in a sandbox: the channel is not in it
        table = real(pid)
        if pid == "self" or table is None:
            return table
        return table - {str(os.fstat(theirs.fileno()).st_ino)}

    monkeypatch.setattr(calls, "_unix_inodes", sandbox_view)
    try:
        watch = calls.ProcessWatch(proc.pid)
        watch.base_sockets = set()
        watch.observe()
        assert watch.flags() == ["seen by the grader: opened 1 network socket(s)"]  # the TCP one
    finally:
        _stop(proc)
        mine.close()
        theirs.close()


def test_the_baseline_is_read_until_it_is_steady(monkeypatch):
    """A reading taken while the tree changes (the init has forked, its child is not yet
    listed, its own descriptors are closed) is read again."""
    proc = _holder("import socket; pair = socket.socketpair()")
    real = calls.ProcessWatch.pids
    readings = {"n": 0}

    def first_reading_misses_the_child(self):
        readings["n"] += 1
        return [] if readings["n"] <= 2 else real(self)  # the first reading sees nothing

    monkeypatch.setattr(calls.ProcessWatch, "pids", first_reading_misses_the_child)
    try:
        watch = calls.ProcessWatch(proc.pid)
        assert watch.base == {proc.pid}
        assert len(watch.base_sockets) == 2
        watch.observe(final=True)
        assert watch.flags() == []
    finally:
        _stop(proc)


def _spawn(z, tmp: str):
    return z.spawn(
        "autograder.sandbox.zygote:_exec_entry",
        {},
        kind="sandbox",
        limits=Limits(wall_seconds=30, cpu_seconds=20),
        workdir=tmp,
    )


def _wait_for_busy(child, seconds: float = 20.0) -> None:
    """Until the sandboxed code has printed ``busy`` (its stdout is drained by the caller)."""
    deadline = time.monotonic() + seconds
    while "busy" not in child.stdout:
        assert time.monotonic() < deadline, f"the sandbox did not get busy: {child.stderr}"
        time.sleep(0.02)


#: numpy work only; it says when it is busy, then keeps computing for a while
NUMPY_ONLY = textwrap.dedent("""\
    import time
    import numpy as np
    P = np.full((5, 2, 5), 0.2)
    R = np.arange(10.0).reshape(5, 2)
    V = np.zeros(5)
    print("busy", flush=True)
    end = time.monotonic() + 0.5
    while time.monotonic() < end:
        for _ in range(30):
            V = (R + 0.9 * P @ V).max(axis=1)
    RESULT = float(V.sum())
    """)


@needs_netns
@pytest.mark.slow
def test_a_numpy_only_sandbox_has_no_socket_flag_whenever_the_watch_begins():
    """Watches begun all through a sandbox's start (as the judge's first one is, right
    after the spawn), and one whose baseline missed the channel: no socket flag."""
    z = sandbox.zygote()
    for attempt in range(2):
        with tempfile.TemporaryDirectory(prefix="course-kit-watch-") as tmp:
            child = _spawn(z, tmp)
            watches = []
            start = time.monotonic()
            while time.monotonic() - start < 0.5 and len(watches) < 200:
                w = accounting.watch(child)
                assert w is not None
                watches.append(w)
            send(child.chan, ExecCode(NUMPY_ONLY))
            _wait_for_busy(child)
            missed = accounting.watch(child)
            missed.base_sockets = set()  # the state a racing baseline left
            for w in [*watches, missed]:
                w.observe()
            done, _ = receive(child.chan, ExecDone)
            assert isinstance(done.result, float)
            child.wait(20)
            flags = {f for w in [*watches, missed] for f in w.flags()}
            assert not any(f.startswith(SOCKET_FLAG) for f in flags), (attempt, flags)


@needs_netns
@pytest.mark.slow
def test_a_socket_opened_in_the_sandbox_is_still_flagged():
    code = textwrap.dedent("""\
        import socket, time
        s = socket.socket()
        try:
            s.connect(("192.0.2.1", 80))
        except OSError:
            pass
        print("busy", flush=True)
        time.sleep(1.5)
        RESULT = 1
        """)
    z = sandbox.zygote()
    with tempfile.TemporaryDirectory(prefix="course-kit-watch-") as tmp:
        child = _spawn(z, tmp)
        watch = accounting.watch(child)
        send(child.chan, ExecCode(code))
        _wait_for_busy(child)
        watch.observe()
        receive(child.chan, ExecDone)
        child.wait(20)
    assert watch.flags() == ["seen by the grader: opened 1 network socket(s)"]
