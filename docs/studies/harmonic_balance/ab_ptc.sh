#!/bin/bash
# A/B of cases.py, the old checkout (OLD, default /tmp/wt-ptc-old: git worktree add -f /tmp/wt-ptc-old <commit>)
# against this one (NEW, default the current folder: run from the repository root), alternated ROUNDS times;
# then python docs/studies/harmonic_balance/ab_ptc_parse.py OUT
HERE=$(cd "$(dirname "$0")" && pwd)
SETS=${SETS:-published,tune,held,held2,held3,held4,held5,held6,fold9012}
OUT=${OUT:-/tmp/ab_ptc}
mkdir -p $OUT
for r in $(seq 1 ${ROUNDS:-3}); do
  for side in old new; do
    if [ $side = old ]; then dir=${OLD:-/tmp/wt-ptc-old}; else dir=${NEW:-$PWD}; fi
    (cd $dir && OPENBLAS_NUM_THREADS=1 PYTHONPATH=$dir GRANWORK_TEMPLATES=$dir/lammps_templates TRUTHS=$HERE/truths.json \
      ${PYTHON:-python} docs/studies/harmonic_balance/cases.py $SETS > $OUT/$side.$r.txt 2>&1)
    echo "$side $r $(uptime | sed 's/.*load average: //')" >> $OUT/loads.txt
  done
done
