"""python multipliers.py SET:INDEX:OMEGA,...: per case the MD start's discrete orbit (converged, restarted,
multiplier, period) and, for restarted orbits, the multiplier on 512 and 2048 tangent samples a period."""
import json, os, sys
import granwork  # noqa
from granwork.system.material import from_dict
from granwork.system.model import model_for
from granwork.md.engine import shared_engine
import granwork.linear.orbit as orbit
db = json.load(open(os.path.join(os.path.dirname(os.path.abspath(__file__)), 'truths.json')))
for spec in sys.argv[1].split(","):
    S, i, w = spec.split(":"); i = int(i); w = float(w)
    m = from_dict(db[S][i]['material']); model = model_for("accurate")
    pk = shared_engine().relax(m, model)
    items = [(c, w) for c in ("00", "01", "10", "11")]
    os_ = orbit.items_orbits(m, model, pk.relaxed, items, exact=True, stability=True)
    print(S, i, w, [(c, o.converged, o.restarted, None if o.multiplier is None else round(o.multiplier, 3), o.period) for (c, _), o in zip(items, os_)])
    import granwork.linear.harmonic as harmonic
    from granwork.linear import floquet
    for (c, _), o in zip(items, os_):
        if o.restarted and o.converged:
            for S_ in (512, 2048):
                fine = harmonic.tangent_samples(pk.relaxed, *orbit._packing(m), orbit._phases(m, model), o, S_, *orbit._law(model))
                print("   ", c, S_, "fine multiplier", round(floquet.largest_multiplier(fine, o.omega, orbit._mass(m, model, True), model.damping), 4))
