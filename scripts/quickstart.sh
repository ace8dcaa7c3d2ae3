#!/bin/sh
# Install hmpnm and run the main job: paper case S17 coupled to the default
# (spring) mechanics backend.  Usage: sh scripts/quickstart.sh [CASE] [OUTDIR]
cd "$(dirname "$0")/.."
. scripts/pyenv.sh
case_id=${1:-S17}
out=${2:-runs/$case_id}
"$PY" -m pip install -q .
# -P: import the installed package, not the source tree in the current folder.
"$PY" -P -m hmpnm run "$case_id" --backend spring --out "$out"
