# per rep: a run (in-map thread CPU), then the same batches replayed through evaluate_tasks, then plain evaluate by generation
import sys, tempfile, time
from pathlib import Path
from granwork.evolution import experiment as experiments
from granwork.evolution.loop import Evolution
from granwork.evolution import parallel
from granwork.evolution.parallel import SerialRunner, evaluate_tasks
from granwork.evolution.runstore import RunFolder
from granwork.evaluation import evaluate
from granwork.linear.engine import LinearEngine, prefetch_pairs
clock = time.thread_time
exp = experiments.with_overrides(experiments.load(experiments.builtin("single_nand")),
                                 top={"engine": "linear", "generations": 200, "population": 50, "seed": 1})
class Rec(SerialRunner):
    def __init__(s):
        super().__init__(); s.batches = []; s.wall = 0
    def map(s, tasks):
        t0 = clock()
        try: return super().map(tasks)
        finally:
            s.wall += clock() - t0; s.batches.append(list(tasks))
for rep in range(int(sys.argv[1])):
    r = Rec()
    parallel._ENGINES.clear()
    with tempfile.TemporaryDirectory() as tmp:
        folder = RunFolder(Path(tmp) / "run"); folder.create()
        evo = Evolution(exp, folder, r, stream=None)
        t0 = clock(); evo.start(); evo.run(); run = clock() - t0
    model = evo.model
    parallel._ENGINES.clear()
    t0 = clock()
    for b in r.batches: evaluate_tasks(b)
    replay = clock() - t0
    eng = LinearEngine()
    t0 = clock()
    for b in r.batches:
        ms = [t.built for t in b]
        prefetch_pairs(eng, [(m, model, list(t.omegas)) for m, t in zip(ms, b)])
        for m, t in zip(ms, b): evaluate(m, model, list(t.omegas), eng)
    bygen = clock() - t0
    print(f"run {run:.3f} inmap {r.wall:.3f} master {run - r.wall:.3f} replay {replay:.3f} batch-by-gen {bygen:.3f}", flush=True)
