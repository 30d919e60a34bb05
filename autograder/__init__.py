"""autograder: release, grading and feedback pipeline of the course kit.

Modules, one concept each:

* :mod:`autograder.paths` -- the repository layout (every function takes a root);
* :mod:`autograder.notebooks` -- jupytext sources <-> deterministic ``.ipynb``;
* :mod:`autograder.nbgrader_config` -- the nbgrader configuration (timeouts, limits);
* :mod:`autograder.feedback` -- hide hidden-test code in feedback, keep its output;
* :mod:`autograder.submissions` -- ingest and pre-validate student submissions;
* :mod:`autograder.release` -- build the student release and lectures, sync checks;
* :mod:`autograder.execution` -- run notebooks with nbclient (wall and CPU time); grading form;
* :mod:`autograder.worker` / :mod:`autograder.batch` -- grade submissions (sandboxed), batches;
* :mod:`autograder.report` -- grade rows, CSV, text table, timing report;
* :mod:`autograder.mutants` -- the mutant catalogue and sample submissions;
* :mod:`autograder.qa` -- ``course-kit qa``: the catalogues graded in rounds;
* :mod:`autograder.mainjob` -- ``course-kit main``, the whole job end to end;
* :mod:`autograder.site` -- executed lectures as a static HTML site;
* :mod:`autograder.env` / :mod:`autograder.cli` -- ``course-kit`` command line.

Importing the package has no side effects.
"""
