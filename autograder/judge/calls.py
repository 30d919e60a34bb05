"""The judge's view of a sandbox from outside: :class:`ProcessWatch`.

The CPU time of the sandbox's process tree (``/proc/<pid>/stat``), the
processes it started and the sockets it holds; nothing here asks the sandbox,
so a student cannot forge the figures. The guard around the call itself (CPU
timer, stderr capture, error descriptions) runs inside the sandbox and in a
student's kernel alike: :mod:`course_lib._call_guard`.
"""

from __future__ import annotations

import os
from collections.abc import Iterator

__all__ = ["ProcessWatch"]


# --------------------------------------------------------------------------- #
# the judge's view of a sandbox, from outside                                 #
# --------------------------------------------------------------------------- #
_TICK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def _stat(pid: int) -> tuple[int, float] | None:
    """(ppid, CPU seconds incl. reaped children) of ``pid`` from /proc, or None."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as fh:
            data = fh.read()
    except OSError:
        return None
    rest = data[data.rfind(b")") + 2 :].split()
    try:
        ppid = int(rest[1])
        ticks = sum(int(x) for x in rest[11:15])  # utime stime cutime cstime
    except (IndexError, ValueError):
        return None
    return ppid, ticks / _TICK


def _children(pid: int) -> list[int]:
    out: list[int] = []
    try:
        tasks = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return out
    for tid in tasks:
        try:
            with open(f"/proc/{pid}/task/{tid}/children") as fh:
                out += [int(x) for x in fh.read().split()]
        except OSError:
            continue
    return out


def _unix_inodes(pid: int | str) -> set[str] | None:
    """Inodes of the unix sockets in ``pid``'s network namespace (/proc/<pid>/net/unix;
    ``"self"``: the judge's own), or None when it cannot be read (the process is gone)."""
    try:
        with open(f"/proc/{pid}/net/unix") as fh:
            next(fh, None)
            return {line.split()[6] for line in fh if len(line.split()) > 6}
    except OSError:
        return None


def _protocol(path: str) -> str | None:
    """The kernel's name for the protocol of the socket at ``path`` (``/proc/<pid>/fd/<n>``):
    ``"UNIX-STREAM"``, ``"UNIX"``, ``"TCP"``, ``"UDPv6"``, ``"NETLINK"`` ... (the socket
    file system's ``system.sockprotoname`` attribute), or None where it cannot be read."""
    try:
        name = os.getxattr(path, "system.sockprotoname")
    except (OSError, AttributeError):
        return None
    return name.rstrip(b"\0").decode("ascii", "replace") or None


class ProcessWatch:
    """The trusted judge's outside view of one sandbox process tree.

    ``root`` is the sandbox's pid as the judge sees it (with a PID namespace,
    its minimal init; the student's interpreter is its child). Nothing here
    asks the sandbox: the figures come from ``/proc`` of the judge's PID
    namespace, so a student cannot forge them.
    """

    def __init__(self, root: int):
        self.root = root
        self.base: set[int] = set()
        self.max_extra = 0
        self.sockets = 0
        self.base_sockets: set[str] = set()
        # the baseline, read until two readings agree: a tree that changes while it is read
        # (a fresh sandbox's init forks the interpreter and closes its own descriptors) can
        # give a reading with neither the new process nor the channel to the judge
        before = (set(self.pids()), self._socket_inodes())
        for _ in range(20):
            now = (set(self.pids()), self._socket_inodes())
            if now == before:
                break
            before = now
        self.base, self.base_sockets = now  # its processes; its channel to the judge

    def pids(self) -> list[int]:
        """Every live process of the tree (breadth first)."""
        seen: list[int] = []
        todo = [self.root]
        while todo and len(seen) < 4096:
            pid = todo.pop(0)
            if pid in seen:
                continue
            seen.append(pid)
            todo += _children(pid)
        return seen

    def cpu(self) -> float:
        """CPU seconds used so far by the whole tree (live processes and their reaped children)."""
        total = 0.0
        for pid in self.pids():
            st = _stat(pid)
            if st is not None:
                total += st[1]
        return total

    def _socket_fds(self) -> Iterator[tuple[int, str, str]]:
        """``(pid, /proc path of the descriptor, inode)`` for every socket the tree holds."""
        for pid in self.pids():
            try:
                fds = os.listdir(f"/proc/{pid}/fd")
            except OSError:
                continue
            for fd in fds:
                path = f"/proc/{pid}/fd/{fd}"
                try:
                    link = os.readlink(path)
                except OSError:
                    continue
                if link.startswith("socket:["):
                    yield pid, path, link[8:-1]

    def _sockets(self) -> int:
        """Network (non-unix) sockets held by the tree, beyond those it started with.

        A unix socket never counts, wherever it was made: libraries' socket pairs, and the
        channel to the judge, which the judge made in its own network namespace (so it is
        not in the sandbox's /proc/<pid>/net/unix) and which is in the baseline only when
        the baseline was read while the tree held it. The protocol comes from the socket
        itself (``system.sockprotoname``); where the kernel does not say, from the unix
        tables of the holder's network namespace and the judge's.
        """
        n = 0
        tables: dict[int | str, set[str] | None] = {}
        for pid, path, inode in self._socket_fds():
            if inode in self.base_sockets:
                continue
            protocol = _protocol(path)
            try:
                same = os.readlink(path) == f"socket:[{inode}]"
            except OSError:
                same = False
            if not same:  # closed (or the descriptor reused) meanwhile: nothing to count
                continue
            if protocol is not None:
                if not protocol.startswith("UNIX"):
                    n += 1
                continue
            for where in (pid, "self"):
                if where not in tables:
                    tables[where] = _unix_inodes(where)
            holder = tables[pid]
            if holder is None:  # the process is gone: it holds nothing now
                continue
            if inode not in holder and inode not in (tables["self"] or ()):
                n += 1
        return n

    def _socket_inodes(self) -> set[str]:
        return {inode for _, _, inode in self._socket_fds()}

    def observe(self, final: bool = False) -> None:
        """Sample the tree: network sockets now; processes beyond the start ones when
        ``final`` (at the end of a call or of a cell: a library's short-lived helper
        program has ended by then, a student's background process has not)."""
        self.sockets = max(self.sockets, self._sockets())
        if final:
            extra = len(set(self.pids()) - self.base)
            self.max_extra = max(self.max_extra, extra)

    def flags(self) -> list[str]:
        out = []
        if self.max_extra:
            out.append(f"seen by the grader: started {self.max_extra} other process(es)")
        if self.sockets > 0:
            out.append(f"seen by the grader: opened {self.sockets} network socket(s)")
        return out
