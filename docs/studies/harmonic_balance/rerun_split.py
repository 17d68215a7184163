"""python rerun_split.py SET:I[,SET:I...] [REPEATS]: what the D/160 re-runs of `accurate` cost and what
a re-run that settles at the first run's step (D/40) and switches to D/160 only for the end of its
settle and its window would cost (issue 12; a plan, not a change of granwork).

For each re-run of an evaluation (omega 10 and 20, orbit caches cleared) it prints the settle and
step `_next_model` chose, the departure `dev` that sized it, the decay rate, and the CPU of its
LAMMPS commands; then it drives the same cases again with the same settle and record at D/40 (not
counted in the evaluation) and prints that CPU. The switch's transient is the difference of the
D/40 and D/160 steady states: at most the D/40 time-step error of the state, its nonlinear part
`errors.timestep(dev, omega, D/40)` plus the linear part `Linear.linear_part` at D/40 (the gains'
linear correction removes the latter from the gains, not from the state the run carries over). The
fine part needed is the time that transient takes to decay, at the estimate's own rate
(DECAY_MARGIN * rate) with its TRANSIENT_FACTOR, to `TARGET_SHARE * tolerance`; the projected CPU
is the D/160 run's per-time-unit cost over the fine part and record plus the D/40 one's over the
rest. CPU: min over REPEATS (default 3)."""
import json, math, os, sys, time
import granwork  # noqa: F401  first: one BLAS thread (granwork/__init__.py)
from dataclasses import replace
import granwork.adaptive as adaptive
import granwork.linear.harmonic as harmonic
import granwork.linear.orbit as orbit
import granwork.md.engine as mdengine
from granwork.evaluation import evaluate, make_engine
from granwork.measure import errors
from granwork.system.material import from_dict
from granwork.system.model import model_for

db = json.load(open(os.environ.get("TRUTHS", os.path.join(os.path.dirname(os.path.abspath(__file__)), "truths.json"))))
OM = [10.0, 20.0]
LAMMPS = [0.0]
_commands = mdengine.LammpsEngine._commands


def counted(self, text):
    t0 = time.process_time()
    try:
        return _commands(self, text)
    finally:
        LAMMPS[0] += time.process_time() - t0


mdengine.LammpsEngine._commands = counted
_run_scene, _next_model, _analyse = adaptive.run_scene, adaptive._next_model, adaptive.analyse
NEXT, LIN, RERUNS = [], [], []


def next_model(m, model, lin, dev, estimate, omega):
    nxt = _next_model(m, model, lin, dev, estimate, omega)
    NEXT.append((dev, omega, lin.rate, dict(lin.linear_part), nxt))
    return nxt


def run_scene(engine, m, model, scene, tracked=None, packing=None):
    l0, c0 = LAMMPS[0], time.process_time()
    run = _run_scene(engine, m, model, scene, tracked, packing)
    if model.dt_ratio > 40.0 + 1e-9:  # a re-run: the same cases, settle and record at D/40, apart
        fine, whole = LAMMPS[0] - l0, time.process_time() - c0
        l1, c1 = LAMMPS[0], time.process_time()
        _run_scene(engine, m, replace(model, dt_ratio=40.0), scene, tracked, packing)
        coarse = LAMMPS[0] - l1
        RERUNS.append((NEXT[-1], model, len(scene), fine, coarse, whole, time.process_time() - c1))
    return run


adaptive._next_model, adaptive.run_scene = next_model, run_scene
eng = make_engine("lammps")
model = model_for("accurate")
evaluate(from_dict(db["published"][0]["material"]), model, OM, eng)  # warm-up
repeats = int(sys.argv[2]) if len(sys.argv) > 2 else 3
for spec in sys.argv[1].split(","):
    s, i = spec.split(":")
    totals, fines, coarses, wholes = [], [], [], []
    for _ in range(repeats):
        orbit._CACHE.clear(); orbit._RATIOS.clear(); harmonic._PACKINGS.clear()
        NEXT.clear(); RERUNS.clear()
        c0 = time.process_time()
        evaluate(from_dict(db[s][int(i)]["material"]), model, OM, eng)
        totals.append(time.process_time() - c0 - sum(r[6] for r in RERUNS))  # the D/40 copies not counted
        rows = list(RERUNS)
        fines.append([r[3] for r in rows])
        wholes.append([r[5] for r in rows])
        coarses.append([r[4] for r in rows])
    assert len({len(f) for f in fines}) == 1, "the re-runs differ from repeat to repeat"
    total = min(totals)
    fine_ms, coarse_ms = [min(col) for col in zip(*fines)], [min(col) for col in zip(*coarses)]
    whole_ms = [min(col) for col in zip(*wholes)]
    print(f"== {s} #{i}: {1e3 * total:.0f} ms CPU (min of {repeats}), {len(rows)} re-run(s)")
    lat = from_dict(db[s][int(i)]["material"]).lattice
    for ((dev, omega, rate, lin_part, _), nxt, copies, *_), f_ms, c_ms, w_ms in zip(rows, fine_ms, coarse_ms,
                                                                                       whole_ms):
        settle, record = nxt.settle, nxt.record
        d40 = lat.diameter / 40.0
        e_nl = errors.timestep(dev, omega, d40, True, 0.0, nxt.damping_scheme)
        e_lin = max(lin_part[omega])  # worst case at D/40, the first run's analysis
        jump = e_nl + e_lin
        target = adaptive.TARGET_SHARE * nxt.tolerance
        fine = math.log(max(errors.TRANSIENT_FACTOR * jump / target, 1.0)) / (errors.DECAY_MARGIN * rate)
        fine = min(fine, settle)
        per_f, per_c = f_ms / (settle + record), c_ms / (settle + record)
        proj = per_f * (fine + record) + per_c * (settle - fine)
        print(f"   re-run D/{nxt.dt_ratio:.0f} settle {settle:.2f} record {record:.2f}, {copies} copies, omega {omega:g}:"
              f" dev {dev:.3f}, rate {rate:.4f}; run_scene {1e3 * w_ms:.0f} ms, its LAMMPS {1e3 * f_ms:.0f} ms at D/{nxt.dt_ratio:.0f},"
              f" {1e3 * c_ms:.0f} ms at D/40 ({f_ms / c_ms:.2f}x)")
        print(f"     switch transient <= {jump:.2e} (nonlinear {e_nl:.2e} + linear {e_lin:.2e}), fine part"
              f" {fine:.2f} of {settle:.2f} settle: projected LAMMPS {1e3 * proj:.0f} ms"
              f" (saves {1e3 * (f_ms - proj):.0f})")
