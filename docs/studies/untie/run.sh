#!/bin/bash
# usage: run.sh TAG MATERIAL SEED... ; one polish at a time, result lines appended to results.txt
cd /work/wt-untie
export OPENBLAS_NUM_THREADS=1
tag=$1; mat=$2; shift 2
for s in "$@"; do
  load=$(uptime | sed 's/.*load average: //')
  t0=$(date +%s.%N)
  .venv/bin/granwork polish tests/data/$mat.json --objectives nand@10,nand@20 --seed $s --untie --json > runs/untie/$tag-$mat-s$s.json 2> runs/untie/$tag-$mat-s$s.err
  t1=$(date +%s.%N)
  .venv/bin/python - "$tag" "$mat" "$s" "$load" "$t0" "$t1" <<'PY' >> runs/untie/results.txt
import json, sys
tag, mat, s, load, t0, t1 = sys.argv[1:]
d = json.load(open(f"runs/untie/{tag}-{mat}-s{s}.json"))
k = d["material"]["stiffness"]
import itertools
print(f"{tag} {mat} seed={s} md_F={d['md']['after']['F']:.2f} md_minimax={d['md']['after']['minimax']:.4f} "
      f"polish_s={d['seconds']:.1f} wall_s={float(t1)-float(t0):.1f} md_runs={d['md_runs']} "
      f"at_hi={sum(v > 9.99 for v in k)} at_lo={sum(v < 1.01 for v in k)} load_before=[{load}]", flush=True)
PY
done
