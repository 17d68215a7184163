#!/bin/bash
# usage: quick.sh TREE SEED [extra]: short polish (hops 6, no grid), prints the trace's MD-scored rows
tree=$1; seed=$2; shift 2
export OPENBLAS_NUM_THREADS=1
cd "$tree"
PYTHONPATH=$tree GRANWORK_TEMPLATES=$tree/lammps_templates /work/wt-bisect/.venv/bin/granwork polish /tmp/bisect-res/single_nand_seed1.json \
  --objectives nand@10,nand@20 --starts 4 --seed $seed --hops 6 --rounds 1 --max-seconds 1000 --json "$@" 2>/dev/null | python3 -c "
import json,sys
d=json.load(sys.stdin)
print(' '.join(f\"{t['descent']}:{t['candidate']:.6f}/{t['md']:.6f}\" for t in d['trace'] if t['md'] is not None))"
