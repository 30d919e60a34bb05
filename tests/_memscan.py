"""Search a live process's memory for byte strings, from outside (root reads /proc/<pid>/mem).

Used by ``tests/test_reference_memory.py`` to show that no switched-off course_lib
function's bytecode or source is anywhere in a sandbox. The needles never enter the
scanned process: the test process reads the sandbox's pages and searches them here.

The search is a numpy prefilter on an 8-byte window of each needle (its most varied
one), tried at all eight alignments, with a look-up table of a 24-bit hash of the
window; candidates are then compared byte for byte. The many small runs of a sandbox's own pages are
searched together, a batch at a time; a match counts only inside one run.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass

import numpy as np

PAGE = 4096
BATCH = 32 << 20  # bytes of memory searched in one numpy pass (small runs read together)
_SKIP = ("[vvar]", "[vsyscall]", "[vvar_vclock]")


@dataclass(frozen=True)
class Hit:
    label: str
    address: int
    region: str
    needle: bytes = b""


def _hash24(v: np.ndarray) -> np.ndarray:
    """A 24-bit hash of each 8-byte window (all its bytes count: a window's first bytes alone,
    ``sel`` of ``self.``, are too common in a Python heap to filter anything)."""
    return ((v * np.uint64(0x9E3779B97F4A7C15)) >> np.uint64(40)).astype(np.intp)


class Needles:
    """A set of byte strings (each at least 8 bytes long) with a label each."""

    def __init__(self, needles: dict[bytes, str]):
        self.items: dict[int, list[tuple[bytes, int, str]]] = {}
        for needle, label in needles.items():
            if len(needle) < 8:
                continue
            best, score = 0, -1
            for o in range(0, len(needle) - 7):
                w = needle[o : o + 8]
                s = len(set(w)) + (0 if w[:3].count(0) else 8)
                if s > score:
                    best, score = o, s
            key = int.from_bytes(needle[best : best + 8], "little")
            self.items.setdefault(key, []).append((needle, best, label))
        self.keys = np.array(sorted(self.items), dtype=np.uint64)
        self.lut = np.zeros(1 << 24, dtype=bool)
        self.lut[_hash24(self.keys)] = True

    def __len__(self) -> int:
        return sum(len(v) for v in self.items.values())

    def find(self, buf: bytes, base: int, region: str) -> list[Hit]:
        return self.find_in(buf, [(0, len(buf), base, region)])

    def find_in(self, buf: bytes, spans: list[tuple[int, int, int, str]]) -> list[Hit]:
        """Every needle that lies wholly inside one of ``spans`` of ``buf``: ``(offset, length,
        address, region)`` each, in order, not overlapping (several runs of memory searched
        in one pass; a match across two of them does not count)."""
        if not len(self.keys) or len(buf) < 8:
            return []
        arr = np.frombuffer(buf, dtype=np.uint8)
        starts = [o for o, _, _, _ in spans]
        hits: list[Hit] = []
        for a in range(8):
            n = (len(arr) - a) // 8
            if n <= 0:
                continue
            v = arr[a : a + 8 * n].view("<u8")
            cand = np.nonzero(self.lut[_hash24(v)])[0]
            if not len(cand):
                continue
            vals = v[cand]
            idx = np.searchsorted(self.keys, vals)
            idx[idx >= len(self.keys)] = 0
            ok = self.keys[idx] == vals
            for p, k in zip(cand[ok], self.keys[idx[ok]], strict=True):
                at = a + 8 * int(p)
                for needle, o, label in self.items[int(k)]:
                    start = at - o
                    if start < 0 or buf[start : start + len(needle)] != needle:
                        continue
                    off, length, address, region = spans[bisect.bisect_right(starts, start) - 1]
                    if start + len(needle) <= off + length:
                        hits.append(Hit(label, address + start - off, region, needle))
        return hits


def regions(pid: int) -> list[tuple[int, int, str, str]]:
    """Readable mappings of ``pid``: ``(start, end, perms, path)``."""
    out = []
    with open(f"/proc/{pid}/maps") as fh:
        for line in fh:
            parts = line.split(maxsplit=5)
            start, end = (int(x, 16) for x in parts[0].split("-"))
            perms = parts[1]
            path = parts[5].strip() if len(parts) > 5 else ""
            if "r" not in perms or path in _SKIP:
                continue
            out.append((start, end, perms, path))
    return out


def present_runs(pid: int, start: int, end: int, exclusive: bool) -> list[tuple[int, int]]:
    """Runs ``(address, length)`` of pages that are in memory (and, with ``exclusive``,
    mapped by this process only: written after the fork from its zygote, or new)."""
    with open(f"/proc/{pid}/pagemap", "rb", buffering=0) as fh:
        fh.seek(start // PAGE * 8)
        data = fh.read((end - start) // PAGE * 8)
    entries = np.frombuffer(data, dtype="<u8")
    mask = ((entries >> np.uint64(63)) & np.uint64(1)).astype(bool)
    if exclusive:
        mask &= ((entries >> np.uint64(56)) & np.uint64(1)).astype(bool)
    if not mask.any():
        return []
    edges = np.diff(np.concatenate(([0], mask.astype(np.int8), [0])))
    starts, stops = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]
    return [(start + s * PAGE, (e - s) * PAGE) for s, e in zip(starts, stops, strict=True)]


def scan(pid: int, needles: Needles, *, exclusive: bool = False) -> tuple[list[Hit], int]:
    """Every occurrence of a needle in ``pid``'s memory; also the bytes read.

    ``exclusive``: only the pages this process alone maps (for a process forked
    from a zygote that was scanned whole). Read-only mappings of shared libraries
    (``.so`` text) are skipped: they hold machine code from files, not Python data.
    """
    hits: list[Hit] = []
    total = 0
    batch: list[bytes] = []  # runs read, searched together once they add up to BATCH bytes
    spans: list[tuple[int, int, int, str]] = []
    size = 0

    def search() -> None:
        nonlocal size
        if batch:
            hits.extend(needles.find_in(b"".join(batch), spans))
        batch.clear()
        spans.clear()
        size = 0

    with open(f"/proc/{pid}/mem", "rb", buffering=0) as mem:
        for start, end, perms, path in regions(pid):
            if "w" not in perms and ".so" in path:
                continue
            try:
                runs = present_runs(pid, start, end, exclusive)
            except OSError:
                continue
            for addr, length in runs:
                for off in range(0, length, 64 << 20):
                    n = min(64 << 20, length - off)
                    overlap = 256  # a needle across two chunks
                    try:
                        mem.seek(addr + off)
                        buf = mem.read(n + (overlap if off + n < length else 0))
                    except OSError:
                        continue
                    total += len(buf)
                    spans.append((size, len(buf), addr + off, path or "[anon]"))
                    batch.append(buf)
                    size += len(buf)
                    if size >= BATCH:
                        search()
        search()
    return sorted(set(hits), key=lambda h: h.address), total
