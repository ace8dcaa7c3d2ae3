#!/bin/sh
# Install hmpnm and run the main job: paper case S17 coupled to the default
# mechanics backend, contact (the DEM engines' Hertz-Mindlin contact law, solved
# quasi-statically every 25 filling events).  Usage: sh scripts/quickstart.sh [CASE] [OUTDIR]
cd "$(dirname "$0")/.."
. scripts/pyenv.sh
case_id=${1:-S17}
out=${2:-runs/$case_id}
# Editable, as command 2 installs it: numba caches its compiled kernels beside
# the package's sources, and a regular install's cache left in site-packages
# after switching to an editable one would shadow it as a namespace package.
"$PY" -m pip install -q -e .
# -P: find hmpnm through its installation, as a user's own scripts would.
# --overwrite: running this again replaces its own earlier output (never other files).
"$PY" -P -m hmpnm run "$case_id" --out "$out" --overwrite
