# the master alone: a run whose runner hands back the results a real run got (recorded once, pickled),
# so only the master's work is timed. python master_only.py REPEATS [GENS]
import pickle, sys, tempfile, time, os
from pathlib import Path
from granwork.evolution import experiment as experiments
from granwork.evolution.loop import Evolution
from granwork.evolution.parallel import SerialRunner
from granwork.evolution.runstore import RunFolder
os.fsync = lambda fd: None  # the disk waits are not the master's CPU work (they overlap evaluations in a run)
reps = int(sys.argv[1]); gens = int(sys.argv[2]) if len(sys.argv) > 2 else 200
exp = experiments.with_overrides(experiments.load(experiments.builtin("single_nand")),
                                 top={"engine": "linear", "generations": gens, "population": 50, "seed": 1})
rec = Path(f"/tmp/master_results_{gens}.pkl")
class Rec(SerialRunner):
    def __init__(s): super().__init__(); s.out = []
    def map(s, tasks):
        r = super().map(tasks); s.out.append(r); return r
class Replay(SerialRunner):
    def __init__(s, out): super().__init__(); s.out = iter(out)
    def map(s, tasks):
        r = next(s.out); assert len(r) == len(tasks); return [dict(x) for x in r]
if not rec.exists():
    r = Rec()
    with tempfile.TemporaryDirectory() as tmp:
        folder = RunFolder(Path(tmp) / "run"); folder.create()
        evo = Evolution(exp, folder, r, stream=None); evo.start(); evo.run()
    rec.write_bytes(pickle.dumps(r.out))
out = pickle.loads(rec.read_bytes())
walls, cpus = [], []
for _ in range(reps):
    with tempfile.TemporaryDirectory() as tmp:
        folder = RunFolder(Path(tmp) / "run"); folder.create()
        evo = Evolution(exp, folder, Replay(out), stream=None)
        t0, c0 = time.perf_counter(), time.process_time()
        evo.start(); evo.run()
        walls.append(time.perf_counter() - t0); cpus.append(time.process_time() - c0)
import statistics as st
print(f"master-only {gens} gens: wall median {st.median(walls):.3f} min {min(walls):.3f}  cpu median {st.median(cpus):.3f} min {min(cpus):.3f}")
