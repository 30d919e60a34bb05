"""Shared pytest fixtures: a seeded ``rng`` and a factory of small random MDPs."""

from __future__ import annotations

import os

os.environ.setdefault("MPLBACKEND", "Agg")  # tests never open a window

import numpy as np
import pytest
import scipy.sparse as sp

from course_lib import grading, mdp


def make_random_mdp(
    S: int = 6,
    A: int = 3,
    *,
    gamma: float = 0.9,
    seed: int = 0,
    sparse: bool = False,
    zero_fraction: float = 0.5,
) -> mdp.TabularMDP:
    """A random ``TabularMDP`` with some zero transition probabilities.

    About ``zero_fraction`` of the entries of ``P`` are zero (every row keeps at
    least one non-zero); ``R`` is standard normal, ``rho0`` is random.
    ``sparse=True`` stores the same ``P`` as a CSR ``(S*A, S)`` matrix.
    """
    rng = np.random.default_rng(seed)
    P = rng.random((S, A, S))
    P[P < zero_fraction] = 0.0
    P[np.arange(S)[:, None], np.arange(A)[None, :], rng.integers(S, size=(S, A))] += 0.1
    P /= P.sum(axis=2, keepdims=True)
    R = rng.normal(size=(S, A))
    rho0 = rng.random(S)
    rho0 /= rho0.sum()
    if sparse:
        P = sp.csr_matrix(P.reshape(S * A, S))
    return mdp.TabularMDP(P, R, gamma, rho0)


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
