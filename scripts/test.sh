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
# Paths that follow round-off (contact's relaxations, their friction history) are
# pinned in tests; numpy's and OpenBLAS's AVX-512 kernels sum in another order than
# their AVX2 ones, so on x86-64 the suite runs at the AVX2 level on every machine
# (docs/contact.md, "Round-off and the CPU").
if grep -qw avx2 /proc/cpuinfo 2>/dev/null; then
    export NPY_DISABLE_CPU_FEATURES="X86_V4 AVX512F AVX512CD AVX512_SKX AVX512_CLX AVX512_CNL AVX512_ICL AVX512_SPR"
    export OPENBLAS_CORETYPE=Haswell
fi
# One worker per core; a test file's tests stay on one worker (its module fixtures run once).
"$PY" -m pytest -n auto --dist loadscope "$@"
