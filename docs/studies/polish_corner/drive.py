"""Run one multistart polish (nand@10, nand@20) and print a one-line JSON summary.
usage: drive.py MATERIAL SEED [key=value ...]   (extra kwargs for polish_multistart, python literals)"""
import ast, json, os, sys, time
sys.argv.pop(0)
path, seed = sys.argv[0], int(sys.argv[1])
kw = {}
for a in sys.argv[2:]:
    k, v = a.split("=", 1)
    kw[k] = ast.literal_eval(v)
from granwork.system.material import load_materials
from granwork.measure.objectives import parse_objectives
from granwork.commands.common import model_from_args
from granwork import cli
from granwork.design.multistart import polish_multistart
import numpy as np
if path.startswith("rng:"):
    base, _ = load_materials("tests/data/single_nand_seed1.json")
    r = np.random.default_rng(int(path[4:]))
    m = base[0].with_(stiffness=[float(v) for v in np.round(r.uniform(1, 10, base[0].n), 1)])
else:
    m = load_materials(path)[0][0]
# the CLI's model: parse the polish command's defaults
parser = cli.build_parser() if hasattr(cli, "build_parser") else None
args = parser.parse_args(["polish", "tests/data/single_nand_seed1.json"])
model = model_from_args(args, m)
objs = parse_objectives("nand@10,nand@20", "--objectives")
load0 = os.getloadavg()[0]
t = time.perf_counter()
res = polish_multistart(m, model, objs, seed=seed, **kw)
dt = time.perf_counter() - t
md = res.after["md"]
out = {"material": path, "seed": seed, "kw": kw, "F": md.key[0], "minimax": round(md.key[1], 4),
       "F_each": [float(x) for x in md.published], "seconds": round(dt, 1), "load": [round(load0, 2), round(os.getloadavg()[0], 2)],
       "md_runs": res.md_runs, "descents": len(res.trace),
       "improvements": [(r["descent"], r["kind"], round(r["linear_value"], 4), round(r["value"], 4), r["md_F"]) for r in res.improvements]}
if res.grid:
    out["grid"] = res.grid["after"]["md"].key[0]
out["k"] = [round(float(v), 6) for v in res.material.k]
print(json.dumps(out))
