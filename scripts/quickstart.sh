#!/bin/sh
# Install hmpnm and run the main job: paper case S17 on the default (spring)
# backend.  Usage: sh scripts/quickstart.sh [CASE] [OUTDIR]
cd "$(dirname "$0")/.."
. scripts/pyenv.sh
case_id=${1:-S17}
out=${2:-runs/$case_id}
"$PY" -m pip install -q .
"$PY" -m hmpnm dimensionless "$case_id" --out "$out/dimensionless.csv"
"$PY" -m hmpnm regime-map --out "$out/regime_map.png"
echo "outputs: $(pwd)/$out"
