"""Shared pytest fixtures: a seeded ``rng``, small random MDPs, and temporary courses."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")  # tests never open a window

import numpy as np
import pytest

from autograder import release
from autograder.paths import REPO_ROOT, Layout
from course_lib import grading, mdp


def make_random_mdp(S: int = 6, A: int = 3, *, gamma: float = 0.9, seed: int = 0,
                    sparse: bool = False, zero_fraction: float = 0.5) -> mdp.TabularMDP:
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


@pytest.fixture(scope="session")
def course(tmp_path_factory):
    """``course(a)``: a temporary course holding only assignment ``a``, its release built."""
    built: dict[str, Path] = {}

    def get(assignment: str) -> Path:
        if assignment not in built:
            root = tmp_path_factory.mktemp(f"course_{assignment}")
            shutil.copytree(Layout(REPO_ROOT).master(assignment).parent,
                            root / "solutions" / assignment,
                            ignore=shutil.ignore_patterns("__pycache__", "_*.py"))
            release.build_release(assignment, root=root)
            built[assignment] = root
        return built[assignment]

    return get
