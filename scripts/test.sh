#!/bin/sh
# Install everything the tests need (Debian's YADE and LIGGGHTS included) and
# run the whole suite: ruff, then pytest.  Usage: sh scripts/test.sh [PYTEST ARGS]
cd "$(dirname "$0")/.."
. scripts/pyenv.sh
# The DEM engines: YADE's module (run by Debian's /usr/bin/python3) and LIGGGHTS;
# SuiteSparse, a C compiler and Python's headers to build scikit-sparse's CHOLMOD
# (the contact backend's factorizations; it has no wheel for this platform).
apt_install python3-yade liggghts libliggghts3 libsuitesparse-dev gcc python3-dev
"$PY" -m pip install -q -e ".[test,dask,bench,cholmod,docs]"
"$PY" -m ruff check .
"$PY" -m ruff format --check .
# lint-imports (import-linter's command) through $PY, whichever environment that is.
"$PY" -c 'import sys; from importlinter.cli import lint_imports_command as c; sys.argv[0] = "lint-imports"; c()'
# One worker per core; a test file's tests stay on one worker (its module fixtures run once).
"$PY" -m pytest -n auto --dist loadscope "$@"
