#!/bin/bash
# instructions of one master-only run of G generations: (I(3 runs) - I(1 run)) / 2, under cachegrind
# usage: icount.sh new|old [G]
G=${2:-50}
export OPENBLAS_NUM_THREADS=1 PYTHONHASHSEED=0
HERE=$(cd "$(dirname "$0")" && pwd)
if [ "$1" = old ]; then cd /tmp/wt-master-old; export PYTHONPATH=/tmp/wt-master-old GRANWORK_TEMPLATES=/tmp/wt-master-old/lammps_templates; else cd /work/wt-master; fi
c() { valgrind --tool=cachegrind --cache-sim=no --cachegrind-out-file=/dev/null /work/wt-master/.venv/bin/python $HERE/master_only.py $1 $G 2>&1 | awk '/I *refs/ {gsub(",", "", $4); print $4}'; }
a=$(c 1); b=$(c 3)
echo "$1 $G gens: per run $(( (b - a) / 2 )) instructions (1 run total $a, 3 runs $b)"
