"""python ptc_tau.py SET[:INDEX],... TAU0,...: per material and omega 10, 20, every case whose first Newton
fails (continuation=1): pseudo-transient continuation from rest for each TAU0, its gain against the truth and
against what solve_cases (the rescues) found.
Pseudo-transient continuation on the harmonic-balance residual for the cases Newton misses:
(J + G/tau) dX = -R, G the slow-flow (envelope) operator of each harmonic, c_h -> c_h + (B + 2 i m h w)/tau,
tau grown by SER (tau *= |R_prev| / |R|). From the linear start (or zero)."""
import json, os, sys, time
import granwork  # noqa
import numpy as np
from granwork.system.material import from_dict
from granwork.system.model import model_for
from granwork.system.drive import port_amplitudes
from granwork.linear.engine import LinearEngine
import granwork.linear.harmonic as H
import granwork.linear.orbit as orbit

def one(S, idx, omega, TAUS):

    row = db[S][idx]
    m = from_dict(row['material']); model = model_for("accurate")
    truth = np.array(row['truth'][str(omega)])
    pos = LinearEngine().relax(m, model).relaxed
    k, dia, lx, ly, ports = orbit._packing(m); ph = orbit._phases(m, model); mix, contact = orbit._law(model)
    cases = ["00", "01", "10", "11"]
    amps = np.array([port_amplitudes(c, model.amplitude) for c in cases])
    Hh = 8
    c = H.continuous_c(omega, Hh, model.mass, model.damping)
    cs = np.array([c] * 4)
    t0 = time.process_time()
    first = H.solve_cases(pos, k, dia, lx, ly, ports, amps, ph, np.full(4, omega), cs, mix, contact, None, continuation=1)
    H._PACKINGS.clear()
    t0 = time.process_time()
    orbs = H.solve_cases(pos, k, dia, lx, ly, ports, amps, ph, np.full(4, omega), cs, mix, contact, None)
    print(f"HB {1e3*(time.process_time()-t0):.0f} ms", [(cc, f.converged, o.converged, o.restarted) for cc, f, o in zip(cases, first, orbs)])
    sys_ = H._System(pos, k, dia, lx, ly, ports, ph, Hh, mix, contact, None)
    g_h = (model.damping + 2j * model.mass * omega * np.arange(Hh + 1))
    g_h[0] = model.damping
    for ci, cc in enumerate(cases):
        if first[ci].converged:
            continue
        P = H.port_coefficients(amps[ci], ph, Hh)
        qp = (sys_.E @ P)[None]
        D = H._operators(c[None])
        for start, TAU0 in [(s_, t_) for s_ in ('zero',) for t_ in TAUS]:
            X = sys_.linear_starts([P], c[None])[0] if start == "linear" else np.zeros((2 * Hh + 1, sys_.nf))
            st = sys_.evaluate(qp, D, [X])[0]
            tau = TAU0; r_prev = np.linalg.norm(st[0]); tic = time.process_time()
            for it in range(400):
                cshift = (c + g_h / tau)[None]
                dX = sys_.steps([st], H._operators(cshift), cshift, rtol=1e-3)[0]
                Xn = X + dX
                stn = sys_.evaluate(qp, D, [Xn])[0]
                rn = np.linalg.norm(stn[0])
                X, st = Xn, stn
                tau = min(tau * max(r_prev / max(rn, 1e-300), 0.5), 1e12)  # SER, not shrinking by more than 2
                r_prev = rn
                err = sys_.size(st[0], st[1], 1e-10)
                if err < 1e-10:
                    break
            o = H.Orbit(X, sys_.free, P, omega, err < 1e-10, err, it + 1)
            g = H.orbit_gains([o], m.output_index, sys_.free, model.amplitude, [cc])[0]
            print(f"case {cc} from {start}: {it+1} steps, err {err:.1e}, tau {tau:.1e}, {1e3*(time.process_time()-tic):.0f} ms, gain {g:.5f} "
                  f"(truth {truth[ci]:.5f}, HB had {H.orbit_gains([orbs[ci]], m.output_index, sys_.free, model.amplitude, [cc])[0]:.5f})")
    
db = json.load(open(os.path.join(os.path.dirname(os.path.abspath(__file__)), 'truths.json')))
TAUS = [float(t) for t in sys.argv[2].split(",")] if len(sys.argv) > 2 else [1.0]
for spec in sys.argv[1].split(","):
    S, _, idx = spec.partition(":")
    for i in ([int(idx)] if idx else range(len(db[S]))):
        for w in (10.0, 20.0):
            print("==", S, i, w, flush=True)
            one(S, i, w, TAUS)
