#!/bin/bash
# re-score LABEL_S*.json continuous designs with main's MD default: granwork evaluate --omegas 10 20
export OPENBLAS_NUM_THREADS=1
cd /work/wt-bisect
for f in /tmp/bisect-res/$1_S*.json; do
  case $f in *_mat.json) continue;; esac
  python3 -c "import json,sys; d=json.load(open('$f')); json.dump(d['material'], open('/tmp/bisect-res/tmp_mat.json','w'))"
  .venv/bin/granwork evaluate /tmp/bisect-res/tmp_mat.json --omegas 10 20 --json | python3 -c "
import json,sys
t={'00':1,'01':1,'10':1,'11':0}
F=[];W=[]
for line in sys.stdin:
    d=json.loads(line); g=d['gains']
    F.append(max(abs(t[c]-round(g[c],2)) for c in t)); W.append(max(abs(t[c]-g[c]) for c in t))
d=json.load(open('$f'))
print('$(basename $f)', 'own MD F', d['md']['after']['F'], round(d['md']['after']['minimax'],4), '| main MD F', round(max(F),2), round(max(W),4))"
done
