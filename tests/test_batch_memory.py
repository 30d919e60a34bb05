"""A submission that runs out of memory stops only itself: the batch goes on, nobody else changes.

Its processes together pass the submission's memory limit, so the kernel's OOM
killer ends one of them inside the sandbox's own cgroup (``course-kit/
judge-<pid>/sandbox-<keeper>``, autograder/sandbox/cgroups.py); the grading
process, the zygotes and the judge are outside that cgroup and cannot be
chosen. Graded on a pool of two.
"""

from __future__ import annotations

import shutil
import textwrap
from pathlib import Path

import _batch_helpers as helpers
import pytest

from autograder.batch import executor as batch
from autograder.notebook import notebooks as nbs
from autograder.qa import mutants as mut
from autograder.sandbox import cgroups
from autograder.sandbox.zygote import Limits

pytestmark = [
    pytest.mark.slow,
    pytest.mark.exhaust,  # 2.5 GB on purpose: phase 2, next to the other exhausting tests only
    pytest.mark.skipif(
        not isinstance(cgroups.probe().get("memory"), dict),
        reason=f"no memory cgroup for sandboxes here: {cgroups.probe().get('memory')}",
    ),
]

#: four forked children and the parent each touch 500 MB: 2.5 GB under a 2 GiB limit (each
#: one alone stays under the 2 GiB address-space limit); ``double`` is right only when all
#: five blocks were resident at once and every process came through, so whichever one the
#: kernel stops, it loses its points. Two things make "at once" true. Each child keeps its
#: block (until ci16 the children called ``_touch()`` without keeping what it returned, so
#: each freed its block as soon as it was touched: the five were rarely all resident and all
#: came through in about 1 run in 3, ci13 and ci16). And a barrier: each child reports on
#: ``ready`` once its block is touched, and only after all four have reported (or one has
#: died) does the parent let them go.
HOG = textwrap.dedent("""\
    import os
    import select
    def _touch():
        block = bytearray(500 * 2**20)
        for i in range(0, len(block), 4096):
            block[i] = 1
        return block
    def double(x):
        kids = []
        go_r, go_w = os.pipe()
        ready_r, ready_w = os.pipe()
        for _ in range(4):
            pid = os.fork()
            if pid == 0:
                try:
                    os.close(go_w)
                    os.close(ready_r)
                    block = _touch()  # held (a bare _touch() frees it at once)
                    os.write(ready_w, b"x")
                    os.read(go_r, 1)  # until the parent lets go, or has died
                    del block
                finally:
                    os._exit(0)
            kids.append(pid)
        os.close(go_r)
        os.close(ready_w)
        block = _touch()
        ready, codes = 0, {}
        while ready < 4 and not codes:  # all four blocks touched, or one child gone
            if select.select([ready_r], [], [], 0.1)[0]:
                ready += len(os.read(ready_r, 4))
            for pid in kids:
                done, code = os.waitpid(pid, os.WNOHANG)
                if done:
                    codes[pid] = code
        os.close(go_w)
        for pid in kids:
            if pid not in codes:
                codes[pid] = os.waitpid(pid, 0)[1]
        return 2 * x if ready == 4 and not any(codes.values()) else None
    """)
LIMITS = Limits(memory_bytes=2 * 2**30, wall_seconds=90)


@pytest.fixture(scope="module")
def course(tmp_path_factory) -> tuple[Path, Path]:
    root = helpers.toy_course(tmp_path_factory.mktemp("memory"))
    out = root / "build" / "samples"
    mut.write_samples("toy", out, root)
    reference = out / "folder" / "reference"
    subs = root / "build" / "memory_class"
    for student in ("alice", "bob"):
        shutil.copytree(reference, subs / student)
    shutil.copytree(reference, subs / "mallory")
    path = subs / "mallory" / "toy.ipynb"
    nb = nbs.read_notebook(path)
    for cell in nb.cells:
        if nbs.grade_id(cell) == "double__solution":
            cell.source = HOG
    nbs.write_notebook(nb, path)
    return root, subs


#: on a pool of two, as ``course-kit grade`` runs by default (in process the same cgroups hold:
#: measured once, 4.5 min for both at load 17, so the suite keeps one)
@pytest.mark.parametrize("workers", [2])
def test_a_submission_out_of_memory_stops_only_itself(course, workers):
    root, subs = course
    rows = batch.grade_batch(
        "toy", subs, root=root, workers=workers, rebuild=False, progress=False, limits=LIMITS
    )
    by_id = {r.student_id: r for r in rows}
    assert sorted(by_id) == ["alice", "bob", "mallory"]
    alice, bob, mallory = by_id["alice"], by_id["bob"], by_id["mallory"]
    assert alice.graded and bob.graded and mallory.graded, [(r.student_id, r.reason) for r in rows]
    assert helpers.row_key([alice])[0][1:] == helpers.row_key([bob])[0][1:]  # the same grade
    assert alice.exercises["double"] == 5  # 2 + 3 points, untouched by mallory
    assert mallory.exercises["double"] == 0, mallory.messages
    assert mallory.exercises["count_positive"] == alice.exercises["count_positive"]
