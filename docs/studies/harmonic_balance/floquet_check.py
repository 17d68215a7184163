"""python floquet_check.py [sets | population:COUNT:SEED]: the Floquet check of every orbit start
(orbit.on_orbit "opening", omega 10 and 20, the discrete orbits of orbit.START_HARMONICS) of the
cached truths' materials (sets default to all of truths.json but 'rejected'), or of a random
population (bench.speed.random_materials(COUNT, default_rng(SEED))): per orbit the largest |Floquet
multiplier| from the orbit's own tangent samples (exact eigenvalues), from above
(floquet.largest_multiplier, what the start uses), and from the tangent evaluated again at 128, 256
and 512 samples a period (the reference), the check's CPU ms; then the worst difference to the
reference, and the orbits above 1 + floquet.MULTIPLIER_ERROR (unstable) and within it of 1.
"""
import json, math, os, sys, time
import granwork  # noqa: F401  first: one BLAS thread (granwork/__init__.py), as the command line has
import numpy as np
import granwork.linear.harmonic as harmonic
import granwork.linear.orbit as orbit
from granwork.bench import speed as bench
from granwork.linear import floquet
from granwork.linear.engine import LinearEngine
from granwork.system.contact import law as contact_law
from granwork.system.drive import full_scene, port_phases
from granwork.system.material import from_dict
from granwork.system.model import model_for

OM = [10.0, 20.0]
model = model_for("accurate")
arg = sys.argv[1] if len(sys.argv) > 1 else "published,tune,held,held2,held3,held4"
if arg.startswith("population"):
    _, count, seed = arg.split(":")
    groups = {arg: bench.random_materials(int(count), np.random.default_rng(int(seed)))}
else:
    db = json.load(open(os.path.join(os.path.dirname(os.path.abspath(__file__)), "truths.json")))
    groups = {s: [from_dict(r["material"]) for r in db[s]] for s in arg.split(",")}


def tangent_at(m, pos, o, N):
    """The free-free tangent [N, nf, nf] along orbit o at N samples a period."""
    lat = m.lattice
    phase = m.phase if m.phase is not None else model.phase
    return harmonic.tangent_samples(pos, m.k, lat.diameter, lat.lx, lat.ly, [m.source_index, m.input1, m.input2],
                                    port_phases(phase), o, N, model.mixing, contact_law(model))


rows = []
lin = LinearEngine()
for name, mats in groups.items():
    for i, m in enumerate(mats):
        pos = lin.relax(m, model).relaxed
        for w in OM:
            scene = full_scene([w])
            want = [r for r, ok in enumerate(orbit.on_orbit(m, model, pos, scene, "opening")) if ok]
            if not want:
                continue
            orbit._CACHE.clear()
            orbs = orbit.items_orbits(m, model, pos, [scene[r] for r in want], orbit.START_HARMONICS, True)
            for r, o in zip(want, orbs):
                if not o.converged:
                    print(f"{name} {i} w{w:.0f} {scene[r][0]} no orbit", flush=True)
                    continue
                c0 = time.process_time()
                bound = floquet.largest_multiplier(o.tangent, w, model.mass, model.damping)
                ms = 1e3 * (time.process_time() - c0)
                own = abs(floquet.multipliers(o.tangent, w, model.mass, model.damping)[0])
                ref = {N: abs(floquet.multipliers(tangent_at(m, pos, o, N), w, model.mass, model.damping)[0])
                       for N in (128, 256, 512)}
                top = floquet.multipliers(o.tangent, w, model.mass, model.damping)[0]
                rows.append((name, i, w, scene[r][0], o.restarted, own, bound, ref[512], ms))
                print(f"{name} {i} w{w:.0f} {scene[r][0]}{' (restarted)' if o.restarted else ''}: |mu| own "
                      f"{own:.4f} bound {bound:.4f} N128 {ref[128]:.4f} N256 {ref[256]:.4f} N512 {ref[512]:.4f} "
                      f"(top {top.real:+.3f}{top.imag:+.3f}i; exp(-BT/2m) {math.exp(-model.damping * math.pi / w):.4f}) "
                      f"{ms:.1f} ms", flush=True)
own = np.array([r[5] for r in rows]); bound = np.array([r[6] for r in rows]); ref = np.array([r[7] for r in rows])
ms = np.array([r[8] for r in rows])
print(f"== {len(rows)} orbits: |own - N512| max {np.max(np.abs(own - ref)):.4f} (relative {np.max(np.abs(own / ref - 1)):.4f}); "
      f"bound - own {np.min(bound - own):.4f} .. {np.max(bound - own):.4f}; check CPU ms mean {ms.mean():.2f} max {ms.max():.2f}")
err = floquet.MULTIPLIER_ERROR
for label, sel in (("unstable (bound > 1 + %g)" % err, bound > 1 + err),
                   ("undecided (|bound - 1| <= %g)" % err, np.abs(bound - 1) <= err)):
    print(f"== {label}: {[(r[0], r[1], r[2], r[3], round(r[6], 4), round(r[7], 4)) for r, s in zip(rows, sel) if s]}")
