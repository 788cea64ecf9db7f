#!/usr/bin/env python3
"""Generate randomized tandem NMPC problem instances (FORMULATION.md JSON schema).

For tests and cross-checks of the Rust NMPC against the independent IPOPT
reference (tools/ipopt_reference.py)::

    python tools/make_instances.py --out DIR --count 20 --seed 1 [--verify]

writes ``DIR/random_000.json`` ... and ``DIR/index.json`` (what was drawn for
each instance: heading, speeds, gait phases and switch stages, which obstacles
were placed to be active).  The output depends only on ``--seed`` and ``--count``
(instance i uses its own generator seeded with ``(seed, i)``).  The ``model`` block
(masses, weights, CBF and friction parameters, horizon) is copied from
``shared/instances/standstill.json`` (``--model-from`` to change).

What is drawn, per instance:

* Payload at a random xy in [-2, 2]^2, z 0.38, yaw in [-pi, pi], roll/pitch within
  +-0.02 rad; robot 1 (front) and robot 2 (rear) at +-0.5 m along the payload's
  heading at z 0.28 (exactly: the mount points coincide and the three z axes are
  aligned, i.e. phi = 0).  Velocities are small (payload speed up to 0.15 m/s
  roughly along the path, small lateral/vertical noise, angular rates up to
  0.03 rad/s) and form a rigid-body motion of the assembly, so phi_dot = 0 too.
* Reference: all three bodies translate at 0.2-0.4 m/s toward a goal 2-4 m away
  in a direction within +-0.5 rad of the heading, yaw held at the initial
  heading, zero roll/pitch/angular rate, z at 0.28 / 0.38 (like standstill.json).
* Gait: trot, each robot with its diagonal pair FR+RL or FL+RR in stance; in
  about half of the instances a robot switches pair at a stage inside the
  horizon (1..N-1).  Stance feet sit at the nominal stance positions under the
  hips (robot frame (+-0.1934, +-0.142), hips at (+-0.1934, +-0.0465) plus
  0.0955 m outward), z 0: at the robot's initial pose for the pair in stance at
  k = 0, at its reference pose at touchdown for a pair that lands later.
  Swing-foot positions (not used by the dynamics) are the nominal positions
  under the robot's reference pose at that stage.
* Six point obstacles: one to three placed d_thr + 0.03..0.08 m from a body's
  start position, ahead of it along the path (within +-45 deg of the path
  direction), so their HOCBF rows are active; the rest 1-3.5 m ahead along the
  path with 0.3-1.1 m lateral offset.  Every obstacle is at least
  d_thr + 0.03 m from every body's start position.

``--verify`` solves each instance with the IPOPT reference (tol 1e-8) and prints
status, iterations, cost and the number of active barrier rows; it exits 1 if any
instance did not converge.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
DEFAULT_MODEL = os.path.normpath(os.path.join(HERE, "..", "..", "shared", "instances",
                                              "standstill.json"))

# Nominal stance-foot offsets in the robot frame, FR, FL, RR, RL:
# hips at (+-0.1934, +-0.0465), feet 0.0955 m further out laterally.
HIP_X, HIP_Y, FOOT_OUT = 0.1934, 0.0465, 0.0955
FOOT_OFFSETS = np.array([[HIP_X, -(HIP_Y + FOOT_OUT)],
                         [HIP_X, +(HIP_Y + FOOT_OUT)],
                         [-HIP_X, -(HIP_Y + FOOT_OUT)],
                         [-HIP_X, +(HIP_Y + FOOT_OUT)]])
PAIR_FR_RL = (True, False, False, True)
PAIR_FL_RR = (False, True, True, False)
Z_ROBOT, Z_PAYLOAD = 0.28, 0.38


def rot_zyx(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll), body to world."""
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch),
                              math.sin(pitch), math.cos(yaw), math.sin(yaw))
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def nominal_feet(p_xy: np.ndarray, yaw: float) -> np.ndarray:
    """World positions (4, 3) of the nominal stance feet of a robot at p_xy with yaw."""
    c, s = math.cos(yaw), math.sin(yaw)
    Rz = np.array([[c, -s], [s, c]])
    xy = p_xy[None, :] + FOOT_OFFSETS @ Rz.T
    return np.hstack([xy, np.zeros((4, 1))])


def make_instance(rng: np.random.Generator, model: dict) -> tuple[dict, dict]:
    """Draw one instance; returns (instance dict, info dict for index.json)."""
    N = int(model["horizon"])
    ts = float(model["ts"])
    d_thr = float(model["cbf"]["d_thr"])
    m_R = np.asarray(model["robot"]["mount_body"], dtype=float)
    m_L = np.asarray(model["payload"]["mounts_body"], dtype=float)

    # --- initial pose of the assembly: all three bodies share one orientation.
    pL = np.array([rng.uniform(-2, 2), rng.uniform(-2, 2), Z_PAYLOAD])
    yaw = float(rng.uniform(-math.pi, math.pi))
    roll, pitch = (float(v) for v in rng.uniform(-0.02, 0.02, size=2))
    R = rot_zyx(roll, pitch, yaw)
    heading = R[:2, 0] / np.linalg.norm(R[:2, 0])
    # path direction and reference speed
    delta = float(rng.uniform(-0.5, 0.5))
    path_yaw = yaw + delta
    d = np.array([math.cos(path_yaw), math.sin(path_yaw)])
    v_ref = float(rng.uniform(0.2, 0.4))
    goal_dist = float(rng.uniform(2.0, 4.0))

    # --- rigid-body velocity of the assembly (about the payload CoM)
    speed0 = float(rng.uniform(0.0, 0.15))
    vL = np.array([*(speed0 * d + rng.uniform(-0.03, 0.03, size=2)), rng.uniform(-0.01, 0.01)])
    om = rng.uniform(-0.03, 0.03, size=3)
    theta = np.array([roll, pitch, yaw])
    bodies_p, bodies_v = [], []
    for i in range(2):
        sL = R @ m_L[i]          # payload mount point for robot i
        s = R @ m_R              # robot's mount point (same orientation)
        p = pL + sL - s          # mount points coincide
        v = vL + np.cross(om, sL - s)   # rigid motion: v_i + om x s = v_L + om x s_L
        bodies_p.append(p)
        bodies_v.append(v)
    bodies_p.append(pL)
    bodies_v.append(vL)
    x0 = np.concatenate([np.concatenate([bodies_p[b], theta, bodies_v[b], om]) for b in range(3)])

    # --- references: translate the nominal assembly at v_ref along d, yaw fixed
    nominal0 = [np.array([*(pL[:2] + 0.5 * heading), Z_ROBOT]),
                np.array([*(pL[:2] - 0.5 * heading), Z_ROBOT]),
                np.array([*pL[:2], Z_PAYLOAD])]
    vel = np.array([*(v_ref * d), 0.0])
    xref = []
    for k in range(N + 1):
        row = []
        for b in range(3):
            row += list(nominal0[b] + k * ts * vel) + [0.0, 0.0, yaw] + list(vel) + [0.0, 0.0, 0.0]
        xref.append(row)
    xref = np.array(xref)

    # --- gait: each robot trots; maybe one switch of diagonal pair inside the horizon
    contacts, feet, gait_info = [], [], []
    for i in range(2):
        first = PAIR_FR_RL if rng.random() < 0.5 else PAIR_FL_RR
        other = PAIR_FL_RR if first == PAIR_FR_RL else PAIR_FR_RL
        switch = int(rng.integers(1, N)) if rng.random() < 0.5 else None
        pattern = [first if switch is None or k < switch else other for k in range(N)]
        stance0 = nominal_feet(bodies_p[i][:2], yaw)
        touchdown = (nominal_feet(xref[switch, 12 * i:12 * i + 2], yaw)
                     if switch is not None else None)
        pos = []
        for k in range(N):
            swing_nominal = nominal_feet(xref[k, 12 * i:12 * i + 2], yaw)
            stage = []
            for j in range(4):
                if pattern[k][j]:
                    stage.append(stance0[j] if pattern[k] == first else touchdown[j])
                else:
                    stage.append(swing_nominal[j])
            pos.append(np.array(stage))
        contacts.append(pattern)
        feet.append(pos)
        gait_info.append({"first_stance": "FR+RL" if first == PAIR_FR_RL else "FL+RR",
                          "switch_stage": switch})
    contacts = [[list(contacts[i][k]) for i in range(2)] for k in range(N)]
    feet = [[feet[i][k].tolist() for i in range(2)] for k in range(N)]

    # --- obstacles
    starts = [p[:2] for p in bodies_p]

    def clear(o: np.ndarray) -> bool:
        return all(np.linalg.norm(o - s) >= d_thr + 0.03 for s in starts)

    obstacles, active = [], []
    n_active = int(rng.integers(1, 4))
    while len(obstacles) < n_active:
        b = int(rng.integers(0, 3))
        ang = path_yaw + rng.uniform(-math.radians(45), math.radians(45))
        r = d_thr + rng.uniform(0.03, 0.08)
        o = starts[b] + r * np.array([math.cos(ang), math.sin(ang)])
        if clear(o):
            obstacles.append(o)
            active.append({"body": ["robot1", "robot2", "payload"][b], "clearance": r - d_thr})
    lateral = np.array([-d[1], d[0]])
    while len(obstacles) < 6:
        along = rng.uniform(1.0, 3.5)
        side = rng.choice([-1.0, 1.0]) * rng.uniform(0.3, 1.1)
        o = pL[:2] + along * d + side * lateral
        if clear(o):
            obstacles.append(o)

    inst = {
        "model": model,
        "x0": x0.tolist(),
        "xref": xref.tolist(),
        "contacts": contacts,
        "feet": feet,
        "obstacles": [o.tolist() for o in obstacles],
    }
    info = {
        "payload_xy": pL[:2].tolist(), "yaw": yaw, "roll": roll, "pitch": pitch,
        "path_yaw": path_yaw, "v_ref": v_ref, "speed0": speed0,
        "goal": (pL[:2] + goal_dist * d).tolist(),
        "gait": gait_info, "active_obstacles": active,
    }
    return inst, info


def verify(paths: list[str]) -> bool:
    """Solve every instance with the IPOPT reference; print a line each; True if all converged."""
    sys.path.insert(0, HERE)
    import ipopt_reference as ref  # noqa: E402  (needs casadi; only for --verify)

    ok = True
    for path in paths:
        inst = ref.load_instance(path)
        res = ref.solve(inst, tol=1e-8, log=lambda *a, **k: None)
        prob = ref.build_problem(inst)
        w = ref.stack_w(np.asarray(res["x"]), np.asarray(res["u"]))
        g = np.asarray(prob.g_fun(w)).ravel()
        n_act = 0       # barrier rows psi2 >= 0 holding with equality (to 1e-7)
        for name, first, n in prob.groups:
            if name.startswith("barrier"):
                n_act += int(np.sum(g[first:first + n] < 1e-7))
        ok &= res["status"] == "converged"
        print(f"{os.path.basename(path)}: {res['status']:<10} {res['iterations']:3d} it  "
              f"cost {res['cost']:.6e}  max_violation {res['max_violation']:.1e}  "
              f"kkt {res['kkt_residual']:.1e}  active barrier rows {n_act}  "
              f"{res['solve_ms']['median']:.0f} ms")
    return ok


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; see the module docstring."""
    ap = argparse.ArgumentParser(description="Generate randomized tandem NMPC instances.")
    ap.add_argument("--out", required=True, help="output directory (created if missing)")
    ap.add_argument("--count", type=int, default=20)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--model-from", default=DEFAULT_MODEL,
                    help="instance whose model block is copied (default shared/instances/standstill.json)")
    ap.add_argument("--verify", action="store_true",
                    help="solve each instance with tools/ipopt_reference.py and report")
    args = ap.parse_args(argv)
    try:
        with open(args.model_from, encoding="utf-8") as fh:
            model = json.load(fh)["model"]
    except (OSError, KeyError, json.JSONDecodeError) as e:
        print(f"error: cannot take the model block from {args.model_from}: {e}", file=sys.stderr)
        return 2
    os.makedirs(args.out, exist_ok=True)
    paths, index = [], []
    for i in range(args.count):
        rng = np.random.default_rng([args.seed, i])
        inst, info = make_instance(rng, model)
        name = f"random_{i:03d}.json"
        path = os.path.join(args.out, name)
        with open(path, "w", encoding="utf-8") as fh:
            json.dump(inst, fh, indent=1)
            fh.write("\n")
        paths.append(path)
        index.append({"file": name, **info})
    with open(os.path.join(args.out, "index.json"), "w", encoding="utf-8") as fh:
        json.dump({"seed": args.seed, "count": args.count, "model_from": args.model_from,
                   "instances": index}, fh, indent=1)
        fh.write("\n")
    print(f"wrote {args.count} instances to {args.out}")
    if args.verify:
        return 0 if verify(paths) else 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
