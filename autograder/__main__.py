"""``python -m autograder`` is ``course-kit``."""

from autograder.cli import main

raise SystemExit(main())
