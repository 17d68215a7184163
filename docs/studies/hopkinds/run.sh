#!/bin/bash
# usage (from anywhere): run.sh TAG MATERIAL KWARGS SEED...
#   one multistart polish (nand@10, nand@20, the polish command's model; docs/studies/polish_corner/drive.py)
#   of tests/data/MATERIAL.json at a time with the polish_multistart keywords KWARGS (e.g.
#   'hop_kind="split" max_seconds=1000'), a result line each appended to docs/studies/hopkinds/results.txt
cd "$(dirname "$0")/../../.." || exit 1
export OPENBLAS_NUM_THREADS=1
tag=$1; mat=$2; kw=$3; shift 3
for s in "$@"; do
  load=$(cut -d' ' -f1 /proc/loadavg)
  t0=$(date +%s.%N)
  # shellcheck disable=SC2086
  line=$(.venv/bin/python docs/studies/polish_corner/drive.py tests/data/$mat.json $s $kw 2>/dev/null)
  t1=$(date +%s.%N)
  echo "$tag $mat wall=$(python3 -c "print(round($t1-$t0))")s load_before=$load load_after=$(cut -d' ' -f1 /proc/loadavg) $line" >> docs/studies/hopkinds/results.txt
done
