#!/usr/bin/env bash
# The kit's two entry points (see README.md):
#   bash scripts/kit.sh main   set up, then run the main job (build, lectures, sample classes, site)
#   bash scripts/kit.sh qa     set up, then grade the mutant/variant catalogues (course-kit qa)
#   bash scripts/kit.sh test   set up, then run lint, the type check and the whole test suite
#                              (two phases)
# Set-up is idempotent: a virtual environment in .venv (Python 3.11, 3.12 or
# 3.13; 3.11 preferred), the kit installed with its grader, cluster and dev
# extras from pyproject.toml with the pinned versions of constraints.txt; it is
# redone only when one of those two files changes. `test` also provisions the
# system packages its browser and gradebook tests use (Chromium, PostgreSQL)
# when it runs as root with apt-get; elsewhere those tests skip and say why
# (and fail under CI=true).
set -euo pipefail
cd "$(dirname "$0")/.."

python_bin=${PYTHON:-}
if [ -z "$python_bin" ]; then
  for candidate in python3.11 python3.12 python3.13 python3; do
    if command -v "$candidate" >/dev/null 2>&1 && "$candidate" -c \
        'import sys; sys.exit(not (3, 11) <= sys.version_info[:2] <= (3, 13))' 2>/dev/null; then
      python_bin=$candidate; break
    fi
  done
fi
if ! "${python_bin:-python3}" -c \
    'import sys; sys.exit(not (3, 11) <= sys.version_info[:2] <= (3, 13))' 2>/dev/null; then
  echo "kit: Python 3.11, 3.12 or 3.13 is required (found: $("${python_bin:-python3}" --version 2>&1 || echo none))." >&2
  echo "kit: set PYTHON=/path/to/python3.11 and try again." >&2
  exit 2
fi

setup() {
  if [ ! -x .venv/bin/python ]; then
    echo "kit: creating .venv with $("$python_bin" --version)"
    "$python_bin" -m venv .venv
  fi
  local want have
  want=$(cat pyproject.toml constraints.txt | sha256sum | cut -d' ' -f1)
  have=$(cat .venv/.kit-installed 2>/dev/null || true)
  if [ "$want" != "$have" ]; then
    echo "kit: installing the kit and its pinned dependencies into .venv (a few minutes the first time)"
    .venv/bin/python -m pip install --quiet --disable-pip-version-check --upgrade pip
    .venv/bin/python -m pip install --quiet --disable-pip-version-check \
      -c constraints.txt -e ".[dev,grader,cluster,hub]"
    echo "$want" > .venv/.kit-installed
  fi
  .venv/bin/course-kit check-env
}

# System packages of the test suite: Debian's chromium (headless browser checks of the site,
# feedback and JupyterLab) and postgresql (the shared gradebook). Installed only as root with
# apt-get and only when missing; the package lists are refreshed once, on the first miss.
provision() {
  local missing=()
  command -v chromium >/dev/null 2>&1 || missing+=(chromium)
  compgen -G "/usr/lib/postgresql/*/bin/initdb" >/dev/null || missing+=(postgresql)
  [ "${#missing[@]}" -eq 0 ] && return 0
  if [ "$(id -u)" -ne 0 ] || ! command -v apt-get >/dev/null 2>&1; then
    echo "kit: not installed: ${missing[*]} (needs root and apt-get); their tests will skip" >&2
    return 0
  fi
  echo "kit: installing ${missing[*]} from Debian's packages"
  local attempt
  for attempt in 1 2 3 4 5 6 7 8 9 10; do  # another apt may hold the lock for a while
    if DEBIAN_FRONTEND=noninteractive apt-get update -q >/dev/null 2>&1 &&
       DEBIAN_FRONTEND=noninteractive apt-get install -y -q \
         "${missing[@]}" >/dev/null 2>&1; then
      return 0
    fi
    sleep 15
  done
  echo "kit: apt-get install ${missing[*]} failed; their tests will fail under CI=true" >&2
}

# Use the kit's environment for everything below (nbgrader runs tools such as
# `alembic` by name, so they must be on PATH).
export PATH="$PWD/.venv/bin:$PATH"
# One BLAS/OpenMP thread per process: the kit runs one process per core (pytest
# workers, grading workers, notebook kernels), and the course's problems are small,
# so extra BLAS threads only contend for the cores (measured: 4-7x slower scipy fits
# on a loaded 2-core machine). Set the variables yourself to override.
export OPENBLAS_NUM_THREADS="${OPENBLAS_NUM_THREADS:-1}" OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}" \
  MKL_NUM_THREADS="${MKL_NUM_THREADS:-1}"

# pytest's exit code 5 means "no tests collected" (e.g. a -k that selects none of a phase).
pytest_phase() {
  local code=0
  .venv/bin/python -m pytest "$@" || code=$?
  if [ "$code" -eq 5 ]; then code=0; fi
  return "$code"
}

# One line per step of `test` with the seconds since the start (where a slow CI run went).
stamp() { echo "kit: $1 (${SECONDS} s since start)"; }

case "${1:-}" in
  main)
    setup
    exec .venv/bin/course-kit main
    ;;
  qa)
    setup
    exec .venv/bin/course-kit qa "${@:2}"
    ;;
  test)
    setup
    provision
    stamp "set-up done"
    .venv/bin/ruff check .
    .venv/bin/ruff format --check .
    .venv/bin/mypy  # the type check of course_lib and autograder ([tool.mypy] in pyproject.toml)
    stamp "lint and type check done"
    # phase 1: everything that shares the cores politely, on KIT_WORKERS processes;
    # phase 2: the tests that exhaust resources (fork/memory bombs, PostgreSQL, Dask), among
    # themselves only (each bomb is held by its sandbox's limits; the PostgreSQL tests share
    # one worker and one server: xdist_group "postgres")
    status=0
    # --dist loadgroup: tests of one xdist_group (a lecture run checked by two tests) share a worker
    pytest_phase -n "${KIT_WORKERS:-2}" --dist loadgroup -m "not exhaust" "${@:2}" || status=$?
    stamp "phase 1 done"
    pytest_phase -n "${KIT_WORKERS:-2}" --dist loadgroup -m exhaust "${@:2}" || status=$?
    stamp "phase 2 done"
    exit "$status"
    ;;
  setup)
    setup
    ;;
  *)
    echo "usage: bash scripts/kit.sh {main|qa|test|setup} [args]" >&2
    exit 2
    ;;
esac
