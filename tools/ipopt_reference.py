#!/usr/bin/env python3
"""Independent IPOPT reference solver for the tandem NMPC problem.

This script is an *independent* re-implementation, in Python with CasADi and
IPOPT (MUMPS), of the optimal control problem fixed in
``shared/FORMULATION.md``: two quadruped robots and a payload, each a single
rigid body (SRB), forward-Euler dynamics, acceleration-level holonomic
coupling, friction pyramids and relative-degree-2 control barrier functions.
It shares no code with the Rust crates; its purpose is to cross-check them on
problem instance files (``shared/instances/*.json``) and to produce reference
result files in the FORMULATION.md result format.

Usage::

    python tools/ipopt_reference.py INSTANCE.json [--out RESULT.json]
        [--tol 1e-8] [--max-iter K] [--warm RESULT.json] [--repeat N] [--quiet]
        [--init x0|xref] [--bound-relax-factor 0] [--ipopt-print-level 0]
        [--hessian exact|gauss-newton]

Set up the environment first with ``bash tools/setup-venv.sh`` and run it with
``.venv/bin/python``.

The problem, exactly as FORMULATION.md states it
------------------------------------------------
Decision variables (596 for N = 8)::

    w = [x_0, u_0, x_1, u_1, ..., x_{N-1}, u_{N-1}, x_N]

with x_k in R^36 (robot 1, robot 2, payload; per SRB ``(p, theta, pdot, omega)``)
and u_k in R^34 (per robot: GRFs of FR, FL, RR, RL, then ``lambda = (fx, fy, fz,
tau_x, tau_y)``).

Constraint rows ``g(w)`` in this order (804 for N = 8 and six obstacles)::

    x_0 - x_measured                         = 0        36 rows
    for k = 0..N-1:
        x_{k+1} - x_k - Ts * f(x_k, u_k)     = 0        36 rows (forward Euler)
        phi_ddot + kd phi_dot + kp phi       = 0        10 rows (robot 1, then robot 2)
        per robot, per foot FR, FL, RR, RL:             32 rows
            fx - mu fz <= 0, -fx - mu fz <= 0,
            fy - mu fz <= 0, -fy - mu fz <= 0
        psi2_k(body, obstacle)              >= 0        3 * n_obstacles rows
                                                        (bodies 1, 2, L; obstacles in file order)

Variable bounds (not rows): ``0 <= fz <= fz_max`` for stance feet; all three
force components of swing feet fixed to 0 (``lb = ub = 0``).  The four cone rows
of a swing foot are kept (they read 0 <= 0), so the row count is that of
FORMULATION.md.  Everything else is unbounded.

Cost (plain quadratic forms, no 1/2)::

    J = sum_{k=0}^{N-1} (x_k - xref_k)' Q (x_k - xref_k) + u_k' R u_k
        + (x_N - xref_N)' P (x_N - xref_N),      P = terminal_factor * Q

Default initial guess (no ``--warm``): ``x_k = x0`` for all k; ``u_k = 0`` except
``fz = (2 m_robot + m_payload) g / (number of stance feet at stage k)`` on every
stance foot.  ``--init xref`` starts the states at ``x_k = xref_k`` instead (same u).
On standstill.json: 15 iterations from the default start, 11 with ``--init xref``;
with ``--bound-relax-factor 1e-8`` (IPOPT's default) 12 and 6 (the shipped
reference result says 6); all four reach the same solution.

Result file
-----------
The FORMULATION.md fields, plus optional extras: ``lam_g`` (804) and ``lam_x``
(596) multipliers in CasADi's sign convention (grad f + J_g' lam_g + lam_x = 0),
usable with ``--warm``; ``first_solve_ms`` (time of the first of the ``--repeat``
calls, which are all included in ``solve_ms``); and ``solver`` (IPOPT return status,
IPOPT's own final scaled ``inf_pr``/``inf_du``, the largest violation per
constraint group, and what ``kkt_residual`` means).  Non-finite numbers are
written as null.

``kkt_residual`` is the infinity norm of the *unscaled* gradient of the
Lagrangian, ``|| grad f + J_g' lam_g + lam_x ||_inf``, evaluated by this script at
the returned primal-dual point.  ``max_violation`` is evaluated by this script
too: the largest violation of any row or variable bound, in its own units.

IPOPT options: tol (``--tol``, default 1e-8), max_iter, linear_solver mumps, exact
Hessian, ``bound_relax_factor`` 0 (``--bound-relax-factor``; IPOPT's default 1e-8
lets inequality rows and bounds be violated by up to 1e-8 * max(1, |bound|)),
everything else at IPOPT's defaults.  The exact feasibility matters: the
multipliers of active barrier rows are of order 1e8..1e9 (psi2 is a second
difference, so it is small in metres), and a 1e-8 relaxation of psi2 >= 0 moves
the optimal cost by ~1e-6 relative and the forces by ~3e-4 N.

Exit codes: 0 converged, 1 solved but not converged (result still written),
2 bad instance / warm-start file or bad command line.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

NX_BODY = 12          # state of one SRB: p, theta, pdot, omega
NX = 3 * NX_BODY      # global state: robot 1, robot 2, payload
NU_ROBOT = 17         # 4 feet * 3 GRF + 5 interaction wrench
NU = 2 * NU_ROBOT     # global input
LEGS = ("FR", "FL", "RR", "RL")

# Map of IPOPT return statuses to the lowercase words of the result file.
STATUS_WORDS = {
    "Solve_Succeeded": "converged",
    "Solved_To_Acceptable_Level": "acceptable",
    "Maximum_Iterations_Exceeded": "max_iterations",
    "Infeasible_Problem_Detected": "infeasible",
    "Search_Direction_Becomes_Too_Small": "search_direction_too_small",
    "Diverging_Iterates": "diverging",
    "User_Requested_Stop": "user_stop",
    "Feasible_Point_Found": "feasible_point_found",
    "Maximum_CpuTime_Exceeded": "max_cpu_time",
    "Maximum_WallTime_Exceeded": "max_wall_time",
    "Restoration_Failed": "restoration_failed",
    "Error_In_Step_Computation": "step_computation_error",
    "Not_Enough_Degrees_Of_Freedom": "too_few_degrees_of_freedom",
    "Invalid_Problem_Definition": "invalid_problem",
    "Invalid_Option": "invalid_option",
    "Invalid_Number_Detected": "invalid_number",
    "Unrecoverable_Exception": "exception",
    "NonIpopt_Exception_Thrown": "exception",
    "Insufficient_Memory": "out_of_memory",
    "Internal_Error": "internal_error",
}


class InputError(Exception):
    """A malformed instance or warm-start file; the message names the field."""


# ----------------------------------------------------------------------------
# Reading and validating files
# ----------------------------------------------------------------------------

def _field(obj: Any, key: str, path: str) -> Any:
    """Return ``obj[key]``, or raise InputError naming ``path.key``."""
    if not isinstance(obj, dict):
        raise InputError(f"{path or '<top level>'}: expected a JSON object")
    if key not in obj:
        raise InputError(f"{path + '.' if path else ''}{key}: missing field")
    return obj[key]


def _number(v: Any, path: str) -> float:
    """A finite JSON number (booleans are rejected)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise InputError(f"{path}: expected a number, got {json.dumps(v)[:40]}")
    f = float(v)
    if not math.isfinite(f):
        raise InputError(f"{path}: not a finite number ({v})")
    return f


def _array(v: Any, shape: tuple[int, ...], path: str) -> np.ndarray:
    """A nested JSON list of finite numbers with exactly the given shape."""
    if not shape:
        return np.array(_number(v, path))
    if not isinstance(v, list):
        raise InputError(f"{path}: expected a list of length {shape[0]}")
    if len(v) != shape[0]:
        raise InputError(f"{path}: wrong length {len(v)}, expected {shape[0]}")
    return np.array([_array(e, shape[1:], f"{path}[{i}]") for i, e in enumerate(v)])


def _positive(v: Any, path: str) -> float:
    f = _number(v, path)
    if f <= 0.0:
        raise InputError(f"{path}: must be positive, got {f}")
    return f


@dataclass
class Instance:
    """One NMPC problem instance (FORMULATION.md schema), as numpy arrays."""

    ts: float
    N: int
    g: float
    mu: float
    fz_max: float
    m_robot: float
    I_robot: np.ndarray          # (3,) body-frame diagonal
    mount_robot: np.ndarray      # (3,) robot mount point, robot body frame
    m_payload: float
    I_payload: np.ndarray        # (3,)
    mounts_payload: np.ndarray   # (2, 3) payload mount points for robot 1, 2
    q: np.ndarray                # (12,) per-SRB state weight diagonal
    terminal_factor: float
    r_grf: float
    r_lambda: np.ndarray         # (5,)
    d_thr: float
    alpha1: float
    alpha2: float
    kp: float
    kd: float
    x0: np.ndarray               # (36,)
    xref: np.ndarray             # (N+1, 36)
    contacts: np.ndarray         # (N, 2, 4) bool
    feet: np.ndarray             # (N, 2, 4, 3)
    obstacles: np.ndarray        # (n_obs, 2)
    raw: dict = field(repr=False, default_factory=dict)


def parse_instance(d: Any) -> Instance:
    """Validate a decoded instance JSON document and return an Instance."""
    model = _field(d, "model", "")
    ts = _positive(_field(model, "ts", "model"), "model.ts")
    horizon = _field(model, "horizon", "model")
    if isinstance(horizon, bool) or not isinstance(horizon, (int, float)) \
            or not math.isfinite(horizon) or horizon != int(horizon) or horizon < 1:
        raise InputError(f"model.horizon: expected a positive integer, got {horizon}")
    N = int(horizon)
    robot = _field(model, "robot", "model")
    payload = _field(model, "payload", "model")
    weights = _field(model, "weights", "model")
    cbf = _field(model, "cbf", "model")
    baum = _field(model, "baumgarte", "model")
    I_r = _array(_field(robot, "inertia_body", "model.robot"), (3,), "model.robot.inertia_body")
    I_p = _array(_field(payload, "inertia_body", "model.payload"), (3,), "model.payload.inertia_body")
    for name, I in (("model.robot.inertia_body", I_r), ("model.payload.inertia_body", I_p)):
        if np.any(I <= 0):
            raise InputError(f"{name}: entries must be positive")
    contacts_raw = _field(d, "contacts", "")
    if not isinstance(contacts_raw, list) or len(contacts_raw) != N:
        got = f"got {len(contacts_raw)}" if isinstance(contacts_raw, list) else "not a list"
        raise InputError(f"contacts: expected a list of model.horizon = {N} stages, {got}")
    contacts = np.zeros((N, 2, 4), dtype=bool)
    for k, stage in enumerate(contacts_raw):
        if not isinstance(stage, list) or len(stage) != 2:
            raise InputError(f"contacts[{k}]: expected a list of 2 robots")
        for i, legs in enumerate(stage):
            if not isinstance(legs, list) or len(legs) != 4:
                raise InputError(f"contacts[{k}][{i}]: expected a list of 4 booleans (FR, FL, RR, RL)")
            for j, c in enumerate(legs):
                if not isinstance(c, bool):
                    raise InputError(f"contacts[{k}][{i}][{j}]: expected true/false, got {json.dumps(c)}")
                contacts[k, i, j] = c
    obs_raw = _field(d, "obstacles", "")
    if not isinstance(obs_raw, list):
        raise InputError("obstacles: expected a list of [x, y] points")
    obstacles = _array(obs_raw, (len(obs_raw), 2), "obstacles").reshape(len(obs_raw), 2)
    inst = Instance(
        ts=ts, N=N,
        g=_number(_field(model, "gravity", "model"), "model.gravity"),
        mu=_positive(_field(model, "mu", "model"), "model.mu"),
        fz_max=_positive(_field(model, "fz_max", "model"), "model.fz_max"),
        m_robot=_positive(_field(robot, "mass", "model.robot"), "model.robot.mass"),
        I_robot=I_r,
        mount_robot=_array(_field(robot, "mount_body", "model.robot"), (3,), "model.robot.mount_body"),
        m_payload=_positive(_field(payload, "mass", "model.payload"), "model.payload.mass"),
        I_payload=I_p,
        mounts_payload=_array(_field(payload, "mounts_body", "model.payload"), (2, 3),
                              "model.payload.mounts_body"),
        q=_array(_field(weights, "q", "model.weights"), (12,), "model.weights.q"),
        terminal_factor=_number(_field(weights, "terminal_factor", "model.weights"),
                                "model.weights.terminal_factor"),
        r_grf=_number(_field(weights, "r_grf", "model.weights"), "model.weights.r_grf"),
        r_lambda=_array(_field(weights, "r_lambda", "model.weights"), (5,), "model.weights.r_lambda"),
        d_thr=_number(_field(cbf, "d_thr", "model.cbf"), "model.cbf.d_thr"),
        alpha1=_number(_field(cbf, "alpha1", "model.cbf"), "model.cbf.alpha1"),
        alpha2=_number(_field(cbf, "alpha2", "model.cbf"), "model.cbf.alpha2"),
        kp=_number(_field(baum, "kp", "model.baumgarte"), "model.baumgarte.kp"),
        kd=_number(_field(baum, "kd", "model.baumgarte"), "model.baumgarte.kd"),
        x0=_array(_field(d, "x0", ""), (NX,), "x0"),
        xref=_array(_field(d, "xref", ""), (N + 1, NX), "xref"),
        contacts=contacts,
        feet=_array(_field(d, "feet", ""), (N, 2, 4, 3), "feet"),
        obstacles=obstacles,
        raw=d,
    )
    return inst


def load_json(path: str, what: str) -> Any:
    """Read a JSON file; unreadable or invalid JSON becomes an InputError."""
    try:
        with open(path, encoding="utf-8") as fh:
            # NaN / Infinity literals are accepted by the decoder and then
            # rejected with the field name by the validators.
            return json.load(fh)
    except OSError as e:
        raise InputError(f"{what} {path}: cannot read ({e.strerror})") from e
    except json.JSONDecodeError as e:
        raise InputError(f"{what} {path}: invalid JSON ({e})") from e


def load_instance(path: str) -> Instance:
    """Read and validate an instance file."""
    d = load_json(path, "instance")
    try:
        return parse_instance(d)
    except InputError as e:
        raise InputError(f"instance {path}: {e}") from e


def load_warm(path: str, inst: Instance, n_w: int, n_g: int) -> dict:
    """Read a result file for warm starting: its x, u and optional lam_g/lam_x."""
    d = load_json(path, "warm-start file")
    try:
        X = _array(_field(d, "x", ""), (inst.N + 1, NX), "x")
        U = _array(_field(d, "u", ""), (inst.N, NU), "u")
        warm = {"w": stack_w(X, U)}
        if "lam_g" in d and "lam_x" in d:
            warm["lam_g"] = _array(d["lam_g"], (n_g,), "lam_g")
            warm["lam_x"] = _array(d["lam_x"], (n_w,), "lam_x")
        return warm
    except InputError as e:
        raise InputError(f"warm-start file {path}: {e}") from e


# ----------------------------------------------------------------------------
# Model
# ----------------------------------------------------------------------------

def rot_zyx(th):
    """R(theta) = Rz(yaw) Ry(pitch) Rx(roll), body to world (theta = roll, pitch, yaw)."""
    cr, sr = ca.cos(th[0]), ca.sin(th[0])
    cp, sp = ca.cos(th[1]), ca.sin(th[1])
    cy, sy = ca.cos(th[2]), ca.sin(th[2])
    Rx = ca.vertcat(ca.horzcat(1, 0, 0), ca.horzcat(0, cr, -sr), ca.horzcat(0, sr, cr))
    Ry = ca.vertcat(ca.horzcat(cp, 0, sp), ca.horzcat(0, 1, 0), ca.horzcat(-sp, 0, cp))
    Rz = ca.vertcat(ca.horzcat(cy, -sy, 0), ca.horzcat(sy, cy, 0), ca.horzcat(0, 0, 1))
    return Rz @ Ry @ Rx


def euler_rate_matrix(th):
    """A(theta) with theta_dot = A(theta) omega_world (FORMULATION.md)."""
    cp, tp = ca.cos(th[1]), ca.tan(th[1])
    cy, sy = ca.cos(th[2]), ca.sin(th[2])
    return ca.vertcat(ca.horzcat(cy / cp, sy / cp, 0),
                      ca.horzcat(-sy, cy, 0),
                      ca.horzcat(cy * tp, sy * tp, 1))


def split_body(xb):
    """(p, theta, pdot, omega) of one 12-vector SRB state."""
    return xb[0:3], xb[3:6], xb[6:9], xb[9:12]


def body_state(x, b: int):
    """State slice of SRB b (0 robot 1, 1 robot 2, 2 payload)."""
    return x[NX_BODY * b:NX_BODY * (b + 1)]


def robot_input(u, i: int):
    """(list of the 4 GRFs FR, FL, RR, RL, interaction wrench lambda) of robot i."""
    ui = u[NU_ROBOT * i:NU_ROBOT * (i + 1)]
    return [ui[3 * j:3 * j + 3] for j in range(4)], ui[12:17]


def srb_accel(th, om, f_net, tau_net, mass, I_body, g):
    """Linear acceleration a, angular acceleration alpha (world) and theta_dot of one SRB."""
    R = rot_zyx(th)
    Iw = R @ ca.diag(ca.DM(I_body)) @ R.T
    Iw_inv = R @ ca.diag(ca.DM(1.0 / np.asarray(I_body))) @ R.T   # exact inverse of R I R'
    a = f_net / mass - ca.DM([0.0, 0.0, g])
    alpha = Iw_inv @ (tau_net - ca.cross(om, Iw @ om))
    thdot = euler_rate_matrix(th) @ om
    return a, alpha, thdot


def team_kinematics(inst: Instance, x, u, k: int):
    """Accelerations and rates of the three SRBs at stage k (with contacts/feet of stage k).

    Returns a list of dicts (robot 1, robot 2, payload) with p, th, v, om, R, a, alpha,
    thdot.  GRFs enter only for stance feet.
    """
    bodies = []
    lam_f_all, lam_t_all = [], []
    for i in range(2):
        p, th, v, om = split_body(body_state(x, i))
        R = rot_zyx(th)
        grfs, lam = robot_input(u, i)
        lam_f = lam[0:3]
        lam_t = ca.vertcat(lam[3], lam[4], 0)
        s = R @ ca.DM(inst.mount_robot)
        f_net = lam_f
        tau_net = ca.cross(s, lam_f) + lam_t
        for j in range(4):
            if inst.contacts[k, i, j]:
                r = ca.DM(inst.feet[k, i, j])
                f_net = f_net + grfs[j]
                tau_net = tau_net + ca.cross(r - p, grfs[j])
        a, alpha, thdot = srb_accel(th, om, f_net, tau_net, inst.m_robot, inst.I_robot, inst.g)
        bodies.append(dict(p=p, th=th, v=v, om=om, R=R, a=a, alpha=alpha, thdot=thdot))
        lam_f_all.append(lam_f)
        lam_t_all.append(lam_t)
    p, th, v, om = split_body(body_state(x, 2))
    R = rot_zyx(th)
    f_net = -(lam_f_all[0] + lam_f_all[1])
    tau_net = 0
    for i in range(2):
        sL = R @ ca.DM(inst.mounts_payload[i])
        tau_net = tau_net - (ca.cross(sL, lam_f_all[i]) + lam_t_all[i])
    a, alpha, thdot = srb_accel(th, om, f_net, tau_net, inst.m_payload, inst.I_payload, inst.g)
    bodies.append(dict(p=p, th=th, v=v, om=om, R=R, a=a, alpha=alpha, thdot=thdot))
    return bodies


def xdot(bodies):
    """The 36-vector state derivative from team_kinematics output."""
    return ca.vertcat(*[ca.vertcat(b["v"], b["thdot"], b["a"], b["alpha"]) for b in bodies])


def coupling_rows(inst: Instance, bodies):
    """phi_ddot + kd phi_dot + kp phi for robot 1 then robot 2 (5 rows each)."""
    rows = []
    L = bodies[2]
    zL = L["R"][:, 2]
    for i in range(2):
        B = bodies[i]
        s = B["R"] @ ca.DM(inst.mount_robot)
        sL = L["R"] @ ca.DM(inst.mounts_payload[i])
        z = B["R"][:, 2]
        phi_p = (B["p"] + s) - (L["p"] + sL)
        dphi_p = (B["v"] + ca.cross(B["om"], s)) - (L["v"] + ca.cross(L["om"], sL))
        ddphi_p = (B["a"] + ca.cross(B["alpha"], s) + ca.cross(B["om"], ca.cross(B["om"], s))) \
            - (L["a"] + ca.cross(L["alpha"], sL) + ca.cross(L["om"], ca.cross(L["om"], sL)))
        phi_z = (z - zL)[0:2]
        dphi_z = (ca.cross(B["om"], z) - ca.cross(L["om"], zL))[0:2]
        ddphi_z = (ca.cross(B["alpha"], z) + ca.cross(B["om"], ca.cross(B["om"], z))
                   - ca.cross(L["alpha"], zL) - ca.cross(L["om"], ca.cross(L["om"], zL)))[0:2]
        rows.append(ddphi_p + inst.kd * dphi_p + inst.kp * phi_p)
        rows.append(ddphi_z + inst.kd * dphi_z + inst.kp * phi_z)
    return ca.vertcat(*rows)


def friction_rows(inst: Instance, u):
    """4 pyramid faces (<= 0) for each of the 8 feet, robot 1 FR..RL then robot 2."""
    rows = []
    for i in range(2):
        grfs, _ = robot_input(u, i)
        for f in grfs:
            rows += [f[0] - inst.mu * f[2], -f[0] - inst.mu * f[2],
                     f[1] - inst.mu * f[2], -f[1] - inst.mu * f[2]]
    return ca.vertcat(*rows)


def psi1(inst: Instance, xb, o):
    """psi1(x) = h(p + Ts pdot) - (1 - alpha1) h(p) for one SRB state and obstacle o."""
    def h(p):
        return ca.sqrt((p[0] - o[0]) ** 2 + (p[1] - o[1]) ** 2) - inst.d_thr
    p, _, v, _ = split_body(xb)
    return h(p + inst.ts * v) - (1 - inst.alpha1) * h(p)


def barrier_rows(inst: Instance, x_k, x_k1):
    """psi2_k = psi1(x_{k+1}) - (1 - alpha2) psi1(x_k) (>= 0), bodies 1, 2, L x obstacles."""
    rows = []
    for b in range(3):
        for o in inst.obstacles:
            rows.append(psi1(inst, body_state(x_k1, b), o)
                        - (1 - inst.alpha2) * psi1(inst, body_state(x_k, b), o))
    return ca.vertcat(*rows) if rows else ca.SX(0, 1)


# ----------------------------------------------------------------------------
# The NLP
# ----------------------------------------------------------------------------

def x_index(k: int) -> int:
    """Offset of x_k in w."""
    return k * (NX + NU)


def u_index(k: int) -> int:
    """Offset of u_k in w."""
    return k * (NX + NU) + NX


def stack_w(X: np.ndarray, U: np.ndarray) -> np.ndarray:
    """w = [x0, u0, ..., u_{N-1}, x_N] from (N+1, 36) and (N, 34) arrays."""
    parts = []
    for k in range(U.shape[0]):
        parts += [X[k], U[k]]
    parts.append(X[-1])
    return np.concatenate(parts)


def unstack_w(w: np.ndarray, N: int) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of stack_w."""
    X = np.array([w[x_index(k):x_index(k) + NX] for k in range(N + 1)])
    U = np.array([w[u_index(k):u_index(k) + NU] for k in range(N)])
    return X, U


@dataclass
class Problem:
    """The assembled NLP: symbols, bounds, evaluation functions, row bookkeeping."""

    nlp: dict
    lbw: np.ndarray
    ubw: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    groups: list            # (name, first row, number of rows)
    f_fun: ca.Function
    g_fun: ca.Function
    grad_lag_fun: ca.Function

    @property
    def n_w(self) -> int:
        return self.lbw.size

    @property
    def n_g(self) -> int:
        return self.lbg.size


def build_problem(inst: Instance) -> Problem:
    """Assemble the FORMULATION.md NLP in CasADi SX."""
    N = inst.N
    n_w = (N + 1) * NX + N * NU
    w = ca.SX.sym("w", n_w)
    X = [w[x_index(k):x_index(k) + NX] for k in range(N + 1)]
    U = [w[u_index(k):u_index(k) + NU] for k in range(N)]

    Q = np.tile(inst.q, 3)
    Rw = np.concatenate([np.full(12, inst.r_grf), inst.r_lambda,
                         np.full(12, inst.r_grf), inst.r_lambda])
    J = 0
    for k in range(N):
        dx = X[k] - ca.DM(inst.xref[k])
        J += ca.dot(dx, ca.DM(Q) * dx) + ca.dot(U[k], ca.DM(Rw) * U[k])
    dx = X[N] - ca.DM(inst.xref[N])
    J += inst.terminal_factor * ca.dot(dx, ca.DM(Q) * dx)

    g, lbg, ubg, groups = [], [], [], []

    def add(name, expr, lb, ub):
        first = sum(e.numel() for e in g)
        n = expr.numel()
        g.append(expr)
        lbg.append(np.full(n, lb))
        ubg.append(np.full(n, ub))
        groups.append((name, first, n))

    add("initial state", X[0] - ca.DM(inst.x0), 0.0, 0.0)
    for k in range(N):
        bodies = team_kinematics(inst, X[k], U[k], k)
        add(f"dynamics k={k}", X[k + 1] - (X[k] + inst.ts * xdot(bodies)), 0.0, 0.0)
        add(f"coupling k={k}", coupling_rows(inst, bodies), 0.0, 0.0)
        add(f"friction k={k}", friction_rows(inst, U[k]), -np.inf, 0.0)
        if len(inst.obstacles):
            add(f"barrier k={k}", barrier_rows(inst, X[k], X[k + 1]), 0.0, np.inf)

    lbw = np.full(n_w, -np.inf)
    ubw = np.full(n_w, np.inf)
    for k in range(N):
        for i in range(2):
            for j in range(4):
                o = u_index(k) + NU_ROBOT * i + 3 * j
                if inst.contacts[k, i, j]:
                    lbw[o + 2], ubw[o + 2] = 0.0, inst.fz_max
                else:
                    lbw[o:o + 3] = 0.0
                    ubw[o:o + 3] = 0.0

    gexpr = ca.vertcat(*g)
    lam_g = ca.SX.sym("lam_g", gexpr.numel())
    lam_x = ca.SX.sym("lam_x", n_w)
    lag = J + ca.dot(lam_g, gexpr) + ca.dot(lam_x, w)
    return Problem(
        nlp={"x": w, "f": J, "g": gexpr},
        lbw=lbw, ubw=ubw, lbg=np.concatenate(lbg), ubg=np.concatenate(ubg), groups=groups,
        f_fun=ca.Function("f", [w], [J]),
        g_fun=ca.Function("g", [w], [gexpr]),
        grad_lag_fun=ca.Function("grad_lag", [w, lam_g, lam_x], [ca.gradient(lag, w)]),
    )


def initial_guess(inst: Instance, states: str = "x0") -> np.ndarray:
    """Default start: u = 0 but fz = total weight / #stance feet on stance feet, and
    x_k = x0 for all k (``states="x0"``, the default) or x_k = xref_k (``states="xref"``)."""
    weight = (2 * inst.m_robot + inst.m_payload) * inst.g
    X = np.tile(inst.x0, (inst.N + 1, 1)) if states == "x0" else inst.xref.copy()
    U = np.zeros((inst.N, NU))
    for k in range(inst.N):
        n_stance = int(inst.contacts[k].sum())
        if n_stance == 0:
            continue
        for i in range(2):
            for j in range(4):
                if inst.contacts[k, i, j]:
                    U[k, NU_ROBOT * i + 3 * j + 2] = weight / n_stance
    return stack_w(X, U)


def violations(prob: Problem, w: np.ndarray) -> dict:
    """Largest violation per constraint group (rows and variable bounds), own units."""
    gv = np.asarray(prob.g_fun(w)).ravel()
    row_viol = np.maximum(np.maximum(gv - prob.ubg, prob.lbg - gv), 0.0)
    out = {}
    for name, first, n in prob.groups:
        kind = name.split(" k=")[0]
        v = float(row_viol[first:first + n].max()) if n else 0.0
        out[kind] = max(out.get(kind, 0.0), v)
    bound_viol = np.maximum(np.maximum(w - prob.ubw, prob.lbw - w), 0.0)
    out["variable bounds"] = float(bound_viol.max())
    return out


# ----------------------------------------------------------------------------
# Solving
# ----------------------------------------------------------------------------

HESSIANS = ("exact", "gauss-newton")


def gauss_newton_hessian(prob: Problem) -> ca.Function:
    """The Hessian of the Lagrangian without the constraints' curvature: the objective's alone (scaled by
    IPOPT's ``lam_f``), as tandem's solver forms it.  IPOPT adds the barrier terms of the bounds and of
    the inequality rows' slacks itself (``∇gᵀ Σ ∇g`` in its condensed system), so this is tandem's
    Hessian model inside IPOPT's algorithm: comparing the two settings measures what the constraints'
    curvature (the dynamics', the coupling's and the barrier rows') buys in iterations."""
    w, J = prob.nlp["x"], prob.nlp["f"]
    lam_f = ca.SX.sym("lam_f")
    lam_g = ca.SX.sym("lam_g", prob.n_g)
    p = ca.SX.sym("p", 0)
    H = ca.triu(lam_f * ca.hessian(J, w)[0])
    return ca.Function("nlp_hess_l", [w, p, lam_f, lam_g], [H],
                       ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])


def make_solver(prob: Problem, tol: float, max_iter: int, warm_duals: bool,
                print_level: int, bound_relax_factor: float = 0.0, hessian: str = "exact") -> ca.Function:
    """IPOPT (MUMPS) on the NLP, with the exact Hessian of the Lagrangian or its Gauss–Newton part
    (``hessian``, one of ``HESSIANS``; see ``gauss_newton_hessian``).

    ``bound_relax_factor`` defaults to 0 here (IPOPT's own default is 1e-8), so that
    the returned point satisfies the bounds and inequality rows exactly instead of
    to within 1e-8 * max(1, |bound|) (1.5e-6 N on fz <= 150).
    """
    if hessian not in HESSIANS:
        raise InputError(f"hessian: expected one of {', '.join(HESSIANS)}, got {hessian!r}")
    opts = {
        "ipopt.tol": tol,
        "ipopt.bound_relax_factor": bound_relax_factor,
        "ipopt.max_iter": max_iter,
        "ipopt.linear_solver": "mumps",
        "ipopt.hessian_approximation": "exact",
        "ipopt.print_level": print_level,
        "ipopt.sb": "yes",
        "print_time": False,
    }
    if warm_duals:
        opts.update({
            "ipopt.warm_start_init_point": "yes",
            "ipopt.warm_start_bound_push": 1e-9,
            "ipopt.warm_start_slack_bound_push": 1e-9,
            "ipopt.warm_start_mult_bound_push": 1e-9,
            "ipopt.mu_init": 1e-6,
        })
    if hessian == "gauss-newton":
        opts["hess_lag"] = gauss_newton_hessian(prob)
    return ca.nlpsol("tandem_ipopt", "ipopt", prob.nlp, opts)


def timing_stats(times_ms: list[float]) -> dict:
    """median, mean, p99, max of a list of solve times (ms)."""
    t = np.asarray(times_ms)
    return {"median": float(np.median(t)), "mean": float(t.mean()),
            "p99": float(np.percentile(t, 99)), "max": float(t.max()), "repeats": int(t.size)}


def solve(inst: Instance, tol: float = 1e-8, max_iter: int = 3000, warm: dict | None = None,
          repeat: int = 1, print_level: int = 0, init: str = "x0",
          bound_relax_factor: float = 0.0, hessian: str = "exact", log=print) -> dict:
    """Build the NLP once, solve it ``repeat`` times from the same start; return a result dict."""
    prob = build_problem(inst)
    log(f"decision variables: {prob.n_w}")
    counts = {}
    for name, _, n in prob.groups:
        kind = name.split(" k=")[0]
        counts[kind] = counts.get(kind, 0) + n
    log(f"constraint rows:    {prob.n_g} = " + " + ".join(f"{n} {kind}" for kind, n in counts.items()))
    n_fz = int(inst.contacts.sum())
    n_fixed = int(np.sum(prob.lbw == prob.ubw))
    log(f"variable bounds:    {n_fz} stance fz in [0, {inst.fz_max:g}], "
        f"{n_fixed} swing-foot force components fixed to 0 (not counted as rows)")

    warm_duals = warm is not None and "lam_g" in warm
    solver = make_solver(prob, tol, max_iter, warm_duals, print_level, bound_relax_factor, hessian)
    args = {"x0": warm["w"] if warm else initial_guess(inst, init),
            "lbx": prob.lbw, "ubx": prob.ubw, "lbg": prob.lbg, "ubg": prob.ubg}
    if warm_duals:
        args["lam_g0"] = warm["lam_g"]
        args["lam_x0"] = warm["lam_x"]
    log("initial guess:      " + ("warm start from file (primal + duals)" if warm_duals else
                                  "warm start from file (primal only)" if warm else
                                  f"x_k = {'x0' if init == 'x0' else 'xref_k'}, "
                                  "u = 0 except stance fz = total weight / #stance feet"))

    times = []
    sol = stats = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        sol = solver(**args)
        times.append(1e3 * (time.perf_counter() - t0))
        stats = solver.stats()

    w = np.asarray(sol["x"]).ravel()
    lam_g = np.asarray(sol["lam_g"]).ravel()
    lam_x = np.asarray(sol["lam_x"]).ravel()
    X, U = unstack_w(w, inst.N)
    viol = violations(prob, w)
    grad_lag = np.asarray(prob.grad_lag_fun(w, lam_g, lam_x)).ravel()
    it = stats.get("iterations", {})
    ret = stats.get("return_status", "unknown")
    result = {
        "status": STATUS_WORDS.get(ret, ret.lower()),
        "iterations": int(stats.get("iter_count", -1)),
        "cost": float(prob.f_fun(w)),
        "max_violation": float(np.max(list(viol.values()))),   # NaN propagates
        "kkt_residual": float(np.abs(grad_lag).max()),
        "x": X.tolist(),
        "u": U.tolist(),
        "solve_ms": timing_stats(times),
        "first_solve_ms": times[0],
        "lam_g": lam_g.tolist(),
        "lam_x": lam_x.tolist(),
        "solver": {
            "name": "ipopt (casadi " + ca.__version__ + f", mumps, {hessian} hessian)",
            "return_status": ret,
            "tol": tol,
            "bound_relax_factor": bound_relax_factor,
            "ipopt_inf_pr": float(it["inf_pr"][-1]) if it.get("inf_pr") else None,
            "ipopt_inf_du": float(it["inf_du"][-1]) if it.get("inf_du") else None,
            "kkt_residual_is": "max |grad f + J_g' lam_g + lam_x| (unscaled, own evaluation)",
            "violation_by_group": viol,
        },
    }
    return result


def finite_or_none(v: Any) -> Any:
    """Replace non-finite floats (in nested lists/dicts) by None, so the JSON stays valid."""
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, list):
        return [finite_or_none(e) for e in v]
    if isinstance(v, dict):
        return {k: finite_or_none(e) for k, e in v.items()}
    return v


def format_summary(res: dict) -> str:
    """Human-readable summary of a result dict."""
    t = res["solve_ms"]
    lines = [
        f"status:             {res['status']} ({res['solver']['return_status']}), "
        f"{res['iterations']} iterations",
        f"cost:               {res['cost']!r}",
        f"max_violation:      {res['max_violation']:.3e}  ("
        + ", ".join(f"{k} {v:.1e}" for k, v in res["solver"]["violation_by_group"].items()) + ")",
        f"kkt_residual:       {res['kkt_residual']:.3e}  (unscaled Lagrangian gradient, inf-norm; "
        f"IPOPT final scaled inf_du {res['solver']['ipopt_inf_du'] or float('nan'):.1e})",
        f"solve_ms:           median {t['median']:.3f}  mean {t['mean']:.3f}  p99 {t['p99']:.3f}  "
        f"max {t['max']:.3f}  over {t['repeats']} repeats "
        f"(first call {res['first_solve_ms']:.3f})",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; see the module docstring."""
    ap = argparse.ArgumentParser(description="Independent IPOPT reference solver for the tandem NMPC "
                                             "(shared/FORMULATION.md).")
    ap.add_argument("instance", help="problem instance JSON file")
    ap.add_argument("--out", help="write the result JSON here")
    ap.add_argument("--tol", type=float, default=1e-8, help="IPOPT tol (default 1e-8)")
    ap.add_argument("--max-iter", type=int, default=3000, help="IPOPT max_iter (default 3000)")
    ap.add_argument("--warm", help="result JSON to start from (x, u; lam_g, lam_x if present)")
    ap.add_argument("--init", choices=("x0", "xref"), default="x0",
                    help="cold-start states: x_k = x0 (default) or x_k = xref_k")
    ap.add_argument("--repeat", type=int, default=1, help="solve the same problem N times for timing")
    ap.add_argument("--ipopt-print-level", type=int, default=0,
                    help="IPOPT print_level (default 0; 5 shows the iteration log)")
    ap.add_argument("--bound-relax-factor", type=float, default=0.0,
                    help="IPOPT bound_relax_factor (default 0: exact feasibility; IPOPT's default is 1e-8)")
    ap.add_argument("--hessian", choices=HESSIANS, default="exact",
                    help="the Hessian of the Lagrangian IPOPT uses: exact (default) or gauss-newton (the "
                         "objective's alone, the constraints' curvature left out, as tandem's solver does)")
    ap.add_argument("--quiet", action="store_true", help="print nothing but errors")
    args = ap.parse_args(argv)
    if args.repeat < 1:
        ap.error("--repeat must be >= 1")
    if not (args.tol > 0):
        ap.error("--tol must be positive")
    if args.max_iter < 0:
        ap.error("--max-iter must be >= 0")
    log = (lambda *a, **k: None) if args.quiet else print

    try:
        inst = load_instance(args.instance)
        warm = None
        if args.warm:
            N = inst.N
            n_w = (N + 1) * NX + N * NU
            n_g = NX + N * (NX + 10 + 32 + 3 * len(inst.obstacles))
            warm = load_warm(args.warm, inst, n_w, n_g)
    except InputError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2

    res = solve(inst, tol=args.tol, max_iter=args.max_iter, warm=warm, repeat=args.repeat,
                print_level=0 if args.quiet else args.ipopt_print_level, init=args.init,
                bound_relax_factor=args.bound_relax_factor, hessian=args.hessian, log=log)
    log(format_summary(res))
    if args.out:
        with open(args.out, "w", encoding="utf-8") as fh:
            json.dump(finite_or_none(res), fh, indent=1, allow_nan=False)
            fh.write("\n")
        log(f"wrote {args.out}")
    return 0 if res["status"] == "converged" else 1


if __name__ == "__main__":
    sys.exit(main())
