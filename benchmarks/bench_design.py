"""Timings of design_hinf (LMI (17)) for n = 2 … 30 joints, and of building the default HybridController.

Run by hand (not a test), from the repository root so that this checkout is the one imported:
    PYTHONPATH=. python benchmarks/bench_design.py [--quick] [--dense]

* ``design_hinf`` for each objective ("surface", "margin", "boundary") with the inputs the designed
  configuration passes (``designed_defaults``: Q = 20, R = 10, γ = 0.4, D = [0; I], E_a = 0.1 [Kp, Kv],
  E_b = 0.1 I), once with equal gains (all blocks identical: one block solve) and once with per-joint
  gains (n distinct blocks). Best of ``--repeat`` runs after one warm-up.
* ``HybridController(model)`` on a planar n-link chain built in Pinocchio (default objective "surface").
* ``--dense`` also times the full 2n×2n formulation (decoupling switched off) up to n = 12, for the ratio.
The machine is shared: compare the numbers of one run with each other, not across runs.
"""

from __future__ import annotations

import argparse
import time
import warnings
from functools import partial

import numpy as np
import pinocchio as pin

import hybridctl as hc
from hybridctl import design as hd


def lmi_inputs(n: int, per_joint: bool) -> dict:
    """design_hinf inputs of the designed configuration (as in controller.designed_defaults)."""
    kp = np.linspace(60.0, 140.0, n) if per_joint else np.full(n, 100.0)
    kv = np.linspace(30.0, 70.0, n) if per_joint else np.full(n, 50.0)
    Kp, Kv = np.diag(kp), np.diag(kv)
    return dict(n=n, Kp=Kp, Kv=Kv, Q=20.0, R=10.0, gamma=0.4, D=np.vstack([np.zeros((n, n)), np.eye(n)]),
                Ea=0.1 * np.hstack([Kp, Kv]), Eb=0.1 * np.eye(n))


def chain(n: int) -> pin.Model:
    """Planar n-link arm (revolute Y joints, 0.3 m / 1 kg links) with effort and velocity limits."""
    model = pin.Model()
    parent = 0
    for j in range(n):
        placement = pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.3 if j else 0.0]))
        parent = model.addJoint(parent, pin.JointModelRY(), placement, f"joint{j}")
        inertia = pin.Inertia.FromCylinder(1.0, 0.03, 0.3)
        inertia = pin.Inertia(inertia.mass, np.array([0.0, 0.0, 0.15]), inertia.inertia)
        model.appendBodyToJoint(parent, inertia, pin.SE3.Identity())
    model.effortLimit[:] = 100.0
    model.velocityLimit[:] = 3.0
    model.lowerPositionLimit[:] = -np.pi
    model.upperPositionLimit[:] = np.pi
    return model


def best(fn, repeat: int) -> float:
    fn()  # warm-up (imports, cvxpy caches)
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return min(out)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="n = 2, 7, 19 only, one repeat")
    p.add_argument("--dense", action="store_true", help="also time the full formulation up to n = 12")
    p.add_argument("--repeat", type=int, default=3)
    args = p.parse_args()
    ns = (2, 7, 19) if args.quick else (2, 6, 7, 12, 19, 30)
    repeat = 1 if args.quick else args.repeat
    print(f"design_hinf wall time [s], best of {repeat} (equal gains | per-joint gains)")
    print(f"{'n':>3} " + " ".join(f"{o:>19s}" for o in hd.OBJECTIVES) + "   HybridController(chain(n))")
    for n in ns:
        cells = []
        for obj in hd.OBJECTIVES:
            eq = best(partial(hd.design_hinf, objective=obj, **lmi_inputs(n, False)), repeat)
            pj = best(partial(hd.design_hinf, objective=obj, **lmi_inputs(n, True)), repeat)
            cells.append(f"{eq:8.3f} | {pj:8.3f}")
        model = chain(n)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            build = best(partial(hc.HybridController, model), repeat)
        print(f"{n:>3} " + " ".join(f"{c:>19s}" for c in cells) + f"   {build:8.3f}", flush=True)
    if args.dense:
        print("full 2n×2n formulation (decoupling off), per-joint gains [s]")
        hd_max = hd._DENSE_MAX_N
        try:
            hd._DENSE_MAX_N = 10**6
            for n in (8, 12):
                row = [best(partial(hd.design_hinf, objective=o, **lmi_inputs(n, True)), 1) for o in hd.OBJECTIVES]
                print(f"{n:>3} " + " ".join(f"{t:19.3f}" for t in row), flush=True)
        finally:
            hd._DENSE_MAX_N = hd_max


if __name__ == "__main__":
    main()
