"""Linear worst gain error (nand@10, nand@20) of each untie result before and after rounding to the 0.1 grid,
and how many touching equal pairs the rounding creates: what the grid search starts from."""
import glob, json, sys
import numpy as np
from granwork.design.polish import _Problem, snap
from granwork.linear import packing as linear
from granwork.measure.objectives import parse_objectives
from granwork.system.material import from_dict
from granwork.system.model import model_for

for f in sorted(glob.glob(sys.argv[1])):
    d = json.load(open(f))
    m = from_dict(d["material"])
    p = _Problem(m, model_for(), parse_objectives("nand@10,nand@20"))
    k = np.asarray(m.k)
    ks = snap(k, 0.1)
    pos = p.linear.relax(p.at(ks), p.model).relaxed
    i, j, *_ = linear.contacts(pos, m.lattice.diameter, m.lattice.lx, m.lattice.ly)
    e = lambda kk: float(np.abs(p.targets - p.linear_gains(kk, False)[0]).max())
    print(f.split("/")[-1], f"md_F={d['md']['after']['F']:.2f} linear_cont={e(k):.3f} linear_snapped={e(ks):.3f} "
          f"tied_contacts_after_snap={int(np.sum(ks[i] == ks[j]))} tied_before={int(np.sum(k[i] == k[j]))}")
