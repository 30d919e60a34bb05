"""One sandbox = one cgroup (issue 20, part 3): CPU of reaped children counts, memory is shared.

A sandbox's CPU time is its cgroup's ``usage_usec`` (every process that was ever
in it, reaped by the kernel or not), and its memory limit binds all its processes
together. Where the machine has no cgroups for sandboxes the kit falls back to the
per-process limits and says so (:func:`autograder.sandbox.cgroups.summary`).
"""

from __future__ import annotations

import select

import pytest
from _sandbox_helpers import run_code

from autograder.judge.accounting import SandboxWatch
from autograder.sandbox import cgroups
from autograder.sandbox import zygote as sandbox

HAVE = cgroups.probe()
pytestmark = pytest.mark.skipif(
    sandbox.probe().get("root") != "yes", reason="the sandbox needs root and namespaces"
)

HIDDEN_CPU = """
import os, signal, time
signal.signal(signal.SIGCHLD, signal.SIG_IGN)   # the kernel reaps them: no cutime anywhere
r, w = os.pipe()
for i in range(5):
    if os.fork() == 0:
        os.close(r)
        t = time.process_time()
        while time.process_time() - t < 0.4:
            pass
        os._exit(0)
os.close(w)
os.read(r, 1)                                    # EOF: every child has exited
RESULT = [os.times().children_user + os.times().children_system, time.process_time()]
"""


def test_this_machine_has_what_the_sandbox_uses():
    """The development machine and CI (same kind, root) have all three controllers."""
    text = cgroups.summary()
    assert isinstance(HAVE.get("cpu"), dict), text
    assert isinstance(HAVE.get("memory"), dict), text
    assert isinstance(HAVE.get("pids"), dict), text
    assert "NOT available" not in text
    assert "cgroups per sandbox" in sandbox.isolation_summary()


def test_cpu_of_children_reaped_by_the_kernel_is_counted():
    r = run_code(HIDDEN_CPU)
    assert r.reason == "ok", (r.reason, r.stderr)
    hidden, own = r.result
    assert hidden == 0.0  # invisible to getrusage and to /proc/<pid>/stat's cutime
    assert own < 0.5
    assert r.status.cpu >= 1.9, r.status  # the cgroup: 5 x 0.4 s


def test_the_judge_reads_the_cgroup_while_the_sandbox_runs(tmp_path):
    z = sandbox.zygote()
    child = z.spawn(
        "autograder.sandbox.zygote:_exec_entry", {}, limits=sandbox.Limits(), workdir=str(tmp_path)
    )
    assert child.cgroup and "cpu" in child.cgroup, child.cgroup
    watch = SandboxWatch(child.pid, child.cgroup)
    before = watch.cpu()
    sandbox.send(child.chan, sandbox.ExecCode(HIDDEN_CPU + "\ntime.sleep(2)\n"))
    during = before
    while not select.select([child.chan], [], [], 0.05)[0]:
        during = watch.cpu()  # read from outside while the sandbox lives (it sleeps at the end)
    done, _ = sandbox.receive(child.chan, sandbox.ExecDone)
    status = child.wait(30)
    assert done.result[0] == 0.0
    assert during - before >= 1.9, (before, during)
    assert status.cpu >= during - 0.05


@pytest.mark.exhaust
def test_five_children_of_800_mb_share_one_memory_limit():
    limit = 2 * 2**30
    code = """
import os, signal, time
r, w = os.pipe()
kids = []
for i in range(5):
    pid = os.fork()
    if pid == 0:
        os.close(r)
        try:
            block = bytearray(800 * 2**20)        # touched: 800 MB resident each
            for j in range(0, len(block), 4096):
                block[j] = 1
            os.write(w, b"x")
            time.sleep(20)
        except MemoryError:
            pass
        os._exit(0)
    kids.append(pid)
os.close(w)
got, deadline = b"", time.monotonic() + 60
while len(got) < 5 and time.monotonic() < deadline:
    chunk = os.read(r, 5)
    if not chunk:
        break                                     # every writer is gone
    got += chunk
alive = 0
for pid in kids:
    try:
        os.kill(pid, 0)
        alive += 1
    except ProcessLookupError:
        pass
RESULT = [len(got), alive]
for pid in kids:
    try:
        os.kill(pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
"""
    r = run_code(code, limits=sandbox.Limits(memory_bytes=limit, wall_seconds=120))
    assert r.status.memory_peak is not None, r.status
    assert r.status.memory_peak <= limit + 2**20, r.status  # the whole sandbox: <= 2 GiB
    filled = r.result[0] if r.result else 0
    # at most two 800 MB blocks fit under 2 GiB at once; a child the OOM killer ends after it
    # filled its block frees room for one more (ci9: 3 filled, 3 OOM kills, peak 2 GiB)
    assert filled <= 2 + r.status.oom_kills, (r.result, r.status)
    assert r.status.oom_kills >= 1 or r.result is None, r.status


def test_no_cgroup_is_left_behind(tmp_path):
    run_code("RESULT = 1")
    for info in HAVE.values():
        if isinstance(info, dict):
            import os

            left = [d for d in os.listdir(info["base"]) if d.startswith("sandbox-")]
            assert left == [], left
