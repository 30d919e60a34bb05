"""Environments of the course: small domains with arrays in the kit's conventions.

One module per domain; import them by name, e.g. ``from course_lib.envs import mlci_grid``.
"""
