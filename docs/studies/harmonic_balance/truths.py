"""Materials and converged-MD truths for the HB study, cached in truths.json beside this script.
Sets: 'published' (the 5 of bench accuracy), 'tune' (rng seed 2012), 'held' (rng seed 3012), and three
drawn later to check the default on materials nobody had looked at: 'held2' (rng seed 4012), 'held3'
(5012), 'held4' (6012); held2 and held3 were then used to choose the fold restarts and the 8-harmonic
start (docs/history/accuracy.md), so only held4 is still held out; 'held5' (7012, 8 materials) was drawn to check
the per-material cost cuts of branch `cost` (docs/history/accuracy.md), after they were made; 'held6' (8012, 8 materials) drawn before the cuts of branch `fold` to check them; 'held7' (10012, 8) drawn after branch `ptc` (the pseudo-transient rescue, the confirmed multipliers) was made, to check it:
random 5x6 materials (bench.speed.random_materials) whose linear opening ratio >= 1.2 at omega 10
or 20, kept when the linear engine is >1% off the checked truth."""
import json, sys, time, os
import granwork  # noqa: F401  first: one BLAS thread (granwork/__init__.py), as the command line has
import numpy as np
from granwork.bench import speed as bench, accuracy
from granwork.md.engine import LammpsEngine
from granwork.linear.engine import LinearEngine
from granwork.evaluation import engine_gains
from granwork.system.model import model_for

PATH = os.path.join(os.path.dirname(os.path.abspath(__file__)), "truths.json")
OM = [10.0, 20.0]
db = json.load(open(PATH)) if os.path.exists(PATH) else {"published": [], "tune": [], "held": [], "rejected": []}
def save():
    json.dump(db, open(PATH + ".tmp", "w"), indent=1); os.replace(PATH + ".tmp", PATH)
def mdict(m):
    return {"stiffness": list(m.stiffness), "input1": m.input1, "input2": m.input2, "rows": m.rows, "cols": m.cols}
eng, lin = LammpsEngine(), LinearEngine()
def truth_of(m):
    t0 = time.perf_counter()
    tr, chk = accuracy.checked_truth(m, OM, eng)
    gl, _ = engine_gains(lin, m, model_for("published"), OM)
    lerr = max(accuracy.error(gl[w][:, 0], tr[w]) for w in OM)
    return {"material": mdict(m), "truth": {str(w): tr[w].tolist() for w in OM},
            "check": {str(w): chk[w] for w in OM}, "linear_error": lerr, "seconds": time.perf_counter() - t0}
which = sys.argv[1]
FOLDS = {"fold9012": (9012, [590, 601, 711, 826, 1135, 1242, 1360, 1397, 1856, 1933, 2521, 2822]),
         "fold11012": (11012, [0, 77, 297, 315, 343, 364, 557, 1548, 1743, 1799, 1821, 2338, 2922])}
if which == "published":
    ref = [m for m, _ in bench.reference_materials()]
    shared = ref[:: max(1, len(ref) // 5)][:5]
    for i, m in enumerate(shared[len(db["published"]):], start=len(db["published"])):
        row = truth_of(m); row["index"] = i; db["published"].append(row); save()
        print("published", i, f"lin err {row['linear_error']:.2e} {row['seconds']:.1f}s", row["check"], flush=True)
elif which in FOLDS:
    # fold9012: the 12 materials of bench.speed.random_materials(3000, default_rng(9012)) with a
    # linear opening ratio >= 1.2 whose default harmonic balance needed a rescue (a case's first
    # Newton failed; found by the per-material cost branch `fold`, README issue 12), kept whatever
    # the linear engine's error: drawn after harmonic._superpose was designed (on held2 #2), to
    # check it; fold11012: the same recipe (folds.py 11012 3000, 13 materials), drawn after branch
    # `ptc` (the pseudo-transient rescue, whose tau was chosen on fold9012), to check it
    seed, indices = FOLDS[which]
    db.setdefault(which, [])
    mats = bench.random_materials(3000, np.random.default_rng(seed))
    done = {r["index"] for r in db[which]} | {r["index"] for r in db["rejected"] if r.get("set") == which}
    for i in indices:
        if i in done: continue
        row = truth_of(mats[i]); row["index"] = i; row["set"] = which
        # a truth the check could not settle (2822 at omega 20: 0.11 apart after 160 time units,
        # no periodic steady state) is no reference: kept among the rejected, said so
        (db[which] if all(c["settled"] for c in row["check"].values()) else db["rejected"]).append(row)
        save()
        print(which, i, f"lin err {row['linear_error']:.2e} {row['seconds']:.1f}s", row["check"], flush=True)
else:
    seed, want = {"tune": (2012, 4), "held": (3012, 8), "held2": (4012, 8), "held3": (5012, 8), "held4": (6012, 8),
                  "held5": (7012, 8), "held6": (8012, 8), "held7": (10012, 8)}[which]
    db.setdefault(which, [])
    mats = bench.random_materials(300, np.random.default_rng(seed))
    done = {r["index"] for r in db[which]} | {r["index"] for r in db["rejected"] if r["set"] == which}
    for i, m in enumerate(mats):
        if len(db[which]) >= want: break
        if i in done: continue
        model = model_for("published")
        run = lin.drive(m, model, lin.relax(m, model), tuple(("00", w) for w in OM) + tuple((c, w) for w in OM for c in ("01", "10", "11")), [m.output_index])
        ratio = max(run.meta["opening_ratio"].values())
        if ratio < 1.2: continue
        row = truth_of(m); row["index"] = i; row["set"] = which; row["opening_ratio"] = ratio
        if row["linear_error"] > 1e-2: db[which].append(row)
        else: db["rejected"].append(row)
        save()
        print(which, i, f"ratio {ratio:.2f} lin err {row['linear_error']:.2e} {row['seconds']:.1f}s", row["check"], flush=True)
