"""The errors of building a course: one module both the release build and the authoring
table import, so neither needs the other for its exception types."""

from __future__ import annotations


class SyncError(RuntimeError):
    """A generated, committed file differs from what its source gives."""


class ReleaseError(RuntimeError):
    """The master copy is malformed or nbgrader could not generate the release."""


class StaleRelease(ReleaseError):
    """The built release is missing or older than its master copy, files or committed copy."""


__all__ = ["ReleaseError", "StaleRelease", "SyncError"]
