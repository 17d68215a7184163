# python runone.py OUTDIR GENS : a linear single_nand run, population 50, seed 1, serial
import sys
from pathlib import Path
from granwork.evolution import experiment as experiments
from granwork.evolution.loop import Evolution
from granwork.evolution.parallel import SerialRunner
from granwork.evolution.runstore import RunFolder
out, gens = Path(sys.argv[1]), int(sys.argv[2])
seed = int(sys.argv[3]) if len(sys.argv) > 3 else 1
exp = experiments.with_overrides(experiments.load(experiments.builtin("single_nand")),
                                 top={"engine": "linear", "generations": gens, "population": 50, "seed": seed})
folder = RunFolder(out); folder.create()
evo = Evolution(exp, folder, SerialRunner(), stream=None)
evo.start(); evo.run()
print(sorted(p.name for p in out.iterdir()))
