#!/bin/bash
# usage: final.sh TAG GRANWORK_BIN "MATERIALS" "SEEDS" [extra polish flags]: seeds 0-4 on both stand-ins, one line each to docs/studies/polish_corner/final.txt
export OPENBLAS_NUM_THREADS=1
tag=$1; bin=$2; mats=$3; seeds=$4; shift 4
for mat in $mats; do for S in $seeds; do
  l0=$(cut -d' ' -f1 /proc/loadavg); t0=$(date +%s.%N)
  $bin polish tests/data/$mat.json --objectives nand@10,nand@20 --seed $S --grid 0.1 --json "$@" > /tmp/pol_$tag.json 2>/tmp/pol_$tag.err
  rc=$?; t1=$(date +%s.%N); l1=$(cut -d' ' -f1 /proc/loadavg)
  python3 -c "
import json,sys
d=json.load(open('/tmp/pol_$tag.json'))
print('$tag', '$mat', $S, 'rc', $rc, 'F', d['md']['after']['F'], 'minimax', round(d['md']['after']['minimax'],4), 'grid', d['md']['grid']['F'], 'seconds', d['seconds'], 'wall', round($t1-$t0,1), 'load', '$l0', '$l1', 'md_runs', d['md_runs'], 'descents', len(d['trace']))
" >> docs/studies/polish_corner/final.txt 2>&1 || echo "$tag $mat $S rc $rc FAILED $(tail -1 /tmp/pol_$tag.err)" >> docs/studies/polish_corner/final.txt
done; done
