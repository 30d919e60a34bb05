"""course_lib: the shared library of the course kit "Reward and Constraint Learning".

Import modules by name and call them module-qualified, e.g.::

    from course_lib import mdp
    V, pi = mdp.value_iteration(P, R, gamma)

Array shapes and names are fixed once in :mod:`course_lib.arrays`.
Importing ``course_lib`` has no side effects (no plotting backend, no
environment registration: see :mod:`course_lib.envs.gym_envs` for that).
"""

__version__ = "0.1.0"
