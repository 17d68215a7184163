"""Gains and CPU of a random population (bench.speed.random_materials(N, default_rng(SEED))) at the default, omega 10 and 20;
dump to OUT, compare with REF if given (bits)."""
import json, sys, time
import granwork  # noqa
import numpy as np
from granwork.bench import speed as bench
from granwork.system.model import model_for
from granwork.evaluation import evaluate, make_engine
N, seed, out = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
mats = bench.random_materials(N, np.random.default_rng(seed)); eng = make_engine("lammps"); model = model_for("accurate")
evaluate(mats[0], model, [10.0, 20.0], eng)
rows = []
for m in mats:
    c0 = time.process_time(); ev = evaluate(m, model, [10.0, 20.0], eng); cpu = time.process_time() - c0
    rows.append({"gains": {str(w): np.asarray(v).tolist() for w, v in ev.gains.items()} if ev.ok else None, "cpu": cpu,
                 "start": {str(w): v for w, v in (ev.start or {}).items()}})
json.dump(rows, open(out, "w"))
cpu = [r["cpu"] for r in rows]
print(f"N {N} seed {seed}: CPU ms mean {1e3*np.mean(cpu):.1f} median {1e3*np.median(cpu):.1f} max {1e3*np.max(cpu):.0f}")
if len(sys.argv) > 4:
    ref = json.load(open(sys.argv[4]))
    diff = [i for i, (a, b) in enumerate(zip(rows, ref)) if a["gains"] != b["gains"]]
    print("differ:", len(diff), diff[:20])
    for i in diff[:10]:
        print(i, rows[i]["start"], ref[i]["start"])
