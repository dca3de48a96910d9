"""Benchmark of the headless simulator: real-time factor and cost per step.

Runs the default 5 s linear scenario (dt = 1 ms, 5000 steps) with redres_core and, in the
same process, a *straightforward* step as the baseline: Pinocchio's computeAllTerms and
frame Jacobians, ``numpy.linalg.eigh`` for M^(k-2), ``np.linalg.inv``/``solve`` for the
weighted pseudoinverse and M^-1 n, and RK4 with four ABA calls: the first way one writes
the seed's law in numpy. Prints rtf, us per control step and per plant step, and the
ratio to the baseline. Not a test: nothing is asserted.

Usage: ``.venv/bin/python bench/bench_headless.py [--repeat 5]``
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

from redres_core import params as P
from redres_core.integrator import rk4_step
from redres_core.law import Controller
from redres_core.sim import build, run_headless

ROOT = Path(__file__).resolve().parents[1]


def baseline_run(prm: dict, steps: int) -> float:
    """The straightforward loop; returns wall seconds for ``steps`` steps."""
    robot, traj, cfg = build(prm)
    model, data = robot.model, robot.model.createData()
    fid = robot.frame_id
    q = np.array(prm["q0"], dtype=float)
    v = np.zeros(3)
    dt = float(prm["dt"])
    kp, kd, kdn = np.diag(cfg.kp), np.diag(cfg.kd), np.diag(cfg.kd_null)
    start = time.perf_counter()
    for i in range(steps):
        ref = traj.sample(i * dt)
        pin.computeAllTerms(model, data, q, v)
        M = data.M.copy()
        M = np.triu(M) + np.triu(M, 1).T
        n = data.nle.copy()
        pin.updateFramePlacements(model, data)
        J = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)[:2]
        pin.forwardKinematics(model, data, q, v, np.zeros(3))
        dJv = pin.getFrameClassicalAcceleration(model, data, fid,
                                                pin.LOCAL_WORLD_ALIGNED).linear[:2]
        r = data.oMf[fid].translation[:2]
        w, U = np.linalg.eigh(M)
        W = U @ np.diag(w ** (cfg.k - 2.0)) @ U.T
        Js = W @ J.T @ np.linalg.inv(J @ W @ J.T)
        rdd = ref.rd_ddot + kd @ (ref.rd_dot - J @ v) + kp @ (ref.rd - r)
        tau0 = -M @ kdn @ v
        Minv = np.linalg.inv(M)
        tau = M @ Js @ (rdd - dJv + J @ np.linalg.solve(M, n)) + \
            M @ (np.eye(3) - Js @ J) @ Minv @ tau0
        q, v = rk4_step(robot, q, v, tau, dt)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--scenario", default=str(ROOT / "config" / "linear.yaml"))
    args = parser.parse_args()
    prm = P.load_scenario(args.scenario)
    steps = 5000
    base, ours = [], []
    for _ in range(args.repeat):          # interleaved so that load affects both alike
        base.append(baseline_run(prm, steps))
        run = run_headless(prm)
        ours.append(run.wall_s)
    robot, traj, cfg = build(prm)
    ctrl = Controller(robot, cfg)
    from redres_core.sim import Plant
    plant = Plant(robot.copy(), prm["q0"], float(prm["dt"]))
    ref = traj.sample(1.0)
    n = 5000
    t0 = time.perf_counter()
    for _ in range(n):
        out = ctrl.step(plant.q, plant.v, ref)
    t_ctrl = (time.perf_counter() - t0) / n
    t0 = time.perf_counter()
    tau = out.tau
    for _ in range(n):
        plant.step(tau)
    t_plant = (time.perf_counter() - t0) / n
    t0 = time.perf_counter()
    for i in range(n):
        traj.sample(i * 1e-3)
    t_traj = (time.perf_counter() - t0) / n
    b, o = statistics.median(base), statistics.median(ours)
    sim_s = steps * float(prm["dt"])
    print(f"headless 5 s linear run, dt = 1 ms, {steps} steps, median of {args.repeat}")
    print(f"  redres_core    : {o:.3f} s  rtf {sim_s / o:6.1f}x  {o / steps * 1e6:6.1f} us/step "
          f"(best {sim_s / min(ours):.1f}x)")
    print(f"  baseline step  : {b:.3f} s  rtf {sim_s / b:6.1f}x  {b / steps * 1e6:6.1f} us/step")
    print(f"  speed-up       : {b / o:.2f}x over the straightforward step")
    print(f"  control step   : {t_ctrl * 1e6:6.1f} us (terms + law)")
    print(f"  plant step     : {t_plant * 1e6:6.1f} us (RK4, 4 ABA)")
    print(f"  reference      : {t_traj * 1e6:6.1f} us (timing law + path)")


if __name__ == "__main__":
    main()
