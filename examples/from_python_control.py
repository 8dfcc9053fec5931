"""Plants of your own from python-control: a DC motor and a quadrotor's lateral axis.

Needs the ``control`` extra (``pip install 'tailwncs[control]'``). Two models, each shared by
``--systems`` loops on the paper's uplink:

* DC motors' position loops in continuous time (states: angle, speed, armature current; input:
  voltage), with loads of three inertias (a heterogeneous fleet, one
  ``tailwncs.SystemConfig.from_control`` per motor) and the slot length ``--dt``: tailwncs samples
  each with zero-order hold (``control.c2d``), and the script checks the (A, B) it uses against
  ``control.c2d`` called directly;
* a quadrotor's lateral axis near hover (states: position, velocity, pitch, pitch rate; input:
  pitch torque; x'' = g theta, theta'' = tau / I_y), sampled by the user with ``control.c2d``:
  a discrete model brings its own sampling time as the slot.

The shipped RL policies were trained on the mountain car, so each loop runs the LQR law of its own
(A, B, Q, Y) (policy ``lqr``), under round robin without and with the model predictor, and under
the Whittle index (docs/model.md decision 22). The motors' scenario is written as TOML (``Ac``,
``Bc``, ``dt``: the fleet-file form) and read back. ``from_python_control.csv`` holds each plant's and method's costs
(time-averaged, mean over the runs).

    python examples/from_python_control.py --systems 4 --runs 20 --horizon 1000
"""

from __future__ import annotations

import argparse
import csv
import tempfile
from pathlib import Path

import control
import numpy as np

import tailwncs

METHODS = ("round_robin+none+lqr", "round_robin+kalman+lqr", "whittle+kalman+lqr")


def dc_motor(J: float = 0.01) -> control.StateSpace:
    """A DC motor's position model (armature-controlled; b, K, R, L and the default inertia J of
    the University of Michigan's Control Tutorials' speed example): x = [angle, speed, current],
    u = voltage."""
    b, K, R, L = 0.1, 0.01, 1.0, 0.5  # N m s, N m / A (= V s), ohm, H; J in kg m^2
    A = [[0.0, 1.0, 0.0], [0.0, -b / J, K / J], [0.0, -K / L, -R / L]]
    B = [[0.0], [0.0], [1.0 / L]]
    # The output (the angle) is python-control's; tailwncs's uplink carries the whole state.
    return control.ss(A, B, [[1.0, 0.0, 0.0]], [[0.0]], states=["angle", "speed", "current"], inputs=["voltage"])


def quadrotor_axis(g: float = 9.81, inertia: float = 0.02) -> control.StateSpace:
    """A quadrotor's lateral axis linearized at hover (small pitch: x'' = g theta, theta'' =
    tau / I_y): x = [position, velocity, pitch, pitch rate], u = pitch torque."""
    A = [[0.0, 1.0, 0.0, 0.0], [0.0, 0.0, g, 0.0], [0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 0.0]]
    B = [[0.0], [0.0], [0.0], [1.0 / inertia]]
    return control.ss(A, B, np.eye(4), np.zeros((4, 1)))


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--systems", type=int, default=4, help="loops sharing the uplink, per plant")
    p.add_argument("--dt", type=float, default=0.01, help="slot length in seconds (default 0.01)")
    p.add_argument("--runs", type=int, default=20)
    p.add_argument("--horizon", type=int, default=1000, help="slots per run")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, help="output directory (default: a new temporary directory)")
    args = p.parse_args(argv)
    # Never into the working directory (often a checkout of the repository): a new temporary
    # directory unless the user names one.
    out_dir = args.out if args.out is not None else Path(tempfile.mkdtemp(prefix="tailwncs-from_python_control-"))
    out_dir.mkdir(parents=True, exist_ok=True)

    motors = [dc_motor(J) for J in (0.01, 0.02, 0.04)]
    # Small per-slot plant noise (W = noise_var I, a discrete covariance); x0 = [-1.5, 0, 0]: each
    # motor starts 1.5 rad from its set point.
    fleet = [tailwncs.SystemConfig.from_control(motors[i % 3], args.dt, noise_var=1e-4) for i in range(args.systems)]
    motor_sc = tailwncs.Scenario.paper(systems=fleet)
    c2d_gap = 0.0
    for motor, system in zip(motors, fleet, strict=False):
        A, B = system.matrices()[:2]
        direct = control.c2d(motor, args.dt)  # zero-order hold, python-control's default
        c2d_gap = max(c2d_gap, float(np.abs(A - direct.A).max()), float(np.abs(B - direct.B).max()))
    print(f"DC motors sampled at dt = {args.dt:g} s: max |(A, B) - control.c2d| = {c2d_gap:.3g}")

    toml_path = out_dir / "dc_motors.toml"
    motor_sc.to_toml(toml_path)
    assert tailwncs.Scenario.from_toml(toml_path) == motor_sc  # Ac, Bc, dt read back to the same plant

    # The quadrotor's axis sampled by the user: the discrete model's own dt is the slot.
    quad = control.c2d(quadrotor_axis(), args.dt)
    quad_sc = tailwncs.Scenario.from_control(quad, num_systems=args.systems, noise_var=1e-4)

    rows = []
    print(f"{args.systems} loops per plant, {args.runs} runs x {args.horizon} slots of {args.dt:g} s")
    print(f"{'plant':>10} {'method':>24} | {'total':>9} {'stability':>9} {'control':>9} {'AoI':>6}")
    for plant, scenario in (("dc_motors", motor_sc), ("quadrotor", quad_sc)):
        for method in METHODS:
            res = tailwncs.simulate(scenario, method, runs=args.runs, horizon=args.horizon, seed=args.seed)
            s = res.summary()
            row = {"plant": plant, "dt": scenario.dt, "method": method, "diverged_runs": s["diverged_runs"]}
            row.update({k: s[k] for k in ("total_cost", "total_cost_ci95", "stability_cost", "control_cost", "aoi")})
            rows.append(row)
            print(
                f"{plant:>10} {method:>24} | {s['total_cost']:>9.4g} {s['stability_cost']:>9.4g} "
                f"{s['control_cost']:>9.4g} {s['aoi']:>6.3g}"
            )

    path = out_dir / "from_python_control.csv"
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    print(f"wrote {path} and {toml_path}")
    return {"rows": rows, "c2d_gap": c2d_gap, "csv": path, "toml": toml_path}


if __name__ == "__main__":
    main()
