#!/usr/bin/env python3
"""tandem against CasADi+IPOPT, side by side, on the same instances at the same accuracy.

Run from the repository root::

    .venv/bin/python tools/bench_side_by_side.py [--repeats 20] [--instances A.json B.json ...]
        [--out-dir out/bench_side_by_side] [--json SUMMARY.json] [--no-build]
        [--ipopt-threads 1] [--ipopt-warm-primal-only] [--no-flops] [--rti-cycles 100]

Default instances: ``host-sim/tests/data/standstill.json`` and the four criterion bench instances
``tests/benches/data/random_00{0..3}.json`` (``tools/make_instances.py --count 4 --seed 3``).

Per instance, two modes; in each, the two solvers one after the other (never concurrently), each
``--repeats`` times from the same start, timed inside the solver process:

``cold``
    tandem: ``tandem-sim solve INST --repeat R --max-iter 100 --tol 1e-8`` (its cold start).
    IPOPT: ``ipopt_reference.py INST --repeat R --tol 1e-8`` (its default start; max_iter 3000).
``warm`` (one closed-loop step)
    The previous cycle is the cold problem solved to convergence by tandem: its plan gives the
    next problem (``shift_instance``: exactly ``Problem::shifted(&plan.x[1])``) and the warm
    start (``shift_solution``: the plan moved up one stage, last rows repeated, ``x[0]`` the new
    measurement).  Both solvers start from this same shifted primal.
    tandem: ``--warm`` with it.  tandem's ``--warm`` uses the primal only: its duals and slacks
    are re-initialized (``Nmpc::set_trajectory``; the closed-loop ``Start::Shifted``, which keeps
    the shifted duals too, is measured by ``cargo bench -p tandem-tests --bench nmpc``, group warm*).
    IPOPT: ``--warm`` with the same primal plus IPOPT's own multipliers from its cold solve,
    shifted the same way (``shift_multipliers``), which switches on IPOPT's warm-start options
    (``warm_start_init_point``, ``mu_init 1e-6``, bound pushes 1e-9; see ipopt_reference.py).
    ``--ipopt-warm-primal-only`` drops the multipliers.

``rti`` (real-time iteration)
    tandem: ``solve INST --closed-loop C --mode rti``: C cycles on the instance's own model, each one
    interior-point step from the shifted plan and duals (not a converged solve); its median per cycle
    against IPOPT's warm solve of the ``warm`` row.

Besides the times, per tandem row: ms per iteration (median / iterations), and, unless ``--no-flops``,
the linear algebra's counted MFLOP of one solve (``tandem-sim`` built with ``--features flops`` into
``target/flops``: every kernel counts what it executes) over the median, as GFLOP/s and as a fraction of
one core's FMA peak measured by ``cargo bench -p tandem-core --bench linalg`` (ten 4-wide FMA chains).

Times are wall-clock per solve call: tandem's ``solve`` (release build) and IPOPT's ``solver(...)``
call (CasADi SX virtual machine, MUMPS; building the NLP is not timed).  IPOPT runs with one
OpenBLAS/OpenMP thread by default (``--ipopt-threads``), as tandem runs on one core; left free it
takes ~1.5 cores on this 2-core machine and is no faster.  The ratio is IPOPT's median
over tandem's.  The relative cost difference is ``(J_tandem - J_ipopt) / |J_ipopt|``.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import re
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.normpath(os.path.join(HERE, ".."))
DEFAULT_INSTANCES = [
    "host-sim/tests/data/standstill.json",
    "tests/benches/data/random_000.json",
    "tests/benches/data/random_001.json",
    "tests/benches/data/random_002.json",
    "tests/benches/data/random_003.json",
]
TOL = 1e-8
TANDEM_MAX_ITER = 100

NX_BODY = 12
NX, NU = 36, 34
NU_ROBOT = 17
N_DYN, N_COUPLING, N_FRICTION = NX, 10, 32


# ----------------------------------------------------------------------------
# Shifting one closed-loop sample
# ----------------------------------------------------------------------------

def shift_instance(inst: dict, x0_next: list[float]) -> dict:
    """The same task one sample later, exactly as ``Problem::shifted(&x0_next)``.

    ``x0`` <- ``x0_next``; ``xref`` rows moved up one, the last extrapolated along its last step
    (``2 xref[N] - xref[N-1]`` of the old rows); ``contacts`` and ``feet`` moved up one with the
    last stage repeated, its footholds (every leg of robot i) moved in x and y by robot i's last
    reference step ``xref[N] - xref[N-1]`` (old rows; robot i's position at state offset 12 i).
    Model and obstacles unchanged.  Keep in step with ``Problem::shifted`` in core/src/problem.rs: the
    criterion bench's ``warm_converged`` costs (Rust shift) must equal the tandem ``warm`` costs here.
    """
    nxt = copy.deepcopy(inst)
    xref = [list(map(float, r)) for r in inst["xref"]]
    N = len(inst["contacts"])
    last = [2.0 * a - b for a, b in zip(xref[N], xref[N - 1])]
    nxt["x0"] = [float(v) for v in x0_next]
    nxt["xref"] = xref[1:] + [last]
    nxt["contacts"] = copy.deepcopy(inst["contacts"][1:] + [inst["contacts"][-1]])
    feet_last = [[[float(v) for v in foot] for foot in robot] for robot in inst["feet"][-1]]
    for i, robot in enumerate(feet_last):
        o = NX_BODY * i
        for foot in robot:
            for c in range(2):
                foot[c] += xref[N][o + c] - xref[N - 1][o + c]
    nxt["feet"] = copy.deepcopy(inst["feet"][1:]) + [feet_last]
    return nxt


def shift_rows(rows: list) -> list:
    """Rows moved up one, the last repeated."""
    return [list(r) for r in rows[1:]] + [list(rows[-1])]


def shift_solution(res: dict, x0_next: list[float]) -> dict:
    """A result file's plan shifted one stage: x and u moved up (last repeated), x[0] = x0_next."""
    x = shift_rows(res["x"])
    x[0] = [float(v) for v in x0_next]
    return {"x": x, "u": shift_rows(res["u"])}


def shift_multipliers(lam_g: list[float], lam_x: list[float], inst_next: dict, n_obs: int,
                      N: int) -> tuple[list[float], list[float]]:
    """IPOPT's multipliers (ipopt_reference.py layout) shifted one stage for the next problem.

    ``lam_g`` = [36 initial state | per stage k: 36 dynamics, 10 coupling, 32 friction,
    3 n_obs barrier].  New stage blocks k = old k+1 (the last repeated).  The new initial-state
    multiplier is the old dynamics k = 0 block: both rows enter the stationarity of the same state
    (now x_0, before x_1) with +I.  ``lam_x`` (w = [x0, u0, ..., xN]) blocks move up the same way;
    it is kept only for stance fz (the only bounded variables that are not fixed) that were stance
    before too, and zeroed elsewhere (unbounded or fixed in the new problem, or a new bound).
    """
    nb = N_DYN + N_COUPLING + N_FRICTION + 3 * n_obs
    lg = np.asarray(lam_g, dtype=float)
    assert lg.size == NX + N * nb, (lg.size, NX + N * nb)
    blocks = [lg[NX + k * nb: NX + (k + 1) * nb] for k in range(N)]
    new_blocks = blocks[1:] + [blocks[-1]]
    lg_new = np.concatenate([blocks[0][:N_DYN]] + new_blocks)

    lx = np.asarray(lam_x, dtype=float)
    step = NX + NU
    xs = [lx[k * step: k * step + NX] for k in range(N + 1)]
    us = [lx[k * step + NX: (k + 1) * step] for k in range(N)]
    xs_new = xs[1:] + [xs[-1]]
    us_new = [u.copy() for u in us[1:] + [us[-1]]]
    contacts = inst_next["contacts"]
    for k in range(N):
        # New stage k came from old stage k+1 (the last from old N-1), whose contacts it has.
        keep = np.zeros(NU, dtype=bool)
        for i in range(2):
            for j in range(4):
                if contacts[k][i][j]:
                    keep[NU_ROBOT * i + 3 * j + 2] = True
        us_new[k][~keep] = 0.0
    parts = []
    for k in range(N):
        parts += [xs_new[k] * 0.0, us_new[k]]   # states are unbounded: their lam_x is 0
    parts.append(xs_new[N] * 0.0)
    return lg_new.tolist(), np.concatenate(parts).tolist()


# ----------------------------------------------------------------------------
# Running the solvers
# ----------------------------------------------------------------------------

def run(cmd: list[str], ok_codes=(0,), env: dict | None = None) -> subprocess.CompletedProcess:
    p = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, env=env)
    if p.returncode not in ok_codes:
        sys.stderr.write(f"command failed ({p.returncode}): {' '.join(cmd)}\n{p.stdout}\n{p.stderr}\n")
        raise SystemExit(2)
    return p


def tandem_binary() -> str:
    target = os.environ.get("CARGO_TARGET_DIR", os.path.join(REPO, "target"))
    return os.path.join(target, "release", "tandem-sim")


def flops_binary() -> str:
    """``tandem-sim`` built with the core's flop counter (feature ``flops``), in its own target folder."""
    target = os.environ.get("CARGO_TARGET_DIR", os.path.join(REPO, "target"))
    return os.path.join(target, "flops", "release", "tandem-sim")


def counted_mflop(inst: str, warm: str | None = None) -> float:
    """The linear algebra's counted MFLOP of one solve (the flops build; its own times are not used)."""
    cmd = [flops_binary(), "solve", inst, "--max-iter", str(TANDEM_MAX_ITER), "--tol", repr(TOL)]
    if warm:
        cmd += ["--warm", warm]
    out = run(cmd).stdout
    m = re.search(r"linear algebra, counted: ([0-9.]+) MFLOP per solve", out)
    if not m:
        sys.stderr.write(f"no flop count in the output of {' '.join(cmd)}:\n{out}\n")
        raise SystemExit(2)
    return float(m.group(1))


def fma_peak_gflops() -> float | None:
    """One core's FMA peak as the core's linalg bench measures it (ten independent 4-wide FMA chains)."""
    out = run(["cargo", "bench", "-q", "-p", "tandem-core", "--bench", "linalg", "--", "no-criterion-group"]).stdout
    m = re.search(r"FMA peak \(.*\): ([0-9.]+) GFLOP/s", out)
    return float(m.group(1)) if m else None


def rti_cycles(inst: str, cycles: int) -> dict:
    """tandem's real-time iteration on the instance's own model: ``--closed-loop`` cycles, one
    interior-point step each from the shifted plan and duals (``--mode rti``)."""
    out = run([tandem_binary(), "solve", inst, "--max-iter", "10", "--tol", repr(TOL),
               "--closed-loop", str(cycles), "--mode", "rti"]).stdout
    m = re.search(r"closed loop, \d+ warm cycles: iterations \[([0-9, ]*)\]\n  solve ms: median ([0-9.]+)"
                  r"  mean ([0-9.]+)  p99 ([0-9.]+)", out)
    if not m:
        sys.stderr.write(f"no closed-loop timing in:\n{out}\n")
        raise SystemExit(2)
    its = [int(v) for v in m.group(1).split(",") if v.strip()]
    return {"median": float(m.group(2)), "p99": float(m.group(4)), "iterations": max(its) if its else 0}


def solve_tandem(inst: str, out: str, repeats: int, warm: str | None = None) -> dict:
    cmd = [tandem_binary(), "solve", inst, "--repeat", str(repeats), "--max-iter", str(TANDEM_MAX_ITER),
           "--tol", repr(TOL), "--json", out]
    if warm:
        cmd += ["--warm", warm]
    run(cmd)
    with open(out, encoding="utf-8") as fh:
        return json.load(fh)


def blas_env(threads: int) -> dict | None:
    """The environment for IPOPT: OpenBLAS/OpenMP limited to ``threads`` (0: left as it is)."""
    if threads <= 0:
        return None
    env = dict(os.environ)
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env[var] = str(threads)
    return env


IPOPT_THREADS = 1


def solve_ipopt(inst: str, out: str, repeats: int, warm: str | None = None) -> dict:
    cmd = [sys.executable, os.path.join(HERE, "ipopt_reference.py"), inst, "--repeat", str(repeats),
           "--tol", repr(TOL), "--out", out, "--quiet"]
    if warm:
        cmd += ["--warm", warm]
    run(cmd, ok_codes=(0, 1), env=blas_env(IPOPT_THREADS))   # 1: solved, not converged (file says so)
    with open(out, encoding="utf-8") as fh:
        return json.load(fh)


def write_json(path: str, obj: dict) -> None:
    with open(path, "w", encoding="utf-8") as fh:
        json.dump(obj, fh, indent=1)
        fh.write("\n")


def uptime() -> str:
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    except OSError:
        with open("/proc/loadavg", encoding="utf-8") as fh:
            return "loadavg " + fh.read().strip()


# ----------------------------------------------------------------------------
# Table
# ----------------------------------------------------------------------------

def row_of(name: str, mode: str, t: dict, i: dict, mflop: float | None = None,
           peak: float | None = None) -> dict:
    """One table row; ``mflop``: the counted linear algebra of tandem's solve, for its GFLOP/s and the
    fraction of the FMA ``peak``."""
    tm, im = t["solve_ms"], i["solve_ms"]
    gflops = mflop / tm["median"] if mflop is not None and tm["median"] > 0 else None
    return {
        "instance": name, "mode": mode,
        "tandem": {"median_ms": tm["median"], "p99_ms": tm["p99"], "iterations": t["iterations"],
                   "ms_per_iteration": tm["median"] / max(t["iterations"], 1),
                   "mflop": mflop, "gflops": gflops,
                   "fraction_of_peak": gflops / peak if gflops is not None and peak else None,
                   "status": t["status"], "cost": t["cost"], "max_violation": t.get("max_violation")},
        "ipopt": {"median_ms": im["median"], "p99_ms": im["p99"], "iterations": i["iterations"],
                  "status": i["status"], "cost": i["cost"], "max_violation": i.get("max_violation")},
        "ratio_of_medians": im["median"] / tm["median"] if tm["median"] > 0 else float("inf"),
        "rel_cost_diff": (t["cost"] - i["cost"]) / abs(i["cost"]) if t.get("cost") is not None else None,
    }


def status_mark(s: str) -> str:
    return "" if s == "converged" else f" ({s})"


def print_table(rows: list[dict]) -> None:
    head = (f"{'instance':<12} {'mode':<5} | {'tandem med':>10} {'p99':>8} {'it':>3} {'ms/it':>6} "
            f"{'GFLOP/s':>7} {'peak':>5} | {'IPOPT med':>10} {'p99':>8} {'it':>3} | {'ratio':>6} | "
            f"{'rel cost diff':>13}")
    print(head)
    print("-" * len(head))
    for r in rows:
        t, i = r["tandem"], r["ipopt"]
        gf = f"{t['gflops']:>7.2f}" if t.get("gflops") is not None else f"{'-':>7}"
        pk = f"{100 * t['fraction_of_peak']:>4.0f}%" if t.get("fraction_of_peak") is not None else f"{'-':>5}"
        rc = f"{r['rel_cost_diff']:>+13.2e}" if r["rel_cost_diff"] is not None else f"{'-':>13}"
        print(f"{r['instance']:<12} {r['mode']:<5} | {t['median_ms']:>10.3f} {t['p99_ms']:>8.3f} "
              f"{t['iterations']:>3} {t['ms_per_iteration']:>6.3f} {gf} {pk} | "
              f"{i['median_ms']:>10.3f} {i['p99_ms']:>8.3f} {i['iterations']:>3} | "
              f"{r['ratio_of_medians']:>5.1f}x | {rc}"
              f"{status_mark(t['status']).replace('(', '(tandem ')}"
              f"{status_mark(i['status']).replace('(', '(ipopt ')}")
    for mode in ("cold", "warm", "rti"):
        rs = [r["ratio_of_medians"] for r in rows if r["mode"] == mode]
        if rs:
            g = float(np.exp(np.mean(np.log(rs))))
            print(f"{mode}: ratio of medians min {min(rs):.1f}x, geometric mean {g:.1f}x, max {max(rs):.1f}x")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="tandem vs CasADi+IPOPT, cold and warm, same instances, "
                                             "same tolerance.")
    ap.add_argument("--repeats", type=int, default=20, help="timed solves per case (default 20)")
    ap.add_argument("--instances", nargs="+", default=DEFAULT_INSTANCES,
                    help="instance files (default: standstill + the 4 criterion bench instances)")
    ap.add_argument("--out-dir", default=os.path.join(REPO, "out", "bench_side_by_side"),
                    help="where the instance, warm-start and result files go")
    ap.add_argument("--json", help="also write the table as JSON here")
    ap.add_argument("--no-build", action="store_true", help="skip `cargo build --release -p tandem-sim`")
    ap.add_argument("--ipopt-threads", type=int, default=1,
                    help="OpenBLAS/OpenMP threads for IPOPT (default 1, like tandem; 0: unrestricted)")
    ap.add_argument("--ipopt-warm-primal-only", action="store_true",
                    help="warm-start IPOPT from the shifted primal only (no multipliers)")
    ap.add_argument("--no-flops", action="store_true",
                    help="skip the flop count (the flops build of tandem-sim) and the FMA peak (the linalg bench)")
    ap.add_argument("--rti-cycles", type=int, default=100,
                    help="closed-loop cycles of the rti row (default 100; 0: no rti row)")
    args = ap.parse_args(argv)
    if args.repeats < 1:
        ap.error("--repeats must be >= 1")
    global IPOPT_THREADS
    IPOPT_THREADS = args.ipopt_threads

    if not args.no_build:
        print("building: cargo build --release -p tandem-sim", flush=True)
        run(["cargo", "build", "--release", "-p", "tandem-sim"])
    if not os.path.exists(tandem_binary()):
        print(f"error: {tandem_binary()} not found", file=sys.stderr)
        return 2
    peak = None
    if not args.no_flops:
        print("building: cargo build --release -p tandem-sim --features flops (the flop counter)", flush=True)
        target = os.environ.get("CARGO_TARGET_DIR", os.path.join(REPO, "target"))
        run(["cargo", "build", "--release", "-p", "tandem-sim", "--features", "flops",
             "--target-dir", os.path.join(target, "flops")])
        print("measuring the FMA peak: cargo bench -p tandem-core --bench linalg", flush=True)
        peak = fma_peak_gflops()
        print(f"FMA peak: {peak} GFLOP/s", flush=True)
    os.makedirs(args.out_dir, exist_ok=True)
    load_before = uptime()
    print(f"load before: {load_before}", flush=True)
    t_start = time.time()

    rows = []
    for path in args.instances:
        inst_path = os.path.abspath(path)
        if not os.path.exists(inst_path) and not os.path.isabs(path):
            inst_path = os.path.join(REPO, path)   # the defaults are relative to the repository root
        name = os.path.splitext(os.path.basename(inst_path))[0]
        with open(inst_path, encoding="utf-8") as fh:
            inst = json.load(fh)
        N = int(inst["model"]["horizon"])
        n_obs = len(inst["obstacles"])
        d = os.path.join(args.out_dir, name)
        os.makedirs(d, exist_ok=True)

        # Cold.
        t_cold = solve_tandem(inst_path, os.path.join(d, "tandem_cold.json"), args.repeats)
        i_cold = solve_ipopt(inst_path, os.path.join(d, "ipopt_cold.json"), args.repeats)
        mflop = None if args.no_flops else counted_mflop(inst_path)
        rows.append(row_of(name, "cold", t_cold, i_cold, mflop, peak))
        print(f"{name} cold: tandem {t_cold['solve_ms']['median']:.3f} ms, "
              f"IPOPT {i_cold['solve_ms']['median']:.3f} ms", flush=True)

        # Warm: one closed-loop step from tandem's converged plan.
        x0_next = t_cold["x"][1]
        nxt = shift_instance(inst, x0_next)
        next_path = os.path.join(d, "next.json")
        write_json(next_path, nxt)
        warm = shift_solution(t_cold, x0_next)
        warm_t = os.path.join(d, "warm_tandem.json")
        write_json(warm_t, warm)
        warm_i = dict(warm)
        if not args.ipopt_warm_primal_only:
            warm_i["lam_g"], warm_i["lam_x"] = shift_multipliers(i_cold["lam_g"], i_cold["lam_x"], nxt,
                                                                 n_obs, N)
        warm_i_path = os.path.join(d, "warm_ipopt.json")
        write_json(warm_i_path, warm_i)
        t_warm = solve_tandem(next_path, os.path.join(d, "tandem_warm.json"), args.repeats, warm_t)
        i_warm = solve_ipopt(next_path, os.path.join(d, "ipopt_warm.json"), args.repeats, warm_i_path)
        mflop = None if args.no_flops else counted_mflop(next_path, warm_t)
        rows.append(row_of(name, "warm", t_warm, i_warm, mflop, peak))
        print(f"{name} warm: tandem {t_warm['solve_ms']['median']:.3f} ms, "
              f"IPOPT {i_warm['solve_ms']['median']:.3f} ms", flush=True)

        # Real-time iteration: one step per closed-loop cycle on the model, against IPOPT's warm solve.
        if args.rti_cycles > 0:
            r = rti_cycles(inst_path, args.rti_cycles)
            t_rti = {"solve_ms": {"median": r["median"], "p99": r["p99"]}, "iterations": r["iterations"],
                     "status": "rti", "cost": None}
            rows.append(row_of(name, "rti", t_rti, i_warm))
            print(f"{name} rti: tandem {r['median']:.3f} ms per cycle", flush=True)

    load_after = uptime()
    print()
    print(f"repeats {args.repeats} per case; tol {TOL:g} for both; tandem max_iter {TANDEM_MAX_ITER}, "
          f"IPOPT max_iter 3000; times in ms per solve; ratio = IPOPT median / tandem median")
    print("warm = one closed-loop step: next problem = Problem::shifted(tandem plan x[1]), both started from "
          "the same shifted primal;")
    print("  tandem --warm: primal only (duals and slacks re-initialized);")
    print("  IPOPT --warm: " + ("primal only" if args.ipopt_warm_primal_only else
                                "primal + its own cold-solve multipliers shifted one stage "
                                "(warm_start_init_point, mu_init 1e-6)"))
    print(f"IPOPT BLAS/OpenMP threads: {args.ipopt_threads or 'unrestricted'}; tandem: 1 thread")
    if args.rti_cycles > 0:
        print(f"rti = tandem's real-time iteration, {args.rti_cycles} closed-loop cycles on the instance's own "
              "model (solve --closed-loop --mode rti: one step per cycle, not a converged solve), against "
              "IPOPT's warm solve above")
    if peak:
        print(f"ms/it = tandem median / iterations; GFLOP/s = its linear algebra's counted MFLOP (the flops "
              f"build) over the median; peak = of the measured FMA peak, {peak:.1f} GFLOP/s")
    print()
    print_table(rows)
    print()
    print(f"load before: {load_before}")
    print(f"load after:  {load_after}  (run took {time.time() - t_start:.0f} s, {os.cpu_count()} CPUs)")
    print(f"files: {args.out_dir}")
    if args.json:
        write_json(args.json, {"repeats": args.repeats, "tol": TOL, "load_before": load_before,
                               "fma_peak_gflops": peak,
                               "load_after": load_after,
                               "ipopt_threads": args.ipopt_threads,
                               "ipopt_warm": "primal" if args.ipopt_warm_primal_only else "primal+duals",
                               "rows": rows})
    bad = [r for r in rows if r["tandem"]["status"] not in ("converged", "rti")
           or r["ipopt"]["status"] != "converged"]
    if bad:
        print("not converged: " + ", ".join(f"{r['instance']}/{r['mode']}" for r in bad))
    return 0


if __name__ == "__main__":
    sys.exit(main())
