#!/bin/bash
# usage: [MATERIAL=FILE] run.sh TAG CODE_DIR OUT SEEDS... (extra flags in $FLAGS): one `granwork polish` per seed from the
# published seed-1 best, nand@10 and nand@20, --grid 0.1; one line per run (MD F, grid F, chains, load)
# CODE_DIR: this worktree, or an old worktree run with its code by PYTHONPATH and GRANWORK_TEMPLATES
tag=$1; code=$2; out=$3; shift 3
export OPENBLAS_NUM_THREADS=1
for s in "$@"; do
  l0=$(cut -d' ' -f1 /proc/loadavg); t0=$(date +%s)
  (cd "$code" && PYTHONPATH="$code" GRANWORK_TEMPLATES="$code/lammps_templates" /work/wt-polish/.venv/bin/granwork polish \
     "${MATERIAL:-tests/data/single_nand_seed1.json}" --objectives nand@10,nand@20 --seed "$s" --grid 0.1 $FLAGS --json) > /tmp/pg/$tag.$s.json 2>/tmp/pg/$tag.$s.err
  rc=$?; t1=$(date +%s); l1=$(cut -d' ' -f1 /proc/loadavg)
  /work/wt-polish/.venv/bin/python - "$tag" "$s" "$rc" "$((t1-t0))" "$l0" "$l1" "$FLAGS" >> "$out" <<'PY'
import json, sys
tag, s, rc, wall, l0, l1, flags = sys.argv[1:]
try:
    d = json.load(open(f"/tmp/pg/{tag}.{s}.json"))
except Exception as e:
    print(f"{tag} S={s} rc={rc} FAILED {e}"); sys.exit()
md, g = d["md"]["after"], d["md"]["grid"]
ch = d.get("chains") or []
print(f"{tag} S={s} rc={rc} F={md['F']:.2f} ({md['minimax']:.4f}) grid_F={g['F']:.2f} wall={wall}s polish_s={d['seconds']:.0f} "
      f"md_runs={d['md_runs']} descents={len(d['trace'])} chains=" + ",".join(f"{c['descents']}:{c['best_F']:.2f}" for c in ch)
      + f" load={l0}->{l1} flags='{flags}'")
PY
done
