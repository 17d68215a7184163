import json, numpy as np, time
from granwork.system.material import load_materials
from granwork.measure.objectives import parse_objectives
from granwork.commands.common import model_from_args
from granwork import cli
from granwork.design.polish import _Problem
from granwork.design.multistart import opening_penalty
m = load_materials("tests/data/single_nand_seed1.json")[0][0]
args = cli.build_parser().parse_args(["polish", "tests/data/single_nand_seed1.json"])
model = model_from_args(args, m)
objs = parse_objectives("nand@10,nand@20", "--objectives")
p = _Problem(m, model, objs)
pen = opening_penalty(p, 0.0)
for l in open('docs/studies/polish_corner/log.jsonl'):
    d = json.loads(l)
    if 'k' not in d: continue
    k = np.array(d['k'])
    g = p.linear_gains(k, False)[0]
    lin = np.abs(p.targets - g).max()
    print(d['seed'], d['kw'], 'MD', d['minimax'], 'lin', round(lin, 4), 'open', round(pen(k), 3), 'at10', int((k>9.999).sum()), 'at1', int((k<1.001).sum()))
t=time.process_time()
for i in range(200): p.linear_gains(np.random.uniform(1,10,len(k)), False)
print('gains ms', (time.process_time()-t)/200*1000)
t=time.process_time()
for i in range(100): p.linear_gains(np.random.uniform(1,10,len(k)), True)
print('gains+jac ms', (time.process_time()-t)/100*1000, 'n', len(k))
