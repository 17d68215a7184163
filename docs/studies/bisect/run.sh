#!/bin/bash
# usage: run.sh TREE LABEL SEED [START] [extra args...]
# runs granwork polish from TREE's code (PYTHONPATH+GRANWORK_TEMPLATES), writes /tmp/bisect-res/LABEL_S{SEED}.json
tree=$1; label=$2; seed=$3; start=${4:-/tmp/bisect-res/single_nand_seed1.json}; shift 4
export OPENBLAS_NUM_THREADS=1
out=/tmp/bisect-res/${label}_S${seed}.json
cd "$tree"
l0=$(cut -d' ' -f1 /proc/loadavg)
t0=$(date +%s.%N)
PYTHONPATH=$tree GRANWORK_TEMPLATES=$tree/lammps_templates /work/wt-bisect/.venv/bin/granwork polish "$start" \
  --objectives nand@10,nand@20 --starts 4 --seed $seed --grid 0.1 --max-seconds 1000 --json "$@" > $out.tmp 2> $out.err
rc=$?
t1=$(date +%s.%N)
l1=$(cut -d' ' -f1 /proc/loadavg)
mv $out.tmp $out
python3 - "$out" "$label" "$seed" "$rc" "$t0" "$t1" "$l0" "$l1" <<'PY' >> /tmp/bisect-res/log.txt
import json,sys
f,label,seed,rc,t0,t1,l0,l1=sys.argv[1:]
try:
    d=json.load(open(f))
    md=d["md"]; a=md["after"]; g=md.get("grid",{})
    print(f"{label} S={seed} rc={rc} md_after_F={a['F']:.2f} ({max(o['minimax'] for o in a['objectives'].values()):.4f}) grid_F={g.get('F',float('nan')):.2f} wall={float(t1)-float(t0):.0f}s polish_s={d['seconds']:.0f} md_runs={d['md_runs']} lin={d['linear_runs']} descents={len(d.get('trace',[]))} load={l0}->{l1}")
except Exception as e:
    print(f"{label} S={seed} rc={rc} ERROR {e}")
PY
