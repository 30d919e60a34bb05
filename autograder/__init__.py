"""autograder: release, grading and feedback pipeline of the course kit.

Modules, one concept each:

* :mod:`autograder.paths` -- the repository layout (every function takes a root);
* :mod:`autograder.notebooks` -- jupytext sources <-> deterministic ``.ipynb``, short cell markers;
* :mod:`autograder.nbview` -- one view of a notebook's cells (kind, grade id, exercise, points);
* :mod:`autograder.nbgrader_config` -- the nbgrader configuration (timeouts, limits);
* :mod:`autograder.release` -- build the student release, lectures and solution notebooks;
* :mod:`autograder.submissions` -- ingest and pre-validate student submissions (folders, LMS zips);
* :mod:`autograder.execution` -- run notebooks with nbclient (wall and CPU time); grading form;
* grading one submission, sandboxed: :mod:`autograder.worker` (the path load -> prepare ->
  run -> score -> feedback), :mod:`autograder.judge` (the trusted judge),
  :mod:`autograder.student_side` (the sandbox's side), :mod:`autograder.calls` (calling a
  student's function), :mod:`autograder.plain` (plain-data exchange),
  :mod:`autograder.reflib` (course_lib with only the allow-list working),
  :mod:`autograder.similarity` (near-copy flag), :mod:`autograder.flags` (suspicious-code flags),
  :mod:`autograder.sandbox`, :mod:`autograder.isolation`, :mod:`autograder.limits`,
  :mod:`autograder.wire` (zygote, namespaces, limits, framing);
* :mod:`autograder.batch` / :mod:`autograder.gradebook` -- batches (pool, Dask), gradebook merge;
* :mod:`autograder.report` / :mod:`autograder.cohort` -- grade rows, CSV, tables, cohort report;
* :mod:`autograder.feedback` / :mod:`autograder.sanitise` -- feedback HTML without hidden tests,
  student text made safe for people (HTML, terminals, CSV);
* :mod:`autograder.mutants` / :mod:`autograder.qa` / :mod:`autograder.opmutate` -- catalogues,
  sample submissions, ``course-kit qa`` in rounds, operator mutants;
* :mod:`autograder.mainjob` -- ``course-kit main``, the whole job end to end;
* :mod:`autograder.site` -- the offline self-study site;
* :mod:`autograder.formgrader` / :mod:`autograder.roster` / :mod:`autograder.student_setup` --
  TAs' formgrader, roster import, students' JupyterLab;
* :mod:`autograder.env` / :mod:`autograder.cli` / :mod:`autograder.kit_commands` -- the
  ``course-kit`` command line.

Importing the package has no side effects.
"""
