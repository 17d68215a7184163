"""Per arm of ab.txt (or any run.sh output): MD F per seed, count <= 0.05, mean worst error, grid F."""
import re, sys
rows = {}
for line in open(sys.argv[1]):
    m = re.match(r"(\S+) S=(\d+) rc=\d+ F=([\d.]+) \(([\d.]+)\) grid_F=([\d.]+) wall=(\d+)s .*descents=(\d+) chains=(\S*) load=([\d.]+)->([\d.]+)", line)
    if m:
        rows.setdefault(m[1], []).append((int(m[2]), float(m[3]), float(m[4]), float(m[5]), int(m[6]), m[7], m[8], float(m[9]), float(m[10])))
for arm, rs in rows.items():
    rs.sort()
    print(f"{arm}: seeds {' '.join(str(r[0]) for r in rs)}")
    print(f"  F {' '.join(f'{r[1]:.2f}' for r in rs)}  ({' '.join(f'{r[2]:.3f}' for r in rs)})")
    print(f"  <= 0.05: {sum(r[1] <= 0.05 for r in rs)} of {len(rs)}; mean worst error {sum(r[2] for r in rs) / len(rs):.3f}; "
          f"grid F {' '.join(f'{r[3]:.2f}' for r in rs)} (<= 0.15: {sum(r[3] <= 0.15 for r in rs)})")
    print(f"  wall {min(r[4] for r in rs)}-{max(r[4] for r in rs)} s; descents {' '.join(r[5] if not r[6] else r[6] for r in rs)}; "
          f"load {min(min(r[7], r[8]) for r in rs):.1f}-{max(max(r[7], r[8]) for r in rs):.1f}")
