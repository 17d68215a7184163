import gc, tempfile, time, collections
from pathlib import Path
from granwork.evolution import experiment as experiments
from granwork.evolution.loop import Evolution
from granwork.evolution.parallel import SerialRunner
from granwork.evolution.runstore import RunFolder
stats = collections.defaultdict(lambda: [0, 0.0]); t = [0]
def cb(phase, info):
    if phase == "start": t[0] = time.perf_counter()
    else:
        s = stats[info["generation"]]; s[0] += 1; s[1] += time.perf_counter() - t[0]
gc.callbacks.append(cb)
exp = experiments.with_overrides(experiments.load(experiments.builtin("single_nand")),
                                 top={"engine": "linear", "generations": 200, "population": 50, "seed": 1})
for rep in range(2):
    stats.clear()
    with tempfile.TemporaryDirectory() as tmp:
        folder = RunFolder(Path(tmp) / "run"); folder.create()
        evo = Evolution(exp, folder, SerialRunner(), stream=None)
        t0 = time.perf_counter(); evo.start(); evo.run(); run = time.perf_counter() - t0
    print(f"run {run:.3f}", {g: (n, round(s, 4)) for g, (n, s) in sorted(stats.items())}, "objects", len(gc.get_objects()))
