"""python switch_check.py SET:I[,SET:I...] [FINE,...]: does a re-run that settles at D/40 and switches
to D/160 for its last FINE time units give the D/160 re-run's gains (issue 12)? A measurement, not a
change of granwork: for each D/160 re-run `accurate` makes (omega 10 and 20), the same cases are
driven again from the same packing, warm-started on the D/40 start, at D/40 until the switch, then
at D/160 to the re-run's end (the drives defined again phase-continuously: `dt_switch.lmp`), and
their gains read over the re-run's own window. Printed per re-run and FINE: the switched gains'
worst distance from the D/160 re-run's and from the truth (the benchmark's measure, over the re-run
cases) and the estimate `adaptive.measure` would give them (the switched run's windows all lie in
the fine part where FINE covers them; the settle is the whole one), against the switch transient the decay model leaves after FINE: TRANSIENT_FACTOR * jump *
exp(-DECAY_MARGIN rate FINE), jump the D/40 time-step error of the state (nonlinear
`errors.timestep` at D/40 plus the D/40 linear part). FINE defaults to 2,4,6,9 and the whole settle."""
import json, math, os, re, sys
import granwork  # noqa: F401  first: one BLAS thread (granwork/__init__.py)
from dataclasses import replace
import numpy as np
import granwork.adaptive as adaptive
import granwork.linear.harmonic as harmonic
import granwork.linear.orbit as orbit
from granwork.bench.accuracy import error
from granwork.evaluation import evaluate, make_engine
from granwork.md import render
from granwork.md.engine import near_site
from granwork.measure import errors, gains as gains_mod
from granwork.system.drive import CASES
from granwork.system.material import from_dict
from granwork.system.model import model_for
from granwork.system.state import Run, Trace

db = json.load(open(os.environ.get("TRUTHS", os.path.join(os.path.dirname(os.path.abspath(__file__)), "truths.json"))))
OM = [10.0, 20.0]
_run_scene, _next_model = adaptive.run_scene, adaptive._next_model
CAPTURED, NEXT = [], []


def next_model(m, model, lin, dev, estimate, omega):
    NEXT.append((dev, omega, lin.rate, dict(lin.linear_part)))
    return _next_model(m, model, lin, dev, estimate, omega)


def run_scene(engine, m, model, scene, tracked=None, packing=None):
    run = _run_scene(engine, m, model, scene, tracked, packing)
    if model.dt_ratio > 40.0 + 1e-9:
        CAPTURED.append((run, NEXT[-1]))
    return run


adaptive._next_model, adaptive.run_scene = next_model, run_scene


def switched(engine, m, mf, packing, scene, tracked, fine):
    """(x [len(scene) * len(tracked), mf.steps], fine as made): the run of ``mf`` (resolved, D/160)
    with its settle but the last ``fine`` time units made at D/40 (4 fine steps a coarse one; the
    samples before the switch nan)."""
    lat = m.lattice
    dtf = mf.timestep(lat)
    dtc = lat.diameter / 40.0
    n1 = int(round((mf.record_start() * dtf - fine) / dtc))
    n2 = mf.steps - 1 - 4 * n1
    ts = n1 * dtc
    mc = replace(mf, dt_ratio=40.0, dt=None, steps=n1 + 1, discard=0.0)
    states, _ = orbit.initial_states(m, mc, packing.native, scene, mc.orbit_start, orbit_positions=packing.relaxed)
    text = render.case(m, mc, scene, tracked)
    engine._commands("clear\n" + render.system(m, mc, scene, packing.native, minimize=False) + "\n"
                     + render.warm_start(m, mc, packing.native, scene, states) + "\n"
                     + f"reset_timestep {engine._clock}\n" + text)
    # the switch: every fix move defined again, x the same law from t_s on, less its value at t_s
    clock = f"elapsed*{render._num(dtc)}"
    lines = []
    for line in text.splitlines():
        w = re.match(r"fix\s+(\S+)\s+\S+\s+move wiggle (\S+) 0\.0 0\.0 (\S+)$", line)
        if w:
            name, a, period = w.group(1), w.group(2), float(w.group(3))
            om = repr(2 * math.pi / period)
            lines += [f"unfix {name}",
                      f"variable {name}_x2 equal {a}*sin({om}*({ts!r}+elapsed*{dtf!r}))-{a}*sin({om}*{ts!r})",
                      f"variable {name}_v2 equal {a}*{om}*cos({om}*({ts!r}+elapsed*{dtf!r}))"]
        v = re.match(r"variable\s+(\S+)_(x|v) equal (.*)$", line)
        if v and clock in line:
            name, kind, expr = v.groups()
            new = expr.replace(clock, f"({ts!r}+elapsed*{dtf!r})")
            if kind == "x":
                new += "-(" + expr.replace(clock, repr(ts)) + ")"
                lines.append(f"unfix {name}")
            lines.append(f"variable {name}_{kind}2 equal {new}")
    names = [ln.split()[1] for ln in lines if ln.startswith("unfix")]
    # the second-order scheme's mass depends on dt (render.system): the fine step's, from the switch on
    lines += [ln for ln in render.system(m, mf, scene, packing.native, minimize=False).splitlines()
              if ln.startswith("mass ")]
    lines += ["variable granwork_zero equal 0.0", f"timestep {dtf!r}"]
    lines += [f"fix {n} {n} move variable v_{n}_x2 v_granwork_zero NULL v_{n}_v2 v_granwork_zero NULL" for n in names]
    lines.append(f"run {n2}")
    engine._commands("\n".join(lines))
    cols = render.record_columns(m, scene, tracked)
    data = []
    for j in range(1, len(cols) + 1):
        src = "f_record" if len(cols) == 1 else f"f_record[{j}]"
        engine.lmp.command(f"variable rec{j} vector {src}")
        data.append(engine._vector(f"rec{j}"))
    engine._clock = int(engine.lmp.extract_global("ntimestep")) + 1
    xs = np.vstack(data)
    assert xs.shape[1] == n1 + 1 + n2, xs.shape
    site = packing.relaxed[[i for _, i in cols], 0][:, None]
    xs = near_site(xs, site, lat.lx)
    out = np.full((xs.shape[0], mf.steps), np.nan)
    out[:, 4 * n1:] = xs[:, n1:]  # the sample at t_s, then the fine steps
    return out, mf.record_start() * dtf - ts


eng = make_engine("lammps")
model = model_for("accurate")
evaluate(from_dict(db["published"][0]["material"]), model, OM, eng)  # warm-up
fines = [float(f) for f in sys.argv[2].split(",")] if len(sys.argv) > 2 else [2.0, 4.0, 6.0, 9.0]
for spec in sys.argv[1].split(","):
    s, i = spec.split(":")
    row = db[s][int(i)]
    m = from_dict(row["material"])
    orbit._CACHE.clear(); orbit._RATIOS.clear(); harmonic._PACKINGS.clear()
    CAPTURED.clear(); NEXT.clear()
    evaluate(m, model, OM, eng)
    print(f"== {s} #{i}: {len(CAPTURED)} D/160 re-run(s)")
    for run, (dev, omega, rate, lin_part) in CAPTURED:
        mf = run.model
        w = float(run.scene[0][1])
        cases = [CASES.index(c) for c, _ in run.scene]
        raw, corr = gains_mod.gain_parts(m, run, [w], partial=True)
        g_full = (raw[w] + (corr[w] if corr else 0.0))[cases, 0]
        sel = np.isin(np.arange(len(CASES)), cases)

        def estimate(r, rw, cr):  # the re-run cases' estimate, as adaptive.measure makes it
            lin2 = adaptive.analyse(m, mf, r.relaxed, [w])
            return adaptive.group_estimate(adaptive.case_terms(m, r, rw, cr, lin2)[w], sel)
        truth = np.array(row["truth"][str(w)])[cases]
        settle = mf.record_start() * mf.timestep(m.lattice)
        jump = errors.timestep(dev, omega, m.lattice.diameter / 40.0, True, 0.0, mf.damping_scheme) + max(lin_part[omega])
        print(f"   omega {w:g}, cases {[CASES[c] for c in cases]}, settle {settle:.2f} at D/{mf.dt_ratio:.0f}:"
              f" error of the D/160 re-run {error(g_full, truth):.2e}, its estimate {estimate(run, raw, corr):.2e}; jump {jump:.2e}, rate {rate:.3f}")
        for fine in fines + [settle]:
            x, fine = switched(eng, m, mf, run.packing, run.scene, run.tracked, fine)
            k = len(run.tracked)
            sw = Run(run.packing, run.scene, run.tracked, [Trace(x=x[c * k:(c + 1) * k], discrete=True)
                                                           for c in range(len(run.scene))], mf, meta=run.meta)
            r2, c2 = gains_mod.gain_parts(m, sw, [w], partial=True)
            g_sw = (r2[w] + (corr[w] if corr else 0.0))[cases, 0]
            model_left = errors.TRANSIENT_FACTOR * jump * math.exp(-errors.DECAY_MARGIN * rate * fine)
            print(f"     fine {fine:5.2f}: |switched - D/160| {error(g_sw, g_full):.2e} (modelled <= {model_left:.2e}),"
                  f" error {error(g_sw, truth):.2e}, estimate {estimate(sw, r2, c2):.2e}")
