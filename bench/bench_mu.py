"""Benchmark: RS/RP mu of the paper's pitch loop on 2000 frequencies, quadhinf vs a numpy implementation.

The numpy way is what a user without quadhinf would write: frequency responses from python-control, the loop
matrix M per frequency, the D-scaled upper bound by a vectorised golden-section search on ln d and the
Packard-Doyle power iteration for the lower bound. Run: ``python bench/bench_mu.py``.
"""

from __future__ import annotations

import time

import control as ct
import numpy as np
from quadhinf import paper
from quadhinf.analysis import mu

INV_PHI = (np.sqrt(5.0) - 1.0) / 2.0


def _sigma_max(m: np.ndarray, d: np.ndarray) -> np.ndarray:
    """sigma_max of diag(d,1,1) M diag(1/d,1) for a stack of 3x2 matrices."""
    sc = m.copy()
    sc[:, 0, 1] *= d
    sc[:, 1:, 0] /= d[:, None]
    return np.linalg.svd(sc, compute_uv=False)[:, 0]


def numpy_mu(G, W, K, Ws, Wu, omega):
    resp = [np.asarray(x(1j * omega), dtype=complex).reshape(-1) for x in (G, K, W, Ws)]
    g, k, w, ws = resp
    S = 1.0 / (1.0 + g * k)
    col = np.stack([w * g * k * S, ws * S, Wu * k * S], axis=1)
    m = np.stack([-col, col], axis=2)  # (n, 3, 2)
    rs = np.abs(m[:, 0, 0])
    lo, hi = np.full(omega.size, -35.0), np.full(omega.size, 35.0)
    x1, x2 = hi - INV_PHI * (hi - lo), lo + INV_PHI * (hi - lo)
    f1, f2 = _sigma_max(m, np.exp(x1)), _sigma_max(m, np.exp(x2))
    while np.max(hi - lo) > 1e-7:
        left = f1 <= f2
        hi, lo = np.where(left, x2, hi), np.where(left, lo, x1)
        nx1 = np.where(left, hi - INV_PHI * (hi - lo), x2)
        nx2 = np.where(left, x1, lo + INV_PHI * (hi - lo))
        nf = _sigma_max(m, np.exp(np.where(left, nx1, nx2)))
        f1, f2 = np.where(left, nf, f2), np.where(left, f1, nf)
        x1, x2 = nx1, nx2
    ub = np.minimum(f1, f2)
    # Power iteration (complex full blocks: rows {0},{1,2}; columns {0},{1}).
    b = np.ones((omega.size, 2), complex)
    wv = b.copy()
    lb = np.zeros(omega.size)
    for _ in range(50):
        a = np.einsum("nij,nj->ni", m, b)
        an = np.stack([np.abs(a[:, 0]), np.linalg.norm(a[:, 1:], axis=1)], axis=1)
        wn = np.abs(wv)
        with np.errstate(divide="ignore", invalid="ignore"):
            z = a * np.nan_to_num(np.stack([wn[:, 0], wn[:, 1], wn[:, 1]], 1) / an[:, [0, 1, 1]])
            wv = np.einsum("nji,nj->ni", m.conj(), z)
            b = wv * np.nan_to_num(an / np.abs(wv))
            b /= np.linalg.norm(b, axis=1, keepdims=True)
            a = np.einsum("nij,nj->ni", m, b)
            an = np.stack([np.abs(a[:, 0]), np.linalg.norm(a[:, 1:], axis=1)], axis=1)
            lb = np.maximum(lb, np.nan_to_num(np.min(an / np.abs(b), axis=1)))
    return rs, ub, lb


def _time(fn, repeat):
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def main() -> None:
    axis = "pitch"
    G, W = paper.nominal_model(axis), paper.uncertainty_weight(axis)
    Ws = paper.sensitivity_weight_corrected(paper.A_GAIN[axis])
    kp, ki, kd = paper.PID_GAINS[axis]
    s = ct.tf("s")
    omega = np.logspace(-2, 4, 2000)
    for name, K in (("H-inf (8th order)", paper.hinf_controller(axis)),
                    ("PID", kp + ki / s + kd * 100 * s / (s + 100))):
        t_q, r = _time(lambda K=K: mu(G, W, K, Ws=Ws, Wu=paper.WU, omega=omega), 20)
        t_n, (rs, ub, lb) = _time(lambda K=K: numpy_mu(G, W, K, Ws, paper.WU, omega), 3)
        err = np.max(np.abs(r["robust_performance"] / ub - 1))
        print(f"{name}: quadhinf.analysis.mu {t_q * 1e3:.1f} ms, numpy {t_n * 1e3:.1f} ms, "
              f"ratio {t_n / t_q:.1f}x; RP peak {r['rp_peak']:.4f} (numpy {ub.max():.4f}, rel. diff {err:.1e}), "
              f"lower/upper min {np.min(r['robust_performance_lower'] / r['robust_performance']):.6f}")


if __name__ == "__main__":
    main()
