#!/usr/bin/env python3
"""Per-call cost of DEAP's compiled laws against mlc's JIT on the same laws, measured in one run.

Usage: python3 benches/deap_compare.py MLC_BINARY [--per-row N] [--nodes 30] [--seed 1]

Writes the paper-set laws `mlc bench` samples (`--write-laws`), compiles each with DEAP's
`gp.compile` (a Python lambda over the protected primitives below, which compute what mlc's
operators compute), times it on 64 input vectors uniform in [-1, 1] (best of 9 passes per law,
as `mlc bench` does), then runs `mlc bench --laws` on the same file and prints both and the
ratio. Needs `pip install deap`. A benchmark, not a test: it asserts nothing.
"""
import argparse
import json
import math
import operator
import os
import random
import subprocess
import sys
import tempfile
import time

from deap import gp


def pdiv(a, b):
    return a / (math.copysign(1e-3, b) if abs(b) < 1e-3 else b)


def pexp(x):
    return math.exp(700.0 if x > 700.0 else x)


def plog(x):
    a = abs(x)
    return math.log(1e-3 if a < 1e-3 else a)


LISP_TO_DEAP = {
    "+": "add", "-": "sub", "*": "mul", "/": "pdiv",
    "sin": "sin", "cos": "cos", "exp": "pexp", "tanh": "tanh", "log": "plog",
}


def pset_for(n_inputs):
    pset = gp.PrimitiveSet("LAW", n_inputs)
    pset.renameArguments(**{f"ARG{i}": f"S{i}" for i in range(n_inputs)})
    pset.addPrimitive(operator.add, 2, name="add")
    pset.addPrimitive(operator.sub, 2, name="sub")
    pset.addPrimitive(operator.mul, 2, name="mul")
    pset.addPrimitive(pdiv, 2, name="pdiv")
    for f, name in [(math.sin, "sin"), (math.cos, "cos"), (pexp, "pexp"), (math.tanh, "tanh"),
                    (plog, "plog")]:
        pset.addPrimitive(f, 1, name=name)
    return pset


def lisp_to_deap(text):
    """`(+ S0 (sin 0.5))` -> `add(S0, sin(0.5))`."""
    tokens = text.replace("(", " ( ").replace(")", " ) ").split()
    pos = 0

    def expr():
        nonlocal pos
        tok = tokens[pos]
        pos += 1
        if tok != "(":
            return tok
        op = LISP_TO_DEAP[tokens[pos]]
        pos += 1
        args = []
        while tokens[pos] != ")":
            args.append(expr())
        pos += 1
        return f"{op}({', '.join(args)})"

    return expr()


def best_pass_ns(f, inputs, passes=9):
    best = None
    for _ in range(passes):
        t = time.perf_counter_ns()
        for x in inputs:
            try:
                f(*x)
            except (ValueError, OverflowError):  # math.sin(inf) etc.; mlc returns NaN
                pass
        dt = time.perf_counter_ns() - t
        best = dt if best is None else min(best, dt)
    return best


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("mlc")
    ap.add_argument("--per-row", type=int, default=50)
    ap.add_argument("--nodes", type=int, default=30)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--kernels", default=None, help="passed to mlc bench --kernels")
    a = ap.parse_args()
    n_inputs = 3
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "laws.lisp")
        subprocess.run([a.mlc, "bench", "--write-laws", path, "--per-row", str(a.per_row),
                        "--nodes", str(a.nodes), "--seed", str(a.seed)], check=True,
                       stdout=subprocess.DEVNULL)
        laws = [l.strip() for l in open(path) if l.strip() and not l.startswith("#")]
        pset = pset_for(n_inputs)
        rng = random.Random(a.seed)
        inputs = [[rng.uniform(-1.0, 1.0) for _ in range(n_inputs)] for _ in range(64)]
        total = 0
        for law in laws:
            tree = gp.PrimitiveTree.from_string(lisp_to_deap(law), pset)
            f = gp.compile(tree, pset)
            total += best_pass_ns(f, inputs)
        deap_ns = total / (len(laws) * len(inputs))
        cmd = [a.mlc, "bench", "--laws", path, "--json", "--calls", "50000"]
        if a.kernels:
            cmd += ["--kernels", a.kernels]
        row = json.loads(subprocess.run(cmd, check=True, capture_output=True,
                                        text=True).stdout)[0]
    load = open("/proc/loadavg").read().split()[0]
    print(f"{len(laws)} paper-set laws of ~{row['nodes']:.1f} nodes: DEAP gp.compile "
          f"{deap_ns:.0f} ns/call, mlc JIT {row['jit_ns']:.1f} ns/call (raw "
          f"{row['jit_raw_ns']:.1f}), interpreter {row['interp_ns']:.1f}; DEAP/JIT "
          f"{deap_ns / row['jit_ns']:.1f}x (load average {load})")


if __name__ == "__main__":
    sys.exit(main())
