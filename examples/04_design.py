"""Step 4, design: weights, the H-inf mixed-sensitivity controller with the largest performance gain a, its
reduction and discretisation at 1 kHz, checked on the nominal step.

    python examples/04_design.py [--axis pitch] [--order 6]

The plant and the uncertainty weight are the paper's printed ones here (``quadhinf.paper``); examples 02 and 03
compute them from flights. MATLAB: ``makeweight``, ``mixsyn`` / ``hinfsyn``, ``balred``, ``c2d``, ``stepinfo``,
``hinfnorm``.
"""

from __future__ import annotations

import argparse

import control as ct
import numpy as np
from quadhinf import analysis, design, paper


def main(argv: list[str] | None = None) -> ct.StateSpace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--axis", default="pitch", choices=["roll", "pitch"])
    parser.add_argument("--order", type=int, default=6, help="order of the reduced controller")
    args = parser.parse_args(argv)

    G0, W = paper.nominal_model(args.axis), paper.uncertainty_weight(args.axis)
    # The paper's tuning: the largest a of Ws for which gamma_opt stays <= 1.
    a, dsn = design.tune_a(G0, W=W, Wu=0.05, ts=0.3, overshoot=1e-6)
    print(f"a = {a:.4g}: {dsn}")

    K = design.reduce(dsn.controller, args.order)
    Kd = design.discretize(K, dt=1e-3, method="tustin")
    t = np.linspace(0.0, 2.0, 2001)
    y = ct.step_response(ct.feedback(G0 * K, 1), t).outputs
    print(f"nominal step of the order-{args.order} controller: {analysis.step_metrics(t, y)}")
    S = ct.feedback(1, G0 * K)
    print(f"||S||inf = {analysis.hinfnorm(S):.3f}, ||W T||inf = {analysis.hinfnorm(W * (1 - S)):.3f}")
    return Kd


if __name__ == "__main__":
    main()
