#!/usr/bin/env bash
# The kit's two entry points (see README.md):
#   bash scripts/kit.sh main   set up, then run the main job (release, execute, autograde, feedback)
#   bash scripts/kit.sh test   set up, then run lint and the whole test suite
# Set-up is idempotent: a virtual environment in .venv, installed from
# pyproject.toml with the pinned versions of constraints.txt; it is redone
# only when one of those two files changes.
set -euo pipefail
cd "$(dirname "$0")/.."

python_bin=${PYTHON:-}
if [ -z "$python_bin" ]; then
  for candidate in python3.11 python3; do
    if command -v "$candidate" >/dev/null 2>&1; then python_bin=$candidate; break; fi
  done
fi
if ! "$python_bin" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' 2>/dev/null; then
  echo "kit: Python 3.11 is required (found: $("$python_bin" --version 2>&1 || echo none))." >&2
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
      -c constraints.txt -e ".[dev]"
    echo "$want" > .venv/.kit-installed
  fi
  .venv/bin/course-kit check-env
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

case "${1:-}" in
  main)
    setup
    exec .venv/bin/course-kit main
    ;;
  test)
    setup
    .venv/bin/ruff check .
    exec .venv/bin/python -m pytest -n "${KIT_WORKERS:-2}" "${@:2}"
    ;;
  setup)
    setup
    ;;
  *)
    echo "usage: bash scripts/kit.sh {main|test|setup} [pytest args]" >&2
    exit 2
    ;;
esac
