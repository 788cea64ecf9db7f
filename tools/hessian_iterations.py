#!/usr/bin/env python3
"""What the exact Hessian would buy: interior-point iterations with and without the constraints' curvature.

tandem's solver uses a Gauss–Newton Hessian (the objective's, plus the rows' barrier terms; the dynamics',
coupling's and barrier rows' curvature left out).  Whether an exact Lagrangian Hessian would cut its
iterations is measured here on an independent interior-point solver, where only the Hessian changes:
IPOPT with its exact Hessian against IPOPT with the Gauss–Newton one (``ipopt_reference.py --hessian``),
tandem's own counts beside them.  Run from the repository root::

    .venv/bin/python tools/hessian_iterations.py [--count 20] [--seed 7] [--cycles 10]
        [--instances A.json ...] [--out-dir out/hessian_iterations] [--json SUMMARY.json] [--no-build]

Default instances: ``tools/make_instances.py --seed 7 --count 20`` (those of ``tests/tests/nmpc_vs_ipopt.rs``)
and ``host-sim/tests/data/standstill.json``.  Per instance, tol 1e-8 everywhere:

``cold``
    each solver from its default start (tandem ``solve``, IPOPT ``ipopt_reference``'s initial guess).
``closed loop``
    ``--cycles`` samples on the instance's own model: each cycle the next problem is
    ``Problem::shifted`` at the solver's own plan ``x[1]`` and the solve is warm-started from its own
    shifted solution.  tandem: ``solve --closed-loop`` (``Start::Shifted``: primal and duals).  IPOPT:
    primal and its own multipliers shifted one stage (``bench_side_by_side.shift_multipliers``;
    ``warm_start_init_point``, ``mu_init 1e-6``).

Printed: iterations per instance (cold; closed loop median and largest), the costs' largest relative
difference between the two IPOPT settings (they must find the same optimum: the exit status is 1 if they
differ by more than 1e-8, or if a solve does not converge), and the totals.  Iteration
counts do not depend on the machine's speed, so this runs anywhere.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys

import numpy as np

# One BLAS/OpenMP thread, as bench_side_by_side gives IPOPT (set before CasADi is loaded).
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.normpath(os.path.join(HERE, ".."))
sys.path.insert(0, HERE)

import bench_side_by_side as bench  # noqa: E402  (the shifts and the tandem binary)
import ipopt_reference as ipr  # noqa: E402

TOL = bench.TOL
# The two IPOPT settings solve the same problem: their costs must agree to this, relative.
COST_AGREEMENT = 1e-8
STANDSTILL = os.path.join(REPO, "host-sim", "tests", "data", "standstill.json")


def tandem_run(path: str, out: str, cycles: int) -> dict:
    """tandem's cold solve (its result file) and its closed-loop iterations per cycle."""
    cmd = [bench.tandem_binary(), "solve", path, "--max-iter", "100", "--tol", repr(TOL), "--json", out]
    if cycles > 0:
        cmd += ["--closed-loop", str(cycles)]
    stdout = bench.run(cmd).stdout
    with open(out, encoding="utf-8") as fh:
        res = json.load(fh)
    loop = []
    if cycles > 0:
        m = re.search(r"closed loop, \d+ warm cycles: iterations \[([0-9, ]*)\]", stdout)
        if not m:
            sys.stderr.write(f"no closed-loop iterations in:\n{stdout}\n")
            raise SystemExit(2)
        loop = [int(v) for v in m.group(1).split(",") if v.strip()]
    return {"cold": res["iterations"], "cold_status": res["status"], "cost": res["cost"], "loop": loop}


def ipopt_run(raw: dict, hessian: str, cycles: int) -> dict:
    """IPOPT's cold solve and its own closed loop with the given Hessian."""
    quiet = lambda *a, **k: None  # noqa: E731
    inst = ipr.parse_instance(raw)
    res = ipr.solve(inst, tol=TOL, hessian=hessian, log=quiet)
    out = {"cold": res["iterations"], "cold_status": res["status"], "cost": res["cost"], "loop": [],
           "loop_costs": [], "loop_status": []}
    N, n_obs = inst.N, len(inst.obstacles)
    cur = raw
    for _ in range(cycles):
        x0_next = res["x"][1]
        nxt = bench.shift_instance(cur, x0_next)
        warm = bench.shift_solution(res, x0_next)
        lam_g, lam_x = bench.shift_multipliers(res["lam_g"], res["lam_x"], nxt, n_obs, N)
        X, U = np.asarray(warm["x"]), np.asarray(warm["u"])
        start = {"w": ipr.stack_w(X, U), "lam_g": np.asarray(lam_g), "lam_x": np.asarray(lam_x)}
        res = ipr.solve(ipr.parse_instance(nxt), tol=TOL, warm=start, hessian=hessian, log=quiet)
        out["loop"].append(res["iterations"])
        out["loop_costs"].append(res["cost"])
        out["loop_status"].append(res["status"])
        cur = nxt
    return out


def default_instances(out_dir: str, count: int, seed: int) -> list[str]:
    d = os.path.join(out_dir, "instances")
    os.makedirs(d, exist_ok=True)
    subprocess.run([sys.executable, os.path.join(HERE, "make_instances.py"), "--out", d, "--count", str(count),
                    "--seed", str(seed)], check=True, stdout=subprocess.DEVNULL)
    return [os.path.join(d, f"random_{i:03d}.json") for i in range(count)] + [STANDSTILL]


def loop_cell(its: list[int]) -> str:
    return f"{int(np.median(its))} / {max(its)}" if its else "-"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="IPOPT with the exact and the Gauss-Newton Hessian, and tandem: "
                                             "iterations cold and in closed loop")
    ap.add_argument("--instances", nargs="+", help="instance files (default: generated, see --count/--seed)")
    ap.add_argument("--count", type=int, default=20, help="generated instances (default 20)")
    ap.add_argument("--seed", type=int, default=7, help="make_instances.py seed (default 7)")
    ap.add_argument("--cycles", type=int, default=10, help="closed-loop cycles per instance (default 10)")
    ap.add_argument("--out-dir", default=os.path.join(REPO, "out", "hessian_iterations"))
    ap.add_argument("--json", help="also write the per-instance counts as JSON here")
    ap.add_argument("--no-build", action="store_true", help="skip `cargo build --release -p tandem-sim`")
    args = ap.parse_args(argv)
    if args.count < 1 or args.cycles < 0:
        ap.error("--count must be >= 1 and --cycles >= 0")
    if not args.no_build:
        print("building: cargo build --release -p tandem-sim", flush=True)
        bench.run(["cargo", "build", "--release", "-p", "tandem-sim"])
    os.makedirs(args.out_dir, exist_ok=True)
    paths = args.instances or default_instances(args.out_dir, args.count, args.seed)

    rows = []
    for n, path in enumerate(paths, 1):
        name = os.path.splitext(os.path.basename(path))[0]
        with open(path, encoding="utf-8") as fh:
            raw = json.load(fh)
        t = tandem_run(path, os.path.join(args.out_dir, f"{name}_tandem.json"), args.cycles)
        ex = ipopt_run(raw, "exact", args.cycles)
        gn = ipopt_run(raw, "gauss-newton", args.cycles)
        costs = [(ex["cost"], gn["cost"])] + list(zip(ex["loop_costs"], gn["loop_costs"]))
        dcost = max(abs(a - b) / max(abs(a), 1e-300) for a, b in costs)
        bad = [s for s in [ex["cold_status"], gn["cold_status"], t["cold_status"]] + ex["loop_status"]
               + gn["loop_status"] if s != "converged"]
        if not dcost <= COST_AGREEMENT:
            bad.append(f"costs differ by {dcost:.1e}")
        rows.append({"instance": name, "tandem": t, "ipopt_exact": ex, "ipopt_gauss_newton": gn,
                     "cost_rel_diff_exact_vs_gn": dcost, "not_converged": bad})
        print(f"[{n}/{len(paths)}] {name}: cold tandem {t['cold']}, IPOPT exact {ex['cold']}, "
              f"IPOPT GN {gn['cold']}; closed loop (median / max) tandem {loop_cell(t['loop'])}, "
              f"exact {loop_cell(ex['loop'])}, GN {loop_cell(gn['loop'])}; costs exact vs GN {dcost:.1e}"
              + (f"; NOT CONVERGED: {bad}" if bad else ""), flush=True)

    def total(key: str, part: str) -> int:
        return sum(r[key][part] if part == "cold" else sum(r[key]["loop"]) for r in rows)

    print()
    print(f"tol {TOL:g}; closed loop: {args.cycles} cycles per instance on the instance's own model, each solver "
          "following its own plan, warm-started from its own shifted primal and duals")
    print(f"{'instance':<12} {'cold: tandem':>12} {'IPOPT exact':>12} {'IPOPT GN':>9}   "
          f"{'loop: tandem':>12} {'IPOPT exact':>12} {'IPOPT GN':>9}   {'cost diff':>9}")
    for r in rows:
        t, ex, gn = r["tandem"], r["ipopt_exact"], r["ipopt_gauss_newton"]
        print(f"{r['instance']:<12} {t['cold']:>12} {ex['cold']:>12} {gn['cold']:>9}   "
              f"{loop_cell(t['loop']):>12} {loop_cell(ex['loop']):>12} {loop_cell(gn['loop']):>9}   "
              f"{r['cost_rel_diff_exact_vs_gn']:>9.1e}")
    for part in ("cold", "loop"):
        te, ee, ge = (total(k, part) for k in ("tandem", "ipopt_exact", "ipopt_gauss_newton"))
        print(f"total {part:>4}: tandem {te}, IPOPT exact {ee}, IPOPT Gauss-Newton {ge} "
              f"(Gauss-Newton / exact = {ge / ee:.2f}; tandem / IPOPT exact = {te / ee:.2f})")
    bad = [r["instance"] for r in rows if r["not_converged"]]
    if bad:
        print("not converged, or the two IPOPT settings disagree: " + ", ".join(bad))
    if args.json:
        bench.write_json(args.json, {"tol": TOL, "cycles": args.cycles, "rows": rows})
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
