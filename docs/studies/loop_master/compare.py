# python compare.py DIR_A DIR_B : journal, checkpoint, run.h5 identical but wall-clock seconds
import json, re, sys
from pathlib import Path
import h5py, numpy as np
a, b = Path(sys.argv[1]), Path(sys.argv[2])
ok = True
def mask(obj):
    if isinstance(obj, dict):
        return {k: ("<s>" if k in ("seconds", "journal_bytes") else mask(v)) for k, v in obj.items()}
    if isinstance(obj, list):
        return [mask(v) for v in obj]
    return obj
for name in sorted(p.name for p in a.iterdir()):
    pa, pb = a / name, b / name
    if name.endswith(".h5"):
        fa, fb = h5py.File(pa, "r"), h5py.File(pb, "r")
        na, nb = [], []
        fa.visit(na.append); fb.visit(nb.append)
        if na != nb:
            print("h5 names differ", name); ok = False
        for n in na:
            oa, ob = fa[n], fb[n]
            if dict(oa.attrs) .keys() != dict(ob.attrs).keys() or any(str(oa.attrs[k]) != str(ob.attrs[k]) for k in oa.attrs):
                print("attrs differ", n); ok = False
            if isinstance(oa, h5py.Dataset):
                if n.split("/")[-1].endswith("seconds"):
                    if oa.shape != ob.shape: print("shape", n); ok = False
                    continue
                x, y = oa[()], ob[()]
                if oa.dtype != ob.dtype or oa.shape != ob.shape or oa.chunks != ob.chunks or oa.compression != ob.compression:
                    print("meta differ", n, oa.dtype, ob.dtype, oa.shape, ob.shape); ok = False
                elif x.dtype.kind == "f":
                    if x.tobytes() != y.tobytes(): print("data differ", n); ok = False
                elif not np.array_equal(x, y):
                    print("data differ", n); ok = False
        print(name, "h5 compared", len(na), "objects")
    elif name.endswith(".log"):
        la = [re.sub(r"^\S+ \S+ ", "", l) for l in pa.read_text().splitlines()]
        lb = [re.sub(r"^\S+ \S+ ", "", l) for l in pb.read_text().splitlines()]
        la = [re.sub(r"\(\S+/s\).*", "", l) for l in la]; lb = [re.sub(r"\(\S+/s\).*", "", l) for l in lb]
        print(name, "log lines", len(la), "same (masked)" if la == lb else "DIFFER"); ok &= la == lb
    else:
        ta, tb = pa.read_bytes(), pb.read_bytes()
        try:
            lines_a = [json.loads(l) for l in ta.splitlines()]; lines_b = [json.loads(l) for l in tb.splitlines()]
            same = [mask(x) for x in lines_a] == [mask(x) for x in lines_b]
            # and the text itself with seconds masked
            sub = lambda t: re.sub(rb'"(seconds|journal_bytes)":[-0-9.e]+', b'"S":S', t); ra, rb_ = sub(ta), sub(tb)
            same_text = ra == rb_
            print(name, len(ta), len(tb), "json same" if same else "JSON DIFFER", "text same" if same_text else "TEXT DIFFER")
            ok &= same and same_text
        except Exception as e:
            print(name, "bytes", "same" if ta == tb else "DIFFER", e); ok &= ta == tb
print("ALL SAME" if ok else "DIFFERENT")
