"""Tuning probe: the polish CLI with the multistart's linear_steps set to STEPS (default 300): with
--untie a descent runs ~190 SLP iterations, so only 55-80 of the 200 hops fit in the time.
Usage: python steps_variant.py STEPS ARGV..."""
import sys

from granwork import cli
from granwork.design import multistart as MS

steps = int(sys.argv[1])
real = MS.polish_multistart
MS.polish_multistart = lambda *a, **kw: real(*a, **{**kw, "linear_steps": steps})
sys.exit(cli.main(sys.argv[2:]))
