"""Shared pytest fixtures (a seeded ``rng``, small random MDPs) and the ``exhaust`` marker.

Tests that exhaust the machine's resources (fork and memory bombs, CPU
hogs, installing and running PostgreSQL, a Dask cluster) must not share the
cores with other tests. They are marked ``exhaust``, here by module
(:data:`EXHAUSTING_MODULES`) or with ``@pytest.mark.exhaust``, and
``scripts/kit.sh test`` runs them in a second phase, next to each other only:
``pytest -n 2 -m "not exhaust"``, then ``pytest -n 2 -m exhaust`` (each bomb
is held by its own sandbox's limits; the PostgreSQL tests share one worker).
"""

from __future__ import annotations

import os
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")  # tests never open a window

import numpy as np
import pytest

from course_lib import grading, mdp

#: Test modules whose every test exhausts resources or runs its own cluster or server.
EXHAUSTING_MODULES = frozenset(
    {
        "test_sandbox.py",  # fork bomb, memory bomb, CPU and wall-clock limits
        "test_adversarial.py",  # the attack corpus: fork/memory bombs, output floods, hangs
        "test_postgres.py",  # installs and runs a PostgreSQL server
        "test_dask.py",  # a local Dask cluster of worker processes
    }
)


#: Test modules whose module-scoped fixtures are expensive (a built course, a graded class, the
#: main job on the toy course): their tests share one xdist worker (``--dist loadgroup``), so the
#: fixture is built once instead of once per worker (measured: the determinism audit's gradings
#: 56 s and 54 s on both workers, the toy main job 36 s twice).
SHARED_FIXTURE_MODULES = frozenset(
    {
        "test_adversarial.py",  # the mini course, its secrets and a listening port
        "test_autograder_pipeline.py",
        "test_batch.py",
        "test_corpus_output.py",
        "test_determinism.py",
        "test_distribution.py",  # the wheel and a student venv (they were built on both workers)
        "test_hub.py",  # one real JupyterHub, its ports and its Unix users
        "test_judge.py",
        "test_reuse.py",
    }
)


def pytest_collection_modifyitems(config, items):
    """Mark the tests of :data:`EXHAUSTING_MODULES` ``exhaust``; put the tests of each of
    :data:`SHARED_FIXTURE_MODULES` in one xdist group (unless a test has a group already)."""
    for item in items:
        name = Path(str(item.fspath)).name
        if name in EXHAUSTING_MODULES:
            item.add_marker(pytest.mark.exhaust)
        if name in SHARED_FIXTURE_MODULES and item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(name.removesuffix(".py")))


#: Seconds spent per test module (setup, call and teardown of its tests, on whichever worker),
#: summed on the controller from the reports xdist forwards: where the suite's time goes.
_MODULE_SECONDS: dict[str, float] = {}
SLOWEST_MODULES_SHOWN = 15


def _busy_jiffies() -> tuple[int, int] | None:
    """(busy, total) CPU jiffies of the whole machine since boot (``/proc/stat``), or None."""
    try:
        with open("/proc/stat", encoding="ascii") as fh:
            fields = [int(x) for x in fh.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    idle = fields[3] + (fields[4] if len(fields) > 4 else 0)  # idle + iowait
    return sum(fields) - idle, sum(fields)


_CPU_AT_START = _busy_jiffies()


def pytest_runtest_logreport(report):
    module = report.nodeid.split("::", 1)[0]
    _MODULE_SECONDS[module] = _MODULE_SECONDS.get(module, 0.0) + report.duration


def pytest_terminal_summary(terminalreporter):
    """The test modules that took longest, summed over their tests' phases (a profile of
    the suite in every log; sums over two workers add up to about twice the wall time)."""
    if not _MODULE_SECONDS:
        return
    ranked = sorted(_MODULE_SECONDS.items(), key=lambda kv: -kv[1])
    total = sum(_MODULE_SECONDS.values())
    terminalreporter.section(f"slowest test modules (of {total:.0f} s in all)")
    for module, seconds in ranked[:SLOWEST_MODULES_SHOWN]:
        terminalreporter.write_line(f"{seconds:8.1f} s  {module}")
    now = _busy_jiffies()
    if _CPU_AT_START and now and now[1] > _CPU_AT_START[1]:
        busy = (now[0] - _CPU_AT_START[0]) / (now[1] - _CPU_AT_START[1])
        terminalreporter.write_line(
            f"the machine's {os.cpu_count()} cores were busy {busy:.0%} of the time "
            "(everything running on it, not only this session)"
        )


def make_random_mdp(
    S: int = 6,
    A: int = 3,
    *,
    gamma: float = 0.9,
    seed: int = 0,
    sparse: bool = False,
    zero_fraction: float = 0.5,
) -> mdp.TabularMDP:
    """``grading.random_mdp`` with the argument order of the library tests.

    About ``zero_fraction`` of the transition entries are zero (each row keeps at
    least one); ``sparse=True`` stores ``P`` as a CSR ``(S*A, S)`` matrix.
    """
    return grading.random_mdp(seed, S, A, gamma, density=1.0 - zero_fraction, sparse=sparse)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture
def random_mdp():
    """Factory fixture: ``random_mdp(S, A, gamma=..., seed=..., sparse=...)``."""
    return make_random_mdp


@pytest.fixture(
    params=[(0, 0.0), (1, 0.5), (2, 0.9), (3, 0.99)],
    ids=["gamma=0", "gamma=0.5", "gamma=0.9", "gamma=0.99"],
)
def small_mdp(request) -> mdp.TabularMDP:
    """A seeded random 6-state MDP (one absorbing terminal state) per discount."""
    seed, gamma = request.param
    return grading.random_mdp(seed, gamma=gamma, n_terminal=1)
