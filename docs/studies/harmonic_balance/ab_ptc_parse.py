import re, sys, glob, collections
d = sys.argv[1] if len(sys.argv) > 1 else '/tmp/ab_ptc'
pat = re.compile(r"^(\S+)\s+(\d+) cpu\s+(\d+) ms \| w10 err (\S+) est (\S+) (\S+) \| w20 err (\S+) est (\S+) (\S+)")
res = {}
for side in ("old", "new"):
    cpu = collections.defaultdict(list); acc = {}
    for f in sorted(glob.glob(f"{d}/{side}.*.txt")):
        for line in open(f):
            mm = pat.match(line)
            if mm:
                key = (mm[1], int(mm[2])); cpu[key].append(int(mm[3])); acc[key] = (mm[4], mm[5], mm[6], mm[7], mm[8], mm[9])
    res[side] = (cpu, acc)
(co, ao), (cn, an) = res["old"], res["new"]
sets = collections.OrderedDict()
for key in co: sets.setdefault(key[0], []).append(key)
for s, keys in sets.items():
    mo = [min(co[k]) for k in keys]; mn = [min(cn[k]) for k in keys]
    print(f"{s:10s} cpu min-of-rounds mean/max old {sum(mo)/len(mo):.0f}/{max(mo)} new {sum(mn)/len(mn):.0f}/{max(mn)}")
    for k, a, b in zip(keys, mo, mn):
        if ao[k] != an[k] or a > 200 or b > 200:
            print(f"   {k}: old {a} ms {ao[k]}  new {b} ms {an[k]}")
held = [k for s in sets if s not in ("tune",) and s != "fold9012" for k in sets[s]]
print("over 200 (published+held..held6): old", sum(min(co[k]) > 200 for k in held), "new", sum(min(cn[k]) > 200 for k in held), "of", len(held))
