"""Benchmark: mixed-mu bounds (analysis.ssv) on 2000 frequencies against a scipy implementation of the same bound.

The problem is the pitch loop of the paper with the H-inf controller, a +-20 % real gain beside the complex cover
and the performance block: M is 4x4 with blocks [("real", 1), ("complex", 1), ("complex", 2)]. The scipy way is
what a user would write: the same D-G bound ``lambda_max(N^H N + j (G N - N^H G))``, ``N = D M D^-1``, smoothed
and minimised by ``scipy.optimize.minimize`` (BFGS, finite-difference gradients) per frequency, with the same
smoothing stages. scipy is timed on every 10th frequency (it takes minutes on all 2000) and its time scaled to
2000; quadhinf runs all 2000 (upper and lower bounds). Run: ``python bench/bench_ssv.py``.
"""

from __future__ import annotations

import time

import numpy as np
from quadhinf import paper
from quadhinf._lti import siso_ss
from quadhinf.analysis import ssv
from quadhinf.analysis.mu import RP_BLOCKS, mixed_loop_matrices
from scipy.optimize import minimize

TAUS = (3e-2, 1e-2, 3e-3, 1e-3, 1e-4, 1e-5, 1e-6)


def scipy_upper(m: np.ndarray) -> float:
    """D-G upper bound for blocks [real 1, complex 1, complex 2]: params (ln d_r, g, ln d_c1, ln d_p)."""
    scale = np.linalg.norm(m, 2)
    m = m / scale

    def lam(x):
        d = np.exp(np.array([x[0], x[2], x[3], x[3]]))
        n = (d[:, None] * m) / d[None, :]
        gh = np.diag([x[1], 0.0, 0.0, 0.0])
        a = n.conj().T @ n + 1j * (gh @ n - n.conj().T @ gh)
        return np.linalg.eigvalsh(a)

    x = np.zeros(4)
    best = lam(x).max()
    for rel in TAUS:
        tau = rel * max(best, 1e-12)

        def f(x, tau=tau):
            e = lam(x)
            top = e.max()
            return top + tau * np.log(np.sum(np.exp((e - top) / tau)))

        x = minimize(f, x, method="BFGS", options={"maxiter": 40, "gtol": 1e-10}).x
        best = min(best, lam(x).max())
    return float(np.sqrt(max(best, 0.0)) * scale)


def main() -> None:
    axis = "pitch"
    models = {"G": paper.nominal_model(axis), "K": paper.hinf_controller(axis), "W": paper.uncertainty_weight(axis),
              "Ws": paper.sensitivity_weight_corrected(paper.A_GAIN[axis]), "Wu": paper.WU}
    mats = {k: siso_ss(k, v)[0] for k, v in models.items()}
    omega = np.logspace(-2, 4, 2000)
    m = mixed_loop_matrices(mats, omega, None, 0.2)
    best_q = np.inf
    for _ in range(3):
        t = time.perf_counter()
        res = ssv(m, RP_BLOCKS, full_output=True)
        best_q = min(best_q, time.perf_counter() - t)
    sub = np.arange(0, omega.size, 10)
    t = time.perf_counter()
    ub_sp = np.array([scipy_upper(m[i]) for i in sub])
    t_sp = (time.perf_counter() - t) * omega.size / sub.size
    diff = res.upper[sub] / ub_sp - 1
    print(f"mixed mu, 2000 frequencies, 4x4, blocks {RP_BLOCKS}:")
    print(f"  quadhinf.analysis.ssv (upper + lower): {best_q * 1e3:.0f} ms")
    print(f"  scipy BFGS, same bound (upper only):  {t_sp * 1e3:.0f} ms (timed on {sub.size}, scaled)")
    print(f"  ratio {t_sp / best_q:.0f}x; upper bounds: quadhinf/scipy - 1 in [{diff.min():.1e}, {diff.max():.1e}]; "
          f"gap (1 - lower/upper) median {np.median(res.gap):.1e}, max {res.gap.max():.3f}; "
          f"RP peak {res.upper.max():.4f}")


if __name__ == "__main__":
    main()
