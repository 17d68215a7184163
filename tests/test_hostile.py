"""Bad and hostile input: every bad case is one stderr line naming the field, exit status 2, no
traceback and nothing written; no field of a material file can put a LAMMPS command in an input.

The bad cases run as subprocesses (the real command line), a few at a time, once per module.
"""
import json
import math
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from granwork.commands.render import material_inputs
from granwork.md import render
from granwork.errors import InputError
from granwork.system.material import from_dict, materials_from_json, parse_json_text
from granwork.system.model import model_for

GOOD = {"stiffness": [5.0] * 30, "input1": 7, "input2": 20}


def mat(**changes):
    d = dict(GOOD)
    for k, v in changes.items():
        if v is _DROP:
            d.pop(k, None)
        else:
            d[k] = v
    return json.dumps(d)


_DROP = object()
K30 = [5.0] * 30


def raw_stiffness(text):  # a stiffness list with one raw JSON token in it
    return '{"stiffness": [' + ", ".join(["5"] * 29 + [text]) + '], "input1": 7, "input2": 20}'


# (id, file content or None, command args, field named in the message)
# Placeholders: {f} the case's file, {good} a valid material, {out} the --out folder (must stay absent),
# {run} a run folder prepared by the case's kind (see _prepare_run).
MATERIAL_FILES = [
    ("short-stiffness", mat(stiffness=[5.0] * 29), "stiffness"),
    ("long-stiffness", mat(stiffness=[5.0] * 31), "stiffness"),
    ("empty-stiffness", mat(stiffness=[]), "stiffness"),
    ("stiffness-string", mat(stiffness="5" * 30), "stiffness"),
    ("stiffness-object", mat(stiffness={"0": 5}), "stiffness"),
    ("stiffness-nested", mat(stiffness=[[5.0]] * 30), "stiffness[0]"),
    ("stiffness-str-value", mat(stiffness=["5"] + K30[1:]), "stiffness[0]"),
    ("stiffness-null", mat(stiffness=[None] + K30[1:]), "stiffness[0]"),
    ("stiffness-bool", mat(stiffness=[True] + K30[1:]), "stiffness[0]"),
    ("stiffness-low", mat(stiffness=[0.999] + K30[1:]), "stiffness[0]"),
    ("stiffness-high", mat(stiffness=K30[:29] + [10.0001]), "stiffness[29]"),
    ("stiffness-negative", mat(stiffness=K30[:29] + [-5]), "stiffness[29]"),
    ("stiffness-NaN", raw_stiffness("NaN"), "not valid JSON"),
    ("stiffness-Infinity", raw_stiffness("Infinity"), "not valid JSON"),
    ("stiffness--Infinity", raw_stiffness("-Infinity"), "not valid JSON"),
    ("stiffness-1e999", raw_stiffness("1e999"), "stiffness[29]"),
    ("stiffness-huge-int", raw_stiffness("1" + "0" * 400), "stiffness[29]"),
    ("missing-stiffness", mat(stiffness=_DROP), "stiffness"),
    ("missing-input1", mat(input1=_DROP), "input1"),
    ("missing-input2", mat(input2=_DROP), "input2"),
    ("input1-float", mat(input1=7.0), "input1"),
    ("input1-bool", mat(input1=True), "input1"),
    ("input1-string", mat(input1="7"), "input1"),
    ("input1-null", mat(input1=None), "input1"),
    ("input1-negative", mat(input1=-1), "input1"),
    ("input1-past-end", mat(input1=30), "input1"),
    ("input1-huge", mat(input1=10 ** 30), "input1"),
    ("input1-list", mat(input1=[7]), "input1"),
    ("input2-float", mat(input2=20.5), "input2"),
    ("input2-bool", mat(input2=False), "input2"),
    ("input1-is-source", mat(input1=3), "input1"),
    ("input1-is-output", mat(input1=27), "input1"),
    ("input2-is-source", mat(input2=3), "input2"),
    ("inputs-equal", mat(input2=7), "input2"),
    ("output-is-source", mat(output=3), "output"),
    ("source-is-output", mat(source=27), "output"),
    ("source-float", mat(source=3.0), "source"),
    ("output-bool", mat(output=True), "output"),
    ("output-past-end", mat(output=30), "output"),
    ("rows-bool", mat(rows=True), "rows"),
    ("rows-one", mat(rows=1), "rows"),
    ("rows-huge", mat(rows=201), "rows"),
    ("cols-float", mat(cols=6.0), "cols"),
    ("cols-zero", mat(cols=0), "cols"),
    ("rows-mismatch", mat(rows=6), "stiffness"),
    ("omega-zero", mat(omega=0), "omega"),
    ("omega-negative", mat(omega=-10), "omega"),
    ("omega-string", mat(omega="10"), "omega"),
    ("omega-bool", mat(omega=True), "omega"),
    ("omega-huge-int", mat(omega=10 ** 400), "omega"),
    ("omega-1e999", mat(omega=_DROP)[:-1] + ', "omega": 1e999}', "omega"),
    ("omega-above-nyquist", mat(omega=5000.0), "--omega"),
    ("phase-string", mat(phase="0"), "phase"),
    ("phase-huge-int", mat(phase=10 ** 400), "phase"),
    ("phase-Infinity", mat(phase=_DROP)[:-1] + ', "phase": Infinity}', "not valid JSON"),
    ("typo-key", mat(stifness=K30), "stifness"),
    ("typo-key-Input1", mat(Input1=7), "Input1"),
    ("duplicate-key", '{"stiffness": ' + json.dumps(K30) + ', "input1": 7, "input1": 8, "input2": 20}', "input1"),
    ("top-list", json.dumps([GOOD]), "material"),
    ("top-number", "5", "material"),
    ("top-string", '"material"', "material"),
    ("top-null", "null", "material"),
    ("empty-file", "", "empty"),
    ("whitespace-file", " \n\t\n", "empty"),
    ("truncated-json", mat()[:-10], "not valid JSON"),
    ("trailing-garbage", mat() + "}", "not valid JSON"),
    ("not-json", "stiffness = 5", "not valid JSON"),
    ("binary-file", b"\x89PNG\r\n\x1a\n\x00\x00\xff\xfe", "not a UTF-8"),
    ("nul-bytes", "\x00" * 64, "not valid JSON"),
    ("latin1-file", mat(comment="caf\u00e9").replace("\\u00e9", "\u00e9").encode("latin-1"), "not a UTF-8"),
    ("batch-empty", '{"materials": []}', "materials"),
    ("batch-not-list", '{"materials": {"a": 1}}', "materials"),
    ("batch-bad-member", json.dumps({"materials": [GOOD, dict(GOOD, input1=3)]}), "materials[1].input1"),
    ("batch-member-not-object", json.dumps({"materials": [GOOD, 5]}), "materials[1]"),
    ("batch-member-typo", json.dumps({"materials": [dict(GOOD, inptu2=3)]}), "materials[0].inptu2"),
]
MISSING = "/nonexistent/granwork/m.json"


def _material_cases():
    cases = []
    for cid, content, field in MATERIAL_FILES:
        cases.append((f"evaluate:{cid}", content, ["evaluate", "{f}", "--engine", "linear"], field))
    # the same files through the other readers (a sample of them: each reader shares the validator)
    for cid, content, field in MATERIAL_FILES[::4]:
        cases.append((f"render:{cid}", content, ["render", "{f}", "--out", "{out}"], field))
        cases.append((f"batch:{cid}", content, ["evaluate", "--batch", "{f}", "--engine", "linear"], field))
    for cmd in ("render", "response", "sweep", "map", "robustness", "modes"):
        extra = ["--snr=0:10:10"] if cmd == "robustness" else []
        cases.append((f"{cmd}:missing-file", None, [cmd, MISSING, "--out", "{out}", *extra], "no such file"))
        cases.append((f"{cmd}:folder", None, [cmd, "{dir}", "--out", "{out}", *extra], "is a folder"))
        cases.append((f"{cmd}:typo", mat(inptu1=3), [cmd, "{f}", "--out", "{out}", *extra], "inptu1"))
        cases.append((f"{cmd}:nan", raw_stiffness("NaN"), [cmd, "{f}", "--out", "{out}", *extra], "not valid JSON"))
        cases.append((f"{cmd}:empty", "", [cmd, "{f}", "--out", "{out}", *extra], "empty"))
        cases.append((f"{cmd}:batch-of-two", json.dumps({"materials": [GOOD, GOOD]}),
                      [cmd, "{f}", "--out", "{out}", *extra], "holds 2 materials"))
    cases.append(("evaluate:missing-file", None, ["evaluate", MISSING], "no such file"))
    cases.append(("evaluate:batch-missing", None, ["evaluate", "--batch", MISSING], "no such file"))
    cases.append(("evaluate:no-material", None, ["evaluate"], "MATERIAL"))
    cases.append(("evaluate:both", None, ["evaluate", "{good}", "--batch", "{good}"], "--batch"))
    return cases


# Model options shared by the simulating commands: (args, field)
MODEL_OPTIONS = [
    (["--omega", "0"], "--omega"), (["--omega", "-1"], "--omega"), (["--omega", "nan"], "--omega"),
    (["--omega", "inf"], "--omega"), (["--omega", "abc"], "--omega"), (["--omega", "1e999"], "--omega"),
    (["--omega", "5000"], "--omega"), (["--omega", ""], "--omega"),
    (["--amplitude", "0"], "--amplitude"), (["--amplitude", "nan"], "--amplitude"),
    (["--amplitude", "0.2"], "--amplitude"), (["--amplitude", "-1e-3"], "--amplitude"),
    (["--phase", "nan"], "--phase"), (["--phase", "inf"], "--phase"), (["--phase", "x"], "--phase"),
    (["--dt", "0"], "--dt"), (["--dt", "-0.1"], "--dt"), (["--dt", "1"], "--dt"), (["--dt", "nan"], "--dt"),
    (["--steps", "0"], "--steps"), (["--steps", "-5"], "--steps"), (["--steps", "50"], "--steps"),
    (["--steps", "1e4"], "--steps"), (["--steps", "1.5"], "--steps"), (["--steps", "many"], "--steps"),
    (["--damping", "0"], "--damping"), (["--damping", "inf"], "--damping"), (["--damping", "-1"], "--damping"),
    (["--fidelity", "best"], "--fidelity"), (["--engine", "gpu"], "--engine"),
    (["--contact", "hertz"], "--contact"), (["--mixing", "mean"], "--mixing"),
    (["--damping-scheme", "rk4"], "--damping-scheme"), (["--spectral", "wavelet"], "--spectral"),
]


def _option_cases():
    cases = []
    for args, field in MODEL_OPTIONS:
        cases.append((f"evaluate{' '.join(args)}", None, ["evaluate", "{good}", *args], field))
    for cmd in ("render", "response", "sweep", "map", "robustness", "modes", "bench"):
        opts = MODEL_OPTIONS[::3] if cmd != "render" else MODEL_OPTIONS[::2]
        for args, field in opts:
            if cmd in ("sweep", "map", "bench") and args[0] == "--omega":
                continue  # these take --omegas instead
            if cmd == "bench":
                base = ["bench", "speed", "--materials", "2"]
            else:
                base = [cmd, "{good}", "--out", "{out}"] + (["--snr=0:10:10"] if cmd == "robustness" else [])
            cases.append((f"{cmd}{' '.join(args)}", None, base + args, field))
    more = [
        (["evaluate", "{good}", "--omegas", "0", "10"], "--omegas"),
        (["evaluate", "{good}", "--omegas", "abc"], "--omegas"),
        (["evaluate", "{good}", "--omegas", "10", "nan"], "--omegas"),
        (["evaluate", "{good}", "--omegas", "10", "20", "--omega", "10"], "--omegas"),
        (["evaluate", "{good}", "--simultaneous"], "--simultaneous"),
        (["evaluate", "{good}", "--omegas", "10", "10", "--simultaneous"], "--simultaneous"),
        (["evaluate", "{good}", "--omegas", "10", "6000"], "--omega"),
        (["evaluate", "--from-dumps", "/nonexistent/dir"], "no such file"),
        (["evaluate", "--from-dumps", "{dir}"], "granwork.json"),
        (["evaluate", "{good}", "--colour", "red"], "--colour"),
        (["evaluate", "{good}", "--omeg", "10"], "--omeg"),
        (["render", "{good}"], "--out"),
        (["render", "{good}", "--out", "{out}", "--omegas", "-1"], "--omegas"),
        (["render", "{good}", "--out", "{out}", "--engine", "linear"], "--engine"),
        (["render", "{good}", "--out", "{file}/sub"], "--out"),
        (["render", "{good}", "--out", "{file}"], "--out"),
        (["sweep", "{good}", "--out", "{out}", "--omegas", "5:1"], "--omegas"),
        (["sweep", "{good}", "--out", "{out}", "--omegas", "a:b"], "--omegas"),
        (["sweep", "{good}", "--out", "{out}", "--omegas", "1:54:0"], "--omegas"),
        (["sweep", "{good}", "--out", "{out}", "--omegas", "1:54:-1"], "--omegas"),
        (["sweep", "{good}", "--out", "{out}", "--omegas", "1:1e9:1e-9"], "--omegas"),
        (["sweep", "{good}", "--out", "{out}", "--omegas", "nan:10"], "--omegas"),
        (["sweep", "{good}", "--out", "{out}", "--omegas", "0:10"], "--omegas"),
        (["sweep", "{good}", "--out", "{out}", "--omegas", "1:2:3:4"], "--omegas"),
        (["sweep", "{good}", "--out", "{out}", "--omegas", "1:6000:100"], "--omega"),
        (["sweep", "{good}", "--out", "{out}", "--omegas", "5:30", "--peak-prominence", "nan"], "--peak-prominence"),
        (["sweep", "{good}", "--out", "{out}", "--omegas", "5:30", "--peak-prominence", "-1"], "--peak-prominence"),
        (["sweep", "{good}", "--out", "{out}", "--format", "gif"], "--format"),
        (["map", "{good}", "--out", "{out}", "--omegas", "10", "20", "30"], "--omegas"),
        (["map", "{good}", "--out", "{out}", "--omegas", "10", "10"], "--omegas"),
        (["map", "{good}", "--out", "{out}", "--omegas", "0"], "--omegas"),
        (["map", "{good}"], "--out"),
        (["robustness", "{good}", "--out", "{out}"], "--snr"),
        (["robustness", "{good}", "--out", "{out}", "--snr=0:10"], "--snr"),
        (["robustness", "{good}", "--out", "{out}", "--snr=0:10:0"], "--snr"),
        (["robustness", "{good}", "--out", "{out}", "--snr=10:0:1"], "--snr"),
        (["robustness", "{good}", "--out", "{out}", "--snr=x:y:z"], "--snr"),
        (["robustness", "{good}", "--out", "{out}", "--snr=0:10:10", "--trials", "0"], "--trials"),
        (["robustness", "{good}", "--out", "{out}", "--snr=0:10:10", "--trials", "-1"], "--trials"),
        (["robustness", "{good}", "--out", "{out}", "--snr=0:10:10", "--trials", "two"], "--trials"),
        (["robustness", "{good}", "--out", "{out}", "--snr=0:10:10", "--trials", "1.5"], "--trials"),
        (["robustness", "{good}", "--out", "{out}", "--snr=0:10:10", "--seed", "-1"], "--seed"),
        (["robustness", "{good}", "--out", "{out}", "--snr=0:10:10", "--seed", "x"], "--seed"),
        (["modes", "{good}", "--out", "{out}", "--source", "both", "--engine", "linear"], "--source"),
        (["modes", "{good}", "--out", "{out}", "--source", "fem"], "--source"),
        (["bench", "speed", "--materials", "0"], "--materials"),
        (["bench", "speed", "--materials", "1"], "--materials"),
        (["bench", "speed", "--materials", "-3"], "--materials"),
        (["bench", "speed", "--materials", "ten"], "--materials"),
        (["bench", "speed", "--materials", "2", "--seed", "x"], "--seed"),
        (["bench", "speed", "--materials", "2", "--omegas", "0"], "--omegas"),
        (["bench", "speed", "--materials", "2", "--omegas", "6000"], "--omega"),
        (["bench", "speedy"], "what"),
        (["bench"], "what"),
        (["frobnicate"], "frobnicate"),
        (["summary"], "RUN"),
        (["summary", "/nonexistent/run"], "RUN"),
        (["summary", "{dir}"], "RUN"),
        (["summary", "{run:truncated-h5}"], "RUN"),
        (["summary", "{run:garbage-h5}"], "RUN"),
        (["summary", "{run:empty-h5}"], "RUN"),
        (["summary", "{run:ok}", "--best", "/nonexistent/dir/best.json"], "--best"),
        (["plot", "/nonexistent/run", "--out", "{out}"], "RUN"),
        (["plot", "{run:garbage-h5}", "--out", "{out}"], "RUN"),
        (["plot", "{run:truncated-h5}", "--out", "{out}"], "RUN"),
        (["plot", "{dir}", "--out", "{out}"], "RUN"),
        (["plot", "{run:ok}"], "--out"),
    ]
    cases += [(" ".join(a), None, a, f) for a, f in more]
    return cases


EVOLVE = ["evolve", "--engine", "linear", "--quiet", "--out", "{out}"]
EVOLVE_SMALL = EVOLVE + ["--population", "4", "--generations", "1"]


def _evolve_cases():
    opts = [
        (["--population", "0"], "--population"), (["--population", "1"], "--population"),
        (["--population", "-4"], "--population"), (["--population", "ten"], "--population"),
        (["--population", "4.0"], "--population"), (["--population", "true"], "--population"),
        (["--generations", "0"], "--generations"), (["--generations", "-1"], "--generations"),
        (["--generations", "x"], "--generations"), (["--generations", "1e3"], "--generations"),
        (["--workers", "0"], "--workers"), (["--workers", "-2"], "--workers"), (["--workers", "two"], "--workers"),
        (["--seed", "-1"], "--seed"), (["--seed", "1.5"], "--seed"), (["--seed", "abc"], "--seed"),
        (["--rows", "1"], "--rows"), (["--rows", "201"], "--rows"), (["--cols", "x"], "--cols"),
        (["--output", "30"], "--output"), (["--source", "-1"], "--source"), (["--output", "3"], "--output"),
        (["--source", "27"], "output"),
        (["--objectives", ""], "objectives"), (["--objectives", "nand@"], "objectives"),
        (["--objectives", "nand@abc"], "objectives"), (["--objectives", "nand@nan"], "objectives"),
        (["--objectives", "nand@inf"], "objectives"), (["--objectives", "nand@-10"], "objectives"),
        (["--objectives", "nope@10"], "objectives"), (["--objectives", "nand@10,nand@10"], "objectives"),
        (["--objectives", "nand@6000"], "--omega"),
        (["--evolve", "mass"], "--evolve"), (["--omega-range", "5,1"], "--omega-range"),
        (["--omega-range", "a,b"], "--omega-range"), (["--omega-range", "nan,10"], "--omega-range"),
        (["--omega-range", "1,2,3"], "--omega-range"), (["--evolve", "omega", "--omega-range", "1,6000"], "--omega"),
        (["--name", "../escape"], "--name"), (["--name", ""], "--name"), (["--name", ".hidden"], "--name"),
        (["--engine", "gpu"], "--engine"), (["--omega", "nan"], "--omega"), (["--amplitude", "0.5"], "--amplitude"),
        (["--dt", "1"], "--dt"), (["--steps", "10"], "--steps"), (["--damping", "0"], "--damping"),
        (["--phase", "inf"], "--phase"), (["--out", "{file}/run"], "--out"), (["--out", "/proc/granwork-x"], "--out"),
        (["--out", "{nonempty}"], "--out"), (["--resume", "/nonexistent/run"], "--resume"),
        (["--resume", "{dir}"], "--resume"),
    ]
    cases = [("evolve" + " ".join(a), None, EVOLVE_SMALL + a, f) for a, f in opts]
    toml = [
        ("toml-broken", "population = [\n", "not valid TOML"),
        ("toml-duplicate", "population = 4\npopulation = 5\n", "not valid TOML"),
        ("toml-binary", b"\x00\xff\xfe\x01", "TOML"),
        ("toml-latin1", "name = 'caf\u00e9'\n".encode("latin-1"), "not a UTF-8"),
        ("toml-typo", "populaton = 4\n", "populaton"),
        ("toml-population-zero", "population = 0\n", "population"),
        ("toml-population-neg", "population = -3\n", "population"),
        ("toml-population-str", "population = \"4\"\n", "population"),
        ("toml-population-float", "population = 4.0\n", "population"),
        ("toml-population-bool", "population = true\n", "population"),
        ("toml-population-nan", "population = nan\n", "population"),
        ("toml-generations-zero", "generations = 0\n", "generations"),
        ("toml-generations-inf", "generations = inf\n", "generations"),
        ("toml-workers-zero", "workers = 0\n", "workers"),
        ("toml-seed-neg", "seed = -1\n", "seed"),
        ("toml-engine", "engine = \"gpu\"\n", "engine"),
        ("toml-fidelity", "fidelity = 3\n", "fidelity"),
        ("toml-objectives-type", "objectives = 5\n", "objectives"),
        ("toml-objectives-bad", "objectives = [\"nand@ten\"]\n", "objectives"),
        ("toml-name-slash", "name = \"a/b\"\n", "name"),
        ("toml-out-type", "out = 5\n", "out"),
        ("toml-lattice-type", "lattice = 5\n", "lattice"),
        ("toml-lattice-typo", "[lattice]\nrow = 5\n", "lattice.row"),
        ("toml-lattice-rows-float", "[lattice]\nrows = 5.0\n", "lattice.rows"),
        ("toml-lattice-output-range", "[lattice]\noutput = 30\n", "lattice.output"),
        ("toml-lattice-output-source", "[lattice]\noutput = 3\n", "lattice.output"),
        ("toml-evolve-typo", "[evolve]\nomegas = true\n", "evolve.omegas"),
        ("toml-evolve-bool", "[evolve]\nphase = \"yes\"\n", "evolve.phase"),
        ("toml-omega-range-nan", "[evolve]\nomega_range = [nan, 10.0]\n", "evolve.omega_range"),
        ("toml-omega-range-len", "[evolve]\nomega_range = [1.0]\n", "evolve.omega_range"),
        ("toml-omega-sigma", "[evolve]\nomega_sigma = -1.0\n", "evolve.omega_sigma"),
        ("toml-model-typo", "[model]\nomgea = 10.0\n", "model.omgea"),
        ("toml-model-omega-nan", "[model]\nomega = nan\n", "model.omega"),
        ("toml-model-omega-inf", "[model]\nomega = inf\n", "model.omega"),
        ("toml-model-dt-zero", "[model]\ndt = 0.0\n", "model.dt"),
        ("toml-model-dt-unstable", "[model]\ndt = 1.0\n", "--dt"),
        ("toml-model-steps-float", "[model]\nsteps = 1e4\n", "model.steps"),
        ("toml-model-contact", "[model]\ncontact = \"hertz\"\n", "model.contact"),
        ("toml-model-rounding", "[model]\nrounding = 99\n", "model.rounding"),
        ("toml-model-table", "[model.omega]\nx = 1\n", "model.omega"),
    ]
    for cid, content, field in toml:
        cases.append((f"evolve:{cid}", content, ["evolve", "{f}", "--out", "{out}", "--quiet"], field))
    cases.append(("evolve:toml-missing", None, ["evolve", "/nonexistent/x.toml", "--out", "{out}"], "no such"))
    cases.append(("evolve:toml-folder", None, ["evolve", "{dir}", "--out", "{out}"], "is a folder"))
    resume = [
        ("resume-corrupt-checkpoint", "corrupt-checkpoint", "--resume"),
        ("resume-empty-checkpoint", "empty-checkpoint", "--resume"),
        ("resume-binary-checkpoint", "binary-checkpoint", "--resume"),
        ("resume-foreign-checkpoint", "foreign-checkpoint", "--resume"),
        ("resume-checkpoint-list", "list-checkpoint", "--resume"),
        ("resume-checkpoint-missing-keys", "partial-checkpoint", "--resume"),
        ("resume-checkpoint-bad-population", "bad-population-checkpoint", "--resume"),
        ("resume-checkpoint-bad-experiment", "bad-experiment-checkpoint", "--resume"),
        ("resume-garbage-journal", "garbage-journal", "--resume"),
        ("resume-short-journal", "short-journal", "--resume"),
        ("resume-missing-journal", "missing-journal", "--resume"),
        ("resume-journal-other-generation", "mismatched-journal", "--resume"),
        ("resume-with-experiment", "ok", "--resume"),
    ]
    for cid, kind, field in resume:
        args = ["evolve", "--resume", f"{{run:{kind}}}", "--quiet"]
        if cid == "resume-with-experiment":
            args.insert(1, "{f}")
        cases.append((f"evolve:{cid}", "population = 4\n" if cid == "resume-with-experiment" else None, args, field))
    cases.append(("evolve:resume-change-seed", None, ["evolve", "--resume", "{run:ok}", "--seed", "3"], "--seed"))
    cases.append(("evolve:resume-change-out", None, ["evolve", "--resume", "{run:ok}", "--out", "{out}"], "--out"))
    cases.append(("evolve:resume-fewer-generations", None,
                  ["evolve", "--resume", "{run:ok}", "--generations", "1"], "--generations"))
    return cases


CASES = _material_cases() + _option_cases() + _evolve_cases()


# --- preparing the files a case needs ---------------------------------------------------------

_RUN_TEMPLATE = {}


def _template_run(root: Path) -> Path:
    """One real, finished, small linear run (population 4, 2 generations), made once."""
    if "path" not in _RUN_TEMPLATE:
        path = root / "template-run"
        subprocess.run([sys.executable, "-m", "granwork.cli", "evolve", "--engine", "linear", "--population", "4",
                        "--generations", "2", "--quiet", "--out", str(path)], check=True, capture_output=True,
                       timeout=120)
        _RUN_TEMPLATE["path"] = path
    return _RUN_TEMPLATE["path"]


def _prepare_run(kind: str, template: Path, dest: Path) -> Path:
    import shutil
    shutil.copytree(template, dest)
    ck, jr, h5 = dest / "checkpoint.json", dest / "journal.jsonl", dest / "run.h5"
    state = json.loads(ck.read_text())
    if kind == "corrupt-checkpoint":
        ck.write_text(ck.read_text()[:100])
    elif kind == "empty-checkpoint":
        ck.write_text("")
    elif kind == "binary-checkpoint":
        ck.write_bytes(b"\xff\xfe\x00\x01" * 16)
    elif kind == "foreign-checkpoint":
        ck.write_text(json.dumps({"format": "something else", "generation": 2}))
    elif kind == "list-checkpoint":
        ck.write_text("[1, 2, 3]")
    elif kind == "partial-checkpoint":
        ck.write_text(json.dumps({k: state[k] for k in ("format", "version", "experiment")}))
    elif kind == "bad-population-checkpoint":
        state["population"][0]["material"]["input1"] = "shell rm -rf /"
        ck.write_text(json.dumps(state))
    elif kind == "bad-experiment-checkpoint":
        state["experiment"]["population"] = 0
        ck.write_text(json.dumps(state))
    elif kind == "garbage-journal":
        jr.write_bytes(b"\x00garbage\n" * (state["journal_bytes"] // 9 + 1))
    elif kind == "short-journal":
        jr.write_bytes(jr.read_bytes()[: state["journal_bytes"] // 2])
    elif kind == "missing-journal":
        jr.unlink()
    elif kind == "mismatched-journal":
        lines = jr.read_bytes().splitlines(keepends=True)
        state["journal_bytes"] = len(b"".join(lines[:-1]))
        ck.write_text(json.dumps(state))
    elif kind == "truncated-h5":
        h5.write_bytes(h5.read_bytes()[:2000])
    elif kind == "garbage-h5":
        h5.write_bytes(b"\x00garbage" * 300)
    elif kind == "empty-h5":
        h5.write_bytes(b"")
    return dest


def _snapshot(root: Path) -> set:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


def _run_case(case, root: Path, template: Path, runner):
    cid, content, args, field = case
    d = root / "".join(c if c.isalnum() else "_" for c in cid)[:80]
    d.mkdir(parents=True)
    (d / "m.json").write_text(json.dumps(GOOD))
    (d / "folder").mkdir()
    (d / "afile").write_text("x")
    (d / "nonempty").mkdir()
    (d / "nonempty" / "keep.txt").write_text("keep")
    f = d / "case.input"
    if content is not None:
        f.write_bytes(content if isinstance(content, bytes) else content.encode())
    out = d / "out"
    argv = []
    for a in args:
        if a.startswith("{run:"):
            a = str(_prepare_run(a[5:-1], template, d / "run"))
        a = (a.replace("{f}", str(f)).replace("{good}", str(d / "m.json")).replace("{out}", str(out))
             .replace("{dir}", str(d / "folder")).replace("{file}", str(d / "afile"))
             .replace("{nonempty}", str(d / "nonempty")))
        argv.append(a)
    before = _snapshot(d)
    run_before = {p: (d / p).read_bytes() for p in before if (d / p).is_file() and p.startswith("run/")}
    res = runner(argv, d)
    after = _snapshot(d)
    run_after = {p: (d / p).read_bytes() for p in after if (d / p).is_file() and p.startswith("run/")}
    return res, after - before, out.exists(), run_before == run_after


def _subprocess(argv, cwd):
    """``python -m granwork.cli ARGS``: (exit status, stdout, stderr); None on a hang."""
    try:
        p = subprocess.run([sys.executable, "-m", "granwork.cli", *argv], cwd=cwd, capture_output=True, text=True,
                           timeout=90, env=dict(os.environ, MPLBACKEND="Agg"))
        return p.returncode, p.stdout, p.stderr
    except subprocess.TimeoutExpired:
        return None, "", "timed out: the bad input was accepted and the command ran"


# A fork server: one process imports granwork once, then forks a child per case that runs the
# command line's entry point exactly as `python -m granwork.cli` does (an uncaught exception
# prints its traceback and exits 1). The cases are real separate processes at a fraction of the
# start-up cost; `-m slow` runs every case with a fresh interpreter as well.
FORK_SERVER = r"""
import json, os, sys, time, traceback, signal
from granwork import cli
cli.build_parser()  # imports every command module
import h5py, matplotlib, matplotlib.pyplot, scipy.sparse.linalg, tomllib  # what the commands import lazily
import granwork.evaluation, granwork.linear.packing, granwork.figures.analysis, granwork.evolution.loop, granwork.evolution.runstore, granwork.bench.speed
for line in sys.stdin:
    req = json.loads(line)
    sys.stdout.flush(); sys.stderr.flush()
    pid = os.fork()
    if pid == 0:
        code = 1
        try:
            os.chdir(req["cwd"])
            out = os.open(req["stdout"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
            err = os.open(req["stderr"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
            os.dup2(out, 1); os.dup2(err, 2)
            sys.argv = ["granwork", *req["argv"]]
            try:
                code = cli.main(req["argv"])
            except SystemExit as e:
                code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
                if not isinstance(e.code, int) and e.code is not None:
                    print(e.code, file=sys.stderr)
            except BaseException:
                traceback.print_exc()
                code = 1
            sys.stdout.flush(); sys.stderr.flush()
        finally:
            os._exit(code)
    deadline = time.time() + req["timeout"]
    status = None
    while time.time() < deadline:
        done, st = os.waitpid(pid, os.WNOHANG)
        if done:
            status = os.waitstatus_to_exitcode(st)
            break
        time.sleep(0.005)
    else:
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
    sys.__stdout__.write(json.dumps(status) + "\n")
    sys.__stdout__.flush()
"""


class ForkServer:
    def __init__(self, scratch: Path):
        self.scratch = scratch
        self.p = subprocess.Popen([sys.executable, "-c", FORK_SERVER], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                  text=True, env=dict(os.environ, MPLBACKEND="Agg"))
        self.n = 0

    def __call__(self, argv, cwd):
        self.n += 1
        out, err = self.scratch / f"{id(self)}-{self.n}.out", self.scratch / f"{id(self)}-{self.n}.err"
        self.p.stdin.write(json.dumps({"argv": argv, "cwd": str(cwd), "stdout": str(out), "stderr": str(err),
                                       "timeout": 90}) + "\n")
        self.p.stdin.flush()
        status = json.loads(self.p.stdout.readline())
        res = (status, out.read_text(errors="replace"), err.read_text(errors="replace"))
        if status is None:
            res = (None, "", "timed out: the bad input was accepted and the command ran")
        return res

    def close(self):
        self.p.stdin.close()
        self.p.wait(timeout=30)


def _run_all(root: Path, subprocesses: bool) -> dict:
    template = _template_run(root)
    scratch = root / "io"
    scratch.mkdir()
    servers = [] if subprocesses else [ForkServer(scratch) for _ in range(2)]
    try:
        if subprocesses:
            with ThreadPoolExecutor(max_workers=3) as pool:
                futures = {c[0]: pool.submit(_run_case, c, root / "cases", template, _subprocess) for c in CASES}
                return {k: f.result() for k, f in futures.items()}
        with ThreadPoolExecutor(max_workers=len(servers)) as pool:
            chunks = [CASES[i::len(servers)] for i in range(len(servers))]
            parts = pool.map(lambda sc: {c[0]: _run_case(c, root / "cases", template, sc[0]) for c in sc[1]},
                             zip(servers, chunks))
            return {k: v for part in parts for k, v in part.items()}
    finally:
        for s in servers:
            s.close()


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    return _run_all(tmp_path_factory.mktemp("bad"), subprocesses=False)


def test_case_ids_unique():
    ids = [c[0] for c in CASES]
    assert len(ids) == len(set(ids))


@pytest.mark.subprocess  # the cases run in forked children of two server processes
@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_bad_input_one_line_exit_2_nothing_written(results, case):
    _check_case(results, case)


@pytest.fixture(scope="module")
def results_fresh_interpreters(tmp_path_factory):
    return _run_all(tmp_path_factory.mktemp("bad-fresh"), subprocesses=True)


@pytest.mark.slow
@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_bad_input_in_fresh_interpreters(results_fresh_interpreters, case):
    _check_case(results_fresh_interpreters, case)


def _check_case(results, case):
    (code, stdout, stderr), created, out_exists, run_untouched = results[case[0]]
    field = case[3]
    lines = stderr.strip().splitlines()
    assert "Traceback" not in stderr, stderr
    assert code == 2, f"exit {code}: {stderr}"
    assert len(lines) == 1, stderr
    assert lines[0].startswith("granwork: error: ") and field in lines[0], lines[0]
    assert not out_exists, "the --out folder was made"
    assert not created, f"files written: {sorted(created)}"
    assert run_untouched, "the run folder was changed"
    assert stdout == ""


# --- validators: property-based ----------------------------------------------------------------

finite_in = st.floats(min_value=1.0, max_value=10.0, allow_nan=False)
junk = st.one_of(st.none(), st.booleans(), st.text(max_size=5), st.lists(st.integers(), max_size=2),
                 st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
                 st.floats(allow_nan=True, allow_infinity=True).filter(lambda v: not (1 <= v <= 10)),
                 st.integers().filter(lambda v: not (1 <= v <= 10)))


@settings(max_examples=200, deadline=None)
@given(ks=st.lists(finite_in, min_size=30, max_size=30), i=st.integers(0, 29), j=st.integers(0, 29))
def test_valid_materials_round_trip(ks, i, j):
    d = {"stiffness": ks, "input1": i, "input2": j}
    if i == j or {i, j} & {3, 27}:
        with pytest.raises(InputError):
            from_dict(d)
        return
    m = from_dict(d)
    assert from_dict(json.loads(json.dumps(m.to_dict()))) == m


@settings(max_examples=300, deadline=None)
@given(pos=st.integers(0, 29), bad=junk)
def test_any_bad_stiffness_value_is_named(pos, bad):
    ks = [5.0] * 30
    ks[pos] = bad
    with pytest.raises(InputError) as err:
        from_dict({"stiffness": ks, "input1": 7, "input2": 20})
    assert err.value.field == f"stiffness[{pos}]"


@settings(max_examples=300, deadline=None)
@given(key=st.sampled_from(["input1", "input2", "source", "output", "rows", "cols", "omega", "phase"]),
       bad=st.one_of(st.none(), st.booleans(), st.text(max_size=4), st.lists(st.integers(), max_size=2),
                     st.floats(allow_nan=True, allow_infinity=True), st.integers(-10 ** 40, 10 ** 40)))
def test_any_field_any_value_is_accepted_or_named(key, bad):
    d = dict(GOOD, **{key: bad})
    try:
        m = from_dict(d)
    except InputError as err:
        assert err.field.startswith(key) or err.field in ("stiffness", "input1", "input2", "output"), err
        return
    # accepted: then it is a sound material with finite numbers and distinct ports
    ports = {m.source_index, m.output_index, m.input1, m.input2}
    assert len(ports) == 4 and all(0 <= p < m.n for p in ports)
    assert m.omega is None or (math.isfinite(m.omega) and m.omega > 0)
    assert m.phase is None or math.isfinite(m.phase)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(text=st.one_of(st.text(max_size=200), st.binary(max_size=200).map(lambda b: b.decode("latin-1"))))
def test_arbitrary_text_is_a_material_or_an_input_error(text):
    try:
        materials_from_json(parse_json_text(text, "m.json"))
    except InputError:
        pass


# --- hostile material files: nothing but numbers reaches an input ------------------------------

HOSTILE_STRINGS = [
    "x\nshell touch PWNED", "x\r\nshell touch PWNED", "&\nshell touch PWNED", "$(touch PWNED)",
    "${touch}", "@{create_atoms}", "# comment\nshell rm -rf /", "include /etc/passwd",
    "print 'x' file PWNED", "python p here \"\"\"\nimport os\n\"\"\"", "write_dump all atom PWNED",
    "\u202e\u0000\ufeff snowman \u2603", "1e999", "NaN", "5\nshell touch PWNED",
]


def _hostile_files():
    files = []
    for s in HOSTILE_STRINGS:
        files.append(("name", dict(GOOD, name=s)))  # accepted metadata: must not reach the input
        files.append(("comment", dict(GOOD, comment=s)))
        files.append(("origin", dict(GOOD, origin={"nested": [s, {"deeper": s}]})))
        files.append(("fitness", dict(GOOD, fitness=s, age=s, gains={"00": s}, id=s)))
        files.append(("objectives", dict(GOOD, objectives=[s])))  # how it was scored: checked, refused
        files.append(("model", dict(GOOD, model={"contact": s})))
        for key in ("stiffness", "input1", "input2", "rows", "cols", "source", "output", "omega", "phase"):
            files.append((key, dict(GOOD, **{key: s})))  # refused
        files.append(("stiffness[5]", dict(GOOD, stiffness=K30[:5] + [s] + K30[6:])))
        files.append((s[:8], {**GOOD, s: 1}))  # a hostile key
    files.append(("huge", dict(GOOD, stiffness=[10 ** 308] * 30)))
    files.append(("huge-index", dict(GOOD, input1=10 ** 100)))
    files.append(("tiny", dict(GOOD, stiffness=[5e-324] * 30)))
    files.append(("nested", dict(GOOD, stiffness=[{"value": 5}] * 30)))
    files.append(("nested-ports", dict(GOOD, input1={"$ref": 7})))
    return files


HOSTILE = _hostile_files()
DUPLICATE_KEY_TEXTS = [
    '{"stiffness": %s, "input1": 7, "input2": 20, "input1": "x\\nshell touch PWNED"}' % json.dumps(K30),
    '{"stiffness": %s, "input1": 7, "input2": 20, "stiffness": "include evil.lmp"}' % json.dumps(K30),
    '{"name": "a", "name": "b\\nshell touch PWNED", "stiffness": %s, "input1": 7, "input2": 20}' % json.dumps(K30),
]


def _commands(text: str) -> set[str]:
    """The LAMMPS command words of an input: the first word of each non-comment, non-blank line,
    with '&' continuations joined (as LAMMPS reads them)."""
    words, buf = set(), ""
    for line in text.splitlines():
        if line.rstrip().endswith("&"):
            buf += line.rstrip()[:-1] + " "
            continue
        full = (buf + line).split("#", 1)[0].strip()
        buf = ""
        if full:
            words.add(full.split()[0])
    return words


DANGEROUS = {"shell", "include", "python", "print", "write_dump", "write_data", "write_restart", "write_coeff",
             "log", "jump", "label", "next", "plugin", "fix_modify python", "variable python"}


def _benign_inputs(model=None):
    m = from_dict(GOOD)
    files = material_inputs(m, model or model_for("published"), [10.0])
    return m, files


def test_benign_inputs_have_no_dangerous_commands():
    _, files = _benign_inputs()
    allowed = set()
    for name, text in files.items():
        if name.endswith(".lmp"):
            allowed |= _commands(text)
    assert not allowed & {"shell", "include", "python", "jump", "label", "next", "plugin", "log"}, allowed


def _accepted_or_refused(d):
    """The material of a hostile dict, or None if it is refused with an InputError."""
    try:
        return from_dict(d)
    except InputError:
        return None


def test_hostile_materials_in_process_render_only_benign_commands():
    m0, files0 = _benign_inputs()
    benign = {n: _commands(t) for n, t in files0.items() if n.endswith(".lmp")}
    accepted = 0
    for key, d in HOSTILE:
        m = _accepted_or_refused(d)
        if m is None:
            continue
        accepted += 1
        files = material_inputs(m, model_for("published"), [10.0])
        assert {n: _commands(t) for n, t in files.items() if n.endswith(".lmp")} == benign, key
        for n, t in files.items():
            if n.endswith(".lmp"):
                assert t == files0[n], f"{key}: a metadata field changed the rendered input"
    assert accepted >= 4 * len(HOSTILE_STRINGS)  # the metadata-only files are accepted, and harmless


@pytest.mark.lammps
def test_hostile_materials_through_the_in_process_engine(tmp_path, monkeypatch):
    """The engine's command stream (not just the written files) holds only the benign commands."""
    from granwork.md import engine as engine_mod
    from granwork.evaluation import evaluate
    monkeypatch.chdir(tmp_path)
    sent = []

    class Spy:  # every command text handed to LAMMPS, by whatever method
        def __init__(self, lmp):
            self._lmp = lmp

        def command(self, text):
            sent.append(text)
            return self._lmp.command(text)

        def commands_list(self, texts):
            sent.extend(texts)
            return self._lmp.commands_list(texts)

        def commands_string(self, text):
            sent.append(text)
            return self._lmp.commands_string(text)

        def file(self, path):
            raise AssertionError(f"the engine read a file {path}")

        def __getattr__(self, name):
            return getattr(self._lmp, name)
    eng = engine_mod.LammpsEngine()
    eng._lmp = Spy(eng.lmp)
    model = model_for("published", steps=1000)
    ev = evaluate(from_dict(GOOD), model, [10.0], engine=eng)
    assert ev.ok, ev.reason
    benign = _commands("\n".join(sent))
    for key, d in HOSTILE[:: max(1, len(HOSTILE) // 12)] + [("name", dict(GOOD, name=HOSTILE_STRINGS[0]))]:
        m = _accepted_or_refused(d)
        if m is None:
            continue
        sent.clear()
        assert evaluate(m, model, [10.0], engine=eng).ok
        assert _commands("\n".join(sent)) == benign, key
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def _render_all(root: Path, hostile, fresh: bool) -> dict:
    """Hostile files through `granwork render` (fork-server children, or fresh interpreters)."""
    cases = [(f"h{i}", json.dumps(d).encode()) for i, d in hostile]
    cases += [(f"dup{i}", t.encode()) for i, t in enumerate(DUPLICATE_KEY_TEXTS)]
    cases += [("benign", json.dumps(GOOD).encode())]
    (root / "io").mkdir()
    servers = [_subprocess] * 3 if fresh else [ForkServer(root / "io") for _ in range(2)]

    def one(case, runner):
        name, data = case
        d = root / name
        d.mkdir()
        (d / "m.json").write_bytes(data)
        code, _, err = runner(["render", "m.json", "--out", "inputs"], d)
        return name, code, err, d
    try:
        with ThreadPoolExecutor(max_workers=len(servers)) as pool:
            chunks = [cases[i::len(servers)] for i in range(len(servers))]
            parts = pool.map(lambda sc: [one(c, sc[0]) for c in sc[1]], zip(servers, chunks))
            return {name: (code, err, d) for part in parts for name, code, err, d in part}
    finally:
        for s in servers:
            if not fresh:
                s.close()


@pytest.mark.subprocess
def test_hostile_files_through_granwork_render(tmp_path):
    _check_rendered(_render_all(tmp_path, list(enumerate(h[1] for h in HOSTILE)), fresh=False))


@pytest.mark.slow
def test_hostile_files_through_granwork_render_fresh_interpreters(tmp_path):
    sample = [(i, h[1]) for i, h in enumerate(HOSTILE) if i % 5 == 0 or h[0] in ("name", "stiffness[5]")]
    _check_rendered(_render_all(tmp_path, sample, fresh=True))


def _check_rendered(hostile_render):
    code, err, d = hostile_render["benign"]
    assert code == 0, err
    benign = {p.name: _commands(p.read_text()) for p in (d / "inputs").glob("*.lmp")}
    benign_text = {p.name: p.read_text() for p in (d / "inputs").glob("*.lmp")}
    refused = accepted = 0
    for name, (code, err, d) in hostile_render.items():
        assert "Traceback" not in err, (name, err)
        assert sorted(p.name for p in d.iterdir() if p.name not in ("m.json", "inputs")) == [], name
        assert not list(d.rglob("PWNED")) and not list(Path("/tmp").glob("PWNED")), name
        if code == 2:
            refused += 1
            assert len(err.strip().splitlines()) == 1 and not (d / "inputs").exists(), (name, err)
            continue
        assert code == 0, (name, err)
        accepted += 1
        got = {p.name: p.read_text() for p in (d / "inputs").glob("*.lmp")}
        assert {n: _commands(t) for n, t in got.items()} == benign, name
        assert got == benign_text, name
    assert refused > 0 and accepted > 0


def test_duplicate_keys_are_refused():
    for text in DUPLICATE_KEY_TEXTS:
        with pytest.raises(InputError, match="duplicate key"):
            parse_json_text(text, "m.json")


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_non_finite_numbers_never_reach_a_template(value):
    with pytest.raises(ValueError):
        render._num(value)
