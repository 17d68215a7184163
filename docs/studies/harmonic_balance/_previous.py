"""The previous code's orbit modules beside the current ones, for the A/B scripts of this folder.

``PREVIOUS`` names a checkout of the code to compare against; its granwork/linear/harmonic.py and
orbit.py are loaded as the modules ``hb_main`` and ``orbit_main`` (the rest of granwork is shared)."""
import importlib.util
import os
import sys

import granwork.linear as gl
import granwork.md.engine as mde

PREV = os.environ.get("PREVIOUS") or sys.exit(
    "set PREVIOUS to a checkout of the code to compare against (its granwork/linear/orbit.py and harmonic.py)")


def _load(name, path):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


hb_main = _load("hb_main", os.path.join(PREV, "granwork/linear/harmonic.py"))
_src = open(os.path.join(PREV, "granwork/linear/orbit.py")).read().replace(
    "from granwork.linear import discrete, harmonic, packing as linear",
    "from granwork.linear import discrete, packing as linear\nimport hb_main as harmonic")
orbit_main = type(sys)("orbit_main")
sys.modules["orbit_main"] = orbit_main
exec(compile(_src, "orbit_main", "exec"), orbit_main.__dict__)


def use(mod):
    """Make ``mod`` (orbit_main or granwork.linear.orbit) the orbit module the MD engine calls."""
    gl.orbit = mod
    mde.orbit = mod
    mod._CACHE.clear()


def whole_evaluations():
    """What ab_main.py and ab_eval.py share: (the study's truths, omegas 10 and 20, an MD engine,
    {"off", "previous", "current": (orbit module, model)}), every variant warmed up on the first
    published material."""
    import json
    import granwork.linear.orbit as orbit_now
    from granwork.evaluation import evaluate, make_engine
    from granwork.system.material import from_dict
    from granwork.system.model import model_for
    db = json.load(open(os.path.join(os.path.dirname(os.path.abspath(__file__)), "truths.json")))
    omegas = [10.0, 20.0]
    eng = make_engine("lammps")
    op, off = model_for("accurate", orbit_start="opening"), model_for("accurate", orbit_start="off")
    variants = {"off": (orbit_now, off), "previous": (orbit_main, op), "current": (orbit_now, op)}
    m0 = from_dict(db["published"][0]["material"])
    for mod, model in variants.values():
        use(mod)
        evaluate(m0, model, omegas, eng)
    return db, omegas, eng, variants
