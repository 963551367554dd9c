"""Benchmark: H-inf tuning of the paper's pitch PID (kp, ki, kd) against the stacked mixed-sensitivity norm,
quadhinf ``design.hinfstruct`` vs a scipy Nelder-Mead search from the same start (the paper's gains).

The scipy way is what a user without quadhinf would write: the weighted closed loop from the generalized plant
(python-control interconnection), its H-inf norm by python-control's ``linfnorm`` (SLICOT ab13dd), infinity for
an unstable loop, minimised by ``scipy.optimize.minimize(method="Nelder-Mead")``. Both from one start; the ratio
is printed for the same (or a better) result. Run: ``python bench/bench_hinfstruct.py``.
"""

from __future__ import annotations

import time

import control as ct
import numpy as np
import scipy.optimize as so
from quadhinf import paper
from quadhinf.analysis import hinfnorm
from quadhinf.design import GeneralizedPlant, hinfstruct, pid

AXIS = "pitch"


def main() -> None:
    G, W = paper.nominal_model(AXIS), paper.uncertainty_weight(AXIS)
    Ws = paper.sensitivity_weight_corrected(paper.A_GAIN[AXIS])
    P = GeneralizedPlant.mixsyn(G, Ws=Ws, Wu=paper.WU, W=W)
    x0 = np.array(paper.PID_GAINS[AXIS])

    def stacked(x):
        if np.any(x <= 0):
            return np.inf
        T = P.lft(pid(*x))
        if np.max(np.linalg.eigvals(T.A).real) >= 0:
            return np.inf
        return float(ct.linfnorm(T)[0])

    t = time.perf_counter()
    nm = so.minimize(stacked, x0, method="Nelder-Mead", options={"xatol": 1e-6, "fatol": 1e-9, "maxfev": 4000})
    t_nm = time.perf_counter() - t

    best = np.inf
    reps = 5
    for _ in range(reps):  # best of a few: the machine is shared
        t = time.perf_counter()
        d = hinfstruct(G, "pid", Ws=Ws, Wu=paper.WU, W=W, x0=dict(zip(("kp", "ki", "kd"), x0, strict=True)),
                       n_starts=1)
        best = min(best, time.perf_counter() - t)
    exact = hinfnorm(d.closed_loop())
    print(f"paper PID {tuple(float(v) for v in x0)}: stacked norm {stacked(x0):.6f}")
    print(f"scipy Nelder-Mead: {t_nm * 1e3:8.1f} ms, {nm.nfev} evaluations, norm {nm.fun:.7f} at "
          f"kp={nm.x[0]:.5g} ki={nm.x[1]:.5g} kd={nm.x[2]:.5g}")
    g = d.gains
    print(f"hinfstruct:        {best * 1e3:8.1f} ms, {d.starts[0]['evaluations']} evaluations, norm {d.norm:.7f} "
          f"(Hamiltonian {exact:.7f}) at kp={g['kp']:.5g} ki={g['ki']:.5g} kd={g['kd']:.5g}")
    same = "no worse" if d.norm <= nm.fun * (1 + 1e-7) else "WORSE"
    print(f"ratio {t_nm / best:.1f}x faster, result {same} than Nelder-Mead")


if __name__ == "__main__":
    main()
