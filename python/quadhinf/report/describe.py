"""Model descriptions the report prints: a plant as the paper writes it, a controller's fastest real dynamics."""

from __future__ import annotations

import control as ct
import numpy as np

__all__ = ["describe_third_order", "fastest_uncancelled_pole"]


def describe_third_order(G, *, prefix: str = "") -> dict:
    """DC gain, real pole and complex pair (natural frequency rad/s, damping) of a model, as the paper prints it."""
    p = ct.poles(G)
    out = {f"{prefix}dc_gain": float(np.real(ct.dcgain(G))), f"{prefix}order": int(p.size),
           f"{prefix}n_zeros": int(ct.zeros(G).size)}
    real = np.sort(p[np.abs(p.imag) < 1e-9].real)
    cplx = p[p.imag > 1e-9]
    if real.size:
        out[f"{prefix}real_pole"] = float(-real[-1])  # the slowest real pole, as s + 5.373
    if cplx.size:
        c = cplx[np.argmin(np.abs(cplx))]
        out[f"{prefix}wn"] = float(np.abs(c))
        out[f"{prefix}zeta"] = float(-c.real / np.abs(c))
    return out


def fastest_uncancelled_pole(K) -> float:
    """|p| of the fastest pole of K with no zero within 0.1 % of it (cancelled pairs are the weights' poles)."""
    p, z = np.asarray(ct.poles(K), complex), np.asarray(ct.zeros(K), complex)
    keep = [abs(x) for x in p if not (z.size and np.min(np.abs(z - x)) <= 1e-3 * abs(x))]
    return float(max(keep)) if keep else float("nan")
