# wall/cpu of the master's parts over a 200-generation run (wrappers per call, per generation granularity)
import tempfile, time, collections
from pathlib import Path
from granwork.evolution import experiment as experiments, loop, afpo
from granwork.evolution.loop import Evolution
from granwork.evolution.parallel import SerialRunner
from granwork.evolution.runstore import RunFolder
tot = collections.Counter()
def wrap(obj, name, label=None):
    f = getattr(obj, name)
    label = label or name
    def w(*a, **k):
        t0 = time.thread_time()
        try: return f(*a, **k)
        finally: tot[label] += time.thread_time() - t0
    setattr(obj, name, w)
for n in ["_finish_generation", "_journal_line", "_append_results", "_write_results", "_columns", "_select", "state_json",
          "_progress", "_run_tasks", "_score_all", "_evaluate", "step", "_new"]:
    wrap(Evolution, n)
wrap(SerialRunner, "map")
wrap(afpo, "mutate"); wrap(afpo, "random_genome")
wrap(loop, "material_texts")
exp = experiments.with_overrides(experiments.load(experiments.builtin("single_nand")),
                                 top={"engine": "linear", "generations": 200, "population": 50, "seed": 1})
with tempfile.TemporaryDirectory() as tmp:
    folder = RunFolder(Path(tmp) / "run"); folder.create()
    wrap(folder, "append_journal_line"); wrap(folder._durability if hasattr(folder, "_durability") else folder, "log")
    evo = Evolution(exp, folder, SerialRunner(), stream=None)
    wrap(evo._durability, "submit")
    t0 = time.thread_time(); evo.start(); evo.run(); run = time.thread_time() - t0
print(f"run cpu {run:.3f}  master {run - tot['map']:.3f}")
for k, v in sorted(tot.items(), key=lambda kv: -kv[1]):
    print(f"{k:24s} {v*1e3:8.1f} ms  {v/201*1e3:6.2f} ms/gen")
