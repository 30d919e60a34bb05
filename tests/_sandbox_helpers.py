"""Run a code string in a fresh sandbox: what tests/test_sandbox.py uses (not grader API)."""

from __future__ import annotations

import shutil
import tempfile
import time
from dataclasses import dataclass

from autograder.sandbox.zygote import (
    ChannelClosed,
    ChildExit,
    ExecCode,
    ExecDone,
    Limits,
    describe_exit,
    receive,
    send,
    zygote,
)


@dataclass
class RunResult:
    status: ChildExit
    result: object
    stdout: str
    stderr: str
    seconds: float
    reason: str


def run_code(
    code: str,
    *,
    limits: Limits = Limits(),  # noqa: B008  (frozen)
    workdir: str | None = None,
    readable: list[str] = (),
    kind: str = "sandbox",
) -> RunResult:
    """Run ``code`` in a fresh sandbox; ``RESULT`` (JSON-able) in its globals is returned."""
    z = zygote()
    own = workdir is None
    tmp = tempfile.mkdtemp(prefix="course-kit-sbx-") if own else workdir
    start = time.monotonic()
    try:
        child = z.spawn(
            "autograder.sandbox.zygote:_exec_entry",
            {},
            kind=kind,
            limits=limits,
            workdir=tmp,
            readable=list(readable),
        )
        result = None
        try:
            send(child.chan, ExecCode(code))
            done, _ = receive(child.chan, ExecDone)
            result = done.result
        except (ChannelClosed, OSError, ValueError):
            pass
        status = child.wait(limits.wall_seconds + 10)
        reason = "ok" if status.exit == 0 and not status.timeout else describe_exit(status, limits)
        return RunResult(
            status, result, child.stdout, child.stderr, time.monotonic() - start, reason
        )
    finally:
        if own:
            shutil.rmtree(tmp, ignore_errors=True)
