"""python integrate.py SET INDEX OMEGA [TIME [D/DT]]: Does a periodic orbit exist where harmonic balance's starts all fail? For a (set, #, omega):
solve the 4 cases (continuous model, H=8); for each unconverged case, integrate the continuous model
in Python from rest (velocity Verlet, viscous damping, the HB's own force kernel) for T
time units, check periodicity over the last periods, project the last period onto H harmonics and run
Newton from that start (H = 8, 16)."""
import json, os, sys, time, math
import granwork  # noqa
import numpy as np
from granwork.system.material import from_dict
from granwork.system.model import model_for
from granwork.system.drive import port_amplitudes
from granwork.linear.engine import LinearEngine
import granwork.linear.harmonic as H
import granwork.linear.orbit as orbit

S, idx, omega = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
T_RUN = float(sys.argv[4]) if len(sys.argv) > 4 else 80.0
db = json.load(open(os.path.join(os.path.dirname(os.path.abspath(__file__)), 'truths.json')))
row = db[S][idx]
m = from_dict(row['material'])
model = model_for("accurate")
truth = row['truth'][str(omega)] if str(omega) in row['truth'] else row['truth'][repr(omega)]
print("truth", np.round(truth, 5))
pos = LinearEngine().relax(m, model).relaxed
k, dia, lx, ly, ports = orbit._packing(m)
ph = orbit._phases(m, model)
mix, contact = orbit._law(model)
cases = ["00", "01", "10", "11"]
amps = np.array([port_amplitudes(c, model.amplitude) for c in cases])
def solve(Hh, starts=None, cont=4):
    cs = np.array([H.continuous_c(omega, Hh, model.mass, model.damping)] * 4)
    return H.solve_cases(pos, k, dia, lx, ly, ports, amps, ph, np.full(4, omega), cs, mix, contact, None,
                         continuation=cont, starts=starts)
t0 = time.process_time()
orbs = solve(8)
print(f"HB H=8: {1e3*(time.process_time()-t0):.0f} ms", [(c, o.converged, o.restarted, o.iterations) for c, o in zip(cases, orbs)])
free = orbs[0].free
g = H.orbit_gains(orbs, m.output_index, free, model.amplitude, cases)
print("HB gains", np.round(g, 5), "err", np.round(np.abs(g - truth) / np.maximum(truth, 0.1), 5))

# Python integration of the continuous model
n = len(k); q0 = np.asarray(pos, float).ravel()
F = H._Forces(k, dia, lx, ly, mix, contact, q0)
mass, B = model.mass, model.damping
dt = dia / float(sys.argv[5]) if len(sys.argv) > 5 else dia / 160.0
period = 2 * math.pi / omega
for ci, c in enumerate(cases):
    if orbs[ci].converged and not orbs[ci].restarted:
        continue
    a = amps[ci]
    steps_per_period = int(round(period / dt)); dt_c = period / steps_per_period
    nsteps = int(T_RUN / period) * steps_per_period
    q = q0.copy(); v = np.zeros(2 * n)
    def ports_x(t):
        return q0[2 * np.array(ports)] + a * np.sin(omega * t + ph)
    def acc(q, v):
        f = F.at(q[None], hessian=False)[0][0]
        return (f - B * v) / mass
    q[2 * np.array(ports)] = ports_x(0.0)
    fr = free
    rec = np.empty((3 * steps_per_period, len(fr)))
    t = 0.0
    acur = acc(q, v)
    tic = time.process_time()
    for s in range(nsteps):
        # velocity Verlet with the viscous force at the half step's velocity (explicit, small dt)
        vh = v + 0.5 * dt_c * acur
        q[fr] += dt_c * vh[fr]
        t = (s + 1) * dt_c
        q[2 * np.array(ports)] = ports_x(t)
        anew = acc(q, vh)
        v = vh + 0.5 * dt_c * anew
        v[2 * np.array(ports)] = 0.0
        acur = anew
        j = s - (nsteps - 3 * steps_per_period)
        if j >= 0:
            rec[j] = q[fr] - q0[fr]
    # periodicity: last period vs the one before
    p1, p2, p3 = rec[2*steps_per_period:], rec[steps_per_period:2*steps_per_period], rec[:steps_per_period]
    scale = np.abs(p1).max()
    print(f"case {c}: integrated {T_RUN} tu in {time.process_time()-tic:.1f} s; period change {np.abs(p1-p2).max()/scale:.2e}, "
          f"2-period change {np.abs(p1-p3).max()/scale:.2e}")
    # gain from the last period (fundamental of output x)
    ts = (np.arange(steps_per_period) + 1) / steps_per_period  # phase of samples in the period (t = kT + s dt)
    col = int(np.flatnonzero(fr == 2 * m.output_index)[0])
    for Hh in (8, 16):
        E = H.basis(ts, 2 * math.pi, Hh)
        X, *_ = np.linalg.lstsq(E, p1, rcond=None)
        g_md = np.hypot(X[1, col], X[2, col]) / (model.amplitude * (1 + int(c[0]) + int(c[1])))
        cs = np.array([H.continuous_c(omega, Hh, model.mass, model.damping)])
        o = H.solve_cases(pos, k, dia, lx, ly, ports, a[None], ph, np.array([omega]), cs, mix, contact, None,
                          continuation=1, starts=[X])[0]
        go = H.orbit_gains([o], m.output_index, o.free, model.amplitude, [c])[0]
        print(f"  H={Hh}: integrated gain {g_md:.5f} (truth {truth[ci]:.5f}); Newton from it: converged {o.converged} "
              f"err {o.residual:.1e} its {o.iterations} gain {go:.5f}")
