#!/bin/sh
# Install everything the tests need (Debian's YADE and LIGGGHTS included) and
# run the whole suite: ruff, then pytest.  Usage: sh scripts/test.sh [PYTEST ARGS]
cd "$(dirname "$0")/.."
. scripts/pyenv.sh
# The DEM engines: YADE's module (run by Debian's /usr/bin/python3) and LIGGGHTS.
apt_install python3-yade liggghts libliggghts3
"$PY" -m pip install -q -e ".[test,dask,bench]"
"$PY" -m ruff check .
"$PY" -m ruff format --check .
"$PY" -m pytest "$@"
