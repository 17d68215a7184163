#!/bin/bash
# alternate the bench command: new (branch) and old (main), N rounds; logs in /tmp/ab/
N=${1:-3}; mkdir -p /tmp/ab
export OPENBLAS_NUM_THREADS=1
for i in $(seq 1 $N); do
  for side in new old; do
    echo "== $side round $i $(uptime)" 
    if [ $side = old ]; then
      (cd /tmp/wt-master-old && PYTHONPATH=/tmp/wt-master-old GRANWORK_TEMPLATES=/tmp/wt-master-old/lammps_templates /work/wt-master/.venv/bin/granwork bench loop --populations 50 --objectives 1 --versus-batch 200 --repeats 3)
    else
      (cd /work/wt-master && .venv/bin/granwork bench loop --populations 50 --objectives 1 --versus-batch 200 --repeats 3)
    fi | sed -n '/^linear/,$p'
  done
done
