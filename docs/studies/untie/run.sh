#!/bin/bash
# usage (from anywhere): run.sh TAG MATERIAL "POLISH FLAGS" SEED...
#   one `polish tests/data/MATERIAL.json --objectives nand@10,nand@20 --seed SEED FLAGS --json` at a
#   time, a result line each appended to runs/untie/results.txt (the runs of results.txt used the
#   flags "--untie", "--untie --grid 0.1" and "--grid 0.1"; the inclusive-mask and 60-step variants
#   ran with POLISH="python docs/studies/untie/inclusive_mask.py" or
#   POLISH="python docs/studies/untie/steps_variant.py 60" in place of granwork)
cd "$(dirname "$0")/../../.." || exit 1
export OPENBLAS_NUM_THREADS=1
polish=${POLISH:-.venv/bin/granwork}
tag=$1; mat=$2; flags=$3; shift 3
mkdir -p runs/untie
for s in "$@"; do
  load=$(uptime | sed 's/.*load average: //')
  t0=$(date +%s.%N)
  # shellcheck disable=SC2086
  $polish polish tests/data/$mat.json --objectives nand@10,nand@20 --seed $s $flags --json > runs/untie/$tag-$mat-s$s.json 2> runs/untie/$tag-$mat-s$s.err
  t1=$(date +%s.%N)
  .venv/bin/python - "$tag" "$mat" "$s" "$load" "$t0" "$t1" <<'PY' >> runs/untie/results.txt
import json, sys
tag, mat, s, load, t0, t1 = sys.argv[1:]
d = json.load(open(f"runs/untie/{tag}-{mat}-s{s}.json"))
k = d["material"]["stiffness"]
grid = ""
if "grid" in d["md"]:
    grid = (f"grid_rounded_F={d['md']['grid_rounded']['F']:.2f} grid_F={d['md']['grid']['F']:.2f} "
            f"grid_minimax={d['md']['grid']['minimax']:.4f} ")
print(f"{tag} {mat} seed={s} md_F={d['md']['after']['F']:.2f} md_minimax={d['md']['after']['minimax']:.4f} "
      f"polish_s={d['seconds']:.1f} wall_s={float(t1)-float(t0):.1f} md_runs={d['md_runs']} {grid}"
      f"at_hi={sum(v > 9.99 for v in k)} at_lo={sum(v < 1.01 for v in k)} load_before=[{load}]", flush=True)
PY
done
