#!/bin/bash
# usage: batch.sh MATERIAL "SEEDS" [kwargs...]
export OPENBLAS_NUM_THREADS=1
mat=$1; seeds=$2; shift 2
for S in $seeds; do .venv/bin/python docs/studies/polish_corner/drive.py $mat $S "$@" >> docs/studies/polish_corner/log.jsonl; done
