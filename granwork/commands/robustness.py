"""granwork robustness: gains and NAND-ness under white Gaussian noise on the input signals, mean
and spread over trials against the SNR (the paper's Fig. 13).

Noise: every step, each input carrying a 1 gets an independent Gaussian x displacement of
standard deviation sigma (the source too with --noisy-source), generated in Python from --seed
and handed to LAMMPS as numbers. SNR = 10 log10(P_signal / sigma^2) with P_signal = A^2/2;
--published-snr uses the published code's P_signal = mean of A sin(omega t) instead. Gains are
measured with the noise present (spectral estimator at omega, noisy ports in the denominator)."""
from __future__ import annotations

import argparse
import sys

from granwork.analysis.common import (material_model_omega, add_output_options, json_line, output_dir, parse_range, write_csv, write_json)
from granwork.analysis.robustness import robustness, signal_power
from granwork.md.engine import SimulationFailed
from granwork.errors import InputError
from granwork.evaluation import make_engine
from granwork.measure.score import CASES
from granwork.commands.common import add_model_options

EXAMPLES = """examples:
  granwork robustness best.json --snr=-20:50:10 --trials 10 --out figs/
  granwork robustness best.json --snr=-100:50:10 --trials 20 --published-snr --seed 7 --out figs/
  (a range starting with a minus sign needs the --snr=START:STOP:STEP form)
  granwork robustness best.json --snr 0:40:5 --trials 5 --engine linear --json --out figs/

writes: robustness.csv (snr, sigma, trial, G00..G11, fitness, nandness, failure), robustness.json
(summary per SNR), robustness.png. --json rows: one per SNR with means and standard deviations."""

MAX_TRIALS = 1000


def _trials(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--trials must be an integer in [1, {MAX_TRIALS}], got {text!r}") from None
    if not 1 <= v <= MAX_TRIALS:
        raise argparse.ArgumentTypeError(f"--trials must be an integer in [1, {MAX_TRIALS}], got {text!r}")
    return v


def _seed(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--seed must be an integer >= 0, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"--seed must be an integer >= 0, got {text!r}")
    return v


def add_parser(sub):
    p = sub.add_parser("robustness", help="gains under white Gaussian input noise against SNR (Fig. 13)",
                       description=__doc__, epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("material", help="material JSON (one material)")
    p.add_argument("--snr", required=True, metavar="START:STOP:STEP", help="SNRs in dB, both ends included")
    p.add_argument("--trials", type=_trials, default=10, help="noise realisations per SNR (default 10)")
    p.add_argument("--seed", type=_seed, default=0, help="seed of the noise (numpy SeedSequence; default 0)")
    p.add_argument("--published-snr", action="store_true",
                   help="P_signal = mean of A sin(omega t) over the run, as the published code computes it")
    p.add_argument("--noisy-source", action="store_true", help="noise on the source as well (published: inputs only)")
    add_output_options(p)
    add_model_options(p)
    return p


def run(args) -> int:
    m, model, w = material_model_omega(args)
    snrs = parse_range(args.snr, "--snr", step_required=True)
    definition = "published" if args.published_snr else "standard"
    power = signal_power(definition, model.amplitude, w, model.timestep(m.lattice), model.steps)
    if not power > 0:
        raise InputError("--published-snr", f"the published signal 'power' mean(A sin(omega t)) is {power:.3g} at "
                                            f"omega {w:g}, not > 0: its SNR is undefined there")
    out = output_dir(args.out)
    engine = make_engine(args.engine)

    def progress(i, k):
        if not args.json and sys.stderr.isatty():
            print(f"\rSNR {snrs[i]:g} dB, trial {k + 1}/{args.trials}   ", end="", file=sys.stderr, flush=True)

    try:
        rob = robustness(m, model, w, snrs, args.trials, engine, seed=args.seed, definition=definition,
                         noisy_source=args.noisy_source, progress=progress)
    except SimulationFailed as err:
        print(f"granwork robustness: the noiseless run failed: {err}", file=sys.stderr)
        return 1
    if not args.json and sys.stderr.isatty():
        print(file=sys.stderr)
    fit, nand = rob.fitness, rob.nandness
    write_csv(out / "robustness.csv",
              ["snr", "sigma", "trial", *(f"G{c}" for c in CASES), "fitness", "nandness", "failure"],
              [[s, rob.sigmas[i], k, *rob.gains[i, k], fit[i, k], nand[i, k], rob.reasons.get((i, k), "")]
               for i, s in enumerate(snrs) for k in range(args.trials)])
    summary = rob.summary()
    write_json(out / "robustness.json", {"material": m.to_dict(), "model": model.to_dict(), "engine": args.engine,
                                         "omega": w, "definition": definition, "signal_power": power,
                                         "seed": args.seed, "trials": args.trials, "noisy_source": args.noisy_source,
                                         "noiseless_gains": dict(zip(CASES, rob.noiseless)), "rows": summary})
    fig_path = None
    if not args.no_figure:
        from granwork.figures import analysis as figures
        fig_path = figures.save(figures.plot_robustness(rob, m), out, "robustness", args.format)
    if args.json:
        for r in summary:
            print(json_line({"omega": w} | r))
    else:
        for r in summary:
            g = "  ".join(f"G{c}={r['gains_mean'][c]:.3f}+-{r['gains_std'][c]:.3f}" if r["gains_mean"][c] is not None
                          else f"G{c}=n/a" for c in CASES)
            print(f"SNR {r['snr']:7g} dB (sigma {r['sigma']:.3g}): {g}  failed {r['failed']}/{r['trials']}")
        print(f"wrote {out}: robustness.csv robustness.json" + (f" {fig_path.name}" if fig_path else ""))
    return 0
